"""Compiled per-step kernels of the batched simulator that belong to no single layer below it:
the motion of every world, the per-step record (:mod:`platoon_env.task.record`) and the compiled
default task (observation gather, reward terms, termination).

Each runs over the worlds of a batch in parallel (``prange``); worlds are independent, so results
do not depend on the number of threads. The kernels of the layers themselves (physics, lidar,
paths, tracks, laws) live in their modules and are called from here.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from platoon_env.control.leader import leader_command
from platoon_env.control.navigator import path_errors
from platoon_env.control.path import project_pose
from platoon_env.control.safety import governed_speed
from platoon_env.core.localization import own_pose_estimate
from platoon_env.core.truth import true_track_append, true_track_errors
from platoon_env.sim.scanning import CLEARANCE_MARGIN_M
from platoon_env.sim.world import Encoders, Grid, MotionState, Realism, advance
from platoon_env.task.formation import setpoints_kernel
from platoon_env.util.geometry import relative1, wrap
from platoon_env.util.kernels import world_kernel
from platoon_env.util.packed import view2

__all__ = ["motion_kernel", "record_kernel", "task_kernel", "TTC_CAP_S"]

TTC_CAP_S = 999.0  # [s] time to collision reported when not closing in on anything


@njit(cache=True)
def _leader_command(e, ld, poses, radii, people, safety):
    """The scripted leader's command of world ``e`` (eq. 8 on its route, see
    :func:`platoon_env.control.leader.leader_command`), slowed for pedestrians in its way by the
    speed governor (``safety`` = its parameters; the leader is part of the world: truth)."""
    route = view2(ld.routes_d, ld.routes_o, ld.routes_s, e)
    v, w, hint, s, fin = leader_command(route[0], route[1], route[2], route[3], route[4], ld.hint[e],
                                        poses[e, 0, 0], poses[e, 0, 1], poses[e, 0, 2], ld.speed[e], ld.k1, ld.k2)
    if people.shape[0] and v > 0.0:
        c = math.cos(poses[e, 0, 2])
        sn = math.sin(poses[e, 0, 2])
        clear = 1e9
        for p in range(people.shape[0]):
            dx = people[p, 0] - poses[e, 0, 0]
            dy = people[p, 1] - poses[e, 0, 1]
            px = c * dx + sn * dy
            py = -sn * dx + c * dy
            reach = radii[e, 0] + people[p, 2] + CLEARANCE_MARGIN_M
            if px > 0.0 and abs(py) < reach:
                clear = min(clear, px - math.sqrt(reach * reach - py * py))
        allowed = governed_speed(1e9, max(clear, 0.0), safety[0], safety[1], safety[2], safety[3])
        if allowed < v:
            scale = allowed / v
            v *= scale
            w *= scale
    ld.hint[e] = hint
    ld.s[e] = s
    ld.finished[e] = fin
    return v, w


@njit(cache=True)
def _commands(e, live, actions, ld, bd, lim, safety, people):
    """Body-velocity commands ``(R, 2)`` of world ``e``: the leader's, and each live follower's
    action ``a`` in [-1, 1]^2 scaled by its own robot's limits to ``(a0 * max speed, a1 * max yaw
    rate)``; followers no longer in the episode get 0."""
    cmds = np.zeros((bd.poses.shape[1], 2))
    v, w = _leader_command(e, ld, bd.poses, bd.radii, people, safety)
    cmds[0, 0] = v
    cmds[0, 1] = w
    for f in range(live.shape[1]):
        if live[e, f]:
            a0 = min(max(actions[e, f, 0], -1.0), 1.0)
            a1 = min(max(actions[e, f, 1], -1.0), 1.0)
            cmds[f + 1, 0] = a0 * lim.max_speed[f + 1]
            cmds[f + 1, 1] = a1 * lim.max_yaw_rate[f + 1]
    return cmds


@njit(cache=True)
def _after_motion(e, ep, bd, tr, fm, prm):
    """After the motion of world ``e``: the clock, the leader's true track, every robot's speed and
    yaw rate from its odometry increment, the formation set-points at the new time and whether a
    scan period ends now; ``travelled`` accumulates each robot's odometry distance."""
    dt = prm.dt
    ep.steps[e] += 1
    ep.time_s[e] = ep.steps[e] * dt
    tr.tt_n[e] = true_track_append(tr.tt_x[e], tr.tt_y[e], tr.tt_s[e], tr.tt_n[e], bd.poses[e, 0, 0], bd.poses[e, 0, 1])
    odom, prev = bd.odom, bd.odom_prev
    for r in range(bd.poses.shape[1]):
        ix, _, ith = relative1(prev[e, r, 0], prev[e, r, 1], prev[e, r, 2], odom[e, r, 0], odom[e, r, 1], odom[e, r, 2])
        bd.own_vel[e, r, 0] = ix / dt
        bd.own_vel[e, r, 1] = ith / dt
        bd.travelled[e, r] += abs(ix)
        for q in range(3):
            prev[e, r, q] = odom[e, r, q]
    setpoints_kernel(fm.start[e], fm.d1[e], fm.d2[e], fm.n[e], fm.rates[e, 0], fm.rates[e, 1], ep.time_s[e], ep.d1[e],
                     ep.d2[e])
    ep.new_scan[e] = ep.steps[e] % prm.steps_per_scan == 0


