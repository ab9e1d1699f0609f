"""The bulk MCAP writer against its oracle, ``mcap.writer.Writer``: the same bytes."""

from __future__ import annotations

import io
import struct
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap import records
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter

from wmr_limit.io import writers
from wmr_limit.io._mcap_out import ChunkedMcapWriter, Compression, McapChannel, McapSchema

_TYPES = {"none": CompressionType.NONE, "zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4}

Message = tuple[int, int, int, int, bytes]


def mcap_writer_bytes(
    definitions: list[McapSchema | McapChannel],
    batches: list[list[Message]],
    chunk_size: int,
    compression: Compression,
) -> bytes:
    stream = io.BytesIO()
    writer = McapWriter(
        stream, chunk_size=chunk_size, compression=_TYPES[compression], enable_crcs=True
    )
    writer.start(profile="ros2", library="wmr-limit")
    for item in definitions:
        if isinstance(item, McapSchema):
            writer.register_schema(name=item.name, encoding=item.encoding, data=item.data)
        else:
            writer.register_channel(
                topic=item.topic,
                message_encoding=item.message_encoding,
                schema_id=item.schema_id,
                metadata=dict(item.metadata),
            )
    for batch in batches:
        for channel_id, sequence, log_time, publish_time, data in batch:
            writer.add_message(
                channel_id,
                log_time=log_time,
                data=data,
                publish_time=publish_time,
                sequence=sequence,
            )
    writer.finish()  # type: ignore[no-untyped-call]
    return stream.getvalue()


def bulk_bytes(
    definitions: list[McapSchema | McapChannel],
    batches: list[list[Message]],
    chunk_size: int,
    compression: Compression,
    *,
    batched: bool = False,
) -> bytes:
    """The file :class:`ChunkedMcapWriter` writes, given the batches by ``add_messages`` or
    (``batched``) by ``add_batch``."""
    stream = io.BytesIO()
    writer = ChunkedMcapWriter(
        stream,
        profile="ros2",
        library="wmr-limit",
        definitions=definitions,
        chunk_size=chunk_size,
        compression=compression,
    )
    for batch in batches:
        if batched:
            writer.add_batch(*batch_fields(batch))
        else:
            writer.add_messages(iter(batch))
    writer.finish()
    return stream.getvalue()


def batch_fields(
    batch: list[Message],
) -> tuple[list[int], list[int], list[int], list[int], list[bytes]]:
    """A batch of messages as :meth:`ChunkedMcapWriter.add_batch` takes them."""
    return (
        [m[0] for m in batch],
        [m[1] for m in batch],
        [m[2] for m in batch],
        [m[3] for m in batch],
        [m[4] for m in batch],
    )


SCHEMAS: list[McapSchema | McapChannel] = [
    McapSchema("geometry_msgs/msg/Twist", "ros2msg", b"Vector3 linear\nVector3 angular\n"),
    McapSchema("wmr_limit.LimiterDiagnostics", "jsonschema", b'{"type": "object"}'),
]

File = tuple[list[McapSchema | McapChannel], list[list[Message]], int, Compression]


@st.composite
def files(draw: st.DrawFn) -> File:
    """Schemas and channels in any order (a channel names an earlier schema or none), then
    batches of messages on the channels, a chunk size, a compression."""
    definitions: list[McapSchema | McapChannel] = []
    schemas = channels = 0
    for is_schema in draw(st.lists(st.booleans(), min_size=1, max_size=6)):
        if is_schema:
            definitions.append(
                McapSchema(
                    draw(st.text(max_size=8)),
                    draw(st.sampled_from(["ros2msg", "jsonschema", ""])),
                    draw(st.binary(max_size=40)),
                )
            )
            schemas += 1
        else:
            definitions.append(
                McapChannel(
                    draw(st.text(min_size=1, max_size=12)),
                    draw(st.sampled_from(["cdr", "json"])),
                    draw(st.integers(0, schemas)),
                    draw(st.dictionaries(st.text(max_size=5), st.text(max_size=5), max_size=2)),
                )
            )
            channels += 1
    if not channels:
        definitions.append(McapChannel("/only", "json", 0))
        channels = 1
    message = st.tuples(
        st.integers(1, channels),
        st.integers(0, 2**32 - 1),
        st.integers(0, 2**64 - 1),
        st.integers(0, 2**64 - 1),
        st.binary(max_size=120),
    )
    batches = draw(st.lists(st.lists(message, max_size=40), max_size=4))
    chunk_size = draw(st.integers(0, 1500))
    compression: Compression = draw(st.sampled_from(["none", "zstd", "lz4"]))
    return definitions, batches, chunk_size, compression


@settings(max_examples=300, deadline=None)
@given(files())
def test_bytes_are_mcap_writers(file: File) -> None:
    definitions, batches, chunk_size, compression = file
    expected = mcap_writer_bytes(definitions, batches, chunk_size, compression)
    assert bulk_bytes(definitions, batches, chunk_size, compression) == expected
    batched = bulk_bytes(definitions, batches, chunk_size, compression, batched=True)
    assert batched == expected


@settings(max_examples=100, deadline=None)
@given(files(), st.data())
def test_batches_split_anywhere_give_the_same_bytes(file: File, data: st.DataObject) -> None:
    """add_batch and add_messages mixed, the messages cut into batches anywhere (a chunk
    goes on from one batch into the next)."""
    definitions, batches, chunk_size, compression = file
    expected = mcap_writer_bytes(definitions, batches, chunk_size, compression)
    messages = [m for batch in batches for m in batch]
    cuts = sorted(data.draw(st.lists(st.integers(0, len(messages)), max_size=6)))
    pieces = [messages[a:b] for a, b in zip([0, *cuts], [*cuts, len(messages)], strict=True)]
    stream = io.BytesIO()
    writer = ChunkedMcapWriter(
        stream,
        profile="ros2",
        library="wmr-limit",
        definitions=definitions,
        chunk_size=chunk_size,
        compression=compression,
    )
    for piece in pieces:
        if data.draw(st.booleans()):
            writer.add_batch(*batch_fields(piece))
        else:
            writer.add_messages(iter(piece))
    writer.finish()
    assert stream.getvalue() == expected


def test_times_and_sequences_at_the_top_of_their_ranges() -> None:
    """u64 times from 2**63 up, given as numpy's uint64 (as write_commands_mcap gives them)
    or as ints, and the largest sequence: the bytes of add_messages and of mcap's Writer."""
    definitions: list[McapSchema | McapChannel] = [SCHEMAS[0], McapChannel("/cmd", "cdr", 1)]
    top = 2**64 - 1
    messages = [
        (1, 0, 2**63, 2**63, b"a"),
        (1, 2**32 - 1, top, top - 1, b"bb"),
        (1, 5, 7, top, b""),
    ]
    expected = mcap_writer_bytes(definitions, [messages], 1024, "none")
    assert bulk_bytes(definitions, [messages], 1024, "none", batched=True) == expected
    stream = io.BytesIO()
    writer = ChunkedMcapWriter(
        stream,
        profile="ros2",
        library="wmr-limit",
        definitions=definitions,
        chunk_size=1024,
        compression="none",
    )
    ids, sequences, log_times, publish_times, payloads = batch_fields(messages)
    writer.add_batch(
        np.array(ids, dtype=np.uint16),
        np.array(sequences, dtype=np.uint32),
        np.array(log_times, dtype=np.uint64),
        np.array(publish_times, dtype=np.uint64),
        payloads,
    )
    writer.finish()
    assert stream.getvalue() == expected


@pytest.mark.parametrize("over", [-1, 0, 1])
def test_a_chunk_filled_to_its_size_exactly(over: int) -> None:
    """A chunk closes after the message that takes it *over* its size, not the one that
    fills it (records ending one byte short of, at, and one byte over the size)."""
    definitions: list[McapSchema | McapChannel] = [SCHEMAS[0], McapChannel("/cmd", "cdr", 1)]
    chunk_size = 400
    probe = ChunkedMcapWriter(
        io.BytesIO(), profile="ros2", library="wmr-limit", definitions=definitions
    )
    records = probe._count  # the schema and channel records open the first chunk
    first = chunk_size - records - 31 + over  # 31: a message record's fixed part
    messages = [(1, 0, 10, 10, b"a" * first), (1, 1, 20, 20, b"b" * 50), (1, 2, 30, 30, b"c")]
    expected = mcap_writer_bytes(definitions, [messages], chunk_size, "none")
    for batches in ([messages], [messages[:1], messages[1:]]):  # (a batch ending there, too)
        for batched in (False, True):
            written = bulk_bytes(definitions, batches, chunk_size, "none", batched=batched)
            assert written == expected
    summary = make_reader(io.BytesIO(expected)).get_summary()
    assert summary is not None
    # The first chunk ends with the first message only where that took it over its size.
    assert summary.chunk_indexes[0].message_end_time == (10 if over == 1 else 20)


def test_a_long_stream_in_many_chunks_reads_back() -> None:
    definitions = [
        SCHEMAS[0],
        McapChannel("/cmd", "cdr", 1),
        SCHEMAS[1],
        McapChannel("/wmr/limiter", "json", 2),
    ]
    messages: list[Message] = []
    for k in range(5000):
        stamp = 1_000_000_000 + 10_000_000 * k
        messages.append((1, k, stamp, stamp, bytes([k % 251]) * 48))
        messages.append((2, k, stamp, stamp, b'{"k":%d}' % k * 20))
    batches = [messages[:3001], messages[3001:]]
    expected = mcap_writer_bytes(definitions, batches, 64 * 1024, "zstd")
    written = bulk_bytes(definitions, batches, 64 * 1024, "zstd")
    assert written == expected
    reader = make_reader(io.BytesIO(written))
    summary = reader.get_summary()
    assert summary is not None and summary.statistics is not None
    assert summary.statistics.message_count == 10_000
    assert len(summary.chunk_indexes) > 10
    read = [(m.channel_id, m.sequence, m.log_time, m.data) for _, _, m in reader.iter_messages()]
    assert read == sorted(((c, s, t, d) for c, s, t, _, d in messages), key=lambda m: (m[2], m[0]))


def test_no_messages_writes_no_chunk() -> None:
    definitions = [*SCHEMAS, McapChannel("/cmd", "cdr", 1)]
    for compression in ("none", "zstd"):
        expected = mcap_writer_bytes(definitions, [], 1024, compression)
        assert bulk_bytes(definitions, [[]], 1024, compression) == expected


def test_bad_input_is_refused() -> None:
    stream = io.BytesIO()
    with pytest.raises(ValueError, match="no schema 3"):
        ChunkedMcapWriter(
            stream, profile="", library="", definitions=[*SCHEMAS, McapChannel("/a", "", 3)]
        )
    writer = ChunkedMcapWriter(
        stream, profile="", library="", definitions=[*SCHEMAS, McapChannel("/a", "", 1)]
    )
    with pytest.raises(ValueError, match="no channel 2"):
        writer.add_messages([(2, 0, 0, 0, b"")])
    with pytest.raises(ValueError, match="no channel 2"):
        writer.add_batch([1, 2], [0, 0], [0, 0], [0, 0], [b"", b""])
    with pytest.raises(ValueError, match="no channel 0"):
        writer.add_batch([0], [0], [0], [0], [b""])
    with pytest.raises(ValueError, match="shape"):
        writer.add_batch([1], [0, 1], [0], [0], [b""])
    for fields in (
        ([1], [2**32], [0], [0]),
        ([1], [-1], [0], [0]),
        ([1], [0], [2**64], [0]),
        ([1], [0], [-1], [0]),
        ([1], [0], [0], [2**64 + 5]),
        ([1], [2**63], [0], [0]),
    ):
        with pytest.raises(struct.error, match="out of range"):
            writer.add_batch(*fields, [b""])
        with pytest.raises(struct.error):  # (the same refusal, one message at a time)
            writer.add_messages([(*(f[0] for f in fields), b"")])  # type: ignore[arg-type]
    for not_integers in ([1.5], np.array([1.9]), ["7"]):
        with pytest.raises(struct.error, match="not an integer"):
            writer.add_batch([1], not_integers, [0], [0], [b""])  # type: ignore[arg-type]
        with pytest.raises(struct.error, match="not an integer"):
            writer.add_messages([(1, not_integers[0], 0, 0, b"")])  # type: ignore[list-item]
    writer.finish()
    with pytest.raises(ValueError, match="finished already"):
        writer.finish()


@pytest.mark.parametrize(
    ("encoding", "message_type", "first"),
    [
        ("ros2", "geometry_msgs/msg/Twist", 0),
        ("ros2", "geometry_msgs/msg/TwistStamped", 0),
        ("json", "wmr_limit.ChassisCommand", 0),
        # Log times from 2**63 ns up, to the last u64 (TwistStamped's int32 seconds cannot).
        ("ros2", "geometry_msgs/msg/Twist", 2**63),
        ("json", "wmr_limit.ChassisCommand", 2**64 - 1 - 10_000_000 * 2999),
    ],
)
def test_commands_file_is_what_mcaps_writer_writes(
    tmp_path: Path, encoding: str, message_type: str, first: int
) -> None:
    """write_commands_mcap's file, rewritten record by record by mcap's Writer with the
    options it documents, gives the same bytes."""
    ticks = 3000
    stamps = [first + 10_000_000 * k for k in range(ticks)]
    commands = np.column_stack(
        [np.sin(np.arange(ticks)), np.cos(np.arange(ticks)), 0.1 * np.arange(ticks)]
    )
    diagnostics = [b'{"k":%d,"pad":"%s"}' % (k, b"x" * (k % 97)) for k in range(ticks)]
    path = tmp_path / "commands.mcap"
    writers.write_commands_mcap(
        path,
        encoding=encoding,
        topic="/cmd_limited",
        message_type=message_type,
        log_times_ns=stamps,
        commands=commands,
        diagnostics=diagnostics,
        chunk_size=64 * 1024,
    )
    written = path.read_bytes()
    again = io.BytesIO()
    writer = McapWriter(again, chunk_size=64 * 1024, compression=CompressionType.ZSTD)
    header = None
    for record in StreamReader(io.BytesIO(written), skip_magic=False).records:
        if isinstance(record, records.DataEnd):
            break  # the summary repeats the schemas and channels
        if isinstance(record, records.Header):
            header = record
            writer.start(profile=record.profile, library=record.library)
        elif isinstance(record, records.Schema):
            assert writer.register_schema(record.name, record.encoding, record.data) == record.id
        elif isinstance(record, records.Channel):
            channel_id = writer.register_channel(
                record.topic, record.message_encoding, record.schema_id, record.metadata
            )
            assert channel_id == record.id
        elif isinstance(record, records.Message):
            writer.add_message(
                record.channel_id,
                record.log_time,
                record.data,
                record.publish_time,
                record.sequence,
            )
    writer.finish()  # type: ignore[no-untyped-call]
    assert header is not None and header.library == "wmr-limit"
    assert again.getvalue() == written


def test_log_times_beyond_u64_are_refused_with_the_value(tmp_path: Path) -> None:
    bad_times: list[Any] = [[0, 2**64], [0, -1], np.array([0, -1, -2], dtype=np.int64)]
    for times, bad in zip(bad_times, (2**64, -1, -1), strict=True):
        with pytest.raises(ValueError, match=f"got {bad} ns"):
            writers.write_commands_mcap(
                tmp_path / "commands.mcap",
                encoding="json",
                topic="/cmd_limited",
                message_type="wmr_limit.ChassisCommand",
                log_times_ns=times,
                commands=np.zeros((len(times), 3)),
                diagnostics=[],
            )
    assert not (tmp_path / "commands.mcap").exists()


@pytest.mark.parametrize(
    "message_type", ["geometry_msgs/msg/Twist", "geometry_msgs/msg/TwistStamped"]
)
@pytest.mark.parametrize("dtype", [np.int64, np.uint64])
def test_log_times_as_an_integer_array_write_the_same_file(
    tmp_path: Path, message_type: str, dtype: Any
) -> None:
    """An integer array of log times gives the file the same times as Python ints give."""
    ticks = 5000  # more than one block of the writer
    stamps = [1_700_000_000_000_000_000 + 10_000_000 * k for k in range(ticks)]
    commands = np.column_stack([np.sin(np.arange(ticks)), np.zeros(ticks), np.ones(ticks)])
    files = []
    for name, times in (("ints", stamps), ("array", np.array(stamps, dtype=dtype))):
        writers.write_commands_mcap(
            tmp_path / f"{name}.mcap",
            encoding="ros2",
            topic="/cmd_limited",
            message_type=message_type,
            log_times_ns=times,
            commands=commands,
            diagnostics=[b"{}"] * ticks,
        )
        files.append((tmp_path / f"{name}.mcap").read_bytes())
    assert files[0] == files[1]


def _compressing_threads() -> list[str]:
    import threading

    return [t.name for t in threading.enumerate() if t.name.startswith("wmr-limit-mcap")]


def test_a_failed_compression_is_raised_where_the_writer_is_called(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A chunk is compressed on a thread of its own while the next fills: its error comes
    out of add_messages or finish (the same exception, for the same wording), and leaving
    the writer's block stops the thread."""
    import wmr_limit.io._mcap_out as mcap_out

    real = mcap_out._compress
    calls: list[int] = []

    def full(data: bytes, compression: Compression) -> tuple[str, bytes]:
        calls.append(1)
        if len(calls) == 2:
            raise OSError(28, "No space left on device")
        return real(data, compression)

    monkeypatch.setattr(mcap_out, "_compress", full)
    definitions = [*SCHEMAS, McapChannel("/cmd", "cdr", 1)]
    messages = [(1, k, k, k, bytes(100)) for k in range(100)]
    stream = io.BytesIO()
    with (
        pytest.raises(OSError, match="No space left"),
        ChunkedMcapWriter(
            stream, profile="", library="", definitions=definitions, chunk_size=1000
        ) as writer,
    ):
        writer.add_messages(iter(messages))
        writer.finish()
    assert len(calls) == 2
    assert _compressing_threads() == []


def test_leaving_the_writer_early_stops_its_thread() -> None:
    definitions = [*SCHEMAS, McapChannel("/cmd", "cdr", 1)]

    def interrupted() -> Iterator[Message]:
        for k in range(100):
            yield 1, k, k, k, bytes(100)
        raise KeyboardInterrupt

    stream = io.BytesIO()
    with (
        pytest.raises(KeyboardInterrupt),
        ChunkedMcapWriter(
            stream, profile="", library="", definitions=definitions, chunk_size=1000
        ) as writer,
    ):
        writer.add_messages(interrupted())
    assert _compressing_threads() == []
    size = len(stream.getvalue())
    writer.close()  # again: nothing happens
    assert len(stream.getvalue()) == size
