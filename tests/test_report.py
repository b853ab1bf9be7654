"""The report: figures, the results page and their links, on a small results folder.

The folder is built here from short runs (2 s): ``smc`` and ``smc-ashrafiuon``
(eq 7), which is singular at ``t = 0`` on the circle (``b = 0`` in eq (23) from rest), so the folder always holds a run
that stopped early. Plotted data are checked on the Figure objects (line
data), not on pixels; the PNG files by their header.
"""

from __future__ import annotations

import dataclasses
import io
import re
import struct
from pathlib import Path

import numpy as np
import pytest

from bench import registry
from bench.cli import main
from bench.report.figures import (FIGURE_SIZES, KINDS, SUMMARY_NAME, Run, build_figure, cell_figure_name, control_scale,
                           figure_pixels, group_cells, paper_figure, render_cell, runs_from_pairs, save_figure,
                           summary_figure, write_figures)
from bench.sim.harness import simulate_batch
from bench.report.tables import metrics_markdown
from bench.report.page import readme_markdown
from bench.analysis.table import metrics_table
from bench.logs.results import load_runs
from bench.scenarios import SimSettings
from bench.logs.traces import read_trace, stored_pair, write_trace
from bench.controllers.baselines import AshrafiuonSMC
from bench.controllers.smc import PaperSMC

CASES = ("line", "offset-line", "circle")
DISTURBANCES = ("none", "constant")
DURATION = 2.0  # s: short runs; the figures do not care
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def folders(tmp_path_factory):
    """``(runs_dir, reports_dir)`` after ``bench report`` on a small results folder with a manifest."""
    root = tmp_path_factory.mktemp("report")
    runs_dir, reports_dir = root / "runs", root / "reports"
    cells = [(c, d) for c in CASES for d in DISTURBANCES]
    cases = [registry.cases.get(c) for c, _ in cells]
    dists = [registry.disturbances.get(d) for _, d in cells]
    for ctrl in (PaperSMC(), AshrafiuonSMC()):
        for result in simulate_batch(ctrl, cases, dists, settings=SimSettings(duration=DURATION)):
            write_trace(result, runs_dir, ctrl.signal_units)
    (runs_dir / "manifest.json").write_text('{"command": "test", "runs": 12}\n')
    assert main(["report", str(runs_dir), "--reports-dir", str(reports_dir)]) == 0
    return runs_dir, reports_dir


@pytest.fixture(scope="module")
def runs(folders):
    return runs_from_pairs(load_runs(folders[0]))


def _png_size(path: Path) -> tuple[int, int]:
    """``(width, height)`` from a PNG's signature and IHDR chunk; fails on anything else."""
    head = path.read_bytes()[:24]
    assert head[:8] == PNG_SIGNATURE, f"{path.name}: not a PNG"
    assert head[12:16] == b"IHDR", f"{path.name}: no IHDR chunk first"
    return struct.unpack(">II", head[16:24])


def _line(fig, gid: str):
    hits = [ln for ax in fig.axes for ln in ax.get_lines() if ln.get_gid() == gid]
    assert len(hits) == 1, f"expected one line with gid {gid!r}, found {len(hits)}"
    return hits[0]


# ---------------------------------------------------------------------------
# the files
# ---------------------------------------------------------------------------
def test_every_figure_exists_as_png_of_the_stated_size(folders, runs):
    _, reports = folders
    figures = reports / "figures"
    expected = {cell_figure_name(c, d, k): k for c in CASES for d in DISTURBANCES for k in KINDS}
    expected[SUMMARY_NAME] = "summary"
    assert {p.name for p in figures.glob("*.png")} == set(expected)
    for name, kind in expected.items():
        assert _png_size(figures / name) == figure_pixels(kind), name
    assert figure_pixels("path") == (round(FIGURE_SIZES["path"][0] * 100), round(FIGURE_SIZES["path"][1] * 100))
    assert sum(p.stat().st_size for p in reports.rglob("*")) < 10e6


def test_metrics_md_unchanged_by_the_figures(folders):
    runs_dir, reports = folders
    assert (reports / "metrics.md").read_text() == metrics_markdown(metrics_table(load_runs(runs_dir)))


