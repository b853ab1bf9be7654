"""The paper's figures, regenerated from a results folder, every controller side by side.

For every case x disturbance found in the results folder, five figures, each
built as a :class:`matplotlib.figure.Figure` (returned before anything is
saved, so tests can read the plotted data back with
``ax.get_lines()[i].get_xydata()``), then written as PNG under
``<reports-dir>/figures/``:

================  ===========================================  ==========================
kind              what                                         paper (none / disturbed)
================  ===========================================  ==========================
path              actual vs desired path, x-y, equal axes      3, 8, 13 / cf. 18, 22, 26
position-errors   ``x_e = x - x_d``, ``y_e = y - y_d`` vs t    4, 9, 14 / cf. 19, 23, 27
velocities        ``u, v, r``, desired ``u_d, v_d`` dashed     5, 10, 15 / (none)
velocity-errors   ``e_u = u - u_d``, ``e_v = v - v_d`` vs t    6, 11, 16 / cf. 20, 24, 28
controls          ``tau_u`` (N), ``tau_r`` (N m) vs t           7, 12, 17 / cf. 21, 25, 29
================  ===========================================  ==========================

Figure numbers (:func:`paper_figure`). The no-disturbance figures are per case
(case I: Figs 3-7, II: 8-12, III: 13-17) and are labelled "Fig N". The paper's
robustness figures (section 6: constant 18-21, sinusoidal 22-25, pulse 26-29)
do not say which reference they were run on, so every case under that
disturbance is labelled "cf. Fig N": the same kind of plot under the same
disturbance, not necessarily the same reference. Section 6 shows no
velocities figure, so the disturbed ``velocities`` figures carry no number.

Drawing rules

* One colour per controller (:data:`CONTROLLER_COLOURS`, stable across
  figures and reports), the reference in black, dashed; desired velocities
  dashed in their controller's colour.
* A run that ended ``singular``, ``diverged`` or ``error`` is drawn up to its
  end time, with an ``x`` on its last finite sample and its status in the
  legend (``smc-ashrafiuon (singular at 0.00 s)``).
* Controls: a linear axis unless one run's peak ``|tau|`` is more than
  :data:`SYMLOG_RATIO` times the typical peak of the laws in the figure (the
  lower median of their peaks): one law dwarfing the others, as eq (23) does
  when it divides by ``b ~ 0``. Then the axis is ``symlog``, linear within the
  typical peak (rounded up to 1, 2 or 5 x 10^n) and logarithmic beyond, with a
  note on the axes, so every sample stays visible and the other laws keep
  their linear shape. (The start-up transient, up to ~150 times the
  steady-state level for every law alike, stays linear, as in the paper.)
* Paths: if a run wanders more than its reference's size away (a diverged
  run, up to the 100 m error bound), the view is fixed on the reference and
  the runs that stayed, and the axes say which runs leave the view.
* A signal a law does not log (the LQR has no ``u_d``, ``e_u``...) is left
  out, and the axes say whose it is.

Determinism: figures are drawn on the Agg canvas explicitly (never pyplot, so
no GUI backend is touched and the global backend is left alone), inside
``matplotlib.style.context("default")`` plus :data:`STYLE`, and saved with
``metadata={"Software": None}`` (the Agg PNG writer stores no date), so the
same results folder gives byte-identical PNGs with the same matplotlib.

Speed: :func:`render_cell` (what :func:`write_figures` and its worker
processes call) draws each kind on one :class:`~matplotlib.figure.Figure`
per process and thread, reused from cell to cell: the figure is emptied of
the previous cell's artists and its axes put back in their fresh state
(linear scale, no data limits, autoscaling on), so the axes, their ticks
and the renderer's caches are built once, not 60 times; each PNG is still a
function of its cell's runs alone (byte-identical to a figure built afresh
by :func:`build_figure`). matplotlib itself is imported on first use, so
importing this module (for its names and labels) stays cheap.

Sizes: :data:`FIGURE_SIZES` (inches) at :data:`DPI`; :func:`figure_pixels`
gives the PNG's width x height in pixels.
"""

from __future__ import annotations

import logging
import math
import os
import shutil
import tempfile
import threading
from collections.abc import Iterable, Iterator, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from bench.logs.atomic import atomic_path

if TYPE_CHECKING:  # matplotlib is imported where it is used (see "Speed" above)
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

__all__ = [
    "CASE_ORDER", "CONTROLLER_COLOURS", "DISTURBANCE_ORDER", "DPI", "FIGURE_BUILDERS", "FIGURE_SIZES", "KINDS",
    "SUMMARY_NAME", "CellRenderer", "Run", "auto_workers", "build_figure", "case_label", "case_order",
    "cell_figure_name", "control_scale", "controller_order", "controls_figure", "cpu_count", "disturbance_label",
    "disturbance_order", "figure_pixels", "group_cells", "paper_figure", "paper_figure_text", "path_figure",
    "PLANT_KINDS", "inputs_figure", "plant_inputs",
    "position_errors_figure", "render_cell", "runs_from_pairs", "save_figure", "summary_figure", "velocities_figure",
    "velocity_errors_figure", "write_figures",
]

CASE_ORDER = ("line", "offset-line", "circle")
DISTURBANCE_ORDER = ("none", "constant", "sinusoidal", "pulse")
KINDS = ("path", "position-errors", "velocities", "velocity-errors", "controls")
#: Figures drawn in addition for a plant with physical inputs (:func:`plant_inputs`): heading and inputs.
PLANT_KINDS = ("inputs",)
KIND_TITLES = {
    "path": "Actual and desired paths",
    "position-errors": "Position tracking errors",
    "velocities": "Velocities",
    "velocity-errors": "Velocity tracking errors",
    "controls": "Surge force and yaw moment",
    "inputs": "Heading and the plant's inputs",
}
CASE_NUMERALS = {"line": "I", "offset-line": "II", "circle": "III"}

#: paper figure of the ``path`` plot without disturbance, per case; the other kinds follow (+1 ... +4)
NOMINAL_FIGURES = {"line": 3, "offset-line": 8, "circle": 13}
NOMINAL_OFFSETS = {"path": 0, "position-errors": 1, "velocities": 2, "velocity-errors": 3, "controls": 4}
#: paper figure of the ``path`` plot under each disturbance (section 6; the case is not stated)
DISTURBED_FIGURES = {"constant": 18, "sinusoidal": 22, "pulse": 26}
DISTURBED_OFFSETS = {"path": 0, "position-errors": 1, "velocity-errors": 2, "controls": 3}

