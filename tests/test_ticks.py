"""The per-tick loop (wmr_limit.ticks) over long replays: every value of every tick kept,
in order, across the blocks it buffers them in."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from wmr_limit import ticks
from wmr_limit.limiter import WheelState
from wmr_limit.pilot import PilotMode
from wmr_limit.replay import ReplayOptions, TickRecord, run_ticks
from wmr_limit.robot import paper_robot
from wmr_limit.samples import fig9_log

ROBOT = paper_robot()
COMMANDS, _ = fig9_log(ROBOT)
BLOCK = 2048  # ticks.py's _BLOCK (test_block_is_the_loops); the lengths straddle its edges
LONG = 2 * BLOCK + 17


def desired(ticks: int) -> np.ndarray:
    rows = np.array([[c.vx, c.vy, c.omega] for c in COMMANDS], dtype=np.float64)
    return np.resize(rows, (ticks, 3))  # the sample drive, again and again


def loop(ticks: int, pilot: PilotMode) -> TickRecord:
    options = ReplayOptions(pilot=pilot)
    return run_ticks(ROBOT, options, desired(ticks), WheelState.at_rest(4), None)


def series(record: TickRecord) -> dict[str, np.ndarray]:
    """Every float series of the record but the limiter's timing."""
    return {
        f.name: np.asarray(getattr(record, f.name))
        for f in dataclasses.fields(record)
        if isinstance(getattr(record, f.name), np.ndarray) and f.name != "limiter_us"
    }


@pytest.fixture(scope="module", params=[PilotMode.TRACK, PilotMode.NONE], ids=str)
def long_run(request: pytest.FixtureRequest) -> tuple[PilotMode, TickRecord]:
    return request.param, loop(LONG, request.param)


@pytest.mark.parametrize("ticks", [1, BLOCK - 1, BLOCK, BLOCK + 1, LONG - 1])
def test_a_shorter_replay_is_the_start_of_a_longer_one(
    long_run: tuple[PilotMode, TickRecord], ticks: int
) -> None:
    """The loop is causal, so a replay of the first ``ticks`` commands is, value for value,
    the start of the long replay: a value lost, repeated or moved at a block's edge shows."""
    pilot, long = long_run
    short = loop(ticks, pilot)
    long_series, short_series = series(long), series(short)
    assert long_series.keys() == short_series.keys()
    assert len(long_series) == (22 if pilot == PilotMode.TRACK else 18)  # every series
    for name, values in short_series.items():
        assert values.shape[0] == ticks, name
        assert long_series[name].shape[0] == LONG, name
        np.testing.assert_array_equal(long_series[name][:ticks], values, err_msg=name)
    assert short.cases == long.cases[:ticks]
    assert len(long.limiter_us) == LONG and np.all(long.limiter_us >= 0)


def test_the_last_block_holds_the_last_commands() -> None:
    """Open loop, a feasible tick's command is the desired one unchanged: on the last,
    partly filled block the recorded commands are those of the same ticks of the drive."""
    long = loop(LONG, PilotMode.NONE)
    wanted = desired(LONG)
    command = np.asarray(long.command)
    tail = np.arange(2 * BLOCK, LONG)
    passing = tail[np.asarray(long.feasible)[tail]]
    assert passing.size > 0
    np.testing.assert_array_equal(command[passing], wanted[passing])


def test_block_is_the_loops() -> None:
    assert BLOCK == ticks._BLOCK