def test_figures_are_deterministic_whatever_the_process(folders, runs, tmp_path):
    """Two cells rendered by a pool of 2 processes, one again in this process: the bytes of ``bench report``."""
    _, reports = folders
    two = [r for r in runs if r.case == "offset-line"]
    out = write_figures(two, tmp_path / "pool", workers=2)
    assert set(out["cells"]) == {("offset-line", "none"), ("offset-line", "constant")}
    cell = group_cells(runs)[("offset-line", "constant")]
    for path in [*render_cell(cell, tmp_path / "here"), *out["cells"][("offset-line", "none")].values()]:
        assert path.read_bytes() == (reports / "figures" / path.name).read_bytes(), path.name
    fig = build_figure("controls", cell)
    a, b = io.BytesIO(), io.BytesIO()
    fig.savefig(a, format="png", metadata={"Software": None})
    build_figure("controls", cell).savefig(b, format="png", metadata={"Software": None})
    assert a.getvalue() == b.getvalue()
    assert b"Software" not in a.getvalue() and b"tIME" not in a.getvalue()


def test_reused_figures_draw_each_cell_as_a_fresh_figure_would(runs, tmp_path):
    """render_cell reuses one figure per kind: after odd cells (symlog, far off, a law missing signals, a run
    cut short, another duration) each PNG still has the bytes of a figure built afresh."""
    cell = group_cells(runs)[("line", "none")]
    base = cell[0]
    cols = dict(base.columns)
    cols["tau_r"] = cols["tau_r"] + 1e6 * (np.abs(cols["t"] - 1.0) < 0.02)
    wild = [*cell, dataclasses.replace(base, controller="wild", columns=cols)]
    cols = dict(base.columns)
    cols["x"] = cols["x"] + 50.0 * cols["t"] / cols["t"][-1]
    far = [*cell, dataclasses.replace(base, controller="lqr", status="diverged", t_end=float(cols["t"][-1]),
                                      columns=cols)]
    bare = {k: v for k, v in base.columns.items() if k not in ("u_d", "v_d", "e_u", "e_v")}
    n = len(base.columns["t"]) // 2
    short = dataclasses.replace(base, controller="lqr", columns=bare, duration=1.5)
    cut = dataclasses.replace(base, status="diverged", t_end=float(base.columns["t"][n - 1]),
                              columns={k: v[:n] for k, v in base.columns.items()})
    for i, odd in enumerate([wild, far, [short, cut], cell, group_cells(runs)[("circle", "none")]]):
        for kind, path in zip(KINDS, render_cell(odd, tmp_path / "reused" / str(i))):
            fresh = save_figure(build_figure(kind, odd), tmp_path / "fresh" / str(i) / path.name)
            assert path.read_bytes() == fresh.read_bytes(), (i, kind)


def test_the_report_from_memory_equals_the_report_from_the_files(tmp_path):
    """``bench run`` makes the report from the runs in memory (``stored_pair``), not from the files it wrote."""
    ctrl = PaperSMC()
    results = simulate_batch(ctrl, [registry.cases.get("circle")], [registry.disturbances.get("pulse")],
                             settings=SimSettings(duration=1.0))
    path = write_trace(results[0], tmp_path, ctrl.signal_units)
    trace, summary = stored_pair(results[0], ctrl.signal_units)
    on_disk, on_disk_summary = read_trace(path)
    assert summary == on_disk_summary
    assert list(trace) == list(on_disk.columns)
    for name, values in trace.items():
        np.testing.assert_array_equal(values, on_disk[name].to_numpy())
    assert metrics_table([(trace, summary)]).equals(metrics_table([(on_disk, on_disk_summary)]))


# ---------------------------------------------------------------------------
# the plotted data match the traces
# ---------------------------------------------------------------------------
SIGNALS = {
    "position-errors": ("x_e", "y_e"),
    "velocities": ("u", "u_d", "v", "v_d", "r"),
    "velocity-errors": ("e_u", "e_v"),
    "controls": ("tau_u", "tau_r"),
}


