"""The other limiting methods (setpoint, per-wheel, axis, none) against the paper's limiter."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from closed_loop import run_ideal
from strategies import any_states, consistent_states, robots, twists
from wmr_limit.errors import ConfigError, LimiterError
from wmr_limit.kinematics import Twist, inverse_kinematics, odometry, twist_to_unit
from wmr_limit.limiter import Limiter, LimiterOptions, StepResult, WheelState
from wmr_limit.methods import (
    METHODS,
    AxisLimiter,
    AxisLimits,
    CommandLimiter,
    PassThrough,
    PerWheelLimiter,
    SetpointLimiter,
    _largest_admitted,
    make_limiter,
)
from wmr_limit.region import admits_all
from wmr_limit.robot import Robot, paper_robot

ROBOT = paper_robot()
L = ROBOT.length_scale
T = ROBOT.period
RATE = math.pi / 2
ACCEL = 10 * math.pi / 2
LOOSE = AxisLimits(v_max=(10.0, 10.0, 10.0), a_max=(100.0, 100.0, 100.0))


def assert_finite(result: StepResult, count: int) -> None:
    values = [
        *result.command,
        *result.steer_set,
        *result.wheel_speed_set,
        *result.drive_set,
        result.distance,
        result.violation,
    ]
    assert all(math.isfinite(v) for v in values), result
    assert len(result.steer_set) == len(result.wheel_speed_set) == len(result.drive_set) == count
    assert len(result.window_bounds) == count
    assert result.violation >= 0.0 and result.distance >= 0.0


def assert_inside(result: StepResult) -> None:
    for angle, (lo, hi, *_rest) in zip(result.steer_set, result.window_bounds, strict=True):
        assert lo - 1e-9 <= angle <= hi + 1e-9, (angle, lo, hi)
    assert result.violation <= 1e-9


def own_violation(result: StepResult) -> float:
    return max(
        max(lo - a, a - hi, 0.0)
        for a, (lo, hi, *_rest) in zip(result.steer_set, result.window_bounds, strict=True)
    )


# -- factory ----------------------------------------------------------------------------------


def test_factory_builds_every_method() -> None:
    kinds = {
        "paper": Limiter,
        "setpoint": SetpointLimiter,
        "per-wheel": PerWheelLimiter,
        "axis": AxisLimiter,
        "none": PassThrough,
    }
    assert set(METHODS) == set(kinds)
    for method in METHODS:
        limiter = make_limiter(method, ROBOT)
        assert isinstance(limiter, kinds[method])
        assert isinstance(limiter, CommandLimiter)
        assert limiter.robot is ROBOT


def test_unknown_method_names_the_allowed_ones() -> None:
    with pytest.raises(ConfigError, match=r"'fast'.*paper, setpoint, per-wheel, axis, none"):
        make_limiter("fast", ROBOT)


def test_options_are_validated_and_passed_on() -> None:
    with pytest.raises(LimiterError, match="window_model"):
        make_limiter("setpoint", ROBOT, options=LimiterOptions(window_model="bad"))  # type: ignore[arg-type]
    state = WheelState((0.0,) * 4, (RATE,) * 4)
    literal = LimiterOptions(window_model="paper")
    for method in METHODS:
        result = make_limiter(method, ROBOT, options=literal).step(Twist(1, 0, 0), state)
        assert (
            result.window_bounds
            == make_limiter("paper", ROBOT, options=literal)
            .step(Twist(1, 0, 0), state)
            .window_bounds
        )


@pytest.mark.parametrize(
    ("limits", "match"),
    [
        (AxisLimits(v_max=(1.0, 0.0, 1.0)), r"axis_limits.v_max.*vy must be a positive"),
        (AxisLimits(a_max=(1.0, 1.0, math.inf)), r"axis_limits.a_max.*omega"),
        (AxisLimits(v_max=(1.0, 1.0)), r"three numbers"),  # type: ignore[arg-type]
        (AxisLimits(a_max=(-1.0, 1.0, 1.0)), r"vx must be a positive finite number \(m/s\^2\)"),
    ],
)
def test_axis_limits_are_validated(limits: AxisLimits, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        limits.validate()
    with pytest.raises(ConfigError, match=match):
        make_limiter("axis", ROBOT, axis_limits=limits)


def test_axis_limit_defaults() -> None:
    limits = AxisLimits()
    limits.validate()
    assert limits.v_max == (1.0, 1.0, 1.5)
    assert limits.a_max == (0.5, 0.5, 1.0)


def test_bad_inputs_are_clear_errors() -> None:
    for method in METHODS:
        limiter = make_limiter(method, ROBOT)
        with pytest.raises(LimiterError, match="3 values but robot 'paper-4ws' has 4 wheels"):
            limiter.step(Twist(1, 0, 0), WheelState((0.0,) * 3, (0.0,) * 3))
        with pytest.raises(LimiterError, match="not finite"):
            limiter.step(Twist(math.nan, 0, 0), WheelState.at_rest(4))


# -- properties on random robots, states and commands ------------------------------------------


@given(st.data(), robots(), twists, twists)
def test_every_method_answers_finitely(data: st.DataObject, robot: Robot, first, desired) -> None:  # type: ignore[no-untyped-def]
    state = data.draw(st.one_of(any_states(robot), consistent_states(robot)))
    windows = Limiter(robot).windows(state)
    for method in METHODS:
        limiter = make_limiter(method, robot)
        limiter.step(first, state)
        result = limiter.step(desired, state)
        assert_finite(result, len(robot.wheels))
        assert result.desired == desired
        assert tuple((w.lo, w.hi, w.rate_lo, w.rate_hi, w.base) for w in windows) == (
            result.window_bounds
        )
        if method != "paper":
            assert result.case == method.replace("-", "_")
            assert result.violation == pytest.approx(own_violation(result), abs=1e-15)
            assert result.desired_icr == twist_to_unit(desired, robot.length_scale)
            assert result.chosen_icr == twist_to_unit(result.command, robot.length_scale)
            if result.feasible:  # the desired ICR is admitted by every window
                u = twist_to_unit(desired, robot.length_scale)
                assert u is None or admits_all(Limiter(robot).constraints(state), u)


@given(st.data(), robots(), st.lists(twists, min_size=1, max_size=4))
def test_paper_is_the_limiter(data: st.DataObject, robot: Robot, commands: list[Twist]) -> None:
    state = data.draw(any_states(robot))
    ours = make_limiter("paper", robot)
    theirs = Limiter(robot)
    for command in commands:
        assert ours.step(command, state) == theirs.step(command, state)


@given(st.data(), robots(), twists)
def test_none_is_inverse_kinematics(data: st.DataObject, robot: Robot, desired: Twist) -> None:
    state = data.draw(any_states(robot))
    result = make_limiter("none", robot).step(desired, state)
    angles, speeds = inverse_kinematics(robot, desired, tuple(state.steer))
    assert result.command == desired and not result.modified
    assert result.steer_set == angles
    assert result.wheel_speed_set == speeds
    assert result.distance == 0.0


@given(st.data(), robots(), twists, twists)
def test_per_wheel_keeps_every_window_and_sends_the_desired(
    data: st.DataObject, robot: Robot, first: Twist, desired: Twist
) -> None:
    state = data.draw(st.one_of(any_states(robot), consistent_states(robot)))
    limiter = make_limiter("per-wheel", robot)
    limiter.step(first, state)
    result = limiter.step(desired, state)
    assert_inside(result)
    assert result.command == desired
    _, speeds = inverse_kinematics(robot, desired, tuple(state.steer))
    size = math.hypot(desired.vx, desired.vy, robot.length_scale * desired.omega)
    # Slower than 1e-9 per unit command size: at the ICR here; below 1e-12 m/s in the IK.
    assert [abs(s) for s in result.wheel_speed_set] == pytest.approx(
        [abs(s) for s in speeds], abs=2e-9 * size + 1e-12
    )
    if not result.modified:
        assert result.steer_set == pytest.approx(
            inverse_kinematics(robot, desired, result.steer_set)[0], abs=1e-7
        )


@given(st.data(), robots(), twists, twists)
def test_axis_keeps_its_axis_limits(
    data: st.DataObject, robot: Robot, first: Twist, desired: Twist
) -> None:
    state = data.draw(any_states(robot))
    limits = AxisLimits(v_max=(0.8, 0.6, 1.2), a_max=(2.0, 1.0, 3.0))
    limiter = make_limiter("axis", robot, axis_limits=limits)
    previous = limiter.step(first, state).command
    result = limiter.step(desired, state)
    for axis in range(3):
        assert abs(result.command[axis]) <= limits.v_max[axis] + 1e-12
        step = limits.a_max[axis] * robot.period
        assert abs(result.command[axis] - previous[axis]) <= step + 1e-12
    angles, speeds = inverse_kinematics(robot, result.command, tuple(state.steer))
    assert result.steer_set == angles and result.wheel_speed_set == speeds  # not clamped


def strictly_admitted(robot: Robot, state: WheelState, twist: Twist, margin: float) -> bool:
    """Every wheel's direction for ``twist`` lies inside its window shrunk by ``margin``."""
    wz = robot.length_scale * twist.omega
    size = math.hypot(twist.vx, twist.vy, wz)  # no underflow for subnormal twists
    if size == 0.0:
        return True
    u = (twist.vx / size, twist.vy / size, wz / size)
    shrunk = [
        c.widened(-margin) if c.hi - c.lo > 2 * margin else c
        for c in Limiter(robot).constraints(state)
    ]
    return admits_all(shrunk, u, 0.0)


