"""The unlimited pipeline on the second core (wmr_limit._unlimited): a replay with the helper
is the replay without it, bit for bit; whatever the helper does not give is computed here;
no helper outlives its replay."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import pytest
from numpy.testing import assert_allclose

from wmr_limit import _cores, _unlimited
from wmr_limit.limiter import WheelState
from wmr_limit.pilot import PilotMode
from wmr_limit.replay import MeasuredStates, ReplayOptions, StateSource, TickRecord, run_ticks
from wmr_limit.robot import paper_robot
from wmr_limit.samples import fig9_log
from wmr_limit.ticks import UNLIMITED_SERIES, LoopRecord

ROBOT = paper_robot()
COMMANDS, _ = fig9_log(ROBOT)
TICKS = 2 * 2048 + 17  # three blocks of the loop


def desired(ticks: int = TICKS) -> np.ndarray:
    rows = np.array([[c.vx, c.vy, c.omega] for c in COMMANDS], dtype=np.float64)
    return np.resize(rows, (ticks, 3))


def measured(ticks: int = TICKS) -> MeasuredStates:
    rng = np.random.default_rng(11)
    steer = np.cumsum(rng.normal(0.0, 0.02, size=(ticks, 4)), axis=0)
    return MeasuredStates(steer, rng.normal(0.0, 5.0, size=(ticks, 4)), gap_ticks=0)


def replayed(
    pilot: PilotMode = PilotMode.TRACK,
    source: StateSource = StateSource.SIM,
    **kwargs: Any,
) -> TickRecord:
    options = ReplayOptions(pilot=pilot, state_source=source)
    if source == StateSource.LOG:
        states = measured()
        return run_ticks(ROBOT, options, desired(), states.initial(), states, **kwargs)
    return run_ticks(ROBOT, options, desired(), WheelState.at_rest(4), None, **kwargs)


def values(record: TickRecord) -> dict[str, Any]:
    """Everything of the record but the limiter's timing, floats as their bits."""
    out: dict[str, Any] = {}
    for name in record.__dataclass_fields__:
        value = getattr(record, name)
        if name == "limiter_us":
            continue
        if isinstance(value, np.ndarray) and value.dtype == np.float64:
            value = np.ascontiguousarray(value).view(np.uint64).tolist()
        elif isinstance(value, np.ndarray):
            value = value.tolist()
        out[name] = value
    return out


class Taken(NamedTuple):
    """One ``Helper.take`` of a replay: the helper, what it gave, the patience it was
    given and how long it waited (s)."""

    helper: _unlimited.Helper
    answer: int | None
    patience: float
    waited: float


@pytest.fixture
def helpers(monkeypatch: pytest.MonkeyPatch) -> Iterator[list[Taken]]:
    """Replays use the helper, whatever the machine, with time to spare for its start on
    these short replays (a loaded machine); each ``take`` is kept."""
    seen: list[Taken] = []
    take = _unlimited.Helper.take

    def spy(self: _unlimited.Helper, record: LoopRecord, patience: float) -> int | None:
        started = time.monotonic()
        answer = take(self, record, patience)
        seen.append(Taken(self, answer, patience, time.monotonic() - started))
        return answer

    monkeypatch.setattr(_unlimited, "pays", lambda ticks, beside_writer=False: True)
    monkeypatch.setattr(_unlimited, "WAIT_MARGIN_S", 60.0)
    monkeypatch.setattr(_unlimited.Helper, "take", spy)
    yield seen
    for taken in seen:
        assert taken.helper._process is None  # closed: killed or ended, and waited for


@pytest.fixture(scope="module")
def here() -> dict[tuple[PilotMode, StateSource], dict[str, Any]]:
    """The replays computed in this process alone."""
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(_unlimited, "pays", lambda ticks, beside_writer=False: False)
        return {
            (pilot, source): values(replayed(pilot, source))
            for pilot in PilotMode
            for source in StateSource
        }


@pytest.mark.parametrize("source", list(StateSource))
@pytest.mark.parametrize("pilot", list(PilotMode))
def test_a_replay_with_the_helper_is_the_replay_without(
    helpers: list[Taken],
    here: dict[tuple[PilotMode, StateSource], dict[str, Any]],
    pilot: PilotMode,
    source: StateSource,
) -> None:
    record = replayed(pilot, source)
    assert len(helpers) == 1 and helpers[0].answer is not None  # the helper's answer was taken
    assert record.saturated_unlimited == helpers[0].answer > 0
    assert values(record) == here[(pilot, source)]


