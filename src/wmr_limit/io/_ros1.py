"""Fast decoding of the three standard messages in ROS 1 serialization (private).

ROS 1 writes every field little-endian, without alignment or an encapsulation header:
strings and arrays are a uint32 count and the bytes or elements (strings without a NUL);
``std_msgs/Header`` is ``uint32 seq``, ``time stamp`` (uint32 secs, uint32 nsecs) and
``string frame_id``.  As with :mod:`wmr_limit.io._cdr`, these struct decoders are used only
when the bag's definition of the type has exactly the standard fields
(:func:`standard_layout`), and the reader checks each connection's first message against the
generic decoder (rosbags' ``deserialize_ros1``) before it relies on them.
"""

from __future__ import annotations

import struct

from wmr_limit.io._cdr import msgdef_sections

__all__ = ["joint_state", "standard_layout", "twist", "twist_stamped"]

_U32 = struct.Struct("<I")
_TWIST = struct.Struct("<6d")  # linear x y z, angular x y z
_HEADER = struct.Struct("<IIII")  # seq, secs, nsecs, frame_id length

_VECTOR3 = [("float64", "x"), ("float64", "y"), ("float64", "z")]
_HEADER_FIELDS = [("uint32", "seq"), ("time", "stamp"), ("string", "frame_id")]
_TWIST_FIELDS = [("Vector3", "linear"), ("Vector3", "angular")]
_LAYOUTS: dict[str, dict[str, list[tuple[str, str]]]] = {
    "geometry_msgs/msg/Twist": {"": _TWIST_FIELDS, "Vector3": _VECTOR3},
    "geometry_msgs/msg/TwistStamped": {
        "": [("Header", "header"), ("Twist", "twist")],
        "Header": _HEADER_FIELDS,
        "Twist": _TWIST_FIELDS,
        "Vector3": _VECTOR3,
    },
    "sensor_msgs/msg/JointState": {
        "": [
            ("Header", "header"),
            ("string[]", "name"),
            ("float64[]", "position"),
            ("float64[]", "velocity"),
            ("float64[]", "effort"),
        ],
        "Header": _HEADER_FIELDS,
    },
}


def standard_layout(type_name: str, msgdef: str) -> bool:
    """Whether ``msgdef`` (a ROS 1 bag's concatenated message definition) has the standard
    fields of ``type_name`` (a ROS 2 style name, ``geometry_msgs/msg/Twist``)."""
    expected = _LAYOUTS.get(type_name)
    sections = msgdef_sections(msgdef)
    if expected is None or sections is None:
        return False
    return all(sections.get(name) == fields for name, fields in expected.items())


def twist(data: bytes) -> tuple[float, float, float]:
    """(linear.x, linear.y, angular.z) of a ROS 1 Twist."""
    if len(data) != _TWIST.size:
        raise ValueError(f"a Twist is {_TWIST.size} bytes, this one {len(data)}")
    lx, ly, _, _, _, az = _TWIST.unpack(data)
    return lx, ly, az


def twist_stamped(data: bytes) -> tuple[float, float, float]:
    """(twist.linear.x, twist.linear.y, twist.angular.z) of a ROS 1 TwistStamped."""
    position = _HEADER.size + _HEADER.unpack_from(data, 0)[3]
    if len(data) != position + _TWIST.size:
        raise ValueError("the TwistStamped's length does not match its header")
    lx, ly, _, _, _, az = _TWIST.unpack_from(data, position)
    return lx, ly, az


def joint_state(
    data: bytes,
) -> tuple[tuple[str, ...], tuple[float, ...], tuple[float, ...]]:
    """(name, position, velocity) of a ROS 1 JointState (effort is skipped)."""
    u32 = _U32.unpack_from
    position = _HEADER.size + _HEADER.unpack_from(data, 0)[3]
    (count,) = u32(data, position)
    position += 4
    names: list[str] = []
    for _ in range(count):
        (length,) = u32(data, position)
        position += 4
        end = position + length
        if end > len(data):
            raise ValueError("string runs past the end of the message")
        names.append(data[position:end].decode("utf-8"))
        position = end
    arrays: list[tuple[float, ...]] = []
    for _ in range(3):  # position, velocity, effort
        (count,) = u32(data, position)
        position += 4
        arrays.append(struct.unpack_from(f"<{count}d", data, position) if count else ())
        position += 8 * count
    if position != len(data):
        raise ValueError("the JointState's length does not match its arrays")
    return tuple(names), arrays[0], arrays[1]
