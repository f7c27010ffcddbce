"""Author occupancy maps from geometry, and measure routes against them.

:class:`MapBuilder` is a small vectorised rasteriser: the grid starts *solid* (every cell occupied)
and shapes either carve free space (``clear=True``) or add obstacles back. A cell belongs to a shape
when its *centre* lies inside it. Every operation evaluates a numpy mask over the cell centres of the
shape's bounding window only (no Python loop over cells), so authoring a map of a few hundred
shapes takes milliseconds. :meth:`MapBuilder.build` forces a solid frame around the grid edge, so
everything outside the drawn free space is solid and no beam leaves the map.

Route helpers (a route is an ``(N, 2)`` polyline of waypoints [m], ``closed`` when the last waypoint
connects back to the first):

* :func:`polyline_length` — length [m];
* :func:`sample_route` — dense samples of the route with every corner replaced by a circular arc;
* :func:`route_clearance_m` — lower bound of the distance from the route to the nearest blocked cell;
* :func:`dress_walls` / :class:`WallFeature` — cabinets, pillars, doors, alcoves along corridor walls,
  placed in the frame of a route edge (shared by the built-in and the procedural maps).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import NamedTuple

import numpy as np

from platoon_env.config._validate import ConfigError, finite, positive
from platoon_env.maps.grid import OccupancyMap
from platoon_env.util.geometry import fillet_points

__all__ = [
    "MapBuilder",
    "WallFeature",
    "dress_walls",
    "sample_route",
    "polyline_length",
    "route_clearance_m",
    "route_edges",
    "wall_span",
]

_EPS = 1e-9


def _point(owner: str, name: str, value) -> tuple[float, float]:
    try:
        x, y = value
    except (TypeError, ValueError):
        raise ConfigError(f"{owner}.{name} must be an (x, y) pair [m], got {value!r}") from None
    x = float(x) if isinstance(x, (np.floating, np.integer)) else x
    y = float(y) if isinstance(y, (np.floating, np.integer)) else y
    return finite(owner, f"{name}[0]", x), finite(owner, f"{name}[1]", y)


class MapBuilder:
    """Rasterise rectangles, segments, circles and polygons into a solid grid.

    Args:
        width_m, height_m: grid extent [m]; rounded to whole cells.
        resolution_m: cell edge [m].
        origin_xy_m: map-frame position [m] of the lower-left corner of cell ``(0, 0)``.

    The grid starts fully occupied. ``clear=True`` carves free space, the default fills obstacles.
    Row 0 is the bottom (smallest y), as in :class:`~platoon_env.maps.grid.OccupancyMap`.
    """

    def __init__(self, width_m: float, height_m: float, resolution_m: float = 0.05,
                 origin_xy_m: tuple[float, float] = (0.0, 0.0)) -> None:
        positive("MapBuilder", "width_m", width_m)
        positive("MapBuilder", "height_m", height_m)
        self.resolution_m = positive("MapBuilder", "resolution_m", resolution_m)
        self.origin_xy_m = _point("MapBuilder", "origin_xy_m", origin_xy_m)
        w = max(1, int(round(width_m / self.resolution_m)))
        h = max(1, int(round(height_m / self.resolution_m)))
        self._occ = np.ones((h, w), dtype=bool)  # True = occupied

    # ------------------------------------------------------------------ grid access
    @property
    def shape(self) -> tuple[int, int]:
        return self._occ.shape

    @property
    def occupied(self) -> np.ndarray:
        """A read-only view of the current grid (``(H, W)`` bool, row 0 = bottom)."""
        v = self._occ.view()
        v.setflags(write=False)
        return v

    def cell_centres(self) -> tuple[np.ndarray, np.ndarray]:
        """``(X, Y)`` [m]: the x of every column centre ``(W,)`` and the y of every row centre ``(H,)``."""
        h, w = self.shape
        ox, oy = self.origin_xy_m
        r = self.resolution_m
        return ox + (np.arange(w) + 0.5) * r, oy + (np.arange(h) + 0.5) * r

    def _index_range(self, lo_m: float, hi_m: float, origin_m: float, n: int) -> tuple[int, int]:
        """Indices ``[a, b)`` of the cells whose centre c satisfies ``lo <= c < hi``."""
        r = self.resolution_m
        a = math.ceil((lo_m - origin_m) / r - 0.5 - _EPS)
        b = math.ceil((hi_m - origin_m) / r - 0.5 - _EPS)
        return min(max(a, 0), n), min(max(b, 0), n)

    def _window(self, xmin: float, ymin: float, xmax: float, ymax: float):
        """Row/column slices and centre coordinates of the cells with centre in the box."""
        h, w = self.shape
        ox, oy = self.origin_xy_m
        c0, c1 = self._index_range(xmin, xmax, ox, w)
        r0, r1 = self._index_range(ymin, ymax, oy, h)
        r = self.resolution_m
        xs = ox + (np.arange(c0, c1) + 0.5) * r
        ys = oy + (np.arange(r0, r1) + 0.5) * r
        return slice(r0, r1), slice(c0, c1), xs[None, :], ys[:, None]

    def _apply(self, rows: slice, cols: slice, mask, clear: bool) -> None:
        if clear:
            self._occ[rows, cols] &= ~mask
        else:
            self._occ[rows, cols] |= mask

    # ------------------------------------------------------------------ shapes
    def fill_rect(self, xmin: float, ymin: float, xmax: float, ymax: float, *, clear: bool = False) -> None:
        """Occupy (or with ``clear`` free) the axis-aligned box ``[xmin, xmax) × [ymin, ymax)`` [m]."""
        if xmax < xmin or ymax < ymin:
            raise ConfigError(f"MapBuilder rect must have xmin <= xmax and ymin <= ymax, got "
                              f"({xmin!r}, {ymin!r}, {xmax!r}, {ymax!r})")
        rows, cols, _, _ = self._window(xmin, ymin, xmax, ymax)
        self._occ[rows, cols] = not clear

    def clear_rect(self, xmin: float, ymin: float, xmax: float, ymax: float) -> None:
        """Free the axis-aligned box ``[xmin, xmax) × [ymin, ymax)`` [m]."""
        self.fill_rect(xmin, ymin, xmax, ymax, clear=True)

    def circle(self, center, radius_m: float, *, clear: bool = False) -> None:
        """Occupy (or free) the disc of ``radius_m`` [m] around ``center`` [m]."""
        cx, cy = _point("MapBuilder.circle", "center", center)
        rad = positive("MapBuilder.circle", "radius_m", radius_m)
        rows, cols, xs, ys = self._window(cx - rad, cy - rad, cx + rad, cy + rad)
        self._apply(rows, cols, (xs - cx) ** 2 + (ys - cy) ** 2 <= rad * rad, clear)

    def wall(self, p0, p1, thickness_m: float, *, clear: bool = False) -> None:
        """A straight wall from ``p0`` to ``p1`` [m] of ``thickness_m`` [m] with square caps (it extends
        ``thickness_m / 2`` beyond both end points, so walls meeting at a corner join cleanly)."""
        a = np.array(_point("MapBuilder.wall", "p0", p0))
        b = np.array(_point("MapBuilder.wall", "p1", p1))
        half = positive("MapBuilder.wall", "thickness_m", thickness_m) / 2.0
        length = float(np.hypot(*(b - a)))
        if length < _EPS:
            self.fill_rect(a[0] - half, a[1] - half, a[0] + half, a[1] + half, clear=clear)
            return
        self.oriented_rect(a, b, -half, length + half, -half, half, clear=clear)

    def oriented_rect(self, a, b, s0: float, s1: float, off0: float, off1: float, *,
                      clear: bool = False) -> None:
        """A rectangle in the frame of the segment ``a → b`` [m]: along-track ``s ∈ [s0, s1]`` [m]
        measured from ``a``, lateral offset ``∈ [off0, off1]`` [m], positive to the left."""
        a = np.asarray(a, dtype=float)
        d = np.asarray(b, dtype=float) - a
        length = float(np.hypot(*d))
        if length < _EPS:
            raise ConfigError(f"MapBuilder.oriented_rect needs a != b, got a={a.tolist()}")
        d = d / length
        n = np.array([-d[1], d[0]])
        s0, s1 = min(s0, s1), max(s0, s1)
        off0, off1 = min(off0, off1), max(off0, off1)
        if abs(d[0]) < _EPS or abs(d[1]) < _EPS:  # axis-aligned: exact box, no mask needed
            corners = np.array([a + d * s + n * o for s in (s0, s1) for o in (off0, off1)])
            lo, hi = corners.min(axis=0), corners.max(axis=0)
            self.fill_rect(lo[0], lo[1], hi[0], hi[1], clear=clear)
            return
        corners = np.array([a + d * s0 + n * off0, a + d * s1 + n * off0,
                            a + d * s1 + n * off1, a + d * s0 + n * off1])
        lo, hi = corners.min(axis=0), corners.max(axis=0)
        rows, cols, xs, ys = self._window(lo[0], lo[1], hi[0], hi[1])
        s = (xs - a[0]) * d[0] + (ys - a[1]) * d[1]
        o = (xs - a[0]) * n[0] + (ys - a[1]) * n[1]
        self._apply(rows, cols, (s >= s0) & (s <= s1) & (o >= off0) & (o <= off1), clear)

    def polygon(self, vertices, *, clear: bool = False) -> None:
        """Occupy (or free) a simple polygon ``(V, 2)`` [m] (even–odd rule on cell centres; the loop
        runs over the V edges, each evaluated on the whole window at once)."""
        v = np.asarray(vertices, dtype=float)
        if v.ndim != 2 or v.shape[1] != 2 or v.shape[0] < 3 or not np.isfinite(v).all():
            raise ConfigError(f"MapBuilder.polygon vertices must be a finite (V>=3, 2) array, got shape "
                              f"{v.shape}")
        lo, hi = v.min(axis=0), v.max(axis=0)
        rows, cols, xs, ys = self._window(lo[0], lo[1], hi[0], hi[1])
        inside = np.zeros((ys.shape[0], xs.shape[1]), dtype=bool)
        for (x0, y0), (x1, y1) in zip(v, np.roll(v, -1, axis=0), strict=True):
            if y0 == y1:
                continue
            crosses = (ys >= min(y0, y1)) & (ys < max(y0, y1))
            x_at = x0 + (ys - y0) * (x1 - x0) / (y1 - y0)
            inside ^= crosses & (xs < x_at)
        self._apply(rows, cols, inside, clear)

    def polyline(self, points, width_m: float, *, closed: bool = False, clear: bool = True) -> None:
        """Carve (default) or fill a band of ``width_m`` [m] around a polyline: every cell centre within
        ``width_m / 2`` of it (round joins and caps)."""
        p = np.asarray(points, dtype=float)
        half = positive("MapBuilder.polyline", "width_m", width_m) / 2.0
        starts, ends = route_edges(p, closed)
        for a, b in zip(starts, ends, strict=True):
            lo, hi = np.minimum(a, b) - half, np.maximum(a, b) + half
            rows, cols, xs, ys = self._window(lo[0], lo[1], hi[0], hi[1])
            d = b - a
            ll = float(d @ d)
            if ll < _EPS:
                t = np.zeros_like(xs * ys)
            else:
                t = np.clip(((xs - a[0]) * d[0] + (ys - a[1]) * d[1]) / ll, 0.0, 1.0)
            dist2 = (xs - a[0] - t * d[0]) ** 2 + (ys - a[1] - t * d[1]) ** 2
            self._apply(rows, cols, dist2 <= half * half, clear)

    def apply_mask(self, mask: np.ndarray, *, clear: bool = False) -> None:
        """Occupy (or free) every cell where the full-grid bool ``mask`` is True."""
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != self.shape:
            raise ConfigError(f"MapBuilder.apply_mask mask must have shape {self.shape}, got {mask.shape}")
        self._apply(slice(None), slice(None), mask, clear)

    def rect_mask(self, xmin: float, ymin: float, xmax: float, ymax: float) -> np.ndarray:
        """A full-grid bool mask of the cells with centre in ``[xmin, xmax) × [ymin, ymax)`` [m]."""
        out = np.zeros(self.shape, dtype=bool)
        rows, cols, _, _ = self._window(xmin, ymin, xmax, ymax)
        out[rows, cols] = True
        return out

    def build(self, name: str = "", *, border_cells: int = 1) -> OccupancyMap:
        """The finished :class:`OccupancyMap` (a copy); ``border_cells`` of solid frame are forced
        around the grid edge so no free cell touches the outside."""
        occ = self._occ.copy()
        if border_cells > 0:
            k = border_cells
            occ[:k, :] = occ[-k:, :] = True
            occ[:, :k] = occ[:, -k:] = True
        return OccupancyMap(occ, self.resolution_m, self.origin_xy_m, None, name)


# ---------------------------------------------------------------------------------- routes
def _route_array(points, owner: str = "route") -> np.ndarray:
    p = np.asarray(points, dtype=float)
    if p.ndim != 2 or p.shape[1] != 2 or p.shape[0] < 2 or not np.isfinite(p).all():
        raise ConfigError(f"{owner} must be a finite (N>=2, 2) array of waypoints [m], got shape {p.shape}")
    return p


def route_edges(points, closed: bool) -> tuple[np.ndarray, np.ndarray]:
    """Start and end points ``(E, 2)`` of the route's edges (``E = N`` if closed, else ``N - 1``)."""
    p = _route_array(points)
    return (p, np.roll(p, -1, axis=0)) if closed else (p[:-1], p[1:])


