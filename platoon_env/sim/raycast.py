"""Exact 2-D laser ray casting on an occupancy grid: an angular sweep of the grid's wall segments.

Hand-written, numba-compiled; no library fits (see "Why hand-written" below).

What it computes
----------------
For each beam of one scan: the exact distance from the sensor to the first opaque cell *edge* the
beam enters (the answer of the cell-by-cell Amanatides-Woo traversal of
:func:`~platoon_env.sim.marcher.cast_rays_reference`, to rounding), then the nearest disc (robot
body, pedestrian) in front of that wall, in closed form. Beams that leave the grid or reach the maximum range read
``max_range_m`` with hit id -1.

Method
------
Per map, :func:`build_caster` extracts the boundary between opaque and free cells as axis-parallel
unit edges, merges collinear neighbours into maximal runs ("segments") and stores them in four
families by the side they face: horizontal edges with the opaque cell above (entered only by beams
going up) or below, vertical edges with the opaque cell to the right or left. Within a family the
segments are sorted by the grid line they lie on. The lab map (540 x 680 cells) has 990 segments.

Per scan, :func:`cast_scan`

1. picks per family the contiguous slice of segments that face the sensor and whose line is within
   range (two binary searches per family; a back face is never the first edge a beam enters);
2. computes each candidate's beam-index window from the angles of its two end points as seen from
   the sensor. For a uniform fan (the usual laser: beam ``k`` at ``a0 + k * step``, checked per call
   in O(beams)) that is O(1) per segment with a polynomial arctangent (error < 1e-5 rad; windows are
   widened by 1e-4 rad = 0.02 beams of 0.25 deg). Any other beam set gives every segment every beam
   (exact, slower). The pass is branch-free, so LLVM vectorises it;
3. sweeps each window: per beam an exact crossing test and distance, keeping the nearest (a
   vectorised loop of a few multiplies and compares per beam);
4. intersects the discs over each disc's window (tangent angles) with the reference's closed form.

In these indoor maps a beam meets ~5 front faces up to the end of its range, so a scan costs ~10 k
beam-segment tests (~15 us) where marching walks ~100-600 cells per beam (~110 us).

The sweep costs ~15 ns per candidate segment, marching ~105 ns per beam. On a ragged map (an
occupancy grid from SLAM with noisy wall boundaries: thousands of one-cell segments) the sweep would
be the slower one, so a scan with more than ``sweep_limit`` (default 6) candidates per beam is
marched instead, by :func:`~platoon_env.sim.marcher.cast_rays_reference` itself (same answers, bit
for bit). Spatial buckets visited near to far with per-beam-block occlusion culling were tried and
dropped: visiting a bucket (its window, an occlusion test) costs ~100 ns, more than the vectorised
window pass over all segments on the built-in maps (~4x slower there), and on ragged maps it only
drew level with marching.

Exactness
---------
In grid units (cells), with the sensor at ``g = (gx, gy)`` and the beam direction ``(c, s)``: the
reference traversal visits a 4-connected sequence of cells and, at a cell *corner* (next vertical
and next horizontal line at the same ``t``), steps in y first. So a beam crosses the horizontal line
``y = Y`` in column ``ceil(x) - 1`` if ``c > 0``, ``floor(x)`` if ``c <= 0`` (``x`` the crossing's
abscissa; at ``t = 0`` in the sensor's own column ``floor(gx)``), and the vertical line ``x = X`` in
row ``floor(y)`` if ``s >= 0``, ``ceil(y) - 1`` if ``s < 0``. A horizontal run ``[x0, x1]`` is
entered iff ``x`` is in ``(x0, x1]`` (``c > 0``) or ``[x0, x1)`` (``c <= 0``); a vertical run
``[y0, y1]`` iff ``y`` is in ``[y0, y1)`` (``s >= 0``) or ``(y0, y1]`` (``s < 0``). These tests
divide nothing: they compare the products ``P = (X - gx) * s`` and ``Q = (Y - gy) * c`` of the
corner ``(X, Y)`` at the run's end (``x > X`` on line ``Y`` iff ``sign(s) * (Q - P) > 0``; ``y > Y``
on line ``X`` iff ``sign(c) * (P - Q) > 0``). A horizontal and a vertical test meeting at one corner
evaluate the very same two floating-point products, so the crossings found always form one
consistent cell path: no beam slips between two diagonally touching opaque cells through rounding.
The range is ``(Y - gy) / s`` or ``(X - gx) / c`` (one rounding, where the reference accumulates
increments: the two agree to ~1e-13 m). As in the reference: a sensor in an opaque cell reads 0 on
every beam; a sensor outside the grid sees no walls (discs only); an edge entered at
``t >= max_range`` is no return; discs containing the sensor and the skipped disc are ignored; a
disc beats a wall only if strictly nearer.

Where the two casters can differ: a beam passing within rounding (~1e-15 cells) of a cell corner
where exactly one of the two cells it touches there is opaque. Each resolves that near-tie with its
own rounding (the sweep's two once-rounded products usually decide it as exact arithmetic on the
same inputs would; the reference's accumulated increments need not), and a 1e-9 m shift of the
sensor makes them agree. Continuous poses essentially never produce one; sensors placed exactly on
the cell lattice with headings at multiples of 45 deg did on 1.6e-5 of the beams. On *exact* ties
the sweep applies the corner rule exactly; the reference does too while it walks cell by cell, but
after a distance-transform jump it recomputes corner times with rounding and may break an exact tie
either way (so the tests check exact ties against the reference with jumps disabled).

Why hand-written
----------------
range_libc's fast methods (CDDT and its pruned variant, ray marching on a distance transform, a
giant lookup table) are approximate by design (angles and distances quantised into lanes and bins,
or a marching tolerance), are C++ behind Python bindings (not callable from numba, hence not from
``prange`` loops over many worlds) and know nothing of moving discs; f1tenth_gym's scan simulator
marches a distance transform to a tolerance (approximate too). None gives the exact cell-edge
distance the simulator's tests and golden traces rely on.

Interface (for the batched simulator)
-------------------------------------
``caster = build_caster(opaque, resolution_m, origin_xy_m)`` (``opaque``: ``(H, W)`` bool, True
where beams stop, row 0 the smallest y) returns a :class:`Caster` named tuple of C-contiguous arrays
and float scalars::

    opaque        (H, W)  uint8    1 where beams stop
    segments      (3, n)  float64  per segment: grid line, first and last coordinate [cells]
    family_start  (5,)    int64    family q is segments[:, family_start[q]:family_start[q + 1]]
    dist          (H, W)  uint8    distance field for the marcher (distance_field_of)
    sweep_limit   float            candidate segments per beam above which a scan is marched
    resolution_m  float            cell edge [m]
    origin_x_m    float            map-frame corner of cell (0, 0) [m]
    origin_y_m    float

and the kernels take it as their first argument::

    @njit(cache=True, nogil=True)
    cast_scan(caster, sx, sy, theta, cos_b, sin_b, max_range_m, circles, skip_circle, out_ranges, out_hit_ids)

(numba types a :class:`Caster` as a flat named tuple of arrays and numbers, so ``prange`` kernels
can take one as an argument). ``cast_scan`` allocates its scratch internally, touches no global
state and is safe in ``prange`` loops. :func:`cast_scans_fast` does one scan per sensor pose.
Build: ~25 ms for 540 x 680 cells (mostly the distance transform).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from platoon_env.maps.distance import distance_to_blocked_cells
from platoon_env.sim.marcher import cast_rays_reference

__all__ = ["Caster", "build_caster", "cast_scan", "cast_scans_fast", "distance_field_of",
           "fan_angle_error_rad", "SWEEP_LIMIT"]

TWO_PI = 2.0 * math.pi
_ATAN_ERR_RAD = 1e-4  # beam windows are widened by this: > error of _fan_angle (< 1e-5 rad)
_FAN_STEP_TOL = 1e-10  # uniform fan: |sin(step_k) - sin(step_0)| below this for every step k
_MAX_FAN_STEP_RAD = 0.5  # uniform-fan fast path only for steps in (1e-7, 0.5) rad ...
_FAN_GAP_RAD = 0.1  # ... and fans that leave at least this much of the circle uncovered
SWEEP_LIMIT = 6.0  # default Caster.sweep_limit: above ~7 candidate segments per beam marching is cheaper

# family index -> (segments lie on horizontal lines?, sign of the beam component that enters them)
# 0: horizontal, opaque cell above (row Y), entered by beams with s > 0
# 1: horizontal, opaque cell below (row Y - 1), entered by s < 0
# 2: vertical, opaque cell to the right (column X), entered by c > 0
# 3: vertical, opaque cell to the left (column X - 1), entered by c < 0


class Caster(NamedTuple):
    """Everything :func:`cast_scan` needs for one map (its first argument;
    :func:`~platoon_env.sim.marcher.cast_rays_reference` reads ``dist``, ``resolution_m``,
    ``origin_x_m`` and ``origin_y_m`` only).

    Attributes:
        opaque: ``(H, W)`` uint8, C-contiguous, 1 where beams stop (row 0 = smallest y).
        segments: ``(3, n)`` float64, C-contiguous: per boundary segment the grid line it lies on
            (``Y`` or ``X`` [cells], an integer in ``1..H-1`` / ``1..W-1``) and its first and last
            coordinate along that line (integers [cells], ``lo < hi``). Families are stored one
            after the other (see ``family_start``), each sorted by line.
        family_start: ``(5,)`` int64: family ``q`` is ``segments[:, family_start[q]:family_start[q+1]]``;
            families 0..3 are horizontal edges with the opaque cell above / below, vertical edges
            with the opaque cell right / left.
        dist: ``(H, W)`` uint8, C-contiguous: distance field of ``opaque`` for the marcher
            (:func:`distance_field_of`).
        sweep_limit: a scan is swept while it has at most ``sweep_limit`` candidate segments per beam
            (uniform fans; 16 * ``sweep_limit`` candidates in all for other beam sets), else
            marched. ``inf``: always sweep; 0: always march.
        resolution_m: cell edge length [m].
        origin_x_m: map-frame x [m] of the lower-left corner of cell (0, 0).
        origin_y_m: map-frame y [m] of that corner.
    """

    opaque: np.ndarray
    segments: np.ndarray
    family_start: np.ndarray
    dist: np.ndarray
    sweep_limit: float
    resolution_m: float
    origin_x_m: float
    origin_y_m: float


class _Fan(NamedTuple):
    """The beam fan as the window pass sees it: beam 0's world direction ``(c0, s0)``, the inverse
    fan step ``inv_step`` [1/rad] (0 for a beam set that is no uniform fan), the window margin
    ``eps_rad`` [rad], ``all_beams`` (every segment gets every beam) and the beam count ``nb``."""

    c0: float
    s0: float
    inv_step: float
    eps_rad: float
    all_beams: bool
    nb: int


def distance_field_of(opaque: np.ndarray) -> np.ndarray:
    """The marcher's view of an opaque grid: uint8 distance [whole cells, rounded down from the
    float32 Euclidean distance transform, capped at 255] from each cell centre to the nearest opaque
    cell centre; 0 exactly on opaque cells, at least 1 elsewhere (what
    :func:`platoon_env.sim.lidar.distance_field` returns for a map whose blocked cells are ``opaque``)."""
    op = np.asarray(opaque, dtype=bool)
    if op.any():
        edt = distance_to_blocked_cells(op).astype(np.float32)
    else:
        edt = np.full(op.shape, float(op.shape[0] + op.shape[1]), dtype=np.float32)
    d = np.floor(np.minimum(edt, 255.0)).astype(np.uint8)
    d[op] = 0
    d[~op & (d == 0)] = 1
    return np.ascontiguousarray(d)


def _runs(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Maximal runs of True along axis 1 of a 2-D bool array: ``(row, first, last + 1)``, row-major."""
    h, w = mask.shape
    padded = np.zeros((h, w + 2), dtype=np.int8)
    padded[:, 1:-1] = mask
    # row-major changes: each row (zero-padded at both ends) alternates a run's start and its end
    idx = np.flatnonzero(np.diff(padded, axis=1))
    starts, ends = idx[0::2], idx[1::2]
    return starts // (w + 1), starts % (w + 1), ends % (w + 1)


