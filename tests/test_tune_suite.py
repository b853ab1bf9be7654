"""``bench tune --suite``: declared tunable gains, tuning draws disjoint from the test draws, Optuna studies that
resume, the trials file and the gains file (issue 19 section 1; docs/tuning.md). Tiny budgets, one case, short runs."""

from __future__ import annotations

import csv
import math
from dataclasses import asdict, dataclass

import numpy as np
import pytest

from bench import registry
from bench.cli import main
from bench.control import Controller, Tunable, check_controller, check_tunable, tunable_gains
from bench.studies import tune_suite as ts

SMALL = dict(cases=["offset-line"], disturbances=["none"], duration=4.0, workers=1, progress=False)


@pytest.fixture(scope="module")
def lb():
    from bench.studies.leaderboard import load_leaderboard

    return load_leaderboard()


def _read(path):
    with open(path) as f:
        return list(csv.DictReader(f))


# ---------------------------------------------------------------------------
# the declarations
# ---------------------------------------------------------------------------
def test_every_shipped_law_declares_bounds_that_hold_its_start_on_every_suite(lb):
    """Each law's declaration passes the check and holds the gains the leaderboard ranks as its default on every
    suite (its defaults, or the suite's gains file), so trial 0 (the start) is inside the search space."""
    for law in registry.controllers.names():
        cls = registry.controllers.get(law)
        check_tunable(cls)
        tunable = tunable_gains(cls)
        if not cls.every_suite:  # `policy`: its one gain is a file, it declares nothing to search (and is not ranked)
            assert cls.tunable == {} and tunable == {}, law
            continue
        assert cls.tunable is not None and tunable, law  # every shipped law declares its own
        for spec in lb.sweeps:
            start = asdict(spec.variant(law).build(cls, spec.model).gains)
            for name, t in tunable.items():
                assert t.low <= start[name] <= t.high, (law, spec.id, name, start[name], t)


def test_nmpc_tunes_weights_that_change_its_cost_not_whole_number_options():
    cls = registry.controllers.get("nmpc")
    defaults = asdict(cls.Gains())
    tunable = tunable_gains(cls)
    assert not any(type(defaults[k]) is int for k in tunable)  # horizon, max_iter, max_failures: not searched
    assert set(tunable) <= {"q_pos", "q_heading", "q_u", "q_r", "r_tau", "r_dtau", "q_terminal", "q_umin"}
    assert len(tunable) >= 5


@dataclass(frozen=True)
class _G:
    a: float = 1.0
    n: int = 3
    off: float = 0.0


class _Law(Controller):
    name = "test-law"
    Gains = _G

    def compute(self, t, x, ref, z):  # pragma: no cover - not run
        raise NotImplementedError


def test_the_default_search_space_is_every_positive_real_gain_a_decade_each_way():
    assert tunable_gains(_Law) == {"a": Tunable(0.1, 10.0, log=True)}  # n is whole, off is 0


@pytest.mark.parametrize("tunable, message", [
    ({"b": Tunable(0.1, 1.0)}, "tunable 'b': not among the gains of 'test-law', expected one of: a, n, off"),
    ({"a": Tunable(2.0, 1.0)}, "tunable 'a': found low = 2.0 >= high = 1.0, expected low < high"),
    ({"a": Tunable(0.0, 1.0)}, "tunable 'a': found low = 0.0 on a log scale, expected low > 0 (or log=False)"),
    ({"a": (0.1, 1.0)}, "tunable 'a': found (0.1, 1.0), expected a bench.control.Tunable(low, high, log, integer)"),
])
def test_check_controller_refuses_a_bad_declaration_in_one_line(tunable, message):
    law = type("Bad", (_Law,), {"tunable": tunable})
    with pytest.raises(AssertionError) as info:
        check_tunable(law)
    assert str(info.value) == message
    with pytest.raises(AssertionError, match="^tunable '"):
        check_controller(law())
    check_tunable(type("Good", (_Law,), {"tunable": {"off": Tunable(-1.0, 1.0, log=False)}}))


# ---------------------------------------------------------------------------
# the draws
# ---------------------------------------------------------------------------
def test_tuning_draws_are_not_the_leaderboards_test_draws(lb):
    """Plant, disturbance and initial-state draws under another key, noise and varying current at other
    replicate numbers: no tuning run meets a test run's draw."""
    from bench.studies.sweep import Variant, draw

    for test in lb.sweeps:
        tune = ts.tuning_spec(test, replicates=3)
        assert tune.id != test.id and tune.id.endswith(ts.DRAWS_SUFFIX)
        jobs = ts._jobs(tune, Variant("smc", "smc"))
        cells = [c for j in jobs for c in j.cells]
        assert len(cells) == len(test.cases) * len(test.disturbances) * 3
        assert min(r for _, _, r in cells) >= ts.REPLICATE_OFFSET > test.replicates
        seen = set()
        for ci, di, rep in cells:
            d = draw(tune, tune.cases[ci].id, tune.disturbances[di].id, rep)
            seen.add((tuple(d.plant_factors.values()), d.amplitude_factors, d.initial_offset))
        for ci, case in enumerate(test.cases):
            for dist in test.disturbances:
                for rep in range(test.replicates):
                    d = draw(test, case.id, dist.id, rep)
                    assert (tuple(d.plant_factors.values()), d.amplitude_factors, d.initial_offset) not in seen
        # the same tuning cell drawn again is the same draw (seeded), and differs between tuning replicates
        a, b = (draw(tune, tune.cases[0].id, tune.disturbances[0].id, ts.REPLICATE_OFFSET + k) for k in (0, 1))
        assert a == draw(tune, tune.cases[0].id, tune.disturbances[0].id, ts.REPLICATE_OFFSET) and a != b


