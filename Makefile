SHELL := /bin/bash
VENV ?= .venv
PYTHON := $(VENV)/bin/python
PIP := $(PYTHON) -m pip
LINT_PATHS := sb3_demaddpg envs tests benchmarks

.PHONY: help install test pytest demo lint format type check-codestyle commit-checks clean

help:
	@echo "make test    create .venv if missing, install, run the test suite"
	@echo "make demo    the same set-up, then the main job"
	@echo "make lint    ruff"
	@echo "make type    mypy"

$(VENV)/.installed: setup.cfg pyproject.toml
	test -x $(PYTHON) || python3 -m venv $(VENV)
	$(PIP) install --upgrade pip
	$(PIP) install torch==2.13.0
	$(PIP) install -e ".[tests,zoo]"
	touch $@

install: $(VENV)/.installed

pytest: install
	$(PYTHON) -m pytest -n 2 --durations=15 tests

test: pytest

demo: install
	$(PYTHON) -m sb3_demaddpg.demo

lint: install
	$(VENV)/bin/ruff check $(LINT_PATHS)

format: install
	$(VENV)/bin/ruff check --fix $(LINT_PATHS)
	$(VENV)/bin/ruff format $(LINT_PATHS)

check-codestyle: install
	$(VENV)/bin/ruff format --check $(LINT_PATHS)

type: install
	$(VENV)/bin/mypy

commit-checks: lint type

clean:
	rm -rf build dist *.egg-info .pytest_cache .mypy_cache
