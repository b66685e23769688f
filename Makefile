# safenav: `make reproduce` runs the main job, `make test` runs the tests.
# Each target creates or updates the virtual environment in $(VENV) by itself.

PYTHON ?= python3
VENV ?= .venv
# The CPU build of torch lies on this kind of machine; a bare `torch` pulls a multi-GB CUDA build.
TORCH_VERSION ?= 2.13.0
PYRVO_VERSION ?= 0.4.3
BIN := $(VENV)/bin
STAMP := $(VENV)/.safenav-installed
TEST_STAMP := $(VENV)/.safenav-test-installed
GA3C_STAMP := $(VENV)/.safenav-ga3c-installed
PYTEST_ARGS ?=

.DEFAULT_GOAL := help
.PHONY: help venv ga3c reproduce status report sweep-smoke crowd-baselines demo ui test test-all lint format bench clean

help: ## List the targets
	@grep -E '^[a-zA-Z0-9_-]+:.*## ' $(MAKEFILE_LIST) | awk 'BEGIN {FS = ":.*## "}; {printf "  %-12s %s\n", $$1, $$2}'

$(STAMP): pyproject.toml Makefile
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check "torch==$(TORCH_VERSION)"
	$(BIN)/python -m pip install --quiet --disable-pip-version-check -e ".[dev]"
	touch $@

$(TEST_STAMP): $(STAMP)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check --no-deps "pyrvo==$(PYRVO_VERSION)"
	touch $@

venv: $(STAMP) ## Create or update the virtual environment (.venv)

# The lab's package is installed with --no-deps: the converter reads only its checkpoint files,
# and its declared dependencies (gym, moviepy, PyOpenGL, an old imageio, ...) are not needed.
$(GA3C_STAMP): $(STAMP)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check -e ".[dev,ga3c]"
	$(BIN)/python -m pip install --quiet --disable-pip-version-check --no-deps "$$($(BIN)/python -m safenav.env.ga3c requirement)"
	touch $@

# Converted once per venv (python -m safenav.env.ga3c where: the weights' location).
GA3C_CONVERTED := $(VENV)/.safenav-ga3c-converted
$(GA3C_CONVERTED): $(GA3C_STAMP)
	$(BIN)/python -m safenav.env.ga3c convert
	touch $@

ga3c: $(GA3C_STAMP) ## GA3C-CADRL pedestrian: install TensorFlow and gym-collision-avoidance, convert the released weights
	$(BIN)/python -m safenav.env.ga3c convert
	touch $(GA3C_CONVERTED)

BUDGET ?= paper
# Seeds of the Table 1 study; empty: the study file's count for the budget (40 at paper).
SEEDS ?=
# Some studies only (comma-separated names of conf/studies/), into results/<budget>-studies/; empty: every study.
STUDIES ?=

# reproduce checks its arguments (BUDGET, SEEDS) before it draws docs/episode.png or runs anything.
reproduce: $(STAMP) $(GA3C_CONVERTED) ## Table 1, figures and claims: results/ at BUDGET=paper (about 2 h 20 min on 2 cores, then the crowd study: about 20 min), results/<budget>/ otherwise
	$(BIN)/python -m pipelines.reproduce --budget $(BUDGET) $(if $(SEEDS),--seeds $(SEEDS)) $(if $(STUDIES),--studies $(STUDIES),--demo docs/episode.png)
	$(if $(STUDIES)$(SEEDS),,$(BIN)/python -m pipelines.crowd_study --budget $(BUDGET))
	$(if $(STUDIES)$(SEEDS),,$(BIN)/python -m pipelines.report --results $(if $(filter paper,$(BUDGET)),results,results/$(BUDGET)))

status: $(STAMP) ## Each results folder of BUDGET: current, or stale with the kinds whose job code changed (computes nothing)
	$(BIN)/python -m pipelines.reproduce --status --budget $(BUDGET) $(if $(SEEDS),--seeds $(SEEDS)) $(if $(STUDIES),--studies $(STUDIES))

report: $(STAMP) ## One self-contained page per study folder (results/*/report.html) and results/index.html; computes nothing
	$(BIN)/python -m pipelines.report --results results

sweep-smoke: $(STAMP) ## The whole pipeline at the smoke budget (2 models x 2 seeds x 5 scenarios; minutes)
	$(BIN)/python -m pipelines.sweep budget=smoke +scenario=all seed=0,1 study=smoke

# Test cases of each CrowdNav scenario (1 .. 500); CASES=1 runs one of each in seconds, into results/smoke/crowd
# (results/crowd keeps the run of all 500).
CASES ?= 500
CROWD_OUT ?= $(if $(filter 500,$(CASES)),results/crowd,results/smoke/crowd)

crowd-baselines: $(STAMP) $(GA3C_CONVERTED) ## Robot baselines on CrowdNav's CASES test cases: results/crowd/baselines.{md,csv}, MLflow
	$(BIN)/python -m pipelines.crowd_baselines --cases $(CASES) --out $(CROWD_OUT)

ui: $(STAMP) ## Serve the MLflow UI for this project's store on http://127.0.0.1:5000
	$(BIN)/mlflow ui --backend-store-uri sqlite:///$(CURDIR)/mlruns/mlflow.db --host 127.0.0.1 --port 5000

demo: $(STAMP) ## Draw one crossing per pedestrian policy to docs/episode.png and a 5-pedestrian crowd to docs/crowd_episode.png
	$(BIN)/python -m pipelines.demo_episode --out docs/episode.png

test: $(TEST_STAMP) $(GA3C_CONVERTED) ## Run the fast test suite (about 5-10 minutes on 2 cores, see README)
	$(BIN)/python -m pytest -m "not slow" $(PYTEST_ARGS)

test-all: $(TEST_STAMP) $(GA3C_CONVERTED) ## Run every test, the slow ones too
	$(BIN)/python -m pytest $(PYTEST_ARGS)

lint: $(STAMP) ## Check style with ruff
	$(BIN)/ruff check safenav pipelines tests benchmarks
	$(BIN)/ruff format --check safenav pipelines tests benchmarks

format: $(STAMP) ## Format the code with ruff
	$(BIN)/ruff check --fix safenav pipelines tests benchmarks
	$(BIN)/ruff format safenav pipelines tests benchmarks

# crowd_throughput's peer is gym-collision-avoidance (installed by the ga3c stamp) over pyrvo (the test stamp).
bench: $(TEST_STAMP) $(GA3C_STAMP) ## Run the speed benchmarks (figures in results/benchmarks/)
	$(BIN)/python benchmarks/env_throughput.py
	$(BIN)/python benchmarks/mpc_latency.py
	$(BIN)/python benchmarks/crowd_throughput.py
	$(BIN)/python benchmarks/plan.py
	$(BIN)/python benchmarks/job_times.py

clean: ## Remove the virtual environment and caches
	rm -rf $(VENV) .pytest_cache .ruff_cache
