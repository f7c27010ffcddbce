"""Reliability under random combined faults: the paper's controller with its governor, every fault on.

Every episode draws one fault set with *all* faults on at random strengths up to their bounds
(message loss, Gilbert-Elliott bursts, latency, an outage, relays; beam dropout, a dead sector
anywhere, spurious returns, glass; actuation noise, wheel slips; pedestrians; a kidnapping), plus
two cells of total blindness (beam dropout 1.0, a 2 pi dead sector) with everything else off.
Cells: 2 and 8 followers x ground truth and SLAM, ``--seeds`` episodes each, the ``--scenario``
(default ``random``, 120 s; each seed its own map). Reported per cell: robot-robot and robot-wall
collisions, exceptions, how often and how long followers stood still while the leader drove
(stopping is the governor's answer to blindness: it is not a failure), the time spent blind, and
the own-pose error with SLAM: its max, how long followers knew they were lost (and stopped), and
in how many episodes the error exceeded ``SafetySpec.max_pose_sigma_m`` while the follower's
reported uncertainty was below it and it did not know ("error unnoticed").

Exit status 1 if any collision or exception happened.

    python benchmarks/bench_reliability.py [--seeds 20] [--jobs 2] [--scenario random] [--out runs/reliability]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
import traceback
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from platoon_env.config import CommsSpec, EnvConfig, Kidnapping, LaserFaults, MotionNoise, PeopleSpec

STOPPED_MPS = 0.01  # [m/s] a follower slower than this while the leader drives is waiting
KINDS = ("combined", "dropout 1.0", "dead sector 2 pi")


def fault_set(kind: str, rng: np.random.Generator, duration_s: float) -> dict:
    """The fault fields of one episode: ``combined`` draws every fault at a random strength."""
    if kind == "dropout 1.0":
        return {"laser_faults": LaserFaults(dropout_probability=1.0)}
    if kind == "dead sector 2 pi":
        return {"laser_faults": LaserFaults(dead_sector_width_rad=2 * math.pi)}
    u = rng.uniform
    start = float(u(0.0, 0.5 * duration_s))
    comms = CommsSpec(loss_probability=float(u(0, 1)), latency_scans=int(rng.integers(0, 51)),
                      p_good_to_bad=float(u(0, 0.3)), p_bad_to_good=float(u(0.05, 1)),
                      burst_loss_probability=float(u(0, 1)), outages=((start, float(u(0, 60))),),
                      relay=bool(rng.random() < 0.5))
    laser = LaserFaults(dropout_probability=float(u(0, 1)), dead_sector_width_rad=float(u(0, 2 * math.pi)),
                        dead_sector_center_rad=float(u(-math.pi, math.pi)), spurious_probability=float(u(0, 0.2)),
                        glass_fraction=float(u(0, 0.3)), glass_seed=int(rng.integers(0, 1000)))
    motion = MotionNoise(wheel_speed_noise=float(u(0, 0.1)), slip_rate_per_s=float(u(0, 0.2)),
                         slip_loss=float(u(0, 1)))
    kid = (Kidnapping(time_s=float(u(0, duration_s)), robot=1, dx_m=float(u(-0.5, 0.5)), dy_m=float(u(-0.5, 0.5)),
                      dtheta_rad=float(u(-0.5, 0.5))),) if rng.random() < 0.3 else ()
    return {"comms": comms, "laser_faults": laser, "motion": motion,
            "people": PeopleSpec(count=int(rng.integers(0, 9))), "kidnappings": kid}


def run_episode(job: tuple) -> dict:
    """One episode of a cell: ``job = (scenario, n_followers, localization, kind, seed, max_cycles)``."""
    import platoon_env
    from baselines import PaperController

    scenario, n, loc, kind, seed, max_cycles = job
    rng = np.random.default_rng([seed, n, KINDS.index(kind)])
    res = {"job": list(job), "exception": None, "robot_collisions": 0, "wall_collisions": 0, "stopped_s": 0.0,
           "longest_stop_s": 0.0, "stops": 0, "blind_s": 0.0, "pose_error_max_m": 0.0, "lost_s": 0.0,
           "lost_error_covered": True, "steps": 0}
    try:
        faults = fault_set(kind, rng, 120.0)
        env = platoon_env.parallel_env(config=EnvConfig(scenario=scenario, n_followers=n, localization=loc,
                                                        max_cycles=max_cycles, **faults))
        obs, _ = env.reset(seed=seed)
        policy = PaperController.for_env(env)
        dt = env.config.control_period_s
        stopped = np.zeros(n)
        hit = np.zeros(1 + n, dtype=bool)
        while env.agents:
            obs, _, _, _, infos = env.step(policy.act(obs))
            res["steps"] += 1
            world = env.world
            leader_moving = world.velocities[0, 0] > STOPPED_MPS
            for k, a in enumerate(env.possible_agents):
                info = infos.get(a)
                if info is None:
                    continue
                if not env.core.record.sees_ahead[0, k]:
                    res["blind_s"] += dt
                if leader_moving and world.velocities[k + 1, 0] < STOPPED_MPS:
                    stopped[k] += dt
                elif stopped[k] > 0:
                    res["stops"] += 1
                    res["stopped_s"] += stopped[k]
                    res["longest_stop_s"] = max(res["longest_stop_s"], stopped[k])
                    stopped[k] = 0.0
                if loc == "slam":
                    err, sigma = info["pose_error_m"], info["pose_uncertainty_m"]
                    res["pose_error_max_m"] = max(res["pose_error_max_m"], err)
                    if env.core.record.pose_lost[0, k]:
                        res["lost_s"] += dt
                    elif err > env.config.safety.max_pose_sigma_m and sigma < err:
                        res["lost_error_covered"] = False
            new = world.collided & ~hit
            for r in np.flatnonzero(new):
                near = np.hypot(*(world.poses[:, :2] - world.poses[r, :2]).T)
                near[r] = np.inf
                robot = bool((near < world.radii_m + world.radii_m[r] + 0.02).any())
                res["robot_collisions" if robot else "wall_collisions"] += 1
            hit |= world.collided
        for k in range(n):
            if stopped[k] > 0:
                res["stops"] += 1
                res["stopped_s"] += stopped[k]
                res["longest_stop_s"] = max(res["longest_stop_s"], stopped[k])
    except Exception as exc:  # an exception is a finding, reported per cell
        res["exception"] = f"{type(exc).__name__}: {exc} @ {traceback.extract_tb(exc.__traceback__)[-1].lineno}"
    return res


def summarize(rows: list[dict]) -> dict:
    eps = len(rows)
    follower_s = sum(r["steps"] for r in rows) * 0.1
    return {"episodes": eps, "robot_collisions": sum(r["robot_collisions"] for r in rows),
            "wall_collisions": sum(r["wall_collisions"] for r in rows),
            "exceptions": sum(r["exception"] is not None for r in rows),
            "stops": sum(r["stops"] for r in rows), "stopped_s": round(sum(r["stopped_s"] for r in rows), 1),
            "longest_stop_s": round(max((r["longest_stop_s"] for r in rows), default=0.0), 1),
            "blind_s": round(sum(r["blind_s"] for r in rows), 1), "episode_s": round(follower_s, 1),
            "pose_error_max_m": round(max((r["pose_error_max_m"] for r in rows), default=0.0), 3),
            "lost_s": round(sum(r["lost_s"] for r in rows), 1),
            "lost_error_covered": all(r["lost_error_covered"] for r in rows),
            "uncovered_episodes": sum(not r["lost_error_covered"] for r in rows)}


def table(cells: dict) -> str:
    head = ("cell", "episodes", "robot-robot", "robot-wall", "exceptions", "stops", "stopped [s]", "longest stop [s]",
            "blind [s]", "pose err max [m]", "lost [s]", "error unnoticed")
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name, c in cells.items():
        lines.append(f"| {name} | {c['episodes']} | {c['robot_collisions']} | {c['wall_collisions']} | "
                     f"{c['exceptions']} | {c['stops']} | {c['stopped_s']} | {c['longest_stop_s']} | {c['blind_s']} | "
                     f"{c['pose_error_max_m'] if 'slam' in name else '-'} | {c['lost_s'] if 'slam' in name else '-'} | "
                     f"{c['uncovered_episodes'] if 'slam' in name else '-'} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=20, help="episodes per combined cell (default 20)")
    p.add_argument("--blind-seeds", type=int, default=3, help="episodes per total-blindness cell (default 3)")
    p.add_argument("--scenario", default="random")
    p.add_argument("--max-cycles", type=int, default=1200)
    p.add_argument("--jobs", type=int, default=1)
    p.add_argument("--out", default=None, help="folder for reliability.json and reliability.md")
    args = p.parse_args(argv)
    jobs = []
    for n in (2, 8):
        for loc in ("ground_truth", "slam"):
            for kind in KINDS:
                count = args.seeds if kind == "combined" else args.blind_seeds
                jobs += [(args.scenario, n, loc, kind, seed, args.max_cycles) for seed in range(count)]
    t0 = time.perf_counter()
    with ProcessPoolExecutor(args.jobs) as pool:
        results = list(pool.map(run_episode, jobs))
    cells: dict[str, list[dict]] = {}
    for r in results:
        _, n, loc, kind, _, _ = r["job"]
        cells.setdefault(f"{n} followers, {loc}, {kind}", []).append(r)
    summary = {name: summarize(rows) for name, rows in cells.items()}
    text = table(summary)
    print(text)
    print(f"\n{len(jobs)} episodes in {time.perf_counter() - t0:.0f} s")
    failures = [r for r in results if r["exception"] or r["robot_collisions"] or r["wall_collisions"]]
    for r in failures:
        print("FAIL", r["job"], r["exception"], r["robot_collisions"], r["wall_collisions"], file=sys.stderr)
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "reliability.json").write_text(json.dumps({"cells": summary, "episodes": results}, indent=1) + "\n")
        (out / "reliability.md").write_text(text + "\n")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
