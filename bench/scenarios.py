"""Scenarios as data: reference cases, disturbance scenarios, simulation settings.

Everything here is read from TOML (``datasets/cases/*.toml``,
``datasets/disturbances/*.toml``, a run's ``--scenario`` file) into frozen
dataclasses. Unknown keys, wrong types, non-finite numbers and values out of
range are rejected with a one-line :class:`ScenarioError` naming the file, the
field, the value found and what was expected.

References (paper section 5) and disturbances (eqs 37-39) are evaluated by
pure elementwise kernels, :func:`reference_kernel` and
:func:`disturbance_kernel`, on coefficient vectors, so a batch of different
cases or disturbances is evaluated in one call (and under ``numba``).

Reference family, per axis (``x`` shown; ``y`` alike)::

    x_d(t) = x0 + vx t + ax cos(wx t + phx)

with its first three derivatives analytic. A line has ``ax = 0``; a circle of
radius ``R`` about ``(cx, cy)`` at ``omega`` rad/s has ``x_d = cx + R cos(omega t
+ phase)``, ``y_d = cy + R sin(omega t + phase)``.

Disturbance family, per channel (``d_1`` in m/s^2, ``d_2`` in rad/s^2)::

    d(t) = bias + cos_amplitude cos(omega t + phase) + sin_amplitude sin(omega t + phase)
           + pulse_amplitude [pulse_start <= t < pulse_end]
"""

from __future__ import annotations

import math
import os
import tomllib
from dataclasses import MISSING, dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from bench import registry
from bench.actuators import Actuators
from bench.noise import Noise
from bench.registry import provider

__all__ = [
    "Actuators",
    "Case",
    "Channel",
    "CircleReference",
    "Disturbance",
    "LineReference",
    "Noise",
    "ScenarioError",
    "SimSettings",
    "Suite",
    "builtin_cases",
    "builtin_disturbances",
    "data_dir",
    "disturbance_kernel",
    "load_actuators",
    "load_case",
    "load_disturbance",
    "load_scenario",
    "load_suite",
    "parse_actuators",
    "parse_noise",
    "reference_kernel",
    "resolve_case",
    "resolve_disturbance",
    "resolve_suite",
    "suite_names",
]


class ScenarioError(ValueError):
    """Bad scenario input: one line naming file, field, value and expectation."""


class _FieldProblem(ScenarioError):
    """Raised by a dataclass's own checks; :func:`_build` adds the file and prefix."""

    def __init__(self, name: str, value: Any, expected: str):
        self.name, self.value, self.expected = name, value, expected
        super().__init__(f"field '{name}': found {value!r}, expected {expected}")


def data_dir() -> Path:
    """The ``datasets/`` folder (``$AUV_BENCH_DATA`` overrides it)."""
    env = os.environ.get("AUV_BENCH_DATA")
    return Path(env) if env else Path(__file__).resolve().parents[1] / "datasets"


# ---------------------------------------------------------------------------
# validation of TOML tables into dataclasses
# ---------------------------------------------------------------------------
def _num(unit: str = "", default: Any = MISSING, check: str = "finite", doc: str = "") -> Any:
    return field(default=default, metadata={"unit": unit, "check": check, "doc": doc})


_EXPECT = {
    "finite": "a finite number",
    "positive": "a positive number",
    "nonnegative": "a non-negative number",
    "limit": "a positive number or inf",
}


def check_keys(table: dict, allowed, where: str) -> None:
    """Reject a top-level key of a TOML file that is not in ``allowed``."""
    for key in table:
        if key not in allowed:
            raise ScenarioError(f"{where}: unknown key '{key}', expected one of: {', '.join(sorted(allowed))}")


def _fail(where: str, name: str, value: Any, expected: str) -> ScenarioError:
    return ScenarioError(f"{where}: field '{name}': found {value!r}, expected {expected}")


