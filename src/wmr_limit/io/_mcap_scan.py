"""Front-to-back MCAP reading shared by the JSON and ROS 2 readers (private).

Messages are read by walking the file's records in order, one chunk in memory at a time,
rather than through :func:`mcap.reader.make_reader`'s ``iter_messages``, because a replay must
also work on the files that reader cannot stream:

* without a summary section (a recording cut short, a file still being written) the seeking
  reader falls back to a non-seeking one that sorts *all* messages in memory;
* on a truncated file it raises, losing what was readable;
* its errors carry no byte offsets, and a chunk with an unknown compression is passed on
  undecompressed.

The record parsing itself is the ``mcap`` package's (:mod:`mcap.records`,
:func:`mcap.stream_reader.get_chunk_data_stream`); only the loop and the recovery are ours.
The summary section, when present and intact, is read with ``make_reader(...).get_summary()``
and used for cheap channel lists and statistics.

Messages are yielded in file order, each chunk's messages sorted by log time (a no-op for
recorders, which write in arrival order).
"""

from __future__ import annotations

import io
import itertools
import os
import struct
import zlib
from collections.abc import Callable, Container, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple, NoReturn

from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Schema
from mcap.stream_reader import get_chunk_data_stream
from mcap.summary import Summary

from wmr_limit.errors import LogReadError
from wmr_limit.io._logfile import LogFile
from wmr_limit.io.base import printable

__all__ = [
    "MAGIC",
    "FileScan",
    "McapFile",
    "Problems",
    "RawMessage",
    "TopicChannels",
    "collect_channels",
]

MAGIC = b"\x89MCAP0\r\n"
KNOWN_COMPRESSIONS = ("", "zstd", "lz4")

_RECORD_HEAD = struct.Struct("<BQ")  # opcode, body length
_MESSAGE_HEAD = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
_FOOTER_BODY = struct.Struct("<QQI")  # summary start, summary offset start, summary CRC
_FOOTER_RECORD = _RECORD_HEAD.size + _FOOTER_BODY.size
_MESSAGE_INDEX_HEAD = struct.Struct("<HI")  # channel id, byte length of the entries
_MESSAGE_INDEX_ENTRY = struct.Struct("<QQ")  # log time, offset


def _is_opcode(opcode: int) -> bool:
    """Whether a record may have this opcode: 0x01-0x0F (the specification's) or 0x80-0xFF
    (private records).  0x00 (zero-filled data) and 0x10-0x7F are garbage: a scan that met
    them one 9-byte record at a time took minutes over a gigabyte of zeros."""
    return 0x01 <= opcode <= 0x0F or opcode >= 0x80


#: :func:`_is_opcode` as a set, for the per-record loop of :func:`_chunk_spans` (the call was
#: a fifth of that loop).
_OPCODES = frozenset(opcode for opcode in range(0x100) if _is_opcode(opcode))


_READ_OPCODES = frozenset(
    {Opcode.CHUNK, Opcode.MESSAGE, Opcode.SCHEMA, Opcode.CHANNEL, Opcode.DATA_END, Opcode.FOOTER}
)
# What a corrupt record can raise while the mcap package parses it.  A damaged length field
# can make a read ask for more bytes than an index can hold (OverflowError) or than there is
# memory (MemoryError: the file object allocates the buffer before it reads).
_PARSE_ERRORS = (
    McapError,
    struct.error,
    UnicodeDecodeError,
    ValueError,
    KeyError,
    IndexError,
    OverflowError,
    MemoryError,
)


class RawMessage(NamedTuple):
    """One undecoded message: its channel and schema, log time in ns, payload, and offset."""

    channel: Channel
    schema: Schema | None
    log_time: int
    data: bytes
    offset: int  # byte offset of the record (chunk or message) that holds it


#: topic -> the (channel, schema) pairs that carry it, in order of appearance.
TopicChannels = dict[str, list[tuple[Channel, Schema | None]]]


