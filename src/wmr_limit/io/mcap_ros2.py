"""ROS 2 logs: MCAP files of CDR messages, and rosbag2 folders holding such files.

No ROS install is needed: payloads are decoded with ``mcap_ros2.decoder.DecoderFactory`` from
the message definitions stored in the file.

Commands
    ``geometry_msgs/msg/Twist`` or ``geometry_msgs/msg/TwistStamped`` on the command topic
    (default ``/cmd_vel``): vx = linear.x and vy = linear.y in m/s, omega = angular.z in
    rad/s, in the robot frame of REP 103.  linear.z, angular.x and angular.y are ignored (the
    robot moves in the plane); so is a TwistStamped's header (see *Timestamps*).
Wheel states
    ``sensor_msgs/msg/JointState`` on the state topic (default ``/joint_states``): the
    steering angle of each wheel is the ``position`` (rad) of its ``steer_joint``, its drive
    speed the ``velocity`` (rad/s) of its ``drive_joint``.  Other joints are ignored.  A
    message that lacks some configured joints gives NaN for them (publishers may split the
    joints over several messages); a configured joint that none of the first
    :data:`~wmr_limit.io._mcap_reader.NAME_CHECK_MESSAGES` messages (or none at all) names
    is an error that lists the joint names the log has.  An empty ``position`` array
    (allowed by the message definition) gives NaN; an empty ``velocity`` array gives drive
    speeds from the differences of the drive joints' positions over the log time, with a
    warning (never silent zeros); a message whose non-empty arrays differ in length from
    ``name`` is skipped and counted in the warnings.
Timestamps
    Every sample is stamped with the MCAP **log time** (ns, converted to seconds): Twist has
    no header, so log time is the only clock that commands and joint states share, and it is
    what the recorder saw, in the order it saw it.  The header stamp of TwistStamped and
    JointState is ignored.
rosbag2 folders
    A folder with ``metadata.yaml`` (storage ``mcap``); its ``relative_file_paths`` are read in
    order (when the list is absent, the folder's ``*.mcap`` files in natural name order).
    metadata.yaml is read line by line for those few keys, without a YAML library.
Recovery
    See :mod:`wmr_limit.io._mcap_scan`: a truncated file yields what is complete and adds a
    warning ("truncated at byte N; read K messages; the rest is lost"); a chunk whose CRC
    does not match is an error with ``validate_crc``, otherwise read with a warning;
    ``strict`` turns every warning about lost or skipped data into an error.
"""

from __future__ import annotations

import contextlib
import io
import math
import re
import struct
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, TypeVar

from mcap.records import Channel, Schema
from mcap_ros2.decoder import DecoderFactory

from wmr_limit.errors import LogReadError
from wmr_limit.io import _cdr
from wmr_limit.io._logfile import LogFile
from wmr_limit.io._mcap_reader import (
    CommandDecoder,
    DrivePositions,
    McapReaderBase,
    SkipMessageError,
    StateDecoder,
)
from wmr_limit.io._msgdefs import JOINT_STATE, TWIST, TWIST_STAMPED, normalize_ros_type
from wmr_limit.io.base import printable
from wmr_limit.robot import Robot

__all__ = ["McapRos2Reader", "rosbag2_files"]

_NAME_CACHE = 64


