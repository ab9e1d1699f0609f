"""The WPILib data log format (``.wpilog``) and WPILib's packed structs (private).

Written from the published specifications, not from WPILib's code:

* *WPILib Data Log File Format Specification, Version 1.0* (allwpilib,
  ``datalog/doc/datalog.adoc``): an 8+ byte header (``WPILOG``, version 0x0100, an extra
  header string), then records.  A record is a header-length byte (2 bits entry-id length,
  2 bits payload-size length, 3 bits timestamp length, 1 spare bit, each field 1 to 4 or 8
  bytes, little-endian), the entry id, the payload size, the timestamp (integer
  microseconds) and the payload.  Entry 0 carries control records: Start (type 0: entry id,
  name, type, metadata, each string as a u32 length and UTF-8), Finish (1: entry id) and Set
  Metadata (2: entry id, metadata).  Records need not be in time order.
* *WPILib Packed Struct Serialization Specification, Version 1.0* (allwpilib,
  ``wpiutil/doc/struct.adoc``): a schema is C-like declarations separated by ``;``
  (``double vx;double vy;double omega``), members packed little-endian without padding,
  nested structs inline, fixed arrays, bit-fields packed into units of their type's width.
  A log stores the schema of type ``T`` as the payload of an entry named
  ``/.schema/struct:T`` of type ``structschema``; an entry of type ``struct:T`` holds one
  packed ``T`` per record, ``struct:T[]`` any number of them back to back.

:class:`RecordScan` walks a file's records front to back in blocks, parsing only the
headers of records it is not asked for; :func:`encode_record` and friends are the writer's
side (:mod:`wmr_limit.io.wpilog_writer`).
"""

from __future__ import annotations

import io
import re
import struct
from collections.abc import Callable, Container, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

from wmr_limit.errors import LogReadError
from wmr_limit.io._mcap_scan import Problems
from wmr_limit.io.base import printable

__all__ = [
    "BUILTIN_SCHEMAS",
    "MAGIC",
    "SCHEMA_PREFIX",
    "STRUCT_SCHEMA_TYPE",
    "Control",
    "Field",
    "Picker",
    "Record",
    "RecordScan",
    "StructLayout",
    "encode_control_start",
    "encode_record",
    "header_bytes",
    "parse_control",
    "parse_header",
    "struct_layout",
]

MAGIC = b"WPILOG"
VERSION = 0x0100
SCHEMA_PREFIX = "/.schema/"
STRUCT_SCHEMA_TYPE = "structschema"

#: The schemas of the WPILib types a swerve log carries, as WPILib 2025-2026 (``ChassisSpeeds``,
#: ``SwerveModuleState``) and 2027 (``ChassisVelocities``, ``SwerveModuleVelocity``) publish
#: them.  Used only for a log that names such a type without storing its schema.
BUILTIN_SCHEMAS: Mapping[str, str] = {
    "Rotation2d": "double value",
    "ChassisSpeeds": "double vx;double vy;double omega",
    "ChassisVelocities": "double vx;double vy;double omega",
    "SwerveModuleState": "double speed;Rotation2d angle",
    "SwerveModuleVelocity": "double velocity;Rotation2d angle",
}

CONTROL_START = 0
CONTROL_FINISH = 1
CONTROL_SET_METADATA = 2

_BLOCK = 1 << 20  # bytes read at a time
_MAX_HEADER = 1 + 4 + 4 + 8  # the longest record header


def _head(byte: int) -> tuple[Callable[[bytes, int], tuple[int, int]] | None, int, int, int] | None:
    """What a record's header-length byte says: an unpacker of (entry id, payload size) when
    both fields are 1, 2 or 4 bytes long, the header length, and the two field lengths; None
    when the spare bit is set."""
    if byte & 0x80:
        return None
    id_length = (byte & 3) + 1
    size_length = ((byte >> 2) & 3) + 1
    header_length = 1 + id_length + size_length + ((byte >> 4) & 7) + 1
    codes = {1: "B", 2: "H", 4: "I"}
    unpack = None
    if id_length in codes and size_length in codes:
        unpack = struct.Struct(f"<{codes[id_length]}{codes[size_length]}").unpack_from
    return unpack, header_length, id_length, size_length


_HEADS = tuple(_head(b) for b in range(256))
_U32 = struct.Struct("<I")


class Record(NamedTuple):
    """One record: entry id (0: control), timestamp in us, payload, byte offset of the record."""

    entry: int
    timestamp: int
    payload: bytes
    offset: int


