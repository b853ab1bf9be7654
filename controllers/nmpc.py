"""Offset-free nonlinear MPC with hard input and input-rate bounds: multiple shooting, RK4, Gauss-Newton SQP.

References
----------
M. Diehl, H. G. Bock, J. P. Schloeder, "A real-time iteration scheme for nonlinear
optimization in optimal feedback control", SIAM J. Control Optim. 43(5), 2005
(multiple shooting, Gauss-Newton SQP warm-started from the shifted solution).
G. Pannocchia, J. B. Rawlings, "Disturbance models for offset-free model-predictive
control", AIChE J. 49(2), 2003 (the prediction model augmented with estimated
constant disturbances; the detectability condition). T. I. Fossen, *Handbook of
Marine Craft Hydrodynamics and Motion Control*, 2nd ed., 2021, section 10.3 (a
current: hydrodynamics through the water, kinematics over ground).
J. A. E. Andersson et al., "CasADi", Math. Prog. Comp. 11, 2019 (the model, its
derivatives, the generated C). T. I. Fossen, MSS ``exOptimalTrajectoryCasadi.py``.
``../shared/docs/PEERS.md`` section 3. The labels (M1)-(M8) are this module's
(``docs/peers.md`` writes them out); (E1)-(E4) are :mod:`bench.controllers.nmpc_estimator`'s.

Every ``sample_period`` (default 50 ms) the EKF (E3) updates the estimate
``(xhat, dhat)`` of the state and of the disturbance ``d = (c_x, c_y, d_u, d_r)``
(an earth-frame current, m/s, and eq (36)'s surge and yaw input disturbances,
m/s^2 and rad/s^2; the gains choose a detectable subset, (E2)), then, with ``N``
shooting intervals of ``T_s`` (default 20 x 0.3 s = 6 s ahead)::

    min  sum_{k=1..N} [ q_p w_k |p_k - p_d(t + k T_s)|^2 + q_psi (1 - cos(psi_k - psi_s,k))     (M1)
                        + q_u (u_k - u_s,k)^2 + q_r (r_k - omega_d,k)^2 + q_umin min(u_k - u_min, 0)^2 ]
         + sum_{k=0..N-1} [ r_tau |tau_k - tau_s,k|^2 + r_dtau |tau_k - tau_{k-1}|^2 ]            (M2)
    s.t. x_0 = xhat,  x_{k+1} = RK4(f, x_k, tau_k, dhat, T_s)  (E1: the nominal model in dhat)     (M3)
         |tau_k| <= tau_max                                   (the run's actuator set)           (M4)
         |tau_0 - tau_prev| <= rate_max T_sample,  |tau_k - tau_{k-1}| <= rate_max T_s          (M5)

``w_k = 1`` except ``w_N = q_terminal``. ``(psi_s, u_s, tau_s)`` (M8) is the
model's trim (E4) at each node's reference (ground speed ``V_d``, course
``chi_d``, turn rate ``omega_d``, sampled along the whole horizon by
:func:`bench.scenarios.references.reference_kernel`, never held) in ``dhat``:
the heading that crabs into the estimated current and the turn, the surge over
ground and the inputs that hold it. At zero tracking error every term of (M1),
(M2) but the increments is zero in steady state: with (E1) detectable, the loop
is offset-free (Pannocchia and Rawlings). The heading enters only through
``1 - cos``; the surge floor ``u >= u_min`` is a soft penalty.

Trim feasibility: at design every reference's surge trim (E4) in still water,
sampled every 0.5 s over the run (the settings' duration, else 600 s) and one
horizon beyond, must lie within ``trim_ratio_max`` times (M4)'s thrust; a
reference that does not is refused (the run ends ``singular`` at t = 0, the
message naming the force, where, the bound). The yaw trim's ratio to the fin's
moment is reported (``config()["trim"]``), not refused. Every sample logs
``tau_u_trim`` (N), the first node's surge trim in ``dhat``.

Solver (M6): Gauss-Newton SQP; each iteration linearises every interval,
condenses the states out (``dx = Gamma dtau + gamma``) and solves the dense QP
in ``dtau`` (2N) with the Hessian ``J^T J`` and the rows (M4)-(M5); up to
``max_iter`` iterations (until ``max |dtau| < step_tol``). Warm start (M7): the
previous solution shifted by the elapsed time.

On a plant behind an allocation (``remus-prestero``, :mod:`bench.plants.base`) the
actuator set bounds thrust and rudder angle: (M4)-(M5) are the force and moment
they give (``plant.forces``, default parameters) at the estimated surge through
the water ``u_water = u - (cos psi c_x + sin psi c_y)``, held along the horizon.
The command is the first input, clipped to (M4)-(M5). A failed QP sends the
shifted plan's first input (status 2); ``max_failures`` in a row: ``singular``.

Two solvers of (M6), one formulation (``NMPCController(solver=...)``, default
:data:`SOLVER`, ``$AUV_BENCH_NMPC_SOLVER``): ``"compiled"``
(:mod:`bench.controllers.nmpc_solver`: linearisation, condensing and a Goldfarb-Idnani QP
written in numba, every due element of the batch solved in one compiled call per
sample, no Python per problem) and ``"qpoases"``, the reference it replaced and
agrees with to the solvers' tolerance (per element from Python:
:mod:`bench.controllers.nmpc_codegen`'s CasADi-generated condensing through ``ctypes``,
then Cholesky without limits, CasADi's ``qpoases`` with them).
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from bench.control import ControlOutput, Controller, Information, Tunable, validate_gains
from bench.registry import controllers
from bench.scenarios.operation import IDEAL, Actuators
from bench.scenarios.references import reference_kernel
from bench.controllers.nmpc_codegen import (FORMULATION, NMPCProgram, _quiet_stdout, build_qp_function, cache_key,
                                      program)
from bench.controllers.nmpc_estimator import (DISTURBANCE_NAMES, DisturbanceEKF, require_detectable, rollout, trim,
                                        trim_check)
from bench.plants.remus import PAPER, RemusParams

__all__ = ["FORMULATION", "NMPCController", "NMPCGains", "NMPCProgram", "SOLVER", "SOLVERS", "STATUS_TEXT",
           "build_qp_function", "cache_key", "program"]

#: The solvers of (M6): ``"compiled"`` (:func:`bench.controllers.nmpc_solver.solve_batch`: every due element in one numba
#: call, Goldfarb-Idnani QP) and ``"qpoases"`` (the reference: per element from Python, the CasADi-generated
#: condensing through ctypes and CasADi's qpOASES). The default of ``NMPCController(solver=None)``.
SOLVERS = ("compiled", "qpoases")
SOLVER = os.environ.get("AUV_BENCH_NMPC_SOLVER", "compiled")  # the variable reaches a sweep's worker processes
#: The ``"qpoases"`` path's clock of ``solve_time`` (s): wall; ``bench.studies.perf_nmpc`` sets ``time.thread_time``.
SOLVE_CLOCK = time.perf_counter
#: Per-sample solver status (signal ``status``).
STATUS_TEXT = {0: "converged", 1: "iteration limit", 2: "QP failed: the shifted previous plan sent"}


# ---------------------------------------------------------------------------
# the controller
# ---------------------------------------------------------------------------
@dataclass(frozen=True)
class NMPCGains:
    """Horizon, weights, estimator and solver settings of (M1)-(M8), (E1)-(E3); defaults after PEERS.md section 3.

    Weights multiply squared residuals in SI units: ``q_pos`` (1/m^2),
    ``q_heading`` (1, on ``1 - cos``), ``q_u`` (s^2/m^2), ``q_r`` (s^2/rad^2),
    ``q_umin`` (s^2/m^2), ``r_tau`` (1/N^2 and 1/(N m)^2, on the distance to the
    trim) and ``r_dtau`` (the same, per interval's increment). The defaults are
    paper-scale (the paper's eq (36) disturbances: ``d_u``, ``d_r`` estimated, no
    current); REMUS scale: ``datasets/gains/nmpc-remus.toml``. A disturbance is
    estimated iff its ``sigma_*`` is positive; the set must be detectable (E2).
    """

    horizon: int = 20  #: shooting intervals N (1)
    interval: float = 0.3  #: shooting interval T_s (s): 6 s ahead (0.15 s, 3 s ahead, lost the line under limits)
    sample_period: float = 0.05  #: the law's own sample period (s); a multiple of the control period
    q_pos: float = 1.0  #: position weight (1/m^2), (M1)
    q_heading: float = 0.1  #: heading weight on 1 - cos(psi - psi_s) (1), (M1); <= 0.3 (PEERS.md)
    q_u: float = 1e-3  #: surge speed weight (s^2/m^2), (M1)
    q_r: float = 1e-3  #: yaw-rate weight (s^2/rad^2), (M1)
    r_tau: float = 1e-6  #: input weight on tau - tau_s (1/N^2, 1/(N m)^2), (M2)
    r_dtau: float = 1e-4  #: input-increment weight (same units), (M2)
    q_terminal: float = 10.0  #: multiplier of the last node's position weight (1), (M1)
    u_min: float = 0.0  #: soft floor of the predicted surge (m/s), (M1)
    q_umin: float = 100.0  #: weight of the floor's violation (s^2/m^2), (M1)
    max_iter: int = 2  #: Gauss-Newton SQP iterations per sample (1: real-time iterations), (M6)
    step_tol: float = 1e-4  #: stop iterating when max |d tau| is below this (N, N m), (M6)
    max_failures: int = 5  #: failed QPs in a row before the run ends singular (1)
    sigma_current: float = 0.0  #: random-walk intensity of (c_x, c_y) (m/s/sqrt(s)); 0: no current, (E1)
    sigma_d_u: float = 0.1  #: random-walk intensity of d_u (m/s^2/sqrt(s)); 0: not estimated, (E1)
    sigma_d_r: float = 0.1  #: random-walk intensity of d_r (rad/s^2/sqrt(s)); 0: not estimated, (E1)
    prior_current: float = 0.5  #: initial standard deviation of c_x, c_y (m/s), (E3)
    prior_d_u: float = 0.5  #: initial standard deviation of d_u (m/s^2), (E3)
    prior_d_r: float = 0.5  #: initial standard deviation of d_r (rad/s^2), (E3)
    sigma_accel: float = 1e-3  #: process noise on u, v: model error (m/s/sqrt(s)), (E3)
    sigma_yaw_accel: float = 1e-3  #: process noise on r (rad/s/sqrt(s)), (E3)
    meas_pos: float = 1e-3  #: assumed measurement noise of x, y (m, standard deviation), (E3)
    meas_psi: float = 1e-3  #: of psi (rad), (E3)
    meas_vel: float = 1e-3  #: of u, v (m/s), (E3)
    meas_r: float = 1e-3  #: of r (rad/s), (E3)
    current_max: float = 2.0  #: the current estimate is kept within |c| <= current_max (m/s), (E3)
    trim_ratio_max: float = 1.0  #: refuse a reference whose surge trim (E4) exceeds (M4) times this (1)

    def __post_init__(self) -> None:
        validate_gains(self)
        for name in ("horizon", "max_iter", "max_failures"):  # a file's 20.0 arrives as 20: whole_number_gains
            v = getattr(self, name)
            if v != int(v) or v < 1:
                raise ValueError(f"gain '{name}': found {v!r}, expected a positive whole number")
        for name in ("interval", "sample_period", "meas_pos", "meas_psi", "meas_vel", "meas_r", "trim_ratio_max"):
            if getattr(self, name) <= 0:
                raise ValueError(f"gain '{name}': found {getattr(self, name)!r}, expected a finite positive number")

    def weights(self) -> np.ndarray:
        """The run-time weight vector of :func:`build_qp_function`."""
        return np.array([self.q_pos, self.q_heading, self.q_u, self.q_r, self.r_tau, self.r_dtau,
                         self.q_terminal, self.u_min, self.q_umin])

    def estimated(self) -> np.ndarray:
        """Which of :data:`~bench.controllers.nmpc_estimator.DISTURBANCE_NAMES` the EKF estimates, (4,) bool."""
        return np.array([self.sigma_current, self.sigma_current, self.sigma_d_u, self.sigma_d_r]) > 0


@controllers.register("nmpc")
class NMPCController(Controller):
    """Offset-free NMPC: an EKF of current / input disturbances, multiple shooting, RK4, Gauss-Newton SQP."""

    name = "nmpc"
    description = ("Offset-free NMPC: EKF of current and input disturbances, multiple shooting, RK4, Gauss-Newton "
                   "SQP in generated code, input and rate bounds")
    equations = "(M1)-(M8), (E1)-(E4) of docs/peers.md: eqs (1), (2), (36) in a current as the prediction model"
    information = Information(model="nominal", velocity="ground", current="estimated",
                              preview=NMPCGains.horizon * NMPCGains.interval)
    state_names = ()
    signal_names = ("solve_time", "iterations", "status", "u_d", "v_d", "e_u", "e_v",
                    "c_x_hat", "c_y_hat", "d_u_hat", "d_r_hat", "u_water", "tau_u_trim")
    signal_units = {"solve_time": "s", "iterations": "1", "status": "1 (0 converged, 1 iteration limit, 2 failed)",
                    "u_d": "m/s", "v_d": "m/s", "e_u": "m/s", "e_v": "m/s", "c_x_hat": "m/s", "c_y_hat": "m/s",
                    "d_u_hat": "m/s^2", "d_r_hat": "rad/s^2", "u_water": "m/s", "tau_u_trim": "N"}
    Gains = NMPCGains
    #: ``bench tune``'s search (docs/tuning.md): the cost's weights (M1)-(M2), run-time parameters of the
    #: generated QP (no recompilation per trial), log scale, each range holding the default with two decades or
    #: more to spare. Not tuned: horizon, interval, sample_period (they change the generated code and the
    #: compute budget), max_iter, step_tol, max_failures (solver options), the EKF's intensities (setting one to
    #: 0 or not changes which disturbances are estimated, (E2)), u_min, current_max, trim_ratio_max (guards).
    tunable = {
        "q_pos": Tunable(0.01, 100.0),  # 1/m^2: default 1
        "q_heading": Tunable(0.001, 0.3),  # 1: default 0.1; at most 0.3 (PEERS.md: it fights the position term)
        "q_u": Tunable(1e-5, 0.1),  # s^2/m^2: default 1e-3
        "q_r": Tunable(1e-5, 0.1),  # s^2/rad^2: default 1e-3
        "r_tau": Tunable(1e-9, 1e-3),  # 1/N^2, 1/(N m)^2: default 1e-6
        "r_dtau": Tunable(1e-6, 1.0),  # same units: default 1e-4, REMUS 1e-2
        "q_terminal": Tunable(1.0, 100.0),  # 1: default 10; below 1 the last node weighs less than the others
    }

    def __init__(self, model: RemusParams = PAPER, gains: NMPCGains | None = None, *, solver: str | None = None,
                 **overrides: float):
        super().__init__(model, gains, **overrides)
        g = self.gains
        self.solver = SOLVER if solver is None else solver  #: (M6)'s solver: one of SOLVERS
        if self.solver not in SOLVERS:
            raise ValueError(f"nmpc solver: found {self.solver!r}, expected one of {', '.join(SOLVERS)}"
                             " (argument solver= or AUV_BENCH_NMPC_SOLVER)")
        self.information = replace(type(self).information, preview=g.horizon * g.interval)
        require_detectable(self.model, g.estimated())  # (E2)
        self.sample_period = float(g.sample_period)
        self.actuators: Actuators = IDEAL
        self._allocated = None  # (plant, its default parameters' coefficients) on a plant behind an allocation
        self._duration = 0.0  # s: the run's, for the trim check (prepare; 0: unknown, 600 s checked)
        self._refs = np.zeros((10, 0))
        self._refused: list[str | None] = []
        self._trim_report: list[dict[str, float]] = []
        self._program: NMPCProgram | None = None
        self._qp = None  # the constrained QP solver (CasADi conic), built when limits are finite
        self._ekf = DisturbanceEKF.from_gains(g, self.model.coefficients())
        self.reset(0)

    # --- run context --------------------------------------------------------
    def set_actuators(self, actuators: Actuators) -> None:
        """Take (M4)-(M5)'s bounds and (E3)'s lags from an actuator set (the run's; default ideal: none)."""
        self.actuators = actuators
        self._ekf.lags = np.array([actuators.lag_u, actuators.lag_r], dtype=float)

    def prepare(self, context: Any) -> None:
        """The run context (engine hook): bounds and rates from ``context.settings.actuators``, the duration."""
        settings = getattr(context, "settings", None)
        if settings is not None and getattr(settings, "actuators", None) is not None:
            self.set_actuators(settings.actuators)
        self._duration = float(getattr(settings, "duration", None) or 0.0)
        plant = getattr(context, "plant", None)
        # the limits act on the plant's own inputs: mapped to (tau_u, tau_r) per sample (module docstring)
        self._allocated = None if plant is None or plant.direct else (plant, tuple(plant.params().coefficients()))

    def design(self, references: np.ndarray) -> None:
        """Keep the reference coefficients ``(n, B)`` (the horizon samples them at future times) and check
        every reference's still-water trim (E4) against (M4) over the run: an infeasible one is refused."""
        references = np.asarray(references, dtype=float)
        if references.ndim != 2:
            raise ValueError(f"references: found shape {references.shape}, expected (n_coefficients, B)")
        self._refs = references.copy()
        tt = np.arange(0.0, (self._duration or 600.0) + self.gains.horizon * self.gains.interval + 1e-9, 0.5)
        ratio = self.gains.trim_ratio_max
        checks = [trim_check(self.model, tt, *self._path(tt, i)[2:], lambda u: ratio * self._bounds(u)[0], self.name)
                  for i in range(self._refs.shape[1])]
        self._trim_report, self._refused = [c[0] for c in checks], [c[1] for c in checks]
        if self.solver == "qpoases":
            self.program()  # generated and compiled on a cache miss (~45 s once)
        else:
            import bench.controllers.nmpc_solver  # noqa: F401  (numba: compiled once, then from its on-disk cache)

    def program(self) -> NMPCProgram:
        if self._program is None:
            self._program = program(self.model.coefficients(), self.gains.horizon, self.gains.interval)
        return self._program

    def reset(self, batch: int) -> np.ndarray:
        """No integrators; clears the plans, the EKF, held commands and failure counts of ``batch`` elements."""
        self._plans: list[tuple[np.ndarray, np.ndarray] | None] = [None] * batch  # solver "qpoases"
        N = self.gains.horizon
        self._U, self._X = np.zeros((batch, N, 2)), np.zeros((batch, N, 6))  # solver "compiled": the plans
        self._has_plan = np.zeros(batch, dtype=bool)
        self._t_last = np.full(batch, -np.inf)
        self._held_tau = np.zeros((2, batch))
        self._held_sig = np.zeros((len(self.signal_names), batch))
        self._failures = np.zeros(batch, dtype=int)
        self._ekf.reset(batch)
        if len(self._refused) != batch:
            self._refused = [None] * batch
        return np.zeros((0, batch))

    # --- one solve ----------------------------------------------------------
    def _path(self, tt: np.ndarray, i: int):
        """``(x_d, y_d, V_d, chi_d, omega_d)`` of reference ``i`` at times ``tt``: position (m), ground speed
        (m/s), course (rad), turn rate (rad/s)."""
        x_d, y_d, x1, y1, x2, y2, _, _ = (np.broadcast_to(v, tt.shape) for v in reference_kernel(tt, *self._refs[:, i]))
        V = np.hypot(x1, y1)
        omega = np.where(V > 1e-9, (x1 * y2 - y1 * x2) / np.maximum(V, 1e-9) ** 2, 0.0)
        return x_d, y_d, V, np.arctan2(y1, x1), omega

    def _reference_nodes(self, t: float, i: int, d=(0.0, 0.0, 0.0, 0.0)) -> np.ndarray:
        """Node k's reference at ``t + k T_s`` and its trim (M8) in the disturbance ``d``: (N, 8)."""
        g = self.gains
        tt = t + g.interval * np.arange(1, g.horizon + 1)
        x_d, y_d, V, chi, omega = self._path(tt, i)
        psi_s, u_s, tau_u, tau_r, _ = trim(self.model, V, chi, omega, d)
        return np.stack([x_d, y_d, np.cos(psi_s), np.sin(psi_s), u_s, omega, tau_u, tau_r], axis=1)

    def _bounds(self, u=0.0) -> tuple[np.ndarray, np.ndarray]:
        """(M4)'s ``tau_max`` and (M5)'s rates, (2,) each (or (2, n) for an array ``u``); on an allocated plant at
        the surge through the water ``u`` (m/s)."""
        a = self.actuators
        tau_max = np.array([a.tau_u_max, a.tau_r_max], dtype=float)
        rate = np.array([a.tau_u_rate_max, a.tau_r_rate_max], dtype=float)
        if self._allocated is None:
            return tau_max, rate
        plant, P = self._allocated

        def exerted(limit: float, j: int):  # force (j = 0) or moment (j = 1) of input j at its limit
            if not math.isfinite(limit):
                return np.full(np.shape(u), math.inf)
            inputs = (limit, 0.0) if j == 0 else (0.0, limit)
            return np.abs(np.asarray(plant.forces(np.asarray(u, dtype=float), 0.0, 0.0, *inputs, *P)[j], dtype=float))

        return (np.array([exerted(tau_max[0], 0), exerted(tau_max[1], 1)]),
                np.array([exerted(rate[0], 0), exerted(rate[1], 1)]))
    def _solve_qp(self, H, g, U, tp, tau_max, rate, dt_first, i: int = 0):
        """The QP in ``dtau`` (2N) of batch element ``i``; ``None`` when it fails.

        With bounds each element has its own qpOASES instance (CasADi's
        interface hot-starts from the previous call's active set: one
        element's QP must not start from another's), discarded after a failure.
        """
        n = len(g)
        if not (np.isfinite(tau_max).any() or np.isfinite(rate).any()):
            try:
                L = np.linalg.cholesky(H + 1e-12 * np.trace(H) / n * np.eye(n))
                return np.linalg.solve(L.T, np.linalg.solve(L, -g))
            except np.linalg.LinAlgError:
                return None
        import casadi as ca

        N = n // 2
        if not np.all(np.isfinite(g)) or np.abs(g).max() > 1e12:  # a diverged prediction: no QP to solve
            return None
        if self._qp is None:
            self._qp = {}
            A = np.zeros((n, n))
            for k in range(N):
                for j in range(2):
                    A[2 * k + j, 2 * k + j] = 1.0
                    if k > 0:
                        A[2 * k + j, 2 * (k - 1) + j] = -1.0
            self._A_rate = A
        if i not in self._qp:
            with _quiet_stdout():  # qpOASES prints its licence banner on construction
                self._qp[i] = ca.conic(f"nmpc_qp_{i}", "qpoases", {"h": ca.DM.ones(n, n).sparsity(),
                                                                    "a": ca.DM.ones(n, n).sparsity()},
                                       {"printLevel": "none", "error_on_fail": False})
        qp = self._qp[i]
        Uf = U.ravel()
        M = np.tile(tau_max, N)  # inf where there is no bound (qpOASES takes inf as no bound)
        lbx, ubx = -M - Uf, M - Uf
        steps = np.array([dt_first] + [self.gains.interval] * (N - 1))
        rho = (rate[None, :] * steps[:, None]).ravel()
        AU = self._A_rate @ Uf
        base = np.concatenate([tp, np.zeros(n - 2)])
        lba, uba = base - rho - AU, base + rho - AU
        sol = qp(h=H, g=g, a=self._A_rate, lba=lba, uba=uba, lbx=lbx, ubx=ubx)
        if not qp.stats().get("success", False):
            del self._qp[i]  # a fresh instance (no hot start from this failure) next time
            return None
        d = np.asarray(sol["x"]).ravel()
        return d if np.all(np.isfinite(d)) else None

    def _solve(self, t: float, x0: np.ndarray, d: np.ndarray, i: int) -> tuple[np.ndarray, list[float]]:
        """One sample of element ``i`` from the estimate ``x0`` (6,), ``d`` (4,): the command and the signals."""
        g = self.gains
        N, T_s = g.horizon, g.interval
        prog = self.program()
        tp = self._held_tau[:, i].copy()
        plan = self._plans[i]
        elapsed = t - self._t_last[i]
        if plan is None or not np.isfinite(elapsed):
            U = np.zeros((N, 2))
            X = rollout(x0, d, U, T_s, self.model.coefficients())
        else:  # (M7): shift the previous solution by the elapsed time
            U_old, X_old = plan
            nodes = np.vstack([x0, X_old])  # node 0 = now (the estimate)
            tk = elapsed + T_s * np.arange(1, N + 1)
            idx = np.minimum(tk / T_s, N)
            lo = np.minimum(np.floor(idx).astype(int), N - 1)
            frac = (idx - lo)[:, None]
            X = nodes[lo] + frac * (nodes[np.minimum(lo + 1, N)] - nodes[lo])
            U = U_old[np.minimum(((elapsed + T_s * np.arange(N)) // T_s).astype(int), N - 1)]
        u_water = x0[3] - (math.cos(x0[2]) * d[0] + math.sin(x0[2]) * d[1])
        tau_max, rate = self._bounds(u_water)
        # the rate bound starts from the last command inside this sample's box (on an allocated plant the box
        # moves with the speed; elsewhere the last command is always inside it and this is that command)
        tp_box = np.clip(tp, -tau_max, tau_max)
        dt_first = self.sample_period
        nodes_ref = self._reference_nodes(t, i, d)
        trim_u = float(nodes_ref[0, 6])
        nodes_ref[:, 6:8] = np.clip(nodes_ref[:, 6:8], -tau_max, tau_max)  # (M2)'s target within (M4)
        p = np.concatenate([x0, tp, d, nodes_ref.ravel(), g.weights()])
        status, its = 1, 0
        t0 = SOLVE_CLOCK()
        for _ in range(int(g.max_iter)):
            w = np.concatenate([U.ravel(), X.ravel()])
            H, grad, _, _, Gam, gam, _ = prog.evaluate(w, p)
            dtau = self._solve_qp(H, grad, U, tp_box, tau_max, rate, dt_first, i)
            if dtau is None:
                status = 2
                break
            its += 1
            dx = Gam @ dtau + gam
            U = U + dtau.reshape(N, 2)
            X = X + dx.reshape(N, 6)
            if np.max(np.abs(dtau)) < g.step_tol:
                status = 0
                break
        solve_time = SOLVE_CLOCK() - t0
        if status == 2:  # this sample's command from the shifted plan; the next sample starts afresh
            self._failures[i] += 1
            self._plans[i] = None
        else:
            self._failures[i] = 0
            self._plans[i] = (U, X)
        self._t_last[i] = t
        # the command: the first input, clipped to (M4)-(M5) exactly
        lo = np.maximum(-tau_max, tp_box - rate * dt_first)
        hi = np.minimum(tau_max, tp_box + rate * dt_first)
        tau = np.clip(U[0], lo, hi)
        u_d, v_d = X[0, 3], X[0, 4]
        return tau, [solve_time, float(its), float(status), u_d, v_d, x0[3] - u_d, x0[4] - v_d, *d, u_water, trim_u]

    def _solve_compiled(self, t: float, due: np.ndarray) -> None:
        """One sample of the elements ``due`` (K,): (M7)-(M8) and the bounds vectorised over them, then every
        element's Gauss-Newton SQP in one numba call (:func:`bench.controllers.nmpc_solver.solve_batch`)."""
        from bench.controllers.nmpc_solver import solve_batch

        K = len(due)
        if K == 0:
            return
        g = self.gains
        N, T_s = g.horizon, g.interval
        xh = self._ekf.xhat[:, due]
        x0, d = np.ascontiguousarray(xh[:6].T), np.ascontiguousarray(xh[6:].T)
        u_water = x0[:, 3] - (np.cos(x0[:, 2]) * d[:, 0] + np.sin(x0[:, 2]) * d[:, 1])
        tau_max, rate = (np.ascontiguousarray(np.broadcast_to(np.asarray(b, dtype=float).T, (K, 2)))
                         for b in self._bounds(u_water))
        tt = t + T_s * np.arange(1, N + 1)[:, None]  # (N, 1): node k's time, every element (M8)
        x_d, y_d, x1, y1, x2, y2, _, _ = (np.broadcast_to(v, (N, K)) for v in reference_kernel(tt, *self._refs[:, due]))
        V = np.hypot(x1, y1)
        omega = np.where(V > 1e-9, (x1 * y2 - y1 * x2) / np.maximum(V, 1e-9) ** 2, 0.0)
        psi_s, u_s, tau_u, tau_r, _ = trim(self.model, V, np.arctan2(y1, x1), omega, tuple(d.T))
        trim_u = tau_u[0].copy()
        refs = np.stack([x_d, y_d, np.cos(psi_s), np.sin(psi_s), u_s, omega,
                         np.clip(tau_u, -tau_max[:, 0], tau_max[:, 0]), np.clip(tau_r, -tau_max[:, 1], tau_max[:, 1])],
                        axis=2).transpose(1, 0, 2)  # (K, N, 8), (M2)'s target within (M4)
        U, X = self._U[due], self._X[due]
        tau, status, its, solve_time = np.zeros((K, 2)), np.zeros(K, dtype=np.int64), np.zeros(K, dtype=np.int64), \
            np.zeros(K)
        solve_batch(x0, d, np.ascontiguousarray(self._held_tau[:, due].T), U, X, self._has_plan[due],
                    t - self._t_last[due], np.ascontiguousarray(refs), tau_max, rate, g.weights(),
                    np.asarray(self.model.coefficients(), dtype=float), float(T_s), float(self.sample_period),
                    int(g.max_iter), float(g.step_tol), tau, status, its, solve_time)
        failed = status == 2  # this sample's command from the shifted plan; the next sample starts afresh
        self._failures[due] = np.where(failed, self._failures[due] + 1, 0)
        self._has_plan[due] = ~failed
        self._U[due], self._X[due] = U, X
        self._t_last[due] = t
        self._held_tau[:, due] = tau.T
        u_d, v_d = X[:, 0, 3], X[:, 0, 4]
        self._held_sig[:, due] = np.stack([solve_time, its.astype(float), status.astype(float), u_d, v_d,
                                           x0[:, 3] - u_d, x0[:, 4] - v_d, *d.T, u_water, trim_u])

    def compute(self, t: float, x: np.ndarray, ref: np.ndarray, z: np.ndarray) -> ControlOutput:
        """Where a sample is due (every ``sample_period``): the EKF (E3) on the measurement with the command held
        since the last sample, then the solve; else hold the last command and signals."""
        B = x.shape[1]
        if len(self._plans) != B:
            self.reset(B)
        due = np.flatnonzero(t >= self._t_last + self.sample_period - 1e-9)
        if len(due):
            last = self._t_last[due]
            self._ekf.step(due, np.asarray(x[:, due], dtype=float), self._held_tau[:, due],
                           np.where(np.isfinite(last), t - last, 0.0))
        refused = np.array([m is not None for m in self._refused], dtype=bool)
        self._t_last[due[refused[due]]] = t  # refused at design: no command, the run ends singular at its first sample
        due = due[~refused[due]]
        if self.solver == "compiled":
            self._solve_compiled(t, due)
        for i in due if self.solver == "qpoases" else ():
            xh = self._ekf.xhat[:, i]
            tau, sig = self._solve(t, xh[:6].copy(), xh[6:].copy(), i)
            self._held_tau[:, i] = tau
            self._held_sig[:, i] = sig
        singular = (self._failures >= self.gains.max_failures) | refused
        signals = {name: self._held_sig[j].copy() for j, name in enumerate(self.signal_names)}
        return ControlOutput(tau=self._held_tau.copy(), z_dot=np.zeros((0, B)), signals=signals, singular=singular)

    def singular_message(self, t: float, signals: dict[str, np.ndarray], i: int) -> str:
        if i < len(self._refused) and self._refused[i] is not None:
            return self._refused[i]
        return (f"{self.name}: the QP failed {self.gains.max_failures} samples in a row (last status "
                f"{int(signals['status'][i])}: {STATUS_TEXT.get(int(signals['status'][i]), '?')}) at t = {t:.3f} s")

    def config(self) -> dict[str, Any]:
        out = super().config()
        prog = self._program
        compiled = self.solver == "compiled"
        out["solver"] = {"method": "Gauss-Newton SQP, condensed multiple shooting, RK4 (M6)", "solver": self.solver,
                         "qp": ("Goldfarb-Idnani dual active set (numba), Cholesky when no row binds" if compiled else
                                "qpOASES (limits) / Cholesky (no limits), CasADi-generated condensing"),
                         "backend": "numba" if compiled else (prog.backend if prog else None),
                         "cache_key": prog.key if prog else None,
                         "actuators": self.actuators.as_dict()}
        out["estimator"] = {"method": "EKF (E3) of the augmented model (E1)",
                            "estimated": [n for n, e in zip(DISTURBANCE_NAMES, self.gains.estimated()) if e]}
        out["trim"] = self._trim_report  # (E4) per reference at design: largest |tau_u| (N), |tau_r| (N m), ratios
        return out
