"""``bench perf``, sections (b) and (f): the batched engine's rows, where its time goes, its compile time.

(b) :func:`bench.sim.harness.simulate_batch` at B = 1, 48 and 1000, on one
thread and on all cores, numba and numpy loops, on the paper plant and on
``remus-prestero``; the CPU per run-step with the paper's law and with no law;
rows other rooms add (:data:`EXTRA_ROW_MODULES`). (f) the compiled loops'
compile time, cold (an empty cache) and warm.
"""

from __future__ import annotations

import contextlib
import importlib
import json
import math
import os
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

from bench.studies.perf_measure import (CELLS, DURATION, TARGETS, Row, _best, _mb, _profile_call,
                                        run_subprocess)

__all__ = ["EXTRA_ROW_MODULES", "PRESTERO_CELLS", "engine_breakdown", "measure_compile", "measure_engine",
           "measure_engine_section"]


def _batch(B: int):
    from bench import registry

    cells = [CELLS[i % len(CELLS)] for i in range(B)]
    return [registry.cases.get(c) for c, _ in cells], [registry.disturbances.get(d) for _, d in cells]


#: The cells of the engine row on ``remus-prestero``: the missions (their first 30 s) in still water and currents.
PRESTERO_CELLS = [(c, d) for c in ("transit", "loiter", "survey", "figure-eight")
                  for d in ("none", "current-0.3", "current-varying")]


def measure_engine(B: int, threads: int | None, engine: str, keep_trace: bool, repeat: int,
                   duration: float = DURATION, plant: str | None = None, law: str = "smc") -> Row:
    """One engine row: the paper's SMC (or ``law``) on ``B`` cells of the paper's matrix (default), or with ``plant``
    (``remus-prestero``) on the missions in still water and currents (:data:`PRESTERO_CELLS`), its actuator
    preset and the suite ``remus``'s steps (plant 1 ms, control 20 Hz)."""
    from bench import registry
    from bench.sim.harness import simulate_batch
    from bench.scenarios import SimSettings

    PaperSMC = registry.controllers.get(law)  # noqa: N806 - the law measured (smc unless stated)

    extra: dict[str, Any] = {}
    if plant is None:
        cases, dists = _batch(B)
        settings = SimSettings(duration=duration)
    else:
        from bench.scenarios.operation import parse_actuators

        cells = [PRESTERO_CELLS[i % len(PRESTERO_CELLS)] for i in range(B)]
        cases = [registry.cases.get(c) for c, _ in cells]
        dists = [registry.disturbances.get(d) for _, d in cells]
        settings = SimSettings(duration=duration, control_period=0.05, log_rate=20.0, error_bound=1e9,
                               actuators=parse_actuators(plant, "perf"))  # the suite remus's steps: 1 ms, 20 Hz
        extra = {"plant": registry.plants.get(plant)}
    simulate_batch(PaperSMC(), cases[:2], dists[:2], settings=replace(settings, duration=settings.control_period),
                   engine=engine,
                   threads=threads, **extra)  # compile or load outside the timing

    def go():
        return simulate_batch(PaperSMC(), cases, dists, settings=settings, engine=engine, threads=threads,
                              keep_trace=keep_trace, metrics=not keep_trace, **extra)

    m, peak, res = _best(go, repeat)
    scale = DURATION / duration
    if engine == "numpy":
        th = "one thread (numpy)"
    else:
        th = "all cores" if threads is None else f"{threads} thread" + ("s" if threads > 1 else "")
    label = (f"(b) engine {engine}, B = {B}, {th}, {'traces' if keep_trace else 'metrics only'}"
             + ("" if law == "smc" else f", law `{law}`"))
    note = "" if duration == DURATION else f"measured on {duration:g} s runs, scaled to 30 s"
    if plant is not None:
        stopped = sum(r.status != "ok" or r.t_end < duration - 1e-9 for r in res)
        label += f", plant {plant}"
        note = (note + "; " if note else "") + (f"missions in still water and currents, {plant} actuators, "
                                                  "plant step 1 ms, control 20 Hz (the suite remus)"
                                                  + (f"; {stopped} runs stopped early" if stopped else ""))
    return Row(label, m.wall * scale, B, peak, note=note, cpu=m.cpu * scale, others=m.others,
               extra={"engine_wall": res[0].wall_time * scale})


def _zero_law(x, y, psi, u, v, r, x_d, y_d, x_d1, y_d1, x_d2, y_d2, x_d3, y_d3):
    """No control at all: isolates the plant, RK4, reference and disturbance from the law's cost."""
    zero = 0.0 * x
    return zero, zero, zero > 1.0


def engine_breakdown(log, B: int = 300, duration: float = 3.0, repeat: int = 3) -> list[tuple[str, float]]:
    """CPU ns per run-step of the compiled loop, one thread, for a law and for no law, two kinds of cell (``B`` runs
    of ``duration`` s, the best of ``repeat``)."""
    from bench import registry
    from bench.control import Controller
    from bench.sim.harness import simulate_batch
    from bench.scenarios import SimSettings
    from bench.controllers.smc import PaperSMC

    class ZeroLaw(Controller):
        name = "zero"
        kernel = staticmethod(_zero_law)

    out = []
    s = SimSettings(duration=duration)
    for cls in (PaperSMC, ZeroLaw):
        for c, d in (("line", "none"), ("circle", "sinusoidal")):
            cases, dists = [registry.cases.get(c)] * B, [registry.disturbances.get(d)] * B
            simulate_batch(cls(), cases[:1], dists[:1], settings=SimSettings(duration=0.01), threads=1)
            best = math.inf
            for _ in range(repeat):
                t0 = time.process_time()
                simulate_batch(cls(), cases, dists, settings=s, threads=1, keep_trace=False, metrics=True)
                best = min(best, time.process_time() - t0)
            ns = best / (B * round(duration * 1000)) * 1e9
            label = f"{'smc' if cls is PaperSMC else 'no law (tau = 0)'}, {c} x {d}"
            out.append((label, ns))
            log(f"  breakdown: {label}: {ns:.0f} ns per run-step")
    return out


