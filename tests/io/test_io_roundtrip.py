"""Write every format, read it back; determinism; atomic writes; the output writers."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from iohelpers import ROBOT, assert_samples_equal, make_log, merged
from mcap.reader import make_reader
from numpy.testing import assert_allclose

from wmr_limit.io import writers
from wmr_limit.io.base import CommandSample, WheelSample
from wmr_limit.io.csv_log import CsvLogReader
from wmr_limit.io.detect import open_log
from wmr_limit.io.mcap_json import McapJsonReader
from wmr_limit.io.mcap_ros2 import McapRos2Reader

WRITERS = {
    "csv": (writers.write_log_csv, ".csv", "csv"),
    "json": (writers.write_log_mcap_json, ".mcap", "mcap-json"),
    "ros2": (writers.write_log_mcap_ros2, ".mcap", "mcap-ros2"),
}


@pytest.mark.parametrize("kind", sorted(WRITERS))
def test_round_trip(tmp_path: Path, kind: str) -> None:
    write, suffix, fmt = WRITERS[kind]
    commands, states = make_log()
    path = tmp_path / f"log{suffix}"
    write(path, ROBOT, commands, states)
    with open_log(path, ROBOT) as reader:
        assert reader.format == fmt
        assert reader.has_wheel_states
        samples = list(reader.samples())
        assert reader.warnings == []
        info = reader.info()
    # t within 1 ns (integer-ns log times; CSV is exact), every value bit-exact, NaN kept.
    assert_samples_equal(samples, merged(commands, states))
    assert info.format == fmt
    assert [t.count for t in info.topics] == [len(commands), len(states)]
    assert info.start_time == pytest.approx(commands[0].t, abs=1e-9)
    assert info.end_time == pytest.approx(max(commands[-1].t, states[-1].t), abs=1e-9)


def test_round_trip_twist_stamped_and_custom_topics(tmp_path: Path) -> None:
    commands, states = make_log(50)
    path = tmp_path / "stamped.mcap"
    writers.write_log_mcap_ros2(
        path, ROBOT, commands, states, cmd_topic="/base/cmd", state_topic="/js", stamped=True
    )
    with McapRos2Reader(path, ROBOT, cmd_topic="/base/cmd", state_topic="/js") as reader:
        assert reader.command_type == "geometry_msgs/msg/TwistStamped"
        assert_samples_equal(reader.samples(), merged(commands, states))
        assert reader.info().joint_names == tuple(
            [w.steer_joint for w in ROBOT.wheels] + [w.drive_joint for w in ROBOT.wheels]
        )


@pytest.mark.parametrize("compression", ["none", "zstd", "lz4"])
@pytest.mark.parametrize("kind", ["json", "ros2"])
def test_round_trip_compression_and_small_chunks(
    tmp_path: Path, kind: str, compression: writers.Compression
) -> None:
    commands, states = make_log(300)
    path = tmp_path / "log.mcap"
    write = writers.write_log_mcap_json if kind == "json" else writers.write_log_mcap_ros2
    write(path, ROBOT, commands, states, chunk_size=2048, compression=compression)
    with path.open("rb") as handle:
        summary = make_reader(handle).get_summary()
    assert summary is not None and len(summary.chunk_indexes) > 5
    with open_log(path, ROBOT) as reader:
        assert_samples_equal(reader.samples(), merged(commands, states))
        assert reader.warnings == []


def test_commands_only_logs(tmp_path: Path) -> None:
    commands, _ = make_log(20)
    for kind, (write, suffix, _) in WRITERS.items():
        path = tmp_path / f"{kind}{suffix}"
        write(path, ROBOT, commands, [])
        with open_log(path, ROBOT) as reader:
            assert not reader.has_wheel_states
            assert_samples_equal(reader.samples(), commands)


def test_csv_drops_a_wheel_state_without_any_value(tmp_path: Path) -> None:
    nan4 = (math.nan,) * 4
    commands = [CommandSample(0.0, 1.0, 0.0, 0.0)]
    states = [WheelSample(0.0, nan4, nan4), WheelSample(0.5, (0.1,) * 4, nan4)]
    path = tmp_path / "log.csv"
    writers.write_log_csv(path, ROBOT, commands, states)
    with CsvLogReader(path, ROBOT) as reader:
        assert_samples_equal(reader.samples(), [commands[0], states[1]])


@pytest.mark.parametrize("kind", sorted(WRITERS))
def test_writers_are_deterministic(tmp_path: Path, kind: str) -> None:
    write, suffix, _ = WRITERS[kind]
    commands, states = make_log(100)
    first, second = tmp_path / f"a{suffix}", tmp_path / f"b{suffix}"
    write(first, ROBOT, commands, states)
    write(second, ROBOT, commands, states)
    assert first.read_bytes() == second.read_bytes()


@pytest.mark.parametrize("kind", ["json", "ros2"])
def test_mcap_header_strings_are_fixed(tmp_path: Path, kind: str) -> None:
    commands, states = make_log(5)
    path = tmp_path / "log.mcap"
    write = writers.write_log_mcap_json if kind == "json" else writers.write_log_mcap_ros2
    write(path, ROBOT, commands, states)
    with path.open("rb") as handle:
        header = make_reader(handle).get_header()
    assert header.library == "wmr-limit"
    assert header.profile == ("ros2" if kind == "ros2" else "")


@pytest.mark.parametrize("kind", sorted(WRITERS))
def test_writer_leaves_no_file_on_exception(
    tmp_path: Path, kind: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    write, suffix, _ = WRITERS[kind]
    commands, states = make_log(100)
    target = tmp_path / f"log{suffix}"
    # Fail half-way through writing, when the temporary file exists and holds data.
    hook = "_cell" if kind == "csv" else "_nanoseconds"
    original = getattr(writers, hook)
    calls = 0
    temporaries: list[str] = []

    class BoomError(Exception):
        pass

    def failing(value: float) -> object:
        nonlocal calls
        calls += 1
        if calls == 150:
            temporaries.extend(p.name for p in tmp_path.iterdir())
            raise BoomError
        return original(value)

    monkeypatch.setattr(writers, hook, failing)
    with pytest.raises(BoomError):
        write(target, ROBOT, commands, states)
    assert len(temporaries) == 1 and temporaries[0].endswith(".tmp")
    assert list(tmp_path.iterdir()) == []


def test_writer_keeps_the_old_file_on_exception(tmp_path: Path) -> None:
    target = tmp_path / "log.csv"
    target.write_text("old\n", encoding="utf-8")
    with pytest.raises(ValueError, match="non-decreasing"):
        writers.write_log_csv(
            target, ROBOT, [CommandSample(1.0, 0, 0, 0), CommandSample(0.5, 0, 0, 0)], []
        )
    assert target.read_text(encoding="utf-8") == "old\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["log.csv"]


def test_writer_input_checks(tmp_path: Path) -> None:
    path = tmp_path / "x.mcap"
    with pytest.raises(ValueError, match=">= 0"):
        writers.write_log_mcap_json(path, ROBOT, [CommandSample(-1.0, 0, 0, 0)], [])
    with pytest.raises(ValueError, match="finite"):
        writers.write_log_mcap_json(path, ROBOT, [CommandSample(0.0, math.inf, 0, 0)], [])
    with pytest.raises(ValueError, match="4 wheels"):
        writers.write_log_mcap_ros2(path, ROBOT, [], [WheelSample(0.0, (0.0,), (0.0,))])
    assert not path.exists()


# -- output writers ---------------------------------------------------------------------------


def _outputs(n: int = 120) -> tuple[np.ndarray, np.ndarray]:
    times = 1.0 + 0.05 * np.arange(n)
    commands = np.column_stack([np.sin(times), 0.1 * np.cos(times), np.linspace(-1, 1, n)]).astype(
        np.float64
    )
    return times, commands


def test_write_commands_csv(tmp_path: Path) -> None:
    times, commands = _outputs()
    path = tmp_path / "commands.csv"
    writers.write_commands_csv(path, times, commands)
    lines = path.read_text(encoding="utf-8").splitlines()
    assert lines[0] == "t,vx,vy,omega"
    table = np.array([[float(c) for c in line.split(",")] for line in lines[1:]])
    assert_allclose(table[:, 0], times, rtol=0, atol=0)
    assert_allclose(table[:, 1:], commands, rtol=0, atol=0)
    with pytest.raises(ValueError, match="shape"):
        writers.write_commands_csv(tmp_path / "bad.csv", times, commands[:, :2])


def _diagnostics(n: int) -> list[dict[str, object]]:
    return [
        {
            "t": float(k),
            "modified": k % 2 == 0,
            "icr_distance": math.inf if k == 0 else float(k),
            "steer_lo": np.array([0.1, -0.2, math.nan, 0.4]),
            "count": np.int64(k),
        }
        for k in range(n)
    ]


@pytest.mark.parametrize(
    ("encoding", "message_type"),
    [
        ("ros2", "geometry_msgs/msg/Twist"),
        ("ros2", "geometry_msgs/msg/TwistStamped"),
        ("json", "wmr_limit.ChassisCommand"),
    ],
)
def test_write_commands_mcap(tmp_path: Path, encoding: str, message_type: str) -> None:
    times, commands = _outputs()
    path = tmp_path / "commands.mcap"
    topic = "/cmd_vel_limited" if encoding == "ros2" else "/wmr/cmd_limited"
    writers.write_commands_mcap(
        path,
        encoding=encoding,
        topic=topic,
        message_type=message_type,
        times=times,
        commands=commands,
        diagnostics=iter(_diagnostics(len(times))),
    )
    reader_type = McapRos2Reader if encoding == "ros2" else McapJsonReader
    expected = [
        CommandSample(float(t), *map(float, c)) for t, c in zip(times, commands, strict=True)
    ]
    with reader_type(path, ROBOT, cmd_topic=topic) as reader:
        assert reader.command_type == message_type
        assert_samples_equal(reader.samples(), expected)
    with path.open("rb") as handle:
        rows = [
            (channel, schema, message)
            for schema, channel, message in make_reader(handle).iter_messages(
                topics=["/wmr/limiter"]
            )
        ]
    assert len(rows) == len(times)
    channel, schema, message = rows[0]
    assert channel.message_encoding == "json"
    assert schema is not None and schema.name == "wmr_limit.LimiterDiagnostics"
    assert schema.encoding == "jsonschema"
    first = json.loads(message.data)
    assert first == {
        "t": 0.0,
        "modified": True,
        "icr_distance": None,
        "steer_lo": [0.1, -0.2, None, 0.4],
        "count": 0,
    }
    assert [m.log_time for _, _, m in rows] == [round(t * 1e9) for t in times]


@pytest.mark.parametrize("block", [1, 7, 119, 120, 121])
def test_write_commands_mcap_blocks_join_up(
    tmp_path: Path, block: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Rows go out a block at a time: every command and diagnostic once, in order, at its
    tick's log time, whatever the block length (120 ticks)."""
    monkeypatch.setattr(writers, "_ROW_BLOCK", block)
    times, commands = _outputs()
    path = tmp_path / "commands.mcap"
    writers.write_commands_mcap(
        path,
        encoding="json",
        topic="/wmr/cmd_limited",
        message_type="wmr_limit.ChassisCommand",
        times=times,
        commands=commands,
        diagnostics=_diagnostics(len(times)),
    )
    expected = [
        CommandSample(float(t), *map(float, c)) for t, c in zip(times, commands, strict=True)
    ]
    with McapJsonReader(path, ROBOT, cmd_topic="/wmr/cmd_limited") as reader:
        assert_samples_equal(reader.samples(), expected)
    with path.open("rb") as handle:
        messages = [m for _, _, m in make_reader(handle).iter_messages(topics=["/wmr/limiter"])]
    assert [json.loads(m.data)["count"] for m in messages] == list(range(len(times)))
    assert [m.log_time for m in messages] == [round(t * 1e9) for t in times]


