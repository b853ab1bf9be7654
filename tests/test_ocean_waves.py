"""Issue 21, section 3: wave orbital velocity at depth from a seeded JONSWAP spectrum (bench/sim/waves.py).

Oracles: the spectrum's zeroth moment gives back H_s (4 sqrt(m_0)); the sampled velocity's variance
equals the integral of the depth-attenuated spectrum w^2 exp(-2 k z) S(w) (stratified draws: unbiased,
checked over seeds to their standard error); its periodogram's band powers match the spectrum's band
integrals; each component decays as exp(-k z); the issue's regular-wave figure (2 m, 6 s at 3 m: about
0.75 m/s) comes out of the same formula; the shipped seas' RMS at 3 m depth.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import quad

from bench.scenarios.disturbances import Waves, resolve_disturbance
from bench.sim.waves import G, jonswap, velocity_spectrum, wave_components, wave_velocity


@pytest.mark.parametrize("hs, tp", [(1.0, 6.0), (2.0, 8.0), (3.0, 10.0)])
def test_jonswap_gives_back_its_significant_height(hs, tp):
    m0 = quad(lambda w: jonswap(w, hs, tp), 0.05, 30.0, limit=400)[0]
    assert 4.0 * math.sqrt(m0) == pytest.approx(hs, rel=0.01)  # DNV's normalisation A_g = 1 - 0.287 ln gamma
    wp = 2 * math.pi / tp
    grid = np.linspace(0.3 * wp, 3 * wp, 2001)
    assert grid[np.argmax(jonswap(grid, hs, tp))] == pytest.approx(wp, rel=0.01)  # the peak at w_p


@pytest.mark.parametrize("name", ["waves-1m", "waves-2m"])
def test_rms_orbital_velocity_at_depth_is_the_integral_of_the_attenuated_spectrum(name):
    waves = resolve_disturbance(name).waves
    assert waves.depth == 3.0
    target = quad(lambda w: velocity_spectrum(w, waves), 0.01, 20.0, limit=400)[0]  # m^2/s^2
    t = np.arange(0.0, 3600.0, 0.1)
    var = []
    for seed in range(24):
        comps = wave_components(waves, seed, "transit", name)
        u = wave_velocity(comps, t, np.zeros_like(t))
        var.append(np.mean(u * u))
        assert np.mean(u * u) == pytest.approx((comps[:, 2] ** 2).sum() / 2, rel=0.03)  # the record's own sum
    se = np.std(var, ddof=1) / math.sqrt(len(var))
    assert abs(np.mean(var) - target) < 3 * se + 0.005 * target, (np.mean(var), target, se)


def test_sampled_spectrum_matches_jonswap_within_the_sampling_error():
    waves = resolve_disturbance("waves-1m").waves
    dt, n = 0.25, 2 ** 16  # 4.5 h record at 4 Hz
    t = np.arange(n) * dt
    wp = 2 * math.pi / waves.period
    edges = wp * np.array([0.6, 0.8, 0.9, 1.0, 1.1, 1.25, 1.5, 2.0])
    ratios = []
    for seed in range(8):
        u = wave_velocity(wave_components(waves, seed, "survey", "waves-1m"), t, np.zeros_like(t))
        spec = np.abs(np.fft.rfft(u)) ** 2 * 2 * dt / n  # one-sided, per Hz
        w = 2 * math.pi * np.fft.rfftfreq(n, dt)
        dw = w[1] - w[0]
        got = [spec[(w >= a) & (w < b)].sum() * dw / (2 * math.pi) for a, b in zip(edges[:-1], edges[1:])]
        want = [quad(lambda x: velocity_spectrum(x, waves), a, b)[0] for a, b in zip(edges[:-1], edges[1:])]
        ratios.append(np.array(got) / np.array(want))
    ratios = np.array(ratios)
    # per band: 3 to 16 components, each drawn inside its 0.065 rad/s band: the mean over seeds is unbiased
    mean, se = ratios.mean(axis=0), ratios.std(axis=0, ddof=1) / math.sqrt(len(ratios))
    assert np.all(np.abs(mean - 1.0) < 3 * se + 0.03), (mean, se)
    # one seed's band powers scatter (40 components, a sharp peak: up to ~40 % per band, docs/ocean.md), but
    # not by a factor: no band is empty or doubled
    assert np.all((ratios > 0.2) & (ratios < 2.0)), ratios


def test_each_component_decays_as_exp_minus_kz():
    shallow = Waves(height=2.0, period=6.0, depth=0.0)
    deep = Waves(height=2.0, period=6.0, depth=3.0)
    a, b = wave_components(shallow, 1, "c", "d"), wave_components(deep, 1, "c", "d")
    np.testing.assert_array_equal(a[:, [0, 1, 3]], b[:, [0, 1, 3]])  # same draws at both depths
    np.testing.assert_allclose(b[:, 2] / a[:, 2], np.exp(-a[:, 0] ** 2 / G * 3.0), rtol=1e-12)


def test_the_issues_regular_wave_figure():
    """2 m, 6 s at 3 m: w a exp(-k z) = 1.047 * 1 * 0.725 = 0.76 m/s (OCEAN.md: about 0.75)."""
    w = 2 * math.pi / 6.0
    assert w * 1.0 * math.exp(-w * w / G * 3.0) == pytest.approx(0.75, abs=0.02)


def test_waves_travel_along_their_direction_and_are_seeded_per_cell():
    waves = resolve_disturbance("waves-1m").waves
    c = wave_components(waves, 0, "survey", "waves-1m")
    np.testing.assert_array_equal(c, wave_components(waves, 0, "survey", "waves-1m"))
    assert not np.array_equal(c, wave_components(waves, 0, "transit", "waves-1m"))
    # a crest moves at the phase speed g / w: the field at (t + dt, x + c dt) equals it at (t, x) per component
    one = c[12:13]
    w, k = one[0, 0], one[0, 1]
    t, x = np.array([3.0]), np.array([5.0])
    assert wave_velocity(one, t + 0.7, x + (w / k) * 0.7)[0] == pytest.approx(wave_velocity(one, t, x)[0], abs=1e-12)
