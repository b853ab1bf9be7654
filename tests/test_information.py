"""The information contract (issue 17 section 1): what a law declares it knows, and what the harness gives it.

Oracles: the declarations on the laws' classes, the earth-frame current the
test itself hands the plant (the water velocity is computed here from the
logged true state and that current), the REMUS fin's allocation written out
from Prestero's coefficients, and the seeded standard normals of the noise
stream.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from bench import registry
from bench.analysis.table import metrics_table
from bench.cli import main
from bench.control import (ControlOutput, Controller, Information, KnownCurrent, RunContext, check_controller)
from bench.logs.traces import stored_pair
from bench.report.tables import metrics_markdown
from bench.scenarios import SimSettings
from bench.scenarios.operation import Noise, parse_noise
from bench.sim.harness import simulate_batch
from bench.sim.noise import standard_draws
from bench.controllers.smc import PaperSMC

DURATION = 2.0
TC = 0.01  # control period (s): the trace is logged at every sample (100 Hz)
CUR0, CUR_RATE, CUR_Y = 0.3, 0.05, -0.2  # the test's current: c_x = 0.3 + 0.05 t, c_y = -0.2 (m/s)


# ---------------------------------------------------------------------------
# the declaration
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("kwargs, field, found", [
    ({"model": "true"}, "model", "'true'"),
    ({"velocity": "relative"}, "velocity", "'relative'"),
    ({"current": "measured"}, "current", "'measured'"),
    ({"model": 1}, "model", "1"),
    ({"preview": -1.0}, "preview", "-1.0"),
    ({"preview": float("nan")}, "preview", "nan"),
    ({"preview": True}, "preview", "True"),
    ({"preview": "2"}, "preview", "'2'"),
])
def test_a_bad_field_is_a_one_line_error_naming_field_value_and_expectation(kwargs, field, found):
    with pytest.raises(ValueError) as err:
        Information(**kwargs)
    msg = str(err.value)
    assert "\n" not in msg and f"'{field}'" in msg and f"found {found}" in msg and "expected" in msg


def test_the_default_claims_least_and_every_run_logs_it():
    assert Controller.information == Information(model="nominal", velocity="ground", current="unknown", preview=0.0)
    info = Information(model="plant", velocity="water", current="known", preview=2.5)
    assert Information.from_dict(info.as_dict()) == info
    assert info.compact() == "model=plant velocity=water current=known preview=2.5 s"
    assert PaperSMC().config()["information"] == {"model": "nominal", "velocity": "ground", "current": "unknown",
                                                   "preview": 0.0}


def test_every_registered_law_declares_an_information():
    for name, law in registry.controllers.items():
        assert isinstance(law.information, Information), name
    for name in ("smc", "smc-ashrafiuon", "smc-corrected"):  # the paper's laws: nominal, ground, unknown, 0
        assert registry.controllers.get(name).information == Information(), name


def test_check_controller_rejects_a_law_without_an_information():
    class Undeclared(PaperSMC):
        information = {"model": "plant"}

    with pytest.raises(AssertionError) as err:
        check_controller(Undeclared())
    assert "\n" not in str(err.value) and str(err.value).startswith("information: found {'model': 'plant'}")
    check_controller(PaperSMC())  # a declared one passes


def test_bench_list_controllers_prints_each_laws_four_fields(capsys):
    assert main(["list", "controllers"]) == 0
    lines = capsys.readouterr().out.splitlines()
    for name, law in registry.controllers.items():
        (line,) = [ln for ln in lines if ln.split()[:1] == [name]]
        i = law.information
        assert (f"model={i.model} velocity={i.velocity} current={i.current} preview={i.preview:g} s") in line, name


def test_the_metrics_table_has_the_information_column(tmp_path):
    out = tmp_path / "o"
    assert main(["run", "--controller", "smc", "--case", "line", "--disturbance", "none", "--duration", "1",
                 "--out", str(out), "--no-recordings", "-q"]) == 0
    csv = pd.read_csv(out / "metrics.csv")
    assert list(csv.columns[:3]) == ["controller", "information", "case"]  # after controller, the rest in order
    assert csv["information"].tolist() == ["model=nominal velocity=ground current=unknown preview=0 s"]
    md = metrics_markdown(csv)
    assert "| controller | information | disturbance |" in md
    assert "| smc | model=nominal velocity=ground current=unknown preview=0 s | none |" in md
    # a run logged before laws declared their information: an empty cell, the table still builds
    (r,) = simulate_batch(PaperSMC(), [registry.cases.get("line")], [registry.disturbances.get("none")],
                          settings=SimSettings(duration=0.1))
    trace, summary = stored_pair(r)
    del summary["config"]["controller"]["information"]
    assert metrics_table([(trace, summary)])["information"].tolist() == [""]


# ---------------------------------------------------------------------------
# what the harness gives: the water track, the allocation, the current
# ---------------------------------------------------------------------------
def probe_law(x, y, psi, u, v, r, x_d, y_d, x_d1, y_d1, x_d2, y_d2, x_d3, y_d3, tau_u, tau_r):
    """Constant command; publishes the ``u, v`` it measures."""
    return tau_u + 0.0 * u, tau_r + 0.0 * u, u + 0.0, v + 0.0, np.abs(u) > 1e9


def probe_law_u_water(x, y, psi, u, v, r, x_d, y_d, x_d1, y_d1, x_d2, y_d2, x_d3, y_d3, tau_u, tau_r, u_w):
    """Constant command; publishes the ``u, v`` it measures and its own surge through the water ``u_w``."""
    return tau_u + 0.0 * u, tau_r + 0.0 * u, u + 0.0, v + 0.0, u_w + 0.0 * u, np.abs(u) > 1e9


class GroundProbe(Controller):
    name = "probe-ground"
    signal_names = ("seen_u", "seen_v")
    signal_units = {"seen_u": "m/s", "seen_v": "m/s"}
    kernel = staticmethod(probe_law)

    def kernel_args(self):
        return np.array([2.0, 0.4])  # N, N m: a steady turn, so the heading sweeps the current's direction


class WaterProbe(GroundProbe):
    name = "probe-water"
    information = Information(model="none", velocity="water", current="unknown", preview=0.0)


class WaterProbeEstimate(WaterProbe):
    name = "probe-water-estimate"
    signal_names = ("seen_u", "seen_v", "u_water")
    signal_units = {"seen_u": "m/s", "seen_v": "m/s", "u_water": "m/s"}
    kernel = staticmethod(probe_law_u_water)
    U_W = 1.234  # m/s: the law's own estimate of its surge through the water

    def kernel_args(self):
        return np.array([2.0, 0.4, self.U_W])


def _current(n_ctrl: int, B: int = 1) -> np.ndarray:
    """The test's earth-frame current at the control samples, (B, n_ctrl + 2, 2)."""
    t = np.arange(n_ctrl + 2) * TC
    c = np.stack([CUR0 + CUR_RATE * t, np.full_like(t, CUR_Y)], axis=1)
    return np.repeat(c[None], B, axis=0) * (1.0 + 0.5 * np.arange(B))[:, None, None]


