"""Actuator model: magnitude saturation, rate limit and first-order lag on ``tau_u``, ``tau_r``.

The harness (not the controllers) puts this model between the controller and
the plant: the controller *commands* ``tau_c`` (held over its control period,
zero-order hold), the actuator *applies* ``tau_a`` to the plant. Both are
logged. With the default :class:`Actuators` (no limits, no lag) the applied
control equals the commanded one exactly, bit for bit, so the paper's ideal
runs are unchanged.

Model, per channel (``tau_u`` in N, ``tau_r`` in N m), continuous time::

    target = clip(tau_c, -tau_max, tau_max)                 magnitude saturation
    T tau_a' = target - tau_a                               first-order lag (T = 0: none)
    |tau_a'| <= rate_max                                    rate limit

Discretisation, over one plant step ``dt`` (:func:`actuator_step`), from the
applied value ``a`` at the start of the step::

    free   = target + (a - target) exp(-dt / T)             exact ZOH solution of the lag (T = 0: target)
    a_next = a + clip(free - a, -rate_max dt, rate_max dt)  rate limit on the step's increment

(computed so that ``a_next = free`` exactly when the rate limit does not bind,
and clipped to ``tau_max`` once more against rounding: with ideal actuators
``a_next = tau_c`` bit for bit).

This is exact when at most one of lag and rate limit is active (pure
saturation, pure rate limiter, pure lag: ``a_n = target + (a_0 - target)
exp(-n dt / T)`` exactly); when both are active the increment of the lag is
clipped, which is first-order accurate at the instant the rate limit releases.
``a_next`` lies between ``a`` and ``target``, so starting inside the limits
(zero at rest) the applied control **never exceeds** ``tau_max`` and never
changes by more than ``rate_max dt`` between consecutive plant steps.

Semantics in the harness (the contract for the engine integration)
-------------------------------------------------------------------
Per batch element, the actuator state is the applied control ``a = (a_u, a_r)``,
``a = 0`` at ``t = 0`` (the vehicle starts at rest, motor and fins idle). At
control step ``k`` (``t_k = k T_c``), after the controller returned the command
``c = (tau_u, tau_r)`` on the measured state:

1. ``a1 = actuators_step(a, c, dt, *A)``: the value applied over the first plant
   step ``[t_k, t_k + dt)``. The row logged at ``t_k`` (if any) holds
   ``tau_u_cmd, tau_r_cmd = c`` (commanded) and ``tau_u, tau_r = a1``
   (applied: what the plant receives; the trace contract's ``tau_u, tau_r``
   stay the forces acting on the vehicle). With ideal actuators ``a1 = c``.
2. Plant sub-step ``j = 0 .. m - 1`` over ``[t_k + j dt, t_k + (j+1) dt)``: for
   ``j = 0`` use ``a1``; for ``j >= 1`` first ``a = actuators_step(a, c, dt, *A)``;
   then one RK4 step of the plant with ``a`` held constant over the step.
   After the last sub-step ``a`` is the state carried to step ``k + 1``.
3. Control-grid statistics stay on the **commanded** control (``tv_tau_*``,
   ``peak_tau_*``, ``effort_*``, ``impulse_*`` describe the law, as today), plus
   two counters ``sat_n_u, sat_n_r`` = number of control steps ``k`` (of the
   ``K`` that advanced the run, the same ``k`` as the other statistics) with
   ``|c| > tau_max``; then ``sat_frac_* = sat_n_* / K``
   (:func:`saturation_fraction_from_stats`).

4. The end-of-run rules keep reading the **command** (a non-finite or singular
   command stops the run at ``t_k`` before anything is applied, as today); the
   applied control of a stopped run is frozen with the rest of its state.
5. Trace columns: ``tau_u_cmd`` (N), ``tau_r_cmd`` (N m) join
   ``TRACE_COLUMNS``/``TRACE_UNITS`` after ``tau_r``; ``settings.actuators`` is
   already in the logged configuration. When this is in, the harness declares
   ``FEATURES = frozenset({"actuators", "noise"})`` (``bench run`` then stops
   warning "[actuators] not applied", :func:`bench.cmd_run.unsupported_features`).

``A`` is :meth:`Actuators.coefficients`, shape ``(6,)`` (or one column per
element, ``(6, B)``, like the plant's coefficients). ``a = 0`` at ``t = 0`` even
when a sweep disperses the initial velocity (the actuator state is not part of
the initial state).

Fraction of time in saturation
------------------------------
``sat_frac_u`` (``sat_frac_r`` alike) is the fraction of the run's time during
which the commanded control exceeds the magnitude limit, ``|tau_u_cmd| >
tau_u_max``: how often the law asks for more than the actuator can give
(dimensionless, in ``[0, 1]``; 0 when the limit is infinite). From a trace
(:func:`saturation_fractions`) each logged row's command is taken as held until
the next row (time-weighted over ``[t_0, t_end]``); with logs at the control
rate this equals the control-grid value exactly, with sparser logs it is a
sampled estimate. A trace without ``tau_*_cmd`` columns (a harness that does not
apply actuators: commanded = applied) is read from ``tau_u, tau_r``: then the
fraction says how often the ideal command *would* have been clipped.

Every function here is elementwise on floats or arrays of one shape, pure, and
compiles under ``numba.njit`` (no Python objects, no branches on arrays, no
division by zero): :func:`actuator_step` as it is, :func:`actuators_step` (it
calls :func:`actuator_step`) through :func:`bench.engine.jit_function`, as the
engine compiles every kernel.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any, Mapping

import numpy as np

__all__ = [
    "ACTUATOR_COEFFICIENTS",
    "IDEAL",
    "Actuators",
    "actuator_step",
    "actuators_step",
    "saturation_fraction",
    "saturation_fraction_from_stats",
    "saturation_fractions",
    "saturate",
]

_INF = math.inf


def _lim(unit: str, doc: str, default: float = _INF, check: str = "limit") -> Any:
    return field(default=default, metadata={"unit": unit, "check": check, "doc": doc})


@dataclass(frozen=True)
class Actuators:
    """Limits and lag of the two actuators; the defaults are ideal (no limit, no lag).

    Parsed strictly from a scenario's ``[actuators]`` table (or a preset under
    ``datasets/actuators/``) by :func:`bench.scenarios.parse_actuators`.
    """

    tau_u_max: float = _lim("N", "largest |tau_u| the propeller delivers (inf: no limit)")
    tau_r_max: float = _lim("N m", "largest |tau_r| the rudder fins deliver (inf: no limit)")
    tau_u_rate_max: float = _lim("N/s", "largest |d tau_u / dt| (inf: no limit)")
    tau_r_rate_max: float = _lim("N m/s", "largest |d tau_r / dt| (inf: no limit)")
    lag_u: float = _lim("s", "time constant of the surge actuator's first-order lag (0: none)", 0.0, "nonnegative")
    lag_r: float = _lim("s", "time constant of the yaw actuator's first-order lag (0: none)", 0.0, "nonnegative")
    name: str = field(default="", metadata={"check": "str", "doc": "preset id, or empty"})

    def __post_init__(self) -> None:
        for f in fields(self):
            if f.name == "name":
                continue
            value = getattr(self, f.name)
            ok = isinstance(value, (int, float)) and not isinstance(value, bool) and not math.isnan(value)
            if f.metadata["check"] == "limit":
                ok = ok and value > 0
                expected = "a positive number or inf"
            else:
                ok = ok and math.isfinite(value) and value >= 0
                expected = "a non-negative number"
            if not ok:
                from bench.scenarios import _FieldProblem

                raise _FieldProblem(f.name, value, f"{expected} ({f.metadata['unit']})")

    @property
    def is_ideal(self) -> bool:
        """No limit and no lag: the applied control is the commanded one."""
        return all(math.isinf(getattr(self, n)) for n in ("tau_u_max", "tau_r_max", "tau_u_rate_max",
                                                             "tau_r_rate_max")) and self.lag_u == 0 and self.lag_r == 0

    def coefficients(self) -> np.ndarray:
        """``(tau_u_max, tau_r_max, tau_u_rate_max, tau_r_rate_max, lag_u, lag_r)``, the ``*A`` of the kernels."""
        return np.array([getattr(self, n) for n in ACTUATOR_COEFFICIENTS], dtype=float)

    def as_dict(self) -> dict[str, Any]:
        """JSON-able: an infinite limit is ``None`` (no limit)."""
        out: dict[str, Any] = {}
        for f in fields(self):
            v = getattr(self, f.name)
            out[f.name] = None if isinstance(v, float) and math.isinf(v) else v
        return out

    @staticmethod
    def from_dict(d: Mapping[str, Any]) -> "Actuators":
        """Inverse of :meth:`as_dict` (``None`` is no limit)."""
        names = {f.name for f in fields(Actuators)}
        kw = {k: (_INF if v is None else v) for k, v in d.items() if k in names}
        return Actuators(**kw)


#: Names of :meth:`Actuators.coefficients`.
ACTUATOR_COEFFICIENTS = ("tau_u_max", "tau_r_max", "tau_u_rate_max", "tau_r_rate_max", "lag_u", "lag_r")

#: No limits, no lag.
IDEAL = Actuators(name="ideal")


# ---------------------------------------------------------------------------
# elementwise kernels
# ---------------------------------------------------------------------------
def saturate(c, tau_max):
    """``clip(c, -tau_max, tau_max)`` (``tau_max = inf``: ``c``; NaN stays NaN)."""
    return np.minimum(np.maximum(c, -tau_max), tau_max)


def actuator_step(a, c, dt, tau_max, rate_max, lag):
    """One plant step ``dt`` (s) of one actuator channel: the applied value after the step.

    ``a`` applied value at the start of the step, ``c`` commanded value (held),
    ``tau_max`` magnitude limit, ``rate_max`` rate limit (per second), ``lag``
    time constant (s, 0 for none). See the module docstring.
    """
    target = np.minimum(np.maximum(c, -tau_max), tau_max)  # magnitude saturation
    keep = np.exp(-dt / np.maximum(lag, 1e-300))  # exp(-dt/T); exactly 0 when T = 0
    free = target + (a - target) * keep  # exact solution of T a' = target - a over dt
    step = rate_max * dt
    inc = free - a
    excess = inc - np.minimum(np.maximum(inc, -step), step)  # exactly 0 when the rate limit does not bind
    a_next = free - excess
    return np.minimum(np.maximum(a_next, -tau_max), tau_max)  # guards the limit against rounding


def actuators_step(a_u, a_r, c_u, c_r, dt, tau_u_max, tau_r_max, tau_u_rate_max, tau_r_rate_max, lag_u, lag_r):
    """Both channels over one plant step: ``(a_u_next, a_r_next)``; ``*A`` = :meth:`Actuators.coefficients`."""
    return (actuator_step(a_u, c_u, dt, tau_u_max, tau_u_rate_max, lag_u),
            actuator_step(a_r, c_r, dt, tau_r_max, tau_r_rate_max, lag_r))


# ---------------------------------------------------------------------------
# fraction of time in saturation
# ---------------------------------------------------------------------------
def saturation_fraction(t, commanded, tau_max: float) -> float:
    """Fraction of ``[t_0, t_end]`` during which ``|commanded| > tau_max`` (each row held to the next).

    0 for an infinite limit; NaN for fewer than two rows.
    """
    if math.isinf(tau_max):
        return 0.0
    t = np.asarray(t, dtype=float)
    c = np.asarray(commanded, dtype=float)
    if len(t) < 2:
        return math.nan
    w = np.diff(t)
    over = np.abs(c[:-1]) > tau_max
    total = float(w.sum())
    return float(np.sum(w * over) / total) if total > 0 else math.nan


def saturation_fractions(trace: Mapping[str, np.ndarray], actuators: Actuators | Mapping[str, Any]) -> dict[str, float]:
    """``{"sat_frac_u": ..., "sat_frac_r": ...}`` from a trace's commanded columns and the limits.

    ``actuators`` is an :class:`Actuators` or its :meth:`~Actuators.as_dict`
    (as logged in ``config["settings"]["actuators"]``). Reads ``tau_u_cmd``,
    ``tau_r_cmd``, else ``tau_u``, ``tau_r`` (a harness without actuators:
    commanded = applied).
    """
    act = actuators if isinstance(actuators, Actuators) else Actuators.from_dict(actuators)
    out = {}
    for ch, limit in (("u", act.tau_u_max), ("r", act.tau_r_max)):
        col = f"tau_{ch}_cmd" if f"tau_{ch}_cmd" in trace else f"tau_{ch}"
        out[f"sat_frac_{ch}"] = saturation_fraction(trace["t"], trace[col], limit)
    return out


def saturation_fraction_from_stats(sat_n: float, t_end: float, control_period: float) -> float:
    """``sat_n / K``, ``K = round(t_end / T_c)`` control steps that advanced the run (NaN if none)."""
    K = int(round(t_end / control_period))
    return float(sat_n) / K if K > 0 else math.nan
