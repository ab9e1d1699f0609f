"""The limiter end to end: invariants, optimality, and the paper's special cases."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from closed_loop import run_ideal
from oracles import admitted, brute_closest, distances, local_grid
from strategies import any_states, consistent_states, robots, twists
from wmr_limit.errors import LimiterError
from wmr_limit.io.base import CommandSample
from wmr_limit.kinematics import Twist, inverse_kinematics, twist_to_unit
from wmr_limit.limiter import Limiter, LimiterOptions, StepResult, WheelState, limit_command
from wmr_limit.pilot import PilotMode
from wmr_limit.region import admits_all
from wmr_limit.replay import ReplayOptions, replay
from wmr_limit.robot import Limits, Robot, Wheel, paper_robot

ROBOT = paper_robot()
L = ROBOT.length_scale
T = ROBOT.period
RATE = math.pi / 2
ACCEL = 10 * math.pi / 2


def assert_invariants(result: StepResult) -> None:
    """Every output is finite and every steering set value lies in its window."""
    values = [*result.command, *result.steer_set, *result.wheel_speed_set, *result.drive_set]
    assert all(math.isfinite(v) for v in values), result
    for angle, (lo, hi, *_rest) in zip(result.steer_set, result.window_bounds, strict=True):
        assert lo - 1e-9 <= angle <= hi + 1e-9, (angle, lo, hi)
    if result.feasible:
        assert result.command == result.desired and not result.modified


# -- properties ------------------------------------------------------------------------------


@given(st.data(), robots(), twists)
def test_feasible_command_passes_unchanged(data: st.DataObject, robot, desired) -> None:  # type: ignore[no-untyped-def]
    refs = tuple(data.draw(st.floats(-3, 3)) for _ in robot.wheels)
    angles, _ = inverse_kinematics(robot, desired, refs)
    state = WheelState(angles, (0.0,) * len(robot.wheels))
    result = Limiter(robot).step(desired, state)
    assert_invariants(result)
    if result.case == "standstill":  # |command| below 1e-12: treated as zero
        assert result.command == Twist(0.0, 0.0, 0.0)
        return
    assert result.case == "feasible"
    assert result.feasible and not result.modified
    assert result.command == desired


@given(st.data(), robots(), twists)
def test_outputs_keep_the_windows_for_consistent_wheels(
    data: st.DataObject, robot, desired
) -> None:  # type: ignore[no-untyped-def]
    state = data.draw(consistent_states(robot))
    limiter = Limiter(robot)
    result = limiter.step(desired, state)
    assert_invariants(result)
    assert result.case != "least_violating"
    if result.chosen_icr is not None:
        assert admits_all(limiter.constraints(state), result.chosen_icr)


@given(st.data(), robots(), twists)
def test_outputs_are_finite_for_any_wheels(data: st.DataObject, robot, desired) -> None:  # type: ignore[no-untyped-def]
    state = data.draw(any_states(robot))
    result = Limiter(robot).step(desired, state)
    assert_invariants(result)
    assert result.violation >= 0.0


@given(st.data(), robots(max_wheels=5), twists)
def test_chosen_icr_is_optimal_against_brute_force(data: st.DataObject, robot, desired) -> None:  # type: ignore[no-untyped-def]
    """No admitted ICR among 200k global samples or a dense local grid is closer (1e-9 rad)."""
    state = data.draw(consistent_states(robot))
    limiter = Limiter(robot)
    result = limiter.step(desired, state)
    assume(result.case in ("edge", "vertex"))
    assert result.desired_icr is not None and result.chosen_icr is not None
    constraints = limiter.constraints(state)
    best = brute_closest(constraints, result.desired_icr, 200_000)
    if best is not None:  # a region narrower than the sample spacing (5e-3 rad) has none
        assert result.distance <= best + 1e-9
    for radius in (0.01, 1e-3):
        grid = local_grid(result.chosen_icr, radius, 161)
        mask = admitted(constraints, grid)
        if mask.any():
            nearest = float(distances(grid[mask], result.desired_icr).min())
            assert result.distance <= nearest + 1e-9


@given(st.floats(-1e9, 1e9), st.floats(-1e9, 1e9), st.floats(-1e9, 1e9))
def test_huge_commands_stay_finite(vx: float, vy: float, omega: float) -> None:
    result = Limiter(ROBOT).step(Twist(vx, vy, omega), WheelState.at_rest(4))
    assert_invariants(result)


# -- special cases -----------------------------------------------------------------------------


def test_straight_ahead_from_rest_is_feasible() -> None:
    result = Limiter(ROBOT).step(Twist(1.0, 0.0, 0.0), WheelState.at_rest(4))
    assert result.case == "feasible"
    assert result.icr_point() is None  # at infinity, and no NaN anywhere
    assert_invariants(result)


def test_sideways_from_rest_is_limited_to_the_acceleration_step() -> None:
    result = Limiter(ROBOT).step(Twist(0.0, 1.0, 0.0), WheelState.at_rest(4))
    assert result.modified and not result.feasible
    assert result.case in ("edge", "vertex")
    step = ACCEL * T * T
    for angle in result.steer_set:
        assert abs(angle) == pytest.approx(step, abs=1e-9)
    assert_invariants(result)


def test_standstill_holds_the_wheels() -> None:
    state = WheelState((0.1, 0.2, 0.3, 0.4), (0.5, 0.0, -0.5, 0.0))
    result = Limiter(ROBOT).step(Twist(0.0, 0.0, 0.0), state)
    assert result.case == "standstill"
    assert result.command == Twist(0.0, 0.0, 0.0)
    # Wheels brake their steering rate as hard as the acceleration limit allows.
    assert result.steer_set[0] == pytest.approx(0.1 + max(0.0, 0.5 - ACCEL * T) * T)
    assert result.steer_set[1] == pytest.approx(0.2)
    assert_invariants(result)


def test_icr_exactly_on_a_wheel() -> None:
    # Desired ICR at the front-left wheel (0.30, 0.25); wheels already set for it.
    desired = Twist(0.25, -0.30, 1.0)
    angles, _ = inverse_kinematics(ROBOT, desired)
    result = Limiter(ROBOT).step(desired, WheelState(angles, (0.0,) * 4))
    assert result.case == "feasible"
    assert "icr_on_wheel" in result.flags
    assert result.wheel_speed_set[0] == 0.0
    assert_invariants(result)


def test_disagreeing_wheels_give_least_violating_command() -> None:
    state = WheelState((0.0, 1.0, 2.0, -1.0), (0.0,) * 4)
    result = Limiter(ROBOT).step(Twist(1.0, 0.0, 0.0), state)
    assert result.case == "least_violating"
    assert result.violation > 0.1
    assert_invariants(result)


def test_least_violating_is_the_minimax_of_window_violations() -> None:
    limiter = Limiter(ROBOT)
    state = WheelState((0.0, 0.3, 0.0, -0.3), (0.0,) * 4)
    result = limiter.step(Twist(1.0, 0.0, 0.0), state)
    assert result.case == "least_violating"
    constraints = limiter.constraints(state)
    # Brute force: the smallest largest-violation over 200k ICRs is no better.
    from oracles import fibonacci_sphere
    from wmr_limit.region import max_violation

    points = fibonacci_sphere(50_000)
    best = min(max_violation(constraints, tuple(p)) for p in points)
    assert result.violation <= best + 1e-6


def test_wheel_speed_bound_scales_the_command_on_the_same_icr() -> None:
    robot = ROBOT.with_limits(wheel_speed=2.0)
    result = Limiter(robot).step(Twist(5.0, 0.0, 0.0), WheelState.at_rest(4))
    assert result.case == "scaled" and "wheel_speed" in result.flags
    assert result.command.vx == pytest.approx(2.0)
    assert max(abs(s) for s in result.wheel_speed_set) == pytest.approx(2.0)


def test_wheel_accel_bound_is_one_interval_for_the_size() -> None:
    robot = ROBOT.with_limits(wheel_accel=4.0)
    state = WheelState((0.0,) * 4, (0.0,) * 4, (0.0,) * 4)  # standing still
    result = Limiter(robot).step(Twist(1.0, 0.0, 0.0), state)
    assert "wheel_accel" in result.flags
    assert result.command.vx == pytest.approx(4.0 * T)  # one tick of 4 m/s^2


def test_wrong_wheel_count_is_a_clear_error() -> None:
    with pytest.raises(LimiterError, match=r"3 values but robot 'paper-4ws' has 4 wheels"):
        Limiter(ROBOT).step(Twist(1, 0, 0), WheelState((0.0,) * 3, (0.0,) * 3))


def test_non_finite_inputs_are_clear_errors() -> None:
    with pytest.raises(LimiterError, match="wheel 'fr' is nan"):
        Limiter(ROBOT).step(Twist(1, 0, 0), WheelState((0.0, math.nan, 0.0, 0.0), (0.0,) * 4))
    with pytest.raises(LimiterError, match="not finite"):
        Limiter(ROBOT).step(Twist(math.inf, 0, 0), WheelState.at_rest(4))


def test_literal_eq12_option_changes_the_window() -> None:
    state = WheelState((0.0,) * 4, (RATE,) * 4)
    corrected = Limiter(ROBOT).windows(state)[0]
    literal = Limiter(ROBOT, LimiterOptions(window_model="paper")).windows(state)[0]
    assert corrected.width > 0.0
    assert literal.width == pytest.approx(0.0, abs=1e-15)


def test_paper_speed_rule_keeps_translational_speed() -> None:
    limiter = Limiter(ROBOT, LimiterOptions(speed_rule="paper"))
    result = limiter.step(Twist(1.0, 0.0, 1.0), WheelState.at_rest(4))
    assert result.modified
    assert result.command.speed == pytest.approx(1.0)


def test_function_form_matches_the_class() -> None:
    state = WheelState.at_rest(4)
    a = limit_command(ROBOT, Twist(0.3, 0.4, 0.5), state)
    b = Limiter(ROBOT).step(Twist(0.3, 0.4, 0.5), state)
    assert a == b


# -- closed loop: rates, continuity, spin guard, Fig. 7 ---------------------------------------


def steer_rates(results: list[StepResult], start: tuple[float, ...]) -> np.ndarray:
    angles = np.array([start] + [r.steer_set for r in results])
    return np.diff(angles, axis=0) / T


def assert_spin_guard(results: list[StepResult], margin: float = 0.05) -> None:
    previous = 0.0
    for r in results:
        assert abs(r.command.omega) <= max(abs(r.desired.omega), previous) + margin + 1e-9
        previous = abs(r.command.omega)


def test_closed_loop_set_values_keep_rate_and_acceleration_limits() -> None:
    commands = (
        [Twist(1.0, 0.0, 0.0)] * 10 + [Twist(0.0, 1.0, 0.0)] * 40 + [Twist(0.5, 0.5, 2.0)] * 40
    )
    results = run_ideal(Limiter(ROBOT), commands)
    rates = steer_rates(results, (0.0,) * 4)
    accels = np.diff(np.vstack([np.zeros((1, 4)), rates]), axis=0) / T
    assert np.abs(rates).max() <= RATE + 1e-6
    assert np.abs(accels).max() <= ACCEL + 1e-6
    assert any(r.modified for r in results)
    for r in results:
        assert_invariants(r)


def test_continuity_as_omega_crosses_zero() -> None:
    omegas = np.linspace(0.4, -0.4, 81)
    commands = [Twist(1.0, 0.0, float(w)) for w in omegas]
    # Start with the wheels set for the first command.
    angles, _speeds = inverse_kinematics(ROBOT, commands[0])
    start = WheelState(angles, (0.0,) * 4)
    results = run_ideal(Limiter(ROBOT), commands, start)
    out = np.array([tuple(r.command) for r in results])
    assert np.all(np.isfinite(out))
    assert np.abs(np.diff(out[:, 2])).max() < 0.05  # rad/s per tick
    assert np.abs(np.diff(out[:, 0])).max() < 0.02  # m/s per tick
    assert np.abs(out[:, 2] - omegas).max() < 0.1


@pytest.mark.parametrize("radius_in_l", [1.5, 3.0, 10.0])
def test_s_curve_far_from_the_robot_goes_out_through_infinity(radius_in_l: float) -> None:
    """Fig. 7: the ICR jumps from the left to the right side; the chosen one leaves through
    infinity and never comes near the robot."""
    radius = radius_in_l * L
    left = Twist(1.0, 0.0, 1.0 / radius)
    right = Twist(1.0, 0.0, -1.0 / radius)
    angles, _ = inverse_kinematics(ROBOT, left)
    results = run_ideal(Limiter(ROBOT), [left] * 5 + [right] * 60, WheelState(angles, (0.0,) * 4))
    switch = results[5:]
    distances_m = [math.inf if (p := r.icr_point()) is None else math.hypot(*p) for r in switch]
    # It may overshoot a little on arrival (the wheels brake), but never nears the robot.
    assert min(distances_m) >= 0.8 * radius
    assert any("through_infinity" in r.flags for r in switch)
    assert switch[-1].command.omega == pytest.approx(right.omega, abs=1e-6)
    assert_spin_guard(results)


def test_s_curve_close_to_the_robot_crosses_directly() -> None:
    """Within about L of the reference point the shorter way is through the robot."""
    radius = 0.3 * L
    left = Twist(0.3, 0.0, 0.3 / radius)
    right = Twist(0.3, 0.0, -0.3 / radius)
    angles, _ = inverse_kinematics(ROBOT, left)
    results = run_ideal(Limiter(ROBOT), [left] * 5 + [right] * 80, WheelState(angles, (0.0,) * 4))
    finite = [p for r in results[5:] if (p := r.icr_point()) is not None]
    assert min(math.hypot(*p) for p in finite) < radius
    assert all(r.icr_point() is not None for r in results[5:])  # never at infinity
    assert_spin_guard(results)


def test_no_spin_up_from_turning_to_straight_and_out_of_a_spin() -> None:
    spin = Twist(0.0, 0.0, 1.5)
    angles, _ = inverse_kinematics(ROBOT, spin)
    commands = [spin] * 5 + [Twist(1.0, 0.0, 0.0)] * 60 + [Twist(0.8, 0.0, 1.0)] * 30
    commands += [Twist(1.0, 0.0, 0.0)] * 40 + [Twist(0.0, 0.0, -1.0)] * 60
    results = run_ideal(Limiter(ROBOT), commands, WheelState(angles, (0.0,) * 4))
    assert_spin_guard(results)
    # The turn on the spot at the end is reached, not collapsed to standstill.
    assert results[-1].command.omega == pytest.approx(-1.0, abs=1e-6)


def test_turn_on_the_spot_does_not_collapse_to_standstill() -> None:
    results = run_ideal(Limiter(ROBOT), [Twist(0.0, 0.0, 1.0)] * 80)
    assert all(r.command != Twist(0.0, 0.0, 0.0) for r in results)
    assert results[-1].command.omega == pytest.approx(1.0, abs=1e-6)


def test_desired_unit_icr_matches_kinematics() -> None:
    result = Limiter(ROBOT).step(Twist(1.0, 0.0, 0.5), WheelState.at_rest(4))
    assert result.desired_icr == pytest.approx(twist_to_unit(Twist(1.0, 0.0, 0.5), L))
    assert result.icr_point("desired") == pytest.approx((0.0, 2.0))


@given(st.data(), robots(), twists)
def test_fused_window_pass_matches_windows_then_steering(
    data: st.DataObject, robot, desired
) -> None:  # type: ignore[no-untyped-def]
    """The hot path's single pass over the wheels gives what the two separate passes give."""
    state = data.draw(st.one_of(consistent_states(robot), any_states(robot)))
    u = twist_to_unit(desired, robot.length_scale)
    assume(u is not None)
    assert u is not None
    limiter = Limiter(robot)
    tolerance = limiter.options.tolerance
    bounds = limiter._window_bounds(state)
    size = data.draw(st.floats(1e-6, 10.0))
    fused_bounds, steering, speeds, drives = limiter._windows_and_steering(
        tuple(state.steer), tuple(state.steer_rate), u, tolerance, size
    )
    expected = limiter._steering(u, bounds, tolerance)
    assert fused_bounds == bounds
    assert (steering is None) == (expected is None)
    if steering is None or expected is None:
        return
    assert (steering[0], steering[2]) == (expected[0], expected[2])
    if limiter._has_wheel_bounds:
        # The general path checks the bounds on the gains; no speeds are made for it.
        assert (steering[1], speeds, drives) == (expected[1], [], [])
    else:
        # The feasible tick's result, as _limit's general path forms them from the gains,
        # bit for bit; no gains are made for it.
        expected_speeds = [gain * size for gain in expected[1]]
        assert steering[1] == []
        assert speeds == expected_speeds
        assert drives == [s / w.radius for s, w in zip(expected_speeds, robot.wheels, strict=True)]


