"""A results folder as one coherent thing: its runs are the traces on disk.

``DIR/<controller>/<case>/<disturbance>/trace.parquet`` are the folder's runs;
``metrics.csv``, ``metrics.parquet``, ``manifest.json``, the recordings and the
report are regenerated from *all* of them after every ``bench run`` into the
folder: a run into a folder merges, a rerun of a cell replaces that cell.
This module holds the mechanics a ``bench run`` goes through
(:class:`ResultsFolder`, used as a context manager):

* a **lock** ``<parent>/.<name>.lock`` (an exclusive ``flock``, the holder's pid
  inside), so two ``bench run`` never interleave in one folder: the second is
  refused with one line naming the holder. The kernel releases the lock of a
  killed process; the file is removed on exit;
* **stale temporary files** (``.<file>.<pid>.tmp``, left by a killed run) under
  the folder are removed, and a ``--clean`` that was killed half way is undone
  (below);
* the **configuration check** (:func:`check_coherent`): a run whose suite,
  settings (step, control period, log rate, run length unless it is the case's
  own, error bound, seed, actuators, noise), plant or model differs from the
  runs already in the folder, or that runs a law with other gains, a case or a
  disturbance id with another definition, is refused with one line naming the
  first difference, unless ``--clean``;
* **staging**: every run writes a new folder beside the old one
  (``<parent>/.<name>.new-<pid>``; a merge starts it as a hard-linked copy of
  the old folder, which every file written then replaces, each write being
  atomic, so the old folder's files are never touched) and swaps the two in one
  atomic ``renameat2(RENAME_EXCHANGE)`` at the end (a rename when there was no
  folder; two renames where the kernel lacks the exchange, undone by the next
  run if killed between them), then deletes the old one: a killed or
  interrupted run leaves the old folder (nothing, for a first run) or the new
  one, never a mix. ``--clean`` starts the new folder empty. A folder that is a
  symbolic link is written in place (no staging);
* **writability** (:func:`check_writable`, called before anything runs): a
  folder that cannot be created or written is one line, exit 2.

Reading a folder back never stops at a bad file: :func:`scan` and
:func:`read_runs` report an unreadable trace as one line naming the file, and
the run counts as missing.
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import json
import math
import os
import shutil
import tempfile
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from bench.errors import InputError
from bench.logs.manifest import MANIFEST_NAME
from bench.logs.traces import META_KEY, TRACE_NAME, read_trace
from bench.errors import counted

__all__ = ["FIRST_KEYS", "FolderBusyError", "ResultsFolder", "StoredRun", "check_coherent", "check_writable",
           "first_difference", "read_runs", "remove_stale_temporaries", "run_setup", "scan"]

RunKey = tuple[str, str, str]


class FolderBusyError(InputError):
    """Another ``bench run`` holds the results folder's lock."""


@dataclass
class StoredRun:
    """A trace file of a results folder: its metadata, or why it could not be read."""

    key: RunKey
    path: Path
    summary: dict[str, Any] | None = None
    problem: str | None = None  #: one line: why the file is unreadable (the run counts as missing)


def _first_line(exc: BaseException) -> str:
    lines = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {lines[0]}" if lines else type(exc).__name__


def trace_keys(out: Path) -> list[tuple[RunKey, Path]]:
    """``(controller, case, disturbance)`` and path of every trace file under ``out``, sorted."""
    out = Path(out)
    if not out.is_dir():
        return []
    return sorted((tuple(p.relative_to(out).parts[:3]), p)  # type: ignore[misc]
                  for p in out.glob(f"*/*/*/{TRACE_NAME}"))