@pytest.mark.parametrize("kind", KINDS)
def test_plotted_data_match_the_trace(runs, kind):
    for (case, dist), cell in group_cells(runs).items():
        fig = build_figure(kind, cell)
        assert tuple(fig.get_size_inches()) == FIGURE_SIZES[kind]
        for r in cell:
            tr = r.columns
            if kind == "path":
                got = _line(fig, f"{r.controller}/path").get_xydata()
                np.testing.assert_array_equal(got, np.column_stack([tr["x"], tr["y"]]))
                continue
            for sig in SIGNALS[kind]:
                want = {"x_e": tr["x"] - tr["x_d"], "y_e": tr["y"] - tr["y_d"]}.get(sig, tr.get(sig))
                got = _line(fig, f"{r.controller}/{sig}").get_xydata()
                np.testing.assert_array_equal(got, np.column_stack([tr["t"], want]), err_msg=f"{case}/{dist}/{sig}")
        if kind == "path":
            longest = max(cell, key=lambda r: len(r.columns["t"]))
            np.testing.assert_array_equal(_line(fig, "reference/path").get_xydata(),
                                          np.column_stack([longest.columns["x_d"], longest.columns["y_d"]]))


def test_titles_name_case_disturbance_and_paper_figure(runs):
    cells = group_cells(runs)
    cases = {"line": "Case I", "offset-line": "Case II", "circle": "Case III"}
    for (case, dist), cell in cells.items():
        for kind in KINDS:
            fig = build_figure(kind, cell)
            title = fig.get_suptitle()
            number, exact = paper_figure(case, dist, kind)
            assert cases[case] in title
            assert ("no disturbance" if dist == "none" else "Constant, eq (37)") in title
            if number is None:
                assert "no paper counterpart" in title
            else:
                assert (f"paper Fig {number}" if exact else f"cf. paper Fig {number}") in title
            labels = [ax.get_xlabel() + ax.get_ylabel() for ax in fig.axes]
            assert all(re.search(r"\((m|s|m/s|rad/s|N|N m)\)", lab) for lab in labels if lab), labels
            assert fig.legends and all(t.get_text() for t in fig.legends[0].get_texts())
    assert "paper Fig 3)" in build_figure("path", cells[("line", "none")]).get_suptitle()
    assert "paper Fig 17)" in build_figure("controls", cells[("circle", "none")]).get_suptitle()


def test_paper_figure_numbers():
    assert paper_figure("line", "none", "path") == (3, True)
    assert paper_figure("offset-line", "none", "velocities") == (10, True)
    assert paper_figure("circle", "none", "controls") == (17, True)
    assert paper_figure("line", "constant", "path") == (18, False)
    assert paper_figure("circle", "sinusoidal", "controls") == (25, False)
    assert paper_figure("offset-line", "pulse", "velocity-errors") == (28, False)
    assert paper_figure("line", "pulse", "velocities") == (None, False)  # section 6 shows no velocities
    assert paper_figure("my-case", "none", "path") == (None, False)


# ---------------------------------------------------------------------------
# runs that stopped early
# ---------------------------------------------------------------------------
def test_singular_run_drawn_to_its_end_and_marked(runs):
    cell = group_cells(runs)[("circle", "none")]
    stopped = [r for r in cell if not r.ok]
    assert [r.status for r in stopped] == ["singular"], "eq (7) from rest on the circle: b = 0 at t = 0"
    r = stopped[0]
    assert r.t_end == 0.0 and len(r.columns["t"]) == 1
    for kind, gid in (("path", f"{r.controller}/path"), ("position-errors", f"{r.controller}/x_e")):
        fig = build_figure(kind, cell)
        line = _line(fig, gid)
        assert len(line.get_xydata()) == 1
        assert line.get_marker() == "x" and list(line.get_markevery()) == [0]
        legend = [t.get_text() for t in fig.legends[0].get_texts()]
        assert f"{r.controller} (singular at 0.00 s)" in legend
    ok = [x for x in cell if x.ok][0]
    assert _line(build_figure("path", cell), f"{ok.controller}/path").get_marker() in ("None", "", None)


def test_diverged_run_drawn_to_its_end_and_marked(runs):
    """A run stopped half-way: its lines end at t_end, the ``x`` sits on that last sample."""
    cell = group_cells(runs)[("line", "none")]
    base = cell[0]
    n = int(np.searchsorted(base.columns["t"], 1.0)) + 1
    cut = {k: v[:n] for k, v in base.columns.items()}
    far = dataclasses.replace(base, controller="lqr", status="diverged", t_end=1.0, columns=cut)
    fig = build_figure("controls", [*cell, far])
    line = _line(fig, "lqr/tau_u")
    np.testing.assert_array_equal(line.get_xdata(), cut["t"])
    assert line.get_xdata()[-1] == 1.0
    assert line.get_marker() == "x" and list(line.get_markevery()) == [n - 1]
    assert "lqr (diverged at 1.00 s)" in [t.get_text() for t in fig.legends[0].get_texts()]


