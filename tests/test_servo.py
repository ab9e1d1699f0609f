from __future__ import annotations

import math
import pickle

import pytest

from wmr_limit.robot import paper_robot
from wmr_limit.servo import Servo, ServoConfig

ROBOT = paper_robot()
T = ROBOT.period
RATE = math.pi / 2
ACCEL = 10 * math.pi / 2


def test_limited_servo_saturates_rate_and_acceleration() -> None:
    servo = Servo(ROBOT)
    state = servo.step((1.0,) * 4, (0.0,) * 4)
    assert state.steer_rate[0] == pytest.approx(ACCEL * T)  # one tick of acceleration
    assert servo.saturated == [True] * 4
    peak = 0.0
    for _ in range(80):
        state = servo.step((3.0,) * 4, (0.0,) * 4)
        assert abs(state.steer_rate[0]) <= RATE + 1e-12
        assert abs(servo.steer_accel[0]) <= ACCEL + 1e-9
        peak = max(peak, state.steer_rate[0])
        assert state.steer[0] <= 3.0 + 0.02  # brakes in time: little overshoot
    assert peak == pytest.approx(RATE)
    assert state.steer[0] == pytest.approx(3.0, abs=1e-9)


def test_reachable_set_value_is_reached_exactly() -> None:
    servo = Servo(ROBOT)
    target = 0.5 * ACCEL * T * T
    servo.step((target,) * 4, (0.0,) * 4)
    assert servo.steer[0] == pytest.approx(target, abs=1e-15)
    assert servo.saturated == [False] * 4


def test_ideal_servo_follows_exactly() -> None:
    servo = Servo(ROBOT, ServoConfig(kind="ideal"))
    servo.step((2.0, -2.0, 1.0, 0.0), (1.0,) * 4)
    assert servo.steer == [2.0, -2.0, 1.0, 0.0]
    assert servo.steer_rate[0] == pytest.approx(2.0 / T)


def test_delay_holds_the_set_value_one_tick() -> None:
    servo = Servo(ROBOT, ServoConfig(kind="ideal", delay_ticks=1))
    servo.step((1.0,) * 4, (0.0,) * 4)
    assert servo.steer[0] == 0.0
    servo.step((2.0,) * 4, (0.0,) * 4)
    assert servo.steer[0] == 1.0


def test_lag_approaches_exponentially() -> None:
    servo = Servo(ROBOT, ServoConfig(kind="ideal", time_constant=0.1))
    servo.step((1.0,) * 4, (0.0,) * 4)
    assert servo.steer[0] == pytest.approx(1.0 - math.exp(-T / 0.1))


def test_drive_acceleration_limit() -> None:
    robot = ROBOT.with_limits(wheel_accel=2.0, wheel_speed=1.0)
    servo = Servo(robot)
    state = servo.step((0.0,) * 4, (5.0,) * 4)
    assert state.drive is not None
    assert state.drive[0] * 0.1 == pytest.approx(2.0 * T)
    for _ in range(100):
        state = servo.step((0.0,) * 4, (5.0,) * 4)
    assert servo.speed[0] == pytest.approx(1.0)


def test_bad_servo_config_is_rejected() -> None:
    from wmr_limit.errors import ConfigError

    with pytest.raises(ConfigError, match="delay"):
        Servo(ROBOT, ServoConfig(delay_ticks=3))
    with pytest.raises(ConfigError, match="time constant"):
        Servo(ROBOT, ServoConfig(time_constant=-1.0))


@pytest.mark.parametrize(
    "config",
    [ServoConfig(), ServoConfig(kind="ideal", delay_ticks=1), ServoConfig(time_constant=0.05)],
    ids=["limited", "ideal-delayed", "lagged"],
)
def test_advance_moves_as_step_does(config: ServoConfig) -> None:
    """advance() is step() without the returned state: the same motion, tick by tick."""
    stepped, advanced = Servo(ROBOT, config), Servo(ROBOT, config)
    for k in range(40):
        steer_set = tuple(math.sin(0.3 * k + i) * 2.0 for i in range(4))
        speed_set = tuple(math.cos(0.2 * k - i) * 3.0 for i in range(4))
        state = stepped.step(steer_set, speed_set)
        assert advanced.advance(steer_set, speed_set) is None
        assert advanced.state == state == stepped.state
        assert advanced.saturated == stepped.saturated
        assert advanced.steer_accel == stepped.steer_accel


@pytest.mark.parametrize(
    "config",
    [ServoConfig(), ServoConfig(kind="ideal"), ServoConfig(delay_ticks=1, time_constant=0.05)],
    ids=["limited", "ideal", "delayed-lagged"],
)
@pytest.mark.parametrize("given_as", [tuple, list])
def test_any_saturated_is_any_of_saturated(config: ServoConfig, given_as: type) -> None:
    """The loop counts saturated ticks by ``any_saturated``: it is ``any(saturated)`` after
    every step (set values as tuples or lists), after a pickle, and both kinds of tick
    occur here."""
    servo = Servo(ROBOT, config)
    seen = set()
    for k in range(60):
        steer_set = given_as(math.sin(0.4 * k + i) * (3.0 if k % 7 else 0.01) for i in range(4))
        speed_set = given_as(math.cos(0.2 * k - i) * 3.0 for i in range(4))
        servo.advance(steer_set, speed_set)
        assert servo.any_saturated is any(servo.saturated)
        seen.add(servo.any_saturated)
        again = pickle.loads(pickle.dumps(servo))
        assert again.any_saturated is servo.any_saturated
    assert seen == ({False} if config.kind == "ideal" else {False, True})
