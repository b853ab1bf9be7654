"""The results folder's manifest, ``DIR/manifest.json``: what produced the data.

Fields (see ``datasets/README.md``, section "Manifest"):

* ``format``: ``"auv-bench-manifest/1"``;
* ``project``: name and version of the distribution (``auv-bench``);
* ``git``: ``commit`` (``git rev-parse HEAD`` of the source tree), ``dirty``
  (uncommitted changes to tracked files, or untracked files, per ``git status
  --porcelain``, *before* the run wrote anything), ``root``, and
  ``source_commit``, ``source_dirty``: the same for the files that make the
  results (:data:`SOURCE_PATHS`: the last commit that changed them, and
  whether they had uncommitted changes), which stay the same when only
  reports are committed; ``null`` fields outside a git checkout;
* ``python``: version, implementation, executable;
* ``packages``: installed version of each declared dependency (``null`` when
  missing), and of ``auv-bench`` itself;
* ``platform``: system, release, machine, processor count, ``platform.platform()``;
* ``command``: the command line (``argv`` list and ``shlex``-joined), the
  working directory;
* ``started``, ``finished``: UTC ISO 8601 times; ``wall_time`` (s);
* ``timings``: seconds spent writing each kind of output;
* ``runs``: *every* run of the folder (its traces on disk, see
  :mod:`bench.logs.folder`), per run ``controller, case, disturbance, status,
  t_end``, ``config_hash`` (``sha256:`` of the canonical JSON of the run's
  configuration, see :func:`canonical_json`), the files written, relative to
  ``DIR``, and what produced it: ``command`` (the command line), ``commit``,
  ``dirty`` and ``started`` of that ``bench run`` (``null`` for a run whose
  producer is not known, e.g. a folder written before manifests listed it);
  the top-level ``command``, ``started``, ``git`` are those of the latest run
  into the folder;
* ``recordings``: the ``.rrd`` files written, relative to ``DIR``;
* ``broken_plugins``: one line per entry point that failed to load (only when
  one did: its laws, cases or disturbances are in none of these runs).
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import re
import shlex
import subprocess
import sys
from collections.abc import Iterable, Mapping, Sequence
from datetime import datetime, timezone
from importlib import metadata
from pathlib import Path
from typing import Any

from bench.logs.atomic import atomic_write_text

__all__ = [
    "FORMAT",
    "MANIFEST_NAME",
    "SOURCE_PATHS",
    "build_manifest",
    "canonical_json",
    "config_hash",
    "git_state",
    "package_versions",
    "project_version",
    "read_manifest",
    "stable_manifest",
    "utc_now",
    "write_manifest",
]

MANIFEST_NAME = "manifest.json"
FORMAT = "auv-bench-manifest/1"
DISTRIBUTION = "auv-bench"


def project_version() -> str:
    """The installed version of the ``auv-bench`` distribution (``bench.__version__``, which pyproject reads).

    Read from the installed metadata, not by importing :mod:`bench` (nothing
    inside the package imports its ``__init__``); ``"0+unknown"`` when the
    package runs uninstalled.
    """
    try:
        return metadata.version(DISTRIBUTION)
    except metadata.PackageNotFoundError:
        return "0+unknown"


def utc_now() -> datetime:
    return datetime.now(timezone.utc)


def canonical_json(value: Any) -> str:
    """Keys sorted, no whitespace, floats as ``repr`` (shortest round trip), UTF-8 kept."""
    return json.dumps(value, sort_keys=True, separators=(",", ":"), ensure_ascii=False, default=float)


def config_hash(config: Mapping[str, Any]) -> str:
    """``sha256:<hex>`` of the canonical JSON of a run's configuration."""
    return "sha256:" + hashlib.sha256(canonical_json(config).encode("utf-8")).hexdigest()


def _git(root: Path, *args: str) -> str | None:
    try:
        proc = subprocess.run(["git", "-C", str(root), *args], capture_output=True, text=True, timeout=20)
    except (OSError, subprocess.SubprocessError):
        return None
    return proc.stdout if proc.returncode == 0 else None


#: The files whose content makes the results: the code, the data files, the declared dependencies.
SOURCE_PATHS = ("bench", "controllers", "plants", "datasets", "pyproject.toml")


