"""Fixtures of the reliability tests: a small walled map as ROS files."""

from __future__ import annotations

import pytest
from reliability_helpers import box_grid

from lmplace.maps.ros import write_ros_map


@pytest.fixture
def box_map(tmp_path):
    return write_ros_map(box_grid(), tmp_path / "box" / "map.yaml")
