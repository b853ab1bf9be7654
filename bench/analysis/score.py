"""The leaderboard's per-run score and run marks: pure functions of a metrics table (issue 19, section 3).

``mission_score(metrics, tube)``, per run (m, lower is better):

    score = min(path_ct_rms_error, tube)   if the run ended ``ok`` and acquired the path
            tube                           otherwise (stopped early, never acquired, no path metric)

``path_ct_rms_error`` is the RMS distance to the reference *path* over the whole
mission after the acquisition (:mod:`bench.analysis.path`): turns included,
the approach excluded. The acquisition itself was decided in the metrics' tube
(``run_metrics(tube=...)``, 1 m by default); ``tube`` here is the cap. A
leaderboard that compares tubes (0.5, 1, 2 m) therefore caps at each tube on
the acquisition of the tube its metrics were computed with, unless it
recomputes the metrics per tube.

``beyond_limit_marks(metrics)``: the mark a table puts beside a run whose
*command* exceeds an actuator's limit more than half of the time
(``cmd_beyond_limit_u`` or ``cmd_beyond_limit_r`` > :data:`BEYOND_LIMIT_SHARE`):
the law then asks for what the vehicle cannot give, and its errors are those
of the saturated actuators, not of its design.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["BEYOND_LIMIT_MARK", "BEYOND_LIMIT_SHARE", "beyond_limit_marks", "beyond_limit_runs", "mission_score"]

#: A run is marked when its command exceeds a limit for more than this share of its control steps.
BEYOND_LIMIT_SHARE = 0.5
#: The mark (a table's footnote says what it means).
BEYOND_LIMIT_MARK = "\u2020"


def _column(metrics, name: str) -> np.ndarray:
    if name not in metrics:
        raise ValueError(f"metrics: column '{name}' missing, expected the columns of "
                         f"bench.analysis.metrics.METRIC_COLUMNS")
    return np.asarray(metrics[name])


def mission_score(metrics, tube: float) -> np.ndarray:
    """The capped whole-mission score of each row of ``metrics`` (m; module docstring), shape ``(len(metrics),)``.

    ``metrics``: a DataFrame (or mapping of columns) with ``status``, ``acquisition_time`` and
    ``path_ct_rms_error``; ``tube`` (m) a positive finite number.
    """
    if isinstance(tube, bool) or not isinstance(tube, (int, float, np.floating)) or not (
            math.isfinite(tube) and tube > 0):
        raise ValueError(f"tube: found {tube!r}, expected a positive number (m)")
    ok = _column(metrics, "status").astype(str) == "ok"
    acq = np.isfinite(_column(metrics, "acquisition_time").astype(float))
    ct = _column(metrics, "path_ct_rms_error").astype(float)
    with np.errstate(invalid="ignore"):
        scored = ok & acq & np.isfinite(ct)
        return np.where(scored, np.minimum(ct, float(tube)), float(tube))


def beyond_limit_runs(metrics, share: float = BEYOND_LIMIT_SHARE) -> np.ndarray:
    """True for the rows whose command exceeds a limit on more than ``share`` of the control steps
    (``cmd_beyond_limit_u`` or ``cmd_beyond_limit_r``; NaN counts as not beyond)."""
    u = _column(metrics, "cmd_beyond_limit_u").astype(float)
    r = _column(metrics, "cmd_beyond_limit_r").astype(float)
    with np.errstate(invalid="ignore"):
        return (u > share) | (r > share)


def beyond_limit_marks(metrics, share: float = BEYOND_LIMIT_SHARE) -> np.ndarray:
    """:data:`BEYOND_LIMIT_MARK` for the rows of :func:`beyond_limit_runs`, ``""`` for the others."""
    return np.where(beyond_limit_runs(metrics, share), BEYOND_LIMIT_MARK, "")
