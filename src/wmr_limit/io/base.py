"""The one small interface every log reader implements.

A reader streams :class:`CommandSample` and :class:`WheelSample` records in the order of
the file (log time for MCAP, row order for CSV); it never holds the whole log.  Times are
seconds (float) on the log's own clock.  Wheel arrays are in the robot's wheel order, with
NaN where a message carried no value for that wheel.

A reader holds its file open from when it is made until it is closed, and is a context
manager (``with open_log(path, robot) as log:``); see :class:`LogReader`.

The log's start: :attr:`LogReader.start_ns` is the log time, as an exact integer of ns, of the
log's first message (any topic; a CSV log's first row): ``t = 0`` of every output.  Sample
times are floats, which on an epoch clock resolve only 0.24 us; the integer keeps the tick
grid's log times exact.

Readers collect recoverable problems (a truncated file, skipped rows) as human-readable
strings in :attr:`LogReader.warnings` while they stream, and raise
:class:`~wmr_limit.errors.LogReadError` for anything that stops them.

Every value a reader yields is finite (NaN only for "no value" of a wheel) and within the
bounds below.  They are not physical limits: a command of 1e9 m/s is absurd, but it is what
the log says, and it is replayed as given (the statistics show it).  Beyond them the replay's
float64 arithmetic would overflow (speeds) or resolve steering steps too coarsely to judge
them (angles), so such a value can only be damage or a unit mix-up: MCAP readers skip its
message with a counted warning (an error under ``strict``), as they skip non-finite ones; the
CSV reader, which refuses non-finite cells, refuses it too.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Literal, NamedTuple, Protocol, TypeVar

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "MAX_ABS_SPEED",
    "MAX_ABS_STEER",
    "MAX_ABS_TIME",
    "CommandBlock",
    "CommandSample",
    "FloatArray",
    "LogFormat",
    "LogInfo",
    "LogReader",
    "Sample",
    "SampleOrBlock",
    "StateBlock",
    "TopicInfo",
    "WheelSample",
    "printable",
    "samples_or_blocks",
]

#: Largest |vx|, |vy| (m/s), |omega| (rad/s) of a command and |drive| (rad/s) of a wheel:
#: far beyond any robot, far below where squares and products in the replay overflow (~1e150).
MAX_ABS_SPEED = 1e20
#: Largest |steering angle|, rad (about 160 turns).  Near it a float64 angle still resolves
#: steps finely enough (ulp 1.1e-13 rad) for accelerations to be judged to the statistics'
#: 1e-6 rad/s^2 at 1 kHz; far beyond it, it does not.
MAX_ABS_STEER = 1e3
#: Largest |t|, s, of a CSV row (MCAP log times are at most 1.8e10 s by their format).
MAX_ABS_TIME = 1e11

#: Which reader a log needs: ``rosbag2`` is a rosbag2 folder in MCAP storage,
#: ``rosbag2-sqlite3`` one in sqlite3 storage or a ``.db3`` file, ``ros1`` a ROS 1 ``.bag``,
#: ``wpilog`` a WPILib data log.
LogFormat = Literal["csv", "mcap-json", "mcap-ros2", "rosbag2", "rosbag2-sqlite3", "ros1", "wpilog"]

_Reader = TypeVar("_Reader", bound="LogReader")
FloatArray = NDArray[np.float64]


class CommandSample(NamedTuple):
    """A desired chassis command: t in s, vx and vy in m/s, omega in rad/s (REP 103)."""

    t: float
    vx: float
    vy: float
    omega: float


class WheelSample(NamedTuple):
    """Measured wheel states: t in s; steer in rad and drive in rad/s, per robot wheel."""

    t: float
    steer: tuple[float, ...]
    drive: tuple[float, ...]


Sample = CommandSample | WheelSample


class CommandBlock(NamedTuple):
    """Consecutive commands of one stream, as arrays: ``times`` (k,) in s, ``values`` (k, 3)
    of vx, vy (m/s) and omega (rad/s); the :class:`CommandSample` records they stand for,
    value for value."""

    times: FloatArray
    values: FloatArray


class StateBlock(NamedTuple):
    """Consecutive wheel states of one stream, as arrays: ``times`` (k,) in s, ``steer`` and
    ``drive`` (k, wheels) in rad and rad/s; the :class:`WheelSample` records they stand for."""

    times: FloatArray
    steer: FloatArray
    drive: FloatArray


SampleOrBlock = CommandSample | WheelSample | CommandBlock | StateBlock


def samples_or_blocks(reader: LogReader) -> Iterator[SampleOrBlock]:
    """The reader's records for collecting them into arrays: its ``sample_blocks()`` where it
    has one (a reader that decodes runs of messages at once), else :meth:`LogReader.samples`.

    The records of each stream (commands, wheel states) come in the order :meth:`samples`
    gives them; between the two streams the order may differ.
    """
    blocks: Callable[[], Iterator[SampleOrBlock]] | None = getattr(reader, "sample_blocks", None)
    return blocks() if blocks is not None else reader.samples()


@dataclass(frozen=True, slots=True)
class TopicInfo:
    """One topic (MCAP channel) or column group (CSV) of a log."""

    name: str
    message_type: str
    encoding: str
    count: int
    first_time: float | None = None
    last_time: float | None = None

    @property
    def rate_hz(self) -> float | None:
        if self.first_time is None or self.last_time is None or self.count < 2:
            return None
        span = self.last_time - self.first_time
        return (self.count - 1) / span if span > 0 else None


@dataclass(frozen=True, slots=True)
class LogInfo:
    """What a log holds: what ``wmr-limit info`` prints and a robot config is written from."""

    path: Path
    format: LogFormat
    topics: tuple[TopicInfo, ...]
    joint_names: tuple[str, ...] = ()
    wheel_names: tuple[str, ...] = ()
    start_time: float | None = None
    end_time: float | None = None
    notes: tuple[str, ...] = field(default=())
    start_ns: int | None = None
    end_ns: int | None = None

    @property
    def span(self) -> float:
        """s from the first message to the last (0 without messages); not a replay's
        ``duration_s``, which is ticks times the period."""
        if self.start_ns is not None and self.end_ns is not None:
            return (self.end_ns - self.start_ns) / 1e9
        if self.start_time is None or self.end_time is None:
            return 0.0
        return self.end_time - self.start_time


def printable(value: object, limit: int = 80) -> str:
    """``value`` as text fit for a one-line message: control characters (a newline in a topic,
    joint or column name, a tab in a CSV cell) escaped, and cut to about ``limit`` characters.

    Messages quote names and cells from the file; a damaged or hostile file must not be able to
    break the CLI's promise of one error line.
    """
    text = str(value)
    if not text.isprintable():
        text = "".join(
            c if c.isprintable() else c.encode("unicode_escape").decode("ascii") for c in text
        )
    return text if len(text) <= limit else text[: max(limit - 3, 0)] + "..."


class LogReader(Protocol):
    """A log of desired commands and (optionally) measured wheel states, open for reading.

    A reader opens its file (each file of a rosbag2 folder) once, when it is made, and holds
    it until :meth:`close`; use it as a context manager::

        with open_log(path, robot) as log:
            for sample in log.samples():
                ...

    Every :meth:`samples` or :meth:`info` call reads the log from its start through that one
    open handle, with a read position of its own (calls may come one after another or
    interleave).  After :meth:`close` the attributes stay; reading raises ValueError.

    A reader may also have ``sample_blocks()``: the same records with runs of them as
    :class:`CommandBlock` and :class:`StateBlock` arrays (the MCAP readers do); code that
    packs the records into arrays reads through :func:`samples_or_blocks`.

    Attributes:
        path: the file or rosbag2 folder.
        format: which adapter reads it.
        command_topic: the topic (or "columns") the commands come from.
        command_type: message type of the commands (e.g. ``geometry_msgs/msg/Twist``), so
            writers can answer in the input's encoding.
        has_wheel_states: whether the log carries measured wheel states at all.
        warnings: recoverable problems met on opening and by the latest :meth:`samples`
            pass so far, each with counts.
        start_ns: log time, integer ns, of the log's first message (any topic): the time
            origin of a replay.  Known once a :meth:`samples` pass has run to its end (or
            :meth:`info` was called); None before, and for a log without messages.
    """

    path: Path
    format: LogFormat
    command_topic: str
    command_type: str
    has_wheel_states: bool
    warnings: list[str]
    start_ns: int | None

    def samples(self) -> Iterator[Sample]:
        """Stream every command and wheel-state record, in file order."""
        ...

    def info(self) -> LogInfo:
        """Summarise the log (topics, types, counts, rates, joint names)."""
        ...

    def close(self) -> None:
        """Release the open file(s); closing again does nothing."""
        ...

    def __enter__(self: _Reader) -> _Reader: ...

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        """Close the reader (:meth:`close`)."""
        ...
