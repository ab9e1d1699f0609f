"""What the JSON and ROS 2 MCAP readers share: topics, recovery, counting, info (private).

A subclass says which message types it accepts on the command and state topics and how to
decode one payload; this base resolves the topics (with errors that list what the log has),
streams the samples, drops unusable messages with a counted warning (an error in strict
mode), and builds :class:`~wmr_limit.io.base.LogInfo`.

The messages come from MCAP files through four methods a reader of another container may
replace (:mod:`wmr_limit.io.rosbag` does, for rosbags' readers): :meth:`McapReaderBase._open`,
:meth:`~McapReaderBase._channels`, :meth:`~McapReaderBase._message_streams` and
:meth:`~McapReaderBase._topic_infos`.  Such a reader presents its topics as MCAP
:class:`~mcap.records.Channel` and :class:`~mcap.records.Schema` records (what they are in a
rosbag2 MCAP file anyway), so decoding, checks and counting stay the same for every container.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from itertools import islice
from pathlib import Path
from typing import ClassVar, cast

import numpy as np
from mcap.records import Channel, Schema

from wmr_limit.errors import LogReadError
from wmr_limit.io._logfile import LogFile, ReaderFiles
from wmr_limit.io._mcap_scan import (
    FileScan,
    McapFile,
    Problems,
    TopicChannels,
    collect_channels,
    open_mcap,
)
from wmr_limit.io.base import (
    MAX_ABS_SPEED,
    MAX_ABS_STEER,
    CommandBlock,
    CommandSample,
    FloatArray,
    LogFormat,
    LogInfo,
    Sample,
    SampleOrBlock,
    StateBlock,
    TopicInfo,
    WheelSample,
    printable,
)
from wmr_limit.robot import Robot

__all__ = [
    "BLOCK_MESSAGES",
    "NAME_CHECK_MESSAGES",
    "BadMessageError",
    "CommandBlockDecoder",
    "CommandDecoder",
    "DrivePositions",
    "FloatArray",
    "McapReaderBase",
    "Message",
    "SkipMessageError",
    "StateBlockDecoder",
    "StateDecoder",
    "describe_topics",
]

#: A configured wheel (or joint) name that has not appeared in this many state messages is
#: reported as missing (earlier at the end of the log).  Waiting, rather than checking the
#: first message, allows logs whose publishers split the joints over several messages.
NAME_CHECK_MESSAGES = 100
#: :meth:`McapReaderBase.sample_blocks` decodes this many messages of a file at a time.
BLOCK_MESSAGES = 512

_NANOSECONDS = 1_000_000_000
_LISTED_TOPICS = 25

CommandDecoder = Callable[[bytes], tuple[float, float, float]]
#: (channel, schema, log time in ns, payload, byte offset of its record or -1 when unknown)
Message = tuple[Channel, Schema | None, int, bytes, int]
#: payload -> (steer per robot wheel in rad, drive per robot wheel in rad/s, names present)
StateDecoder = Callable[[bytes], tuple[tuple[float, ...], tuple[float, ...], Sequence[str]]]
#: payloads of one channel -> ``(messages, 3)``: what the channel's CommandDecoder gives for
#: each, or None when it cannot tell for all of them at once (they are decoded one by one)
CommandBlockDecoder = Callable[[Sequence[bytes]], FloatArray | None]
#: payloads of one channel -> (steer, drive), each ``(messages, robot wheels)``: what the
#: channel's StateDecoder gives for each, or None (as above); only for payloads whose every
#: value is there (no NaN for a missing joint, no drive positions for speeds)
StateBlockDecoder = Callable[[Sequence[bytes]], tuple[FloatArray, FloatArray] | None]


class DrivePositions(tuple[float, ...]):
    """What a state decoder returns as ``drive`` when the message has drive joint
    *positions* (rad) but no velocities: the sample pass turns them into speeds (rad/s) by
    differences over the log time, with a warning, instead of leaving no value."""


class SkipMessageError(Exception):
    """This one message cannot be used; it is counted under ``reason`` and skipped."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


class BadMessageError(Exception):
    """A message shows that the log does not fit the robot description: stop."""


def describe_topics(topics: TopicChannels) -> str:
    """``/a (type), /b (type)`` for an error message, or a note that there are none."""
    if not topics:
        return "no topics at all"
    parts = [
        f"{printable(topic)} ({_type_name(*channels[0])})" for topic, channels in topics.items()
    ]
    if len(parts) > _LISTED_TOPICS:
        rest = len(parts) - _LISTED_TOPICS
        parts = [*parts[:_LISTED_TOPICS], f"... and {rest} more"]
    return ", ".join(parts)


