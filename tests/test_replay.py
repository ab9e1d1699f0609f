"""The replay engine and its statistics, on in-memory logs (no files)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from wmr_limit.errors import LogReadError
from wmr_limit.io.base import CommandSample, WheelSample
from wmr_limit.limiter import WheelState
from wmr_limit.pilot import PilotMode
from wmr_limit.replay import (
    CollectedSamples,
    ReplayOptions,
    StateSource,
    TicksDone,
    collect_samples,
    hold_commands,
    hold_states,
    integrate_path,
    replay,
    run_ticks,
    tick_grid,
)
from wmr_limit.robot import paper_robot
from wmr_limit.samples import fig9_log
from wmr_limit.servo import ServoConfig
from wmr_limit.stats import VIOLATION_TOLERANCE, compute_stats, set_value_dynamics

ROBOT = paper_robot()
T = ROBOT.period


def straight_then_sideways() -> list[CommandSample]:
    out = []
    for k in range(60):
        t = k * T
        out.append(CommandSample(t, 1.0, 0.0, 0.0) if k < 20 else CommandSample(t, 0.0, 0.5, 0.0))
    return out


def test_sim_mode_limited_set_values_keep_the_limits_and_servo_never_saturates() -> None:
    commands, states = fig9_log()
    result = replay(iter(commands + states), ROBOT)
    stats = compute_stats(result)
    assert stats["violations"]["limited"] == 0
    assert stats["violations"]["desired"] > 0  # the sample path does break the limits
    assert stats["servo_saturated_ticks"]["limited"] == 0
    assert stats["servo_saturated_ticks"]["unlimited"] > 0
    assert stats["steer_rate_max"]["limited"] <= math.pi / 2 + VIOLATION_TOLERANCE
    assert stats["steer_accel_max"]["limited"] <= 10 * math.pi / 2 + VIOLATION_TOLERANCE
    assert stats["steer_rate_max"]["desired"] > math.pi / 2
    assert stats["slip_rms"]["limited"] < 1e-6 < stats["slip_rms"]["unlimited"]


def test_ideal_servo_unlimited_pipeline_has_no_slip() -> None:
    options = ReplayOptions(servo=ServoConfig(kind="ideal"))
    result = replay(iter(straight_then_sideways()), ROBOT, options)
    stats = compute_stats(result)
    assert stats["slip_rms"]["unlimited"] < 1e-9
    assert stats["path_deviation_max_m"]["unlimited"] < 1e-9


def test_zero_order_hold_and_timeout() -> None:
    commands = [CommandSample(0.0, 1.0, 0.0, 0.0), CommandSample(2.0, 0.5, 0.0, 0.0)]
    result = replay(iter(commands), ROBOT)
    vx = result.trace.vx_des
    t = result.trace.t
    assert vx[0] == 1.0
    assert np.all(vx[(t > 0.5 + 1e-9) & (t < 2.0 - 1e-9)] == 0.0)  # stale after 0.5 s
    assert vx[-1] == 0.5
    assert result.counts.stale_command_ticks == 29
    assert any("taken as zero" in w for w in result.warnings)


def test_unsorted_and_duplicate_timestamps_are_sorted_and_counted() -> None:
    commands = [
        CommandSample(0.1, 1.0, 0.0, 0.0),
        CommandSample(0.0, 0.5, 0.0, 0.0),
        CommandSample(0.1, 2.0, 0.0, 0.0),
        CommandSample(0.2, 1.0, 0.0, 0.0),
    ]
    result = replay(iter(commands), ROBOT)
    assert result.trace.vx_des[0] == 0.5
    assert result.trace.vx_des[2] == 2.0  # the last of the duplicates
    assert any("out of time order" in w for w in result.warnings)
    assert any("share a timestamp" in w for w in result.warnings)


def test_log_mode_needs_wheel_states() -> None:
    with pytest.raises(LogReadError, match="`state_source` log needs measured wheel states"):
        replay(
            iter(straight_then_sideways()), ROBOT, ReplayOptions(state_source="log"), source="x.csv"
        )


def test_log_mode_uses_measured_states() -> None:
    commands, states = fig9_log()
    result = replay(iter(commands + states), ROBOT, ReplayOptions(state_source="log"))
    measured = result.trace.wheels("steer_meas")
    lo = result.trace.wheels("steer_lo")
    hi = result.trace.wheels("steer_hi")
    # Windows are built around the measured angle (+ its first-difference rate, Eq. 10).
    assert np.all(lo <= measured + 0.1) and np.all(hi >= measured - 0.1)
    assert compute_stats(result)["ticks"] == len(commands)


def test_no_commands_is_a_clear_error() -> None:
    with pytest.raises(LogReadError, match="no desired commands"):
        replay(iter([WheelSample(0.0, (0.0,) * 4, (0.0,) * 4)]), ROBOT, source="empty.csv")


def test_wheel_count_mismatch_is_a_clear_error() -> None:
    samples = [CommandSample(0.0, 1, 0, 0), WheelSample(0.0, (0.0,) * 3, (0.0,) * 3)]
    with pytest.raises(LogReadError, match="3 wheels but the robot has 4"):
        replay(iter(samples), ROBOT, source="three.csv")


def test_far_future_timestamp_is_refused() -> None:
    samples = [CommandSample(0.0, 1, 0, 0), CommandSample(4e9, 1, 0, 0)]
    with pytest.raises(LogReadError, match="a timestamp is probably wrong"):
        replay(iter(samples), ROBOT, source="future.mcap")


def test_period_override() -> None:
    result = replay(iter(straight_then_sideways()), ROBOT, ReplayOptions(period=0.01))
    assert result.period == 0.01
    assert result.ticks == 296


def test_integrate_path_of_a_circle() -> None:
    # 1 m/s at 1 rad/s for 2 pi s: back at the start (midpoint rule, 1e-3 s steps).
    steps = round(2 * math.pi / 1e-3)
    twist = np.tile([1.0, 0.0, 1.0], (steps + 1, 1))
    x, y, _yaw = integrate_path(twist, 2 * math.pi / steps)
    assert x[-1] == pytest.approx(0.0, abs=1e-6)
    assert y[-1] == pytest.approx(0.0, abs=1e-6)
    assert np.max(y) == pytest.approx(2.0, abs=1e-4)


def test_set_value_dynamics_first_differences() -> None:
    angles = np.array([[0.1], [0.3], [0.4]])
    rates, accels = set_value_dynamics(angles, np.array([0.0]), 0.1)
    np.testing.assert_allclose(rates[:, 0], [1.0, 2.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(accels[:, 0], [10.0, 10.0, -10.0], atol=1e-9)


def test_stats_keys_match_the_documented_schema() -> None:
    stats = compute_stats(replay(iter(straight_then_sideways()), ROBOT))
    for key in (
        "ticks",
        "duration_s",
        "limits",
        "infeasible_ticks",
        "modified_ticks",
        "violations",
        "steer_rate_max",
        "steer_accel_max",
        "slip_rms",
        "path_deviation_max_m",
        "path_deviation_final_m",
        "command_deviation_rms",
        "limiter_us",
        "per_wheel",
    ):
        assert key in stats
    assert set(stats["violations"]) == {"desired", "limited"}
    assert set(stats["slip_rms"]) == {"unlimited", "limited"}
    assert set(stats["command_deviation_rms"]) == {"vx", "vy", "omega", "scaled"}
    assert set(stats["limiter_us"]) == {"p50", "p99", "max"}
    assert set(stats["per_wheel"]) == set(ROBOT.wheel_names)


def test_an_hour_without_commands_is_taken_as_a_bad_timestamp() -> None:
    samples = [CommandSample(0.0, 1, 0, 0), CommandSample(7200.0, 1, 0, 0)]
    with pytest.raises(LogReadError, match=r"jump by 7.2e\+03 s after t=0.000000"):
        replay(iter(samples), ROBOT, source="gap.mcap")


def test_period_option_range_names_the_option() -> None:
    from wmr_limit.errors import ConfigError

    with pytest.raises(ConfigError, match=r"key 'period': must be between 1e-06 and 10 s") as err:
        replay(iter(straight_then_sideways()), ROBOT, ReplayOptions(period=1e-300))
    assert err.value.key == "period"  # the CLI says --period


# -- the stages, each on its own --------------------------------------------------------


def _collected(
    commands: list[CommandSample], states: list[WheelSample] | None = None
) -> CollectedSamples:
    return collect_samples(iter([*commands, *(states or [])]), ROBOT, "<test>")


def test_tick_grid_runs_from_the_first_command_to_the_last_on_the_period() -> None:
    times = np.array([10.0, 10.02, 10.5])
    grid = tick_grid(times, 0.1, "<test>")
    assert grid.first == 100
    np.testing.assert_allclose(grid.times, 10.0 + 0.1 * np.arange(6), rtol=0, atol=1e-12)
    assert tick_grid(np.array([3.0]), 0.05, "<test>").times.tolist() == [3.0]


def test_tick_grid_lies_on_the_grid_of_the_clock() -> None:
    """Ticks are k T on the samples' clock (seconds since the log's start), the first at or
    after the first command; a command a float rounding after a grid point is on it."""
    grid = tick_grid(np.array([0.012, 0.5]), 0.1, "<test>")
    assert grid.first == 1
    assert grid.times.tolist() == [0.1 * k for k in range(1, 6)]
    assert tick_grid(np.array([0.2 + 1e-7, 0.3]), 0.1, "<test>").first == 2


def test_a_replay_starts_its_clock_at_the_logs_first_message() -> None:
    """Wheel states 0.012 s before the first command: t = 0 is the first state, ticks are
    on 0.05 s multiples of that clock, and tick k's log time is start + k T, in integer ns."""
    start = 1_700_000_000_003_000_000  # ns, an epoch clock
    offset = 0.012
    commands = [CommandSample(start / 1e9 + offset + 0.05 * k, 0.2, 0.0, 0.0) for k in range(20)]
    states = [WheelSample(start / 1e9 + 0.05 * k, (0.0,) * 4, (0.0,) * 4) for k in range(21)]
    result = replay(iter(commands + states), ROBOT, start_ns=start)
    assert result.start_ns == start
    assert result.first_tick == 1  # 0.05 s: the first grid point after the first command
    assert result.trace.t.tolist() == [0.05 * k for k in range(1, 20)]
    stamps = result.log_times_ns()
    assert stamps == [start + 50_000_000 * k for k in range(1, 20)]
    assert np.all(result.trace.vx_des == 0.2)  # every tick holds a fresh command
    assert [result.log_time_ns(k) for k in range(result.ticks)] == stamps


