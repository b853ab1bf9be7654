"""bench.analysis.ranking: stratified bootstrap, paired comparisons, rank groups (issue 19 section 2)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import bootstrap

from bench.analysis.ranking import order_changes, paired_comparison, rank_groups, stratified_interval


def _design(n_strata=4, reps=10):
    return [(f"case{k // 2}", f"d{k % 2}") for k in range(n_strata) for _ in range(reps)]


def test_stratified_interval_is_narrower_than_the_pooled_one_on_a_mixture():
    """Two strata with means 0 and 1 (sd 0.01): the stratified interval measures the replicate noise
    (half-width ~1.96 * sqrt(sum w_k^2 sd^2 / n_k)), the pooled resampling the mix of the two means."""
    rng = np.random.default_rng(0)
    n = 40
    strata = ["still"] * n + ["current"] * n
    values = np.concatenate([rng.normal(0.0, 0.01, n), rng.normal(1.0, 0.01, n)])
    mean, lo, hi = stratified_interval(values, strata, n_resamples=4000, seed=1)
    assert mean == pytest.approx(values.mean())
    analytic = 2 * 1.96 * math.sqrt(2 * 0.25 * 0.01 ** 2 / n)
    assert 0.7 * analytic < hi - lo < 1.3 * analytic
    pooled = bootstrap((values,), np.mean, n_resamples=4000, method="percentile", rng=np.random.default_rng(1))
    width = pooled.confidence_interval.high - pooled.confidence_interval.low
    assert width > 20 * (hi - lo)  # the mix: sd 0.5 over 80 runs, ~0.22 m wide


def test_equal_laws_share_one_group_and_a_clear_gap_makes_two():
    rng = np.random.default_rng(2)
    strata = _design()
    base = rng.uniform(0.05, 0.5, len(strata))
    noise = rng.normal(0.0, 0.01, len(strata))
    noise -= noise.mean()  # b equals a on average over the draws
    scores = {"a": base, "b": base + noise, "c": base + 0.1 + rng.normal(0.0, 0.01, len(strata))}
    ranked = rank_groups(scores, strata, n_resamples=1000, seed=0)
    labels = {e.name: e.label for e in ranked}
    assert labels["a"] == labels["b"] == "1=" and labels["c"] == "2"
    assert [e.group for e in ranked] == [1, 1, 2]
    c = next(e for e in ranked if e.name == "c")
    assert c.vs_leader is None  # it leads its own group
    # the comparison listed between the second of group 1 and c: c is worse on about every draw
    second = ranked[1]
    assert second.vs_next is not None and second.vs_next.b == "c"
    assert second.vs_next.hi < 0 and second.vs_next.p_better > 0.95


def test_exact_ties_are_one_group_and_file_order_never_ranks():
    rng = np.random.default_rng(3)
    strata = _design()
    x = rng.uniform(0.0, 1.0, len(strata))
    scores = {"lqr": x, "lqr-plant": x.copy(), "worse": x + 0.5}
    for names in (["lqr", "lqr-plant", "worse"], ["worse", "lqr-plant", "lqr"]):
        ranked = rank_groups({n: scores[n] for n in names}, strata, n_resamples=500, seed=4)
        assert [(e.name, e.label) for e in ranked] == [("lqr", "1="), ("lqr-plant", "1="), ("worse", "2")]
        tie = ranked[0].vs_next
        assert (tie.mean_diff, tie.lo, tie.hi, tie.p_better) == (0.0, 0.0, 0.0, 0.5)


def test_ranking_is_invariant_to_the_order_of_the_laws():
    rng = np.random.default_rng(5)
    strata = _design(6, 5)
    scores = {f"law{k}": rng.uniform(0, 1, len(strata)) * (1 + 0.05 * k) for k in range(6)}
    first = rank_groups(scores, strata, n_resamples=500, seed=7)
    for perm in ([5, 4, 3, 2, 1, 0], [2, 0, 5, 1, 4, 3]):
        other = rank_groups({f"law{k}": scores[f"law{k}"] for k in perm}, strata, n_resamples=500, seed=7)
        assert other == first


def test_paired_comparison_on_a_constant_shift():
    rng = np.random.default_rng(6)
    strata = _design()
    b = rng.uniform(0, 1, len(strata))
    c = paired_comparison(b - 0.2, b, strata, n_resamples=300, names=("x", "y"))
    assert c.mean_diff == pytest.approx(-0.2) and c.lo == pytest.approx(-0.2) and c.hi == pytest.approx(-0.2)
    assert c.p_better == 1.0 and c.distinguishable and (c.a, c.b) == ("x", "y")


def test_pairing_removes_the_draws_spread():
    """a and b share a large per-draw spread and differ by a small constant plus noise: the paired interval
    sees only the noise (it excludes zero) while the two laws' own intervals overlap."""
    rng = np.random.default_rng(8)
    strata = _design()
    common = rng.uniform(0.0, 1.0, len(strata))
    a, b = common, common + 0.02 + rng.normal(0, 0.005, len(strata))
    (ma, la, ha), (mb, lb, hb) = (stratified_interval(v, strata, 1000, 0) for v in (a, b))
    assert lb < ha  # unpaired intervals overlap
    c = paired_comparison(a, b, strata, 1000, 0)
    assert c.hi < 0 and c.mean_diff == pytest.approx(-0.02, abs=0.003)


def test_single_run_strata_and_gaps():
    strata = ["s1", "s2", "s2", "s2"]
    mean, lo, hi = stratified_interval([5.0, 1.0, 2.0, 3.0], strata, 500, 0)
    assert mean == pytest.approx(2.75)
    # s1 is a constant 5/4; s2's three runs are resampled: the interval lies within (5 + 3*1)/4 .. (5 + 3*3)/4
    assert 2.0 <= lo < mean < hi <= 3.5
    m, l_, h = stratified_interval([1.0, 2.0], ["a", "b"], 200, 0)
    assert m == 1.5 and math.isnan(l_) and math.isnan(h)
    rows = stratified_interval(np.array([[1.0, np.nan, 2.0, 4.0], [np.nan] * 4]), strata, 300, 0)
    # row 0: s1's one run (1) and s2's two finite runs (2, 4): mean 7/3, bounds (1 + 2*2)/3 .. (1 + 2*4)/3
    assert rows[0][0] == pytest.approx(7 / 3) and 5 / 3 - 1e-12 <= rows[1][0] < rows[0][0] < rows[2][0] <= 3.0 + 1e-12
    assert np.isnan([rows[0][1], rows[1][1], rows[2][1]]).all()  # row 1: nothing finite
    with pytest.raises(ValueError, match="scores: found a non-finite score"):
        rank_groups({"a": np.array([np.nan, 1.0])}, ["x", "x"])


def test_order_changes_reports_a_changed_order():
    strata = ["x"] * 10
    rng = np.random.default_rng(9)
    a = rng.uniform(0, 0.1, 10)
    r1 = rank_groups({"a": a, "b": a + 1.0}, strata, 300, 0)
    r2 = rank_groups({"a": a + 2.0, "b": a + 1.0}, strata, 300, 0)
    assert order_changes({0.5: r1, 1.0: r1})[:2] == (True, True)
    same_order, same_groups, labels = order_changes({0.5: r1, 1.0: r2})
    assert not same_order and not same_groups and labels == {"a": ["1", "2"], "b": ["2", "1"]}
