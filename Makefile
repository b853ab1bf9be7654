# The two commands of the README: `make bench` (the main job) and `make test`.
# Each creates the virtual environment it needs from pyproject.toml.
PYTHON ?= python3
VENV   ?= .venv
BIN     = $(VENV)/bin
STAMP   = $(VENV)/.installed-stamp
CI_OUT ?= build/ci-runs
# pytest's worker processes (pytest-xdist): one per core of the 2-core machine the suite is sized for
TEST_WORKERS ?= 2

.PHONY: bench test venv clean

venv: $(STAMP)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

bench: $(STAMP)
	$(BIN)/bench run --all

# The full matrix into a scratch folder (the committed report is not touched),
# the paper's claims on it, then the unit tests (the fuzz tests among them), all of them (the `slow`
# end-to-end checks too), on TEST_WORKERS processes; a module's tests stay on one worker (--dist loadfile),
# so a module's fixture is computed once.
# Then the wheel on its own: built, installed (not editable) into a fresh venv, one cell run from it.
test: $(STAMP)
	rm -rf $(CI_OUT)
	$(BIN)/bench run --all --out $(CI_OUT)/runs --reports-dir $(CI_OUT)/reports
	$(BIN)/bench check $(CI_OUT)/runs
	$(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist loadfile
	.ci/wheel-check $(abspath $(BIN))/python $(abspath $(CI_OUT))/wheel

clean:
	rm -rf $(VENV) build
