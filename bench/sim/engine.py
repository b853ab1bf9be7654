"""The stepping loops: the only code where time advances.

:mod:`bench.sim.harness` prepares a batch (coefficient arrays, one column per run)
and hands it to one of two loops here, which implement one semantics, on any
plant of :mod:`bench.plants.base` (its kernel, allocation and force map):

* each control period ``T_c`` (``k = 0 .. n_ctrl``, ``t = k T_c``) the reference
  is sampled. At a *sample* of the law (every ``hold`` control periods, ``hold
  = sample_period / T_c``, 1 unless the law declares a period of its own) the
  controller is evaluated on the *measured* state (the true state plus the noise
  row ``N[i, k]`` of :mod:`bench.sim.noise`, when the batch has noise); it
  returns the *command* ``c = (tau_u, tau_r)``, which the plant's allocation
  turns into its inputs ``alloc = allocate(c, u_measured)`` (the command itself
  for a direct plant; ``u_measured`` the surge the law measures, through the
  water for a law that declares ``velocity = "water"`` (:attr:`BatchInput.water`:
  its measured ``u, v`` are then :func:`bench.sim.noise.water_velocity` of the
  true state and the current at the sample, before the noise), or the law's
  ``u_water`` signal when it publishes one, :func:`allocation_surge`); both are
  held until the next sample. The actuator
  (:mod:`bench.sim.actuators`, state ``a``, zero at ``t = 0``) gives ``a1 =
  actuators_step(a, alloc, dt)``, the inputs *applied* over the first plant step.
  The end-of-run rules are checked on the true state, the command and its
  allocation (``singular`` first, then ``diverged``: non-finite state, command
  or allocation, or position error beyond ``error_bound``); the row (true
  state; ``tau_u, tau_r`` = the force and moment the applied ``a1`` exert,
  ``forces(a1)``, which is ``a1`` itself on a direct plant; the command as
  ``tau_*_cmd``; for a plant with allocation also ``alloc``, ``a1`` and the
  side force ``tau_v``) is logged every ``log_every`` control steps and at the
  stopping step; a stopped run is frozen;
* otherwise the control-grid statistics of the command are accumulated over
  ``[t, t + T_c)`` (saturation counted on ``alloc``, in the plant's input
  units), the plant's inputs are held (zero-order hold) over ``m = T_c / dt``
  classical RK4 steps of the plant (substep ``j`` starts at ``t + j dt``): substep
  0 applies ``a1``, each later one first advances the actuator, ``a =
  actuators_step(a, alloc, dt)``, and holds ``a`` over its RK4 step; ``a`` carries
  over to the next period. The earth-frame current (``BatchInput.C``, given at
  the control samples) is linear over the period; the plant's kernel gets it
  and its derivative at each RK4 stage. At a sample the controller's
  integrators advance by ``hold T_c z_dot`` (forward Euler on the law's grid).

Issue 21 (docs/ocean.md), all off unless a batch asks for them: on a plant that declares a flight
envelope (:attr:`bench.plants.base.Plant.envelope`) each control sample checks the surge through the water
after ``singular`` and ``diverged`` (``reversed`` below zero, ``stalled`` below ``u_min`` for more than
``t_stall``); a plant with a ``power`` map logs the column ``power`` after ``tau_v``; a batch with
navigation (:attr:`BatchInput.nav`, :mod:`bench.sim.navigation`) advances the dead reckoning and the
filter every control period, gives the law the estimate in the slots of ``x, y`` and the run's biases on
``psi, r``, and logs ``x_nav, y_nav, psi_nav, nav_error`` after the plant's columns (a compute-only law
then runs in the numpy loop).

With ideal actuators, no noise and no current (the paper's setting;
``BatchInput.AC``, ``N`` and ``C`` are None) neither the actuator nor the
measurement is computed and the current is zero: the applied control is the
command and the controller sees the true state; the paper's traces are those of
before plug-in plants, currents and sampled laws existed, bit for bit (all 48
compared when they were added; the plant kernel then is its still-water form).

Why two loops, and a third way of running the compiled one
----------------------------------------------------------
:func:`run_numpy` is the reference implementation and the fallback: it runs
*any* controller, including one that only defines ``compute()`` (no elementwise
kernel), by advancing the whole batch in lockstep with numpy array operations.
Its cost is dominated by numpy's per-call overhead (~60 array operations per
RK4 step), so it is slow for small batches (a 30 s run alone takes ~10 s).

:func:`run_numba` compiles, with numba, the same loop for controllers that
define an elementwise ``kernel``: the plant's kernel (:mod:`bench.plants.base`), the
reference, the disturbance and the controller's kernel are compiled as scalar
functions and inlined into one loop, and each batch element runs its whole
time loop with its state in registers (``prange`` over elements). A lockstep
compiled loop (time outside, ``prange`` over the batch inside, state in arrays)
was measured when this was designed, on this project's 2-core machine: at
B = 1000 on one thread it was slightly slower (3.7 against 4.1 M run-steps/s),
at B = 1 four times slower on one thread (1.0 against 3.9 M) and a thousand
times slower on two (a thread synchronisation per step). Results equal the
numpy loop's to rounding (``tests/test_engine.py``); elements are independent,
so a batch equals each element alone.

:func:`run_hybrid` runs a ``compute()`` law (one that cannot be compiled, such
as the NMPC, which calls a solver) in the compiled loop: the law is called in
Python, on the whole batch, at each of its samples, and between two samples
the compiled loop advances every element over the ``hold`` control periods
with the law's output held, resuming from the state the last segment left
(the template's ``k_begin, k_end, external, S, O`` arguments). Same semantics
as :func:`run_numpy` (tested equal, and equal to :func:`run_numba` for a law
that has both), at the compiled plant's speed: the paper suite's NMPC batch
spends its time in the solver instead of in numpy's per-step overhead.

The compiled loop is generated from the template :mod:`bench.sim.loop_template`
(a file of valid Python, :data:`TEMPLATE_PATH`) for the controller's
numbers of integrator states, signals and kernel arguments (numba cannot
unpack an array into a variable number of arguments), written to a cache
folder (``$AUV_BENCH_CACHE``, else ``$XDG_CACHE_HOME/auv-bench``, else
``~/.cache/auv-bench``) under a name that hashes every source file the
compiled code depends on, and compiled with ``cache=True``: the compile time is
paid once per machine and source version.

Both loops can, instead of (or besides) keeping the trace, accumulate the
trace-based metrics of :func:`bench.analysis.metrics.run_metrics` online
(:func:`online_metrics`), so a sweep's memory does not grow with the number of
logged samples.
"""

