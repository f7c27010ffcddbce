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
from platoon_env.core import BatchSim
from platoon_env.core.localization import Localizer
from platoon_env.core.truth import TrueLeaderTrack
from platoon_env.envs.actions import validated_action
from platoon_env.envs.agents import agent_names
from platoon_env.envs.info import InfoConverter
from platoon_env.envs.spaces import action_space, observation_space
from platoon_env.sim.world import World
from platoon_env.task.scenarios import Setup

__all__ = ["PlatoonParallelEnv", "PlatoonAECEnv", "parallel_env", "env"]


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

    **Task** (``task``, default :meth:`platoon_env.task.Task.default`): what each follower observes,
    how it is rewarded and when its episode ends; the tables below are the default task's, generated
    from the code (:mod:`platoon_env.task`). A task of your own adds or removes observation entries,
    reward terms and termination rules (``env.layout`` names the entries of yours).

    **Observation** (per agent): ``Box(float32)``, everything from the follower's *estimates* (never
    the true state), clipped to the bounds (shown for the default configuration of ``"paper"``):

    {observation_table}

    **Reward** (per agent, per step): the sum of the task's named, weighted terms; each step's terms
    are in ``info[agent]["reward_terms"]``. ``e_track``, ``e_gap`` are the *true* errors, clipped at
    ``RewardConfig.error_clip_m`` (2 m); ``a`` the normalised action:

    {reward_table}

    **Episode end** (``info[agent]["ended_by"]`` names the rule): an agent is *terminated* when it
    collides (with a wall or a robot: both robots of a robot-robot contact are stopped, whichever
    moved into whom, and each follower involved is terminated); all are *truncated* at
    ``max_cycles`` steps, at the end of the scenario (722 s in ``"paper"``), or when the leader is
    stopped by a follower running into it:

    {rules_table}

    **Info** (per agent, every step): these fields of the per-step record
    (:mod:`platoon_env.task.record`, which holds more: the own pose estimate, the true pose and
    speed, the actions), plus ``reward_terms`` and ``ended_by``:

    {info_table}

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

    - ``platoon_v2`` (2026-12): the governor plans with the clearance a follower can vouch for
      (blind, from the robot ahead's broadcast or its last seeing scan; with SLAM it stops when it
      knows it is lost), followers broadcast their own position estimates; the leader's first
      message reaches every follower (``CommsSpec.reliable_start``) and a late first message
      starts the SLAM map where the leader's odometry says.
    - ``platoon_v1`` (2026-12): one batched simulator behind every env (vector envs); actuation
      noise on by default; the governor's inputs in the observation (22 entries by default, was
      19) and the paper's controller governing its speed; faults, pedestrians and kidnapping;
      new infos and ``state()``. ``EnvConfig.v0(...)`` gives v0's episodes bit for bit (tested on
      recorded v0 episodes).
    - ``platoon_v0``: the per-world simulator: paper's SLAM, controller and experiment, noise-free
      true motion, broadcast loss and latency.
    """

    metadata = {"name": "platoon_v2", "render_modes": ["human", "rgb_array"], "render_fps": 10,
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
        self.possible_agents = agent_names(self.n_followers)
        self.agents: list[str] = []
        self.layout = self.core.layout
        self.task = self.core.task
        self._info = InfoConverter.for_core(self.core)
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
    def scenario(self) -> Setup:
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
        infos = dict(zip(self.possible_agents, self._info.dicts(out.record[0], out.terms[0], out.ended_by[0])))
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
            infos[agent] = self._info.one(out.record[0, k], out.terms[0, k], int(out.ended_by[0, k]))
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


def _docstring_tables() -> dict[str, str]:
    from platoon_env.config import ObservationConfig
    from platoon_env.task.observation import BoundContext, ObservationLayout
    from platoon_env.task.record import RECORD_FIELDS
    from platoon_env.task.reward import rewards_table
    from platoon_env.task.termination import rules_table

    info = ["| field | unit | meaning |", "|---|---|---|"]
    info += [f"| `{f.name}` | {f.unit} | {f.meaning} |" for f in RECORD_FIELDS if f.info]
    tables = {"observation_table": ObservationLayout.default(ObservationConfig(), BoundContext()).markdown(),
              "reward_table": rewards_table(), "rules_table": rules_table(), "info_table": "\n".join(info)}
    return {k: v.replace("\n", "\n    ") for k, v in tables.items()}


PlatoonParallelEnv.__doc__ = (PlatoonParallelEnv.__doc__ or "").format(**_docstring_tables())

