"""The physics layer: robots, odometry, laser ray casting, collisions (numpy + numba only)."""

from platoon_env.sim.lidar import Lidar
from platoon_env.sim.world import ScanRecord, World

__all__ = ["Lidar", "World", "ScanRecord"]
