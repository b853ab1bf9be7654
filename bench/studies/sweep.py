"""``bench sweep``: a seeded Monte Carlo robustness study described by a TOML file.

A sweep (``datasets/sweeps/<id>.toml``, see ``datasets/sweeps/example.toml``)
runs every listed controller on ``replicates`` random draws of every listed
case x disturbance. A draw perturbs

* the plant: each listed coefficient of the sweep's plant (``--plant``; by
  default the plant's hydrodynamic ones, its parameter class's
  ``HYDRODYNAMIC``: on ``remus-3dof`` ``X_u, Y_v, N_r, X_udot, Y_vdot,
  N_rdot``, on ``remus-prestero`` the cross-flow drag, added mass and lift
  terms ``X_uu, Y_vv, N_rr, X_udot, Y_vdot, N_rdot, Y_uv, N_uv, Y_ur, N_ur``)
  multiplied by a factor uniform in ``[1 - spread, 1 + spread]`` (the
  parameter set's ``scaled``); the controllers keep their nominal model
  (``model``: default each law's own, the paper's Table 1; a parameter set or
  ``"PLANT:SET"`` as in a suite), so this is model uncertainty;
* the disturbance: each channel's amplitudes (``bias``, ``cos_amplitude``,
  ``sin_amplitude``, ``pulse_amplitude``) multiplied by a factor uniform in
  ``[1 - amplitude_spread, 1 + amplitude_spread]`` and its ``phase`` shifted by
  a uniform draw in ``[-phase_spread, phase_spread]`` (rad); an ocean current's
  speed and Gauss-Markov spread by the first channel's factor (its direction is
  the scenario's: ``current-0.3`` crosses the first leg), and each replicate
  meets its own realisation of a varying current (keyed by replicate as the
  measurement noise is);
* the initial state: a normal offset with standard deviations ``sigma``
  (m, m, rad, m/s, m/s, rad/s).

Seeds: the draw of ``(case, disturbance, replicate)`` comes from
``numpy.random.SeedSequence(seed, spawn_key=(h(sweep id), h(case), h(disturbance),
replicate))`` with ``h`` a stable hash of the name, *not* from the controller:
every controller meets exactly the same draws (common random numbers), and a
draw does not depend on which chunk, process or machine computes it.

Output (``--out``, default ``build/sweeps/<id>``): one Parquet file per chunk
(``chunks/<controller>/chunk-NNNNN.parquet``, written atomically, stamped with
a fingerprint of everything that defines it), assembled into ``runs.parquet``
(tidy: one row per run, identity, draws and the metrics of
:func:`bench.analysis.metrics.run_metrics`, computed online by the engine, and the whole-mission
columns of :mod:`bench.analysis.path`, computed from each run's trace, which is then dropped (runs
are simulated in sub-batches of at most :data:`TRACE_BATCH` with their traces): no traces are
kept unless ``--keep-traces N``, which keeps those of replicates ``0 .. N-1``
under ``traces/``), and ``reports/sweep.md`` (``--reports-dir``): per controller
x case the median, 95th percentile and worst of each reported metric over the
runs that finished, and the failure rate (status other than ``ok``). A sweep
that is interrupted resumes from the chunks already written.

Modules: this one draws, chunks, executes and writes; the sweep file and its spec are
:mod:`bench.studies.sweep_spec`, the summary :mod:`bench.studies.sweep_summary` (both re-exported here).

Executors: ``local`` (default) runs chunks on ``--workers`` processes (default:
the local cores); ``dask`` submits them to an existing dask.distributed
cluster (``--scheduler ADDRESS``). Workers only compute; the client writes.
"""


from __future__ import annotations

import hashlib
import json
import math
import os
import sys
import threading
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from bench import registry
from bench.logs.atomic import atomic_path
from bench.analysis.metrics import TABLE_METRIC_COLUMNS
from bench.analysis.path import config_current, mission_metrics
from bench.scenarios.disturbances import Disturbance
# the two seams' names, re-exported: importers keep `from bench.studies.sweep import ...`
from bench.studies.sweep_spec import (DEFAULT_OUT, DEFAULT_REPORT_METRICS, FORMAT_VERSION, HYDRODYNAMIC,  # noqa: F401
                                      DisturbanceDispersion, InitialDispersion, MetricOptions, PlantDispersion,
                                      ReportOptions, SweepFile, SweepSpec, Variant, load_sweep, parse_sweep,
                                      plant_coefficients, resolve_variants, sweep_path, variant_class,
                                      variant_gains_path)
