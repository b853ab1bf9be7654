"""``bench view CASE DISTURBANCE [DIR]``: open a case x disturbance recording in the Rerun viewer.

The native viewer needs a display: without one (on Linux, ``DISPLAY`` and
``WAYLAND_DISPLAY`` unset) ``bench view`` exits with status 2 and one line
naming the alternatives. ``--web`` serves the recording in Rerun's web viewer
instead (``rerun --serve-web``), bound to 127.0.0.1 only, never to every
interface, and prints the URL to open (on another machine: forward both
ports, e.g. ``ssh -L 9090:127.0.0.1:9090 -L 9876:127.0.0.1:9876 HOST``). The
native viewer's own server is bound to 127.0.0.1 too (``--bind``). A busy
port is a one-line error before anything starts; the viewer never outlives
``bench`` (SIGTERM and Ctrl-C stop it; on Linux it also gets SIGTERM when
``bench`` is killed outright, ``PR_SET_PDEATHSIG``).
"""

from __future__ import annotations

import argparse
import difflib
import os
import signal
import socket
import subprocess
import sys
from collections.abc import Iterable
from pathlib import Path

from bench import registry
from bench.errors import InputError
from bench.logs.recordings import RECORDINGS_DIR, recording_path

__all__ = ["BIND", "add_arguments", "has_display", "port_in_use", "rerun_binary", "run", "web_url"]

#: The only address the viewer's servers listen on.
BIND = "127.0.0.1"


