"""The NMPC's disturbance model: an EKF of constant current / input-disturbance states, trims, detectability.

References
----------
G. Pannocchia, J. B. Rawlings, "Disturbance models for offset-free model-predictive
control", AIChE J. 49(2), 2003 (the augmented model, its detectability condition
``rank [[I - A, -B_d], [C, C_d]] = n + n_d``, offset-free tracking when it holds).
T. I. Fossen, *Handbook of Marine Craft Hydrodynamics and Motion Control*, 2nd ed.,
2021, section 10.3 (the hydrodynamics on the velocity through the water, the
kinematics over ground) and ch. 13 (Kalman filters, the EKF of a random-walk bias).
The labels (E1)-(E4) are this module's (``docs/peers.md`` writes them out).

The augmented model (E1): the law's nominal model, :func:`bench.plants.remus.remus_kernel`
(eqs (1), (2), (36) in a current, exactly as the plant treats one), with the
disturbance vector ``d = (c_x, c_y, d_u, d_r)`` as constant states::

    x' = remus_kernel(x, tau; d_1 = d_u, d_2 = d_r, current (c_x, c_y), no current acceleration)   (E1)
    d' = w_d,   w_d white, intensity diag(sigma_d^2)   (a random walk: constant between samples)

``(c_x, c_y)`` (m/s): the earth-frame current; ``d_u`` (m/s^2), ``d_r``
(rad/s^2): eq (36)'s input disturbances on surge and yaw. The measurement is the
whole state over ground, ``z = x + v`` (``C = [I 0]``, ``C_d = 0``).

Detectability (E2): with ``C_d = 0`` Pannocchia and Rawlings' condition is
``rank B_d = n_d``, ``B_d = df/dd`` at a trim. ``d`` enters only the three
velocity equations (the kinematics act on the velocity over ground), so at most
three disturbance states are detectable: the current *and* both input
disturbances (four) are not (on a straight trim a surge disturbance ``d_u`` and
an along-track current act alike, ``df/du_c = -M_1 X_u df/dd_u``). The
estimated set is the ``sigma_d > 0`` ones; :func:`detectability_rank` checks it.

EKF (E3): predict over the elapsed sample ``h`` with the input that acted (RK4, one
step; the Jacobian ``F`` by forward differences of that step), ``P <- F P F^T +
Q h``. The input that acted is the held command ``c`` through the run's
first-order actuator lag ``T`` (the actuator set the law already reads for its
bounds), from the law's own estimate ``a`` of the applied input (zero at the
start: the actuators start idle): its mean over the sample, ``c + (a - c) (T/h)
(1 - exp(-h/T))``, then ``a <- c + (a - c) exp(-h/T)``. Update with ``z``:
``K = P C^T (C P C^T + R)^-1`` (Joseph form), the heading innovation wrapped to
``(-pi, pi]``; then the current estimate is projected onto ``|c| <= c_max``. A
disturbance with ``sigma_d = 0`` keeps ``P``'s row and column zero, so it stays
exactly zero (not estimated). What the estimate means: on a straight trim (E1)
is exact and ``dhat`` is the disturbance that makes the model fit; where the
model errs (the identified linear drag away from its cruise speed, a turn's
sway forces) the estimated current absorbs that error too.

Trim (E4): the model's steady turn through the water at the reference's ground
velocity ``V (cos chi, sin chi)`` and turn rate ``omega``, in the estimated
current ``c``: water velocity ``w = V (cos chi, sin chi) - c``, ``v_r / u_r =
-a_13 omega / Y_v`` (sway equilibrium of eq (2)), heading ``psi = atan2(w) -
atan(v_r / u_r)``, and the inputs that hold it against the drag and the input
disturbances, ``tau_u = -(X_u u_r + a_23 v_r omega) - d_u / M_1``, ``tau_r =
-(N_r omega + a_12 u_r v_r) - d_r / M_3`` (the instantaneous trim: a turn over
ground in a current is not steady through the water).
"""

from __future__ import annotations

import numpy as np

from bench.plants.remus import RemusParams, remus_kernel

__all__ = ["DISTURBANCE_NAMES", "DISTURBANCE_UNITS", "DisturbanceEKF", "detectability_rank", "require_detectable",
           "rollout", "trim", "trim_check"]

#: The disturbance states of (E1), in order (indices 6..9 of the augmented state).
DISTURBANCE_NAMES = ("c_x", "c_y", "d_u", "d_r")
DISTURBANCE_UNITS = ("m/s", "m/s", "m/s^2", "rad/s^2")
N_X, N_D = 6, 4


