"""The vectorised trace.csv writer gives the bytes of per-cell %-formatting (issue 14).

``wmr_limit._csvtext.csv_rows`` formats whole columns with numpy and sends only the cells
it cannot get exactly to ``"%.9g" %``; ``run.write_trace_csv`` writes the trace with it.
Both are checked here against the writer as it was before (kept below as the oracle: one
``%`` of a row format per row), on hypothesis-drawn columns (NaN, inf, -0.0, subnormals,
1e-300, huge values, values next to rounding ties and powers of ten, bools, text) and on
real replays.  The ``/wmr/limiter`` diagnostics are checked the same way against
``json.dumps`` of each tick's message.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Any

import hypothesis.extra.numpy as hnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from wmr_limit._csvtext import csv_rows
from wmr_limit.batch import LogRequest, replay_request
from wmr_limit.io.atomic import atomic_path
from wmr_limit.replay import PilotMode, ReplayOptions, ReplayResult, StateSource
from wmr_limit.robot import paper_robot
from wmr_limit.run import _diagnostics, write_trace_csv
from wmr_limit.trace import Trace, trace_column_names, trace_columns, wheel_column

ROOT = Path(__file__).resolve().parents[1]
FORMATS = {"float": "%.9g", "bool": "%d", "text": "%s"}


# -- the oracles: the writers as they were before issue 14 ----------------------------------


def old_write_trace_csv(path: Path, trace: Trace, chunk: int = 20_000) -> None:
    """``run.write_trace_csv`` before issue 14 (commit d9cd43c), unchanged."""
    formats: list[str] = []
    for spec in trace_columns():
        if spec.optional and getattr(trace, spec.name) is None:
            continue
        formats += [FORMATS[spec.kind]] * (len(trace.wheel_names) if spec.per_wheel else 1)
    row_format = ",".join(formats)
    names, columns = zip(*trace.columns(), strict=True)
    with atomic_path(path) as temporary, temporary.open("w", encoding="utf-8", newline="") as out:
        out.write(",".join(names) + "\n")
        for start in range(0, trace.ticks, chunk):
            lists = [np.asarray(c[start : start + chunk]).tolist() for c in columns]
            out.write("\n".join([row_format % row for row in zip(*lists, strict=True)]))
            out.write("\n")


def slow_rows(columns: list[np.ndarray[Any, Any]], formats: list[str]) -> bytes:
    """Every cell on its own: what ``csv_rows`` promises."""
    lists = [np.asarray(c).tolist() for c in columns]
    rows = zip(*lists, strict=True)
    text = "".join(
        ",".join(f % (v,) for f, v in zip(formats, row, strict=True)) + "\n" for row in rows
    )
    return text.encode("utf-8")


def json_diagnostics(result: ReplayResult) -> list[bytes]:
    """Each tick's message through ``json.dumps`` (compact; non-finite numbers: null)."""
    trace = result.trace

    def number(x: float) -> float | None:
        return x if math.isfinite(x) else None

    messages = []
    for k in range(trace.ticks):
        message = {
            "t": number(float(trace.t[k])),
            "feasible": bool(trace.feasible[k]),
            "modified": bool(trace.modified[k]),
            "case": str(trace.case[k]),
            "icr_distance": number(float(trace.icr_distance[k])),
            "violation": number(float(trace.violation[k])),
            "limiter_us": number(float(trace.limiter_us[k])),
            "wheels": list(trace.wheel_names),
            **{
                group: [number(x) for x in getattr(trace, group)[k].tolist()]
                for group in ("steer_lo", "steer_hi", "steer_set")
            },
        }
        text = json.dumps(message, separators=(",", ":"))
        # The wheel names are written as json.dumps gives them by default, ", " between.
        compact = json.dumps(list(trace.wheel_names), separators=(",", ":"))
        text = text.replace(compact, json.dumps(list(trace.wheel_names)), 1)
        messages.append(text.encode())
    return messages


# -- values ---------------------------------------------------------------------------------