def test_the_helper_runs_this_package_wherever_the_working_folder_went(
    monkeypatch: pytest.MonkeyPatch,
    tmp_path: Path,
    helpers: list[Taken],
    here: dict[tuple[PilotMode, StateSource], dict[str, Any]],
) -> None:
    """A '' entry on the path (``python -c``, notebooks) found this package where the
    process started; after a ``chdir`` to a folder holding another ``wmr_limit``, the
    helper still imports this one."""
    (tmp_path / "wmr_limit").mkdir()
    (tmp_path / "wmr_limit" / "__init__.py").write_text("raise SystemExit(7)\n")
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "path", ["", *sys.path])
    record = replayed()
    assert len(helpers) == 1 and helpers[0].answer is not None
    assert values(record) == here[(PilotMode.TRACK, StateSource.SIM)]


def test_a_helper_that_imported_another_package_gives_nothing(
    monkeypatch: pytest.MonkeyPatch,
    helpers: list[Taken],
    here: dict[tuple[PilotMode, StateSource], dict[str, Any]],
) -> None:
    """The helper checks that its ``wmr_limit`` is this process's file: here it is told of
    another, so it must refuse, and the work is done here."""
    monkeypatch.setattr(_unlimited, "_PACKAGE_INIT", "/nonexistent/wmr_limit/__init__.py")
    record = replayed()
    assert [taken.answer for taken in helpers] == [None]
    assert helpers[0].waited < 30.0  # it exited: not waited out
    assert values(record) == here[(PilotMode.TRACK, StateSource.SIM)]


def told(seen: list[tuple[int, dict[str, list[int]]]]) -> Callable[[LoopRecord, int], None]:
    """An ``on_block`` keeping, at each block, the limited series the loop has filled (the
    ones a writer fed meanwhile is told of, ``TicksDone``), as bits."""

    def on_block(record: LoopRecord, done: int) -> None:
        names = ("vx", "vy", "omega", "distance", "violation", "steer_lo", "steer_hi", "steer_set")
        seen.append(
            (
                done,
                {
                    name: record.series[name][: done * record.widths[name]].view(np.uint64).tolist()
                    for name in names
                },
            )
        )

    return on_block


@pytest.mark.parametrize("cpus", [2, 3])
def test_beside_a_writer_fed_while_the_loop_runs_the_helper_needs_a_third_cpu(
    monkeypatch: pytest.MonkeyPatch,
    here: dict[tuple[PilotMode, StateSource], dict[str, Any]],
    cpus: int,
) -> None:
    """With ``on_block`` (a run folder's diagnostics, whose helper has the second core) the
    helper runs only where a third CPU is free; either way the writer is told the same
    values, block by block, and the record is the same."""
    started: list[_unlimited.Helper | None] = []
    start = _unlimited.Helper.start

    def spy(*args: Any) -> _unlimited.Helper | None:
        started.append(start(*args))
        return started[-1]

    monkeypatch.setattr(_unlimited, "usable_cpus", lambda: cpus)
    monkeypatch.setattr(_unlimited, "MIN_TICKS", 0)
    monkeypatch.setattr(_unlimited, "WAIT_MARGIN_S", 60.0)
    monkeypatch.setattr(_unlimited.Helper, "start", staticmethod(spy))
    seen: list[tuple[int, dict[str, list[int]]]] = []
    record = replayed(on_block=told(seen))
    assert [done for done, _ in seen] == [2048, 4096, TICKS]
    assert len(started) == (1 if cpus >= _unlimited.CPUS_BESIDE_A_WRITER else 0)
    assert values(record) == here[(PilotMode.TRACK, StateSource.SIM)]
    with monkeypatch.context() as patch:
        patch.setattr(_unlimited, "usable_cpus", lambda: 1)
        alone: list[tuple[int, dict[str, list[int]]]] = []
        replayed(on_block=told(alone))
    assert seen == alone


