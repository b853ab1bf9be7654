"""``bench tune --suite S --controller L --budget N``: a law's declared gains tuned with Optuna on tuning draws.

    bench tune --suite remus --controller smc --budget 30 [--leaderboard ID|FILE] [--replicates R]
               [--seed N] [--batch N] [--workers N | --executor dask --scheduler ADDR] [--storage URL]
               [--gains-dir DIR] [--trials-dir DIR] [--out DIR] [-q]

The protocol is the leaderboard's (``docs/tuning.md``); in one paragraph:

Search space
    The law's :attr:`bench.control.Controller.tunable` (bounds, log or linear
    scale, integer or real; :func:`bench.control.tunable_gains`); every other
    gain keeps its start value. The start is the gains the leaderboard ranks
    as the law's default on that suite: the suite's gains file for the law
    (``datasets/suites/<suite>.toml`` ``gains``), else the law's defaults.

Tuning draws (never the test draws)
    The leaderboard's sweep of the suite (its cases, disturbances, plant,
    disturbance and initial-state dispersions, settings), with
    ``replicates`` (default :data:`DEFAULT_REPLICATES`) per case x
    disturbance, drawn under the sweep id ``<leaderboard sweep id>~tuning``
    (:data:`DRAWS_SUFFIX`) and at replicate numbers from
    :data:`REPLICATE_OFFSET` (10^6) on: the plant, disturbance and
    initial-state draws are keyed by the sweep id
    (:func:`bench.studies.sweep.draw`) and the measurement noise and varying
    current by the replicate number (:mod:`bench.sim.noise`), so neither
    stream is the test draws' (replicates ``0 .. replicates - 1`` under the
    sweep id itself).

Objective (lower is better)
    The mean over the tuning runs of the leaderboard's per-run score
    (:func:`run_score`: ``mission_score(row, tube)`` of
    :mod:`bench.analysis.score` or :mod:`bench.analysis.metrics` once it
    exists; until then the leaderboard's capped steady-state error:
    ``min(ss_rms_error, tube)`` if the run ended ok inside the tube, else the
    tube). A trial whose gains the law refuses scores the tube.

Sampler
    One for every law: Optuna's TPE, ``TPESampler(seed=seed, multivariate=True,
    n_startup_trials=10, constant_liar=True)``. Trial 0 is the start gains
    (enqueued), so the best so far is never worse than the default on the
    tuning draws, and it counts in the budget: ``--budget 30`` is 30
    evaluations, the start included. Trials are asked ``batch`` at a time
    (default :data:`DEFAULT_BATCH`, 4, whatever the workers), evaluated in parallel through the sweep's
    executors (:mod:`bench.studies.sweep`: local processes, or a Dask
    cluster: one chunk per trial and run length) and told together: the
    result depends on the seed and the batch size, not on timing.

Storage and resume
    An Optuna study per (suite, law, problem) in ``--storage`` (default an
    SQLite file ``<out>/<suite>/<law>.db``, ``out`` default ``build/tune``; a
    database URL for many machines). The study's name carries a hash of the
    problem (draws, search space, start, score, sampler), so a rerun with
    the same problem resumes: it counts the finished trials and runs only
    the rest; a trial left running by a process of this host that is gone
    is marked failed and its parameters asked again.

Outputs (the format the leaderboard reads)
    * ``<gains-dir>/<suite>/<law>.toml`` (default ``datasets/gains``): a gains
      file (:func:`bench.scenarios.gains.load_gains`): ``controller``,
      ``[gains]`` (every gain of the law, the best trial's), ``[tuning]``:
      ``mode = "suite"``, ``suite``, ``leaderboard``, ``budget``,
      ``complete_trials``, ``trials_file`` (the CSV below), ``sampler`` (the line above), ``seed``, ``batch``,
      ``score`` (the objective's name), ``tube`` (m), ``best_score`` and
      ``start_score`` (m, the objective on the tuning draws), ``best_trial``,
      ``draws`` (the draws' sweep id), ``replicates``, ``replicate_offset``,
      ``runs_per_trial``, ``tuned`` (the names), ``study``, ``storage``.
    * ``<trials-dir>/<suite>/<law>.csv`` (default ``reports/tune``): one row
      per finished trial in trial order, columns ``trial`` (Optuna's number),
      ``score`` (m), ``best_so_far`` (m, the running minimum), ``start`` (1
      for the start gains' trial), ``refused`` (1 when the law refused the
      gains), then one column per tuned gain (its value).

Python: :func:`tune_suite_law` (``bench leaderboard --tune N`` calls it).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import socket
import sys
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any, Callable

import numpy as np

from bench import registry
from bench.control import Tunable, tunable_gains
from bench.errors import InputError

__all__ = ["DEFAULT_REPLICATES", "DRAWS_SUFFIX", "REPLICATE_OFFSET", "SAMPLER", "SuiteTuneResult", "write_gains",
           "objective_name", "run_score", "run_scores", "tuning_spec", "tune_suite_law"]

DRAWS_SUFFIX = "~tuning"  #: appended to the leaderboard's sweep id: the tuning draws' key
REPLICATE_OFFSET = 1_000_000  #: tuning replicates are numbered from here (test replicates stay below it)
DEFAULT_REPLICATES = 1  #: per case x disturbance (12 runs a trial on each shipped suite; docs/tuning.md)
N_STARTUP = 10  #: TPE's random trials before it models (Optuna's default)
DEFAULT_BATCH = 4  #: trials asked and evaluated together: fixed, so that the result is the same on any machine
SAMPLER = f"optuna TPESampler(multivariate=True, n_startup_trials={N_STARTUP}, constant_liar=True)"
DEFAULT_OUT = Path("build/tune")
DEFAULT_GAINS_DIR = Path("datasets/gains")
DEFAULT_TRIALS_DIR = Path("reports/tune")


# ---------------------------------------------------------------------------
# gains files (both modes write them; `bench run --gains` reads them)
# ---------------------------------------------------------------------------
def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        v = float(v)
        return "nan" if math.isnan(v) else ("inf" if v == math.inf else "-inf" if v == -math.inf else repr(v))
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def write_gains(path: str | Path, controller: str, gains: dict[str, float], tune_info: dict[str, Any],
                header: str = "", table: str = "tune") -> Path:
    """Write a gains file: ``controller``, ``[gains]``, ``[tune]`` (provenance; ``table``: its name, ``tuning``
    for a suite tuning, :mod:`bench.studies.tune_suite`); atomic."""
    from bench.logs.atomic import atomic_write_text

    lines = [f"# {line}".rstrip() for line in header.splitlines()]
    lines += [f"controller = {_toml_value(controller)}", "", "[gains]"]
    lines += [f"{k} = {_toml_value(v)}" for k, v in gains.items()]
    lines += ["", f"[{table}]"]
    lines += [f"{k} = {_toml_value(v)}" for k, v in tune_info.items()]
    path = Path(path)
    atomic_write_text(path, "\n".join(lines) + "\n")
    return path


# ---------------------------------------------------------------------------
# the objective
# ---------------------------------------------------------------------------
def _mission_score() -> Callable | None:
    """helper C's ``mission_score(metrics, tube)`` where it lives, else None (the fallback below)."""
    for module in ("bench.analysis.score", "bench.analysis.metrics"):
        try:
            mod = __import__(module, fromlist=["mission_score"])
        except ImportError:
            continue
        fn = getattr(mod, "mission_score", None)
        if callable(fn):
            return fn
    return None