@given(st.data(), robots(), twists)
def test_border_input_matches_the_constraints(data: st.DataObject, robot, desired) -> None:  # type: ignore[no-untyped-def]
    """The search's input built straight from the window bounds (``Limiter._borders``) is
    what :func:`~wmr_limit.region.border_search_input` builds from the widened constraints
    (``WheelConstraint.normal``), bit for bit: each wheel's window and its two normals."""
    from wmr_limit.region import border_search_input

    state = data.draw(st.one_of(consistent_states(robot), any_states(robot)))
    u = twist_to_unit(desired, robot.length_scale)
    assume(u is not None)
    assert u is not None
    limiter = Limiter(robot)
    bounds = limiter._window_bounds(state)
    wheels, along = limiter._borders(bounds, u)
    expected_wheels, expected_normals, expected_along = border_search_input(
        limiter._constraints(bounds), u
    )
    assert [wheel.window() for wheel in wheels] == [tuple(w) for w in expected_wheels]
    assert along == expected_along
    normals = [wheel.normal(side) for wheel in wheels for side in (0, 1)]
    assert normals == expected_normals


@given(st.data(), robots(), twists)
def test_feasible_shortcut_matches_the_general_path(data: st.DataObject, robot, desired) -> None:  # type: ignore[no-untyped-def]
    """A feasible tick returns early; the general path must give the same result, bit for bit."""
    state = data.draw(st.one_of(consistent_states(robot), any_states(robot)))
    fast = Limiter(robot)
    general = Limiter(robot)
    general._has_wheel_bounds = True  # no bound is set: only the shortcut is skipped
    result = fast._limit(desired, state, None)
    assert type(result) is StepResult
    assert result == general._limit(desired, state, None)