class Problems:
    """Where recoverable problems go: a warning string, or a LogReadError in strict mode."""

    def __init__(self, path: Path, warnings: list[str], *, strict: bool) -> None:
        self.path = path
        self.warnings = warnings
        self.strict = strict

    def report(self, message: str, *, path: Path | None = None, where: str | None = None) -> None:
        """Record ``message`` (which must say what was lost) or raise it under strict."""
        path = self.path if path is None else path
        if self.strict:
            raise LogReadError(
                f"{message} (strict mode stops here; without it the readable part is kept"
                " with a warning)",
                path=path,
                where=where,
            )
        place = path.name if path == self.path else str(path)
        self.warnings.append(f"{place}: {where}: {message}" if where else f"{place}: {message}")


def open_mcap(path: Path) -> LogFile:
    """Open an MCAP file for reading (:class:`LogReadError` when it cannot be)."""
    try:
        return LogFile(path)
    except OSError as err:
        raise LogReadError(f"cannot read the file: {err.strerror}", path=path) from err


@dataclass
class McapFile:
    """One open MCAP file and, when its footer and summary are intact, its summary.

    Every read goes through ``file`` (opened once by the reader, closed by it).
    """

    file: LogFile
    summary: Summary | None = None
    summary_note: str | None = None
    size: int = 0
    _loaded: bool = field(default=False, repr=False)

    @property
    def path(self) -> Path:
        return self.file.path

    def load(self) -> McapFile:
        """Read the footer and summary (once); a missing or broken summary is only a note."""
        if self._loaded:
            return self
        self._loaded = True
        try:
            with self.file.stream() as handle:
                self.size = self.file.size()
                self.summary, self.summary_note = _read_summary(handle, self.size)
        except OSError as err:
            raise LogReadError(f"cannot read the file: {err.strerror}", path=self.path) from err
        return self

    @property
    def indexed(self) -> bool:
        """True when the summary alone gives per-topic counts and times (no scan needed)."""
        summary = self.load().summary
        if summary is None or summary.statistics is None:
            return False
        if summary.statistics.message_count == 0:
            return True
        return bool(summary.chunk_indexes) and all(
            index.message_index_offsets for index in summary.chunk_indexes
        )

    def topic_times(self) -> dict[int, tuple[int, int]]:
        """channel id -> (first, last) log time in ns, from the message indexes.

        Reads only the message index of the first and the last chunk holding each channel.
        """
        summary = self.load().summary
        if summary is None:
            return {}
        first: dict[int, int] = {}
        last: dict[int, int] = {}
        for index in sorted(summary.chunk_indexes, key=lambda i: i.chunk_start_offset):
            for channel_id, offset in index.message_index_offsets.items():
                first.setdefault(channel_id, offset)
                last[channel_id] = offset
        times: dict[int, tuple[int, int]] = {}
        try:
            with self.file.stream() as handle:
                for channel_id, offset in first.items():
                    early = _message_index_times(handle, offset)
                    late = early if last[channel_id] == offset else None
                    if late is None:
                        late = _message_index_times(handle, last[channel_id])
                    if early and late:
                        times[channel_id] = (min(early), max(late))
        except (OSError, *_PARSE_ERRORS):
            return {}
        return times


def _read_summary(handle: io.BufferedReader, size: int) -> tuple[Summary | None, str | None]:
    if size < 2 * len(MAGIC) + _FOOTER_RECORD:
        return None, "no footer (the file is truncated)"
    handle.seek(size - len(MAGIC) - _FOOTER_RECORD)
    tail = handle.read(_FOOTER_RECORD + len(MAGIC))
    opcode, length = _RECORD_HEAD.unpack_from(tail)
    if tail[-len(MAGIC) :] != MAGIC or opcode != Opcode.FOOTER or length != _FOOTER_BODY.size:
        return None, "no footer (the file is truncated or still being written)"
    summary_start, _, summary_crc = _FOOTER_BODY.unpack_from(tail, _RECORD_HEAD.size)
    if summary_start == 0:
        return None, "no summary section; the file was scanned"
    footer_start = size - len(MAGIC) - _FOOTER_RECORD
    if summary_start >= size or summary_start > footer_start:
        return None, "the footer points past the end of the file; the file was scanned"
    if summary_crc:
        # The CRC covers the summary section and the footer up to (not including) the CRC.
        handle.seek(summary_start)
        covered = handle.read(footer_start + _FOOTER_RECORD - 4 - summary_start)
        if zlib.crc32(covered) != summary_crc:
            return None, "the summary section's CRC does not match (damaged); the file was scanned"
    try:
        handle.seek(0)
        summary = make_reader(handle).get_summary()
    except (OSError, *_PARSE_ERRORS) as err:
        return None, f"the summary section is unreadable ({err}); the file was scanned"
    return summary, None


