"""Per-run metrics, pure functions of a run's trace and control-grid statistics.

Every metric is defined once, with its formula and unit, in
``datasets/README.md`` (section "Metrics"). Summary:

``e(t) = sqrt((x - x_d)^2 + (y - y_d)^2)`` (m), the position error, on the
logged grid (100 Hz by default); integrals by the trapezoidal rule over
``[0, t_end]``.

=================  =========================================  ===========
column             formula                                    unit
=================  =========================================  ===========
iae                int |e| dt                                 m s
ise                int e^2 dt                                 m^2 s
itae               int t |e| dt                               m s^2
rms_error          sqrt(ise / t_end)                          m
max_error          max e                                      m
settling_time      first t with e <= band for all later t     s
ss_rms_error       RMS of e over the last ss_window s         m
ss_max_error       max of e over the last ss_window s         m
ss_max_abs_r       max |r| over the last ss_window s          rad/s
effort_u, effort_r int tau^2 dt on the control grid           N^2 s, N^2 m^2 s
peak_tau_u, _r     max |tau| on the control grid              N, N m
tv_tau_u, _r       sum |tau[k+1] - tau[k]| on the control grid N, N m
sat_frac_u, _r     sat_n / K: fraction of the control steps   1
                   with |tau_cmd[k]| > tau_max
cmd_beyond_limit_u sat_n / K, the same share under the name  1
  , _r             the tables read (the COMMAND beyond the
                   actuator's limit; 0 with no limit)
=================  =========================================  ===========

``tau[k]`` is the *commanded* control of control step ``k`` (``tau_*_cmd``; the
applied one with ideal actuators), ``K`` the control steps that advanced the run
(``control_stats["control_steps"]``) and ``sat_n`` the ones among them whose
command exceeded the actuator's magnitude limit (``control_stats["sat_n_u"]``,
``["sat_n_r"]``; 0 with no limit).

The band is 0.05 m and the steady-state window the last 10 s by default.
Steady-state metrics and the settling time are NaN for a run that did not
reach its full duration (status other than ``ok``).

The field's metrics (issue 13), in the reference's *path frame*: at each
logged sample the path angle ``gamma_p = atan2(y_d', x_d')`` and

    e_s =  cos(gamma_p) (x - x_d) + sin(gamma_p) (y - y_d)     along-track error (m)
    e_n = -sin(gamma_p) (x - x_d) + cos(gamma_p) (y - y_d)     cross-track error (m, starboard positive)

(``x`` north, ``y`` east, NED: heading north, ``e_n > 0`` is a vehicle east of
the reference, to starboard of the path. The paper's x-y plots, ``x`` right and
``y`` up, show the NED plane mirrored (seen from below): there the same side
appears on the left of the direction of travel.)

=========================  ================================================  ==========
column                     formula                                           unit
=========================  ================================================  ==========
ct_rms_error, ct_max_error RMS, max of |e_n| over the logged samples         m
at_rms_error, at_max_error RMS, max of |e_s| over the logged samples         m
ss_ct_rms_error, _max      the same over the last ss_window s                m
ss_at_rms_error, _max      the same over the last ss_window s                m
ss_heading_misalignment    mean of 1 - cos(psi - gamma_p), last ss_window s  1
smooth_u, smooth_r         tv_tau_* / t_end: mean |increment| of the command  N/s, N m/s
                           per second
success                    1 if the run finished (status ok, full length)    1
                           and e <= tube (default 1 m) over the last
                           ss_window s (its settling allowance), else 0
compute_time_median, _max  wall time of the law per control step at which   s
                           it was evaluated, per run (numpy loop: the batch
                           call's time over the runs in it; NaN for laws
                           run by the compiled loop, whose ~100 ns per step
                           no per-step clock resolves: ``bench perf``)
=========================  ================================================  ==========

The whole-mission columns (:data:`bench.analysis.path.PATH_COLUMNS`: the
distance to the reference *path* after the acquisition, the lag along it, the
time in the tube, the propulsion energy, the navigation error) need the trace:
:func:`trace_metrics` returns them with these; :data:`TABLE_METRIC_COLUMNS`
is every column of ``metrics.csv``.

In the trace-based path ``gamma_p`` comes from the logged reference by
second-order finite differences (:func:`numpy.gradient`); the engine's online
accumulators use the reference's exact derivative: the two agree to the
finite difference's error (relative ~1e-5 at 100 Hz on the circle).
"""

from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np

from bench.analysis.path import PATH_COLUMNS, PATH_UNITS, mission_metrics
from bench.scenarios.operation import Actuators

__all__ = ["METRIC_COLUMNS", "METRIC_UNITS", "IDENTITY_COLUMNS", "PATH_COLUMNS", "PATH_FRAME_COLUMNS", "SUCCESS_TUBE",
           "TABLE_METRIC_COLUMNS", "control_metrics", "finish_metrics", "first_time_within", "path_errors",
           "position_error", "run_metrics", "saturation_fraction", "saturation_fraction_from_stats",
           "saturation_fractions", "trace_metrics", "trapezoid"]

