"""Issue 21, section 2: a smooth ocean current that varies in space (bench/sim/currents.py, docs/ocean.md).

Oracles: the smooth fluctuation is analytic in time, so one seed gives the same current at 10 and 20 Hz
control (every other 20 Hz sample is the 10 Hz one) and, in a run, the plant meets it identically; its
variance is the stationary one and its RMS rate the integral of w^2 S over the represented band (and
close to gm2_std w_n, the continuous process's); the gradient and the turn follow their formulas on the
reference path; the currents of before issue 21 are drawn exactly as they were (a re-implementation here).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import quad

from bench.errors import ScenarioError
from bench.scenarios.disturbances import Current, Disturbance, load_disturbance, resolve_disturbance
from bench.scenarios.references import reference_columns, resolve_case
from bench.sim.currents import current_batch, current_samples, reference_path, smooth_components

MISSIONS = ("figure-eight", "loiter", "survey", "transit")


def _batch(dist: str, Tc: float, duration: float = 180.0):
    cases = [resolve_case(c) for c in MISSIONS]
    R = reference_columns([c.coefficients() for c in cases])
    return current_batch([resolve_disturbance(dist)] * 4, list(MISSIONS), int(round(duration / Tc)), Tc, 7, None, R)


@pytest.mark.parametrize("dist", ["tidal", "waves-1m", "tidal+waves-1m"])
def test_one_seed_gives_the_same_water_at_10_and_20_hz(dist):
    c10, c20 = _batch(dist, 0.1), _batch(dist, 0.05)
    assert c10.shape == (4, 1802, 2) and c20.shape == (4, 3602, 2)
    np.testing.assert_allclose(c20[:, ::2], c10[:, :1801], rtol=0, atol=1e-12)
    assert np.ptp(np.hypot(c10[..., 0], c10[..., 1])) > 0.05  # it does vary


def test_the_first_order_current_still_depends_on_the_control_period_the_smooth_one_not():
    """The reason for gm2_*: current-varying's exact AR(1) draws differ with the grid (issue 21's complaint)."""
    c10, c20 = _batch("current-varying", 0.1, 60.0), _batch("current-varying", 0.05, 60.0)
    assert np.abs(c20[:, ::2] - c10[:, :601]).max() > 0.01


def test_the_currents_of_before_are_drawn_as_before():
    """Re-implementation of issue 12's formulas: constant speed, AR(1) Gauss-Markov on the control grid."""
    const = current_samples(resolve_disturbance("current-0.3").current, 50, 0.05)
    np.testing.assert_array_equal(const, np.tile([0.3 * math.cos(math.pi / 2), 0.3 * math.sin(math.pi / 2)], (50, 1)))
    cur = resolve_disturbance("current-varying").current
    got = current_samples(cur, 200, 0.05, 3, "survey", "current-varying")
    from bench.sim.currents import current_seed_sequence

    z = np.random.Generator(np.random.PCG64(current_seed_sequence(3, "survey", "current-varying"))).standard_normal(200)
    a = math.exp(-0.05 / 30.0)
    w = [0.1 * z[0]]
    for k in range(1, 200):
        w.append(a * w[-1] + 0.1 * math.sqrt(1 - a * a) * z[k])
    speed = 0.3 + np.array(w)
    np.testing.assert_array_equal(got[:, 1], speed * math.sin(math.pi / 2))
    assert "gm2_std" not in cur.as_dict()  # its logged configuration is unchanged


def test_smooth_fluctuation_variance_and_rate_match_its_spectrum():
    cur = Current(speed=0.0, gm2_std=0.05, gm2_omega=0.05, gm2_zeta=0.7)
    wn, z = 0.05, 0.7
    psd = lambda w: 1.0 / ((wn * wn - w * w) ** 2 + (2 * z * wn * w) ** 2)  # noqa: E731
    band = 10 * wn
    rate_share = quad(lambda w: w * w * psd(w), 0, band, limit=200)[0] / quad(psd, 0, band, limit=200)[0]
    rates = []
    for seed in range(20):
        w, a, _ = smooth_components(cur, seed, "survey", "x").T
        assert (a * a / 2).sum() == pytest.approx(0.05 ** 2, rel=1e-12)  # the stationary variance, exactly
        rates.append((a * a * w * w / 2).sum())
    # stratified draws: the mean rate variance is the band's integral (to its sampling error)
    assert np.mean(rates) == pytest.approx(0.05 ** 2 * rate_share, rel=0.03)
    # the continuous process's RMS rate is gm2_std w_n; the band [0, 10 w_n] holds about 95 % of it
    assert math.sqrt(np.mean(rates)) == pytest.approx(0.05 * wn, rel=0.08)
    # a realisation in time: sample variance over a long record (many correlation times)
    t = np.arange(0, 200_000, 5.0)
    s = current_samples(cur, len(t), 5.0, 1, "c", "d")[:, 0]
    assert np.std(s) == pytest.approx(0.05, rel=0.1)


