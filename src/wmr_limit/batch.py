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
  checks that a folder may receive a run, :func:`claim_out_dir` holds it for one (created,
  locked against other processes, removed again if the run fails); :func:`input_paths` is
  what an output may not replace.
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

import _thread
import dataclasses
import errno
import gc
import glob
import multiprocessing
import multiprocessing.connection
import os
import signal
import stat
import sys
import threading
import time
from collections import Counter
from collections.abc import Callable, Collection, Iterable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from contextlib import ExitStack, contextmanager
from functools import partial
from multiprocessing.process import BaseProcess
from pathlib import Path
from types import FrameType
from typing import NoReturn, TypeVar

import wmr_limit.urls as urls  # (not "from wmr_limit import": that is the package)
from wmr_limit.errors import LogReadError, OutputError, WmrLimitError
from wmr_limit.io.atomic import (
    file_kind,
    is_inside,
    make_folders,
    os_error_message,
    real_path,
    remove_folders,
    signals_deferred,
)
from wmr_limit.io.base import LogReader, samples_or_blocks
from wmr_limit.io.csv_log import CsvOptions
from wmr_limit.methods import Method
from wmr_limit.replay import ReplayOptions, ReplayResult, TicksDone, collect_samples, replay
from wmr_limit.robot import Robot
from wmr_limit.run import (
    RUN_FILES,
    DiagnosticsFeed,
    file_sha256,
    input_state,
    is_run_folder,
    is_staging_folder,
    is_tool_run,
    load_run,
    remove_staging_folder,
    write_run,
)
from wmr_limit.stats import LogStats, compute_stats
from wmr_limit.trace import Trace
from wmr_limit.urls import Url, find_urls, location

__all__ = [
    "LOG_SUFFIXES",
    "LogRequest",
    "MethodRun",
    "claim_out_dir",
    "compare_all",
    "compare_methods",
    "default_out_dir",
    "find_logs",
    "find_runs_or_logs",
    "input_paths",
    "interrupts_not_swallowed",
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
    "sigterm_as_interrupt",
    "stats_all",
]

A = TypeVar("A")
T = TypeVar("T")
Progress = Callable[[int, int], None]
"""Called with (ticks done, ticks in all) while a log is replayed."""
TaskProgress = Callable[[int, int], None]
"""Called with (logs done, logs in all) while a batch runs on a cluster."""

LOG_SUFFIXES = (".mcap", ".db3", ".bag", ".wpilog", ".csv")
"""The files :func:`find_logs` takes from a folder of logs (besides rosbag2 bag folders)."""

_COMPRESSED_SUFFIXES = (".zst", ".zstd", ".gz", ".bz2", ".xz", ".lz4", ".zip")

_UNWIND_S = 2.0
"""s a worker has after SIGTERM to unwind its work and exit before it is killed."""

_WORKER_INTERRUPTED = 130
"""A worker's exit status when it is ended (128 + SIGINT, as the CLI's)."""


# -- finding logs -----------------------------------------------------------------------------


def find_logs(items: Iterable[str | Path], *, skipped: list[str] | None = None) -> list[Path | Url]:
    """Log paths from files, glob patterns and folders, in the given order.

    A pattern's matches come in name order.  A rosbag2 folder (one with ``metadata.yaml``) is
    one log, however many files it is split into.  Any other folder stands for the logs in it,
    in name order: its files named as logs (:data:`LOG_SUFFIXES`) and its rosbag2 bag folders
    (what ``ros2 bag record`` leaves over days); not deeper.  What else such a folder holds
    is skipped, and ``skipped`` (when given) gets one line per kind, counted, saying why
    (hidden files and folders, names starting with '.', are passed over without a word).  A
    path that does not exist is passed on: opening it says so.  A URL
    (``s3://bucket/bags/*.mcap``) is expanded the same way in its store
    (:func:`wmr_limit.urls.find_urls`); a ``file://`` URL is the local path it names.

    Raises:
        LogReadError: a pattern matches nothing, a folder holds no log, or a run folder is
            given as a log.
    """
    return _expand(items, keep_runs=False, skipped=skipped)


