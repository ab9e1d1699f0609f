"""The pilot (path tracking in front of both pipelines) and the open-loop replay it leaves.

* the law on its own: zero error gives the reference twist bit for bit, the feedback is
  proportional in the robot frame (a hand-worked oracle), bounded, and always finite;
* the odometer is the replay's ``integrate_path(odometry(...))``, one tick at a time;
* in a replay: a feasible replay on its path is unchanged by the pilot, the piloted sample
  path deviates less than the open-loop one, and ``pilot="none"`` is version 0.1's replay
  byte for byte (``tests/golden/open_loop_v0_1.json``, digests of 0.1's run folders).
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from mcap.reader import make_reader

from wmr_limit.batch import LogRequest, replay_to_folder
from wmr_limit.io.base import CommandSample
from wmr_limit.kinematics import Twist, make_twist, odometry
from wmr_limit.pilot import Odometer, PilotLaw, PilotMode, Pose, make_pose, pilot_command
from wmr_limit.replay import ReplayOptions, integrate_path, replay
from wmr_limit.robot import PilotGains, paper_robot
from wmr_limit.samples import fig9_log
from wmr_limit.servo import ServoConfig
from wmr_limit.stats import compute_stats

ROOT = Path(__file__).resolve().parents[1]
GOLDEN = Path(__file__).parent / "golden" / "open_loop_v0_1.json"
ROBOT = paper_robot()
T = ROBOT.period

coordinates = st.floats(-50.0, 50.0, allow_nan=False)
headings = st.floats(-20.0, 20.0, allow_nan=False)
speeds = st.floats(-5.0, 5.0, allow_nan=False)
poses = st.builds(Pose, coordinates, coordinates, headings)
twists = st.builds(Twist, speeds, speeds, speeds)
gain_values = st.floats(0.0, 20.0, allow_nan=False)  # at most 1 / T for T = 0.05 s
gains = st.builds(
    PilotGains,
    gain_values,
    gain_values,
    gain_values,
    st.floats(1e-3, 10.0),
    st.floats(1e-3, 10.0),
)


# -- the law ------------------------------------------------------------------------------------


@given(poses, twists, gains)
def test_zero_error_gives_the_reference_twist_exactly(
    pose: Pose, feed: Twist, k: PilotGains
) -> None:
    command = pilot_command(pose, feed, pose, k)
    assert command == feed  # ==, not approx: the pilot adds nothing on the path


@given(poses, twists, poses, gains)
def test_the_pilots_command_is_finite_and_its_corrections_bounded(
    reference: Pose, feed: Twist, pose: Pose, k: PilotGains
) -> None:
    command = pilot_command(reference, feed, pose, k)
    assert all(math.isfinite(v) for v in command)
    error = math.remainder(reference.yaw - pose.yaw, 2 * math.pi)
    c, s = math.cos(error), math.sin(error)
    forward = (c * feed.vx - s * feed.vy, s * feed.vx + c * feed.vy)
    correction = math.hypot(command.vx - forward[0], command.vy - forward[1])
    assert correction <= k.max_correction * (1 + 1e-9) + 1e-12
    assert abs(command.omega - feed.omega) <= k.max_yaw_correction * (1 + 1e-9) + 1e-12


@given(poses, twists, poses)
def test_the_loops_pilot_law_takes_whole_number_gains_as_the_floats_they_are(
    reference: Pose, feed: Twist, pose: Pose
) -> None:
    """PilotLaw (what the loop runs) reads the gains once, as floats: gains given as ints
    (a hand-written robot file) give the bits of the same gains as floats."""
    as_ints = PilotLaw(PilotGains(kx=4, ky=3, kyaw=2, max_correction=1, max_yaw_correction=2))
    as_floats = PilotLaw(PilotGains(4.0, 3.0, 2.0, 1.0, 2.0))
    assert as_ints.command(reference, feed, pose) == as_floats.command(reference, feed, pose)


def test_the_feedback_is_proportional_in_the_robot_frame() -> None:
    """Worked by hand: the robot faces +y (yaw pi/2), the reference is 0.1 m further along
    +x of the start frame, i.e. 0.1 m to the robot's right (-y in its frame), and 0.05 rad
    further round; the reference twist is 0.3 m/s forward in the reference's frame."""
    k = PilotGains(kx=1.0, ky=3.0, kyaw=2.0)
    pose = Pose(0.0, 0.0, math.pi / 2)
    reference = Pose(0.1, 0.0, math.pi / 2 + 0.05)
    command = pilot_command(reference, Twist(0.3, 0.0, 0.1), pose, k)
    # Feedforward turned by the heading error: 0.3 (cos 0.05, sin 0.05) in the robot frame.
    assert command.vx == pytest.approx(0.3 * math.cos(0.05) + 1.0 * 0.0, abs=1e-12)
    assert command.vy == pytest.approx(0.3 * math.sin(0.05) + 3.0 * -0.1, abs=1e-12)
    assert command.omega == pytest.approx(0.1 + 2.0 * 0.05, abs=1e-12)


