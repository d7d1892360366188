"""Maps: occupancy grids, ROS map_server I/O, synthetic environments, loading by kind.

>>> from lmplace.maps import load_map
>>> m = load_map("maps/intel/intel_res0.05.yaml", working_resolution_m=0.5)  # doctest: +SKIP
"""

from __future__ import annotations

from os import PathLike
from pathlib import Path
from typing import TYPE_CHECKING

from lmplace._lazy import lazy_exports
from lmplace.errors import InputError, UnknownPluginError

if TYPE_CHECKING:
    from lmplace.interfaces import MapModel
    from lmplace.maps.grid import FREE, OCCUPIED, UNKNOWN, OccupancyGrid, OccupancyGridMap
    from lmplace.maps.ros import read_ros_map, write_ros_map
    from lmplace.maps.synthetic import ENVIRONMENTS, make_environment

# Imported on first access: the plugin loader imports this package at every start-up.
__getattr__, __dir__ = lazy_exports(__name__, {
    "lmplace.maps.grid": ["FREE", "OCCUPIED", "UNKNOWN", "OccupancyGrid", "OccupancyGridMap"],
    "lmplace.maps.ros": ["read_ros_map", "write_ros_map"],
    "lmplace.maps.synthetic": ["ENVIRONMENTS", "make_environment"],
}, globals())

__all__ = [
    "ENVIRONMENTS",
    "FREE",
    "OCCUPIED",
    "UNKNOWN",
    "OccupancyGrid",
    "OccupancyGridMap",
    "load_map",
    "make_environment",
    "read_ros_map",
    "write_ros_map",
]

def kinds_for_suffix(suffix: str, registry=None) -> list[str]:
    """Map kinds whose factory declares ``suffix`` in its ``suffixes`` attribute."""
    from lmplace.registry import get_registry

    registry = registry or get_registry()
    suffix = suffix.lower()
    return [e.name for e in registry.entries("map")
            if suffix in tuple(getattr(e.factory, "suffixes", ()))]


def load_map(path: str | PathLike, kind: str | None = None, **options) -> MapModel:
    """Load a map through the registered map kinds.

    Parameters
    ----------
    path : str or path
        The map file.
    kind : str, optional
        Registered map kind (``lmplace plugins --kind map``); by default chosen from the file
        suffix among the kinds whose factory declares it (a ``suffixes`` attribute of the
        factory: ``.yaml`` / ``.yml`` are ``"occupancy-grid"``).
    **options
        Passed to the kind's factory, e.g. ``working_resolution_m``.

    Raises
    ------
    UnknownPluginError
        ``kind`` is not registered.
    InputError
        The kind cannot be told from the file name (none or several kinds claim the suffix),
        or the file is bad.
    """
    from lmplace.registry import get_registry

    path = Path(path)
    registry = get_registry()
    if kind is None:
        from lmplace._io import check_input_file

        if path.exists():  # a folder or /dev/zero: say so, not "names no map kind"
            check_input_file(path, what="map file")
        claimed = kinds_for_suffix(path.suffix, registry)
        if len(claimed) != 1:
            known = ", ".join(claimed or registry.names("map")) or "none installed"
            what = "is claimed by several map kinds" if claimed else "names no map kind"
            raise InputError(f"the suffix {path.suffix!r} {what}: pass --map-kind ({known})",
                             source=path, field="map kind")
        kind = claimed[0]
    if kind not in registry.names("map"):
        known = ", ".join(registry.names("map")) or "none installed"
        raise UnknownPluginError(f"unknown map kind {kind!r} (known: {known})")
    return registry.create("map", kind, path, **options)
