"""Damaged MCAP files: truncation anywhere, CRC mismatches, bad chunks, missing summaries."""

from __future__ import annotations

import io
from pathlib import Path

import pytest
from iohelpers import ROBOT, assert_samples_equal, make_log, merged, read_samples, write_json
from mcap.reader import make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import IndexType

from wmr_limit.errors import LogReadError
from wmr_limit.io import writers
from wmr_limit.io.base import CommandSample
from wmr_limit.io.detect import open_log


def _log(
    tmp_path: Path, kind: str, compression: writers.Compression = "none"
) -> tuple[Path, list[object]]:
    commands, states = make_log(150)
    path = tmp_path / "full.mcap"
    write = writers.write_log_mcap_json if kind == "json" else writers.write_log_mcap_ros2
    write(path, ROBOT, commands, states, chunk_size=2048, compression=compression)
    return path, merged(commands, states)  # type: ignore[return-value]


def _chunks(data: bytes) -> list[tuple[int, int, int]]:
    """(start offset, end offset, message count) of each chunk, from the summary."""
    summary = make_reader(io.BytesIO(data)).get_summary()
    assert summary is not None
    indexes = sorted(summary.chunk_indexes, key=lambda i: i.chunk_start_offset)
    chunks = [
        r for r in StreamReader(io.BytesIO(data), emit_chunks=True).records if isinstance(r, Chunk)
    ]
    assert len(chunks) == len(indexes)
    return [
        (
            index.chunk_start_offset,
            index.chunk_start_offset + index.chunk_length,
            sum(isinstance(r, Message) for r in breakup_chunk(chunk)),
        )
        for index, chunk in zip(indexes, chunks, strict=True)
    ]


@pytest.mark.parametrize("kind", ["json", "ros2"])
def test_truncated_anywhere_recovers_whole_chunks(tmp_path: Path, kind: str) -> None:
    full, expected = _log(tmp_path, kind)
    data = full.read_bytes()
    chunks = _chunks(data)
    assert len(chunks) >= 8
    # The DataEnd record (13 bytes) ends where the summary section starts (see the footer).
    summary_start = int.from_bytes(data[-8 - 20 : -8 - 12], "little")
    data_end = summary_start - 13
    cuts = sorted(
        {
            *range(1, 40),
            *range(40, len(data), 211),
            *(edge + d for _, edge, _ in chunks for d in (-1, 0, 1)),
            *range(len(data) - 80, len(data)),
            *range(data_end - 2, summary_start + 2),
        }
    )
    cut_path = tmp_path / "cut.mcap"
    recovered_some = 0
    for cut in cuts:
        cut_path.write_bytes(data[:cut])
        readable = sum(n for _, end, n in chunks if end <= cut)
        try:
            reader = open_log(cut_path, ROBOT)
        except LogReadError as err:
            # Nothing usable: the cut came before the chunk that defines the channels.
            assert readable == 0, cut
            assert "truncated" in str(err), (cut, str(err))
            continue
        with reader:
            samples = list(reader.samples())
            info = reader.info()
        assert len(samples) == readable, cut
        assert_samples_equal(samples, expected[:readable])  # type: ignore[arg-type]
        assert len(reader.warnings) == 1, (cut, reader.warnings)
        warning = reader.warnings[0]
        if cut >= summary_start:  # the DataEnd record was complete
            assert f"truncated at byte {cut} after the " in warning
            assert f"all {readable} messages were read" in warning
        else:
            assert f"truncated at byte {cut}; read {readable} messages; the rest is lost" in warning
        recovered_some += readable > 0
        with pytest.raises(LogReadError, match=f"truncated at byte {cut}.*strict mode"):
            read_samples(cut_path, strict=True)
        assert sum(t.count for t in info.topics) == readable
        assert any("truncated" in note for note in info.notes)
    assert recovered_some > len(cuts) // 2


def test_empty_and_magic_only_files(tmp_path: Path) -> None:
    path = tmp_path / "x.mcap"
    path.write_bytes(b"")
    with pytest.raises(LogReadError, match="the file is empty"):
        open_log(path, ROBOT)
    path.write_bytes(b"\x89MCAP0\r\n")
    with pytest.raises(
        LogReadError, match=r"no command topic '/cmd_vel'.*no topics at all.*truncated"
    ):
        open_log(path, ROBOT)


