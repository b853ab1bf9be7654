"""Offset-free NMPC (issue 17 section 3): the disturbance EKF, the detectability check, the trim check, a REMUS cell.

Oracles: the nominal model simulated with a known constant current and input
disturbance through the plant's own kernel (:func:`bench.plants.remus.remus_kernel`,
a fine RK4 independent of the EKF's one-step predictor) must be recovered by the
EKF (E3); Pannocchia and Rawlings' rank condition (E2) counted by hand (the
disturbances enter only the three velocity equations); the trim (E4) of the
paper's linear drag at REMUS speed, ``|X_u| 1.5 m/s = 13.2 N`` against a 10 N
thrust, must be refused with that figure; a REMUS cell in the 1 m tube.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from bench import registry
from bench.scenarios import SimSettings
from bench.scenarios.operation import load_actuators
from bench.sim.harness import simulate_batch
from bench.controllers.nmpc import NMPCController, NMPCGains
from bench.controllers.nmpc_estimator import DisturbanceEKF, detectability_rank, trim
from bench.plants.remus import PAPER, remus_kernel

IDENTIFIED = registry.plants.get("remus-3dof").params("prestero-identified")
REMUS_GAINS = "datasets/gains/nmpc-remus.toml"


def _simulate_model(model, x0, inputs, d, T_sample=0.05, h=0.001):
    """The nominal model in a constant disturbance ``d = (c_x, c_y, d_u, d_r)``: the state at every sample.

    ``inputs(t) -> (tau_u, tau_r)`` held over each sample; fine RK4 (``h`` s) of the plant kernel itself.
    """
    c_x, c_y, d_u, d_r = d
    coeffs = model.coefficients()

    def f(x, tau):
        return np.array(remus_kernel(x[2], x[3], x[4], x[5], tau[0], tau[1], d_u, d_r, c_x, c_y, 0.0, 0.0, *coeffs))

    x, out, taus = np.array(x0, dtype=float), [], []
    n_sub = int(round(T_sample / h))
    for k in range(len(inputs)):
        out.append(x.copy())
        tau = np.asarray(inputs[k], dtype=float)
        taus.append(tau)
        for _ in range(n_sub):
            k1 = f(x, tau)
            k2 = f(x + h / 2 * k1, tau)
            k3 = f(x + h / 2 * k2, tau)
            k4 = f(x + h * k3, tau)
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return np.array(out), np.array(taus)


def _run_ekf(ekf, states, taus, T_sample=0.05, noise=None, seed=0):
    rng = np.random.default_rng(seed)
    ekf.reset(1)
    held = np.zeros(2)
    history = []
    for k, x in enumerate(states):
        z = x + (rng.normal(0.0, noise) if noise is not None else 0.0)
        ekf.step(np.array([0]), z[:, None], held[:, None], np.array([T_sample if k else 0.0]))
        history.append(ekf.xhat[:, 0].copy())
        held = taus[k]
    return np.array(history)


def test_ekf_recovers_a_constant_current_and_yaw_disturbance_on_the_identified_model():
    """REMUS scale: a 0.3 m/s current (north-east), d_r = 0.02 rad/s^2, a weaving course, the suite's noise."""
    from bench.scenarios.gains import load_gains

    gains = NMPCGains(**load_gains(REMUS_GAINS)[1])
    d = (0.2, 0.22, 0.0, 0.02)
    n = 1200  # 60 s at 20 Hz
    t = 0.05 * np.arange(n)
    thrust = -IDENTIFIED.X_u * 1.5
    inputs = np.stack([np.full(n, thrust), 1.0 * np.sin(0.3 * t)], axis=1)  # a weave: the heading swings
    states, taus = _simulate_model(IDENTIFIED, [0, 0, 0, 1.5, 0, 0], inputs, d)
    noise = np.array([gains.meas_pos, gains.meas_pos, gains.meas_psi, gains.meas_vel, gains.meas_vel, gains.meas_r])
    est = _run_ekf(DisturbanceEKF.from_gains(gains, IDENTIFIED.coefficients()), states, taus, noise=noise)
    last = est[-200:].mean(axis=0)  # the last 10 s
    assert math.hypot(last[6] - d[0], last[7] - d[1]) < 0.03  # m/s
    assert abs(last[9] - d[3]) < 0.005  # rad/s^2
    assert last[8] == 0.0  # d_u is not estimated at REMUS scale (E2): it stays exactly zero
    assert np.abs(est[-200:, :2] - states[-200:, :2]).max() < 0.1  # filtered position within the noise (m)


def test_ekf_recovers_the_paper_constant_disturbance_exactly_measured():
    """Paper scale (defaults): eq (37)'s d_1 = 0.2 m/s^2, d_2 = 0.15 rad/s^2 on a 1 m/s circle, no noise."""
    g = NMPCGains()
    d = (0.0, 0.0, 0.2, 0.15)
    n = 400  # 20 s
    inputs = np.tile([-PAPER.X_u * 1.0 + 5.0, 2.0], (n, 1))
    states, taus = _simulate_model(PAPER, [0, 0, 0, 1.0, 0, 0], inputs, d)
    est = _run_ekf(DisturbanceEKF.from_gains(g, PAPER.coefficients()), states, taus)
    np.testing.assert_allclose(est[-1, 8:], d[2:], rtol=1e-3)
    assert est[-1, 6] == est[-1, 7] == 0.0  # no current at paper scale


