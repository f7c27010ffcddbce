"""The ``platoon`` commands on bad input and Ctrl-C: one line on stderr, exit status 2 (bad input)
or 130 (interrupted), no traceback, and nothing left behind that looks complete.

Ctrl-C is simulated by raising ``KeyboardInterrupt`` from a monkeypatched step, never with a signal.
"""

from __future__ import annotations

import gzip
import json
import os
import signal
from pathlib import Path

import numpy as np
import pytest

from platoon_cli import main
from platoon_cli.support import (
    EXIT_INTERRUPTED,
    CliError,
    GracefulInterrupt,
    Interrupted,
    OutputDir,
)
from platoon_env.util.files import atomic_path, atomic_write_text


def run(argv, capsys) -> tuple[int, str, str]:
    try:
        code = main([str(a) for a in argv])
    except SystemExit as exc:  # argparse errors
        code = exc.code
    out, err = capsys.readouterr()
    return code, out, err


def assert_one_line(err: str, *needles: str) -> None:
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])


def leftovers(folder: Path) -> list[str]:
    """Hidden staging / temporary names left in ``folder`` (recursively)."""
    return sorted(str(p.relative_to(folder)) for p in folder.rglob(".*") if ".partial-" in p.name
                  or ".tmp-" in p.name or ".replaced-" in p.name or ".old-" in p.name)


# ---------------------------------------------------------------------- platoon_cli.support, platoon_env.util.files
def test_atomic_path_renames_only_a_complete_file(tmp_path):
    target = tmp_path / "model.zip"
    with atomic_path(target) as tmp:
        assert tmp.suffix == ".zip" and tmp.parent == tmp_path and tmp.name.startswith(".model.tmp-")
        tmp.write_bytes(b"complete")
    assert target.read_bytes() == b"complete"
    with pytest.raises(KeyboardInterrupt), atomic_path(target) as tmp:
        tmp.write_bytes(b"half")
        raise KeyboardInterrupt
    assert target.read_bytes() == b"complete" and leftovers(tmp_path) == []
    atomic_write_text(tmp_path / "a.json", "{}")
    assert (tmp_path / "a.json").read_text() == "{}"


def test_output_dir_checks_before_creating_anything(tmp_path, monkeypatch):
    (tmp_path / "file").write_text("x")
    with pytest.raises(CliError, match="exists and is not a folder"):
        OutputDir(tmp_path / "file")
    with pytest.raises(CliError, match="is a file, not a folder"):
        OutputDir(tmp_path / "file" / "sub" / "out")
    full = tmp_path / "full"
    full.mkdir()
    (full / "keep.txt").write_text("mine")
    with pytest.raises(CliError, match=r"is not empty \(1 entries\); pass --overwrite"):
        OutputDir(full)
    with pytest.raises(CliError, match="does not look like an output of `platoon demo`"):
        OutputDir(full, overwrite=True, signature=("summary.json",), command="platoon demo")
    monkeypatch.chdir(full)
    (full / "summary.json").write_text("{}")
    with pytest.raises(CliError, match="current folder"):
        OutputDir(".", overwrite=True, signature=("summary.json",))
    monkeypatch.setattr(os, "access", lambda path, mode: False)
    with pytest.raises(CliError, match="cannot write in"):
        OutputDir(tmp_path / "new")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file", "full"]


