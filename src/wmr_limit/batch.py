"""Many logs: find them, name their run folders, replay them in parallel processes.

What ``wmr-limit replay``, ``stats`` and ``compare`` do, as functions::

    from wmr_limit import batch, paper_robot
    from wmr_limit.errors import WmrLimitError
    from wmr_limit.replay import ReplayOptions

    logs = batch.find_logs(["bags/*.mcap"])
    requests = [batch.LogRequest(log, paper_robot(), ReplayOptions()) for log in logs]
    folders = batch.out_dirs(logs)
    for log, outcome in zip(logs, batch.replay_all(requests, folders)):
        print(log, outcome if isinstance(outcome, WmrLimitError) else outcome["violations"])

* Finding logs: :func:`find_logs` (files, globs, rosbag2 folders, folders of logs);
  :func:`find_runs_or_logs` also keeps run folders (:func:`is_run_folder`) as they are.
* Naming run folders: :func:`out_dirs`, :func:`default_out_dir`; :func:`prepare_out_dir`
  checks that a folder may receive a run.
* One log: :class:`LogRequest` says how to open and replay it; :func:`replay_to_folder`,
  :func:`load_or_replay_stats` and :func:`compare_methods` are the work on it, built on
  :func:`replay_request` and :func:`replay_log`.
* Many logs: :func:`run_parallel` runs such work over a list, in processes, results in input
  order; :func:`replay_all`, :func:`stats_all` and :func:`compare_all` are its three uses.
  With ``scheduler`` the same work runs as one task per log on a Dask cluster instead
  (:mod:`wmr_limit.fleet`).
* Logs and run folders may be URLs (:class:`~wmr_limit.urls.Url`, :mod:`wmr_limit.urls`).

A :class:`~wmr_limit.errors.WmrLimitError` of one log is that log's result, so one bad log
does not stop the others.  Interrupts: while :func:`run_parallel` runs, SIGTERM raises
KeyboardInterrupt in the main thread, as Ctrl-C does; either unwinds the work in progress
(a run being written leaves no output, :func:`~wmr_limit.run.write_run`) and ends every worker
process at once (each unwinds its work the same way), and no more work starts.

Options are named in messages as this library spells them, in backquotes (`force`, `out`); a
front end may show its own spelling (the CLI: ``--force``, ``--out``).
"""

from __future__ import annotations

import dataclasses
import glob
import multiprocessing
import os
import shutil
import signal
import threading
import time
from collections import Counter
from collections.abc import Callable, Collection, Iterable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
from functools import partial
from multiprocessing.process import BaseProcess
from pathlib import Path
from types import FrameType
from typing import NoReturn, TypeVar

import wmr_limit.urls as urls  # (not "from wmr_limit import": that is the package)
from wmr_limit.errors import LogReadError, OutputError, WmrLimitError
from wmr_limit.io.base import LogReader
from wmr_limit.io.csv_log import CsvOptions
from wmr_limit.methods import Method
from wmr_limit.replay import ReplayOptions, ReplayResult, collect_samples, replay
from wmr_limit.robot import Robot
from wmr_limit.run import (
    OPTIONAL_OUTPUT_FILES,
    OUTPUT_FILES,
    STAGING_PREFIX,
    is_run_folder,
    load_run,
    write_run,
)
from wmr_limit.stats import LogStats, compute_stats
from wmr_limit.trace import Trace
from wmr_limit.urls import Url, find_urls, location

__all__ = [
    "LOG_SUFFIXES",
    "LogRequest",
    "MethodRun",
    "compare_all",
    "compare_methods",
    "default_out_dir",
    "find_logs",
    "find_runs_or_logs",
    "is_run_folder",
    "load_or_replay_stats",
    "open_request",
    "out_dirs",
    "prepare_out_dir",
    "replay_all",
    "replay_log",
    "replay_request",
    "replay_to_folder",
    "run_parallel",
    "stats_all",
]

