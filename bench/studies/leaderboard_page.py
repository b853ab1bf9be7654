"""The leaderboard's page (``reports/leaderboard.md``) and its figures (``reports/leaderboard/``).

The page states the protocol at the top, names every entry's gains, then per
suite: its settings, the tube line, the grouped table (pooled over the
suite's cases and disturbances), a table per disturbance and per case, and
the figures (score against effort; best tuning score against trials).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from bench import registry
from bench.scenarios.tables import data_dir

__all__ = ["leaderboard_markdown", "read_trials", "write_figures"]

FIGURES_DIR = "leaderboard"  #: the figures' folder inside the reports folder
_MARK = "\u2020"  #: an entry with runs commanding beyond a limit > 50 % of the time (bench.analysis.score's mark)


def _fmt(value: float, lo: float = math.nan, hi: float = math.nan, pct: bool = False) -> str:
    from bench.report.tables import format_number

    def f(v):
        return "-" if not math.isfinite(v) else (f"{100 * v:.0f}%" if pct else format_number(v))

    if not math.isfinite(value):
        return "-"
    return f(value) + (f" [{f(lo)}, {f(hi)}]" if math.isfinite(lo) else "")


def _relative(path: str) -> str:
    """A gains file as the page names it: relative to the data folder's parent (``datasets/gains/...``)."""
    p = Path(path)
    try:
        return (Path("datasets") / p.resolve().relative_to(data_dir().resolve())).as_posix()
    except ValueError:
        return p.as_posix() if not p.is_absolute() else p.name


def _gains_text(spec, controller: str) -> str:
    from bench.studies.leaderboard_tables import tuning_info

    v = spec.variant(controller)
    if not v.gains_file:
        return "defaults" if controller in spec.controllers else "-"
    info = tuning_info(v.gains_file)
    extra = f" (budget {info['budget']})" if "budget" in info else ""
    return f"`{_relative(v.gains_file)}`{extra}"


def _limits_text(spec) -> str:
    act = spec.simulation.actuators
    if act.is_ideal:
        return "ideal"
    plant = registry.plants.get(spec.plant_id)
    (a1, a2), (u1, u2) = plant.input_names, plant.input_units
    name = f"`{act.name}`" if act.name else "the suite's own"  # a suite may set its limits inline ([actuators])
    return f"{name} (|{a1}| <= {act.tau_u_max:.3g} {u1}, |{a2}| <= {act.tau_r_max:.3g} {u2})"


def _draws_text(spec) -> str:
    s = spec
    return (f"plant coefficients {', '.join(s.plant.coefficients) or '(none)'} each x U[{1 - s.plant.spread:g}, "
            f"{1 + s.plant.spread:g}] (the laws keep their nominal model); disturbance amplitudes (and a current's "
            f"speed) x U[{1 - s.disturbance.amplitude_spread:g}, {1 + s.disturbance.amplitude_spread:g}] and "
            f"phases + U[-{s.disturbance.phase_spread:.3g}, {s.disturbance.phase_spread:.3g}] rad; initial-state "
            f"offsets N(0, sigma), sigma = {list(s.initial_state.sigma)} (m, m, rad, m/s, m/s, rad/s); seed "
            f"{s.seed}, key `{s.id}`")


def _best_score(info: dict) -> float:
    v = info.get("best_score")
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        return float(v)
    for k, v in info.items():
        if "best" in k and isinstance(v, (int, float)) and not isinstance(v, bool):
            return float(v)
    return math.nan


def read_trials(path: Path):
    """A study's trials as a DataFrame with ``trial`` and ``best`` (best score so far): a CSV or JSON with
    ``trial``/``number`` and ``best``/``best_so_far`` (or ``score``/``value``, whose running minimum it is)."""
    import pandas as pd

    df = pd.read_csv(path) if path.suffix == ".csv" else pd.DataFrame(_json_trials(path))
    cols = {c.lower(): c for c in df.columns}
    trial = next((cols[c] for c in ("trial", "number", "trial_number") if c in cols), None)
    best = next((cols[c] for c in ("best", "best_so_far", "best_score") if c in cols), None)
    score = next((cols[c] for c in ("score", "value", "tuning_score") if c in cols), None)
    if trial is None or (best is None and score is None):
        return None
    out = pd.DataFrame({"trial": df[trial].astype(float)})
    out["best"] = df[best].astype(float) if best is not None else df[score].astype(float).cummin()
    return out.sort_values("trial")


