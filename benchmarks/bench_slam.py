"""Speed benchmark of the SLAM estimator (a script, not a test).

Times one ``FollowerSLAM.update`` (leader match + EM merge + own match) on simulator-style scans:
1081 beams over 270° (0.25° apart), 30 m max range, sensor 0.12 m ahead of the robot centre, 1 cm
range noise, in the synthetic corridor loop of :mod:`platoon_env.slam.synthetic`, leader 1.5 m
ahead of the follower, 4.5 cm per scan. The JIT is warmed up first; the numbers are medians over
repeats, on one core.

Two implementations are timed in the same run, alternating repeat by repeat: the fused one (one
compiled, GIL-free call per update, :mod:`platoon_env.slam.fused`, what the estimators use) and the
test oracle (``tests/_slam_oracle.py``: the same update from many small kernel calls, ``PoseTracker``
/ ``match_scan`` / ``EnvironmentalMap.merge``). Their outputs are compared bit for bit. Then: how
an update splits into the GIL-free kernel and the Python around it, the parts of
both implementations, and ``--threads`` followers updated concurrently from a thread pool against
the same followers one after the other.

    python benchmarks/bench_slam.py [--preset paper [improved]] [--scans 400] [--repeats 5] [--threads 2]
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))  # the oracle

import numpy as np  # noqa: E402
from _slam_oracle import FollowerOracle, candidate_spread, refine_pose, sample_candidates, score_candidates  # noqa: E402
from numba import njit  # noqa: E402

from platoon_env.slam import fused  # noqa: E402
from platoon_env.slam.config import preset  # noqa: E402
from platoon_env.slam.estimators import FollowerSLAM  # noqa: E402
from platoon_env.slam.fused import core as fused_core  # noqa: E402
from platoon_env.slam.fused import emstore  # noqa: E402
from platoon_env.slam.fused import merge as fmerge  # noqa: E402
from platoon_env.slam.fused import refine as frefine  # noqa: E402
from platoon_env.slam.fused import score as fscore  # noqa: E402
from platoon_env.slam.fused import search as fsearch  # noqa: E402
from platoon_env.slam.fused import state as fstate  # noqa: E402
from platoon_env.slam.fused.state import em_arrays  # noqa: E402
from platoon_env.slam.kernels import scan_to_points  # noqa: E402
from platoon_env.slam.measurement import build_measurement_map, effective_p_add  # noqa: E402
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
    ap.add_argument("--threads", type=int, default=2, help="followers updated concurrently (0: skip)")
    args = ap.parse_args(argv)
    for name in args.preset:
        bench(name, args.scans, args.repeats, args.threads)


def _scenario(scans: int):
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
    return geometry, n, lead, fol, lodo, fodo, lscans, fscans


def _follower(cfg, geometry, lead, fol, oracle: bool, seed: int = 1):
    f = (FollowerOracle if oracle else FollowerSLAM)(cfg, geometry, rng=np.random.default_rng(seed))
    f.reset(fol[0], lead[0])
    return f


def _outputs(res) -> np.ndarray:
    out = [res.leader_pose, res.own_pose]
    for m in (res.leader_match, res.own_match):
        if m is not None:
            out += [m.pose, m.prediction, [m.lam, m.lam_prediction, m.accepted, m.n_points, m.n_scored,
                                           m.recovered, m.refined]]
    return np.concatenate([np.asarray(v, dtype=np.float64).ravel() for v in out])


def _timed_run(cfg, scen, oracle: bool, check: list | None = None) -> tuple[list[float], FollowerSLAM]:
    """Per-update times [s] of one run (the first update left out), with the outputs in ``check``."""
    geometry, n, lead, fol, lodo, fodo, lscans, fscans = scen
    f = _follower(cfg, geometry, lead, fol, oracle)
    t = []
    for k in range(n):
        t0 = time.perf_counter()
        res = f.update(lscans[k], lodo[k], fscans[k], fodo[k])
        t.append(time.perf_counter() - t0)
        if check is not None:
            check.append((_outputs(res), f.env_map.row0, f.env_map.col0, f.env_map.logodds.copy()))
    return t[1:], f


def _bit_identical(cfg, scen) -> bool:
    """Warm-up (JIT, numba cache), then whether the kernel and the oracle give the same outputs and EM
    after every update (the oracle has neither the guard nor the own-scan seeding: both off)."""
    _timed_run(cfg, scen, True)
    _timed_run(cfg, scen, False)
    off = cfg.replace(seed_own_scan=False, **{"guard.enabled": False})
    ref_out: list = []
    new_out: list = []
    _timed_run(off, scen, True, ref_out)
    _timed_run(off, scen, False, new_out)
    return all(np.array_equal(a[0], b[0]) and a[1:3] == b[1:3] and np.array_equal(a[3], b[3])
               for a, b in zip(ref_out, new_out))


def _kernel_split(cfg, scen) -> tuple[float, float, FollowerSLAM]:
    """``(kernel, Python, follower)``: medians [us] of the kernel call and of the rest of an update."""
    kernel_t: list[float] = []
    orig = fused_core.slam_update

    def kernel_timed(*a):
        t0 = time.perf_counter()
        r = orig(*a)
        kernel_t.append(time.perf_counter() - t0)
        return r

    fused_core.slam_update = kernel_timed
    try:
        upd_t, f = _timed_run(cfg, scen, False)
    finally:
        fused_core.slam_update = orig
    return (statistics.median(kernel_t[1:]) * 1e6, statistics.median(np.array(upd_t) - np.array(kernel_t[1:])) * 1e6,
            f)


def bench(preset_name: str, scans: int, repeats: int, threads: int) -> None:
    cfg = preset(preset_name)
    scen = _scenario(scans)
    geometry, n = scen[0], scen[1]
    same = _bit_identical(cfg, scen)
    t_ref, t_new = [], []
    for _ in range(repeats):
        t_ref.append(statistics.median(_timed_run(cfg, scen, True)[0]))
        t_new.append(statistics.median(_timed_run(cfg, scen, False)[0]))
    ref_us, new_us = statistics.median(t_ref) * 1e6, statistics.median(t_new) * 1e6
    kern_us, py_us, f = _kernel_split(cfg, scen)
    print(f"preset={preset_name}  scans={n}  beams={geometry.n_beams}  window={cfg.window_cells}^2  "
          f"candidates={cfg.search.n_candidates}x{cfg.search.rounds}  EM={f.env_map.shape}")
    print(f"FollowerSLAM.update (2 matches + 1 merge), median of {repeats} repeats x {n - 1} updates:")
    print(f"  fused (one nogil kernel call)  {new_us:8.1f} us   ({ref_us / new_us:.2f}x faster)")
    print(f"  test oracle (many small calls) {ref_us:8.1f} us")
    print(f"  outputs, MatchResults and EM of all {n} updates bit-identical: {'yes' if same else 'NO'}")
    print(f"  fused update = kernel {kern_us:.1f} us (GIL released, {100 * kern_us / (kern_us + py_us):.0f}%) + "
          f"Python {py_us:.1f} us (GIL held)")
    _parts(cfg, geometry, f, scen[2][-1], scen[6][-1], repeats)
    if threads > 0:
        _threads(cfg, scen, threads)


def _oracle_parts(cfg, geometry, em, scan, pose_g, repeats: int) -> dict[str, float]:
    """The oracle's parts [us] on the map built by a full run."""
    pts = scan_points(scan, geometry, cfg)
    s_xy, s_th = candidate_spread(np.array([0.045, 0.0, 0.001]), cfg.search)
    cand = sample_candidates(pose_g, s_xy, s_th, cfg.search.n_candidates, np.random.default_rng(2), "halton")
    p_add = effective_p_add(cfg, geometry)
    mm = build_measurement_map(pts, pose_g, cfg, p_add)
    out = {
        "scan_points (classify + project)": _median_us(lambda: scan_points(scan, geometry, cfg), repeats, 200),
        f"score {cfg.search.n_candidates} candidates (1 round)": _median_us(
            lambda: score_candidates(em, pts.hits_xy_m, cand, cfg), repeats, 200),
        "measurement map (eq. 1, ray tracing)": _median_us(
            lambda: build_measurement_map(pts, pose_g, cfg, p_add), repeats, 200),
        "EM merge (eqs. 6-7)": _median_us(lambda: em.merge(mm), repeats, 200),
    }
    if cfg.refine.iterations > 0:
        out[f"refine (ICP, <= {cfg.refine.iterations} iterations)"] = _median_us(
            lambda: refine_pose(em, pts.hits_xy_m, pose_g, cfg), repeats, 50)
    return out