def test_a_run_far_off_keeps_its_data_and_the_view_stays_on_the_reference(runs):
    cell = group_cells(runs)[("circle", "none")]
    base = [r for r in cell if r.ok][0]
    cols = dict(base.columns)
    cols["x"] = cols["x"] + 50.0 * cols["t"] / cols["t"][-1]  # wanders 50 m away, the reference is 2 m wide
    far = dataclasses.replace(base, controller="lqr", status="diverged", t_end=float(cols["t"][-1]), columns=cols)
    fig = build_figure("path", [*cell, far])
    np.testing.assert_array_equal(_line(fig, "lqr/path").get_xdata(), cols["x"])
    ax = fig.axes[0]
    lo, hi = ax.get_xlim()
    assert -2.0 < lo and hi < 10.0, (lo, hi)
    assert any(t.get_text() == "leaves the view: lqr" for t in ax.texts)


def test_a_law_without_velocity_signals_is_named_not_drawn(runs):
    cell = group_cells(runs)[("line", "none")]
    base = cell[0]
    bare = {k: v for k, v in base.columns.items() if k not in ("u_d", "v_d", "e_u", "e_v", "S_1", "S_2", "b")}
    lqr = dataclasses.replace(base, controller="lqr", columns=bare)
    fig = build_figure("velocity-errors", [*cell, lqr])
    assert not [ln for ax in fig.axes for ln in ax.get_lines() if (ln.get_gid() or "").startswith("lqr/")]
    assert any("not logged by lqr" in t.get_text() for ax in fig.axes for t in ax.texts)
    _line(build_figure("velocities", [*cell, lqr]), "lqr/u")  # the states are drawn


# ---------------------------------------------------------------------------
# control axes
# ---------------------------------------------------------------------------
def test_control_scale_linear_unless_one_law_dwarfs_the_others():
    t = np.linspace(0.0, 10.0, 1001)
    a, b = 100 * np.exp(-t), 250 * np.exp(-t)  # ordinary start-up transients: linear
    assert control_scale([a, b]) is None
    assert control_scale([a]) is None  # a single law: linear
    spike = a + 1e5 * np.exp(-((t - 3) / 0.05) ** 2)
    assert control_scale([a, b, spike]) == 500.0  # linear within the typical peak (250), rounded up to 5 x 10^2
    assert control_scale([a, np.zeros_like(t), np.array([np.nan])]) is None  # zero and empty runs set nothing


def test_symlog_axis_is_marked_and_keeps_every_sample(runs):
    cell = group_cells(runs)[("line", "none")]
    base = cell[0]
    cols = dict(base.columns)
    cols["tau_r"] = cols["tau_r"] + 1e6 * (np.abs(cols["t"] - 1.0) < 0.02)
    wild = dataclasses.replace(base, controller="wild", columns=cols)
    fig = build_figure("controls", [*cell, wild])
    ax_u, ax_r = fig.axes[:2]
    assert ax_u.get_yscale() == "linear" and ax_r.get_yscale() == "symlog"
    assert any("symlog axis" in t.get_text() for t in ax_r.texts)
    lo, hi = ax_r.get_ylim()
    assert hi >= np.nanmax(cols["tau_r"]) and lo <= np.nanmin(cols["tau_r"])


# ---------------------------------------------------------------------------
# the summary figure
# ---------------------------------------------------------------------------
def test_summary_heat_map_holds_the_metric(folders):
    runs_dir, _ = folders
    df = metrics_table(load_runs(runs_dir))
    fig = summary_figure(df)
    assert tuple(fig.get_size_inches()) == FIGURE_SIZES["summary"]
    img = fig.axes[0].images[0]
    values = np.ma.filled(img.get_array(), np.nan)
    assert values.shape == (2, len(CASES) * len(DISTURBANCES))
    assert img.norm.__class__.__name__ == "LogNorm"
    for row in df.itertuples():
        i = 0 if row.controller == "smc" else 1  # smc first, then the second law
        j = CASES.index(row.case) * len(DISTURBANCES) + DISTURBANCES.index(row.disturbance)
        if row.status == "ok":
            assert values[i, j] == row.ss_rms_error
        else:
            assert np.isnan(values[i, j])
            assert any(t.get_text() == f"{row.status}\n{row.t_end:.2f} s" for t in fig.axes[0].texts)