def git_state(root: str | Path | None = None) -> dict[str, Any]:
    """``{"commit", "dirty", "root", "source_commit", "source_dirty"}`` of the source tree (``null`` outside git).

    Call it before a run writes anything: a run that writes into the tree
    (the committed report) would otherwise always find it dirty.
    """
    if root is None:  # the checkout this package runs from; an installed wheel has none
        root = Path(__file__).resolve().parents[2]
        if not (root / "pyproject.toml").is_file():
            return {"commit": None, "dirty": None, "root": None, "source_commit": None, "source_dirty": None}
    root = Path(root)
    top = _git(root, "rev-parse", "--show-toplevel")
    commit = _git(root, "rev-parse", "HEAD")
    if not commit or not top:
        return {"commit": None, "dirty": None, "root": None, "source_commit": None, "source_dirty": None}
    top = top.strip()
    status = _git(Path(top), "status", "--porcelain")
    paths = [p for p in SOURCE_PATHS if (Path(top) / p).exists()]
    source = _git(Path(top), "log", "-1", "--format=%H", "--", *paths) if paths else None
    source_status = _git(Path(top), "status", "--porcelain", "--", *paths) if paths else None
    return {
        "commit": commit.strip(),
        "dirty": (status.strip() != "") if status is not None else None,
        "root": top,
        "source_commit": source.strip() or None if source is not None else None,
        "source_dirty": (source_status.strip() != "") if source_status is not None else None,
    }


def package_versions(distribution: str = DISTRIBUTION) -> dict[str, str | None]:
    """Installed versions of ``distribution`` and of every dependency it declares."""
    names = [distribution]
    try:
        requires = metadata.requires(distribution) or []
    except metadata.PackageNotFoundError:
        requires = []
    for req in requires:
        if "extra ==" in req:
            continue
        name = re.split(r"[\s\[<>=!~;(]", req.strip(), maxsplit=1)[0]
        if name and name not in names:
            names.append(name)
    out: dict[str, str | None] = {}
    for name in names:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def _relative(path: str | Path, out: Path) -> str:
    p = Path(path)
    try:
        return p.resolve().relative_to(out.resolve()).as_posix()
    except ValueError:
        return p.as_posix()


def build_manifest(
    out: str | Path,
    runs: Iterable[Any],
    *,
    argv: Sequence[str] | None = None,
    started: datetime | None = None,
    finished: datetime | None = None,
    files: Mapping[tuple[str, str, str], Sequence[str | Path]] | None = None,
    recordings: Sequence[str | Path] = (),
    timings: Mapping[str, float] | None = None,
    git: Mapping[str, Any] | None = None,
    kept: Iterable[Mapping[str, Any]] = (),
    previous: Mapping[tuple[str, str, str], Mapping[str, Any]] | None = None,
) -> dict[str, Any]:
    """The manifest as a dictionary; ``runs`` are :class:`bench.sim.harness.RunResult` objects.

    ``files``: ``(controller, case, disturbance) -> paths`` of every run;
    ``git``: :func:`git_state` taken before the run (default: now); ``kept``:
    the summaries of the folder's other runs (read from their traces), whose
    rows come from ``previous`` (the folder's manifest before this run) when
    it describes the same configuration, else with an unknown producer.
    """
    out = Path(out)
    argv = list(sys.argv if argv is None else argv)
    finished = finished or utc_now()
    started = started or finished
    files = files or {}
    git = dict(git_state() if git is None else git)
    previous = previous or {}
    produced = {"command": shlex.join(argv), "commit": git.get("commit"), "dirty": git.get("dirty"),
                "started": started.isoformat()}
    run_rows = []

    def row(controller, case, disturbance, status, t_end, config, producer):
        key = (controller, case, disturbance)
        return {"controller": controller, "case": case, "disturbance": disturbance, "status": status,
                "t_end": t_end, "config_hash": config_hash(config),
                "files": [_relative(p, out) for p in files.get(key, ())], **producer}

    for r in runs:
        run_rows.append(row(r.controller, r.case, r.disturbance, r.status, r.t_end, r.config, produced))
    unknown = dict.fromkeys(produced)
    for s in kept:
        key = (s["controller"], s["case"], s["disturbance"])
        old = previous.get(key) or {}
        h = config_hash(s.get("config") or {})
        producer = {k: old.get(k) for k in produced} if old.get("config_hash") == h else unknown
        run_rows.append(row(*key, s.get("status"), s.get("t_end"), s.get("config") or {}, producer))
    run_rows.sort(key=lambda row: (row["controller"], row["case"], row["disturbance"]))
    return {
        "format": FORMAT,
        "project": {"name": DISTRIBUTION, "version": project_version()},
        "git": git,
        "python": {
            "version": platform.python_version(),
            "implementation": platform.python_implementation(),
            "executable": sys.executable,
        },
        "packages": package_versions(),
        "platform": {
            "system": platform.system(),
            "release": platform.release(),
            "machine": platform.machine(),
            "cpu_count": os.cpu_count(),
            "platform": platform.platform(),
        },
        "command": {"argv": argv, "line": shlex.join(argv), "cwd": os.getcwd()},
        "started": started.isoformat(),
        "finished": finished.isoformat(),
        "wall_time": (finished - started).total_seconds(),
        "timings": dict(timings or {}),
        "runs": run_rows,
        "recordings": sorted(_relative(p, out) for p in recordings),
        **_broken_plugins(),
    }


