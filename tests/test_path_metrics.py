"""The whole-mission metrics (issue 19 section 3) against analytic traces: distance to the path, its sign,
the lag along it, the acquisition, the tube fraction, the energy, the score."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from bench.analysis.metrics import METRIC_UNITS, TABLE_METRIC_COLUMNS, path_errors, run_metrics, trace_metrics
from bench.analysis.path import (acquisition_time, config_current, mission_metrics, project_on_path,
                                 propulsion_energy)
from bench.analysis.score import beyond_limit_marks, mission_score


def _trace(t, x, y, x_d, y_d, psi=None, u=None, thrust=None):
    z = np.zeros_like(t)
    out = {"t": t, "x": x, "y": y, "psi": z if psi is None else psi, "u": z if u is None else u, "v": z, "r": z,
           "x_d": x_d, "y_d": y_d, "tau_u": z, "tau_r": z}
    if thrust is not None:
        out["thrust"] = thrust
    return out


def test_straight_line_offset_and_lag_analytic():
    """A line north at 1.5 m/s; the vehicle 2 s behind and 0.7 m east (starboard): e_ct = +0.7 m, lag = 2 s."""
    t = np.linspace(0.0, 60.0, 1201)
    x_d, y_d = 1.5 * t, np.zeros_like(t)
    e, tau = project_on_path(t, 1.5 * (t - 2.0), np.full_like(t, 0.7), x_d, y_d)
    np.testing.assert_allclose(e, 0.7, atol=1e-12)  # behind the start too: the first segment extends backwards
    np.testing.assert_allclose(t - tau, 2.0, atol=1e-9)
    e, _ = project_on_path(t, 1.5 * (t - 2.0), np.full_like(t, -0.7), x_d, y_d)
    np.testing.assert_allclose(e, -0.7, atol=1e-12)  # west of a northbound line: port, negative
    m = mission_metrics(_trace(t, 1.5 * (t - 2.0), np.full_like(t, 0.7), x_d, y_d), 60.0)
    assert m["acquisition_time"] == 0.0 and m["tube_fraction"] == pytest.approx(1.0)
    assert m["path_ct_rms_error"] == pytest.approx(0.7) and m["path_ct_max_error"] == pytest.approx(0.7)
    assert m["along_track_lag"] == pytest.approx(2.0)
    # the point-based errors read the lag as along-track error; the path-based ones do not
    e_s, e_n, _ = path_errors(_trace(t, 1.5 * (t - 2.0), np.full_like(t, 0.7), x_d, y_d))
    np.testing.assert_allclose(e_s, -3.0, atol=1e-9)
    np.testing.assert_allclose(e_n, 0.7, atol=1e-9)  # the same sign convention: starboard positive


def test_circle_offset_and_lag_analytic():
    """The loiter circle (R 15 m, 0.1 rad/s, a turn to starboard in NED); the vehicle 0.5 m outside, 3 s
    (0.3 rad) behind: e_ct = -0.5 m (port), lag 3 s, where the point-based cross-track error reads otherwise."""
    R, w, d, lag = 15.0, 0.1, 0.5, 3.0
    t = np.linspace(0.0, 120.0, 2401)
    x_d, y_d = R * np.cos(w * t), R * np.sin(w * t)
    x, y = (R + d) * np.cos(w * (t - lag)), (R + d) * np.sin(w * (t - lag))
    e, tau = project_on_path(t, x, y, x_d, y_d)
    on = t >= lag + 0.1  # before the path's start the vehicle is measured to its initial tangent
    np.testing.assert_allclose(e[on], -d, atol=1e-4)
    np.testing.assert_allclose((t - tau)[on], lag, atol=1e-3)
    _, e_n, _ = path_errors(_trace(t, x, y, x_d, y_d))
    # the point-based cross-track error reads R - (R + d) cos(0.3 rad) = +0.19 m: the wrong side and size
    np.testing.assert_allclose(e_n[on], R - (R + d) * math.cos(w * lag), atol=1e-4)
    e, _ = project_on_path(t, (R - d) * np.cos(w * t), (R - d) * np.sin(w * t), x_d, y_d)
    np.testing.assert_allclose(e, d, atol=1e-4)  # inside a starboard turn: starboard, positive


def test_no_jump_at_the_circle_centre_or_the_figure_eight_crossing():
    R, w = 15.0, 0.1
    t = np.linspace(0.0, 120.0, 2401)
    e, _ = project_on_path(t, np.zeros_like(t), np.zeros_like(t), R * np.cos(w * t), R * np.sin(w * t))
    np.testing.assert_allclose(np.abs(e), R, rtol=1e-5)  # every point is R away: no other distance appears
    # figure eight (the mission's), the vehicle 1 m to starboard of the reference point all along: at the crossing
    # it lies on the other branch (0 m from it); the window keeps the branch of the reference
    w = 0.0375
    t = np.linspace(0.0, 170.0, 3401)
    x_d, y_d = 40 * np.sin(w * t), 20 * np.sin(2 * w * t)
    vx, vy = 40 * w * np.cos(w * t), 40 * w * np.cos(2 * w * t)
    sp = np.hypot(vx, vy)
    e, tau = project_on_path(t, x_d - vy / sp, y_d + vx / sp, x_d, y_d)
    np.testing.assert_allclose(e, 1.0, atol=1e-4)
    np.testing.assert_allclose(t - tau, 0.0, atol=1e-2)
    # at t = 0 the vehicle sits on the other branch (passed at t = pi / w = 84 s): a plain closest point reads 0
    other = (t > 60) & (t < 110)
    assert np.hypot(x_d[other] - (x_d[0] - vy[0] / sp[0]), y_d[other] - (y_d[0] + vx[0] / sp[0])).min() < 0.05


def test_acquisition_tube_fraction_and_rms_on_a_constructed_trace():
    """Off 3 m to 10 s, inside 2 s (too short), off again, inside from 20 s at 0.2 m, out 2 s at 25 s (3 m)."""
    t = np.round(np.arange(0.0, 30.0 + 1e-9, 0.01), 10)
    off = np.full_like(t, 3.0)
    off[(t >= 10) & (t < 12)] = 0.5
    off[t >= 20] = 0.2
    off[(t >= 25) & (t < 27)] = 3.0
    x_d, y_d = t, np.zeros_like(t)
    tr = _trace(t, t, off, x_d, y_d)
    assert acquisition_time(t, off, 1.0) == pytest.approx(20.0)
    m = mission_metrics(tr, 30.0, tube=1.0)
    assert m["acquisition_time"] == pytest.approx(20.0)
    assert m["tube_fraction"] == pytest.approx(8.0 / 10.0, abs=2e-3)
    w = t >= 20
    assert m["path_ct_rms_error"] == pytest.approx(math.sqrt(np.mean(off[w] ** 2)))
    assert m["path_ct_max_error"] == pytest.approx(3.0)
    # a 4 m tube takes the first sample; a 0.1 m tube is never entered: NaN, and the score is the tube
    assert mission_metrics(tr, 30.0, tube=4.0)["acquisition_time"] == 0.0
    never = mission_metrics(tr, 30.0, tube=0.1)
    assert math.isnan(never["acquisition_time"]) and math.isnan(never["path_ct_rms_error"])
    assert math.isnan(never["tube_fraction"])
    # a run that stops at 27 s: the 3 s it did not run count outside the tube
    short = {k: v[t <= 27.0] for k, v in tr.items()}
    assert mission_metrics(short, 30.0)["tube_fraction"] == pytest.approx(5.0 / 10.0, abs=2e-3)


def test_energy_thrust_times_water_relative_surge():
    t = np.linspace(0.0, 100.0, 2001)
    x_d = 1.5 * t
    tr = _trace(t, x_d, 0 * t, x_d, 0 * t, u=np.full_like(t, 1.5), thrust=np.full_like(t, 8.0))
    assert propulsion_energy(tr) == pytest.approx(8.0 * 1.5 * 100.0)  # J
    # a 0.3 m/s current from the north (flowing south) against a northbound vehicle: 1.8 m/s through the water
    assert propulsion_energy(tr, (-0.3, 0.0)) == pytest.approx(8.0 * 1.8 * 100.0)
    cfg = {"disturbance": {"current": {"speed": 0.3, "direction": math.pi}}}
    np.testing.assert_allclose(config_current(cfg), (-0.3, 0.0), atol=1e-15)
    assert config_current({"disturbance": {}}) == (0.0, 0.0)
    # a trace that logs the current is read first; without a thrust column the applied surge force is the thrust
    logged = tr | {"c_x": np.full_like(t, 0.3), "c_y": np.zeros_like(t)}
    assert propulsion_energy(logged, (-0.3, 0.0)) == pytest.approx(8.0 * 1.2 * 100.0)
    no_prop = {k: v for k, v in tr.items() if k != "thrust"} | {"tau_u": np.full_like(t, 5.0)}
    assert propulsion_energy(no_prop) == pytest.approx(5.0 * 1.5 * 100.0)


def test_nav_error_columns_only_with_a_nav_error_column():
    t = np.linspace(0.0, 10.0, 101)
    tr = _trace(t, t, 0 * t, t, 0 * t)
    m = mission_metrics(tr, 10.0)
    assert math.isnan(m["nav_error_rms"]) and math.isnan(m["nav_error_max"])
    m = mission_metrics(tr | {"nav_error": np.where(t < 5, 3.0, 4.0)}, 10.0)
    assert m["nav_error_max"] == 4.0 and m["nav_error_rms"] == pytest.approx(math.sqrt((50 * 9 + 51 * 16) / 101))


def test_commanded_beyond_limit_and_every_column_has_a_unit():
    t = np.linspace(0.0, 10.0, 101)
    stats = {"control_steps": 1000, "sat_n_u": 100, "sat_n_r": 600, "tv_tau_u": 0.0, "tv_tau_r": 0.0}
    m = trace_metrics(_trace(t, t, 0 * t, t, 0 * t), stats, "ok", 10.0)
    assert m["cmd_beyond_limit_u"] == pytest.approx(0.1) and m["cmd_beyond_limit_r"] == pytest.approx(0.6)
    assert set(m) == set(TABLE_METRIC_COLUMNS)
    assert all(METRIC_UNITS[c] for c in TABLE_METRIC_COLUMNS)
    assert set(run_metrics(_trace(t, t, 0 * t, t, 0 * t), stats, "ok", 10.0)) < set(m)  # the online-able part
    marks = beyond_limit_marks(pd.DataFrame([m, m | {"cmd_beyond_limit_r": 0.5}]))
    assert marks[0] != "" and marks[1] == ""  # more than half, not half


def test_mission_score_caps_and_falls_back_to_the_tube():
    df = pd.DataFrame({"status": ["ok", "ok", "ok", "diverged", "ok"],
                       "acquisition_time": [3.0, 4.0, np.nan, 2.0, 1.0],
                       "path_ct_rms_error": [0.2, 1.7, np.nan, 0.1, np.nan]})
    np.testing.assert_allclose(mission_score(df, 1.0), [0.2, 1.0, 1.0, 1.0, 1.0])
    np.testing.assert_allclose(mission_score(df, 2.0), [0.2, 1.7, 2.0, 2.0, 2.0])
    with pytest.raises(ValueError, match="tube"):
        mission_score(df, 0.0)
    with pytest.raises(ValueError, match="path_ct_rms_error"):
        mission_score(df.drop(columns="path_ct_rms_error"), 1.0)


def test_metrics_table_marks_a_run_commanding_beyond_a_limit_and_the_report_says_commanded():
    from bench.analysis.table import metrics_table
    from bench.report.tables import metrics_markdown

    t = np.linspace(0.0, 10.0, 101)
    cfg = {"settings": {"duration": 10.0}, "disturbance": {"current": {"speed": 0.3, "direction": 0.0}}}

    def summary(name, sat_r):
        stats = {"control_steps": 1000, "sat_n_u": 0, "sat_n_r": sat_r, "tv_tau_u": 0.0, "tv_tau_r": 0.0}
        return {"controller": name, "case": "line", "disturbance": "none", "status": "ok", "message": "",
                "t_end": 10.0, "control_stats": stats, "config": cfg}

    tr = _trace(t, t, 0 * t, t, 0 * t, u=np.full_like(t, 1.0), thrust=np.full_like(t, 2.0))
    df = metrics_table([(tr, summary("a", 900)), (tr, summary("b", 500))])
    assert df.set_index("controller")["beyond_limit"].to_dict() == {"a": "r", "b": ""}
    assert set(TABLE_METRIC_COLUMNS) <= set(df.columns)
    assert df["energy"].iloc[0] == pytest.approx(2.0 * (1.0 - 0.3) * 10.0)  # the logged current, heading north
    md = metrics_markdown(df)
    assert "| a \u2020 |" in md and "| b |" in md and "peak_tau_r (N m, commanded)" in md


def test_a_sweep_row_carries_the_whole_mission_columns_of_its_trace(tmp_path):
    import bench.studies.sweep as sw

    path = tmp_path / "tiny.toml"
    path.write_text('id = "tiny"\ncontrollers = ["smc"]\ncases = ["offset-line"]\ndisturbances = ["none"]\n'
                    'replicates = 2\nseed = 3\n[simulation]\nduration = 8.0\n[metrics]\nss_window = 2.0\n')
    spec = sw.load_sweep(path)
    (job,) = sw.plan_jobs(spec, keep_traces=1)
    result = sw.run_chunk(job)
    (traced,) = result.traced
    row = next(r for r in result.rows if r["replicate"] == 0)
    expected = mission_metrics(traced.trace, 8.0)
    assert math.isfinite(expected["acquisition_time"])
    for k, v in expected.items():
        assert row[k] == pytest.approx(v, nan_ok=True), k
    other = next(r for r in result.rows if r["replicate"] == 1)  # simulated with its trace, which was dropped
    assert math.isfinite(other["path_ct_rms_error"])


def test_applied_rms_force_and_moment_from_the_trace():
    t = np.linspace(0.0, 10.0, 1001)
    tr = _trace(t, t, 0 * t, t, 0 * t)
    tr["tau_u"], tr["tau_r"] = np.full_like(t, 3.0), 2.0 * np.sin(2 * np.pi * t)  # RMS 3 N and sqrt(2) N m
    m = mission_metrics(tr, 10.0)
    assert m["rms_tau_u_applied"] == pytest.approx(3.0)
    assert m["rms_tau_r_applied"] == pytest.approx(math.sqrt(2.0), rel=1e-4)
