"""Simulation settings and ``--scenario`` files.

:class:`SimSettings` says how a run is integrated, sampled, measured,
actuated and logged (a scenario's or suite's ``[simulation]`` table, with its
``[actuators]`` and ``[noise]``); :func:`load_scenario` reads a scenario file
(names of a case, a disturbance and a parameter set, and the settings);
:func:`run_duration` checks a run length against the control period.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from bench.errors import FieldProblem, ScenarioError
from bench.scenarios.operation import Actuators, Noise, parse_actuators, parse_noise
from bench.scenarios.references import Case
from bench.scenarios.tables import build, check_keys, fail, num, read_toml

__all__ = ["DEFAULT_LOG_RATE", "DEFAULT_PLANT", "ScenarioFile", "SimSettings", "default_log_rate", "load_scenario",
           "run_duration", "simulation_table"]

#: The plant a run uses when neither an option, a scenario file nor a suite names one.
DEFAULT_PLANT = "remus-3dof"


#: Hz: the trace sample rate when none is given, unless the control period is slower (see :func:`default_log_rate`).
DEFAULT_LOG_RATE = 100.0


def default_log_rate(control_period: float) -> float:
    """The default trace rate (Hz): the fastest up to 100 Hz whose period is a whole number of control periods.

    ``1 / (T_c ceil(1 / (100 Hz T_c)))``: 100 Hz when ``T_c`` divides 10 ms
    (the paper's 1 ms), ``1 / T_c`` when the control is slower than 100 Hz (20 Hz
    for ``T_c = 0.05 s``): ``min(100 Hz, 1 / T_c)`` in both cases; 83.3 Hz for
    ``T_c = 3 ms``, where 100 Hz is not a multiple of the control period.
    """
    return 1.0 / (control_period * max(1, math.ceil(1.0 / (DEFAULT_LOG_RATE * control_period) - 1e-9)))


@dataclass(frozen=True)
class SimSettings:
    """How a run is integrated, sampled, measured, actuated and logged.

    ``actuators`` and ``noise`` come from a scenario's ``[actuators]`` and
    ``[noise]`` tables (not from ``[simulation]``); their defaults are ideal
    (no limits, no lag, perfect measurement). See :mod:`bench.sim.actuators` and
    :mod:`bench.sim.noise` for the semantics a harness gives them.
    """

    dt: float = num("s", 0.001, "positive", "plant RK4 step")
    control_period: float = num("s", 0.001, "positive", "controller sample period (zero-order hold)")
    log_rate: float | None = num("Hz", None, "positive", "trace sample rate; when omitted, the fastest rate up to "
                                 "100 Hz whose period is a whole number of control periods (min(100 Hz, 1/T_c) "
                                 "when T_c divides 10 ms or exceeds it)")
    duration: float | None = num("s", None, "positive", "run length; the case's when omitted")
    error_bound: float = num("m", 100.0, "positive", "position error beyond which a run is 'diverged'")
    seed: int = field(default=0, metadata={"check": "int", "doc": "seed of the run's random draws"})
    actuators: Actuators = field(default_factory=Actuators,
                                 metadata={"nested": True, "doc": "actuator limits and lag, [actuators]"})
    noise: Noise = field(default_factory=Noise, metadata={"nested": True, "doc": "measurement noise, [noise]"})

    def __post_init__(self) -> None:
        self.substeps  # validate  # noqa: B018
        self.log_every  # noqa: B018
        if not isinstance(self.actuators, Actuators):
            raise FieldProblem("actuators", self.actuators, "an Actuators")
        if not isinstance(self.noise, Noise):
            raise FieldProblem("noise", self.noise, "a Noise")

    @property
    def ideal(self) -> bool:
        """Ideal actuators and perfect measurement (the paper's setting)."""
        return self.actuators.is_ideal and self.noise.is_zero

    @property
    def substeps(self) -> int:
        """Plant steps per control period."""
        n = round(self.control_period / self.dt)
        if n < 1 or abs(n * self.dt - self.control_period) > 1e-9 * max(1.0, self.control_period):
            raise FieldProblem("control_period", self.control_period, f"a multiple of dt = {self.dt!r} s")
        return n

    @property
    def rate(self) -> float:
        """The trace sample rate (Hz): :attr:`log_rate`, or when it is None the default of :func:`default_log_rate`."""
        return self.log_rate if self.log_rate is not None else default_log_rate(self.control_period)

    @property
    def log_every(self) -> int:
        """Control periods per logged sample."""
        if self.log_rate is None:
            return max(1, math.ceil(1.0 / (DEFAULT_LOG_RATE * self.control_period) - 1e-9))
        ratio = 1.0 / (self.log_rate * self.control_period)
        n = round(ratio)
        if n < 1 or abs(n - ratio) > 1e-6:
            raise FieldProblem(
                "log_rate", self.log_rate, f"a rate whose period is a multiple of control_period = {self.control_period!r} s"
            )
        return n

    def as_dict(self) -> dict[str, Any]:
        """JSON-able, logged with every run (``actuators`` and ``noise`` as tables)."""
        out = {f.name: getattr(self, f.name) for f in fields(self)}
        out["log_rate"] = self.rate  # the rate the trace has, given or default
        out["actuators"] = self.actuators.as_dict()
        out["noise"] = self.noise.as_dict()
        return out


def simulation_table(table: dict, where: str) -> SimSettings:
    """``[simulation]`` with the file's ``[actuators]`` and ``[noise]``."""
    return build(SimSettings, table.get("simulation", {}), where, "simulation.",
                  actuators=parse_actuators(table.get("actuators"), where),
                  noise=parse_noise(table.get("noise"), where))


@dataclass(frozen=True)
class ScenarioFile:
    """A ``--scenario`` file: names of a case and disturbance, and simulation settings."""

    case: str | None = None
    disturbance: str | None = None
    params: str | None = None
    simulation: SimSettings = field(default_factory=SimSettings)
    plant: str | None = None  #: registered plant (``bench list plants``); default remus-3dof
    actuators_given: bool = False  #: the file has an ``actuators`` entry (it then overrides a suite's)
    noise_given: bool = False  #: the file has a ``[noise]`` table


_SCENARIO_KEYS = ("actuators", "case", "disturbance", "noise", "params", "plant", "simulation")


def load_scenario(path: str | Path) -> ScenarioFile:
    """Read a scenario file: optional ``case``, ``disturbance``, ``params``, a ``[simulation]`` table,
    an ``[actuators]`` table (or ``actuators = "<preset id>"``) and a ``[noise]`` table."""
    path = Path(path)
    table = dict(read_toml(path))
    where = str(path)
    check_keys(table, _SCENARIO_KEYS, where)
    for key in ("case", "disturbance", "params", "plant"):
        if key in table and (not isinstance(table[key], str) or not table[key]):
            raise fail(where, key, table[key], "a registered name (string)")
    sim = simulation_table(table, where)
    return ScenarioFile(table.get("case"), table.get("disturbance"), table.get("params"), sim, table.get("plant"),
                        "actuators" in table, "noise" in table)


def run_duration(case: Case, settings: SimSettings) -> float:
    """The run length of ``case`` under ``settings`` (s), checked to be a whole number (at least one) of control
    periods: a shorter run is a one-line :class:`ScenarioError` (``bench run`` and :func:`bench.run` both pass here).
    """
    duration = settings.duration if settings.duration is not None else case.duration
    if not duration >= settings.control_period * (1.0 - 1e-9):  # a run of no control step measures nothing
        raise ScenarioError(f"case '{case.id}': duration: found {duration!r} s, expected at least one control period "
                            f"({settings.control_period!r} s)")
    n = round(duration / settings.control_period)
    if abs(n * settings.control_period - duration) > 1e-9 * max(duration, 1.0):
        raise ScenarioError(f"case '{case.id}': duration {duration!r} s is not a multiple of the control period "
                            f"{settings.control_period!r} s")
    return duration
