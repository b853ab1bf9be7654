"""``bench leaderboard``: every law ranked per suite, at its defaults and tuned, in rank groups on common draws.

A leaderboard file (``datasets/leaderboards/<id>.toml``, see
``datasets/leaderboards/leaderboard.toml``) is a sweep file (:mod:`bench.studies.sweep`:
controllers, cases, disturbances, replicates, seed, the ``[plant]``,
``[disturbance]`` and ``[initial_state]`` dispersions, ``[metrics]``,
``[variants]``) with a list of ``suites``: for each suite a sweep runs under
that suite's settings (control period, actuator set, measurement noise),
plant and parameter set, the controllers' nominal model and the suite's gains
files per law (``datasets/suites/<suite>.toml``), into
``build/leaderboard/<id>-<suite>/`` (resumable: a rerun computes only what
changed). Cases and disturbances are the file's when it lists them, else each
suite's own. The draws of a replicate are keyed by (sweep id, case,
disturbance, replicate), never by the law: every entry meets the same plants,
disturbances, initial states and noise (common random numbers). These are the
*test draws*; tuning (``bench tune --suite``) draws under another key.

Entries: every law of ``controllers`` at its defaults (the suite's gains file
where the suite names one), and, when ``tuned = true`` (the default) and a
file ``<gains dir>/<suite>/<law>.toml`` exists (``bench tune --suite S
--controller L --budget N`` writes them; the gains dir is the data folder's
``gains/`` unless ``--gains-dir``), the same law tuned, ``law@tuned``, with
that file's ``[tuning]`` (budget, sampler, seed, best tuning score) on the page.
``run_leaderboard(..., tune=N)`` (``bench leaderboard --tune N``) first tunes
every law without such a file with budget ``N`` (:func:`tune_entries`).

A third-party law (installed as a plugin) joins with ``entries``
(``bench leaderboard --controller NAME [--gains FILE]``): the same protocol for
that entry alone, in the shipped laws' folders (their chunks are kept, so only
the entry is computed), merged into the page, with its manifest
(``<out>/entries/<NAME>.json``: the distribution and version that provide the
law, its gains file and digest, the fingerprints of its runs).

The statistics (stratified bootstrap, paired comparisons, rank groups) are
:mod:`bench.analysis.ranking`'s, the tables :mod:`bench.studies.leaderboard_tables`',
the page :mod:`bench.studies.leaderboard_page`'s; ``docs/leaderboard.md`` states the protocol.
"""

from __future__ import annotations

import hashlib
import json
import math
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from bench import registry
from bench.errors import ScenarioError
from bench.scenarios.tables import data_dir, read_toml
from bench.studies.leaderboard_page import _command
from bench.studies.leaderboard_tables import law_distribution, law_information, tuning_info

__all__ = ["DEFAULT_OUT", "Entry", "Leaderboard", "entry_manifest", "law_information", "leaderboard_path",
           "leaderboard_table",
           "load_leaderboard", "run_leaderboard", "stage", "tune_entries", "tuning_info", "write_leaderboard"]

DEFAULT_OUT = Path("build/leaderboard")
#: keys a leaderboard takes from each suite, never from its own file
_SUITE_ONLY = ("params", "model", "simulation.actuators", "noise")
TUNED = "tuned"  #: the label of a tuned entry (``law@tuned``)


@dataclass(frozen=True)
class Entry:
    """A third-party entry: a registered law (a plugin), with a gains file or its defaults."""

    name: str
    gains: str = ""  #: gains file, empty for the defaults


@dataclass(frozen=True)
class Leaderboard:
    """A leaderboard file resolved: one sweep per suite, and how the page is computed."""

    id: str
    title: str
    source: str
    suites: tuple[str, ...]
    sweeps: tuple[Any, ...]  #: a :class:`bench.studies.sweep.SweepSpec` per suite
    tube: float  #: m, the score's cap
    bootstrap: int  #: resamples of the intervals
    reports_file: str  #: file name of the page in the reports folder
    tuned: bool = True  #: rank ``law@tuned`` where a tuned gains file exists
    gains_dir: str = ""  #: where the tuned gains files are (``<dir>/<suite>/<law>.toml``)
    entries: tuple[Entry, ...] = ()  #: third-party entries


def leaderboard_path(name_or_path: str | Path) -> Path:
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        return p
    return data_dir() / "leaderboards" / f"{name_or_path}.toml"