@pytest.mark.parametrize("staged", [True, False])
def test_output_dir_replaces_a_previous_output_as_a_whole(tmp_path, staged):
    out = tmp_path / "a" / "b" / "out"
    with OutputDir(out, staged=staged) as folder:
        (folder / "summary.json").write_text("old")
        (folder / "old_only.txt").write_text("old")
    assert sorted(p.name for p in out.iterdir()) == ["old_only.txt", "summary.json"]
    # a failed / interrupted replacement leaves the old output as it was
    with pytest.raises(Interrupted, match=r"nothing written to .*out \(its previous contents are kept\)"):
        with OutputDir(out, overwrite=True, signature=("summary.json",), staged=staged) as folder:
            (folder / "summary.json").write_text("new, half")
            raise KeyboardInterrupt
    assert (out / "summary.json").read_text() == "old" and (out / "old_only.txt").is_file()
    with pytest.raises(ValueError), OutputDir(out, overwrite=True, signature=("summary.json",), staged=staged):
        raise ValueError("bad")
    assert (out / "summary.json").read_text() == "old"
    # a complete replacement: no old file mixes with the new ones
    with OutputDir(out, overwrite=True, signature=("summary.json",), staged=staged) as folder:
        (folder / "summary.json").write_text("new")
    assert sorted(p.name for p in out.iterdir()) == ["summary.json"] and (out / "summary.json").read_text() == "new"
    assert leftovers(tmp_path) == []
    # the folders it had to create are removed again when nothing is written
    fresh = tmp_path / "x" / "y" / "z"
    with pytest.raises(Interrupted), OutputDir(fresh, staged=staged):
        raise KeyboardInterrupt
    assert not (tmp_path / "x").exists()


def test_graceful_interrupt_requests_then_interrupts(capsys):
    stop = GracefulInterrupt("platoon train")
    with stop:
        stop.handle()
        assert stop.requested
        with pytest.raises(KeyboardInterrupt):
            stop.handle()
    assert "platoon train: Ctrl-C: stopping" in capsys.readouterr().err


# ---------------------------------------------------------------------- slam-log
def _scan_line(k: int, x: float, n_beams: int = 181) -> str:
    ranges = " ".join(f"{3.0 + 0.5 * np.sin(0.1 * j + 0.05 * k):.3f}" for j in range(n_beams))
    t = 100.0 + 0.5 * k
    return f"FLASER {n_beams} {ranges} {x} 0 0 {x} 0 0 {t} host {t}\n"


def _small_log(path: Path, n: int = 30, corrupt: dict[int, float] | None = None, gz: bool = False) -> Path:
    text = "".join(_scan_line(k, (corrupt or {}).get(k, 0.1 * k)) for k in range(n))
    if gz:
        path.write_bytes(gzip.compress(text.encode()))
    else:
        path.write_text(text)
    return path


