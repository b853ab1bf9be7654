"""Whole-mission metrics in the reference's *path* (issue 19, section 3): pure functions of a run's trace.

The position errors of :mod:`bench.analysis.metrics` are taken from the
reference *point* ``(x_d(t), y_d(t))``: a vehicle on a loiter circle but 10 deg
behind reads 0.23 m of "cross-track" error there. The metrics here measure the
distance to the reference *path*, the curve the reference point draws, and
the time the vehicle is behind along it. Every definition and unit is in
``datasets/README.md`` (section "Whole-mission metrics"); in short:

**Projection** (:func:`project_on_path`). The path is the logged reference
``(x_d, y_d)`` at the trace's samples, joined by straight segments (on a
circle of radius ``R`` logged every ``ds`` m a chord departs from the arc by
``ds^2 / (8 R)``: 1.3e-5 m for the paper's circle at 100 Hz, 5e-5 m for the
loiter at 20 Hz); the first segment extends backwards and the last forwards
as half-lines (a vehicle behind the start of a line is measured to the line,
not to its first point). At each sample ``t_k`` the vehicle ``p_k`` is
projected on the closest point of the path *within a window around the
reference time*: the segments whose times lie within ``window`` s of ``t_k``
(default 10 s) and that are reached from the reference point ``p_d(t_k)``
along the path with the path's tangent turning by at most ``max_turn``
(default pi rad, half a turn) either way. The window is what removes the
ambiguities of a closest-point projection: a figure eight's crossing is passed
twice 270 deg of turning apart, so the other pass is never a candidate; a
circle's centre is equidistant from every point of the circle (the distance
``R`` is then right whichever point is taken; only ``along_track_lag`` is
arbitrary there); a straight leg has no turning, and the 10 s bound keeps
the cost linear in the run length. A vehicle more than ``window`` s behind (or
ahead of) its reference is measured to the window's end: falling that far
behind reads as distance from the path.

From the closest point ``c_k`` (on the segment ``j`` of direction ``gamma``,
at the interpolated path time ``tau_k``):

* ``e_ct,k = sign(-sin(gamma) (x_k - c_x) + cos(gamma) (y_k - c_y)) |p_k - c_k|``
  (m): the signed cross-track distance, **positive to starboard** of the path
  in the NED frame (``x`` north, ``y`` east: heading north, starboard is east);
* ``lag_k = t_k - tau_k`` (s): how long ago the reference passed the vehicle's
  point of the path (positive: behind).

**Acquisition** (:func:`acquisition_time`): the first sample ``t_a`` from which
``|e_ct| <= tube`` holds for every sample of ``[t_a, t_a + hold)`` (``hold``
5 s; each sample held to the next), the hold ending within the run; NaN if
never. The scored window is
``[t_a, t_end]``.

Columns (:data:`PATH_COLUMNS`): ``path_ct_rms_error``, ``path_ct_max_error``
(RMS and max of ``|e_ct|`` over the scored window), ``along_track_lag`` (mean
``lag_k`` over it), ``acquisition_time``, ``tube_fraction`` (the time inside the
tube over ``[t_a, T]``, ``T`` the planned duration, each row held to the next:
time a run did not reach counts as outside), ``energy`` (J, ``int T_p u_r
dt``: the propeller's thrust, else the applied surge force, times the surge
through the water), ``rms_tau_u_applied``, ``rms_tau_r_applied`` (N, N m: the RMS
over ``[0, t_end]`` of the *applied* surge force and yaw moment, the trace's
``tau_u``, ``tau_r``, where the control-grid ``effort_*`` are the command's),
``nav_error_rms``, ``nav_error_max`` (of a trace's
``nav_error`` column, NaN without one).
"""

from __future__ import annotations

import math
import os
import sys
from collections.abc import Mapping
from typing import Any

import numpy as np

__all__ = ["ACQUIRE_HOLD", "PATH_COLUMNS", "PATH_MAX_TURN", "PATH_UNITS", "PATH_WINDOW", "acquisition_time",
           "config_current", "mission_metrics", "project_on_path", "propulsion_energy", "tube_fraction"]