from __future__ import annotations

import hashlib
import inspect
import math
import os
import re
import sys
import threading
import time
import types
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from bench.analysis.metrics import SUCCESS_TUBE, control_metrics, finish_metrics
from bench.scenarios.disturbances import channel_kernel, disturbance_kernel
from bench.scenarios.operation import IDEAL
from bench.scenarios.references import reference_kernel
from bench.sim.actuators import actuator_step, actuators_step
from bench.sim.navigation import NAV_COLUMNS, NavBatch, dead_reckon, fix_update
from bench.sim.noise import measure, water_velocity
from bench.plants.base import STATE_NAMES, Plant
from bench.plants.remus import REMUS_3DOF

__all__ = [
    "ACC_FIELDS",
    "BASE_COLUMNS",
    "BatchInput",
    "BatchOutput",
    "CODES",
    "KernelRuntimeError",
    "N_STATS",
    "STATS_FIELDS",
    "cache_dir",
    "compiled_loop",
    "jit_function",
    "numba_available",
    "online_metrics",
    "rk4_step",
    "compiled_external_loop",
    "run_hybrid",
    "run_numba",
    "run_numpy",
]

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
# the numpy loop (any controller; lockstep over the batch)
# ---------------------------------------------------------------------------
def rk4_step(x, t, dt, tau, P, D, kernel=None, current=None, still_water=None):
    """One classical RK4 step of the plant for a batch; ``tau`` (the applied inputs) held over the step.

    ``x`` (6, B), ``tau`` (2, B) the plant's inputs ``(a_1, a_2)``, ``P`` plant
    coefficients (n_p, B), ``D`` disturbance coefficients (16, B). ``kernel``:
    the plant's elementwise kernel (:mod:`bench.plants.base`; default the paper's,
    :func:`bench.plants.remus.remus_kernel`). ``current``: ``(c0, cd, t0)``, the
    earth-frame current ``c0 + cd (t - t0)`` (m/s, arrays (2, B)) over the step,
    or None (no current). ``still_water``: the plant's kernel without the current's
    arguments, used when there is none (default the paper's, with the default
    kernel). Returns a new array.
    """
    if kernel is None:
        kernel, still_water = REMUS_3DOF.kernel, REMUS_3DOF.still_water
    zero = np.zeros(np.shape(x)[1:])

    def f(tt, xx):
        d_1, d_2 = disturbance_kernel(tt, D)
        if current is None and still_water is not None:
            return np.array(still_water(xx[2], xx[3], xx[4], xx[5], tau[0], tau[1], d_1, d_2, *P))
        if current is None:
            c_x = c_y = cd_x = cd_y = zero
        else:
            c0, cd, t0 = current
            c_x, c_y = c0[0] + cd[0] * (tt - t0), c0[1] + cd[1] * (tt - t0)
            cd_x, cd_y = cd[0], cd[1]
        return np.array(kernel(xx[2], xx[3], xx[4], xx[5], tau[0], tau[1], d_1, d_2, c_x, c_y, cd_x, cd_y, *P))

    k1 = f(t, x)
    k2 = f(t + 0.5 * dt, x + (0.5 * dt) * k1)
    k3 = f(t + 0.5 * dt, x + (0.5 * dt) * k2)
    k4 = f(t + dt, x + dt * k3)
    return x + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def _acc_update(acc: np.ndarray, idx: np.ndarray, t: float, e: np.ndarray, r: np.ndarray,
                band: float, ss_start: float, e_s: np.ndarray, e_n: np.ndarray, head: np.ndarray) -> None:
    """Online metric accumulators of elements ``idx`` for a logged sample at ``t`` (numpy loop).

    ``e_s, e_n`` the path-frame errors (m), ``head = 1 - cos(psi - gamma_p)``.
    """
    F = {name: j for j, name in enumerate(ACC_FIELDS)}
    a = acc[idx]
    fin = np.isfinite(e)
    has_prev = fin & (a[:, F["n_finite"]] > 0)
    pt, pe = a[:, F["prev_t"]], a[:, F["prev_e"]]
    h = t - pt
    a[:, F["iae"]] += np.where(has_prev, 0.5 * (e + pe) * h, 0.0)
    a[:, F["ise"]] += np.where(has_prev, 0.5 * (e * e + pe * pe) * h, 0.0)
    a[:, F["itae"]] += np.where(has_prev, 0.5 * (t * e + pt * pe) * h, 0.0)
    a[:, F["prev_t"]] = np.where(fin, t, pt)
    a[:, F["prev_e"]] = np.where(fin, e, pe)
    a[:, F["n_finite"]] += fin
    a[:, F["max_e"]] = np.where(fin, np.fmax(a[:, F["max_e"]], e), a[:, F["max_e"]])
    ss = fin & (t >= ss_start)
    a[:, F["ss_n"]] += ss
    a[:, F["ss_sum_e2"]] += np.where(ss, e * e, 0.0)
    a[:, F["ss_max_e"]] = np.where(ss, np.fmax(a[:, F["ss_max_e"]], e), a[:, F["ss_max_e"]])
    a[:, F["ss_max_r"]] = np.where(ss, np.fmax(a[:, F["ss_max_r"]], np.abs(r)), a[:, F["ss_max_r"]])
    for pre, v in (("ct", e_n), ("at", e_s)):
        a[:, F[f"{pre}_s2"]] += np.where(fin, v * v, 0.0)
        a[:, F[f"{pre}_max"]] = np.where(fin, np.fmax(a[:, F[f"{pre}_max"]], np.abs(v)), a[:, F[f"{pre}_max"]])
        a[:, F[f"ss_{pre}_s2"]] += np.where(ss, v * v, 0.0)
        a[:, F[f"ss_{pre}_max"]] = np.where(ss, np.fmax(a[:, F[f"ss_{pre}_max"]], np.abs(v)),
                                            a[:, F[f"ss_{pre}_max"]])
    a[:, F["ss_head"]] += np.where(ss, head, 0.0)
    outside = ~(np.abs(e) <= band)
    pending = a[:, F["pending"]] > 0
    a[:, F["settle_t"]] = np.where(outside, np.nan, np.where(pending, t, a[:, F["settle_t"]]))
    a[:, F["pending"]] = outside
    a[:, F["last_t"]] = t
    acc[idx] = a


