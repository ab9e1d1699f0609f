"""Reading runs of messages at once (``McapReaderBase.sample_blocks``, the ``_cdr`` block
decoders) gives what reading them one by one gives: the same records of each stream, value
for value, the same warnings, start and errors; and blocks are really used where they can be.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from iohelpers import DEFS, JOINTS, ROBOT, write_ros2
from mcap.writer import CompressionType, Writer

from ros_messages import joint_state, twist
from wmr_limit.errors import LogReadError
from wmr_limit.io import _cdr
from wmr_limit.io._mcap_reader import BLOCK_MESSAGES, NAME_CHECK_MESSAGES
from wmr_limit.io._msgdefs import JOINT_STATE_MSGDEF, TWIST_MSGDEF
from wmr_limit.io.base import (
    CommandBlock,
    CommandSample,
    SampleOrBlock,
    StateBlock,
    WheelSample,
    samples_or_blocks,
)
from wmr_limit.io.detect import open_log
from wmr_limit.replay import collect_samples

STEER, DRIVE = JOINTS[:4], JOINTS[4:]


def expand(stream: Iterable[SampleOrBlock]) -> tuple[list[CommandSample], list[WheelSample]]:
    """The records of each stream, blocks taken apart into the samples they stand for."""
    commands: list[CommandSample] = []
    states: list[WheelSample] = []
    for item in stream:
        if isinstance(item, CommandBlock):
            commands += [
                CommandSample(t, *row) for t, row in zip(item.times, item.values, strict=True)
            ]
        elif isinstance(item, StateBlock):
            states += [
                WheelSample(t, tuple(s), tuple(d))
                for t, s, d in zip(item.times, item.steer, item.drive, strict=True)
            ]
        elif isinstance(item, CommandSample):
            commands.append(item)
        else:
            states.append(item)
    return commands, states


def bits(samples: list[CommandSample] | list[WheelSample]) -> list[bytes]:
    """Each sample as the bytes of its floats (NaN payloads and -0.0 kept apart)."""
    out = []
    for sample in samples:
        values: list[float] = []
        for field in sample:
            values += list(field) if isinstance(field, tuple) else [field]
        out.append(struct.pack(f"<{len(values)}d", *values))
    return out


def read_both(path: Path, **options: Any) -> tuple[object, object, int]:
    """(what samples() gives, what sample_blocks() gives, the number of blocks), each as
    the per-stream records, the reader's warnings and start, or the error raised."""

    def outcome(blocks: bool) -> tuple[object, int]:
        try:
            with open_log(path, ROBOT, **options) as reader:
                stream: Iterator[SampleOrBlock] = (
                    reader.sample_blocks() if blocks else reader.samples()  # type: ignore[attr-defined]
                )
                items = list(stream)
                count = sum(isinstance(i, CommandBlock | StateBlock) for i in items)
                commands, states = expand(items)
                return (bits(commands), bits(states), list(reader.warnings), reader.start_ns), count
        except LogReadError as err:
            return ("error", str(err)), 0

    one_by_one, _ = outcome(False)
    in_blocks, count = outcome(True)
    return one_by_one, in_blocks, count


# -- logs -------------------------------------------------------------------------------------

EVENTS = [
    "nan_state",
    "inf_state",
    "absurd_steer",
    "absurd_drive",
    "inf_cmd",
    "nan_cmd",
    "absurd_cmd",
    "back_cmd",
    "back_state",
    "same_time",
    "extra_joint",
    "missing_joint",
    "missing_steer",
    "effort_only",
    "positions_only",
    "bad_lengths",
    "frame",
    "reorder",
    "no_state",
    "no_position",
]