@given(st.data(), robots(max_wheels=5), twists, twists)
def test_setpoint_is_the_largest_feasible_fraction(
    data: st.DataObject, robot: Robot, first: Twist, desired: Twist
) -> None:
    """Inside every window whenever the previous output is; no larger fraction is feasible."""
    state = data.draw(st.one_of(consistent_states(robot), any_states(robot)))
    limiter = SetpointLimiter(robot)
    if data.draw(st.booleans()):
        limiter.step(first, state)
    previous = limiter.previous if limiter.previous is not None else Twist(0.0, 0.0, 0.0)
    result = limiter.step(desired, state)
    s = limiter.fraction
    assert 0.0 <= s <= 1.0
    expected = Twist(*(p + s * (d - p) for p, d in zip(previous, desired, strict=True)))
    assert tuple(result.command) == pytest.approx(tuple(expected), abs=1e-12)
    if result.feasible:
        assert s == 1.0 and result.command == desired
    constraints = Limiter(robot).constraints(state)
    u_prev = twist_to_unit(previous, robot.length_scale)
    if u_prev is None or admits_all(constraints, u_prev):
        assert "previous_infeasible" not in result.flags
    if "previous_infeasible" in result.flags:
        assert s == 0.0 and result.command == previous
    else:
        assert_inside(result)
        assert "clamped" not in result.flags
        u = result.chosen_icr
        assert u is None or admits_all(constraints, u, 1e-7)
    # Scaled to order 1 (admission does not change), so that tiny commands do not underflow.
    big = max(1e-300, *(abs(v) for v in (*previous, *desired)))
    start = [p / big for p in previous]
    end = [d / big for d in desired]
    for larger in np.linspace(s, 1.0, 201)[1:]:
        if larger > s + 1e-6:
            twist = Twist(*(p + larger * (d - p) for p, d in zip(start, end, strict=True)))
            assert not strictly_admitted(robot, state, twist, 1e-6), (s, larger)


