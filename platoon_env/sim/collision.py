"""Collision checks of disc-shaped robots against the grid and against each other."""

from __future__ import annotations

import math

from numba import njit

__all__ = ["disc_hits_grid", "disc_hits_discs", "disc_hits_circles"]


@njit(cache=True)
def disc_hits_grid(blocked, resolution_m, origin_x_m, origin_y_m, cx, cy, radius_m):
    """True if the disc overlaps a blocked cell (exact disc/box test) or leaves the grid."""
    h, w = blocked.shape
    gx = (cx - origin_x_m) / resolution_m
    gy = (cy - origin_y_m) / resolution_m
    rc = radius_m / resolution_m
    if not (gx - rc >= 0.0 and gy - rc >= 0.0 and gx + rc < w and gy + rc < h):
        return True  # leaves the grid (or is not a number): checked as floats before any int()
    j0 = int(math.floor(gx - rc))
    j1 = int(math.floor(gx + rc))
    i0 = int(math.floor(gy - rc))
    i1 = int(math.floor(gy + rc))
    if i0 < 0 or j0 < 0 or i1 >= h or j1 >= w:
        return True
    r2 = rc * rc
    for i in range(i0, i1 + 1):
        dy = 0.0
        if gy < i:
            dy = i - gy
        elif gy > i + 1:
            dy = gy - (i + 1)
        for j in range(j0, j1 + 1):
            if not blocked[i, j]:
                continue
            dx = 0.0
            if gx < j:
                dx = j - gx
            elif gx > j + 1:
                dx = gx - (j + 1)
            if dx * dx + dy * dy < r2:
                return True
    return False


@njit(cache=True)
def disc_hits_discs(poses, radii, k):
    """Index of the first other robot whose disc overlaps robot ``k``'s, or -1."""
    for m in range(poses.shape[0]):
        if m == k:
            continue
        dx = poses[m, 0] - poses[k, 0]
        dy = poses[m, 1] - poses[k, 1]
        rr = radii[m] + radii[k]
        if dx * dx + dy * dy < rr * rr:
            return m
    return -1


@njit(cache=True)
def disc_hits_circles(circles, cx, cy, radius_m):
    """True if the disc ``(cx, cy, radius_m)`` overlaps one of ``circles (m, 3)`` rows ``(x, y, r)``."""
    for m in range(circles.shape[0]):
        dx = circles[m, 0] - cx
        dy = circles[m, 1] - cy
        rr = circles[m, 2] + radius_m
        if dx * dx + dy * dy < rr * rr:
            return True
    return False
