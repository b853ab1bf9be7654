"""The compiled loop's speed with issue 21's features on: the row ``bench perf`` asks for (issue 21, section 5).

:func:`ocean_engine_rate` runs ``B`` runs of the suite ``ocean``'s settings (plant
``remus-prestero-propeller`` with its envelope and power column, 1 ms plant step, 20 Hz control, its
actuators, sensor noise and navigation layer) on its missions in its waters (tidal current and waves: the
water array is built before the loop, :mod:`bench.sim.currents`), in the compiled loop on ``threads``
threads, and returns the run-steps per second (a *run-step*: one plant step of one run, as in
:mod:`bench.studies.perf`). The compile (or the load from the cache) is paid outside the timing; the
preparation of the batch (the draws, the water, the law's design) is inside it, as a user meets it.
"""

from __future__ import annotations

import os
import time
from dataclasses import replace
from typing import Any

__all__ = ["OCEAN_CELLS", "ocean_engine_rate"]

#: The cells of the row: the suite ocean's missions and waters.
OCEAN_CELLS = [(c, d) for c in ("transit", "loiter", "survey", "figure-eight")
               for d in ("tidal", "tidal+waves-1m", "waves-1m", "waves-2m")]


def ocean_engine_rate(B: int = 1000, threads: int | None = 1, duration: float = 30.0, law: str = "smc",
                      repeat: int = 1) -> dict[str, Any]:
    """Run-steps per second of the compiled loop with navigation, waves and the propeller map on.

    Returns ``{"steps_per_s", "cpu_steps_per_s", "wall", "cpu", "runs", "run_steps", "statuses", "label"}``: the
    best of ``repeat`` timings (wall and this process's CPU seconds), ``B`` runs of ``duration`` s (first
    ``duration`` s of each mission). ``threads=None``: all cores.
    """
    from bench import registry
    from bench.scenarios.suites import resolve_suite
    from bench.sim.harness import simulate_batch

    suite = resolve_suite("ocean")
    plant = registry.plants.get(suite.plant)
    params = plant.params(suite.params)
    cells = [OCEAN_CELLS[i % len(OCEAN_CELLS)] for i in range(int(B))]
    cases = [registry.cases.get(c) for c, _ in cells]
    dists = [registry.disturbances.get(d) for _, d in cells]
    settings = replace(suite.simulation, duration=float(duration), error_bound=1e9)
    law_cls = registry.controllers.get(law)
    simulate_batch(law_cls(), cases[:2], dists[:2], params, settings=replace(settings, duration=0.05), plant=plant,
                   engine="numba", threads=threads)  # compile or load outside the timing
    best = None
    for _ in range(max(1, int(repeat))):
        c0, w0 = time.process_time(), time.perf_counter()
        res = simulate_batch(law_cls(), cases, dists, params, settings=settings, plant=plant, engine="numba",
                             threads=threads, keep_trace=False, metrics=True)
        wall, cpu = time.perf_counter() - w0, time.process_time() - c0
        if best is None or wall < best[0]:
            best = (wall, cpu, res)
    wall, cpu, res = best
    # a run that stopped early (stalled, reversed, diverged) took fewer steps: count the steps it ran
    steps = sum(int(round(min(r.t_end, duration) / settings.dt)) for r in res)
    statuses: dict[str, int] = {}
    for r in res:
        statuses[r.status] = statuses.get(r.status, 0) + 1
    th = "all cores" if threads is None else f"{threads} thread" + ("s" if threads > 1 else "")
    return {"steps_per_s": steps / wall, "cpu_steps_per_s": steps / cpu if cpu > 0 else float("nan"),
            "wall": wall, "cpu": cpu, "runs": len(res), "run_steps": steps, "statuses": statuses,
            "cores": os.cpu_count(),
            "label": f"(b) engine numba, B = {B}, {th}, metrics only, law `{law}`, suite ocean (propeller map, "
                     "envelope, navigation, tidal current and waves)"}
