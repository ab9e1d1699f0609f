"""open_log picks the reader by content, and says what to do when it cannot."""

from __future__ import annotations

from pathlib import Path

import pytest
from iohelpers import ROBOT, assert_samples_equal, make_log, merged, twist, write_json, write_ros2

from wmr_limit.errors import LogReadError
from wmr_limit.io import writers
from wmr_limit.io.csv_log import CsvLogReader
from wmr_limit.io.detect import detect_format, open_log
from wmr_limit.io.mcap_json import McapJsonReader
from wmr_limit.io.mcap_ros2 import McapRos2Reader


@pytest.mark.parametrize(
    ("write", "name", "reader_type", "note"),
    [
        (writers.write_log_csv, "log.mcap", CsvLogReader, "named 'log.mcap' but holds CSV text"),
        (writers.write_log_csv, "log.txt", CsvLogReader, "named 'log.txt' but holds CSV text"),
        (writers.write_log_csv, "log.csv", CsvLogReader, None),
        (writers.write_log_mcap_json, "log.csv", McapJsonReader, "named 'log.csv' but holds MCAP"),
        (writers.write_log_mcap_ros2, "log.csv", McapRos2Reader, "named 'log.csv' but holds MCAP"),
        (writers.write_log_mcap_ros2, "log", McapRos2Reader, "named 'log' but holds MCAP"),
        (writers.write_log_mcap_json, "log.mcap", McapJsonReader, None),
    ],
)
def test_content_decides_not_the_name(
    tmp_path: Path, write: object, name: str, reader_type: type, note: str | None
) -> None:
    commands, states = make_log(30)
    path = tmp_path / name
    write(path, ROBOT, commands, states)  # type: ignore[operator]
    with open_log(path, ROBOT) as reader:
        assert type(reader) is reader_type
        assert_samples_equal(reader.samples(), merged(commands, states))
        notes = reader.info().notes
    if note is None:
        assert not any("named" in n for n in notes)
    else:
        assert any(note in n for n in notes), notes


def test_json_or_ros2_by_channels(tmp_path: Path) -> None:
    # A JSON log whose command topic is not the default: still JSON by its schema names.
    path = tmp_path / "log.mcap"
    write_json(path, [("/other", "wmr_limit.ChassisCommand", {"vx": 1, "vy": 0, "omega": 0}, 1)])
    assert detect_format(path)[0] == "mcap-json"
    # The command topic override decides by that topic's encoding.
    mixed = tmp_path / "mixed.mcap"
    write_ros2(mixed, [("/cmd_vel", "geometry_msgs/msg/Twist", twist(1.0), 1)])
    assert detect_format(mixed)[0] == "mcap-ros2"
    assert detect_format(mixed, cmd_topic="/cmd_vel")[0] == "mcap-ros2"
    assert detect_format(path, cmd_topic="/other")[0] == "mcap-json"


def test_csv_topic_options_are_noted(tmp_path: Path) -> None:
    commands, _ = make_log(3)
    path = tmp_path / "log.csv"
    writers.write_log_csv(path, ROBOT, commands, [])
    with open_log(path, ROBOT, cmd_topic="/cmd_vel") as reader:
        assert any("cmd_topic ignored" in n for n in reader.info().notes)


@pytest.mark.parametrize(
    ("content", "name", "pattern"),
    [
        (None, "missing.mcap", r"missing.mcap: no such file or folder; check the path"),
        (b"", "empty.csv", r"empty.csv: the file is empty; pass an .mcap file"),
        (bytes(range(256)) * 8, "junk.bin", r"not a log wmr-limit can read; pass an .mcap file"),
        (
            b"\x00\x01garbage\xff" * 10,
            "junk.mcap",
            r"named .mcap, but it does not start with the MCAP magic bytes",
        ),
        (
            b"SQLite format 3\x00" + bytes(100),
            "bag.db3",
            r"bag.db3: a rosbag2 database that SQLite cannot open \(Cannot open database: file is"
            r" not a database\); .*re-copy it",
        ),
        (b"\x28\xb5\x2f\xfd" + bytes(100), "log.mcap.zstd", r"zstd-compressed file; decompress"),
        (
            b"hello,world\n1,2\n",
            "notes.csv",
            r"line 1: text, but not a CSV log: its first row \(hello, world\)",
        ),
    ],
)
def test_unreadable_inputs(tmp_path: Path, content: bytes | None, name: str, pattern: str) -> None:
    path = tmp_path / name
    if content is not None:
        path.write_bytes(content)
    with pytest.raises(LogReadError, match=pattern) as caught:
        open_log(path, ROBOT)
    assert "\n" not in str(caught.value)


def test_folder_without_metadata(tmp_path: Path) -> None:
    commands, _ = make_log(3)
    writers.write_log_mcap_ros2(tmp_path / "a.mcap", ROBOT, commands, [])
    with pytest.raises(
        LogReadError,
        match=r"rosbag2 bag with a metadata.yaml; pass one of its MCAP files instead: a.mcap",
    ):
        open_log(tmp_path, ROBOT)


def test_metadata_yaml_points_to_the_folder(tmp_path: Path) -> None:
    meta = tmp_path / "metadata.yaml"
    meta.write_text("rosbag2_bagfile_information:\n  version: 5\n", encoding="utf-8")
    with pytest.raises(LogReadError, match="rosbag2 bag's metadata; pass the bag folder"):
        open_log(meta, ROBOT)
