"""The batch a stepping loop takes and gives back, and what its columns mean.

:mod:`bench.sim.engine` (where time advances) runs a :class:`BatchInput` (one
column per run: reference, disturbance, plant and actuator coefficients, noise,
current, navigation draws) into a :class:`BatchOutput` (status codes, traces,
control statistics, online metric accumulators). Here: those two dataclasses,
the status codes (:data:`CODES`), the trace's base columns
(:data:`BASE_COLUMNS`), the control statistics (:data:`STATS_FIELDS`) and metric
accumulators (:data:`ACC_FIELDS`) every loop fills in the same order,
:func:`online_metrics` (the accumulators turned into the columns of
:func:`bench.analysis.metrics.run_metrics`) and the rule for the surge speed an
allocation divides by (:func:`allocation_surge`). Re-exported by
:mod:`bench.sim.engine`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from bench.analysis.metrics import SUCCESS_TUBE, control_metrics, finish_metrics
from bench.sim.navigation import NAV_COLUMNS, NavBatch
from bench.plants.base import STATE_NAMES, Plant
from bench.plants.remus import REMUS_3DOF

__all__ = ["ACC_FIELDS", "BASE_COLUMNS", "BatchInput", "BatchOutput", "CODES", "N_ACC", "N_BASE_COLUMNS", "N_STATS",
           "STATS_FIELDS", "SURGE_SIGNAL", "allocation_surge", "online_metrics", "surge_signal_index"]

#: Status codes of :class:`BatchOutput` (``diverged`` has two messages). ``stalled``, ``reversed``: the plant's
#: flight envelope (:attr:`bench.plants.base.Plant.envelope`, issue 21): checked only on a plant that declares one.
CODES = {0: "ok", 1: "singular", 2: "diverged", 3: "diverged", 4: "error", 5: "stalled", 6: "reversed"}
CODE_OK, CODE_SINGULAR, CODE_NONFINITE, CODE_BOUND, CODE_ERROR, CODE_STALLED, CODE_REVERSED = 0, 1, 2, 3, 4, 5, 6

#: Control-grid statistics of the command, in the order of ``BatchOutput.stats`` columns:
#: the eight sums of :mod:`bench.sim.harness`, ``sat_n_u, sat_n_r`` (control steps with
#: ``|tau_*_cmd| > tau_*_max``) and ``control_steps`` (``K``, the steps that advanced the run).
STATS_FIELDS = ("tv_tau_u", "tv_tau_r", "peak_tau_u", "peak_tau_r", "effort_u", "effort_r", "impulse_u", "impulse_r",
                "sat_n_u", "sat_n_r", "control_steps")
N_STATS = len(STATS_FIELDS)

#: Online metric accumulators, in the order of ``BatchOutput.acc`` columns.
ACC_FIELDS = ("n_finite", "prev_t", "prev_e", "iae", "ise", "itae", "max_e", "settle_t", "pending",
              "ss_n", "ss_sum_e2", "ss_max_e", "ss_max_r", "last_t",
              # path-frame errors (issue 13): sums of squares and max |.| of e_n (ct), e_s (at), whole run and
              # steady state, and the steady state's sum of 1 - cos(psi - gamma_p)
              "ct_s2", "ct_max", "at_s2", "at_max", "ss_ct_s2", "ss_ct_max", "ss_at_s2", "ss_at_max", "ss_head")
N_ACC = len(ACC_FIELDS)
#: The trace columns every run has, before the controller's signals (``tau_u, tau_r``
#: applied, ``tau_u_cmd, tau_r_cmd`` commanded); :data:`bench.sim.harness.TRACE_COLUMNS`.
BASE_COLUMNS = ("t", *STATE_NAMES, "tau_u", "tau_r", "tau_u_cmd", "tau_r_cmd", "x_d", "y_d", "d_1", "d_2")
N_BASE_COLUMNS = len(BASE_COLUMNS)
_COL = {name: j for j, name in enumerate(BASE_COLUMNS)}


@dataclass
class BatchInput:
    """A prepared batch: one column per run (see :func:`bench.sim.harness.simulate_batch`)."""

    R: np.ndarray  #: (n_ref, B) reference coefficients (:func:`bench.scenarios.references.reference_kernel`)
    D: np.ndarray  #: (16, B) disturbance coefficients
    P: np.ndarray  #: (n_p, B) plant coefficients, the ``coefficients()`` of the plant's parameters
    X0: np.ndarray  #: (6, B) initial states
    Z0: np.ndarray  #: (n_states, B) initial integrator states
    n_ctrl: int  #: control steps per run (duration / T_c)
    Tc: float  #: control period (s)
    dt: float  #: plant step (s)
    m: int  #: plant steps per control period
    log_every: int  #: control periods per logged row
    error_bound: float  #: position error beyond which a run is diverged (m)
    duration: float  #: run length (s)
    n_signals: int  #: the controller's signals (trace columns after the base and the plant's ones)
    keep_trace: bool = True
    metrics: tuple[float, float] | None = None  #: (band (m), ss_window (s)) to accumulate metrics online
    AC: np.ndarray | None = None  #: (6, B) actuator coefficients (:meth:`Actuators.coefficients`); None: ideal
    N: np.ndarray | None = None  #: (B, n_ctrl + 1, 6) measurement noise per control sample; None: none
    C: np.ndarray | None = None  #: (B, n_ctrl + 2, 2) earth-frame current (m/s) at the control samples; None: none
    hold: int = 1  #: control periods per sample of the law (its ``sample_period / T_c``)
    plant: Plant = REMUS_3DOF  #: the plant's kernels (:mod:`bench.plants.base`)
    #: The law measures the velocity through the water (``information.velocity == "water"``): its measured
    #: ``u, v`` are :func:`bench.sim.noise.water_velocity` of the true state and ``C`` at the sample, before noise.
    water: bool = False
    #: The navigation layer's draws (:mod:`bench.sim.navigation`); None: the law sees the true state plus ``N``.
    nav: NavBatch | None = None

    @property
    def B(self) -> int:
        return self.X0.shape[1]

    @property
    def n_log(self) -> int:
        return self.n_ctrl // self.log_every + 1

    @property
    def n_extra(self) -> int:
        """The plant's trace columns after the base ones (:attr:`bench.plants.base.Plant.extra_columns`)."""
        return len(self.plant.extra_columns)

    @property
    def n_columns(self) -> int:
        return N_BASE_COLUMNS + self.n_extra + (len(NAV_COLUMNS) if self.nav is not None else 0) + self.n_signals


