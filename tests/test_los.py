"""The LOS law (controllers/los.py): ALOS guidance, reference model, model-free autopilots (L1)-(L11).

Oracles: the law's output does not move when its nominal model does (``model =
"none"``); the reference model's step response and steady state (analytic, a
critically damped second-order filter); the feed-forwards ``r_d = chi_d'`` and
``a_d = r_d'`` by central differences along the plant's own flow; the
conditional integration's bound (analytic); the smallest signed angle across the
circle's unbounded path angle; the gains files; the issue's target on the suite
``remus`` (transit in a 0.3 m/s cross-current, steady-state RMS at most 0.10 m).
"""

from __future__ import annotations

from dataclasses import asdict, replace

import numpy as np
import pytest

from bench import registry
from bench.cli import main
from bench.control import Information, check_controller
from bench.scenarios import reference_kernel
from bench.scenarios.gains import gain_overrides, load_gains
from bench.sim.harness import rk4_step
from bench.controllers.los import LOSController, LOSGains
from bench.plants.remus import PAPER, PRESTERO2001

P = np.array(PAPER.coefficients())[:, None]
D0 = np.zeros((16, 1))
STATE = {name: i for i, name in enumerate(LOSController.state_names)}


def _out(ctrl, t, x, z, R):
    return ctrl.compute(t, x, np.array(reference_kernel(t, *R)), z)


def _flow_derivative(ctrl, name, t, x, z, R, h=1e-5):
    """d(signal)/dt along the plant's flow with the control held and the integrators advancing."""
    out = _out(ctrl, t, x, z, R)
    xp = rk4_step(x, t, h, out.tau, P, D0)
    xm = rk4_step(x, t, -h, out.tau, P, D0)
    sp = _out(ctrl, t + h, xp, z + h * out.z_dot, R).signals[name]
    sm = _out(ctrl, t - h, xm, z - h * out.z_dot, R).signals[name]
    return out, (sp - sm) / (2 * h)


def _case(name):
    return registry.cases.get(name).coefficients()[:, None]


# ---------------------------------------------------------------------------
# the information contract: no model term
# ---------------------------------------------------------------------------
def test_los_declares_no_model_ground_velocity_unknown_current():
    assert LOSController.information == Information(model="none", velocity="ground", current="unknown", preview=0.0)
    check_controller(LOSController())


@pytest.mark.parametrize("case", ["line", "circle", "loiter"])
def test_los_output_does_not_change_with_the_nominal_model(case):
    """model = "none": the same state gives the same command on the paper's model, Prestero's and a scaled one."""
    rng = np.random.default_rng(3)
    B = 8
    x = np.vstack([rng.normal(0, 2, (2, B)), rng.uniform(-np.pi, np.pi, (1, B)), rng.uniform(0.5, 2, (1, B)),
                   rng.normal(0, 0.2, (2, B))])
    z = rng.normal(0, 0.1, (len(STATE), B))
    ref = np.array(reference_kernel(3.1, *_case(case)[:, 0]))[:, None] * np.ones((1, B))
    models = (PAPER, PRESTERO2001, PAPER.scaled(X_u=3.0, Y_v=0.2, N_r=5.0, Y_vdot=2.0, N_rdot=0.1))
    outs = [LOSController(model=m).compute(3.1, x, ref, z) for m in models]
    for o in outs[1:]:
        np.testing.assert_array_equal(o.tau, outs[0].tau)
        np.testing.assert_array_equal(o.z_dot, outs[0].z_dot)
    assert np.all(np.isfinite(outs[0].tau))


