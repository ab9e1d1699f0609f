"""Pick the reader for a log by its content, not its name.

* a folder with ``metadata.yaml``: a rosbag2 bag (:class:`~wmr_limit.io.mcap_ros2.McapRos2Reader`);
* a file starting with the MCAP magic bytes ``\\x89MCAP0\\r\\n``: MCAP, read as JSON
  (:class:`~wmr_limit.io.mcap_json.McapJsonReader`) when its channels are the ``wmr_limit``
  JSON types (or the command topic is JSON-encoded), else as ROS 2 CDR;
* a file starting with ``WPILOG``: a WPILib data log (:class:`~wmr_limit.io.wpilog.WpilogReader`);
* UTF-8 text whose header row has a time column (``t``, ``time``, ``timestamp``, ``__time``,
  ..., or the one ``csv_options`` maps to ``t``): CSV
  (:class:`~wmr_limit.io.csv_log.CsvLogReader`), with ``,``, ``;`` or tab separators.

Formats that are recognised but not read (compressed files, spreadsheets, UTF-16 text, other
FRC logs) get an error that names them and says what to pass instead.

A name that disagrees with the content (a CSV called ``.mcap``) is read by its content, with
a note in :meth:`~wmr_limit.io.base.LogReader.info`.
"""

from __future__ import annotations

import contextlib
from pathlib import Path
from typing import Literal, NoReturn

from mcap.records import Channel, Schema

from wmr_limit.errors import LogReadError
from wmr_limit.io._logfile import LogFile
from wmr_limit.io._mcap_scan import MAGIC, FileScan, McapFile, Problems
from wmr_limit.io._msgdefs import CHASSIS_COMMAND, WHEEL_STATES
from wmr_limit.io.base import LogReader, printable
from wmr_limit.io.csv_log import CsvLogReader, CsvOptions, find_time_column, sniff_header
from wmr_limit.io.mcap_json import McapJsonReader
from wmr_limit.io.mcap_ros2 import McapRos2Reader, rosbag2_files
from wmr_limit.io.wpilog import WpilogReader
from wmr_limit.robot import Robot

__all__ = ["detect_format", "open_log"]

_SNIFF_BYTES = 64 * 1024
_SQLITE_MAGIC = b"SQLite format 3\x00"
_ZSTD_MAGIC = b"\x28\xb5\x2f\xfd"
_WPILOG_MAGIC = b"WPILOG"
_GZIP_MAGIC = b"\x1f\x8b"
_ZIP_MAGIC = b"PK\x03\x04"
_UTF16_BOMS = (b"\xff\xfe", b"\xfe\xff")
_WHAT_TO_PASS = (
    "pass an .mcap file, a rosbag2 folder, a .wpilog or a CSV log with a header row t, vx, vy,"
    " omega"
)
_EXPORT_WPILOG = (
    "open it in AdvantageScope, export the data as a .wpilog (File > Export Data) and pass that"
)
#: Other FRC logs, told by their suffix once the content is none of the formats read.
_FRC_LOGS = {
    ".hoot": f"a CTRE Phoenix 6 signal log (.hoot), which is not read; {_EXPORT_WPILOG}",
    ".revlog": f"a REV hardware log (.revlog), which is not read; {_EXPORT_WPILOG}",
    ".rlog": f"an AdvantageKit RLOG stream (.rlog), which is not read; {_EXPORT_WPILOG}",
    ".dslog": (
        "a Driver Station log, which holds no chassis commands or module states; pass the"
        " robot's .wpilog (AdvantageKit or DataLogManager writes it on the roboRIO)"
    ),
    ".dsevents": (
        "a Driver Station event log, which holds no chassis commands or module states; pass"
        " the robot's .wpilog (AdvantageKit or DataLogManager writes it on the roboRIO)"
    ),
}

Kind = Literal["csv", "mcap-json", "mcap-ros2", "rosbag2", "wpilog"]


