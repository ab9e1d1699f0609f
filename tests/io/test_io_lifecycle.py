"""Readers open their file once, read every pass through that handle, and close it."""

from __future__ import annotations

import io
import sys
from collections.abc import Callable
from pathlib import Path
from typing import ClassVar

import pytest
from iohelpers import ROBOT, assert_samples_equal, make_log, merged

from wmr_limit.errors import LogReadError
from wmr_limit.io import writers
from wmr_limit.io.csv_log import CsvLogReader
from wmr_limit.io.detect import open_log
from wmr_limit.io.mcap_json import McapJsonReader
from wmr_limit.io.mcap_ros2 import McapRos2Reader

WRITERS: dict[str, tuple[Callable[..., None], str]] = {
    "csv": (writers.write_log_csv, "log.csv"),
    "json": (writers.write_log_mcap_json, "log.mcap"),
    "ros2": (writers.write_log_mcap_ros2, "log.mcap"),
}
needs_proc = pytest.mark.skipif(
    not Path("/proc/self/fd").is_dir(), reason="counts open files in /proc/self/fd"
)


def open_handles(path: Path) -> int:
    """How many of this process's file descriptors are open on ``path``."""
    target = path.resolve()
    count = 0
    for fd in Path("/proc/self/fd").iterdir():
        try:
            count += fd.readlink() == target
        except OSError:  # the fd of the listing itself, closed by now
            continue
    return count


class CountingFileIO(io.FileIO):
    """io.FileIO, counting the opens of each path (installed by the ``opens`` fixture)."""

    opened: ClassVar[dict[Path, int]] = {}

    def __init__(self, file: object, *args: object, **kwargs: object) -> None:
        super().__init__(file, *args, **kwargs)  # type: ignore[arg-type, call-overload]
        if isinstance(file, str | Path):
            key = Path(file).resolve()
            self.opened[key] = self.opened.get(key, 0) + 1


@pytest.fixture
def opens(monkeypatch: pytest.MonkeyPatch) -> dict[Path, int]:
    """Path -> how many times the readers opened it during the test."""
    CountingFileIO.opened = {}
    monkeypatch.setattr(io, "FileIO", CountingFileIO)
    return CountingFileIO.opened


def write(tmp_path: Path, kind: str, ticks: int = 40) -> tuple[Path, list[object]]:
    write_log, name = WRITERS[kind]
    commands, states = make_log(ticks)
    path = tmp_path / name
    write_log(path, ROBOT, commands, states)
    return path, merged(commands, states)  # type: ignore[return-value]


@pytest.mark.parametrize("kind", sorted(WRITERS))
def test_one_open_for_detection_samples_and_info(
    tmp_path: Path, kind: str, opens: dict[Path, int]
) -> None:
    path, expected = write(tmp_path, kind)
    with open_log(path, ROBOT) as log:
        for _ in range(3):
            assert_samples_equal(log.samples(), expected)  # type: ignore[arg-type]
            assert log.info().topics
    assert opens == {path.resolve(): 1}


def test_a_rosbag2_folder_opens_each_file_once(tmp_path: Path, opens: dict[Path, int]) -> None:
    folder = tmp_path / "bag"
    folder.mkdir()
    commands, states = make_log(60)
    for k, part in enumerate((slice(0, 30), slice(30, 60))):
        writers.write_log_mcap_ros2(folder / f"bag_{k}.mcap", ROBOT, commands[part], states[part])
    (folder / "metadata.yaml").write_text(
        "rosbag2_bagfile_information:\n  storage_identifier: mcap\n  relative_file_paths:\n"
        "  - bag_0.mcap\n  - bag_1.mcap\n",
        encoding="utf-8",
    )
    opens.clear()
    with open_log(folder, ROBOT) as log:
        assert_samples_equal(log.samples(), merged(commands, states))
        assert sum(t.count for t in log.info().topics) == 120
        assert_samples_equal(log.samples(), merged(commands, states))
    assert opens == {(folder / "bag_0.mcap").resolve(): 1, (folder / "bag_1.mcap").resolve(): 1}


