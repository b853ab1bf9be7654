"""The benchmark matrix: plan a ``bench run`` (validate everything), simulate it, write its results folder.

One planner, :func:`plan_runs`, serves the command line (:mod:`bench.cli.run`
maps its options onto the keywords) and the Python API (:mod:`bench.api`):
the same validation, the same one-line errors (:class:`bench.errors.InputError`
and its subclasses). Everything is validated before anything runs or is
written: names (registered id, or a path to a case/disturbance TOML file), the
``scenario`` file, the ``gains`` file, the step options, every law's
conformance (:func:`bench.control.check_controller`), and what the run will
hold and compute (:mod:`bench.studies.budget`: 2 GiB and 1e10 plant steps by
default).

Each run's trace goes to ``DIR/<controller>/<case>/<disturbance>/trace.parquet``;
``DIR`` is ``out``, else the suite's (``datasets/runs`` for the paper suite),
else, for single cells (no suite), ``build/runs``, never the committed matrix.
A results folder is one coherent thing (:mod:`bench.logs.folder`): its runs
are the traces on disk; the metrics table (``DIR/metrics.csv``,
``DIR/metrics.parquet``), the manifest, the recordings and the report are
regenerated from all of them; a run into a folder merges, a rerun of a cell
replaces it, a run with another configuration is refused unless ``clean``
(``--clean``, atomic). With a suite the report goes to ``reports_dir``, by default
beside the results (``DIR/reports``), or the suite's own ``reports_dir`` for the
suite's own results folder in the source checkout (:func:`default_reports_dir`),
unless ``--no-report``. The
report is made from the runs in memory (those just run, and the folder's
others read back), equal to what the trace files hold
(:func:`bench.logs.traces.stored_pair`); on 2 CPUs or more its figures are
drawn by worker processes (:class:`bench.report.figures.CellRenderer`),
started before the simulation, while this process writes the traces and logs.

Suites (``datasets/suites/*.toml``, :class:`bench.scenarios.Suite`): ``--suite
paper`` is the paper's ideal matrix, what ``--all`` runs; ``--suite realistic``
the same matrix with actuator limits, 20 Hz control, measurement noise and a
plant the controllers were not designed on. ``controllers``, ``cases``,
``disturbances`` narrow a suite's lists; the step options override its
settings; ``scenario`` replaces its settings and plant wholesale.

Settings, lowest to highest precedence: defaults, the suite, the scenario file,
the options. The plant is ``plant`` (``--plant``), else the scenario's, else the
suite's, else ``remus-3dof``; ``params`` and ``model`` name parameter sets of
that plant. The controllers are built on their nominal model (``model``,
default the suite's, else the plant's first set), with the gains of ``gains``
(a file ``bench tune`` writes, or in Python a mapping ``{controller: {gain:
value}}``) for the controller it names. A suite may name a gains file per law
(its ``gains`` table: the suite ``remus`` runs ``los`` with
``datasets/gains/los-remus.toml``); ``gains`` given here replaces the suite's
for the law it names.

Before anything runs, every case's reference is checked for feasibility
(:func:`bench.scenarios.feasibility.reference_warnings`, against the run's plant and
actuator limits); warnings are printed and stored with each run
(``config["warnings"]``, the metrics table's ``warnings`` column), as is a
warning when the settings ask for actuators or noise the harness does not
model yet (:func:`unsupported_features`).
"""

from __future__ import annotations

import contextlib
import json
import math
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from bench import registry
from bench.analysis.claims import suite_claim_ids
from bench.analysis.metrics import position_error
from bench.analysis.table import metrics_table
from bench.errors import InputError
from bench.logs.results import write_metrics
from bench.logs.traces import run_summary, write_trace
from bench.scenarios.disturbances import resolve_disturbance
from bench.scenarios.operation import Noise, parse_actuators, parse_noise
from bench.scenarios.references import resolve_case
from bench.scenarios.settings import DEFAULT_PLANT, SimSettings, load_scenario, run_duration
from bench.scenarios.suites import Suite, resolve_model, resolve_suite
from bench.errors import counted
from bench.sim.harness import STATUSES, RunResult, simulate_batch, simulate_part
from bench.studies.budget import Budget, RunShape, check_budget, estimate

