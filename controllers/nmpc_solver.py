"""The NMPC's compiled solver: one numba call per sample solves every due batch element's (M1)-(M7).

References
----------
M. Diehl, H. G. Bock, J. P. Schloeder, "A real-time iteration scheme for nonlinear
optimization in optimal feedback control", SIAM J. Control Optim. 43(5), 2005 (the
Gauss-Newton SQP on multiple shooting, warm-started from the shifted solution).
D. Goldfarb, A. Idnani, "A numerically stable dual method for solving strictly
convex quadratic programs", Math. Programming 27, 1983 (the QP: a dual active set
from the unconstrained minimum, the factors ``J = L^-T Q``, ``R`` kept by Givens
rotations). The labels (M1)-(M8) are :mod:`bench.controllers.nmpc`'s (``docs/peers.md``).

What is compiled and why this route. :mod:`bench.controllers.nmpc` used to solve each due
element from Python: the CasADi-generated condensing function through ``ctypes`` and
CasADi's ``qpoases`` per element, ~1.4 ms per solve of which most was call overhead.
Here the whole Gauss-Newton SQP is numba code, written by hand from the same
formulation, and :func:`solve_batch` runs it over all due elements in one call:

- (M3)'s RK4 of the nominal model (E1) and its forward sensitivities ``(A_k, B_k) =
  d x_{k+1} / d (x_k, tau_k)`` through the four stages (the model's Jacobian written
  out: :func:`model_jacobian`). Checked against CasADi's AD of the same function on
  random points (``tests/test_nmpc_solver.py``).
- The condensing of :func:`bench.controllers.nmpc_codegen.build_qp_function`: ``G_k = A_k G_{k-1} +
  [0 .. B_k .. 0]``, ``gamma_k = A_k gamma_{k-1} + F_k - x_k`` (the gaps close in the
  linearisation), and the Gauss-Newton Hessian ``H = J^T J``, gradient ``J^T r``
  accumulated row class by row class (each state residual of (M1) reads one row of
  ``G_k``; (M2)'s rows are a band), only on ``G_k``'s non-zero columns ``< 2k + 2``.
- The QP (M6) in ``dtau`` (2N), :func:`bench.controllers.nmpc_qp.qp_solve`: Goldfarb-Idnani's dual active set on the two-
  sided rows (M4) ``lb <= dtau <= ub`` and (M5) ``lo <= dtau_k - dtau_{k-1} <= hi``
  (the first interval's rate row is a box on ``dtau_0``: intersected with (M4)'s).
  Why this method: ``H`` is positive definite (``r_tau > 0``), the problem has 40
  variables and at most 78 rows, each row's normal has one or two non-zeros, and the
  method needs no feasible start: it starts from the unconstrained minimum (the
  Cholesky solve of the unbounded case, which it is when no row binds) and adds the
  most violated row until none is. The QP is always feasible here (``tau_k =
  tau_prev`` clipped to the box meets every row), so a failure means a numerical
  breakdown (non-finite data, a lost factorisation): status 2, as before.

Solve time: each element's SQP is timed inside the compiled loop with libc's
``clock_gettime(CLOCK_MONOTONIC)`` (declared in the generated IR, so the function
caches on disk; Linux only, elsewhere the times read 0), the same span the Python
path timed (the iterations, not the reference sampling and the shift).
"""

from __future__ import annotations

import math
import sys

import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

from bench.controllers.nmpc_qp import qp_solve

__all__ = ["condense", "model_jacobian", "qp_solve", "rk4_sensitivities", "solve_batch"]

# --- a monotonic clock in nopython code: libc's clock_gettime, declared in the IR (so numba can cache it) -------
_LINUX = sys.platform.startswith("linux")  # struct timespec = two int64 on 64-bit Linux


@intrinsic
def _clock_ns(typingctx, clock_id):
    """Nanoseconds of clock ``clock_id`` (1 CLOCK_MONOTONIC, 3 CLOCK_THREAD_CPUTIME_ID); 0 off Linux."""
    def codegen(context, builder, signature, args):
        i64, i32 = ir.IntType(64), ir.IntType(32)
        if not _LINUX:
            return ir.Constant(i64, 0)
        ts_t = ir.ArrayType(i64, 2)
        fn = cgutils.get_or_insert_function(builder.module, ir.FunctionType(i32, [i32, ts_t.as_pointer()]),
                                            "clock_gettime")
        ts = cgutils.alloca_once(builder, ts_t)
        builder.call(fn, [builder.trunc(args[0], i32), ts])
        sec = builder.load(builder.gep(ts, [ir.Constant(i32, 0), ir.Constant(i32, 0)]))
        nsec = builder.load(builder.gep(ts, [ir.Constant(i32, 0), ir.Constant(i32, 1)]))
        return builder.add(builder.mul(sec, ir.Constant(i64, 1_000_000_000)), nsec)

    return types.int64(types.int64), codegen


