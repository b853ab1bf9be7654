"""Issue 21, section 1: the navigation layer (bench/sim/navigation.py): the laws see an estimate.

Oracles: with fixes off, the dead-reckoned position error grows with the distance travelled at the rate
the heading bias gives (2 sin(b/2) per metre: a chord) and, from the DVL's white noise alone, as a random
walk, E|e|^2 = 2 std_u^2 T_c t; fixes bound the error, and fixes that are all outliers are all rejected
by the gate (the trace is the dead reckoning's, bit for bit); the filter's update is the scalar Kalman
update; draws are keyed by case, disturbance and replicate, never the law; the law sees the estimate and
the truth is scored; the numpy and the compiled loops give the same traces.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from bench.control import Controller
from bench.errors import ScenarioError
from bench.scenarios import SimSettings
from bench.scenarios.disturbances import resolve_disturbance
from bench.scenarios.operation import Navigation, Noise, parse_noise
from bench.scenarios.references import resolve_case
from bench.sim.harness import simulate_batch
from bench.sim.navigation import fix_update, navigation_batch


class Cruise(Controller):
    """A constant surge force, no moment: on the paper's plant a straight line at constant speed (1.5 m/s)."""

    name = "cruise"

    def kernel_args(self):
        from bench.plants.remus import PARAMETER_SETS

        p = next(iter(PARAMETER_SETS.values()))
        return np.array([-p.X_u * 1.5])  # the linear drag at 1.5 m/s (N)

    @staticmethod
    def kernel(x, y, psi, u, v, r, x_d, y_d, x_d1, y_d1, x_d2, y_d2, x_d3, y_d3, f):
        return 0.0 * x + f, 0.0 * x, x > 1e300


def _runs(noise, B=1, duration=40.0, engine="numpy", law=None, case="line"):
    settings = SimSettings(dt=0.05, control_period=0.05, duration=duration, noise=noise, error_bound=1e6)
    x0 = np.tile(np.array([[0.0], [0.0], [0.3], [1.5], [0.0], [0.0]]), (1, B))
    return simulate_batch(law or Cruise(), [resolve_case(case)] * B, [resolve_disturbance("none")] * B,
                          settings=settings, initial_states=x0, engine=engine, noise_replicates=list(range(B)))


def test_dead_reckoning_error_grows_with_distance_at_the_heading_bias_rate():
    nav = Navigation(heading_bias_std=0.02)  # no fixes, no white noise: the bias alone
    for r in _runs(Noise(navigation=nav), B=6):
        b = r.trace["psi_nav"][0] - r.trace["psi"][0]  # the run's bias (no white noise)
        assert abs(b) > 1e-4
        dist = np.hypot(r.trace["x"] - r.trace["x"][0], r.trace["y"] - r.trace["y"][0])
        # the chord between the true and the rotated displacement: 2 sin(b/2) per metre travelled, to the forward
        # Euler sum's offset (T_c / 2 times the speed lost: the vehicle coasts) ...
        euler_bound = 0.5 * 0.05 * (r.trace["u"][0] - r.trace["u"]) + 1e-9
        assert np.all(np.abs(r.trace["nav_error"] - 2 * abs(math.sin(b / 2)) * dist) <= euler_bound * 1.01)
        assert r.trace["nav_error"][-1] > 0.9 * abs(b) * dist[-1] and dist[-1] > 30.0
        # ... exactly, with the dead reckoning's forward Euler sum of the sampled speed (the vehicle slows down)
        psi, u = r.trace["psi"], r.trace["u"]
        euler = np.concatenate([[0.0], np.cumsum(0.05 * u[:-1])])
        ex = np.cos(psi + b) * euler - (r.trace["x"] - r.trace["x"][0])
        ey = np.sin(psi + b) * euler - (r.trace["y"] - r.trace["y"][0])
        np.testing.assert_allclose(r.trace["nav_error"], np.hypot(ex, ey), rtol=1e-9, atol=1e-12)


def test_dead_reckoning_error_from_dvl_noise_is_a_random_walk():
    std, Tc, T = 0.05, 0.05, 40.0
    runs = _runs(Noise(std_u=std, std_v=std, navigation=Navigation()), B=120, duration=T)
    e2 = np.array([r.trace["nav_error"][-1] ** 2 for r in runs])
    expect = 2 * std ** 2 * Tc * T  # two axes, T / T_c steps of T_c n each
    se = e2.std(ddof=1) / math.sqrt(len(e2))
    assert abs(e2.mean() - expect) < 3 * se, (e2.mean(), expect, se)


def test_fixes_bound_the_error_and_outliers_are_gated():
    base = dict(heading_bias_std=0.02, initial_std=2.0, process_noise=0.05)
    dr = _runs(Noise(std_u=0.02, std_v=0.02, navigation=Navigation(**base)), B=4, duration=60.0)
    fixed = _runs(Noise(std_u=0.02, std_v=0.02, navigation=Navigation(
        **base, fix_period=2.0, fix_std=1.0, fix_delay=0.5)), B=4, duration=60.0)
    late_dr = np.mean([r.trace["nav_error"][-200:].mean() for r in dr])  # the last 10 s
    late_fix = np.mean([r.trace["nav_error"][-200:].mean() for r in fixed])
    assert late_fix < 1.5 and late_dr > 2 * late_fix
    # every fix an outlier 1 km off: the gate rejects them all, the estimate is the dead reckoning's
    outl = _runs(Noise(std_u=0.02, std_v=0.02, navigation=Navigation(
        **base, fix_period=2.0, fix_std=1.0, fix_delay=0.5, outlier_share=1.0, outlier_std=1000.0)), B=4,
        duration=60.0)
    for a, b in zip(dr, outl):
        np.testing.assert_array_equal(a.trace["x_nav"], b.trace["x_nav"])


