"""``bench perf``'s measuring kit: the units (30 s runs, run-steps), a figure row, wall/CPU/load meters, subprocesses.

Shared by the sections of :mod:`bench.studies.perf` (:mod:`~bench.studies.perf_baseline`,
:mod:`~bench.studies.perf_engine`, :mod:`~bench.studies.perf_matrix`, :mod:`~bench.studies.perf_peers`) and its
page (:mod:`~bench.studies.perf_page`).
"""

from __future__ import annotations

import contextlib
import cProfile
import io
import math
import os
import platform
import pstats
import resource
import subprocess
import sys
import tempfile
import time
import tracemalloc
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

__all__ = ["CELLS", "DURATION", "Meter", "Row", "STEPS_PER_RUN", "TARGETS", "run_subprocess"]

DURATION = 30.0  # s
STEPS_PER_RUN = 30_000  # 30 s at 1 ms
CELLS = [(c, d) for c in ("line", "offset-line", "circle") for d in ("none", "constant", "sinusoidal", "pulse")]
TARGETS = {
    "engine_b1000_1core": 3.0e6,  # run-steps/s
    "matrix_simulation": 1.0,  # s
    "run_all_no_logs": 2.0,  # s, whole process
    "run_all_full": 10.0,  # s
    "sweep_10k": 60.0,  # s on 2 cores
    "sweep_memory": 2.0 * 2**30,  # bytes
    "speedup_vs_solve_ivp": 50.0,
    "dask_scaling": 1.7,
}


@dataclass
class Row:
    label: str
    wall: float  #: s (for a 30 s run, or scaled to it: see note)
    runs: int
    memory: float | None = None  #: bytes
    note: str = ""
    cpu: float | None = None  #: s of CPU used by the measured code (its threads and processes)
    others: float | None = None  #: cores kept busy by other processes meanwhile
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def steps_per_s(self) -> float:
        return self.runs * STEPS_PER_RUN / self.wall if self.wall > 0 else math.nan

    @property
    def ms_per_run(self) -> float:
        return 1e3 * self.wall / self.runs if self.runs else math.nan


def _mb(b: float | None) -> str:
    return "-" if b is None or not math.isfinite(b) else f"{b / 2**20:,.0f} MB"


def _fmt(x: float | None, unit: str = "") -> str:
    if x is None or not math.isfinite(x):
        return "-"
    s = f"{x:,.0f}" if abs(x) >= 100 else f"{x:.1f}" if abs(x) >= 10 else f"{x:.3g}"
    return s + (f" {unit}" if unit else "")


def _load() -> str:
    try:
        return "/".join(f"{v:.2f}" for v in os.getloadavg())
    except OSError:  # pragma: no cover
        return "?"


def _cpu_name() -> str:
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    return platform.processor() or "?"


# ---------------------------------------------------------------------------
# measuring
# ---------------------------------------------------------------------------
class Meter:
    """Wall time; CPU time of this process and its descendants; other processes' load (cores)."""

    def __enter__(self):
        self.t0 = time.perf_counter()
        self.c0, self.b0 = self._own(), self._busy()
        return self

    @staticmethod
    def _own() -> float:
        import psutil

        me, ch = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
        total = me.ru_utime + me.ru_stime + ch.ru_utime + ch.ru_stime
        for p in psutil.Process().children(recursive=True):  # live descendants (not yet reaped)
            with contextlib.suppress(psutil.Error):
                t = p.cpu_times()
                total += t.user + t.system
        return total

    @staticmethod
    def _busy() -> float:
        import psutil

        t = psutil.cpu_times()
        return sum(t) - t.idle - getattr(t, "iowait", 0.0)

    def __exit__(self, *exc):
        self.wall = time.perf_counter() - self.t0
        self.cpu = self._own() - self.c0
        self.others = max(0.0, (self._busy() - self.b0 - self.cpu) / self.wall) if self.wall > 0 else math.nan
        return False


def _tree_rss(proc) -> int:
    import psutil

    total = 0
    with contextlib.suppress(psutil.Error):
        for p in [proc] + proc.children(recursive=True):
            with contextlib.suppress(psutil.Error):
                total += p.memory_info().rss
    return total


