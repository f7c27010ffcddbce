"""Compiled per-step kernels of the batched simulator that belong to no single layer below it.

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
from platoon_env.sim.world import _advance
from platoon_env.task.formation import setpoints_kernel
from platoon_env.util.geometry import relative1, wrap
from platoon_env.util.kernels import world_kernel
from platoon_env.util.packed import view2

__all__ = ["motion_kernel", "observe_kernel", "INFO_FIELDS", "BOOL_INFO_FIELDS"]

#: columns of the per-follower info array written by :func:`observe_kernel` (floats; the flags are
#: 0/1) — the keys of ``info[agent]``
INFO_FIELDS = ("time_s", "tracking_error_m", "lateral_offset_m", "gap_error_m", "gap_m", "pose_error_m",
               "heading_error_rad", "leader_pose_error_m", "leader_visible", "collided", "d1_m", "d2_m", "new_scan",
               "path_tracking_error_m", "pose_uncertainty_m", "leader_pose_uncertainty_m", "leader_age_s",
               "path_remaining_m", "forward_clearance_m", "time_to_collision_s")
BOOL_INFO_FIELDS = ("leader_visible", "collided", "new_scan")
TTC_CAP_S = 999.0  # [s] time to collision reported when not closing in on anything


@njit(cache=True)
def _commands(e, live, actions, route, leader_hint, leader_s, leader_finished, leader_speed, k1, k2, poses,
              max_speed_mps, max_yaw_rate_radps, cmds, people, radii, safety):
    """Body-velocity commands of world ``e``: the scripted leader's (eq. 8 on its route, see
    :func:`platoon_env.control.leader.leader_command`, slowed for pedestrians in its way by the speed
    governor, ``safety`` = its parameters) and each live follower's action ``a`` in [-1, 1]^2
    scaled to ``(a0 * max speed, a1 * max yaw rate)``; followers no longer in the episode get 0."""
    v, w, hint, s, fin = leader_command(route[0], route[1], route[2], route[3], route[4], leader_hint[e],
                                        poses[e, 0, 0], poses[e, 0, 1], poses[e, 0, 2], leader_speed[e], k1, k2)
    if people.shape[0] and v > 0.0:  # the leader stops for pedestrians (it is part of the world: truth)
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
    leader_hint[e] = hint
    leader_s[e] = s
    leader_finished[e] = fin
    cmds[e, 0, 0] = v
    cmds[e, 0, 1] = w
    for f in range(live.shape[1]):
        if live[e, f]:
            a0 = min(max(actions[e, f, 0], -1.0), 1.0)
            a1 = min(max(actions[e, f, 1], -1.0), 1.0)
            cmds[e, f + 1, 0] = a0 * max_speed_mps
            cmds[e, f + 1, 1] = a1 * max_yaw_rate_radps
        else:
            cmds[e, f + 1, 0] = 0.0
            cmds[e, f + 1, 1] = 0.0


@njit(cache=True)
def _after_motion(e, steps, time_s, dt, steps_per_scan, poses, odom, odom_prev, own_vel, tt_x, tt_y, tt_s, tt_n,
                  ph_start, ph_d1, ph_d2, ph_n, ph_rates, d1, d2, new_scan, travelled):
    """After the motion of world ``e``: the clock, the leader's true track, every robot's speed and
    yaw rate from its odometry increment, the formation set-points at the new time and whether a
    scan period ends now; ``travelled`` accumulates each robot's odometry distance."""
    steps[e] += 1
    time_s[e] = steps[e] * dt
    tt_n[e] = true_track_append(tt_x[e], tt_y[e], tt_s[e], tt_n[e], poses[e, 0, 0], poses[e, 0, 1])
    for r in range(poses.shape[1]):
        ix, _, ith = relative1(odom_prev[e, r, 0], odom_prev[e, r, 1], odom_prev[e, r, 2], odom[e, r, 0],
                               odom[e, r, 1], odom[e, r, 2])
        own_vel[e, r, 0] = ix / dt
        own_vel[e, r, 1] = ith / dt
        travelled[e, r] += abs(ix)
        for q in range(3):
            odom_prev[e, r, q] = odom[e, r, q]
    setpoints_kernel(ph_start[e], ph_d1[e], ph_d2[e], ph_n[e], ph_rates[e, 0], ph_rates[e, 1], time_s[e], d1[e], d2[e])
    new_scan[e] = steps[e] % steps_per_scan == 0


