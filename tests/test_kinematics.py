from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from strategies import robots, twists
from wmr_limit.kinematics import (
    AT_ICR,
    STANDSTILL,
    Twist,
    WheelGeometry,
    icr_point,
    icr_to_unit,
    inverse_kinematics,
    make_twist,
    nearest_equivalent_angle,
    odometry,
    round_half_even,
    twist_to_unit,
    unit_to_icr_point,
    wheel_velocity,
)
from wmr_limit.robot import Robot, paper_robot


def test_ik_straight_ahead() -> None:
    angles, speeds = inverse_kinematics(paper_robot(), Twist(1.0, 0.0, 0.0))
    assert_allclose(angles, 0.0, atol=1e-15)
    assert_allclose(speeds, 1.0, rtol=1e-15)


def test_ik_turn_on_the_spot_by_hand() -> None:
    # Front-left wheel at (0.30, 0.25): v = omega x r = (-0.25, 0.30) for omega = 1 rad/s.
    # Heading atan2(0.30, -0.25) = 2.2655 rad; nearest 0 is 2.2655 - pi, driven backwards.
    angles, speeds = inverse_kinematics(paper_robot(), Twist(0.0, 0.0, 1.0))
    assert angles[0] == pytest.approx(math.atan2(0.30, -0.25) - math.pi, abs=1e-12)
    assert speeds[0] == pytest.approx(-math.hypot(0.30, 0.25), abs=1e-12)
    # Rear-right wheel at (-0.30, -0.25): v = (0.25, -0.30), heading -0.876 rad, forwards.
    assert angles[3] == pytest.approx(math.atan2(-0.30, 0.25), abs=1e-12)
    assert speeds[3] == pytest.approx(math.hypot(0.30, 0.25), abs=1e-12)


def test_ik_wheel_on_the_icr_keeps_reference_angle() -> None:
    robot = paper_robot()
    # ICR exactly on the front-left wheel: m = p + (-vy, vx) / omega = (0.30, 0.25) (Eq. 2-4)
    twist = Twist(0.25, -0.30, 1.0)
    assert icr_point(twist) == pytest.approx((0.30, 0.25))
    angles, speeds = inverse_kinematics(robot, twist, (0.7, 0.0, 0.0, 0.0))
    assert angles[0] == 0.7
    assert speeds[0] == 0.0


def test_icr_of_a_left_turn() -> None:
    assert icr_point(Twist(1.0, 0.0, 0.5)) == pytest.approx((0.0, 2.0))
    assert icr_point(Twist(1.0, 0.0, 0.0)) is None
    assert icr_point(Twist(0.0, 1.0, 1.0), (0.1, 0.0)) == pytest.approx((-0.9, 0.0))


@given(st.floats(-10, 10), st.floats(-10, 10), st.floats(0.1, 3.0))
def test_icr_unit_round_trip(x: float, y: float, scale: float) -> None:
    u = icr_to_unit((x, y), scale, (0.05, -0.02))
    assert unit_to_icr_point(u, scale, (0.05, -0.02)) == pytest.approx((x, y), abs=1e-9)


def test_twist_to_unit_uses_the_length_scale() -> None:
    assert twist_to_unit(Twist(0.0, 0.0, 2.0), 0.5) == pytest.approx((0.0, 0.0, 1.0))
    u = twist_to_unit(Twist(1.0, 0.0, 2.0), 0.5)
    assert u == pytest.approx((1 / math.sqrt(2), 0.0, 1 / math.sqrt(2)))
    assert twist_to_unit(Twist(0.0, 0.0, 0.0), 0.5) is None


@given(st.floats(-20, 20), st.floats(-20, 20))
def test_nearest_equivalent_angle(angle: float, reference: float) -> None:
    chosen = nearest_equivalent_angle(angle, reference)
    assert abs(chosen - reference) <= math.pi / 2 + 1e-9
    assert math.sin(chosen - angle) == pytest.approx(0.0, abs=1e-9)


@given(robots(), twists, st.lists(st.floats(-3, 3), min_size=8, max_size=8))
def test_ik_then_odometry_gives_the_twist_back_without_slip(robot, twist, refs) -> None:  # type: ignore[no-untyped-def]
    angles, speeds = inverse_kinematics(robot, twist, tuple(refs[: len(robot.wheels)]))
    estimate, slip = odometry(robot, np.array(angles), np.array(speeds))
    assert_allclose(estimate, tuple(twist), atol=1e-9)
    assert slip == pytest.approx(0.0, abs=1e-9)


def test_odometry_measures_slip_of_disagreeing_wheels() -> None:
    robot = paper_robot()
    # Every wheel at 1 m/s straight ahead except one steered 90 degrees: the rigid fit is
    # vx = 0.75 and the sideways wheel slips.
    angles = np.array([0.0, 0.0, 0.0, math.pi / 2])
    speeds = np.array([1.0, 1.0, 1.0, 1.0])
    twist, slip = odometry(robot, angles, speeds)
    assert twist[0] == pytest.approx(0.75, abs=1e-12)
    assert float(slip) > 0.3