def scan(out: Path) -> dict[RunKey, StoredRun]:
    """Every trace of ``out`` with its metadata (read from the file's footer only, not the data)."""
    import pyarrow.parquet as pq

    found: dict[RunKey, StoredRun] = {}
    for key, path in trace_keys(out):
        run = StoredRun(key, path)
        try:
            meta = pq.read_schema(path).metadata or {}
            run.summary = json.loads(meta[META_KEY])
            if not isinstance(run.summary, dict) or not isinstance(run.summary.get("config"), dict):
                raise ValueError("no auv_bench metadata")
        except Exception as exc:  # any unreadable file: one line, the run counts as missing
            run.summary, run.problem = None, f"{path}: unreadable ({_first_line(exc)}); counted missing"
        found[key] = run
    return found


def read_runs(paths: Iterable[Path], problems: list[str] | None = None) -> list[tuple[Any, dict[str, Any]]]:
    """``(trace, summary)`` of each readable trace file; an unreadable one adds a line to ``problems``.

    Without ``problems`` an unreadable file raises a one-line :class:`InputError`.
    """
    out = []
    for path in paths:
        try:
            frame, meta = read_trace(path)
            if not isinstance(meta.get("config"), dict) or "status" not in meta:
                raise ValueError("no auv_bench metadata")
        except Exception as exc:
            line = f"{path}: unreadable ({_first_line(exc)}); counted missing"
            if problems is None:
                raise InputError(line) from None
            problems.append(line)
            continue
        out.append((frame, meta))
    return out


def check_writable(path: str | Path, what: str) -> None:
    """Refuse (one-line :class:`InputError`) a folder that cannot be created or written.

    ``path`` exists: it and its parent (where a run stages the new folder) must be folders this process may
    write (``os.access``); else its nearest existing ancestor must be one (``mkdir`` creates the rest).
    ``what`` names the option (``option '--out'``); a folder made and removed at once in each confirms it
    (``os.access`` says yes to root on any file system that is not read-only). Checked before a run simulates
    anything, so a read-only results folder (EROFS, EACCES) or one below a file is refused at once, not after
    the simulation.
    """
    p = Path(path)
    if p.exists():
        if not p.is_dir():
            raise InputError(f"{what}: found '{p}', expected a folder (it is a file)")
        check = [p, p.absolute().parent]
    else:
        probe = p.absolute().parent
        while not probe.exists() and probe != probe.parent:
            probe = probe.parent
        if not probe.is_dir():
            raise InputError(f"{what}: found '{p}', expected a folder that can be created ('{probe}' is a file)")
        check = [probe]
    for d in check:
        problem = None if os.access(d, os.W_OK | os.X_OK) else "permission denied"
        if problem is None:  # access() says yes (always, for root): a folder made and removed at once says for sure
            try:
                os.rmdir(tempfile.mkdtemp(prefix=".bench-probe-", dir=d))
            except OSError as exc:
                problem = exc.strerror or type(exc).__name__
        if problem is not None:
            ro = "read-only file system" if _read_only(d) else problem
            raise InputError(f"{what}: found '{p}', expected a folder that can be written ('{d}': {ro})")


def _read_only(path: Path) -> bool:
    try:
        return bool(os.statvfs(path).f_flag & os.ST_RDONLY)
    except OSError:
        return False


def remove_stale_temporaries(out: Path) -> list[Path]:
    """Delete the ``.<name>.<pid>.tmp`` files a killed run left under ``out``; returns them."""
    removed = []
    if Path(out).is_dir():
        for p in Path(out).rglob(".*.tmp"):
            if p.is_file():
                with contextlib.suppress(FileNotFoundError):
                    p.unlink()
                removed.append(p)
    return removed


# ---------------------------------------------------------------------------
# configuration of a folder
# ---------------------------------------------------------------------------
def _jsonable(value: Any) -> Any:
    return json.loads(json.dumps(value, sort_keys=True, default=float))


