"""SB3 adapter, training, saving/loading, evaluation and the CLI (kept short with max_cycles)."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from stable_baselines3 import PPO  # noqa: E402
from stable_baselines3.common.evaluation import evaluate_policy  # noqa: E402
from stable_baselines3.common.monitor import Monitor  # noqa: E402

from baselines import PaperController  # noqa: E402
from platoon_cli import main as platoon_main  # noqa: E402
from platoon_env.config import EnvConfig  # noqa: E402
from platoon_env.envs import FOLLOWER_ENV_ID  # noqa: E402
from platoon_env.envs.parallel import PlatoonParallelEnv  # noqa: E402
from training.config import TrainConfig, env_config_from_dict, env_config_to_dict  # noqa: E402
from training.evaluate import evaluate, parse_policy_specs  # noqa: E402
from training.policy import LearnedPolicy, load_model  # noqa: E402
from training.seeds import TRAIN_SEEDS, heldout_seeds, validation_seeds  # noqa: E402
from training.train import train  # noqa: E402
from training.vec_env import make_vec_env  # noqa: E402

SHORT = EnvConfig(scenario="random", max_cycles=30)
TINY_PPO = {"n_steps": 128, "batch_size": 64, "n_epochs": 2}


# ---------------------------------------------------------------------- adapter
def test_slots_reset_and_truncation_autoreset():
    venv = make_vec_env(SHORT, 2, seed=1)
    assert venv.num_envs == 4 and venv.slots[1] == (0, "follower_2") and venv.slots[2] == (1, "follower_1")
    obs = venv.reset()
    assert obs.shape == (4, *venv.observation_space.shape) and obs.dtype == np.float32
    assert all(TRAIN_SEEDS.start <= info["episode_seed"] < TRAIN_SEEDS.stop for info in venv.reset_infos)
    first_seeds = [info["episode_seed"] for info in venv.reset_infos]
    zeros = np.zeros((4, 2), dtype=np.float32)
    for t in range(30):
        obs, rew, dones, infos = venv.step(zeros)
        assert rew.shape == (4,) and dones.shape == (4,)
        if t < 29:
            assert not dones.any()
    assert dones.all()
    for info in infos:
        assert info["TimeLimit.truncated"] is True
        assert info["terminal_observation"].shape == venv.observation_space.shape
        assert not np.array_equal(info["terminal_observation"], obs[0])
    assert [info["episode_seed"] for info in venv.reset_infos] != first_seeds  # new episodes
    venv.close()


def test_collision_ends_the_copy_and_truncates_the_others():
    venv = make_vec_env(EnvConfig(scenario="random", n_followers=3, max_cycles=300), 1, seed=0)
    assert venv.num_envs == 3
    venv.reset()
    act = np.zeros((3, 2), dtype=np.float32)
    act[2] = (1.0, 0.0)  # follower_3 rams follower_2 (both collide); follower_1 is untouched
    for _ in range(300):
        obs, rew, dones, infos = venv.step(act)
        if dones.any():
            break
    assert dones.all()
    for j in (1, 2):
        assert infos[j]["collided"] and infos[j]["TimeLimit.truncated"] is False and rew[j] < -50
    assert not infos[0]["collided"] and infos[0]["TimeLimit.truncated"] is True  # bootstrapped, not failed
    assert all("terminal_observation" in info for info in infos)
    venv.close()


def test_seeded_and_independent_of_the_thread_count():
    import numba

    runs = []
    threads = numba.get_num_threads()
    try:
        for n in (1, threads):
            numba.set_num_threads(n)
            venv = make_vec_env(SHORT, 2, seed=7)
            rng = np.random.default_rng(0)
            trace = [venv.reset()]
            for _ in range(45):  # crosses one auto-reset
                trace.append(venv.step(rng.uniform(-1, 1, (4, 2)).astype(np.float32))[0])
            assert venv.get_attr("max_steps") == [30] * 4
            venv.close()
            runs.append(np.stack(trace))
    finally:
        numba.set_num_threads(threads)
    np.testing.assert_array_equal(runs[0], runs[1])


def test_fixed_episode_seeds_restart_on_reset():
    venv = make_vec_env(SHORT, 1, episode_seeds=validation_seeds(2))
    venv.reset()
    assert venv.reset_infos[0]["episode_seed"] == validation_seeds(1)[0]
    for _ in range(30):
        venv.step(np.zeros((2, 2), dtype=np.float32))
    assert venv.reset_infos[0]["episode_seed"] == validation_seeds(2)[1]
    venv.reset()
    assert venv.reset_infos[0]["episode_seed"] == validation_seeds(1)[0]
    venv.close()


def test_zero_residual_reproduces_the_baseline():
    venv = make_vec_env(SHORT, 1, episode_seeds=[11], residual_scale=0.3)
    obs = venv.reset()
    par = PlatoonParallelEnv(config=SHORT)
    ctrl = PaperController.for_env(par)
    pobs, _ = par.reset(seed=11)
    for _ in range(20):
        np.testing.assert_array_equal(obs, np.stack([pobs["follower_1"], pobs["follower_2"]]))
        obs, *_ = venv.step(np.zeros((2, 2), dtype=np.float32))
        pobs, *_ = par.step(ctrl.act(pobs))
    venv.close()


def test_bad_adapter_arguments():
    with pytest.raises(ValueError, match="n_envs"):
        make_vec_env(SHORT, 0)
    with pytest.raises(ValueError, match="episode_seeds"):
        make_vec_env(SHORT, 1, episode_seeds=[])


def test_env_config_json_round_trip():
    cfg = EnvConfig(scenario="office", localization="odometry", max_cycles=12)
    data = json.loads(json.dumps(env_config_to_dict(cfg)))
    assert env_config_from_dict(data) == cfg
    with pytest.raises(ValueError, match="unknown field"):
        env_config_from_dict({"bogus": 1})


def test_seed_ranges_are_disjoint():
    assert max(TRAIN_SEEDS) < min(validation_seeds(1000)) and max(validation_seeds(1000)) < min(heldout_seeds(1000))


# ---------------------------------------------------------------------- training end to end
@pytest.fixture(scope="module")
def residual_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("runs") / "ppo_residual"
    cfg = TrainConfig(out=str(out), env=EnvConfig(scenario="random", max_cycles=60), timesteps=2048, n_envs=2,
                      residual_scale=0.25, eval_freq=1024, eval_episodes=1, checkpoint_freq=1024, progress=False,
                      hparams=TINY_PPO)
    summary = train(cfg, ["test"])
    assert summary["timesteps"] >= 2048 and summary["timesteps_per_s"] > 0
    return out


def test_training_writes_everything(residual_run: Path):
    for name in ("model.zip", "vecnormalize.pkl", "config.json", "train_summary.json", "eval/evaluations.npz",
                 "eval/best_model.zip", "eval/vecnormalize.pkl"):
        assert (residual_run / name).is_file(), name
    assert list((residual_run / "checkpoints").glob("model_*_steps.zip"))
    assert list((residual_run / "checkpoints").glob("model_vecnormalize_*_steps.pkl"))
    assert any((residual_run / "tb").rglob("events.out.tfevents.*"))
    cfg = json.loads((residual_run / "config.json").read_text())
    assert cfg["train"]["residual_scale"] == 0.25 and cfg["command"] == ["test"]
    assert cfg["env_config"]["scenario"] == "random" and cfg["algo_hparams"]["n_steps"] == 128
    assert cfg["seed_ranges"]["validation"] == validation_seeds(1)
    assert cfg["env_config"]["reward"]["collision_penalty"] == 1000.0
    assert cfg["train"]["safety_shield"] is True  # the shield is on by default
    assert (residual_run / "experiment.toml").is_file() and (residual_run / "curve.csv").is_file()


def test_saved_model_loads_with_its_residual_and_normaliser(residual_run: Path):
    for path in (residual_run / "model.zip", residual_run / "eval" / "best_model.zip",
                 next((residual_run / "checkpoints").glob("model_*_steps.zip"))):
        loaded = load_model(path)
        assert loaded.residual_scale == 0.25 and loaded.normalizer is not None
        assert loaded.env_config.max_cycles == 60
    env = PlatoonParallelEnv(config=SHORT)
    policy = LearnedPolicy(load_model(residual_run), env)
    obs, _ = env.reset(seed=0)
    policy.reset()
    acts = policy.act(obs)
    assert set(acts) == set(obs) and all(a.shape == (2,) and np.all(np.abs(a) <= 1) for a in acts.values())


def test_evaluate_compares_on_the_same_seeds(residual_run: Path, tmp_path: Path):
    specs = parse_policy_specs(["baseline", "random", str(residual_run / "model.zip")])
    assert [s.name for s in specs] == ["baseline", "random", "ppo_residual"]
    res = evaluate(specs, tmp_path, episodes=2, paper_episodes=1, max_cycles=50, progress=False)
    for name in ("results.md", "results.json", "errors.png"):
        assert (tmp_path / name).is_file()
    rnd = res["scenarios"]["random"]
    assert rnd["seeds"] == heldout_seeds(2)
    for name in ("baseline", "random", "ppo_residual"):
        s = rnd["results"][name]["summary"]
        assert s["follower_episodes"] == 4 and np.isfinite(s["track_rms"]["mean"])
        assert [r["seed"] for r in rnd["results"][name]["per_follower"]] == [2_000_000] * 2 + [2_000_001] * 2
    assert res["policies"]["ppo_residual"]["residual_scale"] == 0.25
    for name in ("baseline", "ppo_residual"):  # everyone is scored with the env's default reward
        assert rnd["results"][name]["env_config"]["reward"] == env_config_to_dict(EnvConfig())["reward"]
    md = (tmp_path / "results.md").read_text()
    assert "| baseline |" in md and "Scenario `paper`" in md


def test_ppo_through_the_single_agent_view(tmp_path: Path):
    env = Monitor(gym.make(FOLLOWER_ENV_ID, scenario="random", max_cycles=60))
    model = PPO("MlpPolicy", env, seed=0, device="cpu", **TINY_PPO)
    model.learn(2048)
    model.save(tmp_path / "single.zip")
    loaded = PPO.load(tmp_path / "single.zip", device="cpu")
    mean, std = evaluate_policy(loaded, env, n_eval_episodes=2, deterministic=True)
    assert np.isfinite(mean) and np.isfinite(std)
    env.close()


# ---------------------------------------------------------------------- CLI
def test_cli_train_and_evaluate(tmp_path: Path, capsys):
    out = tmp_path / "cli_run"
    assert platoon_main(["train", "--algo", "ppo", "--timesteps", "512", "--out", str(out), "--max-cycles", "40",
                         "--n-envs", "1", "--eval-freq", "0", "--checkpoint-freq", "0", "--no-progress",
                         "--hparam", "n_steps=128", "--hparam", "batch_size=64", "--hparam", "n_epochs=1"]) == 0
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["command"][:2] == ["platoon", "train"] or cfg["command"][0] == "platoon"
    assert cfg["train"]["residual_scale"] is None
    assert platoon_main(["evaluate", "--policy", "baseline", "--policy", str(out), "--episodes", "1",
                         "--paper-episodes", "0", "--max-cycles", "30", "--out", str(tmp_path / "ev"),
                         "--quiet"]) == 0
    assert "| cli_run |" in capsys.readouterr().out


def test_sac_trains_and_evaluates(tmp_path: Path):
    out = tmp_path / "sac"
    cfg = TrainConfig(out=str(out), env=EnvConfig(scenario="random", max_cycles=40), algo="sac", timesteps=300,
                      n_envs=1, eval_freq=0, checkpoint_freq=0, progress=False,
                      hparams={"learning_starts": 100, "buffer_size": 1000, "batch_size": 32})
    train(cfg, ["test"])
    loaded = load_model(out)
    assert type(loaded.model).__name__ == "SAC"
    res = evaluate(parse_policy_specs([str(out)]), tmp_path / "ev", episodes=1, paper_episodes=0, max_cycles=20,
                   progress=False)
    assert res["scenarios"]["random"]["results"]["sac"]["summary"]["follower_episodes"] == 2


@pytest.mark.parametrize("argv, message", [
    (["train", "--out", "x", "--timesteps", "0"], "--timesteps must be an integer >= 1"),
    (["train", "--out", "x", "--scenario", "moon"], "command line: env.scenario"),
    (["train", "--out", "x", "--residual", "-1"], "command line: train.residual_scale must be in (0, 2], got -1.0"),
    (["train", "--out", "x", "--hparam", "oops"], "expected KEY=VALUE"),
    (["train", "--out", "x", "--hparam", "n_stepz=512"], "train.hparams: PPO has no argument n_stepz"),
    (["train", "--out", "x", "--reward", "bogus=1"], "command line: env.reward: unknown field(s) ['bogus']"),
    (["evaluate", "--policy", "missing.zip", "--out", "x"], "no model at"),
    (["evaluate", "--policy", "baseline", "--out", "x", "--episodes", "0", "--paper-episodes", "0"],
     "nothing to evaluate"),
])
def test_cli_errors_are_one_line(argv, message, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    try:
        code = platoon_main(argv)
    except SystemExit as exc:  # argparse errors exit(2)
        code = exc.code
    err = capsys.readouterr().err
    assert code == 2 and message in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    if argv[0] == "train":
        assert not (tmp_path / "x").exists()  # rejected before anything is written


SHIPPED = Path(__file__).resolve().parents[1] / "training" / "policies" / "ppo_residual"


@pytest.mark.skipif(not (SHIPPED / "model.zip").is_file(), reason="no shipped policy")
def test_shipped_policy_loads_and_drives():
    from platoon_env.analysis.episodes import follower_summary, run_episode

    loaded = load_model(SHIPPED)
    assert loaded.residual_scale and loaded.normalizer is not None
    assert (SHIPPED / "model.zip").stat().st_size < 5_000_000
    # one whole held-out episode (120 s, a formation change and turns), against the baseline on it:
    # the measured advantage of the residual policy is in the transients (training/RESULTS.md)
    # in the environment the policy was trained in (its config.json; the evaluation reward)
    config = replace(loaded.env_config, scenario="random", max_cycles=None, reward=EnvConfig().reward)
    env = PlatoonParallelEnv(config=config)
    log = run_episode(env, LearnedPolicy(loaded, env), seed=2_000_000)
    base_env = PlatoonParallelEnv(config=config)
    base = run_episode(base_env, PaperController.for_env(base_env), seed=2_000_000)
    for agent in log.agents:
        s, b = follower_summary(log, agent), follower_summary(base, agent)
        assert not s["collided"]
        assert s["tracking_error_m"]["overall"]["rms"] < 0.5 * b["tracking_error_m"]["overall"]["rms"], agent
        assert s["tracking_error_m"]["overall"]["max"] < 0.5 * b["tracking_error_m"]["overall"]["max"], agent
        assert s["tracking_error_m"]["steady_state"]["rms"] < 0.05, agent