def stage(message: str, on: bool = True) -> None:
    """A progress line (stderr, one per stage; ``-q`` silences it)."""
    if on:
        print(f"leaderboard: {message}", file=sys.stderr, flush=True)


def tuned_path(gains_dir: str | Path, suite: str, law: str) -> Path:
    """Where the tuned gains of ``law`` on ``suite`` are: ``<gains dir>/<suite>/<law>.toml``."""
    return Path(gains_dir or data_dir() / "gains") / suite / f"{law}.toml"


def load_leaderboard(name_or_path: str | Path = "leaderboard", *, entries=(), gains_dir: str | Path = "",
                     tuned: bool | None = None) -> Leaderboard:
    """Read and resolve a leaderboard file; bad input is a one-line :class:`ScenarioError`.

    ``entries``: third-party :class:`Entry` objects ranked beside the file's
    laws; ``gains_dir``: where tuned gains files are (default the data
    folder's ``gains/``); ``tuned``: override the file's ``tuned``."""
    from bench.scenarios.suites import resolve_suite
    from bench.studies.sweep import parse_sweep

    path = leaderboard_path(name_or_path)
    where = str(path)
    table = dict(read_toml(path))
    lb_id = table.setdefault("id", path.stem)
    suites = table.pop("suites", ["paper"])
    if not (isinstance(suites, list) and suites and all(isinstance(s, str) and s for s in suites)
            and len(set(suites)) == len(suites)):
        raise ScenarioError(f"{where}: field 'suites': found {suites!r}, expected a list of distinct suite names")
    tube = table.pop("tube", 1.0)
    if isinstance(tube, bool) or not isinstance(tube, (int, float)) or not (math.isfinite(tube) and tube > 0):
        raise ScenarioError(f"{where}: field 'tube': found {tube!r}, expected a positive number (m)")
    boot = table.pop("bootstrap", 2000)
    if isinstance(boot, bool) or not isinstance(boot, int) or boot < 100:
        raise ScenarioError(f"{where}: field 'bootstrap': found {boot!r}, expected an integer >= 100")
    reports_file = table.pop("reports_file", "leaderboard.md")
    if not (isinstance(reports_file, str) and reports_file.endswith(".md") and "/" not in reports_file):
        raise ScenarioError(f"{where}: field 'reports_file': found {reports_file!r}, expected a file name "
                            "ending in .md")
    file_tuned = table.pop("tuned", True)
    if not isinstance(file_tuned, bool):
        raise ScenarioError(f"{where}: field 'tuned': found {file_tuned!r}, expected true or false")
    tuned = file_tuned if tuned is None else bool(tuned)
    for key in ("params", "model"):
        if key in table:
            raise ScenarioError(f"{where}: field '{key}': a leaderboard takes each suite's plant and model, "
                                f"expected no '{key}'")
    entries = tuple(entries)
    for e in entries:
        if e.name not in registry.controllers:
            raise ScenarioError(f"option '--controller': found {e.name!r}, expected a registered controller "
                                f"({', '.join(registry.controllers.names())})")
        if e.name in table.get("controllers", ()):
            raise ScenarioError(f"option '--controller': found {e.name!r}, expected a law not already in "
                                f"{where}'s controllers")
    sweeps = []
    for name in suites:
        try:
            suite = resolve_suite(name)
        except LookupError as exc:
            raise ScenarioError(f"{where}: field 'suites': found {name!r}, expected a suite ({exc})") from None
        sub = dict(table, id=f"{lb_id}-{suite.id}", params=suite.params, model=suite.model)
        for key, kind in (("cases", registry.cases), ("disturbances", registry.disturbances)):
            if key not in table:  # each suite's own (empty in a suite: every registered one)
                sub[key] = list(getattr(suite, key)) or kind.names()
        controllers = list(table.get("controllers", ["smc"])) + [e.name for e in entries]
        variants = dict(table.get("variants", {}))
        if tuned:
            for law in [c for c in controllers if "@" not in c]:
                p = tuned_path(gains_dir, suite.id, law)
                if p.is_file() and f"{law}@{TUNED}" not in controllers:  # a variant of the file of that name wins
                    controllers.append(f"{law}@{TUNED}")
                    variants[f"{law}@{TUNED}"] = str(p)
        sub["controllers"], sub["variants"] = controllers, variants
        spec = parse_sweep(sub, where, plant=suite.plant)
        sim = suite.simulation
        if spec.simulation.duration is not None:
            sim = replace(sim, duration=spec.simulation.duration)
        spec = replace(spec, simulation=sim, title=f"{table.get('title', lb_id)}: suite {suite.id}",
                       variants=_with_entry_gains(_with_suite_gains(spec, suite), entries))
        sweeps.append(spec)
    return Leaderboard(lb_id, str(table.get("title", "")), where, tuple(suites), tuple(sweeps), float(tube),
                       int(boot), reports_file, tuned, str(gains_dir or ""), entries)


