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
from platoon_env.control.safety import governed_speed, peer_clearance, vouched_clearance
from platoon_env.core.localization import own_pose_estimate
from platoon_env.core.state import RecordInputs
from platoon_env.core.truth import true_track_append, true_track_errors
from platoon_env.sim.scanning import CLEARANCE_MARGIN_M, clearance_from
from platoon_env.sim.world import Encoders, Grid, MotionState, Realism, advance
from platoon_env.task.formation import setpoints_kernel
from platoon_env.util.geometry import relative1, wrap
from platoon_env.util.kernels import world_kernel
from platoon_env.util.packed import view2

__all__ = ["motion_kernel", "record_kernel", "task_kernel", "TTC_CAP_S"]

TTC_CAP_S = 999.0  # [s] time to collision reported when not closing in on anything


@njit(cache=True)
def _clearance_to_discs(x, y, theta, radius, xs, ys, rs):
    """Free distance [m] ahead of a robot at ``(x, y, theta)`` of ``radius`` before it comes within
    the margin of any disc at ``(xs[p], ys[p])`` of radius ``rs[p]`` in its way (1e9 when none is)."""
    c = math.cos(theta)
    sn = math.sin(theta)
    clear = 1e9
    for p in range(xs.shape[0]):
        dx = xs[p] - x
        dy = ys[p] - y
        px = c * dx + sn * dy
        py = -sn * dx + c * dy
        reach = radius + rs[p] + CLEARANCE_MARGIN_M
        if px > 0.0 and abs(py) < reach:
            clear = min(clear, px - math.sqrt(reach * reach - py * py))
    return clear


@njit(cache=True)
def _leader_command(e, ld, poses, radii, people, safety):
    """The scripted leader's command of world ``e`` (eq. 8 on its route, see
    :func:`platoon_env.control.leader.leader_command`), slowed by the speed governor (``safety`` =
    its parameters) for pedestrians and robots in its way: a follower standing on the route (one
    that stopped, blind) is not driven into when the leader comes round a loop. The leader is part
    of the world: it reads the truth."""
    route = view2(ld.routes_d, ld.routes_o, ld.routes_s, e)
    x, y, th = poses[e, 0, 0], poses[e, 0, 1], poses[e, 0, 2]
    v, w, hint, s, fin = leader_command(route[0], route[1], route[2], route[3], route[4], ld.hint[e],
                                        x, y, th, ld.speed[e], ld.k1, ld.k2)
    if v > 0.0:
        clear = _clearance_to_discs(x, y, th, radii[e, 0], poses[e, 1:, 0], poses[e, 1:, 1], radii[e, 1:])
        if people.shape[0]:
            clear = min(clear, _clearance_to_discs(x, y, th, radii[e, 0], people[:, 0], people[:, 1], people[:, 2]))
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
def _estimates(e, f, c, x, rec, look):
    """The record columns of what follower ``f`` of world ``e`` knows (``x`` the :data:`RecordInputs`):
    its own speed and pose estimate, the leader's broadcast speed, its errors on its own target path
    (paper eqs. 8, 9: y_d, theta_d, curvature, l_t - d2) and the lookahead points ``look``."""
    bd, es, pt, ep = x.bd, x.es, x.pt, x.ep
    r = f + 1
    ox, oy, oth = own_pose_estimate(es.mode, bd.poses[e, r], bd.odom[e, r], es.pose_at_scan[e, f],
                                    es.odom_at_scan[e, f])
    n = es.track_n[e, f]
    age = max(ep.time_s[e] - es.track_time[e, f, n - 1], 0.0)
    lat, dth, kap, gap, remaining = path_errors(pt.target[e, f], pt.n_target[e, f], pt.leader[e, f], pt.n_leader[e, f],
                                                pt.same[e, f], ox, oy, oth, es.leader_speed[e, f] * age,
                                                pt.lookahead_s, look)
    rec[c.time_s] = ep.time_s[e]
    rec[c.d1_m] = ep.d1[e, f]
    rec[c.d2_m] = ep.d2[e, f]
    rec[c.own_speed_mps] = bd.own_vel[e, r, 0]
    rec[c.own_yaw_rate_radps] = bd.own_vel[e, r, 1]
    rec[c.leader_speed_mps] = es.leader_speed[e, f]
    rec[c.path_lateral_error_m] = lat
    rec[c.path_heading_error_rad] = dth
    rec[c.path_curvature_per_m] = kap
    rec[c.gap_estimate_m] = gap
    rec[c.gap_error_estimate_m] = gap - ep.d2[e, f]
    rec[c.path_remaining_m] = remaining
    rec[c.leader_age_s] = age
    rec[c.est_x_m] = ox
    rec[c.est_y_m] = oy
    rec[c.est_theta_rad] = oth
    rec[c.leader_pose_uncertainty_m] = es.sigma[e, f, 1]
    rec[c.new_scan] = 1.0 if ep.new_scan[e] else 0.0


