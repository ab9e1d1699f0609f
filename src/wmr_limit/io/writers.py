"""Writers: input logs (sample logs, round-trip tests) and the limiter's command outputs.

Every writer writes a temporary file beside the target and renames it only when complete
(:func:`wmr_limit.io.atomic.atomic_path`), so an exception leaves no file under the name.

WPILib data logs (``.wpilog``) are written by :mod:`wmr_limit.io.wpilog_writer`
(:func:`write_log_wpilog`, :func:`write_commands_wpilog`, re-exported here).

ROS 2 files go through the ``mcap`` package's public :class:`mcap.writer.Writer`: the
``ros2msg`` schemas are the definitions of :mod:`wmr_limit.io._msgdefs`, the CDR payloads are
encoded by :mod:`wmr_limit.io._cdr` (tests/io decodes them with ``mcap_ros2`` and rosbags).

Output is byte-for-byte deterministic for the same input: no wall-clock time anywhere, the
MCAP header's profile and library strings are fixed (library ``"wmr-limit"``, no versions),
the chunk size is fixed, floats are written as Python's shortest round-trip ``repr``.  Input
logs are written with uncompressed chunks by default, because a compressor's output may
change between its versions and the committed sample logs must regenerate exactly; the
limiter outputs use zstd.

Log times are ``round(t * 1e9)`` ns, so t must be >= 0 s for MCAP; a reader gives back t to
within 0.5 ns.  :func:`write_commands_mcap` also takes the log times as integer ns
(``log_times_ns``), written as given: the replay's exact tick grid.
"""

from __future__ import annotations

import contextlib
import itertools
import json
import math
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
import numpy.typing as npt
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter

from wmr_limit.io import _cdr
from wmr_limit.io._mcap_out import ChunkedMcapWriter, McapChannel, McapSchema
from wmr_limit.io._msgdefs import (
    CHASSIS_COMMAND,
    CHASSIS_COMMAND_SCHEMA,
    JOINT_STATE,
    LIBRARY,
    LIMITER_DIAGNOSTICS,
    LIMITER_DIAGNOSTICS_SCHEMA,
    ROS2_MSGDEFS,
    TWIST,
    TWIST_STAMPED,
    WHEEL_STATES,
    WHEEL_STATES_SCHEMA,
    normalize_ros_type,
    schema_bytes,
)
from wmr_limit.io.atomic import atomic_path, json_value
from wmr_limit.io.base import CommandSample, WheelSample
from wmr_limit.io.wpilog_writer import write_commands_wpilog, write_log_wpilog
from wmr_limit.robot import Robot

__all__ = [
    "DEFAULT_CHUNK_SIZE",
    "DIAGNOSTICS_TOPIC",
    "Compression",
    "write_commands_csv",
    "write_commands_mcap",
    "write_commands_wpilog",
    "write_log_csv",
    "write_log_mcap_json",
    "write_log_mcap_ros2",
    "write_log_wpilog",
]

#: Uncompressed bytes per MCAP chunk.  Small enough that a truncated file loses little.
DEFAULT_CHUNK_SIZE = 64 * 1024
#: The JSON channel of per-tick limiter diagnostics in :func:`write_commands_mcap`.
DIAGNOSTICS_TOPIC = "/wmr/limiter"
#: The frame of the written TwistStamped commands (REP 105).
COMMAND_FRAME = "base_link"

Compression = Literal["none", "zstd", "lz4"]
_COMPRESSION = {
    "none": CompressionType.NONE,
    "zstd": CompressionType.ZSTD,
    "lz4": CompressionType.LZ4,
}
_NANOSECONDS = 1_000_000_000
_JSON_SEPARATORS = (",", ":")
_ROW_BLOCK = 4096
"""Rows turned into Python values and text at a time by the writers (memory stays bounded)."""


# -- input logs -------------------------------------------------------------------------------