class Control(NamedTuple):
    """A parsed control record: kind (0 Start, 1 Finish, 2 Set Metadata) and its fields."""

    kind: int
    entry: int
    name: str = ""
    type: str = ""
    metadata: str = ""


def parse_header(head: bytes, path: Path) -> tuple[int, str]:
    """(offset of the first record, extra header string) of a file starting with ``head``.

    Raises:
        LogReadError: not a version 1.0 data log, or a header cut short.
    """
    if not head.startswith(MAGIC):
        raise LogReadError("not a WPILib data log (no 'WPILOG' magic bytes)", path=path)
    if len(head) < 12:
        raise LogReadError(
            f"the WPILib data log header is cut short ({len(head)} of at least 12 bytes);"
            " the file is truncated: copy it again from the robot",
            path=path,
        )
    version = int.from_bytes(head[6:8], "little")
    if version >> 8 != VERSION >> 8:
        raise LogReadError(
            f"WPILib data log version {version >> 8}.{version & 0xFF}, but only 1.x is"
            " specified and read; open it in AdvantageScope and export it as a .wpilog"
            " (version 1.0), or pass a CSV export",
            path=path,
        )
    extra_length = _U32.unpack_from(head, 8)[0]
    start = 12 + extra_length
    if start > len(head):
        raise LogReadError(
            f"the WPILib data log header says its extra header string has {extra_length}"
            f" bytes, more than the file's first {len(head)}; the file is damaged or truncated",
            path=path,
        )
    return start, head[12:start].decode("utf-8", "replace")


def parse_control(payload: bytes) -> Control | None:
    """The control record in ``payload``, or None when it is malformed."""
    try:
        kind = payload[0]
        entry = _U32.unpack_from(payload, 1)[0]
        if kind == CONTROL_FINISH:
            return Control(kind, entry) if len(payload) == 5 else None
        if kind == CONTROL_START:
            name, at = _string(payload, 5)
            type_name, at = _string(payload, at)
            metadata, at = _string(payload, at)
            return Control(kind, entry, name, type_name, metadata) if at == len(payload) else None
        if kind == CONTROL_SET_METADATA:
            metadata, at = _string(payload, 5)
            return Control(kind, entry, metadata=metadata) if at == len(payload) else None
    except (IndexError, struct.error, UnicodeDecodeError):
        return None
    return None


def _string(payload: bytes, at: int) -> tuple[str, int]:
    length = _U32.unpack_from(payload, at)[0]
    end = at + 4 + length
    if end > len(payload):
        raise IndexError("string beyond the payload")
    return payload[at + 4 : end].decode("utf-8"), end


class RecordScan:
    """Walks the records of an open data log, front to back.

    Control records are always yielded (and tracked: :attr:`started` maps the entries that
    are open to their Start); data records only when their entry id is in ``wanted``, which
    the caller may change between records (as Start records come).  A file that ends inside
    a record, a header byte with the spare bit set, a malformed control record or a record of
    an entry no Start opened all mean the rest of the file cannot be trusted: the scan stops
    there and reports what was lost to ``problems`` (an error in strict mode).

    Args:
        stream: the file, at its start (its own read position).
        size: the file's size in bytes.
        start: offset of the first record (:func:`parse_header`).
        problems: where the report of a damaged or truncated file goes.
    """

    def __init__(self, stream: io.BufferedReader, size: int, start: int, problems: Problems):
        self._stream = stream
        self._size = size
        self._start = start
        self._problems = problems
        self.started: dict[int, Control] = {}
        #: Data records seen (of any entry), for the report of a damaged file.
        self.count = 0

    def records(self, wanted: Container[int]) -> Iterator[Record]:
        stream, size, heads = self._stream, self._size, _HEADS
        from_bytes = int.from_bytes
        started = self.started
        stream.seek(self._start)
        base = self._start  # file offset of buf[0]
        buf = stream.read(_BLOCK)
        filled = len(buf)
        pos = 0
        count = 0
        while True:
            if filled - pos < _MAX_HEADER and base + filled < size:
                buf = buf[pos:] + stream.read(_BLOCK)
                base += pos
                pos = 0
                filled = len(buf)
            if pos >= filled:
                break
            spec = heads[buf[pos]]
            if spec is None:
                self._damaged(
                    base + pos, count, f"header byte {buf[pos]:#04x} has its spare bit set"
                )
                return
            unpack, header_length, id_length, size_length = spec
            if filled - pos < header_length:
                self._damaged(base + pos, count, "the file ends inside a record header", cut=True)
                return
            if unpack is not None:
                entry, length = unpack(buf, pos + 1)
            else:
                at = pos + 1 + id_length
                entry = from_bytes(buf[pos + 1 : at], "little")
                length = from_bytes(buf[at : at + size_length], "little")
            end = pos + header_length + length
            if base + end > size:
                self._damaged(
                    base + pos, count, f"the file ends inside a record of {length} bytes", cut=True
                )
                return
            if entry == 0 or entry in wanted:
                at = pos + 1 + id_length + size_length
                timestamp = from_bytes(buf[at : pos + header_length], "little")
                if end > filled:
                    buf = buf[pos:] + stream.read(max(_BLOCK, end - filled))
                    base += pos
                    end -= pos
                    pos = 0
                    filled = len(buf)
                payload = buf[pos + header_length : end]
                if entry == 0:
                    control = parse_control(payload)
                    if control is None:
                        self._damaged(base + pos, count, "a malformed control record")
                        return
                    if control.kind == CONTROL_START:
                        started[control.entry] = control
                    elif control.kind == CONTROL_FINISH:
                        started.pop(control.entry, None)
                elif entry not in started:
                    self._damaged(base + pos, count, f"a record of entry {entry}, never started")
                    return
                else:
                    count += 1
                self.count = count
                yield Record(entry, timestamp, payload, base + pos)
            elif entry not in started:
                self._damaged(base + pos, count, f"a record of entry {entry}, never started")
                return
            else:
                count += 1
                if end > filled:  # a large record nobody wants: skip it without reading
                    stream.seek(base + end)
                    base += end
                    buf = stream.read(_BLOCK)
                    filled = len(buf)
                    pos = 0
                    continue
            pos = end
        self.count = count

    def _damaged(self, offset: int, count: int, what: str, *, cut: bool = False) -> None:
        self.count = count
        fix = "the file is truncated (copy it again)" if cut else "the file is damaged here"
        self._problems.report(
            f"{what}; {fix}; read {count} records, the rest (from byte {offset}) is lost",
            where=f"byte {offset}",
        )