def test_slow_turn_next_to_a_wheel_passes_unchanged() -> None:
    """A turn at 1.2e-7 rad/s about a point 1.2e-7 m from a wheel (found by hypothesis): the
    wheel moves at 1.4e-14 m/s, but 1.2e-7 of the scaled command size, so both inverse
    kinematics and the limiter steer it (one rule, kinematics.AT_ICR); its IK angle is then
    admitted and the command passes."""
    limits = Limits(steer_rate=1.0, steer_accel=1.0)
    robot = Robot(
        name="slow-turn",
        period=0.01,
        wheels=tuple(
            Wheel(f"w{i}", position, 0.1, f"w{i}_steer", f"w{i}_drive", limits)
            for i, position in enumerate(
                [(0.0, 0.75), (0.0, 0.5), (0.0, 1.192092896e-07), (0.0, 1.0)]
            )
        ),
    )
    desired = Twist(0.0, 0.0, 1.192092896e-07)
    angles, _ = inverse_kinematics(robot, desired, (0.0, 0.0, 1.0, 0.0))
    assert angles[2] == pytest.approx(0.0, abs=1e-12)  # steered, not held at the reference 1.0
    result = Limiter(robot).step(desired, WheelState(angles, (0.0,) * 4))
    assert result.case == "feasible"
    assert result.command == desired


