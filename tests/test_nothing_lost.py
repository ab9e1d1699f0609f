"""Nothing lost: inputs untouched, and an interrupted replay leaves no output behind."""

from __future__ import annotations

import contextlib
import hashlib
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

import wmr_limit.run as run_module
from wmr_limit.batch import prepare_out_dir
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


def signal_when(args: list[str], ready: Callable[[], bool], signum: int) -> tuple[int, bool]:
    """Start ``args``, send ``signum`` as soon as ``ready()`` holds; the exit code, and
    whether the signal was sent (False: the process ended first).

    Signalling on an observed state rather than after a fraction of a timed run keeps the
    test deterministic on a loaded machine: a signal sent after a fixed delay may land
    before the handler is installed or after the outputs are complete.
    """
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    process = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env)
    try:
        deadline = time.monotonic() + 120
        while process.poll() is None and not ready():
            assert time.monotonic() < deadline, "the replay never reached the state to signal"
            time.sleep(0.01)
        sent = process.poll() is None
        if sent:
            process.send_signal(signum)
        _, err = process.communicate(timeout=120)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    assert b"Traceback" not in err, err.decode()
    return process.returncode, sent


def staged_files(out: Path) -> list[Path]:
    files = []
    for stage in out.glob(f"{STAGING_PREFIX}*"):
        with contextlib.suppress(FileNotFoundError):  # removed between glob and iterdir
            files += list(stage.iterdir())
    return files


def file_names(folder: Path) -> set[str]:
    return {p.name for p in folder.iterdir()}


def assert_no_output(out: Path) -> None:
    if not out.exists():
        return
    names = file_names(out)
    assert not names & set(OUTPUT_FILES), names
    assert not any(n.startswith(STAGING_PREFIX) for n in names), names


def assert_complete_run(out: Path) -> None:
    names = file_names(out)
    assert names == set(OUTPUT_FILES), names
    assert load_run(out).stats["ticks"] > 0


@pytest.mark.slow
@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_interrupted_replay_leaves_nothing(long_log: Path, tmp_path: Path, signum: int) -> None:
    before = sha(long_log)
    # While replaying: the output folder exists (checked and created, after the handler is
    # installed), nothing is staged yet.
    out = tmp_path / "replaying"
    code, sent = signal_when(command(long_log, out), out.exists, signum)
    assert sent, "the replay ended before its output folder appeared"
    assert code == 130, code
    assert_no_output(out)
    # While writing: the first file is staged.  The rest (trace.csv above all) takes seconds,
    # so the signal lands before the renames; were the writing to win the race, the signal
    # is held back during the renames and the folder holds the whole run.
    out = tmp_path / "writing"
    code, sent = signal_when(command(long_log, out), lambda: bool(staged_files(out)), signum)
    assert sent, "the replay ended without staging its files"
    assert code == 130, code
    if file_names(out) & set(OUTPUT_FILES):
        assert_complete_run(out)
    else:
        assert_no_output(out)
    again = subprocess.run(command(long_log, out, "--force"), capture_output=True, check=False)
    assert again.returncode == 0, again.stderr.decode()
    assert_complete_run(out)
    assert sha(long_log) == before


@pytest.mark.slow
@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_interrupted_parallel_replay_stops_every_worker(
    long_log: Path, tmp_path: Path, signum: int
) -> None:
    """With several logs (parallel by default), an interrupt must end the runs already
    going too, not wait for them to complete, and leave none of their outputs."""
    second = long_log.with_name("long2.csv")
    if not second.exists():
        shutil.copyfile(long_log, second)
    out = tmp_path / "runs"
    args = command(long_log, out, "--jobs", "2")
    args.insert(args.index(str(long_log)) + 1, str(second))
    folders = (out / "long.wmr", out / "long2.wmr")
    code, sent = signal_when(args, lambda: all(f.exists() for f in folders), signum)
    assert sent, "the replays ended before both output folders appeared"
    assert code == 130, code
    for folder in folders:
        assert_no_output(folder)


