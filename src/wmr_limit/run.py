"""Run folders: what ``wmr-limit replay`` writes, and how ``stats`` and ``plot`` read it back.

A run folder holds

* ``commands.csv`` and ``commands.mcap``: the optimized commands (MCAP in the input's
  encoding, plus the ``/wmr/limiter`` JSON channel of per-tick diagnostics);
* ``trace.csv``: one row per tick, columns :func:`trace_columns`;
* ``stats.json``: :func:`wmr_limit.stats.compute_stats`;
* ``run.json``: tool version, input path and SHA-256, the resolved robot, the options, and
  ``"status": "complete"``, written last.

Files are written into a hidden staging folder and renamed into place when all are complete,
``run.json`` last; an interrupted run leaves nothing.  ``--force`` first removes the files of
an earlier run, so runs never mix: a folder without ``run.json`` is incomplete.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import shutil
import signal
import tempfile
import threading
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from types import FrameType
from typing import Any

import numpy as np
import pandas as pd

from wmr_limit import __version__
from wmr_limit._compat import tomllib
from wmr_limit.errors import LogReadError, OutputError
from wmr_limit.io.atomic import atomic_path, atomic_write_text
from wmr_limit.io.base import LogReader
from wmr_limit.kinematics import Twist
from wmr_limit.limiter import Limiter, StepResult, WheelState, limit_command
from wmr_limit.region import Region
from wmr_limit.replay import PER_WHEEL_COLUMNS, ReplayOptions, ReplayResult, replay
from wmr_limit.robot import Robot, parse_robot, robot_to_toml
from wmr_limit.stats import compute_stats

__all__ = [
    "OUTPUT_FILES",
    "RunFolder",
    "default_out_dir",
    "load_run",
    "prepare_out_dir",
    "trace_columns",
    "write_run",
]

OUTPUT_FILES = ("commands.csv", "commands.mcap", "trace.csv", "stats.json", "run.json")
"""The files of a run folder, in the order they are put in place (``run.json`` last)."""

STAGING_PREFIX = ".wmr-partial-"

_PER_WHEEL = PER_WHEEL_COLUMNS
_TAIL = (
    "x", "y", "yaw", "x_des", "y_des", "yaw_des", "x_unl", "y_unl", "yaw_unl",
    "slip", "slip_unl", "limiter_us", "icr_distance", "violation",
)  # fmt: skip
_HEAD = (
    "t", "vx_des", "vy_des", "omega_des", "vx_opt", "vy_opt", "omega_opt",
    "feasible", "modified", "case",
)  # fmt: skip


def trace_columns(robot: Robot, measured: bool = False) -> list[str]:
    """The trace's columns in file order; ``measured`` adds the log's wheel states."""
    prefixes = _PER_WHEEL + (("steer_meas", "drive_meas") if measured else ())
    wheel_cols = [f"{p}_{w}" for p in prefixes for w in robot.wheel_names]
    return [*_HEAD, *wheel_cols, *_TAIL]


def default_out_dir(log: Path) -> Path:
    """``<log stem>.wmr`` in the current folder."""
    stem = log.name if log.is_dir() else log.stem
    return Path(f"{stem}.wmr")


def prepare_out_dir(out: Path, inputs: Sequence[Path], *, force: bool) -> None:
    """Check ``out`` may receive a run and clear an earlier run's files under ``force``.

    Raises:
        OutputError: ``out`` is an input or inside one, is a file, or holds files and
            ``force`` is not set.
    """
    target = out.resolve()
    for log in inputs:
        source = log.resolve()
        if target == source or (source.is_dir() and target.is_relative_to(source)):
            raise OutputError(
                f"{out}: the output folder is the input or inside it; choose another --out"
            )
        for name in OUTPUT_FILES:
            if (target / name) == source:
                raise OutputError(
                    f"{out}: writing {name} would overwrite the input {log}; choose another --out"
                )
    if out.exists() and not out.is_dir():
        raise OutputError(f"{out}: exists and is not a folder; choose another --out")
    if out.is_dir() and any(out.iterdir()):
        if not force:
            raise OutputError(
                f"{out}: folder exists and is not empty; pass --force to replace its run,"
                " or choose another --out"
            )
        # run.json first: stopped half-way, the folder is plainly an incomplete run.
        for name in reversed(OUTPUT_FILES):
            (out / name).unlink(missing_ok=True)
        for stale in out.glob(f"{STAGING_PREFIX}*"):
            shutil.rmtree(stale, ignore_errors=True)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise OutputError(f"{out}: cannot create the output folder: {err.strerror}") from err


def file_sha256(path: Path) -> str:
    """SHA-256 of a file, or of a folder's files in name order (a rosbag2 folder)."""
    digest = hashlib.sha256()
    files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
    for file in files:
        with file.open("rb") as handle:
            for block in iter(lambda: handle.read(1 << 20), b""):
                digest.update(block)
    return digest.hexdigest()