def augmented_rhs(X: np.ndarray, tau: np.ndarray, coefficients) -> np.ndarray:
    """(E1): ``X`` (10, K) = (x, y, psi, u, v, r, c_x, c_y, d_u, d_r), ``tau`` (2, K) -> ``X'`` (10, K)."""
    c_x, c_y, d_u, d_r = X[6], X[7], X[8], X[9]
    out = remus_kernel(X[2], X[3], X[4], X[5], tau[0], tau[1], d_u, d_r, c_x, c_y, 0.0, 0.0, *coefficients)
    return np.concatenate([np.stack(np.broadcast_arrays(*out)), np.zeros((N_D, X.shape[1]))])


def rk4_step(X: np.ndarray, tau: np.ndarray, h, coefficients) -> np.ndarray:
    """One RK4 step of (E1) of length ``h`` (s; scalar or (K,)).

    Quiet on overflow: an estimate that diverges with its run is the run's result (the harness ends it
    ``diverged``), not a warning on every sample.
    """
    with np.errstate(over="ignore", invalid="ignore"):
        k1 = augmented_rhs(X, tau, coefficients)
        k2 = augmented_rhs(X + h / 2 * k1, tau, coefficients)
        k3 = augmented_rhs(X + h / 2 * k2, tau, coefficients)
        k4 = augmented_rhs(X + h * k3, tau, coefficients)
        return X + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def detectability_rank(model: RemusParams, enabled, u: float = 1.0) -> int:
    """(E2): ``rank B_d`` of the ``enabled`` disturbances (mask of 4) at the straight trim at ``u`` (m/s).

    ``B_d = d(u', v', r')/dd`` (the rows that ``d`` enters) by central
    differences of :func:`augmented_rhs` at ``(psi, u, v, r) = (0, u, 0, 0)``,
    its trim input and ``d = 0``. Detectable (Pannocchia and Rawlings, with the
    whole state measured) iff the rank equals the number enabled.
    """
    enabled = np.asarray(enabled, dtype=bool)
    X = np.zeros((N_X + N_D, 1))
    X[3] = u
    tau = np.array([[-model.X_u * u], [0.0]])
    cols, h, coeffs = [], 1e-6, model.coefficients()
    for j in np.flatnonzero(enabled):
        e = np.zeros((N_X + N_D, 1))
        e[N_X + j] = h
        cols.append((augmented_rhs(X + e, tau, coeffs) - augmented_rhs(X - e, tau, coeffs))[3:6, 0] / (2 * h))
    return int(np.linalg.matrix_rank(np.array(cols).T, tol=1e-9)) if cols else 0


def require_detectable(model: RemusParams, enabled) -> None:
    """(E2) or a one-line ``ValueError`` naming the gains, what was found and what is expected."""
    enabled = np.asarray(enabled, dtype=bool)
    rank = detectability_rank(model, enabled)
    if rank < enabled.sum():
        names = ", ".join(n for n, e in zip(DISTURBANCE_NAMES, enabled) if e)
        raise ValueError(f"gains 'sigma_current', 'sigma_d_u', 'sigma_d_r': found ({names}) estimated, rank B_d = "
                         f"{rank} < {int(enabled.sum())}: not detectable from the state over ground (Pannocchia-"
                         "Rawlings); expected at most the current and d_r, or d_u and d_r")


def rollout(x0, d, U, h, coefficients) -> np.ndarray:
    """The states (N, 6) at the nodes of (E1) from ``x0`` (6,) in ``d`` (4,) with inputs ``U`` (N, 2) held ``h`` s."""
    X, xa = np.empty((len(U), N_X)), np.concatenate([x0, d])[:, None]
    for k in range(len(U)):
        xa = rk4_step(xa, np.asarray(U[k], dtype=float)[:, None], h, coefficients)
        X[k] = xa[:N_X, 0]
    return X


