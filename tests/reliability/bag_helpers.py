"""A tiny bag writer for the reliability tests: scans, odometry and truth of a robot going
straight, with hooks to break one field."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np


def write_bag(path, *, n_scans: int = 6, n_beams: int = 8, storage: str = "sqlite3",
              pose=None, scan=None) -> None:
    """Write ``n_scans`` LaserScans on /scan, /odom and /base_pose_ground_truth.

    ``pose(k)`` gives the odometry pose of scan ``k`` (default: 0.1 m steps); ``scan(k)`` a
    dict overriding fields of LaserScan ``k`` (``ranges``, ``angle_increment``, ...).
    ``storage``: ``"sqlite3"`` or ``"mcap"`` (ROS 2 folders), ``"ros1"`` (a ``.bag`` file).
    """
    from rosbags.typesys import Stores, get_typestore

    ros1 = storage == "ros1"
    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    g = ts.types
    if ros1:
        from rosbags.rosbag1 import Writer

        writer, serialize = Writer(path), ts.serialize_ros1
    else:
        from rosbags.rosbag2 import StoragePlugin, Writer

        plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
        writer, serialize = Writer(path, version=9, storage_plugin=plugin), ts.serialize_cdr
    pose = pose or (lambda k: (0.1 * k, 0.0, 0.0))

    def header(t, frame):
        stamp = g["builtin_interfaces/msg/Time"](sec=int(t), nanosec=int((t % 1) * 1e9))
        H = g["std_msgs/msg/Header"]
        return H(seq=0, stamp=stamp, frame_id=frame) if ros1 else H(stamp=stamp,
                                                                      frame_id=frame)

    def odometry(t, p, frame):
        q = g["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(p[2] / 2),
                                              w=math.cos(p[2] / 2))
        P = g["geometry_msgs/msg/Pose"](position=g["geometry_msgs/msg/Point"](
            x=float(p[0]), y=float(p[1]), z=0.0), orientation=q)
        zero = g["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)
        return g["nav_msgs/msg/Odometry"](
            header=header(t, frame), child_frame_id="base_link",
            pose=g["geometry_msgs/msg/PoseWithCovariance"](pose=P, covariance=np.zeros(36)),
            twist=g["geometry_msgs/msg/TwistWithCovariance"](
                twist=g["geometry_msgs/msg/Twist"](linear=zero, angular=zero),
                covariance=np.zeros(36)))

    with writer:
        scan_conn = writer.add_connection("/scan", "sensor_msgs/msg/LaserScan", typestore=ts)
        odom_conn = writer.add_connection("/odom", "nav_msgs/msg/Odometry", typestore=ts)
        truth_conn = writer.add_connection("/base_pose_ground_truth", "nav_msgs/msg/Odometry",
                                           typestore=ts)
        for k in range(n_scans):
            t = 100.0 + 0.25 * k
            ns = int(round(t * 1e9))
            fields = dict(header=header(t, "base_link"), angle_min=-1.0, angle_max=1.0,
                          angle_increment=2.0 / max(n_beams - 1, 1), time_increment=0.0,
                          scan_time=0.2, range_min=0.05, range_max=10.0,
                          ranges=np.full(n_beams, 2.0, np.float32),
                          intensities=np.zeros(0, np.float32))
            fields.update((scan or (lambda _k: {}))(k))
            writer.write(scan_conn, ns, serialize(g["sensor_msgs/msg/LaserScan"](**fields),
                                                  "sensor_msgs/msg/LaserScan"))
            writer.write(odom_conn, ns, serialize(odometry(t, pose(k), "odom"),
                                                  "nav_msgs/msg/Odometry"))
            writer.write(truth_conn, ns, serialize(odometry(t, (0.1 * k, 1.0, 0.0), "map"),
                                                   "nav_msgs/msg/Odometry"))


def storage_file(bag) -> Path:
    """The file holding a bag's messages (the bag itself, or the folder's .db3/.mcap)."""
    bag = Path(bag)
    if bag.is_file():
        return bag
    return next(p for p in sorted(bag.iterdir()) if p.suffix in (".db3", ".mcap"))