def build_caster(opaque: np.ndarray, resolution_m: float, origin_xy_m, sweep_limit: float = SWEEP_LIMIT,
                 dist: np.ndarray | None = None) -> Caster:
    """Extract and sort the boundary segments of ``opaque`` (``(H, W)`` bool, True where beams stop)
    and its distance field.

    Only the opaque grid matters (pass ``blocked & ~glass`` for laser-transparent obstacles). Edges
    on the outer border of the grid are dropped: a beam from inside never enters a cell through them,
    and a sensor outside the grid sees no walls. Takes ~25 ms for a 540 x 680 map (most of it the
    distance transform; pass ``dist`` = :func:`distance_field_of(opaque) <distance_field_of>` when it
    is already known, e.g. :func:`platoon_env.sim.lidar.distance_field` of a map whose blocked cells
    are ``opaque``, which reuses the map's cached distance transform).
    """
    op = np.asarray(opaque, dtype=bool)
    if op.ndim != 2 or op.shape[0] < 1 or op.shape[1] < 1:
        raise ValueError(f"opaque must be a non-empty 2-D array, got shape {op.shape}")
    masks = (
        op[1:, :] & ~op[:-1, :],  # line Y = i + 1: opaque above, free below
        op[:-1, :] & ~op[1:, :],  # opaque below, free above
        (op[:, 1:] & ~op[:, :-1]).T,  # line X = j + 1: opaque right, free left
        (op[:, :-1] & ~op[:, 1:]).T,  # opaque left, free right
    )
    parts = []
    for mask in masks:
        rows, first, end = _runs(mask)
        parts.append(np.stack([rows + 1.0, first.astype(np.float64), end.astype(np.float64)]))
    family_start = np.zeros(5, dtype=np.int64)
    family_start[1:] = np.cumsum([p.shape[1] for p in parts])
    return Caster(np.ascontiguousarray(op, dtype=np.uint8),
                  np.ascontiguousarray(np.concatenate(parts, axis=1), dtype=np.float64),
                  family_start, distance_field_of(op) if dist is None else np.ascontiguousarray(dist, dtype=np.uint8),
                  float(sweep_limit), float(resolution_m),
                  float(origin_xy_m[0]), float(origin_xy_m[1]))