@pytest.mark.parametrize("start", [0, 1_700_000_000_003_000_000, 2**63 - 7, 2**64 - 10**9])
@pytest.mark.parametrize("shift", [0, 5, -3])
def test_log_times_as_an_array_are_the_ints(start: int, shift: int) -> None:
    """The unsigned 64-bit log times are ``log_times_ns()`` plus the shift, exactly (also
    across 2**63 and up to the last u64), or refused with the value where one falls out."""
    commands = [CommandSample(0.05 * k, 0.2, 0.0, 0.0) for k in range(20)]
    result = replay(iter(commands), ROBOT, ReplayOptions(pilot=PilotMode.NONE))
    result = dataclasses.replace(result, start_ns=start, first_tick=3)
    expected = [t + shift for t in result.log_times_ns()]
    if all(0 <= t < 2**64 for t in expected):
        times = result.log_times_ns_array(shift)
        assert times.dtype == np.uint64
        assert times.tolist() == expected
    else:
        bad = next(t for t in expected if not 0 <= t < 2**64)
        with pytest.raises(ValueError, match=f"{bad} ns is outside"):
            result.log_times_ns_array(shift)


def test_log_times_as_an_array_end_at_the_last_u64_and_take_numpy_starts() -> None:
    commands = [CommandSample(0.05 * k, 0.2, 0.0, 0.0) for k in range(20)]
    result = replay(iter(commands), ROBOT, ReplayOptions(pilot=PilotMode.NONE))
    last = result.log_times_ns()[-1]
    top = dataclasses.replace(result, start_ns=result.start_ns + 2**64 - 1 - last)
    assert int(top.log_times_ns_array()[-1]) == 2**64 - 1  # the last u64 itself
    with pytest.raises(ValueError, match=f"{2**64} ns is outside"):
        top.log_times_ns_array(1)
    # A start given as a numpy integer (an API caller's): the same values.
    start = 1_700_000_000_000_000_000
    numpy_start = dataclasses.replace(result, start_ns=np.int64(start))
    python_start = dataclasses.replace(result, start_ns=start)
    assert numpy_start.log_times_ns_array(5).tolist() == python_start.log_times_ns_array(5).tolist()
    assert numpy_start.log_time_ns(3) == python_start.log_time_ns(3)
    assert type(numpy_start.log_time_ns(3)) is int


