"""Issue 20, items 3, 8, 9 and 13: manoeuvres within the plant's limits, no zero-length run, `bench check` telling
missing runs from failed claims, and figures and text that say what is true."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest

import bench
from bench.cli import main
from bench.errors import InputError
from bench.scenarios.operation import load_actuators
from bench.scenarios.tables import data_dir

PLANT = "remus-prestero"
QUICK = ["--no-recordings", "-q"]


def one_line_error(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert err.startswith("bench: error: ") and len(err.splitlines()) == 1, err
    return err


def limits() -> tuple[float, float]:
    """The preset's thrust (N) and rudder (deg) limits, read from its file (not from the code under test)."""
    act = load_actuators(data_dir() / "actuators" / f"{PLANT}.toml")
    return act.tau_u_max, math.degrees(act.tau_r_max)


# ---------------------------------------------------------------------------
# item 3: bench manoeuvre refuses values beyond the plant's limits
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("kind, option, value", [
    ("turning-circle", "--rudder", "20"), ("turning-circle", "--rudder", "30"), ("pull-out", "--rudder", "-60"),
    ("turning-circle", "--thrust", "15"), ("zigzag", "--thrust", "1000"),
])
def test_manoeuvre_beyond_the_limits_is_refused(kind, option, value, tmp_path, capsys):
    thrust_max, rudder_max = limits()
    assert main(["manoeuvre", kind, "--plant", PLANT, option, value, "--reports-dir", str(tmp_path / "m")]) == 2
    err = one_line_error(capsys)
    limit = rudder_max if option == "--rudder" else thrust_max
    assert f"option '{option}'" in err and f"found {float(value)!r}" in err and "limit" in err and PLANT in err
    assert re.search(rf"at most {limit:.4g} (deg|N)", err), err
    assert not (tmp_path / "m").exists() and capsys.readouterr().out == ""


def test_manoeuvre_at_the_limits_runs_at_them(tmp_path, capsys):
    """At the limits nothing is clipped: the rudder applied and the thrust are those of the header."""
    from bench.studies.manoeuvre import run_manoeuvre, straight_speed, _plant_and_actuators

    thrust_max, rudder_max = limits()
    res = run_manoeuvre("turning-circle", PLANT, rudder=-rudder_max, thrust=thrust_max)
    tr = res.run.trace
    assert np.degrees(np.abs(tr["delta_r"][-100:])).min() == pytest.approx(rudder_max, rel=1e-6)
    assert np.asarray(tr["thrust"]) == pytest.approx(thrust_max)
    plant, _, _ = _plant_and_actuators(PLANT)
    u0 = straight_speed(plant, plant.params(None), thrust_max)
    assert res.figures["approach_speed"] == pytest.approx(u0) and res.figures["steady_speed"] < u0
    assert res.lines()[0].endswith(f"rudder {-rudder_max:g} deg, thrust {thrust_max:g} N")
    # the radius at the limit differs from the one just inside it: the limit was not a clip of a larger value
    inside = run_manoeuvre("turning-circle", PLANT, rudder=rudder_max - 5.0, thrust=thrust_max)
    assert inside.figures["steady_radius"] > 1.05 * res.figures["steady_radius"]


# ---------------------------------------------------------------------------
# item 8: a run shorter than one control period is refused (CLI and API alike)
# ---------------------------------------------------------------------------
def test_a_zero_length_run_is_refused(tmp_path, capsys):
    out = tmp_path / "o"
    assert main(["run", "--case", "line", "--duration", "1e-9", "--out", str(out), *QUICK]) == 2
    err = one_line_error(capsys)
    assert "duration" in err and "1e-09" in err and "at least one control period (0.001 s)" in err
    assert not out.exists() and not list(tmp_path.iterdir())
    with pytest.raises(InputError) as info:
        bench.run("smc", "line", "none", duration=1e-9)
    assert err == f"bench: error: {info.value}"
    with pytest.raises(InputError, match=r"at least one control period \(0.05 s\)"):
        bench.run("smc", "line", "none", duration=0.04, control_period=0.05)
    one = bench.run("smc", "line", "none", duration=0.001)  # exactly one control period runs
    assert one.status == "ok" and one.t_end == pytest.approx(0.001)