@njit(cache=True)
def _loop_match(n, em, hits, motion, search, grid, scratch, counters, draws, guard):
    s = 0.0
    for _ in range(n):
        s += fsearch.match(em, hits, motion, search, grid, scratch, counters, draws, guard).lam
    return s


@njit(cache=True)
def _loop_score(n, em, pts, cand, grid, scratch, counters, motion):
    region, col = fsearch._region(motion, 0.02, grid)
    out = fscore.Scores(np.empty(cand.shape[0]), np.empty(cand.shape[0]), np.empty(cand.shape[0]))
    for _ in range(n):
        fscore.score(em, region, pts, cand, grid, scratch.tags, fscore.next_tags(scratch.tags, counters, grid.size,
                                                                                  cand.shape[0]), col, out)
    return out.lam[0]


@njit(cache=True)
def _loop_merge(n, em, rays, scanner, pose, grid, scratch, counters):
    for _ in range(n):
        em, _ = fmerge.merge_scan(em, rays, scanner, pose, grid, scratch, counters)
    return em


@njit(cache=True)
def _loop_icp(n, em, hits, pose, res, refine):
    s = 0.0
    for _ in range(n):
        s += frefine.icp(em, hits, pose[0], pose[1], pose[2], res, refine)[0]
    return s


def _fused_parts(f: FollowerSLAM, scan, pose_g, repeats: int) -> dict[str, float]:
    """The kernel's parts [us] on the map built by a full run, each timed in a compiled loop (a call
    from Python would add the typing of its named bundles to every call)."""
    core, p = f._core, f._core.params
    logodds, sums = em_arrays(core.state)
    em = fstate.EMArrays(logodds.copy(), sums.copy(), emstore.rebuild_bits(logodds, np.float32(p.grid.l_occ)),
                         emstore.rebuild_centroids(sums) if p.grid.has_sums else np.zeros((0, 0, 2)),
                         f.env_map._origin.copy())
    ld = core.leader
    ends, is_hit, frac, n_hits = scan_to_points(scan, ld.cos, ld.sin, ld.mount_x, ld.mount_y, ld.min_range,
                                                ld.max_range, p.grid.free_no_return, p.grid.free_margin,
                                                p.grid.surface_margin)
    hits = ends[:n_hits]
    motion = fsearch.Motion(pose_g[0], pose_g[1], pose_g[2], 0.045, 0.0, 0.001)
    rng = np.random.default_rng(5)  # kept alive: the kernel draws through its state's address
    draws = fsearch.Draws(*fused.rng_addresses(rng), fused.NDTRI_ADDRESS)
    counters = core.counters.copy()
    pts = fsearch._cell_points(hits, np.ones(n_hits, dtype=np.bool_), p.grid.res, p.grid.size)
    s_xy, s_th = candidate_spread(np.array([0.045, 0.0, 0.001]), f.config.search)
    cand = sample_candidates(pose_g, s_xy, s_th, p.search.n_candidates, np.random.default_rng(2), "halton")
    em_merged = fstate.EMArrays(*(a.copy() for a in em))  # the merges change their map
    args = {
        f"one match ({p.search.rounds} round(s), sampling + scoring + read-out)": (
            _loop_match, (em, hits, motion, p.search, p.grid, core.scratch, counters, draws, p.guard.enabled)),
        f"  score {p.search.n_candidates} candidates (1 round)": (
            _loop_score, (em, pts, cand, p.grid, core.scratch, counters, motion)),
        "measurement map + EM merge (eqs. 1, 6-7)": (
            _loop_merge, (em_merged, fmerge.Rays(ends, is_hit, frac, n_hits), ld, pose_g, p.grid, core.scratch,
                          counters)),
    }
    if p.refine.iterations > 0:
        args[f"refine (ICP, <= {p.refine.iterations} iterations)"] = (
            _loop_icp, (em, hits, pose_g, p.grid.res, p.refine))
    out = {"scan classification (scan_to_points)": _median_us(
        lambda: scan_to_points(scan, ld.cos, ld.sin, ld.mount_x, ld.mount_y, ld.min_range, ld.max_range,
                               p.grid.free_no_return, p.grid.free_margin, p.grid.surface_margin), repeats, 200)}
    for name, (loop, a) in args.items():
        loop(1, *a)  # compiles
        out[name] = _median_us(lambda: loop(50, *a), repeats, 1) / 50  # noqa: B023 (timed at once)
    return out