@njit(cache=True)
def _predecessor(e, f, x):
    """``(x, y, sigma, age)`` of what follower ``f`` knows of the robot ahead of it: the newest pose on
    its leader track for the first follower, its predecessor's broadcast for the others."""
    es = x.es
    if f == 0:
        n = es.track_n[e, f]
        return (es.leader_est[e, f, 0], es.leader_est[e, f, 1], es.sigma[e, f, 1],
                x.ep.time_s[e] - es.track_time[e, f, n - 1])
    return es.pred[e, f, 0], es.pred[e, f, 1], es.pred[e, f, 2], x.ep.time_s[e] - es.pred_stamp[e, f]


@njit(cache=True)
def _blind_scan_clearance(e, f, x):
    """What follower ``f``'s last scan that saw ahead leaves of its clearance, re-read from where
    its odometry says it is now (:func:`platoon_env.sim.scanning.clearance_from`)."""
    bd, es, sn = x.bd, x.es, x.sn
    r = f + 1
    o = es.odom_at_seen[e, f]
    dx, dy, dth = relative1(o[0], o[1], o[2], bd.odom[e, r, 0], bd.odom[e, r, 1], bd.odom[e, r, 2])
    nb = sn.n_beams[r]
    return clearance_from(sn.seen[e, f, :nb], sn.cos_b[r, :nb], sn.sin_b[r, :nb], sn.mount_x[r], sn.max_range[r],
                          bd.radii[e, r], dx, dy, dth)


@njit(cache=True)
def _sensing(e, f, c, x, rec):
    """The governor's view of follower ``f`` (:func:`platoon_env.control.safety.vouched_clearance`):
    whether its latest scan sees ahead, the clearance its scans leave it (the latest one's less the
    odometry distance driven since; blind, no more than the last one that saw re-read from here), its own-pose
    uncertainty (grown while blind), the gap to the robot ahead from that robot's broadcast and
    the clearance it can vouch for."""
    bd, es, sn = x.bd, x.es, x.sn
    r = f + 1
    g = sn.governor  # see Sensing: min valid, max sigma, drift/m, peer age, peer sigmas, trail tol, unmatched
    latest = max(es.clearance_at_scan[e, f] - (bd.travelled[e, r] - es.travelled_at_scan[e, f]), 0.0)
    sees = es.seeing[e, f]
    if sees:
        scan_clearance = latest
        sigma = es.sigma[e, f, 0]
    else:  # what the latest scan returns is real even when it is blind: never more than that
        scan_clearance = min(latest, _blind_scan_clearance(e, f, x))
        sigma = math.hypot(es.sigma[e, f, 0], g[2] * (bd.travelled[e, r] - es.travelled_at_seen[e, f]))
    lost = es.mode == 2 and (sigma > g[1] or bd.travelled[e, r] - es.travelled_at_match[e, f] > g[6])
    px, py, p_sigma, p_age = _predecessor(e, f, x)
    peer = -1.0
    if p_age <= g[3] and abs(rec[c.path_lateral_error_m]) <= g[5]:
        reach = bd.radii[e, r] + bd.radii[e, f] + CLEARANCE_MARGIN_M + g[4] * (sigma + p_sigma)
        peer = peer_clearance(rec[c.est_x_m], rec[c.est_y_m], rec[c.est_theta_rad], px, py, reach)
        if peer >= 0.0:
            peer = min(peer, latest)
    clearance = vouched_clearance(sees, scan_clearance, peer >= 0.0, peer, lost)
    speed = bd.own_vel[e, r, 0]
    rec[c.forward_valid] = sn.valid[e, r]
    rec[c.sees_ahead] = 1.0 if sees else 0.0
    rec[c.scan_clearance_m] = scan_clearance
    rec[c.peer_gap_m] = peer if peer >= 0.0 else TTC_CAP_S
    rec[c.peer_age_s] = min(max(p_age, 0.0), TTC_CAP_S)
    rec[c.pose_lost] = 1.0 if lost else 0.0
    rec[c.pose_uncertainty_m] = sigma
    rec[c.forward_clearance_m] = clearance
    rec[c.time_to_collision_s] = min(clearance / speed, TTC_CAP_S) if speed > 1e-6 else TTC_CAP_S


