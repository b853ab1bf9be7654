"""The benchmark matrix: plan a ``bench run`` (validate everything), simulate it, write its results folder.

One planner, :func:`plan_runs`, serves the command line (:mod:`bench.cli.run`
maps its options onto the keywords) and the Python API (:mod:`bench.api`):
the same validation, the same one-line errors (:class:`bench.errors.InputError`
and its subclasses). Everything is validated before anything runs or is
written: names (registered id, or a path to a case/disturbance TOML file), the
``scenario`` file, the ``gains`` file, the step options, every law's
conformance (:func:`bench.control.check_controller`), and what the run will
hold and compute (:mod:`bench.studies.budget`: 2 GiB and 1e10 plant steps by
default).

Each run's trace goes to ``DIR/<controller>/<case>/<disturbance>/trace.parquet``;
``DIR`` is ``out``, else the suite's (``datasets/runs`` for the paper suite),
else, for single cells (no suite), ``build/runs``, never the committed matrix.
A results folder is one coherent thing (:mod:`bench.logs.folder`): its runs
are the traces on disk; the metrics table (``DIR/metrics.csv``,
``DIR/metrics.parquet``), the manifest, the recordings and the report are
regenerated from all of them; a run into a folder merges, a rerun of a cell
replaces it, a run with another configuration is refused unless ``clean``
(``--clean``, atomic). With a suite the report goes to ``reports_dir``, by default
beside the results (``DIR/reports``), or the suite's own ``reports_dir`` for the
suite's own results folder in the source checkout (:func:`default_reports_dir`),
unless ``--no-report``. The
report is made from the runs in memory (those just run, and the folder's
others read back), equal to what the trace files hold
(:func:`bench.logs.traces.stored_pair`); on 2 CPUs or more its figures are
drawn by worker processes (:class:`bench.report.figures.CellRenderer`),
started before the simulation, while this process writes the traces and logs.

Suites (``datasets/suites/*.toml``, :class:`bench.scenarios.Suite`): ``--suite
paper`` is the paper's ideal matrix, what ``--all`` runs; ``--suite realistic``
the same matrix with actuator limits, 20 Hz control, measurement noise and a
plant the controllers were not designed on. ``controllers``, ``cases``,
``disturbances`` narrow a suite's lists; the step options override its
settings; ``scenario`` replaces its settings and plant wholesale.

Settings, lowest to highest precedence: defaults, the suite, the scenario file,
the options. The plant is ``plant`` (``--plant``), else the scenario's, else the
suite's, else ``remus-3dof``; ``params`` and ``model`` name parameter sets of
that plant. The controllers are built on their nominal model (``model``,
default the suite's, else the plant's first set), with the gains of ``gains``
(a file ``bench tune`` writes, or in Python a mapping ``{controller: {gain:
value}}``) for the controller it names. A suite may name a gains file per law
(its ``gains`` table: the suite ``remus`` runs ``los`` with
``datasets/gains/los-remus.toml``); ``gains`` given here replaces the suite's
for the law it names.

Before anything runs, every case's reference is checked for feasibility
(:func:`bench.scenarios.feasibility.reference_warnings`, against the run's plant and
actuator limits); warnings are printed and stored with each run
(``config["warnings"]``, the metrics table's ``warnings`` column), as is a
warning when the settings ask for actuators or noise the harness does not
model yet (:func:`unsupported_features`).

The planner is :mod:`bench.studies.plan` (:func:`plan_runs`), the simulation
:mod:`bench.studies.batches` (:func:`run_plan`); this module writes the
results folder and the report (:func:`execute`, :func:`run_command`) and
re-exports their names.
"""

from __future__ import annotations

