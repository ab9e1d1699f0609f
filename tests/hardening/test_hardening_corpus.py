"""A corpus of bad inputs, generated in tmp_path, through ``info``, ``stats`` and ``replay``.

Every case states what each command must do (see :mod:`hardening_corpus` for the contract):
a one-line error (exit 2) whose text names the file and the fix, or a recovery (exit 0)
whose warning counts what was lost.  The counts per kind are in docs/reliability.md, and
:func:`test_reliability_doc_lists_what_the_suite_runs` keeps them true.
"""

from __future__ import annotations

import json
import math
import random
import re
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from hardening_corpus import (
    JOINTS,
    MS,
    OK,
    ROBOT,
    SAMPLES,
    STEER_JOINTS,
    WHEELS,
    Case,
    bytes_file,
    check_error,
    chunk_spans,
    copy_of,
    csv_drive,
    csv_text,
    documented_counts,
    drive_messages,
    invoke,
    joint_state,
    json_case_file,
    json_drive,
    ros2_case_file,
    run_case,
    short_log,
    text_file,
    twist,
    written_log,
)

from wmr_limit.io.base import CommandSample, WheelSample
from wmr_limit.io.writers import Compression

FIG9_JSON = SAMPLES / "fig9.mcap"
FIG9_ROS2 = SAMPLES / "fig9_ros2.mcap"
FIG9_CSV = SAMPLES / "fig9.csv"

#: Truncation points are every CUT_STEP bytes over the whole file (plus the first bytes and
#: the last ones, where the magic, the footer and the summary are).
CUT_STEP = 2500
#: Flipped-byte cases per sample MCAP (each run with and without --validate-crc).
FLIPS_PER_FILE = 10

ERROR = r"."  # an error line; its shape is checked by check_error


def err(pattern: str) -> dict[int, str | None]:
    return {2: pattern}


def ok(pattern: str | None = None) -> dict[int, str | None]:
    return {0: pattern}


def same_error(
    kind: str, name: str, build: Callable[[Path], Path], pattern: str, **options: Any
) -> Case:
    """A case that info and stats (and so replay) reject with the same error."""
    expect = err(pattern)
    return Case(kind, name, build, expect, expect, **options)


# -- the corpus ---------------------------------------------------------------------------------


def empty_and_not_a_log() -> list[Case]:
    empty = err("the file is empty")
    rng = random.Random(1)
    garbage = bytes(rng.randrange(256) for _ in range(4096))
    cases = [
        Case("empty", name, bytes_file(name, b""), empty, empty)
        for name in ("empty.mcap", "empty.csv", "empty")
    ]
    cases += [
        same_error(
            "empty",
            "blank-lines.csv",
            text_file("blank.csv", "\n\n   \n"),
            "no 't' column",
        ),
        same_error(
            "not-a-log",
            "garbage.mcap",
            bytes_file("garbage.mcap", b"\x01" + garbage),
            "does not start with the MCAP magic",
        ),
        same_error(
            "not-a-log",
            "garbage.bin",
            bytes_file("garbage.bin", b"\x01" + garbage),
            "not a log wmr-limit can read",
        ),
        same_error(
            "not-a-log",
            "sqlite.db3",
            bytes_file("bag.db3", b"SQLite format 3\x00" + garbage),
            "rosbag2 database that SQLite cannot open.*re-copy it",
        ),
        same_error(
            "not-a-log",
            "zstd-file",
            bytes_file("log.mcap.zst", b"\x28\xb5\x2f\xfd" + garbage),
            "zstd -d",
        ),
        same_error(
            "not-a-log",
            "text-without-t",
            text_file("notes.csv", "time,speed\n1,2\n"),
            r"no command columns \(found: time, speed\)",
        ),
        same_error(
            "not-a-log",
            "escape-codes-in-header",
            text_file("esc.csv", "\x1b[31mred,\x1b]0;title\x07\n1,2\n"),
            r"first row \(\\x1b.*has no 't' column",
        ),
        same_error(
            "not-a-log",
            "latin-1-csv",
            bytes_file("latin1.csv", b"t,vx,vy,omega\n0,1,0,0 # caf\xe9\n"),
            "not UTF-8 text.*save the CSV as UTF-8",
        ),
        same_error(
            "not-a-log",
            "nul-in-csv",
            bytes_file("nul.csv", b"t,vx,vy,omega\n0,1,0\x00,0\n"),
            "not a log wmr-limit can read",
        ),
        same_error(
            "not-a-log",
            "missing-file",
            lambda folder: folder / "nope.mcap",
            "no such file",
        ),
        Case(
            "not-a-log",
            "empty-folder",
            lambda folder: _mkdir(folder / "bag"),
            err("rosbag2 bag with a metadata.yaml"),
            err("folder has no logs .* it holds nothing"),
        ),
        same_error(
            "not-a-log",
            "metadata-only",
            lambda folder: _metadata_only(folder),
            "holds no .mcap files",
        ),
    ]
    return cases


def _mkdir(path: Path) -> Path:
    path.mkdir()
    return path


def _metadata_only(folder: Path) -> Path:
    bag = _mkdir(folder / "bag")
    (bag / "metadata.yaml").write_text("rosbag2_bagfile_information:\n  storage_identifier: mcap\n")
    return bag


def misnamed() -> list[Case]:
    as_csv = ok("holds CSV text; read as CSV")
    as_mcap = ok("holds MCAP; read as MCAP")
    return [
        Case("misnamed", "csv-named-mcap", copy_of(FIG9_CSV, "log.mcap"), as_csv, OK),
        Case("misnamed", "json-mcap-named-csv", copy_of(FIG9_JSON, "log.csv"), as_mcap, OK),
        Case("misnamed", "ros2-mcap-named-csv", copy_of(FIG9_ROS2, "bag.csv"), as_mcap, OK),
        Case("misnamed", "csv-named-txt", copy_of(FIG9_CSV, "log.txt"), as_csv, OK),
    ]


