"""The compiled stepping loop, as code: the template :func:`bench.sim.compiled.compiled_loop` renders.

This file is never imported. :mod:`bench.sim.compiled` reads its text and
specialises it for one controller kernel on one plant (numba cannot unpack an
array into a variable number of arguments): each line that ends in a ``#
@NAME@`` tag is replaced with generated lines, and each ``*NAME_ARGS`` in a
call or a signature with the explicit list of scalars (``*Z_ARGS``: the law's integrator
states, ``*A_ARGS``: its kernel arguments, ``*P_ARGS``: the plant's coefficients).
Nothing a batch chooses is specialised, so one loop serves them all: the reference
(``REF`` reads the element's column of ``R``, any number of pieces), a current or
none (``cur_on``: :func:`plant_rhs`), navigation or none (``nav_on``; ``nvc`` its
columns). The result is executed
in a namespace that provides ``KERNEL`` (the law), ``RHS`` (the plant's
kernel in a current) and ``RHS_SW`` (its still-water kernel, for a plant that has one),
``ALLOC`` and ``FORCES`` (its allocation and force map, for a plant
that has them), ``REF`` (the reference, :func:`bench.scenarios.references.reference_vector`),
``CHAN`` (a disturbance channel),
``ACT`` (the actuators), ``MEAS`` (the measurement), ``WATER`` (the velocity
through the water, :func:`bench.sim.noise.water_velocity`), ``_f`` (a kernel output
as a float), ``np``, ``math`` and ``prange``, and ``run_serial`` and
``run_parallel`` are compiled with numba. The RK4 stages call :func:`plant_rhs`
with the current and its rate at the stage's time (zero without a current, when
the plant's still-water kernel is called instead, where it has one).

As written, the tagged lines hold the loop of a law with no integrator
states, no signals and no arguments on a plant that takes the force and
moment directly, so the file reads (and lints) as the loop it is. The semantics are those of :func:`bench.sim.engine.run_numpy`
(the module docstring of :mod:`bench.sim.engine`), element by element: each
element ``i`` runs its whole time loop with its state in local variables.

Tags: ``@RHS_BODY@`` (:func:`plant_rhs`'s choice of kernel), ``@NAV_COLS@``
(the navigation's number of columns), ``@Z_LOAD@``, ``@A_LOAD@``, ``@P_LOAD@`` (the scalars of
``*Z_ARGS`` ... from their arrays), ``@OUT_INIT@`` (the held outputs before
the first sample), ``@OUT_LOAD@`` (integrator derivatives, signals and the
singular flag from the kernel's output), ``@ALLOCATE@`` (the plant's inputs
for the command: the command itself, or ``ALLOC``), ``@FORCES@`` (what the
applied inputs exert, logged as ``tau_u, tau_r``: the inputs themselves, or
``FORCES``), ``@LAST_EXTRA@``, ``@TRACE_EXTRA@`` (the plant's extra columns),
``@LAST_SIGNALS@``, ``@TRACE_SIGNALS@`` (the law's signals; an external law's as many as
its row ``O[i]`` carries), ``@Z_STEP@``
(forward Euler of the integrators over the law's sample period ``Ts``),
``@WATER_MEAS@`` (the velocity the law measures in the slots of ``u, v``,
``m3, m4``: over ground as written, through the water for a law that declares
``velocity = "water"``, in a current).

Issue 21's arguments (docs/ocean.md): ``env_on, u_min, t_stall`` the plant's flight envelope (``reversed``
= code 6, ``stalled`` = code 5, checked after ``singular`` and ``diverged``; the stall counter resumes
from ``S[i, 10]``); ``nav_on, NB, ND, nav_s`` the navigation layer (:mod:`bench.sim.navigation`: ``DR``
the dead reckoning, ``NAVFIX`` the filter's update; its columns are written by ``@LAST_EXTRA@`` and
``@TRACE_EXTRA@`` after the plant's); ``POWER`` the plant's power map (``pw``, in ``@FORCES@``).

An external law's segments (``external``, :func:`bench.sim.engine.run_hybrid`) resume from ``S[i]``: the
plant and actuator state, the last command and the stall counter (columns 0-10); with navigation also
``px, py, s, psi_m, u_m, v_m`` (11-16), a flag that they are set (17) and the four ring buffers of ``delay +
1`` samples each (18 on). Such a segment ``[k_begin, k_end)`` then ends by doing the navigation of sample
``k_end`` (the estimate the law is called on next) and the next segment skips it; a call with ``k_begin =
k_end = 0`` does sample 0's alone, before the law's first call.
"""

