"""Scenarios as data: the paper's cases and disturbances, and one-line errors on bad input."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from bench import registry
from bench.cli import main
from bench.scenarios import ScenarioError, SimSettings, load_case, load_scenario


@pytest.mark.parametrize("case, xd, yd", [
    ("line", lambda t: t, lambda t: t),
    ("offset-line", lambda t: t + 5, lambda t: 2 + 0 * t),
    ("circle", np.cos, np.sin),
])
def test_reference_matches_the_paper_and_its_derivatives_are_analytic(case, xd, yd):
    c = registry.cases.get(case)
    t = np.linspace(0, 30, 301)
    ref = c.evaluate(t)
    assert ref.shape == (4, 2, 301)
    np.testing.assert_allclose(ref[0, 0], xd(t), atol=1e-12)
    np.testing.assert_allclose(ref[0, 1], yd(t), atol=1e-12)
    # each derivative is the derivative of the one before (central differences, h = 1e-5)
    h = 1e-5
    for k in range(1, 4):
        numeric = (c.evaluate(t + h)[k - 1] - c.evaluate(t - h)[k - 1]) / (2 * h)
        np.testing.assert_allclose(ref[k], numeric, atol=1e-6)
    assert c.duration == 30.0 and c.initial_state == (0.0,) * 6


@pytest.mark.parametrize("name, t, d1, d2", [
    ("none", 3.0, 0.0, 0.0),
    ("constant", 3.0, 0.2, 0.15),
    ("sinusoidal", 2.0, 0.15 * math.cos(2.0), 0.2 * math.sin(2.0)),
    ("pulse", 4.999, 0.0, 0.0),
    ("pulse", 5.0, 0.5, 2.0),
    ("pulse", 5.999, 0.5, 2.0),
    ("pulse", 6.0, 0.0, 0.0),
])
def test_disturbances_are_eqs_37_to_39(name, t, d1, d2):
    np.testing.assert_allclose(registry.disturbances.get(name).evaluate(t), [d1, d2], atol=1e-15)


BAD_SCENARIOS = [
    ("[simulation]\ndtt = 0.001\n", r"unknown key 'simulation.dtt', expected one of: .*dt"),
    ("[simulation]\ndt = nan\n", r"field 'simulation.dt': found nan, expected a finite number \(s\)"),
    ("[simulation]\nduration = -1.0\n", r"field 'simulation.duration': found -1.0, expected a positive number \(s\)"),
    ("[simulation]\ndt = 0.001\ncontrol_period = 0.0015\n",
     r"field 'simulation.control_period': found 0.0015, expected a multiple of dt = 0.001 s"),
    ("case = 3\n", r"field 'case': found 3, expected a registered name"),
    ("colour = 'red'\n", r"unknown key 'colour'"),
]


@pytest.mark.parametrize("text, message", BAD_SCENARIOS)
def test_bad_scenario_file_is_one_line_exit_2_nothing_written(tmp_path, capsys, text, message):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    out = tmp_path / "runs"
    code = main(["run", "--case", "line", "--scenario", str(path), "--out", str(out), "-q"])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert len(err.splitlines()) == 1
    assert err.startswith(f"bench: error: {path}: ")
    assert __import__("re").search(message, err), err
    assert not out.exists()


BAD_CASES = [
    ("id = 'x'\n[reference]\nkind = 'line'\nvx = nan\n", r"field 'reference.vx': found nan, expected a finite"),
    ("id = 'x'\nduration = -3.0\n[reference]\nkind = 'line'\n", r"field 'duration': found -3.0, expected a positive"),
    ("id = 'x'\nspeed = 1\n[reference]\nkind = 'line'\n", r"unknown key 'speed'"),
    ("id = 'x'\n[reference]\nkind = 'spiral'\n", r"field 'reference.kind': found 'spiral', expected one of: line, circle"),
    ("id = 'x'\n[reference]\nkind = 'circle'\nradius = 0.0\n", r"field 'reference.radius': found 0.0, expected a positive"),
]


@pytest.mark.parametrize("text, message", BAD_CASES)
def test_bad_case_file(tmp_path, capsys, text, message):
    path = tmp_path / "case.toml"
    path.write_text(text)
    out = tmp_path / "runs"
    assert main(["run", "--case", str(path), "--out", str(out), "-q"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(path) in err
    assert __import__("re").search(message, err), err
    assert not out.exists()


def test_bad_options_and_names(tmp_path, capsys):
    out = tmp_path / "runs"
    assert main(["run", "--case", "line", "--dt", "-1", "--out", str(out)]) == 2
    assert "option '--dt': found -1.0, expected a positive number" in capsys.readouterr().err
    assert main(["run", "--case", "lin", "--out", str(out)]) == 2
    assert "unknown case 'lin'; did you mean 'line'?" in capsys.readouterr().err
    assert main(["run", "--case", "line", "--controller", "smc-ashrafuon", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "unknown controller 'smc-ashrafuon'" in err
    assert not out.exists()


def test_console_script_exits_2(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("[simulation]\nduration = -1.0\n")
    bench = Path(sys.executable).with_name("bench")
    proc = subprocess.run([str(bench), "run", "--case", "line", "--scenario", str(path), "--out", str(tmp_path / "o")],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "expected a positive number" in proc.stderr
    assert not (tmp_path / "o").exists()


def test_good_scenario_file_and_settings():
    s = SimSettings(dt=0.0005, control_period=0.001, log_rate=50)
    assert (s.substeps, s.log_every) == (2, 20)
    with pytest.raises(ScenarioError, match="log_rate"):
        SimSettings(log_rate=300)
    case = load_case(Path(__file__).parents[1] / "datasets" / "cases" / "circle.toml")
    assert case.id == "circle" and case.reference.radius == 1.0


def test_scenario_file_names_case_and_disturbance(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text("case = 'circle'\ndisturbance = 'pulse'\n[simulation]\nduration = 2.0\nlog_rate = 50\n")
    sc = load_scenario(path)
    assert (sc.case, sc.disturbance, sc.simulation.duration, sc.simulation.log_rate) == ("circle", "pulse", 2.0, 50.0)
