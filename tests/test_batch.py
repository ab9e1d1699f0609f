"""The batch runner: finding logs, naming run folders, run folders, the parallel runner."""

from __future__ import annotations

import functools
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from wmr_limit import batch
from wmr_limit.batch import LogRequest
from wmr_limit.errors import ConfigError, LogReadError, OutputError, WmrLimitError
from wmr_limit.methods import Method
from wmr_limit.replay import ReplayOptions, StateSource
from wmr_limit.robot import paper_robot
from wmr_limit.run import OUTPUT_FILES
from wmr_limit.servo import ServoConfig

SAMPLES = Path(__file__).resolve().parents[1] / "sample_logs"


def touch(path: Path, text: str = "") -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


# -- finding logs -----------------------------------------------------------------------------


def test_find_logs_keeps_the_given_order_and_sorts_what_it_expands(tmp_path: Path) -> None:
    folder = tmp_path / "logs"
    b, a = touch(folder / "b.mcap"), touch(folder / "a.csv")
    touch(folder / "notes.txt")
    (folder / "sub.mcap").mkdir()  # a folder named like a log is not one
    bag = tmp_path / "bag"
    touch(bag / "metadata.yaml")
    touch(bag / "bag_0.mcap")
    single = touch(tmp_path / "z.mcap")
    missing = tmp_path / "missing.mcap"
    found = batch.find_logs([str(single), folder, str(tmp_path / "logs" / "[ab]*"), bag, missing])
    assert found == [single, a, b, a, b, bag, missing]


def test_find_logs_says_what_matched_nothing(tmp_path: Path) -> None:
    with pytest.raises(LogReadError, match=r"nothing\*\.mcap: no file matches this pattern"):
        batch.find_logs([str(tmp_path / "nothing*.mcap")])
    (tmp_path / "empty").mkdir()
    with pytest.raises(
        LogReadError, match=r"empty: folder has no logs \(\.mcap, .*it holds nothing"
    ):
        batch.find_logs([tmp_path / "empty"])


def test_run_folders_are_told_apart_from_folders_of_logs(tmp_path: Path) -> None:
    complete = tmp_path / "a.wmr"
    touch(complete / "run.json")
    incomplete = tmp_path / "b.wmr"
    touch(incomplete / "stats.json")  # an incomplete run: load_run says so
    logs = tmp_path / "logs"
    log = touch(logs / "c.csv")
    assert batch.is_run_folder(complete) and batch.is_run_folder(incomplete)
    assert not batch.is_run_folder(logs)
    assert not batch.is_run_folder(complete / "run.json")  # a file
    assert not batch.is_run_folder(tmp_path / "nowhere")
    found = batch.find_runs_or_logs([complete, str(tmp_path / "*.wmr"), logs])
    assert found == [complete, complete, incomplete, log]
    with pytest.raises(LogReadError, match=r"a run folder .*, not a log; pass the log"):
        batch.find_logs([complete])  # a run folder is no folder of logs


# -- naming run folders -----------------------------------------------------------------------


