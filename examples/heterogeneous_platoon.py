"""A heterogeneous platoon: two robot types (a small fast one and a large slow one with a narrower,
shorter-range laser) alternating behind the leader, with SLAM.

    python examples/heterogeneous_platoon.py
"""

import platoon_env
from baselines import PaperController
from platoon_env.config import EnvConfig, LaserSpec, RobotSpec

SMALL = RobotSpec()  # the paper's robot: 0.25 m radius, 0.5 m/s
LARGE = RobotSpec(radius_m=0.35, track_width_m=0.5, max_speed_mps=0.4, max_yaw_rate_radps=1.2,
                  max_wheel_speed_mps=0.5)
LASER = LaserSpec()  # 270 deg, 1081 beams, 30 m
SHORT = LaserSpec(n_beams=721, max_range_m=20.0, mount_x_m=0.2)  # a cheaper scanner, further forward

config = EnvConfig(scenario="paper", localization="slam", n_followers=4, max_cycles=1200,
                   robots=(SMALL, SMALL, LARGE, SMALL, LARGE), lasers=(LASER, LASER, SHORT, LASER, SHORT))

if __name__ == "__main__":
    env = platoon_env.parallel_env(config=config)
    obs, infos = env.reset(seed=0)
    policy = PaperController.for_env(env)  # scales each follower's action by its own robot's limits
    while env.agents:
        obs, rewards, terminations, truncations, infos = env.step(policy.act(obs))
    for agent, info in infos.items():
        print(f"{agent}: tracking {info['tracking_error_m']:.3f} m, gap {info['gap_error_m']:+.3f} m, own pose "
              f"error {info['pose_error_m']:.3f} m, collided: {info['collided']}")