# ---------------------------------------------------------------------------
# item 9: bench check tells missing runs from failed claims
# ---------------------------------------------------------------------------
def test_check_on_a_partial_folder_names_the_missing_runs_and_exits_3(tmp_path, capsys):
    out = tmp_path / "runs"
    assert main(["run", "--controller", "lqr", "--case", "line", "--duration", "1", "--out", str(out), *QUICK,
                 "--reports-dir", str(tmp_path / "rep")]) == 0
    capsys.readouterr()
    assert main(["check", str(out)]) == 3
    text = capsys.readouterr().out
    summary = text.strip().splitlines()[-1]
    assert "0/10 claims hold" in summary and "10 not judged" in summary and "missing" in summary
    assert "smc/line/none" in summary and "smc-ashrafiuon/offset-line/none" in summary
    assert "FAIL" not in text and text.count("not judged") >= 10


def test_check_exits_1_when_a_claim_fails_on_the_runs_it_covers(tmp_path, capsys):
    out = tmp_path / "runs"
    assert main(["run", "--case", "line", "--duration", "2", "--out", str(out), *QUICK,
                 "--reports-dir", str(tmp_path / "rep")]) == 0  # 2 s: the line is not yet tracked
    capsys.readouterr()
    assert main(["check", str(out)]) == 1
    text = capsys.readouterr().out
    assert re.search(r"line-tracked .* FAIL", text) and "not judged" in text
    assert re.search(r"\d+/10 claims hold, \d+ fails?, \d+ not judged", text)


def test_check_help_documents_the_exit_statuses(capsys):
    with pytest.raises(SystemExit):
        main(["check", "--help"])
    help_text = " ".join(capsys.readouterr().out.split())
    assert "1 a claim fails" in help_text and "3 none fails but runs a claim covers are missing" in help_text
    robustness = (Path(__file__).resolve().parents[1] / "docs" / "robustness.md").read_text()
    assert "exits 3" in robustness


# ---------------------------------------------------------------------------
# item 13: figures and text
# ---------------------------------------------------------------------------
def _extent(artist, renderer):
    return artist.get_window_extent(renderer)


def test_manoeuvre_figure_keeps_the_track_clear_and_the_heading_wrapped():
    from bench.studies.manoeuvre import figure, pull_out, turning_circle

    tc = turning_circle(PLANT, 15.0, duration=60.0)
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    fig = figure(tc)
    FigureCanvasAgg(fig)  # as save_figure draws it
    fig.canvas.draw()  # tight_layout done; measure in pixels
    renderer = fig.canvas.get_renderer()
    track = fig.axes[0]
    boxes = [t for ax in fig.axes for t in ax.texts if "steady_radius" in t.get_text()]
    assert len(boxes) == 1 and boxes[0].axes is not track
    assert not _extent(boxes[0], renderer).overlaps(track.get_window_extent(renderer))
    heading = next(line for ax in fig.axes for line in ax.lines if "heading" in line.get_label())
    y = np.asarray(heading.get_ydata(), dtype=float)
    assert np.nanmax(np.abs(y)) <= 180.0 and np.degrees(np.abs(tc.run.trace["psi"][-1])) > 360.0
    # the turn rates of both manoeuvres are magnitudes, in the direction of the turn
    po = pull_out(PLANT, 15.0, release=20.0, duration=40.0)
    r = np.asarray(po.run.trace["r"])
    k = int(np.searchsorted(po.run.trace["t"], 20.0)) - 1
    assert tc.figures["steady_turn_rate"] > 0 and po.figures["turn_rate_before"] > 0
    assert po.figures["turn_rate_before"] == pytest.approx(math.degrees(abs(r[k])))
    assert math.copysign(1.0, po.figures["residual_turn_rate"]) == math.copysign(1.0, r[-1] * r[k])