# -- the branch rule (Eq. 8) when a window holds both phi and phi + pi ---------------------------

# Steering limits (rad/s, rad/s^2) and period (s): two sets so fast that a window spans more
# than pi (both branches reachable), and realistic FRC swerve modules.
FAST_ACTUATORS = [
    pytest.param(1000.0, 1000.0, 0.05, id="1000-T0.05"),
    pytest.param(1e300, 1e300, 0.05, id="1e300-T0.05"),
    pytest.param(20.0, 400.0, 0.02, id="frc-20-400-T0.02"),
]


def with_actuators(rate: float, accel: float, period: float) -> Robot:
    base = ROBOT.with_limits(steer_rate=rate, steer_accel=accel)
    return Robot(
        name="fast",
        period=period,
        wheels=base.wheels,
        reference_point=base.reference_point,
        length_scale=base.length_scale,
    )


def equivalent(angle: float, heading: float) -> bool:
    """``angle`` is ``heading + k pi`` for some integer k (within 1e-9 rad)."""
    offset = (angle - heading) % math.pi
    return min(offset, math.pi - offset) < 1e-9


def assert_one_branch(results: list[StepResult], start: tuple[float, ...], period: float) -> None:
    """No wheel turns by more than a quarter turn in a tick (Eq. 8 never needs more), so the
    steering rate stays at or below pi/(2T), and every wheel drives one way throughout."""
    angles = np.array([start] + [r.steer_set for r in results])
    steps = np.abs(np.diff(angles, axis=0))
    assert steps.max() <= math.pi / 2 + 1e-9, f"max rate {steps.max() / period:.3f} rad/s"
    drives = np.array([r.drive_set for r in results])
    for wheel in range(drives.shape[1]):
        signs = np.sign(drives[:, wheel][np.abs(drives[:, wheel]) > 1e-12])
        assert np.all(signs == signs[0]), f"wheel {wheel}: drive sign flips {signs}"