import contextlib
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from bench import registry
from bench.analysis.claims import suite_claim_ids
from bench.analysis.metrics import position_error
from bench.analysis.table import metrics_rows, metrics_table
from bench.errors import counted
from bench.logs.results import write_metrics_rows
from bench.logs.traces import run_summary, write_trace
from bench.sim.harness import STATUSES, RunResult
from bench.studies.batches import main_is_spawn_safe, run_plan
from bench.studies.plan import (DEFAULT_OUT, DEFAULT_REPORTS, DEFAULT_SINGLE_OUT, REPORTS_SUBDIR, Plan,
                                apply_options, check_laws, default_reports_dir, plan_runs, planned_configs,
                                resolve_model, source_root, unsupported_features)

__all__ = ["DEFAULT_OUT", "DEFAULT_REPORTS", "DEFAULT_SINGLE_OUT", "REPORTS_SUBDIR", "Plan", "apply_options",
           "check_laws", "default_reports_dir", "execute", "main_is_spawn_safe", "plan_runs", "planned_configs",
           "resolve_model", "run_command", "run_plan", "source_root", "unsupported_features", "write_results"]


class _StoredRun:
    """A run read back from its trace file, shaped as a :class:`RunResult` for the recordings."""

    def __init__(self, trace, summary):
        self.trace = {k: trace[k].to_numpy() for k in trace.columns}
        self.controller, self.case, self.disturbance = summary["controller"], summary["case"], summary["disturbance"]
        self.status, self.message, self.t_end = summary["status"], summary.get("message", ""), summary["t_end"]
        self.config = summary.get("config") or {}


def write_results(results: list[RunResult], controllers, out: Path, recordings: bool,
                  argv: list[str] | None = None, started=None, *, kept: Sequence[tuple[Any, dict]] = (),
                  git: dict | None = None, previous: dict | None = None, verbose: bool = True) -> dict[str, float]:
    """Traces (Parquet; with ``recordings`` also MCAP and the ``.rrd`` per cell), metrics, manifest.

    ``kept``: the folder's other runs, ``(trace, summary)`` pairs read back:
    the metrics table and the manifest list them with the new runs, and the
    recordings of the cells the new runs touch are rewritten with them. Per-run
    files are written by a thread pool (zstd, Arrow and Parquet release the
    GIL) while this thread writes the Rerun recordings; each file is a pure
    function of its run, so the output does not depend on the scheduling.
    ``argv`` (the command line), ``started`` (an aware UTC ``datetime``) and
    ``git`` (:func:`bench.logs.manifest.git_state` before the run) go to
    ``DIR/manifest.json``. Returns the seconds spent per kind of output.
    """
    import os
    from concurrent.futures import ThreadPoolExecutor

    from bench.logs.manifest import utc_now, write_manifest
    from bench.logs.recordings import recording_path
    from bench.logs.traces import TRACE_NAME, run_dir

    if recordings:  # pandas and the recorders' libraries only when there are recordings to write
        from bench.logs.mcap_io import write_mcap
        from bench.logs.recordings import write_recordings

    started = started or utc_now()
    units = {cls.name: getattr(cls, "signal_units", {}) for cls in controllers}
    timings: dict[str, float] = {"parquet": 0.0, "mcap": 0.0, "rrd": 0.0}

    def per_run(r: RunResult) -> tuple[list[Path], float, float]:
        t_a = time.perf_counter()
        paths = [write_trace(r, out, units.get(r.controller))]
        t_b = time.perf_counter()
        if recordings:
            paths.append(write_mcap(r, out, units.get(r.controller, {})))
        return paths, t_b - t_a, time.perf_counter() - t_b

    touched = {(r.case, r.disturbance) for r in results}
    stored = [_StoredRun(t, s) for t, s in kept]
    t_logs = time.perf_counter()
    with ThreadPoolExecutor(max_workers=max(1, min(4, os.cpu_count() or 1))) as pool, _cancel_on_error(pool):
        futures = [pool.submit(per_run, r) for r in results]
        # each run's metrics row beside its files (numpy on whole traces releases the GIL: on 2 cores the
        # table takes about half the time); a pure function of the run, merged and sorted as metrics_rows does
        row_futures = [pool.submit(metrics_rows, [pair]) for pair in
                       [(r.trace, run_summary(r)) for r in results] + [(t, s) for t, s in kept]]
        t_rrd = time.perf_counter()
        rrd_paths = write_recordings(results + [s for s in stored if (s.case, s.disturbance) in touched], out) \
            if recordings else []
        timings["rrd"] = time.perf_counter() - t_rrd
        files = {}
        for r, fut in zip(results, futures):
            paths, t_parquet, t_mcap = fut.result()
            files[(r.controller, r.case, r.disturbance)] = paths
            timings["parquet"] += t_parquet
            timings["mcap"] += t_mcap
    timings["traces_and_logs_wall"] = time.perf_counter() - t_logs
    if stored:
        from bench.logs.mcap_io import MCAP_NAME
    for s in stored:  # the files each kept run has on disk
        d = run_dir(out, s.controller, s.case, s.disturbance)
        files[(s.controller, s.case, s.disturbance)] = [p for p in (d / TRACE_NAME, d / MCAP_NAME) if p.is_file()]
    cells = {(r.case, r.disturbance) for r in results} | {(s.case, s.disturbance) for s in stored}
    all_rrd = sorted({*rrd_paths, *(p for c, d in cells if (p := recording_path(out, c, d)).is_file())})
    table = [f.result() for f in row_futures]
    rows = sorted((row for _, part in table for row in part), key=lambda row: (row["controller"], row["case"],
                                                                              row["disturbance"]))
    write_metrics_rows(table[0][0] if table else metrics_rows([])[0], rows, out)
    write_manifest(out, results, argv=argv, started=started, files=files, recordings=all_rrd, timings=timings,
                   git=git, kept=[s for _, s in kept], previous=previous)
    if recordings and verbose:
        size = sum(p.stat().st_size for r in results for p in files[(r.controller, r.case, r.disturbance)]
                   if p.suffix == ".mcap")
        size_rrd = sum(p.stat().st_size for p in rrd_paths)
        print(f"logs: {len(results)} MCAP ({size / 1e6:.1f} MB), {len(rrd_paths)} recordings "
              f"({size_rrd / 1e6:.1f} MB); traces and logs written in {timings['traces_and_logs_wall']:.2f} s",
              file=sys.stderr)
    return timings


