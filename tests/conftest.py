"""Shared fixtures: the paper's full-length runs of ``smc``, simulated once per session; a fake plugin
distribution installed for one test (:func:`install_plugin_distribution`); the ``slow`` marker on the end-to-end
checks listed in :data:`SLOW`.

``make test`` runs the tests on two worker processes (``pytest -n 2 --dist loadfile``: a module's tests, and so
its module-scoped fixtures, stay in one worker), each with one numba thread (below): on a developer machine
``-m "not slow"``, with ``CI`` set (``CI=true make test``; the CI runs ``.ci/run``, which calls ``make test``,
with ``CI=true``) every test, the slow ones too.
The caches the workers share (numba's compiled loops, the LQR designs, the NMPC's generated code, under
``$AUV_BENCH_CACHE``) are written atomically (a temporary file renamed into place), so two workers compiling the
same loop both succeed and the second write wins.
"""

from __future__ import annotations

import os
import sys
import textwrap

# One numba thread per test process (set before numba is first imported; inherited by the `bench` subprocesses the
# tests start). The suite runs on two worker processes, one per core of the 2-core machine it is sized for, so a
# second thread in each buys nothing; and with one thread a batch runs the compiled loop's serial dispatcher, so each
# loop is compiled once (serial, about 10 s of CPU cold) instead of twice (serial for single runs, parallel for
# batches: about 27 s more). Both dispatchers call the same per-element function (``run_one``, the element's whole
# run), so a batch's results are the same; tests/test_harness.py::test_the_parallel_loop_equals_the_serial_loop
# runs the parallel one, in a process of its own with two threads. A value set outside (``NUMBA_NUM_THREADS=2
# pytest ...``) is kept.
os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import pytest  # noqa: E402

from bench import registry  # noqa: E402
from bench.sim.harness import simulate_batch  # noqa: E402
from bench.scenarios import SimSettings  # noqa: E402

CASES = ("line", "offset-line", "circle")
DISTURBANCES = ("none", "constant", "sinusoidal", "pulse")

#: End-to-end checks of whole commands and long runs (several seconds each on 2 cores), marked ``slow``: a test
#: file (every test in it), ``file::test`` (every parametrisation), or the start of a parametrised node id up to
#: ``[`` and a prefix of its parameters (``...[nmpc-``). ``make test`` runs them when ``CI`` is set (``.ci/run``).
SLOW = (
    "tests/test_api.py::test_run_matrix_is_the_metrics_table_and_writes_nothing",
    "tests/test_controllers.py::test_every_controller_on_every_case_meets_its_claim[nmpc-",
    "tests/test_engine.py::test_numba_equals_numpy",
    "tests/test_examples.py",
    "tests/test_fuzz.py::test_fuzz_suite_files",
    "tests/test_realistic.py::test_harness_equals_the_reference_loop_saturated_rate_limited_lagged_noisy",
    "tests/test_realistic.py::test_run_prints_and_stores_feasibility_warnings",
    "tests/test_realistic.py::test_realistic_suite_runs_on_prestero2001_with_controllers_on_paper",
    "tests/test_robustness.py::test_a_report_of_an_unchanged_folder_is_byte_identical",
    "tests/test_robustness.py::test_the_memory_estimate_holds_on_a_real_run",
)


def pytest_collection_modifyitems(config, items):
    """The ``slow`` marker on the tests :data:`SLOW` names."""
    def named(node: str, entry: str) -> bool:
        if "[" in entry:  # a parametrised test, its parameters starting so
            return node.startswith(entry)
        return node == entry or node.startswith(entry + ("::" if entry.endswith(".py") else "["))

    for item in items:
        if any(named(item.nodeid, entry) for entry in SLOW):
            item.add_marker(pytest.mark.slow)


@pytest.fixture(scope="session")
def smc_matrix():
    """``{(case, disturbance): RunResult}`` for the paper's law, 30 s runs, default steps."""
    from bench.controllers.smc import PaperSMC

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
