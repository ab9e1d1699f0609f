"""The ``/wmr/limiter`` diagnostics of commands.mcap: the column-wise formatter against
``json.dumps`` of the same values, tick by tick."""

from __future__ import annotations

import dataclasses
import json
import math
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from wmr_limit import run
from wmr_limit.replay import ReplayResult, replay
from wmr_limit.robot import paper_robot
from wmr_limit.run import _diagnostics
from wmr_limit.samples import fig9_log

ROBOT = paper_robot()
COMMANDS, STATES = fig9_log(ROBOT)
FIG9 = replay(iter([*COMMANDS, *STATES]), ROBOT)


def reference(result: ReplayResult) -> list[bytes]:
    """The slow exact reference: one dict a tick through ``json.dumps`` (non-finite: null)."""

    def value(x: float) -> float | None:
        return x if math.isfinite(x) else None

    trace = result.trace
    out = []
    for k in range(trace.ticks):
        message: dict[str, Any] = {
            "t": value(float(trace.t[k])),
            "feasible": bool(trace.feasible[k]),
            "modified": bool(trace.modified[k]),
            "case": str(trace.case[k]),
            "icr_distance": value(float(trace.icr_distance[k])),
            "violation": value(float(trace.violation[k])),
            "limiter_us": value(float(trace.limiter_us[k])),
            "wheels": "@WHEELS@",
            "steer_lo": [value(float(x)) for x in trace.steer_lo[k]],
            "steer_hi": [value(float(x)) for x in trace.steer_hi[k]],
            "steer_set": [value(float(x)) for x in trace.steer_set[k]],
        }
        text = json.dumps(message, separators=(",", ":"), allow_nan=False)
        # The names as the first versions wrote them: json.dumps's default ", " between.
        out.append(text.replace('"@WHEELS@"', json.dumps(list(trace.wheel_names))).encode())
    return out


def test_the_sample_logs_diagnostics_are_json_dumps() -> None:
    written = list(_diagnostics(FIG9))
    assert len(written) == FIG9.ticks > 100
    assert written == reference(FIG9)
    assert json.loads(written[0])["wheels"] == list(ROBOT.wheel_names)


floats = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, -0.0, 1e-7, 1e16, 5e-324, math.nan, -math.inf]),
)


@settings(max_examples=60, deadline=None)
@given(st.data())
def test_any_values_are_json_dumps(data: st.DataObject) -> None:
    """Whatever the values (non-finite, subnormal, -0.0, exponents), the same text."""
    ticks = 7
    trace = dataclasses.replace(FIG9.trace)
    for name in (
        "t",
        "icr_distance",
        "violation",
        "limiter_us",
        "steer_lo",
        "steer_hi",
        "steer_set",
    ):
        shape = getattr(trace, name)[:ticks].shape
        values = data.draw(st.lists(floats, min_size=math.prod(shape), max_size=math.prod(shape)))
        setattr(trace, name, np.array(values, dtype=np.float64).reshape(shape))
    for name in ("feasible", "modified", "case"):
        setattr(trace, name, getattr(trace, name)[:ticks])
    result = dataclasses.replace(FIG9, trace=trace)
    assert result.ticks == ticks
    assert list(_diagnostics(result)) == reference(result)


@pytest.mark.parametrize("block", [1, 7, FIG9.ticks - 1, FIG9.ticks, FIG9.ticks + 1])
def test_the_blocks_join_up(block: int, monkeypatch: pytest.MonkeyPatch) -> None:
    """Formatted a block of ticks at a time: the same messages whatever the block length,
    none lost or repeated at a block's edge."""
    monkeypatch.setattr(run, "_DIAGNOSTICS_BLOCK", block)
    assert list(_diagnostics(FIG9)) == reference(FIG9)