def has_display() -> bool:
    """A display the native viewer can open a window on (always on macOS and Windows)."""
    if sys.platform == "darwin" or sys.platform.startswith("win"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def web_url(web_port: int, grpc_port: int) -> str:
    """The web viewer's address, connected to the recording's gRPC proxy (both on :data:`BIND`)."""
    from urllib.parse import quote

    return f"http://{BIND}:{web_port}/?url=" + quote(f"rerun+http://{BIND}:{grpc_port}/proxy", safe="")


def port_in_use(port: int) -> bool:
    """Something listens on ``BIND:port`` already (a server left running): binding it fails."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # a closed server's TIME_WAIT is not "in use"
        try:
            s.bind((BIND, port))
        except OSError:
            return True
    return False


def _die_with_parent() -> None:  # pragma: no cover (runs in the child, before exec)
    """The viewer gets SIGTERM when ``bench`` dies, however it dies (Linux's ``PR_SET_PDEATHSIG``)."""
    import ctypes

    try:
        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)  # 1 = PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def _serve(cmd: list[str]) -> int:
    """Run the viewer until it exits; Ctrl-C (130) or SIGTERM (143) to ``bench`` stops it too, never orphaned."""
    child = subprocess.Popen(cmd, preexec_fn=_die_with_parent if sys.platform.startswith("linux") else None)

    def stop(signum, frame):
        raise SystemExit(128 + signum)

    previous = signal.signal(signal.SIGTERM, stop)
    try:
        return child.wait()
    except KeyboardInterrupt:
        return 130
    finally:
        signal.signal(signal.SIGTERM, previous)
        if child.poll() is None:
            child.terminate()
            try:
                child.wait(timeout=5)
            except subprocess.TimeoutExpired:
                child.kill()
                child.wait()


def rerun_binary() -> Path:
    """The viewer binary the ``rerun`` command runs (``RERUN_CLI_PATH`` overrides it)."""
    if "RERUN_CLI_PATH" in os.environ:
        return Path(os.environ["RERUN_CLI_PATH"])
    import rerun_cli

    base = Path(rerun_cli.__file__).parent
    bundled = base / "Rerun.app" / "Contents" / "MacOS" / "Rerun"
    target = bundled if sys.platform == "darwin" and bundled.exists() else base / "rerun"
    return target.with_name(target.name + ".exe") if sys.platform.startswith("win") else target


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("case", metavar="CASE", help="case id (e.g. line)")
    p.add_argument("disturbance", metavar="DISTURBANCE", help="disturbance id (e.g. none)")
    p.add_argument("dir", nargs="?", type=Path, default=Path("datasets/runs"), metavar="DIR",
                   help="results folder (default datasets/runs)")
    p.add_argument("--print-path", action="store_true", help="only print the recording's path")
    p.add_argument("--web", action="store_true", help="serve the recording in Rerun's web viewer on 127.0.0.1 "
                   "and print its URL (no display needed)")
    p.add_argument("--web-port", type=int, default=9090, metavar="PORT", help="web viewer port (default 9090)")
    p.add_argument("--grpc-port", type=int, default=9876, metavar="PORT",
                   help="port of the recording's gRPC server (default 9876)")


def _known(names: Iterable[str], out: Path, position: int) -> set[str]:
    """Registered names and the ones the folder's recordings carry (cases from TOML files)."""
    found = {p.stem.split("__")[position] for p in (out / RECORDINGS_DIR).glob("*__*.rrd")}
    return set(names) | found


def _write_hint(case: str, disturbance: str, out: Path) -> str:
    """The ``bench run`` that writes the recording: the first suite (its own folder first) holding the cell."""
    from bench.scenarios.suites import resolve_suite, suite_names

    suites = [resolve_suite(n) for n in suite_names()]
    holds = [s for s in suites
             if (not s.cases or case in s.cases) and (not s.disturbances or disturbance in s.disturbances)]
    holds.sort(key=lambda s: Path(s.out) != out)
    if not holds:
        return f"'bench run --case {case} --disturbance {disturbance} --out {out}' (without --no-recordings)"
    s = holds[0]
    if Path(s.out) == out:
        return f"'bench run --suite {s.id}' (without --no-recordings)"
    other = "" if any(Path(t.out) == out for t in suites) else f"; or 'bench run --suite {s.id} --out {out}'"
    return (f"'bench run --suite {s.id}' (without --no-recordings), then 'bench view {case} {disturbance} "
            f"{s.out}'{other}")


def run(args: argparse.Namespace) -> int:
    out: Path = args.dir
    for kind, value, reg, pos in (("case", args.case, registry.cases, 0),
                                  ("disturbance", args.disturbance, registry.disturbances, 1)):
        known = _known(reg.names(), out, pos)
        if value not in known:
            near = difflib.get_close_matches(value, sorted(known), n=1)
            hint = f"; did you mean '{near[0]}'?" if near else f"; expected one of: {', '.join(sorted(known))}"
            raise InputError(f"unknown {kind} '{value}'{hint}")
    path = recording_path(out, args.case, args.disturbance)
    if not path.is_file():
        raise InputError(f"recording {path}: not found; write it with {_write_hint(args.case, args.disturbance, out)}")
    if args.print_path:
        print(path)
        return 0
    for opt in ("web_port", "grpc_port"):
        value = getattr(args, opt)
        if not 1 <= value <= 65535:
            raise InputError(f"option '--{opt.replace('_', '-')}': found {value}, expected a port in 1..65535")
    if args.web and args.web_port == args.grpc_port:
        raise InputError(f"option '--grpc-port': found {args.grpc_port}, expected a port other than --web-port's")
    if not args.web and not has_display():
        raise InputError(f"no display to open the viewer on (DISPLAY and WAYLAND_DISPLAY are unset); serve it in "
                         f"a browser with `bench view {args.case} {args.disturbance} {out} --web`, or print the "
                         f"file with --print-path and open it where there is a display (`rerun FILE`)")
    binary = rerun_binary()
    if not binary.exists():
        print(f"bench: error: Rerun viewer not found at {binary} (is rerun-sdk installed?)", file=sys.stderr)
        return 1
    if args.web:
        for opt in ("web_port", "grpc_port"):
            if port_in_use(getattr(args, opt)):
                raise InputError(f"option '--{opt.replace('_', '-')}': port {getattr(args, opt)} on {BIND} is in "
                                 f"use (a viewer still serving?), expected a free port: stop that server or pick "
                                 f"another with --{opt.replace('_', '-')}")
        cmd = [str(binary), "--serve-web", "--bind", BIND, "--web-viewer-port", str(args.web_port),
               "--port", str(args.grpc_port), str(path)]
        print(f"serving {path} in Rerun's web viewer at {web_url(args.web_port, args.grpc_port)} "
              f"(listening on {BIND} only; Ctrl-C stops it)", flush=True)
    else:
        cmd = [str(binary), "--bind", BIND, str(path)]
    return _serve(cmd)