@given(robots(), twists)
def test_setpoint_from_rest_never_needs_the_fallback(robot: Robot, desired: Twist) -> None:
    """With no previous output the robot may always wait while the wheels turn (s = 0)."""
    state = WheelState.at_rest(len(robot.wheels))
    result = SetpointLimiter(robot).step(desired, state)
    assert "previous_infeasible" not in result.flags
    assert_inside(result)


# -- special cases --------------------------------------------------------------------------


def test_setpoint_waits_for_the_wheels_then_goes() -> None:
    limiter = SetpointLimiter(ROBOT)
    results = run_closed(limiter, [Twist(0.0, 1.0, 0.0)] * 40)
    first = results[0]
    assert first.command == Twist(0.0, 0.0, 0.0) and "presteer" in first.flags
    assert all(a > 0.0 for a in first.steer_set)  # turning towards pi/2
    assert_inside(first)
    assert results[-1].command == Twist(0.0, 1.0, 0.0)
    assert results[-1].steer_set == pytest.approx((math.pi / 2,) * 4)


def test_setpoint_reset_forgets_the_previous_output() -> None:
    limiter = SetpointLimiter(ROBOT)
    state = WheelState.at_rest(4)
    limiter.step(Twist(1.0, 0.0, 0.0), state)
    assert limiter.previous == Twist(1.0, 0.0, 0.0)
    limiter.reset()
    assert limiter.previous is None
    assert limiter.step(Twist(0.0, 1.0, 0.0), state) == SetpointLimiter(ROBOT).step(
        Twist(0.0, 1.0, 0.0), state
    )


