"""Every registered controller on every case, and the baselines' own properties.

Registry-driven: a controller registered tomorrow is checked for conformance
and run on every registered case the day it appears. The expected outcome of
each (controller, case) pair is the paper's claim about that law (or, for the
LQR, the issue's requirement), stated once in :data:`EXPECTED`.

Runs: each controller runs all cases in one ``simulate_batch`` call (B = 3,
the paper's 30 s, default steps): the last-10 s claims need the full length.
"""

from __future__ import annotations

import json
import math
from dataclasses import fields
from importlib import metadata

import control
import numpy as np
import pytest

from bench import registry
from bench.control import check_controller
from bench.sim.engine import jit_function
from bench.sim.harness import simulate_batch
from bench.analysis.metrics import position_error
from bench.scenarios import SimSettings, reference_kernel
from bench.controllers.baselines import AshrafiuonGains, AshrafiuonSMC, CorrectedGains, CorrectedSMC
from bench.controllers.lqr import (
    ERROR_NAMES,
    LQRController,
    LQRGains,
    design_lqr,
    error_dynamics,
    error_system,
    lqr_law,
    reference_motion,
)
from bench.controllers.smc import PaperSMC, SMCGains
from bench.plants.remus import PAPER, rhs

CONTROLLERS = registry.controllers.names()
CASES = registry.cases.names()

#: Tracking bound over the last 10 s (m). The paper's laws converge asymptotically
#: (Theorem 1; Fig 4: settled in ~12 s in case I), so 20 s in the error is a few
#: cm at most from any start; 1 cm is 0.2 % of the offset line's initial 5.4 m
#: error, well below what the paper's figures could show as non-zero, yet > 10
#: times the largest value measured here (< 1 mm: the tanh boundary layer of the
#: SMC laws, the LQR's exponential decay), so it fails only on a real defect.
TRACK_BOUND = 0.01
#: Eq (7) on the offset line: the 5.4 m offset "never decays" (docs/equations.md section 6).
OFFSET_KEPT = 1.0

#: (controller, case) -> expected outcome (the claim each test checks).
EXPECTED = {
    **{(c, case): "tracks" for c in ("smc", "smc-corrected", "lqr", "los", "nmpc")
       for case in ("line", "offset-line", "circle")},
    # issue 13: the offset point's ball, |e| <= |delta_1| / k_e (B9); ~0.6-0.7 |delta_1| measured. Since issue 17
    # (the skew-symmetric part of r g left uncancelled) the law is singular only when reversing: on every case,
    # the loiter's underway start included, it ends within its ball
    **{("backstepping", case): "within its ball" for case in CASES},
    ("smc-ashrafiuon", "offset-line"): "keeps the offset",
    ("smc-ashrafiuon", "circle"): "singular at t = 0",
    ("smc-ashrafiuon", "line"): "runs",  # the paper claims nothing here (see test_ashrafiuon_on_the_line)
}

_RUNS: dict[str, dict] = {}


def runs(name: str) -> dict:
    """``{case: RunResult}``: all registered cases of one controller, undisturbed, in one batch."""
    if name not in _RUNS:
        none = registry.disturbances.get("none")
        results = simulate_batch(registry.controllers.get(name)(), [registry.cases.get(c) for c in CASES],
                                 [none] * len(CASES), settings=SimSettings())
        _RUNS[name] = dict(zip(CASES, results))
    return _RUNS[name]


def last_10_s(result) -> np.ndarray:
    tr = result.trace
    return position_error(tr)[tr["t"] >= tr["t"][-1] - 10.0]


# ---------------------------------------------------------------------------
# registry-driven
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("name", CONTROLLERS)
def test_registered_controller_conforms_and_describes_itself(name):
    cls = registry.controllers.get(name)
    assert cls.name == name
    assert cls.description and "\n" not in cls.description
    assert isinstance(cls.equations, str) and cls.equations
    eps = {ep.name: ep.value for ep in metadata.entry_points(group="auv_bench.controllers")}
    assert name in eps, f"{name} is not declared in pyproject's auv_bench.controllers entry points"
    ctrl = cls()
    check_controller(ctrl)
    config = ctrl.config()
    assert config["name"] == name and config["gains"]
    json.dumps(config)  # logged with every run: plain data only