@dataclass
class BatchOutput:
    """Raw per-element results of a loop; :mod:`bench.sim.harness` turns them into RunResults."""

    code: np.ndarray  #: (B,) int, see :data:`CODES`
    t_end: np.ndarray  #: (B,) time the run stopped (s)
    err_stop: np.ndarray  #: (B,) position error at the stopping step (m)
    n_rows: np.ndarray  #: (B,) logged rows
    trace: np.ndarray | None  #: (B, n_columns, n_log) logged rows, or None
    last: np.ndarray  #: (B, n_columns) the row of the last control step evaluated
    stats: np.ndarray  #: (B, N_STATS) control-grid statistics
    acc: np.ndarray | None  #: (B, N_ACC) metric accumulators, or None
    error_message: list[str] | None = None  #: per element, for code 4
    engine: str = "numpy"
    #: (B, 2) the law's wall time per evaluated sample (s): median and max (numpy loop; NaN in the compiled one)
    compute_time: np.ndarray | None = None


def _allocate(inp: BatchInput) -> BatchOutput:
    B, nc = inp.B, inp.n_columns
    acc = None
    if inp.metrics is not None:
        acc = np.zeros((B, N_ACC))
        acc[:, ACC_FIELDS.index("max_e")] = -np.inf
        acc[:, ACC_FIELDS.index("settle_t")] = np.nan
        acc[:, ACC_FIELDS.index("pending")] = 1.0
        acc[:, ACC_FIELDS.index("ss_max_e")] = -np.inf
        acc[:, ACC_FIELDS.index("ss_max_r")] = -np.inf
        for name in ("ct_max", "at_max", "ss_ct_max", "ss_at_max"):
            acc[:, ACC_FIELDS.index(name)] = -np.inf
    return BatchOutput(
        code=np.zeros(B, dtype=np.int64),
        t_end=np.full(B, float(inp.duration)),
        err_stop=np.zeros(B),
        n_rows=np.zeros(B, dtype=np.int64),
        trace=np.empty((B, nc, inp.n_log)) if inp.keep_trace else None,  # rows past n_rows unused
        last=np.full((B, nc), np.nan),
        stats=np.zeros((B, N_STATS)),
        acc=acc,
        compute_time=np.full((B, 2), np.nan),
    )


