"""What a study worker builds for a trial: maps (cached per process), sensors and localizers from
the registry."""

from __future__ import annotations

import functools
import json
from typing import Any

__all__ = ["create_sensor", "load_map_cached", "localizer_factory"]


@functools.lru_cache(maxsize=8)
def _load(map_path: str, kind: str | None, resolution_m: float, options_json: str):
    from lmplace.maps import load_map

    return load_map(map_path, kind=kind, working_resolution_m=resolution_m,
                    **json.loads(options_json))


def load_map_cached(map_path: str, kind: str | None, resolution_m: float,
                    options: dict[str, Any] | None = None):
    """The map at ``map_path`` (workers run many trials of one map: cached per process)."""
    return _load(str(map_path), kind, float(resolution_m),
                 json.dumps(options or {}, sort_keys=True))


def create_sensor(name: str, options: dict[str, Any]):
    """The sensor plugin ``name`` with ``options``."""
    from lmplace.registry import get_registry

    return get_registry().create("sensor", name, **options)


def localizer_factory(name: str):
    """``make(map, sensor, ids, **options)`` of the localizer plugin ``name``."""
    from lmplace.registry import get_registry

    entry = get_registry().get("localizer", name)
    return entry.factory
