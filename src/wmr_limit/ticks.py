"""The replay's per-tick loop: both pipelines, one tick at a time (the hot path).

This module is part of the compiled kernel (see :mod:`wmr_limit.kernel`): with the core
modules it is compiled by mypyc at install time, and the same source runs as plain Python
under ``WMR_LIMIT_PURE_PYTHON=1`` or where no C compiler was found.  Both give the same bits.
It knows nothing of logs, grids or files: :func:`wmr_limit.replay.run_ticks` prepares its
inputs and turns its :class:`LoopRecord` into the replay's record.
"""

from __future__ import annotations

import struct
import time
from collections.abc import Callable, Iterable, Sequence
from typing import cast

import numpy as np
import numpy.typing as npt

from wmr_limit.kinematics import Twist, WheelGeometry, make_twist
from wmr_limit.limiter import StepResult, WheelState
from wmr_limit.pilot import Odometer, PilotLaw, Pose
from wmr_limit.robot import Robot
from wmr_limit.servo import Servo, ServoConfig

__all__ = [
    "LOOP_SCALAR_SERIES",
    "LOOP_SERIES",
    "LOOP_WHEEL_SERIES",
    "UNLIMITED_SERIES",
    "LoopBlock",
    "LoopRecord",
    "UnlimitedPipeline",
    "run_loop",
    "run_unlimited",
]

#: The per-wheel series of a :class:`LoopRecord`, ``ticks x wheels`` values each.
LOOP_WHEEL_SERIES = (
    "steer_des", "steer_set", "steer_lo", "steer_hi", "steer", "steer_rate", "steer_accel",
    "drive_set", "speed", "steer_unl", "steer_rate_unl", "steer_accel_unl", "speed_unl",
)  # fmt: skip
#: Every float series of a :class:`LoopRecord`, the per-tick scalars first.
#: The per-tick scalar series of a :class:`LoopRecord`, ``ticks`` values each.
LOOP_SCALAR_SERIES = ("vx", "vy", "omega", "distance", "violation", "limiter_us")
LOOP_SERIES = (*LOOP_SCALAR_SERIES, *LOOP_WHEEL_SERIES)
#: The pilot's series (``ticks x 3`` each), filled only in a piloted loop.
PILOT_SERIES = ("pilot", "pilot_unl", "pose", "pose_unl")
#: The series of the unlimited pipeline (:class:`UnlimitedPipeline`), which needs nothing of
#: the limited one: :func:`run_unlimited` computes them alone (on another core, issue 14).
UNLIMITED_SERIES = (
    "steer_des", "steer_unl", "steer_rate_unl", "steer_accel_unl", "speed_unl",
    "pilot_unl", "pose_unl",
)  # fmt: skip


#: One block of :func:`run_loop`'s ticks: the desired rows, the limiter's wheel states (or
#: None) and the desired path (or None), one entry a tick each.
LoopBlock = tuple[Sequence[Sequence[float]], Sequence[WheelState] | None, Sequence[Pose] | None]