def run_setup(config: Mapping[str, Any]) -> dict[str, Any]:
    """What every run of one results folder shares, from a run's configuration.

    The suite, the simulation settings with the run length only when it is not
    the case's own (a folder may hold cases of different lengths, not one case
    at two), the plant and its parameters, the controllers' nominal model.
    """
    settings = dict(config.get("settings") or {})
    duration = settings.pop("duration", None)
    case_duration = (config.get("case") or {}).get("duration")
    settings["duration"] = None if duration == case_duration else duration
    suite = config.get("suite") or {}
    setup = {"suite": suite.get("id") if isinstance(suite, Mapping) else None,
             "settings": settings,
             "plant": config.get("plant"),
             "model": (config.get("controller") or {}).get("model")}
    if "plant_model" in config:  # a plant other than the paper's (the harness logs which)
        setup["plant_model"] = config["plant_model"]
    return _jsonable(setup)


#: Keys compared first, in this order, so that a refusal names the most telling difference (the suite, the name
#: of a plant or parameter set) before a coefficient that follows from it; the other keys follow in sorted order.
FIRST_KEYS = ("suite", "id", "name", "plant", "params", "model")


def _key_order(key: Any) -> tuple[int, str]:
    return (FIRST_KEYS.index(key) if key in FIRST_KEYS else len(FIRST_KEYS), str(key))


def first_difference(a: Any, b: Any, prefix: str = "") -> tuple[str, Any, Any] | None:
    """The first ``(path, a value, b value)`` where two JSON-like values differ, or None.

    Keys are compared in the order of :data:`FIRST_KEYS`, then sorted.
    """
    if isinstance(a, Mapping) and isinstance(b, Mapping):
        for k in sorted(set(a) | set(b), key=_key_order):
            d = first_difference(a.get(k), b.get(k), f"{prefix}.{k}" if prefix else str(k))
            if d is not None:
                return d
        return None
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return None
    return None if a == b else (prefix or "(value)", a, b)


def _shown(path: str, value: Any, config: Mapping[str, Any]) -> str:
    """``value`` at ``path`` of a run's setup as a refusal shows it (``config``: that run's configuration)."""
    if value is None and path == "settings.duration":  # run_setup's None: the case's own length
        return f"the case's own ({(config.get('case') or {}).get('duration')!r} s)"
    if value is None and path == "suite":
        return "no suite"
    return repr(value)


def check_coherent(out: Path, stored: Mapping[RunKey, StoredRun], planned: Iterable[Mapping[str, Any]]) -> None:
    """Refuse (one-line :class:`InputError`) ``planned`` run configurations that differ from the folder's runs.

    ``planned``: configurations shaped as a run's ``config`` (``settings``,
    ``controller``, ``case``, ``disturbance``, ``plant``, ``suite``).
    """
    existing = [r for r in stored.values() if r.summary is not None]
    if not existing:
        return
    planned = list(planned)
    hint = f"; use another --out, or --clean to replace (delete) its {counted(len(existing), 'run')}"
    base = existing[0]
    base_setup = run_setup(base.summary["config"])
    for r in existing[1:]:  # the folder itself must be one thing before anything is added to it
        d = first_difference(base_setup, run_setup(r.summary["config"]))
        if d is not None:
            raise InputError(f"results folder {out}: its runs differ among themselves ({d[0]}: "
                             f"{_shown(d[0], d[1], base.summary['config'])} in {'/'.join(base.key)}, "
                             f"{_shown(d[0], d[2], r.summary['config'])} in {'/'.join(r.key)}){hint}")
    by = {"controller": {}, "case": {}, "disturbance": {}}
    for r in existing:
        cfg = r.summary["config"]
        by["controller"].setdefault(r.key[0], _jsonable((cfg.get("controller") or {}).get("gains")))
        by["case"].setdefault(r.key[1], _jsonable(cfg.get("case")))
        by["disturbance"].setdefault(r.key[2], _jsonable(cfg.get("disturbance")))
    n = len(existing)
    for cfg in planned:
        d = first_difference(base_setup, run_setup(cfg))
        if d is not None:
            more = _suite_hint(out, d, planned) if d[0] == "suite" else hint
            raise InputError(f"results folder {out}: this run's {d[0]} is {_shown(d[0], d[2], cfg)}, its {counted(n, 'run')} "
                             f"{'has' if n == 1 else 'have'} {_shown(d[0], d[1], base.summary['config'])}{more}")
        ident = {"controller": (cfg["controller"]["name"], _jsonable(cfg["controller"].get("gains")), "gains"),
                 "case": (cfg["case"]["id"], _jsonable(cfg["case"]), "definition"),
                 "disturbance": (cfg["disturbance"]["id"], _jsonable(cfg["disturbance"]), "definition")}
        for kind, (name, value, what) in ident.items():
            if name in by[kind]:
                d = first_difference(by[kind][name], value)
                if d is not None:
                    raise InputError(f"results folder {out}: {kind} '{name}' has another {what} in this run "
                                     f"({d[0]}: {d[2]!r}, in the folder {d[1]!r}){hint}")


