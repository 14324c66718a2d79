# coevolve: the commands a researcher types. `make install` then `make test`.
VENV   ?= .venv
PY     := $(VENV)/bin/python
PYTHON ?= python3.11
SWEEPS ?=

.PHONY: install test lint bench demo paper figures slurm-install slurm-up slurm-down clean

install: ## create .venv and install coevolve with its dev extra
	@command -v $(PYTHON) >/dev/null 2>&1 || { echo "need $(PYTHON) on PATH (or make install PYTHON=...)"; exit 1; }
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev]'

test: ## the whole test suite (Slurm tests skip when no local cluster can be started)
	$(PY) -m pytest -q

lint:
	$(VENV)/bin/ruff check .

bench: ## speed figures; writes bench.json
	$(PY) -m bench

figures: ## statistics, figures and report.md from sweeps (SWEEPS="dir ..."; default multirun/paper if present, else multirun/demo)
	$(PY) -m analysis $(or $(SWEEPS),$(wildcard multirun/paper),multirun/demo) --out figures

clean:
	rm -rf .pytest_cache build *.egg-info
