"""The NMPC's solve times in closed loop on the suite ``remus`` (issue 18): compiled solver, qpOASES path, IPOPT.

:func:`measure` runs the suite's NMPC (``datasets/gains/nmpc-remus.toml``, the
identified design model, ``remus-prestero`` with its thrust and rudder limits: the QP
has bounds (M4)-(M5)) in this process, once per solver of
:data:`bench.controllers.nmpc.SOLVERS`, and reads the per-sample ``solve_time`` signal
(s, the SQP iterations of one element: one logged row per 50 ms sample), measured here
as the thread's CPU time (the compiled call's ``clock_gettime(CLOCK_THREAD_CPUTIME_ID)``,
the qpOASES path's ``time.thread_time``): on a shared machine the wall clock's tail
is the scheduler's, not the solver's.
During the compiled run it samples problems (every element's estimate, held command,
previous plan, references, bounds) and then solves each again three ways, one at a
time: the compiled solver (:func:`bench.controllers.nmpc_solver.solve_batch`, ``K = 1``),
and IPOPT (CasADi ``nlpsol``) on the same NLP, (M1)-(M5) with the exact Hessian,
started from the same warm start (the shifted plan (M7), primal only: IPOPT takes no
active set) and run to convergence. Reported: median, p90, p99, max per solve (s),
the IPOPT-to-compiled ratio of medians on the sampled problems, and how far the
compiled real-time iterations' cost lies above IPOPT's converged one.

``quick=True`` (``bench perf --quick``; <= 15 s): 4 cells of 10 s (transit, loiter x
current-0.3, current-varying: from the start, so the bounds bind more often than on average), 50 sampled
problems; the qpOASES row only if its generated code is already cached (a cold
build is ~45 s; the row then says so). ``quick=False``: the 12 cells at their
durations, 200 problems. CPU times still vary with the machine's load (caches,
frequency): compare the rows of one run (ratios side by side), not runs of different days.
"""

from __future__ import annotations

import math
import os
import time
from contextlib import contextmanager
from typing import Any

import numpy as np

__all__ = ["markdown", "measure"]

QUICK_CELLS = (("transit", "loiter"), ("current-0.3", "current-varying"))  #: cases x disturbances, 10 s each
TARGETS = {"median": 0.15e-3, "p99": 0.5e-3}  #: s per solve with bounds (issue 18)


def _stats(t) -> dict[str, float]:
    t = np.asarray(t, dtype=float)
    return {"median": float(np.median(t)), "p90": float(np.percentile(t, 90)), "p99": float(np.percentile(t, 99)),
            "max": float(t.max()), "samples": int(len(t))}


@contextmanager
def _solver(name: str):
    """Every NMPC built inside runs ``name``; the batch stays in this process (no sweep worker)."""
    from bench.controllers import nmpc

    saved, env = nmpc.SOLVER, os.environ.get("AUV_BENCH_WORKERS")
    nmpc.SOLVER = name
    os.environ["AUV_BENCH_WORKERS"] = "0"
    try:
        yield
    finally:
        nmpc.SOLVER = saved
        if env is None:
            os.environ.pop("AUV_BENCH_WORKERS", None)
        else:
            os.environ["AUV_BENCH_WORKERS"] = env


