"""Run folders: what ``wmr-limit replay`` writes, and how ``stats`` and ``plot`` read it back.

A run folder holds

* ``commands.csv`` and ``commands.mcap``: the optimized commands (MCAP in the input's
  encoding, plus the ``/wmr/limiter`` JSON channel of per-tick diagnostics); for a
  ``.wpilog`` input also ``commands.wpilog``
  (:func:`~wmr_limit.io.wpilog_writer.write_commands_wpilog`);
* ``trace.csv``: one row per tick, the columns of :class:`~wmr_limit.trace.Trace`;
* ``stats.json``: :func:`wmr_limit.stats.compute_stats`;
* ``run.json``: tool version, input path and SHA-256, the resolved robot, the options, the
  log's start (``start_time_ns``) and ``"status": "complete"``, written last.

One time base: every ``t`` (``commands.csv``, ``trace.csv``, the ``/wmr/limiter`` messages)
is seconds since the log's first message, whose log time is ``start_time_ns`` (integer ns)
in ``run.json``; the log times of ``commands.mcap`` are ``start_time_ns + round(k T 1e9)``
ns for tick k, exactly on the grid (plus ``commands_mcap_time_offset_ns`` when that would
be negative, as a CSV log's clock may be).

Files are written into a hidden staging folder and renamed into place when all are complete,
``run.json`` last; an interrupted run leaves nothing.  Replacing a run
(:func:`wmr_limit.batch.prepare_out_dir` with ``force``) first removes the files of the earlier
one, so runs never mix: a folder without ``run.json`` is incomplete.  Replaying logs into run
folders is :mod:`wmr_limit.batch`'s.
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
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from types import FrameType
from typing import Any, cast

import numpy as np
import pandas as pd

from wmr_limit import __version__
from wmr_limit._compat import tomllib
from wmr_limit.errors import LogReadError, OutputError
from wmr_limit.io.atomic import atomic_path, atomic_write_text, json_value
from wmr_limit.io.base import LogReader
from wmr_limit.kinematics import Twist
from wmr_limit.limiter import Limiter, StepResult, WheelState, limit_command
from wmr_limit.region import Region
from wmr_limit.replay import ReplayOptions, ReplayResult
from wmr_limit.robot import Robot, parse_robot, robot_to_toml
from wmr_limit.stats import LogStats
from wmr_limit.trace import FloatArray, Trace, trace_columns

__all__ = [
    "OPTIONAL_OUTPUT_FILES",
    "OUTPUT_FILES",
    "RunFolder",
    "is_run_folder",
    "load_run",
    "region_at",
    "trace_frame",
    "write_run",
]

OUTPUT_FILES = ("commands.csv", "commands.mcap", "trace.csv", "stats.json", "run.json")
"""The files of a run folder, in the order they are put in place (``run.json`` last)."""

OPTIONAL_OUTPUT_FILES = ("commands.wpilog",)
"""Files a run folder holds for some inputs only (``commands.wpilog``: a .wpilog input's
limited commands and module setpoints, for AdvantageScope); put in place first."""

STAGING_PREFIX = ".wmr-partial-"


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


_CSV_FORMATS = {"float": "%.9g", "bool": "%d", "text": "%s"}


def write_trace_csv(path: Path, trace: Trace, chunk: int = 20_000) -> None:
    """Write the trace, ``chunk`` rows at a time (floats with 9 significant digits)."""
    formats: list[str] = []
    for spec in trace_columns():
        if spec.optional and getattr(trace, spec.name) is None:
            continue
        formats += [_CSV_FORMATS[spec.kind]] * (len(trace.wheel_names) if spec.per_wheel else 1)
    row_format = ",".join(formats)
    names, columns = zip(*trace.columns(), strict=True)
    with atomic_path(path) as temporary, temporary.open("w", encoding="utf-8", newline="") as out:
        out.write(",".join(names) + "\n")
        for start in range(0, trace.ticks, chunk):
            lists = [np.asarray(c[start : start + chunk]).tolist() for c in columns]
            out.write("\n".join([row_format % row for row in zip(*lists, strict=True)]))
            out.write("\n")


def _diagnostics(result: ReplayResult) -> Iterator[bytes]:
    """The ``/wmr/limiter`` message of every tick, as JSON bytes.

    Formatted directly (``repr`` of a finite float is valid JSON; non-finite ones become
    null): ``json.dumps`` per tick was a tenth of a long replay's time.
    """
    trace = result.trace
    names = json.dumps(list(trace.wheel_names))
    wheel_arrays = [trace.steer_lo.tolist(), trace.steer_hi.tolist(), trace.steer_set.tolist()]
    scalars = [
        trace.t.tolist(),
        trace.icr_distance.tolist(),
        trace.violation.tolist(),
        trace.limiter_us.tolist(),
    ]
    feasible = trace.feasible.tolist()
    modified = trace.modified.tolist()
    cases = [json.dumps(str(c)) for c in trace.case.tolist()]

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
    stats: LogStats,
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
    optional = [name for name in OPTIONAL_OUTPUT_FILES if (stage / name).exists()]
    try:
        for name in (*optional, *OUTPUT_FILES):  # run.json is last in OUTPUT_FILES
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
    stats: LogStats,
    extra: dict[str, Any] | None,
) -> None:
    from wmr_limit.io import writers  # the MCAP writers pull in mcap; import when needed

    trace = result.trace
    log_times = result.log_times_ns()
    # MCAP log times are unsigned nanoseconds: a CSV log whose clock is negative there is
    # shifted to start at 0 (t in every file stays seconds since the log's start); run.json
    # says by how much.
    mcap_offset = -min(0, log_times[0]) if log_times else 0
    commands = np.column_stack([trace.vx_opt, trace.vy_opt, trace.omega_opt]).astype(np.float64)
    writers.write_commands_csv(stage / "commands.csv", trace.t, commands)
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
        log_times_ns=[stamp + mcap_offset for stamp in log_times],
        commands=commands,
        diagnostics=_diagnostics(result),
    )
    if reader.format == "wpilog":  # also as a data log, beside the input in AdvantageScope
        # On the input's clock (absolute log seconds), so that it lines up with the input.
        stamps = np.array([stamp + mcap_offset for stamp in log_times], dtype=np.float64)
        writers.write_commands_wpilog(stage / "commands.wpilog", stamps / 1e9, trace, result.robot)
    write_trace_csv(stage / "trace.csv", trace)
    atomic_write_text(stage / "stats.json", json.dumps(json_value(stats), indent=2) + "\n")
    run_info = {
        "tool": "wmr-limit",
        "version": __version__,
        "input": {"path": str(log), "format": reader.format, "sha256": file_sha256(log)},
        "command_topic": reader.command_topic,
        "command_type": reader.command_type,
        "robot": robot_to_toml(result.robot),
        "options": _options_dict(result.options),
        "warnings": list(result.warnings),
        "time_base": "t is seconds since the log's first message, at log time start_time_ns",
        "start_time_ns": result.start_ns,
        "first_tick": result.first_tick,
        "commands_mcap_time_offset_ns": mcap_offset,
        **(extra or {}),
        "status": "complete",
    }
    atomic_write_text(stage / "run.json", json.dumps(json_value(run_info), indent=2) + "\n")


@dataclasses.dataclass(frozen=True, slots=True)
class RunFolder:
    """A finished run folder, read back."""

    path: Path
    stats: LogStats
    info: dict[str, Any]
    robot: Robot

    def trace(self) -> Trace:
        """The trace, read from ``trace.csv`` (on demand: it can be large)."""
        path = self.path / "trace.csv"
        try:
            frame = pd.read_csv(path)
            columns = {str(name): frame[name].to_numpy() for name in frame.columns}
            return Trace.from_columns(columns, self.robot.wheel_names)
        except KeyError as err:
            raise LogReadError(
                f"the trace has no column {err}; it was written for another robot or by another"
                " version: replay the log again with --force",
                path=path,
            ) from err
        except (OSError, ValueError) as err:
            raise LogReadError(f"cannot read the trace: {err}", path=path) from err


def is_run_folder(path: Path) -> bool:
    """Whether ``path`` is a run folder, complete or not: a folder with ``run.json`` or
    ``stats.json`` (:func:`load_run` reads it, or says why it is incomplete)."""
    return path.is_dir() and ((path / "run.json").exists() or (path / "stats.json").exists())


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
    missing = (
        sorted(set(LogStats.__required_keys__) - set(stats)) if isinstance(stats, dict) else []
    )
    if not isinstance(stats, dict) or missing:
        raise LogReadError(
            f"stats.json is not a wmr-limit {__version__} statistics document"
            f"{' (no ' + ', '.join(missing[:3]) + ')' if missing else ''}; replay the log again"
            " with --force",
            path=path / "stats.json",
        )
    if info.get("status") != "complete":
        raise LogReadError("the run is incomplete; replay it again with --force", path=path)
    robot = parse_robot(tomllib.loads(info["robot"]), path=info_path)
    return RunFolder(path, cast(LogStats, stats), info, robot)


def trace_frame(trace: Trace) -> pd.DataFrame:
    """The trace as a DataFrame, columns in file order (as ``trace.csv`` holds them)."""
    frame: pd.DataFrame = pd.DataFrame(dict(trace.columns()))
    return frame


def region_at(
    trace: Trace, robot: Robot, time_s: float, state_source: str
) -> tuple[Region, StepResult]:
    """The feasible ICR region and the limiter's decision at the tick nearest ``time_s``.

    The wheel state is rebuilt from the trace: in ``sim`` mode the limited servo state of the
    tick before, in ``log`` mode the measured state (its rate by first difference).
    """
    if trace.ticks == 0:
        raise LogReadError("the trace has no ticks", path="trace")
    times = trace.t
    if not (times[0] - robot.period <= time_s <= times[-1] + robot.period):
        raise OutputError(
            f"`region` {time_s:g} s is outside the run ({times[0]:g} to {times[-1]:.3f} s, since"
            " the log's first message); pick a time inside"
        )
    k = int(np.argmin(np.abs(times - time_s)))
    n = len(robot.wheels)

    def row(values: FloatArray, index: int) -> tuple[float, ...]:
        return tuple(float(v) for v in values[index])

    if state_source == "log" and trace.steer_meas is not None and trace.drive_meas is not None:
        steer = row(trace.steer_meas, k)
        before = row(trace.steer_meas, k - 1) if k > 0 else steer
        rate = tuple((a - b) / robot.period for a, b in zip(steer, before, strict=True))
        state = WheelState(steer, rate, row(trace.drive_meas, k))
    elif k > 0:
        state = WheelState(
            row(trace.steer, k - 1), row(trace.steer_rate, k - 1), row(trace.drive, k - 1)
        )
    else:
        start = row(trace.steer_meas, 0) if trace.steer_meas is not None else (0.0,) * n
        state = WheelState(start, (0.0,) * n, (0.0,) * n)
    limiter = Limiter(robot)
    previous = (
        Twist(float(trace.vx_opt[k - 1]), float(trace.vy_opt[k - 1]), float(trace.omega_opt[k - 1]))
        if k > 0
        else None
    )
    # The limiter's input: the pilot's command when the replay was piloted.
    given = (
        (trace.vx_pilot, trace.vy_pilot, trace.omega_pilot)
        if trace.vx_pilot is not None
        and trace.vy_pilot is not None
        and trace.omega_pilot is not None
        else (trace.vx_des, trace.vy_des, trace.omega_des)
    )
    desired = Twist(float(given[0][k]), float(given[1][k]), float(given[2][k]))
    step = limit_command(limiter, desired, state, previous=previous)
    return limiter.region(state), step