def _message_index_times(handle: io.BufferedReader, offset: int) -> list[int]:
    handle.seek(offset)
    head = handle.read(_RECORD_HEAD.size)
    if len(head) < _RECORD_HEAD.size:
        return []
    opcode, length = _RECORD_HEAD.unpack(head)
    if opcode != Opcode.MESSAGE_INDEX or length > os.fstat(handle.fileno()).st_size - offset:
        return []
    body = handle.read(length)
    _, entries = _MESSAGE_INDEX_HEAD.unpack_from(body)
    start = _MESSAGE_INDEX_HEAD.size
    data = body[start : start + entries]
    return [entry[0] for entry in _MESSAGE_INDEX_ENTRY.iter_unpack(data)]


class _StopScanError(Exception):
    """The rest of the file cannot be read (already reported)."""


class FileScan:
    """One front-to-back pass over an MCAP file.

    After (or during) iteration, ``channels``, ``schemas``, ``message_count`` (every message
    record read, all topics) and ``first_log_time`` (the earliest log time, ns, of those
    messages, all topics) describe what was read;
    with ``tally=True``, ``tally`` maps channel id to [count, first, last log time in ns].
    """

    def __init__(
        self,
        mcap: McapFile,
        problems: Problems,
        *,
        validate_crc: bool = False,
        tally: bool = False,
    ) -> None:
        self.mcap = mcap
        self.path = mcap.path
        self.problems = problems
        self.validate_crc = validate_crc
        self.channels: dict[int, Channel] = {}
        self.schemas: dict[int, Schema] = {}
        self.message_count = 0
        self.first_log_time: int | None = None
        self.tally: dict[int, list[int]] | None = {} if tally else None
        self._data_end = False
        self._orphans = 0
        self._orphan_offset = 0
        self._on_channel: Callable[[Channel, Schema | None], None] | None = None

    def messages(
        self,
        topics: Container[str] | None,
        *,
        stop: Callable[[], bool] | None = None,
        on_channel: Callable[[Channel, Schema | None], None] | None = None,
    ) -> Iterator[RawMessage]:
        """Yield the messages on ``topics`` (all when None), in file order.

        ``stop`` is asked after each record whether to end the pass early; ``on_channel`` is
        told of every channel record.  Truncation and corrupt data are reported to the
        :class:`Problems` sink (a warning, or an error in strict mode); an unknown chunk
        compression, a missing magic and (with ``validate_crc``) a CRC mismatch raise.
        """
        self._on_channel = on_channel
        try:
            with self.mcap.file.stream() as handle:
                yield from self._records(handle, topics, stop)
        except _StopScanError:
            return
        except OSError as err:
            raise LogReadError(f"cannot read the file: {err.strerror}", path=self.path) from err
        finally:
            if self._orphans:
                self.problems.report(
                    f"{self._orphans} messages name a channel id with no channel record"
                    " (corrupt file); they were skipped",
                    path=self.path,
                    where=f"first in the record at byte {self._orphan_offset}",
                )
                self._orphans = 0

    def _records(
        self,
        handle: io.BufferedReader,
        topics: Container[str] | None,
        stop: Callable[[], bool] | None,
    ) -> Iterator[RawMessage]:
        size = os.fstat(handle.fileno()).st_size
        magic = handle.read(len(MAGIC))
        if magic != MAGIC:
            if len(magic) < len(MAGIC) and MAGIC.startswith(magic):
                self._cut(size)
            raise LogReadError(
                "not an MCAP file (it does not start with the MCAP magic bytes); pass an"
                " .mcap file, a rosbag2 folder or a CSV log",
                path=self.path,
                where="byte 0",
            )
        offset = len(MAGIC)
        while True:
            head = handle.read(_RECORD_HEAD.size)
            if len(head) < _RECORD_HEAD.size:
                self._cut(size)
            opcode, length = _RECORD_HEAD.unpack(head)
            if not _is_opcode(opcode):
                self._garbage(head, opcode, offset)
            start = offset + _RECORD_HEAD.size
            if length > size - start:
                self._cut(size)
            if opcode in _READ_OPCODES:
                body = handle.read(length)
                if len(body) < length:
                    self._cut(offset + _RECORD_HEAD.size + len(body))
            else:
                handle.seek(length, os.SEEK_CUR)
                body = b""
            if opcode == Opcode.CHUNK:
                yield from self._chunk(body, offset, topics)
            elif opcode == Opcode.MESSAGE:
                found = self._inner_records(body, offset, topics, whole=False)
                yield from found
            elif opcode in (Opcode.SCHEMA, Opcode.CHANNEL):
                self._definition(opcode, body, offset)
            elif opcode == Opcode.DATA_END:
                self._data_end = True
            elif opcode == Opcode.FOOTER:
                if handle.read(len(MAGIC)) != MAGIC:
                    self.problems.report(
                        f"truncated at byte {size} after the footer (the closing magic bytes are"
                        f" missing); all {self.message_count} messages were read",
                        path=self.path,
                    )
                return
            offset = start + length
            if stop is not None and stop():
                return

    def _cut(self, size: int) -> NoReturn:
        """Report a file that ends before its footer, then stop the pass."""
        if self._data_end:
            message = (
                f"truncated at byte {size} after the data section; all {self.message_count}"
                " messages were read, only the index is lost"
            )
        else:
            message = (
                f"truncated at byte {size}; read {self.message_count} messages; the rest is lost"
            )
        self.problems.report(message, path=self.path)
        raise _StopScanError

    def _garbage(self, head: bytes, opcode: int, offset: int) -> NoReturn:
        """Report data that is no MCAP record (zeros, garbage), then stop the pass."""
        what = "zero-filled data" if head == bytes(len(head)) else "garbage"
        self.problems.report(
            f"{what} from here on (no MCAP record has opcode {opcode:#04x}); read"
            f" {self.message_count} messages; the rest is lost",
            path=self.path,
            where=f"byte {offset}",
        )
        raise _StopScanError

    def _corrupt(self, what: str, offset: int) -> NoReturn:
        self.problems.report(
            f"{what} is corrupt; read {self.message_count} messages; the rest is lost",
            path=self.path,
            where=f"byte {offset}",
        )
        raise _StopScanError

    def _definition(self, opcode: int, body: bytes, offset: int) -> None:
        try:
            stream = ReadDataStream(io.BytesIO(body))
            if opcode == Opcode.SCHEMA:
                schema = Schema.read(stream)
                self.schemas[schema.id] = schema
            else:
                channel = Channel.read(stream)
                self.channels[channel.id] = channel
                if self._on_channel is not None:
                    self._on_channel(channel, self.schemas.get(channel.schema_id))
        except _PARSE_ERRORS:
            kind = "schema" if opcode == Opcode.SCHEMA else "channel"
            self._corrupt(f"the {kind} record", offset)

    def _chunk(
        self, body: bytes, offset: int, topics: Container[str] | None
    ) -> Iterator[RawMessage]:
        where = f"chunk at byte {offset}"
        try:
            chunk = Chunk.read(ReadDataStream(io.BytesIO(body)))
        except _PARSE_ERRORS:
            self._corrupt(f"the {where}", offset)
        if chunk.compression not in KNOWN_COMPRESSIONS:
            raise LogReadError(
                f"chunk compression '{printable(chunk.compression)}' is not supported (zstd, lz4"
                " or none); re-encode the file with one of those (e.g. with the mcap CLI)",
                path=self.path,
                where=where,
            )
        try:
            stream, length = get_chunk_data_stream(chunk)
            data = stream.read(length) if length else b""
        except Exception as err:  # zstandard and lz4 raise their own error types
            self.problems.report(
                f"cannot decompress the chunk ({chunk.compression}: {printable(err, 200)}); its"
                " messages are lost, the rest of the file is read",
                path=self.path,
                where=where,
            )
            return
        verified = False
        if chunk.uncompressed_crc:
            crc = zlib.crc32(data)
            verified = crc == chunk.uncompressed_crc
            if not verified:
                message = (
                    f"CRC mismatch (stored {chunk.uncompressed_crc:#010x}, computed"
                    f" {crc:#010x}): the chunk is corrupt"
                )
                if self.validate_crc:
                    raise LogReadError(
                        f"{message}; the file is damaged, re-copy or re-record it (without"
                        " validate_crc the messages that still decode are read)",
                        path=self.path,
                        where=where,
                    )
                self.problems.report(
                    f"{message}; read what decodes, values from it may be wrong",
                    path=self.path,
                    where=where,
                )
        # Unverified data (no CRC, or a mismatch) may hold a damaged log time: one far-future
        # stamp would stretch the replay over days and push every later message out of order.
        # The chunk record states its messages' time range; messages outside it are dropped.
        time_range = (
            None
            if verified or chunk.message_start_time > chunk.message_end_time
            else (chunk.message_start_time, chunk.message_end_time)
        )
        yield from self._inner_records(data, offset, topics, whole=True, time_range=time_range)

    def _inner_records(
        self,
        data: bytes,
        offset: int,
        topics: Container[str] | None,
        *,
        whole: bool,
        time_range: tuple[int, int] | None = None,
    ) -> list[RawMessage]:
        """Parse a chunk's records (``whole``) or one top-level message record's body.

        Messages whose log time is outside ``time_range`` (ns, inclusive) are skipped and
        reported once for the chunk.  The messages come back sorted by log time.
        """
        spans = self._chunk_records(data, offset) if whole else [(Opcode.MESSAGE, 0, len(data))]
        found, outside = self._messages(data, spans, offset, topics, time_range)
        if outside:
            assert time_range is not None
            low, high = time_range
            self.problems.report(
                f"skipped {outside} messages whose log time lies outside the chunk's time range"
                f" ({low / 1e9:.9g} to {high / 1e9:.9g} s): the chunk is damaged",
                path=self.path,
                where=f"chunk at byte {offset}",
            )
        if any(a.log_time > b.log_time for a, b in itertools.pairwise(found)):
            found.sort(key=lambda m: m.log_time)
        return found

    def _chunk_records(self, data: bytes, offset: int) -> list[tuple[int, int, int]]:
        """The records of decompressed chunk data; a corrupt tail is reported and dropped."""
        spans = _chunk_spans(data)
        if spans and spans[-1][0] < 0:
            spans = spans[:-1]
            self.problems.report(
                "records inside the chunk are corrupt; the rest of the chunk is lost",
                path=self.path,
                where=f"chunk at byte {offset}",
            )
        return spans

    def _messages(
        self,
        data: bytes,
        spans: Sequence[tuple[int, int, int]],
        offset: int,
        topics: Container[str] | None,
        time_range: tuple[int, int] | None,
    ) -> tuple[list[RawMessage], int]:
        """The messages on ``topics`` among ``spans`` (schema and channel records are taken
        in on the way), and how many were outside ``time_range``.  The hot loop of reading."""
        found: list[RawMessage] = []
        outside = 0
        low, high = time_range if time_range is not None else (0, 0)
        channels = self.channels
        schemas = self.schemas
        counting = self.tally is not None
        head_size = _MESSAGE_HEAD.size
        earliest = self.first_log_time
        # As plain ints and locals: an enum member's lookup was 0.1 us a record, and a
        # NamedTuple's constructor is a Python function (tuple.__new__ makes the same object).
        message, definitions = int(Opcode.MESSAGE), (int(Opcode.SCHEMA), int(Opcode.CHANNEL))
        new = tuple.__new__
        for opcode, start, end in spans:
            if opcode == message:
                if end - start < head_size:
                    continue
                channel_id, _, log_time, _ = _MESSAGE_HEAD.unpack_from(data, start)
                self.message_count += 1
                if time_range is not None and not low <= log_time <= high:
                    outside += 1
                    continue
                channel = channels.get(channel_id)
                if channel is None:
                    self._orphan(offset)
                    continue
                if earliest is None or log_time < earliest:
                    earliest = log_time
                    self.first_log_time = log_time
                if counting:
                    self._count(channel_id, log_time)
                if topics is None or channel.topic in topics:
                    schema = schemas.get(channel.schema_id)
                    payload = data[start + head_size : end]
                    found.append(new(RawMessage, (channel, schema, log_time, payload, offset)))
            elif opcode in definitions:
                self._definition(opcode, data[start:end], offset)
        return found, outside

    def _orphan(self, offset: int) -> None:
        """Count a message whose channel id has no channel record (reported at the end)."""
        if not self._orphans:
            self._orphan_offset = offset
        self._orphans += 1

    def _count(self, channel_id: int, log_time: int) -> None:
        """Add a message to ``tally``: [count, first, last log time in ns] per channel."""
        assert self.tally is not None
        entry = self.tally.get(channel_id)
        if entry is None:
            self.tally[channel_id] = [1, log_time, log_time]
        else:
            entry[0] += 1
            entry[1] = min(entry[1], log_time)
            entry[2] = max(entry[2], log_time)


