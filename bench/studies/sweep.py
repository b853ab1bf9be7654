"""``bench sweep``: a seeded Monte Carlo robustness study described by a TOML file.

A sweep (``datasets/sweeps/<id>.toml``, see ``datasets/sweeps/example.toml``)
runs every listed controller on ``replicates`` random draws of every listed
case x disturbance. A draw perturbs

* the plant: each listed coefficient of the sweep's plant (``--plant``; by
  default the plant's hydrodynamic ones, its parameter class's
  ``HYDRODYNAMIC``: on ``remus-3dof`` ``X_u, Y_v, N_r, X_udot, Y_vdot,
  N_rdot``, on ``remus-prestero`` the cross-flow drag, added mass and lift
  terms ``X_uu, Y_vv, N_rr, X_udot, Y_vdot, N_rdot, Y_uv, N_uv, Y_ur, N_ur``)
  multiplied by a factor uniform in ``[1 - spread, 1 + spread]`` (the
  parameter set's ``scaled``); the controllers keep their nominal model
  (``model``: default each law's own, the paper's Table 1; a parameter set or
  ``"PLANT:SET"`` as in a suite), so this is model uncertainty;
* the disturbance: each channel's amplitudes (``bias``, ``cos_amplitude``,
  ``sin_amplitude``, ``pulse_amplitude``) multiplied by a factor uniform in
  ``[1 - amplitude_spread, 1 + amplitude_spread]`` and its ``phase`` shifted by
  a uniform draw in ``[-phase_spread, phase_spread]`` (rad); an ocean current's
  speed and Gauss-Markov spread by the first channel's factor (its direction is
  the scenario's: ``current-0.3`` crosses the first leg), and each replicate
  meets its own realisation of a varying current (keyed by replicate as the
  measurement noise is);
* the initial state: a normal offset with standard deviations ``sigma``
  (m, m, rad, m/s, m/s, rad/s).

Seeds: the draw of ``(case, disturbance, replicate)`` comes from
``numpy.random.SeedSequence(seed, spawn_key=(h(sweep id), h(case), h(disturbance),
replicate))`` with ``h`` a stable hash of the name, *not* from the controller:
every controller meets exactly the same draws (common random numbers), and a
draw does not depend on which chunk, process or machine computes it.

Output (``--out``, default ``build/sweeps/<id>``): one Parquet file per chunk
(``chunks/<controller>/chunk-NNNNN.parquet``, written atomically, stamped with
a fingerprint of everything that defines it), assembled into ``runs.parquet``
(tidy: one row per run, identity, draws and the metrics of
:func:`bench.analysis.metrics.run_metrics`, computed online by the engine, and the whole-mission
columns of :mod:`bench.analysis.path`, computed from each run's trace, which is then dropped (runs
are simulated in sub-batches of at most :data:`TRACE_BATCH` with their traces): no traces are
kept unless ``--keep-traces N``, which keeps those of replicates ``0 .. N-1``
under ``traces/``), and ``reports/sweep.md`` (``--reports-dir``): per controller
x case the median, 95th percentile and worst of each reported metric over the
runs that finished, and the failure rate (status other than ``ok``). A sweep
that is interrupted resumes from the chunks already written.

Executors: ``local`` (default) runs chunks on ``--workers`` processes (default:
the local cores); ``dask`` submits them to an existing dask.distributed
cluster (``--scheduler ADDRESS``). Workers only compute; the client writes.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import sys
import threading
import time
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from bench import registry
from bench.logs.atomic import atomic_path
from bench.analysis.metrics import TABLE_METRIC_COLUMNS
from bench.analysis.path import config_current, mission_metrics
from bench.errors import FieldProblem, ScenarioError
from bench.scenarios.disturbances import Disturbance, resolve_disturbance
from bench.scenarios.references import Case, resolve_case
from bench.scenarios.settings import SimSettings
from bench.scenarios.tables import build, check_keys, data_dir, num, read_toml
from bench.plants.remus import RemusParams

__all__ = [
    "Draw",
    "PipeProgress",
    "Variant",
    "SweepSpec",
    "draw",
    "executor_for",
    "load_sweep",
    "parse_sweep",
    "resolve_variants",
    "variant_gains_path",
    "variant_class",
    "run_chunk",
    "run_sweep",
    "summary_table",
]

HYDRODYNAMIC = RemusParams.HYDRODYNAMIC  #: the paper plant's default dispersion (each plant has its own)
DEFAULT_REPORT_METRICS = ("ss_rms_error", "max_error", "settling_time")
DEFAULT_OUT = Path("build/sweeps")
FORMAT_VERSION = 2  #: 2: the whole-mission columns of bench.analysis.path (chunks of format 1 are recomputed)


# ---------------------------------------------------------------------------
# the sweep file
# ---------------------------------------------------------------------------
def _names(name: str, value: Any, allow_empty: bool = False) -> None:
    ok = isinstance(value, (list, tuple)) and all(isinstance(v, str) and v for v in value)
    ok = ok and (allow_empty or len(value) > 0) and len(set(value)) == len(value)
    if not ok:
        raise FieldProblem(name, value, "a list of distinct names" + ("" if allow_empty else " (at least one)"))


@dataclass(frozen=True)
class PlantDispersion:
    """Each listed coefficient times ``U[1 - spread, 1 + spread]``.

    ``coefficients``: names of the sweep plant's parameters; ``None`` (not
    given) is the plant's own default, its parameter class's ``HYDRODYNAMIC``,
    resolved (and any list checked against the plant) by :func:`parse_sweep`.
    """

    coefficients: tuple[str, ...] | None = None
    spread: float = num("", 0.2, "nonnegative", "relative half-width of the uniform factor")

    def __post_init__(self) -> None:
        if self.coefficients is not None:
            _names("coefficients", self.coefficients, allow_empty=True)
            object.__setattr__(self, "coefficients", tuple(self.coefficients))
        if self.spread >= 1.0:
            raise FieldProblem("spread", self.spread, "a number in [0, 1) (a factor must stay positive)")


def plant_coefficients(params: Any) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """``(every coefficient name, the default dispersed ones)`` of a plant's parameter set."""
    known = tuple(params.units())
    default = tuple(getattr(type(params), "HYDRODYNAMIC", known))
    return known, default


