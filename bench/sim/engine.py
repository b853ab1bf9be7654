"""The stepping loops: the only code where time advances.

:mod:`bench.sim.harness` prepares a batch (coefficient arrays, one column per run)
and hands it to one of two loops here, which implement one semantics, on any
plant of :mod:`bench.plants.base` (its kernel, allocation and force map):

* each control period ``T_c`` (``k = 0 .. n_ctrl``, ``t = k T_c``) the reference
  is sampled. At a *sample* of the law (every ``hold`` control periods, ``hold
  = sample_period / T_c``, 1 unless the law declares a period of its own) the
  controller is evaluated on the *measured* state (the true state plus the noise
  row ``N[i, k]`` of :mod:`bench.sim.noise`, when the batch has noise); it
  returns the *command* ``c = (tau_u, tau_r)``, which the plant's allocation
  turns into its inputs ``alloc = allocate(c, u_measured)`` (the command itself
  for a direct plant; ``u_measured`` the surge the law measures, through the
  water for a law that declares ``velocity = "water"`` (:attr:`BatchInput.water`:
  its measured ``u, v`` are then :func:`bench.sim.noise.water_velocity` of the
  true state and the current at the sample, before the noise), or the law's
  ``u_water`` signal when it publishes one, :func:`allocation_surge`); both are
  held until the next sample. The actuator
  (:mod:`bench.sim.actuators`, state ``a``, zero at ``t = 0``) gives ``a1 =
  actuators_step(a, alloc, dt)``, the inputs *applied* over the first plant step.
  The end-of-run rules are checked on the true state, the command and its
  allocation (``singular`` first, then ``diverged``: non-finite state, command
  or allocation, or position error beyond ``error_bound``); the row (true
  state; ``tau_u, tau_r`` = the force and moment the applied ``a1`` exert,
  ``forces(a1)``, which is ``a1`` itself on a direct plant; the command as
  ``tau_*_cmd``; for a plant with allocation also ``alloc``, ``a1`` and the
  side force ``tau_v``) is logged every ``log_every`` control steps and at the
  stopping step; a stopped run is frozen;
* otherwise the control-grid statistics of the command are accumulated over
  ``[t, t + T_c)`` (saturation counted on ``alloc``, in the plant's input
  units), the plant's inputs are held (zero-order hold) over ``m = T_c / dt``
  classical RK4 steps of the plant (substep ``j`` starts at ``t + j dt``): substep
  0 applies ``a1``, each later one first advances the actuator, ``a =
  actuators_step(a, alloc, dt)``, and holds ``a`` over its RK4 step; ``a`` carries
  over to the next period. The earth-frame current (``BatchInput.C``, given at
  the control samples) is linear over the period; the plant's kernel gets it
  and its derivative at each RK4 stage. At a sample the controller's
  integrators advance by ``hold T_c z_dot`` (forward Euler on the law's grid).

Issue 21 (docs/ocean.md), all off unless a batch asks for them: on a plant that declares a flight
envelope (:attr:`bench.plants.base.Plant.envelope`) each control sample checks the surge through the water
after ``singular`` and ``diverged`` (``reversed`` below zero, ``stalled`` below ``u_min`` for more than
``t_stall``); a plant with a ``power`` map logs the column ``power`` after ``tau_v``; a batch with
navigation (:attr:`BatchInput.nav`, :mod:`bench.sim.navigation`) advances the dead reckoning and the
filter every control period, gives the law the estimate in the slots of ``x, y`` and the run's biases on
``psi, r``, and logs ``x_nav, y_nav, psi_nav, nav_error`` after the plant's columns (in the hybrid loop the
segments carry the navigation's state: a segment ends with the next sample's navigation, the estimate the
law is called on).

With ideal actuators, no noise and no current (the paper's setting;
``BatchInput.AC``, ``N`` and ``C`` are None) neither the actuator nor the
measurement is computed and the current is zero: the applied control is the
command and the controller sees the true state; the paper's traces are those of
before plug-in plants, currents and sampled laws existed, bit for bit (all 48
compared when they were added; the plant kernel then is its still-water form).

Why two loops, and a third way of running the compiled one
----------------------------------------------------------
:func:`run_numpy` is the reference implementation and the fallback: it runs
*any* controller, including one that only defines ``compute()`` (no elementwise
kernel), by advancing the whole batch in lockstep with numpy array operations.
Its cost is dominated by numpy's per-call overhead (~60 array operations per
RK4 step), so it is slow for small batches (a 30 s run alone takes ~10 s).

:func:`run_numba` compiles, with numba, the same loop for controllers that
define an elementwise ``kernel``: the plant's kernel (:mod:`bench.plants.base`), the
reference, the disturbance and the controller's kernel are compiled as scalar
functions and inlined into one loop, and each batch element runs its whole
time loop with its state in registers (``prange`` over elements). A lockstep
compiled loop (time outside, ``prange`` over the batch inside, state in arrays)
was measured when this was designed, on this project's 2-core machine: at
B = 1000 on one thread it was slightly slower (3.7 against 4.1 M run-steps/s),
at B = 1 four times slower on one thread (1.0 against 3.9 M) and a thousand
times slower on two (a thread synchronisation per step). Results equal the
numpy loop's to rounding (``tests/test_engine.py``); elements are independent,
so a batch equals each element alone.

:func:`run_hybrid` runs a ``compute()`` law (one that cannot be compiled, such
as the NMPC, which calls a solver) in the compiled loop: the law is called in
Python, on the whole batch, at each of its samples, and between two samples
the compiled loop advances every element over the ``hold`` control periods
with the law's output held, resuming from the state the last segment left
(the template's ``k_begin, k_end, external, S, O`` arguments). Same semantics
as :func:`run_numpy` (tested equal, and equal to :func:`run_numba` for a law
that has both), at the compiled plant's speed: the paper suite's NMPC batch
spends its time in the solver instead of in numpy's per-step overhead.

The compiled loop is generated (in :mod:`bench.sim.compiled`, the loop's assembly) from the template
:mod:`bench.sim.loop_template` (a file of valid Python, :data:`TEMPLATE_PATH`) for the controller's
numbers of integrator states, signals and kernel arguments (numba cannot
unpack an array into a variable number of arguments), written to a cache
folder (``$AUV_BENCH_CACHE``, else ``$XDG_CACHE_HOME/auv-bench``, else
``~/.cache/auv-bench``) under a name that hashes every source file the
compiled code depends on, and compiled with ``cache=True``: the compile time is
paid once per machine and source version.

Both loops can, instead of (or besides) keeping the trace, accumulate the
trace-based metrics of :func:`bench.analysis.metrics.run_metrics` online
(:func:`online_metrics`), so a sweep's memory does not grow with the number of
logged samples.

The seams live beside this module, which re-exports their public names: :mod:`bench.sim.batch` (the
:class:`BatchInput` a loop takes, the :class:`BatchOutput` it fills, the status codes, the trace's base
columns, the online metrics) and :mod:`bench.sim.compiled` (rendering, caching and compiling the loop).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from bench.scenarios.disturbances import disturbance_kernel
from bench.scenarios.references import reference_batch, reference_kernel
from bench.sim.actuators import actuators_step
# the seams' names, re-exported: importers keep `from bench.sim.engine import ...` (harness reads engine.CODE_*)
from bench.sim.batch import (_COL, ACC_FIELDS, BASE_COLUMNS, CODE_BOUND, CODE_ERROR, CODE_NONFINITE,  # noqa: F401
                             CODE_OK, CODE_REVERSED, CODE_SINGULAR, CODE_STALLED, CODES, N_ACC, N_BASE_COLUMNS,
                             N_STATS, STATS_FIELDS, SURGE_SIGNAL, BatchInput, BatchOutput, _allocate,
                             allocation_surge, online_metrics, surge_signal_index)
from bench.sim.compiled import (TEMPLATE_PATH, KernelRuntimeError, _dispatch, _kernel_args, _loop_args,  # noqa: F401
                                cache_dir, compiled_external_loop, compiled_loop, jit_function, numba_available)
from bench.sim.navigation import dead_reckon, fix_update
from bench.sim.noise import measure, water_velocity
from bench.plants.base import Plant
from bench.plants.remus import REMUS_3DOF

__all__ = [
    "ACC_FIELDS",
    "BASE_COLUMNS",
    "BatchInput",
    "BatchOutput",
    "CODES",
    "KernelRuntimeError",
    "N_ACC",
    "N_BASE_COLUMNS",
    "N_STATS",
    "STATS_FIELDS",
    "SURGE_SIGNAL",
    "TEMPLATE_PATH",
    "allocation_surge",
    "cache_dir",
    "compiled_loop",
    "jit_function",
    "numba_available",
    "online_metrics",
    "rk4_step",
    "compiled_external_loop",
    "run_hybrid",
    "run_numba",
    "run_numpy",
    "surge_signal_index",
]


# ---------------------------------------------------------------------------
# the numpy loop (any controller; lockstep over the batch)
# ---------------------------------------------------------------------------
def rk4_step(x, t, dt, tau, P, D, kernel=None, current=None, still_water=None):
    """One classical RK4 step of the plant for a batch; ``tau`` (the applied inputs) held over the step.

    ``x`` (6, B), ``tau`` (2, B) the plant's inputs ``(a_1, a_2)``, ``P`` plant
    coefficients (n_p, B), ``D`` disturbance coefficients (16, B). ``kernel``:
    the plant's elementwise kernel (:mod:`bench.plants.base`; default the paper's,
    :func:`bench.plants.remus.remus_kernel`). ``current``: ``(c0, cd, t0)``, the
    earth-frame current ``c0 + cd (t - t0)`` (m/s, arrays (2, B)) over the step,
    or None (no current). ``still_water``: the plant's kernel without the current's
    arguments, used when there is none (default the paper's, with the default
    kernel). Returns a new array.
    """
    if kernel is None:
        kernel, still_water = REMUS_3DOF.kernel, REMUS_3DOF.still_water
    zero = np.zeros(np.shape(x)[1:])

    def f(tt, xx):
        d_1, d_2 = disturbance_kernel(tt, D)
        if current is None and still_water is not None:
            return np.array(still_water(xx[2], xx[3], xx[4], xx[5], tau[0], tau[1], d_1, d_2, *P))
        if current is None:
            c_x = c_y = cd_x = cd_y = zero
        else:
            c0, cd, t0 = current
            c_x, c_y = c0[0] + cd[0] * (tt - t0), c0[1] + cd[1] * (tt - t0)
            cd_x, cd_y = cd[0], cd[1]
        return np.array(kernel(xx[2], xx[3], xx[4], xx[5], tau[0], tau[1], d_1, d_2, c_x, c_y, cd_x, cd_y, *P))

    k1 = f(t, x)
    k2 = f(t + 0.5 * dt, x + (0.5 * dt) * k1)
    k3 = f(t + 0.5 * dt, x + (0.5 * dt) * k2)
    k4 = f(t + dt, x + dt * k3)
    return x + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def _acc_update(acc: np.ndarray, idx: np.ndarray, t: float, e: np.ndarray, r: np.ndarray,
                band: float, ss_start: float, e_s: np.ndarray, e_n: np.ndarray, head: np.ndarray) -> None:
    """Online metric accumulators of elements ``idx`` for a logged sample at ``t`` (numpy loop).

    ``e_s, e_n`` the path-frame errors (m), ``head = 1 - cos(psi - gamma_p)``.
    """
    F = {name: j for j, name in enumerate(ACC_FIELDS)}
    a = acc[idx]
    fin = np.isfinite(e)
    has_prev = fin & (a[:, F["n_finite"]] > 0)
    pt, pe = a[:, F["prev_t"]], a[:, F["prev_e"]]
    h = t - pt
    a[:, F["iae"]] += np.where(has_prev, 0.5 * (e + pe) * h, 0.0)
    a[:, F["ise"]] += np.where(has_prev, 0.5 * (e * e + pe * pe) * h, 0.0)
    a[:, F["itae"]] += np.where(has_prev, 0.5 * (t * e + pt * pe) * h, 0.0)
    a[:, F["prev_t"]] = np.where(fin, t, pt)
    a[:, F["prev_e"]] = np.where(fin, e, pe)
    a[:, F["n_finite"]] += fin
    a[:, F["max_e"]] = np.where(fin, np.fmax(a[:, F["max_e"]], e), a[:, F["max_e"]])
    ss = fin & (t >= ss_start)
    a[:, F["ss_n"]] += ss
    a[:, F["ss_sum_e2"]] += np.where(ss, e * e, 0.0)
    a[:, F["ss_max_e"]] = np.where(ss, np.fmax(a[:, F["ss_max_e"]], e), a[:, F["ss_max_e"]])
    a[:, F["ss_max_r"]] = np.where(ss, np.fmax(a[:, F["ss_max_r"]], np.abs(r)), a[:, F["ss_max_r"]])
    for pre, v in (("ct", e_n), ("at", e_s)):
        a[:, F[f"{pre}_s2"]] += np.where(fin, v * v, 0.0)
        a[:, F[f"{pre}_max"]] = np.where(fin, np.fmax(a[:, F[f"{pre}_max"]], np.abs(v)), a[:, F[f"{pre}_max"]])
        a[:, F[f"ss_{pre}_s2"]] += np.where(ss, v * v, 0.0)
        a[:, F[f"ss_{pre}_max"]] = np.where(ss, np.fmax(a[:, F[f"ss_{pre}_max"]], np.abs(v)),
                                            a[:, F[f"ss_{pre}_max"]])
    a[:, F["ss_head"]] += np.where(ss, head, 0.0)
    outside = ~(np.abs(e) <= band)
    pending = a[:, F["pending"]] > 0
    a[:, F["settle_t"]] = np.where(outside, np.nan, np.where(pending, t, a[:, F["settle_t"]]))
    a[:, F["pending"]] = outside
    a[:, F["last_t"]] = t
    acc[idx] = a


def _allocated(plant: Plant, tau: np.ndarray, u: np.ndarray, P: np.ndarray) -> np.ndarray:
    """The plant's inputs that realise the command ``tau`` (2, B) at surge speed ``u`` (B,)."""
    if plant.allocate is None:
        return tau
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        return np.array(np.broadcast_arrays(*plant.allocate(tau[0], tau[1], u, *P)))


