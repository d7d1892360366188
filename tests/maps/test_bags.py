"""ROS 1 and ROS 2 bags written from the Intel CARMEN log read back as the same log."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lmplace.errors import InputError
from lmplace.localization.motion import compose_pose
from lmplace.maps.bags import BagTopics, is_bag
from lmplace.maps.carmen import build_map_from_log, read_carmen_log
from lmplace.maps.logs import read_log

rosbags = pytest.importorskip("rosbags")
from rosbags.typesys import Stores, get_typestore  # noqa: E402

N_SCANS = 120


@pytest.fixture(scope="module")
def intel_log(shared_data):
    log = read_carmen_log(shared_data / "logs" / "intel-corrected.log.gz").slice(0, N_SCANS)
    # A LaserScan stores float32 ranges: compare against the log as a bag can hold it.
    r32 = log.ranges.astype(np.float32).astype(np.float64)
    return log.__class__(**{**log.__dict__, "ranges": r32})


def _quat(ts, yaw):
    Q = ts.types["geometry_msgs/msg/Quaternion"]
    return Q(x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))


def _header(ts, t, frame, ros1):
    Time = ts.types["builtin_interfaces/msg/Time"]
    H = ts.types["std_msgs/msg/Header"]
    stamp = Time(sec=int(t), nanosec=int(round((t - int(t)) * 1e9)))
    return H(seq=0, stamp=stamp, frame_id=frame) if ros1 else H(stamp=stamp, frame_id=frame)


def _odometry_msg(ts, t, pose, frame, child, ros1):
    g = ts.types
    P = g["geometry_msgs/msg/Pose"](position=g["geometry_msgs/msg/Point"](
        x=float(pose[0]), y=float(pose[1]), z=0.0), orientation=_quat(ts, float(pose[2])))
    zero = g["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)
    return g["nav_msgs/msg/Odometry"](
        header=_header(ts, t, frame, ros1), child_frame_id=child,
        pose=g["geometry_msgs/msg/PoseWithCovariance"](pose=P, covariance=np.zeros(36)),
        twist=g["geometry_msgs/msg/TwistWithCovariance"](
            twist=g["geometry_msgs/msg/Twist"](linear=zero, angular=zero),
            covariance=np.zeros(36)))


def _tf_msg(ts, t, pairs, ros1):
    g = ts.types
    transforms = []
    for parent, child, pose in pairs:
        tr = g["geometry_msgs/msg/Transform"](
            translation=g["geometry_msgs/msg/Vector3"](x=float(pose[0]), y=float(pose[1]),
                                                       z=0.0),
            rotation=_quat(ts, float(pose[2])))
        transforms.append(g["geometry_msgs/msg/TransformStamped"](
            header=_header(ts, t, parent, ros1), child_frame_id=child, transform=tr))
    return g["tf2_msgs/msg/TFMessage"](transforms=transforms)


def write_bag(path, log, *, ros1: bool, use_tf: bool = False, extra_scan_topic: bool = False):
    """Scans on /scan; odometry as /odom (or /tf odom->base_link); truth as
    /base_pose_ground_truth (or /tf map->odom)."""
    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    if ros1:
        from rosbags.rosbag1 import Writer

        writer, serialize = Writer(path), ts.serialize_ros1
    else:
        from rosbags.rosbag2 import Writer

        writer, serialize = Writer(path, version=9), ts.serialize_cdr
    # an odometry chain whose increments are exactly the log's
    odom = np.empty_like(log.poses)
    odom[0] = log.odom_poses[0]
    for k in range(1, len(log)):
        odom[k] = compose_pose(odom[k - 1], log.odometry[k])
    with writer:
        scan_topics = ["/scan", "/scan_rear"] if extra_scan_topic else ["/scan"]
        scan_conns = [writer.add_connection(t, "sensor_msgs/msg/LaserScan", typestore=ts)
                      for t in scan_topics]
        if use_tf:
            tf_conn = writer.add_connection("/tf", "tf2_msgs/msg/TFMessage", typestore=ts)
        else:
            odom_conn = writer.add_connection("/odom", "nav_msgs/msg/Odometry", typestore=ts)
            truth_conn = writer.add_connection("/base_pose_ground_truth", "nav_msgs/msg/Odometry",
                                               typestore=ts)
        max_reading = log.max_reading_m if math.isfinite(log.max_reading_m) else 81.83
        for k in range(len(log)):
            t = 1000.0 + 0.2 * k
            ns = int(round(t * 1e9))
            r = np.where(np.isfinite(log.ranges[k]), log.ranges[k], max_reading)
            scan = ts.types["sensor_msgs/msg/LaserScan"](
                header=_header(ts, t, "base_link", ros1), angle_min=float(log.bearings_rad[0]),
                angle_max=float(log.bearings_rad[-1]),
                angle_increment=float(log.bearings_rad[1] - log.bearings_rad[0]),
                time_increment=0.0, scan_time=0.2, range_min=0.0, range_max=float(max_reading),
                ranges=r.astype(np.float32), intensities=np.zeros(0, np.float32))
            for conn in scan_conns:
                writer.write(conn, ns, serialize(scan, "sensor_msgs/msg/LaserScan"))
            if use_tf:
                map_odom = compose_pose(log.poses[k], _inverse(odom[k]))
                msg = _tf_msg(ts, t, [("odom", "base_link", odom[k]),
                                      ("map", "odom", map_odom)], ros1)
                writer.write(tf_conn, ns, serialize(msg, "tf2_msgs/msg/TFMessage"))
            else:
                writer.write(odom_conn, ns, serialize(
                    _odometry_msg(ts, t, odom[k], "odom", "base_link", ros1),
                    "nav_msgs/msg/Odometry"))
                writer.write(truth_conn, ns, serialize(
                    _odometry_msg(ts, t, log.poses[k], "map", "base_link", ros1),
                    "nav_msgs/msg/Odometry"))
    return odom


def _inverse(p):
    c, s = math.cos(p[2]), math.sin(p[2])
    return np.array([-(c * p[0] + s * p[1]), s * p[0] - c * p[1], -p[2]])


def _same_log(bag_log, log):
    assert bag_log.ranges.shape == log.ranges.shape
    assert np.array_equal(np.isfinite(bag_log.ranges), np.isfinite(log.ranges))
    ok = np.isfinite(log.ranges)
    assert np.allclose(bag_log.ranges[ok], log.ranges[ok], rtol=0, atol=1e-6)
    assert np.allclose(bag_log.bearings_rad, log.bearings_rad, atol=1e-6)
    assert np.allclose(bag_log.poses[:, :2], log.poses[:, :2], atol=1e-9)
    d = (bag_log.poses[:, 2] - log.poses[:, 2] + np.pi) % (2 * np.pi) - np.pi
    assert np.max(np.abs(d)) < 1e-9
    assert np.allclose(bag_log.odometry, log.odometry, atol=1e-9)


@pytest.mark.parametrize("ros1", [True, False], ids=["ros1", "ros2"])
def test_bag_reads_as_the_carmen_log(tmp_path, intel_log, ros1):
    path = tmp_path / ("intel.bag" if ros1 else "intel_bag")
    write_bag(path, intel_log, ros1=ros1)
    assert is_bag(path)
    bag_log = read_log(path)
    assert bag_log.info["truth"] == "/base_pose_ground_truth"
    assert bag_log.info["odometry"] == "/odom"
    _same_log(bag_log, intel_log)
    # the same map from either source
    a = build_map_from_log(intel_log, 0.1)
    b = build_map_from_log(bag_log, 0.1)
    assert (a.raster.rows, a.raster.cols) == (b.raster.rows, b.raster.cols)
    assert abs(a.raster.origin_x_m - b.raster.origin_x_m) < 1e-9
    # poses agree to ~1e-12 m: an endpoint on a cell edge may rarely fall the other way
    assert np.mean(a.cells != b.cells) < 1e-4


def test_odometry_and_truth_from_tf(tmp_path, intel_log):
    path = tmp_path / "tf_bag"
    write_bag(path, intel_log, ros1=False, use_tf=True)
    bag_log = read_log(path)
    assert bag_log.info["odometry"] == "/tf odom->base_link"
    assert bag_log.info["truth"] == "/tf map->base_link"
    _same_log(bag_log, intel_log)


def test_ambiguous_scan_topics_are_listed(tmp_path, intel_log):
    path = tmp_path / "two.bag"
    write_bag(path, intel_log.slice(0, 5), ros1=True, extra_scan_topic=True)
    with pytest.raises(InputError, match=r"/scan, /scan_rear.*--scan-topic"):
        read_log(path)
    log = read_log(path, topics=BagTopics(scan_topic="/scan_rear"))
    assert len(log) == 5
    with pytest.raises(InputError, match="no LaserScan topic '/nope'"):
        read_log(path, topics=BagTopics(scan_topic="/nope"))


def test_not_a_bag(tmp_path):
    path = tmp_path / "broken.bag"
    path.write_bytes(b"#ROSBAG V2.0\n garbage")
    with pytest.raises(InputError, match="cannot read the bag"):
        read_log(path)


def test_maps_from_log_reads_a_bag(tmp_path, intel_log):
    from lmplace.cli import main
    from lmplace.maps.ros import read_ros_map

    bag = tmp_path / "intel_bag"
    write_bag(bag, intel_log, ros1=False)
    carmen = tmp_path / "intel.log"
    with carmen.open("w") as fh:  # the same scans as a CARMEN file (its own reader's format)
        for k in range(len(intel_log)):
            r = np.where(np.isfinite(intel_log.ranges[k]), intel_log.ranges[k], 81.83)
            x, y, th = (repr(float(v)) for v in intel_log.poses[k])
            ox, oy, oth = (repr(float(v)) for v in intel_log.odom_poses[k])
            fh.write(f"FLASER {len(r)} {' '.join(f'{v:.9g}' for v in r)} {x} {y} {th} "
                     f"{ox} {oy} {oth} {k} host {k}\n")
    assert main(["maps", "from-log", str(bag), "--resolution", "0.1", "-o",
                 str(tmp_path / "from_bag")]) == 0
    assert main(["maps", "from-log", str(carmen), "--resolution", "0.1", "-o",
                 str(tmp_path / "from_carmen")]) == 0
    a = read_ros_map(tmp_path / "from_bag" / "map.yaml")
    b = read_ros_map(tmp_path / "from_carmen" / "map.yaml")
    assert a.cells.shape == b.cells.shape
    assert np.mean(a.cells != b.cells) < 1e-4


def test_a_bag_without_truth_warns_and_uses_odometry(tmp_path, intel_log):
    from lmplace.errors import LmplaceWarning

    path = tmp_path / "no_truth"
    ts = get_typestore(Stores.ROS2_HUMBLE)
    from rosbags.rosbag2 import Writer

    with Writer(path, version=9) as writer:
        scan_conn = writer.add_connection("/scan", "sensor_msgs/msg/LaserScan", typestore=ts)
        odom_conn = writer.add_connection("/odom", "nav_msgs/msg/Odometry", typestore=ts)
        for k in range(5):
            t = 10.0 + k
            scan = ts.types["sensor_msgs/msg/LaserScan"](
                header=_header(ts, t, "base_link", False), angle_min=-1.0, angle_max=1.0,
                angle_increment=1.0, time_increment=0.0, scan_time=0.1, range_min=0.1,
                range_max=30.0, ranges=np.array([1.0, 2.0, 40.0], np.float32),
                intensities=np.zeros(0, np.float32))
            writer.write(scan_conn, int(t * 1e9), ts.serialize_cdr(scan,
                                                                   "sensor_msgs/msg/LaserScan"))
            writer.write(odom_conn, int(t * 1e9), ts.serialize_cdr(
                _odometry_msg(ts, t, (0.5 * k, 0.0, 0.0), "odom", "base_link", False),
                "nav_msgs/msg/Odometry"))
    with pytest.warns(LmplaceWarning, match="no ground-truth poses"):
        log = read_log(path)
    assert log.info["truth"] == "odometry"
    assert np.allclose(log.poses[:, 0], 0.5 * np.arange(5))
    assert np.allclose(log.odometry[1:, 0], 0.5)
    assert np.isinf(log.ranges[:, 2]).all()  # at/above range_max: no return


def test_localize_on_a_bag_equals_the_carmen_log(tmp_path, shared_data, intel_log):
    """The same tracking run from a ROS 2 bag and from the CARMEN file (same seed)."""
    import csv

    from lmplace.cli import main

    bag = tmp_path / "intel_bag"
    odom_chain = write_bag(bag, intel_log, ros1=False)
    carmen = tmp_path / "intel.log"
    with carmen.open("w") as fh:  # the same scans, truth and odometry chain as the bag
        for k in range(len(intel_log)):
            r = np.where(np.isfinite(intel_log.ranges[k]), intel_log.ranges[k], 81.83)
            pose = " ".join(repr(float(v)) for v in intel_log.poses[k])
            odom = " ".join(repr(float(v)) for v in odom_chain[k])
            fh.write(f"FLASER {len(r)} {' '.join(f'{v:.9g}' for v in r)} {pose} {odom} "
                     f"{k} host {k}\n")
    map_yaml = shared_data / "maps" / "intel" / "intel_res0.05.yaml"
    rmse = {}
    for name, log in (("bag", bag), ("carmen", carmen)):
        out = tmp_path / name
        assert main(["localize", str(map_yaml), "--log", str(log), "--map-transform",
                     "10.86,23.16,-2.9", "--mode", "tracking", "--particles", "500",
                     "--seed", "3", "-o", str(out), "-q"]) == 0
        with (out / "localization.csv").open() as fh:
            rows = list(csv.DictReader(fh))
        rmse[name] = float(np.sqrt(np.mean([float(r["error_m"]) ** 2 for r in rows])))
    assert rmse["bag"] < 0.3
    assert abs(rmse["bag"] - rmse["carmen"]) < 0.005
