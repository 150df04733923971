# Set-up and the two commands of the README. Everything installs into .venv (created if missing).
VENV ?= .venv
PY := $(VENV)/bin/python
export MUJOCO_GL ?= egl
export OMP_WAIT_POLICY ?= PASSIVE
# Offline machines: point at a local MuJoCo Menagerie copy when one lies beside the checkout.
ifneq ($(wildcard ../shared/menagerie),)
export MENAGERIE_ROOT ?= $(abspath ../shared/menagerie)
endif

.PHONY: install demo test test-fast lint assets bench

$(VENV)/.installed: pyproject.toml
	test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q torch==2.13.0 -e '.[perception,ray,reconstruct,grasp,dev]'
	touch $@

install: $(VENV)/.installed

demo: install
	$(VENV)/bin/scenegen build --objects cola,cup --clutter 2 --seed 0 --out out/demo --overwrite

# Two workers (pytest-xdist): the slow tests (started first, see tests/conftest.py) run beside the rest.
# The slowest 15 are listed at the end, so a CI log shows where its time went.
PYTEST_WORKERS ?= 2

test: install
	$(VENV)/bin/ruff check .
	$(PY) -m pytest -q -n $(PYTEST_WORKERS) --dist worksteal --durations=15

# The edit loop: everything but the tests marked slow.
test-fast: install
	$(VENV)/bin/ruff check .
	$(PY) -m pytest -q -n $(PYTEST_WORKERS) --dist worksteal -m "not slow"

assets: install
	$(PY) -m assets.build

bench: install
	$(PY) benchmarks/scenegen_build.py --scenes 10
