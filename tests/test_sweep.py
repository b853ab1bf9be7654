"""``bench sweep``: common random numbers, resume, dask == local, keep-traces, bad input."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from bench.studies import sweep as sw
from bench.cli import main
from bench.sim.harness import simulate
from bench.analysis.metrics import METRIC_COLUMNS, run_metrics

SMALL = """
id = "small"
controllers = ["smc", "smc-corrected"]
cases = ["line", "circle"]
disturbances = ["none", "sinusoidal"]
replicates = 3
seed = 7
chunk_size = 5

[simulation]
duration = 2.0

[plant]
spread = 0.2

[disturbance]
amplitude_spread = 0.5
phase_spread = 3.0

[initial_state]
sigma = [0.3, 0.3, 0.1, 0.0, 0.0, 0.0]

[metrics]
band = 0.5
ss_window = 1.0

[report]
metrics = ["ss_rms_error", "max_error"]
file = "sweep-small.md"
"""


@pytest.fixture()
def small(tmp_path) -> Path:
    path = tmp_path / "small.toml"
    path.write_text(SMALL)
    return path


def _runs(out: Path) -> pd.DataFrame:
    return pd.read_parquet(out / "runs.parquet")


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The small sweep run once, in-process: ``(spec, runs)``."""
    tmp = tmp_path_factory.mktemp("ref")
    (tmp / "small.toml").write_text(SMALL)
    spec = sw.load_sweep(tmp / "small.toml")
    sw.run_sweep(spec, tmp / "out", workers=1, progress=False, log=lambda *_: None)
    return spec, _runs(tmp / "out")


def test_runs_table_is_tidy_and_complete(reference):
    spec, runs = reference
    assert len(runs) == 2 * 2 * 2 * 3
    assert list(runs.columns[:8]) == ["sweep", "controller", "case", "disturbance", "replicate", "status",
                                      "message", "t_end"]
    assert set(METRIC_COLUMNS) <= set(runs.columns)
    assert not runs.duplicated(["controller", "case", "disturbance", "replicate"]).any()
    assert set(runs["status"]) <= {"ok", "diverged", "singular"} and (runs["status"] == "ok").mean() > 0.8


def test_common_random_numbers(reference):
    spec, runs = reference
    draw_cols = [c for c in runs.columns if c.startswith(("factor_", "d1_", "d2_", "dx0_"))]
    assert len(draw_cols) == 6 + 4 + 6
    key = ["case", "disturbance", "replicate"]
    a = runs[runs.controller == "smc"].sort_values(key).reset_index(drop=True)
    b = runs[runs.controller == "smc-corrected"].sort_values(key).reset_index(drop=True)
    pd.testing.assert_frame_equal(a[key + draw_cols], b[key + draw_cols])  # the same draws, bit for bit
    # ... that really are random: all different, in their ranges
    assert a[draw_cols].drop_duplicates().shape[0] == len(a)
    factors = a[[c for c in draw_cols if c.startswith("factor_")]].to_numpy()
    assert np.all((factors >= 0.8) & (factors <= 1.2)) and factors.std() > 0.05
    # ... and a pure function of (sweep, case, disturbance, replicate)
    d = sw.draw(spec, "circle", "sinusoidal", 2)
    row = a[(a.case == "circle") & (a.disturbance == "sinusoidal") & (a.replicate == 2)].iloc[0]
    assert all(row[k] == v for k, v in d.columns().items())
    assert sw.draw(spec, "circle", "sinusoidal", 2) == d != sw.draw(spec, "circle", "none", 2)
    # the controllers answered differently on the same draws (the metrics are the controllers')
    assert not np.allclose(a["iae"], b["iae"])


def test_a_row_equals_the_same_run_alone(reference):
    """The sweep's perturbation and online metrics, against a traced run of the drawn configuration."""
    spec, runs = reference
    row = runs[(runs.controller == "smc") & (runs.case == "circle") & (runs.disturbance == "sinusoidal")
               & (runs.replicate == 1)].iloc[0]
    d = sw.draw(spec, "circle", "sinusoidal", 1)
    case = next(c for c in spec.cases if c.id == "circle")
    dist = sw._perturbed_disturbance(next(x for x in spec.disturbances if x.id == "sinusoidal"), d)
    assert dist.d_1.cos_amplitude == pytest.approx(0.15 * d.amplitude_factors[0])
    assert dist.d_2.phase == pytest.approx(d.phase_shifts[1])
    params = spec.params.scaled(**d.plant_factors)
    from bench.controllers.smc import PaperSMC

    r = simulate(PaperSMC(), case, dist, params, spec.simulation, np.add(case.initial_state, d.initial_offset))
    expected = run_metrics(r.trace, r.control_stats, r.status, spec.duration, spec.metrics.band,
                           spec.metrics.ss_window)
    from bench.analysis.metrics import PATH_FRAME_COLUMNS as PATH_FRAME_METRICS

    for k, v in expected.items():
        if k.startswith("compute_time"):  # the compiled loop does not time the law per step
            assert np.isnan(row[k]) and np.isnan(v), k
            continue
        assert row[k] == pytest.approx(v, rel=1e-5 if k in PATH_FRAME_METRICS else 1e-9, nan_ok=True), k


