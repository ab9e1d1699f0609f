"""A tiny closed loop for limiter tests: an ideal servo that follows every set value."""

from __future__ import annotations

from collections.abc import Iterable

from wmr_limit.kinematics import Twist
from wmr_limit.limiter import StepResult, WheelState
from wmr_limit.methods import CommandLimiter


def run_ideal(
    limiter: CommandLimiter, commands: Iterable[Twist], start: WheelState | None = None
) -> list[StepResult]:
    """Step ``limiter`` (any method) through ``commands``; the wheels reach each set value."""
    robot = limiter.robot
    state = start if start is not None else WheelState.at_rest(len(robot.wheels))
    results = []
    for command in commands:
        result = limiter.step(command, state)
        rates = tuple(
            (new - old) / robot.period
            for new, old in zip(result.steer_set, state.steer, strict=True)
        )
        state = WheelState(result.steer_set, rates, result.drive_set)
        results.append(result)
    return results
