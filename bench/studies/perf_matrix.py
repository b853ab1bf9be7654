"""``bench perf``, sections (c), (d) and (e): ``bench run --all``, sweeps on the local cores, dask.

(c) ``bench run --all`` end to end as a subprocess, with logs (default) and
without (``--no-recordings --no-report``), for every registered law and for the
paper's four original laws, and its simulation alone; (d) ``bench sweep``: a
10,000-run sweep (one controller, one case), and memory at 10,000 and 100,000
runs; (e) one sweep on a ``distributed.LocalCluster`` of 1 and of 2 workers.
"""

from __future__ import annotations

import json
import math
import resource
from pathlib import Path

from bench.studies.perf_measure import (DURATION, TARGETS, Meter, Row, _bench_cmd, _best, _mb, _profile_subprocess,
                                        run_subprocess)

__all__ = ["measure_dask", "measure_matrix_simulation", "measure_run_all", "measure_run_all_laws", "measure_sweep"]


def measure_matrix_simulation(repeat: int) -> Row:
    """The simulation of ``bench run --all`` alone, in-process, with ``bench.studies.matrix``'s planner."""
    from bench import registry
    from bench.sim.harness import simulate_batch
    from bench.scenarios import SimSettings

    names = ["smc", "smc-corrected", "smc-ashrafiuon", "lqr"]  # issue 6's matrix: the paper's four laws
    classes = [registry.controllers.get(n) for n in names]
    from bench.scenarios.suites import resolve_suite

    paper = resolve_suite("paper")  # the paper's matrix: its cases and disturbances (other suites add missions)
    cases = [registry.cases.get(c) for c in (paper.cases or registry.cases.names())]
    dists = [registry.disturbances.get(d) for d in (paper.disturbances or ("none", "constant", "sinusoidal", "pulse"))]
    for cls in classes:  # compile or load outside the timing
        simulate_batch(cls(), cases[:2], dists[:2], settings=SimSettings(duration=0.01))
    params = registry.plants.get("remus-3dof").params("paper")

    def by_hand():
        cells = [(c, d) for c in cases for d in dists]
        return [r for cls in classes for r in simulate_batch(cls(), [c for c, _ in cells], [d for _, d in cells],
                                                             params)]

    go, how = by_hand, "one batch per controller"
    try:  # the planner of `bench run` itself, when its interface is the one known here
        from bench.studies.matrix import run_plan

        def planned():
            return run_plan(classes, cases, dists, params, SimSettings(), progress=False)

        planned()
        go, how = planned, "`bench.studies.matrix.run_plan`"
    except (ImportError, TypeError):  # pragma: no cover - the same batches by hand
        pass
    m, peak, res = _best(go, repeat)
    return Row(f"(c) `bench run --all` simulation alone, the four original laws ({len(res)} runs, in-process)",
               m.wall, len(res), peak,
               note=f"{how}: {len(classes)} batches of {len(cases) * len(dists)}, traces kept, all cores",
               cpu=m.cpu, others=m.others)


def measure_run_all(tmp: Path, repeat: int, log, profile: bool = True,
                    full: bool = True) -> tuple[list[Row], dict[str, str]]:
    """``bench run --all`` (every registered law) as a whole process, without logs and (``full``) with them; a
    cProfile of each that misses its target (unless not ``profile``)."""
    rows, profiles = [], {}
    kinds = [("--no-recordings --no-report", ["--no-recordings", "--no-report"], TARGETS["run_all_no_logs"]),
             ("default (MCAP, .rrd, tables, figures)", [], TARGETS["run_all_full"])]
    for label, extra, target in kinds[:2 if full else 1]:
        best = None
        for k in range(repeat):
            out = tmp / f"runall-{len(rows)}-{k}"
            args = ["run", "--all", "--out", str(out / "runs"), "--reports-dir", str(out / "reports"), "-q", *extra]
            r = run_subprocess(_bench_cmd(*args))
            if r["rc"] != 0:
                log(f"  bench run --all {label}: exit {r['rc']}: {r['stderr'].strip()[-300:]}")
            if best is None or r["wall"] < best["wall"]:
                best = r | {"args": args}
        m = best["meter"]
        log(f"  bench run --all {label}: {best['wall']:.2f} s, peak {_mb(best['peak_rss'])}")
        summary = next((ln.strip() for ln in best["stdout"].splitlines() if " runs in " in ln), "")
        n_runs = int(summary.split(" runs in ")[0].split()[-1]) if " runs in " in summary else 48
        rows.append(Row(f"(c) `bench run --all` {label}, whole process", best["wall"], n_runs, best["peak_rss"],
                        note=f"it printed: {summary}" if summary else "", cpu=m.cpu, others=m.others))
        if profile and best["wall"] > target:
            args = best["args"][:]
            for opt in ("--out", "--reports-dir"):
                args[args.index(opt) + 1] += "-profile"
            profiles[f"`bench run --all` {label}"] = _profile_subprocess(args)
    return rows, profiles


def measure_run_all_laws(tmp: Path, repeat: int, log) -> list[Row]:
    """``bench run --all --no-recordings --no-report`` with the paper suite's four original laws only (warm)."""
    laws = ("smc", "smc-corrected", "smc-ashrafiuon", "lqr")
    best = None
    for k in range(repeat + 1):  # the first run warms the caches (compiled loops, LQR designs)
        out = tmp / f"runall4-{k}"
        args = ["run", "--all", *(a for n in laws for a in ("--controller", n)), "--out", str(out / "runs"),
                "--reports-dir", str(out / "reports"), "-q", "--no-recordings", "--no-report"]
        r = run_subprocess(_bench_cmd(*args))
        if k > 0 and (best is None or r["wall"] < best["wall"]):
            best = r
    m = best["meter"]
    summary = next((ln.strip() for ln in best["stdout"].splitlines() if " runs in " in ln), "")
    log(f"  bench run --all (four original laws) --no-recordings --no-report: {best['wall']:.2f} s")
    return [Row("(c) `bench run --all` --no-recordings --no-report, the four original laws, whole process (warm)",
                best["wall"], 48, best["peak_rss"], note=f"it printed: {summary}", cpu=m.cpu, others=m.others)]