def test_large_errors_are_corrected_at_the_bounds() -> None:
    k = PilotGains(kx=4.0, ky=4.0, kyaw=4.0, max_correction=1.0, max_yaw_correction=2.0)
    command = pilot_command(Pose(30.0, 40.0, 3.0), Twist(0.0, 0.0, 0.0), Pose(0, 0, 0), k)
    assert math.hypot(command.vx, command.vy) == pytest.approx(1.0, rel=1e-12)
    assert command.vy / command.vx == pytest.approx(40.0 / 30.0)  # towards the reference
    assert command.omega == 2.0


def test_heading_errors_are_taken_the_short_way_round() -> None:
    k = PilotGains(kyaw=1.0)
    command = pilot_command(Pose(0, 0, 2 * math.pi - 0.1), Twist(0, 0, 0), Pose(0, 0, 0), k)
    assert command.omega == pytest.approx(-0.1)


wheel_ticks = st.lists(
    st.tuples(
        st.lists(st.floats(-4.0, 4.0), min_size=4, max_size=4),
        st.lists(st.floats(-2.0, 2.0), min_size=4, max_size=4),
    ),
    min_size=1,
    max_size=30,
)
"""Ticks of the paper robot's four wheels: (steering angles in rad, wheel speeds in m/s)."""


@given(wheel_ticks)
def test_the_odometer_is_integrate_path_of_odometry(
    wheels: list[tuple[list[float], list[float]]],
) -> None:
    steer = np.array([w[0] for w in wheels])
    speed = np.array([w[1] for w in wheels])
    twist, _ = odometry(ROBOT, steer, speed)
    x, y, yaw = integrate_path(twist, T)
    odometer = Odometer(ROBOT)
    poses_seen = []
    for angles, speeds_ in wheels:
        poses_seen.append(odometer.pose)
        odometer.advance(angles, speeds_)
    np.testing.assert_allclose(np.array(poses_seen), np.column_stack([x, y, yaw]), atol=1e-9)


@given(wheel_ticks)
def test_move_is_advance_without_making_the_pose(
    wheels: list[tuple[list[float], list[float]]],
) -> None:
    """What the loop runs (move, then x, y, yaw) and the public advance and pose: the same
    floats to the last bit, tick by tick, as the midpoint rule written out here on the
    odometer's twist (the pose was computed so before it was held as three floats)."""
    advanced, moved = Odometer(ROBOT), Odometer(ROBOT)
    x = y = yaw = 0.0
    for angles, speeds_ in wheels:
        vx, vy, omega = moved.twist(angles, speeds_)
        heading = yaw + 0.5 * omega * T
        x, y, yaw = (
            x + (vx * math.cos(heading) - vy * math.sin(heading)) * T,
            y + (vx * math.sin(heading) + vy * math.cos(heading)) * T,
            yaw + omega * T,
        )
        returned = advanced.advance(angles, speeds_)
        assert moved.move(angles, speeds_) is None
        assert type(returned) is Pose and type(moved.pose) is Pose
        assert returned == advanced.pose == moved.pose == (moved.x, moved.y, moved.yaw)
        assert [v.hex() for v in moved.pose] == [v.hex() for v in (x, y, yaw)]


def test_the_odometer_pose_can_be_set_and_makes_from_any_iterable() -> None:
    odometer = Odometer(ROBOT)
    odometer.pose = Pose(1.0, -2.0, 0.5)
    assert (odometer.x, odometer.y, odometer.yaw) == (1.0, -2.0, 0.5)
    assert odometer.advance((0.0,) * 4, (0.0,) * 4) == Pose(1.0, -2.0, 0.5)  # standing
    assert make_pose([1.0, 2.0, 3.0]) == make_pose(v for v in (1.0, 2.0, 3.0)) == (1.0, 2.0, 3.0)
    assert type(make_twist([0.1, 0.2, 0.3])) is Twist


