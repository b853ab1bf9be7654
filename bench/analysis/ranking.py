"""Statistics of a ranking on common random numbers: stratified bootstrap, paired comparisons, rank groups.

Pure functions of per-run score tables (numpy arrays aligned on the *draws*:
entry ``k`` of every law's array is the same (case, disturbance, replicate)
draw), used by the leaderboard (:mod:`bench.studies.leaderboard`,
``docs/leaderboard.md``).

* **Stratified bootstrap** (:func:`stratified_interval`): the replicates are
  resampled with replacement *within* each stratum (a (case, disturbance)
  cell of the design), never across strata, so an interval reflects the
  replicate uncertainty and not a random mix of still water and current. The
  statistic is the pooled mean, ``sum_k n_k mean_k / sum_k n_k`` (each
  stratum weighted by its runs: the plain mean of the runs). The resampling
  is ``scipy.stats.bootstrap`` with one sample per stratum (scipy resamples
  each sample independently: a stratified bootstrap), ``method="percentile"``
  (BCa's jackknife is undefined on the many degenerate strata a capped score
  has: every replicate at the cap), vectorised over the laws, so every law
  and every difference of one call meets the same resampled replicates. A
  stratum with a single run cannot be resampled: it enters as a constant (no
  spread); with no stratum of two runs the interval is NaN.
* **Paired comparison** (:func:`paired_comparison`): on the common draws the
  difference ``d_k = a_k - b_k`` per draw; its mean with the stratified
  interval above, and ``P(a beats b)`` = the share of the draws on which
  ``a`` scores lower (lower is better), ties counting one half (the
  probability of improvement of Agarwal et al. 2021, *Deep RL at the edge of
  the statistical precipice* (rliable), on paired draws instead of all pairs
  of runs).
* **Rank groups** (:func:`rank_groups`): the laws ordered by mean score
  (ties broken by name, never by input order); the best law not yet placed
  leads a group, and every law not yet placed whose paired interval against
  that leader contains zero joins it; then the next group. A group of two or
  more is written ``1=``, ``2=``...: its members share the rank, no ordinal
  rank comes from a tie or from file order. Groups are numbered 1, 2, 3...
  (dense). Within a group the laws are listed by mean score, then name.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

__all__ = ["Comparison", "RankedEntry", "order_changes", "paired_comparison", "rank_groups", "stratified_interval"]

LEVEL = 0.95


def _strata_index(strata: Sequence) -> list[np.ndarray]:
    """The positions of each stratum's members, strata in order of first appearance."""
    labels = list(map(lambda s: tuple(s) if isinstance(s, (list, tuple, np.ndarray)) else s, strata))
    seen: dict = {}
    for k, s in enumerate(labels):
        seen.setdefault(s, []).append(k)
    return [np.asarray(v, dtype=int) for v in seen.values()]


