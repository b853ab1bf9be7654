"""Realistic operation and tuning (issue 7): actuators, measurement noise, parameter sets, suites,
feasibility warnings, gain tuning and ``bench run --gains``.

:func:`_reference_loop` is the integration recipe of :mod:`bench.sim.actuators` and
:mod:`bench.sim.noise` written out in plain numpy, one run at a time; the harness (both
engine loops) is tested equal to it, and the closed-loop properties (the applied
control never exceeds its limit, every controller meets the same noise, the paper's
ideal setting unchanged) are tested on real harness runs.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import fields, replace
from pathlib import Path

import numpy as np
import pytest

from bench import registry
from bench.analysis.metrics import saturation_fraction, saturation_fraction_from_stats, saturation_fractions
from bench.scenarios.operation import Actuators
from bench.sim.actuators import actuator_step, actuators_step
from bench.cli import main
from bench.sim.engine import rk4_step
from bench.scenarios.feasibility import check_actuation, check_reference, reference_warnings, trim_controls
from bench.scenarios.operation import Noise
from bench.sim.noise import draw_noise, draw_noise_batch, measure, noise_seed_sequence
from bench.analysis.table import metrics_table
from bench.scenarios import (
    ScenarioError,
    SimSettings,
    load_scenario,
    load_suite,
    reference_kernel,
    resolve_suite,
)
from bench.logs.traces import read_trace
from bench.plants.remus import PAPER, PARAMETER_SETS, PRESTERO2001

REMUS = resolve_suite("realistic").simulation.actuators  # the remus-limits preset


def test_every_remus_preset_has_one_rudder_limit():
    """remus-limits bounds the moment that remus-prestero's 15 deg rudder gives at 1.5 m/s (|N_uudr| u0^2 delta)."""
    from bench.plants.prestero import PRESTERO
    prestero = resolve_suite("remus").simulation.actuators
    assert prestero.tau_r_max == pytest.approx(math.radians(15), abs=1e-4)
    assert REMUS.tau_r_max == pytest.approx(abs(PRESTERO.N_uudr) * 1.5 ** 2 * prestero.tau_r_max, abs=0.005)


# ---------------------------------------------------------------------------
# actuators
# ---------------------------------------------------------------------------
def test_ideal_actuator_applies_the_command_exactly():
    rng = np.random.default_rng(1)
    c = rng.normal(0, 300, 1000)
    a = rng.normal(0, 300, 1000)
    np.testing.assert_array_equal(actuator_step(a, c, 0.001, math.inf, math.inf, 0.0), c)
    assert Actuators().is_ideal and not REMUS.is_ideal


def test_applied_control_never_exceeds_the_limit_and_respects_the_rate():
    rng = np.random.default_rng(2)
    dt, tau_max, rate = 0.001, 4.83, 7.25
    a = np.zeros(200)
    prev = a
    for k in range(3000):
        c = rng.normal(0, 500, 200) * (k % 700 < 350)  # wild commands, then zero
        a = actuator_step(prev, c, dt, tau_max, rate, 0.0)
        assert np.all(np.abs(a) <= tau_max)
        assert np.all(np.abs(a - prev) <= rate * dt * (1 + 1e-12))
        prev = a
    # rate-limited ramp to the saturated target, then held there
    a, path = 0.0, []
    for _ in range(1000):
        a = actuator_step(a, 100.0, dt, tau_max, rate, 0.0)
        path.append(a)
    path = np.array(path)
    n_ramp = math.ceil(tau_max / (rate * dt))
    np.testing.assert_allclose(path[: n_ramp - 1], rate * dt * np.arange(1, n_ramp), rtol=1e-12)
    assert np.all(path[n_ramp:] == tau_max)


@pytest.mark.parametrize("T", [0.05, 1.0])
def test_lag_matches_the_analytic_first_order_response(T):
    dt, c = 0.001, 10.0
    a, out = 0.0, []
    for _ in range(3000):
        a = actuator_step(a, c, dt, math.inf, math.inf, T)
        out.append(a)
    t = dt * np.arange(1, 3001)
    np.testing.assert_allclose(out, c * (1 - np.exp(-t / T)), rtol=1e-11, atol=1e-12)


def test_saturation_comes_before_the_lag():
    # the lag tends to the saturated command, never above it
    a = 0.0
    for _ in range(20000):
        a = actuator_step(a, 50.0, 0.001, 22.0, math.inf, 1.0)
    assert a <= 22.0 and a == pytest.approx(22.0, rel=1e-6)


def test_actuator_and_noise_kernels_compile_with_numba():
    numba = pytest.importorskip("numba")
    from bench.sim.engine import jit_function

    one = jit_function(actuator_step)
    for lag in (0.0, 0.05):  # rate limit alone, and with a lag (the ramp-then-exponential step)
        args = (0.3, 50.0, 0.001, *REMUS.coefficients()[[0, 2]], lag)
        assert one(*args) == actuator_step(*args) and isinstance(one(*args), float)
    step = jit_function(actuators_step)
    meas = numba.njit(measure)
    args = (0.3, -0.2, 50.0, -9.0, 0.001, *REMUS.coefficients())
    assert step(*args) == actuators_step(*args)
    assert step(0.0, 0.0, 1.0, 1.0, 0.001, *Actuators().coefficients()) == (1.0, 1.0)  # lag 0: no division by 0
    assert meas(*range(12)) == measure(*range(12))


