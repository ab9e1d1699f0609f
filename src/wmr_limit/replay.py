"""The replay engine: a log's desired commands, tick by tick, through two pipelines.

* limited: command -> :class:`~wmr_limit.limiter.Limiter` -> servo model;
* unlimited: command -> inverse kinematics -> servo model (the paper's Fig. 9(a)).

Pilot.  With ``pilot="track"`` (the default) each pipeline's command is the pilot's
(:mod:`wmr_limit.pilot`): the log's command as feedforward plus feedback on that pipeline's
own pose error against the desired path (the integral of the log's commands), as the
paper's experiment had a path controller in the loop.  With ``pilot="none"`` the command is
the log's, open loop (version 0.1's replay, unchanged).

Time base.  One clock for everything: seconds since the log's first message (``start_ns``,
integer nanoseconds of log time, as the reader reports it).  Ticks lie on the grid ``k T`` of
that clock (T the robot's period, or the ``period`` option), from the first grid point at or
after the first command to the last at or before the last command; tick k's log time is
``start_ns + round(k T 1e9)`` ns, exactly.  Commands and measured wheel states are sampled by
zero-order hold (the latest sample at or before the tick, with :data:`STAMP_TOLERANCE`); a
command older than ``command_timeout`` counts as zero, as ROS controllers do, and such ticks
are counted.  Measured states older than ``state_timeout`` count as gaps.

State source.  ``sim`` (closed loop, default): the limiter sees the limited pipeline's servo
state.  ``log`` (open loop): it sees the measured wheel states of the log, the steering rate
being the first difference of the measured angles over T (the paper's Eq. 10), and the servo
model only shows what the set values would do.

The result is the :class:`~wmr_limit.trace.Trace` (one row per tick), plus counts and
warnings; statistics and files are made from it elsewhere (:mod:`wmr_limit.stats`,
:mod:`wmr_limit.run`).  Memory is O(ticks): samples are collected into packed arrays, never
kept as Python objects.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import os
import sys
import time
from array import array
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

import wmr_limit._unlimited as _unlimited
from wmr_limit.errors import ConfigError, LogReadError
from wmr_limit.io.base import (
    CommandBlock,
    CommandSample,
    Sample,
    SampleOrBlock,
    StateBlock,
    WheelSample,
)
from wmr_limit.kinematics import odometry
from wmr_limit.limiter import LimiterOptions, WheelState
from wmr_limit.methods import METHODS, AxisLimits, Method, make_limiter
from wmr_limit.pilot import PilotMode, make_pose
from wmr_limit.robot import Robot
from wmr_limit.servo import ServoConfig
from wmr_limit.ticks import (
    LOOP_WHEEL_SERIES,
    UNLIMITED_SERIES,
    LoopBlock,
    LoopRecord,
    run_loop,
    run_unlimited,
)
from wmr_limit.trace import Trace

__all__ = [
    "STAMP_TOLERANCE",
    "CollectedSamples",
    "MeasuredStates",
    "ReplayCounts",
    "ReplayOptions",
    "ReplayResult",
    "StateSource",
    "TickGrid",
    "TickRecord",
    "TicksDone",
    "assemble_trace",
    "collect_samples",
    "hold_commands",
    "hold_states",
    "integrate_path",
    "machine_memory",
    "replay",
    "replay_memory",
    "run_ticks",
    "tick_grid",
]

FloatArray = NDArray[np.float64]


# str and Enum, not StrEnum: that is Python 3.11+.
class StateSource(str, Enum):
    """The wheel state the limiter sees: ``sim`` (closed loop, the servo model's) or ``log``
    (the measured states, open loop)."""

    SIM = "sim"
    LOG = "log"

    def __str__(self) -> str:  # "sim", not "StateSource.SIM", in str() and f-strings
        return self.value


ProgressCallback = Callable[[int, int], None]

MAX_TICKS = 50_000_000
"""More ticks than this (about 6 days at 100 Hz) is taken as a bad timestamp, not a log."""

MAX_COMMAND_GAP = 3600.0
"""s; a longer stretch without any command is taken as a bad timestamp, not a pause."""

STAMP_TOLERANCE = 1e-6
"""s; a sample stamped up to this much after a tick counts as at the tick.  Readers give
log times as float seconds, which on an epoch clock (1.7e9 s) resolve only 0.24 us: without
it, a sample stamped exactly on a tick could land on either side of it."""

_NANOSECONDS = 1_000_000_000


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
        pilot: ``"track"``: the pilot (:mod:`wmr_limit.pilot`, the robot's
            :class:`~wmr_limit.robot.PilotGains`) commands each pipeline, closing the loop
            on its pose; ``"none"``: the log's commands, open loop.
    """

    period: float | None = None
    state_source: StateSource = StateSource.SIM
    servo: ServoConfig = field(default_factory=ServoConfig)
    command_timeout: float = 0.5
    state_timeout: float = 0.5
    limiter: LimiterOptions = field(default_factory=LimiterOptions)
    method: Method = Method.PAPER
    axis_limits: AxisLimits | None = None
    pilot: PilotMode = PilotMode.TRACK

    def validate(self) -> None:
        """Raise :class:`~wmr_limit.errors.ConfigError` unless every option is valid; its
        ``key`` names the option (``"period"``, ``"state_source"``, ``"servo.kind"``, ...)."""
        if self.period is not None and not (
            math.isfinite(self.period) and 1e-6 <= self.period <= 10.0
        ):
            raise ConfigError(
                f"must be between 1e-06 and 10 s, got {self.period}; give it in seconds"
                " (0.05 for 20 Hz)",
                key="period",
            )
        if self.state_source not in tuple(StateSource):
            raise ConfigError(
                f"must be one of {', '.join(StateSource)}, got {self.state_source!r}",
                key="state_source",
            )
        for name in ("command_timeout", "state_timeout"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f"must be a positive number of seconds, got {value}", key=name)
        if self.method not in METHODS:
            raise ConfigError(
                f"must be one of {', '.join(METHODS)}, got {self.method!r}", key="method"
            )
        if self.pilot not in tuple(PilotMode):
            raise ConfigError(
                f"must be one of {', '.join(PilotMode)}, got {self.pilot!r}", key="pilot"
            )
        if self.axis_limits is not None:
            self.axis_limits.validate()
        self.servo.validate()
        self.limiter.validate()


@dataclass(slots=True)
class CollectedSamples:
    """A log's samples as packed, time-sorted arrays (times in s, on the clock the samples
    came with: the reader's log clock, or seconds since the log's start once shifted)."""

    command_times: FloatArray
    commands: FloatArray  # (n, 3): vx, vy, omega
    state_times: FloatArray
    steer: FloatArray  # (m, wheels), NaN where a message had no value
    drive: FloatArray  # (m, wheels)
    warnings: list[str]


@dataclass(frozen=True, slots=True)
class ReplayCounts:
    """What a replay counted, tick by tick.

    Attributes:
        stale_command_ticks: ticks whose command was older than the timeout (taken as zero).
        state_gap_ticks: ticks without a measured wheel state newer than the timeout (every
            tick when the log has none).
        servo_saturated_ticks_limited: ticks where some servo of the limited pipeline
            saturated its rate or acceleration.
        servo_saturated_ticks_unlimited: the same for the unlimited pipeline.
        cases: ticks per limiter case (``feasible``, ``border``, ...), by name.
        flags: ticks per limiter flag, by name.
    """

    stale_command_ticks: int
    state_gap_ticks: int
    servo_saturated_ticks_limited: int
    servo_saturated_ticks_unlimited: int
    cases: dict[str, int]
    flags: dict[str, int]


@dataclass(frozen=True, slots=True)
class TicksDone:
    """Ticks the loop has finished, told to :func:`replay`'s ``on_ticks`` while it goes on
    (a writer can start on them: ``commands.mcap``'s diagnostics are formatted on another
    core meanwhile, issue 14).

    The float arrays are the trace's own memory for these ticks (read-only views), the
    flags and cases copies of them: the values the result's :class:`~wmr_limit.trace.Trace`
    will hold, bit for bit.  Only the limited pipeline's: the unlimited one may be computed
    on another core meanwhile, its series filled after the loop (:mod:`wmr_limit._unlimited`).

    Attributes:
        start, stop: the ticks ``start <= k < stop`` (0 is the replay's first tick).
        total: the replay's ticks in all.
        t: s since the log's first message, one per tick (the trace's ``t``).
        feasible, modified, case: the limiter's answer, one per tick.
        icr_distance, violation, limiter_us: see :class:`~wmr_limit.trace.Trace`.
        steer_lo, steer_hi, steer_set: rad, ``(ticks, wheels)``.
        vx_opt, vy_opt, omega_opt: the limited command, m/s and rad/s, one per tick.
    """

    start: int
    stop: int
    total: int
    t: FloatArray
    feasible: NDArray[np.bool_]
    modified: NDArray[np.bool_]
    case: list[str]
    icr_distance: FloatArray
    violation: FloatArray
    limiter_us: FloatArray
    steer_lo: FloatArray
    steer_hi: FloatArray
    steer_set: FloatArray
    vx_opt: FloatArray
    vy_opt: FloatArray
    omega_opt: FloatArray


@dataclass(slots=True)
class ReplayResult:
    """The trace of a replay (one row per tick) and what was counted on the way.

    Attributes:
        robot: the robot replayed (with the period used).
        options: the options used.
        period: s, the control period T.
        start_ns: log time, integer ns, of the log's first message: ``t = 0`` of the trace
            and of every output.
        first_tick: the grid index k of the first tick (its ``t`` is ``k T``).
        trace: the columns, see :class:`~wmr_limit.trace.Trace`.
        counts: see :class:`ReplayCounts`.
        warnings: what was mended on the way, one line each.
    """

    robot: Robot
    options: ReplayOptions
    period: float
    start_ns: int
    first_tick: int
    trace: Trace
    counts: ReplayCounts
    warnings: list[str]

    @property
    def ticks(self) -> int:
        return self.trace.ticks

    def log_times_ns(self) -> list[int]:
        """Every tick's log time, integer ns: ``start_ns + round(k T 1e9)``, exactly on the
        grid (no float rounding of the absolute time; Python ints, as MCAP's log times are
        unsigned 64-bit)."""
        start = self.start_ns
        return [start + offset for offset in self._offsets_ns(0, self.ticks).tolist()]

    def log_time_ns(self, tick: int) -> int:
        """The log time of the replay's tick ``tick`` (0 is its first), integer ns, as
        :meth:`log_times_ns` gives it."""
        return int(self.start_ns) + int(self._offsets_ns(tick, tick + 1)[0])

    def log_times_ns_array(self, shift: int = 0) -> NDArray[np.uint64]:
        """:meth:`log_times_ns` plus ``shift`` (ns), as unsigned 64-bit integers: the same
        values without a Python int each (an hour's ticks take 14 MB as ints, 3 MB here).

        Raises:
            ValueError: a time falls outside 0 to 2**64 - 1 ns (the value is given).
        """
        offsets = self._offsets_ns(0, self.ticks)
        base = int(self.start_ns) + int(shift)  # (Python ints: a numpy start would wrap)
        # (Increasing: the first and the last bound them all.)
        if offsets.size and not (base + int(offsets[0]) >= 0 and base + int(offsets[-1]) < 2**64):
            bad = next(base + t for t in offsets.tolist() if not 0 <= base + t < 2**64)
            raise ValueError(f"a log time of {bad} ns is outside 0 to 2**64 - 1 ns")
        # Modulo 2**64, and every sum is in range (checked): the exact values.
        times: NDArray[np.uint64] = offsets.astype(np.uint64) + np.uint64(base % 2**64)
        return times

    def _offsets_ns(self, start: int, stop: int) -> NDArray[np.int64]:
        """ns from ``start_ns`` to the ticks ``start <= k < stop``: ``round(k T 1e9)``."""
        k = np.arange(self.first_tick + start, self.first_tick + stop, dtype=np.float64)
        return np.rint(k * (self.period * 1e9)).astype(np.int64)


@dataclass(frozen=True, slots=True)
class MeasuredStates:
    """The log's wheel states held onto the tick grid, ``(ticks, wheels)`` each.

    Attributes:
        steer: rad, measured steering angles (gaps filled by the last known value).
        drive: rad/s, measured drive joint speeds.
        gap_ticks: ticks without a state newer than the state timeout.
    """

    steer: FloatArray
    drive: FloatArray
    gap_ticks: int

    def initial(self) -> WheelState:
        """The wheels at tick 0: the first measurement, at rest in steering."""
        n = self.steer.shape[1]
        return WheelState(tuple(self.steer[0]), (0.0,) * n, tuple(self.drive[0]))

    def rates(self, period: float) -> FloatArray:
        """rad/s, the measured steering rate as a first difference (paper Eq. 10); 0 at tick 0."""
        n = self.steer.shape[1]
        return np.vstack([np.zeros((1, n)), np.diff(self.steer, axis=0) / period])


@dataclass(slots=True)
class TickRecord:
    """What the per-tick loop (:func:`run_ticks`) produces, before assembly.

    Per-wheel arrays are ``(ticks, wheels)``; speeds are ground speeds (m/s) as the servo
    models keep them.  The pilot's commands and the poses it saw (start frame, x, y in m,
    yaw in rad, at each tick before its motion) are ``(ticks, 3)``, None without the pilot.
    """

    command: FloatArray  # (ticks, 3): the limited command
    distance: FloatArray
    violation: FloatArray
    limiter_us: FloatArray
    feasible: NDArray[np.bool_]
    modified: NDArray[np.bool_]
    cases: list[str]
    flags: dict[str, int]
    steer_des: FloatArray
    steer_set: FloatArray
    steer_lo: FloatArray
    steer_hi: FloatArray
    steer: FloatArray
    steer_rate: FloatArray
    steer_accel: FloatArray
    drive_set: FloatArray
    speed: FloatArray
    steer_unl: FloatArray
    steer_rate_unl: FloatArray
    steer_accel_unl: FloatArray
    speed_unl: FloatArray
    saturated_limited: int
    saturated_unlimited: int
    pilot: FloatArray | None = None  # (ticks, 3): the limiter's input
    pilot_unl: FloatArray | None = None  # (ticks, 3): the unlimited pipeline's command
    pose: FloatArray | None = None  # (ticks, 3): the limited pipeline's pose
    pose_unl: FloatArray | None = None  # (ticks, 3): the unlimited pipeline's pose


def collect_samples(
    samples: Iterable[SampleOrBlock], robot: Robot, source: str
) -> CollectedSamples:
    """Pack a reader's stream into arrays, sorted by time; warn about what was mended.

    ``samples`` may hold blocks (:func:`~wmr_limit.io.base.samples_or_blocks`): each is
    taken as the samples it stands for.
    """
    n = len(robot.wheels)
    cmd_t = array("d")
    cmd_v = array("d")
    st_t = array("d")
    st_s = array("d")
    st_d = array("d")
    dropped = 0
    isfinite = math.isfinite
    # Unpacked, not read by name: a NamedTuple's field is a Python-level descriptor.
    for sample in samples:
        if type(sample) is CommandSample:
            t, vx, vy, omega = sample
            if isfinite(t) and isfinite(vx + vy + omega):
                cmd_t.append(t)
                cmd_v.extend((vx, vy, omega))
            else:
                dropped += 1
        elif type(sample) is WheelSample:
            t, angles, speeds = sample
            if len(angles) != n or len(speeds) != n:
                raise _wheel_count_error(len(angles), robot, source, t)
            st_t.append(t)
            st_s.extend(angles)
            st_d.extend(speeds)
        elif type(sample) is CommandBlock:
            times, values = sample
            values = np.asarray(values, dtype=np.float64).reshape(-1, 3)
            kept = np.isfinite(times) & np.isfinite(values[:, 0] + values[:, 1] + values[:, 2])
            dropped += int(kept.size - np.count_nonzero(kept))
            cmd_t.frombytes(np.ascontiguousarray(times[kept], dtype=np.float64).tobytes())
            cmd_v.frombytes(np.ascontiguousarray(values[kept], dtype=np.float64).tobytes())
        elif type(sample) is StateBlock:
            times, angles_block, speeds_block = sample
            if angles_block.shape[1:] != (n,) or speeds_block.shape[1:] != (n,):
                wheels = angles_block.shape[1] if angles_block.ndim == 2 else 0
                raise _wheel_count_error(wheels, robot, source, float(times[0]))
            st_t.frombytes(np.ascontiguousarray(times, dtype=np.float64).tobytes())
            st_s.frombytes(np.ascontiguousarray(angles_block, dtype=np.float64).tobytes())
            st_d.frombytes(np.ascontiguousarray(speeds_block, dtype=np.float64).tobytes())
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
    if state_times.size:
        warnings += _missing_wheel_values(robot, steer, drive)
    return CollectedSamples(command_times, commands, state_times, steer, drive, warnings)


def _wheel_count_error(wheels: int, robot: Robot, source: str, t: float) -> LogReadError:
    n = len(robot.wheels)
    return LogReadError(
        f"a wheel-state record has {wheels} wheels but the robot has {n}"
        f" ({', '.join(robot.wheel_names)}); pass the matching --robot",
        path=source,
        where=f"t={t:.6f}",
    )


def _missing_wheel_values(robot: Robot, steer: FloatArray, drive: FloatArray) -> list[str]:
    """A warning for each wheel value that no wheel-state sample carries (it is taken as 0)."""
    warnings = []
    for i, wheel in enumerate(robot.wheel_names):
        for values, what in ((steer, "steering angle; 0 rad"), (drive, "drive speed; 0 rad/s")):
            if not np.isfinite(values[:, i]).any():
                name, taken = what.split("; ")
                warnings.append(
                    f"no wheel-state sample has a {name} for wheel '{wheel}'; taken as {taken}"
                )
    return warnings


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
    """Index of the latest sample at or before each tick, within :data:`STAMP_TOLERANCE`
    (-1 where there is none)."""
    return np.searchsorted(times, ticks + STAMP_TOLERANCE, side="right") - 1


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
    start_ns: int | None = None,
    on_ticks: Callable[[TicksDone], None] | None = None,
) -> ReplayResult:
    """Replay a log through the limited and the unlimited pipeline.

    The stages, each a function of this module: :func:`collect_samples`, :func:`tick_grid`,
    :func:`hold_commands` and :func:`hold_states` (sampling onto the grid), :func:`run_ticks`
    (the per-tick loop), :func:`assemble_trace` (columns, paths).

    Args:
        samples: a reader's :meth:`~wmr_limit.io.base.LogReader.samples`, or collected ones;
            times in s on the log's clock.
        robot: the robot (its period unless ``options.period`` is set).
        options: replay options.
        source: the log's name, for messages.
        progress: called as ``progress(done, total)`` every few thousand ticks.
        start_ns: log time, ns, of the log's first message (the reader's
            :attr:`~wmr_limit.io.base.LogReader.start_ns`), ``t = 0`` of the result; None:
            the earliest sample's time.
        on_ticks: told of the finished ticks every block of the loop
            (:class:`TicksDone`), in tick order, all of them by the time this returns.

    Raises:
        LogReadError: no commands, no wheel states in ``log`` mode, absurd timestamps.
    """
    options = options if options is not None else ReplayOptions()
    options.validate()
    if options.period is not None:
        robot = dataclasses.replace(robot, period=options.period)
    data = (
        samples
        if isinstance(samples, CollectedSamples)
        else collect_samples(samples, robot, source)
    )
    del samples  # only ``data`` holds them, until they are on the grid
    _require_samples(data, options, source)
    if start_ns is None:
        origin = _earliest(data)
        start_ns = round(origin * _NANOSECONDS)
    else:
        origin = start_ns / _NANOSECONDS
    data = _shifted(data, origin)
    grid = tick_grid(data.command_times, robot.period, source, wheels=len(robot.wheels))
    ticks = grid.times
    desired, stale = hold_commands(data, ticks, options.command_timeout)
    measured = hold_states(data, ticks, options.state_timeout)
    sample_warnings = data.warnings
    del data
    record = run_ticks(
        robot,
        options,
        desired,
        measured.initial() if measured is not None else WheelState.at_rest(len(robot.wheels)),
        measured if options.state_source == "log" else None,
        progress,
        on_block=_ticks_done(on_ticks, ticks, len(robot.wheels)) if on_ticks is not None else None,
    )
    trace = assemble_trace(robot, ticks, desired, measured, record)
    counts = ReplayCounts(
        stale_command_ticks=int(np.count_nonzero(stale)),
        state_gap_ticks=measured.gap_ticks if measured is not None else ticks.size,
        servo_saturated_ticks_limited=record.saturated_limited,
        servo_saturated_ticks_unlimited=record.saturated_unlimited,
        cases={case: record.cases.count(case) for case in sorted(set(record.cases))},
        flags=dict(sorted(record.flags.items())),
    )
    warnings = [*sample_warnings, *_count_warnings(counts, options)]
    return ReplayResult(robot, options, robot.period, start_ns, grid.first, trace, counts, warnings)


