"""WPILib data logs: our reader against logs robotpy's wpiutil writes, against the MCAP run of
the same data, against the specification's own examples; our writers read back by wpiutil."""

from __future__ import annotations

import importlib.util
import math
import struct
from pathlib import Path

import numpy as np
import pytest
from frc_logs import OFFSET_S, microseconds, read_records, write_array_log, write_struct_log
from iohelpers import ROBOT, assert_samples_equal, merged
from numpy.testing import assert_allclose

from wmr_limit import batch
from wmr_limit.errors import LogReadError
from wmr_limit.io import writers
from wmr_limit.io._mcap_scan import Problems
from wmr_limit.io._wpilog import RecordScan, parse_control, parse_header, struct_layout
from wmr_limit.io.base import CommandSample, Sample, WheelSample
from wmr_limit.io.detect import open_log
from wmr_limit.io.wpilog import DEFAULT_CMD_ENTRY, DEFAULT_STATE_ENTRY, WpilogReader
from wmr_limit.io.wpilog_writer import OUTPUT_PREFIX, WpilogWriter
from wmr_limit.replay import ReplayOptions, StateSource, replay
from wmr_limit.samples import fig9_log
from wmr_limit.trace import Trace

needs_wpiutil = pytest.mark.skipif(
    importlib.util.find_spec("wpiutil") is None or importlib.util.find_spec("wpimath") is None,
    reason="robotpy-wpiutil and robotpy-wpimath (the frc extra) are not installed",
)
RADII = np.array([w.radius for w in ROBOT.wheels])


def shifted(
    commands: list[CommandSample], states: list[WheelSample]
) -> tuple[list[CommandSample], list[WheelSample]]:
    """The data at the log times the wpiutil logs use (t + OFFSET_S)."""
    return (
        [c._replace(t=c.t + OFFSET_S) for c in commands],
        [s._replace(t=s.t + OFFSET_S) for s in states],
    )


def read(path: Path, **options: object) -> list[Sample]:
    with open_log(path, ROBOT, **options) as log:  # type: ignore[arg-type]
        assert log.format == "wpilog"
        samples = list(log.samples())
        assert log.warnings == [], log.warnings
    return samples


def assert_same_trace(a: Trace, b: Trace) -> None:
    """Two replays agree: every float column to 1e-9 relative, cases and flags exactly."""
    for (name, x), (other, y) in zip(a.columns(), b.columns(), strict=True):
        assert name == other
        if name == "limiter_us":
            continue
        x, y = np.asarray(x), np.asarray(y)
        if x.dtype.kind == "f":
            assert_allclose(x, y, rtol=1e-9, atol=1e-12, err_msg=name)
        else:
            assert (x == y).all(), name


def replay_both(wpilog: Path, mcap: Path, state: StateSource) -> None:
    options = ReplayOptions(state_source=state)
    traces = []
    for path in (wpilog, mcap):
        with open_log(path, ROBOT) as log:
            traces.append(replay(log.samples(), ROBOT, options).trace)
    assert_same_trace(*traces)


# -- against wpiutil and the MCAP run of the same data ----------------------------------------


@needs_wpiutil
@pytest.mark.parametrize("layout", ["struct", "double[]"])
def test_wpiutil_log_reads_as_the_mcap_of_the_same_data(tmp_path: Path, layout: str) -> None:
    commands, states = fig9_log(ROBOT)
    wpilog = tmp_path / "fig9.wpilog"
    write = write_struct_log if layout == "struct" else write_array_log
    write(wpilog, ROBOT, commands, states)
    mcap = tmp_path / "fig9.mcap"
    writers.write_log_mcap_ros2(mcap, ROBOT, *shifted(commands, states))

    got = read(wpilog)
    want = read_mcap(mcap)
    # t: whole microseconds and nanoseconds of the same times; steer bit-exact; drive through
    # m/s and back (drive * r / r), so within an ulp.
    assert [type(s) for s in got] == [type(s) for s in want]
    for a, b in zip(got, want, strict=True):
        assert a.t == pytest.approx(b.t, abs=1e-12)
        if isinstance(a, CommandSample):
            assert a[1:] == b[1:]
        else:
            assert isinstance(b, WheelSample)
            assert a.steer == b.steer
            assert_allclose(a.drive, b.drive, rtol=4e-16, atol=0)
    for state in (StateSource.SIM, StateSource.LOG):
        replay_both(wpilog, mcap, state)