def _measured(inp: BatchInput, x: np.ndarray, k: int, estimate=None) -> np.ndarray:
    """What the law sees at control sample ``k`` (6, B): the true state ``x``, the velocity through the water in
    the slots of ``u, v`` for a law that measures it (in a current), plus the noise row ``N[:, k]``; with
    navigation (``estimate`` the position estimate ``(p_x, p_y)``, m) the estimate in the slots of ``x, y`` and
    the run's biases on ``psi, r``."""
    if inp.water and inp.C is not None:
        u_r, v_r = water_velocity(x[2], x[3], x[4], inp.C[:, k, 0], inp.C[:, k, 1])
        x = np.array([x[0], x[1], x[2], u_r, v_r, x[5]])
    seen = x if inp.N is None else np.array(measure(*x, *inp.N[:, k, :].T))
    if estimate is None:
        return seen
    NB = inp.nav.NB
    return np.array([estimate[0], estimate[1], seen[2] + NB[:, 0], seen[3], seen[4], seen[5] + NB[:, 1]])




def _applied_forces(plant: Plant, x: np.ndarray, a: np.ndarray, P: np.ndarray) -> np.ndarray:
    """``(tau_u, tau_r, tau_v)`` (3, B) that the applied inputs ``a`` exert at the state ``x``."""
    if plant.forces is None:
        return np.stack([a[0], a[1], np.zeros_like(a[0])])
    with np.errstate(invalid="ignore", over="ignore"):
        return np.array(np.broadcast_arrays(*plant.forces(x[3], x[4], x[5], a[0], a[1], *P)))


