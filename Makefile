# Every target sets up what it needs: a .venv in the repository root, filled on first use.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-dev
PROFILE ?= quick
EXP ?= experiments/rastrigin.toml
# Computed results go to build/ (git ignores it): the committed results/ are never touched.
RESULTS ?= build/$(PROFILE)
export JAX_COMPILATION_CACHE_DIR ?= $(CURDIR)/.jax_cache

.PHONY: setup test test-slow test-all bench sweep reproduce-figures figures clean

setup: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e ".[dev]"
	touch $(STAMP)

# make test: lint and every test but the slow tier (pytest -m slow: learning runs,
# process boundaries, oracle recomputations); make test-slow: that tier; make test-all:
# both in one pytest run. CI (.ci/run) runs make test and make test-slow. The tests run
# in TEST_WORKERS processes (pytest-xdist; auto: one per core; 0: in this process), a
# test file in one process (its module fixtures built once). PYTEST_ARGS passes options
# to pytest, e.g. make test PYTEST_ARGS=--durations=50.
TEST_WORKERS ?= auto
PYTEST := JAX_PLATFORMS=cpu $(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist loadfile $(PYTEST_ARGS)

test: $(STAMP)
	$(BIN)/ruff format --check . && $(BIN)/ruff check . && $(PYTEST) -m "not slow"

test-slow: $(STAMP)
	$(PYTEST) -m slow

test-all: $(STAMP)
	$(BIN)/ruff format --check . && $(BIN)/ruff check . && $(PYTEST)

bench: $(STAMP)
	$(BIN)/python -m benchmarks.run

sweep: $(STAMP)
	$(BIN)/python -m jcps.sweep $(EXP) --profile $(PROFILE) --out $(RESULTS)/$(basename $(notdir $(EXP))) --resume

reproduce-figures: $(STAMP)
	$(BIN)/python -m jcps.reproduce --profile $(PROFILE) --results $(RESULTS)

figures: $(STAMP)
	$(BIN)/python -m jcps.figures $(RESULTS)

clean:
	rm -rf build .pytest_cache .ruff_cache