# ---------------------------------------------------------------------------
# the reference model (L7)
# ---------------------------------------------------------------------------
def test_reference_model_steady_state_is_the_command():
    """At z_chi = chi_r - gamma_p, z_r = 0 the filter rests (z' = 0) and chi_d = chi_r (the LOS command, (L3))."""
    g = LOSGains()
    ctrl = LOSController()
    R = _case("offset-line")
    x = np.array([[2.0, 0.7, 0.3, 1.1, 0.05, 0.02]]).T
    beta_hat = 0.04
    out = _out(ctrl, 4.0, x, np.zeros((len(STATE), 1)), R)
    e_n = float(out.signals["e_n"][0])
    delta = -np.arctan(e_n / g.Delta) - beta_hat  # chi_r - gamma_p, (L3)
    z = np.zeros((len(STATE), 1))
    z[STATE["beta_hat"]], z[STATE["z_chi"]] = beta_hat, delta
    out = _out(ctrl, 4.0, x, z, R)
    assert out.z_dot[STATE["z_chi"], 0] == 0.0 and out.z_dot[STATE["z_r"], 0] == pytest.approx(0.0, abs=1e-15)
    crab = float(out.signals["crab"][0])
    assert crab == pytest.approx(np.arctan2(0.05, 1.1))
    gamma_p = 0.0  # the offset line runs along x
    assert float(out.signals["psi_d"][0]) + crab == pytest.approx(gamma_p + delta, abs=1e-15)


def test_reference_model_step_response_is_critically_damped():
    """Held state, held reference: chi_d - gamma_p follows delta (1 - (1 + omega_d t) exp(-omega_d t)) (zeta_d = 1)."""
    g = LOSGains(omega_d=2.0, zeta_d=1.0, gamma_h=0.0)
    ctrl = LOSController(gains=g)
    R = _case("line")
    t0 = 2.0
    x = np.array([[1.0, 2.5, 0.0, 1.0, 0.0, 0.0]]).T  # left of the 45 deg line: e_n > 0
    z = np.zeros((len(STATE), 1))
    h, T = 2e-4, 3.0
    delta = None
    for _ in range(int(round(T / h))):
        out = _out(ctrl, t0, x, z, R)
        if delta is None:
            delta = -np.arctan(float(out.signals["e_n"][0]) / g.Delta)
        z = z + h * out.z_dot
    w = g.omega_d
    expected = delta * (1 - (1 + w * T) * np.exp(-w * T))
    assert abs(delta) > 0.5  # a real step
    assert z[STATE["z_chi"], 0] == pytest.approx(expected, rel=1e-3)
    assert z[STATE["z_r"], 0] == pytest.approx(delta * w * w * T * np.exp(-w * T), rel=1e-3)


@pytest.mark.parametrize("case", ["line", "offset-line", "circle", "figure-eight"])
def test_feedforwards_are_the_derivatives_of_the_command(case):
    """r_d = d chi_d / dt and a_d = d r_d / dt along the plant's flow, the integrators advancing by (L4), (L7).

    With c_crab = 0, psi_d = chi_d. a_d is recovered from tau_r of (L9) with K_p = K_d = K_i = 0
    (then tau_r = I_r a_d): this checks gamma_p', gamma_p'' (L1) and the filter's states.
    """
    R = _case(case)
    x = np.array([[0.4, -0.3, 0.5, 1.2, 0.1, 0.2]]).T
    z = np.array([[0.05], [0.0], [0.0], [0.1], [-0.2]])
    g = LOSGains(crab_feedforward=0.0)
    out, dpsi_d = _flow_derivative(LOSController(gains=g), "psi_d", 1.3, x, z, R)
    np.testing.assert_allclose(dpsi_d[0], out.signals["r_d"][0], rtol=1e-6, atol=1e-8)
    quiet = replace(g, omega_psi=1e-9, k_i_psi=0.0)
    out, dr_d = _flow_derivative(LOSController(gains=quiet), "r_d", 1.3, x, z, R)
    a_d = out.tau[1, 0] / quiet.I_r
    assert abs(a_d) > 1e-2
    np.testing.assert_allclose(dr_d[0], a_d, rtol=1e-5, atol=1e-7)