def online_metrics(acc: np.ndarray, status: str, duration: float, control_stats: dict[str, float],
                   tube: float = SUCCESS_TUBE) -> dict[str, Any]:
    """The columns of :func:`bench.analysis.metrics.run_metrics` from one element's accumulators ``acc`` (N_ACC,).

    Equal to ``run_metrics(trace, ...)`` on the trace the same run logs, up to
    the order of summation (pairwise there, sequential here).
    """
    a = dict(zip(ACC_FIELDS, (float(v) for v in acc)))
    nan = math.nan
    t_end = a["last_t"]
    full = status == "ok" and t_end >= duration - 1e-9
    ss = full and a["ss_n"] > 0
    out = {
        "iae": a["iae"],
        "ise": a["ise"],
        "itae": a["itae"],
        "rms_error": math.sqrt(a["ise"] / t_end) if t_end > 0 else nan,
        "max_error": a["max_e"] if a["n_finite"] > 0 else nan,
        "settling_time": (nan if a["pending"] else a["settle_t"]) if full else nan,
        "ss_rms_error": math.sqrt(a["ss_sum_e2"] / a["ss_n"]) if ss else nan,
        "ss_max_error": a["ss_max_e"] if ss else nan,
        "ss_max_abs_r": a["ss_max_r"] if ss else nan,
    }
    out |= control_metrics(control_stats)
    n = a["n_finite"]
    out["ct_rms_error"] = math.sqrt(a["ct_s2"] / n) if n > 0 else nan
    out["ct_max_error"] = a["ct_max"] if n > 0 else nan
    out["at_rms_error"] = math.sqrt(a["at_s2"] / n) if n > 0 else nan
    out["at_max_error"] = a["at_max"] if n > 0 else nan
    out["ss_ct_rms_error"] = math.sqrt(a["ss_ct_s2"] / a["ss_n"]) if ss else nan
    out["ss_ct_max_error"] = a["ss_ct_max"] if ss else nan
    out["ss_at_rms_error"] = math.sqrt(a["ss_at_s2"] / a["ss_n"]) if ss else nan
    out["ss_at_max_error"] = a["ss_at_max"] if ss else nan
    out["ss_heading_misalignment"] = a["ss_head"] / a["ss_n"] if ss else nan
    return finish_metrics(out, control_stats, t_end, tube, full)


# ---------------------------------------------------------------------------
# the surge speed an allocation divides by (both loops)
# ---------------------------------------------------------------------------
#: The signal a law may publish as its own estimate of its surge speed through the water (m/s): the
#: allocation divides by it instead of the measured ``u`` (:func:`allocation_surge`).
SURGE_SIGNAL = "u_water"


def surge_signal_index(controller) -> int | None:
    """Index of :data:`SURGE_SIGNAL` in the law's ``signal_names``, or None when it publishes none."""
    names = tuple(controller.signal_names)
    return names.index(SURGE_SIGNAL) if SURGE_SIGNAL in names else None


def allocation_surge(controller, co, seen: np.ndarray) -> np.ndarray:
    """The surge speed (B,) the allocation divides by (m/s): the law's ``u_water`` signal when it publishes one,
    else the ``u`` it measures (over ground, or through the water for a law that declares ``velocity="water"``)."""
    if SURGE_SIGNAL in tuple(controller.signal_names):
        return np.broadcast_to(np.asarray(co.signals[SURGE_SIGNAL], dtype=float), seen[3].shape)
    return seen[3]
