"""joint_prefix: in the robot file (parse, validate, print), --joint-prefix on the commands
that read logs, the readers' matching and error, and info's suggestion."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
from iohelpers import ROBOT, assert_samples_equal, make_log, merged, read_samples
from typer.testing import CliRunner

from wmr_limit._compat import tomllib
from wmr_limit.errors import ConfigError, LogReadError
from wmr_limit.io import writers
from wmr_limit.io.mcap_ros2 import find_joint_prefix
from wmr_limit.robot import Robot, load_robot, parse_robot, robot_to_toml
from wmr_limit_cli.app import app

PREFIXED = dataclasses.replace(
    ROBOT,
    wheels=tuple(
        dataclasses.replace(
            w, steer_joint=f"robot1/{w.steer_joint}", drive_joint=f"robot1/{w.drive_joint}"
        )
        for w in ROBOT.wheels
    ),
)


def _log(tmp_path: Path) -> tuple[Path, list[object]]:
    """A ROS 2 MCAP whose joints are robot1/fl_steer_joint, ..."""
    commands, states = make_log(150)
    path = tmp_path / "ns.mcap"
    writers.write_log_mcap_ros2(path, PREFIXED, commands, states)
    return path, merged(commands, states)  # type: ignore[return-value]


def _robot_file(tmp_path: Path, prefix: str | None) -> Path:
    text = robot_to_toml(ROBOT)
    if prefix is not None:
        text = text.replace(
            'name = "paper-4ws"\n', f'name = "paper-4ws"\njoint_prefix = "{prefix}"\n'
        )
    path = tmp_path / "robot.toml"
    path.write_text(text, encoding="utf-8")
    return path


def test_the_robot_file_key(tmp_path: Path) -> None:
    robot = load_robot(_robot_file(tmp_path, "robot1/"))
    assert robot.joint_prefix == "robot1/"
    assert robot.steer_joints == tuple(f"robot1/{w.name}_steer_joint" for w in robot.wheels)
    assert robot.drive_joints == tuple(f"robot1/{w.name}_drive_joint" for w in robot.wheels)
    assert robot.wheels[0].steer_joint == "fl_steer_joint"  # the file's names stay bare
    text = robot_to_toml(robot)
    assert 'joint_prefix = "robot1/"   # before every joint name below' in text
    assert parse_robot(tomllib.loads(text)) == robot
    assert "joint_prefix" not in robot_to_toml(ROBOT)  # none: not printed


@pytest.mark.parametrize(
    ("value", "pattern"),
    [
        ("3", r"key 'joint_prefix': must be a string such as \"robot1/\", got 3"),
        ('"a\\u0007"', r"key 'joint_prefix': must be a string of printable characters"),
    ],
)
def test_a_bad_prefix_is_refused(tmp_path: Path, value: str, pattern: str) -> None:
    path = tmp_path / "robot.toml"
    path.write_text(
        robot_to_toml(ROBOT).replace("period =", f"joint_prefix = {value}\nperiod ="),
        encoding="utf-8",
    )
    with pytest.raises(ConfigError, match=pattern):
        load_robot(path)


def test_find_joint_prefix() -> None:
    bare = ROBOT.steer_joints + ROBOT.drive_joints
    assert find_joint_prefix(ROBOT, bare) == ""
    assert find_joint_prefix(ROBOT, ["arm", *(f"r1/{j}" for j in bare)]) == "r1/"
    assert find_joint_prefix(ROBOT, [f"r1/{j}" for j in bare[:-1]]) is None
    # both fit: the shortest
    assert (
        find_joint_prefix(ROBOT, [*(f"a/{j}" for j in bare), *(f"b/a/{j}" for j in bare)]) == "a/"
    )
    assert find_joint_prefix(ROBOT, []) is None


def test_the_reader_matches_with_the_prefix_and_says_which_is_missing(tmp_path: Path) -> None:
    path, expected = _log(tmp_path)
    with pytest.raises(
        LogReadError,
        match=r"no joints fl_steer_joint, .* in the first 100 messages, but the log has them with"
        r" the prefix 'robot1/'; pass `joint_prefix` 'robot1/'",
    ):
        read_samples(path)
    robot = dataclasses.replace(ROBOT, joint_prefix="robot1/")
    assert_samples_equal(read_samples(path, robot), expected)  # type: ignore[arg-type]
    # a prefix the log does not have: the error says the log's joints need none
    plain = tmp_path / "plain.mcap"
    writers.write_log_mcap_ros2(plain, ROBOT, *make_log(120))
    with pytest.raises(LogReadError, match=r"with the prefix ''; pass `joint_prefix` ''"):
        read_samples(plain, robot)


def test_the_cli_option_and_the_info_hint(tmp_path: Path) -> None:
    path, _ = _log(tmp_path)
    runner = CliRunner()
    info = runner.invoke(app, ["info", str(path)])
    assert info.exit_code == 0, info.output
    assert "    fl steer: fl_steer_joint [MISSING]" in info.stdout
    assert (
        "  hint: the log's joints are the robot's with the prefix 'robot1/': pass --joint-prefix"
        ' robot1/, or set joint_prefix = "robot1/" in the robot file'
    ) in info.stdout.splitlines()
    fixed = runner.invoke(app, ["info", str(path), "--joint-prefix", "robot1/"])
    assert "    fl steer: robot1/fl_steer_joint [ok]" in fixed.stdout
    assert "hint:" not in fixed.stdout
    failed = runner.invoke(app, ["replay", str(path), "--state", "log", "-o", str(tmp_path / "a")])
    assert failed.exit_code == 2
    assert "pass --joint-prefix 'robot1/'" in failed.stderr
    done = runner.invoke(
        app,
        [
            "replay",
            str(path),
            "--state",
            "log",
            "-o",
            str(tmp_path / "b"),
            "--joint-prefix",
            "robot1/",
        ],
    )
    assert done.exit_code == 0, done.output
    # the option overrides the robot file's key
    robot_file = _robot_file(tmp_path, "other/")
    over = runner.invoke(
        app, ["info", str(path), "--robot", str(robot_file), "--joint-prefix", "robot1/"]
    )
    assert "    fl steer: robot1/fl_steer_joint [ok]" in over.stdout
    bad = runner.invoke(app, ["info", str(path), "--joint-prefix", "a\tb"])
    assert bad.exit_code == 2
    assert bad.stderr.startswith("wmr-limit: error: --joint-prefix must be a string of printable")


def test_robot_type_keeps_the_prefix_through_replace() -> None:
    robot = Robot(name="r", period=0.05, wheels=ROBOT.wheels, joint_prefix="x/")
    assert dataclasses.replace(robot, period=0.02).joint_prefix == "x/"