def _ticks_done(
    on_ticks: Callable[[TicksDone], None], times: FloatArray, wheels: int
) -> Callable[[LoopRecord, int], None]:
    """The loop's ``on_block``: each newly packed range of ticks as a :class:`TicksDone`."""
    done_before = 0

    def on_block(record: LoopRecord, done: int) -> None:
        nonlocal done_before
        start, done_before = done_before, done
        series = record.series

        def view(values: FloatArray, width: int = 1) -> FloatArray:
            values = values[start * width : done * width]  # a view
            if width > 1:
                values = values.reshape(-1, width)
            values.flags.writeable = False
            return values

        on_ticks(
            TicksDone(
                start=start,
                stop=done,
                total=times.size,
                t=view(times),
                feasible=np.array(record.feasible[start:done], dtype=np.bool_),
                modified=np.array(record.modified[start:done], dtype=np.bool_),
                case=record.cases[start:done],
                icr_distance=view(series["distance"]),
                violation=view(series["violation"]),
                limiter_us=view(series["limiter_us"]),
                steer_lo=view(series["steer_lo"], wheels),
                steer_hi=view(series["steer_hi"], wheels),
                steer_set=view(series["steer_set"], wheels),
                vx_opt=view(series["vx"]),
                vy_opt=view(series["vy"]),
                omega_opt=view(series["omega"]),
            )
        )

    return on_block


