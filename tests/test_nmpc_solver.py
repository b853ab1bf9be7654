"""The NMPC's compiled solver (issue 18): the condensing against CasADi, the QP against qpOASES, the closed loop.

Oracles: :func:`bench.controllers.nmpc_codegen.build_qp_function` (the formulation
(M1)-(M6) written in CasADi, its derivatives by CasADi's AD) at random points
for :func:`bench.controllers.nmpc_solver.condense`; CasADi's ``qpoases`` on random
strictly convex QPs with (M4)-(M5)'s rows (from an infeasible start, with
dependent rows active together, with a fixed variable) for
:func:`bench.controllers.nmpc_solver.qp_solve`, plus the KKT conditions of its answer;
the reference path ``solver="qpoases"`` in closed loop on ``remus-prestero``
for :func:`bench.controllers.nmpc_solver.solve_batch`.
"""

from __future__ import annotations

import numpy as np
import pytest

from bench import registry
from bench.scenarios import SimSettings
from bench.scenarios.operation import load_actuators
from bench.sim.harness import simulate_batch
from bench.controllers import nmpc, nmpc_solver
from bench.controllers.nmpc import NMPCController, NMPCGains
from bench.controllers.nmpc_codegen import build_qp_function
from bench.plants.remus import PAPER

IDENTIFIED = registry.plants.get("remus-3dof").params("prestero-identified")
N_SMALL = 6


@pytest.fixture(scope="module")
def casadi_qp():
    return {m.name: build_qp_function(m.coefficients(), N_SMALL, 0.3) for m in (PAPER, IDENTIFIED)}


@pytest.mark.parametrize("seed", range(4))
def test_condensing_matches_casadi_at_random_points(casadi_qp, seed):
    """H, g, Gamma, gamma of the hand-written RK4 sensitivities and condensing = CasADi's AD of the same (M1)-(M3)."""
    rng = np.random.default_rng(seed)
    model = (PAPER, IDENTIFIED)[seed % 2]
    N = N_SMALL
    U, X = rng.normal(0, 5, (N, 2)), rng.normal(0, 1, (N, 6))
    X[:, 3] += 1.0 if seed < 2 else -0.5  # seeds 2, 3: surge below the floor u_min (its penalty active)
    x0, tp, d = rng.normal(0, 1, 6), rng.normal(0, 2, 2), rng.normal(0, 0.3, 4)
    R = rng.normal(0, 1, (N, 8))
    W = np.array([1.0, 0.1, 1e-3, 1e-3, 1e-6, 1e-2, 10.0, 0.2, 100.0]) * rng.uniform(0.5, 2.0, 9)
    outs = [np.asarray(o) for o in casadi_qp[model.name](np.concatenate([U.ravel(), X.ravel()]),
                                                          np.concatenate([x0, tp, d, R.ravel(), W]))]
    H, g, G, gam = np.empty((2 * N, 2 * N)), np.empty(2 * N), np.zeros((N, 6, 2 * N)), np.empty((N, 6))
    nmpc_solver.condense(U, X, x0, tp, d, R, W, np.array(model.coefficients()), 0.3, H, g, G, gam)
    for mine, ref in ((H, outs[0]), (g, outs[1].ravel()), (G.reshape(6 * N, 2 * N), outs[4]),
                      (gam.ravel(), outs[5].ravel())):
        np.testing.assert_allclose(mine, ref, rtol=0, atol=1e-12 * np.abs(ref).max())
    assert np.abs(outs[4]).max() > 1e-3 and np.abs(outs[0]).max() > 1e-6  # the sensitivities are not trivial