def _closed_loop(solver: str, quick: bool, record: list | None = None, every: int = 1) -> dict[str, Any]:
    """The suite's NMPC runs with ``solver``; ``record``: where to append sampled problems (every ``every``-th call)."""
    from bench.analysis.metrics import position_error
    from bench.studies.matrix import plan_runs, run_plan
    from bench.controllers import nmpc_solver

    cells = QUICK_CELLS if quick else None
    real = nmpc_solver.solve_batch
    calls = [0]

    def timed(*args):  # the thread's CPU time per solve (clock 3), not the wall clock of a shared machine
        if record is not None and calls[0] % every == 0:
            record.append([np.array(a, copy=True) if isinstance(a, np.ndarray) else a for a in args])
        calls[0] += 1
        return real(*args, 3)

    if cells is None:
        plans = [plan_runs(controllers="nmpc", suite="remus", recordings=False)]
    else:  # one batch of four runs
        plans = [plan_runs(controllers="nmpc", suite="remus", cases=list(cells[0]), disturbances=list(cells[1]),
                           duration=10.0, recordings=False)]
    t0 = time.perf_counter()
    results = []
    from bench.controllers import nmpc

    with _solver(solver):
        nmpc_solver.solve_batch = timed
        nmpc.SOLVE_CLOCK = time.thread_time
        try:
            for plan in plans:
                results += run_plan(*plan, progress=False, model=plan.model, gains=plan.gains,
                                    warnings=plan.warnings, plant=plan.plant)
        finally:
            nmpc_solver.solve_batch = real
            nmpc.SOLVE_CLOCK = time.perf_counter
    wall = time.perf_counter() - t0
    times = np.concatenate([np.asarray(r.trace["solve_time"]) for r in results])
    its = np.concatenate([np.asarray(r.trace["iterations"]) for r in results])
    out = {"solver": solver, **_stats(times), "iterations": float(its.mean()), "wall": wall,
           "runs": len(results), "ok": sum(r.status == "ok" for r in results)}
    ss = []
    for r in results:
        t = np.asarray(r.trace["t"])
        if r.status == "ok":
            ss.append(float(position_error(r.trace)[t >= t[-1] - min(20.0, 0.5 * t[-1])].max()))
    out["tail_max_error"] = max(ss) if ss else math.nan  # m: the last 20 s (10 s runs: 5 s) of every ok run
    out["cells"] = [(r.case, r.disturbance) for r in results]
    out["_traces"] = results
    return out


def _ipopt_solver(coefficients, N: int, T_s: float):
    """IPOPT on (M1)-(M5) with the exact Hessian: ``solve(w0, p) -> (w, iterations, ok)``; ``w = (U, X)`` flat as
    :func:`bench.controllers.nmpc_codegen.build_qp_function`'s, ``p = (x0, tp, tp_box, d, R (N x 8), W, tau_max, rate,
    dt_first)``."""
    import casadi as ca

    M_1, M_2, M_3, X_u, Y_v, N_r, a_12, a_13, a_23 = coefficients

    def f(x, tau, d):  # (E1), as build_qp_function's
        c, s = ca.cos(x[2]), ca.sin(x[2])
        u_c, v_c = c * d[0] + s * d[1], -s * d[0] + c * d[1]
        u_r, v_r = x[3] - u_c, x[4] - v_c
        return ca.vertcat(x[3] * c - x[4] * s, x[3] * s + x[4] * c, x[5],
                          M_1 * (X_u * u_r + a_23 * v_r * x[5] + tau[0]) + d[2] + x[5] * v_c,
                          M_2 * (Y_v * v_r + a_13 * u_r * x[5]) - x[5] * u_c,
                          M_3 * (N_r * x[5] + a_12 * u_r * v_r + tau[1]) + d[3])

    U, X = ca.SX.sym("U", 2, N), ca.SX.sym("X", 6, N)
    x0, tp, tpb, D = ca.SX.sym("x0", 6), ca.SX.sym("tp", 2), ca.SX.sym("tpb", 2), ca.SX.sym("D", 4)
    R, W, tmax, rate, dt1 = (ca.SX.sym("R", 8, N), ca.SX.sym("W", 9), ca.SX.sym("tmax", 2), ca.SX.sym("rate", 2),
                             ca.SX.sym("dt1"))
    q_pos, q_head, q_u, q_r, r_tau, r_dtau, q_term, u_min, q_umin = (W[i] for i in range(9))
    J, gaps, rows = 0, [], []
    xp = x0
    for k in range(N):
        uk = U[:, k]
        k1 = f(xp, uk, D)
        k2 = f(xp + T_s / 2 * k1, uk, D)
        k3 = f(xp + T_s / 2 * k2, uk, D)
        k4 = f(xp + T_s * k3, uk, D)
        gaps.append(X[:, k] - (xp + T_s / 6 * (k1 + 2 * k2 + 2 * k3 + k4)))  # (M3)
        xk, Rk = X[:, k], R[:, k]
        w = q_pos * (q_term if k == N - 1 else 1)
        prev = tp if k == 0 else U[:, k - 1]
        J += (w * ((xk[0] - Rk[0]) ** 2 + (xk[1] - Rk[1]) ** 2)  # (M1)
              + q_head / 2 * ((ca.cos(xk[2]) - Rk[2]) ** 2 + (ca.sin(xk[2]) - Rk[3]) ** 2)
              + q_u * (xk[3] - Rk[4]) ** 2 + q_r * (xk[5] - Rk[5]) ** 2 + q_umin * ca.fmin(xk[3] - u_min, 0) ** 2
              + r_tau * ca.sumsqr(uk - Rk[6:8]) + r_dtau * ca.sumsqr(uk - prev))  # (M2)
        rows.append((uk - tpb) / (rate * dt1) if k == 0 else (uk - U[:, k - 1]) / (rate * T_s))  # (M5), scaled
        rows.append(uk / tmax)  # (M4), scaled: |.| <= 1
        xp = xk
    p = ca.vertcat(x0, tp, tpb, D, ca.vec(R), W, tmax, rate, dt1)
    nlp = {"x": ca.vertcat(ca.vec(U), ca.vec(X)), "p": p, "f": J, "g": ca.vertcat(*gaps, *rows)}
    solver = ca.nlpsol("nmpc_ipopt", "ipopt", nlp, {"print_time": False, "ipopt": {
        "print_level": 0, "sb": "yes", "max_iter": 100, "tol": 1e-8}})
    n_gap, n_row = 6 * N, 4 * N
    lbg = np.concatenate([np.zeros(n_gap), -np.ones(n_row)])
    ubg = np.concatenate([np.zeros(n_gap), np.ones(n_row)])

    def solve(w0, pv):
        sol = solver(x0=w0, p=pv, lbg=lbg, ubg=ubg)
        st = solver.stats()
        return np.asarray(sol["x"]).ravel(), int(st.get("iter_count", -1)), bool(st.get("success", False)), \
            float(sol["f"])

    return solve