def polyline_length(points, closed: bool) -> float:
    """Length [m] of the route polyline (including the closing edge when ``closed``)."""
    a, b = route_edges(points, closed)
    return float(np.hypot(*(b - a).T).sum())


def sample_route(points, closed: bool, radius_m: float = 0.0, step_m: float = 0.05) -> np.ndarray:
    """Dense samples ``(M, 2)`` [m], at most about ``step_m`` apart, of the route with every corner
    replaced by a tangent circular arc of ``radius_m`` [m] (reduced where two corners would overlap:
    the tangent length is at most half of each adjacent edge). ``radius_m = 0`` samples the plain
    polyline. The geometry is the leader's: :func:`platoon_env.util.geometry.fillet_points`."""
    p = _route_array(points)
    positive("sample_route", "step_m", step_m)
    if radius_m < 0 or not math.isfinite(radius_m):
        raise ConfigError(f"sample_route.radius_m must be a finite number >= 0, got {radius_m!r}")
    x, y, _ = fillet_points(p, radius_m, step_m, closed)
    return np.column_stack([x, y])


def route_clearance_m(occ_map: OccupancyMap, points, closed: bool, *, fillet_radius_m: float = 0.0,
                      step_m: float | None = None) -> float:
    """A lower bound [m] of the distance from the (optionally filleted) route to the nearest blocked
    cell centre: ``min`` over route samples of ``EDT(cell) · res − res/√2`` (the sample may sit
    anywhere in its cell). Samples outside the grid give 0. Every cell whose centre lies closer to the
    route than the returned value is free."""
    step = occ_map.resolution_m / 2.0 if step_m is None else step_m
    samples = sample_route(points, closed, fillet_radius_m, step)
    rc = occ_map.world_to_cell(samples)
    h, w = occ_map.shape
    inside = (rc[:, 0] >= 0) & (rc[:, 0] < h) & (rc[:, 1] >= 0) & (rc[:, 1] < w)
    if not inside.all():
        return 0.0
    edt = occ_map.free_distance_cells[rc[:, 0], rc[:, 1]].astype(float)
    if (edt <= 0).any():
        return 0.0
    return max(0.0, float(edt.min()) * occ_map.resolution_m - occ_map.resolution_m / math.sqrt(2.0))