def _cuts(size: int) -> list[int]:
    return sorted({*range(1, 12), *range(CUT_STEP, size, CUT_STEP), *range(size - 40, size, 3)})


def truncated() -> list[Case]:
    cases = []
    for source in (FIG9_JSON, FIG9_ROS2):
        data = source.read_bytes()
        for index, cut in enumerate(_cuts(len(data))):
            recovered = (
                rf"truncated at byte {cut}\b.*"
                rf"(read \d+ messages; the rest is lost|all \d+ messages were read)"
            )
            either = {0: recovered, 2: r"no command topic .*truncated\?"}
            cases.append(
                Case(
                    "truncated",
                    f"{source.name}@{cut}",
                    bytes_file(source.name, data[:cut]),
                    either,
                    either,
                    replay_too=index % 4 == 0,  # replay writes a run: a sample of the cuts
                )
            )
    return cases


def flipped() -> list[Case]:
    """Bytes flipped inside chunk records (which the chunk CRC covers)."""
    cases = []
    for source in (FIG9_JSON, FIG9_ROS2):
        data = source.read_bytes()
        spans = chunk_spans(data)
        rng = random.Random(source.name)
        for k in range(FLIPS_PER_FILE):
            span = spans[k % len(spans)]
            damaged = bytearray(data)
            count = 1 + k % 3
            for _ in range(count):
                at = rng.randrange(span.records_start, span.start + span.length)
                damaged[at] ^= rng.randrange(1, 256)
            build = bytes_file(source.name, bytes(damaged))
            # The summary is intact: info reads it, so info cannot see the damage.
            name = f"{source.name}#{k}"
            cases.append(
                Case(
                    "flipped",
                    name,
                    build,
                    OK,
                    {0: "CRC mismatch .*read what decodes", 2: ERROR},
                )
            )
            cases.append(
                Case(
                    "flipped-validate-crc",
                    name,
                    build,
                    OK,
                    err(r"CRC mismatch .*re-copy or re-record"),
                    args=("--validate-crc",),
                )
            )
    return cases


def compression() -> list[Case]:
    def renamed(compression: Compression, replacement: bytes) -> Callable[[Path], Path]:
        def build(folder: Path) -> Path:
            commands, states = short_log()
            from wmr_limit.io import writers

            path = folder / f"{compression}.mcap"
            writers.write_log_mcap_ros2(
                path, ROBOT, commands, states, compression=compression, chunk_size=2048
            )
            data = bytearray(path.read_bytes())
            span = chunk_spans(bytes(data))[1]
            at = span.compression_at
            assert data[at : at + len(compression)] == compression.encode()
            data[span.compression_at : span.compression_at + len(replacement)] = replacement
            path.write_bytes(bytes(data))
            return path

        return build

    def garbled(folder: Path) -> Path:
        commands, states = short_log()
        from wmr_limit.io import writers

        path = folder / "zstd.mcap"
        writers.write_log_mcap_ros2(
            path, ROBOT, commands, states, compression="zstd", chunk_size=2048
        )
        data = bytearray(path.read_bytes())
        span = chunk_spans(bytes(data))[2]
        data[span.records_start + 4 : span.records_start + 24] = b"\xa5" * 20
        path.write_bytes(bytes(data))
        return path

    unknown = err(r"chunk compression '(lzX|zstX)' is not supported .*re-encode")
    return [
        # info decodes the first joint states for their names, and meets the chunk too.
        Case("compression", "lz4-renamed", renamed("lz4", b"lzX"), unknown, unknown),
        Case("compression", "zstd-renamed", renamed("zstd", b"zstX"), unknown, unknown),
        Case(
            "compression",
            "zstd-garbled",
            garbled,
            OK,
            ok(r"cannot decompress the chunk .*its messages are lost"),
        ),
    ]


def topics() -> list[Case]:
    commands_only = [m for m in drive_messages() if m[0] == "/cmd_vel"]
    states_only = [m for m in drive_messages() if m[0] == "/joint_states"]
    moved = [(("/js" if t == "/joint_states" else t), *rest) for t, *rest in drive_messages()]
    newline_topic = [("/a\nb", *rest) for _, *rest in commands_only]
    no_cmd = err(r"no command topic '/cmd_vel' in the log; it has /joint_states")
    return [
        Case("topics", "no-command-topic", ros2_case_file("a.mcap", states_only), no_cmd, no_cmd),
        same_error(
            "topics",
            "other-command-topic-given",
            ros2_case_file("a.mcap", drive_messages()),
            "no command topic '/nope'.*--cmd-topic",
            args=("--cmd-topic", "/nope"),
            info_args=("--cmd-topic", "/nope"),
        ),
        Case(
            "topics",
            "no-state-topic-sim",
            ros2_case_file("a.mcap", commands_only),
            ok("wheel states: none"),
            OK,
        ),
        Case(
            "topics",
            "no-state-topic-log",
            ros2_case_file("a.mcap", commands_only),
            ok("wheel states: none"),
            err("--state log needs measured wheel states.*--state sim"),
            args=("--state", "log"),
        ),
        same_error(
            "topics",
            "state-topic-given-missing",
            ros2_case_file("a.mcap", drive_messages()),
            "no wheel-state topic '/nope'.*--state-topic",
            args=("--state-topic", "/nope"),
            info_args=("--state-topic", "/nope"),
        ),
        Case(
            "topics",
            "states-on-another-topic",
            ros2_case_file("a.mcap", moved),
            ok("no wheel states read: topic '/joint_states' is not in the log, but /js"),
            ok("no wheel states read: topic '/joint_states' is not in the log, but /js"),
        ),
        same_error(
            "topics",
            "newline-in-topic-name",
            ros2_case_file("a.mcap", newline_topic),
            r"no command topic '/cmd_vel'.*/a\\nb",
        ),
        same_error(
            "topics",
            "json-no-command-topic",
            json_case_file("j.mcap", [m for m in json_drive() if m[0] == "/wmr/wheels"]),
            r"no command topic '/wmr/cmd' in the log; it has /wmr/wheels",
        ),
        same_error(
            "topics",
            "json-no-command-topic-given",
            json_case_file("j.mcap", json_drive()),
            r"no command topic '/nope' in the log; it has /wmr/cmd",
            args=("--cmd-topic", "/nope"),
            info_args=("--cmd-topic", "/nope"),
        ),
    ]


