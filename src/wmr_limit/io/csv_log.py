"""CSV logs: a header row, then one row per time; streamed with the stdlib :mod:`csv` module.

Columns (names are matched after stripping spaces; order is free).  Each *role* below is
filled by the first of: the column the ``columns`` map names for it
(:class:`CsvOptions`, ``--columns t=__time,vx=/cmd_vel/linear/x``), wmr-limit's own name,
PlotJuggler's name.

``t`` (time)
    required in every row; rows must be in non-decreasing time.  wmr-limit's ``t`` is in
    seconds; a column named ``__time`` (PlotJuggler) is seconds too.  Other time columns are
    recognised by name (``time``, ``timestamp``, ``stamp``, each optionally with a unit:
    ``time_ms``, ``timestamp_ns``, ``time [us]``, ``t_ns``) and their unit is, in this order,
    ``time_unit`` if given, the unit in the name, or detected from the first rows
    (:func:`detect_time_unit`: epoch times fix the unit by their size; relative times by a
    step between rows that is plausible for a log only in that unit); when the rows do not
    tell, the error says so and asks for ``time_unit``.  Times may be absolute (epoch) or
    relative; they are used as they are, in seconds.
``vx``, ``vy`` (m/s), ``omega`` (rad/s)
    the desired chassis command, REP 103 robot frame.  All three are required.  PlotJuggler
    exports of a Twist or TwistStamped topic (``cmd_topic``, default ``/cmd_vel``) name them
    ``/cmd_vel/linear/x``, ``/cmd_vel/linear/y``, ``/cmd_vel/angular/z`` (or with
    ``/twist/`` after the topic).
``steer_<wheel>`` (rad), ``drive_<wheel>`` (wheel angular speed, rad/s)
    optional measured wheel states, ``<wheel>`` being a wheel name of the robot.  In a
    PlotJuggler export of a JointState topic (``state_topic``, default ``/joint_states``):
    ``/joint_states/<steer_joint>/position`` and ``/joint_states/<drive_joint>/velocity``,
    with the robot's joint names.
anything else
    ignored (listed in :meth:`CsvLogReader.info` notes).

Dialects
    The separator is ``,``, ``;`` or a tab, whichever splits the header row into the most
    columns (an Excel ``sep=;`` first line says it outright).  With ``;`` or tab separators,
    decimal commas (``0,25``) are read as decimal points.  A comma-separated file with
    decimal commas cannot be split into cells; its rows have more cells than the header, and
    the error says how to save it.

Rows
    An empty cell means "no sample of that stream in this row".  A row with any of vx, vy,
    omega non-empty gives a :class:`~wmr_limit.io.base.CommandSample` (then all three must be
    there); a row with any steer/drive cell non-empty gives a
    :class:`~wmr_limit.io.base.WheelSample`, NaN for the wheels without a value.  A row with
    both gives the command first.  Rows with only ``t`` are skipped (a warning counts them);
    rows whose values are all in ignored columns (other topics of a PlotJuggler export) are
    skipped without one, as are blank lines and lines starting with ``#``.

The log's start (:attr:`~wmr_limit.io.base.LogReader.start_ns`) is the ``t`` of the first
row with a sample, read from its text as an exact decimal (``1700000000.003`` is
1700000000003000000 ns, not the nearest float's nanoseconds).

Errors (:class:`~wmr_limit.errors.LogReadError`, naming the line and column)
    no time column, missing command columns, duplicate columns, steer_/drive_ columns for
    wheels the robot does not have, a PlotJuggler joint-state topic lacking some of the
    robot's joints, a row with a different number of cells than the header, a cell that is
    not a number, NaN or infinite values (leave the cell empty instead), values beyond the
    bounds of :mod:`wmr_limit.io.base` (|t| > 1e11 s, |vx|, |vy|, |omega|, |drive| > 1e20,
    |steer| > 1000 rad: a unit mix-up or a damaged file), a command with only some of vx,
    vy, omega, and time going backwards.  A bad ``columns`` map is a
    :class:`~wmr_limit.errors.ConfigError` naming ``columns``.
"""

from __future__ import annotations

import csv
import decimal
import itertools
import math
import re
import statistics
import time
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, TextIO, get_args

from wmr_limit.errors import ConfigError, LogReadError
from wmr_limit.io._logfile import LogFile, ReaderFiles
from wmr_limit.io.base import (
    MAX_ABS_SPEED,
    MAX_ABS_STEER,
    MAX_ABS_TIME,
    CommandSample,
    LogFormat,
    LogInfo,
    Sample,
    TopicInfo,
    WheelSample,
    printable,
)
from wmr_limit.robot import Robot

__all__ = [
    "DELIMITERS",
    "TIME_UNITS",
    "CsvHeader",
    "CsvLogReader",
    "CsvOptions",
    "TimeUnit",
    "detect_time_unit",
    "find_time_column",
    "parse_columns",
    "sniff_header",
]