def trim(model: RemusParams, V, chi, omega, d=(0.0, 0.0, 0.0, 0.0)):
    """(E4): ``(psi, u, tau_u, tau_r, u_r)`` of the model's steady turn at ground speed ``V`` (m/s), course
    ``chi`` (rad), turn rate ``omega`` (rad/s) in the disturbance ``d`` (:data:`DISTURBANCE_NAMES`).

    ``psi`` heading (rad), ``u`` surge over ground (m/s), ``tau_u`` (N), ``tau_r``
    (N m), ``u_r`` surge through the water (m/s). Elementwise on arrays.
    """
    c_x, c_y, d_u, d_r = d
    w_x, w_y = V * np.cos(chi) - c_x, V * np.sin(chi) - c_y
    ratio = -model.a_13 * omega / model.Y_v  # v_r / u_r of the sway equilibrium
    U_r = np.hypot(w_x, w_y)
    u_r = U_r / np.sqrt(1.0 + ratio**2)
    v_r = ratio * u_r
    psi = np.arctan2(w_y, w_x) - np.arctan(ratio)
    u = u_r + np.cos(psi) * c_x + np.sin(psi) * c_y
    tau_u = -(model.X_u * u_r + model.a_23 * v_r * omega) - d_u / model.M_1
    tau_r = -(model.N_r * omega + model.a_12 * u_r * v_r) - d_r / model.M_3
    return psi, u, tau_u, tau_r, u_r


def trim_check(model: RemusParams, tt, V, chi, omega, bound, name: str = "nmpc"):
    """(E4) in still water along a reference sampled at ``tt`` (s) against the input bounds: ``(report, refusal)``.

    ``bound(u_r)``: the bounds ``(tau_u_max, tau_r_max)`` (N, N m) at the surge
    through the water ``u_r`` (m/s), (2,) or (2, n). ``report``: the largest
    trim inputs and the worst ratios need / bound of each; ``refusal``: None, or
    the one-line reason (the surge force the model's drag needs, where, the
    bound). Only the surge trim refuses: the cruise a reference asks for must lie
    within the thrust; the yaw trim's ratio is reported (a turn the design model
    finds beyond the fin may be flown: the model's turning is the least exact part).
    """
    _, _, tau_u, tau_r, u_r = trim(model, V, chi, omega)
    need = np.abs(np.stack([tau_u, tau_r]))
    b = np.asarray(bound(u_r), dtype=float)
    b = np.broadcast_to(b[:, None] if b.ndim == 1 else b, need.shape)
    ratio = np.where(need <= 1e-12, 0.0, need / np.maximum(b, 1e-300))
    report = {"tau_u_max_trim": float(need[0].max()), "tau_r_max_trim": float(need[1].max()),
              "tau_u_ratio": float(ratio[0].max()), "tau_r_ratio": float(ratio[1].max())}
    beyond = ratio[0] > 1.0 + 1e-9
    if not beyond.any():
        return report, None
    k = int(np.argmax(beyond))  # the first sample beyond the bound
    return report, (f"{name}: infeasible reference: its trim (E4) on model '{model.name}' needs tau_u = "
                    f"{float(need[0, k]):.3g} N at t = {float(tt[k]):.1f} s (V = {float(V[k]):.3g} m/s, omega = "
                    f"{float(omega[k]):.3g} rad/s), beyond the bound {float(b[0, k]):.3g} N (M4)")