def run_subprocess(cmd: list[str], env: dict[str, str] | None = None) -> dict[str, Any]:
    """Run ``cmd``: Meter, peak RSS of its process tree (sampled every 20 ms), exit code, output."""
    import psutil

    with tempfile.TemporaryFile("w+") as out, tempfile.TemporaryFile("w+") as err, Meter() as m:
        proc = psutil.Popen(cmd, stdout=out, stderr=err, env=env)
        peak = 0
        while proc.poll() is None:
            peak = max(peak, _tree_rss(proc))
            time.sleep(0.02)
        out.seek(0)
        err.seek(0)
        stdout, stderr = out.read(), err.read()
    return {"meter": m, "wall": m.wall, "peak_rss": peak, "rc": proc.returncode, "stdout": stdout, "stderr": stderr}


@contextlib.contextmanager
def bytecode_cache(folder: Path):
    """The measured subprocesses keep Python's bytecode cache, as an installed package does, also where the
    environment forbids it (``PYTHONDONTWRITEBYTECODE``: then every process compiles the project's modules
    from source again, 0.1-0.3 s of each whole process): inside, they write and read it under ``folder``
    (``PYTHONPYCACHEPREFIX``); yields whether that was needed. The environment is restored on the way out."""
    if not os.environ.get("PYTHONDONTWRITEBYTECODE"):
        yield False
        return
    saved = {k: os.environ.get(k) for k in ("PYTHONDONTWRITEBYTECODE", "PYTHONPYCACHEPREFIX")}
    os.environ.pop("PYTHONDONTWRITEBYTECODE")
    os.environ["PYTHONPYCACHEPREFIX"] = str(folder)
    try:
        yield True
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _best(fn, repeat: int):
    """The best of ``repeat`` calls of ``fn()`` by wall time: its Meter, peak traced memory, value.

    tracemalloc slows Python-level allocation (the harness's result assembly), so the peak
    memory is taken on the first call and, when ``repeat > 1``, the time on the others.
    """
    tracemalloc.start()
    with Meter() as m:
        value = fn()
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    best = (m, peak, value)
    for k in range(repeat - 1):
        with Meter() as m:
            value = fn()
        if k == 0 or m.wall < best[0].wall:
            best = (m, peak, value)
    return best


def _bench_cmd(*args: str) -> list[str]:
    return [sys.executable, "-m", "bench.cli", *args]


def _trim_profile(text: str) -> str:
    lines = [ln.rstrip() for ln in text.splitlines() if ln.strip()]
    head = [ln for ln in lines if "function calls" in ln][:1]
    start = next((i for i, ln in enumerate(lines) if ln.lstrip().startswith("ncalls")), len(lines))
    return "\n".join(_relative_paths(ln) for ln in head + lines[start:])


def _relative_paths(line: str) -> str:
    """``line`` with the repository's, the environment's and Python's own folders taken out (no absolute path
    goes into a committed report)."""
    root = str(Path(__file__).resolve().parents[2]) + "/"
    for prefix in (root, sys.prefix + "/", sys.base_prefix + "/"):
        line = line.replace(prefix, "")
    return line


def _profile_subprocess(cmd_args: list[str], n: int = 18) -> str:
    """cProfile of a ``bench`` command in a subprocess: the top entries by cumulative time."""
    with tempfile.TemporaryDirectory() as tmp:
        prof = os.path.join(tmp, "p.prof")
        code = ("import sys, cProfile; from bench.cli import main; "
                f"cProfile.run('main(sys.argv[1:])', {prof!r})")
        subprocess.run([sys.executable, "-c", code, *cmd_args], capture_output=True, check=False)
        if not os.path.exists(prof):
            return "(profile failed)"
        s = io.StringIO()
        pstats.Stats(prof, stream=s).sort_stats("cumulative").print_stats(n)
        return _trim_profile(s.getvalue())


def _profile_call(fn, n: int = 14, sort: str = "cumulative") -> str:
    pr = cProfile.Profile()
    pr.enable()
    fn()
    pr.disable()
    s = io.StringIO()
    pstats.Stats(pr, stream=s).sort_stats(sort).print_stats(n)
    return _trim_profile(s.getvalue())
