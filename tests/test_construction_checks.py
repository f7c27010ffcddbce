"""A configuration that cannot run is refused when it is built, with one ConfigError naming the
field and the value; inputs are checked when they are given (actions, seeds); results files are
strict JSON."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from platoon_env.config import (
    CommsSpec,
    ConfigError,
    ControllerGains,
    EnvConfig,
    Kidnapping,
    LaserFaults,
    LaserSpec,
    OdometryNoise,
    PathConfig,
    RewardConfig,
    RobotSpec,
    SafetySpec,
)
from platoon_env.config._validate import Flag, Integer, Real, Windows, domains

SPECS = [f.default_factory for f in dataclasses.fields(EnvConfig)
         if f.default_factory is not dataclasses.MISSING and domains(f.default_factory)] + [Kidnapping]


# ---------------------------------------------------------------------- every field's domain
def _beyond(d):
    """Values just outside each closed end of a numeric domain, and each open end itself."""
    if isinstance(d, Integer):
        return [d.lo - 1, d.hi + 1]
    span = max(abs(d.lo), abs(d.hi), 1.0)
    return [d.lo if d.lo_open else d.lo - 1e-9 * span, d.hi if d.hi_open else d.hi + 1e-9 * span]


def _make(cls, **kw):
    return cls(**({"time_s": 1.0} if cls is Kidnapping else {}) | kw)


@pytest.mark.parametrize("cls", SPECS, ids=lambda c: c.__name__)
def test_every_declared_field_refuses_values_outside_its_domain_naming_field_and_value(cls):
    for name, d in domains(cls).items():
        bad = [None, "1", [1.0]]
        if isinstance(d, (Real, Integer)):
            bad += _beyond(d) + [True, math.nan, math.inf, 2**62 * 1.0]
        if isinstance(d, Integer):
            bad.append(float(d.lo) + 0.5)
        if isinstance(d, Flag):
            bad += [1, 0.0]
        if isinstance(d, Windows):
            bad += [((-1.0, 1.0),), ((0.0, math.nan),), ((1.0,),), ((0.0, 1.0),) * (d.max_count + 1)]
        for value in bad:
            with pytest.raises(ConfigError) as exc:
                _make(cls, **{name: value})
            assert f"{cls.__name__}.{name}" in str(exc.value), (name, value, str(exc.value))
            if isinstance(value, (int, float)) and not isinstance(value, bool) and not isinstance(d, Windows):
                assert repr(value) in str(exc.value), (name, value, str(exc.value))


@pytest.mark.parametrize("cls", SPECS, ids=lambda c: c.__name__)
def test_the_ends_of_every_domain_are_accepted_or_refused_by_a_named_check_between_fields(cls):
    for name, d in domains(cls).items():
        if not isinstance(d, (Real, Integer)):
            continue
        lo = float(np.nextafter(d.lo, d.hi)) if getattr(d, "lo_open", False) else d.lo
        hi = float(np.nextafter(d.hi, d.lo)) if getattr(d, "hi_open", False) else d.hi
        for value in (lo, hi):
            try:
                spec = _make(cls, **{name: value})
            except ConfigError as exc:  # a check between fields (e.g. track width within the footprint)
                assert not str(exc).startswith(f"{cls.__name__}.{name} must be in"), str(exc)
                continue
            assert getattr(spec, name) == value


@pytest.mark.parametrize("make, field, value", [
    (lambda: OdometryNoise(wheel_noise_var_per_m=2**62), "OdometryNoise.wheel_noise_var_per_m", "4611686018427387904"),
    (lambda: RobotSpec(wheel_radius_m=1e12), "RobotSpec.wheel_radius_m", "1000000000000.0"),
    (lambda: RobotSpec(max_speed_mps=1e12), "RobotSpec.max_speed_mps", "1000000000000.0"),
    (lambda: RobotSpec(max_yaw_accel_radps2=1e6), "RobotSpec.max_yaw_accel_radps2", "1000000.0"),
    (lambda: RobotSpec(radius_m=1e-12), "RobotSpec.radius_m", "1e-12"),
    (lambda: LaserSpec(max_range_m=1e-12), "LaserSpec.max_range_m", "1e-12"),
    (lambda: ControllerGains(k1_per_m2=1e12), "ControllerGains.k1_per_m2", "1000000000000.0"),
    (lambda: PathConfig(smoothing_std_m=1e6), "PathConfig.smoothing_std_m", "1000000.0"),
    (lambda: PathConfig(max_curvature_per_m=2**62), "PathConfig.max_curvature_per_m", "4611686018427387904"),
    (lambda: RewardConfig(collision_penalty=1e300), "RewardConfig.collision_penalty", "1e+300"),
    (lambda: RewardConfig(alive_bonus=-1e12), "RewardConfig.alive_bonus", "-1000000000000.0"),
    (lambda: RewardConfig(error_clip_m=1e6), "RewardConfig.error_clip_m", "1000000.0"),
    (lambda: CommsSpec(outages=((1e300, 1.0),)), "CommsSpec.outages[0].start_s", "1e+300"),
    (lambda: LaserFaults(glass_seed=2**64), "LaserFaults.glass_seed", "18446744073709551616"),
    (lambda: Kidnapping(time_s=1e300), "Kidnapping.time_s", "1e+300"),
    (lambda: SafetySpec(brake_decel_mps2=0.0), "SafetySpec.brake_decel_mps2", "0.0"),
])
def test_physically_meaningless_values_are_refused(make, field, value):
    with pytest.raises(ConfigError) as exc:
        make()
    assert str(exc.value).startswith(field) and value in str(exc.value), str(exc.value)


def test_numbers_are_stored_as_python_floats_and_windows_as_float_pairs():
    spec = RobotSpec(radius_m=np.float64(0.3), max_speed_mps=1)
    assert type(spec.radius_m) is float and type(spec.max_speed_mps) is float
    assert CommsSpec(outages=[[1, 2]]).outages == ((1.0, 2.0),)
