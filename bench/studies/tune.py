"""``bench tune --case``: a controller's gains by minimising a cost, as the paper's Remark 1 suggests.

(The suite mode, ``bench tune --suite S --controller L --budget N``, the leaderboard's equal-budget tuning on
its tuning draws, is :mod:`bench.studies.tune_suite`; both share the search space and the gains files.
``docs/tuning.md``.)

    bench tune --controller smc --case offset-line [--disturbance NAME ...] [--held-out NAME ...]
               [--param NAME[=LO:HI] ...] [--method powell|nelder-mead|tpe] [--max-evals N]
               [--duration S] [--weight-u W] [--weight-r W] [--suite NAME|FILE] [--out FILE]

Cost
----
Over the tuning set, every ``--case`` x ``--disturbance`` (default ``none``,
``constant``), one batch of the engine per evaluation::

    J = mean_i J_i,   J_i = ITAE_i + w_u effort_u_i + w_r effort_r_i   (run i ended ok)
                      J_i = PENALTY = 1e6                              (otherwise)

``ITAE = int t |e| dt`` (m s^2, position error on the logged grid) and
``effort_* = int tau^2 dt`` (N^2 s, N^2 m^2 s, the commanded control on the
control grid) are the metrics table's columns (``datasets/README.md``). The
weights ``w_u = w_r = 1e-3`` (m s^2 per N^2 s) are the default because with
them, for the paper's gains on ``offset-line``, the effort terms weigh about as
much as the ITAE (ITAE 21.7 m s^2; effort 13.8e3 N^2 s and 3.3e3 N^2 m^2 s):
a weight says how many m s^2 of ITAE one N^2 s of effort is worth. A run that
does not finish (diverged, singular, error) costs ``PENALTY``, far above any
finished run, so the search stays among gains that work.

Search
------
``scipy.optimize.minimize`` with a derivative-free method with bounds (Powell
by default, or Nelder-Mead), from the controller's default gains (or
``--start FILE``), or ``--method tpe``: the suite mode's Optuna sampler
(:mod:`bench.studies.tune_suite`, seeded by ``--seed``, default 0), from the
same start as its trial 0. The search space is the suite mode's: the law's
declared tunable gains (:attr:`bench.control.Controller.tunable`, bounds and
scale per gain, their reasons beside each declaration; ``docs/tuning.md``),
each searched as ``log g`` on a log scale, else linearly; ``--param k_x
--param k_y`` tunes only Remark 1's position gains (``--param NAME=LO:HI``:
other bounds, log when ``LO > 0``). At most ``--max-evals`` evaluations of
``J`` (a hard cap), deterministic: noise, when a suite has it, is seeded per
(seed, case, disturbance), never by the gains, so two evaluations differ only
by the gains.

Output
------
``--out`` (default ``build/tune/<controller>-<case>.toml``): a gains file
``bench run --gains FILE`` accepts (``controller``, ``[gains]`` with every gain,
``[tune]`` with the provenance), and beside it ``<name>.md``: the before/after
table, per run of the tuning set and of the **held-out** set (``--held-out``,
default ``sinusoidal``, ``pulse``: disturbances not tuned on), with the cost
and its parts for the default and the tuned gains. The improvement that counts
is the held-out one.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
import tomllib
from dataclasses import asdict, dataclass, field, fields, is_dataclass
from pathlib import Path
from typing import Any

import numpy as np

from bench import registry
from bench.errors import InputError
from bench.scenarios.gains import gain_overrides, load_gains

__all__ = ["PENALTY", "SuiteTuneResult", "TuneResult", "cost", "run_tune", "tune", "tune_suite_law", "write_gains"]

PENALTY = 1e6  #: cost of a run that did not finish
DEFAULT_WEIGHTS = (1e-3, 1e-3)  #: (w_u, w_r), m s^2 per N^2 s and per N^2 m^2 s
DEFAULT_TUNE_ON = ("none", "constant")
DEFAULT_HELD_OUT = ("sinusoidal", "pulse")


# ---------------------------------------------------------------------------
# gains files (written here, read by `bench run --gains`)
# ---------------------------------------------------------------------------
# written by :func:`bench.studies.tune_suite.write_gains` (one writer for both modes)


# ---------------------------------------------------------------------------
# the cost
# ---------------------------------------------------------------------------
def run_cost(metrics: dict[str, float] | None, status: str, weights: tuple[float, float] = DEFAULT_WEIGHTS) -> float:
    """``J_i`` of one run (see the module docstring)."""
    if status != "ok" or metrics is None:
        return PENALTY
    j = metrics["itae"] + weights[0] * metrics["effort_u"] + weights[1] * metrics["effort_r"]
    return float(j) if math.isfinite(j) else PENALTY


def cost(controller, cells, params, settings, weights=DEFAULT_WEIGHTS, plant=None) -> tuple[float, list[dict[str, Any]]]:
    """``(J, rows)`` of ``controller`` on ``cells`` (list of (Case, Disturbance)): one batch of the engine on ``plant``."""
    from bench.sim.harness import simulate_batch

    results = simulate_batch(controller, [c for c, _ in cells], [d for _, d in cells], params, settings,
                             keep_trace=False, metrics=True, plant=plant)
    rows = []
    for r in results:
        m = r.metrics or {}
        rows.append({"case": r.case, "disturbance": r.disturbance, "status": r.status, "t_end": r.t_end,
                     "cost": run_cost(r.metrics, r.status, weights), "itae": m.get("itae", math.nan),
                     "effort_u": m.get("effort_u", math.nan), "effort_r": m.get("effort_r", math.nan),
                     "ss_max_error": m.get("ss_max_error", math.nan), "max_error": m.get("max_error", math.nan)})
    return float(np.mean([row["cost"] for row in rows])), rows


# ---------------------------------------------------------------------------
# the search
# ---------------------------------------------------------------------------
@dataclass
class Param:
    name: str
    lo: float
    hi: float
    x0: float
    scale_log: bool | None = None  #: searched as log g; None: when lo > 0

    @property
    def log(self) -> bool:
        return self.lo > 0 if self.scale_log is None else bool(self.scale_log and self.lo > 0)

    def to_x(self, g: float) -> float:
        return math.log(g) if self.log else g

    def to_g(self, x: float) -> float:
        return math.exp(x) if self.log else x

    @property
    def bounds(self) -> tuple[float, float]:
        return (self.to_x(self.lo), self.to_x(self.hi))


class _Budget(Exception):
    """The evaluation cap was reached."""


@dataclass
class TuneResult:
    controller: str
    start: dict[str, float]  #: full gains at the start
    best: dict[str, float]  #: full gains found
    tuned: list[str]
    cost_before: float
    cost_after: float
    evaluations: int
    rows_before: list[dict[str, Any]] = field(default_factory=list)
    rows_after: list[dict[str, Any]] = field(default_factory=list)
    held_before: list[dict[str, Any]] = field(default_factory=list)
    held_after: list[dict[str, Any]] = field(default_factory=list)
    wall: float = 0.0
    message: str = ""

    @property
    def held_cost_before(self) -> float:
        return float(np.mean([r["cost"] for r in self.held_before])) if self.held_before else math.nan

    @property
    def held_cost_after(self) -> float:
        return float(np.mean([r["cost"] for r in self.held_after])) if self.held_after else math.nan


def tune(cls, cells, held_out, params, settings, model=None, start: dict[str, float] | None = None,
         params_to_tune: list[Param] | None = None, method: str = "powell", max_evals: int = 200,
         weights: tuple[float, float] = DEFAULT_WEIGHTS, log=None, plant=None, seed: int = 0) -> TuneResult:
    """Minimise :func:`cost` of controller class ``cls`` over the gains in ``params_to_tune`` (runs on ``plant``)."""
    from scipy.optimize import minimize

    make = (lambda g: cls(model=model, **g)) if model is not None else (lambda g: cls(**g))  # noqa: E731
    base = asdict(make(start or {}).gains)
    plist = params_to_tune if params_to_tune is not None else default_params(cls, base)
    if not plist:
        raise InputError(f"controller '{cls.name}': nothing to tune")
    t0 = time.perf_counter()
    n_eval = 0
    best = {"J": math.inf, "x": None}

    def gains_of(x) -> dict[str, float]:
        g = dict(base)
        for p, xi in zip(plist, x):
            # a coordinate the search left at its start keeps the start value exactly (no exp(log(g)) rounding)
            g[p.name] = p.x0 if float(xi) == p.to_x(p.x0) else min(max(p.to_g(float(xi)), p.lo), p.hi)
        return g

    def objective(x) -> float:
        nonlocal n_eval
        if n_eval >= max_evals:
            raise _Budget
        n_eval += 1
        try:
            J, _ = cost(make(gains_of(x)), cells, params, settings, weights, plant)
        except ValueError:  # gains the law refuses (outside its own checks)
            J = PENALTY
        if J < best["J"]:
            best.update(J=J, x=np.array(x, dtype=float))
            if log:
                log(f"  eval {n_eval:4d}: J = {J:.6g}  " + " ".join(f"{p.name}={gains_of(x)[p.name]:.4g}"
                                                                     for p in plist))
        return J

    x0 = np.array([p.to_x(p.x0) for p in plist])
    cost_before, rows_before = cost(make(base), cells, params, settings, weights, plant)
    methods = {"powell": "Powell", "nelder-mead": "Nelder-Mead"}
    options = {"maxfev": max_evals, "xtol": 1e-3, "ftol": 1e-6} if method == "powell" else \
        {"maxfev": max_evals, "xatol": 1e-3, "fatol": 1e-6}
    message = ""
    try:
        if method == "tpe":
            message = _tpe(objective, plist, max_evals, seed)
        else:
            res = minimize(objective, x0, method=methods[method], bounds=[p.bounds for p in plist], options=options)
            message = str(res.message)
    except _Budget:
        message = f"stopped at the evaluation cap ({max_evals})"
    g_best = gains_of(best["x"]) if best["x"] is not None and best["J"] < cost_before else dict(base)
    cost_after, rows_after = cost(make(g_best), cells, params, settings, weights, plant)
    held_before = held_after = []
    if held_out:
        _, held_before = cost(make(base), held_out, params, settings, weights, plant)
        _, held_after = cost(make(g_best), held_out, params, settings, weights, plant)
    return TuneResult(cls.name, base, g_best, [p.name for p in plist], cost_before, cost_after, n_eval,
                      rows_before, rows_after, held_before, held_after, time.perf_counter() - t0, message)


def _tpe(objective, plist: list[Param], max_evals: int, seed: int) -> str:
    """The suite mode's sampler (:data:`bench.studies.tune_suite.SAMPLER`), in memory, one trial at a time from
    the start gains (trial 0); the objective takes the search coordinates (log g or g)."""
    import optuna

    from bench.studies.tune_suite import N_STARTUP

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(sampler=optuna.samplers.TPESampler(seed=seed, multivariate=True,
                                                                   n_startup_trials=N_STARTUP, constant_liar=True))
    dists = {p.name: optuna.distributions.FloatDistribution(p.lo, p.hi, log=p.log) for p in plist}
    study.enqueue_trial({p.name: p.x0 for p in plist})
    for _ in range(max_evals):
        t = study.ask(fixed_distributions=dists)
        study.tell(t, objective([p.to_x(t.params[p.name]) for p in plist]))
    return f"TPE, {max_evals} trials (seed {seed})"


def default_params(cls, base: dict[str, float]) -> list[Param]:
    """The law's declared tunable gains (:func:`bench.control.tunable_gains`: bounds, scale), each started at
    ``base`` (clamped into its bounds); the search of both modes of ``bench tune``."""
    from bench.control import tunable_gains

    return [Param(k, float(t.low), float(t.high), min(max(float(base[k]), t.low), t.high), t.log)
            for k, t in tunable_gains(cls).items() if k in base]


def _parse_param(text: str, base: dict[str, float], cls) -> Param:
    name, _, rng = text.partition("=")
    if name not in base:
        raise InputError(f"option '--param': unknown gain '{name}' for controller '{cls.name}', expected one of: "
                         f"{', '.join(base)}")
    g0 = base[name]
    if rng:
        try:
            lo, hi = (float(v) for v in rng.split(":"))
        except ValueError:
            raise InputError(f"option '--param': found '{text}', expected NAME or NAME=LO:HI") from None
    else:
        if g0 <= 0:
            raise InputError(f"option '--param': gain '{name}' defaults to {g0:g}; give its range as {name}=LO:HI")
        lo, hi = g0 / 10.0, g0 * 10.0
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 <= lo < hi):
        raise InputError(f"option '--param': found '{text}', expected 0 <= LO < HI (finite)")
    return Param(name, lo, hi, min(max(g0, lo), hi))


# ---------------------------------------------------------------------------
# the table
# ---------------------------------------------------------------------------
def _fmt(v: Any) -> str:
    if isinstance(v, str):
        return v
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    return f"{v:.4g}"


def table_markdown(res: TuneResult) -> str:
    head = ["set", "case", "disturbance", "status (default / tuned)", "cost default", "cost tuned", "change",
            "ITAE default (m s^2)", "ITAE tuned", "effort_u default (N^2 s)", "effort_u tuned",
            "effort_r default (N^2 m^2 s)", "effort_r tuned", "ss_max_error default (m)", "ss_max_error tuned"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]

    def rows(label, before, after):
        out = []
        for b, a in zip(before, after):
            change = (a["cost"] - b["cost"]) / b["cost"] if b["cost"] else math.nan
            out.append([label, b["case"], b["disturbance"], f"{b['status']} / {a['status']}", _fmt(b["cost"]),
                        _fmt(a["cost"]), f"{100 * change:+.1f}%" if math.isfinite(change) else "-",
                        _fmt(b["itae"]), _fmt(a["itae"]), _fmt(b["effort_u"]), _fmt(a["effort_u"]),
                        _fmt(b["effort_r"]), _fmt(a["effort_r"]), _fmt(b["ss_max_error"]), _fmt(a["ss_max_error"])])
        if before:
            jb = float(np.mean([r["cost"] for r in before]))
            ja = float(np.mean([r["cost"] for r in after]))
            out.append([f"**{label}: J**", "", "mean", "", _fmt(jb), _fmt(ja), f"{100 * (ja - jb) / jb:+.1f}%"]
                       + [""] * (len(head) - 7))
        return out

    for row in rows("tuned on", res.rows_before, res.rows_after) + rows("held out", res.held_before, res.held_after):
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines)


# ---------------------------------------------------------------------------
# the command
# ---------------------------------------------------------------------------
def run_tune(args: argparse.Namespace) -> int:
    """``bench tune`` with its parsed options (:mod:`bench.cli.tune`): resolve, tune, write, print."""
    from bench.studies.matrix import apply_options, unsupported_features
    from bench.scenarios import resolve_case, resolve_disturbance, resolve_suite, run_duration

    if not args.case:
        raise InputError("option '--case': missing, expected a case id or TOML file")
    if args.max_evals < 1:
        raise InputError(f"option '--max-evals': found {args.max_evals}, expected a positive integer")
    for opt in ("weight_u", "weight_r"):
        w = getattr(args, opt)
        if not (math.isfinite(w) and w >= 0):
            raise InputError(f"option '--{opt.replace('_', '-')}': found {w!r}, expected a non-negative number")
    cls = registry.controllers.get(args.controller)
    suite = resolve_suite(args.suite or "paper")
    settings = apply_options(suite.simulation, duration=args.duration, dt=args.dt,
                             control_period=args.control_period, log_rate=args.log_rate)
    plant = registry.plants.get(getattr(args, "plant", None) or suite.plant)
    params = plant.params(args.params or suite.params)
    model = plant.params(args.model or suite.model)
    cases = [resolve_case(c) for c in args.case]
    tune_on = [resolve_disturbance(d) for d in (args.disturbance or DEFAULT_TUNE_ON)]
    held = [resolve_disturbance(d) for d in (args.held_out or DEFAULT_HELD_OUT)]
    overlap = sorted({d.id for d in tune_on} & {d.id for d in held})
    if overlap:
        raise InputError(f"option '--held-out': disturbance '{overlap[0]}' is also tuned on; held-out disturbances "
                         "must not be those tuned on")
    for c in cases:
        run_duration(c, settings)
    if len({settings.duration or c.duration for c in cases}) > 1:
        raise InputError("option '--case': the cases have different durations; give --duration")
    start = None
    if args.start:
        name, start = load_gains(args.start)
        if name != cls.name:
            raise InputError(f"gains file {args.start}: controller '{name}', expected '{cls.name}' (--controller)")
        start = gain_overrides(cls, start, f"gains file {args.start}")
    base = asdict((cls(model=model, **(start or {}))).gains)
    plist = [_parse_param(t, base, cls) for t in args.param] if args.param else None
    out = args.out or Path("build/tune") / f"{cls.name}-{'+'.join(c.id for c in cases)}.toml"
    for w in unsupported_features(settings):
        print(f"warning: {w}", file=sys.stderr)

    cells = [(c, d) for c in cases for d in tune_on]
    held_cells = [(c, d) for c in cases for d in held]
    from bench.studies.budget import RunShape, check_budget, estimate

    run_len = settings.duration if settings.duration is not None else cases[0].duration
    shape = RunShape(run_len, settings.dt, settings.control_period, settings.rate, len(cls.signal_names),
                     not settings.noise.is_zero, keep_trace=False)
    evals = args.max_evals + 2  # the search, then the start and the best gains measured again
    b = estimate([shape] * len(cells))
    from dataclasses import replace as _replace

    check_budget(_replace(b, steps=b.steps * evals + 2 * len(held_cells) * shape.steps), what="bench tune",
                 shrink_steps="fewer --max-evals, a larger --dt or shorter runs (--duration)")
    log = None if args.quiet else (lambda s: print(s, file=sys.stderr))
    if log:
        log(f"tuning {cls.name} on {len(cells)} runs ({', '.join(f'{c.id}/{d.id}' for c, d in cells)}), "
            f"at most {args.max_evals} evaluations")
    weights = (args.weight_u, args.weight_r)
    res = tune(cls, cells, held_cells, params, settings, model=model, start=start, params_to_tune=plist, plant=plant,
               method=args.method, max_evals=args.max_evals, weights=weights, log=log,
               seed=0 if getattr(args, "seed", None) is None else args.seed)
    duration = settings.duration if settings.duration is not None else cases[0].duration
    info = {
        "cost": "J = mean_i (ITAE_i + w_u effort_u_i + w_r effort_r_i); 1e6 for a run that did not finish",
        "weights": list(weights), "cases": [c.id for c in cases], "disturbances": [d.id for d in tune_on],
        "held_out": [d.id for d in held], "tuned": res.tuned, "method": args.method, "evaluations": res.evaluations,
        "max_evals": args.max_evals, "suite": suite.id, "params": params.name, "model": model.name,
        "duration": duration, "control_period": settings.control_period,
        "cost_before": res.cost_before, "cost_after": res.cost_after,
        "held_out_cost_before": res.held_cost_before, "held_out_cost_after": res.held_cost_after,
        "message": res.message,
    }
    header = (f"Gains of '{cls.name}' tuned by `bench tune` ({args.method}, {res.evaluations} evaluations); "
              f"use with `bench run --gains {out}`.\nCost on the tuning set {res.cost_before:.6g} -> "
              f"{res.cost_after:.6g}; on the held-out set {res.held_cost_before:.6g} -> {res.held_cost_after:.6g}.")
    write_gains(out, cls.name, res.best, info, header)
    table = table_markdown(res)
    from bench.logs.atomic import atomic_write_text

    md = out.with_suffix(".md")
    atomic_write_text(md, f"# `bench tune`: {cls.name} on {', '.join(c.id for c in cases)}\n\n"
                          f"{header}\n\nTuned gains: "
                          + ", ".join(f"`{k}` {res.start[k]:.4g} -> {res.best[k]:.4g}" for k in res.tuned)
                          + f".\n\n{table}\n")
    print(table)
    if res.cost_before >= PENALTY:
        print(f"note: with the start gains every run of the tuning set fails (J = {PENALTY:g}, flat): the search "
              "cannot improve on it; start from gains that finish (--start FILE) or change the settings",
              file=sys.stderr)
    print(f"tuned {', '.join(res.tuned)} in {res.evaluations} evaluations ({res.wall:.1f} s; {res.message})")
    print(f"cost on the tuning set: {res.cost_before:.6g} -> {res.cost_after:.6g}; "
          f"held out: {res.held_cost_before:.6g} -> {res.held_cost_after:.6g}")
    print(f"gains in {out}, table in {md}")
    return 0


# the suite mode (`bench tune --suite S --controller L --budget N`): Optuna on the leaderboard's tuning draws
from bench.studies.tune_suite import SuiteTuneResult, tune_suite_law, write_gains  # noqa: E402
