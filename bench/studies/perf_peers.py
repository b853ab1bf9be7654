"""``bench perf``, section (g): the peers of issue 13, the compiled ``los`` and ``backstepping``, NMPC's solve times.

The NMPC's solve-time distribution on the suite ``remus`` and its ratio to IPOPT
(issue 18) is :mod:`bench.studies.perf_nmpc`'s (``measure``, ``markdown``),
called by :func:`bench.studies.perf.run_perf` in this section.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from bench.studies.perf_engine import measure_engine

__all__ = ["NMPC_TARGETS", "measure_nmpc_closed_loop", "measure_nmpc_ipopt", "measure_peers"]


NMPC_TARGETS = {"median": 2e-3, "p99": 10e-3}  # s per solve at N = 20


def measure_nmpc_closed_loop(backend: str, actuators: str | None, log, duration: float = 30.0) -> dict[str, Any]:
    """Per-sample solve times of ``nmpc`` in closed loop on the paper's three cases (no disturbance).

    ``backend``: ``codegen`` (generated C) or ``casadi`` (CasADi's VM);
    ``actuators``: an actuator preset file (the QP then has bounds: qpOASES), or None (Cholesky).
    """
    from bench import registry
    from bench.scenarios import SimSettings
    from bench.scenarios.operation import load_actuators
    from bench.analysis.metrics import position_error
    from bench.sim.harness import simulate_batch
    from bench.controllers import nmpc as nm

    act = load_actuators(actuators) if actuators else None
    settings = SimSettings(duration=duration) if act is None else \
        SimSettings(duration=duration, control_period=0.05, log_rate=20.0, actuators=act)
    cases = [registry.cases.get(c) for c in ("line", "offset-line", "circle")]
    none = registry.disturbances.get("none")
    ctrl = nm.NMPCController(solver="qpoases")  # issue 13's per-element path (the compiled one: perf_nmpc)
    ctrl._program = nm.program(ctrl.model.coefficients(), ctrl.gains.horizon, ctrl.gains.interval, backend)
    simulate_batch(ctrl, cases[:1], [none], settings=SimSettings(duration=0.1))  # load outside the timing
    t0 = time.perf_counter()
    res = simulate_batch(ctrl, cases, [none] * 3, settings=settings)
    wall = time.perf_counter() - t0
    times, its = [], []
    for r in res:  # one logged row per sample at 20 Hz; at 100 Hz logging every other sample is a repeat
        tr = r.trace
        step = max(1, int(round(ctrl.sample_period * float(settings.rate))))
        times.append(np.asarray(tr["solve_time"])[::step])
        its.append(np.asarray(tr["iterations"])[::step])
    t = np.concatenate(times)
    out = {"backend": backend, "qp": "qpOASES (bounds)" if act else "Cholesky (no bounds)",
           "median": float(np.median(t)), "p99": float(np.percentile(t, 99)), "max": float(t.max()),
           "iterations": float(np.mean(np.concatenate(its))), "samples": int(len(t)), "wall": wall,
           "status": [r.status for r in res],
           "ss_max": [float(position_error(r.trace)[np.asarray(r.trace["t"]) >= duration - 10].max())
                      if r.status == "ok" and duration >= 20 else math.nan for r in res]}
    log(f"  nmpc {backend}, {out['qp']}: median {1e3 * out['median']:.3f} ms, p99 {1e3 * out['p99']:.3f} ms "
        f"per solve ({out['samples']} samples, {out['iterations']:.2f} iterations each), batch {wall:.1f} s")
    return out


def measure_nmpc_ipopt(log, samples: int = 120) -> dict[str, Any]:
    """IPOPT on the same multiple-shooting NLP (M1)-(M3), warm-started from the previous solution, closed loop.

    The circle from rest, one solve every 50 ms, the plant integrated by RK4 at
    1 ms between samples (``samples`` x 50 ms). Returns per-solve times.
    """
    import casadi as ca

    from bench import registry
    from bench.scenarios.references import reference_kernel
    from bench.sim.engine import rk4_step
    from bench.controllers.nmpc import NMPCGains
    from bench.plants.remus import PAPER

    g = NMPCGains()
    N, T_s = g.horizon, g.interval
    M_1, M_2, M_3, X_u, Y_v, N_r, a_12, a_13, a_23 = PAPER.coefficients()

    def f(x, tau):
        return ca.vertcat(x[3] * ca.cos(x[2]) - x[4] * ca.sin(x[2]), x[3] * ca.sin(x[2]) + x[4] * ca.cos(x[2]), x[5],
                          M_1 * (X_u * x[3] + a_23 * x[4] * x[5] + tau[0]), M_2 * (Y_v * x[4] + a_13 * x[3] * x[5]),
                          M_3 * (N_r * x[5] + a_12 * x[3] * x[4] + tau[1]))

    opti = ca.Opti()
    X, U = opti.variable(6, N + 1), opti.variable(2, N)
    x0, tp, R = opti.parameter(6), opti.parameter(2), opti.parameter(6, N)
    J = 0
    for k in range(N):
        xk, uk = X[:, k], U[:, k]
        k1 = f(xk, uk)
        k2 = f(xk + T_s / 2 * k1, uk)
        k3 = f(xk + T_s / 2 * k2, uk)
        k4 = f(xk + T_s * k3, uk)
        opti.subject_to(X[:, k + 1] == xk + T_s / 6 * (k1 + 2 * k2 + 2 * k3 + k4))
        xn, Rk = X[:, k + 1], R[:, k]
        w = g.q_pos * (g.q_terminal if k == N - 1 else 1.0)
        prev = tp if k == 0 else U[:, k - 1]
        J += w * ((xn[0] - Rk[0]) ** 2 + (xn[1] - Rk[1]) ** 2) + g.q_heading * (1 - ca.cos(xn[2] - Rk[2])) \
            + g.q_u * (xn[3] - Rk[3]) ** 2 + g.q_r * (xn[5] - Rk[4]) ** 2 + g.q_umin * ca.fmin(xn[3] - g.u_min, 0) ** 2 \
            + g.r_tau * ca.sumsqr(uk) + g.r_dtau * ca.sumsqr(uk - prev)
    opti.subject_to(X[:, 0] == x0)
    opti.minimize(J)
    opti.solver("ipopt", {"expand": True, "print_time": False},
                {"print_level": 0, "sb": "yes", "warm_start_init_point": "yes", "max_iter": 100})
    coeffs = registry.cases.get("circle").coefficients()
    P = np.array(PAPER.coefficients())[:, None]
    D = np.zeros((16, 1))
    x = np.zeros((6, 1))
    tau = np.zeros(2)
    times, iters, errs = [], [], []
    for k in range(samples):
        t = k * 0.05
        tt = t + T_s * np.arange(1, N + 1)
        x_d, y_d, x1, y1, x2, y2, _, _ = (np.broadcast_to(v, tt.shape) for v in reference_kernel(tt, *coeffs))
        V = np.hypot(x1, y1)
        om = (x1 * y2 - y1 * x2) / V ** 2
        chi = np.arctan2(y1, x1) - np.arctan(-PAPER.a_13 * om / PAPER.Y_v)
        opti.set_value(x0, x[:, 0])
        opti.set_value(tp, tau)
        opti.set_value(R, np.vstack([x_d, y_d, chi, V, om, np.zeros(N)]))
        t0 = time.perf_counter()
        try:
            sol = opti.solve()
            stats = sol.stats()
            U_sol, X_sol = sol.value(U), sol.value(X)
        except RuntimeError:  # a failed solve: hold the previous command
            stats = opti.stats()
            U_sol, X_sol = opti.debug.value(U), opti.debug.value(X)
        times.append(time.perf_counter() - t0)
        iters.append(stats.get("iter_count", -1))
        opti.set_initial(U, np.hstack([U_sol[:, 1:], U_sol[:, -1:]]))
        opti.set_initial(X, np.hstack([X_sol[:, 1:], X_sol[:, -1:]]))
        tau = np.asarray(U_sol[:, 0]).ravel()
        for j in range(50):
            x = rk4_step(x, t + j * 1e-3, 1e-3, tau[:, None], P, D)
        ref = reference_kernel(t + 0.05, *coeffs)
        errs.append(float(np.hypot(x[0, 0] - ref[0], x[1, 0] - ref[1])))
    t_ = np.asarray(times)
    out = {"median": float(np.median(t_)), "p99": float(np.percentile(t_, 99)), "max": float(t_.max()),
           "iterations": float(np.mean(iters)), "samples": samples, "final_error": errs[-1]}
    log(f"  nmpc ipopt (warm-started, exact Hessian): median {1e3 * out['median']:.2f} ms, p99 "
        f"{1e3 * out['p99']:.2f} ms per solve, {out['iterations']:.1f} iterations; error at "
        f"{samples * 0.05:g} s {errs[-1]:.3g} m")
    return out


def measure_peers(repeat: int, log, quick: bool = False, nmpc: bool = True) -> dict[str, Any]:
    """(g): the compiled loop with ``los`` and ``backstepping`` (B = 1000, one thread), NMPC's solve times (unless
    not ``nmpc``). ``quick``: 1 s runs (scaled to 30 s), the NMPC on 5 s runs and IPOPT on 40 samples."""
    out: dict[str, Any] = {"engine": []}
    for law in ("los", "backstepping"):
        row = measure_engine(1000, 1, "numba", False, repeat, 1.0 if quick else 30.0, law=law)
        log(f"  {row.label}: {row.steps_per_s / 1e6:.2f} M run-steps/s")
        out["engine"].append(row)
    if not nmpc:
        return out
    long = 5.0 if quick else 30.0
    out["nmpc"] = [measure_nmpc_closed_loop("codegen", None, log, duration=long),
                   measure_nmpc_closed_loop("codegen", "datasets/actuators/remus-limits.toml", log, duration=long),
                   measure_nmpc_closed_loop("casadi", None, log, duration=5.0)]
    try:
        out["ipopt"] = measure_nmpc_ipopt(log, samples=40 if quick else 120)
    except Exception as exc:  # pragma: no cover - a missing plugin
        log(f"  nmpc ipopt failed: {type(exc).__name__}: {exc}")
    return out
