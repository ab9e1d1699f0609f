"""Read speed of each reader on a generated 60 s, 100 Hz log (commands + wheel states).

Run:  python tests/io/bench_io_read.py      (not collected by pytest; prints messages/s and
the ratio to the ROS 2 MCAP file's)

Besides wmr-limit's own formats: WPILib data logs (struct and double[] entries, and one with
100 other entries per cycle, as AdvantageKit logs have, which the reader must step over),
a PlotJuggler-style CSV export, a ';' CSV with decimal commas and a CSV with ``timestamp`` in
ns; the same messages through rosbags' writers as rosbag2 folders (MCAP storage, read by our
MCAP reader; sqlite3 storage, plain and zstd-compressed per message, read through rosbags) and
ROS 1 bags (plain and lz4 chunks).  With robotpy's wpiutil installed (the ``frc`` extra), a
reader on its C++ DataLogReader (every record as a Python object, our two entries unpacked) is
printed as a reference.
"""

from __future__ import annotations

import importlib.util
import math
import struct
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from wmr_limit.io import writers
from wmr_limit.io.base import CommandSample, WheelSample
from wmr_limit.io.detect import open_log
from wmr_limit.io.wpilog import DEFAULT_CMD_ENTRY, DEFAULT_STATE_ENTRY
from wmr_limit.io.wpilog_writer import WpilogWriter
from wmr_limit.robot import Robot, paper_robot


def busy_wpilog(path: Path, robot: Robot, commands: list[CommandSample], others: int) -> None:
    """A log with the two entries and ``others`` double entries written every cycle."""
    chassis, module = struct.Struct("<3d"), struct.Struct("<2d")
    with path.open("wb") as stream:
        log = WpilogWriter(stream)
        cmd = log.start_struct(DEFAULT_CMD_ENTRY, "ChassisSpeeds", 1, array=False)
        states = log.start_struct(DEFAULT_STATE_ENTRY, "SwerveModuleState", 1, array=True)
        extra = [log.start(f"/RealOutputs/Other/{k}", "double", 1) for k in range(others)]
        for c in commands:
            stamp = round(c.t * 1e6)
            for entry in extra:
                log.append(entry, stamp, struct.pack("<d", c.vx))
            log.append(cmd, stamp, chassis.pack(c.vx, c.vy, c.omega))
            log.append(states, stamp, module.pack(0.5, 0.1) * len(robot.wheels))
        log.flush()


def plotjuggler_csv(path: Path, commands: list[CommandSample], states: list[WheelSample]) -> None:
    robot = paper_robot()
    joints = [w.steer_joint for w in robot.wheels] + [w.drive_joint for w in robot.wheels]
    header = ["__time", "/cmd_vel/angular/z", "/cmd_vel/linear/x", "/cmd_vel/linear/y"]
    header += [f"/joint_states/{j}/position" for j in joints[:4]]
    header += [f"/joint_states/{j}/velocity" for j in joints[4:]]
    with path.open("w", encoding="utf-8") as out:
        out.write(",".join(header) + "\n")
        for c, s in zip(commands, states, strict=True):
            t = f"{1.7e9 + c.t:.6f}"
            command = [t, f"{c.omega:.12g}", f"{c.vx:.12g}", f"{c.vy:.12g}"] + [""] * 8
            wheels = [t, "", "", "", *(f"{v:.12g}" for v in (*s.steer, *s.drive))]
            out.write(",".join(command) + "\n" + ",".join(wheels) + "\n")


def semicolon_csv(path: Path, source: Path) -> None:
    text = source.read_text(encoding="utf-8")
    path.write_text(text.replace(",", ";").replace(".", ","), encoding="utf-8")


def nanosecond_csv(path: Path, commands: list[CommandSample]) -> None:
    with path.open("w", encoding="utf-8") as out:
        out.write("timestamp,vx,vy,omega\n")
        for c in commands:
            out.write(f"{1_700_000_000_000_000_000 + round(c.t * 1e9)},{c.vx!r},{c.vy!r},0.3\n")


