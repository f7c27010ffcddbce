"""The paper's experiment over several seeds: localisation and control accuracy per mode (a script,
not a test).

Runs the paper scenario (``platoon_env.parallel_env(scenario="paper")``: lab loop, leader at
0.15 m/s for 722 s, two followers in the Table-1 formation, the paper's controller
``baselines.PaperController``) with each ``--modes`` localisation for each seed and prints, for
every follower,

* own-pose error (info ``pose_error_m``) RMS and max, and leader-pose error (info
  ``leader_pose_error_m``: the latest leader-track pose against the leader's true pose at that
  scan) RMS and max, also restricted to the steps where the leader is hidden from the follower;
* the fraction of steps the follower's laser does not see the leader (``leader_visible`` false);
* steady-state (20 s after the start and after each set-point change left out) max path-tracking
  and gap error, collisions, the simulated time the follower stayed in the episode, wall time;
* for odometry, the own-pose and leader-pose errors at 1/4, 1/2, 3/4 and the end of its run, which
  keep growing: dead reckoning drifts without bound (the followers usually crash into a wall).

Targets: SLAM (issue 3) own- and leader-pose RMS <= 0.10 m and max <= 0.25 m; the paper's
figures (issue 4) steady-state tracking <= 0.24 m and gap <= 0.16 m with SLAM, <= 0.10 m with
ground truth, no collision. The exit status is 0 when every SLAM and ground-truth follower meets
them.

    python benchmarks/bench_paper.py [--preset paper|improved] [--seeds 0 1 2 3 4 5]
                                     [--modes slam odometry ground_truth] [--jobs 2]
"""

from __future__ import annotations

import argparse
import os
import sys
from concurrent.futures import ProcessPoolExecutor

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402

POSE_RMS_LIMIT_M = 0.10
POSE_MAX_LIMIT_M = 0.25
PAPER_TRACKING_M = 0.24  # the paper's reported steady-state max errors (with SLAM)
PAPER_GAP_M = 0.16
GT_LIMIT_M = 0.10
FRACTIONS = (0.25, 0.5, 0.75, 1.0)


def _rms(v: np.ndarray) -> float:
    return float(np.sqrt(np.mean(v * v))) if v.size else float("nan")


def _max(v: np.ndarray) -> float:
    return float(v.max()) if v.size else float("nan")


def run_one(mode: str, preset_name: str, seed: int) -> dict:
    """One episode; returns per-follower figures."""
    import platoon_env
    from baselines import PaperController
    from platoon_env.analysis.episodes import follower_summary, run_episode
    from platoon_env.slam import preset

    kwargs = {"scenario": "paper", "localization": mode}
    if mode == "slam":
        kwargs["slam"] = preset(preset_name)
    env = platoon_env.parallel_env(**kwargs)
    log = run_episode(env, PaperController.for_env(env), seed=seed)
    out = {"mode": mode, "seed": seed, "wall_s": log.wall_time_s, "followers": {}}
    for agent in log.agents:
        inf = log.infos[agent]
        s = follower_summary(log, agent)
        own = np.asarray(inf["pose_error_m"], dtype=float)
        lead = np.asarray(inf["leader_pose_error_m"], dtype=float)
        hidden = ~np.asarray(inf["leader_visible"], dtype=bool)
        n = own.size
        idx = {f: max(0, int(round(f * n)) - 1) for f in FRACTIONS}
        out["followers"][agent] = {
            "own_rms": _rms(own), "own_max": _max(own),
            "lead_rms": _rms(lead[np.isfinite(lead)]), "lead_max": _max(lead[np.isfinite(lead)]),
            "lead_max_hidden": _max(lead[hidden & np.isfinite(lead)]),
            "hidden": s["leader_hidden_fraction"],
            "track_ss_max": s["tracking_error_m"]["steady_state"]["max"],
            "gap_ss_max": s["gap_error_m"]["steady_state"]["max"],
            "collided": s["collided"],
            "sim_s": float(inf["time_s"][-1]) if n else 0.0,
            "at": {f: (float(own[i]), float(lead[i])) for f, i in idx.items()} if n else {},
        }
    return out


