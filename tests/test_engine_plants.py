"""The engine's plug-in plants, currents and sampled laws, against oracles.

* a plant with an allocation layer and a force map that realise exactly the
  paper's plant gives the paper's runs, with its extra columns logged;
* the paper's plant in a constant current: the analytic drift of a vehicle
  at rest, and numba == numpy with a time-varying current;
* a law with a declared sample period equals the same law run with that
  control period (the zero-order hold is the same), in both loops;
* the harness tells a law what it runs on (``prepare``) before ``design``.
"""

from __future__ import annotations

import os
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from bench import registry
from bench.control import Controller, RunContext
from bench.errors import InputError
from bench.scenarios import SimSettings
from bench.sim.harness import TRACE_COLUMNS, simulate, simulate_batch
from bench.controllers.smc import PaperSMC
from bench.plants.base import Plant
from bench.plants.remus import PAPER, REMUS_3DOF, remus_kernel

from test_engine import assert_same_run

LINE, CIRCLE, OFFSET = (registry.cases.get(c) for c in ("line", "circle", "offset-line"))
NONE, CONSTANT, PULSE = (registry.disturbances.get(d) for d in ("none", "constant", "pulse"))


# --- a plant with allocation: the paper's plant driven through "half-force" inputs ---------------------
def half_allocate(tau_u, tau_r, u, M_1, M_2, M_3, X_u, Y_v, N_r, a_12, a_13, a_23):
    """Inputs that are half the force and moment (a gearing, to exercise the allocation path)."""
    return 0.5 * tau_u, 0.5 * tau_r


def double_forces(u, v, r, a_1, a_2, M_1, M_2, M_3, X_u, Y_v, N_r, a_12, a_13, a_23):
    return 2.0 * a_1, 2.0 * a_2, 0.0 * a_1 + 0.25 * u  # a fake "side force" that depends on the motion


def geared_kernel(psi, u, v, r, a_1, a_2, d_1, d_2, c_x, c_y, cd_x, cd_y, *p):
    return remus_kernel(psi, u, v, r, 2.0 * a_1, 2.0 * a_2, d_1, d_2, c_x, c_y, cd_x, cd_y, *p)


GEARED = Plant(name="geared", description="the paper's plant behind a 1:2 gearing", rhs=REMUS_3DOF.rhs,
               kernel=geared_kernel, parameter_sets={"paper": PAPER}, input_names=("half_u", "half_r"),
               input_units=("N", "N m"), allocate=half_allocate, forces=double_forces)


@pytest.mark.parametrize("engine", ["numba", "numpy"])
def test_an_allocated_plant_that_realises_the_paper_plant_gives_its_runs(engine):
    settings = SimSettings(duration=6.0 if engine == "numba" else 1.0)
    cases, dists = [LINE, CIRCLE, OFFSET], [NONE, PULSE, CONSTANT]
    direct = simulate_batch(PaperSMC(), cases, dists, settings=settings, engine=engine)
    geared = simulate_batch(PaperSMC(), cases, dists, settings=settings, plant=GEARED, engine=engine)
    for a, b in zip(direct, geared):
        assert list(b.trace)[:len(TRACE_COLUMNS)] == list(TRACE_COLUMNS)
        assert list(b.trace)[len(TRACE_COLUMNS):len(TRACE_COLUMNS) + 5] == [
            "half_u_cmd", "half_r_cmd", "half_u", "half_r", "tau_v"]
        for col in a.trace:  # state, forces (tau_u, tau_r = 2 x the applied half inputs), commands, signals
            np.testing.assert_allclose(b.trace[col], a.trace[col], rtol=1e-12, atol=1e-12, err_msg=col)
        np.testing.assert_allclose(b.trace["half_u"], 0.5 * a.trace["tau_u"], rtol=1e-15)
        np.testing.assert_allclose(b.trace["half_r_cmd"], 0.5 * a.trace["tau_r_cmd"], rtol=1e-15)
        np.testing.assert_allclose(b.trace["tau_v"], 0.25 * a.trace["u"], rtol=1e-15)
        assert b.config["plant_model"]["name"] == "geared" and "plant_model" not in a.config