@pytest.mark.parametrize(("rate", "accel", "period"), FAST_ACTUATORS)
@pytest.mark.parametrize("vy", [0.4, -0.4])
def test_constant_sideways_command_settles_on_one_branch(
    rate: float, accel: float, period: float, vy: float
) -> None:
    """A constant sideways command from rest: once the wheels point sideways they stay there
    (no pi jump per tick), and the drive keeps its sign."""
    robot = with_actuators(rate, accel, period)
    desired = Twist(0.0, vy, 0.0)
    ticks = 100
    results = run_ideal(Limiter(robot), [desired] * ticks)
    assert_one_branch(results, (0.0,) * 4, period)
    assert np.abs(steer_rates(results, (0.0,) * 4)).max() <= min(rate, math.pi / 2 / period) + 1e-6
    angles = np.array([r.steer_set for r in results])
    moving = np.flatnonzero(np.abs(np.diff(angles, axis=0)).max(axis=1) > 1e-12) + 1
    settled = int(moving[-1]) + 1 if moving.size else 1
    assert settled < ticks // 2, f"still turning at tick {settled}"
    for r in results[settled:]:
        assert r.case == "feasible" and r.command == desired
        assert all(equivalent(a, math.copysign(math.pi / 2, vy)) for a in r.steer_set)


