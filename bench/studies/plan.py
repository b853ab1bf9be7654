"""The planner of ``bench run`` (:func:`plan_runs`): resolve and validate everything before anything runs.

One planner serves the command line (:mod:`bench.cli.run` maps its options
onto the keywords) and the Python API (:mod:`bench.api`): the same
validation, the same one-line errors (:class:`bench.errors.InputError` and its
subclasses). Names (registered id, or a path to a case/disturbance TOML file),
the ``scenario`` file, the ``gains`` file, the step options, every law's
conformance (:func:`bench.control.check_controller`), and what the run will
hold and compute (:mod:`bench.studies.budget`) are checked here; the rules
(settings' precedence, suites, gains files, results and reports folders) are
:mod:`bench.studies.matrix`'s docstring. :mod:`bench.studies.matrix`
re-exports every name of this module.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from bench import registry
from bench.analysis.claims import suite_claim_ids
from bench.errors import InputError
from bench.scenarios.disturbances import resolve_disturbance
from bench.scenarios.operation import Noise, parse_actuators, parse_noise
from bench.scenarios.references import resolve_case
from bench.scenarios.settings import DEFAULT_PLANT, SimSettings, load_scenario, run_duration
from bench.scenarios.suites import Suite, resolve_model, resolve_suite
from bench.studies.budget import Budget, RunShape, check_budget, estimate

__all__ = ["DEFAULT_OUT", "DEFAULT_REPORTS", "DEFAULT_SINGLE_OUT", "REPORTS_SUBDIR", "Plan", "apply_options",
           "check_laws", "default_reports_dir", "plan_runs", "planned_configs", "resolve_model", "source_root",
           "unsupported_features"]

DEFAULT_OUT = Path("datasets/runs")  #: the paper suite's results folder (its own ``out``)
DEFAULT_SINGLE_OUT = Path("build/runs")  #: single cells (no suite): a scratch folder, not the committed matrix
DEFAULT_REPORTS = Path("reports")  #: the paper suite's committed report (its own ``reports_dir``)
REPORTS_SUBDIR = "reports"  #: a run's report beside its results: ``DIR/reports`` (:func:`default_reports_dir`)

_STEP_OPTIONS = (("duration", "duration"), ("dt", "dt"), ("control_period", "control-period"),
                 ("log_rate", "log-rate"))


def _positive(value: Any, flag: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        raise InputError(f"option '--{flag}': found {value!r}, expected a positive number")
    return float(value)


def apply_options(base: SimSettings, *, duration: float | None = None, dt: float | None = None,
                  control_period: float | None = None, log_rate: float | None = None) -> SimSettings:
    """``base`` with the step options that were given (not None); a bad value is a one-line :class:`InputError`."""
    given = {"duration": duration, "dt": dt, "control_period": control_period, "log_rate": log_rate}
    overrides = {fld: _positive(given[fld], flag) for fld, flag in _STEP_OPTIONS if given[fld] is not None}
    try:
        return replace(base, **overrides)
    except ValueError as exc:  # the settings' own checks (multiples of steps)
        raise InputError(f"options: {exc}") from None


def unsupported_features(settings: SimSettings) -> list[str]:
    """Warnings for settings the harness does not model yet (``bench.sim.harness.FEATURES`` lacks them).

    The harness declares what it applies with ``FEATURES`` in
    :mod:`bench.sim.harness`; until a feature is there such runs are ideal and say so.
    """
    from bench.sim import harness

    features = getattr(harness, "FEATURES", frozenset())
    out = []
    if not settings.actuators.is_ideal and "actuators" not in features:
        out.append("[actuators] not applied: the harness does not model actuators yet (applied = commanded)")
    if not settings.noise.is_zero and "noise" not in features:
        out.append("[noise] not applied: the harness does not add measurement noise yet (the controller sees "
                   "the true state)")
    return out


@dataclass
class Plan:
    """Everything ``bench run`` resolved and validated; iterates as ``(controllers, cases, disturbances,
    params, settings)``."""

    controllers: list
    cases: list
    disturbances: list
    params: Any
    settings: SimSettings
    model: Any = None  #: the controllers' nominal parameter set
    gains: dict[str, dict[str, float]] = field(default_factory=dict)  #: controller name -> gain overrides
    suite: Suite | None = None
    out: Path = DEFAULT_OUT
    reports_dir: Path = DEFAULT_REPORTS
    warnings: dict[str, list[str]] = field(default_factory=dict)  #: case id -> warnings of its runs
    plant: Any = None  #: the registered plant (:class:`bench.plants.remus.Plant`)
    budget: Budget | None = None  #: what the run will hold and compute
    recordings: bool = True
    shapes: list[RunShape] = field(default_factory=list)  #: the size of each run, for :attr:`budget`
    limits: tuple[float | None, float | None] = (None, None)  #: ``max_memory`` (GiB), ``max_steps``

    def check_budget(self, kept_bytes: float = 0.0) -> None:
        """:func:`bench.studies.budget.check_budget` with ``kept_bytes`` of the folder's other traces read back."""
        self.budget = estimate(self.shapes, self.recordings, kept_bytes)
        check_budget(self.budget, *self.limits)

    def __iter__(self):
        return iter((self.controllers, self.cases, self.disturbances, self.params, self.settings))

    @property
    def matrix(self) -> bool:
        return self.suite is not None

    def build(self, cls):
        """The law ``cls`` on the plan's model with its gain overrides."""
        overrides = self.gains.get(cls.name, {})
        return cls(model=self.model, **overrides) if self.model is not None else cls(**overrides)

    def durations(self) -> dict[str, float]:
        return {c.id: self.settings.duration if self.settings.duration is not None else c.duration
                for c in self.cases}

    def n_runs(self) -> int:
        return len(self.controllers) * len(self.cases) * len(self.disturbances)


