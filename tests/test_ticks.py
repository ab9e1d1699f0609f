"""The per-tick loop (wmr_limit.ticks) over long replays: every value of every tick kept,
in order, across the blocks of ticks it is given and packs (replay._LOOP_BLOCK)."""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator

import numpy as np
import pytest

from wmr_limit import replay
from wmr_limit.limiter import WheelState
from wmr_limit.limits import steering_window
from wmr_limit.pilot import PilotMode, Pose
from wmr_limit.replay import MeasuredStates, ReplayOptions, StateSource, TickRecord, run_ticks
from wmr_limit.robot import paper_robot
from wmr_limit.samples import fig9_log
from wmr_limit.servo import ServoConfig
from wmr_limit.ticks import (
    LOOP_SERIES,
    PILOT_SERIES,
    UNLIMITED_SERIES,
    LoopBlock,
    run_loop,
    run_unlimited,
)

ROBOT = paper_robot()
COMMANDS, _ = fig9_log(ROBOT)
BLOCK = 2048  # replay._LOOP_BLOCK (test_block_is_the_loops); the lengths straddle its edges
LONG = 2 * BLOCK + 17


def desired(ticks: int) -> np.ndarray:
    rows = np.array([[c.vx, c.vy, c.omega] for c in COMMANDS], dtype=np.float64)
    return np.resize(rows, (ticks, 3))  # the sample drive, again and again


def measured(ticks: int) -> MeasuredStates:
    """Wheel states for ``log`` mode: a random walk of the steering, random drive speeds."""
    rng = np.random.default_rng(7)
    steer = np.cumsum(rng.normal(0.0, 0.02, size=(LONG, 4)), axis=0)
    drive = rng.normal(0.0, 5.0, size=(LONG, 4))
    return MeasuredStates(steer[:ticks].copy(), drive[:ticks].copy(), gap_ticks=0)


def loop(ticks: int, pilot: PilotMode, source: StateSource = StateSource.SIM) -> TickRecord:
    options = ReplayOptions(pilot=pilot, state_source=source)
    if source == StateSource.LOG:
        states = measured(ticks)
        return run_ticks(ROBOT, options, desired(ticks), states.initial(), states)
    return run_ticks(ROBOT, options, desired(ticks), WheelState.at_rest(4), None)


def series(record: TickRecord) -> dict[str, np.ndarray]:
    """Every float series of the record but the limiter's timing."""
    return {
        f.name: np.asarray(getattr(record, f.name))
        for f in dataclasses.fields(record)
        if isinstance(getattr(record, f.name), np.ndarray) and f.name != "limiter_us"
    }


@pytest.fixture(
    scope="module",
    params=[
        (PilotMode.TRACK, StateSource.SIM),
        (PilotMode.NONE, StateSource.SIM),
        (PilotMode.TRACK, StateSource.LOG),
    ],
    ids=lambda p: f"{p[0]}-{p[1]}",
)
def long_run(request: pytest.FixtureRequest) -> tuple[PilotMode, StateSource, TickRecord]:
    pilot, source = request.param
    return pilot, source, loop(LONG, pilot, source)


@pytest.mark.parametrize("ticks", [1, BLOCK - 1, BLOCK, BLOCK + 1, LONG - 1])
def test_a_shorter_replay_is_the_start_of_a_longer_one(
    long_run: tuple[PilotMode, StateSource, TickRecord], ticks: int
) -> None:
    """The loop is causal, so a replay of the first ``ticks`` commands (and, in ``log``
    mode, states) is, value for value, the start of the long replay: a value, a pose or a
    state lost, repeated or moved at a block's edge shows."""
    pilot, source, long = long_run
    short = loop(ticks, pilot, source)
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
    assert BLOCK == replay._LOOP_BLOCK


def test_log_mode_sees_each_ticks_state() -> None:
    """In ``log`` mode the limiter sees the measured state of its own tick, in every block:
    each tick's steering windows are Eq. 11-13 of that tick's measured angle and rate
    (Eq. 10), a state moved by a tick at a block's edge shows."""
    states = measured(LONG)
    options = ReplayOptions(state_source=StateSource.LOG)
    record = run_ticks(ROBOT, options, desired(LONG), states.initial(), states)
    rates = states.rates(ROBOT.period)
    windows = [
        [
            steering_window(
                float(states.steer[k, i]),
                float(rates[k, i]),
                period=ROBOT.period,
                max_rate=wheel.limits.steer_rate,
                max_accel=wheel.limits.steer_accel,
            )
            for i, wheel in enumerate(ROBOT.wheels)
        ]
        for k in range(LONG)
    ]
    lo = np.array([[w.lo for w in row] for row in windows])
    hi = np.array([[w.hi for w in row] for row in windows])
    # The limiter computes Eq. 13 in its own order of operations: equal to a few ulps.
    np.testing.assert_allclose(record.steer_lo, lo, rtol=0, atol=1e-12)
    np.testing.assert_allclose(record.steer_hi, hi, rtol=0, atol=1e-12)