@world_kernel
def motion_kernel(active, live, actions, routes_d, routes_o, routes_s, leader_hint, leader_s, leader_finished,
                  leader_speed, k1, k2, max_speed, max_yaw_rate, cmds, poses, vels, odom, collided, sub_dt, noise,
                  odo, robot, blocked_d, blocked_o, blocked_s, res, ox, oy, radii, steps, time_s, dt, steps_per_scan,
                  odom_prev, own_vel, tt_x, tt_y, tt_s, tt_n, ph_start, ph_d1, ph_d2, ph_n, ph_rates, d1, d2,
                  new_scan, act, gains, gm, slip_u, slip, slip_par, people, travelled, safety):
    """One control period of the motion of every ``active`` world, in parallel over worlds:
    commands, the exact-arc sub-steps with collisions and odometry
    (:func:`platoon_env.sim.world._advance`; ``odo`` = (variance per metre, left and right scale
    errors), ``robot`` = (track width, max speed, max yaw rate, max acceleration, max yaw
    acceleration, max wheel speed); the actuation noise, slip and pedestrian arguments as there,
    per world), then the bookkeeping of :func:`_after_motion`. Each world's route ``(5, n)`` and
    occupancy grid are packed arrays (:mod:`platoon_env.util.packed`)."""
    for i_w in prange(poses.shape[0]):
        e = np.int64(i_w)
        if not active[e]:
            new_scan[e] = False
            continue
        route = view2(routes_d, routes_o, routes_s, e)
        _commands(e, live, actions, route, leader_hint, leader_s, leader_finished, leader_speed, k1, k2, poses,
                  max_speed, max_yaw_rate, cmds, people[e], radii, safety)
        moving = ~collided[e]
        blocked = view2(blocked_d, blocked_o, blocked_s, e)
        _advance(poses[e], vels[e], odom[e], cmds[e], moving, collided[e], sub_dt, noise[e], odo[0], odo[1], odo[2],
                 robot[0], robot[1], robot[2], robot[3], robot[4], robot[5], blocked, res[e], ox[e], oy[e], radii[e],
                 act[e], gains[e], gm, slip_u[e], slip[e], slip_par, people[e])
        _after_motion(e, steps, time_s, dt, steps_per_scan, poses, odom, odom_prev, own_vel, tt_x, tt_y, tt_s, tt_n,
                      ph_start, ph_d1, ph_d2, ph_n, ph_rates, d1, d2, new_scan, travelled)


