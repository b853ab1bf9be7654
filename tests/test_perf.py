"""``bench perf`` split along its sections (issue 18): the command's options unchanged, its page's issue-18 targets,
the guard for the NMPC section's module. Fast: nothing here is timed, nothing simulated."""

from __future__ import annotations

import argparse
import sys
import types

import numpy as np

from bench.cli import build_parser, main
from bench.studies import perf
from bench.studies.perf_measure import Row
from bench.studies.perf_page import render


def _perf_options() -> dict[str, argparse.Action]:
    parser = build_parser("perf")
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return {a.dest: a for a in sub.choices["perf"]._actions if a.dest != "help"}


def test_the_options_of_bench_perf_are_the_ones_it_had():
    opts = _perf_options()
    assert set(opts) == {"reports_dir", "repeat", "solve_ivp_runs", "sweep_runs", "large_sweep_runs", "dask_runs",
                         "quick", "skip"}
    assert (opts["repeat"].default, opts["solve_ivp_runs"].default, opts["sweep_runs"].default,
            opts["large_sweep_runs"].default, opts["dask_runs"].default) == (3, 12, 10_000, 100_000, 2_000)
    assert tuple(opts["skip"].choices) == perf.SECTIONS == ("compile", "engine", "solve-ivp", "run-all", "sweep",
                                                            "dask", "peers")