def test_crc_mismatch(tmp_path: Path) -> None:
    full, expected = _log(tmp_path, "json")
    data = bytearray(full.read_bytes())
    chunks = _chunks(bytes(data))
    start, end, _ = chunks[3]
    at = data.index(b'"vx":', start) + 5
    assert at < end
    original = bytes(data[at : at + 3])
    data[at : at + 3] = b"-99" if not original.startswith(b"-") else b"999"
    path = tmp_path / "crc.mcap"
    path.write_bytes(bytes(data))
    with pytest.raises(LogReadError, match=f"chunk at byte {start}: CRC mismatch") as caught:
        read_samples(path, validate_crc=True)
    assert "re-copy or re-record" in str(caught.value)
    with open_log(path, ROBOT) as reader:
        samples = list(reader.samples())
    assert len(samples) == len(expected)
    changed = [
        i
        for i, (a, b) in enumerate(zip(samples, expected, strict=True))
        if isinstance(a, CommandSample) and a[1:] != b[1:]  # type: ignore[index]
    ]
    assert len(changed) == 1  # the one edited value, read as it decodes
    del samples[changed[0]], expected[changed[0]]
    assert_samples_equal(samples, expected)  # type: ignore[arg-type]
    assert len(reader.warnings) == 1
    assert f"chunk at byte {start}: CRC mismatch" in reader.warnings[0]
    assert "read what decodes" in reader.warnings[0]
    with pytest.raises(LogReadError, match=r"CRC mismatch.*strict"):
        read_samples(path, strict=True)


def test_undecompressable_chunk_is_skipped(tmp_path: Path) -> None:
    full, expected = _log(tmp_path, "ros2", compression="zstd")
    data = bytearray(full.read_bytes())
    chunks = _chunks(bytes(data))
    start, end, lost = chunks[2]
    middle = (start + end) // 2
    data[middle : middle + 32] = bytes(32)
    path = tmp_path / "bad.mcap"
    path.write_bytes(bytes(data))
    with open_log(path, ROBOT) as reader:
        samples = list(reader.samples())
    assert len(reader.warnings) >= 1
    assert f"chunk at byte {start}" in reader.warnings[0]
    before = sum(n for _, _, n in chunks[:2])
    assert_samples_equal(samples[:before], expected[:before])  # type: ignore[arg-type]
    assert_samples_equal(samples[-10:], expected[-10:])  # type: ignore[arg-type]
    assert len(samples) >= len(expected) - lost


def test_unknown_chunk_compression_is_an_error(tmp_path: Path) -> None:
    full, _ = _log(tmp_path, "json", compression="lz4")
    data = full.read_bytes()
    first = _chunks(data)[0][0]
    path = tmp_path / "odd.mcap"
    path.write_bytes(data.replace(b"\x03\x00\x00\x00lz4", b"\x03\x00\x00\x00brz"))
    with pytest.raises(
        LogReadError, match=f"chunk at byte {first}: chunk compression 'brz' is not supported"
    ):
        read_samples(path)


@pytest.mark.parametrize("chunked", [True, False])
def test_file_without_summary(tmp_path: Path, chunked: bool) -> None:
    commands, _ = make_log(80)
    messages = [
        (
            "/wmr/cmd",
            "wmr_limit.ChassisCommand",
            {"vx": c.vx, "vy": c.vy, "omega": c.omega},
            round(c.t * 1e9),
        )
        for c in commands
    ]
    indexed = tmp_path / "indexed.mcap"
    bare = tmp_path / "bare.mcap"
    write_json(indexed, messages)
    write_json(
        bare,
        messages,
        index_types=IndexType.NONE,
        repeat_channels=False,
        repeat_schemas=False,
        use_statistics=False,
        use_summary_offsets=False,
        use_chunking=chunked,
        chunk_size=1024,
    )
    with bare.open("rb") as handle:
        assert make_reader(handle).get_summary() is None
    with open_log(bare, ROBOT) as reader, open_log(indexed, ROBOT) as other:
        assert reader.format == "mcap-json"
        assert_samples_equal(reader.samples(), commands)
        assert reader.warnings == []
        info, reference = reader.info(), other.info()
    assert info.topics == reference.topics
    assert (info.start_time, info.end_time) == (reference.start_time, reference.end_time)
    assert any("no summary section" in note for note in info.notes)


def test_garbage_after_the_magic(tmp_path: Path) -> None:
    path = tmp_path / "x.mcap"
    path.write_bytes(b"\x89MCAP0\r\n" + bytes(range(256)) * 4)
    with pytest.raises(LogReadError, match="no command topic"):
        open_log(path, ROBOT)


def test_reading_twice_gives_the_same_warnings(tmp_path: Path) -> None:
    full, _ = _log(tmp_path, "ros2")
    data = full.read_bytes()
    path = tmp_path / "cut.mcap"
    path.write_bytes(data[: len(data) // 2])
    with open_log(path, ROBOT) as reader:
        first = list(reader.samples())
        warnings = list(reader.warnings)
        assert first and warnings
        assert_samples_equal(reader.samples(), first)  # type: ignore[arg-type]
        assert reader.warnings == warnings
    assert isinstance(first[0], CommandSample)
