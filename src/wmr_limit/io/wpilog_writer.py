"""Writing WPILib data logs (``.wpilog``) that AdvantageScope and WPILib's tools open.

Records as the *WPILib Data Log File Format Specification 1.0* lays them out, struct values
as the *Packed Struct Serialization Specification* does, each struct type's schema stored
once as WPILib's DataLog stores it (an entry ``/.schema/struct:T`` of type ``structschema``,
nested types first), with the WPILib 2025-2026 type names and schemas (``ChassisSpeeds``:
``double vx;double vy;double omega``; ``SwerveModuleState``: ``double speed;Rotation2d
angle``; ``Rotation2d``: ``double value``).  Timestamps are integer microseconds,
``round(t * 1e6)``, so t must be >= 0 s.

Output is byte-for-byte deterministic: the header's extra string is ``wmr-limit``, control
records carry the first data timestamp, and nothing depends on the clock.  Files are written
beside the target and renamed when complete (:func:`~wmr_limit.io.atomic.atomic_path`).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import BinaryIO, Literal

import numpy as np
import numpy.typing as npt

from wmr_limit.io._wpilog import (
    SCHEMA_PREFIX,
    STRUCT_SCHEMA_TYPE,
    encode_control_start,
    encode_record,
    header_bytes,
)
from wmr_limit.io.atomic import atomic_path
from wmr_limit.io.base import CommandSample, WheelSample
from wmr_limit.io.wpilog import DEFAULT_CMD_ENTRY, DEFAULT_STATE_ENTRY
from wmr_limit.robot import Robot
from wmr_limit.trace import Trace

__all__ = [
    "OUTPUT_PREFIX",
    "WpilogWriter",
    "write_commands_wpilog",
    "write_log_wpilog",
]

#: The entries of :func:`write_commands_wpilog` are under this prefix.
OUTPUT_PREFIX = "/wmr-limit"

_SCHEMAS = {
    "Rotation2d": ("double value", ()),
    "ChassisSpeeds": ("double vx;double vy;double omega", ()),
    "SwerveModuleState": ("double speed;Rotation2d angle", ("Rotation2d",)),
}
_CHASSIS = struct.Struct("<3d")
_MODULE = struct.Struct("<2d")
_FLUSH_BYTES = 1 << 20

Layout = Literal["struct", "double[]"]


class WpilogWriter:
    """Writes a data log to a binary stream, in the order of the calls.

    Args:
        stream: where the bytes go (the header is written at once).
        extra_header: the header's extra string.
    """

    def __init__(self, stream: BinaryIO, extra_header: str = "wmr-limit") -> None:
        self._stream = stream
        self._pending: list[bytes] = [header_bytes(extra_header)]
        self._size = 0
        self._next_entry = 1
        self._schemas: set[str] = set()

    def start(self, name: str, type_name: str, timestamp: int, metadata: str = "") -> int:
        """Start an entry; returns its id."""
        entry = self._next_entry
        self._next_entry += 1
        self._add(
            encode_record(0, timestamp, encode_control_start(entry, name, type_name, metadata))
        )
        return entry

    def add_struct_schema(self, type_name: str, timestamp: int) -> None:
        """Store the schema of one of WPILib's struct types (and its nested types) once."""
        if type_name in self._schemas:
            return
        schema, nested = _SCHEMAS[type_name]
        for inner in nested:
            self.add_struct_schema(inner, timestamp)
        entry = self.start(f"{SCHEMA_PREFIX}struct:{type_name}", STRUCT_SCHEMA_TYPE, timestamp)
        self.append(entry, timestamp, schema.encode("utf-8"))
        self._schemas.add(type_name)

    def start_struct(self, name: str, type_name: str, timestamp: int, *, array: bool) -> int:
        """Start an entry of ``struct:T`` (``struct:T[]`` with ``array``), schema first."""
        self.add_struct_schema(type_name, timestamp)
        return self.start(name, f"struct:{type_name}{'[]' if array else ''}", timestamp)

    def append(self, entry: int, timestamp: int, payload: bytes) -> None:
        """A data record of ``entry`` at ``timestamp`` (us)."""
        self._add(encode_record(entry, timestamp, payload))

    def _add(self, record: bytes) -> None:
        self._pending.append(record)
        self._size += len(record)
        if self._size >= _FLUSH_BYTES:
            self.flush()

    def flush(self) -> None:
        """Write what is pending to the stream."""
        self._stream.write(b"".join(self._pending))
        self._pending.clear()
        self._size = 0


def _microseconds(t: float) -> int:
    if not math.isfinite(t) or t < 0:
        raise ValueError(f"data log times must be finite and >= 0 s, got t = {t!r}")
    return round(t * 1_000_000)