__all__ = ["DEFAULT_OUT", "DEFAULT_REPORTS", "DEFAULT_SINGLE_OUT", "REPORTS_SUBDIR", "Plan", "apply_options",
           "default_reports_dir", "execute", "resolve_model", "plan_runs", "planned_configs", "run_command", "run_plan",
           "source_root", "unsupported_features", "write_results"]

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


def run_plan(controllers, cases, disturbances, params, settings, progress: bool = True, *, model=None,
             gains: dict[str, dict[str, float]] | None = None,
             warnings: dict[str, list[str]] | None = None, plant=None) -> list[RunResult]:
    """Every controller x case x disturbance; one batch per controller and case duration.

    Each controller is built on ``model`` (its default when None) with
    ``gains[name]`` as overrides; ``warnings[case id]`` is stored in each run's
    ``config["warnings"]``; ``plant`` (default remus-3dof) is passed to
    :func:`bench.sim.harness.simulate_batch`. ``progress``: a progress bar on
    stderr, shown only when stderr is a terminal.

    A law without a compiled kernel (its ``compute()`` runs in Python: the
    NMPC) keeps one core busy while the other idles; on a machine with more
    than one CPU half of each of its batches runs in a worker process
    (spawned, started first so that its start-up overlaps the compiled laws)
    while this process runs the rest. Every element of a batch is
    independent (its own law state, seeded draws per cell), so the runs are
    those of one batch; the order of the results is the plan's. If the
    worker cannot take the work (a law that does not pickle, a worker that
    dies), this process runs it.
    """
    import os

    from tqdm import tqdm

    gains = gains or {}
    cells = [(c, d) for c in cases for d in disturbances]
    bar = tqdm(total=len(controllers) * len(cells), unit="run", file=sys.stderr, desc="simulating",
               disable=not (progress and sys.stderr.isatty()))
    from bench.studies.sweep import PipeProgress

    ticker = PipeProgress("simulating", len(controllers) * len(cells), on=progress)  # a pipe: a line a minute

    def tick(n: int) -> None:
        bar.update(n)
        ticker.update(n)

    jobs = []  # (cls, cells of one run length)
    for cls in controllers:
        groups: dict[float, list] = {}
        for c, d in cells:
            groups.setdefault(settings.duration or c.duration, []).append((c, d))
        jobs += [(cls, group) for group in groups.values()]

    def build(cls):
        overrides = gains.get(cls.name, {})
        return cls(model=model, **overrides) if model is not None else cls(**overrides)

    plant_name = getattr(plant, "name", None)
    offload = (os.cpu_count() or 1) > 1 and os.environ.get("AUV_BENCH_WORKERS", "") != "0" \
        and (plant is None or (plant_name is not None and registry.plants.get(plant_name) is plant)) \
        and main_is_spawn_safe()
    remote: dict[int, tuple[int, Any]] = {}  # job index -> (elements run here, future of the rest)
    pool = None
    if offload and any(getattr(cls, "kernel", None) is None and len(g) > 1 for cls, g in jobs):
        import concurrent.futures as cf

        from bench.logs.atomic import spawn_context

        # Ctrl-C does not reach the worker (the terminal sends it to the whole group): this process stops it
        pool = cf.ProcessPoolExecutor(max_workers=1, mp_context=spawn_context())
    batches: list[list[RunResult] | None] = [None] * len(jobs)
    try:
        if pool is not None:
            for j, (cls, group) in enumerate(jobs):
                if getattr(cls, "kernel", None) is None and len(group) > 1:
                    k = len(group) // 2
                    rest = group[k:]
                    try:
                        fut = pool.submit(simulate_part, cls, gains.get(cls.name, {}), model,
                                          [c for c, _ in rest], [d for _, d in rest], params, settings, plant_name)
                    except Exception:  # noqa: BLE001  (the pool is gone: run it here)
                        continue
                    remote[j] = (k, fut)
        for j, (cls, group) in enumerate(jobs):  # the compiled laws first, while the worker starts
            if j in remote:
                continue
            batches[j] = simulate_batch(build(cls), [c for c, _ in group], [d for _, d in group], params, settings,
                                        plant=plant)
            tick(len(batches[j]))
        for j, (k, fut) in remote.items():
            cls, group = jobs[j]
            here = simulate_batch(build(cls), [c for c, _ in group[:k]], [d for _, d in group[:k]], params, settings,
                                  plant=plant)
            try:
                there = fut.result()
            except Exception:  # noqa: BLE001  (pickling or the worker failed: the same runs, here)
                rest = group[k:]
                there = simulate_batch(build(cls), [c for c, _ in rest], [d for _, d in rest], params, settings,
                                       plant=plant)
            batches[j] = here + there
            tick(len(batches[j]))
    except BaseException:  # an interrupt among them: the worker's batch is not waited for
        if pool is not None:
            for proc in list((getattr(pool, "_processes", None) or {}).values()):
                proc.terminate()
        raise
    finally:
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)
    bar.close()
    results: list[RunResult] = []
    for (cls, group), batch in zip(jobs, batches):
        if warnings is not None:
            for r in batch:
                r.config["warnings"] = list(warnings.get(r.case, []))
        results.extend(batch)
    return results