TimeUnit = Literal["s", "ms", "us", "ns"]
TIME_UNITS: tuple[TimeUnit, ...] = get_args(TimeUnit)
#: Units per second of each time unit (an integer, so that integer times divide exactly).
_PER_SECOND: Mapping[str, int] = {"s": 1, "ms": 1_000, "us": 1_000_000, "ns": 1_000_000_000}
_UNIT_NAMES: Mapping[str, TimeUnit] = {
    **{unit: unit for unit in TIME_UNITS},
    "sec": "s",
    "µs": "us",
}
DELIMITERS = (",", ";", "\t")

_COMMAND_COLUMNS = ("vx", "vy", "omega")
_DEFAULT_CMD_TOPIC = "/cmd_vel"
_DEFAULT_STATE_TOPIC = "/joint_states"
_TWIST_FIELDS = ("linear/x", "linear/y", "angular/z")
#: Time column names that say their unit: seconds by convention.
_SECONDS_NAMES = ("t", "__time")
_TIME_NAME = re.compile(
    r"^(?P<base>t|time|timestamp|stamp|__time)"
    r"(?:[_ ]?(?P<suffix>s|sec|ms|us|µs|ns)|\s*[\[(](?P<bracket>s|sec|ms|us|µs|ns)[\])])?$",
    re.IGNORECASE,
)
#: Preference among several time columns: wmr-limit's, PlotJuggler's, then the others.
_TIME_PREFERENCE = ("t", "__time", "time", "timestamp", "stamp")
_SNIFF_ROWS = 200
_LISTED_COLUMNS = 10
_DECIMAL_COMMA = re.compile(r"^\s*[+-]?\d*,\d+(?:[eE][+-]?\d+)?\s*$")
# Plausible steps between rows of a log, s (1 Hz .. 10 kHz), and epoch times (2000-2100).
_STEP_RANGE = (1e-4, 1.0)
_EPOCH_RANGE = (946_684_800.0, 4_102_444_800.0)


# -- options ----------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class CsvOptions:
    """How to read a CSV whose columns or time unit are not wmr-limit's own.

    Attributes:
        columns: (role, column name) pairs: roles are ``t``, ``vx``, ``vy``, ``omega``,
            ``steer_<wheel>`` and ``drive_<wheel>``; see :func:`parse_columns`.
        time_unit: the unit of the time column (``s``, ``ms``, ``us``, ``ns``); None: from
            the column's name, else detected.
    """

    columns: tuple[tuple[str, str], ...] = ()
    time_unit: TimeUnit | None = None

    @classmethod
    def parse(cls, columns: str | None = None, time_unit: str | None = None) -> CsvOptions:
        """From the command line's ``--columns`` and ``--time-unit`` texts.

        Raises:
            ConfigError: a malformed map (key ``columns``) or an unknown unit (``time_unit``).
        """
        unit = _UNIT_NAMES.get(time_unit) if time_unit is not None else None
        if time_unit is not None and unit is None:
            raise ConfigError(
                f"must be one of {', '.join(TIME_UNITS)}, got {time_unit!r}", key="time_unit"
            )
        return cls(parse_columns(columns) if columns else (), unit)


def parse_columns(text: str) -> tuple[tuple[str, str], ...]:
    """``t=__time,vx=/cmd_vel/linear/x`` as ((role, column), ...).

    Raises:
        ConfigError: (key ``columns``) an item without ``=``, an empty role or column, a role
            given twice, or a role that is none of t, vx, vy, omega, steer_*, drive_*.
    """
    pairs: list[tuple[str, str]] = []
    for item in (part.strip() for part in text.split(",")):
        if not item:
            continue
        role, equals, column = (s.strip() for s in item.partition("="))
        if not equals or not role or not column:
            raise ConfigError(
                f"'{printable(item)}' is not ROLE=COLUMN; give e.g. t=__time,vx=/cmd_vel/linear/x",
                key="columns",
            )
        if role not in ("t", *_COMMAND_COLUMNS) and not role.startswith(("steer_", "drive_")):
            raise ConfigError(
                f"unknown role '{printable(role)}'; roles are t, vx, vy, omega, steer_<wheel>"
                " and drive_<wheel>",
                key="columns",
            )
        if any(role == r for r, _ in pairs):
            raise ConfigError(f"role '{printable(role)}' is given twice", key="columns")
        pairs.append((role, column))
    return tuple(pairs)


# -- the header -------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class CsvHeader:
    """The header row of a CSV text, and the separator it uses."""

    delimiter: str
    names: tuple[str, ...]
    #: The header's line number (1-based, after comments, blank lines and ``sep=``).
    line: int


def sniff_header(text: str) -> CsvHeader | None:
    """The header of CSV ``text`` (the start of the file is enough): the first line that is
    not blank, a ``#`` comment or Excel's ``sep=X``, split at the separator that gives the
    most columns.  None when there is no such line or it is not valid CSV."""
    delimiter = None
    for number, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if not stripped or stripped.startswith("#"):
            continue
        if number == 1 and _is_sep(stripped):
            delimiter = stripped[4]
            continue
        if delimiter is None:
            delimiter = max(DELIMITERS, key=lambda d: (line.count(d), d == ","))
        try:
            cells = next(csv.reader([line], delimiter=delimiter))
        except (csv.Error, StopIteration):
            return None
        return CsvHeader(delimiter, tuple(c.strip() for c in cells), number)
    return None