def types() -> list[Case]:
    def retyped(topic: str, type_name: str, message: dict[str, Any]) -> Callable[[Path], Path]:
        messages = [
            (t, type_name, message, stamp) if t == topic else (t, kind, m, stamp)
            for t, kind, m, stamp in drive_messages()
        ]
        return ros2_case_file("a.mcap", messages)

    def damaged_schema(folder: Path) -> Path:
        path = ros2_case_file("a.mcap", drive_messages())(folder)
        data = path.read_bytes()
        spoilt = data.replace(b"geometry_msgs/Vector3 linear", b"geometry_msgs6Vector3 linear")
        assert spoilt != data
        path.write_bytes(spoilt)
        return path

    string = {"data": "hello"}
    js = joint_state(JOINTS, [0.0] * 8, [0.0] * 8)
    return [
        same_error(
            "types",
            "string-on-cmd_vel",
            retyped("/cmd_vel", "std_msgs/msg/String", string),
            "command topic '/cmd_vel' carries std_msgs/msg/String, cdr, expected",
        ),
        same_error(
            "types",
            "jointstate-on-cmd_vel",
            retyped("/cmd_vel", "sensor_msgs/msg/JointState", js),
            "carries sensor_msgs/msg/JointState.*the log has no topic of that type",
        ),
        same_error(
            "types",
            "twist-on-joint_states",
            retyped("/joint_states", "geometry_msgs/msg/Twist", twist(1.0)),
            "wheel-state topic '/joint_states' carries geometry_msgs/msg/Twist",
        ),
        Case(
            "types",
            "json-wheels-schema-on-cmd",
            json_case_file(
                "j.mcap",
                [
                    (t, "wmr_limit.WheelStates" if t == "/wmr/cmd" else s, d, stamp)
                    for t, s, d, stamp in json_drive()
                ],
            ),
            err("command topic '/wmr/cmd' carries wmr_limit.WheelStates, json"),
            err("command topic '/wmr/cmd' carries wmr_limit.WheelStates, json"),
        ),
        Case(
            "types",
            "damaged-schema-text",
            damaged_schema,
            # info reads names and counts, not command payloads; the summary's CRC notes
            # that the file was edited.
            ok("summary section's CRC does not match"),
            err("cannot parse the message definition of geometry_msgs/msg/Twist"),
        ),
    ]


def joints() -> list[Case]:
    other = [f"j{i}" for i in range(8)]
    renamed = drive_messages(state=lambda k: joint_state(other, [0.0] * 8, [1.0] * 8))
    steer_only = drive_messages(state=lambda k: joint_state(STEER_JOINTS, [0.1] * 4, [0.0] * 4))
    uneven_some = drive_messages(
        state=lambda k: joint_state(JOINTS, [0.0] * (7 if k % 10 == 3 else 8), [1.0] * 8)
    )
    uneven_all = drive_messages(state=lambda k: joint_state(JOINTS, [0.0] * 7, [1.0] * 8))
    empty_arrays = drive_messages(state=lambda k: joint_state(JOINTS, [], []))
    no_joint = err(r"no joints .* in the first \d+ messages; joints seen: j0, .*steer_joint")
    skipped_6 = ok(r"skipped 6 messages on /joint_states: JointState arrays differ in length")
    skipped_60 = ok(r"skipped 60 messages on /joint_states: JointState arrays differ in length")
    wheel_names = [*WHEELS[:3], "spare"]
    json_unknown = json_drive(
        state=lambda k: json.dumps(
            {"name": wheel_names, "steer": [0.0] * 4, "drive": [0.0] * 4}
        ).encode()
    )
    json_uneven = json_drive(
        state=lambda k: json.dumps(
            {"name": list(WHEELS), "steer": [0.0] * (3 if k < 5 else 4), "drive": [0.0] * 4}
        ).encode()
    )
    robot_other_joints = _paper_toml().replace('"fl_steer_joint"', '"x"')
    return [
        Case("joints", "none-configured", ros2_case_file("a.mcap", renamed), OK, no_joint),
        Case(
            "joints",
            "drive-joints-missing",
            ros2_case_file("a.mcap", steer_only),
            ok("fl drive: fl_drive_joint \\[MISSING\\]"),
            err(r"no joints fl_drive_joint, .* in the first 60 messages"),
        ),
        Case("joints", "some-arrays-uneven", ros2_case_file("a.mcap", uneven_some), OK, skipped_6),
        Case("joints", "all-arrays-uneven", ros2_case_file("a.mcap", uneven_all), OK, skipped_60),
        Case(
            "joints",
            "all-arrays-uneven-log",
            ros2_case_file("a.mcap", uneven_all),
            OK,
            err("--state log needs measured wheel states"),
            args=("--state", "log"),
        ),
        Case("joints", "empty-arrays", ros2_case_file("a.mcap", empty_arrays), OK, OK),
        Case(
            "joints",
            "robot-joint-not-in-log",
            ros2_case_file("a.mcap", drive_messages()),
            ok(r"fl steer: x \[MISSING\]"),
            err(r"no joints x in the first 60 messages.*set steer_joint and drive_joint"),
            robot=robot_other_joints,
        ),
        Case(
            "joints",
            "json-unknown-wheel",
            json_case_file("j.mcap", json_unknown),
            OK,
            err(r"wheel name\(s\) spare are not wheels of the robot"),
        ),
        Case(
            "joints",
            "json-uneven-arrays",
            json_case_file("j.mcap", json_uneven),
            OK,
            ok(r"skipped 5 messages on /wmr/wheels: arrays differ in length"),
        ),
    ]