# -- in a replay ----------------------------------------------------------------------------


def gentle_drive() -> list[CommandSample]:
    """A drive every tick of which is feasible: a slow speed ramp, then a slow turn."""
    out = []
    for k in range(200):
        vx = min(0.3, 0.01 * k)
        omega = 0.0 if k < 60 else min(0.2, 0.001 * (k - 60))
        out.append(CommandSample(round(k * T, 9), vx, 0.0, omega))
    return out


@pytest.mark.parametrize("servo", ["limited", "ideal"])
def test_a_feasible_replay_on_its_path_is_unchanged_by_the_pilot(servo: str) -> None:
    options = ReplayOptions(servo=ServoConfig(kind=servo))  # type: ignore[arg-type]
    open_loop = replay(iter(gentle_drive()), ROBOT, dataclasses.replace(options, pilot="none"))  # type: ignore[arg-type]
    piloted = replay(iter(gentle_drive()), ROBOT, options)
    assert open_loop.trace.feasible.all()
    assert piloted.trace.feasible.all() and not piloted.trace.modified.any()
    assert piloted.options.pilot == "track"
    for name in ("vx_opt", "vy_opt", "omega_opt", "x", "y", "yaw"):
        np.testing.assert_allclose(
            getattr(piloted.trace, name), getattr(open_loop.trace, name), atol=1e-9, err_msg=name
        )
    assert piloted.trace.vx_pilot is not None
    np.testing.assert_allclose(piloted.trace.vx_pilot, piloted.trace.vx_des, atol=1e-9)
    np.testing.assert_allclose(
        piloted.trace.wheels("steer_set"), open_loop.trace.wheels("steer_set"), atol=1e-9
    )


def test_the_piloted_sample_path_deviates_less_than_the_open_loop_one() -> None:
    """The paper's Fig. 9(c): with a path controller in the loop the limited path stays
    close to the desired one; open loop it drifts."""
    commands, states = fig9_log(ROBOT)
    figures = {}
    for pilot in ("none", "track"):
        result = replay(iter(commands + states), ROBOT, ReplayOptions(pilot=pilot))  # type: ignore[arg-type]
        figures[pilot] = compute_stats(result)
    piloted, open_loop = figures["track"], figures["none"]
    assert piloted["violations"]["limited"] == 0
    worst, drift = "path_deviation_max_m", "path_deviation_final_m"
    assert piloted[worst]["limited"] < 0.75 * open_loop[worst]["limited"]
    assert piloted[drift]["limited"] < 0.01 < open_loop[drift]["limited"]
    assert piloted[worst]["unlimited"] < open_loop[worst]["unlimited"]


def test_the_pilots_commands_are_their_own_trace_columns() -> None:
    commands, _ = fig9_log(ROBOT)
    piloted = replay(iter(commands), ROBOT).trace
    open_loop = replay(iter(commands), ROBOT, ReplayOptions(pilot=PilotMode.NONE)).trace
    assert piloted.piloted and not open_loop.piloted
    assert "vx_pilot" in piloted.column_names() and "vx_pilot" not in open_loop.column_names()
    np.testing.assert_array_equal(piloted.vx_des, open_loop.vx_des)  # the log's, kept
    assert piloted.omega_pilot_unl is not None
    assert not np.array_equal(piloted.omega_pilot_unl, piloted.omega_des)  # corrected
    # The limiter's input is the pilot's command: where it left it, it is the output.
    assert piloted.vx_pilot is not None
    kept = ~piloted.modified
    np.testing.assert_array_equal(piloted.vx_opt[kept], piloted.vx_pilot[kept])


def test_gains_on_a_faster_period_are_checked_against_it() -> None:
    from wmr_limit.errors import ConfigError

    robot = dataclasses.replace(ROBOT, pilot=PilotGains(kx=15.0))
    with pytest.raises(ConfigError, match=r"key 'pilot.kx'.* at most 10 1/s") as err:
        replay(iter(gentle_drive()), robot, ReplayOptions(period=0.1))
    assert err.value.key == "pilot.kx"


# -- the open loop is version 0.1's replay --------------------------------------------------