# ruff: noqa: F821
# (KERNEL, RHS, RHS_SW, ALLOC, FORCES, REF, CHAN, ACT, MEAS, WATER, _f, np, math, prange: the engine's namespace)

def plant_rhs(psi, u, v, r, a_1, a_2, d_1, d_2, cur_on, c_x, c_y, cd_x, cd_y, *P_ARGS):
    """The plant's state derivative at one RK4 stage: its kernel in the current ``(c_x, c_y)`` (m/s) changing
    at ``(cd_x, cd_y)`` (m/s^2) for a batch in a current (``cur_on``), else its still-water kernel (``RHS_SW``,
    where the plant has one). One loop serves batches with and without a current."""
    return RHS(psi, u, v, r, a_1, a_2, d_1, d_2, c_x, c_y, cd_x, cd_y, *P_ARGS)  # @RHS_BODY@


def run_one(i, X0, Z0, R, D, P, A, AC, act_on, NZ, noise_on, C, cur_on, hold, n_ctrl, Tc, dt, m, log_every,
            error_bound, env_on, u_min, t_stall, keep, want_metrics, band, ss_start, code, t_end, err_stop, n_rows, trace, last, stats, acc,
            nav_on, NB, ND, nav_s, k_begin, k_end, external, S, O):
    if code[i] != 0:  # stopped in an earlier segment (never at the start of a whole run)
        return
    x0 = X0[0, i]; x1 = X0[1, i]; x2 = X0[2, i]; x3 = X0[3, i]; x4 = X0[4, i]; x5 = X0[5, i]
    pass  # @Z_LOAD@
    pass  # @A_LOAD@
    rci = R[:, i]  # the element's reference coefficients (REF: any number of pieces)
    e0 = D[0, i]; e1 = D[1, i]; e2 = D[2, i]; e3 = D[3, i]; e4 = D[4, i]; e5 = D[5, i]; e6 = D[6, i]; e7 = D[7, i]
    f0 = D[8, i]; f1 = D[9, i]; f2 = D[10, i]; f3 = D[11, i]; f4 = D[12, i]; f5 = D[13, i]; f6 = D[14, i]
    f7 = D[15, i]
    pass  # @P_LOAD@
    ac0 = AC[0, i]; ac1 = AC[1, i]; ac2 = AC[2, i]; ac3 = AC[3, i]; ac4 = AC[4, i]; ac5 = AC[5, i]
    tv_u = 0.0; tv_r = 0.0; pk_u = 0.0; pk_r = 0.0; sq_u = 0.0; sq_r = 0.0; ab_u = 0.0; ab_r = 0.0
    sn_u = 0.0; sn_r = 0.0; n_steps = 0.0
    tu_prev = 0.0; tr_prev = 0.0
    au = 0.0; ar = 0.0  # actuator state: the applied inputs, zero at t = 0
    # the law's output, held between its samples
    tu = 0.0; tr = 0.0; al_u = 0.0; al_r = 0.0; sing = False
    pass  # @OUT_INIT@
    # online metric accumulators (see ACC_FIELDS)
    n_fin = 0.0; prev_t = 0.0; prev_e = 0.0; iae = 0.0; ise = 0.0; itae = 0.0; max_e = -np.inf
    settle = np.nan; pending = 1.0; ss_n = 0.0; ss_e2 = 0.0; ss_max_e = -np.inf; ss_max_r = -np.inf
    ct_s2 = 0.0; ct_max = -np.inf; at_s2 = 0.0; at_max = -np.inf  # path-frame errors (e_n, e_s)
    ss_ct_s2 = 0.0; ss_ct_max = -np.inf; ss_at_s2 = 0.0; ss_at_max = -np.inf; ss_head = 0.0
    last_t = 0.0
    n = 0
    n_below = 0.0  # consecutive control samples with the surge through the water below u_min (the envelope)
    # the navigation layer (bench.sim.navigation): estimate, variance, the last delay + 1 samples' truth and
    # estimate, the previous sample's sensors for the dead reckoning
    fe = int(nav_s[0]); dl = int(nav_s[1]); nb = dl + 1
    nvc = 0  # the navigation's columns in the trace, before the signals' (none without navigation)  # @NAV_COLS@
    bxa = np.zeros(nb); bya = np.zeros(nb); exa = np.zeros(nb); eya = np.zeros(nb)
    px = 0.0; py = 0.0; sv = nav_s[5]; dr_psi = 0.0; dr_u = 0.0; dr_v = 0.0; psi_nav = 0.0
    nav_resumed = False  # the navigation of sample k_begin already done (by the last segment of an external law)
    if nav_on:
        px = x0 + NB[i, 2]; py = x1 + NB[i, 3]
        if external and S[i, 17] > 0.0:  # an external law's later segment: the navigation resumes from S
            px = S[i, 11]; py = S[i, 12]; sv = S[i, 13]; psi_nav = S[i, 14]; dr_u = S[i, 15]; dr_v = S[i, 16]
            dr_psi = psi_nav
            for q in range(nb):
                bxa[q] = S[i, 18 + q]; bya[q] = S[i, 18 + nb + q]; exa[q] = S[i, 18 + 2 * nb + q]
                eya[q] = S[i, 18 + 3 * nb + q]
            nav_resumed = True
    h = 0.5 * dt
    w = dt / 6.0
    Ts = hold * Tc  # the law's sample period (s)
    if k_begin > 0:  # a later segment of an external law's run: resume where the last one stopped
        x0 = S[i, 0]; x1 = S[i, 1]; x2 = S[i, 2]; x3 = S[i, 3]; x4 = S[i, 4]; x5 = S[i, 5]
        au = S[i, 6]; ar = S[i, 7]; tu_prev = S[i, 8]; tr_prev = S[i, 9]; n_below = S[i, 10]
        tv_u = stats[i, 0]; tv_r = stats[i, 1]; pk_u = stats[i, 2]; pk_r = stats[i, 3]
        sq_u = stats[i, 4]; sq_r = stats[i, 5]; ab_u = stats[i, 6]; ab_r = stats[i, 7]
        sn_u = stats[i, 8]; sn_r = stats[i, 9]; n_steps = stats[i, 10]
        n = n_rows[i]
        if want_metrics:
            n_fin = acc[i, 0]; prev_t = acc[i, 1]; prev_e = acc[i, 2]; iae = acc[i, 3]; ise = acc[i, 4]
            itae = acc[i, 5]; max_e = acc[i, 6]; settle = acc[i, 7]; pending = acc[i, 8]; ss_n = acc[i, 9]
            ss_e2 = acc[i, 10]; ss_max_e = acc[i, 11]; ss_max_r = acc[i, 12]; last_t = acc[i, 13]
            ct_s2 = acc[i, 14]; ct_max = acc[i, 15]; at_s2 = acc[i, 16]; at_max = acc[i, 17]; ss_ct_s2 = acc[i, 18]
            ss_ct_max = acc[i, 19]; ss_at_s2 = acc[i, 20]; ss_at_max = acc[i, 21]; ss_head = acc[i, 22]
    # an external law with navigation: the segment also does the navigation of sample k_end (the next one the
    # law sees), then stops there; the next segment resumes after it
    k_last = k_end + 1 if (external and nav_on) else k_end
    for k in range(k_begin, k_last):
        t = k * Tc
        ref = REF(t, rci)
        sample = k % hold == 0
        if nav_on and not (nav_resumed and k == k_begin):  # dead reckoning on the last sample's sensors, then a fix
            if k > 0:
                px, py = DR(px, py, dr_psi, dr_u, dr_v, Tc)
                sv = sv + nav_s[4]
            jb = k % nb
            bxa[jb] = x0; bya[jb] = x1; exa[jb] = px; eya[jb] = py
            if fe > 0 and k % fe == 0 and k >= dl:
                jj = (k - dl) % nb
                fdx, fdy, sv = NAVFIX(sv, bxa[jj] + ND[i, k, 0] - exa[jj], bya[jj] + ND[i, k, 1] - eya[jj],
                                      nav_s[2], nav_s[3])
                px = px + fdx; py = py + fdy
                for q in range(nb):
                    exa[q] = exa[q] + fdx; eya[q] = eya[q] + fdy
            if noise_on:
                psi_nav = x2 + NB[i, 0] + NZ[i, k, 2]; dr_u = x3 + NZ[i, k, 3]; dr_v = x4 + NZ[i, k, 4]
            else:
                psi_nav = x2 + NB[i, 0]; dr_u = x3; dr_v = x4
            dr_psi = psi_nav
        if k == k_end:  # (external law with navigation) the next sample's navigation done: the law is called next
            break
        if sample:  # the law is sampled; between samples its output is held
            m3 = x3; m4 = x4  # @WATER_MEAS@
            if noise_on:  # the controller sees the measurement
                y0, y1, y2, y3, y4, y5 = MEAS(x0, x1, x2, m3, m4, x5, NZ[i, k, 0], NZ[i, k, 1], NZ[i, k, 2],
                                              NZ[i, k, 3], NZ[i, k, 4], NZ[i, k, 5])
            else:
                y0 = x0; y1 = x1; y2 = x2; y3 = m3; y4 = m4; y5 = x5
            if nav_on:  # the law's position is the estimate; heading and yaw rate carry the run's biases
                y0 = px; y1 = py; y2 = y2 + NB[i, 0]; y5 = y5 + NB[i, 1]
            o = KERNEL(y0, y1, y2, y3, y4, y5, *Z_ARGS, ref[0], ref[1], ref[2], ref[3], ref[4], ref[5], ref[6], ref[7], *A_ARGS)  # @KERNEL_CALL@
            tu = _f(o[0])  # the command
            tr = _f(o[1])
            sing = bool(o[2])  # @OUT_LOAD@
            pass  # @EXTERNAL_MEAS@
            al_u = tu; al_r = tr  # @ALLOCATE@
        else:
            sing = False
        if act_on:  # applied over the first plant step
            au1, ar1 = ACT(au, ar, al_u, al_r, dt, ac0, ac1, ac2, ac3, ac4, ac5)
        else:
            au1 = al_u; ar1 = al_r
        err = np.hypot(x0 - ref[0], x1 - ref[1])
        x_fin = (math.isfinite(x0) and math.isfinite(x1) and math.isfinite(x2) and math.isfinite(x3)
                 and math.isfinite(x4) and math.isfinite(x5))
        tau_fin = math.isfinite(tu) and math.isfinite(tr) and math.isfinite(al_u) and math.isfinite(al_r)
        c = 0
        if sing:
            c = 1
        elif not (x_fin and tau_fin) or not (err <= error_bound):
            c = 2 if not (x_fin and tau_fin) else 3
        if env_on:  # the plant's flight envelope, after singular and diverged
            if cur_on:
                u_r = x3 - (math.cos(x2) * C[i, k, 0] + math.sin(x2) * C[i, k, 1])
            else:
                u_r = x3
            if u_r < u_min:
                n_below += 1.0
            else:
                n_below = 0.0
            if c == 0 and u_r < 0.0:
                c = 6
            elif c == 0 and n_below * Tc > t_stall + 1e-9:
                c = 5
        stop = c != 0
        if stop or k == n_ctrl or k % log_every == 0:
            d_1 = CHAN(t, e0, e1, e2, e3, e4, e5, e6, e7)
            d_2 = CHAN(t, f0, f1, f2, f3, f4, f5, f6, f7)
            fu = au1; fr = ar1; fv = 0.0  # @FORCES@
            if stop or k == n_ctrl:
                last[i, 0] = t; last[i, 1] = x0; last[i, 2] = x1; last[i, 3] = x2; last[i, 4] = x3
                last[i, 5] = x4; last[i, 6] = x5; last[i, 7] = fu; last[i, 8] = fr; last[i, 9] = tu
                last[i, 10] = tr; last[i, 11] = ref[0]; last[i, 12] = ref[1]; last[i, 13] = d_1
                last[i, 14] = d_2
                pass  # @LAST_EXTRA@
                pass  # @LAST_SIGNALS@
            if stop or k % log_every == 0:
                if keep:
                    trace[i, 0, n] = t; trace[i, 1, n] = x0; trace[i, 2, n] = x1; trace[i, 3, n] = x2
                    trace[i, 4, n] = x3; trace[i, 5, n] = x4; trace[i, 6, n] = x5; trace[i, 7, n] = fu
                    trace[i, 8, n] = fr; trace[i, 9, n] = tu; trace[i, 10, n] = tr
                    trace[i, 11, n] = ref[0]; trace[i, 12, n] = ref[1]; trace[i, 13, n] = d_1
                    trace[i, 14, n] = d_2
                    pass  # @TRACE_EXTRA@
                    pass  # @TRACE_SIGNALS@
                if want_metrics:
                    e = np.hypot(x0 - ref[0], x1 - ref[1])
                    if math.isfinite(e):
                        if n_fin > 0.0:
                            hh = t - prev_t
                            iae += 0.5 * (e + prev_e) * hh
                            ise += 0.5 * (e * e + prev_e * prev_e) * hh
                            itae += 0.5 * (t * e + prev_t * prev_e) * hh
                        prev_t = t
                        prev_e = e
                        n_fin += 1.0
                        if e > max_e:
                            max_e = e
                        gm = math.atan2(ref[3], ref[2])  # path angle of the reference
                        cg = math.cos(gm)
                        sg = math.sin(gm)
                        es = cg * (x0 - ref[0]) + sg * (x1 - ref[1])  # along-track
                        en = -sg * (x0 - ref[0]) + cg * (x1 - ref[1])  # cross-track
                        ct_s2 += en * en
                        at_s2 += es * es
                        if abs(en) > ct_max:
                            ct_max = abs(en)
                        if abs(es) > at_max:
                            at_max = abs(es)
                        if t >= ss_start:
                            ss_ct_s2 += en * en
                            ss_at_s2 += es * es
                            if abs(en) > ss_ct_max:
                                ss_ct_max = abs(en)
                            if abs(es) > ss_at_max:
                                ss_at_max = abs(es)
                            ss_head += 1.0 - math.cos(x2 - gm)
                        if t >= ss_start:
                            ss_n += 1.0
                            ss_e2 += e * e
                            if e > ss_max_e:
                                ss_max_e = e
                            if abs(x5) > ss_max_r:
                                ss_max_r = abs(x5)
                    if not (abs(e) <= band):
                        settle = np.nan
                        pending = 1.0
                    elif pending > 0.0:
                        settle = t
                        pending = 0.0
                    last_t = t
                n += 1
        if stop:
            code[i] = c
            t_end[i] = t
            err_stop[i] = err
            break
        if k == n_ctrl:
            break
        # control-grid statistics over [t, t + Tc)
        if k > 0:
            tv_u += abs(tu - tu_prev)
            tv_r += abs(tr - tr_prev)
        tu_prev = tu
        tr_prev = tr
        if abs(tu) > pk_u:
            pk_u = abs(tu)
        if abs(tr) > pk_r:
            pk_r = abs(tr)
        sq_u += tu * tu * Tc
        sq_r += tr * tr * Tc
        ab_u += abs(tu) * Tc
        ab_r += abs(tr) * Tc
        if abs(al_u) > ac0:
            sn_u += 1.0
        if abs(al_r) > ac1:
            sn_r += 1.0
        n_steps += 1.0
        # the current over [t, t + Tc): linear between its control samples
        if cur_on:
            cx0 = C[i, k, 0]; cy0 = C[i, k, 1]
            cdx = (C[i, k + 1, 0] - cx0) / Tc; cdy = (C[i, k + 1, 1] - cy0) / Tc
        else:
            cx0 = 0.0; cy0 = 0.0; cdx = 0.0; cdy = 0.0
        # zero-order hold of the command over m RK4 steps; the actuator advances once per plant step
        au = au1
        ar = ar1
        for j in range(m):
            if act_on and j > 0:
                au, ar = ACT(au, ar, al_u, al_r, dt, ac0, ac1, ac2, ac3, ac4, ac5)
            ts = t + j * dt
            d1a = CHAN(ts, e0, e1, e2, e3, e4, e5, e6, e7)
            d2a = CHAN(ts, f0, f1, f2, f3, f4, f5, f6, f7)
            d1b = CHAN(ts + 0.5 * dt, e0, e1, e2, e3, e4, e5, e6, e7)
            d2b = CHAN(ts + 0.5 * dt, f0, f1, f2, f3, f4, f5, f6, f7)
            d1c = CHAN(ts + dt, e0, e1, e2, e3, e4, e5, e6, e7)
            d2c = CHAN(ts + dt, f0, f1, f2, f3, f4, f5, f6, f7)
            cxa = cx0 + cdx * (ts - t); cya = cy0 + cdy * (ts - t)
            cxb = cx0 + cdx * (ts + 0.5 * dt - t); cyb = cy0 + cdy * (ts + 0.5 * dt - t)
            cxc = cx0 + cdx * (ts + dt - t); cyc = cy0 + cdy * (ts + dt - t)
            k1 = plant_rhs(x2, x3, x4, x5, au, ar, d1a, d2a, cur_on, cxa, cya, cdx, cdy, *P_ARGS)
            k2 = plant_rhs(x2 + h * k1[2], x3 + h * k1[3], x4 + h * k1[4], x5 + h * k1[5],
                     au, ar, d1b, d2b, cur_on, cxb, cyb, cdx, cdy, *P_ARGS)
            k3 = plant_rhs(x2 + h * k2[2], x3 + h * k2[3], x4 + h * k2[4], x5 + h * k2[5],
                     au, ar, d1b, d2b, cur_on, cxb, cyb, cdx, cdy, *P_ARGS)
            k4 = plant_rhs(x2 + dt * k3[2], x3 + dt * k3[3], x4 + dt * k3[4], x5 + dt * k3[5],
                     au, ar, d1c, d2c, cur_on, cxc, cyc, cdx, cdy, *P_ARGS)
            x0 = x0 + w * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0])
            x1 = x1 + w * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1])
            x2 = x2 + w * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2])
            x3 = x3 + w * (k1[3] + 2.0 * k2[3] + 2.0 * k3[3] + k4[3])
            x4 = x4 + w * (k1[4] + 2.0 * k2[4] + 2.0 * k3[4] + k4[4])
            x5 = x5 + w * (k1[5] + 2.0 * k2[5] + 2.0 * k3[5] + k4[5])
        # the law's integrators, forward Euler over its own sample period
        if sample:
            pass  # @Z_STEP@
    if external:  # the state the next segment resumes from
        S[i, 0] = x0; S[i, 1] = x1; S[i, 2] = x2; S[i, 3] = x3; S[i, 4] = x4; S[i, 5] = x5
        S[i, 6] = au; S[i, 7] = ar; S[i, 8] = tu_prev; S[i, 9] = tr_prev; S[i, 10] = n_below
        if nav_on:  # the navigation's state, for the law's next measurement and the next segment
            S[i, 11] = px; S[i, 12] = py; S[i, 13] = sv; S[i, 14] = psi_nav; S[i, 15] = dr_u; S[i, 16] = dr_v
            S[i, 17] = 1.0
            for q in range(nb):
                S[i, 18 + q] = bxa[q]; S[i, 18 + nb + q] = bya[q]; S[i, 18 + 2 * nb + q] = exa[q]
                S[i, 18 + 3 * nb + q] = eya[q]
    n_rows[i] = n
    stats[i, 0] = tv_u; stats[i, 1] = tv_r; stats[i, 2] = pk_u; stats[i, 3] = pk_r
    stats[i, 4] = sq_u; stats[i, 5] = sq_r; stats[i, 6] = ab_u; stats[i, 7] = ab_r
    stats[i, 8] = sn_u; stats[i, 9] = sn_r; stats[i, 10] = n_steps
    if want_metrics:
        acc[i, 0] = n_fin; acc[i, 1] = prev_t; acc[i, 2] = prev_e; acc[i, 3] = iae; acc[i, 4] = ise
        acc[i, 5] = itae; acc[i, 6] = max_e; acc[i, 7] = settle; acc[i, 8] = pending; acc[i, 9] = ss_n
        acc[i, 10] = ss_e2; acc[i, 11] = ss_max_e; acc[i, 12] = ss_max_r; acc[i, 13] = last_t
        acc[i, 14] = ct_s2; acc[i, 15] = ct_max; acc[i, 16] = at_s2; acc[i, 17] = at_max; acc[i, 18] = ss_ct_s2
        acc[i, 19] = ss_ct_max; acc[i, 20] = ss_at_s2; acc[i, 21] = ss_at_max; acc[i, 22] = ss_head


