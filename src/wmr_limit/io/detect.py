"""Pick the reader for a log by its content, not its name.

* a folder with ``metadata.yaml``: a rosbag2 bag, in MCAP storage
  (:class:`~wmr_limit.io.mcap_ros2.McapRos2Reader`) or in sqlite3 storage or compressed by
  rosbag2 (:class:`~wmr_limit.io.rosbag.RosbagReader`);
* a file starting with the MCAP magic bytes ``\\x89MCAP0\\r\\n``: MCAP, read as JSON
  (:class:`~wmr_limit.io.mcap_json.McapJsonReader`) when its channels are the ``wmr_limit``
  JSON types (or the command topic is JSON-encoded), else as ROS 2 CDR;
* a file starting with ``WPILOG``: a WPILib data log (:class:`~wmr_limit.io.wpilog.WpilogReader`);
* a SQLite database (``SQLite format 3``): a rosbag2 ``.db3`` file
  (:class:`~wmr_limit.io.rosbag.RosbagReader`);
* a file starting with ``#ROSBAG V2.0``: a ROS 1 bag (:class:`~wmr_limit.io.rosbag.Ros1BagReader`);
* UTF-8 text whose header row has a time column (``t``, ``time``, ``timestamp``, ``__time``,
  ..., or the one ``csv_options`` maps to ``t``): CSV
  (:class:`~wmr_limit.io.csv_log.CsvLogReader`), with ``,``, ``;`` or tab separators.

Formats that are recognised but not read (compressed files: zstd, gzip, bzip2, xz, lz4, zip;
spreadsheets, UTF-16 text, other FRC logs; a ROS 1 bag of another version, a rosbag2 storage
plugin other than mcap and sqlite3) get an error that names them and says what to pass
instead.

A name that disagrees with the content (a CSV called ``.mcap``) is read by its content, with
a note in :meth:`~wmr_limit.io.base.LogReader.info`.
"""

from __future__ import annotations

import contextlib
import stat
from pathlib import Path
from typing import Literal, NoReturn

from mcap.records import Channel, Schema

from wmr_limit.errors import LogReadError
from wmr_limit.io._logfile import LogFile
from wmr_limit.io._mcap_scan import MAGIC, FileScan, McapFile, Problems
from wmr_limit.io._msgdefs import CHASSIS_COMMAND, WHEEL_STATES
from wmr_limit.io.atomic import file_kind
from wmr_limit.io.base import LogReader, printable
from wmr_limit.io.csv_log import CsvLogReader, CsvOptions, find_time_column, sniff_header
from wmr_limit.io.mcap_json import McapJsonReader
from wmr_limit.io.mcap_ros2 import McapRos2Reader, rosbag2_files, rosbag2_storage
from wmr_limit.io.wpilog import WpilogReader
from wmr_limit.robot import Robot

__all__ = ["detect_format", "open_log"]