@pytest.mark.parametrize("case", CASES)
@pytest.mark.parametrize("name", CONTROLLERS)
def test_every_controller_on_every_case_meets_its_claim(name, case):
    r = runs(name)[case]
    claim = EXPECTED.get((name, case), "runs")
    assert r.status != "error", r.message
    assert np.all(np.isfinite(r.trace["x"])) and np.all(np.isfinite(r.trace["tau_u"]))
    if claim == "tracks":
        assert r.status == "ok" and r.t_end == pytest.approx(30.0), r.message
        assert last_10_s(r).max() < TRACK_BOUND
    elif claim == "within its ball":
        assert r.status == "ok", r.message
        g = r.config["controller"]["gains"]
        bound = abs(g["delta_1"]) / g["k_e"]
        e = last_10_s(r)
        assert e.max() <= bound and e.max() >= 0.4 * bound  # inside the ball, and the offset is real
    elif claim == "keeps the offset":
        assert r.status == "ok", r.message
        assert last_10_s(r).min() > OFFSET_KEPT
    elif claim == "singular at t = 0":
        assert r.status == "singular" and r.t_end == 0.0
        # b = M_3 (M_2 a_13 u + u_d) with u = 0 and u_d = x_d'(0) cos 0 + y_d'(0) sin 0 = 0
        x_d1 = reference_kernel(0.0, *registry.cases.get(case).coefficients())[2]
        b = PAPER.M_3 * (PAPER.M_2 * PAPER.a_13 * 0.0 + x_d1)
        assert b == r.trace["b"][0] == 0.0
        assert r.message.startswith(f"{name}: |b| = 0 < b_min = 1e-05 at t = 0.000 s")
        assert "eq 23" in r.message
    else:
        assert r.status == "ok", r.message


def test_ashrafiuon_on_the_line():
    """From rest eq (7) never recovers the lag built while accelerating: the line is not tracked either.

    Not a claim of the paper (it argues eq (7) fails for offsets C_1, C_2), but what eq (7)
    implies: with no position feedback the error only stops growing, it never decays.
    """
    e = last_10_s(runs("smc-ashrafiuon")["line"])
    assert e.min() > 0.1 and np.ptp(e) < 1e-3


# ---------------------------------------------------------------------------
# the SMC baselines
# ---------------------------------------------------------------------------
def test_baseline_gains_hold_exactly_what_their_law_uses():
    dynamic = {"lambda_1", "lambda_2", "lambda_3", "k_1", "k_2", "W_1", "W_2", "gamma", "b_min"}
    assert {f.name for f in fields(AshrafiuonGains)} == dynamic
    assert {f.name for f in fields(CorrectedGains)} == dynamic | {"k"}
    paper = SMCGains()
    for f in fields(AshrafiuonGains):
        assert getattr(AshrafiuonGains(), f.name) == getattr(paper, f.name)
    assert CorrectedGains().k == 0.5 == paper.k_x
    with pytest.raises(ValueError, match="gain 'k': found -1.0, expected a finite non-negative number"):
        CorrectedGains(k=-1.0)


def test_smc_kernel_arguments_are_unchanged_by_the_kinematic_hook():
    g = SMCGains()
    expected = [1.0, *PAPER.coefficients(), g.k_x, g.k_y, g.l_x, g.l_y, g.lambda_1, g.lambda_2, g.lambda_3,
                g.k_1, g.k_2, g.W_1, g.W_2, g.gamma, g.b_min]
    assert PaperSMC().kernel_args().tolist() == expected
    a, c = AshrafiuonSMC().kernel_args(), CorrectedSMC(k=0.8).kernel_args()
    assert a[0] == 0.0 and a[10] == 0.0  # linear layer, k = 0: eq (7)
    assert c[0] == 0.0 and c[10] == 0.8
    np.testing.assert_array_equal(a[14:], PaperSMC().kernel_args()[14:])