#: s: the projection's window around the reference time (module docstring).
PATH_WINDOW = 10.0
#: rad: the most the path's tangent may turn between the reference point and a candidate point.
PATH_MAX_TURN = math.pi
#: s: how long the vehicle must stay in the tube for the first entry to count as the acquisition.
ACQUIRE_HOLD = 5.0
#: s: spacing of the coarse pass of the projection (a locator; the answer comes from the fine segments).
_COARSE_STEP = 1.0
#: samples per block of the vectorised projection (bounds its memory whatever the run length): 512 keeps each
#: (block x candidates) temporary (0.2 MB) in the CPU's cache; 2.7x faster than 4,096 on a 30 s run, same bits
_BLOCK = 512

PATH_COLUMNS = ("path_ct_rms_error", "path_ct_max_error", "along_track_lag", "acquisition_time", "tube_fraction",
                "energy", "rms_tau_u_applied", "rms_tau_r_applied", "nav_error_rms", "nav_error_max")
PATH_UNITS = {"path_ct_rms_error": "m", "path_ct_max_error": "m", "along_track_lag": "s", "acquisition_time": "s",
              "tube_fraction": "1", "energy": "J", "rms_tau_u_applied": "N", "rms_tau_r_applied": "N m",
              "nav_error_rms": "m", "nav_error_max": "m"}


class _Segments:
    """The segments ``p[i] -> p[i+1]`` of a polyline, with what the distance to them needs, per segment: the
    direction ``s``, ``1 / |s|^2`` (0 for a zero-length segment: its point) and the bounds of the closest
    point's parameter (``[0, 1]``; the first segment open before its start, the last beyond its end)."""

    def __init__(self, x, y):
        self.x, self.y = x[:-1], y[:-1]
        self.sx, self.sy = np.diff(x), np.diff(y)
        L2 = self.sx * self.sx + self.sy * self.sy
        self.inv = np.divide(1.0, L2, out=np.zeros_like(L2), where=L2 > 0)
        self.lo, self.hi = np.zeros(len(L2)), np.ones(len(L2))
        self.lo[0], self.hi[-1] = -np.inf, np.inf

    def rows(self) -> np.ndarray:
        """The per-segment values as rows ``x, y, sx, sy, inv, lo, hi`` (for :mod:`bench.analysis.path_search`)."""
        return np.stack([self.x, self.y, self.sx, self.sy, self.inv, self.lo, self.hi])

    def distance(self, px, py, j):
        """Squared distance of points ``(px, py)`` (broadcast against ``j``) to the segments ``j``, and the
        parameter ``u`` of the closest point."""
        ax, ay, sx, sy = self.x[j], self.y[j], self.sx[j], self.sy[j]
        dx, dy = px - ax, py - ay
        u = np.clip((dx * sx + dy * sy) * self.inv[j], self.lo[j], self.hi[j])
        dx -= u * sx
        dy -= u * sy
        return dx * dx + dy * dy, u


def _tangent_angle(px, py, tp) -> np.ndarray:
    """``atan2(y_d', x_d')`` at the path's samples (second-order differences); where it is undefined (a repeated
    time) the neighbours' value, by linear interpolation."""
    with np.errstate(divide="ignore", invalid="ignore"):
        ang = np.arctan2(np.gradient(py, tp), np.gradient(px, tp))
    bad = ~np.isfinite(ang)
    if bad.any():
        good = np.flatnonzero(~bad)
        ang[bad] = np.interp(np.flatnonzero(bad), good, ang[good]) if len(good) else 0.0
    return ang


