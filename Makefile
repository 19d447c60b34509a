# Two commands on a fresh machine: `make test` and `make train`.
# Both create .venv if missing, install torch 2.13.0 (the CPU build on this machine) first and
# then the project with its dev and ray extras (ray: hydra/launcher=ray, ~20 s to install, its
# test ~20 s); re-running them is quick (a stamp file records the set-up).
PY      ?= python3
VENV    ?= .venv
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.installed-stamp
TORCH   ?= torch==2.13.0
export WANDB_MODE ?= offline

.PHONY: setup test lint train bench clean

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip

$(STAMP): pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install -q "$(TORCH)"
	$(BIN)/python -m pip install -q -e ".[dev,ray]"
	touch $(STAMP)

setup: $(STAMP)

# pytest exit code 5 ("no tests collected") is a failure here, like any non-zero code.
# One OpenMP thread per process by default: on 2 shared cores, oversubscribed threads slow torch
# several-fold. TEST_WORKERS pytest-xdist processes (default 2, one per core of this machine;
# TEST_WORKERS=0 runs in this process), each test file on one worker (--dist loadfile: module
# fixtures, such as the trained policies of test_training.py, are built once).
TEST_WORKERS ?= 2
test: setup lint
	OMP_NUM_THREADS=$${OMP_NUM_THREADS:-1} $(BIN)/python -m pytest -q --durations=15 \
		-n $(TEST_WORKERS) --dist loadfile

# ruff, then the layer contract (import-linter, [tool.importlinter] in pyproject.toml)
lint: setup
	$(BIN)/ruff check marl_irs train eval tests
	$(BIN)/lint-imports

train: setup
	$(BIN)/python train/sac.py env.n_uav=1

bench: setup
	$(BIN)/python eval/bench_channel.py
	$(BIN)/python eval/bench_assignment.py
	$(BIN)/python eval/bench_env.py

clean:
	rm -rf $(VENV) outputs multirun .pytest_cache