DPI = 100  #: dots per inch of every PNG
FIGURE_SIZES: dict[str, tuple[float, float]] = {  #: (width, height) in inches
    "path": (6.4, 5.6),
    "position-errors": (6.4, 5.2),
    "velocities": (6.4, 7.2),
    "velocity-errors": (6.4, 5.2),
    "controls": (6.4, 5.2),
    "inputs": (6.4, 7.2),
    "summary": (11.0, 4.2),
}
SUMMARY_NAME = "summary-ss-rms-error.png"

CONTROLLER_COLOURS = {
    "smc": "#1f77b4",  # blue: the paper's law
    "smc-ashrafiuon": "#d62728",  # red
    "smc-corrected": "#2ca02c",  # green
    "lqr": "#ff7f0e",  # orange
}
_EXTRA_COLOURS = ("#9467bd", "#8c564b", "#e377c2", "#17becf", "#bcbd22", "#7f7f7f")
REFERENCE_STYLE = {"color": "black", "linestyle": (0, (5, 3)), "linewidth": 1.3}

STYLE: dict[str, Any] = {
    "font.family": "DejaVu Sans",
    "font.size": 9.0,
    "axes.titlesize": 9.0,
    "axes.labelsize": 9.0,
    "legend.fontsize": 8.0,
    "xtick.labelsize": 8.0,
    "ytick.labelsize": 8.0,
    "axes.grid": True,
    "grid.color": "#d9d9d9",
    "grid.linewidth": 0.6,
    "lines.linewidth": 1.3,
    "figure.dpi": DPI,
    "savefig.dpi": DPI,
    "figure.facecolor": "white",
    "savefig.facecolor": "white",
    "path.simplify": True,
    "axes.formatter.useoffset": False,
    "agg.path.chunksize": 20000,
}

SYMLOG_RATIO = 10.0  #: controls go symlog when a peak exceeds this many times the typical peak of the laws
MIN_SAMPLES = 10  #: a run with fewer finite control samples does not set the typical peak
STATUS_MARK = {"marker": "x", "markersize": 8, "markeredgewidth": 2.0}
#: line widths by a run's position in its cell: the first drawn widest, so that laws whose
#: lines coincide (smc and smc-corrected near the reference) stay visible as nested bands
LINE_WIDTHS = (3.2, 2.2, 1.4, 0.8)
LEGEND_ROW_CHARS = 90  #: legend on one row when its labels (+6 characters per handle) fit in this many

SIGNAL_LABELS = {
    "x_e": (r"$x_e$", "m"), "y_e": (r"$y_e$", "m"),
    "u": (r"$u$", "m/s"), "v": (r"$v$", "m/s"), "r": (r"$r$", "rad/s"),
    "e_u": (r"$e_u$", "m/s"), "e_v": (r"$e_v$", "m/s"),
    "tau_u": (r"$\tau_u$", "N"), "tau_r": (r"$\tau_r$", "N m"),
}


# ---------------------------------------------------------------------------
# the data a figure is drawn from
# ---------------------------------------------------------------------------
@dataclass(frozen=True)
class Run:
    """One run as the figures see it: identity, status and the trace's columns."""

    controller: str
    case: str
    disturbance: str
    status: str
    message: str
    t_end: float  #: (s)
    duration: float  #: the run's planned length (s)
    columns: Mapping[str, np.ndarray]  #: trace column -> samples
    case_title: str = ""
    disturbance_title: str = ""
    summary: Mapping[str, Any] = field(default_factory=dict, repr=False)  #: the trace's metadata

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    def has(self, *names: str) -> bool:
        return all(n in self.columns for n in names)

    def col(self, name: str) -> np.ndarray:
        """A trace column; ``x_e``/``y_e`` are derived as ``x - x_d``, ``y - y_d`` (m)."""
        if name == "x_e":
            return self.col("x") - self.col("x_d")
        if name == "y_e":
            return self.col("y") - self.col("y_d")
        return np.asarray(self.columns[name], dtype=float)

    def label(self) -> str:
        """Legend label: the controller, and the status when the run stopped early."""
        return self.controller if self.ok else f"{self.controller} ({self.status} at {self.t_end:.2f} s)"


def runs_from_pairs(pairs: Iterable[tuple[Any, Mapping[str, Any]]]) -> list[Run]:
    """:class:`Run` objects from ``(trace, summary)`` pairs (as :func:`bench.logs.results.load_runs` gives)."""
    runs = []
    for trace, s in pairs:
        cfg = s.get("config", {})
        columns = {k: np.asarray(trace[k], dtype=float) for k in trace.keys()}
        runs.append(Run(
            controller=s["controller"], case=s["case"], disturbance=s["disturbance"], status=s["status"],
            message=s.get("message", ""), t_end=float(s["t_end"]),
            duration=float(cfg.get("settings", {}).get("duration", s["t_end"])), columns=columns,
            case_title=cfg.get("case", {}).get("title", ""),
            disturbance_title=cfg.get("disturbance", {}).get("title", ""), summary=s))
    return runs


def _order(values: Iterable[str], known: Sequence[str]) -> list[str]:
    """Known ids in their paper order, then the others sorted."""
    values = set(values)
    return [v for v in known if v in values] + sorted(values - set(known))


def case_order(cases: Iterable[str]) -> list[str]:
    return _order(cases, CASE_ORDER)


def disturbance_order(disturbances: Iterable[str]) -> list[str]:
    return _order(disturbances, DISTURBANCE_ORDER)


def controller_order(controllers: Iterable[str]) -> list[str]:
    return _order(controllers, tuple(CONTROLLER_COLOURS))


def controller_colour(name: str, others: Sequence[str] = ()) -> str:
    """The controller's fixed colour; an unknown one gets the next spare colour by sorted name."""
    if name in CONTROLLER_COLOURS:
        return CONTROLLER_COLOURS[name]
    spare = sorted(n for n in set(others) | {name} if n not in CONTROLLER_COLOURS)
    return _EXTRA_COLOURS[spare.index(name) % len(_EXTRA_COLOURS)]