def _build(cls: type, table: Any, where: str, prefix: str = "", **extra: Any):
    """Build dataclass ``cls`` from a TOML table, rejecting anything unexpected."""
    if not isinstance(table, dict):
        raise _fail(where, prefix.rstrip(".") or "(table)", table, "a table")
    # fields holding a sub-table (metadata "nested") come only through ``extra``
    known = {f.name: f for f in fields(cls) if f.init and f.name not in extra and not f.metadata.get("nested")}
    for key in table:
        if key not in known:
            raise ScenarioError(
                f"{where}: unknown key '{prefix}{key}', expected one of: {', '.join(sorted(known))}"
            )
    values: dict[str, Any] = dict(extra)
    for name, f in known.items():
        full = prefix + name
        if name not in table:
            if f.default is MISSING and f.default_factory is MISSING:
                raise ScenarioError(f"{where}: missing field '{full}'")
            continue
        value = table[name]
        check = f.metadata.get("check")
        if check in _EXPECT:
            unit = f" ({f.metadata['unit']})" if f.metadata.get("unit") else ""
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise _fail(where, full, value, _EXPECT[check] + unit)
            value = float(value)
            if check == "limit" and math.isinf(value) and value > 0:
                values[name] = value  # +inf: no limit
                continue
            if not math.isfinite(value):
                raise _fail(where, full, value, ("a positive number or inf" if check == "limit" else "a finite number")
                            + unit)
            if (check in ("positive", "limit") and value <= 0) or (check == "nonnegative" and value < 0):
                raise _fail(where, full, value, _EXPECT[check] + unit)
        elif check == "str":
            if not isinstance(value, str):
                raise _fail(where, full, value, "a string")
        elif check == "int":
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise _fail(where, full, value, "a non-negative integer")
        values[name] = value
    try:
        return cls(**values)
    except _FieldProblem as exc:
        raise _fail(where, prefix + exc.name, exc.value, exc.expected) from None


# ---------------------------------------------------------------------------
# references (paper section 5, cases I-III)
# ---------------------------------------------------------------------------
@dataclass(frozen=True)
class LineReference:
    """``x_d = x0 + vx t``, ``y_d = y0 + vy t`` (m, m/s)."""

    kind: str = field(default="line", metadata={"check": "str"})
    x0: float = _num("m", 0.0)
    y0: float = _num("m", 0.0)
    vx: float = _num("m/s", 0.0)
    vy: float = _num("m/s", 0.0)

    def coefficients(self) -> np.ndarray:
        return np.array([self.x0, self.vx, 0.0, 0.0, 0.0, self.y0, self.vy, 0.0, 0.0, 0.0])


@dataclass(frozen=True)
class CircleReference:
    """``x_d = cx + R cos(omega t + phase)``, ``y_d = cy + R sin(omega t + phase)``."""

    kind: str = field(default="circle", metadata={"check": "str"})
    cx: float = _num("m", 0.0)
    cy: float = _num("m", 0.0)
    radius: float = _num("m", 1.0, "positive")
    omega: float = _num("rad/s", 1.0)
    phase: float = _num("rad", 0.0)

    def coefficients(self) -> np.ndarray:
        # sin(a) = cos(a - pi/2)
        R, w, ph = self.radius, self.omega, self.phase
        return np.array([self.cx, 0.0, R, w, ph, self.cy, 0.0, R, w, ph - math.pi / 2])


_REFERENCE_KINDS = {"line": LineReference, "circle": CircleReference}

#: Names of the reference coefficient vector (see the module docstring).
REFERENCE_COEFFICIENTS = ("x0", "vx", "ax", "wx", "phx", "y0", "vy", "ay", "wy", "phy")


