"""A chunked MCAP writer for many small messages: the bytes of ``mcap.writer.Writer``, faster.

``mcap.writer.Writer.add_message`` costs about 5 us a message (a ``Message`` dataclass, a
record builder that seeks back to patch each length, statistics kept attribute by attribute).
The limiter's output file has two messages a tick, so on a long log that was a quarter of
the writing (issue 14).  :class:`ChunkedMcapWriter` packs a message record with one
``struct`` call and keeps its bookkeeping in locals, and writes exactly what ``Writer`` writes
with its defaults and ``enable_crcs=True``: the same records in the same order, chunks closed
at the same message, the same indexes, statistics, summary offsets and CRCs, the chunks
compressed by the same calls (``zstandard.compress`` at its default level, ``lz4.frame.compress``).
tests/io/test_io_mcap_out.py checks byte equality with ``Writer`` on random message streams.

What it does not do (not needed here): attachments, metadata, unchunked files, data-section
CRCs.  The MCAP record layout is from the specification (https://mcap.dev/spec).
"""

from __future__ import annotations

import operator
import struct
import zlib
from collections.abc import Iterable, Mapping, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any, BinaryIO, Literal, cast

import numpy as np
import numpy.typing as npt

__all__ = ["MAGIC", "ChunkedMcapWriter", "McapChannel", "McapSchema"]

MAGIC = b"\x89MCAP0\r\n"

_HEADER, _FOOTER, _SCHEMA, _CHANNEL, _MESSAGE, _CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
_MESSAGE_INDEX, _CHUNK_INDEX, _ATTACHMENT_INDEX = 0x07, 0x08, 0x0A
_STATISTICS, _METADATA_INDEX, _SUMMARY_OFFSET, _DATA_END = 0x0B, 0x0D, 0x0E, 0x0F

#: opcode, record length, channel id, sequence, log time, publish time (then the payload).
_MESSAGE_HEAD = struct.Struct("<BQHIQQ")
#: The same, as numpy packs it (no padding: 31 bytes).
_HEAD_DTYPE = np.dtype(
    [
        ("opcode", "u1"),
        ("length", "<u8"),
        ("channel", "<u2"),
        ("sequence", "<u4"),
        ("log_time", "<u8"),
        ("publish_time", "<u8"),
    ]
)
_MESSAGE_FIXED = 2 + 4 + 8 + 8

Compression = Literal["none", "zstd", "lz4"]


@dataclass(frozen=True, slots=True)
class McapSchema:
    """A schema record's fields (its id: its place among the writer's schemas, from 1)."""

    name: str
    encoding: str
    data: bytes


@dataclass(frozen=True, slots=True)
class McapChannel:
    """A channel record's fields (its id: its place among the writer's channels, from 1)."""

    topic: str
    message_encoding: str
    schema_id: int
    metadata: Mapping[str, str] = field(default_factory=dict)


def _record(opcode: int, content: bytes) -> bytes:
    return struct.pack("<BQ", opcode, len(content)) + content


def _string(text: str) -> bytes:
    data = text.encode()
    return struct.pack("<I", len(data)) + data


def _schema_record(schema_id: int, schema: McapSchema) -> bytes:
    return _record(
        _SCHEMA,
        struct.pack("<H", schema_id)
        + _string(schema.name)
        + _string(schema.encoding)
        + struct.pack("<I", len(schema.data))
        + schema.data,
    )


def _channel_record(channel_id: int, channel: McapChannel) -> bytes:
    entries = b"".join(_string(k) + _string(v) for k, v in channel.metadata.items())
    return _record(
        _CHANNEL,
        struct.pack("<HH", channel_id, channel.schema_id)
        + _string(channel.topic)
        + _string(channel.message_encoding)
        + struct.pack("<I", len(entries))
        + entries,
    )


def _compress(data: bytes, compression: Compression) -> tuple[str, bytes]:
    if compression == "zstd":
        import zstandard  # mcap's own dependency, the compressor its Writer calls

        return "zstd", zstandard.compress(data)
    if compression == "lz4":
        import lz4.frame  # type: ignore[import-untyped]

        compressed: bytes = lz4.frame.compress(data)
        return "lz4", compressed
    return "", data