def write_log_csv(
    path: Path | str,
    robot: Robot,
    commands: Sequence[CommandSample],
    wheel_states: Sequence[WheelSample],
) -> None:
    """Write an input log as CSV (the format :class:`~wmr_limit.io.csv_log.CsvLogReader` reads).

    Columns ``t, vx, vy, omega`` and, when there are wheel states, ``steer_<wheel>`` (rad)
    then ``drive_<wheel>`` (rad/s) for every robot wheel.  Rows in time order; a command and
    a wheel state at the same t share a row (command first when read back); NaN wheel values
    are empty cells, and a wheel state with no value at all is not written.

    Raises:
        ValueError: times not finite or not non-decreasing, a non-finite command, or wheel
            tuples whose length is not the robot's wheel count.
    """
    _check_inputs(robot, commands, wheel_states, mcap=False)
    wheels = robot.wheel_names
    header = ["t", "vx", "vy", "omega"]
    if wheel_states:
        header += [f"steer_{w}" for w in wheels] + [f"drive_{w}" for w in wheels]
    blank_wheels = [""] * (2 * len(wheels)) if wheel_states else []
    rows: list[str] = []
    with atomic_path(path) as temporary, temporary.open("w", encoding="utf-8", newline="") as out:
        out.write(",".join(header) + "\n")
        i = j = 0
        states = [s for s in wheel_states if not all(math.isnan(v) for v in (*s.steer, *s.drive))]
        while i < len(commands) or j < len(states):
            command = commands[i] if i < len(commands) else None
            state = states[j] if j < len(states) else None
            if command is not None and (state is None or command.t <= state.t):
                cells = [repr(float(command.t)), *(_cell(v) for v in command[1:])]
                i += 1
                if state is not None and state.t == command.t:
                    cells += [_cell(v) for v in (*state.steer, *state.drive)]
                    j += 1
                else:
                    cells += blank_wheels
            else:
                assert state is not None
                cells = [repr(float(state.t)), "", "", ""]
                cells += [_cell(v) for v in (*state.steer, *state.drive)]
                j += 1
            rows.append(",".join(cells))
            if len(rows) >= _ROW_BLOCK:
                out.write("\n".join(rows) + "\n")
                rows.clear()
        if rows:
            out.write("\n".join(rows) + "\n")


def write_log_mcap_json(
    path: Path | str,
    robot: Robot,
    commands: Sequence[CommandSample],
    wheel_states: Sequence[WheelSample],
    *,
    chunk_size: int = DEFAULT_CHUNK_SIZE,
    compression: Compression = "none",
) -> None:
    """Write an input log as MCAP with JSON channels (read by
    :class:`~wmr_limit.io.mcap_json.McapJsonReader`).

    ``/wmr/cmd`` (``wmr_limit.ChassisCommand``: vx, vy in m/s, omega in rad/s) and, when
    there are wheel states, ``/wmr/wheels`` (``wmr_limit.WheelStates``: the robot's wheel
    names, steer in rad, drive in rad/s, null for NaN); schemas are jsonschema.  Log time =
    publish time = t; messages in time order, a command before a wheel state at the same t.

    Raises:
        ValueError: as :func:`write_log_csv`, or a negative t.
    """
    _check_inputs(robot, commands, wheel_states, mcap=True)
    names = list(robot.wheel_names)
    with _mcap_output(path, chunk_size=chunk_size, compression=compression, profile="") as writer:
        channels = _Channels(writer)
        channels.register(
            "/wmr/cmd", _json_schema(writer, CHASSIS_COMMAND, CHASSIS_COMMAND_SCHEMA), "json"
        )
        if wheel_states:
            channels.register(
                "/wmr/wheels", _json_schema(writer, WHEEL_STATES, WHEEL_STATES_SCHEMA), "json"
            )
        for sample in _merged(commands, wheel_states):
            if isinstance(sample, CommandSample):
                topic = "/wmr/cmd"
                body: dict[str, Any] = {"vx": sample.vx, "vy": sample.vy, "omega": sample.omega}
            else:
                topic = "/wmr/wheels"
                body = {
                    "name": names,
                    "steer": [_json_float(v) for v in sample.steer],
                    "drive": [_json_float(v) for v in sample.drive],
                }
            channels.add(topic, _nanoseconds(sample.t), _json_bytes(body))


