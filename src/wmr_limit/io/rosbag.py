"""rosbag2 bags in sqlite3 storage (or compressed by rosbag2), ``.db3`` files and ROS 1
``.bag`` files, read through `rosbags <https://gitlab.com/ternaris/rosbags>`_.

No ROS install is needed: rosbags reads the containers (its ``rosbag2.Reader`` and
``rosbag1.Reader``) and deserializes messages from the definitions stored in the bag, or,
for a rosbag2 database written before message definitions were stored (Humble and older:
``.db3`` schema 3 and lower), from its ROS 2 Humble type store.

What is read is what :mod:`wmr_limit.io.mcap_ros2` reads, with the same decoding: commands
``geometry_msgs/msg/Twist`` or ``TwistStamped`` on ``cmd_topic`` (default ``/cmd_vel``),
wheel states ``sensor_msgs/msg/JointState`` on ``state_topic`` (default ``/joint_states``)
matched by joint name (the robot's ``joint_prefix`` applies), every sample stamped with the
bag's receive time (rosbag2's timestamp, ROS 1's record time).  ROS 1 types are named as
rosbags names them, the ROS 2 way (``geometry_msgs/msg/Twist``).  Each connection's
messages go through struct decoders (:mod:`wmr_limit.io._cdr` for CDR, :mod:`wmr_limit.io._ros1`
for ROS 1) when its definition is the standard one and they agree with rosbags' deserializer
on its first message; otherwise through that deserializer.  Skips, bounds, the joint-name
check and strict mode are those of :mod:`wmr_limit.io._mcap_reader`.

Limits: the reader opens the bag by its path, so a file sniffed by
:func:`~wmr_limit.io.detect.open_log` is opened a second time by rosbags.  A compressed
rosbag2 bag in ``file`` mode is decompressed by rosbags into a temporary folder while the
reader is open.  A read error in the middle of a bag (a damaged chunk) ends the stream with a
warning that counts what was read (an error in strict mode); there is no resynchronisation
as in the MCAP reader.  ``validate_crc`` has no effect: these containers carry no checksums
(rosbags checks none in rosbag2's MCAP storage).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any, ClassVar, Literal

from mcap.records import Channel, Schema
from rosbags.interfaces import Connection, MessageDefinitionFormat
from rosbags.rosbag1 import Reader as Ros1Reader
from rosbags.rosbag2 import Reader as Ros2Reader
from rosbags.typesys import Stores, get_types_from_idl, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from wmr_limit.errors import LogReadError
from wmr_limit.io import _cdr, _ros1
from wmr_limit.io._mcap_reader import Message
from wmr_limit.io._mcap_scan import Problems, TopicChannels
from wmr_limit.io._msgdefs import JOINT_STATE, TWIST, TWIST_STAMPED
from wmr_limit.io.base import LogFormat, TopicInfo, printable
from wmr_limit.io.mcap_ros2 import (
    CDR_FAST,
    FastDecoders,
    JointArrays,
    McapRos2Reader,
    rosbag2_storage,
)
from wmr_limit.robot import Robot

__all__ = ["ROS1_FAST", "Ros1BagReader", "RosbagReader"]

_NANOSECONDS = 1_000_000_000
_WANTED_TYPES = (TWIST, TWIST_STAMPED, JOINT_STATE)


def _always(data: bytes) -> bool:
    return True


def _ros1_joint_state() -> JointArrays:
    return _ros1.joint_state


#: The struct decoders of :mod:`wmr_limit.io._ros1` (every ROS 1 payload is in their form).
ROS1_FAST = FastDecoders(_ros1.twist, _ros1.twist_stamped, _ros1_joint_state, _always)


class _RosbagsReader(McapRos2Reader):
    """What the rosbag2 and ROS 1 readers share: a rosbags reader, opened once, whose
    connections are presented as MCAP channels to :class:`McapRos2Reader`'s decoding."""

    #: ``cdr`` or ``ros1``: how payloads are serialized.
    wire: ClassVar[Literal["cdr", "ros1"]]
    #: what the error messages call the container
    container: ClassVar[str]
    #: why ``validate_crc`` does nothing here
    no_crc: ClassVar[str]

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
    ) -> None:
        self._bag: Ros1Reader | Ros2Reader | None = None
        self._channel_of: dict[int, tuple[Channel, Schema]] = {}
        self._stores: dict[int, Typestore] = {}
        notes = list(notes)
        if validate_crc:
            notes.append(f"validate_crc has no effect: {self.no_crc}")
        super().__init__(
            path,
            robot,
            cmd_topic=cmd_topic,
            state_topic=state_topic,
            strict=strict,
            validate_crc=validate_crc,
            notes=notes,
        )

    # -- the container ----------------------------------------------------------------------

    def _container(self, path: Path) -> tuple[list[Path] | None, LogFormat]:
        return None, self._format_of(path)

    @staticmethod
    def _format_of(path: Path) -> LogFormat:
        """The log format a bag at ``path`` is (``info`` and ``run.json`` name it)."""
        raise NotImplementedError

    def _make_bag(self) -> Ros1Reader | Ros2Reader:
        raise NotImplementedError

    def _explain(self, err: Exception) -> str:
        """One line for an error rosbags raised while opening: what it is and the fix."""
        raise NotImplementedError

    def _open(self, files: Sequence[Path] | None) -> None:
        try:
            bag = self._make_bag()
            bag.open()
        except LogReadError:
            raise
        except PermissionError as err:
            raise LogReadError(f"cannot read: {err.strerror}", path=self.path) from err
        except Exception as err:  # rosbags raises assorted errors on damaged input
            raise LogReadError(self._explain(err), path=self.path) from err
        self._bag = bag
        if bag.message_count == 0:
            raise LogReadError(
                f"the {self.container} holds no messages (the recording stopped before the"
                " first one?); pass a bag with data",
                path=self.path,
            )
        for connection in bag.connections:
            self._channel_of[connection.id] = self._as_channel(connection)

    def _as_channel(self, connection: Connection) -> tuple[Channel, Schema]:
        fmt = connection.msgdef.format
        encoding = {
            MessageDefinitionFormat.MSG: "ros1msg" if self.wire == "ros1" else "ros2msg",
            MessageDefinitionFormat.IDL: "ros2idl",
        }.get(fmt, "")
        channel = Channel(
            id=connection.id,
            schema_id=connection.id,
            topic=connection.topic,
            message_encoding=self.wire,
            metadata={},
        )
        data = connection.msgdef.data.encode("utf-8") if encoding else b""
        return channel, Schema(
            id=connection.id, name=connection.msgtype, encoding=encoding, data=data
        )

    def close(self) -> None:
        bag, self._bag = self._bag, None
        if bag is not None:
            bag.close()

    @property
    def closed(self) -> bool:
        return self._bag is None

    def _channels(self, wanted: Sequence[str]) -> tuple[TopicChannels, list[str]]:
        topics: TopicChannels = {}
        for channel, schema in self._channel_of.values():
            topics.setdefault(channel.topic, []).append((channel, schema))
        return topics, []

    def _message_streams(
        self,
        topics: frozenset[str],
        problems: Problems,
        *,
        validate_crc: bool,
        firsts: list[int] | None = None,
    ) -> Iterator[tuple[int, Iterable[Message]]]:
        yield 0, self._messages(topics, problems)
        bag = self._bag
        if firsts is not None and bag is not None and bag.message_count:
            firsts.append(bag.start_time)  # the earliest message, any topic (the index's)

    def _messages(self, topics: frozenset[str], problems: Problems) -> Iterator[Message]:
        bag = self._bag
        if bag is None:
            raise ValueError("the log is closed")
        connections = [c for c in bag.connections if c.topic in topics]
        if not connections:  # (rosbags reads every connection when given none)
            return
        channel_of = self._channel_of
        count = 0
        stream = bag.messages(connections=connections)
        while True:
            try:
                connection, timestamp, data = next(stream)
            except StopIteration:
                return
            except Exception as err:  # a damaged chunk or page: the rest cannot be read
                problems.report(
                    f"cannot read past message {count} ({printable(err, 200)}); read"
                    f" {count} messages, the rest is lost"
                )
                return
            channel, schema = channel_of[connection.id]
            count += 1
            yield channel, schema, timestamp, data, -1

    def _topic_infos(
        self, notes: list[str]
    ) -> tuple[tuple[TopicInfo, ...], int | None, int | None]:
        """Counts of every topic from the bag's index; log times of the command and state
        topics from their messages (the others' are not read: a bag may hold gigabytes of
        images)."""
        bag = self._bag
        assert bag is not None
        read = frozenset({self.command_topic, self.state_topic})
        times: dict[str, list[int]] = {}
        for channel, _, log_time, _, _ in self._messages(
            read, Problems(self.path, notes, strict=False)
        ):
            span = times.setdefault(channel.topic, [log_time, log_time])
            span[0] = min(span[0], log_time)
            span[1] = max(span[1], log_time)
        counts: dict[str, int] = {}
        types: dict[str, str] = {}
        for connection in bag.connections:
            counts[connection.topic] = counts.get(connection.topic, 0) + connection.msgcount
            types.setdefault(connection.topic, connection.msgtype)
        infos = []
        for topic, count in counts.items():
            first, last = times.get(topic, (None, None))
            infos.append(
                TopicInfo(
                    name=topic,
                    message_type=types[topic],
                    encoding=self.wire,
                    count=count,
                    first_time=None if first is None else first / _NANOSECONDS,
                    last_time=None if last is None else last / _NANOSECONDS,
                )
            )
        if bag.message_count == 0:
            return tuple(infos), None, None
        return tuple(infos), bag.start_time, bag.end_time - 1  # (rosbags: end is exclusive)

    # -- types and decoding -----------------------------------------------------------------

    def _is_command(self, channel: Channel, schema: Schema | None) -> bool:
        return (
            channel.message_encoding == self.wire
            and schema is not None
            and schema.name in (TWIST, TWIST_STAMPED)
        )

    def _is_state(self, channel: Channel, schema: Schema | None) -> bool:
        return (
            channel.message_encoding == self.wire
            and schema is not None
            and schema.name == JOINT_STATE
        )

    def _type_of(self, schema: Schema | None) -> str:
        return schema.name if schema is not None else ""

    def _store(self, channel: Channel, schema: Schema | None) -> Typestore:
        """The type store for one connection: the bag's definition of its type, else the
        ROS 2 Humble store."""
        store = self._stores.get(channel.id)
        if store is not None:
            return store
        assert schema is not None  # every rosbags connection has one (_as_channel)
        where = f"topic {printable(channel.topic)}"
        try:
            if not schema.encoding:
                store = get_typestore(Stores.ROS2_HUMBLE)
                store.get_msgdef(schema.name)  # KeyError for a type it does not know
            else:
                store = get_typestore(Stores.EMPTY)
                text = schema.data.decode("utf-8")
                if schema.encoding == "ros2idl":
                    store.register(_idl_types(text))
                else:
                    store.register(get_types_from_msg(text, schema.name))
                store.get_msgdef(schema.name)
        except Exception as err:  # the parsers raise assorted errors
            raise LogReadError(
                f"cannot parse the message definition of {printable(schema.name)}"
                f" ({printable(err, 200)}); the bag's definition is damaged",
                path=self.path,
                where=where,
            ) from err
        self._stores[channel.id] = store
        return store

    def _decoder(
        self, file_index: int, channel: Channel, schema: Schema | None
    ) -> Callable[[bytes], Any]:
        store = self._store(channel, schema)
        assert schema is not None
        typename = schema.name
        deserialize = store.deserialize_ros1 if self.wire == "ros1" else store.deserialize_cdr

        def decode(data: bytes) -> Any:
            return deserialize(data, typename)

        return decode

    def _generic_joint_arrays(
        self, file_index: int, channel: Channel, schema: Schema | None
    ) -> JointArrays:
        decode = self._decoder(file_index, channel, schema)

        def generic(data: bytes) -> tuple[tuple[str, ...], Sequence[float], Sequence[float]]:
            message = decode(data)
            # rosbags gives numpy arrays; the sample streams carry Python floats.
            return tuple(message.name), message.position.tolist(), message.velocity.tolist()

        return generic

    def _fast_decoders(self, channel: Channel, schema: Schema | None) -> FastDecoders | None:
        """The struct decoders when the store's definition of the type is the standard one."""
        if schema is None:
            return None
        store = self._store(channel, schema)
        ros_version = 1 if self.wire == "ros1" else 2
        try:
            text = store.generate_msgdef(schema.name, ros_version=ros_version)[0]
        except Exception:  # an odd definition: the generic decoder then
            return None
        if self.wire == "ros1":
            return ROS1_FAST if _ros1.standard_layout(schema.name, text) else None
        return CDR_FAST if _cdr.standard_layout(schema.name, text) else None


