"""Many logs on a Dask cluster (wmr_limit.fleet, ``--scheduler``): the same results as a local
run, in input order, one error per failing log, interrupts that stop the cluster's work."""

from __future__ import annotations

import functools
import json
import logging
import os
import shutil
import subprocess
import sys
import textwrap
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("distributed", reason="the fleet extra (pip install 'wmr-limit[fleet]')")

from distributed import LocalCluster
from typer.testing import CliRunner

from wmr_limit import batch, fleet
from wmr_limit.errors import ConfigError, LogReadError, WmrLimitError
from wmr_limit.run import OUTPUT_FILES
from wmr_limit_cli.app import app

ROOT = Path(__file__).resolve().parents[1]
SAMPLES = ROOT / "sample_logs"
LOGS = [SAMPLES / "fig9.mcap", SAMPLES / "fig9_ros2.mcap", SAMPLES / "fig9.csv"]
runner = CliRunner()


def invoke(*args: str | Path):  # type: ignore[no-untyped-def]
    return runner.invoke(app, [str(a) for a in args], catch_exceptions=False)


def timeless(stats: dict[str, Any]) -> dict[str, Any]:
    """The statistics without the limiter's timings, which vary from run to run."""
    return {k: v for k, v in stats.items() if k != "limiter_us"}


@pytest.fixture(scope="module")
def scheduler() -> Iterator[str]:
    """The address of a cluster of two single-threaded worker processes (as a remote one)."""
    with LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        dashboard_address=":0",
        silence_logs=logging.CRITICAL,
    ) as cluster:
        yield cluster.scheduler_address


# -- work for the cluster (module level: the workers import it, as they import wmr_limit) --------


def _echo(item: tuple[int, float]) -> int:
    """Return the number after spinning for the given seconds (later items finish first)."""
    number, seconds = item
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        pass
    return number


def _odd_fails(number: int) -> int:
    if number % 2:
        raise LogReadError("odd numbers are unreadable", path=f"log{number}.mcap")
    return number


def _bug(number: int) -> int:
    if number == 1:
        raise ZeroDivisionError("a bug")
    return number


def _spin_with_markers(item: tuple[str, str, float]) -> str:
    """Spin for the given seconds in Python, then mark the item done; an interruption marks it
    unwound instead (as a run being written removes its staged files)."""
    folder, name, seconds = item
    Path(folder, f"started-{name}").touch()
    finished = False
    try:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            pass
        finished = True
        Path(folder, f"done-{name}").touch()
        return name
    finally:
        if not finished:
            Path(folder, f"unwound-{name}").touch()


def _die_on_two(number: int) -> int:
    if number == 2:
        os._exit(3)  # the worker process dies, as when the OOM killer ends it
    return number


# -- the back end ---------------------------------------------------------------------------------


@pytest.mark.slow  # starts a cluster of worker processes
def test_results_come_in_input_order_as_values_and_errors(scheduler: str) -> None:
    items = [(0, 0.6), (1, 0.0), (2, 0.3), (3, 0.0)]
    assert list(batch.run_parallel(_echo, items, scheduler=scheduler)) == [0, 1, 2, 3]
    outcomes = list(batch.run_parallel(_odd_fails, range(5), scheduler=scheduler))
    assert [o if isinstance(o, int) else str(o) for o in outcomes] == [
        0,
        "log1.mcap: odd numbers are unreadable",
        2,
        "log3.mcap: odd numbers are unreadable",
        4,
    ]
    assert isinstance(outcomes[1], LogReadError)  # the library's error, as it was raised


@pytest.mark.slow  # starts a cluster of worker processes
def test_a_bug_in_the_work_propagates_as_it_does_locally(scheduler: str) -> None:
    with pytest.raises(ZeroDivisionError, match="a bug"):
        list(batch.run_parallel(_bug, range(3), scheduler=scheduler))


@pytest.mark.slow  # starts a cluster of worker processes
def test_progress_counts_tasks_done_up_to_all_of_them(scheduler: str) -> None:
    calls: list[tuple[int, int]] = []
    items = [(i, 0.3) for i in range(6)]
    done = list(
        batch.run_parallel(
            _echo, items, scheduler=scheduler, task_progress=lambda d, n: calls.append((d, n))
        )
    )
    assert done == list(range(6))
    assert calls[-1] == (6, 6)
    assert len(calls) > 1  # reported while the tasks ran, not only at the end
    assert all(total == 6 and 0 <= d <= 6 for d, total in calls)
    assert [d for d, _ in calls] == sorted(d for d, _ in calls)