def read_mcap(path: Path) -> list[Sample]:
    with open_log(path, ROBOT) as log:
        return list(log.samples())


@needs_wpiutil
def test_a_command_struct_of_another_layout(tmp_path: Path) -> None:
    """Members found by name in the log's own schema: another order, other members between,
    omega as a float32 (so it comes back float32-rounded)."""
    import wpiutil
    import wpiutil.log
    import wpiutil.wpistruct as ws
    from frc_structs import DriveRequest

    commands = fig9_log(ROBOT)[0][:50]
    path = tmp_path / "cmd.wpilog"
    log = wpiutil.DataLogWriter(str(path))
    log.addStructSchema(DriveRequest, 1)
    entry = wpiutil.log.RawLogEntry(log, "/Drive/Request", "", "struct:DriveRequest", 1)
    for c in commands:
        entry.append(ws.pack(DriveRequest(7, c.omega, -3, c.vy, c.vx)), microseconds(c.t))
    log.flush()
    del entry, log

    with pytest.raises(LogReadError, match=r"no command entry.*could be it: /Drive/Request"):
        WpilogReader(path, ROBOT)
    got = read(path, cmd_topic="/Drive/Request")
    float32 = struct.Struct("<f")
    assert [(s.vx, s.vy) for s in got] == [(c.vx, c.vy) for c in commands]  # type: ignore[union-attr]
    assert [s.omega for s in got] == [  # type: ignore[union-attr]
        float32.unpack(float32.pack(c.omega))[0] for c in commands
    ]


@needs_wpiutil
def test_module_state_2027_velocity_member(tmp_path: Path) -> None:
    from frc_structs import SwerveModuleVelocity

    commands, states = fig9_log(ROBOT)
    path = tmp_path / "log.wpilog"
    write_struct_log(path, ROBOT, commands, states, module_type=SwerveModuleVelocity)
    mcap = tmp_path / "log.mcap"
    writers.write_log_mcap_ros2(mcap, ROBOT, *shifted(commands, states))
    with WpilogReader(path, ROBOT) as reader:
        assert reader.has_wheel_states
        got = [s for s in reader.samples() if isinstance(s, WheelSample)]
    want = [s for s in read_mcap(mcap) if isinstance(s, WheelSample)]
    assert [s.steer for s in got] == [s.steer for s in want]
    assert_allclose([s.drive for s in got], [s.drive for s in want], rtol=4e-16)