A = TypeVar("A")
T = TypeVar("T")
Progress = Callable[[int, int], None]
"""Called with (ticks done, ticks in all) while a log is replayed."""
TaskProgress = Callable[[int, int], None]
"""Called with (logs done, logs in all) while a batch runs on a cluster."""

LOG_SUFFIXES = (".mcap", ".csv", ".wpilog")
"""The files :func:`find_logs` takes from a folder of logs."""

_UNWIND_S = 2.0
"""s a worker has after SIGTERM to unwind its work and exit before it is killed."""

_WORKER_INTERRUPTED = 130
"""A worker's exit status when it is ended (128 + SIGINT, as the CLI's)."""


# -- finding logs -----------------------------------------------------------------------------


def find_logs(items: Iterable[str | Path]) -> list[Path | Url]:
    """Log paths from files, glob patterns and folders, in the given order.

    A pattern's matches come in name order.  A rosbag2 folder (one with ``metadata.yaml``) is
    one log; any other folder stands for the ``.mcap``, ``.csv`` and ``.wpilog`` files in it, in
    name order (not recursive).  A path that does not exist is passed on: opening it says so.
    A URL (``s3://bucket/bags/*.mcap``) is expanded the same way in its store
    (:func:`wmr_limit.urls.find_urls`); a ``file://`` URL is the local path it names.

    Raises:
        LogReadError: a pattern matches nothing, or a folder holds no log.
    """
    return _expand(items, keep_runs=False)


def find_runs_or_logs(items: Iterable[str | Path]) -> list[Path | Url]:
    """As :func:`find_logs`, but a run folder (:func:`is_run_folder`), given or matched by a
    pattern, stays as it is: what ``wmr-limit stats`` reads."""
    return _expand(items, keep_runs=True)


def _expand(items: Iterable[str | Path], *, keep_runs: bool) -> list[Path | Url]:
    paths: list[Path | Url] = []
    for given in items:
        place = location(given)
        if isinstance(place, Url):
            paths += find_urls(place, keep_runs=keep_runs, suffixes=LOG_SUFFIXES)
            continue
        item = str(place)
        matches = sorted(glob.glob(item)) if glob.has_magic(item) else [item]
        if not matches:
            raise LogReadError("no file matches this pattern", path=item)
        for path in map(Path, matches):
            if keep_runs and is_run_folder(path):
                paths.append(path)
            elif path.is_dir() and not (path / "metadata.yaml").is_file():
                paths.extend(_logs_in(path))
            else:
                paths.append(path)
    return paths


def _logs_in(folder: Path) -> list[Path]:
    logs = sorted(p for p in folder.iterdir() if p.suffix in LOG_SUFFIXES and p.is_file())
    if not logs:
        raise LogReadError("folder has no .mcap or .csv logs and is no rosbag2 folder", path=folder)
    return logs


# -- naming and preparing run folders ---------------------------------------------------------


def default_out_dir(log: Path | Url) -> Path:
    """``<log stem>.wmr`` in the current folder (a rosbag2 folder: ``<folder name>.wmr``)."""
    stem = log.stem if isinstance(log, Url) else log.name if log.is_dir() else log.stem
    return Path(f"{stem}.wmr")


def out_dirs(logs: Sequence[Path | Url], out: Path | Url | None = None) -> list[Path | Url]:
    """The run folder of each log.

    Each log gets :func:`default_out_dir`, or ``<name>.wmr`` when another log of ``logs``
    shares its stem (``fig9.mcap`` and ``fig9.csv``: ``fig9.mcap.wmr`` and ``fig9.csv.wmr``).
    They are in the current folder without ``out``, and in ``out`` with several logs; one log
    with ``out`` goes into ``out`` itself.  ``out`` may be a URL (:class:`~wmr_limit.urls.Url`).

    Raises:
        OutputError: two logs would get the same folder (the same name in two folders, or one
            log given twice).
    """
    defaults = [default_out_dir(log) for log in logs]
    stems = Counter(defaults)
    names: list[Path | Url] = [
        Path(f"{log.name}.wmr") if stems[name] > 1 else name
        for log, name in zip(logs, defaults, strict=True)
    ]
    if out is not None:
        names = [out] if len(logs) == 1 else [out / name for name in names]
    first: dict[Path | Url, Path | Url] = {}
    for log, folder in zip(logs, names, strict=True):
        if folder in first and first[folder] == log:
            raise OutputError(f"{log}: given twice; give each log once")
        if folder in first:
            raise OutputError(
                f"{folder}: both {first[folder]} and {log} would write their run here;"
                " replay them separately, each with its own `out`"
            )
        first[folder] = log
    return names