@pytest.mark.slow  # starts a cluster of worker processes
def test_an_interrupt_stops_running_tasks_and_starts_no_more(
    scheduler: str, tmp_path: Path
) -> None:
    """Leaving the iteration (what Ctrl-C does) while two tasks run and four wait: the running
    two unwind at once, the waiting four never start, the cluster stays usable."""
    items = [(str(tmp_path), f"t{i}", 0.2 if i == 0 else 30.0) for i in range(7)]
    outcomes = batch.run_parallel(_spin_with_markers, items, scheduler=scheduler)
    assert next(outcomes) == "t0"
    deadline = time.monotonic() + 20
    while len(list(tmp_path.glob("started-*"))) < 3 and time.monotonic() < deadline:
        time.sleep(0.05)
    stopped = time.monotonic()
    outcomes.close()
    assert time.monotonic() - stopped < 5
    deadline = time.monotonic() + 10
    while len(list(tmp_path.glob("unwound-*"))) < 2 and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(1.0)  # time for any wrongly started task to show
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == [
        "done-t0",
        "started-t0",
        "started-t1",
        "started-t2",
        "unwound-t1",
        "unwound-t2",
    ]
    assert time.monotonic() - stopped < 8  # unwound within the watcher's poll, not after 30 s
    assert list(batch.run_parallel(_echo, [(5, 0.0)], scheduler=scheduler)) == [5]


@pytest.mark.slow  # starts a cluster of worker processes
def test_a_worker_that_dies_is_an_error_for_its_log_only(tmp_path: Path) -> None:
    import dask

    # One task at a time on the one worker (no task queued beside the one that kills it,
    # which dask would count as a suspect too), and no retry of the one that kills it.
    config = {
        "distributed.scheduler.allowed-failures": 0,
        "distributed.scheduler.worker-saturation": 1.0,
    }
    with (
        dask.config.set(config),
        LocalCluster(
            n_workers=1,
            threads_per_worker=1,
            dashboard_address=":0",
            silence_logs=logging.CRITICAL,
        ) as cluster,
    ):
        outcomes = list(
            batch.run_parallel(
                _die_on_two,
                range(4),
                scheduler=cluster.scheduler_address,
                label=lambda n: f"log{n}",
            )
        )
    assert [o for o in outcomes if isinstance(o, int)] == [0, 1, 3]
    assert isinstance(outcomes[2], WmrLimitError)
    assert str(outcomes[2]).startswith("log2: every worker that ran this log died")


def test_the_workers_fetch_logs_by_url_themselves() -> None:
    """On a cluster of threads in this process (the in-memory store is per process), the
    statistics of logs by URL are those of the local files."""
    fsspec = pytest.importorskip("fsspec")
    from wmr_limit.batch import LogRequest
    from wmr_limit.replay import ReplayOptions
    from wmr_limit.robot import paper_robot
    from wmr_limit.urls import Url

    memory = fsspec.filesystem("memory")
    for log in LOGS:
        memory.put_file(str(log), f"/fleet-test/bags/{log.name}")
    try:
        urls = [Url(f"memory://fleet-test/bags/{log.name}") for log in LOGS]
        with LocalCluster(
            n_workers=1,
            threads_per_worker=2,
            processes=False,
            dashboard_address=":0",
            silence_logs=logging.CRITICAL,
        ) as cluster:
            remote = list(
                batch.stats_all(
                    [LogRequest(u, paper_robot(), ReplayOptions()) for u in urls],
                    scheduler=cluster.scheduler_address,
                )
            )
        local = list(batch.stats_all([LogRequest(p, paper_robot(), ReplayOptions()) for p in LOGS]))
        assert [timeless(dict(s)) for s in remote] == [timeless(dict(s)) for s in local]
    finally:
        memory.rm("/fleet-test", recursive=True)


