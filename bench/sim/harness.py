"""The harness: how runs are set up, advanced and reported.

A batch of ``B`` runs advances in lockstep semantics: one controller and one
plant (:mod:`bench.plants.base`, default the paper's ``remus-3dof``); per element a
case (reference and initial state), a disturbance, a parameter set of the plant
and optionally an earth-frame current. The law is told what it runs on
(:meth:`bench.control.Controller.prepare`, a :class:`bench.control.RunContext`)
before it designs on the references; a law that declares its own
``sample_period`` is sampled every ``sample_period / T_c`` control periods and
held in between (:func:`sample_hold`). Each control period ``T_c`` the controller is sampled on the
measured state, its command is held (zero-order hold) over ``T_c / dt`` fixed
RK4 steps of the plant through the actuator model, and the controller's
integrators advance by ``T_c z_dot`` (forward Euler on the control grid). The
trace is logged every ``1/log_rate`` s into preallocated arrays.

Realistic operation (``SimSettings.actuators``, ``SimSettings.noise``)
----------------------------------------------------------------------
* **Measurement noise** (:mod:`bench.sim.noise`): the controller, and only the
  controller, sees ``x + N[i, k]`` at control step ``k``; ``N`` is drawn before
  the loop, keyed by (seed, case, disturbance), never by the controller (common
  random numbers). The reference, the end-of-run rules, the logged state and
  every metric use the true state; the controller's logged signals are what it
  computed from the measurement.
* **Actuators** (:mod:`bench.sim.actuators`): the command ``c`` (held over the
  control period) drives the actuator, advanced once per plant step ``dt``
  (exact rate-limited lag); the value it reaches at the end of a plant step is
  the control applied over that step, so with ideal actuators the plant gets
  ``c`` from ``t_k`` on, exactly as a plain zero-order hold. The applied
  control starts at zero at ``t = 0``. The trace logs ``tau_u, tau_r`` =
  applied over the plant step that starts at the row's time, and ``tau_u_cmd,
  tau_r_cmd`` = the command, held over the control period. The end-of-run rules
  and the control-grid statistics read the command.

* **What the law is given** (its :class:`bench.control.Information`, declared
  on its class): a law that declares ``velocity = "water"`` measures, in the
  slots of ``u, v``, the velocity through the water ``(u, v) - R(psi)^T (c_x,
  c_y)`` at the sample (true heading, the plant's current), with the water
  track's noise (``[noise]`` ``std_u_water``, ``std_v_water``; the DVL water
  track); every other law the velocity over ground, as always. The plant's
  allocation divides by the surge the law measures (through the water for a
  "water" law), or by the law's ``u_water`` signal when it publishes one (its
  own estimate, m/s; :func:`bench.sim.engine.allocation_surge`). A law that
  declares ``current = "known"`` finds the batch's current in
  ``RunContext.current`` (a :class:`bench.control.KnownCurrent`: the
  earth-frame current of each element at the control samples, exactly as the
  plant meets it); every other law gets ``None``.

* **Navigation** (:mod:`bench.sim.navigation`, a ``[noise.navigation]`` table,
  issue 21): the law's position is a filter's estimate (dead reckoning on the
  DVL and AHRS, delayed acoustic fixes with outliers), its heading and yaw rate
  carry per-run biases; traces add ``x_nav, y_nav, psi_nav, nav_error``
  (:func:`trace_columns`). Drawn before the loop, keyed like the noise.
* **Water** (:func:`bench.sim.currents.current_batch`): a disturbance's
  ``[current]`` and ``[waves]`` tables, evaluated at the control samples on the
  batch's reference paths (``R``).

Actuators and noise are declared in :data:`FEATURES`. With ideal actuators and no noise (the
defaults, the paper's suite) neither is computed: no noise array, no actuator
step, the same floating-point operations and traces as a plain ZOH loop.

Time advances in exactly one module, :mod:`bench.sim.engine`, which holds the two
implementations of that loop: the numpy loop (any controller; the reference
and fallback) and the numba-compiled loop (controllers with an elementwise
``kernel``; ~1000x faster for one run). ``engine="auto"`` (default, or
``$AUV_BENCH_ENGINE``) picks the compiled loop when the controller has a
kernel, else numpy; both give the same results to rounding.

A run ends early, as a *result* and never an exception, when

* ``diverged``: a state is not finite, or the position error exceeds
  ``SimSettings.error_bound`` (default 100 m);
* ``singular``: the law reports itself undefined (for the SMC laws
  ``|b| < b_min``, default 1e-5);
* ``error``: the controller raised; the message carries the exception;
* ``reversed``, ``stalled``: on a plant that declares a flight envelope
  (:attr:`bench.plants.base.Plant.envelope`, issue 21), the surge through the water
  turned negative, or stayed below the envelope's minimum for longer than it
  allows (docs/ocean.md).

The row at the stopping time is logged, then the run is frozen.

Control-grid statistics (``RunResult.control_stats``), of the command ``tau[k]``
over the control steps that advanced the run, ``k = 0 .. K - 1``: ``tv_tau_* =
sum |tau[k] - tau[k-1]|``, ``peak_tau_* = max |tau[k]|``, ``effort_* = sum
tau[k]^2 T_c``, ``impulse_* = sum |tau[k]| T_c``, ``sat_n_* = #{k : |tau[k]| >
tau_*_max}`` and ``control_steps = K``.
"""