def group_cells(runs: Iterable[Run]) -> dict[tuple[str, str], list[Run]]:
    """Runs per ``(case, disturbance)``, cells in paper order, runs in controller order."""
    cells: dict[tuple[str, str], list[Run]] = {}
    for r in runs:
        cells.setdefault((r.case, r.disturbance), []).append(r)
    cases = case_order(c for c, _ in cells)
    dists = disturbance_order(d for _, d in cells)
    out = {}
    for c in cases:
        for d in dists:
            if (c, d) in cells:
                rs = cells[(c, d)]
                order = controller_order(r.controller for r in rs)
                out[(c, d)] = sorted(rs, key=lambda r: order.index(r.controller))
    return out


# ---------------------------------------------------------------------------
# names, numbers and titles
# ---------------------------------------------------------------------------
def paper_figure(case: str, disturbance: str, kind: str) -> tuple[int | None, bool]:
    """``(number, exact)``: the paper's figure this plot corresponds to.

    ``exact`` is true for the no-disturbance figures of cases I-III (the paper
    ran that very case); false for the robustness figures, whose case the
    paper does not state ("cf. Fig N"). ``(None, False)`` where the paper has
    no such figure (a custom case, or velocities under a disturbance).
    """
    if disturbance == "none":
        if case in NOMINAL_FIGURES and kind in NOMINAL_OFFSETS:
            return NOMINAL_FIGURES[case] + NOMINAL_OFFSETS[kind], True
        return None, False
    if disturbance in DISTURBED_FIGURES and kind in DISTURBED_OFFSETS:
        return DISTURBED_FIGURES[disturbance] + DISTURBED_OFFSETS[kind], False
    return None, False


def paper_figure_text(case: str, disturbance: str, kind: str) -> str:
    """``"paper Fig 3"``, ``"cf. paper Fig 18"`` or ``"no paper counterpart"``."""
    number, exact = paper_figure(case, disturbance, kind)
    if number is None:
        return "no paper counterpart"
    return f"paper Fig {number}" if exact else f"cf. paper Fig {number}"


def case_label(case: str, title: str = "") -> str:
    return title or (f"Case {CASE_NUMERALS[case]}: {case}" if case in CASE_NUMERALS else f"case {case}")


def disturbance_label(disturbance: str, title: str = "") -> str:
    if title:
        return title if disturbance != "none" else "no disturbance"
    return "no disturbance" if disturbance == "none" else f"disturbance {disturbance}"


def cell_figure_name(case: str, disturbance: str, kind: str) -> str:
    """File name (under ``figures/``) of one figure: ``<case>_<disturbance>_<kind>.png``."""
    return f"{case}_{disturbance}_{kind}.png"


def figure_pixels(kind: str) -> tuple[int, int]:
    """``(width, height)`` in pixels of the PNG of ``kind`` (or ``"summary"``)."""
    w, h = FIGURE_SIZES[kind]
    return int(round(w * DPI)), int(round(h * DPI))


# ---------------------------------------------------------------------------
# figure builders
# ---------------------------------------------------------------------------
#: fixed margins (inches): left, right, top (two-line title), bottom (x label and legend below)
MARGINS = {"left": 0.78, "right": 0.18, "top": 0.62, "bottom": 1.02}


@contextmanager
def _style(extra: Mapping[str, Any] | None = None) -> Iterator[None]:
    """The fixed drawing style: matplotlib's defaults plus :data:`STYLE` (and ``extra``)."""
    import matplotlib
    import matplotlib.style

    with matplotlib.style.context("default"), matplotlib.rc_context(STYLE if extra is None else STYLE | extra):
        yield


def _new_figure(kind: str) -> Figure:
    """An Agg figure of the kind's size with fixed margins (no layout engine: fast and stable)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    w, h = FIGURE_SIZES[kind]
    fig = Figure(figsize=(w, h), dpi=DPI)
    FigureCanvasAgg(fig)  # Agg, explicitly: never a GUI backend
    m = MARGINS
    fig.subplots_adjust(left=m["left"] / w, right=1 - m["right"] / w, top=1 - m["top"] / h,
                        bottom=m["bottom"] / h, hspace=0.12)
    return fig


def _cell(runs: Sequence[Run]) -> tuple[str, str, str, str]:
    if not runs:
        raise ValueError("runs: found none, expected the runs of one case x disturbance")
    cells = {(r.case, r.disturbance) for r in runs}
    if len(cells) != 1:
        raise ValueError(f"runs: found cells {sorted(cells)}, expected one case x disturbance")
    r0 = runs[0]
    ct = next((r.case_title for r in runs if r.case_title), "")
    dt = next((r.disturbance_title for r in runs if r.disturbance_title), "")
    return r0.case, r0.disturbance, ct, dt


TITLE_EM = 0.62  #: average width of a title character (em): 10 pt text is 10 x 0.62 pt a character
TITLE_LINE = 0.17  #: inches per title line (10 pt at 1.2 line spacing)


def _title(fig: Figure, kind: str, runs: Sequence[Run]) -> None:
    """The two-line title; a subtitle wider than the figure is wrapped and the top margin grows to hold it."""
    import textwrap

    case, dist, ct, dt = _cell(runs)
    w, h = fig.get_size_inches()
    chars = int(w * 72 / (10 * TITLE_EM))
    lines = [f"{KIND_TITLES[kind]} ({paper_figure_text(case, dist, kind)})",
             *textwrap.wrap(f"{case_label(case, ct)}; {disturbance_label(dist, dt)}", chars)]
    fig.suptitle("\n".join(lines), fontsize=10)
    fig.subplots_adjust(top=1 - (MARGINS["top"] + TITLE_LINE * (len(lines) - 2)) / h)


def _last_finite(*arrays: np.ndarray) -> int | None:
    ok = np.ones(len(arrays[0]), dtype=bool)
    for a in arrays:
        ok &= np.isfinite(a)
    idx = np.flatnonzero(ok)
    return int(idx[-1]) if len(idx) else None


def _width(runs: Sequence[Run], run: Run) -> float:
    i = [r.controller for r in runs].index(run.controller)
    return LINE_WIDTHS[min(i, len(LINE_WIDTHS) - 1)]


def _plot_run(ax, run: Run, x: np.ndarray, y: np.ndarray, colour: str, gid: str, label: str | None = None,
              clip: bool = True, mark: bool = True, **kw) -> Line2D:
    """One run's line; a run that stopped early gets an ``x`` on its last finite sample (if ``mark``)."""
    style = {"color": colour, "label": label if label is not None else run.label()} | kw
    if mark and not run.ok:
        k = _last_finite(x, y)
        if k is not None:
            style |= STATUS_MARK | {"markevery": [k], "clip_on": clip}
    (line,) = ax.plot(x, y, gid=gid, **style)
    return line