def test_the_blocks_must_hold_every_tick() -> None:
    rows = desired(10).tolist()
    blocks = [(rows[:4], None, None), (rows[4:], None, None)]
    limiter = replay.make_limiter("paper", ROBOT)
    config = ServoConfig()
    initial = WheelState.at_rest(4)
    record = run_loop(ROBOT, limiter.step, config, blocks, 10, initial)
    assert len(record.cases) == 10
    with pytest.raises(ValueError, match="the blocks hold 10 ticks, not 11"):
        run_loop(ROBOT, limiter.step, config, blocks, 11, initial)
    with pytest.raises(ValueError, match="the blocks hold 10 ticks, not 9"):
        run_loop(ROBOT, limiter.step, config, blocks, 9, initial)
    half_piloted = [(rows[:4], None, [Pose(0.0, 0.0, 0.0)] * 4), (rows[4:], None, None)]
    with pytest.raises(ValueError, match="give every block a reference path, or none"):
        run_loop(ROBOT, limiter.step, config, half_piloted, 10, initial)


@pytest.mark.parametrize(
    ("pilot", "source"),
    [
        (PilotMode.TRACK, StateSource.SIM),
        (PilotMode.NONE, StateSource.SIM),
        (PilotMode.TRACK, StateSource.LOG),
        (PilotMode.NONE, StateSource.LOG),
    ],
)
def test_each_pipeline_alone_gives_its_values_of_both(
    pilot: PilotMode, source: StateSource
) -> None:
    """The unlimited pipeline reads nothing of the limited one: ``run_unlimited`` gives the
    unlimited series of ``run_loop`` bit for bit, and ``run_loop(unlimited=False)`` its
    limited ones, over several blocks (what lets a helper process compute the first)."""
    ticks = BLOCK + 5
    wanted = desired(ticks)
    states = measured(ticks) if source == StateSource.LOG else None
    initial = states.initial() if states is not None else WheelState.at_rest(4)
    path = replay.integrate_path(wanted, ROBOT.period) if pilot == PilotMode.TRACK else None
    given = (states, states.rates(ROBOT.period)) if states is not None else None
    config = ServoConfig()

    def blocks() -> Iterator[LoopBlock]:
        return replay._loop_blocks(wanted, path, given)

    both = run_loop(
        ROBOT, replay.make_limiter("paper", ROBOT).step, config, blocks(), ticks, initial
    )
    limited = run_loop(
        ROBOT, replay.make_limiter("paper", ROBOT).step, config, blocks(), ticks, initial,
        unlimited=False,
    )  # fmt: skip
    alone = run_unlimited(ROBOT, config, blocks(), ticks, initial)
    assert both.saturated_unlimited == alone.saturated_unlimited > 0
    assert both.saturated_limited == limited.saturated_limited
    assert both.cases == limited.cases and both.flags == limited.flags
    for name in LOOP_SERIES + PILOT_SERIES:
        if name == "limiter_us":
            continue
        other = alone if name in UNLIMITED_SERIES else limited
        expected = both.series[name]
        assert expected.size == (
            0 if name in PILOT_SERIES and path is None else ticks * both.widths[name]
        )
        if name in UNLIMITED_SERIES:
            assert np.any(expected != 0.0) or expected.size == 0, name
        np.testing.assert_array_equal(
            other.series[name].view(np.uint64),
            expected.view(np.uint64),
            err_msg=name,
        )


def test_the_unlimited_pipeline_alone_needs_every_tick() -> None:
    rows = desired(10).tolist()
    blocks = [(rows[:4], None, None), (rows[4:], None, None)]
    with pytest.raises(ValueError, match="the blocks hold 10 ticks, not 11"):
        run_unlimited(ROBOT, ServoConfig(), blocks, 11, WheelState.at_rest(4))
    half_piloted = [(rows[:4], None, [Pose(0.0, 0.0, 0.0)] * 4), (rows[4:], None, None)]
    with pytest.raises(ValueError, match="give every block a reference path, or none"):
        run_unlimited(ROBOT, ServoConfig(), half_piloted, 10, WheelState.at_rest(4))