@numba.njit(cache=True)
def _now(clock: int = 1) -> float:
    """Seconds of clock ``clock`` (1: monotonic wall clock, 3: this thread's CPU time)."""
    return 1e-9 * _clock_ns(clock)


# ---------------------------------------------------------------------------
# the model (E1), its Jacobian, RK4 with sensitivities (M3)
# ---------------------------------------------------------------------------
@numba.njit(cache=True)
def model_rhs(x, tau, d, c, out):
    """(E1): eqs (1), (2), (36) in the current ``(d_0, d_1)``; :func:`bench.controllers.nmpc_codegen.build_qp_function`'s
    ``f``."""
    M_1, M_2, M_3, X_u, Y_v, N_r, a_12, a_13, a_23 = c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7], c[8]
    psi, u, v, r = x[2], x[3], x[4], x[5]
    cp, sp = math.cos(psi), math.sin(psi)
    u_c, v_c = cp * d[0] + sp * d[1], -sp * d[0] + cp * d[1]
    u_r, v_r = u - u_c, v - v_c
    out[0] = u * cp - v * sp
    out[1] = u * sp + v * cp
    out[2] = r
    out[3] = M_1 * (X_u * u_r + a_23 * v_r * r + tau[0]) + d[2] + r * v_c
    out[4] = M_2 * (Y_v * v_r + a_13 * u_r * r) - r * u_c
    out[5] = M_3 * (N_r * r + a_12 * u_r * v_r + tau[1]) + d[3]


@numba.njit(cache=True)
def model_jacobian(x, d, c, Jx):
    """``d f / d x`` (6, 6) of :func:`model_rhs` into ``Jx`` (``d f / d tau``: ``M_1`` at (3, 0), ``M_3`` at (5, 1))."""
    M_1, M_2, M_3, X_u, Y_v, N_r, a_12, a_13, a_23 = c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7], c[8]
    psi, u, v, r = x[2], x[3], x[4], x[5]
    cp, sp = math.cos(psi), math.sin(psi)
    u_c, v_c = cp * d[0] + sp * d[1], -sp * d[0] + cp * d[1]
    u_r, v_r = u - u_c, v - v_c
    Jx[:, :] = 0.0
    Jx[0, 2], Jx[0, 3], Jx[0, 4] = -u * sp - v * cp, cp, -sp
    Jx[1, 2], Jx[1, 3], Jx[1, 4] = u * cp - v * sp, sp, cp
    Jx[2, 5] = 1.0
    # d u_c / d psi = v_c, d v_c / d psi = -u_c: d u_r / d psi = -v_c, d v_r / d psi = u_c
    Jx[3, 2] = M_1 * (-X_u * v_c + a_23 * r * u_c) - r * u_c
    Jx[3, 3], Jx[3, 4], Jx[3, 5] = M_1 * X_u, M_1 * a_23 * r, M_1 * a_23 * v_r + v_c
    Jx[4, 2] = M_2 * (Y_v * u_c - a_13 * r * v_c) - r * v_c
    Jx[4, 3], Jx[4, 4], Jx[4, 5] = M_2 * a_13 * r, M_2 * Y_v, M_2 * a_13 * u_r - u_c
    Jx[5, 2] = M_3 * a_12 * (u_r * u_c - v_c * v_r)
    Jx[5, 3], Jx[5, 4], Jx[5, 5] = M_3 * a_12 * v_r, M_3 * a_12 * u_r, M_3 * N_r