def reference_kernel(t, x0, vx, ax, wx, phx, y0, vy, ay, wy, phy):
    """``(x_d, y_d, x_d', y_d', x_d'', y_d'', x_d''', y_d''')`` at ``t`` (m, m/s, m/s^2, m/s^3)."""
    ax_c = ax * np.cos(wx * t + phx)
    ax_s = ax * np.sin(wx * t + phx)
    ay_c = ay * np.cos(wy * t + phy)
    ay_s = ay * np.sin(wy * t + phy)
    return (
        x0 + vx * t + ax_c,
        y0 + vy * t + ay_c,
        vx - wx * ax_s,
        vy - wy * ay_s,
        -wx * wx * ax_c,
        -wy * wy * ay_c,
        wx * wx * wx * ax_s,
        wy * wy * wy * ay_s,
    )


@dataclass(frozen=True)
class Case:
    """A reference case: a trajectory to track from a given initial state."""

    id: str = field(metadata={"check": "str"})
    title: str = field(default="", metadata={"check": "str"})
    description: str = field(default="", metadata={"check": "str"})
    paper: str = field(default="", metadata={"check": "str", "doc": "where the paper defines it"})
    duration: float = _num("s", 30.0, "positive")
    initial_state: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    reference: LineReference | CircleReference = field(default_factory=LineReference)
    source: str = ""

    def coefficients(self) -> np.ndarray:
        """Reference coefficient vector, shape (10,), see :data:`REFERENCE_COEFFICIENTS`."""
        return self.reference.coefficients()

    def evaluate(self, t) -> np.ndarray:
        """Position and first three derivatives, shape ``(4, 2) + shape(t)``."""
        out = np.array(np.broadcast_arrays(*reference_kernel(t, *self.coefficients())))
        return out.reshape((4, 2) + np.shape(t))

    def as_dict(self) -> dict[str, Any]:
        ref = {f.name: getattr(self.reference, f.name) for f in fields(self.reference)}
        return {
            "id": self.id,
            "title": self.title,
            "paper": self.paper,
            "duration": self.duration,
            "initial_state": list(self.initial_state),
            "reference": ref,
        }


def _parse_case(table: dict, where: str, default_id: str) -> Case:
    table = dict(table)
    table.setdefault("id", default_id)
    ref_table = table.pop("reference", None)
    if ref_table is None:
        raise ScenarioError(f"{where}: missing field 'reference'")
    if not isinstance(ref_table, dict):
        raise _fail(where, "reference", ref_table, "a table")
    kind = ref_table.get("kind")
    if kind not in _REFERENCE_KINDS:
        raise _fail(where, "reference.kind", kind, f"one of: {', '.join(_REFERENCE_KINDS)}")
    reference = _build(_REFERENCE_KINDS[kind], ref_table, where, "reference.")
    init = table.pop("initial_state", None)
    state = (0.0,) * 6
    if init is not None:
        ok = isinstance(init, list) and len(init) == 6
        ok = ok and all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in init)
        if not ok:
            raise _fail(where, "initial_state", init, "a list of 6 finite numbers (m, m, rad, m/s, m/s, rad/s)")
        state = tuple(float(v) for v in init)
    return _build(Case, table, where, reference=reference, initial_state=state, source=where)


# ---------------------------------------------------------------------------
# disturbances (eq 36 with eqs 37-39)
# ---------------------------------------------------------------------------
@dataclass(frozen=True)
class Channel:
    """One disturbance channel; see the module docstring for the formula."""

    bias: float = _num("", 0.0)
    cos_amplitude: float = _num("", 0.0)
    sin_amplitude: float = _num("", 0.0)
    omega: float = _num("rad/s", 0.0)
    phase: float = _num("rad", 0.0)
    pulse_amplitude: float = _num("", 0.0)
    pulse_start: float = _num("s", 0.0)
    pulse_end: float = _num("s", 0.0)

    def coefficients(self) -> np.ndarray:
        return np.array([getattr(self, f.name) for f in fields(self)], dtype=float)


DISTURBANCE_COEFFICIENTS = tuple(f.name for f in fields(Channel))