def test_a_sample_stamped_on_a_tick_is_held_at_that_tick() -> None:
    """On an epoch clock float seconds resolve 0.24 us: commands stamped exactly on the
    ticks must still each be held at their own tick (no one-tick delays here and there)."""
    start_s = 1_700_000_000.003
    commands = [CommandSample(start_s + 0.05 * k, float(k), 0.0, 0.0) for k in range(200)]
    result = replay(iter(commands), ROBOT, ReplayOptions(pilot=PilotMode.NONE))
    assert result.trace.vx_des.tolist() == [float(k) for k in range(200)]


def test_tick_grid_refuses_a_pause_of_hours_with_the_place() -> None:
    with pytest.raises(LogReadError, match=r"jump by .* after t=1\.000000"):
        tick_grid(np.array([0.0, 1.0, 1.0 + 7200.0]), 0.05, "<test>")


def test_hold_commands_zeroes_stale_ticks_and_says_which() -> None:
    data = _collected([CommandSample(0.0, 1.0, 0.0, 0.0), CommandSample(1.0, 0.0, 2.0, 0.5)])
    ticks = np.arange(0.0, 1.05, 0.25)  # 0, .25, .5, .75, 1.0
    desired, stale = hold_commands(data, ticks, timeout=0.3)
    assert stale.tolist() == [False, False, True, True, False]
    assert desired.tolist() == [[1, 0, 0], [1, 0, 0], [0, 0, 0], [0, 0, 0], [0, 2, 0.5]]