def open_log(
    path: Path | str,
    robot: Robot,
    *,
    cmd_topic: str | None = None,
    state_topic: str | None = None,
    strict: bool = False,
    validate_crc: bool = False,
    csv_options: CsvOptions | None = None,
) -> LogReader:
    """Open a log with the reader its content calls for.

    The file is opened once: the format is told from it and the reader keeps it open until
    it is closed, so use the reader as a context manager::

        with open_log(path, robot) as log:
            result = replay(log.samples(), robot, options)

    Args:
        path: an MCAP file, a rosbag2 folder, a WPILib data log or a CSV file.
        robot: the robot description (wheel names and joint names).
        cmd_topic: command topic for MCAP logs (default ``/cmd_vel`` for ROS 2,
            ``/wmr/cmd`` for JSON), entry for a ``.wpilog`` (default
            ``/RealOutputs/SwerveChassisSpeeds/Setpoints``), Twist topic of PlotJuggler CSV
            columns (default ``/cmd_vel``; ignored, with a note, for other CSVs).
        state_topic: wheel-state topic for MCAP logs (default ``/joint_states`` or
            ``/wmr/wheels``), entry for a ``.wpilog`` (default
            ``/RealOutputs/SwerveStates/Measured``), JointState topic of PlotJuggler CSV
            columns (default ``/joint_states``).
        strict: raise instead of recovering from truncation, corrupt chunks or skipped data.
        validate_crc: an MCAP chunk CRC mismatch is an error (else a warning).
        csv_options: the column map and time unit of a CSV log (ignored, with a note, for
            other formats).

    Raises:
        LogReadError: the path is missing, empty, not a log, or the log lacks what the
            reader needs; the message says what to pass instead.  Nothing stays open.
    """
    path = Path(path)
    topics = {"cmd_topic": cmd_topic, "state_topic": state_topic}
    if path.is_dir():
        return McapRos2Reader(
            path,
            robot,
            cmd_topic=cmd_topic,
            state_topic=state_topic,
            strict=strict,
            validate_crc=validate_crc,
        )
    file = _open(path)
    try:
        kind, notes = _detect_file(
            file, cmd_topic=cmd_topic, validate_crc=validate_crc, csv_options=csv_options
        )
        if kind == "csv":
            return CsvLogReader(
                path, robot, strict=strict, notes=notes, file=file, options=csv_options, **topics
            )
        if csv_options is not None and csv_options != CsvOptions():
            notes.append("columns and time_unit ignored: they are for CSV logs")
        if kind == "wpilog":
            return WpilogReader(path, robot, strict=strict, notes=notes, file=file, **topics)
        reader_type = McapJsonReader if kind == "mcap-json" else McapRos2Reader
        return reader_type(
            path,
            robot,
            cmd_topic=cmd_topic,
            state_topic=state_topic,
            strict=strict,
            validate_crc=validate_crc,
            notes=notes,
            file=file,
        )
    except BaseException:
        file.close()
        raise


def detect_format(
    path: Path | str,
    *,
    cmd_topic: str | None = None,
    validate_crc: bool = False,
    csv_options: CsvOptions | None = None,
) -> tuple[Kind, list[str]]:
    """Which reader ``path`` needs, and notes (e.g. a suffix that disagrees with the content).

    Raises:
        LogReadError: as :func:`open_log`.
    """
    path = Path(path)
    if path.is_dir():
        rosbag2_files(path)  # raises with what to do when it is not a usable bag
        return "rosbag2", []
    with contextlib.closing(_open(path)) as file:
        return _detect_file(
            file, cmd_topic=cmd_topic, validate_crc=validate_crc, csv_options=csv_options
        )


def _open(path: Path) -> LogFile:
    try:
        return LogFile(path)
    except FileNotFoundError as err:
        raise LogReadError(
            f"no such file or folder; check the path ({_WHAT_TO_PASS})", path=path
        ) from err
    except OSError as err:
        raise LogReadError(f"cannot read: {err.strerror}", path=path) from err


def _detect_file(
    file: LogFile,
    *,
    cmd_topic: str | None,
    validate_crc: bool,
    csv_options: CsvOptions | None = None,
) -> tuple[Kind, list[str]]:
    """:func:`detect_format` of an open file."""
    path = file.path
    try:
        with file.stream() as handle:
            head = handle.read(_SNIFF_BYTES)
    except OSError as err:
        raise LogReadError(f"cannot read: {err.strerror}", path=path) from err
    if not head:
        raise LogReadError(f"the file is empty; {_WHAT_TO_PASS}", path=path)
    suffix = path.suffix.lower()
    if head.startswith(MAGIC) or (len(head) < len(MAGIC) and MAGIC.startswith(head)):
        notes = [] if suffix == ".mcap" else [f"named '{path.name}' but holds MCAP; read as MCAP"]
        return _mcap_kind(file, cmd_topic, validate_crc), notes
    if head.startswith(_WPILOG_MAGIC):
        if suffix == ".wpilog":
            return "wpilog", []
        return "wpilog", [f"named '{path.name}' but holds a WPILib data log; read as one"]
    _refuse_known_binaries(head, path)
    _refuse_unread_formats(head, path)
    text = _as_text(head)
    if text is None:
        _refuse_binary(head, path, csv_options)
    _check_csv_header(_first_row(text), path, csv_options)
    notes = [] if suffix == ".csv" else [f"named '{path.name}' but holds CSV text; read as CSV"]
    return "csv", notes


def _refuse_known_binaries(head: bytes, path: Path) -> None:
    """A SQLite bag or a zstd file: an error saying how to convert it."""
    if head.startswith(_SQLITE_MAGIC):
        raise LogReadError(
            "a SQLite file (rosbag2 .db3 storage?), which is not supported; convert the bag to"
            " MCAP with 'ros2 bag convert' (storage_id: mcap)",
            path=path,
        )
    if head.startswith(_ZSTD_MAGIC):
        raise LogReadError(
            "a zstd-compressed file; decompress it first (zstd -d) and pass the result",
            path=path,
        )


