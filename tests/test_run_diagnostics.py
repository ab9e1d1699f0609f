"""The ``/wmr/limiter`` diagnostics of commands.mcap: the column-wise formatter against
``json.dumps`` of the same values, tick by tick."""

from __future__ import annotations

import collections
import dataclasses
import json
import math
from pathlib import Path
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


# -- the helper process that formats them on the second core (issue 14) --------------------


def helper_threads() -> list[str]:
    import threading

    return [t.name for t in threading.enumerate() if t.name == "wmr-limit-diagnostics"]


@pytest.mark.parametrize("block", [500, FIG9.ticks])
def test_the_helper_gives_the_same_messages(block: int, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(run, "_DIAGNOSTICS_BLOCK", block)
    with run._DiagnosticsHelper(FIG9, force=True) as helper:
        written = list(helper.messages())
        process = helper._process
    assert written == reference(FIG9)
    blocks = -(-FIG9.ticks // block)
    assert helper.from_helper == blocks  # every block came from the helper
    assert process is not None and process.returncode is not None  # ended
    assert helper_threads() == []


def test_a_helper_that_cannot_start_changes_nothing(monkeypatch: pytest.MonkeyPatch) -> None:
    import subprocess

    def no_processes(*args: object, **kwargs: object) -> None:
        raise OSError(11, "Resource temporarily unavailable")

    monkeypatch.setattr(subprocess, "Popen", no_processes)
    monkeypatch.setattr(run, "_DIAGNOSTICS_BLOCK", 500)
    with run._DiagnosticsHelper(FIG9, force=True) as helper:
        assert list(helper.messages()) == reference(FIG9)
    assert helper.from_helper == 0


def fail_at_frame(number: int, failure: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """Make the helper's ``number``-th frame (counted as they are taken, whichever way they
    were read) fail: ``ends`` (none), ``garbles`` (a body that does not decompress, or one
    byte short when not compressed) or ``lengths`` (lengths its body does not hold)."""
    from wmr_limit import _jsontext

    real = _jsontext.frame_messages
    frames: list[int] = []

    def failing(frame: _jsontext.Frame, decompressor: Any = None) -> list[bytes] | None:
        frames.append(1)
        if len(frames) != number:
            return real(frame, decompressor)
        if failure == "ends":
            return None
        if failure == "garbles":
            body = frame.body[:8] + b"\0" * 8 if decompressor is not None else frame.body[:-1]
            return real(frame._replace(body=body), decompressor)
        lengths = np.frombuffer(frame.lengths, dtype="<u4").copy()
        lengths[-1] += 1
        return real(frame._replace(lengths=lengths.tobytes()), decompressor)

    monkeypatch.setattr(_jsontext, "frame_messages", failing)


@pytest.mark.parametrize("failure", ["ends", "garbles"])
def test_a_helper_that_fails_part_way_is_replaced(
    failure: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The blocks from the failure on are formatted here: the same messages."""
    fail_at_frame(2, failure, monkeypatch)
    monkeypatch.setattr(run, "_DIAGNOSTICS_BLOCK", 100)
    with run._DiagnosticsHelper(FIG9, force=True) as helper:
        process = helper._process
        assert process is not None
        assert list(helper.messages()) == reference(FIG9)
        # Ended at the failure, not left formatting blocks nobody reads until the close.
        assert process.wait(timeout=10) != 0
    assert helper.from_helper == 1
    assert helper_threads() == []


def test_leaving_early_ends_the_helper(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(run, "_DIAGNOSTICS_BLOCK", 100)
    with pytest.raises(KeyboardInterrupt), run._DiagnosticsHelper(FIG9, force=True) as helper:
        process = helper._process
        for count, _ in enumerate(helper.messages()):
            if count == 150:
                raise KeyboardInterrupt
    assert process is not None and process.returncode is not None
    assert helper_threads() == []


def test_the_helper_is_used_only_where_it_pays(monkeypatch: pytest.MonkeyPatch) -> None:
    import multiprocessing
    import os
    import sys

    assert 1 <= run._usable_cpus() <= (os.cpu_count() or 1)
    long_enough = run._HELPER_MIN_TICKS
    ticks = FIG9.trace.ticks
    assert ticks < long_enough  # the sample: formatted here
    assert not run._DiagnosticsHelper.pays(FIG9)
    monkeypatch.setattr(run, "_HELPER_MIN_TICKS", ticks)
    monkeypatch.setattr(run, "_usable_cpus", lambda: 2)
    assert run._DiagnosticsHelper.pays(FIG9)
    monkeypatch.setattr(run, "_usable_cpus", lambda: 1)
    assert not run._DiagnosticsHelper.pays(FIG9)
    monkeypatch.setattr(run, "_usable_cpus", lambda: 8)
    monkeypatch.setattr(sys, "frozen", True, raising=False)  # a PyInstaller app
    assert not run._DiagnosticsHelper.pays(FIG9)
    monkeypatch.delattr(sys, "frozen")
    monkeypatch.setattr(multiprocessing, "parent_process", lambda: object())  # a worker
    assert not run._DiagnosticsHelper.pays(FIG9)


def test_a_run_written_with_the_helper_is_byte_for_byte_the_same(
    tmp_path: Any, monkeypatch: pytest.MonkeyPatch
) -> None:

    from wmr_limit.batch import LogRequest, replay_request
    from wmr_limit.replay import ReplayOptions

    log = Path(__file__).resolve().parents[1] / "sample_logs" / "fig9_ros2.mcap"
    reader, result, stats = replay_request(LogRequest(log, ROBOT, ReplayOptions()))
    helpers: list[run._DiagnosticsHelper] = []
    real = run._DiagnosticsHelper

    def recorded(result: ReplayResult) -> run._DiagnosticsHelper:
        helpers.append(real(result))
        return helpers[-1]

    monkeypatch.setattr(run, "_DiagnosticsHelper", recorded)
    monkeypatch.setattr(run, "_DIAGNOSTICS_BLOCK", 700)
    files = {}
    for name, minimum in (("here", 10**9), ("helper", 0)):
        monkeypatch.setattr(run, "_HELPER_MIN_TICKS", minimum)
        monkeypatch.setattr(run, "_usable_cpus", lambda: 2)
        out = tmp_path / name
        out.mkdir()
        run.write_run(out, log, reader, result, stats)
        files[name] = {p.name: p.read_bytes() for p in out.iterdir() if p.name != "run.json"}
    assert [h.from_helper for h in helpers] == [0, -(-result.ticks // 700)]
    assert files["helper"] == files["here"]


def test_a_stuck_helper_is_ended_not_waited_for(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(run, "_RUN_HELPER", "import time; time.sleep(120)")
    monkeypatch.setattr(run, "_HELPER_PATIENCE_S", 0.5)
    monkeypatch.setattr(run, "_DIAGNOSTICS_BLOCK", 500)
    with run._DiagnosticsHelper(FIG9, force=True) as helper:
        process = helper._process
        assert list(helper.messages()) == reference(FIG9)
    assert helper.from_helper == 0
    assert process is not None and process.returncode is not None
    assert helper_threads() == []


# -- the helper fed while the replay's loop runs (DiagnosticsFeed) ---------------------------

SAMPLE_LOG = (
    __import__("pathlib").Path(__file__).resolve().parents[1] / "sample_logs" / "fig9_ros2.mcap"
)


def fed_replay(
    monkeypatch: pytest.MonkeyPatch, *, pays: bool = True, loop_block: int = 100
) -> tuple[Any, ReplayResult, Any, run.DiagnosticsFeed]:
    """The sample log replayed with a feed as its ``on_ticks``, the loop's blocks
    ``loop_block`` ticks long; the feed is left open (the caller closes it)."""
    from wmr_limit import replay as replay_module
    from wmr_limit.batch import LogRequest, replay_request
    from wmr_limit.replay import ReplayOptions

    monkeypatch.setattr(replay_module, "_LOOP_BLOCK", loop_block)
    monkeypatch.setattr(run, "_HELPER_MIN_TICKS", 0 if pays else 10**9)
    monkeypatch.setattr(run, "_usable_cpus", lambda: 2)
    feed = run.DiagnosticsFeed(ROBOT.wheel_names)
    try:
        reader, result, stats = replay_request(
            LogRequest(SAMPLE_LOG, ROBOT, ReplayOptions()), on_ticks=feed.add
        )
    except BaseException:
        feed.close()
        raise
    return reader, result, stats, feed


def run_files(out: Any) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in out.iterdir() if p.name != "run.json"}


def test_a_run_fed_while_replaying_is_byte_for_byte_the_same(
    tmp_path: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The same result written with the feed's helper (which formatted every block of the
    loop, compressed) and without it: the same files."""
    reader, result, stats, feed = fed_replay(monkeypatch)
    with feed:
        helper = feed.helper_for(result)
        assert helper is not None
        process = helper._process
        for name, diagnostics in (("fed", feed), ("here", None)):
            if diagnostics is None:
                monkeypatch.setattr(run, "_HELPER_MIN_TICKS", 10**9)  # formatted in this process
            (tmp_path / name).mkdir()
            run.write_run(
                tmp_path / name, SAMPLE_LOG, reader, result, stats, diagnostics=diagnostics
            )
        assert helper.from_helper == -(-result.ticks // 100) > 3  # every block, from the helper
    assert run_files(tmp_path / "fed") == run_files(tmp_path / "here")
    assert process is not None and process.returncode is not None
    assert helper_threads() == []


def test_the_fed_helpers_messages_are_json_dumps(monkeypatch: pytest.MonkeyPatch) -> None:
    _, result, _, feed = fed_replay(monkeypatch, loop_block=7)
    with feed:
        helper = feed.helper_for(result)
        assert helper is not None
        assert list(helper.messages()) == reference(result)
        assert helper.from_helper == -(-result.ticks // 7)


def test_a_feed_declines_where_a_helper_does_not_pay(monkeypatch: pytest.MonkeyPatch) -> None:
    _, result, _, feed = fed_replay(monkeypatch, pays=False)
    with feed:
        assert feed.helper_for(result) is None
        assert feed._helper is None  # none was started


@pytest.mark.parametrize("change", ["another replay", "a value", "a block short", "shifted"])
def test_a_feed_of_other_ticks_is_not_used(change: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """A feed whose blocks are not the result's ticks is passed over (and its helper ended):
    the result's own diagnostics are written."""
    _, result, _, feed = fed_replay(monkeypatch)
    with feed:
        helper = feed._helper
        assert helper is not None
        process = helper._process
        if change == "another replay":
            result = FIG9  # other ticks
        elif change == "a value":
            trace = dataclasses.replace(result.trace, violation=result.trace.violation.copy())
            trace.violation[-1] += 1e-9
            result = dataclasses.replace(result, trace=trace)
        elif change == "a block short":
            feed._sums.pop()
        else:
            feed._sums.pop(0)
        assert feed.helper_for(result) is None
        assert feed._helper is None
        assert process is not None and process.wait(timeout=10) is not None
    assert helper_threads() == []


@pytest.mark.parametrize("failure", ["ends", "garbles", "lengths"])
def test_a_fed_helper_that_fails_part_way_is_replaced(
    failure: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    fail_at_frame(3, failure, monkeypatch)
    _, result, _, feed = fed_replay(monkeypatch)
    with feed:
        helper = feed.helper_for(result)
        assert helper is not None
        assert list(helper.messages()) == reference(result)
        assert helper.from_helper == 2
    assert helper_threads() == []


def test_an_interrupted_replay_ends_the_fed_helper(monkeypatch: pytest.MonkeyPatch) -> None:
    from wmr_limit import replay as replay_module
    from wmr_limit.replay import TicksDone

    monkeypatch.setattr(replay_module, "_LOOP_BLOCK", 50)
    monkeypatch.setattr(run, "_HELPER_MIN_TICKS", 0)
    monkeypatch.setattr(run, "_usable_cpus", lambda: 2)
    commands, states = fig9_log(ROBOT)
    started: list[Any] = []
    with pytest.raises(KeyboardInterrupt), run.DiagnosticsFeed(ROBOT.wheel_names) as feed:

        def on_ticks(done: TicksDone) -> None:
            feed.add(done)
            if not started:
                assert feed._helper is not None
                started.append(feed._helper._process)
            if done.start >= 150:
                raise KeyboardInterrupt

        replay(iter([*commands, *states]), ROBOT, on_ticks=on_ticks)
    assert started and started[0] is not None
    assert started[0].returncode is not None  # ended with the feed
    assert helper_threads() == []


def test_blocks_are_given_before_the_messages_are_taken() -> None:
    helper = run._DiagnosticsHelper(FIG9)
    with helper, pytest.raises(ValueError, match="after end"):
        helper.add(next(run._diagnostic_blocks(FIG9)))
    fed = run._DiagnosticsHelper.fed_while_replaying(ROBOT.wheel_names)
    with fed, pytest.raises(ValueError, match="before end"):
        next(fed.messages())


def test_replay_to_folder_formats_the_diagnostics_while_replaying(
    tmp_path: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    """`wmr-limit replay`'s path: the feed's helper wrote every message of commands.mcap's
    diagnostics channel, one a tick, as JSON."""
    from mcap.reader import make_reader

    from wmr_limit import replay as replay_module
    from wmr_limit.batch import LogRequest, replay_to_folder
    from wmr_limit.replay import ReplayOptions

    monkeypatch.setattr(replay_module, "_LOOP_BLOCK", 64)
    monkeypatch.setattr(run, "_HELPER_MIN_TICKS", 0)
    monkeypatch.setattr(run, "_usable_cpus", lambda: 2)
    used: list[run._DiagnosticsHelper | None] = []
    real = run.DiagnosticsFeed.helper_for

    def spied(self: run.DiagnosticsFeed, result: ReplayResult) -> run._DiagnosticsHelper | None:
        used.append(real(self, result))
        return used[-1]

    monkeypatch.setattr(run.DiagnosticsFeed, "helper_for", spied)
    # trace.csv's helper: the one the feed started at the loop's last block.
    csv_helpers: list[Any] = []
    real_csv_helper = run.DiagnosticsFeed.csv_helper

    def handed(self: run.DiagnosticsFeed) -> Any:
        csv_helpers.append(real_csv_helper(self))
        return csv_helpers[-1]

    monkeypatch.setattr(run.DiagnosticsFeed, "csv_helper", handed)
    made: list[run._CsvRows] = []
    real_rows = run._CsvRows

    def recorded(*args: Any, **kwargs: Any) -> run._CsvRows:
        made.append(real_rows(*args, **kwargs))
        return made[-1]

    monkeypatch.setattr(run, "_CsvRows", recorded)
    stats = replay_to_folder(LogRequest(SAMPLE_LOG, ROBOT, ReplayOptions()), tmp_path / "run")
    assert len(used) == 1 and used[0] is not None
    assert used[0].from_helper == -(-stats["ticks"] // 64)
    # Taken by trace.csv's rows (then the feed's close had none left), which it formatted.
    assert csv_helpers[0] is not None and csv_helpers[1:] == [None]
    assert csv_helpers[0].returncode is not None
    assert len(made) == 1 and made[0].from_helper > 0
    with (tmp_path / "run" / "commands.mcap").open("rb") as stream:
        messages = [
            json.loads(m.data)
            for _, channel, m in make_reader(stream).iter_messages()
            if channel.topic == "/wmr/limiter"
        ]
    assert len(messages) == stats["ticks"]
    assert [m["t"] for m in messages] == sorted(m["t"] for m in messages)
    assert helper_threads() == []


def test_a_feed_whose_trace_changed_in_place_is_not_used(
    tmp_path: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The blocks are the trace's own memory: a value changed in place after the replay
    (here 0.0 to -0.0, which the text tells apart and numpy's equality does not) is seen,
    the fed helper is ended, and the run holds the values as they are now."""
    reader, result, stats, feed = fed_replay(monkeypatch)
    with feed:
        helper = feed._helper
        assert helper is not None
        process = helper._process
        zeros = np.flatnonzero(result.trace.violation == 0.0)
        assert zeros.size > 0
        result.trace.violation[zeros[-1]] = -0.0
        assert feed.helper_for(result) is None
        assert process is not None and process.wait(timeout=10) is not None
        assert helper_threads() == []
        (tmp_path / "run").mkdir()
        run.write_run(tmp_path / "run", SAMPLE_LOG, reader, result, stats, diagnostics=feed)
    from mcap.reader import make_reader

    with (tmp_path / "run" / "commands.mcap").open("rb") as stream:
        texts = [
            m.data
            for _, channel, m in make_reader(stream).iter_messages()
            if channel.topic == "/wmr/limiter"
        ]
    assert len(texts) == result.ticks
    assert [k for k, text in enumerate(texts) if b'"violation":-0.0,' in text] == [zeros[-1]]


def test_a_fed_helper_that_could_not_start_or_died_is_passed_over(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """No zstandard for the helper's frames, or a helper killed during the replay: the feed
    gives no helper (write_run formats as without a feed, with its own helper if it pays)."""
    import sys

    monkeypatch.setitem(sys.modules, "zstandard", None)  # import zstandard fails
    _, result, _, feed = fed_replay(monkeypatch)
    with feed:
        assert feed._helper is not None and feed._helper._process is None
        assert feed.helper_for(result) is None
    monkeypatch.delitem(sys.modules, "zstandard")
    _, result, _, feed = fed_replay(monkeypatch)
    with feed:
        assert feed._helper is not None and feed._helper._process is not None
        feed._helper._process.kill()
        feed._helper._process.wait()
        assert feed.helper_for(result) is None
    assert helper_threads() == []


def test_a_frame_of_no_messages_reads_back() -> None:
    import io

    import zstandard

    from wmr_limit import _jsontext

    for compressor, decompressor in (
        (None, None),
        (zstandard.ZstdCompressor(write_checksum=True), zstandard.ZstdDecompressor()),
    ):
        for messages in ([], [b""], [b"a", b"", b"bc"]):
            for rows in (b"", b"1.0,2.0,3.0,4.0\n" * len(messages)):
                stream = io.BytesIO()
                _jsontext.write_frame(stream, messages, compressor, rows)
                stream.seek(0)
                frame = _jsontext.read_frame(stream)
                assert frame is not None
                assert _jsontext.frame_messages(frame, decompressor) == messages
                ticks = len(messages)
                assert _jsontext.frame_rows(frame, ticks, decompressor) == (rows or None)
                assert _jsontext.read_frame(stream) is None  # the end


def test_a_feed_told_first_of_later_ticks_starts_no_helper(monkeypatch: pytest.MonkeyPatch) -> None:
    """Given the ticks from the middle on (a feed attached late), no helper starts: the
    first ticks' diagnostics would be missing from its blocks."""
    from wmr_limit.replay import TicksDone

    monkeypatch.setattr(run, "_HELPER_MIN_TICKS", 0)
    monkeypatch.setattr(run, "_usable_cpus", lambda: 2)
    trace = FIG9.trace
    late = TicksDone(
        start=10,
        stop=trace.ticks,
        total=trace.ticks,
        t=trace.t[10:],
        feasible=trace.feasible[10:],
        modified=trace.modified[10:],
        case=list(trace.case[10:]),
        icr_distance=trace.icr_distance[10:],
        violation=trace.violation[10:],
        limiter_us=trace.limiter_us[10:],
        steer_lo=trace.steer_lo[10:],
        steer_hi=trace.steer_hi[10:],
        steer_set=trace.steer_set[10:],
        vx_opt=trace.vx_opt[10:],
        vy_opt=trace.vy_opt[10:],
        omega_opt=trace.omega_opt[10:],
    )
    with run.DiagnosticsFeed(ROBOT.wheel_names) as feed:
        feed.add(late)
        assert feed._helper is None
        assert feed.helper_for(FIG9) is None


@pytest.mark.skipif(not hasattr(__import__("os"), "getpriority"), reason="no process priorities")
def test_the_helper_runs_below_the_replaying_process() -> None:
    """Fed while the loop runs, the helper must not take turns with the loop (which times
    each limiter call): on Linux it takes the idle policy, elsewhere the lowest priority."""
    import os
    import time

    ours = os.getpriority(os.PRIO_PROCESS, 0)
    helper = run._DiagnosticsHelper.fed_while_replaying(ROBOT.wheel_names)
    with helper:
        process = helper._process
        assert process is not None

        def lowered() -> bool:
            assert process is not None
            if hasattr(os, "SCHED_IDLE"):
                return bool(os.sched_getscheduler(process.pid) == os.SCHED_IDLE)
            return bool(os.getpriority(os.PRIO_PROCESS, process.pid) == min(ours + 19, 19))

        deadline = time.monotonic() + 20
        while not lowered():
            assert time.monotonic() < deadline, "the helper's priority did not change"
            time.sleep(0.01)


def test_while_the_loop_runs_no_thread_serves_the_helper(monkeypatch: pytest.MonkeyPatch) -> None:
    """Fed, the helper's pipes are served between the loop's blocks by this thread (no
    thread asks for the GIL during a timed limiter call); the threads start at the end."""
    from wmr_limit.replay import TicksDone

    seen: list[tuple[bool, list[str]]] = []
    real = run.DiagnosticsFeed.add

    def add(self: run.DiagnosticsFeed, done: TicksDone) -> None:
        real(self, done)
        assert self._helper is not None
        seen.append((self._helper._pumping, helper_threads()))

    monkeypatch.setattr(run.DiagnosticsFeed, "add", add)
    _, result, _, feed = fed_replay(monkeypatch)
    with feed:
        # Pumped while the loop runs; after its last block (the hash, the writing's start)
        # the threads serve the pipes.
        assert len(seen) > 3 and all(pumping and not threads for pumping, threads in seen[:-1])
        assert seen[-1] == (False, ["wmr-limit-diagnostics"] * 2)
        helper = feed.helper_for(result)
        assert helper is not None and not helper._pumping
        assert len(helper_threads()) == 2
        assert list(helper.messages()) == reference(result)
        assert helper.from_helper == len(seen)
    assert helper_threads() == []


@pytest.mark.parametrize("where", ["no non-blocking pipes", "pipes that will not block again"])
def test_pipes_that_cannot_be_pumped_change_nothing(
    where: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Where the pipes cannot be made non-blocking, the threads serve them from the start;
    where they cannot be made blocking again, the helper is ended: the same messages."""
    real = run._set_blocking

    def refusing(process: Any, *, blocking: bool) -> bool:
        if blocking == (where == "pipes that will not block again"):
            return False
        return real(process, blocking=blocking)

    monkeypatch.setattr(run, "_set_blocking", refusing)
    _, result, _, feed = fed_replay(monkeypatch)
    with feed:
        helper = feed._helper
        assert helper is not None
        assert not helper._pumping
        if where == "pipes that will not block again":  # ended at the loop's last block
            assert helper._process is None
            assert feed.helper_for(result) is None
        else:
            assert feed.helper_for(result) is helper
            assert list(helper.messages()) == reference(result)
            assert helper.from_helper == -(-result.ticks // 100)
    assert helper_threads() == []


@pytest.mark.parametrize("pipe", [4096, 3 * 4096])
def test_narrow_pipes_pumped_give_the_same_messages(
    pipe: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Pipes narrower than a block's pickle and a frame, pumped all the same: partial
    writes, frames cut across reads and a frame's start left for the drainer; the same
    messages, every block from the helper."""
    monkeypatch.setattr(run, "_PIPE_BYTES", pipe)
    monkeypatch.setattr(run, "_PUMP_MIN_BYTES", pipe)
    _, result, _, feed = fed_replay(monkeypatch, loop_block=50)
    with feed:
        helper = feed.helper_for(result)
        assert helper is not None
        assert list(helper.messages()) == reference(result)
        assert helper.from_helper == -(-result.ticks // 50)
    assert helper_threads() == []


def test_pipes_too_narrow_to_pump_are_served_by_the_threads(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setattr(run, "_PUMP_MIN_BYTES", 1 << 40)  # wider than any pipe
    seen: list[bool] = []
    real = run.DiagnosticsFeed.add

    def add(self: run.DiagnosticsFeed, done: Any) -> None:
        real(self, done)
        assert self._helper is not None
        seen.append(self._helper._pumping)

    monkeypatch.setattr(run.DiagnosticsFeed, "add", add)
    _, result, _, feed = fed_replay(monkeypatch)
    with feed:
        assert seen and not any(seen)
        helper = feed.helper_for(result)
        assert helper is not None
        assert list(helper.messages()) == reference(result)
        assert helper.from_helper == -(-result.ticks // 100)
    assert helper_threads() == []


def test_a_helper_killed_while_the_loop_runs_changes_nothing(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The pipes of a helper killed mid-replay break (its input) or end (its output): the
    replay goes on, and the feed gives no helper."""
    from wmr_limit.replay import TicksDone

    real = run.DiagnosticsFeed.add

    def add(self: run.DiagnosticsFeed, done: TicksDone) -> None:
        real(self, done)
        assert self._helper is not None and self._helper._process is not None
        if done.start == 200:
            self._helper._process.kill()
            self._helper._process.wait()

    monkeypatch.setattr(run.DiagnosticsFeed, "add", add)
    _, result, _, feed = fed_replay(monkeypatch)
    with feed:
        assert result.ticks > 300
        assert feed.helper_for(result) is None
    assert helper_threads() == []


def test_whole_frames_are_taken_from_the_front_of_a_buffer() -> None:
    import io

    from wmr_limit import _jsontext

    stream = io.BytesIO()
    blocks = [[b"a", b"bc"], [], [b"def"]]
    rows = [b"0.0,1.0,2.0,3.0\n4.0,5.0,6.0,7.0\n", b"", b"8.0,9.0,1e-05,nan\n"]
    ends = [0]  # where each frame ends in the stream
    for messages, block_rows in zip(blocks, rows, strict=True):
        _jsontext.write_frame(stream, messages, rows=block_rows)
        ends.append(stream.tell())
    data = stream.getvalue()
    for cut in range(len(data) + 1):
        buffer = bytearray(data[:cut])
        taken = _jsontext.take_frames(buffer)
        whole = max(i for i, end in enumerate(ends) if end <= cut)
        assert [_jsontext.frame_messages(f) for f in taken] == blocks[:whole]
        assert [f.rows for f in taken] == rows[:whole]
        assert buffer == data[ends[whole] : cut]  # a frame's start stays
        buffer += data[cut:]
        rest = _jsontext.take_frames(buffer)
        assert [_jsontext.frame_messages(f) for f in taken + rest] == blocks
        assert [f.rows for f in taken + rest] == rows
        assert buffer == bytearray()


# -- commands.csv's rows, formatted with the diagnostics ---------------------------------------


def assert_rows_hold(rows: bytes, result: ReplayResult) -> None:
    """``rows`` are one line a tick of t, vx, vy, omega, each cell the ``repr`` of the
    trace's value: read back, the same bits (the oracle: parsing, not formatting)."""
    trace = result.trace
    lines = rows.decode("ascii").splitlines()
    assert len(lines) == trace.ticks
    cells = [line.split(",") for line in lines]
    assert all(len(row) == 4 for row in cells)
    assert all(repr(float(cell)) == cell for row in cells for cell in row)  # shortest
    values = np.array([[float(cell) for cell in row] for row in cells], dtype=np.float64)
    expected = np.column_stack([trace.t, trace.vx_opt, trace.vy_opt, trace.omega_opt])
    assert values.view(np.int64).tolist() == expected.view(np.int64).tolist()


def test_the_fed_helper_formats_commands_csv_rows(monkeypatch: pytest.MonkeyPatch) -> None:
    import io

    _, result, _, feed = fed_replay(monkeypatch, loop_block=70)
    with feed:
        helper = feed.helper_for(result)
        assert helper is not None
        rows = io.BytesIO()
        assert list(helper.messages(rows)) == reference(result)
        assert helper.from_helper == -(-result.ticks // 70)  # rows and messages, each block
        assert helper.rows_written == result.ticks
    assert_rows_hold(rows.getvalue(), result)


def test_the_rows_are_what_write_commands_csv_writes(tmp_path: Path) -> None:
    import io

    from wmr_limit.io import writers

    trace = FIG9.trace
    commands = np.column_stack([trace.vx_opt, trace.vy_opt, trace.omega_opt])
    writers.write_commands_csv(tmp_path / "commands.csv", trace.t, commands)
    with run._DiagnosticsHelper(FIG9, force=True) as helper:
        rows = io.BytesIO()
        list(helper.messages(rows))
    assert helper.from_helper > 0
    written = (tmp_path / "commands.csv").read_bytes()
    assert written == b"t,vx,vy,omega\n" + rows.getvalue()
    assert_rows_hold(rows.getvalue(), FIG9)


@settings(max_examples=60, deadline=None)
@given(
    st.lists(
        st.tuples(*[st.floats(allow_nan=True, allow_infinity=True, width=64)] * 4),
        max_size=40,
    )
)
def test_command_rows_are_write_commands_csvs_on_any_values(rows: list[Any]) -> None:
    """The helper's formatter and the writer's (two implementations: the helper cannot
    import the package) give the same bytes, NaN, infinities, -0.0 and subnormals too."""
    import tempfile

    from wmr_limit import _jsontext
    from wmr_limit.io import writers

    values = np.array(rows, dtype=np.float64).reshape(-1, 4)
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "commands.csv"
        writers.write_commands_csv(path, values[:, 0], values[:, 1:])
        written = path.read_bytes()
    rows_text = _jsontext.command_rows(*values.T)
    assert written == _jsontext.COMMANDS_CSV_HEADER + rows_text


@pytest.mark.parametrize("failure", ["none", "a row short", "garbled"])
def test_a_fed_helper_whose_rows_fail_is_replaced(
    failure: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The helper's third frame's rows fail the check: that block's rows and messages and
    every later block's are formatted here, the helper ended; the same bytes."""
    import io

    from wmr_limit import _jsontext

    real = _jsontext.frame_rows
    frames: list[int] = []

    def failing(frame: _jsontext.Frame, ticks: int, decompressor: Any = None) -> bytes | None:
        frames.append(1)
        if len(frames) != 3:
            return real(frame, ticks, decompressor)
        if failure == "none":
            return real(frame._replace(rows=b""), ticks, decompressor)
        if failure == "garbled":
            return real(frame._replace(rows=frame.rows[:8] + b"\0" * 8), ticks, decompressor)
        text = decompressor.decompress(frame.rows)
        short = without_last_row(text)
        return real(frame._replace(rows=zstd_compress(short)), ticks, decompressor)

    monkeypatch.setattr(_jsontext, "frame_rows", failing)
    _, result, _, feed = fed_replay(monkeypatch)
    with feed:
        helper = feed.helper_for(result)
        assert helper is not None
        process = helper._process
        assert process is not None
        rows = io.BytesIO()
        assert list(helper.messages(rows)) == reference(result)
        assert helper.from_helper == 2
        assert helper.rows_written == result.ticks
        assert process.wait(timeout=10) != 0  # ended at the failure
    assert_rows_hold(rows.getvalue(), result)
    assert helper_threads() == []


def without_last_row(rows: bytes) -> bytes:
    """``rows`` (lines, each ending in a newline) but the last."""
    return rows[: rows.rindex(b"\n", 0, len(rows) - 1) + 1]


def zstd_compress(data: bytes) -> bytes:
    import zstandard

    return zstandard.ZstdCompressor(write_checksum=True).compress(data)


def test_frame_rows_refuses_rows_that_do_not_match_the_messages() -> None:
    import io

    from wmr_limit import _jsontext

    def frame(messages: list[bytes], rows: bytes) -> _jsontext.Frame:
        stream = io.BytesIO()
        _jsontext.write_frame(stream, messages, rows=rows)
        stream.seek(0)
        read = _jsontext.read_frame(stream)
        assert read is not None
        return read

    two = [b"{}", b"{}"]
    good = b"1.0,0.0,0.0,0.0\n2.0,0.0,0.0,0.0\n"
    assert _jsontext.frame_rows(frame(two, good), 2) == good
    assert _jsontext.frame_rows(frame(two, b"1.0,0.0,0.0,0.0\n"), 2) is None  # a row short
    assert _jsontext.frame_rows(frame(two, good[:-1]), 2) is None  # cut
    assert _jsontext.frame_rows(frame(two, good + b"3.0"), 2) is None  # a row cut after them
    assert _jsontext.frame_rows(frame(two, b""), 2) is None  # none
    # A frame true to itself but not to its block (a message and a row short of it).
    assert _jsontext.frame_rows(frame(two[:1], b"1.0,0.0,0.0,0.0\n"), 2) is None
    compressed = frame(two, zstd_compress(good))
    import zstandard

    assert _jsontext.frame_rows(compressed, 2, zstandard.ZstdDecompressor()) == good
    damaged = compressed._replace(rows=compressed.rows[:-1] + b"\0")  # the checksum fails
    assert _jsontext.frame_rows(damaged, 2, zstandard.ZstdDecompressor()) is None


def wait_for_frames(helper: run._DiagnosticsHelper, count: int) -> None:
    import time

    deadline = time.monotonic() + 30
    while helper._frames.qsize() < count:
        assert time.monotonic() < deadline, "the helper sent too few frames"
        time.sleep(0.01)


@pytest.mark.parametrize("failure", [None, "none", "a row short"])
def test_the_rows_of_frames_already_here_are_written_first(
    failure: str | None, monkeypatch: pytest.MonkeyPatch
) -> None:
    """``write_ready_rows`` writes the rows of every frame queued (the fed helper's, once
    the loop is done), keeps the frames without them, and ``messages`` writes none again;
    a frame whose rows fail there ends the helper: the rest formatted here, the same bytes."""
    import io

    from wmr_limit import _jsontext

    real = _jsontext.frame_rows
    frames: list[int] = []

    def failing(frame: _jsontext.Frame, ticks: int, decompressor: Any = None) -> bytes | None:
        frames.append(1)
        rows = real(frame, ticks, decompressor)
        if len(frames) != 3 or failure is None or rows is None:
            return rows
        if failure == "none":
            return real(frame._replace(rows=b""), ticks, decompressor)
        return real(frame._replace(rows=zstd_compress(without_last_row(rows))), ticks, decompressor)

    monkeypatch.setattr(_jsontext, "frame_rows", failing)
    _, result, _, feed = fed_replay(monkeypatch)
    blocks = -(-result.ticks // 100)
    with feed:
        helper = feed.helper_for(result)
        assert helper is not None
        wait_for_frames(helper, blocks)
        rows = io.BytesIO()
        helper.write_ready_rows(rows)
        assert helper.rows_written == result.ticks  # every block's, here or the helper's
        if failure is None:
            assert len(helper._ready) == blocks
            assert all(frame.rows == b"" for frame in helper._ready)  # not kept
        else:
            assert helper._ready == collections.deque()
            assert helper._process is not None and helper._process.wait(timeout=10) != 0
        written = rows.tell()
        assert list(helper.messages(rows)) == reference(result)
        assert rows.tell() == written  # no row written twice
        assert helper.from_helper == (blocks if failure is None else 0)
    assert_rows_hold(rows.getvalue(), result)
    assert helper_threads() == []


def test_rows_ready_take_no_more_than_the_queued_frames(monkeypatch: pytest.MonkeyPatch) -> None:
    """A helper formatting after the loop (frames not compressed, a bounded queue): only the
    frames queued at the call are taken; the rest as ``messages`` takes them."""
    import io

    monkeypatch.setattr(run, "_DIAGNOSTICS_BLOCK", 20)
    blocks = -(-FIG9.ticks // 20)
    assert blocks > 2 * run._HELPER_AHEAD
    with run._DiagnosticsHelper(FIG9, force=True) as helper:
        wait_for_frames(helper, run._HELPER_AHEAD)
        rows = io.BytesIO()
        helper.write_ready_rows(rows)
        assert 0 < len(helper._ready) <= run._HELPER_AHEAD
        assert helper.rows_written == 20 * len(helper._ready)
        assert list(helper.messages(rows)) == reference(FIG9)
        assert helper.rows_written == FIG9.ticks
        assert helper.from_helper == blocks
    assert_rows_hold(rows.getvalue(), FIG9)


def test_the_feed_starts_trace_csvs_helper_at_the_last_block_and_ends_it(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    _, _, _, feed = fed_replay(monkeypatch)
    process = feed._csv_helper
    assert process is not None and process.poll() is None  # waiting for its first block
    with feed:
        pass
    assert process.returncode is not None  # not taken: ended with the feed
    assert feed.csv_helper() is None
    _, _, _, declined = fed_replay(monkeypatch, pays=False)
    with declined:
        assert declined._csv_helper is None  # no helper where one does not pay


def test_a_frame_a_tick_short_of_its_block_is_not_taken_for_its_rows(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A frame true to itself (its messages, lengths and rows agree) but a tick short of its
    block: ``write_ready_rows`` ends the helper there, and ``commands.csv`` loses no row.
    (Found by review: only the messages were held against the block.)"""
    import io

    import zstandard

    from wmr_limit import _jsontext

    _, result, _, feed = fed_replay(monkeypatch)
    blocks = -(-result.ticks // 100)
    with feed:
        helper = feed.helper_for(result)
        assert helper is not None
        wait_for_frames(helper, blocks)
        frames = [helper._frames.get_nowait() for _ in range(blocks)]
        third = frames[2]
        decompress = zstandard.ZstdDecompressor()
        messages = _jsontext.frame_messages(third, decompress)
        rows = _jsontext.frame_rows(third, third.message_count, decompress)
        assert messages is not None and rows is not None
        stream = io.BytesIO()
        _jsontext.write_frame(
            stream,
            messages[:-1],
            zstandard.ZstdCompressor(write_checksum=True),
            without_last_row(rows),
        )
        stream.seek(0)
        short = _jsontext.read_frame(stream)
        assert short is not None and short.message_count == third.message_count - 1
        for frame in [*frames[:2], short, *frames[3:]]:
            helper._frames.put(frame)
        written = io.BytesIO()
        helper.write_ready_rows(written)
        assert helper._process is not None and helper._process.wait(timeout=10) != 0
        assert list(helper.messages(written)) == reference(result)
        assert helper.from_helper == 0
    assert_rows_hold(written.getvalue(), result)