# ---------------------------------------------------------------------------
# the page
# ---------------------------------------------------------------------------
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)\)|<img [^>]*src=\"([^\"]+)\"")


def _links(text: str) -> list[str]:
    return [a or b for a, b in LINK.findall(text)]


def test_readme_links_resolve(folders):
    _, reports = folders
    page = reports / "README.md"
    text = page.read_text()
    links = _links(text)
    assert links
    for link in links:
        assert not re.match(r"^[a-z]+://", link) and not link.startswith("/"), f"not relative: {link}"
        target = link.split("#", 1)[0]
        if target:
            assert (page.parent / target).exists(), f"broken link {link}"
    embedded = {Path(x).name for x in links if x.endswith(".png")}
    assert embedded == {p.name for p in (reports / "figures").glob("*.png")}, "every figure embedded once"
    assert "metrics.md" in links and "manifest.json" in links


def test_readme_says_what_was_run_and_the_claims(folders):
    _, reports = folders
    text = (reports / "README.md").read_text()
    assert "| claim | runs | measured | threshold | result |" in text
    assert "line-tracked" in text and "eq7-fails-offset" in text
    assert f"run length {DURATION:g} s" in text and "control period" in text
    for title in ("### Case I: straight line", "### Case II: offset line", "### Case III: circle"):
        assert title in text
    assert text.index("### Case I") < text.index("### Case II") < text.index("### Case III")
    assert "(paper Figs 3-7)" in text and "(cf. paper Figs 18-21)" in text
    assert "singular at 0.00 s" in text


def test_readme_without_manifest_prints_the_path(folders, tmp_path):
    runs_dir, _ = folders
    pairs = load_runs(runs_dir)
    df = metrics_table(pairs)
    text = readme_markdown(runs_dir, tmp_path, [s for _, s in pairs], df, [], {}, manifest_copy=None)
    assert "Manifest: none found at" in text and str(runs_dir.resolve() / "manifest.json") in text
    assert "manifest.json)" not in text
    assert ".png" not in text  # no figures given, none linked: every link resolves


def test_save_figure_writes_atomically(runs, tmp_path):
    cell = group_cells(runs)[("line", "none")]
    path = save_figure(build_figure("path", cell), tmp_path / "sub" / "p.png")
    assert _png_size(path) == figure_pixels("path")
    assert [p.name for p in (tmp_path / "sub").iterdir()] == ["p.png"]


def test_run_requires_one_cell():
    with pytest.raises(ValueError, match="expected the runs of one case x disturbance"):
        build_figure("path", [])
    r = Run("smc", "line", "none", "ok", "", 1.0, 1.0, {"t": np.zeros(1)})
    with pytest.raises(ValueError, match="expected one case x disturbance"):
        build_figure("path", [r, dataclasses.replace(r, case="circle")])
    with pytest.raises(ValueError, match="kind: found 'map'"):
        build_figure("map", [r])


def test_page_inside_the_repository_links_the_claims_source_and_the_data_card(folders):
    """A page written inside a clone links the files it names (the claims' source, the data card), and they exist."""
    from bench.analysis.claims import judge_claims

    runs_dir, _ = folders
    pairs = load_runs(runs_dir)
    df = metrics_table(pairs)
    claims = judge_claims(pairs)
    assert claims, "the paper suite's claims apply to these runs"
    repo = Path(__file__).resolve().parents[1]
    page_dir = repo / "build" / "test-page-links"
    text = readme_markdown(runs_dir, page_dir, [s for _, s in pairs], df, claims, {}, manifest_copy=None)
    links = {Path(link.split("#", 1)[0]).as_posix() for link in _links(text)}
    assert "../../bench/analysis/claims.py" in links and "../../datasets/README.md" in links
    for link in (x for x in links if x.startswith("../")):  # the rest are written beside the page
        assert (page_dir / link).resolve().exists(), f"broken link {link}"
