"""``paper``: the paper's experiment (section 5): the indoor lab loop, the leader at 0.15 m/s for
722 s, two followers in the formation of Table 1 (more followers continue the column)."""

from platoon_env.task.formation import PAPER_DURATION_S
from platoon_env.task.scenarios.base import RouteScenario

PAPER = RouteScenario("paper", map="lab", route="default", leader_speed_mps=0.15, duration_s=PAPER_DURATION_S,
                      formation="paper")