def test_hold_states_fills_missing_wheels_and_counts_gaps() -> None:
    nan = float("nan")
    states = [
        WheelSample(0.0, (0.1, 0.2, 0.3, 0.4), (1.0, 1.0, 1.0, 1.0)),
        WheelSample(0.1, (nan, 0.5, nan, nan), (2.0, nan, 2.0, 2.0)),  # a partial message
    ]
    data = _collected([CommandSample(0.0, 0.0, 0.0, 0.0)], states)
    measured = hold_states(data, np.array([0.0, 0.1, 0.2, 1.0]), timeout=0.5)
    assert measured is not None
    assert measured.steer[1].tolist() == [0.1, 0.5, 0.3, 0.4]
    assert measured.drive[1].tolist() == [2.0, 1.0, 2.0, 2.0]
    assert measured.gap_ticks == 1  # t = 1.0 is 0.9 s after the last state
    np.testing.assert_allclose(measured.rates(0.1)[1], [0.0, 3.0, 0.0, 0.0])
    assert hold_states(_collected([CommandSample(0.0, 0, 0, 0)]), np.array([0.0]), 0.5) is None


def test_run_ticks_alone_gives_the_replays_record() -> None:
    commands, _ = fig9_log(ROBOT)
    whole = replay(iter(commands), ROBOT)
    desired = np.column_stack([whole.trace.vx_des, whole.trace.vy_des, whole.trace.omega_des])
    record = run_ticks(ROBOT, ReplayOptions(), desired, WheelState.at_rest(4), None)
    assert np.array_equal(record.steer_set, whole.trace.steer_set)
    assert np.array_equal(record.command[:, 1], whole.trace.vy_opt)
    assert record.cases == whole.trace.case.tolist()