def _names(value: Any, option: str) -> list | None:
    """An option that takes one or several names (or objects) as a list; None when not given."""
    if value is None:
        return None
    if isinstance(value, (str, Path)) or not isinstance(value, Sequence):
        value = [value]
    out = [str(v) if isinstance(v, Path) else v for v in value]
    if not out:
        return None
    for v in out:
        if isinstance(v, str) and not v:
            raise InputError(f"option '--{option}': found '', expected a name")
    return out


def _controller(name_or_cls: Any):
    from bench.control import Controller

    if isinstance(name_or_cls, str):
        return registry.controllers.get(name_or_cls)
    if isinstance(name_or_cls, type) and issubclass(name_or_cls, Controller):
        return name_or_cls
    raise InputError(f"option '--controller': found {name_or_cls!r}, expected a registered controller name or a "
                     "Controller subclass")


def _variants(names: list, gains: Any) -> tuple[list, dict[str, dict[str, float]], None]:
    """``law@label`` names (issue 13): the law under its own name with the gains file's gains, beside the plain
    laws, which keep their defaults. Returns the names with each variant as its class, the variants' gains, and
    no gains left for the plain laws."""
    from bench.studies.sweep import resolve_variants, variant_class

    label = next(n for n in names if isinstance(n, str) and "@" in n)
    if not isinstance(gains, (str, Path)):
        raise InputError(f"option '--gains': missing, expected a gains file for the variant '{label}' "
                         "(law@label runs the law with its gains)")
    strs = [n for n in names if isinstance(n, str)]
    try:
        variants = {v.name: v for v in resolve_variants(strs, {n: str(gains) for n in strs if "@" in n},
                                                        "option '--controller'")}
    except ValueError as exc:
        raise InputError(str(exc)) from None
    out = [variant_class(registry.controllers.get(variants[n].base), n) if isinstance(n, str) and "@" in n else n
           for n in names]
    return out, {n: dict(v.overrides) for n, v in variants.items() if v.overrides}, None


def _load_gains(gains: Any, classes_by_name: dict) -> tuple[str | None, dict[str, dict[str, float]]]:
    from bench.scenarios.gains import gain_overrides, load_gains

    if gains is None:
        return None, {}
    if isinstance(gains, (str, Path)):
        name, values = load_gains(gains)
        cls = classes_by_name.get(name) or registry.controllers.get(name)
        return name, {name: gain_overrides(cls, values, f"gains file {gains}")}
    if isinstance(gains, Mapping) and all(isinstance(v, Mapping) for v in gains.values()):
        out = {}
        for name, values in gains.items():
            cls = classes_by_name.get(name) or registry.controllers.get(name)
            out[name] = gain_overrides(cls, dict(values), f"option 'gains' ({name})")
        return (next(iter(out)) if len(out) == 1 else None), out
    raise InputError(f"option '--gains': found {gains!r}, expected a gains file or {{controller: {{gain: value}}}}")