class RosbagReader(_RosbagsReader):
    """Reads a rosbag2 bag through rosbags: a folder in sqlite3 storage, a folder compressed
    by rosbag2 (either storage), or one ``.db3`` file.

    Args:
        path: the bag folder (with ``metadata.yaml``) or a ``.db3`` file.
        robot: gives the joint names and the wheel order.
        cmd_topic, state_topic, strict, validate_crc, notes: as
            :class:`~wmr_limit.io.mcap_ros2.McapRos2Reader`.

    Raises:
        LogReadError: the bag cannot be opened (the message names what it is and the fix),
            holds no messages, or lacks the command topic.
    """

    wire: ClassVar[Literal["cdr", "ros1"]] = "cdr"
    container = "rosbag2 bag"
    no_crc = "a .db3 carries no checksums, and rosbags checks none in MCAP storage"

    @staticmethod
    def _format_of(path: Path) -> LogFormat:
        storage = "mcap" if path.is_dir() and _storage(path) == "mcap" else "sqlite3"
        return "rosbag2" if storage == "mcap" else "rosbag2-sqlite3"

    def _make_bag(self) -> Ros2Reader:
        if self.path.is_file():
            _check_part_of_bag(self.path, self._notes)
        for database in _databases(self.path):
            _note_write_ahead_log(database, self._init_warnings)
        return Ros2Reader(self.path)

    def _explain(self, err: Exception) -> str:
        return _explain_rosbag2(err, self.path)


