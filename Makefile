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

.PHONY: setup test bench sweep reproduce-figures figures clean

setup: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e ".[dev]"
	touch $(STAMP)

test: $(STAMP)
	$(BIN)/ruff format --check . && $(BIN)/ruff check . && JAX_PLATFORMS=cpu $(BIN)/python -m pytest -q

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
