"""The command line on .wpilog and foreign CSV logs: --cmd-topic/--state-topic entries,
--columns, --time-unit, the run folder's commands.wpilog."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from typer.testing import CliRunner

from wmr_limit.io import writers
from wmr_limit.io.wpilog import WpilogReader
from wmr_limit.robot import paper_robot
from wmr_limit.run import OPTIONAL_OUTPUT_FILES, OUTPUT_FILES
from wmr_limit.samples import fig9_log
from wmr_limit_cli.app import app

runner = CliRunner()
ROBOT = paper_robot()


def invoke(*args: str | Path):  # type: ignore[no-untyped-def]
    return runner.invoke(app, [str(a) for a in args], catch_exceptions=False)


def one_line_error(result) -> str:  # type: ignore[no-untyped-def]
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("wmr-limit: error: ")
    assert result.exit_code == 2
    return lines[0]


@pytest.fixture(scope="module")
def wpilog(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("logs") / "match.wpilog"
    writers.write_log_wpilog(path, ROBOT, *fig9_log(ROBOT))
    return path


def test_replay_a_wpilog_writes_commands_wpilog(tmp_path: Path, wpilog: Path) -> None:
    out = tmp_path / "run"
    result = invoke("replay", wpilog, "--out", out)
    assert result.exit_code == 0, result.output
    assert "580 ticks, 29.0 s at 20 Hz" in result.stdout and f"wrote {out}/" in result.stdout
    assert {p.name for p in out.iterdir()} == {*OUTPUT_FILES, *OPTIONAL_OUTPUT_FILES}
    with WpilogReader(
        out / "commands.wpilog",
        ROBOT,
        cmd_topic="/wmr-limit/ChassisSpeeds/Limited",
        state_topic="/wmr-limit/SwerveStates/Limited",
    ) as limited:
        assert sum(1 for _ in limited.samples()) == 2 * 580
    # --force over it with an MCAP input: the run folder holds that run's files only.
    mcap = tmp_path / "fig9.mcap"
    writers.write_log_mcap_ros2(mcap, ROBOT, *fig9_log(ROBOT))
    assert invoke("replay", mcap, "--out", out, "--force", "--quiet").exit_code == 0
    assert {p.name for p in out.iterdir()} == set(OUTPUT_FILES)


def test_info_of_a_wpilog(wpilog: Path) -> None:
    result = invoke("info", wpilog)
    assert result.exit_code == 0, result.output
    assert "format     wpilog" in result.stdout
    assert re.search(
        r"/RealOutputs/SwerveStates/Measured +struct:SwerveModuleState\[\]  \(wpilog\)"
        r"  580 messages  20\.0 Hz",
        result.stdout,
    )
    assert "modules: 0 -> fl, 1 -> fr, 2 -> rl, 3 -> rr" in result.stdout


def test_entry_errors_name_the_flag(wpilog: Path) -> None:
    line = one_line_error(invoke("replay", wpilog, "--cmd-topic", "/nope", "--quiet"))
    assert "no command entry '/nope' in the log; entries that could be it:" in line
    assert line.endswith("pass --cmd-topic")


def test_a_folder_of_logs_takes_wpilogs(tmp_path: Path, wpilog: Path) -> None:
    folder = tmp_path / "logs"
    folder.mkdir()
    (folder / wpilog.name).write_bytes(wpilog.read_bytes())
    result = invoke("stats", folder)
    assert result.exit_code == 0, result.output
    assert "match.wpilog" in result.stdout


def test_csv_columns_and_time_unit(tmp_path: Path) -> None:
    path = tmp_path / "mine.csv"
    path.write_text(
        "stamp;forward;left;yaw\n" + "".join(f"{50 * k};0,5;0;0,1\n" for k in range(40)),
        encoding="utf-8",
    )
    result = invoke("info", path, "--columns", "t=stamp,vx=forward,vy=left,omega=yaw")
    assert result.exit_code == 0, result.output
    assert "time column 'stamp' in ms (detected: relative times, rows 50 ms apart)" in (
        result.stdout
    )
    assert "decimal commas read as decimal points" in result.stdout
    result = invoke(
        "stats", path, "--columns", "t=stamp,vx=forward,vy=left,omega=yaw", "--time-unit", "ms"
    )
    assert result.exit_code == 0, result.output
    line = one_line_error(invoke("stats", path, "--columns", "vx"))
    assert "--columns 'vx' is not ROLE=COLUMN" in line
    line = one_line_error(invoke("stats", path, "--time-unit", "min"))
    assert "--time-unit must be one of s, ms, us, ns, got 'min'" in line
    line = one_line_error(invoke("replay", path, "--quiet", "--out", tmp_path / "o"))
    assert "no command columns (found: stamp, forward, left, yaw)" in line
    assert "or yours named with --columns (vx=...,vy=...,omega=...)" in line
