"""WPILib data logs (``.wpilog``): what AdvantageKit and WPILib's DataLogManager write.

Read by our own parser of the published format (:mod:`wmr_limit.io._wpilog`), in pure Python:
no WPILib install is needed, and it runs wherever numpy does.  The test suite checks it
against files written by robotpy's ``wpiutil`` DataLogWriter with ``wpimath``'s struct types
(the ``frc`` extra).

Commands (entry ``cmd_topic``, default :data:`DEFAULT_CMD_ENTRY`, the desired speeds
AdvantageKit's swerve templates log)
    ``struct:ChassisSpeeds`` (any struct with numeric members ``vx``, ``vy`` in m/s and
    ``omega`` in rad/s: WPILib 2027's ``ChassisVelocities`` too), or ``double[]`` holding
    ``[vx, vy, omega]`` (how AdvantageKit logged them before structs).  Robot-relative
    speeds, WPILib's frame: x forward, y left, omega counter-clockwise, as REP 103.
Wheel states (entry ``state_topic``, default :data:`DEFAULT_STATE_ENTRY`)
    ``struct:SwerveModuleState[]`` (members ``speed`` in m/s, or ``velocity`` in WPILib
    2027's ``SwerveModuleVelocity``, and ``angle``, a ``Rotation2d`` whose ``value`` is in
    rad, counter-clockwise from forward), or ``double[]`` holding ``[angle, speed]`` per
    module (AdvantageKit before 2024: angle in rad, speed in m/s).  Module ``k`` of the array
    is the robot file's ``k``-th wheel, so list the ``[[wheels]]`` in the order the robot code
    gives its modules to ``SwerveDriveKinematics`` (FL, FR, BL, BR in WPILib's and
    AdvantageKit's templates).  The drive speed is the module speed over that wheel's radius
    (rad/s).  Each module's angle is unwrapped along the log (each step taken the short way,
    ``|step| <= pi``), so a module turning through +-pi does not read as a 2 pi jump; the
    first angle is as logged.  An empty array (AdvantageKit logs ``[]`` setpoints while
    disabled) is no sample; an array whose length is not the robot's wheel count is an error.
Timestamps
    The record timestamps (integer microseconds on the robot's clock), in seconds.  Records
    need not be in time order in a data log; the replay sorts them.
Recovery
    A file cut short, or damaged so that its records cannot be followed (a record of an entry
    no Start opened, a malformed control record), yields what comes before with a warning
    ("... read N records, the rest (from byte B) is lost"); a record whose payload does not
    decode (a wrong size, non-finite or absurd values) is skipped and counted.  ``strict``
    turns each of these into an error.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from wmr_limit.errors import LogReadError
from wmr_limit.io._logfile import LogFile, ReaderFiles
from wmr_limit.io._mcap_scan import Problems
from wmr_limit.io._wpilog import (
    BUILTIN_SCHEMAS,
    CONTROL_FINISH,
    CONTROL_START,
    SCHEMA_PREFIX,
    Picker,
    RecordScan,
    StructLayout,
    describe_entries,
    parse_control,
    parse_header,
    struct_layout,
)
from wmr_limit.io.base import (
    MAX_ABS_SPEED,
    MAX_ABS_STEER,
    CommandSample,
    LogFormat,
    LogInfo,
    Sample,
    TopicInfo,
    WheelSample,
    printable,
)
from wmr_limit.robot import Robot

__all__ = ["DEFAULT_CMD_ENTRY", "DEFAULT_STATE_ENTRY", "WpilogReader"]

#: AdvantageKit's swerve templates: ``Logger.recordOutput("SwerveChassisSpeeds/Setpoints", ...)``
#: (outputs are stored under ``/RealOutputs``).
DEFAULT_CMD_ENTRY = "/RealOutputs/SwerveChassisSpeeds/Setpoints"
#: AdvantageKit's swerve templates: ``@AutoLogOutput(key = "SwerveStates/Measured")``.
DEFAULT_STATE_ENTRY = "/RealOutputs/SwerveStates/Measured"

_MICROSECONDS = 1_000_000
_HEAD_BYTES = 64 * 1024
_TWO_PI = 2.0 * math.pi
_STRUCT = "struct:"
_STRUCT_SCHEMA = SCHEMA_PREFIX + _STRUCT
_SPEED_MEMBERS = ("speed", "velocity")
_LISTED = 25
_DOUBLES3 = struct.Struct("<3d").unpack_from

CommandDecode = Callable[[bytes], tuple[float, float, float]]
#: payload -> (angles in rad, speeds in m/s), one per module
StateDecode = Callable[[bytes], tuple[Sequence[float], Sequence[float]]]


class _SkipError(Exception):
    """This record cannot be used; it is counted under the reason and skipped."""


class _Everything:
    """A container holding every entry id (to see every record)."""

    def __contains__(self, item: object) -> bool:
        return True


@dataclass
class _Entry:
    """What the first pass learnt about one entry name."""

    name: str
    type: str
    count: int = 0
    first: int | None = None  # us
    last: int | None = None


class WpilogReader(ReaderFiles):
    """Reads a WPILib data log (see the module docstring).

    The file is opened once, here, and read through that handle by every :meth:`samples`
    and :meth:`info` call until :meth:`close`.  Opening reads the log up to the Start
    records of both entries (to the end when one is missing) to check their types.

    Args:
        path: the ``.wpilog`` file.
        robot: the wheel order modules map to, and the wheel radii.
        cmd_topic: the command entry; default :data:`DEFAULT_CMD_ENTRY`.
        state_topic: the module-state entry; default :data:`DEFAULT_STATE_ENTRY` (a missing
            default entry only means "no wheel states", a missing explicit one is an error).
        strict: a damaged or truncated file, or a skipped record, is an error.
        notes: extra notes for :meth:`info` (e.g. from format detection).
        file: ``path`` already opened (as :func:`~wmr_limit.io.detect.open_log` passes it);
            the reader owns it from here on.

    Raises:
        LogReadError: not a data log, the command entry is missing or of a type that holds
            no ChassisSpeeds (the message lists the entries that could be it), or the state
            entry holds no module states.
    """

    def __init__(
        self,
        path: Path | str,
        robot: Robot,
        *,
        cmd_topic: str | None = None,
        state_topic: str | None = None,
        strict: bool = False,
        notes: Sequence[str] = (),
        file: LogFile | None = None,
    ) -> None:
        self.path = Path(path)
        self.format: LogFormat = "wpilog"
        self.robot = robot
        self.command_topic = cmd_topic or DEFAULT_CMD_ENTRY
        self.state_topic = state_topic or DEFAULT_STATE_ENTRY
        self.warnings: list[str] = []
        self._strict = strict
        self._notes = list(notes)
        self._init_warnings: list[str] = []
        self._radii = tuple(w.radius for w in robot.wheels)
        try:
            self._file = file if file is not None else LogFile(self.path)
        except OSError as err:
            raise LogReadError(f"cannot read the file: {err.strerror}", path=self.path) from err
        self._open_files = [self._file]
        try:
            self._start = self._read_header()
            self._resolve_entries(explicit_state=state_topic is not None)
        except BaseException:
            self.close()
            raise
        self.warnings.extend(self._init_warnings)

    # -- opening ----------------------------------------------------------------------------

    def _read_header(self) -> int:
        try:
            with self._file.stream() as handle:
                head = handle.read(_HEAD_BYTES)
                start, extra = parse_header(head, self.path)
                if start > len(head):  # a long extra header: read it all
                    handle.seek(0)
                    start, extra = parse_header(handle.read(start), self.path)
        except OSError as err:
            raise LogReadError(f"cannot read: {err.strerror}", path=self.path) from err
        if extra:
            self._notes.append(f"header: {printable(extra, 120)}")
        return start

    def _resolve_entries(self, *, explicit_state: bool) -> None:
        """Find both entries' Start records (and the struct schemas they need); check types."""
        damage: list[str] = []
        types: dict[str, str] = {}
        schemas: dict[str, str] = {}
        wanted: set[int] = set()
        targets = (self.command_topic, self.state_topic)
        with self._file.stream() as handle:
            scan = RecordScan(
                handle, self._file.size(), self._start, Problems(self.path, damage, strict=False)
            )
            for record in scan.records(wanted):
                if record.entry != 0:
                    name = scan.started[record.entry].name
                    schemas[name[len(_STRUCT_SCHEMA) :]] = record.payload.decode("utf-8", "replace")
                else:
                    control = parse_control(record.payload)
                    if control is None or control.kind != CONTROL_START:
                        continue
                    types.setdefault(control.name, control.type)
                    if control.name.startswith(_STRUCT_SCHEMA):
                        wanted.add(control.entry)
                    elif control.name not in targets:
                        continue
                if all(t in types and _schemas_known(types[t], schemas) for t in targets):
                    break
        self._types = types
        self._logged_schemas = schemas
        self._schemas = {**BUILTIN_SCHEMAS, **schemas}
        self._builtin_used: set[str] = set()
        if self.command_topic not in types:
            raise self._missing("command", self.command_topic, "cmd_topic", damage)
        self.command_type = types[self.command_topic]
        self._command_decode = self._command_decoder(self.command_type, self.command_topic)
        self.has_wheel_states = self.state_topic in types
        if self.has_wheel_states:
            self._state_decode = self._state_decoder(types[self.state_topic], self.state_topic)
        elif explicit_state:
            raise self._missing("wheel-state", self.state_topic, "state_topic", damage)
        else:
            others = self._fitting("wheel-state")
            if others:
                self._init_warnings.append(
                    f"no wheel states read: entry '{printable(self.state_topic)}' is not in the"
                    f" log, but {', '.join(others)} holds module states; pass `state_topic`"
                    " to use it"
                )
            self._notes.append(f"no wheel states: no entry '{printable(self.state_topic)}'")
        for name in sorted(self._builtin_used):
            self._notes.append(
                f"the log has no schema for struct:{name}; read with WPILib's published one"
                f" ({BUILTIN_SCHEMAS[name]})"
            )

    def _layout(self, type_name: str, where: str) -> StructLayout:
        try:
            layout = struct_layout(type_name, self._schemas)
        except ValueError as err:
            raise LogReadError(
                f"cannot decode struct:{printable(type_name)} ({printable(err, 200)}); the log's"
                f" {SCHEMA_PREFIX}struct: entries are damaged or missing: write the log with"
                " WPILib's DataLog or AdvantageKit, which store them",
                path=self.path,
                where=where,
            ) from err
        self._builtin_used.update(
            name
            for name in _nested_names(type_name, self._schemas)
            if name not in self._logged_schemas
        )
        return layout

    def _command_decoder(self, type_name: str, name: str) -> CommandDecode:
        where = f"entry {printable(name)}"
        if type_name == "double[]":
            return _double_array_command
        if type_name.startswith(_STRUCT) and not type_name.endswith("[]"):
            layout = self._layout(type_name[len(_STRUCT) :], where)
            picker = layout.picker("vx", "vy", "omega")
            if picker is not None:
                return _struct_command(picker)
        raise self._wrong_type("command", name, type_name, "cmd_topic")

    def _state_decoder(self, type_name: str, name: str) -> StateDecode:
        where = f"entry {printable(name)}"
        if type_name == "double[]":
            return _double_array_states
        if type_name.startswith(_STRUCT) and type_name.endswith("[]"):
            layout = self._layout(type_name[len(_STRUCT) : -2], where)
            for speed in _SPEED_MEMBERS:
                picker = layout.picker("angle.value", speed)
                if picker is not None:
                    return _struct_states(picker)
        raise self._wrong_type("wheel-state", name, type_name, "state_topic")

    def _fits(self, role: str, type_name: str) -> bool:
        """Whether a struct type can be read for ``role`` (double[] not counted: too common)."""
        if not type_name.startswith(_STRUCT):
            return False
        array = type_name.endswith("[]")
        base = type_name[len(_STRUCT) : -2 if array else None]
        try:
            layout = struct_layout(base, self._schemas)
        except ValueError:
            return False
        if role == "command":
            return not array and layout.picker("vx", "vy", "omega") is not None
        return array and any(layout.picker("angle.value", s) is not None for s in _SPEED_MEMBERS)

    def _fitting(self, role: str) -> list[str]:
        return [
            f"{printable(n)} ({printable(t)})"
            for n, t in self._types.items()
            if not n.startswith(SCHEMA_PREFIX) and self._fits(role, t)
        ]

    def _wrong_type(self, role: str, name: str, type_name: str, option: str) -> LogReadError:
        expected = (
            "struct:ChassisSpeeds (vx, vy, omega) or a double[] [vx, vy, omega]"
            if role == "command"
            else "struct:SwerveModuleState[] or a double[] [angle, speed] per module"
        )
        if type_name.startswith("proto:"):
            hint = (
                "protobuf entries are not read; log the value as a struct (AdvantageKit's and"
                " WPILib's default)"
            )
        else:
            fitting = self._fitting(role)
            hint = (
                f"entries of that type: {', '.join(fitting[:_LISTED])}; pass `{option}`"
                if fitting
                else "the log has no entry of that type"
            )
        return LogReadError(
            f"{role} entry '{printable(name)}' is {printable(type_name)}, expected {expected};"
            f" {hint}",
            path=self.path,
            where=f"entry {printable(name)}",
        )

    def _missing(self, role: str, name: str, option: str, damage: list[str]) -> LogReadError:
        fitting = self._fitting(role)
        if fitting:
            hint = f"; entries that could be it: {', '.join(fitting[:_LISTED])}; pass `{option}`"
        else:
            kind = "ChassisSpeeds" if role == "command" else "SwerveModuleState[]"
            listed = {n: t for n, t in self._types.items() if not n.startswith(SCHEMA_PREFIX)}
            hint = (
                f"; no entry holds {kind}; the log has {describe_entries(listed, _LISTED)};"
                f" pass `{option}` (a double[] entry is read too)"
            )
        cut = f" ({damage[0]})" if damage else ""
        return LogReadError(
            f"no {role} entry '{printable(name)}' in the log{cut}{hint}", path=self.path
        )

    # -- streaming --------------------------------------------------------------------------

    def samples(self) -> Iterator[Sample]:
        """Stream every command and module-state record, in file order."""
        self._check_open()
        self.warnings[:] = list(self._init_warnings)
        problems = Problems(self.path, self.warnings, strict=self._strict)
        skips = _Skips(problems)
        roles: dict[int, bool] = {}  # entry id -> a command entry (else the state entry)
        command_topic, state_topic = self.command_topic, self.state_topic
        states = _States(self) if self.has_wheel_states else None
        decode_command = self._command_decode
        micro = _MICROSECONDS
        first: int | None = None  # us, the earliest record read (for start_ns)
        with self._file.stream() as handle:
            scan = RecordScan(handle, self._file.size(), self._start, problems)
            for entry, timestamp, payload, offset in scan.records(roles):
                if first is None or timestamp < first:
                    first = timestamp
                if entry == 0:
                    self._control(payload, roles, skips, states)
                    continue
                is_command = roles[entry]
                try:
                    if is_command:
                        vx, vy, omega = decode_command(payload)
                        yield CommandSample(timestamp / micro, vx, vy, omega)
                    else:
                        assert states is not None
                        sample = states.sample(timestamp / micro, payload)
                        if sample is not None:
                            yield sample
                except _SkipError as skip:
                    topic = command_topic if is_command else state_topic
                    skips.add(topic, str(skip), timestamp, offset)
        skips.flush()
        self.start_ns = None if first is None else first * (1_000_000_000 // micro)

    def _control(
        self,
        payload: bytes,
        roles: dict[int, bool],
        skips: _Skips,
        states: _States | None,
    ) -> None:
        control = parse_control(payload)
        if control is None:
            return
        if control.kind == CONTROL_FINISH:
            roles.pop(control.entry, None)
            return
        if control.kind != CONTROL_START:
            return
        roles.pop(control.entry, None)
        if control.name == self.command_topic:
            if control.type == self.command_type:
                roles[control.entry] = True
            else:
                skips.add(control.name, f"entry started again as {control.type}", 0, 0)
        elif control.name == self.state_topic and states is not None:
            if control.type == self._types[self.state_topic]:
                roles[control.entry] = False
            else:
                skips.add(control.name, f"entry started again as {control.type}", 0, 0)

    # -- info -------------------------------------------------------------------------------

    def info(self) -> LogInfo:
        """The command and state entries (and others that could be them), with counts and
        times; reads the whole file."""
        self._check_open()
        notes = list(self._notes)
        damage: list[str] = []
        entries: dict[str, _Entry] = {}
        by_id: dict[int, _Entry] = {}
        firsts: list[int] = []
        lasts: list[int] = []
        with self._file.stream() as handle:
            scan = RecordScan(
                handle, self._file.size(), self._start, Problems(self.path, damage, strict=False)
            )
            for entry, timestamp, payload, _ in scan.records(_Everything()):
                if entry == 0:
                    control = parse_control(payload)
                    if control is not None and control.kind == CONTROL_START:
                        by_id[control.entry] = entries.setdefault(
                            control.name, _Entry(control.name, control.type)
                        )
                    continue
                tally = by_id[entry]
                tally.count += 1
                tally.first = timestamp if tally.first is None else min(tally.first, timestamp)
                tally.last = timestamp if tally.last is None else max(tally.last, timestamp)
        notes += damage
        shown = [self.command_topic] + ([self.state_topic] if self.has_wheel_states else [])
        role = {self.command_topic: "command", self.state_topic: "wheel-state"}
        for name, tally in entries.items():
            if name in shown or name.startswith(SCHEMA_PREFIX):
                continue
            if self._fits("command", tally.type) or self._fits("wheel-state", tally.type):
                shown.append(name)
        topics = []
        for name in shown:
            tally = entries[name]
            topics.append(
                TopicInfo(
                    name=name,
                    message_type=tally.type,
                    encoding="wpilog",
                    count=tally.count,
                    first_time=None if tally.first is None else tally.first / _MICROSECONDS,
                    last_time=None if tally.last is None else tally.last / _MICROSECONDS,
                )
            )
            if tally.first is not None and tally.last is not None and name in role:
                firsts.append(tally.first)
                lasts.append(tally.last)
        others = len([n for n in entries if not n.startswith(SCHEMA_PREFIX)]) - len(shown)
        if others > 0:
            notes.append(
                f"{others} other entries are not listed (no ChassisSpeeds or module states)"
            )
        if self.has_wheel_states:
            pairs = ", ".join(f"{k} -> {w}" for k, w in enumerate(self.robot.wheel_names))
            notes.append(
                f"modules: {pairs} (the robot file's wheel order); drive rad/s = module m/s"
                " / wheel radius"
            )
        return LogInfo(
            path=self.path,
            format="wpilog",
            topics=tuple(topics),
            wheel_names=self.robot.wheel_names if self.has_wheel_states else (),
            start_time=min(firsts) / _MICROSECONDS if firsts else None,
            end_time=max(lasts) / _MICROSECONDS if lasts else None,
            notes=tuple(notes),
            start_ns=min(firsts) * (1_000_000_000 // _MICROSECONDS) if firsts else None,
            end_ns=max(lasts) * (1_000_000_000 // _MICROSECONDS) if lasts else None,
        )


def _schemas_known(type_name: str, schemas: Mapping[str, str]) -> bool:
    """Whether every struct ``type_name`` needs has a schema among ``schemas`` (or is not a
    struct at all)."""
    if not type_name.startswith(_STRUCT):
        return True
    base = type_name[len(_STRUCT) :].removesuffix("[]")
    try:
        struct_layout(base, schemas)
    except ValueError:
        return False
    return True


def _nested_names(type_name: str, schemas: Mapping[str, str]) -> set[str]:
    """``type_name`` and every struct type it contains (as far as schemas are known)."""
    found: set[str] = set()
    pending = [type_name]
    while pending:
        name = pending.pop()
        if name in found:
            continue
        found.add(name)
        for declaration in schemas.get(name, "").split(";"):
            words = declaration.replace("}", "} ").split()
            words = [w for w in words if not w.startswith(("{", "enum"))]
            if words and words[0] in schemas:
                pending.append(words[0])
    return found


# -- decoding ---------------------------------------------------------------------------------


def _finite_command(values: Sequence[float]) -> tuple[float, float, float]:
    vx, vy, omega = values
    if not (math.isfinite(vx) and math.isfinite(vy) and math.isfinite(omega)):
        raise _SkipError("a non-finite value")
    if not (abs(vx) <= MAX_ABS_SPEED and abs(vy) <= MAX_ABS_SPEED and abs(omega) <= MAX_ABS_SPEED):
        raise _SkipError(
            f"a value beyond +-{MAX_ABS_SPEED:g} (m/s, rad/s): a unit mix-up or damage"
        )
    return float(vx), float(vy), float(omega)


def _double_array_command(payload: bytes) -> tuple[float, float, float]:
    if len(payload) != 24:
        raise _SkipError(f"a double[] of {len(payload) / 8:g} values; a command is [vx, vy, omega]")
    return _finite_command(_DOUBLES3(payload, 0))


def _struct_command(picker: Picker) -> CommandDecode:
    unpack = struct.Struct("<" + picker.element).unpack
    size = picker.size
    i, j, k = picker.index

    def decode(payload: bytes) -> tuple[float, float, float]:
        if len(payload) != size:
            raise _SkipError(f"a payload of {len(payload)} bytes; the struct has {size}")
        values = unpack(payload)
        return _finite_command((values[i], values[j], values[k]))

    return decode


class _Arrays:
    """Unpackers of n repetitions of one element format, made once per n."""

    def __init__(self, element: str) -> None:
        self.element = element
        self.made: dict[int, Callable[[bytes], tuple[float, ...]]] = {}

    def __call__(self, payload: bytes, n: int) -> tuple[float, ...]:
        unpack = self.made.get(n)
        if unpack is None:
            if len(self.made) > 64:
                self.made.clear()
            unpack = self.made[n] = struct.Struct("<" + self.element * n).unpack
        return unpack(payload)


def _double_array_states(payload: bytes) -> tuple[Sequence[float], Sequence[float]]:
    if len(payload) % 16:
        raise _SkipError(
            f"a double[] of {len(payload) / 8:g} values; module states are [angle, speed] pairs"
        )
    values = _DOUBLE_ARRAYS(payload, len(payload) // 16)
    return values[0::2], values[1::2]


def _struct_states(picker: Picker) -> StateDecode:
    arrays = _Arrays(picker.element)
    size = picker.size
    angle_at, speed_at = picker.index

    def decode(payload: bytes) -> tuple[Sequence[float], Sequence[float]]:
        if size == 0 or len(payload) % size:
            raise _SkipError(
                f"a payload of {len(payload)} bytes, not a whole number of {size}-byte structs"
            )
        values = arrays(payload, len(payload) // size)
        return values[angle_at::2], values[speed_at::2]

    return decode


_DOUBLE_ARRAYS = _Arrays("dd")


class _States:
    """Module states of one :meth:`WpilogReader.samples` pass: unwrapping and conversion."""

    def __init__(self, reader: WpilogReader) -> None:
        self.decode = reader._state_decode
        self.radii = reader._radii
        self.wheels = reader.robot.wheel_names
        self.path = reader.path
        self.topic = reader.state_topic
        self.previous: tuple[float, ...] | None = None

    def sample(self, t: float, payload: bytes) -> WheelSample | None:
        angles, speeds = self.decode(payload)
        if not angles:
            return None  # AdvantageKit logs [] while disabled: no sample
        radii = self.radii
        if len(angles) != len(radii):
            raise LogReadError(
                f"the entry holds {len(angles)} module states, the robot has"
                f" {len(radii)} wheels ({', '.join(self.wheels)}); pass the robot file of"
                " this robot (`robot`), its wheels in the order the code lists its modules",
                path=self.path,
                where=f"entry {printable(self.topic)} at t={t:.6f} s",
            )
        drive = tuple([speed / radius for speed, radius in zip(speeds, radii, strict=True)])
        isfinite = math.isfinite
        if not (all(map(isfinite, angles)) and all(map(isfinite, drive))):
            raise _SkipError("a non-finite module angle or speed")
        if max(map(abs, angles)) > MAX_ABS_STEER or max(map(abs, drive)) > MAX_ABS_SPEED:
            raise _SkipError("a module angle or speed beyond the plausible bounds (damage?)")
        previous = self.previous
        if previous is None:
            steer = tuple(angles)
        else:
            unwrapped = list(angles)
            for k, angle in enumerate(unwrapped):
                step = angle - previous[k]
                if not -math.pi <= step <= math.pi:  # the short way round
                    turned = angle - _TWO_PI * round(step / _TWO_PI)
                    if abs(turned) <= MAX_ABS_STEER:
                        unwrapped[k] = turned
            steer = tuple(unwrapped)
        self.previous = steer
        return WheelSample(t, steer, drive)


class _Skips:
    """Skipped records per (entry, reason); one warning each at the end (strict: an error)."""

    def __init__(self, problems: Problems) -> None:
        self.problems = problems
        self.counts: dict[tuple[str, str], list[int]] = {}

    def add(self, entry: str, reason: str, timestamp: int, offset: int) -> None:
        where = f"entry {printable(entry)} at t={timestamp / _MICROSECONDS:.6f} s (byte {offset})"
        if self.problems.strict:
            self.problems.report(f"record skipped: {reason}", where=where)
        tally = self.counts.setdefault((entry, reason), [0, timestamp, offset])
        tally[0] += 1

    def flush(self) -> None:
        for (entry, reason), (count, first, offset) in self.counts.items():
            self.problems.report(
                f"skipped {count} records of {printable(entry)}: {reason} (first at"
                f" t={first / _MICROSECONDS:.6f} s, byte {offset})"
            )
        self.counts.clear()
