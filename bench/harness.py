"""The harness: the only place where time advances.

A batch of ``B`` runs advances in lockstep: one controller; per element a case
(reference and initial state), a disturbance and a plant parameter set. Each
control period ``T_c`` the controller is sampled on the state, its output is
held (zero-order hold) over ``T_c / dt`` fixed RK4 steps of the plant, and the
controller's integrators advance by ``T_c z_dot`` (forward Euler on the control
grid). The trace is logged every ``1/log_rate`` s into preallocated arrays.

A run ends early, as a *result* and never an exception, when

* ``diverged``: a state is not finite, or the position error exceeds
  ``SimSettings.error_bound`` (default 100 m);
* ``singular``: the law reports itself undefined (for the SMC laws
  ``|b| < b_min``, default 1e-5);
* ``error``: the controller raised; the message carries the exception.

The row at the stopping time is logged, then the run is frozen.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from bench.control import Controller
from bench.scenarios import Case, Disturbance, SimSettings, disturbance_kernel, reference_kernel
from plants.remus import PAPER, STATE_NAMES, RemusParams, remus_rhs

__all__ = ["RunResult", "TRACE_COLUMNS", "rk4_step", "simulate", "simulate_batch"]

#: Columns every trace has (SI units), before the controller's own signals.
TRACE_COLUMNS = ("t", *STATE_NAMES, "tau_u", "tau_r", "x_d", "y_d", "d_1", "d_2")
TRACE_UNITS = {
    "t": "s", "x": "m", "y": "m", "psi": "rad", "u": "m/s", "v": "m/s", "r": "rad/s",
    "tau_u": "N", "tau_r": "N m", "x_d": "m", "y_d": "m", "d_1": "m/s^2", "d_2": "rad/s^2",
}
STATUSES = ("ok", "diverged", "singular", "error")


@dataclass
class RunResult:
    """One run: its status, its trace and what produced it."""

    controller: str
    case: str
    disturbance: str
    status: str  #: ok | diverged | singular | error
    message: str
    t_end: float  #: time the run stopped (s)
    trace: dict[str, np.ndarray]  #: column -> (n,) samples up to t_end
    control_stats: dict[str, float]  #: statistics on the control grid (see metrics)
    config: dict[str, Any] = field(default_factory=dict)
    wall_time: float = 0.0  #: seconds spent simulating the batch this run was in


def rk4_step(x, t, dt, tau, P, D):
    """One classical RK4 step of eqs (1), (2), (36) for a batch; ``tau`` held.

    ``x`` (6, B), ``tau`` (2, B), ``P`` plant coefficients (9, B), ``D``
    disturbance coefficients (16, B). Returns a new array.
    """

    def f(tt, xx):
        d_1, d_2 = disturbance_kernel(tt, D)
        return np.array(remus_rhs(xx[2], xx[3], xx[4], xx[5], tau[0], tau[1], d_1, d_2, *P))

    k1 = f(t, x)
    k2 = f(t + 0.5 * dt, x + (0.5 * dt) * k1)
    k3 = f(t + 0.5 * dt, x + (0.5 * dt) * k2)
    k4 = f(t + dt, x + dt * k3)
    return x + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def _column(values, batch: int) -> np.ndarray:
    """``(n, B)`` coefficient array from per-element vectors."""
    return np.ascontiguousarray(np.stack([np.asarray(v, dtype=float) for v in values], axis=1))


def simulate_batch(
    controller: Controller,
    cases: Sequence[Case],
    disturbances: Sequence[Disturbance],
    params: Sequence[RemusParams] | RemusParams = PAPER,
    settings: SimSettings = SimSettings(),
    initial_states: np.ndarray | None = None,
) -> list[RunResult]:
    """Simulate ``B = len(cases)`` runs in lockstep and return one result each.

    ``disturbances`` and ``params`` are per element (or ``params`` one set for
    all). ``initial_states`` (6, B) overrides the cases' initial states. All
    elements share one duration (the settings', else the first case's).
    """
    B = len(cases)
    if len(disturbances) != B:
        raise ValueError(f"disturbances: found {len(disturbances)} elements, expected {B} (one per case)")
    plist = [params] * B if isinstance(params, RemusParams) else list(params)
    if len(plist) != B:
        raise ValueError(f"params: found {len(plist)} elements, expected {B}")
    duration = settings.duration if settings.duration is not None else cases[0].duration
    Tc, dt, m = settings.control_period, settings.dt, settings.substeps
    n_ctrl = int(round(duration / Tc))
    if abs(n_ctrl * Tc - duration) > 1e-9 * max(duration, 1.0):
        raise ValueError(f"duration: found {duration!r}, expected a multiple of control_period = {Tc!r} s")
    log_every = settings.log_every
    n_log = n_ctrl // log_every + 1

    R = _column([c.coefficients() for c in cases], B)
    D = _column([d.coefficients() for d in disturbances], B)
    P = _column([p.coefficients() for p in plist], B)
    x = _column([c.initial_state for c in cases], B) if initial_states is None else np.array(initial_states, float)
    x0 = x.copy()
    controller.design(R)
    z = controller.reset(B)

    sig_names = tuple(controller.signal_names)
    columns = TRACE_COLUMNS + sig_names
    trace = np.full((len(columns), n_log, B), np.nan)
    n_rows = np.zeros(B, dtype=int)  # logged rows per element
    status = np.array(["ok"] * B, dtype=object)
    message = [""] * B
    t_end = np.full(B, duration)
    active = np.ones(B, dtype=bool)
    # control-grid statistics
    tv = np.zeros((2, B))
    peak = np.zeros((2, B))
    sq = np.zeros((2, B))
    absint = np.zeros((2, B))
    tau_prev = None

    t0 = time.perf_counter()
    for k in range(n_ctrl + 1):
        t = k * Tc
        ref = np.array(reference_kernel(t, *R))
        try:
            out = controller.compute(t, x, ref, z)
        except Exception as exc:  # a law that raises is a result, not a crash
            for i in np.flatnonzero(active):
                status[i], message[i], t_end[i] = "error", f"{type(exc).__name__}: {exc} at t = {t:.3f} s", t
            active[:] = False
            break
        tau = out.tau
        # end-of-run conditions, checked on the sampled state
        err = np.hypot(x[0] - ref[0], x[1] - ref[1])
        singular = out.singular if out.singular is not None else np.zeros(B, dtype=bool)
        finite = np.all(np.isfinite(x), axis=0) & (np.all(np.isfinite(tau), axis=0) | singular)
        stop = np.zeros(B, dtype=bool)
        if np.any(singular & active):
            for i in np.flatnonzero(singular & active):
                status[i], message[i], t_end[i] = "singular", controller.singular_message(t, out.signals, i), t
            stop |= singular & active
        bad = active & ~stop & (~finite | ~(err <= settings.error_bound))
        for i in np.flatnonzero(bad):
            status[i] = "diverged"
            if not np.all(np.isfinite(x[:, i])) or not np.all(np.isfinite(tau[:, i])):
                message[i] = f"non-finite state or control at t = {t:.3f} s"
            else:
                message[i] = f"position error {err[i]:.3g} m > bound {settings.error_bound:g} m at t = {t:.3f} s"
            t_end[i] = t
        stop |= bad
        log_now = active & ((k % log_every == 0) | stop)
        if np.any(log_now):
            d_1, d_2 = disturbance_kernel(t, D)
            row = (
                np.full(B, t), *x, *tau, ref[0], ref[1],
                np.broadcast_to(d_1, (B,)), np.broadcast_to(d_2, (B,)),
                *(np.broadcast_to(out.signals[s], (B,)) for s in sig_names),
            )
            idx = np.flatnonzero(log_now)
            rows = n_rows[idx]
            for j, col in enumerate(row):
                trace[j, rows, idx] = col[idx]
            n_rows[idx] += 1
        active &= ~stop
        if k == n_ctrl or not np.any(active):
            break
        # control-grid statistics over [t, t + Tc) for the runs still going
        a = active
        tau_a = np.where(a, tau, 0.0)
        if tau_prev is not None:
            tv += np.where(a, np.abs(tau_a - tau_prev), 0.0)
        tau_prev = tau_a
        peak = np.maximum(peak, np.abs(tau_a))
        sq += tau_a * tau_a * Tc
        absint += np.abs(tau_a) * Tc
        # advance: zero-order hold over m RK4 steps, integrators on the control grid
        xn = x
        for j in range(m):
            xn = rk4_step(xn, t + j * dt, dt, tau_a, P, D)
        x = np.where(a, xn, x)
        z = np.where(a, z + Tc * out.z_dot, z)
    wall = time.perf_counter() - t0

    base = {"settings": settings.as_dict() | {"duration": duration}, "controller": controller.config()}
    results = []
    for i in range(B):
        n = n_rows[i]
        cols = {name: trace[j, :n, i].copy() for j, name in enumerate(columns)}
        stats = {
            "tv_tau_u": tv[0, i], "tv_tau_r": tv[1, i],
            "peak_tau_u": peak[0, i], "peak_tau_r": peak[1, i],
            "effort_u": sq[0, i], "effort_r": sq[1, i],
            "impulse_u": absint[0, i], "impulse_r": absint[1, i],
        }
        config = base | {
            "case": cases[i].as_dict(),
            "disturbance": disturbances[i].as_dict(),
            "plant": plist[i].as_dict(),
            "initial_state": x0[:, i].tolist(),
        }
        results.append(RunResult(controller.name, cases[i].id, disturbances[i].id, str(status[i]), message[i],
                                 float(t_end[i]), cols, {k: float(v) for k, v in stats.items()}, config, wall))
    return results


def simulate(controller: Controller, case: Case, disturbance: Disturbance, params: RemusParams = PAPER,
             settings: SimSettings = SimSettings(), initial_state=None) -> RunResult:
    """One run: :func:`simulate_batch` with ``B = 1``."""
    x0 = None if initial_state is None else np.asarray(initial_state, float).reshape(6, 1)
    return simulate_batch(controller, [case], [disturbance], [params], settings, x0)[0]
