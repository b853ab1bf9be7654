"""Atomic file writes: a temporary name beside the target, then ``os.replace``.

A run killed while writing leaves at most a ``.<name>.<pid>.tmp`` file, never
a half-written file at the final path (the previous complete one survives).

Worker processes that a Ctrl-C does not reach (:func:`spawn_context`): the
terminal sends SIGINT to every process of the group; ``bench``'s workers start
with it blocked, so only the ``bench`` process handles it (one line, exit 130:
:func:`bench.cli.main`) and stops them, and no worker prints a traceback, not
even while it is still starting.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from pathlib import Path

__all__ = ["atomic_path", "atomic_write_bytes", "atomic_write_text", "spawn_context"]


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path to write; on success it is renamed to ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def atomic_write_text(path: str | Path, text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


def _spawn_classes() -> tuple[type, type]:
    """``QuietSpawnProcess`` (a ``spawn`` process started with SIGINT blocked: the mask survives ``exec``) and its
    context; made on first use (``multiprocessing`` is not imported by every ``bench`` command), found by name
    in a worker through the module's ``__getattr__`` (a spawned process unpickles its class)."""
    if "QuietSpawnProcess" not in globals():
        import multiprocessing.context as mp
        import signal

        class QuietSpawnProcess(mp.SpawnProcess):
            def start(self) -> None:
                old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
                try:
                    super().start()
                finally:
                    signal.pthread_sigmask(signal.SIG_SETMASK, old)

        class QuietSpawnContext(mp.SpawnContext):
            Process = QuietSpawnProcess

        for cls in (QuietSpawnProcess, QuietSpawnContext):
            cls.__qualname__ = cls.__name__
            globals()[cls.__name__] = cls
    return globals()["QuietSpawnProcess"], globals()["QuietSpawnContext"]


def __getattr__(name: str):
    if name in ("QuietSpawnProcess", "QuietSpawnContext"):
        return dict(zip(("QuietSpawnProcess", "QuietSpawnContext"), _spawn_classes()))[name]
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def spawn_context():
    """The ``spawn`` multiprocessing context of ``bench``'s worker pools (``mp_context=spawn_context()``)."""
    return _spawn_classes()[1]()
