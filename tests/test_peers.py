"""The field's peers (issue 13): LOS, backstepping, NMPC; their derivations and their claims.

Oracles: the Lyapunov derivative the backstepping derivation claims (B9) and
the LOS heading feed-forward (L8), each checked by central differences along
the plant's own flow (as ``tests/test_smc.py`` checks the SMC surfaces); the
issue's tracking bounds on the paper's cases; the actuator set's limits on the
NMPC's logged commands.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from bench import registry
from bench.analysis.metrics import position_error
from bench.cli import main
from bench.scenarios import SimSettings, reference_kernel
from bench.scenarios.gains import gain_overrides, load_gains
from bench.scenarios.operation import Actuators
from bench.sim.harness import rk4_step, simulate_batch
from controllers.backstepping import BacksteppingController, BacksteppingGains
from controllers.los import LOSController, LOSGains
from controllers.nmpc import NMPCController, NMPCGains, cache_key
from plants.remus import PAPER, PRESTERO2001

CASES = ("line", "offset-line", "circle")
P = np.array(PAPER.coefficients())[:, None]
D0 = np.zeros((16, 1))


def _signals(ctrl, t, x, z, R):
    ref = np.array(reference_kernel(t, *R))
    return ctrl.compute(t, x, ref, z)


def _flow_derivative(ctrl, name, t, x, z, R, h=1e-5):
    """d(signal)/dt along the plant's flow with the control held and the integrators advancing."""
    out = _signals(ctrl, t, x, z, R)
    xp = rk4_step(x, t, h, out.tau, P, D0)
    xm = rk4_step(x, t, -h, out.tau, P, D0)
    sp = _signals(ctrl, t + h, xp, z + h * out.z_dot, R).signals[name]
    sm = _signals(ctrl, t - h, xm, z - h * out.z_dot, R).signals[name]
    return out, (sp - sm) / (2 * h)


# ---------------------------------------------------------------------------
# backstepping: the derivation (B1)-(B9)
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("case", CASES)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_backstepping_lyapunov_derivative_is_b9(case, seed):
    """V' = -k_e |e|^2 - phi^T K_phi phi - k_z z2^2 + e^T delta along the nominal closed loop (B9).

    Central differences of V (B8) along the plant's flow with tau held: this
    checks the whole unpublished derivation (h0, g, the closed-form alpha_r'
    with u' from this tau_u, tau_r) at once, on random states and the three
    references, with gains away from their defaults so no term hides behind
    another's value.
    """
    gains = BacksteppingGains(k_e=0.7, k_phi1=1.3, k_phi2=2.1, k_z=3.0, delta_1=-0.2)
    ctrl = BacksteppingController(gains=gains)
    R = registry.cases.get(case).coefficients()[:, None]
    rng = np.random.default_rng(seed)
    x = np.array([[0.3, -0.2, 0.4, 1.1, 0.05, 0.1]]).T + 0.1 * rng.standard_normal((6, 1))
    z = np.zeros((0, 1))
    t = 1.7 + rng.random()
    out, dV = _flow_derivative(ctrl, "V", t, x, z, R)
    s = out.signals
    e1, e2, phi1, phi2, z2 = (float(s[k][0]) for k in ("e_1", "e_2", "e_u", "e_v", "z2"))
    g = gains
    expected = (-g.k_e * (e1 ** 2 + e2 ** 2) - g.k_phi1 * phi1 ** 2 - g.k_phi2 * phi2 ** 2 - g.k_z * z2 ** 2
                + e1 * g.delta_1)
    assert abs(expected) > 1e-2  # a non-trivial point
    np.testing.assert_allclose(dV[0], expected, rtol=1e-5, atol=1e-7)


def test_backstepping_singular_where_g2_vanishes():
    """g_2 = M_2 a_13 u + w_1 - k_e e_1 = 0: reported singular, tau NaN, the message names g_2."""
    ctrl = BacksteppingController()
    # on the reference (e = 0), heading along it, w_1 = 1 m/s: g_2 = 0 at u = -w_1 / (M_2 a_13)
    u = -1.0 / (PAPER.M_2 * PAPER.a_13)
    x = np.array([[0.0, 0.0, 0.0, u, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0, 0.0, 0.0]]).T
    ref = np.zeros((8, 2))
    ref[2] = 1.0
    out = ctrl.compute(0.0, x, ref, np.zeros((0, 2)))
    assert out.singular.tolist() == [True, False]
    assert np.isnan(out.tau[1, 0]) and np.isfinite(out.tau[:, 1]).all()
    assert ctrl.singular_message(0.0, out.signals, 0).startswith("backstepping: |g_2| = ")


