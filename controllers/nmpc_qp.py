"""The NMPC's QP (M6) in numba: Goldfarb-Idnani's dual active set on (M4)-(M5)'s two-sided rows.

References
----------
D. Goldfarb, A. Idnani, "A numerically stable dual method for solving strictly
convex quadratic programs", Math. Programming 27, 1983 (the method: from the
unconstrained minimum, add the most violated row, partial steps drop a row; the
factors ``J = L^-T Q`` and the upper triangular ``R`` of the active rows' normals,
``J^T N = [R; 0]``, kept by Givens rotations). The labels (M4)-(M6) are
:mod:`bench.controllers.nmpc`'s (``docs/peers.md``).

The problem, in the SQP step ``x = dtau`` (2N, interleaved ``(tau_u, tau_r)`` per
interval)::

    min 1/2 x^T H x + g^T x   s.t.  lb <= x <= ub,  lo_i <= x_i - x_{i-2} <= hi_i  (i >= 2)

(the box (M4), the rate rows (M5) between consecutive intervals of one input; an
infinite bound is no row). ``H`` must be positive definite (the NMPC's is: ``r_tau >
0``). Each row's normal has one or two non-zeros, so the products with it are
``O(n)``. The unconstrained minimum is two triangular solves; ``J`` is formed
only if a row is violated there. A degenerate row (its normal in the span of the
active ones) is met by partial steps in the dual space alone, as in the paper.
``J`` is stored transposed (``Jt``: row ``j`` is ``J``'s column ``j``), so the
rotations and the step ``z = J_2 d_2`` run along contiguous memory.
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = ["qp_solve"]

_INF = math.inf


@numba.njit(cache=True)
def _row_dot(kind, idx, x):
    """``a . x`` of constraint row ``idx``: kind 0 a box row (``x_idx``), 1 a rate row (``x_idx - x_{idx-2}``)."""
    return x[idx] if kind == 0 else x[idx] - x[idx - 2]


@numba.njit(cache=True)
def _jt_row(Jt, kind, idx, sign, out):
    """``out = J^T (sign a)`` for constraint row ``(kind, idx)``; ``Jt`` holds ``J^T`` (row j = J's column j)."""
    n = Jt.shape[0]
    for j in range(n):
        v = Jt[j, idx]
        if kind == 1:
            v -= Jt[j, idx - 2]
        out[j] = sign * v


@numba.njit(cache=True)
def _most_violated(x, lb, ub, lo, hi):
    """The most violated row ``(kind, idx, sign)`` at ``x`` (kind -1: none beyond 1e-10 relative)."""
    n = x.shape[0]
    worst, pk, pi, ps = 0.0, -1, -1, 0.0
    for kind in range(2):
        for i in range(2 * kind, n):
            lov, hiv = (lb[i], ub[i]) if kind == 0 else (lo[i], hi[i])
            ax = _row_dot(kind, i, x)
            tol = 1e-10 * (1.0 + abs(ax))
            if ax < lov - tol and lov - ax > worst:
                worst, pk, pi, ps = lov - ax, kind, i, 1.0
            elif ax > hiv + tol and ax - hiv > worst:
                worst, pk, pi, ps = ax - hiv, kind, i, -1.0
    return pk, pi, ps


@numba.njit(cache=True)
def qp_solve(H, g, lb, ub, lo, hi, x, max_iter=400):
    """``min 1/2 x^T H x + g^T x`` s.t. ``lb <= x <= ub`` and ``lo_i <= x_i - x_{i-2} <= hi_i`` (``i >= 2``):
    Goldfarb-Idnani. Infinite bounds are absent. Returns 0 solved, 1 not positive definite, 2 infeasible or
    numerically lost, 3 iteration limit; the solution in ``x`` (n,)."""
    n = H.shape[0]
    L = np.zeros((n, n))
    for j in range(n):  # Cholesky H = L L^T
        s = H[j, j]
        for p in range(j):
            s -= L[j, p] * L[j, p]
        if not (s > 0.0):
            return 1
        L[j, j] = math.sqrt(s)
        for i in range(j + 1, n):
            s = H[i, j]
            for p in range(j):
                s -= L[i, p] * L[j, p]
            L[i, j] = s / L[j, j]
    tmp = np.empty(n)
    for i in range(n):  # the unconstrained minimum x = -H^-1 g: L y = -g, L^T x = y
        s = -g[i]
        for p in range(i):
            s -= L[i, p] * tmp[p]
        tmp[i] = s / L[i, i]
    for i in range(n - 1, -1, -1):
        s = tmp[i]
        for p in range(i + 1, n):
            s -= L[p, i] * x[p]
        x[i] = s / L[i, i]
    for a in range(n):
        if not math.isfinite(x[a]):
            return 2
    pk, pi, ps = _most_violated(x, lb, ub, lo, hi)
    if pk < 0:
        return 0
    Jt = np.zeros((n, n))  # J^T = L^-1 (lower triangular): H^-1 = J J^T; row j of Jt is J's column j
    for i in range(n):
        Ji = Jt[i]
        Ji[i] = 1.0
        for p in range(i):
            lip = L[i, p]
            if lip != 0.0:
                Jp = Jt[p]
                for b in range(p + 1):
                    Ji[b] -= lip * Jp[b]
        inv = 1.0 / L[i, i]
        for b in range(i + 1):
            Ji[b] *= inv
    # the active set: rows (kind, idx, sign) with duals u; R upper triangular (n, n)
    R = np.zeros((n, n))
    act_kind = np.zeros(n + 1, dtype=np.int64)
    act_idx = np.zeros(n + 1, dtype=np.int64)
    act_sign = np.zeros(n + 1)
    u = np.zeros(n + 1)
    dvec = np.empty(n)
    z = np.empty(n)
    r = np.empty(n)
    q = 0
    for it in range(max_iter):
        if it > 0:
            pk, pi, ps = _most_violated(x, lb, ub, lo, hi)
            if pk < 0:
                return 0
        bound = (lb[pi] if ps > 0 else ub[pi]) if pk == 0 else (lo[pi] if ps > 0 else hi[pi])
        u[q] = 0.0
        for inner in range(n + 2):
            _jt_row(Jt, pk, pi, ps, dvec)
            z[:] = 0.0
            for j in range(q, n):  # z = J_2 d_2 (the primal step), over J's columns q..n-1
                dj = dvec[j]
                Jj = Jt[j]
                for a in range(n):
                    z[a] += Jj[a] * dj
            for j in range(q - 1, -1, -1):  # r = R^-1 d_1 (the dual step)
                s = dvec[j]
                for p in range(j + 1, q):
                    s -= R[j, p] * r[p]
                r[j] = s / R[j, j]
            t1, l = _INF, -1
            for j in range(q):
                if r[j] > 0.0 and u[j] / r[j] < t1:
                    t1, l = u[j] / r[j], j
            d2 = 0.0
            dd = 0.0
            for j in range(n):
                dd += dvec[j] * dvec[j]
                if j >= q:
                    d2 += dvec[j] * dvec[j]
            slack = ps * (_row_dot(pk, pi, x) - bound)  # < 0: violated
            t2 = _INF
            if d2 > 1e-22 * dd:
                t2 = -slack / d2  # z . n+ = |d_2|^2
            t = min(t1, t2)
            if t == _INF:
                return 2
            if t2 < _INF:
                for a in range(n):
                    x[a] += t * z[a]
            for j in range(q):
                u[j] -= t * r[j]
            u[q] += t
            if t2 <= t1:  # a full step: the row joins the active set
                for j in range(n - 1, q, -1):  # rotate d so that d[q+1:] = 0 (J's columns with it)
                    a_, b_ = dvec[j - 1], dvec[j]
                    if b_ == 0.0:
                        continue
                    hh = math.hypot(a_, b_)
                    cc, ss = a_ / hh, b_ / hh
                    dvec[j - 1], dvec[j] = hh, 0.0
                    Ja, Jb = Jt[j - 1], Jt[j]
                    for p in range(n):
                        t_a, t_b = Ja[p], Jb[p]
                        Ja[p] = cc * t_a + ss * t_b
                        Jb[p] = -ss * t_a + cc * t_b
                if abs(dvec[q]) <= 1e-14 * math.sqrt(dd):
                    return 2
                for j in range(q + 1):
                    R[j, q] = dvec[j]
                act_kind[q], act_idx[q], act_sign[q] = pk, pi, ps
                q += 1
                break
            # a partial step: drop active row l, then retry the same violated row
            for j in range(l, q):
                act_kind[j], act_idx[j], act_sign[j] = act_kind[j + 1], act_idx[j + 1], act_sign[j + 1]
                u[j] = u[j + 1]
                for p in range(n):
                    R[p, j] = R[p, j + 1] if j + 1 < n else 0.0
            u[q] = 0.0
            q -= 1
            for p in range(n):
                R[p, q] = 0.0
            for j in range(l, q):  # R is upper Hessenberg from column l: rotate rows j, j+1 back
                a_, b_ = R[j, j], R[j + 1, j]
                if b_ == 0.0:
                    continue
                hh = math.hypot(a_, b_)
                cc, ss = a_ / hh, b_ / hh
                R[j, j], R[j + 1, j] = hh, 0.0
                for p in range(j + 1, q):
                    t_a, t_b = R[j, p], R[j + 1, p]
                    R[j, p] = cc * t_a + ss * t_b
                    R[j + 1, p] = -ss * t_a + cc * t_b
                Ja, Jb = Jt[j], Jt[j + 1]
                for p in range(n):
                    t_a, t_b = Ja[p], Jb[p]
                    Ja[p] = cc * t_a + ss * t_b
                    Jb[p] = -ss * t_a + cc * t_b
        else:
            return 2
        for a in range(n):
            if not math.isfinite(x[a]):
                return 2
    return 3
