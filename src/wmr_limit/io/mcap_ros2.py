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
    speed the ``velocity`` (rad/s) of its ``drive_joint``, both after the robot's
    ``joint_prefix`` (:attr:`~wmr_limit.robot.Robot.steer_joints`).  Other joints are ignored.  A
    message that lacks some configured joints gives NaN for them (publishers may split the
    joints over several messages); a configured joint that none of the first
    :data:`~wmr_limit.io._mcap_reader.NAME_CHECK_MESSAGES` messages (or none at all) names
    is an error that lists the joint names the log has (and the ``joint_prefix`` that would
    fit them, when one does).  An empty ``position`` array (allowed by the message
    definition) gives NaN; an empty ``velocity`` array gives drive speeds from the
    differences of the drive joints' positions over the log time, with a warning (never
    silent zeros); a message whose non-empty arrays differ in length from ``name`` is skipped
    and counted in the warnings.
Timestamps
    Every sample is stamped with the MCAP **log time** (ns, converted to seconds): Twist has
    no header, so log time is the only clock that commands and joint states share, and it is
    what the recorder saw, in the order it saw it.  The header stamp of TwistStamped and
    JointState is ignored.
rosbag2 folders
    A folder with ``metadata.yaml`` (storage ``mcap``); its ``relative_file_paths`` are read in
    order (when the list is absent, the folder's ``*.mcap`` files in natural name order).
    metadata.yaml is read line by line for those few keys, without a YAML library.  Bags in
    sqlite3 storage or compressed by rosbag2 are read by :mod:`wmr_limit.io.rosbag`, which
    shares this module's decoding (:func:`~wmr_limit.io.detect.open_log` picks the reader).
Recovery
    See :mod:`wmr_limit.io._mcap_scan`: a truncated file yields what is complete and adds a
    warning ("truncated at byte N; read K messages; the rest is lost"); a chunk whose CRC
    does not match is an error with ``validate_crc``, otherwise read with a warning;
    ``strict`` turns every warning about lost or skipped data into an error.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import operator
import re
import struct
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple, TypeVar

from mcap.records import Channel, Schema
from mcap_ros2.decoder import DecoderFactory

from wmr_limit.errors import LogReadError
from wmr_limit.io import _cdr
from wmr_limit.io._logfile import LogFile
from wmr_limit.io._mcap_reader import (
    CommandBlockDecoder,
    CommandDecoder,
    DrivePositions,
    FloatArray,
    McapReaderBase,
    SkipMessageError,
    StateBlockDecoder,
    StateDecoder,
)
from wmr_limit.io._msgdefs import JOINT_STATE, TWIST, TWIST_STAMPED, normalize_ros_type
from wmr_limit.io.base import LogFormat, printable
from wmr_limit.robot import Robot

__all__ = [
    "CDR_FAST",
    "FastDecoders",
    "JointArrays",
    "McapRos2Reader",
    "find_joint_prefix",
    "rosbag2_files",
    "rosbag2_storage",
]

_NAME_CACHE = 64


class _JointLayout(NamedTuple):
    """Where a JointState's names put the robot's joints: the index of each steering and
    drive joint (-1: absent), and, when every one is present (and there are two or more),
    an ``itemgetter`` that takes their values from the arrays in one C call (a generator
    expression per message was a tenth of reading a long log)."""

    steer_at: list[int]
    drive_at: list[int]
    take_steer: Callable[[Sequence[float]], tuple[float, ...]] | None
    take_drive: Callable[[Sequence[float]], tuple[float, ...]] | None

    @classmethod
    def of(cls, steer_at: list[int], drive_at: list[int]) -> _JointLayout:
        def getter(at: list[int]) -> Callable[[Sequence[float]], tuple[float, ...]] | None:
            return operator.itemgetter(*at) if len(at) >= 2 and min(at) >= 0 else None

        return cls(steer_at, drive_at, getter(steer_at), getter(drive_at))


#: payload -> (joint names, positions, velocities), each array possibly empty
JointArrays = Callable[[bytes], tuple[tuple[str, ...], Sequence[float], Sequence[float]]]


@dataclass(frozen=True, slots=True)
class FastDecoders:
    """Struct decoders of one wire format for the three standard messages.

    Attributes:
        twist: payload -> (linear.x, linear.y, angular.z) of a Twist.
        twist_stamped: the same of a TwistStamped.
        joint_state: a new decoder of payload -> (name, position, velocity) of a JointState,
            for the messages of one channel (it may keep what they share, their layout).
        applies: whether a payload is in the form they read (e.g. little-endian CDR); others
            go to the generic decoder.
        twist_block, twist_stamped_block: payloads (one channel's) -> ``(messages, 3)``, as
            ``twist`` and ``twist_stamped`` of each, or None where they cannot read them all
            in one go (they are then decoded one by one); None: no such decoder.

    A ``joint_state`` decoder that is a :class:`~wmr_limit.io._cdr.JointStateDecoder` reads
    blocks of payloads too (:meth:`~wmr_limit.io._cdr.JointStateDecoder.block`).  The block
    decoders check the payloads' form themselves (``applies`` is not asked of each).
    """

    twist: CommandDecoder
    twist_stamped: CommandDecoder
    joint_state: Callable[[], JointArrays]
    applies: Callable[[bytes], bool]
    twist_block: CommandBlockDecoder | None = None
    twist_stamped_block: CommandBlockDecoder | None = None


def _little_endian_cdr(data: bytes) -> bool:
    return data[:2] == _cdr.LITTLE_ENDIAN_CDR


#: The decoders of :mod:`wmr_limit.io._cdr`, for plain little-endian CDR.
CDR_FAST = FastDecoders(
    _cdr.twist,
    _cdr.twist_stamped,
    _cdr.JointStateDecoder,
    _little_endian_cdr,
    _cdr.twist_block,
    _cdr.twist_stamped_block,
)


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
    has_block_decoders = True  # for plain little-endian CDR (CDR_FAST)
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
        self._steer_joints = robot.steer_joints
        self._drive_joints = robot.drive_joints
        self._joint_prefix = robot.joint_prefix
        files, log_format = self._container(path)
        super().__init__(
            path,
            robot,
            format=log_format,
            files=files,
            cmd_topic=cmd_topic,
            state_topic=state_topic,
            strict=strict,
            validate_crc=validate_crc,
            notes=notes,
            file=file,
        )

    def _container(self, path: Path) -> tuple[list[Path] | None, LogFormat]:
        """The files to open (None: ``path`` itself) and the format they make."""
        if path.is_dir():
            return rosbag2_files(path), "rosbag2"
        return None, "mcap-ros2"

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

    def _fast_decoders(self, channel: Channel, schema: Schema | None) -> FastDecoders | None:
        """The struct decoders that fit this channel's schema, or None (the generic decoder
        then)."""
        if schema is None or schema.encoding != "ros2msg":
            return None
        try:
            text = schema.data.decode("utf-8")
        except UnicodeDecodeError:
            return None
        return CDR_FAST if _cdr.standard_layout(normalize_ros_type(schema.name), text) else None

    def _generic_command(
        self, file_index: int, channel: Channel, schema: Schema | None
    ) -> CommandDecoder:
        """(linear.x, linear.y, angular.z) of a Twist or TwistStamped, by the generic decoder."""
        decode = self._decoder(file_index, channel, schema)
        if schema is not None and normalize_ros_type(schema.name) == TWIST_STAMPED:

            def generic(data: bytes) -> tuple[float, float, float]:
                twist = decode(data).twist
                return twist.linear.x, twist.linear.y, twist.angular.z

        else:

            def generic(data: bytes) -> tuple[float, float, float]:
                twist = decode(data)
                return twist.linear.x, twist.linear.y, twist.angular.z

        return generic

    def _generic_joint_arrays(
        self, file_index: int, channel: Channel, schema: Schema | None
    ) -> JointArrays:
        """(name, position, velocity) of a JointState, by the generic decoder."""
        decode = self._decoder(file_index, channel, schema)

        def generic(data: bytes) -> tuple[tuple[str, ...], Sequence[float], Sequence[float]]:
            message = decode(data)
            return tuple(message.name), message.position, message.velocity

        return generic

    def _command_decoder(
        self, file_index: int, channel: Channel, schema: Schema | None
    ) -> CommandDecoder:
        return self._command_decoders(file_index, channel, schema)[0]

    def _command_decoders(
        self, file_index: int, channel: Channel, schema: Schema | None
    ) -> tuple[CommandDecoder, CommandBlockDecoder | None]:
        generic = self._generic_command(file_index, channel, schema)
        fast = self._fast_decoders(channel, schema)
        if fast is None:
            return generic, None
        if schema is not None and normalize_ros_type(schema.name) == TWIST_STAMPED:
            return _checked(fast.twist_stamped, generic, fast.applies, fast.twist_stamped_block)
        return _checked(fast.twist, generic, fast.applies, fast.twist_block)

    def _state_decoder(
        self, file_index: int, channel: Channel, schema: Schema | None
    ) -> StateDecoder:
        return self._state_decoders(file_index, channel, schema)[0]

    def _state_decoders(
        self, file_index: int, channel: Channel, schema: Schema | None
    ) -> tuple[StateDecoder, StateBlockDecoder | None]:
        generic = self._generic_joint_arrays(file_index, channel, schema)
        fast = self._fast_decoders(channel, schema)
        arrays_block: Callable[[Sequence[bytes]], _cdr.JointStateBlock | None] | None = None
        if fast is None:
            arrays: JointArrays = generic
        else:
            joint_state = fast.joint_state()
            block = joint_state.block if isinstance(joint_state, _cdr.JointStateDecoder) else None
            arrays, arrays_block = _checked(joint_state, generic, fast.applies, block)
        steer_joints = self._steer_joints
        drive_joints = self._drive_joints
        cache: dict[tuple[str, ...], _JointLayout] = {}
        nan = math.nan

        def state(data: bytes) -> tuple[tuple[float, ...], tuple[float, ...], Sequence[str]]:
            names, position, velocity = arrays(data)
            count = len(names)
            if (position and len(position) != count) or (velocity and len(velocity) != count):
                raise SkipMessageError(
                    f"JointState arrays differ in length (name {count}, position"
                    f" {len(position)}, velocity {len(velocity)})"
                )
            layout = cache.get(names)
            if layout is None:
                first: dict[str, int] = {}
                for i, name in enumerate(names):
                    first.setdefault(name, i)
                layout = _JointLayout.of(
                    [first.get(j, -1) for j in steer_joints],
                    [first.get(j, -1) for j in drive_joints],
                )
                if len(cache) >= _NAME_CACHE:
                    cache.clear()
                cache[names] = layout
            steer_at, drive_at, take_steer, take_drive = layout
            if take_steer is not None and position:
                steer = take_steer(position)
            else:
                steer = tuple(position[i] if i >= 0 and position else nan for i in steer_at)
            if take_drive is not None and velocity:
                drive = take_drive(velocity)
            elif velocity or not position or max(drive_at) < 0:
                drive = tuple(velocity[i] if i >= 0 and velocity else nan for i in drive_at)
            else:  # drive joints without velocities: their positions, differenced later
                drive = DrivePositions(position[i] if i >= 0 else nan for i in drive_at)
            return steer, drive, names

        if arrays_block is None:
            return state, None
        read_block = arrays_block

        def state_block(payloads: Sequence[bytes]) -> tuple[FloatArray, FloatArray] | None:
            """What ``state`` gives for each payload, when they all have one layout that
            holds every configured joint with a position and a velocity (None otherwise)."""
            found = read_block(payloads)
            if found is None:
                return None
            names, position, velocity = found
            count = len(names)
            layout = cache.get(names)
            if (
                layout is None
                or position.shape[1] != count
                or velocity.shape[1] != count
                or min(layout.steer_at) < 0
                or min(layout.drive_at) < 0
            ):
                return None
            return position[:, layout.steer_at], velocity[:, layout.drive_at]

        return state, state_block

    def _names_decoder(
        self, file_index: int, channel: Channel, schema: Schema | None
    ) -> Callable[[bytes], Sequence[str]]:
        arrays = self._generic_joint_arrays(file_index, channel, schema)

        def names(data: bytes) -> Sequence[str]:
            return arrays(data)[0]

        return names

    # -- names ------------------------------------------------------------------------------

    def _expected_names(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys(self._steer_joints + self._drive_joints))

    def _name_kind(self) -> str:
        return "joints"

    def _names_fix(self) -> str:
        return (
            "set steer_joint and drive_joint of each [[wheels]] in the robot file to joint"
            " names of the log (or joint_prefix, for a namespace before all of them)"
        )

    def _check_names(self, expected: Sequence[str], seen: dict[str, None], count: int) -> None:
        """As the base class, but when the log's joints are the robot's under another prefix,
        the error says which (`joint_prefix`)."""
        if all(name in seen for name in expected):
            return
        prefix = find_joint_prefix(self.robot, seen)
        if prefix is None or prefix == self._joint_prefix:
            super()._check_names(expected, seen, count)
            return
        missing = [name for name in expected if name not in seen]
        raise LogReadError(
            f"no joints {', '.join(missing)} in the first {count} messages, but the log has"
            f" them with the prefix {prefix!r}; pass `joint_prefix` {prefix!r} (or set"
            f" joint_prefix = {json.dumps(prefix)} in the robot file)",
            path=self.path,
            where=f"topic {self.state_topic}",
        )

    def _split_names(self, names: tuple[str, ...]) -> tuple[tuple[str, ...], tuple[str, ...]]:
        return names, ()


def find_joint_prefix(robot: Robot, names: Iterable[str]) -> str | None:
    """The joint prefix under which every joint of ``robot`` is among ``names`` (a log's
    joint names), or None when no one prefix fits them all.

    The robot's own :attr:`~wmr_limit.robot.Robot.joint_prefix` is not used: the answer is
    what it should be ('' when the log has the bare ``steer_joint`` and ``drive_joint``
    names).  When several fit, the shortest.
    """
    present = set(names)
    bare = [w.steer_joint for w in robot.wheels] + [w.drive_joint for w in robot.wheels]
    first = bare[0]
    candidates = sorted({n[: len(n) - len(first)] for n in present if n.endswith(first)}, key=len)
    for prefix in candidates:
        if all(prefix + joint in present for joint in bare):
            return prefix
    return None


_T = TypeVar("_T")
_B = TypeVar("_B")


def _checked(
    fast: Callable[[bytes], _T],
    generic: Callable[[bytes], _T],
    applies: Callable[[bytes], bool],
    block: Callable[[Sequence[bytes]], _B | None] | None = None,
) -> tuple[Callable[[bytes], _T], Callable[[Sequence[bytes]], _B | None] | None]:
    """``fast`` for the payloads it ``applies`` to, once it has agreed with ``generic`` on the
    channel's first message; ``generic`` for everything else (and for good if they differ).

    And ``block`` (``fast`` over many payloads, None where it cannot read them all) as the
    second: it answers only once ``fast`` is in use, so that it gives what the first would
    give for each payload; None without ``block``.
    """
    checked = False
    use_fast = True  # (closure variables: a dict's items were two lookups a message)

    def decode(data: bytes) -> _T:
        nonlocal checked, use_fast
        if use_fast and applies(data):
            if checked:
                try:
                    return fast(data)
                except (struct.error, ValueError, UnicodeDecodeError):
                    return generic(data)
            reference = generic(data)
            try:
                agrees = _same(fast(data), reference)
            except (struct.error, ValueError, UnicodeDecodeError):
                agrees = False
            checked = True
            use_fast = agrees
            return reference
        return generic(data)

    if block is None:
        return decode, None
    fast_block = block

    def decode_block(payloads: Sequence[bytes]) -> _B | None:
        return fast_block(payloads) if checked and use_fast else None

    return decode, decode_block


def _same(a: object, b: object) -> bool:
    """Equal values, NaN equal to NaN, any sequence equal to a tuple of the same items."""
    if isinstance(a, str) or isinstance(b, str):
        return a == b
    if isinstance(a, Sequence) and isinstance(b, Sequence):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, float) and isinstance(b, float):
        return a == b or (math.isnan(a) and math.isnan(b))
    return a == b