@dataclass(frozen=True)
class DisturbanceDispersion:
    """Each channel's amplitudes times ``U[1 - amplitude_spread, 1 + amplitude_spread]``, phase ``+ U[-s, s]``."""

    amplitude_spread: float = num("", 0.0, "nonnegative", "relative half-width of the amplitude factor")
    phase_spread: float = num("rad", 0.0, "nonnegative", "half-width of the phase shift")


@dataclass(frozen=True)
class InitialDispersion:
    """Normal offsets of the initial state, standard deviations per state."""

    sigma: tuple[float, ...] = (0.0,) * 6

    def __post_init__(self) -> None:
        v = self.sigma
        ok = isinstance(v, (list, tuple)) and len(v) == 6 and all(
            isinstance(s, (int, float)) and not isinstance(s, bool) and math.isfinite(s) and s >= 0 for s in v)
        if not ok:
            raise FieldProblem("sigma", v, "a list of 6 non-negative numbers (m, m, rad, m/s, m/s, rad/s)")
        object.__setattr__(self, "sigma", tuple(float(s) for s in v))


@dataclass(frozen=True)
class MetricOptions:
    band: float = num("m", 0.05, "positive", "settling band")
    ss_window: float = num("s", 10.0, "positive", "steady-state window")
    tube: float = num("m", 1.0, "positive", "tube of the whole-mission columns' acquisition (bench.analysis.path)")


@dataclass(frozen=True)
class ReportOptions:
    metrics: tuple[str, ...] = DEFAULT_REPORT_METRICS
    file: str = field(default="", metadata={"check": "str", "doc": "summary file name in --reports-dir; "
                                                                   "default sweep-<id>.md"})

    def __post_init__(self) -> None:
        if self.file and (not self.file.endswith(".md") or "/" in self.file or "\\" in self.file
                          or self.file.startswith(".")):
            raise FieldProblem("file", self.file, "a file name ending in .md (no folders)")
        _names("metrics", self.metrics)
        if any(m not in TABLE_METRIC_COLUMNS for m in self.metrics):
            raise FieldProblem("metrics", list(self.metrics), f"names among: {', '.join(TABLE_METRIC_COLUMNS)}")
        object.__setattr__(self, "metrics", tuple(self.metrics))


@dataclass(frozen=True)
class Variant:
    """A law under a name of its own: ``base@label`` with the gains of a gains file (``smc@tuned``).

    A plain registered name is the variant of itself with its default gains
    (``gains_file`` empty, no overrides).
    """

    name: str  #: what the runs are labelled (``smc@tuned``)
    base: str  #: the registered law (``smc``)
    gains_file: str = ""  #: the gains file (``bench tune`` writes them), empty for the defaults
    overrides: tuple[tuple[str, float], ...] = ()  #: gain name -> value, from the file

    def build(self, cls=None, model=None):
        """The law with these gains (on ``model``, default its own), labelled :attr:`name`."""
        cls = cls or registry.controllers.get(self.base)
        ctrl = cls(**dict(self.overrides)) if model is None else cls(model=model, **dict(self.overrides))
        if self.name != self.base:
            ctrl.name = self.name  # the runs carry the variant's name
        return ctrl


def variant_class(cls: type, name: str) -> type:
    """A subclass of the law ``cls`` whose runs carry ``name`` (``smc@tuned``); everything else is ``cls``'s."""
    return type(cls.__name__, (cls,), {"name": name, "__module__": cls.__module__, "__qualname__": cls.__qualname__,
                                       "__doc__": cls.__doc__})


def resolve_variants(names, table: dict[str, str], where: str) -> tuple[Variant, ...]:
    """Each name of ``names`` as a :class:`Variant`; ``base@label`` names need a gains file in ``table``.

    ``table`` maps a variant name to a gains file whose ``controller`` is the
    base; an unknown law, a missing or mismatched file or an unknown gain is a
    one-line :class:`ScenarioError` naming ``where``.
    """
    from bench.scenarios.gains import gain_overrides, load_gains

    for name, path in table.items():
        if "@" not in name or not isinstance(path, str) or not path:
            raise ScenarioError(f"{where}: field 'variants.{name}': found {path!r}, expected a name 'law@label' "
                                "mapped to a gains file path")
        if name not in names:
            raise ScenarioError(f"{where}: field 'variants.{name}': not among the controllers ({', '.join(names)})")
    out = []
    for name in names:
        base, _, label = name.partition("@")
        try:
            cls = registry.controllers.get(base)
        except LookupError as exc:
            raise ScenarioError(f"{where}: field 'controllers': found {name!r}, expected a registered controller "
                                f"({exc})") from None
        if not label:
            out.append(Variant(name, base))
            continue
        if name not in table:
            raise ScenarioError(f"{where}: field 'variants': missing {name!r}, expected a gains file for it "
                                f"(variants.\"{name}\" = \"path/to/gains.toml\")")
        path = variant_gains_path(table[name], where)
        try:
            file_law, values = load_gains(path)
            if file_law != base:
                raise ScenarioError(f"gains file {table[name]}: names controller '{file_law}', expected '{base}'")
            overrides = gain_overrides(cls, values, f"gains file {table[name]}")
        except ValueError as exc:
            raise ScenarioError(f"{where}: field 'variants.{name}': {exc}") from None
        out.append(Variant(name, base, path.as_posix(), tuple(sorted(overrides.items()))))
    return tuple(out)


def variant_gains_path(value: str, where: str = "") -> Path:
    """A variant's gains file as a path, resolved as a suite's gains entry is (an id of ``datasets/gains/``, a
    path from the current folder, ``datasets/...`` from the data folder), then from the folder of the file
    ``where`` that names it; the value as given when none exists (its error then names it)."""
    from bench.scenarios.suites import gains_file_path

    path = gains_file_path(value)
    if path.is_file() or path.is_absolute():
        return path
    beside = Path(where).parent / value if where else None
    return beside if beside is not None and Path(where).is_file() and beside.is_file() else path


