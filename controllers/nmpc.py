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
(``docs/peers.md`` writes them out); (E1)-(E4) are :mod:`controllers.nmpc_estimator`'s.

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
in ``dtau`` (2N) with the Hessian ``J^T J``: Cholesky without limits, CasADi's
``qpoases`` with them; up to ``max_iter`` iterations (until ``max |dtau| <
step_tol``). Warm start (M7): the previous solution shifted by the elapsed time.

On a plant behind an allocation (``remus-prestero``, :mod:`plants.base`) the
actuator set bounds thrust and rudder angle: (M4)-(M5) are the force and moment
they give (``plant.forces``, default parameters) at the estimated surge through
the water ``u_water = u - (cos psi c_x + sin psi c_y)``, held along the horizon.
The command is the first input, clipped to (M4)-(M5). A failed QP sends the
shifted plan's first input (status 2); ``max_failures`` in a row: ``singular``.

Generated code: the condensed QP's function, CasADi-generated C compiled into
``<cache>/nmpc/<key>/nmpc_qp.so`` (``ctypes``); ``<key>`` hashes this module's
source, the model's coefficients, ``N`` and ``T_s`` (weights and ``dhat`` are
run-time parameters). Without a C compiler: CasADi's VM (``backend = "casadi"``).
"""

from __future__ import annotations

import contextlib
import ctypes
import hashlib
import math
import os
import shutil
import subprocess
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from bench.control import ControlOutput, Controller, Information, cache_dir, validate_gains
from bench.registry import controllers
from bench.scenarios.operation import IDEAL, Actuators
from bench.scenarios.references import reference_kernel
from controllers.nmpc_estimator import (DISTURBANCE_NAMES, DisturbanceEKF, require_detectable, rollout, trim,
                                        trim_check)
from plants.remus import PAPER, RemusParams

__all__ = ["NMPCController", "NMPCGains", "NMPCProgram", "STATUS_TEXT", "build_qp_function", "program"]

#: Bump when the formulation changes (part of the cache key with this file's source).
FORMULATION = "2"
#: Per-sample solver status (signal ``status``).
STATUS_TEXT = {0: "converged", 1: "iteration limit", 2: "QP failed: the shifted previous plan sent"}
N_WEIGHTS = 9  #: q_pos, q_heading, q_u, q_r, r_tau, r_dtau, q_terminal, u_min, q_umin
N_REF = 8  #: per node: x_d, y_d, cos psi_s, sin psi_s, u_s, omega_d, tau_u_s, tau_r_s
N_DIST = len(DISTURBANCE_NAMES)  #: c_x, c_y, d_u, d_r


# ---------------------------------------------------------------------------
# the condensed QP, built with CasADi (on a cache miss only)
# ---------------------------------------------------------------------------
def build_qp_function(coefficients: tuple[float, ...], N: int, T_s: float):
    """The CasADi function ``nmpc_qp(w, p) -> (H, g, A_u, b_u, Gamma, gamma, cost)`` of (M1)-(M6).

    ``w = (tau_0..tau_{N-1}, x_1..x_N)`` (``8N``, column by column), ``p = (x_0 (6), tau_prev (2),
    dhat (4), R (8N, node by node), weights (9))``. Outputs (dense): the condensed
    Gauss-Newton Hessian ``H`` (2N, 2N) and gradient ``g`` (2N) in ``dtau``;
    the surge rows ``u_k = A_u dtau + b_u`` (N); the state sensitivities
    ``dx = Gamma dtau + gamma`` (6N x 2N, 6N) and the cost at ``w``.
    """
    import casadi as ca

    M_1, M_2, M_3, X_u, Y_v, N_r, a_12, a_13, a_23 = coefficients

    def f(x, tau, d):  # (E1): eqs (1), (2), (36) in the current (c_x, c_y), as plants.remus.remus_kernel
        psi, u, v, r = x[2], x[3], x[4], x[5]
        c, s = ca.cos(psi), ca.sin(psi)
        u_c, v_c = c * d[0] + s * d[1], -s * d[0] + c * d[1]
        u_r, v_r = u - u_c, v - v_c
        return ca.vertcat(u * c - v * s, u * s + v * c, r,
                          M_1 * (X_u * u_r + a_23 * v_r * r + tau[0]) + d[2] + r * v_c,
                          M_2 * (Y_v * v_r + a_13 * u_r * r) - r * u_c,
                          M_3 * (N_r * r + a_12 * u_r * v_r + tau[1]) + d[3])

    xs, us, ds = ca.SX.sym("x", 6), ca.SX.sym("tau", 2), ca.SX.sym("d", N_DIST)
    k1 = f(xs, us, ds)
    k2 = f(xs + T_s / 2 * k1, us, ds)
    k3 = f(xs + T_s / 2 * k2, us, ds)
    k4 = f(xs + T_s * k3, us, ds)
    xn = xs + T_s / 6 * (k1 + 2 * k2 + 2 * k3 + k4)  # (M3)
    step = ca.Function("rk4", [xs, us, ds], [xn, ca.jacobian(xn, xs), ca.jacobian(xn, us)])

    U, X = ca.SX.sym("U", 2, N), ca.SX.sym("X", 6, N)
    x0, tp, D = ca.SX.sym("x0", 6), ca.SX.sym("tp", 2), ca.SX.sym("D", N_DIST)
    R, W = ca.SX.sym("R", N_REF, N), ca.SX.sym("W", N_WEIGHTS)
    q_pos, q_head, q_u, q_r, r_tau, r_dtau, q_term, u_min, q_umin = (W[i] for i in range(N_WEIGHTS))
    G_prev, g_prev, x_prev = ca.SX.zeros(6, 2 * N), ca.SX.zeros(6), x0
    J_rows, r_rows, A_u, b_u, Gs, gs = [], [], [], [], [], []
    for k in range(N):
        Fk, Ak, Bk = step(x_prev, U[:, k], D)
        G = ca.mtimes(Ak, G_prev)
        G[:, 2 * k:2 * k + 2] += Bk
        g = ca.mtimes(Ak, g_prev) + Fk - X[:, k]  # the gap closes in the linearisation
        xk, Rk = X[:, k], R[:, k]
        wpos = ca.sqrt(q_pos * (q_term if k == N - 1 else 1))
        u_prev = tp if k == 0 else U[:, k - 1]
        res = ca.vertcat(wpos * (xk[0] - Rk[0]), wpos * (xk[1] - Rk[1]),  # (M1)
                         ca.sqrt(q_head / 2) * (ca.cos(xk[2]) - Rk[2]), ca.sqrt(q_head / 2) * (ca.sin(xk[2]) - Rk[3]),
                         ca.sqrt(q_u) * (xk[3] - Rk[4]), ca.sqrt(q_r) * (xk[5] - Rk[5]),
                         ca.sqrt(q_umin) * ca.fmin(xk[3] - u_min, 0),
                         ca.sqrt(r_tau) * (U[:, k] - Rk[6:8]), ca.sqrt(r_dtau) * (U[:, k] - u_prev))  # (M2)
        Jx, Ju = ca.jacobian(res, xk), ca.jacobian(res, ca.vec(U))
        J_rows.append(ca.mtimes(Jx, G) + Ju)
        r_rows.append(res + ca.mtimes(Jx, g))
        A_u.append(G[3, :])
        b_u.append(xk[3] + g[3])
        Gs.append(G)
        gs.append(g)
        G_prev, g_prev, x_prev = G, g, xk
    J, r = ca.vertcat(*J_rows), ca.vertcat(*r_rows)
    w = ca.vertcat(ca.vec(U), ca.vec(X))
    p = ca.vertcat(x0, tp, D, ca.vec(R), W)
    outs = [ca.mtimes(J.T, J), ca.mtimes(J.T, r), ca.vertcat(*A_u), ca.vertcat(*b_u), ca.vertcat(*Gs),
            ca.vertcat(*gs), 0.5 * ca.dot(r, r)]
    return ca.Function("nmpc_qp", [w, p], [ca.densify(o) for o in outs])


# ---------------------------------------------------------------------------
# the compiled program (ctypes), cached on disk
# ---------------------------------------------------------------------------
def _cache_root() -> Path:
    return cache_dir() / "nmpc"


def cache_key(coefficients: tuple[float, ...], N: int, T_s: float) -> str:
    """What the generated code depends on: this module's source, the formulation, the model, ``N``, ``T_s``."""
    h = hashlib.sha256()
    h.update(Path(__file__).read_bytes())
    h.update(repr((FORMULATION, tuple(float(c) for c in coefficients), int(N), float(T_s))).encode())
    return h.hexdigest()[:20]


