"""The paper's control (§4): target-path generation and the tracking/gap laws."""

from platoon_env.control.laws import gap_speed, tracking_yaw_rate
from platoon_env.control.path import (
    PathSamples,
    Projection,
    fillet_polyline,
    fit_smoothing_spline,
    generate_target_path,
    offset_knots,
    select_knots,
)

__all__ = [
    "PathSamples",
    "Projection",
    "fillet_polyline",
    "fit_smoothing_spline",
    "generate_target_path",
    "offset_knots",
    "select_knots",
    "gap_speed",
    "tracking_yaw_rate",
]
