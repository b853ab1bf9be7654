"""``bench run`` writes its metrics table without pandas (issue 18: pandas' import was a third of the paper
matrix's process): the hand-written ``metrics.csv`` must be byte for byte what ``DataFrame.to_csv`` writes, and
``metrics.parquet`` must read back as the same frame. pandas is the oracle here."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from bench.logs.results import FLOAT_FORMAT, _column_kind, write_metrics, write_metrics_rows

COLUMNS = ["controller", "case", "t_end", "iae", "count", "flag", "message", "absent"]


def _rows() -> list[dict]:
    return [
        {"controller": "smc", "case": "line", "t_end": 30, "iae": 1.0 / 3.0, "count": 3, "flag": True,
         "message": "", "absent": None},
        {"controller": "lqr, tuned", "case": 'say "hi"', "t_end": 12.5, "iae": math.nan, "count": 4,
         "flag": np.bool_(False), "message": "two\nlines", "absent": None},
        {"controller": "los", "case": "circle", "t_end": np.float64(1e-7), "iae": math.inf, "count": -2,
         "flag": False, "message": None},  # "absent" missing: NaN, as pandas fills it
        {"controller": "b", "case": "offset-line", "t_end": -0.0, "iae": np.float64(123456789.123), "count": 0,
         "flag": True, "message": "a;b c", "absent": None},
    ]


def test_the_csv_is_byte_for_byte_what_pandas_writes_and_the_parquet_reads_back_equal(tmp_path):
    rows = _rows()
    write_metrics(pd.DataFrame(rows, columns=COLUMNS), tmp_path / "pandas")
    write_metrics_rows(COLUMNS, rows, tmp_path / "rows")
    ours, theirs = (tmp_path / "rows" / "metrics.csv").read_bytes(), (tmp_path / "pandas" / "metrics.csv").read_bytes()
    assert ours == theirs, (ours, theirs)
    a, b = pd.read_parquet(tmp_path / "pandas" / "metrics.parquet"), pd.read_parquet(tmp_path / "rows" / "metrics.parquet")
    pd.testing.assert_frame_equal(a.drop(columns="absent"), b.drop(columns="absent"))
    assert a["absent"].isna().all() and b["absent"].isna().all()


def test_the_column_kinds_are_the_dtypes_pandas_infers():
    cases = {"float": [1, 2.5, None], "int": [1, np.int64(2)], "bool": [True, np.bool_(False)],
             "str": ["a", None], "object": ["a", 1.0]}
    for kind, values in cases.items():
        assert _column_kind(values) == kind, (kind, values)
        dtype = pd.DataFrame({"c": values})["c"].dtype
        expected = {"float": "float64", "int": "int64", "bool": "bool", "object": "object"}.get(kind)
        if expected:
            assert str(dtype) == expected, (kind, dtype)
    assert FLOAT_FORMAT % 0.1 == "0.1"


def test_a_mixed_column_goes_through_pandas_as_before(tmp_path):
    rows = [{"a": True, "b": 1.0}, {"a": None, "b": 2.0}]  # "a" is an object column for pandas
    write_metrics(pd.DataFrame(rows, columns=["a", "b"]), tmp_path / "pandas")
    write_metrics_rows(["a", "b"], rows, tmp_path / "rows")
    assert (tmp_path / "rows" / "metrics.csv").read_bytes() == (tmp_path / "pandas" / "metrics.csv").read_bytes()


@pytest.mark.parametrize("module", ["bench.cli.run", "bench.studies.matrix"])
def test_bench_run_does_not_import_pandas_or_scipy_before_it_runs(module):
    code = (f"import sys, {module}; print(sorted(m for m in ('pandas', 'scipy', 'numba', 'matplotlib') "
            "if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]", out


def test_a_trace_file_is_byte_for_byte_what_pa_table_writes(tmp_path):
    import pyarrow as pa
    import pyarrow.parquet as pq

    from bench.logs.traces import META_KEY, _metadata, read_trace, write_trace
    from bench.sim.harness import RunResult

    rng = np.random.default_rng(3)
    wide = rng.normal(size=(7, 2))
    trace = {"t": np.arange(7) * 0.01, "x": wide[:, 0], "y": np.array([1.0, np.nan, np.inf, -0.0, 2, 3, 4]),
             "psi": list(range(7))}  # a strided view, NaN/inf/-0, a list of ints: all stored as float64
    r = RunResult("smc", "line", "none", "ok", "", 0.06, trace, {"n": 1.0})
    path = write_trace(r, tmp_path / "new")
    old = tmp_path / "old.parquet"
    pq.write_table(pa.table({k: np.asarray(v, dtype=float) for k, v in trace.items()},
                            metadata={META_KEY: _metadata(r)}), old, compression="zstd", use_dictionary=False)
    assert path.read_bytes() == old.read_bytes()
    df, meta = read_trace(path)
    assert meta["status"] == "ok" and np.array_equal(df["y"].to_numpy(), trace["y"], equal_nan=True)
