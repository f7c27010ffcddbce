"""The reference laser caster: each beam marched through the occupancy grid, cell edge to cell edge.

:func:`cast_rays_reference` is the per-beam caster the simulator used before the angular sweep of
:mod:`platoon_env.sim.raycast`: the reference that sweep is tested against, and the caster of
scans on ragged maps (:func:`platoon_env.sim.raycast.cast_scan` falls back to it where marching is
cheaper than sweeping). It marches each beam with long, provably safe jumps through free space (the
distance field tells how far the nearest opaque cell can be) and, near obstacles, steps exactly
from cell boundary to cell boundary (Amanatides-Woo), so it returns the exact distance to the first
opaque cell edge, then intersects the discs (robot bodies, pedestrians) in closed form.
"""

from __future__ import annotations

import math

from numba import njit

__all__ = ["cast_rays_reference"]

_SAFE_MARGIN_CELLS = 1.5  # > sqrt(2): a jump of (edt - margin) never enters a blocked cell
_JUMP_MIN_EDT_CELLS = 2.5  # below this distance transform value, walk cell by cell
_DDA_EXIT_EDT_CELLS = 4.0  # ... until the distance transform is back above this


@njit(cache=True, nogil=True)
def cast_rays_reference(caster, sx, sy, cos_a, sin_a, max_range_m, circles, skip_circle, out_ranges, out_hit_ids):
    """The reference caster: rays from ``(sx, sy)`` [m] along the unit directions ``(cos_a[k], sin_a[k])``.

    Of the map's :class:`~platoon_env.sim.raycast.Caster` it reads the grid (``resolution_m``,
    ``origin_x_m``, ``origin_y_m``) and ``dist``, the grid's distance field in whole cells (uint8, 0
    on blocked cells, see :func:`~platoon_env.sim.raycast.distance_field_of` and
    :func:`platoon_env.sim.lidar.distance_field`; another field of the same shape and type can be
    put in with ``caster._replace(dist=...)``). ``circles`` is ``(m, 3)`` of ``(cx, cy, radius)``
    [m]; circle ``skip_circle`` (the sensor's own body, or -1) is ignored. Writes the range [m]
    (``max_range_m`` for no return) and the index of the circle hit (or -1) per ray. Marches each
    beam with long, provably safe jumps through free space and, near obstacles, steps exactly from
    cell boundary to cell boundary (Amanatides-Woo).
    """
    dist = caster.dist
    resolution_m = caster.resolution_m
    h, w = dist.shape
    gx = (sx - caster.origin_x_m) / resolution_m
    gy = (sy - caster.origin_y_m) / resolution_m
    max_t = max_range_m / resolution_m
    n_circles = circles.shape[0]
    for k in range(cos_a.shape[0]):
        c = cos_a[k]
        s = sin_a[k]
        # ---- grid: sphere tracing far from walls, exact incremental DDA near them
        inv_c = 1.0 / c if c != 0.0 else 1e30
        inv_s = 1.0 / s if s != 0.0 else 1e30
        step_j = 1 if c > 0.0 else -1
        step_i = 1 if s > 0.0 else -1
        t_dx = abs(inv_c)
        t_dy = abs(inv_s)
        t = 0.0
        t_hit = max_t
        done = False
        while not done and t < max_t:
            px = gx + t * c
            py = gy + t * s
            if not (0.0 <= px < w and 0.0 <= py < h):
                break  # left the map (or not a number): no return; compared as floats before int()
            j = int(px)
            i = int(py)
            d = dist[i, j]
            if d == 0:
                t_hit = t
                break
            if d > _JUMP_MIN_EDT_CELLS:
                t += d - _SAFE_MARGIN_CELLS
                continue
            # Amanatides-Woo traversal from the current point, cell boundary to cell boundary
            if c > 0.0:
                t_mx = t + (j + 1.0 - px) * inv_c
            elif c < 0.0:
                t_mx = t + (j - px) * inv_c
            else:
                t_mx = 1e30
            if s > 0.0:
                t_my = t + (i + 1.0 - py) * inv_s
            elif s < 0.0:
                t_my = t + (i - py) * inv_s
            else:
                t_my = 1e30
            while True:
                if t_mx < t_my:
                    t = t_mx
                    t_mx += t_dx
                    j += step_j
                else:
                    t = t_my
                    t_my += t_dy
                    i += step_i
                if t >= max_t or i < 0 or i >= h or j < 0 or j >= w:
                    done = True
                    break
                d = dist[i, j]
                if d == 0:
                    t_hit = t
                    done = True
                    break
                if d > _DDA_EXIT_EDT_CELLS:
                    t += 1e-9  # strictly inside the new cell; resume long jumps
                    break
        r = min(t_hit, max_t) * resolution_m
        hit_id = -1
        # ---- robot bodies: closed-form ray/disc intersection
        for m in range(n_circles):
            if m == skip_circle:
                continue
            dx = circles[m, 0] - sx
            dy = circles[m, 1] - sy
            rad = circles[m, 2]
            b = dx * c + dy * s
            cc = dx * dx + dy * dy - rad * rad
            if cc <= 0.0:
                continue  # sensor inside that disc: cannot see it
            disc = b * b - cc
            if disc < 0.0 or b <= 0.0:
                continue
            tc = b - math.sqrt(disc)
            if tc < r:
                r = tc
                hit_id = m
        out_ranges[k] = min(r, max_range_m)
        out_hit_ids[k] = hit_id