def _time_unit_in_name(name: str) -> TimeUnit | None:
    match = _TIME_NAME.match(name)
    if match is None:
        return None
    unit = (match["suffix"] or match["bracket"] or "").lower()
    if unit:
        return _UNIT_NAMES[unit]
    return "s" if name in _SECONDS_NAMES else None


def find_time_column(names: Sequence[str], options: CsvOptions | None = None) -> str | None:
    """The time column of a header: the one ``options`` maps to ``t``, else the recognised
    time column (``t``, ``__time``, ``time``, ``timestamp``, ``stamp``, with or without a
    unit in the name) that comes first in that order of preference; None when there is none."""
    mapped = dict(options.columns if options is not None else ()).get("t")
    if mapped is not None:
        return mapped if mapped in names else None
    found = [n for n in names if _TIME_NAME.match(n)]
    if not found:
        return None

    def preference(name: str) -> tuple[int, int]:
        match = _TIME_NAME.match(name)
        assert match is not None
        base = name if name in _SECONDS_NAMES else match["base"].lower()
        return _TIME_PREFERENCE.index(base), names.index(name)

    return min(found, key=preference)


def detect_time_unit(values: Sequence[float]) -> tuple[TimeUnit | None, str]:
    """The unit of a time column from its first values, and how it was told (for a message).

    Epoch times (2000 to 2100) fix the unit by their size; a relative time by the unit in
    which the median step between rows is that of a log (0.1 ms to 1 s).  Returns
    (None, why) when the values do not tell, e.g. integer steps of 1 (1 s? 1 ms?).
    """
    finite = [v for v in values if math.isfinite(v)]
    if not finite:
        return None, "no time values to tell the unit from"
    steps = [b - a for a, b in itertools.pairwise(finite) if b > a]
    step = statistics.median(steps) if steps else None
    first = finite[0]
    for unit in TIME_UNITS:
        seconds = first / _PER_SECOND[unit]
        plausible_step = step is None or 1e-6 <= step / _PER_SECOND[unit] <= 60.0
        if _EPOCH_RANGE[0] <= seconds <= _EPOCH_RANGE[1] and plausible_step:
            when = time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime(seconds))
            return unit, f"epoch times in {unit}, from {when} UTC"
    if step is None:
        return None, "fewer than two distinct times to tell the unit from"
    fits = [u for u in TIME_UNITS if _STEP_RANGE[0] <= step / _PER_SECOND[u] <= _STEP_RANGE[1]]
    if len(fits) > 1 and any(v != int(v) for v in finite):
        fits = fits[:1]  # fractional values: the coarsest unit (s, or ms), never an integer clock
    if len(fits) == 1:
        return fits[0], f"relative times, rows {step:g} {fits[0]} apart"
    guesses = " or ".join(f"{step / _PER_SECOND[u]:g} s" for u in fits) or "no log's step"
    return None, f"rows {step:g} apart could be {guesses}"


# -- the layout -------------------------------------------------------------------------------


