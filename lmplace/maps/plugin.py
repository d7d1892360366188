"""Built-in plugin: the occupancy-grid map."""

from __future__ import annotations

from lmplace.hookspecs import hookimpl


def _occupancy_grid(path, working_resolution_m: float = 0.5,
                    occupied_thresh: float | None = None, free_thresh: float | None = None):
    """Factory ``(path, working_resolution_m=0.5, ...) -> OccupancyGridMap`` (ROS map_server
    YAML).

    Parameters
    ----------
    working_resolution_m : float
        Cell size of the working grid, metres.
    occupied_thresh : float, optional
        Overrides the YAML's ``occupied_thresh`` (0..1; a map with grey walls needs a lower one).
    free_thresh : float, optional
        Overrides the YAML's ``free_thresh`` (0..1, below ``occupied_thresh``).
    """
    from lmplace.maps.grid import OccupancyGridMap

    return OccupancyGridMap.from_yaml(path, working_resolution_m=working_resolution_m,
                                      occupied_thresh=occupied_thresh, free_thresh=free_thresh)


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
