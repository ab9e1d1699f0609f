"""The replay engine: a log's desired commands, tick by tick, through two pipelines.

* limited: desired -> :class:`~wmr_limit.limiter.Limiter` -> servo model;
* unlimited: desired -> inverse kinematics -> servo model (the paper's Fig. 9(a)).

Time base.  Ticks are ``t0 + k T`` from the first command, T the robot's period (or the
``period`` option).  Commands and measured wheel states are sampled by zero-order hold (the
latest sample at or before the tick); a command older than ``command_timeout`` counts as zero,
as ROS controllers do, and such ticks are counted.  Measured states older than
``state_timeout`` count as gaps.

State source.  ``sim`` (closed loop, default): the limiter sees the limited pipeline's servo
state.  ``log`` (open loop): it sees the measured wheel states of the log, the steering rate
being the first difference of the measured angles over T (the paper's Eq. 10), and the servo
model only shows what the set values would do.

The result is the trace as column arrays, plus counts and warnings; statistics and files are
made from it elsewhere (:mod:`wmr_limit.stats`, :mod:`wmr_limit.run`).  Memory is O(ticks):
samples are collected into packed arrays, never kept as Python objects.
"""

from __future__ import annotations

import math
import time
from array import array
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from wmr_limit.errors import LogReadError, WmrLimitError
from wmr_limit.io.base import CommandSample, Sample, WheelSample
from wmr_limit.kinematics import Twist, inverse_kinematics, odometry
from wmr_limit.limiter import LimiterOptions, WheelState
from wmr_limit.methods import METHODS, AxisLimits, make_limiter
from wmr_limit.robot import Robot
from wmr_limit.servo import Servo, ServoConfig

__all__ = ["ReplayOptions", "ReplayResult", "StateSource", "collect_samples", "replay"]

FloatArray = NDArray[np.float64]
StateSource = Literal["sim", "log"]
ProgressCallback = Callable[[int, int], None]

PER_WHEEL_COLUMNS = (
    "steer_des",
    "steer_set",
    "steer_lo",
    "steer_hi",
    "steer",
    "steer_rate",
    "steer_accel",
    "drive_set",
    "drive",
    "steer_unl",
    "steer_rate_unl",
    "steer_accel_unl",
    "drive_unl",
)
"""The trace's per-wheel column groups (``<group>_<wheel>``), in file order."""

MAX_TICKS = 50_000_000
"""More ticks than this (about 6 days at 100 Hz) is taken as a bad timestamp, not a log."""

MAX_COMMAND_GAP = 3600.0
"""s; a longer stretch without any command is taken as a bad timestamp, not a pause."""