def write_log_wpilog(
    path: Path | str,
    robot: Robot,
    commands: Sequence[CommandSample],
    wheel_states: Sequence[WheelSample],
    *,
    cmd_entry: str = DEFAULT_CMD_ENTRY,
    state_entry: str = DEFAULT_STATE_ENTRY,
    layout: Layout = "struct",
) -> None:
    """Write an input log as a WPILib data log (read by :class:`~wmr_limit.io.wpilog.WpilogReader`).

    Commands as ``struct:ChassisSpeeds`` on ``cmd_entry``; wheel states as
    ``struct:SwerveModuleState[]`` on ``state_entry``, module k the robot's wheel k, speed =
    drive (rad/s) times the wheel radius (m/s), angle = steer (rad).  With ``layout`` =
    ``"double[]"``: ``[vx, vy, omega]`` and ``[angle, speed, ...]`` arrays, as AdvantageKit
    logged before structs.  Records in time order, a command before a state at the same t;
    a wheel state with a NaN is not written (a data log has no "no value" for one module).

    Raises:
        ValueError: a negative or non-finite t, wheel tuples of the wrong length, or the same
            entry for both.
    """
    if wheel_states and cmd_entry == state_entry:
        raise ValueError(f"cmd_entry and state_entry are both {cmd_entry!r}; give two entries")
    count = len(robot.wheels)
    radii = [w.radius for w in robot.wheels]
    items: list[tuple[int, int, CommandSample | WheelSample]] = [
        (_microseconds(c.t), 0, c) for c in commands
    ]
    for state in wheel_states:
        if len(state.steer) != count or len(state.drive) != count:
            raise ValueError(f"a wheel state has not {count} steer and drive values")
        if not any(math.isnan(v) for v in (*state.steer, *state.drive)):
            items.append((_microseconds(state.t), 1, state))
    items.sort(key=lambda item: (item[0], item[1]))
    first = items[0][0] if items else 0
    with atomic_path(path) as temporary, temporary.open("wb") as stream:
        log = WpilogWriter(stream)
        if layout == "struct":
            cmd = log.start_struct(cmd_entry, "ChassisSpeeds", first, array=False)
            states = (
                log.start_struct(state_entry, "SwerveModuleState", first, array=True)
                if wheel_states
                else 0
            )
        else:
            cmd = log.start(cmd_entry, "double[]", first)
            states = log.start(state_entry, "double[]", first) if wheel_states else 0
        for stamp, _, sample in items:
            if isinstance(sample, CommandSample):
                log.append(cmd, stamp, _CHASSIS.pack(sample.vx, sample.vy, sample.omega))
                continue
            speeds = [d * r for d, r in zip(sample.drive, radii, strict=True)]
            pairs = zip(sample.steer, speeds, strict=True)
            if layout == "struct":
                payload = b"".join(_MODULE.pack(speed, angle) for angle, speed in pairs)
            else:
                payload = b"".join(_MODULE.pack(angle, speed) for angle, speed in pairs)
            log.append(states, stamp, payload)
        log.flush()


def write_commands_wpilog(
    path: Path | str, times: npt.ArrayLike, trace: Trace, robot: Robot
) -> None:
    """Write a replay's limited commands and module setpoints as a data log.

    Entries (under :data:`OUTPUT_PREFIX`), one record per tick at ``times`` (s, the log's
    clock, >= 0):

    * ``/wmr-limit/ChassisSpeeds/Desired`` and ``.../Limited``: ``struct:ChassisSpeeds``
      (vx, vy in m/s, omega in rad/s), the desired command held at the tick and the limited one;
    * ``/wmr-limit/SwerveStates/Limited``: ``struct:SwerveModuleState[]``, the module
      setpoints of the limited command in the robot's wheel order (angle = steering set value
      in rad, speed = drive set value times the wheel radius in m/s);
    * ``/wmr-limit/Limiter/Feasible``, ``.../Modified`` (``boolean``) and ``.../Case``
      (``string``): the limiter's verdict per tick.

    Raises:
        ValueError: ``times`` of another length than the trace, or a negative time.
    """
    t = np.asarray(times, dtype=np.float64).reshape(-1)
    if t.shape[0] != trace.ticks:
        raise ValueError(f"times has {t.shape[0]} entries for {trace.ticks} ticks")
    stamps = [_microseconds(x) for x in t.tolist()]
    first = stamps[0] if stamps else 0
    radii = np.array([w.radius for w in robot.wheels], dtype=np.float64)
    desired = np.column_stack([trace.vx_des, trace.vy_des, trace.omega_des]).tolist()
    limited = np.column_stack([trace.vx_opt, trace.vy_opt, trace.omega_opt]).tolist()
    speeds = (np.asarray(trace.drive_set, dtype=np.float64) * radii).tolist()
    angles = np.asarray(trace.steer_set, dtype=np.float64).tolist()
    with atomic_path(path) as temporary, temporary.open("wb") as stream:
        log = WpilogWriter(stream)
        desired_id = log.start_struct(
            f"{OUTPUT_PREFIX}/ChassisSpeeds/Desired", "ChassisSpeeds", first, array=False
        )
        limited_id = log.start_struct(
            f"{OUTPUT_PREFIX}/ChassisSpeeds/Limited", "ChassisSpeeds", first, array=False
        )
        modules_id = log.start_struct(
            f"{OUTPUT_PREFIX}/SwerveStates/Limited", "SwerveModuleState", first, array=True
        )
        feasible_id = log.start(f"{OUTPUT_PREFIX}/Limiter/Feasible", "boolean", first)
        modified_id = log.start(f"{OUTPUT_PREFIX}/Limiter/Modified", "boolean", first)
        case_id = log.start(f"{OUTPUT_PREFIX}/Limiter/Case", "string", first)
        rows: Iterable[
            tuple[int, list[float], list[float], list[float], list[float], bool, bool, str]
        ]
        rows = zip(
            stamps,
            desired,
            limited,
            speeds,
            angles,
            trace.feasible.tolist(),
            trace.modified.tolist(),
            [str(c) for c in trace.case.tolist()],
            strict=True,
        )
        append = log.append
        for stamp, want, got, speed, angle, feasible, modified, case in rows:
            append(desired_id, stamp, _CHASSIS.pack(*want))
            append(limited_id, stamp, _CHASSIS.pack(*got))
            append(
                modules_id,
                stamp,
                b"".join(_MODULE.pack(s, a) for s, a in zip(speed, angle, strict=True)),
            )
            append(feasible_id, stamp, b"\x01" if feasible else b"\x00")
            append(modified_id, stamp, b"\x01" if modified else b"\x00")
            append(case_id, stamp, case.encode("utf-8"))
        log.flush()