def main_is_spawn_safe() -> bool:
    """Whether a spawned worker may start from this process: its main module is not run again there.

    A spawned process imports the parent's main script (not a package's
    ``__main__``, not a notebook or ``python -c``) and so runs its top-level
    code, unless that code sits under ``if __name__ == "__main__":``. The
    ``bench`` console script and pytest guard theirs; a user's script that
    calls :func:`bench.run_matrix` at its top level may not, and then every
    batch runs in this process (the same runs, one core).
    """
    import ast

    main = sys.modules.get("__main__")
    name = getattr(getattr(main, "__spec__", None), "name", None) or ""
    path = getattr(main, "__file__", None)
    if name.endswith("__main__") or not path:
        return True
    try:
        tree = ast.parse(Path(path).read_text())
    except (OSError, SyntaxError, UnicodeDecodeError, ValueError):
        return False
    tests = (ast.unparse(node.test) for node in tree.body if isinstance(node, ast.If))
    return any("__name__" in test and "__main__" in test for test in tests)


class _StoredRun:
    """A run read back from its trace file, shaped as a :class:`RunResult` for the recordings."""

    def __init__(self, trace, summary):
        self.trace = {k: trace[k].to_numpy() for k in trace.columns}
        self.controller, self.case, self.disturbance = summary["controller"], summary["case"], summary["disturbance"]
        self.status, self.message, self.t_end = summary["status"], summary.get("message", ""), summary["t_end"]
        self.config = summary.get("config") or {}