@njit(cache=True)
def _truth(e, f, c, x, rec):
    """The record columns of the truth of follower ``f``: its errors against the leader's true track
    and its own target path, its estimates' errors, what its laser sees of the leader, its pose."""
    bd, es, pt, tr = x.bd, x.es, x.pt, x.tr
    r = f + 1
    tx, ty, tth = bd.poses[e, r, 0], bd.poses[e, r, 1], bd.poses[e, r, 2]
    d1 = rec[c.d1_m]
    d2 = rec[c.d2_m]
    lateral, track_err, gap_err, hint = true_track_errors(tr.tt_x[e], tr.tt_y[e], tr.tt_s[e], tr.tt_n[e], tx, ty,
                                                          tr.hint[e, f], d1, d2)
    tr.hint[e, f] = hint
    seq = es.track_seq[e, f, es.track_n[e, f] - 1]
    visible = False
    for b in range(x.sn.hits.shape[2]):
        if x.sn.hits[e, r, b] == 0:
            visible = True
            break
    tp = pt.target[e, f]
    _, _, true_lat, _, _, _ = project_pose(tp[0], tp[1], tp[2], tp[3], tp[4], tx, ty, tth, 0, pt.n_target[e, f] - 1)
    rec[c.tracking_error_m] = track_err
    rec[c.lateral_offset_m] = lateral
    rec[c.gap_error_m] = gap_err
    rec[c.gap_m] = gap_err + d2
    rec[c.path_tracking_error_m] = abs(true_lat)
    rec[c.pose_error_m] = math.hypot(rec[c.est_x_m] - tx, rec[c.est_y_m] - ty)
    rec[c.heading_error_rad] = abs(wrap(rec[c.est_theta_rad] - tth))
    rec[c.leader_pose_error_m] = math.hypot(es.leader_est[e, f, 0] - tr.leader_truth[e, seq, 0],
                                            es.leader_est[e, f, 1] - tr.leader_truth[e, seq, 1])
    rec[c.leader_visible] = 1.0 if visible else 0.0
    rec[c.collided] = 1.0 if bd.collided[e, r] else 0.0
    rec[c.x_m] = tx
    rec[c.y_m] = ty
    rec[c.theta_rad] = tth
    rec[c.speed_mps] = bd.vels[e, r, 0]
    rec[c.yaw_rate_radps] = bd.vels[e, r, 1]


@njit(cache=True)
def _actions(e, f, c, ac, with_actions, rec):
    """The action columns: this step's actions (and the previous ones, updated) on a step; 0 at reset."""
    if not with_actions:
        rec[c.action_v] = 0.0
        rec[c.action_omega] = 0.0
        rec[c.action_change_sq] = 0.0
        return
    a0 = ac.now[e, f, 0]
    a1 = ac.now[e, f, 1]
    r0 = a0 - ac.prev[e, f, 0]
    r1 = a1 - ac.prev[e, f, 1]
    ac.prev[e, f, 0] = a0
    ac.prev[e, f, 1] = a1
    rec[c.action_v] = a0
    rec[c.action_omega] = a1
    rec[c.action_change_sq] = r0 * r0 + r1 * r1


@njit(cache=True)
def _scan_sectors(ranges, edges, max_range_m, out):
    """Sector minima of one scan divided by the maximum range."""
    for q in range(edges.shape[0] - 1):
        m = ranges[edges[q]]
        for b in range(edges[q] + 1, edges[q + 1]):
            m = min(m, ranges[b])
        out[q] = m / max_range_m


@njit(cache=True)
def _world_record(e, live, with_actions, c, x, out):
    out.ends[e] = x.ep.steps[e] >= x.ep.max_steps[e] or x.ep.leader_finished[e] or x.bd.collided[e, 0]
    for f in range(live.shape[1]):
        if not live[e, f]:
            continue
        rec = out.table[e, f]
        _estimates(e, f, c, x, rec, out.lookahead[e, f])
        _sensing(e, f, c, x, rec)
        _truth(e, f, c, x, rec)
        _actions(e, f, c, x.ac, with_actions, rec)
        if out.sectors.shape[2]:
            _scan_sectors(x.sn.ranges[e, f + 1], x.sn.sector_edges[f + 1], x.sn.max_range[f + 1], out.sectors[e, f])


@njit(cache=True)
def _world_record_entry(e, live, with_actions, c, ep, bd, es, pt, tr, sn, ac, out):
    _world_record(e, live, with_actions, c, RecordInputs(ep, bd, es, pt, tr, sn, ac), out)


@world_kernel
def record_kernel(active, live, with_actions, c, ep, bd, es, pt, tr, sn, ac, out):
    """The per-step record of every live follower of the ``active`` worlds, in parallel over worlds:
    ``c`` the record's :data:`~platoon_env.core.state.Columns`, then the bundles of
    :mod:`platoon_env.core.state` (episode, bodies, estimates, paths, truth, sensing, actions);
    writes ``out`` (:class:`~platoon_env.core.state.RecordArrays`; the scan sectors only when it has
    room for them). ``with_actions``: a step (the actions are applied ones), not a reset."""
    for i_w in prange(live.shape[0]):
        e = np.int64(i_w)
        if active[e]:
            _world_record_entry(e, live, with_actions, c, ep, bd, es, pt, tr, sn, ac, out)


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
