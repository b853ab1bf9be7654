"""Missions, reference kinds and ocean currents (issue 12, sections 2 and 3), against oracles.

* the generalised reference kernel gives the paper's line and circle by their
  analytic formulas, bit for bit, and the Lissajous figure by its own;
* the survey's polynomial pieces: continuous position and three derivatives
  at every joint, derivatives equal to finite differences of the position,
  the legs and spacing as written, padding adds nothing, numba == numpy;
* every mission is feasible on remus-prestero with its actuators, turns no
  tighter than 1.25 x the measured full-rudder radius;
* currents: a vehicle at rest in the water drifts with the current exactly
  (the integral of the piecewise-linear samples), on both plants; the
  Gauss-Markov speed has its stationary spread and correlation time; draws are
  keyed by seed, case and disturbance (common random numbers).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from bench import registry
from bench.control import Controller
from bench.errors import ScenarioError
from bench.scenarios import SimSettings
from bench.scenarios.disturbances import Current, Disturbance, load_disturbance
from bench.scenarios.feasibility import limits_for, reference_warnings
from bench.scenarios.operation import load_actuators
from bench.scenarios.references import (Case, LawnmowerReference, LineReference, load_case, reference_columns,
                                        reference_kernel)
from bench.scenarios.tables import data_dir
from bench.sim.currents import current_samples
from bench.sim.engine import jit_function
from bench.sim.harness import simulate, simulate_batch

MISSIONS = ("transit", "loiter", "survey", "figure-eight")


def test_line_and_circle_are_their_analytic_formulas_bit_for_bit():
    t = np.linspace(0.0, 30.0, 3001)
    line = registry.cases.get("line").evaluate(t)
    np.testing.assert_array_equal(line[0], [t, t])
    np.testing.assert_array_equal(line[1], np.ones((2, len(t))))
    c = registry.cases.get("circle").evaluate(t)
    assert np.array_equal(c[0, 0], np.cos(t)) and np.array_equal(c[1, 0], -np.sin(t))
    np.testing.assert_allclose(c[0, 1], np.sin(t), atol=1e-15)
    assert len(registry.cases.get("circle").coefficients()) == 10  # no pieces for the paper's cases


def test_lissajous_figure_eight():
    case = registry.cases.get("figure-eight")
    t = np.linspace(0.0, 170.0, 1701)
    e = case.evaluate(t)
    w = 0.0375
    np.testing.assert_allclose(e[0, 0], 40 * np.sin(w * t), atol=1e-12)
    np.testing.assert_allclose(e[0, 1], 20 * np.sin(2 * w * t), atol=1e-12)
    np.testing.assert_allclose(e[3, 1], -20 * (2 * w) ** 3 * np.cos(2 * w * t), atol=1e-12)


def test_survey_is_c3_with_the_legs_as_written():
    case = registry.cases.get("survey")
    ref = case.reference
    c = case.coefficients()
    n = (len(c) - 10) // 18
    assert n == 2 * ref.legs - 1
    joints = [c[10 + 18 * j + 1] for j in range(n - 1)]
    eps = 1e-7
    for tj in joints:  # left and right limits at each joint agree, for position and three derivatives
        left, right = case.evaluate(np.array([tj - eps])), case.evaluate(np.array([tj + eps]))
        np.testing.assert_allclose(left, right, atol=2e-6)
    t = np.linspace(1.0, 179.0, 17801)
    e = case.evaluate(t)
    h = t[1] - t[0]
    for d in range(3):  # each derivative is the finite difference of the one before
        np.testing.assert_allclose(np.gradient(e[d], h, axis=1)[:, 2:-2], e[d + 1][:, 2:-2], atol=5e-4)
    # the legs: 60 m north, 20 m east, 60 m south, 20 m east, 60 m north
    t_leg = 60.0 / 1.5
    start = case.evaluate(np.array([0.0, t_leg, t_leg + 30, 2 * t_leg + 30, 2 * t_leg + 60]))[0, :, :].T
    np.testing.assert_allclose(start, [[0, 0], [60, 0], [60, 20], [0, 20], [0, 40]], atol=1e-9)
    jerk = np.hypot(*e[3])
    assert jerk.max() < 0.05  # bounded third derivative (m/s^3)


def test_transit_is_out_and_back_with_a_smooth_port_turn():
    """60 m north from 5 m east of the start, a 30 s U-turn to port, south on the track 20 m west (y = -15 m)."""
    case = registry.cases.get("transit")
    t = np.array([0.0, 40.0, 70.0, 120.0])
    e = case.evaluate(t)
    np.testing.assert_allclose(e[0].T, [[0, 5], [60, 5], [60, -15], [-15, -15]], atol=1e-9)
    np.testing.assert_allclose(e[1].T, [[1.5, 0], [1.5, 0], [-1.5, 0], [-1.5, 0]], atol=1e-9)
    for tj in (40.0, 70.0):  # position and three derivatives continuous at both ends of the turn
        np.testing.assert_allclose(case.evaluate(np.array([tj - 1e-7])), case.evaluate(np.array([tj + 1e-7])),
                                   atol=2e-6)
    tt = np.linspace(40.0, 70.0, 3001)
    v, a = case.evaluate(tt)[1:3]
    signed = (v[0] * a[1] - v[1] * a[0]) / np.hypot(v[0], v[1]) ** 3  # 1/m; NED: < 0 turns to port
    assert signed[1:-1].max() < 0.0 and 1.0 / -signed.min() > limits_for("remus-prestero").min_turn_radius


def test_padding_adds_nothing_and_numba_equals_numpy():
    survey = registry.cases.get("survey")
    for short in (registry.cases.get("line"), registry.cases.get("transit")):  # no piece; 3 pieces of 5
        R = reference_columns([short.coefficients(), survey.coefficients()])
        assert R.shape == (len(survey.coefficients()), 2)
        kern = jit_function(reference_kernel)
        for t in (0.0, 12.3, 55.0, 95.0, 179.9):
            padded = reference_kernel(t, *R[:, 0])
            alone = reference_kernel(t, *short.coefficients())
            np.testing.assert_array_equal(np.array(padded, dtype=float), np.array(alone, dtype=float))
            np.testing.assert_allclose(kern(t, *R[:, 1]), np.array(reference_kernel(t, *R[:, 1]), dtype=float),
                                       rtol=1e-13, atol=1e-12)


@pytest.mark.parametrize("mission", MISSIONS)
def test_every_mission_is_feasible_on_remus_prestero(mission):
    plant = registry.plants.get("remus-prestero")
    act = load_actuators(data_dir() / "actuators" / "remus-prestero.toml")
    case = registry.cases.get(mission)
    assert reference_warnings(case, None, plant.params(), act, plant=plant) == []
    # the same check flags the paper's circle on this plant (1 m radius, 1 rad/s)
    if mission == "loiter":
        w = reference_warnings(registry.cases.get("circle"), None, plant.params(), act, plant=plant)
        assert any("min_turn_radius 7.3 m" in x for x in w) and any("thrust" in x for x in w)


def test_the_missions_turn_radius_floor_is_the_measured_one():
    from bench.studies.manoeuvre import min_turn_radius

    r15 = min_turn_radius("remus-prestero")
    assert abs(limits_for("remus-prestero").min_turn_radius - 1.25 * r15) < 0.05


def test_a_bad_lawnmower_is_rejected(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text('id = "bad"\n[reference]\nkind = "lawnmower"\nlegs = 0\n')
    with pytest.raises(ScenarioError, match="'reference.legs': found 0, expected a positive integer"):
        load_case(p)
    p.write_text('id = "bad"\n[reference]\nkind = "spiral"\n')
    with pytest.raises(ScenarioError, match="reference.kind"):
        load_case(p)


# --- currents -------------------------------------------------------------------------------------------
def zero_law(x, y, psi, u, v, r, x_d, y_d, x_d1, y_d1, x_d2, y_d2, x_d3, y_d3):
    zero = 0.0 * x
    return zero, zero, zero > 1.0


class Idle(Controller):
    name = "idle"
    kernel = staticmethod(zero_law)


class IdleToo(Idle):
    name = "idle-too"


@pytest.mark.parametrize("plant_name", ["remus-prestero", "remus-3dof"])
def test_a_vehicle_at_rest_in_the_water_drifts_with_the_current(plant_name):
    """No thrust, no rudder, starting with the water's velocity: it moves with the water, x(t) = int c dt."""
    plant = registry.plants.get(plant_name)
    dist = registry.disturbances.get("current-varying")
    Tc, T = 0.05, 20.0
    C = current_samples(dist.current, int(T / Tc) + 2, Tc, 0, "drift", dist.id)
    case = Case(id="drift", duration=T, initial_state=(0.0, 0.0, 0.4, *(np.array(
        [[math.cos(0.4), math.sin(0.4)], [-math.sin(0.4), math.cos(0.4)]]) @ C[0]), 0.0),
        reference=LineReference())
    settings = SimSettings(dt=0.01, control_period=Tc, log_rate=20.0)
    run = simulate(Idle(), case, dist, settings=settings, plant=plant)
    expected = np.concatenate([[[0.0, 0.0]], np.cumsum(0.5 * (C[1:-1] + C[:-2]) * Tc, axis=0)])
    np.testing.assert_allclose(np.stack([run.trace["x"], run.trace["y"]], axis=1), expected, atol=1e-9)
    np.testing.assert_allclose(run.trace["r"], 0.0, atol=1e-12)