def test_saturation_fraction_is_time_weighted_and_from_stats():
    t = np.arange(11) * 0.1  # 1 s, 10 intervals
    cmd = np.array([0, 30, 30, 0, -30, 0, 0, 0, 0, 0, 30.0])  # the last row holds no interval
    assert saturation_fraction(t, cmd, 22.0) == pytest.approx(0.3)
    assert saturation_fraction(t, cmd, math.inf) == 0.0
    trace = {"t": t, "tau_u_cmd": cmd, "tau_u": np.clip(cmd, -22, 22), "tau_r": np.zeros(11)}
    fr = saturation_fractions(trace, REMUS.as_dict())
    assert fr == {"sat_frac_u": pytest.approx(0.3), "sat_frac_r": 0.0}
    assert saturation_fraction_from_stats(3, 1.0, 0.1) == pytest.approx(0.3)


# ---------------------------------------------------------------------------
# measurement noise
# ---------------------------------------------------------------------------
NOISE = resolve_suite("realistic").simulation.noise


def test_noise_is_deterministic_for_a_seed_and_keyed_by_seed_case_disturbance():
    a = draw_noise(NOISE, 601, 0, "line", "none")
    b = draw_noise(NOISE, 601, 0, "line", "none")
    np.testing.assert_array_equal(a, b)
    assert a.shape == (601, 6)
    for other in (draw_noise(NOISE, 601, 1, "line", "none"), draw_noise(NOISE, 601, 0, "circle", "none"),
                  draw_noise(NOISE, 601, 0, "line", "pulse")):
        assert not np.allclose(a, other)
    # row k is control sample k: a shorter run sees the first rows of a longer one
    np.testing.assert_array_equal(draw_noise(NOISE, 40, 0, "line", "none"), a[:40])
    # one realisation, scaled by the standard deviations; no draw where std = 0
    z = draw_noise(Noise(1, 1, 1, 1, 1, 1), 601, 0, "line", "none")
    np.testing.assert_allclose(a, z * NOISE.stds(), rtol=0, atol=0)
    assert not np.any(draw_noise(Noise(), 601, 0, "line", "none"))
    # a batch element equals it drawn alone, whatever the batch
    batch = draw_noise_batch(NOISE, 601, 0, ["circle", "line"], ["pulse", "none"])
    np.testing.assert_array_equal(batch[1], a)
    # the standard deviations are the configured ones
    big = draw_noise(NOISE, 20000, 3, "line", "none")
    np.testing.assert_allclose(big.std(axis=0), NOISE.stds(), rtol=0.03)
    assert noise_seed_sequence(0, "line", "none").spawn_key == noise_seed_sequence(0, "line", "none", None).spawn_key
    assert len(noise_seed_sequence(0, "line", "none").spawn_key) == 3  # (domain, case, disturbance): no controller


# ---------------------------------------------------------------------------
# the integration recipe, as a reference loop (numpy)
# ---------------------------------------------------------------------------
def _reference_loop(ctrl, case, dist, params, settings: SimSettings, duration: float):
    """One run with actuators and noise exactly as bench/actuators.py and bench/noise.py specify."""
    A = settings.actuators.coefficients()
    Tc, dt, m = settings.control_period, settings.dt, settings.substeps
    n = int(round(duration / Tc))
    N = draw_noise(settings.noise, n + 1, settings.seed, case.id, dist.id)
    R, D, P = case.coefficients()[:, None], dist.coefficients()[:, None], params.coefficients()
    P = np.asarray(P)[:, None]
    # what the harness tells the law (a law that declares model = "plant" designs on these params)
    from bench.control import RunContext
    from bench.plants.remus import REMUS_3DOF
    ctrl.prepare(RunContext(REMUS_3DOF, (params,), settings, Tc, Tc))
    ctrl.design(R)
    z = ctrl.reset(1)
    x = np.array(case.initial_state, float)[:, None]
    a = np.zeros(2)
    log = {"cmd": [], "logged_applied": [], "applied": [], "noise": [], "seen_noise": []}
    for k in range(n + 1):
        t = k * Tc
        ref = np.array(reference_kernel(t, *R))
        y = np.array(measure(*x, *N[k][:, None]))
        log["noise"].append(N[k])
        log["seen_noise"].append((y - x)[:, 0])
        out = ctrl.compute(t, y, ref, z)
        c = out.tau[:, 0]
        a1 = np.array(actuators_step(a[0], a[1], c[0], c[1], dt, *A))
        log["cmd"].append(c)
        log["logged_applied"].append(a1)
        if k == n:
            break
        for j in range(m):
            a = a1 if j == 0 else np.array(actuators_step(a[0], a[1], c[0], c[1], dt, *A))
            log["applied"].append(a)
            x = rk4_step(x, t + j * dt, dt, a[:, None], P, D)
        z = z + Tc * out.z_dot
    return {k: np.array(v) for k, v in log.items()}