def test_run_folders_are_named_after_the_logs(tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    bag.mkdir()
    logs = [Path("x/fig9.mcap"), Path("x/fig9.csv"), Path("x/other.mcap"), bag]
    assert batch.out_dirs(logs) == [
        Path("fig9.mcap.wmr"),  # a shared stem keeps the suffix
        Path("fig9.csv.wmr"),
        Path("other.wmr"),
        Path("bag.wmr"),  # a rosbag2 folder: its name
    ]
    out = tmp_path / "runs"
    assert batch.out_dirs(logs[:1], out) == [out]
    assert batch.out_dirs(logs[1:3], out) == [out / "fig9.wmr", out / "other.wmr"]


def test_two_logs_never_share_a_run_folder() -> None:
    """Same-named logs in different folders get distinct folders, named by their folders
    (issue 11: they used to be refused, and before that one run was lost)."""
    assert batch.out_dirs([Path("a/fig9.mcap"), Path("b/fig9.mcap"), Path("c/fig9.csv")]) == [
        Path("a_fig9.mcap.wmr"),
        Path("b_fig9.mcap.wmr"),
        Path("fig9.csv.wmr"),
    ]
    assert batch.out_dirs([Path("x/a/fig9.mcap"), Path("y/a/fig9.mcap")], Path("runs")) == [
        Path("runs/x_a_fig9.mcap.wmr"),
        Path("runs/y_a_fig9.mcap.wmr"),
    ]
    with pytest.raises(OutputError, match=r"a/fig9\.mcap: given twice"):
        batch.out_dirs([Path("a/fig9.mcap"), Path("a/fig9.mcap")], Path("runs"))
    with pytest.raises(OutputError, match=r"\./a/fig9\.mcap: given twice"):
        batch.out_dirs([Path("a/fig9.mcap"), Path("./a/../a/fig9.mcap")])


def test_library_errors_name_options_not_flags(tmp_path: Path) -> None:
    touch(tmp_path / "full" / "x")
    errors: list[WmrLimitError] = []
    for call in (
        lambda: batch.prepare_out_dir(tmp_path / "full", [], force=False),
        lambda: batch.prepare_out_dir(tmp_path / "full" / "x", [], force=False),
        lambda: ReplayOptions(period=0.0).validate(),
        lambda: ReplayOptions(state_source="magic").validate(),  # type: ignore[arg-type]
        lambda: ReplayOptions(method="magic").validate(),  # type: ignore[arg-type]
        lambda: ReplayOptions(servo=ServoConfig(kind="magic")).validate(),  # type: ignore[arg-type]
    ):
        with pytest.raises(WmrLimitError) as caught:
            call()
        errors.append(caught.value)
    assert all("--" not in str(err) for err in errors), errors
    assert "pass `force` to replace its run" in str(errors[0])
    keys = [err.key for err in errors[2:] if isinstance(err, ConfigError)]
    assert keys == ["period", "state_source", "method", "servo.kind"]
    assert "got 'magic'" in str(errors[3]) and "sim, log" in str(errors[3])


# -- work on one log --------------------------------------------------------------------------


def test_stats_come_from_a_run_folder_or_a_replay(tmp_path: Path) -> None:
    request = LogRequest(SAMPLES / "fig9.csv", paper_robot(), ReplayOptions())
    out = tmp_path / "fig9.wmr"
    written = batch.replay_to_folder(request, out)
    assert {p.name for p in out.iterdir()} == set(OUTPUT_FILES)
    from_folder = batch.load_or_replay_stats(LogRequest(out, paper_robot(), ReplayOptions()))
    in_memory = batch.load_or_replay_stats(request)
    assert from_folder["ticks"] == in_memory["ticks"] == written["ticks"] > 0
    (out / "run.json").unlink()
    with pytest.raises(LogReadError, match=r"no run\.json"):
        batch.load_or_replay_stats(LogRequest(out, paper_robot(), ReplayOptions()))


def test_compare_methods_replays_each_method() -> None:
    options = ReplayOptions(state_source=StateSource.SIM)
    request = LogRequest(SAMPLES / "fig9.csv", paper_robot(), options)
    runs = batch.compare_methods(request, [Method.NONE, Method.PAPER], keep_traces=True)
    assert [run.method for run in runs] == [Method.NONE, Method.PAPER]
    assert [run.stats["method"] for run in runs] == ["none", "paper"]
    assert runs[0].stats["violations"]["limited"] > 0 == runs[1].stats["violations"]["limited"]
    assert all(run.trace is not None and run.trace.ticks == run.stats["ticks"] for run in runs)
    assert batch.compare_methods(request, [Method.PAPER])[0].trace is None


# -- the runner -------------------------------------------------------------------------------


def later_ones_first(i: int) -> int:
    """Work for the process pool: the later items finish first."""
    time.sleep(0.1 * (4 - i))
    return i * i


def odd_ones_fail(i: int) -> int:
    if i % 2:
        raise LogReadError("cannot read this one", path=f"{i}.mcap")
    return i


@pytest.mark.parametrize("jobs", [1, 3])
def test_results_come_in_input_order(jobs: int) -> None:
    assert list(batch.run_parallel(later_ones_first, [0, 1, 2, 3], jobs=jobs)) == [0, 1, 4, 9]


@pytest.mark.parametrize("jobs", [1, 2])
def test_a_failing_item_is_its_own_error(jobs: int) -> None:
    outcomes = list(batch.run_parallel(odd_ones_fail, [0, 1, 2, 3], jobs=jobs))
    assert outcomes[0::2] == [0, 2]
    assert [str(err) for err in outcomes[1::2]] == [
        "1.mcap: cannot read this one",
        "3.mcap: cannot read this one",
    ]


def test_a_bug_is_not_taken_for_a_bad_log() -> None:
    with pytest.raises(ZeroDivisionError):
        list(batch.run_parallel(lambda i: 1 // i, [1, 0], jobs=1))


def test_sigterm_is_an_interrupt_while_the_runner_runs() -> None:
    before = signal.getsignal(signal.SIGTERM)

    def terminated(i: int) -> int:
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(1)  # the handler runs first
        return i

    with pytest.raises(KeyboardInterrupt):
        list(batch.run_parallel(terminated, [0], jobs=1))
    assert signal.getsignal(signal.SIGTERM) is before


def mark_slowly(folder: Path, i: int) -> int:
    """Work for the process pool: takes a while, leaves a mark when done."""
    time.sleep(0.5)
    (folder / str(i)).touch()
    return i


def test_parallel_runs_start_no_more_work_once_the_caller_stops(tmp_path: Path) -> None:
    """An interrupted parallel replay must not go on through the remaining logs."""
    work = functools.partial(mark_slowly, tmp_path)
    results = batch.run_parallel(work, list(range(8)), jobs=2)
    assert next(results) == 0
    results.close()  # what an interrupt in the consuming loop does to the generator
    done = sorted(int(p.name) for p in tmp_path.iterdir())
    # The pool hands out a few items ahead, which cannot be taken back; the rest never run.
    assert len(done) < 8, done


def run_script(tmp_path: Path, source: str, *args: str) -> subprocess.CompletedProcess[str]:
    script = tmp_path / "script.py"
    script.write_text(textwrap.dedent(source))
    return subprocess.run(
        [sys.executable, str(script), *args],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )


WORKER_DIES = """
    import os, signal, time
    from wmr_limit.batch import run_parallel

    def work(log):
        if log == "b.mcap":
            os.kill(os.getpid(), signal.SIGKILL)  # as the kernel's OOM killer would
        time.sleep(0.2)
        return log

    if __name__ == "__main__":
        for i, outcome in enumerate(run_parallel(work, ["a.mcap", "b.mcap", "c.mcap"], jobs=2)):
            print(i, outcome)
"""


def test_a_worker_that_dies_is_an_error_for_its_log_not_a_hang(tmp_path: Path) -> None:
    done = run_script(tmp_path, WORKER_DIES)
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert [line.split()[0] for line in lines] == ["0", "1", "2"], lines
    assert lines[1].startswith("1 b.mcap: a worker process ended unexpectedly"), lines


INTERRUPTED = """
    import multiprocessing, os, sys, time
    from pathlib import Path
    from wmr_limit.batch import run_parallel

    marks = Path(sys.argv[1])

    def work(i):
        if i == 0:
            return i
        (marks / f"started {i}").touch()
        try:
            time.sleep(60)
        finally:
            (marks / f"unwound {i}").touch()  # as write_run removes its staged files
        return i

    if __name__ == "__main__":
        workers = []
        try:
            for outcome in run_parallel(work, [0, 1], jobs=2):
                workers = multiprocessing.active_children()
                (marks / "ready").touch()
        except KeyboardInterrupt:
            deadline = time.monotonic() + 5  # the pool's thread may be the one reaping a worker
            while any(w.exitcode is None for w in workers) and time.monotonic() < deadline:
                time.sleep(0.01)
            print("interrupted", sorted(w.exitcode for w in workers))
"""


STUCK_UNWIND = INTERRUPTED.replace(
    'finally:\n            (marks / f"unwound {i}").touch()',
    'finally:\n            (marks / f"unwound {i}").touch()\n            time.sleep(60)',
)


def test_a_worker_stuck_unwinding_is_killed_after_the_grace_time(tmp_path: Path) -> None:
    """A task whose clean-up hangs gets SIGKILL after the grace time, and the interrupt ends."""
    assert STUCK_UNWIND != INTERRUPTED
    out, err, took = interrupt_script(tmp_path, STUCK_UNWIND, signal.SIGTERM)
    assert out.split("\n")[0] == "interrupted [-9, 130]", (out, err)
    assert (tmp_path / "marks" / "unwound 1").exists()
    assert batch._UNWIND_S <= took < 30, took


def interrupt_script(tmp_path: Path, source: str, signum: int) -> tuple[str, str, float]:
    """Run ``source`` until its two workers are up and one is in its task, send ``signum``;
    its stdout, stderr and the seconds from the signal to its end."""
    script = tmp_path / "script.py"
    script.write_text(textwrap.dedent(source))
    marks = tmp_path / "marks"
    marks.mkdir()
    process = subprocess.Popen(
        [sys.executable, str(script), str(marks)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 60
        while not ((marks / "ready").exists() and (marks / "started 1").exists()):
            assert process.poll() is None and time.monotonic() < deadline, process.stderr
            time.sleep(0.01)
        process.send_signal(signum)
        sent = time.monotonic()
        out, err = process.communicate(timeout=60)
        return out, err, time.monotonic() - sent
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_an_interrupt_ends_every_worker_at_once(tmp_path: Path, signum: int) -> None:
    """One worker is in a task, the other idle: the interrupt must end both by the SIGTERM
    the runner sends (exit 130, not the SIGKILL that follows 2 s later), unwinding the task."""
    out, err, _ = interrupt_script(tmp_path, INTERRUPTED, signum)
    assert out.split("\n")[0] == "interrupted [130, 130]", (out, err)
    assert (tmp_path / "marks" / "unwound 1").exists()
    assert "Traceback" not in err, err


SWALLOWED_INTERRUPT = """
import gc, sys, time, weakref
from wmr_limit import batch

class Thing:
    pass

def raise_interrupt(_reference):
    raise KeyboardInterrupt  # as a Ctrl-C landing inside importlib's weakref callback

def work():
    thing = Thing()
    reference = weakref.ref(thing, raise_interrupt)
    del thing  # the callback runs now; Python can only report what it raises
    gc.collect()
    for _ in range(200):
        time.sleep(0.01)
    print("went on")

try:
    if sys.argv[1] == "hooked":
        with batch.interrupts_not_swallowed():
            work()
    else:
        work()
except KeyboardInterrupt:
    print("interrupted")
"""


@pytest.mark.parametrize("mode", ["hooked", "plain"])
def test_an_interrupt_inside_a_callback_is_delivered_again(mode: str) -> None:
    """A KeyboardInterrupt Python swallows (raised in a weakref callback: importlib runs one
    at the end of every import) ends the work as any Ctrl-C does, not "ignored"."""
    done = subprocess.run(
        [sys.executable, "-c", SWALLOWED_INTERRUPT, mode],
        capture_output=True,
        text=True,
        timeout=60,
    )
    if mode == "hooked":
        assert done.stdout == "interrupted\n", done.stdout + done.stderr
        assert done.stderr == ""
    else:  # what Python does without the hook: the Ctrl-C is lost
        assert done.stdout == "went on\n"
        assert "Exception ignored" in done.stderr
