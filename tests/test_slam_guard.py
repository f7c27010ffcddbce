"""The guard (SlamConfig.guard): a match is taken only when the scan supports it, tested against the
odometry prediction scored in the same landscape; and the pose graph's robust loop closures."""

from __future__ import annotations

import math

import numpy as np
import pytest

from platoon_env.slam import ScanMatcherSLAM
from platoon_env.slam.config import preset
from platoon_env.slam.scan import ScanGeometry
from platoon_env.slam.synthetic import box_world, cast_scan, corridor_loop_world, loop_trajectory, noisy_odometry
from platoon_env.util.geometry import compose, relative

GEOM = ScanGeometry.uniform(361, math.radians(180.0), 30.0, min_range_m=0.02)


def _drive(cfg, world, poses, odom, seed=0):
    slam = ScanMatcherSLAM(cfg, GEOM, rng=np.random.default_rng(seed))
    slam.reset(poses[0])
    steps = [slam.update(cast_scan(world, p, GEOM, np.random.default_rng(k), 0.01), o)
             for k, (p, o) in enumerate(zip(poses, odom))]
    return slam, steps


@pytest.mark.parametrize("name", ["paper", "improved"])
def test_a_scan_from_somewhere_else_keeps_the_prediction(name):
    """Kidnapping: after 40 scans of the corridor loop, one scan cast in a different room arrives with
    an ordinary odometry step. The guard rejects it: the pose is the prediction, the scan is not
    merged, and the next true scans are tracked as before."""
    world = corridor_loop_world()
    poses = loop_trajectory(0.1)[:60]
    cfg = preset(name)
    slam = ScanMatcherSLAM(cfg, GEOM, rng=np.random.default_rng(0))
    slam.reset(poses[0])
    for k in range(40):
        st = slam.update(cast_scan(world, poses[k], GEOM, np.random.default_rng(k), 0.01), poses[k])
        assert not st.match or not st.match.rejected
    before = slam.env_map.logodds.copy()
    elsewhere = box_world(7.0, 5.0) + np.array([30.0, 30.0, 30.0, 30.0])  # a room the map has never seen
    kidnap = cast_scan(elsewhere, (33.0, 32.0, 0.7), GEOM)
    st = slam.update(kidnap, poses[40])
    assert st.match.rejected and not st.match.accepted
    np.testing.assert_allclose(st.pose, st.match.prediction, atol=1e-12)
    assert np.array_equal(slam.env_map.logodds, before)
    for k in range(41, 60):
        st = slam.update(cast_scan(world, poses[k], GEOM, np.random.default_rng(k), 0.01), poses[k])
        assert not st.match.rejected
        assert math.hypot(*(st.pose[:2] - poses[k, :2])) < 0.15


@pytest.mark.parametrize("name", ["paper", "improved"])
def test_a_featureless_room_keeps_the_prediction_and_grows_the_uncertainty(name):
    """After a few scans by a wall, the robot is in a hall with nothing in range: no match is taken,
    the pose follows the odometry exactly and the reported uncertainty grows."""
    world = box_world(6.0, 4.0)
    cfg = preset(name)
    slam = ScanMatcherSLAM(cfg, GEOM, rng=np.random.default_rng(1))
    start = np.array([2.0, 2.0, 0.0])
    slam.reset(start)
    for _ in range(5):
        slam.update(cast_scan(world, start, GEOM), start)
    empty = np.full(GEOM.n_beams, GEOM.max_range_m)
    sig = []
    pose = start
    prev = slam.pose
    for _ in range(10):
        odo = compose(pose, (0.3, 0.0, 0.05))
        st = slam.update(empty, odo)
        np.testing.assert_allclose(st.pose, st.match.prediction, atol=1e-12)
        np.testing.assert_allclose(relative(prev, st.pose), (0.3, 0.0, 0.05), atol=1e-9)
        assert not st.match.accepted
        sig.append(st.uncertainty_m)
        pose, prev = odo, st.pose
    assert all(b > a for a, b in zip(sig, sig[1:]))