@dataclass(frozen=True)
class SweepFile:
    """The top level of a sweep TOML file (names, not yet resolved)."""

    id: str = field(metadata={"check": "str"})
    title: str = field(default="", metadata={"check": "str"})
    description: str = field(default="", metadata={"check": "str"})
    controllers: tuple[str, ...] = ("smc",)
    cases: tuple[str, ...] = ("line", "offset-line", "circle")
    disturbances: tuple[str, ...] = ("none",)
    params: str = field(default="paper", metadata={"check": "str"})
    #: the laws' nominal model: "" (each law's default, the paper's Table 1), a parameter set of the plant,
    #: or "PLANT:SET" (:func:`bench.scenarios.suites.resolve_model`)
    model: str = field(default="", metadata={"check": "str"})
    replicates: int = field(default=10, metadata={"check": "int"})
    seed: int = field(default=0, metadata={"check": "int"})
    chunk_size: int = field(default=500, metadata={"check": "int"})

    def __post_init__(self) -> None:
        for name in ("controllers", "cases", "disturbances"):
            _names(name, getattr(self, name))
            object.__setattr__(self, name, tuple(getattr(self, name)))
        if self.replicates < 1:
            raise FieldProblem("replicates", self.replicates, "a positive integer")
        if self.chunk_size < 1:
            raise FieldProblem("chunk_size", self.chunk_size, "a positive integer")
        if not self.id or any(c in self.id for c in "/\\ ") or self.id.startswith("."):
            raise FieldProblem("id", self.id, "a name without spaces or slashes")


@dataclass(frozen=True)
class SweepSpec:
    """A resolved sweep: everything a worker needs, picklable."""

    id: str
    title: str
    description: str
    source: str
    controllers: tuple[str, ...]
    cases: tuple[Case, ...]
    disturbances: tuple[Disturbance, ...]
    params: Any  #: the plant's parameter set (:class:`bench.plants.remus.RemusParams` on remus-3dof)
    replicates: int
    seed: int
    chunk_size: int
    simulation: SimSettings
    plant: PlantDispersion
    disturbance: DisturbanceDispersion
    initial_state: InitialDispersion
    metrics: MetricOptions
    report: ReportOptions
    plant_id: str = "remus-3dof"  #: the registered plant (``--plant``); ``params`` is one of its sets
    #: the laws by run name (``smc``, ``smc@tuned``); empty: each controller with its defaults
    variants: tuple[Variant, ...] = ()
    model: Any = None  #: the laws' nominal model (a parameter set); None: each law's default

    def variant(self, controller: str) -> Variant:
        """The :class:`Variant` a controller name of this sweep runs as."""
        for v in self.variants:
            if v.name == controller:
                return v
        return Variant(controller, controller)

    @property
    def duration(self) -> float:
        """The longest run (s): the settings' duration, else the longest case's."""
        return self.simulation.duration if self.simulation.duration is not None else \
            max(c.duration for c in self.cases)

    def case_duration(self, index: int) -> float:
        """The run length of case ``index`` (s): the settings' duration, else the case's own."""
        return self.simulation.duration if self.simulation.duration is not None else self.cases[index].duration

    def cells(self) -> list[tuple[int, int, int]]:
        """``(case index, disturbance index, replicate)`` of every run of one controller, in order."""
        return [(c, d, r) for c in range(len(self.cases)) for d in range(len(self.disturbances))
                for r in range(self.replicates)]

    def runs_per_controller(self) -> int:
        return len(self.cases) * len(self.disturbances) * self.replicates

    def fingerprint(self, controller: str) -> str:
        """What defines a controller's chunks: change any of it and they are recomputed."""
        var = self.variant(controller)
        ident = {
            "format": FORMAT_VERSION, "id": self.id, "controller": controller,
            "config": _controller_config(var, self.model),
            "cases": [c.as_dict() for c in self.cases], "disturbances": [d.as_dict() for d in self.disturbances],
            "params": self.params.as_dict(), "replicates": self.replicates, "seed": self.seed,
            "chunk_size": self.chunk_size, "simulation": self.simulation.as_dict(), "plant": asdict(self.plant),
            "disturbance": asdict(self.disturbance), "initial_state": asdict(self.initial_state),
            "metrics": asdict(self.metrics),
        }
        if self.plant_id != "remus-3dof":  # the default plant leaves the fingerprints of existing chunks as they were
            ident["plant_id"] = self.plant_id
        return hashlib.sha256(json.dumps(ident, sort_keys=True, default=str).encode()).hexdigest()[:24]


def _controller_config(variant: Variant, model=None) -> dict[str, Any]:
    """What defines a law's runs: its class, gains, model and the source of its module (a code change reruns)."""
    import inspect

    ctrl = variant.build(model=model)
    config = ctrl.config()
    try:
        source = hashlib.sha256(Path(inspect.getsourcefile(type(ctrl)) or "").read_bytes()).hexdigest()[:16]
    except (OSError, TypeError):
        source = ""
    return {"class": config.get("class"), "gains": config.get("gains"), "model": config.get("model"),
            "source": source}


_TOP_KEYS = {f.name for f in fields(SweepFile)}
_TABLES = {"simulation": SimSettings, "plant": PlantDispersion, "disturbance": DisturbanceDispersion,
           "initial_state": InitialDispersion, "metrics": MetricOptions, "report": ReportOptions}


def sweep_path(name_or_path: str | Path) -> Path:
    """A path to a sweep TOML file, or the id of one in ``datasets/sweeps/``."""
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        return p
    path = data_dir() / "sweeps" / f"{name_or_path}.toml"
    if not path.is_file():
        from bench.registry import UnknownNameError

        raise UnknownNameError("sweep", str(name_or_path), sorted(q.stem for q in (data_dir() / "sweeps").glob("*.toml")))
    return path


def load_sweep(name_or_path: str | Path, plant: str | None = None) -> SweepSpec:
    """Read, validate and resolve a sweep file; raises :class:`ScenarioError` (one line) on bad input.

    ``plant``: the registered plant (``--plant``; default remus-3dof) whose
    parameter set the file's ``params`` names.
    """
    path = sweep_path(name_or_path)
    table = dict(read_toml(path))
    table.setdefault("id", path.stem)
    return parse_sweep(table, str(path), plant)


