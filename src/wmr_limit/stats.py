"""Limit-violation statistics of a replay (the numbers ``wmr-limit stats`` gates CI on).

What a violation is depends on the state source, because each mode knows something else:

* ``sim`` (closed loop): the set values are what the simulated actuators did follow, so the
  *set-value sequences* are checked with the paper's first difference quotient (Eq. 10): the
  steering rate at tick k is ``(s_k - s_(k-1)) / T`` (``s_(-1)`` being the initial angle) and
  the acceleration the difference of rates over T.  A tick violates when some wheel's rate or
  acceleration exceeds its limit by more than :data:`VIOLATION_TOLERANCE`.
* ``log`` (measured states): the measured wheels followed the log's original commands, not
  the limited ones, so differences of consecutive set values are not what any actuator did.
  What the log does tell is where each wheel *was*: a tick violates when some wheel's set
  value lies outside the window reachable from its measured state at that tick (Eq. 11-13,
  Eq. 12 corrected: the measured angle, its first-difference rate, the rate and acceleration
  limits) by more than ``VIOLATION_TOLERANCE * T`` rad.  The rate and acceleration figures
  are those each set value asks of the wheel from there: ``(s_k - m_k) / T`` and its change
  from the measured rate, over T.  A measured over-speed (``|rate|`` above the limit by more
  than ``a T``) leaves one reachable angle, braking as hard as allowed (so the rate figure
  may stay above the limit without a violation); such ticks are counted
  (``measured_over_speed_ticks``).  Encoder noise moves the windows with the measurements:
  the limiter still keeps its set values inside them (``least_violating`` ticks when no
  ICR fits all), so noise shows in the cases, not as violations.

``desired`` is the unlimited pipeline's set values (the inverse kinematics of its command:
the log's, or the pilot's when piloted; in ``log`` mode taken on the branch ``phi + k pi``
nearest the window, as a wheel drives both ways, Eq. 8), ``limited`` the limiter's.

The result is a :class:`LogStats`, a typed dictionary that is exactly the ``stats.json``
document (so it is written and read back without conversion).
"""

from __future__ import annotations

import math
from typing import Literal, TypedDict

import numpy as np
from numpy.typing import NDArray

from wmr_limit.replay import ReplayResult
from wmr_limit.robot import Robot
from wmr_limit.trace import Trace

__all__ = [
    "VIOLATION_TOLERANCE",
    "CommandDeviation",
    "DesiredLimited",
    "LimiterTimes",
    "LogStats",
    "StatsLimits",
    "TotalStats",
    "UnlimitedLimited",
    "ViolationBasis",
    "WheelStats",
    "compute_stats",
    "measured_steering_rates",
    "set_value_dynamics",
]

VIOLATION_TOLERANCE = 1e-6
"""rad/s and rad/s^2 by which a rate or acceleration may exceed its limit (in ``log`` mode,
this over one period, rad, by which a set value may leave its window)."""

FloatArray = NDArray[np.float64]

ViolationBasis = Literal["set_value_sequence", "measured_window"]
"""What ``violations`` counts: ``sim`` mode's rate/acceleration of the set-value sequences,
or ``log`` mode's set values outside the window reachable from the measured state."""


class DesiredLimited(TypedDict):
    """One figure for the desired set values (no limiting) and for the limited ones."""

    desired: float
    limited: float


class ViolationCounts(TypedDict):
    """Violating ticks of the desired and of the limited set values."""

    desired: int
    limited: int


class UnlimitedLimited(TypedDict):
    """One figure for the unlimited pipeline and for the limited one."""

    unlimited: float
    limited: float


class SaturatedTicks(TypedDict):
    unlimited: int
    limited: int


class StatsLimits(TypedDict):
    """The limits judged against: period in s, the smallest limit over the wheels (SI)."""

    period: float
    steer_rate: float
    steer_accel: float
    wheel_speed: float | None
    wheel_accel: float | None


class CommandDeviation(TypedDict):
    """RMS of (limited - desired) command: vx, vy in m/s, omega in rad/s; ``scaled`` in m/s
    with omega weighted by the robot's length scale L."""

    vx: float
    vy: float
    omega: float
    scaled: float


class LimiterTimes(TypedDict):
    """us per tick."""

    p50: float
    p99: float
    max: float


class WheelLimits(TypedDict):
    steer_rate: float
    steer_accel: float


class WheelStats(TypedDict):
    limits: WheelLimits
    violations: ViolationCounts
    steer_rate_max: DesiredLimited
    steer_accel_max: DesiredLimited


