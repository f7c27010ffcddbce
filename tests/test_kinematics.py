"""Differential drive and odometry against closed-form answers."""

import math

import numpy as np
import pytest

from platoon_env.config import OdometryNoise, RobotSpec
from platoon_env.maps.draw import MapBuilder
from platoon_env.sim.kinematics import arc_step, limit_velocity
from platoon_env.sim.world import World


def open_floor():
    b = MapBuilder(42.0, 42.0, 0.05, origin_xy_m=(-21.0, -21.0))
    b.clear_rect(-20.0, -20.0, 20.0, 20.0)
    return b.build("floor")


EXACT = OdometryNoise(wheel_noise_var_per_m=0.0, left_scale_error=0.0, right_scale_error=0.0)


def test_straight_drive_at_constant_wheel_speeds():
    w = World(open_floor(), 1, odometry=EXACT)
    w.reset(np.array([[0.0, 0.0, 0.3]]), velocities=np.array([[0.4, 0.0]]))
    rng = np.random.default_rng(0)
    for _ in range(50):
        w.step(np.array([[0.4, 0.0]]), 0.1, 5, rng)
    d = 0.4 * 5.0
    np.testing.assert_allclose(w.poses[0], [d * math.cos(0.3), d * math.sin(0.3), 0.3], atol=1e-12)
    np.testing.assert_allclose(w.odometry[0], w.poses[0], atol=1e-12)


def test_circle_of_known_radius():
    """Wheel speeds v_l, v_r give radius R = b/2 (v_r + v_l)/(v_r - v_l); after one period the
    robot is back where it started."""
    spec = RobotSpec()
    b = spec.track_width_m
    v_l, v_r = 0.2, 0.3
    v, omega = 0.5 * (v_l + v_r), (v_r - v_l) / b
    radius = 0.5 * b * (v_r + v_l) / (v_r - v_l)
    w = World(open_floor(), 1, odometry=EXACT)
    w.reset(np.array([[0.0, 0.0, 0.0]]), velocities=np.array([[v, omega]]))
    rng = np.random.default_rng(0)
    period = 2 * math.pi / omega
    n = 400
    for _ in range(n):
        w.step(np.array([[v, omega]]), period / n, 3, rng)
        x, y = w.poses[0, :2]
        assert math.hypot(x, y - radius) == pytest.approx(radius, abs=1e-9)  # centre (0, R)
    np.testing.assert_allclose(w.poses[0], [0.0, 0.0, 0.0], atol=1e-9)
    # odometry with exact encoders integrates the same circle (midpoint rule: small error)
    np.testing.assert_allclose(w.odometry[0, :2], [0.0, 0.0], atol=1e-4)


def test_arc_step_matches_composition_of_small_steps():
    x, y, th = arc_step(1.0, 2.0, 0.5, 0.3, 0.7, 2.0)
    xs, ys, ts = 1.0, 2.0, 0.5
    for _ in range(20000):
        xs, ys, ts = arc_step(xs, ys, ts, 0.3, 0.7, 1e-4)
    assert (x, y, th) == pytest.approx((xs, ys, ts), abs=1e-9)


def test_speed_and_acceleration_limits():
    r = RobotSpec()
    half = r.track_width_m / 2
    v, w = limit_velocity(0.0, 0.0, 10.0, 0.0, 0.1, r.max_speed_mps, r.max_yaw_rate_radps, r.max_accel_mps2,
                          r.max_yaw_accel_radps2, r.max_wheel_speed_mps, half)
    assert v == pytest.approx(r.max_accel_mps2 * 0.1)
    v, w = 0.0, 0.0
    for _ in range(100):
        v, w = limit_velocity(v, w, 10.0, 10.0, 0.1, r.max_speed_mps, r.max_yaw_rate_radps, r.max_accel_mps2,
                              r.max_yaw_accel_radps2, r.max_wheel_speed_mps, half)
    assert max(abs(v - w * half), abs(v + w * half)) == pytest.approx(r.max_wheel_speed_mps)
    assert w / v == pytest.approx(r.max_yaw_rate_radps / r.max_speed_mps)  # curvature kept


