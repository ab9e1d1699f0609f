"""CSV logs: a header row, then one row per time; streamed with the stdlib :mod:`csv` module.

Columns (names are matched after stripping spaces; order is free)
    ``t``
        time in s, required in every row; rows must be in non-decreasing time.
    ``vx``, ``vy`` (m/s), ``omega`` (rad/s)
        the desired chassis command, REP 103 robot frame.  All three columns are required.
    ``steer_<wheel>`` (rad), ``drive_<wheel>`` (wheel angular speed, rad/s)
        optional measured wheel states, ``<wheel>`` being a wheel name of the robot.
    anything else
        ignored (listed in :meth:`CsvLogReader.info` notes).

Rows
    An empty cell means "no sample of that stream in this row".  A row with any of vx, vy,
    omega non-empty gives a :class:`~wmr_limit.io.base.CommandSample` (then all three must be
    there); a row with any steer_/drive_ cell non-empty gives a
    :class:`~wmr_limit.io.base.WheelSample`, NaN for the wheels without a value.  A row with
    both gives the command first.  Rows with only ``t`` are skipped (a warning counts them),
    as are blank lines and lines starting with ``#``.

The log's start (:attr:`~wmr_limit.io.base.LogReader.start_ns`) is the ``t`` of the first
row with a sample, read from its text as an exact decimal (``1700000000.003`` is
1700000000003000000 ns, not the nearest float's nanoseconds).

Errors (:class:`~wmr_limit.errors.LogReadError`, naming the line and column)
    no ``t`` column, missing command columns, duplicate columns, steer_/drive_ columns for
    wheels the robot does not have, a row with a different number of cells than the header,
    a cell that is not a number, NaN or infinite values (leave the cell empty instead), values
    beyond the bounds of :mod:`wmr_limit.io.base` (|t| > 1e11 s, |vx|, |vy|, |omega|,
    |drive| > 1e20, |steer| > 1000 rad: a unit mix-up or a damaged file), a command
    with only some of vx, vy, omega, and time going backwards.
"""

from __future__ import annotations

import csv
import decimal
import math
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import TextIO

from wmr_limit.errors import LogReadError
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

__all__ = ["CsvLogReader"]

_COMMAND_COLUMNS = ("vx", "vy", "omega")


class _Layout:
    """Which column index holds what, from the header row (checked: errors name line 1)."""

    def __init__(self, header: Sequence[str], robot: Robot, path: Path) -> None:
        names = [name.strip() for name in header]
        self.names = names
        #: The names as messages show them (control characters escaped).
        self.shown = [printable(name) for name in names]
        seen = _column_indices(names, self.shown, path)
        _check_command_columns(names, seen, path)
        wheel_names = robot.wheel_names
        wheel_columns = _wheel_columns(names, wheel_names, path)
        self.t = seen["t"]
        self.command = tuple(seen[c] for c in _COMMAND_COLUMNS)
        self.steer = tuple(seen.get(f"steer_{w}", -1) for w in wheel_names)
        self.drive = tuple(seen.get(f"drive_{w}", -1) for w in wheel_names)
        self.wheel_cells = tuple(i for i in self.steer + self.drive if i >= 0)
        self.wheels_present = tuple(
            w
            for w, s, d in zip(wheel_names, self.steer, self.drive, strict=True)
            if s >= 0 or d >= 0
        )
        known = {"t", *_COMMAND_COLUMNS, *wheel_columns}
        self.ignored = tuple(n for n in names if n not in known)


def _column_indices(names: Sequence[str], shown: Sequence[str], path: Path) -> dict[str, int]:
    """Column name -> index; a name given twice is an error."""
    seen: dict[str, int] = {}
    for index, name in enumerate(names):
        if name and name in seen:
            raise LogReadError(
                f"column '{shown[index]}' appears twice (columns {seen[name] + 1} and"
                f" {index + 1}); give every column its own name",
                path=path,
                where="line 1",
            )
        seen[name] = index
    return seen


