"""Random corridor-loop maps (indoor-floor look-alikes of the paper's lab) for training diversity.

:func:`generate_map` draws a random rectilinear loop (the boundary of a random polyomino on a coarse
grid of random cell sizes), carves a corridor of random width centred on it, fills the space inside
and outside the loop with rooms (random partition walls, doors, furniture) and dresses both corridor
walls with cabinets, pillars, boxes, alcoves and doors at irregular 2–4 m spacing, so that laser scan
matching along a corridor stays well constrained. The loop is the leader route. The clearance of the
route (every cell centre within ``clearance_m`` of the route, also with corners filleted at
``fillet_radius_m``, is free) is verified; a failing draw is retried with the same generator, so
the result depends only on the generator state: same seed, identical map and route. The floor's
shape parameters (size, resolution, corridor width, clearance, ...) are a :class:`FloorPlan`.

:func:`random_wall_features` is the wall dresser shared with the built-in maps.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from platoon_env.config._validate import ConfigError, finite, non_negative, positive, positive_int
from platoon_env.maps.draw import (
    MapBuilder,
    WallFeature,
    dress_walls,
    polyline_length,
    route_clearance_m,
    route_edges,
    wall_span,
)
from platoon_env.maps.grid import OccupancyMap

__all__ = ["FloorPlan", "generate_map", "random_wall_features", "loop_polygon"]

Uniform = Callable[[float, float], float]  # uniform(lo, hi) -> a draw in [lo, hi)

_SAFETY_M = 0.02  # [m] extra margin on the protrusion budget


def max_protrusion_m(half_width_m: float, clearance_m: float, resolution_m: float) -> float:
    """Deepest wall feature [m] that keeps ``clearance_m`` from the centreline after rasterisation
    (one cell of rounding plus the ``res/√2`` bound of :func:`route_clearance_m`)."""
    return half_width_m - clearance_m - resolution_m * (1.0 + 1.0 / math.sqrt(2.0)) - _SAFETY_M


def random_wall_features(edge: int, side: int, s_start_m: float, s_end_m: float, uniform: Uniform, *,
                         max_protrusion_m: float, wall_thickness_m: float = 0.2,
                         spacing_m: tuple[float, float] = (2.0, 4.0),
                         door_width_m: tuple[float, float] = (0.9, 1.2)) -> list[WallFeature]:
    """Irregularly spaced features on one corridor wall ``s ∈ [s_start_m, s_end_m]`` [m] of ``edge``.

    Consecutive feature starts are ``spacing_m`` apart (uniform, [m]); kinds: door 25 %, cabinet 22 %,
    pillar 18 %, recess (closed door) 12 %, alcove 12 %, box 11 %. Solid features protrude
    ``≤ max_protrusion_m`` [m] (none if that is below 5 cm). ``uniform`` supplies every random draw.
    """
    out: list[WallFeature] = []
    solid_ok = max_protrusion_m >= 0.05
    s = s_start_m + uniform(0.2, 1.6)
    while True:
        u = uniform(0.0, 1.0)
        if u < 0.25:
            kind, length, depth = "door", uniform(*door_width_m), wall_thickness_m + 0.06
        elif u < 0.47 and solid_ok:
            kind, length, depth = "cabinet", uniform(0.5, 2.0), uniform(0.6, 1.0) * max_protrusion_m
        elif u < 0.65 and solid_ok:
            kind, length, depth = "pillar", uniform(0.3, 0.5), uniform(0.7, 1.0) * max_protrusion_m
        elif u < 0.77:
            kind, length, depth = "recess", uniform(0.9, 1.1), 0.1
        elif u < 0.89:
            kind, length, depth = "alcove", uniform(0.8, 1.6), uniform(0.4, 0.9)
        else:
            kind, length, depth = ("box", uniform(0.4, 0.7), max_protrusion_m) if solid_ok else (
                "recess", 1.0, 0.1)
        if s + length > s_end_m - 0.1:
            return out
        out.append(WallFeature(edge, side, kind, s, length, depth))
        s += max(length + 0.3, uniform(*spacing_m))


def loop_wall_features(points: np.ndarray, closed: bool, half_width_m: float, uniform: Uniform,
                       **kwargs) -> list[WallFeature]:
    """:func:`random_wall_features` on both walls of every edge of a rectilinear route."""
    a, _ = route_edges(points, closed)
    out: list[WallFeature] = []
    for e in range(len(a)):
        for side in (1, -1):
            s0, s1 = wall_span(points, closed, e, side, half_width_m)
            out += random_wall_features(e, side, s0, s1, uniform, **kwargs)
    return out


# ---------------------------------------------------------------------------------- loop shape
def _region_ok(region: np.ndarray) -> bool:
    """A non-empty cell region with a simple boundary: 4-connected, no holes, no corner pinches."""
    if not region.any():
        return False
    four = ndimage.generate_binary_structure(2, 1)
    if ndimage.label(region, four)[1] != 1:
        return False
    pad = np.pad(region, 1)
    if ndimage.label(~pad, four)[1] != 1:
        return False
    a, b, c, d = pad[:-1, :-1], pad[:-1, 1:], pad[1:, :-1], pad[1:, 1:]
    return not ((a & d & ~b & ~c) | (b & c & ~a & ~d)).any()


def loop_polygon(region: np.ndarray, xs_m: np.ndarray, ys_m: np.ndarray) -> np.ndarray:
    """Counter-clockwise boundary vertices ``(V, 2)`` [m] of a simple cell region.

    ``region[i, j]`` is cell row i (y) column j (x), spanning ``[xs_m[j], xs_m[j+1]] × [ys_m[i], ys_m[i+1]]``.
    Collinear boundary points are merged. (Loops run over the boundary of a handful of coarse cells.)
    """
    cells = [(int(i), int(j)) for i, j in np.argwhere(region)]
    # Counter-clockwise cell edges; an edge shared by two cells appears in both directions and cancels.
    directed = set()
    for i, j in cells:
        ring = [(j, i), (j + 1, i), (j + 1, i + 1), (j, i + 1)]
        for k in range(4):
            directed.add((ring[k], ring[(k + 1) % 4]))
    boundary = {p: q for p, q in directed if (q, p) not in directed}
    start = min(boundary)
    loop = [start]
    nxt = boundary[start]
    while nxt != start:
        loop.append(nxt)
        nxt = boundary[nxt]
    pts = np.array(loop)
    prev, nxt_ = np.roll(pts, 1, axis=0), np.roll(pts, -1, axis=0)
    d1, d2 = pts - prev, nxt_ - pts
    corner = (d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]) != 0
    pts = pts[corner]
    return np.stack([xs_m[pts[:, 0]], ys_m[pts[:, 1]]], axis=1).astype(float)


def _cuts(rng: np.random.Generator, lo_m: float, hi_m: float, min_cell_m: float) -> np.ndarray | None:
    """Grid lines ``lo = c0 < c1 < … < cn = hi`` [m] with every cell at least ``min_cell_m`` wide."""
    span = hi_m - lo_m
    n_max = int(span // min_cell_m)
    if n_max < 1:
        return None
    n = int(rng.integers(max(1, n_max - 1), n_max + 1))
    widths = min_cell_m + rng.dirichlet(np.ones(n)) * (span - n * min_cell_m)
    return lo_m + np.concatenate([[0.0], np.cumsum(widths)])


def _random_region(rng: np.random.Generator, shape: tuple[int, int]) -> np.ndarray:
    """Remove a few random boundary cells from a full grid, keeping the boundary simple."""
    region = np.ones(shape, dtype=bool)
    n_remove = int(rng.integers(0, region.size // 2 + 1)) if region.size > 1 else 0
    for _ in range(3 * n_remove):
        if n_remove == 0:
            break
        pad = np.pad(region, 1)
        outside_nb = (~pad[:-2, 1:-1] | ~pad[2:, 1:-1] | ~pad[1:-1, :-2] | ~pad[1:-1, 2:]) & region
        cand = np.argwhere(outside_nb)
        i, j = cand[int(rng.integers(len(cand)))]
        trial = region.copy()
        trial[i, j] = False
        if _region_ok(trial):
            region = trial
            n_remove -= 1
    return region


def _rotate_to_longest(points: np.ndarray) -> np.ndarray:
    a, b = route_edges(points, True)
    k = int(np.argmax(np.hypot(*(b - a).T)))
    return np.roll(points, -k, axis=0)


# ---------------------------------------------------------------------------------- generator
def _check_range(owner: str, name: str, value, lo_min: float) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ConfigError(f"{owner}.{name} must be a (min, max) pair, got {value!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi or lo < lo_min:
        raise ConfigError(f"{owner}.{name} must satisfy {lo_min:g} <= min <= max, got {value!r}")
    return lo, hi


@dataclass(frozen=True)
class FloorPlan:
    """The shape parameters of :func:`generate_map`'s random floors (validated at construction).

    Attributes:
        size_m: map extent ``(width, height)`` [m]; the origin is ``(0, 0)``.
        resolution_m: cell edge [m].
        corridor_width_m: range of the (per-map) corridor width [m]; the minimum must exceed
            ``2 · (clearance_m + resolution_m)``.
        wall_thickness_m: thickness of corridor walls and partitions [m].
        outer_room_depth_m: range of the depth [m] of the room band between the corridor's outer wall
            and the map edge, drawn per side (a quarter of the sides get no rooms; bands are at least
            1.2 m deep).
        feature_spacing_m: range of the spacing [m] between wall features along a wall.
        furniture_per_100m2: furniture items per 100 m² of map.
        min_loop_length_m: shortest accepted loop [m].
        min_first_straight_m: shortest accepted first edge [m] (the route starts at the longest edge,
            where the platoon lines up).
        clearance_m: required free radius [m] around the route, plain and filleted.
        fillet_radius_m: corner radius [m] of the filleted route that must keep ``clearance_m``.
        max_attempts: draws before giving up.
    """

    size_m: tuple[float, float] = (30.0, 22.0)
    resolution_m: float = 0.05
    corridor_width_m: tuple[float, float] = (3.5, 4.5)
    wall_thickness_m: float = 0.2
    outer_room_depth_m: tuple[float, float] = (0.0, 3.5)
    feature_spacing_m: tuple[float, float] = (2.0, 4.0)
    furniture_per_100m2: float = 2.5
    min_loop_length_m: float = 40.0
    min_first_straight_m: float = 10.0
    clearance_m: float = 1.5
    fillet_radius_m: float = 2.0
    max_attempts: int = 50

    def __post_init__(self) -> None:
        owner = "FloorPlan"
        try:
            width, height = (float(v) for v in self.size_m)
        except (TypeError, ValueError):
            raise ConfigError(f"{owner}.size_m must be a (width, height) pair, got {self.size_m!r}") from None
        size = (positive(owner, "size_m", width), positive(owner, "size_m", height))
        res = positive(owner, "resolution_m", self.resolution_m)
        clear = positive(owner, "clearance_m", self.clearance_m)
        checked = dict(
            size_m=size, resolution_m=res, clearance_m=clear,
            wall_thickness_m=positive(owner, "wall_thickness_m", self.wall_thickness_m),
            fillet_radius_m=positive(owner, "fillet_radius_m", self.fillet_radius_m),
            corridor_width_m=_check_range(owner, "corridor_width_m", self.corridor_width_m,
                                          2.0 * (clear + res) + 1e-9),
            outer_room_depth_m=_check_range(owner, "outer_room_depth_m", self.outer_room_depth_m, 0.0),
            feature_spacing_m=_check_range(owner, "feature_spacing_m", self.feature_spacing_m, 0.3),
            furniture_per_100m2=non_negative(owner, "furniture_per_100m2", self.furniture_per_100m2),
            min_loop_length_m=finite(owner, "min_loop_length_m", self.min_loop_length_m),
            min_first_straight_m=finite(owner, "min_first_straight_m", self.min_first_straight_m),
            max_attempts=positive_int(owner, "max_attempts", self.max_attempts))
        for name, value in checked.items():
            object.__setattr__(self, name, value)


def generate_map(rng: np.random.Generator, plan: FloorPlan = FloorPlan(),
                 name: str = "procedural") -> tuple[OccupancyMap, np.ndarray, bool]:
    """A random corridor-loop floor of the shape ``plan`` and its centreline route.

    Args:
        rng: the only source of randomness (global ``np.random`` is never used).
        plan: the floor's shape parameters (:class:`FloorPlan`).
        name: the map's name.

    Returns:
        ``(occ_map, route, closed)``: the map, the ``(N, 2)`` counter-clockwise corner waypoints [m]
        (first edge = the longest straight, first point not repeated) and ``closed = True``.
    """
    if not isinstance(rng, np.random.Generator):
        raise ConfigError(f"generate_map.rng must be a numpy.random.Generator, got {type(rng).__name__}")
    if not isinstance(plan, FloorPlan):
        raise ConfigError(f"generate_map.plan must be a FloorPlan, got {type(plan).__name__}")
    sx, sy = plan.size_m
    t = plan.wall_thickness_m
    r_fillet = plan.fillet_radius_m
    w_lo, w_hi = plan.corridor_width_m
    d_lo, d_hi = plan.outer_room_depth_m
    for _ in range(plan.max_attempts):
        w = float(rng.uniform(w_lo, w_hi))
        h = w / 2.0
        min_cell = max(w + 2.0 * t + 1.5, 2.0 * r_fillet + 1.0)
        # per side (left, right, bottom, top): no outer rooms (1 in 4) or a band of rooms >= 1.2 m deep
        depths = [0.0 if rng.random() < 0.25 or d_hi < 1.2 else float(rng.uniform(max(d_lo, 1.2), d_hi))
                  for _ in range(4)]
        margins = [h + t + d for d in depths]
        xs = _cuts(rng, margins[0], sx - margins[1], min_cell)
        ys = _cuts(rng, margins[2], sy - margins[3], min_cell)
        if xs is None or ys is None:
            continue
        region = _random_region(rng, (len(ys) - 1, len(xs) - 1))
        route = _rotate_to_longest(loop_polygon(region, xs, ys))
        first = float(np.hypot(*(route[1] - route[0])))
        if polyline_length(route, True) < plan.min_loop_length_m or first < plan.min_first_straight_m:
            continue
        occ = _draw(rng, plan, route, region, xs, ys, h, name)
        clear_m = plan.clearance_m
        ok = (route_clearance_m(occ, route, True) >= clear_m
              and route_clearance_m(occ, route, True, fillet_radius_m=r_fillet) >= clear_m)
        if ok:
            return occ, route, True
    raise ConfigError(f"generate_map could not draw a valid map in max_attempts={plan.max_attempts} attempts "
                      f"for size_m={plan.size_m!r}, corridor_width_m={plan.corridor_width_m!r}")


def _draw(rng: np.random.Generator, plan: FloorPlan, route: np.ndarray, region: np.ndarray, xs: np.ndarray,
          ys: np.ndarray, h: float, name: str) -> OccupancyMap:
    """The floor of one draw: the loop ``route`` of the coarse cells ``region`` (grid lines ``xs``,
    ``ys`` [m]), a corridor of half-width ``h`` [m] on it, rooms, furniture and wall features."""
    sx, sy = plan.size_m
    res, t = plan.resolution_m, plan.wall_thickness_m
    b = MapBuilder(sx, sy, res)
    a_pts, b_pts = route_edges(route, True)

    def corridor_mask(half: float) -> np.ndarray:
        m = np.zeros(b.shape, dtype=bool)
        for p, q in zip(a_pts, b_pts, strict=True):
            lo, hi = np.minimum(p, q) - half, np.maximum(p, q) + half
            m |= b.rect_mask(lo[0], lo[1], hi[0], hi[1])
        return m

    inside = np.zeros(b.shape, dtype=bool)
    for i, j in np.argwhere(region):
        inside |= b.rect_mask(xs[j], ys[i], xs[j + 1], ys[i + 1])
    corridor, walled = corridor_mask(h), corridor_mask(h + t)
    rooms = ~walled & b.rect_mask(t, t, sx - t, sy - t)
    b.apply_mask(rooms, clear=True)  # inside and outside the loop
    uniform = lambda lo, hi: float(rng.uniform(lo, hi))  # noqa: E731
    # Partition walls perpendicular to the corridor, reaching a random depth into the rooms.
    for e, (p, q) in enumerate(zip(a_pts, b_pts, strict=True)):
        for side in (1, -1):
            s0, s1 = wall_span(route, True, e, side, h)
            s = s0 + uniform(1.5, 4.0)
            while s < s1 - 1.5:
                # mostly room-deep partitions, some running through the whole block
                depth = uniform(3.0, 5.0) if uniform(0.0, 1.0) < 0.75 else 12.0
                b.oriented_rect(p, q, s, s + t, side * h, side * (h + depth))
                s += uniform(2.5, 6.5)
    b.apply_mask(corridor, clear=True)
    # Furniture, kept 0.8 m off the corridor walls.
    n_items = int(rng.poisson(plan.furniture_per_100m2 * sx * sy / 100.0))
    centres = rng.uniform((0.0, 0.0), (sx, sy), size=(n_items, 2))
    sizes = rng.uniform((0.4, 0.4), (1.6, 1.0), size=(n_items, 2))
    turn = rng.random(n_items) < 0.5
    sizes[turn] = sizes[turn][:, ::-1]
    keep_mask = rooms & ~corridor_mask(h + t + 0.8)
    rc = np.clip(np.floor(centres / res).astype(int)[:, ::-1], 0, np.array(b.shape) - 1)
    keep = keep_mask[rc[:, 0], rc[:, 1]]
    for c, wh in zip(centres[keep], sizes[keep], strict=True):
        b.fill_rect(c[0] - wh[0] / 2, c[1] - wh[1] / 2, c[0] + wh[0] / 2, c[1] + wh[1] / 2)
    # Wall features (doors, alcoves, cabinets, pillars, boxes).
    features = loop_wall_features(route, True, h, uniform, wall_thickness_m=t, spacing_m=plan.feature_spacing_m,
                                  max_protrusion_m=max_protrusion_m(h, plan.clearance_m, res))
    dress_walls(b, route, True, h, features)
    return b.build(name)
