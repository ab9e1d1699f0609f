"""One recording written by rosbags' writers in every container wmr-limit reads.

``write_bag(path, container, ...)`` writes the same messages as a rosbag2 folder in MCAP or
sqlite3 storage (optionally compressed by rosbag2) or as a ROS 1 bag (optionally with bz2 or
lz4 chunks).  The messages are built in each container's own type system (ROS 2 Humble for
CDR, ROS 1 Noetic for ROS 1, whose Header has a ``seq``) from :func:`iohelpers.make_log`,
with joints shuffled and an extra one, so that reading them back must match by name.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any, Literal

import numpy as np
from iohelpers import JOINTS, make_log, merged
from rosbags.rosbag1 import Writer as Ros1Writer
from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin
from rosbags.rosbag2 import Writer as Ros2Writer
from rosbags.typesys import Stores, get_typestore

from wmr_limit.io.base import CommandSample, Sample, WheelSample

Container = Literal["mcap", "sqlite3", "ros1"]
CONTAINERS: tuple[Container, ...] = ("mcap", "sqlite3", "ros1")
ROS2 = get_typestore(Stores.ROS2_HUMBLE)
ROS1 = get_typestore(Stores.ROS1_NOETIC)
TWIST = "geometry_msgs/msg/Twist"
TWIST_STAMPED = "geometry_msgs/msg/TwistStamped"
JOINT_STATE = "sensor_msgs/msg/JointState"


def recording(ticks: int = 150, *, with_nan: bool = True) -> list[Sample]:
    commands, states = make_log(ticks, start=1.0, with_nan=with_nan)
    return merged(commands, states)


def messages(
    samples: Sequence[Sample],
    store: Any,
    *,
    stamped: bool = False,
    joints: Sequence[str] = JOINTS,
) -> list[tuple[str, int, object]]:
    """(topic, log time ns, message) for the samples, in ``store``'s types."""
    types = store.types
    vector3, twist = types["geometry_msgs/msg/Vector3"], types[TWIST]
    header_type, time_type = types["std_msgs/msg/Header"], types["builtin_interfaces/msg/Time"]
    ros1 = "seq" in [name for name, _ in store.fielddefs["std_msgs/msg/Header"][1]]
    out: list[tuple[str, int, object]] = []
    for index, sample in enumerate(samples):
        stamp = round(sample.t * 1e9)
        fields: dict[str, object] = {"stamp": time_type(sec=7, nanosec=5), "frame_id": "base"}
        if ros1:
            fields["seq"] = index
        header = header_type(**fields)
        if isinstance(sample, CommandSample):
            body = twist(
                linear=vector3(x=sample.vx, y=sample.vy, z=0.25),
                angular=vector3(x=0.5, y=-0.5, z=sample.omega),
            )
            message = types[TWIST_STAMPED](header=header, twist=body) if stamped else body
            out.append(("/cmd_vel", stamp, message))
        else:
            assert isinstance(sample, WheelSample)
            # reversed joint order and an extra joint: the reader must match by name
            position = [0.0, *[8.0] * 4, *sample.steer[::-1]]
            velocity = [1.0, *sample.drive[::-1], *[9.0] * 4]
            message = types[JOINT_STATE](
                header=header,
                name=["arm", *list(joints)[::-1]],
                position=np.array(position, dtype=np.float64),
                velocity=np.array(velocity, dtype=np.float64),
                effort=np.array([], dtype=np.float64),
            )
            out.append(("/joint_states", stamp, message))
    return out


def write_bag(
    path: Path,
    container: Container,
    samples: Sequence[Sample],
    *,
    stamped: bool = False,
    joints: Sequence[str] = JOINTS,
    compression: str = "",
) -> Path:
    """Write ``samples`` as a bag; returns what to open (the folder, or the .bag file).

    ``compression``: for rosbag2 ``file`` or ``message`` (zstd); for ROS 1 ``bz2`` or ``lz4``.
    """
    cmd_type = TWIST_STAMPED if stamped else TWIST
    types = {"/cmd_vel": cmd_type, "/joint_states": JOINT_STATE}
    if container == "ros1":
        bag1 = Ros1Writer(path)
        if compression:
            bag1.set_compression(Ros1Writer.CompressionFormat[compression.upper()])
        with bag1:
            connections = {t: bag1.add_connection(t, n, typestore=ROS1) for t, n in types.items()}
            for topic, stamp, message in messages(samples, ROS1, stamped=stamped, joints=joints):
                bag1.write(connections[topic], stamp, ROS1.serialize_ros1(message, types[topic]))
        return path
    plugin = StoragePlugin.MCAP if container == "mcap" else StoragePlugin.SQLITE3
    bag2 = Ros2Writer(path, version=9, storage_plugin=plugin)
    if compression:
        bag2.set_compression(CompressionMode[compression.upper()], CompressionFormat.ZSTD)
    with bag2:
        connections = {t: bag2.add_connection(t, n, typestore=ROS2) for t, n in types.items()}
        for topic, stamp, message in messages(samples, ROS2, stamped=stamped, joints=joints):
            bag2.write(connections[topic], stamp, ROS2.serialize_cdr(message, types[topic]))
    return path
