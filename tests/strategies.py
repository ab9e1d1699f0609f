"""Hypothesis strategies for robots, wheel states and commands (shared by the tests)."""

from __future__ import annotations

import math

from hypothesis import assume
from hypothesis import strategies as st

from wmr_limit.kinematics import Twist, inverse_kinematics
from wmr_limit.limiter import WheelState
from wmr_limit.robot import Limits, Robot, Wheel

finite = st.floats(-3.0, 3.0, allow_nan=False, allow_infinity=False)


@st.composite
def robots(draw: st.DrawFn, min_wheels: int = 2, max_wheels: int = 8) -> Robot:
    """Robots with 2 to 8 wheels anywhere within 1 m, asymmetric layouts included."""
    count = draw(st.integers(min_wheels, max_wheels))
    positions: list[tuple[float, float]] = []
    while len(positions) < count:
        p = (draw(st.floats(-1.0, 1.0)), draw(st.floats(-1.0, 1.0)))
        if all(math.hypot(p[0] - q[0], p[1] - q[1]) > 0.05 for q in positions):
            positions.append(p)
    wheels = tuple(
        Wheel(
            name=f"w{i}",
            position=p,
            radius=0.1,
            steer_joint=f"w{i}_steer",
            drive_joint=f"w{i}_drive",
            limits=Limits(
                steer_rate=draw(st.floats(0.2, 6.0)),
                steer_accel=draw(st.floats(0.5, 60.0)),
            ),
        )
        for i, p in enumerate(positions)
    )
    reference = (draw(st.floats(-0.3, 0.3)), draw(st.floats(-0.3, 0.3)))
    if all(
        math.hypot(w.position[0] - reference[0], w.position[1] - reference[1]) < 0.05
        for w in wheels
    ):
        reference = (0.0, 0.0)
    return Robot(
        name="random",
        period=draw(st.sampled_from([0.01, 0.02, 0.05, 0.1])),
        wheels=wheels,
        reference_point=reference,
    )


twists = st.builds(Twist, finite, finite, finite)


@st.composite
def consistent_states(draw: st.DrawFn, robot: Robot) -> WheelState:
    """Wheels that agree on one ICR and keep agreeing: at twist A now, turning towards a
    nearby twist B, so every window contains B's steering angles (a closed-loop state)."""
    twist = draw(twists)
    assume(math.hypot(twist.vx, twist.vy) + abs(twist.omega) > 1e-3)  # zero: no common ICR
    refs = tuple(draw(st.floats(-math.pi, math.pi)) for _ in robot.wheels)
    angles, speeds = inverse_kinematics(robot, twist, refs)
    nudge = draw(st.floats(0.0, 0.05))
    other = Twist(*(a + nudge * b for a, b in zip(twist, draw(twists), strict=True)))
    next_angles, _ = inverse_kinematics(robot, other, angles)
    rates = tuple((b - a) / robot.period for a, b in zip(angles, next_angles, strict=True))
    assume(all(abs(r) <= w.limits.steer_rate for r, w in zip(rates, robot.wheels, strict=True)))
    drive = tuple(s / w.radius for s, w in zip(speeds, robot.wheels, strict=True))
    return WheelState(angles, rates, drive)


@st.composite
def any_states(draw: st.DrawFn, robot: Robot) -> WheelState:
    """Wheels at arbitrary angles and rates: they may share no ICR (a real, noisy log)."""
    n = len(robot.wheels)
    angles = tuple(draw(st.floats(-4.0, 4.0)) for _ in range(n))
    rates = tuple(draw(st.floats(-8.0, 8.0)) for _ in range(n))
    return WheelState(angles, rates, None)