@needs_wpiutil
def test_our_writers_read_back_by_wpiutil(tmp_path: Path) -> None:
    import wpiutil.wpistruct as ws
    from wpimath.kinematics import ChassisSpeeds, SwerveModuleState

    commands, states = fig9_log(ROBOT)
    log = tmp_path / "fig9.wpilog"
    writers.write_log_wpilog(log, ROBOT, commands, states)
    records = read_records(log)
    assert records[f"{DEFAULT_CMD_ENTRY}:type"][0][1] == b"struct:ChassisSpeeds"
    assert records["/.schema/struct:ChassisSpeeds"][0][1] == ws.getSchema(ChassisSpeeds).encode()
    assert records["/.schema/struct:SwerveModuleState"][0][1] == (
        ws.getSchema(SwerveModuleState).encode()
    )
    got = [ws.unpack(ChassisSpeeds, payload) for _, payload in records[DEFAULT_CMD_ENTRY]]
    assert [(s.vx, s.vy, s.omega) for s in got] == [(c.vx, c.vy, c.omega) for c in commands]
    assert [t for t, _ in records[DEFAULT_CMD_ENTRY]] == [round(c.t * 1e6) for c in commands]
    modules = [ws.unpackArray(SwerveModuleState, p) for _, p in records[DEFAULT_STATE_ENTRY]]
    assert [[m.angle.radians() for m in row] for row in modules] == [list(s.steer) for s in states]

    # The run folder of a .wpilog input has commands.wpilog: WPILib's struct types, the
    # limited commands and module setpoints of every tick, on the log's clock.
    request = batch.LogRequest(log, ROBOT, ReplayOptions())
    batch.replay_to_folder(request, tmp_path / "run")
    trace = batch.load_run(tmp_path / "run").trace()
    out = read_records(tmp_path / "run" / "commands.wpilog")
    limited = [
        ws.unpack(ChassisSpeeds, p) for _, p in out[f"{OUTPUT_PREFIX}/ChassisSpeeds/Limited"]
    ]
    assert len(limited) == trace.ticks
    assert_allclose([s.vx for s in limited], trace.vx_opt, rtol=1e-8, atol=1e-12)
    assert_allclose([s.omega for s in limited], trace.omega_opt, rtol=1e-8, atol=1e-12)
    setpoints = [
        ws.unpackArray(SwerveModuleState, p)
        for _, p in out[f"{OUTPUT_PREFIX}/SwerveStates/Limited"]
    ]
    assert_allclose(
        [[m.angle.radians() for m in r] for r in setpoints], trace.steer_set, rtol=1e-8, atol=1e-12
    )
    assert_allclose(
        [[m.speed for m in r] for r in setpoints], trace.drive_set * RADII, rtol=1e-8, atol=1e-12
    )
    stamps = [t for t, _ in out[f"{OUTPUT_PREFIX}/Limiter/Case"]]
    assert stamps == [round(t * 1e6) for t in trace.t]  # the log starts at 0 s
    assert [p.decode() for _, p in out[f"{OUTPUT_PREFIX}/Limiter/Case"]] == list(trace.case)
    assert out[f"{OUTPUT_PREFIX}/Limiter/Feasible:type"][0][1] == b"boolean"


# -- the specification's own examples ---------------------------------------------------------

SPEC_HEADER = bytes.fromhex("57 50 49 4c 4f 47 00 01 00 00 00 00")
SPEC_START = bytes.fromhex(
    "20 00 1a 40 42 0f 00 01 00 00 00 04 00 00 00 74 65 73 74 05 00 00 00 69 6e 74 36 34"
    " 00 00 00 00"
)
SPEC_RECORD = bytes.fromhex("20 01 08 40 42 0f 03 00 00 00 00 00 00 00")
SPEC_METADATA = bytes.fromhex(
    "20 00 18 40 42 0f 02 01 00 00 00 0f 00 00 00 7b 22 73 6f 75 72 63 65 22 3a 22 4e 54 22 7d"
)
SPEC_FINISH = bytes.fromhex("20 00 05 40 42 0f 01 01 00 00 00")


def scan_all(path: Path, warnings: list[str] | None = None) -> list[tuple[int, int, bytes]]:
    from wmr_limit.io._logfile import LogFile

    file = LogFile(path)
    try:
        with file.stream() as handle:
            start, _ = parse_header(handle.read(64), path)
            handle.seek(0)
            scan = RecordScan(
                handle, file.size(), start, Problems(path, warnings or [], strict=False)
            )
            return [(r.entry, r.timestamp, r.payload) for r in scan.records({1})]
    finally:
        file.close()


