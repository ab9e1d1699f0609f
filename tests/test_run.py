"""One time base in every output of a run folder, and exact integer stamps.

A log on an epoch clock (it starts at 1700000000.003000000 s) whose wheel states begin
12 ms before its first command: every ``t`` is seconds since that first wheel state,
``run.json`` keeps its log time exactly, and the log times of ``commands.mcap`` are
``start + round(k T 1e9)`` ns, exactly (0.1 wrote them 64-192 ns off the grid, and
commands.csv on the log's absolute clock).
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
from mcap.reader import make_reader
from typer.testing import CliRunner

from wmr_limit.batch import LogRequest, replay_to_folder
from wmr_limit.replay import ReplayOptions
from wmr_limit.robot import paper_robot
from wmr_limit_cli.app import app

ROBOT = paper_robot()
START = 1_700_000_000_003_000_000  # ns: the first row (wheel states only)
PERIOD_NS = 50_000_000


def epoch_csv(path: Path) -> None:
    """Wheel states every 50 ms from START, commands every 50 ms from START + 12 ms, the
    times written as exact decimals."""
    header = "t,vx,vy,omega," + ",".join(f"steer_{w}" for w in ROBOT.wheel_names)
    rows = []
    for k in range(41):
        rows.append((START + k * PERIOD_NS, ",,," + ",".join(["0.0"] * 4)))
        if k < 40:
            rows.append((START + 12_000_000 + k * PERIOD_NS, "0.05,0,0," + ",,,"))
    rows.sort()
    lines = [f"{ns // 10**9}.{ns % 10**9:09d},{cells}" for ns, cells in rows]
    path.write_text(header + "\n" + "\n".join(lines) + "\n")


@pytest.fixture(scope="module")
def run_folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("epoch")
    log = root / "epoch.csv"
    epoch_csv(log)
    out = root / "epoch.wmr"
    out.mkdir()
    replay_to_folder(LogRequest(log, ROBOT, ReplayOptions()), out)
    return out


def test_run_json_keeps_the_start_and_the_grid(run_folder: Path) -> None:
    info = json.loads((run_folder / "run.json").read_text())
    assert info["start_time_ns"] == START
    assert info["first_tick"] == 1  # 50 ms: the first grid point after the first command
    assert info["commands_mcap_time_offset_ns"] == 0
    assert "seconds since the log's first message" in info["time_base"]


def test_commands_mcap_log_times_are_exactly_on_the_grid(run_folder: Path) -> None:
    stats = json.loads((run_folder / "stats.json").read_text())
    with (run_folder / "commands.mcap").open("rb") as handle:
        by_topic: dict[str, list[int]] = {}
        for _, channel, message in make_reader(handle).iter_messages():
            by_topic.setdefault(channel.topic, []).append(message.log_time)
    expected = [START + k * PERIOD_NS for k in range(1, 1 + stats["ticks"])]
    assert by_topic["/wmr/cmd_limited"] == expected
    assert by_topic["/wmr/limiter"] == expected


def test_every_t_is_seconds_since_the_first_message(run_folder: Path) -> None:
    with (run_folder / "commands.csv").open() as handle:
        commands = [float(row["t"]) for row in csv.DictReader(handle)]
    with (run_folder / "trace.csv").open() as handle:
        trace = [float(row["t"]) for row in csv.DictReader(handle)]
    with (run_folder / "commands.mcap").open("rb") as handle:
        diagnostics = [
            json.loads(message.data)["t"]
            for _, channel, message in make_reader(handle).iter_messages()
            if channel.topic == "/wmr/limiter"
        ]
    assert commands == pytest.approx([0.05 * k for k in range(1, 40)], abs=1e-12)
    assert trace == pytest.approx(commands, abs=1e-9)
    assert diagnostics == pytest.approx(commands, abs=1e-12)


def test_duration_is_ticks_times_the_period(run_folder: Path) -> None:
    stats = json.loads((run_folder / "stats.json").read_text())
    assert stats["ticks"] == 39
    assert stats["duration_s"] == pytest.approx(39 * 0.05)


def test_a_region_is_asked_for_on_the_same_clock(run_folder: Path) -> None:
    runner = CliRunner()
    inside = runner.invoke(app, ["plot", str(run_folder), "--region", "1.0"])
    assert inside.exit_code == 0, inside.output
    outside = runner.invoke(app, ["plot", str(run_folder), "--region", "1700000001"])
    assert outside.exit_code == 2
    assert "outside the run (0.05 to 1.950 s, since the log's first message)" in outside.output