SPECIAL = [
    0.0, -0.0, math.nan, -math.nan, math.inf, -math.inf, 1e-300, -1e-300, 5e-324,
    2.2250738585072014e-308, 1e300, 1.7976931348623157e308, 1e30, 9.99999999e29, 1e-35,
    1e-36, 1e9, 999999999.5, 999999999.4999999, 123456789.5, 0.5, 2.5, 0.125, 1e-4,
    9.9999999995e-5, 1e-5, 99999.99995, 0.1, 0.2, 0.3, 1 / 3, 1e22, 1e23, 1e-14, 1e-15,
    100.0, 1e8, 123456789.0, 1234567890.0, 12345678.95, 1.5e-7,
]  # fmt: skip


def near(value: float, steps: int) -> float:
    """``value`` moved by ``steps`` ulps."""
    direction = math.inf if steps > 0 else -math.inf
    for _ in range(abs(steps)):
        value = float(np.nextafter(value, direction))
    return value


@st.composite
def cell_values(draw: st.DrawFn) -> float:
    kind = draw(st.integers(0, 4))
    if kind == 0:
        return draw(st.floats(allow_nan=True, allow_infinity=True))
    if kind == 1:
        return draw(st.sampled_from(SPECIAL)) * draw(st.sampled_from([1.0, -1.0]))
    if kind == 2:  # a 9-digit tie, or next to one, at any scale
        mantissa = draw(st.integers(100_000_000, 999_999_999)) + 0.5
        value = mantissa * 10.0 ** draw(st.integers(-45, 30))
        return near(value, draw(st.integers(-3, 3)))
    if kind == 3:  # next to a power of ten
        return near(10.0 ** draw(st.integers(-40, 40)), draw(st.integers(-3, 3)))
    return draw(st.floats(-10.0, 10.0))  # the usual trace value


def float_columns(rows: int, columns: int) -> st.SearchStrategy[np.ndarray[Any, Any]]:
    return hnp.arrays(np.float64, (rows, columns), elements=cell_values())


# -- csv_rows -------------------------------------------------------------------------------


@settings(max_examples=150, deadline=None)
@given(
    st.integers(1, 40).flatmap(lambda rows: float_columns(rows, 6)),
    st.lists(st.booleans(), min_size=40, max_size=40),
    st.lists(st.sampled_from(["feasible", "vertex", "edge", "é,dge", "", "100%"]), min_size=40),
)
def test_rows_are_the_bytes_of_per_cell_formatting(
    values: np.ndarray[Any, Any], flags: list[bool], texts: list[str]
) -> None:
    rows = values.shape[0]
    columns: list[np.ndarray[Any, Any]] = [values[:, i] for i in range(values.shape[1])]
    formats = ["%.9g"] * len(columns)
    # A bool and a text column between the floats, and a float column last.
    columns[2:2] = [np.array(flags[:rows]), np.array(texts[:rows], dtype=object)]
    formats[2:2] = ["%d", "%s"]
    assert csv_rows(columns, formats) == slow_rows(columns, formats)
    assert csv_rows(columns[::-1], formats[::-1]) == slow_rows(columns[::-1], formats[::-1])


def test_many_random_values_at_every_scale() -> None:
    rng = np.random.default_rng(14)
    n = 200_000
    scale = 10.0 ** rng.integers(-40, 40, n)
    values = np.concatenate(
        [
            rng.normal(size=n) * scale,
            (rng.integers(100_000_000, 1_000_000_000, n) + 0.5) * scale,  # ties
            np.nextafter((rng.integers(100_000_000, 1_000_000_000, n) + 0.5) * scale, 0),
            np.round(rng.uniform(-1000, 1000, n) * 1e6) / 1e6,  # short decimals
            rng.integers(-(10**12), 10**12, n).astype(np.float64),
        ]
    )
    columns = list(values.reshape(-1, 8).T)
    formats = ["%.9g"] * 8
    assert csv_rows(columns, formats) == slow_rows(columns, formats)