def test_the_filter_update_is_the_scalar_kalman_update():
    dx, dy, s = fix_update(4.0, 1.0, -2.0, 1.0, 9.0)
    assert (dx, dy, s) == pytest.approx((0.8, -1.6, 0.8))
    assert fix_update(4.0, 10.0, 0.0, 1.0, 9.0) == pytest.approx((0.0, 0.0, 4.0))  # 10 > 3 sqrt(5): rejected


def test_draws_are_keyed_by_cell_and_replicate_never_the_law():
    nav = Navigation(heading_bias_std=0.01, initial_std=1.0, fix_period=1.0, fix_std=1.0, outlier_share=0.1,
                     outlier_std=10.0)
    a = navigation_batch(nav, 50, 0.05, 0, ["line", "line", "circle"], ["none"] * 3, [0, 1, 0])
    b = navigation_batch(nav, 50, 0.05, 0, ["line", "line", "circle"], ["none"] * 3, [0, 1, 0])
    np.testing.assert_array_equal(a.NB, b.NB)
    np.testing.assert_array_equal(a.ND, b.ND)
    assert not np.array_equal(a.NB[0], a.NB[1]) and not np.array_equal(a.NB[0], a.NB[2])


def test_the_law_sees_the_estimate_the_metrics_score_the_truth():
    from bench.controllers.lqr import LQRController

    nav = Navigation(heading_bias_std=0.02, initial_std=2.0, fix_period=5.0, fix_std=1.5, fix_delay=1.0,
                     outlier_share=0.05, outlier_std=15.0, process_noise=0.01)
    noise = Noise(std_psi=0.0087, std_u=0.01, std_v=0.01, std_r=0.002, navigation=nav)
    a = _runs(noise, duration=20.0, engine="numba", law=LQRController(), case="line")[0]
    b = _runs(noise, duration=20.0, engine="numpy", law=LQRController(), case="line")[0]
    for col in ("x", "y", "x_nav", "psi_nav", "nav_error", "tau_u_cmd"):
        np.testing.assert_allclose(a.trace[col], b.trace[col], rtol=1e-9, atol=1e-9)
    # the law's position error signal is computed from the estimate, not the truth
    e_true = np.hypot(a.trace["x"] - a.trace["x_d"], a.trace["y"] - a.trace["y_d"])
    assert np.all(np.isfinite(a.trace["nav_error"])) and a.trace["nav_error"][0] > 0
    assert not np.allclose(e_true, np.hypot(a.trace["x_nav"] - a.trace["x_d"], a.trace["y_nav"] - a.trace["y_d"]))


def test_bad_navigation_input_names_the_field():
    with pytest.raises(ScenarioError, match=r"noise\.navigation\.fix_std.*positive"):
        parse_noise({"navigation": {"fix_period": 2.0}}, "suite.toml")
    with pytest.raises(ScenarioError, match=r"noise\.std_x.*0 with \[noise\.navigation\]"):
        parse_noise({"std_x": 0.1, "navigation": {}}, "suite.toml")
    with pytest.raises(ScenarioError, match=r"unknown key 'noise\.navigation\.gps'"):
        parse_noise({"navigation": {"gps": 1.0}}, "suite.toml")


def _ocean_batch(law, engine, duration=5.6):
    """The ocean suite's transit in two waters (propeller map, envelope, navigation with delayed fixes, a
    sheared current and waves, 20 Hz), ``duration`` s, on ``engine``."""
    from bench import registry
    from bench.studies.plan import plan_runs

    plan = plan_runs(suite="ocean", controllers=[law], cases=["transit", "loiter"],
                     disturbances=["tidal+waves-1m"], duration=duration)
    cls = registry.controllers.get(law)
    ctrl = cls(model=plan.model, **plan.gains.get(law, {}))
    cases = plan.cases * 2
    dists = [registry.disturbances.get(d) for d in ("tidal+waves-1m", "tidal+waves-1m", "waves-2m", "waves-2m")]
    return simulate_batch(ctrl, cases, dists, plan.params, plan.settings, plant=plan.plant, engine=engine,
                          metrics=True)


def test_a_compute_law_in_the_hybrid_loop_sees_the_navigation_the_numpy_loop_gives():
    """The hybrid loop (the law through compute(), the navigation carried between segments in S) against the
    numpy loop and the compiled law (``lqr``: its allocation divides by the surge it measured), on the ocean
    suite's settings: one semantics, to rounding. The first fix (at 5 s, 1 s late) falls inside the 5.6 s."""
    from test_engine import assert_same_run

    hybrid, slow, fast = (_ocean_batch("lqr", e) for e in ("hybrid", "numpy", "numba"))
    assert [r.engine for r in hybrid] == ["hybrid"] * 4
    for a, b, c in zip(hybrid, slow, fast):
        assert a.status == "ok" and a.trace["nav_error"][0] > 0.0
        # a fix arrived (the error jumps at t = 5 s: the filter's correction), so the ring buffers were carried
        jump = np.abs(np.diff(a.trace["nav_error"]))[int(round(5.0 / 0.05)) - 1]
        assert jump > 10 * np.median(np.abs(np.diff(a.trace["nav_error"])))
        assert_same_run(a, b)
        assert_same_run(a, c)
        for key, value in b.metrics.items():
            if not key.startswith("compute_time"):
                assert a.metrics[key] == pytest.approx(value, rel=1e-9, abs=1e-12, nan_ok=True), key
