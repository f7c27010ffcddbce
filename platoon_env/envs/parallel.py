"""The PettingZoo parallel environment: a one-world view of the batched simulator.

The data flow of one step (actions -> robots move -> scans -> broadcast -> localisation per
follower -> target paths -> observations, rewards, infos) reads top to bottom in
:meth:`platoon_env.core.BatchSim.step`; this module turns dicts of agents into the batch's arrays
and back.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from pettingzoo import ParallelEnv
from pettingzoo.utils.conversions import parallel_to_aec_wrapper
from pettingzoo.utils.wrappers import OrderEnforcingWrapper

from platoon_env.config import EnvConfig
from platoon_env.control.navigator import FollowerNavigator
from platoon_env.core import BOOL_INFO_FIELDS, INFO_FIELDS, BatchSim
from platoon_env.core.localization import Localizer
from platoon_env.core.truth import TrueLeaderTrack
from platoon_env.envs.spaces import action_space, observation_space
from platoon_env.sim.world import World
from platoon_env.task.scenarios import Scenario

__all__ = ["PlatoonParallelEnv", "PlatoonAECEnv", "parallel_env", "env", "validated_action", "real_array", "info_dict"]

_BOOL_COLUMNS = frozenset(INFO_FIELDS.index(k) for k in BOOL_INFO_FIELDS)


def real_array(what: str, value) -> np.ndarray:
    """``value`` as a float64 array; ``ValueError`` naming ``what`` and the value unless it holds
    ints or floats (complex, bool, string and object arrays are refused)."""
    raw = np.asarray(value)
    if raw.dtype.kind not in "iuf":
        raise ValueError(f"{what} must hold real numbers (ints or floats), got {value!r} (dtype {raw.dtype})")
    return raw.astype(np.float64)


def validated_action(agent: str, action) -> np.ndarray:
    """``action`` as a float64 ``(2,)`` array clipped to [-1, 1]. Raises ``ValueError`` naming the
    agent and the value for a wrong shape, a non-finite value or a value that is not a real number:
    complex, bool, string and object arrays are refused (a bool is not a command, and a complex
    number would silently lose its imaginary part); Python and numpy ints and floats are taken."""
    a = real_array(f"action of {agent!r}", action).reshape(-1)
    if a.shape != (2,):
        raise ValueError(f"action of {agent!r} must have shape (2,), got {np.shape(action)}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"action of {agent!r} must be finite, got {a.tolist()}")
    return np.clip(a, -1.0, 1.0)


def info_dict(row: np.ndarray) -> dict[str, Any]:
    """One follower's info dict from its row of the batch's info array (flags as bool)."""
    values = row.tolist()
    return {k: (bool(v) if i in _BOOL_COLUMNS else v) for i, (k, v) in enumerate(zip(INFO_FIELDS, values))}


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
    9      path_remaining       m       known target path ahead of the projection (to the
                                        newest leader pose it has)
    10     forward_clearance    m       how far it can drive straight ahead before its disc
                                        touches a return of its own latest scan (less what
                                        it drove since that scan)
    11     leader_age           s       age of the newest leader pose on its track
    12..   lookahead x, y       m       ``lookahead_points`` (5) target-path points every
                                        ``lookahead_spacing_m`` (0.5 m) ahead, own frame
    ..     scan (optional)      -       ``observation.include_scan``: own scan reduced to
                                        ``scan_sectors`` minima, divided by the max range
    =====  ===================  ======  =====================================================

    Values are clipped to the space's bounds. Names and slices: ``env.layout``. Entries 9-11 are
    the speed governor's inputs (``observation.safety``, on by default; without them the lookahead
    starts at 9, the v0 layout).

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
    ``d1_m``, ``d2_m`` (set-points); ``new_scan`` (a scan period ended this step);
    ``path_tracking_error_m`` (the paper's path-tracking error: the *true* pose's lateral distance
    from the follower's own target path); ``pose_uncertainty_m`` and ``leader_pose_uncertainty_m``
    (1-sigma position uncertainty of the own and the newest leader estimate: 0 with ground truth,
    a dead-reckoning bound with odometry, the SLAM's own figure with SLAM); ``leader_age_s``,
    ``path_remaining_m``, ``forward_clearance_m`` (as in the observation) and
    ``time_to_collision_s`` (forward clearance / own speed, 999 when not closing in).

    **Faults and realism** (all configuration, seeded, see :mod:`platoon_env.config` and
    :class:`~platoon_env.config.CommsSpec`): actuation noise in the true motion (``motion``, 2 % on
    by default) and wheel slip events; bursty (Gilbert-Elliott) loss, outages, latency and relays on
    the broadcast channel (``comms``); laser dropouts, a dead sector, spurious returns and glass
    (``laser_faults``); pedestrians the lasers see and robots can hit (``people``); kidnapping
    (``kidnappings``). The paper's controller governs its speed (never past the end of its known
    track, never into what its own laser sees, ``safety``); :class:`platoon_env.envs.wrappers.SafetyShield`
    gives any policy the same guard.

    **Global state** (centralised critics: MAPPO, TorchRL ``return_state=True``): :meth:`state` and
    ``state_space`` — the true poses and speeds of every robot, every follower's true errors and
    set-points, the pedestrians, the elapsed fraction (:meth:`platoon_env.core.BatchSim.state`).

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

    **One simulator**: the env is a one-world view of :class:`platoon_env.core.BatchSim` (``env.core``),
    the batched simulator the vector envs step many worlds with; a world behaves the same alone and
    inside a batch.

    **Seeding**: ``reset(seed=...)`` seeds the episode's generator (``env.np_random``); an unseeded
    ``reset`` continues it, or draws fresh entropy the first time (the generator is created at the
    first reset or access, not at construction, so copies of an unreset env do not share a stream).

    **Versions** (``metadata["name"]``; the Gymnasium single-agent view is
    ``platoon_env/PlatoonFollower-v<N>`` with the same number):

    - ``platoon_v1`` (2026-12): one batched simulator behind every env (vector envs); actuation
      noise on by default; the governor's inputs in the observation (22 entries by default, was
      19) and the paper's controller governing its speed; faults, pedestrians and kidnapping;
      new infos and ``state()``. ``EnvConfig.v0(...)`` gives v0's episodes bit for bit (tested on
      recorded v0 episodes).
    - ``platoon_v0``: the per-world simulator: paper's SLAM, controller and experiment, noise-free
      true motion, broadcast loss and latency.
    """

    metadata = {"name": "platoon_v1", "render_modes": ["human", "rgb_array"], "render_fps": 10,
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
        self.core = BatchSim(cfg, 1)
        self.n_followers = self.core.n_followers
        self.possible_agents = [f"follower_{k + 1}" for k in range(self.n_followers)]
        self.agents: list[str] = []
        self.layout = self.core.layout
        self.scaler = self.core.scaler
        # spaces built once: PettingZoo wants the same object every call
        self._obs_space = observation_space(self.layout)
        self._act_space = action_space()
        from gymnasium import spaces

        low, high = self.core.state_bounds()
        self.state_space = spaces.Box(low, high, dtype=np.float32)
        self._actions = np.zeros((1, self.n_followers, 2))
        core = self.core
        agents = self.possible_agents
        self.localizers: dict[str, Localizer] = {a: Localizer(core.loc, 0, k) for k, a in enumerate(agents)}
        self.navigators: dict[str, FollowerNavigator] = {
            a: FollowerNavigator(cfg.path, cfg.observation, core.paths, (0, k)) for k, a in enumerate(agents)}
        self.true_leader_track = TrueLeaderTrack(arrays=None, count=None, index=0)
        self._renderer = None

    # ------------------------------------------------------------------ spaces
    def observation_space(self, agent: str):
        self._check_agent_name(agent)
        return self._obs_space

    def action_space(self, agent: str):
        self._check_agent_name(agent)
        return self._act_space

    def _check_agent_name(self, agent: str) -> None:
        if agent not in self.possible_agents:
            raise KeyError(f"unknown agent {agent!r}; agents are {self.possible_agents}")

    def state(self) -> np.ndarray:
        """The global (true) state of the world for centralised critics (``state_space``); see
        :meth:`platoon_env.core.BatchSim.state` for its layout."""
        if self.core.worlds[0] is None:
            raise RuntimeError("state() called before reset(); call reset()")
        return self.core.state(0)

    # ------------------------------------------------------------------ the world's state
    @property
    def np_random(self) -> np.random.Generator:
        """The episode generator (seeded by ``reset(seed=...)``; fresh entropy on first access)."""
        core = self.core
        if core.np_random[0] is None:
            from platoon_env.core import make_generator

            core.np_random[0] = make_generator(None)
        return core.np_random[0]

    @property
    def world(self) -> World | None:
        return self.core.worlds[0]

    @property
    def scenario(self) -> Scenario:
        return self.core.scenarios[0] or self.core._probe

    @property
    def time_s(self) -> float:
        return float(self.core.time_s[0])

    @property
    def steps(self) -> int:
        return int(self.core.steps[0])

    @property
    def max_steps(self) -> int:
        return int(self.core.max_steps[0])

    def steps_to_time(self, steps: int) -> float:
        return steps * self.config.control_period_s

    # ------------------------------------------------------------------ reset / step
    def reset(self, seed: int | None = None, options: dict | None = None):
        core = self.core
        core.reset([0], [seed])
        self.true_leader_track = TrueLeaderTrack(arrays=(core.tt_x, core.tt_y, core.tt_s), count=core.tt_n, index=0)
        self.agents = list(self.possible_agents)
        out = core.out
        observations = {a: out.obs[0, k].copy() for k, a in enumerate(self.possible_agents)}
        infos = {a: info_dict(out.info[0, k]) for k, a in enumerate(self.possible_agents)}
        if self.render_mode == "human":
            self.render()
        return observations, infos

    def step(self, actions: dict[str, np.ndarray]):
        if self.core.worlds[0] is None or not self.agents:
            raise RuntimeError("step() called before reset() or after the episode ended; call reset()")
        arr = self._actions
        arr[:] = 0.0
        for agent, a in self._validated_actions(actions).items():
            arr[0, self.possible_agents.index(agent)] = a
        out = self.core.step(arr)
        observations, rewards, terminations, truncations, infos = {}, {}, {}, {}, {}
        for k, agent in enumerate(self.possible_agents):
            if not out.stepped[0, k]:
                continue
            observations[agent] = out.obs[0, k].copy()
            rewards[agent] = float(out.reward[0, k])
            terminations[agent] = bool(out.terminated[0, k])
            truncations[agent] = bool(out.truncated[0, k])
            infos[agent] = info_dict(out.info[0, k])
        self.agents = [a for a in self.agents if not (terminations[a] or truncations[a])]
        if self.render_mode == "human":
            self.render()
        return observations, rewards, terminations, truncations, infos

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

    # ------------------------------------------------------------------ render / close
    def render(self):
        if self.render_mode is None:
            import gymnasium

            gymnasium.logger.warn("render() called with render_mode=None; pass render_mode to the constructor")
            return None
        if self._renderer is None:
            from platoon_env.envs.render import Renderer  # lazy: nothing is imported without render_mode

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


def parallel_env(**kwargs: Any) -> PlatoonParallelEnv:
    """The PettingZoo ``ParallelEnv``. Keywords: ``render_mode`` and the fields of ``EnvConfig``
    (or ``config=EnvConfig(...)``)."""
    return PlatoonParallelEnv(**kwargs)


class PlatoonAECEnv(OrderEnforcingWrapper):
    """The AEC form of :class:`PlatoonParallelEnv` (PettingZoo's ``parallel_to_aec``, order-enforced)
    that checks every action when it is given: :meth:`step` raises ``ValueError`` for the agent
    selecting now (:func:`validated_action`; a done agent's action must be ``None``) before any
    state changes, so the agent can give a valid action next. (Without this, the converter buffers
    the bad action until the last agent acts; the parallel step then fails for every later step
    until ``reset()``.)"""

    def step(self, action) -> None:
        if self._has_reset and self.agents:
            agent = self.agent_selection
            if self.terminations[agent] or self.truncations[agent]:
                if action is not None:
                    raise ValueError(f"action of {agent!r} must be None: the agent is done, got {action!r}")
            else:
                validated_action(agent, action)
        super().step(action)


def env(**kwargs: Any) -> PlatoonAECEnv:
    """The AEC form of :func:`parallel_env` (:class:`PlatoonAECEnv`)."""
    return PlatoonAECEnv(parallel_to_aec_wrapper(parallel_env(**kwargs)))