@njit(cache=True)
def _world_motion(e, live, actions, ld, bd, ep, fm, tr, prm, lim, grids, dist):
    """One control period of world ``e`` (see :func:`motion_kernel`)."""
    people = dist.people[e]
    cmds = _commands(e, live, actions, ld, bd, lim, prm.safety, people)
    st = MotionState(bd.poses[e], bd.vels[e], bd.odom[e], bd.collided[e], bd.radii[e])
    enc = Encoders(dist.noise[e], prm.odo[0], prm.odo[1], prm.odo[2])
    grid = Grid(view2(grids.blocked_d, grids.blocked_o, grids.blocked_s, e), grids.res[e], grids.ox[e], grids.oy[e])
    realism = Realism(dist.act[e], dist.gains[e], dist.gm, dist.slip_u[e], dist.slip[e], dist.slip_par, people)
    advance(st, cmds, ~bd.collided[e], prm.sub_dt, enc, lim, grid, realism)
    _after_motion(e, ep, bd, tr, fm, prm)


@world_kernel
def motion_kernel(active, live, actions, ld, bd, ep, fm, tr, prm, lim, grids, dist):
    """One control period of the motion of every ``active`` world, in parallel over worlds: the
    commands (:func:`_commands`), the exact-arc sub-steps with collisions and odometry
    (:func:`platoon_env.sim.world.advance`), then the bookkeeping of :func:`_after_motion`.

    Bundles (:mod:`platoon_env.core.state`): ``ld`` the leaders (:data:`LeaderState`), ``bd`` the
    bodies, ``ep`` the episode, ``fm`` the formation schedules, ``tr`` the true tracks, ``prm`` the
    :data:`MotionParams`, ``lim`` each robot's :data:`~platoon_env.sim.world.RobotLimits`, ``grids``
    each world's occupancy grid and ``dist`` the :data:`Disturbances` (encoder noise, realism)."""
    for i_w in prange(live.shape[0]):
        e = np.int64(i_w)
        if active[e]:
            _world_motion(e, live, actions, ld, bd, ep, fm, tr, prm, lim, grids, dist)
        else:
            _no_scan(e, ep.new_scan)


@njit(cache=True)
def _no_scan(e, new_scan):
    new_scan[e] = False


