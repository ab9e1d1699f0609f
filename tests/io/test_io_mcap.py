"""MCAP readers: topics, types, joints, skipped messages, rosbag2 folders, rosbags interop."""

from __future__ import annotations

import dataclasses
import itertools
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from iohelpers import (
    JOINTS,
    ROBOT,
    assert_samples_equal,
    joint_state,
    make_log,
    merged,
    read_samples,
    twist,
    write_json,
    write_ros2,
)
from mcap.reader import make_reader
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as BagWriter
from rosbags.typesys import Stores, get_typestore

from wmr_limit.errors import LogReadError
from wmr_limit.io import writers
from wmr_limit.io._mcap_reader import NAME_CHECK_MESSAGES, _state_problem
from wmr_limit.io.base import CommandSample, WheelSample
from wmr_limit.io.detect import open_log
from wmr_limit.io.mcap_json import McapJsonReader
from wmr_limit.io.mcap_ros2 import McapRos2Reader, _JointLayout

NAN = math.nan
MS = 1_000_000
STEER = list(JOINTS[:4])
DRIVE = list(JOINTS[4:])


def basic_ros2(path: Path, *, cmd: str = "/cmd_vel", state: str = "/joint_states") -> None:
    write_ros2(
        path,
        [
            (cmd, "geometry_msgs/msg/Twist", twist(1.0), 10 * MS),
            (
                state,
                "sensor_msgs/msg/JointState",
                joint_state(JOINTS, [0.1] * 8, [2.0] * 8),
                10 * MS,
            ),
        ],
    )


# -- topics and types ---------------------------------------------------------------------------


def test_missing_command_topic_lists_what_the_log_has(tmp_path: Path) -> None:
    path = tmp_path / "log.mcap"
    basic_ros2(path, cmd="/base/cmd")
    with pytest.raises(LogReadError) as caught:
        open_log(path, ROBOT)
    message = str(caught.value)
    assert "no command topic '/cmd_vel'" in message
    assert "/base/cmd (geometry_msgs/msg/Twist, cdr)" in message
    assert "/joint_states (sensor_msgs/msg/JointState, cdr)" in message
    assert "pass cmd_topic (or --cmd-topic) to choose one of /base/cmd" in message
    with open_log(path, ROBOT, cmd_topic="/base/cmd") as reader:
        assert reader.command_topic == "/base/cmd"
        assert [type(s) for s in reader.samples()] == [CommandSample, WheelSample]


def test_state_topic_missing(tmp_path: Path) -> None:
    path = tmp_path / "log.mcap"
    basic_ros2(path, state="/robot/joint_states")
    with open_log(path, ROBOT) as reader:  # the default state topic is optional
        assert not reader.has_wheel_states
        assert "/robot/joint_states carries sensor_msgs/msg/JointState" in reader.warnings[0]
        assert [type(s) for s in reader.samples()] == [CommandSample]
    with pytest.raises(LogReadError, match=r"no wheel-state topic '/js'.*/robot/joint_states"):
        open_log(path, ROBOT, state_topic="/js")
    with open_log(path, ROBOT, state_topic="/robot/joint_states") as reader:
        assert reader.has_wheel_states and reader.warnings == []


def test_wrong_type_on_the_command_topic(tmp_path: Path) -> None:
    path = tmp_path / "log.mcap"
    write_ros2(
        path,
        [
            ("/cmd_vel", "std_msgs/msg/String", {"data": "go"}, MS),
            ("/nav/cmd_vel", "geometry_msgs/msg/Twist", twist(1.0), MS),
        ],
    )
    with pytest.raises(LogReadError) as caught:
        open_log(path, ROBOT)
    assert (
        "command topic '/cmd_vel' carries std_msgs/msg/String, cdr, expected"
        " geometry_msgs/msg/Twist or geometry_msgs/msg/TwistStamped (cdr);"
        " topics of that type: /nav/cmd_vel; pass cmd_topic"
    ) in str(caught.value)


def test_wrong_type_on_the_state_topic(tmp_path: Path) -> None:
    path = tmp_path / "log.mcap"
    write_ros2(
        path,
        [
            ("/cmd_vel", "geometry_msgs/msg/Twist", twist(1.0), MS),
            ("/joint_states", "std_msgs/msg/String", {"data": "x"}, MS),
        ],
    )
    with pytest.raises(LogReadError, match=r"wheel-state topic '/joint_states' carries std_msgs"):
        open_log(path, ROBOT)


