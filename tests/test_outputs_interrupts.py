"""Outputs stay where they belong, interrupts leave a coherent folder, unwritable folders and hints (issue 20).

Items 2, 5, 6 and 10 of issue 20, each a contract of ``docs/robustness.md``:

* a run's report goes beside its results (``DIR/reports``) or where ``--reports-dir`` says; only the suite's own
  results folder in the source checkout writes the suite's committed ``reports_dir``;
* Ctrl-C (SIGINT to the whole process group, as a terminal sends it) during ``bench run``, ``bench sweep`` and
  ``bench leaderboard`` prints one line and exits 130; the results folder then holds nothing (first run), its old
  content byte for byte (a merge), or all of the new runs;
* a folder that cannot be written is refused before anything is simulated (one line, exit 2);
* the hints name the command that works.

We run as root, so ``chmod`` does not make a folder read-only for us: the unwritable folders are an ``--out``
whose parent is a regular file, a path under ``/proc``, and a monkeypatched ``os.access``.
"""

from __future__ import annotations

import errno
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import bench
from bench.cli import main
from bench.cli.report import report_dirs
from bench.studies import matrix
from bench.studies import plan as planner
from bench.studies.matrix import plan_runs

ROOT = Path(__file__).resolve().parents[1]
ONE = ("--controller", "smc", "--case", "line", "--disturbance", "none", "--duration", "1", "--no-recordings", "-q")


def _bench_cmd() -> list[str]:
    script = Path(sys.executable).with_name("bench")
    return [str(script)] if script.is_file() else [sys.executable, "-c", "import sys; from bench.cli import main; "
                                                   "sys.exit(main())"]