def _job(args):
    return run_one(*args)


def _meets(mode: str, f: dict) -> bool:
    if f["collided"]:
        return False
    if mode == "ground_truth":
        return f["track_ss_max"] <= GT_LIMIT_M and f["gap_ss_max"] <= GT_LIMIT_M
    if mode == "slam":
        return (f["own_rms"] <= POSE_RMS_LIMIT_M and f["own_max"] <= POSE_MAX_LIMIT_M
                and f["lead_rms"] <= POSE_RMS_LIMIT_M and f["lead_max"] <= POSE_MAX_LIMIT_M
                and f["track_ss_max"] <= PAPER_TRACKING_M and f["gap_ss_max"] <= PAPER_GAP_M)
    return False


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="paper", help="SLAM preset: paper | improved (default: paper)")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4, 5])
    ap.add_argument("--modes", nargs="+", default=["slam", "odometry", "ground_truth"],
                    choices=["slam", "odometry", "ground_truth"])
    ap.add_argument("--jobs", type=int, default=1, help="parallel episodes (default 1)")
    args = ap.parse_args(argv)

    jobs = [(m, args.preset, s) for m in args.modes for s in args.seeds]
    if args.jobs > 1:
        with ProcessPoolExecutor(args.jobs) as pool:
            results = list(pool.map(_job, jobs))
    else:
        results = [_job(j) for j in jobs]

    ok_all = True
    for mode in args.modes:
        label = {"slam": f"slam ({args.preset} preset)", "odometry": "odometry (dead reckoning)",
                 "ground_truth": "ground truth"}[mode]
        print(f"\n== {label}, paper scenario (errors in m) ==")
        head = (f"{'seed':>4} {'follower':<11} {'own RMS':>8} {'own max':>8} {'lead RMS':>9} {'lead max':>9} "
                f"{'hidden':>7} {'lead max hidden':>16} {'track ss max':>13} {'gap ss max':>11} {'sim s':>6} "
                f"{'wall s':>7}")
        if mode == "odometry":
            head += "   own / leader error at 1/4, 1/2, 3/4, end"
        print(head)
        n_ok = n = 0
        for r in (r for r in results if r["mode"] == mode):
            for agent, f in r["followers"].items():
                line = (f"{r['seed']:>4} {agent:<11} {f['own_rms']:8.3f} {f['own_max']:8.3f} {f['lead_rms']:9.3f} "
                        f"{f['lead_max']:9.3f} {100 * f['hidden']:6.1f}% {f['lead_max_hidden']:16.3f} "
                        f"{f['track_ss_max']:13.3f} {f['gap_ss_max']:11.3f} {f['sim_s']:6.0f} {r['wall_s']:7.1f}")
                if mode == "odometry":
                    line += "   " + "  ".join(f"{a:.2f}/{b:.2f}" for a, b in f["at"].values())
                if f["collided"]:
                    line += "  collided"
                ok = _meets(mode, f)
                n_ok += ok
                n += 1
                print(line)
        if mode == "slam":
            print(f"followers with pose RMS <= {POSE_RMS_LIMIT_M} m, max <= {POSE_MAX_LIMIT_M} m (own and leader), "
                  f"steady-state tracking <= {PAPER_TRACKING_M} m, gap <= {PAPER_GAP_M} m, no collision: {n_ok}/{n}")
        elif mode == "ground_truth":
            print(f"followers with steady-state tracking and gap <= {GT_LIMIT_M} m, no collision: {n_ok}/{n}")
        if mode != "odometry":
            ok_all = ok_all and n_ok == n
    return 0 if ok_all else 1


if __name__ == "__main__":
    sys.exit(main())