def _allocated(plant: Plant, tau: np.ndarray, u: np.ndarray, P: np.ndarray) -> np.ndarray:
    """The plant's inputs that realise the command ``tau`` (2, B) at surge speed ``u`` (B,)."""
    if plant.allocate is None:
        return tau
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        return np.array(np.broadcast_arrays(*plant.allocate(tau[0], tau[1], u, *P)))


def _measured(inp: BatchInput, x: np.ndarray, k: int) -> np.ndarray:
    """What the law sees at control sample ``k`` (6, B): the true state ``x``, the velocity through the water in
    the slots of ``u, v`` for a law that measures it (in a current), plus the noise row ``N[:, k]``."""
    if inp.water and inp.C is not None:
        u_r, v_r = water_velocity(x[2], x[3], x[4], inp.C[:, k, 0], inp.C[:, k, 1])
        x = np.array([x[0], x[1], x[2], u_r, v_r, x[5]])
    return x if inp.N is None else np.array(measure(*x, *inp.N[:, k, :].T))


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


def _applied_forces(plant: Plant, x: np.ndarray, a: np.ndarray, P: np.ndarray) -> np.ndarray:
    """``(tau_u, tau_r, tau_v)`` (3, B) that the applied inputs ``a`` exert at the state ``x``."""
    if plant.forces is None:
        return np.stack([a[0], a[1], np.zeros_like(a[0])])
    with np.errstate(invalid="ignore", over="ignore"):
        return np.array(np.broadcast_arrays(*plant.forces(x[3], x[4], x[5], a[0], a[1], *P)))


def _call_law(controller, t: float, seen, ref, z, active, out, messages: list[str], call_times: list[float],
              samples_seen) -> Any:
    """``controller.compute`` on the batch at a sample, timed (per running element, into ``call_times``).

    ``None`` when the law raised: a law that raises is a result, not a crash;
    every running element then ends ``error`` at ``t`` with the exception as
    its message (the numpy and hybrid loops alike).
    """
    try:
        c0 = time.perf_counter()
        co = controller.compute(t, seen, ref, z)
        call_times.append((time.perf_counter() - c0) / max(1, int(np.count_nonzero(active))))
        samples_seen += active
        return co
    except Exception as exc:  # noqa: BLE001
        for i in np.flatnonzero(active):
            out.code[i], out.t_end[i] = CODE_ERROR, t
            messages[i] = f"{type(exc).__name__}: {exc} at t = {t:.3f} s"
        return None


def _compute_times(out, call_times: list[float], samples_seen) -> None:
    """Each run's ``(median, max)`` law time per sample (s) over the samples it took part in."""
    times = np.asarray(call_times)
    for i in range(len(samples_seen)):
        mine = times[:samples_seen[i]]
        if len(mine):
            out.compute_time[i] = (float(np.median(mine)), float(mine.max()))


