"""Recorded logs of any supported format: CARMEN text logs and ROS 1/2 bags.

:func:`read_log` picks the reader by the path: a ROS 1 ``.bag`` file or a ROS 2 bag folder
(:func:`lmplace.maps.bags.is_bag`) is read with :func:`lmplace.maps.bags.read_bag_log`, anything
else as a CARMEN log (:func:`lmplace.maps.carmen.read_carmen_log`). Both give a
:class:`lmplace.maps.carmen.CarmenLog`, and both compare the odometry with the truth poses when
the log has them (:func:`check_odometry`: one warning line when they disagree).
"""

from __future__ import annotations

import functools

from lmplace.maps.bags import BagTopics, is_bag, read_bag_log
from lmplace.maps.carmen import (
    CarmenLog,
    OdometryCheck,
    OdometryWarning,
    check_odometry,
    odometry_sign_from_truth,
    read_carmen_log,
)

__all__ = ["OdometryCheck", "check_log", "check_odometry", "odometry_sign_from_truth",
           "read_log", "read_log_quietly"]


def read_log(path, *, skip_malformed: bool = False,
             topics: BagTopics | None = None) -> CarmenLog:
    """Read a CARMEN log or a ROS bag (``topics`` applies to bags only)."""
    if is_bag(path):
        return read_bag_log(path, topics)
    return read_carmen_log(path, skip_malformed=skip_malformed)


@functools.lru_cache(maxsize=2)
def read_log_quietly(path: str) -> CarmenLog:
    """The whole log at ``path`` (malformed lines skipped, a bag's topics found as ``maps
    from-log`` finds them), read once per process and without the odometry check's warning.

    For callers that read one log several times and say the odometry warning once themselves
    (a study: its spec checks the log for truth poses, its trials read the scans). The cached
    log is shared: do not modify it.
    """
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", OdometryWarning)
        return read_log(path, skip_malformed=True)


def check_log(path, *, topics: BagTopics | None = None) -> OdometryCheck:
    """The odometry of a recorded log against its truth (``lmplace maps check-log``).

    Raises
    ------
    InputError
        For a bag without truth poses (nothing to check against).
    """
    import warnings

    from lmplace.errors import InputError

    with warnings.catch_warnings():  # the diagnosis says it all
        warnings.simplefilter("ignore")
        log = read_log(path, topics=topics)
    if log.info.get("truth") == "odometry":
        raise InputError("the bag has no ground-truth poses to check the odometry against "
                         "(give --truth-topic, or record /tf from the map frame)", source=path)
    return check_odometry(log)