def write_log_mcap_ros2(
    path: Path | str,
    robot: Robot,
    commands: Sequence[CommandSample],
    wheel_states: Sequence[WheelSample],
    *,
    cmd_topic: str = "/cmd_vel",
    state_topic: str = "/joint_states",
    stamped: bool = False,
    chunk_size: int = DEFAULT_CHUNK_SIZE,
    compression: Compression = "none",
) -> None:
    """Write an input log as a ROS 2 MCAP file (profile ``ros2``, CDR, ``ros2msg`` schemas).

    Commands as ``geometry_msgs/msg/Twist`` (``TwistStamped`` with ``stamped``, header stamp
    = t, frame ``base_link``) on ``cmd_topic``; wheel states as
    ``sensor_msgs/msg/JointState`` on ``state_topic``, with every wheel's ``steer_joint``
    then every ``drive_joint``.  Steering joints get position = steer (rad) and velocity =
    its backward difference (rad/s, 0 for the first message); drive joints get velocity =
    drive (rad/s) and position = its trapezoidal integral from 0 (rad), so that ROS tools see
    complete joint states (the reader uses only steer positions and drive velocities).
    Log time = publish time = header stamp = t.  Each channel record is written just before
    its topic's first message, as rosbag2 does.

    Raises:
        ValueError: as :func:`write_log_mcap_json`, or the same topic for commands and
            wheel states.
    """
    _check_inputs(robot, commands, wheel_states, mcap=True)
    if wheel_states and cmd_topic == state_topic:
        raise ValueError(f"cmd_topic and state_topic are both {cmd_topic!r}; give two topics")
    encode_command = _stamped_twist_cdr if stamped else _plain_twist_cdr
    encode_state = _JointStates(robot)
    with _mcap_output(
        path, chunk_size=chunk_size, compression=compression, profile="ros2"
    ) as writer:
        cmd_schema = _ros2_schema(writer, TWIST_STAMPED if stamped else TWIST)
        state_schema = _ros2_schema(writer, JOINT_STATE) if wheel_states else 0
        channels = _Channels(writer)
        for sample in _merged(commands, wheel_states):
            stamp = _nanoseconds(sample.t)
            if isinstance(sample, CommandSample):
                topic, schema = cmd_topic, cmd_schema
                data = encode_command(sample.vx, sample.vy, sample.omega, stamp)
            else:
                topic, schema = state_topic, state_schema
                data = encode_state(sample, stamp)
            channels.register(topic, schema, "cdr")
            channels.add(topic, stamp, data)


class _JointStates:
    """The ``sensor_msgs/msg/JointState`` payloads of one wheel-state stream, in time order.

    Steering joints: position = steer (rad), velocity = its backward difference (rad/s, 0
    for the first message and after a zero time step).  Drive joints: velocity = drive
    (rad/s), position = the trapezoidal integral of drive from 0 (rad; a non-finite step is
    left out, NaN where drive is NaN).
    """

    def __init__(self, robot: Robot) -> None:
        self.names = [w.steer_joint for w in robot.wheels] + [w.drive_joint for w in robot.wheels]
        self.count = len(robot.wheels)
        self.previous: WheelSample | None = None
        self.angle = [0.0] * self.count  # drive angle, rad

    def __call__(self, sample: WheelSample, stamp: int) -> bytes:
        steer_rate = self._advance(sample)
        drive_angle = [
            a if math.isfinite(d) else math.nan
            for a, d in zip(self.angle, sample.drive, strict=True)
        ]
        return _cdr.encode_joint_state(
            stamp,
            "",
            self.names,
            [*map(float, sample.steer), *drive_angle],
            [*steer_rate, *map(float, sample.drive)],
        )

    def _advance(self, sample: WheelSample) -> list[float]:
        """Steering rates from the previous sample (rad/s); moves the drive angles on."""
        previous, self.previous = self.previous, sample
        steer_rate = [0.0] * self.count
        if previous is None:
            return steer_rate
        dt = sample.t - previous.t
        for k in range(self.count):
            steer_rate[k] = (sample.steer[k] - previous.steer[k]) / dt if dt > 0 else 0.0
            step = 0.5 * (previous.drive[k] + sample.drive[k]) * dt
            if math.isfinite(step):
                self.angle[k] += step
        return steer_rate


# -- limiter outputs --------------------------------------------------------------------------


