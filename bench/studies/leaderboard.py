"""``bench leaderboard``: every law ranked per suite and case, from a seeded Monte Carlo sweep, with 95 % intervals.

A leaderboard file (``datasets/leaderboards/<id>.toml``, see
``datasets/leaderboards/leaderboard.toml``) is a sweep file (:mod:`bench.studies.sweep`:
controllers, cases, disturbances, replicates, seed, the ``[plant]``,
``[disturbance]`` and ``[initial_state]`` dispersions, ``[metrics]``,
``[variants]``) with a list of ``suites``: for each suite a sweep runs under
that suite's settings (control period, actuator set, measurement noise),
plant and parameter set, the controllers' nominal model and the suite's gains
files per law (``datasets/suites/<suite>.toml``: the suite ``remus`` runs
``los`` with its REMUS-scale gains), into ``build/leaderboard/<id>-<suite>/``
(resumable: a rerun computes only what changed). Its cases and disturbances
are the file's ``cases`` and ``disturbances`` when it lists them (then for
every suite), else each suite's own (the paper's three cases and four
disturbances; the remus suite's four missions and three currents). The plant
dispersion is the file's ``[plant]`` table on each suite's plant: without
``coefficients``, each plant's own hydrodynamic coefficients
(:mod:`bench.studies.sweep`). The draws of a replicate
are keyed by (sweep id, case, disturbance, replicate), never by the law:
every law meets exactly the same plants, disturbances, initial states (and
noise): common random numbers.

Score (stated on the page): the *capped steady-state error*, the mean over a
case's runs (every disturbance, every replicate) of the run's steady-state
RMS position error (m, last ``ss_window`` s) if the run succeeded
(:func:`bench.analysis.metrics.run_metrics`'s ``success``: finished, and within the
tube, default 1 m, over the steady state), else the tube itself. Lower is
better; a law that fails everything scores the tube. Beside it: the success
rate, the steady-state RMS error among the successful runs, the RMS surge
force and yaw moment ``sqrt(effort / t_end)`` (N, N m), the smoothness
(mean ``|increment|`` per second of each command) and the law's median
compute time per sample where it is measured. Each law's row names its
information contract (``information``: what it designs on, the velocity it
measures, what it knows of the current, its preview;
:class:`bench.control.Information`), so a table says which entries knew more.

Intervals: 95 % percentile bootstrap (``bootstrap`` resamples, seeded) over
the case's (disturbance, replicate) cells, the *same* resampled cells for
every law (paired, as the draws are), so the intervals of two laws reflect
the same uncertainty about the draws.

Variants: ``"smc@tuned" = "datasets/gains/smc-tuned-offset-line.toml"`` in
``[variants]`` runs ``smc`` with that file's gains under the name
``smc@tuned``, beside ``smc`` with its defaults; the page names every law's
gains (defaults, or the file). The path is found as a suite's gains entry is
(:func:`bench.studies.sweep.variant_gains_path`: ids and ``datasets/...``
from the data folder, else beside the leaderboard file), so a shipped
leaderboard works from an installed wheel.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from bench import registry
from bench.errors import ScenarioError
from bench.scenarios.tables import data_dir, read_toml

__all__ = ["DEFAULT_OUT", "Leaderboard", "law_information", "leaderboard_markdown", "leaderboard_path",
           "leaderboard_table", "load_leaderboard", "run_leaderboard", "write_leaderboard"]

DEFAULT_OUT = Path("build/leaderboard")
_OWN_KEYS = ("suites", "tube", "bootstrap", "reports_file")
#: keys a leaderboard takes from each suite, never from its own file
_SUITE_ONLY = ("params", "model", "simulation.actuators", "noise")


@dataclass(frozen=True)
class Leaderboard:
    """A leaderboard file resolved: one sweep per suite, and how the page is computed."""

    id: str
    title: str
    source: str
    suites: tuple[str, ...]
    sweeps: tuple[Any, ...]  #: a :class:`bench.studies.sweep.SweepSpec` per suite
    tube: float  #: m, the score's cap and the success tube
    bootstrap: int  #: resamples of the intervals
    reports_file: str  #: file name of the page in the reports folder


def leaderboard_path(name_or_path: str | Path) -> Path:
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        return p
    return data_dir() / "leaderboards" / f"{name_or_path}.toml"


def _command(lb: Leaderboard) -> str:
    """The command that regenerates ``lb``'s page, with no absolute path: ``bench leaderboard [ID]`` for a
    shipped file, else the file's path relative to the current folder (its name alone if it is elsewhere)."""
    src = Path(lb.source).resolve()
    if src == (data_dir() / "leaderboards" / f"{src.stem}.toml").resolve():
        return "bench leaderboard" + ("" if src.stem == "leaderboard" else f" {src.stem}")
    try:
        return f"bench leaderboard {src.relative_to(Path.cwd().resolve()).as_posix()}"
    except ValueError:
        return f"bench leaderboard {src.name}"