def channel_kernel(t, bias, cos_amplitude, sin_amplitude, omega, phase, pulse_amplitude, pulse_start, pulse_end):
    """One channel of the disturbance at time ``t`` (elementwise)."""
    a = omega * t + phase
    window = (t >= pulse_start) * (t < pulse_end)
    return bias + cos_amplitude * np.cos(a) + sin_amplitude * np.sin(a) + pulse_amplitude * window


def disturbance_kernel(t, c):
    """``(d_1, d_2)`` at ``t`` for a coefficient array ``c`` of shape ``(16,)`` or ``(16, B)``."""
    return channel_kernel(t, *c[:8]), channel_kernel(t, *c[8:16])


@dataclass(frozen=True)
class Disturbance:
    """Additive disturbances of eq (36): ``d_1`` (m/s^2) on ``u_dot``, ``d_2`` (rad/s^2) on ``r_dot``."""

    id: str = field(metadata={"check": "str"})
    title: str = field(default="", metadata={"check": "str"})
    description: str = field(default="", metadata={"check": "str"})
    paper: str = field(default="", metadata={"check": "str"})
    d_1: Channel = field(default_factory=Channel)
    d_2: Channel = field(default_factory=Channel)
    source: str = ""

    def coefficients(self) -> np.ndarray:
        """Shape (16,): the 8 coefficients of ``d_1`` then of ``d_2``."""
        return np.concatenate([self.d_1.coefficients(), self.d_2.coefficients()])

    def evaluate(self, t) -> np.ndarray:
        """``(d_1, d_2)``, shape ``(2,) + shape(t)``."""
        return np.array(np.broadcast_arrays(*disturbance_kernel(t, self.coefficients())))

    def as_dict(self) -> dict[str, Any]:
        ch = lambda c: {f.name: getattr(c, f.name) for f in fields(c)}  # noqa: E731
        return {"id": self.id, "title": self.title, "paper": self.paper, "d_1": ch(self.d_1), "d_2": ch(self.d_2)}


def _parse_disturbance(table: dict, where: str, default_id: str) -> Disturbance:
    table = dict(table)
    table.setdefault("id", default_id)
    channels = {k: _build(Channel, table.pop(k, {}), where, f"{k}.") for k in ("d_1", "d_2")}
    return _build(Disturbance, table, where, source=where, **channels)


# ---------------------------------------------------------------------------
# simulation settings
# ---------------------------------------------------------------------------
@dataclass(frozen=True)
class SimSettings:
    """How a run is integrated, sampled, measured, actuated and logged.

    ``actuators`` and ``noise`` come from a scenario's ``[actuators]`` and
    ``[noise]`` tables (not from ``[simulation]``); their defaults are ideal
    (no limits, no lag, perfect measurement). See :mod:`bench.actuators` and
    :mod:`bench.noise` for the semantics a harness gives them.
    """

    dt: float = _num("s", 0.001, "positive", "plant RK4 step")
    control_period: float = _num("s", 0.001, "positive", "controller sample period (zero-order hold)")
    log_rate: float = _num("Hz", 100.0, "positive", "trace sample rate")
    duration: float | None = _num("s", None, "positive", "run length; the case's when omitted")
    error_bound: float = _num("m", 100.0, "positive", "position error beyond which a run is 'diverged'")
    seed: int = field(default=0, metadata={"check": "int", "doc": "seed of the run's random draws"})
    actuators: Actuators = field(default_factory=Actuators,
                                 metadata={"nested": True, "doc": "actuator limits and lag, [actuators]"})
    noise: Noise = field(default_factory=Noise, metadata={"nested": True, "doc": "measurement noise, [noise]"})

    def __post_init__(self) -> None:
        self.substeps  # validate  # noqa: B018
        self.log_every  # noqa: B018
        if not isinstance(self.actuators, Actuators):
            raise _FieldProblem("actuators", self.actuators, "an Actuators")
        if not isinstance(self.noise, Noise):
            raise _FieldProblem("noise", self.noise, "a Noise")

    @property
    def ideal(self) -> bool:
        """Ideal actuators and perfect measurement (the paper's setting)."""
        return self.actuators.is_ideal and self.noise.is_zero

    @property
    def substeps(self) -> int:
        """Plant steps per control period."""
        n = round(self.control_period / self.dt)
        if n < 1 or abs(n * self.dt - self.control_period) > 1e-9 * max(1.0, self.control_period):
            raise _FieldProblem("control_period", self.control_period, f"a multiple of dt = {self.dt!r} s")
        return n

    @property
    def log_every(self) -> int:
        """Control periods per logged sample."""
        ratio = 1.0 / (self.log_rate * self.control_period)
        n = round(ratio)
        if n < 1 or abs(n - ratio) > 1e-6:
            raise _FieldProblem(
                "log_rate", self.log_rate, f"a rate whose period is a multiple of control_period = {self.control_period!r} s"
            )
        return n

    def as_dict(self) -> dict[str, Any]:
        """JSON-able, logged with every run (``actuators`` and ``noise`` as tables)."""
        out = {f.name: getattr(self, f.name) for f in fields(self)}
        out["actuators"] = self.actuators.as_dict()
        out["noise"] = self.noise.as_dict()
        return out