IDENTITY_COLUMNS = ("controller", "case", "disturbance", "status", "message", "t_end")
METRIC_COLUMNS = (
    "iae", "ise", "itae", "rms_error", "max_error", "settling_time", "ss_rms_error", "ss_max_error",
    "ss_max_abs_r", "effort_u", "effort_r", "peak_tau_u", "peak_tau_r", "tv_tau_u", "tv_tau_r",
    "sat_frac_u", "sat_frac_r", "cmd_beyond_limit_u", "cmd_beyond_limit_r",
    "ct_rms_error", "ct_max_error", "at_rms_error", "at_max_error", "ss_ct_rms_error", "ss_ct_max_error",
    "ss_at_rms_error", "ss_at_max_error", "ss_heading_misalignment", "smooth_u", "smooth_r", "success",
    "compute_time_median", "compute_time_max",
)
METRIC_UNITS = {
    "t_end": "s", "iae": "m s", "ise": "m^2 s", "itae": "m s^2", "rms_error": "m", "max_error": "m",
    "settling_time": "s", "ss_rms_error": "m", "ss_max_error": "m", "ss_max_abs_r": "rad/s",
    "effort_u": "N^2 s", "effort_r": "N^2 m^2 s", "peak_tau_u": "N", "peak_tau_r": "N m",
    "tv_tau_u": "N", "tv_tau_r": "N m", "sat_frac_u": "1", "sat_frac_r": "1",
    "cmd_beyond_limit_u": "1", "cmd_beyond_limit_r": "1",
    "ct_rms_error": "m", "ct_max_error": "m", "at_rms_error": "m", "at_max_error": "m", "ss_ct_rms_error": "m",
    "ss_ct_max_error": "m", "ss_at_rms_error": "m", "ss_at_max_error": "m", "ss_heading_misalignment": "1",
    "smooth_u": "N/s", "smooth_r": "N m/s", "success": "1", "compute_time_median": "s", "compute_time_max": "s",
} | PATH_UNITS
#: Every metric column of ``metrics.csv``: :data:`METRIC_COLUMNS` (also accumulated online by the engine) and
#: the whole-mission columns of :mod:`bench.analysis.path` (from the trace).
TABLE_METRIC_COLUMNS = METRIC_COLUMNS + PATH_COLUMNS
#: The columns in the reference's path frame (their trace-based path differentiates the logged reference).
PATH_FRAME_COLUMNS = ("ct_rms_error", "ct_max_error", "at_rms_error", "at_max_error", "ss_ct_rms_error",
                      "ss_ct_max_error", "ss_at_rms_error", "ss_at_max_error", "ss_heading_misalignment")
#: The default tube of ``success`` (m).
SUCCESS_TUBE = 1.0
#: metric columns read from the control-grid statistics as they are
_CONTROL_STATS_METRICS = ("effort_u", "effort_r", "peak_tau_u", "peak_tau_r", "tv_tau_u", "tv_tau_r")


def trapezoid(y: np.ndarray, t: np.ndarray) -> float:
    if len(t) < 2:
        return 0.0
    return float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(t)))


def position_error(trace: Mapping[str, np.ndarray]) -> np.ndarray:
    """Euclidean distance to the reference (m)."""
    col = lambda k: np.asarray(trace[k], dtype=float)  # noqa: E731
    return np.hypot(col("x") - col("x_d"), col("y") - col("y_d"))