def write_commands_csv(path: Path | str, times: npt.ArrayLike, commands: npt.ArrayLike) -> None:
    """Write the limited commands as CSV: ``t`` (s), ``vx``, ``vy`` (m/s), ``omega`` (rad/s).

    Each value is its ``repr``.  (:func:`wmr_limit.run.write_run` has the rows formatted with
    the diagnostics, by :func:`wmr_limit._jsontext.command_rows`: the same bytes, held
    against this function by tests/test_run_diagnostics.py.)

    Args:
        path: the output file.
        times: shape (n,), s.
        commands: shape (n, 3): vx, vy, omega per tick.

    Raises:
        ValueError: the shapes do not match.
    """
    t, cmd = _as_columns(times, commands)
    with atomic_path(path) as temporary, temporary.open("w", encoding="utf-8", newline="") as out:
        out.write("t,vx,vy,omega\n")
        for start in range(0, len(t), _ROW_BLOCK):
            block_t = t[start : start + _ROW_BLOCK].tolist()
            block = cmd[start : start + _ROW_BLOCK].tolist()
            out.write(
                "".join(
                    f"{ti!r},{vx!r},{vy!r},{omega!r}\n"
                    for ti, (vx, vy, omega) in zip(block_t, block, strict=True)
                )
            )


def write_commands_mcap(
    path: Path | str,
    *,
    encoding: str,
    topic: str,
    message_type: str,
    times: npt.ArrayLike | None = None,
    commands: npt.ArrayLike,
    diagnostics: Iterable[dict[str, Any] | bytes],
    compression: Compression = "zstd",
    chunk_size: int = 1024 * 1024,
    log_times_ns: Sequence[int] | npt.NDArray[np.integer[Any]] | None = None,
) -> None:
    """Write the limited commands, in the input's encoding, and per-tick diagnostics as MCAP.

    Args:
        path: the output file.
        encoding: ``"ros2"``: CDR messages of ``message_type`` (``geometry_msgs/msg/Twist`` or
            ``TwistStamped``, stamped with the tick time in frame ``base_link``);
            ``"json"``: ``message_type`` must be ``wmr_limit.ChassisCommand``.
        topic: the output topic, used as given (the CLI passes ``<command topic>_limited``,
            or ``/wmr/cmd_limited`` for JSON input).
        message_type: see ``encoding``.
        times: shape (n,), s (>= 0); the log time of tick k (rounded to ns).
        commands: shape (n, 3): vx, vy (m/s), omega (rad/s).
        diagnostics: one JSON-serialisable dict per tick (numpy scalars and arrays are
            converted, non-finite floats become null), or its JSON encoded as bytes; written
            to ``/wmr/limiter``
            (``wmr_limit.LimiterDiagnostics``, JSON) at the same log time as the tick's
            command; consumed lazily.  Empty: no diagnostics channel.
        compression: MCAP chunk compression.
        chunk_size: uncompressed bytes per chunk.
        log_times_ns: instead of ``times``: the log time of tick k, integer ns (>= 0),
            written exactly: integers, or an integer numpy array (taken without a Python int
            each).

    Raises:
        ValueError: unknown encoding or message type, mismatched shapes, both or neither of
            ``times`` and ``log_times_ns``, a negative log time, or a number of diagnostics
            that is neither 0 nor n.
    """
    if (times is None) == (log_times_ns is None):
        raise ValueError("give the log times as one of times (s) and log_times_ns (ns)")
    if log_times_ns is not None:
        stamps = _log_times(log_times_ns)
        _, cmd = _as_columns(np.zeros(len(stamps)), commands)
    else:
        assert times is not None  # checked above
        t, cmd = _as_columns(times, commands)
        stamps = _log_times([_nanoseconds(x) for x in t.tolist()])
    command = _CommandFormat.of(encoding, message_type)
    pending = _Diagnostics(diagnostics, len(stamps))
    definitions: list[McapSchema | McapChannel] = [
        McapSchema(command.schema_name, command.schema_encoding, command.schema_data),
        McapChannel(topic, command.message_encoding, 1),
    ]
    if pending.given:
        definitions += [
            McapSchema(LIMITER_DIAGNOSTICS, "jsonschema", schema_bytes(LIMITER_DIAGNOSTICS_SCHEMA)),
            McapChannel(DIAGNOSTICS_TOPIC, "json", 2),
        ]
    channels = np.array([1, 2] if pending.given else [1], dtype=np.int64)

    # The bytes of mcap's Writer (tests/io/test_io_mcap_out.py), several times faster.
    with (
        atomic_path(path) as temporary,
        temporary.open("wb") as stream,
        ChunkedMcapWriter(
            stream,
            profile="",
            library=LIBRARY,
            definitions=definitions,
            chunk_size=chunk_size,
            compression=compression,
        ) as writer,
    ):
        # A block of ticks at a time: a one-hour log's messages as objects are 100s of MB.
        for start in range(0, len(stamps), _ROW_BLOCK):
            end = min(start + _ROW_BLOCK, len(stamps))
            times = stamps[start:end]
            payloads = command.encode_block(cmd[start:end], times.tolist())
            if pending.given:  # each tick's command, then its diagnostics
                both = [b""] * (2 * len(payloads))
                both[0::2] = payloads
                both[1::2] = pending.take_block(start, end)
                payloads = both
            ticks = np.arange(start, end, dtype=np.int64)
            writer.add_batch(
                np.tile(channels, end - start),
                np.repeat(ticks, len(channels)),
                np.repeat(times, len(channels)),
                np.repeat(times, len(channels)),
                payloads,
            )
        pending.finish()
        writer.finish()