def rosbag2_storage(folder: Path | str) -> tuple[str, str]:
    """(storage identifier, compression) of a rosbag2 folder from its metadata.yaml: the
    storage as written ('' when the key is absent: mcap), the compression format ('' for an
    uncompressed bag).

    Raises:
        LogReadError: no readable metadata.yaml (the message says what the folder holds).
    """
    text = _metadata_text(Path(folder))
    compression = _yaml_scalar(text, "compression_format")
    mode = _yaml_scalar(text, "compression_mode")
    if mode.lower() in ("", "none") and not compression:
        return _yaml_scalar(text, "storage_identifier"), ""
    return _yaml_scalar(text, "storage_identifier"), compression or mode


def _metadata_text(folder: Path) -> str:
    meta = folder / "metadata.yaml"
    try:
        return meta.read_text(encoding="utf-8")
    except FileNotFoundError as err:
        raise LogReadError(
            "a folder must be a rosbag2 bag with a metadata.yaml" + _folder_hint(folder),
            path=folder,
        ) from err
    except (OSError, UnicodeDecodeError) as err:
        raise LogReadError(f"cannot read metadata.yaml: {err}", path=meta) from err


def _folder_hint(folder: Path) -> str:
    """What to pass instead of a folder that is no rosbag2 bag, from what it holds."""
    try:
        entries = sorted(folder.iterdir(), key=lambda p: _natural_key(p.name))
    except OSError:
        entries = []
    bags = [p.name for p in entries if p.is_dir() and (p / "metadata.yaml").is_file()]
    if bags:
        shown = ", ".join(printable(name) for name in bags[:5]) + (", ..." if len(bags) > 5 else "")
        return (
            f"; it holds {len(bags)} rosbag2 bag(s) ({shown}): pass one of them (replay and"
            " stats also take the folder itself, as a set of logs)"
        )
    files = [p.name for p in entries if p.suffix.lower() in (".mcap", ".db3", ".bag")]
    if files:
        shown = ", ".join(printable(name) for name in files[:5]) + (
            ", ..." if len(files) > 5 else ""
        )
        kind = "MCAP" if all(name.lower().endswith(".mcap") for name in files) else "log"
        return f"; pass one of its {kind} files instead: {shown}"
    return "; pass an .mcap file, a .db3 or .bag file, a rosbag2 folder or a CSV log"