def _options_dict(options: ReplayOptions) -> dict[str, Any]:
    return dataclasses.asdict(options)


def write_trace_csv(path: Path, result: ReplayResult, chunk: int = 20_000) -> None:
    """Write the trace, ``chunk`` rows at a time (floats with 9 significant digits)."""
    measured = f"steer_meas_{result.robot.wheel_names[0]}" in result.columns
    names = trace_columns(result.robot, measured)
    formats = []
    for name in names:
        if name == "case":
            formats.append("%s")
        elif name in ("feasible", "modified"):
            formats.append("%d")
        else:
            formats.append("%.9g")
    row_format = ",".join(formats)
    columns = [result.columns[name] for name in names]
    with atomic_path(path) as temporary, temporary.open("w", encoding="utf-8", newline="") as out:
        out.write(",".join(names) + "\n")
        for start in range(0, result.ticks, chunk):
            lists = [np.asarray(c[start : start + chunk]).tolist() for c in columns]
            out.write("\n".join([row_format % row for row in zip(*lists, strict=True)]))
            out.write("\n")


def _diagnostics(result: ReplayResult) -> Iterator[bytes]:
    """The ``/wmr/limiter`` message of every tick, as JSON bytes.

    Formatted directly (``repr`` of a finite float is valid JSON; non-finite ones become
    null): ``json.dumps`` per tick was a tenth of a long replay's time.
    """
    cols = result.columns
    names = json.dumps(list(result.robot.wheel_names))
    wheel_arrays = [result.wheel_matrix(p).tolist() for p in ("steer_lo", "steer_hi", "steer_set")]
    scalars = [
        np.asarray(cols[c]).tolist() for c in ("t", "icr_distance", "violation", "limiter_us")
    ]
    feasible = np.asarray(cols["feasible"]).tolist()
    modified = np.asarray(cols["modified"]).tolist()
    cases = [json.dumps(str(c)) for c in np.asarray(cols["case"]).tolist()]

    def number(x: float) -> str:
        return repr(x) if math.isfinite(x) else "null"

    def numbers(xs: list[float]) -> str:
        return "[" + ",".join(map(number, xs)) + "]"

    for k in range(result.ticks):
        t, distance, violation, micros = (s[k] for s in scalars)
        lo, hi, steer_set = (w[k] for w in wheel_arrays)
        yield (
            f'{{"t":{number(t)},"feasible":{"true" if feasible[k] else "false"},'
            f'"modified":{"true" if modified[k] else "false"},"case":{cases[k]},'
            f'"icr_distance":{number(distance)},"violation":{number(violation)},'
            f'"limiter_us":{number(micros)},"wheels":{names},"steer_lo":{numbers(lo)},'
            f'"steer_hi":{numbers(hi)},"steer_set":{numbers(steer_set)}}}'
        ).encode()


def write_run(
    out: Path,
    log: Path,
    reader: LogReader,
    result: ReplayResult,
    stats: dict[str, Any],
    *,
    extra: dict[str, Any] | None = None,
) -> None:
    """Write a run folder (see the module docstring).

    Every file is first written into a hidden staging folder inside ``out``; only when all
    are complete are they renamed into place, ``run.json`` last.  An interruption (Ctrl-C,
    SIGTERM, an error) removes the staging folder, so no output of the unfinished run appears.
    The renames happen all or none: SIGINT and SIGTERM are held back while they run (a
    signal that comes then is handled after the last, so the run is complete), and an error
    among them takes back the files already moved.
    """
    stage = Path(tempfile.mkdtemp(prefix=STAGING_PREFIX, dir=out))
    try:
        _write_files(stage, log, reader, result, stats, extra)
        with _signals_deferred():
            _publish(stage, out)
    finally:
        shutil.rmtree(stage, ignore_errors=True)