# ---------------------------------------------------------------------------
# anti-windup (L11)
# ---------------------------------------------------------------------------
def test_conditional_integration_stops_the_integrators_at_the_actuators_reach():
    """A held error: each integrator grows until its command reaches the reach, then stops there (analytic bound).

    tau_r* = I_r (a_d - K_d (r - r_d) - K_p e_psi - K_i I) with a_d = r = r_d = 0 reaches +tau_r_max
    at I = (-K_p e_psi - tau_r_max / I_r) / K_i (e_psi < 0); tau_u* = m_u (-k_u e_u - k_ui I_u)
    reaches -tau_u_max at I_u = (tau_u_max / m_u - k_u e_u) / k_ui (e_u > 0). Without the clamp
    both integrators would grow without bound under a held error.
    """
    g = LOSGains(tau_r_max=500.0, tau_u_max=4.0, gamma_h=0.0)
    ctrl = LOSController(gains=g)
    t = 0.0
    ref = np.array(reference_kernel(t, *_case("offset-line")[:, 0]))[:, None]  # a line along x at 1 m/s
    e_psi, e_u = -0.05, 0.01
    x = np.array([[ref[0, 0], ref[1, 0], e_psi, 1.0 + e_u, 0.0, 0.0]]).T  # on the reference point, heading off
    z = np.zeros((len(STATE), 1))
    K_p = g.omega_psi ** 2
    first = ctrl.compute(t, x, ref, z)
    assert 0 < first.tau[1, 0] < g.tau_r_max and -g.tau_u_max < first.tau[0, 0] < 0  # within reach at first
    h = 0.001
    for _ in range(5000):  # 5 s: both integrators reach their bound within 2 s
        out = ctrl.compute(t, x, ref, z)
        z = z + h * out.z_dot
        z[STATE["z_chi"]] = z[STATE["z_r"]] = 0.0  # hold the reference model at rest: a_d = r_d = 0, psi_d = 0
    out = ctrl.compute(t, x, ref, z)
    assert float(out.signals["e_psi"][0]) == pytest.approx(e_psi) and float(out.signals["e_u"][0]) == pytest.approx(e_u)
    bound_psi = (-K_p * e_psi - g.tau_r_max / g.I_r) / g.k_i_psi
    assert bound_psi < 0 and abs(z[STATE["int_e_psi"], 0] - bound_psi) <= h * abs(e_psi) * 1.0001
    assert out.tau[1, 0] == g.tau_r_max and out.z_dot[STATE["int_e_psi"], 0] == 0.0
    bound_u = (g.tau_u_max / g.m_u - g.k_u * e_u) / g.k_ui
    assert bound_u > 0 and abs(z[STATE["int_e_u"], 0] - bound_u) <= h * e_u * 1.0001
    assert out.tau[0, 0] == -g.tau_u_max and out.z_dot[STATE["int_e_u"], 0] == 0.0
    # an error that drives the command back within reach is integrated at once
    back = x.copy()
    back[2], back[3] = -e_psi, 1.0 - e_u
    z_dot = ctrl.compute(t, back, ref, z).z_dot
    assert z_dot[STATE["int_e_psi"], 0] == pytest.approx(-e_psi) and z_dot[STATE["int_e_u"], 0] == pytest.approx(-e_u)


# ---------------------------------------------------------------------------
# angles, frames, gains
# ---------------------------------------------------------------------------
def test_heading_error_is_the_smallest_signed_angle_across_the_circles_laps():
    """The circle's path angle grows without bound: psi + 2 pi k and any lap give the same command."""
    ctrl = LOSController()
    R = _case("circle")
    z = np.array([[0.01], [0.0], [0.0], [0.2], [0.05]])
    for lap in (0, 3, 11):
        t = 0.7 + 2 * np.pi * lap  # the circle's reference at 1 rad/s: the same point every lap
        base = None
        for k in (-7, 0, 5):
            x = np.array([[0.2, 0.9, 2.9 + 2 * np.pi * k, 1.0, 0.1, 0.3]]).T
            out = _out(ctrl, t, x, z, R)
            e = float(out.signals["e_psi"][0])
            assert -np.pi <= e < np.pi
            if base is None:
                base = out
            np.testing.assert_allclose(out.tau, base.tau, rtol=1e-9, atol=1e-9)
            np.testing.assert_allclose(e, float(base.signals["e_psi"][0]), atol=1e-9)