def objective_name() -> str:
    """The per-run score in use: ``mission_score`` once it exists, else ``capped_ss_error``."""
    return "mission_score" if _mission_score() is not None else "capped_ss_error"


def run_scores(rows: list[dict[str, Any]], tube: float) -> list[float]:
    """Each run's score (m, lower is better; a sweep's rows): the leaderboard's (module docstring); never NaN."""
    fn = _mission_score()
    if fn is not None and rows:
        columns = {k: [r.get(k, math.nan) for r in rows] for k in rows[0]}
        values = [float(v) for v in fn(columns, tube)]
    else:
        values = []
        for row in rows:
            ok = row.get("status") == "ok" and float(row.get("ss_max_error", math.nan)) <= tube
            values.append(min(float(row.get("ss_rms_error", math.nan)), tube) if ok else tube)
    return [v if math.isfinite(v) else float(tube) for v in values]


def run_score(row: dict[str, Any], tube: float) -> float:
    """One run's score (m): :func:`run_scores` of one row."""
    return run_scores([row], tube)[0]


# ---------------------------------------------------------------------------
# the problem
# ---------------------------------------------------------------------------
def _suite_spec(lb, suite: str):
    if not all(hasattr(lb, k) for k in ("id", "suites", "sweeps", "tube")):
        raise TypeError(f"leaderboard: found {lb!r}, expected a bench.studies.leaderboard.Leaderboard "
                        "(load_leaderboard(ID))")
    if suite not in lb.suites:
        raise InputError(f"option '--suite': found {suite!r}, expected one of the leaderboard's suites: "
                         f"{', '.join(lb.suites)}")
    return lb, lb.sweeps[lb.suites.index(suite)]


