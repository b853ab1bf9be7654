"""``bench leaderboard [FILE|ID]``: every law per suite, at its defaults and tuned, in rank groups
(:mod:`bench.studies.leaderboard`)."""

from __future__ import annotations

import argparse
from pathlib import Path

from bench.errors import InputError
from bench.studies.leaderboard import (DEFAULT_OUT, Entry, load_leaderboard, run_leaderboard, stage, tune_entries,
                                       write_leaderboard)

__all__ = ["add_arguments", "run"]


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("leaderboard", nargs="?", default="leaderboard",
                   help="leaderboard TOML file, or the id of one in datasets/leaderboards/ (default: leaderboard)")
    p.add_argument("--out", type=Path, default=DEFAULT_OUT, metavar="DIR",
                   help="where the sweeps go, one folder per suite (default build/leaderboard; resumable)")
    p.add_argument("--reports-dir", type=Path, default=Path("reports"), metavar="PATH",
                   help="where the page goes (default reports/, file name from the file's reports_file), its "
                        "figures in PATH/leaderboard/")
    p.add_argument("--replicates", type=int, metavar="N", help="override the file's replicates")
    p.add_argument("--suite", action="append", metavar="NAME", help="only this suite of the file (repeatable)")
    p.add_argument("--workers", type=int, metavar="N", help="local processes (default: the cores)")
    p.add_argument("--controller", action="append", metavar="NAME",
                   help="a third-party law (a plugin) ranked beside the file's laws under the same protocol "
                        "(repeatable); only its runs are computed, the shipped laws' are kept in --out")
    p.add_argument("--gains", type=Path, action="append", metavar="FILE",
                   help="gains file of the --controller entry (repeatable: one per --controller, paired in order)")
    p.add_argument("--tune", type=int, metavar="N",
                   help="first tune every law (and entry) without a tuned file of at least N trials "
                        "(bench tune --suite S --controller L --budget N), into --gains-dir")
    p.add_argument("--gains-dir", type=Path, metavar="DIR",
                   help="where the tuned gains files are, DIR/<suite>/<law>.toml (default datasets/gains)")
    p.add_argument("--no-tuned", action="store_true", help="rank the laws at their defaults only")
    p.add_argument("--entries", type=Path, metavar="DIR",
                   help="then pack every entry ranked (laws, law@tuned, --controller entries) into DIR/<entry>/ "
                        "from the runs just ranked (bench entry, docs/entries.md; e.g. reports/entries)")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress")


def _positive(args, *opts) -> None:
    for opt in opts:
        value = getattr(args, opt)
        if value is not None and value < 1:
            raise InputError(f"option '--{opt}': found {value!r}, expected a positive integer")


def run(args: argparse.Namespace) -> int:
    from dataclasses import replace

    _positive(args, "replicates", "workers", "tune")
    gains = args.gains or []
    if gains and len(gains) != len(args.controller or []):
        raise InputError(f"option '--gains': found {len(gains)} gains files with {len(args.controller or [])} "
                         "--controller entries, expected one per --controller (paired in order)")
    for g in gains:
        if not g.is_file():
            raise InputError(f"option '--gains': found {str(g)!r}, expected an existing gains file")
    if args.tune and args.no_tuned:
        raise InputError("option '--no-tuned': found it with --tune, expected one of the two")
    if args.entries is not None and args.replicates == 1:
        raise InputError("option '--entries': found it with --replicates 1, expected --replicates >= 2 (an entry "
                         "states intervals)")
    from bench.logs.folder import check_writable

    # every folder written, checked before anything runs: one line, exit 2, nothing written
    for opt, path in (("--out", args.out), ("--reports-dir", args.reports_dir), ("--entries", args.entries),
                      ("--gains-dir", args.gains_dir if args.tune else None)):
        if path is not None:
            check_writable(path, f"option '{opt}'")
    entries = [Entry(n, str(g) if g else "") for n, g in zip(args.controller or [], gains or [None] * 99)]
    gains_dir = args.gains_dir or ""
    lb = load_leaderboard(args.leaderboard, entries=entries, gains_dir=gains_dir,
                          tuned=False if args.no_tuned else None)
    if args.suite:
        unknown = [s for s in args.suite if s not in lb.suites]
        if unknown:
            raise InputError(f"option '--suite': found {unknown[0]!r}, expected one of the file's suites "
                             f"({', '.join(lb.suites)})")
        keep = [i for i, s in enumerate(lb.suites) if s in args.suite]
        lb = replace(lb, suites=tuple(lb.suites[i] for i in keep), sweeps=tuple(lb.sweeps[i] for i in keep))
    progress = not args.quiet
    if args.tune:
        from bench.scenarios.tables import data_dir

        stage(f"tuning, budget {args.tune} trials per law and suite", progress)
        tune_entries(lb, args.tune, gains_dir or data_dir() / "gains", args.reports_dir, args.workers, progress,
                     laws=[e.name for e in entries] or None, out=args.out)
        lb2 = load_leaderboard(args.leaderboard, entries=entries, gains_dir=gains_dir)  # now with law@tuned
        lb = replace(lb, sweeps=tuple(s for s in lb2.sweeps if s.id in {x.id for x in lb.sweeps}))
    if args.replicates:
        lb = replace(lb, sweeps=tuple(replace(s, replicates=args.replicates) for s in lb.sweeps))
    try:
        files = run_leaderboard(lb, args.out, workers=args.workers, progress=progress)
    except KeyboardInterrupt:  # bench.cli.main prints it on one line
        raise KeyboardInterrupt(f"the finished chunks in {args.out} are kept; the same command resumes") from None
    stage("tables and page", progress)
    page, tables = write_leaderboard(lb, files, args.reports_dir, progress)
    for suite, t in tables.items():
        first = t.pooled[t.pooled["group"] == 1]
        print(f"{suite:<10} rank {first['rank'].iloc[0]}: " + ", ".join(first["controller"]) +
              f" (score {first['score'].iloc[0]:.3g} m)")
    print(f"leaderboard written to {page}")
    if args.entries is not None:
        from bench.studies.entry import pack_entries

        stage(f"entries into {args.entries}", progress)
        paths = pack_entries(lb, args.entries, args.out, args.suite or (), args.replicates, args.workers, progress)
        print(f"{len(paths)} entries written to {args.entries}")
    return 0
