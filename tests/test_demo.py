"""`platoon demo`: the paper's experiment end to end, its files and its summary."""

import json

import numpy as np
import pytest
from _phases import settled_phases

from platoon_cli import main
from platoon_cli.demo import run_demo
from platoon_env.analysis.metrics import steady_state_mask


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo")
    summary = run_demo(localization="slam", seed=0, out_dir=out, progress=False)
    return out, summary


def test_files_are_written_and_not_empty(demo):
    out, _ = demo
    for name in ("summary.json", "tracks.png", "errors.png", "demo.gif"):
        assert (out / name).stat().st_size > 1000, name
    assert (out / "tracks.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (out / "demo.gif").read_bytes()[:6] in (b"GIF89a", b"GIF87a")


def test_summary_json_agrees_with_the_per_step_infos(demo):
    out, summary = demo
    saved = json.loads((out / "summary.json").read_text())
    log = summary["_log"]
    assert saved["seed"] == 0 and saved["localization"] == "slam"
    assert saved["sim_time_s"] == pytest.approx(722.0)
    assert saved["config"]["localization"] == "slam"
    for agent in ("follower_1", "follower_2"):
        inf = log.infos[agent]
        f = saved["followers"][agent]
        steady = steady_state_mask(inf["time_s"], log.change_times_s)
        assert f["tracking_error_m"]["overall"]["max"] == pytest.approx(inf["tracking_error_m"].max())
        assert f["tracking_error_m"]["steady_state"]["max"] == pytest.approx(inf["tracking_error_m"][steady].max())
        assert f["gap_error_m"]["steady_state"]["rms"] == pytest.approx(
            np.sqrt(np.mean(inf["gap_error_m"][steady] ** 2)))
        assert f["pose_error_m"]["max"] == pytest.approx(inf["pose_error_m"].max())
        assert f["leader_hidden_fraction"] == pytest.approx(1.0 - inf["leader_visible"].mean())
        assert f["collided"] == bool(inf["collided"].any())


def test_paper_preset_slam_meets_the_paper_figures(demo):
    """Issue-level acceptance on the default seed (benchmarks/bench_paper.py runs 6 seeds):
    own- and leader-pose error RMS <= 0.10 m and max <= 0.25 m, including the long stretch in
    which follower_1 hides the leader from follower_2; steady-state tracking <= 0.24 m and gap
    <= 0.16 m (the paper's figures); no collision."""
    _, summary = demo
    log = summary["_log"]
    for agent in log.agents:
        inf = log.infos[agent]
        own = inf["pose_error_m"]
        lead = inf["leader_pose_error_m"][np.isfinite(inf["leader_pose_error_m"])]
        assert own.size == lead.size == 7220, agent
        assert np.sqrt(np.mean(own ** 2)) <= 0.10 and own.max() <= 0.25, agent
        assert np.sqrt(np.mean(lead ** 2)) <= 0.10 and lead.max() <= 0.25, agent
        steady = steady_state_mask(inf["time_s"], log.change_times_s)
        assert inf["tracking_error_m"][steady].max() <= 0.24, agent
        assert inf["gap_error_m"][steady].max() <= 0.16, agent
        assert not inf["collided"].any(), agent
    hidden = ~log.infos["follower_2"]["leader_visible"]
    assert hidden.mean() > 0.3  # the scenario tests what the paper is about
    lead2 = log.infos["follower_2"]["leader_pose_error_m"]
    assert lead2[hidden].max() <= 0.25


def test_schedule_is_applied_gaps_settle_at_each_phase(demo):
    _, summary = demo
    log = summary["_log"]
    for agent, start, d1, d2, inf, settled in settled_phases(log):
        # set-points of neighbouring phases differ by >= 0.5 m; accuracy is checked elsewhere
        assert abs(np.median(inf["gap_m"][settled]) - d2) < 0.15, (agent, start)
        assert abs(np.median(inf["lateral_offset_m"][settled]) - d1) < 0.15, (agent, start)


def test_demo_cli_rejects_bad_options_in_one_line(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["demo", "--localization", "gps"])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--localization" in err[0]
    with pytest.raises(SystemExit):
        main(["demo", "--seed", "-3"])
    assert "--seed" in capsys.readouterr().err


def test_demo_help_documents_every_option(capsys):
    with pytest.raises(SystemExit):
        main(["demo", "--help"])
    text = capsys.readouterr().out
    for option in ("--localization", "--seed", "--out", "--quiet", "--no-figures"):
        assert option in text


def test_slam_kernel_precompile_in_a_child_process():
    import subprocess
    import sys

    from platoon_env.config import EnvConfig
    from platoon_env.core import precompile as _precompile

    assert _precompile.start_slam_compile(EnvConfig(localization="ground_truth")) is None
    slam = EnvConfig(localization="slam")
    _precompile.compile_slam_kernel(slam)  # the child's work, in this process: compiles (or loads) the kernel
    assert _precompile.slam_kernel_cached()
    assert _precompile.start_slam_compile(slam) is None  # cached now: nothing to start
    # the child reads a pickled config from stdin and exits 0 once the kernel is built
    job = _precompile.SlamCompile(subprocess.Popen(
        [sys.executable, "-c", "import platoon_env.core.precompile as p; p._child()"], stdin=subprocess.PIPE))
    import pickle

    job._proc.stdin.write(pickle.dumps(slam))
    job._proc.stdin.close()
    assert job.wait(timeout_s=300)