def tuning_spec(test_spec, replicates: int = DEFAULT_REPLICATES):
    """The tuning draws' sweep: ``test_spec`` (the leaderboard's sweep of a suite) under the id ``<id>~tuning``
    with ``replicates`` per cell; its runs are numbered from :data:`REPLICATE_OFFSET` (:func:`_jobs`)."""
    return replace(test_spec, id=test_spec.id + DRAWS_SUFFIX, replicates=int(replicates), controllers=(),
                   variants=())


def _jobs(spec, variant):
    """The chunks of one trial: the sweep's plan (one chunk per run length) at the tuning replicate numbers."""
    from bench.studies.sweep import plan_jobs

    sp = replace(spec, controllers=(variant.name,), variants=(variant,), chunk_size=10 ** 9)
    return [replace(j, cells=tuple((c, d, REPLICATE_OFFSET + r) for c, d, r in j.cells)) for j in plan_jobs(sp)]


def _distributions(tunable: dict[str, Tunable]):
    import optuna

    out = {}
    for name, t in tunable.items():
        if t.integer:
            out[name] = optuna.distributions.IntDistribution(int(t.low), int(t.high), log=t.log)
        else:
            out[name] = optuna.distributions.FloatDistribution(float(t.low), float(t.high), log=t.log)
    return out


def _clamp(value: float, t: Tunable) -> float:
    v = min(max(float(value), t.low), t.high)
    return int(round(v)) if t.integer else v


@dataclass
class SuiteTuneResult:
    """What :func:`tune_suite_law` did: the best gains and where everything was written."""

    suite: str
    controller: str
    budget: int
    trials: list[dict[str, Any]]  #: the CSV's rows (finished trials, in order)
    start_score: float  #: m, the start gains on the tuning draws
    best_score: float  #: m
    best_trial: int
    gains: dict[str, Any]  #: every gain of the law, the best trial's
    start: dict[str, Any]  #: every gain of the law at the start (the suite's gains file, else the defaults)
    tuned: list[str]
    draws: str  #: the tuning draws' sweep id
    runs_per_trial: int
    study: str
    storage: str
    gains_file: Path | None
    trials_file: Path | None
    computed: int  #: trials evaluated by this call (the rest were resumed from the storage)
    wall: float  #: s
    info: dict[str, Any]  #: the gains file's [tune] table


def _problem_key(spec, law: str, start: dict, tunable: dict, seed: int, batch: int, tube: float) -> str:
    ident = {"draws": spec.id, "replicates": spec.replicates, "offset": REPLICATE_OFFSET, "law": law,
             "fingerprint": replace(spec, controllers=(law,)).fingerprint(law), "start": start,
             "tunable": {k: t.as_dict() for k, t in tunable.items()}, "score": objective_name(), "tube": tube,
             "sampler": SAMPLER, "seed": seed, "batch": batch}
    return hashlib.sha256(json.dumps(ident, sort_keys=True, default=str).encode()).hexdigest()[:12]


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


