"""Disturbance scenarios: the additive disturbances of eq (36), as data.

Read from ``datasets/disturbances/*.toml`` (or any disturbance file) into a
frozen :class:`Disturbance` and evaluated by a pure elementwise kernel,
:func:`disturbance_kernel`, on a coefficient vector (one column per run of a
batch, and under ``numba``).

Disturbance family, per channel (``d_1`` in m/s^2 on ``u_dot``, ``d_2`` in
rad/s^2 on ``r_dot``)::

    d(t) = bias + cos_amplitude cos(omega t + phase) + sin_amplitude sin(omega t + phase)
           + pulse_amplitude [pulse_start <= t < pulse_end]

The paper's scenarios (eqs 37-39) are ``datasets/disturbances/{none,constant,
sinusoidal,pulse}.toml``.

Ocean current (a ``[current]`` table, :class:`Current`): the water moves over
ground at the earth-frame velocity ``V(t) (cos direction, sin direction)``
(m/s; ``direction`` in rad from north, x, towards east, y: the direction the
water flows *to*), with ``V(t) = speed`` or, with ``gm_std > 0``, ``speed +
w(t)``, ``w`` a first-order Gauss-Markov process (``w' = -w / gm_time`` plus
white noise, stationary standard deviation ``gm_std``), drawn seeded per run by
:mod:`bench.sim.currents` (common random numbers: keyed by seed, case and
disturbance, never the controller). The plant's hydrodynamics see the velocity
relative to the water, its kinematics the velocity over ground (Fossen 2021,
ch. 10; :mod:`bench.plants.base`). Shipped: ``current-0.3`` (0.3 m/s east, across
the missions' first legs) and ``current-varying``.
"""

from __future__ import annotations

from dataclasses import MISSING, dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from bench import registry
from bench.registry import provider
from bench.errors import FieldProblem, ScenarioError
from bench.scenarios.tables import build, fail, load_folder, num, read_toml, resolve_item

__all__ = ["DISTURBANCE_COEFFICIENTS", "Channel", "Current", "Disturbance", "Waves", "builtin_disturbances", "channel_kernel",
           "disturbance_kernel", "load_disturbance", "resolve_disturbance"]


# ---------------------------------------------------------------------------
# disturbances (eq 36 with eqs 37-39)
# ---------------------------------------------------------------------------
@dataclass(frozen=True)
class Channel:
    """One disturbance channel; see the module docstring for the formula."""

    bias: float = num("", 0.0)
    cos_amplitude: float = num("", 0.0)
    sin_amplitude: float = num("", 0.0)
    omega: float = num("rad/s", 0.0)
    phase: float = num("rad", 0.0)
    pulse_amplitude: float = num("", 0.0)
    pulse_start: float = num("s", 0.0)
    pulse_end: float = num("s", 0.0)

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
class Current:
    """An earth-frame ocean current: constant speed and direction, optionally a Gauss-Markov speed.

    Issue 21 adds, all off by default (:mod:`bench.sim.currents`, docs/ocean.md): a smooth second-order
    Gauss-Markov speed fluctuation (``gm2_*``, evaluated analytically from its spectrum, so its realisation
    does not depend on the control period), a slowly turning direction (``turn_rate``) and a linear speed
    gradient across the area (``gradient`` along ``gradient_direction``: a shear when that is across the flow).
    """

    speed: float = num("m/s", 0.0, "nonnegative", "mean speed of the water over ground")
    direction: float = num("rad", 0.0, doc="direction the water flows to, from north (x) towards east (y)")
    gm_std: float = num("m/s", 0.0, "nonnegative", "stationary standard deviation of the speed's fluctuation")
    gm_time: float = num("s", 60.0, "positive", "correlation time of the Gauss-Markov fluctuation")
    gm2_std: float = num("m/s", 0.0, "nonnegative", "stationary standard deviation of the smooth (second-order "
                         "Gauss-Markov) speed fluctuation")
    gm2_omega: float = num("rad/s", 0.01, "positive", "natural frequency of the second-order Gauss-Markov process")
    gm2_zeta: float = num("", 0.7, "positive", "damping ratio of the second-order Gauss-Markov process")
    gm2_components: int = field(default=64, metadata={"check": "int", "unit": "", "doc": "harmonic components of "
                                                      "the smooth fluctuation's spectral representation"})
    turn_rate: float = num("rad/s", 0.0, doc="rate at which the direction turns (positive: towards east)")
    gradient: float = num("1/s", 0.0, doc="change of the speed per metre along gradient_direction")
    gradient_direction: float = num("rad", 0.0, doc="direction along which the speed grows, from north (x)")

    def __post_init__(self) -> None:
        if self.gm2_std > 0 and self.gm2_components < 1:
            raise FieldProblem("gm2_components", self.gm2_components, "a positive integer")

    @property
    def varying(self) -> bool:
        return self.gm_std > 0

    @property
    def smooth(self) -> bool:
        """Has one of issue 21's terms (smooth fluctuation, turning, gradient)."""
        return self.gm2_std > 0 or self.turn_rate != 0 or self.gradient != 0

    def as_dict(self) -> dict[str, float]:
        """JSON-able; issue 21's fields only when one of them is on (older currents log as before)."""
        names = [f.name for f in fields(self)]
        if not self.smooth:
            names = names[:4]
        return {name: getattr(self, name) for name in names}