def test_the_guard_is_harmless_on_a_well_matched_run():
    """Along the corridor loop with noisy odometry, the guard rejects nothing and changes no pose
    by more than a few centimetres compared with guard.enabled=False."""
    world = corridor_loop_world()
    poses = loop_trajectory(0.25)[:120]
    rng = np.random.default_rng(5)
    inc = relative(poses[:-1], poses[1:])
    inc[:, :2] *= 1.0 + rng.normal(0.0, 0.03, (inc.shape[0], 1))
    inc[:, 2] += rng.normal(0.0, 0.01, inc.shape[0])
    odom = [poses[0]]
    for d in inc:
        odom.append(compose(odom[-1], d))
    cfg = preset("improved")
    _, on = _drive(cfg, world, poses, odom)
    _, off = _drive(cfg.replace(**{"guard.enabled": False}), world, poses, odom)
    assert sum(s.match.rejected for s in on[1:]) == 0
    e_on = [math.hypot(*(s.pose[:2] - p[:2])) for s, p in zip(on, poses)]
    e_off = [math.hypot(*(s.pose[:2] - p[:2])) for s, p in zip(off, poses)]
    assert max(e_on) <= max(e_off) + 0.03


def test_a_prediction_far_off_is_recovered_by_the_wide_search_at_once():
    """A wheel slip of 0.36 m and 8° (ten times the normal search's spread): the local search finds no support,
    the wide search runs on that very scan and its match is taken."""
    world = corridor_loop_world()
    poses = loop_trajectory(0.1)[:50]
    cfg = preset("improved")
    slam = ScanMatcherSLAM(cfg, GEOM, rng=np.random.default_rng(2))
    slam.reset(poses[0])
    for k in range(40):
        slam.update(cast_scan(world, poses[k], GEOM, np.random.default_rng(k), 0.01), poses[k])
    slip = compose(poses[40], (0.0, 0.0, 0.0))
    odom_40 = compose(poses[40], (-0.3, 0.2, math.radians(-8.0)))  # odometry that got it wrong
    offset = relative(odom_40, slip)
    st = slam.update(cast_scan(world, poses[40], GEOM, np.random.default_rng(40), 0.01), odom_40)
    assert st.match.recovered and st.match.accepted
    assert math.hypot(*(st.pose[:2] - poses[40, :2])) < 0.2  # from 0.36 m; the next scans refine it
    for k in range(41, 50):
        st = slam.update(cast_scan(world, poses[k], GEOM, np.random.default_rng(k), 0.01),
                         compose(odom_40, compose(offset, relative(poses[40], poses[k]))))
    assert math.hypot(*(st.pose[:2] - poses[49, :2])) < 0.1


def test_a_featureless_corridor_does_not_slide():
    """A straight corridor with nothing along it (two parallel walls 2 m apart, ends out of range):
    only the cross-corridor position and the heading are observable. With exact odometry, the
    full preset (correlative front end) keeps the prediction along the corridor: after 60 m the
    estimate is within 0.3 m of it along the axis and within 5 cm across.

    (The candidates front end does slide here, backwards: 4.9 m with the paper preset and 0.4 m with
    the improved one over the same 60 m; see the report of issue 11.)"""
    pytest.importorskip("gtsam")
    world = np.array([[-100.0, 0.0, 300.0, 0.0], [-100.0, 2.0, 300.0, 2.0]])
    slam = ScanMatcherSLAM(preset("full"), GEOM, rng=np.random.default_rng(0))
    true = [np.array([0.5 * k, 1.0 + 0.2 * math.sin(0.1 * k), 0.05 * math.cos(0.1 * k)]) for k in range(120)]
    slam.reset(true[0])
    along, across = [], []
    for k, p in enumerate(true):
        st = slam.update(cast_scan(world, p, GEOM, np.random.default_rng(k), 0.01), p)
        along.append(abs(st.pose[0] - p[0]))
        across.append(abs(st.pose[1] - p[1]))
    assert max(along) <= 0.3
    assert max(across) <= 0.05


# ----------------------------------------------------------------------------- pose graph
def _square_loop(n_side=25, step_m=0.4):
    """Poses of a closed square loop (4 sides of ``n_side`` steps), ending where it started."""
    poses = [np.zeros(3)]
    for _side in range(4):
        for i in range(n_side):
            if i == n_side - 1:
                poses.append(compose(poses[-1], (step_m, 0.0, math.pi / 2)))
            else:
                poses.append(compose(poses[-1], (step_m, 0.0, 0.0)))
    return np.array(poses)