def _drive(noise, n_steps, substeps, seed):
    """400 robots driven straight 2 m (far apart, collisions off the table by construction)."""
    n = 400
    out = []
    rng = np.random.default_rng(seed)
    floor = open_floor()
    for _ in range(n // 20):
        w = World(floor, 20, odometry=noise)
        starts = np.column_stack([np.full(20, -10.0), np.linspace(-19, 19, 20), np.zeros(20)])
        w.reset(starts, velocities=np.tile([0.5, 0.0], (20, 1)))
        for _ in range(n_steps):
            w.step(np.tile([0.5, 0.0], (20, 1)), 4.0 / n_steps, substeps, rng)
        out.append(w.odometry - starts)
    return np.vstack(out)


def test_odometry_noise_statistics_match_configuration():
    """One 2 m increment per robot: each wheel reads (1 + scale_error) * 2 m + N(0, var_per_m * 2 m)."""
    var, e_l, e_r = 4e-4, 0.01, -0.005
    rel = _drive(OdometryNoise(var, e_l, e_r), n_steps=1, substeps=1, seed=42)
    b = RobotSpec().track_width_m
    # invert the midpoint rule of one increment to recover the two measured wheel travels
    dth = rel[:, 2]
    ds = np.hypot(rel[:, 0], rel[:, 1])  # midpoint rule: the chord has the mean wheel travel
    m_l, m_r = ds - dth * b / 2, ds + dth * b / 2
    n = m_l.size
    sd = math.sqrt(var * 2.0)
    for m, e in ((m_l, e_l), (m_r, e_r)):
        assert m.mean() == pytest.approx((1 + e) * 2.0, abs=4 * sd / math.sqrt(n))
        assert m.std() == pytest.approx(sd, rel=0.12)
    assert abs(np.corrcoef(m_l, m_r)[0, 1]) < 4 / math.sqrt(n)  # independent wheels (4 sigma)


def test_odometry_variance_does_not_depend_on_sub_stepping():
    """Variance proportional to distance: 1 increment of 2 m or 160 of 1.25 cm spread the same."""
    noise = OdometryNoise(4e-4, 0.0, 0.0)
    coarse = _drive(noise, n_steps=1, substeps=1, seed=1)[:, 2]
    fine = _drive(noise, n_steps=40, substeps=4, seed=2)[:, 2]
    expected = math.sqrt(2 * 4e-4 * 2.0) / RobotSpec().track_width_m
    assert coarse.std() == pytest.approx(expected, rel=0.12)
    assert fine.std() == pytest.approx(expected, rel=0.12)


def test_systematic_wheel_radius_error_makes_heading_drift():
    noise = OdometryNoise(wheel_noise_var_per_m=0.0, left_scale_error=0.01, right_scale_error=-0.01)
    w = World(open_floor(), 1, odometry=noise)
    w.reset(np.array([[-15.0, 0.0, 0.0]]), velocities=np.array([[0.5, 0.0]]))
    rng = np.random.default_rng(0)
    for _ in range(40):
        w.step(np.array([[0.5, 0.0]]), 0.1, 4, rng)
    # heading error = (e_r - e_l) * D / b
    assert w.odometry[0, 2] == pytest.approx(-0.02 * 2.0 / RobotSpec().track_width_m, rel=1e-6)


def test_collision_with_wall_stops_robot():
    b = MapBuilder(10.0, 4.0, 0.05)
    b.clear_rect(0.5, 0.5, 9.5, 3.5)
    w = World(b.build("box"), 1)
    w.reset(np.array([[8.0, 2.0, 0.0]]))
    rng = np.random.default_rng(0)
    hit_step = None
    for k in range(100):
        new = w.step(np.array([[0.5, 0.0]]), 0.1, 5, rng)
        if new[0]:
            hit_step = k
            break
    assert hit_step is not None
    assert w.collided[0]
    assert w.poses[0, 0] <= 9.5 - w.robot.radius_m + 1e-9
    assert not w.footprint_blocked(0)
    before = w.poses.copy()
    w.step(np.array([[0.5, 0.0]]), 0.1, 5, rng)
    np.testing.assert_array_equal(w.poses, before)  # a collided robot stays stopped


def test_robot_robot_collision():
    b = MapBuilder(10.0, 4.0, 0.05)
    b.clear_rect(0.5, 0.5, 9.5, 3.5)
    w = World(b.build("box"), 2)
    w.reset(np.array([[2.0, 2.0, 0.0], [3.0, 2.0, 0.0]]))
    rng = np.random.default_rng(0)
    for _ in range(30):
        w.step(np.array([[0.5, 0.0], [0.0, 0.0]]), 0.1, 5, rng)
    assert w.collided[0] and w.collided[1]  # both robots of the contact, the rammed one too
    assert math.hypot(*(w.poses[0, :2] - w.poses[1, :2])) >= 2 * w.robot.radius_m


@pytest.mark.parametrize("rammer", [0, 1])
def test_robot_robot_collision_does_not_depend_on_robot_numbering(rammer):
    b = MapBuilder(10.0, 4.0, 0.05)
    b.clear_rect(0.5, 0.5, 9.5, 3.5)
    w = World(b.build("box"), 3)
    # robot `rammer` drives into the stationary other one; robot 2 stands well away
    other = 1 - rammer
    poses = np.zeros((3, 3))
    poses[rammer] = [2.0, 2.0, 0.0]
    poses[other] = [3.0, 2.0, 0.0]
    poses[2] = [8.0, 2.0, 0.0]
    w.reset(poses)
    cmd = np.zeros((3, 2))
    cmd[rammer] = [0.5, 0.0]
    rng = np.random.default_rng(0)
    for _ in range(30):
        w.step(cmd, 0.1, 5, rng)
    assert w.collided[rammer] and w.collided[other] and not w.collided[2]
    np.testing.assert_allclose(w.poses[other], [3.0, 2.0, 0.0])
    assert math.hypot(*(w.poses[0, :2] - w.poses[1, :2])) >= 2 * w.robot.radius_m


def test_bad_commands_raise():
    w = World(open_floor(), 1)
    w.reset(np.zeros((1, 3)))
    with pytest.raises(ValueError, match="finite"):
        w.step(np.array([[np.nan, 0.0]]), 0.1, 2, np.random.default_rng(0))