def test_backstepping_gains_are_checked():
    with pytest.raises(ValueError, match="gain 'delta_1': found 0.1, expected a finite number <= 0"):
        BacksteppingGains(delta_1=0.1)
    with pytest.raises(ValueError, match="gain 'k_e': found 0.0, expected a finite positive number"):
        BacksteppingGains(k_e=0.0)


# ---------------------------------------------------------------------------
# LOS: the heading feed-forward r_d = psi_d' (L8)
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("case", CASES)
def test_los_heading_feedforward_is_the_derivative_of_psi_d(case):
    """r_d in (L8) is d psi_d / dt along the flow (L3), beta_hat advancing by (L4).

    r_d is not a signal; it is recovered from tau_r of (L8) with K_p = K_i = 0
    (then tau_r = (-K_d (r - r_d)) / M_3 - N_r r - a_12 u v).
    """
    gains = LOSGains(omega_psi=1.0, zeta_psi=0.5, k_i_psi=0.0)
    ctrl = LOSController(gains=gains)
    R = registry.cases.get(case).coefficients()[:, None]
    x = np.array([[0.4, -0.3, 0.5, 1.2, 0.1, 0.2]]).T
    z = np.array([[0.05], [0.0], [0.0]])
    out, dpsi_d = _flow_derivative(ctrl, "psi_d", 1.3, x, z, R)
    u, v, r = x[3, 0], x[4, 0], x[5, 0]
    K_d = 2 * gains.zeta_psi * gains.omega_psi
    # tau_r = (-K_d (r - r_d) - K_p e_psi) / M_3 - N_r r - a_12 u v  ->  r_d
    K_p = gains.omega_psi ** 2
    e_psi = float(out.signals["e_psi"][0])
    r_d = r + ((out.tau[1, 0] + PAPER.N_r * r + PAPER.a_12 * u * v) * PAPER.M_3 + K_p * e_psi) / K_d
    np.testing.assert_allclose(dpsi_d[0], r_d, rtol=1e-6, atol=1e-8)


def test_los_errors_are_in_the_reference_points_path_frame():
    """(L2): on the circle at t = 0 from its centre the vehicle is 1 m to the left of the reference's tangent."""
    ctrl = LOSController()
    R = registry.cases.get("circle").coefficients()[:, None]
    out = _signals(ctrl, 0.0, np.zeros((6, 1)), np.zeros((3, 1)), R)
    assert out.signals["e_s"][0] == pytest.approx(0.0, abs=1e-12)
    assert out.signals["e_n"][0] == pytest.approx(1.0)
    # psi_d = pi/2 - atan(1 / Delta) (L3), beta_hat = 0
    assert out.signals["psi_d"][0] == pytest.approx(np.pi / 2 - np.arctan(1.0 / ctrl.gains.Delta))


def test_los_remus_gains_file_is_accepted_and_tracks_at_remus_scale(tmp_path):
    """datasets/gains/los-remus.toml: `--gains` accepts it; with it LOS acquires a 100 m line 20 m off at 1.5 m/s."""
    name, values = load_gains("datasets/gains/los-remus.toml")
    assert name == "los"
    overrides = gain_overrides(LOSController, values, "los-remus")
    ctrl = LOSController(**overrides)
    assert ctrl.gains.Delta >= 10 * LOSGains().Delta  # an order of magnitude (PEERS.md section 1)
    case = tmp_path / "remus-line.toml"
    case.write_text('id = "remus-line"\nduration = 200.0\ninitial_state = [0.0, 0.0, 0.0, 1.5, 0.0, 0.0]\n'
                    '[reference]\nkind = "line"\nx0 = 0.0\ny0 = 20.0\nvx = 1.5\nvy = 0.0\n')
    out = tmp_path / "runs"
    assert main(["run", "--controller", "los", "--case", str(case), "--disturbance", "none",
                 "--gains", "datasets/gains/los-remus.toml", "--params", "prestero2001", "--out", str(out),
                 "--no-recordings", "-q", "--control-period", "0.05", "--log-rate", "20"]) == 0
    import pandas as pd

    m = pd.read_csv(out / "metrics.csv")
    assert m.loc[0, "status"] == "ok"
    assert m.loc[0, "ss_max_error"] < 0.05  # acquired, within 5 cm over the last 10 s
    peak = m.loc[0, "peak_tau_r"]
    assert peak < 20.0  # a look-ahead at REMUS scale keeps the yaw moment moderate (N m)


