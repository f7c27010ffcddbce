"""Laser range sensor: exact geometry, robot occlusion, no-returns, noise, golden regression, and the
angular-sweep caster against the reference marcher (random poses on real maps, degenerate cases)."""

import math
from pathlib import Path

import numpy as np
import pytest
from numba import njit, prange

from platoon_env.config import LaserSpec
from platoon_env.maps.builtin import builtin_map
from platoon_env.maps.draw import MapBuilder
from platoon_env.maps.grid import OccupancyMap
from platoon_env.maps.procedural import generate_map
from platoon_env.sim.lidar import Lidar, cast_rays_reference, distance_field
from platoon_env.sim.raycast import (
    _fan_step,
    _front_slices,
    build_caster,
    cast_scan,
    distance_field_of,
    fan_angle_error_rad,
)
from platoon_env.sim.world import World

GOLDEN = Path(__file__).parent / "data" / "laser_golden_lab.npz"
# fixed poses on the lab floor: leader, follower 1, follower 2 (first straight of the route)
GOLDEN_POSES = np.array([[10.0, 6.0, 0.0], [8.5, 6.05, 0.02], [7.0, 5.9, -0.03]])


def room(width=20.0, height=10.0):
    b = MapBuilder(width + 2.0, height + 2.0, 0.05, origin_xy_m=(-1.0, -1.0))
    b.clear_rect(0.0, 0.0, width, height)
    return b.build("room")


def test_beam_hits_wall_at_exact_distance():
    m = room()
    lidar = Lidar(m, LaserSpec(mount_x_m=0.0))
    ranges, hits = lidar.scan_true(np.array([[5.0, 5.0, 0.0]]), np.array([0.25]))
    k_ahead = LaserSpec().n_beams // 2
    assert ranges[0, k_ahead] == pytest.approx(15.0, abs=1e-6)  # wall face at x = 20
    k_left = np.argmin(np.abs(lidar.beam_angles_rad - np.pi / 2))
    assert ranges[0, k_left] == pytest.approx(5.0, abs=1e-6)  # wall face at y = 10
    k_right = np.argmin(np.abs(lidar.beam_angles_rad + np.pi / 2))
    assert ranges[0, k_right] == pytest.approx(5.0, abs=1e-6)  # wall face at y = 0
    assert np.all(hits == -1)


def test_oblique_beams_match_closed_form():
    """Every beam of a sensor in a rectangular room ends on the room's boundary."""
    m = room()
    spec = LaserSpec(mount_x_m=0.0)
    lidar = Lidar(m, spec)
    x0, y0, th = 7.3, 3.1, 0.4
    ranges, _ = lidar.scan_true(np.array([[x0, y0, th]]), np.array([0.25]))
    a = th + lidar.beam_angles_rad
    c, s = np.cos(a), np.sin(a)
    with np.errstate(divide="ignore"):
        tx = np.where(c > 0, (20.0 - x0) / c, np.where(c < 0, (0.0 - x0) / c, np.inf))
        ty = np.where(s > 0, (10.0 - y0) / s, np.where(s < 0, (0.0 - y0) / s, np.inf))
    expected = np.minimum(np.minimum(tx, ty), spec.max_range_m)
    np.testing.assert_allclose(ranges[0], expected, atol=1e-6)


