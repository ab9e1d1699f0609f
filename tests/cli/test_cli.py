"""The command line, through typer's CliRunner: exit codes, messages, files written."""

from __future__ import annotations

import json
import shutil
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from typer.testing import CliRunner

from wmr_limit.run import OUTPUT_FILES
from wmr_limit_cli.app import app

ROOT = Path(__file__).resolve().parents[2]
SAMPLES = ROOT / "sample_logs"
runner = CliRunner()

COMMANDS = ("replay", "stats", "plot", "compare", "info", "robot", "sample")


def invoke(*args: str | Path):  # type: ignore[no-untyped-def]
    return runner.invoke(app, [str(a) for a in args], catch_exceptions=False)


def one_line_error(result) -> str:  # type: ignore[no-untyped-def]
    """The error output must be one line, start with our prefix, and carry no traceback."""
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert lines, result.output
    assert lines[-1].startswith("wmr-limit: error: "), result.stderr
    assert "Traceback" not in result.output
    return lines[-1]


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("runs") / "fig9.wmr"
    result = invoke("replay", SAMPLES / "fig9.mcap", "--out", out, "--quiet")
    assert result.exit_code == 0, result.output
    return out


def test_version() -> None:
    result = invoke("--version")
    assert result.exit_code == 0
    assert result.stdout.startswith("wmr-limit 0.")


@pytest.mark.parametrize("command", COMMANDS)
def test_every_command_has_help_with_an_example(command: str) -> None:
    result = invoke(command, "--help")
    assert result.exit_code == 0
    assert "Example" in result.stdout
    assert len(result.stdout) > 200


def test_root_help_lists_every_command() -> None:
    result = invoke("--help")
    assert result.exit_code == 0
    for command in COMMANDS:
        assert command in result.stdout


def test_replay_writes_the_run_folder(run_dir: Path) -> None:
    for name in OUTPUT_FILES:
        assert (run_dir / name).is_file(), name
    stats = json.loads((run_dir / "stats.json").read_text())
    assert stats["violations"]["limited"] == 0
    info = json.loads((run_dir / "run.json").read_text())
    assert info["status"] == "complete"
    assert len(info["input"]["sha256"]) == 64
    header = (run_dir / "trace.csv").read_text().splitlines()[0].split(",")
    assert header[:10] == [
        "t",
        "vx_des",
        "vy_des",
        "omega_des",
        "vx_opt",
        "vy_opt",
        "omega_opt",
        "feasible",
        "modified",
        "case",
    ]
    for column in (
        "steer_des_fl",
        "steer_lo_rr",
        "steer_accel_unl_fr",
        "x_unl",
        "slip_unl",
        "limiter_us",
    ):
        assert column in header


def test_replay_prints_a_summary(tmp_path: Path) -> None:
    result = invoke("replay", SAMPLES / "fig9.csv", "--out", tmp_path / "out")
    assert result.exit_code == 0, result.output
    assert "violating ticks" in result.stdout
    assert "wrote" in result.stdout


def test_replay_refuses_a_non_empty_folder_without_force(run_dir: Path, tmp_path: Path) -> None:
    copy = tmp_path / "copy"
    shutil.copytree(run_dir, copy)
    result = invoke("replay", SAMPLES / "fig9.mcap", "--out", copy, "--quiet")
    assert result.exit_code == 2
    assert "--force" in one_line_error(result)
    result = invoke("replay", SAMPLES / "fig9.mcap", "--out", copy, "--quiet", "--force")
    assert result.exit_code == 0, result.output


def test_replay_missing_file_is_exit_2_with_one_line(tmp_path: Path) -> None:
    result = invoke("replay", tmp_path / "nope.mcap")
    assert result.exit_code == 2
    assert "nope.mcap" in one_line_error(result)