def run_numpy(controller, inp: BatchInput) -> BatchOutput:
    """The lockstep numpy loop; calls ``controller.compute(t, x_measured, ref, z)`` at each sample of the law."""
    out = _allocate(inp)
    B, Tc, dt, m, hold = inp.B, inp.Tc, inp.dt, inp.m, inp.hold
    R, D, P, AC, N, C, plant = inp.R, inp.D, inp.P, inp.AC, inp.N, inp.C, inp.plant
    Ts = hold * Tc  # the law's sample period (s): its integrators advance by Ts z_dot per sample
    x = inp.X0.copy()
    z = inp.Z0.copy()
    applied = np.zeros((2, B))  # actuator state: the applied inputs, zero at t = 0
    limit = np.full((2, 1), np.inf) if AC is None else AC[0:2]
    sig_names = tuple(controller.signal_names)
    active = np.ones(B, dtype=bool)
    tv = np.zeros((2, B))
    peak = np.zeros((2, B))
    sq = np.zeros((2, B))
    absint = np.zeros((2, B))
    sat_n = np.zeros((2, B))
    steps = np.zeros(B)
    tau_prev = None
    messages: list[str] = [""] * B
    co = alloc = None
    call_times: list[float] = []  # the law's wall time per sample, per run in the batch (s)
    samples_seen = np.zeros(B, dtype=np.int64)  # samples each run took part in (runs only ever stop)
    if inp.metrics is not None:
        band, ss_window = inp.metrics
        ss_start = inp.duration - ss_window - 1e-9
    envelope = plant.envelope  # (u_min, t_stall) or None
    n_below = np.zeros(B)  # consecutive control samples with the surge through the water below u_min
    nav = inp.nav
    if nav is not None:  # the navigation layer (bench.sim.navigation): estimate, variance, ring buffers
        fe, dl, Rf, g2, qT, s0 = nav.scalars
        fe, dl = int(fe), int(dl)
        nb = dl + 1
        px, py, sv = x[0] + nav.NB[:, 2], x[1] + nav.NB[:, 3], np.full(B, s0)
        bx, by, ex, ey = (np.zeros((nb, B)) for _ in range(4))
        dr = np.zeros((3, B))  # the last sample's sensors: psi_m, u_m, v_m
    for k in range(inp.n_ctrl + 1):
        t = k * Tc
        ref = np.array(reference_kernel(t, *R))
        sample = k % hold == 0
        if nav is not None:
            if k > 0:
                px, py = dead_reckon(px, py, dr[0], dr[1], dr[2], Tc)
                sv = sv + qT
            jb = k % nb
            bx[jb], by[jb], ex[jb], ey[jb] = x[0], x[1], px, py
            if fe > 0 and k % fe == 0 and k >= dl:
                jj = (k - dl) % nb
                fdx, fdy, sv = fix_update(sv, bx[jj] + nav.ND[:, k, 0] - ex[jj], by[jj] + nav.ND[:, k, 1] - ey[jj],
                                          Rf, g2)
                px, py, ex, ey = px + fdx, py + fdy, ex + fdx, ey + fdy
            nz = N[:, k, :].T if N is not None else np.zeros((6, B))
            dr = np.array([x[2] + nav.NB[:, 0] + nz[2], x[3] + nz[3], x[4] + nz[4]])
        if sample:  # the law is sampled; between samples its output is held
            seen = _measured(inp, x, k)  # what the controller sees
            if nav is not None:  # the estimate's position; heading and yaw rate with the run's biases
                seen = np.array([px, py, seen[2] + nav.NB[:, 0], seen[3], seen[4], seen[5] + nav.NB[:, 1]])
            co = _call_law(controller, t, seen, ref, z, active, out, messages, call_times, samples_seen)
            if co is None:
                active[:] = False
                break
            alloc = _allocated(plant, co.tau, allocation_surge(controller, co, seen), P)  # the plant's inputs
        tau = co.tau  # the command
        if AC is None:
            a1 = alloc
        else:  # applied over the first plant step (computed for a stopping run too: it is logged)
            with np.errstate(invalid="ignore", over="ignore"):
                a1 = np.array(actuators_step(applied[0], applied[1], alloc[0], alloc[1], dt, *AC))
        err = np.hypot(x[0] - ref[0], x[1] - ref[1])
        singular = co.singular if (sample and co.singular is not None) else np.zeros(B, dtype=bool)
        x_fin = np.all(np.isfinite(x), axis=0)
        tau_fin = np.all(np.isfinite(tau), axis=0) & np.all(np.isfinite(alloc), axis=0)
        finite = x_fin & (tau_fin | singular)
        sing_now = singular & active
        bad = active & ~sing_now & (~finite | ~(err <= inp.error_bound))
        stop = sing_now | bad
        out.code[sing_now] = CODE_SINGULAR
        out.code[bad] = np.where(~x_fin[bad] | ~tau_fin[bad], CODE_NONFINITE, CODE_BOUND)
        if envelope is not None:  # the flight envelope, after singular and diverged
            u_r = x[3] if C is None else water_velocity(x[2], x[3], x[4], C[:, k, 0], C[:, k, 1])[0]
            n_below = np.where(u_r < envelope[0], n_below + 1.0, 0.0)
            rev = active & ~stop & (u_r < 0.0)
            stall = active & ~stop & ~rev & (n_below * Tc > envelope[1] + 1e-9)
            out.code[rev] = CODE_REVERSED
            out.code[stall] = CODE_STALLED
            stop = stop | rev | stall
        out.t_end[stop] = t
        out.err_stop[stop] = err[stop]
        log_now = active & ((k % inp.log_every == 0) | stop)
        last_now = active & (stop | (k == inp.n_ctrl))
        if np.any(log_now | last_now):
            d_1, d_2 = disturbance_kernel(t, D)
            forces = _applied_forces(plant, x, a1, P)
            extra = () if plant.direct else (*alloc, *a1, forces[2])
            if plant.power is not None:  # the propulsion power the applied inputs draw (W)
                with np.errstate(invalid="ignore", over="ignore"):
                    extra = (*extra, np.broadcast_to(plant.power(x[3], x[4], x[5], a1[0], a1[1], *P), (B,)))
            if nav is not None:
                extra = (*extra, px, py, dr[0], np.hypot(px - x[0], py - x[1]))
            row = np.stack(np.broadcast_arrays(
                np.full(B, t), *x, forces[0], forces[1], *tau, ref[0], ref[1], d_1, d_2, *extra,
                *(np.asarray(co.signals[s], dtype=float) for s in sig_names),
            ))  # (n_columns, B)
            out.last[last_now] = row[:, last_now].T
            idx = np.flatnonzero(log_now)
            if len(idx):
                if out.trace is not None:
                    out.trace[idx, :, out.n_rows[idx]] = row[:, idx].T
                if out.acc is not None:
                    dx = row[_COL["x"], idx] - row[_COL["x_d"], idx]
                    dy = row[_COL["y"], idx] - row[_COL["y_d"], idx]
                    e_row = np.hypot(dx, dy)
                    gam = np.arctan2(ref[3][idx] if np.ndim(ref[3]) else ref[3], ref[2][idx] if np.ndim(ref[2])
                                     else ref[2])
                    cg, sg = np.cos(gam), np.sin(gam)
                    head = 1.0 - np.cos(row[_COL["psi"], idx] - gam)
                    _acc_update(out.acc, idx, t, e_row, row[_COL["r"], idx], band, ss_start, cg * dx + sg * dy,
                                -sg * dx + cg * dy, head)
                out.n_rows[idx] += 1
        active &= ~stop
        if k == inp.n_ctrl or not np.any(active):
            break
        # control-grid statistics over [t, t + Tc) for the runs still going
        a = active
        tau_a = np.where(a, tau, 0.0)
        alloc_a = np.where(a, alloc, 0.0)
        if tau_prev is not None:
            tv += np.where(a, np.abs(tau_a - tau_prev), 0.0)
        tau_prev = tau_a
        peak = np.maximum(peak, np.abs(tau_a))
        sq += tau_a * tau_a * Tc
        absint += np.abs(tau_a) * Tc
        sat_n += np.abs(alloc_a) > limit
        steps += a
        # advance: zero-order hold of the command over m RK4 steps, integrators on the law's grid
        current = None if C is None else (C[:, k, :].T, (C[:, k + 1, :] - C[:, k, :]).T / Tc, t)
        xn = x
        if AC is None:
            for j in range(m):
                xn = rk4_step(xn, t + j * dt, dt, alloc_a, P, D, plant.kernel, current, plant.still_water)
        else:
            ap = np.where(a, a1, 0.0)
            for j in range(m):
                if j > 0:
                    ap = np.array(actuators_step(ap[0], ap[1], alloc_a[0], alloc_a[1], dt, *AC))
                xn = rk4_step(xn, t + j * dt, dt, ap, P, D, plant.kernel, current, plant.still_water)
            applied = np.where(a, ap, applied)
        x = np.where(a, xn, x)
        if sample:
            z = np.where(a, z + Ts * co.z_dot, z)
    out.stats[:] = np.concatenate([tv, peak, sq, absint, sat_n, steps[None, :]]).T  # STATS_FIELDS order
    out.error_message = messages
    out.engine = "numpy"
    _compute_times(out, call_times, samples_seen)
    return out


# ---------------------------------------------------------------------------
# the compiled loop (controllers with a kernel; element by element)
# ---------------------------------------------------------------------------
#: The compiled loop's template: valid Python, tagged lines replaced by :func:`_render`.
TEMPLATE_PATH = Path(__file__).with_name("loop_template.py")

