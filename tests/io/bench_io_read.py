"""Read speed of each reader on a generated 60 s, 100 Hz log (commands + wheel states).

The same messages in every container: our writers' CSV and MCAP files, and rosbags' writers'
rosbag2 folders (MCAP storage, read by our MCAP reader; sqlite3 storage, plain and
zstd-compressed per message, read through rosbags) and ROS 1 bags (plain and lz4 chunks).
Each line gives messages/s and the ratio to the ROS 2 MCAP file's.

Run:  python tests/io/bench_io_read.py      (not collected by pytest; prints messages/s)
"""

from __future__ import annotations

import math
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from wmr_limit.io import writers
from wmr_limit.io.base import CommandSample, WheelSample
from wmr_limit.io.detect import open_log
from wmr_limit.robot import paper_robot


def main(repeat: int = 5) -> None:
    robot = paper_robot()
    ticks = 6000  # 60 s at 100 Hz
    commands = [
        CommandSample(k / 100, math.sin(k / 300), 0.1 * math.cos(k / 70), 0.3) for k in range(ticks)
    ]
    states = [
        WheelSample(k / 100, tuple(0.1 * i + k / 1e4 for i in range(4)), (5.0,) * 4)
        for k in range(ticks)
    ]
    with tempfile.TemporaryDirectory() as folder:
        out = Path(folder)
        files = {
            "csv": out / "log.csv",
            "mcap-json": out / "log_json.mcap",
            "mcap-ros2 Twist": out / "log_ros2.mcap",
            "mcap-ros2 TwistStamped": out / "log_ros2_stamped.mcap",
        }
        writers.write_log_csv(files["csv"], robot, commands, states)
        writers.write_log_mcap_json(files["mcap-json"], robot, commands, states)
        writers.write_log_mcap_ros2(files["mcap-ros2 Twist"], robot, commands, states)
        writers.write_log_mcap_ros2(
            files["mcap-ros2 TwistStamped"], robot, commands, states, stamped=True
        )
        files.update(_bags(out, commands, states))
        print(f"python {sys.version.split()[0]}, {2 * ticks} messages per log, best of {repeat}")
        baseline = None
        for label, path in files.items():
            best = math.inf
            for _ in range(repeat):
                with open_log(path, robot) as reader:
                    start = time.perf_counter()
                    count = sum(1 for _ in reader.samples())
                    best = min(best, time.perf_counter() - start)
            rate = count / best
            baseline = rate if label == "mcap-ros2 Twist" else baseline
            ratio = f"  {rate / baseline:.2f}x mcap-ros2" if baseline else ""
            print(f"{label:28s} {rate:10.0f} messages/s  ({best * 1e3:.0f} ms){ratio}")


def _bags(out: Path, commands: list[CommandSample], states: list[WheelSample]) -> dict[str, Path]:
    """The log through rosbags' writers, Twist and JointState (joint names of the paper robot)."""
    from rosbags.rosbag1 import Writer as Ros1Writer
    from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin
    from rosbags.rosbag2 import Writer as Ros2Writer
    from rosbags.typesys import Stores, get_typestore

    joints = [f"{w}_{role}_joint" for role in ("steer", "drive") for w in ("fl", "fr", "rl", "rr")]
    kinds = {"/cmd_vel": "geometry_msgs/msg/Twist", "/joint_states": "sensor_msgs/msg/JointState"}

    def messages(store: Any) -> list[tuple[str, int, object]]:
        t = store.types
        ros1 = "seq" in [n for n, _ in store.fielddefs["std_msgs/msg/Header"][1]]
        rows: list[tuple[str, int, object]] = []
        for c, s in zip(commands, states, strict=True):
            v = t["geometry_msgs/msg/Vector3"]
            rows.append(
                (
                    "/cmd_vel",
                    round(c.t * 1e9),
                    t["geometry_msgs/msg/Twist"](
                        linear=v(c.vx, c.vy, 0.0), angular=v(0.0, 0.0, c.omega)
                    ),
                )
            )
            header = {"stamp": t["builtin_interfaces/msg/Time"](sec=0, nanosec=0), "frame_id": ""}
            if ros1:
                header["seq"] = 0
            rows.append(
                (
                    "/joint_states",
                    round(s.t * 1e9) + 1,
                    t["sensor_msgs/msg/JointState"](
                        header=t["std_msgs/msg/Header"](**header),
                        name=joints,
                        position=np.array([*s.steer, 0, 0, 0, 0], dtype=np.float64),
                        velocity=np.array([0, 0, 0, 0, *s.drive], dtype=np.float64),
                        effort=np.array([], dtype=np.float64),
                    ),
                )
            )
        return rows

    ros2, ros1 = get_typestore(Stores.ROS2_HUMBLE), get_typestore(Stores.ROS1_NOETIC)
    paths: dict[str, Path] = {}
    for label, plugin, mode in (
        ("rosbag2 mcap folder", StoragePlugin.MCAP, None),
        ("rosbag2 sqlite3", StoragePlugin.SQLITE3, None),
        ("rosbag2 sqlite3 zstd/message", StoragePlugin.SQLITE3, CompressionMode.MESSAGE),
    ):
        folder = out / label.replace(" ", "_").replace("/", "_").replace("(", "").replace(")", "")
        bag2 = Ros2Writer(folder, version=9, storage_plugin=plugin)
        if mode is not None:
            bag2.set_compression(mode, CompressionFormat.ZSTD)
        with bag2:
            conns = {k: bag2.add_connection(k, v, typestore=ros2) for k, v in kinds.items()}
            for topic, stamp, message in messages(ros2):
                bag2.write(conns[topic], stamp, ros2.serialize_cdr(message, kinds[topic]))
        paths[label] = folder
    for label, compression in (("ros1 bag", None), ("ros1 bag lz4", "LZ4")):
        path = out / f"{label.replace(' ', '_')}.bag"
        bag1 = Ros1Writer(path)
        if compression:
            bag1.set_compression(Ros1Writer.CompressionFormat[compression])
        with bag1:
            conns = {k: bag1.add_connection(k, v, typestore=ros1) for k, v in kinds.items()}
            for topic, stamp, message in messages(ros1):
                bag1.write(conns[topic], stamp, ros1.serialize_ros1(message, kinds[topic]))
        paths[label] = path
    return paths


if __name__ == "__main__":
    main()