def load_leaderboard(name_or_path: str | Path = "leaderboard") -> Leaderboard:
    """Read and resolve a leaderboard file; bad input is a one-line :class:`ScenarioError`."""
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
    for key in ("params", "model"):
        if key in table:
            raise ScenarioError(f"{where}: field '{key}': a leaderboard takes each suite's plant and model, "
                                f"expected no '{key}'")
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
        spec = parse_sweep(sub, where, plant=suite.plant)
        sim = suite.simulation
        if spec.simulation.duration is not None:
            sim = replace(sim, duration=spec.simulation.duration)
        spec = replace(spec, simulation=sim, title=f"{table.get('title', lb_id)}: suite {suite.id}",
                       variants=_with_suite_gains(spec, suite))
        sweeps.append(spec)
    return Leaderboard(lb_id, str(table.get("title", "")), where, tuple(suites), tuple(sweeps), float(tube),
                       int(boot), reports_file)


def _with_suite_gains(spec, suite) -> tuple:
    """The sweep's variants with the suite's gains files (``gains = { law = "file" }``) for its plain laws."""
    from bench.scenarios.gains import suite_gains
    from bench.studies.sweep import Variant

    if not suite.gains:
        return spec.variants
    own = suite_gains(suite)
    files = suite.gains_files()
    out = []
    for name in spec.controllers:
        v = spec.variant(name)
        if name == v.base and name in own:  # a plain law: the suite's file (a variant keeps its own)
            v = Variant(name, name, files[name].as_posix(), tuple(sorted(own[name].items())))
        out.append(v)
    return tuple(out)


def run_leaderboard(lb: Leaderboard, out: Path = DEFAULT_OUT, workers: int | None = None, progress: bool = True,
                    log=print) -> dict[str, Path]:
    """Run (or resume) each suite's sweep; returns suite -> its ``runs.parquet``."""
    from bench.studies.sweep import run_sweep

    files = {}
    for suite, spec in zip(lb.suites, lb.sweeps):
        manifest = run_sweep(spec, Path(out) / spec.id, workers=workers, progress=progress, log=log)
        files[suite] = Path(manifest["runs_file"])
    return files


# ---------------------------------------------------------------------------
# the table
# ---------------------------------------------------------------------------
def _ci(values: np.ndarray, idx: np.ndarray, stat) -> tuple[float, float, float]:
    """``stat`` of ``values`` and its 95 % percentile interval over the resampled index sets ``idx`` (n_boot, n)."""
    point = stat(values)
    boots = np.array([stat(values[i]) for i in idx])
    boots = boots[np.isfinite(boots)]
    if not math.isfinite(point) or len(boots) < 0.5 * len(idx):
        return point, math.nan, math.nan
    lo, hi = np.percentile(boots, [2.5, 97.5])
    return point, float(lo), float(hi)


def _mean(v: np.ndarray) -> float:
    v = v[np.isfinite(v)]
    return float(np.mean(v)) if len(v) else math.nan


def law_information(name: str, base: str | None = None) -> str:
    """The compact information contract (:meth:`bench.control.Information.compact`) of the law ``name``, a
    registered law or a variant of the registered ``base`` (``smc@tuned``: ``smc``'s); empty when neither is
    registered."""
    from bench.control import Information

    for candidate in (name, base, name.split("@", 1)[0]):
        if candidate and candidate in registry.controllers:
            info = getattr(registry.controllers.get(candidate), "information", None)
            return info.compact() if isinstance(info, Information) else ""
    return ""