@pytest.mark.parametrize(
    "failure",
    ["no process", "no temporary file", "the helper fails", "the helper is too slow"],
)
def test_what_the_helper_does_not_give_is_computed_here(
    monkeypatch: pytest.MonkeyPatch,
    helpers: list[Taken],
    here: dict[tuple[PilotMode, StateSource], dict[str, Any]],
    failure: str,
) -> None:
    def refuse(*args: object, **kwargs: object) -> None:
        raise OSError(24, "Too many open files")

    if failure == "no process":
        monkeypatch.setattr(_unlimited.subprocess, "Popen", refuse)
    elif failure == "no temporary file":
        monkeypatch.setattr(_unlimited.tempfile, "TemporaryFile", refuse)
    elif failure == "the helper fails":
        monkeypatch.setattr(_unlimited, "_SERVE", "raise SystemExit(3)")
    else:
        monkeypatch.setattr(_unlimited, "_SERVE", "import time; time.sleep(60)")
        monkeypatch.setattr(_unlimited, "WAIT_MARGIN_S", 0.2)
    began = time.monotonic()
    record = replayed(PilotMode.TRACK, StateSource.LOG)
    took = time.monotonic() - began
    started = failure in ("the helper fails", "the helper is too slow")
    assert [taken.answer for taken in helpers] == ([None] if started else [])
    assert values(record) == here[(PilotMode.TRACK, StateSource.LOG)]
    if failure == "the helper is too slow":
        # Waited about what computing it here takes, not the loop's time over.
        (taken,) = helpers
        assert taken.patience <= 0.2 + _unlimited.WAIT_SHARE * took  # (the loop: less)
        assert taken.waited < taken.patience + 1.0


def test_the_wait_after_the_loop_is_about_the_work_it_saves() -> None:
    assert _unlimited.patience(0.0) == _unlimited.WAIT_MARGIN_S
    assert _unlimited.patience(-1.0) == _unlimited.WAIT_MARGIN_S  # (a clock step back)
    assert_allclose(_unlimited.patience(10.0), 3.5 + _unlimited.WAIT_MARGIN_S, rtol=1e-12)
    # The share: about a third of the limited loop, what the unlimited pipeline costs.
    assert 0.25 <= _unlimited.WAIT_SHARE <= 0.5


def test_an_interrupted_replay_ends_its_helper(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    started: list[_unlimited.Helper] = []
    start = _unlimited.Helper.start

    def keep(*args: Any) -> _unlimited.Helper | None:
        helper = start(*args)
        assert helper is not None
        started.append(helper)
        return helper

    def interrupt(done: int, total: int) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(_unlimited, "pays", lambda ticks, beside_writer=False: True)
    monkeypatch.setattr(_unlimited, "_SERVE", "import time; time.sleep(60)")
    monkeypatch.setattr(_unlimited.Helper, "start", staticmethod(keep))
    with pytest.raises(KeyboardInterrupt):
        replayed(progress=interrupt)
    assert len(started) == 1 and started[0]._process is None


def test_an_interrupt_as_the_helper_starts_ends_it(monkeypatch: pytest.MonkeyPatch) -> None:
    """A Ctrl-C that lands just after the helper's process is made (held back, then
    delivered inside ``start``) ends that process before it propagates."""
    made: list[subprocess.Popen[bytes]] = []
    popen = subprocess.Popen

    def interrupted(*args: Any, **kwargs: Any) -> subprocess.Popen[bytes]:
        process = popen([sys.executable, "-c", "import time; time.sleep(60)"], **kwargs)
        made.append(process)
        os.kill(os.getpid(), signal.SIGINT)
        return process

    monkeypatch.setattr(_unlimited.subprocess, "Popen", interrupted)
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)  # (Python's default)
    try:
        with pytest.raises(KeyboardInterrupt):
            _unlimited.Helper.start(
                ROBOT, ReplayOptions().servo, desired(), WheelState.at_rest(4), True
            )
    finally:
        signal.signal(signal.SIGINT, previous)
    assert len(made) == 1 and made[0].returncode is not None  # ended and waited for


def test_inputs_that_do_not_pickle_leave_the_work_here() -> None:
    class Unpicklable:
        def __reduce__(self) -> Any:
            raise TypeError("cannot pickle this")

    robot: Any = Unpicklable()
    servo = ReplayOptions().servo
    assert _unlimited.Helper.start(robot, servo, desired(), WheelState.at_rest(4), True) is None


# The helper's answer, checked before a byte of it is used.