def test_detectability_counts_what_the_velocity_equations_can_carry():
    """(E2): with the state over ground measured the disturbances enter only u', v', r': rank <= 3."""
    for model in (PAPER, IDENTIFIED):
        assert detectability_rank(model, [1, 1, 0, 1]) == 3  # the current and d_r: detectable
        assert detectability_rank(model, [0, 0, 1, 1]) == 2  # d_u and d_r: detectable
        assert detectability_rank(model, [1, 1, 1, 1]) == 3  # all four: not (rank 3 < 4)
        assert detectability_rank(model, [1, 1, 1, 0]) == 2  # current and d_u act alike on a straight trim
    with pytest.raises(ValueError, match=r"rank B_d = 3 < 4: not detectable"):
        NMPCController(IDENTIFIED, sigma_current=0.03, sigma_d_u=0.1, sigma_d_r=0.1)


def test_trim_of_a_line_and_a_turn_against_hand_values():
    """(E4) by hand: a line through a cross-current crabs into it; a turn adds the sway equilibrium's crab."""
    psi, u, tau_u, tau_r, u_r = trim(IDENTIFIED, 1.5, 0.0, 0.0, (0.0, 0.3, 0.0, 0.0))
    assert psi == pytest.approx(-math.atan2(0.3, 1.5))  # heads west of north, into the eastward current
    assert u_r == pytest.approx(math.hypot(1.5, 0.3))
    assert tau_u == pytest.approx(-IDENTIFIED.X_u * math.hypot(1.5, 0.3))
    assert tau_r == pytest.approx(0.0, abs=1e-12)
    assert u == pytest.approx(1.5 * math.cos(psi))  # the ground velocity on the body axis
    ratio = -PAPER.a_13 * 1.0 / PAPER.Y_v
    _, _, tau_u, tau_r, u_r = trim(PAPER, 1.0, 0.0, 1.0)
    assert u_r == pytest.approx(1.0 / math.sqrt(1 + ratio**2))
    assert tau_u == pytest.approx(-(PAPER.X_u * u_r + PAPER.a_23 * ratio * u_r))
    assert tau_r == pytest.approx(-(PAPER.N_r + PAPER.a_12 * ratio * u_r**2))


def test_an_infeasible_trim_is_refused_with_its_figures():
    """The paper's linear drag holds 1.5 m/s with |X_u| 1.5 = 13.2 N, beyond remus-prestero's 10 N: refused at t = 0;
    the identified model needs 3.6 N: accepted (the check reports it in the configuration)."""
    plant = registry.plants.get("remus-prestero")
    act = load_actuators("datasets/actuators/remus-prestero.toml")
    settings = SimSettings(dt=0.001, control_period=0.05, log_rate=20.0, duration=1.0, actuators=act)
    case, none = registry.cases.get("transit"), registry.disturbances.get("none")
    r = simulate_batch(NMPCController(PAPER), [case], [none], plant.params(), settings, plant=plant)[0]
    assert r.status == "singular" and r.t_end == pytest.approx(0.0)
    need = -PAPER.X_u * 1.5
    assert f"needs tau_u = {need:.3g} N" in r.message and "beyond the bound 10 N" in r.message, r.message
    assert "infeasible reference" in r.message and "'paper'" in r.message
    loose = simulate_batch(NMPCController(PAPER, trim_ratio_max=1.4), [case], [none], plant.params(), settings,
                           plant=plant)[0]
    assert loose.status == "ok", loose.message  # 13.2 N <= 1.4 x 10 N: accepted when the gain allows it
    ctrl = NMPCController(IDENTIFIED)
    r = simulate_batch(ctrl, [case], [none], plant.params(), settings, plant=plant)[0]
    assert r.status == "ok", r.message
    assert ctrl.config()["trim"][0]["tau_u_max_trim"] == pytest.approx(-IDENTIFIED.X_u * 1.5)


def test_a_remus_cell_in_the_tube_offset_free_in_a_current():
    """Suite remus's transit in the 0.3 m/s cross-current (40 s): in the 1 m tube, and the current estimated."""
    from bench.api import run

    res = run("nmpc", "transit", "current-0.3", suite="remus", model="remus-3dof:prestero-identified",
              gains=REMUS_GAINS, duration=40.0)
    assert res.status == "ok", res.message
    assert res.metrics["ss_max_error"] < 1.0  # the tube (m)
    assert res.metrics["ss_rms_error"] < 0.3  # the bound for this cell (m)
    tail = res.trace[res.trace["t"] > 30.0]
    assert abs(tail["c_y_hat"].mean() - 0.3) < 0.05  # the eastward current, estimated (m/s)
    assert (tail["u_water"] - tail["u"]).abs().max() < 0.15  # across the track: the fin sees about the ground surge