@njit(cache=True, nogil=True)
def _fan_angle(px, py, c0, s0):
    """Angle [rad] in ``[0, 2 pi)`` of the vector ``(px, py)`` counter-clockwise from the unit vector
    ``(c0, s0)``, to < 1e-5 rad (odd polynomial arctangent on one octant, Abramowitz-Stegun 4.4.49
    style; branch-free so that loops over segments vectorise once LLVM inlines it)."""
    rx = px * c0 + py * s0
    ry = py * c0 - px * s0
    ax = abs(rx)
    ay = abs(ry)
    z = min(ax, ay) / max(ax, ay, 1e-300)
    z2 = z * z
    a = z * (0.9998660 + z2 * (-0.3302995 + z2 * (0.1801410 + z2 * (-0.0851330 + z2 * 0.0208351))))
    a = 0.5 * math.pi - a if ay > ax else a
    a = math.pi - a if rx < 0.0 else a
    return TWO_PI - a if ry < 0.0 else a


@njit(cache=True, nogil=True)
def fan_angle_error_rad(px, py, c0, s0):
    """|_fan_angle - exact angle| [rad] (for tests of the window margin)."""
    exact = math.atan2(py * c0 - px * s0, px * c0 + py * s0) % TWO_PI
    err = abs(_fan_angle(px, py, c0, s0) - exact)
    return min(err, TWO_PI - err)