class _Layout:
    """Which column index holds what, from the header row (checked: errors name its line)."""

    def __init__(
        self,
        header: Sequence[str],
        robot: Robot,
        path: Path,
        *,
        options: CsvOptions,
        cmd_topic: str | None,
        state_topic: str | None,
        line: int,
    ) -> None:
        names = [name.strip() for name in header]
        self.names = names
        self.path = path
        self.where = f"line {line}"
        #: The names as messages show them (control characters escaped).
        self.shown = [printable(name) for name in names]
        seen = _column_indices(names, self.shown, path, self.where)
        self.seen = seen
        mapped = dict(options.columns)
        self._check_mapped(mapped, robot)
        time_name = find_time_column(names, options)
        if time_name is None:
            raise self._no_time_column(mapped)
        self.time_name = time_name
        self.t = seen[time_name]
        self.cmd_topic = cmd_topic or _DEFAULT_CMD_TOPIC
        self.state_topic = state_topic or _DEFAULT_STATE_TOPIC
        self.used_topics: list[str] = []
        self.command = self._command_columns(mapped, explicit=cmd_topic is not None)
        wheel_names = robot.wheel_names
        _check_wheel_columns(names, wheel_names, mapped, path, self.where)
        steer, drive = self._wheel_columns(mapped, robot, explicit=state_topic is not None)
        self.steer = tuple(steer)
        self.drive = tuple(drive)
        self.wheel_cells = tuple(i for i in self.steer + self.drive if i >= 0)
        self.wheels_present = tuple(
            w
            for w, s, d in zip(wheel_names, self.steer, self.drive, strict=True)
            if s >= 0 or d >= 0
        )
        used = {self.t, *self.command, *self.wheel_cells}
        roles: dict[int, str] = {}
        for role, index in (
            ("t", self.t),
            *zip(_COMMAND_COLUMNS, self.command, strict=True),
            *((f"steer_{w}", i) for w, i in zip(wheel_names, self.steer, strict=True)),
            *((f"drive_{w}", i) for w, i in zip(wheel_names, self.drive, strict=True)),
        ):
            if index < 0:
                continue
            if index in roles:
                raise LogReadError(
                    f"column '{self.shown[index]}' is given for both {roles[index]} and {role};"
                    " give each role its own column (`columns`)",
                    path=path,
                    where=self.where,
                )
            roles[index] = role
        self.roles = roles
        self.ignored = tuple(n for i, n in enumerate(names) if i not in used)
        self.ignored_cells = tuple(i for i in range(len(names)) if i not in used)

    def _check_mapped(self, mapped: Mapping[str, str], robot: Robot) -> None:
        for role, column in mapped.items():
            if role.startswith(("steer_", "drive_")) and role.split("_", 1)[1] not in (
                robot.wheel_names
            ):
                raise ConfigError(
                    f"role '{printable(role)}' names a wheel the robot does not have; its wheels"
                    f" are {', '.join(robot.wheel_names)}",
                    key="columns",
                )
            if column not in self.seen:
                raise LogReadError(
                    f"column '{printable(column)}', given for {role} (`columns`), is not in the"
                    f" header (found: {printable(', '.join(self.names), 200) or 'nothing'})",
                    path=self.path,
                    where=self.where,
                )

    def _no_time_column(self, mapped: Mapping[str, str]) -> LogReadError:
        return LogReadError(
            f"no time column in the header (found:"
            f" {printable(', '.join(self.names), 200) or 'nothing'}); the first row must name"
            " the columns: t in seconds (or time, timestamp, __time, time_ns, ...), vx, vy"
            " and omega; or name yours with `columns` (e.g. t=my_time)",
            path=self.path,
            where=self.where,
        )

    def _column(self, role: str, mapped: Mapping[str, str]) -> int:
        """The index of ``role``'s column: the mapped one, else the column of that name
        unless the map gives it to another role; -1 when there is none."""
        if role in mapped:
            return self.seen[mapped[role]]
        if role in mapped.values():
            return -1
        return self.seen.get(role, -1)

    def _command_columns(self, mapped: Mapping[str, str], *, explicit: bool) -> tuple[int, ...]:
        seen = self.seen
        found = {c: self._column(c, mapped) for c in _COMMAND_COLUMNS}
        own = {c: i for c, i in found.items() if i >= 0}
        if len(own) == len(_COMMAND_COLUMNS):
            return tuple(own[c] for c in _COMMAND_COLUMNS)
        twist = _twist_columns(self.names, self.cmd_topic)
        if twist is not None and not own:
            self.used_topics.append(self.cmd_topic)
            return tuple(seen[name] for name in twist)
        if own:
            missing = [c for c in _COMMAND_COLUMNS if c not in own]
            raise LogReadError(
                f"missing command column(s) {', '.join(missing)}; a command needs vx, vy and"
                " omega (write 0 for an axis the robot does not use)",
                path=self.path,
                where=self.where,
            )
        topics = _twist_topics(self.names)
        if topics and not explicit:
            hint = (
                f"; the file has the Twist columns of {', '.join(map(printable, topics))}:"
                " pass `cmd_topic` to read one"
            )
        elif explicit:
            hint = (
                f"; there are no columns {self.cmd_topic}/linear/x, .../linear/y,"
                f" .../angular/z (`cmd_topic` is {printable(self.cmd_topic)})"
            )
        else:
            hint = ""
        raise LogReadError(
            f"no command columns (found: {printable(', '.join(self.names), 200)}); a CSV log"
            " needs vx, vy (m/s) and omega (rad/s), PlotJuggler's /cmd_vel/linear/x,"
            " /cmd_vel/linear/y and /cmd_vel/angular/z, or yours named with `columns`"
            f" (vx=...,vy=...,omega=...){hint}",
            path=self.path,
            where=self.where,
        )

    def _wheel_columns(
        self, mapped: Mapping[str, str], robot: Robot, *, explicit: bool
    ) -> tuple[list[int], list[int]]:
        seen = self.seen
        steer: list[int] = []
        drive: list[int] = []
        for wheel in robot.wheels:
            for role, into in ((f"steer_{wheel.name}", steer), (f"drive_{wheel.name}", drive)):
                into.append(self._column(role, mapped))
        if any(i >= 0 for i in steer + drive):
            return steer, drive
        prefix = f"{self.state_topic}/"
        joints = {
            n[len(prefix) :].rsplit("/", 1)[0]
            for n in self.names
            if n.startswith(prefix) and n.rsplit("/", 1)[-1] in ("position", "velocity", "effort")
        }
        if not joints:
            if explicit:
                raise LogReadError(
                    f"no columns of the joint-state topic {printable(self.state_topic)}"
                    f" (`state_topic`), such as {printable(self.state_topic)}/<joint>/position",
                    path=self.path,
                    where=self.where,
                )
            return steer, drive
        wanted = [(w.steer_joint, "position") for w in robot.wheels]
        wanted += [(w.drive_joint, "velocity") for w in robot.wheels]
        missing = [f"{j}/{field}" for j, field in wanted if f"{prefix}{j}/{field}" not in seen]
        if missing:
            raise LogReadError(
                f"the {printable(self.state_topic)} columns lack"
                f" {printable(', '.join(missing), 200)}; joints in the file:"
                f" {printable(', '.join(sorted(joints)), 200)}; set"
                " steer_joint and drive_joint of each [[wheels]] in the robot file to these"
                " names, or map the columns with `columns` (steer_<wheel>=..., drive_<wheel>=...)",
                path=self.path,
                where=self.where,
            )
        self.used_topics.append(self.state_topic)
        steer = [seen[f"{prefix}{w.steer_joint}/position"] for w in robot.wheels]
        drive = [seen[f"{prefix}{w.drive_joint}/velocity"] for w in robot.wheels]
        return steer, drive


