"""Recognised but unreadable bags and files: each error names the format and the fix."""

from __future__ import annotations

import gzip
import shutil
import struct
from pathlib import Path

import pytest
from iohelpers import ROBOT, read_samples
from rosbag_helpers import recording, write_bag

from wmr_limit.errors import LogReadError
from wmr_limit.io.detect import open_log


def _ros1_bag_header(data: bytes) -> tuple[int, dict[str, bytes], int]:
    """(header start, fields, end of the padded header record) of a ROS 1 bag."""
    start = len(b"#ROSBAG V2.0\n")
    (length,) = struct.unpack_from("<I", data, start)
    fields: dict[str, bytes] = {}
    position = start + 4
    while position < start + 4 + length:
        (size,) = struct.unpack_from("<I", data, position)
        name, value = data[position + 4 : position + 4 + size].split(b"=", 1)
        fields[name.decode()] = value
        position += 4 + size
    (padding,) = struct.unpack_from("<I", data, position)
    return start, fields, position + 4 + padding


def _with_bag_header(data: bytes, **changes: bytes) -> bytes:
    """The bag with its header record's fields changed or added, padded to the same size."""
    start, fields, end = _ros1_bag_header(data)
    fields.update(changes)
    body = b"".join(
        struct.pack("<I", len(k) + 1 + len(v)) + k.encode() + b"=" + v for k, v in fields.items()
    )
    head = struct.pack("<I", len(body)) + body
    padding = end - start - len(head) - 4
    assert padding >= 0
    return data[:start] + head + struct.pack("<I", padding) + b" " * padding + data[end:]


@pytest.fixture
def ros1_bag(tmp_path: Path) -> Path:
    return write_bag(tmp_path / "drive.bag", "ros1", recording(60), compression="lz4")


def test_a_ros1_bag_without_index(ros1_bag: Path) -> None:
    """What 'rosbag record' leaves when it is killed: index_pos 0."""
    ros1_bag.write_bytes(_with_bag_header(ros1_bag.read_bytes(), index_pos=bytes(8)))
    with pytest.raises(
        LogReadError,
        match=r"drive.bag: a ROS 1 bag without an index \(its recording did not finish\?\);"
        r" rebuild the index with 'rosbag reindex'",
    ):
        open_log(ros1_bag, ROBOT)


def test_an_encrypted_ros1_bag(ros1_bag: Path) -> None:
    data = _with_bag_header(ros1_bag.read_bytes(), encryptor=b"rosbag/AesCbcEncryptor")
    ros1_bag.write_bytes(data)
    with pytest.raises(
        LogReadError, match=r"an encrypted ROS 1 bag \(.*AesCbcEncryptor.*'rosbag decrypt'"
    ):
        open_log(ros1_bag, ROBOT)


def test_a_ros1_bag_with_an_unknown_chunk_compression(ros1_bag: Path) -> None:
    data = ros1_bag.read_bytes()
    assert data.count(b"compression=lz4") >= 1
    ros1_bag.write_bytes(data.replace(b"compression=lz4", b"compression=lzX"))
    with pytest.raises(
        LogReadError,
        match=r"a ROS 1 bag with chunks in a compression wmr-limit cannot read \(Compression"
        r" 'lzX' is not supported.; bz2 and lz4 are read\); 'rosbag decompress' it first",
    ):
        open_log(ros1_bag, ROBOT)


def test_an_old_ros1_bag_version(tmp_path: Path) -> None:
    path = tmp_path / "old.bag"
    path.write_bytes(b"#ROSBAG V1.2\n" + bytes(200))
    with pytest.raises(LogReadError, match=r"a ROS 1 bag of format version 1.2; only 2.0 is read"):
        open_log(path, ROBOT)


