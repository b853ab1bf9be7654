"""What a run will hold and compute, estimated before anything runs, and the bounds it must stay within.

``bench run``, ``bench sweep`` and ``bench tune`` (and the Python API) call
:func:`check_budget` on what they are about to do; beyond a bound they stop
with one line naming the estimate and the options that shrink it, before
simulating or writing anything.

Memory (bound :data:`DEFAULT_MAX_MEMORY`, 2 GiB, ``--max-memory GIB``): the
traces the run keeps, ``runs x rows x columns x 8 B`` with ``rows = duration x
log_rate + 2`` (the logged samples and the row at the stopping time) and
``columns`` the 15 base columns plus the law's signals, times
:data:`TRACE_COPIES` (the engine's buffer, then the per-run Parquet tables),
plus, when MCAP and Rerun logs are written, :data:`LOG_ENCODING` times the
largest trace for each of the :data:`LOG_WRITERS` runs encoded at once; plus
the measurement-noise draws (``control steps x 6 x 8 B`` per run) when there
is noise. The factors were measured on this project's 2-core machine (peak
resident memory less that of an idle ``bench run``): a 3,000 s run (a 55 MB
trace) peaks 126 MB above idle without logs and 1.43 GB above with them; the
full matrix at 300 s, 240 MB of traces, 250 and 690 MB. The interpreter and
its imports (about 0.3-0.4 GB) are not counted.

Work (bound :data:`DEFAULT_MAX_STEPS`, 1e10 plant steps, ``--max-steps N``):
``runs x duration / dt`` RK4 steps; the compiled engine advances about 4.6
million a second per core, so the bound is about 35 minutes on one core. It
keeps an absurd step (``--dt 1e-300``) or length (``--duration 1e9``) from
running for ever.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

from bench.errors import InputError
from bench.errors import counted

__all__ = ["DEFAULT_MAX_MEMORY", "DEFAULT_MAX_STEPS", "GIB", "LOG_ENCODING", "LOG_WRITERS", "TRACE_COPIES", "Budget",
           "RunShape", "check_budget", "check_limits", "estimate", "format_bytes"]

GIB = 1024**3
#: bytes: the default bound on the estimated memory of a run (2 GiB)
DEFAULT_MAX_MEMORY = 2 * GIB
#: plant RK4 steps: the default bound on the work of one command
DEFAULT_MAX_STEPS = 1e10
#: copies of each trace held while it is simulated and written (engine buffer, Parquet tables)
TRACE_COPIES = 1.5
#: bytes of working memory per trace byte while a run's MCAP file and the recordings are encoded
LOG_ENCODING = 26.0
#: runs whose logs are encoded at once (the writer's thread pool)
LOG_WRITERS = 4
BASE_COLUMNS = 15  #: t, the 6 states, 4 controls (applied and commanded), x_d, y_d, d_1, d_2


@dataclass(frozen=True)
class RunShape:
    """One run's size: how long, how finely stepped and logged, how many signals, noise or not."""

    duration: float  #: s
    dt: float  #: s
    control_period: float  #: s
    log_rate: float  #: Hz
    signals: int = 0  #: the law's logged signals
    noise: bool = False
    keep_trace: bool = True

    @property
    def rows(self) -> float:
        return math.floor(self.duration * self.log_rate + 1e-9) + 2 if self.keep_trace else 0.0

    @property
    def trace_bytes(self) -> float:
        return self.rows * (BASE_COLUMNS + self.signals) * 8.0

    @property
    def steps(self) -> float:
        return self.duration / self.dt

    @property
    def noise_bytes(self) -> float:
        return (self.duration / self.control_period + 1) * 6 * 8.0 if self.noise else 0.0


@dataclass(frozen=True)
class Budget:
    """The estimate for a set of runs."""

    runs: int
    trace_bytes: float  #: all traces kept
    largest_trace: float
    memory: float  #: the estimated peak (bytes) the bound applies to
    steps: float  #: plant steps in all
    rows: float  #: rows of the largest trace
    columns: int  #: columns of the largest trace


def estimate(shapes: Iterable[RunShape], recordings: bool = False, kept_bytes: float = 0.0,
             concurrent: int | None = None) -> Budget:
    """The :class:`Budget` of ``shapes`` (see the module docstring).

    ``kept_bytes``: traces already on disk read back for the results folder's
    metrics, recordings and report; ``concurrent``: runs simulated at once
    (default all: ``bench run`` keeps every run until it is written).
    """
    shapes = list(shapes)
    total = sum(s.trace_bytes for s in shapes) + kept_bytes
    largest = max((s.trace_bytes for s in shapes), default=0.0)
    noise = sum(s.noise_bytes for s in shapes)
    if concurrent is not None and shapes:
        share = min(1.0, concurrent / len(shapes))
        total, noise = total * share, noise * share
    memory = TRACE_COPIES * total + noise
    if recordings:
        memory += LOG_ENCODING * largest * min(LOG_WRITERS, len(shapes))
    big = max(shapes, key=lambda s: s.trace_bytes, default=None)
    return Budget(len(shapes), total, largest, memory, sum(s.steps for s in shapes),
                  big.rows if big else 0.0, (BASE_COLUMNS + big.signals) if big else 0)


def format_bytes(n: float) -> str:
    for unit, size in (("TiB", 1024**4), ("GiB", GIB), ("MiB", 1024**2), ("KiB", 1024)):
        if n >= size:
            return f"{n / size:.3g} {unit}"
    return f"{n:.0f} B"


def check_limits(max_memory: float | None, max_steps: float | None) -> tuple[float, float]:
    """The bounds as numbers (defaults for None); a bad value is a one-line :class:`InputError`."""
    out = []
    for name, value, default, unit in (("--max-memory", max_memory, DEFAULT_MAX_MEMORY / GIB, "GiB"),
                                       ("--max-steps", max_steps, DEFAULT_MAX_STEPS, "steps")):
        v = default if value is None else value
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
            raise InputError(f"option '{name}': found {value!r}, expected a positive number ({unit})")
        out.append(float(v))
    return out[0] * GIB, out[1]


def check_budget(budget: Budget, max_memory: float | None = None, max_steps: float | None = None, *,
                 what: str = "this run", shrink: str = "--log-rate, --no-recordings or shorter runs (--duration)",
                 shrink_steps: str = "a larger --dt or shorter runs (--duration)") -> None:
    """Raise a one-line :class:`InputError` when ``budget`` exceeds a bound (``max_memory`` in GiB)."""
    mem_bound, step_bound = check_limits(max_memory, max_steps)
    if budget.memory > mem_bound:
        raise InputError(
            f"{what} would hold about {format_bytes(budget.memory)} ({counted(budget.runs, 'run')}, "
            f"{format_bytes(budget.trace_bytes)} of traces, the largest {budget.rows:.4g} rows x {budget.columns} "
            f"columns), over the {format_bytes(mem_bound)} bound (--max-memory GIB); shrink it with {shrink}")
    if budget.steps > step_bound:
        raise InputError(
            f"{what} would take {budget.steps:.3g} plant steps ({counted(budget.runs, 'run')}; about "
            f"{budget.steps / 4.6e6 / 60:.3g} core-minutes), over the {step_bound:.3g} bound (--max-steps N); "
            f"shrink it with {shrink_steps}")
