"""The figures' vocabulary: the runs they are drawn from, their order, colours, labels, sizes and style.

What every figure of :mod:`bench.report.figures` shares, and what the results page
(:mod:`bench.report.page`) reads to name them: :class:`Run` (one run's trace and
status, :func:`runs_from_pairs`, :func:`group_cells`), the order of cases,
disturbances and controllers, the colour of each controller, the paper's figure
numbers (:func:`paper_figure`), the labels of cases, disturbances and signals,
the figure sizes (:data:`FIGURE_SIZES` at :data:`DPI`, :func:`figure_pixels`), the
fixed drawing style (:data:`STYLE`, :func:`_style`) and the drawing helpers the
builders of :mod:`bench.report.figure_kinds` share (a fresh Agg figure, its
title, legend, time axes). Re-exported by :mod:`bench.report.figures`.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:  # matplotlib is imported where it is used (bench.report.figures, "Speed")
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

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
# drawing helpers the builders share (bench.report.figure_kinds)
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
