"""A results folder: traces in, metrics table out.

The metrics table is built by one function, :func:`metrics_table`, from runs
given as ``(trace, summary)`` pairs: from memory right after a run, or read
back from the folder's trace files by :func:`load_runs`, so ``bench report``
regenerates exactly what ``bench run`` wrote.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from bench.atomic import atomic_path
from bench.metrics import IDENTITY_COLUMNS, METRIC_COLUMNS, run_metrics
from bench.traces import TRACE_NAME, read_trace, run_dir

__all__ = ["NOTE_COLUMNS", "load_runs", "metrics_table", "read_metrics", "run_warnings", "sort_runs", "write_metrics"]

METRICS_CSV = "metrics.csv"
METRICS_PARQUET = "metrics.parquet"


#: Text columns after the metrics: ``warnings``, the run's reference-feasibility (and
#: unsupported-setting) warnings joined by "; " (empty when none or not recorded).
NOTE_COLUMNS = ("warnings",)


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
    """One row per run: identity columns, :data:`bench.metrics.METRIC_COLUMNS`, then :data:`NOTE_COLUMNS`."""
    rows = []
    for trace, summary in runs:
        duration = summary["config"]["settings"]["duration"]
        row = {k: summary[k] for k in IDENTITY_COLUMNS}
        row |= run_metrics(trace, summary["control_stats"], summary["status"], duration, band, ss_window)
        row["warnings"] = run_warnings(summary)
        rows.append(row)
    df = pd.DataFrame(rows, columns=[*IDENTITY_COLUMNS, *METRIC_COLUMNS, *NOTE_COLUMNS])
    return df.sort_values(["controller", "case", "disturbance"], kind="stable").reset_index(drop=True)


def write_metrics(df: pd.DataFrame, out: str | Path) -> tuple[Path, Path]:
    out = Path(out)
    csv, parquet = out / METRICS_CSV, out / METRICS_PARQUET
    with atomic_path(csv) as tmp:
        df.to_csv(tmp, index=False, float_format="%.10g")
    with atomic_path(parquet) as tmp:
        df.to_parquet(tmp, index=False)
    return csv, parquet


def read_metrics(out: str | Path) -> pd.DataFrame:
    return pd.read_parquet(Path(out) / METRICS_PARQUET)


def load_runs(out: str | Path) -> list[tuple[pd.DataFrame, dict[str, Any]]]:
    """Every ``<controller>/<case>/<disturbance>/trace.parquet`` under ``out``, sorted."""
    paths = sorted(Path(out).glob(f"*/*/*/{TRACE_NAME}"))
    return [read_trace(p) for p in paths]


def sort_runs(pairs: Iterable[tuple[Any, Mapping[str, Any]]]) -> list[tuple[Any, Mapping[str, Any]]]:
    """``(trace, summary)`` pairs in :func:`load_runs`' order (by their trace files' paths)."""
    key = lambda p: run_dir("", p[1]["controller"], p[1]["case"], p[1]["disturbance"]) / TRACE_NAME  # noqa: E731
    return sorted(pairs, key=key)
