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

from platoon_env.slam import estimators, fused  # noqa: E402
from platoon_env.slam.config import preset  # noqa: E402
from platoon_env.slam.estimators import FollowerSLAM  # noqa: E402
from platoon_env.slam.kernels import candidates_region, scan_to_points  # noqa: E402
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


def bench(preset_name: str, scans: int, repeats: int, threads: int) -> None:
    cfg = preset(preset_name)
    geometry, n, lead, fol, lodo, fodo, lscans, fscans = _scenario(scans)

    def timed_run(oracle: bool, check: list | None = None) -> tuple[list[float], FollowerSLAM]:
        f = _follower(cfg, geometry, lead, fol, oracle)
        t = []
        for k in range(n):
            t0 = time.perf_counter()
            res = f.update(lscans[k], lodo[k], fscans[k], fodo[k])
            t.append(time.perf_counter() - t0)
            if check is not None:
                check.append((_outputs(res), f.env_map.row0, f.env_map.col0, f.env_map.logodds.copy()))
        return t[1:], f

    # warm-up (JIT, numba cache) and the bit-for-bit comparison of the two (the oracle has neither
    # the guard nor the own-scan seeding: compared with both off)
    ref_out: list = []
    new_out: list = []
    timed_run(True, ref_out)
    timed_run(False, new_out)
    cfg_timed = cfg
    cfg = cfg_timed.replace(seed_own_scan=False, **{"guard.enabled": False})
    ref_out, new_out = [], []
    timed_run(True, ref_out)
    timed_run(False, new_out)
    cfg = cfg_timed
    same = all(np.array_equal(a[0], b[0]) and a[1:3] == b[1:3] and np.array_equal(a[3], b[3])
               for a, b in zip(ref_out, new_out))
    t_ref, t_new = [], []
    for _ in range(repeats):
        t_ref.append(statistics.median(timed_run(True)[0]))
        t_new.append(statistics.median(timed_run(False)[0]))
    ref_us, new_us = statistics.median(t_ref) * 1e6, statistics.median(t_new) * 1e6

    # the fused update: GIL-free kernel vs the Python around it
    kernel_t: list[float] = []
    orig = fused.slam_update

    def kernel_timed(*a):
        t0 = time.perf_counter()
        r = orig(*a)
        kernel_t.append(time.perf_counter() - t0)
        return r

    estimators.fused.slam_update = kernel_timed
    try:
        upd_t, f = timed_run(False)
    finally:
        estimators.fused.slam_update = orig
    kern_us = statistics.median(kernel_t[1:]) * 1e6
    py_us = statistics.median(np.array(upd_t) - np.array(kernel_t[1:])) * 1e6

    print(f"preset={preset_name}  scans={n}  beams={geometry.n_beams}  window={cfg.window_cells}^2  "
          f"candidates={cfg.search.n_candidates}x{cfg.search.rounds}  EM={f.env_map.shape}")
    print(f"FollowerSLAM.update (2 matches + 1 merge), median of {repeats} repeats x {n - 1} updates:")
    print(f"  fused (one nogil kernel call)  {new_us:8.1f} us   ({ref_us / new_us:.2f}x faster)")
    print(f"  test oracle (many small calls) {ref_us:8.1f} us")
    print(f"  outputs, MatchResults and EM of all {n} updates bit-identical: {'yes' if same else 'NO'}")
    print(f"  fused update = kernel {kern_us:.1f} us (GIL released, {100 * kern_us / (kern_us + py_us):.0f}%) + "
          f"Python {py_us:.1f} us (GIL held)")
    _parts(cfg, geometry, f, lead, lscans, repeats)
    if threads > 0:
        _threads(cfg, geometry, n, lead, fol, lodo, fodo, lscans, fscans, threads)