def test_setpoint_fallback_clamps_into_the_windows() -> None:
    limiter = SetpointLimiter(ROBOT)
    limiter.step(Twist(1.0, 0.0, 0.0), WheelState.at_rest(4))
    # Wheels measured far off the previous command's angles (a disturbance).
    state = WheelState((0.0, 1.0, 2.0, -1.0), (0.0,) * 4)
    result = limiter.step(Twist(1.0, 0.0, 0.0), state)
    assert {"previous_infeasible", "clamped"} <= set(result.flags)
    assert result.command == Twist(1.0, 0.0, 0.0) and result.modified
    assert_inside(result)


def test_setpoint_wheel_speed_bound_scales_the_whole_command() -> None:
    robot = ROBOT.with_limits(wheel_speed=0.5)
    result = SetpointLimiter(robot).step(Twist(1.0, 0.0, 0.0), WheelState.at_rest(4))
    assert "wheel_speed" in result.flags
    assert tuple(result.command) == pytest.approx((0.5, 0.0, 0.0))
    assert max(abs(s) for s in result.wheel_speed_set) == pytest.approx(0.5)


def test_setpoint_wheel_accel_bound_caps_the_fraction() -> None:
    robot = ROBOT.with_limits(wheel_accel=4.0)
    limiter = SetpointLimiter(robot)
    result = limiter.step(Twist(1.0, 0.0, 0.0), WheelState.at_rest(4))
    assert "wheel_accel" in result.flags
    assert limiter.fraction == pytest.approx(4.0 * T)
    assert result.command.vx == pytest.approx(4.0 * T)


def test_per_wheel_clips_wheel_speed_and_acceleration_on_their_own() -> None:
    robot = ROBOT.with_limits(wheel_speed=0.5, wheel_accel=2.0)
    state = WheelState((0.0,) * 4, (0.0,) * 4, (0.0,) * 4)
    result = PerWheelLimiter(robot).step(Twist(1.0, 0.0, 0.0), state)
    assert {"wheel_speed", "wheel_accel"} <= set(result.flags) and result.modified
    assert result.wheel_speed_set == pytest.approx((2.0 * T,) * 4)
    assert result.command == Twist(1.0, 0.0, 0.0)


def test_standstill_brakes_the_wheels_in_the_clamping_methods() -> None:
    state = WheelState((0.1, 0.2, 0.3, 0.4), (1.5, 0.0, -1.5, 0.0))  # 1.5 > ACCEL * T
    for method in ("setpoint", "per-wheel"):
        result = make_limiter(method, ROBOT).step(Twist(0.0, 0.0, 0.0), state)
        assert result.command == Twist(0.0, 0.0, 0.0) and result.feasible
        assert result.wheel_speed_set == (0.0,) * 4
        assert result.steer_set[0] == pytest.approx(0.1 + (1.5 - ACCEL * T) * T)
        assert_inside(result)
    # The pass-through holds the angles however fast they turn: outside the window.
    result = make_limiter("none", ROBOT).step(Twist(0.0, 0.0, 0.0), state)
    assert result.steer_set == state.steer and result.violation > 0.0
    assert "outside_window" in result.flags


# -- closed loop: a sideways switch and an S-curve --------------------------------------------

