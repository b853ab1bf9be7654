"""The leaderboard's tables: per-run scores, grouped ranks, per-disturbance and per-case tables, the tube line.

Statistics are :mod:`bench.analysis.ranking`'s (stratified bootstrap with
``scipy.stats.bootstrap``, paired comparisons on the common draws, rank
groups); this module turns a suite's ``runs.parquet`` into them.

**Score per run** (lower is better): :func:`run_scores`, the mission score of
:func:`bench.analysis.score.mission_score` (or ``bench.analysis.metrics``'s)
when the runs carry its columns: the path cross-track RMS error after
acquisition if the run ended ok and acquired, else the tube. Without it (runs
written before those metrics) the *capped steady-state error*: the
steady-state RMS position error if the run finished inside the tube, else the
tube. :func:`score_name` says which one a table used.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from bench import registry
from bench.analysis.ranking import order_changes, rank_groups, stratified_interval
from bench.errors import ScenarioError
from bench.scenarios.tables import read_toml

__all__ = ["BEYOND_LIMIT", "SuiteTables", "TUBES", "law_distribution", "law_information", "leaderboard_table",
           "run_scores", "score_name", "suite_tables", "tuning_info"]

TUBES = (0.5, 1.0, 2.0)  #: m, the tubes of the sensitivity line
BEYOND_LIMIT = 0.5  #: a run commanding beyond a limit more than this share of its samples is marked
_KEYS = ["case", "disturbance", "replicate"]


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


def tuning_info(path: str | Path) -> dict[str, Any]:
    """A tuned gains file's ``[tuning]`` table (budget, sampler, seed, best tuning score...), {} without one."""
    try:
        table = read_toml(Path(path))
    except (OSError, ValueError, ScenarioError):
        return {}
    info = table.get("tuning", {})
    return dict(info) if isinstance(info, dict) else {}


def law_distribution(name: str) -> tuple[str, str]:
    """The distribution (and its version) whose entry point provides the law ``name``; ('', '') if none."""
    from importlib import metadata

    for ep in metadata.entry_points(group=registry.controllers.group):
        if ep.name == name:
            dist = getattr(ep, "dist", None)
            return (getattr(dist, "name", "") or "", getattr(dist, "version", "") or "")
    return "", ""


def _mission_score():
    for module in ("bench.analysis.score", "bench.analysis.metrics"):
        try:
            mod = __import__(module, fromlist=["mission_score"])
        except ImportError:
            continue
        if hasattr(mod, "mission_score"):
            return mod.mission_score
    return None


def score_name(runs) -> str:
    """``"mission"`` when :func:`run_scores` uses the mission score on these runs, else ``"steady-state"``."""
    return "mission" if _mission_score() is not None and "path_ct_rms_error" in runs.columns else "steady-state"


def run_scores(runs, tube: float) -> np.ndarray:
    """The score of every run (m; see the module docstring), capped at ``tube``."""
    fn = _mission_score()
    if fn is not None and "path_ct_rms_error" in runs.columns:
        return np.minimum(np.asarray(fn(runs, tube), dtype=float), tube)
    ok = (runs["status"] == "ok").to_numpy()
    with np.errstate(invalid="ignore"):
        success = ok & (runs["ss_max_error"].to_numpy(dtype=float) <= tube)
    return np.where(success, np.minimum(runs["ss_rms_error"].to_numpy(dtype=float), tube), tube)


def _beyond(runs) -> np.ndarray:
    """Per run: True when it commanded beyond an actuator limit more than half of the time
    (:func:`bench.analysis.score.beyond_limit_runs`; on runs without its columns, ``sat_frac_*``: the same
    share, of the control steps)."""
    if "cmd_beyond_limit_u" in runs.columns and "cmd_beyond_limit_r" in runs.columns:
        try:
            from bench.analysis.score import beyond_limit_runs
        except ImportError:
            pass
        else:
            return np.asarray(beyond_limit_runs(runs, BEYOND_LIMIT), dtype=bool)
    cols = [c for c in ("cmd_beyond_limit_u", "cmd_beyond_limit_r") if c in runs.columns] or \
        [c for c in ("sat_frac_u", "sat_frac_r") if c in runs.columns]
    if not cols:
        return np.zeros(len(runs), dtype=bool)
    with np.errstate(invalid="ignore"):
        return np.any([runs[c].to_numpy(dtype=float) > BEYOND_LIMIT for c in cols], axis=0)