def _require_samples(data: CollectedSamples, options: ReplayOptions, source: str) -> None:
    if data.command_times.size == 0:
        raise LogReadError(
            "no desired commands found; check the command topic (`cmd_topic`) or the vx, vy,"
            " omega columns",
            path=source,
        )
    if options.state_source == "log" and data.state_times.size == 0:
        raise LogReadError(
            "`state_source` log needs measured wheel states, and this log has none; use"
            " `state_source` sim"
            " or check the state topic (`state_topic`)",
            path=source,
        )


def _earliest(data: CollectedSamples) -> float:
    """s, the earliest sample's time (commands are required; states are optional)."""
    first = float(data.command_times[0])
    return min(first, float(data.state_times[0])) if data.state_times.size else first


def _shifted(data: CollectedSamples, origin: float) -> CollectedSamples:
    """The samples with their times as seconds since ``origin`` (s on their clock)."""
    if origin == 0.0:
        return data
    return dataclasses.replace(
        data, command_times=data.command_times - origin, state_times=data.state_times - origin
    )


class TickGrid(NamedTuple):
    """The replay's ticks: ``times[i] = (first + i) T``, s on the samples' clock."""

    first: int
    times: FloatArray


def tick_grid(
    command_times: FloatArray,
    period: float,
    source: str,
    *,
    wheels: int = 4,
    memory: int | None = None,
) -> TickGrid:
    """The ticks on the grid ``k T`` of the samples' clock (s), from the first grid point at
    or after the first command to the last at or before the last command (each within
    :data:`STAMP_TOLERANCE`).

    Args:
        command_times: the commands' times, sorted, s.
        period: the control period T, s.
        source: the log's name, for messages.
        wheels: the robot's wheel count (the memory a tick needs grows with it).
        memory: bytes the replay may use (None: :func:`machine_memory`).

    Raises:
        LogReadError: the commands span more than :data:`MAX_TICKS` ticks, or pause for more
            than :data:`MAX_COMMAND_GAP` (a timestamp is taken to be wrong); or the replay
            would need more memory than there is (:func:`replay_memory`), refused before any
            work with the figures and the fix.
    """
    t0 = float(command_times[0])
    span = float(command_times[-1]) - t0
    count = math.floor(span / period + 1e-9) + 1
    if count > MAX_TICKS:
        raise LogReadError(
            f"commands span {span:.3g} s ({count} ticks of {period} s), from t={t0:.6f} to"
            f" t={float(command_times[-1]):.6f}; a timestamp is probably wrong",
            path=source,
        )
    budget = machine_memory() if memory is None else memory
    need = replay_memory(count, wheels)
    if budget is not None and need > budget:
        raise LogReadError(
            f"commands span {span:.3g} s: {count} ticks of {period:g} s would need about"
            f" {_gigabytes(need)} of memory, more than the {_gigabytes(budget)} this process may"
            " use; replay with a longer `period` (it sets the tick count), or split the log",
            path=source,
        )
    if command_times.size > 1:
        gaps = np.diff(command_times)
        worst = int(np.argmax(gaps))
        if gaps[worst] > MAX_COMMAND_GAP:
            raise LogReadError(
                f"the commands jump by {gaps[worst]:.3g} s after t={command_times[worst]:.6f}"
                f" (more than {MAX_COMMAND_GAP:.0f} s without a command); a timestamp is"
                " probably wrong, or split the log there",
                path=source,
            )
    slack = STAMP_TOLERANCE / period
    first_tick = math.ceil(t0 / period - slack)
    count = max(math.floor(float(command_times[-1]) / period + slack) - first_tick + 1, 1)
    steps = np.arange(first_tick, first_tick + count, dtype=np.float64)
    return TickGrid(first_tick, steps * period)


