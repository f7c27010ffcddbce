"""Occupancy maps: the grid type, ROS map_server I/O, built-in indoor maps, procedural maps."""

from platoon_env.maps.builtin import BUILTIN_MAPS, builtin_map, builtin_route, builtin_routes
from platoon_env.maps.draw import (
    MapBuilder,
    WallFeature,
    dress_walls,
    polyline_length,
    route_clearance_m,
    sample_route,
)
from platoon_env.maps.grid import OccupancyMap
from platoon_env.maps.procedural import FloorPlan, generate_map
from platoon_env.maps.ros import (
    MapFormatError,
    load_ros_map,
    ros_occupancy_values,
    save_probability_map,
    save_ros_map,
)

__all__ = [
    "BUILTIN_MAPS",
    "FloorPlan",
    "MapBuilder",
    "MapFormatError",
    "OccupancyMap",
    "WallFeature",
    "builtin_map",
    "builtin_route",
    "builtin_routes",
    "dress_walls",
    "sample_route",
    "generate_map",
    "load_ros_map",
    "polyline_length",
    "ros_occupancy_values",
    "route_clearance_m",
    "save_probability_map",
    "save_ros_map",
]
