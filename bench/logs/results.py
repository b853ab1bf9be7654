"""A results folder: its traces read back, its metrics table written and read.

The metrics table itself is built by one function,
:func:`bench.analysis.table.metrics_table`, from runs given as ``(trace,
summary)`` pairs: from memory right after a run, or read back from the
folder's trace files by :func:`load_runs`, so ``bench report`` regenerates
exactly what ``bench run`` wrote.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from typing import TYPE_CHECKING

from bench.logs.atomic import atomic_path
from bench.logs.traces import TRACE_NAME, run_dir

if TYPE_CHECKING:  # pandas is imported where a DataFrame is read or written: `bench run` writes without it
    import pandas as pd

__all__ = ["FLOAT_FORMAT", "METRICS_CSV", "METRICS_PARQUET", "load_runs", "read_metrics", "sort_runs", "write_metrics",
           "write_metrics_rows"]

METRICS_CSV = "metrics.csv"
METRICS_PARQUET = "metrics.parquet"


#: ``metrics.csv``'s number format (as ``DataFrame.to_csv(float_format=...)``)
FLOAT_FORMAT = "%.10g"


def write_metrics(df: pd.DataFrame, out: str | Path) -> tuple[Path, Path]:
    out = Path(out)
    csv, parquet = out / METRICS_CSV, out / METRICS_PARQUET
    with atomic_path(csv) as tmp:
        df.to_csv(tmp, index=False, float_format=FLOAT_FORMAT)
    with atomic_path(parquet) as tmp:
        df.to_parquet(tmp, index=False)
    return csv, parquet


def _column_kind(values: list) -> str:
    """The dtype pandas gives a column of Python values (``DataFrame(rows)``): ``float`` (numbers, None as NaN;
    all-int columns are ``int``), ``bool``, ``str`` (text, None as missing) or ``object`` (anything else)."""
    import numbers

    import numpy as np

    present = [v for v in values if v is not None]
    if present and all(isinstance(v, (bool, np.bool_)) for v in present):
        return "bool" if len(present) == len(values) else "object"
    if all(isinstance(v, numbers.Real) and not isinstance(v, (bool, np.bool_)) for v in present):
        ints = all(isinstance(v, numbers.Integral) for v in present)
        return "int" if ints and present and len(present) == len(values) else "float"
    if all(isinstance(v, str) for v in present):
        return "str"
    return "object"


def write_metrics_rows(columns: list[str], rows: list[Mapping[str, Any]], out: str | Path) -> tuple[Path, Path]:
    """:func:`write_metrics` of the table ``rows`` (dicts over ``columns``) without pandas (``bench run``'s path:
    pandas' import is a third of a small run's time): ``metrics.csv`` byte for byte as ``DataFrame.to_csv`` writes
    it (numbers in :data:`FLOAT_FORMAT`, NaN and missing text empty, minimal quoting), ``metrics.parquet``
    by pyarrow with the same column types (float64, int64, bool, string; NaN kept as NaN). A column pandas would
    hold as ``object`` (mixed types) goes through pandas, as before."""
    import csv as csv_module
    import math

    import pyarrow as pa
    import pyarrow.parquet as pq

    data = {c: [r.get(c) for r in rows] for c in columns}
    kinds = {c: _column_kind(v) for c, v in data.items()}
    if "object" in kinds.values() or len(set(columns)) != len(columns):
        import pandas as pd

        return write_metrics(pd.DataFrame(rows, columns=columns), out)

    def cell(v: Any, kind: str) -> str:
        if v is None or (kind == "float" and math.isnan(v)):
            return ""
        if kind == "float":
            return FLOAT_FORMAT % float(v)
        return str(bool(v)) if kind == "bool" else str(v)

    out = Path(out)
    csv_path, parquet = out / METRICS_CSV, out / METRICS_PARQUET
    with atomic_path(csv_path) as tmp:
        with open(tmp, "w", newline="", encoding="utf-8") as f:
            writer = csv_module.writer(f, lineterminator="\n")
            writer.writerow(columns)
            writer.writerows([cell(data[c][i], kinds[c]) for c in columns] for i in range(len(rows)))
    arrays = [_arrow_array(data[c], kinds[c]) for c in columns]
    with atomic_path(parquet) as tmp:
        pq.write_table(pa.Table.from_arrays(arrays, names=list(columns)), tmp)
    return csv_path, parquet


def _arrow_array(values: list, kind: str):
    """A pyarrow array of a column of :func:`_column_kind` ``kind`` (not ``object``), built over numpy buffers:
    ``pa.array`` checks its input for pandas objects, which imports pandas. Floats keep NaN (None becomes NaN, as
    in pandas); text keeps None as a null."""
    import numpy as np
    import pyarrow as pa

    n = len(values)
    if kind in ("float", "int"):
        a = np.array([np.nan if v is None else v for v in values], dtype=np.float64 if kind == "float" else np.int64)
        return pa.Array.from_buffers(pa.float64() if kind == "float" else pa.int64(), n, [None, pa.py_buffer(a)])
    if kind == "bool":
        bits = np.packbits(np.array(values, dtype=bool), bitorder="little")
        return pa.Array.from_buffers(pa.bool_(), n, [None, pa.py_buffer(bits)])
    encoded = [b"" if v is None else v.encode("utf-8") for v in values]
    offsets = np.zeros(n + 1, dtype=np.int32)
    np.cumsum([len(e) for e in encoded], out=offsets[1:])
    missing = np.array([v is None for v in values], dtype=bool)
    valid = pa.py_buffer(np.packbits(~missing, bitorder="little")) if missing.any() else None
    return pa.Array.from_buffers(pa.string(), n, [valid, pa.py_buffer(offsets), pa.py_buffer(b"".join(encoded))],
                                 null_count=int(missing.sum()))


def read_metrics(out: str | Path) -> pd.DataFrame:
    import pandas as pd

    return pd.read_parquet(Path(out) / METRICS_PARQUET)


def load_runs(out: str | Path, problems: list[str] | None = None) -> list[tuple[pd.DataFrame, dict[str, Any]]]:
    """Every ``<controller>/<case>/<disturbance>/trace.parquet`` under ``out``, sorted.

    An unreadable trace (truncated, not Parquet, without the run's metadata)
    adds one line naming the file to ``problems`` and the run counts as
    missing; without ``problems`` it raises that line as an :class:`~bench.errors.InputError`.
    """
    from bench.logs.folder import read_runs

    paths = sorted(Path(out).glob(f"*/*/*/{TRACE_NAME}"))
    return read_runs(paths, problems)


def sort_runs(pairs: Iterable[tuple[Any, Mapping[str, Any]]]) -> list[tuple[Any, Mapping[str, Any]]]:
    """``(trace, summary)`` pairs in :func:`load_runs`' order (by their trace files' paths)."""
    key = lambda p: run_dir("", p[1]["controller"], p[1]["case"], p[1]["disturbance"]) / TRACE_NAME  # noqa: E731
    return sorted(pairs, key=key)