def _run(law, engine="auto", noise=Noise(), current=True):
    plant = registry.plants.get("remus-prestero")
    settings = SimSettings(duration=DURATION, control_period=TC, dt=0.002, noise=noise)
    n_ctrl = int(round(DURATION / TC))
    (r,) = simulate_batch(law, [registry.cases.get("line")], [registry.disturbances.get("none")], plant.params(),
                          settings, np.array([[0.0], [0.0], [0.3], [1.5], [0.05], [0.0]]), plant=plant,
                          currents=_current(n_ctrl) if current else None, engine=engine)
    assert r.status == "ok", r.message
    return r, plant


def _water_oracle(trace):
    """``(u_r, v_r) = (u, v) - R(psi)^T c`` at the logged rows (each a control sample), from the test's current."""
    t, psi, u, v = (np.asarray(trace[k]) for k in ("t", "psi", "u", "v"))
    cx, cy = CUR0 + CUR_RATE * t, np.full_like(t, CUR_Y)
    return u - (np.cos(psi) * cx + np.sin(psi) * cy), v - (-np.sin(psi) * cx + np.cos(psi) * cy)


@pytest.mark.parametrize("engine", ["numpy", "numba", "hybrid"])
def test_a_water_law_measures_the_velocity_through_the_water(engine):
    r, _ = _run(WaterProbe(), engine)
    tr = r.trace
    assert np.allclose(tr["t"], np.arange(len(tr["t"])) * TC)  # one row per control sample
    u_r, v_r = _water_oracle(tr)
    np.testing.assert_allclose(tr["seen_u"], u_r, rtol=0, atol=1e-12)
    np.testing.assert_allclose(tr["seen_v"], v_r, rtol=0, atol=1e-12)
    assert np.max(np.abs(tr["seen_u"] - tr["u"])) > 0.1  # the current is felt: the check can fail
    g, _ = _run(GroundProbe(), engine)  # a ground law sees the velocity over ground, exactly
    assert np.array_equal(g.trace["seen_u"], g.trace["u"]) and np.array_equal(g.trace["seen_v"], g.trace["v"])