def test_odometry_is_vectorised_over_ticks() -> None:
    robot = paper_robot()
    angles = np.zeros((5, 4))
    speeds = np.ones((5, 4)) * np.arange(5)[:, None]
    twist, slip = odometry(robot, angles, speeds)
    assert twist.shape == (5, 3)
    assert slip.shape == (5,)
    assert_allclose(twist[:, 0], np.arange(5), atol=1e-12)


def test_inverse_kinematics_of_huge_and_tiny_twists() -> None:
    """Found in review: the at-ICR rule must neither overflow for huge twists nor steer the
    wheels towards rounding noise for a command the limiter calls standstill."""
    robot = paper_robot()
    angles, speeds = inverse_kinematics(robot, Twist(1e160, 0.0, 0.0), (0.3,) * 4)
    assert angles == (0.0,) * 4 and speeds == (1e160,) * 4
    angles, speeds = inverse_kinematics(robot, Twist(0.0, 0.0, 1e155), (0.0,) * 4)
    assert all(math.isfinite(a) for a in angles) and all(abs(s) > 1e154 for s in speeds)
    noise = 0.3 - 0.1 - 0.1 - 0.1  # -2.8e-17: below the limiter's standstill (1e-12)
    assert inverse_kinematics(robot, Twist(0.0, noise, 0.0), (0.3,) * 4) == ((0.3,) * 4, (0.0,) * 4)


def _reference_inverse_kinematics(
    robot: Robot, twist: Twist, refs: tuple[float, ...]
) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """Eq. 5-8 wheel by wheel from the robot itself (wheel_velocity): the slow reference."""
    size = math.hypot(twist.vx, twist.vy, twist.omega * robot.length_scale)
    angles, speeds = [], []
    for i in range(len(robot.wheels)):
        vx, vy = wheel_velocity(robot, twist, i)
        speed = math.hypot(vx, vy)
        if size < STANDSTILL or speed < AT_ICR * size:
            angles.append(refs[i])
            speeds.append(0.0)
            continue
        heading = math.atan2(vy, vx)
        angle = nearest_equivalent_angle(heading, refs[i])
        angles.append(angle)
        speeds.append(speed if math.cos(angle - heading) > 0 else -speed)
    return tuple(angles), tuple(speeds)


@given(robots(), twists, st.data())
def test_wheel_geometry_is_the_robots_inverse_kinematics_bit_for_bit(
    robot: Robot, twist: Twist, data: st.DataObject
) -> None:
    """The per-tick form reads the lever arms once: the same bits as Eq. 5 from the robot."""
    refs = tuple(
        data.draw(
            st.lists(st.floats(-7.0, 7.0), min_size=len(robot.wheels), max_size=len(robot.wheels))
        )
    )
    expected = _reference_inverse_kinematics(robot, twist, refs)
    assert WheelGeometry(robot).inverse_kinematics(twist, refs) == expected
    assert inverse_kinematics(robot, twist, refs) == expected


def test_make_twist_is_a_twist() -> None:
    made = make_twist((1.0, -2.0, 0.5))
    assert type(made) is Twist and made == Twist(1.0, -2.0, 0.5) and made.omega == 0.5


def _edge_floats() -> list[float]:
    """Halves, the floats next to them, small negatives, huge and tiny values."""
    values = [0.0, -0.0, 5e-324, -5e-324, 2.0**52, 2.0**53, -(2.0**53) - 2.0, 1e300, -1e300]
    for k in range(-6, 7):
        for half in (k + 0.5, k - 0.5, float(k)):
            values += [half, math.nextafter(half, math.inf), math.nextafter(half, -math.inf)]
    values += [-0.49999999999999994, -0.5000000000000001, 0.49999999999999994, -1e-300]
    return values


@given(st.floats(allow_nan=False, allow_infinity=False) | st.sampled_from(_edge_floats()))
def test_round_half_even_is_round(x: float) -> None:
    """The C-arithmetic rounding the kernel uses is Python's round, value and type."""
    got = round_half_even(x)
    assert got == round(x) and type(got) is int, (x, got, round(x))


def test_round_half_even_refuses_what_round_refuses() -> None:
    for x, error in ((math.inf, OverflowError), (-math.inf, OverflowError), (math.nan, ValueError)):
        with pytest.raises(error):
            round(x)
        with pytest.raises(error):
            round_half_even(x)


def test_round_half_even_on_many_floats() -> None:
    """200,000 floats: any bit pattern that is finite, and values near the halves in +-8."""
    rng = np.random.default_rng(14)
    bits = rng.integers(0, 2**63, size=100_000, dtype=np.uint64) * np.uint64(2)
    bits |= rng.integers(0, 2, size=100_000, dtype=np.uint64)
    anywhere = bits.view(np.float64)
    near_halves = np.round(rng.uniform(-8, 8, 100_000) * 2) / 2 + rng.choice(
        [0.0, 1e-16, -1e-16, 2e-16, -2e-16, 1e-300], 100_000
    )
    for x in np.concatenate([anywhere[np.isfinite(anywhere)], near_halves]).tolist():
        assert round_half_even(x) == round(x), x
