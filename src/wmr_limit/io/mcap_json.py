"""MCAP logs with JSON channels, as written by :func:`wmr_limit.io.writers.write_log_mcap_json`.

Commands
    ``/wmr/cmd``: schema ``wmr_limit.ChassisCommand`` (encoding jsonschema), message
    encoding ``json``, messages ``{"vx": m/s, "vy": m/s, "omega": rad/s}`` in the robot frame
    of REP 103.
Wheel states
    ``/wmr/wheels``: schema ``wmr_limit.WheelStates``, messages
    ``{"name": [wheel names], "steer": [rad], "drive": [rad/s]}``, the names being the robot
    description's wheel names; ``null`` means "no value" (NaN).  A name that is not a wheel of
    the robot is an error (the log was recorded for another robot); a wheel the first
    :data:`~wmr_limit.io._mcap_reader.NAME_CHECK_MESSAGES` messages never name is an error;
    a message whose three arrays differ in length is skipped and counted in the warnings.
Timestamps
    The MCAP log time (ns, converted to seconds).

Topics can be overridden (``cmd_topic``, ``state_topic``).  Recovery from truncated or
corrupt files is as for every MCAP reader (see :mod:`wmr_limit.io._mcap_scan`).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from pathlib import Path

from mcap.records import Channel, Schema

from wmr_limit.io._logfile import LogFile
from wmr_limit.io._mcap_reader import (
    BadMessageError,
    CommandDecoder,
    McapReaderBase,
    SkipMessageError,
    StateDecoder,
)
from wmr_limit.io._msgdefs import CHASSIS_COMMAND, WHEEL_STATES
from wmr_limit.io.base import printable
from wmr_limit.robot import Robot

__all__ = ["McapJsonReader"]


class McapJsonReader(McapReaderBase):
    """Reads an MCAP file with ``wmr_limit`` JSON channels (see the module docstring).

    Args:
        path: the ``.mcap`` file.
        robot: gives the wheel names and their order.
        cmd_topic: the command topic; default ``/wmr/cmd``.
        state_topic: the wheel-state topic; default ``/wmr/wheels`` (a missing default topic
            only means "no wheel states", a missing explicit one is an error).
        strict: raise instead of warning when data are lost.
        validate_crc: a chunk CRC mismatch is an error instead of a warning.
        notes: extra notes for :meth:`info`.
        file: ``path`` already opened, as :func:`~wmr_limit.io.detect.open_log` passes it;
            the reader owns it from here on.

    Raises:
        LogReadError: the command topic is missing or not ``wmr_limit.ChassisCommand`` JSON
            (the message lists the log's topics and types), or the file is not MCAP.
    """

    default_cmd_topic = "/wmr/cmd"
    default_state_topic = "/wmr/wheels"
    command_what = f"{CHASSIS_COMMAND} (json)"
    state_what = f"{WHEEL_STATES} (json)"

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
        self._wheel_index = {name: i for i, name in enumerate(robot.wheel_names)}
        super().__init__(
            path,
            robot,
            format="mcap-json",
            cmd_topic=cmd_topic,
            state_topic=state_topic,
            strict=strict,
            validate_crc=validate_crc,
            notes=notes,
            file=file,
        )
        self.command_type = self.command_type or CHASSIS_COMMAND

    def _is_command(self, channel: Channel, schema: Schema | None) -> bool:
        return channel.message_encoding == "json" and (
            schema is None or schema.name == CHASSIS_COMMAND
        )

    def _is_state(self, channel: Channel, schema: Schema | None) -> bool:
        return channel.message_encoding == "json" and (
            schema is None or schema.name == WHEEL_STATES
        )

    def _command_decoder(
        self, file_index: int, channel: Channel, schema: Schema | None
    ) -> CommandDecoder:
        def command(data: bytes) -> tuple[float, float, float]:
            message = json.loads(data)
            try:
                vx, vy, omega = message["vx"], message["vy"], message["omega"]
            except (KeyError, TypeError) as err:
                raise SkipMessageError("not a JSON object with vx, vy and omega") from err
            if not (_is_number(vx) and _is_number(vy) and _is_number(omega)):
                raise SkipMessageError("vx, vy and omega must be numbers")
            return float(vx), float(vy), float(omega)

        return command

    def _state_decoder(
        self, file_index: int, channel: Channel, schema: Schema | None
    ) -> StateDecoder:
        index = self._wheel_index
        count = len(index)
        wheels = ", ".join(index)

        def state(data: bytes) -> tuple[tuple[float, ...], tuple[float, ...], Sequence[str]]:
            message = json.loads(data)
            try:
                names, steer, drive = message["name"], message["steer"], message["drive"]
            except (KeyError, TypeError) as err:
                raise SkipMessageError("not a JSON object with name, steer and drive") from err
            if not (
                isinstance(names, list) and isinstance(steer, list) and isinstance(drive, list)
            ):
                raise SkipMessageError("name, steer and drive must be arrays")
            if not len(names) == len(steer) == len(drive):
                raise SkipMessageError(
                    f"arrays differ in length (name {len(names)}, steer {len(steer)},"
                    f" drive {len(drive)})"
                )
            unknown = [str(n) for n in names if n not in index]
            if unknown:
                raise BadMessageError(
                    f"wheel name(s) {printable(', '.join(unknown), 200)} are not wheels of the"
                    f" robot ({wheels}); the message names"
                    f" {printable(', '.join(map(str, names)), 200)}; use the robot description"
                    " the log was recorded with"
                )
            steer_out = [math.nan] * count
            drive_out = [math.nan] * count
            for name, s, d in zip(names, steer, drive, strict=True):
                i = index[name]
                steer_out[i] = _value(s)
                drive_out[i] = _value(d)
            return tuple(steer_out), tuple(drive_out), names

        return state

    def _names_decoder(
        self, file_index: int, channel: Channel, schema: Schema | None
    ) -> Callable[[bytes], Sequence[str]]:
        def names(data: bytes) -> Sequence[str]:
            value = json.loads(data)["name"]
            return [str(n) for n in value] if isinstance(value, list) else []

        return names

    def _expected_names(self) -> tuple[str, ...]:
        return tuple(self._wheel_index)

    def _name_kind(self) -> str:
        return "wheels"

    def _names_fix(self) -> str:
        return (
            f"every wheel of the robot description must appear in {self.state_topic}; use the"
            " robot description the log was recorded with"
        )

    def _split_names(self, names: tuple[str, ...]) -> tuple[tuple[str, ...], tuple[str, ...]]:
        return (), names


def _is_number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _value(value: object) -> float:
    if value is None:
        return math.nan
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise SkipMessageError("steer and drive values must be numbers or null")
    return float(value)