def _broken_plugins() -> dict[str, list[str]]:
    """``{"broken_plugins": [message, ...]}`` for the entry points that failed to load (their laws, cases or
    disturbances are in no run of this process); empty (no key) when every plugin loaded."""
    from bench.registry import broken_plugins

    broken = [b.message for b in broken_plugins()]
    return {"broken_plugins": broken} if broken else {}


def write_manifest(out: str | Path, runs: Iterable[Any], **kwargs: Any) -> Path:
    """Build the manifest (see :func:`build_manifest`) and write ``out/manifest.json`` atomically."""
    path = Path(out) / MANIFEST_NAME
    manifest = build_manifest(out, runs, **kwargs)
    atomic_write_text(path, json.dumps(manifest, indent=2, sort_keys=False, default=float) + "\n")
    return path


#: What :func:`stable_manifest` keeps: fields that do not change when the same commit is rerun on the same machine.
_STABLE = {"format": None, "project": None, "git": ("source_commit", "source_dirty"),
           "python": ("version", "implementation"), "packages": None, "platform": ("system", "machine"),
           "command": ("line",), "runs": None, "broken_plugins": None}
_STABLE_RUN = ("controller", "case", "disturbance", "status", "t_end", "config_hash", "files", "command")


def stable_manifest(manifest: Mapping[str, Any]) -> dict[str, Any]:
    """The manifest without what changes from one run of the same commit to the next (the report's copy).

    No absolute path (executable, working directory, repository root), host
    detail (kernel release) or wall-clock stamp (start, end, timings, each
    run's ``started``), and the source commit rather than ``HEAD`` (which a
    commit of the report itself would change): committed reports stay
    byte-identical when ``make bench`` reruns an unchanged commit. Versions
    (Python's and the packages') are ``major.minor``, and the command lines
    lack the console-only options (``-q``): a patch release or a quiet run
    changes no committed page. The results folder's own ``manifest.json``
    keeps everything.
    """
    out: dict[str, Any] = {}
    for key, keep in _STABLE.items():
        value = manifest.get(key)
        if value is None:
            continue
        if key == "runs" and isinstance(value, list):
            value = [{k: _stable_value(k, r.get(k)) for k in _STABLE_RUN if k in r} if isinstance(r, Mapping) else r
                     for r in value]
        elif key == "packages" and isinstance(value, Mapping):
            value = {k: _major_minor(v) for k, v in value.items()}
        elif keep is not None and isinstance(value, Mapping):
            value = {k: _stable_value(k, value.get(k)) for k in keep if k in value}
        out[key] = value
    return out


#: Options of `bench` that change what the console shows, never what is written (dropped from the report's copy).
CONSOLE_OPTIONS = ("-q", "--quiet")


def _major_minor(version: Any) -> Any:
    """``"4.70.2"`` -> ``"4.70"``: a patch release changes no committed page (the folder's manifest keeps it)."""
    if not isinstance(version, str):
        return version
    m = re.match(r"(\d+)\.(\d+)", version)
    return f"{m.group(1)}.{m.group(2)}" if m else version


def _stable_value(key: str, value: Any) -> Any:
    if key == "version":  # Python's
        return _major_minor(value)
    if key in ("line", "command") and isinstance(value, str):
        try:
            return shlex.join(a for a in shlex.split(value) if a not in CONSOLE_OPTIONS)
        except ValueError:
            return value
    return value


def read_manifest(out: str | Path) -> dict[str, Any]:
    return json.loads((Path(out) / MANIFEST_NAME).read_text(encoding="utf-8"))