class TotalStats(TypedDict):
    """The figures that add up over several logs (the tables' rows and the CI gates)."""

    ticks: int
    infeasible_ticks: int
    modified_ticks: int
    infeasible_fraction: float
    violations: ViolationCounts
    steer_rate_max: DesiredLimited
    steer_accel_max: DesiredLimited
    slip_rms: UnlimitedLimited
    path_deviation_max_m: UnlimitedLimited


class LogStats(TotalStats):
    """The ``stats.json`` document of one replay (keys in the README and docs).

    ``duration_s`` is ticks times the period: the time the replay's ticks cover, each tick
    holding its command for one period (the same meaning in every output).
    """

    duration_s: float
    period_s: float
    state_source: str
    pilot: str
    method: str
    servo: str
    violation_basis: ViolationBasis
    measured_over_speed_ticks: int | None
    limits: StatsLimits
    modified_fraction: float
    path_deviation_final_m: UnlimitedLimited
    command_deviation_rms: CommandDeviation
    limiter_us: LimiterTimes
    cases: dict[str, int]
    flags: dict[str, int]
    stale_command_ticks: int
    state_gap_ticks: int
    servo_saturated_ticks: SaturatedTicks
    warnings: list[str]
    per_wheel: dict[str, WheelStats]


def set_value_dynamics(
    angles: FloatArray, initial: FloatArray, period: float
) -> tuple[FloatArray, FloatArray]:
    """Rates and accelerations of set-value sequences (ticks, wheels), first differences."""
    stacked = np.vstack([initial[None, :], angles])
    rates = np.diff(stacked, axis=0) / period
    accels = np.diff(np.vstack([np.zeros((1, angles.shape[1])), rates]), axis=0) / period
    return rates, accels


def _rms(values: NDArray[np.generic]) -> float:
    return float(math.sqrt(np.mean(np.square(values)))) if values.size else 0.0


def _max(values: NDArray[np.generic]) -> float:
    return float(np.max(np.abs(values))) if values.size else 0.0


class _Dynamics:
    """Set-value rates, accelerations and where they break a limit, (ticks, wheels) each."""

    def __init__(self, angles: FloatArray, initial: FloatArray, robot: Robot, period: float):
        rate_limits = np.array([w.limits.steer_rate for w in robot.wheels])
        accel_limits = np.array([w.limits.steer_accel for w in robot.wheels])
        self.rates, self.accels = set_value_dynamics(angles, initial, period)
        self.over = (np.abs(self.rates) > rate_limits + VIOLATION_TOLERANCE) | (
            np.abs(self.accels) > accel_limits + VIOLATION_TOLERANCE
        )


class _WindowCheck:
    """``log`` mode: set values against the window reachable from the measured state at the
    tick (Eq. 11-13, Eq. 12 corrected), and the rate and acceleration they ask from there;
    (ticks, wheels) each.  With ``any_branch`` a set value may be taken as ``phi + k pi``
    (the branch nearest the window; of two inside, the one nearest the measured angle)."""

    def __init__(
        self,
        angles: FloatArray,
        measured: FloatArray,
        robot: Robot,
        period: float,
        *,
        any_branch: bool,
    ):
        rate_limits = np.array([w.limits.steer_rate for w in robot.wheels])
        steps = np.array([w.limits.steer_accel for w in robot.wheels]) * period
        measured_rates = measured_steering_rates(measured, period)
        # Row by row arithmetic, _CHECK_BLOCK rows at a time: the temporaries of a whole
        # one-hour log (the branch search's are three times the trace's columns) were 170 MB.
        parts = [
            _window_rows(
                angles[part],
                measured[part],
                measured_rates[part],
                rate_limits,
                steps,
                period,
                any_branch=any_branch,
            )
            for part in (
                slice(start, start + _CHECK_BLOCK)
                for start in range(0, max(angles.shape[0], 1), _CHECK_BLOCK)
            )
        ]
        self.over, self.rates, self.accels, self.over_speed = (
            np.concatenate(column) for column in zip(*parts, strict=True)
        )


_CHECK_BLOCK = 65536
"""Rows of :class:`_WindowCheck` computed at a time."""


