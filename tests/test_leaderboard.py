"""The leaderboard (issue 13 section 4, issue 19): scores, rank groups, tuned and third-party entries, the page."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from bench.cli import main
from bench.errors import ScenarioError
from bench.studies.leaderboard import load_leaderboard
from bench.studies.sweep import resolve_variants


def _runs(law, ss, ok=None, cases=("line",)):
    rows = []
    n = len(ss)
    for case in cases:
        for k in range(n):
            good = True if ok is None else ok[k]
            rows.append({"controller": law, "case": case, "disturbance": "none" if k % 2 == 0 else "constant",
                         "replicate": k // 2, "status": "ok" if good else "singular", "t_end": 30.0 if good else 3.0,
                         "ss_rms_error": ss[k] if good else math.nan, "ss_max_error": 1.5 * ss[k] if good else math.nan,
                         "effort_u": 300.0, "effort_r": 30.0, "smooth_u": 1.0, "smooth_r": 2.0,
                         "compute_time_median": math.nan})
    return rows


def test_scores_groups_and_tables_of_a_suite():
    """a: every run succeeds; b: one run out of the tube and one failed (both score the cap, 1 m); c = a
    exactly (one group with a, never ranked by file order)."""
    from bench.studies.leaderboard_tables import run_scores, suite_tables

    a = _runs("a", [0.01, 0.02, 0.03, 0.04] * 3)
    b = _runs("b", [0.001, 0.001, 0.9, 0.001] * 3, ok=[True, True, True, False] * 3)
    c = _runs("c", [0.01, 0.02, 0.03, 0.04] * 3)
    runs = pd.DataFrame(b + c + a)
    sb = run_scores(pd.DataFrame(b), 1.0)
    assert list(sb[:4]) == [0.001, 0.001, 1.0, 1.0]  # 0.9 m RMS with 1.35 m max leaves the tube; singular
    t = suite_tables(runs, tube=1.0, bootstrap=500, seed=0, ideal=True)
    p = t.pooled.set_index("controller")
    assert p.loc["a", "score"] == pytest.approx(0.025) and p.loc["b", "score"] == pytest.approx(0.5005)
    assert p.loc["a", "rank"] == p.loc["c", "rank"] == "1=" and p.loc["b", "rank"] == "2"
    assert list(t.pooled["controller"]) == ["a", "c", "b"]  # a tie listed by name
    assert p.loc["a", "success"] == 1.0 and p.loc["b", "success"] == 0.5
    assert p.loc["a", "rms_tau_u"] == pytest.approx(math.sqrt(10.0)) and t.effort == "applied"
    assert p.loc["a", "diff_next"] == 0.0 and p.loc["a", "p_next"] == 0.5  # a against c: the same draws
    assert set(t.by_disturbance) == {"none", "constant"} and set(t.by_case) == {"line"}
    assert t.tube_line.startswith("With the tube at 0.5, 1, 2 m")
    # file order never matters
    t2 = suite_tables(pd.DataFrame(a + c + b), tube=1.0, bootstrap=500, seed=0, ideal=True)
    pd.testing.assert_frame_equal(t.pooled.drop(columns="information"), t2.pooled.drop(columns="information"))


def test_runs_beyond_a_limit_are_counted_and_effort_says_commanded():
    from bench.studies.leaderboard_tables import suite_tables

    rows = _runs("a", [0.01] * 8)
    for k, r in enumerate(rows):
        r["cmd_beyond_limit_u"], r["cmd_beyond_limit_r"] = (0.9 if k < 3 else 0.1), 0.0
    t = suite_tables(pd.DataFrame(rows + _runs("b", [0.02] * 8)), bootstrap=200, ideal=False)
    p = t.pooled.set_index("controller")
    assert t.effort == "commanded" and p.loc["a", "beyond"] == 3 and p.loc["b", "beyond"] == 0


def test_effort_is_the_applied_rms_where_the_runs_carry_it():
    """Runs with the whole-mission metrics' applied RMS (N, N m) report it as is, "applied", even with limited
    actuators; the commanded integrals (300 N^2 s over 30 s: sqrt(10) N) are not used then."""
    from bench.studies.leaderboard_tables import suite_tables

    rows = _runs("a", [0.01] * 8)
    for r in rows:
        r["rms_tau_u_applied"], r["rms_tau_r_applied"] = 2.5, 0.25
    t = suite_tables(pd.DataFrame(rows), bootstrap=200, ideal=False)
    p = t.pooled.set_index("controller")
    assert t.effort == "applied"
    assert p.loc["a", "rms_tau_u"] == pytest.approx(2.5) and p.loc["a", "rms_tau_r"] == pytest.approx(0.25)


def test_the_tube_line_sees_an_order_that_changes():
    """a: 0.32 m on every draw; b: 0.1 m on half, 0.7 m on the other half. At 1 and 2 m b scores 0.4 m (a
    first); at 0.5 m b's bad runs leave the tube and score 0.5 m: b 0.3 m, first."""
    from bench.studies.leaderboard_tables import suite_tables

    a = _runs("a", [0.32] * 8)
    b = _runs("b", [0.1, 0.7] * 4)
    for r in a + b:
        r["ss_max_error"] = r["ss_rms_error"]
    t = suite_tables(pd.DataFrame(a + b), bootstrap=300)
    assert "the order by mean score changes (place at 0.5, 1, 2 m: `a` 2 / 1 / 1, `b` 1 / 2 / 2)" in t.tube_line
    same = suite_tables(pd.DataFrame(a + _runs("c", [0.1] * 8)), bootstrap=300)
    assert same.tube_line.endswith("the order by mean score is the same; the rank groups are the same.")


