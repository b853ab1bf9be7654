"""The controller interface every law of the benchmark meets.

A controller is constructed with its gains and the *nominal* plant parameters
it was designed on. It holds no run state of its own that time advances: its
integrator states ``z`` (shape ``(n_states, B)``) are created by :meth:`reset`
and advanced by the harness, the only place where time advances, at the
control rate from the ``z_dot`` that :meth:`compute` returns (forward Euler on
the control grid). :meth:`compute` is pure: the same ``(t, x, ref, z)`` give
the same output.

Shapes: ``x`` is the measured state ``(6, B)``; ``ref`` the reference sample
``(8, B)``: ``(x_d, y_d, x_d', y_d', x_d'', y_d'', x_d''', y_d''')`` in m, m/s,
m/s^2, m/s^3.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields, is_dataclass, replace
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from bench.plants.remus import PAPER, RemusParams

__all__ = ["ControlOutput", "Controller", "INFORMATION_FIELDS", "Information", "KnownCurrent", "RunContext",
           "Tunable", "cache_dir", "check_controller", "check_tunable", "int_gain_fields", "kernel_arity",
           "tunable_gains", "validate_gains", "whole_number_gains"]


def cache_dir() -> Path:
    """The on-disk cache root (``$AUV_BENCH_CACHE``, else ``$XDG_CACHE_HOME/auv-bench``, else ``~/.cache/auv-bench``).

    Shared by the compiled stepping loops (:func:`bench.sim.engine.cache_dir`
    returns the same folder) and the laws' expensive deterministic designs
    (the LQR's trims and gains, the NMPC's generated code), each under its
    own sub-folder and keyed by everything it depends on. Here, in the base,
    so that a controller plugin can use it without importing the engine.
    """
    env = os.environ.get("AUV_BENCH_CACHE")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "auv-bench"


def validate_gains(gains: Any, positive: bool = False) -> None:
    """Reject a gain that is not a finite non-negative (``positive``: positive) number.

    For the ``__post_init__`` of a controller's frozen gains dataclass; the
    message names the gain, the value found and what was expected.
    """
    expected = "a finite positive number" if positive else "a finite non-negative number"
    for f in fields(gains):
        value = getattr(gains, f.name)
        ok = not isinstance(value, bool) and isinstance(value, (int, float)) and math.isfinite(value)
        if not ok or value < 0 or (positive and value == 0):
            raise ValueError(f"gain '{f.name}': found {value!r}, expected {expected}")


def int_gain_fields(G: type) -> tuple[str, ...]:
    """The fields of the gains dataclass ``G`` annotated ``int`` (a count: NMPC's ``horizon``), in field order.

    Annotations are read as :func:`typing.get_type_hints` resolves them; a module
    with ``from __future__ import annotations`` leaves them as text, so the text
    ``"int"`` counts too when they cannot be resolved. ``bool`` and ``int | None`` are not ``int``.
    """
    import typing

    try:
        hints = typing.get_type_hints(G)
    except Exception:  # noqa: BLE001 - an annotation that does not resolve: read the text
        hints = {}
    return tuple(f.name for f in fields(G) if hints.get(f.name, f.type) in (int, "int"))


def whole_number_gains(G: type, values: Mapping[str, Any]) -> dict[str, Any]:
    """``values`` (gain name -> value) for the gains dataclass ``G``, each whole float of an ``int`` field an int.

    A gains file's numbers arrive as floats (TOML's ``20`` and ``20.0`` alike,
    :func:`bench.scenarios.gains.load_gains`), so a count such as ``horizon = 20``
    reaches the law as 20 intervals, not 20.0. A float that is not whole (or not
    finite) for an ``int`` field raises ``ValueError``, one line naming the gain,
    the value and "a whole number"; other values are left to the law's own checks.
    """
    out = dict(values)
    for name in int_gain_fields(G):
        v = out.get(name)
        if isinstance(v, float):  # numpy's float64 too; bool and int are left as they are
            if not (math.isfinite(v) and v.is_integer()):
                raise ValueError(f"gain '{name}': found {v!r}, expected a whole number")
            out[name] = int(v)
    return out


@dataclass(frozen=True)
class Tunable:
    """The search range of one tunable gain (:attr:`Controller.tunable`; ``bench tune``, ``docs/tuning.md``).

    ``low <= g <= high`` in the gain's own unit; ``log``: searched on a log
    scale (a scale parameter: a gain, a weight, a bandwidth; needs
    ``low > 0``), else linearly (a gain that may be 0, an offset); ``integer``:
    whole numbers only. :func:`check_tunable` (run by :func:`check_controller`)
    checks a law's declarations.
    """

    low: float
    high: float
    log: bool = True
    integer: bool = False

    def as_dict(self) -> dict[str, Any]:
        return {"low": float(self.low), "high": float(self.high), "log": bool(self.log), "integer": bool(self.integer)}


def tunable_gains(cls: type) -> dict[str, Tunable]:
    """The gains ``bench tune`` searches for the law ``cls`` (a class or an instance), name -> :class:`Tunable`.

    The law's declared :attr:`Controller.tunable` when it has one; else derived
    from its gains dataclass: every real (not whole-number, not boolean) field
    whose default ``g0`` is positive, on ``[g0 / 10, 10 g0]``, log scale. A law
    without a gains dataclass has nothing to tune (an empty dict).
    """
    cls = cls if isinstance(cls, type) else type(cls)
    declared = getattr(cls, "tunable", None)
    if declared is not None:
        return dict(declared)
    G = getattr(cls, "Gains", None)
    if G is None or not is_dataclass(G):
        return {}
    out = {}
    for f in fields(G):
        g0 = getattr(G(), f.name)
        if type(g0) is float and math.isfinite(g0) and g0 > 0:
            out[f.name] = Tunable(g0 / 10.0, g0 * 10.0, log=True)
    return out


def check_tunable(cls: type) -> None:
    """Check a law's :attr:`Controller.tunable`: raises ``AssertionError``, one line naming the gain.

    Each name is a field of the law's gains dataclass; each value a
    :class:`Tunable` with finite ``low < high``, ``low > 0`` on a log scale and
    whole-number bounds when ``integer``.
    """
    cls = cls if isinstance(cls, type) else type(cls)
    declared = getattr(cls, "tunable", None)
    if declared is None:
        return
    if not isinstance(declared, Mapping):
        raise AssertionError(f"tunable: found {declared!r}, expected a dict of gain name -> bench.control.Tunable")
    G = getattr(cls, "Gains", None)
    known = [f.name for f in fields(G)] if G is not None and is_dataclass(G) else []
    for name, t in declared.items():
        if name not in known:
            raise AssertionError(f"tunable '{name}': not among the gains of '{cls.name}', expected one of: "
                                 f"{', '.join(known) or '(none: no Gains dataclass)'}")
        if not isinstance(t, Tunable):
            raise AssertionError(f"tunable '{name}': found {t!r}, expected a bench.control.Tunable(low, high, log, "
                                 "integer)")
        ok = all(not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v) for v in (t.low, t.high))
        if not ok:
            raise AssertionError(f"tunable '{name}': found low = {t.low!r}, high = {t.high!r}, expected finite numbers")
        if t.low >= t.high:
            raise AssertionError(f"tunable '{name}': found low = {t.low!r} >= high = {t.high!r}, expected low < high")
        if t.log and t.low <= 0:
            raise AssertionError(f"tunable '{name}': found low = {t.low!r} on a log scale, expected low > 0 "
                                 "(or log=False)")
        if t.integer and (t.low != int(t.low) or t.high != int(t.high)):
            raise AssertionError(f"tunable '{name}': found low = {t.low!r}, high = {t.high!r} with integer=True, "
                                 "expected whole-number bounds")


#: The values each field of :class:`Information` accepts (``preview``: a finite number of seconds, >= 0).
INFORMATION_FIELDS: dict[str, tuple[str, ...]] = {
    "model": ("nominal", "plant", "none"),
    "velocity": ("ground", "water"),
    "current": ("unknown", "estimated", "known"),
}


@dataclass(frozen=True)
class Information:
    """What a law knows: its *information contract*, declared on its class (:attr:`Controller.information`).

    ``model``: what it designs on: ``"nominal"`` (the suite's design model,
    the ``model`` it is built with), ``"plant"`` (the true plant's structure
    and coefficients, read from :attr:`RunContext.plant`: allowed, but
    labelled) or ``"none"`` (no model). ``velocity``: the velocity it
    measures in the slots of ``u, v``: ``"ground"`` (over ground, the DVL's
    bottom track) or ``"water"`` (through the water, the DVL's water track:
    the harness gives the law ``(u, v) - R(psi)^T (c_x, c_y)`` with the
    suite's ``std_u_water``, ``std_v_water`` noise). ``current``:
    ``"unknown"``, ``"estimated"`` (by the law itself, from its measurements)
    or ``"known"`` (the harness gives it, :attr:`RunContext.current`).
    ``preview``: how far ahead along the reference the law reads (s, >= 0; 0:
    only the present sample and its derivatives).

    What the harness enforces (:mod:`bench.sim.harness`): the water velocity
    only to a law that declares ``"water"``, the current only to a law that
    declares ``"known"``. ``model`` and ``preview`` are declared, not
    enforced: the tables print them beside the law's results.
    """

    model: str = "nominal"
    velocity: str = "ground"
    current: str = "unknown"
    preview: float = 0.0  #: s

    def __post_init__(self) -> None:
        for name, allowed in INFORMATION_FIELDS.items():
            value = getattr(self, name)
            if not isinstance(value, str) or value not in allowed:
                raise ValueError(f"information '{name}': found {value!r}, expected one of: {', '.join(allowed)}")
        p = self.preview
        if isinstance(p, bool) or not isinstance(p, (int, float)) or not math.isfinite(p) or p < 0:
            raise ValueError(f"information 'preview': found {p!r}, expected a finite non-negative number (s)")

    def as_dict(self) -> dict[str, Any]:
        """JSON-able (logged in every run's controller configuration)."""
        return {"model": self.model, "velocity": self.velocity, "current": self.current,
                "preview": float(self.preview)}

    def compact(self) -> str:
        """One line, the form of ``bench list controllers`` and the tables' ``information`` column:
        ``model=nominal velocity=ground current=unknown preview=0 s``."""
        return (f"model={self.model} velocity={self.velocity} current={self.current} "
                f"preview={float(self.preview):g} s")

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "Information":
        """Inverse of :meth:`as_dict` (a logged configuration's ``information``)."""
        return cls(**{k: d[k] for k in ("model", "velocity", "current", "preview") if k in d})


@dataclass(frozen=True)
class KnownCurrent:
    """The run's earth-frame current as the harness knows it: given to a law that declares ``current = "known"``.

    ``samples`` (B, K, 2): ``(c_x, c_y)`` (m/s, earth frame) of each batch
    element at ``t_k = k period`` (s), ``k = 0 .. K - 1``, linear in between:
    exactly the current the plant is integrated in (the array of
    :attr:`bench.sim.engine.BatchInput.C`; zeros in still water). Calling it
    gives the current at ``t`` (s), shape ``(2, B)``, held at the last sample
    past the end.
    """

    samples: np.ndarray
    period: float

    def __call__(self, t: float) -> np.ndarray:
        K = self.samples.shape[1]
        s = min(max(float(t) / self.period, 0.0), K - 1.0)
        k = min(int(math.floor(s)), K - 2) if K > 1 else 0
        if K == 1:
            return self.samples[:, 0, :].T.copy()
        w = s - k
        return ((1.0 - w) * self.samples[:, k, :] + w * self.samples[:, k + 1, :]).T

    def take(self, index) -> "KnownCurrent":
        """The current of the batch elements ``index`` (a sequence of element indices)."""
        return KnownCurrent(np.ascontiguousarray(self.samples[list(index)]), self.period)


@dataclass(frozen=True)
class RunContext:
    """What the harness tells a law about the batch it is about to run (:meth:`Controller.prepare`).

    ``plant`` is the :class:`bench.plants.base.Plant` the batch runs on and
    ``params`` its parameter set of each element (the *true* plant: a law that
    designs on its nominal ``model`` must not read it; a law that declares
    ``information.model == "plant"`` designs on the plant it is given);
    ``settings`` the :class:`bench.scenarios.settings.SimSettings` (control
    period, actuator set, noise); ``control_period`` and ``sample_period``
    (s) the harness's control period and the period at which the law is
    actually sampled. ``current``: the run's earth-frame current, a
    :class:`KnownCurrent`, only for a law that declares ``information.current
    == "known"``; ``None`` for every other law (the harness never gives it to
    a law that declares ``"unknown"`` or ``"estimated"``).
    """

    plant: Any
    params: tuple[Any, ...]
    settings: Any
    control_period: float
    sample_period: float
    current: KnownCurrent | None = None


@dataclass
class ControlOutput:
    """What :meth:`Controller.compute` returns for a batch of ``B`` runs."""

    tau: np.ndarray  #: (2, B): tau_u (N), tau_r (N m)
    z_dot: np.ndarray  #: (n_states, B): derivative of the controller's integrators
    signals: dict[str, np.ndarray] = field(default_factory=dict)  #: name -> (B,), the law's internals
    singular: np.ndarray | None = None  #: (B,) bool: the law is undefined here (e.g. b ~ 0)


class Controller:
    """Base class of the benchmark's control laws (subclass and register)."""

    name: ClassVar[str] = "controller"
    description: ClassVar[str] = ""
    equations: ClassVar[str] = ""
    state_names: ClassVar[tuple[str, ...]] = ()
    signal_names: ClassVar[tuple[str, ...]] = ()
    signal_units: ClassVar[dict[str, str]] = {}
    Gains: ClassVar[type | None] = None
    #: The law's own sample period (s), or None: sampled every control period. The harness samples it every
    #: ``sample_period / control_period`` control periods (a whole number), holds its output in between and
    #: advances its integrators by forward Euler over ``sample_period``.
    sample_period: float | None = None
    #: Whether a suite that lists no controllers ("every registered law") takes this law. False for a law that
    #: is nothing without a file its gains name (``policy``: a trained policy); it runs where it is named.
    every_suite: ClassVar[bool] = True
    #: What the law knows (:class:`Information`). The default claims least: it designs on its nominal ``model``
    #: (a parameter set of the paper's 3-DOF form, whatever plant it runs on), measures the velocity over ground,
    #: does not know the current and reads no preview of the reference. A law that designs on the plant it is
    #: given declares ``model="plant"``: in :meth:`prepare` it reads ``RunContext.plant`` and, on a plant of another
    #: form, designs on that plant (its default parameter set, the published model; never the run's possibly
    #: perturbed ``params``). Every run's logged configuration stores it (:meth:`config`).
    information: ClassVar[Information] = Information(model="nominal", velocity="ground", current="unknown",
                                                     preview=0.0)
    #: The gains ``bench tune`` searches (gain name -> :class:`Tunable`: bounds, log or linear scale, integer or
    #: real), or None: every positive real default ``g0`` of :attr:`Gains` on ``[g0 / 10, 10 g0]``, log scale
    #: (:func:`tunable_gains`). Declare it to leave out what is not a gain (a limit, a numerical guard, a
    #: whole-number option) and to give bounds with reasons; :func:`check_controller` checks it.
    tunable: ClassVar[dict[str, Tunable] | None] = None

    def __init__(self, model: RemusParams = PAPER, gains: Any = None, **overrides: float):
        self.model = model
        if self.Gains is not None:
            base = gains if gains is not None else self.Gains()
            whole = int_gain_fields(self.Gains)  # a whole float given to an int field becomes an int
            if overrides or any(isinstance(getattr(base, name, None), float) for name in whole):
                self.gains = self.Gains(**whole_number_gains(self.Gains, {**asdict(base), **overrides}))
            else:
                self.gains = base
        else:
            self.gains = gains

    # --- the protocol -------------------------------------------------------
    def prepare(self, context: RunContext) -> None:
        """Called once before a batch runs, before :meth:`design`, with what the batch runs on.

        The default does nothing. A law with input bounds (an MPC) reads the
        actuator set here (``context.settings.actuators``); a law that declares
        ``information.current == "known"`` finds the run's current in
        ``context.current`` (None for every other law).
        """

    def design(self, references: np.ndarray) -> None:
        """Called once before a batch runs with the reference coefficients ``(10, B)``.

        Laws designed about a reference (the LQR) compute their gains here; the
        default does nothing.
        """

    def reset(self, batch: int) -> np.ndarray:
        """Initial integrator states, shape ``(n_states, batch)``."""
        return np.zeros((len(self.state_names), batch))

    #: Optional elementwise law ``kernel(x, y, psi, u, v, r, *z, *ref, *args)`` returning
    #: ``(tau_u, tau_r, *z_dot, *signals, singular)`` (orders of ``state_names`` and
    #: ``signal_names``). Pure, on floats or arrays; with it the default
    #: :meth:`compute` needs nothing else, and a compiled engine can run the law.
    kernel: ClassVar[Any] = None

    def kernel_args(self) -> np.ndarray:
        """Arguments after the reference: shape ``(n_args,)`` or ``(n_args, B)`` (per element)."""
        return np.zeros(0)

    @classmethod
    def gains_from_table(cls, table: Mapping[str, Any]) -> dict[str, Any]:
        """A gains file's ``[gains]`` table as keyword overrides of :attr:`Gains` (default: as is).

        A law whose logged configuration lists gains that are not fields of
        :attr:`Gains` but derived from them (the LQR's ``Q_diag``, ``R_diag``)
        maps them back to fields here, so every gain the report lists is
        settable from a gains file. Raises ``ValueError`` (one line) on a bad entry.
        """
        return dict(table)

    def singular_message(self, t: float, signals: dict[str, np.ndarray], i: int) -> str:
        """Status message of element ``i`` when the kernel reports it singular at ``t``."""
        return f"{self.name}: control law singular at t = {t:.3f} s"

    def compute(self, t: float, x: np.ndarray, ref: np.ndarray, z: np.ndarray) -> ControlOutput:
        """Sample the law; the default evaluates :attr:`kernel` on the batch."""
        if self.kernel is None:
            raise NotImplementedError(f"{type(self).__name__} defines neither kernel nor compute()")
        with np.errstate(invalid="ignore", divide="ignore"):
            out = type(self).kernel(*x, *z, *ref, *self.kernel_args())
        nz, ns = len(self.state_names), len(self.signal_names)
        B = x.shape[1]
        singular = np.broadcast_to(np.asarray(out[-1], dtype=bool), (B,))
        signals = dict(zip(self.signal_names, out[2 + nz: 2 + nz + ns]))
        return ControlOutput(
            tau=np.stack(np.broadcast_arrays(out[0], out[1])) if B else np.zeros((2, 0)),
            z_dot=np.stack(np.broadcast_arrays(*out[2: 2 + nz])) if nz else np.zeros((0, B)),
            signals=signals,
            singular=singular,
        )

    # --- description --------------------------------------------------------
    def config(self) -> dict[str, Any]:
        """Everything that defines this law, logged with every run."""
        gains = asdict(self.gains) if is_dataclass(self.gains) else (self.gains or {})
        return {
            "name": self.name,
            "class": f"{type(self).__module__}.{type(self).__qualname__}",
            "equations": self.equations,
            "gains": gains,
            "model": self.model.as_dict(),
            "information": self.information.as_dict(),
        }


def kernel_arity(controller: Controller) -> int:
    """How many values :attr:`Controller.kernel` must return: ``2 + n_states + n_signals + 1``."""
    return 2 + len(controller.state_names) + len(controller.signal_names) + 1


def check_controller(controller: Controller, batch: int = 3, context: RunContext | None = None) -> None:
    """Conformance check for plugin authors: raises ``AssertionError`` on a defect.

    The law's :attr:`~Controller.tunable` names its gains with valid bounds
    (:func:`check_tunable`); it declares its :attr:`~Controller.information` (an :class:`Information`);
    reset is idempotent; a kernel returns ``(tau_u, tau_r, *z_dot, *signals,
    singular)``, ``2 + n_states + n_signals + 1`` values (a wrong count is one
    line naming both counts); outputs are finite and of the right shapes, and
    compute is deterministic (the same inputs give the same outputs).
    ``bench run`` runs it on every law before simulating, with the run's
    ``context`` (:meth:`Controller.prepare` is called with it first).
    """
    check_tunable(type(controller))
    info = getattr(controller, "information", None)
    if not isinstance(info, Information):
        raise AssertionError(f"information: found {info!r}, expected a bench.control.Information (model, velocity, "
                             "current, preview)")
    rng = np.random.default_rng(0)
    z0, z1 = controller.reset(batch), controller.reset(batch)
    if z0.shape != (len(controller.state_names), batch) or not np.array_equal(z0, z1):
        raise AssertionError("reset() must return the same (n_states, B) array each time")
    x = np.zeros((6, batch))
    x[3] = 1.0 + rng.random(batch)
    ref = np.zeros((8, batch))
    ref[2] = 1.0
    ref[0] = rng.random(batch)
    if context is not None:
        current = None
        if info.current == "known":  # the context's current (its first element), else still water
            current = context.current.take([0] * batch) if context.current is not None else \
                KnownCurrent(np.zeros((batch, 2, 2)), context.control_period)
        controller.prepare(replace(context, params=tuple(context.params[:1]) * batch, current=current))
    controller.design(np.tile(np.array([[0.0, 1.0, 0, 0, 0, 0, 0, 0, 0, 0]]).T, (1, batch)))
    kernel = getattr(type(controller), "kernel", None)
    if kernel is not None:
        nz, ns = len(controller.state_names), len(controller.signal_names)
        try:
            with np.errstate(invalid="ignore", divide="ignore"):
                out = kernel(*x, *z0, *ref, *controller.kernel_args())
        except Exception as exc:
            first = (str(exc).strip().splitlines() or [""])[0]
            raise AssertionError(f"kernel(6 state, {nz} integrator, 8 reference and the kernel_args() values) raised "
                                 f"{type(exc).__name__}: {first}") from None
        expected = kernel_arity(controller)
        if not isinstance(out, tuple) or len(out) != expected:
            found = f"{len(out)} values" if isinstance(out, (tuple, list)) else f"a {type(out).__name__}"
            raise AssertionError(f"kernel returns {found}, expected a tuple of 2 + {nz} states + {ns} signals + 1 = "
                                 f"{expected} (tau_u, tau_r, *z_dot, *signals, singular)")
    a = controller.compute(0.5, x.copy(), ref.copy(), z0.copy())
    b = controller.compute(0.5, x.copy(), ref.copy(), z0.copy())
    if a.tau.shape != (2, batch) or a.z_dot.shape != z0.shape:
        raise AssertionError(f"compute(): tau {a.tau.shape}, z_dot {a.z_dot.shape}; expected (2, {batch}), {z0.shape}")
    if not np.all(np.isfinite(a.tau)):
        raise AssertionError("compute(): non-finite control for a regular state")
    if not np.array_equal(a.tau, b.tau):
        raise AssertionError("compute() is not deterministic")
    for name in controller.signal_names:
        if name not in a.signals or np.shape(a.signals[name]) != (batch,):
            raise AssertionError(f"compute(): signal '{name}' missing or not of shape ({batch},)")