def test_json_reader_topics_and_types(tmp_path: Path) -> None:
    path = tmp_path / "log.mcap"
    write_json(path, [("/wmr/cmd", "other.Type", {"vx": 1}, MS), ("/x", None, {}, MS)])
    with pytest.raises(LogReadError, match=r"carries other.Type, json, expected wmr_limit"):
        McapJsonReader(path, ROBOT)
    with pytest.raises(LogReadError, match=r"no command topic '/c'.*/wmr/cmd \(other.Type, json\)"):
        McapJsonReader(path, ROBOT, cmd_topic="/c")


# -- joints ---------------------------------------------------------------------------------


def test_missing_joint_lists_the_joints_seen(tmp_path: Path) -> None:
    path = tmp_path / "log.mcap"
    basic_ros2(path)
    wheels = list(ROBOT.wheels)
    wheels[2] = dataclasses.replace(wheels[2], steer_joint="rear_left_steer")
    robot = dataclasses.replace(ROBOT, wheels=tuple(wheels))
    with pytest.raises(LogReadError) as caught:
        read_samples(path, robot)
    message = str(caught.value)
    assert "topic /joint_states: no joints rear_left_steer in the first 1 messages" in message
    assert "joints seen: " + ", ".join(JOINTS) in message
    assert "steer_joint and drive_joint" in message


def test_missing_joint_is_reported_after_the_check_window(tmp_path: Path) -> None:
    path = tmp_path / "log.mcap"
    n = NAME_CHECK_MESSAGES + 50
    write_ros2(
        path,
        [
            (
                "/joint_states",
                "sensor_msgs/msg/JointState",
                joint_state(JOINTS[1:], [0.1] * 7, [1.0] * 7),
                k * MS,
            )
            for k in range(n)
        ]
        + [("/cmd_vel", "geometry_msgs/msg/Twist", twist(1.0), n * MS)],
    )
    got = []
    with (
        open_log(path, ROBOT) as reader,
        pytest.raises(
            LogReadError, match=f"no joints fl_steer_joint in the first {NAME_CHECK_MESSAGES}"
        ),
    ):
        got.extend(reader.samples())
    assert len(got) == NAME_CHECK_MESSAGES - 1  # stops early, not at the end of the log


def test_split_joint_messages_give_nan_for_the_other_joints(tmp_path: Path) -> None:
    path = tmp_path / "log.mcap"
    write_ros2(
        path,
        [
            ("/cmd_vel", "geometry_msgs/msg/Twist", twist(1.0), MS),
            (
                "/joint_states",
                "sensor_msgs/msg/JointState",
                joint_state(STEER, [0.1, 0.2, 0.3, 0.4], []),
                2 * MS,
            ),
            (
                "/joint_states",
                "sensor_msgs/msg/JointState",
                joint_state(["arm", *DRIVE], [9.0] * 5, [9.0, 1, 2, 3, 4]),
                3 * MS,
            ),
        ],
    )
    assert_samples_equal(
        read_samples(path),
        [
            CommandSample(0.001, 1.0, 0.0, 0.0),
            WheelSample(0.002, (0.1, 0.2, 0.3, 0.4), (NAN,) * 4),
            WheelSample(0.003, (NAN,) * 4, (1.0, 2.0, 3.0, 4.0)),
        ],
    )


def test_joint_arrays_of_different_lengths_are_skipped(tmp_path: Path) -> None:
    path = tmp_path / "log.mcap"
    good = joint_state(JOINTS, [0.1] * 8, [1.0] * 8)
    bad = joint_state(JOINTS, [0.1] * 7, [1.0] * 8)
    write_ros2(
        path,
        [("/cmd_vel", "geometry_msgs/msg/Twist", twist(1.0), MS)]
        + [
            ("/joint_states", "sensor_msgs/msg/JointState", bad if k in (3, 5) else good, k * MS)
            for k in range(1, 8)
        ],
    )
    with open_log(path, ROBOT) as reader:
        samples = list(reader.samples())
    assert len(samples) == 1 + 5
    assert len(reader.warnings) == 1
    assert (
        "skipped 2 messages on /joint_states: JointState arrays differ in length"
        in reader.warnings[0]
    )
    assert "(name 8, position 7, velocity 8)" in reader.warnings[0]
    assert "first at t=0.003 s" in reader.warnings[0]
    with pytest.raises(LogReadError, match=r"/joint_states at t=0.003 s.*arrays differ.*strict"):
        read_samples(path, strict=True)


