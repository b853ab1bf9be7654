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

Modules: this one holds the summary heat map, saving and the parallel rendering
(:func:`render_cell`, :class:`CellRenderer`, :func:`write_figures`); the figures'
vocabulary (runs, orders, colours, labels, sizes, style) is
:mod:`bench.report.figure_style`, the builders of each kind
:mod:`bench.report.figure_kinds`. Both are re-exported here.
"""

from __future__ import annotations

import math
import os
import shutil
import tempfile
from collections.abc import Iterable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from bench.logs.atomic import atomic_path
# the two seams' names, re-exported: importers and plugins keep `from bench.report.figures import ...`
from bench.report.figure_kinds import (FIGURE_BUILDERS, _draw_cell_figure, build_figure, control_scale,  # noqa: F401
                                       controls_figure, inputs_figure, path_figure, plant_inputs,
                                       position_errors_figure, velocities_figure, velocity_errors_figure)
from bench.report.figure_style import (CASE_NUMERALS, CASE_ORDER, CONTROLLER_COLOURS, DISTURBANCE_ORDER,  # noqa: F401
                                       DISTURBED_FIGURES, DISTURBED_OFFSETS, DPI, FIGURE_SIZES, KIND_TITLES, KINDS,
                                       LEGEND_ROW_CHARS, LINE_WIDTHS, MARGINS, MIN_SAMPLES, NOMINAL_FIGURES,
                                       NOMINAL_OFFSETS, PLANT_KINDS, REFERENCE_STYLE, SIGNAL_LABELS, STATUS_MARK, STYLE,
                                       SUMMARY_NAME, SYMLOG_RATIO, TITLE_EM, TITLE_LINE, Run, _cell, _new_figure,
                                       _style, case_label, case_order, cell_figure_name, controller_colour,
                                       controller_order, disturbance_label, disturbance_order, figure_pixels,
                                       group_cells, paper_figure, paper_figure_text, runs_from_pairs)

if TYPE_CHECKING:  # matplotlib is imported where it is used (see "Speed" above)
    from matplotlib.figure import Figure

__all__ = [
    "CASE_ORDER", "CONTROLLER_COLOURS", "DISTURBANCE_ORDER", "DPI", "FIGURE_BUILDERS", "FIGURE_SIZES", "KINDS",
    "SUMMARY_NAME", "CellRenderer", "Run", "auto_workers", "build_figure", "case_label", "case_order",
    "cell_figure_name", "control_scale", "controller_order", "controls_figure", "cpu_count", "disturbance_label",
    "disturbance_order", "figure_pixels", "group_cells", "paper_figure", "paper_figure_text", "path_figure",
    "PLANT_KINDS", "inputs_figure", "plant_inputs",
    "position_errors_figure", "render_cell", "runs_from_pairs", "save_figure", "summary_figure", "velocities_figure",
    "velocity_errors_figure", "write_figures",
]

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
