"""The scans of every robot of every world in one kernel call, with the sensor's range noise.

:func:`scan_worlds` casts, for each active world and each robot that scans, one scan with the
caster of :mod:`platoon_env.sim.raycast` against that world's map and the other robots'
discs, then applies the range noise as :meth:`platoon_env.sim.lidar.Lidar.add_noise` does (Gaussian
noise on returns from pre-drawn standard normals; no-returns and returns closer than the minimum
range read the maximum range). Parallel over (world, robot) pairs.
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np
from numba import njit, prange

from platoon_env.sim.raycast import Caster, cast_scan
from platoon_env.util.kernels import world_kernel
from platoon_env.util.packed import view1, view2

__all__ = ["scan_worlds", "forward_clearance", "clearance_from", "CLEARANCE_MARGIN_M", "Lasers", "Casters",
           "BeamFaults", "ScanOut"]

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
    return clearance_from(ranges, cos_b, sin_b, mount_x_m, max_range_m, radius_m, 0.0, 0.0, 0.0)


@njit(cache=True)
def clearance_from(ranges, cos_b, sin_b, mount_x_m, max_range_m, radius_m, dx, dy, dth):
    """:func:`forward_clearance` of an earlier scan, seen from where the robot is now: ``(dx, dy,
    dth)`` is its current pose in the frame of the robot when it took the scan (its odometry since).
    What the scan could not have seen is not free: the clearance is at most the scan's range left
    from here, and 0 once the robot heads more than 90 degrees away from where it looked (or when
    ``ranges`` starts with a negative value: no scan yet)."""
    if abs(dth) > 0.5 * math.pi or ranges.shape[0] == 0 or ranges[0] < 0.0:
        return 0.0
    r_lat = radius_m + CLEARANCE_MARGIN_M
    best = max(max_range_m - math.hypot(dx, dy), 0.0)
    c = math.cos(dth)
    s = math.sin(dth)
    n = ranges.shape[0]
    for k in range(n):
        r = ranges[k]
        if r >= max_range_m:
            continue
        tol = max(CONSISTENT_RANGE_M, CONSISTENT_RANGE_FRACTION * r)
        if not ((k > 0 and abs(ranges[k - 1] - r) <= tol) or (k + 1 < n and abs(ranges[k + 1] - r) <= tol)):
            continue
        ox = mount_x_m + r * cos_b[k] - dx
        oy = r * sin_b[k] - dy
        py = -s * ox + c * oy
        if abs(py) >= r_lat:
            continue
        px = c * ox + s * oy
        if px <= 0.0:
            continue
        d = px - math.sqrt(r_lat * r_lat - py * py)
        if d < best:
            best = d
    return max(best, 0.0)


#: every robot's laser, a row per robot: beam directions ``cos_b, sin_b (R, B)`` in the sensor frame
#: (``B`` the largest beam count; robot ``r`` uses its first ``n_beams[r]``), the sensor's offset
#: ahead of the robot centre ``mount_x (R,)`` [m], ``max_range, min_range, noise_std (R,)`` [m],
#: whether the robot scans at all ``scans (R,)`` and the beams of its forward sector ``forward (R,
#: B)`` (the sensing-health count, :data:`ScanOut` ``valid``)
Lasers = namedtuple("Lasers", ["cos_b", "sin_b", "n_beams", "mount_x", "max_range", "min_range", "noise_std",
                               "scans", "forward"])
#: each world's :class:`~platoon_env.sim.raycast.Caster` fields: ``opaque``, ``segments``,
#: ``families``, ``dist`` as packed arrays (``_d, _o, _s`` triples of :mod:`platoon_env.util.packed`:
#: numba's parallel kernels take no tuple nested in a tuple), ``sweep, res, ox, oy (E,)``
Casters = namedtuple("Casters", ["opaque_d", "opaque_o", "opaque_s", "segments_d", "segments_o", "segments_s",
                                 "families_d", "families_o", "families_s", "dist_d", "dist_o", "dist_s", "sweep", "res",
                                 "ox", "oy"])
#: the laser faults' per-scan state (:class:`platoon_env.config.LaserFaults`, runtime in
#: :mod:`platoon_env.sim.faults`): ``dead (R, B)`` beams of the dead sector; ``params`` = (dropout
#: probability, spurious probability, spurious maximum range [m]); per-beam uniforms ``beam_u (E, R,
#: B, 3)`` (no beams: no draws); ``people (E, P, 3)`` discs the beams hit (hit ids ``R + p``)
BeamFaults = namedtuple("BeamFaults", ["dead", "params", "beam_u", "people"])
#: what a scan writes: ``ranges (E, R, B)``, the robot each beam hit ``hits (E, R, B)`` (-1: wall,
#: nothing, a dropped or spurious reading), the true poses at the scan ``poses (E, R, 3)``, each
#: robot's forward clearance ``clearance (E, R)`` on its noisy scan and the fraction of its
#: forward-sector beams that gave a valid reading ``valid (E, R)``: a return or a clear no-return,
#: not a dropped beam or one behind a dead sector of the window (a laser flags those, as ROS's
#: REP 117 has them NaN; they read ``max_range`` here like a no-return)
ScanOut = namedtuple("ScanOut", ["ranges", "hits", "poses", "clearance", "valid"])


@njit(cache=True)
def _circles(e, poses, radii, people):
    """The discs the beams of world ``e`` can hit: every robot, then every person."""
    n_robots = poses.shape[1]
    n_people = people.shape[1]
    circles = np.empty((n_robots + n_people, 3))
    for m in range(n_robots):
        circles[m, 0] = poses[e, m, 0]
        circles[m, 1] = poses[e, m, 1]
        circles[m, 2] = radii[e, m]
    for q in range(n_people):
        for k in range(3):
            circles[n_robots + q, k] = people[e, q, k]
    return circles


@njit(cache=True)
def _noise_and_faults(e, r, nb, las, normals, flt, ranges, hits):
    """Range noise on robot ``r``'s first ``nb`` beams, then the laser faults (see :func:`scan_worlds`);
    returns the fraction of its forward beams the faults left valid (1 when it has none)."""
    max_range = las.max_range[r]
    min_range = las.min_range[r]
    std = las.noise_std[r]
    top = np.nextafter(max_range, 0.0)
    per_beam = flt.beam_u.shape[2] > 0
    p = flt.params
    n_forward = 0
    n_invalid = 0
    for k in range(nb):
        forward = las.forward[r, k]
        if forward:
            n_forward += 1
        true_r = ranges[k]
        noisy = true_r + (0.0 + std * normals[e, r, k]) if std > 0.0 else true_r
        if true_r >= max_range or noisy < min_range:
            ranges[k] = max_range
        else:
            ranges[k] = min(max(noisy, 0.0), top)
        if flt.dead[r, k] or (per_beam and flt.beam_u[e, r, k, 0] < p[0]):
            ranges[k] = max_range
            hits[k] = -1
            if forward:
                n_invalid += 1
        elif per_beam and flt.beam_u[e, r, k, 1] < p[1]:
            spurious = min_range + flt.beam_u[e, r, k, 2] * (p[2] - min_range)
            if spurious < ranges[k]:
                ranges[k] = spurious
                hits[k] = -1
    return 1.0 - n_invalid / n_forward if n_forward > 0 else 1.0


@njit(cache=True)
def _scan_one(e, r, poses, radii, cst, las, normals, flt, out):
    """Robot ``r`` of world ``e`` takes its scan."""
    for q in range(3):
        out.poses[e, r, q] = poses[e, r, q]
    if not las.scans[r]:
        return
    nb = las.n_beams[r]
    ranges = out.ranges[e, r]
    hits = out.hits[e, r]
    th = poses[e, r, 2]
    sx = poses[e, r, 0] + las.mount_x[r] * math.cos(th)
    sy = poses[e, r, 1] + las.mount_x[r] * math.sin(th)
    cos_b = las.cos_b[r, :nb]
    sin_b = las.sin_b[r, :nb]
    caster = Caster(view2(cst.opaque_d, cst.opaque_o, cst.opaque_s, e),
                    view2(cst.segments_d, cst.segments_o, cst.segments_s, e),
                    view1(cst.families_d, cst.families_o, cst.families_s, e),
                    view2(cst.dist_d, cst.dist_o, cst.dist_s, e), cst.sweep[e], cst.res[e], cst.ox[e], cst.oy[e])
    cast_scan(caster, sx, sy, th, cos_b, sin_b, las.max_range[r], _circles(e, poses, radii, flt.people), r,
              ranges[:nb], hits[:nb])
    out.valid[e, r] = _noise_and_faults(e, r, nb, las, normals, flt, ranges, hits)
    for k in range(nb, ranges.shape[0]):  # beams robot r's laser does not have
        ranges[k] = las.max_range[r]
        hits[k] = -1
    out.clearance[e, r] = forward_clearance(ranges[:nb], cos_b, sin_b, las.mount_x[r], las.max_range[r], radii[e, r])


@world_kernel
def scan_worlds(active, poses, radii, cst, las, normals, flt, out):
    """The scans of robot ``r`` of world ``e`` for every ``active[e]`` and ``las.scans[r]``, in
    parallel over (world, robot) pairs.

    ``poses (E, R, 3)`` true poses, ``radii (E, R)`` disc radii; ``cst`` the worlds' casters
    (:data:`Casters`), ``las`` every robot's laser (:data:`Lasers`); ``normals (E, R, B)`` standard
    normal draws of the range noise (unused where the noise is 0); ``flt`` the laser faults
    (:data:`BeamFaults`): beams with ``dead[r, k]`` read no return; with per-beam uniforms
    ``(u0, u1, u2)`` a beam reads no return if ``u0 < params[0]`` and a spurious return
    ``min_range + u2 (params[2] - min_range)`` if ``u1 < params[1]`` and that is nearer. Writes
    ``out`` (:data:`ScanOut`)."""
    n_worlds = poses.shape[0]
    n_robots = poses.shape[1]
    for idx in prange(n_worlds * n_robots):
        e = np.int64(idx) // n_robots
        r = np.int64(idx) % n_robots
        if active[e]:
            _scan_one(e, r, poses, radii, cst, las, normals, flt, out)