@njit(cache=True, nogil=True, error_model="numpy")
def _windows(segments, n0, n1, g_perp, g_par, horizontal, sigma, fan, max_t2, win):
    """Beam-index windows ``win[0:2, n]`` (and a wrapped second window ``win[2:4, n]``, beams one
    turn further round) of the segments ``n0 <= n < n1`` of one family, ``[k0, k1)``; empty windows
    for back faces and segments out of range. Angles are measured from beam 0 of the :class:`_Fan`
    ``fan``."""
    c0, s0, inv_step, eps_rad, all_beams, nb = fan
    start_hi = horizontal == (sigma > 0.0)  # which end point is met first counter-clockwise
    n_turn = TWO_PI * inv_step
    for n in range(np.uint64(n0), np.uint64(n1)):
        d_perp = segments[0, n] - g_perp
        a0 = segments[1, n] - g_par
        a1 = segments[2, n] - g_par
        d_par = max(a0, -a1, 0.0)
        front = (sigma * d_perp > 0.0) | ((sigma < 0.0) & (d_perp == 0.0))
        ok = front & (d_par * d_par + d_perp * d_perp < max_t2)
        a_first = a1 if start_hi else a0
        a_last = a0 if start_hi else a1
        if horizontal:
            u0 = _fan_angle(a_first, d_perp, c0, s0)
            u1 = _fan_angle(a_last, d_perp, c0, s0)
        else:
            u0 = _fan_angle(d_perp, a_first, c0, s0)
            u1 = _fan_angle(d_perp, a_last, c0, s0)
        u1 = u1 + TWO_PI if u1 < u0 else u1
        every = all_beams | (d_perp == 0.0)  # sensor on the segment's line: test all beams
        f0 = 0.0 if every else (u0 - eps_rad) * inv_step
        f1 = nb if every else (u1 + eps_rad) * inv_step + 1.0
        f1 = f1 if ok else -1.0
        f1_turn = f1 - n_turn if ok & ~every else -1.0
        win[0, n] = int(max(f0, 0.0))
        win[1, n] = int(min(max(f1, 0.0), nb))
        win[2, n] = int(max(f0 - n_turn, 0.0))
        win[3, n] = int(min(max(f1_turn, 0.0), nb))


