"""The trace file contract: ``DIR/<controller>/<case>/<disturbance>/trace.parquet``.

Columns (SI units): ``t`` (s), ``x, y`` (m), ``psi`` (rad), ``u, v`` (m/s), ``r``
(rad/s), ``tau_u`` (N), ``tau_r`` (N m), ``x_d, y_d`` (m), ``d_1`` (m/s^2),
``d_2`` (rad/s^2), then the law's internals (for the SMC laws ``u_d, v_d, e_u,
e_v`` in m/s, ``S_1`` in m/s, ``S_2`` in m/s^2, ``b`` in m/(s kg m^2)). One row
per logged sample (100 Hz by default) up to the run's end time.

Parquet key-value metadata, key ``auv_bench``: JSON with ``status``,
``message``, ``t_end``, ``control_stats``, ``config`` (controller gains and
model, case, disturbance, plant parameters, simulation settings) and
``units``.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from typing import TYPE_CHECKING

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from bench.logs.atomic import atomic_path
from bench.sim.harness import TRACE_UNITS, RunResult

if TYPE_CHECKING:  # pandas is imported where a DataFrame is made: `bench run` writes its traces without it
    import pandas as pd

__all__ = ["META_KEY", "read_trace", "run_dir", "run_summary", "stored_pair", "trace_frame", "write_trace"]

META_KEY = b"auv_bench"
TRACE_NAME = "trace.parquet"


def run_dir(out: str | Path, controller: str, case: str, disturbance: str) -> Path:
    return Path(out) / controller / case / disturbance


def run_summary(result: RunResult, controller_units: dict[str, str] | None = None) -> dict[str, Any]:
    """The JSON-able description of a run stored beside its trace."""
    units = dict(TRACE_UNITS) | dict(result.units) | dict(controller_units or {})
    return {
        "controller": result.controller,
        "case": result.case,
        "disturbance": result.disturbance,
        "status": result.status,
        "message": result.message,
        "t_end": result.t_end,
        "control_stats": result.control_stats,
        "config": result.config,
        "units": {k: units.get(k, "") for k in result.trace},
    }


def _metadata(result: RunResult, controller_units: dict[str, str] | None = None) -> bytes:
    """The trace file's ``auv_bench`` metadata: :func:`run_summary` as JSON."""
    return json.dumps(run_summary(result, controller_units), sort_keys=True, default=float).encode()


def stored_pair(result: RunResult, controller_units: dict[str, str] | None = None) -> tuple[dict[str, np.ndarray],
                                                                                             dict[str, Any]]:
    """The ``(trace, summary)`` :func:`read_trace` will give back for this run, from memory.

    The columns as the float arrays the file stores, the summary through the
    same JSON encoding (lists for tuples, floats for numpy scalars), so what
    is computed from it (the figures) equals what is computed from the file.
    """
    return ({k: np.asarray(v, dtype=float) for k, v in result.trace.items()},
            json.loads(_metadata(result, controller_units)))


def trace_frame(result: RunResult) -> pd.DataFrame:
    import pandas as pd

    return pd.DataFrame({k: np.asarray(v, dtype=float) for k, v in result.trace.items()})


def write_trace(result: RunResult, out: str | Path, controller_units: dict[str, str] | None = None) -> Path:
    """Write the run's trace atomically; returns the final path."""
    path = run_dir(out, result.controller, result.case, result.disturbance) / TRACE_NAME
    columns = {k: np.ascontiguousarray(v, dtype=float) for k, v in result.trace.items()}  # trace_frame's columns
    # float64 arrays over the numpy buffers (NaN a value, not a null: as pa.table(columns) builds them), without
    # pa.array's check for pandas objects, which imports pandas (a third of a small `bench run`'s time)
    arrays = [pa.Array.from_buffers(pa.float64(), len(a), [None, pa.py_buffer(a)]) for a in columns.values()]
    table = pa.Table.from_arrays(arrays, names=list(columns), metadata={META_KEY: _metadata(result, controller_units)})
    with atomic_path(path) as tmp:  # no dictionary pages: float columns of distinct values (half the time, smaller)
        pq.write_table(table, tmp, compression="zstd", use_dictionary=False)
    return path


def read_trace(path: str | Path) -> tuple[pd.DataFrame, dict[str, Any]]:
    """Read a trace back: the DataFrame and its metadata dictionary."""
    table = pq.read_table(path)
    meta = json.loads((table.schema.metadata or {}).get(META_KEY, b"{}"))
    return table.to_pandas(), meta