def _refuse_unread_formats(head: bytes, path: Path) -> None:
    """Compressed files, spreadsheets, UTF-16 text and other FRC logs: an error naming the
    format and what to pass instead."""
    if head.startswith(_GZIP_MAGIC):
        raise LogReadError(
            "a gzip-compressed file; decompress it first (gunzip) and pass the result", path=path
        )
    if head.startswith(_ZIP_MAGIC):
        if path.suffix.lower() in (".xlsx", ".xlsm", ".ods") or b"xl/" in head:
            raise LogReadError(
                "a spreadsheet workbook, not a CSV file; save the sheet as 'CSV UTF-8' and pass"
                " that",
                path=path,
            )
        raise LogReadError("a zip archive; unpack it and pass the log inside", path=path)
    if head.startswith(_UTF16_BOMS):
        raise LogReadError(
            "UTF-16 text (Excel's 'Unicode Text'?); save it as 'CSV UTF-8' and pass that",
            path=path,
        )
    known = _FRC_LOGS.get(path.suffix.lower())
    if known is not None and _as_text(head) is None:
        raise LogReadError(known, path=path)


def _refuse_binary(head: bytes, path: Path, csv_options: CsvOptions | None) -> NoReturn:
    """Not text: a CSV in another encoding gets its own message, anything else the general
    one."""
    latin = head.decode("latin-1")
    if b"\x00" not in head and find_time_column(_first_row(latin), csv_options) is not None:
        try:
            head.decode("utf-8-sig")
        except UnicodeDecodeError as err:
            raise LogReadError(
                f"a CSV log, but not UTF-8 text (byte {err.start} is {head[err.start]:#04x});"
                " save the CSV as UTF-8",
                path=path,
            ) from err
    named = (
        " (named .mcap, but it does not start with the MCAP magic bytes)"
        if path.suffix.lower() == ".mcap"
        else ""
    )
    raise LogReadError(f"not a log wmr-limit can read{named}; {_WHAT_TO_PASS}", path=path)


def _check_csv_header(header: list[str], path: Path, csv_options: CsvOptions | None) -> None:
    """Text must have a time column to be a CSV log (``t``, ``time``, ``__time``, ...)."""
    has_time = find_time_column(header, csv_options) is not None
    if path.name == "metadata.yaml" and not has_time:
        raise LogReadError(
            f"this is a rosbag2 bag's metadata; pass the bag folder ({path.parent}) instead",
            path=path,
        )
    if not has_time:
        shown = printable(", ".join(header[:8]), 120) or "nothing"
        raise LogReadError(
            f"text, but not a CSV log: its first row ({shown}) has no 't' column (nor time,"
            f" timestamp, __time, ...: name it with `columns` t=NAME); {_WHAT_TO_PASS}",
            path=path,
            where="line 1",
        )


def _as_text(head: bytes) -> str | None:
    if b"\x00" in head:
        return None
    try:
        return head.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        # A multi-byte character cut by the sniff limit is still text.
        if len(head) == _SNIFF_BYTES and err.start >= len(head) - 3:
            return head[: err.start].decode("utf-8-sig")
        return None


def _first_row(text: str) -> list[str]:
    """The header row's cells (any of the separators the CSV reader takes)."""
    header = sniff_header(text)
    return list(header.names) if header is not None else []


def _mcap_kind(file: LogFile, cmd_topic: str | None, validate_crc: bool) -> Kind:
    """JSON or ROS 2, from the channels (the summary's, else the first ones in the file)."""
    decided: list[Kind] = []
    any_json = False

    def judge(channel: Channel, schema: Schema | None) -> None:
        nonlocal any_json
        if decided:
            return
        encoding = channel.message_encoding
        any_json = any_json or encoding == "json"
        if cmd_topic is not None:
            if channel.topic == cmd_topic:
                decided.append("mcap-json" if encoding == "json" else "mcap-ros2")
            return
        name = schema.name if schema is not None else ""
        if name in (CHASSIS_COMMAND, WHEEL_STATES) or (
            channel.topic == "/wmr/cmd" and encoding == "json"
        ):
            decided.append("mcap-json")
        elif encoding == "cdr":
            decided.append("mcap-ros2")

    mcap = McapFile(file).load()
    if mcap.summary is not None:
        for channel in mcap.summary.channels.values():
            judge(channel, mcap.summary.schemas.get(channel.schema_id))
    else:
        scan = FileScan(mcap, Problems(file.path, [], strict=False), validate_crc=validate_crc)
        for _ in scan.messages((), stop=lambda: bool(decided), on_channel=judge):
            pass
    if decided:
        return decided[0]
    return "mcap-json" if any_json else "mcap-ros2"