def _with_entry_gains(variants: tuple, entries) -> tuple:
    """An entry with ``--gains`` runs under its own name with that file's gains (checked by the law's gains
    dataclass, as a variant's are)."""
    from bench.studies.sweep import Variant, resolve_variants

    files = {}
    for e in entries:
        if e.gains:
            (v,) = resolve_variants((f"{e.name}@gains",), {f"{e.name}@gains": e.gains}, "option '--gains'")
            files[e.name] = v
    return tuple(Variant(v.name, v.base, files[v.name].gains_file, files[v.name].overrides)
                 if v.name == v.base and v.name in files else v for v in variants)


def _with_suite_gains(spec, suite) -> tuple:
    """The sweep's variants with the suite's gains files (``gains = { law = "file" }``) for its plain laws."""
    from bench.scenarios.gains import suite_gains
    from bench.studies.sweep import Variant

    variants = list(spec.variants) or [spec.variant(c) for c in spec.controllers]
    if not suite.gains:
        return tuple(variants)
    own = suite_gains(suite)
    files = suite.gains_files()
    out = []
    for v in variants:
        if v.name == v.base and v.name in own:  # a plain law: the suite's file (a variant keeps its own)
            v = Variant(v.name, v.name, files[v.name].as_posix(), tuple(sorted(own[v.name].items())))
        out.append(v)
    return tuple(out)


def _sweep_with(spec, controllers):
    """``spec`` restricted to ``controllers`` (its draws unchanged: the sweep id is the same)."""
    return replace(spec, controllers=tuple(controllers),
                   variants=tuple(v for v in spec.variants if v.name in controllers))


def run_leaderboard(lb: Leaderboard, out: Path = DEFAULT_OUT, workers: int | None = None, progress: bool = True,
                    log=print) -> dict[str, Path]:
    """Run (or resume) each suite's sweep; returns suite -> its ``runs.parquet``.

    Progress: a line per suite (stderr) and, when stderr is not a terminal, a
    line a minute from the sweep (:class:`bench.studies.sweep.PipeProgress`)."""
    from bench.studies.sweep import run_sweep

    files = {}
    t0 = time.perf_counter()
    for k, (suite, spec) in enumerate(zip(lb.suites, lb.sweeps), 1):
        n = len(spec.controllers) * spec.runs_per_controller()
        stage(f"suite {suite} ({k} of {len(lb.suites)}): {len(spec.controllers)} entries x "
              f"{spec.runs_per_controller()} runs = {n} runs", progress)
        manifest = run_sweep(spec, Path(out) / spec.id, workers=workers, progress=progress, log=log)
        stage(f"suite {suite}: {manifest['computed_runs']} runs computed, {manifest['resumed_runs']} kept, "
              f"{manifest['wall_time']:.0f} s (total {time.perf_counter() - t0:.0f} s)", progress)
        files[suite] = Path(manifest["runs_file"])
        for e in lb.entries:
            _write_manifest(lb, e, spec, Path(out), manifest)
    return files


def tune_entries(lb: Leaderboard, budget: int, gains_dir: str | Path, reports_dir: Path | None,
                 workers: int | None = None, progress: bool = True, laws=None, out: Path = DEFAULT_OUT) -> list[Path]:
    """Tune every plain law of every suite with ``budget`` trials where no tuned file of at least that budget
    exists (:func:`bench.studies.tune_suite.tune_suite_law`, on its tuning draws, its studies under
    ``<out>/tune``: an interrupted tuning resumes); a law declaring no tunable gains (``policy``: its gain is a
    file) is skipped with a line, ranked at its gains. Returns the gains files written."""
    from bench.control import tunable_gains
    from bench.studies.sweep import executor_for
    from bench.studies.tune_suite import tune_suite_law

    written = []
    t0 = time.perf_counter()
    pool = executor_for("local", workers=workers, keep=True)  # one pool for every tuning: workers start once
    try:
        for suite, spec in zip(lb.suites, lb.sweeps):
            plain = [c for c in spec.controllers if "@" not in c and (laws is None or c in laws)]
            for k, law in enumerate(plain, 1):
                if not tunable_gains(registry.controllers.get(spec.variant(law).base)):  # policy: a file, no gain
                    stage(f"tune {suite} {law}: nothing to tune (the law declares no tunable gains)", progress)
                    continue
                path = tuned_path(gains_dir, suite, law)
                if path.is_file() and int(tuning_info(path).get("budget", 0) or 0) >= budget:
                    stage(f"tune {suite} {law}: kept {path} (budget {tuning_info(path).get('budget')})", progress)
                    continue
                stage(f"tune {suite} {law} ({k} of {len(plain)}): {budget} trials (total "
                      f"{time.perf_counter() - t0:.0f} s)", progress)
                tune_suite_law(suite, law, budget, leaderboard=lb, gains_out=path, out=Path(out) / "tune",
                               trials_dir=None if reports_dir is None else Path(reports_dir) / "tune",
                               workers=workers, progress=progress, pool=pool)
                written.append(path)
    finally:
        pool.close()
    return written


