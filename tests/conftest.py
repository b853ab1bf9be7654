"""Shared fixtures: the paper's full-length runs of ``smc``, simulated once per session; a fake plugin
distribution installed for one test (:func:`install_plugin_distribution`)."""

from __future__ import annotations

import sys
import textwrap

import pytest

from bench import registry
from bench.sim.harness import simulate_batch
from bench.scenarios import SimSettings

CASES = ("line", "offset-line", "circle")
DISTURBANCES = ("none", "constant", "sinusoidal", "pulse")


@pytest.fixture(scope="session")
def smc_matrix():
    """``{(case, disturbance): RunResult}`` for the paper's law, 30 s runs, default steps."""
    from controllers.smc import PaperSMC

    cells = [(c, d) for c in CASES for d in DISTURBANCES]
    results = simulate_batch(
        PaperSMC(),
        [registry.cases.get(c) for c, _ in cells],
        [registry.disturbances.get(d) for _, d in cells],
        settings=SimSettings(),
    )
    return {cell: r for cell, r in zip(cells, results)}


def install_plugin_distribution(tmp_path, monkeypatch, module: str, source: str, distribution: str,
                                group: str, entry_points: str):
    """Install, for one test, a distribution ``distribution`` whose module ``module`` holds ``source`` and whose
    ``entry_points`` (lines ``name = module:attr``) are declared in ``group``; the controllers' registry (in
    :mod:`bench.registry` and as the planner sees it) becomes a fresh one reading ``group``. Returns it."""
    from bench.registry import Registry

    (tmp_path / f"{module}.py").write_text(textwrap.dedent(source))
    dist = tmp_path / f"{module}-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {distribution}\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text(f"[{group}]\n" + textwrap.dedent(entry_points).strip() + "\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delitem(sys.modules, module, raising=False)
    fresh = Registry("controller", group, name_attr="name")
    monkeypatch.setattr(registry, "controllers", fresh)
    import bench.studies.matrix as matrix

    monkeypatch.setattr(matrix.registry, "controllers", fresh)
    return fresh
