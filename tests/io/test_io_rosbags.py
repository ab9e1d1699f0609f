"""rosbag2 sqlite3 bags, compressed rosbag2 bags, .db3 files and ROS 1 bags (io/rosbag.py).

Every bag here is written by rosbags' own writers (rosbag2 in MCAP and sqlite3 storage,
rosbag1); the MCAP rosbag2 folder is read by our MCAP reader, the others through rosbags.
The oracle is the recording itself and, for the replay, the MCAP run of the same messages.
"""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from iohelpers import JOINTS, ROBOT, assert_samples_equal, read_samples
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbag_helpers import CONTAINERS, ROS1, ROS2, Container, recording, write_bag
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Ros2Writer
from typer.testing import CliRunner

from wmr_limit.batch import LogRequest, replay_request, replay_to_folder
from wmr_limit.errors import LogReadError
from wmr_limit.io.base import CommandSample, WheelSample
from wmr_limit.io.detect import detect_format, open_log
from wmr_limit.replay import ReplayOptions, StateSource
from wmr_limit_cli.app import app

FORMATS = {"mcap": "rosbag2", "sqlite3": "rosbag2-sqlite3", "ros1": "ros1"}


def bag_path(tmp_path: Path, container: Container, name: str = "bag") -> Path:
    return tmp_path / (f"{name}.bag" if container == "ros1" else name)


# -- the same messages read the same from every container -------------------------------------


@pytest.mark.parametrize("stamped", [False, True])
@pytest.mark.parametrize("container", CONTAINERS)
def test_every_container_reads_the_recording(
    tmp_path: Path, container: Container, stamped: bool
) -> None:
    expected = recording()
    path = write_bag(bag_path(tmp_path, container), container, expected, stamped=stamped)
    with open_log(path, ROBOT) as reader:
        assert reader.format == FORMATS[container]
        assert reader.command_type == (
            "geometry_msgs/msg/TwistStamped" if stamped else "geometry_msgs/msg/Twist"
        )
        assert reader.has_wheel_states
        assert_samples_equal(reader.samples(), expected)
        assert_samples_equal(reader.samples(), expected)  # a second pass, same handle
        info = reader.info()
    assert reader.warnings == []
    assert info.format == FORMATS[container]
    commands = sum(isinstance(s, CommandSample) for s in expected)
    assert {t.name: t.count for t in info.topics} == {
        "/cmd_vel": commands,
        "/joint_states": len(expected) - commands,
    }
    assert info.joint_names == ("arm", *JOINTS[::-1])
    assert info.start_time == pytest.approx(expected[0].t, abs=1e-9)
    assert info.end_time == pytest.approx(expected[-1].t, abs=1e-9)
    rates = {t.name: t.rate_hz for t in info.topics}
    assert rates["/cmd_vel"] == pytest.approx(100.0, rel=1e-6)


def _trace(folder: Path) -> pd.DataFrame:
    return pd.read_csv(folder / "trace.csv").drop(columns=["limiter_us"])


@pytest.mark.parametrize("state", [StateSource.SIM, StateSource.LOG])
def test_the_same_messages_give_the_same_run_in_every_container(
    tmp_path: Path, state: StateSource
) -> None:
    samples = recording(300, with_nan=False)
    traces = {}
    for container in CONTAINERS:
        path = write_bag(bag_path(tmp_path, container, container), container, samples)
        out = tmp_path / f"{container}.wmr"
        request = LogRequest(path, ROBOT, ReplayOptions(state_source=state))
        replay_to_folder(request, out)
        traces[container] = _trace(out)
        info = json.loads((out / "run.json").read_text(encoding="utf-8"))
        assert info["input"]["format"] == FORMATS[container]
    assert len(traces["mcap"]) == 60  # 3 s at the paper robot's 20 Hz
    for container in ("sqlite3", "ros1"):
        pd.testing.assert_frame_equal(traces[container], traces["mcap"], check_exact=True)


@pytest.mark.parametrize(
    ("container", "compression"),
    [
        ("sqlite3", "file"),
        ("sqlite3", "message"),
        ("mcap", "file"),
        ("mcap", "message"),
        ("ros1", "bz2"),
        ("ros1", "lz4"),
    ],
)
def test_compressed_bags_read_the_same(
    tmp_path: Path, container: Container, compression: str
) -> None:
    expected = recording(60)
    path = write_bag(bag_path(tmp_path, container), container, expected, compression=compression)
    with open_log(path, ROBOT) as reader:
        assert reader.format == FORMATS[container]
        assert_samples_equal(reader.samples(), expected)
    assert reader.warnings == []


