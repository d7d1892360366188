"""ROS 1 ``.bag`` files and ROS 2 bag folders as recorded logs (scans, odometry, truth).

A bag becomes the same :class:`lmplace.maps.carmen.CarmenLog` a CARMEN file gives, so
``maps from-log``, ``localize --log`` and log environments of studies read either:

* **scans**: ``sensor_msgs/LaserScan`` on one topic (``scan_topic``; by default the only
  LaserScan topic). Bearings are ``angle_min + i·angle_increment``; readings that are not
  finite, below ``range_min`` or at/above ``range_max`` are no return (``inf``), as REP 117
  says. A scan's time is its header stamp (the bag's receive time if the stamp is zero).
* **odometry**: ``nav_msgs/Odometry`` on ``odom_topic`` (by default the only Odometry topic
  that is not the truth), or else ``/tf`` from ``odom_frame`` to ``base_frame``. The increment
  of scan ``k`` is the odometry pose at scan ``k`` relative to the one at scan ``k-1``.
* **truth** (the log's ``poses``): ``truth_topic`` (``nav_msgs/Odometry``,
  ``geometry_msgs/PoseStamped`` or ``PoseWithCovarianceStamped``; by default one of
  :data:`TRUTH_TOPICS` when present), or else ``/tf`` from ``map_frame`` to ``base_frame``
  (e.g. recorded while SLAM or AMCL ran). Without either, the odometry poses stand in and
  ``info["truth"]`` says ``"odometry"``.

Poses are interpolated at the scan times (linear in position, in the unwrapped heading); scans
outside a source's time span are dropped and counted in ``skipped``. A static transform from
``base_frame`` to the scan's frame (``/tf_static``) is applied, so poses are laser poses as in
CARMEN logs.

References
----------
rosbags (Ternaris), https://ternaris.gitlab.io/rosbags/ ; REP 105 (coordinate frames), REP 117
(laser readings).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from lmplace.errors import InputError, LmplaceWarning
from lmplace.geometry import compose_pose, relative_pose, wrap_angle
from lmplace.maps.carmen import CarmenLog, warn_on_odometry

__all__ = ["BagTopics", "TRUTH_TOPICS", "is_bag", "read_bag_log"]

LASER = "sensor_msgs/msg/LaserScan"
ODOMETRY = "nav_msgs/msg/Odometry"
POSE_TYPES = (ODOMETRY, "geometry_msgs/msg/PoseStamped",
              "geometry_msgs/msg/PoseWithCovarianceStamped")
TF_TYPE = "tf2_msgs/msg/TFMessage"
#: Topics taken as ground truth when present and no ``truth_topic`` is given.
TRUTH_TOPICS = ("/ground_truth", "/base_pose_ground_truth", "/groundtruth", "/gt_pose")
#: A scan may lie this far (seconds) outside a pose source's time span and still be kept.
TIME_SLACK_S = 0.05

#: Peak bytes per range reading while a bag is read (the scans' list, the stacked, sorted and
#: kept copies and the no-return mask; as CARMEN logs' BYTES_PER_READING).
BAG_BYTES_PER_READING = 48

_INSTALL = "reading ROS bags needs the optional package rosbags: pip install 'lmplace[bags]'"


@dataclass(frozen=True)
class BagTopics:
    """Which topics and frames to read (``None``: chosen as the module docstring says)."""

    scan_topic: str | None = None
    odom_topic: str | None = None
    truth_topic: str | None = None
    odom_frame: str = "odom"
    base_frame: str = "base_link"
    map_frame: str = "map"


def is_bag(path) -> bool:
    """True for a ROS 1 ``.bag`` file or a ROS 2 bag folder (``metadata.yaml`` inside)."""
    p = Path(path)
    if p.is_dir():
        return (p / "metadata.yaml").is_file()
    return p.suffix == ".bag" or p.suffix in (".db3", ".mcap")


@dataclass
class _Series:
    """Timestamped planar poses of one source (seconds, x, y, yaw)."""

    t: list = field(default_factory=list)
    pose: list = field(default_factory=list)

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        t = np.asarray(self.t, dtype=np.float64)
        p = np.asarray(self.pose, dtype=np.float64).reshape(-1, 3)
        order = np.argsort(t, kind="stable")
        return t[order], p[order]


def _yaw(q) -> float:
    """Heading of a quaternion (rotation about z; REP 103)."""
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def _stamp(header, fallback_ns: int) -> float:
    ns = int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)
    return (ns if ns > 0 else fallback_ns) * 1e-9


def _pose_of(msg) -> tuple[float, float, float]:
    pose = msg.pose.pose if hasattr(msg.pose, "pose") else msg.pose
    return float(pose.position.x), float(pose.position.y), _yaw(pose.orientation)


def _finite_pose(pose: tuple[float, float, float], path: Path, topic: str, index: int):
    """``pose`` if its position and heading are finite, else one InputError line."""
    if not all(math.isfinite(v) for v in pose):
        raise InputError(f"message {index + 1} has a non-finite pose (x, y, yaw) = "
                         f"({pose[0]:g}, {pose[1]:g}, {pose[2]:g}); expected finite numbers",
                         source=path, field=topic)
    return pose


def interpolate_poses(t: np.ndarray, poses: np.ndarray, at: np.ndarray) -> np.ndarray:
    """Poses ``(len(at), 3)`` at times ``at``: linear in x, y and the unwrapped heading."""
    th = np.unwrap(poses[:, 2])
    out = np.column_stack([np.interp(at, t, poses[:, 0]), np.interp(at, t, poses[:, 1]),
                           np.interp(at, t, th)])
    out[:, 2] = wrap_angle(out[:, 2])
    return out


class _TfSeries:
    """Transforms per (parent, child) frame pair over time, static ones separately."""

    def __init__(self):
        self.dynamic: dict[tuple[str, str], _Series] = {}
        self.static: dict[tuple[str, str], tuple[float, float, float]] = {}

    def add(self, msg, fallback_ns: int, *, static: bool, path: Path, index: int) -> None:
        for tf in msg.transforms:
            key = (tf.header.frame_id.lstrip("/"), tf.child_frame_id.lstrip("/"))
            tr = tf.transform
            pose = _finite_pose((float(tr.translation.x), float(tr.translation.y),
                                 _yaw(tr.rotation)), path,
                                "/tf_static" if static else "/tf", index)
            if static:
                self.static[key] = pose
            else:
                s = self.dynamic.setdefault(key, _Series())
                s.t.append(_stamp(tf.header, fallback_ns))
                s.pose.append(pose)

    def chain(self, parent: str, child: str, at: np.ndarray) -> np.ndarray | None:
        """``parent -> child`` poses at times ``at`` through at most two hops, or None."""
        direct = self._edge(parent, child, at)
        if direct is not None:
            return direct
        frames = {c for (p, c) in [*self.dynamic, *self.static] if p == parent}
        for mid in sorted(frames):
            first = self._edge(parent, mid, at)
            second = self._edge(mid, child, at)
            if first is not None and second is not None:
                return compose_pose(first, second)
        return None

    def _edge(self, parent: str, child: str, at: np.ndarray) -> np.ndarray | None:
        if (parent, child) in self.static:
            return np.broadcast_to(np.asarray(self.static[(parent, child)]),
                                   (len(at), 3)).copy()
        series = self.dynamic.get((parent, child))
        if series is None or not series.t:
            return None
        t, p = series.arrays()
        return interpolate_poses(t, p, at)

    def span(self, parent: str, child: str) -> tuple[float, float] | None:
        series = self.dynamic.get((parent, child))
        if series is None or not series.t:
            return None
        return min(series.t), max(series.t)


def _choose(connections, types: Sequence[str], given: str | None, what: str, flag: str,
            path: Path, *, exclude: Sequence[str] = (), prefer: Sequence[str] = ()
            ) -> str | None:
    topics = sorted({c.topic for c in connections if c.msgtype in types})
    if given is not None:
        if given not in topics:
            known = ", ".join(topics) or "none"
            raise InputError(f"no {what} topic {given!r} in the bag ({what} topics: {known})",
                             source=path, field=flag)
        return given
    topics = [t for t in topics if t not in exclude]
    for t in prefer:
        if t in topics:
            return t
    if len(topics) > 1:
        raise InputError(f"several {what} topics ({', '.join(topics)}): choose one with "
                         f"{flag}", source=path, field=flag)
    return topics[0] if topics else None


def read_bag_log(path, topics: BagTopics | None = None) -> CarmenLog:
    """Read a ROS 1 or ROS 2 bag as a :class:`~lmplace.maps.carmen.CarmenLog`.

    Parameters
    ----------
    path : str or Path
        A ``.bag`` file or a ROS 2 bag folder.
    topics : BagTopics, optional
        Topics and frames (defaults as the module docstring says).

    Raises
    ------
    InputError
        The bag cannot be read, a topic is missing or ambiguous (the candidates are listed),
        scans of different beam counts, or no odometry.
    """
    try:
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore
    except ImportError:
        raise InputError(_INSTALL, source=path) from None
    path = Path(path)
    topics = topics or BagTopics()
    if not path.exists():
        raise InputError("no such bag file or folder", source=path)
    _check_bag_files(path)
    try:
        reader = AnyReader([path], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
        reader.open()
    except Exception as exc:  # rosbags raises its own error classes per format
        raise InputError(f"cannot read the bag: {_why(exc)}", source=path) from None
    try:
        return _read(reader, path, topics)
    finally:
        try:
            reader.close()
        except Exception:  # noqa: S110 - closing a corrupt bag may fail again; reported above
            pass


def _check_bag_files(path: Path) -> None:
    """Refuse devices, pipes and sockets before the library opens them (a FIFO would block):
    a bag file, or a ROS 2 bag folder's ``metadata.yaml`` and storage files."""
    from lmplace._io import check_input_file

    if not path.is_dir():
        check_input_file(path, what="bag file")
        return
    for child in sorted(path.iterdir()):
        if child.name == "metadata.yaml" or child.suffix in (".db3", ".mcap", ".zstd"):
            check_input_file(child, what="bag file")


