"""``bench entry NAME`` packs an entry anyone can re-run; ``bench entry verify FOLDER`` re-runs one
(:mod:`bench.studies.entry`, docs/entries.md)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

__all__ = ["add_arguments", "run"]


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("name", metavar="NAME",
                   help="an entry of the leaderboard (a law of its file, law@tuned, or a registered law such as "
                        "policy with --gains), or 'verify' to re-run FOLDER")
    p.add_argument("folder", nargs="?", type=Path, default=None, metavar="FOLDER",
                   help="with 'verify': the entry folder to re-run")
    p.add_argument("--gains", default=None, metavar="FILE",
                   help="the entry's gains file (for policy: the gains file naming the policy file)")
    p.add_argument("--out", type=Path, default=None, metavar="FOLDER",
                   help="where the entry is written (default build/entries/NAME)")
    p.add_argument("--leaderboard", default="leaderboard", metavar="NAME|FILE",
                   help="the protocol: a leaderboard file (default the shipped 'leaderboard')")
    p.add_argument("--runs", type=Path, default=None, metavar="DIR",
                   help="the leaderboard's sweeps (bench leaderboard --out, e.g. build/leaderboard): the entry's "
                        "runs there whose fingerprint matches are reused, only the others computed")
    p.add_argument("--gains-dir", type=Path, default=None, metavar="DIR",
                   help="where law@tuned's gains files are, DIR/<suite>/<law>.toml (default datasets/gains)")
    p.add_argument("--suite", action="append", default=[], metavar="NAME",
                   help="only this suite (repeatable; with verify: re-run only this suite of the entry)")
    p.add_argument("--case", action="append", default=[], metavar="ID",
                   help="only this case (repeatable; with verify: re-run only this case, a quick check)")
    p.add_argument("--replicates", type=int, default=None, metavar="N",
                   help="replicates per case x disturbance (default the leaderboard's)")
    p.add_argument("--workers", type=int, default=None, metavar="N", help="worker processes (default all cores)")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress lines")


def run(args: argparse.Namespace) -> int:
    from bench.errors import InputError
    from bench.studies.entry import pack_entry, verify_entry

    if args.name == "verify":
        if args.folder is None:
            raise InputError("bench entry verify: FOLDER missing, expected an entry folder written by `bench entry`")
        for opt in ("gains", "out", "runs", "replicates", "gains_dir"):
            if getattr(args, opt) is not None:
                raise InputError(f"bench entry verify: option '--{opt.replace('_', '-')}' found, expected only "
                                 "--suite, --case, --workers, -q (the folder states the rest)")
        ok, rows, notes = verify_entry(args.folder, workers=args.workers, progress=not args.quiet,
                                       suites=args.suite, cases=args.case)
        print(f"{'suite':<10} {'case':<14} {'stated [95% interval]':<28} {'re-run':>9}")
        for r in rows:
            print(f"{r['suite']:<10} {r['case']:<14} {r['stated']:8.4f} [{r['lo']:.4f}, {r['hi']:.4f}]"
                  f"{'':<4} {r['found']:9.4f}  {'inside' if r['inside'] else 'OUTSIDE'}")
        for n in notes:
            print(f"note: {n}")
        print(f"{args.folder}: {'every score inside its stated interval' if ok else 'some score OUTSIDE its interval'}")
        return 0 if ok else 1
    if args.folder is not None:
        raise InputError(f"bench entry {args.name}: unexpected argument '{args.folder}' (FOLDER goes with 'verify'; "
                         "use --out for where the entry is written)")
    if args.runs is not None and not args.runs.is_dir():
        raise InputError(f"option '--runs': found {str(args.runs)!r}, expected a folder of the leaderboard's sweeps "
                         "(bench leaderboard --out)")
    out = args.out or Path("build/entries") / args.name
    path = pack_entry(args.name, out, args.gains, args.leaderboard, args.suite, args.case, args.replicates,
                      args.workers, not args.quiet, runs=args.runs, gains_dir=args.gains_dir or "")
    print(f"wrote {path}", file=sys.stdout)
    return 0
