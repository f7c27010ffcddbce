"""A scenario of your own: your building's ROS map file, your leader's waypoints, and a leader speed
drawn anew every episode. Registered by name, it runs everywhere a built-in scenario runs:

    python examples/custom_scenario.py
    platoon --import examples.custom_scenario train --scenario my_lab --out runs/my_lab
"""

from pathlib import Path

import platoon_env
from baselines import PaperController
from platoon_env.task.scenarios import RouteScenario, register_scenario, uniform

MAP = Path(__file__).parent / "maps" / "my_lab.yaml"  # map_server files, e.g. from a SLAM run of your floor

MY_LAB = register_scenario(RouteScenario(
    "my_lab",
    map=str(MAP),
    route=[(2.5, 2.5), (21.5, 2.5), (21.5, 11.5), (2.5, 11.5)],  # the leader's loop [m], corners rounded
    closed=True,
    leader_speed_mps=uniform(0.1, 0.2),  # drawn from the episode's generator
    duration_s=120.0,
    formation="column",
    column_gap_m=1.5,
))

if __name__ == "__main__":
    env = platoon_env.parallel_env(scenario="my_lab", localization="slam")
    policy = PaperController.for_env(env)
    for seed in (0, 1):
        obs, infos = env.reset(seed=seed)
        while env.agents:
            obs, rewards, terminations, truncations, infos = env.step(policy.act(obs))
        print(f"seed {seed}: leader at {env.scenario.leader_speed_mps:.3f} m/s, tracking error "
              f"{infos['follower_2']['tracking_error_m']:.3f} m, collided: {infos['follower_2']['collided']}")