from bench.studies.sweep_summary import _command, _quantile, summary_markdown, summary_table, write_summary  # noqa: F401

__all__ = [
    "Draw",
    "PipeProgress",
    "Variant",
    "SweepSpec",
    "draw",
    "executor_for",
    "load_sweep",
    "parse_sweep",
    "resolve_variants",
    "variant_gains_path",
    "variant_class",
    "run_chunk",
    "run_sweep",
    "summary_table",
]


# ---------------------------------------------------------------------------
# draws (common random numbers)
# ---------------------------------------------------------------------------
def _key(name: str) -> int:
    """A stable 63-bit integer for a name (Python's hash() is salted per process)."""
    return int.from_bytes(hashlib.sha256(name.encode()).digest()[:8], "little") >> 1


@dataclass(frozen=True)
class Draw:
    """One random draw: what a run of ``(case, disturbance, replicate)`` is perturbed by."""

    plant_factors: dict[str, float]  #: coefficient -> factor
    amplitude_factors: tuple[float, float]  #: d_1, d_2
    phase_shifts: tuple[float, float]  #: d_1, d_2 (rad)
    initial_offset: tuple[float, ...]  #: (6,) added to the case's initial state

    def columns(self) -> dict[str, float]:
        out = {f"factor_{k}": v for k, v in self.plant_factors.items()}
        out |= {"d1_amplitude_factor": self.amplitude_factors[0], "d2_amplitude_factor": self.amplitude_factors[1],
                "d1_phase_shift": self.phase_shifts[0], "d2_phase_shift": self.phase_shifts[1]}
        out |= {f"dx0_{s}": v for s, v in zip(("x", "y", "psi", "u", "v", "r"), self.initial_offset)}
        return out


def draw(spec: SweepSpec, case_id: str, disturbance_id: str, replicate: int) -> Draw:
    """The draw of one run; a pure function of the sweep, the names and the replicate (never the controller).

    The stream is consumed in a fixed order whatever the spreads (zero spreads
    still draw), so changing one dispersion does not move the others' draws.
    """
    seq = np.random.SeedSequence(spec.seed, spawn_key=(_key(spec.id), _key(case_id), _key(disturbance_id),
                                                       int(replicate)))
    rng = np.random.default_rng(seq)
    u_plant = rng.uniform(-1.0, 1.0, len(spec.plant.coefficients))
    u_amp = rng.uniform(-1.0, 1.0, 2)
    u_phase = rng.uniform(-1.0, 1.0, 2)
    n_init = rng.standard_normal(6)
    factors = {c: float(1.0 + spec.plant.spread * u) for c, u in zip(spec.plant.coefficients, u_plant)}
    amp = tuple(float(1.0 + spec.disturbance.amplitude_spread * u) for u in u_amp)
    phase = tuple(float(spec.disturbance.phase_spread * u) for u in u_phase)
    offset = tuple(float(s * n) for s, n in zip(spec.initial_state.sigma, n_init))
    return Draw(factors, amp, phase, offset)  # type: ignore[arg-type]


def _perturbed_disturbance(d: Disturbance, dr: Draw) -> Disturbance:
    def channel(ch, a, ph):
        return replace(ch, bias=ch.bias * a, cos_amplitude=ch.cos_amplitude * a, sin_amplitude=ch.sin_amplitude * a,
                       pulse_amplitude=ch.pulse_amplitude * a, phase=ch.phase + ph)

    current = d.current
    if current is not None:  # the current's strength by the first channel's factor; its direction is the scenario's
        a = dr.amplitude_factors[0]
        current = replace(current, speed=current.speed * a, gm_std=current.gm_std * a)
    return replace(d, d_1=channel(d.d_1, dr.amplitude_factors[0], dr.phase_shifts[0]),
                   d_2=channel(d.d_2, dr.amplitude_factors[1], dr.phase_shifts[1]), current=current)