def _files(folder: Path) -> dict[str, bytes]:
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def _default_signals() -> None:
    """In the child before ``exec``: SIGINT and SIGTERM at their defaults. A test run started in the background
    of a shell without job control (``nohup ... &``) inherits SIGINT ignored, and ``bench`` rightly keeps an
    ignored Ctrl-C ignored: the interrupt tests would then see a finished run."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


def _interrupt(args: list[str], ready, cwd: Path, limit: float = 120.0, sig: int = signal.SIGINT,
               group: bool = True, started: list | None = None) -> tuple[int, str]:
    """Run ``bench ARGS``, wait (polling) until ``ready()``, send ``sig`` to its process group (Ctrl-C) or, not
    ``group``, to the main process alone (``kill PID``, a scheduler's SIGTERM); ``(status, stderr)``; the
    process's id is appended to ``started``."""
    proc = subprocess.Popen([*_bench_cmd(), *args], cwd=cwd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            text=True, start_new_session=True, preexec_fn=_default_signals)
    if started is not None:
        started.append(proc.pid)  # also its session id (start_new_session)
    t0 = time.monotonic()
    try:
        while not ready():
            if proc.poll() is not None:
                pytest.fail(f"bench {' '.join(args)} ended ({proc.returncode}) before the point to interrupt it at: "
                            f"{proc.stderr.read()}")
            if time.monotonic() - t0 > limit:
                pytest.fail(f"bench {' '.join(args)}: the point to interrupt it at not reached in {limit} s")
            time.sleep(0.02)
        (os.killpg if group else os.kill)(proc.pid, sig)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    return proc.returncode, err


def _one_interrupt_line(err: str) -> str:
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
    lines = [ln for ln in err.splitlines() if not ln.startswith(("warning:", "simulating", "sweep ", "leaderboard"))]
    assert len(lines) == 1 and lines[0].startswith("bench: interrupted"), err
    return lines[0]


def _staged(parent: Path, name: str, pattern: str):
    """A trace matching ``pattern`` in the staging folder of ``parent/name`` (the run is writing its results)."""
    return lambda: any(s.glob(pattern) for s in parent.glob(f".{name}.new-*"))


# ---------------------------------------------------------------------------
# item 2: reports beside their results
# ---------------------------------------------------------------------------
def test_the_report_goes_beside_the_results_unless_the_suite_writes_its_own(tmp_path, monkeypatch):
    quick = {"controllers": "smc", "cases": "line", "disturbances": "none", "duration": 1.0}
    monkeypatch.chdir(ROOT)  # the checkout: only the suites' own folders keep their committed reports
    assert plan_runs(all=True, out=tmp_path / "x", **quick).reports_dir == tmp_path / "x/reports"
    assert plan_runs(suite="remus", out=tmp_path / "y", **quick).reports_dir == tmp_path / "y/reports"
    assert plan_runs(suite="remus", out=tmp_path / "y", reports_dir=tmp_path / "r", **quick).reports_dir == \
        tmp_path / "r"
    assert plan_runs(all=True, **quick).reports_dir == Path("reports")  # `make bench`
    assert plan_runs(suite="remus", **quick).reports_dir == Path("reports/remus")
    assert plan_runs(suite="realistic", **quick).reports_dir == Path("reports/realistic")
    assert report_dirs(None, None) == (Path("datasets/runs"), Path("reports"))
    assert report_dirs(Path("build/runs"), None) == (Path("build/runs"), Path("build/runs/reports"))
    monkeypatch.chdir(tmp_path)  # outside the checkout the suite's folders are not the committed ones
    assert plan_runs(all=True, **quick).reports_dir == Path("datasets/runs/reports")
    monkeypatch.chdir(ROOT)
    monkeypatch.setattr(planner, "source_root", lambda: None)  # as from an installed wheel (the planner's module)
    assert plan_runs(all=True, **quick).reports_dir == Path("datasets/runs/reports")
    assert plan_runs(suite="remus", **quick).reports_dir == Path("datasets/runs-remus/reports")
    assert report_dirs(None, None) == (Path("datasets/runs"), Path("datasets/runs/reports"))


def test_the_readmes_example_and_bench_report_write_nothing_outside_the_results(tmp_path, monkeypatch):
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    monkeypatch.chdir(cwd)
    out = tmp_path / "mine"
    assert main(["run", "--all", "--out", str(out), *ONE]) == 0  # `bench run --all --controller my-law --out DIR`
    assert (out / "reports/README.md").is_file() and (out / "reports/metrics.md").is_file()
    assert list(cwd.iterdir()) == []
    page = (out / "reports/README.md").read_bytes()
    (out / "reports").rename(tmp_path / "first")
    assert main(["report", str(out)]) == 0
    assert (out / "reports/README.md").read_bytes() == page  # beside DIR, the same page
    assert list(cwd.iterdir()) == []
    assert main(["report", str(out), "--reports-dir", "here"]) == 0
    assert [p.name for p in cwd.iterdir()] == ["here"]  # where --reports-dir says


# ---------------------------------------------------------------------------
# item 5: interrupts
# ---------------------------------------------------------------------------
def test_ctrl_c_during_a_first_run_leaves_nothing_or_everything(tmp_path):
    new = tmp_path / "new"
    code, err = _interrupt(["run", "--all", "--controller", "smc", "--duration", "2", "--out", str(new),
                            "--reports-dir", str(tmp_path / "rep")], _staged(tmp_path, "new", "*/*/*/trace.parquet"),
                           tmp_path)
    assert code == 130
    line = _one_interrupt_line(err)
    assert not list(tmp_path.glob(".new.*")), "no staging folder or lock left"
    if new.exists():  # the interrupt came after the results were complete (during the report): all of them
        assert len(bench.load(new).runs) == 12 and "complete" in line
    else:
        assert f"nothing written to {new}" in line
        assert not (tmp_path / "rep").exists()


def test_ctrl_c_during_a_merge_keeps_the_old_folder_byte_for_byte(tmp_path):
    old = tmp_path / "old"
    assert main(["run", "--all", "--out", str(old), "--reports-dir", str(tmp_path / "rep"), *ONE[:-2]]) == 0
    before = _files(old)
    code, err = _interrupt(["run", "--all", "--controller", "smc", "--duration", "1", "--out", str(old),
                            "--reports-dir", str(tmp_path / "rep")],
                           _staged(tmp_path, "old", "smc/*/*/trace.parquet"), tmp_path)  # the first trace staged
    assert code == 130
    line = _one_interrupt_line(err)
    if "complete" in line:  # interrupted during the report: the folder holds the old run and the new ones
        assert len(bench.load(old).runs) == 12
    else:
        assert f"{old} is as it was before the run" in line
        assert _files(old) == before
        assert bench.load(old).runs == [("smc", "line", "none")]
    assert not list(tmp_path.glob(".old.*"))


def test_ctrl_c_in_a_sweep_is_one_line_and_130_with_its_workers(tmp_path):
    out = tmp_path / "sw"
    code, err = _interrupt(["sweep", "example", "--replicates", "10", "--chunk-size", "2",
                            "--workers", "2", "--out", str(out), "--no-report"],
                           lambda: any(out.glob("chunks/*/chunk-*.parquet")), tmp_path)
    assert code == 130
    assert "the same command resumes" in _one_interrupt_line(err)


def test_ctrl_c_in_the_leaderboard_is_one_line_and_130(tmp_path):
    out = tmp_path / "lb"
    code, err = _interrupt(["leaderboard", "--replicates", "3", "--workers", "2", "--out", str(out),
                            "--reports-dir", str(tmp_path / "rep")],
                           lambda: any(out.glob("*/chunks/*/chunk-*.parquet")), tmp_path)
    assert code == 130
    assert "the same command resumes" in _one_interrupt_line(err)
    assert not (tmp_path / "rep").exists()


def _session_members(sid: int) -> list[int]:
    """The processes of session ``sid`` (Linux ``/proc``: field 6 of ``stat``), the main process's workers."""
    pids = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:  # ended meanwhile
            continue
        if int(fields[3]) == sid and fields[0] != "Z":
            pids.append(int(stat.parent.name))
    return pids


@pytest.mark.skipif(not Path("/proc/self/stat").is_file(), reason="reads /proc")
def test_sigterm_to_the_main_process_stops_its_workers_too(tmp_path):
    """SIGTERM reaches the main process alone (Ctrl-C reaches the whole group): the command stops as on Ctrl-C,
    one line, 143, and leaves no worker computing (before, the main process died and its two workers ran on)."""
    out = tmp_path / "sw"
    code, err = _interrupt(["sweep", "example", "--replicates", "10", "--chunk-size", "2",
                            "--workers", "2", "--out", str(out), "--no-report"],
                           lambda: any(out.glob("chunks/*/chunk-*.parquet")), tmp_path, sig=signal.SIGTERM,
                           group=False, started=(started := []))
    assert code == 143, err
    lines = [ln for ln in err.splitlines() if not ln.startswith(("warning:", "sweep "))]
    assert len(lines) == 1 and lines[0].startswith("bench: terminated") and "Traceback" not in err, err
    assert "the same command resumes" in lines[0]
    # the session of the main process (start_new_session): nothing of it is left
    deadline = time.monotonic() + 10.0
    while _session_members(started[0]) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert _session_members(started[0]) == []


# ---------------------------------------------------------------------------
# item 6: folders that cannot be written, refused before anything runs
# ---------------------------------------------------------------------------
@pytest.fixture
def no_simulation(monkeypatch):
    def refuse(*a, **k):
        raise AssertionError("simulated before the folder was checked")

    monkeypatch.setattr(matrix, "run_plan", refuse)


def _one_error(capsys, *needles: str) -> str:
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and err.startswith("bench: error: ") and "Traceback" not in err, err
    for n in needles:
        assert n in err, err
    return err


def test_an_out_below_a_regular_file_is_refused_before_simulating(tmp_path, capsys, no_simulation):
    afile = tmp_path / "afile"
    afile.write_text("not a folder")
    assert main(["run", "--out", str(afile / "runs"), *ONE]) == 2
    _one_error(capsys, "option '--out'", str(afile / "runs"), "is a file")
    assert main(["run", "--all", "--out", str(tmp_path / "ok"), "--reports-dir", str(afile / "rep"), *ONE]) == 2
    _one_error(capsys, "option '--reports-dir'")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile"]  # nothing written


def test_unwritable_folders_are_refused_before_simulating(tmp_path, capsys, monkeypatch, no_simulation):
    assert main(["run", "--out", "/proc/auv-bench-h9/runs", *ONE]) == 2  # root may not create a folder in /proc
    _one_error(capsys, "option '--out'", "/proc")
    ro = tmp_path / "ro"
    ro.mkdir()
    real = os.access
    monkeypatch.setattr(os, "access", lambda p, mode, **k: False if Path(p) == ro else real(p, mode, **k))
    assert main(["run", "--out", str(ro / "runs"), *ONE]) == 2
    _one_error(capsys, "option '--out'", f"'{ro}': permission denied")
    assert main(["run", "--out", str(ro), *ONE]) == 2  # the folder itself
    _one_error(capsys, "option '--out'")
    assert list(ro.iterdir()) == []


def test_bench_report_into_an_unwritable_folder_is_one_line(tmp_path, capsys):
    out = tmp_path / "runs"
    assert main(["run", "--out", str(out), *ONE]) == 0
    (tmp_path / "afile").write_text("x")
    capsys.readouterr()
    assert main(["report", str(out), "--reports-dir", str(tmp_path / "afile/rep")]) == 2
    _one_error(capsys, "option '--reports-dir'")


def test_a_write_that_fails_after_the_check_is_one_line(tmp_path, capsys, monkeypatch):
    def read_only(*a, **k):
        raise OSError(errno.EROFS, "Read-only file system", str(tmp_path / "runs/metrics.csv"))

    monkeypatch.setattr(matrix, "write_results", read_only)
    assert main(["run", "--out", str(tmp_path / "runs"), *ONE]) == 2
    _one_error(capsys, "cannot write", "metrics.csv", "Read-only file system")
    assert not (tmp_path / "runs").exists()


# ---------------------------------------------------------------------------
# item 10: hints that name the command that works
# ---------------------------------------------------------------------------
def test_a_single_cell_into_a_suite_folder_is_told_to_add_the_suite(tmp_path, capsys):
    out = tmp_path / "runs"
    assert main(["run", "--all", "--out", str(out), "--reports-dir", str(tmp_path / "rep"), *ONE]) == 0
    capsys.readouterr()
    cell = ["--controller", "smc", "--case", "line", "--disturbance", "constant", "--duration", "1"]
    assert main(["run", *cell, "--out", str(out), "--no-recordings", "-q"]) == 2
    err = _one_error(capsys, "--suite paper")
    assert "use --clean" not in err and "use another --out, or --clean" not in err
    hinted = err.split("`")[1].split()  # the command the hint gives, which must work
    assert hinted[:2] == ["bench", "run"]
    assert main([*hinted[1:], "--duration", "1", "--no-recordings", "-q", "--reports-dir", str(tmp_path / "rep")]) == 0
    assert sorted(bench.load(out).runs) == [("smc", "line", "constant"), ("smc", "line", "none")]


def test_view_of_a_missing_recording_names_the_suite_that_holds_the_cell(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(ROOT)
    assert main(["view", "transit", "none", str(tmp_path / "nothing")]) == 2
    err = _one_error(capsys, "--suite remus")
    assert "--all" not in err
    assert main(["view", "line", "none", str(tmp_path / "nothing")]) == 2
    _one_error(capsys, "--suite paper")


def test_the_manifest_of_a_merge_lists_every_run(tmp_path):
    # the merge writes a staged copy (hard links) and swaps it in: the result is the folder a merge always made
    out = tmp_path / "runs"
    assert main(["run", "--out", str(out), *ONE]) == 0
    inode = (out / "smc/line/none/trace.parquet").stat().st_ino
    assert main(["run", "--out", str(out), *ONE[:4], "--disturbance", "constant", *ONE[6:]]) == 0
    rows = json.loads((out / "manifest.json").read_text())["runs"]
    assert sorted((r["case"], r["disturbance"]) for r in rows) == [("line", "constant"), ("line", "none")]
    assert (out / "smc/line/none/trace.parquet").stat().st_ino == inode  # the kept run's file, not a copy
    assert not list(tmp_path.glob(".runs.*"))
