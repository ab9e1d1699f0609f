"""The ROS 1 struct decoders (io/_ros1.py) agree with rosbags' deserialize_ros1, and are used
only for the standard layouts."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from rosbags.typesys import Stores, get_typestore

from wmr_limit.io import _ros1

TS = get_typestore(Stores.ROS1_NOETIC)
JS, TW = "sensor_msgs/msg/JointState", "geometry_msgs/msg/Twist"
TWS = "geometry_msgs/msg/TwistStamped"
floats = st.floats(allow_nan=True, allow_infinity=True, width=64)
names = st.text(st.characters(codec="utf-8"), max_size=12)


def header(frame: str, seq: int) -> object:
    return TS.types["std_msgs/msg/Header"](
        seq=seq, stamp=TS.types["builtin_interfaces/msg/Time"](sec=3, nanosec=7), frame_id=frame
    )


def same(a: float, b: float) -> bool:
    return a == b or (math.isnan(a) and math.isnan(b))


@given(frame=names, joint_names=st.lists(names, max_size=6), data=st.data())
def test_joint_state(frame: str, joint_names: list[str], data: st.DataObject) -> None:
    n = len(joint_names)
    position = data.draw(st.one_of(st.just([]), st.lists(floats, min_size=n, max_size=n)))
    velocity = data.draw(st.one_of(st.just([]), st.lists(floats, min_size=n, max_size=n)))
    effort = data.draw(st.lists(floats, max_size=3))
    message = TS.types[JS](
        header=header(frame, 11),
        name=joint_names,
        position=np.array(position, dtype=np.float64),
        velocity=np.array(velocity, dtype=np.float64),
        effort=np.array(effort, dtype=np.float64),
    )
    raw = bytes(TS.serialize_ros1(message, JS))
    got_names, got_position, got_velocity = _ros1.joint_state(raw)
    reference = TS.deserialize_ros1(raw, JS)
    assert list(got_names) == list(reference.name) == joint_names  # type: ignore[attr-defined]
    assert len(got_position) == len(position)
    assert all(same(a, b) for a, b in zip(got_position, reference.position, strict=True))  # type: ignore[attr-defined]
    assert all(same(a, b) for a, b in zip(got_velocity, reference.velocity, strict=True))  # type: ignore[attr-defined]
    with pytest.raises((ValueError, struct.error)):  # cut short
        _ros1.joint_state(raw[:-1])
    with pytest.raises(ValueError, match="length does not match"):
        _ros1.joint_state(raw + b"\x00")


@given(frame=names, values=st.lists(floats, min_size=6, max_size=6))
def test_twist_stamped_and_twist(frame: str, values: list[float]) -> None:
    vector = TS.types["geometry_msgs/msg/Vector3"]
    body = TS.types[TW](linear=vector(*values[:3]), angular=vector(*values[3:]))
    expected = (values[0], values[1], values[5])
    raw = bytes(TS.serialize_ros1(body, TW))
    assert all(same(a, b) for a, b in zip(_ros1.twist(raw), expected, strict=True))
    stamped = bytes(TS.serialize_ros1(TS.types[TWS](header=header(frame, 2), twist=body), TWS))
    assert all(same(a, b) for a, b in zip(_ros1.twist_stamped(stamped), expected, strict=True))
    with pytest.raises(ValueError):
        _ros1.twist(raw + b"\x00")
    with pytest.raises(ValueError):
        _ros1.twist_stamped(stamped[:-1])


@pytest.mark.parametrize(
    ("type_name", "line", "changed"),
    [
        (JS, "float64[] position", "float32[] position"),
        (JS, "uint32 seq", "uint64 seq"),
        (JS, "string[] name", "string[] name\nuint8 extra"),
        (TW, "float64 x", "float32 x"),
        (TWS, "time stamp", "duration stamp"),
    ],
)
def test_the_standard_layouts_are_recognised(type_name: str, line: str, changed: str) -> None:
    text = TS.generate_msgdef(type_name)[0]
    assert _ros1.standard_layout(type_name, text)
    assert line in text
    assert not _ros1.standard_layout(type_name, text.replace(line, changed))
    assert not _ros1.standard_layout("std_msgs/msg/String", text)


def test_a_real_bag_definition_with_comments_is_standard() -> None:
    """The text 'rosbag record' stores: comments, blank lines, constants."""
    text = (
        "# This is a message that holds data to describe the state of a set of torque"
        " controlled joints.\n\nHeader header\n\nstring[] name\nfloat64[] position\n"
        "float64[] velocity\nfloat64[] effort\n\n" + "=" * 80 + "\nMSG: std_msgs/Header\n"
        "# Standard metadata for higher-level stamped data types.\nuint32 seq\n#Two-integer"
        " timestamp\ntime stamp\n#Frame this data is associated with\nstring frame_id\n"
    )
    assert _ros1.standard_layout(JS, text)