RADIUS = 1.5 * L
SWITCH = slice(10, 50)  # ticks of the sideways segment
S_CURVE = slice(110, 150)  # ticks after the switch from the left to the right turn
PATH = (
    [Twist(1.0, 0.0, 0.0)] * 10
    + [Twist(0.0, 1.0, 0.0)] * 40
    + [Twist(1.0, 0.0, 0.0)] * 30
    + [Twist(1.0, 0.0, 1.0 / RADIUS)] * 30
    + [Twist(1.0, 0.0, -1.0 / RADIUS)] * 40
)


run_closed = run_ideal


def rates_and_accels(results: Sequence[StepResult]) -> tuple[np.ndarray, np.ndarray]:
    angles = np.array([(0.0,) * 4] + [r.steer_set for r in results])
    rates = np.diff(angles, axis=0) / T
    accels = np.diff(np.vstack([np.zeros((1, 4)), rates]), axis=0) / T
    return rates, accels


def slip(results: Sequence[StepResult]) -> np.ndarray:
    steer = np.array([r.steer_set for r in results])
    speed = np.array([r.wheel_speed_set for r in results])
    return odometry(ROBOT, steer, speed)[1]


def deviation(results: Sequence[StepResult]) -> float:
    """RMS over the run of the scaled twist difference |(dvx, dvy, L domega)|, m/s."""
    diff = np.array(
        [
            (
                r.command.vx - r.desired.vx,
                r.command.vy - r.desired.vy,
                L * (r.command.omega - r.desired.omega),
            )
            for r in results
        ]
    )
    return float(np.sqrt(np.mean(np.sum(diff * diff, axis=1))))


def closed(method: str, axis_limits: AxisLimits | None = None) -> list[StepResult]:
    results = run_closed(make_limiter(method, ROBOT, axis_limits=axis_limits), PATH)
    for r in results:
        assert_finite(r, 4)
    return results


@pytest.mark.parametrize("method", ["paper", "setpoint", "per-wheel"])
def test_closed_loop_keeps_steering_rate_and_acceleration(method: str) -> None:
    results = closed(method)
    rates, accels = rates_and_accels(results)
    assert np.abs(rates).max() <= RATE + 1e-6
    assert np.abs(accels).max() <= ACCEL + 1e-6
    assert max(r.violation for r in results) <= 1e-9
    assert results[-1].command == pytest.approx(PATH[-1], abs=1e-6)  # it gets there


@pytest.mark.parametrize(("method", "limits"), [("none", None), ("axis", LOOSE)])
def test_closed_loop_without_wheel_knowledge_breaks_the_limits(
    method: str, limits: AxisLimits | None
) -> None:
    results = closed(method, limits)
    rates, accels = rates_and_accels(results)
    assert np.abs(rates).max() > 5 * RATE  # the sideways switch: pi/2 in one tick
    assert np.abs(accels).max() > 5 * ACCEL
    assert max(r.violation for r in results) > 1.0
    assert slip(results).max() < 1e-9  # rigid, but unreachable


def test_closed_loop_default_axis_limits_still_break_the_limits() -> None:
    """The defaults are sensible for a velocity smoother, not safe for the steering."""
    results = closed("axis")
    rates, _ = rates_and_accels(results)
    assert np.abs(rates).max() > RATE
    assert any("outside_window" in r.flags for r in results)
    assert deviation(results) > deviation(closed("paper"))


def test_closed_loop_slip_per_wheel_fights_the_others_agree() -> None:
    per_wheel = slip(closed("per-wheel"))
    assert per_wheel[S_CURVE].max() > 0.1  # m/s: the wheels disagree while they catch up
    assert slip(closed("paper")).max() < 1e-9
    setpoint_results = closed("setpoint")
    setpoint = slip(setpoint_results)
    fallback = np.array(["previous_infeasible" in r.flags for r in setpoint_results])
    # The common fraction keeps one ICR except on the few ticks where even the previous
    # command leaves a window (wheels arriving faster than the acceleration step).
    assert setpoint[~fallback].max() < 1e-9
    assert fallback.sum() <= 6
    assert setpoint.max() < 0.1 * per_wheel.max()


def test_closed_loop_paper_deviates_no_more_than_setpoint() -> None:
    paper = deviation(closed("paper"))
    setpoint = deviation(closed("setpoint"))
    assert paper <= setpoint
    assert deviation(closed("none")) == 0.0 and deviation(closed("per-wheel")) == 0.0