def _graph(poses, drift_rad_per_step, loops, robust=True, kernel="geman_mcclure"):
    from platoon_env.slam.posegraph import PoseGraph

    pytest.importorskip("gtsam")
    g = PoseGraph(robust_scale=1.0, kernel=kernel)
    g.add_node(0, poses[0], prior_sigmas=(1e-3, 1e-3, 1e-4))
    est = poses[0]
    for k in range(1, len(poses)):
        true_inc = relative(poses[k - 1], poses[k])
        meas = true_inc + np.array([0.0, 0.0, drift_rad_per_step])  # a heading bias: odometry drift
        est = compose(est, meas)
        g.add_node(k, est)
        g.add_between(k - 1, k, meas, (0.02, 0.02, math.radians(1.0)))
    for a, b, rel, scale in loops:
        g.add_between(a, b, rel, (0.02, 0.02, math.radians(0.5)), robust=robust, scale=scale)
    g.update(extra_iterations=3)
    return g.poses()


def test_a_synthetic_loop_with_odometry_drift_closes():
    """A 40 m square loop whose odometry turns 0.1° too far every step (10° in all): open, the end
    is metres off; one closure between the end and the start, with the Cauchy kernel scaled to the
    drift the path may have built up (as SubmapSLAM scales it: 0.3 m + 3 % of 40 m, whitened by its
    0.02 m std), brings the end within 0.1 m and halves the error halfway round."""
    poses = _square_loop()
    n = len(poses) - 1
    drift = math.radians(0.1)
    open_loop = _graph(poses, drift, [])
    closed = _graph(poses, drift, [(0, n, relative(poses[0], poses[n]), (0.3 + 0.03 * 40.0) / 0.02)])
    err_open = math.hypot(*(open_loop[n, :2] - poses[n, :2]))
    err_closed = math.hypot(*(closed[n, :2] - poses[n, :2]))
    assert err_open > 1.0  # the drift alone: metres
    assert err_closed <= 0.1
    mid = n // 2
    assert math.hypot(*(closed[mid, :2] - poses[mid, :2])) < 0.5 * math.hypot(*(open_loop[mid, :2] - poses[mid, :2]))


def test_a_false_loop_closure_is_rejected_by_the_robust_kernel():
    """A closure claiming the robot is 5 m from where it is (far beyond the 0.3 m drift a path
    without odometry error can have, the kernel's scale) is down-weighted to nothing by the
    redescending Geman-McClure kernel; the same factor without a kernel, or with a Cauchy one, bends
    the trajectory by metres."""
    poses = _square_loop()
    n = len(poses) - 1
    true_loop = (0, n, relative(poses[0], poses[n]), 1.0)
    false = (25, 75, relative(poses[25], poses[75]) + np.array([5.0, 0.0, 0.0]), 0.3 / 0.02)
    good = _graph(poses, 0.0, [true_loop])
    robust = _graph(poses, 0.0, [true_loop, false], robust=True)
    cauchy = _graph(poses, 0.0, [true_loop, false], robust=True, kernel="cauchy")
    plain = _graph(poses, 0.0, [true_loop, false], robust=False)
    dev = {name: np.max(np.hypot(*(p[:, :2] - good[:, :2]).T))
           for name, p in (("robust", robust), ("cauchy", cauchy), ("plain", plain))}
    assert dev["robust"] < 0.1
    assert dev["plain"] > 1.0
    assert dev["cauchy"] > 1.0  # why the default kernel is redescending (posegraph module docstring)


def test_the_full_preset_closes_a_drifting_loop_and_gates_an_aliased_closure():
    """1.15 laps of the corridor loop, 0.5 m per scan, odometry turning 0.01 rad per metre too far
    (dead reckoning ends 4.8 m off). The full preset closes the loop; a second closure at the
    same place, aliased 3.6 m along a corridor, is kept out of the graph by the innovation gate
    (before the gate it was added and left the end 2.3 m off)."""
    pytest.importorskip("gtsam")
    world = corridor_loop_world()
    poses = loop_trajectory(0.5, n_laps=1.15)
    odom = noisy_odometry(poses, np.random.default_rng(3), 0.01, 0.01, 0.002, 0.0, 0.01)
    assert math.hypot(*(odom[-1, :2] - poses[-1, :2])) > 4.0
    slam = ScanMatcherSLAM(preset("full"), GEOM, rng=np.random.default_rng(0))
    slam.reset(poses[0])
    for k, (p, o) in enumerate(zip(poses, odom)):
        slam.update(cast_scan(world, p, GEOM, np.random.default_rng(k), 0.01), o)
    assert slam.submap_slam.n_loop_closures >= 1
    assert slam.submap_slam.n_gated_closures >= 1
    assert math.hypot(*(slam.pose[:2] - poses[-1, :2])) <= 0.1
    traj = slam.trajectory()
    assert np.max(np.hypot(*(traj[:, :2] - poses[:, :2]).T)) <= 0.3