_BYTES_PER_TICK = 500
_BYTES_PER_WHEEL_TICK = 250
"""The peak memory of a replay and the writing of its run folder, per tick, measured (the
growth of peak RSS over the imports, 20 minutes at 100 Hz, 118,896 ticks, 2026-12-24, issue
14's memory work): 1,196 B with 4 wheels in sim mode, 1,255 B in log mode, 1,758 / 2,210 B
with 8 wheels; 500 + 250 a wheel is 10-20 % above each (before that work: 2.9-4.7 kB)."""


def replay_memory(ticks: int, wheels: int) -> int:
    """Bytes a replay of ``ticks`` ticks of a ``wheels``-wheel robot needs at its peak, the
    writing of its run folder included (an estimate on the safe side)."""
    return ticks * (_BYTES_PER_TICK + _BYTES_PER_WHEEL_TICK * wheels)


def machine_memory() -> int | None:
    """Bytes this process may use: the machine's physical memory, or less under an
    address-space limit (``ulimit -v``) or a cgroup v2 memory limit (a container); None
    where none of these can be told."""
    limits: list[int] = []
    with contextlib.suppress(AttributeError, ValueError, OSError):
        limits.append(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    if sys.platform != "win32":
        import resource

        for which in (resource.RLIMIT_AS, resource.RLIMIT_DATA):
            soft, _ = resource.getrlimit(which)
            if soft != resource.RLIM_INFINITY and soft > 0:
                limits.append(soft)
    limits += _cgroup_memory_limit()
    positive = [limit for limit in limits if limit > 0]
    return min(positive) if positive else None


def _cgroup_memory_limit() -> list[int]:
    """The memory.max of this process's cgroup (v2), if one is set."""
    try:
        lines = Path("/proc/self/cgroup").read_text(encoding="utf-8").splitlines()
        group = next((line[3:] for line in lines if line.startswith("0::")), None)
        if group is None:
            return []
        text = (Path("/sys/fs/cgroup") / group.lstrip("/") / "memory.max").read_text()
    except (OSError, ValueError):
        return []
    value = text.strip()
    return [int(value)] if value.isdigit() else []


def _gigabytes(count: int) -> str:
    return f"{count / 1e9:.1f} GB" if count >= 1e8 else f"{count / 1e6:.1f} MB"


def hold_commands(
    data: CollectedSamples, ticks: FloatArray, timeout: float
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """The desired command at every tick by zero-order hold, and which ticks were stale.

    A tick with no command at or before it, or only one older than ``timeout`` s, gets
    the zero command (as ROS controllers stop on a silent command topic).
    """
    index = _hold(data.command_times, ticks)
    age = ticks - data.command_times[np.maximum(index, 0)]
    stale = (index < 0) | (age > timeout + 1e-9)
    desired = data.commands[np.maximum(index, 0)].copy()
    desired[stale] = 0.0
    return desired, stale


def hold_states(data: CollectedSamples, ticks: FloatArray, timeout: float) -> MeasuredStates | None:
    """The measured wheel states at every tick by zero-order hold (None: the log has none).

    A wheel's missing value in a message is filled by its last known one; ticks with no
    state newer than ``timeout`` s are counted as gaps (the last known state is used).
    """
    if data.state_times.size == 0:
        return None
    steer_filled = _forward_fill(data.steer)
    drive_filled = _forward_fill(data.drive)
    index = _hold(data.state_times, ticks)
    age = ticks - data.state_times[np.maximum(index, 0)]
    gaps = int(np.count_nonzero((index < 0) | (age > timeout + 1e-9)))
    return MeasuredStates(
        steer_filled[np.maximum(index, 0)], drive_filled[np.maximum(index, 0)], gaps
    )


def _wheel_states(steer: FloatArray, rates: FloatArray, drive: FloatArray) -> list[WheelState]:
    """The limiter's input in ``log`` mode, one per row: measured angles (rad), steering
    rates (rad/s, Eq. 10) and drive speeds (rad/s)."""
    return [
        WheelState(tuple(a), tuple(r), tuple(d))
        for a, r, d in zip(steer.tolist(), rates.tolist(), drive.tolist(), strict=True)
    ]


_LOOP_BLOCK = 2048
"""Ticks handed to the loop at a time, as Python objects (its rows, poses and wheel states,
and its buffered values: at most 10 MB a block of a four-wheel robot)."""


def _loop_blocks(
    desired: FloatArray,
    path: tuple[FloatArray, FloatArray, FloatArray] | None,
    states: tuple[MeasuredStates, FloatArray] | None,
) -> Iterator[LoopBlock]:
    """The loop's inputs :data:`_LOOP_BLOCK` ticks at a time: the desired rows, the wheel
    states the limiter sees (``states``: the measured ones and their rates; None: its own
    servo's) and the desired path's poses (None: no pilot)."""
    for start in range(0, desired.shape[0], _LOOP_BLOCK):
        part = slice(start, start + _LOOP_BLOCK)
        poses = (
            list(map(make_pose, zip(*(a[part].tolist() for a in path), strict=True)))
            if path is not None
            else None
        )
        wheel_states = (
            _wheel_states(states[0].steer[part], states[1][part], states[0].drive[part])
            if states is not None
            else None
        )
        yield desired[part].tolist(), wheel_states, poses


def unlimited_record(
    robot: Robot,
    servo_config: ServoConfig,
    desired: FloatArray,
    initial: WheelState,
    piloted: bool,
) -> LoopRecord:
    """The unlimited pipeline of :func:`run_ticks` alone (:func:`wmr_limit.ticks.run_unlimited`):
    the same values of :data:`~wmr_limit.ticks.UNLIMITED_SERIES`, which
    :mod:`wmr_limit._unlimited`'s helper computes with this on another core."""
    path = integrate_path(desired, robot.period) if piloted else None
    return run_unlimited(
        robot, servo_config, _loop_blocks(desired, path, None), desired.shape[0], initial
    )


def run_ticks(
    robot: Robot,
    options: ReplayOptions,
    desired: FloatArray,
    initial: WheelState,
    log_states: MeasuredStates | None,
    progress: ProgressCallback | None = None,
    *,
    on_block: Callable[[LoopRecord, int], None] | None = None,
) -> TickRecord:
    """The per-tick loop: both pipelines, tick by tick (the replay's hot path).

    Limited: the command -> limiter (seeing ``log_states`` in ``log`` mode, the measured
    states with rates by Eq. 10, else the limited servo's state) -> servo.  Unlimited: the
    command -> inverse kinematics (branch nearest the previous set values, Eq. 8) -> servo.
    Both servos start at ``initial``.  The command is ``desired[k]`` (``pilot="none"``), or
    each pipeline's pilot command (``pilot="track"``): ``desired[k]`` as feedforward and
    feedback on that pipeline's pose (its servo odometry, :class:`~wmr_limit.pilot.Odometer`)
    against the desired path (:func:`integrate_path` of ``desired``).

    The loop itself is :func:`wmr_limit.ticks.run_loop`, part of the compiled kernel
    (:mod:`wmr_limit.kernel`); this hands it its inputs :data:`_LOOP_BLOCK` ticks at a time
    and packs its record into arrays; ``on_block`` is the loop's (told of each packed block).
    On a long replay with a second CPU free (a third, with ``on_block``), the unlimited
    pipeline runs meanwhile in a helper process (:mod:`wmr_limit._unlimited`; the same
    values, else computed here); ``on_block`` then finds that pipeline's series unfilled, so
    it must read only the limited pipeline's (as :class:`TicksDone` does).
    """
    count = desired.shape[0]
    n = len(robot.wheels)
    limiter = make_limiter(
        options.method, robot, options=options.limiter, axis_limits=options.axis_limits
    )
    piloted = options.pilot == PilotMode.TRACK
    path = integrate_path(desired, robot.period) if piloted else None
    rates = log_states.rates(robot.period) if log_states is not None else None
    states = (log_states, rates) if log_states is not None and rates is not None else None
    # Beside a writer fed while the loop runs (on_block) only on a third CPU: the writer's
    # helper has the second.  The writer is told of the limited series only (TicksDone), so
    # that the unlimited ones come after the loop changes nothing for it.
    helper = (
        _unlimited.Helper.start(robot, options.servo, desired, initial, piloted)
        if _unlimited.pays(count, beside_writer=on_block is not None)
        else None
    )
    with helper if helper is not None else contextlib.nullcontext():
        started = time.monotonic()
        loop = run_loop(
            robot,
            limiter.step,
            options.servo,
            _loop_blocks(desired, path, states),
            count,
            initial,
            progress,
            on_block,
            unlimited=helper is None,
        )
        if helper is not None:
            saturated = helper.take(loop, _unlimited.patience(time.monotonic() - started))
            if saturated is None:  # (computed here: the same values)
                helper.close()  # (not left to compete for the CPU meanwhile)
                alone = run_unlimited(
                    robot, options.servo, _loop_blocks(desired, path, None), count, initial
                )
                for name in UNLIMITED_SERIES:
                    loop.series[name] = alone.series[name]
                saturated = alone.saturated_unlimited
            loop.saturated_unlimited = saturated
    out = loop.series

    def scalar(name: str) -> FloatArray:
        return out[name]

    def wheels(name: str) -> FloatArray:
        return out[name].reshape(count, n)

    def triples(name: str) -> FloatArray | None:
        if not piloted:
            return None
        return out[name].reshape(count, 3)

    return TickRecord(
        command=np.column_stack([scalar("vx"), scalar("vy"), scalar("omega")]),
        distance=scalar("distance"),
        violation=scalar("violation"),
        limiter_us=scalar("limiter_us"),
        feasible=np.array(loop.feasible, dtype=np.bool_),
        modified=np.array(loop.modified, dtype=np.bool_),
        cases=loop.cases,
        flags=loop.flags,
        **{name: wheels(name) for name in LOOP_WHEEL_SERIES},
        saturated_limited=loop.saturated_limited,
        saturated_unlimited=loop.saturated_unlimited,
        pilot=triples("pilot"),
        pilot_unl=triples("pilot_unl"),
        pose=triples("pose"),
        pose_unl=triples("pose_unl"),
    )


def assemble_trace(
    robot: Robot,
    times: FloatArray,
    desired: FloatArray,
    measured: MeasuredStates | None,
    record: TickRecord,
) -> Trace:
    """The trace from the loop's record: drive speeds in rad/s, odometry, the three paths.

    Args:
        times: s since the log's first message, one per tick.
        desired: (ticks, 3) the log's (desired) commands.
        measured: the log's states on the grid, or None.
        record: what :func:`run_ticks` produced.

    The limited and unlimited paths are the poses the pilot saw when the replay was
    piloted, else :func:`integrate_path` of each pipeline's servo odometry.
    """
    radii = np.array([w.radius for w in robot.wheels])
    twist_lim, slip_lim = odometry(robot, record.steer, record.speed)
    twist_unl, slip_unl = odometry(robot, record.steer_unl, record.speed_unl)
    if record.pose is not None and record.pose_unl is not None:
        x, y, yaw = (record.pose[:, i].copy() for i in range(3))
        x_unl, y_unl, yaw_unl = (record.pose_unl[:, i].copy() for i in range(3))
    else:
        x, y, yaw = integrate_path(twist_lim, robot.period)
        x_unl, y_unl, yaw_unl = integrate_path(twist_unl, robot.period)
    x_des, y_des, yaw_des = integrate_path(desired, robot.period)

    def part(values: FloatArray | None, i: int) -> FloatArray | None:
        return None if values is None else values[:, i].copy()

    return Trace(
        wheel_names=robot.wheel_names,
        t=times,
        vx_des=desired[:, 0].copy(),
        vy_des=desired[:, 1].copy(),
        omega_des=desired[:, 2].copy(),
        vx_opt=record.command[:, 0].copy(),
        vy_opt=record.command[:, 1].copy(),
        omega_opt=record.command[:, 2].copy(),
        vx_pilot=part(record.pilot, 0),
        vy_pilot=part(record.pilot, 1),
        omega_pilot=part(record.pilot, 2),
        vx_pilot_unl=part(record.pilot_unl, 0),
        vy_pilot_unl=part(record.pilot_unl, 1),
        omega_pilot_unl=part(record.pilot_unl, 2),
        feasible=record.feasible,
        modified=record.modified,
        case=np.array(record.cases, dtype=object),
        steer_des=record.steer_des,
        steer_set=record.steer_set,
        steer_lo=record.steer_lo,
        steer_hi=record.steer_hi,
        steer=record.steer,
        steer_rate=record.steer_rate,
        steer_accel=record.steer_accel,
        drive_set=record.drive_set,
        drive=record.speed / radii,
        steer_unl=record.steer_unl,
        steer_rate_unl=record.steer_rate_unl,
        steer_accel_unl=record.steer_accel_unl,
        drive_unl=record.speed_unl / radii,
        steer_meas=measured.steer if measured is not None else None,
        drive_meas=measured.drive if measured is not None else None,
        x=x,
        y=y,
        yaw=yaw,
        x_des=x_des,
        y_des=y_des,
        yaw_des=yaw_des,
        x_unl=x_unl,
        y_unl=y_unl,
        yaw_unl=yaw_unl,
        slip=slip_lim,
        slip_unl=slip_unl,
        limiter_us=record.limiter_us,
        icr_distance=record.distance,
        violation=record.violation,
    )


def _count_warnings(counts: ReplayCounts, options: ReplayOptions) -> list[str]:
    warnings = []
    if counts.stale_command_ticks:
        warnings.append(
            f"{counts.stale_command_ticks} ticks had no command newer than"
            f" {options.command_timeout} s; the command was taken as zero"
        )
    if options.state_source == "log" and counts.state_gap_ticks:
        warnings.append(
            f"{counts.state_gap_ticks} ticks had no wheel state newer than"
            f" {options.state_timeout} s; the last known state was used"
        )
    return warnings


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