@dataclass(frozen=True, slots=True)
class ReplayOptions:
    """How to replay a log.

    Attributes:
        period: control period T, s; None: the robot's.
        state_source: ``"sim"`` (closed loop) or ``"log"`` (measured states, open loop).
        servo: the servo model of both pipelines.
        command_timeout: s; an older command counts as zero.
        state_timeout: s; an older measured state counts as a gap.
        limiter: the limiter's options.
        method: which limiter the limited pipeline uses (:data:`wmr_limit.methods.METHODS`;
            ``"paper"`` is the paper's).
        axis_limits: the ``axis`` method's limits (None: its defaults).
    """

    period: float | None = None
    state_source: StateSource = "sim"
    servo: ServoConfig = field(default_factory=ServoConfig)
    command_timeout: float = 0.5
    state_timeout: float = 0.5
    limiter: LimiterOptions = field(default_factory=LimiterOptions)
    method: str = "paper"
    axis_limits: AxisLimits | None = None

    def validate(self) -> None:
        if self.period is not None and not (
            math.isfinite(self.period) and 1e-6 <= self.period <= 10.0
        ):
            raise WmrLimitError(
                f"--period must be between 1e-06 and 10 s, got {self.period}; give it in"
                " seconds (0.05 for 20 Hz)"
            )
        if self.state_source not in ("sim", "log"):
            raise WmrLimitError(f"--state must be 'sim' or 'log', got {self.state_source!r}")
        for name in ("command_timeout", "state_timeout"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise WmrLimitError(f"{name} must be a positive number of seconds, got {value}")
        if self.method not in METHODS:
            raise WmrLimitError(
                f"--method must be one of {', '.join(METHODS)}, got {self.method!r}"
            )
        if self.axis_limits is not None:
            self.axis_limits.validate()
        self.servo.validate()
        self.limiter.validate()


@dataclass(slots=True)
class CollectedSamples:
    """A log's samples as packed, time-sorted arrays."""

    command_times: FloatArray
    commands: FloatArray  # (n, 3): vx, vy, omega
    state_times: FloatArray
    steer: FloatArray  # (m, wheels), NaN where a message had no value
    drive: FloatArray  # (m, wheels)
    warnings: list[str]


@dataclass(slots=True)
class ReplayResult:
    """The trace of a replay (one row per tick) and what was counted on the way.

    ``columns`` maps the trace's column names (see :data:`wmr_limit.run.TRACE_COLUMNS`) to
    arrays of length ``ticks``; per-wheel columns are ``<name>_<wheel>``.
    """

    robot: Robot
    options: ReplayOptions
    period: float
    start_time: float
    columns: dict[str, NDArray[np.generic]]
    counts: dict[str, int]
    warnings: list[str]

    @property
    def ticks(self) -> int:
        return int(self.columns["t"].shape[0])

    def wheel_matrix(self, prefix: str) -> FloatArray:
        """The per-wheel columns ``<prefix>_<wheel>`` as a (ticks, wheels) array."""
        return np.column_stack(
            [self.columns[f"{prefix}_{w}"] for w in self.robot.wheel_names]
        ).astype(np.float64)


def collect_samples(samples: Iterable[Sample], robot: Robot, source: str) -> CollectedSamples:
    """Pack a reader's stream into arrays, sorted by time; warn about what was mended."""
    n = len(robot.wheels)
    cmd_t = array("d")
    cmd_v = array("d")
    st_t = array("d")
    st_s = array("d")
    st_d = array("d")
    dropped = 0
    for sample in samples:
        if type(sample) is CommandSample:
            if math.isfinite(sample.t) and math.isfinite(sample.vx + sample.vy + sample.omega):
                cmd_t.append(sample.t)
                cmd_v.extend((sample.vx, sample.vy, sample.omega))
            else:
                dropped += 1
        elif type(sample) is WheelSample:
            if len(sample.steer) != n or len(sample.drive) != n:
                raise LogReadError(
                    f"a wheel-state record has {len(sample.steer)} wheels but the robot has {n}"
                    f" ({', '.join(robot.wheel_names)}); pass the matching --robot",
                    path=source,
                    where=f"t={sample.t:.6f}",
                )
            st_t.append(sample.t)
            st_s.extend(sample.steer)
            st_d.extend(sample.drive)
    warnings: list[str] = []
    if dropped:
        warnings.append(f"dropped {dropped} commands with non-finite values")
    command_times = np.frombuffer(cmd_t, dtype=np.float64).copy()
    commands = np.frombuffer(cmd_v, dtype=np.float64).reshape(-1, 3).copy()
    state_times = np.frombuffer(st_t, dtype=np.float64).copy()
    steer = np.frombuffer(st_s, dtype=np.float64).reshape(-1, n).copy()
    drive = np.frombuffer(st_d, dtype=np.float64).reshape(-1, n).copy()
    command_times, (commands,) = _sorted(command_times, (commands,), "commands", warnings)
    state_times, (steer, drive) = _sorted(state_times, (steer, drive), "wheel states", warnings)
    return CollectedSamples(command_times, commands, state_times, steer, drive, warnings)


def _sorted(
    times: FloatArray, values: tuple[FloatArray, ...], what: str, warnings: list[str]
) -> tuple[FloatArray, tuple[FloatArray, ...]]:
    if times.size < 2:
        return times, values
    steps = np.diff(times)
    backwards = int(np.count_nonzero(steps < 0))
    duplicates = int(np.count_nonzero(steps == 0))
    if backwards:
        order = np.argsort(times, kind="stable")
        times = times[order]
        values = tuple(v[order] for v in values)
        warnings.append(f"{backwards} {what} were out of time order; sorted by timestamp")
        duplicates = int(np.count_nonzero(np.diff(times) == 0))
    if duplicates:
        warnings.append(f"{duplicates} {what} share a timestamp with another; the last one is used")
    return times, values


def _hold(times: FloatArray, ticks: FloatArray) -> NDArray[np.intp]:
    """Index of the latest sample at or before each tick (-1 where there is none)."""
    return np.searchsorted(times, ticks, side="right") - 1


def _forward_fill(values: FloatArray) -> FloatArray:
    """Fill NaN with the last finite value above it, per column; leading NaN with the first."""
    out: FloatArray = values.copy()
    for column in range(out.shape[1]):
        col = out[:, column]
        valid = np.isfinite(col)
        if not valid.any():
            col[:] = 0.0
            continue
        index = np.where(valid, np.arange(col.size), 0)
        np.maximum.accumulate(index, out=index)
        first = int(np.argmax(valid))
        index[:first] = first
        out[:, column] = col[index]
    return out


def replay(
    samples: Iterable[Sample] | CollectedSamples,
    robot: Robot,
    options: ReplayOptions | None = None,
    *,
    source: str = "<log>",
    progress: ProgressCallback | None = None,
) -> ReplayResult:
    """Replay a log through the limited and the unlimited pipeline.

    Args:
        samples: a reader's :meth:`~wmr_limit.io.base.LogReader.samples`, or collected ones.
        robot: the robot (its period unless ``options.period`` is set).
        options: replay options.
        source: the log's name, for messages.
        progress: called as ``progress(done, total)`` every few thousand ticks.

    Raises:
        LogReadError: no commands, no wheel states in ``log`` mode, absurd timestamps.
    """
    options = options if options is not None else ReplayOptions()
    options.validate()
    if options.period is not None:
        robot = Robot(
            name=robot.name,
            period=options.period,
            wheels=robot.wheels,
            reference_point=robot.reference_point,
            length_scale=robot.length_scale,
        )
    data = (
        samples
        if isinstance(samples, CollectedSamples)
        else collect_samples(samples, robot, source)
    )
    warnings = list(data.warnings)
    if data.command_times.size == 0:
        raise LogReadError(
            "no desired commands found; check the command topic (--cmd-topic) or the vx, vy,"
            " omega columns",
            path=source,
        )
    if options.state_source == "log" and data.state_times.size == 0:
        raise LogReadError(
            "--state log needs measured wheel states, and this log has none; use --state sim"
            " or check the state topic (--state-topic)",
            path=source,
        )
    period = robot.period
    t0 = float(data.command_times[0])
    span = float(data.command_times[-1]) - t0
    count = math.floor(span / period + 1e-9) + 1
    if count > MAX_TICKS:
        raise LogReadError(
            f"commands span {span:.3g} s ({count} ticks of {period} s), from t={t0:.6f} to"
            f" t={float(data.command_times[-1]):.6f}; a timestamp is probably wrong",
            path=source,
        )
    if data.command_times.size > 1:
        gaps = np.diff(data.command_times)
        worst = int(np.argmax(gaps))
        if gaps[worst] > MAX_COMMAND_GAP:
            raise LogReadError(
                f"the commands jump by {gaps[worst]:.3g} s after t={data.command_times[worst]:.6f}"
                f" (more than {MAX_COMMAND_GAP:.0f} s without a command); a timestamp is"
                " probably wrong, or split the log there",
                path=source,
            )
    ticks = t0 + period * np.arange(count, dtype=np.float64)

    index = _hold(data.command_times, ticks)
    age = ticks - data.command_times[np.maximum(index, 0)]
    stale = (index < 0) | (age > options.command_timeout + 1e-9)
    desired = data.commands[np.maximum(index, 0)].copy()
    desired[stale] = 0.0
    counts = {"stale_command_ticks": int(np.count_nonzero(stale))}

    n = len(robot.wheels)
    names = robot.wheel_names
    radii = np.array([w.radius for w in robot.wheels])
    measured_steer: FloatArray | None = None
    measured_drive: FloatArray | None = None
    initial = WheelState.at_rest(n)
    if data.state_times.size:
        steer_filled = _forward_fill(data.steer)
        drive_filled = _forward_fill(data.drive)
        s_index = _hold(data.state_times, ticks)
        s_age = ticks - data.state_times[np.maximum(s_index, 0)]
        counts["state_gap_ticks"] = int(
            np.count_nonzero((s_index < 0) | (s_age > options.state_timeout + 1e-9))
        )
        measured_steer = steer_filled[np.maximum(s_index, 0)]
        measured_drive = drive_filled[np.maximum(s_index, 0)]
        initial = WheelState(tuple(measured_steer[0]), (0.0,) * n, tuple(measured_drive[0]))
    else:
        counts["state_gap_ticks"] = count

    limiter = make_limiter(
        options.method, robot, options=options.limiter, axis_limits=options.axis_limits
    )
    servo_lim = Servo(robot, options.servo, initial)
    servo_unl = Servo(robot, options.servo, initial)

    cols_f = {
        key: array("d")
        for key in (
            "vx_opt",
            "vy_opt",
            "omega_opt",
            "distance",
            "violation",
            "limiter_us",
            # Per-wheel groups; the unlimited drive is kept as ground speed, in rad/s later.
            *(c for c in PER_WHEEL_COLUMNS if c != "drive_unl"),
            "speed_unl",
        )
    }
    saturated_lim = 0
    saturated_unl = 0
    cases: list[str] = []
    flags_seen: dict[str, int] = {}
    log_mode = options.state_source == "log"
    if log_mode and measured_steer is not None:
        measured_rate = np.vstack([np.zeros((1, n)), np.diff(measured_steer, axis=0) / period])
    reference_des = tuple(initial.steer)
    perf = time.perf_counter_ns
    report_every = 5000
    # Plain lists and bound methods: this loop is the replay's hot path.
    desired_rows = desired.tolist()
    if log_mode:
        assert measured_steer is not None and measured_drive is not None
        log_states = [
            WheelState(tuple(a), tuple(r), tuple(d))
            for a, r, d in zip(
                measured_steer.tolist(),
                measured_rate.tolist(),
                measured_drive.tolist(),
                strict=True,
            )
        ]
    append = {key: values.append for key, values in cols_f.items()}
    extend = {key: values.extend for key, values in cols_f.items()}
    put_vx, put_vy, put_omega = append["vx_opt"], append["vy_opt"], append["omega_opt"]
    put_distance, put_violation, put_us = (
        append["distance"],
        append["violation"],
        append["limiter_us"],
    )
    put_des, put_set, put_lo, put_hi = (
        extend["steer_des"],
        extend["steer_set"],
        extend["steer_lo"],
        extend["steer_hi"],
    )
    put_steer, put_rate, put_accel, put_drive_set, put_drive = (
        extend["steer"],
        extend["steer_rate"],
        extend["steer_accel"],
        extend["drive_set"],
        extend["drive"],
    )
    put_unl, put_rate_unl, put_accel_unl, put_speed_unl = (
        extend["steer_unl"],
        extend["steer_rate_unl"],
        extend["steer_accel_unl"],
        extend["speed_unl"],
    )
    feasible_list: list[bool] = []
    modified_list: list[bool] = []
    step_limited, step_unlimited = servo_lim.step, servo_unl.step
    sim_state = servo_lim.state
    for k in range(count):
        command = Twist(*desired_rows[k])
        state = log_states[k] if log_mode else sim_state
        started = perf()
        result = limiter.step(command, state)
        elapsed = perf() - started
        sim_state = step_limited(result.steer_set, result.wheel_speed_set)
        saturated_lim += any(servo_lim.saturated)
        steer_des, speed_des = inverse_kinematics(robot, command, reference_des)
        reference_des = steer_des
        step_unlimited(steer_des, speed_des)
        saturated_unl += any(servo_unl.saturated)

        opt = result.command
        put_vx(opt.vx)
        put_vy(opt.vy)
        put_omega(opt.omega)
        put_distance(result.distance)
        put_violation(result.violation)
        put_us(elapsed / 1000.0)
        feasible_list.append(result.feasible)
        modified_list.append(result.modified)
        cases.append(result.case)
        for flag in result.flags:
            flags_seen[flag] = flags_seen.get(flag, 0) + 1
        put_des(steer_des)
        put_set(result.steer_set)
        bounds = result.window_bounds
        put_lo([b[0] for b in bounds])
        put_hi([b[1] for b in bounds])
        put_steer(servo_lim.steer)
        put_rate(servo_lim.steer_rate)
        put_accel(servo_lim.steer_accel)
        put_drive_set(result.drive_set)
        put_drive(servo_lim.speed)
        put_unl(servo_unl.steer)
        put_rate_unl(servo_unl.steer_rate)
        put_accel_unl(servo_unl.steer_accel)
        put_speed_unl(servo_unl.speed)
        if progress is not None and k % report_every == 0:
            progress(k, count)
    if progress is not None:
        progress(count, count)

    def wheels(key: str) -> FloatArray:
        return np.frombuffer(cols_f[key], dtype=np.float64).reshape(count, n)

    columns: dict[str, NDArray[np.generic]] = {
        "t": ticks - t0,
        "vx_des": desired[:, 0].copy(),
        "vy_des": desired[:, 1].copy(),
        "omega_des": desired[:, 2].copy(),
        "vx_opt": np.frombuffer(cols_f["vx_opt"], dtype=np.float64),
        "vy_opt": np.frombuffer(cols_f["vy_opt"], dtype=np.float64),
        "omega_opt": np.frombuffer(cols_f["omega_opt"], dtype=np.float64),
        "feasible": np.array(feasible_list, dtype=np.bool_),
        "modified": np.array(modified_list, dtype=np.bool_),
        "case": np.array(cases, dtype=object),
        "icr_distance": np.frombuffer(cols_f["distance"], dtype=np.float64),
        "violation": np.frombuffer(cols_f["violation"], dtype=np.float64),
    }
    speed_lim = wheels("drive")  # m/s (servo ground speed)
    speed_unl = wheels("speed_unl")
    per_wheel = {
        "steer_des": wheels("steer_des"),
        "steer_set": wheels("steer_set"),
        "steer_lo": wheels("steer_lo"),
        "steer_hi": wheels("steer_hi"),
        "steer": wheels("steer"),
        "steer_rate": wheels("steer_rate"),
        "steer_accel": wheels("steer_accel"),
        "drive_set": wheels("drive_set"),
        "drive": speed_lim / radii,
        "steer_unl": wheels("steer_unl"),
        "steer_rate_unl": wheels("steer_rate_unl"),
        "steer_accel_unl": wheels("steer_accel_unl"),
        "drive_unl": speed_unl / radii,
    }
    if measured_steer is not None:
        per_wheel["steer_meas"] = measured_steer
        assert measured_drive is not None
        per_wheel["drive_meas"] = measured_drive
    for prefix, matrix in per_wheel.items():
        for i, name in enumerate(names):
            columns[f"{prefix}_{name}"] = matrix[:, i]

    twist_lim, slip_lim = odometry(robot, per_wheel["steer"], speed_lim)
    twist_unl, slip_unl = odometry(robot, per_wheel["steer_unl"], speed_unl)
    for suffix, twist in (("", twist_lim), ("_des", desired), ("_unl", twist_unl)):
        x, y, yaw = integrate_path(twist, period)
        columns[f"x{suffix}"] = x
        columns[f"y{suffix}"] = y
        columns[f"yaw{suffix}"] = yaw
    columns["slip"] = slip_lim
    columns["slip_unl"] = slip_unl
    columns["limiter_us"] = np.frombuffer(cols_f["limiter_us"], dtype=np.float64)

    counts["servo_saturated_ticks_limited"] = saturated_lim
    counts["servo_saturated_ticks_unlimited"] = saturated_unl
    for case in sorted(set(cases)):
        counts[f"case_{case}"] = cases.count(case)
    for flag, number in sorted(flags_seen.items()):
        counts[f"flag_{flag}"] = number
    if counts["stale_command_ticks"]:
        warnings.append(
            f"{counts['stale_command_ticks']} ticks had no command newer than"
            f" {options.command_timeout} s; the command was taken as zero"
        )
    if log_mode and counts["state_gap_ticks"]:
        warnings.append(
            f"{counts['state_gap_ticks']} ticks had no wheel state newer than"
            f" {options.state_timeout} s; the last known state was used"
        )
    return ReplayResult(robot, options, period, t0, columns, counts, warnings)


def integrate_path(twist: FloatArray, period: float) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Poses (x, y in m, yaw in rad) at every tick from robot-frame twists held over T.

    The pose at tick 0 is the origin; twist k moves the robot from tick k to k+1 (midpoint
    heading).  Returns arrays of the same length as ``twist``.
    """
    twist = np.asarray(twist, dtype=np.float64)
    omega = twist[:, 2]
    yaw = np.concatenate(([0.0], np.cumsum(omega[:-1] * period)))
    heading = yaw + 0.5 * omega * period
    dx = (twist[:, 0] * np.cos(heading) - twist[:, 1] * np.sin(heading)) * period
    dy = (twist[:, 0] * np.sin(heading) + twist[:, 1] * np.cos(heading)) * period
    x = np.concatenate(([0.0], np.cumsum(dx[:-1])))
    y = np.concatenate(([0.0], np.cumsum(dy[:-1])))
    return x, y, yaw