@world_kernel
def observe_kernel(active, live, mode, actions, prev_action, poses, odom, collided, own_vel, d1, d2, time_s, steps,
                   max_steps, leader_finished, pose_at_scan, odom_at_scan, leader_est, leader_speed, track_time,
                   track_seq, track_n, leader_truth, nav_target, nav_leader, nav_nt, nav_nl, nav_same, lookahead_s,
                   tt_x, tt_y, tt_s, tt_n, truth_hint, scan_ranges, scan_hits, new_scan, include_scan, safety,
                   sector_edges, max_range_m, obs_low, obs_high, rew, with_reward, travelled, clearance_at_scan,
                   travelled_at_scan, sigma, out_obs, out_reward, out_term, out_trunc, out_info):
    """Observations, rewards, termination flags and infos of every live follower of the active
    worlds (see the env docstring for their definitions). ``rew`` holds the reward weights
    ``(alive, tracking, gap, effort, rate, collision penalty, error clip)``; ``out_info (E, F, K)``
    the columns :data:`INFO_FIELDS`. ``safety`` adds the governor's inputs to the observation: the
    forward clearance is the one measured on the latest scan (``clearance_at_scan``) less what the
    follower drove since (``travelled - travelled_at_scan``, odometry). ``sigma (E, F, 2)`` are
    the own and leader pose uncertainties. Without ``with_reward`` (at reset) no reward or flag is
    written and the previous actions are left alone."""
    n_look = lookahead_s.shape[0]
    n_sectors = sector_edges.shape[0] - 1
    n_named = 12 if safety else 9
    for e in prange(live.shape[0]):
        if not active[e]:
            continue
        end = steps[e] >= max_steps[e] or leader_finished[e] or collided[e, 0]
        look = np.empty((n_look, 2))
        obs = np.empty(out_obs.shape[2])
        for f in range(live.shape[1]):
            if not live[e, f]:
                continue
            r = f + 1
            tx, ty, tth = poses[e, r, 0], poses[e, r, 1], poses[e, r, 2]
            ox, oy, oth = own_pose_estimate(mode, poses[e, r], odom[e, r], pose_at_scan[e, f], odom_at_scan[e, f])
            n = track_n[e, f]
            age = max(time_s[e] - track_time[e, f, n - 1], 0.0)
            advance = leader_speed[e, f] * age
            tp = nav_target[e, f]
            lp = nav_leader[e, f]
            lat, dth, kap, gap, remaining = path_errors(tp[0], tp[1], tp[2], tp[3], tp[4], nav_nt[e, f], lp[0], lp[1],
                                                        lp[2], lp[3], lp[4], nav_nl[e, f], nav_same[e, f], ox, oy, oth,
                                                        advance, lookahead_s, look)
            clearance = max(clearance_at_scan[e, f] - (travelled[e, r] - travelled_at_scan[e, f]), 0.0)
            obs[0] = own_vel[e, r, 0]
            obs[1] = own_vel[e, r, 1]
            obs[2] = leader_speed[e, f]
            obs[3] = d1[e, f]
            obs[4] = d2[e, f]
            obs[5] = lat
            obs[6] = dth
            obs[7] = kap
            obs[8] = gap - d2[e, f]
            if safety:
                obs[9] = remaining
                obs[10] = clearance
                obs[11] = age
            for q in range(n_look):
                obs[n_named + 2 * q] = look[q, 0]
                obs[n_named + 1 + 2 * q] = look[q, 1]
            if include_scan:
                base = n_named + 2 * n_look
                for q in range(n_sectors):
                    lo = sector_edges[q]
                    hi = sector_edges[q + 1]
                    m = scan_ranges[e, r, lo]
                    for b in range(lo + 1, hi):
                        m = min(m, scan_ranges[e, r, b])
                    obs[base + q] = m / max_range_m
            for q in range(obs.shape[0]):
                out_obs[e, f, q] = np.float32(min(max(obs[q], np.float64(obs_low[q])), np.float64(obs_high[q])))
            # true errors and the rest of the info
            lateral, track_err, gap_err, hint = true_track_errors(tt_x[e], tt_y[e], tt_s[e], tt_n[e], tx, ty,
                                                                  truth_hint[e, f], d1[e, f], d2[e, f])
            truth_hint[e, f] = hint
            seq = track_seq[e, f, n - 1]
            lead_err = math.hypot(leader_est[e, f, 0] - leader_truth[e, seq, 0],
                                  leader_est[e, f, 1] - leader_truth[e, seq, 1])
            visible = False
            for b in range(scan_hits.shape[2]):
                if scan_hits[e, r, b] == 0:
                    visible = True
                    break
            hit = collided[e, r]
            _, _, true_lat, _, _, _ = project_pose(tp[0], tp[1], tp[2], tp[3], tp[4], tx, ty, tth, 0, nav_nt[e, f] - 1)
            speed = own_vel[e, r, 0]
            info = out_info[e, f]
            info[0] = time_s[e]
            info[1] = track_err
            info[2] = lateral
            info[3] = gap_err
            info[4] = gap_err + d2[e, f]
            info[5] = math.hypot(ox - tx, oy - ty)
            info[6] = abs(wrap(oth - tth))
            info[7] = lead_err
            info[8] = 1.0 if visible else 0.0
            info[9] = 1.0 if hit else 0.0
            info[10] = d1[e, f]
            info[11] = d2[e, f]
            info[12] = 1.0 if new_scan[e] else 0.0
            info[13] = abs(true_lat)
            info[14] = sigma[e, f, 0]
            info[15] = sigma[e, f, 1]
            info[16] = age
            info[17] = remaining
            info[18] = clearance
            info[19] = min(clearance / speed, TTC_CAP_S) if speed > 1e-6 else TTC_CAP_S
            if not with_reward:
                continue
            # reward (true errors, clipped)
            e_t = min(track_err, rew[6])
            e_g = min(abs(gap_err), rew[6])
            a0 = actions[e, f, 0]
            a1 = actions[e, f, 1]
            r0 = a0 - prev_action[e, f, 0]
            r1 = a1 - prev_action[e, f, 1]
            prev_action[e, f, 0] = a0
            prev_action[e, f, 1] = a1
            value = rew[0] - rew[1] * e_t * e_t - rew[2] * e_g * e_g - rew[3] * a1 ** 2 - rew[4] * (r0 * r0 + r1 * r1)
            if hit:
                value -= rew[5]
            out_reward[e, f] = value
            out_term[e, f] = hit
            out_trunc[e, f] = end and not hit
