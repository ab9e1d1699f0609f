"""The ROS 2 writers' CDR payloads, checked against two independent packages (public APIs only).

For each message type our encoder's bytes must equal rosbags' serializer's and what
``mcap_ros2``'s public writer puts in a file for the same message, and ``mcap_ros2``'s public
decoder and rosbags' deserializer must read back the values given.  Then whole files written
by :mod:`wmr_limit.io.writers` are decoded by both, message by message, against the inputs.
"""

from __future__ import annotations

import io
import math
import struct
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from iohelpers import JOINTS, ROBOT, make_log
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from mcap_ros2.writer import Writer as Ros2Writer
from rosbags.typesys import Stores, get_typestore

from wmr_limit.io import _cdr, writers
from wmr_limit.io._msgdefs import ROS2_MSGDEFS

TS = get_typestore(Stores.ROS2_HUMBLE)
TWIST, TWIST_STAMPED = "geometry_msgs/msg/Twist", "geometry_msgs/msg/TwistStamped"
JOINT_STATE = "sensor_msgs/msg/JointState"

floats = st.floats(allow_nan=True, allow_infinity=True, width=64)
finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
names = st.text(st.characters(codec="utf-8", exclude_characters="\x00"), max_size=12)
# builtin_interfaces/Time.sec is an int32: stamps up to 2^31 s (2038) are representable.
stamps = st.integers(0, 2**31 * 10**9 - 1)


def bits(values: Sequence[float]) -> list[bytes]:
    """Values compared bit for bit (NaN payloads included)."""
    return [struct.pack("<d", v) for v in values]


def mcap_ros2_payload(type_name: str, message: dict[str, Any]) -> bytes:
    """The payload mcap_ros2's public writer stores for ``message`` (a dict)."""
    buffer = io.BytesIO()
    writer = Ros2Writer(buffer)
    schema = writer.register_msgdef(type_name, ROS2_MSGDEFS[type_name])
    writer.write_message("/t", schema, message, log_time=0)
    writer.finish()
    buffer.seek(0)
    ((_, _, record),) = make_reader(buffer).iter_messages()
    data: bytes = record.data
    return data


def mcap_ros2_decode(type_name: str, data: bytes) -> Any:
    """``data`` decoded by mcap_ros2's public decoder, from our schema text."""
    from mcap.records import Schema

    schema = Schema(id=1, name=type_name, encoding="ros2msg", data=ROS2_MSGDEFS[type_name].encode())
    decoder = DecoderFactory().decoder_for("cdr", schema)
    assert decoder is not None
    return decoder(data)