# ---------------------------------------------------------------------------------- wall dressing
class WallFeature(NamedTuple):
    """A feature on a corridor wall, in the frame of route edge ``edge`` (``a → b``).

    Attributes:
        edge: route edge index (edge i runs from waypoint i to waypoint i+1).
        side: +1 the wall left of the direction of travel, -1 the right wall.
        kind: ``"cabinet"`` / ``"pillar"`` (solid, flush on the wall, protruding ``depth_m`` into the
            corridor), ``"box"`` (solid, ``BOX_GAP_M`` off the wall, reaching ``depth_m`` from it),
            ``"alcove"`` / ``"recess"`` (a cut ``depth_m`` deep into the wall), ``"door"`` (a cut
            through the wall; ``depth_m`` must reach the room behind).
        s_m: along-edge start [m] measured from waypoint ``edge``.
        length_m: along-edge length [m].
        depth_m: protrusion into the corridor (solid kinds) or depth of the cut (cuts) [m].
    """

    edge: int
    side: int
    kind: str
    s_m: float
    length_m: float
    depth_m: float


BOX_GAP_M = 0.1  # [m] gap between a free-standing box and its wall
SOLID_KINDS = ("cabinet", "pillar", "box")
CUT_KINDS = ("alcove", "recess", "door")


def dress_walls(builder: MapBuilder, points, closed: bool, half_width_m: float,
                features: Iterable[WallFeature]) -> None:
    """Draw ``features`` on the walls of a corridor of half-width ``half_width_m`` [m] centred on the
    route. Solid features reach at most ``depth_m`` into the corridor, i.e. the clearance from the
    route centreline is ``half_width_m - depth_m`` there."""
    a, b = route_edges(points, closed)
    for f in features:
        if f.kind not in SOLID_KINDS + CUT_KINDS:
            raise ConfigError(f"WallFeature.kind must be one of {SOLID_KINDS + CUT_KINDS}, got {f.kind!r}")
        if f.side not in (1, -1):
            raise ConfigError(f"WallFeature.side must be +1 or -1, got {f.side!r}")
        pa, pb = a[f.edge], b[f.edge]
        s0, s1 = f.s_m, f.s_m + f.length_m
        h = half_width_m
        if f.kind in SOLID_KINDS:
            inner = h - f.depth_m
            outer = h - BOX_GAP_M if f.kind == "box" else h + 0.01
            builder.oriented_rect(pa, pb, s0, s1, f.side * inner, f.side * outer)
        else:
            builder.oriented_rect(pa, pb, s0, s1, f.side * (h - 0.01), f.side * (h + f.depth_m), clear=True)