@numba.njit(cache=True)
def rk4_sensitivities(x, tau, d, c, h, xn, A, B, ws=None):
    """One RK4 step (M3) of length ``h`` from ``x`` (6,) with ``tau`` (2,) into ``xn``; ``A = d xn / d x`` (6, 6),
    ``B = d xn / d tau`` (6, 2): the stages' sensitivities propagated forward (exact for the discrete map).
    ``ws``: a scratch array of at least 300 floats (allocated when None)."""
    if ws is None:
        ws = np.empty(300)
    k = ws[0:24].reshape((4, 6))
    xi = ws[24:30]
    Jx = ws[30:66].reshape((6, 6))
    Dxi = ws[66:114].reshape((6, 8))  # d x_i / d (x, tau): identity plus the previous stage
    Sp = ws[114:162].reshape((6, 8))  # d k_i / d (x, tau) of the previous stage
    acc = ws[162:210].reshape((6, 8))  # the weighted sum of the stages' sensitivities
    coef = (0.0, 0.5 * h, 0.5 * h, h)
    wgt = (1.0, 2.0, 2.0, 1.0)
    acc[:, :] = 0.0
    for i in range(4):
        ci = coef[i]
        for a in range(6):
            xi[a] = x[a] + (ci * k[i - 1, a] if i > 0 else 0.0)
        model_rhs(xi, tau, d, c, k[i])
        model_jacobian(xi, d, c, Jx)
        if i == 0:  # D x_0 = [I 0]: the stage's sensitivity is the Jacobian itself
            for a in range(6):
                for b in range(6):
                    Sp[a, b] = Jx[a, b]
                Sp[a, 6] = 0.0
                Sp[a, 7] = 0.0
        else:
            for e in range(2, 6):  # f does not depend on the position: only rows 2..5 of D x_i are needed
                for b in range(8):
                    Dxi[e, b] = ci * Sp[e, b] + (1.0 if e == b else 0.0)
            for a in range(6):
                for b in range(8):
                    s = 0.0
                    for e in range(2, 6):
                        s += Jx[a, e] * Dxi[e, b]
                    Sp[a, b] = s
        Sp[3, 6] += c[0]
        Sp[5, 7] += c[2]
        wi = wgt[i]
        for a in range(6):
            for b in range(8):
                acc[a, b] += wi * Sp[a, b]
    w = h / 6.0
    for a in range(6):
        xn[a] = x[a] + w * (k[0, a] + 2.0 * k[1, a] + 2.0 * k[2, a] + k[3, a])
        for b in range(6):
            A[a, b] = w * acc[a, b] + (1.0 if a == b else 0.0)
        B[a, 0] = w * acc[a, 6]
        B[a, 1] = w * acc[a, 7]


@numba.njit(cache=True)
def rollout(x0, tau, d, c, h, X):
    """The nodes ``X`` (N, 6) of (M3) from ``x0`` with the inputs ``tau`` (N, 2) held ``h`` s each."""
    f = np.empty(6)
    xs = x0.copy()
    k = np.empty((4, 6))
    xi = np.empty(6)
    coef = (0.0, 0.5 * h, 0.5 * h, h)
    for n in range(X.shape[0]):
        for i in range(4):
            for a in range(6):
                xi[a] = xs[a] + (coef[i] * k[i - 1, a] if i > 0 else 0.0)
            model_rhs(xi, tau[n], d, c, f)
            k[i, :] = f
        for a in range(6):
            xs[a] = xs[a] + h / 6.0 * (k[0, a] + 2.0 * k[1, a] + 2.0 * k[2, a] + k[3, a])
        X[n, :] = xs