def _call_law(controller, t: float, seen, ref, z, active, out, messages: list[str], call_times: list[float],
              samples_seen) -> Any:
    """``controller.compute`` on the batch at a sample, timed (per running element, into ``call_times``).

    ``None`` when the law raised: a law that raises is a result, not a crash;
    every running element then ends ``error`` at ``t`` with the exception as
    its message (the numpy and hybrid loops alike).
    """
    try:
        c0 = time.perf_counter()
        co = controller.compute(t, seen, ref, z)
        call_times.append((time.perf_counter() - c0) / max(1, int(np.count_nonzero(active))))
        samples_seen += active
        return co
    except Exception as exc:  # noqa: BLE001
        for i in np.flatnonzero(active):
            out.code[i], out.t_end[i] = CODE_ERROR, t
            messages[i] = f"{type(exc).__name__}: {exc} at t = {t:.3f} s"
        return None


def _compute_times(out, call_times: list[float], samples_seen) -> None:
    """Each run's ``(median, max)`` law time per sample (s) over the samples it took part in."""
    times = np.asarray(call_times)
    for i in range(len(samples_seen)):
        mine = times[:samples_seen[i]]
        if len(mine):
            out.compute_time[i] = (float(np.median(mine)), float(mine.max()))


def run_numpy(controller, inp: BatchInput) -> BatchOutput:
    """The lockstep numpy loop; calls ``controller.compute(t, x_measured, ref, z)`` at each sample of the law."""
    out = _allocate(inp)
    B, Tc, dt, m, hold = inp.B, inp.Tc, inp.dt, inp.m, inp.hold
    R, D, P, AC, N, C, plant = inp.R, inp.D, inp.P, inp.AC, inp.N, inp.C, inp.plant
    Ts = hold * Tc  # the law's sample period (s): its integrators advance by Ts z_dot per sample
    x = inp.X0.copy()
    z = inp.Z0.copy()
    applied = np.zeros((2, B))  # actuator state: the applied inputs, zero at t = 0
    limit = np.full((2, 1), np.inf) if AC is None else AC[0:2]
    sig_names = tuple(controller.signal_names)
    active = np.ones(B, dtype=bool)
    tv = np.zeros((2, B))
    peak = np.zeros((2, B))
    sq = np.zeros((2, B))
    absint = np.zeros((2, B))
    sat_n = np.zeros((2, B))
    steps = np.zeros(B)
    tau_prev = None
    messages: list[str] = [""] * B
    co = alloc = None
    call_times: list[float] = []  # the law's wall time per sample, per run in the batch (s)
    samples_seen = np.zeros(B, dtype=np.int64)  # samples each run took part in (runs only ever stop)
    if inp.metrics is not None:
        band, ss_window = inp.metrics
        ss_start = inp.duration - ss_window - 1e-9
    envelope = plant.envelope  # (u_min, t_stall) or None
    n_below = np.zeros(B)  # consecutive control samples with the surge through the water below u_min
    nav = inp.nav
    if nav is not None:  # the navigation layer (bench.sim.navigation): estimate, variance, ring buffers
        fe, dl, Rf, g2, qT, s0 = nav.scalars
        fe, dl = int(fe), int(dl)
        nb = dl + 1
        px, py, sv = x[0] + nav.NB[:, 2], x[1] + nav.NB[:, 3], np.full(B, s0)
        bx, by, ex, ey = (np.zeros((nb, B)) for _ in range(4))
        dr = np.zeros((3, B))  # the last sample's sensors: psi_m, u_m, v_m
    for k in range(inp.n_ctrl + 1):
        t = k * Tc
        ref = np.array(reference_kernel(t, *R))
        sample = k % hold == 0
        if nav is not None:
            if k > 0:
                px, py = dead_reckon(px, py, dr[0], dr[1], dr[2], Tc)
                sv = sv + qT
            jb = k % nb
            bx[jb], by[jb], ex[jb], ey[jb] = x[0], x[1], px, py
            if fe > 0 and k % fe == 0 and k >= dl:
                jj = (k - dl) % nb
                fdx, fdy, sv = fix_update(sv, bx[jj] + nav.ND[:, k, 0] - ex[jj], by[jj] + nav.ND[:, k, 1] - ey[jj],
                                          Rf, g2)
                px, py, ex, ey = px + fdx, py + fdy, ex + fdx, ey + fdy
            nz = N[:, k, :].T if N is not None else np.zeros((6, B))
            dr = np.array([x[2] + nav.NB[:, 0] + nz[2], x[3] + nz[3], x[4] + nz[4]])
        if sample:  # the law is sampled; between samples its output is held
            seen = _measured(inp, x, k, None if nav is None else (px, py))  # what the controller sees
            co = _call_law(controller, t, seen, ref, z, active, out, messages, call_times, samples_seen)
            if co is None:
                active[:] = False
                break
            alloc = _allocated(plant, co.tau, allocation_surge(controller, co, seen), P)  # the plant's inputs
        tau = co.tau  # the command
        if AC is None:
            a1 = alloc
        else:  # applied over the first plant step (computed for a stopping run too: it is logged)
            with np.errstate(invalid="ignore", over="ignore"):
                a1 = np.array(actuators_step(applied[0], applied[1], alloc[0], alloc[1], dt, *AC))
        err = np.hypot(x[0] - ref[0], x[1] - ref[1])
        singular = co.singular if (sample and co.singular is not None) else np.zeros(B, dtype=bool)
        x_fin = np.all(np.isfinite(x), axis=0)
        tau_fin = np.all(np.isfinite(tau), axis=0) & np.all(np.isfinite(alloc), axis=0)
        finite = x_fin & (tau_fin | singular)
        sing_now = singular & active
        bad = active & ~sing_now & (~finite | ~(err <= inp.error_bound))
        stop = sing_now | bad
        out.code[sing_now] = CODE_SINGULAR
        out.code[bad] = np.where(~x_fin[bad] | ~tau_fin[bad], CODE_NONFINITE, CODE_BOUND)
        if envelope is not None:  # the flight envelope, after singular and diverged
            u_r = x[3] if C is None else water_velocity(x[2], x[3], x[4], C[:, k, 0], C[:, k, 1])[0]
            n_below = np.where(u_r < envelope[0], n_below + 1.0, 0.0)
            rev = active & ~stop & (u_r < 0.0)
            stall = active & ~stop & ~rev & (n_below * Tc > envelope[1] + 1e-9)
            out.code[rev] = CODE_REVERSED
            out.code[stall] = CODE_STALLED
            stop = stop | rev | stall
        out.t_end[stop] = t
        out.err_stop[stop] = err[stop]
        log_now = active & ((k % inp.log_every == 0) | stop)
        last_now = active & (stop | (k == inp.n_ctrl))
        if np.any(log_now | last_now):
            d_1, d_2 = disturbance_kernel(t, D)
            forces = _applied_forces(plant, x, a1, P)
            extra = () if plant.direct else (*alloc, *a1, forces[2])
            if plant.power is not None:  # the propulsion power the applied inputs draw (W)
                with np.errstate(invalid="ignore", over="ignore"):
                    extra = (*extra, np.broadcast_to(plant.power(x[3], x[4], x[5], a1[0], a1[1], *P), (B,)))
            if nav is not None:
                extra = (*extra, px, py, dr[0], np.hypot(px - x[0], py - x[1]))
            row = np.stack(np.broadcast_arrays(
                np.full(B, t), *x, forces[0], forces[1], *tau, ref[0], ref[1], d_1, d_2, *extra,
                *(np.asarray(co.signals[s], dtype=float) for s in sig_names),
            ))  # (n_columns, B)
            out.last[last_now] = row[:, last_now].T
            idx = np.flatnonzero(log_now)
            if len(idx):
                if out.trace is not None:
                    out.trace[idx, :, out.n_rows[idx]] = row[:, idx].T
                if out.acc is not None:
                    dx = row[_COL["x"], idx] - row[_COL["x_d"], idx]
                    dy = row[_COL["y"], idx] - row[_COL["y_d"], idx]
                    e_row = np.hypot(dx, dy)
                    gam = np.arctan2(ref[3][idx] if np.ndim(ref[3]) else ref[3], ref[2][idx] if np.ndim(ref[2])
                                     else ref[2])
                    cg, sg = np.cos(gam), np.sin(gam)
                    head = 1.0 - np.cos(row[_COL["psi"], idx] - gam)
                    _acc_update(out.acc, idx, t, e_row, row[_COL["r"], idx], band, ss_start, cg * dx + sg * dy,
                                -sg * dx + cg * dy, head)
                out.n_rows[idx] += 1
        active &= ~stop
        if k == inp.n_ctrl or not np.any(active):
            break
        # control-grid statistics over [t, t + Tc) for the runs still going
        a = active
        tau_a = np.where(a, tau, 0.0)
        alloc_a = np.where(a, alloc, 0.0)
        if tau_prev is not None:
            tv += np.where(a, np.abs(tau_a - tau_prev), 0.0)
        tau_prev = tau_a
        peak = np.maximum(peak, np.abs(tau_a))
        sq += tau_a * tau_a * Tc
        absint += np.abs(tau_a) * Tc
        sat_n += np.abs(alloc_a) > limit
        steps += a
        # advance: zero-order hold of the command over m RK4 steps, integrators on the law's grid
        current = None if C is None else (C[:, k, :].T, (C[:, k + 1, :] - C[:, k, :]).T / Tc, t)
        xn = x
        if AC is None:
            for j in range(m):
                xn = rk4_step(xn, t + j * dt, dt, alloc_a, P, D, plant.kernel, current, plant.still_water)
        else:
            ap = np.where(a, a1, 0.0)
            for j in range(m):
                if j > 0:
                    ap = np.array(actuators_step(ap[0], ap[1], alloc_a[0], alloc_a[1], dt, *AC))
                xn = rk4_step(xn, t + j * dt, dt, ap, P, D, plant.kernel, current, plant.still_water)
            applied = np.where(a, ap, applied)
        x = np.where(a, xn, x)
        if sample:
            z = np.where(a, z + Ts * co.z_dot, z)
    out.stats[:] = np.concatenate([tv, peak, sq, absint, sat_n, steps[None, :]]).T  # STATS_FIELDS order
    out.error_message = messages
    out.engine = "numpy"
    _compute_times(out, call_times, samples_seen)
    return out