def project_on_path(t, x, y, xd, yd, window: float = PATH_WINDOW,
                    max_turn: float = PATH_MAX_TURN) -> tuple[np.ndarray, np.ndarray]:
    """``(e_ct, tau)``: the signed cross-track distance (m, starboard positive) and the path time (s) of the
    closest point of the path within the window (module docstring), per sample; NaN where the sample is not
    finite. With fewer than two finite reference samples the path is a point: ``e_ct`` is the distance to it
    (sign +), ``tau`` its time.
    """
    t, x, y, xd, yd = (np.asarray(a, dtype=float) for a in (t, x, y, xd, yd))
    n = len(t)
    e_ct, tau = np.full(n, np.nan), np.full(n, np.nan)
    on = np.flatnonzero(np.isfinite(t) & np.isfinite(xd) & np.isfinite(yd))
    veh = np.flatnonzero(np.isfinite(t) & np.isfinite(x) & np.isfinite(y))
    if len(on) == 0 or len(veh) == 0:
        return e_ct, tau
    tp, px, py = t[on], xd[on], yd[on]
    P = len(tp)
    if P < 2:
        e_ct[veh] = np.hypot(x[veh] - px[0], y[veh] - py[0])
        tau[veh] = tp[0]
        return e_ct, tau
    theta = np.unwrap(_tangent_angle(px, py, tp))  # the path's tangent angle at its samples, continuous (rad)
    dtm = float(np.median(np.diff(tp)))
    m = max(1, int(round(_COARSE_STEP / dtm))) if dtm > 0 else 1
    g = np.arange(0, P, m)
    if g[-1] != P - 1:
        g = np.append(g, P - 1)
    G = len(g)  # coarse points; G - 1 coarse segments
    cw = int(math.ceil(window / (m * dtm))) + 1 if dtm > 0 else 1
    co = np.arange(-cw, cw + 1)
    tg, thg = tp[g], theta[g]  # the coarse points' time and tangent angle
    coarse, fine = _Segments(px[g], py[g]), _Segments(px, py)
    h = m // 4 + 3
    fo = np.arange(-h, h + 1)  # the fine segments about the closest point of the best coarse segment
    search = _compiled_search()
    if search is not None:  # the same passes, compiled (bench.analysis.path_search): the same numbers
        k = veh
        tk = t[k]
        th_k = theta[np.clip(np.searchsorted(tp, tk), 0, P - 1)]
        ic = np.clip(np.searchsorted(tg, tk, side="right") - 1, 0, G - 2)
        j, uj, d2 = search(tk, x[k], y[k], th_k, ic, tp, theta, g, tg, thg, coarse.rows(), fine.rows(),
                           float(window), float(max_turn), cw, h)
        _finish(e_ct, tau, k, j, uj, np.sqrt(d2), x, y, px, py, tp, theta)
        return e_ct, tau
    for start in range(0, len(veh), _BLOCK):
        k = veh[start:start + _BLOCK]
        tk, xk, yk = t[k], x[k][:, None], y[k][:, None]
        ref = np.clip(np.searchsorted(tp, tk), 0, P - 1)  # the reference point's sample
        th_k = theta[ref][:, None]
        # coarse pass: segments g[i] -> g[i+1] around the reference point, contiguous within the turn bound
        ic = np.clip(np.searchsorted(tg, tk, side="right") - 1, 0, G - 2)
        I = ic[:, None] + co[None, :]
        inside = (I >= 0) & (I <= G - 2)
        Ic = np.clip(I, 0, G - 2)
        th_a, th_b = thg[Ic], thg[Ic + 1]
        turn_ok = (np.abs(th_a - th_k) <= max_turn) & (np.abs(th_b - th_k) <= max_turn) & inside
        turn_ok[:, cw] = True  # the reference's own segment is always a candidate
        fwd = np.logical_and.accumulate(turn_ok[:, cw:], axis=1)
        bwd = np.logical_and.accumulate(turn_ok[:, cw::-1], axis=1)[:, ::-1]
        ok = np.concatenate([bwd[:, :-1], fwd], axis=1) & inside
        ok &= (tg[Ic + 1] >= tk[:, None] - window) & (tg[Ic] <= tk[:, None] + window)
        ok[:, cw] = True
        d2, uc = coarse.distance(xk, yk, Ic)
        rows = np.arange(len(k))
        col = np.argmin(np.where(ok, d2, np.inf), axis=1)
        best, ub = Ic[rows, col], uc[rows, col]
        # fine pass: the sampled segments about the closest point of the best coarse segment
        step = np.floor(np.clip(ub, 0.0, 1.0) * (g[best + 1] - g[best])).astype(np.int64)
        centre = np.clip(g[best] + step, 0, P - 2)
        J = centre[:, None] + fo[None, :]
        fin = (J >= 0) & (J <= P - 2)
        Jc = np.clip(J, 0, P - 2)
        f_ok = fin & (tp[Jc + 1] >= tk[:, None] - window) & (tp[Jc] <= tk[:, None] + window)
        f_ok &= (np.abs(theta[Jc] - th_k) <= max_turn) | (np.abs(theta[Jc + 1] - th_k) <= max_turn)
        f_ok[:, h] = True  # the segment under the coarse choice stays a candidate
        d2, u = fine.distance(xk, yk, Jc)
        col = np.argmin(np.where(f_ok, d2, np.inf), axis=1)
        _finish(e_ct, tau, k, Jc[rows, col], u[rows, col], np.sqrt(d2[rows, col]), x, y, px, py, tp, theta)
    return e_ct, tau