def test_allocated_plant_numba_equals_numpy_with_limits_on_the_plant_inputs():
    from bench.scenarios.operation import Actuators

    act = Actuators(tau_u_max=5.0, tau_r_max=1.0, tau_r_rate_max=10.0, lag_u=0.3)
    settings = SimSettings(duration=1.0, control_period=0.01, log_rate=100.0, actuators=act)
    fast = simulate_batch(PaperSMC(), [LINE, CIRCLE], [NONE, CONSTANT], settings=settings, plant=GEARED,
                          engine="numba")
    slow = simulate_batch(PaperSMC(), [LINE, CIRCLE], [NONE, CONSTANT], settings=settings, plant=GEARED,
                          engine="numpy")
    for a, b in zip(fast, slow):
        assert_same_run(a, b)
        # the limits act on the plant's inputs: the applied half inputs stay within them
        assert np.max(np.abs(a.trace["half_u"])) <= 5.0 and np.max(np.abs(a.trace["half_r"])) <= 1.0
        assert np.max(np.abs(a.trace["half_r_cmd"])) > 1.0  # the law asked for more
        assert a.control_stats["sat_n_r"] > 0


# --- currents ---------------------------------------------------------------------------------------------
class Idle(Controller):
    """No force, no moment (an oracle's open loop)."""

    name = "idle"

    @staticmethod
    def kernel(x, y, psi, u, v, r, x_d, y_d, x_d1, y_d1, x_d2, y_d2, x_d3, y_d3):
        zero = 0.0 * x
        return zero, zero, zero > 1.0


def _constant_current(B, n_ctrl, c_x, c_y):
    C = np.zeros((B, n_ctrl + 2, 2))
    C[..., 0], C[..., 1] = c_x, c_y
    return C