def _why(exc: BaseException) -> str:
    """The library's error in a few words (its class and the start of its message)."""
    text = " ".join(str(exc).split())[:120]
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def _messages(reader, connections, path: Path):
    """``(connection, ns, message)`` of a bag, turning the library's errors on a corrupt
    file (sqlite's ``CorruptError``, "Could not deserialize", a truncated chunk) into one
    InputError line naming the file."""
    stream = reader.messages(connections=connections)
    index = 0
    while True:
        try:
            conn, ns, raw = next(stream)
        except StopIteration:
            return
        except MemoryError:
            raise
        except Exception as exc:  # rosbags, sqlite and mcap raise their own classes
            raise InputError(f"corrupt bag: cannot read message {index + 1} ({_why(exc)})",
                             source=path) from None
        try:
            msg = reader.deserialize(raw, conn.msgtype)
        except MemoryError:
            raise
        except Exception as exc:
            raise InputError(f"corrupt bag: cannot decode message {index + 1} on "
                             f"{conn.topic} ({_why(exc)})", source=path) from None
        yield conn, ns, msg
        index += 1


BAG_SHRINK = ("read a part of the bag (ros2 bag convert / rosbag filter by time), or fewer "
              "beams")


def _checked_scan(msg, ranges: np.ndarray, path: Path, topic: str, index: int) -> np.ndarray:
    """The ranges of a LaserScan whose geometry is usable, else one InputError line: at least
    one beam, finite ``angle_min``/``angle_increment``, ``range_min``/``range_max`` not NaN."""
    where = f"{topic} message {index}"
    if len(ranges) == 0:
        raise InputError(f"{where} has no ranges (a zero-length scan); expected at least one "
                         "beam", source=path, field="--scan-topic")
    for name in ("angle_min", "angle_increment"):
        value = float(getattr(msg, name))
        if not math.isfinite(value):
            raise InputError(f"{where}: {name} is {value}; expected a finite angle (rad)",
                             source=path, field="--scan-topic")
    for name in ("range_min", "range_max"):
        if math.isnan(float(getattr(msg, name))):
            raise InputError(f"{where}: {name} is NaN; expected a range (m)", source=path,
                             field="--scan-topic")
    return ranges