def run_serial(X0, Z0, R, D, P, A, AC, act_on, NZ, noise_on, C, cur_on, hold, n_ctrl, Tc, dt, m, log_every,
               error_bound, env_on, u_min, t_stall, keep, want_metrics, band, ss_start, code, t_end, err_stop, n_rows, trace, last, stats,
               acc, nav_on, NB, ND, nav_s, k_begin, k_end, external, S, O):
    for i in range(X0.shape[1]):
        run_one(i, X0, Z0, R, D, P, A, AC, act_on, NZ, noise_on, C, cur_on, hold, n_ctrl, Tc, dt, m, log_every,
                error_bound, env_on, u_min, t_stall, keep, want_metrics, band, ss_start, code, t_end, err_stop, n_rows, trace, last, stats,
                acc, nav_on, NB, ND, nav_s, k_begin, k_end, external, S, O)


def run_parallel(X0, Z0, R, D, P, A, AC, act_on, NZ, noise_on, C, cur_on, hold, n_ctrl, Tc, dt, m, log_every,
                 error_bound, env_on, u_min, t_stall, keep, want_metrics, band, ss_start, code, t_end, err_stop, n_rows, trace, last, stats,
                 acc, nav_on, NB, ND, nav_s, k_begin, k_end, external, S, O):
    for i in prange(X0.shape[1]):
        run_one(i, X0, Z0, R, D, P, A, AC, act_on, NZ, noise_on, C, cur_on, hold, n_ctrl, Tc, dt, m, log_every,
                error_bound, env_on, u_min, t_stall, keep, want_metrics, band, ss_start, code, t_end, err_stop, n_rows, trace, last, stats,
                acc, nav_on, NB, ND, nav_s, k_begin, k_end, external, S, O)
