from __future__ import annotations

import math
from pathlib import Path

import pytest

from wmr_limit.errors import ConfigError
from wmr_limit.robot import load_robot, paper_robot, parse_robot, robot_to_toml

EXAMPLE = """
name = "paper-4ws"
period = 0.05                  # s, control period T
reference_point = [0.0, 0.0]   # m
[limits]
steer_rate = 1.5707963         # rad/s
steer_accel = 15.707963        # rad/s^2
wheel_speed = 2.0              # m/s, optional
wheel_accel = 4.0              # m/s^2, optional
[[wheels]]
name = "fl"
position = [0.30, 0.25]
radius = 0.10
steer_joint = "fl_steer_joint"
drive_joint = "fl_drive_joint"
steer_rate = 1.0
[[wheels]]
name = "rr"
position = [-0.30, -0.25]
radius = 0.10
steer_joint = "rr_steer_joint"
drive_joint = "rr_drive_joint"
"""


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "robot.toml"
    path.write_text(text, encoding="utf-8")
    return path


def test_issue_example_loads_with_per_wheel_override(tmp_path: Path) -> None:
    robot = load_robot(write(tmp_path, EXAMPLE))
    assert robot.wheel_names == ("fl", "rr")
    assert robot.wheels[0].limits.steer_rate == 1.0
    assert robot.wheels[1].limits.steer_rate == pytest.approx(1.5707963)
    assert robot.wheels[1].limits.wheel_accel == 4.0
    assert robot.period == 0.05


def test_paper_robot_has_the_papers_limits() -> None:
    robot = paper_robot()
    assert len(robot.wheels) == 4
    assert robot.period == 0.05
    for wheel in robot.wheels:
        assert wheel.limits.steer_rate == pytest.approx(math.pi / 2)
        assert wheel.limits.steer_accel == pytest.approx(10 * math.pi / 2)


def test_toml_round_trip_is_exact(tmp_path: Path) -> None:
    original = load_robot(write(tmp_path, EXAMPLE))
    again = load_robot(write(tmp_path, robot_to_toml(original)))
    assert again == original
    assert load_robot(write(tmp_path, robot_to_toml(paper_robot()))) == paper_robot()


@pytest.mark.parametrize(
    ("edit", "fragment"),
    [
        (lambda t: t.replace("period = 0.05", "period = 0.0"), "key 'period'"),
        (lambda t: t.replace("period = 0.05", "period = -1"), "positive"),
        (lambda t: t.replace('name = "rr"', 'name = "fl"'), "duplicate wheel name 'fl'"),
        (lambda t: t.replace("[-0.30, -0.25]", "[0.30, 0.25]"), "same position"),
        (lambda t: t.replace("steer_accel = 15.707963", "steer_accel = 0"), "steer_accel"),
        (lambda t: t.replace("wheel_speed = 2.0", "wheel_sped = 2.0"), "key 'limits.wheel_sped'"),
        (lambda t: "bogus = 1\n" + t, "key 'bogus': unknown key"),
        (
            lambda t: t.replace(
                'radius = 0.10\nsteer_joint = "rr', 'radius = -0.1\nsteer_joint = "rr'
            ),
            "wheels[1].radius",
        ),
        (lambda t: t.replace("position = [0.30, 0.25]", "position = [0.30]"), "wheels[0].position"),
        (lambda t: t[: t.index('[[wheels]]\nname = "rr"')], "at least two"),
        (
            lambda t: t.replace("steer_rate = 1.5707963 ", 'steer_rate = "fast" '),
            "must be a number",
        ),
        (lambda t: t + "\n[[[", "not valid TOML"),
    ],
)
def test_bad_configs_name_the_file_and_key(tmp_path: Path, edit, fragment: str) -> None:  # type: ignore[no-untyped-def]
    path = write(tmp_path, edit(EXAMPLE))
    with pytest.raises(ConfigError) as info:
        load_robot(path)
    message = str(info.value)
    assert fragment in message
    assert str(path) in message
    assert "\n" not in message


def test_missing_file_says_how_to_start_one(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="wmr-limit robot"):
        load_robot(tmp_path / "nope.toml")


def test_missing_required_limit_names_the_wheel() -> None:
    data = {
        "period": 0.05,
        "wheels": [
            {"name": "a", "position": [0.0, 0.2], "radius": 0.1, "steer_rate": 1.0},
            {"name": "b", "position": [0.0, -0.2], "radius": 0.1, "steer_rate": 1.0},
        ],
    }
    with pytest.raises(ConfigError, match=r"wheels\[0\].steer_accel"):
        parse_robot(data)


def test_length_scale_defaults_to_farthest_wheel() -> None:
    assert paper_robot().length_scale == pytest.approx(math.hypot(0.30, 0.25))


def _wheel(name: str, x: float, y: float, **keys: object) -> dict[str, object]:
    return {"name": name, "position": [x, y], "radius": 0.1, **keys}


_BASE = {"name": "r", "period": 0.05, "limits": {"steer_rate": 1.0, "steer_accel": 2.0}}