def find_runs_or_logs(
    items: Iterable[str | Path], *, skipped: list[str] | None = None
) -> list[Path | Url]:
    """As :func:`find_logs`, but a run folder (:func:`is_run_folder`), given, matched by a
    pattern or inside a given folder, stays as it is: what ``wmr-limit stats`` reads."""
    return _expand(items, keep_runs=True, skipped=skipped)


def _expand(
    items: Iterable[str | Path], *, keep_runs: bool, skipped: list[str] | None
) -> list[Path | Url]:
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
            if is_run_folder(path):
                if not keep_runs:
                    raise LogReadError(
                        "a run folder (what `replay` writes), not a log; pass the log it was"
                        " made from (its run.json names it), or read the run with `stats`",
                        path=path,
                    )
                paths.append(path)
            elif path.is_dir() and not (path / "metadata.yaml").is_file():
                paths.extend(_logs_in(path, keep_runs=keep_runs, skipped=skipped))
            else:
                paths.append(path)
    return paths


#: What a folder of logs skips: (one, several, why).
_Skip = tuple[str, str, str]


def _logs_in(folder: Path, *, keep_runs: bool, skipped: list[str] | None) -> list[Path]:
    """The logs in a folder of logs (see :func:`find_logs`), and what it skips."""
    logs: list[Path] = []
    kinds: Counter[_Skip] = Counter()
    for entry in sorted(folder.iterdir()):
        if entry.name.startswith("."):
            continue
        kind = _skip_kind(entry, keep_runs=keep_runs)
        if kind is None:
            logs.append(entry)
        else:
            kinds[kind] += 1
    lines = [_counted(n, kind) for kind, n in kinds.items()]
    if skipped is not None:
        skipped += [f"{folder}: skipped {line}" for line in lines]
    if not logs:
        raise LogReadError(
            f"folder has no logs ({', '.join(LOG_SUFFIXES)} files or rosbag2 bag folders) and"
            f" is no rosbag2 bag; it holds {'; '.join(lines) or 'nothing'}",
            path=folder,
        )
    return logs


def _skip_kind(entry: Path, *, keep_runs: bool) -> _Skip | None:
    """None for a log of a folder of logs, else what it is and why it is skipped."""
    if entry.is_dir():
        if (entry / "metadata.yaml").is_file() or (keep_runs and is_run_folder(entry)):
            return None
        if is_run_folder(entry):
            return ("run folder", "run folders", "what `replay` writes, not logs")
        return (
            "folder",
            "folders",
            "not rosbag2 bags: no metadata.yaml; pass one itself to read the logs in it",
        )
    suffix = entry.suffix.lower()
    if suffix in LOG_SUFFIXES and entry.is_file():
        return None
    if not entry.is_file():
        return ("entry", "entries", "neither a file nor a folder")
    if suffix == ".active":
        return ("*.active file", "*.active files", "unfinished ROS 1 bags: 'rosbag reindex' them")
    if suffix in _COMPRESSED_SUFFIXES:
        return (f"*{suffix} file", f"*{suffix} files", "compressed; decompress them to read them")
    if not suffix:
        return ("file without a suffix", "files without a suffix", "not named as a log")
    return (f"*{suffix} file", f"*{suffix} files", "not a log format")


def _counted(count: int, kind: _Skip) -> str:
    one, several, why = kind
    return f"{count} {one if count == 1 else several} ({why})"


# -- naming and preparing run folders ---------------------------------------------------------


def default_out_dir(log: Path | Url) -> Path:
    """``<log stem>.wmr`` in the current folder (a rosbag2 folder: ``<folder name>.wmr``)."""
    stem = log.stem if isinstance(log, Url) else log.name if log.is_dir() else log.stem
    return Path(f"{stem}.wmr")


