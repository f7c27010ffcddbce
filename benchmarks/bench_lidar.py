"""Ray-casting throughput on the lab floor (target: >= 5 million rays per second on one core).

Casts full 1081-beam scans of three robots at poses spread along the paper route and reports the
median over repeats. Run: ``python benchmarks/bench_lidar.py`` (or ``make bench``).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import numpy as np

from platoon_env.config import LaserSpec
from platoon_env.maps.builtin import builtin_map
from platoon_env.scenarios import make_scenario
from platoon_env.sim.lidar import Lidar

TARGET_RAYS_PER_S = 5e6


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--poses", type=int, default=200)
    args = ap.parse_args()
    m = builtin_map("lab")
    route = make_scenario("paper", np.random.default_rng(0)).route
    lidar = Lidar(m, LaserSpec())
    s = np.linspace(4.0, route.length_m - 1.0, args.poses)
    sets = []
    for si in s:
        ss = np.array([si, si - 1.5, si - 3.0])
        xy = route.point_at(ss)
        sets.append(np.column_stack([xy, route.heading_at(ss)]))
    radii = np.full(3, 0.25)
    lidar.scan_true(sets[0], radii)  # JIT warm-up
    rates = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        for poses in sets:
            lidar.scan_true(poses, radii)
        rates.append(len(sets) * 3 * lidar.spec.n_beams / (time.perf_counter() - t0))
    med = statistics.median(rates)
    ok = med >= TARGET_RAYS_PER_S
    print(f"lidar: {med / 1e6:.2f} M rays/s median over {args.repeats} repeats "
          f"(min {min(rates) / 1e6:.2f}, max {max(rates) / 1e6:.2f}); target {TARGET_RAYS_PER_S / 1e6:.0f} M: "
          f"{'PASS' if ok else 'FAIL'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