class McapRos2Reader(McapReaderBase):
    """Reads a ROS 2 MCAP file or rosbag2 folder (see the module docstring).

    Args:
        path: an ``.mcap`` file or a rosbag2 folder.
        robot: gives the joint names (``steer_joint``, ``drive_joint``) and the wheel order.
        cmd_topic: the command topic; default ``/cmd_vel``.
        state_topic: the JointState topic; default ``/joint_states`` (a missing default topic
            only means "no wheel states", a missing explicit one is an error).
        strict: raise instead of warning when data are lost (truncation, corrupt chunks,
            skipped messages).
        validate_crc: a chunk CRC mismatch is an error instead of a warning.
        notes: extra notes for :meth:`info` (e.g. from format detection).
        file: ``path`` (a single file) already opened, as
            :func:`~wmr_limit.io.detect.open_log` passes it; the reader owns it from here on.

    Raises:
        LogReadError: the command topic is missing or has another type (the message lists the
            log's topics and types), the folder is not a usable rosbag2 bag, or the file is
            not MCAP.
    """

    default_cmd_topic = "/cmd_vel"
    default_state_topic = "/joint_states"
    command_what = f"{TWIST} or {TWIST_STAMPED} (cdr)"
    state_what = f"{JOINT_STATE} (cdr)"

    def __init__(
        self,
        path: Path | str,
        robot: Robot,
        *,
        cmd_topic: str | None = None,
        state_topic: str | None = None,
        strict: bool = False,
        validate_crc: bool = False,
        notes: Sequence[str] = (),
        file: LogFile | None = None,
    ) -> None:
        path = Path(path)
        self._factories: dict[int, DecoderFactory] = {}
        self._steer_joints = tuple(w.steer_joint for w in robot.wheels)
        self._drive_joints = tuple(w.drive_joint for w in robot.wheels)
        files = rosbag2_files(path) if path.is_dir() else None  # None: the file itself
        super().__init__(
            path,
            robot,
            format="rosbag2" if files is not None else "mcap-ros2",
            files=files,
            cmd_topic=cmd_topic,
            state_topic=state_topic,
            strict=strict,
            validate_crc=validate_crc,
            notes=notes,
            file=file,
        )

    # -- types ------------------------------------------------------------------------------

    def _is_command(self, channel: Channel, schema: Schema | None) -> bool:
        return (
            channel.message_encoding == "cdr"
            and schema is not None
            and normalize_ros_type(schema.name) in (TWIST, TWIST_STAMPED)
        )

    def _is_state(self, channel: Channel, schema: Schema | None) -> bool:
        return (
            channel.message_encoding == "cdr"
            and schema is not None
            and normalize_ros_type(schema.name) == JOINT_STATE
        )

    def _type_of(self, schema: Schema | None) -> str:
        return normalize_ros_type(schema.name) if schema is not None else ""

    # -- decoding ---------------------------------------------------------------------------

    def _decoder(
        self, file_index: int, channel: Channel, schema: Schema | None
    ) -> Callable[[bytes], Any]:
        where = f"topic {printable(channel.topic)}"
        if schema is None:
            raise LogReadError(
                "the channel has no schema record, so its CDR payload cannot be decoded;"
                " record the bag with message definitions (rosbag2 does by default)",
                path=self.path,
                where=where,
            )
        # One factory per file: its decoder cache is keyed by schema id, and ids restart in
        # every file of a rosbag2 folder.
        factory = self._factories.setdefault(file_index, DecoderFactory())
        try:
            # The vendored rosidl parser prints the offending line to stderr before it raises;
            # the error below says it in one line.
            with contextlib.redirect_stderr(io.StringIO()):
                decoder = factory.decoder_for(channel.message_encoding, schema)
        except Exception as err:  # the vendored rosidl parser raises assorted errors
            raise LogReadError(
                f"cannot parse the message definition of {printable(schema.name)}"
                f" ({printable(err, 200)}); the file's schema record is damaged or not ros2msg"
                " text",
                path=self.path,
                where=where,
            ) from err
        if decoder is None:
            raise LogReadError(
                f"cannot decode {printable(schema.name)} with schema encoding"
                f" '{printable(schema.encoding)}' and message encoding"
                f" '{printable(channel.message_encoding)}' (only ros2msg + cdr); re-record with"
                " .msg definitions",
                path=self.path,
                where=where,
            )
        return decoder

    def _fast_layout(self, schema: Schema | None) -> bool:
        """Whether the struct decoders of :mod:`wmr_limit.io._cdr` fit this schema."""
        if schema is None or schema.encoding != "ros2msg":
            return False
        try:
            text = schema.data.decode("utf-8")
        except UnicodeDecodeError:
            return False
        return _cdr.standard_layout(normalize_ros_type(schema.name), text)

    def _command_decoder(
        self, file_index: int, channel: Channel, schema: Schema | None
    ) -> CommandDecoder:
        decode = self._decoder(file_index, channel, schema)
        stamped = schema is not None and normalize_ros_type(schema.name) == TWIST_STAMPED
        if stamped:

            def generic(data: bytes) -> tuple[float, float, float]:
                twist = decode(data).twist
                return twist.linear.x, twist.linear.y, twist.angular.z

        else:

            def generic(data: bytes) -> tuple[float, float, float]:
                twist = decode(data)
                return twist.linear.x, twist.linear.y, twist.angular.z

        if not self._fast_layout(schema):
            return generic
        return _checked(_cdr.twist_stamped if stamped else _cdr.twist, generic)

    def _state_decoder(
        self, file_index: int, channel: Channel, schema: Schema | None
    ) -> StateDecoder:
        decode = self._decoder(file_index, channel, schema)

        def generic(data: bytes) -> tuple[tuple[str, ...], Sequence[float], Sequence[float]]:
            message = decode(data)
            return tuple(message.name), message.position, message.velocity

        arrays = _checked(_cdr.joint_state, generic) if self._fast_layout(schema) else generic
        steer_joints = self._steer_joints
        drive_joints = self._drive_joints
        cache: dict[tuple[str, ...], tuple[list[int], list[int]]] = {}
        nan = math.nan

        def state(data: bytes) -> tuple[tuple[float, ...], tuple[float, ...], Sequence[str]]:
            names, position, velocity = arrays(data)
            count = len(names)
            if (position and len(position) != count) or (velocity and len(velocity) != count):
                raise SkipMessageError(
                    f"JointState arrays differ in length (name {count}, position"
                    f" {len(position)}, velocity {len(velocity)})"
                )
            indices = cache.get(names)
            if indices is None:
                first: dict[str, int] = {}
                for i, name in enumerate(names):
                    first.setdefault(name, i)
                indices = (
                    [first.get(j, -1) for j in steer_joints],
                    [first.get(j, -1) for j in drive_joints],
                )
                if len(cache) >= _NAME_CACHE:
                    cache.clear()
                cache[names] = indices
            steer_at, drive_at = indices
            steer = tuple(position[i] if i >= 0 and position else nan for i in steer_at)
            if velocity or not position or max(drive_at) < 0:
                drive = tuple(velocity[i] if i >= 0 and velocity else nan for i in drive_at)
            else:  # drive joints without velocities: their positions, differenced later
                drive = DrivePositions(position[i] if i >= 0 else nan for i in drive_at)
            return steer, drive, names

        return state

    def _names_decoder(
        self, file_index: int, channel: Channel, schema: Schema | None
    ) -> Callable[[bytes], Sequence[str]]:
        decode = self._decoder(file_index, channel, schema)

        def names(data: bytes) -> Sequence[str]:
            return tuple(decode(data).name)

        return names

    # -- names ------------------------------------------------------------------------------

    def _expected_names(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys(self._steer_joints + self._drive_joints))

    def _name_kind(self) -> str:
        return "joints"

    def _names_fix(self) -> str:
        return (
            "set steer_joint and drive_joint of each [[wheels]] in the robot file to joint"
            " names of the log"
        )

    def _split_names(self, names: tuple[str, ...]) -> tuple[tuple[str, ...], tuple[str, ...]]:
        return names, ()


