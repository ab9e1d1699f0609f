"""Folders of logs: a folder of rosbag2 folders is a set of logs, a mixed folder says what it
skips, split bags are one log (batch.find_logs and the commands that use it)."""

from __future__ import annotations

from pathlib import Path

import pytest
from iohelpers import ROBOT, assert_samples_equal, make_log, merged, read_samples
from rosbag_helpers import recording, write_bag
from typer.testing import CliRunner

from wmr_limit import batch
from wmr_limit.errors import LogReadError
from wmr_limit.io import writers
from wmr_limit_cli.app import app


def _days(root: Path) -> list[Path]:
    """What 'ros2 bag record' leaves over three days: one bag folder per run."""
    root.mkdir()
    return [
        write_bag(root / "rosbag2_2024_05_01-09_00_00", "mcap", recording(40)),
        write_bag(root / "rosbag2_2024_05_02-09_00_00", "sqlite3", recording(50)),
        write_bag(root / "rosbag2_2024_05_03-09_00_00", "sqlite3", recording(60)),
    ]


def test_a_folder_of_rosbag2_folders_is_a_set_of_logs(tmp_path: Path) -> None:
    bags = _days(tmp_path / "bags")
    skipped: list[str] = []
    assert batch.find_logs([tmp_path / "bags"], skipped=skipped) == bags
    assert skipped == []
    # and each bag folder given itself is one log, whatever its storage
    assert batch.find_logs([bags[1]]) == [bags[1]]


def test_a_mixed_folder_says_what_it_skips(tmp_path: Path) -> None:
    folder = tmp_path / "mixed"
    bags = _days(folder)
    one = write_bag(folder / "drive.bag", "ros1", recording(20))
    commands, states = make_log(20)
    csv = folder / "a.csv"
    writers.write_log_csv(csv, ROBOT, commands, states)
    names = (
        "notes.txt",
        "readme.txt",
        "plot.png",
        "old.mcap.zst",
        "Makefile",
        ".hidden",
        "x.bag.active",
    )
    for name in names:
        (folder / name).write_bytes(b"x")
    (folder / "empty_dir").mkdir()
    (folder / "stuff").mkdir()
    run = folder / "day1.wmr"
    run.mkdir()
    (run / "run.json").write_text("{}", encoding="utf-8")
    skipped: list[str] = []
    found = batch.find_logs([folder], skipped=skipped)
    assert found == [csv, one, *bags]
    assert sorted(skipped) == sorted(
        [
            f"{folder}: skipped 2 folders (not rosbag2 bags: no metadata.yaml; pass one itself to"
            " read the logs in it)",
            f"{folder}: skipped 1 file without a suffix (not named as a log)",
            f"{folder}: skipped 1 *.zst file (compressed; decompress them to read them)",
            f"{folder}: skipped 1 *.png file (not a log format)",
            f"{folder}: skipped 2 *.txt files (not a log format)",
            f"{folder}: skipped 1 run folder (what `replay` writes, not logs)",
            f"{folder}: skipped 1 *.active file (unfinished ROS 1 bags: 'rosbag reindex' them)",
        ]
    )
    # stats takes the run folder as it is
    assert run in batch.find_runs_or_logs([folder])


def test_the_cli_prints_the_skips_on_stderr(tmp_path: Path) -> None:
    folder = tmp_path / "mixed"
    folder.mkdir()
    write_bag(folder / "drive.bag", "ros1", recording(40, with_nan=False))
    (folder / "notes.txt").write_text("x", encoding="utf-8")
    result = CliRunner().invoke(app, ["stats", str(folder)])
    assert result.exit_code == 0, result.output
    assert f"wmr-limit: note: {folder}: skipped 1 *.txt file (not a log format)\n" in result.stderr
    assert "drive.bag" in result.stdout


def test_a_folder_of_nothing_readable_says_what_it_holds(tmp_path: Path) -> None:
    folder = tmp_path / "junk"
    folder.mkdir()
    (folder / "a.txt").write_text("x", encoding="utf-8")
    (folder / "sub").mkdir()
    with pytest.raises(
        LogReadError,
        match=r"junk: folder has no logs \(\.mcap, \.db3, \.bag, \.wpilog, \.csv files or rosbag2"
        r" bag folders\) and is no rosbag2 bag; it holds 1 \*\.txt file \(not a log format\); 1"
        r" folder \(not rosbag2 bags: no metadata.yaml",
    ):
        batch.find_logs([folder])


def test_opening_a_folder_of_bags_as_one_log_points_to_them(tmp_path: Path) -> None:
    _days(tmp_path / "bags")
    from wmr_limit.io.detect import open_log

    with pytest.raises(
        LogReadError,
        match=r"bags: a folder must be a rosbag2 bag with a metadata.yaml; it holds 3 rosbag2"
        r" bag\(s\) \(rosbag2_2024_05_01-09_00_00, .*\): pass one of them",
    ):
        open_log(tmp_path / "bags", ROBOT)


def test_a_split_mcap_bag_is_one_log(tmp_path: Path) -> None:
    """Several .mcap files of one rosbag2 folder (metadata.yaml lists them) read in order."""
    commands, states = make_log(60)
    folder = tmp_path / "bag"
    folder.mkdir()
    writers.write_log_mcap_ros2(folder / "bag_0.mcap", ROBOT, commands[:30], states[:30])
    writers.write_log_mcap_ros2(folder / "bag_1.mcap", ROBOT, commands[30:], states[30:])
    (folder / "metadata.yaml").write_text(
        "rosbag2_bagfile_information:\n  version: 5\n  storage_identifier: mcap\n"
        "  relative_file_paths:\n  - bag_0.mcap\n  - bag_1.mcap\n",
        encoding="utf-8",
    )
    assert batch.find_logs([tmp_path]) == [folder]
    assert_samples_equal(read_samples(folder), merged(commands, states))