def test_replay_bad_option_values_are_exit_2() -> None:
    # A choice outside the Enum is typer's usage error: it names the option, the value and
    # the choices.
    result = invoke("replay", SAMPLES / "fig9.mcap", "--state", "magic")
    assert result.exit_code == 2
    assert "'--state'" in result.stderr and "'magic'" in result.stderr, result.stderr
    assert "'sim', 'log'" in result.stderr
    assert "Traceback" not in result.output
    # The library's errors name the option by its own name; the CLI says the flag.
    result = invoke("replay", SAMPLES / "fig9.mcap", "--period", "-1")
    assert result.exit_code == 2
    assert "--period must be between 1e-06 and 10 s, got -1.0" in one_line_error(result)
    result = invoke("replay", SAMPLES / "fig9.mcap", "--timeout", "0")
    assert result.exit_code == 2
    assert "--timeout must be a positive number of seconds" in one_line_error(result)


def test_replay_gives_same_named_logs_their_own_folders(tmp_path: Path) -> None:
    """(Issue 11: two logs named alike were refused; now each gets a folder named by its
    folder.)"""
    other = tmp_path / "other"
    other.mkdir()
    shutil.copyfile(SAMPLES / "fig9.csv", other / "fig9.csv")
    result = invoke("replay", SAMPLES / "fig9.csv", other / "fig9.csv", "--out", tmp_path / "o")
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in (tmp_path / "o").iterdir()) == [
        "other_fig9.csv.wmr",
        "sample_logs_fig9.csv.wmr",
    ]


def test_replay_several_logs_in_parallel_keep_input_order(tmp_path: Path) -> None:
    result = invoke(
        "replay", SAMPLES / "fig9.csv", SAMPLES / "fig9_ros2.mcap", "--out", tmp_path, "--jobs", "2"
    )
    assert result.exit_code == 0, result.output
    first = result.stdout.index("fig9.csv")
    second = result.stdout.index("fig9_ros2.mcap")
    assert first < second
    assert (tmp_path / "fig9.wmr" / "run.json").is_file()
    assert (tmp_path / "fig9_ros2.wmr" / "run.json").is_file()


def test_replay_a_folder_of_logs(tmp_path: Path) -> None:
    result = invoke("replay", SAMPLES, "--out", tmp_path, "--quiet", "--jobs", "1")
    assert result.exit_code == 0, result.output
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == ["fig9.csv.wmr", "fig9.mcap.wmr", "fig9_ros2.wmr"]


def test_replay_ros2_answers_in_ros2(tmp_path: Path) -> None:
    result = invoke("replay", SAMPLES / "fig9_ros2.mcap", "--out", tmp_path / "r", "--quiet")
    assert result.exit_code == 0, result.output
    info = json.loads((tmp_path / "r" / "run.json").read_text())
    assert info["command_type"].startswith("geometry_msgs/msg/Twist")


def test_stats_of_a_run_passes_the_default_gate(run_dir: Path) -> None:
    result = invoke("stats", run_dir)
    assert result.exit_code == 0, result.output
    assert "ok" in result.stdout


def test_stats_threshold_failure_is_exit_1_and_says_which(run_dir: Path) -> None:
    result = invoke("stats", run_dir, "--max-path-deviation", "0.001")
    assert result.exit_code == 1
    assert "path deviation (m)" in result.stderr
    assert "> 0.001 (--max-path-deviation)" in result.stderr


def test_stats_of_a_log_replays_in_memory() -> None:
    result = invoke("stats", SAMPLES / "fig9.csv", "--json")
    assert result.exit_code == 0, result.output
    document = json.loads(result.stdout)
    (stats,) = document.values()
    assert stats["violations"]["limited"] == 0


def test_stats_markdown_and_junit(run_dir: Path, tmp_path: Path) -> None:
    junit = tmp_path / "stats.xml"
    result = invoke(
        "stats",
        run_dir,
        SAMPLES / "fig9.csv",
        "--markdown",
        "--junit",
        junit,
        "--max-infeasible-fraction",
        "0.01",
    )
    assert result.exit_code == 1
    assert result.stdout.startswith("| log |")
    root = ET.fromstring(junit.read_text())
    assert root.attrib["tests"] == "2" and root.attrib["failures"] == "2"


def test_stats_input_error_is_exit_2_and_junit_error(tmp_path: Path, run_dir: Path) -> None:
    bad = tmp_path / "bad.csv"
    bad.write_text("this is not a log\n")
    junit = tmp_path / "j.xml"
    result = invoke("stats", run_dir, bad, "--junit", junit)
    assert result.exit_code == 2
    assert "bad.csv" in one_line_error(result)
    root = ET.fromstring(junit.read_text())
    assert root.attrib["errors"] == "1"