def _twist_columns(names: Sequence[str], topic: str) -> tuple[str, ...] | None:
    """PlotJuggler's vx, vy, omega column names of a Twist (or TwistStamped) topic."""
    for middle in ("/", "/twist/"):
        columns = tuple(f"{topic}{middle}{field}" for field in _TWIST_FIELDS)
        if all(c in names for c in columns):
            return columns
    return None


def _twist_topics(names: Sequence[str]) -> list[str]:
    """Topics with PlotJuggler Twist columns in the header."""
    topics = []
    for name in names:
        for middle in ("/twist/", "/"):
            suffix = f"{middle}linear/x"
            if name.endswith(suffix):
                topic = name[: -len(suffix)]
                if topic and _twist_columns(names, topic) is not None and topic not in topics:
                    topics.append(topic)
                break
    return topics


def _column_indices(
    names: Sequence[str], shown: Sequence[str], path: Path, where: str
) -> dict[str, int]:
    """Column name -> index; a name given twice is an error."""
    seen: dict[str, int] = {}
    for index, name in enumerate(names):
        if name and name in seen:
            raise LogReadError(
                f"column '{shown[index]}' appears twice (columns {seen[name] + 1} and"
                f" {index + 1}); give every column its own name",
                path=path,
                where=where,
            )
        seen[name] = index
    return seen


def _check_wheel_columns(
    names: Sequence[str],
    wheel_names: Sequence[str],
    mapped: Mapping[str, str],
    path: Path,
    where: str,
) -> None:
    """The steer_/drive_ columns; one naming a wheel the robot does not have is an error
    (unless the ``columns`` map gives it another role)."""
    taken = set(mapped.values())
    wheel_columns = [n for n in names if n.startswith(("steer_", "drive_")) and n not in taken]
    unknown = [n for n in wheel_columns if n.split("_", 1)[1] not in wheel_names]
    if unknown:
        raise LogReadError(
            f"column(s) {printable(', '.join(unknown), 200)} name wheels the robot does not"
            f" have; the robot's wheels are {', '.join(wheel_names)} and the file's wheel"
            f" columns are {printable(', '.join(wheel_columns), 200)}; rename the columns or"
            " use the robot description the log was recorded with",
            path=path,
            where=where,
        )


# -- the reader -------------------------------------------------------------------------------


