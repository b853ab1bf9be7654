"""``bench perf``: measure the engine, the matrix and the sweeps on this machine; write ``reports/perf.md``.

A benchmark command, not a test: it prints figures and compares them with the
targets of issue 6; it does not fail when a target is missed, it profiles the
miss and reports where the time goes. Everything is measured in one run, on the
same machine, with 30 s runs and a 1 ms plant step and control period:

(a) plain per-run ``scipy.integrate.solve_ivp`` loops of the same closed loop,
    written the way a user would without this project, the law and the plant as
    Python functions on floats:
    (a1) the continuous loop (the law evaluated at every instant, its integrators
    as ODE states), one ``solve_ivp`` (RK45) call per run, at the default
    tolerances and at ``rtol=1e-6``; (a2) the sampled-data loop the benchmark
    defines (the control held over each 1 ms period), one ``solve_ivp`` call
    per control period;
(b) the batched engine (:func:`bench.sim.harness.simulate_batch`) at B = 1, 48 and
    1000, on one thread and on all cores, numba and numpy loops;
(c) ``bench run --all`` end to end as a subprocess, with logs (default) and
    without (``--no-recordings --no-report``), and its simulation alone;
(d) sweeps with ``bench sweep`` on the local cores: a 10,000-run sweep (one
    controller, one case), and memory at 10,000 and 100,000 runs;
(e) dask: one sweep on a ``distributed.LocalCluster`` of 1 and of 2 workers;
(f) compile time of the compiled loops, cold (empty cache) and warm.

A *run-step* is one control period of one run (1 ms of simulated time, one RK4
step): a 30 s run is 30,000 run-steps. Times are the best of ``--repeat``
repetitions. The machine may be shared: each measurement also records the
CPU time it used and the cores other processes kept busy meanwhile.

The command is this module (:func:`run_perf`); the sections live beside it, one
module each: :mod:`~bench.studies.perf_measure` (the units, the figure row, the
meters), :mod:`~bench.studies.perf_baseline` (a), :mod:`~bench.studies.perf_engine`
(b, f, and rows other rooms add), :mod:`~bench.studies.perf_matrix` (c, d, e),
:mod:`~bench.studies.perf_peers` (g), :mod:`bench.studies.perf_nmpc` (the NMPC's
solve-time distribution, issue 18) and :mod:`~bench.studies.perf_page` (the page).
``--quick`` (at most 60 s, issue 18) measures fewer rows on shorter runs (scaled to 30 s, so the same
ratios are printed), one repetition, and no profiles of misses: every row issue 18's targets read (the
paper matrix against the solve_ivp processes, the compiled loop on remus-prestero and on the suite ocean,
the NMPC's distribution), and of the others the engine's numba rows on 1 s runs, its numpy rows on 20 ms
runs; ``bench run --all`` only for the four original laws (issue 18's ratio), not for every law, and not
with logs; the sweep's throughput on 200 runs (not its memory at two sizes); the peers on 1 s runs and the
NMPC's distribution on its quick cells (:mod:`bench.studies.perf_nmpc`). Not in ``--quick`` (no target of
issue 18 reads them; the full run measures them): the compile times (f), a cold compile alone 5-20 s, and
dask (e), whose cluster's start-up is 10-15 s of the total.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import platform
import tempfile
import time
from pathlib import Path
from typing import Any

from bench.studies.perf_baseline import (measure_solve_ivp, measure_solve_ivp_processes, miss_profiles,
                                         solve_ivp_continuous, solve_ivp_sampled)
from bench.studies.perf_measure import (DURATION, TARGETS, Meter, Row, _cpu_name, _load, _profile_call,  # noqa: F401
                                        bytecode_cache)
from bench.studies.perf_page import render

__all__ = ["QUICK_SKIPS", "SECTIONS", "nmpc_targets", "run_perf", "solve_ivp_continuous", "solve_ivp_sampled"]

SECTIONS = ("compile", "engine", "solve-ivp", "run-all", "sweep", "dask", "peers")
#: the sections ``--quick`` leaves out (module docstring)
QUICK_SKIPS = ("compile", "dask")

#: the module of the NMPC's solve-time distribution on the suite remus and its ratio to IPOPT (issue 18):
#: ``measure(quick: bool) -> dict`` and ``markdown(result: dict) -> str``
NMPC_MODULE = "bench.studies.perf_nmpc"


def _nmpc_module(log):
    """:data:`NMPC_MODULE`, or None (with a line in the log) when this tree does not have it yet."""
    import importlib

    try:
        return importlib.import_module(NMPC_MODULE)
    except ModuleNotFoundError as exc:
        if exc.name != NMPC_MODULE:
            raise
        log(f"  {NMPC_MODULE} is not in this tree: the NMPC solve-time distribution (issue 18) is skipped")
        return None


def nmpc_targets(result: dict[str, Any]) -> list[tuple[str, str, bool]]:
    """Issue 18's NMPC targets as rows of the page's targets table, from :data:`NMPC_MODULE`'s ``measure``."""
    r, t = result.get("compiled") or {}, result.get("targets") or {}
    if not r or not t:
        return []
    where = " (compiled solver, bounds, suite remus, thread CPU time)"
    return [(f"`nmpc` median per solve with bounds <= {1e3 * t['median']:.2f} ms" + where,
             f"{1e3 * r['median']:.3f} ms", r["median"] <= t["median"]),
            (f"`nmpc` p99 per solve with bounds <= {1e3 * t['p99']:.2f} ms" + where, f"{1e3 * r['p99']:.3f} ms",
             r["p99"] <= t["p99"])]


