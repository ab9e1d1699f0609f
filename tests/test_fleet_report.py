"""The fleet report (wmr_limit.fleet_report, ``stats --table``/``--report``) and its picture
(wmr_limit.plotting.fleet_histograms)."""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
from hypothesis import given
from hypothesis import strategies as st
from typer.testing import CliRunner

from wmr_limit import batch
from wmr_limit.batch import LogRequest
from wmr_limit.errors import OutputError
from wmr_limit.fleet_report import (
    FLEET_FIGURES,
    flatten,
    stats_table,
    worst_first,
    write_report,
    write_table,
)
from wmr_limit.plotting import fleet_histograms
from wmr_limit.replay import ReplayOptions
from wmr_limit.report import Gate
from wmr_limit.robot import paper_robot
from wmr_limit.stats import LogStats
from wmr_limit_cli.app import app

SAMPLES = Path(__file__).resolve().parents[1] / "sample_logs"
runner = CliRunner()


@pytest.fixture(scope="module")
def sample_stats() -> LogStats:
    (stats,) = batch.stats_all([LogRequest(SAMPLES / "fig9.mcap", paper_robot(), ReplayOptions())])
    assert isinstance(stats, dict)
    return stats


def leaves(document: Any, prefix: str = "") -> dict[str, Any]:
    """Every leaf of a JSON document with its path: the independent oracle of flatten."""
    if isinstance(document, dict):
        found: dict[str, Any] = {}
        for key, value in document.items():
            found.update(leaves(value, f"{prefix}{key}."))
        return found
    return {prefix[:-1]: document}


def variant(stats: LogStats, *, limited: int, path: float, infeasible: float) -> LogStats:
    changed = copy.deepcopy(stats)
    changed["violations"]["limited"] = limited
    changed["path_deviation_max_m"]["limited"] = path
    changed["infeasible_fraction"] = infeasible
    return changed


# -- the table -------------------------------------------------------------------------------


def test_every_figure_of_stats_json_is_a_column_with_its_value(sample_stats: LogStats) -> None:
    document = json.loads(json.dumps(sample_stats))  # as stats.json holds it
    table = stats_table([("fig9", document)])
    (row,) = table.to_dict("records")
    expected = leaves(document)
    warnings = expected.pop("warnings")
    for name, value in expected.items():
        assert row[name] == value, name
    assert row["warnings.count"] == len(warnings)
    assert list(table.columns[:4]) == ["log", "status", "failed", "error"]
    assert len(table.columns) == 4 + len(expected) + 2
    assert "per_wheel.fl.steer_rate_max.limited" in table.columns


def test_flatten_turns_lists_into_a_count_and_a_text() -> None:
    assert flatten({"a": {"b": 1, "c": {"d": None}}, "warnings": ["x", "y"], "e": "sim"}) == {
        "a.b": 1,
        "a.c.d": None,
        "warnings.count": 2,
        "warnings.text": "x | y",
        "e": "sim",
    }


def test_rows_keep_the_order_and_say_ok_fail_or_error(sample_stats: LogStats) -> None:
    bad = variant(sample_stats, limited=3, path=0.2, infeasible=0.1)
    without_case = copy.deepcopy(sample_stats)
    without_case["cases"] = {}
    outcomes = [("a", sample_stats), ("b", "b: no such file"), ("c", bad), ("d", without_case)]
    table = stats_table(outcomes, Gate(max_limited_violations=0, max_path_deviation=1.0))
    assert list(table["log"]) == ["a", "b", "c", "d"]
    assert list(table["status"]) == ["ok", "error", "FAIL", "ok"]
    assert table.loc[1, "error"] == "b: no such file"
    assert math.isnan(table.loc[1, "ticks"])
    assert table.loc[2, "failed"] == "c: limited violations 3 > 0 (--max-limited-violations)"
    case = next(c for c in table.columns if str(c).startswith("cases."))
    assert table.loc[3, case] == 0  # a case no tick had counts 0, for a log with statistics
    assert math.isnan(table.loc[1, case])  # and nothing for a log without


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_the_table_reads_back_as_written(
    sample_stats: LogStats, tmp_path: Path, suffix: str
) -> None:
    if suffix == ".parquet":
        pytest.importorskip("pyarrow", reason="the fleet extra (pip install 'wmr-limit[fleet]')")
    table = stats_table([("a", sample_stats), ("b", "b: broken")])
    path = tmp_path / f"fleet{suffix}"
    write_table(table, path)
    back = pd.read_csv(path) if suffix == ".csv" else pd.read_parquet(path)
    assert list(back.columns) == list(table.columns)
    assert list(back["log"]) == ["a", "b"]
    for name in ("ticks", "violations.limited", "path_deviation_max_m.limited"):
        assert back.loc[0, name] == pytest.approx(table.loc[0, name])
    assert [p.name for p in tmp_path.iterdir()] == [path.name]  # no temporary file left