def prepare_out_dir(out: Path, inputs: Sequence[Path], *, force: bool) -> None:
    """Check that ``out`` may receive a run, and clear an earlier run's files under ``force``.

    Raises:
        OutputError: ``out`` is an input or inside one, is a file, or holds files and
            ``force`` is not set.
    """
    target = out.resolve()
    for log in inputs:
        source = log.resolve()
        if target == source or (source.is_dir() and target.is_relative_to(source)):
            raise OutputError(
                f"{out}: the output folder is the input or inside it; choose another `out`"
            )
        for name in (*OPTIONAL_OUTPUT_FILES, *OUTPUT_FILES):
            if (target / name) == source:
                raise OutputError(
                    f"{out}: writing {name} would overwrite the input {log}; choose another `out`"
                )
    if out.exists() and not out.is_dir():
        raise OutputError(f"{out}: exists and is not a folder; choose another `out`")
    if out.is_dir() and any(out.iterdir()):
        if not force:
            raise OutputError(
                f"{out}: folder exists and is not empty; pass `force` to replace its run,"
                " or choose another `out`"
            )
        # run.json first: stopped half-way, the folder is plainly an incomplete run.
        for name in (*reversed(OUTPUT_FILES), *OPTIONAL_OUTPUT_FILES):
            (out / name).unlink(missing_ok=True)
        for stale in out.glob(f"{STAGING_PREFIX}*"):
            shutil.rmtree(stale, ignore_errors=True)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise OutputError(f"{out}: cannot create the output folder: {err.strerror}") from err


# -- one log ----------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True, slots=True)
class LogRequest:
    """One log to replay, with everything needed to open it (picklable, for worker processes).

    Attributes:
        log: the log file or rosbag2 folder (or, for :func:`load_or_replay_stats`, a run
            folder), a path or a URL (fetched by the process that works on it).
        robot: the robot.
        options: how to replay it.
        cmd_topic: the command topic (None: the format's default).
        state_topic: the wheel-state topic (None: the format's default).
        strict: a log that needed recovery (truncated, mended) is an error.
        validate_crc: check MCAP chunk CRCs; a mismatch is an error.
        csv_options: a CSV log's column map and time unit (None: wmr-limit's own columns).
    """

    log: Path | Url
    robot: Robot
    options: ReplayOptions
    cmd_topic: str | None = None
    state_topic: str | None = None
    strict: bool = False
    validate_crc: bool = False
    csv_options: CsvOptions | None = None


def open_request(request: LogRequest) -> LogReader:
    """Open the request's log (:func:`wmr_limit.io.detect.open_log`); close the reader
    (``with open_request(request) as log:``)."""
    from wmr_limit.io.detect import open_log

    return open_log(
        request.log,
        request.robot,
        cmd_topic=request.cmd_topic,
        state_topic=request.state_topic,
        strict=request.strict,
        validate_crc=request.validate_crc,
        csv_options=request.csv_options,
    )


def replay_log(
    reader: LogReader, robot: Robot, options: ReplayOptions, *, progress: Progress | None = None
) -> tuple[ReplayResult, LogStats]:
    """Replay an opened log and compute its statistics (no files written); the reader's
    warnings come first in the result's and the statistics' warnings."""
    source = str(reader.path)
    data = collect_samples(reader.samples(), robot, source)  # a whole pass: start_ns is known
    result = replay(
        data, robot, options, source=source, progress=progress, start_ns=reader.start_ns
    )
    result.warnings[:0] = reader.warnings
    stats = compute_stats(result)
    stats["warnings"] = list(result.warnings)
    return result, stats


