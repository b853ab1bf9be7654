"""The paper's sliding-mode law: the sliding dynamics it imposes, its singularity, the paper's claims."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from bench import registry
from bench.cli import main
from bench.sim.harness import rk4_step
from bench.analysis.metrics import position_error
from bench.scenarios import reference_kernel
from bench.logs.traces import read_trace
from bench.controllers.smc import PaperSMC, SlidingModeController
from bench.plants.remus import PAPER

SMC_LAWS = [n for n in registry.controllers.names() if issubclass(registry.controllers.get(n), SlidingModeController)]


def _surfaces(ctrl, t, x, z, R):
    ref = np.array(reference_kernel(t, *R))
    out = ctrl.compute(t, x, ref, z)
    return out, np.array([out.signals["S_1"], out.signals["S_2"]])


@pytest.mark.parametrize("name", SMC_LAWS)
@pytest.mark.parametrize("case", ["line", "offset-line", "circle"])
def test_law_imposes_the_reaching_dynamics_20_21(name, case):
    """Along the nominal closed loop dS/dt = -k S - W tanh(gamma S), eqs (20), (21).

    The oracle is a central difference of S along the plant's own flow with the
    control held: it checks the whole derivation (x_e'' from the nominal
    accelerations, the third derivatives in Gamma, b) at once.
    """
    ctrl = registry.controllers.get(name)(k_1=0.3, k_2=0.7) if name == "smc" else registry.controllers.get(name)()
    g = ctrl.gains
    R = registry.cases.get(case).coefficients()[:, None]
    rng = np.random.default_rng(3)
    x = np.array([[0.4, -0.3, 0.5, 1.2, 0.1, 0.2]]).T + 0.05 * rng.standard_normal((6, 1))
    z = np.array([[0.05], [-0.02]])
    t, h = 1.3, 1e-5
    out, S = _surfaces(ctrl, t, x, z, R)
    P = np.array(PAPER.coefficients())[:, None]
    D = np.zeros((16, 1))
    xp = rk4_step(x, t, h, out.tau, P, D)
    xm = rk4_step(x, t, -h, out.tau, P, D)
    _, Sp = _surfaces(ctrl, t + h, xp, z + h * out.z_dot, R)
    _, Sm = _surfaces(ctrl, t - h, xm, z - h * out.z_dot, R)
    dS = (Sp - Sm) / (2 * h)
    expected = np.array([-g.k_1 * S[0] - g.W_1 * np.tanh(g.gamma * S[0]),
                         -g.k_2 * S[1] - g.W_2 * np.tanh(g.gamma * S[1])])
    np.testing.assert_allclose(dS[:, 0], expected[:, 0], rtol=1e-5, atol=1e-6)


def test_b_vanishing_is_reported_singular_with_law_time_and_value():
    """b = M_3 (M_2 a_13 u + u_d) = 0 at rest with u_d = 0 (docs/equations.md section 4)."""
    ctrl = PaperSMC()
    x = np.zeros((6, 2))
    x[3, 1] = 1.0  # second element moving: regular
    ref = np.zeros((8, 2))  # a reference at rest on the vehicle: u_d = 0
    out = ctrl.compute(0.0, x, ref, ctrl.reset(2))
    assert out.singular.tolist() == [True, False]
    assert np.isnan(out.tau[1, 0]) and np.isfinite(out.tau[:, 1]).all()
    msg = ctrl.singular_message(0.0, out.signals, 0)
    assert msg.startswith("smc: |b| = 0 < b_min = 1e-05 at t = 0.000 s")


def test_paper_claims_without_disturbance(smc_matrix):
    """Position error below 1 cm over the last 10 s on every case (Theorem 1, Figs 4, 9, 14)."""
    for case in ("line", "offset-line", "circle"):
        r = smc_matrix[(case, "none")]
        assert r.status == "ok", r.message
        ss = r.trace["t"] >= 20.0
        assert position_error(r.trace)[ss].max() < 0.01, case


def test_straight_line_heading_settles_and_yaw_rate_vanishes(smc_matrix):
    """On a straight line psi -> pi/4 (the line's direction) and r -> 0 (section 4, after eq 35)."""
    tr = smc_matrix[("line", "none")].trace
    ss = tr["t"] >= 20.0
    assert np.abs(tr["psi"][ss] - np.pi / 4).max() < 1e-2
    assert np.abs(tr["r"][ss]).max() < 1e-3


@pytest.mark.parametrize("disturbance", ["none", "constant", "sinusoidal", "pulse"])
def test_robust_to_every_disturbance(smc_matrix, disturbance):
    """Under eqs (37)-(39) the steady-state position error stays below 5 cm (section 6)."""
    for case in ("line", "offset-line", "circle"):
        r = smc_matrix[(case, disturbance)]
        assert r.status == "ok"
        ss = r.trace["t"] >= 20.0
        assert position_error(r.trace)[ss].max() < 0.05, (case, disturbance)


def test_paper_law_stays_regular_on_the_circle(smc_matrix):
    """The paper's law passes |b| ~ 0.004 on the circle while tracking: far above b_min."""
    b = np.abs(smc_matrix[("circle", "none")].trace["b"])
    assert 1e-3 < b.min() < 1e-2


def test_bench_run_writes_the_trace_contract(tmp_path, capsys):
    """`bench run --controller smc --case offset-line --disturbance none`: the trace file of issue 2."""
    out = tmp_path / "runs"
    assert main(["run", "--controller", "smc", "--case", "offset-line", "--disturbance", "none",
                 "--out", str(out), "-q"]) == 0
    df, meta = read_trace(out / "smc" / "offset-line" / "none" / "trace.parquet")
    for col in ("t", "x", "y", "psi", "u", "v", "r", "tau_u", "tau_r", "x_d", "y_d",
                "u_d", "v_d", "e_u", "e_v", "S_1", "S_2", "b"):
        assert col in df.columns
    assert len(df) == 3001 and df["t"].iloc[-1] == pytest.approx(30.0)
    assert np.allclose(np.diff(df["t"]), 0.01)
    assert meta["status"] == "ok" and meta["t_end"] == 30.0
    assert meta["config"]["controller"]["gains"]["W_2"] == 3.0
    assert meta["config"]["case"]["id"] == "offset-line"
    assert meta["units"]["tau_r"] == "N m"
    assert position_error(df)[-1] < 1e-3
    metrics = pd.read_csv(out / "metrics.csv")
    assert metrics.loc[0, "status"] == "ok" and metrics.loc[0, "ss_max_error"] < 1e-3
