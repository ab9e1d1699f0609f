"""The replay's per-tick loop: both pipelines, one tick at a time (the hot path).

This module is part of the compiled kernel (see :mod:`wmr_limit.kernel`): with the core
modules it is compiled by mypyc at install time, and the same source runs as plain Python
under ``WMR_LIMIT_PURE_PYTHON=1`` or where no C compiler was found.  Both give the same bits.
It knows nothing of logs, grids or files: :func:`wmr_limit.replay.run_ticks` prepares its
inputs and turns its :class:`LoopRecord` into the replay's record.
"""

from __future__ import annotations

import time
from array import array
from collections.abc import Callable, Sequence
from typing import Final

import numpy as np

from wmr_limit.kinematics import Twist, inverse_kinematics
from wmr_limit.limiter import StepResult, WheelState
from wmr_limit.pilot import Odometer, Pose, pilot_command
from wmr_limit.robot import Robot
from wmr_limit.servo import Servo, ServoConfig

__all__ = ["LOOP_SERIES", "LOOP_WHEEL_SERIES", "LoopRecord", "run_loop"]

#: The per-wheel series of a :class:`LoopRecord`, ``ticks x wheels`` values each.
LOOP_WHEEL_SERIES = (
    "steer_des", "steer_set", "steer_lo", "steer_hi", "steer", "steer_rate", "steer_accel",
    "drive_set", "speed", "steer_unl", "steer_rate_unl", "steer_accel_unl", "speed_unl",
)  # fmt: skip
#: Every float series of a :class:`LoopRecord`, the per-tick scalars first.
LOOP_SERIES = ("vx", "vy", "omega", "distance", "violation", "limiter_us", *LOOP_WHEEL_SERIES)
#: The pilot's series (``ticks x 3`` each), filled only in a piloted loop.
PILOT_SERIES = ("pilot", "pilot_unl", "pose", "pose_unl")


class LoopRecord:
    """What :func:`run_loop` produced: packed float series and the per-tick labels.

    ``series`` maps each name of :data:`LOOP_SERIES` (and, piloted, :data:`PILOT_SERIES`) to
    its values in tick order (per wheel: tick-major).
    """

    __slots__ = (
        "cases",
        "feasible",
        "flags",
        "modified",
        "saturated_limited",
        "saturated_unlimited",
        "series",
    )

    def __init__(self) -> None:
        self.series: dict[str, array[float]] = {
            name: array("d") for name in (*LOOP_SERIES, *PILOT_SERIES)
        }
        self.feasible: list[bool] = []
        self.modified: list[bool] = []
        self.cases: list[str] = []
        self.flags: dict[str, int] = {}
        self.saturated_limited = 0
        self.saturated_unlimited = 0