def replay_request(
    request: LogRequest, *, progress: Progress | None = None
) -> tuple[LogReader, ReplayResult, LogStats]:
    """Open and replay one log in memory; the reader (closed: its attributes describe the
    input), the trace and the statistics.

    Raises:
        LogReadError: also when ``request.strict`` is set and the log needed recovery.
    """
    with open_request(request) as reader:
        result, stats = replay_log(reader, request.robot, request.options, progress=progress)
    if request.strict and reader.warnings:
        raise LogReadError(
            f"{reader.warnings[0]} (and `strict` is set; drop it to accept the recovery)",
            path=request.log,
        )
    return reader, result, stats


def replay_to_folder(
    request: LogRequest,
    out: Path | Url,
    *,
    force: bool = False,
    progress: Progress | None = None,
) -> LogStats:
    """Replay one log and write its run folder ``out`` (:func:`prepare_out_dir`,
    :func:`~wmr_limit.run.write_run`); the statistics.  A log or ``out`` by URL:
    :func:`wmr_limit.urls.replay_to_folder`."""
    if isinstance(request.log, Url) or isinstance(out, Url):
        return urls.replay_to_folder(request, out, force=force, progress=progress)
    prepare_out_dir(out, [request.log], force=force)
    reader, result, stats = replay_request(request, progress=progress)
    write_run(out, request.log, reader, result, stats)
    return stats


def load_or_replay_stats(request: LogRequest) -> LogStats:
    """The statistics of ``request.log``: a run folder's ``stats.json``, or those of the log
    replayed in memory.

    Raises:
        LogReadError: an incomplete run folder, or a log that cannot be read.
    """
    if isinstance(request.log, Url):
        return urls.load_or_replay_stats(request)
    if is_run_folder(request.log):
        return load_run(request.log).stats
    return replay_request(request)[2]


@dataclasses.dataclass(frozen=True, slots=True)
class MethodRun:
    """One limiting method's replay of a log (:func:`compare_methods`).

    Attributes:
        method: the method.
        stats: its statistics (:func:`wmr_limit.stats.compute_stats`).
        trace: its trace; None unless asked for.
    """

    method: Method
    stats: LogStats
    trace: Trace | None = None


def compare_methods(
    request: LogRequest, methods: Sequence[Method], *, keep_traces: bool = False
) -> list[MethodRun]:
    """Replay one log with each method in turn (``request.options`` otherwise)."""
    if isinstance(request.log, Url):
        return urls.compare_methods(request, methods, keep_traces=keep_traces)
    runs = []
    for method in methods:
        options = dataclasses.replace(request.options, method=method)
        _, result, stats = replay_request(dataclasses.replace(request, options=options))
        runs.append(MethodRun(method, stats, result.trace if keep_traces else None))
    return runs


# -- many logs --------------------------------------------------------------------------------


def replay_all(
    requests: Sequence[LogRequest],
    outs: Sequence[Path | Url],
    *,
    force: bool = False,
    jobs: int | None = None,
    progress: Progress | None = None,
    scheduler: str | None = None,
    task_progress: TaskProgress | None = None,
) -> Iterator[LogStats | WmrLimitError]:
    """:func:`replay_to_folder` of each request into the folder of ``outs`` at its index
    (:func:`out_dirs`), through :func:`run_parallel`; the statistics or the error of each.

    ``progress`` is for a single request only, without ``scheduler`` (several run in other
    processes); ``scheduler`` and ``task_progress`` are :func:`run_parallel`'s.  With a
    scheduler, paths are made absolute (a worker's current folder is not this one): they must
    name the same files on every worker.
    """
    if progress is not None and (len(requests) > 1 or scheduler is not None):
        raise ValueError("progress is reported for a single request only, in this process")
    work = partial(_replay_pair, force=force, progress=progress)
    if scheduler is not None:
        requests, outs = _on_a_cluster(requests), [_absolute(out) for out in outs]
    pairs = list(zip(requests, outs, strict=True))
    return run_parallel(
        work,
        pairs,
        jobs=jobs,
        label=lambda pair: pair[0].log,
        scheduler=scheduler,
        task_progress=task_progress,
    )