@njit(cache=True)
def _follower_record(e, f, c, ep, bd, es, pt, tr, sc, ac, with_actions, rec, look):
    """Row ``rec`` (the record columns ``c``) and lookahead points ``look (P, 2)`` of follower ``f``
    of world ``e`` (see :mod:`platoon_env.task.record` for the definitions); with ``with_actions``
    the action columns from this step's actions and the previous ones (updated)."""
    r = f + 1
    tx, ty, tth = bd.poses[e, r, 0], bd.poses[e, r, 1], bd.poses[e, r, 2]
    ox, oy, oth = own_pose_estimate(es.mode, bd.poses[e, r], bd.odom[e, r], es.pose_at_scan[e, f],
                                    es.odom_at_scan[e, f])
    n = es.track_n[e, f]
    age = max(ep.time_s[e] - es.track_time[e, f, n - 1], 0.0)
    advance = es.leader_speed[e, f] * age
    tp = pt.target[e, f]
    lp = pt.leader[e, f]
    lat, dth, kap, gap, remaining = path_errors(tp[0], tp[1], tp[2], tp[3], tp[4], pt.n_target[e, f], lp[0], lp[1],
                                                lp[2], lp[3], lp[4], pt.n_leader[e, f], pt.same[e, f], ox, oy, oth,
                                                advance, pt.lookahead_s, look)
    clearance = max(es.clearance_at_scan[e, f] - (bd.travelled[e, r] - es.travelled_at_scan[e, f]), 0.0)
    d1 = ep.d1[e, f]
    d2 = ep.d2[e, f]
    lateral, track_err, gap_err, hint = true_track_errors(tr.tt_x[e], tr.tt_y[e], tr.tt_s[e], tr.tt_n[e], tx, ty,
                                                          tr.hint[e, f], d1, d2)
    tr.hint[e, f] = hint
    seq = es.track_seq[e, f, n - 1]
    visible = False
    for b in range(sc.hits.shape[2]):
        if sc.hits[e, r, b] == 0:
            visible = True
            break
    _, _, true_lat, _, _, _ = project_pose(tp[0], tp[1], tp[2], tp[3], tp[4], tx, ty, tth, 0, pt.n_target[e, f] - 1)
    speed = bd.own_vel[e, r, 0]
    rec[c.time_s] = ep.time_s[e]
    rec[c.d1_m] = d1
    rec[c.d2_m] = d2
    rec[c.own_speed_mps] = speed
    rec[c.own_yaw_rate_radps] = bd.own_vel[e, r, 1]
    rec[c.leader_speed_mps] = es.leader_speed[e, f]
    rec[c.path_lateral_error_m] = lat
    rec[c.path_heading_error_rad] = dth
    rec[c.path_curvature_per_m] = kap
    rec[c.gap_estimate_m] = gap
    rec[c.gap_error_estimate_m] = gap - d2
    rec[c.path_remaining_m] = remaining
    rec[c.forward_clearance_m] = clearance
    rec[c.leader_age_s] = age
    rec[c.time_to_collision_s] = min(clearance / speed, TTC_CAP_S) if speed > 1e-6 else TTC_CAP_S
    rec[c.est_x_m] = ox
    rec[c.est_y_m] = oy
    rec[c.est_theta_rad] = oth
    rec[c.pose_uncertainty_m] = es.sigma[e, f, 0]
    rec[c.leader_pose_uncertainty_m] = es.sigma[e, f, 1]
    rec[c.new_scan] = 1.0 if ep.new_scan[e] else 0.0
    rec[c.tracking_error_m] = track_err
    rec[c.lateral_offset_m] = lateral
    rec[c.gap_error_m] = gap_err
    rec[c.gap_m] = gap_err + d2
    rec[c.path_tracking_error_m] = abs(true_lat)
    rec[c.pose_error_m] = math.hypot(ox - tx, oy - ty)
    rec[c.heading_error_rad] = abs(wrap(oth - tth))
    rec[c.leader_pose_error_m] = math.hypot(es.leader_est[e, f, 0] - tr.leader_truth[e, seq, 0],
                                            es.leader_est[e, f, 1] - tr.leader_truth[e, seq, 1])
    rec[c.leader_visible] = 1.0 if visible else 0.0
    rec[c.collided] = 1.0 if bd.collided[e, r] else 0.0
    rec[c.x_m] = tx
    rec[c.y_m] = ty
    rec[c.theta_rad] = tth
    rec[c.speed_mps] = bd.vels[e, r, 0]
    rec[c.yaw_rate_radps] = bd.vels[e, r, 1]
    if with_actions:
        a0 = ac.now[e, f, 0]
        a1 = ac.now[e, f, 1]
        r0 = a0 - ac.prev[e, f, 0]
        r1 = a1 - ac.prev[e, f, 1]
        ac.prev[e, f, 0] = a0
        ac.prev[e, f, 1] = a1
        rec[c.action_v] = a0
        rec[c.action_omega] = a1
        rec[c.action_change_sq] = r0 * r0 + r1 * r1
    else:
        rec[c.action_v] = 0.0
        rec[c.action_omega] = 0.0
        rec[c.action_change_sq] = 0.0