class _Ticker:
    """Progress: a line per stage; when stderr is not a terminal, a line a minute at most."""

    def __init__(self, log, every: float = 60.0):
        self.log, self.every = log, every
        self.pipe = not sys.stderr.isatty()
        self.last = time.monotonic()

    def stage(self, text: str) -> None:
        if self.log:
            self.log(text)
            self.last = time.monotonic()

    def tick(self, text: str) -> None:
        now = time.monotonic()
        if self.log and (not self.pipe or now - self.last >= self.every):
            self.last = now
            self.log(text)


def tune_suite_law(suite: str, controller: str, budget: int, *, leaderboard: Any = None,
                   replicates: int = DEFAULT_REPLICATES, seed: int | None = None, batch: int | None = None,
                   executor: str = "local", scheduler: str | None = None, workers: int | None = None,
                   storage: str | None = None, out: Path = DEFAULT_OUT, gains_dir: Path | None = DEFAULT_GAINS_DIR,
                   trials_dir: Path | None = DEFAULT_TRIALS_DIR, gains_out: Path | None = None,
                   duration: float | None = None,
                   cases: list[str] | None = None, disturbances: list[str] | None = None,
                   progress: bool | Callable[[str], None] = True, pool: Any = None) -> SuiteTuneResult:
    """Tune ``controller``'s declared gains on ``suite``'s tuning draws with ``budget`` trials (module docstring).

    ``leaderboard``: the :class:`bench.studies.leaderboard.Leaderboard` whose sweep of ``suite`` defines the
    draws (``load_leaderboard(ID)``; the leaderboard calls the tuning, not the other way round). ``cases``,
    ``disturbances``, ``duration``: a subset of its cases and
    disturbances, a shorter run (s; tests). ``gains_dir``, ``trials_dir``: None writes nothing there;
    ``gains_out``: the gains file itself (instead of ``<gains_dir>/<suite>/<law>.toml``).
    ``progress``: a callable taking a line, True (lines on stderr) or False. ``pool``: an executor of
    :func:`bench.studies.sweep.executor_for` made with ``keep=True``, used and left open (the caller closes it):
    one pool for many tunings saves each its workers' start-up (imports, the compiled loops' cache, about
    15 CPU-s a worker); default a new one, closed at the end.
    """
    import optuna

    from bench.studies.sweep import Variant, executor_for

    for name, value in (("budget", budget), ("replicates", replicates), ("batch", batch or 1)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise InputError(f"option '--{name}': found {value!r}, expected a positive integer")
    lb, test_spec = _suite_spec(leaderboard, suite)
    try:
        cls = registry.controllers.get(controller)
    except LookupError as exc:
        raise InputError(f"option '--controller': {exc}") from None
    if "@" in controller:
        raise InputError(f"option '--controller': found {controller!r}, expected a registered law (not a variant)")
    spec = tuning_spec(test_spec, replicates)
    spec = _subset(spec, cases, disturbances, duration)
    tunable = tunable_gains(cls)
    if not tunable:
        raise InputError(f"option '--controller': law '{controller}' declares no tunable gains")
    start_variant = test_spec.variant(controller)
    model = spec.model
    base = asdict(start_variant.build(cls, model).gains)
    start = {k: _clamp(base[k], t) for k, t in tunable.items()}
    seed = lb.sweeps[0].seed if seed is None else int(seed)
    workers = workers or os.cpu_count() or 1
    batch = batch or DEFAULT_BATCH
    tube = float(lb.tube)
    key = _problem_key(spec, controller, start, tunable, seed, batch, tube)
    study_name = f"{suite}/{controller}/{key}"
    if storage is None:
        db = Path(out) / suite / f"{controller}.db"
        db.parent.mkdir(parents=True, exist_ok=True)
        storage = f"sqlite:///{db}"
    log = (progress if callable(progress) else (lambda s: print(s, file=sys.stderr, flush=True))) if progress \
        else None
    ticker = _Ticker(log)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    sampler = optuna.samplers.TPESampler(seed=seed, multivariate=True, n_startup_trials=N_STARTUP,
                                         constant_liar=True)
    try:
        study = optuna.create_study(storage=storage, sampler=sampler, study_name=study_name, direction="minimize",
                                    load_if_exists=True)
    except Exception as exc:  # a bad URL, an unreachable database
        first = (str(exc).strip().splitlines() or [""])[0]
        raise InputError(f"option '--storage': cannot open {storage!r} ({type(exc).__name__}: {first})") from None
    dists = _distributions(tunable)
    me = {"host": socket.gethostname(), "pid": os.getpid()}
    _requeue_stale(study, me)
    if not study.trials:
        study.enqueue_trial(start, user_attrs={"start": True})
    runs_per_trial = sum(len(j.cells) for j in _jobs(spec, Variant(controller, controller)))
    done0 = _n_complete(study)
    ticker.stage(f"tune {controller} on {suite}: budget {budget} trials of {runs_per_trial} runs (draws "
                 f"{spec.id}, replicates {REPLICATE_OFFSET}+), {done0} already in {storage}")
    t0 = time.perf_counter()
    computed = 0
    ex = pool if pool is not None else executor_for(executor, scheduler, workers, keep=True)
    try:
        while _n_complete(study) < budget:
            n = min(batch, budget - _n_complete(study))
            asked = [study.ask(fixed_distributions=dists) for _ in range(n)]
            for t in asked:
                t.set_user_attr("host", me["host"])
                t.set_user_attr("pid", me["pid"])
            scores = _evaluate(spec, cls, controller, model, base, asked, ex, tube)
            for t, s in zip(asked, scores):
                if s is None:
                    t.set_user_attr("refused", True)
                study.tell(t, float(tube) if s is None else s)
            computed += n
            best = study.best_value
            ticker.tick(f"tune {controller} on {suite}: {_n_complete(study)} of {budget} trials, best "
                        f"{best:.4g} m, {time.perf_counter() - t0:.0f} s")
    finally:
        if pool is None:
            ex.close()
    wall = time.perf_counter() - t0
    gains_file = Path(gains_out) if gains_out is not None else \
        (Path(gains_dir) / suite / f"{controller}.toml" if gains_dir is not None else None)
    return _finish(study, suite, controller, budget, spec, lb, cls, model, base, tunable, seed, batch, tube,
                   runs_per_trial, study_name, storage, gains_file, trials_dir, computed, wall, ticker)


def _subset(spec, cases, disturbances, duration):
    """The spec on a subset of its cases and disturbances (ids), and a shorter run (s)."""
    for option, field, wanted in (("case", "cases", cases), ("disturbance", "disturbances", disturbances)):
        if not wanted:
            continue
        have = getattr(spec, field)
        unknown = [w for w in wanted if w not in [x.id for x in have]]
        if unknown:
            raise InputError(f"option '--{option}': found {unknown[0]!r}, expected one of the suite's {field}: "
                             f"{', '.join(x.id for x in have)}")
        spec = replace(spec, **{field: tuple(x for x in have if x.id in wanted)})
    if duration is not None:
        if not (isinstance(duration, (int, float)) and math.isfinite(duration) and duration > 0):
            raise InputError(f"option '--duration': found {duration!r}, expected a positive number (s)")
        spec = replace(spec, simulation=replace(spec.simulation, duration=float(duration)),
                       metrics=replace(spec.metrics, ss_window=min(spec.metrics.ss_window, float(duration))))
    return spec


def _n_complete(study) -> int:
    import optuna

    return len(study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,)))