def _chunk_spans(data: bytes) -> list[tuple[int, int, int]]:
    """(opcode, body start, body end) of each record in decompressed chunk data.

    A last entry with opcode -1 marks a corrupt tail (a record running past the end).
    """
    spans: list[tuple[int, int, int]] = []
    position = 0
    end = len(data)
    unpack_head = _RECORD_HEAD.unpack_from
    head_size = _RECORD_HEAD.size
    opcodes = _OPCODES
    append = spans.append
    while position < end:
        if end - position < head_size:
            append((-1, position, end))
            break
        opcode, length = unpack_head(data, position)
        start = position + head_size
        if length > end - start or opcode not in opcodes:
            append((-1, position, end))
            break
        append((opcode, start, start + length))
        position = start + length
    return spans


def collect_channels(
    files: Sequence[McapFile],
    *,
    validate_crc: bool,
    wanted: Sequence[str] = (),
) -> tuple[TopicChannels, list[str]]:
    """Every channel of ``files`` by topic, and notes on how they were found.

    A file with an intact summary gives its channels from the summary; others are scanned
    from the start, stopping once every topic in ``wanted`` has been seen (so a file is read
    to its end only when a wanted topic is missing).
    """
    topics: TopicChannels = {}
    notes: list[str] = []

    def add(channel: Channel, schema: Schema | None) -> None:
        topics.setdefault(channel.topic, []).append((channel, schema))

    def done() -> bool:
        return bool(wanted) and all(topic in topics for topic in wanted)

    for mcap in files:
        mcap.load()
        if mcap.summary is not None:
            for channel in mcap.summary.channels.values():
                add(channel, mcap.summary.schemas.get(channel.schema_id))
        else:
            if mcap.summary_note:
                notes.append(f"{mcap.path.name}: {mcap.summary_note}")
            scan = FileScan(mcap, Problems(mcap.path, [], strict=False), validate_crc=validate_crc)
            for _ in scan.messages((), stop=done, on_channel=add):
                pass
        if done():
            break
    return topics, notes
