"""The shipped sample logs: one drive like the paper's experiment, made deterministically.

The desired commands come from a simple "pilot" on a path of straight lines and curves of
changing curvature, an S-curve whose curvature flips sign, a stretch driven sideways and a
turn on the spot, at 20 Hz (the paper's control rate).  They break the paper's steering
limits wherever the curvature or the direction of travel changes abruptly.

The measured wheel states are what the robot would report while running the limiter: the
closed-loop limited pipeline's servo states, quantised to a 4096-count steering encoder and
0.001 rad/s drive resolution.  No randomness: :func:`write_samples` makes the same bytes
every time (``wmr-limit sample`` checks that).
"""

from __future__ import annotations

import math
from pathlib import Path

from wmr_limit.io.base import CommandSample, WheelSample
from wmr_limit.kinematics import Twist
from wmr_limit.limiter import Limiter
from wmr_limit.robot import Robot, paper_robot
from wmr_limit.servo import Servo

__all__ = ["SAMPLE_FILES", "fig9_commands", "fig9_log", "write_samples"]

SAMPLE_FILES = ("fig9.mcap", "fig9_ros2.mcap", "fig9.csv")

_ENCODER_STEP = 2 * math.pi / 4096  # rad per count
_DRIVE_STEP = 1e-3  # rad/s


def _smooth(x: float) -> float:
    """0 -> 1 smoothly for x in [0, 1] (cubic ease)."""
    x = min(max(x, 0.0), 1.0)
    return x * x * (3.0 - 2.0 * x)


def _desired(t: float) -> Twist:
    """The pilot's command at time t (s): (vx, vy) m/s, omega rad/s."""
    speed = 0.8
    if t < 2.0:  # accelerate straight ahead
        return Twist(speed * _smooth(t / 2.0), 0.0, 0.0)
    if t < 4.0:  # straight
        return Twist(speed, 0.0, 0.0)
    if t < 8.0:  # a curve whose curvature rises to 1.25 1/m and falls again (polar spline)
        curvature = 1.25 * math.sin(math.pi * (t - 4.0) / 4.0)
        return Twist(speed, 0.0, speed * curvature)
    if t < 9.0:  # straight
        return Twist(speed, 0.0, 0.0)
    if t < 11.0:  # S-curve: left at 1 1/m ...
        return Twist(speed, 0.0, speed * 1.0)
    if t < 13.0:  # ... flipping at once to right at 1 1/m
        return Twist(speed, 0.0, -speed * 1.0)
    if t < 14.5:  # straight, slowing down
        return Twist(speed * (1.0 - 0.5 * _smooth((t - 13.0) / 1.5)), 0.0, 0.0)
    if t < 18.5:  # sideways to the left (the wheels turn 90 degrees at once)
        return Twist(0.0, 0.4, 0.0)
    if t < 19.5:  # stop
        return Twist(0.0, 0.0, 0.0)
    if t < 23.5:  # turn on the spot
        return Twist(0.0, 0.0, 0.8)
    if t < 24.5:  # stop
        return Twist(0.0, 0.0, 0.0)
    if t < 28.0:  # away diagonally with a gentle turn
        return Twist(0.5 * _smooth((t - 24.5) / 1.0), 0.3 * _smooth((t - 24.5) / 1.0), 0.2)
    return Twist(0.0, 0.0, 0.0)


DURATION = 29.0


def fig9_commands(robot: Robot | None = None) -> list[CommandSample]:
    """The desired commands at the robot's rate, timestamps k T from 0."""
    robot = robot if robot is not None else paper_robot()
    count = round(DURATION / robot.period)
    return [
        CommandSample(round(k * robot.period, 9), *_desired(k * robot.period)) for k in range(count)
    ]


def fig9_log(robot: Robot | None = None) -> tuple[list[CommandSample], list[WheelSample]]:
    """The sample drive: desired commands and the wheel states measured while limiting."""
    robot = robot if robot is not None else paper_robot()
    commands = fig9_commands(robot)
    limiter = Limiter(robot)
    servo = Servo(robot)
    states = []
    for sample in commands:
        state = servo.state
        assert state.drive is not None
        states.append(
            WheelSample(
                sample.t,
                tuple(round(a / _ENCODER_STEP) * _ENCODER_STEP for a in state.steer),
                tuple(round(d / _DRIVE_STEP) * _DRIVE_STEP for d in state.drive),
            )
        )
        result = limiter.step(Twist(sample.vx, sample.vy, sample.omega), state)
        servo.step(result.steer_set, result.wheel_speed_set)
    return commands, states


def write_samples(out_dir: Path, robot: Robot | None = None) -> list[Path]:
    """Write the three sample logs into ``out_dir``; returns their paths."""
    from wmr_limit.io import writers

    robot = robot if robot is not None else paper_robot()
    commands, states = fig9_log(robot)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = [out_dir / name for name in SAMPLE_FILES]
    writers.write_log_mcap_json(paths[0], robot, commands, states)
    writers.write_log_mcap_ros2(paths[1], robot, commands, states)
    writers.write_log_csv(paths[2], robot, commands, states)
    return paths
