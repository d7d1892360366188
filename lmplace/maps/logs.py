"""Recorded logs of any supported format: CARMEN text logs and ROS 1/2 bags.

:func:`read_log` picks the reader by the path: a ROS 1 ``.bag`` file or a ROS 2 bag folder
(:func:`lmplace.maps.bags.is_bag`) is read with :func:`lmplace.maps.bags.read_bag_log`, anything
else as a CARMEN log (:func:`lmplace.maps.carmen.read_carmen_log`). Both give a
:class:`lmplace.maps.carmen.CarmenLog`.
"""

from __future__ import annotations

from lmplace.maps.bags import BagTopics, is_bag, read_bag_log
from lmplace.maps.carmen import CarmenLog, read_carmen_log

__all__ = ["read_log"]


def read_log(path, *, skip_malformed: bool = False,
             topics: BagTopics | None = None) -> CarmenLog:
    """Read a CARMEN log or a ROS bag (``topics`` applies to bags only)."""
    if is_bag(path):
        return read_bag_log(path, topics)
    return read_carmen_log(path, skip_malformed=skip_malformed)
