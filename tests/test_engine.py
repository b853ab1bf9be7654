"""The two stepping loops of bench.sim.engine: batch == alone, numba == numpy, failures stay local,
online metrics == metrics of the trace."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from bench import registry
from bench.sim.harness import simulate, simulate_batch
from bench.analysis.metrics import PATH_FRAME_COLUMNS, run_metrics
from bench.scenarios import SimSettings
from bench.controllers.smc import PaperSMC, smc_law
from bench.plants.remus import PAPER

CASES = ("line", "offset-line", "circle")
DISTURBANCES = ("none", "constant", "sinusoidal", "pulse")


def kernel_controllers() -> list[str]:
    return [n for n in registry.controllers.names() if registry.controllers.get(n).kernel is not None]


def assert_same_run(a, b, rtol=1e-9):
    """Same status, message, end, rows, control statistics; traces equal to rounding."""
    assert (a.status, a.message, a.t_end) == (b.status, b.message, b.t_end)
    assert list(a.trace) == list(b.trace)
    for name, col in a.trace.items():
        other = b.trace[name]
        assert col.shape == other.shape, name
        scale = np.nanmax(np.abs(other)) if np.any(np.isfinite(other)) else 1.0
        np.testing.assert_allclose(col, other, rtol=rtol, atol=rtol * scale, equal_nan=True, err_msg=name)
    for name, value in a.control_stats.items():
        if name.startswith("compute_time"):  # wall-clock timing: measured, not deterministic
            continue
        assert value == pytest.approx(b.control_stats[name], rel=rtol, abs=1e-12), name


def mixed_batch():
    """Different cases, disturbances, perturbed plants and initial states."""
    cases = [registry.cases.get(c) for c in ("line", "offset-line", "circle", "line", "circle")]
    dists = [registry.disturbances.get(d) for d in ("none", "pulse", "sinusoidal", "constant", "pulse")]
    params = [PAPER, PAPER.scaled(X_u=1.2, N_r=0.8), PAPER.scaled(Y_vdot=0.9), PAPER.scaled(X_udot=1.15), PAPER]
    x0 = np.zeros((6, 5))
    x0[:, 3] = [0.5, -0.3, 0.2, 0.0, 0.0, 0.1]
    x0[:, 4] = [-1.0, 0.5, 0.0, 0.5, 0.0, 0.0]
    return cases, dists, params, x0


@pytest.mark.parametrize("engine", ["numba", "numpy"])
def test_batch_equals_each_element_alone(engine):
    cases, dists, params, x0 = mixed_batch()
    settings = SimSettings(duration=1.0 if engine == "numpy" else 10.0)
    batch = simulate_batch(PaperSMC(), cases, dists, params, settings, x0, engine=engine)
    assert {r.engine for r in batch} == {engine}
    for i, r in enumerate(batch):
        alone = simulate(PaperSMC(), cases[i], dists[i], params[i], settings, x0[:, i], engine=engine)
        assert_same_run(r, alone, rtol=1e-12)
        assert r.config["plant"] == params[i].as_dict() and r.config["initial_state"] == list(x0[:, i])
    # the elements really differ
    assert len({round(r.trace["x"][-1], 6) for r in batch}) == 5


@pytest.mark.parametrize("name", kernel_controllers())
def test_numba_equals_numpy(name):
    cls = registry.controllers.get(name)
    cells = [(c, d) for c in CASES for d in DISTURBANCES]
    cases = [registry.cases.get(c) for c, _ in cells]
    dists = [registry.disturbances.get(d) for _, d in cells]
    settings = SimSettings(duration=6.0)  # past the pulse (5-6 s)
    fast = simulate_batch(cls(), cases, dists, settings=settings, engine="numba")
    slow = simulate_batch(cls(), cases, dists, settings=settings, engine="numpy")
    for a, b in zip(fast, slow):
        assert (a.engine, b.engine) == ("numba", "numpy")
        assert_same_run(a, b)


# --- failures in a batch ---------------------------------------------------------------
def tripwire_law(x, y, psi, u, v, r, I_u, I_v, x_d, y_d, x_d1, y_d1, x_d2, y_d2, x_d3, y_d3,
                 M_1, M_2, M_3, X_u, Y_v, N_r, a_12, a_13, a_23,
                 k_x, k_y, l_x, l_y, lambda_1, lambda_2, lambda_3, k_1, k_2, W_1, W_2, gamma, b_min,
                 singular_after, nan_after):
    """The paper's law, made singular once ``x_d > singular_after`` and NaN once ``x_d > nan_after``."""
    out = smc_law(x, y, psi, u, v, r, I_u, I_v, x_d, y_d, x_d1, y_d1, x_d2, y_d2, x_d3, y_d3,
                  1.0, M_1, M_2, M_3, X_u, Y_v, N_r, a_12, a_13, a_23,
                  k_x, k_y, l_x, l_y, lambda_1, lambda_2, lambda_3, k_1, k_2, W_1, W_2, gamma, b_min)
    tau_u = out[0] + 0.0 * x_d / (x_d <= nan_after)  # 0/0 = NaN past the wire
    return (tau_u,) + out[1:-1] + ((out[-1]) | (x_d > singular_after),)


