"""Issue 20, items 1, 4, 7, 11, 12: a variant's gains file found from anywhere, broken plugins said, the web
viewer never orphaned, committed pages stable across patch releases and -q, and quiet normal runs."""

from __future__ import annotations

import json
import logging
import re
import os
import signal
import socket
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from bench import registry
from conftest import install_plugin_distribution

ROOT = Path(__file__).resolve().parents[1]
BENCH = [sys.executable, "-m", "bench.cli"]


def _env(tmp_path: Path, **extra: str) -> dict[str, str]:
    env = dict(os.environ, HOME=str(tmp_path / "home"), PYTHONPATH=str(ROOT), **extra)
    env.pop("DISPLAY", None)
    env.pop("WAYLAND_DISPLAY", None)
    return env


# item 1 -------------------------------------------------------------------------------------------------------
def test_the_shipped_variant_gains_resolve_outside_the_checkout(tmp_path, monkeypatch):
    from bench.scenarios.gains import load_gains
    from bench.studies.leaderboard import load_leaderboard

    monkeypatch.chdir(tmp_path)  # no datasets/ or reports/ here
    (tmp_path / "shipped.toml").write_text('suites = ["paper"]\ncontrollers = ["smc@tuned"]\n[variants]\n'
                                           '"smc@tuned" = "datasets/gains/smc-tuned-offset-line.toml"\n')
    lb = load_leaderboard(tmp_path / "shipped.toml")  # a data-folder path, as a shipped file names one
    v = lb.sweeps[0].variant("smc@tuned")
    assert Path(v.gains_file).is_file() and "reports" not in Path(v.gains_file).parts
    # the shipped copy holds the tuning report's gains
    assert load_gains(v.gains_file) == load_gains(ROOT / "reports/tune/smc-offset-line.toml")
    # a leaderboard file elsewhere may name a gains file beside it
    (tmp_path / "lb").mkdir()
    (tmp_path / "lb/mine.toml").write_text((ROOT / "reports/tune/smc-offset-line.toml").read_text())
    (tmp_path / "lb/lb.toml").write_text(textwrap.dedent('''
        suites = ["paper"]
        controllers = ["smc@mine"]
        [variants]
        "smc@mine" = "mine.toml"
    '''))
    monkeypatch.chdir(tmp_path / "home" if (tmp_path / "home").mkdir() is None else tmp_path)
    v = load_leaderboard(tmp_path / "lb/lb.toml").sweeps[0].variant("smc@mine")
    assert Path(v.gains_file).resolve() == (tmp_path / "lb/mine.toml").resolve()


# item 4 -------------------------------------------------------------------------------------------------------
@pytest.fixture
def one_broken_plugin(tmp_path, monkeypatch):
    """The controllers' registry holding only a distribution's two entry points: a law, and one that fails."""
    return install_plugin_distribution(tmp_path, monkeypatch, "h11_laws", '''
        from bench.controllers.smc import PaperSMC

        class GoodLaw(PaperSMC):
            """A law that loads."""
            description = ""
    ''', "h11-laws", "auv_bench.h11_controllers", """
        good-law = h11_laws:GoodLaw
        bad-law = h11_laws_missing:Law
    """)


def test_a_run_over_every_law_says_which_plugin_failed(one_broken_plugin, tmp_path, capsys):
    from bench.cli import main

    out, rep, suite = tmp_path / "runs", tmp_path / "reports", tmp_path / "every-law.toml"
    suite.write_text('controllers = []\ncases = ["line"]\ndisturbances = ["none"]\n')  # [] = every registered
    assert main(["run", "--suite", str(suite), "--duration", "0.5", "--no-recordings", "-q", "--out", str(out),
                 "--reports-dir", str(rep)]) == 0
    cap = capsys.readouterr()
    said = [line for line in cap.err.splitlines() if "bad-law" in line]
    assert len(said) == 1 and "from distribution 'h11-laws' failed to load: ModuleNotFoundError" in said[0]
    assert "bad-law" not in cap.out and re.search(r"^1 runs? in ", cap.out, re.M)  # the summary line
    manifest = json.loads((out / "manifest.json").read_text())
    assert len(manifest["broken_plugins"]) == 1 and "bad-law" in manifest["broken_plugins"][0]
    page = (rep / "README.md").read_text()
    lines = [line for line in page.splitlines() if "bad-law" in line]
    assert len(lines) == 1 and "h11-laws" in lines[0]