def _type_name(channel: Channel, schema: Schema | None) -> str:
    name = printable(schema.name) if schema is not None and schema.name else "no schema"
    encoding = printable(channel.message_encoding) if channel.message_encoding else "no encoding"
    return f"{name}, {encoding}"


class _Skips:
    """Counts skipped messages per (topic, reason); one warning each at the end."""

    def __init__(self, problems: Problems) -> None:
        self.problems = problems
        self.counts: dict[tuple[str, str], list[float]] = {}

    def add(self, topic: str, reason: str, log_time: int, offset: int) -> None:
        reason = printable(reason, 200)
        record = f" (record at byte {offset})" if offset >= 0 else ""
        where = f"{topic} at t={log_time / _NANOSECONDS:.9g} s{record}"
        if self.problems.strict:
            self.problems.report(f"message skipped: {reason}", where=where)
        entry = self.counts.get((topic, reason))
        if entry is None:
            self.counts[(topic, reason)] = [1, log_time / _NANOSECONDS, offset]
        else:
            entry[0] += 1

    def flush(self) -> None:
        for (topic, reason), (count, first, offset) in self.counts.items():
            record = f", record at byte {int(offset)}" if offset >= 0 else ""
            self.problems.report(
                f"skipped {int(count)} messages on {topic}: {reason}"
                f" (first at t={first:.9g} s{record})"
            )
        self.counts.clear()


@dataclass
class _TopicTally:
    """Counts and log-time range (ns) of one topic over all files."""

    name: str
    message_type: str
    encoding: str
    count: int = 0
    first: int | None = None
    last: int | None = None

    @classmethod
    def of(cls, channel: Channel, schema: Schema | None) -> _TopicTally:
        name = schema.name if schema is not None else ""
        return cls(channel.topic, name, channel.message_encoding)

    def add(self, count: int, first: int | None, last: int | None) -> None:
        self.count += count
        if first is not None:
            self.first = first if self.first is None else min(self.first, first)
        if last is not None:
            self.last = last if self.last is None else max(self.last, last)

    def info(self) -> TopicInfo:
        return TopicInfo(
            name=self.name,
            message_type=self.message_type,
            encoding=self.encoding,
            count=self.count,
            first_time=None if self.first is None else self.first / _NANOSECONDS,
            last_time=None if self.last is None else self.last / _NANOSECONDS,
        )


def _tally_from_summary(mcap: McapFile, tallies: dict[str, _TopicTally]) -> None:
    """Add an indexed file's per-topic counts and times (its summary and message indexes)."""
    summary = mcap.summary
    assert summary is not None and summary.statistics is not None
    counts = summary.statistics.channel_message_counts
    times = mcap.topic_times()
    for channel in summary.channels.values():
        tally = tallies.setdefault(
            channel.topic, _TopicTally.of(channel, summary.schemas.get(channel.schema_id))
        )
        tally.add(counts.get(channel.id, 0), *times.get(channel.id, (None, None)))


def _tally_by_scan(mcap: McapFile, tallies: dict[str, _TopicTally]) -> list[str]:
    """Add a file's per-topic counts and times by reading it through; returns the warnings
    of the scan (a truncated file, corrupt chunks) as notes."""
    scan_warnings: list[str] = []
    scan = FileScan(mcap, Problems(mcap.path, scan_warnings, strict=False), tally=True)
    for _ in scan.messages(()):
        pass
    counted = scan.tally or {}
    for channel in scan.channels.values():
        tally = tallies.setdefault(
            channel.topic, _TopicTally.of(channel, scan.schemas.get(channel.schema_id))
        )
        if channel.id in counted:
            count, first, last = counted[channel.id]
            tally.add(count, first, last)
    return scan_warnings