def test_resume_after_interruption(small, tmp_path, monkeypatch, reference):
    spec = sw.load_sweep(small)
    out = tmp_path / "out"
    real_write = sw._write_chunk
    calls = []

    def flaky(*args, **kwargs):
        if len(calls) == 3:
            raise KeyboardInterrupt  # as a user's Ctrl-C between two chunks
        calls.append(1)
        real_write(*args, **kwargs)

    monkeypatch.setattr(sw, "_write_chunk", flaky)
    with pytest.raises(KeyboardInterrupt):
        sw.run_sweep(spec, out, workers=1, progress=False)
    # the first controller's three chunks (5 + 5 + 2 runs) were written
    assert len(list((out / "chunks").rglob("*.parquet"))) == 3 and not (out / "runs.parquet").exists()
    monkeypatch.setattr(sw, "_write_chunk", real_write)
    logged = []
    manifest = sw.run_sweep(spec, out, workers=1, progress=False, log=logged.append)
    assert manifest["resumed_runs"] == 12 and manifest["computed_runs"] == 12
    assert logged and logged[0].startswith("resuming: 12 of 24 runs")
    pd.testing.assert_frame_equal(_runs(out), reference[1])
    # a chunk from another sweep definition (other seed) is not reused
    other = sw.load_sweep(small)
    other = type(other)(**{**other.__dict__, "seed": 8})
    manifest = sw.run_sweep(other, out, workers=1, progress=False, log=lambda *_: None)
    assert manifest["resumed_runs"] == 0
    assert not np.array_equal(_runs(out)["factor_X_u"], reference[1]["factor_X_u"])


def test_dask_equals_local(small, tmp_path, reference):
    distributed = pytest.importorskip("distributed")
    spec = sw.load_sweep(small)
    # two workers (threads of this process) behind a real scheduler on the loopback interface
    import dask

    with dask.config.set({"temporary-directory": str(tmp_path)}), \
            distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False, protocol="tcp://",
                                     host="127.0.0.1", dashboard_address=None) as cluster:  # no /tmp/dask-scratch-space
        manifest = sw.run_sweep(spec, tmp_path / "dask", executor="dask", scheduler=cluster.scheduler_address,
                                progress=False, log=lambda *_: None)
    assert manifest["executor"] == "dask" and manifest["computed_runs"] == 24
    pd.testing.assert_frame_equal(_runs(tmp_path / "dask"), reference[1])


def test_local_processes_equal_in_process(small, tmp_path, reference):
    spec = sw.load_sweep(small)
    sw.run_sweep(spec, tmp_path / "procs", workers=2, progress=False, log=lambda *_: None)
    pd.testing.assert_frame_equal(_runs(tmp_path / "procs"), reference[1])


def test_cli_writes_summary_and_traces(small, tmp_path, capsys, reference):
    out, reports = tmp_path / "out", tmp_path / "reports"
    code = main(["sweep", str(small), "--out", str(out), "--reports-dir", str(reports), "--workers", "1",
                 "--keep-traces", "1", "--quiet"])
    assert code == 0
    assert "24 runs (24 computed, 0 resumed)" in capsys.readouterr().out
    pd.testing.assert_frame_equal(_runs(out), reference[1])  # traced or not, the same metrics
    traces = sorted((out / "traces").rglob("*.parquet"))
    assert len(traces) == 2 * 2 * 2 and all(p.name == "r00000.parquet" for p in traces)
    from bench.logs.traces import read_trace

    df, meta = read_trace(out / "traces" / "smc" / "circle" / "sinusoidal" / "r00000.parquet")
    assert len(df) == 201 and meta["replicate"] == 0 and meta["status"] == "ok"
    md = (reports / "sweep-small.md").read_text()
    assert "| smc | circle | 6 | " in md and "## `max_error` (m)" in md
    summary = pd.read_csv(out / "summary.csv")
    runs = reference[1]
    sel = runs[(runs.controller == "smc") & (runs.case == "line")]["max_error"]
    row = summary[(summary.controller == "smc") & (summary.case == "line")].iloc[0]
    assert row["max_error_median"] == pytest.approx(sel.median()) and row["max_error_worst"] == pytest.approx(sel.max())
    assert json.loads((out / "sweep.json").read_text())["runs"] == 24


@pytest.mark.parametrize("edit, message", [
    ("bogus = 1", "unknown key 'bogus'"),
    ("[plant]\nfoo = 2", "unknown key 'plant.foo'"),
    ("[plant]\nspread = 1.5", "field 'plant.spread': found 1.5, expected a number in [0, 1)"),
    ("[initial_state]\nsigma = [1, 2]", "field 'initial_state.sigma': found [1, 2], expected a list of 6"),
    ("controllers = ['smcx']", "field 'controllers': found 'smcx', expected a registered controller"),
    ("replicates = 0", "field 'replicates': found 0, expected a positive integer"),
    ("[simulation]\nduration = nan", "field 'simulation.duration': found nan, expected a finite number (s)"),
    ("[simulation]\ndt = 0.003", "field 'simulation.control_period': found 0.001, expected a multiple of dt"),
])
def test_bad_sweep_file_exit_2_nothing_written(tmp_path, capsys, edit, message):
    path = tmp_path / "bad.toml"
    path.write_text('id = "bad"\n' + edit + "\n")
    out = tmp_path / "out"
    assert main(["sweep", str(path), "--out", str(out), "--reports-dir", str(tmp_path / "rep"), "-q"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and err.startswith(f"bench: error: {path}: ") and message in err
    assert not out.exists() and not (tmp_path / "rep").exists()


def test_example_sweep_is_valid():
    from bench import registry

    spec = sw.load_sweep("example")
    assert spec.report.file == "sweep.md" and spec.replicates > 0
    assert set(spec.controllers) <= set(registry.controllers.names())
