"""The NMPC's condensed QP (M1)-(M6) as a CasADi function, generated C cached on disk: the reference path.

References
----------
J. A. E. Andersson et al., "CasADi", Math. Prog. Comp. 11, 2019 (the model, its
derivatives, the generated C). The labels (M1)-(M8) are :mod:`bench.controllers.nmpc`'s
(``docs/peers.md`` writes them out).

:func:`build_qp_function` is the formulation written in CasADi: the oracle of the
compiled solver :mod:`bench.controllers.nmpc_solver` (``tests/test_nmpc_solver.py``) and,
compiled into ``<cache>/nmpc/<key>/nmpc_qp.so`` (``ctypes``), the condensing of the
reference solver path ``NMPCController(solver="qpoases")`` (one element at a time
from Python, CasADi's ``qpoases``). ``<key>`` hashes this module's source, the
formulation, the model's coefficients, ``N`` and ``T_s`` (weights and ``dhat`` are
run-time parameters). Without a C compiler: CasADi's VM (``backend = "casadi"``).
"""

from __future__ import annotations

import contextlib
import ctypes
import hashlib
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np

from bench.control import cache_dir
from bench.controllers.nmpc_estimator import DISTURBANCE_NAMES

__all__ = ["FORMULATION", "N_DIST", "N_REF", "N_WEIGHTS", "NMPCProgram", "build_qp_function", "cache_key",
           "program"]

#: Bump when the formulation changes (part of the cache key with this file's source).
FORMULATION = "2"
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