def test_edge_cases_of_the_layout() -> None:
    values = np.array(SPECIAL + [-v for v in SPECIAL])
    assert csv_rows([values], ["%.9g"]) == slow_rows([values], ["%.9g"])
    assert csv_rows([], []) == b""
    assert csv_rows([np.zeros(0), np.zeros(0)], ["%.9g", "%.9g"]) == b""
    nul = np.array(["a\0b", "c"], dtype=object)  # a NUL in a text: the slow path
    assert csv_rows([nul, np.ones(2)], ["%s", "%.9g"]) == b"a\0b,1\nc,1\n"
    ints = np.array([1, 2**60])  # not floats: per cell
    assert csv_rows([ints, ints], ["%.9g", "%d"]) == slow_rows([ints, ints], ["%.9g", "%d"])
    with pytest.raises(ValueError):
        csv_rows([np.ones(2), np.ones(3)], ["%.9g", "%.9g"])


# -- trace.csv and the diagnostics ----------------------------------------------------------


@pytest.fixture(scope="module")
def replayed() -> ReplayResult:
    request = LogRequest(ROOT / "sample_logs" / "fig9.mcap", paper_robot(), ReplayOptions())
    return replay_request(request)[1]


@st.composite
def traces(draw: st.DrawFn, wheel_names: tuple[str, ...] = ("fl", "fr", "rl", "rr")) -> Trace:
    """A trace of drawn columns: floats as :func:`cell_values`, flags, cases."""
    rows = draw(st.integers(1, 30))
    measured, piloted = draw(st.booleans()), draw(st.booleans())
    names = trace_column_names(wheel_names, measured=measured, piloted=piloted)
    kinds = {wheel_column(s.name, w): s.kind for s in trace_columns() for w in wheel_names}
    kinds.update({s.name: s.kind for s in trace_columns()})
    values = draw(float_columns(rows, len(names)))
    columns: dict[str, np.ndarray[Any, Any]] = {}
    for i, name in enumerate(names):
        if kinds[name] == "bool":
            columns[name] = np.array(draw(st.lists(st.booleans(), min_size=rows, max_size=rows)))
        elif kinds[name] == "text":
            cases = st.sampled_from(["feasible", "vertex", "edge", "standstill", "least_violating"])
            columns[name] = np.array(
                draw(st.lists(cases, min_size=rows, max_size=rows)), dtype=object
            )
        else:
            columns[name] = values[:, i]
    return Trace.from_columns(columns, wheel_names)


@settings(max_examples=60, deadline=None)
@given(data=st.data())
def test_trace_csv_and_diagnostics_of_drawn_traces(
    data: st.DataObject, replayed: ReplayResult, tmp_path_factory: pytest.TempPathFactory
) -> None:
    trace = data.draw(traces())
    folder = tmp_path_factory.mktemp("drawn")
    chunk = data.draw(st.integers(1, 40))
    write_trace_csv(folder / "new.csv", trace, chunk=chunk)
    old_write_trace_csv(folder / "old.csv", trace)
    assert (folder / "new.csv").read_bytes() == (folder / "old.csv").read_bytes()
    result = dataclasses.replace(replayed, trace=trace)
    assert list(_diagnostics(result)) == json_diagnostics(result)


@pytest.mark.parametrize(
    "options", [ReplayOptions(), ReplayOptions(state_source=StateSource.LOG, pilot=PilotMode.NONE)]
)
def test_trace_csv_of_sample_replays(options: ReplayOptions, tmp_path: Path) -> None:
    for log in ("fig9.mcap", "fig9.csv"):
        trace = replay_request(LogRequest(ROOT / "sample_logs" / log, paper_robot(), options))[
            1
        ].trace
        write_trace_csv(tmp_path / "new.csv", trace)
        old_write_trace_csv(tmp_path / "old.csv", trace)
        assert (tmp_path / "new.csv").read_bytes() == (tmp_path / "old.csv").read_bytes()
