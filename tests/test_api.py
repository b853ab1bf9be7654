"""The Python API (issue 10, section 2): bench.run, bench.run_matrix, bench.load on the one planner of `bench run`."""

from __future__ import annotations

import math
import runpy
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import bench
from bench import registry
from bench.cli import main
from bench.errors import InputError
from bench.logs.traces import read_trace

ROOT = Path(__file__).resolve().parents[1]


def test_import_bench_is_cheap_and_the_api_is_lazy():
    code = "import sys, bench; print(int('numpy' in sys.modules), int('bench.api' in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["0", "0"]  # nothing heavy at import; the API module only on first use
    assert bench.run is bench.api.run and bench.load is bench.api.load and "run_matrix" in dir(bench)


def test_run_one_cell_as_the_issue_prints_it():
    out = subprocess.run([sys.executable, "-c", "import bench; r = bench.run('smc', 'offset-line', 'none'); "
                          "print(r.status, len(r.trace))"], capture_output=True, text=True, cwd="/", check=True)
    assert out.stdout.strip() == "ok 3001"


def test_run_equals_the_cli_trace_and_metrics(tmp_path):
    r = bench.run("smc", "line", "constant", duration=3)
    assert (r.status, r.message, r.t_end) == ("ok", "", 3.0)
    assert isinstance(r.trace, pd.DataFrame) and len(r.trace) == 301  # 100 Hz over 3 s, both ends
    assert main(["run", "--case", "line", "--disturbance", "constant", "--duration", "3", "--out",
                 str(tmp_path / "o"), "--no-recordings", "-q"]) == 0
    stored, meta = read_trace(tmp_path / "o/smc/line/constant/trace.parquet")
    pd.testing.assert_frame_equal(r.trace, stored, check_exact=True)
    csv = pd.read_csv(tmp_path / "o/metrics.csv")
    assert list(r.metrics) == list(csv.columns)
    for k, v in csv.iloc[0].items():
        mine = r.metrics[k]
        if isinstance(mine, str):  # text columns; an empty one reads back from CSV as NaN
            assert mine == ("" if isinstance(v, float) and math.isnan(v) else str(v)), k
        else:
            assert math.isclose(mine, v, rel_tol=1e-9) or (math.isnan(v) and math.isnan(mine)), k
    assert r.config["settings"]["duration"] == 3.0 and r.config["controller"]["name"] == "smc"


def test_run_matrix_is_the_metrics_table_and_writes_nothing(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    df = bench.run_matrix()
    n = sum(registry.controllers.get(c).every_suite for c in registry.controllers.names()) * 3 * 4  # the paper suite lists its 3 cases and 4 disturbances
    assert len(df) == n  # 48 with the project's four laws
    assert {(c, k, d) for c in ("smc", "smc-ashrafiuon", "smc-corrected", "lqr") for k in ("line", "offset-line",
            "circle") for d in ("none", "constant", "sinusoidal", "pulse")} <= set(
        zip(df["controller"], df["case"], df["disturbance"]))
    assert list(tmp_path.iterdir()) == []  # nothing written
    assert main(["run", "--all", "--controller", "smc", "--out", str(tmp_path / "o"), "--no-recordings",
                 "--no-report", "-q", "--duration", "2"]) == 0
    small = bench.run_matrix(controllers="smc", duration=2)
    assert list(small.columns) == list(pd.read_csv(tmp_path / "o/metrics.csv").columns)
    assert len(small) == 12 and set(small["controller"]) == {"smc"}
    pd.testing.assert_frame_equal(small[["controller", "case", "disturbance", "status"]],
                                  pd.read_csv(tmp_path / "o/metrics.csv")[["controller", "case", "disturbance",
                                                                           "status"]])


def test_run_matrix_narrows_and_takes_the_cli_options():
    df = bench.run_matrix(controllers=["smc", "lqr"], cases="line", disturbances=["none"], duration=1,
                          control_period=0.05)
    assert sorted(df["controller"]) == ["lqr", "smc"] and set(df["case"]) == {"line"}
    real = bench.run("lqr", "line", "none", suite="realistic", duration=1)
    assert real.config["settings"]["control_period"] == 0.05 and real.config["plant"]["name"] == "prestero2001"


def test_api_errors_are_the_cli_errors(capsys):
    cases = [({"duration": -1.0}, ["--duration", "-1"]),
             ({"control_period": 0.0015}, ["--control-period", "0.0015"]),
             ({"params": "nope"}, ["--params", "nope"]),
             ({"plant": "nope"}, ["--plant", "nope"]),
             ({"actuators": "remus-limit"}, ["--actuators", "remus-limit"])]
    for kw, argv in cases:
        with pytest.raises(InputError) as info:
            bench.run("smc", "line", **kw)
        assert main(["run", "--case", "line", *argv]) == 2
        err = capsys.readouterr().err.strip()
        api = str(info.value).replace(f"keyword '{next(iter(kw))}'", f"option '{argv[0]}'")  # the API's words
        assert err == f"bench: error: {api}" and "option '--" not in str(info.value), (kw, err)
        assert len(err.splitlines()) == 1
    with pytest.raises(InputError, match="unknown controller 'smx'; did you mean 'smc'"):
        bench.run("smx", "line")
    with pytest.raises(LookupError):  # an unknown name is also a LookupError
        bench.run("smc", "nowhere")


def test_api_accepts_gains_actuators_and_noise():
    tuned = bench.run("smc", "line", duration=1, gains={"smc": {"k_x": 0.8}})
    assert tuned.config["controller"]["gains"]["k_x"] == 0.8
    limited = bench.run("smc", "line", duration=1, actuators="remus-limits", noise={"std_x": 0.01})
    s = limited.config["settings"]
    assert s["actuators"]["tau_r_max"] == 3.62 and s["noise"]["std_x"] == 0.01  # datasets/actuators/remus-limits.toml
    assert np.all(np.abs(limited.trace["tau_r"]) <= 3.62 + 1e-12)


def test_load_is_the_datasets_loader(tmp_path):
    assert main(["run", "--case", "line", "--duration", "1", "--out", str(tmp_path), "--no-recordings", "-q"]) == 0
    ds = bench.load(tmp_path)
    assert type(ds).__name__ == "Dataset" and ds.runs == [("smc", "line", "none")]
    assert len(ds.trace("smc", "line", "none")) == 101


def test_the_notebook_example_runs_and_computes_what_it_says(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    ns = runpy.run_path(str(ROOT / "examples/notebook.py"), run_name="__main__")
    one, table, best = ns["one"], ns["table"], ns["best"]
    assert one.status == "ok" and len(one.trace) == 1001
    assert float(one.trace["e"].iloc[-1]) == pytest.approx(float(np.hypot(one.trace["x"] - one.trace["x_d"],
                                                                          one.trace["y"] - one.trace["y_d"]).iloc[-1]))
    assert set(table["controller"]) == {"smc", "lqr"} and len(table) == 2 * 3
    # the cell where the paper's law keeps the smaller steady-state error, per case
    for case, law in best.items():
        sub = table[table["case"] == case].set_index("controller")["ss_rms_error"]
        assert law == sub.idxmin()
    assert ns["ds"].runs and all(k[0] == "smc" for k in ns["ds"].runs)