def run_loop(
    robot: Robot,
    step: Callable[[Twist, WheelState], StepResult],
    servo_config: ServoConfig,
    desired_rows: Sequence[Sequence[float]],
    initial: WheelState,
    log_states: Sequence[WheelState] | None,
    reference_path: Sequence[Pose] | None,
    progress: Callable[[int, int], None] | None = None,
) -> LoopRecord:
    """Both pipelines over every tick of ``desired_rows`` (vx m/s, vy m/s, omega rad/s).

    Limited: the command -> ``step`` (a limiter's, seeing ``log_states[k]`` when given,
    else the limited servo's state) -> servo.  Unlimited: the command -> inverse kinematics
    (branch nearest the previous set values, Eq. 8) -> servo.  Both servos start at
    ``initial``.  With ``reference_path`` (the desired path, one pose per tick) each
    pipeline's command is its pilot's (:func:`~wmr_limit.pilot.pilot_command`) on its own
    odometry; without it the command is the row itself.  ``limiter_us`` is the wall time of
    each ``step`` call (us).
    """
    count = len(desired_rows)
    record = LoopRecord()
    # Each tick's values go to plain lists first (appending a float object is a pointer
    # copy; ``array.append`` parses each value anew, an eighth of a compiled tick), and into
    # the packed series every _BLOCK ticks.
    out: dict[str, list[float]] = {name: [] for name in record.series}
    servo_lim = Servo(robot, servo_config, initial)
    servo_unl = Servo(robot, servo_config, initial)
    put_vx, put_vy, put_omega = out["vx"].append, out["vy"].append, out["omega"].append
    put_distance, put_violation = out["distance"].append, out["violation"].append
    put_us = out["limiter_us"].append
    put_des, put_set = out["steer_des"].extend, out["steer_set"].extend
    put_lo, put_hi = out["steer_lo"].extend, out["steer_hi"].extend
    put_steer, put_rate = out["steer"].extend, out["steer_rate"].extend
    put_accel, put_drive_set = out["steer_accel"].extend, out["drive_set"].extend
    put_speed = out["speed"].extend
    put_unl, put_rate_unl = out["steer_unl"].extend, out["steer_rate_unl"].extend
    put_accel_unl, put_speed_unl = out["steer_accel_unl"].extend, out["speed_unl"].extend
    put_pilot, put_pilot_unl = out["pilot"].extend, out["pilot_unl"].extend
    put_pose, put_pose_unl = out["pose"].extend, out["pose_unl"].extend
    feasible, modified, cases, flags_seen = (
        record.feasible,
        record.modified,
        record.cases,
        record.flags,
    )
    saturated_lim = 0
    saturated_unl = 0
    reference_des: tuple[float, ...] = tuple(initial.steer)
    perf = time.perf_counter_ns
    report_every = 5000
    sim_state = servo_lim.state
    gains = robot.pilot
    odometer_lim, odometer_unl = Odometer(robot), Odometer(robot)
    for k in range(count):
        row = desired_rows[k]
        command = Twist(row[0], row[1], row[2])
        command_unl = command
        if reference_path is not None:
            reference = reference_path[k]
            pose, pose_unl = odometer_lim.pose, odometer_unl.pose
            command = pilot_command(reference, command, pose, gains)
            command_unl = pilot_command(reference, command_unl, pose_unl, gains)
            put_pilot(command)
            put_pilot_unl(command_unl)
            put_pose(pose)
            put_pose_unl(pose_unl)
        # Limited pipeline.
        state = log_states[k] if log_states is not None else sim_state
        started = perf()
        result = step(command, state)
        elapsed = perf() - started
        if log_states is None:
            sim_state = servo_lim.step(result.steer_set, result.wheel_speed_set)
        else:
            servo_lim.advance(result.steer_set, result.wheel_speed_set)
        saturated_lim += any(servo_lim.saturated)
        # Unlimited pipeline.
        steer_des, speed_des = inverse_kinematics(robot, command_unl, reference_des)
        reference_des = steer_des
        servo_unl.advance(steer_des, speed_des)
        saturated_unl += any(servo_unl.saturated)
        if reference_path is not None:
            odometer_lim.advance(servo_lim.steer, servo_lim.speed)
            odometer_unl.advance(servo_unl.steer, servo_unl.speed)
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
        put_des(steer_des)
        put_set(result.steer_set)
        bounds = result.window_bounds
        put_lo([b[0] for b in bounds])
        put_hi([b[1] for b in bounds])
        put_steer(servo_lim.steer)
        put_rate(servo_lim.steer_rate)
        put_accel(servo_lim.steer_accel)
        put_drive_set(result.drive_set)
        put_speed(servo_lim.speed)
        put_unl(servo_unl.steer)
        put_rate_unl(servo_unl.steer_rate)
        put_accel_unl(servo_unl.steer_accel)
        put_speed_unl(servo_unl.speed)
        if progress is not None and k % report_every == 0:
            progress(k, count)
        if k % _BLOCK == _BLOCK - 1:
            _pack(out, record.series)
    _pack(out, record.series)
    if progress is not None:
        progress(count, count)
    record.saturated_limited = saturated_lim
    record.saturated_unlimited = saturated_unl
    return record


#: Ticks between moves of the buffered values into the packed series (a buffered value costs
#: a pointer and at most a float object, 32 bytes: at most 4.5 MB a thousand piloted ticks
#: of four wheels).
_BLOCK: Final = 2048


def _pack(buffers: dict[str, list[float]], series: dict[str, array[float]]) -> None:
    """Move every buffered value to the end of its packed series (the same doubles)."""
    for name, values in buffers.items():
        if values:
            packed = np.fromiter(values, dtype=np.float64, count=len(values))
            series[name].frombytes(packed.tobytes())
            values.clear()