def _sha(text: str | bytes) -> str:
    return hashlib.sha256(text.encode() if isinstance(text, str) else text).hexdigest()


def run_digest(folder: Path) -> dict[str, Any]:
    """What must not change in an open-loop run folder: every trace.csv column but the
    timing (``limiter_us``), commands.csv, the command messages of commands.mcap, and the
    statistics but the timings."""
    with (folder / "trace.csv").open(encoding="utf-8", newline="") as handle:
        rows = list(csv.reader(handle))
    header = rows[0]
    digest: dict[str, Any] = {"trace.csv header": _sha(",".join(header))}
    for i, name in enumerate(header):
        if name != "limiter_us":
            digest[f"trace.csv {name}"] = _sha("\n".join(row[i] for row in rows[1:]))
    digest["commands.csv"] = _sha((folder / "commands.csv").read_bytes())
    messages = hashlib.sha256()
    with (folder / "commands.mcap").open("rb") as handle:
        for schema, channel, message in make_reader(handle).iter_messages():
            if channel.topic != "/wmr/limiter":
                head = f"{channel.topic} {schema.name if schema else ''} {message.log_time}"
                messages.update(f"{head} {message.publish_time} {message.sequence} ".encode())
                messages.update(message.data)
    digest["commands.mcap commands"] = messages.hexdigest()
    stats = json.loads((folder / "stats.json").read_text(encoding="utf-8"))
    digest["stats"] = {k: v for k, v in stats.items() if k != "limiter_us"}
    return digest


CASES = [
    ("fig9.mcap", "sim"),
    ("fig9_ros2.mcap", "sim"),
    ("fig9.csv", "sim"),
    ("fig9.mcap", "log"),
]
# In log mode these figures are defined anew (tests/test_stats.py); the rest is 0.1's.
LOG_MODE_REDEFINED = {"violations", "steer_rate_max", "steer_accel_max", "per_wheel"}


# The digests are of 0.1's files as numpy 2.4 computed them.  Another numpy release rounds
# the odometry's matrix products differently in the last bit (seen: numpy 2.5 changes y,
# yaw and slip in the ninth digit), so bytes can only be compared on the same numpy; the
# values themselves are compared at 1e-9 on every numpy by tests/test_golden.py.
DIGEST_NUMPY = (2, 4)
SAME_NUMPY = tuple(int(part) for part in np.__version__.split(".")[:2]) == DIGEST_NUMPY


@pytest.mark.skipif(not SAME_NUMPY, reason=f"0.1's digests are of numpy {DIGEST_NUMPY} output")
@pytest.mark.parametrize(("name", "state"), CASES, ids=[f"{n}-{s}" for n, s in CASES])
def test_the_open_loop_replay_is_version_0_1_byte_for_byte(
    name: str, state: str, tmp_path: Path
) -> None:
    golden = json.loads(GOLDEN.read_text(encoding="utf-8"))[f"{name} {state}"]
    options = ReplayOptions(state_source=state, pilot=PilotMode.NONE)  # type: ignore[arg-type]
    replay_to_folder(LogRequest(ROOT / "sample_logs" / name, ROBOT, options), tmp_path)
    actual = run_digest(tmp_path)
    files = {k: v for k, v in golden.items() if k != "stats"}
    assert {k: actual[k] for k in files} == files
    assert set(actual) - set(golden) == set()  # no column more, none less
    old = golden["stats"]
    redefined = LOG_MODE_REDEFINED if state == "log" else set()
    for key, value in old.items():
        if key not in redefined:
            assert actual["stats"][key] == value, key


@pytest.mark.parametrize("steer, speed", [((0.0,) * 3, (1.0,) * 4), ((0.0,) * 4, (1.0,) * 5)])
def test_odometer_refuses_wheel_values_of_another_robot(
    steer: tuple[float, ...], speed: tuple[float, ...]
) -> None:
    odometer = Odometer(ROBOT)
    with pytest.raises(ValueError, match="the robot has 4 wheels"):
        odometer.advance(steer, speed)
    with pytest.raises(ValueError, match="the robot has 4 wheels"):
        odometer.twist(steer, speed)
    assert odometer.pose == Pose(0.0, 0.0, 0.0)  # unmoved


def test_make_pose_is_a_pose() -> None:
    made = make_pose((1.0, -2.0, 0.5))
    assert type(made) is Pose and made == Pose(1.0, -2.0, 0.5) and made.yaw == 0.5