def _window_rows(
    angles: FloatArray,
    measured: FloatArray,
    measured_rates: FloatArray,
    rate_limits: FloatArray,
    steps: FloatArray,
    period: float,
    *,
    any_branch: bool,
) -> tuple[NDArray[np.bool_], FloatArray, FloatArray, NDArray[np.bool_]]:
    """:class:`_WindowCheck`'s ``over``, ``rates``, ``accels`` and ``over_speed`` of some
    rows."""
    rate_lo = np.maximum(measured_rates - steps, -rate_limits)
    rate_hi = np.minimum(measured_rates + steps, rate_limits)
    braking = rate_lo > rate_hi  # a measured over-speed: the one angle of hard braking
    brake = np.where(measured_rates > 0, measured_rates - steps, measured_rates + steps)
    rate_lo = np.where(braking, brake, rate_lo)
    rate_hi = np.where(braking, brake, rate_hi)
    lo = measured + rate_lo * period
    hi = measured + rate_hi * period
    if any_branch:
        angles = _nearest_branch(angles, lo, hi, measured)
    outside = np.maximum(np.maximum(lo - angles, angles - hi), 0.0)
    over = outside > VIOLATION_TOLERANCE * period
    rates = (angles - measured) / period
    accels = (rates - measured_rates) / period
    over_speed = np.abs(measured_rates) > rate_limits + VIOLATION_TOLERANCE
    return over, rates, accels, over_speed


def measured_steering_rates(measured: FloatArray, period: float) -> FloatArray:
    """rad/s, the measured steering rates by first difference (Eq. 10), 0 at tick 0 (as the
    replay's ``log`` mode gives them to the limiter)."""
    first = np.zeros((1, measured.shape[1]))
    return np.vstack([first, np.diff(measured, axis=0) / period])


def _nearest_branch(
    angles: FloatArray, lo: FloatArray, hi: FloatArray, measured: FloatArray
) -> FloatArray:
    """Of ``angles + k pi``, the one least outside ``[lo, hi]``; of several inside (a window
    of pi or more), the one nearest ``measured``."""
    turns = np.round((0.5 * (lo + hi) - angles) / math.pi)
    candidates = np.stack([angles + (turns + k) * math.pi for k in (-1.0, 0.0, 1.0)])
    outside = np.maximum(np.maximum(lo - candidates, candidates - hi), 0.0)
    least = outside.min(axis=0)
    motion = np.where(
        outside <= least + 1e-12, np.abs(candidates - measured), np.inf
    )  # the least violating, then the least motion
    choice = np.argmin(motion, axis=0)
    return np.asarray(np.take_along_axis(candidates, choice[None], axis=0)[0], dtype=np.float64)


def compute_stats(result: ReplayResult) -> LogStats:
    """The ``stats.json`` content of a replay (keys documented in the README)."""
    robot = result.robot
    trace = result.trace
    period = result.period
    ticks = result.ticks
    over_speed: int | None = None
    basis: ViolationBasis = "set_value_sequence"
    if result.options.state_source == "log" and trace.steer_meas is not None:
        basis = "measured_window"
        measured = trace.steer_meas
        desired: _Dynamics | _WindowCheck = _WindowCheck(
            trace.steer_des, measured, robot, period, any_branch=True
        )
        check = _WindowCheck(trace.steer_set, measured, robot, period, any_branch=False)
        limited: _Dynamics | _WindowCheck = check
        over_speed = int(np.count_nonzero(check.over_speed.any(axis=1)))
    else:
        initial = trace.steer[0] - trace.steer_rate[0] * period
        desired = _Dynamics(trace.steer_des, initial, robot, period)
        limited = _Dynamics(trace.steer_set, initial, robot, period)
    unlimited_dev, limited_dev = _path_deviation(trace)
    infeasible = int(np.count_nonzero(~trace.feasible))
    modified = int(np.count_nonzero(trace.modified))
    counts = result.counts
    return {
        "ticks": ticks,
        "duration_s": ticks * period,
        "period_s": period,
        "state_source": result.options.state_source,
        "pilot": result.options.pilot,
        "method": result.options.method,
        "servo": result.options.servo.kind,
        "violation_basis": basis,
        "measured_over_speed_ticks": over_speed,
        "limits": _limits(robot, period),
        "infeasible_ticks": infeasible,
        "modified_ticks": modified,
        "infeasible_fraction": float(infeasible / ticks) if ticks else 0.0,
        "modified_fraction": float(modified / ticks) if ticks else 0.0,
        "violations": {
            "desired": int(np.count_nonzero(desired.over.any(axis=1))),
            "limited": int(np.count_nonzero(limited.over.any(axis=1))),
        },
        "steer_rate_max": {"desired": _max(desired.rates), "limited": _max(limited.rates)},
        "steer_accel_max": {"desired": _max(desired.accels), "limited": _max(limited.accels)},
        "slip_rms": {"unlimited": _rms(trace.slip_unl), "limited": _rms(trace.slip)},
        "path_deviation_max_m": {"unlimited": _max(unlimited_dev), "limited": _max(limited_dev)},
        "path_deviation_final_m": {
            "unlimited": _final(unlimited_dev),
            "limited": _final(limited_dev),
        },
        "command_deviation_rms": _command_deviation(trace, robot.length_scale),
        "limiter_us": _limiter_times(trace.limiter_us),
        "cases": dict(counts.cases),
        "flags": dict(counts.flags),
        "stale_command_ticks": counts.stale_command_ticks,
        "state_gap_ticks": counts.state_gap_ticks,
        "servo_saturated_ticks": {
            "unlimited": counts.servo_saturated_ticks_unlimited,
            "limited": counts.servo_saturated_ticks_limited,
        },
        "warnings": list(result.warnings),
        "per_wheel": _per_wheel(robot, desired, limited),
    }