# ---------------------------------------------------------------------------
# chunks: what a worker computes
# ---------------------------------------------------------------------------
@dataclass(frozen=True)
class ChunkJob:
    spec: SweepSpec
    controller: str
    index: int  #: chunk number within the controller
    cells: tuple[tuple[int, int, int], ...]
    keep_traces: int = 0  #: trace replicates < keep_traces
    engine: str = "auto"
    #: the controller class, pickled by reference: a worker imports its module only, not every plugin
    cls: Any = None


@dataclass
class ChunkResult:
    controller: str
    index: int
    rows: list[dict[str, Any]]
    traced: list[Any]  #: RunResults with traces (replicate < keep_traces)
    replicates: list[int]  #: of the traced runs
    wall: float


_LOCAL = threading.local()


def _controller(name: str, cls=None, variant: Variant | None = None, model=None):
    """One instance per thread, controller and model (the LQR caches its designs on the instance)."""
    cache = getattr(_LOCAL, "controllers", None)
    if cache is None:
        cache = _LOCAL.controllers = {}
    key = (name, variant, model)
    if key not in cache:
        if len(cache) >= 64:  # a tuning builds a variant per trial: keep the worker's memory bounded
            cache.pop(next(iter(cache)))
        cache[key] = (variant or Variant(name, name)).build(cls, model)
    return cache[key]


#: The most runs simulated at once with their traces in a chunk (the whole-mission metrics read the trace).
TRACE_BATCH = 64


def run_chunk(job: ChunkJob) -> ChunkResult:
    """Simulate one chunk (metrics only, on the calling thread); runs on a worker."""
    from bench.sim.harness import simulate_batch

    t0 = time.perf_counter()
    spec = job.spec
    ctrl = _controller(job.controller, job.cls, job.spec.variant(job.controller), spec.model)
    plant = registry.plants.get(spec.plant_id)
    cases, dists, params, x0, draws = [], [], [], [], []
    for ci, di, rep in job.cells:
        case, dist = spec.cases[ci], spec.disturbances[di]
        dr = draw(spec, case.id, dist.id, rep)
        cases.append(case)
        dists.append(_perturbed_disturbance(dist, dr))
        params.append(spec.params.scaled(**dr.plant_factors) if dr.plant_factors else spec.params)
        x0.append(np.asarray(case.initial_state, dtype=float) + np.asarray(dr.initial_offset))
        draws.append(dr)
    X0 = np.stack(x0, axis=1)
    options = dict(engine=job.engine, threads=1, metrics=True, band=spec.metrics.band,
                   ss_window=spec.metrics.ss_window)
    traced_idx = [k for k, (_, _, rep) in enumerate(job.cells) if rep < job.keep_traces]
    rest_idx = [k for k in range(len(job.cells)) if k not in set(traced_idx)]
    results: list[Any] = [None] * len(job.cells)
    # the whole-mission columns (bench.analysis.path) are computed from each run's trace: the runs not kept are
    # simulated in sub-batches of at most TRACE_BATCH (bounded memory) and their traces dropped after
    groups = [(rest_idx[i:i + TRACE_BATCH], False) for i in range(0, len(rest_idx), TRACE_BATCH)]
    for idx, keep in (*groups, (traced_idx, True)):
        if not idx:
            continue
        # each replicate meets its own noise and varying current (keyed by seed, case, disturbance, replicate),
        # the same for every law: common random numbers (without noise or a varying current nothing is drawn)
        noise = [job.cells[k][2] for k in idx]
        out = simulate_batch(ctrl, [cases[k] for k in idx], [dists[k] for k in idx], [params[k] for k in idx],
                             spec.simulation, X0[:, idx], keep_trace=True, plant=plant, noise_replicates=noise,
                             **options)
        for k, r in zip(idx, out):
            r.metrics |= mission_metrics(r.trace, r.config["settings"]["duration"],
                                         spec.metrics.tube, config_current(r.config))
            if not keep:
                r.trace = {}
            results[k] = r
    rows = []
    for (ci, di, rep), r, dr in zip(job.cells, results, draws):
        row = {"sweep": spec.id, "controller": job.controller, "case": spec.cases[ci].id,
               "disturbance": spec.disturbances[di].id, "replicate": rep, "status": r.status,
               "message": r.message, "t_end": r.t_end}
        row |= {k: r.metrics[k] for k in TABLE_METRIC_COLUMNS}
        row |= dr.columns()
        rows.append(row)
    return ChunkResult(job.controller, job.index, rows, [results[k] for k in traced_idx],
                       [job.cells[k][2] for k in traced_idx], time.perf_counter() - t0)


