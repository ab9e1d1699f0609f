"""Nothing lost: inputs untouched, and an interrupted replay leaves no output behind."""

from __future__ import annotations

import contextlib
import errno
import hashlib
import os
import shutil
import signal
import stat
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

import wmr_limit.io.atomic as atomic
import wmr_limit.run as run_module
from wmr_limit.errors import WmrLimitError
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
    if out.exists() and file_names(out) & set(OUTPUT_FILES):
        assert_complete_run(out)
    else:
        assert_no_output(out)  # (the run made the folder: the interrupted run removed it)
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
    (stale / run_module.STAGING_MARKER).write_text("")  # as every staging folder of the tool's has
    (stale / "trace.csv").write_text("t\n0.0\n")
    refused = CliRunner().invoke(app, ["replay", str(log), "--out", str(out), "-q"])
    assert refused.exit_code == 2, refused.output
    assert "--force" in refused.stderr
    forced = CliRunner().invoke(app, ["replay", str(log), "--out", str(out), "-q", "--force"])
    assert forced.exit_code == 0, forced.output
    assert_complete_run(out)


def test_replacing_a_run_puts_run_json_aside_first(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Stopped half-way through swapping runs, the folder must not pass for one: the earlier
    run's run.json is the first file moved aside, the new run's the last moved in."""
    stage = tmp_path / f"{STAGING_PREFIX}new"
    stage.mkdir()
    for name in OUTPUT_FILES:
        (tmp_path / name).write_text(f"old {name}")
        (stage / name).write_text(f"new {name}")
    (tmp_path / "commands.wpilog").write_text("old, of a .wpilog input")  # not in the new run
    moves: list[tuple[str, str]] = []
    real_replace = Path.replace

    def recording_replace(self: Path, target: Path) -> Path:
        moves.append((self.parent.name, self.name))
        return real_replace(self, target)

    monkeypatch.setattr(Path, "replace", recording_replace)
    run_module._publish(stage, tmp_path)
    assert moves[0] == (tmp_path.name, "run.json"), moves
    assert moves[-1] == (stage.name, "run.json"), moves
    assert {(tmp_path / name).read_text() for name in OUTPUT_FILES} == {
        f"new {name}" for name in OUTPUT_FILES
    }
    # The aside folder is gone, and with it the earlier run's commands.wpilog: runs never mix.
    assert file_names(tmp_path) == {*OUTPUT_FILES, stage.name}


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


class _Stopped(BaseException):
    """As a Dask task's cancel: an exception that can land at any bytecode."""


@pytest.mark.parametrize(
    ("earlier", "after"),
    [(False, n) for n in range(len(OUTPUT_FILES))]
    + [(True, n) for n in range(2 * len(OUTPUT_FILES))],
    ids=lambda value: {False: "fresh", True: "replacing"}.get(value, str(value)),
)
def test_a_stop_just_after_any_rename_is_undone(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, after: int, earlier: bool
) -> None:
    """Stopped right after the n-th rename, before the code that counts it: the folder holds
    the earlier run, whole, or nothing; never the new run.json alone."""
    stage = tmp_path / f"{STAGING_PREFIX}new"
    stage.mkdir()
    for name in OUTPUT_FILES:
        (stage / name).write_text(f"new {name}")
        if earlier:
            (tmp_path / name).write_text(f"old {name}")
    done: list[Path] = []
    real_replace = Path.replace

    def replace_then_stop(self: Path, target: Path) -> Path:
        moved = real_replace(self, target)
        done.append(target)
        if len(done) == after + 1:
            raise _Stopped
        return moved

    monkeypatch.setattr(Path, "replace", replace_then_stop)
    with pytest.raises(_Stopped):
        run_module._publish(stage, tmp_path)
    monkeypatch.undo()
    present = file_names(tmp_path) & set(OUTPUT_FILES)
    if earlier:
        assert {(tmp_path / n).read_text() for n in present} == {f"old {n}" for n in OUTPUT_FILES}
    else:
        assert present == set(), present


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
    with atomic.signals_deferred():
        send_self(signal.SIGTERM)
        assert sigterm_received == []
    assert sigterm_received == [signal.SIGTERM]


def test_every_held_signal_is_delivered_even_when_a_handler_raises(
    sigterm_received: list[int],
) -> None:
    with pytest.raises(KeyboardInterrupt), atomic.signals_deferred():
        os.kill(os.getpid(), signal.SIGINT)  # Python's default: KeyboardInterrupt
        send_self(signal.SIGTERM)
    assert sigterm_received == [signal.SIGTERM]
    # Both handlers are back.
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    send_self(signal.SIGTERM)
    assert sigterm_received == [signal.SIGTERM, signal.SIGTERM]


def test_an_ignored_signal_stays_ignored(sigterm_received: list[int]) -> None:
    signal.signal(signal.SIGTERM, signal.SIG_IGN)  # the fixture restores its own after
    with atomic.signals_deferred():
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


# -- issue 11: outputs never replace an input or what the tool does not own ---------------------

SAMPLES = Path(__file__).resolve().parents[1] / "sample_logs"


def cli(*args: str | Path, env: dict[str, str] | None = None):  # type: ignore[no-untyped-def]
    from typer.testing import CliRunner

    from wmr_limit_cli.app import app

    return CliRunner(env=env).invoke(app, [str(a) for a in args], catch_exceptions=False)


def error_line(result) -> str:  # type: ignore[no-untyped-def]
    """The only stderr line, which must be the tool's error (no traceback, nothing else)."""
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("wmr-limit: error: "), result.stderr
    return lines[0]


def folder_sums(folder: Path) -> dict[str, str]:
    return {p.name: sha(p) for p in sorted(folder.iterdir()) if p.is_file()}


def log_copy(folder: Path, name: str = "fig9.csv", source: str = "fig9.csv") -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(SAMPLES / source, folder / name)
    return folder / name


@pytest.fixture(scope="module")
def a_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A complete run folder of the CSV sample (copy it before changing it)."""
    out = tmp_path_factory.mktemp("a_run") / "fig9.wmr"
    result = cli("replay", SAMPLES / "fig9.csv", "--out", out, "-q")
    assert result.exit_code == 0, result.output
    return out


def run_copy(a_run: Path, target: Path) -> Path:
    shutil.copytree(a_run, target)
    return target


def test_junit_and_images_may_not_overwrite_an_input(tmp_path: Path, a_run: Path) -> None:
    """Row 1: `stats LOG --junit LOG`, `--junit RUN/run.json`, `plot x.png -o x.png`."""
    log = log_copy(tmp_path)
    run = run_copy(a_run, tmp_path / "run")
    image_named_log = log_copy(tmp_path, "x.png")
    link = tmp_path / "link.xml"
    link.symlink_to(log)
    cases = [
        (["stats", log, "--junit", log], log),
        (["stats", log, "--junit", link], log),  # through a symbolic link
        (["stats", run, "--junit", run / "run.json"], run / "run.json"),
        (
            ["stats", run, "--junit", tmp_path / "run" / ".." / "run" / "stats.json"],
            run / "stats.json",
        ),
        (["plot", image_named_log, "-o", image_named_log], image_named_log),
        (["plot", run, "-o", run / "trace.csv"], run / "trace.csv"),
        (
            ["compare", image_named_log, "--methods", "paper", "-o", image_named_log],
            image_named_log,
        ),
    ]
    for args, victim in cases:
        before = sha(victim)
        result = cli(*args)
        assert result.exit_code == 2, (args, result.output)
        assert "input" in error_line(result), args
        assert sha(victim) == before, args
    assert link.is_symlink()


def test_replay_out_is_checked_against_every_input(tmp_path: Path) -> None:
    """Row 1: the run of one log may not overwrite another input, nor the robot file."""
    first = log_copy(tmp_path / "in", "first.csv")
    out = tmp_path / "runs"
    second = log_copy(out / "first.wmr", "commands.csv")  # what the first run would overwrite
    before = sha(second)
    result = cli("replay", first, second, "--out", out, "-q", "--jobs", "1", "--force")
    assert result.exit_code == 2, result.output
    assert "commands.csv" in result.stderr and "input" in result.stderr
    assert sha(second) == before
    robot = tmp_path / "solo" / "run.json"  # a robot file where the run would write run.json
    robot.parent.mkdir()
    robot.write_text(cli("robot").stdout)
    before = sha(robot)
    result = cli("replay", first, "--robot", robot, "--out", robot.parent, "--force", "-q")
    assert result.exit_code == 2, result.output
    assert "run.json" in error_line(result)
    assert sha(robot) == before


def device(tmp_path: Path, name: str, minor: int) -> Path:
    """A character device node of our own (1, minor: 3 null, 7 full), never the system's."""
    node = tmp_path / name
    try:
        os.mknod(node, 0o666 | stat.S_IFCHR, os.makedev(1, minor))
    except PermissionError:
        pytest.skip("making device nodes needs root")
    return node


def test_outputs_refuse_device_nodes_fifos_and_folders(tmp_path: Path, a_run: Path) -> None:
    """Row 2: `--junit /dev/null`, `/dev/full`, a symlink to /proc/self/fd/1, `plot -o`
    onto a device: each is refused with one line and stays what it was."""
    null = device(tmp_path, "null", 3)
    full = device(tmp_path, "full", 7)
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    fd_link = tmp_path / "stdout.xml"
    fd_link.symlink_to("/proc/self/fd/1")
    folder = tmp_path / "folder.xml"
    folder.mkdir()
    for target in (null, full, fifo, fd_link, folder):
        for args in (
            ["stats", a_run, "--junit", target],
            ["plot", a_run, "-o", target],
            ["compare", SAMPLES / "fig9.csv", "--methods", "paper", "-o", target],
        ):
            result = cli(*args)
            assert result.exit_code == 2, (args, result.output)
            line = error_line(result)
            assert "not a regular file" in line or "is a folder" in line, line
    assert stat.S_ISCHR(null.stat().st_mode) and stat.S_ISCHR(full.stat().st_mode)
    assert stat.S_ISFIFO(fifo.stat().st_mode)
    assert fd_link.is_symlink() and str(fd_link.readlink()) == "/proc/self/fd/1"
    assert folder.is_dir() and not any(folder.iterdir())


def test_dash_writes_to_standard_output(
    a_run: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """`-` is standard output: JUnit XML in place of the table, a figure as PNG bytes."""
    import xml.etree.ElementTree as ET

    monkeypatch.chdir(tmp_path)

    from typer.testing import CliRunner

    from wmr_limit_cli.app import app

    result = cli("stats", a_run, "--junit", "-")
    assert result.exit_code == 0, result.output
    assert ET.fromstring(result.stdout).tag in ("testsuite", "testsuites")
    assert not Path("-").exists()
    image = CliRunner().invoke(app, ["plot", str(a_run), "-o", "-"], catch_exceptions=False)
    assert image.exit_code == 0, image.output
    assert image.stdout_bytes.startswith(b"\x89PNG\r\n\x1a\n")
    assert not Path("-").exists()
    refused = cli("compare", SAMPLES / "fig9.csv", "--methods", "paper", "-o", "-")
    assert refused.exit_code == 2
    assert "standard output" in error_line(refused)
    for command in ("stats", "plot"):
        assert "- for standard output" in " ".join(cli(command, "--help").stdout.split())


# -- row 3: same-named logs ---------------------------------------------------------------------


@pytest.mark.parametrize("jobs", [None, "1", "2"])
def test_same_named_logs_get_distinct_run_folders(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, jobs: str | None
) -> None:
    """Row 3: `replay a/fig9.csv b/fig9.csv --out o` (and without --out): two runs."""
    first = log_copy(tmp_path / "a")
    second = log_copy(tmp_path / "b")
    lines = second.read_text().splitlines(keepends=True)
    second.write_text("".join(lines[: len(lines) // 2]))  # a shorter drive: runs differ
    extra = [] if jobs is None else ["--jobs", jobs]
    monkeypatch.chdir(tmp_path)
    for out in (["--out", str(tmp_path / "o")], []):
        result = cli("replay", first, second, *out, "-q", *extra)
        assert result.exit_code == 0, result.output
        base = tmp_path / "o" if out else tmp_path
        runs = sorted(p for p in base.iterdir() if p.name.endswith(".wmr"))
        assert len(runs) == 2, runs
        inputs = {load_run(r).info["input"]["path"] for r in runs}
        assert inputs == {str(first), str(second)}
        ticks = {load_run(r).stats["ticks"] for r in runs}
        assert len(ticks) == 2
        for r in runs:
            shutil.rmtree(r)


# -- rows 4 and 14: --force swaps only a complete run; a failed replay leaves nothing ----------


def test_failed_replay_with_force_keeps_the_old_run(tmp_path: Path, a_run: Path) -> None:
    """Row 4 (bad input): the old run is as it was, nothing added."""
    out = run_copy(a_run, tmp_path / "out")
    before = folder_sums(out)
    bad = tmp_path / "bad.csv"
    bad.write_text("t,vx,vy,omega\n0.0,1,0,0\n0.1,1,0\n")
    result = cli("replay", bad, "--out", out, "--force", "-q")
    assert result.exit_code == 2, result.output
    assert folder_sums(out) == before
    assert file_names(out) == set(OUTPUT_FILES)


def test_full_disk_during_force_keeps_the_old_run(
    tmp_path: Path, a_run: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Row 4 (disk full), by a write that fails half-way through the new run's files."""
    out = run_copy(a_run, tmp_path / "out")
    before = folder_sums(out)
    real = run_module._CsvRows.finish

    def full(self: run_module._CsvRows) -> None:  # trace.csv written, then the disk is full
        real(self)
        raise OSError(28, "No space left on device", "trace.csv")

    monkeypatch.setattr(run_module._CsvRows, "finish", full)
    result = cli("replay", SAMPLES / "fig9.mcap", "--out", out, "--force", "-q")
    assert result.exit_code == 2, result.output
    assert "No space left on device" in error_line(result)
    assert folder_sums(out) == before
    assert file_names(out) == set(OUTPUT_FILES)


def test_a_signal_right_after_publishing_leaves_no_staging_folder(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A SIGTERM (here: the interrupt it becomes) landing once the run is published, where a
    clean-up would next hold signals back, must not leave the staging folder beside the
    complete run (seen once in CI: `replay DIR | head -1`, a worker ended just then)."""
    import contextlib

    from wmr_limit.batch import LogRequest, replay_request
    from wmr_limit.replay import ReplayOptions
    from wmr_limit.robot import paper_robot

    log = SAMPLES / "fig9_ros2.mcap"
    reader, result, stats = replay_request(LogRequest(log, paper_robot(), ReplayOptions()))
    published: list[bool] = []
    real_publish, real_deferred = run_module._publish, run_module.signals_deferred

    def publish(stage: Path, out: Path) -> None:
        real_publish(stage, out)
        published.append(True)

    @contextlib.contextmanager
    def deferred() -> Iterator[None]:
        if published:  # the signal lands as the next block would hold it back
            raise KeyboardInterrupt
        with real_deferred():
            yield

    monkeypatch.setattr(run_module, "_publish", publish)
    monkeypatch.setattr(run_module, "signals_deferred", deferred)
    out = tmp_path / "out"
    out.mkdir()
    with contextlib.suppress(KeyboardInterrupt):
        run_module.write_run(out, log, reader, result, stats)
    assert published
    assert file_names(out) == set(OUTPUT_FILES)  # the run, and nothing beside it


def test_publishing_over_an_old_run_is_all_or_none(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """An error among the renames of a new run over an old one puts the old one back."""
    stage = tmp_path / f"{STAGING_PREFIX}x"
    stage.mkdir()
    for name in OUTPUT_FILES:
        (stage / name).write_text(f"new {name}")
        (tmp_path / name).write_text(f"old {name}")
    before = folder_sums(tmp_path)
    real_replace = Path.replace

    def failing_replace(self: Path, target: Path) -> Path:
        if self.parent == stage and self.name == "stats.json":
            raise OSError(28, "No space left on device")
        return real_replace(self, target)

    monkeypatch.setattr(Path, "replace", failing_replace)
    with pytest.raises((OSError, WmrLimitError), match="No space"):
        run_module._publish(stage, tmp_path)
    assert folder_sums(tmp_path) == before
    assert {p.name for p in tmp_path.iterdir()} == {*OUTPUT_FILES, stage.name}


@pytest.mark.slow
@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_interrupted_force_keeps_the_old_run(long_log: Path, tmp_path: Path, signum: int) -> None:
    """Row 4 (SIGTERM): --force over a complete run, interrupted while the new one is
    written: the old run is as it was."""
    out = tmp_path / "out"
    first = subprocess.run(command(long_log, out), capture_output=True, check=False)
    assert first.returncode == 0, first.stderr.decode()
    before = folder_sums(out)
    code, sent = signal_when(
        command(long_log, out, "--force", "--period", "0.02"),
        lambda: bool(staged_files(out)),
        signum,
    )
    assert sent, "the replay ended without staging its files"
    assert code == 130, code
    after = folder_sums(out)
    assert after == before or load_run(out).info["options"]["period"] == 0.02, after
    assert file_names(out) == set(OUTPUT_FILES)


def test_failed_replay_leaves_no_folder_it_created(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, lock_mode: str
) -> None:
    """Row 14: an input error leaves neither `<stem>.wmr/` nor the --out folders made,
    whichever way the run claimed them (with a lock file, the lock is removed before the
    folders: they were left behind, each holding it, by every failed or interrupted run)."""
    bad = tmp_path / "logs" / "bad.csv"
    bad.parent.mkdir()
    bad.write_text("t,vx,vy,omega\n")
    monkeypatch.chdir(tmp_path)
    result = cli("replay", bad, "-q")
    assert result.exit_code == 2, result.output
    assert not (tmp_path / "bad.wmr").exists()
    result = cli("replay", bad, "--out", tmp_path / "a" / "b" / "c", "-q")
    assert result.exit_code == 2, result.output
    assert not (tmp_path / "a").exists()
    existing = tmp_path / "existing"
    existing.mkdir()
    result = cli("replay", bad, "--out", existing, "-q")
    assert result.exit_code == 2
    assert existing.is_dir() and not list(existing.iterdir())  # not made by the run: stays
    good = log_copy(tmp_path / "logs", "good.csv")
    result = cli("replay", good, bad, "--out", tmp_path / "both", "-q", "--jobs", "1")
    assert result.exit_code == 2
    assert file_names(tmp_path / "both") == {"good.wmr"}


def interrupt_right_after(
    monkeypatch: pytest.MonkeyPatch, module: object, name: str, signum: int
) -> list[int]:
    """Patch ``module.name`` to send the process ``signum`` just as it returns (the first
    call only): a Ctrl-C or SIGTERM landing at that instruction; the calls made."""
    real = getattr(module, name)
    calls: list[int] = []

    def then_signalled(*args: object, **kwargs: object) -> object:
        made = real(*args, **kwargs)
        calls.append(1)
        if len(calls) == 1:
            signal.raise_signal(signum)  # handled before the caller sees `made`
        return made

    monkeypatch.setattr(module, name, then_signalled)
    return calls


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_an_interrupt_just_after_the_run_folder_is_made_removes_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, signum: int
) -> None:
    """The output folder and its parents, made by the claim, are gone again when the signal
    lands right after they are made and before the lock (the window a worker ended by a
    broken pipe's SIGTERM once hit: an empty run folder left behind)."""
    import wmr_limit.batch as batch
    from wmr_limit.batch import LogRequest, replay_to_folder
    from wmr_limit.replay import ReplayOptions

    log = log_copy(tmp_path / "logs")
    calls = interrupt_right_after(monkeypatch, batch, "make_folders", signum)
    out = tmp_path / "a" / "b" / "fig9.wmr"
    with batch.sigterm_as_interrupt(), pytest.raises(KeyboardInterrupt):
        replay_to_folder(LogRequest(log, paper_robot(), ReplayOptions()), out)
    assert calls == [1]
    assert not (tmp_path / "a").exists()


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_an_interrupt_just_after_the_staging_folder_is_made_removes_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, signum: int, a_run: Path
) -> None:
    """A staging folder made and not yet known to the clean-up is removed too, and an earlier
    run stays as it was."""
    import wmr_limit.batch as batch
    from wmr_limit.batch import LogRequest, replay_to_folder
    from wmr_limit.replay import ReplayOptions

    log = log_copy(tmp_path / "logs")
    out = tmp_path / "fig9.wmr"
    shutil.copytree(a_run, out)
    before = folder_sums(out)
    calls = interrupt_right_after(monkeypatch, run_module, "make_staging_folder", signum)
    request = LogRequest(log, paper_robot(), ReplayOptions())
    with batch.sigterm_as_interrupt(), pytest.raises(KeyboardInterrupt):
        replay_to_folder(request, out, force=True)
    assert calls == [1]
    assert folder_sums(out) == before
    assert file_names(out) == set(OUTPUT_FILES)


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_an_interrupt_just_after_an_atomic_writes_temporary_is_made_removes_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, signum: int
) -> None:
    """`--junit`, images, `stats.json`: the temporary beside the target is gone again, the
    target as it was."""
    import tempfile

    import wmr_limit.batch as batch

    target = tmp_path / "report.xml"
    target.write_text("old")
    calls = interrupt_right_after(monkeypatch, tempfile, "mkstemp", signum)
    with batch.sigterm_as_interrupt(), pytest.raises(KeyboardInterrupt):
        atomic.atomic_write_text(target, "new")
    assert calls == [1]
    assert file_names(tmp_path) == {"report.xml"}
    assert target.read_text() == "old"


def test_an_atomic_write_that_fails_removes_the_folders_it_made(tmp_path: Path) -> None:
    """`plot -o figs/new/x.png` that fails (or is interrupted) leaves no `figs/`."""
    target = tmp_path / "figs" / "new" / "x.png"
    with pytest.raises(KeyboardInterrupt), atomic.atomic_path(target) as temporary:
        temporary.write_bytes(b"half")
        raise KeyboardInterrupt
    assert not (tmp_path / "figs").exists()
    (tmp_path / "figs").mkdir()
    with pytest.raises(WmrLimitError, match="cannot write"), atomic.atomic_path(target):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    assert file_names(tmp_path / "figs") == set()  # not made by the write: stays
    atomic.atomic_write_text(target, "done")
    assert target.read_text() == "done"


def python_c(script: str, *args: str) -> subprocess.CompletedProcess[str]:
    """``python -c script *args``, its output captured as text, warnings off."""
    return subprocess.run(
        [sys.executable, "-c", script, *args],
        capture_output=True,
        text=True,
        env={**os.environ, "PYTHONWARNINGS": "ignore"},
        timeout=120,
        check=False,
    )


_SIGTERM_WHILE_WRITING = """
import os, signal, sys
real = os.fsync
def fsync(fd):  # SIGTERM as the first output file is about to be complete
    os.fsync = real
    os.kill(os.getpid(), signal.SIGTERM)
    real(fd)
os.fsync = fsync
sys.argv = ["wmr-limit", *sys.argv[1:]]
from wmr_limit_cli.app import main
main()
"""


def test_sigterm_in_any_command_unwinds_as_ctrl_c(tmp_path: Path) -> None:
    """`sample` (as `plot`, `stats --junit`, `compare -o`) killed by SIGTERM while it writes:
    exit 130 with one line, no temporary file beside the outputs (SIGTERM used to end the
    process at once, leaving `.fig9.mcap.*.tmp`)."""
    out = tmp_path / "samples"
    done = python_c(_SIGTERM_WHILE_WRITING, "sample", "--out", str(out))
    assert done.returncode == 130, (done.returncode, done.stderr)
    assert done.stderr.strip() == "wmr-limit: interrupted", done.stderr
    assert not out.exists() or file_names(out) == set(), file_names(out)


_CUT_SHORT_IN_ENTER = """
import contextlib, sys
real = contextlib._GeneratorContextManager.__enter__
name, cut = sys.argv[1], []
def enter(self):
    value = real(self)
    if not cut and getattr(self.gen, "__name__", "") == name:
        cut.append(1)
        raise KeyboardInterrupt  # Ctrl-C just after the generator yielded, before the block
    return value
contextlib._GeneratorContextManager.__enter__ = enter
sys.argv = ["wmr-limit", *sys.argv[2:]]
from wmr_limit_cli.app import main
main()
"""


@pytest.mark.parametrize(
    ("cut", "made"),
    [("atomic_path", "samples/.fig9.mcap.*.tmp"), ("claim_out_dir", "out/")],
    ids=["atomic-write", "run-folder"],
)
def test_an_interrupt_in_a_with_blocks_enter_still_cleans_up(
    tmp_path: Path, cut: str, made: str
) -> None:
    """An interrupt that lands in `__enter__` after the generator yielded leaves it suspended;
    the exit (os._exit) used to come before it was closed, so its clean-up never ran
    (left: the temporary file, or the claimed run folder)."""
    log = log_copy(tmp_path / "logs")
    args = {
        "atomic_path": ["sample", "--out", str(tmp_path / "samples")],
        "claim_out_dir": ["replay", str(log), "--out", str(tmp_path / "out"), "-q"],
    }[cut]
    done = python_c(_CUT_SHORT_IN_ENTER, cut, *args)
    assert done.returncode == 130, (done.returncode, done.stderr)
    left = sorted(
        str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*") if "logs" not in p.parts
    )
    assert left in ([], ["samples"]), (made, left)


# -- row 5: two processes on one --out --------------------------------------------------------

_AT_THE_BARRIER = """
import sys, time
from pathlib import Path
from wmr_limit_cli.app import main
ready, go = Path(sys.argv[1]), Path(sys.argv[2])
ready.touch()
deadline = time.monotonic() + 60
while not go.exists() and time.monotonic() < deadline:
    time.sleep(0.001)
sys.argv = ["wmr-limit", *sys.argv[3:]]
main()
"""


def at_the_barrier(tmp_path: Path, runs: list[list[str]]) -> list[subprocess.CompletedProcess[str]]:
    """Start one process per argument list, let them all go at once, wait for them."""
    go = tmp_path / "go"
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    processes = []
    for i, args in enumerate(runs):
        ready = tmp_path / f"ready{i}"
        processes.append(
            (
                ready,
                subprocess.Popen(
                    [sys.executable, "-c", _AT_THE_BARRIER, str(ready), str(go), *args],
                    stdout=subprocess.PIPE,
                    stderr=subprocess.PIPE,
                    text=True,
                    env=env,
                ),
            )
        )
    deadline = time.monotonic() + 120
    while not all(ready.exists() for ready, _ in processes):
        assert time.monotonic() < deadline
        time.sleep(0.01)
    go.touch()
    done = []
    for _, process in processes:
        out, err = process.communicate(timeout=300)
        done.append(subprocess.CompletedProcess(process.args, process.returncode, out, err))
    return done


@pytest.mark.slow
@pytest.mark.parametrize("force", [False, True], ids=["fresh", "force"])
def test_two_processes_on_one_out_do_not_both_succeed(
    tmp_path: Path, a_run: Path, force: bool
) -> None:
    """Row 5: two `replay` processes into one --out at once: one writes its run, the other
    refuses with one line; the folder holds one complete run."""
    out = tmp_path / "out"
    if force:
        run_copy(a_run, out)
    logs = [log_copy(tmp_path / "one"), log_copy(tmp_path / "two", "fig9.mcap", "fig9.mcap")]
    extra = ["--force"] if force else []
    runs = [["replay", str(log), "--out", str(out), "--period", "0.01", *extra] for log in logs]
    done = at_the_barrier(tmp_path, runs)
    codes = sorted(d.returncode for d in done)
    assert codes == [0, 2], [(d.returncode, d.stderr) for d in done]
    winner = next(d for d in done if d.returncode == 0)
    loser = next(d for d in done if d.returncode == 2)
    lines = [line for line in loser.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("wmr-limit: error: "), loser.stderr
    assert "another wmr-limit process" in lines[0] or "not empty" in lines[0], lines
    assert "wrote" not in loser.stdout
    assert_complete_run(out)
    assert load_run(out).info["input"]["path"] in winner.stdout


# -- row 6: --force deletes only what the tool made -------------------------------------------


def test_force_never_deletes_a_folder_named_like_a_staging_folder(tmp_path: Path) -> None:
    """Row 6: a log inside OUT/.wmr-partial-x/ (and a user's folder of that name) survive."""
    out = tmp_path / "out"
    inside = log_copy(out / f"{STAGING_PREFIX}x")
    notes = out / f"{STAGING_PREFIX}notes"
    notes.mkdir()
    (notes / "todo.txt").write_text("keep me")
    before = sha(inside)
    result = cli("replay", inside, "--out", out, "--force", "-q")
    assert result.exit_code == 0, result.output
    assert sha(inside) == before
    assert (notes / "todo.txt").read_text() == "keep me"
    assert_complete_run_beside(out, {f"{STAGING_PREFIX}x", f"{STAGING_PREFIX}notes"})


def assert_complete_run_beside(out: Path, others: set[str]) -> None:
    assert file_names(out) == {*OUTPUT_FILES, *others}, file_names(out)
    assert load_run(out).stats["ticks"] > 0


def test_force_replaces_only_a_run_the_tool_wrote(tmp_path: Path, a_run: Path) -> None:
    """A folder holding a commands.csv but no run of wmr-limit is not taken for a run, and a
    run.json that is a folder is refused; the user's files stay."""
    out = tmp_path / "out"
    out.mkdir()
    (out / "commands.csv").write_text("my own commands\n")
    result = cli("replay", SAMPLES / "fig9.csv", "--out", out, "--force", "-q")
    assert result.exit_code == 2, result.output
    assert "commands.csv" in error_line(result)
    assert (out / "commands.csv").read_text() == "my own commands\n"
    run = run_copy(a_run, tmp_path / "run")
    (run / "run.json").unlink()
    (run / "run.json").mkdir()
    result = cli("replay", SAMPLES / "fig9.csv", "--out", run, "--force", "-q")
    assert result.exit_code == 2, result.output
    assert "run.json" in error_line(result) and "folder" in error_line(result)
    assert (run / "run.json").is_dir()
    other = run_copy(a_run, tmp_path / "other")
    (other / "notes.txt").write_text("mine")
    result = cli("replay", SAMPLES / "fig9.mcap", "--out", other, "--force", "-q")
    assert result.exit_code == 0, result.output
    assert (other / "notes.txt").read_text() == "mine"
    assert load_run(other).info["input"]["format"] == "mcap-json"


# -- row 7: provenance -------------------------------------------------------------------------


def test_run_json_hash_is_of_the_bytes_replayed(tmp_path: Path) -> None:
    """Row 7: a CSV appended to while it is replayed: run.json's SHA-256 is of what was read,
    or the run says the file changed."""
    from wmr_limit.batch import LogRequest, replay_to_folder
    from wmr_limit.replay import ReplayOptions

    log = log_copy(tmp_path)
    read = sha(log)
    appended: list[bool] = []

    last = log.read_text().splitlines()[-1].split(",")
    row = ",".join(["29.0", *last[1:]]) + "\n"

    def append_once(done: int, total: int) -> None:
        if not appended:
            with log.open("a") as handle:
                handle.write(row)  # a recorder adds a row while the replay runs
            appended.append(True)

    request = LogRequest(log, paper_robot(), ReplayOptions())
    stats = replay_to_folder(request, tmp_path / "out", progress=append_once)
    assert appended
    info = load_run(tmp_path / "out").info
    changed = [w for w in info["warnings"] if "changed while" in w]
    assert info["input"]["sha256"] == read or changed, info
    assert changed == [w for w in stats["warnings"] if "changed while" in w]
    # An unchanged log: the hash is the file's, and no such warning.
    replay_to_folder(request, tmp_path / "again")
    info = load_run(tmp_path / "again").info
    assert info["input"]["sha256"] == sha(log)
    assert not [w for w in info["warnings"] if "changed while" in w]


def test_a_log_gone_before_it_is_hashed_leaves_no_run(tmp_path: Path) -> None:
    """Row 7: the log removed while it is replayed: the hash (taken while the run is being
    written) fails with the log's name, and nothing of the run is left."""
    from wmr_limit.batch import LogRequest, replay_to_folder
    from wmr_limit.errors import LogReadError
    from wmr_limit.replay import ReplayOptions

    log = log_copy(tmp_path)

    def remove_once(done: int, total: int) -> None:
        log.unlink(missing_ok=True)  # (read already: the loop runs on its samples)

    request = LogRequest(log, paper_robot(), ReplayOptions())
    out = tmp_path / "out"
    with pytest.raises(LogReadError, match="cannot read the log again to hash it") as caught:
        replay_to_folder(request, out, progress=remove_once)
    assert str(log) in str(caught.value)
    assert not out.exists()  # the folder the run made, removed with its staging folder


# -- row 9 and exit codes ---------------------------------------------------------------------


def test_broken_pipe_ends_quietly_and_leaves_no_partial_run(tmp_path: Path) -> None:
    """Row 9: `replay DIR | head -1`: no message, the SIGPIPE status, every run folder left
    complete or absent."""
    logs = tmp_path / "logs"
    # Twelve logs: the replays after the first line take seconds, so the reader's close comes
    # first however late it is scheduled (with three, a loaded machine, two suites at once,
    # once let the whole output into the pipe before the close: exit 0, no SIGPIPE).
    for copy in range(4):
        for name in ("fig9.csv", "fig9.mcap", "fig9_ros2.mcap"):
            log_copy(logs, f"{copy}_{name}", name)
    out = tmp_path / "out"
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    args = [sys.executable, "-m", "wmr_limit_cli.app", "replay", str(logs), "--out", str(out)]
    process = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env)
    assert process.stdout is not None and process.stderr is not None
    first = process.stdout.readline()
    process.stdout.close()  # what head does after its line
    with process.stderr:
        err = process.stderr.read()
    code = process.wait(timeout=120)
    assert first.startswith(str(logs).encode())
    assert err == b"", err.decode()
    assert code == 128 + signal.SIGPIPE, code
    for folder in out.iterdir():
        assert_complete_run(folder)


def test_an_internal_error_has_its_own_exit_code(monkeypatch: pytest.MonkeyPatch) -> None:
    """A bug: one line saying so and where to report it, exit 70; the traceback with
    WMR_LIMIT_DEBUG=1 or --debug."""
    import wmr_limit.batch

    def broken(*args: object, **kwargs: object) -> list[Path]:
        raise ZeroDivisionError("division by zero")

    monkeypatch.setattr(wmr_limit.batch, "find_logs", broken)
    result = cli("replay", SAMPLES / "fig9.csv")
    assert result.exit_code == 70, result.output
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("wmr-limit: internal error: ZeroDivisionError: division by zero")
    assert "report" in lines[0] and "WMR_LIMIT_DEBUG=1" in lines[0]
    for shown in (
        cli("replay", SAMPLES / "fig9.csv", env={"WMR_LIMIT_DEBUG": "1"}),
        cli("--debug", "replay", SAMPLES / "fig9.csv"),
    ):
        assert shown.exit_code == 70
        assert "Traceback (most recent call last)" in shown.stderr
        assert 'raise ZeroDivisionError("division by zero")' in shown.stderr


def test_an_os_error_is_one_line_naming_the_path(monkeypatch: pytest.MonkeyPatch) -> None:
    """An OSError the library did not word itself still ends in one line and exit 2."""
    import errno

    import wmr_limit.batch

    def denied(*args: object, **kwargs: object) -> list[Path]:
        raise PermissionError(errno.EACCES, "Permission denied", "/srv/bags/x.mcap")

    monkeypatch.setattr(wmr_limit.batch, "find_logs", denied)
    result = cli("replay", SAMPLES / "fig9.csv")
    assert result.exit_code == 2, result.output
    line = error_line(result)
    assert "/srv/bags/x.mcap" in line and "Permission denied" in line and ";" in line