# -- the branch rule with fast actuators (Eq. 8): every clamping method, the limiter's rule ----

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


@pytest.mark.parametrize(("rate", "accel", "period"), FAST_ACTUATORS)
@pytest.mark.parametrize("method", ["paper", "setpoint", "per-wheel"])
def test_fast_actuators_keep_one_branch(
    method: str, rate: float, accel: float, period: float
) -> None:
    """Sideways for 3 s, then the drive direction turns at 0.3 rad/s for 10 s: no wheel turns
    by pi between ticks (with 1000 rad/s and rad/s^2 every window spans pi), the drive keeps
    its sign, and once the wheels have arrived they follow the direction at 0.3 rad/s."""
    robot = with_actuators(rate, accel, period)
    arrive = int(3.0 / period)
    commands = [Twist(0.0, 0.4, 0.0)] * arrive + [
        Twist(
            0.4 * math.cos(math.pi / 2 + 0.3 * k * period),
            0.4 * math.sin(math.pi / 2 + 0.3 * k * period),
            0.0,
        )
        for k in range(int(10.0 / period))
    ]
    results = run_ideal(make_limiter(method, robot), commands)
    angles = np.array([(0.0,) * 4] + [r.steer_set for r in results])
    steps = np.abs(np.diff(angles, axis=0))
    assert steps.max() <= math.pi / 2 + 1e-9
    assert steps[arrive // 2 : arrive].max() < 1e-12  # arrived and holding
    assert steps[arrive:].max() <= 0.3 * period * (1 + 1e-6)
    drives = np.array([r.drive_set for r in results])
    moving = np.abs(drives) > 1e-12
    assert moving[arrive:].all()
    for wheel in range(4):
        signs = np.sign(drives[moving[:, wheel], wheel])
        assert np.all(signs == signs[-1]), f"wheel {wheel}: drive sign flips"


@given(st.data(), robots(max_wheels=5), twists, st.floats(1.0, 1e4), st.floats(1.0, 1e5))
def test_per_wheel_steers_a_feasible_command_as_the_limiter_does(  # type: ignore[no-untyped-def]
    data: st.DataObject, robot: Robot, desired: Twist, rate: float, accel: float
) -> None:
    """One branch rule (``limiter.steering_branch``) for every method: where the desired
    command is feasible both send it, with the same set values and drive directions, also
    with windows wider than pi."""
    if data.draw(st.booleans()):
        robot = robot.with_limits(steer_rate=rate, steer_accel=accel)
    state = data.draw(any_states(robot))
    paper = Limiter(robot).step(desired, state)
    assume(paper.case == "feasible" and "icr_on_wheel" not in paper.flags)
    per_wheel = PerWheelLimiter(robot).step(desired, state)
    assert per_wheel.steer_set == pytest.approx(paper.steer_set, abs=1e-9)
    assert np.array_equal(np.sign(per_wheel.drive_set), np.sign(paper.drive_set))


# -- the setpoint search's steps ------------------------------------------------------------


@given(st.floats(0.01, 0.99), st.integers(1, 2**20))
def test_setpoint_search_closes_in_on_a_root_that_fails_by_rounding(
    threshold: float, ulps: int
) -> None:
    """The midpoint below a root passes, the root fails: the largest float the test admits."""
    root = threshold + ulps * math.ulp(threshold)
    assert threshold < root < 1.0
    found = _largest_admitted([1.0, root, 0.0], lambda s: s <= threshold)
    assert found == threshold


def test_setpoint_search_takes_the_largest_admitted_piece_connected_or_not() -> None:
    def admitted(s: float) -> bool:
        return s <= 0.2 or 0.5 <= s <= 0.6

    assert _largest_admitted([1.0, 0.6, 0.5, 0.2, 0.0], admitted) == 0.6
    below_half = math.nextafter(0.5, 0.0)  # the root 0.5 itself fails: the float below it
    assert _largest_admitted([1.0, 0.5, 0.2, 0.0], lambda s: 0.2 < s < 0.5) == below_half
    assert _largest_admitted([1.0, 0.5, 0.0], lambda s: True) == 1.0
    assert _largest_admitted([1.0, 0.5, 0.0], lambda s: False) is None