def test_the_water_track_has_its_own_noise():
    noise = Noise(std_x=0.1, std_u=0.01, std_v=0.01, std_u_water=0.03, std_v_water=0.0)
    r, _ = _run(WaterProbe(), "numba", noise)
    z = standard_draws(len(r.trace["t"]), 0, "line", "none")  # the run's standard normals (seed 0)
    u_r, v_r = _water_oracle(r.trace)
    np.testing.assert_allclose(r.trace["seen_u"] - u_r, 0.03 * z[:, 3], rtol=0, atol=1e-12)
    np.testing.assert_allclose(r.trace["seen_v"], v_r, rtol=0, atol=1e-12)  # std_v_water = 0
    g, _ = _run(GroundProbe(), "numba", noise)  # std_u for the ground track
    np.testing.assert_allclose(g.trace["seen_u"] - g.trace["u"], 0.01 * z[:, 3], rtol=0, atol=1e-12)
    assert Noise(std_u=0.02, std_v=0.01).stds("water").tolist() == [0, 0, 0, 0.02, 0.01, 0]  # defaults: std_u, v


def test_the_water_track_noise_keys_are_validated():
    assert parse_noise({"std_u_water": 0.02}, "suite.toml").std_u_water == 0.02
    for bad in (-0.1, "0.1", True):
        with pytest.raises(ValueError, match="noise.std_u_water"):
            parse_noise({"std_u_water": bad}, "suite.toml")
    assert "std_u_water" not in Noise().as_dict()  # logged only when set


def _fin(plant, tau_r: float, u) -> np.ndarray:
    """Prestero's fin allocation written out: ``delta_r = tau_r u|u| / (N_uudr (u^4 + u_alloc^4))`` (rad)."""
    p = plant.params()
    u = np.asarray(u)
    return tau_r * u * np.abs(u) / (p.N_uudr * (u**4 + p.u_alloc**4))


@pytest.mark.parametrize("engine", ["numpy", "numba", "hybrid"])
def test_the_allocation_divides_by_the_surge_the_law_measures(engine):
    r, plant = _run(WaterProbe(), engine)
    u_r, _ = _water_oracle(r.trace)
    delta = np.asarray(r.trace["delta_r_cmd"])
    np.testing.assert_allclose(delta, _fin(plant, 0.4, u_r), rtol=1e-12)
    assert np.max(np.abs(delta - _fin(plant, 0.4, r.trace["u"]))) > 1e-3  # not the surge over ground
    g, _ = _run(GroundProbe(), engine)
    np.testing.assert_allclose(g.trace["delta_r_cmd"], _fin(plant, 0.4, g.trace["u"]), rtol=1e-12)
    e, _ = _run(WaterProbeEstimate(), engine)  # the law's own u_water signal wins
    np.testing.assert_allclose(e.trace["delta_r_cmd"], _fin(plant, 0.4, WaterProbeEstimate.U_W), rtol=1e-12)