_T = TypeVar("_T")


def _checked(fast: Callable[[bytes], _T], generic: Callable[[bytes], _T]) -> Callable[[bytes], _T]:
    """``fast`` for little-endian CDR payloads, once it has agreed with ``generic`` on the
    channel's first message; ``generic`` for everything else (and for good if they differ)."""
    state = {"checked": False, "fast": True}

    def decode(data: bytes) -> _T:
        if state["fast"] and data[:2] == _cdr.LITTLE_ENDIAN_CDR:
            if state["checked"]:
                try:
                    return fast(data)
                except (struct.error, ValueError, UnicodeDecodeError):
                    return generic(data)
            reference = generic(data)
            try:
                agrees = _same(fast(data), reference)
            except (struct.error, ValueError, UnicodeDecodeError):
                agrees = False
            state["checked"] = True
            state["fast"] = agrees
            return reference
        return generic(data)

    return decode


def _same(a: object, b: object) -> bool:
    """Equal values, NaN equal to NaN, any sequence equal to a tuple of the same items."""
    if isinstance(a, str) or isinstance(b, str):
        return a == b
    if isinstance(a, Sequence) and isinstance(b, Sequence):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, float) and isinstance(b, float):
        return a == b or (math.isnan(a) and math.isnan(b))
    return a == b