def test_no_return_reads_max_range():
    b = MapBuilder(80.0, 4.0, 0.05)
    b.clear_rect(0.5, 0.5, 79.5, 3.5)
    m = b.build("long")
    lidar = Lidar(m, LaserSpec(mount_x_m=0.0, max_range_m=30.0))
    ranges, _ = lidar.scan_true(np.array([[2.0, 2.0, 0.0]]), np.array([0.25]))
    assert ranges[0, LaserSpec().n_beams // 2] == 30.0


def test_robot_between_follower_and_wall_occludes_at_its_footprint():
    m = room()
    world = World(m, 2)
    radius = world.robot.radius_m
    # robot 0 (observer) looks along +x at the wall x = 20; robot 1 stands between them
    world.reset(np.array([[4.0, 5.0, 0.0], [9.0, 5.0, 0.0]]))
    ranges, hits = world.lidar.scan_true(world.poses, world.radii_m)
    sensor_x = 4.0 + world.laser.mount_x_m
    k = world.laser.n_beams // 2
    assert hits[0, k] == 1
    assert ranges[0, k] == pytest.approx(9.0 - radius - sensor_x, abs=1e-9)
    # without the robot the same beam reaches the wall
    world.reset(np.array([[4.0, 5.0, 0.0], [9.0, 8.5, 0.0]]))
    ranges_free, hits_free = world.lidar.scan_true(world.poses, world.radii_m)
    assert hits_free[0, k] == -1
    assert ranges_free[0, k] == pytest.approx(20.0 - sensor_x, abs=1e-6)
    # every beam that hit robot 1 ends exactly on the collision footprint (the disc boundary)
    world.reset(np.array([[4.0, 5.0, 0.0], [9.0, 5.0, 0.0]]))
    ranges, hits = world.lidar.scan_true(world.poses, world.radii_m)
    on_robot = np.flatnonzero(hits[0] == 1)
    assert on_robot.size > 5
    a = world.beam_angles_rad[on_robot]
    px = sensor_x + ranges[0, on_robot] * np.cos(a)
    py = 5.0 + ranges[0, on_robot] * np.sin(a)
    np.testing.assert_allclose(np.hypot(px - 9.0, py - 5.0), radius, atol=1e-9)
    # ... and a point a hair beyond the hit is inside the footprint the collision check uses
    world.poses[0] = [px[0] + 1e-3 * np.cos(a[0]), py[0] + 1e-3 * np.sin(a[0]), 0.0]
    assert world.footprint_blocked(0)
    # and a beam's own robot never occludes it
    assert not np.any(hits[1] == 1)


def test_noise_statistics_and_no_returns():
    m = room()
    spec = LaserSpec(range_noise_std_m=0.02, mount_x_m=0.0)
    lidar = Lidar(m, spec)
    true, _ = lidar.scan_true(np.array([[5.0, 5.0, 0.0]]), np.array([0.25]))
    rng = np.random.default_rng(1)
    samples = np.stack([lidar.add_noise(true, rng)[0] for _ in range(400)])
    err = samples - true[0]
    assert abs(err.mean()) < 0.002
    assert err.std() == pytest.approx(0.02, rel=0.05)


def test_golden_scan_on_the_lab_floor():
    """Regression: the noise-free scans of three robots on the lab map are unchanged."""
    m = builtin_map("lab")
    lidar = Lidar(m, LaserSpec())
    ranges, hits = lidar.scan_true(GOLDEN_POSES, np.full(3, 0.25))
    if not GOLDEN.exists():  # pragma: no cover - regenerated only by deleting the file on purpose
        np.savez_compressed(GOLDEN, ranges=ranges, hits=hits, poses=GOLDEN_POSES)
        pytest.fail(f"golden file {GOLDEN} was missing and has been written; rerun")
    ref = np.load(GOLDEN)
    np.testing.assert_array_equal(ref["poses"], GOLDEN_POSES)
    np.testing.assert_allclose(ranges, ref["ranges"], rtol=0, atol=1e-9)
    np.testing.assert_array_equal(hits, ref["hits"])
    # sanity of the file itself: the followers see the robot ahead of them
    assert np.any(ref["hits"][1] == 0) and np.any(ref["hits"][2] == 1)


# ---------------------------------------------------------------- the angular-sweep caster vs the reference
# cast_scan (platoon_env.sim.raycast) must return the reference marcher's ranges to 1e-9 m and the
# same hit ids, on real maps (fast path: uniform beam fan) and for any beam set (general path).

@njit(cache=True)
def _reference_scan(caster, sx, sy, theta, cos_b, sin_b, max_range_m, circles, skip, out_r, out_h):
    """The reference caster, rotating the beams exactly as cast_scans does, with any skip_circle."""
    ct = math.cos(theta)
    st = math.sin(theta)
    cos_a = ct * cos_b - st * sin_b
    sin_a = st * cos_b + ct * sin_b
    cast_rays_reference(caster, sx, sy, cos_a, sin_a, max_range_m, circles, skip, out_r, out_h)


@njit(parallel=True)
def _scans_in_prange(caster, poses, cos_b, sin_b, circles, out_r, out_h):
    for i in prange(poses.shape[0]):
        cast_scan(caster, poses[i, 0], poses[i, 1], poses[i, 2], cos_b, sin_b, 30.0, circles, -1, out_r[i], out_h[i])


class _Pair:
    """One map seen by both casters (the sweep forced on every scan: no fallback to marching)."""

    def __init__(self, occ_map: OccupancyMap):
        self.map = occ_map
        self.caster = build_caster(occ_map.blocked, occ_map.resolution_m, occ_map.origin_xy_m, sweep_limit=np.inf)
        self.dist = distance_field(occ_map)
        # 1 on every free cell: the reference never jumps, it walks cell by cell from the sensor, so
        # its corner times stay exact when the geometry is exact (a jump re-derives them with rounding)
        self.dist_walk = np.ascontiguousarray(np.where(occ_map.blocked, 0, 1).astype(np.uint8))

    def both(self, sx, sy, theta, cos_b, sin_b, circles, skip, max_range_m=30.0, walk=False):
        """``(ranges, hit ids)`` of the sweep and of the reference (``walk``: without its
        distance-transform jumps) for one scan."""
        nb = cos_b.shape[0]
        r_new, h_new = np.empty(nb), np.empty(nb, dtype=np.int64)
        r_ref, h_ref = np.empty(nb), np.empty(nb, dtype=np.int64)
        cast_scan(self.caster, sx, sy, theta, cos_b, sin_b, max_range_m, circles, skip, r_new, h_new)
        _reference_scan(self.caster._replace(dist=self.dist_walk if walk else self.dist), sx, sy, theta, cos_b, sin_b,
                        max_range_m, circles, skip, r_ref, h_ref)
        return r_new, h_new, r_ref, h_ref

    def compare(self, sx, sy, theta, cos_b, sin_b, circles, skip, max_range_m=30.0, walk=False):
        """Max range difference [m] of one scan; asserts it is <= 1e-9 m and equal hit ids."""
        r_new, h_new, r_ref, h_ref = self.both(sx, sy, theta, cos_b, sin_b, circles, skip, max_range_m, walk)
        bad = np.flatnonzero((np.abs(r_new - r_ref) > 1e-9) | (h_new != h_ref))
        assert bad.size == 0, (f"{self.map.name}: pose {(sx, sy, theta)!r} beams {bad[:5]}: new "
                               f"{r_new[bad[:5]]} {h_new[bad[:5]]} ref {r_ref[bad[:5]]} {h_ref[bad[:5]]}")
        return float(np.max(np.abs(r_new - r_ref), initial=0.0))


@pytest.fixture(scope="module")
def map_pairs():
    maps = [builtin_map(name) for name in ("lab", "corridor", "office")]
    maps += [generate_map(np.random.default_rng(seed))[0].with_name(f"procedural-{seed}") for seed in (1, 2, 3)]
    return [_Pair(m) for m in maps]


def _random_pose(rng, occ_map: OccupancyMap):
    """Mostly in free space; some exactly on cell lines or corners; some anywhere (opaque, outside);
    some headings exact multiples of 45 deg. Not both of the latter: a sensor on the cell lattice
    with beams within rounding of the diagonals passes within rounding of cell corners, where the
    two casters may each break the near-tie their own way (see test_near_ties_differ_only_by_rounding)."""
    res = occ_map.resolution_m
    ox, oy = occ_map.origin_xy_m
    xmin, xmax, ymin, ymax = occ_map.extent_m
    u = rng.random()
    if u < 0.1:  # anywhere around the grid, including opaque cells and outside it
        return rng.uniform(xmin - 1.0, xmax + 1.0), rng.uniform(ymin - 1.0, ymax + 1.0), rng.uniform(-np.pi, np.pi)
    free = np.argwhere(~occ_map.blocked)
    i, j = free[rng.integers(len(free))]
    fx, fy = rng.random(2)
    theta = rng.uniform(-np.pi, np.pi) if rng.random() < 0.8 else rng.integers(-4, 5) * np.pi / 4
    if u < 0.25:  # on a vertical line, a horizontal line, or a corner
        fx, fy = [(0.0, fy), (fx, 0.0), (0.0, 0.0)][rng.integers(3)]
        theta = rng.uniform(-np.pi, np.pi)
    return ox + (j + fx) * res, oy + (i + fy) * res, theta


def _random_circles(rng, sx, sy):
    """Discs near the sensor: overlapping walls, occluding each other, now and then containing it."""
    m = int(rng.integers(0, 9))
    c = np.column_stack([sx + rng.uniform(-3.0, 3.0, m), sy + rng.uniform(-3.0, 3.0, m), rng.uniform(0.05, 0.8, m)])
    if m and rng.random() < 0.2:
        c[0, :2] = sx + rng.uniform(-0.05, 0.05), sy + rng.uniform(-0.05, 0.05)  # contains the sensor
    skip = int(rng.integers(-1, m)) if m else -1
    return np.ascontiguousarray(c.reshape(m, 3)), skip


def test_sweep_caster_matches_reference_on_real_maps(map_pairs):
    """200 random sensor poses on each built-in and procedural map (1.3 M beams), discs nearby."""
    rng = np.random.default_rng(12345)
    spec = LaserSpec()
    cos_b, sin_b = np.cos(spec.beam_angles_rad), np.sin(spec.beam_angles_rad)
    n_rays, worst = 0, 0.0
    for pair in map_pairs:
        for _ in range(200):
            sx, sy, theta = _random_pose(rng, pair.map)
            circles, skip = _random_circles(rng, sx, sy)
            worst = max(worst, pair.compare(sx, sy, theta, cos_b, sin_b, circles, skip))
            n_rays += cos_b.size
    assert n_rays == 6 * 200 * 1081 and worst <= 1e-9


def test_sweep_caster_matches_reference_for_any_beam_set(map_pairs):
    """Shuffled, clockwise, irregular and short-range beam sets take the general path; same results."""
    rng = np.random.default_rng(7)
    fan = LaserSpec().beam_angles_rad
    sets = [rng.permutation(fan), fan[::-1].copy(), np.sort(rng.uniform(-np.pi, np.pi, 300)), fan[::90].copy(),
            np.array([0.3]), np.linspace(-np.pi, np.pi, 721)]  # the last one wraps the full turn
    for pair in map_pairs:
        for angles in sets:
            for _ in range(10):
                sx, sy, theta = _random_pose(rng, pair.map)
                circles, skip = _random_circles(rng, sx, sy)
                pair.compare(sx, sy, theta, np.cos(angles), np.sin(angles), circles, skip,
                             max_range_m=float(rng.choice([30.0, 4.0, 0.5])))


def test_near_ties_differ_only_by_rounding(map_pairs):
    """Sensors on the cell lattice of the real maps with headings at multiples of 45 deg: many beams
    pass within rounding (~1e-15 cells) of cell corners. Where exactly one of the two cells a beam
    grazes there is opaque, each caster breaks that near-tie with its own rounding (the sweep by one
    rounding per product, the reference by accumulated increments and jumps), so the ranges may
    differ. Every such difference must vanish under a 1e-9 m shift of the sensor (the reference then
    returns the sweep's answer), and they must be rare."""
    rng = np.random.default_rng(99)
    spec = LaserSpec()
    cos_b, sin_b = np.cos(spec.beam_angles_rad), np.sin(spec.beam_angles_rad)
    shifts = [(d * a, d * b) for d in (1e-9, 1e-8) for a, b in ((1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (-1, -1),
                                                                  (1, -1), (-1, 1))]
    n_rays, n_ties = 0, 0
    for pair in map_pairs[:3]:
        res = pair.map.resolution_m
        free = np.argwhere(~pair.map.blocked)
        for _ in range(100):
            i, j = free[rng.integers(len(free))]
            sx, sy = (j + 0.5 * rng.integers(0, 2)) * res, (i + 0.5 * rng.integers(0, 2)) * res
            theta = rng.integers(-4, 5) * np.pi / 4
            circles, skip = _random_circles(rng, sx, sy)
            r_new, h_new, r_ref, h_ref = pair.both(sx, sy, theta, cos_b, sin_b, circles, skip)
            n_rays += cos_b.size
            for k in np.flatnonzero((np.abs(r_new - r_ref) > 1e-9) | (h_new != h_ref)):
                n_ties += 1
                explained = False
                for dx, dy in shifts:
                    _, _, r_s, h_s = pair.both(sx + dx, sy + dy, theta, cos_b[k:k + 1], sin_b[k:k + 1], circles, skip)
                    explained |= abs(r_s[0] - r_new[k]) < 1e-7 and h_s[0] == h_new[k]
                assert explained, f"{pair.map.name}: pose {(sx, sy, theta)} beam {k}: {r_new[k]} vs {r_ref[k]}"
    assert n_ties <= 1e-3 * n_rays, (n_ties, n_rays)


def _exact_fan():
    """The laser fan with its 0, +-90, +-45 and +-135 deg beams set to exactly axis-parallel and
    exactly diagonal (|c| == |s|) unit vectors: still a uniform fan (fast path)."""
    a = LaserSpec().beam_angles_rad
    cos_b, sin_b = np.cos(a), np.sin(a)
    r = math.sqrt(0.5)
    for deg, (c, s) in {0: (1.0, 0.0), 90: (0.0, 1.0), -90: (0.0, -1.0), 45: (r, r), -45: (r, -r), 135: (-r, r),
                        -135: (-r, -r)}.items():
        k = int(np.argmin(np.abs(a - np.radians(deg))))
        cos_b[k], sin_b[k] = c, s
    return cos_b, sin_b


def test_degenerate_geometry_matches_reference():
    """Sensors on cell centres, edges and corners of small random grids (exact arithmetic: 1 m or
    0.25 m cells) with exactly axis-parallel and exactly diagonal beams: beams through cell corners,
    along grid lines, starting on a cell boundary, leaving the grid; discs on walls and on corners.

    Exact corner ties are compared with the reference walking cell by cell from the sensor: after a
    distance-transform jump the reference recomputes corner times with rounding and may then break
    an exact tie either way (the sweep caster applies the tie rule exactly). Scans at a random
    heading have no exact ties and are compared with the reference as it is."""
    rng = np.random.default_rng(3)
    r = math.sqrt(0.5)
    cross = (np.array([1.0, 0.0, -1.0, 0.0, -1.0, r, -r, r, -r]), np.array([0.0, 1.0, 0.0, -1.0, -0.0, r, r, -r, -r]))
    fans = [_exact_fan(), cross]
    assert _fan_step(*fans[0]) > 0.0 and _fan_step(*fans[1]) == 0.0  # both code paths
    for trial in range(40):
        res = [1.0, 0.25][trial % 2]
        occ = rng.random((12, 14)) < rng.uniform(0.1, 0.4)
        pair = _Pair(OccupancyMap(occ, res, origin_xy_m=(0.0, 0.0) if trial % 4 < 2 else (-1.5, 2.0)))
        ox, oy = pair.map.origin_xy_m
        for _ in range(30):
            gx, gy = rng.integers(0, 29, 2) * 0.5  # lattice of cell centres, edge midpoints and corners
            sx, sy = ox + gx * res, oy + gy * res
            circles = np.array([[ox + rng.integers(0, 14) * res, oy + rng.integers(0, 12) * res, res],
                                [sx + 2.0 * res, sy + 0.5 * res, 0.5 * res]])
            for cos_b, sin_b in fans:
                for theta in (0.0, rng.uniform(-np.pi, np.pi)):
                    pair.compare(sx, sy, theta, cos_b, sin_b, circles, -1, max_range_m=float(rng.choice([30.0, 3.0])),
                                 walk=theta == 0.0)


def _one_beam(occ, sx, sy, c, s, circles=None, max_range_m=30.0):
    pair = _Pair(OccupancyMap(np.asarray(occ, dtype=bool), 1.0))
    circles = np.zeros((0, 3)) if circles is None else np.asarray(circles, dtype=float)
    pair.compare(sx, sy, 0.0, np.array([c]), np.array([s]), circles, -1, max_range_m, walk=True)
    r, h = np.empty(1), np.empty(1, dtype=np.int64)
    cast_scan(pair.caster, sx, sy, 0.0, np.array([c]), np.array([s]), max_range_m, circles, -1, r, h)
    return r[0], h[0]


@pytest.mark.parametrize("sign_x, sign_y", [(1, 1), (-1, 1), (1, -1), (-1, -1)])
def test_beam_through_a_cell_corner_steps_in_y_first(sign_x, sign_y):
    """From the centre of cell (5, 5) a diagonal beam meets the corner of its cell first. Like the
    reference traversal it enters the cell beside it in y (then the diagonal one) there, and only
    grazes the cell beside it in x."""
    r = math.sqrt(0.5)
    corner_t = 0.5 / r
    for y_nb, x_nb, diag in np.ndindex(2, 2, 2):
        occ = np.zeros((11, 11), dtype=bool)
        occ[5 + sign_y, 5] = y_nb
        occ[5, 5 + sign_x] = x_nb
        occ[5 + sign_y, 5 + sign_x] = diag
        rng_, hit = _one_beam(occ, 5.5, 5.5, sign_x * r, sign_y * r)
        if y_nb or diag:
            assert rng_ == pytest.approx(corner_t, abs=1e-12)
        else:
            assert rng_ == 30.0  # slips past the x neighbour and out of the empty grid
        assert hit == -1


def test_beam_along_a_grid_line_sees_the_row_above_it():
    """A beam running exactly along y = 5 travels in row 5 (cells own their lower edge)."""
    occ = np.zeros((10, 12), dtype=bool)
    occ[4, 7] = True  # below the line: not entered
    assert _one_beam(occ, 5.5, 5.0, 1.0, 0.0)[0] == 30.0
    occ[5, 9] = True  # above the line: entered at x = 9
    assert _one_beam(occ, 5.5, 5.0, 1.0, 0.0)[0] == pytest.approx(3.5, abs=1e-12)
    assert _one_beam(occ, 5.5, 5.0, -1.0, -0.0)[0] == 30.0  # negative zero component: still along the line
    # a sensor on the left edge of an opaque cell's right neighbour, looking left: range 0
    occ = np.zeros((10, 12), dtype=bool)
    occ[3, 4] = True
    assert _one_beam(occ, 5.0, 3.5, -1.0, 0.0)[0] == 0.0
    assert _one_beam(occ, 5.0, 3.5, 1.0, 0.0)[0] == 30.0


def test_sensor_in_an_opaque_cell_or_outside_the_grid():
    occ = np.zeros((10, 12), dtype=bool)
    occ[2, 3] = True
    occ[:, 11] = True
    assert _one_beam(occ, 3.5, 2.5, 1.0, 0.0) == (0.0, -1)  # inside an opaque cell
    # outside the grid: walls are not seen (as in the reference), discs are
    assert _one_beam(occ, -2.0, 5.5, 1.0, 0.0) == (30.0, -1)
    r, h = _one_beam(occ, -2.0, 5.5, 1.0, 0.0, circles=[[4.0, 5.5, 1.0]])
    assert (r, h) == (pytest.approx(5.0, abs=1e-12), 0)


def test_discs_against_walls():
    occ = np.zeros((11, 20), dtype=bool)
    occ[:, 12:] = True  # wall face at x = 12
    # a disc whose front touches the wall face exactly: the wall wins the tie (hit id -1)
    assert _one_beam(occ, 5.5, 5.5, 1.0, 0.0, circles=[[13.0, 5.5, 1.0]]) == (pytest.approx(6.5, abs=1e-12), -1)
    # a disc sticking out of the wall is seen in front of it
    assert _one_beam(occ, 5.5, 5.5, 1.0, 0.0, circles=[[12.5, 5.5, 1.0]]) == (pytest.approx(6.0, abs=1e-12), 0)
    # a disc containing the sensor is ignored; the next disc along the beam is seen
    r, h = _one_beam(occ, 5.5, 5.5, 1.0, 0.0, circles=[[5.6, 5.5, 0.5], [8.0, 5.5, 0.5]])
    assert (r, h) == (pytest.approx(2.0, abs=1e-12), 1)


def test_segments_are_the_boundary_edges():
    """Expanding the merged runs gives back every opaque/free cell edge inside the grid, once."""
    rng = np.random.default_rng(0)
    occ = rng.random((30, 40)) < 0.3
    caster = build_caster(occ, 0.05, (1.0, -2.0))
    seg, fs = caster.segments, caster.family_start
    assert seg.dtype == np.float64 and seg.flags.c_contiguous and caster.opaque.dtype == np.uint8
    expected = [occ[1:, :] & ~occ[:-1, :], occ[:-1, :] & ~occ[1:, :], occ[:, 1:] & ~occ[:, :-1],
                occ[:, :-1] & ~occ[:, 1:]]
    for q in range(4):
        got = np.zeros_like(expected[q])
        lines = seg[0, fs[q]:fs[q + 1]]
        assert np.all(np.diff(lines) >= 0)  # sorted by line within a family
        for line, lo, hi in seg[:, fs[q]:fs[q + 1]].T:
            if q < 2:
                assert not got[int(line) - 1, int(lo):int(hi)].any()
                got[int(line) - 1, int(lo):int(hi)] = True
            else:
                assert not got[int(lo):int(hi), int(line) - 1].any()
                got[int(lo):int(hi), int(line) - 1] = True
        np.testing.assert_array_equal(got, expected[q])


def test_fan_angle_error_is_well_inside_the_window_margin():
    rng = np.random.default_rng(5)
    worst = 0.0
    for px, py, a in zip(rng.normal(size=20000), rng.normal(size=20000), rng.uniform(-np.pi, np.pi, 20000)):
        worst = max(worst, fan_angle_error_rad(px, py, math.cos(a), math.sin(a)))
    for px, py in [(1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0), (1.0, 1.0), (-1.0, -1.0), (3.0, -3.0)]:
        worst = max(worst, fan_angle_error_rad(px, py, 1.0, 0.0))
    assert worst < 2e-5  # windows are widened by 1e-4 rad


def test_cast_scan_runs_in_prange_loops():
    """Called from a parallel njit loop over many sensors, it gives the serial results."""
    m = builtin_map("office")
    caster = build_caster(m.blocked, m.resolution_m, m.origin_xy_m)
    rng = np.random.default_rng(2)
    free = np.argwhere(~m.blocked)[rng.integers(0, int((~m.blocked).sum()), 64)]
    poses = np.column_stack([(free[:, 1] + 0.5) * m.resolution_m, (free[:, 0] + 0.5) * m.resolution_m,
                             rng.uniform(-np.pi, np.pi, 64)])
    a = LaserSpec().beam_angles_rad
    cos_b, sin_b = np.cos(a), np.sin(a)
    circles = np.column_stack([poses[:8, :2] + 0.4, np.full(8, 0.25)])
    out_r, out_h = np.empty((64, a.size)), np.empty((64, a.size), dtype=np.int64)
    _scans_in_prange(caster, poses, cos_b, sin_b, circles, out_r, out_h)
    for i in range(64):
        r, h = np.empty(a.size), np.empty(a.size, dtype=np.int64)
        cast_scan(caster, poses[i, 0], poses[i, 1], poses[i, 2], cos_b, sin_b, 30.0, circles, -1, r, h)
        np.testing.assert_array_equal(out_r[i], r)
        np.testing.assert_array_equal(out_h[i], h)


def test_ragged_maps_are_marched_and_match_the_reference():
    """A map whose walls are ragged (thousands of tiny segments) makes the sweep dearer than the
    marcher; cast_scan then marches, giving the reference's ranges bit for bit."""
    from scipy import ndimage

    rng = np.random.default_rng(4)
    m = builtin_map("lab")
    blocked = m.blocked | (ndimage.binary_dilation(m.blocked, iterations=2) & (rng.random(m.shape) < 0.3))
    ragged = OccupancyMap(blocked, m.resolution_m, m.origin_xy_m, name="ragged lab")
    pair = _Pair(ragged)
    default = build_caster(ragged.blocked, ragged.resolution_m, ragged.origin_xy_m)
    np.testing.assert_array_equal(default.dist, distance_field(ragged))
    spec = LaserSpec()
    cos_b, sin_b = np.cos(spec.beam_angles_rad), np.sin(spec.beam_angles_rad)
    slices = np.empty((4, 2), dtype=np.int64)
    marched = 0
    for _ in range(20):
        sx, sy, theta = _random_pose(rng, ragged)
        circles, skip = _random_circles(rng, sx, sy)
        gx, gy = (sx - ragged.origin_xy_m[0]) / ragged.resolution_m, (sy - ragged.origin_xy_m[1]) / ragged.resolution_m
        n_cand = _front_slices(default.segments, default.family_start, gx, gy, 600.0, slices)
        marched += n_cand > default.sweep_limit * cos_b.size
        r, h = np.empty(cos_b.size), np.empty(cos_b.size, dtype=np.int64)
        cast_scan(default, sx, sy, theta, cos_b, sin_b, 30.0, circles, skip, r, h)
        r_ref, h_ref = np.empty(cos_b.size), np.empty(cos_b.size, dtype=np.int64)
        _reference_scan(pair.caster._replace(dist=pair.dist), sx, sy, theta, cos_b, sin_b, 30.0, circles, skip, r_ref,
                        h_ref)
        if n_cand > default.sweep_limit * cos_b.size:
            np.testing.assert_array_equal(r, r_ref)
        else:
            np.testing.assert_allclose(r, r_ref, rtol=0, atol=1e-9)
        np.testing.assert_array_equal(h, h_ref)
        pair.compare(sx, sy, theta, cos_b, sin_b, circles, skip)  # and the forced sweep agrees too
    assert marched >= 10


def test_distance_field_of_matches_the_map_distance_field(map_pairs):
    for pair in map_pairs:
        np.testing.assert_array_equal(distance_field_of(pair.map.blocked), pair.dist)
        np.testing.assert_array_equal(pair.caster.dist, pair.dist)
    empty = OccupancyMap(np.zeros((5, 7), dtype=bool), 0.1)
    np.testing.assert_array_equal(distance_field_of(empty.blocked), distance_field(empty))
