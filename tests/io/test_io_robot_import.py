"""Robot files from a URDF and from PathPlanner's settings.json (io/robot_import.py), and
``wmr-limit robot --from``.

The URDF (tests/io/data/swerve4.urdf) and the settings.json are written by hand; the
expected robots are what their numbers say, typed out here.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from typer.testing import CliRunner

from wmr_limit._compat import tomllib
from wmr_limit.errors import ConfigError
from wmr_limit.io.robot_import import (
    PLACEHOLDER_STEER_ACCEL,
    PLACEHOLDER_STEER_RATE,
    import_robot,
    imported_robot_toml,
)
from wmr_limit.robot import load_robot, parse_robot
from wmr_limit_cli.app import app

DATA = Path(__file__).parent / "data"
URDF = DATA / "swerve4.urdf"
SETTINGS = DATA / "settings.json"


def test_the_swerve_urdf() -> None:
    imported = import_robot(URDF)
    robot = imported.robot
    assert imported.source == "URDF"
    assert robot.name == "swerve4"
    assert robot.wheel_names == ("fl", "fr", "rl", "rr")
    assert [w.position for w in robot.wheels] == [
        (0.29, 0.24),
        (0.29, -0.24),
        (-0.29, 0.24),
        (-0.29, -0.24),
    ]
    assert {w.radius for w in robot.wheels} == {0.0508}
    assert [w.steer_joint for w in robot.wheels] == [f"{n}_steer_joint" for n in robot.wheel_names]
    assert [w.drive_joint for w in robot.wheels] == [f"{n}_drive_joint" for n in robot.wheel_names]
    assert {w.limits.steer_rate for w in robot.wheels} == {6.0}  # <limit velocity>
    assert [w.limits.wheel_speed for w in robot.wheels] == [pytest.approx(80.0 * 0.0508)] * 4
    assert {w.limits.steer_accel for w in robot.wheels} == {PLACEHOLDER_STEER_ACCEL}
    assert robot.period == 0.01
    assert robot.joint_prefix == ""
    # Only what the URDF cannot give is noted: steering acceleration and the period.
    assert len(imported.notes) == 2
    assert imported.notes[0].startswith("steer_accel 15.707963 rad/s^2 (the paper's) is a")
    assert imported.notes[1].startswith("period 0.01 s (100 Hz) is a placeholder")


def test_the_toml_round_trips_and_carries_the_notes(tmp_path: Path) -> None:
    imported = import_robot(URDF)
    text = imported_robot_toml(imported, URDF)
    lines = text.splitlines()
    assert lines[0] == "# Written by 'wmr-limit robot --from swerve4.urdf' from a URDF."
    assert [line for line in lines if line.startswith("# note: ")] == [
        f"# note: {n}" for n in imported.notes
    ]
    path = tmp_path / "robot.toml"
    path.write_text(text, encoding="utf-8")
    assert load_robot(path) == imported.robot


def _variant(tmp_path: Path, *replacements: tuple[str, str]) -> Path:
    text = URDF.read_text(encoding="utf-8")
    for old, new in replacements:
        assert old in text, old
        text = text.replace(old, new)
    path = tmp_path / "variant.urdf"
    path.write_text(text, encoding="utf-8")
    return path


def test_a_namespace_becomes_the_joint_prefix(tmp_path: Path) -> None:
    path = _variant(tmp_path, ('<joint name="', '<joint name="robot1/'))
    robot = import_robot(path).robot
    assert robot.joint_prefix == "robot1/"
    assert robot.steer_joints[0] == "robot1/fl_steer_joint"
    assert robot.wheels[0].steer_joint == "fl_steer_joint"
    assert robot.wheel_names == ("fl", "fr", "rl", "rr")


def test_without_ros2_control_every_swivel_counts_and_that_is_noted(tmp_path: Path) -> None:
    text = URDF.read_text(encoding="utf-8")
    start, end = (
        text.index("  <ros2_control"),
        text.index("</ros2_control>") + len("</ros2_control>"),
    )
    path = tmp_path / "bare.urdf"
    path.write_text(text[:start] + text[end:], encoding="utf-8")
    imported = import_robot(path)
    assert len(imported.robot.wheels) == 4
    assert any("no <ros2_control> or <transmission> tags" in n for n in imported.notes)


def test_a_caster_not_in_ros2_control_is_left_out(tmp_path: Path) -> None:
    caster = """
  <link name="caster_swivel"/>
  <joint name="caster_swivel_joint" type="continuous">
    <parent link="base_link"/><child link="caster_swivel"/>
    <origin xyz="0 0 -0.02"/><axis xyz="0 0 1"/>
  </joint>
  <link name="caster_wheel">
    <collision><geometry><cylinder radius="0.03" length="0.02"/></geometry></collision>
  </link>
  <joint name="caster_wheel_joint" type="continuous">
    <parent link="caster_swivel"/><child link="caster_wheel"/>
    <origin xyz="-0.02 0 -0.02"/><axis xyz="0 1 0"/>
  </joint>
  <ros2_control"""
    imported = import_robot(_variant(tmp_path, ("\n  <ros2_control", caster)))
    assert imported.robot.wheel_names == ("fl", "fr", "rl", "rr")
    assert any(
        "caster_wheel_joint have no steering joint above them and are left out" in n
        for n in imported.notes
    )


def test_odd_axes_are_noted(tmp_path: Path) -> None:
    path = _variant(
        tmp_path,
        (
            '<origin xyz="0.29 0.24 -0.02" rpy="0 0 0"/>\n    <axis xyz="0 0 1"/>',
            '<origin xyz="0.29 0.24 -0.02" rpy="0 0 0"/>\n    <axis xyz="0 0 -1"/>',
        ),
        (
            '<origin xyz="-0.29 -0.24 -0.02" rpy="0 0 0"/>',
            '<origin xyz="-0.29 -0.24 -0.02" rpy="0 0 0.5"/>',
        ),
    )
    imported = import_robot(path)
    notes = " | ".join(imported.notes)
    assert "steering joint fl_steer_joint's axis points down" in notes
    assert "at steering zero, rr_drive_joint's wheel rolls +28.6 deg from forward" in notes
    # positions are the steering joints' origins, whatever their rotation
    assert imported.robot.wheels[3].position == (-0.29, -0.24)


def test_a_backwards_drive_axis_is_noted(tmp_path: Path) -> None:
    path = _variant(
        tmp_path,
        (
            '<origin xyz="0 0 -0.03" rpy="0 0 0"/>\n    <axis xyz="0 1 0"/>',
            '<origin xyz="0 0 -0.03" rpy="0 0 0"/>\n    <axis xyz="0 -1 0"/>',
        ),
    )
    notes = import_robot(path).notes
    backwards = [n for n in notes if "positive speeds drive the wheel backwards" in n]
    assert len(backwards) == 4


def test_missing_limits_and_cylinders_get_placeholders_and_notes(tmp_path: Path) -> None:
    path = _variant(
        tmp_path,
        ('<limit effort="10" velocity="6.0"/>', ""),
        ('<limit effort="20" velocity="80.0"/>', ""),
    )
    imported = import_robot(path)
    robot = imported.robot
    assert {w.limits.steer_rate for w in robot.wheels} == {PLACEHOLDER_STEER_RATE}
    assert {w.limits.wheel_speed for w in robot.wheels} == {None}
    notes = " | ".join(imported.notes)
    assert "steer_rate 1.570796 rad/s (the paper's) is a placeholder for fl, fr, rl, rr" in notes
    assert "no wheel_speed for fl, fr, rl, rr (unbounded)" in notes


@pytest.mark.parametrize(
    ("change", "pattern"),
    [
        (
            (
                '<robot name="swerve4">',
                '<robot name="swerve4" xmlns:xacro="http://www.ros.org/wiki/xacro">',
            ),
            r"a xacro file, not a URDF; expand it first \(xacro FILE > robot.urdf",
        ),
        (('<robot name="swerve4">', '<robot name="${name}">'), r"a xacro file"),
        (("</robot>", ""), r"not valid XML"),
        (('<axis xyz="0 0 1"/>', '<axis xyz="1 0 0"/>'), r"found 0 steered wheel\(s\)"),
        (('<cylinder radius="0.0508"', '<sphere radius="0.0508"'), r"no wheel found"),
        (
            ('<origin xyz="0.29 0.24 -0.02"', '<origin xyz="0.29 zero -0.02"'),
            r"joint 'fl_steer_joint': origin xyz '0.29 zero -0.02' is not 3 numbers",
        ),
        (
            ('<child link="fl_module_link"/>', '<child link="base_link"/>'),
            r"links form .* trees|two parents",
        ),
    ],
)
def test_urdf_problems_are_errors(tmp_path: Path, change: tuple[str, str], pattern: str) -> None:
    path = _variant(tmp_path, change)
    with pytest.raises(ConfigError, match=pattern) as caught:
        import_robot(path)
    assert str(caught.value).startswith(str(path))
    assert "\n" not in str(caught.value)


def test_another_xml_or_text_is_refused(tmp_path: Path) -> None:
    svg = tmp_path / "drawing.svg"
    svg.write_text("<svg><rect/></svg>", encoding="utf-8")
    with pytest.raises(ConfigError, match=r"XML whose root is <svg>, not <robot>; pass a URDF"):
        import_robot(svg)
    notes = tmp_path / "notes.txt"
    notes.write_text("wheels: four\n", encoding="utf-8")
    with pytest.raises(ConfigError, match=r"neither a URDF .* nor a PathPlanner settings.json"):
        import_robot(notes)


# -- PathPlanner ------------------------------------------------------------------------------


def test_pathplanner_settings() -> None:
    imported = import_robot(SETTINGS)
    robot = imported.robot
    assert imported.source == "PathPlanner settings.json"
    assert robot.wheel_names == ("fl", "fr", "bl", "br")
    assert [w.position for w in robot.wheels] == [
        (0.2921, 0.2921),
        (0.2921, -0.2921),
        (-0.2921, 0.2921),
        (-0.2921, -0.2921),
    ]
    assert {w.radius for w in robot.wheels} == {0.0508}
    assert {w.limits.wheel_speed for w in robot.wheels} == {4.8}
    assert {w.limits.steer_rate for w in robot.wheels} == {PLACEHOLDER_STEER_RATE}
    assert robot.period == 0.02
    notes = " | ".join(imported.notes)
    assert "are placeholders: PathPlanner has no steering limits" in notes
    assert "period 0.02 s is FRC's 20 ms robot loop" in notes
    assert (
        "PathPlanner's path defaults (defaultMaxVel 4 m/s, defaultMaxAccel 3.5 m/s^2,"
        " defaultMaxAngVel 540 deg/s, defaultMaxAngAccel 720 deg/s^2) are path constraints"
    ) in notes
    assert math.isclose(robot.length_scale, math.hypot(0.2921, 0.2921))


def _settings(tmp_path: Path, **changes: object) -> Path:
    data = json.loads(SETTINGS.read_text(encoding="utf-8"))
    for key, value in changes.items():
        if value is None:
            del data[key]
        else:
            data[key] = value
    path = tmp_path / "settings.json"
    path.write_text(json.dumps(data), encoding="utf-8")
    return path


def test_pathplanner_2024_settings_without_offsets(tmp_path: Path) -> None:
    path = _settings(
        tmp_path, **{f"{m}Module{a}": None for m in ("fl", "fr", "bl", "br") for a in "XY"}
    )
    with pytest.raises(ConfigError, match=r"no module offsets \(flModuleX, flModuleY, \.\.\.;"):
        import_robot(path)


def test_pathplanner_differential_drive(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"key 'holonomicMode': .*differential drive"):
        import_robot(_settings(tmp_path, holonomicMode=False))


def test_pathplanner_bad_and_missing_values(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"key 'flModuleX': must be a number, got 'a'"):
        import_robot(_settings(tmp_path, flModuleX="a"))
    imported = import_robot(_settings(tmp_path, driveWheelRadius=None, maxDriveSpeed=None))
    assert {w.radius for w in imported.robot.wheels} == {0.1}
    assert {w.limits.wheel_speed for w in imported.robot.wheels} == {None}
    assert "no driveWheelRadius; 0.1 m is a placeholder" in imported.notes
    with pytest.raises(ConfigError, match=r"the robot read from it is not valid .*same position"):
        import_robot(_settings(tmp_path, frModuleY=0.2921))
    other = tmp_path / "package.json"
    other.write_text('{"name": "x"}', encoding="utf-8")
    with pytest.raises(ConfigError, match=r"JSON, but not a PathPlanner settings.json"):
        import_robot(other)


# -- the command line -------------------------------------------------------------------------


@pytest.mark.parametrize("source", [URDF, SETTINGS])
def test_robot_from_prints_toml_and_notes(source: Path) -> None:
    result = CliRunner().invoke(app, ["robot", "--from", str(source)])
    assert result.exit_code == 0, result.output
    imported = import_robot(source)
    assert result.stdout == imported_robot_toml(imported, source)
    assert parse_robot(tomllib.loads(result.stdout)) == imported.robot
    assert result.stderr.splitlines() == [f"wmr-limit: note: {n}" for n in imported.notes]


def test_robot_from_errors() -> None:
    runner = CliRunner()
    both = runner.invoke(app, ["robot", "--from", str(URDF), "--robot", "x.toml"])
    assert both.exit_code == 2
    assert both.stderr == "wmr-limit: error: choose one of --robot and --from\n"
    missing = runner.invoke(app, ["robot", "--from", "nope.urdf"])
    assert missing.exit_code == 2
    assert missing.stderr.startswith("wmr-limit: error: nope.urdf: no such file; pass a URDF")


def test_the_readme_example_is_real() -> None:
    """The README shows part of this command's output (a text block: the README's console
    examples run in a copy of sample_logs only)."""
    readme = (Path(__file__).parents[2] / "README.md").read_text(encoding="utf-8")
    command = "$ wmr-limit robot --from tests/io/data/settings.json\n"
    block = readme[readme.index(command) + len(command) :].split("```", 1)[0]
    result = CliRunner().invoke(app, ["robot", "--from", str(SETTINGS)])
    assert result.exit_code == 0
    shown = [line for line in block.splitlines() if line.strip()]
    assert len(shown) >= 5
    printed = result.stdout.splitlines()
    for line in shown:
        assert line in printed, line
