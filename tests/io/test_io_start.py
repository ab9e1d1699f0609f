"""The log's start as readers give it: integer nanoseconds, exact; ``info`` prints it so.

And a JointState without velocities: drive speeds from position differences, with a
warning, never silent zeros.
"""

from __future__ import annotations

import csv
from pathlib import Path

import pytest
from iohelpers import JOINTS, ROBOT, joint_state, twist, write_ros2

from wmr_limit.batch import LogRequest, replay_to_folder
from wmr_limit.describe import describe_log
from wmr_limit.io.detect import open_log
from wmr_limit.replay import ReplayOptions

START = 1_700_000_000_003_000_000  # ns: the first message (a joint state)
FIRST_COMMAND = START + 12_000_000  # ns
PERIOD_NS = 50_000_000


def epoch_log(path: Path, *, velocities: bool = True) -> None:
    messages = []
    for k in range(41):
        stamp = START + k * PERIOD_NS
        steer = [0.0] * 4
        drive_position = [0.5 * k * 0.05] * 4  # 0.5 rad/s
        velocity = [0.0] * 4 + [0.5] * 4 if velocities else []
        message = joint_state(JOINTS, steer + drive_position, velocity)
        messages.append(("/joint_states", "sensor_msgs/msg/JointState", message, stamp))
    for k in range(40):
        stamp = FIRST_COMMAND + k * PERIOD_NS
        messages.append(("/cmd_vel", "geometry_msgs/msg/Twist", twist(0.05, 0.0, 0.0), stamp))
    messages.sort(key=lambda m: m[3])
    write_ros2(path, messages)


def test_the_reader_gives_the_start_as_integer_nanoseconds(tmp_path: Path) -> None:
    log = tmp_path / "epoch.mcap"
    epoch_log(log)
    with open_log(log, ROBOT) as reader:
        assert reader.start_ns is None  # not known before the log is read
        list(reader.samples())
        assert reader.start_ns == START
        info = reader.info()
    assert (info.start_ns, info.end_ns) == (START, START + 40 * PERIOD_NS)  # a joint state


def test_info_prints_exact_stamps(tmp_path: Path) -> None:
    log = tmp_path / "epoch.mcap"
    epoch_log(log)
    text = describe_log(log, ROBOT)
    assert "  start      1700000000.003000000 s log time (t = 0 of every output)" in text
    assert "  end        1700000002.003000000 s log time" in text
    assert "  span       2.000 s, first message to last" in text


def test_joint_states_without_velocities_give_drive_speeds_and_a_warning(
    tmp_path: Path,
) -> None:
    log = tmp_path / "positions.mcap"
    epoch_log(log, velocities=False)
    with open_log(log, ROBOT) as reader:
        states = [s for s in reader.samples() if type(s).__name__ == "WheelSample"]
        warnings = list(reader.warnings)
    assert any("no drive velocities" in w and "positions" in w for w in warnings), warnings
    drives = [s.drive for s in states]
    assert all(d != d for d in drives[0])  # NaN: no speed from a first position
    for drive in drives[1:]:
        assert drive == pytest.approx((0.5,) * 4, rel=1e-9)
    # Through a replay in log mode: the limiter sees 0.5 rad/s, not silent zeros.
    out = tmp_path / "out"
    out.mkdir()
    options = ReplayOptions(state_source="log")  # type: ignore[arg-type]
    stats = replay_to_folder(LogRequest(log, ROBOT, options), out)
    assert any("no drive velocities" in w for w in stats["warnings"])
    with (out / "trace.csv").open() as handle:
        measured = [float(row["drive_meas_fl"]) for row in csv.DictReader(handle)]
    assert measured[-1] == pytest.approx(0.5, rel=1e-9)


def test_csv_start_is_read_exactly_from_the_text(tmp_path: Path) -> None:
    log = tmp_path / "epoch.csv"
    rows = [f"1700000000.{3 + 50 * k:03d},0.1,0,0" for k in range(10)]
    log.write_text("t,vx,vy,omega\n" + "\n".join(rows) + "\n")
    with open_log(log, ROBOT) as reader:
        list(reader.samples())
        assert reader.start_ns == 1_700_000_000_003_000_000
        assert reader.info().end_ns == 1_700_000_000_453_000_000
    assert "1700000000.003000000 s log time" in describe_log(log, ROBOT)