@njit(cache=True)
def _scan_sectors(ranges, edges, max_range_m, out):
    """Sector minima of one scan divided by the maximum range."""
    for q in range(edges.shape[0] - 1):
        m = ranges[edges[q]]
        for b in range(edges[q] + 1, edges[q + 1]):
            m = min(m, ranges[b])
        out[q] = m / max_range_m


@njit(cache=True)
def _world_record(e, live, with_actions, c, ep, bd, es, pt, tr, sc, ac, out):
    out.ends[e] = ep.steps[e] >= ep.max_steps[e] or ep.leader_finished[e] or bd.collided[e, 0]
    for f in range(live.shape[1]):
        if live[e, f]:
            _follower_record(e, f, c, ep, bd, es, pt, tr, sc, ac, with_actions, out.table[e, f], out.lookahead[e, f])
            if out.sectors.shape[2]:
                _scan_sectors(sc.ranges[e, f + 1], sc.sector_edges[f + 1], sc.max_range[f + 1], out.sectors[e, f])


@world_kernel
def record_kernel(active, live, with_actions, c, ep, bd, es, pt, tr, sc, ac, out):
    """The per-step record of every live follower of the ``active`` worlds, in parallel over worlds:
    ``c`` the record's :data:`~platoon_env.core.state.Columns`, then the bundles of
    :mod:`platoon_env.core.state` (episode, bodies, estimates, paths, truth, scans, actions); writes
    ``out`` (:class:`~platoon_env.core.state.RecordArrays`; the scan sectors only when it has room
    for them). ``with_actions``: a step (the actions are applied ones), not a reset."""
    for i_w in prange(live.shape[0]):
        e = np.int64(i_w)
        if active[e]:
            _world_record(e, live, with_actions, c, ep, bd, es, pt, tr, sc, ac, out)


@njit(cache=True)
def _world_task(e, live, with_reward, c, rec, spec, out):
    """The compiled default task for the live followers of world ``e``."""
    d = spec.gather_kind.shape[0]
    clip = spec.weights[6]
    w = spec.weights
    for f in range(live.shape[1]):
        if not live[e, f]:
            continue
        row = rec.table[e, f]
        for q in range(d):
            kind = spec.gather_kind[q]
            if kind < 0:
                continue
            k = spec.gather_index[q]
            if kind == 0:
                v = row[k]
            elif kind == 1:
                v = rec.lookahead[e, f, k // 2, k % 2]
            else:
                v = rec.sectors[e, f, k]
            out.obs[e, f, q] = np.float32(min(max(v, np.float64(spec.low[q])), np.float64(spec.high[q])))
        if not with_reward:
            continue
        e_t = min(row[c.tracking_error_m], clip)
        e_g = min(abs(row[c.gap_error_m]), clip)
        hit = row[c.collided] != 0.0
        terms = out.terms[e, f]
        terms[0] = w[0]
        terms[1] = -(w[1] * e_t * e_t)
        terms[2] = -(w[2] * e_g * e_g)
        terms[3] = -(w[3] * row[c.action_omega] ** 2)
        terms[4] = -(w[4] * row[c.action_change_sq])
        terms[5] = -w[5] if hit else 0.0
        value = terms[0] + terms[1] + terms[2] + terms[3] + terms[4]
        if hit:
            value += terms[5]
        out.reward[e, f] = value
        out.terminated[e, f] = hit
        out.truncated[e, f] = rec.ends[e] and not hit


@world_kernel
def task_kernel(active, live, with_reward, c, rec, spec, out):
    """The compiled default task of every live follower of the ``active`` worlds: the observation
    entries that are record columns, lookahead points or scan sectors, clipped to their bounds
    (float32); with ``with_reward`` the weighted compiled reward terms (``spec.weights``: alive,
    tracking, gap, effort, rate, collision, then the error clip), their sum, and the compiled
    rules (``collision`` terminates, ``episode_end`` truncates)."""
    for i_w in prange(live.shape[0]):
        e = np.int64(i_w)
        if active[e]:
            _world_task(e, live, with_reward, c, rec, spec, out)