@needs_proc
@pytest.mark.parametrize("kind", sorted(WRITERS))
def test_the_handle_is_held_until_the_block_ends(tmp_path: Path, kind: str) -> None:
    path, _ = write(tmp_path, kind)
    with open_log(path, ROBOT) as log:
        assert open_handles(path) == 1
        next(log.samples())
        log.info()
        assert open_handles(path) == 1
    assert open_handles(path) == 0
    assert log.closed
    log.close()  # again: nothing happens


@needs_proc
@pytest.mark.parametrize(
    ("name", "content", "pattern"),
    [
        ("log.csv", "t,a,b\n0,1,2\n", "no command columns"),
        ("log.csv", "", "empty"),
        ("log.mcap", b"\x89MCAP0\r\n" + bytes(300), "no command topic"),
    ],
)
def test_a_failed_open_leaves_nothing_open(
    tmp_path: Path, name: str, content: str | bytes, pattern: str
) -> None:
    path = tmp_path / name
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content, encoding="utf-8")
    with pytest.raises(LogReadError, match=pattern):
        open_log(path, ROBOT)
    assert open_handles(path) == 0


@needs_proc
def test_a_failed_reader_constructor_leaves_nothing_open(tmp_path: Path) -> None:
    path, _ = write(tmp_path, "ros2")
    with pytest.raises(LogReadError, match="no command topic"):
        McapJsonReader(path, ROBOT)
    with pytest.raises(LogReadError, match="no command topic '/nope'"):
        McapRos2Reader(path, ROBOT, cmd_topic="/nope")
    csv = tmp_path / "bad.csv"
    csv.write_text("t,vx\n", encoding="utf-8")
    with pytest.raises(LogReadError, match="missing command column"):
        CsvLogReader(csv, ROBOT)
    assert open_handles(path) == 0 and open_handles(csv) == 0


@pytest.mark.parametrize("kind", sorted(WRITERS))
def test_passes_may_interleave(tmp_path: Path, kind: str) -> None:
    path, expected = write(tmp_path, kind, ticks=400)
    with open_log(path, ROBOT) as log:
        first, second = log.samples(), log.samples()
        got_first, got_second = [], []
        for a, b in zip(first, second, strict=True):
            got_first.append(a)
            got_second.append(b)
            if len(got_first) == 100:
                assert log.info().topics  # a third pass in the middle
    assert_samples_equal(got_first, expected)  # type: ignore[arg-type]
    assert_samples_equal(got_second, expected)  # type: ignore[arg-type]


@pytest.mark.parametrize("kind", sorted(WRITERS))
def test_reading_a_closed_log_is_an_error_its_attributes_stay(tmp_path: Path, kind: str) -> None:
    path, _ = write(tmp_path, kind)
    with open_log(path, ROBOT) as log:
        pass
    assert log.path == path and log.has_wheel_states
    assert log.command_type
    with pytest.raises(ValueError, match="the log is closed"):
        next(log.samples())
    with pytest.raises(ValueError, match="the log is closed"):
        log.info()


def test_an_exception_in_the_block_closes_the_log(tmp_path: Path) -> None:
    path, _ = write(tmp_path, "ros2")

    class StopError(Exception):
        pass

    with pytest.raises(StopError), open_log(path, ROBOT) as log:
        next(log.samples())
        raise StopError
    assert log.closed


@pytest.mark.skipif(sys.platform == "win32", reason="an open file cannot be deleted there")
def test_an_open_log_survives_its_file_being_removed(tmp_path: Path) -> None:
    path, expected = write(tmp_path, "csv")
    with open_log(path, ROBOT) as log:
        path.unlink()
        assert_samples_equal(log.samples(), expected)  # type: ignore[arg-type]