def _check_command_columns(names: Sequence[str], seen: dict[str, int], path: Path) -> None:
    """t, vx, vy and omega must all be there."""
    if "t" not in seen:
        raise LogReadError(
            f"no 't' column in the header (found:"
            f" {printable(', '.join(names), 200) or 'nothing'}); the first row must name the"
            " columns, with t in seconds, vx, vy and omega",
            path=path,
            where="line 1",
        )
    present = [c for c in _COMMAND_COLUMNS if c in seen]
    if not present:
        raise LogReadError(
            f"no command columns (found: {printable(', '.join(names), 200)}); a CSV log needs"
            " vx, vy (m/s) and omega (rad/s)",
            path=path,
            where="line 1",
        )
    if len(present) < len(_COMMAND_COLUMNS):
        missing = [c for c in _COMMAND_COLUMNS if c not in seen]
        raise LogReadError(
            f"missing command column(s) {', '.join(missing)}; a command needs vx, vy and"
            " omega (write 0 for an axis the robot does not use)",
            path=path,
            where="line 1",
        )


def _wheel_columns(names: Sequence[str], wheel_names: Sequence[str], path: Path) -> list[str]:
    """The steer_/drive_ columns; one naming a wheel the robot does not have is an error."""
    wheel_columns = [n for n in names if n.startswith(("steer_", "drive_"))]
    unknown = [n for n in wheel_columns if n.split("_", 1)[1] not in wheel_names]
    if unknown:
        raise LogReadError(
            f"column(s) {printable(', '.join(unknown), 200)} name wheels the robot does not"
            f" have; the robot's wheels are {', '.join(wheel_names)} and the file's wheel"
            f" columns are {printable(', '.join(wheel_columns), 200)}; rename the columns or"
            " use the robot description the log was recorded with",
            path=path,
            where="line 1",
        )
    return wheel_columns


class CsvLogReader(ReaderFiles):
    """Streams a CSV log (see the module docstring for the columns and the errors).

    The file is opened once, here, and read through that handle by every :meth:`samples` and
    :meth:`info` call until :meth:`close` (or the end of a ``with`` block).

    Args:
        path: the CSV file.
        robot: gives the wheel names that steer_/drive_ columns may use, and their order.
        strict: a skipped row (only ``t``) is an error instead of a warning.
        notes: extra notes for :meth:`info` (e.g. from format detection).
        file: ``path`` already opened (as :func:`~wmr_limit.io.detect.open_log` passes it);
            the reader owns it from here on and closes it.

    Raises:
        LogReadError: the file cannot be read or its header is unusable.
    """

    def __init__(
        self,
        path: Path | str,
        robot: Robot,
        *,
        strict: bool = False,
        notes: Sequence[str] = (),
        file: LogFile | None = None,
    ) -> None:
        self.path = Path(path)
        self.format: LogFormat = "csv"
        self.command_topic = "columns"
        self.command_type = "vx,vy,omega"
        self.warnings: list[str] = []
        self.robot = robot
        self._strict = strict
        self._notes = list(notes)
        self._file = file if file is not None else _open(self.path)
        self._open_files = [self._file]
        self._end_ns: int | None = None
        try:
            self._layout = _Layout(self._header(), robot, self.path)
        except BaseException:
            self.close()
            raise
        self.has_wheel_states = bool(self._layout.wheel_cells)

    def _header(self) -> list[str]:
        with self._file.text() as handle:
            for _, row in self._rows(handle):
                return row
        raise LogReadError(
            "the file is empty; a CSV log needs a header row (t, vx, vy, omega, ...)",
            path=self.path,
        )

    def _rows(self, handle: TextIO) -> Iterator[tuple[int, list[str]]]:
        """(line number, cells) of the non-blank, non-comment rows; read errors raise."""
        reader = csv.reader(handle)
        line = 0
        try:
            for row in reader:
                line = reader.line_num
                if not row or (len(row) == 1 and not row[0].strip()):
                    continue
                if row[0].lstrip().startswith("#"):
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

    def samples(self) -> Iterator[Sample]:
        """Stream the rows' commands and wheel states, in row order."""
        self.warnings.clear()
        only_t = 0
        first_only_t = 0
        for sample_or_skip in self._parse():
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

    def _parse(self) -> Iterator[Sample | int]:
        """Samples, and the line number of each row that has only t.  Sets ``start_ns`` at
        the first row with a sample and ``_end_ns`` at the end (exact, from the cells' text)."""
        self._check_open()
        parse = _RowParser(self._layout, self.path)
        t_at = self._layout.t
        last_text: str | None = None
        last_t = 0.0
        self.start_ns = None
        with self._file.text() as handle:
            rows = self._rows(handle)
            next(rows)  # the header, checked in __init__
            for line, row in rows:
                t = parse.time(line, row)
                command = parse.command(line, row, t)
                if command is not None:
                    yield command
                wheels = parse.wheels(line, row, t)
                if wheels is not None:
                    yield wheels
                elif command is None:
                    yield line
                    continue
                if last_text is None:
                    self.start_ns = _exact_ns(row[t_at], t)
                last_text = row[t_at]
                last_t = t
        self._end_ns = None if last_text is None else _exact_ns(last_text, last_t)

    def info(self) -> LogInfo:
        """Counts and time ranges of the commands and wheel states (reads the whole file)."""
        counts = {"cmd": 0, "wheel": 0}
        firsts: dict[str, float] = {}
        lasts: dict[str, float] = {}
        for sample in self._parse():
            if isinstance(sample, int):
                continue
            kind = "cmd" if isinstance(sample, CommandSample) else "wheel"
            counts[kind] += 1
            firsts.setdefault(kind, sample.t)
            lasts[kind] = sample.t
        layout = self._layout
        topics = [
            TopicInfo(
                name="vx,vy,omega",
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
                    name="steer_*,drive_*",
                    message_type="wheel columns",
                    encoding="csv",
                    count=counts["wheel"],
                    first_time=firsts.get("wheel"),
                    last_time=lasts.get("wheel"),
                )
            )
        notes = list(self._notes)
        if layout.ignored:
            notes.append(f"ignored columns: {', '.join(n or '(unnamed)' for n in layout.ignored)}")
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