@dataclass(frozen=True, slots=True)
class _TakenChunk:
    """A chunk handed to the compressing thread: its records, log-time span and per-channel
    message index ([log time, offset in the chunk, ...])."""

    parts: list[bytes]
    start: int
    end: int
    index: dict[int, list[int]]


_Compressed = tuple[_TakenChunk, str, int, int, bytes]
"""A taken chunk, its compression's name, its sizes (uncompressed, compressed), its record."""


def _compressed_chunk(taken: _TakenChunk, compression: Compression) -> _Compressed:
    """The chunk record of ``taken`` (run on the compressing thread; the compression and the
    CRC let go of the GIL on large data)."""
    data = b"".join(taken.parts)
    name, compressed = _compress(data, compression)
    chunk = _record(
        _CHUNK,
        struct.pack("<QQQI", taken.start, taken.end, len(data), zlib.crc32(data))
        + _string(name)
        + struct.pack("<Q", len(compressed))
        + compressed,
    )
    return taken, name, len(data), len(compressed), chunk


class ChunkedMcapWriter:
    """Write one MCAP file to a binary stream: schemas and channels first, then messages.

    Usage: ``with ChunkedMcapWriter(stream, profile=..., library=..., definitions=[...]) as w``,
    then :meth:`add_messages` any number of times, then :meth:`finish` (leaving the block
    without it, on an error, stops the compressing thread and writes nothing more).  The bytes
    are those of ``mcap.writer.Writer(stream, chunk_size, compression, enable_crcs=True)`` after
    ``start(profile, library)``, ``register_schema`` or ``register_channel`` of each
    definition in its order, ``add_message`` of each message, ``finish()``.

    Args:
        definitions: schemas and channels; ids are given in order from 1 (schemas and
            channels counted apart), a channel names the id of a schema before it (0: none).
        chunk_size: a chunk is closed after the message that takes its uncompressed records
            past this many bytes (the first chunk also holds the schema and channel records).
        compression: of each chunk.
    """

    def __init__(
        self,
        stream: BinaryIO,
        *,
        profile: str,
        library: str,
        definitions: Iterable[McapSchema | McapChannel],
        chunk_size: int = 1024 * 1024,
        compression: Compression = "zstd",
    ) -> None:
        self._stream = stream
        self._chunk_size = chunk_size
        self._compression: Compression = compression
        self._schemas: list[McapSchema] = []
        self._channels: list[McapChannel] = []
        # The chunk in progress: its records, byte count, times and per-channel index.
        self._parts: list[bytes] = []
        for definition in definitions:
            if isinstance(definition, McapSchema):
                self._schemas.append(definition)
                self._parts.append(_schema_record(len(self._schemas), definition))
            else:
                if not 0 <= definition.schema_id <= len(self._schemas):
                    raise ValueError(
                        f"channel {definition.topic!r}: no schema {definition.schema_id}"
                    )
                self._channels.append(definition)
                self._parts.append(_channel_record(len(self._channels), definition))
        self._offset = 0
        self._write(MAGIC + _record(_HEADER, _string(profile) + _string(library)))
        self._count = sum(map(len, self._parts))
        self._chunk_messages = 0
        self._chunk_start = 0
        self._chunk_end = 0
        self._index: dict[int, list[int]] = {}  # channel -> [log time, offset, ...]
        # The whole file's.
        self._chunk_indexes: list[bytes] = []
        self._message_counts: dict[int, int] = {}
        self._messages = 0
        self._start = 0
        self._end = 0
        self._finished = False
        # One chunk at a time is compressed (and CRC'd) on a thread of its own while the next
        # is filled: zstd and zlib let go of the GIL, so on a second core (issue 14).
        self._compressor: ThreadPoolExecutor | None = None
        self._pending: Future[_Compressed] | None = None

    def add_messages(self, messages: Iterable[tuple[int, int, int, int, bytes]]) -> None:
        """Add messages, each ``(channel id, sequence, log time ns, publish time ns, data)``.

        Raises:
            ValueError: an unknown channel id.
            struct.error: a field out of its range (sequence: u32, times: u64).
        """
        pack = _MESSAGE_HEAD.pack
        channels = len(self._channels)
        parts, count, chunk_size = self._parts, self._count, self._chunk_size
        chunk_messages, chunk_start, chunk_end = (
            self._chunk_messages,
            self._chunk_start,
            self._chunk_end,
        )
        index, counts = self._index, self._message_counts
        messages_before = self._messages
        added = 0
        start, end = self._start, self._end
        for channel_id, sequence, log_time, publish_time, data in messages:
            if not 0 < channel_id <= channels:
                raise ValueError(f"no channel {channel_id} (there are {channels})")
            if chunk_messages:
                if log_time < chunk_start:
                    chunk_start = log_time
                if log_time > chunk_end:
                    chunk_end = log_time
            else:
                chunk_start = chunk_end = log_time
            if messages_before or added:
                if log_time < start:
                    start = log_time
            else:
                start = log_time
            if log_time > end:
                end = log_time
            entries = index.get(channel_id)
            if entries is None:
                entries = index[channel_id] = []
            entries += (log_time, count)
            counts[channel_id] = counts.get(channel_id, 0) + 1
            head = pack(
                _MESSAGE, _MESSAGE_FIXED + len(data), channel_id, sequence, log_time, publish_time
            )
            parts.append(head)
            parts.append(data)
            count += len(head) + len(data)
            chunk_messages += 1
            added += 1
            if count > chunk_size:
                self._parts, self._count = parts, count
                self._chunk_messages, self._chunk_start, self._chunk_end = (
                    chunk_messages,
                    chunk_start,
                    chunk_end,
                )
                self._close_chunk()
                parts, count = self._parts, self._count
                chunk_messages, chunk_start, chunk_end = 0, 0, 0
        self._parts, self._count = parts, count
        self._chunk_messages, self._chunk_start, self._chunk_end = (
            chunk_messages,
            chunk_start,
            chunk_end,
        )
        self._messages = messages_before + added
        self._start, self._end = start, end

    def add_batch(
        self,
        channel_ids: npt.ArrayLike,
        sequences: npt.ArrayLike,
        log_times: npt.ArrayLike,
        publish_times: npt.ArrayLike,
        payloads: Sequence[bytes],
    ) -> None:
        """Add messages given field by field (one entry a message): the bytes that
        :meth:`add_messages` writes for the same messages, with the records and indexes
        built by numpy a chunk at a time instead of a message at a time.

        Raises:
            ValueError: an unknown channel id, fields of different lengths.
            struct.error: a field out of its range (sequence: u32, times: u64).
        """
        count = len(payloads)
        fields = [_field(channel_ids, count), _field(sequences, count)]
        fields += [_field(log_times, count), _field(publish_times, count)]
        ids, sequence, log_time, publish_time = fields
        channels = len(self._channels)
        if count == 0:
            return
        if ids.min() < 1 or ids.max() > channels:
            bad = ids[(ids < 1) | (ids > channels)][0]
            raise ValueError(f"no channel {bad} (there are {channels})")
        _check_range(sequence, 2**32, "sequence")
        _check_range(log_time, 2**64, "log time")
        _check_range(publish_time, 2**64, "publish time")
        lengths = np.fromiter(map(len, payloads), dtype=np.int64, count=count)
        heads = np.empty(count, dtype=_HEAD_DTYPE)
        heads["opcode"] = _MESSAGE
        heads["length"] = lengths + _MESSAGE_FIXED
        heads["channel"] = ids
        heads["sequence"] = sequence
        heads["log_time"] = log_time
        heads["publish_time"] = publish_time
        ends = np.cumsum(lengths + _MESSAGE_HEAD.size)  # of each record, from the batch's first
        first = 0
        while first < count:
            before = int(ends[first - 1]) if first else 0
            # The chunk closes after the first message that takes it over chunk_size.
            last = int(np.searchsorted(ends, self._chunk_size - self._count + before, "right"))
            stop = min(max(last, first) + 1, count)
            self._add_records(heads[first:stop], payloads[first:stop], ends[first:stop] - before)
            first = stop
            if self._count > self._chunk_size:
                self._close_chunk()

    def _add_records(
        self,
        heads: npt.NDArray[np.void],
        payloads: Sequence[bytes],
        ends: npt.NDArray[np.int64],
    ) -> None:
        """Messages (their record heads, payloads, and where each record ends counted from
        the first's start) into the chunk in progress (which they do not take over its size
        but, perhaps, by the last)."""
        packed = heads.tobytes()
        size = _MESSAGE_HEAD.size
        pieces: list[bytes] = [b""] * (2 * len(payloads))
        pieces[0::2] = [packed[start : start + size] for start in range(0, len(packed), size)]
        pieces[1::2] = payloads
        # A record: opcode and length (9 bytes), then ``length`` bytes.
        offsets = (ends - (heads["length"].astype(np.int64) + 9) + self._count).astype(np.uint64)
        ids = heads["channel"]
        times = heads["log_time"]
        present, first_seen = np.unique(ids, return_index=True)
        for channel_id in present[np.argsort(first_seen)].tolist():
            mine = ids == channel_id
            pairs = np.column_stack([times[mine], offsets[mine]]).ravel().tolist()
            self._index.setdefault(channel_id, []).extend(pairs)
            self._message_counts[channel_id] = self._message_counts.get(channel_id, 0) + int(
                np.count_nonzero(mine)
            )
        low, high = int(times.min()), int(times.max())
        if self._chunk_messages:
            self._chunk_start = min(self._chunk_start, low)
            self._chunk_end = max(self._chunk_end, high)
        else:
            self._chunk_start, self._chunk_end = low, high
        self._start = min(self._start, low) if self._messages else low
        self._end = max(self._end, high)
        self._parts += pieces
        self._count += int(ends[-1])
        self._chunk_messages += len(payloads)
        self._messages += len(payloads)

    def finish(self) -> None:
        """Close the last chunk and write the summary, footer and closing magic.  The stream
        is left open."""
        if self._finished:
            raise ValueError("the MCAP file is finished already")
        self._finished = True
        self._close_chunk()
        self._write_pending()
        self.close()
        self._write(_record(_DATA_END, struct.pack("<I", 0)))
        summary_start = self._offset
        groups: list[tuple[int, bytes]] = [
            (_SCHEMA, b"".join(_schema_record(i, s) for i, s in enumerate(self._schemas, 1))),
            (
                _CHANNEL,
                b"".join(_channel_record(i, c) for i, c in enumerate(self._channels, 1)),
            ),
            (_STATISTICS, self._statistics()),
            (_CHUNK_INDEX, b"".join(self._chunk_indexes)),
            (_ATTACHMENT_INDEX, b""),
            (_METADATA_INDEX, b""),
        ]
        summary = b"".join(data for _, data in groups)
        offsets: list[bytes] = []
        position = summary_start
        for opcode, data in groups:
            offsets.append(
                _record(_SUMMARY_OFFSET, struct.pack("<BQQ", opcode, position, len(data)))
            )
            position += len(data)
        summary_offset_start = position
        summary += b"".join(offsets)
        footer_fields = struct.pack(
            "<BQQQ", _FOOTER, 8 + 8 + 4, summary_start, summary_offset_start
        )
        crc = zlib.crc32(footer_fields, zlib.crc32(summary))
        self._write(summary + footer_fields + struct.pack("<I", crc) + MAGIC)

    def _statistics(self) -> bytes:
        counts = b"".join(struct.pack("<HQ", c, n) for c, n in self._message_counts.items())
        return _record(
            _STATISTICS,
            struct.pack(
                "<QHIIIIQQI",
                self._messages,
                len(self._schemas),
                len(self._channels),
                0,
                0,
                len(self._chunk_indexes),
                self._start,
                self._end,
                len(counts),
            )
            + counts,
        )

    def _close_chunk(self) -> None:
        """Hand the chunk in progress to the compressing thread (nothing if it has no
        messages: the schemas and channels then wait for the next), after writing the one
        handed over before it."""
        self._write_pending()
        if not self._chunk_messages:
            return
        taken = _TakenChunk(self._parts, self._chunk_start, self._chunk_end, dict(self._index))
        self._parts = []
        self._count = 0
        self._chunk_messages = 0
        self._index.clear()  # in place: add_messages holds it (the taken copy keeps the lists)
        if self._compressor is None:
            self._compressor = ThreadPoolExecutor(1, thread_name_prefix="wmr-limit-mcap")
        self._pending = self._compressor.submit(_compressed_chunk, taken, self._compression)

    def _write_pending(self) -> None:
        """Write the chunk the compressing thread has (waiting for it) and its indexes."""
        pending = self._pending
        if pending is None:
            return
        # (kept until it has a result: a failed compression fails every later call too, never
        # a file without that chunk)
        taken, name, data_size, compressed, chunk = pending.result()
        self._pending = None
        chunk_offset = self._offset
        self._write(chunk)
        index_start = self._offset
        records: list[bytes] = []
        offsets: list[bytes] = []
        position = index_start
        for channel_id, entries in taken.index.items():
            pairs = np.array(entries, dtype="<u8").tobytes()
            record = _record(_MESSAGE_INDEX, struct.pack("<HI", channel_id, len(pairs)) + pairs)
            offsets.append(struct.pack("<HQ", channel_id, position))
            records.append(record)
            position += len(record)
        self._write(b"".join(records))
        index_offsets = b"".join(offsets)
        self._chunk_indexes.append(
            _record(
                _CHUNK_INDEX,
                struct.pack(
                    "<QQQQI",
                    taken.start,
                    taken.end,
                    chunk_offset,
                    len(chunk),
                    len(index_offsets),
                )
                + index_offsets
                + struct.pack("<Q", position - index_start)
                + _string(name)
                + struct.pack("<QQ", compressed, data_size),
            )
        )

    def close(self) -> None:
        """Stop the compressing thread (after :meth:`finish`, or instead of it when writing
        failed: a chunk still being compressed is waited for but not written; nothing more
        is)."""
        self._pending = None
        if self._compressor is not None:
            self._compressor.shutdown(wait=True)
            self._compressor = None

    def __enter__(self) -> ChunkedMcapWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _write(self, data: bytes) -> None:
        self._stream.write(data)
        self._offset += len(data)


