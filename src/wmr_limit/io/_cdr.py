"""CDR encoding and fast decoding of the three standard messages wmr-limit reads and writes
(private).

Encoding (:func:`encode_twist`, :func:`encode_twist_stamped`, :func:`encode_joint_state`)
writes plain little-endian CDR (encapsulation ``00 01 00 00``), byte for byte what ROS 2's
rmw and ``mcap_ros2``'s writer produce for the same values (tests/io checks both, and that
``mcap_ros2``'s decoder and rosbags read them back).  The writers use these rather than a
dynamic encoder: one :mod:`struct` call per message instead of several Python calls per
field, and no dependence on another package's internals.

Decoding: ``mcap_ros2``'s generic decoder builds an object per nested message and reads every
number through several Python calls (about 60 us for an 8-joint JointState); with it the ROS 2
path of a replay falls below 10,000 ticks/s.  These decoders read the fields that matter with
:mod:`struct` in one pass (a few us).  They are used only when

* the channel's schema text has exactly the standard fields of ``geometry_msgs/msg/Twist``,
  ``geometry_msgs/msg/TwistStamped`` or ``sensor_msgs/msg/JointState`` (comments, constants
  and default values aside; see :func:`standard_layout`), and
* the payload is plain little-endian CDR (encapsulation ``00 01``), as every ROS 2 rmw on
  a little-endian machine writes;

anything else goes to ``mcap_ros2``.  The reader also checks each channel's first message
against ``mcap_ros2`` and keeps the generic decoder if they disagree.

Layout: CDR aligns each primitive to its size, counted from the byte after the 4-byte
encapsulation header; strings are a uint32 length (including the NUL) and the bytes;
sequences a uint32 count and the elements (no alignment for an empty one, as ``mcap_ros2``
reads and writes it).
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from numpy.typing import NDArray

from wmr_limit.io.base import FloatArray

__all__ = [
    "LITTLE_ENDIAN_CDR",
    "JointStateBlock",
    "JointStateDecoder",
    "encode_joint_state",
    "encode_twist",
    "encode_twist_stamped",
    "encode_twists",
    "joint_state",
    "msgdef_sections",
    "standard_layout",
    "twist",
    "twist_block",
    "twist_stamped",
    "twist_stamped_block",
]

#: (names, position (messages, positions), velocity (messages, velocities)) of messages of
#: one layout
JointStateBlock = tuple[tuple[str, ...], FloatArray, FloatArray]

LITTLE_ENDIAN_CDR = b"\x00\x01"
#: The encapsulation header of what we write: plain CDR, little endian, no options.
_ENCAPSULATION = LITTLE_ENDIAN_CDR + b"\x00\x00"
_NANOSECONDS = 1_000_000_000

_U32 = struct.Struct("<I")
_TWIST = struct.Struct("<6d")  # linear x y z, angular x y z
_STAMP_AND_FRAME = struct.Struct("<iII")  # sec, nanosec, frame_id length
_SEC_NANOSEC = struct.Struct("<iI")  # builtin_interfaces/Time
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
    sections = msgdef_sections(msgdef)
    if sections is None:
        return False
    for name, fields in expected.items():
        found = sections.get(name)
        if found is None and name == "Time":
            continue
        if found != fields:
            return False
    return True


def msgdef_sections(msgdef: str) -> dict[str, list[tuple[str, str]]] | None:
    """Section (short type name, "" for the main one) -> [(short field type, field name)] of
    a concatenated message definition (ROS 2 ``ros2msg`` or a ROS 1 bag's); None when a line
    is not ``type name``."""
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


# -- many messages at once ----------------------------------------------------------------------
#
# The block decoders read the payloads of a run of messages (of one channel) as the rows of one
# array, and give the same floats as the one-message decoders, bit for bit, or None when any
# payload differs in size or form (the caller then decodes them one by one).


_ENCAPSULATION_HEAD = np.frombuffer(LITTLE_ENDIAN_CDR, dtype=np.uint8)


def _rows(payloads: Sequence[bytes]) -> tuple[bytes, NDArray[np.uint8]] | None:
    """(the payloads joined, as rows of uint8) when all have one size and are little-endian
    CDR; None otherwise."""
    if not payloads or len(payloads[0]) < len(_ENCAPSULATION) or len(set(map(len, payloads))) != 1:
        return None
    joined = b"".join(payloads)
    rows = np.frombuffer(joined, dtype=np.uint8).reshape(len(payloads), len(payloads[0]))
    if not (rows[:, :2] == _ENCAPSULATION_HEAD).all():
        return None
    return joined, rows


def _floats(joined: bytes, rows: int, size: int, at: int, count: int) -> FloatArray:
    """``count`` little-endian float64 at byte ``at`` of each of ``rows`` payloads of ``size``
    bytes (a view of ``joined``; it may be unaligned)."""
    if not count:
        return np.empty((rows, 0))
    view: FloatArray = np.ndarray(
        (rows, count), dtype="<f8", buffer=joined, offset=at, strides=(size, 8)
    )
    return view


def twist_block(payloads: Sequence[bytes]) -> FloatArray | None:
    """(messages, 3): :func:`twist` of each payload, or None (see above)."""
    found = _rows(payloads)
    if found is None or found[1].shape[1] < _ORIGIN + _TWIST.size:
        return None
    joined, rows = found
    return _floats(joined, rows.shape[0], rows.shape[1], _ORIGIN, 6)[:, [0, 1, 5]]


def twist_stamped_block(payloads: Sequence[bytes]) -> FloatArray | None:
    """(messages, 3): :func:`twist_stamped` of each payload, or None (see above; the frame
    ids must have one length)."""
    found = _rows(payloads)
    if found is None or found[1].shape[1] < _ORIGIN + _STAMP_AND_FRAME.size:
        return None
    joined, rows = found
    length_at = _FRAME_LENGTH_AT
    if not (rows[:, length_at : length_at + 4] == rows[0, length_at : length_at + 4]).all():
        return None
    length = _U32.unpack_from(joined, length_at)[0]
    position = _ORIGIN + _STAMP_AND_FRAME.size + length
    position += -(position - _ORIGIN) % 8
    if rows.shape[1] < position + _TWIST.size:
        return None
    return _floats(joined, rows.shape[0], rows.shape[1], position, 6)[:, [0, 1, 5]]


def joint_state(
    data: bytes,
) -> tuple[tuple[str, ...], tuple[float, ...], tuple[float, ...]]:
    """(name, position, velocity) of a little-endian CDR JointState (effort is not read)."""
    layout = _joint_state_layout(data)
    return layout.names, *layout.arrays(data)


class JointStateDecoder:
    """:func:`joint_state` for the messages of one channel, faster where they repeat a layout.

    A JointState stream usually sends the same joints in every message: the same frame id,
    names and array lengths, so the same bytes up to the position values and the floats at
    the same offsets.  The decoder keeps the layout of the last message it parsed; a message
    of the same size whose bytes agree from the frame id's length up to the position count,
    and whose velocity count agrees, has that layout, and its floats are read by one
    ``struct`` call.  Anything else is parsed by :func:`joint_state` (and its layout kept).
    tests/io/test_io_cdr.py holds it against :func:`joint_state` on random streams.
    """

    __slots__ = ("_head", "_layout", "_size")

    def __init__(self) -> None:
        self._layout: _JointStateLayout | None = None
        self._head = b""
        self._size = -1

    def __call__(self, data: bytes) -> tuple[tuple[str, ...], tuple[float, ...], tuple[float, ...]]:
        layout = self._layout
        if (
            layout is not None
            and len(data) == self._size
            and data[_FRAME_LENGTH_AT : layout.head_end] == self._head
            and _U32.unpack_from(data, layout.velocity_count_at)[0] == layout.velocity_count
        ):
            return layout.names, *layout.arrays(data)
        layout = _joint_state_layout(data)
        self._layout = layout
        self._head = data[_FRAME_LENGTH_AT : layout.head_end]
        self._size = len(data)
        return layout.names, *layout.arrays(data)

    def block(self, payloads: Sequence[bytes]) -> JointStateBlock | None:
        """What calls for each payload would return, as arrays, when every one has the
        layout of the message parsed last (None otherwise, and nothing changes): the names,
        and the positions and velocities as ``(messages, count)`` arrays (views of the joined
        payloads)."""
        layout = self._layout
        if layout is None or len(payloads[0]) != self._size:
            return None
        found = _rows(payloads)
        if found is None:
            return None
        joined, rows = found
        head = np.frombuffer(self._head, dtype=np.uint8)
        count_at = layout.velocity_count_at
        count = np.frombuffer(_U32.pack(layout.velocity_count), dtype=np.uint8)
        if not (
            (rows[:, _FRAME_LENGTH_AT : layout.head_end] == head).all()
            and (rows[:, count_at : count_at + 4] == count).all()
        ):
            return None
        size = rows.shape[1]
        messages = rows.shape[0]
        return (
            layout.names,
            _floats(joined, messages, size, layout.position_at, layout.position_count),
            _floats(joined, messages, size, layout.velocity_at, layout.velocity_count),
        )


_FRAME_LENGTH_AT = _ORIGIN + _SEC_NANOSEC.size


@dataclass(frozen=True, slots=True)
class _JointStateLayout:
    """Where one JointState message keeps its values (byte offsets from the payload's start).

    ``head_end`` is the end of the position count: the bytes before it (from the frame id's
    length) fix the names and every offset below.
    """

    names: tuple[str, ...]
    head_end: int
    position_at: int
    position_count: int
    velocity_count_at: int
    velocity_at: int
    velocity_count: int
    values: (
        struct.Struct
    )  # positions, the bytes between, velocities; from position_at or velocity_at

    def arrays(self, data: bytes) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """(position, velocity) of a message of this layout."""
        split = self.position_count
        if split and self.velocity_count:
            values = self.values.unpack_from(data, self.position_at)
            return values[:split], values[split:]
        if split:
            return self.values.unpack_from(data, self.position_at), ()
        if self.velocity_count:
            return (), self.values.unpack_from(data, self.velocity_at)
        return (), ()


def _joint_state_layout(data: bytes) -> _JointStateLayout:
    """Parse a little-endian CDR JointState up to its velocities (struct.error or ValueError
    for bytes that are not one)."""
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
    counts: list[int] = []
    count_offsets: list[int] = []
    value_offsets: list[int] = []
    for _ in range(2):
        position += -(position - _ORIGIN) % 4
        count_offsets.append(position)
        (count,) = u32(data, position)
        counts.append(count)
        position += 4
        if count:
            position += -(position - _ORIGIN) % 8
        value_offsets.append(position)
        position += 8 * count
    (position_count, velocity_count), (position_at, velocity_at) = counts, value_offsets
    if len(data) < position:
        raise struct.error(f"a JointState of {len(data)} bytes ends inside its arrays")
    if position_count and velocity_count:
        gap = velocity_at - (position_at + 8 * position_count)
        values = struct.Struct(f"<{position_count}d{gap}x{velocity_count}d")
    else:
        values = struct.Struct(f"<{position_count or velocity_count}d")
    return _JointStateLayout(
        tuple(names),
        count_offsets[0] + 4,
        position_at,
        position_count,
        count_offsets[1],
        velocity_at,
        velocity_count,
        values,
    )


# -- encoding ---------------------------------------------------------------------------------


def encode_twist(vx: float, vy: float, omega: float) -> bytes:
    """A ``geometry_msgs/msg/Twist`` of a planar command: linear (vx, vy, 0) m/s, angular
    (0, 0, omega) rad/s."""
    return _ENCAPSULATION + _TWIST.pack(vx, vy, 0.0, 0.0, 0.0, omega)


def encode_twists(commands: npt.NDArray[np.float64]) -> list[bytes]:
    """:func:`encode_twist` of each row (vx, vy, omega) of ``commands``, all built at once
    (the same bytes: the doubles are copied, never converted)."""
    rows = len(commands)
    size = len(_ENCAPSULATION) + _TWIST.size
    values = np.zeros((rows, 6), dtype="<f8")
    values[:, [0, 1, 5]] = commands
    packed = np.empty((rows, size), dtype=np.uint8)
    packed[:, : len(_ENCAPSULATION)] = np.frombuffer(_ENCAPSULATION, dtype=np.uint8)
    packed[:, len(_ENCAPSULATION) :] = values.view(np.uint8).reshape(rows, _TWIST.size)
    data = packed.tobytes()
    return [data[start : start + size] for start in range(0, len(data), size)]


def encode_twist_stamped(stamp: int, frame_id: str, vx: float, vy: float, omega: float) -> bytes:
    """A ``geometry_msgs/msg/TwistStamped``: header (``stamp`` in ns, ``frame_id``) and the
    planar twist of :func:`encode_twist`.

    Raises:
        struct.error: the stamp's seconds do not fit ``builtin_interfaces/Time.sec`` (int32).
    """
    frame = frame_id.encode("utf-8") + b"\x00"
    head = _STAMP_AND_FRAME.pack(stamp // _NANOSECONDS, stamp % _NANOSECONDS, len(frame)) + frame
    padding = b"\x00" * (-len(head) % 8)
    return _ENCAPSULATION + head + padding + _TWIST.pack(vx, vy, 0.0, 0.0, 0.0, omega)


def encode_joint_state(
    stamp: int,
    frame_id: str,
    name: Sequence[str],
    position: Sequence[float],
    velocity: Sequence[float],
    effort: Sequence[float] = (),
) -> bytes:
    """A ``sensor_msgs/msg/JointState``: header (``stamp`` in ns, ``frame_id``), joint names,
    positions (rad or m), velocities (rad/s or m/s) and efforts (N m or N), as given.

    Raises:
        struct.error: the stamp's seconds do not fit int32.
    """
    out = _CdrWriter()
    out.time(stamp)
    out.string(frame_id)
    out.strings(name)
    out.float64s(position)
    out.float64s(velocity)
    out.float64s(effort)
    return out.getvalue()


class _CdrWriter:
    """A little-endian CDR payload being built, aligned as :mod:`mcap_ros2` and rmw align."""

    __slots__ = ("_parts", "_size")

    def __init__(self) -> None:
        self._parts: list[bytes] = [_ENCAPSULATION]
        self._size = 0  # bytes after the encapsulation header, which alignment counts from

    def _put(self, data: bytes, alignment: int) -> None:
        padding = -self._size % alignment
        if padding:
            self._parts.append(b"\x00" * padding)
        self._parts.append(data)
        self._size += padding + len(data)

    def time(self, stamp: int) -> None:
        """``builtin_interfaces/Time`` (int32 sec, uint32 nanosec) of ``stamp`` ns."""
        self._put(_SEC_NANOSEC.pack(stamp // _NANOSECONDS, stamp % _NANOSECONDS), 4)

    def string(self, text: str) -> None:
        data = text.encode("utf-8") + b"\x00"
        self._put(_U32.pack(len(data)), 4)
        self._put(data, 1)

    def strings(self, texts: Sequence[str]) -> None:
        self._put(_U32.pack(len(texts)), 4)
        for text in texts:
            self.string(text)

    def float64s(self, values: Sequence[float]) -> None:
        self._put(_U32.pack(len(values)), 4)
        if values:
            self._put(struct.pack(f"<{len(values)}d", *values), 8)

    def getvalue(self) -> bytes:
        return b"".join(self._parts)
