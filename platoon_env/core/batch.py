"""The batched simulator: ``E`` independent worlds x ``F`` followers as arrays, stepped together.

One control period of every world reads top to bottom in :meth:`BatchSim.step`:

1. actions -> commands (the scripted leader's eq. 8 on its route, the followers' actions);
2. robots move: exact arcs over sub-steps, collisions, wheel odometry (:func:`advance_worlds`);
3. clock, the leader's true track, speeds from odometry, formation set-points;
4. every scan period: the scans of every robot (:func:`scan_worlds`), the leader's broadcast over
   the lossy, delayed channel (:class:`ChannelBatch`), each follower's localisation
   (:class:`LocalizationBatch`: ground truth, odometry or the paper's SLAM) and its target path
   from its leader track (:class:`PathBatch`: knots + smoothing cubic spline of §4.1);
5. observations, rewards, termination flags and infos of every live follower
   (:func:`observe_kernel`).

The PettingZoo env (:class:`platoon_env.envs.PlatoonParallelEnv`), its AEC form, the Gymnasium
single-agent view and the vector envs are all views of a ``BatchSim``: there is one simulator.
Randomness: each world has its own generator (seeded by :meth:`reset`), split per episode into the
same five streams the per-world env always used (scenario, motion, laser, channel, SLAM), so a
world behaves exactly the same alone or inside a batch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from platoon_env.config import EnvConfig
from platoon_env.control.navigator import PathBatch
from platoon_env.core.checks import check_scenario_fits
from platoon_env.core.kernels import motion_kernel, record_kernel, task_kernel
from platoon_env.core.localization import PREHISTORY_SPACING_M, LocalizationBatch, own_positions
from platoon_env.core.state import (
    COLUMNS,
    Actions,
    Bodies,
    Disturbances,
    Episode,
    Estimates,
    Formation,
    Grids,
    LeaderState,
    MotionParams,
    Paths,
    RecordArrays,
    Sensing,
    TaskArrays,
    TaskOut,
    Truth,
)
from platoon_env.core.truth import prehistory_poses, true_track_seed_points
from platoon_env.sim.channel import ChannelBatch, PeerChannel
from platoon_env.sim.faults import WorldFaults, glass_cells
from platoon_env.sim.raycast import build_caster
from platoon_env.sim.scanning import BeamFaults, Casters, Lasers, ScanOut, scan_worlds
from platoon_env.sim.world import World, robot_limits
from platoon_env.task.observation import MIN_GAP_BOUND_M, MIN_LOOKAHEAD_BOUND_M, ActionScaler, BoundContext
from platoon_env.task.record import INDEX, N_FIELDS, Record
from platoon_env.task.scenarios import Setup, get_scenario
from platoon_env.task.task import resolve_task
from platoon_env.util.kernels import use_parallel
from platoon_env.util.packed import PackedArrays
from platoon_env.util.threads import run_chunked

__all__ = ["BatchSim", "StepArrays", "make_generator", "PREHISTORY_EXTRA_M"]

THREADED_MIN_WORLDS = 8  # [-] fewer scanning worlds draw their range noise in the calling thread
PREHISTORY_EXTRA_M = 3.0  # [m] of the leader's path known behind the last follower at the start


def make_generator(seed: int | None) -> np.random.Generator:
    """The generator of a world for ``seed`` (None: fresh OS entropy), as Gymnasium seeds envs:
    ``Generator(PCG64(SeedSequence(seed)))``."""
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0):
        raise ValueError(f"seed must be None or an integer >= 0, got {seed!r}")
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(None if seed is None else int(seed))))


@dataclass
class StepArrays:
    """What one step of the batch returns (arrays owned by the batch, overwritten by the next
    step; copy what you keep). ``E`` worlds, ``F`` followers, ``D`` observation size, ``K`` record
    fields, ``T`` reward terms of the task."""

    obs: np.ndarray  # (E, F, D) float32
    reward: np.ndarray  # (E, F) float64
    terminated: np.ndarray  # (E, F) bool
    truncated: np.ndarray  # (E, F) bool
    record: np.ndarray  # (E, F, K) float64: the per-step record (columns platoon_env.task.record.RECORD_FIELDS)
    terms: np.ndarray  # (E, F, T) float64: each reward term's weighted value (the task's order)
    ended_by: np.ndarray  # (E, F) int64: the rule that ended the follower's episode (task order), -1: none
    stepped: np.ndarray  # (E, F) bool: the follower was live in this step (its entries are valid)


class BatchSim:
    """``num_worlds`` independent worlds of one :class:`EnvConfig`.

    Args:
        config: the configuration every world runs.
        num_worlds: ``E``.
        leader_scans: cast the leader's scan every scan period even when no follower needs it (SLAM
            does; the ground-truth and odometry modes only broadcast it). The single-world views
            keep it on so ``world.last_scan`` holds every robot's scan.
    """

    def __init__(self, config: EnvConfig, num_worlds: int, *, leader_scans: bool = True) -> None:
        if isinstance(num_worlds, bool) or not isinstance(num_worlds, (int, np.integer)) or num_worlds < 1:
            raise ValueError(f"num_worlds must be an integer >= 1, got {num_worlds!r}")
        cfg = self.config = config
        self.num_worlds = e_n = int(num_worlds)
        # the scenario fixes the number of followers; a probe build gives the agents and bounds
        self.scenario = get_scenario(cfg.scenario)
        probe = self._probe = self.scenario.build(np.random.default_rng(0), cfg.n_followers)
        check_scenario_fits(cfg, probe)
        self.n_followers = f_n = probe.n_followers
        self.n_robots = 1 + f_n
        self.static_scenario = not self.scenario.randomized
        self.robot_specs = cfg.robot_specs(self.n_robots)
        self.laser_specs = cfg.laser_specs(self.n_robots)
        self.robot = self.robot_specs[1]
        self.odometry_noise = cfg.odometry
        self.sps = cfg.steps_per_scan
        self.leader_scans = bool(leader_scans) or cfg.localization == "slam"
        self._init_task(probe)
        self._init_bodies()
        self._init_lasers()
        self._init_episode()
        self.np_random: list[np.random.Generator | None] = [None] * e_n
        self._streams: list[tuple | None] = [None] * e_n
        self.scenarios: list[Setup | None] = [None] * e_n
        self.worlds: list[World | None] = [None] * e_n
        self.channel = ChannelBatch(cfg.comms, e_n, f_n, self.laser_specs[0].n_beams)
        self.peers = PeerChannel(cfg.comms, e_n, f_n)  # the followers' own broadcasts down the platoon
        self.loc = LocalizationBatch(cfg, e_n, f_n, self.laser_specs)
        self.paths = PathBatch(e_n, f_n, cfg.path, cfg.observation)
        self.faults = WorldFaults(cfg, e_n, self.n_robots, self.laser_specs)
        self._glass_casters: dict[int, tuple] = {}
        self._init_outputs()

    def _init_task(self, probe: Setup) -> None:
        """The task's plan: the observation layout and bounds, the compiled default task's arrays."""
        cfg, f_n = self.config, self.n_followers
        # gap bounds cover this scenario's set-points with room for transients (and any seed of
        # "random": at most 2.5 m + 2 m per further follower)
        max_d2 = max(max(p.d2_m) for p in probe.schedule.phases)
        gap_bound = max(MIN_GAP_BOUND_M, 2.0 * max_d2, 2.5 * f_n + 2.0)
        oc = cfg.observation
        look_bound = max(MIN_LOOKAHEAD_BOUND_M, 2.0 * oc.lookahead_points * oc.lookahead_spacing_m)
        self.bound_context = BoundContext(max(r.max_speed_mps for r in self.robot_specs),
                                          max(r.max_yaw_rate_radps for r in self.robot_specs), gap_bound,
                                          max(las.max_range_m for las in self.laser_specs), look_bound)
        self.task = resolve_task(cfg.task)
        self.plan = plan = self.task.plan(cfg, self.bound_context)
        self.layout = plan.layout
        self.scalers = tuple(ActionScaler(spec) for spec in self.robot_specs[1:])
        self.scaler = self.scalers[0]
        self.obs_low, self.obs_high = plan.obs_low, plan.obs_high
        self._task_arrays = TaskArrays(plan.gather_kind, plan.gather_index, plan.obs_low, plan.obs_high,
                                       plan.reward_weights)

    def _init_bodies(self) -> None:
        """The robots' true state, odometry and each robot's limits."""
        e_n, r_n, cfg = self.num_worlds, self.n_robots, self.config
        self.poses = np.zeros((e_n, r_n, 3))
        self.velocities = np.zeros((e_n, r_n, 2))
        self.odometry = np.zeros((e_n, r_n, 3))
        self.odom_prev = np.zeros((e_n, r_n, 3))
        self.own_vel = np.zeros((e_n, r_n, 2))
        self.collided = np.zeros((e_n, r_n), dtype=bool)
        self.radii = np.tile(np.array([spec.radius_m for spec in self.robot_specs]), (e_n, 1))
        self.travelled = np.zeros((e_n, r_n))  # [m] odometry distance since the reset, per robot
        self._motion_noise = np.zeros((e_n, cfg.physics_substeps, r_n, 2))
        o, sf = cfg.odometry, cfg.safety
        self.limits = robot_limits(self.robot_specs)
        self._motion_params = MotionParams(
            cfg.control_period_s, cfg.control_period_s / cfg.physics_substeps, self.sps,
            np.array([o.wheel_noise_var_per_m, o.left_scale_error, o.right_scale_error]),
            np.array([sf.brake_decel_mps2, sf.standoff_m, sf.ttc_s, sf.track_end_margin_m]))
        # each world's occupancy grid and ray caster (sim.raycast.Caster fields), packed
        self._blocked = PackedArrays(e_n, np.uint8, 2)
        self._opaque = PackedArrays(e_n, np.uint8, 2)
        self._segments = PackedArrays(e_n, np.float64, 2)
        self._families = PackedArrays(e_n, np.int64, 1)
        self._dist = PackedArrays(e_n, np.uint8, 2)
        self._sweep = np.zeros(e_n)
        self._res = np.ones(e_n)
        self._ox = np.zeros(e_n)
        self._oy = np.zeros(e_n)

    def _init_lasers(self) -> None:
        """Every robot's laser as arrays (robot ``r`` uses its first ``n_beams[r]`` of ``B`` columns)
        and the latest scans."""
        e_n, r_n, specs = self.num_worlds, self.n_robots, self.laser_specs
        b_n = max(las.n_beams for las in specs)
        cos_b, sin_b = np.ones((r_n, b_n)), np.zeros((r_n, b_n))
        for r, las in enumerate(specs):
            cos_b[r, :las.n_beams] = np.cos(las.beam_angles_rad)
            sin_b[r, :las.n_beams] = np.sin(las.beam_angles_rad)
        scans = np.ones(r_n, dtype=bool)
        scans[0] = self.leader_scans
        half = self.config.safety.forward_half_angle_rad
        forward = np.zeros((r_n, b_n), dtype=bool)
        for r, las in enumerate(specs):
            forward[r, :las.n_beams] = np.abs(las.beam_angles_rad) <= half

        def col(name: str) -> np.ndarray:
            return np.array([getattr(las, name) for las in specs], dtype=np.float64)

        self.lasers = Lasers(cos_b, sin_b, np.array([las.n_beams for las in specs], dtype=np.int64), col("mount_x_m"),
                             col("max_range_m"), col("min_range_m"), col("range_noise_std_m"), scans, forward)
        self._range_noise = bool((self.lasers.noise_std > 0).any())
        sf = self.config.safety
        self._governor = np.array([sf.min_forward_valid, sf.max_pose_sigma_m, sf.blind_drift_per_m,
                                   sf.peer_max_age_s, sf.peer_sigmas, sf.trail_tolerance_m, sf.max_unmatched_m])
        self.scan_ranges = np.zeros((e_n, r_n, b_n))
        self.scan_hits = np.full((e_n, r_n, b_n), -1, dtype=np.int64)
        self.scan_poses = np.zeros((e_n, r_n, 3))
        self.scan_time = np.zeros(e_n)
        self.has_scan = np.zeros(e_n, dtype=bool)
        self.clearance = np.zeros((e_n, r_n))  # [m] forward clearance on each robot's latest scan
        self.valid = np.ones((e_n, r_n))  # [-] fraction of its forward beams with a valid reading
        self._normals = np.zeros((e_n, r_n, b_n))
        n_sectors = self.config.observation.scan_sectors
        self._sector_edges = np.stack([np.linspace(0, las.n_beams, n_sectors + 1).astype(np.int64) for las in specs])

    def _init_episode(self) -> None:
        """Clock, leader, formation and the leader's truth (its track every control step, its pose at
        every broadcast); the per-episode arrays grow with the longest episode
        (:meth:`_ensure_world_capacity`)."""
        e_n, f_n = self.num_worlds, self.n_followers
        self.steps = np.zeros(e_n, dtype=np.int64)
        self.time_s = np.zeros(e_n)
        self.max_steps = np.zeros(e_n, dtype=np.int64)
        self._routes = PackedArrays(e_n, np.float64, 2)  # each world's leader route (x, y, s, heading, curvature)
        self._route_rows: dict[int, tuple] = {}  # id(route) -> (route, its (5, n) rows)
        self.leader_hint = np.zeros(e_n, dtype=np.int64)
        self.leader_s = np.zeros(e_n)
        self.leader_finished = np.zeros(e_n, dtype=bool)
        self.leader_speed = np.zeros(e_n)
        self._ph_start = np.zeros((e_n, 1))
        self._ph_d1 = np.zeros((e_n, 1, f_n))
        self._ph_d2 = np.zeros((e_n, 1, f_n))
        self._ph_n = np.ones(e_n, dtype=np.int64)
        self._ph_rates = np.zeros((e_n, 2))
        self.d1 = np.zeros((e_n, f_n))
        self.d2 = np.zeros((e_n, f_n))
        self.new_scan = np.zeros(e_n, dtype=bool)
        self.tt_x = np.zeros((e_n, 1))
        self.tt_y = np.zeros((e_n, 1))
        self.tt_s = np.zeros((e_n, 1))
        self.tt_n = np.zeros(e_n, dtype=np.int64)
        self.truth_hint = np.zeros((e_n, f_n), dtype=np.int64)
        self.leader_truth = np.zeros((e_n, 1, 3))

    def _init_outputs(self) -> None:
        """What a step returns (:class:`StepArrays`), the per-step record and the task's scratch."""
        e_n, f_n, plan, oc = self.num_worlds, self.n_followers, self.plan, self.config.observation
        self.live = np.zeros((e_n, f_n), dtype=bool)
        self.prev_action = np.zeros((e_n, f_n, 2))
        self._own_xy = np.zeros((e_n, f_n, 2))
        self.out = StepArrays(np.zeros((e_n, f_n, self.layout.size), dtype=np.float32), np.zeros((e_n, f_n)),
                              np.zeros((e_n, f_n), dtype=bool), np.zeros((e_n, f_n), dtype=bool),
                              np.zeros((e_n, f_n, N_FIELDS)), np.zeros((e_n, f_n, len(plan.reward_names))),
                              np.full((e_n, f_n), -1, dtype=np.int64), np.zeros((e_n, f_n), dtype=bool))
        self._lookahead = np.zeros((e_n, f_n, oc.lookahead_points, 2))
        self._sectors = np.zeros((e_n, f_n, oc.scan_sectors if plan.needs_scan else 0))
        self._ends = np.zeros(e_n, dtype=bool)
        self._builtin_terms = np.zeros((e_n, f_n, 6))
        self._rec_live = np.zeros((e_n, f_n), dtype=bool)
        self.record = Record(self.out.record, self._lookahead, self._sectors, self._rec_live, self.config)

    # ------------------------------------------------------------------ bundles for the kernels
    def _bodies(self) -> Bodies:
        return Bodies(self.poses, self.velocities, self.odometry, self.collided, self.own_vel, self.travelled,
                      self.odom_prev, self.radii)

    def _episode(self) -> Episode:
        return Episode(self.steps, self.time_s, self.max_steps, self.leader_finished, self.new_scan, self.d1, self.d2)

    def _truth(self) -> Truth:
        return Truth(self.tt_x, self.tt_y, self.tt_s, self.tt_n, self.truth_hint, self.leader_truth)

    def _scan_out(self) -> ScanOut:
        return ScanOut(self.scan_ranges, self.scan_hits, self.scan_poses, self.clearance, self.valid)

    def _broadcast_own(self, worlds: np.ndarray, seqs: np.ndarray) -> None:
        """Every follower of the scanning ``worlds`` broadcasts its own position estimate and its
        uncertainty (as the governor has it); each receives its predecessor's (:class:`PeerChannel`)."""
        loc, rec, pc = self.loc, self.out.record, self.peers
        blind_sigma = rec[..., INDEX["pose_uncertainty_m"]]
        for e in worlds:
            msg = np.column_stack([loc.pose_at_scan[e, :, :2], np.maximum(loc.sigma[e, :, 0], blind_sigma[e])])
            pc.send(e, int(seqs[e]), np.nan_to_num(msg, nan=0.0), float(self.time_s[e]), self._streams[e][4])
            pc.receive(e, int(seqs[e]))

    def _casters(self) -> Casters:
        return Casters(*self._opaque.args, *self._segments.args, *self._families.args, *self._dist.args,
                       self._sweep, self._res, self._ox, self._oy)

    # ------------------------------------------------------------------ global state
    @property
    def state_size(self) -> int:
        return 6 * self.n_robots + 4 * self.n_followers + 2 * self.config.people.count + 1

    def state_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Bounds of :meth:`state` (positions within ±1000 m; speeds, rates, errors as the observation)."""
        c = self.bound_context
        g = c.gap_bound_m
        robot_hi = [1000.0, 1000.0, 1.0, 1.0, 2.0 * c.max_speed_mps, 2.0 * c.max_yaw_rate_radps]
        hi = np.array(robot_hi * self.n_robots + [g, g, 3.0, g] * self.n_followers
                      + [1000.0, 1000.0] * self.config.people.count + [1.0], dtype=np.float32)
        return -hi, hi

    def state(self, e: int) -> np.ndarray:
        """The whole world ``e`` as one float32 vector, for centralised critics (MAPPO, TorchRL's
        ``return_state=True``) — the *true* state, not any follower's estimate:

        - per robot (leader first): ``x, y`` [m] (map frame), ``cos θ, sin θ``, speed [m/s], yaw
          rate [rad/s] (true);
        - per follower: true signed lateral offset minus ``d1`` [m], true gap error [m], ``d1``,
          ``d2`` [m] (the latest step's; zeros after a follower left the episode);
        - per pedestrian: ``x, y`` [m];
        - the episode's elapsed fraction ``t / duration``.
        """
        out = []
        for r in range(self.n_robots):
            x, y, th = self.poses[e, r]
            out += [x, y, math.cos(th), math.sin(th), self.velocities[e, r, 0], self.velocities[e, r, 1]]
        info = self.out.record[e]
        lat, gap = INDEX["lateral_offset_m"], INDEX["gap_error_m"]
        for f in range(self.n_followers):
            if self.live[e, f]:
                out += [info[f, lat] - self.d1[e, f], info[f, gap], self.d1[e, f], self.d2[e, f]]
            else:
                out += [0.0, 0.0, 0.0, 0.0]
        out += self.faults.people[e, :, :2].reshape(-1).tolist()
        out.append(min(self.steps[e] / max(self.max_steps[e], 1), 1.0))
        low, high = self.state_bounds()
        return np.clip(np.nan_to_num(np.array(out, dtype=np.float32)), low, high)

    # ------------------------------------------------------------------ introspection
    def memory_bytes(self) -> int:
        """Bytes of every numpy array the batch holds (its state, the maps, each follower's SLAM
        maps), each array counted once however many worlds share it."""
        seen: set[int] = set()
        total = 0
        stack: list = [self]
        while stack:
            obj = stack.pop()
            if id(obj) in seen:
                continue
            seen.add(id(obj))
            if isinstance(obj, np.ndarray):
                base = obj if obj.base is None else obj.base
                if isinstance(base, np.ndarray) and base is not obj:
                    stack.append(base)
                else:
                    total += obj.nbytes
            elif isinstance(obj, (list, tuple)):
                stack.extend(obj)
            elif isinstance(obj, dict):
                stack.extend(obj.values())
            elif hasattr(obj, "__dict__") and not isinstance(obj, type):
                stack.extend(vars(obj).values())
            elif hasattr(obj, "__slots__"):
                stack.extend(getattr(obj, k) for k in obj.__slots__ if hasattr(obj, k))
        return total

    # ------------------------------------------------------------------ capacity
    def _ensure_world_capacity(self, steps: int, prehistory_points: int, phases: int) -> None:
        scans = steps // self.sps + 2
        need_tt = steps + prehistory_points + 2
        if self.tt_x.shape[1] < need_tt:
            cap = max(need_tt, 2 * self.tt_x.shape[1])
            for name in ("tt_x", "tt_y", "tt_s"):
                old = getattr(self, name)
                new = np.zeros((self.num_worlds, cap))
                new[:, : old.shape[1]] = old
                setattr(self, name, new)
        if self.leader_truth.shape[1] < scans:
            new = np.zeros((self.num_worlds, max(scans, 2 * self.leader_truth.shape[1]), 3))
            new[:, : self.leader_truth.shape[1]] = self.leader_truth
            self.leader_truth = new
        self.loc.ensure_capacity(scans + prehistory_points + 2)
        if self._ph_start.shape[1] < phases:
            p = phases
            for name in ("_ph_start", "_ph_d1", "_ph_d2"):
                old = getattr(self, name)
                new = np.zeros((self.num_worlds, p) + old.shape[2:])
                new[:, : old.shape[1]] = old
                setattr(self, name, new)

    # ------------------------------------------------------------------ reset
    def world_view(self, e: int) -> World:
        """World ``e`` as a :class:`World` whose state arrays are views into this batch."""
        w = self.worlds[e]
        if w is None:
            raise RuntimeError(f"world {e} has not been reset yet")
        return w

    def reset(self, worlds=None, seeds=None) -> None:
        """Start a new episode in each of ``worlds`` (default: all), seeding world ``worlds[i]``
        with ``seeds[i]`` (None: continue its generator; a world without one gets fresh entropy)."""
        idx = range(self.num_worlds) if worlds is None else [int(e) for e in worlds]
        idx = list(idx)
        if seeds is None:
            seeds = [None] * len(idx)
        if len(seeds) != len(idx):
            raise ValueError(f"seeds must have one entry per world reset ({len(idx)}), got {len(seeds)}")
        for e, seed in zip(idx, seeds):
            self._reset_world(e, seed)
        arr = np.array(idx, dtype=np.int64)
        self._scan_cycle(arr)
        for e in idx:  # the true track's projection hint: about d2 behind the leader's start
            d2 = self.d2[e]
            self.truth_hint[e] = np.maximum(self.tt_n[e] - 1 - (d2 / 0.05).astype(np.int64), 0)
        active = np.zeros(self.num_worlds, dtype=bool)
        active[arr] = True
        self._observe(active, with_reward=False)

    def _caster_of(self, world: World):
        """The ray caster of a world's map: the world's own, or with glass (laser faults) a caster
        of the map without its glass cells (built once per map)."""
        lf = self.config.laser_faults
        if lf.glass_fraction <= 0.0:
            return world.lidar._caster
        occ = world.map
        cached = self._glass_casters.get(id(occ))
        if cached is None or cached[0] is not occ:
            glass = glass_cells(occ.blocked, occ.resolution_m, lf.glass_fraction, lf.glass_seed)
            caster = build_caster(occ.blocked & ~glass, occ.resolution_m, occ.origin_xy_m)
            cached = self._glass_casters[id(occ)] = (occ, caster, glass)
        return cached[1]

    def _rows_of(self, route):
        """The ``(5, n)`` rows (x, y, s, heading, curvature) of a route, built once per route of the
        worlds' current scenarios (so worlds sharing a route share its packed copy)."""
        cached = self._route_rows.get(id(route))
        if cached is None or cached[0] is not route:
            rows = np.ascontiguousarray(np.stack([route.x, route.y, route.s, route.heading, route.curvature]))
            current = {id(sc.route) for sc in self.scenarios if sc is not None}
            self._route_rows = {k: v for k, v in self._route_rows.items() if k in current}
            cached = self._route_rows[id(route)] = (route, rows)
        return cached[1]

    def _reset_world(self, e: int, seed) -> None:
        cfg = self.config
        if seed is not None or self.np_random[e] is None:
            self.np_random[e] = make_generator(seed)
        rng_scenario, rng_motion, rng_laser, rng_comms, rng_slam = self.np_random[e].spawn(5)
        # the realism and fault models draw from children of these streams (spawning draws nothing)
        extra = {"motion": rng_motion.spawn(1)[0], "laser": rng_laser.spawn(1)[0], "people": rng_scenario.spawn(1)[0],
                 "comms": rng_comms.spawn(1)[0]}
        # the followers' broadcasts draw from a child of their own (nothing else changes with them)
        self._streams[e] = (rng_motion, rng_laser, rng_comms, extra["comms"], rng_comms.spawn(1)[0])
        if self.static_scenario:
            sc = self._probe
        else:
            sc = self.scenario.build(rng_scenario, cfg.n_followers)
        old = self.scenarios[e]
        self.scenarios[e] = sc
        if self.worlds[e] is None or old is None or old.occ_map is not sc.occ_map:
            shared = next((w for w in self.worlds if w is not None and w.map is sc.occ_map), None)
            view = World(sc.occ_map, self.n_robots, self.robot_specs, self.laser_specs, cfg.odometry, like=shared)
            view._bind(self.poses, self.velocities, self.odometry, self.collided, self.radii, self.scan_ranges,
                       self.scan_hits, self.scan_poses, self.scan_time, self.has_scan, e)
            self.worlds[e] = view
            self._blocked[e] = view._blocked
            caster = self._caster_of(view)
            self._opaque[e], self._segments[e], self._families[e], self._dist[e] = caster[:4]
            self._sweep[e] = caster.sweep_limit
            self._res[e] = sc.occ_map.resolution_m
            self._ox[e], self._oy[e] = sc.occ_map.origin_xy_m
        world = self.worlds[e]
        route = sc.route
        self._routes[e] = self._rows_of(route)
        self.leader_speed[e] = sc.leader_speed_mps
        poses0 = sc.initial_poses()
        world.reset(poses0)
        world.time_s = 0.0
        self.leader_hint[e] = route.project(poses0[0, 0], poses0[0, 1], poses0[0, 2]).index
        self.leader_s[e] = route.s[self.leader_hint[e]]
        self.leader_finished[e] = False
        self.steps[e] = 0
        self.time_s[e] = 0.0
        max_steps = int(round(sc.duration_s / cfg.control_period_s))
        if cfg.max_cycles is not None:
            max_steps = min(max_steps, cfg.max_cycles)
        self.max_steps[e] = max_steps
        d1_0, d2_0 = sc.schedule.setpoints(0.0)
        prehistory_m = float(d2_0.max()) + PREHISTORY_EXTRA_M
        prehistory = prehistory_poses(route, sc.start_s_m, prehistory_m, PREHISTORY_SPACING_M)
        pre_points = prehistory.shape[0] + 2
        starts, d1s, d2s = sc.schedule.arrays()
        self._ensure_world_capacity(max_steps, pre_points, starts.shape[0])
        p = starts.shape[0]
        self._ph_start[e, :p], self._ph_d1[e, :p], self._ph_d2[e, :p] = starts, d1s, d2s
        self._ph_n[e] = p
        self._ph_rates[e] = (sc.schedule.d1_rate_mps, sc.schedule.d2_rate_mps)
        self.tt_n[e] = true_track_seed_points(self.tt_x[e], self.tt_y[e], self.tt_s[e], prehistory[:, 0],
                                              prehistory[:, 1])
        self.loc.reset_world(e, poses0[1:], poses0[0], prehistory, rng_slam.spawn(self.n_followers))
        self.faults.reset_world(e, extra, sc.occ_map, np.column_stack([route.x, route.y]), poses0, self.n_robots)
        self.channel.reset_world(e)
        self.peers.reset_world(e)
        self.paths.reset(e)
        self.truth_hint[e] = 0
        self.prev_action[e] = 0.0
        self.odom_prev[e] = self.odometry[e]
        self.own_vel[e] = 0.0
        self.travelled[e] = 0.0
        self.d1[e], self.d2[e] = d1_0, d2_0
        self.live[e] = True
        self.new_scan[e] = True

    # ------------------------------------------------------------------ step
    def step(self, actions: np.ndarray, active: np.ndarray | None = None) -> StepArrays:
        """One control period of the ``active`` worlds (default: every world with a live follower)
        with normalised actions ``(E, F, 2)`` (finite, clipped to [-1, 1] by the caller; entries of
        followers not live are ignored). Returns :attr:`out`."""
        cfg = self.config
        if active is None:
            active = self.live.any(axis=1)
        act_idx = np.flatnonzero(active)
        stepped = self.out.stepped
        np.copyto(stepped, self.live & active[:, None])
        # 1-3. commands (the scripted leader, every live follower's action) -> robots move (exact arcs
        # over sub-steps, collisions, odometry) -> clock, the leader's true track, speeds from
        # odometry, set-points
        par = use_parallel(act_idx.size)
        for e in act_idx:
            self._motion_noise[e] = self._streams[e][0].standard_normal(self._motion_noise.shape[1:])
        fl = self.faults
        fl.before_motion(par, act_idx, active, self.time_s, cfg.control_period_s, self.poses, self.radii, self.worlds)
        motion_kernel(par, active, stepped, actions,
                      LeaderState(*self._routes.args, self.leader_hint, self.leader_s, self.leader_finished,
                                  self.leader_speed, cfg.gains.k1_per_m2, cfg.gains.k2_per_m),
                      self._bodies(), self._episode(),
                      Formation(self._ph_start, self._ph_d1, self._ph_d2, self._ph_n, self._ph_rates),
                      self._truth(), self._motion_params, self.limits,
                      Grids(*self._blocked.args, self._res, self._ox, self._oy),
                      Disturbances(self._motion_noise, fl.act, fl.gains, fl.gm, fl.slip_u, fl.slip, fl.slip_par,
                                   fl.people))
        for e in act_idx:
            self.worlds[e].time_s = float(self.time_s[e])
        # 4. every scan period: scans, the leader's broadcast, localisation and target paths
        scanning = np.flatnonzero(self.new_scan)
        if scanning.size:
            self._scan_cycle(scanning, stepped)
        # 5. observations, rewards, terminations, infos
        self._observe(active, with_reward=True, actions=actions)
        return self.out

    def _scan_cycle(self, worlds: np.ndarray, live: np.ndarray | None = None) -> None:
        scanning = np.zeros(self.num_worlds, dtype=bool)
        scanning[worlds] = True
        if self._range_noise:
            # each world's range noise from its own stream (numpy fills release the GIL: ~40 us a
            # world for the 3 x 1081 draws, the largest serial cost of a scan cycle, so threads share it)
            normals, streams = self._normals, self._streams
            run_chunked(lambda e: streams[e][1].standard_normal(out=normals[e]), worlds, THREADED_MIN_WORLDS)
        par = use_parallel(worlds.size)
        fl = self.faults
        fl.draw_laser(worlds)
        scan_worlds(par, scanning, self.poses, self.radii, self._casters(), self.lasers, self._normals,
                    BeamFaults(fl.dead, fl.laser_params, fl.beam_u, fl.people),
                    self._scan_out())
        self.has_scan[worlds] = True
        self.scan_time[worlds] = self.time_s[worlds]
        seqs = self.steps // self.sps
        live = self.live if live is None else live
        # a follower that left the episode earlier (it collided) no longer localises
        process = (live | ~self.collided[:, 1:]) & scanning[:, None]
        ch = self.channel
        leader_beams = ch.ranges.shape[2]
        for e in worlds:
            seq = int(seqs[e])
            self.leader_truth[e, seq] = self.poses[e, 0]
            ch.send(e, seq, self.scan_ranges[e, 0, :leader_beams], self.odometry[e, 0], float(self.own_vel[e, 0, 0]),
                    float(self.time_s[e]), self._streams[e][2], self._streams[e][3])
            ch.receive(e, seq)
        self.loc.on_scan(par, worlds, process, ch, self.poses, self.odometry, self._scan_out(), self.time_s, seqs,
                         self.travelled)
        loc = self.loc
        self._broadcast_own(worlds, seqs)
        own_positions(process, loc.mode, self.poses, self.odometry, loc.pose_at_scan, loc.odom_at_scan, self._own_xy)
        self.paths.update(par, process, loc.track, loc.track_s_m, loc.track_n, self._own_xy, self.d1)

    def _observe(self, active: np.ndarray, with_reward: bool, actions: np.ndarray | None = None) -> None:
        """The record, then the task: observations, and with ``with_reward`` (a step, not a reset)
        rewards, termination flags and the reward terms, of the live followers of ``active``."""
        loc, p, out = self.loc, self.paths, self.out
        if actions is None:
            actions = np.zeros((self.num_worlds, self.n_followers, 2))
        live = out.stepped if with_reward else self.live & active[:, None]
        np.copyto(self._rec_live, live)
        par = use_parallel(int(np.count_nonzero(active)))
        rec = RecordArrays(out.record, self._lookahead, self._sectors, self._ends)
        record_kernel(
            par, active, live, with_reward, COLUMNS,
            self._episode(), self._bodies(),
            Estimates(loc.mode, loc.pose_at_scan, loc.odom_at_scan, loc.leader_estimate, loc.leader_speed_mps,
                      loc.track_time_s, loc.track_seq, loc.track_n, loc.sigma, loc.clearance_at_scan,
                      loc.travelled_at_scan, loc.odom_at_seen, loc.travelled_at_seen, loc.travelled_at_match, loc.seeing, self.peers.pred, self.peers.pred_stamp),
            Paths(p.target, p.leader, p.n_target, p.n_leader, p.same, p.lookahead_s),
            self._truth(), Sensing(self.scan_ranges, self.scan_hits, self._sector_edges, self.lasers.max_range,
                                   self.valid, self._governor, loc.seen_ranges, self.lasers.cos_b, self.lasers.sin_b,
                                   self.lasers.n_beams, self.lasers.mount_x),
            Actions(actions, self.prev_action), rec)
        task_kernel(par, active, live, with_reward, COLUMNS, rec, self._task_arrays,
                    TaskOut(out.obs, self._builtin_terms, out.reward, out.terminated, out.truncated))
        plan = self.plan
        fired = self._user_task(live, with_reward) if plan.has_user_parts else {}
        if with_reward:
            for i, (slot, _name) in enumerate(plan.builtin_rewards):
                out.terms[:, :, i] = self._builtin_terms[:, :, slot]
            stepped = out.stepped
            out.terminated &= stepped
            out.truncated &= stepped
            self._ended_by(stepped, fired)
            self.live &= ~(out.terminated | out.truncated)
        else:
            out.terminated[active] = False
            out.truncated[active] = False
            out.ended_by[active] = -1
            out.terms[active] = 0.0

    def _user_task(self, live: np.ndarray, with_reward: bool) -> dict[str, np.ndarray]:
        """The task's user parts (numpy over every world; only the live followers' entries are kept).
        Returns where each user rule fired."""
        plan, out, rec = self.plan, self.out, self.record
        for sl, term in plan.user_observations:
            value = np.asarray(term.fn(rec), dtype=np.float64).reshape(live.shape + (term.size,))
            clipped = np.clip(value, self.obs_low[sl].astype(np.float64), self.obs_high[sl].astype(np.float64))
            out.obs[..., sl] = np.where(live[..., None], clipped.astype(np.float32), out.obs[..., sl])
        fired: dict[str, np.ndarray] = {}
        if not with_reward:
            return fired
        base = len(plan.builtin_rewards)
        for i, (_name, weight, fn) in enumerate(plan.user_rewards):
            value = weight * np.asarray(fn(rec), dtype=np.float64).reshape(live.shape)
            out.terms[:, :, base + i] = np.where(live, value, 0.0)
            out.reward += np.where(live, value, 0.0)
        for rule in plan.user_rules:
            now = fired[rule.name] = np.asarray(rule.fn(rec), dtype=bool).reshape(live.shape) & live
            if rule.kind == "terminate":
                out.terminated |= now
                out.truncated &= ~now
            else:
                out.truncated |= now & ~out.terminated
        return fired

    def _ended_by(self, stepped: np.ndarray, fired: dict[str, np.ndarray]) -> None:
        """``out.ended_by``: the first rule (task order) that ended each follower's episode now
        (``fired``: where the user rules fired)."""
        out, plan = self.out, self.plan
        out.ended_by[stepped] = -1
        ended = (out.terminated | out.truncated) & stepped
        if not ended.any():
            return
        names = plan.rule_names
        fired = {**fired, "collision": out.record[..., INDEX["collided"]] != 0.0,
                 "episode_end": self._ends[:, None] & out.truncated}
        for i in range(len(names) - 1, -1, -1):  # the first rule in task order wins
            out.ended_by[ended & fired[names[i]]] = i
