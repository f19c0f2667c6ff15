SHELL := /bin/bash
VENV ?= .venv
BASE_PYTHON ?= python3
PYTHON := $(VENV)/bin/python
PIP := $(PYTHON) -m pip
LINT_PATHS := sb3_demaddpg envs tests benchmarks
# Exact versions of everything the tests passed with, pip and the build backend included, for CPython 3.11 on
# x86_64 Linux. `make lock` writes it anew; every install below goes through it as pip constraints.
LOCK ?= requirements-lock.txt
LOCK_PATH := $(abspath $(LOCK))
# The extras a development venv installs; `make lock` resolves every extra of setup.cfg.
DEV_EXTRAS := tests,zoo
LOCKED := --constraint $(LOCK_PATH) --build-constraint $(LOCK_PATH)
# torch first, as the local CPU build: a bare `torch` requirement would resolve a multi-GB CUDA build
TORCH := torch==2.13.0

.PHONY: help install test pytest demo demo-task lint format type check-codestyle commit-checks lock check-unlocked clean

help:
	@echo "make test    create .venv if missing, install from the lock, run the test suite"
	@echo "make demo    the same set-up, then the main job"
	@echo "make demo-task TASK=jam|hold   the same on a new task, with the jammer or the lost UAVs drawn"
	@echo "make lint    ruff"
	@echo "make type    mypy"
	@echo "make lock    resolve setup.cfg's ranges anew (newest releases) and write $(LOCK)"

$(VENV)/.installed: setup.cfg pyproject.toml $(LOCK)
	@$(BASE_PYTHON) -c 'import platform, sys; ok = sys.version_info[:2] == (3, 11) and platform.machine() == "x86_64"; \
	  ok or sys.exit(f"$(LOCK) pins CPython 3.11 on x86_64; this is {platform.python_version()} on {platform.machine()}. " \
	  "Write a lock for this machine with make lock LOCK=<file> and pass the same LOCK=<file> to make test.")'
	test -x $(PYTHON) || $(BASE_PYTHON) -m venv $(VENV)
	$(PIP) install --constraint $(LOCK_PATH) pip
	$(PIP) install $(LOCKED) $(TORCH)
	$(PIP) install $(LOCKED) -e ".[$(DEV_EXTRAS)]"
	touch $@

install: $(VENV)/.installed

# PIP_CONSTRAINT reaches the pip that `python -m build` runs in the packaging tests
pytest: install
	PIP_CONSTRAINT=$(LOCK_PATH) $(PYTHON) -m pytest -n 2 --durations=15 tests

test: pytest

demo: install
	$(PYTHON) -m sb3_demaddpg.demo

# A new task (TASK=jam or TASK=hold): the references, DE-MADDPG with the learning grid's settings, the tracks
TASK ?= jam
demo-task: install
	$(PYTHON) -m sb3_demaddpg.demo --task $(TASK) --out runs/demo_$(TASK)

# A fresh venv at the newest releases that setup.cfg's ranges (every extra) allow, frozen into the lock.
lock:
	rm -rf .venv-lock
	$(BASE_PYTHON) -m venv .venv-lock
	.venv-lock/bin/python -m pip install --upgrade pip setuptools
	.venv-lock/bin/python -m pip install $(TORCH)
	.venv-lock/bin/python -m pip install -e ".[$$($(BASE_PYTHON) -c 'import configparser; c = configparser.ConfigParser(); \
	  c.read("setup.cfg"); print(",".join(c["options.extras_require"]))')]"
	( echo "# Exact versions for CPython 3.11 on x86_64 Linux, written by make lock from a venv that installed torch==2.13.0 then"; \
	  echo "# every extra of setup.cfg at the newest releases its ranges allowed. Used as pip constraints (-c) by make install."; \
	  .venv-lock/bin/python -m pip freeze --all --exclude-editable ) > $(LOCK)
	rm -rf .venv-lock

# What a user gets without the lock: a bare `pip install .` (no extras) at the newest releases, imported and stepped.
check-unlocked: install
	SB3_DEMADDPG_UNLOCKED=1 $(PYTHON) -m pytest tests/test_packaging.py -k bare_install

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