def rosbag2_files(folder: Path | str) -> list[Path]:
    """The MCAP files of an uncompressed rosbag2 folder in storage mcap, in recording order.

    Raises:
        LogReadError: no metadata.yaml, a storage other than mcap or a compressed bag (both
            read by :class:`wmr_limit.io.rosbag.RosbagReader`), or a listed file that is
            missing.
    """
    folder = Path(folder)
    meta = folder / "metadata.yaml"
    text = _metadata_text(folder)
    storage, compression = rosbag2_storage(folder)
    if storage and storage != "mcap":
        raise LogReadError(
            f"rosbag2 storage '{printable(storage)}' is not MCAP; open the bag with open_log"
            " (or wmr_limit.io.rosbag.RosbagReader), which reads sqlite3 bags",
            path=meta,
            where="storage_identifier",
        )
    if compression:
        raise LogReadError(
            f"rosbag2 bag compressed with '{printable(compression)}'; open it with open_log"
            " (or wmr_limit.io.rosbag.RosbagReader), which decompresses it",
            path=meta,
            where="compression_format",
        )
    names = _yaml_list(text, "relative_file_paths")
    if not names:
        names = sorted((p.name for p in folder.glob("*.mcap")), key=_natural_key)
    if not names:
        raise LogReadError(
            "the rosbag2 folder holds no .mcap files; copy the bag's files back in, or pass"
            " another bag",
            path=folder,
        )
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
