"""Shared data and checks for the I/O tests (imported by the tests in this folder)."""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence

import numpy as np
from numpy.testing import assert_allclose

from ros_messages import joint_state as joint_state
from ros_messages import twist as twist
from wmr_limit.io._msgdefs import TWIST_STAMPED_MSGDEF
from wmr_limit.io.base import CommandSample, Sample, WheelSample
from wmr_limit.io.detect import open_log
from wmr_limit.robot import Robot, paper_robot

ROBOT: Robot = paper_robot()
JOINTS = tuple(w.steer_joint for w in ROBOT.wheels) + tuple(w.drive_joint for w in ROBOT.wheels)

#: Log times go through integer nanoseconds: t comes back within half a nanosecond.
T_ATOL = 1e-9


def read_samples(path: object, robot: Robot | None = None, **options: object) -> list[Sample]:
    """Open ``path`` with open_log (``options`` are its keywords), read every sample, close."""
    from pathlib import Path

    with open_log(Path(str(path)), robot or ROBOT, **options) as log:  # type: ignore[arg-type]
        return list(log.samples())


def make_log(
    ticks: int = 200, dt: float = 0.01, *, start: float = 1.0, with_nan: bool = True
) -> tuple[list[CommandSample], list[WheelSample]]:
    """A deterministic drive: commands and wheel states at every tick (some wheel NaNs)."""
    commands = []
    states = []
    for k in range(ticks):
        t = start + k * dt
        commands.append(
            CommandSample(
                t,
                0.8 * math.sin(0.7 * t) + 1e-7 * k,
                -0.3 * math.cos(1.3 * t),
                0.5 * math.sin(0.21 * t) - 1e3 * (k == 3),
            )
        )
        steer = [0.2 * math.sin(t + i) - 1.5 * (i == 2) for i in range(4)]
        drive = [5.0 * math.cos(0.5 * t + i) + 1e-12 * i for i in range(4)]
        if with_nan and k % 17 == 5:
            steer[1] = math.nan
            drive[3] = math.nan
        states.append(WheelSample(t + dt / 2 if k % 5 == 0 else t, tuple(steer), tuple(drive)))
    return commands, states


def merged(commands: Sequence[CommandSample], states: Sequence[WheelSample]) -> list[Sample]:
    """What a reader must give back: time order, a command before a state at the same t."""
    out: list[Sample] = []
    i = j = 0
    while i < len(commands) or j < len(states):
        if j >= len(states) or (i < len(commands) and commands[i].t <= states[j].t):
            out.append(commands[i])
            i += 1
        else:
            out.append(states[j])
            j += 1
    return out


def assert_samples_equal(
    actual: Iterable[Sample], expected: Iterable[Sample], *, t_atol: float = T_ATOL
) -> None:
    """Same kinds in the same order; t within ``t_atol`` s; values bit-exact (NaN = NaN)."""
    actual = list(actual)
    expected = list(expected)
    assert [type(s).__name__ for s in actual] == [type(s).__name__ for s in expected]
    for kind in (CommandSample, WheelSample):
        got = [s for s in actual if isinstance(s, kind)]
        want = [s for s in expected if isinstance(s, kind)]
        if not want:
            continue
        assert_allclose([s.t for s in got], [s.t for s in want], rtol=0, atol=t_atol)
        assert_allclose(_values(got), _values(want), rtol=0, atol=0, equal_nan=True)


def _values(samples: Sequence[Sample]) -> np.ndarray:
    rows = []
    for s in samples:
        if isinstance(s, CommandSample):
            rows.append([s.vx, s.vy, s.omega])
        else:
            rows.append([*s.steer, *s.drive])
    return np.asarray(rows, dtype=np.float64)


# -- hand-made MCAP files (through the mcap packages' public writers) --------------------------

TWIST_DEF = (
    "geometry_msgs/Vector3 linear\ngeometry_msgs/Vector3 angular\n" + "=" * 80 + "\n"
    "MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n"
)
JOINT_STATE_DEF = (
    "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\n"
    "float64[] effort\n" + "=" * 80 + "\nMSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\n"
    "string frame_id\n" + "=" * 80 + "\nMSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"
)
STRING_DEF = "string data\n"
DEFS = {
    "geometry_msgs/msg/Twist": TWIST_DEF,
    "geometry_msgs/msg/TwistStamped": TWIST_STAMPED_MSGDEF,
    "sensor_msgs/msg/JointState": JOINT_STATE_DEF,
    "std_msgs/msg/String": STRING_DEF,
}


def write_ros2(path: object, messages: Iterable[tuple[str, str, object, int]]) -> None:
    """An MCAP of (topic, ROS type, message dict, log time ns), via mcap_ros2's writer."""
    from pathlib import Path

    from mcap.writer import CompressionType
    from mcap_ros2.writer import Writer

    with Path(str(path)).open("wb") as handle:
        writer = Writer(handle, chunk_size=4096, compression=CompressionType.NONE)
        schemas: dict[str, object] = {}
        for topic, type_name, message, stamp in messages:
            if type_name not in schemas:
                schemas[type_name] = writer.register_msgdef(type_name, DEFS[type_name])
            writer.write_message(topic, schemas[type_name], message, log_time=stamp)
        writer.finish()


def write_json(
    path: object, messages: Iterable[tuple[str, str | None, object, int]], **options: object
) -> None:
    """An MCAP of (topic, schema name or None, JSON-able message or raw bytes, log time ns)."""
    import json
    from pathlib import Path

    from mcap.writer import CompressionType, Writer

    with Path(str(path)).open("wb") as handle:
        writer = Writer(handle, compression=CompressionType.NONE, **options)  # type: ignore[arg-type]
        writer.start()
        channels: dict[str, int] = {}
        for topic, schema_name, message, stamp in messages:
            if topic not in channels:
                schema = (
                    writer.register_schema(schema_name, "jsonschema", b"{}") if schema_name else 0
                )
                channels[topic] = writer.register_channel(topic, "json", schema)
            data = message if isinstance(message, bytes) else json.dumps(message).encode()
            writer.add_message(channels[topic], log_time=stamp, data=data, publish_time=stamp)
        writer.finish()