def _requeue_stale(study, me: dict) -> None:
    """Trials left running by a process of this host that is gone: failed, and their parameters asked again."""
    import optuna

    for t in study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.RUNNING,)):
        host, pid = t.user_attrs.get("host"), t.user_attrs.get("pid")
        if host == me["host"] and isinstance(pid, int) and (pid == me["pid"] or not _alive(pid)):
            study.tell(t.number, state=optuna.trial.TrialState.FAIL)
            study.enqueue_trial(dict(t.params), user_attrs={k: v for k, v in t.user_attrs.items()
                                                           if k == "start"})


def _evaluate(spec, cls, law: str, model, base: dict, trials, ex, tube: float) -> list[float | None]:
    """The objective of each asked trial (None: the law refused its gains), its runs through the executor ``ex``."""
    from bench.studies.sweep import Variant

    jobs, owner, scores = [], {}, [None] * len(trials)
    rows: dict[int, list] = {}
    for k, t in enumerate(trials):
        gains = {**base, **t.params}
        try:
            cls.Gains(**gains)  # the law's own checks, on the client (a refused trial is not a crash on a worker)
        except (TypeError, ValueError):
            continue
        v = Variant(f"{law}@trial-{t.number}", law, "", tuple(sorted(gains.items())))
        for j in _jobs(spec, v):
            owner[(j.controller, j.index)] = k
            jobs.append(j)
        rows[k] = []
    for result in ex.run(jobs):
        rows[owner[(result.controller, result.index)]].extend(result.rows)
    for k, rs in rows.items():
        scores[k] = float(sum(run_scores(rs, tube)) / len(rs)) if rs else None
    return scores