from __future__ import annotations

import os
import time
import warnings
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from bench.control import Controller, Information, KnownCurrent, RunContext
from bench.errors import InputError
from bench.scenarios.disturbances import Disturbance
from bench.scenarios.references import Case, reference_columns
from bench.scenarios.settings import SimSettings
from bench.sim import engine as _engine
from bench.sim.engine import BatchInput, rk4_step
from bench.sim.currents import current_batch
from bench.sim.navigation import NAV_COLUMNS, NAV_UNITS, navigation_batch
from bench.sim.noise import draw_noise_batch
from bench.plants.base import Plant
from bench.plants.remus import REMUS_3DOF

__all__ = ["ENGINES", "FEATURES", "RunResult", "TRACE_COLUMNS", "TRACE_UNITS", "information_of", "resolve_engine",
           "rk4_step", "sample_hold", "simulate", "simulate_batch", "trace_columns", "trace_units"]

#: Columns every trace has (SI units), before the controller's own signals: ``tau_u, tau_r``
#: applied to the plant, ``tau_u_cmd, tau_r_cmd`` commanded (equal with ideal actuators).
TRACE_COLUMNS = _engine.BASE_COLUMNS
TRACE_UNITS = {
    "t": "s", "x": "m", "y": "m", "psi": "rad", "u": "m/s", "v": "m/s", "r": "rad/s",
    "tau_u": "N", "tau_r": "N m", "tau_u_cmd": "N", "tau_r_cmd": "N m",
    "x_d": "m", "y_d": "m", "d_1": "m/s^2", "d_2": "rad/s^2",
}
#: The realistic-operation settings this harness applies (``bench run`` warns about others).
FEATURES = frozenset({"actuators", "noise", "currents", "plants", "sample_period"})


def trace_columns(plant: Plant, controller: Controller, navigation: bool = False) -> tuple[str, ...]:
    """A run's trace columns: :data:`TRACE_COLUMNS`, the plant's extra ones, the navigation's
    (:data:`bench.sim.navigation.NAV_COLUMNS`, with ``navigation``), the law's signals."""
    nav = NAV_COLUMNS if navigation else ()
    return TRACE_COLUMNS + tuple(plant.extra_columns) + nav + tuple(controller.signal_names)


def trace_units(plant: Plant | None = None, navigation: bool = False) -> dict[str, str]:
    """Units of the base columns, of ``plant``'s extra ones and the navigation's (the law's signals carry their own)."""
    return (dict(TRACE_UNITS) | (dict(plant.extra_units) if plant is not None else {})
            | (dict(NAV_UNITS) if navigation else {}))