class LoopRecord:
    """What :func:`run_loop` produced: float series and the per-tick labels.

    ``series`` maps each name of :data:`LOOP_SERIES` (and :data:`PILOT_SERIES`) to its
    values in tick order (per wheel: tick-major), ``ticks x width`` doubles; a pilot's
    series are empty when the loop ran without one.
    """

    __slots__ = (
        "cases",
        "feasible",
        "filled",
        "flags",
        "modified",
        "saturated_limited",
        "saturated_unlimited",
        "series",
        "widths",
    )

    def __init__(self, count: int, wheels: int) -> None:
        self.widths: dict[str, int] = dict.fromkeys(LOOP_SCALAR_SERIES, 1)
        self.widths.update({name: wheels for name in LOOP_WHEEL_SERIES})
        self.widths.update({name: 3 for name in PILOT_SERIES})
        # Allocated whole once (pages a series never writes, a pilot's without one, cost
        # no memory) and filled block by block: no growing, no copies.
        self.series: dict[str, npt.NDArray[np.float64]] = {
            name: np.empty(count * width, dtype=np.float64) for name, width in self.widths.items()
        }
        self.filled: dict[str, int] = dict.fromkeys(self.widths, 0)
        self.feasible: list[bool] = []
        self.modified: list[bool] = []
        self.cases: list[str] = []
        self.flags: dict[str, int] = {}
        self.saturated_limited = 0
        self.saturated_unlimited = 0

    def put(self, name: str, values: list[float]) -> None:
        """Write ``values`` after the values already in series ``name``."""
        start = self.filled[name]
        count = len(values)
        # Packed as native doubles straight into the array's memory: 8 ns a float, where
        # np.fromiter takes 11-20 and assigning the list 17 (numpy converts each float
        # through its generic scalar path).
        struct.pack_into(f"{count}d", self.series[name].data, 8 * start, *values)
        self.filled[name] = start + count

    def close(self, count: int, names: Iterable[str] | None = None) -> None:
        """Check that each series of ``names`` (None: all) holds ``count`` ticks (a pilot's:
        all or none)."""
        for name in self.widths if names is None else names:
            width = self.widths[name]
            filled = self.filled[name]
            if filled == 0 and name in PILOT_SERIES:
                self.series[name] = self.series[name][:0]
            elif filled != count * width:
                raise ValueError(
                    f"series {name!r} holds {filled} values, not {count * width}: give every"
                    " block a reference path, or none"
                )


_Put = Callable[[Iterable[float]], None]
"""A series list's bound ``extend``."""


class UnlimitedPipeline:
    """The unlimited pipeline, one tick at a time: the command (or its pilot's, on this
    pipeline's own odometry) -> inverse kinematics (the branch nearest the previous set
    values, Eq. 8) -> servo; its values appended to the lists of :data:`UNLIMITED_SERIES`
    in ``out``.  It reads nothing of the limited pipeline."""

    def __init__(
        self,
        robot: Robot,
        servo_config: ServoConfig,
        initial: WheelState,
        out: dict[str, list[float]],
    ) -> None:
        self.servo = Servo(robot, servo_config, initial)
        self.geometry = WheelGeometry(robot)
        self.odometer = Odometer(robot)
        self.pilot_law = PilotLaw(robot.pilot)
        self.reference_des: tuple[float, ...] = tuple(initial.steer)
        self.saturated = 0
        # Each list's bound extend: compiled, ``a_list.extend(...)`` is CPython's
        # PyList_SetSlice before 3.13, slower than the method's own path for a list or tuple
        # (callgrind_loop.py: 81,370 -> 79,322 instructions a piloted tick, Python 3.11).
        self.put_steer_des: _Put = out["steer_des"].extend
        self.put_steer: _Put = out["steer_unl"].extend
        self.put_steer_rate: _Put = out["steer_rate_unl"].extend
        self.put_steer_accel: _Put = out["steer_accel_unl"].extend
        self.put_speed: _Put = out["speed_unl"].extend
        self.put_pilot: _Put = out["pilot_unl"].extend
        self.put_pose: _Put = out["pose_unl"].extend

    def tick(self, command: Twist, reference: Pose | None) -> None:
        """One tick of ``command`` (the log's), piloted towards ``reference`` when given."""
        servo = self.servo
        if reference is not None:
            odometer = self.odometer
            x, y, yaw = odometer.x, odometer.y, odometer.yaw
            command = self.pilot_law.command_at(reference, command, x, y, yaw)
            self.put_pilot(command)
            self.put_pose((x, y, yaw))
        steer_des, speed_des = self.geometry.inverse_kinematics(command, self.reference_des)
        self.reference_des = steer_des
        servo.advance(steer_des, speed_des)
        self.saturated += servo.any_saturated
        if reference is not None:
            self.odometer.move(servo.steer, servo.speed)
        self.put_steer_des(steer_des)
        self.put_steer(servo.steer)
        self.put_steer_rate(servo.steer_rate)
        self.put_steer_accel(servo.steer_accel)
        self.put_speed(servo.speed)


