"""``bench report [DIR] [--reports-dir PATH]``: regenerate the report (tables, figures, page) from a results folder.

The report goes beside the results (``DIR/reports``) unless ``--reports-dir`` says otherwise; only
``bench report`` without DIR (the paper suite's folder) rewrites the committed ``reports/``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

from bench import registry
from bench.errors import InputError
from bench.logs.results import load_runs
from bench.report.build import write_report
from bench.errors import counted

__all__ = ["add_arguments", "folder_runs", "report_dirs", "run"]


def folder_runs(out: Path) -> tuple[list[tuple[Any, dict]], list[str]]:
    """The runs of a results folder for ``bench report`` and ``bench check``, and the lines about it printed.

    A folder that is missing or holds no trace is bad input (one line, exit 2);
    an unreadable trace is one warning line naming it (the run counts as
    missing); traces of controllers that are not installed are listed.
    """
    if not out.is_dir():
        raise InputError(f"argument 'dir': found '{out}', expected a results folder (run `bench run --all`)")
    problems: list[str] = []
    runs = load_runs(out, problems)
    for p in problems:
        print(f"bench: warning: {p}", file=sys.stderr)
    if not runs and not problems:
        raise InputError(f"argument 'dir': '{out}' holds no runs (no <controller>/<case>/<disturbance>/trace.parquet); "
                         f"write them with `bench run --all --out {out}`")
    counts: dict[str, int] = {}
    for _, s in runs:
        counts[s["controller"]] = counts.get(s["controller"], 0) + 1
    installed = set(registry.controllers.names())
    gone = {c: n for c, n in sorted(counts.items()) if c not in installed}
    if gone:
        print(f"note: {counted(sum(gone.values()), 'run')} in {out} are of controllers not installed here: "
              + ", ".join(f"{c} ({counted(n, 'run')})" for c, n in gone.items()) + "; they are read as stored", file=sys.stderr)
    return runs, problems


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("dir", nargs="?", type=Path, default=None,
                   help="results folder (default the paper suite's, datasets/runs)")
    p.add_argument("--reports-dir", type=Path, default=None, metavar="PATH",
                   help="where the report goes (default DIR/reports, beside the results; without DIR the paper "
                   "suite's reports/ in the source checkout)")


def report_dirs(folder: Path | None, reports_dir: Path | None) -> tuple[Path, Path]:
    """The results folder and the reports folder of ``bench report [DIR] [--reports-dir PATH]``.

    Without DIR the paper suite's pair (``datasets/runs`` and, in the source checkout, ``reports/``:
    :func:`bench.studies.matrix.default_reports_dir`); with DIR its report goes beside it (``DIR/reports``).
    """
    from bench.scenarios.suites import resolve_suite
    from bench.studies.matrix import default_reports_dir

    suite = resolve_suite("paper") if folder is None else None
    folder = Path(suite.out) if suite is not None else folder
    return folder, (reports_dir if reports_dir is not None else default_reports_dir(folder, suite))


def run(args: argparse.Namespace) -> int:
    from bench.logs.folder import check_writable

    args.dir, args.reports_dir = report_dirs(args.dir, args.reports_dir)
    runs, _ = folder_runs(args.dir)
    check_writable(args.reports_dir, "option '--reports-dir'")
    if not runs:
        raise InputError(f"argument 'dir': no readable run in '{args.dir}'; nothing to report")
    t0 = time.perf_counter()
    written = write_report(args.dir, args.reports_dir, runs=runs)
    pngs = [p for p in written if p.suffix == ".png"]
    for path in written:
        if path.suffix != ".png":
            print(f"wrote {path}")
    if pngs:
        size = sum(p.stat().st_size for p in pngs)
        print(f"wrote {len(pngs)} figures in {pngs[0].parent} ({size / 1e6:.1f} MB)")
    print(f"report in {time.perf_counter() - t0:.1f} s")
    return 0