@pytest.mark.parametrize("engine", ["numba", "numpy"])
def test_a_vehicle_at_rest_drifts_with_a_constant_current_as_the_analytic_solution(engine):
    # heading 0, current c along x: u_r = u - c obeys u_r' = M_1 X_u u_r (no sway, no yaw: r = v_r = 0),
    # so u = c (1 - exp(l t)) and x = c t + c (1 - exp(l t)) / l, l = M_1 X_u < 0; y stays 0.
    c, T = 0.4, 5.0
    settings = SimSettings(duration=T if engine == "numba" else 1.0)
    n_ctrl = int(round(settings.duration / settings.control_period))
    r = simulate(Idle(), LINE, NONE, settings=settings, currents=_constant_current(1, n_ctrl, c, 0.0), engine=engine)
    lam = PAPER.M_1 * PAPER.X_u
    t = r.trace["t"]
    np.testing.assert_allclose(r.trace["u"], c * (1 - np.exp(lam * t)), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(r.trace["x"], c * t + c * (1 - np.exp(lam * t)) / lam, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(r.trace["y"], 0.0, atol=1e-14)
    assert r.trace["x"][-1] > 0.1 * c * t[-1]  # it really moved (the water drags it along: l = -0.28 1/s)


def test_current_in_the_earth_frame_rotates_into_the_body_frame():
    # a vehicle heading east (psi = pi/2) at rest in a northward current drifts north over ground, and
    # its body-frame velocity is a sway: v = -c (1 - exp(M_2 Y_v t)) with u = 0 (no yaw: r stays 0 as u v = 0)
    c = 0.3
    settings = SimSettings(duration=2.0)
    n_ctrl = int(round(settings.duration / settings.control_period))
    x0 = np.array([0.0, 0.0, np.pi / 2, 0.0, 0.0, 0.0])
    r = simulate(Idle(), LINE, NONE, settings=settings, initial_state=x0,
                 currents=_constant_current(1, n_ctrl, c, 0.0))
    t = r.trace["t"]
    lam = PAPER.M_2 * PAPER.Y_v
    np.testing.assert_allclose(r.trace["v"], -c * (1 - np.exp(lam * t)), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(r.trace["u"], 0.0, atol=1e-12)
    np.testing.assert_allclose(r.trace["x"], c * t + c * (1 - np.exp(lam * t)) / lam, rtol=1e-9, atol=1e-12)


def test_time_varying_current_numba_equals_numpy_and_matches_dop853():
    from scipy.integrate import solve_ivp

    settings = SimSettings(duration=2.0, control_period=0.01, log_rate=100.0)
    n_ctrl = int(round(2.0 / 0.01))
    tk = np.arange(n_ctrl + 2) * 0.01
    C = np.stack([0.3 * np.sin(tk), 0.2 + 0.1 * np.cos(2 * tk)], axis=-1)[None]  # (1, n_ctrl + 2, 2)
    x0 = np.array([0.0, 0.0, 0.3, 0.5, 0.1, 0.2])
    fast = simulate(Idle(), LINE, NONE, settings=settings, initial_state=x0, currents=C, engine="numba")
    slow = simulate(Idle(), LINE, NONE, settings=settings, initial_state=x0, currents=C, engine="numpy")
    assert_same_run(fast, slow)

    def current(t):  # linear between the samples, as the engine's contract says
        k = min(int(t / 0.01), n_ctrl)
        w = (t - k * 0.01) / 0.01
        c = C[0, k] + w * (C[0, k + 1] - C[0, k])
        return c, (C[0, k + 1] - C[0, k]) / 0.01

    def f(t, x):
        (c_x, c_y), (cd_x, cd_y) = current(t)
        return remus_kernel(x[2], x[3], x[4], x[5], 0.0, 0.0, 0.0, 0.0, c_x, c_y, cd_x, cd_y, *PAPER.coefficients())

    sol = solve_ivp(f, (0.0, 2.0), x0, method="DOP853", rtol=1e-11, atol=1e-12, t_eval=fast.trace["t"],
                    max_step=0.01)
    for j, name in enumerate(("x", "y", "psi", "u", "v", "r")):
        np.testing.assert_allclose(fast.trace[name], sol.y[j], rtol=1e-6, atol=1e-8, err_msg=name)


def test_without_a_current_the_kernel_is_the_paper_rhs_bit_for_bit():
    from bench.plants.remus import remus_rhs

    rng = np.random.default_rng(3)
    args = rng.normal(size=(8, 1000))
    zero = np.zeros(1000)
    a = remus_kernel(*args[:4], *args[4:8], zero, zero, zero, zero, *PAPER.coefficients())
    b = remus_rhs(*args[:4], *args[4:8], *PAPER.coefficients())
    for x, y in zip(a, b):
        assert np.array_equal(x, y)


# --- a law's own sample period ------------------------------------------------------------------------------
class SampledSMC(PaperSMC):
    name = "smc-sampled"
    sample_period = 0.02


@pytest.mark.parametrize("engine", ["numba", "numpy"])
def test_a_declared_sample_period_holds_the_law_as_that_control_period_would(engine):
    T = 4.0 if engine == "numba" else 0.6
    sampled = simulate_batch(SampledSMC(), [LINE, CIRCLE], [PULSE, CONSTANT],
                             settings=SimSettings(duration=T, log_rate=50.0), engine=engine)
    coarse = simulate_batch(PaperSMC(), [LINE, CIRCLE], [PULSE, CONSTANT],
                            settings=SimSettings(duration=T, control_period=0.02, log_rate=50.0), engine=engine)
    for a, b in zip(sampled, coarse):
        assert a.status == b.status == "ok" and a.config["sample_period"] == pytest.approx(0.02)
        for col in b.trace:
            np.testing.assert_allclose(a.trace[col], b.trace[col], rtol=1e-9, atol=1e-9, err_msg=col)
        # the command holds over each sample: 20 control periods of 1 ms between changes
        assert a.control_stats["control_steps"] == 20 * b.control_stats["control_steps"]
        assert a.control_stats["tv_tau_u"] == pytest.approx(b.control_stats["tv_tau_u"], rel=1e-9)


def test_sampled_law_numba_equals_numpy():
    settings = SimSettings(duration=0.5, log_rate=100.0)
    fast = simulate_batch(SampledSMC(), [LINE, CIRCLE], [NONE, PULSE], settings=settings, engine="numba")
    slow = simulate_batch(SampledSMC(), [LINE, CIRCLE], [NONE, PULSE], settings=settings, engine="numpy")
    for a, b in zip(fast, slow):
        assert_same_run(a, b)


def test_a_sample_period_that_is_no_multiple_of_the_control_period_is_bad_input():
    class Odd(PaperSMC):
        name = "smc-odd"
        sample_period = 0.0025

    with pytest.raises(InputError, match=r"controller 'smc-odd': sample_period 0.0025 s is not a whole multiple of "
                                         r"the control period 0.001 s"):
        simulate(Odd(), LINE, NONE, settings=SimSettings(duration=0.1))


def test_the_law_is_told_what_it_runs_on_before_design():
    seen: list = []

    class Curious(PaperSMC):
        name = "smc-curious"

        def prepare(self, context: RunContext) -> None:
            seen.append(("prepare", context))

        def design(self, references):
            seen.append(("design", references.shape))

    settings = replace(SimSettings(duration=0.1), control_period=0.002, log_rate=100.0)
    simulate_batch(Curious(), [LINE, CIRCLE], [NONE, NONE], [PAPER, PAPER.scaled(X_u=1.1)], settings)
    (what, ctx), (what2, shape) = seen
    assert (what, what2, shape) == ("prepare", "design", (10, 2))
    assert ctx.plant is REMUS_3DOF and ctx.settings is settings and ctx.params[1].X_u == pytest.approx(1.1 * PAPER.X_u)
    assert (ctx.control_period, ctx.sample_period) == (0.002, 0.002)


# --- a compute() law in the compiled loop (engine "hybrid") ---------------------------------------------------
class ComputeOnlySMC(PaperSMC):
    """The paper's law through compute() alone (no kernel the compiled loop could inline)."""

    name = "smc-compute-only"
    kernel = None

    def compute(self, t, x, ref, z):
        from bench.control import ControlOutput
        from bench.controllers.smc import smc_law

        with np.errstate(invalid="ignore", divide="ignore"):
            out = smc_law(*x, *z, *ref, *self.kernel_args())
        B = x.shape[1]
        b = lambda v: np.broadcast_to(np.asarray(v, dtype=float), (B,))  # noqa: E731
        return ControlOutput(tau=np.stack([b(out[0]), b(out[1])]), z_dot=np.stack([b(out[2]), b(out[3])]),
                             signals=dict(zip(self.signal_names, (b(v) for v in out[4:11]))),
                             singular=np.broadcast_to(np.asarray(out[11], dtype=bool), (B,)))


class SampledComputeOnlySMC(ComputeOnlySMC):
    name = "smc-compute-only-sampled"
    sample_period = 0.01


def _realistic_settings(duration):
    from bench.scenarios.operation import Actuators, Noise

    return SimSettings(duration=duration, control_period=0.002, log_rate=100.0,
                       actuators=Actuators(tau_u_max=40.0, tau_r_max=20.0, tau_r_rate_max=200.0, lag_u=0.2),
                       noise=Noise(std_x=0.01, std_y=0.01, std_psi=0.002, std_r=0.001))


@pytest.mark.parametrize("law", [ComputeOnlySMC, SampledComputeOnlySMC])
def test_hybrid_equals_numpy_and_the_compiled_law(law):
    cases, dists = [LINE, CIRCLE, OFFSET, CIRCLE], [NONE, PULSE, CONSTANT, NONE]
    settings = _realistic_settings(1.0)
    n_ctrl = int(round(1.0 / settings.control_period))
    C = np.zeros((4, n_ctrl + 2, 2))
    C[3, :, 1] = 0.2  # one element in a current
    x0 = np.zeros((6, 4))
    x0[0, 1] = 50.0  # far from the reference at once: diverged at t = 0 beside the others
    kw = dict(settings=replace(settings, error_bound=20.0), currents=C, initial_states=x0, metrics=True)
    hybrid = simulate_batch(law(), cases, dists, engine="hybrid", **kw)
    slow = simulate_batch(law(), cases, dists, engine="numpy", **kw)
    assert [r.engine for r in hybrid] == ["hybrid"] * 4 and hybrid[1].status == "diverged"
    for a, b in zip(hybrid, slow):
        assert_same_run(a, b)
        for key, value in b.metrics.items():
            if not key.startswith("compute_time"):
                assert a.metrics[key] == pytest.approx(value, rel=1e-9, abs=1e-12, nan_ok=True), key
    if law is ComputeOnlySMC:  # the same law compiled into the loop
        fast = simulate_batch(PaperSMC(), cases, dists, engine="numba", **kw)
        for a, b in zip(hybrid, fast):
            assert_same_run(replace(a, message=a.message.replace(law.name, "smc")), b)


def test_hybrid_on_an_allocated_plant_and_a_law_that_raises():
    settings = SimSettings(duration=0.6)
    geared = simulate_batch(ComputeOnlySMC(), [LINE, CIRCLE], [NONE, PULSE], settings=settings, plant=GEARED,
                            engine="hybrid")
    slow = simulate_batch(ComputeOnlySMC(), [LINE, CIRCLE], [NONE, PULSE], settings=settings, plant=GEARED,
                          engine="numpy")
    for a, b in zip(geared, slow):
        assert_same_run(a, b)

    class Raises(ComputeOnlySMC):
        name = "smc-raises"
        sample_period = 0.01

        def compute(self, t, x, ref, z):
            if t >= 0.3:
                raise ArithmeticError("no")
            return super().compute(t, x, ref, z)

    r, s = (simulate(Raises(), LINE, NONE, settings=settings, engine=e) for e in ("hybrid", "numpy"))
    assert (r.status, r.t_end, r.message) == (s.status, s.t_end, s.message) == (
        "error", 0.3, "ArithmeticError: no at t = 0.300 s")
    assert_same_run(r, s)


# --- a compute() law's batch shared with a worker process (bench.studies.matrix.run_plan) ----------------------
def test_run_plan_shares_a_compute_only_batch_with_a_worker_and_the_runs_are_one_batchs(monkeypatch):
    """Half of a compute()-only law's batch runs in a spawned worker: the runs, in plan order, equal one batch's."""
    import concurrent.futures as cf

    from bench.studies.matrix import run_plan

    submitted = []
    real_submit = cf.ProcessPoolExecutor.submit

    def spy(self, fn, *args, **kwargs):
        submitted.append(len(args[3]))  # the cases sent to the worker
        return real_submit(self, fn, *args, **kwargs)

    monkeypatch.setattr(cf.ProcessPoolExecutor, "submit", spy)
    monkeypatch.setattr("os.cpu_count", lambda: 2)
    cases, dists = [LINE, OFFSET, CIRCLE], [NONE, PULSE]
    settings = _realistic_settings(0.6)
    short = run_plan([SampledComputeOnlySMC], cases, dists, None, settings, progress=False)
    assert submitted == [], "6 runs of 0.6 s: shorter than OFFLOAD_MIN_SECONDS, no worker"
    monkeypatch.setenv("AUV_BENCH_WORKERS", "1")  # a worker whatever the batch's length
    shared = run_plan([SampledComputeOnlySMC, PaperSMC], cases, dists, None, settings, progress=False)
    assert submitted == [3], "half of the compute()-only law's 6 runs went to the worker, none of the compiled law's"
    monkeypatch.setenv("AUV_BENCH_WORKERS", "0")
    alone = run_plan([SampledComputeOnlySMC, PaperSMC], cases, dists, None, settings, progress=False)
    assert submitted == [3], "AUV_BENCH_WORKERS=0: no worker"
    assert [(r.controller, r.case, r.disturbance) for r in shared] == \
        [(r.controller, r.case, r.disturbance) for r in alone] == \
        [(law.name, c.id, d.id) for law in (SampledComputeOnlySMC, PaperSMC) for c in cases for d in dists]
    for a, b in zip(shared, alone):
        assert_same_run(a, b)
    for a, b in zip(short, alone):
        assert_same_run(a, b)


def test_run_plan_runs_a_law_the_worker_cannot_take_here(monkeypatch):
    """A law that does not pickle (a local class) is run in this process: same runs as without a worker."""
    from bench.studies.matrix import run_plan

    class Local(SampledComputeOnlySMC):
        name = "smc-local"

    monkeypatch.setattr("os.cpu_count", lambda: 2)
    monkeypatch.setenv("AUV_BENCH_WORKERS", "1")  # a worker whatever the batch's length
    settings = _realistic_settings(0.3)
    shared = run_plan([Local], [LINE, CIRCLE], [NONE], None, settings, progress=False)
    monkeypatch.setenv("AUV_BENCH_WORKERS", "0")
    alone = run_plan([Local], [LINE, CIRCLE], [NONE], None, settings, progress=False)
    assert [r.case for r in shared] == ["line", "circle"] and all(r.status == "ok" for r in shared)
    for a, b in zip(shared, alone):
        assert_same_run(a, b)


_SCRIPT = '''
from bench import registry
from bench.scenarios import SimSettings
from bench.studies.matrix import run_plan
from test_engine_plants import ComputeOnlySMC  # the tests' folder is on PYTHONPATH

print("top-level code ran", flush=True)


def go():
    cases = [registry.cases.get(c) for c in ("line", "circle")]
    runs = run_plan([ComputeOnlySMC], cases, [registry.disturbances.get("none")], None, SimSettings(duration=0.2),
                    progress=False)
    print("statuses", [r.status for r in runs], flush=True)
'''


@pytest.mark.parametrize("guarded", [False, True])
def test_a_script_without_a_main_guard_is_not_run_again_by_the_worker(tmp_path, guarded):
    """A spawned worker imports the parent's main script: without an ``if __name__ == "__main__"`` guard the batch
    stays in this process (the script's top level runs once); with one, half of it goes to the worker (which
    imports the script, so its top-level line runs there too)."""
    import subprocess
    import sys

    script = tmp_path / "user_script.py"
    script.write_text(_SCRIPT + ('\nif __name__ == "__main__":\n    go()\n' if guarded else "\ngo()\n"))
    here = Path(__file__).resolve()
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(here.parents[1]), str(here.parent)]))
    env["AUV_BENCH_WORKERS"] = "1"  # a worker whatever the batch's length (0.2 s runs: none by default)
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, env=env, timeout=300,
                         cwd=tmp_path)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "statuses ['ok', 'ok']" in out.stdout
    offloads = guarded and (os.cpu_count() or 1) > 1
    assert out.stdout.count("top-level code ran") == (2 if offloads else 1), out.stdout