def answer_of(record: LoopRecord, ticks: int, saturated: int = 5) -> bytes:
    """An answer as the helper writes it, of ``record``'s unlimited series."""
    sizes = [record.series[name].size for name in UNLIMITED_SERIES]
    body = b"".join(record.series[name].tobytes() for name in UNLIMITED_SERIES)
    return _unlimited.HEAD.pack(ticks, saturated, *sizes) + body


def filled_record(ticks: int, piloted: bool) -> LoopRecord:
    record = LoopRecord(ticks, 4)
    rng = np.random.default_rng(3)
    for name in UNLIMITED_SERIES:
        width = record.widths[name]
        if width == 3 and not piloted:
            record.series[name] = record.series[name][:0]
        else:
            record.series[name] = rng.normal(size=ticks * width)
    return record


def helper_answering(payload: bytes, code: int = 0) -> _unlimited.Helper:
    answer = tempfile.TemporaryFile()  # noqa: SIM115 (the helper's close() closes it)
    script = f"import sys; sys.stdout.buffer.write({payload!r}); raise SystemExit({code})"
    process = subprocess.Popen([sys.executable, "-c", script], stdout=answer)
    return _unlimited.Helper(process, answer, TICKS_SMALL)


TICKS_SMALL = 7


@pytest.mark.parametrize("piloted", [True, False])
def test_a_complete_answer_fills_the_record(piloted: bool) -> None:
    given = filled_record(TICKS_SMALL, piloted)
    record = LoopRecord(TICKS_SMALL, 4)
    with helper_answering(answer_of(given, TICKS_SMALL)) as helper:
        assert helper.take(record, 10.0) == 5
    for name in UNLIMITED_SERIES:
        np.testing.assert_array_equal(record.series[name], given.series[name], err_msg=name)


def test_an_empty_wheel_series_of_a_three_wheel_robot_is_refused() -> None:
    """Only a pilot's series may be empty (not piloted), whatever the series' width: a
    wheel series of a three-wheel robot is three wide, as a pilot's."""
    rng = np.random.default_rng(5)
    series = {
        name: np.empty(0)
        if name in ("steer_des", "pilot_unl", "pose_unl")
        else rng.normal(size=3 * TICKS_SMALL)
        for name in UNLIMITED_SERIES
    }
    sizes = [series[name].size for name in UNLIMITED_SERIES]
    body = b"".join(series[name].tobytes() for name in UNLIMITED_SERIES)
    answer = _unlimited.HEAD.pack(TICKS_SMALL, 5, *sizes) + body
    with helper_answering(answer) as helper:
        assert helper.take(LoopRecord(TICKS_SMALL, 3), 10.0) is None


def _cut(data: bytes) -> bytes:
    return data[:-1]


def _longer(data: bytes) -> bytes:
    return data + b"\0"


def _other_ticks(data: bytes) -> bytes:
    head = list(_unlimited.HEAD.unpack(data[: _unlimited.HEAD.size]))
    head[0] += 1
    return _unlimited.HEAD.pack(*head) + data[_unlimited.HEAD.size :]


def _other_size(data: bytes) -> bytes:
    head = list(_unlimited.HEAD.unpack(data[: _unlimited.HEAD.size]))
    head[3] -= 4  # the second series a tick short, the third a tick long
    head[4] += 4
    return _unlimited.HEAD.pack(*head) + data[_unlimited.HEAD.size :]


def _head_only_part(data: bytes) -> bytes:
    return data[: _unlimited.HEAD.size - 1]


@pytest.mark.parametrize(
    "garble", [_cut, _longer, _other_ticks, _other_size, _head_only_part, lambda data: b""]
)
def test_an_answer_that_is_not_the_series_is_refused(garble: Callable[[bytes], bytes]) -> None:
    given = filled_record(TICKS_SMALL, piloted=True)
    with helper_answering(garble(answer_of(given, TICKS_SMALL))) as helper:
        assert helper.take(LoopRecord(TICKS_SMALL, 4), 10.0) is None


def test_a_helper_that_fails_is_refused_even_with_an_answer() -> None:
    given = filled_record(TICKS_SMALL, piloted=True)
    with helper_answering(answer_of(given, TICKS_SMALL), code=1) as helper:
        assert helper.take(LoopRecord(TICKS_SMALL, 4), 10.0) is None


