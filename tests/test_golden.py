"""Golden stats.json for the shipped sample logs (sim and log state sources, piloted as
by default and open loop).

The numbers may only change on purpose: rerun with ``WMR_LIMIT_UPDATE_GOLDEN=1`` to rewrite
``tests/golden/*.json`` and review the diff.  Timings (``limiter_us``) are left out; floats
are compared with a relative tolerance of 1e-9 (absolute 1e-12).
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

import pytest

from wmr_limit.batch import replay_log
from wmr_limit.io.detect import open_log
from wmr_limit.replay import ReplayOptions
from wmr_limit.robot import paper_robot

ROOT = Path(__file__).resolve().parents[1]
GOLDEN = Path(__file__).parent / "golden"
CASES = [
    ("fig9.mcap", "sim", "track"),
    ("fig9_ros2.mcap", "sim", "track"),
    ("fig9.csv", "sim", "track"),
    ("fig9.mcap", "log", "track"),
    ("fig9.mcap", "sim", "none"),
    ("fig9.mcap", "log", "none"),
]


def without_timings(stats: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in stats.items() if k != "limiter_us"}


def assert_close(actual: Any, expected: Any, where: str = "") -> None:
    if isinstance(expected, dict):
        assert isinstance(actual, dict) and set(actual) == set(expected), where
        for key in expected:
            assert_close(actual[key], expected[key], f"{where}.{key}")
    elif isinstance(expected, list):
        assert isinstance(actual, list) and len(actual) == len(expected), where
        for i, (a, e) in enumerate(zip(actual, expected, strict=True)):
            assert_close(a, e, f"{where}[{i}]")
    elif isinstance(expected, float):
        assert math.isclose(actual, expected, rel_tol=1e-9, abs_tol=1e-12), (
            where,
            actual,
            expected,
        )
    else:
        assert actual == expected, (where, actual, expected)


@pytest.mark.parametrize(
    ("name", "state", "pilot"), CASES, ids=[f"{n}-{s}-{p}" for n, s, p in CASES]
)
def test_sample_stats_match_the_golden_file(name: str, state: str, pilot: str) -> None:
    robot = paper_robot()
    options = ReplayOptions(state_source=state, pilot=pilot)  # type: ignore[arg-type]
    with open_log(ROOT / "sample_logs" / name, robot) as reader:
        _, stats = replay_log(reader, robot, options)
    actual = json.loads(json.dumps(without_timings(stats)))
    golden = GOLDEN / f"{name.replace('.', '_')}_{state}_{pilot}.json"
    if os.environ.get("WMR_LIMIT_UPDATE_GOLDEN"):
        golden.write_text(json.dumps(actual, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    expected = json.loads(golden.read_text(encoding="utf-8"))
    assert_close(actual, expected)


def test_the_three_encodings_give_the_same_sim_replay() -> None:
    documents = [
        json.loads((GOLDEN / f"{n.replace('.', '_')}_{s}_{p}.json").read_text(encoding="utf-8"))
        for n, s, p in CASES
        if s == "sim" and p == "track"
    ]
    for other in documents[1:]:
        assert_close(other, documents[0])