# ---------------------------------------------------------------------------
# the client: plan, resume, execute, write
# ---------------------------------------------------------------------------
def _chunk_path(out: Path, controller: str, index: int) -> Path:
    return out / "chunks" / controller / f"chunk-{index:05d}.parquet"


def _chunk_fingerprint(path: Path) -> str | None:
    import pyarrow.parquet as pq

    try:
        meta = pq.read_schema(path).metadata or {}
    except Exception:  # a foreign or damaged file: recompute it
        return None
    value = meta.get(b"auv_bench_sweep")
    return json.loads(value).get("fingerprint") if value else None


def _write_chunk(out: Path, spec: SweepSpec, result: ChunkResult, fingerprint: str) -> None:
    import pandas as pd
    import pyarrow as pa
    import pyarrow.parquet as pq

    from bench.logs.traces import run_summary, trace_frame

    for r, rep in zip(result.traced, result.replicates):
        tpath = out / "traces" / r.controller / r.case / r.disturbance / f"r{rep:05d}.parquet"
        table = pa.Table.from_pandas(trace_frame(r), preserve_index=False)
        meta = json.dumps(run_summary(r) | {"replicate": rep}, sort_keys=True, default=float).encode()
        with atomic_path(tpath) as tmp:
            pq.write_table(table.replace_schema_metadata({b"auv_bench": meta}), tmp, compression="zstd")
    table = pa.Table.from_pandas(pd.DataFrame(result.rows), preserve_index=False)
    meta = {"fingerprint": fingerprint, "controller": result.controller, "chunk": result.index,
            "runs": len(result.rows), "wall_time": result.wall}
    table = table.replace_schema_metadata({b"auv_bench_sweep": json.dumps(meta).encode()})
    with atomic_path(_chunk_path(out, result.controller, result.index)) as tmp:
        pq.write_table(table, tmp, compression="zstd")


def check_sweep_budget(spec: SweepSpec, workers: int | None = None, keep_traces: int = 0,
                       max_memory: float | None = None, max_steps: float | None = None) -> None:
    """Refuse (one line) a sweep beyond the bounds of :mod:`bench.studies.budget`.

    Work: every run's plant steps. Memory: the chunks in flight (two per
    worker), each holding its runs' kept traces (replicates below
    ``keep_traces``) and measurement noise.
    """
    import os

    from bench.studies.budget import RunShape, check_budget, estimate

    s = spec.simulation
    runs = spec.runs_per_controller() * len(spec.controllers)
    signals = max((len(getattr(registry.controllers.get(c), "signal_names", ())) for c in spec.controllers),
                  default=0)
    in_flight = min(runs, 2 * (workers or os.cpu_count() or 1) * spec.chunk_size)
    kept = min(in_flight, len(spec.cases) * len(spec.disturbances) * min(keep_traces, spec.replicates)
               * len(spec.controllers))
    kept = min(in_flight, kept + (workers or os.cpu_count() or 1) * TRACE_BATCH)  # each worker's traced sub-batch
    shape = RunShape(spec.duration, s.dt, s.control_period, s.rate, signals, not s.noise.is_zero, keep_trace=True)
    bare = RunShape(spec.duration, s.dt, s.control_period, s.rate, signals, not s.noise.is_zero, keep_trace=False)
    b = estimate([shape] * kept + [bare] * (in_flight - kept))
    steps = len(spec.controllers) * spec.replicates * len(spec.disturbances) * \
        sum(spec.case_duration(i) for i in range(len(spec.cases))) / s.dt
    from dataclasses import replace as _replace

    check_budget(_replace(b, steps=steps, runs=runs), max_memory, max_steps, what=f"sweep '{spec.id}'",
                 shrink="fewer --keep-traces, a smaller --chunk-size or fewer --workers",
                 shrink_steps="fewer replicates (--replicates), a larger dt or shorter runs")


