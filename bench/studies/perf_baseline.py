"""``bench perf``, section (a): the baseline, plain ``scipy.integrate.solve_ivp`` loops of the same closed loop.

Written the way a user would without this project, the law and the plant as
Python functions on floats: (a1) the continuous loop, one ``solve_ivp`` (RK45)
call per run; (a2) the benchmark's sampled-data loop, one call per control
period; (a3) the (a1) loop as whole processes, one ``python`` process per run
(start-up and imports included), what ``bench run --all`` as a whole process is
compared to (issue 18).
"""

from __future__ import annotations

import sys
from typing import Any

import numpy as np

from bench.studies.perf_measure import (CELLS, DURATION, STEPS_PER_RUN, Meter, Row, _profile_call,
                                        run_subprocess)

__all__ = ["measure_solve_ivp", "measure_solve_ivp_processes", "miss_profiles", "solve_ivp_continuous",
           "solve_ivp_sampled"]


def _user_functions(controller, case, disturbance, params):
    """The law, the plant, the reference and the disturbance as a user calls them: Python on floats."""
    from bench.scenarios import disturbance_kernel, reference_kernel
    from bench.plants.remus import remus_rhs

    law = type(controller).kernel
    args = [float(a) for a in np.asarray(controller.kernel_args()).ravel()]
    rc, dc, P = case.coefficients(), disturbance.coefficients(), params.coefficients()

    def control(t, x, z):
        return law(*x, *z, *reference_kernel(t, *rc), *args)

    def plant(t, x, tau_u, tau_r):
        d_1, d_2 = disturbance_kernel(t, dc)
        return remus_rhs(x[2], x[3], x[4], x[5], tau_u, tau_r, d_1, d_2, *P)

    return control, plant


def solve_ivp_continuous(controller, case, disturbance, params, rtol=1e-3, atol=1e-6, duration=DURATION):
    """One ``solve_ivp`` call per run: the continuous closed loop, the integrators as ODE states."""
    from scipy.integrate import solve_ivp

    control, plant = _user_functions(controller, case, disturbance, params)
    nz = len(controller.state_names)

    def closed_loop(t, s):
        out = control(t, s[:6], s[6:])
        return [*plant(t, s, out[0], out[1]), *out[2:2 + nz]]

    y0 = np.concatenate([case.initial_state, np.zeros(nz)])
    t_eval = np.linspace(0.0, duration, int(round(duration * 100)) + 1)  # the same 100 Hz log
    return solve_ivp(closed_loop, (0.0, duration), y0, method="RK45", rtol=rtol, atol=atol, t_eval=t_eval)


def solve_ivp_sampled(controller, case, disturbance, params, duration=DURATION, period=1e-3):
    """The benchmark's sampled-data loop with ``solve_ivp``: control held over each period, one call each."""
    from scipy.integrate import solve_ivp

    control, plant = _user_functions(controller, case, disturbance, params)
    nz = len(controller.state_names)
    x = np.asarray(case.initial_state, dtype=float)
    z = np.zeros(nz)
    nfev = 0
    for k in range(int(round(duration / period))):
        t = k * period
        out = control(t, x, z)
        tau_u, tau_r = float(out[0]), float(out[1])
        sol = solve_ivp(lambda tt, xx: plant(tt, xx, tau_u, tau_r), (t, t + period), x, method="RK45",
                        rtol=1e-6, atol=1e-9)
        x = sol.y[:, -1]
        z = z + period * np.array([float(v) for v in out[2:2 + nz]])
        nfev += sol.nfev
    return x, nfev


def measure_solve_ivp(n_runs: int, log, short: float = 3.0) -> list[Row]:
    """(a1) on ``n_runs`` cells of the matrix at two tolerances; (a2) on ``short`` s of one cell, scaled to 30 s."""
    from bench import registry
    from bench.controllers.smc import PaperSMC
    from bench.plants.remus import PAPER

    picks = [CELLS[i] for i in np.unique(np.linspace(0, len(CELLS) - 1, n_runs).round().astype(int))]
    rows = []
    for rtol, atol, what in ((1e-3, 1e-6, "default tolerances rtol 1e-3, atol 1e-6"),
                             (1e-6, 1e-9, "rtol 1e-6, atol 1e-9")):
        walls, cpus, others, nfev = [], [], [], []
        for c, d in picks:
            ctrl = PaperSMC()
            ctrl.design(registry.cases.get(c).coefficients()[:, None])
            with Meter() as m:
                sol = solve_ivp_continuous(ctrl, registry.cases.get(c), registry.disturbances.get(d), PAPER,
                                           rtol, atol)
            walls.append(m.wall)
            cpus.append(m.cpu)
            others.append(m.others)
            nfev.append(sol.nfev)
        log(f"  solve_ivp continuous, {what}: {np.mean(walls) * 1e3:.0f} ms per run, mean nfev {np.mean(nfev):,.0f}")
        rows.append(Row(f"(a1) solve_ivp loop, continuous control, RK45 {what}", float(np.sum(walls)), len(picks),
                        note=f"{len(picks)} cells of the matrix; {np.mean(nfev):,.0f} RHS evaluations per run "
                             f"({1e6 * np.sum(walls) / np.sum(nfev):.0f} us each)",
                        cpu=float(np.sum(cpus)), others=float(np.mean(others)), extra={"nfev": nfev}))
    # (a2) the sampled-data loop, on 3 s of one cell (scaled to 30 s)
    c, d = "offset-line", "sinusoidal"
    with Meter() as m:
        _, nfev = solve_ivp_sampled(PaperSMC(), registry.cases.get(c), registry.disturbances.get(d), PAPER, short)
    scale = DURATION / short
    log(f"  solve_ivp sampled-data: {m.wall * scale:.1f} s per 30 s run")
    rows.append(Row("(a2) solve_ivp loop, sampled-data (ZOH 1 ms, one call per period), RK45 rtol 1e-6",
                    m.wall * scale, 1, note=f"{c} x {d}, measured on {short:g} s, scaled to 30 s; "
                    f"{nfev * scale:,.0f} RHS evaluations per run", cpu=m.cpu * scale, others=m.others))
    return rows