class McapReaderBase(ReaderFiles):
    """Streams commands and wheel states from MCAP files (one, or a rosbag2 folder's).

    The files are opened once, here, and read through those handles by every
    :meth:`samples` and :meth:`info` call until :meth:`close` (or the end of a ``with``
    block).  ``file`` is ``path`` already opened (single files only; see
    :func:`~wmr_limit.io.detect.open_log`): the reader owns it from here on.
    """

    default_cmd_topic: ClassVar[str]
    default_state_topic: ClassVar[str]
    #: Whether :meth:`_command_decoders` and :meth:`_state_decoders` can give block forms;
    #: without, :meth:`sample_blocks` is :meth:`samples` (no run is read ahead).
    has_block_decoders: ClassVar[bool] = False
    command_what: ClassVar[str]  # e.g. "geometry_msgs/msg/Twist or TwistStamped"
    state_what: ClassVar[str]

    def __init__(
        self,
        path: Path | str,
        robot: Robot,
        *,
        format: LogFormat,
        files: Sequence[Path] | None = None,
        cmd_topic: str | None = None,
        state_topic: str | None = None,
        strict: bool = False,
        validate_crc: bool = False,
        notes: Sequence[str] = (),
        file: LogFile | None = None,
    ) -> None:
        self.path = Path(path)
        self.format: LogFormat = format
        self.robot = robot
        self.command_topic = cmd_topic or self.default_cmd_topic
        self.state_topic = state_topic or self.default_state_topic
        self.warnings: list[str] = []
        self._strict = strict
        self._validate_crc = validate_crc
        self._notes = list(notes)
        self._init_warnings: list[str] = []
        self._open_files = [] if file is None else [file]
        self._files: list[McapFile] = []
        try:
            self._open(files)
            self._resolve_topics(explicit_state_topic=state_topic is not None)
        except BaseException:
            self.close()
            raise
        self.warnings.extend(self._init_warnings)

    # -- the container: MCAP files here ------------------------------------------------------

    def _open(self, files: Sequence[Path] | None) -> None:
        """Open the log's files (``files``, else :attr:`path`; none when ``file`` was given)."""
        if not self._open_files:
            for name in files if files is not None else [self.path]:
                self._open_files.append(open_mcap(Path(name)))
        self._files = [McapFile(f) for f in self._open_files]

    def _channels(self, wanted: Sequence[str]) -> tuple[TopicChannels, list[str]]:
        """Every channel by topic, and notes on how they were found (looking at least until
        every topic of ``wanted`` is found)."""
        return collect_channels(self._files, validate_crc=self._validate_crc, wanted=wanted)

    def _message_streams(
        self,
        topics: frozenset[str],
        problems: Problems,
        *,
        validate_crc: bool,
        firsts: list[int] | None = None,
    ) -> Iterator[tuple[int, Iterable[Message]]]:
        """(file index, the messages on ``topics`` in that file's order) for each file;
        recoverable damage goes to ``problems``.  Once a file's messages have been read to
        their end, the earliest log time (ns) of every record read in it, all topics, goes to
        ``firsts`` (the log's start, :attr:`~wmr_limit.io.base.LogReader.start_ns`)."""
        for file_index, mcap in enumerate(self._files):
            scan = FileScan(mcap, problems, validate_crc=validate_crc)
            yield file_index, scan.messages(topics)
            if firsts is not None and scan.first_log_time is not None:
                firsts.append(scan.first_log_time)

    def _topic_infos(
        self, notes: list[str]
    ) -> tuple[tuple[TopicInfo, ...], int | None, int | None]:
        """Every topic with its count and log times, and the log's first and last log time
        (ns); notes on how they were found go to ``notes``."""
        tallies: dict[str, _TopicTally] = {}
        for mcap in self._files:
            if mcap.load().indexed:
                _tally_from_summary(mcap, tallies)
            else:
                notes += _tally_by_scan(mcap, tallies)
        firsts = [t.first for t in tallies.values() if t.first is not None]
        lasts = [t.last for t in tallies.values() if t.last is not None]
        return (
            tuple(t.info() for t in tallies.values()),
            min(firsts) if firsts else None,
            max(lasts) if lasts else None,
        )

    # -- topics -----------------------------------------------------------------------------

    def _resolve_topics(self, *, explicit_state_topic: bool) -> None:
        """Find the command and state topics and check their types (LogReadError)."""
        topics, scan_notes = self._channels((self.command_topic, self.state_topic))
        self._notes += scan_notes
        self._topics = topics
        if self.command_topic not in topics:
            raise self._missing_topic("command", self.command_topic, "cmd_topic", topics)
        types = [self._command_type(ch, sc) for ch, sc in topics[self.command_topic]]
        self.command_type = types[0]
        self.has_wheel_states = self.state_topic in topics
        if self.has_wheel_states:
            for channel, schema in topics[self.state_topic]:
                self._state_type(channel, schema)
        elif explicit_state_topic:
            raise self._missing_topic("wheel-state", self.state_topic, "state_topic", topics)
        else:
            self._note_other_state_topics(topics)

    def _note_other_state_topics(self, topics: TopicChannels) -> None:
        """No default state topic: a warning naming the topics that could be it."""
        others = [t for t, chs in topics.items() if self._is_state(*chs[0])]
        if others:
            self._init_warnings.append(
                f"no wheel states read: topic '{self.state_topic}' is not in the log, but"
                f" {', '.join(others)} carries {self.state_what}; pass state_topic (or"
                " --state-topic) to use it"
            )
        self._notes.append(f"no wheel states: no topic '{self.state_topic}'")

    # -- what a subclass provides ------------------------------------------------------------

    def _is_command(self, channel: Channel, schema: Schema | None) -> bool:
        raise NotImplementedError

    def _is_state(self, channel: Channel, schema: Schema | None) -> bool:
        raise NotImplementedError

    def _command_decoder(
        self, file_index: int, channel: Channel, schema: Schema | None
    ) -> CommandDecoder:
        raise NotImplementedError

    def _state_decoder(
        self, file_index: int, channel: Channel, schema: Schema | None
    ) -> StateDecoder:
        raise NotImplementedError

    def _command_decoders(
        self, file_index: int, channel: Channel, schema: Schema | None
    ) -> tuple[CommandDecoder, CommandBlockDecoder | None]:
        """The channel's command decoder and, where the reader has one, its block form (for
        :meth:`sample_blocks`); by default :meth:`_command_decoder`'s and none.  The sample
        pass asks this one: a reader that overrides it must keep :meth:`_command_decoder`
        its first half."""
        return self._command_decoder(file_index, channel, schema), None

    def _state_decoders(
        self, file_index: int, channel: Channel, schema: Schema | None
    ) -> tuple[StateDecoder, StateBlockDecoder | None]:
        """The channel's state decoder and its block form, as :meth:`_command_decoders`."""
        return self._state_decoder(file_index, channel, schema), None

    def _expected_names(self) -> tuple[str, ...]:
        """The names each wheel-state message is matched by (joints or wheels)."""
        raise NotImplementedError

    def _names_fix(self) -> str:
        """How to fix a configured name that the log never carries."""
        raise NotImplementedError

    def _name_kind(self) -> str:
        raise NotImplementedError

    # -- topics -----------------------------------------------------------------------------

    def _command_type(self, channel: Channel, schema: Schema | None) -> str:
        if not self._is_command(channel, schema):
            raise self._wrong_type(
                "command", channel, schema, self.command_what, "cmd_topic", self._is_command
            )
        return self._type_of(schema)

    def _state_type(self, channel: Channel, schema: Schema | None) -> str:
        if not self._is_state(channel, schema):
            raise self._wrong_type(
                "wheel-state", channel, schema, self.state_what, "state_topic", self._is_state
            )
        return self._type_of(schema)

    def _type_of(self, schema: Schema | None) -> str:
        return schema.name if schema is not None else ""

    def _wrong_type(
        self,
        role: str,
        channel: Channel,
        schema: Schema | None,
        expected: str,
        option: str,
        accepts: Callable[[Channel, Schema | None], bool],
    ) -> LogReadError:
        fitting = [printable(t) for t, chs in self._topics.items() if accepts(*chs[0])]
        topic = printable(channel.topic)
        if topic in fitting:
            # Another channel record of this topic (the summary's, another file's) fits.
            hint = (
                "other records of this topic carry the expected type, so the log is damaged or"
                " mixes types on one topic; re-copy or re-record it"
            )
        elif fitting:
            hint = (
                f"topics of that type: {', '.join(fitting)}; pass {option} (or"
                f" --{option.replace('_', '-')})"
            )
        else:
            hint = f"the log has no topic of that type (it has: {describe_topics(self._topics)})"
        return LogReadError(
            f"{role} topic '{topic}' carries {_type_name(channel, schema)}, expected"
            f" {expected}; {hint}",
            path=self.path,
            where=f"topic {topic}",
        )

    def _missing_topic(
        self, role: str, topic: str, option: str, topics: TopicChannels
    ) -> LogReadError:
        accepts = self._is_command if role == "command" else self._is_state
        fitting = [printable(t) for t, chs in topics.items() if accepts(*chs[0])]
        flag = option.replace("_", "-")
        hint = f"; pass {option} (or --{flag}) to choose one of {', '.join(fitting)}"
        truncated = any((f.summary_note or "").startswith("no footer") for f in self._files)
        cut = "; the file has no footer (truncated?)" if truncated and not topics else ""
        return LogReadError(
            f"no {role} topic '{printable(topic)}' in the log; it has"
            f" {describe_topics(topics)}{cut}" + (hint if fitting else ""),
            path=self.path,
        )

    # -- streaming --------------------------------------------------------------------------

    def samples(self) -> Iterator[Sample]:
        """Stream every command and wheel-state record, in log-time order within the file.

        Messages whose log time is earlier than the previous one on the same topic are
        skipped (counted in :attr:`warnings`), so each stream is non-decreasing in time.
        """
        return cast(Iterator[Sample], self._stream(blocks=False))

    def sample_blocks(self) -> Iterator[SampleOrBlock]:
        """:meth:`samples`, with runs of messages decoded at once and given as blocks.

        The records of each stream (commands, wheel states) are the same as those of
        :meth:`samples`, value for value and in the same order; so are :attr:`warnings`,
        :attr:`start_ns` and every error.  Between the two streams the order may differ: the
        commands of a run of :data:`BLOCK_MESSAGES` messages (of a file) come before its
        wheel states.  A run is one block per stream when each stream's messages there are
        of one channel whose decoder reads them at once (the ROS 2 reader's, for plain
        little-endian CDR in one layout) and none of them would be skipped; otherwise its
        messages are decoded one by one, as by :meth:`samples`.  Under ``strict`` every
        message is (an error must stop at the message that has it).

        The scan reads up to a run ahead of the decoding. When it stops the reading inside a
        run (a damaged chunk, say), the run's messages before are decoded one by one first,
        so the error raised is the one :meth:`samples` raises. One difference remains, when
        a message stops the reading (one that does not fit the robot, say): warnings of the
        scan about the rest of its run (a CRC mismatch further on) may already be in
        :attr:`warnings` beside the error.
        """
        return self._stream(blocks=self.has_block_decoders and not self._strict)

    def _stream(self, *, blocks: bool) -> Iterator[SampleOrBlock]:
        self._check_open()
        self.warnings[:] = list(self._init_warnings)
        problems = Problems(self.path, self.warnings, strict=self._strict)
        stream = _SamplePass(self, problems)
        cmd_topic = self.command_topic
        topics = frozenset({cmd_topic, self.state_topic} if self.has_wheel_states else {cmd_topic})
        firsts: list[int] = []
        streams = self._message_streams(
            topics, problems, validate_crc=self._validate_crc, firsts=firsts
        )
        for file_index, messages in streams:
            if blocks:
                yield from stream.blocks(file_index, messages)
            else:
                yield from stream.one_by_one(file_index, messages, cmd_topic)
        stream.finish()
        self.start_ns = min(firsts) if firsts else None

    def _check_names(self, expected: Sequence[str], seen: dict[str, None], count: int) -> None:
        missing = [name for name in expected if name not in seen]
        if missing:
            raise LogReadError(
                f"no {self._name_kind()} {', '.join(missing)} in the first {count} messages;"
                f" {self._name_kind()} seen: {printable(', '.join(seen), 400) or 'none'};"
                f" {self._names_fix()}",
                path=self.path,
                where=f"topic {self.state_topic}",
            )

    # -- info -------------------------------------------------------------------------------

    def info(self) -> LogInfo:
        """Topics, types, counts and times from the summaries (scanning files without one),
        and the wheel/joint names in the first state messages."""
        self._check_open()
        notes = list(self._notes)
        topics, first, last = self._topic_infos(notes)
        if first is not None:
            self.start_ns = first
        names = self._names_in_first_states() if self.has_wheel_states else ()
        joint_names, wheel_names = self._split_names(names)
        return LogInfo(
            path=self.path,
            format=self.format,
            topics=topics,
            joint_names=joint_names,
            wheel_names=wheel_names,
            start_time=first / _NANOSECONDS if first is not None else None,
            end_time=last / _NANOSECONDS if last is not None else None,
            notes=tuple(notes),
            start_ns=first,
            end_ns=last,
        )

    def _split_names(self, names: tuple[str, ...]) -> tuple[tuple[str, ...], tuple[str, ...]]:
        """(joint_names, wheel_names) of LogInfo from the names in the state messages."""
        raise NotImplementedError

    def _names_in_first_states(self) -> tuple[str, ...]:
        """Names carried by the first NAME_CHECK_MESSAGES state messages (decoded)."""
        seen: dict[str, None] = {}
        count = 0
        decoders: dict[tuple[int, int], Callable[[bytes], Sequence[str]]] = {}
        problems = Problems(self.path, [], strict=False)
        streams = self._message_streams(frozenset({self.state_topic}), problems, validate_crc=False)
        for file_index, messages in streams:
            for channel, schema, _, data, _ in messages:
                key = (file_index, channel.id)
                decoder = decoders.get(key)
                if decoder is None:
                    decoder = self._names_decoder(file_index, channel, schema)
                    decoders[key] = decoder
                try:
                    seen.update(dict.fromkeys(decoder(data)))
                except Exception:  # an undecodable message carries no names
                    continue
                count += 1
                if count >= NAME_CHECK_MESSAGES:
                    break
            if count >= NAME_CHECK_MESSAGES:
                break
        return tuple(seen)

    def _names_decoder(
        self, file_index: int, channel: Channel, schema: Schema | None
    ) -> Callable[[bytes], Sequence[str]]:
        raise NotImplementedError