# ---------------------------------------------------------------------------
# the study
# ---------------------------------------------------------------------------
def test_a_tiny_tuning_writes_trials_and_gains_and_resumes_its_count(tmp_path, lb):
    from bench.scenarios.gains import gain_overrides, load_gains

    kw = dict(SMALL, leaderboard=lb, out=tmp_path / "build", gains_dir=tmp_path / "gains",
              trials_dir=tmp_path / "trials")
    res = ts.tune_suite_law("paper", "smc", 3, **kw)
    rows = _read(tmp_path / "trials/paper/smc.csv")
    assert [int(r["trial"]) for r in rows] == [0, 1, 2] and res.computed == 3
    scores = [float(r["score"]) for r in rows]
    assert [float(r["best_so_far"]) for r in rows] == list(np.minimum.accumulate(scores))
    assert rows[0]["start"] == "1" and all(r["start"] == "0" for r in rows[1:])
    tunable = tunable_gains(registry.controllers.get("smc"))
    start = asdict(registry.controllers.get("smc").Gains())
    for name, t in tunable.items():
        assert float(rows[0][name]) == start[name]  # trial 0: the start (paper: the defaults)
        assert all(t.low <= float(r[name]) <= t.high for r in rows)
    assert any(float(r["k_x"]) != start["k_x"] for r in rows[1:])  # the sampler explores
    assert res.best_score == min(scores) <= res.start_score == scores[0]
    assert all(0 <= s <= 1.0 for s in scores)  # a run's score is capped at the tube (1 m)

    law, gains = load_gains(res.gains_file)
    assert law == "smc" and res.gains_file == tmp_path / "gains/paper/smc.toml"
    gain_overrides(registry.controllers.get("smc"), gains, "x")
    best = rows[int(np.argmin(scores))]
    assert all(gains[k] == float(best[k]) for k in tunable)
    import tomllib

    info = tomllib.loads(res.gains_file.read_text())["tuning"]
    assert (info["budget"], info["complete_trials"], info["best_score"]) == (3, 3, res.best_score)
    assert info["draws"] == "leaderboard-paper" + ts.DRAWS_SUFFIX and info["seed"] == 2026

    # the same problem with a larger budget resumes: the count continues, the first trials are kept
    more = ts.tune_suite_law("paper", "smc", 5, **kw)
    rows2 = _read(tmp_path / "trials/paper/smc.csv")
    assert more.computed == 2 and [int(r["trial"]) for r in rows2] == [0, 1, 2, 3, 4]
    assert rows2[:3] == rows
    assert more.best_score <= res.best_score


def test_an_interrupted_tuning_asks_the_lost_trials_again(tmp_path, monkeypatch, lb):
    kw = dict(SMALL, leaderboard=lb, out=tmp_path / "b", gains_dir=None, trials_dir=tmp_path / "t", batch=2)
    real = ts._evaluate
    calls = []

    def interrupted(*a, **k):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(*a, **k)

    monkeypatch.setattr(ts, "_evaluate", interrupted)
    with pytest.raises(KeyboardInterrupt):
        ts.tune_suite_law("paper", "smc", 4, **kw)
    monkeypatch.setattr(ts, "_evaluate", real)
    res = ts.tune_suite_law("paper", "smc", 4, **kw)
    assert res.computed == 2
    import optuna

    study = optuna.load_study(study_name=res.study, storage=f"sqlite:///{tmp_path / 'b/paper/smc.db'}")
    by = {t.number: t for t in study.trials}
    assert [by[n].state.name for n in sorted(by)] == ["COMPLETE", "COMPLETE", "FAIL", "FAIL", "COMPLETE", "COMPLETE"]
    assert [by[4].params, by[5].params] == [by[2].params, by[3].params]  # the lost trials, asked again
    assert [int(r["trial"]) for r in _read(tmp_path / "t/paper/smc.csv")] == [0, 1, 4, 5]


def test_trials_run_on_worker_processes_give_the_in_process_scores(tmp_path, lb):
    """The executor changes where the runs go, not the result: the same seed and batch, the same trials."""
    kw = dict(SMALL, leaderboard=lb, gains_dir=None, trials_dir=None, batch=3)
    one = ts.tune_suite_law("paper", "smc", 3, **dict(kw, out=tmp_path / "a"))
    two = ts.tune_suite_law("paper", "smc", 3, **dict(kw, out=tmp_path / "b", workers=2))
    assert [r["score"] for r in one.trials] == [r["score"] for r in two.trials]
    assert [r["k_x"] for r in one.trials] == [r["k_x"] for r in two.trials]