def test_force_clears_what_a_killed_run_left(tmp_path: Path) -> None:
    """A run killed outright (SIGKILL, power loss) leaves its staging folder: the next run
    refuses the folder, and with ``--force`` clears it and writes the run."""
    from typer.testing import CliRunner

    from wmr_limit_cli.app import app

    log = Path(__file__).resolve().parents[1] / "sample_logs" / "fig9.csv"
    out = tmp_path / "out"
    stale = out / f"{STAGING_PREFIX}killed"
    stale.mkdir(parents=True)
    (stale / "trace.csv").write_text("t\n0.0\n")
    refused = CliRunner().invoke(app, ["replay", str(log), "--out", str(out), "-q"])
    assert refused.exit_code == 2, refused.output
    assert "--force" in refused.stderr
    forced = CliRunner().invoke(app, ["replay", str(log), "--out", str(out), "-q", "--force"])
    assert forced.exit_code == 0, forced.output
    assert_complete_run(out)


def test_force_removes_run_json_first(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Stopped half-way through clearing an earlier run, the folder must not pass for one."""
    for name in OUTPUT_FILES:
        (tmp_path / name).write_text(name)
    removed: list[str] = []
    real_unlink = Path.unlink

    def recording_unlink(self: Path, missing_ok: bool = False) -> None:
        removed.append(self.name)
        real_unlink(self, missing_ok=missing_ok)

    monkeypatch.setattr(Path, "unlink", recording_unlink)
    prepare_out_dir(tmp_path, [], force=True)
    assert removed[0] == "run.json", removed
    assert not file_names(tmp_path) & set(OUTPUT_FILES)


def test_publishing_is_all_or_none(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """An error among the renames takes back the files already moved."""
    stage = tmp_path / f"{STAGING_PREFIX}x"
    stage.mkdir()
    for name in OUTPUT_FILES:
        (stage / name).write_text(name)
    real_replace = Path.replace

    def failing_replace(self: Path, target: Path) -> Path:
        if self.name == "stats.json":
            raise OSError(28, "No space left on device")
        return real_replace(self, target)

    monkeypatch.setattr(Path, "replace", failing_replace)
    with pytest.raises(OSError, match="No space"):
        run_module._publish(stage, tmp_path)
    assert not file_names(tmp_path) & set(OUTPUT_FILES)


@pytest.fixture
def sigterm_received() -> Iterator[list[int]]:
    """A SIGTERM handler for the test that records what it receives; the old one after."""
    received: list[int] = []
    previous = signal.signal(signal.SIGTERM, lambda signum, frame: received.append(signum))
    try:
        yield received
    finally:
        signal.signal(signal.SIGTERM, previous)


def send_self(signum: int) -> None:
    os.kill(os.getpid(), signum)
    time.sleep(0.01)  # let the handler run


def test_signals_are_held_back_while_publishing(sigterm_received: list[int]) -> None:
    with run_module._signals_deferred():
        send_self(signal.SIGTERM)
        assert sigterm_received == []
    assert sigterm_received == [signal.SIGTERM]


def test_every_held_signal_is_delivered_even_when_a_handler_raises(
    sigterm_received: list[int],
) -> None:
    with pytest.raises(KeyboardInterrupt), run_module._signals_deferred():
        os.kill(os.getpid(), signal.SIGINT)  # Python's default: KeyboardInterrupt
        send_self(signal.SIGTERM)
    assert sigterm_received == [signal.SIGTERM]
    # Both handlers are back.
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    send_self(signal.SIGTERM)
    assert sigterm_received == [signal.SIGTERM, signal.SIGTERM]


def test_an_ignored_signal_stays_ignored(sigterm_received: list[int]) -> None:
    signal.signal(signal.SIGTERM, signal.SIG_IGN)  # the fixture restores its own after
    with run_module._signals_deferred():
        send_self(signal.SIGTERM)
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_IGN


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