def _random_qp(rng, n, kind):
    """A strictly convex QP with (M4)-(M5)'s rows in ``dtau`` coordinates; ``kind`` picks the hard case."""
    M = rng.normal(size=(3 * n, n)) * np.geomspace(1.0, 1e-3, n)  # condition number ~1e6, like the NMPC's H
    H = M.T @ M + 1e-6 * np.eye(n)
    g = rng.normal(0, 10, n)
    lb, ub = -rng.uniform(0.5, 2, n), rng.uniform(0.5, 2, n)
    lo, hi = np.full(n, -np.inf), np.full(n, np.inf)
    lo[2:], hi[2:] = -rng.uniform(0.1, 0.5, n - 2), rng.uniform(0.1, 0.5, n - 2)
    if kind == "degenerate":  # box and rate rows of one input active together, a zero-width rate row
        lb[4] = ub[4] = 0.3  # a fixed variable
        lb[6], lo[6] = 0.3, 0.0  # x_6 >= 0.3 and x_6 - x_4 >= 0: both active at x_6 = 0.3 (dependent)
        lo[8] = hi[8] = 0.0  # x_8 = x_6
    if kind == "unbounded-part":
        lb[: n // 2], ub[: n // 2] = -np.inf, np.inf
    return H, g, lb, ub, lo, hi


def _qpoases(H, g, lb, ub, lo, hi):
    import casadi as ca

    n = len(g)
    A = np.zeros((n, n))
    for i in range(n):
        A[i, i] = 1.0
        if i >= 2:
            A[i, i - 2] = -1.0
    lba, uba = lo.copy(), hi.copy()
    lba[:2], uba[:2] = -np.inf, np.inf
    with nmpc._quiet_stdout():
        qp = ca.conic("ref", "qpoases", {"h": ca.DM.ones(n, n).sparsity(), "a": ca.DM.ones(n, n).sparsity()},
                      {"printLevel": "none"})
    sol = qp(h=H, g=g, a=A, lbx=lb, ubx=ub, lba=lba, uba=uba)
    assert qp.stats()["success"]
    return np.asarray(sol["x"]).ravel(), A


@pytest.mark.parametrize("kind", ["plain", "degenerate", "unbounded-part"])
@pytest.mark.parametrize("seed", range(3))
def test_qp_matches_qpoases_and_meets_kkt(kind, seed):
    """From the unconstrained minimum (far outside the bounds: an infeasible start), the Goldfarb-Idnani answer is
    qpOASES's (a strictly convex QP has one minimiser) and satisfies the KKT conditions with multipliers >= 0."""
    rng = np.random.default_rng(100 + seed)
    n = 40
    H, g, lb, ub, lo, hi = _random_qp(rng, n, kind)
    x = np.empty(n)
    assert nmpc_solver.qp_solve(H, g, lb, ub, lo, hi, x) == 0
    x_ref, A = _qpoases(H, g, lb, ub, lo, hi)
    unconstrained = np.linalg.solve(H, -g)
    assert (unconstrained < lb - 1e-6).any() or (unconstrained > ub + 1e-6).any()  # the start is infeasible
    f = lambda v: 0.5 * v @ H @ v + g @ v  # noqa: E731
    assert f(x) == pytest.approx(f(x_ref), rel=1e-9, abs=1e-9)
    np.testing.assert_allclose(x, x_ref, atol=1e-6)
    # feasibility, then the KKT stationarity H x + g = sum of active rows' normals times multipliers of the right sign
    ax = A @ x
    assert (x >= lb - 1e-9).all() and (x <= ub + 1e-9).all()
    assert (ax[2:] >= lo[2:] - 1e-9).all() and (ax[2:] <= hi[2:] + 1e-9).all()
    rows, signs = [], []
    for i in range(n):
        for val, bnd, sgn, normal in ((x[i], lb[i], 1, np.eye(n)[i]), (x[i], ub[i], -1, -np.eye(n)[i])):
            if np.isfinite(bnd) and abs(val - bnd) < 1e-8:
                rows.append(normal)
        if i >= 2:
            for bnd, normal in ((lo[i], A[i]), (hi[i], -A[i])):
                if np.isfinite(bnd) and abs(ax[i] - bnd) < 1e-8:
                    rows.append(normal)
    grad = H @ x + g
    if rows:
        N = np.array(rows).T
        lam = np.linalg.lstsq(N, grad, rcond=None)[0]
        assert np.abs(N @ lam - grad).max() < 1e-6 * max(1.0, np.abs(g).max())
        if kind != "degenerate":  # with dependent active rows the multipliers are not unique (lstsq picks one)
            assert lam.min() > -1e-6
    else:
        assert np.abs(grad).max() < 1e-9


def test_qp_reports_an_infeasible_problem():
    """An empty box (lb > ub) has no solution: status 2 (the NMPC then sends the shifted plan)."""
    n = 8
    H, g = np.eye(n), np.ones(n)
    lb, ub = -np.ones(n), np.ones(n)
    lb[3], ub[3] = 1.0, -1.0
    assert nmpc_solver.qp_solve(H, g, lb, ub, np.full(n, -np.inf), np.full(n, np.inf), np.empty(n)) == 2
    assert nmpc_solver.qp_solve(-H, g, lb, ub, lb, ub, np.empty(n)) == 1  # not positive definite


def _remus_prestero_runs(solver, duration=4.0, program_backend=None):
    plant = registry.plants.get("remus-prestero")
    act = load_actuators("datasets/actuators/remus-prestero.toml")
    settings = SimSettings(dt=0.001, control_period=0.05, log_rate=20.0, duration=duration, actuators=act)
    ctrl = NMPCController(IDENTIFIED, solver=solver, r_dtau=1e-2)
    if program_backend is not None:
        g = ctrl.gains
        ctrl._program = nmpc.program(IDENTIFIED.coefficients(), g.horizon, g.interval, program_backend)
    cases = [registry.cases.get(c) for c in ("transit", "loiter")]
    dists = [registry.disturbances.get(d) for d in ("current-0.3", "none")]
    return ctrl, simulate_batch(ctrl, cases, dists, plant.params(), settings, plant=plant)


def test_compiled_solver_agrees_with_the_qpoases_path_in_closed_loop():
    """Two remus-prestero runs with the thrust and rudder limits (the QP's rows bind at the start): the compiled
    solver's commands and states are the reference path's (CasADi condensing, qpOASES) within the solvers'
    tolerance, with one compiled call per sample for the whole batch."""
    calls = []
    real = nmpc_solver.solve_batch

    def counting(*args):
        calls.append(len(args[0]))
        return real(*args)

    nmpc_solver.solve_batch = counting
    try:
        _, new = _remus_prestero_runs("compiled")
    finally:
        nmpc_solver.solve_batch = real
    _, old = _remus_prestero_runs("qpoases", program_backend="casadi")
    assert len(calls) == len(new[0].trace["t"]) and set(calls) == {2}  # one call per 50 ms sample, both elements
    for a, b in zip(new, old):
        assert a.status == b.status == "ok", (a.message, b.message)
        for col, tol in (("x", 1e-5), ("y", 1e-5), ("psi", 1e-6), ("thrust_cmd", 1e-4), ("delta_r_cmd", 1e-5)):
            np.testing.assert_allclose(a.trace[col], b.trace[col], rtol=0, atol=tol, err_msg=col)
        assert np.abs(a.trace["thrust_cmd"]).max() == pytest.approx(10.0)  # the thrust bound was reached
        assert (a.trace["iterations"] == b.trace["iterations"]).mean() > 0.95
        assert (a.trace["solve_time"] > 0).all()


def test_a_failed_compiled_solve_is_a_status_then_singular(monkeypatch):
    """A QP failure inside the batch call (status 2) sends the clipped shifted plan; max_failures in a row: singular."""
    real = nmpc_solver.solve_batch

    def failing(*args):
        real(*args)
        args[17][:] = 2  # status

    monkeypatch.setattr(nmpc_solver, "solve_batch", failing)
    ctrl = NMPCController(max_failures=3)
    r = simulate_batch(ctrl, [registry.cases.get("line")], [registry.disturbances.get("none")],
                       settings=SimSettings(duration=1.0))[0]
    assert r.status == "singular" and r.t_end == pytest.approx(0.10)
    assert r.message.startswith("nmpc: the QP failed 3 samples in a row (last status 2")


def test_solver_choice_is_checked(monkeypatch):
    with pytest.raises(ValueError, match="nmpc solver: found 'osqp', expected one of compiled, qpoases"):
        NMPCController(solver="osqp")
    monkeypatch.setattr(nmpc, "SOLVER", "qpoases")  # the module switch is the default of the keyword
    assert NMPCController().solver == "qpoases" and NMPCController(solver="compiled").solver == "compiled"
    assert NMPCController(solver="qpoases").config()["solver"]["qp"].startswith("qpOASES")
    assert NMPCGains().max_iter == 2  # the real-time iteration count the comparison above was measured at


def test_iterated_to_convergence_the_compiled_sqp_reaches_ipopts_optimum():
    """The Gauss-Newton SQP iterated to convergence stops at the NLP's KKT point: IPOPT's (exact Hessian) answer on
    the same (M1)-(M5) (bench.studies.perf_nmpc's NLP, whose cost equals build_qp_function's at the solution)."""
    from bench.studies.perf_nmpc import _ipopt_solver

    N, T_s, model = 8, 0.3, IDENTIFIED
    c = np.array(model.coefficients())
    tau_s = -model.X_u * 1.5
    t = T_s * np.arange(1, N + 1)
    refs = np.stack([1.5 * t, np.zeros(N), np.ones(N), np.zeros(N), np.full(N, 1.5), np.zeros(N),
                     np.full(N, tau_s), np.zeros(N)], axis=1)[None]
    x0, d, tp = np.array([[0.0, 2.0, 0.0, 1.5, 0.0, 0.0]]), np.array([[0.0, 0.1, 0.0, 0.0]]), np.array([[tau_s, 0.0]])
    tau_max, rate = np.array([[10.0, 1.0]]), np.array([[np.inf, 2.0]])  # a tight rudder: the bound binds
    W = NMPCGains(r_dtau=1e-2).weights()
    U, X = np.zeros((1, N, 2)), np.zeros((1, N, 6))
    outs = [np.zeros((1, 2)), np.zeros(1, dtype=np.int64), np.zeros(1, dtype=np.int64), np.zeros(1)]
    nmpc_solver.solve_batch(x0, d, tp, U, X, np.zeros(1, dtype=bool), np.full(1, np.inf), refs, tau_max, rate, W, c,
                            T_s, 0.05, 60, 1e-10, *outs)
    assert outs[1][0] == 0  # converged
    pv = np.concatenate([x0[0], tp[0], tp[0], d[0], refs[0].ravel(), W, tau_max[0], [1e30, 2.0], [0.05]])
    w, _, ok, f = _ipopt_solver(tuple(c), N, T_s)(np.zeros(8 * N), pv)
    assert ok
    np.testing.assert_allclose(U[0].ravel(), w[:2 * N], atol=1e-5)
    assert np.abs(U[0, :, 1]).max() == pytest.approx(1.0, abs=1e-9)  # the rudder bound was active
    qp_cost = build_qp_function(model.coefficients(), N, T_s)(np.concatenate([U[0].ravel(), X[0].ravel()]),
                                                              np.concatenate([x0[0], tp[0], d[0], refs[0].ravel(), W]))
    assert f == pytest.approx(2 * float(qp_cost[6]), rel=1e-7)  # one cost: IPOPT's NLP is the compiled solver's


def test_compiled_ekf_step_is_the_numpy_step():
    """(E3) in numba = the numpy step (random estimates, lags, elapsed times, a wrapped heading, the projection)."""
    from bench.controllers.nmpc_estimator import DisturbanceEKF

    rng = np.random.default_rng(7)
    from bench.scenarios.gains import load_gains

    g = NMPCGains(**{**load_gains("datasets/gains/nmpc-remus.toml")[1], "current_max": 0.4})  # the suite's noise
    ekfs = []
    for compiled in (True, False):
        ekf = DisturbanceEKF.from_gains(g, IDENTIFIED.coefficients())
        ekf.compiled = compiled
        ekf.lags = np.array([1.0, 0.2])
        ekf.reset(5)
        ekfs.append(ekf)
    z0 = rng.normal(0, 1, (6, 5))
    for ekf in ekfs:
        ekf.step(np.arange(5), z0, np.zeros((2, 5)), np.zeros(5))
        ekf.xhat[6:8] = [[0.3, -0.2, 0.5, 0.0, 0.1], [0.1, 0.2, 0.3, 0.0, -0.1]]  # one beyond c_max: projected
    for _ in range(4):
        idx = np.array([0, 2, 3, 4])
        z = ekfs[0].xhat[:6, idx] + rng.normal(0, 0.05, (6, 4))
        z[2, 1] += 2 * np.pi - 0.01  # a heading measured across the wrap
        tau, dt = rng.normal(0, 3, (2, 4)), rng.uniform(0.02, 0.1, 4)
        for ekf in ekfs:
            ekf.step(idx, z, tau, dt)
    a, b = ekfs
    # rounding of the model's two codings, divided by the forward difference's 1e-6 step: agreement to ~1e-8, far
    # within the difference Jacobian's own truncation error (~1e-6 relative)
    np.testing.assert_allclose(a.xhat, b.xhat, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(a.P, b.P, rtol=1e-6, atol=1e-9 * np.abs(b.P).max())
    np.testing.assert_allclose(a.applied, b.applied, rtol=1e-12, atol=1e-14)
    assert np.hypot(*a.xhat[6:8, 2]) == pytest.approx(0.4)  # the projection acted
    assert (a.xhat[:, 1] == b.xhat[:, 1]).all()  # an element not in idx is left alone


def test_whole_number_gains_from_a_file_arrive_as_floats_and_work():
    # a gains file's numbers reach the law as floats (bench.scenarios.gains.load_gains): the tuned file of the
    # leaderboard names horizon = 20; the law must take 20.0 as 20 intervals (it failed in reset() before)
    from bench.controllers.nmpc import NMPCController

    c = NMPCController(horizon=20.0, max_iter=2.0, max_failures=5.0)
    assert (c.gains.horizon, c.gains.max_iter, c.gains.max_failures) == (20, 2, 5)
    assert all(isinstance(v, int) for v in (c.gains.horizon, c.gains.max_iter, c.gains.max_failures))
    c.reset(3)  # the plans are shaped (batch, N, 2)