def _parts(cfg, geometry, f: FollowerSLAM, lead_pose, scan, repeats: int) -> None:
    """The parts of both implementations, on the map built by a full run."""
    pose_g = f.grid_frame.to_grid(lead_pose)
    print("  parts of the fused kernel:")
    for name, us in _fused_parts(f, scan, pose_g, repeats).items():
        print(f"    {name:<58s} {us:8.1f} us")
    print("  parts of the test oracle:")
    for name, us in _oracle_parts(cfg, geometry, f.env_map, scan, pose_g, repeats).items():
        print(f"    {name:<58s} {us:8.1f} us")


def _threads(cfg, scen, threads: int) -> None:
    """``threads`` followers (own generators, same scans), one after the other vs one thread each."""
    geometry, n, lead, fol, lodo, fodo, lscans, fscans = scen
    def run(f):
        for k in range(n):
            f.update(lscans[k], lodo[k], fscans[k], fodo[k])

    def followers():
        return [_follower(cfg, geometry, lead, fol, False, seed=10 + i) for i in range(threads)]

    seq, par = [], []
    with ThreadPoolExecutor(threads) as pool:
        for _ in range(3):
            fs = followers()
            t0 = time.perf_counter()
            for f in fs:
                run(f)
            seq.append(time.perf_counter() - t0)
            fs = followers()
            t0 = time.perf_counter()
            list(pool.map(run, fs))
            par.append(time.perf_counter() - t0)
    s, p = min(seq), min(par)
    total = threads * n
    print(f"  {threads} followers x {n} updates: one after the other {total / s:7.0f} updates/s, "
          f"{threads} threads {total / p:7.0f} updates/s ({s / p:.2f}x; {os.cpu_count()} cores, of which a "
          f"GIL-free busy loop gets {_parallelism(threads):.2f}x right now)")


@njit(nogil=True, cache=True)
def _busy(n):
    s = 0.0
    for i in range(n):
        s += math.sqrt(i)
    return s


def _parallelism(threads: int) -> float:
    """Speed-up of ``threads`` GIL-free busy loops over one after the other: how many cores this
    run really has (other jobs on the machine take some)."""
    n = 30_000_000
    _busy(10)
    t0 = time.perf_counter()
    for _ in range(threads):
        _busy(n)
    seq = time.perf_counter() - t0
    with ThreadPoolExecutor(threads) as pool:
        t0 = time.perf_counter()
        list(pool.map(_busy, [n] * threads))
        par = time.perf_counter() - t0
    return seq / par


if __name__ == "__main__":
    main()