def effort_kind(runs, ideal: bool) -> tuple[str, str, str, bool]:
    """``(column u, column r, "applied" | "commanded", rms)``: the applied effort when the runs carry it (the
    whole-mission metrics' ``rms_tau_u_applied``, ``rms_tau_r_applied``, already RMS: ``rms`` True), or the
    actuators are ideal (the command is applied), else the commanded one (``effort_u``, ``effort_r``: integrals
    of the square, N^2 s and N^2 m^2 s, whose RMS is ``sqrt(effort / t_end)``)."""
    if "rms_tau_u_applied" in runs.columns and "rms_tau_r_applied" in runs.columns:
        return "rms_tau_u_applied", "rms_tau_r_applied", "applied", True
    return "effort_u", "effort_r", "applied" if ideal else "commanded", False


@dataclass
class SuiteTables:
    """One suite's tables (DataFrames) and its tube line."""

    pooled: Any  #: one row per entry, in rank order (pooled over cases and disturbances)
    by_disturbance: dict[str, Any] = field(default_factory=dict)  #: disturbance -> compact table
    by_case: dict[str, Any] = field(default_factory=dict)  #: case -> compact table
    tube_line: str = ""
    score: str = "mission"  #: which score (:func:`score_name`)
    effort: str = "commanded"  #: the effort columns' kind
    runs: int = 0  #: runs per entry


def _aligned(runs, entries) -> tuple[list[tuple], dict[str, Any]]:
    """The draws common to every entry (sorted keys) and each entry's runs indexed on them."""
    keys = sorted(map(tuple, runs[_KEYS].drop_duplicates().to_numpy().tolist()))
    out = {}
    for name in entries:
        h = runs[runs["controller"] == name].set_index(_KEYS)
        missing = len(keys) - len(h.index.intersection(keys))
        if missing:
            raise ValueError(f"runs of '{name}': {missing} of the {len(keys)} draws missing, expected every "
                             "entry on the same draws (common random numbers)")
        out[name] = h.reindex(keys)
    return keys, out


def _ranked_frame(scores: Mapping[str, np.ndarray], strata, bootstrap: int, seed: int):
    import pandas as pd

    rows = []
    for e in rank_groups(scores, strata, bootstrap, seed):
        nxt = e.vs_next
        rows.append({"rank": e.label, "group": e.group, "controller": e.name, "score": e.mean, "score_lo": e.lo,
                     "score_hi": e.hi, "next": nxt.b if nxt else "",
                     "diff_next": nxt.mean_diff if nxt else math.nan, "diff_next_lo": nxt.lo if nxt else math.nan,
                     "diff_next_hi": nxt.hi if nxt else math.nan, "p_next": nxt.p_better if nxt else math.nan})
    return pd.DataFrame(rows)