def _path_run(case_title: str):
    from bench.report.figures import Run

    t = np.linspace(0.0, 10.0, 101)
    cols = {"t": t, "x": np.cos(t), "y": np.sin(t), "x_d": np.cos(t), "y_d": np.sin(t), "psi": t,
            "u": np.ones_like(t), "v": 0 * t, "r": np.ones_like(t)}
    return Run("smc", "figure-eight", "current-varying", "ok", "", 10.0, 10.0, cols, case_title,
               "Current 0.3 +- 0.1 m/s east, Gauss-Markov (30 s)")


def test_a_long_subtitle_is_wrapped_inside_the_figure_and_a_short_one_keeps_the_margins():
    from bench.report.figures import MARGINS, build_figure

    fig = build_figure("path", [_path_run("Figure eight: Lissajous x = 40 sin(0.0375 t), y = 20 sin(0.075 t), one "
                                          "lap")])
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    title = fig.texts[0]  # the suptitle
    box = _extent(title, renderer)
    width, height = fig.canvas.get_width_height()
    assert box.x0 >= 0 and box.x1 <= width and box.y1 <= height, (box, width)
    assert box.y0 > fig.axes[0].get_window_extent(renderer).y1  # above the axes, not over them
    assert title.get_text().count("\n") >= 2
    short = build_figure("path", [_path_run("Case I: line")])
    assert short.subplotpars.top == pytest.approx(1 - MARGINS["top"] / short.get_figheight())


def test_page_counts_in_the_singular_and_opens_with_a_sentence_true_of_its_suite(tmp_path):
    from bench.analysis.table import metrics_table
    from bench.logs.results import load_runs
    from bench.report.page import readme_markdown

    out = tmp_path / "runs"
    assert main(["run", "--case", "line", "--duration", "1", "--out", str(out), *QUICK,
                 "--reports-dir", str(tmp_path / "rep")]) == 0
    pairs = load_runs(out)
    summaries = [s for _, s in pairs]
    page = readme_markdown(out, tmp_path / "rep", summaries, metrics_table(pairs), [], {})
    assert "1 run: 1 controller x 1 case x 1 disturbance" in page and "1 runs" not in page
    assert "the paper's claims checked" not in page and "The paper's figures regenerated" not in page
    assert "none of the paper's claims applies" in page
    from bench.analysis.claims import judge_claims

    fig = tmp_path / "rep" / "line_none_path.png"
    fig.parent.mkdir(exist_ok=True)
    fig.write_bytes(b"")
    page = readme_markdown(out, tmp_path / "rep", summaries, metrics_table(pairs), judge_claims(pairs),
                           {("line", "none"): {"path": fig}})
    assert "The paper's figures regenerated" in page and "the paper's claims checked" in page
    assert re.search(r"\d+ of 10 claims hold on this results folder; \d+ are not judged", page)


def test_no_mission_cites_an_issue_number():
    from bench import registry

    for name in registry.cases.names():
        paper = registry.cases.get(name).paper
        assert not re.search(r"issue \d+", paper), (name, paper)


def test_api_errors_name_keywords_and_an_unknown_keyword_is_one_line():
    with pytest.raises(InputError) as info:
        bench.run("smc", "line", duration=-1.0)
    assert "keyword 'duration'" in str(info.value) and "--" not in str(info.value)
    with pytest.raises(InputError) as info:
        bench.run("smc", "line", duraton=3)
    msg = str(info.value)
    assert "\n" not in msg and "'duraton'" in msg and "did you mean 'duration'" in msg
    assert all(k in msg for k in ("controller", "case", "control_period", "max_memory"))
    with pytest.raises(InputError, match="bench.run_matrix: unknown keyword 'foo'"):
        bench.run_matrix(foo=1)


def test_readme_names_the_type_bench_run_returns():
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    line = next(x for x in readme.splitlines() if x.startswith("run = bench.run("))
    returned = type(bench.run("smc", "line", "none", duration=0.01))
    assert f"bench.{returned.__name__} " in line and getattr(bench, returned.__name__) is returned
    assert "RunResult" not in line
