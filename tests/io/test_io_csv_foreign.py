"""CSVs from other tools: PlotJuggler exports, column maps, time units, ';' and decimal commas.

The PlotJuggler files are made here by hand the way its exporters write them (a ``__time``
or ``time`` column in s with 6 decimals, one column per message field named
``<topic>/<field path>``, values with 12 significant digits, empty cells where a series has
no sample at that row's time, other topics' columns beside ours) and replayed against the
MCAP run of the same data at the precision the CSV carries.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from iohelpers import ROBOT
from numpy.testing import assert_allclose

from wmr_limit.errors import ConfigError, LogReadError
from wmr_limit.io import writers
from wmr_limit.io.base import CommandSample, Sample, WheelSample
from wmr_limit.io.csv_log import (
    TIME_UNITS,
    CsvLogReader,
    CsvOptions,
    detect_time_unit,
    parse_columns,
)
from wmr_limit.io.detect import open_log
from wmr_limit.replay import ReplayOptions, StateSource, replay
from wmr_limit.samples import fig9_log

EPOCH = 1_700_000_000.0


def g12(value: float) -> float:
    """A value as a 12-significant-digit CSV cell carries it."""
    return float(f"{value:.12g}")


def t6(value: float) -> float:
    return float(f"{value:.6f}")


def plotjuggler_csv(
    path: Path,
    commands: Sequence[CommandSample],
    states: Sequence[WheelSample],
    *,
    time_header: str = "__time",
    start: float = EPOCH,
    cmd_topic: str = "/cmd_vel",
    stamped: bool = False,
    delimiter: str = ",",
) -> None:
    """A PlotJuggler-style export: /cmd_vel (Twist), /joint_states (every joint's position,
    velocity, effort) and an /odom topic at other times, rows at the union of the times."""
    twist = "/twist" if stamped else ""
    fields = [f"{cmd_topic}{twist}/{a}/{x}" for a in ("angular", "linear") for x in "xyz"]
    joints = sorted([w.steer_joint for w in ROBOT.wheels] + [w.drive_joint for w in ROBOT.wheels])
    fields += [f"/joint_states/{j}/{f}" for j in joints for f in ("effort", "position", "velocity")]
    fields += ["/odom/pose/pose/position/x", "/odom/twist/twist/linear/x"]
    rows: dict[float, dict[str, str]] = {}
    for c in commands:
        row = rows.setdefault(t6(start + c.t), {})
        values = {"linear/x": c.vx, "linear/y": c.vy, "angular/z": c.omega}
        for a in ("angular", "linear"):
            for x in "xyz":
                row[f"{cmd_topic}{twist}/{a}/{x}"] = f"{values.get(f'{a}/{x}', 0.0):.12g}"
    for s in states:
        row = rows.setdefault(t6(start + s.t), {})
        for w, steer, drive in zip(ROBOT.wheels, s.steer, s.drive, strict=True):
            row[f"/joint_states/{w.steer_joint}/position"] = f"{steer:.12g}"
            row[f"/joint_states/{w.steer_joint}/velocity"] = "0"
            row[f"/joint_states/{w.drive_joint}/position"] = "12.5"
            row[f"/joint_states/{w.drive_joint}/velocity"] = f"{drive:.12g}"
            for joint in (w.steer_joint, w.drive_joint):
                row[f"/joint_states/{joint}/effort"] = "0"
    for k in range(0, 600, 7):  # another topic, at its own times
        row = rows.setdefault(t6(start + 0.0333 * k), {})
        row["/odom/pose/pose/position/x"] = f"{0.01 * k:.12g}"
        row["/odom/twist/twist/linear/x"] = "0.5"
    with path.open("w", encoding="utf-8") as out:
        out.write(delimiter.join([time_header, *fields]) + "\n")
        for t in sorted(rows):
            cells = rows[t]
            out.write(delimiter.join([f"{t:.6f}", *(cells.get(f, "") for f in fields)]) + "\n")


def as_carried(
    commands: Sequence[CommandSample], states: Sequence[WheelSample], start: float = EPOCH
) -> tuple[list[CommandSample], list[WheelSample]]:
    """The same data at the precision the CSV carries (for the MCAP to compare with)."""
    return (
        [CommandSample(t6(start + c.t), g12(c.vx), g12(c.vy), g12(c.omega)) for c in commands],
        [
            WheelSample(t6(start + s.t), tuple(map(g12, s.steer)), tuple(map(g12, s.drive)))
            for s in states
        ],
    )


def samples_of(path: Path, **options: object) -> list[Sample]:
    with open_log(path, ROBOT, **options) as log:  # type: ignore[arg-type]
        out = list(log.samples())
        assert log.warnings == [], log.warnings
    return out


def trace_columns(path: Path, state: StateSource, **options: object) -> dict[str, np.ndarray]:
    with open_log(path, ROBOT, **options) as log:  # type: ignore[arg-type]
        trace = replay(log.samples(), ROBOT, ReplayOptions(state_source=state)).trace
    return {name: np.asarray(values) for name, values in trace.columns() if name != "limiter_us"}


@pytest.mark.parametrize(
    ("time_header", "start", "stamped"),
    [("__time", EPOCH, False), ("time", EPOCH, True), ("time", 0.0, False)],
)
def test_plotjuggler_export_replays_as_the_mcap(
    tmp_path: Path, time_header: str, start: float, stamped: bool
) -> None:
    commands, states = fig9_log(ROBOT)
    csv = tmp_path / "export.csv"
    plotjuggler_csv(csv, commands, states, time_header=time_header, start=start, stamped=stamped)
    # The MCAP from 0 s: its reader turns epoch nanoseconds into seconds within an ulp
    # (0.24 us at 1.7e9 s), enough to move a sample across a tick; the CSV's absolute times
    # must give the trace of the relative ones.
    mcap = tmp_path / "same.mcap"
    writers.write_log_mcap_ros2(mcap, ROBOT, *as_carried(commands, states, 0.0), stamped=stamped)

    got, want = samples_of(csv), samples_of(mcap)
    assert len(got) == len(want)
    for a, b in zip(got, want, strict=True):
        assert type(a) is type(b)
        assert a.t == float(f"{start + b.t:.6f}")  # the decimal the CSV cell holds
        assert a[1:] == b[1:]
    for state in (StateSource.SIM, StateSource.LOG):
        x, y = trace_columns(csv, state), trace_columns(mcap, state)
        for name in x:
            if name == "t":  # tick times from an epoch start: float64 resolves 0.24 us there
                assert_allclose(x[name], y[name], rtol=0, atol=5e-7)
            elif x[name].dtype.kind == "f":
                assert_allclose(x[name], y[name], rtol=1e-9, atol=1e-9, err_msg=name)
            else:
                assert (x[name] == y[name]).all(), name
    with open_log(csv, ROBOT) as log:
        assert log.command_topic == "/cmd_vel"
        info = log.info()
    assert [t.count for t in info.topics] == [len(commands), len(states)]
    assert any(n.startswith("ignored 21 columns: /cmd_vel") for n in info.notes), info.notes


def test_cmd_topic_picks_one_of_several_twist_topics(tmp_path: Path) -> None:
    commands, _ = fig9_log(ROBOT)
    path = tmp_path / "turtles.csv"
    plotjuggler_csv(path, commands[:40], [], cmd_topic="/turtle2/cmd_vel")
    with pytest.raises(
        LogReadError, match=r"Twist columns of /turtle2/cmd_vel: pass `cmd_topic` to read one"
    ):
        open_log(path, ROBOT)
    got = samples_of(path, cmd_topic="/turtle2/cmd_vel")
    assert [s.vx for s in got if isinstance(s, CommandSample)] == [g12(c.vx) for c in commands[:40]]
    with pytest.raises(LogReadError, match=r"no columns /nope/linear/x"):
        open_log(path, ROBOT, cmd_topic="/nope")


def test_plotjuggler_joints_missing_are_named(tmp_path: Path) -> None:
    path = tmp_path / "x.csv"
    path.write_text(
        "__time,/cmd_vel/linear/x,/cmd_vel/linear/y,/cmd_vel/angular/z,"
        "/joint_states/robot1/fl_steer_joint/position,/joint_states/robot1/fl_drive_joint/velocity\n"
        "1.0,0,0,0,0.1,2\n",
        encoding="utf-8",
    )
    with pytest.raises(
        LogReadError,
        match=r"/joint_states columns lack fl_steer_joint/position.*joints in the file:"
        r" robot1/fl_drive_joint, robot1/fl_steer_joint; set steer_joint and drive_joint",
    ):
        open_log(path, ROBOT)


def test_rows_of_other_topics_are_skipped_without_a_warning(tmp_path: Path) -> None:
    path = tmp_path / "x.csv"
    path.write_text("t,vx,vy,omega,other\n0,1,0,0,\n0.1,,,,5\n0.2,,,,\n0.3,1,0,0,\n")
    with open_log(path, ROBOT) as log:
        assert len(list(log.samples())) == 2
        assert log.warnings == ["x.csv: skipped 1 rows with only t (first at line 4)"]


# -- time units -------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("header", "cells", "expected", "how"),
    [
        (
            "timestamp",
            [1_700_000_000_000_000_000 + k * 50_000_000 for k in range(5)],
            "ns",
            "epoch",
        ),
        ("timestamp", [1_700_000_000_000 + k * 50 for k in range(5)], "ms", "epoch"),
        ("time", [1_700_000_000.0 + k * 0.05 for k in range(5)], "s", "epoch"),
        ("timestamp", [5_000_000_000 + k * 10_000_000 for k in range(5)], "ns", "relative"),
        ("time", [k * 20_000 for k in range(5)], "us", "relative"),
        ("time", [k * 10 for k in range(5)], "ms", "relative"),
        ("time", [k * 0.5 for k in range(5)], "s", "relative"),
        ("time_ms", [k * 1 for k in range(5)], "ms", "name"),
        ("time [us]", [k * 1 for k in range(5)], "us", "name"),
        ("t_ns", [k for k in range(5)], "ns", "name"),
    ],
)
def test_time_units_from_name_or_values(
    tmp_path: Path, header: str, cells: list[float], expected: str, how: str
) -> None:
    path = tmp_path / "log.csv"
    path.write_text(
        f"{header},vx,vy,omega\n" + "".join(f"{c!r},0.5,0,0\n" for c in cells), encoding="utf-8"
    )
    per_second = {"s": 1, "ms": 1_000, "us": 1_000_000, "ns": 1_000_000_000}[expected]
    with open_log(path, ROBOT) as log:
        times = [s.t for s in log.samples()]
        notes = " ".join(log.info().notes)
    assert times == [c / per_second for c in cells]  # integer counts divide exactly
    assert f"time column '{header}' in {expected}" in notes
    assert {"epoch": "epoch times", "relative": "relative times", "name": "by its name"}[
        how
    ] in notes


def test_an_ambiguous_time_column_asks_for_its_unit(tmp_path: Path) -> None:
    path = tmp_path / "log.csv"
    path.write_text("time,vx,vy,omega\n0,1,0,0\n1,1,0,0\n2,1,0,0\n", encoding="utf-8")
    with pytest.raises(
        LogReadError,
        match=r"cannot tell the unit of time column 'time': rows 1 apart could be 1 s or 0\.001 s;"
        r" give it with `time_unit`",
    ):
        open_log(path, ROBOT)
    with open_log(path, ROBOT, csv_options=CsvOptions(time_unit="ms")) as log:
        assert [s.t for s in log.samples()] == [0.0, 0.001, 0.002]


def test_the_t_column_is_seconds_unless_told(tmp_path: Path) -> None:
    path = tmp_path / "log.csv"
    path.write_text("t,vx,vy,omega\n" + "".join(f"{k * 10**7},1,0,0\n" for k in range(3)))
    with open_log(path, ROBOT) as log:
        assert [s.t for s in log.samples()] == [0.0, 1e7, 2e7]  # s, as documented
    with open_log(path, ROBOT, csv_options=CsvOptions(time_unit="ns")) as log:
        assert [s.t for s in log.samples()] == [0.0, 0.01, 0.02]
    path.write_text("t,vx,vy,omega\n1700000000000000000,1,0,0\n")
    with pytest.raises(LogReadError, match=r"beyond \+-1e\+11 s; give t in seconds, or its unit"):
        samples_of(path)


@given(
    unit=st.sampled_from(TIME_UNITS),
    rate=st.floats(1.0, 10_000.0),
    epoch=st.booleans(),
    rows=st.integers(2, 50),
)
def test_detected_units_are_never_wrong(unit: str, rate: float, epoch: bool, rows: int) -> None:
    """Whatever the rate (1 Hz to 10 kHz) and start, detection gives the unit or none."""
    per_second = {"s": 1, "ms": 1_000, "us": 1_000_000, "ns": 1_000_000_000}[unit]
    start = EPOCH if epoch else 0.0
    times = [(start + k / rate) * per_second for k in range(rows)]
    if unit != "s":
        times = [float(round(t)) for t in times]  # integer clocks
    found, how = detect_time_unit(times)
    assert found in (unit, None), how
    if epoch:
        assert found == unit, how


# -- separators and decimal commas ------------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "note"),
    [
        ("t;vx;vy;omega\n0;1,5;0;-0,25\n0,05;2;0;1e-3\n", "decimal commas read"),
        ("sep=;\nt;vx;vy;omega\n0;1,5;0;-0,25\n0,05;2;0;1e-3\n", "decimal commas read"),
        ("t\tvx\tvy\tomega\n0\t1,5\t0\t-0,25\n0,05\t2\t0\t1e-3\n", "separated by tab"),
        ("t;vx;vy;omega\n0;1.5;0;-0.25\n0.05;2;0;0.001\n", "separated by ;"),
    ],
)
def test_semicolons_tabs_and_decimal_commas(tmp_path: Path, text: str, note: str) -> None:
    path = tmp_path / "excel.csv"
    path.write_text(text, encoding="utf-8")
    with open_log(path, ROBOT) as log:
        assert list(log.samples()) == [
            CommandSample(0.0, 1.5, 0.0, -0.25),
            CommandSample(0.05, 2.0, 0.0, 0.001),
        ]
        assert any(note in n for n in log.info().notes)


@pytest.mark.parametrize(
    ("text", "pattern"),
    [
        (
            "t,vx,vy,omega\n0,1,5,0,-0,25\n",
            r"line 2: the row has 6 cells, the header 4 columns.*\(decimal commas in a"
            r" comma-separated file\? save it with '.' as the decimal mark, or with ';'",
        ),
        ("t;vx;vy;omega\n0;1.234,5;0;0\n", r"'1.234,5' is not a number \(thousands separators\?"),
    ],
)
def test_unreadable_dialects_say_how_to_save(tmp_path: Path, text: str, pattern: str) -> None:
    path = tmp_path / "x.csv"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(LogReadError, match=pattern) as caught:
        samples_of(path)
    assert "\n" not in str(caught.value)


# -- the column map ---------------------------------------------------------------------------


def test_a_column_map_names_every_role(tmp_path: Path) -> None:
    path = tmp_path / "mine.csv"
    path.write_text(
        "stamp_s,forward,left,yaw,angle_fl,speed_fl,steer_fr\n0,1,2,3,0.1,4,9\n", encoding="utf-8"
    )
    options = CsvOptions.parse(
        "t=stamp_s, vx=forward,vy=left,omega=yaw,steer_fl=angle_fl,drive_fl=speed_fl,"
        "steer_rr=steer_fr"
    )
    nan = math.nan
    got = samples_of(path, csv_options=options)
    assert got[0] == CommandSample(0.0, 1.0, 2.0, 3.0)
    wheels = got[1]
    assert isinstance(wheels, WheelSample)
    assert np.array_equal(wheels.steer, (0.1, nan, nan, 9.0), equal_nan=True)
    assert np.array_equal(wheels.drive, (4.0, nan, nan, nan), equal_nan=True)


@pytest.mark.parametrize(
    ("text", "pattern"),
    [
        ("t", r"'t' is not ROLE=COLUMN"),
        ("t=", r"'t=' is not ROLE=COLUMN"),
        ("speed=v", r"unknown role 'speed'; roles are t, vx, vy, omega"),
        ("vx=a,vx=b", r"role 'vx' is given twice"),
    ],
)
def test_bad_column_maps(text: str, pattern: str) -> None:
    with pytest.raises(ConfigError, match=pattern) as caught:
        parse_columns(text)
    assert caught.value.key == "columns"
    with pytest.raises(ConfigError, match="must be one of s, ms, us, ns, got 'min'"):
        CsvOptions.parse(None, "min")


@pytest.mark.parametrize(
    ("columns", "error", "pattern"),
    [
        ("t=nope", LogReadError, r"column 'nope', given for t \(`columns`\), is not in the header"),
        ("steer_xx=a", ConfigError, r"role 'steer_xx' names a wheel the robot does not have"),
        ("vx=a,vy=a,omega=b", LogReadError, r"column 'a' is given for both vx and vy"),
    ],
)
def test_column_maps_that_do_not_fit_the_file(
    tmp_path: Path, columns: str, error: type[Exception], pattern: str
) -> None:
    path = tmp_path / "x.csv"
    path.write_text("t,a,b,c\n0,1,2,3\n", encoding="utf-8")
    with pytest.raises(error, match=pattern):
        CsvLogReader(path, ROBOT, options=CsvOptions.parse(columns))


def test_detection_uses_the_map_and_notes_options_it_ignores(tmp_path: Path) -> None:
    path = tmp_path / "x.csv"
    path.write_text("when,a,b,c\n0,1,2,3\n0.05,1,2,3\n", encoding="utf-8")
    with pytest.raises(LogReadError, match=r"has no 't' column \(nor time, timestamp"):
        open_log(path, ROBOT)
    options = CsvOptions.parse("t=when,vx=a,vy=b,omega=c")
    assert samples_of(path, csv_options=options)[0] == CommandSample(0.0, 1.0, 2.0, 3.0)
    mcap = tmp_path / "x.mcap"
    writers.write_log_mcap_json(mcap, ROBOT, [CommandSample(0.0, 1.0, 2.0, 3.0)], [])
    with open_log(mcap, ROBOT, csv_options=options) as log:
        assert any("columns and time_unit ignored" in n for n in log.info().notes)


def test_a_header_longer_than_the_sniffed_start(tmp_path: Path) -> None:
    """PlotJuggler exports of big bags have thousands of columns: a header of 200 kB."""
    others = [f"/topic_{k:05d}/some/long/field/name/value" for k in range(5000)]
    path = tmp_path / "wide.csv"
    path.write_text(
        ",".join(
            ["__time", *others, "/cmd_vel/linear/x", "/cmd_vel/linear/y", "/cmd_vel/angular/z"]
        )
        + "\n"
        + ",".join(["1.5", *([""] * len(others)), "0.5", "0", "0.25"])
        + "\n",
        encoding="utf-8",
    )
    assert samples_of(path) == [CommandSample(1.5, 0.5, 0.0, 0.25)]