def messages(
    ticks: int, events: dict[int, str], *, stamped: bool, back: int = 20_000_000
) -> Iterator[tuple[str, str, dict[str, Any], int]]:
    """(topic, type, message, log time ns) of a 100 Hz drive with ``events`` at their ticks;
    ``back``: ns that a message of ``back_cmd`` (1.5 times that for ``back_state``) is
    stamped before its tick."""
    frame = ""
    names = list(JOINTS)
    command_type = "geometry_msgs/msg/TwistStamped" if stamped else "geometry_msgs/msg/Twist"
    for k in range(ticks):
        event = events.get(k, "")
        t = 1_700_000_000_000_000_000 + k * 10_000_000 + (k % 7) * 13
        vx, vy, omega = 0.8 * math.sin(0.01 * k), -0.3 * math.cos(0.02 * k), 0.1 + 1e-3 * k
        vx = {"inf_cmd": math.inf, "nan_cmd": math.nan, "absurd_cmd": 1e21}.get(event, vx)
        command = twist(vx, vy, omega)
        if stamped:
            command = {"header": {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": frame}} | {
                "twist": command
            }
        cmd_time = t - back if event == "back_cmd" else t
        yield "/cmd_vel", command_type, command, cmd_time
        if event == "no_state":
            continue
        if event == "frame":
            frame = "base_link" if not frame else frame + "x"
        if event == "reorder":
            names = names[1:] + names[:1]
        by_name = {name: 0.2 * math.sin(0.01 * k + i) for i, name in enumerate(STEER)}
        by_name |= {name: 5.0 * math.cos(0.01 * k + i) for i, name in enumerate(DRIVE)}
        # what the message carries besides: steering rates, drive joint angles (rad)
        others = {name: 0.3 + 0.01 * i for i, name in enumerate(STEER)}
        others |= {name: 10.0 + 0.05 * k + i for i, name in enumerate(DRIVE)}
        if event == "nan_state":
            by_name[STEER[1]] = math.nan
        by_name[DRIVE[2]] = math.inf if event == "inf_state" else by_name[DRIVE[2]]
        by_name[STEER[0]] = 1e4 if event == "absurd_steer" else by_name[STEER[0]]
        by_name[DRIVE[0]] = -1e21 if event == "absurd_drive" else by_name[DRIVE[0]]
        here = [*names, "extra"] if event == "extra_joint" else list(names)
        if event == "missing_joint":
            here.remove(DRIVE[3])
        if event == "missing_steer":
            here.remove(STEER[2])
        position = [(by_name if name in STEER else others).get(name, 0.5) for name in here]
        velocity = [(others if name in STEER else by_name).get(name, 0.5) for name in here]
        effort: list[float] = []
        if event == "effort_only":  # the size and head of a message with velocities
            velocity, effort = [], velocity
        if event == "positions_only":
            velocity = []
        if event == "no_position":
            position = []
        if event == "bad_lengths":
            velocity = velocity[:-1]
        message = joint_state(here, position, velocity)
        message["effort"] = effort
        message["header"]["frame_id"] = frame
        state_time = t - 3 * back // 2 if event == "back_state" else t
        state_time = cmd_time if event == "same_time" else state_time
        yield "/joint_states", "sensor_msgs/msg/JointState", message, state_time


# -- the block decoders of _cdr ----------------------------------------------------------------

floats = st.floats(allow_nan=True, allow_infinity=True, width=64)


def joint_state_payload(
    frame: str, names: list[str], counts: tuple[int, int], values: list[float]
) -> bytes:
    position, velocity = (values[:count] for count in counts)
    return _cdr.encode_joint_state(3, frame, names, position, velocity)


@given(
    first=st.tuples(st.sampled_from(["", "odom"]), st.integers(0, 4), st.integers(0, 4)),
    rows=st.lists(
        st.tuples(
            st.sampled_from(["", "odom", "map"]),
            st.integers(0, 4),
            st.integers(0, 4),
            st.lists(floats, min_size=4, max_size=4),
        ),
        min_size=1,
        max_size=8,
    ),
    same=st.booleans(),
)
def test_joint_state_block_is_joint_state_for_each(
    first: tuple[str, int, int], rows: list[tuple[str, int, int, list[float]]], same: bool
) -> None:
    """The block gives, for each payload, what the decoder gives alone; it refuses (None)
    any payload of another layout than the last parsed; given only payloads of that layout,
    it answers."""
    names = ["a", "bb", "c", "d"]
    frame, positions, velocities = first
    if same:
        rows = [(frame, positions, velocities, values) for _, _, _, values in rows]
    decoder = _cdr.JointStateDecoder()
    decoder(joint_state_payload(frame, names, (positions, velocities), [0.0] * 4))
    payloads = [joint_state_payload(f, names, (p, v), values) for f, p, v, values in rows]
    found = decoder.block(payloads)
    fits = all((f, p, v) == (frame, positions, velocities) for f, p, v, _ in rows)
    assert (found is not None) == fits
    if found is None:
        return
    block_names, position, velocity = found
    for payload, row_p, row_v in zip(payloads, position, velocity, strict=True):
        alone = _cdr.joint_state(payload)
        assert block_names == alone[0]
        assert row_p.tobytes() == struct.pack(f"<{len(alone[1])}d", *alone[1])
        assert row_v.tobytes() == struct.pack(f"<{len(alone[2])}d", *alone[2])


@given(
    values=st.lists(st.tuples(floats, floats, floats), min_size=1, max_size=6),
    frames=st.lists(st.sampled_from(["", "a", "base_link"]), min_size=1, max_size=6),
)
def test_twist_blocks_are_twist_for_each(
    values: list[tuple[float, float, float]], frames: list[str]
) -> None:
    """twist_block and twist_stamped_block give each payload's twist; the stamped one
    answers exactly when the frame ids have one length."""
    plain = [_cdr.encode_twist(*v) for v in values]
    block = _cdr.twist_block(plain)
    assert block is not None
    assert block.tobytes() == b"".join(struct.pack("<3d", *_cdr.twist(p)) for p in plain)
    stamped = [
        _cdr.encode_twist_stamped(5, frames[i % len(frames)], *v) for i, v in enumerate(values)
    ]
    block = _cdr.twist_stamped_block(stamped)
    lengths = {len(frames[i % len(frames)]) for i in range(len(values))}
    assert (block is not None) == (len(lengths) == 1)
    if block is not None:
        want = b"".join(struct.pack("<3d", *_cdr.twist_stamped(p)) for p in stamped)
        assert block.tobytes() == want


def test_joint_state_block_refuses_another_layout_of_the_same_size() -> None:
    """Payloads of the size of the decoder's layout whose head differs (the frame id, the
    names), or whose velocity count does (fewer velocities, more efforts): None."""
    names = ["a", "b", "c", "d"]

    def payload(frame: str, joints: list[str], velocities: int, efforts: int) -> bytes:
        return _cdr.encode_joint_state(
            0, frame, joints, [1.0] * 4, [2.0] * velocities, [3.0] * efforts
        )

    decoder = _cdr.JointStateDecoder()
    layout = payload("odom", names, 4, 1)
    decoder(layout)
    others = [
        payload("map_", names, 4, 1),
        payload("odom", ["b", "a", "c", "d"], 4, 1),
        payload("odom", names, 2, 3),  # 156 bytes as well, CDR's alignment included
    ]
    for other in others:
        assert len(other) == len(layout)
        assert decoder.block([layout, other]) is None
        assert decoder.block([other]) is None
    assert decoder.block([layout, layout]) is not None


def test_block_decoders_refuse_other_sizes_and_big_endian() -> None:
    """Payloads of two sizes, or one not little-endian CDR, are left to one-by-one decoding."""
    twists = [_cdr.encode_twist(1.0, 2.0, 3.0)] * 3
    assert _cdr.twist_block([*twists, twists[0] + b"\x00" * 4]) is None
    assert _cdr.twist_block([*twists, b"\x00\x00" + twists[0][2:]]) is None
    assert _cdr.twist_block([twists[0][:20]]) is None
    decoder = _cdr.JointStateDecoder()
    payload = joint_state_payload("", ["a"], (1, 1), [1.0])
    assert decoder.block([payload]) is None  # no layout parsed yet
    decoder(payload)
    assert decoder.block([payload, b"\x00\x00" + payload[2:]]) is None
    assert decoder.block([payload]) is not None


# -- the reader --------------------------------------------------------------------------------


@pytest.mark.parametrize("stamped", [False, True])
def test_a_clean_log_is_read_in_blocks_as_one_by_one(tmp_path: Path, stamped: bool) -> None:
    """A clean log: the same records, warnings and start; after the first runs (the names
    are checked after NAME_CHECK_MESSAGES states) each run is one block per stream."""
    ticks = 2000
    path = tmp_path / "log.mcap"
    write_ros2(path, messages(ticks, {}, stamped=stamped))
    one_by_one, in_blocks, count = read_both(path)
    assert in_blocks == one_by_one
    runs = 2 * ticks // BLOCK_MESSAGES
    first_block_run = 2 * NAME_CHECK_MESSAGES // BLOCK_MESSAGES + 1
    assert count >= 2 * (runs - first_block_run)
    with open_log(path, ROBOT) as reader:
        collected = collect_samples(samples_or_blocks(reader), ROBOT, str(path))
        again = collect_samples(reader.samples(), ROBOT, str(path))
    for name in ("command_times", "commands", "state_times", "steer", "drive"):
        assert getattr(collected, name).tobytes() == getattr(again, name).tobytes(), name
    assert collected.warnings == again.warnings


@settings(
    max_examples=30,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(
    ticks=st.sampled_from([1, 40, 700, 1300]),
    events=st.dictionaries(st.integers(0, 1299), st.sampled_from(EVENTS), max_size=6),
    stamped=st.booleans(),
    strict=st.booleans(),
)
def test_any_log_is_read_in_blocks_as_one_by_one(
    tmp_path: Path, ticks: int, events: dict[int, str], stamped: bool, strict: bool
) -> None:
    """Logs with damage anywhere (NaN, inf, absurd values, earlier log times, layout and
    name changes, missing joints, positions only, arrays of other lengths): blocks change
    nothing, warnings and errors included, strict or not."""
    path = tmp_path / "log.mcap"
    events = {k % ticks: event for k, event in events.items()}
    write_ros2(path, messages(ticks, events, stamped=stamped))
    one_by_one, in_blocks, _ = read_both(path, strict=strict)
    assert in_blocks == one_by_one


def write_unchunked(
    path: Path, stream: Iterable[tuple[str, str, dict[str, Any], int]], *, swapped: int = 0
) -> None:
    """Through mcap's plain writer and our encoder, every message a record of its own (no
    chunks, so the file's order is the order written: no chunk sorts it by log time).

    ``swapped``: every ``swapped``-th message of each topic goes to a second channel whose
    definition names the fields in another order (linear and angular; position and
    velocity): its payloads are the bytes of the first channel's, read as other values.
    """
    swapped_twist = (
        "geometry_msgs/Vector3 angular\ngeometry_msgs/Vector3 linear\n"
        + (TWIST_MSGDEF.split("\n", 2)[2])
    )
    swapped_state = JOINT_STATE_MSGDEF.replace(
        "float64[] position\nfloat64[] velocity", "float64[] velocity\nfloat64[] position"
    )
    assert swapped_state != JOINT_STATE_MSGDEF
    with path.open("wb") as handle:
        writer = Writer(handle, use_chunking=False)
        writer.start()
        channels: dict[tuple[str, bool], int] = {}
        counts = {"/cmd_vel": 0, "/joint_states": 0}
        for topic, type_name, message, stamp in stream:
            counts[topic] += 1
            other = bool(swapped) and counts[topic] % swapped == 0
            if (topic, other) not in channels:
                text = DEFS[type_name]
                if other:
                    text = swapped_state if topic == "/joint_states" else swapped_twist
                schema = writer.register_schema(type_name, "ros2msg", text.encode())
                channels[(topic, other)] = writer.register_channel(topic, "cdr", schema)
            writer.add_message(
                channels[(topic, other)], log_time=stamp, data=encode(message), publish_time=stamp
            )
        writer.finish()


def encode(message: dict[str, Any]) -> bytes:
    if "name" in message:
        return _cdr.encode_joint_state(
            0,
            message["header"]["frame_id"],
            message["name"],
            message["position"],
            message["velocity"],
            message["effort"],
        )
    if "twist" in message:
        twist_part, frame = message["twist"], message["header"]["frame_id"]
        values = (twist_part["linear"]["x"], twist_part["linear"]["y"], twist_part["angular"]["z"])
        return _cdr.encode_twist_stamped(0, frame, *values)
    return _cdr.encode_twist(
        message["linear"]["x"], message["linear"]["y"], message["angular"]["z"]
    )


#: Kinds of damage that change a message's layout: given for a stretch of ticks, so that
#: whole runs have the damaged layout (the decoders keep the last one they parsed).
STRETCHED = {
    "extra_joint",
    "missing_joint",
    "missing_steer",
    "effort_only",
    "positions_only",
    "bad_lengths",
    "no_position",
}


@pytest.mark.parametrize("event", EVENTS)
@pytest.mark.parametrize("stamped", [False, True])
@pytest.mark.parametrize("tick", [512, 768, 900])
def test_each_kind_of_damage_at_the_start_of_a_run_and_inside_one(
    tmp_path: Path, event: str, stamped: bool, tick: int
) -> None:
    """Each kind of damage right after a block and inside a run that would otherwise be one
    (runs of 512 messages, two a tick; a state missing at tick 650 shifts the states onto
    even message numbers: tick 512's command starts run 2 and tick 768's state run 3, each
    after a block; tick 900 lies inside run 3): those runs' streams are decoded one by one,
    the rest in blocks, and nothing differs.  The layout-changing kinds last, besides, from
    tick 1100 to 1800, whole runs (the decoders keep the layout they parsed last)."""
    events = {650: "no_state", tick: event}
    if event in STRETCHED:
        events |= dict.fromkeys(range(1100, 1800), event)
    path = tmp_path / "log.mcap"
    write_unchunked(path, messages(1900, events, stamped=stamped, back=2_000_000_000))
    one_by_one, in_blocks, count = read_both(path)
    assert in_blocks == one_by_one
    assert count > 0


def test_no_block_before_the_names_are_checked(tmp_path: Path) -> None:
    """Five commands to a state, and every state of the first run without one drive joint:
    a run holds fewer than NAME_CHECK_MESSAGES states, so the names are checked only after
    some runs of the full layout; the result is that of one by one (no error)."""

    def stream() -> Iterator[tuple[str, str, dict[str, Any], int]]:
        index = 0
        for topic, type_name, message, stamp in messages(2500, {}, stamped=False):
            if topic == "/cmd_vel":
                for extra in range(4):
                    yield topic, type_name, message, stamp + extra
                index += 4
            elif (stamp // 10_000_000) % 5:
                continue
            elif index < BLOCK_MESSAGES:
                message = dict(message)
                keep = [i for i, name in enumerate(message["name"]) if name != DRIVE[3]]
                for key in ("name", "position", "velocity"):
                    message[key] = [message[key][i] for i in keep]
            yield topic, type_name, message, stamp
            index += 1

    path = tmp_path / "log.mcap"
    write_unchunked(path, stream())
    one_by_one, in_blocks, count = read_both(path)
    assert in_blocks == one_by_one
    assert one_by_one[0] != "error"  # type: ignore[index]
    assert count > 0


def test_channels_of_one_topic_are_not_mixed_in_a_block(tmp_path: Path) -> None:
    """Every 50th command and state on a second channel of its topic, whose definition reads
    the same bytes as other fields: a run holding both is decoded one by one."""
    path = tmp_path / "log.mcap"
    write_unchunked(path, messages(1700, {}, stamped=False), swapped=50)
    one_by_one, in_blocks, _ = read_both(path)
    assert in_blocks == one_by_one
    commands = one_by_one[0]  # type: ignore[index]
    # the 50th read as the second definition: linear from the zero angular.x, y, z
    assert struct.unpack("<4d", commands[49])[1:] == (0.0, 0.0, 0.0)
    assert struct.unpack("<4d", commands[48])[1] != 0.0


def test_the_block_waits_for_the_first_message_check() -> None:
    """A checked decoder's block answers only once its first message has been checked
    against the generic decoder, and never when they disagreed."""
    from wmr_limit.io.mcap_ros2 import _checked

    def fast(data: bytes) -> int:
        return data[0]

    def block(payloads: object) -> str:
        return "block"

    agreeing, agreeing_block = _checked(fast, fast, lambda data: True, block)
    assert agreeing_block is not None and agreeing_block([b"\x01"]) is None
    assert agreeing(b"\x01") == 1
    assert agreeing_block([b"\x01"]) == "block"
    differing, differing_block = _checked(fast, lambda data: -1, lambda data: True, block)
    assert differing(b"\x01") == -1
    assert differing_block is not None and differing_block([b"\x01"]) is None
    assert _checked(fast, fast, lambda data: True)[1] is None


def test_two_channels_on_one_topic_and_big_endian_payloads(tmp_path: Path) -> None:
    """Commands over two channels of one topic, some runs of states not little-endian CDR:
    those runs are decoded one by one, with the same result."""
    path = tmp_path / "log.mcap"
    with path.open("wb") as handle:
        writer = Writer(handle, chunk_size=8192, compression=CompressionType.NONE)
        writer.start()
        twist_schema = writer.register_schema(
            "geometry_msgs/msg/Twist", "ros2msg", TWIST_MSGDEF.encode()
        )
        state_schema = writer.register_schema(
            "sensor_msgs/msg/JointState", "ros2msg", JOINT_STATE_MSGDEF.encode()
        )
        first = writer.register_channel("/cmd_vel", "cdr", twist_schema)
        second = writer.register_channel("/cmd_vel", "cdr", twist_schema)
        states = writer.register_channel("/joint_states", "cdr", state_schema)
        for k in range(3000):
            t = 1_000_000_000 + k * 10_000_000
            channel = second if 1200 <= k < 1300 else first
            writer.add_message(
                channel, log_time=t, data=_cdr.encode_twist(0.1 * k, 0.0, 0.0), publish_time=t
            )
            payload = _cdr.encode_joint_state(t, "", list(JOINTS), [0.01 * k] * 8, [0.1] * 8)
            if 2000 <= k < 2010:
                payload = b"\x00\x00" + payload[2:]  # read by the generic decoder, as big endian
            writer.add_message(states, log_time=t, data=payload, publish_time=t)
        writer.finish()
    one_by_one, in_blocks, count = read_both(path)
    assert in_blocks == one_by_one
    assert count > 0


SAMPLE_LOGS = Path(__file__).resolve().parents[2] / "sample_logs"


@pytest.mark.parametrize("name", ["fig9.mcap", "fig9_ros2.mcap", "fig9.csv"])
def test_the_sample_logs_are_read_in_blocks_as_one_by_one(name: str) -> None:
    """The shipped logs (JSON and ROS 2 MCAP; CSV, whose reader has no blocks)."""
    from wmr_limit.robot import paper_robot

    path = SAMPLE_LOGS / name
    robot = paper_robot()
    with open_log(path, robot) as reader:
        blocks = collect_samples(samples_or_blocks(reader), robot, name)
        warnings, start = list(reader.warnings), reader.start_ns
        alone = collect_samples(reader.samples(), robot, name)
        assert (list(reader.warnings), reader.start_ns) == (warnings, start)
    for field in ("command_times", "commands", "state_times", "steer", "drive"):
        assert getattr(blocks, field).tobytes() == getattr(alone, field).tobytes(), field
    assert blocks.warnings == alone.warnings


@pytest.mark.parametrize("container", ["mcap", "sqlite3", "ros1"])
def test_bags_by_rosbags_are_read_in_blocks_as_one_by_one(tmp_path: Path, container: str) -> None:
    """Bags written by rosbags (rosbag2 MCAP, sqlite3, ROS 1: no block decoder for ROS 1's
    wire format), long enough for blocks, NaN in some wheel values."""
    from rosbag_helpers import recording, write_bag

    path = write_bag(tmp_path / f"bag_{container}", container, recording(1500))  # type: ignore[arg-type]
    one_by_one, in_blocks, count = read_both(path)
    assert in_blocks == one_by_one
    assert (count > 0) == (container != "ros1")


def write_payloads(
    path: Path,
    records: Iterable[tuple[str, bytes, int]],
    *,
    chunk_size: int = 0,
    compression: CompressionType = CompressionType.NONE,
) -> None:
    """(topic, payload, log time ns) as Twist and JointState channels; unchunked unless
    ``chunk_size``."""
    with path.open("wb") as handle:
        writer = Writer(
            handle,
            use_chunking=bool(chunk_size),
            chunk_size=chunk_size or 1024,
            compression=compression,
        )
        writer.start()
        channels = {}
        for topic, name, text in (
            ("/cmd_vel", "geometry_msgs/msg/Twist", TWIST_MSGDEF),
            ("/joint_states", "sensor_msgs/msg/JointState", JOINT_STATE_MSGDEF),
        ):
            schema = writer.register_schema(name, "ros2msg", text.encode())
            channels[topic] = writer.register_channel(topic, "cdr", schema)
        for topic, payload, stamp in records:
            writer.add_message(channels[topic], log_time=stamp, data=payload, publish_time=stamp)
        writer.finish()


@pytest.mark.parametrize("every", [600, 1])
def test_empty_payloads_are_skipped_as_one_by_one(tmp_path: Path, every: int) -> None:
    """A command with an empty payload, alone in its run (commands every 6 s) or in a run of
    them (every command from tick 700 to 1500 empty): skipped and counted, as one by one
    (a block decoder given payloads too short for the CDR header answers None)."""

    def records() -> Iterator[tuple[str, bytes, int]]:
        for k in range(3000):
            t = 1_000_000_000 + k * 10_000_000
            if k % every == 0:
                empty = k == 1200 if every > 1 else 700 <= k < 1500
                yield "/cmd_vel", b"" if empty else _cdr.encode_twist(0.2, 0.0, 0.1), t
            yield "/joint_states", _cdr.encode_joint_state(t, "", JOINTS, [0.1] * 8, [0.2] * 8), t

    path = tmp_path / "log.mcap"
    write_payloads(path, records())
    one_by_one, in_blocks, count = read_both(path)
    assert in_blocks == one_by_one
    assert "cannot decode" in one_by_one[2][0]  # type: ignore[index]
    assert count > 0
    assert _cdr.twist_block([b""]) is None
    assert _cdr.twist_stamped_block([b"", b""]) is None


@pytest.mark.parametrize("nth", [2, 10, 14, 18])
def test_the_first_error_is_the_one_in_file_order(tmp_path: Path, nth: int) -> None:
    """A message that stops the reading (the names check, at the 100th state) and a chunk
    that stops the scan (an unknown compression) in one run: the error raised is the one
    first in the file, as one by one (the scan reads a run ahead)."""
    names = list(JOINTS[:-1])  # one drive joint missing from every state

    def records() -> Iterator[tuple[str, bytes, int]]:
        for k in range(600):
            t = 1_000_000_000 + k * 10_000_000
            yield "/cmd_vel", _cdr.encode_twist(0.25, 0.0, float(k)), t
            yield "/joint_states", _cdr.encode_joint_state(t, "", names, [0.1] * 7, [0.2] * 7), t

    path = tmp_path / "log.mcap"
    write_payloads(path, records(), chunk_size=4096, compression=CompressionType.LZ4)
    raw = bytearray(path.read_bytes())
    at = -1
    for _ in range(nth):
        at = raw.index(b"\x03\x00\x00\x00lz4", at + 1)
    raw[at + 6] = ord("X")
    path.write_bytes(bytes(raw))
    one_by_one, in_blocks, _ = read_both(path)
    assert in_blocks == one_by_one
    assert one_by_one[0] == "error"  # type: ignore[index]
    if nth != 10:  # (chunk 10 holds about the 100th state)
        expected = "compression 'lzX'" if nth == 2 else "no joints"
        assert expected in one_by_one[1]  # type: ignore[index]
