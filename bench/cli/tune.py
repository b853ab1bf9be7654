"""``bench tune``: a controller's gains tuned on a suite's tuning draws (:mod:`bench.studies.tune_suite`), or by
minimising a cost on one case (``--case``, :mod:`bench.studies.tune`)."""

from __future__ import annotations

import argparse
from pathlib import Path

from bench.studies.tune import DEFAULT_HELD_OUT, DEFAULT_TUNE_ON, DEFAULT_WEIGHTS, run_tune

__all__ = ["add_arguments", "run"]


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--controller", default="smc", metavar="NAME", help="controller id (default smc)")
    p.add_argument("--suite", metavar="NAME|FILE",
                   help="suite mode (without --case): the leaderboard's suite whose tuning draws the law is tuned "
                        "on; case mode: the settings, plant and model of a suite (default paper)")
    g = p.add_argument_group("suite mode (bench tune --suite S --controller L --budget N; docs/tuning.md)")
    g.add_argument("--budget", type=int, metavar="N",
                   help="trials, the start gains' included (default 30); selects the suite mode")
    g.add_argument("--leaderboard", default="leaderboard", metavar="ID|FILE",
                   help="the leaderboard whose dispersion and suites define the draws (default leaderboard)")
    g.add_argument("--replicates", type=int, metavar="R", help="tuning replicates per case x disturbance (default 1)")
    g.add_argument("--seed", type=int, metavar="N", help="the sampler's seed (default the leaderboard's seed)")
    g.add_argument("--batch", type=int, metavar="N",
                   help="trials asked and evaluated together (default 4, on any machine: it shapes the result)")
    g.add_argument("--workers", type=int, metavar="N", help="local processes (default: the cores)")
    g.add_argument("--executor", choices=("local", "dask"), default="local", help="where the runs go (default local)")
    g.add_argument("--scheduler", metavar="ADDRESS", help="dask scheduler address (with --executor dask)")
    g.add_argument("--storage", metavar="URL", help="Optuna storage URL (default sqlite:///<out>/<suite>/<law>.db)")
    g.add_argument("--gains-dir", type=Path, default=Path("datasets/gains"), metavar="DIR",
                   help="where the gains file goes: DIR/<suite>/<law>.toml (default datasets/gains)")
    g.add_argument("--trials-dir", type=Path, default=Path("reports/tune"), metavar="DIR",
                   help="where the trials CSV goes: DIR/<suite>/<law>.csv (default reports/tune)")
    c = p.add_argument_group("case mode (bench tune --case NAME ...)")
    c.add_argument("--case", action="append", metavar="NAME|FILE",
                   help="case(s) tuned on (repeatable); in suite mode, a subset of the suite's cases")
    c.add_argument("--disturbance", action="append", metavar="NAME|FILE",
                   help=f"disturbance(s) tuned on (repeatable; default {', '.join(DEFAULT_TUNE_ON)}); in suite "
                        "mode, a subset of the suite's")
    c.add_argument("--held-out", action="append", metavar="NAME|FILE",
                   help=f"held-out disturbance(s) for the before/after table (default {', '.join(DEFAULT_HELD_OUT)})")
    c.add_argument("--param", action="append", metavar="NAME[=LO:HI]",
                   help="gain to tune, with its bounds (repeatable; default the law's declared tunable gains)")
    c.add_argument("--method", choices=("powell", "nelder-mead", "tpe"), default="powell",
                   help="scipy method, or tpe: the suite mode's Optuna sampler (default powell)")
    c.add_argument("--max-evals", type=int, default=200, metavar="N", help="cap on cost evaluations (default 200)")
    c.add_argument("--weight-u", type=float, default=DEFAULT_WEIGHTS[0], metavar="W",
                   help="effort_u weight (m s^2 per N^2 s; default 1e-3)")
    c.add_argument("--weight-r", type=float, default=DEFAULT_WEIGHTS[1], metavar="W",
                   help="effort_r weight (m s^2 per N^2 m^2 s; default 1e-3)")
    c.add_argument("--start", type=Path, metavar="FILE", help="gains file to start from (default the law's defaults)")
    c.add_argument("--plant", metavar="NAME", help="registered plant (default the suite's, else remus-3dof)")
    c.add_argument("--params", metavar="NAME", help="plant parameter set (default the suite's)")
    c.add_argument("--model", metavar="NAME", help="the controller's nominal parameter set (default the suite's)")
    p.add_argument("--duration", type=float, metavar="S", help="run length (s; default the case's)")
    c.add_argument("--dt", type=float, metavar="S", help="plant RK4 step (s)")
    c.add_argument("--control-period", type=float, metavar="S", help="controller sample period (s)")
    c.add_argument("--log-rate", type=float, metavar="HZ", help="logged-grid rate for the ITAE (Hz)")
    p.add_argument("--out", type=Path, metavar="PATH",
                   help="case mode: the gains file (default build/tune/<controller>-<case>.toml); suite mode: the "
                        "folder of the Optuna storage (default build/tune)")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress lines")


def run(args: argparse.Namespace) -> int:
    """Suite mode with ``--budget``, or with ``--suite`` and no ``--case``; else the case mode."""
    if args.budget is not None or (args.suite is not None and not args.case):
        from bench.studies.leaderboard import load_leaderboard
        from bench.studies.tune_suite import run_suite_tune

        return run_suite_tune(args, load_leaderboard(args.leaderboard))
    return run_tune(args)