def _finish(e_ct, tau, k, j, uj, dist, x, y, px, py, tp, theta) -> None:
    """``e_ct[k]``, ``tau[k]`` from the closest points: on the fine segments ``j`` at ``uj``, ``dist`` away."""
    sx, sy = px[j + 1] - px[j], py[j + 1] - py[j]
    gam = np.where(sx * sx + sy * sy > 0, np.arctan2(sy, sx), theta[j])
    cx, cy = px[j] + uj * sx, py[j] + uj * sy
    side = -np.sin(gam) * (x[k] - cx) + np.cos(gam) * (y[k] - cy)
    e_ct[k] = np.where(side < 0, -dist, dist)
    tau[k] = tp[j] + uj * (tp[j + 1] - tp[j])


def _compiled_search():
    """:func:`bench.analysis.path_search.search` where numba is already loaded in this process (and
    ``AUV_BENCH_PATH_SEARCH`` is not ``numpy``), else None: the numpy passes."""
    if "numba" not in sys.modules or os.environ.get("AUV_BENCH_PATH_SEARCH") == "numpy":
        return None
    try:
        from bench.analysis.path_search import search
    except ImportError:  # pragma: no cover - numba is a dependency
        return None
    return search


def acquisition_time(t, e_ct, tube: float, hold: float = ACQUIRE_HOLD) -> float:
    """The first ``t_a`` such that ``|e_ct| <= tube`` at every sample of ``[t_a, t_a + hold)``, each sample held
    to the next, the hold ending within the trace (s); NaN if never. A non-finite sample is outside the tube."""
    t, e = np.asarray(t, dtype=float), np.asarray(e_ct, dtype=float)
    with np.errstate(invalid="ignore"):
        inside = np.abs(e) <= tube
    if not inside.any():
        return math.nan
    edges = np.diff(np.concatenate([[False], inside, [False]]).astype(np.int8))
    starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)  # runs of samples inside: [s, e)
    # each sample held to the next: a run lasts until the first sample outside (or the last sample)
    long_enough = t[np.minimum(stops, len(t) - 1)] - t[starts] >= hold - 1e-9
    return float(t[starts[long_enough][0]]) if long_enough.any() else math.nan


def tube_fraction(t, e_ct, tube: float, t_acq: float, duration: float) -> float:
    """The share of ``[t_acq, duration]`` spent with ``|e_ct| <= tube``, each sample held to the next (1); NaN
    when ``t_acq`` is NaN or the window is empty. Time after the trace's last sample counts as outside."""
    if not math.isfinite(t_acq) or duration - t_acq <= 0:
        return math.nan
    t, e = np.asarray(t, dtype=float), np.asarray(e_ct, dtype=float)
    with np.errstate(invalid="ignore"):
        inside = (np.abs(e[:-1]) <= tube) & (t[:-1] >= t_acq - 1e-9)
    w = np.diff(t)
    return float(np.clip(np.sum(w * inside) / (duration - t_acq), 0.0, 1.0))


def config_current(config: Mapping[str, Any] | None) -> tuple[float, float]:
    """The earth-frame current ``(c_x, c_y)`` (m/s) of a run's logged ``config`` (``config.disturbance.current``:
    ``speed (cos direction, sin direction)``, direction from north towards east); ``(0, 0)`` without one.

    A varying current (``gm_std > 0``) is represented by its mean: the trace does not log the realisation.
    """
    cur = (((config or {}).get("disturbance") or {}).get("current")) or {}
    speed = float(cur.get("speed", 0.0) or 0.0)
    direction = float(cur.get("direction", 0.0) or 0.0)
    return speed * math.cos(direction), speed * math.sin(direction)


