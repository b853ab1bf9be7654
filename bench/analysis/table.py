"""The metrics table: one row per run, from ``(trace, summary)`` pairs.

Pure: the pairs come from memory right after a run or from a results folder
read back (:func:`bench.logs.results.load_runs`); the same function builds
both, so ``bench report`` regenerates exactly what ``bench run`` wrote.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np
import pandas as pd

from bench.analysis.metrics import IDENTITY_COLUMNS, METRIC_COLUMNS, run_metrics
from bench.control import Information

__all__ = ["NOTE_COLUMNS", "TABLE_IDENTITY", "metrics_table", "run_information", "run_warnings"]


#: Text columns after the metrics: ``warnings``, the run's reference-feasibility (and
#: unsupported-setting) warnings joined by "; " (empty when none or not recorded).
NOTE_COLUMNS = ("warnings",)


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
                  ss_window: float = 10.0) -> pd.DataFrame:
    """One row per run: :data:`TABLE_IDENTITY`, :data:`bench.analysis.metrics.METRIC_COLUMNS`, then
    :data:`NOTE_COLUMNS`."""
    rows = []
    for trace, summary in runs:
        duration = summary["config"]["settings"]["duration"]
        row = {k: summary[k] for k in IDENTITY_COLUMNS}
        row["information"] = run_information(summary)
        row |= run_metrics(trace, summary["control_stats"], summary["status"], duration, band, ss_window)
        row["warnings"] = run_warnings(summary)
        rows.append(row)
    df = pd.DataFrame(rows, columns=[*TABLE_IDENTITY, *METRIC_COLUMNS, *NOTE_COLUMNS])
    return df.sort_values(["controller", "case", "disturbance"], kind="stable").reset_index(drop=True)
