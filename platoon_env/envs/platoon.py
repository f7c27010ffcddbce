"""The PettingZoo parallel environment: the data flow of one step reads top to bottom in
:meth:`PlatoonParallelEnv.step`: actions -> robots move -> scans -> broadcast -> localisation
per follower -> target paths -> observations, rewards, infos."""

from __future__ import annotations

import functools
from typing import Any

import numpy as np
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv

from platoon_env.comms import BroadcastChannel, LeaderBroadcast
from platoon_env.config import EnvConfig
from platoon_env.control.navigator import FollowerNavigator
from platoon_env.envs.spaces import MIN_GAP_BOUND_M, ActionScaler, ObservationLayout
from platoon_env.geometry import relative, wrap_angle
from platoon_env.leader import ScriptedLeader
from platoon_env.localization import PREHISTORY_SPACING_M, Localizer, make_localizer
from platoon_env.metrics import TrueLeaderTrack
from platoon_env.scenarios import Scenario, make_scenario
from platoon_env.sim.world import World

__all__ = ["PlatoonParallelEnv"]

_PREHISTORY_EXTRA_M = 3.0  # [m] assumed straight track behind the last follower at the start


def validated_action(agent: str, action) -> np.ndarray:
    """``action`` as a float64 ``(2,)`` array clipped to [-1, 1]; a wrong shape or a non-finite
    value raises ``ValueError`` naming the agent and the value."""
    a = np.asarray(action, dtype=np.float64).reshape(-1)
    if a.shape != (2,):
        raise ValueError(f"action of {agent!r} must have shape (2,), got {np.shape(action)}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"action of {agent!r} must be finite, got {a.tolist()}")
    return np.clip(a, -1.0, 1.0)


class PlatoonParallelEnv(ParallelEnv):
    """Leader-follower platooning of differential-drive robots (Esaka et al.), PettingZoo parallel API.

    A scripted leader (robot 0, part of the world) drives the scenario's route and broadcasts,
    every scan period, its laser scan, odometry and speed. Each follower (an agent) estimates its
    own pose and the leader's track (``localization``), builds its target path from that track (knots
    offset by the formation offset ``d1``, smoothed cubic spline, §4.1) and must drive along it
    keeping the gap ``d2`` to the leader.

    **Agents**: ``follower_1`` ... ``follower_n`` (``n_followers``, 2 in the paper).

    **Action** (per agent): ``Box(-1, 1, (2,), float32)``, scaled to the body-velocity command
    ``v = a[0] * robot.max_speed_mps`` (0.5 m/s) and ``omega = a[1] * robot.max_yaw_rate_radps``
    (1.5 rad/s). Finite values outside [-1, 1] are clipped; non-finite values raise ``ValueError``.
    The robot then follows the command within its acceleration and wheel-speed limits.

    **Observation** (per agent): ``Box(float32)``, everything from the follower's *estimates*
    (never the true state):

    =====  ===================  ======  =====================================================
    index  name                 unit    meaning
    =====  ===================  ======  =====================================================
    0      own_speed            m/s     own linear speed from wheel odometry
    1      own_yaw_rate         rad/s   own yaw rate from wheel odometry
    2      leader_speed         m/s     leader speed ``v_t`` from its latest broadcast
    3      offset_setpoint      m       formation offset ``d1`` (positive = left)
    4      gap_setpoint         m       formation gap ``d2``
    5      lateral_error        m       ``y_d``, lateral error from the target path (left +)
    6      heading_error        rad     ``theta_d``, own heading minus path heading
    7      path_curvature       1/m     target-path curvature at the projection, ``1/rho_d``
    8      gap_error            m       ``l_t - d2``, gap along the leader's track minus ``d2``
    9..    lookahead x, y       m       ``lookahead_points`` (5) target-path points every
                                        ``lookahead_spacing_m`` (0.5 m) ahead, own frame
    ..     scan (optional)      -       ``observation.include_scan``: own scan reduced to
                                        ``scan_sectors`` minima, divided by the max range
    =====  ===================  ======  =====================================================

    Values are clipped to the space's bounds. Names and slices: ``env.layout``.

    **Reward** (per agent, per step, from the *true* errors, see
    :class:`platoon_env.config.RewardConfig`)::

        r = alive_bonus - 10 e_track^2 - 10 e_gap^2 - 0.01 a_omega^2 - 0.05 |a - a_prev|^2 - 1000 [collided]

    **Episode end**: an agent is *terminated* when it collides (with a wall or a robot: both robots
    of a robot-robot contact are stopped, whichever moved into whom, and each follower involved is
    terminated); all are *truncated* at ``max_cycles`` steps, at the end of the scenario (722 s in
    ``"paper"``), or when the leader is stopped by a follower running into it.

    **Info** (per agent, every step): ``time_s``; ``tracking_error_m`` (``|y - d1|``, true);
    ``lateral_offset_m`` (true signed ``y``); ``gap_error_m`` (true ``l - d2``, signed); ``gap_m``;
    ``pose_error_m`` and ``heading_error_rad`` (own estimate vs truth; 0 with ground truth);
    ``leader_pose_error_m`` (latest leader-track pose vs the leader's truth at that scan);
    ``leader_visible`` (the follower's latest scan has a beam on the leader's body); ``collided``;
    ``d1_m``, ``d2_m`` (set-points); ``new_scan`` (a scan period ended this step).

    **Timing**: one step is ``control_period_s`` (0.1 s), integrated in ``physics_substeps`` exact
    arc sub-steps; scans and broadcasts every ``scan_period_s`` (0.3 s), i.e. every third step. A
    first scan is taken at ``reset``.

    **Arguments**: the fields of :class:`platoon_env.config.EnvConfig` as keywords (``scenario``,
    ``n_followers``, ``localization`` in ``"ground_truth" | "odometry" | "slam"``,
    ``control_period_s``, ``scan_period_s``, ``physics_substeps``, ``max_cycles``, ``robot``,
    ``laser``, ``odometry``, ``comms``, ``gains``, ``path``, ``reward``, ``observation``, ``slam``),
    or ``config=EnvConfig(...)``; plus ``render_mode`` in ``None | "rgb_array" | "human"``.

    **Inspecting the truth** (for tests and plots, never for policies): ``env.world`` is the
    :class:`platoon_env.sim.world.World`: ``env.world.poses`` (true poses, row 0 the leader),
    ``env.world.last_scan.ranges_m`` / ``.hit_robot`` (latest raw scans), ``env.world.beam_angles_rad``;
    ``env.true_leader_track``; ``env.localizers[agent]`` and ``env.navigators[agent]`` hold each
    follower's estimates and target path.
    """

    metadata = {"name": "platoon_v0", "render_modes": ["human", "rgb_array"], "render_fps": 10,
                "is_parallelizable": True}

    def __init__(self, config: EnvConfig | None = None, render_mode: str | None = None, **kwargs: Any) -> None:
        if config is not None and kwargs:
            raise TypeError(f"pass either config=EnvConfig(...) or keyword fields, not both (got {sorted(kwargs)})")
        self.config = config if config is not None else EnvConfig(**kwargs)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}")
        self.render_mode = render_mode
        cfg = self.config
        # "human" playback in simulated time: one frame per control period
        self.metadata = {**type(self).metadata, "render_fps": 1.0 / cfg.control_period_s}
        self._np_random, self._np_random_seed = seeding.np_random(None)
        self._seeded = False
        # the scenario fixes the number of followers; a probe build gives the agents and spaces
        probe = make_scenario(cfg.scenario, np.random.default_rng(0), cfg.n_followers)
        self.n_followers = probe.n_followers
        self.possible_agents = [f"follower_{k + 1}" for k in range(self.n_followers)]
        self.agents: list[str] = []
        # gap bounds cover this scenario's set-points with room for transients (and any seed of
        # "random": at most 2.5 m + 2 m per further follower)
        max_d2 = max(max(p.d2_m) for p in probe.schedule.phases)
        gap_bound = max(MIN_GAP_BOUND_M, 2.0 * max_d2, 2.5 * self.n_followers + 2.0)
        self.layout = ObservationLayout(cfg.observation, cfg.robot, gap_bound)
        self.scaler = ActionScaler(cfg.robot)
        self._obs_space = self.layout.space()
        self._act_space = self.scaler.space()
        self._obs_low, self._obs_high = self.layout.bounds()
        self.scenario: Scenario = probe
        self._static_scenario = cfg.scenario != "random"
        self.world: World | None = None
        self.leader: ScriptedLeader | None = None
        self.channel = BroadcastChannel(cfg.comms, self.n_followers)
        self.localizers: dict[str, Localizer] = {}
        self.navigators: dict[str, FollowerNavigator] = {
            a: FollowerNavigator(cfg.path, cfg.observation) for a in self.possible_agents}
        self.true_leader_track = TrueLeaderTrack()
        self._renderer = None
        self.time_s = 0.0
        self.steps = 0

    # ------------------------------------------------------------------ spaces
    @functools.cache  # noqa: B019 - PettingZoo wants the same object every call
    def observation_space(self, agent: str):
        self._check_agent_name(agent)
        return self._obs_space

    @functools.cache  # noqa: B019
    def action_space(self, agent: str):
        self._check_agent_name(agent)
        return self._act_space

    def _check_agent_name(self, agent: str) -> None:
        if agent not in self.possible_agents:
            raise KeyError(f"unknown agent {agent!r}; agents are {self.possible_agents}")

    @property
    def np_random(self) -> np.random.Generator:
        return self._np_random

    # ------------------------------------------------------------------ reset
    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._np_random, self._np_random_seed = seeding.np_random(seed)
        cfg = self.config
        rng_scenario, self._rng_motion, self._rng_laser, self._rng_comms, rng_slam = self._np_random.spawn(5)
        if not self._static_scenario or self.world is None:
            if not self._static_scenario:
                self.scenario = make_scenario(cfg.scenario, rng_scenario, cfg.n_followers)
            self.world = World(self.scenario.occ_map, 1 + self.n_followers, cfg.robot, cfg.laser, cfg.odometry)
        sc = self.scenario
        self.leader = ScriptedLeader(sc.route, sc.leader_speed_mps, cfg.gains)
        poses0 = sc.initial_poses()
        self.world.reset(poses0)
        self.leader.reset(poses0[0])
        self.channel.reset()
        self.time_s = 0.0
        self.steps = 0
        self.max_steps = int(round(sc.duration_s / cfg.control_period_s))
        if cfg.max_cycles is not None:
            self.max_steps = min(self.max_steps, cfg.max_cycles)
        self.agents = list(self.possible_agents)
        prehistory = float(sc.schedule.setpoints(0.0)[1].max()) + _PREHISTORY_EXTRA_M
        self.true_leader_track.seed_straight(poses0[0], prehistory, PREHISTORY_SPACING_M)
        slam_rngs = rng_slam.spawn(self.n_followers)
        self._truth_at_stamp: dict[float, np.ndarray] = {}
        for k, agent in enumerate(self.possible_agents):
            loc = make_localizer(cfg, slam_rngs[k])
            loc.reset(poses0[k + 1], poses0[0], prehistory)
            self.localizers[agent] = loc
            self.navigators[agent].reset()
        self._truth_hint = {a: 0 for a in self.possible_agents}
        self._prev_action = {a: np.zeros(2) for a in self.possible_agents}
        self._odom_prev = self.world.odometry.copy()
        self._own_vel = np.zeros((1 + self.n_followers, 2))
        self._d1, self._d2 = sc.schedule.setpoints(0.0)
        self._scan_cycle()
        self._truth_hint = {a: self._initial_truth_hint(k) for k, a in enumerate(self.possible_agents)}
        observations, infos = {}, {}
        for k, a in enumerate(self.possible_agents):
            own = self.localizers[a].own_pose(self.world.odometry[k + 1], self.world.poses[k + 1])
            observations[a] = self._observe(k, a, own)
            infos[a] = self._info(k, a, own, new_scan=True)
        if self.render_mode == "human":
            self.render()
        return observations, infos

    def _initial_truth_hint(self, k: int) -> int:
        d2 = self.scenario.schedule.setpoints(0.0)[1][k]
        return max(self.true_leader_track.n - 1 - int(d2 / 0.05), 0)

    # ------------------------------------------------------------------ step
    def step(self, actions: dict[str, np.ndarray]):
        cfg = self.config
        world = self.world
        if world is None or not self.agents:
            raise RuntimeError("step() called before reset() or after the episode ended; call reset()")
        acts = self._validated_actions(actions)

        # 1. commands: the scripted leader, then every live follower's action
        commands = np.zeros((1 + self.n_followers, 2))
        commands[0] = self.leader.command(world.poses[0])
        for k, agent in enumerate(self.possible_agents):
            if agent in acts:
                commands[k + 1] = self.scaler.to_command(acts[agent])

        # 2. robots move (exact arcs over sub-steps, collisions, odometry)
        world.step(commands, cfg.control_period_s, cfg.physics_substeps, self._rng_motion)
        self.time_s = self.steps_to_time(self.steps + 1)
        self.steps += 1
        self.true_leader_track.append(float(world.poses[0, 0]), float(world.poses[0, 1]))
        inc = relative(self._odom_prev, world.odometry)
        self._own_vel[:, 0] = inc[:, 0] / cfg.control_period_s
        self._own_vel[:, 1] = inc[:, 2] / cfg.control_period_s
        self._odom_prev = world.odometry.copy()

        self._d1, self._d2 = self.scenario.schedule.setpoints(self.time_s)

        # 3-5. every scan period: scans, the leader's broadcast, localisation and target paths
        new_scan = self.steps % cfg.steps_per_scan == 0
        if new_scan:
            self._scan_cycle()

        # 6. observations, rewards, terminations, infos
        # the leader stopped for good (a follower ran into it): nothing left to follow
        end_of_scenario = self.steps >= self.max_steps or self.leader.finished or bool(world.collided[0])
        observations, rewards, terminations, truncations, infos = {}, {}, {}, {}, {}
        for k, agent in enumerate(self.possible_agents):
            if agent not in self.agents:
                continue
            own = self.localizers[agent].own_pose(world.odometry[k + 1], world.poses[k + 1])
            observations[agent] = self._observe(k, agent, own)
            info = self._info(k, agent, own, new_scan)
            collided = bool(world.collided[k + 1])
            rewards[agent] = self._reward(agent, acts[agent], info, collided)
            terminations[agent] = collided
            truncations[agent] = bool(end_of_scenario and not collided)
            infos[agent] = info
        self.agents = [a for a in self.agents if not (terminations[a] or truncations[a])]
        if self.render_mode == "human":
            self.render()
        return observations, rewards, terminations, truncations, infos

    def steps_to_time(self, steps: int) -> float:
        return steps * self.config.control_period_s

    def _validated_actions(self, actions: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        if not isinstance(actions, dict):
            raise TypeError(f"actions must be a dict agent -> action, got {type(actions).__name__}")
        for agent in actions:
            if agent not in self.possible_agents:
                raise KeyError(f"unknown agent {agent!r} in actions; agents are {self.possible_agents}")
        out = {}
        for agent in self.agents:
            if agent not in actions:
                raise KeyError(f"no action for live agent {agent!r}")
            out[agent] = validated_action(agent, actions[agent])
        return out

    def _scan_cycle(self) -> None:
        world = self.world
        cfg = self.config
        rec = world.scan(self._rng_laser)
        msg = LeaderBroadcast(seq=self.steps // cfg.steps_per_scan, stamp_s=self.time_s,
                              ranges_m=rec.ranges_m[0].copy(), odom_pose=world.odometry[0].copy(),
                              speed_mps=float(self._own_vel[0, 0]))
        self._truth_at_stamp[self.time_s] = world.poses[0].copy()
        self.channel.send(msg, self._rng_comms)
        d1 = self._d1
        for k, agent in enumerate(self.possible_agents):
            if world.collided[k + 1] and agent not in self.agents:
                continue
            loc = self.localizers[agent]
            loc.on_scan(self.time_s, self.channel.receive(k), rec.ranges_m[k + 1], world.odometry[k + 1],
                        world.poses[k + 1], world.poses[0])
            own = loc.own_pose(world.odometry[k + 1], world.poses[k + 1])
            self.navigators[agent].update_path(loc.track.poses, loc.track.s_m, own, float(d1[k]))
        # the leader's true pose at each broadcast stamp, kept while some follower's latest leader
        # estimate is from that stamp (lost or late messages make it older than the last one)
        oldest = min(float(self.localizers[a].track.times_s[-1]) for a in self.possible_agents)
        while self._truth_at_stamp and next(iter(self._truth_at_stamp)) < oldest:
            self._truth_at_stamp.pop(next(iter(self._truth_at_stamp)))

    def _observe(self, k: int, agent: str, own: np.ndarray) -> np.ndarray:
        loc = self.localizers[agent]
        nav = self.navigators[agent]
        advance = loc.leader_speed_mps * max(self.time_s - float(loc.track.times_s[-1]), 0.0)
        err = nav.errors(own, advance)
        d1, d2 = self._d1, self._d2
        obs = np.empty(self.layout.size, dtype=np.float64)
        obs[:9] = (self._own_vel[k + 1, 0], self._own_vel[k + 1, 1], loc.leader_speed_mps, d1[k], d2[k],
                   err.lateral_m, err.heading_rad, err.curvature_per_m, err.gap_m - d2[k])
        obs[self.layout.lookahead_slice] = err.lookahead_xy_m.reshape(-1)
        if self.config.observation.include_scan:
            obs[self.layout.scan_slice] = self._scan_sectors(k)
        np.clip(obs, self._obs_low, self._obs_high, out=obs)
        return obs.astype(np.float32)

    def _scan_sectors(self, k: int) -> np.ndarray:
        ranges = self.world.last_scan.ranges_m[k + 1]
        n = self.config.observation.scan_sectors
        edges = np.linspace(0, ranges.size, n + 1).astype(int)
        return np.minimum.reduceat(ranges, edges[:-1]) / self.config.laser.max_range_m

    def _info(self, k: int, agent: str, own: np.ndarray, new_scan: bool) -> dict[str, Any]:
        world = self.world
        loc = self.localizers[agent]
        d1, d2 = self._d1, self._d2
        true = world.poses[k + 1]
        lateral, track_err, gap_err, hint = self.true_leader_track.errors(
            float(true[0]), float(true[1]), self._truth_hint[agent], float(d1[k]), float(d2[k]))
        self._truth_hint[agent] = hint
        stamp = float(loc.track.times_s[-1])
        leader_truth = self._truth_at_stamp.get(stamp)
        leader_err = float(np.hypot(*(loc.leader_estimate[:2] - leader_truth[:2]))) if leader_truth is not None \
            else float("nan")
        return {
            "time_s": self.time_s,
            "tracking_error_m": track_err,
            "lateral_offset_m": lateral,
            "gap_error_m": gap_err,
            "gap_m": gap_err + float(d2[k]),
            "pose_error_m": float(np.hypot(own[0] - true[0], own[1] - true[1])),
            "heading_error_rad": abs(wrap_angle(float(own[2] - true[2]))),
            "leader_pose_error_m": leader_err,
            "leader_visible": world.sees(k + 1, 0),
            "collided": bool(world.collided[k + 1]),
            "d1_m": float(d1[k]),
            "d2_m": float(d2[k]),
            "new_scan": bool(new_scan),
        }

    def _reward(self, agent: str, action: np.ndarray, info: dict[str, Any], collided: bool) -> float:
        rc = self.config.reward
        e_t = min(info["tracking_error_m"], rc.error_clip_m)
        e_g = min(abs(info["gap_error_m"]), rc.error_clip_m)
        rate = action - self._prev_action[agent]
        self._prev_action[agent] = action
        r = (rc.alive_bonus - rc.tracking_weight_per_m2 * e_t * e_t - rc.gap_weight_per_m2 * e_g * e_g
             - rc.effort_weight * float(action[1]) ** 2 - rc.rate_weight * float(rate @ rate))
        if collided:
            r -= rc.collision_penalty
        return float(r)

    # ------------------------------------------------------------------ render / close
    def render(self):
        if self.render_mode is None:
            import gymnasium

            gymnasium.logger.warn("render() called with render_mode=None; pass render_mode to the constructor")
            return None
        if self._renderer is None:
            from platoon_env.render import Renderer  # lazy: nothing is imported without render_mode

            self._renderer = Renderer(self)
        frame = self._renderer.frame()
        if self.render_mode == "human":
            self._renderer.show(frame)
            return None
        return frame

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