_COMPILE_SNIPPET = """
import json, sys, time
t0 = time.perf_counter()
from bench import registry
from bench.sim.harness import simulate_batch
from bench.scenarios import SimSettings
out = {"import": time.perf_counter() - t0}
line, none = registry.cases.get("line"), registry.disturbances.get("none")
for name in sys.argv[2:]:
    ctrl = registry.controllers.get(name)()
    for threads in [int(n) for n in sys.argv[1].split(",")]:
        t = time.perf_counter()
        simulate_batch(ctrl, [line, line], [none, none], settings=SimSettings(duration=0.01), threads=threads,
                       engine="numba")
        out[f"{name}: {'serial' if threads == 1 else 'parallel'} loop"] = time.perf_counter() - t
print(json.dumps(out))
"""


def measure_compile(tmp: Path, log, only: tuple[str, ...] | None = None, parallel: bool = True) -> dict[str, Any]:
    """Cold and warm first calls, in fresh processes, of one controller per distinct kernel (``only``: these), its
    serial loop and (``parallel``) its parallel one."""
    from bench import registry

    kernels: dict[Any, str] = {}
    for n in registry.controllers.names():
        k = getattr(registry.controllers.get(n), "kernel", None)
        if k is not None:
            kernels.setdefault(k, n)  # one controller per distinct kernel
    names = [n for n in kernels.values() if only is None or n in only]
    env = dict(os.environ, AUV_BENCH_CACHE=str(tmp / "numba-cache"))
    result: dict[str, Any] = {"kernels": names}
    for phase in ("cold", "warm"):
        r = run_subprocess([sys.executable, "-c", _COMPILE_SNIPPET, "1,2" if parallel else "1", *names], env=env)
        try:
            result[phase] = json.loads(r["stdout"].strip().splitlines()[-1])
        except (ValueError, IndexError):
            result[phase] = {}
            log(f"  compile {phase} failed: {r['stderr'][-300:]}")
        log(f"  compile {phase}: " + ", ".join(f"{k} {v:.2f} s" for k, v in result[phase].items()))
    return result


#: Modules that add rows to the engine section, each with ``rows(repeat: int, quick: bool, log) -> list[Row]``
#: (e.g. the compiled loop with navigation and waves); a module not there yet is skipped with a line in the log.
EXTRA_ROW_MODULES: tuple[str, ...] = ("bench.studies.perf_ocean",)

#: the engine rows: (B, threads (None: all cores), engine, keep the traces, run length in s (None: 30 s))
ENGINE_ROWS = ((1, 1, "numba", True, None), (48, 1, "numba", True, None), (48, None, "numba", True, None),
               (1000, 1, "numba", False, None), (1000, None, "numba", False, None), (1000, None, "numba", True, None),
               (1, None, "numpy", True, 1.0), (48, None, "numpy", True, 1.0), (1000, None, "numpy", False, 1.0))
#: --quick: the numba rows on 1 s runs, the numpy rows on 20 ms runs (both scaled to 30 s: the same ratios)
QUICK_DURATION = {"numba": 1.0, "numpy": 0.02}


def measure_engine_section(repeat: int, quick: bool, log) -> tuple[list[Row], dict[Any, Any], dict[str, str]]:
    """Section (b): the rows, the results by key (``("engine", engine, B, threads, keep_trace[, plant])``,
    ``"breakdown"``, ``"layer"``) and the profile of a miss."""
    import numba

    rows: list[Row] = []
    res: dict[Any, Any] = {}
    profiles: dict[str, str] = {}

    def add(row: Row, key: tuple) -> None:
        rows.append(row)
        res[key] = row
        log(f"  {row.label}: {row.wall:.3f} s, {row.steps_per_s / 1e6:.2f} M run-steps/s, "
            f"{row.ms_per_run:.2f} ms per run, peak {_mb(row.memory)}, other load {row.others:.2f} cores")

    numba_duration = QUICK_DURATION["numba"] if quick else DURATION
    for B, threads, engine, keep, dur in ENGINE_ROWS:
        dur = QUICK_DURATION[engine] if quick else (dur or DURATION)
        add(measure_engine(B, threads, engine, keep, repeat if engine == "numba" else 1, dur),
            ("engine", engine, B, threads, keep))
    for plant in ("remus-prestero",):  # issue 12: the finned plant, its allocation and a current
        add(measure_engine(1000, 1, "numba", False, repeat, numba_duration, plant=plant),
            ("engine", "numba", 1000, 1, False, plant))
    for name in EXTRA_ROW_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name != name:
                raise
            log(f"  ({name} is not there: its rows are skipped)")
            continue
        for row in module.rows(repeat, quick, log):
            add(row, ("extra", name, row.label))
    with contextlib.suppress(Exception):
        res["layer"] = numba.threading_layer()
    key = ("engine", "numba", 1000, 1, False)
    res["breakdown"] = engine_breakdown(log, *((100, 1.0, 1) if quick else (300, 3.0, 3)))
    res["breakdown_size"] = (100, 1.0) if quick else (300, 3.0)
    if res[key].steps_per_s < TARGETS["engine_b1000_1core"]:
        profiles["engine, B = 1000, one core"] = _profile_call(
            lambda: measure_engine(1000, 1, "numba", False, 1, 3.0))
    return rows, res, profiles
