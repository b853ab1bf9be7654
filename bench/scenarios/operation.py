"""Realistic operation as data: actuator limits and lag, measurement noise.

:class:`Actuators` (a scenario's or suite's ``[actuators]`` table, or a preset
under ``datasets/actuators/``) and :class:`Noise` (``[noise]``) are the
settings; what a run does with them (the rate-limited lag applied between
command and plant, the seeded measurement the controller sees) is
:mod:`bench.sim.actuators` and :mod:`bench.sim.noise`. Both default to ideal:
no limit, no lag, perfect measurement (the paper's setting).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from bench.errors import FieldProblem, ScenarioError
from bench.scenarios.tables import build, check_keys, data_dir, fail, read_toml

__all__ = ["ACTUATOR_COEFFICIENTS", "IDEAL", "Actuators", "Navigation", "Noise", "actuator_presets", "load_actuators",
           "parse_actuators", "parse_noise"]


_INF = math.inf


def _lim(unit: str, doc: str, default: float = _INF, check: str = "limit") -> Any:
    return field(default=default, metadata={"unit": unit, "check": check, "doc": doc})


@dataclass(frozen=True)
class Actuators:
    """Limits and lag of the two actuators; the defaults are ideal (no limit, no lag).

    Parsed strictly from a scenario's ``[actuators]`` table (or a preset under
    ``datasets/actuators/``) by :func:`bench.scenarios.operation.parse_actuators`.
    """

    tau_u_max: float = _lim("N", "largest |tau_u| the propeller delivers (inf: no limit)")
    tau_r_max: float = _lim("N m", "largest |tau_r| the rudder fins deliver (inf: no limit)")
    tau_u_rate_max: float = _lim("N/s", "largest |d tau_u / dt| (inf: no limit)")
    tau_r_rate_max: float = _lim("N m/s", "largest |d tau_r / dt| (inf: no limit)")
    lag_u: float = _lim("s", "time constant of the surge actuator's first-order lag (0: none)", 0.0, "nonnegative")
    lag_r: float = _lim("s", "time constant of the yaw actuator's first-order lag (0: none)", 0.0, "nonnegative")
    name: str = field(default="", metadata={"check": "str", "doc": "preset id, or empty"})

    def __post_init__(self) -> None:
        for f in fields(self):
            if f.name == "name":
                continue
            value = getattr(self, f.name)
            ok = isinstance(value, (int, float)) and not isinstance(value, bool) and not math.isnan(value)
            if f.metadata["check"] == "limit":
                ok = ok and value > 0
                expected = "a positive number or inf"
            else:
                ok = ok and math.isfinite(value) and value >= 0
                expected = "a non-negative number"
            if not ok:
                raise FieldProblem(f.name, value, f"{expected} ({f.metadata['unit']})")

    @property
    def is_ideal(self) -> bool:
        """No limit and no lag: the applied control is the commanded one."""
        return all(math.isinf(getattr(self, n)) for n in ("tau_u_max", "tau_r_max", "tau_u_rate_max",
                                                             "tau_r_rate_max")) and self.lag_u == 0 and self.lag_r == 0

    def coefficients(self) -> np.ndarray:
        """``(tau_u_max, tau_r_max, tau_u_rate_max, tau_r_rate_max, lag_u, lag_r)``, the ``*A`` of the kernels."""
        return np.array([getattr(self, n) for n in ACTUATOR_COEFFICIENTS], dtype=float)

    def as_dict(self) -> dict[str, Any]:
        """JSON-able: an infinite limit is ``None`` (no limit)."""
        out: dict[str, Any] = {}
        for f in fields(self):
            v = getattr(self, f.name)
            out[f.name] = None if isinstance(v, float) and math.isinf(v) else v
        return out

    @staticmethod
    def from_dict(d: Mapping[str, Any]) -> "Actuators":
        """Inverse of :meth:`as_dict` (``None`` is no limit)."""
        names = {f.name for f in fields(Actuators)}
        kw = {k: (_INF if v is None else v) for k, v in d.items() if k in names}
        return Actuators(**kw)


#: Names of :meth:`Actuators.coefficients`.
ACTUATOR_COEFFICIENTS = ("tau_u_max", "tau_r_max", "tau_u_rate_max", "tau_r_rate_max", "lag_u", "lag_r")

#: No limits, no lag.
IDEAL = Actuators(name="ideal")


def _std(unit: str, doc: str) -> Any:
    return field(default=0.0, metadata={"unit": unit, "check": "nonnegative", "doc": doc})


@dataclass(frozen=True)
class Navigation:
    """The navigation layer between the plant and the laws (issue 21; :mod:`bench.sim.navigation`).

    A ``[noise.navigation]`` table: the law's position is a filter's estimate (dead reckoning on the DVL's
    bottom track and the AHRS heading, fused with delayed acoustic fixes), its heading and yaw rate carry a
    per-run bias; the white noise of the DVL, AHRS and gyro is ``[noise]``'s ``std_u, std_v, std_psi, std_r``.
    All zero / off by default. Units in the metadata; docs/ocean.md gives each figure's source.
    """

    heading_bias_std: float = _std("rad", "standard deviation of the per-run AHRS heading bias")
    gyro_bias_std: float = _std("rad/s", "standard deviation of the per-run yaw-rate gyro bias")
    initial_std: float = _std("m", "standard deviation of the initial position error, per axis")
    fix_period: float = _std("s", "period of the acoustic position fixes (0: no fixes, dead reckoning only)")
    fix_std: float = _std("m", "standard deviation of a fix's error, per axis")
    fix_delay: float = _std("s", "age of a fix when it arrives (sound travel and processing)")
    outlier_share: float = _std("", "share of fixes that are outliers")
    outlier_std: float = _std("m", "standard deviation of an outlier's extra error, per axis")
    gate: float = field(default=3.0, metadata={"unit": "", "check": "positive", "doc": "innovation gate, in standard "
                                               "deviations of the innovation (a fix beyond it is rejected)"})
    process_noise: float = _std("m^2/s", "the filter's dead-reckoning error growth (variance per second)")

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
                raise FieldProblem(f.name, value, f"a non-negative number ({f.metadata['unit']})")
        if self.gate <= 0:
            raise FieldProblem("gate", self.gate, "a positive number")
        if self.outlier_share > 1:
            raise FieldProblem("outlier_share", self.outlier_share, "a share between 0 and 1")
        if self.fix_period > 0 and self.fix_std <= 0:
            raise FieldProblem("fix_std", self.fix_std, "a positive number (m) when fix_period > 0")

    def as_dict(self) -> dict[str, float]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


@dataclass(frozen=True)
class Noise:
    """Standard deviations of the measurement noise, per state; all zero by default (perfect measurement)."""

    std_x: float = _std("m", "position x")
    std_y: float = _std("m", "position y")
    std_psi: float = _std("rad", "heading")
    std_u: float = _std("m/s", "surge velocity")
    std_v: float = _std("m/s", "sway velocity")
    std_r: float = _std("rad/s", "yaw rate")
    #: The water track's (the velocity through the water, given only to a law that declares ``velocity =
    #: "water"``, :class:`bench.control.Information`): None, the default, takes ``std_u``, ``std_v``.
    std_u_water: float | None = field(default=None, metadata={
        "unit": "m/s", "check": "nonnegative", "doc": "surge velocity through the water (default std_u)"})
    std_v_water: float | None = field(default=None, metadata={
        "unit": "m/s", "check": "nonnegative", "doc": "sway velocity through the water (default std_v)"})
    #: The navigation layer (issue 21): None, the default, is none (the law sees the true state plus the noise).
    navigation: Navigation | None = field(default=None, metadata={"nested": True, "doc": "[noise.navigation]"})

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "navigation":
                if value is not None and not isinstance(value, Navigation):
                    raise FieldProblem("navigation", value, "a Navigation")
                continue
            if value is None and f.name in _WATER_STDS:
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
                raise FieldProblem(f.name, value, f"a non-negative number ({f.metadata['unit']})")

        if self.navigation is not None and (self.std_x or self.std_y):
            raise FieldProblem("std_x" if self.std_x else "std_y", self.std_x or self.std_y,
                               "0 with [noise.navigation] (the law's position is the navigation's estimate)")

    @property
    def is_zero(self) -> bool:
        return all(not getattr(self, f.name) for f in fields(self))

    def stds(self, velocity: str = "ground") -> np.ndarray:
        """Shape (6,), in the order of the state ``(x, y, psi, u, v, r)``; ``velocity="water"``: the water track's
        standard deviations in the slots of ``u, v`` (``std_u_water``, ``std_v_water``, else ``std_u``, ``std_v``)."""
        out = [getattr(self, name) for name in _STATE_STDS]
        if velocity == "water":
            out[3] = self.std_u if self.std_u_water is None else self.std_u_water
            out[4] = self.std_v if self.std_v_water is None else self.std_v_water
        return np.array(out, dtype=float)

    def as_dict(self) -> dict[str, float]:
        """JSON-able; the water track's entries only when set."""
        out = {f.name: getattr(self, f.name) for f in fields(self)
               if not (f.name in _WATER_STDS and getattr(self, f.name) is None) and f.name != "navigation"}
        if self.navigation is not None:
            out["navigation"] = self.navigation.as_dict()
        return out


