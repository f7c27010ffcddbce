"""The benchmark: metrics in closed form, ragged statistics, cells, resumability, determinism,
worker processes, Ray, the suites and the command line."""

from __future__ import annotations

import json
import signal
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from platoon_cli import main  # noqa: E402
from platoon_env.config import EnvConfig  # noqa: E402
from training import stats  # noqa: E402
from training.bench_metrics import METRIC_KEYS, follower_metrics  # noqa: E402
from training.experiment import load, loads  # noqa: E402
from training.results import read_results  # noqa: E402
from training.rollout import EpisodeArrays, resolve_policy, run_episodes  # noqa: E402
from training.seeds import TEST_SEED_START  # noqa: E402

EXPERIMENTS = Path(__file__).resolve().parents[1] / "training" / "suites"
TINY = """
name = "tiny"
[env]
scenario = "random"
max_cycles = 250
[evaluation]
episodes = 2
policies = ["paper", "random", "zero"]
[[evaluation.conditions]]
name = "nominal"
[[evaluation.conditions]]
name = "lossy"
sweep = "loss"
level = 0.5
[evaluation.conditions.env.comms]
loss_probability = 0.5
"""


def run(argv, capsys) -> tuple[int, str, str]:
    try:
        code = main([str(a) for a in argv])
    except SystemExit as exc:
        code = exc.code
    out, err = capsys.readouterr()
    return code, out, err


def one_line(err: str) -> str:
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


@pytest.fixture(scope="module")
def tiny_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("exp") / "tiny.toml"
    path.write_text(TINY)
    return path


@pytest.fixture(scope="module")
def reference(tiny_file, tmp_path_factory) -> Path:
    """The tiny benchmark, played in this process."""
    out = tmp_path_factory.mktemp("bench") / "ref"
    assert main(["benchmark", "--config", str(tiny_file), "--out", str(out), "--no-progress"]) == 0
    return out


# ---------------------------------------------------------------------- metrics
def _arrays() -> EpisodeArrays:
    """One world, two followers, 300 steps of 0.1 s; follower 2 collides at step 250."""
    t_n, dt = 300, 0.1
    time_s = np.tile((np.arange(t_n) + 1)[:, None, None] * dt, (1, 1, 2))
    stepped = np.ones((t_n, 1, 2), dtype=bool)
    stepped[251:, 0, 1] = False
    fields = {"time_s": time_s,
              "tracking_error_m": np.stack([np.full(t_n, 0.01), np.full(t_n, 0.03)], axis=1)[:, None, :],
              "gap_error_m": np.stack([np.where(np.arange(t_n) < 100, 0.5, -0.02),
                                       np.where(np.arange(t_n) < 100, 0.5, 0.04)], axis=1)[:, None, :],
              "pose_error_m": np.full((t_n, 1, 2), 0.003),
              "time_to_collision_s": np.stack([np.full(t_n, 999.0), np.linspace(9.0, 1.5, t_n)], axis=1)[:, None, :],
              "collided": np.zeros((t_n, 1, 2)),
              "speed_mps": np.full((t_n, 1, 2), 0.3)}
    fields["collided"][250, 0, 1] = 1.0
    fields["speed_mps"][200:230, 0, 0] = 0.0  # follower 1 stands 3 s while the leader drives
    leader = np.full((t_n, 1), 0.3)
    leader[220:, 0] = 0.0  # ... of which the last 1 s the leader stands too
    return EpisodeArrays(seeds=[7], agents=["follower_1", "follower_2"], fields=fields, stepped=stepped,
                         leader_speed_mps=leader, returns=np.array([[-1.0, -2.0]]), change_times_s=[()],
                         control_period_s=dt)


def test_follower_metrics_closed_form():
    m = follower_metrics(_arrays())
    assert set(m) == set(METRIC_KEYS)
    np.testing.assert_allclose(m["track_rms_m"][0], [0.01, 0.03])
    np.testing.assert_allclose(m["track_max_ss_m"][0], [0.01, 0.03])
    # the first 20 s (200 steps) are not steady state: the gap error there is 0.02 / 0.04 m
    np.testing.assert_allclose(m["gap_rms_ss_m"][0], [0.02, 0.04])
    np.testing.assert_allclose(m["gap_max_m"][0], [0.5, 0.5])
    np.testing.assert_allclose(m["gap_rms_m"][0, 0], np.sqrt((100 * 0.25 + 200 * 0.02 ** 2) / 300))
    assert list(m["collision"][0]) == [0.0, 1.0]
    assert m["min_ttc_s"][0, 0] == 999.0 and m["min_ttc_s"][0, 1] == pytest.approx(9.0 - 7.5 * 250 / 299)
    assert np.isnan(m["string_gain"][0, 0]) and m["string_gain"][0, 1] == pytest.approx(2.0)
    np.testing.assert_allclose(m["pose_rms_m"][0], [0.003, 0.003])
    assert m["stopped_s"][0, 0] == pytest.approx(2.0) and m["stopped_s"][0, 1] == 0.0
    assert list(m["return"][0]) == [-1.0, -2.0]


