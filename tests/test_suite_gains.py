"""A suite names a gains file per law (``gains = { law = "file" }``): the planner, ``bench run`` and the
leaderboard run that law with the file's gains; bad entries are one line, exit 2, nothing written."""

from __future__ import annotations

from pathlib import Path

import pytest

from bench.cli import main
from bench.errors import InputError
from bench.scenarios.gains import load_gains
from bench.scenarios.suites import gains_file_path, load_suite, resolve_suite
from bench.scenarios.tables import data_dir
from bench.studies.leaderboard import load_leaderboard
from bench.studies.matrix import plan_runs
from bench.plants.remus import PARAMETER_SETS

LOS_REMUS = data_dir() / "gains" / "los-remus.toml"


def _suite(tmp_path: Path, gains: str, name: str = "s") -> Path:
    """The remus suite's file with its gains entry replaced by ``gains`` (a TOML value, or '' for none)."""
    text = (data_dir() / "suites" / "remus.toml").read_text()
    line = next(ln for ln in text.splitlines() if ln.startswith("gains = "))
    text = text.replace(line, f"gains = {gains}" if gains else "")
    text = text.replace('out = "datasets/runs-remus"', f'out = "{(tmp_path / "runs").as_posix()}"')
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    return path


def test_the_remus_suite_runs_every_law_with_its_remus_gains_file_and_the_others_with_their_defaults():
    suite = resolve_suite("remus")
    # every REMUS-scale gains file shipped (datasets/gains/<law>-remus.toml) is named for its law (issue 17: every
    # law at the strength its field gives it); lqr-remus.toml is the one shipped but not named (docs/remus.md)
    shipped = {p.name.removesuffix("-remus.toml"): f"datasets/gains/{p.name}"
               for p in sorted((data_dir() / "gains").glob("*-remus.toml"))}
    for law, path in shipped.items():
        assert load_gains(data_dir() / "gains" / Path(path).name)[0] == law  # each file names its own law
    assert dict(suite.gains) == {law: path for law, path in shipped.items() if law != "lqr"}
    assert suite.gains_files()["los"].resolve() == LOS_REMUS.resolve()
    plan = plan_runs(suite="remus", controllers=["los", "lqr"], cases="transit", disturbances="none")
    _, expected = load_gains(LOS_REMUS)
    assert plan.gains == {"los": expected}
    los, lqr = (plan.build(c) for c in plan.controllers)
    assert los.gains.Delta == 10.0 and los.gains.gamma_h == 0.004  # the file's, not the paper-scale 1 m, 0.5
    assert lqr.gains == type(lqr)().gains  # no file named: the defaults
    # the paper suite names LOS's paper-scale file (its defaults' values); every other law keeps its defaults
    assert dict(resolve_suite("paper").gains) == {"los": "datasets/gains/los-paper.toml"}
    _, paper_los = load_gains(data_dir() / "gains" / "los-paper.toml")
    assert plan_runs(all=True, controllers=["los", "smc"], cases="line").gains == {"los": paper_los}


def test_gains_given_to_the_run_replace_the_suites_for_that_law(tmp_path):
    own = tmp_path / "los.toml"
    own.write_text('controller = "los"\n[gains]\nDelta = 7.0\n')
    plan = plan_runs(suite="remus", controllers="los", cases="transit", disturbances="none", gains=own)
    assert plan.gains == {"los": {"Delta": 7.0}} and plan.build(plan.controllers[0]).gains.gamma_h == 0.5  # default


def test_an_entry_is_a_gains_id_or_a_path():
    assert gains_file_path("los-remus") == data_dir() / "gains" / "los-remus.toml"
    assert gains_file_path("datasets/gains/los-remus.toml").resolve() == LOS_REMUS.resolve()
    assert gains_file_path("elsewhere/x.toml") == Path("elsewhere/x.toml")


