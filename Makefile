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

.PHONY: setup repro reproduce test test-all test-gpu test-distributed quality format bench mutate reference-fixtures \
	mlflow-ui prefect-ui prefect-deploy prefect-worker clean

setup: $(STAMP)

# Re-installs only when the lock or the project metadata changes. --no-cache-dir: the venv alone is ~7 GB (torch's
# CUDA wheels); pip's cache would hold a second copy of the downloads, and a CI machine once ran out of disk here.
$(STAMP): requirements/lock.txt pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --no-cache-dir --upgrade "pip>=25" setuptools wheel
	$(BIN)/python -m pip install -q --no-cache-dir -c requirements/lock.txt -e ".[dev]"
	touch $(STAMP)

repro: setup
	$(BIN)/dvc repro

# Two pytest workers (pytest-xdist), one per core; whole files go to one worker (--dist loadfile), so a module's
# fixture (the e2e `dvc repro`) runs once, in collection order (--no-loadscope-reorder: tests/conftest.py puts the
# e2e and multi-process files first, so the longest starts at once). TEST_WORKERS=0: no workers, one process.
TEST_WORKERS ?= 2
test: setup
	$(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist loadfile --no-loadscope-reorder

# The multi-seed demo study (docs/demo.md): `make reproduce`, or e.g. `make reproduce SEEDS=0 ARGS="--variants no_kl"`,
# `make reproduce ARGS="--lanes 2"` (two seeds at once, one per core).
SEEDS ?= 0 1 2
reproduce: setup
	$(BIN)/python -m flows.reproduce --seeds $(SEEDS) $(ARGS)

test-all: setup
	$(BIN)/python -m pytest -q -m "not gpu"

test-gpu: setup
	$(BIN)/python -m pytest -q -m gpu

# The two-"node" launches on 127.0.0.1 (gloo; DDP, DeepSpeed ZeRO-2 / ZeRO-3) and the Prefect worker runs.
test-distributed: setup
	$(BIN)/python -m pytest -q -m distributed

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
# from the results kept in mutants/. MUTANTS narrows it: make mutate MUTANTS='autodrive_p3.metrics.scores*'.
# MUTATE_CHILDREN: mutants run at once (2 = both cores; 1 when the machine is shared). mutmut re-runs every mutant
# named on its command line, so once mutants/ exists the run is given only the mutants of MUTANTS not killed yet
# (mutation_score.py --todo: not run, or survived); MUTATE_FRESH=1 re-runs them all (after editing the source).
MUTANTS ?= *
MUTATE_TIMEOUT ?= 28m
MUTATE_CHILDREN ?= 2
MUTATE_FRESH ?=
mutate: setup
	@# mutmut copies src/ and tests/ into mutants/ once, then re-mutates only the files of its scope: drop stale
	@# plain copies (no .meta beside: not mutated; params.default.yaml too) and tests/, so that it copies them again
	@if [ -d mutants/src ]; then rm -rf mutants/tests; find mutants/src -type f ! -name '*.meta' ! -name '*.spans' ! -path '*/__pycache__/*' | while read -r m; do \
		[ -e "$$m.meta" ] || cmp -s "src/$${m#mutants/src/}" "$$m" || rm -f "$$m"; done; fi
	-set -f; if [ -d mutants ] && [ -z "$(MUTATE_FRESH)" ]; then \
		names=$$($(BIN)/python benchmarks/mutation_score.py --todo '$(MUTANTS)') || exit 1; \
		if [ -z "$$names" ]; then echo "mutate: every mutant of $(MUTANTS) is killed"; exit 0; fi; \
	else names='$(MUTANTS)'; fi; \
	timeout -s INT $(MUTATE_TIMEOUT) $(BIN)/mutmut run --max-children $(MUTATE_CHILDREN) $$names
	$(BIN)/python benchmarks/mutation_score.py '$(MUTANTS)'

# The cross-checked reference fixtures (tests/fixtures/reference/README.md: the reference environment and its
# checkouts navsim-main, navsim-v1.1, nuplan, stp3, uniad under REF). Not part of setup: navsim, nuplan-devkit,
# ST-P3 and UniAD are source checkouts with their own pins, never dependencies of this project.
REF ?= .ref
REF_PY ?= $(REF)/venv/bin/python
reference-fixtures:
	PYTHONPATH=src:.:$(REF)/navsim-main:$(REF)/nuplan $(REF_PY) benchmarks/crosscheck_pdms.py --write-fixtures tests/fixtures/reference
	PYTHONPATH=src:.:$(REF)/navsim-v1.1:$(REF)/nuplan $(REF_PY) benchmarks/crosscheck_pdms.py --write-fixtures tests/fixtures/reference
	PYTHONPATH=src:.:$(REF)/stp3 $(REF_PY) benchmarks/open_loop_fixture.py --reference stp3
	PYTHONPATH=src:.:$(REF)/uniad $(REF_PY) benchmarks/open_loop_fixture.py --reference uniad

# MLflow 3.18's UI opens in its GenAI view (a browser-wide setting) whatever the experiment's type tag says; the
# printed URL (workflowType=machine_learning) opens the experiment on its training runs (docs/desk.md).
mlflow-ui: setup
	@echo "MLflow UI, training runs: $$($(BIN)/python -m autodrive_p3.tracking --ui-url)"
	$(BIN)/mlflow ui --host 127.0.0.1 --port 5000 --workers 1 --backend-store-uri "$$($(BIN)/python -m autodrive_p3.tracking)"

# Prefect: one server address for the UI, the API clients, the deployments and the workers. The UI's own API
# address is derived from it, so a server on another port (make prefect-ui PREFECT_PORT=4300) is reachable.
PREFECT_HOST ?= 127.0.0.1
PREFECT_PORT ?= 4200
PREFECT_URL = http://$(PREFECT_HOST):$(PREFECT_PORT)/api
PREFECT_ENV = PREFECT_API_URL=$(PREFECT_URL) PREFECT_UI_API_URL=$(PREFECT_URL) \
	PREFECT_SERVER_API_HOST=$(PREFECT_HOST) PREFECT_SERVER_API_PORT=$(PREFECT_PORT)
# The gpu pool's base job template: kubernetes (an Indexed Job) or slurm (a process worker on a login node that
# submits sbatch); the checkout the cluster's jobs run in (the shared volume).
GPU_POOL_TYPE ?= kubernetes
P3_GPU_REPO_DIR ?= /workspace/autodrive-p3
POOL ?= local

prefect-ui: setup
	$(PREFECT_ENV) $(BIN)/prefect server start --host $(PREFECT_HOST) --port $(PREFECT_PORT)

# Work pools `local` and `gpu`, then every deployment of prefect.yaml (the server of `make prefect-ui`).
prefect-deploy: setup
	$(PREFECT_ENV) $(BIN)/prefect work-pool create local --type process \
		--base-job-template infra/prefect/local.json --overwrite
	$(PREFECT_ENV) $(BIN)/prefect work-pool create gpu --type $(if $(filter slurm,$(GPU_POOL_TYPE)),process,kubernetes) \
		--base-job-template infra/prefect/gpu-$(GPU_POOL_TYPE).json --overwrite
	$(PREFECT_ENV) P3_REPO_DIR=$(CURDIR) P3_GPU_REPO_DIR=$(P3_GPU_REPO_DIR) $(BIN)/prefect --no-prompt deploy --all

# A worker for one pool (POOL=gpu on a Slurm login node; the Kubernetes worker needs prefect-kubernetes).
prefect-worker: setup
	$(PREFECT_ENV) $(BIN)/prefect worker start --pool $(POOL)

clean:
	rm -rf .pytest_cache .ruff_cache mutants