def test_a_db3_file_alone_and_its_folder_read_the_same(tmp_path: Path) -> None:
    expected = recording(40)
    folder = write_bag(tmp_path / "bag", "sqlite3", expected)
    assert detect_format(folder)[0] == "rosbag2-sqlite3"
    assert detect_format(folder / "bag.db3") == ("rosbag2-sqlite3", [])
    assert_samples_equal(read_samples(folder / "bag.db3"), expected)
    assert_samples_equal(read_samples(folder), expected)


def _split(folder: Path, parts: list[Path]) -> None:
    """Make ``folder`` (a one-file sqlite3 bag) a split bag of itself and the bags ``parts``
    (their .db3 files moved in and listed, counts added), as 'ros2 bag record' splits."""
    meta = folder / "metadata.yaml"
    text = meta.read_text(encoding="utf-8")
    names = [f"{folder.name}.db3"]
    for index, part in enumerate(parts, start=1):
        name = f"{folder.name}_{index}.db3"
        (part / f"{part.name}.db3").rename(folder / name)
        names.append(name)
    listing = "".join(f"  - {name}\n" for name in names)
    text = text.replace(
        f"  relative_file_paths:\n  - {folder.name}.db3\n", f"  relative_file_paths:\n{listing}"
    )
    meta.write_text(text, encoding="utf-8")


def test_a_split_sqlite3_bag_reads_as_one_log(tmp_path: Path) -> None:
    expected = recording(90)
    thirds = [expected[:60], expected[60:120], expected[120:]]
    folder = write_bag(tmp_path / "bag", "sqlite3", thirds[0])
    parts = [write_bag(tmp_path / f"part{i}", "sqlite3", s) for i, s in enumerate(thirds[1:])]
    _split(folder, parts)
    assert_samples_equal(read_samples(folder), expected)
    with open_log(folder / "bag_1.db3", ROBOT) as reader:  # one file of it: a note says so
        assert_samples_equal(reader.samples(), thirds[1])
        assert any("one of 3 files of the rosbag2 bag" in n for n in reader.info().notes)


def test_a_db3_without_message_definitions_uses_the_humble_types(tmp_path: Path) -> None:
    """Humble and older write schema 3 databases: no message_definitions table."""
    expected = recording(30)
    folder = write_bag(tmp_path / "bag", "sqlite3", expected)
    with sqlite3.connect(folder / "bag.db3") as db:
        db.execute("UPDATE schema SET schema_version = 3")
        db.execute("DROP TABLE message_definitions")
    db.close()
    assert_samples_equal(read_samples(folder), expected)
    assert_samples_equal(read_samples(folder / "bag.db3"), expected)


@pytest.mark.parametrize("container", ["sqlite3", "ros1"])
def test_joints_with_a_namespace_need_the_prefix(tmp_path: Path, container: Container) -> None:
    expected = recording(120)
    prefixed = [f"robot1/{j}" for j in JOINTS]
    path = write_bag(bag_path(tmp_path, container), container, expected, joints=prefixed)
    with pytest.raises(
        LogReadError,
        match=r"the log has them with the prefix 'robot1/'; pass `joint_prefix` 'robot1/' \(or"
        r' set joint_prefix = "robot1/" in the robot file\)',
    ):
        read_samples(path)
    robot = type(ROBOT)(
        name=ROBOT.name, period=ROBOT.period, wheels=ROBOT.wheels, joint_prefix="robot1/"
    )
    assert_samples_equal(read_samples(path, robot), expected)