def test_a_wheel_value_no_state_carries_is_a_warning_not_a_silent_zero() -> None:
    nan = float("nan")
    states = [WheelSample(k * T, (0.0,) * 4, (1.0, 1.0, nan, 1.0)) for k in range(5)]
    commands = [CommandSample(k * T, 0.1, 0.0, 0.0) for k in range(5)]
    result = replay(iter(commands + states), ROBOT, ReplayOptions(state_source="log"))  # type: ignore[arg-type]
    assert result.warnings == [
        "no wheel-state sample has a drive speed for wheel 'rl'; taken as 0 rad/s"
    ]


def test_the_pilot_option_is_checked() -> None:
    from wmr_limit.errors import ConfigError

    with pytest.raises(ConfigError, match="must be one of track, none") as err:
        ReplayOptions(pilot="magic").validate()  # type: ignore[arg-type]
    assert err.value.key == "pilot"


@pytest.mark.parametrize("mode", ["sim", "log"])
def test_on_ticks_is_told_of_every_tick_in_order_with_the_traces_values(mode: str) -> None:
    """The blocks told to ``on_ticks`` while the loop runs cover the ticks once each, in
    order, and hold the values the trace then holds, bit for bit (a writer takes them
    before the replay returns); they cannot be written to."""
    from wmr_limit import replay as replay_module

    commands, states = fig9_log(ROBOT)
    long = [c._replace(t=c.t + lap * 30.0) for lap in range(8) for c in commands] + [
        s._replace(t=s.t + lap * 30.0) for lap in range(8) for s in states
    ]
    told: list[TicksDone] = []

    def on_ticks(done: TicksDone) -> None:  # the values as they are when told (copies)
        assert not done.steer_set.flags.writeable and not done.t.flags.writeable
        told.append(
            dataclasses.replace(
                done,
                **{name: np.array(getattr(done, name)) for name in TICKS_DONE_ARRAYS},
            )
        )

    result = replay(
        iter(long), ROBOT, ReplayOptions(state_source=StateSource(mode)), on_ticks=on_ticks
    )
    trace = result.trace
    assert trace.ticks > 2 * replay_module._LOOP_BLOCK  # blocks of the loop, and a part one
    assert [d.start for d in told] == [0, *(d.stop for d in told[:-1])]
    assert told[-1].stop == trace.ticks and {d.total for d in told} == {trace.ticks}
    for name in TICKS_DONE_ARRAYS:
        joined = np.concatenate([getattr(d, name) for d in told])
        expected = getattr(trace, name)
        assert joined.dtype == expected.dtype and joined.shape == expected.shape, name
        assert joined.tobytes() == expected.tobytes(), name  # bit for bit, NaN included
    assert [c for d in told for c in d.case] == list(trace.case)


TICKS_DONE_ARRAYS = (
    "t", "feasible", "modified", "icr_distance", "violation", "limiter_us",
    "steer_lo", "steer_hi", "steer_set",
)  # fmt: skip


def test_without_on_ticks_the_replay_is_the_same() -> None:
    commands, states = fig9_log(ROBOT)
    told: list[object] = []
    with_it = replay(iter([*commands, *states]), ROBOT, on_ticks=told.append).trace
    without = replay(iter([*commands, *states]), ROBOT).trace
    assert told
    for name, values in without.columns():
        if name != "limiter_us":
            np.testing.assert_array_equal(dict(with_it.columns())[name], values, err_msg=name)
