"""The figures of one case x disturbance, one builder per kind (path, errors, velocities, controls, inputs).

Each builder (:data:`FIGURE_BUILDERS`) draws one kind of :data:`~bench.report.figure_style.KINDS`
(and the plant's :data:`~bench.report.figure_style.PLANT_KINDS`) for the runs of one cell on a fresh
figure, or on an emptied one reused from the previous cell (:func:`_empty_figure`,
:func:`_draw_cell_figure`); :func:`build_figure` is the public door. The drawing rules are those of
:mod:`bench.report.figures` (its docstring). Re-exported by :mod:`bench.report.figures`.
"""

from __future__ import annotations

import logging
import math
import threading
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING

import numpy as np

from bench.report.figure_style import (KINDS, MIN_SAMPLES, REFERENCE_STYLE, SIGNAL_LABELS, SYMLOG_RATIO, Run, _cell,
                                       _finish_time_axes, _legend, _missing_note, _new_figure, _plot_run, _style,
                                       _time_axes, _title, _width, _ylabel, controller_colour)

if TYPE_CHECKING:  # matplotlib is imported where it is used (bench.report.figures, "Speed")
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D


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
