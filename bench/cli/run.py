"""``bench run``: one controller x case x disturbance, or a named suite's matrix (``--suite``, ``--all``).

Argument parsing only: :func:`run_options` maps the parsed options onto the
keywords of :func:`bench.studies.matrix.plan_runs`, the planner the Python API
(:mod:`bench.api`) uses too; :func:`bench.studies.matrix.run_command` plans,
simulates, writes and reports.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from bench.studies.budget import DEFAULT_MAX_MEMORY, DEFAULT_MAX_STEPS, GIB
from bench.studies.matrix import run_command

__all__ = ["add_arguments", "run", "run_options"]


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--all", action="store_true", help="the suite 'paper': every registered controller x the "
                   "paper's 3 cases x 4 disturbances")
    p.add_argument("--suite", metavar="NAME|FILE", help="a named matrix from datasets/suites/ (`bench list suites`: "
                   "paper, realistic, remus) or a suite TOML file, into its own results and reports folders")
    p.add_argument("--gains", type=Path, metavar="FILE", help="gains file (from `bench tune`, or the template of "
                   "`bench list --gains NAME`) for the controller it names")
    p.add_argument("--plant", metavar="NAME", help="registered plant (`bench list plants`; default: the scenario's, "
                   "the suite's, else remus-3dof)")
    p.add_argument("--model", metavar="NAME", help="the controllers' nominal parameter set, or PLANT:SET for a set "
                   "of another plant (default: the suite's, else paper)")
    p.add_argument("--controller", action="append", metavar="NAME", help="controller id (repeatable; default smc)")
    p.add_argument("--case", action="append", metavar="NAME|FILE", help="case id or case TOML (repeatable)")
    p.add_argument("--disturbance", action="append", metavar="NAME|FILE", help="disturbance id or TOML (repeatable)")
    p.add_argument("--params", metavar="NAME", help="plant parameter set (default: the suite's, else paper)")
    p.add_argument("--scenario", metavar="FILE", help="scenario TOML: case, disturbance, plant, params, [simulation], "
                   "[actuators], [noise]")
    p.add_argument("--actuators", metavar="NAME|FILE", help="actuator preset id (`bench list actuators`) or preset "
                   "TOML (default: the scenario's or suite's, else ideal)")
    p.add_argument("--out", type=Path, default=None, metavar="DIR",
                   help="results folder (default the suite's, e.g. datasets/runs; single cells build/runs)")
    p.add_argument("--clean", action="store_true", help="replace the results folder's runs (atomically) instead of "
                   "merging into it; needed when the configuration differs from theirs")
    p.add_argument("--duration", type=float, metavar="S", help="run length (s; default the case's, 30 s)")
    p.add_argument("--dt", type=float, metavar="S", help="plant RK4 step (s; default 0.001)")
    p.add_argument("--control-period", type=float, metavar="S", help="controller sample period (s; default 0.001)")
    p.add_argument("--log-rate", type=float, metavar="HZ",
                   help="trace sample rate (Hz; default min(100, 1/control period))")
    p.add_argument("--no-recordings", action="store_true", help="skip MCAP and .rrd logs (Parquet traces only)")
    p.add_argument("--no-report", action="store_true", help="skip tables and figures (with --all or --suite)")
    p.add_argument("--reports-dir", type=Path, default=None, metavar="PATH",
                   help="where the report goes (default DIR/reports, beside the results; without --out the "
                   "suite's own, e.g. reports/, in the source checkout)")
    p.add_argument("--max-memory", type=float, metavar="GIB", default=None,
                   help=f"refuse a run estimated to hold more (GiB; default {DEFAULT_MAX_MEMORY / GIB:g})")
    p.add_argument("--max-steps", type=float, metavar="N", default=None,
                   help=f"refuse a run of more plant steps in all (default {DEFAULT_MAX_STEPS:g})")
    p.add_argument("--quiet", "-q", action="store_true", help="print only the summary line")


def run_options(args: argparse.Namespace) -> dict[str, Any]:
    """The keywords of :func:`bench.studies.matrix.plan_runs` from ``bench run``'s parsed options."""
    return {
        "controllers": args.controller, "cases": args.case, "disturbances": args.disturbance,
        "suite": args.suite, "all": args.all, "scenario": args.scenario, "gains": args.gains,
        "params": args.params, "model": args.model, "plant": args.plant, "actuators": args.actuators,
        "duration": args.duration, "dt": args.dt, "control_period": args.control_period, "log_rate": args.log_rate,
        "out": args.out, "reports_dir": args.reports_dir, "recordings": not args.no_recordings,
        "max_memory": args.max_memory, "max_steps": args.max_steps,
    }


def run(args: argparse.Namespace) -> int:
    return run_command(argv=getattr(args, "argv", None), clean=args.clean, quiet=args.quiet,
                       no_report=args.no_report, **run_options(args))