def test_stats_refuses_an_incomplete_run(run_dir: Path, tmp_path: Path) -> None:
    broken = tmp_path / "broken"
    shutil.copytree(run_dir, broken)
    (broken / "run.json").unlink()
    result = invoke("stats", broken)
    assert result.exit_code == 2
    assert "run.json" in one_line_error(result)


def test_json_and_markdown_together_is_a_usage_error(run_dir: Path) -> None:
    result = invoke("stats", run_dir, "--json", "--markdown")
    assert result.exit_code == 2


def test_plot_fig9_and_region(run_dir: Path, tmp_path: Path) -> None:
    target = tmp_path / "fig.png"
    result = invoke("plot", run_dir, "-o", target)
    assert result.exit_code == 0, result.output
    assert target.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    region = tmp_path / "region.svg"
    result = invoke("plot", run_dir, "--region", "10.5", "-o", region)
    assert result.exit_code == 0, result.output
    assert region.read_text().lstrip().startswith("<?xml")


def test_plot_of_a_log_and_bad_suffix(tmp_path: Path) -> None:
    result = invoke("plot", SAMPLES / "fig9.csv", "-o", tmp_path / "f.pdf")
    assert result.exit_code == 0, result.output
    assert (tmp_path / "f.pdf").read_bytes()[:4] == b"%PDF"
    result = invoke("plot", SAMPLES / "fig9.csv", "-o", tmp_path / "f.txt")
    assert result.exit_code == 2
    assert ".txt" in one_line_error(result)
    assert not any(p.name.startswith(".f.txt") for p in tmp_path.iterdir())


def test_plot_region_outside_the_run(run_dir: Path, tmp_path: Path) -> None:
    result = invoke("plot", run_dir, "--region", "1000", "-o", tmp_path / "r.png")
    assert result.exit_code == 2
    assert "outside the run" in one_line_error(result)


@pytest.mark.parametrize("name", ["fig9.mcap", "fig9_ros2.mcap", "fig9.csv"])
def test_info_describes_the_samples(name: str) -> None:
    result = invoke("info", SAMPLES / name)
    assert result.exit_code == 0, result.output
    assert "format" in result.stdout
    assert "commands" in result.stdout


def test_robot_prints_loadable_toml(tmp_path: Path) -> None:
    result = invoke("robot")
    assert result.exit_code == 0
    path = tmp_path / "r.toml"
    path.write_text(result.stdout)
    again = invoke("robot", "--robot", path)
    assert again.exit_code == 0
    assert again.stdout == result.stdout


def test_robot_bad_file_is_exit_2(tmp_path: Path) -> None:
    path = tmp_path / "r.toml"
    path.write_text("period = 0\n")
    result = invoke("robot", "--robot", path)
    assert result.exit_code == 2
    assert str(path) in one_line_error(result)


def test_sample_reproduces_the_committed_files(tmp_path: Path) -> None:
    result = invoke("sample", "--out", tmp_path)
    assert result.exit_code == 0, result.output
    for name in ("fig9.mcap", "fig9_ros2.mcap", "fig9.csv"):
        assert (tmp_path / name).read_bytes() == (SAMPLES / name).read_bytes(), name
        assert (SAMPLES / name).stat().st_size < 1_000_000


def test_compare_prints_one_row_per_method_and_draws(tmp_path: Path) -> None:
    target = tmp_path / "cmp.png"
    result = invoke(
        "compare", SAMPLES / "fig9.csv", "--methods", "paper,setpoint,none", "-o", target
    )
    assert result.exit_code == 0, result.output
    lines = result.stdout.splitlines()
    rows = {line.split()[1]: line.split() for line in lines[1:4]}
    assert set(rows) == {"paper", "setpoint", "none"}
    assert rows["paper"][2] == "0"  # no limited violations
    assert int(rows["none"][2]) > 0  # passing the desired through breaks the limits
    assert target.read_bytes()[:4] == b"\x89PNG"


