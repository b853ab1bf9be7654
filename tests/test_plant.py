"""Plant oracles: analytic surge decay, the python-control linearisation, purity, batches."""

from __future__ import annotations

import subprocess
import sys

import control
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from bench.sim.harness import rk4_step
from bench.plants.remus import PAPER, PRESTERO2001, RemusParams, as_iosys, rhs


def test_surge_decay_matches_analytic_solution():
    """tau = 0, u(0) = u0, v = r = 0: u(t) = u0 exp(M_1 X_u t), x(t) its integral."""
    u0 = 1.5
    t_end = 5.0
    sol = solve_ivp(lambda t, x: rhs(t, x, np.zeros(2), PAPER), (0, t_end), [0, 0, 0, u0, 0, 0],
                    method="DOP853", rtol=1e-12, atol=1e-14, dense_output=True)
    t = np.linspace(0, t_end, 11)
    lam = PAPER.M_1 * PAPER.X_u
    np.testing.assert_allclose(sol.sol(t)[3], u0 * np.exp(lam * t), rtol=1e-9)
    np.testing.assert_allclose(sol.sol(t)[0], u0 * (np.exp(lam * t) - 1) / lam, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(sol.sol(t)[[1, 2, 4, 5]], 0.0, atol=1e-14)


def test_rk4_step_matches_analytic_decay_to_fourth_order():
    """The harness's RK4 step: global error ratio ~ 2^4 when dt halves."""
    u0, t_end = 1.0, 2.0
    lam = PAPER.M_1 * PAPER.X_u
    P = np.array(PAPER.coefficients())[:, None]
    D = np.zeros((16, 1))
    errors = []
    for n in (50, 100):
        x = np.array([[0, 0, 0, u0, 0, 0]], float).T
        for k in range(n):
            x = rk4_step(x, k * t_end / n, t_end / n, np.zeros((2, 1)), P, D)
        errors.append(abs(x[3, 0] - u0 * np.exp(lam * t_end)))
    assert 12 < errors[0] / errors[1] < 20


def _trim(U=1.5):
    """A forward trim: u = U, v = r = 0, tau_u balancing the surge damping."""
    x0 = np.array([0.0, 0.0, 0.3, U, 0.0, 0.0])
    u0 = np.array([-PAPER.X_u * U, 0.0])
    return x0, u0


def test_trim_is_an_equilibrium_of_the_velocity_dynamics():
    x0, u0 = _trim()
    np.testing.assert_allclose(rhs(0, x0, u0, PAPER)[3:], 0.0, atol=1e-12)


def test_plant_agrees_with_its_python_control_linearisation():
    """Small perturbations about a forward trim: f(x0 + dx, u0 + du) - f(x0, u0) ~ A dx + B du."""
    x0, u0 = _trim()
    sys = control.nlsys(lambda t, x, u, params: rhs(t, x, u, PAPER), None, inputs=2, states=6, outputs=6)
    lin = control.linearize(sys, x0, u0)
    A, B = np.asarray(lin.A), np.asarray(lin.B)
    rng = np.random.default_rng(1)
    for scale in (1e-3, 1e-4):
        dx = scale * rng.standard_normal(6)
        du = scale * rng.standard_normal(2) * 10
        exact = rhs(0, x0 + dx, u0 + du, PAPER) - rhs(0, x0, u0, PAPER)
        linear = A @ dx + B @ du
        # the remainder is second order in the perturbation
        assert np.linalg.norm(exact - linear) <= 50 * scale**2 * (1 + np.linalg.norm(linear) / scale)
    # the structure: sway is unactuated, and the linearisation is controllable about a forward trim
    np.testing.assert_allclose(B[4], 0.0, atol=1e-9)
    np.testing.assert_allclose(B[3, 0], PAPER.M_1, rtol=1e-6)
    np.testing.assert_allclose(B[5, 1], PAPER.M_3, rtol=1e-6)
    # heading and velocities (position is a pure integrator of them) are controllable
    ctrb = control.ctrb(A[2:, 2:], B[2:])
    assert np.linalg.matrix_rank(ctrb) == 4


def test_rhs_is_pure_and_batched():
    rng = np.random.default_rng(2)
    X = rng.standard_normal((6, 5))
    U = rng.standard_normal((2, 5))
    Dd = rng.standard_normal((2, 5))
    X_copy = X.copy()
    out = rhs(0.0, X, U, PAPER, Dd)
    assert out.shape == (6, 5)
    np.testing.assert_array_equal(X, X_copy)
    for b in range(5):
        np.testing.assert_allclose(out[:, b], rhs(0.0, X[:, b], U[:, b], PAPER, Dd[:, b]), rtol=1e-15)
    # per-element parameter columns
    P = np.stack([PAPER.coefficients(), PAPER.scaled(X_u=1.2).coefficients()] * 2 + [PAPER.coefficients()], axis=1)
    out2 = rhs(0.0, X, U, P, Dd)
    np.testing.assert_allclose(out2[:, 1], rhs(0.0, X[:, 1], U[:, 1], PAPER.scaled(X_u=1.2), Dd[:, 1]))


def test_disturbances_enter_as_eq_36():
    x = np.array([0, 0, 0.1, 0.5, 0.1, 0.2])
    u = np.array([3.0, 1.0])
    base = rhs(0, x, u, PAPER)
    moved = rhs(0, x, u, PAPER, np.array([0.2, 0.15]))
    np.testing.assert_allclose(moved - base, [0, 0, 0, 0.2, 0, 0.15], atol=1e-15)


def test_paper_parameters_and_derived_quantities():
    assert PAPER.name == "paper"
    assert PAPER.M_2 * PAPER.a_13 == pytest.approx(-0.476, abs=1e-3)  # docs/equations.md section 4
    assert PAPER.a_23 == pytest.approx(PAPER.m - PAPER.Y_vdot)
    assert set(RemusParams.units()) == {"m", "I_z", "X_u", "Y_v", "N_r", "X_udot", "Y_vdot", "N_rdot"}


@pytest.mark.parametrize("field, value, expected", [
    ("m", -1.0, "positive"), ("X_u", 2.0, "negative"), ("N_rdot", float("nan"), "finite")])
def test_bad_parameters_name_field_value_and_expectation(field, value, expected):
    kwargs = PAPER.as_dict() | {field: value}
    with pytest.raises(ValueError, match=rf"plant parameter '{field}': found .*expected a .*{expected}"):
        RemusParams(**kwargs)


# ---------------------------------------------------------------------------
# plants.remus.as_iosys: the plant as a python-control system
# ---------------------------------------------------------------------------
def _turning_trim(U=1.5, R=0.2, p=PAPER):
    """A forward-moving, turning trim: u = U, r = R, v from the sway balance of eq (2), inputs balancing."""
    V = -p.a_13 * U * R / p.Y_v  # Y_v v + a_13 u r = 0
    x0 = np.array([3.0, -2.0, 0.4, U, V, R])
    u0 = np.array([-(p.X_u * U + p.a_23 * V * R), -(p.N_r * R + p.a_12 * U * V), 0.0, 0.0])
    return x0, u0


def _analytic_jacobians(x0, p=PAPER):
    """d(rhs)/dx and d(rhs)/d(tau_u, tau_r, d_1, d_2) of eqs (1), (2), (36), differentiated by hand."""
    _, _, psi, u, v, r = x0
    c, s = np.cos(psi), np.sin(psi)
    A = np.zeros((6, 6))
    A[0, 2:5] = [-u * s - v * c, c, -s]
    A[1, 2:5] = [u * c - v * s, s, c]
    A[2, 5] = 1.0
    A[3, 3:] = [p.M_1 * p.X_u, p.M_1 * p.a_23 * r, p.M_1 * p.a_23 * v]
    A[4, 3:] = [p.M_2 * p.a_13 * r, p.M_2 * p.Y_v, p.M_2 * p.a_13 * u]
    A[5, 3:] = [p.M_3 * p.a_12 * v, p.M_3 * p.a_12 * u, p.M_3 * p.N_r]
    B = np.zeros((6, 4))
    B[3, 0], B[5, 1] = p.M_1, p.M_3  # controls, eq (2)
    B[3, 2], B[5, 3] = 1.0, 1.0  # disturbances, eq (36)
    return A, B


@pytest.mark.parametrize("params", [PAPER, PRESTERO2001], ids=lambda p: p.name)
@pytest.mark.parametrize("turn_rate", [0.0, 0.2])
def test_as_iosys_linearises_to_the_analytic_jacobian_about_a_forward_trim(params, turn_rate):
    sys = as_iosys(params)
    x0, u0 = _turning_trim(R=turn_rate, p=params)
    # a trim: the velocities are at rest, the vehicle moves forward and turns at r
    f0 = sys.dynamics(0.0, x0, u0)
    np.testing.assert_allclose(f0[3:], 0.0, atol=1e-12)
    assert f0[2] == turn_rate and np.hypot(f0[0], f0[1]) > 1.4
    lin = control.linearize(sys, x0, u0)
    A, B = _analytic_jacobians(x0, params)
    np.testing.assert_allclose(lin.A, A, rtol=0, atol=1e-5)  # forward differences, eps = 1e-6
    np.testing.assert_allclose(lin.B, B, rtol=0, atol=1e-6)
    np.testing.assert_allclose(lin.C, np.eye(6), rtol=0, atol=1e-9)  # the output is the state
    np.testing.assert_array_equal(lin.D, np.zeros((6, 4)))
    # sway is unactuated; heading and velocities are controllable from (tau_u, tau_r) about the trim
    assert not lin.B[4].any()
    assert np.linalg.matrix_rank(control.ctrb(lin.A[2:, 2:], lin.B[2:, :2])) == 4


def test_as_iosys_names_parameters_and_its_one_plant_definition():
    sys = as_iosys()
    assert sys.name == "remus-paper"
    assert sys.input_labels == ["tau_u", "tau_r", "d_1", "d_2"]
    assert sys.state_labels == ["x", "y", "psi", "u", "v", "r"] == sys.output_labels
    assert sys.params == {k: v for k, v in PAPER.as_dict().items() if k != "name"}
    # its dynamics are the plant's rhs, disturbances included (eq 36)
    rng = np.random.default_rng(3)
    for _ in range(5):
        x, u = rng.standard_normal(6), rng.standard_normal(4)
        np.testing.assert_array_equal(sys.dynamics(0.0, x, u), rhs(0.0, x, u[:2], PAPER, u[2:]))
    # a parameter set by name, and one coefficient overridden per call as python-control does
    x0, u0 = _turning_trim(R=0.2)
    by_name = control.linearize(as_iosys("prestero2001"), x0, u0)
    by_override = control.linearize(sys, x0, u0, params={"N_rdot": PRESTERO2001.N_rdot})
    np.testing.assert_array_equal(by_name.A, by_override.A)
    assert by_override.B[5, 1] == pytest.approx(PRESTERO2001.M_3) and PRESTERO2001.M_3 > 4 * PAPER.M_3
    with pytest.raises(ValueError, match=r"parameter set 'remus': expected one of "
                                         r"\['paper', 'prestero-identified', 'prestero2001'\]"):
        as_iosys("remus")
    with pytest.raises(ValueError, match=r"plant parameter 'X_u': found 1.0, expected a negative number"):
        sys.dynamics(0.0, x0, u0, params={"X_u": 1.0})


def test_as_iosys_simulates_the_analytic_disturbed_surge():
    """tau = 0, d_1 = 0.2 m/s^2 from rest: u(t) = (d_1 / -lam)(1 - exp(lam t)), lam = M_1 X_u (eq 36)."""
    sys = as_iosys()
    T = np.linspace(0.0, 5.0, 11)
    U = np.tile(np.array([[0.0], [0.0], [0.2], [0.0]]), (1, T.size))
    resp = control.input_output_response(sys, T, U, np.zeros(6), solve_ivp_method="DOP853",
                                         solve_ivp_kwargs={"rtol": 1e-12, "atol": 1e-14})
    lam = PAPER.M_1 * PAPER.X_u
    np.testing.assert_allclose(resp.outputs[3], 0.2 / -lam * (1 - np.exp(lam * T)), rtol=1e-9, atol=1e-13)
    np.testing.assert_allclose(resp.outputs[[1, 2, 4, 5]], 0.0, atol=1e-14)


def test_importing_the_plant_and_the_lqr_does_not_import_python_control():
    code = "import sys, bench.plants.remus, bench.controllers.lqr; print('control' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