@pytest.mark.parametrize("container", ["sqlite3", "ros1"])
def test_a_bad_message_is_skipped_and_counted_strict_stops(
    tmp_path: Path, container: Container
) -> None:
    """A JointState whose arrays differ in length from its names, as the MCAP path does."""
    path = bag_path(tmp_path, container)
    store = ROS1 if container == "ros1" else ROS2
    types = store.types
    header = {"stamp": types["builtin_interfaces/msg/Time"](sec=0, nanosec=0), "frame_id": ""}
    if container == "ros1":
        header["seq"] = 0
    good = types["sensor_msgs/msg/JointState"](
        header=types["std_msgs/msg/Header"](**header),
        name=list(JOINTS),
        position=np.zeros(8),
        velocity=np.ones(8),
        effort=np.array([], dtype=np.float64),
    )
    bad = types["sensor_msgs/msg/JointState"](
        header=types["std_msgs/msg/Header"](**header),
        name=list(JOINTS),
        position=np.zeros(3),
        velocity=np.ones(8),
        effort=np.array([], dtype=np.float64),
    )
    twist = types["geometry_msgs/msg/Twist"](
        linear=types["geometry_msgs/msg/Vector3"](x=1.0, y=0.0, z=0.0),
        angular=types["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
    )
    rows = [("/cmd_vel", k * 10_000_000, twist) for k in range(20)]
    rows += [("/joint_states", k * 10_000_000 + 1, bad if k == 7 else good) for k in range(20)]
    rows.sort(key=lambda row: row[1])
    kinds = {"/cmd_vel": "geometry_msgs/msg/Twist", "/joint_states": "sensor_msgs/msg/JointState"}
    if container == "ros1":
        from rosbags.rosbag1 import Writer as Ros1Writer

        with Ros1Writer(path) as bag1:
            conns = {t: bag1.add_connection(t, k, typestore=ROS1) for t, k in kinds.items()}
            for topic, stamp, message in rows:
                bag1.write(conns[topic], stamp, ROS1.serialize_ros1(message, kinds[topic]))
    else:
        with Ros2Writer(path, version=9, storage_plugin=StoragePlugin.SQLITE3) as bag2:
            conns = {t: bag2.add_connection(t, k, typestore=ROS2) for t, k in kinds.items()}
            for topic, stamp, message in rows:
                bag2.write(conns[topic], stamp, ROS2.serialize_cdr(message, kinds[topic]))
    with open_log(path, ROBOT) as reader:
        samples = list(reader.samples())
    assert sum(isinstance(s, WheelSample) for s in samples) == 19
    assert len(reader.warnings) == 1
    assert (
        "skipped 1 messages on /joint_states: JointState arrays differ in length (name 8,"
        " position 3, velocity 8) (first at t=0.070000001 s)"
    ) in reader.warnings[0]
    assert "record at byte" not in reader.warnings[0]
    with pytest.raises(LogReadError, match=r"message skipped: JointState arrays differ.*strict"):
        read_samples(path, strict=True)


@pytest.mark.parametrize("container", ["sqlite3", "ros1"])
def test_topics_are_checked_as_in_mcap(tmp_path: Path, container: Container) -> None:
    path = write_bag(bag_path(tmp_path, container), container, recording(20))
    wire = "ros1" if container == "ros1" else "cdr"
    with pytest.raises(
        LogReadError,
        match=rf"no command topic '/cmd' in the log; it has /cmd_vel \(geometry_msgs/msg/Twist,"
        rf" {wire}\), /joint_states .*; pass cmd_topic \(or --cmd-topic\) to choose one of"
        r" /cmd_vel",
    ):
        open_log(path, ROBOT, cmd_topic="/cmd")
    with pytest.raises(
        LogReadError,
        match=r"command topic '/joint_states' carries sensor_msgs/msg/JointState.*topics of that"
        r" type: /cmd_vel",
    ):
        open_log(path, ROBOT, cmd_topic="/joint_states")
    with pytest.raises(LogReadError, match=r"no wheel-state topic '/wheels'"):
        open_log(path, ROBOT, state_topic="/wheels")
    with open_log(path, ROBOT, validate_crc=True) as reader:
        assert any("validate_crc has no effect" in n for n in reader.info().notes)


# -- output: ROS 2 MCAP for a db3 or ROS 1 input, and run.json says so --------------------------


@pytest.mark.parametrize("container", ["sqlite3", "ros1"])
def test_commands_go_out_as_ros2_mcap(tmp_path: Path, container: Container) -> None:
    samples = recording(100, with_nan=False)
    path = write_bag(bag_path(tmp_path, container), container, samples, stamped=True)
    out = tmp_path / "run.wmr"
    replay_to_folder(LogRequest(path, ROBOT, ReplayOptions()), out)
    info = json.loads((out / "run.json").read_text(encoding="utf-8"))
    described = info["commands_mcap"]
    assert described["encoding"] == "ros2"
    assert described["message_type"] == "geometry_msgs/msg/TwistStamped"
    assert described["topic"] == "/cmd_vel_limited"
    container_name = "a ROS 1 bag" if container == "ros1" else "a rosbag2 sqlite3 bag"
    assert described["note"].startswith(f"the input is {container_name}; commands.mcap holds")
    with (out / "commands.mcap").open("rb") as handle:
        reader = make_reader(handle, decoder_factories=[DecoderFactory()])
        decoded = [
            (channel.topic, schema.name if schema else "", message)
            for schema, channel, _, message in reader.iter_decoded_messages(
                topics=["/cmd_vel_limited"]
            )
        ]
    trace = pd.read_csv(out / "trace.csv")
    assert len(decoded) == len(trace)
    assert {name for _, name, _ in decoded} == {"geometry_msgs/msg/TwistStamped"}
    # trace.csv keeps 9 significant digits
    np.testing.assert_allclose(
        [m.twist.linear.x for _, _, m in decoded], trace["vx_opt"].to_numpy(), rtol=1e-8
    )


def test_the_replay_summary_names_the_output(tmp_path: Path) -> None:
    path = write_bag(tmp_path / "drive.bag", "ros1", recording(80, with_nan=False))
    result = CliRunner().invoke(app, ["replay", str(path), "--out", str(tmp_path / "out")])
    assert result.exit_code == 0, result.output
    assert (
        "  note: the input is a ROS 1 bag; commands.mcap holds the limited commands as ROS 2"
        " geometry_msgs/msg/Twist on /cmd_vel_limited, in MCAP"
    ) in result.stdout


def test_info_describes_a_ros1_bag(tmp_path: Path) -> None:
    path = write_bag(tmp_path / "drive.bag", "ros1", recording(50))
    result = CliRunner().invoke(app, ["info", str(path)])
    assert result.exit_code == 0, result.output
    lines = result.stdout.splitlines()
    assert "  format     ros1" in lines
    assert any(
        line.startswith("    /cmd_vel") and "(ros1)  50 messages  100.0 Hz" in line
        for line in lines
    )
    assert "  commands   from /cmd_vel (geometry_msgs/msg/Twist)" in lines
    assert "    fl steer: fl_steer_joint [ok]" in lines


def test_reader_strict_replay_fails_on_a_write_ahead_log(tmp_path: Path) -> None:
    folder = write_bag(tmp_path / "bag", "sqlite3", recording(20))
    (folder / "bag.db3-wal").write_bytes(b"\x37\x7f\x06\x82" + bytes(60))
    with open_log(folder, ROBOT) as reader:
        list(reader.samples())
    assert len(reader.warnings) == 1
    assert "bag.db3-wal (64 bytes) holds messages not yet merged" in reader.warnings[0]
    assert "PRAGMA wal_checkpoint(TRUNCATE)" in reader.warnings[0]
    request = LogRequest(folder, ROBOT, ReplayOptions(), strict=True)
    with pytest.raises(LogReadError, match=r"-wal .*`strict` is set"):
        replay_request(request)


def test_a_non_standard_definition_goes_through_the_generic_decoder(tmp_path: Path) -> None:
    """A JointState with an extra field: the struct decoder must not be used for it."""
    from rosbags.rosbag1 import Writer as Ros1Writer
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    text = (
        "Header header\nstring[] name\nuint8 mode\nfloat64[] position\nfloat64[] velocity\n"
        "float64[] effort\n" + "=" * 80 + "\nMSG: std_msgs/Header\nuint32 seq\ntime stamp\n"
        "string frame_id\n"
    )
    store = get_typestore(Stores.EMPTY)
    store.register(get_types_from_msg(text, "sensor_msgs/msg/JointState"))
    types = store.types
    path = tmp_path / "custom.bag"
    expected = [s for s in recording(30) if isinstance(s, WheelSample)]
    with Ros1Writer(path) as bag:
        cmd = bag.add_connection("/cmd_vel", "geometry_msgs/msg/Twist", typestore=ROS1)
        states = bag.add_connection(
            "/joint_states", "sensor_msgs/msg/JointState", msgdef=text, md5sum="0" * 32
        )
        twist = ROS1.types["geometry_msgs/msg/Twist"](
            linear=ROS1.types["geometry_msgs/msg/Vector3"](x=1.0, y=0.0, z=0.0),
            angular=ROS1.types["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
        )
        bag.write(cmd, 0, ROS1.serialize_ros1(twist, "geometry_msgs/msg/Twist"))
        for k, sample in enumerate(expected):
            message = types["sensor_msgs/msg/JointState"](
                header=types["std_msgs/msg/Header"](
                    seq=k, stamp=types["builtin_interfaces/msg/Time"](sec=0, nanosec=0), frame_id=""
                ),
                name=list(JOINTS),
                mode=7,
                position=np.array([*sample.steer, 0, 0, 0, 0], dtype=np.float64),
                velocity=np.array([0, 0, 0, 0, *sample.drive], dtype=np.float64),
                effort=np.array([], dtype=np.float64),
            )
            data = store.serialize_ros1(message, "sensor_msgs/msg/JointState")
            bag.write(states, round(sample.t * 1e9), data)
    got = [s for s in read_samples(path) if isinstance(s, WheelSample)]
    assert_samples_equal(got, expected)


@pytest.mark.parametrize(
    ("container", "compression"), [("sqlite3", ""), ("sqlite3", "file"), ("ros1", "")]
)
def test_passes_interleave_and_close_releases_the_bag(
    tmp_path: Path, container: Container, compression: str
) -> None:
    expected = recording(60)
    path = write_bag(bag_path(tmp_path, container), container, expected, compression=compression)
    with open_log(path, ROBOT) as reader:
        first, second = reader.samples(), reader.samples()
        interleaved = [(a, next(second)) for a in first]
        assert_samples_equal([a for a, _ in interleaved], expected)
        assert_samples_equal([b for _, b in interleaved], expected)
        info = reader.info()
    assert info.format == FORMATS[container]
    assert reader.closed
    with pytest.raises(ValueError, match="the log is closed"):
        list(reader.samples())
    with pytest.raises(ValueError, match="the log is closed"):
        reader.info()
    reader.close()  # again: nothing
    if Path("/proc/self/fd").is_dir():
        target = (
            path / "bag.db3" if container == "sqlite3" and not compression else path
        ).resolve()
        held = []
        for fd in Path("/proc/self/fd").iterdir():
            try:
                held.append(fd.readlink())
            except OSError:
                continue
        assert not [h for h in held if str(h).startswith(str(target))]


def test_a_db3_with_idl_definitions(tmp_path: Path) -> None:
    """rosbag2 stores a type given in .idl as 'IDL: name' sections (ros2idl)."""
    separator = "=" * 80 + "\n"
    idl = (
        f"{separator}IDL: geometry_msgs/msg/Twist\n"
        '#include "geometry_msgs/msg/Vector3.idl"\n'
        "module geometry_msgs { module msg { struct Twist {\n"
        "  geometry_msgs::msg::Vector3 linear;\n  geometry_msgs::msg::Vector3 angular;\n"
        "}; }; };\n"
        f"{separator}IDL: geometry_msgs/msg/Vector3\n"
        "module geometry_msgs { module msg { struct Vector3 {\n"
        "  double x;\n  double y;\n  double z;\n}; }; };\n"
    )
    expected = [s for s in recording(20) if isinstance(s, CommandSample)]
    folder = tmp_path / "bag"
    with Ros2Writer(folder, version=9, storage_plugin=StoragePlugin.SQLITE3) as bag:
        cmd = bag.add_connection(
            "/cmd_vel", "geometry_msgs/msg/Twist", msgdef=idl, rihs01="RIHS01_" + "0" * 64
        )
        vector = ROS2.types["geometry_msgs/msg/Vector3"]
        for sample in expected:
            twist = ROS2.types["geometry_msgs/msg/Twist"](
                linear=vector(x=sample.vx, y=sample.vy, z=0.0),
                angular=vector(x=0.0, y=0.0, z=sample.omega),
            )
            data = ROS2.serialize_cdr(twist, "geometry_msgs/msg/Twist")
            bag.write(cmd, round(sample.t * 1e9), data)
    with open_log(folder, ROBOT) as reader:
        assert_samples_equal(reader.samples(), expected)
        assert not reader.has_wheel_states