def path_errors(trace: Mapping[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(e_s, e_n, gamma_p)``: along-track, cross-track error (m) and path angle (rad) at the logged samples.

    ``gamma_p = atan2(y_d', x_d')`` with the reference's velocity from the logged
    ``x_d, y_d`` by second-order differences (fewer than 3 samples: first order;
    one sample: 0).
    """
    col = lambda k: np.asarray(trace[k], dtype=float)  # noqa: E731
    t, xd, yd = col("t"), col("x_d"), col("y_d")
    if len(t) >= 3:
        vx, vy = np.gradient(xd, t, edge_order=2), np.gradient(yd, t, edge_order=2)
    elif len(t) == 2:
        vx, vy = np.gradient(xd, t), np.gradient(yd, t)
    else:
        vx, vy = np.zeros_like(t), np.zeros_like(t)
    gam = np.arctan2(vy, vx)
    c, s = np.cos(gam), np.sin(gam)
    dx, dy = col("x") - xd, col("y") - yd
    return c * dx + s * dy, -s * dx + c * dy, gam


def finish_metrics(out: dict[str, float], control_stats: Mapping[str, float], t_end: float,
                   tube: float = SUCCESS_TUBE, full: bool = True) -> dict[str, float]:
    """Add the columns that derive from others: smoothness, success, compute time (both paths share this)."""
    nan = math.nan
    for ch in ("u", "r"):
        tv = float(control_stats.get(f"tv_tau_{ch}", nan))
        out[f"smooth_{ch}"] = tv / t_end if t_end > 0 else nan
    ss_max = out.get("ss_max_error", nan)
    out["success"] = 1.0 if (full and ss_max <= tube) else 0.0
    out["compute_time_median"] = float(control_stats.get("compute_time_median", nan))
    out["compute_time_max"] = float(control_stats.get("compute_time_max", nan))
    return out


def first_time_within(t: np.ndarray, value: np.ndarray, band: float) -> float:
    """First time after which ``|value| <= band`` holds for every later sample; NaN if never."""
    outside = np.flatnonzero(~(np.abs(value) <= band))
    if len(outside) == 0:
        return float(t[0])
    k = outside[-1] + 1
    return float(t[k]) if k < len(t) else math.nan


def control_metrics(control_stats: Mapping[str, float]) -> dict[str, float]:
    """The metric columns that come from the control-grid statistics (NaN for a missing statistic).

    ``sat_frac_* = sat_n_* / control_steps``: NaN when the run advanced no control
    step, or for statistics written before the counters existed.
    """
    nan = math.nan
    out = {key: float(control_stats.get(key, nan)) for key in _CONTROL_STATS_METRICS}
    K = float(control_stats.get("control_steps", nan))
    for ch in ("u", "r"):
        out[f"sat_frac_{ch}"] = float(control_stats.get(f"sat_n_{ch}", nan)) / K if K > 0 else nan
        out[f"cmd_beyond_limit_{ch}"] = out[f"sat_frac_{ch}"]
    return out


def run_metrics(
    trace: Mapping[str, np.ndarray],
    control_stats: Mapping[str, float],
    status: str,
    duration: float,
    band: float = 0.05,
    ss_window: float = 10.0,
    tube: float = SUCCESS_TUBE,
) -> dict[str, Any]:
    """The metric columns of one run (see the module docstring); ``tube`` (m) of ``success``."""
    t = np.asarray(trace["t"], dtype=float)
    e = position_error(trace)
    t_end = float(t[-1]) if len(t) else 0.0
    finite = np.isfinite(e)
    tf, ef = t[finite], e[finite]
    with np.errstate(over="ignore"):  # a diverged run's error can square past float range: inf is its ISE
        ise = trapezoid(ef * ef, tf)
    full = status == "ok" and t_end >= duration - 1e-9
    ss = finite & (t >= duration - ss_window - 1e-9)
    nan = math.nan
    out = {
        "iae": trapezoid(ef, tf),
        "ise": ise,
        "itae": trapezoid(tf * ef, tf),
        "rms_error": math.sqrt(ise / t_end) if t_end > 0 else nan,
        "max_error": float(ef.max()) if len(ef) else nan,
        "settling_time": first_time_within(t, e, band) if full else nan,
        "ss_rms_error": float(np.sqrt(np.mean(e[ss] ** 2))) if full and ss.any() else nan,
        "ss_max_error": float(e[ss].max()) if full and ss.any() else nan,
        "ss_max_abs_r": float(np.abs(np.asarray(trace["r"])[ss]).max()) if full and ss.any() else nan,
    }
    out |= control_metrics(control_stats)
    e_s, e_n, gam = path_errors(trace)
    fin_n, fin_s = np.isfinite(e_n) & finite, np.isfinite(e_s) & finite

    def rms(v):  # inf where a diverged run's error squares past float range
        with np.errstate(over="ignore"):
            return float(np.sqrt(np.mean(v * v))) if len(v) else nan

    mx = lambda v: float(np.abs(v).max()) if len(v) else nan  # noqa: E731
    out["ct_rms_error"], out["ct_max_error"] = rms(e_n[fin_n]), mx(e_n[fin_n])
    out["at_rms_error"], out["at_max_error"] = rms(e_s[fin_s]), mx(e_s[fin_s])
    steady = full and ss.any()
    out["ss_ct_rms_error"] = rms(e_n[ss]) if steady else nan
    out["ss_ct_max_error"] = mx(e_n[ss]) if steady else nan
    out["ss_at_rms_error"] = rms(e_s[ss]) if steady else nan
    out["ss_at_max_error"] = mx(e_s[ss]) if steady else nan
    psi = np.asarray(trace["psi"], dtype=float)
    out["ss_heading_misalignment"] = float(np.mean(1.0 - np.cos(psi[ss] - gam[ss]))) if steady else nan
    return finish_metrics(out, control_stats, t_end, tube, full)


def trace_metrics(
    trace: Mapping[str, np.ndarray],
    control_stats: Mapping[str, float],
    status: str,
    duration: float,
    band: float = 0.05,
    ss_window: float = 10.0,
    tube: float = SUCCESS_TUBE,
    current: tuple[float, float] = (0.0, 0.0),
) -> dict[str, Any]:
    """Every column of :data:`TABLE_METRIC_COLUMNS`: :func:`run_metrics` and
    :func:`bench.analysis.path.mission_metrics` (the acquisition in the same ``tube``, m; ``current`` (m/s,
    earth frame) for the energy when the trace logs none)."""
    out = run_metrics(trace, control_stats, status, duration, band, ss_window, tube)
    return out | mission_metrics(trace, duration, tube, current)


# ---------------------------------------------------------------------------
# fraction of time in saturation (see bench.sim.actuators)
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
