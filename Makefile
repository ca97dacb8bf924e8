# sabench: `make help` lists the targets. Every target that runs code creates .venv first.
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
# The default sweep of `make run` (a small grid; see conf/config.yaml for the other defaults).
RUN_ARGS ?= -m radius=0,3,7

.DEFAULT_GOAL := help
.PHONY: help install run test test-slow lint format bench report baseline clean

help: ## List the targets
	@grep -E '^[a-zA-Z_-]+:.*## ' $(MAKEFILE_LIST) | awk -F':.*## ' '{printf "  make %-10s %s\n", $$1, $$2}'

$(STAMP): pyproject.toml constraints.txt
	@command -v $(PYTHON) >/dev/null 2>&1 || { echo "$(PYTHON) not found: set PYTHON=/path/to/python3.11"; exit 1; }
	$(PYTHON) -m venv $(VENV)
	# torch first, pinned to the CPU build (an unpinned torch pulls a CUDA build of several GB)
	$(PY) -m pip install --quiet -c constraints.txt torch==2.13.0
	$(PY) -m pip install --quiet -c constraints.txt -e '.[dev]'
	@touch $(STAMP)

install: $(STAMP) ## Create .venv and install sabench with its pinned dependencies

run: $(STAMP) ## Run the default sweep (radius 0, 3, 7 on a small grid), then the report
	$(PY) -m sabench.run $(RUN_ARGS)
	$(PY) -m sabench.report

test: $(STAMP) ## Run the fast test suite (what CI runs)
	$(PY) -m pytest -m "not slow" -q

test-slow: $(STAMP) ## Run the slow tests too
	$(PY) -m pytest -q

lint: $(STAMP) ## ruff lint and format check
	$(VENV)/bin/ruff check sabench tests
	$(VENV)/bin/ruff format --check sabench tests

format: $(STAMP) ## Apply ruff's formatting and safe fixes
	$(VENV)/bin/ruff check --fix sabench tests
	$(VENV)/bin/ruff format sabench tests

bench: $(STAMP) ## Measure env and runner speed (prints a table; never a test)
	$(PY) -m sabench.bench

report: $(STAMP) ## Regenerate reports/ from the reference run in baselines/default
	$(PY) -m sabench.report baselines/default --out reports

baseline: $(STAMP) ## Re-run the reference sweep into baselines/default (replaces it)
	rm -rf baselines/default
	$(PY) -m sabench.run $(RUN_ARGS) progress=false hydra.sweep.dir=baselines/default
	find baselines/default -name run.log -delete
	$(PY) -m sabench.report baselines/default --out reports

clean: ## Remove outputs/ and caches (keeps .venv)
	rm -rf outputs .pytest_cache .ruff_cache
	find . -name __pycache__ -type d -prune -exec rm -rf {} +