# ---------------------------------------------------------------------- ragged statistics
def test_columns_match_the_matrix_functions_and_allow_ragged_tasks():
    rng = np.random.default_rng(0)
    x, y = rng.normal(size=(6, 3)), rng.normal(0.5, 1.0, size=(6, 3))
    a = stats.interval_estimate(x, "iqm", rng=5, n_resamples=500)
    assert a == stats.interval_estimate_columns(list(x.T), "iqm", rng=5, n_resamples=500)
    p = stats.probability_of_improvement_ci(x, y, rng=5, n_resamples=500)
    assert p == stats.probability_of_improvement_columns(list(x.T), list(y.T), rng=5, n_resamples=500)
    ragged = [x[:, 0], x[:4, 1], x[:2, 2]]
    iv = stats.interval_estimate_columns(ragged, "iqm", rng=1, n_resamples=500)
    assert iv.point == pytest.approx(stats.iqm(np.concatenate(ragged).reshape(-1, 1)))
    assert iv.low <= iv.point <= iv.high
    assert iv == stats.interval_estimate_columns(ragged, "iqm", rng=1, n_resamples=500)  # deterministic
    prof = stats.performance_profile_columns(ragged, [-1.0, 0.0, 1.0], rng=1, n_resamples=200, higher_is_better=False)
    pooled = np.concatenate(ragged)
    np.testing.assert_allclose(prof.fraction, [(pooled < t).mean() for t in (-1.0, 0.0, 1.0)])
    with pytest.raises(ValueError, match=r"columns\[1\] has 1 run"):
        stats.interval_estimate_columns([x[:, 0], x[:1, 1]], rng=0)


# ---------------------------------------------------------------------- policies
def test_imported_policies_play_like_the_builtin_ones():
    cfg = EnvConfig(scenario="random", max_cycles=80)
    seeds = [TEST_SEED_START, TEST_SEED_START + 1]
    for builtin, imported in (("paper", "baselines:PaperController"),
                              ("pure_pursuit", "baselines:PurePursuitController")):
        a = run_episodes(resolve_policy(builtin), cfg, seeds)
        b = run_episodes(resolve_policy(imported, safety_shield=False), cfg, seeds)
        for name in a.fields:
            np.testing.assert_array_equal(a.fields[name], b.fields[name], err_msg=f"{builtin} {name}")


def test_shield_caps_the_speed_of_learned_and_imported_policies():
    import platoon_env
    from platoon_env.envs.wrappers import ActionShield
    from training.rollout import _Stateless

    env = platoon_env.parallel_env(scenario="random", max_cycles=5)
    obs, _ = env.reset(seed=TEST_SEED_START)
    batch = np.stack([obs[a] for a in env.agents])
    batch[1, env.layout.index["path_remaining"]] = 0.3  # follower 2 knows only 0.3 m of track ahead
    shield = ActionShield(env.config, env.layout)
    full_speed = _Stateless(lambda o: np.ones((o.shape[0], 2)), shield, 2)
    acts = full_speed.act(batch, np.ones(2, dtype=bool))
    limits = [shield.limit(batch[k], k) for k in range(2)]
    np.testing.assert_allclose(acts[:, 0], np.minimum(1.0, limits))
    assert limits[1] < 0.5 and acts[1, 0] == pytest.approx(limits[1])  # the shield does cap
    assert resolve_policy("ppo_residual").shield_text == "on"
    assert resolve_policy("ppo_residual", safety_shield=False).shield_text == "off"
    assert resolve_policy("paper").shield_text == "built-in governor"


