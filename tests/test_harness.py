"""The harness against an independent integration, and its bookkeeping (rows, end times, statuses).

Accuracy oracle (issue 2): the fixed-step loop (RK4 at ``dt``, control held
over the period, integrators by forward Euler on the control grid) converges
to a tight-tolerance ``solve_ivp(method="DOP853")`` solution of the *continuous*
closed loop (the law evaluated at every instant, its integrators as ODE
states) as the step shrinks, at first order (the zero-order hold), and is
within 3 mm of it at the default 1 ms.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from bench import registry
from bench.control import ControlOutput, Controller
from bench.sim.engine import jit_function
from bench.sim.harness import TRACE_COLUMNS, simulate, simulate_batch
from bench.scenarios import SimSettings, reference_kernel
from bench.controllers.smc import PaperSMC
from bench.plants.remus import PAPER, remus_rhs

CASES = ("line", "offset-line", "circle")
STEPS = (0.004, 0.002, 0.001)  # s: dt = control period
LOG_RATE = 25.0  # Hz: a multiple of every step above


def continuous_solution(controller: Controller, case, t_eval: np.ndarray):
    """The closed loop as one ODE ``(x, z)``, the law evaluated continuously; DOP853, rtol 1e-10."""
    kernel = jit_function(type(controller).kernel)  # the same law, compiled for speed
    rhs, ref_k = jit_function(remus_rhs), jit_function(reference_kernel)
    args = tuple(float(a) for a in controller.kernel_args())
    rc = tuple(float(c) for c in case.coefficients())
    P = PAPER.coefficients()
    nz = len(controller.state_names)

    def f(t, y):
        ref = ref_k(t, *rc)
        out = kernel(*y, *ref, *args)
        dx = rhs(y[2], y[3], y[4], y[5], out[0], out[1], 0.0, 0.0, *P)
        return np.array([*dx, *out[2:2 + nz]])

    y0 = np.concatenate([case.initial_state, np.zeros(nz)])
    sol = solve_ivp(f, (0.0, float(t_eval[-1])), y0, method="DOP853", rtol=1e-10, atol=1e-12, t_eval=t_eval)
    assert sol.status == 0, sol.message
    return sol.y


@pytest.mark.parametrize("case_id", CASES)
def test_fixed_step_converges_to_dop853(case_id):
    case = registry.cases.get(case_id)
    none = registry.disturbances.get("none")
    controller = PaperSMC()
    duration = case.duration
    t_eval = np.arange(int(round(duration * LOG_RATE)) + 1) / LOG_RATE
    ref = continuous_solution(controller, case, t_eval)
    errors = []
    for h in STEPS:
        r = simulate(controller, case, none, settings=SimSettings(dt=h, control_period=h, log_rate=LOG_RATE))
        assert r.status == "ok"
        np.testing.assert_allclose(r.trace["t"], t_eval, rtol=0, atol=1e-12)
        errors.append(float(np.max(np.hypot(r.trace["x"] - ref[0], r.trace["y"] - ref[1]))))
    # first order in the step (zero-order hold, Euler integrators): halving the step halves the error
    for coarse, fine in zip(errors, errors[1:]):
        assert 1.6 < coarse / fine < 2.4, errors
    assert errors[-1] < 3e-3, f"{case_id}: {errors[-1] * 1e3:.2f} mm at 1 ms"


def test_trace_rows_and_end_time():
    case, none = registry.cases.get("line"), registry.disturbances.get("none")
    for log_rate, rows in ((100.0, 201), (50.0, 101), (1000.0, 2001)):
        r = simulate(PaperSMC(), case, none, settings=SimSettings(duration=2.0, log_rate=log_rate))
        assert (r.status, r.message, r.t_end) == ("ok", "", 2.0)
        assert list(r.trace) == [*TRACE_COLUMNS, *PaperSMC.signal_names]
        assert all(len(v) == rows for v in r.trace.values())
        np.testing.assert_allclose(r.trace["t"], np.arange(rows) / log_rate, atol=1e-12)
        assert np.all(np.isfinite(np.column_stack(list(r.trace.values()))))
        assert r.final["t"] == 2.0 and r.final["x"] == r.trace["x"][-1]
    # a control period of several plant steps: same rows, and the result moves little
    a = simulate(PaperSMC(), case, none, settings=SimSettings(duration=2.0))
    b = simulate(PaperSMC(), case, none, settings=SimSettings(duration=2.0, dt=0.0005, control_period=0.001))
    assert len(b.trace["t"]) == len(a.trace["t"])
    assert np.max(np.abs(a.trace["x"] - b.trace["x"])) < 1e-4


def test_control_stats_on_the_control_grid():
    # tv, peak, effort and impulse over the control steps k = 0 .. n-1, recomputed from a 1 kHz trace
    r = simulate(PaperSMC(), registry.cases.get("offset-line"), registry.disturbances.get("pulse"),
                 settings=SimSettings(duration=1.0, log_rate=1000.0))
    Tc = 0.001
    for axis in ("u", "r"):
        tau = r.trace[f"tau_{axis}"][:-1]  # the last sample is never held
        assert r.control_stats[f"tv_tau_{axis}"] == pytest.approx(np.sum(np.abs(np.diff(tau))), rel=1e-12)
        assert r.control_stats[f"peak_tau_{axis}"] == pytest.approx(np.max(np.abs(tau)), rel=1e-12)
        assert r.control_stats[f"effort_{axis}"] == pytest.approx(np.sum(tau * tau * Tc), rel=1e-12)
        assert r.control_stats[f"impulse_{axis}"] == pytest.approx(np.sum(np.abs(tau) * Tc), rel=1e-12)


class _RaisesLater(Controller):
    """compute() only (no kernel): raises once t >= 0.5 s."""

    name = "raises-later"

    def compute(self, t, x, ref, z):
        if t >= 0.5:
            raise FloatingPointError("boom")
        B = x.shape[1]
        return ControlOutput(tau=np.zeros((2, B)), z_dot=np.zeros((0, B)))


def test_statuses_and_messages():
    line, circle = registry.cases.get("line"), registry.cases.get("circle")
    none = registry.disturbances.get("none")
    # diverged: the bound, checked on the sampled state at t = 0
    far = simulate(PaperSMC(), line, none, settings=SimSettings(duration=1.0, error_bound=0.5),
                   initial_state=[3.0, 0, 0, 0, 0, 0])
    assert (far.status, far.t_end) == ("diverged", 0.0)
    assert far.message == "position error 3 m > bound 0.5 m at t = 0.000 s"
    assert len(far.trace["t"]) == 1
    # error: a controller that raises; compute-only laws run on the hybrid loop (and on the numpy one)
    for engine in ("auto", "numpy"):
        err = simulate(_RaisesLater(), line, none, settings=SimSettings(duration=1.0), engine=engine)
        assert (err.status, err.t_end, err.engine) == ("error", 0.5, "hybrid" if engine == "auto" else "numpy")
        assert err.message == "FloatingPointError: boom at t = 0.500 s"
        assert err.trace["t"][-1] == pytest.approx(0.49)
    # singular: |b| below b_min (a huge b_min makes the paper's law singular at once on the circle)
    sing = simulate(PaperSMC(b_min=1e3), circle, none, settings=SimSettings(duration=1.0))
    assert (sing.status, sing.t_end) == ("singular", 0.0)
    assert sing.message.startswith("smc: |b| = ") and "< b_min = 1000 at t = 0.000 s" in sing.message
    assert len(sing.trace["t"]) == 1 and np.isnan(sing.trace["tau_r"][0])


def test_engine_choice(monkeypatch):
    line, none = registry.cases.get("line"), registry.disturbances.get("none")
    settings = SimSettings(duration=0.5)
    assert simulate(PaperSMC(), line, none, settings=settings).engine == "numba"
    assert simulate(_RaisesLater(), line, none, settings=settings).engine == "hybrid"  # compute() only
    monkeypatch.setenv("AUV_BENCH_ENGINE", "numpy")
    assert simulate(PaperSMC(), line, none, settings=settings).engine == "numpy"
    assert simulate(PaperSMC(), line, none, settings=settings, engine="numba").engine == "numba"
    monkeypatch.setenv("AUV_BENCH_ENGINE", "numba")
    assert simulate(_RaisesLater(), line, none, settings=settings).engine == "hybrid"  # a preference
    monkeypatch.setenv("AUV_BENCH_ENGINE", "gpu")
    with pytest.raises(ValueError, match="AUV_BENCH_ENGINE: found 'gpu', expected one of: auto, numpy, numba, hybrid"):
        simulate(PaperSMC(), line, none, settings=settings)


def test_input_errors():
    line, none = registry.cases.get("line"), registry.disturbances.get("none")
    with pytest.raises(ValueError, match="expected 2 \\(one per case\\)"):
        simulate_batch(PaperSMC(), [line, line], [none])
    with pytest.raises(ValueError, match="duration: found 1.0005, expected a multiple of control_period"):
        simulate(PaperSMC(), line, none, settings=SimSettings(duration=1.0005))
    with pytest.raises(ValueError, match="engine: found 'gpu', expected one of: auto, numpy, numba"):
        simulate(PaperSMC(), line, none, engine="gpu")
    with pytest.raises(ValueError, match="controller 'raises-later' defines no kernel"):
        simulate(_RaisesLater(), line, none, engine="numba")


_PARALLEL_PROBE = """
import json, sys
import numpy as np
from bench import registry
from bench.controllers.smc import PaperSMC
from bench.scenarios import SimSettings
from bench.sim import compiled
from bench.sim.harness import simulate_batch

