"""``bench perf`` split along its sections (issue 18): the command's options unchanged, its page's issue-18 ratio,
the guard for the NMPC section's module. Fast: nothing here is timed, nothing simulated."""

from __future__ import annotations

import argparse
import sys
import types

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
    assert "20.0x wall, 20.0x CPU | **no** |" in text and "--quick` <= 60 s" not in text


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
