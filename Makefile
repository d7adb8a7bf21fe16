# qrl: `make demo` sets up and runs the main job on a small default; `make test` runs the tests.
PY ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: setup demo test test-slow test-all lint bench clean

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[test]'
	touch $(STAMP)

setup: $(STAMP)

demo: $(STAMP)
	rm -rf runs/demo
	$(BIN)/python -m experiments.cartpole --variant D5D --seeds 2 --steps 40000 \
		--eval-every 5000 --out runs/demo
	$(BIN)/python -m experiments.plot runs/demo

test: $(STAMP)
	$(BIN)/python -m pytest -m "not slow"

test-slow: $(STAMP)
	$(BIN)/python -m pytest -m slow

test-all: $(STAMP)
	$(BIN)/python -m pytest

lint: $(STAMP)
	$(BIN)/ruff check qrl experiments benchmarks tests

bench: $(STAMP)
	$(BIN)/python -m benchmarks.run_all --qubits 5 10 15 --batch 32

clean:
	rm -rf $(VENV) runs figures .pytest_cache