_EARLIER = "log time earlier than the message before"

# The samples, two a tick, are made by tuple.__new__: the same NamedTuple, but a NamedTuple's
# own constructor is a Python function (0.3 against 0.13 us).
_new_tuple = tuple.__new__
_ABSURD_COMMAND = f"command value beyond +-{MAX_ABS_SPEED:g} (m/s, rad/s)"
_ABSURD_STATE = (
    f"wheel value beyond +-{MAX_ABS_STEER:g} rad (steer) or +-{MAX_ABS_SPEED:g} rad/s (drive)"
)


def _command_problem(vx: float, vy: float, omega: float) -> str | None:
    """Why a decoded command cannot be used (the bounds of :mod:`wmr_limit.io.base`), or None."""
    if not (math.isfinite(vx) and math.isfinite(vy) and math.isfinite(omega)):
        return "non-finite command value"
    bound = MAX_ABS_SPEED
    if not (-bound <= vx <= bound and -bound <= vy <= bound and -bound <= omega <= bound):
        return _ABSURD_COMMAND
    return None


# ``bound < |v|`` as C calls (a generator expression per message was a sixth of reading a
# long log); NaN compares False, so it passes, as "no value" should.
_STEER_EXCEEDED = float(MAX_ABS_STEER).__lt__
_SPEED_EXCEEDED = float(MAX_ABS_SPEED).__lt__