def suite_tables(runs, tube: float = 1.0, bootstrap: int = 2000, seed: int = 0, ideal: bool = False,
                 entries: list[str] | None = None, information: Mapping[str, str] | None = None) -> SuiteTables:
    """A suite's tables from its runs (a ``runs.parquet`` DataFrame); ``entries``: default every controller."""
    entries = list(entries or dict.fromkeys(runs["controller"]))
    runs = runs[runs["controller"].isin(entries)]
    if information is None:  # each law's declared contract (a variant: its base's)
        information = {n: law_information(n) for n in entries}
    keys, by = _aligned(runs, entries)
    cases = [k[0] for k in keys]
    dists = [k[1] for k in keys]
    strata = list(zip(cases, dists))
    score_by_tube = {t: {n: run_scores(by[n].reset_index(), t) for n in entries} for t in TUBES}
    scores = {n: run_scores(by[n].reset_index(), tube) for n in entries}
    pooled = _ranked_frame(scores, strata, bootstrap, seed)
    u_col, r_col, kind, is_rms = effort_kind(runs, ideal)
    extra = {}
    for n in entries:
        h = by[n]
        ok = (h["status"] == "ok").to_numpy()
        t_end = h["t_end"].to_numpy(dtype=float)
        with np.errstate(invalid="ignore", divide="ignore"):
            u, r = h[u_col].to_numpy(dtype=float), h[r_col].to_numpy(dtype=float)
            if not is_rms:  # integrals of the square: RMS over the run's length
                u, r = np.sqrt(u / t_end), np.sqrt(r / t_end)
            rms_u = np.where(ok & (t_end > 0), u, np.nan)
            rms_r = np.where(ok & (t_end > 0), r, np.nan)
        success = scores[n] < tube
        if "acquisition_time" in h.columns:
            acq = h["acquisition_time"].to_numpy(dtype=float)
        else:
            acq = np.full(len(h), math.nan)
        row = {"information": (information or {}).get(n, ""), "runs": len(h),
               "beyond": int(_beyond(h.reset_index()).sum())}
        for name, values in (("success", success.astype(float)), ("rms_tau_u", rms_u), ("rms_tau_r", rms_r),
                             ("acquisition", np.where(ok, acq, np.nan))):
            row[name], row[f"{name}_lo"], row[f"{name}_hi"] = stratified_interval(values, strata, bootstrap, seed)
        ct = h["compute_time_median"].to_numpy(dtype=float) if "compute_time_median" in h else np.array([])
        row["compute_time"] = float(np.nanmedian(ct)) if np.isfinite(ct).any() else math.nan
        extra[n] = row
    for col in next(iter(extra.values()), {}):
        pooled[col] = [extra[c][col] for c in pooled["controller"]]
    out = SuiteTables(pooled, score=score_name(runs), effort=kind, runs=len(keys))
    for d in dict.fromkeys(dists):
        sel = np.array([x == d for x in dists])
        out.by_disturbance[d] = _compact({n: s[sel] for n, s in scores.items()}, np.array(cases)[sel].tolist(),
                                         bootstrap, seed, tube)
    for c in dict.fromkeys(cases):
        sel = np.array([x == c for x in cases])
        out.by_case[c] = _compact({n: s[sel] for n, s in scores.items()}, np.array(dists)[sel].tolist(),
                                  bootstrap, seed, tube)
    rankings = {t: rank_groups(score_by_tube[t], strata, bootstrap, seed) for t in TUBES}
    out.tube_line = tube_sentence(rankings)
    return out


def _compact(scores, strata, bootstrap, seed, tube):
    df = _ranked_frame(scores, strata, bootstrap, seed)
    df["success"] = [float(np.mean(scores[c] < tube)) for c in df["controller"]]
    return df


def tube_sentence(rankings) -> str:
    """One line: whether the order (by mean score) and the rank groups change with the tube (0.5, 1, 2 m)."""
    order_same, groups_same, labels = order_changes(rankings)
    tubes = ", ".join(f"{t:g}" for t in rankings)
    places: dict[str, list[int]] = {}
    for r in rankings.values():
        for k, e in enumerate(sorted(r, key=lambda e: (e.mean, e.name)), 1):
            places.setdefault(e.name, []).append(k)
    moved = [f"`{n}` {' / '.join(map(str, v))}" for n, v in sorted(places.items()) if len(set(v)) > 1]
    order = "the order by mean score is the same" if order_same else \
        "the order by mean score changes (place at " + tubes + " m: " + ", ".join(moved) + ")"
    moved = [f"`{n}` {' / '.join(v)}" for n, v in sorted(labels.items()) if len(set(v)) > 1]
    groups = "the rank groups are the same" if groups_same else \
        "the rank groups change (rank at " + tubes + " m: " + ", ".join(moved) + ")"
    return f"With the tube at {tubes} m, {order}; {groups}."


def leaderboard_table(runs, tube: float = 1.0, bootstrap: int = 2000, seed: int = 0,
                      information: Mapping[str, str] | None = None):
    """Per case, the grouped table of :func:`suite_tables` (strata: disturbance), with a ``case`` column."""
    import pandas as pd

    frames = []
    for case, g in runs.groupby("case", sort=False):
        t = suite_tables(g, tube, bootstrap, seed, information=information).pooled
        t.insert(0, "case", case)
        frames.append(t)
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()