def _finish(study, suite, controller, budget, spec, lb, cls, model, base, tunable, seed, batch, tube,
            runs_per_trial, study_name, storage, gains_file, trials_dir, computed, wall, ticker) -> SuiteTuneResult:
    import optuna

    done = sorted(study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,)),
                  key=lambda t: t.number)[:budget]
    rows, best = [], math.inf
    for t in done:
        best = min(best, float(t.value))
        rows.append({"trial": t.number, "score": float(t.value), "best_so_far": best,
                     "start": int(bool(t.user_attrs.get("start"))), "refused": int(bool(t.user_attrs.get("refused"))),
                     **{k: t.params.get(k) for k in tunable}})
    best_t = min(done, key=lambda t: (float(t.value), t.number))
    start_rows = [r for r in rows if r["start"]]
    start_score = start_rows[0]["score"] if start_rows else math.nan
    gains = asdict(cls(**{**base, **best_t.params}).gains) if model is None else \
        asdict(cls(model=model, **{**base, **best_t.params}).gains)
    trials_file = Path(trials_dir) / suite / f"{controller}.csv" if trials_dir is not None else None
    info = {"mode": "suite", "suite": suite, "leaderboard": lb.id, "budget": budget, "complete_trials": len(rows),
            "sampler": SAMPLER, "seed": seed, "batch": batch, "score": objective_name(), "tube": tube,
            "best_score": float(best_t.value), "start_score": start_score, "best_trial": best_t.number,
            "draws": spec.id, "replicates": spec.replicates, "replicate_offset": REPLICATE_OFFSET,
            "runs_per_trial": runs_per_trial, "tuned": list(tunable), "study": study_name,
            "storage": _storage_text(storage)}
    if trials_file is not None:
        info["trials_file"] = _path_text(trials_file)
    if gains_file is not None:
        header = (f"Gains of '{controller}' tuned by `bench tune --suite {suite} --controller {controller} --budget "
                  f"{budget}` ({SAMPLER}, seed {seed}) on the tuning draws {spec.id} (never the leaderboard's "
                  f"test draws).\nScore on the tuning draws ({objective_name()}, m): start {start_score:.6g}, "
                  f"best {float(best_t.value):.6g} (trial {best_t.number}). See docs/tuning.md.")
        write_gains(gains_file, controller, gains, info, header, table="tuning")
    if trials_file is not None:
        _write_trials(trials_file, rows, list(tunable))
    ticker.stage(f"tune {controller} on {suite}: {len(rows)} trials ({computed} computed, {wall:.1f} s), score "
                 f"{start_score:.4g} -> {float(best_t.value):.4g} m" + (f"; gains in {gains_file}" if gains_file
                                                                         else ""))
    return SuiteTuneResult(suite, controller, budget, rows, start_score, float(best_t.value), best_t.number, gains,
                           dict(base), list(tunable), spec.id, runs_per_trial, study_name, _storage_text(storage),
                           gains_file,
                           trials_file, computed, wall, info)