def leaderboard_table(runs, tube: float = 1.0, bootstrap: int = 2000, seed: int = 0,
                      information: dict[str, str] | None = None):
    """Per case and law: the score and the figures beside it, each ``(value, lo, hi)``, ranked by score.

    ``runs``: a sweep's ``runs.parquet`` as a DataFrame. Returns a DataFrame
    with ``case, rank, controller, information`` and for each figure ``<name>``,
    ``<name>_lo``, ``<name>_hi`` (see the module docstring). ``information``:
    law name -> its compact information contract; by default each law's
    (:func:`law_information`).
    """
    import pandas as pd

    rows = []
    for case, g in runs.groupby("case", sort=False):
        cells = g[["disturbance", "replicate"]].drop_duplicates().sort_values(["disturbance", "replicate"])
        keys = list(map(tuple, cells.to_numpy()))
        n = len(keys)
        rng = np.random.default_rng([seed, n])
        idx = rng.integers(0, n, size=(bootstrap, n))  # the same resampled cells for every law (paired)
        for ctrl, h in g.groupby("controller", sort=False):
            h = h.set_index(["disturbance", "replicate"]).reindex(keys)
            ok = (h["status"] == "ok").to_numpy()
            with np.errstate(invalid="ignore"):  # finished (ss metrics defined) and inside the tube
                success = ok & (h["ss_max_error"].to_numpy(dtype=float) <= tube)
            ss = h["ss_rms_error"].to_numpy(dtype=float)
            capped = np.where(success, np.minimum(ss, tube), tube)
            t_end = h["t_end"].to_numpy(dtype=float)
            with np.errstate(invalid="ignore", divide="ignore"):
                rms_u = np.where(ok & (t_end > 0), np.sqrt(h["effort_u"].to_numpy(dtype=float) / t_end), np.nan)
                rms_r = np.where(ok & (t_end > 0), np.sqrt(h["effort_r"].to_numpy(dtype=float) / t_end), np.nan)
            ss_ok = np.where(success, ss, np.nan)
            info = (information or {}).get(ctrl)
            row: dict[str, Any] = {"case": case, "controller": ctrl,
                                   "information": law_information(ctrl) if info is None else info, "runs": n}
            figures = {
                "score": (capped, lambda v: float(np.mean(v))),
                "success": (success.astype(float), lambda v: float(np.mean(v))),
                "ss_rms_ok": (ss_ok, _mean),
                "rms_tau_u": (rms_u, _mean),
                "rms_tau_r": (rms_r, _mean),
                "smooth_u": (np.where(ok, h["smooth_u"].to_numpy(dtype=float), np.nan), _mean),
                "smooth_r": (np.where(ok, h["smooth_r"].to_numpy(dtype=float), np.nan), _mean),
            }
            for name, (values, stat) in figures.items():
                row[name], row[f"{name}_lo"], row[f"{name}_hi"] = _ci(values, idx, stat)
            ct = h["compute_time_median"].to_numpy(dtype=float) if "compute_time_median" in h else np.array([])
            row["compute_time"] = float(np.nanmedian(ct)) if np.isfinite(ct).any() else math.nan
            rows.append(row)
    df = pd.DataFrame(rows)
    if len(df):
        df = df.sort_values(["case", "score", "success"], ascending=[True, True, False], kind="stable")
        df["rank"] = df.groupby("case").cumcount() + 1
    return df


def _fmt(value: float, lo: float = math.nan, hi: float = math.nan, pct: bool = False) -> str:
    from bench.report.tables import format_number

    def f(v):
        return "-" if not math.isfinite(v) else (f"{100 * v:.0f}%" if pct else format_number(v))

    if not math.isfinite(value):
        return "-"
    return f(value) + (f" [{f(lo)}, {f(hi)}]" if math.isfinite(lo) else "")


def _gains_text(spec, controller: str) -> str:
    v = spec.variant(controller)
    return f"`{_relative(v.gains_file)}`" if v.gains_file else "defaults"


def _relative(path: str) -> str:
    """A gains file as the page names it: relative to the data folder's parent (``datasets/gains/...``)."""
    p = Path(path)
    try:
        return (Path("datasets") / p.resolve().relative_to(data_dir().resolve())).as_posix()
    except ValueError:
        return p.as_posix()


def _limits_text(spec) -> str:
    """The suite's actuator limits in the plant's own inputs (a force and moment, or thrust and rudder angle)."""
    act = spec.simulation.actuators
    if act.is_ideal:
        return "ideal"
    plant = registry.plants.get(spec.plant_id)
    (a1, a2), (u1, u2) = plant.input_names, plant.input_units
    return f"`{act.name}` (|{a1}| <= {act.tau_u_max:.3g} {u1}, |{a2}| <= {act.tau_r_max:.3g} {u2})"


def _draws_text(spec) -> str:
    s = spec
    return (f"{s.replicates} replicates of each case x disturbance; plant coefficients "
            f"{', '.join(s.plant.coefficients) or '(none)'} each x U[{1 - s.plant.spread:g}, {1 + s.plant.spread:g}] "
            f"(the laws keep their nominal model); disturbance amplitudes (and a current's speed) x "
            f"U[{1 - s.disturbance.amplitude_spread:g}, {1 + s.disturbance.amplitude_spread:g}] and phases + "
            f"U[-{s.disturbance.phase_spread:.3g}, {s.disturbance.phase_spread:.3g}] rad; initial-state offsets "
            f"N(0, sigma), sigma = {list(s.initial_state.sigma)} (m, m, rad, m/s, m/s, rad/s); seed {s.seed}")


