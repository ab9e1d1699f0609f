"""The hardening suite's machinery: inputs built in tmp_path, and the CLI contract.

The contract (README "Exit codes", docs/reliability.md): every ``wmr-limit`` run on any input
ends in one of

* exit 2 with exactly one stderr line ``wmr-limit: error: <file>: ...`` (what is wrong and
  what to do), and no output of the run left behind;
* exit 0, with every recovery reported as a warning (or, for ``info``, a note) that counts
  what was lost, and nothing on stderr;

never a traceback, and the inputs are never modified.
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import re
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.reader import make_reader
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
from mcap_ros2.writer import Writer as Ros2Writer
from typer.testing import CliRunner

from ros_messages import joint_state, twist
from wmr_limit.io import writers
from wmr_limit.io._msgdefs import JOINT_STATE_MSGDEF, TWIST_MSGDEF
from wmr_limit.io.base import CommandSample, WheelSample
from wmr_limit.robot import Robot, paper_robot
from wmr_limit.run import OUTPUT_FILES, STAGING_PREFIX
from wmr_limit_cli.app import app

ROOT = Path(__file__).resolve().parents[2]
SAMPLES = ROOT / "sample_logs"
ROBOT: Robot = paper_robot()
WHEELS = ROBOT.wheel_names
STEER_JOINTS = [w.steer_joint for w in ROBOT.wheels]
DRIVE_JOINTS = [w.drive_joint for w in ROBOT.wheels]
JOINTS = STEER_JOINTS + DRIVE_JOINTS
MS = 1_000_000  # ns
ERROR_PREFIX = "wmr-limit: error: "
STRING_MSGDEF = "string data\n"

_runner = CliRunner()


# -- checking one CLI run -----------------------------------------------------------------------


@dataclass(frozen=True)
class Run:
    """One CLI invocation: its arguments and what it printed."""

    args: tuple[str, ...]
    exit_code: int
    stdout: str
    stderr: str

    @property
    def error_line(self) -> str:
        lines = [line for line in self.stderr.splitlines() if line.strip()]
        return lines[-1] if lines else ""


def invoke(*args: str | Path) -> Run:
    """Run ``wmr-limit ARGS`` in-process; an unexpected exception fails the test."""
    argv = tuple(str(a) for a in args)
    result = _runner.invoke(app, list(argv), catch_exceptions=False)
    run = Run(argv, result.exit_code, result.stdout, result.stderr)
    assert "Traceback" not in result.output, run
    assert "Traceback" not in result.stderr, run
    return run


def check_error(run: Run, path: Path | None, pattern: str | None = None) -> str:
    """Exit 2 and exactly one stderr line: our prefix, the file's name, and ``pattern``."""
    assert run.exit_code == 2, run
    lines = [line for line in run.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, run
    line = lines[0]
    assert line.startswith(ERROR_PREFIX), run
    if path is not None:
        assert path.name in line, run
    if pattern is not None:
        assert re.search(pattern, line), (pattern, run)
    return line


def sha256(path: Path) -> str:
    if path.is_dir():
        digest = hashlib.sha256()
        for file in sorted(p for p in path.rglob("*") if p.is_file()):
            digest.update(file.name.encode())
            digest.update(file.read_bytes())
        return digest.hexdigest()
    return hashlib.sha256(path.read_bytes()).hexdigest()


def assert_no_run_output(out: Path) -> None:
    """An input error leaves no file of the run (and no staging folder) behind."""
    if not out.exists():
        return
    names = {p.name for p in out.iterdir()}
    assert not names & set(OUTPUT_FILES), names
    assert not any(n.startswith(STAGING_PREFIX) for n in names), names


# -- cases --------------------------------------------------------------------------------------

#: exit code -> regular expression the report must hold (None: anything).  For exit 2 the
#: report is the error line; for exit 0 it is the warnings (stats --json), the summary
#: (replay) or the description with its notes (info).
Expect = Mapping[int, "str | None"]

OK: Expect = {0: None}


@dataclass
class Case:
    """One generated input and what each command must do with it."""

    kind: str
    name: str
    build: Callable[[Path], Path]
    info: Expect
    stats: Expect
    replay: Expect | None = None  # None: as stats
    args: tuple[str, ...] = ()  # extra options for stats and replay
    info_args: tuple[str, ...] = ()
    robot: str | None = None  # robot TOML text, passed as --robot to every command
    names_file: bool = True  # whether the error line must name the input file
    replay_too: bool = True  # whether to run replay as well
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def id(self) -> str:
        return f"{self.kind}:{self.name}"


def _report_of(command: str, run: Run) -> str:
    if run.exit_code != 0:
        return run.error_line
    if command == "stats":
        (stats,) = json.loads(run.stdout).values()
        return "\n".join(stats["warnings"])
    return run.stdout


def _check(command: str, run: Run, expect: Expect, case: Case, log: Path) -> None:
    assert run.exit_code in expect, (case.id, command, run)
    pattern = expect[run.exit_code]
    if run.exit_code == 2:
        named = log if case.names_file else None
        check_error(run, named, pattern)
    else:
        assert run.stderr.strip() == "", (case.id, command, run)
        if pattern is not None:
            assert re.search(pattern, _report_of(command, run)), (case.id, command, pattern, run)


def run_case(case: Case, folder: Path) -> dict[str, Run]:
    """Build the case's input in ``folder``, run info, stats and replay, check the contract."""
    folder.mkdir(parents=True, exist_ok=True)
    log = case.build(folder)
    robot_args: tuple[str, ...] = ()
    robot_path: Path | None = None
    if case.robot is not None:
        robot_path = folder / "robot.toml"
        robot_path.write_text(case.robot, encoding="utf-8")
        robot_args = ("--robot", str(robot_path))
    inputs = [p for p in (log, robot_path) if p is not None and p.exists()]
    before = {p: sha256(p) for p in inputs}
    runs: dict[str, Run] = {}
    runs["info"] = invoke("info", log, *robot_args, *case.info_args)
    _check("info", runs["info"], case.info, case, log)
    runs["stats"] = invoke("stats", log, "--json", *robot_args, *case.args)
    _check("stats", runs["stats"], case.stats, case, log)
    out = folder / "run.wmr"
    if case.replay_too:
        runs["replay"] = invoke("replay", log, "--out", out, *robot_args, *case.args)
        _check("replay", runs["replay"], case.replay or case.stats, case, log)
        if runs["replay"].exit_code == 0:
            assert json.loads((out / "run.json").read_text())["status"] == "complete"
        else:
            assert_no_run_output(out)
    for path, digest in before.items():
        assert sha256(path) == digest, f"{case.id}: {path} was modified"
    return runs


def documented_counts() -> dict[str, tuple[int, int, int]]:
    """kind -> (cases, exit 2, exit 0) from the table in docs/reliability.md."""
    doc = (ROOT / "docs" / "reliability.md").read_text(encoding="utf-8")
    rows = re.findall(r"^\| `([\w-]+)` \| (\d+) \| (\d+) \| (\d+) \|", doc, re.M)
    return {kind: (int(n), int(errors), int(fine)) for kind, n, errors, fine in rows}


# -- writing inputs -----------------------------------------------------------------------------


def short_log(seconds: float = 3.0) -> tuple[list[CommandSample], list[WheelSample]]:
    """The first seconds of the sample drive (20 Hz): quick to replay, still moving."""
    from wmr_limit.samples import fig9_log

    commands, states = fig9_log(ROBOT)
    # Start half-way through the pilot's acceleration so every tick moves.
    keep = [c for c in commands if 1.0 <= c.t < 1.0 + seconds]
    kept = [s for s in states if 1.0 <= s.t < 1.0 + seconds]
    return keep, kept


def copy_of(source: Path, name: str) -> Callable[[Path], Path]:
    def build(folder: Path) -> Path:
        target = folder / name
        target.write_bytes(source.read_bytes())
        return target

    return build


def bytes_file(name: str, data: bytes) -> Callable[[Path], Path]:
    def build(folder: Path) -> Path:
        target = folder / name
        target.write_bytes(data)
        return target

    return build


def text_file(name: str, text: str) -> Callable[[Path], Path]:
    return bytes_file(name, text.encode("utf-8"))


def ros2_mcap(
    path: Path,
    messages: Iterable[tuple[str, str, dict[str, Any], int]],
    *,
    chunk_size: int = 1 << 20,
    msgdefs: dict[str, str] | None = None,
) -> None:
    """An MCAP of (topic, ROS type, message, log time ns), by mcap_ros2's writer."""
    definitions = {
        "geometry_msgs/msg/Twist": TWIST_MSGDEF,
        "sensor_msgs/msg/JointState": JOINT_STATE_MSGDEF,
        "std_msgs/msg/String": STRING_MSGDEF,
        **(msgdefs or {}),
    }
    with path.open("wb") as handle:
        writer = Ros2Writer(handle, chunk_size=chunk_size, compression=CompressionType.NONE)
        schemas: dict[str, Any] = {}
        for topic, type_name, message, stamp in messages:
            if type_name not in schemas:
                schemas[type_name] = writer.register_msgdef(type_name, definitions[type_name])
            writer.write_message(topic, schemas[type_name], message, log_time=stamp)
        writer.finish()  # type: ignore[no-untyped-call]


def json_mcap(
    path: Path,
    messages: Iterable[tuple[str, str, bytes, int]],
    *,
    chunk_size: int = 1 << 20,
) -> None:
    """An MCAP of (topic, schema name, raw JSON bytes, log time ns), JSON channels."""
    with path.open("wb") as handle:
        writer = McapWriter(handle, chunk_size=chunk_size, compression=CompressionType.NONE)
        writer.start()
        channels: dict[str, int] = {}
        for topic, schema_name, data, stamp in messages:
            if topic not in channels:
                schema = writer.register_schema(schema_name, "jsonschema", b"{}")
                channels[topic] = writer.register_channel(topic, "json", schema)
            writer.add_message(channels[topic], log_time=stamp, data=data, publish_time=stamp)
        writer.finish()  # type: ignore[no-untyped-call]


def drive_messages(
    ticks: int = 60,
    *,
    dt_ns: int = 50 * MS,
    command: Callable[[int], dict[str, Any]] | None = None,
    state: Callable[[int], dict[str, Any] | None] | None = None,
    stamp: Callable[[int], int] | None = None,
) -> list[tuple[str, str, dict[str, Any], int]]:
    """A short ROS 2 drive (Twist + JointState per tick) with hooks to spoil single ticks."""

    def default_command(k: int) -> dict[str, Any]:
        return twist(0.5, 0.0, 0.3 * math.sin(0.1 * k))

    def default_state(k: int) -> dict[str, Any] | None:
        return joint_state(
            JOINTS, [0.02 * math.sin(0.1 * k)] * 4 + [0.0] * 4, [0.0] * 4 + [5.0] * 4
        )

    command = command or default_command
    state = state or default_state
    stamp = stamp or (lambda k: 1_000 * MS + k * dt_ns)
    out: list[tuple[str, str, dict[str, Any], int]] = []
    for k in range(ticks):
        out.append(("/cmd_vel", "geometry_msgs/msg/Twist", command(k), stamp(k)))
        message = state(k)
        if message is not None:
            out.append(("/joint_states", "sensor_msgs/msg/JointState", message, stamp(k)))
    return out


def ros2_case_file(name: str, messages: Sequence[Any], **options: Any) -> Callable[[Path], Path]:
    def build(folder: Path) -> Path:
        path = folder / name
        ros2_mcap(path, messages, **options)
        return path

    return build


def json_case_file(name: str, messages: Sequence[Any], **options: Any) -> Callable[[Path], Path]:
    def build(folder: Path) -> Path:
        path = folder / name
        json_mcap(path, messages, **options)
        return path

    return build


def json_drive(
    ticks: int = 60,
    *,
    command: Callable[[int], bytes] | None = None,
    state: Callable[[int], bytes | None] | None = None,
) -> list[tuple[str, str, bytes, int]]:
    """A short JSON drive (/wmr/cmd + /wmr/wheels) with hooks to spoil single ticks."""

    def default_command(k: int) -> bytes:
        return json.dumps({"vx": 0.5, "vy": 0.0, "omega": 0.3 * math.sin(0.1 * k)}).encode()

    def default_state(k: int) -> bytes | None:
        body = {"name": list(WHEELS), "steer": [0.0] * 4, "drive": [5.0] * 4}
        return json.dumps(body).encode()

    command = command or default_command
    state = state or default_state
    out: list[tuple[str, str, bytes, int]] = []
    for k in range(ticks):
        stamp = 1_000 * MS + k * 50 * MS
        out.append(("/wmr/cmd", "wmr_limit.ChassisCommand", command(k), stamp))
        message = state(k)
        if message is not None:
            out.append(("/wmr/wheels", "wmr_limit.WheelStates", message, stamp))
    return out


def csv_text(rows: Iterable[str], header: str = "t,vx,vy,omega") -> str:
    return header + "\n" + "".join(row + "\n" for row in rows)


def csv_drive(ticks: int = 60, *, spoil: Callable[[int, list[str]], None] | None = None) -> str:
    """A short CSV drive with wheel columns; ``spoil(k, cells)`` may edit row k's cells."""
    header = ["t", "vx", "vy", "omega"] + [f"steer_{w}" for w in WHEELS]
    header += [f"drive_{w}" for w in WHEELS]
    rows = []
    for k in range(ticks):
        cells = [repr(round(1.0 + 0.05 * k, 9)), "0.5", "0.0", repr(0.3 * math.sin(0.1 * k))]
        cells += ["0.0"] * 4 + ["5.0"] * 4
        if spoil is not None:
            spoil(k, cells)
        rows.append(",".join(cells))
    return ",".join(header) + "\n" + "\n".join(rows) + "\n"


def written_log(
    name: str,
    kind: str,
    *,
    commands: Sequence[CommandSample] | None = None,
    states: Sequence[WheelSample] | None = None,
    **options: Any,
) -> Callable[[Path], Path]:
    """A log written by :mod:`wmr_limit.io.writers` (``kind`` csv, json or ros2)."""

    def build(folder: Path) -> Path:
        c, s = short_log()
        path = folder / name
        write: Callable[..., None] = {
            "csv": writers.write_log_csv,
            "json": writers.write_log_mcap_json,
            "ros2": writers.write_log_mcap_ros2,
        }[kind]
        write(
            path,
            ROBOT,
            commands if commands is not None else c,
            states if states is not None else s,
            **options,
        )
        return path

    return build


# -- MCAP structure, for targeted damage ---------------------------------------------------------


@dataclass(frozen=True)
class ChunkSpan:
    start: int  # offset of the chunk record
    length: int  # whole record, opcode and length field included
    records_start: int  # first byte of the (uncompressed or compressed) records
    compression_at: int  # offset of the compression string


def chunk_spans(data: bytes) -> list[ChunkSpan]:
    """The chunks of an MCAP file, from its (intact) summary."""
    summary = make_reader(io.BytesIO(data)).get_summary()
    assert summary is not None
    spans = []
    for index in sorted(summary.chunk_indexes, key=lambda i: i.chunk_start_offset):
        start = index.chunk_start_offset
        # opcode 1 + length 8 + start 8 + end 8 + uncompressed size 8 + crc 4 = 37
        compression_length = int.from_bytes(data[start + 37 : start + 41], "little")
        compression_at = start + 41
        records_start = compression_at + compression_length + 8
        spans.append(ChunkSpan(start, index.chunk_length, records_start, compression_at))
    return spans