def test_variants_need_their_gains_file(tmp_path):
    gains = tmp_path / "g.toml"
    gains.write_text('controller = "smc"\n[gains]\nk_x = 1.0\n')
    (v_smc, v_tuned) = resolve_variants(("smc", "smc@tuned"), {"smc@tuned": str(gains)}, "file.toml")
    assert (v_smc.name, v_smc.base, v_smc.overrides) == ("smc", "smc", ())
    assert (v_tuned.name, v_tuned.base, v_tuned.overrides) == ("smc@tuned", "smc", (("k_x", 1.0),))
    ctrl = v_tuned.build()
    assert ctrl.name == "smc@tuned" and ctrl.gains.k_x == 1.0 and type(ctrl).name == "smc"
    with pytest.raises(ScenarioError, match=r"file.toml: field 'variants': missing 'smc@x', expected a gains file"):
        resolve_variants(("smc@x",), {}, "file.toml")
    with pytest.raises(ScenarioError, match=r"field 'variants.los@tuned': gains file .*names controller 'smc', "
                                            r"expected 'los'"):
        resolve_variants(("los@tuned",), {"los@tuned": str(gains)}, "file.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text('controller = "smc"\n[gains]\nk_q = 1.0\n')
    with pytest.raises(ScenarioError, match=r"unknown gain 'k_q' for controller 'smc'"):
        resolve_variants(("smc@bad",), {"smc@bad": str(bad)}, "file.toml")


LB = """
id = "lbtest"
suites = ["paper"]
controllers = ["smc", "smc@tuned", "backstepping"]
cases = ["offset-line"]
disturbances = ["none", "constant"]
replicates = 2
seed = 3
chunk_size = 4
bootstrap = 200
[variants]
"smc@tuned" = "reports/tune/smc-offset-line.toml"
[simulation]
duration = 12.0
[initial_state]
sigma = [0.2, 0.2, 0.1, 0.0, 0.0, 0.0]
[metrics]
ss_window = 4.0
"""


def test_bench_leaderboard_writes_the_page_with_groups_tuned_entries_and_a_third_party_entry(tmp_path, capsys):
    from bench.studies.sweep import variant_class

    path = tmp_path / "lbtest.toml"
    path.write_text(LB)
    gains = tmp_path / "gains" / "paper"
    gains.mkdir(parents=True)
    (gains / "backstepping.toml").write_text('controller = "backstepping"\n[gains]\n[tuning]\nbudget = 3\n'
                                             'best_score = 0.01\ntrials_file = "trials.csv"\n')
    reports = tmp_path / "reports"
    (reports / "tune" / "paper").mkdir(parents=True)
    (reports / "tune" / "paper" / "backstepping.csv").write_text("trial,score,best_so_far\n0,0.3,0.3\n1,0.2,0.2\n"
                                                                 "2,0.25,0.2\n")
    out = tmp_path / "out"
    args = ["leaderboard", str(path), "--out", str(out), "--reports-dir", str(reports), "--gains-dir",
            str(tmp_path / "gains")]
    assert main(args) == 0
    err = capsys.readouterr().err
    assert "leaderboard: suite paper (1 of 1): 4 entries x 4 runs = 16 runs" in err  # a line per stage, no tty
    page = (reports / "leaderboard.md").read_text()
    assert page.index("## Protocol") < page.index("## Suite `paper`")
    assert "### All cases and disturbances (strata: case x disturbance)" in page and "### Disturbance `none`" in page
    assert str(tmp_path) not in page and "Regenerated by `bench leaderboard lbtest.toml`" in page  # no absolute path
    assert "| `smc@tuned` | `smc` | `reports/tune/smc-offset-line.toml` |" in page
    assert "| `backstepping@tuned` | `backstepping` | `backstepping.toml` (budget 3) |" in page
    row = next(line for line in page.splitlines() if line.startswith("| ") and "`backstepping@tuned`" in line
               and "model=" in line)
    assert row.rstrip(" |").split(" | ")[-3:][0] == "3"  # the budget column
    assert (reports / "leaderboard" / "lbtest-paper-pareto.png").is_file()
    assert (reports / "leaderboard" / "lbtest-paper-tuning.png").is_file()
    runs = pd.read_parquet(out / "lbtest-paper" / "runs.parquet")
    assert len(runs) == 4 * 2 * 2
    # common random numbers: the variant and the default met the same initial states
    a = runs[runs.controller == "smc"].sort_values(["disturbance", "replicate"])
    b = runs[runs.controller == "smc@tuned"].sort_values(["disturbance", "replicate"])
    np.testing.assert_array_equal(a["dx0_x"].to_numpy(), b["dx0_x"].to_numpy())
    assert not np.array_equal(a["ss_rms_error"].to_numpy(), b["ss_rms_error"].to_numpy())  # other gains
    # a third-party law joins: only its runs are computed, the page ranks it beside the others, its manifest
    from bench import registry

    registry.controllers.register("their-law", variant_class(registry.controllers.get("smc"), "their-law"))
    try:
        assert main(args + ["--controller", "their-law", "--workers", "1"]) == 0
    finally:
        registry.controllers.unregister("their-law")
    err = capsys.readouterr().err
    assert "suite paper: 4 runs computed, 16 kept" in err
    page = (reports / "leaderboard.md").read_text()
    assert "`their-law`" in page and "--controller their-law" in page
    manifest = json.loads((out / "entries" / "their-law.json").read_text())
    assert manifest["suites"]["lbtest-paper"]["runs"] == {"their-law": 4}
    merged = pd.read_parquet(out / "lbtest-paper" / "runs.parquet")
    theirs = merged[merged.controller == "their-law"].sort_values(["disturbance", "replicate"])
    np.testing.assert_array_equal(theirs["ss_rms_error"].to_numpy(), a["ss_rms_error"].to_numpy())  # smc's twin


def test_leaderboard_file_errors_are_one_line(tmp_path):
    path = tmp_path / "x.toml"
    path.write_text(LB.replace('suites = ["paper"]', 'suites = ["nope"]'))
    with pytest.raises(ScenarioError, match=r"x.toml: field 'suites': found 'nope', expected a suite"):
        load_leaderboard(path)
    path.write_text(LB.replace("bootstrap = 200", "bootstrap = 5"))
    with pytest.raises(ScenarioError, match=r"field 'bootstrap': found 5, expected an integer >= 100"):
        load_leaderboard(path)


def test_bench_run_takes_a_variant_beside_its_plain_law(tmp_path, capsys):
    """`bench run --controller smc --controller smc@tuned --gains FILE`: one table, the file's gains on the variant."""
    out = tmp_path / "runs"
    assert main(["run", "--controller", "smc", "--controller", "smc@tuned", "--gains",
                 "reports/tune/smc-offset-line.toml", "--case", "offset-line", "--disturbance", "none",
                 "--out", str(out), "--no-recordings", "-q", "--duration", "10"]) == 0
    m = pd.read_csv(out / "metrics.csv").set_index("controller")
    assert set(m.index) == {"smc", "smc@tuned"}
    assert m.loc["smc", "iae"] != m.loc["smc@tuned", "iae"]
    from bench.logs.traces import read_trace

    _, meta = read_trace(out / "smc@tuned" / "offset-line" / "none" / "trace.parquet")
    assert meta["config"]["controller"]["gains"]["k_x"] == pytest.approx(1.0880879364935174)
    _, meta = read_trace(out / "smc" / "offset-line" / "none" / "trace.parquet")
    assert meta["config"]["controller"]["gains"]["k_x"] == 0.5  # the plain law keeps its defaults
    capsys.readouterr()
    assert main(["run", "--controller", "smc@tuned", "--case", "line", "--out", str(tmp_path / "x"), "-q"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == ("bench: error: option '--gains': missing, expected a gains file for the variant 'smc@tuned' "
                   "(law@label runs the law with its gains)")
    assert not (tmp_path / "x").exists()


def test_the_shipped_leaderboard_page_names_the_plain_command():
    from bench.studies.leaderboard import _command, load_leaderboard

    assert _command(load_leaderboard("leaderboard")) == "bench leaderboard"
    assert _command(load_leaderboard(Path(__file__).resolve().parents[1] / "datasets" / "leaderboards"
                                     / "leaderboard.toml")) == "bench leaderboard"


def test_variants_and_tuned_entries_keep_their_own_files_on_a_suite_with_gains(tmp_path):
    """On remus, smc runs the suite's smc-remus.toml; smc@tuned its tuned file (gains dir/remus/smc.toml), a
    variant its own; without the file (or with tuned = false) there is no tuned entry."""
    path = tmp_path / "lb.toml"
    path.write_text('suites = ["remus"]\ncontrollers = ["smc", "lqr", "smc@mine"]\nreplicates = 1\n[variants]\n'
                    '"smc@mine" = "datasets/gains/smc-tuned-offset-line.toml"\n')
    (tmp_path / "g" / "remus").mkdir(parents=True)
    (tmp_path / "g" / "remus" / "smc.toml").write_text('controller = "smc"\n[gains]\nk_x = 0.7\n'
                                                      '[tuning]\nbudget = 30\n')
    spec = load_leaderboard(path, gains_dir=tmp_path / "g").sweeps[0]
    assert spec.controllers == ("smc", "lqr", "smc@mine", "smc@tuned")  # lqr has no tuned file
    assert Path(spec.variant("smc").gains_file).name == "smc-remus.toml"
    assert Path(spec.variant("smc@mine").gains_file).name == "smc-tuned-offset-line.toml"
    assert Path(spec.variant("smc@tuned").gains_file).parts[-2:] == ("remus", "smc.toml")
    assert dict(spec.variant("smc@tuned").overrides)["k_x"] == 0.7
    assert "smc@tuned" not in load_leaderboard(path, gains_dir=tmp_path / "g", tuned=False).sweeps[0].controllers
    assert "smc@tuned" not in load_leaderboard(path, gains_dir=tmp_path / "none").sweeps[0].controllers
    with pytest.raises(ScenarioError, match=r"option '--controller': found 'nope', expected a registered"):
        from bench.studies.leaderboard import Entry

        load_leaderboard(path, entries=[Entry("nope")])


def test_bench_leaderboard_tune_calls_the_suite_tuning_per_law_then_ranks_the_tuned_entries(tmp_path, monkeypatch,
                                                                                            capsys):
    """--tune N: one tune_suite_law call per law and suite without a tuned file of >= N trials (a stand-in
    writing a gains file here), then law@tuned ranked beside law; a rerun keeps the files. The policy (a
    --controller entry with nothing to tune) is not tuned and ranked at its gains file."""
    import bench.studies.tune_suite as ts

    calls = []

    def fake(suite, law, budget, *, leaderboard, gains_out, **kw):
        calls.append((suite, law, budget))
        gains_out.parent.mkdir(parents=True, exist_ok=True)
        gains_out.write_text(f'controller = "{law}"\n[gains]\n[tuning]\nbudget = {budget}\nbest_score = 0.5\n')

    monkeypatch.setattr(ts, "tune_suite_law", fake)
    path = tmp_path / "lb.toml"
    path.write_text(LB.replace('"smc", "smc@tuned", "backstepping"', '"smc", "backstepping"').replace(
        '[variants]\n"smc@tuned" = "reports/tune/smc-offset-line.toml"\n', ""))
    args = ["leaderboard", str(path), "--out", str(tmp_path / "out"), "--reports-dir", str(tmp_path / "r"),
            "--gains-dir", str(tmp_path / "g"), "--tune", "4", "-q"]
    assert main(args) == 0
    assert calls == [("paper", "smc", 4), ("paper", "backstepping", 4)]
    page = (tmp_path / "r" / "leaderboard.md").read_text()
    assert "`smc@tuned`" in page and "`backstepping@tuned`" in page and "same budget (4 trials)" in page
    calls.clear()
    assert main(args) == 0 and calls == []  # budgets already met
    # --tune with a --controller entry tunes that entry alone: the policy has nothing to tune, ranked as given
    assert main(args[:-3] + ["--controller", "policy", "--gains", "examples/policy/transit.toml", "--tune", "4"]) == 0
    assert calls == [] and "tune paper policy: nothing to tune" in capsys.readouterr().err
    page = (tmp_path / "r" / "leaderboard.md").read_text()
    assert "| `policy` |" in page and "policy@tuned" not in page and "`backstepping@tuned`" in page
    capsys.readouterr()
    assert main(args[:-3] + ["--tune", "0"]) == 2
    assert "option '--tune': found 0, expected a positive integer" in capsys.readouterr().err
