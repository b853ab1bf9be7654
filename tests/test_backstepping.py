"""Offset-point backstepping in Aguiar & Hespanha's form (controllers/backstepping.py, (B1)-(B10)).

Oracles: the Lyapunov derivative (B9) and the closed loop (B6) the unpublished
derivation claims, each checked by central differences along the plant's own
flow (as ``tests/test_smc.py`` checks the SMC surfaces); the singular set (B10)
in closed form; the reduction to Aguiar and Hespanha's law with equal masses;
the steady along-track offset on a line, solved by hand from (B2), (B6); the
REMUS-scale gains' pole placement and their measured claims on the suite ``remus``.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

from bench import registry
from bench.analysis.metrics import position_error
from bench.cli import main
from bench.control import Information
from bench.scenarios import SimSettings, reference_kernel
from bench.scenarios.gains import load_gains
from bench.sim.harness import simulate_batch
from bench.controllers.backstepping import BacksteppingController, BacksteppingGains, reversing_speed
from bench.plants.remus import PAPER, PARAMETER_SETS, rhs

REMUS_GAINS = "datasets/gains/backstepping-remus.toml"
#: Gains away from the defaults and from each other, so that no term hides behind another's value.
ODD = BacksteppingGains(k_e=0.7, k_phi1=1.3, k_phi2=2.1, k_z=3.0, delta_1=-0.2)
#: PEERS.md's law (c_e = 1, no integral), and with the weight c_e and the integral of the position error.
FORMS = {"k_i=0": ODD, "k_i=0.4,c_e=0.3": replace(ODD, k_i=0.4, c_e=0.3)}
MODELS = ["paper", "prestero-identified"]
CASES = ["line", "offset-line", "circle", "figure-eight", "loiter"]


def _out(ctrl, t, x, R, z):
    return ctrl.compute(t, x, np.array(reference_kernel(t, *R)), z)


def _random_states(rng, R, t, n=200):
    """States about the reference at t in forward flight (u in 0.3-2.5 m/s), errors of metres and radians."""
    ref = np.array(reference_kernel(t, *R))
    x = np.empty((6, n))
    x[0] = ref[0] + 2.0 * rng.standard_normal(n)
    x[1] = ref[1] + 2.0 * rng.standard_normal(n)
    x[2] = np.arctan2(ref[3], ref[2]) + 1.0 * rng.standard_normal(n)
    x[3] = rng.uniform(0.3, 2.5, n)
    x[4] = 0.3 * rng.standard_normal(n)
    x[5] = 0.3 * rng.standard_normal(n)
    return x


def _flow_difference(ctrl, model, t, x, R, z, names, h=1e-6):
    """d(signal)/dt along remus-3dof's own rhs with the law's tau held: (s(t + h, x + h f) - s(t - h, x - h f)) / 2h.

    The integrator states ``z`` advance with the law's own ``z_dot`` (``p - p_d``).
    """
    out = _out(ctrl, t, x, R, z)
    f = rhs(t, x, out.tau, model)
    plus = _out(ctrl, t + h, x + h * f, R, z + h * out.z_dot).signals
    minus = _out(ctrl, t - h, x - h * f, R, z - h * out.z_dot).signals
    return out, {k: (plus[k] - minus[k]) / (2 * h) for k in names}


# ---------------------------------------------------------------------------
# the derivation
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("form", FORMS)
@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("case", CASES)
def test_lyapunov_derivative_is_b9(case, model, form):
    """V' = c_e (-k_e |e|^2 + e^T delta) - phi^T K_phi phi - k_z z2^2 (B9) at 200 random states.

    Central differences of V (B8) along the nominal plant's flow (the law's own
    model, which (B9) is a statement about) with tau held: one check of h0, b,
    the closed-form alpha_r' with u' from this tau_u, and tau_r at once. A term
    of r g cancelled or left in the wrong place, or a sign, fails it by orders
    of magnitude more than the 1e-6 allowed (the difference's own error is
    O(h^2): at most 1.4e-8 relative here, 1.4e-6 with h = 1e-5).
    """
    params, g = PARAMETER_SETS[model], FORMS[form]
    ctrl = BacksteppingController(model=params, gains=g)
    R = registry.cases.get(case).coefficients()[:, None]
    rng = np.random.default_rng(10 * CASES.index(case) + MODELS.index(model))
    t = 1.7 + 5.0 * rng.random()
    x = _random_states(rng, R, t)
    z = 3.0 * rng.standard_normal((2, x.shape[1]))  # the integral of p - p_d (m s)
    out, d = _flow_difference(ctrl, params, t, x, R, z, ["V"])
    s = out.signals
    expected = (g.c_e * (-g.k_e * (s["e_1"] ** 2 + s["e_2"] ** 2) + g.delta_1 * s["e_1"])
                - g.k_phi1 * s["e_u"] ** 2 - g.k_phi2 * s["e_v"] ** 2 - g.k_z * s["z2"] ** 2)
    assert not out.singular.any()
    assert np.min(np.abs(expected)) > 1e-3  # non-trivial points
    np.testing.assert_allclose(d["V"], expected, rtol=1e-6)


@pytest.mark.parametrize("form", FORMS)
@pytest.mark.parametrize("case", ["line", "circle", "figure-eight"])
def test_closed_loop_keeps_the_skew_term_b6(case, form):
    """phi' = -K_phi phi - e + r J phi + z2 b (B6): the quarter turn r J phi is left uncancelled.

    The earlier derivation cancelled all of r g and imposed phi' = -K_phi phi -
    e + z2 g; the difference, r J phi, is of the size of phi times r at these
    states, far above the tolerance.
    """
    g = FORMS[form]
    ctrl = BacksteppingController(gains=g)
    R = registry.cases.get(case).coefficients()[:, None]
    rng = np.random.default_rng(7)
    t = 2.3
    x = _random_states(rng, R, t)
    z = 3.0 * rng.standard_normal((2, x.shape[1]))
    out, d = _flow_difference(ctrl, PAPER, t, x, R, z, ["e_u", "e_v"])
    s = out.signals
    r, u, v = x[5], x[3], x[4]
    b1 = (PAPER.M_1 * PAPER.a_23 - 1.0) * v
    b2 = (1.0 + PAPER.M_2 * PAPER.a_13) * u - g.delta_1
    np.testing.assert_allclose(s["b_2"], b2, rtol=1e-12)
    phi1, phi2, z2 = s["e_u"], s["e_v"], s["z2"]
    skew = np.abs(r * phi1)
    assert np.median(skew) > 1e-2  # the term the test tells apart is there
    np.testing.assert_allclose(d["e_u"], -g.k_phi1 * phi1 - g.c_e * s["e_1"] + r * phi2 + z2 * b1, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(d["e_v"], -g.k_phi2 * phi2 - g.c_e * s["e_2"] - r * phi1 + z2 * b2, rtol=1e-6, atol=1e-7)


# ---------------------------------------------------------------------------
# the singular set (B10)
# ---------------------------------------------------------------------------
def test_the_old_pole_is_regular():
    """Running 0.524 u / k_e ahead of the reference point (where the earlier g_2 vanished) is regular now."""
    ctrl = BacksteppingController()
    u, k_e = 1.5, ctrl.gains.k_e
    c2 = 1.0 + PAPER.M_2 * PAPER.a_13
    e1 = c2 * u / k_e  # g_2 = M_2 a_13 u + w_1 - k_e e_1 = 0 with w_1 = u
    x = np.array([[e1, 0.0, 0.0, u, 0.0, 0.0]]).T
    ref = np.zeros((8, 1))
    ref[2] = u  # the reference point at the origin moving along x at u
    out = ctrl.compute(0.0, x, ref, ctrl.reset(1))
    assert not out.singular[0] and np.isfinite(out.tau).all()
    assert out.signals["b_2"][0] == pytest.approx(c2 * u - ctrl.gains.delta_1)


def test_singular_only_at_the_reversing_speed():
    """b_2 = (1 + M_2 a_13) u - delta_1 whatever the errors: zero at u = delta_1 / (1 + M_2 a_13) < 0 only.

    At 2000 random states (any errors, heading, sway, yaw rate; u from -3 to 3
    m/s) the law is singular exactly where |u - u_sing| < b_min / (1 + M_2 a_13);
    at u_sing itself tau_r is NaN and the message says that the vehicle reverses.
    """
    ctrl = BacksteppingController()
    g = ctrl.gains
    c2 = 1.0 + PAPER.M_2 * PAPER.a_13
    u_sing = reversing_speed(PAPER, g.delta_1)
    assert u_sing == pytest.approx(g.delta_1 / 0.5239, rel=1e-4) and u_sing < 0
    rng = np.random.default_rng(11)
    n = 2000
    x = rng.uniform(-5.0, 5.0, (6, n))
    x[3] = rng.uniform(-3.0, 3.0, n)
    x[3, :5] = u_sing  # a few exactly on the singular set
    ref = rng.uniform(-2.0, 2.0, (8, n))
    out = ctrl.compute(0.0, x, ref, rng.uniform(-5.0, 5.0, (2, n)))
    np.testing.assert_allclose(out.signals["b_2"], c2 * x[3] - g.delta_1, rtol=1e-12, atol=1e-15)
    expected = np.abs(c2 * x[3] - g.delta_1) < g.b_min
    assert out.singular.tolist() == expected.tolist() and expected[:5].all()
    assert np.isfinite(out.tau[:, ~expected]).all() and np.isnan(out.tau[1, expected]).all()
    assert (x[3, expected] < 0).all()  # reversing
    msg = ctrl.singular_message(12.5, out.signals, 0)
    assert msg.startswith("backstepping: |b_2| = ") and "at t = 12.500 s: the vehicle reverses" in msg
    assert f"b_2 = 0 at u = {u_sing:.3g} m/s" in msg


def test_equal_masses_give_aguiar_and_hespanhas_law():
    """With m - X_udot = m - Y_vdot: b = (0, -delta_1), alpha_r = N_2 / |delta_1|, never singular."""
    equal = replace(PAPER, X_udot=PAPER.Y_vdot, name="equal")
    ctrl = BacksteppingController(model=equal, gains=FORMS["k_i=0.4,c_e=0.3"])
    assert reversing_speed(equal, ODD.delta_1) == -np.inf
    rng = np.random.default_rng(5)
    x = rng.uniform(-3.0, 3.0, (6, 500))
    ref = rng.uniform(-2.0, 2.0, (8, 500))
    out = ctrl.compute(0.0, x, ref, rng.uniform(-5.0, 5.0, (2, 500)))
    assert not out.singular.any()
    np.testing.assert_allclose(out.signals["b_2"], -ODD.delta_1, rtol=1e-12)


# ---------------------------------------------------------------------------
# claims on runs
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("case", ["line", "offset-line"])
def test_steady_offset_on_a_line_is_delta_over_k_e_plus_c_e_over_k_phi1(case):
    """On a line, steady (r = 0, nu = w): (B2) gives phi = k_e e - delta and (B6) phi = -c_e K_phi^-1 e, so
    e = (delta_1 / (k_e + c_e / k_phi1), 0): 0.0333 m for the defaults, inside the ball |delta_1| / k_e."""
    ctrl = BacksteppingController()
    g = ctrl.gains
    (run,) = simulate_batch(ctrl, [registry.cases.get(case)], [registry.disturbances.get("none")],
                            settings=SimSettings())
    assert run.status == "ok", run.message
    tr = run.trace
    e = position_error(tr)[tr["t"] >= tr["t"][-1] - 10.0]
    expected = abs(g.delta_1) / (g.k_e + g.c_e / g.k_phi1)
    np.testing.assert_allclose(e, expected, rtol=1e-3)
    assert expected < abs(g.delta_1) / g.k_e


def test_integral_removes_the_offset_on_the_line():
    """With k_i > 0 the steady state on a line has xi' = p - p_d = 0: the offset point's bias and the
    constant disturbance (eq 37) leave under a tenth of the 0.0333 m without it (measured 0.2 mm)."""
    ctrl = BacksteppingController(k_i=0.5)
    runs = simulate_batch(ctrl, [registry.cases.get("line")] * 2,
                          [registry.disturbances.get("none"), registry.disturbances.get("constant")],
                          settings=SimSettings())
    for run in runs:
        assert run.status == "ok", run.message
        tr = run.trace
        assert position_error(tr)[tr["t"] >= tr["t"][-1] - 10.0].max() < 0.1 * 0.05 / 1.5


def test_remus_gains_file_places_the_position_loop_as_it_says():
    """datasets/gains/backstepping-remus.toml: a triple pole at omega = 0.4 rad/s of the linearised loop.

    (B2), (B3), (B6) with z2 = 0: s^3 + (k_phi + k_e) s^2 + (k_phi k_e + c_e + k_i) s + k_i k_phi; the
    file's comment claims (s + 0.4)^3. With PEERS.md's c_e = 1 no k_e, k_phi can bring it below 1 rad/s.
    """
    name, values = load_gains(REMUS_GAINS)
    assert name == "backstepping"
    g = BacksteppingController(**values).gains
    assert g.k_phi1 == g.k_phi2
    k = g.k_phi1
    poles = np.roots([1.0, k + g.k_e, k * g.k_e + g.c_e + g.k_i, g.k_i * k])
    np.testing.assert_allclose(poles.real, -0.4, atol=2e-3)  # a triple root: found to ~cbrt(eps)
    assert np.abs(poles.imag).max() < 2e-3
    paper = BacksteppingGains()
    assert np.abs(np.roots([1.0, 2 * paper.k_phi1, paper.k_phi1 * paper.k_e + paper.c_e])).min() >= 1.0
    assert g.k_z < paper.k_z  # the rudder cannot follow the paper-scale yaw-rate loop


@pytest.mark.parametrize("case, disturbance, rms_max", [("loiter", "none", 0.5), ("figure-eight", "none", 0.5),
                                                        ("transit", "current-0.3", 0.1)])
def test_remus_gains_on_the_suite_remus(case, disturbance, rms_max, tmp_path):
    """The suite remus with the REMUS gains: the loiter and figure-eight (singular with the earlier derivation)
    run, and the integral removes the current's offset on the transit.

    Measured (docs/peers.md): steady-state RMS 0.22 m (loiter), 0.13 m (figure-eight) in still water,
    0.026 m on the transit in current-0.3 (0.7-0.9 m without the integral); bounds about twice that, the
    transit's the issue's LOS target of 0.10 m.
    """
    out = tmp_path / "runs"
    assert main(["run", "--suite", "remus", "--controller", "backstepping", "--gains", REMUS_GAINS,
                 "--case", case, "--disturbance", disturbance, "--out", str(out), "--clean",
                 "--no-recordings", "--no-report", "-q"]) == 0
    m = pd.read_csv(out / "metrics.csv")
    assert m["status"].tolist() == ["ok"], m["message"].tolist()
    assert float(m["ss_max_error"].iloc[0]) < 1.0  # the tube
    assert float(m["ss_rms_error"].iloc[0]) < rms_max


# ---------------------------------------------------------------------------
# declarations and input checks
# ---------------------------------------------------------------------------
def test_information_is_declared():
    assert BacksteppingController.information == Information(model="nominal", velocity="ground",
                                                             current="unknown", preview=0.0)


def test_gains_are_checked():
    with pytest.raises(ValueError, match="gain 'delta_1': found 0.1, expected a finite negative number"):
        BacksteppingGains(delta_1=0.1)
    with pytest.raises(ValueError, match="gain 'delta_1': found 0.0, expected a finite negative number"):
        BacksteppingGains(delta_1=0.0)
    with pytest.raises(ValueError, match="gain 'k_e': found 0.0, expected a finite positive number"):
        BacksteppingGains(k_e=0.0)
    with pytest.raises(ValueError, match="gain 'b_min': found -1.0, expected a finite non-negative number"):
        BacksteppingGains(b_min=-1.0)