def test_non_finite_and_out_of_order_commands_are_skipped(tmp_path: Path) -> None:
    path = tmp_path / "log.mcap"
    write_ros2(
        path,
        [
            ("/cmd_vel", "geometry_msgs/msg/Twist", twist(1.0), 1 * MS),
            ("/cmd_vel", "geometry_msgs/msg/Twist", twist(NAN), 2 * MS),
            ("/cmd_vel", "geometry_msgs/msg/Twist", twist(3.0), 5 * MS),
            ("/cmd_vel", "geometry_msgs/msg/Twist", twist(4.0), 4 * MS),
        ],
    )
    with open_log(path, ROBOT) as reader:
        # Within a chunk messages are put in log-time order: 1, 2 (NaN), 4, 5 ms.
        assert [s.t for s in reader.samples()] == [0.001, 0.004, 0.005]
    assert len(reader.warnings) == 1
    assert reader.warnings[0].startswith(
        "log.mcap: skipped 1 messages on /cmd_vel: non-finite command value (first at t=0.002 s"
    )


def test_out_of_order_across_chunks_is_skipped(tmp_path: Path) -> None:
    path = tmp_path / "log.mcap"
    commands = [CommandSample(k * 0.01, float(k), 0.0, 0.0) for k in range(400)]
    commands.insert(300, CommandSample(0.5, -1.0, 0.0, 0.0))
    # Our writer refuses unordered input, so write through mcap_ros2's writer directly.
    write_ros2(
        path,
        [("/cmd_vel", "geometry_msgs/msg/Twist", twist(c.vx), round(c.t * 1e9)) for c in commands],
    )
    with open_log(path, ROBOT) as reader:
        samples = list(reader.samples())
    assert len(samples) == 400
    assert all(a.t <= b.t for a, b in itertools.pairwise(samples))
    assert (
        "skipped 1 messages on /cmd_vel: log time earlier than the message before"
        in reader.warnings[0]
    )


def test_json_unknown_wheel_name_is_an_error(tmp_path: Path) -> None:
    path = tmp_path / "log.mcap"
    write_json(
        path,
        [
            ("/wmr/cmd", "wmr_limit.ChassisCommand", {"vx": 1, "vy": 0, "omega": 0}, MS),
            (
                "/wmr/wheels",
                "wmr_limit.WheelStates",
                {"name": ["fl", "front"], "steer": [0, 0], "drive": [1, 1]},
                MS,
            ),
        ],
    )
    with McapJsonReader(path, ROBOT) as reader, pytest.raises(LogReadError) as caught:
        list(reader.samples())
    assert (
        "/wmr/wheels at t=0.001 s: wheel name(s) front are not wheels of the robot (fl, fr, rl, rr)"
        in str(caught.value)
    )


def test_json_malformed_messages_are_skipped(tmp_path: Path) -> None:
    path = tmp_path / "log.mcap"
    wheels = {
        "name": ["fl", "fr", "rl", "rr"],
        "steer": [0.1, None, 0.3, 0.4],
        "drive": [1, 2, 3, 4],
    }
    write_json(
        path,
        [
            ("/wmr/cmd", "wmr_limit.ChassisCommand", {"vx": 1, "vy": 0, "omega": 0}, 1 * MS),
            ("/wmr/cmd", "wmr_limit.ChassisCommand", b"{not json", 2 * MS),
            ("/wmr/cmd", "wmr_limit.ChassisCommand", {"vx": "1", "vy": 0, "omega": 0}, 3 * MS),
            ("/wmr/cmd", "wmr_limit.ChassisCommand", {"vx": 1}, 4 * MS),
            ("/wmr/wheels", "wmr_limit.WheelStates", wheels, 5 * MS),
            ("/wmr/wheels", "wmr_limit.WheelStates", {**wheels, "drive": [1]}, 6 * MS),
        ]
        + [("/wmr/wheels", "wmr_limit.WheelStates", wheels, k * MS) for k in range(7, 9)],
    )
    with McapJsonReader(path, ROBOT) as reader:
        samples = list(reader.samples())
    assert_samples_equal(
        samples,
        [CommandSample(0.001, 1.0, 0.0, 0.0)]
        + [WheelSample(k / 1000, (0.1, NAN, 0.3, 0.4), (1.0, 2.0, 3.0, 4.0)) for k in (5, 7, 8)],
    )
    joined = "\n".join(reader.warnings)
    assert "skipped 1 messages on /wmr/cmd: cannot decode" in joined
    assert "skipped 1 messages on /wmr/cmd: vx, vy and omega must be numbers" in joined
    assert "skipped 1 messages on /wmr/cmd: not a JSON object with vx, vy and omega" in joined
    assert "skipped 1 messages on /wmr/wheels: arrays differ in length" in joined


