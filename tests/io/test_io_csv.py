"""CSV reader: layout rules and one clear error per kind of bad input."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from iohelpers import ROBOT, assert_samples_equal

from wmr_limit.errors import LogReadError
from wmr_limit.io.base import CommandSample, WheelSample
from wmr_limit.io.csv_log import CsvLogReader

NAN = math.nan


def write(tmp_path: Path, text: str, name: str = "log.csv") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def read(path: Path, **kwargs: bool) -> list[object]:
    with CsvLogReader(path, ROBOT, **kwargs) as reader:
        return list(reader.samples())


def test_streams_and_empty_cells(tmp_path: Path) -> None:
    path = write(
        tmp_path,
        "# a comment before the header\n"
        " t , vx, vy ,omega,steer_fl,drive_rr,steer_fr,note\n"
        "0.0,1.0,0.0,0.5,0.1,2.0,,x\n"
        "\n"
        "0.05,,,,,3.0,,\n"
        "# a comment row\n"
        "0.1,1.5,-0.25,0,,,,y\n",
    )
    expected = [
        CommandSample(0.0, 1.0, 0.0, 0.5),
        WheelSample(0.0, (0.1, NAN, NAN, NAN), (NAN, NAN, NAN, 2.0)),
        WheelSample(0.05, (NAN, NAN, NAN, NAN), (NAN, NAN, NAN, 3.0)),
        CommandSample(0.1, 1.5, -0.25, 0.0),
    ]
    with CsvLogReader(path, ROBOT) as reader:
        assert reader.has_wheel_states
        assert_samples_equal(reader.samples(), expected, t_atol=0)
        info = reader.info()
    assert info.wheel_names == ("fl", "fr", "rr")
    assert [t.count for t in info.topics] == [2, 2]
    assert any("ignored columns: note" in n for n in info.notes)


def test_utf8_bom_and_crlf(tmp_path: Path) -> None:
    path = tmp_path / "log.csv"
    path.write_bytes(b"\xef\xbb\xbft,vx,vy,omega\r\n0,1,2,3\r\n")
    assert_samples_equal(read(path), [CommandSample(0.0, 1.0, 2.0, 3.0)])  # type: ignore[arg-type]


def test_rows_with_only_t_are_counted(tmp_path: Path) -> None:
    path = write(tmp_path, "t,vx,vy,omega\n0,1,0,0\n1,,,\n2,,,\n3,1,0,0\n")
    with CsvLogReader(path, ROBOT) as reader:
        assert len(list(reader.samples())) == 2
    assert reader.warnings == ["log.csv: skipped 2 rows with only t (first at line 3)"]
    with pytest.raises(LogReadError, match=r"line 3.*only t"):
        read(path, strict=True)


@pytest.mark.parametrize(
    ("text", "pattern"),
    [
        ("", "empty"),
        ("# only a comment\n", "empty"),
        ("tick,vx,vy,omega\n0,0,0,0\n", r"line 1: no time column.*found: tick, vx, vy, omega"),
        ("time,vx,vy,omega\n0,0,0,0\n", r"cannot tell the unit of time column 'time'.*time_unit"),
        ("t,a,b\n0,1,2\n", r"no command columns \(found: t, a, b\)"),
        ("t,vx,omega\n0,1,2\n", r"missing command column\(s\) vy"),
        ("t,vx,vy,omega,vx\n", r"column 'vx' appears twice \(columns 2 and 5\)"),
        (
            "t,vx,vy,omega,steer_fl,steer_xx,drive_yy\n",
            r"steer_xx, drive_yy name wheels the robot does not have; the robot's wheels are"
            r" fl, fr, rl, rr and the file's wheel columns are steer_fl, steer_xx, drive_yy",
        ),
        ("t,vx,vy,omega\n0,1,abc,0\n", r"line 2, column 'vy': 'abc' is not a number"),
        ("t,vx,vy,omega\n0,1,0,0\n0.1,nan,0,0\n", r"line 3, column 'vx': value nan is not finite"),
        ("t,vx,vy,omega\n0,1,-inf,0\n", r"line 2, column 'vy': value -inf is not finite"),
        ("t,vx,vy,omega,steer_fl\n0,,,,inf\n", r"line 2, column 'steer_fl': value inf"),
        ("t,vx,vy,omega\ninf,1,0,0\n", r"line 2, column 't': value inf"),
        ("t,vx,vy,omega\n,1,0,0\n", r"line 2, column 't': t is empty"),
        ("t,vx,vy,omega\n0,1,,0\n", r"line 2, column 'vy': the row has a command but"),
        ("t,vx,vy,omega\n0,1,0\n", r"line 2: the row has 3 cells, the header 4 columns"),
        ("t,vx,vy,omega\n0,1,0,0,9\n", r"line 2: the row has 5 cells"),
        ("t,vx,vy,omega\n1,1,0,0\n0.5,1,0,0\n", r"line 3, column 't': t = 0.5 s is earlier"),
        ('t,vx,vy,omega\n0,"1\n', r"not valid CSV|cells"),
    ],
)
def test_bad_input_is_one_clear_error(tmp_path: Path, text: str, pattern: str) -> None:
    path = write(tmp_path, text)
    with pytest.raises(LogReadError, match=pattern) as caught:
        read(path)
    assert str(caught.value).startswith(str(path))
    assert "\n" not in str(caught.value)


def test_not_utf8(tmp_path: Path) -> None:
    path = tmp_path / "log.csv"
    path.write_bytes(b"t,vx,vy,omega\n0,1,0,0\n0.1,\xff\xfe,0,0\n")
    with pytest.raises(LogReadError, match="not UTF-8"):
        read(path)


def test_header_only_is_an_empty_log(tmp_path: Path) -> None:
    with CsvLogReader(write(tmp_path, "t,vx,vy,omega\n"), ROBOT) as reader:
        assert list(reader.samples()) == []
        assert reader.info().start_time is None


def test_streams_without_reading_everything(tmp_path: Path) -> None:
    rows = "".join(f"{k * 0.01!r},1,0,0\n" for k in range(1000))
    path = write(tmp_path, "t,vx,vy,omega\n" + rows + "bad,row\n")
    with CsvLogReader(path, ROBOT) as reader:
        stream = reader.samples()
        first = next(stream)  # the broken last row is not touched yet
        assert first == CommandSample(0.0, 1.0, 0.0, 0.0)
        with pytest.raises(LogReadError, match="line 1002"):
            list(stream)