def information_of(controller: Controller) -> Information:
    """The law's declared :class:`bench.control.Information` (a one-line :class:`InputError` when it is not one)."""
    info = getattr(controller, "information", None)
    if not isinstance(info, Information):
        raise InputError(f"controller '{controller.name}': information {info!r} is not a bench.control.Information")
    return info


def sample_hold(controller: Controller, control_period: float) -> int:
    """Control periods per sample of ``controller`` (its ``sample_period / control_period``, 1 without one).

    A declared period that is not a positive whole multiple of the control
    period is bad input: a one-line :class:`bench.errors.InputError`.
    """
    period = getattr(controller, "sample_period", None)
    if period is None:
        return 1
    ok = isinstance(period, (int, float)) and not isinstance(period, bool) and period > 0
    n = round(period / control_period) if ok else 0
    if not ok or n < 1 or abs(n * control_period - period) > 1e-9 * max(1.0, period):
        raise InputError(f"controller '{controller.name}': sample_period {period!r} s is not a whole multiple of the "
                         f"control period {control_period!r} s")
    return n
STATUSES = ("ok", "diverged", "singular", "error", "stalled", "reversed")
ENGINES = ("auto", "numpy", "numba", "hybrid")


@dataclass
class RunResult:
    """One run: its status, its trace and what produced it."""

    controller: str
    case: str
    disturbance: str
    status: str  #: ok | diverged | singular | error | stalled | reversed
    message: str
    t_end: float  #: time the run stopped (s)
    trace: dict[str, np.ndarray]  #: column -> (n,) samples up to t_end; empty with ``keep_trace=False``
    control_stats: dict[str, float]  #: statistics on the control grid (see metrics)
    config: dict[str, Any] = field(default_factory=dict)
    wall_time: float = 0.0  #: seconds spent simulating the batch this run was in
    metrics: dict[str, float] | None = None  #: online run_metrics columns, with ``metrics=True``
    final: dict[str, float] = field(default_factory=dict)  #: the row of the last control step evaluated
    engine: str = ""  #: the loop that ran it: numpy | numba
    units: dict[str, str] = field(default_factory=dict)  #: units of the base and the plant's columns (SI)


def _column(values) -> np.ndarray:
    """``(n, B)`` coefficient array from per-element vectors."""
    return np.ascontiguousarray(np.stack([np.asarray(v, dtype=float) for v in values], axis=1))


def resolve_engine(controller: Controller, engine: str | None = "auto") -> str:
    """``numpy``, ``numba`` or ``hybrid`` for ``controller``.

    ``auto`` takes ``numba`` (the law compiled into the loop) when the
    controller has a kernel, else ``hybrid`` (the law's ``compute()`` in
    Python at its samples, the plant and the rest compiled), unless
    ``$AUV_BENCH_ENGINE=numpy`` (a preference: ``numba`` there still runs a
    compute-only controller on ``hybrid``); an explicit ``numba`` requires a
    kernel; ``hybrid`` runs any law through its ``compute()``.
    """
    engine = engine or "auto"
    if engine not in ENGINES:
        raise ValueError(f"engine: found {engine!r}, expected one of: {', '.join(ENGINES)}")
    has_kernel = getattr(type(controller), "kernel", None) is not None
    if engine == "auto":
        preference = os.environ.get("AUV_BENCH_ENGINE", "auto") or "auto"
        if preference not in ENGINES:
            raise ValueError(f"$AUV_BENCH_ENGINE: found {preference!r}, expected one of: {', '.join(ENGINES)}")
        if preference == "numpy" or not _engine.numba_available():
            return "numpy"
        return "numba" if has_kernel else "hybrid"
    if engine == "numba" and not has_kernel:
        raise ValueError(f"engine 'numba': controller '{controller.name}' defines no kernel (compute() only)")
    return engine