def _suite_hint(out: Path, d: tuple[str, Any, Any], planned: list[Mapping[str, Any]]) -> str:
    """The command that adds cells run without the folder's suite to it (``--suite ID``), not ``--clean``."""
    folder_suite, run_suite = d[1], d[2]
    if folder_suite is None or run_suite is not None:  # a suite's cells into single cells' folder
        return "; use another --out (--clean would replace (delete) the folder's runs)"
    names = {k: list(dict.fromkeys(str(c[k].get("name" if k == "controller" else "id")) for c in planned))
             for k in ("controller", "case", "disturbance")}
    flags = " ".join(f"--{k} {v}" for k, vs in names.items() for v in vs)
    return (f"; add --suite {folder_suite} to run the cells into it (`bench run --suite {folder_suite} {flags} "
            f"--out {out}`; --clean would delete the folder's runs)")


# ---------------------------------------------------------------------------
# the folder during a run: lock, stale files, staging
# ---------------------------------------------------------------------------
_RENAME_EXCHANGE = 2


def _exchange(a: Path, b: Path) -> bool:
    """Swap two paths atomically (Linux ``renameat2``); False where the kernel or libc lacks it."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return False
    AT_FDCWD = -100
    rc = fn(AT_FDCWD, os.fsencode(str(a)), AT_FDCWD, os.fsencode(str(b)), _RENAME_EXCHANGE)
    if rc == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.ENOSYS, errno.EINVAL, errno.ENOTSUP if hasattr(errno, "ENOTSUP") else errno.EINVAL):
        return False
    raise OSError(err, os.strerror(err), str(a))


@dataclass
class ResultsFolder:
    """The results folder ``out`` while a ``bench run`` writes it (see the module docstring).

    ``with ResultsFolder(out, clean) as folder:`` takes the lock, removes stale
    files, and prepares the staging folder (empty with ``clean``, else a
    hard-linked copy of ``out``); :attr:`write_dir` is where the run writes;
    :meth:`commit` puts the new folder in place. Leaving the block releases the
    lock; on an exception (an interrupt among them) the staging folder and any
    folder the run created are removed: ``out`` is as it was.
    """

    out: Path
    clean: bool = False
    stored: dict[RunKey, StoredRun] = field(default_factory=dict)
    removed_temporaries: list[Path] = field(default_factory=list)
    _fd: int | None = None
    _created: list[Path] = field(default_factory=list)
    _staging: Path | None = None
    committed: bool = False  #: the new folder is in place (set by :meth:`commit`)

    @property
    def lock_path(self) -> Path:
        return self.out.parent / f".{self.out.name}.lock"

    @property
    def write_dir(self) -> Path:
        return self._staging if self._staging is not None else self.out

    def _make_parent(self) -> None:
        missing = []
        p = self.out.absolute().parent
        while not p.exists():
            missing.append(p)
            p = p.parent
        for d in reversed(missing):
            d.mkdir(exist_ok=True)
            self._created.append(d)

    def _lock(self) -> None:
        import fcntl

        while True:
            fd = os.open(self.lock_path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                try:
                    holder = os.read(fd, 64).decode(errors="replace").strip() or "?"
                finally:
                    os.close(fd)
                raise FolderBusyError(f"results folder {self.out} is being written by another bench run (pid "
                                      f"{holder}, lock {self.lock_path}); wait for it to finish, or use another "
                                      "--out") from None
            try:  # the file may have been removed by the holder that just released it: lock the one at the path
                same = os.stat(self.lock_path).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if same:
                os.ftruncate(fd, 0)
                os.write(fd, str(os.getpid()).encode())
                self._fd = fd
                return
            os.close(fd)

    def _unlock(self) -> None:
        if self._fd is not None:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(self.lock_path)
            os.close(self._fd)
            self._fd = None

    def _recover(self) -> None:
        """Undo what a killed run left beside the folder: staging folders, a half-done swap."""
        parent = self.out.parent
        olds = sorted(parent.glob(f".{self.out.name}.old-*"))
        if not self.out.exists() and olds:
            os.replace(olds[0], self.out)  # killed between the two renames: the old folder comes back
            olds = olds[1:]
        for p in [*olds, *parent.glob(f".{self.out.name}.new-*")]:
            shutil.rmtree(p, ignore_errors=True)

    def __enter__(self) -> "ResultsFolder":
        self.out = Path(self.out)
        if self.out.exists() and not self.out.is_dir():
            raise InputError(f"option '--out': found '{self.out}', expected a folder (it is a file)")
        self._make_parent()
        try:
            self._lock()
            self._recover()
            self.removed_temporaries = remove_stale_temporaries(self.out)
            self.stored = {} if self.clean else scan(self.out)
            if not self.out.is_symlink():
                staging = self.out.parent / f".{self.out.name}.new-{os.getpid()}"
                self._staging = staging
                if self.clean or not self.out.is_dir():
                    staging.mkdir()
                else:  # the old folder's files as hard links: each write replaces one (atomic), the old is intact
                    shutil.copytree(self.out, staging, symlinks=True, copy_function=_link_or_copy)
        except BaseException:
            self.__exit__(None, None, None, failed=True)
            raise
        return self

    def commit(self) -> None:
        """Put the staged folder in place of the old one (atomically)."""
        if self._staging is None:
            self.committed = True
            return
        staging = self._staging
        if not self.out.exists():
            os.replace(staging, self.out)
            self._staging, self.committed = None, True
            return
        if _exchange(staging, self.out):
            self.committed = True  # the staging path now holds the old folder: removed here or by __exit__
            shutil.rmtree(staging, ignore_errors=True)
            self._staging = None
            return
        self._staging = None
        old = self.out.parent / f".{self.out.name}.old-{os.getpid()}"
        os.replace(self.out, old)
        os.replace(staging, self.out)
        self.committed = True
        shutil.rmtree(old, ignore_errors=True)

    def __exit__(self, exc_type, exc, tb, failed: bool | None = None) -> None:
        failed = exc_type is not None if failed is None else failed
        try:
            if self._staging is not None:
                shutil.rmtree(self._staging, ignore_errors=True)
                self._staging = None
        finally:
            self._unlock()
            if failed:
                for d in reversed(self._created):  # created for this run, and still empty: gone again
                    with contextlib.suppress(OSError):
                        d.rmdir()


def _link_or_copy(src: str, dst: str) -> None:
    """A hard link, or a copy where the file system has none."""
    try:
        os.link(src, dst)
    except OSError:
        shutil.copy2(src, dst)


def previous_manifest_rows(out: Path) -> dict[RunKey, dict[str, Any]]:
    """The manifest's rows by run, or ``{}`` when there is no readable manifest."""
    try:
        m = json.loads((Path(out) / MANIFEST_NAME).read_text(encoding="utf-8"))
        return {(r["controller"], r["case"], r["disturbance"]): r for r in m.get("runs", []) if isinstance(r, dict)}
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return {}
