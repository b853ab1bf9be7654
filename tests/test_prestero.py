"""Prestero's REMUS (``remus-prestero``) against its oracles (``../shared/docs/REMUS-PRESTERO.md``).

* straight flight at 3.86 N settles at ``sqrt(3.86 / 1.62)`` m/s;
* the harness converges to a tight ``solve_ivp`` (DOP853) solution of the
  continuous closed loop on this plant as the step shrinks;
* the sea-trial turn rate: about 10 deg/s at 4 deg rudder, 1.54 m/s (+-20 %);
* the sway-yaw linearisation about straight flight has one unstable
  eigenvalue of order 1 1/s (the hand formula checked against python-control's
  numerical linearisation of the plant);
* the allocation realises the commanded moment, with zero rudder at rest;
* numba == numpy on this plant with actuators and a current; the coefficient
  file is read strictly.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from bench import registry
from bench.control import Controller
from bench.scenarios import SimSettings
from bench.scenarios.disturbances import Disturbance
from bench.scenarios.operation import load_actuators
from bench.scenarios.references import Case, LineReference
from bench.scenarios.tables import data_dir
from bench.sim.engine import jit_function
from bench.sim.harness import simulate, simulate_batch
from bench.studies.manoeuvre import pull_out, turning_circle, zigzag
from bench.plants.prestero import (PRESTERO, PRESTERO_PLANT, load_parameter_sets, prestero_allocate, prestero_forces,
                             prestero_kernel, prestero_still_water, rhs, steady_turn, sway_yaw_linearisation)

PLANT = registry.plants.get("remus-prestero")
NONE = Disturbance(id="none")


def heading_law(x, y, psi, u, v, r, x_d, y_d, x_d1, y_d1, x_d2, y_d2, x_d3, y_d3, thrust, k_p, k_d):
    """A smooth heading hold on psi = 0 (a yaw moment, through the plant's allocation)."""
    zero = 0.0 * x
    return thrust + zero, -k_p * psi - k_d * r, zero > 1.0


class HeadingHold(Controller):
    name = "heading-hold"
    kernel = staticmethod(heading_law)

    def __init__(self, thrust=3.86, k_p=2.0, k_d=1.0):
        super().__init__()
        self.args = np.array([thrust, k_p, k_d])

    def kernel_args(self):
        return self.args


def test_the_plant_is_registered_with_its_inputs_and_two_parameter_sets():
    assert PLANT is PRESTERO_PLANT
    assert PLANT.input_names == ("thrust", "delta_r") and PLANT.input_units == ("N", "rad")
    assert set(PLANT.parameter_sets) == {"sea-tuned", "theoretical-drag"}
    th = PLANT.params("theoretical-drag")
    assert (th.Y_vv, th.N_rr, PLANT.params().Y_vv) == (-131.0, -9.4, -1310.0)
    assert all(PRESTERO.sources[n] for n in PRESTERO.units())  # every coefficient says where it comes from
    np.testing.assert_allclose(PRESTERO.mass_matrix, [[65.98, -1.93], [-1.93, 8.33]])


def test_straight_flight_at_prestero_thrust_settles_at_the_drag_balance_speed():
    """Analytic: u' = (T - 1.62 u^2) / (m - X_udot) from rest gives u = U tanh(t / tau), U = sqrt(T / 1.62)."""
    T = 3.86
    U = math.sqrt(T / 1.62)
    case = Case(id="straight", duration=60.0, reference=LineReference(vx=U))
    run = simulate(HeadingHold(T), case, NONE, settings=SimSettings(dt=0.01, control_period=0.05, log_rate=20.0),
                   plant=PLANT)
    assert run.status == "ok"
    tau = (PRESTERO.m - PRESTERO.X_udot) / (1.62 * U)
    t = run.trace["t"]
    np.testing.assert_allclose(run.trace["u"], U * np.tanh(t / tau), atol=1e-8)
    assert abs(run.trace["u"][-1] - 1.5436) < 1e-3
    np.testing.assert_array_equal(run.trace["r"], 0.0)  # straight flight is an (unstable) equilibrium


def continuous(controller, case, t_eval):
    law = jit_function(type(controller).kernel)
    f_plant, alloc = jit_function(prestero_still_water), jit_function(prestero_allocate)
    ref = jit_function(__import__("bench.scenarios.references", fromlist=["x"]).reference_kernel)
    args = tuple(float(a) for a in controller.kernel_args())
    rc = tuple(float(c) for c in case.coefficients())
    P = PRESTERO.coefficients()

    def f(t, s):
        out = law(*s, *ref(t, *rc), *args)
        a1, a2 = alloc(out[0], out[1], s[3], *P)
        return np.array(f_plant(s[2], s[3], s[4], s[5], a1, a2, 0.0, 0.0, *P))

    sol = solve_ivp(f, (0.0, float(t_eval[-1])), case.initial_state, method="DOP853", rtol=1e-10, atol=1e-12,
                    t_eval=t_eval)
    assert sol.status == 0
    return sol.y


def test_harness_converges_to_dop853_on_this_plant():
    """Turned 0.3 rad off course at 1.5 m/s, a heading hold brings it back; the fixed-step loop (ZOH, RK4)
    converges to the continuous closed loop at first order as the step shrinks."""
    case = Case(id="turn-back", duration=10.0, initial_state=(0.0, 0.0, 0.3, 1.5, 0.0, 0.0),
                reference=LineReference(vx=1.5))
    t_eval = np.arange(0, 251) / 25.0
    ref = continuous(HeadingHold(), case, t_eval)
    errors = []
    for h in (0.008, 0.004, 0.002):
        run = simulate(HeadingHold(), case, NONE, settings=SimSettings(dt=h, control_period=h, log_rate=25.0),
                       plant=PLANT)
        got = np.array([run.trace[k] for k in ("x", "y", "psi", "u", "v", "r")])
        errors.append(np.abs(got - ref).max())
    assert errors[0] / errors[1] > 1.7 and errors[1] / errors[2] > 1.7  # first order: ratio ~2
    assert errors[-1] < 2e-3


def test_sea_trial_turn_rate_at_4_deg_rudder():
    """Prestero's sea trial: about 10 deg/s at 4 deg rudder and 1.54 m/s (read off a graph, +-20 %)."""
    u, v, r = steady_turn(3.86, math.radians(4.0))
    assert 8.0 < abs(math.degrees(r)) < 12.0
    assert r < 0  # Prestero's sign: a positive rudder turns to port
    run = turning_circle("remus-prestero", 4.0)  # the harness reaches the same steady turn
    assert abs(run.figures["steady_turn_rate"] - abs(math.degrees(r))) < 0.05


def test_sway_yaw_linearisation_about_straight_flight_is_unstable():
    import control

    lam = np.linalg.eigvals(sway_yaw_linearisation(PRESTERO, 1.5436))
    assert np.sum(lam.real > 0) == 1 and 0.3 < lam.real.max() < 3.0  # of order 1 1/s (1.02)
    # the hand formula against python-control's numerical linearisation of the plant itself
    sys = control.nlsys(lambda t, x, u, params: rhs(t, x, u, PRESTERO), None, states=6, inputs=2, outputs=6)
    lin = control.linearize(sys, [0, 0, 0, 1.5436, 0, 0], [1.62 * 1.5436**2, 0.0])
    np.testing.assert_allclose(lin.A[4:, 4:], sway_yaw_linearisation(PRESTERO, 1.5436), rtol=1e-4)
    # (1e-4: the finite differences see the quadratic drag v|v|, whose slope is 0 only at v = 0 itself)


def test_manoeuvres_show_the_instability_and_the_steady_turn():
    tc = turning_circle("remus-prestero", 15.0)
    u, v, r = steady_turn(3.86, math.radians(15.0))
    assert abs(tc.figures["steady_radius"] - math.hypot(u, v) / abs(r)) < 0.01
    assert abs(tc.figures["drift_angle"] - math.degrees(math.atan2(v, u))) < 0.01
    assert tc.figures["tactical_diameter"] > 2 * tc.figures["steady_radius"] * 0.9
    po = pull_out("remus-prestero", 15.0)
    u0, v0, r0 = steady_turn(3.86, 0.0, guess=(1.5, 0.04, -0.1))  # the zero-rudder turn it settles into
    assert abs(po.figures["residual_turn_rate"] - abs(math.degrees(r0))) < 0.05 and abs(r0) > math.radians(3)
    stable = pull_out("remus-3dof", 15.0)  # the paper's model is directionally stable
    assert abs(stable.figures["residual_turn_rate"]) < 0.01
    zz = zigzag("remus-prestero", 10.0)
    assert zz.figures["first_overshoot"] > 0 and zz.figures["second_overshoot"] > 0


def test_allocation_realises_the_moment_and_is_zero_at_rest():
    P = PRESTERO.coefficients()
    u = np.array([0.0, 0.05, 0.25, 1.0, 1.5, 2.5, -1.5])
    thrust, delta = prestero_allocate(np.full(7, 2.0), np.full(7, 0.4), u, *P)
    np.testing.assert_array_equal(thrust, 2.0)
    assert delta[0] == 0.0 and np.all(np.isfinite(delta))
    tau_u, tau_r, tau_v = prestero_forces(u, 0.0, 0.0, thrust, delta, *P)
    ratio = tau_r / 0.4  # the realised share of the commanded moment: u^4 / (u^4 + u_alloc^4)
    np.testing.assert_allclose(ratio, u**4 / (u**4 + 0.25**4), rtol=1e-12)
    assert ratio[4] > 0.999  # at 1.5 m/s the moment is realised to 0.1 %
    np.testing.assert_allclose(tau_v, tau_r * 9.64 / -6.15, rtol=1e-12)  # the side force that comes with it


def test_kernel_without_current_is_the_still_water_kernel_bit_for_bit_and_drifts_with_a_current():
    rng = np.random.default_rng(1)
    s = rng.normal(size=(6, 20))
    a = rng.normal(size=(2, 20))
    P = PRESTERO.coefficients()
    z = np.zeros(20)
    k = prestero_kernel(s[2], s[3], s[4], s[5], a[0], a[1], z, z, z, z, z, z, *P)
    w = prestero_still_water(s[2], s[3], s[4], s[5], a[0], a[1], z, z, *P)
    for p, q in zip(k, w):
        np.testing.assert_array_equal(p, q)
    # at rest in the water (no thrust, no rudder), the vehicle moves with a constant current, exactly
    cur = np.array([0.3, -0.2])
    psi = 0.7
    u_c, v_c = math.cos(psi) * cur[0] + math.sin(psi) * cur[1], -math.sin(psi) * cur[0] + math.cos(psi) * cur[1]
    d = prestero_kernel(psi, u_c, v_c, 0.0, 0.0, 0.0, 0.0, 0.0, *cur, 0.0, 0.0, *P)
    np.testing.assert_allclose(d, [cur[0], cur[1], 0.0, 0.0, 0.0, 0.0], atol=1e-15)


def test_numba_equals_numpy_on_this_plant_with_actuators_and_a_current():
    act = load_actuators(data_dir() / "actuators" / "remus-prestero.toml")
    settings = SimSettings(dt=0.005, control_period=0.05, log_rate=20.0, duration=4.0, actuators=act)
    case = Case(id="off", duration=4.0, initial_state=(0.0, 0.0, 0.3, 1.5, 0.0, 0.0), reference=LineReference(vx=1.5))
    n = 4.0 / 0.05
    C = np.zeros((2, int(n) + 2, 2))
    C[:, :, 1] = 0.3 + 0.1 * np.sin(np.arange(int(n) + 2) * 0.05)[None, :]
    C[1] *= -1
    runs = {e: simulate_batch(HeadingHold(), [case, case], [NONE, NONE], settings=settings, plant=PLANT,
                              currents=C, engine=e) for e in ("numba", "numpy")}
    for a, b in zip(runs["numba"], runs["numpy"]):
        assert a.status == b.status == "ok"
        for col in a.trace:
            np.testing.assert_allclose(a.trace[col], b.trace[col], rtol=1e-9, atol=1e-10, err_msg=col)
        assert np.abs(a.trace["delta_r"]).max() <= act.tau_r_max + 1e-15  # the rudder limit holds
    assert not np.allclose(runs["numba"][0].trace["y"], runs["numba"][1].trace["y"])  # the two currents differ


def test_the_coefficient_file_is_read_strictly(tmp_path):
    good = (PRESTERO_PLANT.parameter_sets and __import__("bench.plants.prestero", fromlist=["x"]).TOML_PATH).read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text(good.replace('unit = "kg/m", source = "[P] axial', 'unit = "kg", source = "[P] axial'))
    with pytest.raises(ValueError, match=r"'X_uu.unit': found 'kg', expected 'kg/m'"):
        load_parameter_sets(bad)
    bad.write_text(good.replace("N_uudr = { value = -6.15", "N_uudrr = { value = -6.15"))
    with pytest.raises(ValueError, match="unknown coefficient 'N_uudrr'"):
        load_parameter_sets(bad)
    with pytest.raises(ValueError, match="'m': found -1"):
        replace(PRESTERO, m=-1.0)


def test_scaled_copies_multiply_the_named_coefficients_and_keep_the_checks():
    p = PRESTERO.scaled(Y_vv=0.1, N_rr=0.1)
    assert (p.Y_vv, p.N_rr, p.m) == pytest.approx((-131.0, -9.4, 30.48))
    assert p.sources["Y_vv"] == "override" and p.name == "sea-tuned*"
    with pytest.raises(ValueError, match="'Y_vv': found 131"):
        PRESTERO.scaled(Y_vv=-0.1)  # the cross-flow drag must stay negative