@dataclass(frozen=True)
class Waves:
    """A long-crested seaway from a JONSWAP spectrum, felt at the vehicle's depth (:mod:`bench.sim.waves`)."""

    height: float = num("m", MISSING, "positive", "significant wave height H_s")
    period: float = num("s", MISSING, "positive", "peak period T_p")
    depth: float = num("m", MISSING, "nonnegative", "operating depth of the vehicle below the mean surface")
    direction: float = num("rad", 0.0, doc="direction the waves travel to, from north (x) towards east (y)")
    gamma: float = num("", 3.3, "positive", "JONSWAP peak enhancement factor")
    components: int = field(default=40, metadata={"check": "int", "unit": "", "doc": "harmonic components"})
    omega_low: float = num("", 0.5, "positive", "lowest component frequency, in units of the peak frequency")
    omega_high: float = num("", 3.0, "positive", "highest component frequency, in units of the peak frequency")

    def __post_init__(self) -> None:
        if self.components < 1:
            raise FieldProblem("components", self.components, "a positive integer")
        if not self.omega_high > self.omega_low:
            raise FieldProblem("omega_high", self.omega_high, f"a number above omega_low = {self.omega_low}")

    def as_dict(self) -> dict[str, float]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


@dataclass(frozen=True)
class Disturbance:
    """Additive disturbances of eq (36): ``d_1`` (m/s^2) on ``u_dot``, ``d_2`` (rad/s^2) on ``r_dot``."""

    id: str = field(metadata={"check": "str"})
    title: str = field(default="", metadata={"check": "str"})
    description: str = field(default="", metadata={"check": "str"})
    paper: str = field(default="", metadata={"check": "str"})
    d_1: Channel = field(default_factory=Channel)
    d_2: Channel = field(default_factory=Channel)
    current: Current | None = field(default=None, metadata={"nested": True, "doc": "ocean current, [current]"})
    waves: Waves | None = field(default=None, metadata={"nested": True, "doc": "surface waves, [waves]"})
    source: str = ""

    def coefficients(self) -> np.ndarray:
        """Shape (16,): the 8 coefficients of ``d_1`` then of ``d_2``."""
        return np.concatenate([self.d_1.coefficients(), self.d_2.coefficients()])

    def evaluate(self, t) -> np.ndarray:
        """``(d_1, d_2)``, shape ``(2,) + shape(t)``."""
        return np.array(np.broadcast_arrays(*disturbance_kernel(t, self.coefficients())))

    def as_dict(self) -> dict[str, Any]:
        ch = lambda c: {f.name: getattr(c, f.name) for f in fields(c)}  # noqa: E731
        out = {"id": self.id, "title": self.title, "paper": self.paper, "d_1": ch(self.d_1), "d_2": ch(self.d_2)}
        if self.current is not None:  # (absent for the paper's four: their logged configuration is unchanged)
            out["current"] = self.current.as_dict()
        if self.waves is not None:
            out["waves"] = self.waves.as_dict()
        return out


def _parse_disturbance(table: dict, where: str, default_id: str) -> Disturbance:
    if not isinstance(table, dict):
        raise fail(where, "(table)", table, "a table")
    table = dict(table)
    table.setdefault("id", default_id)
    keys = sorted(f.name for f in fields(Disturbance) if f.name != "source")
    for key in table:  # an unknown key first, with every key a disturbance file accepts
        if key not in keys:
            raise ScenarioError(f"{where}: unknown key '{key}', expected one of: {', '.join(keys)}")
    channels = {k: build(Channel, table.pop(k, {}), where, f"{k}.") for k in ("d_1", "d_2")}
    cur = table.pop("current", None)
    current = None if cur is None else build(Current, cur, where, "current.")
    wav = table.pop("waves", None)
    waves = None if wav is None else build(Waves, wav, where, "waves.")
    return build(Disturbance, table, where, also=("d_1", "d_2", "current", "waves"), source=where, current=current,
                 waves=waves, **channels)


def load_disturbance(path: str | Path) -> Disturbance:
    path = Path(path)
    return _parse_disturbance(read_toml(path), str(path), path.stem)



@provider
def builtin_disturbances() -> dict[str, Disturbance]:
    """Every disturbance of ``datasets/disturbances/*.toml``: the paper's (none, eqs 37-39) and the currents."""
    return load_folder("disturbances", load_disturbance)


def resolve_disturbance(name_or_path: str | Disturbance) -> Disturbance:
    """A registered disturbance id, a path to a disturbance TOML file, or a :class:`Disturbance` (:func:`~bench.scenarios.tables.resolve_item`)."""
    return resolve_item("disturbance", name_or_path, Disturbance, load_disturbance, registry.disturbances)