_SNIFF_BYTES = 64 * 1024
_SQLITE_MAGIC = b"SQLite format 3\x00"
_ROS1_MAGIC = b"#ROSBAG V"
_ROS1_V2 = b"#ROSBAG V2.0\n"
#: Files compressed as a whole (gzip and zip: _refuse_unread_formats): magic bytes, name, how
#: to decompress.
_COMPRESSED = (
    (b"\x28\xb5\x2f\xfd", "zstd", "zstd -d"),
    (b"BZh", "bzip2", "bunzip2"),
    (b"\xfd7zXZ\x00", "xz", "unxz"),
    (b"\x04\x22\x4d\x18", "lz4", "lz4 -d"),
)
_WPILOG_MAGIC = b"WPILOG"
_GZIP_MAGIC = b"\x1f\x8b"
_ZIP_MAGIC = b"PK\x03\x04"
_UTF16_BOMS = (b"\xff\xfe", b"\xfe\xff")
_WHAT_TO_PASS = (
    "pass an .mcap file, a rosbag2 folder, a .wpilog, a .db3 or .bag file or a CSV log with a"
    " header row t, vx, vy, omega"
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

Kind = Literal["csv", "mcap-json", "mcap-ros2", "rosbag2", "rosbag2-sqlite3", "ros1", "wpilog"]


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
        path: an MCAP file, a rosbag2 folder, a ``.db3`` file, a ROS 1 ``.bag``, a WPILib data
            log or a CSV file.  A ``.db3`` or ROS 1 bag is opened a second time, by rosbags,
            after it has been sniffed here.
        robot: the robot description (wheel names and joint names).
        cmd_topic: command topic for MCAP logs and bags (default ``/cmd_vel`` for ROS,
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
        folder_type: type[McapRos2Reader] = McapRos2Reader
        if _folder_needs_rosbags(path):
            from wmr_limit.io.rosbag import RosbagReader  # rosbags: imported when needed

            folder_type = RosbagReader
        return folder_type(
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
        if kind in ("rosbag2-sqlite3", "ros1"):
            file.close()  # rosbags opens the bag by its path
            from wmr_limit.io.rosbag import Ros1BagReader, RosbagReader

            bag_type = RosbagReader if kind == "rosbag2-sqlite3" else Ros1BagReader
            return bag_type(
                path,
                robot,
                cmd_topic=cmd_topic,
                state_topic=state_topic,
                strict=strict,
                validate_crc=validate_crc,
                notes=notes,
            )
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
        if _folder_needs_rosbags(path):
            storage, _ = rosbag2_storage(path)
            return ("rosbag2-sqlite3" if storage == "sqlite3" else "rosbag2"), []
        rosbag2_files(path)  # raises with what to do when it is not a usable bag
        return "rosbag2", []
    with contextlib.closing(_open(path)) as file:
        return _detect_file(
            file, cmd_topic=cmd_topic, validate_crc=validate_crc, csv_options=csv_options
        )


def _open(path: Path) -> LogFile:
    """Open a log file; a FIFO, a device or a socket is refused before it is opened (opening
    a FIFO waits for a writer for ever; a device may never end)."""
    try:
        mode = path.stat().st_mode
        if not stat.S_ISREG(mode):
            raise LogReadError(
                f"is {file_kind(mode)}, not a regular file; save the log to a file and pass that",
                path=path,
            )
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
    bag = _bag_kind(head, path)
    if bag is not None:
        return bag
    _refuse_known_binaries(head, path)
    _refuse_unread_formats(head, path)
    text = _as_text(head)
    if text is None:
        _refuse_binary(head, path, csv_options)
    _check_csv_header(_first_row(text), path, csv_options)
    notes = [] if suffix == ".csv" else [f"named '{path.name}' but holds CSV text; read as CSV"]
    return "csv", notes


def _folder_needs_rosbags(folder: Path) -> bool:
    """Whether a rosbag2 folder is read by rosbags (sqlite3 storage, or compressed by
    rosbag2) rather than by our MCAP reader; an unknown storage plugin is an error."""
    storage, compression = rosbag2_storage(folder)
    if storage not in ("", "mcap", "sqlite3"):
        raise LogReadError(
            f"a rosbag2 bag in storage '{printable(storage)}', which wmr-limit does not read"
            " (mcap and sqlite3 are read); convert it with 'ros2 bag convert' to storage mcap",
            path=folder / "metadata.yaml",
            where="storage_identifier",
        )
    return storage == "sqlite3" or bool(compression)


def _bag_kind(head: bytes, path: Path) -> tuple[Kind, list[str]] | None:
    """A rosbag2 database or a ROS 1 bag, by their first bytes (None: neither)."""
    suffix = path.suffix.lower()
    if head.startswith(_SQLITE_MAGIC):
        notes = [] if suffix == ".db3" else [f"named '{path.name}' but holds SQLite; read as .db3"]
        return "rosbag2-sqlite3", notes
    if head.startswith(_ROS1_MAGIC):
        if not head.startswith(_ROS1_V2):
            version = head[len(_ROS1_MAGIC) : len(_ROS1_MAGIC) + 8].split(b"\n")[0]
            shown = printable(version.decode("ascii", "replace"))
            raise LogReadError(
                f"a ROS 1 bag of format version {shown}; only 2.0 is read: convert it with"
                " ROS 1's rosbag tools, or re-record it",
                path=path,
            )
        notes = [] if suffix == ".bag" else [f"named '{path.name}' but holds a ROS 1 bag"]
        return "ros1", notes
    return None


def _refuse_known_binaries(head: bytes, path: Path) -> None:
    """A file compressed as a whole: an error naming the compression and how to undo it."""
    for magic, name, command in _COMPRESSED:
        if head.startswith(magic):
            bag = path.parent / "metadata.yaml"
            hint = (
                f" (part of the compressed rosbag2 bag {path.parent}? then pass the folder,"
                " which is read decompressed)"
                if bag.is_file()
                else ""
            )
            raise LogReadError(
                f"a {name}-compressed file{hint}; decompress it first ({command}) and pass the"
                " result",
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