def _gn_cost(w, pv, N, T_s, coefficients) -> float:
    """(M1)-(M2) at ``w`` with the states re-simulated from ``x0`` (the plan's true cost, no gaps)."""
    from bench.controllers.nmpc_solver import rollout

    U = w[:2 * N].reshape(N, 2)
    x0, tp, d = pv[:6], pv[6:8], pv[10:14]
    R = pv[14:14 + 8 * N].reshape(N, 8)
    Wt = pv[14 + 8 * N:23 + 8 * N]
    q_pos, q_head, q_u, q_r, r_tau, r_dtau, q_term, u_min, q_umin = Wt
    X = np.empty((N, 6))
    rollout(x0, np.ascontiguousarray(U), d, np.asarray(coefficients, dtype=float), T_s, X)
    w_k = np.full(N, q_pos)
    w_k[-1] *= q_term
    prev = np.vstack([tp, U[:-1]])
    return float(np.sum(w_k * ((X[:, 0] - R[:, 0]) ** 2 + (X[:, 1] - R[:, 1]) ** 2))
                 + q_head / 2 * np.sum((np.cos(X[:, 2]) - R[:, 2]) ** 2 + (np.sin(X[:, 2]) - R[:, 3]) ** 2)
                 + q_u * np.sum((X[:, 3] - R[:, 4]) ** 2) + q_r * np.sum((X[:, 5] - R[:, 5]) ** 2)
                 + q_umin * np.sum(np.minimum(X[:, 3] - u_min, 0) ** 2)
                 + r_tau * np.sum((U - R[:, 6:8]) ** 2) + r_dtau * np.sum((U - prev) ** 2))