@pytest.mark.parametrize(("rate", "accel", "period"), FAST_ACTUATORS)
def test_a_turning_drive_direction_is_followed_continuously(
    rate: float, accel: float, period: float
) -> None:
    """The drive direction turns at 0.3 rad/s (omega = 0): every wheel follows it smoothly on
    one branch, at 0.3 rad/s, however much faster it could turn."""
    robot = with_actuators(rate, accel, period)
    turn = 0.3
    commands = [
        Twist(0.4 * math.cos(turn * k * period), 0.4 * math.sin(turn * k * period), 0.0)
        for k in range(int(20.0 / period))  # turns the direction by 6 rad
    ]
    results = run_ideal(Limiter(robot), commands)
    assert_one_branch(results, (0.0,) * 4, period)
    assert np.abs(steer_rates(results, (0.0,) * 4)).max() <= turn * (1 + 1e-6)
    assert all(r.case == "feasible" for r in results)


def test_a_wheel_that_reached_its_heading_holds_it() -> None:
    """The fault's second tick: with 1000 rad/s and rad/s^2 the wheels reached pi/2 in one tick
    (rate pi/(2T)); holding pi/2 and turning on to 3 pi/2 are equally far from the window's
    centre, and holding is the least motion."""
    robot = with_actuators(1000.0, 1000.0, 0.05)
    state = WheelState((math.pi / 2,) * 4, (math.pi / 2 / 0.05,) * 4, (4.0,) * 4)
    result = Limiter(robot).step(Twist(0.0, 0.4, 0.0), state)
    assert result.case == "feasible"
    assert result.steer_set == pytest.approx((math.pi / 2,) * 4, abs=1e-12)
    assert all(d > 0 for d in result.drive_set)