def out_dirs(logs: Sequence[Path | Url], out: Path | Url | None = None) -> list[Path | Url]:
    """The run folder of each log, a distinct one for every log.

    Each log gets :func:`default_out_dir`; logs that would share a name get longer ones:
    first ``<name>.wmr`` (``fig9.mcap`` and ``fig9.csv``: ``fig9.mcap.wmr`` and
    ``fig9.csv.wmr``), then the names of the folders they are in, nearest last
    (``a/fig9.csv`` and ``b/fig9.csv``: ``a_fig9.csv.wmr`` and ``b_fig9.csv.wmr``), and where
    even that cannot tell them apart, a number (``-2``).  They are in the current folder
    without ``out``, and in ``out`` with several logs; one log with ``out`` goes into ``out``
    itself.  The names depend on the logs only, never on how many run at once.  Logs and
    ``out`` may be URLs (:class:`~wmr_limit.urls.Url`).

    Raises:
        OutputError: one log is given twice (the same file, symbolic links resolved).
    """
    first: dict[Path | Url, Path | Url] = {}
    for log in logs:
        key = log if isinstance(log, Url) else real_path(log)
        if key in first:
            raise OutputError(f"{log}: given twice; give each log once")
        first[key] = log
    names: list[Path | Url] = [Path(name) for name in _distinct_names(logs)]
    if out is not None:
        return [out] if len(logs) == 1 else [out / name for name in names]
    return names


def _distinct_names(logs: Sequence[Path | Url]) -> list[str]:
    """Run-folder names for ``logs`` (distinct real paths), each as short as it can be."""
    parents = [_folders_of(log) for log in logs]
    levels = [0] * len(logs)

    def name(i: int) -> str:
        log, level = logs[i], levels[i]
        if level == 0:
            return default_out_dir(log).name
        folders = parents[i][len(parents[i]) - (level - 1) :] if level > 1 else ()
        return "_".join([*folders, f"{log.name}.wmr"])

    while True:
        names = [name(i) for i in range(len(logs))]
        counts = Counter(names)
        clashing = [i for i, n in enumerate(names) if counts[n] > 1]
        if not clashing:
            return names
        longer = [i for i in clashing if levels[i] < 1 + len(parents[i])]
        if not longer:
            break
        for i in longer:
            levels[i] += 1
    taken = set(names)
    seen: Counter[str] = Counter()
    for i in clashing:
        seen[names[i]] += 1
        if seen[names[i]] > 1:
            stem = names[i].removesuffix(".wmr")
            number = seen[names[i]]
            while f"{stem}-{number}.wmr" in taken:
                number += 1
            names[i] = f"{stem}-{number}.wmr"
            taken.add(names[i])
    return names


def _folders_of(log: Path | Url) -> tuple[str, ...]:
    """The folders a log is in, outermost first, without the root (a URL: its bucket first)."""
    if isinstance(log, Url):
        return log.folders
    return real_path(log).parent.parts[1:]


def input_paths(items: Iterable[Path]) -> list[Path]:
    """What an output must not replace, for the logs and run folders a command reads: a
    file itself, a rosbag2 (or any) folder whole, but of a run folder only its run's files
    (a figure may be written into a run folder, its ``run.json`` may not be replaced)."""
    protected: list[Path] = []
    for item in items:
        if is_run_folder(item):
            protected += [item / name for name in RUN_FILES]
        else:
            protected.append(item)
    return protected


_LOCK_FILE = ".wmr-lock"
"""The lock where a folder cannot be locked itself (no flock: Windows, some network file
systems): a file made with exclusive creation, removed when the run ends."""


