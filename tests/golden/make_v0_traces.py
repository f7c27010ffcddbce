# ruff: noqa: B023  (snapshot() reads the episode record of the enclosing loop on purpose)
"""Record reference episodes of the env as it stood before the batched core (platoon_v0).

These traces pin the behaviour of the per-world Python simulator that the batched core replaced
(commit e544c94, 2026-12-14): same seed + same actions must give the same episode. They were
written by running this script at that commit::

    python tests/golden/make_v0_traces.py

and are checked by ``tests/test_golden_v0.py`` against today's env run in its v0-compatible
configuration. The script needs the v0 env to regenerate them, so it is kept for the record
only: a trace is never regenerated from the code it is meant to check.

Each case is an episode (or its first ``steps`` steps) with the paper's controller plus seeded
Gaussian noise on the actions (or random actions), the actions themselves recorded, so a replay
needs no controller. Recorded per step: observations, rewards, terminations, truncations, every
info entry, the true poses and odometry of all robots, and each follower's own-pose and
leader-pose estimates.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).parent


def cases():
    from platoon_env.config import CommsSpec, LaserSpec, ObservationConfig
    from platoon_env.slam.config import preset

    return {
        "paper_gt": (dict(scenario="paper", localization="ground_truth"), 11, 700, "noisy"),
        "paper_odom": (dict(scenario="paper", localization="odometry", laser=LaserSpec(range_noise_std_m=0.02)),
                       7, 500, "noisy"),
        "paper_slam": (dict(scenario="paper", localization="slam"), 3, 600, "noisy"),
        "paper_slam_improved": (dict(scenario="paper", localization="slam", slam=preset("improved")), 4, 150,
                                "noisy"),
        "random_gt_3f_comms_scan": (dict(scenario="random", n_followers=3, comms=CommsSpec(0.3, 2),
                                         observation=ObservationConfig(include_scan=True)), 12345, 600, "noisy"),
        "corridor_slam_loss": (dict(scenario="corridor", localization="slam", comms=CommsSpec(loss_probability=0.5)),
                               5, 400, "noisy"),
        "office_odom_4f": (dict(scenario="office", localization="odometry", n_followers=4), 9, 400, "noisy"),
        "random_collide": (dict(scenario="random", localization="odometry"), 77, 1200, "random"),
    }


INFO_KEYS = ("time_s", "tracking_error_m", "lateral_offset_m", "gap_error_m", "gap_m", "pose_error_m",
             "heading_error_rad", "leader_pose_error_m", "leader_visible", "collided", "d1_m", "d2_m", "new_scan")


def record(kwargs, seed, steps, mode, episodes=2):
    import platoon_env
    from baselines import PaperController

    env = platoon_env.parallel_env(**kwargs)
    agents = env.possible_agents
    f = len(agents)
    dim = env.observation_space(agents[0]).shape[0]
    policy = PaperController.for_env(env)
    act_rng = np.random.default_rng(1000 + seed)
    out = {}
    for ep in range(episodes):
        obs, infos = env.reset(seed=seed if ep == 0 else None)
        policy.reset()
        rec = {k: [] for k in ("obs", "act", "rew", "term", "trunc", "poses", "odom", "own", "leader", "track_n",
                               "live")}
        rec.update({f"info_{k}": [] for k in INFO_KEYS})

        def snapshot(obs, rew, term, trunc, infos, acts):
            o = np.full((f, dim), np.nan, np.float32)
            a = np.full((f, 2), np.nan, np.float32)
            r = np.full(f, np.nan)
            te = np.zeros(f, bool)
            tr = np.zeros(f, bool)
            live = np.zeros(f, bool)
            inf = {k: np.full(f, np.nan) for k in INFO_KEYS}
            for i, ag in enumerate(agents):
                if ag in obs:
                    live[i] = True
                    o[i] = obs[ag]
                    for k in INFO_KEYS:
                        inf[k][i] = float(infos[ag][k])
                if acts is not None and ag in acts:
                    a[i] = acts[ag]
                if rew is not None and ag in rew:
                    r[i] = rew[ag]
                    te[i] = term[ag]
                    tr[i] = trunc[ag]
            own = np.array([env.localizers[ag].own_pose(env.world.odometry[i + 1], env.world.poses[i + 1])
                            for i, ag in enumerate(agents)])
            lead = np.array([env.localizers[ag].leader_estimate for ag in agents])
            rec["obs"].append(o)
            rec["act"].append(a)
            rec["rew"].append(r)
            rec["term"].append(te)
            rec["trunc"].append(tr)
            rec["live"].append(live)
            rec["poses"].append(env.world.poses.copy())
            rec["odom"].append(env.world.odometry.copy())
            rec["own"].append(own)
            rec["leader"].append(lead)
            rec["track_n"].append(np.array([env.localizers[ag].track.n for ag in agents]))
            for k in INFO_KEYS:
                rec[f"info_{k}"].append(inf[k])

        snapshot(obs, None, None, None, infos, None)
        for _ in range(steps if ep == 0 else min(steps, 150)):
            if not env.agents:
                break
            if mode == "random":
                acts = {a: act_rng.uniform(-1, 1, 2).astype(np.float32) for a in env.agents}
            else:
                base = policy.act(obs)
                acts = {a: np.clip(base[a] + act_rng.normal(0, 0.1, 2), -1, 1).astype(np.float32) for a in env.agents}
            obs, rew, term, trunc, infos = env.step(acts)
            snapshot(obs, rew, term, trunc, infos, acts)
        for k, v in rec.items():
            out[f"ep{ep}_{k}"] = np.asarray(v)
        out[f"ep{ep}_scan_ranges"] = env.world.last_scan.ranges_m.copy()
        out[f"ep{ep}_final_tracks"] = np.concatenate([env.localizers[ag].track.poses for ag in agents])
        out[f"ep{ep}_final_track_lengths"] = np.array([env.localizers[ag].track.n for ag in agents])
    return out


def record_single(seed=21, steps=400):
    """The Gymnasium single-agent view (residual mode, random scenario): one learner, others scripted."""
    from platoon_env.envs.single import PlatoonFollowerEnv

    env = PlatoonFollowerEnv(agent="follower_2", residual_scale=0.3, scenario="random")
    rng = np.random.default_rng(99)
    obs, info = env.reset(seed=seed)
    rec = {"obs": [obs], "act": [], "rew": [], "term": [], "trunc": [], "poses": [env.parallel_env.world.poses.copy()]}
    rec.update({f"info_{k}": [float(info[k])] for k in INFO_KEYS})
    for _ in range(steps):
        a = rng.normal(0, 0.5, 2).astype(np.float32)
        obs, r, te, tr, info = env.step(a)
        rec["obs"].append(obs)
        rec["act"].append(a)
        rec["rew"].append(r)
        rec["term"].append(te)
        rec["trunc"].append(tr)
        rec["poses"].append(env.parallel_env.world.poses.copy())
        for k in INFO_KEYS:
            rec[f"info_{k}"].append(float(info[k]))
        if te or tr:
            break
    return {f"ep0_{k}": np.asarray(v) for k, v in rec.items()}


def main() -> int:
    only = set(sys.argv[1:])
    if not only or "single_residual" in only:
        data = record_single()
        np.savez_compressed(HERE / "v0_single_residual.npz", seed=21, **data)
        print("single_residual", data["ep0_obs"].shape)
    for name, (kwargs, seed, steps, mode) in cases().items():
        if only and name not in only:
            continue
        data = record(kwargs, seed, steps, mode)
        np.savez_compressed(HERE / f"v0_{name}.npz", seed=seed, steps=steps, mode=mode, **data)
        print(name, {k: v.shape for k, v in data.items() if k.endswith("_obs")})
    return 0


if __name__ == "__main__":
    sys.exit(main())