class Ros1BagReader(_RosbagsReader):
    """Reads a ROS 1 bag (format 2.0; chunks uncompressed, bz2 or lz4) through rosbags.

    Args:
        path: the ``.bag`` file.
        robot, cmd_topic, state_topic, strict, validate_crc, notes: as
            :class:`RosbagReader`.

    Raises:
        LogReadError: the bag cannot be opened (not indexed, encrypted, another format
            version, a damaged index: the message says which and the fix), holds no
            messages, or lacks the command topic.
    """

    wire: ClassVar[Literal["cdr", "ros1"]] = "ros1"
    has_block_decoders = False  # ROS1_FAST has no block forms
    container = "ROS 1 bag"
    no_crc = "a ROS 1 bag carries no checksums"
    command_what = f"{TWIST} or {TWIST_STAMPED} (ros1)"
    state_what = f"{JOINT_STATE} (ros1)"

    @staticmethod
    def _format_of(path: Path) -> LogFormat:
        return "ros1"

    def _make_bag(self) -> Ros1Reader:
        return Ros1Reader(self.path)

    def _explain(self, err: Exception) -> str:
        return _explain_ros1(err)


# -- what the errors say ----------------------------------------------------------------------


def _explain_ros1(err: Exception) -> str:
    text = str(err.args[0]) if err.args else type(err).__name__
    shown = printable(text, 200)
    if "not indexed" in text:
        return (
            "a ROS 1 bag without an index (its recording did not finish?); rebuild the index"
            " with 'rosbag reindex' (ROS 1) and pass the result"
        )
    if "encryption" in text:
        return f"an encrypted ROS 1 bag ({shown}); decrypt it with 'rosbag decrypt' first"
    if text.startswith("Compression"):
        return (
            f"a ROS 1 bag with chunks in a compression wmr-limit cannot read ({shown}; bz2"
            " and lz4 are read); 'rosbag decompress' it first"
        )
    if "version" in text.lower() and "Bag" in text:
        return (
            f"a ROS 1 bag in another format version ({shown}); only format 2.0 is read:"
            " convert it with ROS 1's rosbag tools, or re-record it"
        )
    if "empty" in text:
        return "the file is empty; pass a ROS 1 bag with data"
    return (
        f"a ROS 1 bag that cannot be read ({shown}); it is damaged or cut short: rebuild its"
        " index with 'rosbag reindex' (ROS 1), or re-copy it"
    )