@dataclass(frozen=True, slots=True)
class _CommandFormat:
    """How :func:`write_commands_mcap` writes a command: schema, encoding and payload."""

    schema_name: str
    schema_encoding: str
    schema_data: bytes
    message_encoding: str
    #: (vx, vy, omega, stamp in ns) -> payload
    encode: Callable[[float, float, float, int], bytes]
    #: (rows of vx, vy, omega; their stamps in ns) -> their payloads, the bytes of ``encode``
    #: (None: ``encode`` row by row)
    encode_rows: Callable[[npt.NDArray[np.float64]], list[bytes]] | None = None

    def encode_block(self, rows: npt.NDArray[np.float64], stamps: Sequence[int]) -> list[bytes]:
        """The payloads of ``rows`` (vx, vy, omega) at ``stamps`` (ns)."""
        if self.encode_rows is not None:
            return self.encode_rows(rows)
        encode = self.encode
        return [
            encode(vx, vy, omega, stamp)
            for (vx, vy, omega), stamp in zip(rows.tolist(), stamps, strict=True)
        ]

    @classmethod
    def of(cls, encoding: str, message_type: str) -> _CommandFormat:
        """The format for ``encoding`` and ``message_type``, checked (ValueError)."""
        if encoding not in ("json", "ros2"):
            raise ValueError(f"encoding must be 'json' or 'ros2', got {encoding!r}")
        if encoding == "json":
            if message_type != CHASSIS_COMMAND:
                raise ValueError(
                    f"JSON commands are {CHASSIS_COMMAND}, got message_type {message_type!r}"
                )
            return cls(
                CHASSIS_COMMAND,
                "jsonschema",
                schema_bytes(CHASSIS_COMMAND_SCHEMA),
                "json",
                _json_command,
            )
        kind = normalize_ros_type(message_type)
        if kind not in (TWIST, TWIST_STAMPED):
            raise ValueError(
                f"ROS 2 commands must be {TWIST} or {TWIST_STAMPED}, got {message_type!r}"
            )
        stamped = kind == TWIST_STAMPED
        return cls(
            kind,
            "ros2msg",
            ROS2_MSGDEFS[kind].encode(),
            "cdr",
            _stamped_twist_cdr if stamped else _plain_twist_cdr,
            None if stamped else _cdr.encode_twists,
        )