def test_a_bad_option_is_one_line_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "reports"
    assert main(["perf", "--repeat", "0", "--reports-dir", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "'--repeat'" in err[0] and "0" in err[0] and "positive integer" in err[0], err
    assert not out.exists()


def _info(quick: bool, total: float) -> dict:
    return {"quick": quick, "repeat": 1, "total": total, "cpu": "cpu", "cores": 2, "python": "3", "numpy": "2",
            "numba": "0", "layer": "omp", "source": "src", "load_start": "0", "load_end": "0"}


def test_the_page_compares_48_whole_solve_ivp_processes_with_one_bench_run():
    # 2 processes of 0.5 s wall and 0.25 s CPU each: 48 of them are 24 s and 12 s, against a 0.8 s / 0.6 s process
    a3 = Row("(a3) solve_ivp loop as whole processes", 1.0, 2, cpu=0.5, others=0.0)
    four = Row("(c) four original laws", 0.8, 48, cpu=0.6, others=0.0)
    text = render(_info(True, 61.0), [a3, four], {"solve_ivp_processes": a3, "run_all_four": four}, {})
    assert "| ratio | 30.0x | 20.0x |" in text  # 24 / 0.8 and 12 / 0.6
    assert "30.0x wall, 20.0x CPU | yes |" in text  # issue 18's 25x on the wall time
    assert "`bench perf --quick` <= 60 s | 61 s | **no** |" in text
    slow = Row("(c) four original laws", 1.2, 48, cpu=0.6, others=0.0)  # 20x: missed
    text = render(_info(False, 300.0), [a3, slow], {"solve_ivp_processes": a3, "run_all_four": slow}, {})
    assert "20.0x wall, 20.0x CPU | **no** |" in text
    # a full run lists the quick run's target too, as not measured there (every issue-18 target is on the page)
    assert "`bench perf --quick` <= 60 s | not measured in this run" in text and "| 300 s |" not in text


def test_the_nmpc_section_says_when_its_module_is_not_there(monkeypatch):
    lines: list[str] = []
    monkeypatch.setattr(perf, "NMPC_MODULE", "bench.studies.perf_nmpc_not_there")
    assert perf._nmpc_module(lines.append) is None
    assert len(lines) == 1 and "bench.studies.perf_nmpc_not_there is not in this tree" in lines[0]
    fake = types.ModuleType("bench.studies.perf_nmpc_fake")
    fake.measure = lambda quick: {"quick": quick}
    fake.markdown = lambda result: f"## NMPC {result}"
    monkeypatch.setitem(sys.modules, fake.__name__, fake)
    monkeypatch.setattr(perf, "NMPC_MODULE", fake.__name__)
    module = perf._nmpc_module(lines.append)
    assert module is fake and module.markdown(module.measure(True)) == "## NMPC {'quick': True}"



def test_the_quick_page_has_the_rows_quick_measures_and_no_target_of_a_row_it_leaves_out():
    # --quick: the matrix simulation, the four laws' process, the 200-run sweep, dask on 2 workers only
    matrix = Row("(c) `bench run --all` simulation alone", 0.3, 48, cpu=0.5, others=0.0)
    four = Row("(c) four original laws", 1.2, 48, cpu=1.5, others=0.0)
    sweep = Row("(d) `bench sweep`, 200 runs x 30 s", 6.0, 200, memory=5e8, cpu=11.0, others=0.0)
    dask2 = Row("(e) dask LocalCluster, 2 worker processes", 3.5, 80, cpu=6.0, others=0.0, extra={"runs_per_s": 23})
    res = {"matrix": matrix, "run_all_four": four, "sweep": sweep, "dask2": dask2}
    text = render(_info(True, 55.0), [matrix, four, sweep, dask2], res, {})
    assert "`bench run --all` simulation (48 runs) <= 1 s | 0.30 s | yes |" in text
    assert "200-run sweep peak memory < 2 GB" in text and "no larger than the" not in text
    assert "whole process <= 2 s" not in text and "dask, 2 local workers >=" not in text
    assert "`bench perf --quick` <= 60 s | 55 s | yes |" in text


def _leaderboard_tree(tmp_path, kept: int) -> None:
    # the sweep manifests `bench leaderboard` leaves: wall_time (s) of each suite's loop, runs computed and kept
    import json

    for k, suite in enumerate(("paper", "realistic", "remus")):
        d = tmp_path / f"leaderboard-{suite}"
        d.mkdir()
        d.joinpath("sweep.json").write_text(json.dumps({"wall_time": 50.0 + k, "computed_runs": 2280 - kept,
                                                         "resumed_runs": kept}))
    # the file's fourth suite, which issue 18's three-suite target leaves out (its 500 s would miss it)
    d = tmp_path / "leaderboard-ocean"
    d.mkdir()
    d.joinpath("sweep.json").write_text(json.dumps({"wall_time": 500.0, "computed_runs": 3040, "resumed_runs": 0}))


def test_the_page_reads_the_leaderboards_own_time_when_its_sweeps_computed_every_run(tmp_path):
    from bench.studies.perf_page import leaderboard_timing

    _leaderboard_tree(tmp_path, kept=0)
    lb = leaderboard_timing(tmp_path)
    assert sorted(lb["suites"]) == ["ocean", "paper", "realistic", "remus"]  # datasets/leaderboards/leaderboard.toml's
    text = render(_info(False, 300.0), [], {"leaderboard": lb}, {})
    row = next(ln for ln in text.splitlines() if ln.startswith("| the leaderboard (three suites"))
    assert "| 153 s: the sweeps' loops" in row and row.endswith("| yes |")  # 50 + 51 + 52 s <= 180 s
    assert "| the leaderboard with tuning (30 trials per law and suite) <= 30 min | not measured by `bench perf`" in text


def test_a_resumed_leaderboard_is_not_taken_for_its_time(tmp_path):
    from bench.studies.perf_page import leaderboard_timing

    _leaderboard_tree(tmp_path, kept=2160)  # the last run computed 120 runs per suite, kept the rest
    text = render(_info(True, 40.0), [], {"leaderboard": leaderboard_timing(tmp_path)}, {})
    row = next(ln for ln in text.splitlines() if ln.startswith("| the leaderboard (three suites"))
    assert "not measured by `bench perf`" in row and "paper 120 computed, 2160 kept" in row and row.endswith("| - |")


def test_the_nmpc_targets_are_rows_of_the_targets_table():
    result = {"targets": {"median": 0.15e-3, "p99": 0.5e-3}, "compiled": {"median": 0.1e-3, "p99": 0.6e-3}}
    rows = perf.nmpc_targets(result)
    assert [ok for _, _, ok in rows] == [True, False]  # 0.1 ms <= 0.15 ms; 0.6 ms > 0.5 ms
    text = render(_info(True, 40.0), [], {"nmpc_targets": rows}, {})
    assert "| 0.100 ms | yes |" in text and "| 0.600 ms | **no** |" in text
    assert perf.nmpc_targets({}) == []


def test_quick_leaves_out_compile_and_dask_and_says_so(tmp_path, capsys):
    # every section skipped but the two --quick drops by itself: nothing is measured, the page still written
    others = [s for s in perf.SECTIONS if s not in perf.QUICK_SKIPS]
    argv = ["perf", "--quick", "--reports-dir", str(tmp_path), *(a for s in others for a in ("--skip", s))]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "(compile: not in --quick; the full run measures it)" in out and "(dask: not in --quick" in out
    assert "(f) compile time" not in out and "(e) dask" not in out
    page = (tmp_path / "perf.md").read_text()
    assert "- not measured in this run: compile, engine, solve-ivp, run-all, sweep, dask, peers" in page
    assert "`bench perf --quick` <= 60 s |" in page


def _paths():
    """Reference paths and vehicle tracks that exercise every branch of the projection: a circle, a line, a figure
    eight (its crossing), a U-turn, a point held still, 20 Hz and 100 Hz samples, a vehicle beside, behind (beyond
    the 10 s window) and on the path, NaN samples, a repeated time."""
    rng = np.random.default_rng(7)
    out = []
    for rate, T in ((100.0, 30.0), (20.0, 60.0)):
        t = np.arange(0.0, T + 1e-9, 1.0 / rate)
        w = 2 * np.pi / 20
        refs = {"circle": (10 * np.sin(w * t), 10 - 10 * np.cos(w * t)), "line": (1.5 * t, 0.0 * t),
                "eight": (20 * np.sin(w * t), 10 * np.sin(2 * w * t)),
                "u-turn": (np.where(t < T / 2, t, T - t), np.where(t < T / 2, 0.0, 5.0)),
                "still": (0.0 * t + 3.0, 0.0 * t - 2.0)}
        for name, (xd, yd) in refs.items():
            lag = np.clip(t - (12.0 if name == "line" else 0.7), 0, None)  # the line: 12 s behind, beyond the window
            xv = np.interp(lag, t, xd) + rng.normal(0, 0.5, len(t))
            yv = np.interp(lag, t, yd) + rng.normal(0, 0.5, len(t))
            xv[5], yv[len(t) // 2], xd = np.nan, np.nan, xd.copy()
            xd[len(t) // 3] = np.nan
            tt = t.copy()
            tt[7] = tt[6]  # a repeated time
            out.append((f"{name} at {rate:g} Hz", tt, xv, yv, xd, yd))
    return out


def test_the_compiled_path_search_gives_the_numpy_passes_numbers_bit_for_bit(monkeypatch):
    # bench run's metrics use the compiled search (numba is loaded there); every other caller the numpy passes
    import numba  # noqa: F401  (the compiled search is used where numba is loaded)

    from bench.analysis import path

    assert path._compiled_search() is not None
    for label, *args in _paths():
        monkeypatch.setenv("AUV_BENCH_PATH_SEARCH", "numba")
        e1, tau1 = path.project_on_path(*args)
        monkeypatch.setenv("AUV_BENCH_PATH_SEARCH", "numpy")
        assert path._compiled_search() is None
        e0, tau0 = path.project_on_path(*args)
        assert np.isfinite(e0).sum() > len(e0) // 2, label
        assert e1.tobytes() == e0.tobytes() and tau1.tobytes() == tau0.tobytes(), label  # every bit, NaN included


_BLAS_SNIPPET = """
import sys
import numpy as np
from bench.studies.batches import _blas_without_scipy_linalg
_blas_without_scipy_linalg()
blas = sys.modules["scipy.linalg.cython_blas"]
assert "scipy.linalg" not in sys.modules
import numba
@numba.njit
def dot(a, b):
    return np.dot(a, b)  # numba's BLAS: its function pointers from the preloaded module
a = np.arange(6.0).reshape(2, 3)
assert np.array_equal(dot(a, a.T), a @ a.T)
assert "scipy.linalg" not in sys.modules  # numba's check and call did not load the package
import scipy.linalg
import scipy.linalg.cython_blas
assert sys.modules["scipy.linalg.cython_blas"] is blas  # one module, the package loads as always
assert scipy.linalg.cython_blas is blas  # and has it as its attribute, as an import of it would
assert np.allclose(scipy.linalg.solve(np.eye(2) * 2.0, np.ones(2)), 0.5)
print("ok")
"""


def test_numba_finds_blas_without_loading_all_of_scipy_linalg():
    # bench run's start-up (issue 18): run_plan preloads scipy.linalg.cython_blas alone before numba's first load
    import subprocess

    r = subprocess.run([sys.executable, "-c", _BLAS_SNIPPET], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and r.stdout.strip() == "ok", r.stderr[-2000:]


def test_the_measured_processes_keep_their_bytecode_where_the_environment_forbids_it(tmp_path, monkeypatch):
    import os

    from bench.studies.perf_measure import bytecode_cache

    monkeypatch.setenv("PYTHONDONTWRITEBYTECODE", "1")
    monkeypatch.delenv("PYTHONPYCACHEPREFIX", raising=False)
    with bytecode_cache(tmp_path / "pyc") as used:
        assert used and "PYTHONDONTWRITEBYTECODE" not in os.environ
        assert os.environ["PYTHONPYCACHEPREFIX"] == str(tmp_path / "pyc")
    assert os.environ["PYTHONDONTWRITEBYTECODE"] == "1" and "PYTHONPYCACHEPREFIX" not in os.environ
    monkeypatch.delenv("PYTHONDONTWRITEBYTECODE")
    with bytecode_cache(tmp_path / "pyc") as used:  # Python's own cache: nothing to change
        assert not used and "PYTHONPYCACHEPREFIX" not in os.environ