def test_los_errors_are_in_the_reference_points_path_frame():
    """(L2): on the circle at t = 0 from its centre the vehicle is 1 m to the left of the reference's tangent.

    The reference model starts on the path's direction (z = 0: psi_d = gamma_p = pi/2) and is pulled
    towards the LOS command chi_r = pi/2 - atan(1 / Delta) (L3), (L7).
    """
    ctrl = LOSController()
    g = ctrl.gains
    out = _out(ctrl, 0.0, np.zeros((6, 1)), np.zeros((len(STATE), 1)), _case("circle"))
    assert out.signals["e_s"][0] == pytest.approx(0.0, abs=1e-12)
    assert out.signals["e_n"][0] == pytest.approx(1.0)
    assert out.signals["psi_d"][0] == pytest.approx(np.pi / 2)
    assert out.z_dot[STATE["z_r"], 0] == pytest.approx(-g.omega_d ** 2 * np.arctan(1.0 / g.Delta))


def test_los_gains_are_checked():
    with pytest.raises(ValueError, match="gain 'crab_feedforward': found 0.5, expected 0 or 1"):
        LOSGains(crab_feedforward=0.5)
    with pytest.raises(ValueError, match="gain 'I_r': found 0.0, expected a finite positive number"):
        LOSGains(I_r=0.0)
    with pytest.raises(ValueError, match="gain 'tau_r_max': found -1.0, expected a finite non-negative number"):
        LOSGains(tau_r_max=-1.0)


def test_the_paper_gains_file_holds_the_defaults_and_the_paper_suite_names_it():
    from bench.scenarios.suites import resolve_suite

    name, values = load_gains("datasets/gains/los-paper.toml")
    assert name == "los"
    defaults = asdict(LOSGains())
    assert set(values) == set(defaults) - {"speed_min"}
    assert all(defaults[k] == v for k, v in values.items())
    assert dict(resolve_suite("paper").gains) == {"los": "datasets/gains/los-paper.toml"}


def test_los_remus_gains_file_is_accepted_and_tracks_at_remus_scale(tmp_path):
    """datasets/gains/los-remus.toml: `--gains` accepts it; with it LOS acquires a line 20 m off at 1.5 m/s.

    On the plant the file is for: Prestero's REMUS with its propeller and rudder (10 N, 15 deg), no
    noise. (On remus-3dof, whose linear drag needs 13.2 N at 1.5 m/s, the file's 10 N reach holds
    1.14 m/s: the along-track error grows; the cross-track error still vanishes.)
    """
    name, values = load_gains("datasets/gains/los-remus.toml")
    assert name == "los"
    ctrl = LOSController(**gain_overrides(LOSController, values, "los-remus"))
    assert ctrl.gains.Delta >= 10 * LOSGains().Delta  # an order of magnitude (PEERS.md section 1)
    case = tmp_path / "remus-line.toml"
    case.write_text('id = "remus-line"\nduration = 200.0\ninitial_state = [0.0, 0.0, 0.0, 1.5, 0.0, 0.0]\n'
                    '[reference]\nkind = "line"\nx0 = 0.0\ny0 = 20.0\nvx = 1.5\nvy = 0.0\n')
    out = tmp_path / "runs"
    assert main(["run", "--controller", "los", "--case", str(case), "--disturbance", "none",
                 "--gains", "datasets/gains/los-remus.toml", "--plant", "remus-prestero", "--actuators",
                 "remus-prestero", "--out", str(out),
                 "--no-recordings", "-q", "--control-period", "0.05", "--log-rate", "20"]) == 0
    import pandas as pd

    m = pd.read_csv(out / "metrics.csv")
    assert m.loc[0, "status"] == "ok"
    assert m.loc[0, "ss_max_error"] < 0.05  # acquired, within 5 cm over the last 10 s
    assert m.loc[0, "peak_tau_r"] <= ctrl.gains.tau_r_max  # the command stays within the rudder's reach


def test_transit_in_a_cross_current_on_prestero_meets_the_issue_target(tmp_path):
    """Issue 17 section 3: on the suite remus, transit in current-0.3, steady-state RMS <= 0.10 m, in the 1 m tube."""
    out = tmp_path / "r"
    assert main(["run", "--suite", "remus", "--controller", "los", "--case", "transit", "--disturbance",
                 "current-0.3", "--out", str(out), "--clean", "--no-recordings", "--no-report", "-q"]) == 0
    import pandas as pd

    m = pd.read_csv(out / "metrics.csv")
    assert m.loc[0, "status"] == "ok"
    assert m.loc[0, "ss_rms_error"] <= 0.10
    assert m.loc[0, "ss_max_error"] < 1.0