def test_no_broken_plugin_no_key_in_the_manifest(tmp_path, monkeypatch):
    from bench.logs.manifest import build_manifest

    monkeypatch.setattr(registry, "broken_plugins", lambda: [])
    assert "broken_plugins" not in build_manifest(tmp_path, [], git={})


# item 7 -------------------------------------------------------------------------------------------------------
FAKE_VIEWER = '''#!{python}
import socket, sys, time
args = sys.argv[1:]
port = int(args[args.index("--web-viewer-port") + 1])
s = socket.socket(); s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1); s.bind(("127.0.0.1", port)); s.listen()
open({pidfile!r}, "w").write(str(__import__("os").getpid()))
time.sleep(60)
'''


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    with open(f"/proc/{pid}/stat") as f:  # a zombie is gone
        return f.read().split(")")[-1].split()[0] != "Z"


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="signals and /proc: Linux")
def test_the_web_viewer_dies_with_bench_and_a_busy_port_is_one_line(tmp_path):
    from bench.logs.recordings import recording_path

    rrd = recording_path(tmp_path / "runs", "line", "none")
    rrd.parent.mkdir(parents=True)
    rrd.write_bytes(b"")
    pidfile = tmp_path / "viewer.pid"
    fake = tmp_path / "rerun"
    fake.write_text(FAKE_VIEWER.format(python=sys.executable, pidfile=str(pidfile)))
    fake.chmod(0o755)
    web, grpc = _free_port(), _free_port()
    cmd = [*BENCH, "view", "line", "none", str(tmp_path / "runs"), "--web", "--web-port", str(web),
           "--grpc-port", str(grpc)]
    env = _env(tmp_path, RERUN_CLI_PATH=str(fake))
    bench = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 30
        while not pidfile.is_file() or not pidfile.read_text():
            assert bench.poll() is None and time.monotonic() < deadline, bench.communicate(timeout=5)
            time.sleep(0.05)
        viewer = int(pidfile.read_text())
        bench.send_signal(signal.SIGTERM)
        assert bench.wait(timeout=10) == 128 + signal.SIGTERM
        deadline = time.monotonic() + 10
        while _alive(viewer) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not _alive(viewer), "the viewer outlived bench"
    finally:
        if bench.poll() is None:
            bench.kill()
            bench.wait()
    # a port taken by another server: one line naming it, exit 2, no "serving" line
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", web))
        busy.listen()
        done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=30)
    assert done.returncode == 2 and "serving" not in done.stdout
    assert done.stderr.count("\n") == 1 and f"port {web} on 127.0.0.1 is in use" in done.stderr


# item 12 ------------------------------------------------------------------------------------------------------
def test_a_path_figure_with_a_run_that_leaves_the_view_logs_nothing(caplog, tmp_path):
    import numpy as np

    from bench.report.figures import Run, path_figure

    t = np.linspace(0.0, 10.0, 101)
    line = {"t": t, "x_d": t, "y_d": 0 * t}
    near = Run("near", "line", "none", "ok", "", 10.0, 10.0, {**line, "x": t, "y": 0.1 * np.sin(t)})
    far = Run("far", "line", "none", "diverged", "", 10.0, 10.0, {**line, "x": t, "y": 50.0 * t})
    with caplog.at_level(logging.WARNING):
        fig = path_figure([near, far])
        fig.savefig(tmp_path / "path.png", dpi=30)  # the aspect is applied when drawn
    ax = fig.axes[0]
    assert ax.get_ylim()[1] < 100  # the view kept on the reference: the far run leaves it
    assert not [r for r in caplog.records if "Ignoring fixed" in r.getMessage()]


# item 11 ------------------------------------------------------------------------------------------------------
def test_the_reports_copy_of_the_manifest_ignores_patch_releases_and_quiet(tmp_path, monkeypatch):
    import bench.logs.manifest as manifest

    def copy(tqdm: str, python: str, *argv: str) -> dict:
        monkeypatch.setattr(manifest, "package_versions", lambda: {"numpy": "2.4.6", "tqdm": tqdm})
        monkeypatch.setattr(manifest.platform, "python_version", lambda: python)
        return manifest.stable_manifest(manifest.build_manifest(tmp_path, [], argv=["bench", "run", *argv], git={}))

    a = copy("4.70.1", "3.11.7", "--suite", "remus")
    b = copy("4.70.2", "3.11.9", "--suite", "remus", "-q")
    assert a == b and a["packages"] == {"numpy": "2.4", "tqdm": "4.70"} and a["python"]["version"] == "3.11"
    assert a["command"]["line"] == "bench run --suite remus"
    assert copy("4.71.0", "3.11.7", "--suite", "remus") != a  # a minor release is recorded
    full = manifest.build_manifest(tmp_path, [], argv=["bench", "run", "-q"], git={})
    assert full["command"]["line"] == "bench run -q"  # the folder's own manifest keeps everything


