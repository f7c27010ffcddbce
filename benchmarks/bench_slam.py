"""Speed benchmark of the SLAM estimator (a script, not a test).

Times one ``FollowerSLAM.update`` (leader match + EM merge + own match) and its parts on
simulator-style scans: 1081 beams over 270° (0.25° apart), 30 m max range, sensor 0.12 m ahead of
the robot centre, 1 cm range noise, in the synthetic corridor loop of
:mod:`platoon_env.slam.synthetic`, leader 1.5 m ahead of the follower, 4.5 cm per scan.
The JIT is warmed up first; the numbers are medians over repeats, on one core.

    python benchmarks/bench_slam.py [--preset paper [improved]] [--scans 400] [--repeats 5]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from platoon_env.slam.config import preset  # noqa: E402
from platoon_env.slam.estimators import FollowerSLAM  # noqa: E402
from platoon_env.slam.matching import sample_candidates, score_candidates  # noqa: E402
from platoon_env.slam.measurement import build_measurement_map, effective_p_add  # noqa: E402
from platoon_env.slam.refinement import refine_pose  # noqa: E402
from platoon_env.slam.scan import scan_points  # noqa: E402
from platoon_env.slam.synthetic import cast_scan, corridor_loop_world, loop_trajectory, noisy_odometry, sim_geometry  # noqa: E402


def _median_us(fn, repeats: int, inner: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(inner):
            fn()
        times.append((time.perf_counter() - t0) / inner)
    return statistics.median(times) * 1e6


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", nargs="+", default=["paper"], help="one or more presets (default: paper)")
    ap.add_argument("--scans", type=int, default=400, help="updates per timed run")
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args(argv)
    for name in args.preset:
        bench(name, args.scans, args.repeats)


def bench(preset_name: str, scans: int, repeats: int) -> None:
    cfg = preset(preset_name)
    geometry = sim_geometry()
    world = corridor_loop_world()
    rng = np.random.default_rng(0)
    path = loop_trajectory(0.045, 0.6)
    gap = int(round(1.5 / 0.045))
    lead, fol = path[gap:], path[:-gap]
    n = min(scans, lead.shape[0])
    lead, fol = lead[:n], fol[:n]
    lodo = noisy_odometry(lead, rng, 0.01, 0.02, 0.005, 0.001, -0.015)
    fodo = noisy_odometry(fol, rng, 0.01, 0.02, 0.005, -0.001, 0.01)
    lscans = np.array([cast_scan(world, p, geometry, rng, 0.01) for p in lead])
    fscans = np.array([cast_scan(world, p, geometry, rng, 0.01) for p in fol])

    def run_all() -> FollowerSLAM:
        f = FollowerSLAM(cfg, geometry, rng=np.random.default_rng(1))
        f.reset(fol[0], lead[0])
        for k in range(n):
            f.update(lscans[k], lodo[k], fscans[k], fodo[k])
        return f

    run_all()  # JIT warm-up (and numba cache)
    per_update = []
    for _ in range(repeats):
        f = FollowerSLAM(cfg, geometry, rng=np.random.default_rng(1))
        f.reset(fol[0], lead[0])
        f.update(lscans[0], lodo[0], fscans[0], fodo[0])
        t = []
        for k in range(1, n):
            t0 = time.perf_counter()
            f.update(lscans[k], lodo[k], fscans[k], fodo[k])
            t.append(time.perf_counter() - t0)
        per_update.append(statistics.median(t))
    upd_us = statistics.median(per_update) * 1e6

    # parts, on the map built by a full run
    f = run_all()
    em = f.env_map
    k = n - 1
    pose_g = f.grid_frame.to_grid(lead[k])
    pts = scan_points(lscans[k], geometry, cfg)
    cand = sample_candidates(pose_g, 0.02, 0.005, cfg.n_candidates, np.random.default_rng(2), cfg.sampling)
    p_add = effective_p_add(cfg, geometry)
    parts = {
        "scan_points (classify + project)": _median_us(lambda: scan_points(lscans[k], geometry, cfg),
                                                       repeats, 200),
        f"score {cfg.n_candidates} candidates (1 round)": _median_us(
            lambda: score_candidates(em, pts.hits_xy_m, cand, cfg), repeats, 200),
        "measurement map (eq. 1, ray tracing)": _median_us(
            lambda: build_measurement_map(pts, pose_g, cfg, p_add), repeats, 200),
    }
    mm = build_measurement_map(pts, pose_g, cfg, p_add)
    parts["EM merge (eqs. 6-7)"] = _median_us(lambda: em.merge(mm), repeats, 200)
    if cfg.refine_iterations > 0:
        parts[f"refine (ICP, <= {cfg.refine_iterations} iterations)"] = _median_us(
            lambda: refine_pose(em, pts.hits_xy_m, pose_g, cfg), repeats, 50)

    print(f"preset={preset_name}  scans={n}  beams={geometry.n_beams}  window={cfg.window_cells}^2  "
          f"candidates={cfg.n_candidates}x{cfg.rounds}  EM={em.shape}")
    print(f"FollowerSLAM.update (2 matches + 1 merge): median {upd_us:8.1f} us "
          f"({'OK' if upd_us <= 1000 else 'over'} the 1 ms budget)")
    for name, us in parts.items():
        print(f"  {name:<40s} {us:8.1f} us")


if __name__ == "__main__":
    main()
