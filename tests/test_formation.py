"""Formation schedules (Table 1) and their rate-limited set-points."""

import math

import numpy as np
import pytest

from platoon_env.config import ConfigError
from platoon_env.task.formation import PAPER_TABLE_1, FormationPhase, FormationSchedule, paper_schedule


def test_table_1_as_data():
    sch = paper_schedule()
    assert sch.change_times_s == (403.0, 525.0, 645.0, 687.0)
    for t, d1, d2 in PAPER_TABLE_1:
        got1, got2 = sch.targets(t + 1.0)
        np.testing.assert_array_equal(got1, d1)
        np.testing.assert_array_equal(got2, d2)


def test_set_points_ramp_at_the_configured_rate():
    sch = paper_schedule(d1_rate_mps=0.1, d2_rate_mps=0.05)
    d1, d2 = sch.setpoints(403.0 + 4.0)
    np.testing.assert_allclose(d2, [1.5 + 0.2, 3.0 + 0.2])
    d1, d2 = sch.setpoints(403.0 + 30.0)
    np.testing.assert_allclose(d2, [2.0, 4.0])
    d1, d2 = sch.setpoints(645.0 + 5.0)
    np.testing.assert_allclose(d1, [0.5, -0.5])
    np.testing.assert_allclose(sch.setpoints(700.0)[0], [1.0, -1.0])


def test_steps_with_infinite_rate():
    sch = paper_schedule(math.inf, math.inf)
    np.testing.assert_array_equal(sch.setpoints(403.0001)[1], [2.0, 4.0])


def test_more_followers_continue_the_column():
    sch = paper_schedule().with_followers(4)
    assert sch.n_followers == 4
    np.testing.assert_allclose(sch.setpoints(0.0)[1], [1.5, 3.0, 4.5, 6.0])


def test_invalid_schedules():
    with pytest.raises(ConfigError, match="start_s"):
        FormationSchedule((FormationPhase(5.0, (0.0,), (1.0,)),))
    with pytest.raises(ConfigError, match="d2_m"):
        FormationPhase(0.0, (0.0,), (-1.0,))
    with pytest.raises(ConfigError, match="increase"):
        FormationSchedule((FormationPhase(0.0, (0.0,), (1.0,)), FormationPhase(0.0, (0.0,), (2.0,))))
    with pytest.raises(ConfigError, match="d2_rate_mps"):
        paper_schedule(d2_rate_mps=0.0)
