"""The scans of every robot of every world in one kernel call, with the sensor's range noise.

:func:`scan_worlds` casts, for each active world and each robot that scans, one scan with the
caster of :mod:`platoon_env.sim.raycast` against that world's map and the other robots'
discs, then applies the range noise as :meth:`platoon_env.sim.lidar.Lidar.add_noise` does (Gaussian
noise on returns from pre-drawn standard normals; no-returns and returns closer than the minimum
range read the maximum range). Parallel over (world, robot) pairs.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from platoon_env.sim.raycast import cast_scan
from platoon_env.util.kernels import world_kernel
from platoon_env.util.packed import view1, view2

__all__ = ["scan_worlds", "forward_clearance", "CLEARANCE_MARGIN_M"]

CLEARANCE_MARGIN_M = 0.05  # [m] widening of the swept disc when measuring the forward clearance
CONSISTENT_RANGE_M = 0.05  # [m] a return counts as an obstacle only if a neighbouring beam reads within
CONSISTENT_RANGE_FRACTION = 0.03  # [-] ... max(this distance, this fraction of its range) of it


@njit(cache=True)
def forward_clearance(ranges, cos_b, sin_b, mount_x_m, max_range_m, radius_m):
    """How far [m] a disc of ``radius_m`` (+ :data:`CLEARANCE_MARGIN_M`) centred on the robot can
    move straight ahead before touching a return of the scan ``ranges`` (beam directions
    ``cos_b, sin_b`` in the sensor frame, sensor ``mount_x_m`` ahead of the centre); ``max_range_m``
    when nothing is in the way. No-returns (``>= max_range_m``) are free space, and so is an
    isolated return — one whose neighbouring beams both read more than ``CONSISTENT_RANGE`` away
    from it (a speck of dust, a reflection: a real obstacle spans several beams)."""
    r_lat = radius_m + CLEARANCE_MARGIN_M
    best = max_range_m
    n = ranges.shape[0]
    for k in range(n):
        r = ranges[k]
        if r >= max_range_m:
            continue
        py = r * sin_b[k]
        if abs(py) >= r_lat:
            continue
        px = mount_x_m + r * cos_b[k]
        if px <= 0.0:
            continue
        tol = max(CONSISTENT_RANGE_M, CONSISTENT_RANGE_FRACTION * r)
        if not ((k > 0 and abs(ranges[k - 1] - r) <= tol) or (k + 1 < n and abs(ranges[k + 1] - r) <= tol)):
            continue
        d = px - math.sqrt(r_lat * r_lat - py * py)
        if d < best:
            best = d
    return max(best, 0.0)


@world_kernel
def scan_worlds(active, scans_robot, poses, radii, opaque_d, opaque_o, opaque_s, segments_d, segments_o, segments_s,
                family_d, family_o, family_s, dist_d, dist_o, dist_s, sweep_limit, res, ox, oy, mount_x_m, cos_b,
                sin_b, max_range_m, min_range_m, noise_std_m, normals, out_ranges, out_hits, out_poses, people, dead,
                fault_params, beam_u, out_clearance):
    """Scans of robot ``r`` of world ``e`` for every ``active[e]`` and ``scans_robot[r]``.

    ``poses`` ``(E, R, 3)`` true poses, ``radii`` ``(E, R)`` disc radii; each world's
    :class:`~platoon_env.sim.raycast.Caster` fields: ``opaque``, ``segments``, ``family_start``,
    ``dist`` as packed arrays (``(data, offsets, shapes)`` triples, :mod:`platoon_env.util.packed`)
    and ``sweep_limit``, ``res``, ``ox``, ``oy`` ``(E,)`` arrays; the sensor sits ``mount_x_m``
    ahead of the robot centre; beam directions ``cos_b``, ``sin_b`` ``(B,)`` in the sensor frame.
    ``normals`` ``(E, R, B)`` are standard normal draws (unused when ``noise_std_m == 0``).
    ``people (E, P, 3)`` are further discs ``(x, y, r)`` the beams hit (hit ids ``R + p``). Laser
    faults (:class:`platoon_env.config.LaserFaults`): beams with ``dead[k]`` read no return; with
    per-beam uniforms ``beam_u (E, R, B, 3)`` (no columns: no draws), a beam reads no return if
    ``u0 < fault_params[0]`` and a spurious return ``min_range + u2 (fault_params[2] - min_range)``
    if ``u1 < fault_params[1]`` and that is nearer. Writes the ranges, the robot hit by each beam
    (-1: wall, nothing, a dropped or spurious reading), the true poses at the scan and each robot's
    forward clearance (:func:`forward_clearance`) on its noisy scan."""
    n_worlds, n_robots, n_beams = out_ranges.shape
    for idx in prange(n_worlds * n_robots):
        e = np.int64(idx) // n_robots
        r = np.int64(idx) % n_robots
        if not active[e]:
            continue
        for q in range(3):
            out_poses[e, r, q] = poses[e, r, q]
        if not scans_robot[r]:
            continue
        n_people = people.shape[1]
        circles = np.empty((n_robots + n_people, 3))
        for m in range(n_robots):
            circles[m, 0] = poses[e, m, 0]
            circles[m, 1] = poses[e, m, 1]
            circles[m, 2] = radii[e, m]
        for p in range(n_people):
            for q in range(3):
                circles[n_robots + p, q] = people[e, p, q]
        th = poses[e, r, 2]
        sx = poses[e, r, 0] + mount_x_m * math.cos(th)
        sy = poses[e, r, 1] + mount_x_m * math.sin(th)
        ranges = out_ranges[e, r]
        cast_scan(view2(opaque_d, opaque_o, opaque_s, e), view2(segments_d, segments_o, segments_s, e),
                  view1(family_d, family_o, family_s, e), view2(dist_d, dist_o, dist_s, e), sweep_limit[e], res[e],
                  ox[e], oy[e], sx, sy, th, cos_b, sin_b, max_range_m, circles, r, ranges, out_hits[e, r])
        top = np.nextafter(max_range_m, 0.0)
        hits = out_hits[e, r]
        per_beam = beam_u.shape[2] > 0
        for k in range(n_beams):
            true_r = ranges[k]
            noisy = true_r + (0.0 + noise_std_m * normals[e, r, k]) if noise_std_m > 0.0 else true_r
            if true_r >= max_range_m or noisy < min_range_m:
                ranges[k] = max_range_m
            else:
                ranges[k] = min(max(noisy, 0.0), top)
            if dead[k] or (per_beam and beam_u[e, r, k, 0] < fault_params[0]):
                ranges[k] = max_range_m
                hits[k] = -1
            elif per_beam and beam_u[e, r, k, 1] < fault_params[1]:
                spurious = min_range_m + beam_u[e, r, k, 2] * (fault_params[2] - min_range_m)
                if spurious < ranges[k]:
                    ranges[k] = spurious
                    hits[k] = -1
        out_clearance[e, r] = forward_clearance(ranges, cos_b, sin_b, mount_x_m, max_range_m, radii[e, r])