def test_current_draws_are_common_random_numbers_and_gauss_markov():
    cur = Current(speed=0.3, direction=0.0, gm_std=0.1, gm_time=30.0)
    a = current_samples(cur, 400_000, 0.05, 0, "survey", "current-varying")
    assert np.allclose(a[:, 1], 0.0, atol=1e-15)
    w = a[:, 0] - 0.3
    assert abs(w.std() - 0.1) < 0.01
    lag = int(30.0 / 0.05)
    rho = np.corrcoef(w[:-lag], w[lag:])[0, 1]
    assert abs(rho - math.exp(-1.0)) < 0.05  # the correlation decays by e over the correlation time
    b = current_samples(cur, 1000, 0.05, 0, "survey", "current-varying")
    np.testing.assert_array_equal(a[:1000], b)  # a shorter run sees the first samples of a longer one
    assert not np.array_equal(b, current_samples(cur, 1000, 0.05, 0, "loiter", "current-varying"))
    assert not np.array_equal(b, current_samples(cur, 1000, 0.05, 1, "survey", "current-varying"))
    # two laws in the harness meet the same current: the same drift
    dist = registry.disturbances.get("current-varying")
    case = Case(id="drift", duration=5.0, reference=LineReference())
    settings = SimSettings(dt=0.01, control_period=0.05, log_rate=20.0)
    plant = registry.plants.get("remus-prestero")
    r1 = simulate_batch(Idle(), [case], [dist], settings=settings, plant=plant)[0]
    r2 = simulate_batch(IdleToo(), [case], [dist], settings=settings, plant=plant)[0]
    np.testing.assert_array_equal(r1.trace["y"], r2.trace["y"])
    assert r1.trace["y"][-1] > 0.5  # it moved (east, with the current)