@njit(cache=True, nogil=True, error_model="numpy")
def _sweep(across, along, inv_across, best, k0, k1, d_perp, a0, a1, sigma, lam):
    """Beams ``k0 <= k < k1`` against one segment; ``best[k]`` [cells] keeps the nearest crossing.

    For a horizontal segment ``across = s`` (the beam component across its line), ``along = c``,
    ``lam = -1``; for a vertical one ``across = c``, ``along = s``, ``lam = +1``. ``d_perp`` is the
    line's offset from the sensor, ``a0 < a1`` the segment's ends relative to the sensor, ``sigma``
    the sign of ``across`` that enters it. The crossing lies strictly inside ``(a0, a1)`` iff
    ``a0 * across < d_perp * along < a1 * across`` (times sigma); at an end point the corner tie
    rule of the module docstring decides.
    """
    sd = sigma * d_perp
    sa0 = sigma * a0
    sa1 = sigma * a1
    at_start = (d_perp == 0.0) & (lam < 0.0)  # horizontal line through the sensor: column floor(gx)
    for k in range(np.uint64(k0), np.uint64(k1)):
        ac = across[k]
        al = along[k]
        q = sd * al
        p0 = sa0 * ac
        p1 = sa1 * ac
        t = d_perp * inv_across[k]
        tie_lo = (lam * al >= 0.0) | at_start  # end point a0 belongs to the segment (else a1 does)
        hit = ((q > p0) | ((q == p0) & tie_lo)) & ((q < p1) | ((q == p1) & ~tie_lo)) & (sigma * ac > 0.0)
        bk = best[k]
        best[k] = t if hit & (t < bk) else bk


@njit(cache=True, nogil=True)
def _fan_step(cos_b, sin_b):
    """Step [rad] of a uniform counter-clockwise beam fan, or 0.0 if the beams are not one."""
    nb = cos_b.shape[0]
    if nb < 2:
        return 0.0
    cr0 = cos_b[0] * sin_b[1] - sin_b[0] * cos_b[1]
    step = math.atan2(cr0, cos_b[0] * cos_b[1] + sin_b[0] * sin_b[1])
    n_bad = 0
    for k in range(nb - 1):  # an integer count (not a float max) so that LLVM vectorises the loop
        cr = cos_b[k] * sin_b[k + 1] - sin_b[k] * cos_b[k + 1]
        dt = cos_b[k] * cos_b[k + 1] + sin_b[k] * sin_b[k + 1]
        n_bad += not (abs(cr - cr0) <= _FAN_STEP_TOL and dt > 0.0)
    ok = n_bad == 0 and 1e-7 < step < _MAX_FAN_STEP_RAD and step * (nb - 1) < TWO_PI - _FAN_GAP_RAD
    return step if ok else 0.0


@njit(cache=True, nogil=True)
def _first_above(values, lo, hi, x, strict):
    """First index ``n`` in ``[lo, hi)`` with ``values[n] > x`` (``strict``) or ``>= x``, ``values`` sorted."""
    while lo < hi:
        mid = (lo + hi) >> 1
        v = values[mid]
        if v > x or (not strict and v == x):
            hi = mid
        else:
            lo = mid + 1
    return lo