@pytest.fixture(scope="module")
def realistic_settings():
    return replace(resolve_suite("realistic").simulation, duration=None)


def test_closed_loop_applied_control_within_limits_and_commanded_logged(realistic_settings):
    s = realistic_settings
    ctrl = registry.controllers.get("smc")(model=PAPER)
    log = _reference_loop(ctrl, registry.cases.get("line"), registry.disturbances.get("none"), PRESTERO2001, s, 1.0)
    act = s.actuators
    assert np.all(np.abs(log["applied"][:, 0]) <= act.tau_u_max)
    assert np.all(np.abs(log["applied"][:, 1]) <= act.tau_r_max)
    dr = np.abs(np.diff(np.concatenate([[[0.0, 0.0]], log["applied"]]), axis=0))[:, 1]
    assert np.all(dr <= act.tau_r_rate_max * s.dt * (1 + 1e-12))
    # the paper's law asks for far more than the fins give: it saturates
    t = np.arange(len(log["cmd"])) * s.control_period
    assert np.nanmax(np.abs(log["cmd"][:, 1])) > 10 * act.tau_r_max
    assert saturation_fraction(t, log["cmd"][:, 1], act.tau_r_max) > 0.5


def test_every_controller_meets_the_same_noise(realistic_settings):
    s = replace(realistic_settings, actuators=Actuators())
    case, none = registry.cases.get("offset-line"), registry.disturbances.get("none")
    logs = [_reference_loop(registry.controllers.get(name)(model=PAPER), case, none, PRESTERO2001, s, 1.0)
            for name in ("smc", "lqr")]
    np.testing.assert_array_equal(logs[0]["noise"], logs[1]["noise"])  # the same draws, bit for bit
    for log in logs:  # and what each controller saw is its true state plus those draws
        np.testing.assert_allclose(log["seen_noise"], log["noise"], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(logs[0]["noise"], draw_noise(s.noise, 21, s.seed, case.id, none.id))
    assert np.any(logs[0]["noise"] != 0)
    assert not np.allclose(logs[0]["cmd"], logs[1]["cmd"])  # different laws, different commands


@pytest.mark.parametrize("R, T, dt", [(7.25, 0.3, 0.0013), (7.25, 0.05, 0.001), (30.0, 1.0, 0.001), (30.0, 0.5, 0.001)])
def test_rate_limited_lag_is_exact_at_every_step(R, T, dt):
    # tau_a' = clip((g - tau_a) / T, -R, R) from rest: a ramp at R until |g - tau_a| = R T, then exponential
    g = 10.0
    t1 = max((g - R * T) / R, 0.0)  # s, not a multiple of dt: the release falls inside a step (0: a plain lag)
    a, out = 0.0, []
    for _ in range(4000):
        a = actuator_step(a, g, dt, math.inf, R, T)
        out.append(a)
    t = dt * np.arange(1, 4001)
    exact = np.where(t <= t1, R * t, g - min(g, R * T) * np.exp(-(t - t1) / T))
    np.testing.assert_allclose(out, exact, rtol=0, atol=1e-12)
    assert np.all(np.diff(np.concatenate([[0.0], out])) <= R * dt * (1 + 1e-12))
    # and downwards, from inside the limits towards a saturated command (target -22)
    a, out = 20.0, []
    for _ in range(4000):
        a_next = actuator_step(a, -50.0, dt, 22.0, R, T)
        assert -22.0 <= a_next <= a and a - a_next <= R * dt * (1 + 1e-12)
        a = a_next
        out.append(a)
    t1 = max((42.0 - R * T) / R, 0.0)
    exact = np.where(t <= t1, 20.0 - R * t, -22.0 + min(42.0, R * T) * np.exp(-(t - t1) / T))
    np.testing.assert_allclose(out, exact, rtol=0, atol=1e-11)


# ---------------------------------------------------------------------------
# parameter sets and the realistic suite's plant / model
# ---------------------------------------------------------------------------
def test_prestero2001_differs_from_paper_only_in_N_rdot():
    diff = {f.name for f in fields(PAPER)
            if f.name != "name" and getattr(PAPER, f.name) != getattr(PRESTERO2001, f.name)}
    assert diff == {"N_rdot"}
    assert (PAPER.N_rdot, PRESTERO2001.N_rdot) == (-35.5, -4.88)
    assert set(PARAMETER_SETS) >= {"paper", "prestero2001"}


def test_realistic_suite_runs_on_prestero2001_with_controllers_on_paper(tmp_path, capsys):
    out = tmp_path / "runs"
    code = main(["run", "--suite", "realistic", "--controller", "lqr", "--case", "line", "--disturbance", "none",
                 "--duration", "0.5", "--out", str(out), "--no-recordings", "--no-report", "-q"])
    assert code == 0
    _, meta = read_trace(out / "lqr" / "line" / "none" / "trace.parquet")
    cfg = meta["config"]
    assert cfg["plant"]["name"] == "prestero2001" and cfg["plant"]["N_rdot"] == -4.88
    assert cfg["controller"]["model"]["name"] == "paper" and cfg["controller"]["model"]["N_rdot"] == -35.5
    s = cfg["settings"]
    assert (s["control_period"], s["log_rate"], s["dt"]) == (0.05, 20.0, 0.001)
    assert s["actuators"]["name"] == "remus-limits" and s["actuators"]["tau_r_max"] == REMUS.tau_r_max
    assert s["actuators"]["tau_u_rate_max"] is None  # inf is logged as no limit
    assert s["noise"]["std_x"] == 0.1
    json.dumps(s, allow_nan=False)  # strict JSON
    from bench.sim import harness

    assert {"actuators", "noise"} <= harness.FEATURES  # applied: no "not applied" warning any more
    assert not any("not applied" in w for w in cfg["warnings"])
    assert "not applied" not in capsys.readouterr().err


# ---------------------------------------------------------------------------
# suites and the [actuators] / [noise] tables
# ---------------------------------------------------------------------------
def test_suites_parse_and_all_is_the_paper_suite():
    import argparse

    from bench.cli.run import add_arguments, run_options
    from bench.studies.matrix import plan_runs

    paper, realistic = resolve_suite("paper"), resolve_suite("realistic")
    assert paper.simulation == SimSettings() and paper.claims == "all" and paper.out == "datasets/runs"
    assert (realistic.params, realistic.model, realistic.claims) == ("prestero2001", "paper", ())
    assert (realistic.out, realistic.reports_dir) == ("datasets/runs-realistic", "reports/realistic")
    assert realistic.simulation.control_period == 0.05 and not realistic.simulation.noise.is_zero

    def plan(*argv):
        p = argparse.ArgumentParser()
        add_arguments(p)
        return plan_runs(**run_options(p.parse_args(list(argv))))

    a, b = plan("--all"), plan("--suite", "paper")
    assert tuple(a)[1:] == tuple(b)[1:] and [c.name for c in a.controllers] == [c.name for c in b.controllers]
    # every registered law x the paper's 3 cases x its 4 disturbances (48 with the project's own four laws; more
    # with extra plugins); the missions and currents are registered too, but the paper suite lists its own
    n_laws = sum(registry.controllers.get(n).every_suite for n in registry.controllers.names())
    assert [c.id for c in a.cases] == ["circle", "line", "offset-line"]
    assert [d.id for d in a.disturbances] == ["constant", "none", "pulse", "sinusoidal"]
    assert len(a.controllers) * len(a.cases) * len(a.disturbances) == n_laws * 3 * 4
    assert {"smc", "smc-ashrafiuon", "smc-corrected", "lqr"} <= {c.name for c in a.controllers}
    assert (a.out, a.reports_dir) == (Path("datasets/runs"), Path("reports"))
    r = plan("--suite", "realistic")
    assert (r.out, r.reports_dir, r.params.name, r.model.name) == (
        Path("datasets/runs-realistic"), Path("reports/realistic"), "prestero2001", "paper")


def test_unknown_suite_and_bad_suite_file(tmp_path, capsys):
    assert main(["run", "--suite", "realistc", "--out", str(tmp_path / "o")]) == 2
    assert "unknown suite 'realistc'; did you mean 'realistic'?" in capsys.readouterr().err
    bad = tmp_path / "s.toml"
    bad.write_text("id = 's'\nclaim = []\n")
    assert main(["run", "--suite", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "unknown key 'claim'" in err and str(bad) in err
    bad.write_text("id = 's'\nclaims = ['no-such-claim']\n")
    assert main(["run", "--suite", str(bad), "--out", str(tmp_path / "o")]) == 2
    assert "field 'claims': found 'no-such-claim', expected a claim id" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


BAD_TABLES = [
    ("[actuators]\ntau_max = 3.0\n", r"unknown key 'actuators.tau_max', expected one of: .*tau_r_max"),
    ("[actuators]\ntau_r_max = -3.0\n", r"field 'actuators.tau_r_max': found -3.0, expected a positive number or inf"),
    ("[actuators]\ntau_r_max = nan\n", r"field 'actuators.tau_r_max': found nan, expected a positive number or inf"),
    ("[actuators]\nlag_u = inf\n", r"field 'actuators.lag_u': found inf, expected a finite number \(s\)"),
    ("actuators = 'remus-limit'\n", r"field 'actuators': found 'remus-limit', expected .*did you mean 'remus-limits'"),
    ("[noise]\nstd_q = 0.1\n", r"unknown key 'noise.std_q', expected one of: std_psi"),
    ("[noise]\nstd_x = -0.1\n", r"field 'noise.std_x': found -0.1, expected a non-negative number \(m\)"),
    ("[simulation]\nactuators = 'remus-limits'\n", r"unknown key 'simulation.actuators'"),
]


@pytest.mark.parametrize("text, message", BAD_TABLES)
def test_bad_actuators_and_noise_tables_are_one_line_exit_2(tmp_path, capsys, text, message):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    out = tmp_path / "runs"
    assert main(["run", "--case", "line", "--scenario", str(path), "--out", str(out), "-q"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith(f"bench: error: {path}: ")
    assert re.search(message, err), err
    assert not out.exists()


def test_scenario_actuators_preset_inline_and_inf(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text("actuators = 'remus-limits'\n[noise]\nstd_psi = 0.01\n")
    sc = load_scenario(path)
    assert sc.simulation.actuators == REMUS and sc.simulation.noise == Noise(std_psi=0.01)
    path.write_text("[actuators]\ntau_u_max = 30.0\ntau_r_max = inf\nlag_r = 0.2\n")
    act = load_scenario(path).simulation.actuators
    assert (act.tau_u_max, act.tau_r_max, act.lag_r, act.tau_u_rate_max) == (30.0, math.inf, 0.2, math.inf)
    assert SimSettings().as_dict()["actuators"]["tau_u_max"] is None
    with pytest.raises(ScenarioError, match="tau_u_max"):
        Actuators(tau_u_max=0.0)
    suite_file = Path(__file__).parents[1] / "datasets" / "suites" / "realistic.toml"
    assert load_suite(suite_file).simulation.actuators == REMUS


# ---------------------------------------------------------------------------
# reference feasibility
# ---------------------------------------------------------------------------
def test_feasibility_warns_on_the_circle_radius_and_the_trim_effort():
    circle, line, offset = (registry.cases.get(c) for c in ("circle", "line", "offset-line"))
    w = check_reference(circle)
    assert any(re.search(r"turning radius 1 m < min_turn_radius 2 m", x) for x in w), w
    assert check_reference(line) == [] and check_reference(offset) == []
    _, tau_u, tau_r = trim_controls(line, PRESTERO2001)
    np.testing.assert_allclose(tau_u, -PRESTERO2001.X_u * math.sqrt(2), rtol=1e-12)
    np.testing.assert_allclose(tau_r, 0.0, atol=1e-12)
    act = check_actuation(circle, REMUS, PRESTERO2001)
    assert len(act) == 2 and "steady tau_u up to 36.5 N" in act[0] and "steady tau_r up to 6.74 N m" in act[1]
    assert check_actuation(circle, Actuators(), PRESTERO2001) == []
    assert reference_warnings(line, 30.0, PRESTERO2001, REMUS) == []


def test_run_prints_and_stores_feasibility_warnings(tmp_path, capsys):
    out = tmp_path / "runs"
    assert main(["run", "--case", "circle", "--case", "line", "--duration", "0.5", "--out", str(out),
                 "--no-recordings", "-q"]) == 0
    assert "warning: case 'circle': turning radius 1 m < min_turn_radius 2 m" in capsys.readouterr().err
    import pandas as pd

    df = pd.read_csv(out / "metrics.csv", keep_default_na=False).set_index("case")
    assert "turning radius 1 m" in df.loc["circle", "warnings"]
    assert df.loc["line", "warnings"] == ""
    # a summary without warnings gives an empty string
    t = np.linspace(0, 1, 11)
    trace = {k: np.zeros(11) for k in ("x", "y", "psi", "u", "v", "r", "tau_u", "tau_r", "x_d", "y_d")} | {"t": t}
    summary = {"controller": "c", "case": "k", "disturbance": "d", "status": "ok", "message": "", "t_end": 1.0,
               "control_stats": {}, "config": {"settings": {"duration": 1.0}}}
    assert metrics_table([(trace, summary)])["warnings"].tolist() == [""]


# ---------------------------------------------------------------------------
# tuning, and `bench run --gains`
# ---------------------------------------------------------------------------
def test_tune_improves_the_cost_on_held_out_disturbances_and_writes_a_gains_file(tmp_path, capsys):
    from bench.scenarios.gains import load_gains

    gains = tmp_path / "smc.toml"
    code = main(["tune", "--controller", "smc", "--case", "offset-line", "--duration", "8", "--max-evals", "25",
                 "--out", str(gains), "-q"])
    assert code == 0
    printed = capsys.readouterr().out
    assert "held out" in printed
    import tomllib

    info = tomllib.loads(gains.read_text())["tune"]
    assert info["evaluations"] <= 25
    assert info["cost_after"] < info["cost_before"]
    assert info["held_out_cost_after"] < info["held_out_cost_before"]
    assert set(info["held_out"]).isdisjoint(info["disturbances"])
    assert gains.with_suffix(".md").is_file()
    name, values = load_gains(gains)
    assert name == "smc" and values["k_x"] != 0.5

    out = tmp_path / "runs"
    assert main(["run", "--case", "offset-line", "--gains", str(gains), "--duration", "0.5", "--out", str(out),
                 "--no-recordings", "-q"]) == 0
    _, meta = read_trace(out / "smc" / "offset-line" / "none" / "trace.parquet")
    assert meta["config"]["controller"]["gains"] == values


def test_gains_file_errors_are_one_line_exit_2(tmp_path, capsys):
    bad = tmp_path / "g.toml"
    bad.write_text("controller = 'smc'\n[gains]\nk_z = 1.0\n")
    out = tmp_path / "runs"
    assert main(["run", "--case", "line", "--gains", str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert f"gains file {bad}: unknown gain 'k_z' for controller 'smc', expected one of: l_x" in err
    bad.write_text("controller = 'smc'\ncolour = 1\n")
    assert main(["run", "--case", "line", "--gains", str(bad), "--out", str(out)]) == 2
    assert "unknown key 'colour'" in capsys.readouterr().err
    assert main(["tune", "--case", "line", "--disturbance", "none", "--held-out", "none"]) == 2
    assert "also tuned on" in capsys.readouterr().err
    assert not out.exists()


# ---------------------------------------------------------------------------
# the integrated harness: both engine loops against the recipe
# ---------------------------------------------------------------------------
from bench.control import Controller  # noqa: E402
from bench.sim.harness import FEATURES, TRACE_COLUMNS, simulate, simulate_batch  # noqa: E402

#: every actuator effect at once, on both channels: saturation, rate limit and lag
HARSH = Actuators(tau_u_max=22.0, tau_r_max=4.83, tau_u_rate_max=30.0, tau_r_rate_max=7.25, lag_u=1.0, lag_r=0.1)
CELLS = (("offset-line", "pulse"), ("circle", "sinusoidal"))


def kernel_controllers() -> list[str]:
    return [n for n in registry.controllers.names() if registry.controllers.get(n).kernel is not None]


@pytest.mark.parametrize("name", kernel_controllers())
def test_harness_equals_the_reference_loop_saturated_rate_limited_lagged_noisy(name, realistic_settings):
    s = replace(realistic_settings, actuators=HARSH, duration=1.5)
    cls = registry.controllers.get(name)
    cases = [registry.cases.get(c) for c, _ in CELLS]
    dists = [registry.disturbances.get(d) for _, d in CELLS]
    runs = {engine: simulate_batch(cls(model=PAPER), cases, dists, PRESTERO2001, s, engine=engine)
            for engine in ("numba", "numpy")}
    for i, (case, dist) in enumerate(zip(cases, dists)):
        ref = _reference_loop(cls(model=PAPER), case, dist, PRESTERO2001, s, 1.5)
        fast, slow = runs["numba"][i], runs["numpy"][i]
        assert (fast.engine, slow.engine, fast.status, slow.status) == ("numba", "numpy", "ok", "ok")
        assert list(slow.trace) == list(TRACE_COLUMNS) + list(cls.signal_names)
        for run, rtol in ((slow, 1e-12), (fast, 1e-9)):  # numpy: the recipe's own operations; numba: rounding
            got_cmd = np.column_stack([run.trace["tau_u_cmd"], run.trace["tau_r_cmd"]])
            got_applied = np.column_stack([run.trace["tau_u"], run.trace["tau_r"]])
            for got, want in ((got_cmd, ref["cmd"]), (got_applied, ref["logged_applied"])):
                np.testing.assert_allclose(got, want, rtol=rtol, atol=rtol * np.max(np.abs(want)))
        # every effect really acted: saturated commands, applied control lagging and rate limited
        assert np.max(np.abs(ref["cmd"][:, 1])) > HARSH.tau_r_max
        assert not np.allclose(ref["cmd"], ref["logged_applied"])
        for key in ("sat_n_u", "sat_n_r", "control_steps"):
            assert fast.control_stats[key] == slow.control_stats[key], key
        c = ref["cmd"][:-1]  # the K = 30 commands that advanced the run
        assert slow.control_stats["control_steps"] == len(c) == 30
        assert slow.control_stats["sat_n_u"] == np.sum(np.abs(c[:, 0]) > HARSH.tau_u_max)
        assert slow.control_stats["sat_n_r"] == np.sum(np.abs(c[:, 1]) > HARSH.tau_r_max)
        assert slow.control_stats["peak_tau_r"] == pytest.approx(np.max(np.abs(c[:, 1])), rel=1e-12)  # the command


@pytest.mark.parametrize("control_period, log_rate", [(0.05, 20.0), (0.001, 1000.0)])
def test_applied_control_never_exceeds_the_limit_in_harness_runs(control_period, log_rate, realistic_settings):
    # the realistic suite's actuators, every controller, case and disturbance; at 1 kHz control
    # and logging every plant step's applied value is in the trace
    s = replace(realistic_settings, control_period=control_period, log_rate=log_rate,
                duration=6.0 if control_period == 0.05 else 1.0)
    act = s.actuators
    cells = [(c, d) for c in ("line", "offset-line", "circle") for d in ("none", "pulse")]
    seen_saturation = 0
    for name in registry.controllers.names():
        for r in simulate_batch(registry.controllers.get(name)(model=PAPER), [registry.cases.get(c) for c, _ in cells],
                                [registry.disturbances.get(d) for _, d in cells], PRESTERO2001, s):
            # a stopping row (a run that did not finish) holds the command that stopped it, never applied
            tr = r.trace if r.status == "ok" else {k: v[:-1] for k, v in r.trace.items()}
            assert np.all(np.abs(tr["tau_u"]) <= act.tau_u_max), (name, r.case)
            assert np.all(np.abs(tr["tau_r"]) <= act.tau_r_max), (name, r.case)
            # logged rows are control_period apart (the first row is one plant step after rest)
            steps = np.diff(np.concatenate([[0.0], tr["tau_r"]]))
            reach = act.tau_r_rate_max * (control_period if control_period > s.dt else s.dt)
            assert np.all(np.abs(steps) <= reach * (1 + 1e-9)), (name, r.case)
            seen_saturation += np.any(np.abs(tr["tau_r_cmd"]) > act.tau_r_max)
    assert seen_saturation >= 12  # most laws ask for more than the fins give


class Echo(Controller):
    """Pass-through test law: logs the state it was given; ``tau_u = push``, ``tau_r = 0``."""

    name = "echo"
    signal_names = ("x_m", "y_m", "psi_m", "u_m", "v_m", "r_m")
    push = 5.0

    @staticmethod
    def kernel(x, y, psi, u, v, r, x_d, y_d, x_d1, y_d1, x_d2, y_d2, x_d3, y_d3, push):
        return push + 0.0 * x, 0.0 * x, x, y, psi, u, v, r, x != x

    def kernel_args(self):
        return np.array([self.push])


@pytest.mark.parametrize("engine", ["numba", "numpy"])
def test_controller_sees_the_seeded_noise_and_every_controller_the_same(engine, realistic_settings):
    s = replace(realistic_settings, actuators=Actuators(), duration=2.0)
    cases = [registry.cases.get(c) for c in ("line", "offset-line")]
    dists = [registry.disturbances.get(d) for d in ("none", "pulse")]

    def seen_noise(push, settings=s, **kw):
        law = Echo()
        law.push = push
        out = []
        for r in simulate_batch(law, cases, dists, PAPER, settings, engine=engine, **kw):
            assert r.status == "ok" and r.engine == engine
            true = np.column_stack([r.trace[c] for c in ("x", "y", "psi", "u", "v", "r")])
            out.append((np.column_stack([r.trace[c] for c in Echo.signal_names]) - true, true))
        return out

    slow, fast = seen_noise(5.0), seen_noise(-3.0)  # two laws: different trajectories
    for i, ((n_a, x_a), (n_b, x_b)) in enumerate(zip(slow, fast)):
        want = draw_noise(s.noise, 41, s.seed, cases[i].id, dists[i].id)  # 2 s at 20 Hz: rows 0 .. 40
        np.testing.assert_allclose(n_a, want, rtol=0, atol=1e-12)  # what the law saw: the true state + N[k]
        np.testing.assert_allclose(n_b, want, rtol=0, atol=1e-12)  # the same draws for the other law (CRN)
        assert not np.allclose(x_a[:, 3], x_b[:, 3])
    # deterministic for a seed; another seed, another realisation; a replicate index, another one
    again = seen_noise(5.0)
    assert all(np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1]) for a, b in zip(slow, again))
    other = seen_noise(5.0, replace(s, seed=1))
    assert not np.allclose(other[0][0], slow[0][0], atol=1e-6)
    rep = seen_noise(5.0, noise_replicates=[3, None])
    np.testing.assert_allclose(rep[0][0], draw_noise(s.noise, 41, s.seed, "line", "none", 3), rtol=0, atol=1e-12)
    np.testing.assert_allclose(rep[1][0], slow[1][0], rtol=0, atol=0)
    # the logged state, the reference, the metrics are the true ones: no noise on the logged state
    np.testing.assert_array_equal(slow[0][1][0], cases[0].initial_state)


@pytest.mark.parametrize("engine", ["numba", "numpy"])
def test_paper_setting_is_the_plain_zero_order_hold(engine):
    # The default settings take neither the actuator nor the noise path. They equal, bit for bit:
    # the paper suite's settings, the actuator path with limits no command reaches (the
    # actuator then applies the command exactly), and the plain-ZOH recipe (ideal, no noise).
    paper = resolve_suite("paper").simulation
    assert paper.ideal and paper == SimSettings()
    cases = [registry.cases.get(c) for c in ("line", "offset-line", "circle")]
    dists = [registry.disturbances.get(d) for d in ("constant", "pulse", "sinusoidal")]
    duration = 0.5 if engine == "numpy" else 6.0
    far = Actuators(tau_u_max=1e300, tau_r_max=1e300)  # not ideal by its flag: runs the actuator every step
    assert not far.is_ideal
    runs = [simulate_batch(registry.controllers.get("smc")(), cases, dists, PAPER, replace(st, duration=duration),
                           engine=engine) for st in (SimSettings(), paper, replace(SimSettings(), actuators=far))]
    for default, *others in zip(*runs):
        assert default.status == "ok"
        for other in others:
            assert list(other.trace) == list(default.trace)
            for col in default.trace:
                np.testing.assert_array_equal(other.trace[col], default.trace[col], err_msg=col)
            timing = ("compute_time_median", "compute_time_max")  # wall-clock: measured, never equal
            assert {k: v for k, v in other.control_stats.items() if k not in timing} == \
                {k: v for k, v in default.control_stats.items() if k not in timing}
        np.testing.assert_array_equal(default.trace["tau_u_cmd"], default.trace["tau_u"])
        np.testing.assert_array_equal(default.trace["tau_r_cmd"], default.trace["tau_r"])
        assert default.control_stats["sat_n_u"] == default.control_stats["sat_n_r"] == 0
    if engine == "numpy":  # and the recipe written out by hand, with ideal actuators and no noise
        for i, r in enumerate(runs[0]):
            ref = _reference_loop(registry.controllers.get("smc")(), cases[i], dists[i], PAPER,
                                  SimSettings(log_rate=1000.0), duration)
            np.testing.assert_array_equal(r.trace["tau_r"], ref["cmd"][::10, 1])
            np.testing.assert_array_equal(r.trace["tau_u"], ref["logged_applied"][::10, 0])


def test_saturation_fractions_in_the_metrics_table(tmp_path):
    out = tmp_path / "runs"
    assert "actuators" in FEATURES and "noise" in FEATURES
    assert main(["run", "--suite", "realistic", "--controller", "smc", "--controller", "lqr", "--case", "circle",
                 "--case", "line", "--disturbance", "none", "--duration", "4", "--out", str(out),
                 "--no-recordings", "--no-report", "-q"]) == 0
    import pandas as pd

    df = pd.read_csv(out / "metrics.csv")
    assert {"sat_frac_u", "sat_frac_r"} <= set(df.columns)
    for row in df.itertuples():
        trace, meta = read_trace(out / row.controller / row.case / row.disturbance / "trace.parquet")
        stats, s = meta["control_stats"], meta["config"]["settings"]
        K = stats["control_steps"]
        assert K == round(row.t_end / s["control_period"])
        assert row.sat_frac_r == pytest.approx(stats["sat_n_r"] / K, rel=1e-12)
        assert row.sat_frac_r == pytest.approx(saturation_fraction_from_stats(stats["sat_n_r"], row.t_end,
                                                                               s["control_period"]), rel=1e-12)
        # logged at the control rate, the time-weighted fraction of the trace is the same number
        fr = saturation_fractions({c: trace[c].to_numpy() for c in trace.columns}, s["actuators"])
        assert (row.sat_frac_u, row.sat_frac_r) == (pytest.approx(fr["sat_frac_u"]), pytest.approx(fr["sat_frac_r"]))
        assert np.all(np.abs(trace["tau_r"]) <= REMUS.tau_r_max)
    assert df.set_index(["controller", "case"]).loc[("smc", "circle"), "sat_frac_r"] > 0.5
    # the ideal paper settings: no limit, never saturated
    ideal = simulate(registry.controllers.get("smc")(), registry.cases.get("line"), registry.disturbances.get("none"),
                     settings=SimSettings(duration=0.5), metrics=True)
    assert (ideal.metrics["sat_frac_u"], ideal.metrics["sat_frac_r"]) == (0.0, 0.0)


def test_noise_replicates_must_match_the_batch():
    with pytest.raises(ValueError, match="noise_replicates: found 2 elements, expected 1"):
        simulate_batch(Echo(), [registry.cases.get("line")], [registry.disturbances.get("none")],
                       settings=SimSettings(duration=0.1, noise=Noise(std_x=0.1)), noise_replicates=[0, 1])


def test_sinks_group_the_commanded_control_with_the_applied():
    from bench.logs.mcap_io import channel_layout
    from bench.logs.recordings import plot_series

    layout = channel_layout([*TRACE_COLUMNS, "u_d", "e_u", "b"])
    assert layout["control"] == ["tau_u", "tau_r", "tau_u_cmd", "tau_r_cmd"] and "tau_u_cmd" not in layout["law"]
    t = np.linspace(0, 1, 5)
    trace = {"t": t, "tau_u": np.full(5, 22.0), "tau_u_cmd": np.full(5, 80.0), "tau_r": t, "tau_r_cmd": t.copy()}
    series = plot_series(trace)
    assert list(series["control/tau_u"]) == ["tau_u", "tau_u_cmd"]  # saturated: both drawn
    assert list(series["control/tau_r"]) == ["tau_r"]  # equal (ideal): the applied one only