def plan_runs(*, controllers: Any = None, cases: Any = None, disturbances: Any = None, suite: Any = None,
              all: bool = False, scenario: str | Path | None = None, gains: Any = None, params: str | None = None,
              model: str | None = None, plant: str | None = None, actuators: Any = None, noise: Any = None,
              duration: float | None = None, dt: float | None = None, control_period: float | None = None,
              log_rate: float | None = None, out: str | Path | None = None, reports_dir: str | Path | None = None,
              recordings: bool = True, max_memory: float | None = None, max_steps: float | None = None) -> Plan:
    """Resolve and validate every input (see the module docstring); nothing runs, nothing is written.

    Keywords mirror ``bench run``'s options (``control_period`` is
    ``--control-period``; ``all=True`` is ``--all``, the paper suite;
    ``actuators``: a preset id, a ``.toml`` preset or a table; ``noise``: a
    ``[noise]`` table or :class:`~bench.scenarios.Noise`; ``max_memory`` in
    GiB). ``controllers``, ``cases``, ``disturbances`` take one name (or
    object) or a list. Raises an :class:`~bench.errors.InputError` (one line) on
    bad input.
    """
    from bench.scenarios.feasibility import reference_warnings

    suite_name = suite or ("paper" if all else None)
    suite_obj = resolve_suite(suite_name) if suite_name else None
    scenario_obj = load_scenario(scenario) if scenario else None
    base = scenario_obj.simulation if scenario_obj else (suite_obj.simulation if suite_obj else SimSettings())
    if actuators is not None:
        base = replace(base, actuators=parse_actuators(actuators, "option '--actuators'"))
    if noise is not None:
        base = replace(base, noise=noise if isinstance(noise, Noise) else parse_noise(noise, "option 'noise'"))
    settings = apply_options(base, duration=duration, dt=dt, control_period=control_period, log_rate=log_rate)

    ctrl_opt, case_opt, dist_opt = (_names(controllers, "controller"), _names(cases, "case"),
                                    _names(disturbances, "disturbance"))
    variant_gains: dict[str, dict[str, float]] = {}
    if ctrl_opt and any(isinstance(c, str) and "@" in c for c in ctrl_opt):
        ctrl_opt, variant_gains, gains = _variants(ctrl_opt, gains)
    given = [_controller(c) for c in ctrl_opt] if ctrl_opt else None
    by_name = {c.name: c for c in given or []}
    gains_name, gains_map = _load_gains(gains, by_name)
    gains_map |= variant_gains
    if suite_obj is not None:
        ctrl_classes = given or ([registry.controllers.get(n) for n in suite_obj.controllers] or
                                 [c for c in map(registry.controllers.get, registry.controllers.names())
                                  if getattr(c, "every_suite", True)])
        case_names = case_opt or list(suite_obj.cases) or registry.cases.names()
        dist_names = dist_opt or list(suite_obj.disturbances) or registry.disturbances.names()
    else:
        ctrl_classes = given or [registry.controllers.get(gains_name or "smc")]
        case_names = case_opt or ([scenario_obj.case] if scenario_obj and scenario_obj.case else None)
        dist_names = dist_opt or ([scenario_obj.disturbance] if scenario_obj and scenario_obj.disturbance
                                  else ["none"])
        if not case_names:
            raise InputError("option '--case': missing, expected a case id or TOML file (or use --all or --suite)")
    names = [c.name for c in ctrl_classes]
    if len(set(names)) != len(names):
        raise InputError(f"option '--controller': found {names}, expected distinct controllers")
    for name in gains_map:
        if name not in names:
            raise InputError(f"gains for controller '{name}' ({gains if isinstance(gains, (str, Path)) else 'option'}"
                             f"): '{name}' is not among the run's controllers ({', '.join(names)})")
    if suite_obj is not None and suite_obj.gains:  # the suite's gains files, per law; --gains replaces a law's
        from bench.scenarios.gains import suite_gains

        by_class = {c.name: c for c in ctrl_classes}
        own = suite_gains(suite_obj, by_class)
        gains_map = {law: g for law, g in own.items() if law in by_class} | gains_map
    case_objs = [resolve_case(n) for n in case_names]
    dist_objs = [resolve_disturbance(n) for n in dist_names]
    for label, items in (("case", case_objs), ("disturbance", dist_objs)):
        ids = [i.id for i in items]
        if len(set(ids)) != len(ids):
            raise InputError(f"option '--{label}': found ids {ids}, expected distinct ids")

    plant_name = plant or (scenario_obj.plant if scenario_obj and scenario_obj.plant else None) or \
        (suite_obj.plant if suite_obj else DEFAULT_PLANT)
    plant_obj = registry.plants.get(plant_name)
    params_obj = plant_obj.params(params or (scenario_obj.params if scenario_obj and scenario_obj.params else None)
                                  or (suite_obj.params if suite_obj else None) or None)
    model_obj = resolve_model(model or (suite_obj.model if suite_obj else None) or None, plant_obj)
    for c in case_objs:
        run_duration(c, settings)
    if suite_obj is not None:
        suite_claim_ids(suite_obj)  # a suite naming an unknown claim is bad input

    out_path = Path(out) if out is not None else (Path(suite_obj.out) if suite_obj else DEFAULT_SINGLE_OUT)
    reports = Path(reports_dir) if reports_dir is not None else default_reports_dir(
        out_path, suite_obj if out is None else None)
    plan = Plan(ctrl_classes, case_objs, dist_objs, params_obj, settings, model_obj, gains_map, suite_obj, out_path,
                reports, {}, plant_obj, None, recordings, limits=(max_memory, max_steps))
    # what it will hold and compute, before anything that scales with it (the feasibility sampling is bounded too)
    durations = plan.durations()
    plan.shapes = [RunShape(durations[c.id], settings.dt, settings.control_period, settings.rate,
                            len(getattr(cls, "signal_names", ())), not settings.noise.is_zero)
                   for cls in ctrl_classes for c in case_objs for _ in dist_objs]
    plan.check_budget()
    check_laws(plan)
    common = unsupported_features(settings)
    plan.warnings = {c.id: reference_warnings(c, durations[c.id], params_obj, settings.actuators, plant=plant_obj)
                     + common for c in case_objs}
    return plan