# ---------------------------------------------------------------------------
# files
# ---------------------------------------------------------------------------
def _read_toml(path: Path) -> dict:
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ScenarioError(f"{path}: file not found") from None
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: not valid TOML: {exc}") from None


def load_case(path: str | Path) -> Case:
    path = Path(path)
    return _parse_case(_read_toml(path), str(path), path.stem)


def load_disturbance(path: str | Path) -> Disturbance:
    path = Path(path)
    return _parse_disturbance(_read_toml(path), str(path), path.stem)


# ---------------------------------------------------------------------------
# actuators and measurement noise ([actuators], [noise]; presets under datasets/actuators/)
# ---------------------------------------------------------------------------
_PRESET_KEYS = ("actuators", "description", "id", "sources", "title")


def actuator_presets() -> list[str]:
    """Ids of the presets under ``datasets/actuators/*.toml``."""
    return sorted(p.stem for p in (data_dir() / "actuators").glob("*.toml"))


def load_actuators(path: str | Path) -> Actuators:
    """Read an actuator preset: ``id``, ``title``, ``description``, an ``[actuators]`` table and ``[sources]``.

    ``[sources]`` maps a field of ``[actuators]`` to the text saying where its
    number comes from (documentation, checked for its keys, not logged).
    """
    path = Path(path)
    where = str(path)
    table = dict(_read_toml(path))
    check_keys(table, _PRESET_KEYS, where)
    for key in ("id", "title", "description"):
        if key in table and not isinstance(table[key], str):
            raise _fail(where, key, table[key], "a string")
    name = table.get("id", path.stem)
    sources = table.get("sources", {})
    if not isinstance(sources, dict):
        raise _fail(where, "sources", sources, "a table")
    names = [f.name for f in fields(Actuators) if f.name != "name"]
    for key, text in sources.items():
        if key not in names:
            raise ScenarioError(f"{where}: unknown key 'sources.{key}', expected one of: {', '.join(names)}")
        if not isinstance(text, str):
            raise _fail(where, f"sources.{key}", text, "a string")
    if "actuators" not in table:
        raise ScenarioError(f"{where}: missing field 'actuators'")
    return _build(Actuators, table["actuators"], where, "actuators.", name=name)