@pytest.mark.parametrize(
    ("data", "message"),
    [
        (
            {**_BASE, "wheels": [_wheel("a", 0, 0.3), _wheel("a", 1e9, 0)]},
            "key 'wheels[1].name': duplicate wheel name 'a' (also wheels[0])",
        ),
        (
            {**_BASE, "wheels": [_wheel("a b", 0, 0.3, radius=-1), _wheel("c", 1, 0)]},
            "key 'wheels[0].name': wheel name 'a b' may hold only letters",
        ),
        (
            {**_BASE, "wheels": [_wheel("a", 0, 0), {"name": "c", "position": "x", "radius": "y"}]},
            "key 'wheels[1].position': must be [x, y] in metres, got 'x'",
        ),
        ({**_BASE, "limits": 3}, "key 'limits': must be a table [limits]"),
        (
            {
                **_BASE,
                "wheels": [_wheel("a", 0, 0), {"name": "c", "position": "x", "steer_joint": ""}],
            },
            "key 'wheels[1].steer_joint': must be a non-empty string, got ''",
        ),
        (
            {**_BASE, "period": 100.0, "wheels": [_wheel("a", 0, 0.3)]},
            "key 'period': control period must be between 1e-06 and 10 s, got 100.0",
        ),
        (
            {
                **_BASE,
                "wheels": [_wheel("a", 0, 0, steer_rate="fast", drive_joint=3), _wheel("c", 1, 0)],
            },
            "key 'wheels[0].steer_rate': must be a number, got 'fast'",
        ),
        (
            {
                **_BASE,
                "limits": {"steer_rate": -1.0, "steer_accel": 2.0},
                "wheels": [_wheel("a", 0, 0.3, radius=0.0), _wheel("c", 1, 0)],
            },
            "key 'wheels[0].radius': wheel radius must be a positive number of metres",
        ),
        (
            {**_BASE, "wheels": [_wheel("a", 0, 0), _wheel("c", 0, 0)]},
            "key 'length_scale': must be a positive length in m (at most 1000), got 0.0 (wheels"
            " all on the reference point?)",
        ),
        (
            {**_BASE, "wheels": [_wheel("a", 0, 0.3), _wheel("c", 0, 0.3)]},
            "key 'wheels': wheels 'a' and 'c' are at the same position [0.0, 0.3]",
        ),
    ],
)
def test_of_several_problems_the_first_checked_is_reported(
    data: dict[str, object], message: str
) -> None:
    """The order of the checks (parse, then validate) decides which error a file with
    several problems gets; these are the messages the checks gave before they were split."""
    with pytest.raises(ConfigError) as caught:
        parse_robot(data)
    assert str(caught.value).startswith(message)


PILOT = """
[pilot]
kx = 3.0
ky = 2.5
kyaw = 1.0
max_correction = 0.5
max_yaw_correction = 0.8
"""


def test_the_pilot_table_loads_and_round_trips(tmp_path: Path) -> None:
    from wmr_limit.robot import PilotGains

    robot = load_robot(write(tmp_path, EXAMPLE + PILOT))
    assert robot.pilot == PilotGains(3.0, 2.5, 1.0, 0.5, 0.8)
    assert load_robot(write(tmp_path, robot_to_toml(robot))) == robot
    assert load_robot(write(tmp_path, EXAMPLE)).pilot == PilotGains()  # the defaults
    partial = load_robot(write(tmp_path, EXAMPLE + "[pilot]\nkyaw = 0\n")).pilot
    assert (partial.kx, partial.kyaw) == (PilotGains().kx, 0.0)
    assert "[pilot]" in robot_to_toml(paper_robot())


@pytest.mark.parametrize(
    ("table", "fragment"),
    [
        ("kx = -1.0", "key 'pilot.kx': must be a finite gain >= 0 in 1/s, got -1.0; 4.0 closes"),
        ("ky = nan", "key 'pilot.ky': must be a finite gain >= 0"),
        ("kyaw = 25.0", "key 'pilot.kyaw': gain 25.0 1/s times the control period 0.05 s"),
        ("kyaw = 25.0", "use at most 20 1/s"),
        ("kx = true", "key 'pilot.kx': must be a number, got True"),
        ("max_correction = 0.0", "key 'pilot.max_correction': must be a positive finite"),
        ("max_yaw_correction = inf", "key 'pilot.max_yaw_correction': must be a positive"),
        ("gain = 1.0", "key 'pilot.gain': unknown key; known keys here are kx, ky, kyaw"),
    ],
)
def test_bad_pilot_gains_name_the_file_the_key_and_the_fix(
    tmp_path: Path, table: str, fragment: str
) -> None:
    path = write(tmp_path, EXAMPLE + f"[pilot]\n{table}\n")
    with pytest.raises(ConfigError) as info:
        load_robot(path)
    message = str(info.value)
    assert fragment in message
    assert str(path) in message
    assert "\n" not in message


def test_a_pilot_that_is_not_a_table_is_refused(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"key 'pilot': must be a table \[pilot\]"):
        load_robot(write(tmp_path, 'pilot = "fast"\n' + EXAMPLE))