def test_the_specifications_example_records(tmp_path: Path) -> None:
    """The byte examples of datalog.adoc: header, Start of 'test' (int64), the value 3 at 1 s,
    Set Metadata, Finish."""
    path = tmp_path / "spec.wpilog"
    path.write_bytes(SPEC_HEADER + SPEC_START + SPEC_RECORD + SPEC_METADATA + SPEC_FINISH)
    records = scan_all(path)
    assert [(e, t) for e, t, _ in records] == [(0, 1_000_000)] + [(1, 1_000_000)] + [
        (0, 1_000_000)
    ] * 2
    start = parse_control(records[0][2])
    assert start is not None and (start.kind, start.entry, start.name, start.type) == (
        0,
        1,
        "test",
        "int64",
    )
    assert struct.unpack("<q", records[1][2]) == (3,)
    metadata = parse_control(records[2][2])
    assert metadata is not None and metadata.metadata == '{"source":"NT"}'
    finish = parse_control(records[3][2])
    assert finish is not None and (finish.kind, finish.entry) == (1, 1)


@pytest.mark.parametrize(
    ("schemas", "size", "offsets"),
    [
        # struct.adoc's layout examples, with the sizes it gives.
        ({"S": "bool b;int16 i"}, 3, {"b": 0, "i": 1}),
        ({"S": "int16 i[2]"}, 4, {"i": 0}),
        ({"Inner": "int16 i;int8 x", "S": "char c;Inner s;bool b"}, 5, {"s.i": 1, "s.x": 3}),
        ({"S": "int8 a:4;int16 b:4;"}, 3, {}),
        ({"S": "int16 a:4; uint16 b:5; bool c:1; int16 d:7;"}, 4, {}),
        ({"S": "uint8 a:4;int8 b:2;bool c:1;int16 d:1"}, 3, {}),
        ({"S": "bool a:1;bool b:1;int8 c:2"}, 1, {}),
        ({"S": "bool a:1;bool b:1;int16 c:2"}, 3, {}),
        ({"Inner": "int8 a:1", "S": "int8 b:1;Inner s;int8 c:1"}, 3, {}),
        ({"S": " enum {a=1, b=2} int8 val; double x ;; char s[4]"}, 13, {"x": 1, "s": 9}),
        ({"S": "double vx;double vy;double omega"}, 24, {"vx": 0, "vy": 8, "omega": 16}),
    ],
)
def test_struct_layouts_of_the_specification(
    schemas: dict[str, str], size: int, offsets: dict[str, int]
) -> None:
    layout = struct_layout("S", schemas)
    assert layout.size == size
    assert {name: layout.fields[name].offset for name in offsets} == offsets


@pytest.mark.parametrize(
    ("schemas", "pattern"),
    [
        ({}, "no schema for struct S"),
        ({"S": "S inner"}, "contains itself"),
        ({"S": "double x:3"}, "not a valid bit-field"),
        ({"S": "bool x:2"}, "bad bit width"),
        ({"S": "double"}, "cannot parse"),
    ],
)
def test_bad_struct_schemas(schemas: dict[str, str], pattern: str) -> None:
    with pytest.raises(ValueError, match=pattern):
        struct_layout("S", schemas)


# -- our reader on logs made to order ---------------------------------------------------------


def log_file(path: Path, build: object) -> Path:
    """A data log made by ``build(writer)`` with our low-level writer."""
    with path.open("wb") as stream:
        writer = WpilogWriter(stream)
        build(writer)  # type: ignore[operator]
        writer.flush()
    return path


CHASSIS = struct.Struct("<3d")
MODULE = struct.Struct("<2d")


def chassis_and_modules(
    writer: WpilogWriter,
    angles: list[list[float]],
    *,
    commands: int = 3,
    cmd: str = DEFAULT_CMD_ENTRY,
    states: str = DEFAULT_STATE_ENTRY,
) -> tuple[int, int]:
    """Both entries, ``commands`` commands and a state per row of ``angles``; their ids."""
    c = writer.start_struct(cmd, "ChassisSpeeds", 1, array=False)
    s = writer.start_struct(states, "SwerveModuleState", 1, array=True)
    for k in range(commands):
        writer.append(c, 1000 * k + 1, CHASSIS.pack(0.5, 0.0, 0.1 * k))
    for k, row in enumerate(angles):
        writer.append(s, 1000 * k + 2, b"".join(MODULE.pack(0.2, a) for a in row))
    return c, s