class NMPCProgram:
    """``evaluate(w, p)`` of :func:`build_qp_function`, from generated C code (ctypes) or CasADi's VM.

    ``backend``: ``"codegen"`` (compiled, the default when a C compiler is
    found or the library is already cached) or ``"casadi"``. ``built``: whether
    this process generated the code (a cache miss) or loaded it.
    """

    def __init__(self, coefficients: tuple[float, ...], N: int, T_s: float, backend: str = "auto"):
        self.N, self.T_s = int(N), float(T_s)
        self.n_w, self.n_p = 8 * self.N, 8 + N_DIST + N_REF * self.N + N_WEIGHTS
        n = 2 * self.N
        self.shapes = [(n, n), (n,), (self.N, n), (self.N,), (6 * self.N, n), (6 * self.N,), ()]
        self.key = cache_key(coefficients, N, T_s)
        self.folder = _cache_root() / self.key
        self.built = False
        lib = self.folder / "nmpc_qp.so"
        if backend == "auto":
            backend = "codegen" if (lib.exists() or _compiler()) else "casadi"
        self.backend = backend
        if backend == "codegen":
            try:
                if not lib.exists():
                    self._generate(coefficients, lib)
                self._load(lib)
            except (OSError, subprocess.CalledProcessError) as exc:  # no writable cache, or the compiler failed
                import warnings

                warnings.warn(f"nmpc: generated code unavailable ({type(exc).__name__}: {exc}); running the QP "
                              "function in CasADi's virtual machine", RuntimeWarning, stacklevel=2)
                backend = self.backend = "casadi"
        if backend == "casadi":
            self._fun = build_qp_function(coefficients, self.N, self.T_s)
            self.built = True
        elif backend != "codegen":
            raise ValueError(f"backend: found {backend!r}, expected auto, codegen or casadi")

    def _generate(self, coefficients, lib: Path) -> None:
        import casadi as ca

        fun = build_qp_function(coefficients, self.N, self.T_s)
        self.folder.mkdir(parents=True, exist_ok=True)
        tmp = self.folder / f".build-{os.getpid()}"
        tmp.mkdir(exist_ok=True)
        try:
            cg = ca.CodeGenerator("nmpc_qp.c", {"with_header": False})
            cg.add(fun)
            cg.generate(str(tmp) + os.sep)
            subprocess.run([_compiler(), "-O1", "-fPIC", "-shared", "-o", str(tmp / "nmpc_qp.so"),
                            str(tmp / "nmpc_qp.c"), "-lm"], check=True, capture_output=True)
            os.replace(tmp / "nmpc_qp.c", self.folder / "nmpc_qp.c")
            os.replace(tmp / "nmpc_qp.so", lib)  # atomic: a reader sees the whole library or none
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
        self.built = True

    def _load(self, lib: Path) -> None:
        dll = ctypes.CDLL(str(lib))
        self._c = dll.nmpc_qp
        self._c.restype = ctypes.c_int
        sz = [ctypes.c_longlong() for _ in range(4)]
        dll.nmpc_qp_work(*(ctypes.byref(s) for s in sz))
        n_arg, n_res, n_iw, n_w = (s.value for s in sz)
        self._iw = (ctypes.c_longlong * max(1, n_iw))()
        self._work = (ctypes.c_double * max(1, n_w))()
        self._out = [np.zeros(int(np.prod(s)) if s else 1) for s in self.shapes]
        self._w_in, self._p_in = np.zeros(self.n_w), np.zeros(self.n_p)
        dp = ctypes.POINTER(ctypes.c_double)
        self._arg = (dp * max(2, n_arg))(self._w_in.ctypes.data_as(dp), self._p_in.ctypes.data_as(dp))
        self._res = (dp * max(7, n_res))(*(o.ctypes.data_as(dp) for o in self._out))

    def evaluate(self, w: np.ndarray, p: np.ndarray) -> list[np.ndarray]:
        """``(H, g, A_u, b_u, Gamma, gamma, cost)`` at ``w``, ``p`` as numpy arrays (copies)."""
        if self.backend == "casadi":
            outs = self._fun(w, p)
            return [np.asarray(o).reshape(s) if s else float(o) for o, s in zip(outs, self.shapes)]
        self._w_in[:] = w
        self._p_in[:] = p
        if self._c(self._arg, self._res, self._iw, self._work, 0) != 0:
            raise RuntimeError("nmpc: generated QP function failed")
        out = []
        for o, s in zip(self._out, self.shapes):  # CasADi stores dense matrices column-major
            out.append(o.reshape(s[::-1]).T.copy() if len(s) == 2 else (o.copy() if s else float(o[0])))
        return out