# ---------------------------------------------------------------------------
# NMPC
# ---------------------------------------------------------------------------
def _nmpc_runs(settings, actuators=None, cases=CASES, params=PAPER, **gains):
    ctrl = NMPCController(**gains)
    if actuators is not None:
        ctrl.set_actuators(actuators)
    none = registry.disturbances.get("none")
    res = simulate_batch(ctrl, [registry.cases.get(c) for c in cases], [none] * len(cases), params, settings)
    return ctrl, dict(zip(cases, res))


def test_nmpc_never_commands_beyond_the_actuator_limits():
    """Under remus-limits the logged commands stay within |tau| <= tau_max and the rate bound (checked on traces)."""
    from bench.scenarios.operation import load_actuators

    act = load_actuators("datasets/actuators/remus-limits.toml")
    settings = SimSettings(dt=0.001, control_period=0.05, log_rate=20.0, duration=6.0, actuators=act)
    ctrl, runs = _nmpc_runs(settings, act, params=PRESTERO2001)
    saw_limit = False
    for case, r in runs.items():
        assert r.status == "ok", r.message
        tu, tr = r.trace["tau_u_cmd"], r.trace["tau_r_cmd"]
        assert np.abs(tu).max() <= act.tau_u_max + 1e-9, case
        assert np.abs(tr).max() <= act.tau_r_max + 1e-9, case
        # one logged row per 50 ms sample: consecutive commands differ by at most rate x period
        assert np.abs(np.diff(tr, prepend=0.0)).max() <= act.tau_r_rate_max * 0.05 + 1e-9, case
        saw_limit |= bool(np.isclose(np.abs(tr).max(), act.tau_r_max) or np.isclose(np.abs(tu).max(), act.tau_u_max))
    assert saw_limit  # the limits were reached, so the check bites


def test_nmpc_on_remus_prestero_bounds_the_moment_by_the_rudder_it_has():
    """On a plant behind an allocation the actuator set bounds thrust (N) and rudder angle (rad): the NMPC's
    (M4) is the moment 15 deg of rudder gives at the measured speed (not 0.262 N m, the limit's number), and on
    the traces the allocated rudder never passes 15 deg while using the fin's authority."""
    import math

    from bench.control import RunContext
    from bench.scenarios.operation import load_actuators

    plant = registry.plants.get("remus-prestero")
    act = load_actuators("datasets/actuators/remus-prestero.toml")
    settings = SimSettings(dt=0.001, control_period=0.05, log_rate=20.0, duration=12.0, actuators=act)
    ctrl = NMPCController()
    ctrl.prepare(RunContext(plant, (plant.params(),), settings, 0.05, 0.05))
    tau_max, rate = ctrl._bounds(1.5)
    N_uudr = plant.params().N_uudr
    assert tau_max[0] == pytest.approx(act.tau_u_max)  # thrust is the surge force
    assert act.tau_r_max == pytest.approx(math.radians(15.0), rel=1e-4)  # the preset's 15 deg, in rad
    assert tau_max[1] == pytest.approx(abs(N_uudr) * 1.5**2 * act.tau_r_max, rel=1e-12)  # 3.62 N m
    assert rate[1] == pytest.approx(abs(N_uudr) * 1.5**2 * act.tau_r_rate_max, rel=1e-12)
    assert ctrl._bounds(0.0)[0][1] == 0.0  # at rest the rudder has no authority
    case = registry.cases.get("transit")  # 5 m off the line at 1.5 m/s
    r = simulate_batch(NMPCController(), [case], [registry.disturbances.get("none")], plant.params(), settings,
                       plant=plant)[0]
    assert r.status == "ok", r.message
    delta = np.abs(r.trace["delta_r_cmd"])
    assert delta.max() <= act.tau_r_max + 1e-12  # the allocated rudder angle within 15 deg (rad)
    assert np.abs(r.trace["thrust_cmd"]).max() <= act.tau_u_max + 1e-12
    assert delta.max() > math.radians(5.0)  # it steers with the fin (under a 0.262 N m bound: at most 1.1 deg)
    e = position_error(r.trace)
    assert e[-1] < 0.5 * e[0]  # and closes on the line