def test_a_table_with_another_suffix_is_refused(tmp_path: Path) -> None:
    with pytest.raises(OutputError, match=r"fleet\.xlsx: cannot write a table with suffix"):
        write_table(pd.DataFrame({"log": []}), tmp_path / "fleet.xlsx")


@given(
    st.lists(
        st.tuples(
            st.sampled_from(["ok", "FAIL", "error"]),
            st.integers(0, 3),
            st.sampled_from([0.0, 0.5, 1.0]),
            st.sampled_from([0.0, 0.1]),
        ),
        max_size=12,
    )
)
def test_worst_first_is_errors_then_failures_then_largest_figures(
    rows: list[tuple[str, int, float, float]],
) -> None:
    table = pd.DataFrame(
        {
            "log": [f"log{i}" for i in range(len(rows))],
            "status": [r[0] for r in rows],
            "violations.limited": [np.nan if r[0] == "error" else r[1] for r in rows],
            "path_deviation_max_m.limited": [np.nan if r[0] == "error" else r[2] for r in rows],
            "infeasible_fraction": [np.nan if r[0] == "error" else r[3] for r in rows],
        }
    )
    rank = {"error": 0, "FAIL": 1, "ok": 2}
    expected = sorted(
        range(len(rows)),
        key=lambda i: (
            rank[rows[i][0]],
            *(-v if rows[i][0] != "error" else 0 for v in rows[i][1:]),
        ),
    )
    assert list(worst_first(table)["log"]) == [f"log{i}" for i in expected]


# -- the report ------------------------------------------------------------------------------------


def fleet(stats: LogStats) -> list[tuple[str, LogStats | str]]:
    outcomes: list[tuple[str, LogStats | str]] = [
        (f"bag{i:02d}", variant(stats, limited=0, path=0.1 * i, infeasible=0.01 * i))
        for i in range(30)
    ]
    outcomes[7] = ("bag07", variant(stats, limited=5, path=0.3, infeasible=0.2))
    outcomes[12] = ("bag<12>", "bag<12>: the file is empty")
    return outcomes


def test_the_markdown_report_puts_the_worst_logs_first(
    sample_stats: LogStats, tmp_path: Path
) -> None:
    gate = Gate(max_limited_violations=0, max_path_deviation=2.5)
    table = stats_table(fleet(sample_stats), gate)
    written = write_report(table, tmp_path / "fleet.md", gate=gate)
    assert written == [tmp_path / "fleet_histograms.png", tmp_path / "fleet.md"]
    assert written[0].read_bytes().startswith(b"\x89PNG")
    text = written[1].read_text()
    assert "30 logs: 24 ok, 5 broke a threshold, 1 without statistics (errors)." in text
    assert "--max-limited-violations 0, --max-path-deviation 2.5" in text
    rows = [line for line in text.splitlines() if line.startswith("| bag")]
    assert len(rows) == 20  # the worst 20 of 30
    assert [r.split(" | ")[0].removeprefix("| ") for r in rows[:5]] == [
        "bag<12>",  # no statistics
        "bag07",  # 5 limited violations
        "bag29",  # path deviation 2.9 m > 2.5
        "bag28",
        "bag27",
    ]
    assert "The worst 20 of 30 logs" in text
    assert "![The distribution of each figure over the logs](fleet_histograms.png)" in text
    spread = [line for line in text.splitlines() if line.startswith("| path deviation max")]
    assert spread == [
        "| path deviation max, limited (m) | 29 | 0 | 1.500 | 2.620 | 2.872 | 2.900 | 1.445 |"
    ]


def test_the_html_report_is_one_file_with_the_picture_inside(
    sample_stats: LogStats, tmp_path: Path
) -> None:
    table = stats_table(fleet(sample_stats))
    (page,) = write_report(table, tmp_path / "fleet.html")
    html = page.read_text()
    assert html.startswith("<!DOCTYPE html>") and html.rstrip().endswith("</html>")
    assert (
        '<img alt="The distribution of each figure over the logs" src="data:image/png;base64,'
        in html
    )
    assert "bag&lt;12&gt;" in html and "bag<12>" not in html
    assert '<tr class="error"><td>bag&lt;12&gt;</td>' in html
    assert [p.name for p in tmp_path.iterdir()] == ["fleet.html"]