def parse_sweep(table: dict[str, Any], where: str, plant: str | None = None) -> SweepSpec:
    """A sweep from its table (a sweep file's contents, or a leaderboard's per suite); ``where`` names it,
    ``plant`` the registered plant (default remus-3dof) whose parameter set the table's ``params`` names."""
    table = dict(table)
    variant_table = table.pop("variants", {})
    if not isinstance(variant_table, dict):
        raise ScenarioError(f"{where}: field 'variants': found {variant_table!r}, expected a table "
                            "(\"law@label\" = \"gains file\")")
    top = {k: v for k, v in table.items() if k not in _TABLES}
    check_keys(top, _TOP_KEYS | set(_TABLES), where)
    head = build(SweepFile, top, where)
    parts = {name: build(cls, table.get(name, {}), where, f"{name}.") for name, cls in _TABLES.items()}

    def resolve(kind: str, names, resolver, expected: str):
        out = []
        for n in names:
            try:
                out.append(resolver(n))
            except LookupError as exc:
                raise ScenarioError(f"{where}: field '{kind}': found {n!r}, expected {expected} ({exc})") from None
        return tuple(out)

    variants = resolve_variants(head.controllers, variant_table, where)
    cases = resolve("cases", head.cases, resolve_case, "a registered case or a case TOML file")
    disturbances = resolve("disturbances", head.disturbances, resolve_disturbance,
                           "a registered disturbance or a disturbance TOML file")
    for label, items in (("cases", cases), ("disturbances", disturbances)):
        ids = [i.id for i in items]
        if len(set(ids)) != len(ids):
            raise ScenarioError(f"{where}: field '{label}': found ids {ids}, expected distinct ids")
    plant_obj = registry.plants.get(plant or "remus-3dof")
    try:
        params = plant_obj.params(head.params)
    except LookupError as exc:
        raise ScenarioError(f"{where}: field 'params': found {head.params!r}, expected a parameter set ({exc})") \
            from None
    model = None
    if head.model:
        from bench.scenarios.suites import resolve_model

        try:
            model = resolve_model(head.model, plant_obj)
        except LookupError as exc:
            raise ScenarioError(f"{where}: field 'model': found {head.model!r}, expected a parameter set of "
                                f"'{plant_obj.name}' or 'PLANT:SET' ({exc})") from None
    known, default = plant_coefficients(params)  # the dispersion names coefficients of *this* plant
    dispersion = parts["plant"]
    if dispersion.coefficients is None:
        dispersion = replace(dispersion, coefficients=default)
    unknown = [c for c in dispersion.coefficients if c not in known]
    if unknown:
        raise ScenarioError(f"{where}: field 'plant.coefficients': found {list(dispersion.coefficients)!r}, "
                            f"expected names among the coefficients of plant '{plant_obj.name}': "
                            f"{', '.join(known)} (or leave it out: its default, {', '.join(default)})")
    sim = parts["simulation"]
    # without a [simulation] duration each case runs its own length (the missions: 80-180 s); chunks never mix two
    durations = [sim.duration] if sim.duration is not None else sorted({c.duration for c in cases})
    for duration in durations:
        n = round(duration / sim.control_period)
        if abs(n * sim.control_period - duration) > 1e-9 * max(duration, 1.0):
            field_name = "simulation.duration" if sim.duration is not None else "cases"
            raise ScenarioError(f"{where}: field '{field_name}': found a duration of {duration!r} s, "
                                f"expected a multiple of control_period = {sim.control_period!r} s")
    if parts["metrics"].ss_window > min(durations):
        raise ScenarioError(f"{where}: field 'metrics.ss_window': found {parts['metrics'].ss_window!r}, "
                            f"expected at most the duration ({min(durations)!r} s)")
    return SweepSpec(id=head.id, title=head.title, description=head.description, source=where,
                     controllers=head.controllers, cases=cases, disturbances=disturbances, params=params,
                     replicates=head.replicates, seed=head.seed, chunk_size=head.chunk_size, simulation=sim,
                     plant=dispersion, disturbance=parts["disturbance"], initial_state=parts["initial_state"],
                     metrics=parts["metrics"], report=parts["report"], plant_id=plant_obj.name,
                     variants=variants, model=model)


# ---------------------------------------------------------------------------
# draws (common random numbers)
# ---------------------------------------------------------------------------
def _key(name: str) -> int:
    """A stable 63-bit integer for a name (Python's hash() is salted per process)."""
    return int.from_bytes(hashlib.sha256(name.encode()).digest()[:8], "little") >> 1


@dataclass(frozen=True)
class Draw:
    """One random draw: what a run of ``(case, disturbance, replicate)`` is perturbed by."""

    plant_factors: dict[str, float]  #: coefficient -> factor
    amplitude_factors: tuple[float, float]  #: d_1, d_2
    phase_shifts: tuple[float, float]  #: d_1, d_2 (rad)
    initial_offset: tuple[float, ...]  #: (6,) added to the case's initial state

    def columns(self) -> dict[str, float]:
        out = {f"factor_{k}": v for k, v in self.plant_factors.items()}
        out |= {"d1_amplitude_factor": self.amplitude_factors[0], "d2_amplitude_factor": self.amplitude_factors[1],
                "d1_phase_shift": self.phase_shifts[0], "d2_phase_shift": self.phase_shifts[1]}
        out |= {f"dx0_{s}": v for s, v in zip(("x", "y", "psi", "u", "v", "r"), self.initial_offset)}
        return out