def _explain_rosbag2(err: Exception, path: Path) -> str:
    text = str(err.args[0]) if err.args else type(err).__name__
    # rosbags names the file in its messages; ours name it once, in front.
    shown = printable(text.replace(f" {path}", ""), 200)
    if "Unrecognized storage format" in text:
        return (
            "a SQLite file read as a rosbag2 database must be named .db3; rename it (or pass"
            " the bag folder)"
        )
    if "missing tables" in text:
        return (
            "a SQLite database, but no rosbag2 bag (it has no topics and messages tables);"
            " pass a .db3 file that 'ros2 bag record' wrote"
        )
    if "Cannot open database" in text:
        return (
            f"a rosbag2 database that SQLite cannot open ({shown}); it is damaged or cut"
            " short: re-copy it, or repair it with 'ros2 bag reindex'"
        )
    if "database files are missing" in text:
        return (
            f"metadata.yaml lists files that are missing ({shown}); restore them or remove"
            " them from relative_file_paths"
        )
    if "Compression format" in text:
        return (
            f"a rosbag2 bag compressed in a format wmr-limit cannot read ({shown}; zstd is"
            " read); decompress it with 'ros2 bag convert'"
        )
    if "version" in text and "not supported" in text:
        return (
            f"a rosbag2 bag of a newer metadata version ({shown}); convert it with"
            " 'ros2 bag convert', or update rosbags"
        )
    if "Serialization format" in text:
        return f"a rosbag2 bag whose messages are not CDR ({shown}); only cdr is read"
    if "metadata key is missing" in text or "metadata" in text.lower():
        return (
            f"metadata.yaml is incomplete or damaged ({shown}); rebuild it with"
            " 'ros2 bag reindex' (ROS 2)"
        )
    return (
        f"a rosbag2 bag that cannot be read ({printable(type(err).__name__)}: {shown}); it is"
        " damaged or cut short: re-copy it"
    )


