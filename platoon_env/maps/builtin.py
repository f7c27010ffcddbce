"""Built-in indoor maps (0.05 m cells), each with named leader routes.

* ``"lab"`` — the floor of the paper's experiment: a 4 m wide corridor loop (centreline 74 m) around
  a central block of offices, with rooms, open and closed doors, alcoves, pillars, cabinets and a few
  boxes along both walls at irregular 1–3 m spacing (no two stretches of corridor look alike), and
  two large lab rooms in the north-east. Route ``"default"``: the centreline loop, starting with a
  22 m straight (the south corridor) where the platoon lines up.
* ``"corridor"`` — a 54 m long, 3.8 m wide straight corridor with rooms, a lift lobby, doors and
  alcoves; route ``"default"``: the 50 m centreline, open.
* ``"office"`` — an office floor: a 3.6 m wide hallway ring with a cross hallway, an open-plan
  office, meeting rooms and offices. Routes: ``"default"`` (outer ring, 76 m), ``"west"`` and
  ``"east"`` (the two half rings through the cross hallway, 52 m each).

Every route is an ``(N, 2)`` polyline of corner waypoints [m]; consumers fillet the corners. Each
point within 1.5 m of a route — also of the route filleted with a 2 m radius — is free (checked in
the tests), and the corridors are wide enough for followers offset ±1 m.

The maps are deterministic: the features of ``corridor`` and ``office`` come from a fixed-seed
integer hash (SplitMix64), not from numpy's generators whose streams may change between versions.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import cache

import numpy as np

from platoon_env.config._validate import ConfigError
from platoon_env.maps.draw import MapBuilder, WallFeature, dress_walls
from platoon_env.maps.grid import OccupancyMap
from platoon_env.maps.procedural import loop_wall_features, max_protrusion_m, random_wall_features

__all__ = ["BUILTIN_MAPS", "builtin_map", "builtin_route", "builtin_routes"]

RESOLUTION_M = 0.05  # [m] cell edge of every built-in map
WALL_M = 0.2  # [m] wall thickness
CLEARANCE_M = 1.5  # [m] guaranteed free radius around every route


class _SplitMix:
    """A tiny, version-proof deterministic uniform source (SplitMix64)."""

    def __init__(self, seed: int) -> None:
        self._state = seed & 0xFFFFFFFFFFFFFFFF

    def __call__(self, lo: float, hi: float) -> float:
        self._state = (self._state + 0x9E3779B97F4A7C15) & 0xFFFFFFFFFFFFFFFF
        z = self._state
        z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & 0xFFFFFFFFFFFFFFFF
        z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & 0xFFFFFFFFFFFFFFFF
        z ^= z >> 31
        return lo + (hi - lo) * ((z >> 11) / float(1 << 53))


def _corridor(b: MapBuilder, points: np.ndarray, closed: bool, half_m: float, ends_m: float = 0.0) -> None:
    """Carve the axis-aligned corridor of half-width ``half_m`` around each route edge (square corners);
    open routes extend ``ends_m`` beyond their end points."""
    pts = np.asarray(points, dtype=float)
    ends = np.roll(pts, -1, axis=0) if closed else pts[1:]
    for p, q in zip(pts[:len(ends)], ends, strict=True):
        lo, hi = np.minimum(p, q) - half_m, np.maximum(p, q) + half_m
        if not closed:  # along the edge: extend by ends_m instead of half_m
            axis = 0 if abs(q[0] - p[0]) > abs(q[1] - p[1]) else 1
            lo[axis] += half_m - ends_m
            hi[axis] -= half_m - ends_m
        b.clear_rect(lo[0], lo[1], hi[0], hi[1])


def _furnish(b: MapBuilder, room: tuple[float, float, float, float], u: Callable[[float, float], float],
             inset_m: float = 0.45) -> None:
    """Carve a room and put desks, shelves and round tables in it (about one per 6 m²)."""
    x0, y0, x1, y1 = room
    b.clear_rect(x0, y0, x1, y1)
    ix0, iy0, ix1, iy1 = x0 + inset_m, y0 + inset_m, x1 - inset_m, y1 - inset_m
    if ix1 - ix0 < 0.6 or iy1 - iy0 < 0.6:
        return
    n = max(1, int((x1 - x0) * (y1 - y0) / 6.0))
    for _ in range(n):
        if u(0.0, 1.0) < 0.25:
            r = u(0.25, 0.5)
            if ix1 - ix0 > 2 * r and iy1 - iy0 > 2 * r:
                b.circle((u(ix0 + r, ix1 - r), u(iy0 + r, iy1 - r)), r)
            continue
        w, h = min(u(0.5, 1.8), ix1 - ix0), min(u(0.4, 0.9), iy1 - iy0)
        if u(0.0, 1.0) < 0.5 and h <= ix1 - ix0 and w <= iy1 - iy0:
            w, h = h, w
        cx, cy = u(ix0 + w / 2, ix1 - w / 2), u(iy0 + h / 2, iy1 - h / 2)
        b.fill_rect(cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2)


# ---------------------------------------------------------------------------------- lab
_LAB_ROUTE = np.array([[6.0, 6.0], [28.0, 6.0], [28.0, 16.0], [18.0, 16.0], [18.0, 21.0], [6.0, 21.0]])
_LAB_HALF_M = 2.0  # 4 m corridors

# Rooms (xmin, ymin, xmax, ymax) [m]; 0.2 m walls between them and along the corridor.
_LAB_ROOMS = (
    # south band (below the south corridor, y < 4)
    (4.2, 0.2, 8.4, 3.8), (8.6, 0.2, 11.6, 3.8), (11.8, 0.2, 16.9, 3.8), (18.3, 0.2, 22.5, 3.8),
    (22.7, 0.2, 24.9, 3.8), (25.1, 0.2, 29.8, 3.8),
    # east band (x > 30)
    (30.2, 4.2, 33.8, 8.9), (30.2, 9.1, 33.8, 11.0), (30.2, 12.2, 33.8, 17.8),
    # the two lab rooms in the north-east (outside the jog of the loop)
    (20.2, 18.2, 25.6, 26.8), (25.8, 18.2, 33.8, 26.8),
    # north band (y > 23)
    (4.2, 23.2, 9.0, 26.8), (9.2, 23.2, 13.5, 26.8), (13.7, 23.2, 19.8, 26.8),
    # west band (x < 4); 14.0–15.6 is a solid stair core with an alcove
    (0.2, 4.2, 3.8, 9.5), (0.2, 9.7, 3.8, 14.0), (0.2, 15.6, 3.8, 18.6), (0.2, 18.8, 3.8, 22.8),
    # central block, south row (doors onto the south corridor); 19.8–21.2 is a solid duct
    (8.2, 8.2, 11.5, 10.9), (11.7, 8.2, 15.0, 10.9), (15.2, 8.2, 19.8, 10.9), (21.2, 8.2, 22.4, 10.9),
    (22.6, 8.2, 25.8, 10.9),
    # central block, north row and the upper-left wing
    (16.2, 11.1, 20.3, 13.8), (20.5, 11.1, 25.8, 13.8), (8.2, 11.1, 11.9, 18.8), (12.1, 11.1, 15.8, 14.9),
    (12.1, 15.1, 15.8, 18.8),
)


def _lab_features() -> list[WallFeature]:
    """Hand-placed wall features: per (edge, side) a list of (kind, s_start [m], length [m], depth [m])."""
    door, rec = ("door", 1.0, WALL_M + 0.06), ("recess", 1.0, 0.1)
    spec: dict[tuple[int, int], list[tuple]] = {
        # south corridor, inner (north) wall y = 8; rooms at s 2.2-5.5, 5.7-9, 9.2-13.8, 15.2-16.4, 16.6-19.8
        (0, 1): [("cabinet", 2.6, 0.8, 0.30), ("door", 4.1, *door[1:]), ("pillar", 5.4, 0.4, 0.25),
                 ("recess", 6.5, *rec[1:]), ("cabinet", 8.1, 0.6, 0.35), ("door", 10.2, *door[1:]),
                 ("cabinet", 11.9, 1.5, 0.35), ("alcove", 14.0, 1.0, 0.7), ("door", 15.35, 0.9, door[2]),
                 ("box", 17.0, 0.5, 0.38), ("recess", 18.4, *rec[1:])],
        # south corridor, outer (south) wall y = 4
        (0, -1): [("door", -1.2, *door[1:]), ("cabinet", 0.6, 1.4, 0.35), ("pillar", 2.4, 0.4, 0.30),
                  ("door", 3.3, *door[1:]), ("cabinet", 4.9, 0.6, 0.30), ("recess", 7.0, *rec[1:]),
                  ("box", 8.6, 0.6, 0.38), ("door", 9.6, *door[1:]), ("alcove", 11.1, 1.0, 0.8),
                  ("pillar", 12.6, 0.5, 0.30), ("cabinet", 14.0, 2.0, 0.35), ("door", 17.2, *door[1:]),
                  ("pillar", 18.85, 0.4, 0.30), ("cabinet", 20.1, 0.9, 0.30), ("door", 22.2, *door[1:])],
        # east corridor, inner wall x = 26
        (1, 1): [("door", 2.7, *door[1:]), ("pillar", 4.8, 0.4, 0.25), ("cabinet", 5.6, 0.7, 0.30),
                 ("recess", 6.6, *rec[1:])],
        # east corridor, outer wall x = 30
        (1, -1): [("cabinet", -1.5, 1.2, 0.35), ("door", 0.4, *door[1:]), ("pillar", 2.8, 0.4, 0.30),
                  ("recess", 3.7, *rec[1:]), ("alcove", 5.1, 1.0, 0.8), ("door", 7.0, *door[1:]),
                  ("cabinet", 8.6, 1.8, 0.35), ("pillar", 10.9, 0.4, 0.30)],
        # mid-north corridor (westbound), inner (south) wall y = 14
        (2, 1): [("cabinet", 2.5, 1.1, 0.30), ("door", 4.4, *door[1:]), ("pillar", 7.45, 0.4, 0.25),
                 ("cabinet", 8.3, 0.6, 0.35), ("door", 9.5, *door[1:]), ("box", 11.0, 0.5, 0.30)],
        # mid-north corridor, outer (north) wall y = 18: the lab rooms
        (2, -1): [("door", -1.3, *door[1:]), ("pillar", 0.9, 0.4, 0.30), ("cabinet", 2.9, 2.0, 0.35),
                  ("door", 5.6, *door[1:])],
        # jog (northbound), west wall x = 16
        (3, 1): [("pillar", -1.2, 0.4, 0.25), ("door", 0.3, *door[1:]), ("cabinet", 1.9, 0.7, 0.30)],
        # jog, east wall x = 20: lab room A
        (3, -1): [("cabinet", 2.4, 0.9, 0.35), ("door", 4.0, *door[1:]), ("box", 5.6, 0.6, 0.38)],
        # north corridor (westbound), inner (south) wall y = 19
        (4, 1): [("recess", 2.8, *rec[1:]), ("cabinet", 4.3, 1.3, 0.35), ("pillar", 5.85, 0.4, 0.25),
                 ("door", 7.0, *door[1:]), ("cabinet", 8.6, 0.8, 0.30)],
        # north corridor, outer (north) wall y = 23
        (4, -1): [("door", -1.0, *door[1:]), ("cabinet", 0.9, 1.6, 0.35), ("pillar", 4.3, 0.4, 0.30),
                  ("recess", 5.4, *rec[1:]), ("box", 7.2, 0.5, 0.38), ("door", 9.8, *door[1:]),
                  ("cabinet", 11.6, 1.2, 0.30)],
        # west corridor (southbound), inner (east) wall x = 8
        (5, 1): [("cabinet", 2.5, 0.7, 0.30), ("door", 3.9, *door[1:]), ("cabinet", 6.0, 2.2, 0.35),
                 ("pillar", 9.85, 0.4, 0.25), ("recess", 11.0, *rec[1:])],
        # west corridor, outer (west) wall x = 4
        (5, -1): [("pillar", -0.5, 0.4, 0.30), ("door", 0.8, *door[1:]), ("cabinet", 2.9, 1.0, 0.35),
                  ("door", 4.1, *door[1:]), ("alcove", 5.7, 1.0, 0.9), ("cabinet", 7.6, 1.5, 0.30),
                  ("recess", 9.8, *rec[1:]), ("pillar", 11.3, 0.4, 0.30), ("door", 12.6, *door[1:]),
                  ("cabinet", 14.3, 1.8, 0.35)],
    }
    return [WallFeature(e, side, kind, s, length, depth)
            for (e, side), items in spec.items() for kind, s, length, depth in items]


def _build_lab() -> OccupancyMap:
    b = MapBuilder(34.0, 27.0, RESOLUTION_M)
    _corridor(b, _LAB_ROUTE, True, _LAB_HALF_M)
    u = _SplitMix(0x1AB)
    for room in _LAB_ROOMS:
        _furnish(b, room, u)
    # Lab benches along the walls of the two large lab rooms, and a pillar row in room B.
    for x0, y0, x1, y1 in ((20.8, 25.6, 25.0, 26.2), (26.4, 21.0, 27.0, 25.8), (29.0, 19.4, 33.2, 20.0)):
        b.fill_rect(x0, y0, x1, y1)
    for c in ((28.6, 23.2), (31.4, 23.2)):
        b.fill_rect(c[0] - 0.2, c[1] - 0.2, c[0] + 0.2, c[1] + 0.2)
    dress_walls(b, _LAB_ROUTE, True, _LAB_HALF_M, _lab_features())
    return b.build("lab")


# ---------------------------------------------------------------------------------- corridor
_CORRIDOR_ROUTE = np.array([[3.0, 6.0], [53.0, 6.0]])
_CORRIDOR_HALF_M = 1.9  # 3.8 m wide


def _build_corridor() -> OccupancyMap:
    b = MapBuilder(56.0, 12.0, RESOLUTION_M)
    _corridor(b, _CORRIDOR_ROUTE, False, _CORRIDOR_HALF_M, ends_m=2.0)  # x ∈ [1, 55]
    u = _SplitMix(0xC0)
    south = ((1.0, 5.5), (5.7, 9.0), (9.2, 14.6), (14.8, 17.3), (20.1, 25.0), (25.2, 28.4), (28.6, 34.5),
             (34.7, 37.0), (37.2, 42.9), (44.5, 49.0), (49.2, 55.0))  # solid cores at 17.3-20.1, 42.9-44.5
    north = ((1.0, 4.3), (4.5, 10.2), (10.4, 13.1), (13.3, 18.8), (19.0, 26.5), (26.7, 31.0), (32.4, 38.1),
             (38.3, 41.6), (41.8, 47.7), (47.9, 51.0), (51.2, 55.0))  # solid core at 31.0-32.4
    for x0, x1 in south:
        _furnish(b, (x0, 0.2, x1, 3.9), u)
    for x0, x1 in north:
        if (x0, x1) == (19.0, 26.5):  # lift lobby: a 3 m wide opening, pillars, lift doors at the back
            b.clear_rect(x0, 8.1, x1, 11.8)
            b.clear_rect(21.2, 7.8, 24.2, 8.2)
            for px in (20.2, 25.0):
                b.fill_rect(px, 9.6, px + 0.4, 10.0)
            for lx in (19.8, 22.1, 24.4):
                b.clear_rect(lx, 11.75, lx + 1.2, 11.9)
            continue
        _furnish(b, (x0, 8.1, x1, 11.8), u)
    half = _CORRIDOR_HALF_M
    budget = max_protrusion_m(half, CLEARANCE_M, RESOLUTION_M)
    feats = []
    for side in (1, -1):
        feats += random_wall_features(0, side, -1.5, 51.5, u, max_protrusion_m=budget,
                                      wall_thickness_m=WALL_M)
    # keep the lobby opening clear of cabinets (s = x - 3)
    feats = [f for f in feats if not (f.side == 1 and f.s_m + f.length_m > 17.6 and f.s_m < 21.8)]
    dress_walls(b, _CORRIDOR_ROUTE, False, half, feats)
    # end walls: a door at the west end, a window niche at the east end
    b.clear_rect(0.75, 5.4, 1.05, 6.5)
    b.clear_rect(54.95, 5.0, 55.3, 7.2)
    return b.build("corridor")


# ---------------------------------------------------------------------------------- office
_OFFICE_HALF_M = 1.8  # 3.6 m hallways
_OFFICE_ROUTES = {
    "default": np.array([[5.0, 5.0], [29.0, 5.0], [29.0, 19.0], [5.0, 19.0]]),
    "west": np.array([[5.0, 5.0], [17.0, 5.0], [17.0, 19.0], [5.0, 19.0]]),
    "east": np.array([[17.0, 5.0], [29.0, 5.0], [29.0, 19.0], [17.0, 19.0]]),
}
_OFFICE_CROSS = np.array([[17.0, 5.0], [17.0, 19.0]])


def _build_office() -> OccupancyMap:
    b = MapBuilder(34.0, 24.0, RESOLUTION_M)
    ring, h = _OFFICE_ROUTES["default"], _OFFICE_HALF_M
    _corridor(b, ring, True, h)
    _corridor(b, _OFFICE_CROSS, False, h)
    u = _SplitMix(0x0FF1CE)
    # outer bands: offices and meeting rooms; an entrance lobby south of the cross hallway
    for x0, x1 in ((0.2, 7.4), (7.6, 11.0), (11.2, 15.0), (19.0, 22.7), (22.9, 26.1), (26.3, 33.8)):
        _furnish(b, (x0, 0.2, x1, 3.0), u)
    b.clear_rect(15.2, 0.2, 18.8, 3.0)
    b.clear_rect(15.9, 2.9, 18.1, 3.3)  # lobby opening
    b.clear_rect(16.2, 0.1, 17.8, 0.25)  # entrance door niche
    for x0, x1 in ((0.2, 5.1), (5.3, 9.9), (10.1, 15.0), (15.2, 18.8), (19.0, 23.4), (23.6, 28.2),
                   (28.4, 33.8)):
        _furnish(b, (x0, 21.0, x1, 23.8), u)
    for y0, y1 in ((3.2, 8.1), (8.3, 12.6), (12.8, 16.0), (16.2, 20.8)):
        _furnish(b, (0.2, y0, 3.0, y1), u)
    for y0, y1 in ((3.2, 6.9), (7.1, 11.5), (11.7, 15.2), (15.4, 20.8)):
        _furnish(b, (31.0, y0, 33.8, y1), u)
    # west block: open-plan office with desk clusters and a glass-walled meeting room
    b.clear_rect(7.0, 7.0, 15.0, 17.0)
    for cx in (8.9, 12.3):
        for cy in (8.9, 12.1):
            b.fill_rect(cx - 0.8, cy - 0.7, cx + 0.8, cy + 0.7)
            b.fill_rect(cx - 0.05, cy - 0.9, cx + 0.05, cy + 0.9)
    b.fill_rect(7.0, 14.2, 11.2, 14.35)  # meeting room wall with a gap (door)
    b.fill_rect(11.2, 14.2, 11.35, 15.2)
    b.fill_rect(11.2, 16.1, 11.35, 17.0)
    b.circle((9.1, 15.6), 0.6)
    b.fill_rect(13.6, 15.2, 14.6, 16.4)
    # east block: six offices
    for x0, x1 in ((19.0, 21.6), (21.8, 24.3), (24.5, 27.0)):
        for y0, y1 in ((7.0, 11.9), (12.1, 17.0)):
            _furnish(b, (x0, y0, x1, y1), u)
    budget = max_protrusion_m(h, CLEARANCE_M, RESOLUTION_M)
    ring_feats = loop_wall_features(ring, True, h, u, max_protrusion_m=budget, wall_thickness_m=WALL_M)
    # nothing on the inner walls across the mouths of the cross hallway (s = 10.1 ... 13.9 on edges 0, 2)
    ring_feats = [f for f in ring_feats
                  if not (f.edge in (0, 2) and f.side == 1 and f.s_m + f.length_m > 10.0 and f.s_m < 14.0)]
    dress_walls(b, ring, True, h, ring_feats)
    cross: list[WallFeature] = []
    for side in (1, -1):  # the cross hallway's walls run between the two T-junctions
        cross += random_wall_features(0, side, 2.0 + 0.2, 12.0 - 0.2, u, max_protrusion_m=budget,
                                      wall_thickness_m=WALL_M)
    dress_walls(b, _OFFICE_CROSS, False, h, cross)
    # open-plan block: two wide openings onto the west and the cross hallway
    b.clear_rect(6.7, 10.0, 7.1, 12.0)
    b.clear_rect(14.9, 8.0, 15.3, 10.0)
    return b.build("office")


# ---------------------------------------------------------------------------------- registry
_BUILDERS: dict[str, Callable[[], OccupancyMap]] = {
    "lab": _build_lab,
    "corridor": _build_corridor,
    "office": _build_office,
}
_ROUTES: dict[str, dict[str, tuple[np.ndarray, bool]]] = {
    "lab": {"default": (_LAB_ROUTE, True)},
    "corridor": {"default": (_CORRIDOR_ROUTE, False)},
    "office": {k: (v, True) for k, v in _OFFICE_ROUTES.items()},
}
BUILTIN_MAPS: tuple[str, ...] = tuple(_BUILDERS)


def _check_name(name: str) -> None:
    if name not in _BUILDERS:
        raise ConfigError(f"unknown built-in map {name!r}; valid names are {BUILTIN_MAPS}")


@cache
def builtin_map(name: str) -> OccupancyMap:
    """The built-in map ``name`` (one of :data:`BUILTIN_MAPS`), built once and cached (the map is
    immutable)."""
    _check_name(name)
    return _BUILDERS[name]()


def builtin_routes(map_name: str) -> tuple[str, ...]:
    """The route names of a built-in map."""
    _check_name(map_name)
    return tuple(_ROUTES[map_name])


def builtin_route(map_name: str, route: str = "default") -> tuple[np.ndarray, bool]:
    """``(waypoints, closed)``: a fresh ``(N, 2)`` float array of corner waypoints [m] along corridor
    centrelines and whether the route is a loop (the last waypoint connects back to the first,
    which is not repeated)."""
    _check_name(map_name)
    routes = _ROUTES[map_name]
    if route not in routes:
        raise ConfigError(f"unknown route {route!r} of built-in map {map_name!r}; valid routes are "
                          f"{tuple(routes)}")
    points, closed = routes[route]
    return points.astype(float, copy=True), closed