def test_slam_log_truncated_gzip_is_one_line(tmp_path, capsys):
    log = _small_log(tmp_path / "x.log.gz", n=300, gz=True)
    log.write_bytes(log.read_bytes()[: log.stat().st_size // 2])
    code, _, err = run(["slam-log", log, "--out", tmp_path / "o"], capsys)
    assert code == 2
    assert_one_line(err, "platoon slam-log: error:", "truncated or corrupt gzip file")
    assert not (tmp_path / "o").exists() and leftovers(tmp_path) == []


@pytest.mark.parametrize("bad_x", [1e4, 1e6])
def test_slam_log_keeps_a_scan_with_a_corrupt_odometry_value(tmp_path, capsys, bad_x):
    log = _small_log(tmp_path / "x.log", corrupt={12: bad_x})
    code, out, err = run(["slam-log", log, "--out", tmp_path / "o"], capsys)
    assert code == 0, err
    assert_one_line(err, "platoon slam-log: warning:", "every scan kept; 2 of 29 odometry steps implausible",
                    "line 13")
    assert "30 scans" in out and "2 odometry steps unknown" in out
    assert (tmp_path / "o" / "map.pgm").stat().st_size < 1_000_000  # 169 MB with the corrupt value in the map
    summary = (tmp_path / "o" / "summary.yaml").read_text()
    assert "implausible_odometry_steps: 2" in summary and "line: 13" in summary


def test_slam_log_checks_out_before_reading_the_log(tmp_path, capsys, monkeypatch):
    from platoon_env.slam import logrun

    monkeypatch.setattr(logrun, "run_log", lambda *a, **k: pytest.fail("the log was read"))
    log = _small_log(tmp_path / "x.log")
    (tmp_path / "file").write_text("precious")
    code, _, err = run(["slam-log", log, "--out", tmp_path / "file"], capsys)
    assert code == 2 and (tmp_path / "file").read_text() == "precious"
    assert_one_line(err, "--out", "exists and is not a folder")
    code, _, err = run(["slam-log", log, "--out", tmp_path / "file" / "sub"], capsys)
    assert code == 2
    assert_one_line(err, "is a file, not a folder")


def test_slam_log_refuses_a_non_empty_out_unless_overwrite(tmp_path, capsys):
    log = _small_log(tmp_path / "x.log")
    out = tmp_path / "o"
    assert run(["slam-log", log, "--out", out], capsys)[0] == 0
    (out / "stale.txt").write_text("from an older run")
    code, _, err = run(["slam-log", log, "--out", out], capsys)
    assert code == 2
    assert_one_line(err, "is not empty", "--overwrite")
    code, _, err = run(["slam-log", log, "--out", out, "--overwrite"], capsys)
    assert code == 0, err
    assert not (out / "stale.txt").exists() and (out / "map.yaml").is_file()
    other = tmp_path / "other"
    other.mkdir()
    (other / "thesis.tex").write_text("precious")
    code, _, err = run(["slam-log", log, "--out", other, "--overwrite"], capsys)
    assert code == 2 and (other / "thesis.tex").read_text() == "precious"
    assert_one_line(err, "does not look like an output of `platoon slam-log`")


def test_slam_log_ctrl_c_keeps_the_previous_output(tmp_path, capsys, monkeypatch):
    from platoon_env.slam import logrun

    log = _small_log(tmp_path / "x.log")
    out = tmp_path / "o"
    assert run(["slam-log", log, "--out", out], capsys)[0] == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    real = logrun.run_log

    def interrupted(log_path, out_dir, **kw):
        real(log_path, out_dir, **kw)  # writes everything into the staging folder ...
        raise KeyboardInterrupt  # ... and is interrupted before the swap

    monkeypatch.setattr(logrun, "run_log", interrupted)
    code, _, err = run(["slam-log", log, "--out", out, "--overwrite", "--seed", "3"], capsys)
    assert code == EXIT_INTERRUPTED
    assert_one_line(err, "platoon slam-log: interrupted: nothing written to", "previous contents are kept")
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before and leftovers(tmp_path) == []


@pytest.mark.parametrize("argv, needle", [
    (["--cell", "1e-4"], "--cell 1e-4: SlamConfig.cell_size_m must be in [0.01, 5] m, got 0.0001"),
    (["--cell", "0.015", "--preset", "improved"], "SlamConfig.window_cells must be <= 2000, got 2667"),
    (["--cell", "nan"], "--cell must be a positive number"),
])
def test_slam_log_bad_cell_sizes(tmp_path, capsys, argv, needle):
    log = _small_log(tmp_path / "x.log")
    code, _, err = run(["slam-log", log, "--out", tmp_path / "o", *argv], capsys)
    assert code == 2
    assert_one_line(err, needle)
    assert not (tmp_path / "o").exists()


def test_slam_log_refuses_a_map_too_large_for_memory(tmp_path, capsys):
    log = tmp_path / "far.log"
    # a plausible walk (2.5 m per 0.5 s) over 1.25 km: at 0.01 m cells a map of 1e10 cells
    log.write_text("".join(_scan_line(k, 2.5 * k) for k in range(500)))
    code, _, err = run(["slam-log", log, "--out", tmp_path / "o", "--cell", "0.01"], capsys)
    assert code == 2
    assert_one_line(err, "far.log spans 1248 m x 0 m", "cells, more than 2e+07; use larger cells")


def test_slam_log_help_documents_the_behaviour(capsys):
    with pytest.raises(SystemExit):
        main(["slam-log", "--help"])
    text = capsys.readouterr().out
    for needle in ("--overwrite", "exit status", "130", "temporary name", "skipped"):
        assert needle in text, needle


# ---------------------------------------------------------------------- demo
@pytest.fixture
def short_demo(monkeypatch):
    """``platoon demo`` on 30 steps of the paper scenario (the figures and the GIF are still made)."""
    import platoon_env

    real = platoon_env.parallel_env
    monkeypatch.setattr(platoon_env, "parallel_env", lambda **kw: real(max_cycles=30, **kw))


def test_demo_checks_out_before_the_simulation(tmp_path, capsys, monkeypatch):
    import platoon_env

    monkeypatch.setattr(platoon_env, "parallel_env", lambda **kw: pytest.fail("the simulation started"))
    (tmp_path / "file").write_text("precious")
    code, _, err = run(["demo", "--out", tmp_path / "file", "--quiet"], capsys)
    assert code == 2 and (tmp_path / "file").read_text() == "precious"
    assert_one_line(err, "platoon demo: error: --out", "exists and is not a folder")
    old = tmp_path / "old"
    old.mkdir()
    (old / "summary.json").write_text('{"old": true}')
    code, _, err = run(["demo", "--out", old, "--quiet"], capsys)
    assert code == 2
    assert_one_line(err, "is not empty", "--overwrite")


def test_demo_ctrl_c_while_writing_the_gif_leaves_the_older_run_alone(tmp_path, capsys, monkeypatch, short_demo):
    from platoon_env.viz import plots

    out = tmp_path / "demo"
    out.mkdir()
    (out / "summary.json").write_text('{"old": true}')

    def half_gif(frames, path, fps=12):
        Path(path).write_bytes(b"GIF89a" + bytes(100))  # a well-formed start ...
        raise KeyboardInterrupt  # ... and Ctrl-C before the last frame

    monkeypatch.setattr(plots, "write_animation", half_gif)
    code, _, err = run(["demo", "--localization", "ground_truth", "--out", out, "--quiet", "--overwrite"], capsys)
    assert code == EXIT_INTERRUPTED
    assert_one_line(err, "platoon demo: interrupted: nothing written to", "previous contents are kept")
    assert sorted(p.name for p in out.iterdir()) == ["summary.json"]
    assert (out / "summary.json").read_text() == '{"old": true}' and leftovers(tmp_path) == []


def test_demo_overwrite_replaces_the_older_run_as_a_whole(tmp_path, capsys, short_demo):
    out = tmp_path / "demo"
    out.mkdir()
    (out / "summary.json").write_text('{"old": true}')
    (out / "demo.gif").write_bytes(b"GIF89a old")
    code, stdout, err = run(["demo", "--localization", "ground_truth", "--out", out, "--quiet", "--overwrite",
                             "--no-figures"], capsys)
    assert code == 0, err
    assert sorted(p.name for p in out.iterdir()) == ["summary.json"]  # the old GIF is gone
    assert "\"old\"" not in (out / "summary.json").read_text() and f"wrote {out / 'summary.json'}" in stdout
    assert leftovers(tmp_path) == []


def test_demo_help_documents_the_behaviour(capsys):
    with pytest.raises(SystemExit):
        main(["demo", "--help"])
    text = capsys.readouterr().out
    for needle in ("--overwrite", "exit status", "130", "Ctrl-C", "staging folder"):
        assert needle in text, needle


# ---------------------------------------------------------------------- train
sb3 = pytest.importorskip  # (train and evaluate need the train extra)
TRAIN = ["--timesteps", "1024", "--max-cycles", "40", "--n-envs", "1", "--eval-freq", "512", "--eval-episodes", "1",
         "--checkpoint-freq", "256", "--no-progress", "--hparam", "n_steps=128", "--hparam", "batch_size=64",
         "--hparam", "n_epochs=1"]


@pytest.fixture
def no_envs(monkeypatch):
    """Fails the test if a VecEnv is built (the command must stop before any work)."""
    sb3("stable_baselines3")
    import platoon_env

    monkeypatch.setattr(platoon_env, "vector_env", lambda *a, **k: pytest.fail("an env was built"))


@pytest.mark.parametrize("argv, needle", [
    (["--hparam", "n_steps=abc"], "train.hparams.n_steps must be an integer in [1, 1_000_000], got abc"),
    (["--hparam", "learning_rate=-1"], "train.hparams.learning_rate must be a number in (0, 1], got -1"),
    (["--hparam", "policy_kwargs=3"], "train.hparams.policy_kwargs must be a JSON object"),
    (["--timesteps", "abc"], "--timesteps must be an integer"),
    (["--n-envs", "100000"], "--n-envs must be an integer >= 1 and <= 1024"),
    (["--max-cycles", "1000000000"], "command line: env.max_cycles must be <= 1000000"),
    (["--seed", "-1"], "--seed must be an integer >= 0"),
    (["--reward", "collision_penalty=abc"], "command line: env.reward.collision_penalty must be a finite number"),
    (["--set", "env.comms.loss_probability=2"], "command line: env.comms.loss_probability must be in [0.0, 1.0]"),
    (["--seeds", "3-1"], "train.seeds must be a range"),
    (["--seed", "1", "--seeds", "0-2"], "give --seed or --seeds, not both"),
    (["--task", "no_such_module_x:task"], "env.task: cannot import 'no_such_module_x:task'"),
    (["--config", "missing.toml"], "missing.toml: cannot read the experiment file"),
])
def test_train_bad_values_are_one_line_before_any_work(tmp_path, capsys, no_envs, argv, needle):
    code, _, err = run(["train", "--out", tmp_path / "run", *argv], capsys)
    assert code == 2
    assert_one_line(err, needle)
    assert not (tmp_path / "run").exists()


def test_train_checks_out_before_building_envs(tmp_path, capsys, no_envs):
    (tmp_path / "file").write_text("precious")
    code, _, err = run(["train", "--out", tmp_path / "file"], capsys)
    assert code == 2 and (tmp_path / "file").read_text() == "precious"
    assert_one_line(err, "platoon train: error: --out", "exists and is not a folder")
    code, _, err = run(["train"], capsys)
    assert code == 2
    assert_one_line(err, "--out DIR is required (or --resume DIR)")


def test_train_ctrl_c_saves_a_resumable_run(tmp_path, capsys, monkeypatch):
    sb3("stable_baselines3")
    from stable_baselines3 import PPO

    from training import callbacks
    from training.policy import load_model

    out = tmp_path / "run"
    real = callbacks.ThroughputCallback._on_step

    def ctrl_c(self):  # Ctrl-C in the middle of the second rollout
        if self.num_timesteps >= 300:
            raise KeyboardInterrupt
        return True

    monkeypatch.setattr(callbacks.ThroughputCallback, "_on_step", ctrl_c)
    code, _, err = run(["train", "--out", out, *TRAIN], capsys)
    assert code == EXIT_INTERRUPTED
    assert_one_line(err, "platoon train: interrupted: saved", "after 300 of 1024 timesteps",
                    f"continue with: platoon train --resume {out}")
    summary = json.loads((out / "train_summary.json").read_text())
    assert summary["interrupted"] is True and summary["timesteps"] == 300 and summary["target_timesteps"] == 1024
    for name in ("model.zip", "vecnormalize.pkl", "resume_state.pkl", "config.json"):
        assert (out / name).is_file(), name
    assert PPO.load(out / "model.zip", device="cpu").num_timesteps == 300
    assert load_model(out).normalizer is not None
    assert leftovers(tmp_path) == []

    monkeypatch.setattr(callbacks.ThroughputCallback, "_on_step", real)
    code, stdout, err = run(["train", "--resume", out, "--no-progress"], capsys)
    assert code == 0, err
    summary = json.loads((out / "train_summary.json").read_text())
    assert summary["interrupted"] is False and summary["timesteps"] == 1024  # as an uninterrupted run
    assert [s["interrupted"] for s in summary["segments"]] == [True, False]
    assert not (out / "resume_state.pkl").exists()
    evals = np.load(out / "eval" / "evaluations.npz")
    assert list(evals["timesteps"]) == [512, 1024]
    steps = sorted(int(p.name.split("_")[1]) for p in (out / "checkpoints").glob("model_*_steps.zip"))
    assert steps == [256, 512, 768, 1024]
    assert leftovers(tmp_path) == []

    code, _, err = run(["train", "--resume", out], capsys)
    assert code == 2
    assert_one_line(err, "the run is complete (1024 of 1024 timesteps); nothing to resume")
    code, _, err = run(["train", "--resume", out, "--algo", "sac", "--timesteps", "5"], capsys)
    assert code == 2
    assert_one_line(err, "--algo, --timesteps cannot be given with it")
    code, _, err = run(["train", "--resume", out, "--config", "x.toml", "--set", "env.max_cycles=3"], capsys)
    assert code == 2
    assert_one_line(err, "--config, --set cannot be given with it")
    (tmp_path / "notarun").mkdir()
    code, _, err = run(["train", "--resume", tmp_path / "notarun"], capsys)
    assert code == 2
    assert_one_line(err, "not a run folder of `platoon train` (no config.json, train_summary.json, model.zip)")


def test_train_first_ctrl_c_stops_at_the_next_step(tmp_path, capsys, monkeypatch):
    """The SIGINT handler (called directly, no signal) only requests a stop; learning ends at the
    next step and the run is saved as interrupted."""
    sb3("stable_baselines3")
    from training import callbacks

    def press_once(self):
        if self.num_timesteps >= 600 and not self.should_stop():
            signal.getsignal(signal.SIGINT)(signal.SIGINT, None)  # the command's handler: the first Ctrl-C
        return not self.should_stop()

    monkeypatch.setattr(callbacks.StopOnRequestCallback, "_on_step", press_once)
    out = tmp_path / "run"
    code, _, err = run(["train", "--out", out, *TRAIN], capsys)
    assert code == EXIT_INTERRUPTED and "Traceback" not in err
    assert "Ctrl-C: stopping at the next step" in err
    assert "platoon train: interrupted: saved" in err.strip().splitlines()[-1]
    summary = json.loads((out / "train_summary.json").read_text())
    assert summary["interrupted"] is True and summary["timesteps"] == 600


def test_train_rerun_into_the_same_out_needs_overwrite_and_does_not_mix_runs(tmp_path, capsys, monkeypatch):
    sb3("stable_baselines3")
    import platoon_env

    out = tmp_path / "run"
    assert run(["train", "--out", out, *TRAIN], capsys)[0] == 0
    assert len(list((out / "checkpoints").glob("*.zip"))) == 4
    code, _, err = run(["train", "--out", out, *TRAIN], capsys)
    assert code == 2
    assert_one_line(err, "is not empty", "--overwrite")
    # Ctrl-C before the new run has a model: the old run is put back untouched
    before = sorted(str(p.relative_to(out)) for p in out.rglob("*"))
    real = platoon_env.vector_env

    def ctrl_c(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(platoon_env, "vector_env", ctrl_c)
    code, _, err = run(["train", "--out", out, *TRAIN, "--overwrite"], capsys)
    assert code == EXIT_INTERRUPTED
    assert_one_line(err, "interrupted: nothing written to", "previous contents are kept")
    assert sorted(str(p.relative_to(out)) for p in out.rglob("*")) == before
    monkeypatch.setattr(platoon_env, "vector_env", real)
    code, _, err = run(["train", "--out", out, *TRAIN, "--overwrite", "--checkpoint-freq", "0", "--seed", "5"],
                       capsys)
    assert code == 0, err
    assert not (out / "checkpoints").exists()  # no old checkpoint beside the new config.json
    assert json.loads((out / "config.json").read_text())["train"]["seed"] == 5
    assert leftovers(tmp_path) == []


# ---------------------------------------------------------------------- evaluate
@pytest.mark.parametrize("argv, needle", [
    (["--seed-start", "-5"], "--seed-start must be an integer >= 0"),
    (["--episodes", "-1"], "--episodes must be an integer >= 0"),
    (["--episodes", "x"], "--episodes must be an integer, got 'x'"),
    (["--max-cycles", "0"], "--max-cycles must be an integer >= 1"),
    (["--residual", "5"], "--residual must be a number > 0 and <= 2"),
])
def test_evaluate_bad_values_are_one_line(tmp_path, capsys, argv, needle):
    sb3("stable_baselines3")
    code, _, err = run(["evaluate", "--policy", "baseline", "--out", tmp_path / "ev", *argv], capsys)
    assert code == 2
    assert_one_line(err, needle)
    assert not (tmp_path / "ev").exists()


def test_evaluate_checks_out_first_and_ctrl_c_keeps_it(tmp_path, capsys, monkeypatch):
    sb3("stable_baselines3")
    import platoon_env.analysis.episodes as experiment

    (tmp_path / "file").write_text("precious")
    monkeypatch.setattr(experiment, "run_episode", lambda *a, **k: pytest.fail("an episode ran"))
    code, _, err = run(["evaluate", "--policy", "baseline", "--out", tmp_path / "file"], capsys)
    assert code == 2 and (tmp_path / "file").read_text() == "precious"
    assert_one_line(err, "platoon evaluate: error: --out", "exists and is not a folder")

    out = tmp_path / "ev"
    out.mkdir()
    (out / "results.json").write_text("{}")
    calls = []

    def ctrl_c(*a, **k):
        calls.append(1)
        raise KeyboardInterrupt

    monkeypatch.setattr(experiment, "run_episode", ctrl_c)
    code, _, err = run(["evaluate", "--policy", "baseline", "--out", out, "--episodes", "1", "--paper-episodes",
                        "0", "--max-cycles", "20", "--quiet", "--overwrite"], capsys)
    assert code == EXIT_INTERRUPTED and calls
    assert_one_line(err, "platoon evaluate: interrupted: nothing written to", "previous contents are kept")
    assert sorted(p.name for p in out.iterdir()) == ["results.json"] and leftovers(tmp_path) == []


def test_train_and_evaluate_help_document_the_behaviour(capsys):
    sb3("stable_baselines3")
    for cmd, needles in (("train", ("--resume", "--overwrite", "interrupted", "130", "temporary name")),
                         ("evaluate", ("--overwrite", "130", "staging folder", "exit status"))):
        with pytest.raises(SystemExit):
            main([cmd, "--help"])
        text = capsys.readouterr().out
        for needle in needles:
            assert needle in text, (cmd, needle)


# ---------------------------------------------------------------------- experiment files
FAULTY = """
name = "faulty"
[env]
scenario = "random"
max_cycles = 40
[env.comms]
loss_probability = 0.3
latency_scans = 1
[env.laser_faults]
dropout_probability = 0.2
[train]
timesteps = 1024
n_envs = 1
eval_freq = 512
eval_episodes = 1
checkpoint_freq = 256
[train.hparams]
n_steps = 128
batch_size = 64
n_epochs = 1
[evaluation]
episodes = 1
policies = ["paper", "learned"]
[[evaluation.conditions]]
name = "faulty"
[[evaluation.conditions]]
name = "lossier"
[evaluation.conditions.env.comms]
loss_probability = 0.6
"""


def _has_the_faults(config, loss: float = 0.3) -> bool:
    return (config.comms.loss_probability, config.comms.latency_scans,
            config.laser_faults.dropout_probability) == (loss, 1, 0.2)


@pytest.fixture
def built_envs(monkeypatch):
    """The EnvConfig of every VecEnv built (training and validation)."""
    sb3("stable_baselines3")
    import platoon_env

    real, configs = platoon_env.vector_env, []

    def record(*args, **kwargs):
        configs.append(kwargs["config"])
        return real(*args, **kwargs)

    monkeypatch.setattr(platoon_env, "vector_env", record)
    return configs


def test_train_config_faults_reach_training_resume_and_evaluation(tmp_path, capsys, monkeypatch, built_envs):
    from training import callbacks, rollout
    from training.experiment import load

    exp, out = tmp_path / "faulty.toml", tmp_path / "run"
    exp.write_text(FAULTY)
    real = callbacks.ThroughputCallback._on_step

    def ctrl_c(self):
        if self.num_timesteps >= 300:
            raise KeyboardInterrupt
        return True

    monkeypatch.setattr(callbacks.ThroughputCallback, "_on_step", ctrl_c)
    code, _, err = run(["train", "--config", exp, "--out", out, "--no-progress"], capsys)
    assert code == EXIT_INTERRUPTED, err
    assert len(built_envs) == 2 and all(_has_the_faults(c) for c in built_envs)  # training and validation envs
    assert _has_the_faults(load(out / "experiment.toml").env)  # the run folder keeps the resolved file
    started_with = built_envs[0]

    built_envs.clear()
    monkeypatch.setattr(callbacks.ThroughputCallback, "_on_step", real)
    code, _, err = run(["train", "--resume", out, "--no-progress"], capsys)
    assert code == 0, err
    assert built_envs and all(c == started_with for c in built_envs)  # exactly the env the run started with
    assert json.loads((out / "train_summary.json").read_text())["timesteps"] == 1024

    played = []
    real_episodes = rollout.run_episodes
    monkeypatch.setattr(rollout, "run_episodes", lambda spec, config, seeds: played.append(
        (spec.name, config)) or real_episodes(spec, config, seeds))
    code, stdout, err = run(["evaluate", "--config", exp, "--runs", out, "--out", tmp_path / "ev", "--quiet"], capsys)
    assert code == 0, err
    assert sorted(name for name, _ in played) == ["learned", "learned", "paper", "paper"]
    assert all(_has_the_faults(c, 0.3) or _has_the_faults(c, 0.6) for _, c in played)
    assert sum(_has_the_faults(c, 0.6) for _, c in played) == 2
    tasks = json.loads((tmp_path / "ev" / "results.json").read_text())["platoon"]
    assert sorted(tasks) == ["faulty", "lossier"] and sorted(tasks["faulty"]) == ["learned", "paper"]


@pytest.mark.parametrize("line, needle", [
    ("[env.comms]\nloss_probabilty = 0.3", "env.comms: unknown field(s) ['loss_probabilty'] for CommsSpec"),
    ("[env.comms]\nloss_probability = 3.0", "env.comms.loss_probability must be in [0.0, 1.0], got 3.0"),
    ("[train]\ntimesteps = \"many\"", "train.timesteps must be an integer"),
])
def test_a_bad_experiment_file_is_one_line_and_writes_nothing(tmp_path, capsys, no_envs, line, needle):
    exp = tmp_path / "bad.toml"
    exp.write_text(f'[env]\nscenario = "random"\n{line}\n')
    for argv in (["train", "--config", exp, "--out", tmp_path / "out"],
                 ["evaluate", "--config", exp, "--out", tmp_path / "out"],
                 ["benchmark", "--config", exp, "--out", tmp_path / "out"]):
        code, _, err = run(argv, capsys)
        assert code == 2, (argv, err)
        assert_one_line(err, f"{exp}: {needle}")
        assert not (tmp_path / "out").exists()


def test_train_seeds_trains_each_seed_and_draws_the_learning_curves(tmp_path, capsys, built_envs):
    exp, out = tmp_path / "faulty.toml", tmp_path / "runs"
    exp.write_text(FAULTY)
    code, stdout, err = run(["train", "--config", exp, "--seeds", "0-1", "--out", out, "--no-progress",
                             "--set", "train.timesteps=512", "--set", "train.eval_freq=256"], capsys)
    assert code == 0, err
    for seed in (0, 1):
        assert (out / f"seed_{seed}" / "model.zip").is_file()
        saved = json.loads((out / f"seed_{seed}" / "config.json").read_text())
        assert saved["train"]["seed"] == seed
    import csv

    rows = list(csv.DictReader((out / "curves.csv").read_text().splitlines()))
    validation = [r for r in rows if r["curve"] == "validation"]
    assert [int(float(r["timesteps"])) for r in validation] == [256, 512]
    assert all(int(r["n_seeds"]) == 2 and float(r["low"]) <= float(r["mean"]) <= float(r["high"]) for r in validation)
    assert (out / "curves.png").stat().st_size > 1000
    assert "learning curves" in stdout