cells = [(c, d) for c in ("line", "offset-line", "circle") for d in ("none", "constant", "sinusoidal", "pulse")]
cases = [registry.cases.get(c) for c, _ in cells]
dists = [registry.disturbances.get(d) for _, d in cells]
runs = {n: simulate_batch(PaperSMC(), cases, dists, settings=SimSettings(), threads=n) for n in (2, 1)}
same = all(a.status == b.status and a.t_end == b.t_end and list(a.trace) == list(b.trace)
           and all(np.array_equal(a.trace[k], b.trace[k]) for k in a.trace) for a, b in zip(runs[2], runs[1]))
used = [bool(loops[kind].signatures) for loops in compiled._LOOPS.values() for kind in ("parallel", "serial")]
print(json.dumps({"same": same, "used": used, "rows": [len(r.trace["t"]) for r in runs[2]],
                  "status": sorted({r.status for r in runs[2]})}))
"""


def test_the_parallel_loop_equals_the_serial_loop():
    """A batch on two numba threads (the parallel dispatcher, ``prange`` over the elements) gives the serial loop's
    results bit for bit: every trace column of the paper's 12 cells (the batch ``bench run --all`` runs for ``smc``).

    In a process of its own with ``NUMBA_NUM_THREADS=2``: the test processes run one numba thread (tests/conftest.py),
    so elsewhere the suite runs the serial dispatcher only."""
    import json
    import os
    import subprocess
    import sys

    env = dict(os.environ, NUMBA_NUM_THREADS="2")
    out = subprocess.run([sys.executable, "-c", _PARALLEL_PROBE], capture_output=True, text=True, env=env,
                         check=True, timeout=600).stdout
    got = json.loads(out.strip().splitlines()[-1])
    assert got["used"] == [True, True]  # one loop, both of its dispatchers called
    assert got["status"] == ["ok"] and got["rows"] == [3001] * 12  # 30 s logged at 100 Hz: every cell to its end
    assert got["same"]