def parse_actuators(value: Any, where: str) -> Actuators:
    """An ``actuators`` entry of a scenario or suite: a table, a preset id or a preset ``.toml`` path (or absent)."""
    if value is None:
        return Actuators()
    if isinstance(value, str):
        if value.endswith(".toml"):
            return load_actuators(value)
        presets = actuator_presets()
        if value not in presets:
            import difflib

            close = difflib.get_close_matches(value, presets, n=1, cutoff=0.5)
            hint = f"; did you mean '{close[0]}'?" if close else ""
            raise _fail(where, "actuators", value, f"a table, a .toml file or a preset id (one of: "
                        f"{', '.join(presets) or '(none)'}){hint}")
        return load_actuators(data_dir() / "actuators" / f"{value}.toml")
    if isinstance(value, dict):
        return _build(Actuators, value, where, "actuators.")
    raise _fail(where, "actuators", value, "a table, a .toml file or a preset id")


def parse_noise(value: Any, where: str) -> Noise:
    """A ``[noise]`` table of a scenario or suite (standard deviations per state), or absent (no noise)."""
    if value is None:
        return Noise()
    return _build(Noise, value, where, "noise.")


def _simulation(table: dict, where: str) -> SimSettings:
    """``[simulation]`` with the file's ``[actuators]`` and ``[noise]``."""
    return _build(SimSettings, table.get("simulation", {}), where, "simulation.",
                  actuators=parse_actuators(table.get("actuators"), where),
                  noise=parse_noise(table.get("noise"), where))


@dataclass(frozen=True)
class ScenarioFile:
    """A ``--scenario`` file: names of a case and disturbance, and simulation settings."""

    case: str | None = None
    disturbance: str | None = None
    params: str | None = None
    simulation: SimSettings = field(default_factory=SimSettings)


_SCENARIO_KEYS = ("actuators", "case", "disturbance", "noise", "params", "simulation")


def load_scenario(path: str | Path) -> ScenarioFile:
    """Read a scenario file: optional ``case``, ``disturbance``, ``params``, a ``[simulation]`` table,
    an ``[actuators]`` table (or ``actuators = "<preset id>"``) and a ``[noise]`` table."""
    path = Path(path)
    table = dict(_read_toml(path))
    where = str(path)
    check_keys(table, _SCENARIO_KEYS, where)
    for key in ("case", "disturbance", "params"):
        if key in table and not isinstance(table[key], str):
            raise _fail(where, key, table[key], "a registered name (string)")
    sim = _simulation(table, where)
    return ScenarioFile(table.get("case"), table.get("disturbance"), table.get("params"), sim)


# ---------------------------------------------------------------------------
# named benchmark suites (datasets/suites/*.toml)
# ---------------------------------------------------------------------------
@dataclass(frozen=True)
class Suite:
    """A named benchmark matrix: what runs, on which plant, under which settings, where it goes.

    ``controllers``, ``cases``, ``disturbances``: empty means every registered
    one. ``params`` is the plant's parameter set, ``model`` the controllers'
    nominal model (different: model mismatch). ``claims``: ``"all"`` (every
    claim of :data:`bench.claims.CLAIMS`) or a list of claim ids that apply to
    the suite's results (possibly empty).
    """

    id: str
    title: str = ""
    description: str = ""
    out: str = "datasets/runs"
    reports_dir: str = "reports"
    controllers: tuple[str, ...] = ()
    cases: tuple[str, ...] = ()
    disturbances: tuple[str, ...] = ()
    params: str = "paper"
    model: str = "paper"
    claims: str | tuple[str, ...] = "all"
    simulation: SimSettings = field(default_factory=SimSettings)
    source: str = ""

    def claim_ids(self) -> tuple[str, ...]:
        """The ids of the claims that apply (checked against :data:`bench.claims.CLAIMS`)."""
        from bench.claims import CLAIMS

        known = [c.id for c in CLAIMS]
        if self.claims == "all":
            return tuple(known)
        for cid in self.claims:
            if cid not in known:
                raise _fail(self.source or self.id, "claims", cid, f"a claim id (one of: {', '.join(known)})")
        return tuple(self.claims)


_SUITE_STR = ("id", "title", "description", "out", "reports_dir", "params", "model")
_SUITE_LISTS = ("controllers", "cases", "disturbances")
_SUITE_KEYS = tuple(sorted(_SUITE_STR + _SUITE_LISTS + ("claims", "simulation", "actuators", "noise")))