class Tripwire(PaperSMC):
    """Per-element arguments: each element has its own wires (m of x_d)."""

    name = "tripwire"
    kernel = staticmethod(tripwire_law)
    wires = None

    def kernel_args(self):
        base = super().kernel_args()[1:]  # without `saturated` (a branch, not elementwise)
        B = self.wires.shape[1]
        return np.vstack([np.repeat(base[:, None], B, axis=1), self.wires])


@pytest.mark.parametrize("engine", ["numba", "numpy"])
def test_failures_do_not_disturb_the_others(engine):
    line, pulse = registry.cases.get("line"), registry.disturbances.get("pulse")
    settings = SimSettings(duration=1.0, error_bound=50.0)
    inf = 1e9
    # element 0 healthy, 1 singular at x_d > 0.3 (t = 0.301), 2 NaN at x_d > 0.6, 3 far away (bound)
    wires = np.array([[inf, 0.3, inf, inf], [inf, inf, 0.6, inf]])
    x0 = np.zeros((6, 4))
    x0[0, 3] = 60.0
    ctrl = Tripwire()
    ctrl.wires = wires
    batch = simulate_batch(ctrl, [line] * 4, [pulse] * 4, PAPER, settings, x0, engine=engine)
    assert [r.status for r in batch] == ["ok", "singular", "diverged", "diverged"]
    assert [r.t_end for r in batch] == [1.0, 0.301, 0.601, 0.0]
    assert batch[1].message.startswith("tripwire: |b| = ") and batch[1].message.endswith("at t = 0.301 s (eq 23 undefined)")
    assert batch[2].message == "non-finite state or control at t = 0.601 s"
    assert batch[3].message == "position error 60 m > bound 50 m at t = 0.000 s"
    # the stopping row is logged, nothing after it
    assert [r.trace["t"][-1] for r in batch] == [1.0, 0.301, 0.601, 0.0]
    assert [len(r.trace["t"]) for r in batch] == [101, 32, 62, 1]
    # the healthy element equals the paper's law alone, bit for bit
    alone = simulate(PaperSMC(), line, pulse, PAPER, settings, engine=engine)
    assert_same_run(batch[0], alone, rtol=0.0)
    # and the failed ones equal their own runs alone up to their stop
    for i in (1, 2):
        solo = Tripwire()
        solo.wires = wires[:, i:i + 1]
        assert_same_run(batch[i], simulate_batch(solo, [line], [pulse], PAPER, settings, engine=engine)[0], rtol=0.0)