def _sampled(problems: list, n: int) -> dict[str, Any]:
    """The compiled solver and IPOPT, one problem at a time, on ``n`` sampled problems (each from its warm start)."""
    from bench.controllers import nmpc_solver as ns

    rng = np.random.default_rng(0)
    items = [(a, e) for a in problems for e in range(len(a[0]))]
    pick = rng.choice(len(items), size=min(n, len(items)), replace=False)
    (x0, d, tp, U, X, has, el, refs, tmax, rate, W, c, T_s, dt1, max_iter, tol, *_) = items[pick[0]][0]
    N = U.shape[1]
    ipopt = _ipopt_solver(tuple(c), N, T_s)
    a0 = [np.ascontiguousarray(v[:1]) for v in items[pick[0]][0][:10]]
    ns.solve_batch(*a0, W, c, T_s, dt1, max_iter, tol, np.zeros((1, 2)), np.zeros(1, dtype=np.int64),
                   np.zeros(1, dtype=np.int64), np.zeros(1), 3)  # compiled (or loaded) outside the timing
    t_c, t_i, its_i, excess, fails = [], [], [], [], 0
    cpu_c, cpu_i = 0.0, 0.0
    for j in pick:
        a, e = items[j]
        x0, d, tp, U, X, has, el, refs, tmax, rate, W, c, T_s, dt1, max_iter, tol = a[:16]
        one = lambda v: np.ascontiguousarray(v[e:e + 1])  # noqa: E731
        args = [one(v) for v in (x0, d, tp, U, X, has, el, refs, tmax, rate)]
        outs = [np.zeros((1, 2)), np.zeros(1, dtype=np.int64), np.zeros(1, dtype=np.int64), np.zeros(1)]
        U0, X0 = args[3].copy(), args[4].copy()  # the warm start (M7): the shift, no iteration
        ns.solve_batch(*args[:3], U0, X0, *args[5:], W, c, T_s, dt1, 0, tol, *outs)
        Uc, Xc = args[3].copy(), args[4].copy()
        c0 = time.process_time()
        ns.solve_batch(*args[:3], Uc, Xc, *args[5:], W, c, T_s, dt1, max_iter, tol, *outs, 3)
        cpu_c += time.process_time() - c0
        t_c.append(float(outs[3][0]))
        tpb = np.clip(tp[e], -tmax[e], tmax[e])
        big = lambda v: np.where(np.isfinite(v), v, 1e30)  # noqa: E731  (no bound: a scaled row that never binds)
        pv = np.concatenate([x0[e], tp[e], tpb, d[e], refs[e].ravel(), W, big(tmax[e]), big(rate[e]), [dt1]])
        w0 = np.concatenate([U0[0].ravel(), X0[0].ravel()])
        t0, c0 = time.thread_time(), time.process_time()
        w, its, ok, f_ip = ipopt(w0, pv)
        t_i.append(time.thread_time() - t0)
        cpu_i += time.process_time() - c0
        its_i.append(its)
        fails += not ok
        if ok:
            f_gn = _gn_cost(np.concatenate([Uc[0].ravel(), Xc[0].ravel()]), pv, N, T_s, c)
            f_ref = _gn_cost(w, pv, N, T_s, c)
            excess.append((f_gn - f_ref) / max(abs(f_ref), 1e-12))
    out = {"compiled": _stats(t_c), "ipopt": _stats(t_i) if t_i else None,
           "ipopt_iterations": float(np.mean(its_i)) if its_i else math.nan, "ipopt_failed": fails,
           "compiled_cpu_mean": cpu_c / max(1, len(t_c)), "ipopt_cpu_mean": cpu_i / max(1, len(t_i))}
    if t_i:
        out["ratio_median"] = out["ipopt"]["median"] / out["compiled"]["median"]
        out["ratio_cpu"] = out["ipopt_cpu_mean"] / max(out["compiled_cpu_mean"], 1e-12)  # process CPU time: load-proof
        out["cost_excess_median"] = float(np.median(excess)) if excess else math.nan
        out["cost_excess_p90"] = float(np.percentile(excess, 90)) if excess else math.nan
    return out


def _qpoases_cached() -> bool:
    """Whether the qpOASES path's generated code for the suite's design model is in the cache already."""
    from bench.studies.matrix import plan_runs
    from bench.controllers.nmpc import NMPCGains
    from bench.controllers.nmpc_codegen import _cache_root, cache_key

    plan = plan_runs(controllers="nmpc", suite="remus", recordings=False)
    g = NMPCGains(**plan.gains.get("nmpc", {}))
    return (_cache_root() / cache_key(plan.model.coefficients(), g.horizon, g.interval) / "nmpc_qp.so").exists()


def measure(quick: bool) -> dict[str, Any]:
    """The closed-loop solve-time distributions (s per solve, with bounds) on the suite ``remus``: ``compiled`` and
    ``qpoases`` rows, and ``sampled`` (the compiled solver and IPOPT on the same sampled problems)."""
    t0 = time.perf_counter()
    problems: list = []
    res: dict[str, Any] = {"quick": bool(quick), "targets": dict(TARGETS)}
    res["compiled"] = _closed_loop("compiled", quick, problems, every=7)
    if quick and not _qpoases_cached():
        res["qpoases"] = {"solver": "qpoases", "skipped": "its generated code is not cached (a ~45 s build): "
                                                          "run `bench perf` without --quick once"}
    else:
        res["qpoases"] = _closed_loop("qpoases", quick)
        a, b = res["compiled"].pop("_traces"), res["qpoases"].pop("_traces")
        diffs = {}
        for col in ("x", "y", "thrust_cmd", "delta_r_cmd"):
            diffs[col] = max(float(np.max(np.abs(np.asarray(ra.trace[col]) - np.asarray(rb.trace[col]))))
                             for ra, rb in zip(a, b) if len(ra.trace["t"]) == len(rb.trace["t"]))
        res["trace_difference"] = diffs  # m, N, rad: the largest over the runs
        res["speedup_median"] = res["qpoases"]["median"] / res["compiled"]["median"]
    res["compiled"].pop("_traces", None)
    res["sampled"] = _sampled(problems, 50 if quick else 200)
    res["wall"] = time.perf_counter() - t0
    return res