def _path_text(p: Path) -> str:
    """A path as a written file names it: relative to the current folder when inside it, else its name."""
    try:
        return Path(p).resolve().relative_to(Path.cwd().resolve()).as_posix()
    except ValueError:
        return Path(p).name


def _storage_text(storage: str) -> str:
    """The storage as the gains file names it: a file URL relative to the current folder when it is inside it."""
    if storage.startswith("sqlite:///"):
        return "sqlite:///" + _path_text(Path(storage[len("sqlite:///"):]))
    return storage.split("@")[-1] if "@" in storage else storage  # no password in a file


def _write_trials(path: Path, rows: list[dict], names: list[str]) -> None:
    import csv
    import io

    from bench.logs.atomic import atomic_write_text

    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    head = ["trial", "score", "best_so_far", "start", "refused", *names]
    w.writerow(head)
    for r in rows:
        w.writerow([r["trial"], repr(r["score"]), repr(r["best_so_far"]), r["start"], r["refused"],
                    *(repr(float(r[k])) if r[k] is not None else "" for k in names)])
    atomic_write_text(path, buf.getvalue())


# ---------------------------------------------------------------------------
# the command
# ---------------------------------------------------------------------------
def run_suite_tune(args, leaderboard) -> int:
    """``bench tune --suite S --controller L --budget N`` with its parsed options (:mod:`bench.cli.tune`), on
    the loaded ``leaderboard``."""
    if args.suite is None:
        raise InputError("option '--suite': missing, expected a suite of the leaderboard (the suite mode: "
                         "--budget given)")
    for opt in ("workers", "batch"):
        value = getattr(args, opt)
        if value is not None and value < 1:
            raise InputError(f"option '--{opt}': found {value!r}, expected a positive integer")
    if args.executor == "dask" and not args.scheduler:
        raise InputError("option '--scheduler': missing, expected a dask scheduler address (with --executor dask)")
    try:
        res = _run_args(args, leaderboard)
    except KeyboardInterrupt:  # bench.cli.main prints it on one line
        raise KeyboardInterrupt("the finished trials are kept in the study's storage; the same command resumes") \
            from None
    changed = [f"{k} {res.start[k]:.4g} -> {res.gains[k]:.4g}" for k in res.tuned
               if res.gains[k] != res.start[k]]
    print(f"tuned {res.controller} on {res.suite}: {len(res.trials)} trials ({res.computed} computed, "
          f"{res.wall:.1f} s), score on the tuning draws {res.start_score:.4g} -> {res.best_score:.4g} m "
          f"(trial {res.best_trial}); {', '.join(changed) or 'the start gains kept'}")
    print(f"gains in {res.gains_file}, trials in {res.trials_file}, study '{res.study}' in {res.storage}")
    return 0


def _run_args(args, leaderboard) -> SuiteTuneResult:
    return tune_suite_law(args.suite, args.controller, 30 if args.budget is None else args.budget,
                          leaderboard=leaderboard,
                          replicates=DEFAULT_REPLICATES if args.replicates is None else args.replicates,
                          seed=args.seed, batch=args.batch, executor=args.executor, scheduler=args.scheduler,
                          workers=args.workers, storage=args.storage, out=args.out or DEFAULT_OUT,
                          gains_dir=args.gains_dir, trials_dir=args.trials_dir, duration=args.duration,
                          cases=args.case, disturbances=args.disturbance, progress=not args.quiet)