def test_a_cut_ros1_bag(ros1_bag: Path) -> None:
    data = ros1_bag.read_bytes()
    ros1_bag.write_bytes(data[: len(data) // 2])
    with pytest.raises(
        LogReadError, match=r"a ROS 1 bag that cannot be read \(Bag index looks damaged.*reindex"
    ):
        open_log(ros1_bag, ROBOT)


@pytest.mark.parametrize("container", ["ros1", "sqlite3"])
def test_a_bag_without_messages(tmp_path: Path, container: str) -> None:
    path = write_bag(tmp_path / ("e.bag" if container == "ros1" else "e"), container, [])  # type: ignore[arg-type]
    kind = "ROS 1 bag" if container == "ros1" else "rosbag2 bag"
    with pytest.raises(LogReadError, match=rf"the {kind} holds no messages"):
        open_log(path, ROBOT)


def test_an_empty_db3_file(tmp_path: Path) -> None:
    folder = write_bag(tmp_path / "bag", "sqlite3", [])
    with pytest.raises(LogReadError, match=r"bag.db3: the rosbag2 bag holds no messages"):
        open_log(folder / "bag.db3", ROBOT)
    (tmp_path / "zero.db3").write_bytes(b"")
    with pytest.raises(LogReadError, match=r"zero.db3: the file is empty"):
        open_log(tmp_path / "zero.db3", ROBOT)


def test_a_cut_db3_file(tmp_path: Path) -> None:
    folder = write_bag(tmp_path / "bag", "sqlite3", recording(200))
    data = (folder / "bag.db3").read_bytes()
    (tmp_path / "cut.db3").write_bytes(data[: len(data) // 2])
    with pytest.raises(
        LogReadError,
        match=r"cut.db3: a rosbag2 database that SQLite cannot open \(.*malformed\); it is"
        r" damaged or cut short",
    ):
        open_log(tmp_path / "cut.db3", ROBOT)


def test_sqlite_files_that_are_no_bag(tmp_path: Path) -> None:
    import sqlite3

    other = tmp_path / "notes.db3"
    with sqlite3.connect(other) as db:
        db.execute("CREATE TABLE notes(text)")
    db.close()
    with pytest.raises(LogReadError, match=r"a SQLite database, but no rosbag2 bag \(it has no"):
        open_log(other, ROBOT)
    folder = write_bag(tmp_path / "bag", "sqlite3", recording(10))
    renamed = tmp_path / "bag.sqlite"
    shutil.copy(folder / "bag.db3", renamed)
    with pytest.raises(LogReadError, match=r"bag.sqlite: .* must be named .db3; rename it"):
        open_log(renamed, ROBOT)


def test_parts_of_a_compressed_bag_point_to_the_folder(tmp_path: Path) -> None:
    by_file = write_bag(tmp_path / "f", "sqlite3", recording(20), compression="file")
    (part,) = by_file.glob("*.zstd")
    with pytest.raises(
        LogReadError,
        match=r"f.db3.zstd: a zstd-compressed file \(part of the compressed rosbag2 bag .*f\?"
        r" then pass the folder, which is read decompressed\); decompress it first \(zstd -d\)",
    ):
        open_log(part, ROBOT)
    by_message = write_bag(tmp_path / "m", "sqlite3", recording(20), compression="message")
    with pytest.raises(
        LogReadError, match=r"m.db3: this database is part of the rosbag2 bag .*m, compressed with"
    ):
        open_log(by_message / "m.db3", ROBOT)


def test_a_bag_folder_with_another_storage_plugin(tmp_path: Path) -> None:
    folder = write_bag(tmp_path / "bag", "sqlite3", recording(10))
    meta = folder / "metadata.yaml"
    meta.write_text(meta.read_text(encoding="utf-8").replace("sqlite3", "my_plugin"))
    with pytest.raises(
        LogReadError,
        match=r"metadata.yaml: storage_identifier: a rosbag2 bag in storage 'my_plugin', which"
        r" wmr-limit does not read \(mcap and sqlite3 are read\); convert it with"
        r" 'ros2 bag convert'",
    ):
        open_log(folder, ROBOT)


def test_a_bag_folder_that_lost_a_file(tmp_path: Path) -> None:
    folder = write_bag(tmp_path / "bag", "sqlite3", recording(10))
    (folder / "bag.db3").unlink()
    with pytest.raises(LogReadError, match=r"metadata.yaml lists files that are missing"):
        open_log(folder, ROBOT)


@pytest.mark.parametrize(
    ("head", "name", "command"),
    [
        (b"\x28\xb5\x2f\xfd", "zstd", "zstd -d"),
        (gzip.compress(b"t,vx,vy,omega\n")[:10], "gzip", "gunzip"),
        (b"BZh91AY&SY", "bzip2", "bunzip2"),
        (b"\xfd7zXZ\x00\x00", "xz", "unxz"),
        (b"\x04\x22\x4d\x18", "lz4", "lz4 -d"),
    ],
)
def test_files_compressed_as_a_whole_are_named(
    tmp_path: Path, head: bytes, name: str, command: str
) -> None:
    path = tmp_path / "log.bin"
    path.write_bytes(head + bytes(64))
    with pytest.raises(
        LogReadError,
        match=rf"log.bin: a {name}-compressed file; decompress it first \({command}\) and pass",
    ):
        read_samples(path)
