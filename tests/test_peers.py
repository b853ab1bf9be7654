"""The field's peers (issue 13): NMPC; its claims (backstepping's: ``tests/test_backstepping.py``, LOS's:
``tests/test_los.py``).

Oracles: the issue's tracking bounds on the paper's cases; the actuator set's
limits on the NMPC's logged commands.
"""

from __future__ import annotations

import numpy as np
import pytest

from bench import registry
from bench.analysis.metrics import position_error
from bench.scenarios import SimSettings
from bench.scenarios.operation import Actuators
from bench.sim.harness import simulate_batch
from bench.controllers.nmpc import NMPCController, NMPCGains, cache_key
from bench.plants.remus import PAPER, PRESTERO2001

CASES = ("line", "offset-line", "circle")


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
    """Under remus-limits the logged commands stay within |tau| <= tau_max and the rate bound (checked on traces);
    the circle, whose trim needs 36.5 N and 6.74 N m against 22 N and 3.62 N m, is refused at t = 0 (E4)."""
    from bench.scenarios.operation import load_actuators

    act = load_actuators("datasets/actuators/remus-limits.toml")
    settings = SimSettings(dt=0.001, control_period=0.05, log_rate=20.0, duration=6.0, actuators=act)
    ctrl, runs = _nmpc_runs(settings, act, params=PRESTERO2001)
    circle = runs.pop("circle")
    assert circle.status == "singular" and circle.t_end == 0.0 and "infeasible reference" in circle.message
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
    identified = registry.plants.get("remus-3dof").params("prestero-identified")  # the paper's drag: refused (E4)
    ctrl = NMPCController(identified)
    ctrl.prepare(RunContext(plant, (plant.params(),), settings, 0.05, 0.05))
    tau_max, rate = ctrl._bounds(1.5)
    N_uudr = plant.params().N_uudr
    assert tau_max[0] == pytest.approx(act.tau_u_max)  # thrust is the surge force
    assert act.tau_r_max == pytest.approx(math.radians(15.0), rel=1e-4)  # the preset's 15 deg, in rad
    assert tau_max[1] == pytest.approx(abs(N_uudr) * 1.5**2 * act.tau_r_max, rel=1e-12)  # 3.62 N m
    assert rate[1] == pytest.approx(abs(N_uudr) * 1.5**2 * act.tau_r_rate_max, rel=1e-12)
    assert ctrl._bounds(0.0)[0][1] == 0.0  # at rest the rudder has no authority
    case = registry.cases.get("transit")  # 5 m off the line at 1.5 m/s
    r = simulate_batch(NMPCController(identified), [case], [registry.disturbances.get("none")], plant.params(),
                       settings, plant=plant)[0]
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
    ctrl, runs = _nmpc_runs(settings, cases=("line",), max_failures=3, solver="qpoases")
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