def _final(values: FloatArray) -> float:
    return float(values[-1]) if values.size else 0.0


def _limits(robot: Robot, period: float) -> StatsLimits:
    speed_limits = [w.limits.wheel_speed for w in robot.wheels if w.limits.wheel_speed is not None]
    accel_bounds = [w.limits.wheel_accel for w in robot.wheels if w.limits.wheel_accel is not None]
    return {
        "period": period,
        "steer_rate": float(min(w.limits.steer_rate for w in robot.wheels)),
        "steer_accel": float(min(w.limits.steer_accel for w in robot.wheels)),
        "wheel_speed": min(speed_limits) if speed_limits else None,
        "wheel_accel": min(accel_bounds) if accel_bounds else None,
    }


def _path_deviation(trace: Trace) -> tuple[FloatArray, FloatArray]:
    """m, distance of the unlimited and of the limited path from the desired one, per tick."""
    reference = np.column_stack([trace.x_des, trace.y_des])
    unlimited = np.column_stack([trace.x_unl, trace.y_unl]) - reference
    limited = np.column_stack([trace.x, trace.y]) - reference
    return np.hypot(*unlimited.T), np.hypot(*limited.T)


def _command_deviation(trace: Trace, length_scale: float) -> CommandDeviation:
    """What the limiter changed: its output minus its input (the log's command, or the
    pilot's when piloted)."""
    given = (
        (trace.vx_pilot, trace.vy_pilot, trace.omega_pilot)
        if trace.vx_pilot is not None
        and trace.vy_pilot is not None
        and trace.omega_pilot is not None
        else (trace.vx_des, trace.vy_des, trace.omega_des)
    )
    dvx = trace.vx_opt - given[0]
    dvy = trace.vy_opt - given[1]
    domega = trace.omega_opt - given[2]
    return {
        "vx": _rms(dvx),
        "vy": _rms(dvy),
        "omega": _rms(domega),
        # The three in one figure, omega weighted by the robot's length scale L (m/s).
        "scaled": _rms(np.sqrt(np.square(dvx) + np.square(dvy) + np.square(domega * length_scale))),
    }


def _limiter_times(limiter_us: FloatArray) -> LimiterTimes:
    if not limiter_us.size:
        return {"p50": 0.0, "p99": 0.0, "max": 0.0}
    return {
        "p50": float(np.percentile(limiter_us, 50)),
        "p99": float(np.percentile(limiter_us, 99)),
        "max": float(limiter_us.max()),
    }


def _per_wheel(
    robot: Robot, desired: _Dynamics | _WindowCheck, limited: _Dynamics | _WindowCheck
) -> dict[str, WheelStats]:
    return {
        wheel.name: {
            "limits": {
                "steer_rate": wheel.limits.steer_rate,
                "steer_accel": wheel.limits.steer_accel,
            },
            "violations": {
                "desired": int(np.count_nonzero(desired.over[:, i])),
                "limited": int(np.count_nonzero(limited.over[:, i])),
            },
            "steer_rate_max": {
                "desired": _max(desired.rates[:, i]),
                "limited": _max(limited.rates[:, i]),
            },
            "steer_accel_max": {
                "desired": _max(desired.accels[:, i]),
                "limited": _max(limited.accels[:, i]),
            },
        }
        for i, wheel in enumerate(robot.wheels)
    }