_STATE_STDS = ("std_x", "std_y", "std_psi", "std_u", "std_v", "std_r")
_WATER_STDS = ("std_u_water", "std_v_water")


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
    table = dict(read_toml(path))
    check_keys(table, _PRESET_KEYS, where)
    for key in ("id", "title", "description"):
        if key in table and not isinstance(table[key], str):
            raise fail(where, key, table[key], "a string")
    name = table.get("id", path.stem)
    sources = table.get("sources", {})
    if not isinstance(sources, dict):
        raise fail(where, "sources", sources, "a table")
    names = [f.name for f in fields(Actuators) if f.name != "name"]
    for key, text in sources.items():
        if key not in names:
            raise ScenarioError(f"{where}: unknown key 'sources.{key}', expected one of: {', '.join(names)}")
        if not isinstance(text, str):
            raise fail(where, f"sources.{key}", text, "a string")
    if "actuators" not in table:
        raise ScenarioError(f"{where}: missing field 'actuators'")
    return build(Actuators, table["actuators"], where, "actuators.", name=name)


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
            raise fail(where, "actuators", value, f"a table, a .toml file or a preset id (one of: "
                        f"{', '.join(presets) or '(none)'}){hint}")
        return load_actuators(data_dir() / "actuators" / f"{value}.toml")
    if isinstance(value, dict):
        return build(Actuators, value, where, "actuators.")
    raise fail(where, "actuators", value, "a table, a .toml file or a preset id")


def parse_noise(value: Any, where: str) -> Noise:
    """A ``[noise]`` table of a scenario or suite (standard deviations per state), or absent (no noise)."""
    if value is None:
        return Noise()
    if isinstance(value, dict) and "navigation" in value:
        table = dict(value)
        nav = build(Navigation, table.pop("navigation"), where, "noise.navigation.")
        return build(Noise, table, where, "noise.", also=("navigation",), navigation=nav)
    return build(Noise, value, where, "noise.")