@pytest.mark.parametrize("direction", [1.0, -1.0])
def test_out_of_reach_angle_takes_the_nearest_branch_in_the_window(direction: float) -> None:
    """A wheel at 0 turning at 120 rad/s with 1200 rad/s^2 (T = 0.05) reaches [3, 9] rad: the
    branches pi and 2 pi of a straight-ahead heading are both in it; pi needs the least
    motion (it brakes), 2 pi is nearer the window's centre (6 rad)."""
    robot = with_actuators(1000.0, 1200.0, 0.05)
    state = WheelState((0.0,) * 4, (direction * 120.0,) * 4)
    result = Limiter(robot).step(Twist(1.0, 0.0, 0.0), state)
    lo, hi = sorted((direction * 3.0, direction * 9.0))
    assert all(
        b[0] == pytest.approx(lo) and b[1] == pytest.approx(hi) for b in result.window_bounds
    )
    assert result.case == "feasible"
    assert result.steer_set == pytest.approx((direction * math.pi,) * 4, abs=1e-12)
    assert all(d < 0 for d in result.drive_set)  # the wheel points backwards: drive reversed


@st.composite
def fast_robots(draw: st.DrawFn) -> Robot:
    """Random robots whose windows may span more than pi (several branches in reach)."""
    robot = draw(robots(max_wheels=5))
    return robot.with_limits(
        steer_rate=draw(st.floats(1.0, 1e4)), steer_accel=draw(st.floats(1.0, 1e5))
    )