#: Bump to invalidate every compiled loop (the template's hash does this too).
_ENGINE_VERSION = "3"
_NOT_JITTED_PREFIXES = ("numpy", "numba", "math", "builtins", "scipy")


def numba_available() -> bool:
    try:
        import numba  # noqa: F401
    except ImportError:  # pragma: no cover - numba is a dependency
        return False
    return True


def cache_dir() -> Path:
    """Where generated loops (and numba's cache beside them) live."""
    env = os.environ.get("AUV_BENCH_CACHE")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "auv-bench"


_SCALAR_NP: types.ModuleType | None = None
_HELPERS: dict[str, Any] = {}
_LOCK = threading.RLock()


def _helpers() -> dict[str, Any]:
    """``_f`` (a kernel output as a float; 0-d arrays too) and the scalar ``where``."""
    if _HELPERS:
        return _HELPERS
    import numba
    from numba import types as nt
    from numba.extending import overload

    def _f(v):  # pragma: no cover - replaced by the overload under numba
        return float(v)

    @overload(_f, jit_options={"error_model": "numpy"})
    def _f_impl(v):
        if isinstance(v, nt.Array):
            return lambda v: float(v.item())
        return lambda v: float(v)

    def where(c, a, b):  # pragma: no cover - replaced by the overload under numba
        return np.where(c, a, b)

    @overload(where, jit_options={"error_model": "numpy"})
    def _where_impl(c, a, b):
        if isinstance(c, nt.Array) or isinstance(a, nt.Array) or isinstance(b, nt.Array):
            return lambda c, a, b: np.where(c, a, b)
        return lambda c, a, b: a if c else b

    _HELPERS.update(_f=_f, where=where, numba=numba)
    return _HELPERS


def _scalar_numpy() -> types.ModuleType:
    """``numpy`` as seen by compiled kernels: ``np.where`` on scalars returns a scalar.

    (numba's ``np.where(c, a, b)`` returns a 0-d array for scalar arguments, an
    allocation per call.)
    """
    global _SCALAR_NP
    if _SCALAR_NP is None:
        mod = types.ModuleType("numpy")
        mod.__dict__.update({k: getattr(np, k) for k in dir(np) if not k.startswith("__")})
        mod.where = _helpers()["where"]
        _SCALAR_NP = mod
    return _SCALAR_NP


def _call_graph(func: types.FunctionType, seen: dict | None = None) -> dict[Any, types.FunctionType]:
    """Every plain Python function ``func`` reaches through its globals (itself included)."""
    seen = {} if seen is None else seen
    if func in seen:
        return seen
    seen[func] = func
    codes = [func.__code__]
    names: set[str] = set()
    while codes:
        code = codes.pop()
        names.update(code.co_names)
        codes.extend(c for c in code.co_consts if isinstance(c, types.CodeType))
    for name in sorted(names):
        obj = func.__globals__.get(name)
        if isinstance(obj, types.FunctionType) and not (obj.__module__ or "").startswith(_NOT_JITTED_PREFIXES):
            _call_graph(obj, seen)
    return seen


_JITTED: dict[Any, Any] = {}


def jit_function(func):
    """A numba-compiled copy of the elementwise ``func`` and of every plain function it calls.

    The copies see ``numpy`` through :func:`_scalar_numpy` and use numpy's
    floating-point error model (division by zero gives inf or NaN, as in the
    numpy loop, instead of raising). Already-compiled dispatchers are returned
    as they are.
    """
    import numba

    if isinstance(func, numba.core.registry.CPUDispatcher):
        return func
    with _LOCK:
        if func in _JITTED:
            return _JITTED[func]
        graph = _call_graph(func)
        copies: dict[Any, Any] = {}
        np_scalar = _scalar_numpy()
        for f in graph:
            g = dict(f.__globals__)
            for k, v in g.items():
                if v is np:
                    g[k] = np_scalar
            new = types.FunctionType(f.__code__, g, f.__name__, f.__defaults__, f.__closure__)
            new.__qualname__ = f.__qualname__
            new.__module__ = f.__module__
            copies[f] = (new, g)
        for f, (new, g) in copies.items():
            _JITTED[f] = numba.njit(error_model="numpy")(new)
        for f, (new, g) in copies.items():
            for name, value in list(g.items()):
                if isinstance(value, types.FunctionType) and value in copies:
                    g[name] = _JITTED[value]
        return _JITTED[func]


def _source_key(funcs) -> str | None:
    """A hash of every source file the functions come from; None if one has none (no caching)."""
    h = hashlib.sha256()
    files = set()
    for f in funcs:
        if getattr(f, "__closure__", None):
            return None
        try:
            files.add(inspect.getsourcefile(f))
        except TypeError:
            return None
    for path in sorted(p for p in files if p):
        try:
            h.update(path.encode() + b"\0" + Path(path).read_bytes())
        except OSError:
            return None
    if None in files:
        return None
    return h.hexdigest()


_TAG = re.compile(r"^(?P<indent> *)(?P<code>.*?)\s*# @(?P<name>[A-Z_]+)@$")
_STAR = re.compile(r", \*(?P<name>[A-Z]+)_ARGS\b")