def plan_jobs(spec: SweepSpec, keep_traces: int = 0, engine: str = "auto") -> list[ChunkJob]:
    """The chunks of every controller: ``chunk_size`` consecutive cells, never two run lengths in one chunk
    (an engine batch has one duration); with one run length, plain slices of :meth:`SweepSpec.cells`."""
    cells = spec.cells()
    n = spec.chunk_size
    groups: list[list] = []
    for cell in cells:  # consecutive cells of one run length (the cells are ordered case by case)
        if groups and spec.case_duration(groups[-1][-1][0]) == spec.case_duration(cell[0]):
            groups[-1].append(cell)
        else:
            groups.append([cell])
    chunks = [tuple(g[k * n:(k + 1) * n]) for g in groups for k in range(math.ceil(len(g) / n))]
    classes = {c: registry.controllers.get(spec.variant(c).base) for c in spec.controllers}
    return [ChunkJob(spec, ctrl, k, chunk, keep_traces, engine, classes[ctrl])
            for ctrl in spec.controllers for k, chunk in enumerate(chunks)]


def executor_for(executor: str = "local", scheduler: str | None = None, workers: int | None = None,
                 keep: bool = False):
    """The executor a sweep's chunks run on (``local`` processes or ``dask``); ``keep``: its processes (or its
    client) stay up across calls of ``run(jobs)`` until ``close()`` (a tuning's batches of trials)."""
    if executor == "local":
        return _LocalExecutor(workers or os.cpu_count() or 1, keep)
    if executor == "dask":
        return _DaskExecutor(scheduler, keep)
    raise ValueError(f"executor: found {executor!r}, expected local or dask")


class _LocalExecutor:
    """Chunks on ``workers`` processes (spawned: safe with numba's threads); in-process for one.

    At most ``2 * workers`` chunks are in flight, so the client's memory does not
    grow with the number of chunks (a finished chunk is written and dropped).
    ``keep``: the processes stay up across :meth:`run` calls until :meth:`close`.
    """

    def __init__(self, workers: int, keep: bool = False):
        self.workers = workers
        self.keep = keep
        self._pool = None

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def pool(self):
        """A pool of ``workers`` spawned processes whose warnings print as one line (as the ``bench`` command's)."""
        import concurrent.futures as cf

        from bench.errors import one_line_warnings
        from bench.logs.atomic import spawn_context

        return cf.ProcessPoolExecutor(max_workers=self.workers, mp_context=spawn_context(), initializer=one_line_warnings)

    def run(self, jobs):
        if self.workers <= 1:
            for job in jobs:
                yield run_chunk(job)
            return
        import concurrent.futures as cf

        # Ctrl-C does not reach the workers (sent to the whole process group): the client stops them, no traceback
        pool = self._pool or self.pool()
        self._pool = pool if self.keep else None
        todo = iter(jobs)
        pending: set = set()
        try:
            while True:
                for job in todo:
                    pending.add(pool.submit(run_chunk, job))
                    if len(pending) >= 2 * self.workers:
                        break
                if not pending:
                    break
                done, pending = cf.wait(pending, return_when=cf.FIRST_COMPLETED)
                for fut in done:
                    yield fut.result()
        except BaseException:  # an interrupt: the running chunks are not waited for (the finished ones are kept)
            for proc in list((getattr(pool, "_processes", None) or {}).values()):
                proc.terminate()
            self._pool = None
            pool.shutdown(wait=True, cancel_futures=True)
            raise
        finally:
            if self._pool is None:
                pool.shutdown(wait=True, cancel_futures=True)


class _DaskExecutor:
    """Chunks on an existing dask.distributed cluster, a bounded number in flight."""

    def __init__(self, address: str, keep: bool = False):
        from distributed import Client

        self.keep = keep
        try:
            self.client = Client(address, set_as_default=False, timeout="20s")
        except (OSError, TimeoutError, ValueError) as exc:
            from bench.errors import InputError

            raise InputError(f"option '--scheduler': cannot reach a dask scheduler at {address!r} ({exc})") from None

    def run(self, jobs):
        from distributed import as_completed

        try:
            with self.client.as_current():
                workers = self.client.scheduler_info().get("workers", {}).values()
                limit = 4 * max(1, sum(w.get("nthreads", 1) for w in workers))  # chunks in flight
                todo = iter(jobs)
                first = [self.client.submit(run_chunk, job, pure=False) for _, job in zip(range(limit), todo)]
                queue = as_completed(first)
                for fut in queue:
                    result = fut.result()
                    fut.release()
                    nxt = next(todo, None)
                    if nxt is not None:
                        queue.add(self.client.submit(run_chunk, nxt, pure=False))
                    yield result
        finally:
            if not self.keep:
                self.client.close()

    def close(self) -> None:
        self.client.close()


