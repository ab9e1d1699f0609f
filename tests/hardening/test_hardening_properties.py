"""Property tests of the whole replay: random robots, random (ugly) streams, every output.

``replay`` on in-memory CommandSample/WheelSample streams, then ``compute_stats``: no
exception but a WmrLimitError, no NaN or infinity in any trace column or statistic, and in
sim mode every limited steering set value inside its window.  The streams hold what the
readers may yield: values up to their bounds (1e9 m/s included), NaN wheel values,
duplicate and unsorted timestamps, gaps longer than the command timeout.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from strategies import robots
from wmr_limit.errors import WmrLimitError
from wmr_limit.io.base import CommandSample, Sample, WheelSample
from wmr_limit.replay import ReplayOptions, replay
from wmr_limit.robot import Limits, Robot, Wheel
from wmr_limit.servo import ServoConfig
from wmr_limit.stats import compute_stats

#: At most this many ticks per example (a replay tick costs up to ~1 ms on 8 wheels).
MAX_TICKS = 150
WINDOW_TOLERANCE = 1e-9

small = st.floats(-3.0, 3.0, allow_nan=False, allow_infinity=False)
speeds = st.one_of(
    small,
    small,
    small,
    st.floats(-1e3, 1e3, allow_nan=False, allow_infinity=False),
    st.sampled_from([0.0, -0.0, 1e-300, -1e-12, 1e9, -1e9]),
)
angles = st.one_of(
    st.floats(-4.0, 4.0, allow_nan=False, allow_infinity=False),
    st.sampled_from([math.nan, 0.0, math.pi, -math.pi, 2 * math.pi + 0.1]),
)
drives = st.one_of(
    st.floats(-60.0, 60.0, allow_nan=False, allow_infinity=False),
    st.sampled_from([math.nan, 0.0, 1e6]),
)


@st.composite
def streams(draw: st.DrawFn, robot: Robot) -> list[Sample]:
    """Commands and wheel states with the timing faults a log can have."""
    period = robot.period
    steps = st.one_of(
        st.just(0.0),  # duplicate timestamp
        st.floats(0.0, 3 * period),
        st.sampled_from([period, 0.6, 1.5]),  # on the tick; gaps beyond the 0.5 s timeout
    )
    n = len(robot.wheels)
    t = draw(st.floats(0.0, 1e4))
    commands: list[Sample] = []
    for _ in range(draw(st.integers(1, 12))):
        commands.append(CommandSample(t, draw(speeds), draw(speeds), draw(speeds)))
        t += draw(steps)
    span = commands[-1].t - commands[0].t
    assume(span / period <= MAX_TICKS)
    states: list[Sample] = []
    if draw(st.booleans()):
        s = commands[0].t + draw(st.floats(-2 * period, 2 * period))
        for _ in range(draw(st.integers(1, 12))):
            steer = tuple(draw(angles) for _ in range(n))
            drive = tuple(draw(drives) for _ in range(n))
            states.append(WheelSample(s, steer, drive))
            s += draw(steps)
    merged = commands + states
    if draw(st.booleans()):
        merged = draw(st.permutations(merged))  # replay sorts (and warns) itself
    return merged


def finite_leaves(value: Any, where: str = "stats") -> None:
    """Every number in the statistics is finite (None stands for 'no value')."""
    if isinstance(value, dict):
        for key, item in value.items():
            finite_leaves(item, f"{where}.{key}")
    elif isinstance(value, list | tuple):
        for index, item in enumerate(value):
            finite_leaves(item, f"{where}[{index}]")
    elif isinstance(value, float | np.floating):
        assert math.isfinite(value), where


@settings(max_examples=150)
@given(
    data=st.data(),
    robot=robots(max_wheels=8),
    source=st.sampled_from(["sim", "log"]),
    servo=st.sampled_from(["limited", "ideal"]),
)
def test_replay_of_any_stream(data: st.DataObject, robot: Robot, source: str, servo: str) -> None:
    samples = data.draw(streams(robot))
    options = ReplayOptions(state_source=source, servo=ServoConfig(kind=servo))  # type: ignore[arg-type]
    try:
        result = replay(iter(samples), robot, options)
    except WmrLimitError:
        # Allowed: e.g. --state log without any wheel state.
        assert source == "log" and not any(isinstance(s, WheelSample) for s in samples)
        return
    stats = compute_stats(result)
    for name, column in result.trace.columns():
        if column.dtype.kind == "f":
            assert np.all(np.isfinite(column)), name
    finite_leaves(stats)
    assert result.ticks >= 1
    if source == "sim":
        for i, wheel in enumerate(robot.wheel_names):
            steer = result.trace.steer_set[:, i]
            lo = result.trace.steer_lo[:, i]
            hi = result.trace.steer_hi[:, i]
            assert np.all(lo <= hi + WINDOW_TOLERANCE), wheel
            assert np.all(steer >= lo - WINDOW_TOLERANCE), wheel
            assert np.all(steer <= hi + WINDOW_TOLERANCE), wheel
        assert stats["violations"]["limited"] == 0, stats["violations"]


def test_sim_mode_keeps_the_limits_for_multi_turn_steering_angles() -> None:
    """Found by test_replay_of_any_stream: a measured start angle of 999 rad (within the
    readers' bound of 1000 rad) made the servo misjudge a set value on its window's edge
    (an absolute 1e-12 rad/s slack against rounding of eps |angle| / T), and the limited set
    values broke the acceleration limit."""
    limits = Limits(steer_rate=1.0, steer_accel=1.0)
    positions = [(-1.0, 0.0), (1.0, 0.0), (0.0, 1.0)]
    robot = Robot(
        name="three",
        period=0.05,
        wheels=tuple(
            Wheel(f"w{i}", p, 0.1, f"w{i}_steer", f"w{i}_drive", limits)
            for i, p in enumerate(positions)
        ),
    )
    samples: list[Sample] = [
        CommandSample(0.0, 0.0, 0.0, 1.0),
        CommandSample(0.6, 0.0, 0.0, 0.0),
        WheelSample(0.0, (0.0, 0.0, 999.0), (0.0, 0.0, 0.0)),
    ]
    stats = compute_stats(replay(iter(samples), robot, ReplayOptions()))
    assert stats["violations"]["limited"] == 0, stats["steer_accel_max"]