def stamp_dict(stamp: int, frame: str) -> dict[str, Any]:
    return {"stamp": {"sec": stamp // 10**9, "nanosec": stamp % 10**9}, "frame_id": frame}


def twist_dict(vx: float, vy: float, omega: float) -> dict[str, Any]:
    return {"linear": {"x": vx, "y": vy, "z": 0.0}, "angular": {"x": 0.0, "y": 0.0, "z": omega}}


def rosbags_twist(vx: float, vy: float, omega: float) -> Any:
    vector = TS.types["geometry_msgs/msg/Vector3"]
    return TS.types[TWIST](linear=vector(x=vx, y=vy, z=0.0), angular=vector(x=0.0, y=0.0, z=omega))


def rosbags_header(stamp: int, frame: str) -> Any:
    time = TS.types["builtin_interfaces/msg/Time"](sec=stamp // 10**9, nanosec=stamp % 10**9)
    return TS.types["std_msgs/msg/Header"](stamp=time, frame_id=frame)


def planar(twist: Any) -> list[float]:
    """All six components of a decoded twist."""
    return [getattr(getattr(twist, part), axis) for part in ("linear", "angular") for axis in "xyz"]


# -- single messages --------------------------------------------------------------------------


@given(vx=floats, vy=floats, omega=floats)
def test_twist(vx: float, vy: float, omega: float) -> None:
    ours = _cdr.encode_twist(vx, vy, omega)
    assert ours == bytes(TS.serialize_cdr(rosbags_twist(vx, vy, omega), TWIST))
    assert ours == mcap_ros2_payload(TWIST, twist_dict(vx, vy, omega))
    expected = bits([vx, vy, 0.0, 0.0, 0.0, omega])
    assert bits(planar(mcap_ros2_decode(TWIST, ours))) == expected
    assert bits(planar(TS.deserialize_cdr(ours, TWIST))) == expected


@given(st.lists(st.tuples(floats, floats, floats), max_size=20))
def test_twists_at_once_are_each_twist(rows: list[tuple[float, float, float]]) -> None:
    """The block encoder against the one-message one (itself checked against rosbags and
    mcap_ros2 above): the same bytes, NaN payloads and -0.0 included."""
    commands = np.array(rows, dtype=np.float64).reshape(len(rows), 3)
    if rows:  # a NaN with payload bits set, and a negative zero, as well
        commands[0, 0] = np.frombuffer(struct.pack("<Q", 0x7FF8_0000_DEAD_BEEF), "<f8")[0]
        commands[-1, 2] = -0.0
    expected = [_cdr.encode_twist(*row) for row in commands.tolist()]
    assert _cdr.encode_twists(commands) == expected


@given(stamp=stamps, frame=names, vx=floats, vy=floats, omega=floats)
def test_twist_stamped(stamp: int, frame: str, vx: float, vy: float, omega: float) -> None:
    ours = _cdr.encode_twist_stamped(stamp, frame, vx, vy, omega)
    reference = TS.types[TWIST_STAMPED](
        header=rosbags_header(stamp, frame), twist=rosbags_twist(vx, vy, omega)
    )
    assert ours == bytes(TS.serialize_cdr(reference, TWIST_STAMPED))
    message = {"header": stamp_dict(stamp, frame), "twist": twist_dict(vx, vy, omega)}
    assert ours == mcap_ros2_payload(TWIST_STAMPED, message)
    expected = bits([vx, vy, 0.0, 0.0, 0.0, omega])
    for decoded in (mcap_ros2_decode(TWIST_STAMPED, ours), TS.deserialize_cdr(ours, TWIST_STAMPED)):
        assert bits(planar(decoded.twist)) == expected
        assert decoded.header.frame_id == frame
        assert (decoded.header.stamp.sec, decoded.header.stamp.nanosec) == divmod(stamp, 10**9)


@given(stamp=stamps, frame=names, joint_names=st.lists(names, max_size=6), data=st.data())
def test_joint_state(stamp: int, frame: str, joint_names: list[str], data: st.DataObject) -> None:
    n = len(joint_names)
    arrays = st.one_of(st.just([]), st.lists(floats, min_size=n, max_size=n))
    position, velocity = data.draw(arrays), data.draw(arrays)
    effort = data.draw(st.lists(floats, max_size=3))
    ours = _cdr.encode_joint_state(stamp, frame, joint_names, position, velocity, effort)
    reference = TS.types[JOINT_STATE](
        header=rosbags_header(stamp, frame),
        name=joint_names,
        position=np.array(position, dtype=np.float64),
        velocity=np.array(velocity, dtype=np.float64),
        effort=np.array(effort, dtype=np.float64),
    )
    assert ours == bytes(TS.serialize_cdr(reference, JOINT_STATE))
    message = {
        "header": stamp_dict(stamp, frame),
        "name": joint_names,
        "position": position,
        "velocity": velocity,
        "effort": effort,
    }
    assert ours == mcap_ros2_payload(JOINT_STATE, message)
    for decoded in (mcap_ros2_decode(JOINT_STATE, ours), TS.deserialize_cdr(ours, JOINT_STATE)):
        assert list(decoded.name) == joint_names
        assert bits(list(decoded.position)) == bits(position)
        assert bits(list(decoded.velocity)) == bits(velocity)
        assert bits(list(decoded.effort)) == bits(effort)
        assert decoded.header.frame_id == frame
        assert (decoded.header.stamp.sec, decoded.header.stamp.nanosec) == divmod(stamp, 10**9)


def test_stamps_beyond_int32_seconds_are_refused() -> None:
    with pytest.raises(struct.error):
        _cdr.encode_twist_stamped(2**31 * 10**9, "base_link", 0.0, 0.0, 0.0)
    with pytest.raises(struct.error):
        _cdr.encode_joint_state(2**31 * 10**9, "", [], [], [])


# -- whole files ------------------------------------------------------------------------------


def decoded_messages(path: Path) -> list[tuple[str, str, int, Any, Any]]:
    """(topic, schema name, log time, mcap_ros2's message, rosbags' message) of the CDR ones."""
    rows = []
    with path.open("rb") as handle:
        reader = make_reader(handle, decoder_factories=[DecoderFactory()])
        cdr = [
            c.topic for c in reader.get_summary().channels.values() if c.message_encoding == "cdr"
        ]
        for schema, channel, record, message in reader.iter_decoded_messages(topics=cdr):
            assert schema is not None and schema.encoding == "ros2msg"
            assert schema.data.decode() == ROS2_MSGDEFS[schema.name]
            rosbags = TS.deserialize_cdr(record.data, schema.name)
            rows.append((channel.topic, schema.name, record.log_time, message, rosbags))
    return rows


@pytest.mark.parametrize("stamped", [False, True])
def test_input_log_decodes_to_the_values_written(tmp_path: Path, stamped: bool) -> None:
    commands, states = make_log(60)
    path = tmp_path / "log.mcap"
    writers.write_log_mcap_ros2(path, ROBOT, commands, states, stamped=stamped)
    with path.open("rb") as handle:
        assert make_reader(handle).get_header().profile == "ros2"
    rows = decoded_messages(path)
    cmd_type = TWIST_STAMPED if stamped else TWIST
    twists = [r for r in rows if r[0] == "/cmd_vel"]
    joints = [r for r in rows if r[0] == "/joint_states"]
    assert len(twists) == len(commands) and len(joints) == len(states)
    for (_, type_name, log_time, *decoded), command in zip(twists, commands, strict=True):
        assert type_name == cmd_type
        assert log_time == round(command.t * 1e9)
        for message in decoded:
            twist = message.twist if stamped else message
            assert planar(twist) == [command.vx, command.vy, 0.0, 0.0, 0.0, command.omega]
            if stamped:
                assert message.header.frame_id == "base_link"
                assert message.header.stamp.sec * 10**9 + message.header.stamp.nanosec == log_time
    # Steering: position = steer, velocity = backward difference; drive: velocity = drive,
    # position = the trapezoidal integral of the finite steps (NaN where drive is NaN).
    t = np.array([s.t for s in states])
    steer = np.array([s.steer for s in states])
    drive = np.array([s.drive for s in states])
    dt = np.diff(t)[:, None]
    with np.errstate(invalid="ignore", divide="ignore"):
        rate = np.vstack([np.zeros(4), np.where(dt > 0, np.diff(steer, axis=0) / dt, 0.0)])
    steps = 0.5 * (drive[1:] + drive[:-1]) * dt
    angle = np.vstack([np.zeros(4), np.cumsum(np.where(np.isfinite(steps), steps, 0.0), axis=0)])
    angle[~np.isfinite(drive)] = math.nan
    for k, (_, type_name, log_time, *decoded) in enumerate(joints):
        assert type_name == JOINT_STATE
        assert log_time == round(states[k].t * 1e9)
        for message in decoded:
            assert list(message.name) == list(JOINTS)
            assert list(message.effort) == []
            assert message.header.frame_id == ""
            np.testing.assert_array_equal(message.position[:4], steer[k])
            np.testing.assert_array_equal(message.velocity[4:], drive[k])
            np.testing.assert_allclose(message.velocity[:4], rate[k], rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(message.position[4:], angle[k], rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("message_type", [TWIST, TWIST_STAMPED])
def test_command_output_decodes_to_the_values_written(tmp_path: Path, message_type: str) -> None:
    times = 0.05 * np.arange(40)
    commands = np.column_stack([np.sin(times), np.cos(times), -times]).astype(np.float64)
    path = tmp_path / "commands.mcap"
    writers.write_commands_mcap(
        path,
        encoding="ros2",
        topic="/cmd_vel_limited",
        message_type=message_type,
        times=times,
        commands=commands,
        diagnostics=[{"k": k} for k in range(len(times))],
    )
    rows = decoded_messages(path)
    assert [r[0] for r in rows] == ["/cmd_vel_limited"] * len(times)
    for (_, type_name, log_time, *decoded), t, command in zip(rows, times, commands, strict=True):
        assert type_name == message_type
        assert log_time == round(t * 1e9)
        for message in decoded:
            twist = message.twist if message_type == TWIST_STAMPED else message
            assert planar(twist) == [command[0], command[1], 0.0, 0.0, 0.0, command[2]]


def test_one_topic_for_commands_and_states_is_refused(tmp_path: Path) -> None:
    commands, states = make_log(3)
    path = tmp_path / "log.mcap"
    with pytest.raises(ValueError, match="give two topics"):
        writers.write_log_mcap_ros2(path, ROBOT, commands, states, state_topic="/cmd_vel")
    assert not path.exists()