def _parts(cfg, geometry, f: FollowerSLAM, lead, lscans, repeats: int) -> None:
    """The parts of both implementations, on the map built by a full run."""
    em, core = f.env_map, f._core
    k = lscans.shape[0] - 1
    pose_g = f.grid_frame.to_grid(lead[k])
    pts = scan_points(lscans[k], geometry, cfg)
    inc = np.array([0.045, 0.0, 0.001])
    s_xy, s_th = candidate_spread(inc, cfg.search)
    cand = sample_candidates(pose_g, s_xy, s_th, cfg.search.n_candidates, np.random.default_rng(2), "halton")
    p_add = effective_p_add(cfg, geometry)
    mm = build_measurement_map(pts, pose_g, cfg, p_add)
    ref = {
        "scan_points (classify + project)": _median_us(lambda: scan_points(lscans[k], geometry, cfg), repeats, 200),
        f"score {cfg.search.n_candidates} candidates (1 round)": _median_us(
            lambda: score_candidates(em, pts.hits_xy_m, cand, cfg), repeats, 200),
        "measurement map (eq. 1, ray tracing)": _median_us(
            lambda: build_measurement_map(pts, pose_g, cfg, p_add), repeats, 200),
        "EM merge (eqs. 6-7)": _median_us(lambda: em.merge(mm), repeats, 200),
    }
    if cfg.refine.iterations > 0:
        ref[f"refine (ICP, <= {cfg.refine.iterations} iterations)"] = _median_us(
            lambda: refine_pose(em, pts.hits_xy_m, pose_g, cfg), repeats, 50)
    # the fused kernel's parts (internal functions, same arguments as inside slam_update)
    fp, ip, g = core.fp, core.ip, f._leader_scan
    nb = geometry.n_beams
    cos, sin = g[fused.G_N:fused.G_N + nb], g[fused.G_N + nb:fused.G_N + 2 * nb]
    rays, is_hit, frac, n_hits = scan_to_points(lscans[k], cos, sin, g[0], g[1], g[2], g[3], cfg.maps.free_on_no_return,
                                                fp[fused.F_FREE_MARGIN], fp[fused.F_SURFACE_MARGIN])
    hits = rays[:n_hits]
    istate, addr, out = core.istate.copy(), core.addr.copy(), np.empty(3)
    rng = np.random.default_rng(5)  # kept alive: the kernel draws through its state's address
    addr[fused.A_RNG_FN], addr[fused.A_RNG_STATE] = fused.rng_addresses(rng)
    halton = core.halton[:cfg.search.n_candidates - 1]
    lo, h_em, w_em = em.logodds, em.shape[0], em.shape[1]
    res, size = cfg.cell_size_m, cfg.window_cells
    region = candidates_region(pose_g.reshape(1, 3), res, size, int(np.ceil(4.0 * s_xy / res)) + 1)
    px, py = hits[:, 0] / res, hits[:, 1] / res
    qbuf, lam = np.empty(px.size, np.int32), np.empty(cand.shape[0])
    _, tag_shift, tag_rows = fused._tag_layout(size)
    tags = np.zeros(tag_rows << tag_shift, np.int16)
    fused._reset_tags(tags, size)
    tag = [0]

    cnt = np.empty(cand.shape[0])
    exc = np.empty(cand.shape[0])

    def score():
        s_e_pre = np.empty((region[3] - size + 1, region[2] + 1), dtype=np.int64)
        s_e_ok = np.zeros(region[3] - size + 1, dtype=np.bool_)
        tag[0] += cand.shape[0]
        fused._score(core.bits, h_em, w_em, em.row0, em.col0, *region, px, py, qbuf, cand, res, size, tags, tag[0],
                     s_e_pre, s_e_ok, lam, cnt, exc)

    em_copy = [lo.copy(), (em.hit_sums if em.hit_sums is not None else core.no_sums).copy(), core.bits.copy(),
               core.cent.copy(), em._origin.copy(), core.work.copy()]

    def merge():  # on a copy of the map, keeping the arrays it returns (grown once at most)
        em_copy[0], em_copy[1], em_copy[2], em_copy[3], _ = fused._merge_scan(
            rays, is_hit, frac, n_hits, g, g[fused.G_N + 2 * nb:], pose_g, em_copy[0], em_copy[1], em_copy[2],
            em_copy[3], em_copy[4], em_copy[5], istate, fp, ip)

    new = {
        "scan classification (scan_to_points)": _median_us(
            lambda: scan_to_points(lscans[k], cos, sin, g[0], g[1], g[2], g[3], cfg.maps.free_on_no_return,
                                   fp[fused.F_FREE_MARGIN], fp[fused.F_SURFACE_MARGIN]), repeats, 200),
        f"one match ({cfg.search.rounds} round(s), sampling + scoring + read-out)": _median_us(
            lambda: fused._match(lo, core.bits, em.row0, em.col0, hits, *pose_g, *inc, fp[fused.F_XY_BASE],
                                 fp[fused.F_TH_BASE], cfg.search.n_candidates, halton, fp, ip, core.work, istate,
                                 addr[0], addr[1], addr[2], out, np.zeros(fused.N_VAR)), repeats, 100),
        f"  score {cfg.search.n_candidates} candidates (1 round)": _median_us(score, repeats, 200),
        "measurement map + EM merge (eqs. 1, 6-7)": _median_us(merge, repeats, 100),
    }
    if cfg.refine.iterations > 0:
        new[f"refine (ICP, <= {cfg.refine.iterations} iterations)"] = _median_us(
            lambda: fused._icp(lo, core.cent, core.bits, em.row0, em.col0, hits, *pose_g, res, cfg.refine.search_cells,
                               cfg.refine.max_pair_m, cfg.refine.iterations, cfg.refine.min_pairs), repeats, 20)
    print("  parts of the fused kernel:")
    for name, us in new.items():
        print(f"    {name:<58s} {us:8.1f} us")
    print("  parts of the test oracle:")
    for name, us in ref.items():
        print(f"    {name:<58s} {us:8.1f} us")


def _threads(cfg, geometry, n, lead, fol, lodo, fodo, lscans, fscans, threads: int) -> None:
    """``threads`` followers (own generators, same scans), one after the other vs one thread each."""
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