def draw(spec: SweepSpec, case_id: str, disturbance_id: str, replicate: int) -> Draw:
    """The draw of one run; a pure function of the sweep, the names and the replicate (never the controller).

    The stream is consumed in a fixed order whatever the spreads (zero spreads
    still draw), so changing one dispersion does not move the others' draws.
    """
    seq = np.random.SeedSequence(spec.seed, spawn_key=(_key(spec.id), _key(case_id), _key(disturbance_id),
                                                       int(replicate)))
    rng = np.random.default_rng(seq)
    u_plant = rng.uniform(-1.0, 1.0, len(spec.plant.coefficients))
    u_amp = rng.uniform(-1.0, 1.0, 2)
    u_phase = rng.uniform(-1.0, 1.0, 2)
    n_init = rng.standard_normal(6)
    factors = {c: float(1.0 + spec.plant.spread * u) for c, u in zip(spec.plant.coefficients, u_plant)}
    amp = tuple(float(1.0 + spec.disturbance.amplitude_spread * u) for u in u_amp)
    phase = tuple(float(spec.disturbance.phase_spread * u) for u in u_phase)
    offset = tuple(float(s * n) for s, n in zip(spec.initial_state.sigma, n_init))
    return Draw(factors, amp, phase, offset)  # type: ignore[arg-type]


def _perturbed_disturbance(d: Disturbance, dr: Draw) -> Disturbance:
    def channel(ch, a, ph):
        return replace(ch, bias=ch.bias * a, cos_amplitude=ch.cos_amplitude * a, sin_amplitude=ch.sin_amplitude * a,
                       pulse_amplitude=ch.pulse_amplitude * a, phase=ch.phase + ph)

    current = d.current
    if current is not None:  # the current's strength by the first channel's factor; its direction is the scenario's
        a = dr.amplitude_factors[0]
        current = replace(current, speed=current.speed * a, gm_std=current.gm_std * a)
    return replace(d, d_1=channel(d.d_1, dr.amplitude_factors[0], dr.phase_shifts[0]),
                   d_2=channel(d.d_2, dr.amplitude_factors[1], dr.phase_shifts[1]), current=current)


# ---------------------------------------------------------------------------
# chunks: what a worker computes
# ---------------------------------------------------------------------------
@dataclass(frozen=True)
class ChunkJob:
    spec: SweepSpec
    controller: str
    index: int  #: chunk number within the controller
    cells: tuple[tuple[int, int, int], ...]
    keep_traces: int = 0  #: trace replicates < keep_traces
    engine: str = "auto"
    #: the controller class, pickled by reference: a worker imports its module only, not every plugin
    cls: Any = None


@dataclass
class ChunkResult:
    controller: str
    index: int
    rows: list[dict[str, Any]]
    traced: list[Any]  #: RunResults with traces (replicate < keep_traces)
    replicates: list[int]  #: of the traced runs
    wall: float


_LOCAL = threading.local()


def _controller(name: str, cls=None, variant: Variant | None = None, model=None):
    """One instance per thread, controller and model (the LQR caches its designs on the instance)."""
    cache = getattr(_LOCAL, "controllers", None)
    if cache is None:
        cache = _LOCAL.controllers = {}
    key = (name, variant, model)
    if key not in cache:
        if len(cache) >= 64:  # a tuning builds a variant per trial: keep the worker's memory bounded
            cache.pop(next(iter(cache)))
        cache[key] = (variant or Variant(name, name)).build(cls, model)
    return cache[key]


#: The most runs simulated at once with their traces in a chunk (the whole-mission metrics read the trace).
TRACE_BATCH = 64


def run_chunk(job: ChunkJob) -> ChunkResult:
    """Simulate one chunk (metrics only, on the calling thread); runs on a worker."""
    from bench.sim.harness import simulate_batch

    t0 = time.perf_counter()
    spec = job.spec
    ctrl = _controller(job.controller, job.cls, job.spec.variant(job.controller), spec.model)
    plant = registry.plants.get(spec.plant_id)
    cases, dists, params, x0, draws = [], [], [], [], []
    for ci, di, rep in job.cells:
        case, dist = spec.cases[ci], spec.disturbances[di]
        dr = draw(spec, case.id, dist.id, rep)
        cases.append(case)
        dists.append(_perturbed_disturbance(dist, dr))
        params.append(spec.params.scaled(**dr.plant_factors) if dr.plant_factors else spec.params)
        x0.append(np.asarray(case.initial_state, dtype=float) + np.asarray(dr.initial_offset))
        draws.append(dr)
    X0 = np.stack(x0, axis=1)
    options = dict(engine=job.engine, threads=1, metrics=True, band=spec.metrics.band,
                   ss_window=spec.metrics.ss_window)
    traced_idx = [k for k, (_, _, rep) in enumerate(job.cells) if rep < job.keep_traces]
    rest_idx = [k for k in range(len(job.cells)) if k not in set(traced_idx)]
    results: list[Any] = [None] * len(job.cells)
    # the whole-mission columns (bench.analysis.path) are computed from each run's trace: the runs not kept are
    # simulated in sub-batches of at most TRACE_BATCH (bounded memory) and their traces dropped after
    groups = [(rest_idx[i:i + TRACE_BATCH], False) for i in range(0, len(rest_idx), TRACE_BATCH)]
    for idx, keep in (*groups, (traced_idx, True)):
        if not idx:
            continue
        # each replicate meets its own noise and varying current (keyed by seed, case, disturbance, replicate),
        # the same for every law: common random numbers (without noise or a varying current nothing is drawn)
        noise = [job.cells[k][2] for k in idx]
        out = simulate_batch(ctrl, [cases[k] for k in idx], [dists[k] for k in idx], [params[k] for k in idx],
                             spec.simulation, X0[:, idx], keep_trace=True, plant=plant, noise_replicates=noise,
                             **options)
        for k, r in zip(idx, out):
            r.metrics |= mission_metrics(r.trace, r.config["settings"]["duration"],
                                         spec.metrics.tube, config_current(r.config))
            if not keep:
                r.trace = {}
            results[k] = r
    rows = []
    for (ci, di, rep), r, dr in zip(job.cells, results, draws):
        row = {"sweep": spec.id, "controller": job.controller, "case": spec.cases[ci].id,
               "disturbance": spec.disturbances[di].id, "replicate": rep, "status": r.status,
               "message": r.message, "t_end": r.t_end}
        row |= {k: r.metrics[k] for k in TABLE_METRIC_COLUMNS}
        row |= dr.columns()
        rows.append(row)
    return ChunkResult(job.controller, job.index, rows, [results[k] for k in traced_idx],
                       [job.cells[k][2] for k in traced_idx], time.perf_counter() - t0)