def _replay_pair(
    pair: tuple[LogRequest, Path | Url], *, force: bool, progress: Progress | None
) -> LogStats:
    return replay_to_folder(*pair, force=force, progress=progress)


def stats_all(
    requests: Sequence[LogRequest],
    *,
    jobs: int | None = None,
    scheduler: str | None = None,
    task_progress: TaskProgress | None = None,
) -> Iterator[LogStats | WmrLimitError]:
    """:func:`load_or_replay_stats` of each request, through :func:`run_parallel`."""
    return run_parallel(
        load_or_replay_stats,
        requests if scheduler is None else _on_a_cluster(requests),
        jobs=jobs,
        label=_log_of,
        scheduler=scheduler,
        task_progress=task_progress,
    )


def compare_all(
    requests: Sequence[LogRequest],
    methods: Sequence[Method],
    *,
    keep_traces: bool = False,
    jobs: int | None = None,
    scheduler: str | None = None,
    task_progress: TaskProgress | None = None,
) -> Iterator[list[MethodRun] | WmrLimitError]:
    """:func:`compare_methods` of each request, through :func:`run_parallel`."""
    work = partial(compare_methods, methods=tuple(methods), keep_traces=keep_traces)
    return run_parallel(
        work,
        requests if scheduler is None else _on_a_cluster(requests),
        jobs=jobs,
        label=_log_of,
        scheduler=scheduler,
        task_progress=task_progress,
    )


def _on_a_cluster(requests: Sequence[LogRequest]) -> list[LogRequest]:
    """The requests with absolute paths: a worker's current folder is not this one."""
    return [dataclasses.replace(r, log=_absolute(r.log)) for r in requests]


def _absolute(place: Path | Url) -> Path | Url:
    return place if isinstance(place, Url) else place.absolute()


def _log_of(request: LogRequest) -> Path | Url:
    return request.log


def run_parallel(
    work: Callable[[A], T],
    items: Sequence[A],
    *,
    jobs: int | None = None,
    label: Callable[[A], object] = str,
    scheduler: str | None = None,
    task_progress: TaskProgress | None = None,
) -> Iterator[T | WmrLimitError]:
    """``work(item)`` for every item in ``jobs`` processes (default: one per CPU); each
    result, or the :class:`~wmr_limit.errors.WmrLimitError` it raised, in input order as soon
    as it and those before it are done.  Any other exception (a bug) propagates.

    With one item or ``jobs`` <= 1 the work runs in this process; otherwise ``work``, the
    items and the results must be picklable (module-level functions and
    :func:`functools.partial` of them, dataclasses).

    Leaving the iteration early (an interrupt, an exception, closing the iterator) ends every
    worker at once: each gets SIGTERM, unwinds its work (a run being written removes its
    staged files) and exits; one still alive 2 s later is killed; no more work starts.  A
    worker that dies (killed, out of memory) is an error for its item, named by ``label``,
    and for the items not finished with it.  Limit: one that dies while it passes a large
    result back can leave the pool waiting for ever (ProcessPoolExecutor, Python 3.11); an
    interrupt still ends the wait.

    With ``scheduler`` (a Dask scheduler's address, or ``"local"``) the work runs as one task
    per item on that cluster instead, with the same guarantees
    (:func:`wmr_limit.fleet.run_on_cluster`: ``jobs`` is then the size of a local cluster),
    and ``task_progress`` is called with (items done, items in all) as tasks finish.
    """
    with _sigterm_as_interrupt():
        if scheduler is not None:
            from wmr_limit.fleet import run_on_cluster  # imports Dask: only when asked for

            yield from run_on_cluster(
                work, items, scheduler=scheduler, jobs=jobs, label=label, progress=task_progress
            )
            return
        workers = min(len(items), (os.cpu_count() or 1) if jobs is None else jobs)
        if workers <= 1:
            for item in items:
                yield _attempt(work, item)
        else:
            yield from _in_processes(work, items, workers, label)