@contextlib.contextmanager
def _cancel_on_error(pool):
    """On an exception (an interrupt) the pool's queued writes are dropped, not run first (the folder is discarded)."""
    try:
        yield
    except BaseException:
        pool.shutdown(wait=False, cancel_futures=True)
        raise


def _summary(results: list[RunResult], wall: float, kept: int = 0) -> tuple[str, str]:
    """The per-run lines and the one summary line."""
    lines = []
    for r in results:
        e = position_error(r.trace)
        final = f"{e[-1]:.3g}" if len(e) else "nan"
        lines.append(f"  {r.controller:<15} {r.case:<12} {r.disturbance:<11} {r.status:<9} t_end={r.t_end:6.2f} s  "
                     f"final error={final} m" + (f"  ({r.message})" if r.message else ""))
    counts = {s: sum(r.status == s for r in results) for s in STATUSES}  # the envelope's only when they occur
    counts = {k: v for k, v in counts.items() if v or k in ("ok", "diverged", "singular", "error")}
    line = f"{counted(len(results), 'run')} in {wall:.1f} s: " + ", ".join(f"{v} {k}" for k, v in counts.items())
    if kept:
        line += f" ({counted(kept, 'other run')} kept in the folder)"
    return "\n".join(lines), line


def _shipped_cases(cases) -> set[str]:
    """The ids of the cases read from the data folder (``datasets/cases/``): their feasibility warnings are
    known properties of the benchmark (the paper's circle is tighter than the vehicle turns), stated once on
    the results page rather than on every run's console."""
    from bench.scenarios.tables import data_dir

    folder = (data_dir() / "cases").resolve()
    return {c.id for c in cases if getattr(c, "source", "") and Path(c.source).resolve().parent == folder}