def markdown(result: dict[str, Any]) -> str:
    """The section of ``reports/perf.md``: one table of solve times (ms), the ratios, the targets met or not."""
    ms = lambda v: f"{1e3 * v:.3f}"  # noqa: E731
    L = ["## NMPC solve time per sample on the suite remus (issue 18)", "",
         "`nmpc` with the suite's gains (`datasets/gains/nmpc-remus.toml`), the identified design model, "
         "`remus-prestero` with its 10 N thrust and 15 deg rudder limits (the QP has bounds (M4)-(M5)), N = 20, "
         f"Gauss-Newton SQP (`max_iter` = 2). {'Quick: 4 cells of 10 s.' if result.get('quick') else 'All 12 cells.'}"
         " Thread CPU time per solve (`solve_time`, one element's SQP iterations; inside the compiled batch call "
         "for the compiled solver); both solvers side by side in one process.", "",
         "| solver | median (ms) | p90 (ms) | p99 (ms) | max (ms) | solves | iterations "
         "| runs; worst error at the end |",
         "|---|---|---|---|---|---|---|---|"]
    for key, label in (("compiled", "compiled (numba, Goldfarb-Idnani), whole batch per call"),
                       ("qpoases", "qpOASES path (CasADi-generated C per element from Python)")):
        r = result.get(key, {})
        if "skipped" in r:
            L.append(f"| {label} | skipped: {r['skipped']} | | | | | | |")
        elif r:
            L.append(f"| {label} | {ms(r['median'])} | {ms(r['p90'])} | {ms(r['p99'])} | {ms(r['max'])} | "
                     f"{r['samples']} | {r['iterations']:.2f} | {r['ok']} of {r['runs']} ok; "
                     f"{r['tail_max_error']:.3f} m |")
    s = result.get("sampled", {})
    if s.get("ipopt"):
        c, i = s["compiled"], s["ipopt"]
        L += ["", f"On {c['samples']} problems sampled from the compiled run, each from the same warm start: "
              f"compiled {ms(c['median'])} ms median ({ms(c['p99'])} ms p99, thread CPU time), IPOPT (exact "
              "Hessian, to "
              f"convergence, {s['ipopt_iterations']:.1f} iterations) {ms(i['median'])} ms median ({ms(i['p99'])} "
              f"ms p99): ratio {s['ratio_median']:.0f}x (of mean CPU time per solve: {s['ratio_cpu']:.0f}x, "
              f"{1e3 * s['compiled_cpu_mean']:.3f} against {1e3 * s['ipopt_cpu_mean']:.3f} ms). The real-time "
              "iterations' plan costs "
              f"{100 * s['cost_excess_median']:.2g} % more than IPOPT's optimum (median; p90 "
              f"{100 * s['cost_excess_p90']:.2g} %; cost re-simulated without gaps)."]
    if "speedup_median" in result:
        d = result["trace_difference"]
        L += ["", f"Compiled against qpOASES path: {result['speedup_median']:.1f}x on the median; traces differ "
              f"by at most {d['x']:.2g} m (x), {d['y']:.2g} m (y), {d['thrust_cmd']:.2g} N (thrust), "
              f"{d['delta_r_cmd']:.2g} rad (rudder)."]
    r = result.get("compiled", {})
    if r:
        t = result["targets"]
        L += ["", f"Targets (issue 18): median <= {ms(t['median'])} ms: "
              f"{'met' if r['median'] <= t['median'] else 'NOT met'}; p99 <= {ms(t['p99'])} ms: "
              f"{'met' if r['p99'] <= t['p99'] else 'NOT met'}."]
    return "\n".join(L) + "\n"