# --- metrics without traces ------------------------------------------------------------
@pytest.mark.parametrize("engine", ["numba", "numpy"])
def test_online_metrics_equal_trace_metrics(engine):
    cells = [("line", "none"), ("offset-line", "pulse"), ("circle", "sinusoidal"), ("circle", "constant")]
    cases = [registry.cases.get(c) for c, _ in cells]
    dists = [registry.disturbances.get(d) for _, d in cells]
    duration = 12.0 if engine == "numba" else 2.0
    settings = SimSettings(duration=duration)
    band, window = 0.5, duration / 3
    x0 = np.zeros((6, 4))
    x0[0, 1] = -25.0  # 30.07 m behind the offset line at t = 0; the error grows past 30.1 m before closing
    settings_b = replace(settings, error_bound=30.1)
    seen = []
    for s, init in ((settings, None), (settings_b, x0)):
        traced = simulate_batch(PaperSMC(), cases, dists, settings=s, initial_states=init, engine=engine)
        online = simulate_batch(PaperSMC(), cases, dists, settings=s, initial_states=init, engine=engine,
                                keep_trace=False, metrics=True, band=band, ss_window=window)
        for a, b in zip(traced, online):
            assert b.trace == {} and (a.status, a.t_end, a.message) == (b.status, b.t_end, b.message)
            assert a.final == b.final
            expected = run_metrics(a.trace, a.control_stats, a.status, duration, band=band, ss_window=window)
            assert set(expected) == set(b.metrics)
            for key, value in expected.items():
                if key.startswith("compute_time"):  # two runs, two clocks: measured, not equal
                    assert np.isnan(b.metrics[key]) == (engine == "numba"), key
                    continue
                # the trace's path angle is a finite difference of the logged reference, the engine's exact
                rel = 1e-5 if key in PATH_FRAME_COLUMNS else 1e-9
                assert b.metrics[key] == pytest.approx(value, rel=rel, abs=1e-12, nan_ok=True), key
            seen.append(b)
    # the cases exercise what matters: settling times, steady-state windows, a run stopped half-way
    assert sum(np.isfinite(r.metrics["settling_time"]) for r in seen[:4]) >= 2
    assert all(np.isfinite(r.metrics["ss_rms_error"]) for r in seen[:4])
    assert seen[5].status == "diverged" and 0.0 < seen[5].t_end < duration
    assert np.isnan(seen[5].metrics["ss_rms_error"]) and seen[5].metrics["iae"] > 0


def test_compiled_loop_is_cached_on_disk(tmp_path, monkeypatch):
    """The generated loop is written under the cache folder and numba caches it there."""
    from bench.sim import compiled, engine

    monkeypatch.setenv("AUV_BENCH_CACHE", str(tmp_path))
    monkeypatch.setattr(compiled, "_LOOPS", {})  # the loops are built (and memoised) in bench.sim.compiled
    ctrl = PaperSMC()
    loops = engine.compiled_loop(ctrl, len(ctrl.kernel_args()))
    assert loops["cached"] and loops["path"].startswith(str(tmp_path))
    source = open(loops["path"]).read()
    assert "KERNEL(y0, y1, y2, y3, y4, y5, z0, z1, ref[0]" in source and "a22)" in source


def test_one_compiled_loop_serves_every_reference_and_current(monkeypatch):
    """A law's loop is compiled once per plant, not per batch shape: references of no piece and of many pieces,
    batches without and with a current (the still-water kernel or the kernel in the current) all run the same
    loop, and each gives the numpy loop's runs. (Each such choice compiled a loop of its own before: 58 loops in
    a cold test run instead of 39.)"""
    from bench.sim import compiled

    monkeypatch.setattr(compiled, "_LOOPS", {})  # built again here, loaded from the on-disk cache when warm
    settings = SimSettings(duration=1.0)
    batches = [(("line", "survey"), ("none", "none")), (("line",), ("current-0.3",)),
               (("survey", "circle"), ("current-varying", "pulse"))]
    for case_names, dist_names in batches:
        cases = [registry.cases.get(c) for c in case_names]
        dists = [registry.disturbances.get(d) for d in dist_names]
        fast = simulate_batch(PaperSMC(), cases, dists, settings=settings, engine="numba")
        slow = simulate_batch(PaperSMC(), cases, dists, settings=settings, engine="numpy")
        for a, b in zip(fast, slow):
            assert a.engine == "numba"
            assert_same_run(a, b)
    assert len(compiled._LOOPS) == 1
