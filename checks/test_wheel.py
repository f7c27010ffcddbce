"""The package stands alone: its sdist and wheel build, the wheel installs in a fresh venv outside
the repository, and the installed ``platoon demo`` and shipped policy work from there.

Slow (a fresh venv with numpy, numba, torch and stable-baselines3, then a first demo that compiles
every kernel), so it lives outside the suite's ``tests/`` folder and runs as its own target:
``make check-wheel``, which ``.ci/run`` calls after ``make test``. torch is installed as ``$PLATOON_TORCH`` (default
``torch==2.13.0``, the CPU build; a plain ``torch`` would pull a multi-GB CUDA build).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tarfile
import time
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: files that must be in the wheel and the sdist beside the Python modules
DATA_FILES = ("platoon_env/py.typed", "training/policies/ppo_residual/model.zip",
              "training/policies/ppo_residual/vecnormalize.pkl", "training/policies/ppo_residual/config.json")
INSTALL_TIMEOUT_S = 1200
RUN_TIMEOUT_S = 600

LOAD_POLICY = """
import dataclasses, importlib.metadata, sys
from pathlib import Path
import platoon_env
from platoon_env.envs.parallel import PlatoonParallelEnv
from platoon_env.analysis.episodes import run_episode
from training.policy import LearnedPolicy, load_model, shipped_policy, shipped_policy_names

assert importlib.metadata.version("platoon_env") == platoon_env.__version__, platoon_env.__version__
folder = shipped_policy("ppo_residual")
assert Path(sys.prefix) in folder.parents, (folder, sys.prefix)  # the installed copy, not the repository's
loaded = load_model("ppo_residual")  # by name, as `platoon evaluate --policy ppo_residual`
assert loaded.path == folder / "model.zip" and loaded.normalizer is not None and loaded.residual_scale
env = PlatoonParallelEnv(config=dataclasses.replace(loaded.env_config, scenario="random", max_cycles=50))
log = run_episode(env, LearnedPolicy(loaded, env), seed=2_000_000)
assert len(log.infos["follower_1"]["tracking_error_m"]) == 50
print(shipped_policy_names(), loaded.path)
"""


def _run(cmd: list[str], cwd: Path, timeout: float) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "NUMBA_CACHE_DIR", "VIRTUAL_ENV")}
    proc = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0, (f"{' '.join(cmd)} exited {proc.returncode}:\n"
                                  f"{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}")
    return proc


@pytest.fixture(scope="module")
def dist(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("dist")
    # sdist first, then the wheel built from the unpacked sdist: a file missing from the sdist fails here
    _run([sys.executable, "-m", "build", "--outdir", str(out), str(ROOT)], out, INSTALL_TIMEOUT_S)
    return out


def _one(folder: Path, pattern: str) -> Path:
    found = sorted(folder.glob(pattern))
    assert len(found) == 1, found
    return found[0]


def test_wheel_and_sdist_hold_the_data(dist):
    wheel_names = set(zipfile.ZipFile(_one(dist, "*.whl")).namelist())
    with tarfile.open(_one(dist, "*.tar.gz")) as sdist:
        sdist_names = {n.split("/", 1)[1] for n in sdist.getnames() if "/" in n}
    for name in DATA_FILES:
        assert name in wheel_names, name
        assert name in sdist_names, name
    assert not any(n.startswith(("tests/", "benchmarks/", "docs/")) for n in wheel_names)


def test_installed_wheel_runs_the_demo_and_the_shipped_policy(dist, tmp_path):
    t0 = time.perf_counter()
    venv = tmp_path / "venv"
    _run([sys.executable, "-m", "venv", str(venv)], tmp_path, INSTALL_TIMEOUT_S)
    python = venv / "bin" / "python"
    torch = os.environ.get("PLATOON_TORCH", "torch==2.13.0")
    _run([str(python), "-m", "pip", "install", "-q", str(_one(dist, "*.whl")), torch, "stable-baselines3>=2.3"],
         tmp_path, INSTALL_TIMEOUT_S)
    t_install = time.perf_counter()
    out = tmp_path / "demo"
    proc = _run([str(venv / "bin" / "platoon"), "demo", "--no-figures", "--quiet", "--out", str(out)], tmp_path,
                RUN_TIMEOUT_S)
    assert "follower_2" in proc.stdout
    summary = json.loads((out / "summary.json").read_text())
    assert sorted(p.name for p in out.iterdir()) == ["summary.json"]
    assert summary["scenario"] == "paper" and summary["localization"] == "slam"
    assert summary["sim_time_s"] == pytest.approx(722.0, abs=0.2)
    assert sorted(summary["followers"]) == ["follower_1", "follower_2"]
    for name, f in summary["followers"].items():
        assert not f["collided"], name
        assert f["tracking_error_m"]["steady_state"]["max"] < summary["paper"]["max_tracking_error_m"], name
        assert f["gap_error_m"]["steady_state"]["max"] < summary["paper"]["max_gap_error_m"], name
    t_demo = time.perf_counter()
    _run([str(python), "-c", LOAD_POLICY], tmp_path, RUN_TIMEOUT_S)
    print(f"\nwheel check: venv + install {t_install - t0:.0f} s, first demo {t_demo - t_install:.0f} s, "
          f"shipped policy {time.perf_counter() - t_demo:.0f} s")