def _shown(path: str | Path) -> str:
    """A file as a console line names it: from the current folder, else ``datasets/...`` (the data folder)."""
    from bench.scenarios.tables import data_dir

    p = Path(path).resolve()
    for base, prefix in ((Path.cwd().resolve(), ""), (data_dir().resolve(), "datasets/")):
        try:
            return prefix + p.relative_to(base).as_posix()
        except ValueError:
            pass
    return str(path)


def execute(plan: Plan, *, clean: bool = False, quiet: bool = False, report: bool | None = None,
            argv: list[str] | None = None, log=print) -> list[RunResult]:
    """Simulate ``plan`` and write its results folder (merged, or replaced with ``clean``) and report.

    ``report``: write the report (default: for a suite). ``quiet``: print only
    the summary line on stdout (warnings still go to stderr; no progress bar,
    no per-run lines, no note on the logs written). Returns the runs just made.
    """
    from bench.logs.folder import ResultsFolder, check_coherent, check_writable, previous_manifest_rows, read_runs
    from bench.logs.manifest import git_state, utc_now

    report = plan.matrix if report is None else report
    check_writable(plan.out, "option '--out'")  # before anything runs: not a traceback after the simulation
    if report:
        check_writable(plan.reports_dir, "option '--reports-dir'")
    started = utc_now()
    git = git_state()  # before anything is written: "uncommitted changes" means the tree was dirty before the run
    warn = lambda m: print(m, file=sys.stderr)  # noqa: E731  (warnings, on stderr, also with quiet)
    stated = _shipped_cases(plan.cases) if report else set()  # the page states their warnings once
    for w in dict.fromkeys(w for cid, ws in plan.warnings.items() if cid not in stated for w in ws):
        warn(f"warning: {w}")
    if plan.matrix:  # a suite takes every registered law (case, disturbance): say which plugin it cannot take
        for b in registry.broken_plugins():
            warn(f"warning: {b.message}; not in this run")
    controllers, cases, disturbances, params, settings = plan
    with ResultsFolder(plan.out, clean=clean) as folder:
        for p in folder.removed_temporaries:
            warn(f"removed {p} (left by a run that was killed)")
        if not clean:
            check_coherent(plan.out, folder.stored, planned_configs(plan))
        new_keys = {(cls.name, c.id, d.id) for cls in controllers for c in cases for d in disturbances}
        others = [r for k, r in folder.stored.items() if k not in new_keys]
        for r in others:
            if r.problem:
                warn(f"warning: {r.problem}")
        renderer = pairs = None
        if report:
            from bench.report.figures import CellRenderer, auto_workers

            workers = auto_workers(len(cases) * len(disturbances))
            if workers > 1:  # the figures' worker processes start now: their start-up overlaps the simulation
                renderer = CellRenderer(workers)
        try:
            t0 = time.perf_counter()
            results = run_plan(controllers, cases, disturbances, params, settings, progress=not quiet,
                               model=plan.model, gains=plan.gains, warnings=plan.warnings, plant=plan.plant)
            if plan.suite is not None:  # which claims apply travels with every run (bench check, the report)
                for r in results:
                    r.config["suite"] = {"id": plan.suite.id, "claims": list(suite_claim_ids(plan.suite))}
            problems: list[str] = []
            kept = read_runs([r.path for r in others if r.problem is None], problems)
            for p in problems:
                warn(f"warning: {p}")
            if report:  # the report is made from memory, from what the trace files will hold (not read back)
                from bench.logs.traces import stored_pair

                units = {cls.name: getattr(cls, "signal_units", {}) for cls in controllers}
                pairs = [stored_pair(r, units.get(r.controller)) for r in results]
                pairs += [({k: v.to_numpy() for k, v in t.items()}, s) for t, s in kept]
                if renderer is not None:  # the figures are drawn while this process writes the logs
                    from bench.report.figures import runs_from_pairs

                    renderer.submit(runs_from_pairs(pairs), plan.reports_dir, df=metrics_table(pairs))
            write_results(results, controllers, folder.write_dir, recordings=plan.recordings,
                          argv=argv or list(sys.argv), started=started, kept=kept, git=git,
                          previous={} if clean else previous_manifest_rows(plan.out), verbose=not quiet)
            try:
                folder.commit()
                if report:
                    from bench.report.build import write_report

                    write_report(plan.out, plan.reports_dir, renderer=renderer, runs=pairs)
            except KeyboardInterrupt:
                if not folder.committed:
                    raise
                raise KeyboardInterrupt(f"the results in {plan.out} are complete" + (
                    f", the report in {plan.reports_dir} is not: `bench report {plan.out} --reports-dir "
                    f"{plan.reports_dir}`" if report else "")) from None
        finally:
            if renderer is not None:
                renderer.close()
    lines, line = _summary(results, time.perf_counter() - t0, len(kept))
    if quiet:
        log(line)
        return results
    log(lines)
    log(line)
    log(f"results in {plan.out}" + ("" if not report else f", report in {plan.reports_dir}"))
    if plan.matrix:
        claims, sid = suite_claim_ids(plan.suite), plan.suite.id
        if not claims:
            log(f"suite '{sid}': none of the paper's claims applies (see {_shown(plan.suite.source)}); "
                "nothing to check")
        else:
            log(f"suite '{sid}': {len(claims)} of the paper's claims apply; check them with `bench check {plan.out}`")
    return results