def test_compare_json_and_unknown_method() -> None:
    result = invoke("compare", SAMPLES / "fig9.csv", "--methods", "paper,per-wheel", "--json")
    assert result.exit_code == 0, result.output
    (per_log,) = json.loads(result.stdout).values()
    assert set(per_log) == {"paper", "per-wheel"}
    assert per_log["per-wheel"]["slip_rms"]["limited"] > per_log["paper"]["slip_rms"]["limited"]
    result = invoke("compare", SAMPLES / "fig9.csv", "--methods", "paper,magic")
    assert result.exit_code == 2
    assert "magic" in one_line_error(result)


def test_replay_and_stats_take_a_method(tmp_path: Path) -> None:
    result = invoke("stats", SAMPLES / "fig9.csv", "--method", "none", "--json")
    assert result.exit_code == 1  # the default gate: no limited violations
    assert "limited violations" in result.stderr
    result = invoke(
        "replay", SAMPLES / "fig9.csv", "--method", "setpoint", "--out", tmp_path / "s", "-q"
    )
    assert result.exit_code == 0, result.output
    assert json.loads((tmp_path / "s" / "stats.json").read_text())["method"] == "setpoint"


def test_replay_stats_compare_and_plot_take_the_pilot(tmp_path: Path) -> None:
    result = invoke("replay", SAMPLES / "fig9.csv", "--pilot", "none", "--out", tmp_path / "o")
    assert result.exit_code == 0, result.output
    assert "pilot none" in result.stdout.splitlines()[0]
    info = json.loads((tmp_path / "o" / "run.json").read_text())
    assert info["options"]["pilot"] == "none"
    header = (tmp_path / "o" / "trace.csv").read_text().splitlines()[0].split(",")
    assert "vx_pilot" not in header
    piloted = invoke("stats", SAMPLES / "fig9.csv", "--json")
    open_loop = invoke("stats", SAMPLES / "fig9.csv", "--json", "--pilot", "none")
    assert piloted.exit_code == open_loop.exit_code == 0
    deviation = {
        name: json.loads(r.stdout)[str(SAMPLES / "fig9.csv")]["path_deviation_max_m"]["limited"]
        for name, r in (("track", piloted), ("none", open_loop))
    }
    assert deviation["track"] < deviation["none"]
    result = invoke("compare", SAMPLES / "fig9.csv", "--methods", "paper", "--pilot", "none")
    assert result.exit_code == 0 and "0.378" in result.stdout, result.output
    result = invoke("plot", SAMPLES / "fig9.csv", "--pilot", "none", "-o", tmp_path / "p.png")
    assert result.exit_code == 0, result.output


def test_pilot_gains_on_the_command_line(tmp_path: Path) -> None:
    result = invoke(
        "replay", SAMPLES / "fig9.csv", "--pilot-kx", "1.5", "--pilot-kyaw", "0",
        "--out", tmp_path / "g", "-q",
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    robot = (tmp_path / "g" / "run.json").read_text()
    assert "kx = 1.5" in json.loads(robot)["robot"] and "kyaw = 0.0" in json.loads(robot)["robot"]
    result = invoke("replay", SAMPLES / "fig9.csv", "--pilot-ky", "-1")
    assert result.exit_code == 2
    line = one_line_error(result)
    assert "--pilot-ky must be a finite gain >= 0 in 1/s, got -1.0" in line
    result = invoke("stats", SAMPLES / "fig9.csv", "--pilot-kx", "50")
    assert result.exit_code == 2
    assert "--pilot-kx gain 50.0 1/s times the control period 0.05 s" in one_line_error(result)
    assert "use at most 20 1/s" in one_line_error(result)


def test_log_mode_on_the_sample_passes_the_default_gate() -> None:
    """0.1 said '18 desired -> 34 limited' here and failed its own gate."""
    result = invoke("stats", SAMPLES / "fig9.mcap", "--state", "log", "--json")
    assert result.exit_code == 0, result.output
    stats = json.loads(result.stdout)[str(SAMPLES / "fig9.mcap")]
    assert stats["violation_basis"] == "measured_window"
    assert stats["violations"]["desired"] > 0 == stats["violations"]["limited"]


def test_robot_prints_the_pilot_table() -> None:
    result = invoke("robot")
    assert "\n[pilot]" in result.stdout
    for key in ("kx = 4.0", "ky = 4.0", "kyaw = 4.0", "max_correction = 1.0"):
        assert key in result.stdout