def run_perf(args: argparse.Namespace) -> int:
    """``bench perf`` with its parsed options (:mod:`bench.cli.perf`): measure, print, write ``perf.md``."""
    from bench.errors import InputError

    if args.quick:
        args.repeat, args.solve_ivp_runs = 1, min(args.solve_ivp_runs, 3)
        args.sweep_runs, args.large_sweep_runs, args.dask_runs = 200, 1_000, 80
    for opt in ("repeat", "solve_ivp_runs", "sweep_runs", "large_sweep_runs", "dask_runs"):
        if getattr(args, opt) < 1:
            raise InputError(f"option '--{opt.replace('_', '-')}': found {getattr(args, opt)!r}, "
                             "expected a positive integer")

    def log(msg: str) -> None:
        print(msg, flush=True)

    import numba
    import numpy as np

    cores = os.cpu_count() or 1
    from bench.logs.manifest import git_state

    git = git_state()
    source = (git.get("source_commit") or "")[:12]
    dirty = " with uncommitted changes" if git.get("source_dirty") else ""
    info = {"source": f"the source of commit {source}{dirty}" if source else "a source tree outside git",
            "skipped": [n for n in SECTIONS if n in args.skip or (args.quick and n in QUICK_SKIPS)],
            "cpu": _cpu_name(), "cores": cores,
            "python": platform.python_version(), "numpy": np.__version__, "numba": numba.__version__,
            "layer": "?", "load_start": _load(), "quick": args.quick, "repeat": args.repeat}
    log(f"bench perf on {info['cpu']}, {cores} cores, load {info['load_start']}")
    rows: list[Row] = []
    res: dict[Any, Any] = {}
    profiles: dict[str, str] = {}
    quick = args.quick
    t_start = time.perf_counter()
    skip = set(args.skip) | (set(QUICK_SKIPS) if quick else set())
    for name in sorted(set(QUICK_SKIPS) - set(args.skip)) if quick else ():
        log(f"({name}: not in --quick; the full run measures it)")

    @contextlib.contextmanager
    def section(title: str):  # each section's wall and CPU time (this process and its children), in the log
        log(title)
        with Meter() as m:
            yield
        log(f"  (section: {m.wall:.1f} s wall, {m.cpu:.1f} s CPU, other load {m.others:.2f} cores)")

    with tempfile.TemporaryDirectory(prefix="auv-bench-perf-") as tmp_name, contextlib.ExitStack() as stack:
        tmp = Path(tmp_name)
        if "compile" not in skip:
            with section("(f) compile time"):
                from bench.studies.perf_engine import measure_compile

                res["compile"] = measure_compile(tmp, log)
        # the sections after (f) measure warm processes: with a bytecode cache (f's cold row is the first process's)
        info["bytecode_prefix"] = stack.enter_context(bytecode_cache(tmp / "pycache"))
        if "solve-ivp" not in skip:
            with section("(a) solve_ivp loops"):
                res["solve_ivp"] = measure_solve_ivp(args.solve_ivp_runs, log, short=0.3 if quick else 3.0)
                rows += res["solve_ivp"]
                res["solve_ivp_processes"] = measure_solve_ivp_processes(args.solve_ivp_runs, log)
                rows.append(res["solve_ivp_processes"])
        if "engine" not in skip:
            with section("(b) engine"):
                from bench.studies.perf_engine import measure_engine_section

                engine_rows, engine_res, prof = measure_engine_section(args.repeat, quick, log)
                rows += engine_rows
                info["layer"] = engine_res.pop("layer", "?")
                res |= engine_res
                profiles |= prof
        if "solve_ivp" in res and "engine" not in args.skip and not quick:
            e = res[("engine", "numba", 1000, 1, False)].ms_per_run
            if min(r.ms_per_run / e for r in res["solve_ivp"]) < TARGETS["speedup_vs_solve_ivp"]:
                profiles |= miss_profiles(res["solve_ivp"], e)
        if "run-all" not in skip:
            with section("(c) bench run --all"):
                from bench.studies.perf_matrix import measure_matrix_simulation, measure_run_all, measure_run_all_laws

                res["matrix"] = measure_matrix_simulation(args.repeat)
                log(f"  simulation alone: {res['matrix'].wall:.3f} s")
                run_rows, prof = [], {}
                if not quick:  # --quick: only the four original laws' process (issue 18's ratio), not every law's
                    run_rows, prof = measure_run_all(tmp, min(args.repeat, 2), log)
                    res["run_all_nolog"], res["run_all_full"] = run_rows
                res["run_all_four"] = measure_run_all_laws(tmp, min(args.repeat, 2), log)[0]
                rows += [res["matrix"], *run_rows, res["run_all_four"]]
                profiles |= prof
        if "peers" not in skip:
            with section("(g) the peers: los, backstepping, nmpc"):
                from bench.studies.perf_peers import measure_peers

                nmpc = _nmpc_module(log)
                # --quick with the issue-18 module: its distribution stands for the NMPC (the issue-13 rows skipped)
                res["peers"] = measure_peers(args.repeat, log, quick=quick, nmpc=not (quick and nmpc))
                rows += res["peers"]["engine"]
                if nmpc is not None:
                    result = nmpc.measure(quick)
                    res["nmpc_markdown"] = nmpc.markdown(result)
                    res["nmpc_targets"] = nmpc_targets(result)
        if "sweep" not in skip:
            with section("(d) sweeps"):
                from bench.studies.perf_matrix import measure_sweep

                res["sweep"] = measure_sweep(tmp, args.sweep_runs, DURATION, cores, log)
                rows.append(res["sweep"])
                if not quick:  # the memory at two sizes (--quick: the throughput row only)
                    res["sweep_mem_small"] = measure_sweep(tmp, args.sweep_runs, 3.0, cores, log)
                    res["sweep_mem_large"] = measure_sweep(tmp, args.large_sweep_runs, 3.0, cores, log)
                    rows += [res["sweep_mem_small"], res["sweep_mem_large"]]
        if "dask" not in skip:
            with section("(e) dask"):
                from bench.studies.perf_matrix import measure_dask

                res["dask1"] = measure_dask(tmp, args.dask_runs, 1, log)
                rows.append(res["dask1"])
                res["dask2"] = measure_dask(tmp, args.dask_runs, 2, log)
                rows.append(res["dask2"])
    from bench.studies.perf_page import leaderboard_timing

    res["leaderboard"] = leaderboard_timing()
    info["load_end"] = _load()
    info["total"] = time.perf_counter() - t_start
    text = render(info, rows, res, profiles)
    print()
    print(text)
    from bench.logs.atomic import atomic_write_text

    path = Path(args.reports_dir) / "perf.md"
    atomic_write_text(path, text)
    print(f"written to {path}")
    return 0