def _paper_toml() -> str:
    from wmr_limit.robot import robot_to_toml

    return robot_to_toml(ROBOT)


def values() -> list[Case]:
    def ros2_command(value: float, field: str = "vx") -> Callable[[Path], Path]:
        def command(k: int) -> dict[str, object]:
            if k % 20 != 7:
                return twist(0.5)
            return twist(value) if field == "vx" else twist(0.5, 0.0, value)

        return ros2_case_file("a.mcap", drive_messages(command=command))

    def ros2_steer(value: float) -> Callable[[Path], Path]:
        def state(k: int) -> dict[str, object]:
            steer = [value if k % 20 == 7 else 0.0] + [0.0] * 3
            return joint_state(JOINTS, steer + [0.0] * 4, [0.0] * 4 + [5.0] * 4)

        return ros2_case_file("a.mcap", drive_messages(state=state))

    def json_command(text: str) -> Callable[[Path], Path]:
        def command(k: int) -> bytes:
            vx = text if k % 20 == 7 else "0.5"
            return f'{{"vx": {vx}, "vy": 0.0, "omega": 0.1}}'.encode()

        return json_case_file("j.mcap", json_drive(command=command))

    def csv_cell(column: int, text: str) -> Callable[[Path], Path]:
        def spoil(k: int, cells: list[str]) -> None:
            if k == 7:
                cells[column] = text

        return text_file("log.csv", csv_drive(spoil=spoil))

    nonfinite_cmd = ok(r"skipped 3 messages on /cmd_vel: non-finite command value")
    beyond_cmd = ok(r"skipped 3 messages on /cmd_vel: command value beyond \+-1e\+20")
    infinite_state = ok(r"skipped 3 messages on /joint_states: infinite wheel value")
    beyond_state = ok(r"skipped 3 messages on /joint_states: wheel value beyond \+-1000 rad")
    csv_not_finite = err(r"line 9, column '(vx|omega|steer_fl)': value .* is not finite")
    return [
        Case("values", "ros2-nan-command", ros2_command(math.nan), OK, nonfinite_cmd),
        Case("values", "ros2-inf-omega", ros2_command(math.inf, "omega"), OK, nonfinite_cmd),
        # 1e9 m/s is absurd but finite: it is what the log says, replayed as given.
        Case("values", "ros2-1e9-command", ros2_command(1e9), OK, ok(None)),
        Case("values", "ros2-1e30-command", ros2_command(1e30), OK, beyond_cmd),
        Case("values", "ros2-max-float-omega", ros2_command(1.7e308, "omega"), OK, beyond_cmd),
        Case("values", "ros2-nan-steer", ros2_steer(math.nan), OK, ok(None)),
        Case("values", "ros2-inf-steer", ros2_steer(-math.inf), OK, infinite_state),
        Case("values", "ros2-1e4-rad-steer", ros2_steer(1e4), OK, beyond_state),
        Case(
            "values",
            "ros2-1e4-rad-steer-log",
            ros2_steer(1e4),
            OK,
            beyond_state,
            args=("--state", "log"),
        ),
        Case(
            "values",
            "json-NaN-token",
            json_command("NaN"),
            OK,
            ok(r"skipped 3 messages on /wmr/cmd: non-finite command value"),
        ),
        Case(
            "values",
            "json-null-command",
            json_command("null"),
            OK,
            ok(r"skipped 3 messages on /wmr/cmd: vx, vy and omega must be numbers"),
        ),
        Case(
            "values",
            "json-huge-integer",
            json_command("1" + "0" * 400),
            OK,
            ok(r"skipped 3 messages on /wmr/cmd: cannot decode"),
        ),
        Case("values", "json-1e9-command", json_command("1e9"), OK, ok(None)),
        Case("values", "csv-nan-vx", csv_cell(1, "nan"), csv_not_finite, csv_not_finite),
        Case("values", "csv-inf-omega", csv_cell(3, "-inf"), csv_not_finite, csv_not_finite),
        Case("values", "csv-nan-steer", csv_cell(4, "NaN"), csv_not_finite, csv_not_finite),
        Case("values", "csv-1e9-vx", csv_cell(1, "1e9"), OK, OK),
        same_error(
            "values",
            "csv-1e30-vx",
            csv_cell(1, "1e30"),
            r"line 9, column 'vx': value 1e30 is beyond \+-1e\+20",
        ),
        same_error(
            "values",
            "csv-1e4-rad-steer",
            csv_cell(4, "1e4"),
            r"column 'steer_fl': steering angle 1e4 is beyond \+-1000 rad",
        ),
        same_error(
            "values",
            "csv-not-a-number",
            csv_cell(2, "fast"),
            r"line 9, column 'vy': 'fast' is not a number",
        ),
        Case(
            "values",
            "csv-newline-in-cell",
            csv_cell(2, '"0.1\n2"'),
            # The quoted cell runs over two lines; the error names the line it ends on.
            err(r"line 10, column 'vy': '0.1\\n2' is not a number"),
            err(r"line 10, column 'vy': '0.1\\n2' is not a number"),
        ),
    ]