#: (a3): one run of the (a1) loop (default tolerances) in a fresh ``python`` process, as a user's script runs it
_PROCESS_SNIPPET = """
import sys
from bench import registry
from bench.studies.perf_baseline import solve_ivp_continuous
from bench.controllers.smc import PaperSMC
from bench.plants.remus import PAPER
case, dist = registry.cases.get(sys.argv[1]), registry.disturbances.get(sys.argv[2])
ctrl = PaperSMC()
ctrl.design(case.coefficients()[:, None])
print(solve_ivp_continuous(ctrl, case, dist, PAPER).nfev)
"""


def measure_solve_ivp_processes(n_runs: int, log) -> Row:
    """(a3): the (a1) loop at default tolerances as whole processes, one per run, on ``n_runs`` cells of the matrix.

    The row's time is per run (its ``runs`` is the number of processes): against ``bench run --all``'s whole
    process the ratio is 48 such processes (the four original laws' matrix) over that one process.
    """
    picks = [CELLS[i] for i in np.unique(np.linspace(0, len(CELLS) - 1, n_runs).round().astype(int))]
    walls, cpus, others = [], [], []
    run_subprocess([sys.executable, "-c", _PROCESS_SNIPPET, *picks[0]])  # untimed: warm, as bench run's row is
    for c, d in picks:
        r = run_subprocess([sys.executable, "-c", _PROCESS_SNIPPET, c, d])
        if r["rc"] != 0:
            log(f"  solve_ivp process {c} x {d}: exit {r['rc']}: {r['stderr'].strip()[-300:]}")
        walls.append(r["wall"])
        cpus.append(r["meter"].cpu)
        others.append(r["meter"].others)
    log(f"  solve_ivp loop as whole processes: {np.mean(walls):.2f} s wall, {np.mean(cpus):.2f} s CPU per run")
    return Row("(a3) solve_ivp loop as whole processes (one `python` per run: start-up, imports, one RK45 call at "
               "default tolerances)", float(np.sum(walls)), len(picks),
               note=f"{len(picks)} cells of the matrix, one process each", cpu=float(np.sum(cpus)),
               others=float(np.mean(others)))


def miss_profiles(solve_ivp_rows: list[Row], engine_ms: float) -> dict[str, str]:
    """Where (a1)'s ratio to the engine (``engine_ms`` per 30 s run) comes from: evaluations, not their cost; and a
    cProfile of one (a1) run."""
    from bench import registry
    from bench.controllers.smc import PaperSMC
    from bench.plants.remus import PAPER

    def one():
        ctrl = PaperSMC()
        solve_ivp_continuous(ctrl, registry.cases.get("circle"), registry.disturbances.get("sinusoidal"),
                             PAPER, 1e-6, 1e-9)
    a1 = [r for r in solve_ivp_rows if r.label.startswith("(a1)")]
    evals = ", ".join(f"{np.mean(r.extra['nfev']):,.0f} ({r.label.split('RK45 ')[1]})" for r in a1)
    per_eval = [1e3 * r.ms_per_run / np.mean(r.extra["nfev"]) for r in a1]
    engine_ns = engine_ms * 1e6 / STEPS_PER_RUN
    profiles: dict[str, Any] = {}
    profiles["solve_ivp loop (a1) against the engine: evaluations, not their cost"] = "\n".join([
        f"RHS evaluations per 30 s run, RK45 on the continuous loop: {evals}: adaptive steps of "
        f"{6e3 * DURATION / np.mean(a1[0].extra['nfev']):.0f} and "
        f"{6e3 * DURATION / np.mean(a1[-1].extra['nfev']):.0f} ms (6 evaluations per step);",
        "the engine, by the benchmark's definition (fixed 1 ms, ZOH): 30,000 law and 120,000 plant "
        f"evaluations (RK4), {150_000 / np.mean(a1[-1].extra['nfev']):.0f}x to "
        f"{150_000 / np.mean(a1[0].extra['nfev']):.0f}x more;",
        f"cost: one solve_ivp evaluation (one law, plant and disturbance evaluation, in Python on numpy "
        f"scalars, plus the solver's work) {per_eval[0]:.0f} us; one whole engine run-step (one law, "
        f"four plant and six disturbance evaluations) {engine_ns:.0f} ns, {1e3 * per_eval[0] / engine_ns:,.0f}x "
        "less.",
        "The compiled loop is bound by libm (sin, cos, tanh: see 'Where the compiled loop's time goes'); "
        "a 50x ratio to an adaptive continuous-time solve would need the engine to take fewer steps, "
        "i.e. a different benchmark (the sampled-data loop, a2, is the same closed loop)."])
    profiles["solve_ivp loop (a1), one run (circle x sinusoidal, rtol 1e-6), by own time"] = \
        _profile_call(one, 14, "tottime")
    return profiles
