"""``bench check [DIR]``: the paper's claims on a results folder; exit 0 only if every claim holds.

Exit status (:data:`EXIT_STATUS`): 0 every claim that applies holds (or none
applies); 1 a claim fails on the runs it covers; 3 no claim fails, but runs a
claim covers are missing from the folder (each such claim is "not judged" and
the missing runs are named); 2 bad input: no results folder, a folder with no
runs, or a claim not held while some of the folder's trace files were
unreadable (each named on one line, its run counted missing).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from bench.analysis.claims import format_claims, judge_claims, missing_runs
from bench.cli.report import folder_runs
from bench.logs.results import load_runs

__all__ = ["EXIT_FAILED", "EXIT_MISSING", "EXIT_STATUS", "add_arguments", "evaluate_claims", "run"]

EXIT_FAILED = 1  #: a claim fails on the runs it covers
EXIT_MISSING = 3  #: no claim fails, but runs a claim covers are missing
EXIT_STATUS = ("exit status: 0 every claim holds; 1 a claim fails; 3 none fails but runs a claim covers are "
               "missing (named); 2 bad input (no folder, no runs, or unreadable trace files)")
SHOWN = 12  #: missing runs named on the summary line before "and N more"


def evaluate_claims(runs_dir: str | Path, claims=None):
    """Judge ``claims`` (default: those that apply to the folder's suite) on a results folder."""
    return judge_claims(load_runs(runs_dir), claims)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("dir", nargs="?", type=Path, default=Path("datasets/runs"), help="results folder")
    p.epilog = EXIT_STATUS


def _count(n: int, what: str) -> str:
    return f"{n} {what}" if n == 1 else f"{n} {what}s"


def run(args: argparse.Namespace) -> int:
    runs, problems = folder_runs(args.dir)
    results = judge_claims(runs)
    if not results:
        print(f"no claim of the paper applies to the runs in {args.dir} (their suite declares none)")
        return 0
    print(format_claims(results))
    held = sum(r.passed for r in results)
    failed = sum(r.judged and not r.passed for r in results)
    absent = missing_runs(results)
    line = f"{held}/{len(results)} claims hold"
    if failed:
        line += f", {failed} {'fails' if failed == 1 else 'fail'}"
    unjudged = len(results) - held - failed
    if unjudged:
        shown = ", ".join(absent[:SHOWN]) + (f" and {len(absent) - SHOWN} more" if len(absent) > SHOWN else "")
        line += (f", {unjudged} not judged: {_count(len(absent), 'run')} they cover "
                 f"{'is' if len(absent) == 1 else 'are'} missing from {args.dir} ({shown})")
    print(line)
    if held == len(results):
        return 0
    if problems:
        print(f"bench: error: {_count(len(results) - held, 'claim')} not held, with unreadable trace files in "
              f"{args.dir} ({len(problems)}, their runs counted missing)", file=sys.stderr)
        return 2
    return EXIT_FAILED if failed else EXIT_MISSING