def _legend(fig: Figure, runs: Sequence[Run], extra: Sequence[Line2D] = (), reference: bool = False) -> None:
    from matplotlib.lines import Line2D

    names = [r.controller for r in runs]
    handles = []
    if reference:
        handles.append(Line2D([], [], label="reference", **REFERENCE_STYLE))
    for r in runs:
        style = {"color": controller_colour(r.controller, names), "label": r.label(), "linewidth": _width(runs, r)}
        if not r.ok:
            style |= STATUS_MARK
        handles.append(Line2D([], [], **style))
    handles.extend(extra)
    one_row = sum(len(h.get_label().replace("$", "")) + 6 for h in handles) <= LEGEND_ROW_CHARS
    ncols = len(handles) if one_row else min(len(handles), 3)
    fig.legend(handles=handles, loc="lower center", bbox_to_anchor=(0.5, 0.0), ncols=ncols, frameon=False,
               borderaxespad=0.3)
    rows = -(-len(handles) // ncols)
    fig.subplots_adjust(bottom=(MARGINS["bottom"] - 0.2 * (2 - rows)) / fig.get_figheight())


def _missing_note(ax, runs: Sequence[Run], *names: str) -> list[Run]:
    """Runs that log ``names``; a note on ``ax`` names the others."""
    have = [r for r in runs if r.has(*names)]
    lacking = [r.controller for r in runs if not r.has(*names)]
    if lacking:
        ax.text(0.99, 0.03, f"not logged by {', '.join(lacking)}", transform=ax.transAxes, ha="right",
                va="bottom", fontsize=7, color="#555555")
    return have


def _time_axes(fig: Figure, n: int) -> list:
    axes = fig.subplots(n, 1, sharex=True, squeeze=False)[:, 0]
    for ax in axes:
        ax.margins(x=0)
    axes[-1].set_xlabel("t (s)")
    return list(axes)


def _finish_time_axes(axes, runs: Sequence[Run]) -> None:
    duration = max(r.duration for r in runs)
    axes[-1].set_xlim(0.0, duration)


def _ylabel(ax, name: str) -> None:
    sym, unit = SIGNAL_LABELS[name]
    ax.set_ylabel(f"{sym} ({unit})")


def path_figure(runs: Sequence[Run], fig: Figure | None = None) -> Figure:
    """Actual vs desired paths in the x-y plane (paper Figs 3, 8, 13; cf. 18, 22, 26).

    Lines (``gid``): ``reference/path`` (``x_d, y_d`` of the longest run), then
    ``<controller>/path`` (``x, y``) per run. ``fig``: an emptied figure of this
    kind to draw on again (:func:`_empty_figure`), else a new one.
    """
    if fig is None:
        fig = _new_figure("path")
        ax = fig.add_subplot()
    else:
        (ax,) = fig.axes
    names = [r.controller for r in runs]
    ref = max(runs, key=lambda r: len(r.col("t")))
    ax.plot(ref.col("x_d"), ref.col("y_d"), gid="reference/path", label="reference", zorder=3, **REFERENCE_STYLE)
    for r in runs:
        _plot_run(ax, r, r.col("x"), r.col("y"), controller_colour(r.controller, names), f"{r.controller}/path",
                  linewidth=_width(runs, r))
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    _path_limits(ax, ref, runs)
    ax.set_aspect("equal", adjustable="datalim")
    _title(fig, "path", runs)
    _legend(fig, runs, reference=True)
    return fig


def _bbox(x: np.ndarray, y: np.ndarray) -> np.ndarray | None:
    ok = np.isfinite(x) & np.isfinite(y)
    if not ok.any():
        return None
    return np.array([x[ok].min(), x[ok].max(), y[ok].min(), y[ok].max()])


class _WidenedPathView(logging.Filter):
    """Drops matplotlib's "Ignoring fixed x (y) limits to fulfill fixed data aspect with adjustable data limits": a
    path figure with a run that leaves the view fixes both limits (:func:`_path_limits`) and its equal aspect
    then widens one about its centre, as intended; the warning said so on every such figure drawn."""

    def filter(self, record: logging.LogRecord) -> bool:
        msg = str(record.msg)  # x or y: whichever the aspect widens
        return not (msg.startswith("Ignoring fixed ") and "limits to fulfill fixed data aspect" in msg)


logging.getLogger("matplotlib.axes._base").addFilter(_WidenedPathView())


def _path_limits(ax, ref: Run, runs: Sequence[Run]) -> None:
    """Fix the view on the reference and the runs that stayed near it, if some run wandered far away."""
    ref_box = _bbox(ref.col("x_d"), ref.col("y_d"))
    if ref_box is None:
        return
    core = ref_box
    size = max(ref_box[1] - ref_box[0], ref_box[3] - ref_box[2], 1.0)
    far = []
    for r in runs:
        box = _bbox(r.col("x"), r.col("y"))
        if box is None:
            continue
        reach = max(ref_box[0] - box[0], box[1] - ref_box[1], ref_box[2] - box[2], box[3] - ref_box[3])
        if reach > size:
            far.append(r.controller)
        else:
            core = np.array([min(core[0], box[0]), max(core[1], box[1]), min(core[2], box[2]), max(core[3], box[3])])
    if far:
        pad = 0.08 * max(core[1] - core[0], core[3] - core[2], 1.0)
        ax.set_xlim(core[0] - pad, core[1] + pad)
        ax.set_ylim(core[2] - pad, core[3] + pad)
        ax.text(0.01, 0.99, f"leaves the view: {', '.join(far)}", transform=ax.transAxes, ha="left", va="top",
                fontsize=7, color="#555555")


def _signals_figure(kind: str, runs: Sequence[Run], names: Sequence[str],
                    desired: Mapping[str, str] | None = None, fig: Figure | None = None) -> Figure:
    from matplotlib.lines import Line2D

    if fig is None:
        fig = _new_figure(kind)
        axes = _time_axes(fig, len(names))
    else:
        axes = list(fig.axes)
    controllers = [r.controller for r in runs]
    desired = desired or {}
    for ax, name in zip(axes, names):
        have = _missing_note(ax, runs, name) if name not in ("u", "v", "r", "tau_u", "tau_r", "x_e", "y_e") else runs
        for r in have:
            colour = controller_colour(r.controller, controllers)
            _plot_run(ax, r, r.col("t"), r.col(name), colour, f"{r.controller}/{name}", clip=False,
                      linewidth=_width(runs, r))
            d = desired.get(name)
            if d and r.has(d):
                _plot_run(ax, r, r.col("t"), r.col(d), colour, f"{r.controller}/{d}", label=f"{r.controller} {d}",
                          mark=False, linestyle=(0, (4, 2)), linewidth=1.0, alpha=0.8)
        _ylabel(ax, name)
    _finish_time_axes(axes, runs)
    _title(fig, kind, runs)
    extra = [Line2D([], [], color="#555555", linestyle=(0, (4, 2)), linewidth=1.0,
                    label=r"desired $u_d$, $v_d$ (dashed)")] if desired else []
    _legend(fig, runs, extra)
    return fig


def position_errors_figure(runs: Sequence[Run], fig: Figure | None = None) -> Figure:
    """``x_e``, ``y_e`` vs time (paper Figs 4, 9, 14; cf. 19, 23, 27). Lines ``<controller>/x_e``, ``/y_e``."""
    fig = _signals_figure("position-errors", runs, ("x_e", "y_e"), fig=fig)
    for ax in fig.axes:
        ax.axhline(0.0, color="black", linewidth=0.6, gid="zero")
    return fig


def velocities_figure(runs: Sequence[Run], fig: Figure | None = None) -> Figure:
    """``u, v, r`` vs time with the desired ``u_d, v_d`` dashed (paper Figs 5, 10, 15).

    Lines per run: ``<controller>/u``, ``<controller>/u_d``, ``/v``, ``/v_d``, ``/r``.
    """
    return _signals_figure("velocities", runs, ("u", "v", "r"), desired={"u": "u_d", "v": "v_d"}, fig=fig)


def velocity_errors_figure(runs: Sequence[Run], fig: Figure | None = None) -> Figure:
    """``e_u``, ``e_v`` vs time (paper Figs 6, 11, 16; cf. 20, 24, 28). Lines ``<controller>/e_u``, ``/e_v``."""
    fig = _signals_figure("velocity-errors", runs, ("e_u", "e_v"), fig=fig)
    for ax in fig.axes:
        ax.axhline(0.0, color="black", linewidth=0.6, gid="zero")
    return fig


def _nice_up(value: float) -> float:
    """The smallest 1, 2 or 5 x 10^n not below ``value``."""
    if value <= 0 or not math.isfinite(value):
        return 1.0
    e = math.floor(math.log10(value))
    for m in (1.0, 2.0, 5.0, 10.0):
        if m * 10.0**e >= value * (1 - 1e-12):
            return m * 10.0**e
    return 10.0 ** (e + 1)


def control_scale(arrays: Sequence[np.ndarray]) -> float | None:
    """``linthresh`` of a symlog axis for these runs' control signals, or ``None`` for a linear axis.

    The typical peak ``P`` is the lower median of the runs' peaks ``max |tau|``
    (runs with fewer than :data:`MIN_SAMPLES` finite samples, a run singular at
    ``t = 0`` say, and all-zero signals are left out). The axis goes symlog when
    some peak exceeds :data:`SYMLOG_RATIO` x ``P``, one law's control dwarfing
    the others' (eq (23) dividing by ``b ~ 0``); it is then linear within
    ``P`` rounded up to 1, 2 or 5 x 10^n. A single run is always linear.
    """
    peaks = [float(np.abs(a[np.isfinite(a)]).max()) for a in arrays if np.isfinite(a).sum() >= 1]
    typical = sorted(float(np.abs(a[np.isfinite(a)]).max()) for a in arrays if np.isfinite(a).sum() >= MIN_SAMPLES)
    typical = [p for p in typical if p > 0]
    if not peaks or len(typical) < 2:
        return None
    p_typ = typical[(len(typical) - 1) // 2]
    if max(peaks) <= SYMLOG_RATIO * p_typ:
        return None
    return _nice_up(p_typ)


def controls_figure(runs: Sequence[Run], fig: Figure | None = None) -> Figure:
    """``tau_u`` (N), ``tau_r`` (N m) vs time (paper Figs 7, 12, 17; cf. 21, 25, 29).

    Lines ``<controller>/tau_u``, ``/tau_r``. The y-axis goes symlog when one
    run's peak dwarfs the others' (see :func:`control_scale`).
    """
    fig = _signals_figure("controls", runs, ("tau_u", "tau_r"), fig=fig)
    for ax, name in zip(fig.axes, ("tau_u", "tau_r")):
        lin = control_scale([r.col(name) for r in runs])
        if lin is not None:
            ax.set_yscale("symlog", linthresh=lin, linscale=1.5)
            data = np.concatenate([r.col(name) for r in runs])
            data = data[np.isfinite(data)]
            lo, hi = float(data.min()), float(data.max())
            ax.set_ylim(lo * 1.5 if lo < -lin else lo - 0.1 * lin, hi * 1.5 if hi > lin else hi + 0.1 * lin)
            unit = SIGNAL_LABELS[name][1]
            ax.text(0.99, 0.97, f"symlog axis: linear within \u00b1{lin:g} {unit}", transform=ax.transAxes,
                    ha="right", va="top", fontsize=7, color="#555555")
    return fig


def plant_inputs(runs: Sequence[Run]) -> tuple[tuple[str, str], tuple[str, str]] | None:
    """``((a_1, a_2), (unit_1, unit_2))``, the physical inputs of the cell's plant when it has an allocation
    (``remus-prestero``: thrust and rudder angle) and every run logs them; None otherwise (the paper's plant)."""
    for r in runs:
        model = r.summary.get("config", {}).get("plant_model") if r.summary else None
        if model and len(model.get("inputs", ())) == 2 and all(q.has(*model["inputs"]) for q in runs):
            return tuple(model["inputs"]), tuple(model.get("input_units", ("", "")))
    return None


def inputs_figure(runs: Sequence[Run], fig: Figure | None = None) -> Figure:
    """The heading ``psi`` (deg) and the plant's applied inputs vs time, the actuator limits as dashed lines.

    For a plant with physical inputs (:func:`plant_inputs`; an angle in rad is
    drawn in deg). Lines ``<controller>/psi``, ``<controller>/<input>``; the
    limits (the run's ``settings.actuators``, in the plant's input units) are
    lines with ``gid`` ``limit``.
    """
    from matplotlib.lines import Line2D

    names, units = plant_inputs(runs) or (("tau_u", "tau_r"), ("N", "N m"))
    if fig is None:
        fig = _new_figure("inputs")
        axes = _time_axes(fig, 3)
    else:
        axes = list(fig.axes)
    controllers = [r.controller for r in runs]
    limits = {}
    for r in runs:
        act = r.summary.get("config", {}).get("settings", {}).get("actuators", {}) if r.summary else {}
        limits = {names[0]: act.get("tau_u_max"), names[1]: act.get("tau_r_max")}
        break
    for r in runs:
        colour = controller_colour(r.controller, controllers)
        _plot_run(axes[0], r, r.col("t"), np.degrees(r.col("psi")), colour, f"{r.controller}/psi", clip=False,
                  linewidth=_width(runs, r))
    axes[0].set_ylabel(r"heading $\psi$ (deg)")
    for ax, name, unit in zip(axes[1:], names, units):
        scale = 180.0 / math.pi if unit == "rad" else 1.0
        shown = "deg" if unit == "rad" else unit
        for r in runs:
            if r.has(name):
                _plot_run(ax, r, r.col("t"), scale * r.col(name), controller_colour(r.controller, controllers),
                          f"{r.controller}/{name}", clip=False, linewidth=_width(runs, r))
        lim = limits.get(name)
        if lim is not None and math.isfinite(lim):
            for sign in (1.0, -1.0):
                ax.axhline(sign * scale * lim, color="black", linestyle=(0, (4, 2)), linewidth=0.9, gid="limit")
        ax.set_ylabel(f"{name.replace('_', ' ')} ({shown})")
    _finish_time_axes(axes, runs)
    _title(fig, "inputs", runs)
    _legend(fig, runs, [Line2D([], [], color="black", linestyle=(0, (4, 2)), linewidth=0.9,
                               label="actuator limit")])
    return fig


FIGURE_BUILDERS = {
    "path": path_figure,
    "position-errors": position_errors_figure,
    "velocities": velocities_figure,
    "velocity-errors": velocity_errors_figure,
    "controls": controls_figure,
    "inputs": inputs_figure,  # only for a plant with physical inputs (PLANT_KINDS)
}


def build_figure(kind: str, runs: Sequence[Run]) -> Figure:
    """The figure ``kind`` (one of :data:`KINDS`) of one case x disturbance, drawn in the fixed style."""
    if kind not in FIGURE_BUILDERS:
        raise ValueError(f"kind: found {kind!r}, expected one of {', '.join(KINDS)}")
    runs = list(runs)
    _cell(runs)  # one case x disturbance, or a ValueError saying so
    with _style():
        return FIGURE_BUILDERS[kind](runs)


def _empty_figure(fig: Figure) -> Figure:
    """``fig`` emptied for the next cell: as :func:`_new_figure` and the axes setup left it.

    Removes the artists a builder adds (lines, texts, legends, the title) and
    puts each axes' state a builder changes back to its fresh value: linear
    y scale, no data limits, autoscaling on (the builders set the limits they
    fix, the margins and labels they set are the same for every cell of a
    kind). The axes, their ticks and the canvas' renderer are kept: building
    those is most of the cost of a figure.
    """
    from matplotlib.transforms import Bbox

    for legend in list(fig.legends):
        legend.remove()
    for text in list(fig.texts):  # the suptitle
        text.remove()
    for ax in fig.axes:
        for artist in [*ax.lines, *ax.texts, *ax.patches, *ax.collections, *ax.images]:
            artist.remove()
        if ax.get_yscale() != "linear":
            ax.set_yscale("linear")
        ax.dataLim = Bbox.null()
        ax.ignore_existing_data_limits = True
        ax.set_autoscale_on(True)
    return fig


_REUSED = threading.local()  #: per thread: kind -> the figure last drawn for that kind


def _draw_cell_figure(kind: str, runs: Sequence[Run]) -> Figure:
    """The figure ``kind`` of one cell, drawn on this thread's figure of that kind (a new one the first time).

    Call inside :func:`_style`. The figure is only valid until the next call for the same kind.
    """
    figures = _REUSED.__dict__.setdefault("figures", {})
    fig = figures.pop(kind, None)
    fig = FIGURE_BUILDERS[kind](runs, fig=None if fig is None else _empty_figure(fig))
    figures[kind] = fig  # kept only once built without error
    return fig


# ---------------------------------------------------------------------------
# the summary heat map
# ---------------------------------------------------------------------------
def summary_figure(df, metric: str = "ss_rms_error", unit: str = "m",
                   label: str = "steady-state RMS position error, last 10 s") -> Figure:
    """Heat map of ``metric`` for controller (rows) x (case, disturbance) (columns), log colour scale.

    ``df`` is the metrics table (:func:`bench.analysis.table.metrics_table`). The image
    (``ax.images[0]``) holds the values, NaN where a run is missing or did not
    finish; such cells are hatched grey and say the status and end time.
    """
    import matplotlib
    import matplotlib.patches
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.colors import LogNorm
    from matplotlib.figure import Figure

    with _style({"axes.grid": False}):
        controllers = controller_order(df["controller"])
        cases = case_order(df["case"])
        dists = disturbance_order(df["disturbance"])
        cols = [(c, d) for c in cases for d in dists]
        values = np.full((len(controllers), len(cols)), np.nan)
        status = {}
        for row in df.itertuples(index=False):
            i, j = controllers.index(row.controller), cols.index((row.case, row.disturbance))
            status[(i, j)] = (row.status, float(row.t_end))
            v = getattr(row, metric)
            if row.status == "ok" and v is not None and np.isfinite(v):
                values[i, j] = v
        fig = Figure(figsize=FIGURE_SIZES["summary"], dpi=DPI, layout="constrained")
        FigureCanvasAgg(fig)
        ax = fig.add_subplot()
        pos = values[np.isfinite(values) & (values > 0)]
        vmin = float(pos.min()) if len(pos) else 1e-3
        vmax = float(pos.max()) if len(pos) else 1.0
        if vmax <= vmin:
            vmin, vmax = vmin / 10, vmax * 10
        vmin = 10.0 ** math.floor(math.log10(vmin))
        vmax = 10.0 ** math.ceil(math.log10(vmax))
        norm = LogNorm(vmin=vmin, vmax=vmax)
        cmap = matplotlib.colormaps["viridis"].with_extremes(bad="#eeeeee")
        shown = np.where(values > 0, values, vmin)
        im = ax.imshow(np.ma.masked_invalid(shown), cmap=cmap, norm=norm, aspect="auto", interpolation="nearest")
        im.set_array(np.ma.masked_invalid(values))  # the data, unclipped, for readers of the image
        for i in range(len(controllers)):
            for j in range(len(cols)):
                v = values[i, j]
                if np.isfinite(v):
                    rgba = cmap(norm(max(v, vmin)))
                    light = 0.299 * rgba[0] + 0.587 * rgba[1] + 0.114 * rgba[2] > 0.5
                    ax.text(j, i, f"{v:.2g}", ha="center", va="center", fontsize=7.5,
                            color="black" if light else "white")
                else:
                    st = status.get((i, j))
                    text = "no run" if st is None else f"{st[0]}\n{st[1]:.2f} s"
                    ax.add_patch(matplotlib.patches.Rectangle((j - 0.5, i - 0.5), 1, 1, fill=False, hatch="///",
                                                              edgecolor="#999999", linewidth=0))
                    ax.text(j, i, text, ha="center", va="center", fontsize=7, color="#b00000")
        ax.set_yticks(range(len(controllers)), controllers)
        ax.set_xticks(range(len(cols)), [d for _, d in cols], rotation=30, ha="right")
        for k in range(1, len(cases)):
            ax.axvline(k * len(dists) - 0.5, color="white", linewidth=3)
        top = ax.secondary_xaxis("top")
        centres = [cols.index((c, next(d for cc, d in cols if cc == c))) + (sum(cc == c for cc, _ in cols) - 1) / 2
                   for c in cases]
        top.set_xticks(centres, [case_label(c).split(":")[0] + f" ({c})" if c in CASE_NUMERALS else c
                                 for c in cases])
        top.tick_params(length=0)
        cbar = fig.colorbar(im, ax=ax, pad=0.01)
        cbar.set_label(f"{metric} ({unit}), log scale")
        ax.set_title(f"{label} ({unit}); hatched: run stopped early (status, end time)", fontsize=10)
        return fig


# ---------------------------------------------------------------------------
# saving
# ---------------------------------------------------------------------------
def _save(fig: Figure, path: Path) -> Path:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=DPI, metadata={"Software": None})
    return path


def save_figure(fig: Figure, path: str | Path) -> Path:
    """Write ``fig`` as PNG at :data:`DPI`, atomically, without metadata (deterministic bytes)."""
    with _style():
        return _save(fig, Path(path))


def render_cell(runs: Sequence[Run], figures_dir: str | Path) -> list[Path]:
    """Build and save the five figures of one case x disturbance; returns their paths.

    The bytes are those of :func:`save_figure` of :func:`build_figure`; the
    figures are drawn on this thread's reused figures (see "Speed" above).
    """
    runs = list(runs)
    case, dist, _, _ = _cell(runs)
    out = []
    kinds = KINDS + (PLANT_KINDS if plant_inputs(runs) is not None else ())
    with _style():
        for kind in kinds:
            fig = _draw_cell_figure(kind, runs)
            out.append(_save(fig, Path(figures_dir) / cell_figure_name(case, dist, kind)))
    return out


def cpu_count() -> int:
    """The CPUs this process may run on."""
    try:
        return len(os.sched_getaffinity(0)) or 1
    except (AttributeError, OSError):  # pragma: no cover - not on Linux
        return os.cpu_count() or 1


def auto_workers(n_cells: int) -> int:
    """Processes worth starting for ``n_cells``: one per CPU (at most 4), at most one a cell; 1 on one CPU.

    A worker costs ~0.6 s of CPU to start (imports, fonts) and then draws a
    cell in ~0.4 s, so from 2 CPUs on a pool pays for the 12 cells of the
    matrix, even when other work shares the CPUs (it takes a larger share).
    The choice changes the time taken, never the files.
    """
    return max(1, min(cpu_count(), n_cells, 4))


def _render_cell_runs(runs: Sequence[Run], figures_dir: str) -> list[str]:
    """Worker: render one cell's figures (in a child process when a pool is used)."""
    return [str(p) for p in render_cell(runs, figures_dir)]


def _render_summary(df, path: str) -> str:
    """Worker: the summary heat map of the metrics table ``df``."""
    return str(save_figure(summary_figure(df), path))


def _worker_init(gc_thresholds: tuple[int, int, int]) -> None:
    """Each worker process, once: matplotlib imported, fonts and mathtext loaded, before the first cell arrives.

    The collector is tuned as in the process that started the workers
    (``gc_thresholds``: the ``bench`` process's, see :mod:`bench.cli`), and
    frozen at exit: a spawned worker ends with a full interpreter shutdown,
    which would otherwise collect all of matplotlib's objects on the way out
    (~0.2 s that :meth:`CellRenderer.close` waits for).
    """
    import atexit
    import gc

    gc.set_threshold(*gc_thresholds)
    atexit.register(gc.freeze)
    with _style():
        fig = _new_figure("path")
        ax = fig.add_subplot()
        ax.set_ylabel(r"$\tau_u$ (N)")
        fig.canvas.draw()


def _ready() -> bool:
    return True


STAGING_PREFIX = ".incoming-"  #: a CellRenderer's staging folder under ``figures/`` (removed by close())


class CellRenderer:
    """Worker processes (``spawn``) that render cells' figures, started before the runs exist.

    ``bench run`` starts one before simulating, so the workers' start-up
    (imports, fonts) overlaps the simulation, hands it the runs from memory
    as soon as they are simulated (:meth:`submit`), and lets
    :func:`write_figures` collect the files after the logs are written: the
    figures are drawn while the logs are written. The files are those of
    :func:`render_cell` in this process (see :func:`write_figures`).

    The workers write into a staging folder, ``figures/.incoming-*``;
    :meth:`collect` moves the files into ``figures/`` (one rename each), so a
    run that fails before its report is written leaves the report as it was.
    Use as a context manager, or call :meth:`close` (which removes the staging
    folder).
    """

    def __init__(self, workers: int = 2):
        import gc

        from bench.logs.atomic import spawn_context  # Ctrl-C does not reach the workers: bench stops them

        self.workers = max(1, int(workers))
        self._pool = ProcessPoolExecutor(self.workers, mp_context=spawn_context(),
                                         initializer=_worker_init, initargs=(gc.get_threshold(),))
        self._pool.submit(_ready)  # the first task starts every worker (spawn): they warm up now
        self._cells: dict[tuple[str, str], Any] = {}  # (case, disturbance) -> future of its files
        self._summary = None  # future of the summary's file
        self._staging: Path | None = None

    def _stage(self, figures_dir: Path) -> Path:
        if self._staging is None:
            figures_dir.mkdir(parents=True, exist_ok=True)
            self._staging = Path(tempfile.mkdtemp(prefix=STAGING_PREFIX, dir=figures_dir))
        return self._staging

    def submit(self, runs: Iterable[Run], reports_dir: str | Path, df=None) -> None:
        """Start rendering the cells of ``runs`` (:class:`Run`) for ``<reports_dir>/figures/``.

        With ``df``, the metrics table of these runs, the summary heat map too
        (first: it is the longest figure, and would otherwise be drawn last,
        by one worker while the others wait).
        """
        staging = self._stage(Path(reports_dir) / "figures")
        if df is not None and len(df):
            self.summary(df)
        for key, cell in group_cells(runs).items():
            self._cells[key] = self._pool.submit(_render_cell_runs, cell, str(staging))

    @property
    def submitted(self) -> bool:
        return bool(self._cells)

    def summary(self, df) -> None:
        """Start rendering the summary heat map of ``df``, unless :meth:`submit` already did."""
        if self._summary is None:
            if self._staging is None:
                raise RuntimeError("CellRenderer.summary: submit() the runs first")
            self._summary = self._pool.submit(_render_summary, df, str(self._staging / SUMMARY_NAME))

    def collect(self, figures_dir: str | Path) -> tuple[dict[tuple[str, str], dict[str, Path]], Path | None]:
        """``(cells, summary)``: the files, moved into ``figures_dir`` once all are drawn.

        ``cells`` maps each submitted ``(case, disturbance)``, in paper order,
        to ``{kind: path}``; ``summary`` is the heat map's path (``None`` if
        none was asked for). A worker's error is raised here, before anything
        is moved.
        """
        figures_dir = Path(figures_dir)
        cases = case_order(c for c, _ in self._cells)
        dists = disturbance_order(d for _, d in self._cells)
        order = sorted(self._cells, key=lambda k: (cases.index(k[0]), dists.index(k[1])))
        drawn = {k: [Path(p) for p in self._cells[k].result()] for k in order}
        summary = Path(self._summary.result()) if self._summary is not None else None

        def move(path: Path) -> Path:
            final = figures_dir / path.name
            os.replace(path, final)
            return final

        cells = {k: dict(zip(KINDS + PLANT_KINDS, map(move, files))) for k, files in drawn.items()}
        return cells, (move(summary) if summary is not None else None)

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)
        if self._staging is not None:
            shutil.rmtree(self._staging, ignore_errors=True)

    def __enter__(self) -> CellRenderer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def write_figures(runs: str | Path | Iterable[Run] | Iterable[tuple[Any, Mapping[str, Any]]],
                  reports_dir: str | Path, df=None, workers: int | None = None, prune: bool = True,
                  renderer: CellRenderer | None = None) -> dict[str, Any]:
    """Render every figure of a results folder under ``<reports_dir>/figures/``.

    ``runs`` is the results folder, or its runs already loaded (``(trace,
    summary)`` pairs from :func:`bench.logs.results.load_runs`, or :class:`Run`).
    The 5 figures of each case x disturbance are rendered by a pool of
    ``workers`` processes (default :func:`auto_workers`: one per CPU, at
    most one per cell; ``workers=1`` renders in this process), or by
    ``renderer``'s processes (the cells it was already given by
    :meth:`CellRenderer.submit`, else these runs). Each file depends only on
    its cell's runs and is drawn in the fixed style, so the bytes are the same
    whatever the parallelism. ``df`` is the metrics table for the summary
    figure (computed if not given). With ``prune``, PNGs in ``figures/`` that
    this call did not write (cells no longer in the results folder) are
    removed.

    Like any code using :mod:`multiprocessing` with the ``spawn`` start method
    (chosen over ``fork``, unsafe once pyarrow's threads run), a script
    calling this with ``workers != 1`` must guard its entry point with
    ``if __name__ == "__main__":``; the ``bench`` command does.

    Returns ``{"cells": {(case, disturbance): {kind: path}}, "summary": path}``.
    """
    from bench.analysis.table import metrics_table
    from bench.logs.results import load_runs

    if isinstance(runs, (str, Path)):
        pairs = load_runs(runs)
        runs = runs_from_pairs(pairs)
    else:
        runs = list(runs)
        pairs = None
        if runs and not isinstance(runs[0], Run):
            pairs, runs = runs, runs_from_pairs(runs)
    figures_dir = Path(reports_dir) / "figures"
    if df is None:
        df = metrics_table(pairs if pairs is not None else ((r.columns, r.summary) for r in runs))
    own = None
    if renderer is None:
        n = len(group_cells(runs))
        workers = auto_workers(n) if workers is None else max(1, min(workers, n))
        if workers > 1:
            renderer = own = CellRenderer(workers)
    try:
        if renderer is not None:
            if not renderer.submitted:
                renderer.submit(runs, reports_dir, df=df)
            elif len(df):
                renderer.summary(df)
            out_cells, summary = renderer.collect(figures_dir)
        else:
            cells = group_cells(runs)
            out_cells = {k: dict(zip(KINDS + PLANT_KINDS, render_cell(cell, figures_dir))) for k, cell in cells.items()}
            summary = save_figure(summary_figure(df), figures_dir / SUMMARY_NAME) if len(df) else None
    finally:
        if own is not None:
            own.close()
    if prune and figures_dir.is_dir():
        keep = {p for files in out_cells.values() for p in files.values()} | ({summary} if summary else set())
        for stale in figures_dir.glob("*.png"):
            if stale not in keep:
                stale.unlink()
        for stale in figures_dir.glob(f"{STAGING_PREFIX}*"):  # left by a renderer that never closed (killed)
            if renderer is None or stale != renderer._staging:
                shutil.rmtree(stale, ignore_errors=True)
    return {"cells": out_cells, "summary": summary}
