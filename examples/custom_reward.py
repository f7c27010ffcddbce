"""A task of your own: an energy reward term, the estimated leader speed in the observation and an
episode that ends when a follower falls 3 m behind. Nothing in platoon_env is edited.

    python examples/custom_reward.py           (or: platoon train --task examples.custom_reward:task ...)
"""

import platoon_env
from baselines import PaperController
from platoon_env.task import Task, observation_term, reward_term, termination


@reward_term("energy", weight=0.1)
def energy(rec):
    """Penalise the squared normalised actions (a proxy for the motors' energy)."""
    return -(rec.action_v**2 + rec.action_omega**2)


@observation_term("leader_speed_estimate", low=0.0, high=2.0, unit="m/s")
def leader_speed(rec):
    """The leader's speed from its latest broadcast."""
    return rec.leader_speed_mps


@termination("fell_behind")
def fell_behind(rec):
    """The follower is more than 3 m behind its gap set-point."""
    return rec.gap_error_m > 3.0


task = Task.default().add(energy, leader_speed, fell_behind)

if __name__ == "__main__":
    env = platoon_env.parallel_env(scenario="paper", task=task, max_cycles=300)
    obs, infos = env.reset(seed=0)
    policy = PaperController.for_env(env)
    while env.agents:
        obs, rewards, terminations, truncations, infos = env.step(policy.act(obs))
    print({a: info["reward_terms"] for a, info in infos.items()})