@given(st.data(), st.one_of(robots(max_wheels=5), fast_robots()), twists)
def test_set_value_is_the_least_motion_branch_in_the_window(
    data: st.DataObject, robot: Robot, desired: Twist
) -> None:
    """Oracle: of the angles ``heading + k pi`` (k = -60..60) inside the window, the set value
    is the one nearest the wheel's current angle; with none inside, it is the window edge
    nearest one of them (the least violation)."""
    n = len(robot.wheels)
    angles = tuple(data.draw(st.floats(-4.0, 4.0)) for _ in range(n))
    rates = tuple(data.draw(st.floats(-100.0, 100.0)) for _ in range(n))
    result = Limiter(robot).step(desired, WheelState(angles, rates))
    assume(result.chosen_icr is not None and "icr_on_wheel" not in result.flags)
    assert result.chosen_icr is not None
    ux, uy, uw = result.chosen_icr
    scale = robot.length_scale
    px, py = robot.reference_point
    for i, wheel in enumerate(robot.wheels):
        dx, dy = (wheel.position[0] - px) / scale, (wheel.position[1] - py) / scale
        heading = math.atan2(uy + uw * dx, ux - uw * dy)
        lo, hi = result.window_bounds[i][:2]
        branches = [heading + k * math.pi for k in range(-60, 61)]
        inside = [b for b in branches if lo - 1e-9 <= b <= hi + 1e-9]
        value = result.steer_set[i]
        if inside:
            best = min(abs(b - angles[i]) for b in inside)
            nearest = [b for b in inside if abs(b - angles[i]) <= best + 1e-9]
            assert any(abs(value - min(max(b, lo), hi)) <= 1e-9 for b in nearest), (
                i,
                angles[i],
                value,
                inside,
            )
        else:
            gap = min(min(abs(b - lo), abs(b - hi)) for b in branches)
            assert min(abs(value - b) for b in branches) == pytest.approx(gap, abs=1e-9)
            assert value in (lo, hi)


@pytest.mark.parametrize(("rate", "accel", "period"), FAST_ACTUATORS)
def test_replay_with_fast_actuators_turns_no_faster_than_the_unlimited_pipeline(
    rate: float, accel: float, period: float
) -> None:
    """End to end (sim state, limited servo), as ``wmr-limit replay`` runs it: a constant
    sideways command for 80 ticks.  The limited wheels turn no faster than the unlimited ones
    (once, a quarter turn, or slower where the limits bind), then hold still on one branch."""
    robot = with_actuators(rate, accel, period)
    samples = [CommandSample(round(k * period, 9), 0.0, 0.4, 0.0) for k in range(80)]
    # Open loop: the log's command as it is (a pilot would correct the start's lag on top).
    result = replay(iter(samples), robot, ReplayOptions(pilot=PilotMode.NONE))
    limited = np.abs(result.trace.steer_rate)
    unlimited = np.abs(result.trace.steer_rate_unl)
    assert limited.max() <= unlimited.max() + 1e-9
    assert limited.max() <= min(rate, math.pi / 2 / period) + 1e-6
    assert limited[40:].max() < 1e-9  # at rest on the sideways heading
    steer_set = result.trace.steer_set
    assert np.abs(np.diff(steer_set[40:], axis=0)).max() < 1e-12
    drive_set = result.trace.drive_set
    assert np.all(np.sign(drive_set) == np.sign(drive_set[-1]))
    assert np.all(result.trace.violation == 0.0)


def test_wheel_state_keeps_the_dataclass_behaviour() -> None:
    """Its ``__init__`` is written out (the generated one is slow when compiled): arguments by
    position and keyword, the default, frozen fields, equality, hashing, replace."""
    import dataclasses

    state = WheelState((0.1, 0.2), (0.0, 0.5))
    assert state == WheelState(steer=(0.1, 0.2), steer_rate=(0.0, 0.5), drive=None)
    assert hash(state) == hash(WheelState((0.1, 0.2), (0.0, 0.5), None))
    assert state.drive is None and state != WheelState((0.1, 0.2), (0.0, 0.5), (1.0, 1.0))
    assert [f.name for f in dataclasses.fields(state)] == ["steer", "steer_rate", "drive"]
    assert dataclasses.replace(state, drive=(2.0, 3.0)).drive == (2.0, 3.0)
    assert repr(state) == "WheelState(steer=(0.1, 0.2), steer_rate=(0.0, 0.5), drive=None)"
    with pytest.raises(dataclasses.FrozenInstanceError):
        state.steer = (0.0, 0.0)  # type: ignore[misc]
    with pytest.raises(TypeError):
        WheelState((0.1, 0.2))  # type: ignore[call-arg]