def _json_trials(path: Path):
    import json

    data = json.loads(path.read_text())
    return data.get("trials", data) if isinstance(data, dict) else data


def _trials_file(reports_dir: Path, gains_file: str, suite: str, law: str) -> Path | None:
    from bench.studies.leaderboard_tables import tuning_info

    info = tuning_info(gains_file)
    named = [Path(str(info[k])) for k in ("trials", "trials_file") if k in info]
    base = reports_dir / "tune"
    for p in named + [base / suite / f"{law}.csv", base / suite / f"{law}.json", base / f"{suite}-{law}.csv",
                      base / f"{suite}-{law}.json", base / f"{law}-{suite}.csv", base / f"{law}-{suite}.json"]:
        for q in (p, base / p.name, reports_dir.parent / p):
            if q.is_file():
                return q
    return None


def write_figures(lb, tables, reports_dir: Path) -> dict[str, list[tuple[str, str]]]:
    """Per suite, the Pareto figure and (with tuned entries whose trials are found) the tuning figure;
    returns suite -> [(caption, path relative to the reports folder)]."""
    from bench.report.figures_leaderboard import pareto_figure, tuning_figure

    out: dict[str, list[tuple[str, str]]] = {}
    folder = reports_dir / FIGURES_DIR
    for suite, spec in zip(lb.suites, lb.sweeps):
        t = tables[suite]
        rel = f"{FIGURES_DIR}/{lb.id}-{suite}-pareto.png"
        pareto_figure(t.pooled, reports_dir / rel, f"suite {suite}: score against effort", t.effort)
        out[suite] = [(f"Score against RMS force and moment ({t.effort}), one point per entry", rel)]
        trials = {}
        for c in spec.controllers:
            if c.endswith("@tuned"):
                f = _trials_file(reports_dir, spec.variant(c).gains_file, suite, c.split("@", 1)[0])
                df = read_trials(f) if f is not None else None
                if df is not None and len(df):
                    trials[c.split("@", 1)[0]] = df
        if trials:
            rel = f"{FIGURES_DIR}/{lb.id}-{suite}-tuning.png"
            tuning_figure(trials, reports_dir / rel, f"suite {suite}: tuning")
            out[suite].append(("Best tuning score against trials, one line per law", rel))
    folder.mkdir(parents=True, exist_ok=True)
    return out


