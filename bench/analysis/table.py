"""The metrics table: one row per run, from ``(trace, summary)`` pairs.

Pure: the pairs come from memory right after a run or from a results folder
read back (:func:`bench.logs.results.load_runs`); the same function builds
both, so ``bench report`` regenerates exactly what ``bench run`` wrote.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

from typing import TYPE_CHECKING

import numpy as np

from bench.analysis.metrics import IDENTITY_COLUMNS, SUCCESS_TUBE, TABLE_METRIC_COLUMNS, trace_metrics
from bench.analysis.path import config_current
from bench.analysis.score import BEYOND_LIMIT_SHARE
from bench.control import Information

if TYPE_CHECKING:  # pandas is imported where the DataFrame is made: `bench run` writes the table from its rows
    import pandas as pd

__all__ = ["NOTE_COLUMNS", "TABLE_IDENTITY", "beyond_limit", "metrics_rows", "metrics_table", "run_information",
           "run_warnings"]


#: Text columns after the metrics: ``beyond_limit``, the channels whose *command* exceeds the actuator's limit
#: on more than half of the control steps (``"u"``, ``"r"``, ``"u r"``; empty for none: :func:`beyond_limit`),
#: and ``warnings``, the run's reference-feasibility (and unsupported-setting) warnings joined by "; " (empty
#: when none or not recorded).
NOTE_COLUMNS = ("beyond_limit", "warnings")


def beyond_limit(row: Mapping[str, Any], share: float = BEYOND_LIMIT_SHARE) -> str:
    """``"u"``, ``"r"``, ``"u r"`` or ``""``: the channels whose ``cmd_beyond_limit_*`` exceeds ``share``."""
    out = []
    for ch in ("u", "r"):
        v = row.get(f"cmd_beyond_limit_{ch}")
        if isinstance(v, (int, float)) and v > share:
            out.append(ch)
    return " ".join(out)


#: The table's identity columns: :data:`bench.analysis.metrics.IDENTITY_COLUMNS` (read from the run's summary)
#: with ``information`` after ``controller``: the law's information contract as it was logged
#: (:func:`run_information`).
TABLE_IDENTITY = (IDENTITY_COLUMNS[0], "information", *IDENTITY_COLUMNS[1:])


def run_information(summary: Mapping[str, Any]) -> str:
    """The law's information contract as the run logged it (``config["controller"]["information"]``), compact:
    ``model=nominal velocity=ground current=unknown preview=0 s`` (:meth:`bench.control.Information.compact`);
    empty for a run logged before laws declared it."""
    logged = ((summary.get("config") or {}).get("controller") or {}).get("information")
    if not isinstance(logged, Mapping):
        return ""
    try:
        return Information.from_dict(logged).compact()
    except (TypeError, ValueError):
        return ""


def run_warnings(summary: Mapping[str, Any]) -> str:
    """The run's warnings (``summary["warnings"]``, else ``summary["config"]["warnings"]``) as one string."""
    w = summary.get("warnings")
    if w is None:
        w = (summary.get("config") or {}).get("warnings")
    if not w:
        return ""
    return w if isinstance(w, str) else "; ".join(str(x) for x in w)


def metrics_table(runs: Iterable[tuple[Mapping[str, np.ndarray], Mapping[str, Any]]], band: float = 0.05,
                  ss_window: float = 10.0, tube: float = SUCCESS_TUBE) -> pd.DataFrame:
    """One row per run: :data:`TABLE_IDENTITY`, :data:`bench.analysis.metrics.TABLE_METRIC_COLUMNS` (``tube``,
    m: of ``success`` and of the acquisition), then :data:`NOTE_COLUMNS`. The energy's current is the run's
    logged ``config.disturbance.current`` (:func:`bench.analysis.path.config_current`) when the trace logs none."""
    import pandas as pd

    columns, rows = metrics_rows(runs, band, ss_window, tube)
    return pd.DataFrame(rows, columns=columns).reset_index(drop=True)


def metrics_rows(runs: Iterable[tuple[Mapping[str, np.ndarray], Mapping[str, Any]]], band: float = 0.05,
                 ss_window: float = 10.0, tube: float = SUCCESS_TUBE) -> tuple[list[str], list[dict[str, Any]]]:
    """:func:`metrics_table` as its columns and its rows (dicts), sorted by controller, case, disturbance (a stable
    sort), without pandas (:func:`bench.logs.results.write_metrics_rows` writes them)."""
    rows = []
    for trace, summary in runs:
        config = summary["config"]
        duration = config["settings"]["duration"]
        row = {k: summary[k] for k in IDENTITY_COLUMNS}
        row["information"] = run_information(summary)
        row |= trace_metrics(trace, summary["control_stats"], summary["status"], duration, band, ss_window, tube,
                             config_current(config))
        row["beyond_limit"] = beyond_limit(row)
        row["warnings"] = run_warnings(summary)
        rows.append(row)
    rows.sort(key=lambda row: (row["controller"], row["case"], row["disturbance"]))  # stable, as before
    return [*TABLE_IDENTITY, *TABLE_METRIC_COLUMNS, *NOTE_COLUMNS], rows