@pytest.mark.slow  # starts a cluster of worker processes
def test_the_cluster_must_run_the_same_wmr_limit(
    scheduler: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(fleet, "__version__", "0.0.0-other")
    with pytest.raises(ConfigError, match=r"runs wmr-limit 0\.1\.0, this is 0\.0\.0-other"):
        list(batch.run_parallel(_echo, [(1, 0.0)], scheduler=scheduler))


def test_an_unreachable_scheduler_is_one_line(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(fleet, "_CONNECT_S", 0.5)
    result = invoke("stats", LOGS[0], "--scheduler", "tcp://127.0.0.1:9")
    assert result.exit_code == 2
    (line,) = result.stderr.strip().splitlines()
    assert line.startswith(
        "wmr-limit: error: --scheduler tcp://127.0.0.1:9: cannot reach a Dask scheduler there"
    )


def test_jobs_with_a_remote_scheduler_is_a_usage_error() -> None:
    result = invoke("stats", LOGS[0], "--scheduler", "tcp://127.0.0.1:9", "--jobs", "2")
    assert result.exit_code == 2
    assert "--jobs sets the processes of this machine" in result.stderr


# -- the command line ------------------------------------------------------------------------


@pytest.mark.slow  # starts a cluster of worker processes
def test_a_cluster_run_writes_the_stats_json_of_a_local_run(tmp_path: Path) -> None:
    """--scheduler local: every run folder's stats.json is the local run's, timings aside."""
    on_cluster, local = tmp_path / "cluster", tmp_path / "local"
    result = invoke("replay", *LOGS, "--out", on_cluster, "--scheduler", "local", "-j", "2")
    assert result.exit_code == 0, result.output
    assert invoke("replay", *LOGS, "--out", local, "--quiet", "-j", "1").exit_code == 0
    folders = sorted(p.name for p in local.iterdir())
    assert folders == ["fig9.csv.wmr", "fig9.mcap.wmr", "fig9_ros2.wmr"]
    assert sorted(p.name for p in on_cluster.iterdir()) == folders
    for name in folders:
        assert sorted(p.name for p in (on_cluster / name).iterdir()) == sorted(OUTPUT_FILES)
        remote_stats = json.loads((on_cluster / name / "stats.json").read_text())
        local_stats = json.loads((local / name / "stats.json").read_text())
        assert timeless(remote_stats) == timeless(local_stats)
        assert remote_stats["limiter_us"].keys() == local_stats["limiter_us"].keys()
    for path in LOGS:  # the summaries, in input order
        assert f"{path}: 580 ticks" in result.stdout
    assert result.stdout.index(str(LOGS[0])) < result.stdout.index(str(LOGS[2]))


@pytest.mark.slow  # starts a cluster of worker processes
def test_relative_paths_mean_this_folder_not_the_workers_folder(
    scheduler: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The workers started in another folder; the log and its run folder are found here."""
    (tmp_path / "bags").mkdir()
    shutil.copy(LOGS[2], tmp_path / "bags" / "drive.csv")
    monkeypatch.chdir(tmp_path)
    result = invoke("replay", "bags/drive.csv", "--scheduler", scheduler)
    assert result.exit_code == 0, result.output
    assert result.stdout.startswith("bags/drive.csv: 580 ticks")  # labelled as given
    assert sorted(p.name for p in (tmp_path / "drive.wmr").iterdir()) == sorted(OUTPUT_FILES)
    assert not (ROOT / "drive.wmr").exists()


@pytest.mark.slow  # starts a cluster of worker processes
def test_each_failing_log_is_its_own_error_line_and_test_case(
    scheduler: str, tmp_path: Path
) -> None:
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    junit = tmp_path / "limits.xml"
    logs = [LOGS[0], tmp_path / "missing.mcap", empty, LOGS[2]]
    result = invoke("stats", *logs, "--scheduler", scheduler, "--junit", junit)
    assert result.exit_code == 2
    errors = [line for line in result.stderr.splitlines() if line.startswith("wmr-limit: error:")]
    assert len(errors) == 2
    assert errors[0].startswith(f"wmr-limit: error: {tmp_path / 'missing.mcap'}: no such file")
    assert errors[1].startswith(f"wmr-limit: error: {empty}: the file is empty")
    assert str(LOGS[0]) in result.stdout and str(LOGS[2]) in result.stdout
    report = junit.read_text()
    assert 'tests="4" failures="0" errors="2"' in report
    assert report.count("<error message=") == 2


@pytest.mark.slow  # starts a cluster of worker processes
def test_compare_on_a_cluster_is_compare_here(scheduler: str) -> None:
    args = ("compare", LOGS[0], "--methods", "paper,none", "--json")
    on_cluster = json.loads(invoke(*args, "--scheduler", scheduler).stdout)
    here = json.loads(invoke(*args).stdout)
    assert {m: timeless(s) for m, s in on_cluster[str(LOGS[0])].items()} == {
        m: timeless(s) for m, s in here[str(LOGS[0])].items()
    }


@pytest.mark.slow  # starts a cluster of worker processes
def test_progress_is_drawn_on_a_terminal_only(
    scheduler: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    from wmr_limit_cli import app as cli

    label = f"stats of 2 logs on {scheduler}"
    monkeypatch.delenv("CI", raising=False)
    assert label not in invoke("stats", *LOGS[:2], "--scheduler", scheduler).stderr  # no tty
    monkeypatch.setattr(cli.sys.stderr, "isatty", lambda: True, raising=False)
    monkeypatch.setattr(cli, "interactive", lambda quiet=False: not quiet)
    assert label in invoke("stats", *LOGS[:2], "--scheduler", scheduler).stderr


def test_scheduler_without_dask_says_how_to_install_it(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed raises
    for command in ("replay", "stats", "compare"):
        result = invoke(command, LOGS[0], "--scheduler", "local")
        assert result.exit_code == 2
        assert result.stderr.strip().splitlines() == [
            "wmr-limit: error: --scheduler needs Dask, which is not installed (distributed);"
            " install the fleet extra: pip install 'wmr-limit[fleet]'"
        ]


def test_without_the_option_dask_and_fsspec_are_not_imported(tmp_path: Path) -> None:
    """A fresh interpreter: replay, stats and compare of local logs import neither."""
    code = textwrap.dedent(
        f"""
        import sys
        from typer.testing import CliRunner
        from wmr_limit_cli.app import app
        runner = CliRunner()
        for args in (["replay", {str(LOGS[0])!r}, "--out", {str(tmp_path / "r")!r}, "-q"],
                     ["stats", {str(tmp_path / "r")!r}, "--table", {str(tmp_path / "t.csv")!r}],
                     ["compare", {str(LOGS[2])!r}, "--methods", "paper"]):
            result = runner.invoke(app, args, catch_exceptions=False)
            assert result.exit_code == 0, result.output
        loaded = {{m.split(".")[0] for m in sys.modules}}
        print(sorted(loaded & {{"dask", "distributed", "fsspec"}}))
        """
    )
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=tmp_path
    )
    assert done.stdout.strip().splitlines()[-1] == "[]"
    assert (tmp_path / "t.csv").is_file()


class _SetWhen:
    """A cancel event that is set once ``flag`` is (at once: a set flag)."""

    def __init__(self, flag: threading.Event) -> None:
        self.flag = flag

    def wait(self, timeout: float) -> bool:
        return self.flag.wait(timeout)


def _busy(seconds: float) -> None:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:  # bytecodes, where an asynchronous raise can land
        pass


def _in_a_task_thread(event: _SetWhen, work: Any) -> object:
    """``fleet._stoppable(event, work)`` in a thread of its own, as a Dask worker runs a
    task (not the main thread); its result."""
    results: list[object] = []
    thread = threading.Thread(target=lambda: results.append(fleet._stoppable(event, work)))
    thread.start()
    thread.join(timeout=30)
    assert len(results) == 1, "the task raised instead of returning"
    return results[0]


def test_a_cancel_lands_before_or_after_a_deferred_block_never_inside() -> None:
    """A task's cancel is held back by `signals_deferred` (made folder, lock, renames), as a
    signal is in the main thread: it used to land anywhere, leaving an empty run folder or a
    staging folder without its marker."""
    from wmr_limit.io.atomic import signals_deferred

    marks: list[str] = []
    inside = threading.Event()

    def work() -> None:
        with signals_deferred():
            marks.append("in")
            inside.set()  # the batch is cancelled now
            _busy(0.3)
            marks.append("out")
        _busy(10.0)  # the cancel lands here
        marks.append("not cancelled")

    result = _in_a_task_thread(_SetWhen(inside), work)
    assert marks == ["in", "out"], marks
    assert isinstance(result, WmrLimitError) and "cancelled" in str(result), result


def test_a_task_of_a_batch_cancelled_before_it_began_returns_cancelled() -> None:
    """The watcher raises only once the task is inside the part that catches the cancel (it
    used to raise at once, into the task's start of the watcher thread: the cancel escaped)."""
    marks: list[str] = []

    def work() -> None:
        marks.append("began")
        _busy(10.0)
        marks.append("not cancelled")

    cancelled = threading.Event()
    cancelled.set()
    for _ in range(20):
        result = _in_a_task_thread(_SetWhen(cancelled), work)
        assert isinstance(result, WmrLimitError) and "cancelled" in str(result), result
    assert "not cancelled" not in marks


class _SetAt:
    """A cancel event that is set at the monotonic time ``at``."""

    def __init__(self, at: float) -> None:
        self.at = at

    def wait(self, timeout: float) -> bool:
        time.sleep(max(0.0, min(timeout, self.at - time.monotonic())))
        return time.monotonic() >= self.at


def _deferred_blocks_back_to_back() -> None:
    from wmr_limit.io.atomic import signals_deferred

    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline:
        with signals_deferred():
            pass


def test_a_cancel_during_back_to_back_deferred_blocks_never_hangs_the_task() -> None:
    """A cancel landing just as a deferred block begins once left the watcher's lock held by
    the task's own suspended block, and the task then waited for it for ever (seen within
    15 tries on Python 3.10 to 3.13 by a reviewer's loop, this one)."""
    import random

    rng = random.Random(2026)
    for _ in range(30):
        event = _SetAt(time.monotonic() + rng.uniform(0.002, 0.02))
        results: list[object] = []
        thread = threading.Thread(
            target=functools.partial(_append_stoppable, results, event),
            daemon=True,  # (a hung one must not keep the test run alive)
        )
        thread.start()
        thread.join(timeout=5)
        assert not thread.is_alive(), "the task hung"
        assert len(results) == 1 and isinstance(results[0], WmrLimitError), results


def _append_stoppable(results: list[object], event: _SetAt) -> None:
    results.append(fleet._stoppable(event, _deferred_blocks_back_to_back))  # type: ignore[arg-type]