def run_sweep(spec: SweepSpec, out: Path, *, executor: str = "local", scheduler: str | None = None,
              workers: int | None = None, keep_traces: int = 0, engine: str = "auto", progress: bool = True,
              log=print) -> dict[str, Any]:
    """Run (or resume) a sweep into ``out``; returns the manifest written to ``out/sweep.json``."""
    from tqdm import tqdm

    out = Path(out)
    jobs = plan_jobs(spec, keep_traces, engine)
    fingerprints = {c: spec.fingerprint(c) for c in spec.controllers}
    todo, done_runs = [], 0
    for job in jobs:
        path = _chunk_path(out, job.controller, job.index)
        if path.exists() and _chunk_fingerprint(path) == fingerprints[job.controller]:
            done_runs += len(job.cells)
        else:
            todo.append(job)
    total = len(spec.controllers) * spec.runs_per_controller()
    if done_runs:
        log(f"resuming: {done_runs} of {total} runs already in {out / 'chunks'}")
    workers = workers or os.cpu_count() or 1
    ex = executor_for(executor, scheduler, min(workers, max(1, len(todo))))
    t0 = time.perf_counter()
    bar = tqdm(total=total, initial=done_runs, unit="run", desc=f"sweep {spec.id}", file=sys.stderr,
               disable=not (progress and sys.stderr.isatty()), smoothing=0.1, dynamic_ncols=True)  # a terminal only
    ticker = PipeProgress(f"sweep {spec.id}", total, done_runs, on=progress)
    try:
        for result in ex.run(todo):
            _write_chunk(out, spec, result, fingerprints[result.controller])
            bar.update(len(result.rows))
            ticker.update(len(result.rows))
    finally:
        bar.close()
    wall = time.perf_counter() - t0
    runs_path = _assemble(out, spec, jobs)
    manifest = {
        "sweep": spec.id, "source": spec.source, "runs": total, "computed_runs": total - done_runs,
        "resumed_runs": done_runs, "chunks": len(jobs), "executor": executor, "wall_time": wall,
        "fingerprints": fingerprints, "runs_file": str(runs_path),
    }
    with atomic_path(out / "sweep.json") as tmp:
        tmp.write_text(json.dumps(manifest, indent=2, sort_keys=True) + "\n")
    return manifest


class PipeProgress:
    """The progress bar's stand-in when stderr is not a terminal (a pipe, a CI log): one line a minute at most
    (``sweep ID: N of M runs, T s``), the first after a minute (a short stage stays silent); none on a
    terminal (the bar shows it) or with ``on`` false (``-q``)."""

    def __init__(self, label: str, total: int, done: int = 0, on: bool = True, every: float = 60.0):
        self.label, self.total, self.done, self.every = label, total, done, every
        self.on = on and not sys.stderr.isatty()
        self.t0 = self.last = time.monotonic()

    def update(self, n: int) -> None:
        self.done += n
        now = time.monotonic()
        if self.on and now - self.last >= self.every and self.done < self.total:
            self.last = now
            print(f"{self.label}: {self.done} of {self.total} runs, {now - self.t0:.0f} s", file=sys.stderr,
                  flush=True)


def _assemble(out: Path, spec: SweepSpec, jobs: list[ChunkJob]) -> Path:
    """``runs.parquet``: the chunks in plan order, streamed (memory bounded by one chunk)."""
    import pyarrow.parquet as pq

    path = out / "runs.parquet"
    with atomic_path(path) as tmp:
        writer, schema = None, None
        try:
            for job in jobs:
                table = pq.read_table(_chunk_path(out, job.controller, job.index)).replace_schema_metadata(None)
                if writer is None:
                    schema = table.schema
                    meta = {b"auv_bench_sweep": json.dumps({"sweep": spec.id, "source": spec.source}).encode()}
                    writer = pq.ParquetWriter(tmp, schema.with_metadata(meta), compression="zstd")
                writer.write_table(table.cast(schema))
        finally:
            if writer is not None:
                writer.close()
    return path