# ---------------------------------------------------------------------------
# the compiled loop (controllers with a kernel; element by element), built by bench.sim.compiled
# ---------------------------------------------------------------------------

def run_numba(controller, inp: BatchInput, threads: int | None = None) -> BatchOutput:
    """The compiled loop (``controller`` must define ``kernel``); ``threads`` numba threads (default all)."""
    B = inp.B
    A = _kernel_args(controller, B)
    loops = compiled_loop(controller, A.shape[0], inp.plant, inp.P.shape[0], inp.water)
    out = _allocate(inp)
    _dispatch(loops, _loop_args(inp, out, A), B, threads)
    out.error_message = None
    out.engine = "numba"
    return out


#: Plant steps per segment (B x hold x m) below which :func:`run_hybrid` runs its segments on one thread.
HYBRID_PARALLEL_STEPS = 50_000


def run_hybrid(controller, inp: BatchInput, threads: int | None = None) -> BatchOutput:
    """A ``compute()`` law (no elementwise kernel) in the compiled loop: the law in Python, the rest compiled.

    The semantics of :func:`run_numpy`, the speed of the compiled plant. At
    each sample ``k`` of the law (every ``hold`` control periods) this
    function measures the state, calls ``controller.compute`` on the batch
    and advances its integrators; the compiled loop
    (:func:`compiled_external_loop`) then runs every element over the control
    periods ``[k, k + hold)`` with the law's output held, from the state the
    last segment left (``S``): allocation, actuators, RK4 plant steps, the
    end-of-run rules, logging, statistics and online metrics, exactly as
    :func:`run_numba` does for a compiled law. A law that raises ends every
    running element ``error`` at that sample, as in :func:`run_numpy`.
    """
    B, Tc, hold, n_ctrl = inp.B, inp.Tc, inp.hold, inp.n_ctrl
    sig_names = tuple(controller.signal_names)
    ns = len(sig_names)
    nav = inp.nav
    loops = compiled_external_loop(inp.plant, inp.P.shape[0])
    out = _allocate(inp)
    # with navigation the loop draws the dead reckoning's sensor noise: it gets the noise (its measurement of the
    # law's state is unused, the law's output comes in O)
    args = _loop_args(inp, out, np.zeros((0, B)), measure_in_loop=nav is not None)
    # the state a segment resumes from (loop_template: columns 0-10; with navigation 11-17 and its ring buffers)
    S = np.zeros((B, 11 if nav is None else 18 + 4 * (nav.delay + 1)))
    S[:, :6] = inp.X0.T
    O = np.zeros((B, 4 + ns))  # tau_u, tau_r, the signals, singular, the surge the allocation divides by
    args[-3:] = [True, S, O]
    z = np.asarray(inp.Z0, dtype=float).copy()
    Ts = hold * Tc
    ref_at, R = jit_function(reference_batch), np.ascontiguousarray(inp.R, dtype=float)  # the law's reference
    messages: list[str] = [""] * B
    call_times: list[float] = []
    samples_seen = np.zeros(B, dtype=np.int64)
    # Handing a segment to numba's threads costs ~5 ms of synchronisation (measured on 2 cores): worth it only
    # when a segment holds enough plant steps (at ~0.25 us each) to spread
    if B * hold * inp.m < HYBRID_PARALLEL_STEPS:
        threads = 1
    if nav is not None:  # sample 0's navigation alone (the segment [0, 0)): the estimate the law first sees
        args[-5:-3] = [0, 0]
        _dispatch(loops, args, B, 1)
    for k0 in range(0, n_ctrl + 1, hold):
        active = out.code == 0
        if not active.any():
            break
        t = k0 * Tc
        seen = _measured(inp, S[:, :6].T, k0, None if nav is None else (S[:, 11], S[:, 12]))
        ref = ref_at(t, R)
        co = _call_law(controller, t, seen, ref, z, active, out, messages, call_times, samples_seen)
        if co is None:
            break
        O[:, 0:2] = np.asarray(co.tau, dtype=float).T
        for j, name in enumerate(sig_names):
            O[:, 2 + j] = np.broadcast_to(np.asarray(co.signals[name], dtype=float), (B,))
        O[:, 2 + ns] = 0.0 if co.singular is None else np.asarray(co.singular, dtype=bool)
        O[:, 3 + ns] = allocation_surge(controller, co, seen)  # the surge the allocation divides by
        args[-5:-3] = [k0, min(k0 + hold, n_ctrl + 1)]
        _dispatch(loops, args, B, threads)
        z = np.where(out.code == 0, z + Ts * co.z_dot, z)  # forward Euler over the law's period
    out.error_message = messages
    out.engine = "hybrid"
    _compute_times(out, call_times, samples_seen)
    return out
