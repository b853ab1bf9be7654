# The two commands of the README: `make bench` (the main job) and `make test`.
# Each creates the virtual environment it needs from pyproject.toml.
PYTHON ?= python3
VENV   ?= .venv
BIN     = $(VENV)/bin
STAMP   = $(VENV)/.installed-stamp
CI_OUT ?= build/ci-runs
# pytest's worker processes (pytest-xdist): one per core of the 2-core machine the suite is sized for
TEST_WORKERS ?= 2
# numba threads per process in `make test`: 1, so every compiled loop is built once, serial (its parallel twin costs
# about 27 s of CPU more to compile, cold); tests/test_harness.py::test_the_parallel_loop_equals_the_serial_loop runs
# the parallel one on 2 threads in a process of its own. `make bench` keeps every core.
TEST_NUMBA_THREADS ?= 1
# Which tests: every one when CI is set (CI=true, as .ci/run sets it and CI services do); on a developer machine the
# end-to-end checks marked `slow` (whole commands, long runs: tests/conftest.py's SLOW) are left out.
# `make test CI=true` runs them here too.
PYTEST_SELECT = $(if $(filter-out 0 false no,$(CI)),,-m "not slow")

.PHONY: bench test venv clean

venv: $(STAMP)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

bench: $(STAMP)
	$(BIN)/bench run --all

# The full matrix into a scratch folder (the committed report is not touched) with its report, without the
# recordings (nothing reads them here; tests/test_logs.py writes and verifies every kind on the whole matrix),
# the paper's claims on it, then the unit tests (the fuzz tests among them; with CI set the `slow`
# end-to-end checks too: PYTEST_SELECT), on TEST_WORKERS processes; a module's tests stay on one worker (--dist loadfile),
# so a module's fixture is computed once. The compiled loops the matrix builds (serial, TEST_NUMBA_THREADS) are the
# ones the tests load from the cache.
# Then the wheel on its own: built, installed (not editable) into a fresh venv, one cell run from it.
test: export NUMBA_NUM_THREADS = $(TEST_NUMBA_THREADS)
test: $(STAMP)
	rm -rf $(CI_OUT)
	$(BIN)/bench run --all --out $(CI_OUT)/runs --reports-dir $(CI_OUT)/reports --no-recordings
	$(BIN)/bench check $(CI_OUT)/runs
	$(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist loadfile $(PYTEST_SELECT)
	.ci/wheel-check $(abspath $(BIN))/python $(abspath $(CI_OUT))/wheel

clean:
	rm -rf $(VENV) build