# ---------------------------------------------------------------------------
# the client: plan, resume, execute, write
# ---------------------------------------------------------------------------
def _chunk_path(out: Path, controller: str, index: int) -> Path:
    return out / "chunks" / controller / f"chunk-{index:05d}.parquet"


def _chunk_fingerprint(path: Path) -> str | None:
    import pyarrow.parquet as pq

    try:
        meta = pq.read_schema(path).metadata or {}
    except Exception:  # a foreign or damaged file: recompute it
        return None
    value = meta.get(b"auv_bench_sweep")
    return json.loads(value).get("fingerprint") if value else None


def _write_chunk(out: Path, spec: SweepSpec, result: ChunkResult, fingerprint: str) -> None:
    import pandas as pd
    import pyarrow as pa
    import pyarrow.parquet as pq

    from bench.logs.traces import run_summary, trace_frame

    for r, rep in zip(result.traced, result.replicates):
        tpath = out / "traces" / r.controller / r.case / r.disturbance / f"r{rep:05d}.parquet"
        table = pa.Table.from_pandas(trace_frame(r), preserve_index=False)
        meta = json.dumps(run_summary(r) | {"replicate": rep}, sort_keys=True, default=float).encode()
        with atomic_path(tpath) as tmp:
            pq.write_table(table.replace_schema_metadata({b"auv_bench": meta}), tmp, compression="zstd")
    table = pa.Table.from_pandas(pd.DataFrame(result.rows), preserve_index=False)
    meta = {"fingerprint": fingerprint, "controller": result.controller, "chunk": result.index,
            "runs": len(result.rows), "wall_time": result.wall}
    table = table.replace_schema_metadata({b"auv_bench_sweep": json.dumps(meta).encode()})
    with atomic_path(_chunk_path(out, result.controller, result.index)) as tmp:
        pq.write_table(table, tmp, compression="zstd")


def check_sweep_budget(spec: SweepSpec, workers: int | None = None, keep_traces: int = 0,
                       max_memory: float | None = None, max_steps: float | None = None) -> None:
    """Refuse (one line) a sweep beyond the bounds of :mod:`bench.studies.budget`.

    Work: every run's plant steps. Memory: the chunks in flight (two per
    worker), each holding its runs' kept traces (replicates below
    ``keep_traces``) and measurement noise.
    """
    import os

    from bench.studies.budget import RunShape, check_budget, estimate

    s = spec.simulation
    runs = spec.runs_per_controller() * len(spec.controllers)
    signals = max((len(getattr(registry.controllers.get(c), "signal_names", ())) for c in spec.controllers),
                  default=0)
    in_flight = min(runs, 2 * (workers or os.cpu_count() or 1) * spec.chunk_size)
    kept = min(in_flight, len(spec.cases) * len(spec.disturbances) * min(keep_traces, spec.replicates)
               * len(spec.controllers))
    kept = min(in_flight, kept + (workers or os.cpu_count() or 1) * TRACE_BATCH)  # each worker's traced sub-batch
    shape = RunShape(spec.duration, s.dt, s.control_period, s.rate, signals, not s.noise.is_zero, keep_trace=True)
    bare = RunShape(spec.duration, s.dt, s.control_period, s.rate, signals, not s.noise.is_zero, keep_trace=False)
    b = estimate([shape] * kept + [bare] * (in_flight - kept))
    steps = len(spec.controllers) * spec.replicates * len(spec.disturbances) * \
        sum(spec.case_duration(i) for i in range(len(spec.cases))) / s.dt
    from dataclasses import replace as _replace

    check_budget(_replace(b, steps=steps, runs=runs), max_memory, max_steps, what=f"sweep '{spec.id}'",
                 shrink="fewer --keep-traces, a smaller --chunk-size or fewer --workers",
                 shrink_steps="fewer replicates (--replicates), a larger dt or shorter runs")


def plan_jobs(spec: SweepSpec, keep_traces: int = 0, engine: str = "auto") -> list[ChunkJob]:
    """The chunks of every controller: ``chunk_size`` consecutive cells, never two run lengths in one chunk
    (an engine batch has one duration); with one run length, plain slices of :meth:`SweepSpec.cells`."""
    cells = spec.cells()
    n = spec.chunk_size
    groups: list[list] = []
    for cell in cells:  # consecutive cells of one run length (the cells are ordered case by case)
        if groups and spec.case_duration(groups[-1][-1][0]) == spec.case_duration(cell[0]):
            groups[-1].append(cell)
        else:
            groups.append([cell])
    chunks = [tuple(g[k * n:(k + 1) * n]) for g in groups for k in range(math.ceil(len(g) / n))]
    classes = {c: registry.controllers.get(spec.variant(c).base) for c in spec.controllers}
    return [ChunkJob(spec, ctrl, k, chunk, keep_traces, engine, classes[ctrl])
            for ctrl in spec.controllers for k, chunk in enumerate(chunks)]


def executor_for(executor: str = "local", scheduler: str | None = None, workers: int | None = None,
                 keep: bool = False):
    """The executor a sweep's chunks run on (``local`` processes or ``dask``); ``keep``: its processes (or its
    client) stay up across calls of ``run(jobs)`` until ``close()`` (a tuning's batches of trials)."""
    if executor == "local":
        return _LocalExecutor(workers or os.cpu_count() or 1, keep)
    if executor == "dask":
        return _DaskExecutor(scheduler, keep)
    raise ValueError(f"executor: found {executor!r}, expected local or dask")