# ---------------------------------------------------------------------- the benchmark
def test_benchmark_writes_valid_results_and_the_commands(reference, tiny_file):
    for name in ("results.json", "results.md", "statistics.json", "benchmark.json", "experiment.toml",
                 "plots/profiles.png", "plots/bars_gap_rms_ss_m.png", "plots/fault_levels.png"):
        assert (reference / name).is_file(), name
    results = read_results(reference / "results.json").to_json_dict()
    runs = results["platoon"]["lossy"]["paper"]
    assert list(runs) == [f"seed_{TEST_SEED_START}", f"seed_{TEST_SEED_START + 1}"]
    assert len(runs[f"seed_{TEST_SEED_START}"]["absolute_metrics"]["track_rms_m"]) == 2  # one value per follower
    assert sorted(results["platoon"]) == ["lossy", "nominal"]
    st = json.loads((reference / "statistics.json").read_text())
    cell = st["per_condition"]["nominal"]["zero"]
    assert cell["stopped_s"]["point"] > 20.0 and cell["improvement"]["gap_rms_ss_m"]["point"] == 0.0
    md = (reference / "results.md").read_text()
    assert f"`platoon benchmark --config {tiny_file} --out {reference}`" in md
    assert f"`platoon benchmark --config {tiny_file} --condition lossy --out {reference}-lossy`" in md
    assert "| paper | paper | `paper` | built-in governor |" in md


def test_same_suite_same_results_in_processes_and_resumed(reference, tiny_file, tmp_path, capsys):
    ref = (reference / "results.json").read_bytes()
    code, out, _ = run(["benchmark", "--config", tiny_file, "--out", reference, "--no-progress"], capsys)
    assert code == 0 and "0 cells played, 6 already there" in out
    assert (reference / "results.json").read_bytes() == ref
    other = tmp_path / "jobs2"
    assert run(["benchmark", "--config", tiny_file, "--out", other, "--no-progress", "--jobs", "2"], capsys)[0] == 0
    assert (other / "results.json").read_bytes() == ref
    assert (other / "statistics.json").read_bytes() == (reference / "statistics.json").read_bytes()


def test_ray_tasks_give_the_same_results(reference, tiny_file, tmp_path, capsys):
    pytest.importorskip("ray")
    out = tmp_path / "ray"
    code, _, err = run(["benchmark", "--config", tiny_file, "--out", out, "--no-progress", "--ray", "local",
                        "--jobs", "1"], capsys)
    assert code == 0, err
    assert (out / "results.json").read_bytes() == (reference / "results.json").read_bytes()


def test_ctrl_c_keeps_the_finished_cells_and_the_same_command_continues(reference, tiny_file, tmp_path, capsys,
                                                                       monkeypatch):
    from training import benchmark

    real = benchmark.run_cell
    calls = []

    def press_ctrl_c(cell):  # the second cell: the first Ctrl-C (the command's handler), then it finishes
        calls.append(cell)
        if len(calls) == 2:
            signal.getsignal(signal.SIGINT)(signal.SIGINT, None)
        return real(cell)

    monkeypatch.setattr(benchmark, "run_cell", press_ctrl_c)
    out = tmp_path / "b"
    code, _, err = run(["benchmark", "--config", tiny_file, "--out", out, "--no-progress"], capsys)
    assert code == 130 and "interrupted: kept 2 of 6 cells" in err.splitlines()[-1]
    assert len(list((out / "cells").rglob("*.json"))) == 2 and not (out / "results.json").exists()

    def ctrl_c_now(cell):  # a second Ctrl-C while a cell runs: stops at once
        raise KeyboardInterrupt

    monkeypatch.setattr(benchmark, "run_cell", ctrl_c_now)
    code, _, err = run(["benchmark", "--config", tiny_file, "--out", out, "--no-progress"], capsys)
    assert code == 130 and "kept 2 finished cells" in one_line(err)
    monkeypatch.setattr(benchmark, "run_cell", real)
    code, stdout, _ = run(["benchmark", "--config", tiny_file, "--out", out, "--no-progress"], capsys)
    assert code == 0 and "4 cells played, 2 already there" in stdout
    assert (out / "results.json").read_bytes() == (reference / "results.json").read_bytes()


def test_a_cell_of_another_setup_is_refused_unless_overwrite(reference, tiny_file, tmp_path, capsys):
    import shutil

    out = tmp_path / "b"
    shutil.copytree(reference, out)
    cell = out / "cells" / "nominal" / "paper.json"
    data = json.loads(cell.read_text())
    data["key"] = "0" * 64
    cell.write_text(json.dumps(data))
    code, _, err = run(["benchmark", "--config", tiny_file, "--out", out, "--no-progress"], capsys)
    assert code == 2 and "cells/nominal/paper.json holds results of another setup" in one_line(err)
    code, stdout, _ = run(["benchmark", "--config", tiny_file, "--out", out, "--no-progress", "--overwrite"], capsys)
    assert code == 0 and "1 cells played, 5 already there" in stdout
    assert (out / "results.json").read_bytes() == (reference / "results.json").read_bytes()


