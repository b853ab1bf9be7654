"""The sweep file: a ``bench sweep`` TOML read into a :class:`SweepSpec` (strict: bad input is one line, exit 2).

The dispersions a draw applies (:class:`PlantDispersion`, :class:`DisturbanceDispersion`,
:class:`InitialDispersion`), the metric and report options, the controllers' variants
(:class:`Variant`: a law with gains of its own, :func:`resolve_variants`), the file's top-level
fields (:class:`SweepFile`) and the resolved spec (:class:`SweepSpec`, with the fingerprint a chunk is
stamped with); :func:`load_sweep` / :func:`parse_sweep` read one. What a sweep does with it:
:mod:`bench.studies.sweep` (which re-exports these names).
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from bench import registry
from bench.analysis.metrics import TABLE_METRIC_COLUMNS
from bench.errors import FieldProblem, ScenarioError
from bench.scenarios.disturbances import Disturbance, resolve_disturbance
from bench.scenarios.references import Case, resolve_case
from bench.scenarios.settings import SimSettings
from bench.scenarios.tables import build, check_keys, data_dir, num, read_toml
from bench.plants.remus import RemusParams

__all__ = ["DEFAULT_OUT", "DEFAULT_REPORT_METRICS", "FORMAT_VERSION", "HYDRODYNAMIC", "DisturbanceDispersion",
           "InitialDispersion", "MetricOptions", "PlantDispersion", "ReportOptions", "SweepFile", "SweepSpec",
           "Variant", "load_sweep", "parse_sweep", "plant_coefficients", "resolve_variants", "sweep_path",
           "variant_class", "variant_gains_path"]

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