def _protocol(lb, tables) -> list[str]:
    s = lb.sweeps[0]
    t0 = next(iter(tables.values()))
    score = ("the path cross-track RMS error after acquisition (m; `path_ct_rms_error`) if the run ended ok and "
             f"acquired the {lb.tube:g} m tube, else the tube" if t0.score == "mission" else
             f"the steady-state RMS position error (m, last {s.metrics.ss_window:g} s) if the run finished "
             f"inside the {lb.tube:g} m tube over the steady state, else the tube (these runs carry no mission "
             "metrics)")
    budgets = sorted({str(_gains_budget(sp, c)) for sp in lb.sweeps for c in sp.controllers if c.endswith("@tuned")})
    draws = sorted({str(_tuning(sp, c).get("draws")) for sp in lb.sweeps for c in sp.controllers
                    if c.endswith("@tuned") and _tuning(sp, c).get("draws")})
    where = f"`{'`, `'.join(draws)}`" if draws else "another key (named in each tuned file's `[tuning]`)"
    return [
        "## Protocol", "",
        f"- **Test draws**: per suite, {s.replicates} replicates of every case x disturbance, drawn under the key "
        f"`{lb.id}-<suite>` (seed {s.seed}), the same for every entry (common random numbers). **Tuning draws** "
        f"(`bench tune --suite`, `docs/tuning.md`): the same dispersions under {where}, so no test draw is "
        "tuned on.",
        f"- **Entries**: each law at its defaults (or the suite's gains file) and, where "
        f"`datasets/gains/<suite>/<law>.toml` exists, tuned (`law@tuned`); every tuned law has the same budget "
        f"({', '.join(budgets) + ' trials' if budgets else 'no tuned entry on this page'}).",
        f"- **Score** per run (lower is better): {score}. An entry's score is the mean over its runs.",
        f"- **Strata**: intervals are 95 % stratified bootstrap intervals ({lb.bootstrap} resamples, "
        "`scipy.stats.bootstrap`, percentile): the replicates are resampled within each (case, disturbance) "
        "stratum. **Paired** comparisons on the common draws: the mean difference to the next entry with its "
        "interval, and P(beats next) = the share of draws on which it scores lower (ties one half).",
        "- **Groups**: the best entry not yet placed leads a group; every entry whose paired interval against "
        "it contains zero shares its rank (`1=`, `2=`...); no rank comes from a tie or from the file's order.",
        "- **Information** column: what each law knows (`bench.control.Information`: the model it designs on, "
        "the velocity it measures, what it knows of the current, its preview). A run commanding beyond an "
        "actuator limit more than 50 % of the time is counted in the column *beyond limit*; an entry with "
        f"such runs is marked `{_MARK}`.", ""]


def _tuning(spec, c) -> dict:
    from bench.studies.leaderboard_tables import tuning_info

    return tuning_info(spec.variant(c).gains_file)


def _gains_budget(spec, c):
    from bench.studies.leaderboard_tables import tuning_info

    return tuning_info(spec.variant(c).gains_file).get("budget", "?")


def _tuning_cells(spec, c: str, score: float) -> str:
    from bench.studies.leaderboard_tables import tuning_info

    if not c.endswith("@tuned"):
        return "- | - | -"
    info = tuning_info(spec.variant(c).gains_file)
    best = _best_score(info)
    gap = score - best if math.isfinite(best) else math.nan
    return f"{info.get('budget', '-')} | {_fmt(best)} | {_fmt(gap)}"


