"""PettingZoo parallel env -> stable-baselines3 ``VecEnv``, one policy shared by all followers.

Every follower of every env copy is one slot of the ``VecEnv`` (``n_envs x n_followers`` slots,
copy by copy, followers in ``possible_agents`` order), so a single SB3 policy acts for all of them
(parameter sharing) and learns from all their steps.

**Early termination**: when a follower terminates (it collided), its slot reports ``done`` with
``terminal_observation``; the other followers of that copy are *truncated* at the same step
(``done``, ``TimeLimit.truncated=True``, so SB3 bootstraps their value) and the copy is reset. No
slot ever idles on padding steps, so nothing fake enters the rollout buffer. When every follower is
truncated (``max_cycles`` or the end of the scenario) the copy resets too (SB3's auto-reset: the
observation returned for a ``done`` slot is the first one of its next episode).

**Seeds**: each episode is reset with an explicit seed. Copy ``i`` draws its training seeds in
:data:`training.seeds.TRAIN_SEEDS` from its own generator (``SeedSequence(seed).spawn(n)[i]``), or,
with a fixed ``episode_seeds`` list (evaluation), plays ``episode_seeds[(k * n + i) % len]`` as its
``k``-th episode; :meth:`reset` starts the list over, so every evaluation plays the same episodes.
Results do not depend on how the copies are spread over processes.

**Processes**: ``workers=w`` steps the copies in ``w`` subprocesses plus the main process (the
main process keeps the first share), so ``n_envs=2, workers=1`` uses two cores with two processes.
It pays off only with real cores: on the 2-vCPU machine this was built on, two env processes
together step no faster than one (1130 env steps/s alone, 2 x 545 side by side), so ``workers=0``
is the default of ``platoon train``.

**Residual mode** (``residual_scale``): the slot's action is a correction added to the paper
controller's action, ``clip(a_baseline + residual_scale * a)`` (one controller per copy, reset
with it).
"""

from __future__ import annotations

import multiprocessing as mp
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import VecEnv
from stable_baselines3.common.vec_env.base_vec_env import CloudpickleWrapper, VecEnvIndices, VecEnvStepReturn

from platoon_env.config import EnvConfig
from platoon_env.envs.platoon import PlatoonParallelEnv
from platoon_env.envs.single import combine_residual
from training.seeds import TRAIN_SEEDS

__all__ = ["PlatoonVecEnv", "make_vec_env"]

_CopyStep = tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]


class _Seeds:
    """Episode seeds of one copy: a generator over TRAIN_SEEDS, or a fixed list shared by all copies."""

    def __init__(self, index: int, n_copies: int, seed: int | None, episode_seeds: Sequence[int] | None) -> None:
        self.index, self.n_copies = index, n_copies
        self.fixed = [int(s) for s in episode_seeds] if episode_seeds is not None else None
        self.k = 0
        self.reseed(seed)

    def reseed(self, seed: int | None) -> None:
        ss = np.random.SeedSequence(seed)
        self.rng = np.random.default_rng(ss.spawn(self.n_copies)[self.index])

    def restart(self) -> None:
        self.k = 0

    def next(self) -> int:
        if self.fixed is not None:
            s = self.fixed[(self.k * self.n_copies + self.index) % len(self.fixed)]
            self.k += 1
            return s
        return int(self.rng.integers(TRAIN_SEEDS.start, TRAIN_SEEDS.stop))


class _Copy:
    """One env copy with its seeds and residual controller, in slot format (rows = possible_agents)."""

    def __init__(self, env: Any, seeds: _Seeds, residual_scale: float) -> None:
        self.env = env
        self.seeds = seeds
        self.agents = list(env.possible_agents)
        space = env.observation_space(self.agents[0])
        self.obs_shape, self.obs_dtype = space.shape, space.dtype
        self.residual_scale = residual_scale
        self.controller = None
        if residual_scale > 0:
            from baselines.paper_controller import PaperController

            self.controller = PaperController.for_env(env)
        self.last_obs: dict[str, np.ndarray] = {}

    def reset(self, restart: bool = False) -> tuple[np.ndarray, list[dict[str, Any]]]:
        if restart:
            self.seeds.restart()
        seed = self.seeds.next()
        obs, infos = self.env.reset(seed=seed)
        if self.controller is not None:
            self.controller.reset()
        self.last_obs = obs
        return (np.stack([obs[a] for a in self.agents]).astype(self.obs_dtype),
                [{**infos[a], "episode_seed": seed} for a in self.agents])

    def step(self, actions: np.ndarray) -> tuple[_CopyStep, tuple[np.ndarray, list[dict[str, Any]]] | None]:
        env = self.env
        live = list(env.agents)
        acts = {a: actions[self.agents.index(a)] for a in live}
        if self.controller is not None:
            base = self.controller.act({a: self.last_obs[a] for a in live})
            acts = {a: combine_residual(base[a], acts[a], self.residual_scale) for a in live}
        obs, rew, term, trunc, info = env.step(acts)
        ended = not env.agents or any(term.values())
        n = len(self.agents)
        obs_out = np.zeros((n, *self.obs_shape), dtype=self.obs_dtype)
        rewards = np.zeros(n, dtype=np.float32)
        dones = np.zeros(n, dtype=bool)
        infos: list[dict[str, Any]] = [{} for _ in range(n)]
        for a in live:
            r = self.agents.index(a)
            rewards[r] = rew[a]
            infos[r] = dict(info[a])
            obs_out[r] = obs[a]
            if ended or term[a] or trunc[a]:
                dones[r] = True
                infos[r]["terminal_observation"] = obs[a]
                infos[r]["TimeLimit.truncated"] = not term[a]
        if ended:
            reset = self.reset()
            obs_out = reset[0]
            return (obs_out, rewards, dones, infos), reset
        self.last_obs = obs
        return (obs_out, rewards, dones, infos), None


