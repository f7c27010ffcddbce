"""``office``: an office floor's hallway loop, the leader at 0.15 m/s for 300 s; a column 1.5 m
apart that splits left and right at 120 s and spreads to 2 m gaps at 200 s."""

from platoon_env.task.formation import FormationPhase, FormationSchedule, column_schedule
from platoon_env.task.scenarios.base import RouteScenario


def office_schedule(n_followers: int) -> FormationSchedule:
    """The office formation for ``n_followers``."""
    base = column_schedule(n_followers, 1.5).phases[0]
    return FormationSchedule((base,
                              FormationPhase(120.0, tuple(0.5 * (-1) ** k for k in range(n_followers)), base.d2_m),
                              FormationPhase(200.0, base.d1_m, tuple(2.0 * (k + 1) for k in range(n_followers)))))


OFFICE = RouteScenario("office", map="office", route="default", leader_speed_mps=0.15, duration_s=300.0,
                       formation=office_schedule)