def _render(n_states: int, n_signals: int, n_args: int, n_ref: int = 10, n_p: int = 9,
            alloc: bool = False, forces: bool = False, current: bool = True, external: bool = False,
            water: bool = False, surge: int | None = None, power: bool = False, nav: bool = False) -> str:
    """The template (:data:`TEMPLATE_PATH`) specialised: a law with ``n_states`` integrator states,
    ``n_signals`` signals and ``n_args`` kernel arguments, ``n_ref`` reference and ``n_p`` plant
    coefficients, on a plant with an allocation (``alloc``: its ``ALLOC`` kernel) and a force map
    (``forces``: ``FORCES``), or without (:mod:`bench.plants.base`; with neither the plant is direct); ``RHS``
    takes the current (``current``) or is the plant's still-water kernel. ``external``: the law is not
    compiled (a ``compute()`` law, :func:`run_hybrid`): its output at each sample is the row ``O[i]``
    (``tau_u, tau_r``, the signals, the singular flag, the measured surge speed), no integrator
    states, no arguments. ``water``: the law measures the velocity through the water (``WATER``, in a current);
    ``surge``: the index of the law's ``u_water`` signal, which the allocation then divides by instead of the
    measured ``u`` (an external law's row ``O[i]`` carries the surge already)."""
    if external:
        n_states = n_args = 0
        water, surge = False, None
    direct = not (alloc or forces)
    n_extra = 0 if direct else 5 + int(power)  # the power column (``POWER``, W) after tau_v
    n_nav = len(NAV_COLUMNS) if nav else 0  # x_nav, y_nav, psi_nav, nav_error after the plant's columns
    sig0 = N_BASE_COLUMNS + n_extra + n_nav  # first signal column
    nav_values = ("px", "py", "psi_nav", "math.hypot(px - x0, py - x1)")[:n_nav]
    star = {"Z": [f"z{j}" for j in range(n_states)], "A": [f"a{j}" for j in range(n_args)],
            "R": [f"rc{j}" for j in range(n_ref)], "P": [f"p{j}" for j in range(n_p)],
            "CA": ["cxa", "cya", "cdx", "cdy"] if current else [], "CB": ["cxb", "cyb", "cdx", "cdy"] if current else [],
            "CC": ["cxc", "cyc", "cdx", "cdy"] if current else []}
    extra = ("al_u", "al_r", "au1", "ar1", "fv", "pw")
    p_args = "".join(f", p{j}" for j in range(n_p))
    generated = {
        "Z_LOAD": [f"z{j} = Z0[{j}, i]" for j in range(n_states)],
        "A_LOAD": [f"a{j} = A[{j}, i]" for j in range(n_args)],
        "R_LOAD": [f"rc{j} = R[{j}, i]" for j in range(n_ref)],
        "P_LOAD": [f"p{j} = P[{j}, i]" for j in range(n_p)],
        "OUT_INIT": [f"zd{j} = 0.0" for j in range(n_states)] + [f"sg{j} = 0.0" for j in range(n_signals)],
        "OUT_LOAD": [f"zd{j} = _f(o[{2 + j}])" for j in range(n_states)]
        + [f"sg{j} = _f(o[{2 + n_states + j}])" for j in range(n_signals)]
        + [f"sing = bool(o[{2 + n_states + n_signals}])"],
        "ALLOCATE": [f"al_u, al_r = ALLOC(tu, tr, {'y3' if surge is None else f'sg{surge}'}{p_args})"] if alloc
        else ["al_u = tu; al_r = tr"],
        "WATER_MEAS": ["if cur_on:", "    m3, m4 = WATER(x2, x3, x4, C[i, k, 0], C[i, k, 1])", "else:",
                       "    m3 = x3; m4 = x4"] if water else None,
        "FORCES": ([f"fu, fr, fv = FORCES(x3, x4, x5, au1, ar1{p_args})"] if forces else ["fu = au1; fr = ar1; fv = 0.0"])
        + ([f"pw = _f(POWER(x3, x4, x5, au1, ar1{p_args}))"] if power else []),
        "LAST_EXTRA": [f"last[i, {N_BASE_COLUMNS + j}] = {v}" for j, v in enumerate(extra[:n_extra] + nav_values)],
        "TRACE_EXTRA": [f"trace[i, {N_BASE_COLUMNS + j}, n] = {v}" for j, v in enumerate(extra[:n_extra] + nav_values)],
        "LAST_SIGNALS": [f"last[i, {sig0 + j}] = sg{j}" for j in range(n_signals)],
        "TRACE_SIGNALS": [f"trace[i, {sig0 + j}, n] = sg{j}" for j in range(n_signals)],
        "Z_STEP": [f"z{j} = z{j} + Ts * zd{j}" for j in range(n_states)],
        "KERNEL_CALL": ["o = O[i]"] if external else None,  # None: the line as written (its stars expanded)
        "EXTERNAL_MEAS": [f"y3 = o[{3 + n_signals}]"] if external else [],  # the surge speed the law saw
    }
    out = []
    for line in TEMPLATE_PATH.read_text().splitlines():
        line = _STAR.sub(lambda mo: "".join(f", {v}" for v in star[mo["name"]]), line)
        tag = _TAG.match(line)
        if tag is None:
            out.append(line)
            continue
        lines = generated[tag["name"]]
        lines = [tag["code"]] if lines is None else (lines or ["pass"])
        out.extend(tag["indent"] + text for text in lines)
    header = (
        "# Generated by bench/sim/engine.py from bench/sim/loop_template.py: the compiled stepping loop for\n"
        + ("# a law outside the loop (its output given at each sample), with " if external else "# one controller kernel (")
        + f"{n_states} integrator states, {n_signals} signals, {n_args} arguments) on a\n"
        f"# plant of {n_p} coefficients (allocation: {alloc}, force map: {forces}, current: {current}), references\n"
        f"# of {n_ref} coefficients"
        + ("; the law measures the velocity through the water" if water else "")
        + (f"; the allocation divides by its signal {surge}" if surge is not None else "") + ".\n"
        "# Do not edit; delete the folder to force a recompilation.\n"
    )
    return header + "\n".join(out) + "\n"


_LOOPS: dict[tuple, dict[str, Any]] = {}


def compiled_loop(controller, n_args: int, plant: Plant = REMUS_3DOF, n_ref: int = 10,
                  n_p: int | None = None, current: bool = False, water: bool = False,
                  nav: bool = False) -> dict[str, Any]:
    """The compiled loops (``run_serial``, ``run_parallel``) for ``controller``'s kernel on ``plant``.

    ``n_ref``, ``n_p``: numbers of reference and plant coefficients (default:
    the paper's references and the plant's default parameter set); ``current``:
    for batches in a current (else the plant's still-water kernel, when it has
    one); ``water``: the law measures the velocity through the water
    (:attr:`BatchInput.water`); a law that publishes a ``u_water`` signal has
    its allocation divide by it (:func:`allocation_surge`). Returns
    ``{"serial": dispatcher, "parallel": dispatcher, "cached":
    bool, "path": str | None}``. Compilation happens on the first call of a
    dispatcher (and is then loaded from numba's on-disk cache in later
    processes when ``cached``).
    """
    kernel = type(controller).kernel
    kernel = getattr(kernel, "__func__", kernel)  # staticmethod objects on old Pythons
    n_states, n_signals = len(controller.state_names), len(controller.signal_names)
    return _loops(kernel, n_states, n_signals, n_args, plant, n_ref, n_p, current, bool(water),
                  surge_signal_index(controller), bool(nav))


