"""Run an episode with a policy and record what happened (for the demo, evaluation and tests)."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from platoon_env.analysis.metrics import STEADY_STATE_EXCLUDE_S, ErrorSummary, steady_state_mask
from platoon_env.envs.agents import agent_names
from platoon_env.task.record import FLAG_FIELDS, INDEX, INFO_FIELDS

__all__ = ["Policy", "EpisodeLog", "run_episode", "run_batch", "follower_summary", "platoon_summary", "INFO_KEYS"]

#: per-step info entries recorded for every follower (every key of ``info[agent]``)
INFO_KEYS = INFO_FIELDS


class Policy(Protocol):
    def reset(self) -> None: ...

    def act(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]: ...


@dataclass
class EpisodeLog:
    """Per-step record of one episode. ``infos[agent][key]`` is an array over the agent's steps."""

    agents: list[str]
    infos: dict[str, dict[str, np.ndarray]]
    returns: dict[str, float]
    true_poses: np.ndarray  # (T + 1, 1 + n, 3) true poses of all robots, reset included
    est_poses: dict[str, np.ndarray]  # (T + 1, 3) each follower's own-pose estimate
    leader_tracks: dict[str, np.ndarray]  # each follower's final estimated leader track (m, 3)
    change_times_s: tuple[float, ...]
    sim_time_s: float
    wall_time_s: float
    frames: list[np.ndarray] = field(default_factory=list)

    def steady_mask(self, agent: str) -> np.ndarray:
        return steady_state_mask(self.infos[agent]["time_s"], self.change_times_s)


def run_episode(env: Any, policy: Policy, seed: int | None = None, *, progress: bool = False,
                frame_every: int | None = None, on_step: Callable[[int], None] | None = None) -> EpisodeLog:
    """Run ``policy`` on the parallel ``env`` from ``reset(seed)`` to the end of the episode."""
    obs, infos = env.reset(seed=seed)
    policy.reset()
    agents = list(env.possible_agents)
    rec: dict[str, dict[str, list]] = {a: {k: [] for k in INFO_KEYS} for a in agents}
    returns = {a: 0.0 for a in agents}
    poses = [env.world.poses.copy()]
    est = {a: [env.localizers[a].own_pose(env.world.odometry[k + 1], env.world.poses[k + 1])]
           for k, a in enumerate(agents)}
    frames: list[np.ndarray] = []
    if frame_every and env.render_mode == "rgb_array":
        frames.append(env.render())
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=env.max_steps, unit="step", desc=f"{env.config.scenario} ({env.config.localization})",
                   mininterval=0.5)
    t0 = time.perf_counter()
    step = 0
    while env.agents:
        obs, rewards, terms, truncs, infos = env.step(policy.act(obs))
        step += 1
        for a, info in infos.items():
            r = rec[a]
            for k in INFO_KEYS:
                r[k].append(info[k])
            returns[a] += rewards[a]
        poses.append(env.world.poses.copy())
        for k, a in enumerate(agents):
            est[a].append(env.localizers[a].own_pose(env.world.odometry[k + 1], env.world.poses[k + 1]))
        if frame_every and step % frame_every == 0 and env.render_mode == "rgb_array":
            frames.append(env.render())
        if bar is not None:
            bar.update(1)
        if on_step is not None:
            on_step(step)
    wall = time.perf_counter() - t0
    if bar is not None:
        bar.close()
    return EpisodeLog(
        agents=agents,
        infos={a: {k: np.asarray(v) for k, v in rec[a].items()} for a in agents},
        returns=returns,
        true_poses=np.asarray(poses),
        est_poses={a: np.asarray(v) for a, v in est.items()},
        leader_tracks={a: env.localizers[a].track.poses.copy() for a in agents},
        change_times_s=tuple(env.scenario.schedule.change_times_s),
        sim_time_s=float(env.time_s),
        wall_time_s=wall,
        frames=frames,
    )


