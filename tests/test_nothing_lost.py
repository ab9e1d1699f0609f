"""Nothing lost: inputs untouched, and an interrupted replay leaves no output behind."""

from __future__ import annotations

import hashlib
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from wmr_limit.io.base import CommandSample, WheelSample
from wmr_limit.robot import Robot, paper_robot
from wmr_limit.run import OUTPUT_FILES, STAGING_PREFIX, load_run
from wmr_limit.samples import DURATION, fig9_log


def robot_100hz() -> Robot:
    base = paper_robot()
    return Robot(name=base.name, period=0.01, wheels=base.wheels)


@pytest.fixture(scope="module")
def long_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """About 70 000 ticks at 100 Hz: a replay of several seconds."""
    from wmr_limit.io.writers import write_log_csv

    robot = robot_100hz()
    commands, states = fig9_log(robot)
    all_c: list[CommandSample] = []
    all_s: list[WheelSample] = []
    for r in range(24):
        all_c += [c._replace(t=round(c.t + r * DURATION, 9)) for c in commands]
        all_s += [s._replace(t=round(s.t + r * DURATION, 9)) for s in states]
    path = tmp_path_factory.mktemp("long") / "long.csv"
    write_log_csv(path, robot, all_c, all_s)
    wheels = "".join(
        f'[[wheels]]\nname = "{w.name}"\nposition = [{w.position[0]}, {w.position[1]}]\n'
        "radius = 0.1\n"
        for w in robot.wheels
    )
    limits = "[limits]\nsteer_rate = 1.5707963267948966\nsteer_accel = 15.707963267948966\n"
    (path.parent / "robot.toml").write_text("period = 0.01\n" + limits + wheels)
    return path


def sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def command(log: Path, out: Path, *extra: str) -> list[str]:
    return [
        sys.executable,
        "-m",
        "wmr_limit_cli.app",
        "replay",
        str(log),
        "--robot",
        str(log.parent / "robot.toml"),
        "--out",
        str(out),
        "--quiet",
        *extra,
    ]


def signal_when(args: list[str], ready: Callable[[], bool], signum: int) -> int:
    """Start ``args``, send ``signum`` as soon as ``ready()`` holds, return the exit code.

    Signalling on an observed state rather than after a fraction of a timed run keeps the
    test deterministic on a loaded machine: a signal sent after a fixed delay may land
    before the handler is installed or after the outputs are complete.
    """
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    process = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env)
    deadline = time.monotonic() + 120
    while process.poll() is None and not ready():
        assert time.monotonic() < deadline, "the replay never reached the state to signal in"
        time.sleep(0.001)
    if process.poll() is None:
        process.send_signal(signum)
    _, err = process.communicate(timeout=120)
    assert b"Traceback" not in err, err.decode()
    return process.returncode


def staged_files(out: Path) -> list[Path]:
    return [f for stage in out.glob(f"{STAGING_PREFIX}*") for f in stage.iterdir()]


def assert_no_output(out: Path) -> None:
    if not out.exists():
        return
    names = {p.name for p in out.iterdir()}
    assert not names & set(OUTPUT_FILES), names
    assert not any(n.startswith(STAGING_PREFIX) for n in names), names


def assert_complete_run(out: Path) -> None:
    names = {p.name for p in out.iterdir()}
    assert names == set(OUTPUT_FILES), names
    assert load_run(out).stats["ticks"] > 0


@pytest.mark.slow
@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_interrupted_replay_leaves_nothing_and_force_recovers(
    long_log: Path, tmp_path: Path, signum: int
) -> None:
    before = sha(long_log)
    # While replaying: the output folder exists (checked and created), nothing is staged yet.
    out = tmp_path / "replaying"
    code = signal_when(command(long_log, out), out.exists, signum)
    assert code == 130, code
    assert_no_output(out)
    # While writing: the first file is staged.  The rest (trace.csv above all) takes long
    # enough that the signal lands before the rename, but should the writing win the race,
    # the folder must hold the whole run and nothing else.
    out = tmp_path / "writing"
    code = signal_when(command(long_log, out), lambda: bool(staged_files(out)), signum)
    if code == 130:
        assert_no_output(out)
    else:
        assert_complete_run(out)
    for out in (tmp_path / "replaying", tmp_path / "writing"):
        again = subprocess.run(command(long_log, out, "--force"), capture_output=True, check=False)
        assert again.returncode == 0, again.stderr.decode()
        assert_complete_run(out)
    assert sha(long_log) == before


def test_replay_never_modifies_its_input(tmp_path: Path) -> None:
    samples = Path(__file__).resolve().parents[1] / "sample_logs"
    from typer.testing import CliRunner

    from wmr_limit_cli.app import app

    for name in ("fig9.mcap", "fig9_ros2.mcap", "fig9.csv"):
        before = sha(samples / name)
        result = CliRunner().invoke(
            app, ["replay", str(samples / name), "--out", str(tmp_path / name), "-q"]
        )
        assert result.exit_code == 0, result.output
        assert sha(samples / name) == before


def test_output_may_not_overwrite_the_input(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from wmr_limit_cli.app import app

    samples = Path(__file__).resolve().parents[1] / "sample_logs"
    log = tmp_path / "commands.csv"
    log.write_bytes((samples / "fig9.csv").read_bytes())
    before = sha(log)
    result = CliRunner().invoke(app, ["replay", str(log), "--out", str(tmp_path), "--force", "-q"])
    assert result.exit_code == 2
    assert "overwrite the input" in result.stderr
    assert sha(log) == before