def _read(reader, path: Path, topics: BagTopics) -> CarmenLog:
    conns = reader.connections
    scan_topic = _choose(conns, (LASER,), topics.scan_topic, "LaserScan", "--scan-topic", path)
    if scan_topic is None:
        raise InputError("the bag has no sensor_msgs/LaserScan topic", source=path,
                         field="--scan-topic")
    truth_topic = _choose(conns, POSE_TYPES, topics.truth_topic, "pose", "--truth-topic", path,
                          prefer=TRUTH_TOPICS) if topics.truth_topic else next(
        (c.topic for c in conns if c.topic in TRUTH_TOPICS and c.msgtype in POSE_TYPES), None)
    odom_topic = _choose(conns, (ODOMETRY,), topics.odom_topic, "Odometry", "--odom-topic",
                         path, exclude=[truth_topic] if truth_topic else [], prefer=("/odom",))
    wanted = {scan_topic, odom_topic, truth_topic, "/tf", "/tf_static"} - {None}
    scans: list[tuple[float, np.ndarray]] = []
    bearings = None
    scan_frame = ""
    odom, truth, tf = _Series(), _Series(), _TfSeries()
    from lmplace.resources import check_memory, default_memory_limit_bytes

    limit = default_memory_limit_bytes()
    budget = limit // BAG_BYTES_PER_READING
    n_scan_msgs = sum(int(getattr(c, "msgcount", 0) or 0) for c in conns
                      if c.topic == scan_topic)
    readings = 0
    counts: dict[str, int] = {}
    wanted_conns = [c for c in conns if c.topic in wanted]
    for conn, ns, msg in _messages(reader, wanted_conns, path):
        index = counts[conn.topic] = counts.get(conn.topic, 0) + 1
        if conn.topic == scan_topic:
            r = np.asarray(msg.ranges, dtype=np.float64)
            r = _checked_scan(msg, r, path, scan_topic, index)
            if bearings is None:
                # the bag's own message count times the beams: refused before reading them
                check_memory(float(max(n_scan_msgs, 1)) * len(r) * BAG_BYTES_PER_READING,
                             limit, f"reading the bag {path} ({n_scan_msgs:,} scans of "
                             f"{len(r):,} beams)", shrink=BAG_SHRINK)
            b = float(msg.angle_min) + float(msg.angle_increment) * np.arange(len(r))
            if bearings is None:
                bearings, scan_frame = b, msg.header.frame_id.lstrip("/")
            elif len(b) != len(bearings):
                raise InputError(f"scans of {len(b)} and {len(bearings)} beams on "
                                 f"{scan_topic}", source=path, field="--scan-topic")
            readings += len(r)
            if readings > budget:  # a bag whose index undercounts: checked as scans arrive
                check_memory(float(readings) * BAG_BYTES_PER_READING, limit,
                             f"reading the bag {path} ({len(scans) + 1:,} scans so far)",
                             shrink=BAG_SHRINK)
            bad = ~np.isfinite(r) | (r < float(msg.range_min)) | (r >= float(msg.range_max))
            scans.append((_stamp(msg.header, ns), np.where(bad, np.inf, r)))
        elif conn.topic == odom_topic or conn.topic == truth_topic:
            series = odom if conn.topic == odom_topic else truth
            series.t.append(_stamp(msg.header, ns))
            series.pose.append(_finite_pose(_pose_of(msg), path, conn.topic, index - 1))
        elif conn.msgtype == TF_TYPE:
            tf.add(msg, ns, static=conn.topic == "/tf_static", path=path, index=index - 1)
    if not scans:
        raise InputError(f"no messages on {scan_topic}", source=path, field="--scan-topic")
    t_scan = np.array([s[0] for s in scans])
    ranges = np.vstack([s[1] for s in scans])
    order = np.argsort(t_scan, kind="stable")
    t_scan, ranges = t_scan[order], ranges[order]

    def from_series(series: _Series):
        t, p = series.arrays()
        return (t[0], t[-1]), lambda at: interpolate_poses(t, p, at)

    f = topics
    if odom.t:
        odom_span, odom_at = from_series(odom)
        odom_source = odom_topic
    elif tf.span(f.odom_frame, f.base_frame) is not None:
        odom_span = tf.span(f.odom_frame, f.base_frame)
        odom_at = lambda at: tf.chain(f.odom_frame, f.base_frame, at)  # noqa: E731
        odom_source = f"/tf {f.odom_frame}->{f.base_frame}"
    else:
        raise InputError(f"no odometry: neither a nav_msgs/Odometry topic nor /tf from "
                         f"{f.odom_frame!r} to {f.base_frame!r}", source=path,
                         field="--odom-topic")
    truth_at, truth_span, truth_source = None, None, "odometry"
    if truth.t:
        truth_span, truth_at = from_series(truth)
        truth_source = truth_topic
    elif tf.chain(f.map_frame, f.base_frame, t_scan[:1]) is not None:
        truth_span = tf.span(f.map_frame, f.odom_frame) or tf.span(f.map_frame, f.base_frame)
        truth_at = lambda at: tf.chain(f.map_frame, f.base_frame, at)  # noqa: E731
        truth_source = f"/tf {f.map_frame}->{f.base_frame}"
    keep = _within(t_scan, odom_span)
    if truth_span is not None:
        keep &= _within(t_scan, truth_span)
    if not keep.any():
        raise InputError("no scan lies within the time span of the odometry"
                         + (" and the truth" if truth_span else ""), source=path)
    skipped = int((~keep).sum())
    t_scan, ranges = t_scan[keep], ranges[keep]
    odom_poses = odom_at(t_scan)
    if truth_at is None:
        warnings.warn(f"{path}: no ground-truth poses in the bag; its odometry stands in (give "
                      "--truth-topic, or record /tf from the map frame)", LmplaceWarning,
                      stacklevel=3)
    poses = truth_at(t_scan) if truth_at is not None else odom_poses.copy()
    laser = tf.static.get((f.base_frame, scan_frame))
    if laser is not None:  # poses of the laser, as CARMEN logs give them
        offset = np.broadcast_to(np.asarray(laser), poses.shape)
        poses, odom_poses = compose_pose(poses, offset), compose_pose(odom_poses, offset)
    increments = np.zeros_like(odom_poses)
    increments[1:] = relative_pose(odom_poses[:-1], odom_poses[1:])
    finite = ranges[np.isfinite(ranges)]
    log = CarmenLog(
        ranges=ranges, bearings_rad=np.asarray(bearings, dtype=np.float64), poses=poses,
        odometry=increments, odom_poses=odom_poses, timestamps=t_scan,
        max_reading_m=float(finite.max()) if finite.size else math.inf,
        line_numbers=np.flatnonzero(keep).astype(np.int64) + 1, skipped=skipped,
        source=str(path),
        info={"scan_topic": scan_topic, "odometry": odom_source, "truth": truth_source,
              "laser_offset": laser},
    )
    if truth_at is not None:  # the odometry against the truth (one warning line)
        warn_on_odometry(log, stacklevel=4)
    return log


def _within(t: np.ndarray, span: tuple[float, float]) -> np.ndarray:
    return (t >= span[0] - TIME_SLACK_S) & (t <= span[1] + TIME_SLACK_S)