def entry_manifest(lb: Leaderboard, entry: Entry, spec, sweep_manifest: dict | None = None) -> dict[str, Any]:
    """What identifies a third-party entry's results: the law's provider, gains, information, runs."""
    import inspect

    cls = registry.controllers.get(entry.name)
    dist, version = law_distribution(entry.name)
    gains_digest = hashlib.sha256(Path(entry.gains).read_bytes()).hexdigest()[:16] if entry.gains else ""
    names = [c for c in spec.controllers if c.split("@", 1)[0] == entry.name]
    return {"entry": entry.name, "distribution": dist, "version": version, "module": cls.__module__,
            "source": (inspect.getsourcefile(cls) and Path(inspect.getsourcefile(cls)).name) or "",
            "gains": Path(entry.gains).name if entry.gains else "defaults", "gains_sha256": gains_digest,
            "information": law_information(entry.name), "leaderboard": lb.id, "suite": spec.id,
            "runs": {n: spec.runs_per_controller() for n in names},
            "fingerprints": {n: spec.fingerprint(n) for n in names},
            "sweep_wall_time": (sweep_manifest or {}).get("wall_time")}


def _write_manifest(lb, entry, spec, out: Path, sweep_manifest) -> None:
    from bench.logs.atomic import atomic_write_text

    path = out / "entries" / f"{entry.name}.json"
    old = json.loads(path.read_text()) if path.is_file() else {}
    old = old if isinstance(old, dict) and old.get("leaderboard") == lb.id else {}
    old.setdefault("suites", {})[spec.id] = entry_manifest(lb, entry, spec, sweep_manifest)
    old.update(entry=entry.name, leaderboard=lb.id)
    atomic_write_text(path, json.dumps(old, indent=2, sort_keys=True, default=str) + "\n")


def leaderboard_table(runs, tube: float = 1.0, bootstrap: int = 2000, seed: int = 0, information=None):
    """Per case, every entry in rank groups (:func:`bench.studies.leaderboard_tables.leaderboard_table`)."""
    from bench.studies.leaderboard_tables import leaderboard_table as table

    return table(runs, tube, bootstrap, seed, information)


def write_leaderboard(lb: Leaderboard, files: dict[str, Path], reports_dir: Path | None,
                      progress: bool = False) -> tuple[Path | None, dict]:
    """Compute each suite's tables from its runs, draw the figures and write the page (atomically);
    returns (page, suite -> :class:`bench.studies.leaderboard_tables.SuiteTables`)."""
    import pandas as pd

    from bench.logs.atomic import atomic_write_text
    from bench.studies.leaderboard_page import leaderboard_markdown, write_figures
    from bench.studies.leaderboard_tables import suite_tables

    tables = {}
    for suite, spec in zip(lb.suites, lb.sweeps):
        t0 = time.perf_counter()
        runs = pd.read_parquet(files[suite])
        info = {c: law_information(c, spec.variant(c).base) for c in spec.controllers}
        tables[suite] = suite_tables(runs, lb.tube, lb.bootstrap, spec.seed, spec.simulation.actuators.is_ideal,
                                     list(spec.controllers), info)
        stage(f"suite {suite}: tables in {time.perf_counter() - t0:.1f} s", progress)
    page = None
    if reports_dir is not None:
        figures = write_figures(lb, tables, Path(reports_dir))
        page = Path(reports_dir) / lb.reports_file
        atomic_write_text(page, leaderboard_markdown(lb, tables, figures, Path(reports_dir)))
    return page, tables