@pytest.mark.parametrize("value, message", [
    ('"los-remus.toml"', r"field 'gains': found 'los-remus.toml', expected a table of law name = gains file"),
    ('{ los = 3 }', r"field 'gains': found \{'los': 3\}, expected a table of law name = gains file"),
    ('{ nolaw = "los-remus" }', r"field 'gains.nolaw': found 'nolaw', expected a registered controller"),
    ('{ los = "no-such-file" }', r"field 'gains.los': gains file .*no-such-file.toml: file not found"),
    ('{ smc = "los-remus" }', r"field 'gains.smc': gains file .*los-remus.toml: names controller 'los', "
                              r"expected 'smc'"),
    ('{ los = "BAD" }', r"field 'gains.los': gains file .*BAD.toml: unknown gain 'k_q' for controller 'los'"),
])
def test_a_bad_gains_entry_is_one_line_exit_2_and_nothing_is_written(tmp_path, capsys, value, message):
    if "BAD" in value:
        bad = tmp_path / "BAD.toml"
        bad.write_text('controller = "los"\n[gains]\nk_q = 1.0\n')
        value = value.replace('"BAD"', f'"{bad.as_posix()}"')
    path = _suite(tmp_path, value)
    with pytest.raises(InputError, match=message):
        plan_runs(suite=str(path), controllers="smc", cases="transit", disturbances="none")  # checked even if unused
    capsys.readouterr()
    code = main(["run", "--suite", str(path), "--controller", "smc", "--case", "transit", "--disturbance", "none",
                 "--no-recordings", "--no-report", "-q"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and err.startswith("bench: error: ") and len(err.splitlines()) == 1, err
    assert str(path) in err
    assert not (tmp_path / "runs").exists()


def test_a_suite_without_gains_loads_as_before(tmp_path):
    assert load_suite(_suite(tmp_path, "")).gains == ()


def test_the_leaderboard_runs_each_suite_on_its_own_plant_cases_gains_and_model():
    lb = load_leaderboard("leaderboard")
    assert lb.suites == ("paper", "realistic", "remus", "ocean")  # ocean's sweep: tests/test_ocean_suite.py
    by = dict(zip(lb.suites, lb.sweeps))
    remus, paper = by["remus"], by["paper"]
    assert remus.plant_id == "remus-prestero" and remus.params.name == "sea-tuned"
    assert remus.model == PARAMETER_SETS["prestero-identified"]  # the suite's identified design model (issue 17)
    assert [c.id for c in remus.cases] == list(resolve_suite("remus").cases)
    assert [d.id for d in remus.disturbances] == list(resolve_suite("remus").disturbances)
    assert {c.id for c in paper.cases} == {"line", "offset-line", "circle"}
    los = remus.variant("los")
    _, expected = load_gains(LOS_REMUS)
    assert dict(los.overrides) == expected and los.build().gains.Delta == 10.0
    _, paper_los = load_gains(data_dir() / "gains" / "los-paper.toml")
    assert dict(paper.variant("los").overrides) == paper_los  # the paper suite: LOS's paper-scale file
    assert paper.variant("los").build().gains == type(paper.variant("los").build())().gains  # = the defaults
    # a tuned entry keeps its own file (datasets/gains/<suite>/<law>.toml), never the suite's
    if "smc@tuned" in remus.controllers:
        assert Path(remus.variant("smc@tuned").gains_file).parts[-2:] == ("remus", "smc.toml")
    # the plant dispersion is each plant's own: Prestero's quadratic drag, added mass and lift terms
    assert paper.plant.coefficients == ("X_u", "Y_v", "N_r", "X_udot", "Y_vdot", "N_rdot")
    assert remus.plant.coefficients == ("X_uu", "Y_vv", "N_rr", "X_udot", "Y_vdot", "N_rdot", "Y_uv", "N_uv",
                                        "Y_ur", "N_ur")
    assert remus.simulation.actuators.name == "remus-prestero" and not remus.simulation.noise.is_zero