def _idl_types(text: str) -> dict[str, Any]:
    """The types of a ros2idl definition: one IDL text, or several after ``IDL: name`` lines
    between separators (as rosbag2 stores a type and its dependencies).  Preprocessor lines
    (``#include``, which rosidl writes and rosbags' IDL parser does not take) are dropped: the
    dependencies are in the text."""
    separator = "=" * 80 + "\n"
    sections = (
        [part.split("\n", 1)[1] for part in text.split(separator)[1:]]
        if text.startswith(f"{separator}IDL: ")
        else [text]
    )
    types: dict[str, Any] = {}
    for idl in sections:
        kept = "\n".join(line for line in idl.splitlines() if not line.lstrip().startswith("#"))
        types.update(get_types_from_idl(kept))
    return types


def _storage(folder: Path) -> str:
    return rosbag2_storage(folder)[0] or "mcap"


def _databases(path: Path) -> list[Path]:
    if path.is_file():
        return [path]
    return sorted(path.glob("*.db3"))


def _note_write_ahead_log(database: Path, warnings: list[str]) -> None:
    """A non-empty ``-wal`` beside a database: its changes are not read (rosbags opens the
    database read-only and immutable); say so and how to merge them."""
    wal = database.with_name(database.name + "-wal")
    try:
        size = wal.stat().st_size
    except OSError:
        return
    if size:
        warnings.append(
            f"{database.name}: {wal.name} ({size} bytes) holds messages not yet merged into"
            " the database (the recording did not close cleanly?), and they are not read;"
            f" merge them in a copy of both files with sqlite3 {database.name}"
            " 'PRAGMA wal_checkpoint(TRUNCATE)'"
        )


def _check_part_of_bag(database: Path, notes: list[str]) -> None:
    """A .db3 inside a rosbag2 folder: refuse a compressed one (its payloads are zstd), note
    when the bag has other files."""
    folder = database.parent
    if not (folder / "metadata.yaml").is_file():
        return
    try:
        _, compression = rosbag2_storage(folder)
    except LogReadError:
        return
    if compression:
        raise LogReadError(
            f"this database is part of the rosbag2 bag {folder}, compressed with"
            f" '{printable(compression)}'; pass the bag folder, which is read decompressed",
            path=database,
        )
    others = [p.name for p in folder.glob("*.db3") if p != database]
    if others:
        notes.append(
            f"one of {len(others) + 1} files of the rosbag2 bag {folder}; pass the folder to"
            " read them all as one log"
        )