def propulsion_energy(trace: Mapping[str, np.ndarray], current: tuple[float, float] = (0.0, 0.0)) -> float:
    """``int T_p u_r dt`` (J) over the trace, trapezoidal on the finite samples.

    ``T_p``: the applied propeller thrust (column ``thrust``, a plant behind an allocation such as
    ``remus-prestero``), else the applied surge force ``tau_u`` (the paper's 3-DOF plant, whose input is the
    surge force itself). ``u_r = u - (c_x cos psi + c_y sin psi)``: the surge through the water, the
    current from the trace's ``c_x``, ``c_y`` columns when it logs them, else ``current`` (m/s). Signed:
    thrust against the motion through the water (braking) subtracts. NaN without a thrust or force column.
    """
    col = "thrust" if "thrust" in trace else ("tau_u" if "tau_u" in trace else None)
    if col is None or "u" not in trace:
        return math.nan
    t = np.asarray(trace["t"], dtype=float)
    thrust, u = np.asarray(trace[col], dtype=float), np.asarray(trace["u"], dtype=float)
    if "c_x" in trace and "c_y" in trace:
        cx, cy = np.asarray(trace["c_x"], dtype=float), np.asarray(trace["c_y"], dtype=float)
    else:
        cx, cy = current
    if np.any(np.asarray(cx) != 0) or np.any(np.asarray(cy) != 0):
        psi = np.asarray(trace["psi"], dtype=float)
        u = u - (cx * np.cos(psi) + cy * np.sin(psi))
    p = thrust * u
    f = np.isfinite(p) & np.isfinite(t)
    tf, pf = t[f], p[f]
    return float(np.sum(0.5 * (pf[1:] + pf[:-1]) * np.diff(tf))) if len(tf) >= 2 else 0.0


def _rms_in_time(t: np.ndarray, values) -> float:
    """``sqrt(int v^2 dt / (t_end - t_0))`` by the trapezoidal rule over the finite samples; NaN without two."""
    if values is None:
        return math.nan
    v = np.asarray(values, dtype=float)
    f = np.isfinite(v) & np.isfinite(t)
    tf, vf = t[f], v[f]
    if len(tf) < 2 or tf[-1] <= tf[0]:
        return math.nan
    return float(math.sqrt(np.sum(0.5 * (vf[1:] ** 2 + vf[:-1] ** 2) * np.diff(tf)) / (tf[-1] - tf[0])))


def mission_metrics(trace: Mapping[str, np.ndarray], duration: float, tube: float = 1.0,
                    current: tuple[float, float] = (0.0, 0.0), window: float = PATH_WINDOW,
                    max_turn: float = PATH_MAX_TURN, hold: float = ACQUIRE_HOLD) -> dict[str, float]:
    """The columns of :data:`PATH_COLUMNS` for one run's trace (module docstring); ``tube`` (m), ``duration``
    (s, the planned run length), ``current`` (m/s, earth frame) for the energy when the trace has none."""
    nan = math.nan
    t = np.asarray(trace["t"], dtype=float)
    out = dict.fromkeys(PATH_COLUMNS, nan)
    if len(t):
        e_ct, tau = project_on_path(t, trace["x"], trace["y"], trace["x_d"], trace["y_d"], window, max_turn)
        t_a = acquisition_time(t, e_ct, tube, hold)
        out["acquisition_time"] = t_a
        if math.isfinite(t_a):
            w = (t >= t_a - 1e-9) & np.isfinite(e_ct)
            ew = np.abs(e_ct[w])
            out["path_ct_rms_error"] = float(np.sqrt(np.mean(ew * ew)))
            out["path_ct_max_error"] = float(ew.max())
            out["along_track_lag"] = float(np.mean(t[w] - tau[w]))
            out["tube_fraction"] = tube_fraction(t, e_ct, tube, t_a, duration)
        out["energy"] = propulsion_energy(trace, current)
        out["rms_tau_u_applied"] = _rms_in_time(t, trace.get("tau_u"))
        out["rms_tau_r_applied"] = _rms_in_time(t, trace.get("tau_r"))
    if "nav_error" in trace:
        ne = np.asarray(trace["nav_error"], dtype=float)
        ne = ne[np.isfinite(ne)]
        if len(ne):
            out["nav_error_rms"] = float(np.sqrt(np.mean(ne * ne)))
            out["nav_error_max"] = float(np.abs(ne).max())
    return out
