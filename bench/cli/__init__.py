"""The ``bench`` command line.

Argument parsing only: each subcommand lives in its own module here,
imported only when used, which defines ``add_arguments(parser)`` and ``run(args)
-> int``, a thin call into the rooms that do the work (:mod:`bench.studies`,
:mod:`bench.report`, :mod:`bench.logs`, :mod:`bench.analysis`). Bad input (a
malformed scenario, an unknown name, a bad option value) prints one line
``bench: error: ...`` to stderr and exits with status 2 before anything is
written.

Run as the ``bench`` command (``main()`` without ``argv``) the process tunes
Python's cyclic garbage collector, which changes nothing but the time: a
higher first threshold (:data:`GC_THRESHOLDS`: the imports create ~150,000
long-lived objects, python-control's alone ~86,000, and each of the 4-5 full
collections they triggered re-examined them all, 0.2-0.4 s in all), and a
final ``gc.freeze()``, so the interpreter's exit does not collect what it is
about to free anyway (0.3-0.4 s). Called from Python (``main([...])``) it
leaves the collector alone.
"""

from __future__ import annotations

import argparse
import errno
import gc
import importlib
import os
import sys

from bench.errors import input_errors, one_line_warnings
from bench.logs.manifest import project_version

__all__ = ["COMMANDS", "GC_THRESHOLDS", "main", "one_line"]

#: subcommand -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "list": ("bench.cli.list", "list everything a flag can name: controllers, plants, cases, disturbances, suites, "
             "actuator presets, sweeps, leaderboards"),
    "run": ("bench.cli.run", "run one controller x case x disturbance, or the whole matrix (--all)"),
    "report": ("bench.cli.report", "regenerate reports/ (tables, figures) from a results folder"),
    "check": ("bench.cli.check", "check the paper's claims on a results folder"),
    "view": ("bench.cli.view", "open a case x disturbance recording in the Rerun viewer"),
    "sweep": ("bench.cli.sweep", "seeded Monte Carlo sweep described by a TOML file"),
    "perf": ("bench.cli.perf", "measure the engine's speed against a plain solve_ivp loop"),
    "tune": ("bench.cli.tune", "tune a controller's gains by minimising a cost"),
    "leaderboard": ("bench.cli.leaderboard", "rank every law per suite in rank groups (paired, stratified 95% intervals), at defaults and tuned"),
    "manoeuvre": ("bench.cli.manoeuvre", "turning circle, zig-zag or pull-out of a plant (figures, a plot)"),
    "entry": ("bench.cli.entry", "pack an entry anyone can re-run (law, gains, policy, protocol, scores), or "
              "verify one (entry verify FOLDER)"),
    "identify": ("bench.cli.identify", "fit the paper's 3-DOF model to manoeuvres of a plant (a design model's "
                 "parameter set)"),
}


def one_line(text: str) -> str:
    """``text`` with its control characters (line breaks from a name given as input among them) escaped."""
    import unicodedata

    return "".join(repr(ch)[1:-1] if unicodedata.category(ch) in ("Cc", "Zl", "Zp") else ch for ch in text)


class _Parser(argparse.ArgumentParser):
    """argparse with a one-line error (``bench: error: ...``, exit status 2), like every other bad input."""

    def error(self, message: str):  # type: ignore[override]
        self.exit(2, f"bench: error: {one_line(f'{self.prog}: {message}')} (see `{self.prog} --help`)\n")


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    parser = _Parser(prog="bench", description="auv-bench: trajectory tracking benchmark for AUVs")
    parser.add_argument("--version", action="version", version=f"auv-bench {project_version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module, help_) in COMMANDS.items():
        # help strings are %-formatted by argparse ("95% intervals" would be a format): escape them
        p = sub.add_parser(name, help=help_.replace("%", "%%"), description=help_)
        if only is None or only == name:
            try:
                mod = importlib.import_module(module)
            except ModuleNotFoundError as exc:
                if exc.name != module:
                    raise
                p.set_defaults(_missing=module)
                continue
            mod.add_arguments(p)
            p.set_defaults(_run=mod.run)
    return parser


#: ``gc.set_threshold`` of the ``bench`` process (Python's default: 700, 10, 10)
GC_THRESHOLDS = (50_000, 20, 20)


def main(argv: list[str] | None = None) -> int:
    entry = argv is None  # the `bench` command itself, not a call from Python
    if entry:
        gc.set_threshold(*GC_THRESHOLDS)
        _on_interrupt()
        one_line_warnings()
    try:
        # not list(): importing the subcommand module bench.cli.list binds the name `list` in this package
        code = _main(sys.argv[1:] if entry else [*argv])
        if entry:
            sys.stdout.flush()  # a closed pipe shows here, not in the interpreter's exit
        return code
    except BrokenPipeError:  # `bench list | head`: the reader left; say nothing more (Python's documented recipe)
        if not entry:
            raise
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141  # 128 + SIGPIPE, as a shell reports a command killed by it
    except KeyboardInterrupt as exc:  # Ctrl-C: one line (what the folder holds, when the command knows), no traceback
        if not entry:
            raise
        word, code = ("terminated", 143) if _TERMINATED else ("interrupted", 130)  # 128 + SIGTERM, 128 + SIGINT
        print(f"bench: {word}{f'; {exc}' if str(exc) else ''}", file=sys.stderr)
        return code
    finally:
        if entry:  # the process ends next: its objects need no collection on the way out
            gc.freeze()


#: set when SIGTERM stopped the command (exit 143, "terminated")
_TERMINATED = False


def _on_interrupt() -> None:
    """Ctrl-C raises KeyboardInterrupt once; a second one does not interrupt the clean-up on the way out.

    SIGTERM (a job scheduler, ``timeout``, ``kill PID``) stops the command the same way: it reaches the
    main process alone, not its worker processes as Ctrl-C does, so without this the default action would
    end the main process at once and leave its workers computing; the interrupt path terminates them."""
    import signal

    def handler(signum, frame):
        global _TERMINATED
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        _TERMINATED = signum == signal.SIGTERM
        raise KeyboardInterrupt

    if signal.getsignal(signal.SIGINT) is signal.default_int_handler:  # not where Ctrl-C is ignored (`nohup`, `&`)
        signal.signal(signal.SIGINT, handler)
    if signal.getsignal(signal.SIGTERM) is signal.SIG_DFL:
        signal.signal(signal.SIGTERM, handler)


def _main(argv: list[str]) -> int:
    command = next((a for a in argv if not a.startswith("-")), None)
    parser = build_parser(command if command in COMMANDS else None)
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    if getattr(args, "_missing", None):
        print(f"bench: error: command '{args.command}' is not available in this version", file=sys.stderr)
        return 2
    args.argv = ["bench", *argv]  # the command line as given, for the manifest
    try:
        return int(args._run(args) or 0)
    except input_errors() as exc:
        print(f"bench: error: {one_line(str(exc))}", file=sys.stderr)
        return 2
    except OSError as exc:  # a folder that turned read-only or full while written: one line, not a traceback
        if exc.errno not in _WRITE_ERRNOS or not exc.filename:
            raise
        print(f"bench: error: cannot write {one_line(str(exc.filename))}: {exc.strerror}", file=sys.stderr)
        return 2


#: errors of a write the writability check before a run (bench.logs.folder.check_writable) could not foresee
_WRITE_ERRNOS = frozenset(getattr(errno, n) for n in ("EROFS", "EACCES", "EPERM", "ENOSPC", "EDQUOT")
                          if hasattr(errno, n))


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
