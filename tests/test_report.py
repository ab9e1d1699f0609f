from __future__ import annotations

import xml.etree.ElementTree as ET

from wmr_limit.replay import replay
from wmr_limit.report import Gate, check_gates, junit_xml, markdown_table, summary, text_table
from wmr_limit.robot import paper_robot
from wmr_limit.samples import fig9_log
from wmr_limit.stats import compute_stats


def sample_stats() -> dict:  # type: ignore[type-arg]
    commands, states = fig9_log()
    return compute_stats(replay(iter(commands + states), paper_robot()))


STATS = sample_stats()


def test_default_gate_passes_the_sample() -> None:
    assert check_gates(STATS, Gate()) == []


def test_each_threshold_fails_with_value_and_threshold() -> None:
    failures = check_gates(
        STATS, Gate(max_infeasible_fraction=0.01, max_limited_violations=0, max_path_deviation=0.01)
    )
    names = [f.name for f in failures]
    assert names == ["infeasible fraction", "path deviation (m)"]
    message = failures[0].message("fig9.mcap")
    assert message.startswith("fig9.mcap: infeasible fraction 0.")
    assert "> 0.010 (--max-infeasible-fraction)" in message


def test_violations_gate() -> None:
    broken = dict(STATS, violations={"desired": 9, "limited": 3})
    (failure,) = check_gates(broken, Gate(max_limited_violations=2))
    assert failure.message("x") == "x: limited violations 3 > 2 (--max-limited-violations)"


def test_tables_have_one_row_per_log_and_a_total() -> None:
    rows = [
        ("a.mcap", STATS, []),
        ("b.mcap", STATS, check_gates(STATS, Gate(max_path_deviation=0.0))),
    ]
    text = text_table(rows).splitlines()
    assert len(text) == 4 and text[-1].startswith("total")
    assert text[1].rstrip().endswith("ok") and text[2].rstrip().endswith("FAIL")
    md = markdown_table(rows)
    assert md.count("\n| ") == 3  # header + 2 rows + total, header counted by the first line
    assert ":x: b.mcap: path deviation" in md


def test_junit_marks_failures_and_errors() -> None:
    rows = [
        ("a.mcap", STATS, []),
        ("b.mcap", STATS, check_gates(STATS, Gate(max_path_deviation=0.0))),
    ]
    root = ET.fromstring(junit_xml(rows, [("c.mcap", "c.mcap: not an MCAP or CSV log")]))
    assert root.attrib == {"name": "wmr-limit stats", "tests": "3", "failures": "1", "errors": "1"}
    cases = {c.attrib["name"]: c for c in root}
    assert cases["a.mcap"].find("failure") is None
    assert "path deviation" in cases["b.mcap"].find("failure").attrib["message"]  # type: ignore[union-attr]
    assert cases["c.mcap"].find("error") is not None


def test_summary_mentions_the_key_figures() -> None:
    text = summary("fig9.mcap", STATS, "fig9.wmr/")
    assert "580 ticks" in text
    assert "violating ticks" in text and "-> 0 limited" in text
    assert text.endswith("wrote fig9.wmr/")