def _pooled_table(spec, t) -> list[str]:
    eff = t.effort
    lines = [f"| rank | entry | information | score (m) | vs next: diff (m) | P(beats next) | in tube | "
             f"RMS tau_u, {eff} (N) | RMS tau_r, {eff} (N m) | beyond limit | acquisition (s) | compute (ms) | "
             "budget | tuning score (m) | test - tuning (m) |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in t.pooled.itertuples():
        mark = f" {_MARK}" if r.beyond else ""
        ct = "-" if not math.isfinite(r.compute_time) else f"{1e3 * r.compute_time:.3g}"
        nxt = _fmt(r.diff_next, r.diff_next_lo, r.diff_next_hi) if r.next else "-"
        p = f"{100 * r.p_next:.0f}%" if r.next else "-"
        lines.append(f"| {r.rank} | `{r.controller}`{mark} | {r.information or '-'} | "
                     f"{_fmt(r.score, r.score_lo, r.score_hi)} | {nxt} | {p} | "
                     f"{_fmt(r.success, r.success_lo, r.success_hi, pct=True)} | "
                     f"{_fmt(r.rms_tau_u, r.rms_tau_u_lo, r.rms_tau_u_hi)} | "
                     f"{_fmt(r.rms_tau_r, r.rms_tau_r_lo, r.rms_tau_r_hi)} | {r.beyond} of {r.runs} | "
                     f"{_fmt(r.acquisition)} | {ct} | {_tuning_cells(spec, r.controller, r.score)} |")
    return lines + [""]


def _compact_table(df) -> list[str]:
    lines = ["| rank | entry | score (m) | vs next: diff (m) | P(beats next) | in tube |", "|---|---|---|---|---|---|"]
    for r in df.itertuples():
        nxt = _fmt(r.diff_next, r.diff_next_lo, r.diff_next_hi) if r.next else "-"
        p = f"{100 * r.p_next:.0f}%" if r.next else "-"
        lines.append(f"| {r.rank} | `{r.controller}` | {_fmt(r.score, r.score_lo, r.score_hi)} | {nxt} | {p} | "
                     f"{100 * r.success:.0f}% |")
    return lines + [""]


def _command(lb) -> str:
    """The command that regenerates ``lb``'s page, with no absolute path: ``bench leaderboard [ID]`` for a
    shipped file, else the file's path relative to the current folder (its name alone if it is elsewhere)."""
    src = Path(lb.source).resolve()
    if src == (data_dir() / "leaderboards" / f"{src.stem}.toml").resolve():
        cmd = "bench leaderboard" + ("" if src.stem == "leaderboard" else f" {src.stem}")
    else:
        try:
            cmd = f"bench leaderboard {src.relative_to(Path.cwd().resolve()).as_posix()}"
        except ValueError:
            cmd = f"bench leaderboard {src.name}"
    for e in lb.entries:
        cmd += f" --controller {e.name}" + (f" --gains {Path(e.gains).name}" if e.gains else "")
    return cmd




def leaderboard_markdown(lb, tables: dict[str, Any], figures: dict[str, list] | None = None,
                         reports_dir: Path | None = None) -> str:
    """The page (see the module docstring)."""
    from bench.report.figures import case_order, disturbance_order

    lines = ["# Leaderboard" + (f": {lb.title}" if lb.title else ""), "",
             f"Regenerated by `{_command(lb)}` (see `docs/leaderboard.md`); nothing here is edited by hand. "
             "Figures to 3 significant digits; intervals in brackets.", ""]
    lines += _protocol(lb, tables)
    names = list(dict.fromkeys(c for sp in lb.sweeps for c in sp.controllers))
    lines += ["## Entries and gains", "", "| entry | base | " + " | ".join(f"gains, suite `{n}`" for n in lb.suites)
              + " |", "|---|---|" + "---|" * len(lb.suites)]
    for c in names:
        base = c.split("@", 1)[0]
        lines.append(f"| `{c}` | `{base}` | " + " | ".join(_gains_text(sp, c) for sp in lb.sweeps) + " |")
    lines.append("")
    if lb.entries:
        from bench.studies.leaderboard_tables import law_distribution as _distribution

        lines += ["Third-party entries (manifest in `<out>/entries/<name>.json`): " + "; ".join(
            f"`{e.name}` from " + ("distribution `{}` {}".format(*_distribution(e.name)) if _distribution(e.name)[0]
                                   else "no installed distribution") for e in lb.entries) + ".", ""]
    for suite, spec in zip(lb.suites, lb.sweeps):
        t = tables[suite]
        sim = spec.simulation
        model = spec.model.name if spec.model is not None else "paper"
        lines += [f"## Suite `{suite}`", "",
                  f"Plant `{spec.plant_id}`, parameter set `{spec.params.name}`; the laws' nominal model `{model}`; "
                  f"control period {sim.control_period:g} s; actuators {_limits_text(spec)}; measurement noise "
                  f"{'none' if sim.noise.is_zero else 'on (the suite file)'}; cases "
                  f"{', '.join(c.id for c in spec.cases)}; disturbances {', '.join(d.id for d in spec.disturbances)}; "
                  f"{t.runs} runs per entry. Draws: {_draws_text(spec)}.", "", f"**Tube**: {t.tube_line}", "",
                  "### All cases and disturbances (strata: case x disturbance)", ""]
        lines += _pooled_table(spec, t)
        for d in disturbance_order(t.by_disturbance):
            lines += [f"### Disturbance `{d}` (strata: case)", ""] + _compact_table(t.by_disturbance[d])
        for c in case_order(t.by_case):
            lines += [f"### Case `{c}` (strata: disturbance)", ""] + _compact_table(t.by_case[c])
        for caption, rel in (figures or {}).get(suite, []):
            lines += [f"![{caption}]({rel})", "", f"*{caption}.*", ""]
    return "\n".join(lines).rstrip() + "\n"
