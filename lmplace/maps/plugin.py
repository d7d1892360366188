"""Built-in plugin: the occupancy-grid map."""

from __future__ import annotations

from lmplace.hookspecs import hookimpl


def _occupancy_grid(path, working_resolution_m: float = 0.5):
    """Factory ``(path, working_resolution_m=0.5) -> OccupancyGridMap`` (ROS map_server YAML)."""
    from lmplace.maps.grid import OccupancyGridMap

    return OccupancyGridMap.from_yaml(path, working_resolution_m=working_resolution_m)


def _example_file(folder):
    """A small map of this kind in ``folder``, for the contract checks of lmplace.testing."""
    from lmplace.maps._tiny import tiny_room
    from lmplace.maps.ros import write_ros_map

    return write_ros_map(tiny_room(), folder / "tiny.yaml")


_occupancy_grid.suffixes = (".yaml", ".yml")  # load_map picks this kind for these files
_occupancy_grid.example_file = _example_file


@hookimpl
def lmplace_register_maps(register):
    register("occupancy-grid", _occupancy_grid,
             summary="occupancy grid from a ROS map_server YAML + PGM/PNG")
