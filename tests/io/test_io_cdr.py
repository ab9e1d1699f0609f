"""The struct CDR decoders agree with mcap_ros2's decoder on messages rosbags serialises."""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np
from hypothesis import given
from hypothesis import strategies as st
from iohelpers import JOINT_STATE_DEF, JOINTS, ROBOT, TWIST_DEF
from mcap.records import Schema
from mcap_ros2.decoder import DecoderFactory
from rosbags.typesys import Stores, get_typestore

from wmr_limit.io import _cdr
from wmr_limit.io._msgdefs import JOINT_STATE_MSGDEF, TWIST_MSGDEF, TWIST_STAMPED_MSGDEF
from wmr_limit.io.base import CommandSample, WheelSample

TS = get_typestore(Stores.ROS2_HUMBLE)
FACTORY = DecoderFactory()
_ids = iter(range(1, 1000))


def generic(type_name: str) -> object:
    msgdef = TS.generate_msgdef(type_name, ros_version=2)[0]
    schema = Schema(id=next(_ids), name=type_name, encoding="ros2msg", data=msgdef.encode())
    decoder = FACTORY.decoder_for("cdr", schema)
    assert decoder is not None
    return decoder


JS, TWS = "sensor_msgs/msg/JointState", "geometry_msgs/msg/TwistStamped"
DECODE_JS = generic(JS)
DECODE_TWS = generic(TWS)
floats = st.floats(allow_nan=True, allow_infinity=True, width=64)
names = st.text(st.characters(codec="utf-8", exclude_characters="\x00"), max_size=12)


def header(frame: str, sec: int) -> object:
    return TS.types["std_msgs/msg/Header"](
        stamp=TS.types["builtin_interfaces/msg/Time"](sec=sec, nanosec=7), frame_id=frame
    )


def same(a: float, b: float) -> bool:
    return a == b or (math.isnan(a) and math.isnan(b))


@given(
    frame=names,
    joint_names=st.lists(names, max_size=6),
    data=st.data(),
)
def test_joint_state(frame: str, joint_names: list[str], data: st.DataObject) -> None:
    n = len(joint_names)
    position = data.draw(st.one_of(st.just([]), st.lists(floats, min_size=n, max_size=n)))
    velocity = data.draw(st.one_of(st.just([]), st.lists(floats, min_size=n, max_size=n)))
    effort = data.draw(st.lists(floats, max_size=3))
    message = TS.types[JS](
        header=header(frame, 3),
        name=joint_names,
        position=np.array(position, dtype=np.float64),
        velocity=np.array(velocity, dtype=np.float64),
        effort=np.array(effort, dtype=np.float64),
    )
    raw = bytes(TS.serialize_cdr(message, JS, little_endian=True))
    assert raw[:2] == _cdr.LITTLE_ENDIAN_CDR
    got_names, got_position, got_velocity = _cdr.joint_state(raw)
    reference = DECODE_JS(raw)  # type: ignore[operator]
    assert list(got_names) == list(reference.name) == joint_names
    assert len(got_position) == len(reference.position) == len(position)
    assert all(same(a, b) for a, b in zip(got_position, reference.position, strict=True))
    assert all(same(a, b) for a, b in zip(got_velocity, reference.velocity, strict=True))


@given(frame=names, values=st.lists(floats, min_size=6, max_size=6))
def test_twist_stamped_and_twist(frame: str, values: list[float]) -> None:
    vector = TS.types["geometry_msgs/msg/Vector3"]
    body = TS.types["geometry_msgs/msg/Twist"](
        linear=vector(x=values[0], y=values[1], z=values[2]),
        angular=vector(x=values[3], y=values[4], z=values[5]),
    )
    stamped = TS.types[TWS](header=header(frame, -2), twist=body)
    raw = bytes(TS.serialize_cdr(stamped, TWS, little_endian=True))
    reference = DECODE_TWS(raw).twist  # type: ignore[operator]
    expected = (reference.linear.x, reference.linear.y, reference.angular.z)
    got = _cdr.twist_stamped(raw)
    assert all(same(a, b) for a, b in zip(got, expected, strict=True))
    plain = bytes(TS.serialize_cdr(body, "geometry_msgs/msg/Twist", little_endian=True))
    assert all(same(a, b) for a, b in zip(_cdr.twist(plain), expected, strict=True))


def test_standard_layout() -> None:
    for name in ("geometry_msgs/msg/Twist", TWS, JS):
        assert _cdr.standard_layout(name, TS.generate_msgdef(name, ros_version=2)[0])
    assert _cdr.standard_layout("geometry_msgs/msg/Twist", TWIST_MSGDEF)
    assert _cdr.standard_layout("geometry_msgs/msg/Twist", TWIST_DEF)
    assert _cdr.standard_layout(TWS, TWIST_STAMPED_MSGDEF)
    assert _cdr.standard_layout(JS, JOINT_STATE_MSGDEF)
    assert _cdr.standard_layout(JS, JOINT_STATE_DEF)
    commented = "# a comment\n" + JOINT_STATE_MSGDEF.replace(
        "string[] name\n", "string[] name  # joint names\nuint8 KIND=3\n"
    )
    assert _cdr.standard_layout(JS, commented)
    # Any change of layout sends the message to the generic decoder.
    assert not _cdr.standard_layout(
        JS, JOINT_STATE_MSGDEF.replace("float64[] velocity", "float32[] velocity")
    )
    assert not _cdr.standard_layout(
        JS, JOINT_STATE_MSGDEF.replace("string frame_id", "string frame")
    )
    assert not _cdr.standard_layout(
        "geometry_msgs/msg/Twist", TWIST_MSGDEF.replace("float64 z", "float64 z\nfloat64 w")
    )
    assert not _cdr.standard_layout("geometry_msgs/msg/Pose", TWIST_MSGDEF)