def best_of(repeat: int, run: Callable[[], int]) -> tuple[int, float]:
    best = math.inf
    count = 0
    for _ in range(repeat):
        start = time.perf_counter()
        count = run()
        best = min(best, time.perf_counter() - start)
    return count, best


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
            "wpilog struct": out / "log.wpilog",
            "wpilog double[]": out / "log_arrays.wpilog",
            "wpilog +100 entries": out / "log_busy.wpilog",
            "csv PlotJuggler": out / "log_plotjuggler.csv",
            "csv ; decimal comma": out / "log_semicolon.csv",
            "csv timestamp ns": out / "log_ns.csv",
        }
        writers.write_log_csv(files["csv"], robot, commands, states)
        writers.write_log_mcap_json(files["mcap-json"], robot, commands, states)
        writers.write_log_mcap_ros2(files["mcap-ros2 Twist"], robot, commands, states)
        writers.write_log_mcap_ros2(
            files["mcap-ros2 TwistStamped"], robot, commands, states, stamped=True
        )
        writers.write_log_wpilog(files["wpilog struct"], robot, commands, states)
        writers.write_log_wpilog(
            files["wpilog double[]"], robot, commands, states, layout="double[]"
        )
        busy_wpilog(files["wpilog +100 entries"], robot, commands, 100)
        plotjuggler_csv(files["csv PlotJuggler"], commands, states)
        semicolon_csv(files["csv ; decimal comma"], files["csv"])
        nanosecond_csv(files["csv timestamp ns"], commands)
        files.update(_bags(out, commands, states))
        print(f"python {sys.version.split()[0]}, {2 * ticks} messages per log, best of {repeat}")
        baseline = None
        for label, path in files.items():
            with open_log(path, robot) as reader:
                count, best = best_of(repeat, lambda r=reader: sum(1 for _ in r.samples()))  # type: ignore[misc]
            parts = path.iterdir() if path.is_dir() else [path]
            size = sum(p.stat().st_size for p in parts) / 1e6
            rate = count / best
            baseline = rate if label == "mcap-ros2 Twist" else baseline
            ratio = f", {rate / baseline:.2f}x mcap-ros2" if baseline else ""
            print(
                f"{label:28s} {rate:10.0f} messages/s  ({best * 1e3:.0f} ms, {size:.1f} MB{ratio})"
            )
        if importlib.util.find_spec("wpiutil") is not None:
            for label in ("wpilog struct", "wpilog +100 entries"):
                count, best = best_of(repeat, lambda p=files[label]: wpiutil_samples(p))  # type: ignore[misc]
                print(
                    f"{'wpiutil ' + label.split(' ', 1)[1]:24s} {count / best:10.0f} messages/s"
                    f"  ({best * 1e3:.0f} ms; robotpy's C++ DataLogReader, reference)"
                )


def wpiutil_samples(path: Path) -> int:
    """The reference: wpiutil's DataLogReader over every record, our two entries unpacked
    (commands as 3 doubles, module arrays as doubles); returns the messages decoded."""
    import wpiutil.log

    roles: dict[int, int] = {}
    chassis = struct.Struct("<3d").unpack
    count = 0
    for record in wpiutil.log.DataLogReader(str(path)):
        if record.isStart():
            data = record.getStartData()
            if data.name in (DEFAULT_CMD_ENTRY, DEFAULT_STATE_ENTRY):
                roles[data.entry] = data.name == DEFAULT_CMD_ENTRY
            continue
        role = roles.get(record.getEntry())
        if role is None:
            continue
        raw = bytes(record.getRaw())
        _ = record.getTimestamp() / 1e6
        if role:
            chassis(raw)
        else:
            values = struct.unpack(f"<{len(raw) // 8}d", raw)
            _ = values[0::2], values[1::2]
        count += 1
    return count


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
