"""Formats open_log recognises but does not read: each named in its error, with the fix."""

from __future__ import annotations

from pathlib import Path

import pytest
from iohelpers import ROBOT

from wmr_limit.errors import LogReadError
from wmr_limit.io.detect import detect_format, open_log

BINARY = bytes(range(256)) * 4


@pytest.mark.parametrize(
    ("content", "name", "pattern"),
    [
        (b"\x1f\x8b\x08\x00" + BINARY, "log.csv.gz", r"gzip-compressed file; decompress it first"),
        (
            b"PK\x03\x04" + b"xl/workbook.xml" + BINARY,
            "log.xlsx",
            r"spreadsheet workbook.*CSV UTF-8",
        ),
        (b"PK\x03\x04" + BINARY, "logs.zip", r"a zip archive; unpack it"),
        ("t\tvx\tvy\tomega\n".encode("utf-16"), "log.txt", r"UTF-16 text.*save it as 'CSV UTF-8'"),
        (
            BINARY,
            "match.hoot",
            r"CTRE Phoenix 6 signal log \(.hoot\).*export the data as a .wpilog",
        ),
        (BINARY, "match.revlog", r"REV hardware log.*AdvantageScope"),
        (BINARY, "akit.rlog", r"AdvantageKit RLOG stream.*File > Export Data"),
        (BINARY, "match.dslog", r"Driver Station log, which holds no chassis commands"),
        (BINARY, "match.dsevents", r"Driver Station event log"),
        (
            BINARY,
            "x.bin",
            r"not a log wmr-limit can read; pass an .mcap file, a rosbag2 folder, a .wpilog",
        ),
    ],
)
def test_recognised_formats_are_named(
    tmp_path: Path, content: bytes, name: str, pattern: str
) -> None:
    path = tmp_path / name
    path.write_bytes(content)
    with pytest.raises(LogReadError, match=pattern) as caught:
        open_log(path, ROBOT)
    assert str(caught.value).startswith(str(path))
    assert "\n" not in str(caught.value)


def test_frc_suffixes_do_not_override_content(tmp_path: Path) -> None:
    path = tmp_path / "exported.hoot"
    path.write_text("t,vx,vy,omega\n0,1,0,0\n", encoding="utf-8")
    assert detect_format(path)[0] == "csv"


def test_latin1_csv_with_a_foreign_time_column(tmp_path: Path) -> None:
    path = tmp_path / "log.csv"
    path.write_bytes("timestamp;vx;vy;omega # caf\xe9\n0;1;0;0\n".encode("latin-1"))
    with pytest.raises(LogReadError, match="a CSV log, but not UTF-8 text"):
        open_log(path, ROBOT)