def test_channel_without_schema_is_a_clear_error(tmp_path: Path) -> None:
    from mcap.writer import Writer

    path = tmp_path / "log.mcap"
    with path.open("wb") as handle:
        writer = Writer(handle)
        writer.start(profile="ros2")
        channel = writer.register_channel("/cmd_vel", "cdr", 0)
        writer.add_message(channel, log_time=1, data=b"\x00\x01\x00\x00", publish_time=1)
        writer.finish()
    with pytest.raises(LogReadError, match=r"/cmd_vel \(no schema, cdr\)"):
        open_log(path, ROBOT)


# -- independent writer (rosbags) ---------------------------------------------------------------

TYPESTORE = get_typestore(Stores.ROS2_HUMBLE)


def _rosbags_messages(stamped: bool) -> tuple[list[tuple[str, int, object]], list[object]]:
    """(topic, log time, message) for rosbags, and the samples our reader must give."""
    ts = TYPESTORE
    Vector3 = ts.types["geometry_msgs/msg/Vector3"]
    Twist = ts.types["geometry_msgs/msg/Twist"]
    TwistStamped = ts.types["geometry_msgs/msg/TwistStamped"]
    JointState = ts.types["sensor_msgs/msg/JointState"]
    Header = ts.types["std_msgs/msg/Header"]
    Time = ts.types["builtin_interfaces/msg/Time"]
    out: list[tuple[str, int, object]] = []
    expected: list[object] = []
    commands, states = make_log(120, start=1.0)
    for sample in merged(commands, states):
        stamp = round(sample.t * 1e9)
        # Header stamps deliberately differ from the log time: the reader must use log time.
        header = Header(stamp=Time(sec=7, nanosec=5), frame_id="base_link" * (stamp % 3))
        if isinstance(sample, CommandSample):
            body = Twist(
                linear=Vector3(x=sample.vx, y=sample.vy, z=0.25),
                angular=Vector3(x=0.5, y=-0.5, z=sample.omega),
            )
            message = TwistStamped(header=header, twist=body) if stamped else body
            out.append(("/cmd_vel", stamp, message))
        else:
            # Joints in a shuffled order, plus an extra one the robot does not have.
            names = ["arm", *JOINTS[::-1]]
            position = [0.0, *sample.drive[::-1], *sample.steer[::-1]]
            velocity = [1.0, *sample.drive[::-1], *sample.steer[::-1]]
            velocity[1 + 4 :] = [9.0] * 4  # steer velocities: not used
            position[1:5] = [8.0] * 4  # drive positions: not used
            message = JointState(
                header=header,
                name=names,
                position=np.array(position, dtype=np.float64),
                velocity=np.array(velocity, dtype=np.float64),
                effort=np.array([], dtype=np.float64),
            )
            out.append(("/joint_states", stamp, message))
        expected.append(sample)
    return out, expected


def _write_rosbag(folder: Path, stamped: bool) -> list[object]:
    messages, expected = _rosbags_messages(stamped)
    cmd_type = "geometry_msgs/msg/TwistStamped" if stamped else "geometry_msgs/msg/Twist"
    types = {"/cmd_vel": cmd_type, "/joint_states": "sensor_msgs/msg/JointState"}
    with BagWriter(folder, version=9, storage_plugin=StoragePlugin.MCAP) as bag:
        connections = {
            topic: bag.add_connection(topic, type_name, typestore=TYPESTORE)
            for topic, type_name in types.items()
        }
        for topic, stamp, message in messages:
            data = TYPESTORE.serialize_cdr(message, types[topic])
            bag.write(connections[topic], stamp, data)
    return expected