def _state_problem(steer: Sequence[float], drive: Sequence[float]) -> str | None:
    """Why decoded wheel values cannot be used (NaN is "no value" and passes), or None."""
    if not (
        any(map(_STEER_EXCEEDED, map(abs, steer))) or any(map(_SPEED_EXCEEDED, map(abs, drive)))
    ):
        return None  # the usual case, in one pass: an infinite value is over the bound too
    if any(math.isinf(v) for v in steer) or any(math.isinf(v) for v in drive):
        return "infinite wheel value"
    return _ABSURD_STATE


def _non_decreasing(times: list[int]) -> bool:
    return all(map(operator.le, times, islice(times, 1, None)))


def _seconds(times: list[int]) -> FloatArray:
    """s of each log time in ns, as ``log_time / 1e9`` in Python (exact integers divided,
    rounded once; numpy's int64 to float64 and a division would round twice)."""
    return np.fromiter(map(_NANOSECONDS.__rtruediv__, times), dtype=np.float64, count=len(times))


class _SamplePass:
    """One :meth:`McapReaderBase.samples` pass: a decoder per channel, the last log time per
    stream, the skip counts and the check that the configured names appear."""

    def __init__(self, reader: McapReaderBase, problems: Problems) -> None:
        self.reader = reader
        self.skips = _Skips(problems)
        self.command_decoders: dict[tuple[int, int], CommandDecoder] = {}
        self.state_decoders: dict[tuple[int, int], StateDecoder] = {}
        self.command_blocks: dict[tuple[int, int], CommandBlockDecoder | None] = {}
        self.state_blocks: dict[tuple[int, int], StateBlockDecoder | None] = {}
        self.expected = reader._expected_names()
        self.seen_names: dict[str, None] = {}
        self.names_checked = False
        self.state_count = 0
        self.last_command = -1  # log time, ns
        self.last_state = -1
        count = len(reader.robot.wheels)
        self.drive_positions: list[float] = [math.nan] * count  # rad, the last per wheel
        self.drive_times: list[int] = [-1] * count  # ns
        self.positions_only = 0  # state messages whose drive speeds came from positions

    def command(
        self,
        file_index: int,
        channel: Channel,
        schema: Schema | None,
        log_time: int,
        data: bytes,
        offset: int,
    ) -> CommandSample | None:
        """The message as a command, or None when it is skipped (and counted)."""
        decode = self.command_decoders.get((file_index, channel.id))
        if decode is None:
            self.reader._command_type(channel, schema)
            decode, block = self.reader._command_decoders(file_index, channel, schema)
            self.command_decoders[(file_index, channel.id)] = decode
            self.command_blocks[(file_index, channel.id)] = block
        topic = channel.topic
        try:
            vx, vy, omega = decode(data)
        except SkipMessageError as skip:
            self.skips.add(topic, skip.reason, log_time, offset)
            return None
        except Exception as err:  # a decoder of corrupt bytes can raise anything
            self.skips.add(topic, f"cannot decode ({err})", log_time, offset)
            return None
        problem = _command_problem(vx, vy, omega)
        if problem is None and log_time < self.last_command:
            problem = _EARLIER
        if problem is not None:
            self.skips.add(topic, problem, log_time, offset)
            return None
        self.last_command = log_time
        return _new_tuple(CommandSample, (log_time / _NANOSECONDS, vx, vy, omega))

    def state(
        self,
        file_index: int,
        channel: Channel,
        schema: Schema | None,
        log_time: int,
        data: bytes,
        offset: int,
    ) -> WheelSample | None:
        """The message as wheel states, or None when it is skipped (and counted)."""
        decode = self.state_decoders.get((file_index, channel.id))
        if decode is None:
            self.reader._state_type(channel, schema)
            decode, block = self.reader._state_decoders(file_index, channel, schema)
            self.state_decoders[(file_index, channel.id)] = decode
            self.state_blocks[(file_index, channel.id)] = block
        topic = channel.topic
        try:
            steer, drive, names = decode(data)
        except SkipMessageError as skip:
            self.skips.add(topic, skip.reason, log_time, offset)
            return None
        except BadMessageError as err:
            raise LogReadError(
                str(err),
                path=self.reader.path,
                where=f"{topic} at t={log_time / _NANOSECONDS:.9g} s",
            ) from err
        except Exception as err:  # a decoder of corrupt bytes can raise anything
            self.skips.add(topic, f"cannot decode ({err})", log_time, offset)
            return None
        problem = _state_problem(steer, drive)
        if problem is None and log_time < self.last_state:
            problem = _EARLIER
        if problem is None and type(drive) is DrivePositions:
            drive = self._speeds_from_positions(drive, log_time)
            problem = _state_problem(steer, drive)
        if problem is not None:
            self.skips.add(topic, problem, log_time, offset)
            return None
        self.last_state = log_time
        if not self.names_checked:
            self._note_names(names)
        return _new_tuple(WheelSample, (log_time / _NANOSECONDS, steer, drive))

    # -- runs of messages at once (McapReaderBase.sample_blocks) ----------------------------

    def blocks(self, file_index: int, messages: Iterable[Message]) -> Iterator[SampleOrBlock]:
        """A file's messages as :meth:`command` and :meth:`state` give them, each run of
        :data:`BLOCK_MESSAGES` as at most one block per stream where it can be."""
        iterator = iter(messages)
        cmd_topic = self.reader.command_topic
        while True:
            run: list[Message] = []
            try:
                run.extend(islice(iterator, BLOCK_MESSAGES))
            except Exception:
                # The scan stopped inside the run: its messages before that go first, one by
                # one, so that an error among them is raised, as samples() raises it, before
                # the scan's.  (Not for an interrupt: it must stay what is raised.)
                yield from self.one_by_one(file_index, run, cmd_topic)
                raise
            if not run:
                return
            yield from self._run(file_index, run, cmd_topic)

    def one_by_one(
        self, file_index: int, messages: Iterable[Message], cmd_topic: str
    ) -> Iterator[Sample]:
        """The messages as :meth:`command` and :meth:`state` give them, each alone."""
        command, state = self.command, self.state
        for channel, schema, log_time, data, offset in messages:
            if channel.topic == cmd_topic:
                sample: Sample | None = command(file_index, channel, schema, log_time, data, offset)
            else:
                sample = state(file_index, channel, schema, log_time, data, offset)
            if sample is not None:
                yield sample

    def _run(self, file_index: int, run: list[Message], cmd_topic: str) -> Iterator[SampleOrBlock]:
        cmd_channel: Channel | None = None
        state_channel: Channel | None = None
        one_cmd_channel = one_state_channel = True
        cmd_times: list[int] = []
        cmd_data: list[bytes] = []
        state_times: list[int] = []
        state_data: list[bytes] = []
        for channel, _, log_time, data, _ in run:
            if channel.topic == cmd_topic:
                if channel is not cmd_channel:
                    one_cmd_channel = cmd_channel is None
                    cmd_channel = channel
                cmd_times.append(log_time)
                cmd_data.append(data)
            else:
                if channel is not state_channel:
                    one_state_channel = state_channel is None
                    state_channel = channel
                state_times.append(log_time)
                state_data.append(data)
        commands = (
            self._command_block(file_index, cmd_channel, cmd_times, cmd_data)
            if cmd_channel is not None and one_cmd_channel
            else None
        )
        states = (
            self._state_block(file_index, state_channel, state_times, state_data)
            if state_channel is not None and one_state_channel
            else None
        )
        if commands is None and states is None:
            yield from self.one_by_one(file_index, run, cmd_topic)
        elif commands is None or states is None:
            alone = [m for m in run if (m[0].topic == cmd_topic) == (commands is None)]
            yield from self.one_by_one(file_index, alone, cmd_topic)
        if commands is not None:
            yield commands
        if states is not None:
            yield states

    def _command_block(
        self, file_index: int, channel: Channel, times: list[int], payloads: list[bytes]
    ) -> CommandBlock | None:
        """The commands of one channel as a block, when :meth:`command` would give each and
        skip none; None otherwise (nothing changes then)."""
        decode = self.command_blocks.get((file_index, channel.id))
        if decode is None or times[0] < self.last_command or not _non_decreasing(times):
            return None
        values = decode(payloads)
        if values is None or not (np.abs(values) <= MAX_ABS_SPEED).all():
            return None  # (NaN compares False: a non-finite value fails here too)
        self.last_command = times[-1]
        return CommandBlock(_seconds(times), values)

    def _state_block(
        self, file_index: int, channel: Channel, times: list[int], payloads: list[bytes]
    ) -> StateBlock | None:
        """The wheel states of one channel as a block, as :meth:`_command_block`; only once
        the configured names have been checked (implied today: a block holds every joint, in
        a layout its decoder met, and noted, one message before; kept so that the names
        check counts the same messages whatever a block decoder accepts)."""
        decode = self.state_blocks.get((file_index, channel.id))
        if (
            decode is None
            or not self.names_checked
            or times[0] < self.last_state
            or not _non_decreasing(times)
        ):
            return None
        found = decode(payloads)
        if found is None:
            return None
        steer, drive = found
        # NaN is "no value" and passes, as in _state_problem; an infinite value does not.
        if (np.abs(steer) > MAX_ABS_STEER).any() or (np.abs(drive) > MAX_ABS_SPEED).any():
            return None
        self.last_state = times[-1]
        return StateBlock(_seconds(times), steer, drive)

    def _speeds_from_positions(
        self, positions: Sequence[float], log_time: int
    ) -> tuple[float, ...]:
        """rad/s: each drive joint's position change since its previous message over the
        log time between (a backward difference; NaN for a joint's first message)."""
        self.positions_only += 1
        speeds = []
        for i, position in enumerate(positions):
            if math.isnan(position):
                speeds.append(math.nan)
                continue
            before, when = self.drive_positions[i], self.drive_times[i]
            step = log_time - when
            speeds.append(
                (position - before) * _NANOSECONDS / step
                if when >= 0 and step > 0 and math.isfinite(before)
                else math.nan
            )
            self.drive_positions[i] = position
            self.drive_times[i] = log_time
        return tuple(speeds)

    def _note_names(self, names: Sequence[str]) -> None:
        """Collect names until NAME_CHECK_MESSAGES state messages, then check them."""
        self.seen_names.update(dict.fromkeys(names))
        self.state_count += 1
        if self.state_count >= NAME_CHECK_MESSAGES:
            self.reader._check_names(self.expected, self.seen_names, self.state_count)
            self.names_checked = True

    def finish(self) -> None:
        """At the end of the log: check the names if not done yet, report the skips."""
        if not self.names_checked and self.state_count:
            self.reader._check_names(self.expected, self.seen_names, self.state_count)
        self.skips.flush()
        if self.positions_only:
            self.skips.problems.warnings.append(
                f"{self.reader.path.name}: {self.positions_only} wheel-state messages on"
                f" {self.reader.state_topic} have no drive velocities; the drive speeds were"
                " taken from differences of the drive joints' positions over the log time"
            )