def test_nmpc_holds_its_output_between_samples_and_logs_its_solver():
    """At 1 ms control and a 50 ms sample period the command changes only on the 50 ms grid."""
    settings = SimSettings(duration=1.0, log_rate=1000.0)
    ctrl, runs = _nmpc_runs(settings, cases=("circle",))
    tr = runs["circle"].trace
    changes = np.flatnonzero(np.diff(tr["tau_u_cmd"]) != 0) + 1
    assert len(changes) > 5
    on_grid = lambda t: np.abs(t / 0.05 - np.round(t / 0.05)) < 1e-6  # noqa: E731
    assert on_grid(tr["t"][changes]).all()
    solved = np.flatnonzero(np.diff(tr["solve_time"]) != 0) + 1
    assert on_grid(tr["t"][solved]).all()
    assert (tr["solve_time"] > 0).all() and (tr["iterations"] >= 1).all() and set(tr["status"]) <= {0.0, 1.0}


def test_nmpc_failed_solve_is_a_status_not_a_crash(monkeypatch):
    """A QP that fails keeps the plan (status 2); max_failures in a row end the run singular, with a message."""
    monkeypatch.setattr(NMPCController, "_solve_qp", lambda self, *a, **k: None)
    settings = SimSettings(duration=1.0)
    ctrl, runs = _nmpc_runs(settings, cases=("line",), max_failures=3)
    r = runs["line"]
    assert r.status == "singular"
    assert r.t_end == pytest.approx(0.10)  # failures at 0, 0.05, 0.10 s
    assert r.message == ("nmpc: the QP failed 3 samples in a row (last status 2: QP failed: the shifted previous "
                         "plan sent) at t = 0.100 s")


def test_nmpc_program_is_cached_by_what_it_depends_on():
    """The generated code's key: the model and the shooting grid, not the weights (run-time parameters)."""
    g = NMPCGains()
    a = cache_key(PAPER.coefficients(), g.horizon, g.interval)
    assert a == cache_key(PAPER.coefficients(), g.horizon, g.interval)
    assert a != cache_key(PRESTERO2001.coefficients(), g.horizon, g.interval)
    assert a != cache_key(PAPER.coefficients(), g.horizon + 1, g.interval) != cache_key(PAPER.coefficients(),
                                                                                       g.horizon, 0.1)
    ctrl = NMPCController(q_pos=2.0)
    ctrl.design(np.zeros((10, 1)))
    assert ctrl.program().key == a
    assert ctrl.config()["solver"]["cache_key"] == a


def test_nmpc_gains_are_checked():
    with pytest.raises(ValueError, match="gain 'horizon': found 2.5, expected a positive whole number"):
        NMPCGains(horizon=2.5)
    with pytest.raises(ValueError, match="gain 'q_pos': found -1.0"):
        NMPCGains(q_pos=-1.0)


def test_nmpc_samples_the_reference_along_the_whole_horizon():
    """Node k is the reference at t + k T_s (not held), the heading corrected by the model's steady crab."""
    ctrl = NMPCController()
    R = registry.cases.get("circle").coefficients()[:, None]
    ctrl.design(R)
    nodes = ctrl._reference_nodes(2.0, 0)
    tk = 2.0 + ctrl.gains.interval * np.arange(1, ctrl.gains.horizon + 1)
    np.testing.assert_allclose(nodes[:, 0], np.cos(tk), atol=1e-12)
    np.testing.assert_allclose(nodes[:, 1], np.sin(tk), atol=1e-12)
    crab = np.arctan(-PAPER.a_13 * 1.0 / PAPER.Y_v)  # v/u of a steady 1 rad/s turn of eq (2)
    np.testing.assert_allclose(np.arctan2(nodes[:, 3], nodes[:, 2]), np.angle(np.exp(1j * (tk + np.pi / 2 - crab))),
                               atol=1e-9)


def test_one_cache_root_for_loops_and_designs(tmp_path, monkeypatch):
    """bench.control.cache_dir (the laws' designs) and bench.sim.engine.cache_dir (the loops) are one folder."""
    from bench.control import cache_dir
    from bench.sim import engine

    monkeypatch.setenv("AUV_BENCH_CACHE", str(tmp_path / "c"))
    assert cache_dir() == engine.cache_dir() == tmp_path / "c"
    monkeypatch.delenv("AUV_BENCH_CACHE")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "x"))
    assert cache_dir() == engine.cache_dir() == tmp_path / "x" / "auv-bench"
