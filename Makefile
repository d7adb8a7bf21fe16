# qrl: `make demo` sets up and runs the main job on a small default; `make test` runs the tests.
PY ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: setup demo test test-slow test-all lint bench bench-gpu gpu-wheels results study \
	study-report study-hold study-hold-report clean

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

# On every core (pytest-xdist): the tests are single-threaded compiles and small programs.
test: $(STAMP)
	QRL_TEST_WARM_HOST=1 $(BIN)/python -m pytest -m "not slow" -n auto

test-slow: $(STAMP)
	$(BIN)/python -m pytest -m slow -n auto

test-all: $(STAMP)
	$(BIN)/python -m pytest

lint: $(STAMP)
	$(BIN)/ruff check qrl experiments benchmarks tests notebooks

bench: $(STAMP)
	$(BIN)/python -m benchmarks.run_all --qubits 5 10 15 --batch 32

# Rerun the CPU-sized headline rows from this commit (runs/results/<commit>/) and rewrite their
# tables in docs/results/ (about 10 minutes on 2 cores; `--quick` for a tiny check).
results: $(STAMP)
	$(BIN)/python -m experiments.results $(RESULTS_ARGS)

# The what-makes-it-learn study (docs/results/what-makes-it-learn.md): every arm into
# $(STUDY_ROOT), restartable (a finished arm is skipped, an interrupted one resumed; two
# `make study` share the arms; each finished arm's summary goes to docs/results/data/); then
# its tables and figures from the summaries.
STUDY_ROOT ?= runs/study
study: $(STAMP)
	$(BIN)/python -m experiments.study run --root $(STUDY_ROOT) $(STUDY_ARGS)
	$(BIN)/python -m experiments.study report --root $(STUDY_ROOT)

# ... its tables and figures from the summaries in docs/results/data/what-makes-it-learn/.
study-report: $(STAMP)
	$(BIN)/python -m experiments.study report

# The answers-that-hold study (docs/results/answers-that-hold.md), the same way: 100 seeds
# per CartPole arm in parts of 25 (several `make study-hold` share them).
HOLD_ROOT ?= runs/answers-that-hold
study-hold: $(STAMP)
	$(BIN)/python -m experiments.study run --study answers-that-hold --root $(HOLD_ROOT) \
		$(STUDY_ARGS)
	$(BIN)/python -m experiments.study report --study answers-that-hold

study-hold-report: $(STAMP)
	$(BIN)/python -m experiments.study report --study answers-that-hold

# The prepared GPU check (docs/gpu.md): one JSON in $(GPU_OUT), at most 8 minutes on one GPU.
# It runs with .venv's python where there is one, else python3 (a GPU image's own).
GPU_OUT ?= runs/gpu-check
GPU_PY ?= $(if $(wildcard $(BIN)/python),$(BIN)/python,python3)
bench-gpu:
	$(GPU_PY) -m benchmarks.gpu --out $(GPU_OUT)

# Wheels (Python 3.12, manylinux x86-64) of what the check needs beyond a CUDA image with JAX,
# flax, optax, chex, orbax, numpy, matplotlib and tensorboard: saved in .whl/ (git-ignored).
WHEEL_PY ?= 3.12
GPU_WHEELS ?= ale-py==0.12.1 gymnasium==1.3.0 farama-notifications==0.0.6 gymnax==1.1.0 \
	tensorboardX==2.6.5 cirq-core==1.7.0 duet==0.2.9
gpu-wheels:
	$(PY) -m pip download -q --no-deps --only-binary=:all: --python-version $(WHEEL_PY) \
		--implementation cp --platform manylinux_2_28_x86_64 --platform manylinux_2_27_x86_64 \
		--platform manylinux_2_17_x86_64 --platform manylinux2014_x86_64 \
		--platform manylinux1_x86_64 -d .whl $(GPU_WHEELS)
	ls .whl

clean:
	rm -rf $(VENV) runs figures .pytest_cache