# -- structs ----------------------------------------------------------------------------------

_PRIMITIVES: Mapping[str, str] = {
    "bool": "?",
    "char": "c",
    "int8": "b",
    "int16": "h",
    "int32": "i",
    "int64": "q",
    "uint8": "B",
    "uint16": "H",
    "uint32": "I",
    "uint64": "Q",
    "float": "f",
    "float32": "f",
    "double": "d",
    "float64": "d",
}
_NUMERIC = frozenset("bhiqBHIQfd")
_DECLARATION = re.compile(
    r"^(?:(?:enum)?\s*\{[^}]*\}\s*)?"  # an optional enum specification
    r"(?P<type>[^\s\[\]:{};]+)\s+(?P<name>[^\s\[\]:{};]+)"
    r"(?:\s*\[\s*(?P<count>\d+)\s*\])?"
    r"(?:\s*:\s*(?P<bits>\d+))?$",
    re.DOTALL,
)


@dataclass(frozen=True, slots=True)
class Field:
    """A scalar member of a struct, nested members flattened (``angle.value``)."""

    name: str
    code: str  # struct-module format character
    offset: int  # bytes from the start of the struct
    count: int  # array length (1: a scalar)


@dataclass(frozen=True, slots=True)
class StructLayout:
    """A struct's packed size and its non-bit-field members, flattened."""

    type_name: str
    size: int
    fields: Mapping[str, Field]

    def picker(self, *names: str) -> Picker | None:
        """How to unpack the numeric scalar members ``names`` from packed structs, or None
        when one is missing or not a numeric scalar (see :class:`Picker`)."""
        picked = [self.fields[name] for name in names if name in self.fields]
        if len(picked) < len(names) or any(f.count != 1 or f.code not in _NUMERIC for f in picked):
            return None
        order = sorted(range(len(names)), key=lambda i: picked[i].offset)
        parts: list[str] = []
        at = 0
        for i in order:
            member = picked[i]
            if member.offset < at:  # overlapping members: not a packed layout
                return None
            if member.offset > at:
                parts.append(f"{member.offset - at}x")
            parts.append(member.code)
            at = member.offset + struct.calcsize("<" + member.code)
        if at > self.size:
            return None
        if at < self.size:
            parts.append(f"{self.size - at}x")
        return Picker("".join(parts), self.size, tuple(order.index(i) for i in range(len(names))))


@dataclass(frozen=True, slots=True)
class Picker:
    """Some members of a struct: ``element`` is a :mod:`struct` format (no byte-order prefix)
    of one whole struct that unpacks just those members, in memory order; ``index[k]`` is
    where the k-th member asked for is in that tuple."""

    element: str
    size: int
    index: tuple[int, ...]