# ---------------------------------------------------------------------------
# the condensed Gauss-Newton QP (M1)-(M3), (M6)
# ---------------------------------------------------------------------------
@numba.njit(cache=True)
def condense(U, X, x0, tp, d, R, W, c, h, H, g, G, gam, ws=None):
    """:func:`bench.controllers.nmpc_codegen.build_qp_function`'s ``H`` (2N, 2N), ``g`` (2N), ``Gamma`` as ``G`` (N, 6, 2N),
    ``gamma`` as ``gam`` (N, 6) at ``w = (U (N, 2), X (N, 6))``, ``p = (x0, tp, d, R (N, 8), W (9))``."""
    N = U.shape[0]
    n = 2 * N
    q_pos, q_head, q_u, q_r, r_tau, r_dtau, q_term, u_min, q_umin = W[0], W[1], W[2], W[3], W[4], W[5], W[6], W[7], \
        W[8]
    H[:, :] = 0.0
    g[:] = 0.0
    if ws is None:
        ws = np.empty(354 + 5 * n)
    A = ws[0:36].reshape((6, 6))
    Bm = ws[36:48].reshape((6, 2))
    F = ws[48:54]
    rk_ws = ws[54:354]
    rowbuf = ws[354:354 + 5 * n].reshape((5, n))
    ch = math.sqrt(q_head / 2.0)
    su, sr, sm = math.sqrt(q_u), math.sqrt(q_r), math.sqrt(q_umin)
    rows = (0, 1, 2, 3, 5)
    alpha = np.empty(5)  # the squared weight of each state row of G_k in H
    beta = np.empty(5)  # the linearised residuals' weighted sum per row in g
    for k in range(N):
        xp = x0 if k == 0 else X[k - 1]
        rk4_sensitivities(xp, U[k], d, c, h, F, A, Bm, rk_ws)
        m = 2 * k + 2  # G_k's non-zero columns
        for a in range(6):
            Gk = G[k, a]
            for j in range(m - 2):
                Gk[j] = 0.0
            for e in range(6):
                ae = A[a, e]
                if ae != 0.0:
                    Gp = G[k - 1, e]
                    for j in range(m - 2):
                        Gk[j] += ae * Gp[j]
            G[k, a, m - 2] = Bm[a, 0]
            G[k, a, m - 1] = Bm[a, 1]
            for j in range(m, n):
                G[k, a, j] = 0.0
            s = F[a] - X[k, a]
            if k > 0:
                for e in range(6):
                    s += A[a, e] * gam[k - 1, e]
            gam[k, a] = s
        xk, Rk = X[k], R[k]
        wpos = math.sqrt(q_pos * (q_term if k == N - 1 else 1.0))
        cp, sp = math.cos(xk[2]), math.sin(xk[2])
        # the residuals (M1) at x_k and their linearisation r + J_x gamma_k, grouped by the row of G_k they read
        r0 = wpos * (xk[0] - Rk[0]) + wpos * gam[k, 0]
        r1 = wpos * (xk[1] - Rk[1]) + wpos * gam[k, 1]
        j2, j3 = -ch * sp, ch * cp
        r2 = ch * (cp - Rk[2]) + j2 * gam[k, 2]
        r3 = ch * (sp - Rk[3]) + j3 * gam[k, 2]
        r4 = su * (xk[3] - Rk[4]) + su * gam[k, 3]
        r5 = sr * (xk[5] - Rk[5]) + sr * gam[k, 5]
        below = xk[3] - u_min < 0.0
        j6 = sm if below else 0.0
        r6 = (sm * (xk[3] - u_min) if below else 0.0) + j6 * gam[k, 3]
        alpha[0], beta[0] = wpos * wpos, wpos * r0
        alpha[1], beta[1] = wpos * wpos, wpos * r1
        alpha[2], beta[2] = j2 * j2 + j3 * j3, j2 * r2 + j3 * r3
        alpha[3], beta[3] = su * su + j6 * j6, su * r4 + j6 * r6
        alpha[4], beta[4] = sr * sr, sr * r5
        for q in range(5):
            src = G[k, rows[q]]
            for j in range(m):
                rowbuf[q, j] = src[j]
        for i in range(m):
            g0, g1, g2, g3, g4 = rowbuf[0, i], rowbuf[1, i], rowbuf[2, i], rowbuf[3, i], rowbuf[4, i]
            g[i] += g0 * beta[0] + g1 * beta[1] + g2 * beta[2] + g3 * beta[3] + g4 * beta[4]
            a0, a1, a2, a3, a4 = alpha[0] * g0, alpha[1] * g1, alpha[2] * g2, alpha[3] * g3, alpha[4] * g4
            Hi = H[i]
            for j in range(i, m):
                Hi[j] += a0 * rowbuf[0, j] + a1 * rowbuf[1, j] + a2 * rowbuf[2, j] + a3 * rowbuf[3, j] \
                    + a4 * rowbuf[4, j]
        # (M2): r_tau |tau_k - tau_s,k|^2 + r_dtau |tau_k - tau_{k-1}|^2 (tau_{-1} = tau_prev)
        for j in range(2):
            i = 2 * k + j
            H[i, i] += r_tau + r_dtau
            g[i] += r_tau * (U[k, j] - Rk[6 + j])
            inc = U[k, j] - (tp[j] if k == 0 else U[k - 1, j])
            g[i] += r_dtau * inc
            if k > 0:
                H[i - 2, i - 2] += r_dtau
                H[i - 2, i] -= r_dtau
                g[i - 2] -= r_dtau * inc
    for i in range(n):
        for j in range(i):
            H[i, j] = H[j, i]