@pytest.mark.parametrize("law", [WaterProbe, WaterProbeEstimate, GroundProbe])
def test_the_three_loops_agree(law):
    noise = Noise(std_psi=0.01, std_u=0.01, std_u_water=0.02, std_v_water=0.02)
    runs = [_run(law(), engine, noise)[0] for engine in ("numpy", "numba", "hybrid")]
    assert [r.engine for r in runs] == ["numpy", "numba", "hybrid"]
    for other in runs[1:]:
        assert set(other.trace) == set(runs[0].trace)
        for name, col in runs[0].trace.items():
            np.testing.assert_allclose(other.trace[name], col, rtol=1e-9, atol=1e-12, err_msg=name)


class CurrentRecorder(Controller):
    """A compute-only law that records the current the harness gives it."""

    name = "current-recorder"
    seen: list = []

    def prepare(self, context: RunContext) -> None:
        type(self).seen.append(context.current)

    def compute(self, t, x, ref, z):
        B = x.shape[1]
        return ControlOutput(np.zeros((2, B)), np.zeros((0, B)))


@pytest.mark.parametrize("declared", ["unknown", "estimated", "known"])
def test_the_current_reaches_only_a_law_that_declares_it_known(declared):
    law_cls = type(f"Recorder{declared}", (CurrentRecorder,), {
        "information": Information(current=declared), "seen": []})
    settings = SimSettings(duration=0.5, control_period=TC, dt=0.005)
    n_ctrl = int(round(0.5 / TC))
    C = _current(n_ctrl, B=2)
    line, none = registry.cases.get("line"), registry.disturbances.get("none")
    simulate_batch(law_cls(), [line, line], [none, none], settings=settings, currents=C, engine="numpy")
    simulate_batch(law_cls(), [line], [none], settings=settings, engine="numpy")  # still water
    given, still = law_cls.seen
    if declared != "known":
        assert given is None and still is None
        return
    assert isinstance(given, KnownCurrent) and np.array_equal(given.samples, C) and given.samples is not C
    k = 37
    np.testing.assert_array_equal(given(k * TC), C[:, k, :].T)
    np.testing.assert_allclose(given((k + 0.5) * TC), 0.5 * (C[:, k, :] + C[:, k + 1, :]).T, rtol=1e-12)
    assert still.samples.shape == (1, n_ctrl + 2, 2) and not np.any(still.samples)
    # check_controller hands a known law a current too (still water without one in the context)
    law_cls.seen.clear()
    check_controller(law_cls(), batch=3, context=RunContext(None, (None,), SimSettings(), TC, TC))
    assert law_cls.seen[0].samples.shape[0] == 3 and not np.any(law_cls.seen[0].samples)


def test_the_leaderboard_names_each_laws_information():
    from bench.studies.leaderboard import leaderboard_table

    rows = [{"controller": law, "case": "line", "disturbance": "none", "replicate": 0, "status": "ok", "t_end": 30.0,
             "ss_rms_error": 0.1, "ss_max_error": 0.2, "effort_u": 1.0, "effort_r": 1.0, "smooth_u": 1.0,
             "smooth_r": 1.0} for law in ("smc", "smc@tuned", "lqr", "not-a-law")]
    df = leaderboard_table(pd.DataFrame(rows), bootstrap=10).set_index("controller")
    lqr = registry.controllers.get("lqr").information
    assert df.loc["smc", "information"] == df.loc["smc@tuned", "information"] == Information().compact()
    assert df.loc["lqr", "information"] == lqr.compact() and df.loc["not-a-law", "information"] == ""
    given = leaderboard_table(pd.DataFrame(rows), bootstrap=10, information={"smc": "declared elsewhere"})
    assert given.set_index("controller").loc["smc", "information"] == "declared elsewhere"
