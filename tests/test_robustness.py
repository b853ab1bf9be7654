"""Results a user can trust (issue 11): coherent results folders, bad input that never crashes or eats the
machine, plugins that cannot break the benchmark, a wheel and a headless viewer, provenance that is true."""

from __future__ import annotations

import json
import re
import os
import shutil
import socket
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from bench import registry
from bench.cli import main
from bench.control import Controller
from bench.logs.folder import ResultsFolder, _exchange
from bench.logs.manifest import read_manifest
from bench.logs.traces import read_trace
from bench.registry import NameMismatchError, PluginLoadError, Registry
from conftest import install_plugin_distribution

ROOT = Path(__file__).resolve().parents[1]
QUICK = ["--duration", "1", "--no-recordings", "-q"]


def run(*argv) -> int:
    return main(["run", *argv])


def one_line_error(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert err.startswith("bench: error: ") and len(err.splitlines()) == 1, err
    return err


def snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


# ---------------------------------------------------------------------------
# 1. a results folder is one coherent thing
# ---------------------------------------------------------------------------
def test_a_run_into_a_folder_merges_and_a_rerun_replaces_its_cell(tmp_path):
    out = tmp_path / "runs"
    assert run("--all", "--controller", "smc", "--case", "line", "--out", str(out), "--duration", "1", "-q",
               "--no-report") == 0
    assert run("--all", "--controller", "lqr", "--case", "line", "--out", str(out), "--duration", "1", "-q",
               "--no-report") == 0
    df = pd.read_csv(out / "metrics.csv")
    assert sorted(set(df["controller"])) == ["lqr", "smc"] and len(df) == 8
    m = read_manifest(out)
    assert len(m["runs"]) == 8 and {r["controller"] for r in m["runs"]} == {"smc", "lqr"}
    assert all("--controller smc" in r["command"] for r in m["runs"] if r["controller"] == "smc")
    assert all("--controller lqr" in r["command"] for r in m["runs"] if r["controller"] == "lqr")
    assert all(r["commit"] == m["git"]["commit"] for r in m["runs"])
    # the recording of a cell holds every law of the folder, also those of the earlier run
    rrd = (out / "recordings/line__none.rrd")
    assert rrd.is_file()
    entities = _rrd_entities(rrd)
    assert {"/plots/smc/position_error/e", "/plots/lqr/position_error/e"} <= entities
    # a rerun of one cell replaces it: same number of runs, a new producer for that row only
    before = read_trace(out / "smc/line/none/trace.parquet")[1]
    assert run("--controller", "smc", "--case", "line", "--suite", "paper", "--out", str(out), "--duration", "1",
               "-q", "--no-report", "--no-recordings") == 0
    m2 = read_manifest(out)
    assert len(m2["runs"]) == 8 and len(pd.read_csv(out / "metrics.csv")) == 8
    row = next(r for r in m2["runs"] if (r["controller"], r["disturbance"]) == ("smc", "none"))
    assert "--no-recordings" in row["command"]
    other = next(r for r in m2["runs"] if (r["controller"], r["disturbance"]) == ("lqr", "none"))
    assert "--controller lqr" in other["command"]
    assert read_trace(out / "smc/line/none/trace.parquet")[1]["config"] == before["config"]


def _rrd_entities(path: Path) -> set[str]:
    import rerun as rr

    return {chunk.entity_path for chunk in rr.chunk.RrdReader(path).stream().to_chunks()}


def test_another_configuration_is_refused_naming_the_difference_unless_clean(tmp_path, capsys):
    out = tmp_path / "runs"
    assert run("--case", "line", "--out", str(out), *QUICK) == 0
    capsys.readouterr()
    before = snapshot(out)
    for argv, says in ((["--duration", "2"], "settings.duration is 2.0, its 1 run has 1.0"),
                       (["--duration", "1", "--params", "prestero2001"],
                        "plant.name is 'prestero2001', its 1 run has 'paper'"),  # the set's name, not a coefficient
                       (["--duration", "1", "--suite", "paper", "--controller", "smc"], "suite is 'paper'"),
                       (["--duration", "1", "--log-rate", "50"], "settings.log_rate is 50.0"),
                       (["--duration", "1", "--actuators", "remus-limits"], "settings.actuators")):
        assert run("--case", "line", "--out", str(out), "--no-recordings", "-q", "--no-report", *argv) == 2
        err = one_line_error(capsys)
        assert says in err and "--clean" in err, err
        assert snapshot(out) == before  # nothing written
    gains = tmp_path / "g.toml"
    gains.write_text('controller = "smc"\n[gains]\nk_x = 0.9\n')
    assert run("--case", "line", "--out", str(out), *QUICK, "--gains", str(gains)) == 2
    assert "controller 'smc' has another gains" in one_line_error(capsys)
    assert run("--case", "line", "--out", str(out), "--duration", "2", "--no-recordings", "-q", "--clean") == 0
    m = read_manifest(out)
    assert [r["t_end"] for r in m["runs"]] == [2.0]
    assert not list(tmp_path.glob(".runs.*"))  # no staging folder, no lock left beside it


def test_a_refusal_names_the_telling_difference_first(tmp_path, capsys):
    # the folder's runs have the case's own length (no --duration): a refusal says so, not `None`; another suite is
    # named as the suite, before any coefficient or setting that comes with it
    out = tmp_path / "runs"
    assert run("--case", "line", "--out", str(out), "--no-recordings", "-q") == 0
    capsys.readouterr()
    assert run("--case", "line", "--out", str(out), "--duration", "2", "--no-recordings", "-q") == 2
    assert "this run's settings.duration is 2.0, its 1 run has the case's own (30.0 s);" in one_line_error(capsys)
    assert run("--suite", "realistic", "--controller", "smc", "--case", "line", "--disturbance", "none", "--out",
               str(out), "--no-recordings", "--no-report", "-q") == 2
    assert "this run's suite is 'realistic', its 1 run has no suite;" in one_line_error(capsys)


def test_clean_swaps_atomically_and_a_killed_swap_is_undone(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir(), b.mkdir()
    (a / "f").write_text("A"), (b / "f").write_text("B")
    if _exchange(a, b):  # the kernel's atomic exchange
        assert ((a / "f").read_text(), (b / "f").read_text()) == ("B", "A")
    out = tmp_path / "runs"
    old = tmp_path / ".runs.old-12345"  # a --clean killed between its two renames (no renameat2)
    old.mkdir()
    (old / "kept").write_text("old results")
    staging = tmp_path / ".runs.new-12345"
    staging.mkdir()
    with ResultsFolder(out) as folder:
        assert folder.out == out and (out / "kept").read_text() == "old results"
    assert not old.exists() and not staging.exists()


def test_single_cells_default_to_build_runs_not_the_committed_matrix(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert run("--case", "line", "--duration", "1", "-q", "--no-recordings") == 0
    assert (tmp_path / "build/runs/smc/line/none/trace.parquet").is_file()
    assert not (tmp_path / "datasets").exists()


def test_stale_temporaries_are_removed_by_the_next_run(tmp_path, capsys):
    out = tmp_path / "runs"
    assert run("--case", "line", "--out", str(out), *QUICK) == 0
    stale = out / "smc/line/none/.trace.parquet.4242.tmp"
    stale.write_bytes(b"half a file")
    assert run("--case", "line", "--out", str(out), *QUICK) == 0
    assert not stale.exists() and f"removed {stale}" in capsys.readouterr().err


def test_a_second_run_into_a_locked_folder_is_refused(tmp_path, capsys):
    out = tmp_path / "runs"
    with ResultsFolder(out):  # a run holding the folder (another open file: flock refuses it, as another process)
        assert run("--case", "line", "--out", str(out), *QUICK) == 2
        err = one_line_error(capsys)
        assert "being written by another bench run" in err and f"pid {os.getpid()}" in err
        assert not out.exists()
    assert not (tmp_path / ".runs.lock").exists()
    assert run("--case", "line", "--out", str(out), *QUICK) == 0


def test_traces_of_controllers_not_installed_are_listed(tmp_path, capsys):
    from bench.controllers.smc import PaperSMC

    class Gone(PaperSMC):
        """A law installed for a while."""

    registry.controllers.register("gone-law", Gone)
    try:
        out = tmp_path / "runs"
        assert run("--controller", "gone-law", "--controller", "smc", "--case", "line", "--out", str(out),
                   *QUICK) == 0
    finally:
        registry.controllers.unregister("gone-law")
    capsys.readouterr()
    assert main(["check", str(out)]) in (0, 1)
    assert "gone-law (1 run)" in capsys.readouterr().err
    assert main(["report", str(out), "--reports-dir", str(tmp_path / "rep")]) == 0
    assert "controllers not installed here: gone-law (1 run)" in capsys.readouterr().err


# ---------------------------------------------------------------------------
# 2. bad input never crashes, and never eats the machine
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("argv, says", [
    (["--duration", "1e9"], "--max-memory"),
    (["--duration", "1e4"], "GiB"),
    (["--duration", "1e8", "--log-rate", "1e-5"], "plant steps"),
    (["--dt", "1e-300", "--control-period", "0.001"], "plant steps"),
])
def test_a_run_too_big_is_refused_before_anything_runs(argv, says, tmp_path, capsys):
    t0 = time.perf_counter()
    assert run("--case", "circle", "--out", str(tmp_path / "o"), "-q", *argv) == 2
    assert time.perf_counter() - t0 < 5.0  # refused from the estimate, not after allocating
    err = one_line_error(capsys)
    assert says in err and "shrink it with" in err
    assert not (tmp_path / "o").exists() and not list(tmp_path.iterdir())


def test_the_memory_estimate_holds_on_a_real_run(tmp_path):
    """The estimate bounds what a run really holds: peak RSS of a 300 s run with logs, against the estimate."""
    import psutil

    from bench.studies.matrix import plan_runs

    plan = plan_runs(cases="line", duration=300.0)
    code = ("import resource, sys; from bench.cli import main; main(['run', '--case', 'line', '--duration', '300', "
            f"'--out', {str(tmp_path / 'o')!r}, '-q']); "
            "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024)")
    idle = ("import resource; import bench.studies.matrix, bench.logs.mcap_io, bench.logs.recordings, rerun; "
            "from bench.controllers.smc import PaperSMC; print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024)")
    peak = int(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                              cwd=tmp_path).stdout.split()[-1])
    base = int(subprocess.run([sys.executable, "-c", idle], capture_output=True, text=True, check=True).stdout)
    assert psutil.virtual_memory().total > 0
    assert peak - base < 1.5 * plan.budget.memory + 150e6, (peak - base, plan.budget.memory)


def test_feasibility_sampling_is_bounded():
    from bench.scenarios.feasibility import MAX_SAMPLES, reference_warnings, sample_times

    circle = registry.cases.get("circle")
    assert len(sample_times(1e9)) == MAX_SAMPLES and len(sample_times(30.0)) == 3001
    t0 = time.perf_counter()
    assert any("turning radius" in w for w in reference_warnings(circle, 1e9))
    assert time.perf_counter() - t0 < 2.0


def test_corrupt_trace_is_one_line_and_counted_missing(tmp_path, capsys):
    out = tmp_path / "runs"
    assert run("--case", "line", "--disturbance", "none", "--disturbance", "pulse", "--out", str(out), *QUICK) == 0
    bad = out / "smc/line/pulse/trace.parquet"
    bad.write_bytes(bad.read_bytes()[:300])
    capsys.readouterr()
    assert main(["report", str(out), "--reports-dir", str(tmp_path / "rep")]) == 0
    err = capsys.readouterr().err
    assert f"{bad}: unreadable (" in err and "counted missing" in err and "Traceback" not in err
    assert "smc/line/pulse" not in (tmp_path / "rep/metrics.md").read_text()
    assert main(["check", str(out)]) == 2  # claims fail, and a file was unreadable: the folder is bad input
    assert "unreadable trace files" in capsys.readouterr().err
    # a new run into the folder replaces nothing it cannot read, and says so in one line
    assert run("--case", "line", "--out", str(out), *QUICK) == 0
    assert f"{bad}: unreadable" in capsys.readouterr().err


def test_an_empty_folder_is_bad_input(tmp_path, capsys):
    for cmd in (["report", str(tmp_path), "--reports-dir", str(tmp_path / "r")], ["check", str(tmp_path)]):
        assert main(cmd) == 2
        assert "holds no runs" in one_line_error(capsys)
    assert not (tmp_path / "r").exists()


def test_default_log_rate_follows_the_control_period(tmp_path):
    from bench.scenarios.settings import SimSettings, default_log_rate

    assert default_log_rate(0.001) == 100.0 and default_log_rate(0.05) == 20.0 and default_log_rate(0.01) == 100.0
    assert default_log_rate(0.003) == pytest.approx(1 / 0.012)
    assert SimSettings(control_period=0.05).as_dict()["log_rate"] == 20.0 and SimSettings().as_dict()["log_rate"] == 100
    out = tmp_path / "o"
    assert run("--case", "line", "--control-period", "0.05", "--out", str(out), *QUICK) == 0
    t = read_trace(out / "smc/line/none/trace.parquet")[0]["t"].to_numpy()
    np.testing.assert_allclose(np.diff(t)[:-1], 0.05, atol=1e-12)
    scenario = tmp_path / "s.toml"  # the README's example: 20 Hz control, no log rate given
    scenario.write_text('case = "line"\nactuators = "remus-limits"\n[noise]\nstd_x = 0.1\n[simulation]\n'
                        'control_period = 0.05\nseed = 0\n')
    assert run("--scenario", str(scenario), "--out", str(tmp_path / "s"), *QUICK) == 0


def _unknown_key_list(exc: Exception) -> set[str]:
    text = str(exc)
    assert "expected one of: " in text, text
    return {k.strip() for k in text.split("expected one of: ", 1)[1].split(",")}


@pytest.mark.parametrize("kind, glob, loader", [
    ("case", "cases/*.toml", "bench.scenarios.references:load_case"),
    ("disturbance", "disturbances/*.toml", "bench.scenarios.disturbances:load_disturbance"),
    ("suite", "suites/*.toml", "bench.scenarios.suites:load_suite"),
    ("actuators", "actuators/*.toml", "bench.scenarios.operation:load_actuators"),
    ("sweep", "sweeps/*.toml", "bench.studies.sweep:load_sweep"),
])
def test_every_expected_one_of_lists_the_real_keys(kind, glob, loader, tmp_path):
    """An unknown key lists every key the project's own files use, and each listed key is accepted."""
    import importlib

    mod, fn = loader.split(":")
    load = getattr(importlib.import_module(mod), fn)
    used: set[str] = set()
    for path in sorted((ROOT / "datasets").glob(glob)):
        used |= set(tomllib.loads(path.read_text()))
        bad = tmp_path / path.name
        bad.write_text(path.read_text().replace("\n[", "\nzz_unknown = 1\n[", 1) if "\n[" in path.read_text()
                       else path.read_text() + "\nzz_unknown = 1\n")
        with pytest.raises(ValueError) as info:
            load(bad)
        listed = _unknown_key_list(info.value)
        assert used <= listed | {"zz_unknown"}, (kind, used - listed)
    assert "zz_unknown" not in listed
    if kind == "case":
        assert {"initial_state", "reference"} <= listed  # the observation


def test_scenario_and_gains_files_list_their_keys(tmp_path):
    from bench.scenarios.gains import load_gains
    from bench.scenarios.settings import load_scenario

    s = tmp_path / "s.toml"
    s.write_text("cas = 'line'\n")
    with pytest.raises(ValueError) as info:
        load_scenario(s)
    assert _unknown_key_list(info.value) == {"actuators", "case", "disturbance", "noise", "params", "plant",
                                             "simulation"}
    g = tmp_path / "g.toml"
    g.write_text("controler = 'smc'\n")
    with pytest.raises(ValueError) as info:
        load_gains(g)
    assert _unknown_key_list(info.value) == {"controller", "gains", "tune", "tuning"}


# ---------------------------------------------------------------------------
# 3. plugins cannot break the benchmark
# ---------------------------------------------------------------------------
@pytest.fixture
def broken_plugins(tmp_path, monkeypatch):
    """A distribution declaring a working law, one that fails to import, and one whose names disagree."""
    return install_plugin_distribution(tmp_path, monkeypatch, "extra_auv_laws", '''
        from bench.registry import controllers
        from bench.controllers.smc import PaperSMC

        class ExtraLaw(PaperSMC):
            """An extra law: the paper's, under another name."""
            description = ""

        @controllers.register("registered-elsewhere")
        class Misnamed(PaperSMC):
            """Registered under a name its entry point does not use."""
    ''', "extra-auv-laws", "auv_bench.controllers", """
        extra-law = extra_auv_laws:ExtraLaw
        no-such-module = extra_auv_laws_missing:Law
        misnamed = extra_auv_laws:Misnamed
    """)


def test_broken_plugins_are_listed_and_the_rest_works(broken_plugins, tmp_path, capsys):
    assert main(["list", "controllers"]) == 0
    out = capsys.readouterr().out
    assert "extra-law" in out and "An extra law: the paper's, under another name." in out  # docstring fallback
    assert "controller 'no-such-module' (extra_auv_laws_missing:Law) from distribution 'extra-auv-laws': " \
           "ModuleNotFoundError" in out
    assert "controller 'misnamed' (extra_auv_laws:Misnamed) from distribution 'extra-auv-laws': " \
           "NameMismatchError: entry point 'misnamed' names an object its module registered as " \
           "'registered-elsewhere'" in out
    assert "registered-elsewhere" not in broken_plugins.names() and "misnamed" not in broken_plugins.names()
    assert run("--controller", "extra-law", "--case", "line", "--out", str(tmp_path / "o"), *QUICK) == 0
    assert (tmp_path / "o/extra-law/line/none/trace.parquet").is_file()  # stored under its registered name
    assert read_trace(tmp_path / "o/extra-law/line/none/trace.parquet")[1]["controller"] == "extra-law"
    capsys.readouterr()
    assert run("--controller", "no-such-module", "--case", "line", "--out", str(tmp_path / "p"), *QUICK) == 2
    assert "from distribution 'extra-auv-laws' failed to load: ModuleNotFoundError" in one_line_error(capsys)


def test_one_name_only():
    reg = Registry("controller", "auv_bench.test-none", name_attr="name")

    @reg.register("my-law")
    class MyLaw(Controller):
        """No name of its own: the registered one is set."""

    assert MyLaw.name == "my-law" and MyLaw().config()["name"] == "my-law"
    with pytest.raises(NameMismatchError, match="declares name = 'other'; the registered name is its only name"):
        @reg.register("their-law")
        class Declares(Controller):
            name = "other"
    assert "their-law" not in reg.names()

    class Same(Controller):
        name = "same"

    reg.register("same", Same)  # a class declaring the registered name is fine
    assert reg.get("same") is Same


class _WrongArity(Controller):
    """A kernel that returns one signal fewer than it declares."""

    signal_names = ("a", "b")
    state_names = ("z",)

    @staticmethod
    def kernel(x, y, psi, u, v, r, z, *ref):
        return 0.0 * x, 0.0 * x, 0.0 * x, 1.0 + 0.0 * x, False  # 2 + 1 + 1 + 1: one signal missing


def test_check_controller_runs_before_simulating_and_names_the_counts(tmp_path, capsys):
    registry.controllers.register("wrong-arity", _WrongArity)
    try:
        assert run("--controller", "wrong-arity", "--case", "line", "--out", str(tmp_path / "o"), *QUICK) == 2
    finally:
        registry.controllers.unregister("wrong-arity")
    err = one_line_error(capsys)
    assert "controller 'wrong-arity' fails check_controller: kernel returns 5 values, expected a tuple of " \
           "2 + 1 states + 2 signals + 1 = 6" in err
    assert not (tmp_path / "o").exists()


def test_description_falls_back_to_the_docstring():
    from bench.registry import _description

    class A(Controller):
        """First line.

        More."""

    class B(A):
        pass

    assert _description(A) == "First line." and _description(B) == ""


def test_gains_template_is_accepted_and_every_listed_gain_is_settable(tmp_path, capsys):
    from bench.studies.matrix import plan_runs

    for name in ("smc", "smc-ashrafiuon", "smc-corrected", "lqr"):
        assert main(["list", "--gains", name]) == 0
        text = capsys.readouterr().out
        path = tmp_path / f"{name}.toml"
        path.write_text(text)
        cls = registry.controllers.get(name)
        plan = plan_runs(cases="line", gains=path)
        assert plan.gains[name] == tomllib.loads(text)["gains"]
        listed = cls().config()["gains"]  # what the report lists as the law's gains
        for key, value in listed.items():  # each one settable, to its listed value, from a gains file
            single = tmp_path / f"{name}-{key}.toml"
            single.write_text(f'controller = "{name}"\n[gains]\n{key} = {json.dumps(value)}\n')
            built = plan_runs(controllers=name, cases="line", gains=single).build(cls)
            np.testing.assert_allclose(np.asarray(built.config()["gains"][key], dtype=float),
                                       np.asarray(value, dtype=float), rtol=1e-12)
    q = tmp_path / "q.toml"
    q.write_text('controller = "lqr"\n[gains]\nQ_diag = [4.0, 1.0, 1.0, 1.0, 1.0, 1.0]\nR_diag = [0.01, 0.04]\n')
    built = plan_runs(controllers="lqr", cases="line", gains=q).build(registry.controllers.get("lqr"))
    assert built.gains.e_s_max == 0.5 and built.gains.tau_u_max == 10.0 and built.gains.tau_r_max == 5.0
    q.write_text('controller = "lqr"\n[gains]\nQ_diag = [4.0, 1.0]\n')
    assert run("--case", "line", "--gains", str(q), "--out", str(tmp_path / "o"), *QUICK) == 2
    assert "gain 'Q_diag': found [4.0, 1.0], expected a list of 6 finite positive numbers" in one_line_error(capsys)


# ---------------------------------------------------------------------------
# 4. a wheel that works, a headless bench view, quiet output
# ---------------------------------------------------------------------------
def test_pyproject_lists_every_package_and_ships_the_data():
    conf = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    found = sorted(".".join(p.parent.relative_to(ROOT).parts) for p in (ROOT / "bench").rglob("__init__.py"))
    found += sorted(".".join(("bench",) + p.parent.relative_to(ROOT).parts) for pkg in ("controllers", "plants")
                    for p in (ROOT / pkg).rglob("__init__.py"))  # shipped inside bench (symlinks): no generic name
    found = sorted(found)
    listed = conf["packages"]
    assert [p for p in listed if not p.startswith("auv_bench_data")] == sorted(found)
    assert (ROOT / "auv_bench_data").is_symlink() and (ROOT / "auv_bench_data").resolve() == (ROOT / "datasets")
    # every data folder holding TOML files is a listed package with its TOML files, the subfolders too
    # (datasets/gains/<suite>/<law>.toml: bench tune --suite; setuptools warns of an unlisted one on install)
    shipped = {"auv_bench_data." + ".".join(d.relative_to(ROOT / "datasets").parts)
               for d in [*(ROOT / "datasets").glob("*"), *(ROOT / "datasets").glob("*/*")]
               if d.is_dir() and list(d.glob("*.toml"))}
    assert shipped <= set(listed), shipped - set(listed)
    assert all(conf["package-data"][p] == ["*.toml"] for p in shipped)
    assert "hypothesis" in " ".join(tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
                                    ["optional-dependencies"]["test"])
    assert "wheel-check" in (ROOT / "Makefile").read_text() and (ROOT / ".ci/run").read_text().strip().endswith(
        "make test")


def test_data_dir_falls_back_to_the_installed_package(tmp_path, monkeypatch):
    import bench.scenarios.tables as tables

    pkg = tmp_path / "site" / "auv_bench_data"
    shutil.copytree(ROOT / "datasets" / "suites", pkg / "suites")
    monkeypatch.syspath_prepend(str(tmp_path / "site"))
    fake_file = tmp_path / "lib" / "bench" / "scenarios" / "tables.py"  # as in site-packages: no checkout above
    fake_file.parent.mkdir(parents=True)
    monkeypatch.setattr(tables, "__file__", str(fake_file))
    monkeypatch.delenv("AUV_BENCH_DATA", raising=False)
    assert tables.data_dir() == pkg and (tables.data_dir() / "suites/paper.toml").is_file()


def test_bench_view_headless_names_the_alternatives(tmp_path, capsys, monkeypatch):
    out = tmp_path / "o"
    assert run("--case", "line", "--duration", "1", "-q", "--out", str(out)) == 0
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(sys, "platform", "linux")
    capsys.readouterr()
    assert main(["view", "line", "none", str(out)]) == 2
    err = one_line_error(capsys)
    assert "no display" in err and "--web" in err and "--print-path" in err


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_bench_view_web_serves_on_localhost_only(tmp_path):
    import psutil

    out = tmp_path / "o"
    assert run("--case", "line", "--duration", "1", "-q", "--out", str(out)) == 0
    web, grpc = _free_port(), _free_port()
    home = tmp_path / "home"
    env = dict(os.environ, HOME=str(home), XDG_CONFIG_HOME=str(home / ".config"), XDG_DATA_HOME=str(home / "d"))
    env.pop("DISPLAY", None), env.pop("WAYLAND_DISPLAY", None)
    rerun = Path(sys.executable).with_name("rerun")
    subprocess.run([str(rerun), "analytics", "disable"], env=env, capture_output=True, timeout=60)
    proc = subprocess.Popen([sys.executable, "-m", "bench.cli", "view", "line", "none", str(out), "--web",
                             "--web-port", str(web), "--grpc-port", str(grpc)], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.DEVNULL, text=True, start_new_session=True)
    try:
        line = proc.stdout.readline()
        assert f"http://127.0.0.1:{web}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{grpc}%2Fproxy" in line
        listening = set()
        deadline = time.time() + 30
        while time.time() < deadline and {web, grpc} - {p for _, p in listening}:
            time.sleep(0.3)
            for child in psutil.Process(proc.pid).children(recursive=True):
                for c in child.net_connections(kind="inet"):
                    if c.status == psutil.CONN_LISTEN:
                        listening.add((c.laddr.ip, c.laddr.port))
        assert {(ip, port) for ip, port in listening if port in (web, grpc)} == {("127.0.0.1", web),
                                                                                   ("127.0.0.1", grpc)}
        assert all(ip == "127.0.0.1" for ip, _ in listening), listening  # never 0.0.0.0
        import urllib.request

        assert urllib.request.urlopen(f"http://127.0.0.1:{web}/", timeout=10).status == 200
    finally:
        os.killpg(proc.pid, 15)
        proc.wait(timeout=30)


def test_quiet_prints_only_the_summary_and_no_progress_bar_off_a_terminal(tmp_path, capsys):
    assert run("--case", "line", "--case", "circle", "--duration", "1", "--out", str(tmp_path / "o"), "-q") == 0
    cap = capsys.readouterr()
    assert cap.out.splitlines() == [cap.out.strip()] and " runs in " in cap.out
    assert "logs:" not in cap.err and "simulating" not in cap.err  # warnings only
    assert run("--case", "line", "--duration", "1", "--out", str(tmp_path / "p")) == 0
    cap = capsys.readouterr()
    assert "simulating" not in cap.err and "%|" not in cap.err  # stderr is not a terminal here
    assert "results in" in cap.out


def test_help_of_bench_and_of_every_command_prints(capsys):
    # argparse %-formats help strings: a '%' in one ("95% intervals") broke `bench --help` and bare `bench`
    from bench.cli import COMMANDS

    for argv in ([], *([name] for name in COMMANDS)):
        with pytest.raises(SystemExit) as info:
            main([*argv, "--help"])
        assert info.value.code == 0, argv
        out = capsys.readouterr().out
        assert out.startswith(f"usage: bench {' '.join(argv)}".rstrip()), (argv, out[:80])
        if not argv:
            assert all(f"    {name}" in out for name in COMMANDS), out
    assert main([]) == 2 and "COMMAND" in capsys.readouterr().out  # bare `bench`: the help, status 2


def test_bench_list_names_everything_a_flag_can_name(capsys):
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    for section, name in (("plants", "remus-3dof"), ("suites", "realistic"), ("actuators", "remus-limits"),
                          ("sweeps", "example"), ("leaderboards", "leaderboard"), ("suites", "remus"),
                          ("plants", "remus-prestero")):
        assert f"{section}:\n" in out and f"  {name} " in out
    assert "parameter sets: paper, prestero2001, prestero-identified" in out


# ---------------------------------------------------------------------------
# 5. provenance that is true and a tree that stays clean
# ---------------------------------------------------------------------------
def test_git_state_is_taken_before_anything_is_written(tmp_path, monkeypatch):
    import bench.logs.manifest as manifest

    out = tmp_path / "o"
    seen = []
    real = manifest.git_state

    def spy(*a, **k):
        seen.append(out.exists())
        return real(*a, **k) | {"dirty": False}

    monkeypatch.setattr(manifest, "git_state", spy)
    assert run("--case", "line", "--out", str(out), *QUICK) == 0
    assert seen == [False]
    assert read_manifest(out)["git"]["dirty"] is False and read_manifest(out)["runs"][0]["dirty"] is False


def test_git_state_dirty_means_dirty(tmp_path):
    from bench.logs.manifest import git_state

    repo = tmp_path / "repo"
    (repo / "bench").mkdir(parents=True)
    (repo / "bench/x.py").write_text("x = 1\n")
    (repo / "pyproject.toml").write_text("")
    git = ["git", "-C", str(repo), "-c", "user.email=t@t", "-c", "user.name=t"]
    subprocess.run([*git, "init", "-q"], check=True)
    subprocess.run([*git, "add", "-A"], check=True)
    subprocess.run([*git, "commit", "-qm", "code"], check=True)
    code = git_state(repo)["source_commit"]
    assert git_state(repo)["dirty"] is False and git_state(repo)["source_dirty"] is False
    (repo / "reports").mkdir()
    (repo / "reports/README.md").write_text("results\n")
    s = git_state(repo)
    assert s["dirty"] is True and s["source_dirty"] is False  # a report is not a change of the source
    subprocess.run([*git, "add", "-A"], check=True)
    subprocess.run([*git, "commit", "-qm", "report"], check=True)
    assert git_state(repo)["source_commit"] == code  # committing the report leaves the source commit


def test_a_report_of_an_unchanged_folder_is_byte_identical(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # relative paths on the command line, as `make bench` has
    out = Path("runs")
    assert run("--all", "--controller", "smc", "--case", "line", "--duration", "1", "--out", "runs", "-q",
               "--reports-dir", "r1", "--no-recordings") == 0
    assert main(["report", str(out), "--reports-dir", "r2"]) == 0
    time.sleep(1.1)
    assert main(["report", str(out), "--reports-dir", "r3"]) == 0
    for name in ("README.md", "metrics.md", "manifest.json"):
        a, b = (tmp_path / "r2" / name).read_text(), (tmp_path / "r3" / name).read_text()
        assert a == b, name
    copy = json.loads((tmp_path / "r2/manifest.json").read_text())
    text = json.dumps(copy)
    assert str(tmp_path) not in text and "/work" not in text and "started" not in text and "wall_time" not in text
    assert copy["runs"] and all("config_hash" in r for r in copy["runs"])


def test_gitignore_lists_no_tracked_file():
    listed = subprocess.run(["git", "-C", str(ROOT), "ls-files", "-ci", "--exclude-standard"], capture_output=True,
                            text=True)
    assert listed.returncode == 0, listed.stderr  # the tests run in a git checkout (CI: a fresh clone)
    assert listed.stdout.strip() == ""
    assert "datasets/README.md" not in (ROOT / ".gitignore").read_text()


def test_a_reader_that_leaves_early_gets_no_traceback():
    # `bench list | head -0`: the reader has gone before the command writes; it stops quietly with 141 (SIGPIPE)
    read, write = os.pipe()
    os.close(read)  # nobody will read
    proc = subprocess.run([sys.executable, "-m", "bench.cli", "list"], stdout=write, stderr=subprocess.PIPE,
                          timeout=60)
    os.close(write)
    err = proc.stderr.decode()
    assert proc.returncode == 141, (proc.returncode, err)
    assert "Traceback" not in err and "BrokenPipeError" not in err, err


def test_perf_profiles_hold_no_absolute_path():
    """`bench perf` prints cProfile tables into the committed reports/perf.md: paths relative to the repository,
    the environment and Python's own folders, no absolute path."""
    import sys

    from bench.studies.perf import _profile_call
    from bench.controllers.smc import PaperSMC

    text = _profile_call(lambda: [PaperSMC().config() for _ in range(20)], n=40)
    repo = str(Path(__file__).resolve().parents[1])
    assert "controllers/smc.py" in text
    for folder in (repo, sys.prefix, sys.base_prefix):
        assert folder not in text, f"{folder} in the profile"
    assert not re.search(r"(^|\s)/[A-Za-z]", text), text