class _Diagnostics:
    """The per-tick diagnostics of :func:`write_commands_mcap`, taken lazily and counted."""

    _END = object()

    def __init__(self, diagnostics: Iterable[dict[str, Any] | bytes], ticks: int) -> None:
        self._items = iter(diagnostics)
        self._ticks = ticks
        self._first: object = next(self._items, self._END)
        #: Whether there are diagnostics at all (then one per tick is required).
        self.given = self._first is not self._END

    def take(self, k: int) -> bytes:
        """The JSON of tick ``k``'s diagnostics (ValueError when they run out)."""
        item = self._first if k == 0 else next(self._items, self._END)
        if item is self._END:
            raise ValueError(f"diagnostics has {k} entries for {self._ticks} ticks")
        return item if isinstance(item, bytes) else _json_bytes(item)

    def take_block(self, start: int, stop: int) -> list[bytes]:
        """:meth:`take` of ticks ``start`` to ``stop``, taken in order."""
        items: list[object] = [self._first] if start == 0 else []
        items += itertools.islice(self._items, stop - start - len(items))
        if len(items) < stop - start:
            raise ValueError(
                f"diagnostics has {start + len(items)} entries for {self._ticks} ticks"
            )
        return [item if isinstance(item, bytes) else _json_bytes(item) for item in items]

    def finish(self) -> None:
        """Check that no diagnostics are left over (ValueError)."""
        if self.given and next(self._items, self._END) is not self._END:
            raise ValueError(f"diagnostics has more entries than the {self._ticks} ticks")
        if self.given and not self._ticks:
            raise ValueError("diagnostics given for zero ticks")


# -- helpers ----------------------------------------------------------------------------------


@contextlib.contextmanager
def _mcap_output(
    path: Path | str, *, chunk_size: int, compression: Compression, profile: str
) -> Iterator[McapWriter]:
    """An MCAP writer on a temporary file beside ``path``, started with our fixed header
    strings, finished and renamed into place when the block ends without an exception."""
    with atomic_path(path) as temporary, temporary.open("wb") as stream:
        writer = McapWriter(
            stream, chunk_size=chunk_size, compression=_COMPRESSION[compression], enable_crcs=True
        )
        writer.start(profile=profile, library=LIBRARY)
        yield writer
        writer.finish()  # type: ignore[no-untyped-call]


class _Channels:
    """The channels of one MCAP output by topic, and the next sequence number of each."""

    def __init__(self, writer: McapWriter) -> None:
        self._writer = writer
        self._ids: dict[str, int] = {}
        self._sequence: dict[str, int] = {}

    def register(self, topic: str, schema_id: int, message_encoding: str) -> None:
        """Write the channel record of ``topic``, unless it has one already."""
        if topic not in self._ids:
            self._ids[topic] = self._writer.register_channel(
                topic=topic, message_encoding=message_encoding, schema_id=schema_id
            )
            self._sequence[topic] = 0

    def add(self, topic: str, stamp: int, data: bytes) -> None:
        """A message on the registered ``topic``; log time = publish time = ``stamp`` (ns)."""
        sequence = self._sequence[topic]
        self._writer.add_message(
            channel_id=self._ids[topic],
            log_time=stamp,
            data=data,
            publish_time=stamp,
            sequence=sequence,
        )
        self._sequence[topic] = sequence + 1


def _json_schema(writer: McapWriter, name: str, schema: dict[str, Any]) -> int:
    schema_id: int = writer.register_schema(
        name=name, encoding="jsonschema", data=schema_bytes(schema)
    )
    return schema_id


def _ros2_schema(writer: McapWriter, type_name: str) -> int:
    """Register the ``ros2msg`` schema of a standard type (:data:`ROS2_MSGDEFS`)."""
    schema_id: int = writer.register_schema(
        name=type_name, encoding="ros2msg", data=ROS2_MSGDEFS[type_name].encode()
    )
    return schema_id


def _plain_twist_cdr(vx: float, vy: float, omega: float, stamp: int) -> bytes:
    """CDR of geometry_msgs/msg/Twist (``stamp`` unused: Twist has no header)."""
    return _cdr.encode_twist(vx, vy, omega)


def _stamped_twist_cdr(vx: float, vy: float, omega: float, stamp: int) -> bytes:
    """CDR of geometry_msgs/msg/TwistStamped in frame ``base_link``, header stamp ``stamp``."""
    return _cdr.encode_twist_stamped(stamp, COMMAND_FRAME, vx, vy, omega)


