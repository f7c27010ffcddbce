"""SlamConfig: the paper's defaults, the presets, the stages, validation of every field against its
declared domain (the refused values are generated from the dataclass fields), the constraints
between fields, and changing nested fields."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from platoon_env.config import EnvConfig
from platoon_env.config._validate import ConfigError
from platoon_env.slam._fields import domain_of
from platoon_env.slam.config import (
    PRESETS,
    STAGES,
    CorrelativeConfig,
    GuardConfig,
    SearchConfig,
    SlamConfig,
    logit,
    preset,
)


def _flat(cfg: SlamConfig) -> dict:
    """Every field of a configuration by its path (``"search.rounds"``)."""
    out = {}
    for f in dataclasses.fields(cfg):
        value = getattr(cfg, f.name)
        if f.name in STAGES:
            out.update({f"{f.name}.{g.name}": getattr(value, g.name) for g in dataclasses.fields(value)})
        else:
            out[f.name] = value
    return out


def test_defaults_are_the_papers_values():
    c = SlamConfig()
    assert c.cell_size_m == 0.2
    assert c.window_cells == 100 and c.n_window == 10_000
    assert c.maps.p_add == 0.05 and c.maps.p_min == 0.0001
    assert c.maps.measurement_threshold == 0.5 and c.maps.occupied_threshold == 0.9
    assert c.search.n_candidates == 50 and c.search.rounds == 1
    assert SlamConfig.paper() == c == preset("paper")
    # choices the paper leaves open (see platoon_env.slam.config)
    assert c.search.readout == "top_mean" and c.search.readout_k == 10
    assert c.grid_offset_m == 0.125 and c.maps.free_surface_cells == 4.0
    assert math.isclose(c.window_m, 20.0)
    assert math.isclose(c.maps.logodds_occupied, math.log(9.0))
    assert c.guard.enabled and c.seed_own_scan and not c.recovery.enabled and c.refine.iterations == 0


def test_the_presets_differ_from_the_papers_in_exactly_their_documented_fields():
    paper, imp, full = (_flat(preset(name)) for name in ("paper", "improved", "full"))
    assert {k: v for k, v in imp.items() if paper[k] != v} == {
        "cell_size_m": 0.1, "window_cells": 400, "search.rounds": 3, "maps.p_add": 0.1, "maps.p_min": 0.3,
        "recovery.lambda_ratio": 0.5, "refine.iterations": 10}
    assert {k: v for k, v in full.items() if imp[k] != v} == {"front_end": "correlative", "loop.enabled": True}
    assert preset("improved") == SlamConfig.improved() and preset("full") == SlamConfig.full()
    assert set(PRESETS) == {"paper", "improved", "full"}


def test_unknown_preset_is_a_clear_error():
    with pytest.raises(ConfigError, match="unknown SLAM preset 'fast'.*paper.*improved"):
        preset("fast")


# ---------------------------------------------------------------- every field against its domain
def _fields_with_domains():
    """``(stage or None, field)`` of every field of SlamConfig and its stages with a domain."""
    out = [(None, f) for f in dataclasses.fields(SlamConfig) if domain_of(f) is not None]
    for stage, cls in STAGES.items():
        out += [(stage, f) for f in dataclasses.fields(cls)]
    return out


FIELDS = _fields_with_domains()


def _invalid_values(dom) -> list:
    """Values outside a field's domain: wrong types (bools where a number is meant, floats where an
    integer is), NaN and infinities, and values just past each bound."""
    if dom.kind == "flag":
        return [1, 0, 1.0, None, "yes"]
    if dom.kind == "choice":
        return [dom.choices[0].upper() + "_", None, 1]
    if dom.kind == "count":
        bad = [True, False, None, float(dom.lo), dom.lo + 0.5, dom.lo - 1]
        return bad + ([dom.hi + 1] if dom.hi is not None else [])
    bad = [math.nan, math.inf, -math.inf, True, False, None, "1.0"]
    if dom.lo is not None:
        bad += [dom.lo if dom.lo_open else float(np.nextafter(dom.lo, -math.inf)), dom.lo - 1.0]
    if dom.hi is not None:
        bad += [dom.hi if dom.hi_open else float(np.nextafter(dom.hi, math.inf)), dom.hi + 1.0]
    return bad


def test_every_field_has_a_domain():
    for stage, cls in STAGES.items():
        assert all(domain_of(f) is not None for f in dataclasses.fields(cls)), stage
    assert {f.name for f in dataclasses.fields(SlamConfig) if domain_of(f) is None} == set(STAGES)


def _make(stage: str | None, name: str, value, through_replace: bool):
    if stage is None:
        return SlamConfig(**{name: value})
    if through_replace:
        return SlamConfig().replace(**{f"{stage}.{name}": value})
    return STAGES[stage](**{name: value})


@pytest.mark.parametrize("stage, f", FIELDS, ids=[f"{s}.{f.name}" if s else f.name for s, f in FIELDS])
def test_every_field_refuses_its_invalid_values(stage, f):
    path = f"SlamConfig.{stage}.{f.name}" if stage else f"SlamConfig.{f.name}"
    for bad in _invalid_values(domain_of(f)):
        for through_replace in (False, True):
            with pytest.raises(ConfigError) as err:
                _make(stage, f.name, bad, through_replace)
            assert f"{path} must be" in str(err.value) and f"got {bad!r}" in str(err.value), str(err.value)


def test_a_zero_base_spread_is_refused_and_the_smallest_positive_one_runs():
    with pytest.raises(ConfigError, match=r"^SlamConfig\.search\.spread_xy_base_m must be > 0, got 0\.0$"):
        SlamConfig().replace(**{"search.spread_xy_base_m": 0.0})
    from platoon_env.slam.estimators import ScanMatcherSLAM
    from platoon_env.slam.synthetic import box_world, cast_scan, sim_geometry

    geom = sim_geometry()
    slam = ScanMatcherSLAM(SlamConfig().replace(**{"search.spread_xy_base_m": 1e-9}), geom,
                           rng=np.random.default_rng(0))
    scan = cast_scan(box_world(6.0, 4.0), (2.0, 2.0, 0.0), geom)
    slam.reset((2.0, 2.0, 0.0))
    steps = [slam.update(scan, (0.0, 0.0, 0.0)) for _ in range(8)]  # no motion: the spread is the base alone
    assert all(np.isfinite(s.pose).all() and np.isfinite(s.uncertainty_m) for s in steps)


@pytest.mark.parametrize("bad", [-1.0, math.nan, math.inf, 1.5])
def test_the_correlative_recovery_ratio_is_a_ratio(bad):
    for make in (lambda: CorrelativeConfig(recover_min_ratio=bad), lambda: preset("full").replace(
            **{"csm.recover_min_ratio": bad})):
        with pytest.raises(ConfigError) as err:
            make()
        assert str(err.value).startswith("SlamConfig.csm.recover_min_ratio must be ")
        assert str(err.value).endswith(f", got {bad!r}")


def test_values_on_the_closed_bounds_are_accepted():
    SlamConfig(cell_size_m=0.01, window_cells=2, em_margin_cells=0).with_cell_size(5.0)
    SlamConfig().replace(maps={"p_add": 0.5, "free_margin_m": 0.0}, search={"round_shrink": 1.0, "rounds": 10},
                         recovery={"lambda_ratio": 1.0}, refine={"iterations": 0, "max_rotation_rad": math.pi},
                         guard={"lambda_ratio": 0.0})
    CorrelativeConfig(resolution_m=1.0, recover_min_ratio=0.0, recover_theta_rad=math.pi)


# ---------------------------------------------------------------- constraints between fields
@pytest.mark.parametrize("changes, needle", [
    ({"recovery.min_history": 21}, "SlamConfig.recovery.min_history must be <= history (20), got 21"),
    ({"maps.logodds_max": 2.0}, "SlamConfig.maps.logodds_max must exceed logit(occupied_threshold)"),
    ({"odometry.adapt_min": 5.0}, "SlamConfig.odometry.adapt_max must be >= adapt_min (5.0), got 4.0"),
    ({"loop.enabled": True}, "SlamConfig.loop.enabled needs front_end='correlative'"),
    ({"front_end": "correlative", "csm.resolution_m": 0.01, "csm.max_range_m": 60.0}, "SlamConfig.csm: a submap of"),
    ({"recovery.spread_theta_rad": 6.28}, "search.spread_theta_base_rad + recovery.spread_theta_rad must be <= 2 pi"),
])
def test_constraints_between_fields(changes, needle):
    with pytest.raises(ConfigError) as err:
        SlamConfig().replace(**changes)
    assert needle in str(err.value)


def test_the_wide_search_bounds_apply_only_when_it_can_run():
    # the recovery search and the guard's wide search share the recovery stage; with both off it never runs
    off = {"guard.enabled": False, "recovery.spread_xy_m": 10.0}
    assert SlamConfig().replace(**off).recovery.spread_xy_m == 10.0
    with pytest.raises(ConfigError, match="spread_xy_base_m \\+ recovery.spread_xy_m"):
        SlamConfig().replace(**off, **{"recovery.lambda_ratio": 0.5})


# ---------------------------------------------------------------- changing fields
def test_replace_by_path_by_mapping_and_by_stage():
    c = SlamConfig()
    a = c.replace(**{"guard.enabled": False, "search.rounds": 3}, cell_size_m=0.1)
    b = c.replace(guard={"enabled": False}, search={"rounds": 3}, cell_size_m=0.1)
    d = c.replace(guard=GuardConfig(enabled=False), search=SearchConfig(rounds=3), cell_size_m=0.1)
    assert a == b == d and not a.guard.enabled and a.search.rounds == 3 and a.cell_size_m == 0.1
    assert a.guard.merge_after == c.guard.merge_after and c.guard.enabled  # the rest kept, the original untouched
    assert c.replace(**{"search.rounds": 2}, search={"readout_k": 4}).search == SearchConfig(rounds=2, readout_k=4)


@pytest.mark.parametrize("changes, needle", [
    ({"guard.min_ratio": 2.0}, "SlamConfig.guard has no field(s) ['min_ratio']"),
    ({"nope.rounds": 2}, "SlamConfig has no field 'nope'"),
    ({"cell_size_m.x": 2}, "SlamConfig.cell_size_m is not a stage"),
    ({"sampling": "halton"}, "SlamConfig has no field 'sampling'"),
    ({"search": {"rounds": 0}}, "SlamConfig.search.rounds must be an integer >= 1, got 0"),
])
def test_replace_refuses_unknown_names_and_revalidates(changes, needle):
    with pytest.raises(ConfigError) as err:
        SlamConfig().replace(**changes)
    assert needle in str(err.value)


def test_a_stage_must_be_its_dataclass():
    with pytest.raises(ConfigError, match="SlamConfig.search must be a SearchConfig, got"):
        SlamConfig(search={"rounds": 3})  # type: ignore[arg-type]


def test_with_cell_size_keeps_window_in_metres():
    c = SlamConfig().with_cell_size(0.1)
    assert c.cell_size_m == 0.1 and c.window_cells == 200
    assert math.isclose(c.window_m, SlamConfig().window_m)
    with pytest.raises(ConfigError):
        SlamConfig().with_cell_size(0.0)


def test_frozen_and_hashable():
    c = SlamConfig()
    with pytest.raises(dataclasses.FrozenInstanceError):
        c.cell_size_m = 0.1  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        c.maps.p_add = 0.1  # type: ignore[misc]
    assert hash(c) == hash(SlamConfig()) and c.recovery_search is SlamConfig().recovery_search


def test_the_v0_environment_turns_the_guard_the_seeding_and_the_late_leader_start_off():
    slam = EnvConfig.v0().slam
    assert not slam.guard.enabled and not slam.seed_own_scan and not slam.leader_start_by_odometry
    assert slam.replace(seed_own_scan=True, leader_start_by_odometry=True, **{"guard.enabled": True}) == SlamConfig()


def test_logit():
    assert logit(0.5) == 0.0
    assert math.isclose(logit(0.9), math.log(9.0))


def test_a_configuration_saved_with_single_level_names_is_sorted_into_the_stages():
    import json
    from pathlib import Path

    from platoon_env.slam.config import nest_flat_fields

    saved = Path(__file__).resolve().parents[1] / "training" / "policies" / "ppo_residual" / "config.json"
    flat = json.loads(saved.read_text())["env_config"]["slam"]
    assert "refine_iterations" in flat and flat["guard"] is True  # the single-level names
    nested = nest_flat_fields(flat)
    assert SlamConfig(**{k: STAGES[k](**v) if k in STAGES else v for k, v in nested.items()}) == SlamConfig()
    assert nest_flat_fields(dataclasses.asdict(SlamConfig())) == dataclasses.asdict(SlamConfig())
    with pytest.raises(ConfigError, match="SlamConfig.sampling 'gaussian' is not available"):
        nest_flat_fields({**flat, "sampling": "gaussian"})
