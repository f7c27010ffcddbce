"""Long and mixed platoons with SLAM on the paper's route: collisions and own-pose accuracy.

Two platoons, the paper's controller, SLAM (paper preset), the paper scenario's 722 s, ``--seeds``
seeds each:

- ``mixed-4``: four followers of two robot types alternating (the paper's robot and a larger,
  slower one with a shorter-range 721-beam laser mounted further forward;
  ``examples/heterogeneous_platoon.py``);
- ``column-16``: sixteen of the paper's robots.

Reported per platoon: collisions, and per follower the own-pose RMS and max error [m]; the
target is no collision and every follower's own-pose RMS <= 0.10 m (exit status 1 if missed).

    python benchmarks/bench_platoons.py [--seeds 6] [--jobs 2] [--max-cycles N]
"""

from __future__ import annotations

import argparse
import sys
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

TARGET_RMS_M = 0.10


def platoon_config(name: str, max_cycles: int | None):
    from platoon_env.config import EnvConfig, LaserSpec, RobotSpec

    if name == "column-16":
        return EnvConfig(scenario="paper", localization="slam", n_followers=16, max_cycles=max_cycles)
    large = RobotSpec(radius_m=0.35, track_width_m=0.5, max_speed_mps=0.4, max_yaw_rate_radps=1.2,
                      max_wheel_speed_mps=0.5)
    short = LaserSpec(n_beams=721, max_range_m=20.0, mount_x_m=0.2)
    small, laser = RobotSpec(), LaserSpec()
    return EnvConfig(scenario="paper", localization="slam", n_followers=4, max_cycles=max_cycles,
                     robots=(small, small, large, small, large), lasers=(laser, laser, short, laser, short))


def run(job: tuple[str, int, int | None]) -> dict:
    import platoon_env
    from baselines import PaperController

    name, seed, max_cycles = job
    env = platoon_env.parallel_env(config=platoon_config(name, max_cycles))
    obs, _ = env.reset(seed=seed)
    policy = PaperController.for_env(env)
    rec = env.core.record
    sq = np.zeros(len(env.possible_agents))
    worst = np.zeros(len(env.possible_agents))
    steps = 0
    collided = np.zeros(len(env.possible_agents) + 1, dtype=bool)
    while env.agents:
        obs, *_ = env.step(policy.act(obs))
        err = rec.pose_error_m[0]
        sq += err**2
        np.maximum(worst, err, out=worst)
        collided |= env.world.collided
        steps += 1
    return {"platoon": name, "seed": seed, "collisions": int(collided.sum()),
            "rms_m": np.sqrt(sq / max(steps, 1)).tolist(), "max_m": worst.tolist(), "steps": steps}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=6)
    p.add_argument("--jobs", type=int, default=1)
    p.add_argument("--max-cycles", type=int, default=None, help="shorter episodes (default: the scenario's 722 s)")
    args = p.parse_args(argv)
    jobs = [(name, seed, args.max_cycles) for name in ("mixed-4", "column-16") for seed in range(args.seeds)]
    t0 = time.perf_counter()
    with ProcessPoolExecutor(args.jobs) as pool:
        rows = list(pool.map(run, jobs))
    ok = True
    print("| platoon | seed | collisions | own-pose RMS, worst follower [m] | own-pose max, worst follower [m] |")
    print("|---|---|---|---|---|")
    for r in rows:
        rms, mx = max(r["rms_m"]), max(r["max_m"])
        ok &= r["collisions"] == 0 and rms <= TARGET_RMS_M
        print(f"| {r['platoon']} | {r['seed']} | {r['collisions']} | {rms:.3f} | {mx:.3f} |")
    print(f"\n{len(jobs)} episodes in {time.perf_counter() - t0:.0f} s; target: no collision, every follower's "
          f"own-pose RMS <= {TARGET_RMS_M} m: {'PASS' if ok else 'FAIL'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