def _worker(remote: Any, parent_remote: Any, builder: CloudpickleWrapper) -> None:
    parent_remote.close()
    copies: list[_Copy] = builder.var()
    try:
        while True:
            cmd, data = remote.recv()
            if cmd == "step":
                remote.send([c.step(a) for c, a in zip(copies, data)])
            elif cmd == "reset":
                remote.send([c.reset(restart=True) for c in copies])
            elif cmd == "seed":
                for c, s in zip(copies, data):
                    c.seeds.reseed(s)
                remote.send(None)
            elif cmd == "getattr":
                k, name = data
                remote.send(getattr(copies[k].env, name))
            elif cmd == "setattr":
                k, name, value = data
                setattr(copies[k].env, name, value)
                remote.send(None)
            elif cmd == "call":
                k, name, args, kwargs = data
                remote.send(getattr(copies[k].env, name)(*args, **kwargs))
            elif cmd == "close":
                for c in copies:
                    c.env.close()
                remote.send(None)
                break
            else:
                raise RuntimeError(f"unknown command {cmd!r}")
    except (KeyboardInterrupt, EOFError):
        pass
    finally:
        remote.close()


class PlatoonVecEnv(VecEnv):
    """SB3 ``VecEnv`` over ``len(env_fns)`` copies of a PettingZoo parallel env.

    Args:
        env_fns: builders of the parallel envs (all with the same agents and spaces; picklable by
            cloudpickle when ``workers > 0``).
        seed: seeds the generators of the training episode seeds.
        episode_seeds: a fixed list of episode seeds instead (see the module docstring).
        residual_scale: ``None`` (direct control) or the residual scale (> 0).
        workers: subprocesses stepping copies besides the main process (0: all in-process).

    ``slots[j] = (copy index, agent name)`` says which follower slot ``j`` is.
    """

    def __init__(self, env_fns: Sequence[Callable[[], Any]], *, seed: int | None = None,
                 episode_seeds: Sequence[int] | None = None, residual_scale: float | None = None,
                 workers: int = 0) -> None:
        n = len(env_fns)
        if n == 0:
            raise ValueError("PlatoonVecEnv needs at least one env builder")
        if episode_seeds is not None and len(episode_seeds) == 0:
            raise ValueError("episode_seeds must not be empty")
        if isinstance(workers, bool) or not isinstance(workers, int) or not 0 <= workers < n:
            raise ValueError(f"workers must be an integer in [0, n_envs - 1] = [0, {n - 1}], got {workers!r}")
        scale = float(residual_scale) if residual_scale else 0.0
        self.residual_scale = scale
        # copies are split into workers + 1 contiguous groups; group 0 stays in this process
        bounds = np.linspace(0, n, workers + 2).round().astype(int)
        self._groups = [list(range(bounds[g], bounds[g + 1])) for g in range(workers + 1)]

        def build(indices: list[int]) -> list[_Copy]:
            return [_Copy(env_fns[i](), _Seeds(i, n, seed, episode_seeds), scale) for i in indices]

        self._local = build(self._groups[0])
        self._remotes: list[Any] = []
        self._processes: list[Any] = []
        if workers:
            ctx = mp.get_context("forkserver" if "forkserver" in mp.get_all_start_methods() else "spawn")
            for g in self._groups[1:]:
                remote, work_remote = ctx.Pipe()
                proc = ctx.Process(target=_worker, args=(work_remote, remote, CloudpickleWrapper(
                    lambda g=g: build(g))), daemon=True)
                proc.start()
                work_remote.close()
                self._remotes.append(remote)
                self._processes.append(proc)
        self._where = {}  # copy index -> (group, position in group)
        for gi, g in enumerate(self._groups):
            for pos, i in enumerate(g):
                self._where[i] = (gi, pos)
        first = self._local[0].env
        self.possible_agents_per_copy = [list(first.possible_agents)] * n  # checked below
        agent0 = first.possible_agents[0]
        obs_space, act_space = first.observation_space(agent0), first.action_space(agent0)
        for i in range(n):
            agents = self._env_getattr(i, "possible_agents")
            self.possible_agents_per_copy[i] = list(agents)
            for a in agents:
                o, s = self._env_call(i, "observation_space", (a,)), self._env_call(i, "action_space", (a,))
                if o != obs_space or s != act_space:
                    raise ValueError(f"env copy {i}, agent {a!r}: spaces differ from those of copy 0, {agent0!r}")
        self.slots: list[tuple[int, str]] = [(i, a) for i in range(n) for a in self.possible_agents_per_copy[i]]
        self._offsets = np.cumsum([0] + [len(a) for a in self.possible_agents_per_copy])
        self._actions: np.ndarray | None = None
        self._closed = False
        super().__init__(len(self.slots), obs_space, act_space)

    @property
    def n_copies(self) -> int:
        return len(self.possible_agents_per_copy)

    # ------------------------------------------------------------------ plumbing
    def _env_getattr(self, i: int, name: str) -> Any:
        g, pos = self._where[i]
        if g == 0:
            return getattr(self._local[pos].env, name)
        self._remotes[g - 1].send(("getattr", (pos, name)))
        return self._remotes[g - 1].recv()

    def _env_setattr(self, i: int, name: str, value: Any) -> None:
        g, pos = self._where[i]
        if g == 0:
            setattr(self._local[pos].env, name, value)
            return
        self._remotes[g - 1].send(("setattr", (pos, name, value)))
        self._remotes[g - 1].recv()

    def _env_call(self, i: int, name: str, args: tuple = (), kwargs: dict | None = None) -> Any:
        g, pos = self._where[i]
        if g == 0:
            return getattr(self._local[pos].env, name)(*args, **(kwargs or {}))
        self._remotes[g - 1].send(("call", (pos, name, args, kwargs or {})))
        return self._remotes[g - 1].recv()

    def _copy_of_slot(self, indices: VecEnvIndices) -> list[int]:
        return [self.slots[j][0] for j in self._get_indices(indices)]

    # ------------------------------------------------------------------ VecEnv API
    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Reseed the generators of the training episode seeds (takes effect from the next episode)."""
        for c in self._local:
            c.seeds.reseed(seed)
        for remote, g in zip(self._remotes, self._groups[1:]):
            remote.send(("seed", [seed] * len(g)))
        for remote in self._remotes:
            remote.recv()
        return [seed] * self.num_envs

    def reset(self) -> np.ndarray:
        for remote in self._remotes:
            remote.send(("reset", None))
        results = [c.reset(restart=True) for c in self._local]
        for remote in self._remotes:
            results.extend(remote.recv())
        obs = np.concatenate([r[0] for r in results])
        self.reset_infos = [info for r in results for info in r[1]]
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self) -> VecEnvStepReturn:
        if self._actions is None:
            raise RuntimeError("step_wait() without step_async()")
        actions, self._actions = self._actions, None
        per_copy = [actions[self._offsets[i]:self._offsets[i + 1]] for i in range(self.n_copies)]
        for remote, g in zip(self._remotes, self._groups[1:]):
            remote.send(("step", [per_copy[i] for i in g]))
        results = [c.step(per_copy[i]) for c, i in zip(self._local, self._groups[0])]
        for remote in self._remotes:
            results.extend(remote.recv())
        for i, (_, reset) in enumerate(results):
            if reset is not None:
                self.reset_infos[self._offsets[i]:self._offsets[i + 1]] = reset[1]
        obs = np.concatenate([r[0][0] for r in results])
        rewards = np.concatenate([r[0][1] for r in results])
        dones = np.concatenate([r[0][2] for r in results])
        infos = [info for r in results for info in r[0][3]]
        return obs, rewards, dones, infos

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        for c in self._local:
            c.env.close()
        for remote in self._remotes:
            try:
                remote.send(("close", None))
                remote.recv()
            except (BrokenPipeError, EOFError):
                pass
        for proc in self._processes:
            proc.join(timeout=10)

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """Attribute of the env copy of each slot (copies hold several slots)."""
        return [self._env_getattr(i, attr_name) for i in self._copy_of_slot(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        for i in sorted(set(self._copy_of_slot(indices))):
            self._env_setattr(i, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs) -> list[Any]:
        """Calls the method of each slot's env copy (a copy holding k of the slots is called k times)."""
        return [self._env_call(i, method_name, method_args, method_kwargs) for i in self._copy_of_slot(indices)]

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        frames = [self._env_call(i, "render") if self._env_getattr(i, "render_mode") == "rgb_array" else None
                  for i in range(self.n_copies)]
        return [frames[i] for i, _ in self.slots]


def make_vec_env(config: EnvConfig, n_envs: int = 1, *, seed: int | None = None,
                 episode_seeds: Sequence[int] | None = None, residual_scale: float | None = None,
                 workers: int = 0, render_mode: str | None = None) -> PlatoonVecEnv:
    """``n_envs`` copies of :class:`PlatoonParallelEnv` with ``config`` as one :class:`PlatoonVecEnv`."""
    if isinstance(n_envs, bool) or not isinstance(n_envs, int) or n_envs < 1:
        raise ValueError(f"n_envs must be an integer >= 1, got {n_envs!r}")

    def build() -> PlatoonParallelEnv:
        return PlatoonParallelEnv(config=config, render_mode=render_mode)

    return PlatoonVecEnv([build] * n_envs, seed=seed, episode_seeds=episode_seeds,
                         residual_scale=residual_scale, workers=workers)