def test_tidal_gradient_and_turn_follow_their_formulas_on_the_path():
    tidal = resolve_disturbance("tidal").current
    still = Current(speed=tidal.speed, direction=tidal.direction, turn_rate=tidal.turn_rate,
                    gradient=tidal.gradient, gradient_direction=tidal.gradient_direction)  # no fluctuation
    case = resolve_case("transit")
    n, Tc = 1601, 0.05
    path = reference_path(reference_columns([case.coefficients()]), n, Tc)[0]
    c = current_samples(still, n, Tc, path=path)
    t = np.arange(n) * Tc
    speed = 0.25 + 0.002 * path[:, 0]  # grows northwards: x_d = 1.5 t on the transit
    theta = math.pi / 2 + tidal.turn_rate * t
    np.testing.assert_allclose(np.hypot(c[:, 0], c[:, 1]), speed, rtol=1e-12)
    np.testing.assert_allclose(np.arctan2(c[:, 1], c[:, 0]), theta, rtol=1e-12)
    assert math.degrees(tidal.turn_rate * 180.0) == pytest.approx(30.0)


def test_tidal_stays_in_its_documented_range_on_the_missions():
    """docs/ocean.md: 0.25-0.5 m/s plus the fluctuation, on each mission over its own duration."""
    for case_id in MISSIONS:
        case = resolve_case(case_id)
        for seed in range(3):
            n = int(round(case.duration / 0.05)) + 2
            path = reference_path(reference_columns([case.coefficients()]), n, 0.05)[0]
            c = current_samples(resolve_disturbance("tidal").current, n, 0.05, seed, case_id, "tidal", path=path)
            sp = np.hypot(c[:, 0], c[:, 1])
            assert 0.05 < sp.min() and sp.max() < 0.65, (case_id, seed, sp.min(), sp.max())
            assert np.abs(np.diff(sp)).max() / 0.05 < 0.03  # m/s^2: smooth (current-varying: ~0.1-0.8)


def test_bad_smooth_current_fields_name_the_field(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text('id = "bad"\n[current]\nspeed = 0.2\ngm2_omega = -1.0\n')
    with pytest.raises(ScenarioError, match=r"current\.gm2_omega.*-1\.0.*positive"):
        load_disturbance(p)
    p.write_text('id = "bad"\n[waves]\nheight = 1.0\nperiod = 6.0\n')
    with pytest.raises(ScenarioError, match=r"missing field 'waves\.depth'"):
        load_disturbance(p)
    p.write_text('id = "bad"\n[waves]\nheight = 1.0\nperiod = 6.0\ndepth = 3\nswell = 1\n')
    with pytest.raises(ScenarioError, match=r"unknown key 'waves\.swell'"):
        load_disturbance(p)


def test_the_plant_meets_the_same_tidal_water_at_10_and_20_hz():
    """Through the harness: a law that declares the current known gets exactly the plant's array."""
    from bench.scenarios import SimSettings
    from bench.sim import harness

    seen = {}
    orig = harness.current_batch

    def spy(*a, **k):
        seen[a[3]] = orig(*a, **k)
        return seen[a[3]]

    from bench.controllers.lqr import LQRController

    try:
        harness.current_batch = spy
        for Tc in (0.1, 0.05):
            harness.simulate_batch(LQRController(), [resolve_case("transit")], [resolve_disturbance("tidal")],
                                   settings=SimSettings(dt=0.05, control_period=Tc, duration=10.0), keep_trace=False,
                                   engine="numpy")
    finally:
        harness.current_batch = orig
    np.testing.assert_allclose(seen[0.05][:, ::2], seen[0.1][:, :101], atol=1e-12)


def test_a_disturbance_without_water_gets_no_array():
    assert current_batch([Disturbance(id="none")], ["c"], 10, 0.05) is None
