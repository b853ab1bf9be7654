"""The leaderboard's figures, per suite: score against effort (Pareto), best tuning score against trials.

* :func:`pareto_figure`: two panels, the entry's mean score (m) against its
  RMS surge force (N) and its RMS yaw moment (N m), one point per entry; a
  tuned entry (``law@tuned``) is a filled marker joined to its default by a
  thin line, the default an open one, both in the law's colour. The entries
  no other entry beats on both score and that effort (the Pareto front) are
  joined by a dashed grey line.
* :func:`tuning_figure`: the best tuning score so far (m) against the trial
  number, one line per law (a study's trials: ``trial``, ``best``).

Both are drawn on a :class:`matplotlib.figure.Figure` (no pyplot state) and
written by :func:`bench.report.figures.save_figure` (deterministic bytes).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Mapping

import numpy as np

__all__ = ["pareto_figure", "pareto_front", "tuning_figure"]


def pareto_front(score, effort) -> np.ndarray:
    """Indices of the points no other point beats on both (lower score and lower effort), by effort."""
    s, e = np.asarray(score, float), np.asarray(effort, float)
    keep = [i for i in range(len(s)) if np.isfinite(s[i]) and np.isfinite(e[i]) and not any(
        (s[j] <= s[i] and e[j] <= e[i] and (s[j] < s[i] or e[j] < e[i])) for j in range(len(s))
        if np.isfinite(s[j]) and np.isfinite(e[j]))]
    return np.array(sorted(keep, key=lambda i: e[i]), dtype=int)


def _spread(values) -> float:
    """max / min of the finite positive values (1 without two of them): a log axis above 20."""
    v = np.asarray(values, float)
    v = v[np.isfinite(v) & (v > 0)]
    return float(v.max() / v.min()) if len(v) > 1 else 1.0


def _base(name: str) -> str:
    return name.split("@", 1)[0]


def pareto_figure(table, path: str | Path, title: str = "", effort: str = "applied") -> Path:
    """Score against RMS force and moment, one point per row of ``table`` (``controller, score, rms_tau_u,
    rms_tau_r``)."""
    from matplotlib.figure import Figure

    from bench.report.figures import controller_colour, save_figure

    names = list(table["controller"])
    bases = sorted({_base(n) for n in names})
    fig = Figure(figsize=(9.0, 3.8), dpi=100, layout="constrained")
    axes = fig.subplots(1, 2, sharey=True)
    score = table["score"].to_numpy(float)
    for ax, col, label in ((axes[0], "rms_tau_u", "RMS surge force (N)"), (axes[1], "rms_tau_r", "RMS yaw moment (N m)")):
        eff = table[col].to_numpy(float)
        labels: dict[tuple[float, float], list[str]] = {}  # coincident points (a tuning that kept the start) share one
        for i, n in enumerate(names):
            if not (math.isfinite(score[i]) and math.isfinite(eff[i])):
                continue
            colour = controller_colour(_base(n), bases)
            tuned = "@tuned" in n
            ax.plot([eff[i]], [score[i]], "o", ms=6, color=colour, mfc=colour if tuned else "white", mew=1.4)
            labels.setdefault((float(eff[i]), float(score[i])), []).append(n)
            if tuned and _base(n) in names:
                j = names.index(_base(n))
                if math.isfinite(eff[j]) and math.isfinite(score[j]):
                    ax.plot([eff[j], eff[i]], [score[j], score[i]], "-", lw=0.6, color=colour)
        for (x, y), ns in labels.items():
            ax.annotate(", ".join(ns), (x, y), fontsize=6, xytext=(3, 3), textcoords="offset points")
        front = pareto_front(score, eff)
        if len(front) > 1:
            ax.plot(eff[front], score[front], "--", lw=0.8, color="0.5", zorder=0)
        ax.set_xlabel(f"{label}, {effort}")
        if _spread(eff) > 20:
            ax.set_xscale("log")
        ax.grid(True, lw=0.3)
    axes[0].set_ylabel("score (m), lower is better")
    if _spread(score) > 20:
        axes[0].set_yscale("log")
    if title:
        fig.suptitle(title + " (open: defaults, filled: tuned)", fontsize=9)
    return save_figure(fig, path)


def tuning_figure(trials: Mapping[str, "object"], path: str | Path, title: str = "") -> Path:
    """Best tuning score so far against the trial, one line per law (``trials``: law -> DataFrame with
    ``trial`` and ``best``)."""
    from matplotlib.figure import Figure

    from bench.report.figures import controller_colour, save_figure

    fig = Figure(figsize=(6.0, 3.8), dpi=100, layout="constrained")
    ax = fig.subplots()
    laws = sorted(trials)
    from matplotlib.ticker import MaxNLocator

    every = []
    for law in laws:
        df = trials[law]
        t, b = df["trial"].to_numpy(float), df["best"].to_numpy(float)
        every.append(b)
        ax.plot(t, b, drawstyle="steps-post", marker=".", ms=3, color=controller_colour(law, laws), label=law, lw=1.2)
    if every and _spread(np.concatenate(every)) > 20:
        ax.set_yscale("log")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("trial")
    ax.set_ylabel("best tuning score so far (m)")
    ax.grid(True, lw=0.3)
    if laws:
        ax.legend(fontsize=7, ncols=2)
    if title:
        ax.set_title(title, fontsize=9)
    return save_figure(fig, path)