class DisturbanceEKF:
    """(E3) on a batch: the augmented state ``xhat`` (10, B) and covariance ``P`` (B, 10, 10).

    ``q`` (10,): the process-noise intensities (units^2/s) of the ten states
    (zero for a disturbance not estimated); ``r`` (6,): the measurement noise
    variances; ``p0`` (10,): the initial variances (the state's are ``r``'s).
    """

    #: the step of the started elements in numba (:func:`bench.controllers.nmpc_ekf.ekf_step`); False: numpy, below
    compiled = True

    def __init__(self, coefficients, q, r, p0, c_max: float = np.inf):
        self.coefficients = tuple(float(c) for c in coefficients)
        self.Q, self.R, self.P0 = np.diag(q), np.diag(r), np.diag(p0)
        self.c_max = float(c_max)
        self.lags = np.zeros(2)  #: s: the actuators' first-order lags (tau_u, tau_r); 0: none
        self.reset(0)

    @classmethod
    def from_gains(cls, g, coefficients) -> "DisturbanceEKF":
        """The EKF of :class:`bench.controllers.nmpc.NMPCGains` ``g`` (its ``sigma_*``, ``prior_*``, ``meas_*``,
        ``current_max``) on a model's coefficients."""
        on = g.estimated()
        sd = np.array([g.sigma_current, g.sigma_current, g.sigma_d_u, g.sigma_d_r]) * on
        prior = np.array([g.prior_current, g.prior_current, g.prior_d_u, g.prior_d_r]) * on
        meas = np.array([g.meas_pos, g.meas_pos, g.meas_psi, g.meas_vel, g.meas_vel, g.meas_r])
        q = np.concatenate([[0.0, 0.0, 0.0, g.sigma_accel, g.sigma_accel, g.sigma_yaw_accel], sd]) ** 2
        return cls(coefficients, q, meas**2, np.concatenate([meas, prior]) ** 2, g.current_max)

    def reset(self, batch: int) -> None:
        self.xhat = np.zeros((N_X + N_D, batch))
        self.P = np.zeros((batch, N_X + N_D, N_X + N_D))
        self.started = np.zeros(batch, dtype=bool)
        self.applied = np.zeros((2, batch))  #: the estimate of the applied input (N, N m): the actuators start idle

    def step(self, idx: np.ndarray, z: np.ndarray, tau: np.ndarray, dt: np.ndarray) -> None:
        """Advance the elements ``idx`` (K,) by ``dt`` (K,) s with ``tau`` (2, K) held and update with ``z`` (6, K)."""
        idx = np.asarray(idx, dtype=int)
        if len(idx) == 0:
            return
        new = ~self.started[idx]
        if new.any():  # the first measurement initialises the state; the disturbances start at zero
            j = idx[new]
            self.xhat[:, j] = np.concatenate([z[:, new], np.zeros((N_D, int(new.sum())))])
            self.P[j] = self.P0
            self.started[j] = True
            self.applied[:, j] = 0.0
        old = idx[~new]
        if len(old) == 0:
            return
        zk, hk = z[:, ~new], np.asarray(dt, dtype=float)[~new]
        if self.compiled:  # the same step in numba (controllers.nmpc_ekf), one call for the elements
            from bench.controllers.nmpc_ekf import ekf_step

            ekf_step(old, self.xhat, self.P, self.applied, np.ascontiguousarray(zk, dtype=float),
                     np.ascontiguousarray(tau[:, ~new], dtype=float), np.ascontiguousarray(hk), self.Q, self.R,
                     np.asarray(self.lags, dtype=float), self.c_max, np.asarray(self.coefficients))
            return
        a, c, T = self.applied[:, old], tau[:, ~new], self.lags[:, None]
        keep = np.exp(-hk[None] / np.maximum(T, 1e-300))  # exactly 0 without a lag
        tk = c + (a - c) * np.where(T > 0, T / np.maximum(hk[None], 1e-300) * (1.0 - keep), 0.0)
        self.applied[:, old] = c + (a - c) * keep
        n, K = N_X + N_D, len(old)
        X = self.xhat[:, old]
        eps = 1e-6 * np.maximum(1.0, np.abs(X))  # (n, K)
        pert = X[:, :, None] + np.eye(n)[:, None, :] * eps[:, :, None]  # (n, K, n): column j perturbed
        Xall = np.concatenate([X, pert.reshape(n, K * n)], axis=1)
        Tall = np.concatenate([tk, np.repeat(tk, n, axis=1)], axis=1)
        Hall = np.concatenate([hk, np.repeat(hk, n)])
        Y = rk4_step(Xall, Tall, Hall, self.coefficients)
        Xp = Y[:, :K]
        F = (Y[:, K:].reshape(n, K, n) - Xp[:, :, None]) / eps.T[None, :, :]  # F[a, k, b] = dXp_a / dX_b
        F = F.transpose(1, 0, 2)  # (K, n, n)
        P = F @ self.P[old] @ F.transpose(0, 2, 1) + self.Q[None] * hk[:, None, None]
        innov = zk - Xp[:N_X]
        innov[2] = np.angle(np.exp(1j * innov[2]))  # the heading innovation, wrapped
        S = P[:, :N_X, :N_X] + self.R[None]
        Kg = np.linalg.solve(S, P[:, :N_X, :]).transpose(0, 2, 1)  # (K, n, 6): P C^T S^-1 (S symmetric)
        self.xhat[:, old] = Xp + np.einsum("kij,jk->ik", Kg, innov)
        IKC = np.eye(n)[None] - np.concatenate([Kg, np.zeros((K, n, N_D))], axis=2)
        P = IKC @ P @ IKC.transpose(0, 2, 1) + Kg @ self.R[None] @ Kg.transpose(0, 2, 1)  # Joseph form
        self.P[old] = 0.5 * (P + P.transpose(0, 2, 1))
        speed = np.hypot(self.xhat[6, old], self.xhat[7, old])
        self.xhat[6:8, old] *= np.minimum(1.0, self.c_max / np.maximum(speed, 1e-300))