def write_results(results: list[RunResult], controllers, out: Path, recordings: bool,
                  argv: list[str] | None = None, started=None, *, kept: Sequence[tuple[Any, dict]] = (),
                  git: dict | None = None, previous: dict | None = None, verbose: bool = True) -> dict[str, float]:
    """Traces (Parquet; with ``recordings`` also MCAP and the ``.rrd`` per cell), metrics, manifest.

    ``kept``: the folder's other runs, ``(trace, summary)`` pairs read back:
    the metrics table and the manifest list them with the new runs, and the
    recordings of the cells the new runs touch are rewritten with them. Per-run
    files are written by a thread pool (zstd, Arrow and Parquet release the
    GIL) while this thread writes the Rerun recordings; each file is a pure
    function of its run, so the output does not depend on the scheduling.
    ``argv`` (the command line), ``started`` (an aware UTC ``datetime``) and
    ``git`` (:func:`bench.logs.manifest.git_state` before the run) go to
    ``DIR/manifest.json``. Returns the seconds spent per kind of output.
    """
    import os
    from concurrent.futures import ThreadPoolExecutor

    from bench.logs.manifest import utc_now, write_manifest
    from bench.logs.mcap_io import MCAP_NAME, write_mcap
    from bench.logs.recordings import recording_path, write_recordings
    from bench.logs.traces import TRACE_NAME, run_dir

    started = started or utc_now()
    units = {cls.name: getattr(cls, "signal_units", {}) for cls in controllers}
    timings: dict[str, float] = {"parquet": 0.0, "mcap": 0.0, "rrd": 0.0}

    def per_run(r: RunResult) -> tuple[list[Path], float, float]:
        t_a = time.perf_counter()
        paths = [write_trace(r, out, units.get(r.controller))]
        t_b = time.perf_counter()
        if recordings:
            paths.append(write_mcap(r, out, units.get(r.controller, {})))
        return paths, t_b - t_a, time.perf_counter() - t_b

    touched = {(r.case, r.disturbance) for r in results}
    stored = [_StoredRun(t, s) for t, s in kept]
    t_logs = time.perf_counter()
    with ThreadPoolExecutor(max_workers=max(1, min(4, os.cpu_count() or 1))) as pool, _cancel_on_error(pool):
        futures = [pool.submit(per_run, r) for r in results]
        t_rrd = time.perf_counter()
        rrd_paths = write_recordings(results + [s for s in stored if (s.case, s.disturbance) in touched], out) \
            if recordings else []
        timings["rrd"] = time.perf_counter() - t_rrd
        files = {}
        for r, fut in zip(results, futures):
            paths, t_parquet, t_mcap = fut.result()
            files[(r.controller, r.case, r.disturbance)] = paths
            timings["parquet"] += t_parquet
            timings["mcap"] += t_mcap
    timings["traces_and_logs_wall"] = time.perf_counter() - t_logs
    for s in stored:  # the files each kept run has on disk
        d = run_dir(out, s.controller, s.case, s.disturbance)
        files[(s.controller, s.case, s.disturbance)] = [p for p in (d / TRACE_NAME, d / MCAP_NAME) if p.is_file()]
    cells = {(r.case, r.disturbance) for r in results} | {(s.case, s.disturbance) for s in stored}
    all_rrd = sorted({*rrd_paths, *(p for c, d in cells if (p := recording_path(out, c, d)).is_file())})
    df = metrics_table([(r.trace, run_summary(r)) for r in results] + [(t, s) for t, s in kept])
    write_metrics(df, out)
    write_manifest(out, results, argv=argv, started=started, files=files, recordings=all_rrd, timings=timings,
                   git=git, kept=[s for _, s in kept], previous=previous)
    if recordings and verbose:
        size = sum(p.stat().st_size for r in results for p in files[(r.controller, r.case, r.disturbance)]
                   if p.suffix == ".mcap")
        size_rrd = sum(p.stat().st_size for p in rrd_paths)
        print(f"logs: {len(results)} MCAP ({size / 1e6:.1f} MB), {len(rrd_paths)} recordings "
              f"({size_rrd / 1e6:.1f} MB); traces and logs written in {timings['traces_and_logs_wall']:.2f} s",
              file=sys.stderr)
    return timings


@contextlib.contextmanager
def _cancel_on_error(pool):
    """On an exception (an interrupt) the pool's queued writes are dropped, not run first (the folder is discarded)."""
    try:
        yield
    except BaseException:
        pool.shutdown(wait=False, cancel_futures=True)
        raise


def _summary(results: list[RunResult], wall: float, kept: int = 0) -> tuple[str, str]:
    """The per-run lines and the one summary line."""
    lines = []
    for r in results:
        e = position_error(r.trace)
        final = f"{e[-1]:.3g}" if len(e) else "nan"
        lines.append(f"  {r.controller:<15} {r.case:<12} {r.disturbance:<11} {r.status:<9} t_end={r.t_end:6.2f} s  "
                     f"final error={final} m" + (f"  ({r.message})" if r.message else ""))
    counts = {s: sum(r.status == s for r in results) for s in STATUSES}  # the envelope's only when they occur
    counts = {k: v for k, v in counts.items() if v or k in ("ok", "diverged", "singular", "error")}
    line = f"{counted(len(results), 'run')} in {wall:.1f} s: " + ", ".join(f"{v} {k}" for k, v in counts.items())
    if kept:
        line += f" ({counted(kept, 'other run')} kept in the folder)"
    return "\n".join(lines), line