def _field(values: npt.ArrayLike, count: int) -> npt.NDArray[Any]:
    """One of :meth:`ChunkedMcapWriter.add_batch`'s fields as an integer array: a numpy
    integer array as it is, anything else value by value (struct.error for a value that is
    not an integer, as ``struct.pack`` raises; ints beyond 64 bits as objects, which
    :func:`_check_range` refuses)."""
    if isinstance(values, np.ndarray) and values.dtype.kind in "iu":
        array: npt.NDArray[Any] = values
    else:
        try:
            items = [operator.index(value) for value in cast(Iterable[Any], values)]
        except TypeError as err:
            raise struct.error(f"required argument is not an integer ({err})") from err
        array = _integers(items)
    if array.shape != (count,):
        raise ValueError(f"a field of shape {array.shape} for {count} messages")
    return array


def _integers(items: list[int]) -> npt.NDArray[Any]:
    for dtype in (np.int64, np.uint64):
        try:
            return np.array(items, dtype=dtype)
        except OverflowError:
            continue
    return np.array(items, dtype=object)


def _check_range(values: npt.NDArray[Any], limit: int, name: str) -> None:
    """struct.error (as :meth:`ChunkedMcapWriter.add_messages` raises) for a value outside
    ``0 <= value < limit``."""
    low, high = int(values.min()), int(values.max())
    if low < 0 or high >= limit:
        raise struct.error(f"{name} out of range: {low if low < 0 else high}")