@pytest.mark.parametrize("stamped", [False, True])
def test_rosbags_bag_reads_the_same_as_ours(tmp_path: Path, stamped: bool) -> None:
    folder = tmp_path / "bag"
    expected = _write_rosbag(folder, stamped)
    with open_log(folder, ROBOT) as reader:
        assert reader.format == "rosbag2"
        assert reader.command_type == (
            "geometry_msgs/msg/TwistStamped" if stamped else "geometry_msgs/msg/Twist"
        )
        from_bag = list(reader.samples())
        info = reader.info()
    assert reader.warnings == []
    assert_samples_equal(from_bag, expected)  # type: ignore[arg-type]
    # The same data through our writer reads identically.
    commands = [s for s in expected if isinstance(s, CommandSample)]
    states = [s for s in expected if isinstance(s, WheelSample)]
    ours = tmp_path / "ours.mcap"
    writers.write_log_mcap_ros2(ours, ROBOT, commands, states, stamped=stamped)
    assert_samples_equal(read_samples(ours), from_bag)  # type: ignore[arg-type]
    # The bag's MCAP file alone reads the same, too.
    with open_log(folder / "bag.mcap", ROBOT) as inner:
        assert inner.format == "mcap-ros2"
        assert_samples_equal(inner.samples(), from_bag)  # type: ignore[arg-type]
    assert {t.name: t.count for t in info.topics} == {
        "/cmd_vel": len(commands),
        "/joint_states": len(states),
    }
    assert info.joint_names == ("arm", *JOINTS[::-1])


def test_rosbags_decodes_what_we_write(tmp_path: Path) -> None:
    commands, states = make_log(30)
    path = tmp_path / "ours.mcap"
    writers.write_log_mcap_ros2(path, ROBOT, commands, states, stamped=True)
    with path.open("rb") as handle:
        rows = list(make_reader(handle).iter_messages())
    decoded = [TYPESTORE.deserialize_cdr(m.data, s.name) for s, _, m in rows]  # type: ignore[union-attr]
    twists = [
        d for d, (s, _, _) in zip(decoded, rows, strict=True) if s.name.endswith("TwistStamped")
    ]  # type: ignore[union-attr]
    joint_states = [
        d for d, (s, _, _) in zip(decoded, rows, strict=True) if s.name.endswith("JointState")
    ]  # type: ignore[union-attr]
    assert [(m.twist.linear.x, m.twist.linear.y, m.twist.angular.z) for m in twists] == [
        c[1:] for c in commands
    ]  # type: ignore[attr-defined]
    assert [m.header.frame_id for m in twists] == ["base_link"] * len(commands)  # type: ignore[attr-defined]
    for message, state in zip(joint_states, states, strict=True):
        assert list(message.name) == list(JOINTS)  # type: ignore[attr-defined]
        np.testing.assert_array_equal(message.position[:4], state.steer)  # type: ignore[attr-defined]
        np.testing.assert_array_equal(message.velocity[4:], state.drive)  # type: ignore[attr-defined]
        assert message.header.stamp.sec + message.header.stamp.nanosec * 1e-9 == pytest.approx(
            state.t, abs=1e-9
        )  # type: ignore[attr-defined]


# -- rosbag2 folders ----------------------------------------------------------------------------


def _split_bag(folder: Path, *, listed: list[str] | None = None, extra: str = "") -> list[object]:
    commands, states = make_log(90)
    folder.mkdir()
    parts = [(0, 40), (40, 70), (70, 90)]
    names = []
    for index, (a, b) in enumerate(parts):
        name = f"bag_{index * 5}.mcap"  # bag_0, bag_5, bag_10: natural order matters
        writers.write_log_mcap_ros2(folder / name, ROBOT, commands[a:b], states[a:b])
        names.append(name)
    listing = listed if listed is not None else names
    lines = "".join(f"  - {name}\n" for name in listing)
    (folder / "metadata.yaml").write_text(
        "rosbag2_bagfile_information:\n  version: 5\n  storage_identifier: mcap\n"
        f"  relative_file_paths:\n{lines}  duration:\n    nanoseconds: 0\n{extra}",
        encoding="utf-8",
    )
    return merged(commands, states)  # type: ignore[return-value]


def test_rosbag2_folder_with_several_files(tmp_path: Path) -> None:
    expected = _split_bag(tmp_path / "bag")
    with open_log(tmp_path / "bag", ROBOT) as reader:
        assert_samples_equal(reader.samples(), expected)  # type: ignore[arg-type]
        assert sum(t.count for t in reader.info().topics) == len(expected)


