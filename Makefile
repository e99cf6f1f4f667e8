# valve_torchrl: `make help` lists the targets. Every target bootstraps .venv when it is missing.
SHELL := /bin/bash
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
export WANDB_MODE ?= offline
export OMP_NUM_THREADS ?= 2

.DEFAULT_GOAL := help
.PHONY: help venv test test-all lint bench clean

help: ## List the targets
	@grep -hE '^[a-zA-Z0-9_-]+:.*?## ' $(MAKEFILE_LIST) | awk 'BEGIN {FS = ":.*?## "}; {printf "  \033[36m%-18s\033[0m %s\n", $$1, $$2}'

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --upgrade pip
	# torch first, pinned: its CPU wheel lies on disk; a bare `torch` would pull a CUDA build.
	$(BIN)/python -m pip install torch==2.13.0
	$(BIN)/python -m pip install -e '.[dev]'
	touch $(STAMP)

venv: $(STAMP) ## Create .venv and install the package (torch 2.13.0 first)

test: $(STAMP) ## Fast test suite (what CI runs)
	$(BIN)/python -m pytest -q

test-all: $(STAMP) ## Fast and slow (end-to-end) tests
	$(BIN)/python -m pytest -q -m "slow or not slow"

lint: $(STAMP) ## ruff
	$(BIN)/ruff check valve_torchrl tests benchmarks

bench: $(STAMP) ## All benchmarks (print figures, write benchmarks/results/*.json)
	for b in benchmarks/*.py; do $(BIN)/python $$b || exit 1; done

clean: ## Remove caches (keeps .venv and runs/)
	rm -rf .pytest_cache .ruff_cache build *.egg-info
	find . -name __pycache__ -prune -exec rm -rf {} +