def leaderboard_markdown(lb: Leaderboard, tables: dict[str, Any]) -> str:
    """The page: per suite and case, every law ranked by the score, each figure with its interval."""
    from bench.report.figures import case_order

    spec0 = lb.sweeps[0]
    s = spec0
    lines = ["# Leaderboard" + (f": {lb.title}" if lb.title else ""), "",
             f"Regenerated by `{_command(lb)}` (see `docs/leaderboard.md`); "
             "nothing here is edited by hand. A seeded Monte Carlo sweep per suite; every law meets the same draws "
             "(common random numbers).", "",
             "**Score** (lower is better): the *capped steady-state error*, the mean over a case's runs (every "
             f"disturbance, every replicate) of the run's steady-state RMS position error (m, last "
             f"{s.metrics.ss_window:g} s) when the run succeeded, else the tube, {lb.tube:g} m. A run succeeds when "
             f"it finishes and stays within {lb.tube:g} m of the reference over the steady state. Beside it: the "
             "success rate, the steady-state RMS error of the successful runs, the RMS surge force and yaw "
             "moment (`sqrt(effort / t_end)`), the smoothness (mean |increment| of each command per second) and "
             "the law's median compute time per sample where it is measured (numpy-loop laws; the compiled "
             "kernels' ~0.1 us per step is in `reports/perf.md`).", "",
             f"**Intervals**: 95 % percentile bootstrap, {lb.bootstrap} resamples of the case's (disturbance, "
             "replicate) cells, the same resampled cells for every law. Figures to 3 significant digits.", "",
             "**Draws** per replicate, keyed by sweep, case, disturbance and replicate, never by the law (each "
             "suite's plant coefficients are its own plant's; the figures per suite below).", ""]
    lines += ["## Laws and gains", "", "| law | base | " + " | ".join(f"gains, suite `{n}`" for n in lb.suites) + " |",
              "|---|---|" + "---|" * len(lb.suites)]
    for c in s.controllers:
        v = s.variant(c)
        lines.append(f"| `{c}` | `{v.base}` | " + " | ".join(_gains_text(sp, c) for sp in lb.sweeps) + " |")
    lines.append("")
    for suite, spec in zip(lb.suites, lb.sweeps):
        df = tables[suite]
        sim = spec.simulation
        model = spec.model.name if spec.model is not None else "paper"
        lines += [f"## Suite `{suite}`", "",
                  f"Plant `{spec.plant_id}`, parameter set `{spec.params.name}`; the laws' nominal model "
                  f"`{model}`; control period {sim.control_period:g} s; actuators {_limits_text(spec)}; "
                  f"measurement noise {'none' if sim.noise.is_zero else 'on (the suite file)'}; "
                  f"{len(spec.disturbances)} disturbances ({', '.join(d.id for d in spec.disturbances)}) x "
                  f"{spec.replicates} replicates per case. Draws: {_draws_text(spec)}.", ""]
        for case in case_order(df["case"].unique()):
            sub = df[df["case"] == case].sort_values("rank")
            lines += [f"### `{case}`", "",
                      "| rank | law | information | score (m) | success | ss RMS, successful (m) | RMS tau_u (N) "
                      "| RMS tau_r (N m) | smoothness u (N/s) | smoothness r (N m/s) | compute (ms) |",
                      "|---|---|---|---|---|---|---|---|---|---|---|"]
            for r in sub.itertuples():
                ct = "-" if not math.isfinite(r.compute_time) else f"{1e3 * r.compute_time:.3g}"
                lines.append(f"| {r.rank} | `{r.controller}` | {r.information or '-'} | "
                             f"{_fmt(r.score, r.score_lo, r.score_hi)} | "
                             f"{_fmt(r.success, r.success_lo, r.success_hi, pct=True)} | "
                             f"{_fmt(r.ss_rms_ok, r.ss_rms_ok_lo, r.ss_rms_ok_hi)} | "
                             f"{_fmt(r.rms_tau_u, r.rms_tau_u_lo, r.rms_tau_u_hi)} | "
                             f"{_fmt(r.rms_tau_r, r.rms_tau_r_lo, r.rms_tau_r_hi)} | "
                             f"{_fmt(r.smooth_u, r.smooth_u_lo, r.smooth_u_hi)} | "
                             f"{_fmt(r.smooth_r, r.smooth_r_lo, r.smooth_r_hi)} | {ct} |")
            lines.append("")
    return "\n".join(lines).rstrip() + "\n"


def write_leaderboard(lb: Leaderboard, files: dict[str, Path], reports_dir: Path | None) -> tuple[Path | None, dict]:
    """Compute each suite's table from its runs and write the page (atomically); returns (page, tables)."""
    import pandas as pd

    from bench.logs.atomic import atomic_write_text

    tables = {}
    for suite, spec in zip(lb.suites, lb.sweeps):
        runs = pd.read_parquet(files[suite])
        info = {c: law_information(c, spec.variant(c).base) for c in spec.controllers}
        tables[suite] = leaderboard_table(runs, lb.tube, lb.bootstrap, spec.seed, info)
    page = None
    if reports_dir is not None:
        page = Path(reports_dir) / lb.reports_file
        atomic_write_text(page, leaderboard_markdown(lb, tables))
    return page, tables
