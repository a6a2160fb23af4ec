"""Occupancy grids (ROS map_server YAML + PGM), distance fields and exact ray casting."""

from tagloc.maps.distance import distance_field
from tagloc.maps.grid import FREE, OCCUPIED, UNKNOWN, OccupancyGrid, load_map, save_map
from tagloc.maps.raycast import cast_ray, raycast

__all__ = [
    "FREE",
    "OCCUPIED",
    "UNKNOWN",
    "OccupancyGrid",
    "cast_ray",
    "distance_field",
    "load_map",
    "raycast",
    "save_map",
]