def load_suite(path: str | Path) -> Suite:
    """Read a suite file (``datasets/suites/*.toml``); see :class:`Suite` for the keys."""
    path = Path(path)
    where = str(path)
    table = dict(_read_toml(path))
    check_keys(table, _SUITE_KEYS, where)
    kw: dict[str, Any] = {"id": path.stem}
    for key in _SUITE_STR:
        if key in table:
            if not isinstance(table[key], str) or (key != "description" and key != "title" and not table[key]):
                raise _fail(where, key, table[key], "a non-empty string")
            kw[key] = table[key]
    for key in _SUITE_LISTS:
        if key in table:
            v = table[key]
            if not isinstance(v, list) or not all(isinstance(x, str) and x for x in v):
                raise _fail(where, key, v, "a list of names (empty: every registered one)")
            kw[key] = tuple(v)
    if "claims" in table:
        v = table["claims"]
        if v != "all" and not (isinstance(v, list) and all(isinstance(x, str) for x in v)):
            raise _fail(where, "claims", v, "'all' or a list of claim ids")
        kw["claims"] = v if v == "all" else tuple(v)
    return Suite(**kw, simulation=_simulation(table, where), source=where)


def suite_names() -> list[str]:
    """Ids of the suites under ``datasets/suites/*.toml``."""
    return sorted(p.stem for p in (data_dir() / "suites").glob("*.toml"))


def resolve_suite(name_or_path: str | Suite) -> Suite:
    """A suite id (``datasets/suites/<id>.toml``), a path to a suite TOML file, or a :class:`Suite`."""
    if isinstance(name_or_path, Suite):
        return name_or_path
    if name_or_path.endswith(".toml"):
        return load_suite(name_or_path)
    names = suite_names()
    if name_or_path not in names:
        from bench.registry import UnknownNameError

        raise UnknownNameError("suite", name_or_path, names)
    return load_suite(data_dir() / "suites" / f"{name_or_path}.toml")


def _load_folder(sub: str, loader) -> dict[str, Any]:
    out = {}
    for path in sorted((data_dir() / sub).glob("*.toml")):
        item = loader(path)
        out[item.id] = item
    return out


@provider
def builtin_cases() -> dict[str, Case]:
    """The paper's cases I-III from ``datasets/cases/*.toml``."""
    return _load_folder("cases", load_case)


@provider
def builtin_disturbances() -> dict[str, Disturbance]:
    """The paper's disturbance scenarios (none, eqs 37-39) from ``datasets/disturbances/*.toml``."""
    return _load_folder("disturbances", load_disturbance)


def run_duration(case: Case, settings: SimSettings) -> float:
    """The run length of ``case`` under ``settings`` (s), checked to be a whole number of control periods."""
    duration = settings.duration if settings.duration is not None else case.duration
    n = round(duration / settings.control_period)
    if abs(n * settings.control_period - duration) > 1e-9 * max(duration, 1.0):
        raise ScenarioError(f"case '{case.id}': duration {duration!r} s is not a multiple of the control period "
                            f"{settings.control_period!r} s")
    return duration


def resolve_case(name_or_path: str | Case) -> Case:
    """A registered case id, a path to a case TOML file, or a :class:`Case`."""
    if isinstance(name_or_path, Case):
        return name_or_path
    if name_or_path.endswith(".toml"):
        return load_case(name_or_path)
    return registry.cases.get(name_or_path)


def resolve_disturbance(name_or_path: str | Disturbance) -> Disturbance:
    """A registered disturbance id, a path to a disturbance TOML file, or a :class:`Disturbance`."""
    if isinstance(name_or_path, Disturbance):
        return name_or_path
    if name_or_path.endswith(".toml"):
        return load_disturbance(name_or_path)
    return registry.disturbances.get(name_or_path)