def test_long_commands_say_where_they_are_on_a_pipe(capsys, monkeypatch):
    from bench.studies.sweep import PipeProgress

    p = PipeProgress("sweep x", 10, 2, on=True, every=3600.0)
    for _ in range(8):
        p.update(1)
    assert capsys.readouterr().err == ""  # within the minute: not a line per run
    p = PipeProgress("sweep x", 10, on=True, every=0.0)
    p.update(4)
    p.update(6)  # done: the summary line says the rest
    assert capsys.readouterr().err.splitlines() == ["sweep x: 4 of 10 runs, 0 s"]
    PipeProgress("sweep x", 10, on=False).update(4)  # -q
    assert capsys.readouterr().err == ""


def test_console_lines_name_shipped_files_without_an_absolute_path(tmp_path, monkeypatch):
    from bench.scenarios.tables import data_dir
    from bench.studies.matrix import _shown

    monkeypatch.chdir(tmp_path)
    assert _shown(data_dir() / "suites" / "remus.toml") == "datasets/suites/remus.toml"
    assert _shown(tmp_path / "a" / "b.toml") == "a/b.toml"


def test_the_paper_circle_warning_is_stated_once_on_the_page_not_on_the_console(tmp_path, capsys):
    from bench.cli import main

    suite = tmp_path / "circle.toml"
    suite.write_text('controllers = ["smc", "lqr"]\ncases = ["circle"]\ndisturbances = ["none", "constant"]\n')
    out, rep = tmp_path / "runs", tmp_path / "reports"
    common = ["--duration", "0.5", "--no-recordings", "-q"]
    assert main(["run", "--suite", str(suite), *common, "--out", str(out), "--reports-dir", str(rep)]) == 0
    assert "min_turn_radius" not in capsys.readouterr().err
    page = (rep / "README.md").read_text()
    assert page.count("min_turn_radius") == 1  # four runs, one statement
    # a single cell writes no page: the warning stays on the console
    assert main(["run", "--case", "circle", *common, "--out", str(tmp_path / "cell")]) == 0
    assert capsys.readouterr().err.count("min_turn_radius") == 1


def test_a_library_warning_is_one_line_on_the_bench_console(tmp_path):
    script = textwrap.dedent('''
        import sys, warnings
        import bench.cli as cli
        cli._main = lambda argv: warnings.warn("smc: kernel does not compile with numba (TypingError: x); "
                                               "running on the numpy engine", RuntimeWarning) or 0
        sys.argv = ["bench", "run"]
        sys.exit(cli.main())
    ''')
    done = subprocess.run([sys.executable, "-c", script], env=_env(tmp_path), capture_output=True, text=True,
                          timeout=60)
    assert done.returncode == 0
    assert done.stderr.splitlines() == ["bench: warning: smc: kernel does not compile with numba (TypingError: x); "
                                        "running on the numpy engine"]


def _warn_in_worker() -> int:
    import warnings

    warnings.warn("smc: kernel does not compile with numba (TypingError: x); running on the numpy engine",
                  RuntimeWarning)
    return 1


def test_a_warning_in_a_sweep_worker_is_one_line_too(capfd):
    from bench.studies.sweep import executor_for

    pool = executor_for("local", workers=2).pool()  # the processes a sweep's chunks run in
    try:
        assert pool.submit(_warn_in_worker).result(timeout=120) == 1
    finally:
        pool.shutdown(wait=True)
    lines = [ln for ln in capfd.readouterr().err.splitlines() if ln.strip()]
    assert lines == ["bench: warning: smc: kernel does not compile with numba (TypingError: x); "
                     "running on the numpy engine"]


def test_a_sweep_page_names_its_command_without_an_absolute_path(tmp_path, monkeypatch):
    from bench.scenarios.tables import data_dir
    from bench.studies.sweep import _command

    monkeypatch.chdir(tmp_path)  # `bench sweep example` and `bench sweep /abs/.../example.toml` write the same page
    assert _command(str(data_dir() / "sweeps" / "example.toml")) == "bench sweep example"
    assert _command(str(tmp_path / "mine" / "s.toml")) == "bench sweep mine/s.toml"
    assert _command("/elsewhere/s.toml") == "bench sweep s.toml"