def _publish(stage: Path, out: Path) -> None:
    """Rename the staged files into ``out``, ``run.json`` last; all of them or none."""
    moved: list[Path] = []
    try:
        for name in OUTPUT_FILES:  # run.json is last in OUTPUT_FILES
            (stage / name).replace(out / name)
            moved.append(out / name)
    except BaseException:
        for path in moved:
            path.unlink(missing_ok=True)
        raise


@contextmanager
def _signals_deferred() -> Iterator[None]:
    """Hold SIGINT and SIGTERM back until the block ends, then handle each as it would have
    been (in the main thread; elsewhere, where Python cannot set handlers, a no-op).

    Used around the renames that publish a run folder, so that a Ctrl-C or a SIGTERM lands
    before the first rename or after the last, never between them.  A signal mask would not
    do: a signal sent to the process goes to any thread that does not mask it, such as a
    BLAS worker thread.  A signal whose handler was set outside Python is left alone.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught: list[int] = []

    def hold(signum: int, frame: FrameType | None) -> None:
        caught.append(signum)

    held: list[tuple[int, Any]] = []
    try:
        for signum in (signal.SIGINT, signal.SIGTERM):
            previous = signal.getsignal(signum)
            if previous is not None:
                held.append((signum, previous))
                signal.signal(signum, hold)
        yield
    finally:
        try:
            _restore_handlers(held)
        finally:
            _deliver(list(dict.fromkeys(caught)))


def _restore_handlers(handlers: Sequence[tuple[int, Any]]) -> None:
    """Put every handler back, even if a signal interrupts one of the calls."""
    if handlers:
        try:
            signal.signal(*handlers[0])
        finally:
            _restore_handlers(handlers[1:])


def _deliver(signals: Sequence[int]) -> None:
    """Raise each held signal in turn.  An exception a handler raises propagates once every
    signal has been delivered (if several handlers raise, the last one's, chained)."""
    if signals:
        try:
            signal.raise_signal(signals[0])
        finally:
            _deliver(signals[1:])


def _write_files(
    stage: Path,
    log: Path,
    reader: LogReader,
    result: ReplayResult,
    stats: dict[str, Any],
    extra: dict[str, Any] | None,
) -> None:
    from wmr_limit.io import writers  # the MCAP writers pull in mcap; import when needed

    times = result.start_time + np.asarray(result.columns["t"], dtype=np.float64)
    # MCAP log times are unsigned nanoseconds: a CSV log that starts before t = 0 is shifted
    # to start at 0 there (commands.csv keeps the log's own clock); run.json says so.
    mcap_offset = -min(0.0, float(times[0])) if times.size else 0.0
    commands = np.column_stack(
        [result.columns["vx_opt"], result.columns["vy_opt"], result.columns["omega_opt"]]
    ).astype(np.float64)
    writers.write_commands_csv(stage / "commands.csv", times, commands)
    if reader.format in ("mcap-ros2", "rosbag2"):
        encoding, topic, message_type = (
            "ros2",
            f"{reader.command_topic}_limited",
            reader.command_type,
        )
    else:
        encoding, topic, message_type = "json", "/wmr/cmd_limited", "wmr_limit.ChassisCommand"
    writers.write_commands_mcap(
        stage / "commands.mcap",
        encoding=encoding,
        topic=topic,
        message_type=message_type,
        times=times + mcap_offset,
        commands=commands,
        diagnostics=_diagnostics(result),
    )
    write_trace_csv(stage / "trace.csv", result)
    atomic_write_text(stage / "stats.json", json.dumps(_jsonable(stats), indent=2) + "\n")
    run_info = {
        "tool": "wmr-limit",
        "version": __version__,
        "input": {"path": str(log), "format": reader.format, "sha256": file_sha256(log)},
        "command_topic": reader.command_topic,
        "command_type": reader.command_type,
        "robot": robot_to_toml(result.robot),
        "options": _options_dict(result.options),
        "warnings": list(result.warnings),
        "commands_mcap_time_offset_s": mcap_offset,
        **(extra or {}),
        "status": "complete",
    }
    atomic_write_text(stage / "run.json", json.dumps(_jsonable(run_info), indent=2) + "\n")


def _jsonable(value: Any) -> Any:
    """Replace non-finite floats by None (JSON has no NaN) and numpy scalars by Python ones."""
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


@dataclasses.dataclass(frozen=True, slots=True)
class RunFolder:
    """A finished run folder, read back."""

    path: Path
    stats: dict[str, Any]
    info: dict[str, Any]
    robot: Robot

    def trace(self) -> pd.DataFrame:
        """The trace as a DataFrame (loaded on demand: it can be large)."""
        trace = self.path / "trace.csv"
        try:
            return pd.read_csv(trace)
        except (OSError, ValueError) as err:
            raise LogReadError(f"cannot read the trace: {err}", path=trace) from err


def load_run(path: Path) -> RunFolder:
    """Read a run folder written by :func:`write_run`.

    Raises:
        LogReadError: not a run folder, an incomplete one, or unreadable files.
    """
    info_path = path / "run.json"
    if not info_path.is_file():
        raise LogReadError(
            "not a complete run folder (no run.json); run 'wmr-limit replay LOG --out"
            f" {path} --force' again",
            path=path,
        )
    try:
        info = json.loads(info_path.read_text(encoding="utf-8"))
        stats = json.loads((path / "stats.json").read_text(encoding="utf-8"))
    except (OSError, ValueError) as err:
        raise LogReadError(f"cannot read the run: {err}", path=path) from err
    if info.get("status") != "complete":
        raise LogReadError("the run is incomplete; replay it again with --force", path=path)
    robot = parse_robot(tomllib.loads(info["robot"]), path=info_path)
    return RunFolder(path, stats, info, robot)


def replay_log(
    reader: LogReader,
    robot: Robot,
    options: ReplayOptions,
    *,
    progress: Callable[[int, int], None] | None = None,
) -> tuple[ReplayResult, dict[str, Any]]:
    """Replay an opened log and compute its statistics (no files written)."""
    result = replay(reader.samples(), robot, options, source=str(reader.path), progress=progress)
    result.warnings[:0] = reader.warnings
    stats = compute_stats(result)
    stats["warnings"] = list(result.warnings)
    return result, stats


@dataclasses.dataclass(frozen=True, slots=True)
class LogRequest:
    """One log to replay, with everything needed to open it (picklable, for --jobs)."""

    log: Path
    robot: Robot
    options: ReplayOptions
    cmd_topic: str | None = None
    state_topic: str | None = None
    strict: bool = False
    validate_crc: bool = False


def open_request(request: LogRequest) -> LogReader:
    from wmr_limit.io.detect import open_log

    return open_log(
        request.log,
        request.robot,
        cmd_topic=request.cmd_topic,
        state_topic=request.state_topic,
        strict=request.strict,
        validate_crc=request.validate_crc,
    )


def replay_request(
    request: LogRequest, *, progress: Callable[[int, int], None] | None = None
) -> tuple[LogReader, ReplayResult, dict[str, Any]]:
    """Open and replay one log in memory; returns the reader, the trace and the statistics."""
    reader = open_request(request)
    result, stats = replay_log(reader, request.robot, request.options, progress=progress)
    if request.strict and reader.warnings:
        raise LogReadError(
            f"{reader.warnings[0]} (and --strict is set; drop it to accept the recovery)",
            path=request.log,
        )
    return reader, result, stats


def replay_to_folder(
    request: LogRequest,
    out: Path,
    *,
    force: bool,
    progress: Callable[[int, int], None] | None = None,
) -> dict[str, Any]:
    """Replay one log and write its run folder; returns the statistics."""
    prepare_out_dir(out, [request.log], force=force)
    reader, result, stats = replay_request(request, progress=progress)
    write_run(out, request.log, reader, result, stats)
    return stats


def trace_frame(result: ReplayResult) -> pd.DataFrame:
    """The trace as a DataFrame, columns in file order (as ``trace.csv`` holds them)."""
    measured = f"steer_meas_{result.robot.wheel_names[0]}" in result.columns
    names = trace_columns(result.robot, measured)
    frame: pd.DataFrame = pd.DataFrame({name: result.columns[name] for name in names})
    return frame


def region_at(
    trace: pd.DataFrame, robot: Robot, time_s: float, state_source: str
) -> tuple[Region, StepResult]:
    """The feasible ICR region and the limiter's decision at the tick nearest ``time_s``.

    The wheel state is rebuilt from the trace: in ``sim`` mode the limited servo state of the
    tick before, in ``log`` mode the measured state (its rate by first difference).
    """
    if trace.empty:
        raise LogReadError("the trace has no ticks", path="trace")
    times = trace["t"].to_numpy(dtype=np.float64)
    if not (times[0] - robot.period <= time_s <= times[-1] + robot.period):
        raise OutputError(
            f"--region {time_s:g} s is outside the run (0 to {times[-1]:.3f} s); pick a time inside"
        )
    k = int(np.argmin(np.abs(times - time_s)))
    names = robot.wheel_names

    def row(prefix: str, index: int) -> tuple[float, ...]:
        return tuple(float(trace[f"{prefix}_{w}"].iloc[index]) for w in names)

    if state_source == "log" and f"steer_meas_{names[0]}" in trace:
        steer = row("steer_meas", k)
        before = row("steer_meas", k - 1) if k > 0 else steer
        rate = tuple((a - b) / robot.period for a, b in zip(steer, before, strict=True))
        state = WheelState(steer, rate, row("drive_meas", k))
    elif k > 0:
        state = WheelState(row("steer", k - 1), row("steer_rate", k - 1), row("drive", k - 1))
    else:
        start = row("steer_meas", 0) if f"steer_meas_{names[0]}" in trace else (0.0,) * len(names)
        state = WheelState(start, (0.0,) * len(names), (0.0,) * len(names))
    limiter = Limiter(robot)
    previous = (
        Twist(*(float(trace[c].iloc[k - 1]) for c in ("vx_opt", "vy_opt", "omega_opt")))
        if k > 0
        else None
    )
    desired = Twist(*(float(trace[c].iloc[k]) for c in ("vx_des", "vy_des", "omega_des")))
    step = limit_command(limiter, desired, state, previous=previous)
    return limiter.region(state), step


def describe_log(
    log: Path, robot: Robot, cmd_topic: str | None = None, state_topic: str | None = None
) -> str:
    """What ``wmr-limit info`` prints: topics, types, counts, rates, joints, and their use."""
    from wmr_limit.io.detect import open_log

    reader = open_log(log, robot, cmd_topic=cmd_topic, state_topic=state_topic)
    summary = reader.info()
    lines = [
        f"{log}",
        f"  format     {summary.format}",
        f"  duration   {summary.duration:.3f} s",
    ]
    if summary.start_time is not None:
        lines.append(f"  start      {summary.start_time:.9f} s (log clock)")
    lines.append("  topics")
    width = max((len(t.name) for t in summary.topics), default=5)
    for topic in summary.topics:
        rate = f"{topic.rate_hz:.1f} Hz" if topic.rate_hz is not None else "-"
        lines.append(
            f"    {topic.name.ljust(width)}  {topic.message_type}  ({topic.encoding})"
            f"  {topic.count} messages  {rate}"
        )
    lines.append(f"  commands   from {reader.command_topic} ({reader.command_type})")
    if reader.has_wheel_states:
        lines.append("  wheel states: yes")
    else:
        lines.append("  wheel states: none (only --state sim is possible)")
    if summary.joint_names:
        lines.append(f"  joints     {', '.join(summary.joint_names)}")
        used = []
        seen = set(summary.joint_names)
        for wheel in robot.wheels:
            for role, joint in (("steer", wheel.steer_joint), ("drive", wheel.drive_joint)):
                mark = "ok" if joint in seen else "MISSING"
                used.append(f"    {wheel.name} {role}: {joint} [{mark}]")
        lines.append(f"  robot '{robot.name}' uses")
        lines += used
    if summary.wheel_names:
        lines.append(f"  wheels     {', '.join(summary.wheel_names)}")
    for note in summary.notes:
        lines.append(f"  note: {note}")
    for warning in reader.warnings:
        lines.append(f"  warning: {warning}")
    return "\n".join(lines)