@pytest.mark.parametrize("cls, k", [(AshrafiuonSMC, 0.0), (CorrectedSMC, 0.5)])
def test_desired_velocities_are_eq_7_and_eq_9(cls, k):
    """u_d = p cos psi + q sin psi, v_d = -p sin psi + q cos psi, p = x_d' - k x_e (docs/equations.md section 3)."""
    rng = np.random.default_rng(7)
    B = 5
    x = rng.normal(size=(6, B))
    x[3] += 2.0
    ref = rng.normal(size=(8, B))
    out = cls().compute(0.3, x, ref, np.zeros((2, B)))
    p = ref[2] - k * (x[0] - ref[0])
    q = ref[3] - k * (x[1] - ref[1])
    psi = x[2]
    np.testing.assert_allclose(out.signals["u_d"], p * np.cos(psi) + q * np.sin(psi), rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(out.signals["v_d"], -p * np.sin(psi) + q * np.cos(psi), rtol=1e-13, atol=1e-13)


# ---------------------------------------------------------------------------
# the LQR
# ---------------------------------------------------------------------------
#: The maxima documented in controllers/lqr.py (Bryson's rule).
DOCUMENTED_MAXIMA = {"e_s": 1.0, "e_n": 0.5, "e_psi": 0.5, "e_u": 0.5, "e_v": 0.5, "e_r": 0.5}
DOCUMENTED_INPUT_MAXIMA = (40.0, 20.0)  # tau_u (N), tau_r (N m)


def _motions():
    return {c: reference_motion(registry.cases.get(c).coefficients()) for c in ("line", "offset-line", "circle")}


def test_reference_motions_of_the_paper_cases():
    m = _motions()
    assert m["line"] == pytest.approx((math.sqrt(2), 0.0))
    assert m["offset-line"] == pytest.approx((1.0, 0.0))
    assert m["circle"] == pytest.approx((1.0, 1.0))


@pytest.mark.parametrize("case", ["line", "offset-line", "circle"])
def test_trim_is_an_equilibrium_of_the_plant_moving_with_the_reference(case):
    V, omega = _motions()[case]
    d = design_lqr(V, omega)
    t = d.trim
    # the error dynamics are at rest ...
    assert np.abs(error_dynamics(0.0, d.trim_states, d.trim_inputs, error_system(V, omega).params)).max() < 1e-10
    assert d.trim_states[:2].tolist() == [0.0, 0.0]
    # ... and, from the plant itself in the earth frame, on the reference's path angle chi:
    chi = 0.7
    psi = chi + t["theta_0"]
    x_dot = rhs(0.0, [0.0, 0.0, psi, t["u_0"], t["v_0"], t["r_0"]], [t["tau_u0"], t["tau_r0"]])
    np.testing.assert_allclose(x_dot[3:], 0.0, atol=1e-9)  # constant surge, sway, yaw rate
    assert x_dot[2] == pytest.approx(omega, abs=1e-12)  # turning with the reference
    assert math.hypot(x_dot[0], x_dot[1]) == pytest.approx(V, rel=1e-9)  # at its speed
    assert math.atan2(x_dot[1], x_dot[0]) == pytest.approx(chi, abs=1e-9)  # along its path
    assert t["theta_0"] == pytest.approx(-t["crab_angle"], abs=1e-10)  # psi_d = chi - atan2(v_0, u_0)
    # sway balance of eq (2), v_dot = 0: Y_v v_0 + a_13 u_0 r_0 = 0
    assert t["v_0"] == pytest.approx(-PAPER.a_13 * t["u_0"] * t["r_0"] / PAPER.Y_v, abs=1e-9)
    if omega == 0.0:
        assert t["u_0"] == pytest.approx(V) and abs(t["v_0"]) < 1e-12 and abs(t["theta_0"]) < 1e-12
        assert t["tau_u0"] == pytest.approx(-PAPER.X_u * V)
    else:  # the circle: the underactuated vehicle crabs
        assert t["v_0"] < -0.1 and t["u_0"] < V and t["theta_0"] > 0.1


def _jacobians(V, omega, x0, u0, h=1e-6):
    """Central differences of the nonlinear error dynamics (independent of control.linearize)."""
    params = error_system(V, omega).params
    f = lambda x, u: error_dynamics(0.0, x, u, params)  # noqa: E731
    A = np.column_stack([(f(x0 + h * e, u0) - f(x0 - h * e, u0)) / (2 * h) for e in np.eye(6)])
    B = np.column_stack([(f(x0, u0 + h * e) - f(x0, u0 - h * e)) / (2 * h) for e in np.eye(2)])
    return A, B


@pytest.mark.parametrize("case", ["line", "offset-line", "circle"])
def test_lqr_gain_is_control_lqr_for_the_documented_weights_and_closed_loop_is_hurwitz(case):
    V, omega = _motions()[case]
    d = design_lqr(V, omega)
    A, B = _jacobians(V, omega, d.trim_states, d.trim_inputs)
    np.testing.assert_allclose(d.A, A, atol=1e-6)
    np.testing.assert_allclose(d.B, B, atol=1e-8)
    Q = np.diag([1.0 / DOCUMENTED_MAXIMA[n] ** 2 for n in ERROR_NAMES])
    R = np.diag([1.0 / m**2 for m in DOCUMENTED_INPUT_MAXIMA])
    np.testing.assert_array_equal(LQRGains().Q, Q)
    np.testing.assert_array_equal(LQRGains().R, R)
    K, _, _ = control.lqr(A, B, Q, R)
    np.testing.assert_allclose(d.K, K, rtol=1e-5, atol=1e-5)
    poles = np.linalg.eigvals(A - B @ d.K)
    assert poles.real.max() < -0.1, poles
    np.testing.assert_allclose(np.sort_complex(poles), np.sort_complex(d.poles), atol=1e-5)


def test_lqr_designs_once_per_distinct_reference_and_logs_them(monkeypatch, tmp_path):
    import bench.controllers.lqr_design as lqr_design  # where cached_design finds design_lqr

    monkeypatch.setenv("AUV_BENCH_CACHE", str(tmp_path))  # an empty design cache: every distinct design is made

    calls = []
    real = lqr_design.design_lqr
    monkeypatch.setattr(lqr_design, "design_lqr", lambda *a, **k: calls.append(a) or real(*a, **k))
    ctrl = LQRController()
    with pytest.raises(RuntimeError, match=r"design\(references\) must be called before compute"):
        ctrl.kernel_args()
    R = np.stack([registry.cases.get(c).coefficients() for c in ("line", "circle", "line", "offset-line")], axis=1)
    ctrl.design(R)
    args = ctrl.kernel_args()
    assert args.shape == (18, 4)
    np.testing.assert_array_equal(args[:, 0], args[:, 2])
    assert sorted(calls) == sorted([(math.sqrt(2), 0.0), (1.0, 1.0), (1.0, 0.0)])
    ctrl.design(R[:, 1:2])  # the same controller on a later batch: from the cache
    assert len(calls) == 3 and ctrl.kernel_args().shape == (18, 1)
    ctrl.design(R)
    config = ctrl.config()
    json.dumps(config)
    assert config["design_of_element"] == [0, 1, 0, 2]
    circle = config["designs"][1]
    assert circle["turn_rate"] == 1.0 and circle["trim"]["v_0"] < -0.1
    assert np.array(circle["K"]).shape == (2, 6) and circle["K_columns"] == list(ERROR_NAMES)
    assert config["gains"]["Q_diag"] == [1.0 / DOCUMENTED_MAXIMA[n] ** 2 for n in ERROR_NAMES]
    assert config["gains"]["R_diag"] == [1.0 / m**2 for m in DOCUMENTED_INPUT_MAXIMA]
    assert max(circle["closed_loop_poles_real"]) < 0


def test_lqr_refuses_a_reference_that_does_not_move():
    with pytest.raises(ValueError, match="expected a moving reference"):
        LQRController().design(np.array([1.0, 0.0, 0.0, 0.0, 0.0, 2.0, 0.0, 0.0, 0.0, 0.0])[:, None])


def test_lqr_schedules_on_the_curvature_of_a_reference_without_a_constant_trim():
    """An ellipse (speed and turn rate vary): one design per curvature of a uniform grid spanning it; at a
    grid point the scheduled law is that point's fixed law (the hat weights are 1 and 0 there)."""
    from bench.controllers.lqr import SCHEDULE_POINTS, ScheduledDesign, lqr_fixed

    ellipse = np.array([0.0, 1.0, 2.0, 1.0, 0.0, 0.0, 0.0, 1.0, 1.0, -math.pi / 2])  # x = t + 2 cos t, y = sin t
    ctrl = LQRController()
    ctrl.design(ellipse[:, None])
    (sched,) = ctrl.designs()
    assert isinstance(sched, ScheduledDesign) and len(sched.designs) == SCHEDULE_POINTS
    args = ctrl.kernel_args()[:, 0]
    assert args.shape == (1 + 19 * SCHEDULE_POINTS,)
    j = 3
    d = sched.designs[j]
    V = sched.speed
    kappa = sched.grid[j]
    ref = (0.0, 0.0, V, 0.0, 0.0, kappa * V * V, 0.0, 0.0)  # heading along x at the mean speed, curvature kappa_j
    x = (0.1, -0.2, 0.05, 1.1, 0.02, 0.1)
    got = lqr_law(*x, *ref, *args)
    want = lqr_fixed(*x, *ref, *d.kernel_args())
    np.testing.assert_allclose(np.array(got[:-1], float), np.array(want[:-1], float), rtol=1e-9, atol=1e-12)


def test_lqr_errors_are_path_frame_and_the_kernel_compiles_with_numba():
    """e_s^2 + e_n^2 is the position error; e_psi is wrapped; numba gives the numpy result."""
    numba = pytest.importorskip("numba")
    ctrl = LQRController()
    ctrl.design(registry.cases.get("circle").coefficients()[:, None])
    args = ctrl.kernel_args()[:, 0]
    rng = np.random.default_rng(11)
    x = rng.normal(size=6)
    x[2] = 7.0  # a heading more than one turn around
    ref = np.array(reference_kernel(2.0, *registry.cases.get("circle").coefficients()))
    out = lqr_law(*x, *ref, *args)
    u_d, v_d, e_u, e_v, e_s, e_n, e_psi, e_r = out[2:10]
    assert math.hypot(e_s, e_n) == pytest.approx(math.hypot(x[0] - ref[0], x[1] - ref[1]), rel=1e-12)
    assert -math.pi < e_psi <= math.pi
    psi_d = math.atan2(ref[3], ref[2]) + ctrl.designs()[0].trim["theta_0"]  # chi_d + theta_0
    turns = (x[2] - psi_d - e_psi) / (2 * math.pi)
    assert turns == pytest.approx(1.0, abs=1e-12)  # psi = 7 rad is one turn beyond psi_d + e_psi
    assert (u_d, v_d) == (args[0], args[1]) and e_u == x[3] - args[0] and e_v == x[4] - args[1]
    assert not out[-1]
    compiled = jit_function(lqr_law)(*x, *ref, *args)  # as the engine compiles it (with the helper it calls)
    np.testing.assert_allclose(np.array(compiled[:-1], float), np.array(out[:-1], float), rtol=1e-12)
    assert bool(compiled[-1]) is False


def test_lqr_run_logs_its_design():
    r = runs("lqr")["circle"]
    design = r.config["controller"]["designs"][r.config["controller"]["design_of_element"][CASES.index("circle")]]
    assert design["trim"]["v_0"] < -0.1
    assert np.allclose(r.trace["u_d"], design["trim"]["u_0"]) and np.allclose(r.trace["v_d"], design["trim"]["v_0"])