def _batch_interval(values: np.ndarray, groups: list[np.ndarray], n_resamples: int, seed: int,
                    level: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pooled mean and stratified percentile interval of every row of ``values`` (m, n), no NaN inside."""
    from scipy.stats import bootstrap

    m = values.shape[0]
    point = values.mean(axis=1)
    resampled = [g for g in groups if len(g) >= 2]
    if not resampled:
        return point, np.full(m, math.nan), np.full(m, math.nan)
    total = sum(len(g) for g in groups)
    fixed = sum(values[:, g].sum(axis=1) for g in groups if len(g) < 2) if len(resampled) < len(groups) else 0.0
    weights = [len(g) / total for g in resampled]

    def pooled(*samples, axis=-1):
        return sum(w * s.mean(axis=axis) for w, s in zip(weights, samples)) + np.asarray(fixed) / total

    if np.all(values == values[:, :1]):  # every row constant: no resampling can move it
        return point, point.copy(), point.copy()
    res = bootstrap([values[:, g] for g in resampled], pooled, n_resamples=n_resamples, confidence_level=level,
                    method="percentile", rng=np.random.default_rng(seed), vectorized=True, axis=-1)
    lo, hi = np.asarray(res.confidence_interval.low, float), np.asarray(res.confidence_interval.high, float)
    # a row constant inside each stratum has every resample equal to its mean: pin it (no rounding spread)
    flat = np.array([all(np.all(values[i, g] == values[i, g[0]]) for g in resampled) for i in range(m)])
    lo[flat], hi[flat] = point[flat], point[flat]
    return point, lo, hi


def stratified_interval(values, strata: Sequence, n_resamples: int = 2000, seed: int = 0,
                        level: float = LEVEL) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(mean, lo, hi)`` of each row of ``values`` ((n,) or (m, n)) with a stratified bootstrap interval.

    ``strata``: a label per column (a (case, disturbance) pair, a disturbance
    name...). NaN entries of a row are left out of that row (its mean is over
    its finite entries, its strata over theirs); a row with none is NaN.
    Every row of one call meets the same resampled replicates (same seed).
    """
    v = np.asarray(values, dtype=float)
    one = v.ndim == 1
    v = np.atleast_2d(v)
    if v.shape[1] != len(strata):
        raise ValueError(f"values: found {v.shape[1]} columns, expected one per stratum label ({len(strata)})")
    groups = _strata_index(strata)
    point, lo, hi = (np.full(v.shape[0], math.nan) for _ in range(3))
    finite = np.isfinite(v)
    whole = finite.all(axis=1)
    if whole.any():
        point[whole], lo[whole], hi[whole] = _batch_interval(v[whole], groups, n_resamples, seed, level)
    for i in np.flatnonzero(~whole & finite.any(axis=1)):  # rows with gaps: each stratum's finite entries
        parts = [v[i, g][finite[i, g]] for g in groups]
        parts = [x for x in parts if len(x)]
        ends = np.cumsum([len(x) for x in parts])
        sub = [np.arange(e - len(x), e) for x, e in zip(parts, ends)]
        p, a, b = _batch_interval(np.concatenate(parts)[None, :], sub, n_resamples, seed, level)
        point[i], lo[i], hi[i] = p[0], a[0], b[0]
    return (point[0], lo[0], hi[0]) if one else (point, lo, hi)


@dataclass(frozen=True)
class Comparison:
    """``a`` against ``b`` on their common draws (lower is better)."""

    a: str
    b: str
    mean_diff: float  #: mean of a_k - b_k (the score's unit)
    lo: float  #: the stratified 95 % interval of the mean difference
    hi: float
    p_better: float  #: share of the draws on which a scores lower than b (ties one half)

    @property
    def distinguishable(self) -> bool:
        """False when the interval contains zero (or is undefined)."""
        return math.isfinite(self.lo) and (self.lo > 0 or self.hi < 0)


def _p_better(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.mean((a < b) + 0.5 * (a == b)))


def paired_comparison(a, b, strata: Sequence, n_resamples: int = 2000, seed: int = 0, names=("a", "b"),
                      level: float = LEVEL) -> Comparison:
    """``a`` against ``b`` (arrays aligned on the draws): mean paired difference, its interval, ``P(a beats b)``."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    mean, lo, hi = stratified_interval(a - b, strata, n_resamples, seed, level)
    return Comparison(names[0], names[1], float(mean), float(lo), float(hi), _p_better(a, b))


@dataclass(frozen=True)
class RankedEntry:
    name: str
    group: int  #: 1, 2, ... (dense)
    label: str  #: ``"1="`` in a group of two or more, else ``"1"``
    mean: float
    lo: float
    hi: float
    vs_leader: Comparison | None  #: against its group's leader (None for the leader)
    vs_next: Comparison | None  #: against the entry listed after it (None for the last)


def rank_groups(scores: Mapping[str, np.ndarray], strata: Sequence, n_resamples: int = 2000, seed: int = 0,
                level: float = LEVEL) -> list[RankedEntry]:
    """The laws of ``scores`` (name -> per-draw scores, lower is better) in rank groups (module docstring).

    Returns the entries in table order (group, then mean score, then name)."""
    names = sorted(scores)  # the input's order never matters
    if not names:
        return []
    S = np.stack([np.asarray(scores[n], float) for n in names])
    if not np.isfinite(S).all():
        raise ValueError("scores: found a non-finite score, expected finite per-run scores (a failed run "
                         "scores the cap)")
    mean, lo, hi = stratified_interval(S, strata, n_resamples, seed, level)
    order = sorted(range(len(names)), key=lambda i: (mean[i], names[i]))
    placed: list[tuple[int, int, Comparison | None]] = []  # (index, group, vs leader)
    remaining = order
    group = 0
    while remaining:
        group += 1
        lead, rest = remaining[0], remaining[1:]
        placed.append((lead, group, None))
        if rest:
            d_mean, d_lo, d_hi = stratified_interval(S[rest] - S[lead], strata, n_resamples, seed, level)
            joined = []
            for j, i in enumerate(rest):
                c = Comparison(names[i], names[lead], float(d_mean[j]), float(d_lo[j]), float(d_hi[j]),
                               _p_better(S[i], S[lead]))
                if not c.distinguishable:
                    joined.append((i, c))
            placed += [(i, group, c) for i, c in joined]
            taken = {i for i, _ in joined}
            remaining = [i for i in rest if i not in taken]
        else:
            remaining = []
    sizes = {g: sum(1 for _, gg, _ in placed if gg == g) for g in range(1, group + 1)}
    idx = [i for i, _, _ in placed]
    if len(idx) > 1:  # every adjacent pair in one call (the same resamples)
        n_mean, n_lo, n_hi = stratified_interval(S[idx[:-1]] - S[idx[1:]], strata, n_resamples, seed, level)
        n_mean, n_lo, n_hi = np.atleast_1d(n_mean), np.atleast_1d(n_lo), np.atleast_1d(n_hi)
    out = []
    for k, (i, g, c) in enumerate(placed):
        nxt = None
        if k + 1 < len(placed):
            j = placed[k + 1][0]
            nxt = Comparison(names[i], names[j], float(n_mean[k]), float(n_lo[k]), float(n_hi[k]),
                             _p_better(S[i], S[j]))
        out.append(RankedEntry(names[i], g, f"{g}=" if sizes[g] > 1 else f"{g}", float(mean[i]), float(lo[i]),
                               float(hi[i]), c, nxt))
    return out


def order_changes(rankings: Mapping[float, Sequence[RankedEntry]]) -> tuple[bool, bool, dict[str, list[str]]]:
    """Whether the order (by mean) and the groups differ between rankings of the same laws (e.g. per tube).

    Returns ``(order_same, groups_same, labels)``: ``labels`` maps each law to
    its rank label in each ranking, in the mapping's order."""
    keys = list(rankings)
    orders = [tuple(e.name for e in sorted(rankings[k], key=lambda e: (e.mean, e.name))) for k in keys]
    labels: dict[str, list[str]] = {}
    for k in keys:
        for e in rankings[k]:
            labels.setdefault(e.name, []).append(e.label)
    groups_same = all(len(set(v)) == 1 for v in labels.values())
    return len(set(orders)) <= 1, groups_same, labels
