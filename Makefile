# asgard: `make run` reproduces (small scale), `make test` runs the test suite. Both set up .venv first.
PY ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
DEV_STAMP := $(VENV)/.installed-dev

.PHONY: setup run test test-slow lint bench clean

# the package and its runtime dependencies: all `make run` needs
$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q "torch==2.13.0"
	$(BIN)/pip install -q -e .
	@touch $(STAMP)

# the test, lint and benchmark tools on top (pytest, ruff, pybullet, stable-baselines3, onnx, onnxruntime)
$(DEV_STAMP): $(STAMP)
	$(BIN)/pip install -q -e ".[dev]"
	@touch $(DEV_STAMP)

setup: $(DEV_STAMP)

run: $(STAMP)
	$(BIN)/asgard reproduce --preset quick --workers 2

test: $(DEV_STAMP)
	$(BIN)/ruff check src tests benchmarks
	$(BIN)/python -m pytest -q -m "not slow"

test-slow: $(DEV_STAMP)
	$(BIN)/python -m pytest -q -m slow

lint: $(DEV_STAMP)
	$(BIN)/ruff check src tests benchmarks

bench: $(DEV_STAMP)
	$(BIN)/python benchmarks/bench_sim.py

clean:
	rm -rf $(VENV) runs .pytest_cache .ruff_cache
