"""The trace's column registry: one definition of names, order, units and kinds."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from wmr_limit.replay import replay
from wmr_limit.robot import paper_robot
from wmr_limit.run import trace_frame, write_trace_csv
from wmr_limit.samples import fig9_log
from wmr_limit.trace import Trace, trace_column_names, trace_columns, wheel_column

ROBOT = paper_robot()

# trace.csv's header as version 0.1 wrote it (written out by hand, independently of the
# registry): a reordering or renaming of columns breaks every user's scripts.
HEAD = [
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
GROUPS = [
    "steer_des",
    "steer_set",
    "steer_lo",
    "steer_hi",
    "steer",
    "steer_rate",
    "steer_accel",
    "drive_set",
    "drive",
    "steer_unl",
    "steer_rate_unl",
    "steer_accel_unl",
    "drive_unl",
]
TAIL = [
    "x",
    "y",
    "yaw",
    "x_des",
    "y_des",
    "yaw_des",
    "x_unl",
    "y_unl",
    "yaw_unl",
    "slip",
    "slip_unl",
    "limiter_us",
    "icr_distance",
    "violation",
]


@pytest.fixture(scope="module")
def traces() -> tuple[Trace, Trace]:
    """A sim-mode trace without measured states and one with them."""
    commands, states = fig9_log(ROBOT)
    return replay(iter(commands), ROBOT).trace, replay(iter(commands + states), ROBOT).trace


# The pilot's commands (added after 0.1): after 0.1's columns, only when piloted.
PILOT = ["vx_pilot", "vy_pilot", "omega_pilot", "vx_pilot_unl", "vy_pilot_unl", "omega_pilot_unl"]


@pytest.mark.parametrize("piloted", [False, True])
@pytest.mark.parametrize("measured", [False, True])
def test_column_names_are_the_published_file_order(measured: bool, piloted: bool) -> None:
    groups = GROUPS + (["steer_meas", "drive_meas"] if measured else [])
    expected = [*HEAD, *(f"{g}_{w}" for g in groups for w in ROBOT.wheel_names), *TAIL]
    expected += PILOT if piloted else []
    names = trace_column_names(ROBOT.wheel_names, measured=measured, piloted=piloted)
    assert names == expected


def test_every_registered_column_has_a_unit_and_a_meaning() -> None:
    for spec in trace_columns():
        assert spec.doc, spec.name
        if spec.kind == "float":
            assert spec.unit in {"s", "m", "m/s", "rad", "rad/s", "rad/s^2", "us"}, spec


def test_the_trace_yields_its_columns_in_file_order(traces: tuple[Trace, Trace]) -> None:
    for trace in traces:
        names = [name for name, _ in trace.columns()]
        assert names == trace.column_names()
        assert all(values.shape == (trace.ticks,) for _, values in trace.columns())
    without, with_states = traces
    assert not without.measured and with_states.measured
    assert wheel_column("steer_meas", "fl") in with_states.column_names()
    assert without.piloted and with_states.piloted  # the default replay is piloted


def test_from_columns_reads_a_trace_without_the_optional_columns(
    traces: tuple[Trace, Trace],
) -> None:
    columns = {k: v for k, v in traces[0].columns() if k not in PILOT}
    back = Trace.from_columns(columns, ROBOT.wheel_names)
    assert not back.piloted and not back.measured
    assert back.column_names() == [k for k in traces[0].column_names() if k not in PILOT]


def test_a_written_trace_reads_back_to_the_same_values(
    traces: tuple[Trace, Trace], tmp_path: Path
) -> None:
    trace = traces[1]
    path = tmp_path / "trace.csv"
    write_trace_csv(path, trace)
    frame = pd.read_csv(path)
    back = Trace.from_columns(
        {str(c): frame[c].to_numpy() for c in frame.columns}, ROBOT.wheel_names
    )
    for spec in trace_columns():
        ours, theirs = getattr(trace, spec.name), getattr(back, spec.name)
        if spec.kind == "float":
            # %.9g: nine significant digits.
            np.testing.assert_allclose(theirs, ours, rtol=5e-9, atol=1e-300, err_msg=spec.name)
        else:
            assert np.array_equal(theirs, ours), spec.name


def test_from_columns_names_a_missing_column(traces: tuple[Trace, Trace]) -> None:
    columns = dict(traces[0].columns())
    del columns["steer_set_rr"]
    with pytest.raises(KeyError, match="steer_set_rr"):
        Trace.from_columns(columns, ROBOT.wheel_names)


def test_wheels_refuses_what_is_not_a_wheel_group(traces: tuple[Trace, Trace]) -> None:
    trace = traces[0]
    assert trace.wheels("steer_set").shape == (trace.ticks, len(ROBOT.wheels))
    for name in ("t", "nonsense", "steer_meas"):  # a scalar, unknown, absent
        with pytest.raises(KeyError):
            trace.wheels(name)


def test_the_data_frame_is_the_file_layout(traces: tuple[Trace, Trace]) -> None:
    frame = trace_frame(traces[1])
    assert list(frame.columns) == traces[1].column_names()
    assert len(frame) == traces[1].ticks


def test_registry_and_dataclass_fields_agree() -> None:
    fields = [f.name for f in dataclasses.fields(Trace) if f.name != "wheel_names"]
    assert [spec.name for spec in trace_columns()] == fields