class _LocalExecutor:
    """Chunks on ``workers`` processes (spawned: safe with numba's threads); in-process for one.

    At most ``2 * workers`` chunks are in flight, so the client's memory does not
    grow with the number of chunks (a finished chunk is written and dropped).
    ``keep``: the processes stay up across :meth:`run` calls until :meth:`close`.
    """

    def __init__(self, workers: int, keep: bool = False):
        self.workers = workers
        self.keep = keep
        self._pool = None

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def pool(self):
        """A pool of ``workers`` spawned processes whose warnings print as one line (as the ``bench`` command's)."""
        import concurrent.futures as cf

        from bench.errors import one_line_warnings
        from bench.logs.atomic import spawn_context

        return cf.ProcessPoolExecutor(max_workers=self.workers, mp_context=spawn_context(), initializer=one_line_warnings)

    def run(self, jobs):
        if self.workers <= 1:
            for job in jobs:
                yield run_chunk(job)
            return
        import concurrent.futures as cf

        # Ctrl-C does not reach the workers (sent to the whole process group): the client stops them, no traceback
        pool = self._pool or self.pool()
        self._pool = pool if self.keep else None
        todo = iter(jobs)
        pending: set = set()
        try:
            while True:
                for job in todo:
                    pending.add(pool.submit(run_chunk, job))
                    if len(pending) >= 2 * self.workers:
                        break
                if not pending:
                    break
                done, pending = cf.wait(pending, return_when=cf.FIRST_COMPLETED)
                for fut in done:
                    yield fut.result()
        except BaseException:  # an interrupt: the running chunks are not waited for (the finished ones are kept)
            for proc in list((getattr(pool, "_processes", None) or {}).values()):
                proc.terminate()
            self._pool = None
            pool.shutdown(wait=True, cancel_futures=True)
            raise
        finally:
            if self._pool is None:
                pool.shutdown(wait=True, cancel_futures=True)


class _DaskExecutor:
    """Chunks on an existing dask.distributed cluster, a bounded number in flight."""

    def __init__(self, address: str, keep: bool = False):
        from distributed import Client

        self.keep = keep
        try:
            self.client = Client(address, set_as_default=False, timeout="20s")
        except (OSError, TimeoutError, ValueError) as exc:
            from bench.errors import InputError

            raise InputError(f"option '--scheduler': cannot reach a dask scheduler at {address!r} ({exc})") from None

    def run(self, jobs):
        from distributed import as_completed

        try:
            with self.client.as_current():
                workers = self.client.scheduler_info().get("workers", {}).values()
                limit = 4 * max(1, sum(w.get("nthreads", 1) for w in workers))  # chunks in flight
                todo = iter(jobs)
                first = [self.client.submit(run_chunk, job, pure=False) for _, job in zip(range(limit), todo)]
                queue = as_completed(first)
                for fut in queue:
                    result = fut.result()
                    fut.release()
                    nxt = next(todo, None)
                    if nxt is not None:
                        queue.add(self.client.submit(run_chunk, nxt, pure=False))
                    yield result
        finally:
            if not self.keep:
                self.client.close()

    def close(self) -> None:
        self.client.close()


def run_sweep(spec: SweepSpec, out: Path, *, executor: str = "local", scheduler: str | None = None,
              workers: int | None = None, keep_traces: int = 0, engine: str = "auto", progress: bool = True,
              log=print) -> dict[str, Any]:
    """Run (or resume) a sweep into ``out``; returns the manifest written to ``out/sweep.json``."""
    from tqdm import tqdm

    out = Path(out)
    jobs = plan_jobs(spec, keep_traces, engine)
    fingerprints = {c: spec.fingerprint(c) for c in spec.controllers}
    todo, done_runs = [], 0
    for job in jobs:
        path = _chunk_path(out, job.controller, job.index)
        if path.exists() and _chunk_fingerprint(path) == fingerprints[job.controller]:
            done_runs += len(job.cells)
        else:
            todo.append(job)
    total = len(spec.controllers) * spec.runs_per_controller()
    if done_runs:
        log(f"resuming: {done_runs} of {total} runs already in {out / 'chunks'}")
    workers = workers or os.cpu_count() or 1
    ex = executor_for(executor, scheduler, min(workers, max(1, len(todo))))
    t0 = time.perf_counter()
    bar = tqdm(total=total, initial=done_runs, unit="run", desc=f"sweep {spec.id}", file=sys.stderr,
               disable=not (progress and sys.stderr.isatty()), smoothing=0.1, dynamic_ncols=True)  # a terminal only
    ticker = PipeProgress(f"sweep {spec.id}", total, done_runs, on=progress)
    try:
        for result in ex.run(todo):
            _write_chunk(out, spec, result, fingerprints[result.controller])
            bar.update(len(result.rows))
            ticker.update(len(result.rows))
    finally:
        bar.close()
    wall = time.perf_counter() - t0
    runs_path = _assemble(out, spec, jobs)
    manifest = {
        "sweep": spec.id, "source": spec.source, "runs": total, "computed_runs": total - done_runs,
        "resumed_runs": done_runs, "chunks": len(jobs), "executor": executor, "wall_time": wall,
        "fingerprints": fingerprints, "runs_file": str(runs_path),
    }
    with atomic_path(out / "sweep.json") as tmp:
        tmp.write_text(json.dumps(manifest, indent=2, sort_keys=True) + "\n")
    return manifest


class PipeProgress:
    """The progress bar's stand-in when stderr is not a terminal (a pipe, a CI log): one line a minute at most
    (``sweep ID: N of M runs, T s``), the first after a minute (a short stage stays silent); none on a
    terminal (the bar shows it) or with ``on`` false (``-q``)."""

    def __init__(self, label: str, total: int, done: int = 0, on: bool = True, every: float = 60.0):
        self.label, self.total, self.done, self.every = label, total, done, every
        self.on = on and not sys.stderr.isatty()
        self.t0 = self.last = time.monotonic()

    def update(self, n: int) -> None:
        self.done += n
        now = time.monotonic()
        if self.on and now - self.last >= self.every and self.done < self.total:
            self.last = now
            print(f"{self.label}: {self.done} of {self.total} runs, {now - self.t0:.0f} s", file=sys.stderr,
                  flush=True)


def _assemble(out: Path, spec: SweepSpec, jobs: list[ChunkJob]) -> Path:
    """``runs.parquet``: the chunks in plan order, streamed (memory bounded by one chunk)."""
    import pyarrow.parquet as pq

    path = out / "runs.parquet"
    with atomic_path(path) as tmp:
        writer, schema = None, None
        try:
            for job in jobs:
                table = pq.read_table(_chunk_path(out, job.controller, job.index)).replace_schema_metadata(None)
                if writer is None:
                    schema = table.schema
                    meta = {b"auv_bench_sweep": json.dumps({"sweep": spec.id, "source": spec.source}).encode()}
                    writer = pq.ParquetWriter(tmp, schema.with_metadata(meta), compression="zstd")
                writer.write_table(table.cast(schema))
        finally:
            if writer is not None:
                writer.close()
    return path