def run_command(*, argv: list[str] | None = None, clean: bool = False, quiet: bool = False, no_report: bool = False,
                **options: Any) -> int:
    """``bench run``: :func:`plan_runs` with the options, then :func:`execute` (:mod:`bench.cli.run` calls it)."""
    from bench.logs.folder import scan

    plan = plan_runs(**options)
    if not clean:  # the folder's other runs are read back for its metrics and report: count them in the budget
        new_keys = {(cls.name, c.id, d.id) for cls in plan.controllers for c in plan.cases for d in plan.disturbances}
        kept_bytes = sum(_stored_bytes(r.summary) for key, r in scan(plan.out).items()
                         if key not in new_keys and r.summary is not None)
        if kept_bytes:
            plan.check_budget(kept_bytes)
    existed = {p: p.exists() for p in (plan.out, plan.reports_dir)}
    try:
        execute(plan, clean=clean, quiet=quiet, report=plan.matrix and not no_report, argv=argv)
    except BaseException as exc:
        if not existed[plan.reports_dir]:  # the folders a report that was not written created, empty: gone
            _remove_empty_tree(plan.reports_dir)
        if isinstance(exc, KeyboardInterrupt):  # bench.cli.main prints it on one line: what the folder holds
            raise KeyboardInterrupt(str(exc) or (f"{plan.out} is as it was before the run" if existed[plan.out]
                                                 else f"nothing written to {plan.out}")) from None
        raise
    return 0


def _remove_empty_tree(path: Path) -> None:
    """Remove ``path`` and the folders under it, if they hold no file."""
    import os

    if not path.is_dir() or path.is_symlink():
        return
    for root, _, _ in sorted(os.walk(path), key=lambda w: -len(w[0])):
        with contextlib.suppress(OSError):
            os.rmdir(root)


def _stored_bytes(summary: Mapping[str, Any]) -> float:
    """The in-memory size of a stored trace, from its metadata (rows from t_end and the log rate, its columns)."""
    settings = (summary.get("config") or {}).get("settings") or {}
    try:
        rows = float(summary.get("t_end") or 0.0) * float(settings.get("log_rate") or 100.0) + 2
    except (TypeError, ValueError):
        rows = 0.0
    return rows * len(summary.get("units") or {}) * 8.0
