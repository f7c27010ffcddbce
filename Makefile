# Set-up and entry points. `make test` and `make demo` work on a fresh clone: they create .venv,
# install what the target needs (skipping what is already there) and run.
#
#   make test              install core + render + train + dev extras, run the test suite
#   make demo              install core + render, run the paper's experiment (`platoon demo`)
#   make bench             run the benchmark scripts in benchmarks/
#   make lint              ruff
#
# Variables a user can override:
#   PYTHON=python3.11      interpreter used to create the venv
#   VENV=.venv             where the venv lives
#   TORCH=torch==2.13.0    the torch requirement installed when torch is not importable
#                          (the default is the CPU build that lies on this machine's disk; a plain
#                          `torch` from PyPI is a multi-GB CUDA build)

PYTHON ?= python3
VENV ?= .venv
TORCH ?= torch==2.13.0
PY := $(VENV)/bin/python
PIP := $(PY) -m pip --disable-pip-version-check
STAMP := $(VENV)/.stamp

.PHONY: test demo bench lint install-core install-test clean

$(PY):
	$(PYTHON) -m venv $(VENV)

$(STAMP)-core: pyproject.toml | $(PY)
	$(PIP) install -q -e ".[render]"
	@touch $@

$(STAMP)-torch: | $(PY)
	@$(PY) -c "import torch" 2>/dev/null || $(PIP) install -q "$(TORCH)"
	@touch $@

$(STAMP)-test: pyproject.toml $(STAMP)-torch | $(PY)
	$(PIP) install -q -e ".[render,train,dev]"
	@touch $@ $(STAMP)-core

install-core: $(STAMP)-core
install-test: $(STAMP)-test

test: $(STAMP)-test
	$(PY) -m pytest -q

demo: $(STAMP)-core
	$(VENV)/bin/platoon demo

bench: $(STAMP)-core
	$(PY) benchmarks/bench_lidar.py
	$(PY) benchmarks/bench_env.py

lint: $(STAMP)-test
	$(PY) -m ruff check platoon_env baselines training tests benchmarks

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache runs