def test_reader_falls_back_for_big_endian_payloads(tmp_path: Path) -> None:
    from mcap.writer import Writer

    from wmr_limit.io.detect import open_log

    vector = TS.types["geometry_msgs/msg/Vector3"]
    path = tmp_path / "be.mcap"
    joints = list(JOINTS)
    with path.open("wb") as handle:
        writer = Writer(handle)
        writer.start(profile="ros2")
        ids = {}
        for topic, type_name in (("/cmd_vel", TWS), ("/joint_states", JS)):
            msgdef = TS.generate_msgdef(type_name, ros_version=2)[0].encode()
            schema = writer.register_schema(type_name, "ros2msg", msgdef)
            ids[topic] = writer.register_channel(topic, "cdr", schema)
        for k in range(3):
            body = TS.types["geometry_msgs/msg/Twist"](
                linear=vector(x=1.0 + k, y=-0.5, z=0.0), angular=vector(x=0.0, y=0.0, z=0.25)
            )
            for topic, message, type_name in (
                ("/cmd_vel", TS.types[TWS](header=header("odom", k), twist=body), TWS),
                (
                    "/joint_states",
                    TS.types[JS](
                        header=header("", k),
                        name=joints,
                        position=np.arange(8, dtype=np.float64) + k,
                        velocity=-np.arange(8, dtype=np.float64),
                        effort=np.array([], dtype=np.float64),
                    ),
                    JS,
                ),
            ):
                raw = bytes(TS.serialize_cdr(message, type_name, little_endian=k != 1))
                writer.add_message(ids[topic], log_time=k * 1000, data=raw, publish_time=0)
        writer.finish()
    with open_log(path, ROBOT) as reader:
        samples = list(reader.samples())
    assert [s.t for s in samples] == [0.0, 0.0, 1e-6, 1e-6, 2e-6, 2e-6]
    for k in range(3):
        command, state = samples[2 * k], samples[2 * k + 1]
        assert command == CommandSample(k * 1e-6, 1.0 + k, -0.5, 0.25)
        assert state == WheelSample(
            k * 1e-6, tuple(float(i + k) for i in range(4)), (-4.0, -5.0, -6.0, -7.0)
        )


def joint_state_bytes(
    frame: str, joint_names: list[str], counts: tuple[int, int, int], values: list[float]
) -> bytes:
    arrays = [np.array(values[:count], dtype=np.float64) for count in counts]
    message = TS.types[JS](
        header=header(frame, 3),
        name=joint_names,
        position=arrays[0],
        velocity=arrays[1],
        effort=arrays[2],
    )
    return bytes(TS.serialize_cdr(message, JS, little_endian=True))


def decoded(decode: object, raw: bytes) -> object:
    """What ``decode`` gives for ``raw``, NaN made comparable; or the kind of error it raises."""
    try:
        names, position, velocity = decode(raw)  # type: ignore[operator]
    except Exception as err:  # corrupt bytes: joint_state's own errors, compared by kind
        return type(err)
    return names, [repr(x) for x in position], [repr(x) for x in velocity]


layouts = st.tuples(
    st.sampled_from(["", "base_link", "é"]),
    st.lists(st.sampled_from(["a", "bb", "ccc", ""]), max_size=4),
    st.tuples(*[st.integers(0, 4)] * 3),
)


@given(
    pool=st.lists(layouts, min_size=1, max_size=3),
    stream=st.lists(
        st.tuples(st.integers(0, 2), st.lists(floats, min_size=4, max_size=4), st.integers(-1, 60)),
        max_size=12,
    ),
)
def test_joint_state_decoder_is_joint_state(
    pool: list[tuple[str, list[str], tuple[int, int, int]]],
    stream: list[tuple[int, list[float], int]],
) -> None:
    """The layout-keeping decoder of one channel gives what joint_state gives, message by
    message, on streams that repeat, change and truncate layouts (-1: the whole message)."""
    decoder = _cdr.JointStateDecoder()
    for choice, values, cut in stream:
        frame, joint_names, counts = pool[choice % len(pool)]
        raw = joint_state_bytes(frame, joint_names, counts, values)
        if cut >= 0:
            raw = raw[:cut]
        assert decoded(decoder, raw) == decoded(_cdr.joint_state, raw)


def test_joint_state_decoder_tells_layouts_of_one_size_apart() -> None:
    """Messages of one size whose array lengths differ (e.g. four positions and no velocities,
    then none and four): each read as what it is, in any order."""
    names4 = ["a", "b", "c", "d"]
    values = [1.0, 2.0, 3.0, 4.0]
    by_size: dict[int, list[tuple[int, int, int]]] = {}
    for counts in itertools.product(range(5), repeat=3):
        raw = joint_state_bytes("", names4, counts, values)
        by_size.setdefault(len(raw), []).append(counts)
    groups = [group for group in by_size.values() if len({c[:2] for c in group}) > 1]
    assert any(len({c[0] for c in group}) > 1 for group in groups)  # the head tells them apart
    assert any(len({c[1] for c in group if c[0] == 4}) > 1 for group in groups)  # the count
    decoder = _cdr.JointStateDecoder()
    for group in groups:
        for counts in [*group, *reversed(group), *group]:
            raw = joint_state_bytes("", names4, counts, values)
            position, velocity = (tuple(values[:n]) for n in counts[:2])
            assert decoder(raw) == _cdr.joint_state(raw) == (tuple(names4), position, velocity)
