"""WPILib data logs written by robotpy's own tools (the ``frc`` extra), for the I/O tests.

Independent of wmr-limit's writer: records by ``wpiutil.DataLogWriter`` (WPILib's C++
DataLog), struct payloads and schemas by ``wpiutil.wpistruct`` with ``wpimath``'s
``ChassisSpeeds``, ``SwerveModuleState`` and ``Rotation2d``.  (robotpy 2026's
``StructLogEntry`` raises "Object is closed" on a ``DataLogWriter``, so struct entries are
made as WPILib's StructLogEntry does it: ``addStructSchema``, then a raw entry of type
``struct:T``, payloads from ``wpistruct.pack``.)

Callers skip without the packages: ``pytest.importorskip("wpiutil")`` first.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from wmr_limit.io.base import CommandSample, WheelSample
from wmr_limit.io.wpilog import DEFAULT_CMD_ENTRY, DEFAULT_STATE_ENTRY
from wmr_limit.robot import Robot

#: Log timestamps are t + this (s): wpiutil takes a timestamp of 0 for "now".
OFFSET_S = 1.0


def microseconds(t: float) -> int:
    return round((t + OFFSET_S) * 1e6)


def _ordered(
    commands: Sequence[CommandSample], states: Sequence[WheelSample]
) -> list[CommandSample | WheelSample]:
    items: list[tuple[float, int, CommandSample | WheelSample]] = [(c.t, 0, c) for c in commands]
    items += [(s.t, 1, s) for s in states]
    return [sample for _, _, sample in sorted(items, key=lambda i: (i[0], i[1]))]


def write_struct_log(
    path: Path,
    robot: Robot,
    commands: Sequence[CommandSample],
    states: Sequence[WheelSample],
    *,
    cmd_entry: str = DEFAULT_CMD_ENTRY,
    state_entry: str = DEFAULT_STATE_ENTRY,
    module_type: Any = None,
    speed_scale: float = 1.0,
) -> None:
    """``struct:ChassisSpeeds`` commands and ``struct:SwerveModuleState[]`` states (module
    speed = drive x wheel radius x ``speed_scale``), as AdvantageKit logs them.
    ``module_type`` replaces SwerveModuleState by another wpistruct type built as
    ``module_type(speed, Rotation2d(angle))``."""
    import wpiutil
    import wpiutil.log
    import wpiutil.wpistruct as ws
    from wpimath.geometry import Rotation2d
    from wpimath.kinematics import ChassisSpeeds, SwerveModuleState

    module = module_type or SwerveModuleState
    radii = [w.radius for w in robot.wheels]
    log = wpiutil.DataLogWriter(str(path))
    log.addStructSchema(ChassisSpeeds, 1)
    cmd = wpiutil.log.RawLogEntry(log, cmd_entry, "", "struct:ChassisSpeeds", 1)
    log.addStructSchema(module, 1)
    state = wpiutil.log.RawLogEntry(log, state_entry, "", f"struct:{ws.getTypeName(module)}[]", 1)
    for sample in _ordered(commands, states):
        stamp = microseconds(sample.t)
        if isinstance(sample, CommandSample):
            cmd.append(ws.pack(ChassisSpeeds(sample.vx, sample.vy, sample.omega)), stamp)
        else:
            modules = [
                module(d * r * speed_scale, Rotation2d(a))
                for a, d, r in zip(sample.steer, sample.drive, radii, strict=True)
            ]
            state.append(ws.packArray(modules), stamp)
    log.flush()
    del cmd, state, log


def write_array_log(
    path: Path,
    robot: Robot,
    commands: Sequence[CommandSample],
    states: Sequence[WheelSample],
    *,
    cmd_entry: str = DEFAULT_CMD_ENTRY,
    state_entry: str = DEFAULT_STATE_ENTRY,
) -> None:
    """``double[]`` entries as AdvantageKit logged them before structs: ``[vx, vy, omega]``
    and ``[angle, speed]`` per module."""
    import wpiutil
    import wpiutil.log

    radii = [w.radius for w in robot.wheels]
    log = wpiutil.DataLogWriter(str(path))
    cmd = wpiutil.log.DoubleArrayLogEntry(log, cmd_entry, 1)
    state = wpiutil.log.DoubleArrayLogEntry(log, state_entry, 1)
    for sample in _ordered(commands, states):
        stamp = microseconds(sample.t)
        if isinstance(sample, CommandSample):
            cmd.append([sample.vx, sample.vy, sample.omega], stamp)
        else:
            values: list[float] = []
            for a, d, r in zip(sample.steer, sample.drive, radii, strict=True):
                values += [a, d * r]
            state.append(values, stamp)
    log.flush()
    del cmd, state, log


def read_records(path: Path) -> dict[str, list[tuple[int, bytes]]]:
    """Every data record of every entry (name -> [(timestamp, payload)]) by wpiutil's
    DataLogReader, with the entries' types under ``"<name>:type"``."""
    import wpiutil
    import wpiutil.log

    reader = wpiutil.log.DataLogReader(str(path))
    assert reader.isValid()
    names: dict[int, str] = {}
    out: dict[str, list[tuple[int, bytes]]] = {}
    for record in reader:
        if record.isStart():
            data = record.getStartData()
            names[data.entry] = data.name
            out.setdefault(data.name, [])
            out[f"{data.name}:type"] = [(0, data.type.encode())]
        elif not record.isControl():
            out[names[record.getEntry()]].append((record.getTimestamp(), bytes(record.getRaw())))
    return out