def run_loop(
    robot: Robot,
    step: Callable[[Twist, WheelState], StepResult],
    servo_config: ServoConfig,
    blocks: Iterable[LoopBlock],
    count: int,
    initial: WheelState,
    progress: Callable[[int, int], None] | None = None,
    on_block: Callable[[LoopRecord, int], None] | None = None,
    unlimited: bool = True,
) -> LoopRecord:
    """Both pipelines over ``count`` ticks (the limited one only, with ``unlimited`` False),
    given a block of ticks at a time.

    Each block is ``(desired_rows, log_states, reference_path)``: the ticks' commands (rows
    of vx m/s, vy m/s, omega rad/s), the wheel states the limiter sees (None: the limited
    servo's own), and the desired path (one pose per tick; None: no pilot).  A block's
    values are packed into the record's series at its end, so a block's Python objects are
    all the loop holds at once (an hour's rows, poses and states as objects are 100 MB in
    ``sim`` mode, 330 MB in ``log`` mode).  The blocks' lengths add up to ``count``.

    Limited: the command -> ``step`` (a limiter's, seeing ``log_states[k]`` when given,
    else the limited servo's state) -> servo.  Unlimited: :class:`UnlimitedPipeline`; with
    ``unlimited`` False its series (:data:`UNLIMITED_SERIES`) are left unfilled and
    unchecked, for :func:`run_unlimited` to give.  Both servos start at ``initial``.  With
    ``reference_path`` each pipeline's command is its pilot's
    (:func:`~wmr_limit.pilot.pilot_command`, as :class:`~wmr_limit.pilot.PilotLaw`) on its
    own odometry; without it the command is the row itself.  ``limiter_us`` is the wall
    time of each ``step`` call (us).  ``on_block(record, done)``, when given, is called
    after each block is packed: the record's series hold their first ``done`` ticks, and
    those values do not change after (a writer may take them while the loop goes on).

    Raises:
        ValueError: the blocks hold more or fewer than ``count`` ticks.
    """
    record = LoopRecord(count, len(robot.wheels))
    # Each tick's values go to plain lists first (appending a float object is a pointer
    # copy; ``array.append`` parses each value anew, an eighth of a compiled tick), and into
    # the packed series at the end of each block.
    out: dict[str, list[float]] = {name: [] for name in record.series}
    servo_lim = Servo(robot, servo_config, initial)
    pipeline_unl = UnlimitedPipeline(robot, servo_config, initial, out) if unlimited else None
    put_vx, put_vy, put_omega = out["vx"].append, out["vy"].append, out["omega"].append
    put_distance, put_violation = out["distance"].append, out["violation"].append
    put_us = out["limiter_us"].append
    put_set = out["steer_set"].extend
    # Given lists of objects (the window bounds as the result holds them): compiled, a
    # comprehension over the bounds as typed (tuples of five floats) unboxes all five of each
    # wheel and boxes the one it keeps anew.
    put_lo = cast(Callable[[Iterable[object]], None], out["steer_lo"].extend)
    put_hi = cast(Callable[[Iterable[object]], None], out["steer_hi"].extend)
    put_steer, put_rate = out["steer"].extend, out["steer_rate"].extend
    put_accel, put_drive_set = out["steer_accel"].extend, out["drive_set"].extend
    put_speed = out["speed"].extend
    put_pilot, put_pose = out["pilot"].extend, out["pose"].extend
    feasible, modified, cases, flags_seen = (
        record.feasible,
        record.modified,
        record.cases,
        record.flags,
    )
    saturated_lim = 0
    perf = time.perf_counter_ns
    report_every = 5000
    sim_state = servo_lim.state
    pilot_law = PilotLaw(robot.pilot)
    odometer_lim = Odometer(robot)
    k = 0
    for desired_rows, log_states, reference_path in blocks:
        for i in range(len(desired_rows)):
            row = desired_rows[i]
            command = make_twist((row[0], row[1], row[2]))
            reference = reference_path[i] if reference_path is not None else None
            if pipeline_unl is not None:
                pipeline_unl.tick(command, reference)
            if reference is not None:
                x, y, yaw = odometer_lim.x, odometer_lim.y, odometer_lim.yaw
                command = pilot_law.command_at(reference, command, x, y, yaw)
                put_pilot(command)
                put_pose((x, y, yaw))
            # Limited pipeline.
            state = log_states[i] if log_states is not None else sim_state
            started = perf()
            result = step(command, state)
            elapsed = perf() - started
            if log_states is None:
                sim_state = servo_lim.step(result.steer_set, result.wheel_speed_set)
            else:
                servo_lim.advance(result.steer_set, result.wheel_speed_set)
            saturated_lim += servo_lim.any_saturated
            if reference is not None:
                odometer_lim.move(servo_lim.steer, servo_lim.speed)
            # Record.
            opt = result.command
            put_vx(opt.vx)
            put_vy(opt.vy)
            put_omega(opt.omega)
            put_distance(result.distance)
            put_violation(result.violation)
            put_us(elapsed / 1000.0)
            feasible.append(result.feasible)
            modified.append(result.modified)
            cases.append(result.case)
            for flag in result.flags:
                flags_seen[flag] = flags_seen.get(flag, 0) + 1
            put_set(result.steer_set)
            bounds: tuple[tuple[object, ...], ...] = result.window_bounds
            put_lo([b[0] for b in bounds])
            put_hi([b[1] for b in bounds])
            put_steer(servo_lim.steer)
            put_rate(servo_lim.steer_rate)
            put_accel(servo_lim.steer_accel)
            put_drive_set(result.drive_set)
            put_speed(servo_lim.speed)
            if progress is not None and k % report_every == 0:
                progress(k, count)
            k += 1
        if k > count:
            break
        _pack(out, record)
        if on_block is not None:
            on_block(record, k)
    if k != count:
        raise ValueError(f"the blocks hold {k} ticks, not {count}")
    record.close(count, None if unlimited else _limited_series(record))
    if progress is not None:
        progress(count, count)
    record.saturated_limited = saturated_lim
    if pipeline_unl is not None:
        record.saturated_unlimited = pipeline_unl.saturated
    return record