class CsvLogReader(ReaderFiles):
    """Streams a CSV log (see the module docstring for the columns and the errors).

    The file is opened once, here, and read through that handle by every :meth:`samples` and
    :meth:`info` call until :meth:`close` (or the end of a ``with`` block).

    Args:
        path: the CSV file.
        robot: gives the wheel names that steer_/drive_ columns may use, the joint names of
            PlotJuggler columns, and their order.
        strict: a skipped row (only ``t``) is an error instead of a warning.
        notes: extra notes for :meth:`info` (e.g. from format detection).
        file: ``path`` already opened (as :func:`~wmr_limit.io.detect.open_log` passes it);
            the reader owns it from here on and closes it.
        options: the column map and time unit (:class:`CsvOptions`).
        cmd_topic: the Twist topic of PlotJuggler columns (default ``/cmd_vel``); noted as
            ignored when the file has wmr-limit's own columns.
        state_topic: the JointState topic of PlotJuggler columns (default ``/joint_states``).

    Raises:
        LogReadError: the file cannot be read or its header is unusable, or the time unit
            cannot be told.
        ConfigError: a ``columns`` role names a wheel the robot does not have.
    """

    def __init__(
        self,
        path: Path | str,
        robot: Robot,
        *,
        strict: bool = False,
        notes: Sequence[str] = (),
        file: LogFile | None = None,
        options: CsvOptions | None = None,
        cmd_topic: str | None = None,
        state_topic: str | None = None,
    ) -> None:
        self.path = Path(path)
        self.format: LogFormat = "csv"
        self.warnings: list[str] = []
        self.robot = robot
        self._strict = strict
        self._notes = list(notes)
        self._options = options if options is not None else CsvOptions()
        self._file = file if file is not None else _open(self.path)
        self._open_files = [self._file]
        self._end_ns: int | None = None
        try:
            header = self._header()
            self._layout = _Layout(
                header.names,
                robot,
                self.path,
                options=self._options,
                cmd_topic=cmd_topic,
                state_topic=state_topic,
                line=header.line,
            )
            self._time_unit = self._unit()
        except BaseException:
            self.close()
            raise
        layout = self._layout
        self.command_topic = (
            layout.cmd_topic if layout.cmd_topic in layout.used_topics else "columns"
        )
        self.command_type = ",".join(layout.names[i] for i in layout.command)
        self.has_wheel_states = bool(layout.wheel_cells)
        unused = [
            option
            for option, value, topic in (
                ("cmd_topic", cmd_topic, layout.cmd_topic),
                ("state_topic", state_topic, layout.state_topic),
            )
            if value and topic not in layout.used_topics
        ]
        if unused:
            self._notes.append(
                f"{' and '.join(unused)} ignored: the columns are not PlotJuggler's of that topic"
            )

    def _header(self) -> CsvHeader:
        """The header row, however long (the lines before it: blank, comments, ``sep=``)."""
        lines: list[str] = []
        with self._file.text() as handle:
            try:
                for line in handle:
                    stripped = line.strip()
                    if not stripped or stripped.startswith("#"):
                        lines.append("\n")  # keeps the line numbers
                        continue
                    lines.append(line)
                    if not (len(lines) == 1 and _is_sep(stripped)):
                        break
            except UnicodeDecodeError as err:
                raise LogReadError(
                    f"not UTF-8 text ({err.reason}); save the CSV as UTF-8",
                    path=self.path,
                    where=f"line {len(lines) + 1}",
                ) from err
        header = sniff_header("".join(lines))
        if header is None:
            raise LogReadError(
                "the file is empty; a CSV log needs a header row (t, vx, vy, omega, ...)",
                path=self.path,
            )
        self._delimiter = header.delimiter
        self._decimal_comma = False
        return header

    def _unit(self) -> TimeUnit:
        """The time column's unit (see the module docstring); also notes how it was told, and
        whether the file uses decimal commas."""
        layout = self._layout
        name = layout.time_name
        given = self._options.time_unit
        in_name = _time_unit_in_name(name)
        cells: list[str] = []
        numeric: list[str] = []
        for _, row in self._data_rows(limit=_SNIFF_ROWS):
            if len(row) > layout.t:
                cells.append(row[layout.t].strip())
            numeric += [c for c in row if c.strip()]
        if self._delimiter != "," and any(_DECIMAL_COMMA.match(c) for c in numeric):
            self._decimal_comma = True
            self._notes.append("decimal commas read as decimal points")
        if self._delimiter != ",":
            self._notes.append(f"cells separated by {'tab' if self._delimiter == chr(9) else ';'}")
        shown = printable(name)
        if given is not None:
            self._notes.append(f"time column '{shown}' in {given} (given)")
            return given
        if in_name is not None:
            if name not in ("t",):
                self._notes.append(f"time column '{shown}' in {in_name} (by its name)")
            return in_name
        values: list[float] = []
        for cell in cells:
            try:
                values.append(float(self._plain(cell)))
            except ValueError:
                break
        unit, how = detect_time_unit(values)
        if unit is None:
            if not values:
                # No rows to judge (or a bad first cell, which reading will report): seconds.
                return "s"
            raise LogReadError(
                f"cannot tell the unit of time column '{shown}': {how}; give it with"
                f" `time_unit` ({', '.join(TIME_UNITS)})",
                path=self.path,
                where=f"column '{shown}'",
            )
        self._notes.append(f"time column '{shown}' in {unit} (detected: {how})")
        return unit

    def _plain(self, text: str) -> str:
        return text.replace(",", ".") if self._decimal_comma else text

    def _rows(self, handle: TextIO) -> Iterator[tuple[int, list[str]]]:
        """(line number, cells) of the non-blank, non-comment rows; read errors raise."""
        reader = csv.reader(handle, delimiter=self._delimiter)
        line = 0
        try:
            for row in reader:
                line = reader.line_num
                if not row or (len(row) == 1 and not row[0].strip()):
                    continue
                if row[0].lstrip().startswith("#"):
                    continue
                if line == 1 and _is_sep(self._delimiter.join(row)):
                    continue
                yield line, row
        except UnicodeDecodeError as err:
            raise LogReadError(
                f"not UTF-8 text ({err.reason}); save the CSV as UTF-8",
                path=self.path,
                where=f"after line {line}",
            ) from err
        except csv.Error as err:
            raise LogReadError(
                f"not valid CSV ({err})", path=self.path, where=f"line {line + 1}"
            ) from err

    def _data_rows(self, limit: int | None = None) -> Iterator[tuple[int, list[str]]]:
        """The rows after the header (at most ``limit``)."""
        with self._file.text() as handle:
            rows = self._rows(handle)
            next(rows, None)  # the header, checked in __init__
            for count, item in enumerate(rows):
                if limit is not None and count >= limit:
                    return
                yield item

    def samples(self) -> Iterator[Sample]:
        """Stream the rows' commands and wheel states, in row order."""
        self.warnings.clear()
        only_t = 0
        first_only_t = 0
        for sample_or_skip in self._parse():
            if sample_or_skip is None:
                continue
            if isinstance(sample_or_skip, int):
                if self._strict:
                    raise LogReadError(
                        "row has only t, no command or wheel value (strict mode; without it"
                        " such rows are skipped with a warning)",
                        path=self.path,
                        where=f"line {sample_or_skip}",
                    )
                only_t += 1
                first_only_t = first_only_t or sample_or_skip
                continue
            yield sample_or_skip
        if only_t:
            self.warnings.append(
                f"{self.path.name}: skipped {only_t} rows with only t (first at line"
                f" {first_only_t})"
            )

    def _parse(self) -> Iterator[Sample | int | None]:
        """Samples; the line number of each row that has only t; None for a row whose values
        are all in ignored columns.  Sets ``start_ns`` at the first row with a sample and
        ``_end_ns`` at the end (exact, from the cells' text)."""
        self._check_open()
        parse = _RowParser(self._layout, self.path, self._time_unit, self._decimal_comma)
        ignored = self._layout.ignored_cells
        t_at = self._layout.t
        last_text: str | None = None
        last_t = 0.0
        self.start_ns = None
        for line, row in self._data_rows():
            t = parse.time(line, row)
            command = parse.command(line, row, t)
            if command is not None:
                yield command
            wheels = parse.wheels(line, row, t)
            if wheels is not None:
                yield wheels
            elif command is None:
                yield None if any(row[i].strip() for i in ignored) else line
                continue
            if last_text is None:
                self.start_ns = parse.exact_ns(row[t_at], t)
            last_text = row[t_at]
            last_t = t
        self._end_ns = None if last_text is None else parse.exact_ns(last_text, last_t)

    def info(self) -> LogInfo:
        """Counts and time ranges of the commands and wheel states (reads the whole file)."""
        counts = {"cmd": 0, "wheel": 0}
        firsts: dict[str, float] = {}
        lasts: dict[str, float] = {}
        for sample in self._parse():
            if sample is None or isinstance(sample, int):
                continue
            kind = "cmd" if isinstance(sample, CommandSample) else "wheel"
            counts[kind] += 1
            firsts.setdefault(kind, sample.t)
            lasts[kind] = sample.t
        layout = self._layout
        topics = [
            TopicInfo(
                name=",".join(layout.names[i] for i in layout.command),
                message_type="command columns",
                encoding="csv",
                count=counts["cmd"],
                first_time=firsts.get("cmd"),
                last_time=lasts.get("cmd"),
            )
        ]
        if layout.wheel_cells:
            topics.append(
                TopicInfo(
                    name=(
                        "steer_*,drive_*"
                        if layout.state_topic not in layout.used_topics
                        else f"{layout.state_topic}/*/position,velocity"
                    ),
                    message_type="wheel columns",
                    encoding="csv",
                    count=counts["wheel"],
                    first_time=firsts.get("wheel"),
                    last_time=lasts.get("wheel"),
                )
            )
        notes = list(self._notes)
        if layout.ignored:
            names = [n or "(unnamed)" for n in layout.ignored]
            shown = printable(", ".join(names[:_LISTED_COLUMNS]), 600)
            if len(names) > _LISTED_COLUMNS:
                notes.append(f"ignored {len(names)} columns: {shown}, ...")
            else:
                notes.append(f"ignored columns: {shown}")
        return LogInfo(
            path=self.path,
            format="csv",
            topics=tuple(topics),
            wheel_names=layout.wheels_present,
            start_time=min(firsts.values()) if firsts else None,
            end_time=max(lasts.values()) if lasts else None,
            notes=tuple(notes),
            start_ns=self.start_ns if firsts else None,
            end_ns=self._end_ns if lasts else None,
        )