def rosbag2_files(folder: Path | str) -> list[Path]:
    """The MCAP files of a rosbag2 folder, in recording order.

    Raises:
        LogReadError: no metadata.yaml, a storage other than mcap, a compressed bag, or a
            listed file that is missing.
    """
    folder = Path(folder)
    meta = folder / "metadata.yaml"
    try:
        text = meta.read_text(encoding="utf-8")
    except FileNotFoundError as err:
        found = sorted((p.name for p in folder.glob("*.mcap")), key=_natural_key)
        hint = (
            f"; pass one of its MCAP files instead: {', '.join(found)}"
            if found
            else "; pass an .mcap file, a rosbag2 folder or a CSV log"
        )
        raise LogReadError(
            "a folder must be a rosbag2 bag with a metadata.yaml" + hint, path=folder
        ) from err
    except (OSError, UnicodeDecodeError) as err:
        raise LogReadError(f"cannot read metadata.yaml: {err}", path=meta) from err
    storage = _yaml_scalar(text, "storage_identifier")
    if storage and storage != "mcap":
        raise LogReadError(
            f"rosbag2 storage '{storage}' is not supported, only 'mcap'; convert the bag with"
            " 'ros2 bag convert' to storage mcap",
            path=meta,
            where="storage_identifier",
        )
    compression = _yaml_scalar(text, "compression_format")
    if compression:
        raise LogReadError(
            f"compressed rosbag2 ('{compression}', mode"
            f" '{_yaml_scalar(text, 'compression_mode')}') is not supported; convert it to an"
            " uncompressed mcap bag with 'ros2 bag convert' (MCAP's own chunk compression is"
            " fine)",
            path=meta,
            where="compression_format",
        )
    names = _yaml_list(text, "relative_file_paths")
    if not names:
        names = sorted((p.name for p in folder.glob("*.mcap")), key=_natural_key)
    if not names:
        raise LogReadError("the rosbag2 folder holds no .mcap files", path=folder)
    files = [folder / name for name in names]
    for file in files:
        if not file.is_file():
            raise LogReadError(
                f"metadata.yaml lists {file.name}, which is missing; restore it or remove it"
                " from relative_file_paths",
                path=meta,
            )
    return files


def _yaml_scalar(text: str, key: str) -> str:
    """The value of the first ``key: value`` line (quotes removed), or ''."""
    match = re.search(rf"^\s*{re.escape(key)}:[ \t]*(.*?)\s*$", text, re.MULTILINE)
    return _unquote(match.group(1)) if match else ""


def _yaml_list(text: str, key: str) -> list[str]:
    """The items of a block list ``key:\\n  - a\\n  - b`` (or a flow list ``[a, b]``)."""
    lines = text.splitlines()
    for index, line in enumerate(lines):
        stripped = line.strip()
        if not stripped.startswith(f"{key}:"):
            continue
        rest = stripped[len(key) + 1 :].strip()
        if rest.startswith("["):
            return [_unquote(i) for i in rest.strip("[]").split(",") if i.strip()]
        indent = len(line) - len(line.lstrip())
        items: list[str] = []
        for item in lines[index + 1 :]:
            body = item.strip()
            if not body:
                continue
            depth = len(item) - len(item.lstrip())
            if body.startswith("- ") and depth >= indent:
                items.append(_unquote(body[2:]))
            else:
                break
        return items
    return []


def _unquote(value: str) -> str:
    value = value.strip()
    if len(value) >= 2 and value[0] == value[-1] and value[0] in "'\"":
        return value[1:-1]
    return value


def _natural_key(name: str) -> tuple[tuple[int, str], ...]:
    """Sort key putting ``bag_2.mcap`` before ``bag_10.mcap``."""
    return tuple((int(p), "") if p.isdigit() else (0, p) for p in re.split(r"(\d+)", name))
