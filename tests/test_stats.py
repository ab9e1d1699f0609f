"""Statistics: what a violation is in each state source (stats.py's module docstring).

* ``sim``: rates and accelerations of the set-value sequences (unchanged from 0.1);
* ``log``: a set value outside the window reachable from the measured state at that tick;
  checked here against an oracle that builds every window with the core's scalar
  :func:`wmr_limit.limits.steering_window`, one wheel and tick at a time.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from wmr_limit import stats as stats_module
from wmr_limit.io.base import CommandSample, WheelSample
from wmr_limit.limits import steering_window
from wmr_limit.methods import Method
from wmr_limit.pilot import PilotMode
from wmr_limit.replay import ReplayOptions, ReplayResult, StateSource, replay
from wmr_limit.report import Gate, check_gates
from wmr_limit.robot import paper_robot
from wmr_limit.samples import fig9_log
from wmr_limit.stats import VIOLATION_TOLERANCE, compute_stats

ROBOT = paper_robot()
T = ROBOT.period


def sample_replay(
    state: StateSource, pilot: PilotMode, method: Method = Method.PAPER
) -> ReplayResult:
    commands, states = fig9_log(ROBOT)
    options = ReplayOptions(state_source=state, pilot=pilot, method=method)
    return replay(iter(commands + states), ROBOT, options)


def _outside(angle: float, lo: float, hi: float) -> float:
    return max(lo - angle, angle - hi, 0.0)


def window_oracle(result: ReplayResult, group: str, *, any_branch: bool) -> tuple[int, float]:
    """(violating ticks, largest rate asked) of a set-value group against the windows of the
    measured states, tick by tick with the scalar core function."""
    trace = result.trace
    assert trace.steer_meas is not None
    measured = trace.steer_meas
    values = trace.wheels(group)
    violating = 0
    fastest = 0.0
    for k in range(trace.ticks):
        bad = False
        for i, wheel in enumerate(ROBOT.wheels):
            rate = 0.0 if k == 0 else (measured[k, i] - measured[k - 1, i]) / T
            window = steering_window(
                float(measured[k, i]),
                rate,
                period=T,
                max_rate=wheel.limits.steer_rate,
                max_accel=wheel.limits.steer_accel,
            )
            value = float(values[k, i])
            here = float(measured[k, i])
            branches = [value + j * math.pi for j in range(-3, 4)] if any_branch else [value]
            # The least violating branch; of several inside, the least motion.
            miss, best = min(
                (_outside(b, window.lo, window.hi), abs(b - here), b) for b in branches
            )[::2]
            fastest = max(fastest, abs(best - here) / T)
            bad |= miss > VIOLATION_TOLERANCE * T
        violating += bad
    return violating, fastest


@pytest.mark.parametrize("pilot", list(PilotMode))
def test_log_mode_on_the_sample_desired_violates_limited_does_not(pilot: PilotMode) -> None:
    result = sample_replay(StateSource.LOG, pilot)
    stats = compute_stats(result)
    assert stats["violation_basis"] == "measured_window"
    assert stats["violations"]["desired"] > 0
    assert stats["violations"]["limited"] == 0
    assert check_gates(stats, Gate()) == []  # the default gate (0 limited violations) holds
    assert stats["steer_rate_max"]["limited"] <= math.pi / 2 + VIOLATION_TOLERANCE


@pytest.mark.parametrize(
    "method", [Method.PAPER, Method.NONE, Method.AXIS, Method.PER_WHEEL], ids=str
)
def test_log_mode_violations_match_the_window_oracle(method: Method) -> None:
    result = sample_replay(StateSource.LOG, PilotMode.NONE, method)
    stats = compute_stats(result)
    desired, desired_rate = window_oracle(result, "steer_des", any_branch=True)
    limited, limited_rate = window_oracle(result, "steer_set", any_branch=False)
    assert stats["violations"] == {"desired": desired, "limited": limited}
    assert stats["steer_rate_max"]["desired"] == pytest.approx(desired_rate, rel=1e-9)
    assert stats["steer_rate_max"]["limited"] == pytest.approx(limited_rate, rel=1e-9)
    if method == Method.NONE:
        assert limited > 0  # what it sends breaks the windows: the figure can fail


@pytest.mark.parametrize("block", [1, 7, 579, 580, 581])
def test_log_mode_figures_do_not_depend_on_the_check_block(
    block: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The window check runs some rows at a time (580 ticks here): the statistics are the
    same whatever the block, and still those of the scalar oracle."""
    result = sample_replay(StateSource.LOG, PilotMode.NONE)
    assert result.ticks == 580
    whole = compute_stats(result)
    monkeypatch.setattr(stats_module, "_CHECK_BLOCK", block)
    blocked = compute_stats(result)
    assert blocked == whole
    desired, _ = window_oracle(result, "steer_des", any_branch=True)
    limited, _ = window_oracle(result, "steer_set", any_branch=False)
    assert blocked["violations"] == {"desired": desired, "limited": limited}
    assert desired > 0


def test_sim_mode_keeps_the_set_value_sequence_figure() -> None:
    stats = compute_stats(sample_replay(StateSource.SIM, PilotMode.NONE))
    assert stats["violation_basis"] == "set_value_sequence"
    assert stats["violations"] == {"desired": 18, "limited": 0}  # version 0.1's figures
    assert stats["measured_over_speed_ticks"] is None


def test_a_measured_over_speed_leaves_the_braking_angle_and_is_counted() -> None:
    """The log says a wheel turned at 3 rad/s (above pi/2): from there the only reachable
    angle is the one of braking as hard as allowed; the limiter's set value is that angle,
    which is no violation, and the tick is counted as a measured over-speed."""
    states = []
    for k in range(12):
        angle = 0.0 if k < 5 else 3.0 * T * (k - 4)  # 3 rad/s from tick 5 on
        states.append(WheelSample(k * T, (angle,) * 4, (0.0,) * 4))
    commands = [CommandSample(k * T, 0.0, 0.3, 0.0) for k in range(12)]
    options = ReplayOptions(state_source=StateSource.LOG, pilot=PilotMode.NONE)
    result = replay(iter(commands + states), ROBOT, options)
    stats = compute_stats(result)
    assert stats["measured_over_speed_ticks"] == 7
    assert stats["violations"]["limited"] == 0
    braking = 3.0 - ROBOT.wheels[0].limits.steer_accel * T  # rad/s
    steer_set = result.trace.wheels("steer_set")
    measured = result.trace.steer_meas
    assert measured is not None
    np.testing.assert_allclose(steer_set[6:], measured[6:] + braking * T, atol=1e-12)
    assert stats["steer_rate_max"]["limited"] == pytest.approx(braking)  # above the limit
