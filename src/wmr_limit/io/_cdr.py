"""Fast CDR decoding of the three standard messages the ROS 2 reader needs (private).

``mcap_ros2``'s generic decoder builds an object per nested message and reads every number
through several Python calls (about 60 us for an 8-joint JointState); with it the ROS 2 path
of a replay falls below 10,000 ticks/s.  These decoders read the fields that matter with
:mod:`struct` in one pass (a few us).  They are used only when

* the channel's schema text has exactly the standard fields of ``geometry_msgs/msg/Twist``,
  ``geometry_msgs/msg/TwistStamped`` or ``sensor_msgs/msg/JointState`` (comments, constants
  and default values aside; see :func:`standard_layout`), and
* the payload is plain little-endian CDR (encapsulation ``00 01``), as every ROS 2 rmw on
  a little-endian machine writes;

anything else goes to ``mcap_ros2``.  The reader also checks each channel's first message
against ``mcap_ros2`` and keeps the generic decoder if they disagree.  Layout: CDR aligns
each primitive to its size, counted from the byte after the 4-byte encapsulation header;
strings are a uint32 length (including the NUL) and the bytes; sequences a uint32 count and
the elements (no alignment for an empty one, as ``mcap_ros2`` reads it).
"""

from __future__ import annotations

import struct

__all__ = [
    "LITTLE_ENDIAN_CDR",
    "joint_state",
    "standard_layout",
    "twist",
    "twist_stamped",
]

LITTLE_ENDIAN_CDR = b"\x00\x01"

_U32 = struct.Struct("<I")
_TWIST = struct.Struct("<6d")  # linear x y z, angular x y z
_STAMP_AND_FRAME = struct.Struct("<iII")  # sec, nanosec, frame_id length
_ORIGIN = 4  # alignment is counted from the end of the encapsulation header

_VECTOR3 = [("float64", "x"), ("float64", "y"), ("float64", "z")]
_TIME = [("int32", "sec"), ("uint32", "nanosec")]
_HEADER = [("Time", "stamp"), ("string", "frame_id")]
_TWIST_FIELDS = [("Vector3", "linear"), ("Vector3", "angular")]
_LAYOUTS: dict[str, dict[str, list[tuple[str, str]]]] = {
    "geometry_msgs/msg/Twist": {"": _TWIST_FIELDS, "Vector3": _VECTOR3},
    "geometry_msgs/msg/TwistStamped": {
        "": [("Header", "header"), ("Twist", "twist")],
        "Header": _HEADER,
        "Time": _TIME,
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
        "Header": _HEADER,
        "Time": _TIME,
    },
}


def standard_layout(type_name: str, msgdef: str) -> bool:
    """Whether ``msgdef`` (concatenated ros2msg text) has the standard fields of ``type_name``.

    ``builtin_interfaces/Time`` may be left out of the text (it is built in).
    """
    expected = _LAYOUTS.get(type_name)
    if expected is None:
        return False
    sections = _sections(msgdef)
    if sections is None:
        return False
    for name, fields in expected.items():
        found = sections.get(name)
        if found is None and name == "Time":
            continue
        if found != fields:
            return False
    return True


def _sections(msgdef: str) -> dict[str, list[tuple[str, str]]] | None:
    """Section (short type name, "" for the main one) -> [(short field type, field name)]."""
    sections: dict[str, list[tuple[str, str]]] = {"": []}
    current = ""
    for raw in msgdef.splitlines():
        line = raw.split("#", 1)[0].strip()
        if not line or set(line) == {"="}:
            continue
        if line.startswith("MSG:"):
            current = line[4:].strip().split("/")[-1]
            sections[current] = []
            continue
        if "=" in line:  # a constant: no bytes on the wire
            continue
        parts = line.split()
        if len(parts) < 2:
            return None
        sections[current].append((parts[0].split("/")[-1], parts[1]))
    return sections


def twist(data: bytes) -> tuple[float, float, float]:
    """(linear.x, linear.y, angular.z) of a little-endian CDR Twist."""
    lx, ly, _, _, _, az = _TWIST.unpack_from(data, _ORIGIN)
    return lx, ly, az


def twist_stamped(data: bytes) -> tuple[float, float, float]:
    """(twist.linear.x, twist.linear.y, twist.angular.z) of a little-endian CDR TwistStamped."""
    length = _STAMP_AND_FRAME.unpack_from(data, _ORIGIN)[2]
    position = _ORIGIN + _STAMP_AND_FRAME.size + length
    position += -(position - _ORIGIN) % 8
    lx, ly, _, _, _, az = _TWIST.unpack_from(data, position)
    return lx, ly, az


def joint_state(
    data: bytes,
) -> tuple[tuple[str, ...], tuple[float, ...], tuple[float, ...]]:
    """(name, position, velocity) of a little-endian CDR JointState (effort is not read)."""
    u32 = _U32.unpack_from
    position = _ORIGIN + _STAMP_AND_FRAME.size + _STAMP_AND_FRAME.unpack_from(data, _ORIGIN)[2]
    position += -(position - _ORIGIN) % 4
    (count,) = u32(data, position)
    position += 4
    names: list[str] = []
    for _ in range(count):
        position += -(position - _ORIGIN) % 4
        (length,) = u32(data, position)
        position += 4
        if length > 1:
            end = position + length - 1
            if end > len(data):
                raise ValueError("string runs past the end of the message")
            names.append(data[position:end].decode("utf-8"))
        else:
            names.append("")
        position += length
    arrays: list[tuple[float, ...]] = []
    for _ in range(2):
        position += -(position - _ORIGIN) % 4
        (count,) = u32(data, position)
        position += 4
        if count:
            position += -(position - _ORIGIN) % 8
            arrays.append(struct.unpack_from(f"<{count}d", data, position))
            position += 8 * count
        else:
            arrays.append(())
    return tuple(names), arrays[0], arrays[1]