def wall_span(points: Sequence, closed: bool, edge: int, side: int,
              half_width_m: float) -> tuple[float, float]:
    """Along-edge interval ``(s_start, s_end)`` [m] of the straight wall on ``side`` of ``edge`` of a
    rectilinear corridor loop of half-width ``half_width_m``: the wall on the inside of a turn ends
    ``half_width_m`` before the corner, the outside wall runs ``half_width_m`` past it."""
    p = _route_array(points)
    a, b = route_edges(p, closed)
    n_e = len(a)
    d = b[edge] - a[edge]
    length = float(np.hypot(*d))

    def turn_sign(v_edge_in: int, v_edge_out: int) -> float:
        di, do = b[v_edge_in] - a[v_edge_in], b[v_edge_out] - a[v_edge_out]
        return float(np.sign(di[0] * do[1] - di[1] * do[0]))

    start, end = 0.0, length  # open ends and straight-through vertices
    if closed or edge > 0:
        t = side * turn_sign((edge - 1) % n_e, edge)  # > 0: this wall is on the inside of the turn
        start = half_width_m if t > 0 else (-half_width_m if t < 0 else 0.0)
    if closed or edge < n_e - 1:
        t = side * turn_sign(edge, (edge + 1) % n_e)
        end = length - half_width_m if t > 0 else (length + half_width_m if t < 0 else length)
    return start, end