def _attempt(work: Callable[[A], T], item: A) -> T | WmrLimitError:
    try:
        return work(item)
    except WmrLimitError as err:
        return err


@contextmanager
def _sigterm_as_interrupt() -> Iterator[None]:
    """SIGTERM raises KeyboardInterrupt inside the block, so that it cleans up as Ctrl-C does
    (in the main thread only, the one where Python handles signals)."""

    def interrupt(signum: int, frame: FrameType | None) -> None:
        raise KeyboardInterrupt

    previous = signal.getsignal(signal.SIGTERM)
    if threading.current_thread() is not threading.main_thread() or previous is None:
        yield  # (None: a handler set outside Python, which is left alone)
        return
    signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _in_processes(
    work: Callable[[A], T], items: Sequence[A], workers: int, label: Callable[[A], object]
) -> Iterator[T | WmrLimitError]:
    others = set(multiprocessing.active_children())
    pool = ProcessPoolExecutor(max_workers=workers, initializer=_worker_started)
    try:
        futures = [pool.submit(_worker_task, work, item) for item in items]
        for item, future in zip(items, futures, strict=True):
            try:
                yield future.result()
            except BrokenProcessPool:
                yield WmrLimitError(
                    f"{label(item)}: a worker process ended unexpectedly (killed, or out of"
                    " memory?) and this log was not finished; run it again with `jobs` 1 to"
                    " see any error"
                )
    except BaseException:
        # No public way to stop a pool's running work before Python 3.14: end its processes,
        # which breaks the pool, so it fails the rest of the work without starting it.  Not
        # waiting for the pool: its thread can block for ever on a result a dying worker left
        # half-sent.  (Not cancelling the futures either: on a cancelled one the pool's
        # thread raises InvalidStateError, in Python 3.11.)
        _end_workers(set(multiprocessing.active_children()) - others)
        pool.shutdown(wait=False)
        raise
    pool.shutdown(wait=True)


def _end_workers(workers: Collection[BaseProcess]) -> None:
    """SIGTERM, which lets a worker unwind its work, then SIGKILL for any still alive after
    :data:`_UNWIND_S`."""
    for worker in workers:
        worker.terminate()
    deadline = time.monotonic() + _UNWIND_S
    for worker in workers:
        worker.join(timeout=max(0.0, deadline - time.monotonic()))
        if worker.is_alive():
            worker.kill()
            worker.join()


class _WorkerEnded(BaseException):
    """Raised in a worker's task by the SIGTERM that ends the worker, to unwind the task."""


def _worker_started() -> None:
    """A worker's signals: Ctrl-C, which the terminal sends to every process of the group, is
    for the parent to handle (it ends the workers); SIGTERM ends the worker, at once between
    tasks and after unwinding the task inside one (:func:`_worker_task`)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _exit_worker)


def _exit_worker(signum: int, frame: FrameType | None) -> NoReturn:
    # os._exit, because nothing else ends a worker: the pool's worker loop catches every
    # exception, SystemExit included, to pass it back as a result, and then goes on.
    os._exit(_WORKER_INTERRUPTED)


def _unwind_task(signum: int, frame: FrameType | None) -> NoReturn:
    raise _WorkerEnded


def _worker_task(work: Callable[[A], T], item: A) -> T | WmrLimitError:
    """Run one task in a worker; a SIGTERM during it unwinds it and ends the worker.

    The handlers swap inside the ``try``: a SIGTERM that lands while they do is handled by one
    of the two, and both end the worker.
    """
    try:
        signal.signal(signal.SIGTERM, _unwind_task)
        try:
            return _attempt(work, item)
        finally:
            signal.signal(signal.SIGTERM, _exit_worker)
    except _WorkerEnded:
        _exit_worker(signal.SIGTERM, None)
