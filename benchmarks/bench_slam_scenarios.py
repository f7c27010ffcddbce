"""SLAM in the env beyond the paper's lab: own- and leader-pose error per scenario and preset (a script,
not a test).

Runs ``platoon_env.parallel_env(scenario=S, localization="slam", slam=preset(P))`` with the paper's
controller (``baselines.PaperController``) for the ``"corridor"`` and ``"office"`` scenarios (seed
0) and ``--random-seeds`` seeds of ``"random"`` (procedural maps), and prints per scenario and
preset the worst follower's own-pose RMS and max (info ``pose_error_m``) and leader-pose RMS and max
(info ``leader_pose_error_m``), medians / worst over the random seeds. Issue 11's target for the
improved preset: own-pose RMS <= 0.05 m and max <= 0.15 m; the paper preset is shown beside it.
(The ``"full"`` preset's correlative front end runs one robot, ``platoon slam-log``; it is not an
env preset.)

    python benchmarks/bench_slam_scenarios.py [--presets paper improved] [--random-seeds 0 ... 9] [--jobs 2]
"""

from __future__ import annotations

import argparse
import os
from concurrent.futures import ProcessPoolExecutor

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402

RMS_LIMIT_M = 0.05
MAX_LIMIT_M = 0.15


def run_one(scenario: str, preset_name: str, seed: int) -> dict:
    import platoon_env
    from baselines import PaperController
    from platoon_env.analysis.episodes import run_episode
    from platoon_env.slam import preset

    env = platoon_env.parallel_env(scenario=scenario, localization="slam", slam=preset(preset_name))
    log = run_episode(env, PaperController.for_env(env), seed=seed)
    own_rms = own_max = lead_rms = lead_max = 0.0
    for agent in log.agents:
        own = np.asarray(log.infos[agent]["pose_error_m"], dtype=float)
        lead = np.asarray(log.infos[agent]["leader_pose_error_m"], dtype=float)
        lead = lead[np.isfinite(lead)]
        if own.size:
            own_rms = max(own_rms, float(np.sqrt(np.mean(own ** 2))))
            own_max = max(own_max, float(own.max()))
        if lead.size:
            lead_rms = max(lead_rms, float(np.sqrt(np.mean(lead ** 2))))
            lead_max = max(lead_max, float(lead.max()))
    return {"scenario": scenario, "preset": preset_name, "seed": seed, "own_rms": own_rms, "own_max": own_max,
            "lead_rms": lead_rms, "lead_max": lead_max, "wall_s": log.wall_time_s, "sim_s": log.sim_time_s}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--presets", nargs="+", default=["paper", "improved"])
    ap.add_argument("--random-seeds", nargs="*", type=int, default=list(range(10)))
    ap.add_argument("--scenarios", nargs="+", default=["corridor", "office", "random"])
    ap.add_argument("--jobs", type=int, default=1)
    args = ap.parse_args(argv)
    jobs = []
    for pr in args.presets:
        for sc in args.scenarios:
            for s in (args.random_seeds if sc == "random" else [0]):
                jobs.append((sc, pr, s))
    if args.jobs > 1:
        with ProcessPoolExecutor(args.jobs) as pool:
            rows = list(pool.map(run_one, *zip(*jobs)))
    else:
        rows = [run_one(*j) for j in jobs]
    print(f"target (improved): own-pose RMS <= {RMS_LIMIT_M} m, max <= {MAX_LIMIT_M} m; worst follower per run; "
          "random: median / worst over seeds")
    print(f"{'preset':9s} {'scenario':9s} {'runs':>4s} {'pass':>5s} {'own RMS':>15s} {'own max':>15s} "
          f"{'leader RMS':>15s} {'leader max':>15s}")
    for pr in args.presets:
        for sc in args.scenarios:
            rs = [r for r in rows if r["preset"] == pr and r["scenario"] == sc]
            if not rs:
                continue
            n_pass = sum(r["own_rms"] <= RMS_LIMIT_M and r["own_max"] <= MAX_LIMIT_M for r in rs)

            def fig(key: str) -> str:
                v = [r[key] for r in rs]  # noqa: B023 (rs of this iteration)
                return f"{np.median(v):.3f} / {max(v):.3f}" if len(v) > 1 else f"{v[0]:.3f}"

            print(f"{pr:9s} {sc:9s} {len(rs):4d} {n_pass:2d}/{len(rs):<2d} {fig('own_rms'):>15s} "
                  f"{fig('own_max'):>15s} {fig('lead_rms'):>15s} {fig('lead_max'):>15s}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