# ---------------------------------------------------------------------------
# summary
# ---------------------------------------------------------------------------
def _quantile(values: np.ndarray, q: float) -> float:
    """Linear-interpolation quantile (numpy's default) that tolerates +inf samples."""
    v = np.sort(values)
    pos = q * (len(v) - 1)
    lo, hi = math.floor(pos), math.ceil(pos)
    frac = pos - lo
    if math.isinf(v[hi]):
        return math.inf if (frac > 0 or math.isinf(v[lo])) else float(v[lo])
    return float(v[lo] + (v[hi] - v[lo]) * frac)


def summary_table(runs, metrics=DEFAULT_REPORT_METRICS):
    """Per controller x case: runs, failure rate, and median, p95 and worst of each metric.

    Statistics are over the runs that finished (``ok``); a finished run whose
    metric is undefined (a settling time when the error never stays in the
    band) counts as ``inf``. "Worst" is the largest (every reported metric is an
    error, a time or a cost).
    """
    import pandas as pd

    rows = []
    for (ctrl, case), g in runs.groupby(["controller", "case"], sort=False):
        ok = g["status"] == "ok"
        row = {"controller": ctrl, "case": case, "runs": len(g), "failure_rate": float(1.0 - ok.mean())}
        for m in metrics:
            v = g.loc[ok, m].to_numpy(dtype=float)
            v = np.where(np.isnan(v), np.inf, v)
            row[f"{m}_median"] = _quantile(v, 0.5) if len(v) else math.nan
            row[f"{m}_p95"] = _quantile(v, 0.95) if len(v) else math.nan
            row[f"{m}_worst"] = float(np.max(v)) if len(v) else math.nan
        rows.append(row)
    return pd.DataFrame(rows)


def _command(source: str) -> str:
    """The command that regenerates a sweep's page, with no absolute path: ``bench sweep ID`` for a shipped
    file (found from anywhere), else the file's path from the current folder (its name if it is elsewhere)."""
    src = Path(source).resolve()
    if src == (data_dir() / "sweeps" / f"{src.stem}.toml").resolve():
        return f"bench sweep {src.stem}"
    try:
        return f"bench sweep {src.relative_to(Path.cwd().resolve()).as_posix()}"
    except ValueError:
        return f"bench sweep {src.name}"


def summary_markdown(spec: SweepSpec, table) -> str:
    from bench.analysis.metrics import METRIC_UNITS
    from bench.report.tables import format_number

    s = spec
    lines = [f"# Sweep `{s.id}`" + (f": {s.title}" if s.title else ""), "",
             f"Regenerated by `{_command(s.source)}`. {s.description}".rstrip(), "",
             f"- runs: {len(s.controllers)} controllers x {len(s.cases)} cases x {len(s.disturbances)} disturbances "
             f"x {s.replicates} replicates = {len(s.controllers) * s.runs_per_controller()}, "
             + (f"{s.duration:g} s each" if len({s.case_duration(i) for i in range(len(s.cases))}) == 1 else
                "each case its own length (" + ", ".join(f"{c.id} {s.case_duration(i):g} s"
                                                        for i, c in enumerate(s.cases)) + ")")
             + f" (dt {s.simulation.dt:g} s, control period {s.simulation.control_period:g} s)",
             f"- plant: {', '.join(s.plant.coefficients) or '(none)'} each x U[{1 - s.plant.spread:g}, "
             f"{1 + s.plant.spread:g}] of plant `{s.plant_id}` (`{s.params.name}`); the controllers keep their "
             f"nominal model (`{s.model.name if s.model is not None else 'paper'}`)",
             f"- disturbances ({', '.join(d.id for d in s.disturbances)}): amplitudes x "
             f"U[{1 - s.disturbance.amplitude_spread:g}, {1 + s.disturbance.amplitude_spread:g}], phases + "
             f"U[-{s.disturbance.phase_spread:g}, {s.disturbance.phase_spread:g}] rad",
             f"- initial state: normal offsets, sigma = {list(s.initial_state.sigma)} (m, m, rad, m/s, m/s, rad/s)",
             f"- seed {s.seed}; draws keyed by (sweep, case, disturbance, replicate), the same for every controller",
             f"- metrics: band {s.metrics.band:g} m, steady state the last {s.metrics.ss_window:g} s; statistics "
             "over the runs that finished (`ok`), where `inf` is a metric that never came (an error that never "
             "stayed in the band); failure = any other status (diverged, singular, error). Figures to 3 "
             "significant digits; `-`: no run finished.",
             ""]
    for m in s.report.metrics:
        unit = METRIC_UNITS.get(m, "")
        lines += [f"## `{m}`" + (f" ({unit})" if unit else ""), "",
                  "| controller | case | runs | failure rate | median | p95 | worst |", "|---|---|---|---|---|---|---|"]
        for _, r in table.iterrows():
            lines.append(f"| {r['controller']} | {r['case']} | {int(r['runs'])} | {format_number(r['failure_rate'])} | "
                         f"{format_number(r[f'{m}_median'])} | {format_number(r[f'{m}_p95'])} | "
                         f"{format_number(r[f'{m}_worst'])} |")
        lines.append("")
    return "\n".join(lines)


def write_summary(spec: SweepSpec, out: Path, reports_dir: Path | None) -> tuple[Path, Path | None]:
    import pandas as pd

    columns = ["controller", "case", "status", *spec.report.metrics]
    runs = pd.read_parquet(Path(out) / "runs.parquet", columns=columns)
    table = summary_table(runs, spec.report.metrics)
    csv = Path(out) / "summary.csv"
    with atomic_path(csv) as tmp:
        table.to_csv(tmp, index=False, float_format="%.10g")
    md = None
    if reports_dir is not None:
        md = Path(reports_dir) / (spec.report.file or f"sweep-{spec.id}.md")
        with atomic_path(md) as tmp:
            tmp.write_text(summary_markdown(spec, table))
    return csv, md