def compiled_external_loop(n_signals: int, plant: Plant = REMUS_3DOF, n_ref: int = 10, n_p: int | None = None,
                           current: bool = False) -> dict[str, Any]:
    """The compiled loops for a law that is not compiled (:func:`run_hybrid`): one per signal count and plant."""
    return _loops(None, 0, n_signals, 0, plant, n_ref, n_p, current)


def _loops(kernel, n_states: int, n_signals: int, n_args: int, plant: Plant, n_ref: int, n_p: int | None,
           current: bool, water: bool = False, surge: int | None = None, nav: bool = False) -> dict[str, Any]:
    """Render, write to the cache folder, and compile the loops of :func:`compiled_loop` (``kernel``) or of
    :func:`compiled_external_loop` (``kernel`` None)."""
    import numba

    external = kernel is None
    if n_p is None:
        n_p = len(plant.params().coefficients())
    current = current or plant.still_water is None
    rhs = plant.kernel if current else plant.still_water
    plant_funcs = [f for f in (rhs, plant.allocate, plant.forces, plant.power) if f is not None]
    if external:
        water, surge = False, None  # an external law's measurement and surge are computed in Python
    key = (kernel, n_states, n_signals, n_args, n_ref, n_p, current, water, surge, nav, *plant_funcs)
    with _LOCK:
        if key in _LOOPS:
            return _LOOPS[key]
        py_kernel = None if external else getattr(kernel, "py_func", kernel)
        graph = ({reference_kernel, channel_kernel, actuators_step, actuator_step, measure, dead_reckon, fix_update}
                 | set(_call_graph(water_velocity)))
        if not external:
            graph |= set(_call_graph(py_kernel))
        for f in plant_funcs:
            graph |= set(_call_graph(getattr(f, "py_func", f)))
        cacheable = external or isinstance(py_kernel, types.FunctionType)
        src_key = _source_key(list(graph) + [sys.modules[__name__]]) if cacheable else None
        source = _render(n_states, n_signals, n_args, n_ref, n_p, plant.allocate is not None, plant.forces is not None,
                         current, external, water, surge, plant.power is not None, nav)
        namespace: dict[str, Any] = {
            "np": np, "math": math, "prange": numba.prange,
            "RHS": jit_function(rhs), "REF": jit_function(reference_kernel), "CHAN": jit_function(channel_kernel),
            "ACT": jit_function(actuators_step), "MEAS": jit_function(measure), "_f": _helpers()["_f"],
            "WATER": jit_function(water_velocity), "DR": jit_function(dead_reckon), "NAVFIX": jit_function(fix_update),
        }
        if not external:
            namespace["KERNEL"] = jit_function(kernel)
        if plant.allocate is not None:
            namespace["ALLOC"] = jit_function(plant.allocate)
        if plant.forces is not None:
            namespace["FORCES"] = jit_function(plant.forces)
        if plant.power is not None:
            namespace["POWER"] = jit_function(plant.power)
        label = "external" if external else py_kernel.__name__
        path: Path | None = None
        if src_key is not None:
            who = "external" if external else f"{py_kernel.__module__}.{py_kernel.__qualname__}"
            ident = "|".join([_ENGINE_VERSION, numba.__version__, np.__version__, sys.version, who, plant.name,
                              str(key[1:10]), src_key, source])
            digest = hashlib.sha256(ident.encode()).hexdigest()[:20]
            path = cache_dir() / "engine" / f"loop_{label}_{digest}.py"
            try:
                path.parent.mkdir(parents=True, exist_ok=True)
                if not path.exists() or path.read_text() != source:
                    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
                    tmp.write_text(source)
                    os.replace(tmp, path)
            except OSError:
                path = None
        # A real module (in sys.modules, with a file), so numba can cache it and rebuild it from the cache.
        modname = f"auv_bench_engine_{path.stem}" if path else f"auv_bench_engine_uncached_{len(_LOOPS)}"
        module = types.ModuleType(modname)
        module.__file__ = str(path) if path else None
        module.__dict__.update(namespace)
        sys.modules[modname] = module
        exec(compile(source, str(path) if path else f"<{modname}>", "exec"), module.__dict__)
        namespace = module.__dict__
        cache = path is not None
        opts = {"error_model": "numpy", "nogil": True}
        namespace["run_one"] = numba.njit(**opts)(namespace["run_one"])
        loops = {
            "serial": numba.njit(cache=cache, **opts)(namespace["run_serial"]),
            "parallel": numba.njit(cache=cache, parallel=True, **opts)(namespace["run_parallel"]),
            "cached": cache,
            "path": str(path) if path else None,
        }
        _LOOPS[key] = loops
        return loops


def _kernel_args(controller, B: int) -> np.ndarray:
    args = np.asarray(controller.kernel_args(), dtype=float)
    if args.ndim == 1:
        args = np.repeat(args[:, None], B, axis=1)
    if args.ndim != 2 or args.shape[1] != B:
        raise ValueError(f"{controller.name}: kernel_args() has shape {args.shape}, expected (n_args,) or (n_args, {B})")
    return np.ascontiguousarray(args)


class KernelRuntimeError(RuntimeError):
    """The compiled loop raised while running (the numpy loop then records the run as an ``error``)."""