SWEEP_TOML = """
id = "{id}"
title = "bench perf: {runs} runs, one controller, one case"
controllers = ["smc"]
cases = ["offset-line"]
disturbances = ["sinusoidal"]
replicates = {runs}
seed = 1
chunk_size = {chunk}

[simulation]
duration = {duration}

[plant]
spread = 0.2

[disturbance]
amplitude_spread = 0.5
phase_spread = 3.141592653589793

[initial_state]
sigma = [0.5, 0.5, 0.2, 0.0, 0.0, 0.0]

[metrics]
ss_window = {window}
"""


def _sweep_file(tmp: Path, runs: int, duration: float, chunk: int) -> Path:
    sid = f"perf-{runs}-{duration:g}s-{chunk}"
    path = tmp / f"{sid}.toml"
    path.write_text(SWEEP_TOML.format(id=sid, runs=runs, chunk=chunk, duration=duration,
                                      window=min(10.0, duration / 3)))
    return path


def measure_sweep(tmp: Path, runs: int, duration: float, workers: int, log, label: str = "(d)") -> Row:
    chunk = max(1, min(500, math.ceil(runs / (4 * workers))))  # at least 4 chunks per worker
    path = _sweep_file(tmp, runs, duration, chunk)
    out = tmp / f"out-{path.stem}"
    r = run_subprocess(_bench_cmd("sweep", str(path), "--out", str(out), "--no-report", "-q",
                                  "--workers", str(workers)))
    if r["rc"] != 0:
        log(f"  sweep failed: {r['stderr'].strip()[-300:]}")
    manifest = json.loads((out / "sweep.json").read_text()) if (out / "sweep.json").exists() else {}
    loop = manifest.get("wall_time", math.nan)
    log(f"  sweep {runs:,} x {duration:g} s on {workers} processes: {r['wall']:.1f} s "
        f"(of which the sweep loop {loop:.1f} s), peak {_mb(r['peak_rss'])}")
    m = r["meter"]
    if duration == DURATION:
        return Row(f"{label} `bench sweep`, {runs:,} runs x 30 s, {workers} local processes, whole process",
                   r["wall"], runs, r["peak_rss"], note=f"chunks of {chunk}; the sweep loop alone {loop:.1f} s",
                   cpu=m.cpu, others=m.others, extra={"loop_wall": loop})
    # short runs: a memory measurement; the time is not comparable, do not scale it
    return Row(f"{label} `bench sweep`, {runs:,} runs x {duration:g} s (memory), {workers} local processes",
               math.nan, runs, r["peak_rss"], note=f"chunks of {chunk}; took {r['wall']:.1f} s",
               cpu=m.cpu, others=m.others, extra={"raw_wall": r["wall"]})


def _warm_worker() -> str:
    from bench import registry
    from bench.sim.harness import simulate_batch
    from bench.scenarios import SimSettings
    from bench.controllers.smc import PaperSMC

    simulate_batch(PaperSMC(), [registry.cases.get("offset-line")], [registry.disturbances.get("sinusoidal")],
                   settings=SimSettings(duration=0.01), threads=1)
    return "ok"


def measure_dask(tmp: Path, runs: int, workers: int, log) -> Row:
    import dask
    from distributed import Client, LocalCluster

    from bench.studies.sweep import load_sweep, run_sweep

    spec = load_sweep(_sweep_file(tmp, runs, DURATION, chunk=max(1, min(100, runs // 8))))
    # dask's scratch (its locks and workers' spill folders) under tmp, removed with it: no dask-scratch-space left
    with dask.config.set({"temporary-directory": str(tmp)}), \
            LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                         dashboard_address=None, silence_logs=40) as cluster:
        with Client(cluster.scheduler_address) as client:
            client.run(_warm_worker)  # imports and the compiled loop's load, outside the timing
        import pandas  # noqa: F401  - the client's writing imports, outside the timing
        import pyarrow.parquet  # noqa: F401

        import bench.logs.traces  # noqa: F401

        me0 = resource.getrusage(resource.RUSAGE_SELF)
        with Meter() as m:
            run_sweep(spec, tmp / f"dask-{workers}", executor="dask", scheduler=cluster.scheduler_address,
                      progress=False, log=lambda *_: None)
        me1 = resource.getrusage(resource.RUSAGE_SELF)
    here = (me1.ru_utime + me1.ru_stime) - (me0.ru_utime + me0.ru_stime)  # client and scheduler (this process)
    busy = (m.cpu - here) / (workers * m.wall)
    log(f"  dask {workers} worker(s): {runs:,} runs in {m.wall:.1f} s ({runs / m.wall:.0f} runs/s); client and "
        f"scheduler {here:.1f} s CPU, workers {m.cpu - here:.1f} s CPU ({100 * busy:.0f}% busy)")
    return Row(f"(e) dask LocalCluster, {workers} worker process{'es' if workers > 1 else ''} x 1 thread, "
               f"{runs:,} runs (client included)", m.wall, runs, cpu=m.cpu, others=m.others,
               note=f"{runs / m.wall:.0f} runs/s; workers warmed up first; CPU: client and scheduler {here:.1f} s, "
                    f"workers {m.cpu - here:.1f} s ({100 * busy:.0f}% of their wall time)",
               extra={"runs_per_s": runs / m.wall, "client_cpu": here, "worker_busy": busy})