@njit(cache=True, nogil=True)
def _front_slices(segments, family_start, gx, gy, max_t, slices):
    """Per family ``q`` the slice ``slices[q, 0] <= n < slices[q, 1]`` of segments whose line faces
    the sensor within ``max_t`` [cells] (lines are sorted: two binary searches); returns their count."""
    n_cand = 0
    lines = segments[0]
    for q in range(4):
        g_perp = gy if q < 2 else gx
        f0 = family_start[q]
        f1 = family_start[q + 1]
        if q == 0 or q == 2:  # entered going up / right: g_perp < line < g_perp + max_t
            slices[q, 0] = _first_above(lines, f0, f1, g_perp, True)
            slices[q, 1] = _first_above(lines, f0, f1, g_perp + max_t, True)
        else:  # g_perp - max_t < line <= g_perp
            slices[q, 0] = _first_above(lines, f0, f1, g_perp - max_t, False)
            slices[q, 1] = _first_above(lines, f0, f1, g_perp, True)
        n_cand += slices[q, 1] - slices[q, 0]
    return n_cand


@njit(cache=True, nogil=True, error_model="numpy")
def _walls(opaque, segments, slices, gx, gy, max_t, beams, step, eps_rad):
    """Nearest wall crossing [cells] per beam into ``beams[4]`` (initialised to ``max_t``) from the
    candidate segments ``slices`` (:func:`_front_slices`). ``beams`` rows: c, s, 1/c, 1/s, best."""
    nb = beams.shape[1]
    h, w = opaque.shape
    # float comparisons before any int(): a sensor far outside the grid (or a NaN) must never
    # become an index (int() of a float beyond int64 is undefined and wraps negative)
    if not (max_t > 0.0 and 0.0 <= gx < w and 0.0 <= gy < h):
        return  # no range, or the sensor is outside the grid: no walls
    best = beams[4]
    if opaque[int(gy), int(gx)] != 0:
        best[:] = 0.0
        return
    inv_step = 1.0 / step if step > 0.0 else 0.0
    n_seg = segments.shape[1]
    win = np.empty((4, n_seg), dtype=np.int64)
    live = np.empty(n_seg, dtype=np.int64)
    fan = _Fan(beams[0, 0], beams[1, 0], inv_step, eps_rad, step == 0.0, nb)
    for q in range(4):
        horizontal = q < 2
        sigma = 1.0 if q == 0 or q == 2 else -1.0
        if horizontal:
            g_perp, g_par, across, along, inv_across, lam = gy, gx, beams[1], beams[0], beams[3], -1.0
        else:
            g_perp, g_par, across, along, inv_across, lam = gx, gy, beams[0], beams[1], beams[2], 1.0
        n0 = slices[q, 0]
        n1 = slices[q, 1]
        _windows(segments, n0, n1, g_perp, g_par, horizontal, sigma, fan, max_t * max_t, win)
        n_live = 0
        for n in range(n0, n1):  # compact the non-empty windows (branch-free)
            live[n_live] = n
            n_live += win[1, n] > win[0, n] or win[3, n] > win[2, n]
        for i in range(n_live):
            n = live[i]
            d_perp = segments[0, n] - g_perp
            a0 = segments[1, n] - g_par
            a1 = segments[2, n] - g_par
            _sweep(across, along, inv_across, best, win[0, n], win[1, n], d_perp, a0, a1, sigma, lam)
            if win[3, n] > win[2, n]:
                _sweep(across, along, inv_across, best, win[2, n], win[3, n], d_perp, a0, a1, sigma, lam)


@njit(cache=True, nogil=True)
def _discs(sx, sy, beams, step, eps_rad, circles, skip_circle, ranges, hit_ids):
    """Nearest disc in front of ``ranges`` [m] per beam (same closed form as the reference caster),
    testing only the beams within each disc's tangent angles (all beams if ``step`` is 0)."""
    nb = beams.shape[1]
    inv_step = 1.0 / step if step > 0.0 else 0.0
    c0 = beams[0, 0] if nb > 0 else 1.0
    s0 = beams[1, 0] if nb > 0 else 0.0
    for m in range(circles.shape[0]):
        if m == skip_circle:
            continue
        dx = circles[m, 0] - sx
        dy = circles[m, 1] - sy
        rad = circles[m, 2]
        cc = dx * dx + dy * dy - rad * rad
        if cc <= 0.0:
            continue  # the sensor is inside that disc: it cannot see it
        mid = _fan_angle(dx, dy, c0, s0)
        half = math.asin(min(rad / math.sqrt(dx * dx + dy * dy), 1.0))
        for turn in range(-1, 2):
            if step > 0.0:
                u0 = mid - half - turn * TWO_PI - eps_rad
                u1 = mid + half - turn * TWO_PI + eps_rad
                k0 = int(max(u0 * inv_step, 0.0))
                k1 = int(min(max(u1 * inv_step + 1.0, 0.0), nb))
            elif turn == 0:
                k0 = 0
                k1 = nb
            else:
                continue
            for k in range(k0, k1):
                b = dx * beams[0, k] + dy * beams[1, k]
                disc = b * b - cc
                if disc < 0.0 or b <= 0.0:
                    continue
                tc = b - math.sqrt(disc)
                if tc < ranges[k]:
                    ranges[k] = tc
                    hit_ids[k] = m