def _shipped_cases(cases) -> set[str]:
    """The ids of the cases read from the data folder (``datasets/cases/``): their feasibility warnings are
    known properties of the benchmark (the paper's circle is tighter than the vehicle turns), stated once on
    the results page rather than on every run's console."""
    from bench.scenarios.tables import data_dir

    folder = (data_dir() / "cases").resolve()
    return {c.id for c in cases if getattr(c, "source", "") and Path(c.source).resolve().parent == folder}


def _shown(path: str | Path) -> str:
    """A file as a console line names it: from the current folder, else ``datasets/...`` (the data folder)."""
    from bench.scenarios.tables import data_dir

    p = Path(path).resolve()
    for base, prefix in ((Path.cwd().resolve(), ""), (data_dir().resolve(), "datasets/")):
        try:
            return prefix + p.relative_to(base).as_posix()
        except ValueError:
            pass
    return str(path)


def execute(plan: Plan, *, clean: bool = False, quiet: bool = False, report: bool | None = None,
            argv: list[str] | None = None, log=print) -> list[RunResult]:
    """Simulate ``plan`` and write its results folder (merged, or replaced with ``clean``) and report.

    ``report``: write the report (default: for a suite). ``quiet``: print only
    the summary line on stdout (warnings still go to stderr; no progress bar,
    no per-run lines, no note on the logs written). Returns the runs just made.
    """
    from bench.logs.folder import ResultsFolder, check_coherent, check_writable, previous_manifest_rows, read_runs
    from bench.logs.manifest import git_state, utc_now

    report = plan.matrix if report is None else report
    check_writable(plan.out, "option '--out'")  # before anything runs: not a traceback after the simulation
    if report:
        check_writable(plan.reports_dir, "option '--reports-dir'")
    started = utc_now()
    git = git_state()  # before anything is written: "uncommitted changes" means the tree was dirty before the run
    warn = lambda m: print(m, file=sys.stderr)  # noqa: E731  (warnings, on stderr, also with quiet)
    stated = _shipped_cases(plan.cases) if report else set()  # the page states their warnings once
    for w in dict.fromkeys(w for cid, ws in plan.warnings.items() if cid not in stated for w in ws):
        warn(f"warning: {w}")
    if plan.matrix:  # a suite takes every registered law (case, disturbance): say which plugin it cannot take
        for b in registry.broken_plugins():
            warn(f"warning: {b.message}; not in this run")
    controllers, cases, disturbances, params, settings = plan
    with ResultsFolder(plan.out, clean=clean) as folder:
        for p in folder.removed_temporaries:
            warn(f"removed {p} (left by a run that was killed)")
        if not clean:
            check_coherent(plan.out, folder.stored, planned_configs(plan))
        new_keys = {(cls.name, c.id, d.id) for cls in controllers for c in cases for d in disturbances}
        others = [r for k, r in folder.stored.items() if k not in new_keys]
        for r in others:
            if r.problem:
                warn(f"warning: {r.problem}")
        renderer = pairs = None
        if report:
            from bench.report.figures import CellRenderer, auto_workers

            workers = auto_workers(len(cases) * len(disturbances))
            if workers > 1:  # the figures' worker processes start now: their start-up overlaps the simulation
                renderer = CellRenderer(workers)
        try:
            t0 = time.perf_counter()
            results = run_plan(controllers, cases, disturbances, params, settings, progress=not quiet,
                               model=plan.model, gains=plan.gains, warnings=plan.warnings, plant=plan.plant)
            if plan.suite is not None:  # which claims apply travels with every run (bench check, the report)
                for r in results:
                    r.config["suite"] = {"id": plan.suite.id, "claims": list(suite_claim_ids(plan.suite))}
            problems: list[str] = []
            kept = read_runs([r.path for r in others if r.problem is None], problems)
            for p in problems:
                warn(f"warning: {p}")
            if report:  # the report is made from memory, from what the trace files will hold (not read back)
                from bench.logs.traces import stored_pair

                units = {cls.name: getattr(cls, "signal_units", {}) for cls in controllers}
                pairs = [stored_pair(r, units.get(r.controller)) for r in results]
                pairs += [({k: v.to_numpy() for k, v in t.items()}, s) for t, s in kept]
                if renderer is not None:  # the figures are drawn while this process writes the logs
                    from bench.report.figures import runs_from_pairs

                    renderer.submit(runs_from_pairs(pairs), plan.reports_dir, df=metrics_table(pairs))
            write_results(results, controllers, folder.write_dir, recordings=plan.recordings,
                          argv=argv or list(sys.argv), started=started, kept=kept, git=git,
                          previous={} if clean else previous_manifest_rows(plan.out), verbose=not quiet)
            try:
                folder.commit()
                if report:
                    from bench.report.build import write_report

                    write_report(plan.out, plan.reports_dir, renderer=renderer, runs=pairs)
            except KeyboardInterrupt:
                if not folder.committed:
                    raise
                raise KeyboardInterrupt(f"the results in {plan.out} are complete" + (
                    f", the report in {plan.reports_dir} is not: `bench report {plan.out} --reports-dir "
                    f"{plan.reports_dir}`" if report else "")) from None
        finally:
            if renderer is not None:
                renderer.close()
    lines, line = _summary(results, time.perf_counter() - t0, len(kept))
    if quiet:
        log(line)
        return results
    log(lines)
    log(line)
    log(f"results in {plan.out}" + ("" if not report else f", report in {plan.reports_dir}"))
    if plan.matrix:
        claims, sid = suite_claim_ids(plan.suite), plan.suite.id
        if not claims:
            log(f"suite '{sid}': none of the paper's claims applies (see {_shown(plan.suite.source)}); "
                "nothing to check")
        else:
            log(f"suite '{sid}': {len(claims)} of the paper's claims apply; check them with `bench check {plan.out}`")
    return results


