"""``trace.csv`` formatted by a helper process while the run's other files are written
(issue 14): the same bytes as formatted here, whatever the helper does."""

from __future__ import annotations

import io
import threading
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from wmr_limit import run
from wmr_limit._csvtext import CsvTable
from wmr_limit.replay import replay
from wmr_limit.robot import paper_robot
from wmr_limit.samples import fig9_log

ROBOT = paper_robot()
COMMANDS, STATES = fig9_log(ROBOT)
FIG9 = replay(iter([*COMMANDS, *STATES]), ROBOT)
TABLE = run.trace_csv_table(FIG9.trace)
BLOCK = 128  # rows a block in these tests: several blocks, the last one short
BLOCKS = -(-FIG9.ticks // BLOCK)


def here() -> bytes:
    """The file formatted in this process (no helper)."""
    out = io.BytesIO()
    with run._CsvRows(out, TABLE) as rows:
        rows.finish()
    return out.getvalue()


EXPECTED = here()


def csv_threads() -> list[str]:
    return [t.name for t in threading.enumerate() if t.name == "wmr-limit-csv"]


def with_helper(out: Any) -> run._CsvRows:
    return with_helper_table(out, TABLE)


def with_helper_table(out: Any, table: CsvTable) -> run._CsvRows:
    with run._CsvRows(out, table, helper=True) as rows:
        process = rows._process
        rows.finish()
    assert process is None or process.returncode is not None  # ended
    assert csv_threads() == []
    return rows


@pytest.fixture(autouse=True)
def small_blocks(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(run, "_CSV_BLOCK", BLOCK)


def test_formatted_here_it_is_the_trace_as_written() -> None:
    assert BLOCKS >= 3 and FIG9.ticks % BLOCK != 0
    assert EXPECTED.count(b"\n") == FIG9.ticks + 1
    assert EXPECTED.startswith(TABLE.header.encode())


def test_the_helper_gives_the_same_bytes(tmp_path: Path) -> None:
    out = io.BytesIO()
    rows = with_helper(out)
    assert rows.from_helper == BLOCKS  # every block came from the helper
    assert out.getvalue() == EXPECTED
    path = tmp_path / "trace.csv"
    run.write_trace_csv(path, FIG9.trace)
    assert path.read_bytes() == EXPECTED


def test_a_helper_that_cannot_start_changes_nothing(monkeypatch: pytest.MonkeyPatch) -> None:
    import subprocess

    def no_processes(*args: object, **kwargs: object) -> None:
        raise OSError(11, "Resource temporarily unavailable")

    monkeypatch.setattr(subprocess, "Popen", no_processes)
    out = io.BytesIO()
    assert with_helper(out).from_helper == 0
    assert out.getvalue() == EXPECTED


def fake_helper(script: str) -> str:
    """A helper command line that loads the real formatter, then runs ``script`` (which
    sees ``source``, ``sink``, ``formats``, ``chunk`` and ``g``, the formatter's names)."""
    return (
        "import sys, pickle; sys.path[:] = [p for p in sys.path if p]; import runpy;"
        " g = runpy.run_path(sys.argv[1]); source, sink = sys.stdin.buffer, sys.stdout.buffer;"
        " formats, chunk = pickle.load(source)\n" + script
    )


def answer(mangle: str = "text") -> str:
    """One block read and answered, its text passed through ``mangle``."""
    return (
        "block = pickle.load(source); text = g['block_text'](block, formats, chunk);"
        f" text = {mangle}; sink.write(g['BLOCK_HEAD'].pack(len(block[0]), len(text)) + text);"
        " sink.flush()\n"
    )


@pytest.mark.parametrize(
    ("failure", "from_helper"),
    [
        ("ends after a block", 1),
        ("sends fewer newlines", 1),
        ("sends the wrong row count", 0),
        ("sends a cut block", 1),
        ("sends a huge size", 0),
    ],
)
def test_a_helper_that_fails_part_way_is_replaced(
    failure: str, from_helper: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    script = {
        "ends after a block": answer(),
        "sends fewer newlines": answer() + answer("text.replace(b'\\n', b',', 1)"),
        "sends the wrong row count": (
            "block = pickle.load(source); rows = len(block[0]) + 1;"
            " sink.write(g['BLOCK_HEAD'].pack(rows, rows) + b'\\n' * rows); sink.flush()\n"
        ),
        "sends a cut block": answer()
        + (
            "block = pickle.load(source); sink.write(g['BLOCK_HEAD'].pack(len(block[0]), 10**6)"
            " + b'1\\n'); sink.flush()\n"
        ),
        "sends a huge size": (
            "block = pickle.load(source); sink.write(g['BLOCK_HEAD'].pack(len(block[0]), 2**62));"
            " sink.flush()\n"
        ),
    }[failure]
    monkeypatch.setattr(run, "_RUN_HELPER", fake_helper(script))
    out = io.BytesIO()
    assert with_helper(out).from_helper == from_helper
    assert out.getvalue() == EXPECTED


def test_a_stuck_helper_is_ended_not_waited_for(monkeypatch: pytest.MonkeyPatch) -> None:
    import time

    monkeypatch.setattr(run, "_RUN_HELPER", "import time; time.sleep(120)")
    monkeypatch.setattr(run, "_HELPER_PATIENCE_S", 0.3)
    out = io.BytesIO()
    started = time.monotonic()
    assert with_helper(out).from_helper == 0
    assert time.monotonic() - started < 10  # ended after its patience, not its 120 s
    assert out.getvalue() == EXPECTED


def test_a_slow_helper_that_makes_progress_is_waited_for(monkeypatch: pytest.MonkeyPatch) -> None:
    """Patience is per block: a helper slower than it in all is not ended while each block
    comes within it of the one before."""
    slow = answer() + "".join(f"time.sleep(0.5)\n{answer()}" for _ in range(BLOCKS - 1))
    monkeypatch.setattr(run, "_RUN_HELPER", fake_helper("import time\n" + slow))
    monkeypatch.setattr(run, "_HELPER_PATIENCE_S", 1.5)  # (its start: about 0.2 s)
    assert (BLOCKS - 1) * 0.5 > 1.5
    out = io.BytesIO()
    assert with_helper(out).from_helper == BLOCKS
    assert out.getvalue() == EXPECTED


def test_a_helper_silent_after_some_blocks_is_ended(monkeypatch: pytest.MonkeyPatch) -> None:
    import time

    monkeypatch.setattr(run, "_RUN_HELPER", fake_helper(answer() + "import time; time.sleep(120)"))
    # (Patience for its start and first block too: 0.5 s was missed with two test runs
    # sharing the machine's two CPUs.)
    monkeypatch.setattr(run, "_HELPER_PATIENCE_S", 2.0)
    out = io.BytesIO()
    started = time.monotonic()
    assert with_helper(out).from_helper == 1
    assert time.monotonic() - started < 10
    assert out.getvalue() == EXPECTED


def test_a_text_that_does_not_pickle_is_formatted_here(
    recwarn: pytest.WarningsRecorder,
) -> None:
    """(A trace's text is str; a table of other objects still gets its bytes.)"""

    class Local:
        def __str__(self) -> str:
            return "local"

    texts = np.empty(3 * BLOCK, dtype=object)
    texts[:] = [Local()] * len(texts)
    table = CsvTable("x\n", [texts], ["%s"])
    out = io.BytesIO()
    assert with_helper_table(out, table).from_helper == 0
    assert out.getvalue() == b"x\n" + b"local\n" * len(texts)


class FullAfterHeader(io.BytesIO):
    """A file whose disk is full once, after the header (a write that failed must come out,
    not be done again)."""

    failed = False

    def write(self, data: Any) -> int:
        if self.tell() > 0 and not self.failed:
            self.failed = True
            raise OSError(28, "No space left on device")
        return super().write(data)


@pytest.mark.parametrize("helper", [True, False])
def test_a_failed_write_comes_out_of_finish(helper: bool) -> None:
    with run._CsvRows(FullAfterHeader(), TABLE, helper=helper) as rows:
        process = rows._process
        with pytest.raises(OSError, match="No space left on device"):
            rows.finish()
    assert rows.from_helper == 0
    # With a helper, the failure was the drainer's, passed on (not the same write failing
    # again here).
    assert (rows._failure is not None) == helper
    assert process is None or process.returncode is not None
    assert csv_threads() == []


def test_leaving_early_ends_the_helper_and_its_threads(monkeypatch: pytest.MonkeyPatch) -> None:
    import signal

    monkeypatch.setattr(run, "_RUN_HELPER", "import time; time.sleep(120)")
    out = io.BytesIO()
    with pytest.raises(KeyboardInterrupt), run._CsvRows(out, TABLE, helper=True) as rows:
        process = rows._process
        assert process is not None and "wmr-limit-csv" in csv_threads()
        raise KeyboardInterrupt
    assert process.returncode == -signal.SIGKILL
    assert csv_threads() == []


def test_no_helper_for_no_rows() -> None:
    empty = CsvTable(TABLE.header, [c[:0] for c in TABLE.columns], TABLE.formats)
    out = io.BytesIO()
    with run._CsvRows(out, empty, helper=True) as rows:
        assert rows._process is None
        rows.finish()
    assert out.getvalue() == TABLE.header.encode()


def test_write_run_has_the_helper_format_trace_csv(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Where a helper pays, write_run's trace.csv comes from it, byte for byte the file
    written without one (the other files too)."""
    from wmr_limit.batch import LogRequest, replay_request
    from wmr_limit.replay import ReplayOptions

    log = Path(__file__).resolve().parents[1] / "sample_logs" / "fig9_ros2.mcap"
    reader, result, stats = replay_request(LogRequest(log, ROBOT, ReplayOptions()))
    made: list[run._CsvRows] = []
    real = run._CsvRows

    def recorded(*args: Any, **kwargs: Any) -> run._CsvRows:
        made.append(real(*args, **kwargs))
        return made[-1]

    monkeypatch.setattr(run, "_CsvRows", recorded)
    monkeypatch.setattr(run, "_usable_cpus", lambda: 2)
    files = {}
    for name, minimum in (("here", 10**9), ("helper", 0)):
        monkeypatch.setattr(run, "_HELPER_MIN_TICKS", minimum)
        out = tmp_path / name
        out.mkdir()
        run.write_run(out, log, reader, result, stats)
        files[name] = {p.name: p.read_bytes() for p in out.iterdir() if p.name != "run.json"}
    blocks = -(-result.ticks // BLOCK)
    assert [rows.from_helper for rows in made] == [0, blocks]
    assert [rows._helper for rows in made] == [False, True]
    assert files["helper"] == files["here"]
    assert csv_threads() == []


def test_a_helper_started_earlier_is_used(tmp_path: Path) -> None:
    """``started`` gives the helper: used where it runs (the same bytes), else ended and
    one started now; given none, one is started now."""
    early = run._start_helper(run._csvtext.__file__)
    assert early is not None
    dead = run._start_helper(run._csvtext.__file__)
    assert dead is not None
    dead.kill()
    dead.wait()
    for given, expect_given in ((early, True), (dead, False), (None, False)):
        out = io.BytesIO()
        with run._CsvRows(out, TABLE, helper=True, started=lambda p=given: p) as rows:
            process = rows._process
            assert process is not None and (process is given) == expect_given
            rows.finish()
        assert rows.from_helper == BLOCKS
        assert out.getvalue() == EXPECTED
        assert process.returncode is not None
    assert dead.stdin is not None and dead.stdin.closed  # its pipes closed, not left
    assert csv_threads() == []