@njit(cache=True, nogil=True, error_model="numpy")
def cast_scan(caster, sx, sy, theta, cos_b, sin_b, max_range_m, circles, skip_circle, out_ranges, out_hit_ids):
    """One exact laser scan.

    Args:
        caster: the map's :class:`Caster`.
        sx, sy: sensor position [m] in the map frame.
        theta: sensor heading [rad].
        cos_b, sin_b: ``(B,)`` float64 beam directions in the sensor frame (unit vectors). A uniform
            counter-clockwise fan takes the fast path; any other beam set is exact but slower.
        max_range_m: maximum range [m].
        circles: ``(m, 3)`` float64 rows ``(cx, cy, radius)`` [m] (robot bodies, pedestrians).
        skip_circle: index of a circle to ignore (the sensor's own body) or -1.
        out_ranges: ``(B,)`` float64, written: range [m], ``max_range_m`` for no return.
        out_hit_ids: ``(B,)`` int64, written: index of the circle hit, -1 for a wall or nothing.

    A scan with more than ``caster.sweep_limit`` candidate segments per beam (a ragged map) is cast by
    :func:`~platoon_env.sim.marcher.cast_rays_reference` instead, which is then cheaper; the answers
    are the same.
    """
    nb = cos_b.shape[0]
    if nb == 0:
        return
    resolution_m = caster.resolution_m
    segments = caster.segments
    ct = math.cos(theta)
    st = math.sin(theta)
    max_t = max_range_m / resolution_m
    beams = np.empty((5, nb))  # rows: c, s, 1/c, 1/s, nearest wall [cells]
    for k in range(nb):  # the world-frame beam directions exactly as the reference caster rotates them
        ck = ct * cos_b[k] - st * sin_b[k]
        sk = st * cos_b[k] + ct * sin_b[k]
        beams[0, k] = ck
        beams[1, k] = sk
        beams[2, k] = 1.0 / ck
        beams[3, k] = 1.0 / sk
        beams[4, k] = max_t
    step = _fan_step(cos_b, sin_b)
    gx = (sx - caster.origin_x_m) / resolution_m
    gy = (sy - caster.origin_y_m) / resolution_m
    slices = np.empty((4, 2), dtype=np.int64)
    n_cand = _front_slices(segments, caster.family_start, gx, gy, max_t, slices)
    if n_cand > caster.sweep_limit * (nb if step > 0.0 else 16.0):  # ragged map: marching is cheaper
        cast_rays_reference(caster, sx, sy, beams[0], beams[1], max_range_m, circles, skip_circle, out_ranges,
                            out_hit_ids)
        return
    eps_rad = _ATAN_ERR_RAD + 2.0 * _FAN_STEP_TOL * nb  # arctangent error + fan non-uniformity
    _walls(caster.opaque, segments, slices, gx, gy, max_t, beams, step, eps_rad)
    for k in range(nb):
        out_ranges[k] = min(beams[4, k], max_t) * resolution_m
        out_hit_ids[k] = -1
    _discs(sx, sy, beams, step, eps_rad, circles, skip_circle, out_ranges, out_hit_ids)
    for k in range(nb):
        out_ranges[k] = min(out_ranges[k], max_range_m)


@njit(cache=True, nogil=True)
def cast_scans_fast(caster, sensors, cos_b, sin_b, max_range_m, circles, out_ranges, out_hit_ids):
    """One scan per sensor pose ``sensors[n] = (x, y, theta)`` into ``out_ranges[n]``,
    ``out_hit_ids[n]`` (``(N, B)``); sensor ``n`` ignores circle ``n`` (its own body), as
    :func:`platoon_env.sim.lidar.cast_scans` does."""
    for n in range(sensors.shape[0]):
        cast_scan(caster, sensors[n, 0], sensors[n, 1], sensors[n, 2], cos_b, sin_b, max_range_m, circles, n,
                  out_ranges[n], out_hit_ids[n])