def timestamps() -> list[Case]:
    commands, states = short_log()
    far = CommandSample(1e9, 0.5, 0.0, 0.0)

    def backwards_across_chunks(k: int) -> int:
        return 1_000 * MS + k * 50 * MS - (200 * MS if k == 40 else 0)

    duplicate_rows = csv_text([f"{1 + 0.05 * (k // 2):.2f},0.5,0,{0.01 * k}" for k in range(40)])
    ns_rows = csv_text([f"{1_700_000_000_000_000_000 + k * 50_000_000},0.5,0,0" for k in range(5)])
    return [
        same_error(
            "timestamps",
            "csv-backwards",
            text_file("log.csv", csv_text(["1.0,0.5,0,0", "1.05,0.5,0,0", "1.02,0.5,0,0"])),
            r"line 4, column 't': t = 1.02 s is earlier than the row before.*sort the rows",
        ),
        Case(
            "timestamps",
            "mcap-backwards-across-chunks",
            ros2_case_file("a.mcap", drive_messages(stamp=backwards_across_chunks), chunk_size=512),
            OK,
            ok(r"skipped 1 messages on /cmd_vel: log time earlier than the message before"),
        ),
        Case(
            "timestamps",
            "mcap-backwards-in-a-chunk",
            # Within a chunk messages are read in log-time order: nothing is lost.
            ros2_case_file("a.mcap", drive_messages(stamp=backwards_across_chunks)),
            OK,
            ok(None),
        ),
        Case(
            "timestamps",
            "csv-duplicates",
            text_file("log.csv", duplicate_rows),
            OK,
            ok(r"20 commands share a timestamp with another; the last one is used"),
        ),
        Case(
            "timestamps",
            "mcap-duplicates",
            ros2_case_file("a.mcap", drive_messages(stamp=lambda k: 1_000 * MS + (k // 3) * MS)),
            OK,
            ok(r"40 commands share a timestamp with another; the last one is used"),
        ),
        Case(
            "timestamps",
            "mcap-far-future",
            written_log("far.mcap", "ros2", commands=[*commands, far], states=states),
            OK,
            err(r"commands span 1e\+09 s .*a timestamp is probably wrong"),
        ),
        Case(
            "timestamps",
            "csv-far-future",
            written_log("far.csv", "csv", commands=[*commands, far], states=states),
            OK,
            err(r"commands span 1e\+09 s .*a timestamp is probably wrong"),
        ),
        same_error(
            "timestamps",
            "csv-nanoseconds",
            text_file("ns.csv", ns_rows),
            r"line 2, column 't': t = \d+ is beyond \+-1e\+11 s; give t in seconds",
        ),
        Case(
            "timestamps",
            "csv-negative-times",
            text_file("neg.csv", csv_text([f"{-5 + 0.05 * k:.2f},0.5,0,0" for k in range(40)])),
            OK,
            ok(None),
        ),
    ]


def tiny() -> list[Case]:
    one_cmd = [CommandSample(2.0, 0.5, 0.0, 0.1)]
    one_state = [WheelSample(2.0, (0.0,) * 4, (1.0,) * 4)]
    no_commands = err("no desired commands found; check the command topic")
    return [
        Case("tiny", "csv-one-command", text_file("one.csv", csv_text(["2.0,0.5,0,0.1"])), OK, OK),
        Case(
            "tiny",
            "ros2-one-command",
            written_log("one.mcap", "ros2", commands=one_cmd, states=[]),
            OK,
            OK,
        ),
        Case(
            "tiny",
            "json-one-command",
            written_log("one.mcap", "json", commands=one_cmd, states=[]),
            OK,
            OK,
        ),
        same_error(
            "tiny",
            "ros2-one-state-no-command",
            ros2_case_file("one.mcap", [m for m in drive_messages(1) if m[0] != "/cmd_vel"]),
            r"no command topic '/cmd_vel'",
        ),
        Case(
            "tiny",
            "json-one-state-no-command",
            written_log("one.mcap", "json", commands=[], states=one_state),
            OK,
            no_commands,
        ),
        Case("tiny", "csv-header-only", text_file("h.csv", "t,vx,vy,omega\n"), OK, no_commands),
    ]


def gaps() -> list[Case]:
    commands, states = short_log(2.0)
    later = [c._replace(t=c.t + 300.0) for c in commands]
    later_states = [s._replace(t=s.t + 300.0) for s in states]
    # 300 s at 20 Hz between the two bursts, minus the 0.5 s the last command is held.
    stale = round((300.0 - 2.0) / 0.05) - 10
    return [
        Case(
            "gaps",
            "mcap-five-minutes",
            written_log(
                "gap.mcap", "ros2", commands=[*commands, *later], states=[*states, *later_states]
            ),
            ok(r"span       301\.950 s"),
            ok(rf"{stale} ticks had no command newer than 0.5 s; the command was taken as zero"),
        ),
        Case(
            "gaps",
            "csv-five-minutes-log",
            written_log(
                "gap.csv", "csv", commands=[*commands, *later], states=[*states, *later_states]
            ),
            OK,
            ok(
                rf"{stale} ticks had no wheel state newer than 0.5 s; the last known state was used"
            ),
            args=("--state", "log"),
        ),
    ]


def csv_layout() -> list[Case]:
    only_t = csv_text(["1.0,0.5,0,0", "1.05,,,", "1.1,0.5,0,0", "1.15,,,"])
    return [
        same_error(
            "csv",
            "short-row",
            text_file("log.csv", csv_text(["1.0,0.5,0,0", "1.05,0.5,0"])),
            r"line 3: the row has 3 cells, the header 4 columns",
        ),
        same_error(
            "csv",
            "duplicate-column",
            text_file("log.csv", csv_text(["1,2,3,4,5"], header="t,vx,vy,omega,vx")),
            r"column 'vx' appears twice",
        ),
        same_error(
            "csv",
            "missing-omega",
            text_file("log.csv", csv_text(["1,2,3"], header="t,vx,vy")),
            r"missing command column\(s\) omega",
        ),
        same_error(
            "csv",
            "unknown-wheel-column",
            text_file("log.csv", csv_text(["1,2,3,4,5"], header="t,vx,vy,omega,steer_xx")),
            r"column\(s\) steer_xx name wheels the robot does not have",
        ),
        same_error(
            "csv",
            "partial-command",
            text_file("log.csv", csv_text(["1.0,0.5,,0"])),
            r"column 'vy': the row has a command but this cell is empty",
        ),
        Case(
            "csv",
            "rows-with-only-t",
            text_file("log.csv", only_t),
            OK,
            ok(r"skipped 2 rows with only t \(first at line 3\)"),
        ),
        same_error(
            "csv",
            "unterminated-quote",
            text_file("log.csv", 't,vx,vy,omega\n1.0,0.5,0,0\n1.1,"0.5,0,0\n'),
            r"line 3: the row has 2 cells|not valid CSV|is not a number",
        ),
    ]


def robots() -> list[Case]:
    base = _paper_toml()
    wheel = '[[wheels]]\nname = "{n}"\nposition = [{x}, {y}]\nradius = 0.1\n'
    limits = "[limits]\nsteer_rate = 1.5\nsteer_accel = 15.0\n"

    def two(a: str = "a", b: str = "b", pa: str = "1, 0", pb: str = "-1, 0") -> str:
        return wheel.format(n=a, x=pa.split(",")[0], y=pa.split(",")[1]) + wheel.format(
            n=b, x=pb.split(",")[0], y=pb.split(",")[1]
        )

    mistakes = {
        "not-toml": ("period = = 0.05\n", r"not valid TOML"),
        "empty": ("", r"key 'period': missing"),
        "period-zero": (base.replace("period = 0.05", "period = 0"), r"key 'period'.*positive"),
        "period-nan": (base.replace("period = 0.05", "period = nan"), r"key 'period'"),
        "period-ms": (base.replace("period = 0.05", "period = 50"), r"between 1e-06 and 10 s"),
        "period-string": (base.replace("period = 0.05", 'period = "0.05"'), r"must be a number"),
        "unknown-key": ("periood = 1\n" + base, r"key 'periood': unknown key"),
        "newline-in-key": ('"a\\nb" = 1\n' + base, r"key 'a\\nb': unknown key"),
        "unknown-limit": (
            base.replace("[limits]", "[limits]\nsteer_speed = 2"),
            "limits.steer_speed",
        ),
        "limits-not-table": (
            "period = 0.05\nlimits = 3\n" + two(),
            r"key 'limits': must be a table",
        ),
        "no-limits": ("period = 0.05\n" + two(), r"steer_rate.*missing; set steer_rate"),
        "rate-zero": (
            base.replace("steer_rate = 1.5707963267948966", "steer_rate = 0"),
            r"steer_rate': must be a positive",
        ),
        "rate-inf": (
            base.replace("steer_rate = 1.5707963267948966", "steer_rate = inf"),
            r"positive finite",
        ),
        "rate-bool": (
            base.replace("steer_rate = 1.5707963267948966", "steer_rate = true"),
            r"must be a number, got True",
        ),
        "wheel-speed-negative": (
            base.replace("[limits]", "[limits]\nwheel_speed = -1"),
            r"wheel_speed': must be a positive",
        ),
        "no-wheels": ("period = 0.05\n" + limits, r"key 'wheels': no \[\[wheels\]\] found"),
        "wheels-table": (
            "period = 0.05\n" + limits + "[wheels]\nname = 'a'\n",
            r"no \[\[wheels\]\] found",
        ),
        "wheels-numbers": (
            "period = 0.05\nwheels = [1, 2]\n" + limits,
            r"wheels\[0\]': must be a table",
        ),
        "one-wheel": ("period = 0.05\n" + limits + wheel.format(n="a", x=1, y=0), r"at least two"),
        "duplicate-names": (
            "period = 0.05\n" + limits + two("a", "a"),
            r"duplicate wheel name 'a'",
        ),
        "comma-in-name": (
            "period = 0.05\n" + limits + two("a,b", "c"),
            r"wheel name 'a,b' may hold only",
        ),
        "newline-in-name": (
            "period = 0.05\n" + limits + two("a\\nb", "c"),
            r"wheel name 'a\\nb' may hold only",
        ),
        "name-missing": (
            base.replace('name = "fl"\n', ""),
            r"wheels\[0\].name': every wheel needs a name",
        ),
        "name-number": (base.replace('name = "fl"', "name = 3"), r"every wheel needs a name"),
        "same-position": (
            "period = 0.05\n" + limits + two(pa="1, 0", pb="1, 0"),
            r"at the same position",
        ),
        "position-three": (
            base.replace("position = [0.3, 0.25]", "position = [0.3, 0.25, 1]"),
            r"must be \[x, y\]",
        ),
        "position-string": (
            base.replace("position = [0.3, 0.25]", 'position = "front"'),
            r"must be \[x, y\]",
        ),
        "position-inf": (
            base.replace("position = [0.3, 0.25]", "position = [inf, 0.25]"),
            r"position': must be two finite numbers",
        ),
        "position-km": (
            base.replace("position = [0.3, 0.25]", "position = [3e5, 0.25]"),
            r"within \+-1000 m",
        ),
        "radius-negative": (
            base.replace("radius = 0.1", "radius = -0.1", 1),
            r"radius': wheel radius must be a positive",
        ),
        "radius-missing": (base.replace("radius = 0.1   # m\n", "", 1), r"radius': missing"),
        "joint-empty": (
            base.replace('steer_joint = "fl_steer_joint"', 'steer_joint = ""'),
            r"steer_joint': must be a non-empty string",
        ),
        "joint-number": (
            base.replace('steer_joint = "fl_steer_joint"', "steer_joint = 5"),
            r"steer_joint': must be a non-empty string",
        ),
        "reference-string": (
            base.replace("reference_point = [0.0, 0.0]", 'reference_point = "o"'),
            r"reference_point': must be \[x, y\]",
        ),
        "reference-far": (
            base.replace("reference_point = [0.0, 0.0]", "reference_point = [1e300, 0]"),
            r"reference_point': must be two finite numbers",
        ),
        "length-scale-negative": (
            base.replace("length_scale = ", "length_scale = -", 1),
            r"length_scale': must be a positive length",
        ),
        "length-scale-huge": (
            re.sub(r"length_scale = [0-9.]+", "length_scale = 1e300", base),
            r"length_scale': must be a positive length in m \(at most 1000\)",
        ),
        "duplicate-key": ("period = 0.05\nperiod = 0.1\n" + limits + two(), r"not valid TOML"),
        "name-table": (
            "name = {a = 1}\n" + base.split("\n", 1)[1],
            r"key 'name': must be a string",
        ),
    }
    cases = []
    for name, (text, pattern) in mistakes.items():
        assert text != base, name  # every edit above must apply
        expect = err(pattern)
        cases.append(
            Case(
                "robot",
                name,
                copy_of(FIG9_CSV, "fig9.csv"),
                expect,
                expect,
                robot=text,
                names_file=False,  # the error names the robot file (checked below)
                extra={"robot_pattern": pattern},
            )
        )
    return cases


def corpus() -> list[Case]:
    return [
        *empty_and_not_a_log(),
        *misnamed(),
        *truncated(),
        *flipped(),
        *compression(),
        *topics(),
        *types(),
        *joints(),
        *values(),
        *timestamps(),
        *tiny(),
        *gaps(),
        *csv_layout(),
        *robots(),
    ]


CASES = corpus()


# -- the tests ----------------------------------------------------------------------------------


#: Kinds run by a test of their own, which also tallies their outcomes.
AGGREGATED = ("truncated", "flipped", "flipped-validate-crc", "robot")


@pytest.mark.parametrize("case", [c for c in CASES if c.kind not in AGGREGATED], ids=lambda c: c.id)
def test_bad_input(case: Case, tmp_path: Path) -> None:
    run_case(case, tmp_path)


def test_flipped_bytes_in_chunks(tmp_path: Path) -> None:
    """Flipped bytes in chunk records: a CRC warning (or one clear error); an error with
    --validate-crc.  The outcomes are those docs/reliability.md gives."""
    tally: Counter[tuple[str, int]] = Counter()
    for index, case in enumerate(c for c in CASES if c.kind.startswith("flipped")):
        runs = run_case(case, tmp_path / str(index))
        tally[(case.kind, runs["stats"].exit_code)] += 1
    documented = documented_counts()
    for kind in ("flipped", "flipped-validate-crc"):
        count = sum(n for (k, _), n in tally.items() if k == kind)
        assert documented[kind] == (count, tally[(kind, 2)], tally[(kind, 0)]), tally


def test_truncated_everywhere(tmp_path: Path) -> None:
    """MCAP files cut every CUT_STEP bytes: recovered with a count, or one clear error."""
    first_chunk_end = {
        source.name: (lambda span: span.start + span.length)(chunk_spans(source.read_bytes())[0])
        for source in (FIG9_JSON, FIG9_ROS2)
    }
    outcomes: Counter[tuple[str, int]] = Counter()
    for index, case in enumerate(c for c in CASES if c.kind == "truncated"):
        runs = run_case(case, tmp_path / str(index))
        source, cut = case.name.split("@")
        # The channels are defined in the first chunk: before its end nothing is usable;
        # from there on every complete chunk is read.
        expected = 2 if int(cut) < first_chunk_end[source] else 0
        assert runs["stats"].exit_code == expected, (case.id, runs["stats"])
        outcomes[(source, expected)] += 1
    for source in first_chunk_end:
        assert outcomes[(source, 0)] and outcomes[(source, 2)], outcomes
    errors = sum(n for (_, code), n in outcomes.items() if code == 2)
    recovered = sum(n for (_, code), n in outcomes.items() if code == 0)
    assert documented_counts()["truncated"] == (errors + recovered, errors, recovered), outcomes


def test_robot_config_mistakes(tmp_path: Path) -> None:
    """Every kind of robot-file mistake: one line naming the robot file and the key."""
    for index, case in enumerate(c for c in CASES if c.kind == "robot"):
        folder = tmp_path / str(index)
        runs = run_case(case, folder)
        for command, run in runs.items():
            line = check_error(run, folder / "robot.toml", case.extra["robot_pattern"])
            assert command and line


def test_not_utf8_robot_file(tmp_path: Path) -> None:
    robot = tmp_path / "robot.toml"
    robot.write_bytes(b"period = 0.05 # \xff\n")
    for command in ("info", "stats", "replay"):
        run = invoke(command, FIG9_CSV, "--robot", robot)
        check_error(run, robot, "cannot read robot file")


def test_truncated_sample_recovers_counts_exactly(tmp_path: Path) -> None:
    """A cut in the last chunk: the messages of the complete chunks, and the count says so."""
    data = FIG9_ROS2.read_bytes()
    spans = chunk_spans(data)
    cut = spans[-1].start + spans[-1].length // 2
    path = tmp_path / "cut.mcap"
    path.write_bytes(data[:cut])
    run = invoke("stats", path, "--json")
    assert run.exit_code == 0, run
    (stats,) = json.loads(run.stdout).values()
    (warning,) = stats["warnings"][:1]
    read = int(re.search(r"read (\d+) messages", warning).group(1))  # type: ignore[union-attr]
    full = invoke("info", FIG9_ROS2)
    total = sum(int(n) for n in re.findall(r"(\d+) messages", full.stdout))
    assert 0 < read < total
    assert stats["ticks"] > 0


def test_flipped_bytes_in_the_summary_are_caught_by_its_crc(tmp_path: Path) -> None:
    """info must not print counts from a damaged summary: its CRC sends it to a scan."""
    data = bytearray(FIG9_ROS2.read_bytes())
    summary_start = int.from_bytes(data[-8 - 20 : -8 - 12], "little")
    path = tmp_path / "summary.mcap"
    lied = 0
    for offset in range(summary_start + 5, len(data) - 40, 23):
        damaged = bytearray(data)
        damaged[offset] ^= 0x10
        path.write_bytes(bytes(damaged))
        run = invoke("info", path)
        assert run.exit_code == 0, run
        lied += "580 messages" not in run.stdout
        assert "summary section's CRC does not match" in run.stdout, run
    assert lied == 0


@pytest.mark.parametrize("view", [(), ("--markdown",)], ids=["table", "markdown"])
def test_stats_of_a_recovered_log_shows_the_warning(view: tuple[str, ...], tmp_path: Path) -> None:
    """The stats gate (text table, --markdown) must say that data were lost, as replay and
    stats --json do: each warning one stderr line, the gate's result unchanged."""
    data = FIG9_ROS2.read_bytes()
    path = tmp_path / "cut.mcap"
    path.write_bytes(data[: len(data) * 2 // 3])
    run = invoke("stats", path, *view)
    assert run.exit_code == 0, run
    lines = [line for line in run.stderr.splitlines() if line.strip()]
    assert lines, run
    assert all(line.startswith(f"wmr-limit: warning: {path}: ") for line in lines), run
    assert any("truncated at byte" in line and "the rest is lost" in line for line in lines)


def test_reliability_doc_lists_what_the_suite_runs() -> None:
    """docs/reliability.md gives the cases per kind and what stats must do with them.

    Kinds whose every case has one expected outcome are checked here; the others (cuts,
    flips, fuzz) by the tests that run them.
    """
    documented = documented_counts()
    kinds = Counter(c.kind for c in CASES)
    assert set(documented) == {*kinds, "fuzz"}, documented
    for kind, count in kinds.items():
        assert documented[kind][0] == count, (kind, documented[kind], count)
        expected = [set(c.stats) for c in CASES if c.kind == kind]
        if all(len(e) == 1 for e in expected):
            errors = sum(e == {2} for e in expected)
            assert documented[kind] == (count, errors, count - errors), kind


def test_replay_of_a_log_with_negative_times(tmp_path: Path) -> None:
    """CSV logs may start before t = 0; run.json keeps the start exactly (-5 s in ns),
    commands.csv is on the one time base (seconds since the start: from 0), and
    commands.mcap (unsigned log times) is shifted to start at 0, run.json saying by how much."""
    log = tmp_path / "neg.csv"
    log.write_text(csv_text([f"{-5 + 0.05 * k:.2f},0.5,0,0" for k in range(40)]))
    run = invoke("replay", log, "--out", tmp_path / "out", "-q")
    assert run.exit_code == 0, run
    info = json.loads((tmp_path / "out" / "run.json").read_text())
    assert info["start_time_ns"] == -5_000_000_000
    assert info["commands_mcap_time_offset_ns"] == 5_000_000_000
    first = (tmp_path / "out" / "commands.csv").read_text().splitlines()[1]
    assert float(first.split(",")[0]) == 0.0


def test_robot_toml_with_odd_strings_round_trips(tmp_path: Path) -> None:
    """Names with quotes, backslashes and control characters are escaped in the TOML that
    ``wmr-limit robot`` prints and run.json stores, so both read back."""
    text = _paper_toml().replace('name = "paper-4ws"', 'name = "a \\"q\\" \\\\ b\\nc\\u0007"')
    text = text.replace('"fl_steer_joint"', '"fl \\"steer\\""')
    robot = tmp_path / "robot.toml"
    robot.write_text(text)
    printed = invoke("robot", "--robot", robot)
    assert printed.exit_code == 0, printed
    again = tmp_path / "again.toml"
    again.write_text(printed.stdout)
    assert invoke("robot", "--robot", again).stdout == printed.stdout
    run = invoke("replay", FIG9_CSV, "--robot", robot, "--out", tmp_path / "out", "-q")
    assert run.exit_code == 0, run
    assert invoke("stats", tmp_path / "out").exit_code == 0