def test_rosbag2_without_file_list_uses_natural_order(tmp_path: Path) -> None:
    expected = _split_bag(tmp_path / "bag", listed=[])
    assert_samples_equal(read_samples(tmp_path / "bag"), expected)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("change", "pattern"),
    [
        ("missing", r"metadata.yaml: metadata.yaml lists bag_5.mcap, which is missing"),
        # sqlite3 and compressed bags are read through rosbags (tests/io/test_io_rosbags.py),
        # which wants the metadata.yaml that rosbag2 writes, not this file's few keys.
        (
            "sqlite",
            r"bag: metadata.yaml is incomplete or damaged \(.*topics_with_message_count.*ros2 bag"
            r" reindex",
        ),
        ("compressed", r"bag: metadata.yaml is incomplete or damaged .*topics_with_message_count"),
        (
            "no-metadata",
            r"a folder must be a rosbag2 bag with a metadata.yaml; pass one of its MCAP files"
            r" instead: bag_0.mcap, bag_5.mcap, bag_10.mcap",
        ),
    ],
)
def test_rosbag2_folder_problems(tmp_path: Path, change: str, pattern: str) -> None:
    folder = tmp_path / "bag"
    _split_bag(folder)
    meta = folder / "metadata.yaml"
    if change == "missing":
        (folder / "bag_5.mcap").unlink()
    elif change == "sqlite":
        meta.write_text(
            meta.read_text(encoding="utf-8").replace(": mcap", ": sqlite3"), encoding="utf-8"
        )
    elif change == "compressed":
        with meta.open("a", encoding="utf-8") as out:
            out.write("  compression_format: zstd\n  compression_mode: FILE\n")
    else:
        meta.unlink()
    with pytest.raises(LogReadError, match=pattern):
        open_log(folder, ROBOT)


def test_empty_folder(tmp_path: Path) -> None:
    with pytest.raises(LogReadError, match=r"a folder must be a rosbag2 bag.*pass an .mcap file"):
        open_log(tmp_path, ROBOT)


def test_reader_streams_a_large_log_in_bounded_memory(tmp_path: Path) -> None:
    import tracemalloc

    commands, states = make_log(6000, with_nan=False)
    path = tmp_path / "big.mcap"
    writers.write_log_mcap_ros2(path, ROBOT, commands, states)
    with open_log(path, ROBOT) as reader:
        tracemalloc.start()
        count = 0
        for _ in reader.samples():
            count += 1
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
    assert count == 12000
    assert path.stat().st_size > 2_500_000
    assert peak < 1_000_000  # about one chunk (64 KiB) and the decoders, not the file


def test_copied_bag_keeps_working(tmp_path: Path) -> None:
    folder = tmp_path / "bag"
    expected = _split_bag(folder)
    copy = tmp_path / "copy"
    shutil.copytree(folder, copy)
    with McapRos2Reader(copy, ROBOT) as reader:
        assert_samples_equal(reader.samples(), expected)  # type: ignore[arg-type]


_wheel_values = st.lists(
    st.one_of(
        st.floats(allow_nan=True, allow_infinity=True),
        st.sampled_from([1e3, -1e3, 1e3 + 1e-9, 1e20, -1e20, 1.0000000000000002e20, math.nan]),
    ),
    max_size=6,
)


@given(_wheel_values, _wheel_values)
def test_a_wheel_value_is_refused_as_the_bounds_say(steer: list[float], drive: list[float]) -> None:
    """The bounds check of every state message, against its definition (io/base.py):
    |steer| <= 1e3 rad and |drive| <= 1e20 rad/s, NaN passing as "no value", an infinite
    value named as such."""
    if any(math.isinf(v) for v in [*steer, *drive]):
        expected: str | None = "infinite wheel value"
    elif any(abs(v) > 1e3 for v in steer) or any(abs(v) > 1e20 for v in drive):
        expected = "wheel value beyond +-1000 rad (steer) or +-1e+20 rad/s (drive)"
    else:
        expected = None
    assert _state_problem(tuple(steer), tuple(drive)) == expected


@given(st.data())
def test_a_joint_layout_takes_the_values_its_indices_say(data: st.DataObject) -> None:
    """_JointLayout's itemgetters (every joint present, two or more) give the values the
    indices give; with a joint absent (-1) or a single one there is no getter."""
    width = data.draw(st.integers(1, 8))
    values = tuple(float(v) for v in range(100, 100 + width))
    index = st.integers(-1, width - 1)
    steer_at = data.draw(st.lists(index, min_size=1, max_size=6))
    drive_at = data.draw(st.lists(index, min_size=1, max_size=6))
    layout = _JointLayout.of(steer_at, drive_at)
    for at, take in ((steer_at, layout.take_steer), (drive_at, layout.take_drive)):
        if len(at) >= 2 and min(at) >= 0:
            assert take is not None
            assert take(values) == tuple(values[i] for i in at)
            assert take(list(values)) == tuple(values[i] for i in at)
        else:
            assert take is None
