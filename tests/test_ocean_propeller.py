"""Issue 21, section 4: the propeller map of remus-prestero-propeller and the flight envelope's statuses.

Oracles: the allocation is the exact inverse of the thrust map (at every speed and sign); thrust ~ n|n| at
a fixed advance ratio, falling with J as Fossen's linear K_T; astern is ``astern`` times the bollard thrust;
the map's scale is derived so the steady top speed is 2.5 m/s at 1525 rpm (a steady run reaches it); the
open-water efficiency of the power column is Fossen's J K_T / (2 pi K_Q); a coasting vehicle (no thrust)
decays as the analytic u(t) = 1 / (1/u_0 - X_uu M_u t) and ends ``stalled`` when it has been below 0.3 m/s
for 5 s, one driven astern ends ``reversed`` when its surge through the water turns negative; numpy and
compiled loops agree on the statuses, times and traces; the remus suite's plant has no envelope. And the
Y_uv note: adding the fin's v-term moves the 15 deg radius from 5.84 to 5.92 m.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from bench.control import Controller
from bench.scenarios import SimSettings
from bench.scenarios.disturbances import resolve_disturbance
from bench.scenarios.operation import Actuators
from bench.scenarios.references import resolve_case
from bench.sim.harness import simulate_batch
from bench.plants.prestero import (PRESTERO, PRESTERO_PLANT, PROPELLER_PLANT, PROPELLER_SETS, propeller_allocate,
                             propeller_power, propeller_thrust, steady_turn, with_coefficients)

PP = PROPELLER_SETS["sea-tuned"]
P = PP.coefficients()
PC = P[19:]


@pytest.mark.parametrize("u", [-0.4, 0.0, 0.3, 1.0, 1.54, 2.5, 3.0])
def test_the_allocation_inverts_the_thrust_map(u):
    for tau in (-12.0, -3.0, -0.01, 0.0, 0.01, 1.0, 3.86, 10.0, 25.0):
        n, _ = propeller_allocate(tau, 0.0, u, *P)
        assert float(propeller_thrust(n, u, *PC)) == pytest.approx(tau, rel=1e-10, abs=1e-12)
        assert (n > 0) == (tau > 0) and (n < 0) == (tau < 0)


def test_thrust_is_n_abs_n_times_a_falling_kt_and_astern_is_weaker():
    n = np.linspace(1.0, 25.0, 7)
    J = 0.3
    u = J * n * PP.D_prop / PP.va_ratio  # the same advance ratio at every n
    kt = PP.KT_0 + (PP.KT_max - PP.KT_0) / PP.Ja_max * J
    np.testing.assert_allclose(propeller_thrust(n, u, *PC), PP.c_T * kt * n * n, rtol=1e-12)
    assert float(propeller_thrust(10.0, 1.0, *PC)) < float(propeller_thrust(10.0, 0.0, *PC))  # advance ratio
    np.testing.assert_allclose(propeller_thrust(-n, 0.0, *PC), -PP.astern * propeller_thrust(n, 0.0, *PC), rtol=1e-12)
    assert PP.astern == 0.5  # the documented estimate
    assert 0.2 < PP.scale < 0.3  # the derived scale against Fossen's propeller


def test_the_steady_top_speed_is_2_5_m_s_at_1525_rpm_and_the_efficiency_is_fossens():
    # steady straight flight: c_T K_T(J) n^2 = -X_uu u^2 at J = Ja_max gives u = 2.5 m/s at n_max
    assert float(propeller_thrust(PP.n_max, 2.5, *PC)) == pytest.approx(-PRESTERO.X_uu * 6.25, rel=1e-12)
    J = PP.va_ratio * 2.5 / (PP.n_max * PP.D_prop)
    assert J == pytest.approx(PP.Ja_max, rel=1e-3)  # Fossen's definition of Ja_max
    eta = J * PP.KT_max / (2 * math.pi * PP.KQ_max)  # open water
    T, Pw = float(propeller_thrust(PP.n_max, 2.5, *PC)), float(propeller_power(PP.n_max, 2.5, *PC))
    # delivered thrust (after the thrust deduction) times the advance speed over shaft power = (1 - t) eta
    assert T * PP.va_ratio * 2.5 / Pw == pytest.approx((1 - PP.t_prop) * eta, rel=1e-3)


class Constant(Controller):
    """A constant surge force ``f`` (N), no moment: an open-loop oracle."""

    name = "constant-surge"

    def __init__(self, f: float = 0.0):
        super().__init__()
        self.f = float(f)

    def kernel_args(self):
        return np.array([self.f])

    @staticmethod
    def kernel(x, y, psi, u, v, r, x_d, y_d, x_d1, y_d1, x_d2, y_d2, x_d3, y_d3, f):
        return f + 0.0 * x, 0.0 * x, x > 1e300


ACT = Actuators(tau_u_max=PP.n_max, tau_r_max=math.radians(15.0), lag_u=0.5, lag_r=0.1)


def _run(f, duration, engine, plant=PROPELLER_PLANT, dist="none", u0=1.5):
    settings = SimSettings(dt=0.01, control_period=0.05, duration=duration, actuators=ACT,
                           error_bound=1e4)
    params = PROPELLER_SETS["sea-tuned"] if plant is PROPELLER_PLANT else PRESTERO
    return simulate_batch(Constant(f), [resolve_case("transit")], [resolve_disturbance(dist)], params,
                          settings=settings, plant=plant, engine=engine,
                          initial_states=np.array([0.0, 0.0, 0.0, u0, 0.0, 0.0]))[0]


@pytest.mark.parametrize("engine", ["numba", "numpy"])
def test_a_coasting_vehicle_decays_analytically_and_stalls(engine):
    u0, k = 0.45, -PRESTERO.X_uu / (PRESTERO.m - PRESTERO.X_udot)
    r = _run(0.0, 40.0, engine, u0=u0)
    t_below = (1 / 0.3 - 1 / u0) / k  # u(t) = 1 / (1/u0 + k t) reaches 0.3 m/s
    assert r.status == "stalled" and "below 0.3 m/s for more than 5 s" in r.message
    assert r.t_end == pytest.approx(t_below + 5.0, abs=0.06)
    t = r.trace["t"]
    np.testing.assert_allclose(r.trace["u"], 1 / (1 / u0 + k * t), rtol=2e-3)  # no thrust: n = 0, drag only
    assert np.all(r.trace["power"] == 0.0)


@pytest.mark.parametrize("engine", ["numba", "numpy"])
def test_a_vehicle_driven_astern_ends_reversed(engine):
    r = _run(-20.0, 40.0, engine)
    assert r.status == "reversed" and "reversed" in r.message
    assert r.trace["u"][-1] < 0.0 <= r.trace["u"][-2]
    assert np.min(r.trace["thrust" if "thrust" in r.trace else "tau_u"]) >= -PP.astern * PP.c_T * PP.KT_0 * \
        PP.n_max ** 2 - 1e-9  # astern saturates at half the bollard thrust


def test_numpy_and_compiled_loops_agree_on_the_propeller_plant_in_tidal_waves():
    a = _run(3.86, 20.0, "numba", dist="tidal+waves-1m")
    b = _run(3.86, 20.0, "numpy", dist="tidal+waves-1m")
    assert a.status == b.status == "ok"
    for col in ("x", "y", "u", "shaft_speed", "power", "tau_u"):
        np.testing.assert_allclose(a.trace[col], b.trace[col], rtol=1e-9, atol=1e-9)
    assert np.all(a.trace["power"] > 0)


def test_the_remus_suites_plant_declares_no_envelope_so_its_runs_are_unchanged():
    assert PRESTERO_PLANT.envelope is None and PRESTERO_PLANT.power is None
    r = _run(0.0, 30.0, "numpy", plant=PRESTERO_PLANT, u0=0.4)
    assert r.status == "ok"  # coasting below 0.3 m/s is not an end there


def test_prestero_y_uv_holds_the_body_lift_alone():
    radius = lambda p: math.hypot(*steady_turn(3.86, math.radians(15.0), p)[:2]) / abs(  # noqa: E731
        steady_turn(3.86, math.radians(15.0), p)[2])
    assert radius(PRESTERO) == pytest.approx(5.84, abs=0.005)
    assert radius(with_coefficients(PRESTERO, Y_uv=PRESTERO.Y_uv - PRESTERO.Y_uudr)) == pytest.approx(5.92, abs=0.005)
