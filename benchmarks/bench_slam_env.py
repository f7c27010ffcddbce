"""Localisation accuracy in the paper scenario: laser SLAM against odometry alone (a script, not a test).

Runs the paper's experiment (``platoon_env.parallel_env(scenario="paper")``: lab loop, leader at
0.15 m/s for 722 s, two followers in the Table-1 formation, the paper's controller
``baselines.PaperController``) with ``localization="slam"`` (the chosen SLAM preset) and with
``localization="odometry"`` for a few seeds, and prints for every follower

* the own-pose error (info ``pose_error_m``, every control step) RMS and max;
* the leader-pose error (info ``leader_pose_error_m``: the latest leader-track pose against the
  leader's true pose at that scan) RMS and max;
* the fraction of steps the follower's scan does not see the leader (``leader_visible`` false);
* for odometry, also the own-pose and leader-pose errors at 1/4, 1/2, 3/4 and the end of the run,
  which keep growing: dead reckoning drifts without bound;
* the simulated time the follower was in the episode (a follower that collides leaves it) and the
  wall time of the episode.

The SLAM target (issue acceptance criterion 1): own-pose and leader-pose RMS <= 0.10 m and max
<= 0.25 m for every follower and seed. The summary line counts the followers that meet it.

    python benchmarks/bench_slam_env.py [--preset paper|improved] [--seeds 0 1 2 3 4 5]
                                        [--modes slam odometry] [--jobs 1] [--duration-s 722]

``--jobs 2`` runs two episodes in parallel processes (each is single-threaded).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402

RMS_LIMIT_M = 0.10
MAX_LIMIT_M = 0.25
FRACTIONS = (0.25, 0.5, 0.75, 1.0)


def _rms(v: np.ndarray) -> float:
    return float(np.sqrt(np.mean(v * v))) if v.size else float("nan")


def run_one(mode: str, preset_name: str, seed: int, duration_s: float | None) -> dict:
    """One episode; returns per-follower error figures."""
    import platoon_env
    from baselines import PaperController
    from platoon_env.experiment import run_episode
    from platoon_env.slam import preset

    kwargs = {"scenario": "paper", "localization": mode}
    if mode == "slam":
        kwargs["slam"] = preset(preset_name)
    if duration_s is not None:
        kwargs["max_cycles"] = max(1, int(round(duration_s / 0.1)))
    env = platoon_env.parallel_env(**kwargs)
    policy = PaperController.for_env(env)
    t0 = time.perf_counter()
    log = run_episode(env, policy, seed=seed)
    wall = time.perf_counter() - t0
    out = {"mode": mode, "seed": seed, "wall_s": wall, "steps": int(env.steps), "followers": {}}
    for agent in log.agents:
        inf = log.infos[agent]
        own = np.asarray(inf["pose_error_m"], dtype=float)
        lead = np.asarray(inf["leader_pose_error_m"], dtype=float)
        lead_f = lead[np.isfinite(lead)]
        n = own.size
        at = {f: (float(own[max(0, int(round(f * n)) - 1)]) if n else float("nan"),
                  float(lead[max(0, int(round(f * n)) - 1)]) if n else float("nan")) for f in FRACTIONS}
        out["followers"][agent] = {
            "own_rms": _rms(own), "own_max": float(own.max()) if n else float("nan"),
            "lead_rms": _rms(lead_f), "lead_max": float(lead_f.max()) if lead_f.size else float("nan"),
            "hidden": float(1.0 - np.asarray(inf["leader_visible"], dtype=bool).mean()) if n else float("nan"),
            "collided": bool(np.asarray(inf["collided"]).any()),
            "sim_s": float(inf["time_s"][-1]) if n else 0.0,
            "at": at,
        }
    return out


def _job(args):
    return run_one(*args)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="paper", help="SLAM preset: paper | improved (default: paper)")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4, 5])
    ap.add_argument("--modes", nargs="+", default=["slam", "odometry"], choices=["slam", "odometry"])
    ap.add_argument("--jobs", type=int, default=1, help="parallel episodes (default 1)")
    ap.add_argument("--duration-s", type=float, default=None, help="cut the episode short [s]")
    args = ap.parse_args(argv)

    jobs = [(m, args.preset, s, args.duration_s) for m in args.modes for s in args.seeds]
    if args.jobs > 1:
        with ProcessPoolExecutor(args.jobs) as pool:
            results = list(pool.map(_job, jobs))
    else:
        results = [_job(j) for j in jobs]

    ok_all = True
    for mode in args.modes:
        rows = [r for r in results if r["mode"] == mode]
        label = f"slam ({args.preset} preset)" if mode == "slam" else "odometry (dead reckoning)"
        print(f"\n== {label}, paper scenario ==")
        head = (f"{'seed':>4} {'follower':<11} {'own RMS':>8} {'own max':>8} {'lead RMS':>9} {'lead max':>9} "
                f"{'hidden':>7} {'sim s':>6} {'wall s':>7}")
        if mode == "odometry":
            head += "   own / leader error at 1/4, 1/2, 3/4, end [m]"
        print(head)
        n_ok = n = 0
        for r in rows:
            for agent, f in r["followers"].items():
                line = (f"{r['seed']:>4} {agent:<11} {f['own_rms']:8.3f} {f['own_max']:8.3f} {f['lead_rms']:9.3f} "
                        f"{f['lead_max']:9.3f} {100 * f['hidden']:6.1f}% {f['sim_s']:6.0f} {r['wall_s']:7.1f}")
                if mode == "odometry":
                    line += "   " + "  ".join(f"{a:.2f}/{b:.2f}" for a, b in f["at"].values())
                if f["collided"]:
                    line += "  collided (episode over for it)"
                ok = (f["own_rms"] <= RMS_LIMIT_M and f["own_max"] <= MAX_LIMIT_M and f["lead_rms"] <= RMS_LIMIT_M
                      and f["lead_max"] <= MAX_LIMIT_M and not f["collided"])
                n_ok += ok
                n += 1
                print(line)
        print(f"followers within RMS <= {RMS_LIMIT_M} m and max <= {MAX_LIMIT_M} m (own and leader pose): "
              f"{n_ok}/{n}")
        if mode == "slam":
            ok_all = ok_all and n_ok == n
    return 0 if ok_all else 1


if __name__ == "__main__":
    sys.exit(main())
