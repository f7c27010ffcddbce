"""Scenarios as objects: the built-in ones are RouteScenario / ProceduralScenario objects, any field
may be a sampler drawn per episode from the world's generator, and a scenario of the user's own
(own ROS map file, own waypoints, one randomised field; examples/custom_scenario.py) runs by name
in the envs, the vector env and the `platoon train` / `platoon evaluate` commands — registered in
the process, through `platoon --import MODULE`, through an entry point or as 'module:attr'."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

import platoon_env
from platoon_env.config import ConfigError, EnvConfig
from platoon_env.task.scenarios import (
    BUILTIN_SCENARIOS,
    RouteScenario,
    choice,
    get_scenario,
    make_scenario,
    register_scenario,
    scenario_names,
    uniform,
)

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
import examples.custom_scenario as user  # noqa: E402  (registers "my_lab")


def _env(extra: dict | None = None) -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT)] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p])
    env.update(extra or {})
    return env


def test_the_built_in_scenarios_are_objects_with_their_names():
    assert scenario_names()[:4] == BUILTIN_SCENARIOS
    assert [get_scenario(n).randomized for n in BUILTIN_SCENARIOS] == [False, False, False, True]
    paper = make_scenario("paper", np.random.default_rng(0))
    assert (paper.leader_speed_mps, paper.duration_s, paper.n_followers) == (0.15, 722.0, 2)
    assert make_scenario("paper", np.random.default_rng(0), 16).n_followers == 16


def test_a_sampled_field_is_drawn_per_episode_from_the_world_generator():
    sc = get_scenario("my_lab")
    assert sc is user.MY_LAB and sc.randomized
    env = platoon_env.parallel_env(scenario="my_lab", max_cycles=5)
    speeds = []
    for seed in (0, 1, 0):
        env.reset(seed=seed)
        speeds.append(env.scenario.leader_speed_mps)
    assert speeds[0] == speeds[2] != speeds[1] and all(0.1 <= v < 0.2 for v in speeds)


def test_the_users_scenario_runs_in_the_vector_env():
    pytest.importorskip("stable_baselines3")
    venv = platoon_env.vector_env(4, scenario="my_lab", max_cycles=30)
    venv.seed(0)
    obs = venv.reset()
    for _ in range(30):
        obs, rew, done, infos = venv.step(np.zeros((venv.num_envs, 2), np.float32))
    assert obs.shape == (8, venv.observation_space.shape[0]) and np.isfinite(obs).all()
    assert len({round(s, 6) for s in venv.batch.core.leader_speed}) == 4  # one draw per world


def test_the_users_scenario_runs_by_name_in_platoon_train_and_evaluate(tmp_path):
    pytest.importorskip("stable_baselines3")
    run = [sys.executable, "-m", "platoon_cli", "--import", "examples.custom_scenario"]
    train = subprocess.run(run + ["train", "--scenario", "my_lab", "--timesteps", "256", "--n-envs", "2",
                                  "--max-cycles", "40", "--eval-freq", "0", "--checkpoint-freq", "0", "--no-progress",
                                  "--hparam", "n_steps=64", "--hparam", "batch_size=64",
                                  "--out", str(tmp_path / "run")],
                           capture_output=True, text=True, env=_env(), cwd=tmp_path, timeout=600)
    assert train.returncode == 0, train.stderr
    import json

    assert json.loads((tmp_path / "run" / "config.json").read_text())["env_config"]["scenario"] == "my_lab"
    ev = subprocess.run(run + ["evaluate", "--policy", "baseline", "--policy", str(tmp_path / "run"), "--scenario",
                               "my_lab", "--episodes", "1", "--paper-episodes", "0", "--max-cycles", "40", "--quiet",
                               "--out", str(tmp_path / "ev")],
                        capture_output=True, text=True, env=_env(), cwd=tmp_path, timeout=600)
    assert ev.returncode == 0, ev.stderr
    assert "my_lab" in json.loads((tmp_path / "ev" / "results.json").read_text())["scenarios"]


def test_an_unimportable_module_is_one_line(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "platoon_cli", "--import", "no_such_module", "demo", "--out",
                           str(tmp_path / "d")], capture_output=True, text=True, env=_env(), timeout=120)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and "--import no_such_module" in proc.stderr


def test_a_scenario_is_found_through_an_entry_point_and_by_import_path(tmp_path):
    (tmp_path / "ep_scenarios.py").write_text(textwrap.dedent('''
        from platoon_env.task.scenarios import RouteScenario, uniform
        EP_LAB = RouteScenario("ep_lab", map="corridor", leader_speed_mps=uniform(0.15, 0.2))
    '''))
    dist = tmp_path / "ep_scenarios-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: ep-scenarios\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text("[platoon_env.scenarios]\nep_lab = ep_scenarios:EP_LAB\n")
    code = ("import platoon_env; env = platoon_env.parallel_env(scenario='ep_lab', max_cycles=3); env.reset(seed=0);"
            "e2 = platoon_env.parallel_env(scenario='ep_scenarios:EP_LAB', max_cycles=3); e2.reset(seed=0);"
            "print(env.scenario.name, e2.scenario.name)")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                          env=_env({"PYTHONPATH": os.pathsep.join([str(tmp_path), str(ROOT)])}))
    assert proc.returncode == 0 and proc.stdout.split() == ["ep_lab", "ep_lab"], proc.stderr


def test_scenario_errors_are_one_clear_line():
    with pytest.raises(ConfigError, match=r"EnvConfig.scenario must be one of \('paper', 'corridor'"):
        EnvConfig(scenario="nope")
    with pytest.raises(ConfigError, match="is a built-in scenario"):
        register_scenario(RouteScenario("paper"))
    register_scenario(RouteScenario("twice", map="corridor"))
    register_scenario(RouteScenario("twice", map="corridor"))  # the same again: fine
    with pytest.raises(ConfigError, match="registered already"):
        register_scenario(RouteScenario("twice", map="office", duration_s=10.0))
    with pytest.raises(ConfigError, match="RouteScenario.map must be a built-in map name"):
        RouteScenario("bad", map="no_such_map")
    with pytest.raises(ConfigError, match="RouteScenario.leader_speed_mps must be a positive number"):
        RouteScenario("bad", leader_speed_mps=uniform(-1.0, 0.2))
    with pytest.raises(ConfigError, match="a closed route needs duration_s"):
        RouteScenario("bad_loop", map="lab").build(np.random.default_rng(0))


def test_a_scenario_object_can_be_passed_directly_and_a_sampler_may_choose_the_map():
    sc = RouteScenario("either", map=choice(["corridor", "corridor"]), duration_s=None, formation="column")
    env = platoon_env.parallel_env(scenario=sc, max_cycles=5)
    env.reset(seed=2)
    assert env.scenario.occ_map.name == "corridor" and env.core.static_scenario is False