def _exact_ns(text: str, value: float) -> int:
    """The time cell ``text`` (s, already read as ``value``) in integer ns, exactly."""
    try:
        exact = decimal.Decimal(text.strip()) * 1_000_000_000
        return int(exact.to_integral_value(rounding=decimal.ROUND_HALF_EVEN))
    except (decimal.InvalidOperation, ValueError, OverflowError):
        return round(value * 1e9)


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
        "drive_at",
        "path",
        "previous",
        "shown",
        "steer_at",
        "t_at",
        "wheel_cells",
    )

    def __init__(self, layout: _Layout, path: Path) -> None:
        self.path = path
        self.shown = layout.shown
        self.t_at = layout.t
        self.steer_at = layout.steer
        self.drive_at = layout.drive
        self.wheel_cells = layout.wheel_cells
        self.previous = -math.inf  # t of the row before, s
        self.command_at = layout.command

    def time(self, line: int, row: list[str]) -> float:
        """The row's t (s), after checking its width and that time does not go back."""
        if len(row) != len(self.shown):
            raise LogReadError(
                f"the row has {len(row)} cells, the header {len(self.shown)} columns; every row"
                " needs one cell per column (empty cells are fine)",
                path=self.path,
                where=f"line {line}",
            )
        cell = row[self.t_at]
        if not cell.strip():
            raise LogReadError(
                "t is empty; every row needs its time in s",
                path=self.path,
                where=f"line {line}, column 't'",
            )
        t = self.number(cell, line, self.t_at, MAX_ABS_TIME)
        if t < self.previous:
            raise LogReadError(
                f"t = {t!r} s is earlier than the row before ({self.previous!r} s); sort the"
                " rows by t",
                path=self.path,
                where=f"line {line}, column 't'",
            )
        self.previous = t
        return t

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
            value = float(text)
        except ValueError as err:
            raise LogReadError(
                f"'{printable(text.strip())}' is not a number",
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
        return f"t = {shown} is beyond +-{bound:g} s; give t in seconds (a time in ns or ms?)"
    if bound == MAX_ABS_STEER:
        return (
            f"steering angle {shown} is beyond +-{bound:g} rad; give angles in rad (a unit"
            " mix-up or a damaged file?)"
        )
    return (
        f"value {shown} is beyond +-{bound:g} (m/s, rad/s); give speeds in SI units (a unit"
        " mix-up or a damaged file?)"
    )
