# The two commands a new user needs: `make repro` (set up + run the pipeline) and `make test` (set up + tests).
SHELL := /bin/bash
PY ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
# Thread caps and offline switches: 2-core machines slow down 10-30x when torch and numpy oversubscribe, and
# nothing here may reach a model hub or phone home.
export OMP_NUM_THREADS ?= 1
export MKL_NUM_THREADS ?= 1
export TOKENIZERS_PARALLELISM ?= false
export HF_HUB_OFFLINE := 1
export TRANSFORMERS_OFFLINE := 1
export HF_DATASETS_OFFLINE := 1
export DVC_NO_ANALYTICS := 1
export PREFECT_SERVER_ANALYTICS_ENABLED := false
export MLFLOW_ENABLE_TELEMETRY := false
export DO_NOT_TRACK := 1
export PREFECT_HOME ?= $(CURDIR)/.prefect
# dvc.yaml stage commands say `python -m stages.<name>`: that must be the venv's python.
export PATH := $(CURDIR)/$(BIN):$(PATH)

.PHONY: setup repro reproduce test test-all test-gpu quality format bench mutate mlflow-ui prefect-ui clean

setup: $(STAMP)

# Re-installs only when the lock or the project metadata changes.
$(STAMP): requirements/lock.txt pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade "pip>=25" setuptools wheel
	$(BIN)/python -m pip install -q -c requirements/lock.txt -e ".[dev]"
	touch $(STAMP)

repro: setup
	$(BIN)/dvc repro

test: setup
	$(BIN)/python -m pytest -q

# The multi-seed demo study (docs/demo.md): `make reproduce`, or e.g. `make reproduce SEEDS=0 ARGS="--variants no_kl"`.
SEEDS ?= 0 1 2
reproduce: setup
	$(BIN)/python -m flows.reproduce --seeds $(SEEDS) $(ARGS)

test-all: setup
	$(BIN)/python -m pytest -q -m "not gpu"

test-gpu: setup
	$(BIN)/python -m pytest -q -m gpu

quality: setup
	$(BIN)/ruff check src stages flows tests benchmarks
	$(BIN)/ruff format --check src stages flows tests benchmarks

format: setup
	$(BIN)/ruff format src stages flows tests benchmarks
	$(BIN)/ruff check --fix src stages flows tests benchmarks

bench: setup
	for b in benchmarks/bench_*.py; do echo "== $$b"; $(BIN)/python $$b || exit 1; done

# Mutation testing (docs/mutation.md): mutmut on metrics/, rewards/, answer.py and boxes.py ([tool.mutmut] in
# pyproject.toml), each mutant against the unit tests that cover it. The whole scope is ~5,100 mutants, more than
# one sitting on 2 cores, so a run is time-boxed (MUTATE_TIMEOUT, stopped with SIGINT) and the next run resumes
# from the results kept in mutants/. MUTANTS narrows it: make mutate MUTANTS='autodrive_p3.metrics.scores*'
MUTANTS ?= *
MUTATE_TIMEOUT ?= 28m
mutate: setup
	-timeout -s INT $(MUTATE_TIMEOUT) $(BIN)/mutmut run --max-children 2 '$(MUTANTS)'
	$(BIN)/python benchmarks/mutation_score.py '$(MUTANTS)'

# MLflow 3.18's UI opens in its GenAI view (a browser-wide setting) whatever the experiment's type tag says; the
# printed URL (workflowType=machine_learning) opens the experiment on its training runs (docs/desk.md).
mlflow-ui: setup
	@echo "MLflow UI, training runs: $$($(BIN)/python -m autodrive_p3.tracking --ui-url)"
	$(BIN)/mlflow ui --host 127.0.0.1 --port 5000 --workers 1 --backend-store-uri "$$($(BIN)/python -m autodrive_p3.tracking)"

prefect-ui: setup
	$(BIN)/prefect server start --host 127.0.0.1 --port 4200

clean:
	rm -rf .pytest_cache .ruff_cache mutants