@pytest.mark.parametrize("args, needle", [
    (["--condition", "nope"], "--condition nope: no such condition"),
    (["--set", "env.comms.loss_probability=3"], "env.comms.loss_probability must be in [0.0, 1.0], got 3"),
    (["--policy", "ghost.zip"], "no model at 'ghost.zip'"),
    (["--policy", "learned"], "'learned' needs the runs of [train]: give --runs DIR"),
    (["--runs", "nowhere", "--policy", "learned"], "--runs nowhere: no model"),
    (["--suite", "quick"], "give --suite quick|full or --config FILE (one of them)"),
    (["--jobs", "0"], "--jobs must be an integer >= 1"),
])
def test_bad_input_is_one_line_and_writes_nothing(tiny_file, tmp_path, capsys, monkeypatch, args, needle):
    monkeypatch.chdir(tmp_path)
    code, _, err = run(["benchmark", "--config", tiny_file, "--out", tmp_path / "b", *args], capsys)
    assert code == 2 and needle in one_line(err)
    assert not (tmp_path / "b").exists()


def test_the_out_folder_is_checked_first(tiny_file, tmp_path, capsys):
    (tmp_path / "file").write_text("precious")
    code, _, err = run(["benchmark", "--config", tiny_file, "--out", tmp_path / "file"], capsys)
    assert code == 2 and "exists and is not a folder" in one_line(err)
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("mine")
    code, _, err = run(["benchmark", "--config", tiny_file, "--out", tmp_path / "mine"], capsys)
    assert code == 2 and "does not look like a benchmark folder" in one_line(err)
    assert sorted(p.name for p in (tmp_path / "mine").iterdir()) == ["notes.txt"]


# ---------------------------------------------------------------------- suites
def test_the_suites_cover_the_conditions_and_quick_is_a_subset_of_full():
    full, quick = load(EXPERIMENTS / "full.toml"), load(EXPERIMENTS / "quick.toml")
    kinds = ("nominal", "bursty_latency", "outages", "laser_faults", "slip_noise", "people", "combined")
    names = {c.name for c in full.conditions}
    for kind in kinds:
        for loc in ("gt", "slam"):
            for n in (2, 8):
                assert f"{kind}-{loc}-n{n}" in names
    assert full.condition("combined-slam-n8").env.localization == "slam"
    assert full.condition("combined-slam-n8").env.n_followers == 8
    assert {c.sweep for c in full.conditions if c.sweep} == {"burst_rate", "slip_rate", "laser_dropout"}
    for suite in (full, quick):
        for c in suite.conditions:
            assert c.episodes >= 10 and min(c.seeds) >= TEST_SEED_START
            assert c.policies == ("paper", "pure_pursuit", "random", "shipped") and c.safety_shield
    for c in quick.conditions:  # the same name is the same cell: its figures are the full suite's
        assert full.condition(c.name).env == c.env and full.condition(c.name).seeds == c.seeds
    assert {f"{k}-gt-n2" for k in kinds} <= {c.name for c in quick.conditions}
    combined = quick.condition("combined-slam-n2").env
    assert combined.people.count == 4 and combined.comms.outages and combined.laser_faults.dropout_probability > 0


def test_train_residual_faults_file_trains_on_a_mix_with_the_shield():
    exp = load(EXPERIMENTS / "train_residual_faults.toml")
    t = exp.train
    assert t.algorithm == "ppo" and t.residual and t.safety_shield and len(t.mix) >= 4
    assert 1_000_000 <= t.timesteps <= 2_000_000
    envs = [m.env for m in t.mix]
    assert any(e.comms.bursty for e in envs) and any(e.laser_faults.active for e in envs)
    assert any(e.motion.slip_rate_per_s > 0 for e in envs) and any(e.people.count > 0 for e in envs)
    assert exp.train_config(0, "runs/x").n_envs == sum(m.worlds for m in t.mix)


def test_experiment_policies_expand_shipped_and_check_names():
    exp = loads('[evaluation]\npolicies = ["paper", "shipped"]\n')
    from training.benchmark import plan_benchmark
    from training.policy import shipped_policy_names

    plan = plan_benchmark(exp)
    assert [p.name for p in plan.policies] == ["paper", *shipped_policy_names()]
    assert all(p.safety_shield for p in plan.policies if p.kind == "model")
