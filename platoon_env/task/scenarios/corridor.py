"""``corridor``: a long straight corridor, the leader at 0.2 m/s to its end, the followers in a
column 1.5 m apart."""

from platoon_env.task.scenarios.base import RouteScenario

CORRIDOR = RouteScenario("corridor", map="corridor", route="default", leader_speed_mps=0.2, duration_s=None,
                         formation="column", column_gap_m=1.5)
