"""``bench leaderboard [FILE|ID]``: rank every law per suite and case with 95 % intervals (:mod:`bench.studies.leaderboard`)."""

from __future__ import annotations

import argparse
from pathlib import Path

from bench.errors import InputError
from bench.studies.leaderboard import DEFAULT_OUT, load_leaderboard, run_leaderboard, write_leaderboard

__all__ = ["add_arguments", "run"]


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("leaderboard", nargs="?", default="leaderboard",
                   help="leaderboard TOML file, or the id of one in datasets/leaderboards/ (default: leaderboard)")
    p.add_argument("--out", type=Path, default=DEFAULT_OUT, metavar="DIR",
                   help="where the sweeps go, one folder per suite (default build/leaderboard; resumable)")
    p.add_argument("--reports-dir", type=Path, default=Path("reports"), metavar="PATH",
                   help="where the page goes (default reports/, file name from the file's reports_file)")
    p.add_argument("--replicates", type=int, metavar="N", help="override the file's replicates")
    p.add_argument("--workers", type=int, metavar="N", help="local processes (default: the cores)")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    from dataclasses import replace

    lb = load_leaderboard(args.leaderboard)
    for opt in ("replicates", "workers"):
        value = getattr(args, opt)
        if value is not None and value < 1:
            raise InputError(f"option '--{opt}': found {value!r}, expected a positive integer")
    if args.replicates:
        lb = replace(lb, sweeps=tuple(replace(s, replicates=args.replicates) for s in lb.sweeps))
    try:
        files = run_leaderboard(lb, args.out, workers=args.workers, progress=not args.quiet)
    except KeyboardInterrupt:  # bench.cli.main prints it on one line
        raise KeyboardInterrupt(f"the finished chunks in {args.out} are kept; the same command resumes") from None
    page, tables = write_leaderboard(lb, files, args.reports_dir)
    for suite, df in tables.items():
        for case in df["case"].unique():
            top = df[(df["case"] == case) & (df["rank"] == 1)].iloc[0]
            print(f"{suite:<10} {case:<12} first: {top['controller']} (score {top['score']:.3g} m, "
                  f"success {100 * top['success']:.0f}%)")
    print(f"leaderboard written to {page}")
    return 0