def _loop_args(inp: BatchInput, out: BatchOutput, A: np.ndarray, measure_in_loop: bool = True) -> list:
    """The arguments of a compiled loop (``run_serial``/``run_parallel``) for ``inp``, writing into ``out``;
    the last five (``k_begin, k_end, external, S, O``) are those of a whole run of a compiled law."""
    B = inp.B
    trace = out.trace if out.trace is not None else np.zeros((1, 1, 1))
    acc = out.acc if out.acc is not None else np.zeros((1, N_ACC))
    band, ss_window = inp.metrics if inp.metrics is not None else (0.0, 0.0)
    f64 = lambda a: np.ascontiguousarray(a, dtype=np.float64)  # noqa: E731
    act_on, noise_on = inp.AC is not None, inp.N is not None and measure_in_loop
    AC = f64(inp.AC) if act_on else np.repeat(IDEAL.coefficients()[:, None], B, axis=1)  # read, never stepped
    NZ = f64(inp.N) if noise_on else np.zeros((1, 1, 6))
    cur_on = inp.C is not None
    CC = f64(inp.C) if cur_on else np.zeros((1, 1, 2))
    env = inp.plant.envelope
    nav = inp.nav
    return [f64(inp.X0), f64(inp.Z0), f64(inp.R), f64(inp.D), f64(inp.P), A, AC, act_on, NZ, noise_on,
            CC, cur_on, int(inp.hold), int(inp.n_ctrl), float(inp.Tc), float(inp.dt), int(inp.m), int(inp.log_every),
            float(inp.error_bound), env is not None, float(env[0]) if env else 0.0, float(env[1]) if env else 0.0,
            bool(inp.keep_trace), inp.metrics is not None,
            float(band), float(inp.duration - ss_window - 1e-9),
            out.code, out.t_end, out.err_stop, out.n_rows, trace, out.last, out.stats, acc,
            nav is not None, f64(nav.NB) if nav is not None else np.zeros((1, 4)),
            f64(nav.ND) if nav is not None else np.zeros((1, 1, 4)),
            np.array(nav.scalars if nav is not None else (0.0,) * 6, dtype=np.float64),
            0, int(inp.n_ctrl) + 1, False, np.zeros((1, 1)), np.zeros((1, 1))]


def _dispatch(loops: dict[str, Any], args: list, B: int, threads: int | None) -> None:
    """Call the serial or the parallel loop (``threads`` numba threads, default all)."""
    import numba

    n_threads = numba.config.NUMBA_NUM_THREADS if threads is None else max(1, min(int(threads),
                                                                                 numba.config.NUMBA_NUM_THREADS))
    try:
        if n_threads > 1 and B > 1:
            previous = numba.get_num_threads()
            numba.set_num_threads(n_threads)
            old_chunk = numba.set_parallel_chunksize(1)  # elements may stop early: hand them out one by one
            try:
                loops["parallel"](*args)
            finally:
                numba.set_parallel_chunksize(old_chunk)
                numba.set_num_threads(previous)
        else:
            loops["serial"](*args)
    except numba.core.errors.NumbaError:
        raise
    except Exception as exc:
        raise KernelRuntimeError(f"{type(exc).__name__}: {exc}") from exc


def run_numba(controller, inp: BatchInput, threads: int | None = None) -> BatchOutput:
    """The compiled loop (``controller`` must define ``kernel``); ``threads`` numba threads (default all)."""
    B = inp.B
    A = _kernel_args(controller, B)
    loops = compiled_loop(controller, A.shape[0], inp.plant, inp.R.shape[0], inp.P.shape[0], inp.C is not None,
                          inp.water, inp.nav is not None)
    out = _allocate(inp)
    _dispatch(loops, _loop_args(inp, out, A), B, threads)
    out.error_message = None
    out.engine = "numba"
    return out


#: Plant steps per segment (B x hold x m) below which :func:`run_hybrid` runs its segments on one thread.
HYBRID_PARALLEL_STEPS = 50_000


def run_hybrid(controller, inp: BatchInput, threads: int | None = None) -> BatchOutput:
    """A ``compute()`` law (no elementwise kernel) in the compiled loop: the law in Python, the rest compiled.

    The semantics of :func:`run_numpy`, the speed of the compiled plant. At
    each sample ``k`` of the law (every ``hold`` control periods) this
    function measures the state, calls ``controller.compute`` on the batch
    and advances its integrators; the compiled loop
    (:func:`compiled_external_loop`) then runs every element over the control
    periods ``[k, k + hold)`` with the law's output held, from the state the
    last segment left (``S``): allocation, actuators, RK4 plant steps, the
    end-of-run rules, logging, statistics and online metrics, exactly as
    :func:`run_numba` does for a compiled law. A law that raises ends every
    running element ``error`` at that sample, as in :func:`run_numpy`.
    """
    if inp.nav is not None:  # the navigation's state lives inside the loop: a compute() law runs in the numpy one
        return run_numpy(controller, inp)
    B, Tc, hold, n_ctrl = inp.B, inp.Tc, inp.hold, inp.n_ctrl
    sig_names = tuple(controller.signal_names)
    ns = len(sig_names)
    loops = compiled_external_loop(ns, inp.plant, inp.R.shape[0], inp.P.shape[0], inp.C is not None)
    out = _allocate(inp)
    args = _loop_args(inp, out, np.zeros((0, B)), measure_in_loop=False)
    S = np.zeros((B, 11))
    S[:, :6] = inp.X0.T
    O = np.zeros((B, 4 + ns))  # tau_u, tau_r, the signals, singular, the surge the allocation divides by
    args[-3:] = [True, S, O]
    z = np.asarray(inp.Z0, dtype=float).copy()
    Ts = hold * Tc
    messages: list[str] = [""] * B
    call_times: list[float] = []
    samples_seen = np.zeros(B, dtype=np.int64)
    # Handing a segment to numba's threads costs ~5 ms of synchronisation (measured on 2 cores): worth it only
    # when a segment holds enough plant steps (at ~0.25 us each) to spread
    if B * hold * inp.m < HYBRID_PARALLEL_STEPS:
        threads = 1
    for k0 in range(0, n_ctrl + 1, hold):
        active = out.code == 0
        if not active.any():
            break
        t = k0 * Tc
        seen = _measured(inp, S[:, :6].T, k0)
        ref = np.array(reference_kernel(t, *inp.R))
        co = _call_law(controller, t, seen, ref, z, active, out, messages, call_times, samples_seen)
        if co is None:
            break
        O[:, 0:2] = np.asarray(co.tau, dtype=float).T
        for j, name in enumerate(sig_names):
            O[:, 2 + j] = np.broadcast_to(np.asarray(co.signals[name], dtype=float), (B,))
        O[:, 2 + ns] = 0.0 if co.singular is None else np.asarray(co.singular, dtype=bool)
        O[:, 3 + ns] = allocation_surge(controller, co, seen)  # the surge the allocation divides by
        args[-5:-3] = [k0, min(k0 + hold, n_ctrl + 1)]
        _dispatch(loops, args, B, threads)
        z = np.where(out.code == 0, z + Ts * co.z_dot, z)  # forward Euler over the law's period
    out.error_message = messages
    out.engine = "hybrid"
    _compute_times(out, call_times, samples_seen)
    return out
