"""SlamConfig: the paper's defaults, validation, presets."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from platoon_env.config._validate import ConfigError
from platoon_env.slam.config import PRESETS, SlamConfig, logit, preset


def test_defaults_are_the_papers_values():
    c = SlamConfig()
    assert c.cell_size_m == 0.2
    assert c.window_cells == 100 and c.n_window == 10_000
    assert c.p_add == 0.05 and c.p_min == 0.0001
    assert c.measurement_threshold == 0.5 and c.occupied_threshold == 0.9
    assert c.n_candidates == 50 and c.rounds == 1
    assert SlamConfig.paper() == c == preset("paper")
    # choices the paper leaves open (see platoon_env.slam.config)
    assert c.sampling == "halton" and c.readout == "top_mean" and c.readout_k == 10
    assert c.grid_offset_m == 0.125 and c.free_surface_cells == 4.0
    assert math.isclose(c.window_m, 20.0)
    assert math.isclose(c.logodds_occupied, math.log(9.0))


def test_improved_preset_differs_and_is_valid():
    imp = preset("improved")
    assert imp == SlamConfig.improved()
    assert imp.rounds > 1 and imp != SlamConfig()
    assert set(PRESETS) == {"paper", "improved", "full"}


def test_unknown_preset_is_a_clear_error():
    with pytest.raises(ConfigError, match="unknown SLAM preset 'fast'.*paper.*improved"):
        preset("fast")


@pytest.mark.parametrize("field, value", [
    ("cell_size_m", -0.2), ("cell_size_m", float("nan")), ("window_cells", 1), ("window_cells", 10.5),
    ("p_add", 0.0), ("p_min", 0.5), ("p_hit_max", 1.0), ("occupied_threshold", 1.0),
    ("n_candidates", 0), ("rounds", 0), ("round_shrink", 0.0), ("spread_xy_base_m", -1.0),
    ("free_on_no_return", 1), ("logodds_min", 0.5), ("logodds_max", 1.0), ("min_valid_points", -1),
    ("sampling", "sobol"), ("readout", "mean"), ("readout_k", 0), ("grid_offset_m", float("inf")),
    ("recovery_lambda_ratio", -0.5), ("recovery_history", 0), ("recovery_min_history", 21),
    ("recovery_spread_theta_rad", float("nan")), ("recovery_candidates_factor", 2.5),
    ("refine_iterations", -1), ("refine_search_cells", 1.5), ("refine_max_pair_m", 0.0),
    ("refine_max_rotation_rad", -0.1), ("refine_min_pairs", 0),
])
def test_invalid_values_name_field_and_value(field, value):
    with pytest.raises(ConfigError) as err:
        SlamConfig(**{field: value})
    assert field in str(err.value) and repr(value) in str(err.value)


def test_with_cell_size_keeps_window_in_metres():
    c = SlamConfig().with_cell_size(0.1)
    assert c.cell_size_m == 0.1 and c.window_cells == 200
    assert math.isclose(c.window_m, SlamConfig().window_m)
    with pytest.raises(ConfigError):
        SlamConfig().with_cell_size(0.0)


def test_frozen_and_replace_revalidates():
    c = SlamConfig()
    with pytest.raises(AttributeError):
        c.p_add = 0.1  # type: ignore[misc]
    with pytest.raises(ConfigError):
        replace(c, p_min=-1.0)


def test_logit():
    assert logit(0.5) == 0.0
    assert math.isclose(logit(0.9), math.log(9.0))
