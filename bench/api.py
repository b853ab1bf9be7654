"""The Python API: one cell, the matrix, a results folder, in three lines.

>>> import bench
>>> run = bench.run("smc", "offset-line", "constant")    # one cell -> Run (.trace DataFrame, .status, .metrics)
>>> table = bench.run_matrix(controllers=["smc", "lqr"])  # the matrix -> tidy metrics DataFrame, nothing written
>>> ds = bench.load("datasets/runs")                     # a results folder (bench.datasets.load)

Keyword options mirror ``bench run``'s (``duration``, ``dt``,
``control_period``, ``log_rate`` in s and Hz; ``suite``, ``scenario``,
``gains`` (a gains file, or ``{controller: {gain: value}}``), ``plant``,
``params``, ``model``, ``actuators`` (a preset id, a preset file or a table),
``noise`` (a ``[noise]`` table), ``max_memory`` (GiB), ``max_steps``): they go
to the one planner :func:`bench.studies.matrix.plan_runs`, so validation and
errors are the command line's: bad input raises a
:class:`bench.errors.InputError` (or a subclass) carrying the same one-line
message, in the API's words (``keyword 'control_period'`` where the command
line says ``option '--control-period'``); an unknown keyword is one such line
naming it and the accepted ones. Nothing is written: the traces stay in memory.
"""

from __future__ import annotations

import difflib
import inspect
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from bench.errors import InputError

__all__ = ["Run", "load", "run", "run_matrix"]


@dataclass
class Run:
    """One run: what :func:`run` returns."""

    controller: str
    case: str
    disturbance: str
    status: str  #: ok | diverged | singular | error
    message: str  #: why a run stopped early ("" when ok)
    t_end: float  #: s
    trace: Any  #: pandas DataFrame, one row per logged sample (columns and units: datasets/README.md)
    metrics: dict[str, Any]  #: the metrics table's columns for this run (as in metrics.csv)
    config: dict[str, Any] = field(default_factory=dict)  #: everything that defined the run (as logged)
    warnings: list[str] = field(default_factory=list)  #: feasibility warnings of its case
    result: Any = None  #: the :class:`bench.sim.harness.RunResult` itself

    def __repr__(self) -> str:
        return (f"Run({self.controller} x {self.case} x {self.disturbance}: {self.status}, t_end {self.t_end:g} s, "
                f"{len(self.trace)} {'row' if len(self.trace) == 1 else 'rows'})")


#: keywords of :func:`bench.studies.matrix.plan_runs` the API does not take: nothing is written, nothing recorded
_NOT_API = frozenset({"recordings", "out", "reports_dir"})
_FLAG = re.compile(r"--([a-z][a-z0-9-]*)(?: ([A-Z]+)\b)?")


def _accepted(fixed: tuple[str, ...]) -> list[str]:
    """The keyword options of the planner, less ``fixed`` (the function's own arguments) and :data:`_NOT_API`."""
    from bench.studies.matrix import plan_runs

    return [n for n in inspect.signature(plan_runs).parameters if n not in _NOT_API and n not in fixed]


def _check_keywords(function: str, options: dict[str, Any], fixed: tuple[str, ...], own: tuple[str, ...]) -> None:
    """An unknown keyword is one line naming it and the accepted ones (``own``, the function's arguments, and the
    options), not a bare ``TypeError``."""
    accepted = _accepted(fixed)
    for name in options:
        if name not in accepted:
            close = difflib.get_close_matches(name, list(own) + accepted, n=1, cutoff=0.6)
            hint = f"did you mean '{close[0]}'? " if close else ""
            raise InputError(f"bench.{function}: unknown keyword {name!r}; {hint}expected one of: "
                             + ", ".join(list(own) + accepted))


def _api_message(text: str, accepted: list[str]) -> str:
    """The planner's message in the API's words: ``option '--control-period'`` becomes ``keyword
    'control_period'``, a hint ``--max-memory GIB`` becomes ``max_memory=GIB`` (flags the API has no keyword for
    are left as they are)."""
    text = re.sub(r"option '--([a-z][a-z0-9-]*)'", lambda m: f"keyword '{m.group(1).replace('-', '_')}'", text)

    def flag(m: re.Match) -> str:
        name = m.group(1).replace("-", "_")
        if name not in accepted:
            return m.group(0)
        return f"{name}={m.group(2) or '...'}"

    return _FLAG.sub(flag, text)


def _simulate(**options: Any):
    from bench.studies.matrix import plan_runs, run_plan

    try:
        plan = plan_runs(recordings=False, **options)
    except InputError as exc:  # the same error, in the API's words (its type kept: ScenarioError, LookupError, ...)
        if exc.args and isinstance(exc.args[0], str):
            exc.args = (_api_message(exc.args[0], _accepted(())), *exc.args[1:])
        raise
    results = run_plan(*plan, progress=False, model=plan.model, gains=plan.gains, warnings=plan.warnings,
                       plant=plan.plant)
    if plan.suite is not None:
        from bench.analysis.claims import suite_claim_ids

        for r in results:
            r.config["suite"] = {"id": plan.suite.id, "claims": list(suite_claim_ids(plan.suite))}
    return plan, results


def _pairs(plan, results):
    from bench.logs.traces import stored_pair

    units = {cls.name: getattr(cls, "signal_units", {}) for cls in plan.controllers}
    return [stored_pair(r, units.get(r.controller)) for r in results]


def run(controller: Any = "smc", case: Any = None, disturbance: Any = "none", **options: Any) -> Run:
    """Simulate one controller x case x disturbance (names, TOML paths or objects) and return a :class:`Run`.

    ``case`` defaults to the ``scenario`` file's, if one is given. See the
    module docstring for the options; nothing is written.
    """
    import pandas as pd

    from bench.analysis.table import metrics_table

    _check_keywords("run", options, ("controllers", "cases", "disturbances"), ("controller", "case", "disturbance"))
    plan, results = _simulate(controllers=controller, cases=case, disturbances=disturbance, **options)
    r = results[0]
    pair = _pairs(plan, results)[0]
    row = metrics_table([pair]).iloc[0].to_dict()
    trace = pd.DataFrame({k: v for k, v in pair[0].items()})
    return Run(r.controller, r.case, r.disturbance, r.status, r.message, r.t_end, trace, row, r.config,
               list(r.config.get("warnings", [])), r)


def run_matrix(controllers: Any = None, cases: Any = None, disturbances: Any = None, suite: Any = "paper",
               **options: Any):
    """Simulate a suite's matrix (default the paper's, narrowed by the lists) and return its metrics table.

    A pandas DataFrame with exactly the columns of ``metrics.csv``, one row per
    run, sorted by controller, case, disturbance; nothing is written.
    """
    from bench.analysis.table import metrics_table

    _check_keywords("run_matrix", options, ("controllers", "cases", "disturbances", "suite"),
                    ("controllers", "cases", "disturbances", "suite"))
    plan, results = _simulate(controllers=controllers, cases=cases, disturbances=disturbances, suite=suite,
                              **options)
    return metrics_table(_pairs(plan, results))


def load(path: str | Path = "datasets/runs"):
    """Open a results folder: :func:`bench.datasets.load` (``.metrics``, ``.trace(controller, case, disturbance)``)."""
    from bench.logs.dataset import load as _load

    return _load(path)