def test_trials_on_a_dask_cluster_give_the_in_process_scores(tmp_path, lb):
    """The same trials through the Dask executor (a scheduler on the loopback, two worker threads)."""
    distributed = pytest.importorskip("distributed")
    import dask

    kw = dict(SMALL, leaderboard=lb, gains_dir=None, trials_dir=None, batch=2)
    one = ts.tune_suite_law("paper", "smc", 2, **dict(kw, out=tmp_path / "a"))
    with dask.config.set({"temporary-directory": str(tmp_path)}), \
            distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False, protocol="tcp://",
                                     host="127.0.0.1", dashboard_address=None) as cluster:
        two = ts.tune_suite_law("paper", "smc", 2, **dict(kw, out=tmp_path / "b", executor="dask",
                                                          scheduler=cluster.scheduler_address))
    assert [r["score"] for r in one.trials] == [r["score"] for r in two.trials]


def test_a_refused_trial_scores_the_tube_and_is_marked(tmp_path, monkeypatch, lb):
    """Gains the law's own checks refuse are not run: the trial scores the tube (lower is better) and says so."""
    law = type("Fussy", (registry.controllers.get("smc"),), {"name": "smc"})
    orig = law.Gains

    @dataclass(frozen=True)
    class Picky(orig):
        def __post_init__(self):
            super().__post_init__()
            if self.k_x != orig.k_x:
                raise ValueError("gain 'k_x': refused")

    law.Gains = Picky
    monkeypatch.setattr(registry.controllers, "get", lambda name, _g=registry.controllers.get: law
                        if name == "smc" else _g(name))
    res = ts.tune_suite_law("paper", "smc", 2, leaderboard=lb, **dict(SMALL, out=tmp_path, gains_dir=None,
                                                                      trials_dir=None))
    assert [r["refused"] for r in res.trials] == [0, 1] and res.trials[1]["score"] == 1.0


# ---------------------------------------------------------------------------
# the command
# ---------------------------------------------------------------------------
def test_bench_tune_suite_mode_writes_its_files_and_refuses_bad_input_in_one_line(tmp_path, capsys):
    out = ["--out", str(tmp_path / "b"), "--gains-dir", str(tmp_path / "g"), "--trials-dir", str(tmp_path / "t")]
    small = ["--case", "offset-line", "--disturbance", "none", "--duration", "4", "--workers", "1", "-q"]
    assert main(["tune", "--suite", "paper", "--controller", "smc-corrected", "--budget", "2", *small, *out]) == 0
    printed = capsys.readouterr().out
    assert "tuned smc-corrected on paper: 2 trials" in printed
    assert (tmp_path / "g/paper/smc-corrected.toml").is_file() and (tmp_path / "t/paper/smc-corrected.csv").is_file()
    for argv, expected in (
            (["--suite", "paper", "--budget", "0"], "option '--budget': found 0, expected a positive integer"),
            (["--suite", "nope", "--budget", "2"], "option '--suite': found 'nope', expected one of the "
                                                   "leaderboard's suites: paper, realistic, remus"),
            (["--suite", "paper", "--budget", "2", "--case", "circle-x"], "option '--case': found 'circle-x'"),
            (["--budget", "2"], "option '--suite': missing")):
        assert main(["tune", *argv, "--controller", "smc", "-q", "--out", str(tmp_path / "x"),
                     "--gains-dir", str(tmp_path / "x"), "--trials-dir", str(tmp_path / "x")]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and expected in err, err
    assert not (tmp_path / "x").exists()


def test_the_score_is_the_leaderboards_per_run_score():
    """The objective's per-run score caps at the tube and gives a failed run the tube (both versions)."""
    rows = [{"status": "ok", "ss_rms_error": 0.2, "ss_max_error": 0.3, "path_ct_rms_error": 0.2,
             "acquisition_time": 1.0},
            {"status": "ok", "ss_rms_error": 3.0, "ss_max_error": 5.0, "path_ct_rms_error": 3.0,
             "acquisition_time": 1.0},
            {"status": "diverged", "ss_rms_error": math.nan, "ss_max_error": math.nan,
             "path_ct_rms_error": math.nan, "acquisition_time": math.nan}]
    assert ts.run_scores(rows, 1.0) == [0.2, 1.0, 1.0]


def test_the_case_mode_searches_the_declared_gains_and_can_use_the_suite_modes_sampler(tmp_path, capsys):
    import tomllib

    out = tmp_path / "smc.toml"
    assert main(["tune", "--controller", "smc", "--case", "offset-line", "--disturbance", "none", "--held-out",
                 "pulse", "--duration", "3", "--max-evals", "4", "--method", "tpe", "--out", str(out), "-q"]) == 0
    capsys.readouterr()
    info = tomllib.loads(out.read_text())["tune"]
    assert info["tuned"] == list(tunable_gains(registry.controllers.get("smc")))
    assert info["method"] == "tpe" and info["evaluations"] == 4
    assert info["cost_after"] <= info["cost_before"]  # trial 0 is the start: the best is never worse