def prepare_out_dir(out: Path, inputs: Sequence[Path], *, force: bool) -> None:
    """Check that ``out`` may receive a run; nothing is changed (:func:`claim_out_dir`
    checks, creates and locks).

    ``out`` may not be an input or inside an input folder, nor hold an input under the name
    of a run's file (symbolic links resolved, hard links found).  An existing ``out`` must be
    an empty folder, or, with ``force``, one whose run files (if any) are regular files of a
    run this tool wrote (:func:`~wmr_limit.run.is_tool_run`); other files in it are kept.

    Raises:
        OutputError: any of that does not hold, or ``out`` cannot be examined.
    """
    target = real_path(out)
    for log in inputs:
        source = real_path(log)
        if target == source or (source.is_dir() and is_inside(target, source)):
            raise OutputError(
                f"{out}: the output folder is the input or inside it; choose another `out`"
            )
        for name in RUN_FILES:
            if _same_file(target / name, source):
                raise OutputError(
                    f"{out}: writing {name} would overwrite the input {log}; choose another `out`"
                )
    try:
        mode = out.stat().st_mode
    except FileNotFoundError:
        return
    except OSError as err:
        raise OutputError(os_error_message(err, out, what="cannot use the output folder")) from err
    if not stat.S_ISDIR(mode):
        raise OutputError(
            f"{out}: exists and is {file_kind(mode)}, not a folder; choose another `out`"
        )
    try:
        entries = [entry.name for entry in out.iterdir() if entry.name != _LOCK_FILE]
    except OSError as err:
        raise OutputError(os_error_message(err, out, what="cannot list the output folder")) from err
    if not entries:
        return
    if not force:
        raise OutputError(
            f"{out}: folder exists and is not empty; pass `force` to replace its run,"
            " or choose another `out`"
        )
    present = [name for name in RUN_FILES if name in entries]
    for name in present:
        mode = (out / name).lstat().st_mode
        if not stat.S_ISREG(mode):
            raise OutputError(
                f"{out / name}: is {file_kind(mode)}, not a file of a run; `force` replaces only"
                " the files of a run: move it away, or choose another `out`"
            )
    if present and not is_tool_run(out):
        raise OutputError(
            f"{out}: holds {', '.join(present)} but no run.json written by wmr-limit, so"
            " `force` does not replace them; move them away, or choose another `out`"
        )


def _same_file(a: Path, b: Path) -> bool:
    if a == b:
        return True
    try:
        return a.samefile(b)
    except OSError:
        return False


@contextmanager
def claim_out_dir(out: Path, inputs: Sequence[Path], *, force: bool) -> Iterator[None]:
    """Hold ``out`` for one run: check it (:func:`prepare_out_dir`), create it (and any
    missing parents), lock it, check it again under the lock, and with ``force`` clear the
    tool's stale staging folders (never one holding an input, never a folder without the
    tool's marker).

    The lock is exclusive: a second process (or worker) that claims the same folder while
    the first holds it gets an :class:`~wmr_limit.errors.OutputError` at once, so two runs
    never both write one folder.  It is held until the block ends, and released by the
    operating system if the process dies.  When the block raises (a bad log, an interrupt,
    a full disk), the folders the claim created are removed again (if empty).

    Raises:
        OutputError: ``out`` may not receive a run, cannot be created, or is claimed.
    """
    prepare_out_dir(out, inputs, force=force)
    created: list[Path] = []
    locked = False
    release_lock_file: Callable[[], None] | None = None
    with ExitStack() as lock:
        try:
            # An interrupt (Ctrl-C; SIGTERM, which ends a worker whose batch was left early)
            # that landed between a folder's making and the lock would leave it behind, empty:
            # held back until the folders are known and locked, then handled below.
            with signals_deferred():
                created = make_folders(out)
                release_lock_file = lock.enter_context(_locked(out))
                locked = True
            prepare_out_dir(out, inputs, force=force)  # as it is now that it is ours
            if force:
                _clear_stale_staging(out, inputs)
            yield
        except BaseException:
            # Under the lock, so that no other run has claimed the folder meanwhile; a lock
            # not taken (another run holds the folder, it was replaced) leaves it to them.
            if locked:
                with signals_deferred():  # a second Ctrl-C must not cut the clean-up short
                    if release_lock_file is not None and created:
                        release_lock_file()
                    remove_folders(created)
            raise


