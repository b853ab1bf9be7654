"""``bench run``: one controller x case x disturbance, or the whole matrix (``--all``).

Everything is validated before anything runs or is written: names (registered
id, or a path to a case/disturbance TOML file), the ``--scenario`` file and
the step options. Each run's trace goes to
``DIR/<controller>/<case>/<disturbance>/trace.parquet`` (default ``DIR`` =
``datasets/runs``); the metrics table to ``DIR/metrics.csv`` and
``DIR/metrics.parquet``; with ``--all`` the report to ``--reports-dir``
(default ``reports/``) unless ``--no-report``.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import replace
from pathlib import Path

from bench import registry
from bench.cli import InputError
from bench.harness import RunResult, simulate_batch
from bench.metrics import position_error
from bench.results import metrics_table, write_metrics
from bench.scenarios import SimSettings, load_scenario, resolve_case, resolve_disturbance
from bench.traces import run_summary, write_trace

__all__ = ["add_arguments", "plan_runs", "run", "run_plan"]

DEFAULT_OUT = Path("datasets/runs")
DEFAULT_REPORTS = Path("reports")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--all", action="store_true", help="every registered controller x case x disturbance")
    p.add_argument("--controller", action="append", metavar="NAME", help="controller id (repeatable; default smc)")
    p.add_argument("--case", action="append", metavar="NAME|FILE", help="case id or case TOML (repeatable)")
    p.add_argument("--disturbance", action="append", metavar="NAME|FILE", help="disturbance id or TOML (repeatable)")
    p.add_argument("--params", metavar="NAME", help="plant parameter set (default: paper)")
    p.add_argument("--scenario", metavar="FILE", help="scenario TOML: case, disturbance, params, [simulation]")
    p.add_argument("--out", type=Path, default=DEFAULT_OUT, metavar="DIR", help="results folder (default datasets/runs)")
    p.add_argument("--duration", type=float, metavar="S", help="run length (s; default the case's, 30 s)")
    p.add_argument("--dt", type=float, metavar="S", help="plant RK4 step (s; default 0.001)")
    p.add_argument("--control-period", type=float, metavar="S", help="controller sample period (s; default 0.001)")
    p.add_argument("--log-rate", type=float, metavar="HZ", help="trace sample rate (Hz; default 100)")
    p.add_argument("--no-recordings", action="store_true", help="skip MCAP and .rrd logs (Parquet traces only)")
    p.add_argument("--no-report", action="store_true", help="skip tables and figures (with --all)")
    p.add_argument("--reports-dir", type=Path, default=DEFAULT_REPORTS, metavar="PATH",
                   help="where the report goes (default reports/)")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress bar")


def _settings(args: argparse.Namespace, base: SimSettings) -> SimSettings:
    overrides = {}
    for opt, fld in (("duration", "duration"), ("dt", "dt"), ("control_period", "control_period"),
                     ("log_rate", "log_rate")):
        value = getattr(args, opt)
        if value is None:
            continue
        if not math.isfinite(value) or value <= 0:
            raise InputError(f"option '--{opt.replace('_', '-')}': found {value!r}, expected a positive number")
        overrides[fld] = value
    try:
        return replace(base, **overrides)
    except ValueError as exc:  # the settings' own checks (multiples of steps)
        raise InputError(f"options: {exc}") from None


def plan_runs(args: argparse.Namespace):
    """Resolve and validate every input; returns ``(controllers, cases, disturbances, params, settings)``."""
    scenario = load_scenario(args.scenario) if args.scenario else None
    settings = _settings(args, scenario.simulation if scenario else SimSettings())
    if args.all:
        ctrl_names = args.controller or registry.controllers.names()
        case_names = args.case or registry.cases.names()
        dist_names = args.disturbance or registry.disturbances.names()
    else:
        ctrl_names = args.controller or ["smc"]
        case_names = args.case or ([scenario.case] if scenario and scenario.case else None)
        dist_names = args.disturbance or ([scenario.disturbance] if scenario and scenario.disturbance else ["none"])
        if not case_names:
            raise InputError("option '--case': missing, expected a case id or TOML file (or use --all)")
    controllers = [registry.controllers.get(n) for n in ctrl_names]
    cases = [resolve_case(n) for n in case_names]
    disturbances = [resolve_disturbance(n) for n in dist_names]
    plant = registry.plants.get("remus-3dof")
    params = plant.params(args.params or (scenario.params if scenario and scenario.params else "paper"))
    for c in cases:
        duration = settings.duration if settings.duration is not None else c.duration
        n = round(duration / settings.control_period)
        if abs(n * settings.control_period - duration) > 1e-9 * max(duration, 1.0):
            raise InputError(f"case '{c.id}': duration {duration!r} s is not a multiple of the control period "
                             f"{settings.control_period!r} s")
    return controllers, cases, disturbances, params, settings


def run_plan(controllers, cases, disturbances, params, settings, progress: bool = True) -> list[RunResult]:
    """Every controller x case x disturbance; one batch per controller and case duration."""
    from tqdm import tqdm

    results: list[RunResult] = []
    cells = [(c, d) for c in cases for d in disturbances]
    bar = tqdm(total=len(controllers) * len(cells), unit="run", disable=not progress, file=sys.stderr,
               desc="simulating")
    for cls in controllers:
        groups: dict[float, list] = {}
        for c, d in cells:
            groups.setdefault(settings.duration or c.duration, []).append((c, d))
        for group in groups.values():
            batch = simulate_batch(cls(), [c for c, _ in group], [d for _, d in group], params, settings)
            results.extend(batch)
            bar.update(len(batch))
    bar.close()
    return results


def _write(results: list[RunResult], controllers, out: Path, recordings: bool) -> None:
    units = {cls.name: getattr(cls, "signal_units", {}) for cls in controllers}
    for r in results:
        write_trace(r, out, units.get(r.controller))
    df = metrics_table((r.trace, run_summary(r)) for r in results)
    write_metrics(df, out)


def _summary(results: list[RunResult], wall: float) -> str:
    lines = []
    for r in results:
        e = position_error(r.trace)
        lines.append(f"  {r.controller:<15} {r.case:<12} {r.disturbance:<11} {r.status:<9} t_end={r.t_end:6.2f} s  "
                     f"final error={e[-1]:.3g} m" + (f"  ({r.message})" if r.message else ""))
    counts = {s: sum(r.status == s for r in results) for s in ("ok", "diverged", "singular", "error")}
    lines.append(f"{len(results)} runs in {wall:.1f} s: " + ", ".join(f"{v} {k}" for k, v in counts.items()))
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    controllers, cases, disturbances, params, settings = plan_runs(args)
    t0 = time.perf_counter()
    results = run_plan(controllers, cases, disturbances, params, settings, progress=not args.quiet)
    _write(results, controllers, args.out, recordings=not args.no_recordings)
    if args.all and not args.no_report:
        from bench.report import write_report

        write_report(args.out, args.reports_dir)
    print(_summary(results, time.perf_counter() - t0))
    print(f"results in {args.out}" + ("" if not args.all or args.no_report else f", report in {args.reports_dir}"))
    return 0