def struct_layout(type_name: str, schemas: Mapping[str, str]) -> StructLayout:
    """The layout of struct ``type_name`` from the schema texts in ``schemas`` (type name ->
    schema, nested types included).

    Raises:
        ValueError: a schema is missing, malformed or circular (the message says which).
    """
    return _layout(type_name, schemas, ())


def _layout(type_name: str, schemas: Mapping[str, str], outer: tuple[str, ...]) -> StructLayout:
    if type_name in outer:
        raise ValueError(f"struct {type_name} contains itself ({' > '.join((*outer, type_name))})")
    text = schemas.get(type_name)
    if text is None:
        raise ValueError(f"no schema for struct {type_name}")
    fields: dict[str, Field] = {}
    offset = 0
    unit_width = 0  # bytes of the bit-field unit being filled (0: none)
    unit_bits_left = 0
    for declaration in (d.strip() for d in text.split(";")):
        if not declaration:
            continue
        match = _DECLARATION.match(declaration)
        if match is None:
            raise ValueError(f"struct {type_name}: cannot parse the declaration '{declaration}'")
        member_type, name = match["type"], match["name"]
        count = int(match["count"]) if match["count"] else 1
        code = _PRIMITIVES.get(member_type)
        if match["bits"] is not None:
            if code is None or code in "cfd" or match["count"]:
                raise ValueError(f"struct {type_name}: '{declaration}' is not a valid bit-field")
            bits = int(match["bits"])
            width = struct.calcsize("<" + code)
            if not 1 <= bits <= 8 * width or (code == "?" and bits != 1):
                raise ValueError(f"struct {type_name}: '{declaration}' has a bad bit width")
            joins = unit_width and unit_bits_left >= bits and (code == "?" or width == unit_width)
            if not joins:
                offset += width
                unit_width, unit_bits_left = width, 8 * width
            unit_bits_left -= bits
            continue
        unit_width = unit_bits_left = 0
        if code is not None:
            fields[name] = Field(name, code, offset, count)
            offset += struct.calcsize("<" + code) * count
            continue
        inner = _layout(member_type, schemas, (*outer, type_name))
        if count == 1:
            for member in inner.fields.values():
                key = f"{name}.{member.name}"
                fields[key] = Field(key, member.code, offset + member.offset, member.count)
        offset += inner.size * count
    return StructLayout(type_name, offset, fields)


# -- writing ----------------------------------------------------------------------------------


def header_bytes(extra: str = "") -> bytes:
    """The file header with the extra header string ``extra``."""
    data = extra.encode("utf-8")
    return MAGIC + VERSION.to_bytes(2, "little") + _U32.pack(len(data)) + data


def _width(value: int, limit: int) -> int:
    """Bytes (1 to ``limit``) that hold ``value`` unsigned."""
    return max(1, min(limit, (value.bit_length() + 7) // 8))


def encode_record(entry: int, timestamp: int, payload: bytes) -> bytes:
    """One record, each header field in the fewest bytes that hold it (as WPILib writes).

    Raises:
        ValueError: a negative or too large entry id or timestamp.
    """
    if not 0 <= entry < 1 << 32 or not 0 <= timestamp < 1 << 64:
        raise ValueError(f"entry {entry} and timestamp {timestamp} must fit u32 and u64")
    id_length = _width(entry, 4)
    size_length = _width(len(payload), 4)
    ts_length = _width(timestamp, 8)
    head = (id_length - 1) | (size_length - 1) << 2 | (ts_length - 1) << 4
    return b"".join(
        (
            bytes((head,)),
            entry.to_bytes(id_length, "little"),
            len(payload).to_bytes(size_length, "little"),
            timestamp.to_bytes(ts_length, "little"),
            payload,
        )
    )


def encode_control_start(entry: int, name: str, type_name: str, metadata: str = "") -> bytes:
    """The payload of a Start control record."""
    parts = [bytes((CONTROL_START,)), _U32.pack(entry)]
    for text in (name, type_name, metadata):
        data = text.encode("utf-8")
        parts += [_U32.pack(len(data)), data]
    return b"".join(parts)


def describe_entries(entries: Mapping[str, str], limit: int = 25) -> str:
    """``name (type), ...`` for a message, at most ``limit`` of them."""
    parts = [f"{printable(n)} ({printable(t)})" for n, t in list(entries.items())[:limit]]
    if len(entries) > limit:
        parts.append(f"... and {len(entries) - limit} more")
    return ", ".join(parts) if parts else "no entries at all"