def test_a_helper_past_its_patience_is_refused_and_ended() -> None:
    answer = tempfile.TemporaryFile()  # noqa: SIM115 (the helper's close() closes it)
    process = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"], stdout=answer)
    helper = _unlimited.Helper(process, answer, TICKS_SMALL)
    assert helper.take(LoopRecord(TICKS_SMALL, 4), 0.05) is None
    helper.close()
    assert process.returncode is not None and answer.closed
    helper.close()  # (twice: nothing left to end)


def test_the_helper_pays_on_a_long_replay_with_a_second_core(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setattr(_unlimited, "usable_cpus", lambda: 2)
    assert _unlimited.pays(_unlimited.MIN_TICKS)
    assert not _unlimited.pays(_unlimited.MIN_TICKS - 1)
    monkeypatch.setattr(_unlimited, "usable_cpus", lambda: 1)
    assert not _unlimited.pays(10**9)
    monkeypatch.setattr(_unlimited, "usable_cpus", lambda: 8)
    assert _unlimited.pays(10**9)
    assert _unlimited.pays(10**9, beside_writer=True)
    monkeypatch.setattr(_unlimited, "usable_cpus", lambda: 3)
    assert _unlimited.pays(_unlimited.MIN_TICKS, beside_writer=True)
    assert not _unlimited.pays(_unlimited.MIN_TICKS - 1, beside_writer=True)
    monkeypatch.setattr(_unlimited, "usable_cpus", lambda: 2)
    assert not _unlimited.pays(10**9, beside_writer=True)  # the writer's helper has the second
    monkeypatch.setattr(_cores.multiprocessing, "parent_process", lambda: object())
    assert not _unlimited.pays(10**9)  # a worker of a pool: its siblings have the cores


def test_a_run_folder_with_the_helper_beside_the_diagnostics_is_the_same(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    """`wmr-limit replay`'s path on a machine with a third CPU: the diagnostics formatted by
    their helper while the loop runs, the unlimited pipeline by this one; every file of the
    run folder is the one written with both computed here (the limiter's clock made
    constant: 1 us a call)."""
    import itertools

    from wmr_limit import replay as replay_module
    from wmr_limit import run
    from wmr_limit.batch import LogRequest, replay_to_folder

    log = Path(__file__).resolve().parents[1] / "sample_logs" / "fig9_ros2.mcap"
    monkeypatch.setattr(replay_module, "_LOOP_BLOCK", 64)
    monkeypatch.setattr(run, "_HELPER_MIN_TICKS", 0)
    monkeypatch.setattr(run, "_usable_cpus", lambda: 2)
    monkeypatch.setattr(_unlimited, "MIN_TICKS", 0)
    monkeypatch.setattr(_unlimited, "WAIT_MARGIN_S", 60.0)
    answers: list[int | None] = []
    take = _unlimited.Helper.take

    def spy(self: _unlimited.Helper, record: LoopRecord, patience: float) -> int | None:
        answers.append(take(self, record, patience))
        return answers[-1]

    monkeypatch.setattr(_unlimited.Helper, "take", spy)
    fed: list[Any] = []
    helper_for = run.DiagnosticsFeed.helper_for

    def diagnostics(self: run.DiagnosticsFeed, result: Any) -> Any:
        fed.append(helper_for(self, result))
        return fed[-1]

    monkeypatch.setattr(run.DiagnosticsFeed, "helper_for", diagnostics)
    files = {}
    ticks = []
    for name, cpus in (("both helpers", 3), ("here", 2)):
        monkeypatch.setattr(_unlimited, "usable_cpus", lambda cpus=cpus: cpus)
        monkeypatch.setattr(time, "perf_counter_ns", itertools.count(0, 1000).__next__)
        stats = replay_to_folder(LogRequest(log, ROBOT, ReplayOptions()), tmp_path / name)
        ticks.append(stats["ticks"])
        files[name] = {
            p.name: p.read_bytes() for p in (tmp_path / name).iterdir() if p.name != "run.json"
        }
    assert len(answers) == 1 and answers[0] is not None  # the helper's answer, on 3 CPUs
    # The diagnostics from their helper, every block, both times.
    blocks = -(-ticks[0] // 64)
    assert [helper.from_helper if helper is not None else None for helper in fed] == [blocks] * 2
    assert sorted(files["here"]) == sorted(files["both helpers"])
    for name, data in files["here"].items():
        assert files["both helpers"][name] == data, name
