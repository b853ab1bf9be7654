"""``bench sweep FILE|ID``: a seeded Monte Carlo sweep (:mod:`bench.studies.sweep`)."""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

from bench.errors import InputError
from bench.logs.folder import check_writable
from bench.studies.sweep import DEFAULT_OUT, check_sweep_budget, load_sweep, run_sweep, write_summary

__all__ = ["add_arguments", "run"]


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("sweep", help="sweep TOML file, or the id of one in datasets/sweeps/")
    p.add_argument("--out", type=Path, metavar="DIR", help="output folder (default build/sweeps/<id>)")
    p.add_argument("--reports-dir", type=Path, default=Path("reports"), metavar="PATH",
                   help="where the summary goes (default reports/; file name from [report] file, else sweep-<id>.md)")
    p.add_argument("--no-report", action="store_true", help="skip the markdown summary")
    p.add_argument("--executor", choices=("local", "dask"), default="local",
                   help="local processes (default) or a dask.distributed cluster")
    p.add_argument("--scheduler", metavar="ADDRESS", help="dask scheduler address (with --executor dask)")
    p.add_argument("--workers", type=int, metavar="N", help="local processes (default: the cores)")
    p.add_argument("--keep-traces", type=int, default=0, metavar="N", help="keep the traces of replicates 0..N-1")
    p.add_argument("--replicates", type=int, metavar="N", help="override the file's replicates")
    p.add_argument("--chunk-size", type=int, metavar="N", help="override the file's chunk_size (runs per task)")
    p.add_argument("--engine", choices=("auto", "numba", "numpy"), default="auto", help="stepping loop")
    p.add_argument("--plant", metavar="NAME", help="registered plant whose parameter set the file's params names "
                   "(default remus-3dof)")
    p.add_argument("--max-memory", type=float, metavar="GIB", default=None,
                   help="refuse a sweep estimated to hold more at once (GiB; default 2)")
    p.add_argument("--max-steps", type=float, metavar="N", default=None,
                   help="refuse a sweep of more plant steps in all (default 1e10)")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    spec = load_sweep(args.sweep, plant=args.plant)
    for opt in ("replicates", "chunk_size", "workers"):
        value = getattr(args, opt)
        if value is not None and value < 1:
            raise InputError(f"option '--{opt.replace('_', '-')}': found {value!r}, expected a positive integer")
    if args.keep_traces < 0:
        raise InputError(f"option '--keep-traces': found {args.keep_traces!r}, expected a non-negative integer")
    if args.replicates:
        spec = replace(spec, replicates=args.replicates)
    if args.chunk_size:
        spec = replace(spec, chunk_size=args.chunk_size)
    if args.executor == "dask" and not args.scheduler:
        raise InputError("option '--scheduler': missing, expected a dask scheduler address (with --executor dask)")
    if args.executor == "local" and args.scheduler:
        raise InputError("option '--scheduler': only with --executor dask")
    check_sweep_budget(spec, args.workers, args.keep_traces, args.max_memory, args.max_steps)
    out = args.out or DEFAULT_OUT / spec.id
    check_writable(out, "option '--out'")  # before anything runs
    if not args.no_report:
        check_writable(args.reports_dir, "option '--reports-dir'")
    try:
        manifest = run_sweep(spec, out, executor=args.executor, scheduler=args.scheduler, workers=args.workers,
                             keep_traces=args.keep_traces, engine=args.engine, progress=not args.quiet)
    except KeyboardInterrupt:
        raise KeyboardInterrupt(f"the finished chunks in {out} are kept; the same command resumes") from None
    csv, md = write_summary(spec, out, None if args.no_report else args.reports_dir)
    rate = manifest["computed_runs"] / manifest["wall_time"] if manifest["wall_time"] > 0 else float("nan")
    print(f"{manifest['runs']} runs ({manifest['computed_runs']} computed, {manifest['resumed_runs']} resumed) "
          f"in {manifest['wall_time']:.1f} s ({rate:.0f} runs/s) on {args.executor}")
    print(f"results in {manifest['runs_file']}, summary in {csv}" + (f" and {md}" if md else ""))
    return 0
