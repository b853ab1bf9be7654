"""The NMPC's EKF step (E3) in numba: :meth:`bench.controllers.nmpc_estimator.DisturbanceEKF.step` on its started elements.

The same arithmetic as the numpy version (one RK4 step of the augmented model (E1)
over the elapsed sample with the input through the actuator lags, the Jacobian by
forward differences of that step, ``P <- F P F^T + Q h``, the Joseph-form update
with the heading innovation wrapped, the current projected onto ``|c| <= c_max``),
element by element in one compiled call: in the closed loop the numpy version cost
as much as the batch solve (cProfile, issue 18). The model is
:func:`bench.controllers.nmpc_solver.model_rhs`, eqs (1), (2), (36) in a current as
:func:`bench.plants.remus.remus_kernel` (no current acceleration). Checked against the
numpy step (``tests/test_nmpc_solver.py``).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from bench.controllers.nmpc_solver import model_rhs

__all__ = ["ekf_step"]


@numba.njit(cache=True)
def _rk4_aug(X, tau, h, c, out, k, xi):
    """One RK4 step of (E1) of length ``h`` from ``X`` (10,) into ``out``: the disturbances stay constant."""
    d = X[6:10]
    coef = (0.0, 0.5 * h, 0.5 * h, h)
    for i in range(4):
        for a in range(6):
            xi[a] = X[a] + (coef[i] * k[i - 1, a] if i > 0 else 0.0)
        model_rhs(xi, tau, d, c, k[i])
    for a in range(6):
        out[a] = X[a] + h / 6 * (k[0, a] + 2 * k[1, a] + 2 * k[2, a] + k[3, a])
    for a in range(6, 10):
        out[a] = X[a]


@numba.njit(cache=True, nogil=True)
def ekf_step(idx, xhat, P, applied, z, tau, h, Q, R, lags, c_max, c):
    """(E3) for the elements ``idx`` (K,) of ``xhat`` (10, B), ``P`` (B, 10, 10), ``applied`` (2, B), in place;
    ``z`` (6, K) the measurements, ``tau`` (2, K) the held commands, ``h`` (K,) the elapsed times (s)."""
    n = 10
    k4 = np.empty((4, 6))
    xi = np.empty(6)
    X, Y0, Yj, tk = np.empty(n), np.empty(n), np.empty(n), np.empty(2)
    F = np.empty((n, n))
    for m in range(len(idx)):
        e = idx[m]
        hk = h[m]
        for j in range(2):
            a_, c_, T = applied[j, e], tau[j, m], lags[j]
            keep = math.exp(-hk / max(T, 1e-300))
            tk[j] = c_ + (a_ - c_) * (T / max(hk, 1e-300) * (1.0 - keep) if T > 0 else 0.0)
            applied[j, e] = c_ + (a_ - c_) * keep
        X[:] = xhat[:, e]
        _rk4_aug(X, tk, hk, c, Y0, k4, xi)
        for j in range(n):
            eps = 1e-6 * max(1.0, abs(X[j]))
            xj = X[j]
            X[j] = xj + eps
            _rk4_aug(X, tk, hk, c, Yj, k4, xi)
            X[j] = xj
            for a in range(n):
                F[a, j] = (Yj[a] - Y0[a]) / eps
        Pk = F @ P[e] @ F.T + Q * hk
        innov = z[:, m] - Y0[:6]
        innov[2] = math.atan2(math.sin(innov[2]), math.cos(innov[2]))  # wrapped to (-pi, pi]
        S = Pk[:6, :6] + R
        Kg = np.linalg.solve(S, Pk[:6, :]).T  # (10, 6): P C^T S^-1
        xn = Y0 + Kg @ innov
        IKC = np.eye(n)
        IKC[:, :6] -= Kg
        Pn = IKC @ Pk @ IKC.T + Kg @ R @ Kg.T  # Joseph form
        P[e] = 0.5 * (Pn + Pn.T)
        speed = math.hypot(xn[6], xn[7])
        scale = min(1.0, c_max / max(speed, 1e-300))
        xn[6] *= scale
        xn[7] *= scale
        xhat[:, e] = xn