# ---------------------------------------------------------------------------
# the batch: every due element's sample in one call
# ---------------------------------------------------------------------------
@numba.njit(cache=True, nogil=True)  # sweep threads run their batches' NMPCs in parallel
def solve_batch(x0, d, tp, U, X, has_plan, elapsed, refs, tau_max, rate, W, c, T_s, dt_first, max_iter, step_tol,
                tau, status, iters, solve_time, clock=1):
    """One sample of the NMPC (M6)-(M7) for each of the ``K`` due elements.

    In: ``x0`` (K, 6), ``d`` (K, 4) the estimate; ``tp`` (K, 2) the held command; ``U`` (K, N, 2), ``X`` (K, N, 6)
    the previous plans (where ``has_plan``; elapsed ``elapsed`` (K,) s since); ``refs`` (K, N, 8) the nodes'
    references and trims (M8), the trim inputs within (M4); ``tau_max``, ``rate`` (K, 2) the bounds (M4)-(M5)
    (inf: none); the weights ``W`` (9,), the model ``c`` (9,). Out: ``U``, ``X`` the new plans (a failed QP
    leaves the shifted plan there), ``tau`` (K, 2) the command (the first input clipped to (M4)-(M5)),
    ``status`` (0 converged, 1 iteration limit, 2 QP failed), ``iters``, ``solve_time`` (s; ``clock`` 1: wall
    clock, as the Python path's ``perf_counter``; 3: the thread's CPU time, for measurements on a shared machine).
    """
    K, N = U.shape[0], U.shape[1]
    n = 2 * N
    H = np.empty((n, n))
    g = np.empty(n)
    G = np.zeros((N, 6, n))
    gam = np.empty((N, 6))
    dtau = np.empty(n)
    lb, ub, lo, hi = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    Uk, Xk = np.empty((N, 2)), np.empty((N, 6))
    nodes = np.empty((N + 1, 6))
    tp_box = np.empty(2)
    ws = np.empty(354 + 5 * n)
    for e in range(K):
        # (M7): the previous solution shifted by the elapsed time (else a rollout of zero inputs)
        if has_plan[e] and math.isfinite(elapsed[e]):
            nodes[0] = x0[e]
            nodes[1:] = X[e]
            for k in range(N):
                idx = min((elapsed[e] + T_s * (k + 1)) / T_s, float(N))
                lo_k = min(int(math.floor(idx)), N - 1)
                fr = idx - lo_k
                for a in range(6):
                    Xk[k, a] = nodes[lo_k, a] + fr * (nodes[min(lo_k + 1, N), a] - nodes[lo_k, a])
                j = min(int((elapsed[e] + T_s * k) // T_s), N - 1)
                Uk[k, 0], Uk[k, 1] = U[e, j, 0], U[e, j, 1]
        else:
            Uk[:, :] = 0.0
            rollout(x0[e], Uk, d[e], c, T_s, Xk)
        for j in range(2):
            tp_box[j] = min(max(tp[e, j], -tau_max[e, j]), tau_max[e, j])
        bounded = False
        for j in range(2):
            bounded = bounded or math.isfinite(tau_max[e, j]) or math.isfinite(rate[e, j])
        st, its = 1, 0
        t0 = _now(clock)
        for _ in range(max_iter):
            condense(Uk, Xk, x0[e], tp[e], d[e], refs[e], W, c, T_s, H, g, G, gam, ws)
            ok = True
            for i in range(n):
                if not math.isfinite(g[i]) or abs(g[i]) > 1e12:  # a diverged prediction: no QP to solve
                    ok = False
            if ok:
                if not bounded:  # the unconstrained QP: the regularised Cholesky solve of the Python path
                    reg = 0.0
                    for i in range(n):
                        reg += H[i, i]
                    for i in range(n):
                        H[i, i] += 1e-12 * reg / n
                for k in range(N):
                    for j in range(2):
                        i = 2 * k + j
                        lb[i], ub[i] = -tau_max[e, j] - Uk[k, j], tau_max[e, j] - Uk[k, j]
                        step = dt_first if k == 0 else T_s
                        rho = rate[e, j] * step
                        base = tp_box[j] if k == 0 else 0.0
                        au = Uk[k, j] - (0.0 if k == 0 else Uk[k - 1, j])
                        l_, h_ = base - rho - au, base + rho - au
                        if k == 0:  # the first rate row is a box on dtau_0: intersected with (M4)'s
                            lb[i], ub[i] = max(lb[i], l_), min(ub[i], h_)
                        else:
                            lo[i], hi[i] = l_, h_
                ok = qp_solve(H, g, lb, ub, lo, hi, dtau) == 0
            if not ok:
                st = 2
                break
            its += 1
            big = 0.0
            for k in range(N):
                for a in range(6):
                    s = gam[k, a]
                    for i in range(2 * k + 2):
                        s += G[k, a, i] * dtau[i]
                    Xk[k, a] += s
                for j in range(2):
                    Uk[k, j] += dtau[2 * k + j]
                    big = max(big, abs(dtau[2 * k + j]))
            if big < step_tol:
                st = 0
                break
        solve_time[e] = _now(clock) - t0
        status[e], iters[e] = st, its
        U[e] = Uk
        X[e] = Xk
        for j in range(2):
            l_ = max(-tau_max[e, j], tp_box[j] - rate[e, j] * dt_first)
            h_ = min(tau_max[e, j], tp_box[j] + rate[e, j] * dt_first)
            tau[e, j] = min(max(Uk[0, j], l_), h_)