def source_root() -> Path | None:
    """The source checkout ``bench`` runs from (``pyproject.toml`` and ``datasets/`` beside the package), or None
    (an installed wheel)."""
    root = Path(__file__).resolve().parents[2]
    return root if (root / "pyproject.toml").is_file() and (root / "datasets").is_dir() else None


def default_reports_dir(out: Path, suite: Suite | None = None) -> Path:
    """Where a run's report goes when ``--reports-dir`` is not given: beside its results, ``out/REPORTS_SUBDIR``.

    Only a suite's own results folder (``suite`` given: no ``--out``) in the source checkout the package runs
    from keeps the suite's ``reports_dir`` (``reports/``, ``reports/remus``: the committed reports, what
    ``make bench`` regenerates). From an installed wheel, or with ``--out``, nothing is written outside ``out``.
    """
    root = source_root()
    if suite is not None and root is not None and Path(suite.out).resolve().is_relative_to(root):
        return Path(suite.reports_dir)
    return Path(out) / REPORTS_SUBDIR


def check_laws(plan: Plan) -> None:
    """:func:`bench.control.check_controller` on every law as the run will build it (a one-line error if one fails)."""
    from bench.control import RunContext, check_controller

    for cls in plan.controllers:
        try:
            ctrl = plan.build(cls)
        except (TypeError, ValueError) as exc:
            raise InputError(f"controller '{cls.name}': cannot be built with these gains ({exc})") from None
        try:
            check_controller(ctrl, context=RunContext(plan.plant, (plan.params,) * 3, plan.settings,
                                                      plan.settings.control_period,
                                                      getattr(ctrl, "sample_period", None) or plan.settings.control_period))
        except AssertionError as exc:
            raise InputError(f"controller '{cls.name}' fails check_controller: {exc}") from None
        except Exception as exc:  # a plugin's defect is reported, not a traceback
            first = (str(exc).strip().splitlines() or [""])[0]
            raise InputError(f"controller '{cls.name}' fails check_controller: {type(exc).__name__}: {first}") \
                from None


def planned_configs(plan: Plan) -> list[dict[str, Any]]:
    """The configuration of every run of ``plan`` as the results folder compares it (:func:`bench.logs.folder.check_coherent`)."""
    durations = plan.durations()
    out = []
    for cls in plan.controllers:
        ctrl = plan.build(cls).config()
        for c in plan.cases:
            for d in plan.disturbances:
                cfg = {"settings": plan.settings.as_dict() | {"duration": durations[c.id]}, "controller": ctrl,
                       "case": c.as_dict(), "disturbance": d.as_dict(), "plant": plan.params.as_dict()}
                if plan.plant is not None and plan.plant.name != DEFAULT_PLANT or not getattr(plan.plant, "direct", True):
                    cfg["plant_model"] = plan.plant.describe()  # as the harness logs it
                if plan.suite is not None:
                    cfg["suite"] = {"id": plan.suite.id}
                out.append(cfg)
    return out