def run_unlimited(
    robot: Robot,
    servo_config: ServoConfig,
    blocks: Iterable[LoopBlock],
    count: int,
    initial: WheelState,
) -> LoopRecord:
    """The unlimited pipeline alone over ``count`` ticks: the values of
    :data:`UNLIMITED_SERIES` and ``saturated_unlimited`` that :func:`run_loop` gives for the
    same arguments, bit for bit (the blocks' states are not read).  The other series are
    left unfilled.

    Raises:
        ValueError: the blocks hold more or fewer than ``count`` ticks.
    """
    record = LoopRecord(count, len(robot.wheels))
    out: dict[str, list[float]] = {name: [] for name in UNLIMITED_SERIES}
    pipeline = UnlimitedPipeline(robot, servo_config, initial, out)
    k = 0
    for desired_rows, _states, reference_path in blocks:
        for i in range(len(desired_rows)):
            row = desired_rows[i]
            command = make_twist((row[0], row[1], row[2]))
            pipeline.tick(command, reference_path[i] if reference_path is not None else None)
            k += 1
        if k > count:
            break
        _pack(out, record)
    if k != count:
        raise ValueError(f"the blocks hold {k} ticks, not {count}")
    record.close(count, UNLIMITED_SERIES)
    record.saturated_unlimited = pipeline.saturated
    return record


def _limited_series(record: LoopRecord) -> list[str]:
    return [name for name in record.widths if name not in UNLIMITED_SERIES]


def _pack(buffers: dict[str, list[float]], record: LoopRecord) -> None:
    """Move every buffered value to the end of its series in ``record`` (the same doubles)."""
    for name, values in buffers.items():
        if values:
            record.put(name, values)
            values.clear()