def test_module_angles_are_unwrapped_the_short_way(tmp_path: Path) -> None:
    turn = [[3.0, -3.1, 0.0, 1.0], [-3.1, 3.1, 0.1, -1.0], [3.1, -3.1, 0.2, 1.0]]
    path = log_file(tmp_path / "l.wpilog", lambda w: chassis_and_modules(w, turn))
    steer = [s.steer for s in read(path) if isinstance(s, WheelSample)]
    two_pi = 2 * math.pi
    assert steer[0] == (3.0, -3.1, 0.0, 1.0)  # the first as logged
    assert steer[1] == pytest.approx((two_pi - 3.1, 3.1 - two_pi, 0.1, -1.0))
    assert steer[2] == pytest.approx((3.1, -3.1, 0.2, 1.0))
    steps = np.diff(np.array(steer), axis=0)
    assert (np.abs(steps) <= math.pi).all()


def test_empty_module_arrays_are_no_samples(tmp_path: Path) -> None:
    def build(w: WpilogWriter) -> None:
        _, states = chassis_and_modules(w, [[0.1] * 4])
        w.append(states, 5000, b"")  # AdvantageKit logs [] while disabled

    samples = read(log_file(tmp_path / "l.wpilog", build))
    assert sum(isinstance(s, WheelSample) for s in samples) == 1


def test_records_that_do_not_decode_are_skipped_and_counted(tmp_path: Path) -> None:
    def build(w: WpilogWriter) -> None:
        cmd, _ = chassis_and_modules(w, [[0.1] * 4])
        w.append(cmd, 7000, CHASSIS.pack(math.nan, 0, 0))
        w.append(cmd, 8000, CHASSIS.pack(1e30, 0, 0))
        w.append(cmd, 9000, b"\x00" * 5)

    path = log_file(tmp_path / "l.wpilog", build)
    with open_log(path, ROBOT) as log:
        assert sum(isinstance(s, CommandSample) for s in log.samples()) == 3
        text = " | ".join(log.warnings)
    assert "skipped 1 records of /RealOutputs/SwerveChassisSpeeds/Setpoints: a non-finite" in text
    assert "beyond +-1e+20" in text and "a payload of 5 bytes; the struct has 24" in text
    with pytest.raises(LogReadError, match="record skipped: a non-finite value"):
        read(path, strict=True)


def test_a_cut_file_keeps_what_comes_before(tmp_path: Path) -> None:
    whole = log_file(tmp_path / "l.wpilog", lambda w: chassis_and_modules(w, [[0.1] * 4] * 5))
    data = whole.read_bytes()
    cut = tmp_path / "cut.wpilog"
    cut.write_bytes(data[:-7])
    with open_log(cut, ROBOT) as log:
        samples = list(log.samples())
        warnings = list(log.warnings)
    assert sum(isinstance(s, WheelSample) for s in samples) == 4
    assert len(warnings) == 1
    assert "the file ends inside a record of 64 bytes; the file is truncated" in warnings[0]
    last = len(data) - (1 + 1 + 1 + 2 + 64)  # the last record: header byte, id, size, ts, data
    # 10 data records: 3 schemas, 3 commands, 4 states
    assert f"read 10 records, the rest (from byte {last}) is lost" in warnings[0]
    with pytest.raises(LogReadError, match=r"truncated.*strict mode"):
        read(cut, strict=True)