def run_command(*, argv: list[str] | None = None, clean: bool = False, quiet: bool = False, no_report: bool = False,
                **options: Any) -> int:
    """``bench run``: :func:`plan_runs` with the options, then :func:`execute` (:mod:`bench.cli.run` calls it)."""
    from bench.logs.folder import scan

    plan = plan_runs(**options)
    if not clean:  # the folder's other runs are read back for its metrics and report: count them in the budget
        new_keys = {(cls.name, c.id, d.id) for cls in plan.controllers for c in plan.cases for d in plan.disturbances}
        kept_bytes = sum(_stored_bytes(r.summary) for key, r in scan(plan.out).items()
                         if key not in new_keys and r.summary is not None)
        if kept_bytes:
            plan.check_budget(kept_bytes)
    existed = {p: p.exists() for p in (plan.out, plan.reports_dir)}
    try:
        execute(plan, clean=clean, quiet=quiet, report=plan.matrix and not no_report, argv=argv)
    except BaseException as exc:
        if not existed[plan.reports_dir]:  # the folders a report that was not written created, empty: gone
            _remove_empty_tree(plan.reports_dir)
        if isinstance(exc, KeyboardInterrupt):  # bench.cli.main prints it on one line: what the folder holds
            raise KeyboardInterrupt(str(exc) or (f"{plan.out} is as it was before the run" if existed[plan.out]
                                                 else f"nothing written to {plan.out}")) from None
        raise
    return 0


def _remove_empty_tree(path: Path) -> None:
    """Remove ``path`` and the folders under it, if they hold no file."""
    import os

    if not path.is_dir() or path.is_symlink():
        return
    for root, _, _ in sorted(os.walk(path), key=lambda w: -len(w[0])):
        with contextlib.suppress(OSError):
            os.rmdir(root)


def _stored_bytes(summary: Mapping[str, Any]) -> float:
    """The in-memory size of a stored trace, from its metadata (rows from t_end and the log rate, its columns)."""
    settings = (summary.get("config") or {}).get("settings") or {}
    try:
        rows = float(summary.get("t_end") or 0.0) * float(settings.get("log_rate") or 100.0) + 2
    except (TypeError, ValueError):
        rows = 0.0
    return rows * len(summary.get("units") or {}) * 8.0
