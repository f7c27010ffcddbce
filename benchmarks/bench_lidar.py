"""Ray-casting throughput on the lab floor: the angular-sweep caster vs. the reference marcher.

Casts full 1081-beam scans of three robots at poses spread along the paper route (the paper's
scans) with both casters in the same run, alternating them repeat by repeat so that machine load
hits both alike, and reports the median rays/s of each, their ratio, and how far apart their ranges
are. "new" is ``Lidar.scan_true`` (the angular-sweep caster, what the env calls); "old" is the same
call path through ``cast_scans`` (the per-beam marcher ``Lidar`` used before). The kernel-only lines
time one compiled call over all poses (no Python per call, outputs written to one reused scan
buffer), which is what a batched simulator sees.

Target: the new caster >= 15 M rays/s on one core (exit status 1 if it misses).
Run: ``python benchmarks/bench_lidar.py`` (or ``make bench``).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import numpy as np
from numba import njit

from platoon_env.config import LaserSpec
from platoon_env.maps.builtin import builtin_map
from platoon_env.sim.lidar import Lidar, cast_scans, distance_field
from platoon_env.sim.raycast import build_caster, cast_scans_fast
from platoon_env.task.scenarios import make_scenario

TARGET_RAYS_PER_S = 15e6


@njit(cache=True)
def _old_kernel_only(caster, sensors, cos_b, sin_b, max_range_m, circles, out_r, out_h):
    for i in range(sensors.shape[0]):
        cast_scans(caster, sensors[i], cos_b, sin_b, max_range_m, circles[i], out_r, out_h)


@njit(cache=True)
def _new_kernel_only(caster, sensors, cos_b, sin_b, max_range_m, circles, out_r, out_h):
    for i in range(sensors.shape[0]):
        cast_scans_fast(caster, sensors[i], cos_b, sin_b, max_range_m, circles[i], out_r, out_h)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--poses", type=int, default=200)
    args = ap.parse_args()
    m = builtin_map("lab")
    route = make_scenario("paper", np.random.default_rng(0)).route
    spec = LaserSpec()
    lidar = Lidar(m, spec)
    build_times = []
    for _ in range(5):
        t0 = time.perf_counter()
        caster = build_caster(m.blocked, m.resolution_m, m.origin_xy_m)
        build_times.append(time.perf_counter() - t0)
    build_s = statistics.median(build_times)
    marcher = caster._replace(dist=distance_field(m))  # the reference marcher on the map's distance field
    radii = np.full(3, 0.25)
    sets = []
    for si in np.linspace(4.0, route.length_m - 1.0, args.poses):
        ss = np.array([si, si - 1.5, si - 3.0])
        xy = route.point_at(ss)
        sets.append(np.column_stack([xy, route.heading_at(ss)]))

    def old_scan_true(poses):
        """Lidar.scan_true as it was: same Python path, the reference marcher."""
        n = poses.shape[0]
        circles = np.column_stack([poses[:, 0], poses[:, 1], np.broadcast_to(radii, (n,))])
        ranges = np.empty((n, spec.n_beams))
        hits = np.empty((n, spec.n_beams), dtype=np.int64)
        cast_scans(marcher, lidar.sensor_poses(poses), lidar._cos_b, lidar._sin_b, spec.max_range_m,
                   np.ascontiguousarray(circles), ranges, hits)
        return ranges, hits

    def new_scan_true(poses):
        return lidar.scan_true(poses, radii)

    # warm-up (JIT) and agreement on every benchmark scan
    worst, id_mismatch = 0.0, 0
    for poses in sets:
        (r_old, h_old), (r_new, h_new) = old_scan_true(poses), new_scan_true(poses)
        worst = max(worst, float(np.max(np.abs(r_old - r_new))))
        id_mismatch += int(np.count_nonzero(h_old != h_new))
    rays = len(sets) * 3 * spec.n_beams

    sensors = np.stack([lidar.sensor_poses(p) for p in sets])
    circles = np.ascontiguousarray(np.stack([np.column_stack([p[:, :2], radii]) for p in sets]))
    out_r = np.empty((3, spec.n_beams))  # one scan set's worth, reused: times the casting, not memory traffic
    out_h = np.empty((3, spec.n_beams), dtype=np.int64)
    cos_b, sin_b = lidar._cos_b, lidar._sin_b

    def old_kernel():
        _old_kernel_only(marcher, sensors, cos_b, sin_b, spec.max_range_m, circles, out_r, out_h)

    def new_kernel():
        _new_kernel_only(caster, sensors, cos_b, sin_b, spec.max_range_m, circles, out_r, out_h)

    old_kernel()
    new_kernel()
    rates: dict[str, list[float]] = {"old": [], "new": [], "old kernel": [], "new kernel": []}
    for _ in range(args.repeats):
        for name, fn in (("old", old_scan_true), ("new", new_scan_true)):
            t0 = time.perf_counter()
            for poses in sets:
                fn(poses)
            rates[name].append(rays / (time.perf_counter() - t0))
        for name, fn in (("old kernel", old_kernel), ("new kernel", new_kernel)):
            t0 = time.perf_counter()
            fn()
            rates[name].append(rays / (time.perf_counter() - t0))
    med = {k: statistics.median(v) for k, v in rates.items()}
    print(f"lab map {m.shape[0]}x{m.shape[1]} cells, {caster.segments.shape[1]} boundary segments, "
          f"caster build {build_s * 1e3:.1f} ms; {len(sets)} poses x 3 robots x {spec.n_beams} beams = {rays} rays")
    for k, v in rates.items():
        print(f"  {k:10s} {med[k] / 1e6:6.2f} M rays/s  (median of {args.repeats}; min {min(v) / 1e6:.2f}, "
              f"max {max(v) / 1e6:.2f})")
    print(f"  ratio new/old: {med['new'] / med['old']:.2f}x via Lidar.scan_true, "
          f"{med['new kernel'] / med['old kernel']:.2f}x kernel only")
    print(f"  agreement on all benchmark rays: max |range difference| {worst:.2e} m, {id_mismatch} hit-id mismatches")
    ok = med["new"] >= TARGET_RAYS_PER_S and worst <= 1e-9 and id_mismatch == 0
    print(f"lidar: {med['new'] / 1e6:.2f} M rays/s; target {TARGET_RAYS_PER_S / 1e6:.0f} M: {'PASS' if ok else 'FAIL'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
