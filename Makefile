# Set-up and entry points. `make test` and `make demo` work on a fresh clone: they create .venv,
# install what the target needs (skipping what is already there) and run.
#
#   make test              install core + render + train + rllib + slam + bench + dev + docs extras, run the test suite
#   make demo              install core + render, run the paper's experiment (`platoon demo`)
#   make bench             speed benchmarks (ray casting, SLAM update, vector env vs v0, the demo's run and compile)
#   make bench-paper       accuracy of the paper's experiment over 6 seeds (benchmarks/bench_paper.py)
#   make bench-logs        SLAM on the nine real laser logs, three presets, 8 seeds (benchmarks/bench_slam_logs.py)
#   make lint              ruff
#   make docs              the documentation site, built strictly (a warning is an error) into build/site
#   make check-wheel       build the sdist and wheel, install the wheel in a fresh venv outside the repo,
#                          run `platoon demo` and load the shipped policy from there (checks/test_wheel.py)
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

.PHONY: test demo bench bench-paper bench-logs lint docs check-wheel install-core install-test clean

$(PY):
	$(PYTHON) -m venv $(VENV)

$(STAMP)-core: pyproject.toml | $(PY)
	$(PIP) install -q -e ".[render]"
	@touch $@

$(STAMP)-torch: | $(PY)
	@$(PY) -c "import torch" 2>/dev/null || $(PIP) install -q "$(TORCH)"
	@touch $@

$(STAMP)-test: pyproject.toml $(STAMP)-torch | $(PY)
	@# pin torch to the build already installed, so no extra (ray's included) can swap in a CUDA build
	$(PY) -c "import torch; print('torch==' + torch.__version__)" > $(VENV)/torch-constraint.txt
	$(PIP) install -q -c $(VENV)/torch-constraint.txt -e ".[render,train,rllib,slam,bench,dev,docs]"
	@touch $@ $(STAMP)-core $(STAMP)-docs

install-core: $(STAMP)-core
install-test: $(STAMP)-test

# TEST_JOBS pytest workers (pytest-xdist; each compiles the kernels it needs and holds ~1.5 GB),
# a test module's tests on one worker so that its module-scoped fixtures (the demo's 722-s run)
# run once, modules handed out in collection order (tests/conftest.py puts the longest first);
# TEST_JOBS=0 runs the suite in this process
TEST_JOBS ?= 2
test: $(STAMP)-test
	$(PY) -m pytest -q -n $(TEST_JOBS) --dist loadscope --no-loadscope-reorder

demo: $(STAMP)-core
	$(VENV)/bin/platoon demo

# the vector env needs stable-baselines3 (the test install)
bench: $(STAMP)-test
	$(PY) benchmarks/bench_lidar.py
	$(PY) benchmarks/bench_slam.py --preset paper improved
	$(PY) benchmarks/bench_vec.py
	$(PY) benchmarks/bench_demo.py

# the paper's experiment on 6 seeds with SLAM, odometry and ground truth (~3 min on 2 cores)
bench-paper: $(STAMP)-core
	$(PY) benchmarks/bench_paper.py --jobs 2

$(STAMP)-slam: pyproject.toml $(STAMP)-core | $(PY)
	$(PIP) install -q -e ".[render,slam]"
	@touch $@

# SLAM on the real laser logs in ../shared/data: paper, improved and full (needs gtsam), 8 seeds
# (tens of minutes on 2 cores; --presets / --seeds / --logs for less)
bench-logs: $(STAMP)-slam
	$(PY) benchmarks/bench_slam_logs.py --jobs 2

lint: $(STAMP)-test
	$(PY) -m ruff check platoon_env baselines training tests checks benchmarks platoon_cli docs/hooks

$(STAMP)-docs: pyproject.toml $(STAMP)-core | $(PY)
	$(PIP) install -q -e ".[render,docs]"
	@touch $@

# offline: no web fonts or CDN (mkdocs.yml); the reference pages are generated from the code
# (the test install has the docs extra too: after `make test` this installs nothing)
docs: $(STAMP)-docs
	NO_MKDOCS_2_WARNING=1 $(PY) -m mkdocs build --strict

# minutes, not seconds (a fresh venv with torch, then a first demo that compiles every kernel): its own
# target, not part of `make test`; TORCH as above
check-wheel: $(STAMP)-test
	PLATOON_TORCH="$(TORCH)" $(PY) -m pytest -q -s -p no:cacheprovider --durations=3 checks/test_wheel.py

clean:
	rm -rf $(VENV) build dist *.egg-info .pytest_cache runs

# The shipped policy training/policies/ppo_residual (training/RESULTS.md): PPO in residual mode on the random
# scenario, ground truth, 1.5M follower steps on the batched vector env; then its evaluation on the
# held-out seeds.
.PHONY: train-policy
train-policy: $(STAMP)-test
	nice -n 10 $(VENV)/bin/platoon train --algo ppo --residual --reward gap_weight_per_m2=40 --timesteps 1500000 \
		--seed 0 --overwrite --out runs/ppo_residual
	mkdir -p training/policies/ppo_residual
	cp runs/ppo_residual/model.zip runs/ppo_residual/vecnormalize.pkl runs/ppo_residual/config.json \
		runs/ppo_residual/train_summary.json training/policies/ppo_residual/
	nice -n 10 $(VENV)/bin/platoon evaluate --policy baseline --policy random --policy ppo_residual \
		--episodes 20 --paper-episodes 1 --out runs/eval_ppo_residual