def test_write_commands_mcap_checks(tmp_path: Path) -> None:
    times, commands = _outputs(5)
    path = tmp_path / "c.mcap"

    def write(**changes: object) -> None:
        arguments: dict[str, object] = {
            "encoding": "ros2",
            "topic": "/cmd_vel_limited",
            "message_type": "geometry_msgs/msg/Twist",
            "times": times,
            "commands": commands,
            "diagnostics": _diagnostics(5),
        }
        arguments.update(changes)
        writers.write_commands_mcap(path, **arguments)  # type: ignore[arg-type]

    with pytest.raises(ValueError, match="TwistStamped"):
        write(message_type="std_msgs/msg/String")
    with pytest.raises(ValueError, match="ChassisCommand"):
        write(encoding="json")
    with pytest.raises(ValueError, match="'json' or 'ros2'"):
        write(encoding="cbor")
    with pytest.raises(ValueError, match="4 entries for 5 ticks"):
        write(diagnostics=_diagnostics(4))
    with pytest.raises(ValueError, match="more entries"):
        write(diagnostics=_diagnostics(6))
    assert not path.exists()
    write(diagnostics=[])
    with path.open("rb") as handle:
        summary = make_reader(handle).get_summary()
    assert summary is not None
    assert [c.topic for c in summary.channels.values()] == ["/cmd_vel_limited"]


def test_write_commands_mcap_is_deterministic(tmp_path: Path) -> None:
    times, commands = _outputs()
    for name in ("a.mcap", "b.mcap"):
        writers.write_commands_mcap(
            tmp_path / name,
            encoding="ros2",
            topic="/cmd_vel_limited",
            message_type="geometry_msgs/msg/Twist",
            times=times,
            commands=commands,
            diagnostics=_diagnostics(len(times)),
        )
    assert (tmp_path / "a.mcap").read_bytes() == (tmp_path / "b.mcap").read_bytes()