@contextlib.contextmanager
def _quiet_stdout():
    """Redirect the process's file descriptor 1 to /dev/null (C libraries print there)."""
    import sys

    sys.stdout.flush()
    saved, null = os.dup(1), os.open(os.devnull, os.O_WRONLY)
    os.dup2(null, 1)
    try:
        yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)
        os.close(null)


def _compiler() -> str | None:
    return os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")


_PROGRAMS: dict[tuple, NMPCProgram] = {}


def program(coefficients: tuple[float, ...], N: int, T_s: float, backend: str = "auto") -> NMPCProgram:
    """The (process-wide shared) program for a model, horizon and interval."""
    key = (tuple(float(c) for c in coefficients), int(N), float(T_s), backend)
    if key not in _PROGRAMS:
        _PROGRAMS[key] = NMPCProgram(*key)
    return _PROGRAMS[key]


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
        for name in ("horizon", "max_iter", "max_failures"):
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
        """Which of :data:`~controllers.nmpc_estimator.DISTURBANCE_NAMES` the EKF estimates, (4,) bool."""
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

    def __init__(self, model: RemusParams = PAPER, gains: NMPCGains | None = None, **overrides: float):
        super().__init__(model, gains, **overrides)
        g = self.gains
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
        self.program()

    def program(self) -> NMPCProgram:
        if self._program is None:
            self._program = program(self.model.coefficients(), self.gains.horizon, self.gains.interval)
        return self._program

    def reset(self, batch: int) -> np.ndarray:
        """No integrators; clears the plans, the EKF, held commands and failure counts of ``batch`` elements."""
        self._plans: list[tuple[np.ndarray, np.ndarray] | None] = [None] * batch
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
        t0 = time.perf_counter()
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
        solve_time = time.perf_counter() - t0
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
        for i in due:
            if refused[i]:  # refused at design: no command, the run ends singular at its first sample
                self._t_last[i] = t
                continue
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
        out["solver"] = {"method": "Gauss-Newton SQP, condensed multiple shooting, RK4 (M6)",
                         "qp": "Cholesky (no limits) / qpOASES (limits)",
                         "backend": prog.backend if prog else None, "cache_key": prog.key if prog else None,
                         "actuators": self.actuators.as_dict()}
        out["estimator"] = {"method": "EKF (E3) of the augmented model (E1)",
                            "estimated": [n for n, e in zip(DISTURBANCE_NAMES, self.gains.estimated()) if e]}
        out["trim"] = self._trim_report  # (E4) per reference at design: largest |tau_u| (N), |tau_r| (N m), ratios
        return out