def _run(controller: Controller, inp: BatchInput, engine: str, threads: int | None, strict: bool):
    if engine == "numpy":
        return _engine.run_numpy(controller, inp)
    from numba.core.errors import NumbaError

    try:
        if engine == "hybrid":
            return _engine.run_hybrid(controller, inp, threads)
        return _engine.run_numba(controller, inp, threads)
    except NumbaError as exc:  # the kernel (or a plant's kernel) does not compile
        if strict:
            raise
        warnings.warn(f"{controller.name}: kernel does not compile with numba ({type(exc).__name__}: "
                      f"{str(exc).splitlines()[0]}); running on the numpy engine", RuntimeWarning, stacklevel=3)
    except _engine.KernelRuntimeError as exc:  # the compiled law raised: the numpy loop records it as a result
        warnings.warn(f"{controller.name}: compiled loop raised {type(exc).__name__}: {exc}; "
                      "re-running the batch on the numpy engine", RuntimeWarning, stacklevel=3)
    return _engine.run_numpy(controller, inp)


def simulate_batch(
    controller: Controller,
    cases: Sequence[Case],
    disturbances: Sequence[Disturbance],
    params: Sequence[Any] | Any = None,
    settings: SimSettings = SimSettings(),
    initial_states: np.ndarray | None = None,
    *,
    plant: Plant | None = None,
    currents: np.ndarray | None = None,
    engine: str = "auto",
    threads: int | None = None,
    keep_trace: bool = True,
    metrics: bool = False,
    band: float = 0.05,
    ss_window: float = 10.0,
    noise_replicates: Sequence[int | None] | None = None,
) -> list[RunResult]:
    """Simulate ``B = len(cases)`` runs and return one result each.

    Parameters
    ----------
    controller : Controller
        The law; :meth:`~bench.control.Controller.design` is called with the
        batch's reference coefficients, then :meth:`~bench.control.Controller.reset`.
    cases, disturbances : sequences of length B
        Per element.
    params : parameters of ``plant``, or a sequence of B of them
        The plant each element runs on (the controller keeps its own nominal
        model); default the plant's default parameter set.
    settings : SimSettings
        Steps, log rate, duration (the settings', else the first case's: all
        elements share one duration), error bound, actuators, measurement
        noise and its seed (see the module docstring).
    initial_states : array_like (6, B), optional
        Overrides the cases' initial states.
    plant : plants.base.Plant, optional
        The plant's kernels (default ``remus-3dof``, the paper's).
    currents : array_like (B, n_ctrl + 2, 2), optional
        The earth-frame current (m/s) at the control samples ``t_k = k T_c``,
        ``k = 0 .. n_ctrl + 1``, linear in between (:mod:`bench.plants.base`); default:
        the disturbances' ``[current]`` tables, drawn by
        :func:`bench.sim.currents.current_batch` (keyed by seed, case,
        disturbance and ``noise_replicates``), none when they have none.
    engine : {"auto", "numpy", "numba"}
        The loop (see the module docstring and :func:`resolve_engine`).
    threads : int, optional
        Threads of the compiled loop (default: numba's, all cores); 1 runs the
        batch on the calling thread.
    keep_trace : bool
        Keep the logged trace (``False``: ``RunResult.trace`` is empty and
        memory does not grow with the duration).
    metrics, band, ss_window
        With ``metrics=True`` each result's ``metrics`` holds the columns of
        :func:`bench.analysis.metrics.run_metrics` (``band`` m, ``ss_window`` s),
        accumulated online on the logged samples.
    noise_replicates : sequence of B ints or None, optional
        A replicate index per element, added to the noise key (seed, case,
        disturbance) so repeated draws of one cell meet different noise
        (:func:`bench.sim.noise.noise_seed_sequence`); default none.
    """
    B = len(cases)
    if len(disturbances) != B:
        raise ValueError(f"disturbances: found {len(disturbances)} elements, expected {B} (one per case)")
    plant = REMUS_3DOF if plant is None else plant
    if params is None:
        params = plant.params()
    plist = list(params) if isinstance(params, (list, tuple)) else [params] * B
    if len(plist) != B:
        raise ValueError(f"params: found {len(plist)} elements, expected {B}")
    if B == 0:
        return []
    duration = settings.duration if settings.duration is not None else cases[0].duration
    Tc, dt, m = settings.control_period, settings.dt, settings.substeps
    n_ctrl = int(round(duration / Tc))
    if abs(n_ctrl * Tc - duration) > 1e-9 * max(duration, 1.0):
        raise ValueError(f"duration: found {duration!r}, expected a multiple of control_period = {Tc!r} s")
    which = resolve_engine(controller, engine)
    hold = sample_hold(controller, Tc)

    R = reference_columns([c.coefficients() for c in cases])  # padded to the batch's longest reference
    D = _column([d.coefficients() for d in disturbances])
    P = _column([p.coefficients() for p in plist])
    if initial_states is None:
        x0 = _column([c.initial_state for c in cases])
    else:
        x0 = np.array(initial_states, dtype=float).reshape(6, B)
    info = information_of(controller)
    if noise_replicates is not None and len(noise_replicates) != B:
        raise ValueError(f"noise_replicates: found {len(noise_replicates)} elements, expected {B}")
    C = None
    if currents is None:  # the disturbances' [current] tables, drawn seeded (bench.sim.currents); None without
        C = current_batch(disturbances, [c.id for c in cases], n_ctrl, Tc, settings.seed, noise_replicates, R)
    else:
        C = np.ascontiguousarray(np.asarray(currents, dtype=float))
        if C.shape != (B, n_ctrl + 2, 2):
            raise ValueError(f"currents: found shape {C.shape}, expected {(B, n_ctrl + 2, 2)}")
    # the information contract: the current only to a law that declares it known (a copy: the law cannot
    # change the plant's water), zeros in still water
    known = None
    if info.current == "known":
        known = KnownCurrent(np.zeros((B, n_ctrl + 2, 2)) if C is None else C.copy(), Tc)
    controller.prepare(RunContext(plant, tuple(plist), settings, Tc, hold * Tc, known))
    controller.design(R)
    z0 = np.asarray(controller.reset(B), dtype=float).reshape(len(controller.state_names), B)
    sig_names = tuple(controller.signal_names)
    # realistic operation: nothing is computed for ideal actuators and perfect measurement
    AC = None if settings.actuators.is_ideal else \
        np.ascontiguousarray(np.repeat(settings.actuators.coefficients()[:, None], B, axis=1))
    N = None if not np.any(settings.noise.stds(info.velocity)) else draw_noise_batch(
        settings.noise, n_ctrl + 1, settings.seed, [c.id for c in cases], [d.id for d in disturbances],
        noise_replicates, info.velocity)
    nav = navigation_batch(settings.noise.navigation, n_ctrl + 1, Tc, settings.seed, [c.id for c in cases],
                           [d.id for d in disturbances], noise_replicates)
    inp = BatchInput(R=R, D=D, P=P, X0=x0, Z0=z0, n_ctrl=n_ctrl, Tc=Tc, dt=dt, m=m, nav=nav,
                     log_every=settings.log_every, error_bound=settings.error_bound, duration=duration,
                     n_signals=len(sig_names), keep_trace=keep_trace,
                     metrics=(float(band), float(ss_window)) if metrics else None, AC=AC, N=N, C=C, hold=hold,
                     plant=plant, water=info.velocity == "water")

    t0 = time.perf_counter()
    out = _run(controller, inp, which, threads, strict=engine == "numba")
    wall = time.perf_counter() - t0

    columns = trace_columns(plant, controller, nav is not None)
    units = trace_units(plant, nav is not None)
    sig0 = len(columns) - len(sig_names)
    last_signals = {s: out.last[:, sig0 + j] for j, s in enumerate(sig_names)}
    base = {"settings": settings.as_dict() | {"duration": duration}, "controller": controller.config()}
    if not plant.direct or plant is not REMUS_3DOF:  # the paper's plant: the configuration of before plug-in plants
        base["plant_model"] = plant.describe()
    if hold > 1:
        base["sample_period"] = hold * Tc
    results = []
    for i in range(B):
        code, t_i = int(out.code[i]), float(out.t_end[i])
        status = _engine.CODES[code]
        if code == _engine.CODE_SINGULAR:
            message = controller.singular_message(t_i, last_signals, i)
        elif code == _engine.CODE_NONFINITE:
            message = f"non-finite state or control at t = {t_i:.3f} s"
        elif code == _engine.CODE_BOUND:
            message = f"position error {out.err_stop[i]:.3g} m > bound {settings.error_bound:g} m at t = {t_i:.3f} s"
        elif code == _engine.CODE_ERROR:
            message = out.error_message[i]
        elif code == _engine.CODE_REVERSED:
            message = f"surge through the water reversed (below 0 m/s) at t = {t_i:.3f} s: outside {plant.name}'s envelope"
        elif code == _engine.CODE_STALLED:
            u_min, t_stall = plant.envelope
            message = (f"surge through the water below {u_min:g} m/s for more than {t_stall:g} s at t = {t_i:.3f} s: "
                       f"outside {plant.name}'s envelope")
        else:
            message = ""
        n = int(out.n_rows[i])
        # views into the batch's block (B, columns, rows): no copy of the traces
        cols = {} if out.trace is None else {name: out.trace[i, j, :n] for j, name in enumerate(columns)}
        stats = {name: float(out.stats[i, j]) for j, name in enumerate(_engine.STATS_FIELDS)}
        if out.compute_time is not None and np.all(np.isfinite(out.compute_time[i])):
            # the law's wall time per evaluated sample (s): measured by the numpy loop only
            stats["compute_time_median"], stats["compute_time_max"] = (float(v) for v in out.compute_time[i])
        config = base | {
            "case": cases[i].as_dict(),
            "disturbance": disturbances[i].as_dict(),
            "plant": plist[i].as_dict(),
            "initial_state": x0[:, i].tolist(),
        }
        if N is not None and noise_replicates is not None:
            config["noise_replicate"] = noise_replicates[i]
        online = None if out.acc is None else _engine.online_metrics(out.acc[i], status, duration, stats)
        final = {name: float(out.last[i, j]) for j, name in enumerate(columns)}
        results.append(RunResult(controller.name, cases[i].id, disturbances[i].id, status, message, t_i, cols,
                                 stats, config, wall, online, final, out.engine, units))
    return results


def simulate(controller: Controller, case: Case, disturbance: Disturbance, params: Any = None,
             settings: SimSettings = SimSettings(), initial_state=None, **options: Any) -> RunResult:
    """One run: :func:`simulate_batch` with ``B = 1`` (same keyword options)."""
    x0 = None if initial_state is None else np.asarray(initial_state, float).reshape(6, 1)
    return simulate_batch(controller, [case], [disturbance], params, settings, x0, **options)[0]


def simulate_part(cls, overrides, model, cases, disturbances, params, settings, plant_name=None):
    """:func:`simulate_batch` of a law built in this process (a worker's share of a batch).

    ``cls(model=model, **overrides)`` (``cls(**overrides)`` when ``model`` is
    None) on the plant registered as ``plant_name`` (default remus-3dof):
    everything arrives by value or by name, so a spawned process can run it
    (:func:`bench.studies.matrix.run_plan`); it imports no more than the
    simulation needs.
    """
    from bench import registry

    ctrl = cls(model=model, **overrides) if model is not None else cls(**overrides)
    plant = registry.plants.get(plant_name) if plant_name is not None else None
    return simulate_batch(ctrl, cases, disturbances, params, settings, plant=plant)