def _clear_stale_staging(out: Path, inputs: Sequence[Path]) -> None:
    """Remove the tool's staging folders a killed run left in ``out`` (under the lock, so
    none is in use), except any that holds an input."""
    sources = [real_path(log) for log in inputs]
    try:
        entries = list(out.iterdir())
    except OSError as err:
        raise OutputError(os_error_message(err, out, what="cannot list the output folder")) from err
    for entry in entries:
        if not is_staging_folder(entry):
            continue
        folder = real_path(entry)
        if any(is_inside(source, folder) for source in sources):
            continue
        remove_staging_folder(entry)


def _busy(out: Path, detail: str = "") -> OutputError:
    return OutputError(
        f"{out}: another wmr-limit process is writing a run into this folder{detail}; wait"
        " until it ends, or choose another `out`"
    )


@contextmanager
def _locked(out: Path) -> Iterator[Callable[[], None] | None]:
    """An exclusive lock on the folder ``out`` while the block runs (see
    :func:`claim_out_dir`): flock on the folder itself, else a lock file (in ``out``: the
    block is given the function that removes it, so that a folder to be removed can be
    emptied of it first; with flock, None)."""
    if sys.platform == "win32":
        with _lock_file(out) as release:
            yield release
        return
    import fcntl

    try:
        descriptor = os.open(out, os.O_RDONLY | os.O_DIRECTORY)
    except OSError as err:
        raise OutputError(os_error_message(err, out, what="cannot open the output folder")) from err
    try:
        try:
            fcntl.flock(descriptor, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise _busy(out) from None
        except OSError as err:
            if err.errno not in (errno.EBADF, errno.ENOLCK, errno.EOPNOTSUPP, errno.EINVAL):
                raise OutputError(os_error_message(err, out, what="cannot lock it")) from err
            with _lock_file(out) as release:  # a file system without flock on folders (NFS)
                yield release
            return
        try:  # the folder may have been removed (a failed run) or replaced meanwhile
            same = os.path.samestat(os.fstat(descriptor), out.stat())
        except FileNotFoundError:
            same = False
        if not same:
            raise OutputError(
                f"{out}: the folder was removed or replaced while this run started; run it again"
            )
        yield None
    finally:
        os.close(descriptor)  # releases the lock


@contextmanager
def _lock_file(out: Path) -> Iterator[Callable[[], None]]:
    """The lock file in ``out`` while the block runs; the block is given a function that
    removes it early (once: the block's end then leaves alone a lock file another process
    may have made since)."""
    lock = out / _LOCK_FILE
    try:
        descriptor = os.open(lock, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
    except FileExistsError:
        raise _busy(out, f" (if none is, delete {lock})") from None
    except OSError as err:
        raise OutputError(os_error_message(err, lock, what="cannot make the lock file")) from err
    try:
        os.write(descriptor, f"{os.getpid()}\n".encode())
    except OSError as err:
        lock.unlink(missing_ok=True)
        raise OutputError(os_error_message(err, lock, what="cannot write the lock file")) from err
    finally:
        os.close(descriptor)
    released = False

    def release() -> None:
        nonlocal released
        if not released:
            released = True
            lock.unlink(missing_ok=True)

    try:
        yield release
    finally:
        release()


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
    reader: LogReader,
    robot: Robot,
    options: ReplayOptions,
    *,
    progress: Progress | None = None,
    on_ticks: Callable[[TicksDone], None] | None = None,
) -> tuple[ReplayResult, LogStats]:
    """Replay an opened log and compute its statistics (no files written); the reader's
    warnings come first in the result's and the statistics' warnings.  ``on_ticks``: see
    :func:`~wmr_limit.replay.replay`."""
    source = str(reader.path)
    # One expression, so that no name here holds the samples while the loop runs (the replay
    # lets go of them once they are on the grid: 37 MB for an hour at 100 Hz).  Arguments are
    # evaluated in order: start_ns is read after collect_samples's whole pass.
    result = replay(
        collect_samples(samples_or_blocks(reader), robot, source),
        robot,
        options,
        source=source,
        progress=progress,
        start_ns=reader.start_ns,
        on_ticks=on_ticks,
    )
    result.warnings[:0] = reader.warnings
    stats = compute_stats(result)
    stats["warnings"] = list(result.warnings)
    return result, stats


def replay_request(
    request: LogRequest,
    *,
    progress: Progress | None = None,
    on_ticks: Callable[[TicksDone], None] | None = None,
) -> tuple[LogReader, ReplayResult, LogStats]:
    """Open and replay one log in memory; the reader (closed: its attributes describe the
    input), the trace and the statistics.  ``on_ticks``: see :func:`~wmr_limit.replay.replay`.

    Raises:
        LogReadError: also when ``request.strict`` is set and the log needed recovery.
    """
    with open_request(request) as reader:
        result, stats = replay_log(
            reader, request.robot, request.options, progress=progress, on_ticks=on_ticks
        )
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
    inputs: Sequence[Path] = (),
) -> LogStats:
    """Replay one log and write its run folder ``out``; the statistics.

    ``out`` is held for the run (:func:`claim_out_dir`: checked against the log and
    ``inputs``, the other files the command reads; created; locked); with ``force`` an
    earlier run in it is replaced only once the new one is complete
    (:func:`~wmr_limit.run.write_run`), and a failure leaves it as it was and removes any
    folder the run created.  The log's SHA-256 in ``run.json`` is of the bytes replayed:
    should the log change while it is read (a recorder still writing it), the run warns so.

    A log or ``out`` by URL: :func:`wmr_limit.urls.replay_to_folder`.

    Raises:
        WmrLimitError: the log cannot be read, or ``out`` cannot receive the run.
    """
    if isinstance(request.log, Url) or isinstance(out, Url):
        return urls.replay_to_folder(request, out, force=force, progress=progress)
    with (
        claim_out_dir(out, [request.log, *inputs], force=force),
        # commands.mcap's diagnostics are formatted on the second core while the loop runs.
        DiagnosticsFeed(request.robot.wheel_names) as feed,
    ):
        log = request.log
        before = input_state(log)
        reader, result, stats = replay_request(request, progress=progress, on_ticks=feed.add)

        def digest() -> str:
            """The log's SHA-256, taken while write_run waits for trace.csv's helper."""
            try:
                sha256 = file_sha256(log)
            except OSError as err:
                raise LogReadError(
                    f"cannot read the log again to hash it: {err.strerror}", path=log
                ) from err
            if input_state(log) != before:
                changed = (
                    "the log changed while it was read (a recorder still writing it?):"
                    " run.json's SHA-256 is of the file as it was afterwards, not of the bytes"
                    " replayed; replay it again once it is complete"
                )
                result.warnings.append(changed)
                stats["warnings"] = [*stats.get("warnings", []), changed]
            return sha256

        write_run(out, log, reader, result, stats, input_sha256=digest, diagnostics=feed)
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
    inputs: Sequence[Path] = (),
    scheduler: str | None = None,
    task_progress: TaskProgress | None = None,
) -> Iterator[LogStats | WmrLimitError]:
    """:func:`replay_to_folder` of each request into the folder of ``outs`` at its index
    (:func:`out_dirs`), through :func:`run_parallel`; the statistics or the error of each.

    Every run folder is checked against every request's log and ``inputs`` (the other files
    read, such as the robot file).  ``progress`` is for a single request only, without
    ``scheduler`` (several run in other processes); ``scheduler`` and ``task_progress`` are
    :func:`run_parallel`'s.  With a scheduler, paths are made absolute (a worker's current
    folder is not this one): they must name the same files on every worker.
    """
    if progress is not None and (len(requests) > 1 or scheduler is not None):
        raise ValueError("progress is reported for a single request only, in this process")
    if scheduler is not None:
        requests, outs = _on_a_cluster(requests), [_absolute(out) for out in outs]
        inputs = [path.absolute() for path in inputs]
    logs = [request.log for request in requests if isinstance(request.log, Path)]
    protected = (*logs, *inputs)
    work = partial(_replay_pair, force=force, progress=progress, inputs=protected)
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
    pair: tuple[LogRequest, Path | Url],
    *,
    force: bool,
    progress: Progress | None,
    inputs: Sequence[Path],
) -> LogStats:
    return replay_to_folder(*pair, force=force, progress=progress, inputs=inputs)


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
    with sigterm_as_interrupt():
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
def interrupts_not_swallowed() -> Iterator[None]:
    """Inside the block, an interrupt that Python swallows is delivered again.

    A KeyboardInterrupt raised while the interpreter runs a callback it cannot propagate from
    (a weakref callback, such as the one importlib runs when an import finishes) is
    "ignored": Python prints "Exception ignored in ..." with a traceback and goes on, and
    the Ctrl-C is lost.  This hook trips SIGINT again a millisecond later instead, which
    Python handles at its next check, outside that callback: the work unwinds as from any
    other Ctrl-C.  For the main process of the command line (worker processes ignore SIGINT).
    """
    previous = sys.unraisablehook

    def hook(unraisable: sys.UnraisableHookArgs) -> None:
        if isinstance(unraisable.exc_value, KeyboardInterrupt):
            # From another thread, a moment later: raised here, in the hook, it would be
            # swallowed again (Python checks for signals after each call it makes).
            again = threading.Timer(0.001, _thread.interrupt_main, args=(signal.SIGINT,))
            again.daemon = True
            again.start()
            return
        previous(unraisable)

    sys.unraisablehook = hook
    try:
        yield
    finally:
        sys.unraisablehook = previous


@contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """SIGTERM raises KeyboardInterrupt inside the block, so that it cleans up as Ctrl-C does
    (in the main thread only, the one where Python handles signals): for the command line's
    whole run, and inside :func:`run_parallel`."""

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
    :data:`_UNWIND_S`; returns when every one has ended.

    Waits on the processes' sentinels, not by ``join``: the pool's own thread, once it sees a
    worker gone, joins them too, and of two threads reaping one child the loser is told "no
    such child" and would take a dead worker for a live one.
    """
    for worker in workers:
        worker.terminate()
    deadline = time.monotonic() + _UNWIND_S
    running = {worker.sentinel: worker for worker in workers}
    while running and (left := deadline - time.monotonic()) > 0:
        ended = set(multiprocessing.connection.wait(list(running), timeout=left))
        running = {s: worker for s, worker in running.items() if s not in ended}
    for worker in running.values():
        worker.kill()
    if running:  # (an empty list would be waited on for ever)
        multiprocessing.connection.wait(list(running))
    for worker in workers:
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
    # A second SIGTERM must not cut the unwinding short: the pool's thread sends its own to
    # every worker once it sees one of them gone.  (SIGKILL still ends a stuck unwind.)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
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
            if signal.getsignal(signal.SIGTERM) is _unwind_task:
                signal.signal(signal.SIGTERM, _exit_worker)
    except _WorkerEnded:
        pass
    # Out of the except block, so that the frames its traceback held are freed: a
    # with-block the SIGTERM cut short in its __enter__ is closed now and cleans up.
    gc.collect()
    _exit_worker(signal.SIGTERM, None)