@pytest.mark.parametrize(
    ("damage", "pattern"),
    [
        (b"\x80\x00\x00\x00", "spare bit set"),
        (bytes.fromhex("00 09 08 01") + bytes(8), "a record of entry 9, never started"),
        (bytes.fromhex("00 00 00 00"), "a malformed control record"),
    ],
)
def test_damage_stops_the_scan_with_a_warning(tmp_path: Path, damage: bytes, pattern: str) -> None:
    whole = log_file(tmp_path / "l.wpilog", lambda w: chassis_and_modules(w, [[0.1] * 4] * 3))
    path = tmp_path / "damaged.wpilog"
    path.write_bytes(whole.read_bytes() + damage + whole.read_bytes()[12:])
    with open_log(path, ROBOT) as log:
        samples = list(log.samples())
        assert len(samples) == 6
        assert any(pattern in w and "the file is damaged here" in w for w in log.warnings)


def test_a_zero_filled_tail_is_rejected_at_once(tmp_path: Path) -> None:
    whole = log_file(tmp_path / "l.wpilog", lambda w: chassis_and_modules(w, [[0.1] * 4]))
    path = tmp_path / "zeros.wpilog"
    with path.open("wb") as out:
        out.write(whole.read_bytes())
        out.truncate(64 * 1024 * 1024)  # a sparse 64 MB of zeros
    with open_log(path, ROBOT) as log:
        assert len(list(log.samples())) == 4
        assert "malformed control record" in log.warnings[0]


@pytest.mark.parametrize(
    ("data", "pattern"),
    [
        (b"WPILOG\x00\x02\x00\x00\x00\x00", r"version 2\.0, but only 1\.x"),
        (b"WPILOG\x00\x01", "header is cut short"),
        (b"WPILOG\x00\x01\xff\x00\x00\x00", "extra header string has 255 bytes"),
        (SPEC_HEADER, "no command entry '/RealOutputs/SwerveChassisSpeeds/Setpoints'.*no entries"),
    ],
)
def test_unreadable_headers(tmp_path: Path, data: bytes, pattern: str) -> None:
    path = tmp_path / "bad.wpilog"
    path.write_bytes(data)
    with pytest.raises(LogReadError, match=pattern) as caught:
        open_log(path, ROBOT)
    assert "\n" not in str(caught.value)


def typed(name: str, type_name: str) -> object:
    def build(w: WpilogWriter) -> None:
        chassis_and_modules(w, [[0.1] * 4], cmd="/Drive/Speeds", states="/Drive/Modules")
        w.start(name, type_name, 1)

    return build


@pytest.mark.parametrize(
    ("build", "options", "pattern"),
    [
        (
            typed("/x", "double"),
            {},
            r"no command entry '/RealOutputs/SwerveChassisSpeeds/Setpoints' in the log;"
            r" entries that could be it: /Drive/Speeds \(struct:ChassisSpeeds\); pass `cmd_topic`",
        ),
        (
            typed("/x", "double"),
            {"cmd_topic": "/x"},
            r"command entry '/x' is double, expected struct:ChassisSpeeds.*entries of that type:"
            r" /Drive/Speeds",
        ),
        (
            typed("/x", "proto:ChassisSpeeds"),
            {"cmd_topic": "/x"},
            "protobuf entries are not read; log the value as a struct",
        ),
        (
            typed("/x", "double"),
            {"cmd_topic": "/Drive/Speeds", "state_topic": "/x"},
            r"wheel-state entry '/x' is double, expected struct:SwerveModuleState\[\]",
        ),
        (
            typed("/x", "double"),
            {"cmd_topic": "/Drive/Speeds", "state_topic": "/nope"},
            r"no wheel-state entry '/nope'.*could be it: /Drive/Modules",
        ),
        (
            typed("/x", "struct:Mystery"),
            {"cmd_topic": "/x"},
            r"cannot decode struct:Mystery \(no schema for struct Mystery\)",
        ),
    ],
)
def test_entry_errors_name_what_the_log_has(
    tmp_path: Path, build: object, options: dict[str, str], pattern: str
) -> None:
    path = log_file(tmp_path / "l.wpilog", build)
    with pytest.raises(LogReadError, match=pattern) as caught:
        open_log(path, ROBOT, **options)  # type: ignore[arg-type]
    assert "\n" not in str(caught.value)