def _json_command(vx: float, vy: float, omega: float, stamp: int) -> bytes:
    return _json_bytes({"vx": vx, "vy": vy, "omega": omega})


def _log_times(values: Sequence[int] | npt.NDArray[np.integer[Any]]) -> npt.NDArray[np.uint64]:
    """MCAP log times (ns) as unsigned 64-bit integers, each checked to be one (ValueError
    with the first that is not).  An integer array is taken as it is (an hour's ticks as
    Python ints are 14 MB); anything else value by value, as ``int``."""
    if isinstance(values, np.ndarray) and values.dtype.kind in "iu":
        flat = values.reshape(-1)
        if flat.dtype.kind == "i" and flat.size and int(flat.min()) < 0:
            _refuse_log_time(int(flat[np.argmax(flat < 0)]))
        return flat.astype(np.uint64, copy=False)
    stamps = [int(x) for x in values]
    if stamps and not (min(stamps) >= 0 and max(stamps) < 2**64):
        _refuse_log_time(next(x for x in stamps if not 0 <= x < 2**64))
    return np.array(stamps, dtype=np.uint64)


def _refuse_log_time(bad: int) -> None:
    raise ValueError(f"MCAP log times must be >= 0 ns and below 2**64 ns, got {bad} ns")


def _nanoseconds(t: float) -> int:
    if not t >= 0.0 or not math.isfinite(t):
        raise ValueError(f"MCAP log times must be finite and >= 0 s, got t = {t!r}")
    return round(t * _NANOSECONDS)


def _merged(
    commands: Sequence[CommandSample], states: Sequence[WheelSample]
) -> Iterator[CommandSample | WheelSample]:
    """Both streams in time order; a command first when the times are equal."""
    i = j = 0
    while i < len(commands) or j < len(states):
        if j >= len(states) or (i < len(commands) and commands[i].t <= states[j].t):
            yield commands[i]
            i += 1
        else:
            yield states[j]
            j += 1


def _check_inputs(
    robot: Robot,
    commands: Sequence[CommandSample],
    states: Sequence[WheelSample],
    *,
    mcap: bool,
) -> None:
    _check_times("commands", [c.t for c in commands], mcap=mcap)
    _check_times("wheel_states", [s.t for s in states], mcap=mcap)
    count = len(robot.wheels)
    for k, command in enumerate(commands):
        if not all(math.isfinite(v) for v in command[1:]):
            raise ValueError(f"commands[{k}] = {tuple(command)}: command values must be finite")
    for k, state in enumerate(states):
        if len(state.steer) != count or len(state.drive) != count:
            raise ValueError(
                f"wheel_states[{k}] has {len(state.steer)} steer and {len(state.drive)} drive"
                f" values; the robot has {count} wheels"
            )


def _check_times(label: str, times: Sequence[float], *, mcap: bool) -> None:
    previous = -math.inf
    for k, t in enumerate(times):
        if not math.isfinite(t) or t < previous:
            raise ValueError(f"{label}[{k}].t = {t!r}: times must be finite and non-decreasing")
        if mcap and t < 0:
            raise ValueError(f"{label}[{k}].t = {t!r}: MCAP log times must be >= 0 s")
        previous = t


def _as_columns(
    times: npt.ArrayLike, commands: npt.ArrayLike
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    t = np.asarray(times, dtype=np.float64).reshape(-1)
    cmd = np.asarray(commands, dtype=np.float64)
    if cmd.ndim != 2 or cmd.shape[1] != 3 or cmd.shape[0] != t.shape[0]:
        raise ValueError(f"commands must have shape ({t.shape[0]}, 3), got {cmd.shape}")
    return t, cmd


def _cell(value: float) -> str:
    return "" if math.isnan(value) else repr(float(value))


def _json_float(value: float) -> float | None:
    return None if math.isnan(value) else float(value)


def _json_bytes(value: Any) -> bytes:
    """Compact JSON; numpy values become Python ones, non-finite floats null."""
    try:
        text = json.dumps(value, separators=_JSON_SEPARATORS, allow_nan=False)
    except (ValueError, TypeError):
        text = json.dumps(json_value(value), separators=_JSON_SEPARATORS, allow_nan=False)
    return text.encode("utf-8")