def _is_sep(line: str) -> bool:
    """Excel's ``sep=X`` first line."""
    line = line.strip()
    return line.lower().startswith("sep=") and len(line) == 5


def _open(path: Path) -> LogFile:
    try:
        return LogFile(path)
    except OSError as err:
        raise LogReadError(f"cannot open the file: {err.strerror}", path=path) from err


class _RowParser:
    """The checks and conversions of one pass over the data rows (see the module docstring).

    Each method raises :class:`LogReadError` naming the line and column.
    """

    __slots__ = (
        "command_at",
        "decimal_comma",
        "drive_at",
        "path",
        "per_second",
        "previous",
        "shown",
        "steer_at",
        "t_at",
        "t_name",
        "wheel_cells",
    )

    def __init__(self, layout: _Layout, path: Path, unit: TimeUnit, decimal_comma: bool) -> None:
        self.path = path
        self.shown = layout.shown
        self.t_at = layout.t
        self.t_name = layout.shown[layout.t]
        self.steer_at = layout.steer
        self.drive_at = layout.drive
        self.wheel_cells = layout.wheel_cells
        self.previous = -math.inf  # t of the row before, s
        self.command_at = layout.command
        self.per_second = _PER_SECOND[unit]
        self.decimal_comma = decimal_comma

    def time(self, line: int, row: list[str]) -> float:
        """The row's t (s), after checking its width and that time does not go back."""
        if len(row) != len(self.shown):
            hint = (
                " (decimal commas in a comma-separated file? save it with '.' as the decimal"
                " mark, or with ';' between cells)"
                if len(row) > len(self.shown)
                else ""
            )
            raise LogReadError(
                f"the row has {len(row)} cells, the header {len(self.shown)} columns; every row"
                f" needs one cell per column (empty cells are fine){hint}",
                path=self.path,
                where=f"line {line}",
            )
        cell = row[self.t_at]
        if not cell.strip():
            raise LogReadError(
                f"{self.t_name} is empty; every row needs its time",
                path=self.path,
                where=f"line {line}, column '{self.t_name}'",
            )
        t = self.seconds(cell, line)
        if t < self.previous:
            raise LogReadError(
                f"t = {t!r} s is earlier than the row before ({self.previous!r} s); sort the"
                " rows by time",
                path=self.path,
                where=f"line {line}, column '{self.t_name}'",
            )
        self.previous = t
        return t

    def exact_ns(self, cell: str, seconds: float) -> int:
        """The time cell (already read as ``seconds``) in integer ns, exactly: the decimal
        text in its unit, not the nearest float's nanoseconds."""
        text = cell.strip().replace(",", ".") if self.decimal_comma else cell.strip()
        try:
            exact = decimal.Decimal(text) * (1_000_000_000 // self.per_second)
            return int(exact.to_integral_value(rounding=decimal.ROUND_HALF_EVEN))
        except (decimal.InvalidOperation, ValueError, OverflowError):
            return round(seconds * 1e9)

    def seconds(self, cell: str, line: int) -> float:
        """The time cell in seconds; integer counts of ms, us or ns divide exactly."""
        per_second = self.per_second
        if per_second == 1:
            return self.number(cell, line, self.t_at, MAX_ABS_TIME)
        text = cell.strip()
        try:
            value = int(text) / per_second
        except ValueError:
            value = self.number(cell, line, self.t_at, math.inf) / per_second
        if not -MAX_ABS_TIME <= value <= MAX_ABS_TIME:
            raise LogReadError(
                _out_of_bounds(cell, value, MAX_ABS_TIME),
                path=self.path,
                where=f"line {line}, column '{self.t_name}'",
            )
        return value

    def command(self, line: int, row: list[str], t: float) -> CommandSample | None:
        """The row's command, or None when vx, vy and omega are all empty."""
        vx_at, vy_at, omega_at = self.command_at
        vx, vy, omega = row[vx_at].strip(), row[vy_at].strip(), row[omega_at].strip()
        if not (vx or vy or omega):
            return None
        for text, column in ((vx, vx_at), (vy, vy_at), (omega, omega_at)):
            if not text:
                raise LogReadError(
                    "the row has a command but this cell is empty; give vx, vy and omega together",
                    path=self.path,
                    where=f"line {line}, column '{self.shown[column]}'",
                )
        number = self.number
        return CommandSample(
            t, number(vx, line, vx_at), number(vy, line, vy_at), number(omega, line, omega_at)
        )

    def wheels(self, line: int, row: list[str], t: float) -> WheelSample | None:
        """The row's wheel states (NaN for empty cells), or None when all are empty."""
        cells = self.wheel_cells
        if not cells or not any(row[i].strip() for i in cells):
            return None
        number, nan = self.number, math.nan
        steer = tuple(
            number(row[i], line, i, MAX_ABS_STEER) if i >= 0 and row[i].strip() else nan
            for i in self.steer_at
        )
        drive = tuple(
            number(row[i], line, i) if i >= 0 and row[i].strip() else nan for i in self.drive_at
        )
        return WheelSample(t, steer, drive)

    def number(self, text: str, line: int, column: int, bound: float = MAX_ABS_SPEED) -> float:
        """The cell as a float within +-``bound``."""
        try:
            value = float(text.replace(",", ".") if self.decimal_comma else text)
        except ValueError as err:
            hint = (
                " (thousands separators? save numbers without them)"
                if "." in text and "," in text
                else ""
            )
            raise LogReadError(
                f"'{printable(text.strip())}' is not a number{hint}",
                path=self.path,
                where=f"line {line}, column '{self.shown[column]}'",
            ) from err
        if not -bound <= value <= bound:
            raise LogReadError(
                _out_of_bounds(text, value, bound),
                path=self.path,
                where=f"line {line}, column '{self.shown[column]}'",
            )
        return value


def _out_of_bounds(text: str, value: float, bound: float) -> str:
    """The message for a cell that is NaN, infinite or beyond its bound."""
    shown = printable(text.strip())
    if not math.isfinite(value):
        return f"value {shown} is not finite; leave the cell empty when there is no sample"
    if bound == MAX_ABS_TIME:
        return (
            f"t = {shown} is beyond +-{bound:g} s; give t in seconds, or its unit with"
            f" `time_unit` ({', '.join(TIME_UNITS)}: a time in ns or ms?)"
        )
    if bound == MAX_ABS_STEER:
        return (
            f"steering angle {shown} is beyond +-{bound:g} rad; give angles in rad (a unit"
            " mix-up or a damaged file?)"
        )
    return (
        f"value {shown} is beyond +-{bound:g} (m/s, rad/s); give speeds in SI units (a unit"
        " mix-up or a damaged file?)"
    )