def run_batch(config, seeds, *, progress: bool = False) -> list[EpisodeLog]:
    """The paper's controller on ``len(seeds)`` episodes of ``config`` stepped together by the
    batched simulator (one world per seed; each world as it would run alone). Returns one
    :class:`EpisodeLog` per seed (no frames; ``est_poses`` holds the own-pose estimates)."""
    from platoon_env.control.controller import PaperControlLaw
    from platoon_env.core import BatchSim
    from platoon_env.core.localization import own_pose_estimate

    seeds = [int(s) for s in seeds]
    core = BatchSim(config, len(seeds))
    e_n, f_n = core.num_worlds, core.n_followers
    law = PaperControlLaw.for_config(config, core.layout.index, n_slots=e_n * f_n)
    core.reset(seeds=seeds)
    agents = agent_names(f_n)
    infos, stepped, rewards, poses, est = [], [], [], [core.poses.copy()], []

    def own_estimates() -> np.ndarray:
        loc = core.loc
        return np.array([[own_pose_estimate(loc.mode, core.poses[e, f + 1], core.odometry[e, f + 1],
                                            loc.pose_at_scan[e, f], loc.odom_at_scan[e, f]) for f in range(f_n)]
                         for e in range(e_n)])

    est.append(own_estimates())
    obs = core.out.obs.copy()
    slots = np.arange(e_n * f_n)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=int(core.max_steps.max()), unit="step", desc=f"{config.scenario} x{e_n}", mininterval=0.5)
    t0 = time.perf_counter()
    while core.live.any():
        live = core.live.reshape(-1)
        actions = law.act_slots(obs.reshape(e_n * f_n, -1), np.where(live, slots, -1)).reshape(e_n, f_n, 2)
        out = core.step(actions.astype(np.float64))
        obs = np.where(out.stepped[..., None], out.obs, obs)
        infos.append(out.record.copy())
        stepped.append(out.stepped.copy())
        rewards.append(np.where(out.stepped, out.reward, 0.0))
        poses.append(core.poses.copy())
        est.append(own_estimates())
        if bar is not None:
            bar.update(1)
    wall = time.perf_counter() - t0
    if bar is not None:
        bar.close()
    info_t, stepped_t, rew_t = np.array(infos), np.array(stepped), np.array(rewards)
    poses_t, est_t = np.array(poses), np.array(est)
    logs = []
    for e in range(e_n):
        n_steps = int(np.flatnonzero(stepped_t[:, e].any(axis=1)).max()) + 1 if stepped_t[:, e].any() else 0
        per_agent = {}
        for f, a in enumerate(agents):
            mask = stepped_t[:n_steps, e, f]
            rows = info_t[:n_steps, e, f][mask]
            per_agent[a] = {k: (rows[:, INDEX[k]] != 0.0 if k in FLAG_FIELDS else rows[:, INDEX[k]])
                            for k in INFO_FIELDS}
        sc = core.scenarios[e]
        logs.append(EpisodeLog(
            agents=agents, infos=per_agent, returns={a: float(rew_t[:, e, f].sum()) for f, a in enumerate(agents)},
            true_poses=poses_t[: n_steps + 1, e],
            est_poses={a: est_t[: n_steps + 1, e, f] for f, a in enumerate(agents)},
            leader_tracks={a: core.loc.track[e, f, :, : core.loc.track_n[e, f]].T.copy() for f, a in enumerate(agents)},
            change_times_s=tuple(sc.schedule.change_times_s), sim_time_s=float(core.time_s[e]), wall_time_s=wall))
    return logs


def follower_summary(log: EpisodeLog, agent: str) -> dict[str, Any]:
    """Max/RMS figures of one follower: overall and steady state (``STEADY_STATE_EXCLUDE_S`` after
    the start and after every set-point change left out)."""
    inf = log.infos[agent]
    steady = log.steady_mask(agent)

    def both(key: str) -> dict[str, dict[str, float]]:
        v = inf[key]
        finite = np.isfinite(v)
        return {"overall": ErrorSummary.of(v[finite]).as_dict(),
                "steady_state": ErrorSummary.of(v[finite & steady]).as_dict()}

    visible = inf["leader_visible"].astype(bool)
    lead = inf["leader_pose_error_m"]

    def extreme(key: str, fn) -> float:
        v = inf[key]
        v = v[np.isfinite(v)]
        return float(fn(v)) if v.size else float("nan")

    return {
        "tracking_error_m": both("tracking_error_m"),
        "path_tracking_error_m": both("path_tracking_error_m"),
        "gap_error_m": both("gap_error_m"),
        "pose_error_m": ErrorSummary.of(inf["pose_error_m"]).as_dict(),
        "leader_pose_error_m": ErrorSummary.of(lead[np.isfinite(lead)]).as_dict(),
        "leader_hidden_fraction": float(1.0 - visible.mean()) if visible.size else float("nan"),
        "min_time_to_collision_s": extreme("time_to_collision_s", np.min),
        "min_forward_clearance_m": extreme("forward_clearance_m", np.min),
        "max_pose_uncertainty_m": extreme("pose_uncertainty_m", np.max),
        "max_leader_age_s": extreme("leader_age_s", np.max),
        "collided": bool(inf["collided"].any()),
        "return": float(log.returns[agent]),
        "steps": int(inf["time_s"].size),
        "steady_state_exclude_s": STEADY_STATE_EXCLUDE_S,
    }


def platoon_summary(log: EpisodeLog) -> dict[str, Any]:
    """Platoon-level figures of an episode: **string stability** — how the errors grow from follower
    ``k`` to ``k + 1`` along the platoon: per consecutive pair the ratio of the followers' steady-state
    RMS and max gap errors and RMS tracking errors (a string-stable platoon has ratios <= 1), their
    maxima, and the time-to-collision minimum over the platoon."""
    rows = [follower_summary(log, a) for a in log.agents]

    def ratios(get) -> list[float]:
        out = []
        for a, b in zip(rows[:-1], rows[1:]):
            x, y = get(a), get(b)
            out.append(float(y / x) if x > 0 and np.isfinite(x) and np.isfinite(y) else float("nan"))
        return out

    gap_rms = ratios(lambda r: r["gap_error_m"]["steady_state"]["rms"])
    gap_max = ratios(lambda r: r["gap_error_m"]["steady_state"]["max"])
    track_rms = ratios(lambda r: r["tracking_error_m"]["steady_state"]["rms"])

    def worst(v: list[float]) -> float:
        f = [x for x in v if np.isfinite(x)]
        return max(f) if f else float("nan")

    ttc = [r["min_time_to_collision_s"] for r in rows if np.isfinite(r["min_time_to_collision_s"])]
    return {
        "string_stability": {"gap_rms_ratio": gap_rms, "gap_max_ratio": gap_max, "tracking_rms_ratio": track_rms,
                             "worst_gap_rms_ratio": worst(gap_rms), "worst_gap_max_ratio": worst(gap_max),
                             "worst_tracking_rms_ratio": worst(track_rms)},
        "min_time_to_collision_s": min(ttc) if ttc else float("nan"),
        "collisions": int(sum(r["collided"] for r in rows)),
    }