def test_current_files_and_the_paper_disturbances(tmp_path):
    c03 = registry.disturbances.get("current-0.3")
    assert c03.current == Current(speed=0.3, direction=math.pi / 2)
    assert "current" not in registry.disturbances.get("constant").as_dict()  # the paper's logged config unchanged
    with pytest.raises(ScenarioError, match="'current.speed': found -0.3"):
        p = data_dir() / "disturbances" / "current-0.3.toml"
        bad = p.read_text().replace("speed = 0.3", "speed = -0.3")
        tmp = tmp_path / "bad-current.toml"
        tmp.write_text(bad)
        load_disturbance(tmp)
    assert isinstance(Disturbance(id="x").current, type(None))


def test_the_hybrid_loops_compiled_reference_is_the_numpy_reference():
    """The reference a ``compute()`` law is handed in the hybrid loop (:func:`reference_batch`, compiled, one element
    at a time) is :func:`reference_kernel` on the batch's columns, on every shipped case padded to the longest, at
    piece boundaries and inside pieces."""
    from bench.scenarios.references import reference_batch

    cases = [registry.cases.get(c) for c in registry.cases.names()]
    R = reference_columns([c.coefficients() for c in cases])
    assert R.shape[0] > 10 + 18  # pieces present
    bounds = sorted({float(b) for b in R[10::18].ravel()} | {float(b) for b in R[11::18].ravel()} - {math.inf})
    kern = jit_function(reference_batch)
    for t in [0.0, 0.05, 12.3, 55.0, 179.95] + [b for b in bounds if b < 400.0][:20]:
        expected = np.array(reference_kernel(t, *R), dtype=float)
        got = kern(t, R)
        assert got.shape == (8, len(cases))
        np.testing.assert_allclose(got, expected, rtol=1e-13, atol=1e-12)
