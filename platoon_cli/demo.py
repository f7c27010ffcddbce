"""``platoon demo``: the paper's three-robot experiment with the paper's controller.

Runs the ``"paper"`` scenario (lab loop, leader at 0.15 m/s for 722 s, two followers with the
formation of Table 1) with the spline + PI controller (:class:`baselines.PaperController`), shows
a progress bar, prints a table per follower next to the paper's reported maxima (0.24 m path
tracking, 0.16 m gap) and writes to the output folder:

  summary.json   every figure of the table, the config, the seed, sim and wall time
  tracks.png     a follower's final environmental map with the true tracks of the three robots
                 (leader red, follower_1 green, follower_2 blue, as in the paper's Fig. 8) and
                 the estimated tracks dashed
  errors.png     tracking and gap errors of both followers against time, phases shaded
  demo.gif       an animation of the run from the env's rgb_array frames

Output folder: --out is checked before the simulation starts (it must be a folder or not exist;
an existing non-empty folder is refused unless --overwrite is given, and --overwrite only replaces
an earlier demo output). Everything is written into a hidden staging folder next to --out and
swapped in when complete, so --out never holds a mix of two runs or a partial file.

Ctrl-C: stops at once with "platoon demo: interrupted: nothing written to DIR" and exit status
130; DIR keeps what it held before. Bad options: one line "platoon demo: error: ..." and exit
status 2, before any work.

Set-point changes: when a phase of Table 1 begins, d1 and d2 move to the new values at 0.1 m/s
(a rate-limited ramp, see platoon_env.task.formation). Steady state leaves out 20 s after the start
and after each change.
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import sys
from dataclasses import asdict
from pathlib import Path
from typing import Any

__all__ = ["run_demo", "register_cli", "PAPER_MAX_TRACKING_M", "PAPER_MAX_GAP_M"]

PAPER_MAX_TRACKING_M = 0.24  # [m] maximum path-tracking error reported in §5
PAPER_MAX_GAP_M = 0.16  # [m] maximum gap error reported in §5


def _config_dict(config) -> dict[str, Any]:
    def clean(v):
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items() if not k.startswith("_")}
        if isinstance(v, float) and not math.isfinite(v):
            return str(v)
        return v
    return clean(asdict(config))


GIF_FRAMES = 120  # frames in demo.gif (the run is sub-sampled to this many)
GIF_FPS = 12


#: files of a demo output (an existing --out holding one of them may be replaced with --overwrite)
OUTPUT_FILES = ("summary.json", "tracks.png", "errors.png", "demo.gif")


def run_demo(localization: str = "slam", seed: int = 0, out_dir: str | Path = "runs/demo",
             progress: bool = True, scenario: str = "paper", figures: bool = True,
             overwrite: bool = False) -> dict[str, Any]:
    """Run the experiment; returns (and writes to ``out_dir/summary.json``) the summary. With
    ``figures`` it also writes ``tracks.png``, ``errors.png`` and ``demo.gif``.

    ``out_dir`` is checked first (:class:`platoon_cli.support.OutputDir`: ValueError if it is a
    file, not writable, or not empty without ``overwrite``); the files are written into a staging
    folder swapped in when all are complete, so an exception or Ctrl-C leaves ``out_dir`` as it was.
    """
    from platoon_cli.support import OutputDir

    guard = OutputDir(out_dir, overwrite=overwrite, signature=OUTPUT_FILES, command="platoon demo")
    if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    with guard as folder:
        summary = _run_demo(localization, seed, Path(out_dir), folder, progress, scenario, figures)
    return summary


def _run_demo(localization: str, seed: int, out: Path, folder: Path, progress: bool, scenario: str,
              figures: bool) -> dict[str, Any]:
    from baselines import PaperController
    from platoon_env.analysis.episodes import follower_summary, platoon_summary, run_episode

    env = _compiled_env(scenario, localization, "rgb_array" if figures else None, seed, progress)
    policy = PaperController.for_env(env)
    frame_every = max(int(round(env.scenario.duration_s / env.config.control_period_s / GIF_FRAMES)), 1)
    log = run_episode(env, policy, seed=seed, progress=progress, frame_every=frame_every if figures else None)
    followers = {a: follower_summary(log, a) for a in log.agents}
    summary = {
        "scenario": scenario,
        "localization": localization,
        "seed": seed,
        "sim_time_s": log.sim_time_s,
        "wall_time_s": log.wall_time_s,
        "real_time_factor": log.sim_time_s / max(log.wall_time_s, 1e-9),
        "paper": {"max_tracking_error_m": PAPER_MAX_TRACKING_M, "max_gap_error_m": PAPER_MAX_GAP_M},
        "followers": followers,
        "platoon": platoon_summary(log),
        "config": _config_dict(env.config),
        "machine": {"python": platform.python_version(), "platform": platform.platform()},
    }
    if figures:
        if progress:
            print(f"writing {', '.join(OUTPUT_FILES[1:])} ...", file=sys.stderr, flush=True)
        files, summary["figures_wall_time_s"] = _figures(env, log, folder)
        summary["files"] = {k: str(out / Path(v).name) for k, v in files.items()}  # where they end up
    summary["total_wall_time_s"] = log.wall_time_s + summary.get("figures_wall_time_s", 0.0)
    (folder / "summary.json").write_text(json.dumps(summary, indent=2))
    summary["_log"] = log
    return summary


def _compiled_env(scenario: str, localization: str, render_mode: str | None, seed: int, progress: bool):
    """The demo's env, with every kernel its episode calls compiled (:func:`_compile_kernels`); with
    ``progress`` the compiling of a first run is reported on stderr
    (:class:`~platoon_env.util.kernels.CompileMonitor`: nothing is printed when all is cached)."""
    from platoon_env.util.kernels import CompileMonitor

    # started before the simulator is imported: importing it compiles the smoothing fit on a first run
    monitor = CompileMonitor() if progress else None
    if monitor is not None:
        monitor.start()
    try:
        import platoon_env

        env = platoon_env.parallel_env(scenario=scenario, localization=localization, render_mode=render_mode)
        _compile_kernels(env.config, seed, monitor)
    finally:
        if monitor is not None:
            monitor.stop()
    return env


def _compile_kernels(config, seed: int, monitor=None) -> None:
    """Compile what an episode of ``config`` calls by stepping copies of its env over two scans. On
    a fresh install with SLAM, the SLAM kernel compiles in a second process meanwhile
    (:mod:`platoon_env.core.precompile`) while this one steps a ground-truth copy: the first run waits
    for the larger of the two instead of their sum. ``monitor`` (a
    :class:`~platoon_env.util.kernels.CompileMonitor`) is told about the child, to report it. Takes
    a fraction of a second once everything is cached."""
    from dataclasses import replace

    from platoon_env.core.precompile import start_slam_compile

    job = start_slam_compile(config)
    if job is not None:
        if monitor is not None:
            monitor.slam = job
        _step_copy(replace(config, localization="ground_truth"), seed)
        job.wait()
    _step_copy(config, seed)


def _step_copy(config, seed: int) -> None:
    """Two scan periods (at most the episode) of an env of ``config`` with the paper's controller:
    compiles what they call."""
    from baselines import PaperController
    from platoon_env.envs import PlatoonParallelEnv

    env = PlatoonParallelEnv(config=config)
    policy = PaperController.for_env(env)
    obs, _ = env.reset(seed=seed)
    for _ in range(2 * config.steps_per_scan + 1):
        if not env.agents:
            break
        obs, *_ = env.step(policy.act(obs))
    env.close()


def _figures(env, log, out: Path) -> tuple[dict[str, str], float]:
    import time

    from platoon_env.viz import plots

    t0 = time.perf_counter()
    agent = env.possible_agents[0]
    em = getattr(env.localizers[agent], "environment_map", None)
    grid = em() if callable(em) else None
    title = f"{env.config.scenario} scenario, localization={env.config.localization}"
    if grid is not None:
        prob, extent, yaw = grid
        tracks = plots.plot_tracks(log, out / "tracks.png", prob, extent,
                                   f"{title}: environmental map of {agent}", grid_is_probability=True,
                                   grid_yaw_rad=yaw)
    else:
        m = env.world.map
        tracks = plots.plot_tracks(log, out / "tracks.png", m.blocked, m.extent_m, f"{title}: true map",
                                   grid_is_probability=False)
    errors = plots.plot_errors(log, out / "errors.png", env.scenario.schedule.change_times_s,
                               (PAPER_MAX_TRACKING_M, PAPER_MAX_GAP_M), title)
    gif = plots.write_animation(log.frames, out / "demo.gif", fps=GIF_FPS)
    files = {"tracks": str(tracks), "errors": str(errors), "animation": str(gif)}
    return files, time.perf_counter() - t0


def format_table(summary: dict[str, Any]) -> str:
    """The per-follower table printed at the end of the demo."""
    rows = [("", *summary["followers"].keys(), "paper (max)")]
    f = summary["followers"]

    def row(label, get, paper=""):
        rows.append((label, *(get(v) for v in f.values()), paper))

    mm = "{:.3f}".format
    row("tracking max / RMS [m]", lambda v: f"{mm(v['tracking_error_m']['overall']['max'])} / "
        f"{mm(v['tracking_error_m']['overall']['rms'])}", f"{PAPER_MAX_TRACKING_M:.2f}")
    row("  steady state [m]", lambda v: f"{mm(v['tracking_error_m']['steady_state']['max'])} / "
        f"{mm(v['tracking_error_m']['steady_state']['rms'])}", f"{PAPER_MAX_TRACKING_M:.2f}")
    row("  own target path, steady [m]", lambda v: f"{mm(v['path_tracking_error_m']['steady_state']['max'])} / "
        f"{mm(v['path_tracking_error_m']['steady_state']['rms'])}", f"{PAPER_MAX_TRACKING_M:.2f}")
    row("gap max / RMS [m]", lambda v: f"{mm(v['gap_error_m']['overall']['max'])} / "
        f"{mm(v['gap_error_m']['overall']['rms'])}", f"{PAPER_MAX_GAP_M:.2f}")
    row("  steady state [m]", lambda v: f"{mm(v['gap_error_m']['steady_state']['max'])} / "
        f"{mm(v['gap_error_m']['steady_state']['rms'])}", f"{PAPER_MAX_GAP_M:.2f}")
    row("own pose max / RMS [m]", lambda v: f"{mm(v['pose_error_m']['max'])} / {mm(v['pose_error_m']['rms'])}")
    row("leader pose max / RMS [m]", lambda v: f"{mm(v['leader_pose_error_m']['max'])} / "
        f"{mm(v['leader_pose_error_m']['rms'])}")
    row("leader hidden [% of time]", lambda v: f"{100 * v['leader_hidden_fraction']:.1f}")
    row("min time to collision [s]", lambda v: f"{v['min_time_to_collision_s']:.1f}")
    row("collisions", lambda v: "yes" if v["collided"] else "none")
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths)) for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def _cmd(args: argparse.Namespace) -> int:
    summary = run_demo(args.localization, args.seed, args.out, progress=not args.quiet, figures=not args.no_figures,
                       overwrite=args.overwrite)
    print(f"\n{summary['scenario']} scenario, localization={summary['localization']}, seed={summary['seed']}: "
          f"{summary['sim_time_s']:.0f} s simulated in {summary['wall_time_s']:.1f} s "
          f"({summary['real_time_factor']:.0f}x real time)")
    print("steady state: 20 s after the start and after each set-point change left out\n")
    print(format_table(summary))
    ss = summary["platoon"]["string_stability"]
    print(f"string stability (follower k+1 / k, steady state): gap RMS {_ratios(ss['gap_rms_ratio'])}, "
          f"gap max {_ratios(ss['gap_max_ratio'])}, tracking RMS {_ratios(ss['tracking_rms_ratio'])}")
    written = ["summary.json"] + ([] if args.no_figures else ["tracks.png", "errors.png", "demo.gif"])
    print(f"\nwrote {', '.join(str(Path(args.out) / f) for f in written)}")
    return 0


def _ratios(values) -> str:
    return ", ".join(f"{v:.2f}" for v in values) or "-"


def _seed(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--seed must be a non-negative integer, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"--seed must be a non-negative integer, got {text!r}")
    return value


def register_cli(sub) -> None:
    from platoon_cli.support import EXIT_STATUS_HELP
    from platoon_env.config import LOCALIZATION_MODES

    p = sub.add_parser("demo", help="run the paper's three-robot experiment with the paper's controller",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter,
                       epilog=EXIT_STATUS_HELP)
    p.add_argument("--localization", choices=LOCALIZATION_MODES, default="slam",
                   help="how followers localise themselves and the leader (default: %(default)s)")
    p.add_argument("--seed", type=_seed, default=0, help="episode seed (default: %(default)s)")
    p.add_argument("--out", default="runs/demo", help="output folder (default: %(default)s); checked before the "
                   "run, written only when complete")
    p.add_argument("--overwrite", action="store_true",
                   help="replace an existing non-empty --out that holds an earlier demo output")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--no-figures", action="store_true", help="write summary.json only (no PNGs, no GIF)")
    p.set_defaults(func=_cmd)
