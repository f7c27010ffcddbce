"""Laser range sensor: exact geometry, robot occlusion, no-returns, noise, golden regression."""

from pathlib import Path

import numpy as np
import pytest

from platoon_env.config import LaserSpec
from platoon_env.maps.builtin import builtin_map
from platoon_env.maps.draw import MapBuilder
from platoon_env.sim.lidar import Lidar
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