def test_default_state_entry_missing_names_the_candidates(tmp_path: Path) -> None:
    path = log_file(tmp_path / "l.wpilog", typed("/x", "double"))
    with open_log(path, ROBOT, cmd_topic="/Drive/Speeds") as log:
        assert not log.has_wheel_states
        assert (
            "but /Drive/Modules (struct:SwerveModuleState[]) holds module states"
            in (log.warnings[0])
        )
        info = log.info()
    assert [t.name for t in info.topics] == ["/Drive/Speeds", "/Drive/Modules"]
    assert any("1 other entries are not listed" in n for n in info.notes)


def test_wrong_module_count_is_an_error(tmp_path: Path) -> None:
    path = log_file(tmp_path / "l.wpilog", lambda w: chassis_and_modules(w, [[0.1] * 3]))
    with pytest.raises(LogReadError, match="holds 3 module states, the robot has 4 wheels"):
        read(path)


def test_a_missing_schema_of_a_wpilib_type_uses_the_published_one(tmp_path: Path) -> None:
    def build(w: WpilogWriter) -> None:
        c = w.start(DEFAULT_CMD_ENTRY, "struct:ChassisSpeeds", 1)  # no /.schema/ entry
        w.append(c, 5, CHASSIS.pack(1.0, 2.0, 3.0))

    with open_log(log_file(tmp_path / "l.wpilog", build), ROBOT) as log:
        assert list(log.samples()) == [CommandSample(5e-6, 1.0, 2.0, 3.0)]
        notes = log.info().notes
    assert any(
        "no schema for struct:ChassisSpeeds; read with WPILib's published" in n for n in notes
    )


def test_info_counts_and_times(tmp_path: Path) -> None:
    path = log_file(tmp_path / "l.wpilog", lambda w: chassis_and_modules(w, [[0.1] * 4] * 4))
    with open_log(path, ROBOT) as log:
        info = log.info()
    assert info.format == "wpilog"
    assert [(t.name, t.message_type, t.count) for t in info.topics] == [
        (DEFAULT_CMD_ENTRY, "struct:ChassisSpeeds", 3),
        (DEFAULT_STATE_ENTRY, "struct:SwerveModuleState[]", 4),
    ]
    assert info.start_time == 1e-6 and info.end_time == 3002e-6
    assert info.wheel_names == ROBOT.wheel_names
    assert any("modules: 0 -> fl, 1 -> fr, 2 -> rl, 3 -> rr" in n for n in info.notes)


def test_write_log_wpilog_round_trip(tmp_path: Path) -> None:
    commands, states = fig9_log(ROBOT)
    for layout in ("struct", "double[]"):
        path = tmp_path / f"{layout}.wpilog"
        writers.write_log_wpilog(path, ROBOT, commands, states, layout=layout)  # type: ignore[arg-type]
        got = read(path)
        assert [type(s) for s in got] == [type(s) for s in merged(commands, states)]
        assert_samples_equal(
            [s for s in got if isinstance(s, CommandSample)], commands, t_atol=1e-12
        )
    with pytest.raises(ValueError, match=">= 0 s"):
        writers.write_log_wpilog(tmp_path / "neg.wpilog", ROBOT, [CommandSample(-1, 0, 0, 0)], [])


def test_content_decides_and_the_name_is_noted(tmp_path: Path) -> None:
    path = log_file(tmp_path / "robot.log", lambda w: chassis_and_modules(w, [[0.1] * 4]))
    with open_log(path, ROBOT) as log:
        assert isinstance(log, WpilogReader)
        assert "named 'robot.log' but holds a WPILib data log" in " ".join(log.info().notes)