def test_a_report_with_another_suffix_is_refused(tmp_path: Path) -> None:
    with pytest.raises(OutputError, match=r"fleet\.pdf: cannot write a report with suffix"):
        write_report(pd.DataFrame({"log": [], "status": []}), tmp_path / "fleet.pdf")


def test_the_histograms_hold_every_value_and_mark_the_thresholds() -> None:
    values = [0.0, 0.1, 0.1, 0.4, math.nan, 2.0]
    fig = fleet_histograms(
        [
            ("path (m)", values, 1.0),
            ("violations", [0, 0, 0, 0, 0, 0], 0),
            ("time", [1.0] * 6, None),
        ]
    )
    axes = {ax.get_gid(): ax for ax in fig.axes if ax.get_visible()}
    assert set(axes) == {"hist:path (m)", "hist:violations", "hist:time"}
    path = axes["hist:path (m)"]
    assert sum(p.get_height() for p in path.patches) == 5  # the NaN is left out ...
    assert "1 without a value" in path.get_title()  # ... and said so
    (line,) = [ln for ln in path.lines if ln.get_gid() == "threshold"]
    assert list(line.get_xdata()) == [1.0, 1.0]
    assert line.get_color() == "tab:red"  # a log is beyond it
    (ok_line,) = [ln for ln in axes["hist:violations"].lines if ln.get_gid() == "threshold"]
    assert ok_line.get_color() == "black"
    assert not [ln for ln in axes["hist:time"].lines if ln.get_gid() == "threshold"]
    assert sum(p.get_height() for p in axes["hist:time"].patches) == 6


@pytest.mark.parametrize(
    "values",
    [
        [math.pi / 2, math.pi / 2 + 4e-16, math.pi / 2],  # one value, up to rounding
        [8.92e-11, 8.92e-11, 1.24e-10],  # tiny but distinct
        [0.0, 0.0],
    ],
)
def test_every_value_is_counted_whatever_its_spread(values: list[float]) -> None:
    (ax,) = fleet_histograms([("figure", values, None)]).axes
    assert sum(p.get_height() for p in ax.patches) == len(values)


def test_the_report_draws_every_headline_figure(sample_stats: LogStats, tmp_path: Path) -> None:
    from wmr_limit import fleet_report

    drawn: list[str] = []
    real = fleet_report.fleet_histograms

    def spy(figures: Any, **kwargs: Any) -> Any:
        drawn.extend(label for label, _, _ in figures)
        return real(figures, **kwargs)

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(fleet_report, "fleet_histograms", spy)
        write_report(stats_table(fleet(sample_stats)), tmp_path / "r.md")
    assert drawn == [label for _, label in FLEET_FIGURES]


# -- the command line ------------------------------------------------------------------------


def test_stats_writes_the_table_and_the_report(tmp_path: Path) -> None:
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    table, report = tmp_path / "fleet.csv", tmp_path / "fleet.md"
    logs = [SAMPLES / "fig9.mcap", empty, SAMPLES / "fig9.csv"]
    result = runner.invoke(
        app,
        ["stats", *map(str, logs), "--table", str(table), "--report", str(report), "-j", "1"],
        catch_exceptions=False,
    )
    assert result.exit_code == 2  # the empty log
    assert f"wrote {table}" in result.stderr and f"wrote {report}" in result.stderr
    assert str(SAMPLES / "fig9.mcap") in result.stdout  # the usual table still goes to stdout
    frame = pd.read_csv(table)
    assert list(frame["log"]) == [str(p) for p in logs]
    assert list(frame["status"]) == ["ok", "error", "ok"]
    assert frame.loc[1, "error"].startswith(f"{empty}: the file is empty")
    assert "3 logs: 2 ok, 0 broke a threshold, 1 without statistics (errors)." in report.read_text()
    assert (tmp_path / "fleet_histograms.png").is_file()


def test_stats_refuses_a_table_it_cannot_write(tmp_path: Path) -> None:
    result = runner.invoke(
        app, ["stats", str(SAMPLES / "fig9.csv"), "--table", str(tmp_path / "t.json")]
    )
    assert result.exit_code == 2
    assert (
        result.stderr.strip()
        .splitlines()[-1]
        .startswith(
            f"wmr-limit: error: {tmp_path / 't.json'}: cannot write a table with suffix '.json'"
        )
    )
