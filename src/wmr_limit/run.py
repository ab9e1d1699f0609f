"""Run folders: what ``wmr-limit replay`` writes, and how ``stats`` and ``plot`` read it back.

A run folder holds

* ``commands.csv`` and ``commands.mcap``: the optimized commands (MCAP in the input's
  encoding, plus the ``/wmr/limiter`` JSON channel of per-tick diagnostics); for a
  ``.wpilog`` input also ``commands.wpilog``
  (:func:`~wmr_limit.io.wpilog_writer.write_commands_wpilog`);
* ``trace.csv``: one row per tick, the columns of :class:`~wmr_limit.trace.Trace`;
* ``stats.json``: :func:`wmr_limit.stats.compute_stats`;
* ``run.json``: tool version, input path and SHA-256, the resolved robot, the options, the
  log's start (``start_time_ns``) and ``"status": "complete"``, written last.

One time base: every ``t`` (``commands.csv``, ``trace.csv``, the ``/wmr/limiter`` messages)
is seconds since the log's first message, whose log time is ``start_time_ns`` (integer ns)
in ``run.json``; the log times of ``commands.mcap`` are ``start_time_ns + round(k T 1e9)``
ns for tick k, exactly on the grid (plus ``commands_mcap_time_offset_ns`` when that would
be negative, as a CSV log's clock may be).

Files are written into a hidden staging folder (``.wmr-partial-*``, marked as the tool's by a
:data:`STAGING_MARKER` file inside) and renamed into place when all are complete, ``run.json``
last; an interrupted or failed run leaves nothing.  A new run over an earlier one swaps them
only once the new one is complete: the earlier run's files move aside into a staging folder
of their own (``run.json`` first), the new ones move in (``run.json`` last), and the earlier
ones are deleted; an error on the way puts the earlier run back.  Runs never mix: a folder
without ``run.json`` is incomplete.  Replaying logs into run folders (checking, creating and
locking the folder) is :mod:`wmr_limit.batch`'s.
"""

from __future__ import annotations

import collections
import contextlib
import dataclasses
import hashlib
import json
import os
import pickle
import queue
import stat
import subprocess
import sys
import tempfile
import threading
import time
import zlib
from collections.abc import Callable, Iterable, Iterator, Sequence
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any, NamedTuple, cast

import numpy as np

import wmr_limit._csvtext as _csvtext
import wmr_limit._jsontext as _jsontext
from wmr_limit import __version__
from wmr_limit._compat import tomllib
from wmr_limit._cores import second_core_free
from wmr_limit._cores import usable_cpus as _usable_cpus
from wmr_limit._csvtext import CsvTable
from wmr_limit.errors import LogReadError, OutputError
from wmr_limit.io.atomic import (
    atomic_path,
    atomic_write_text,
    file_kind,
    fsyncs_later,
    json_value,
    os_error_message,
    signals_deferred,
)
from wmr_limit.io.base import LogReader
from wmr_limit.kernel import kernel_status
from wmr_limit.kinematics import Twist
from wmr_limit.limiter import Limiter, StepResult, WheelState, limit_command
from wmr_limit.region import Region
from wmr_limit.replay import ReplayOptions, ReplayResult, TicksDone
from wmr_limit.robot import Robot, parse_robot, robot_to_toml
from wmr_limit.stats import LogStats
from wmr_limit.trace import FloatArray, Trace, trace_columns

if TYPE_CHECKING:
    import pandas as pd

__all__ = [
    "OPTIONAL_OUTPUT_FILES",
    "OUTPUT_FILES",
    "RUN_FILES",
    "STAGING_MARKER",
    "STAGING_PREFIX",
    "DiagnosticsFeed",
    "RunFolder",
    "file_sha256",
    "input_state",
    "is_run_folder",
    "is_staging_folder",
    "is_tool_run",
    "load_run",
    "region_at",
    "remove_staging_folder",
    "trace_csv_table",
    "trace_frame",
    "write_run",
]

OUTPUT_FILES = ("commands.csv", "commands.mcap", "trace.csv", "stats.json", "run.json")
"""The files of a run folder, in the order they are put in place (``run.json`` last)."""

OPTIONAL_OUTPUT_FILES = ("commands.wpilog",)
"""Files a run folder holds for some inputs only (``commands.wpilog``: a .wpilog input's
limited commands and module setpoints, for AdvantageScope); put in place first."""

RUN_FILES = (*OPTIONAL_OUTPUT_FILES, *OUTPUT_FILES)
"""Every file a run folder may hold: what a new run replaces, and no more."""

STAGING_PREFIX = ".wmr-partial-"
"""The name of every staging folder starts so (a hidden folder inside the run folder)."""

STAGING_MARKER = ".wmr-limit-staging"
"""The file inside a staging folder that makes it the tool's: a folder named like one but
without it (a user's) is never taken for one, never emptied, never removed."""

_MARKER_TEXT = (
    "wmr-limit writes a run here, then moves its files into the folder above; once no\n"
    "wmr-limit process runs, this folder is garbage ('wmr-limit replay --force' removes it).\n"
)


def _input_files(path: Path) -> list[Path]:
    return sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]


def file_sha256(path: Path) -> str:
    """SHA-256 of a file, or of a folder's files in name order (a rosbag2 folder)."""
    digest = hashlib.sha256()
    for file in _input_files(path):
        with file.open("rb") as handle:
            for block in iter(lambda: handle.read(1 << 20), b""):
                digest.update(block)
    return digest.hexdigest()


def input_state(path: Path) -> tuple[tuple[object, ...], ...]:
    """What changes when a log (each file of a rosbag2 folder) is written to: its files'
    sizes, modification and change times, and identities.  Equal before a replay and after
    the hash: the hash is of the bytes replayed.  Never raises (a file that cannot be
    examined shows as its error)."""
    try:
        files = _input_files(path)
    except OSError as err:
        return ((str(path), err.errno),)
    state: list[tuple[object, ...]] = []
    for file in files:
        try:
            info = file.stat()
        except OSError as err:
            state.append((str(file), err.errno))
            continue
        state.append(
            (str(file), info.st_size, info.st_mtime_ns, info.st_ctime_ns, info.st_ino, info.st_dev)
        )
    return tuple(state)


def make_staging_folder(out: Path) -> Path:
    """A new staging folder in ``out``, marked as the tool's (:data:`STAGING_MARKER`)."""
    stage = Path(tempfile.mkdtemp(prefix=STAGING_PREFIX, dir=out))
    try:
        (stage / STAGING_MARKER).write_text(_MARKER_TEXT, encoding="utf-8")
    except BaseException:
        with contextlib.suppress(OSError):
            (stage / STAGING_MARKER).unlink(missing_ok=True)
            stage.rmdir()
        raise
    return stage


def is_staging_folder(path: Path) -> bool:
    """Whether ``path`` is one of the tool's staging folders: named ``.wmr-partial-*``, a
    real folder (not a link), holding the :data:`STAGING_MARKER` file."""
    return (
        path.name.startswith(STAGING_PREFIX)
        and not path.is_symlink()
        and path.is_dir()
        and (path / STAGING_MARKER).is_file()
    )


def _tool_file(name: str) -> bool:
    """Whether a name in a staging folder is one the tool writes there: a run file, an
    atomic write's temporary (``.<name>.*.tmp``), the marker."""
    temporary = name.startswith(".") and name.endswith(".tmp")
    return name in RUN_FILES or name == STAGING_MARKER or temporary


def remove_staging_folder(path: Path) -> bool:
    """Remove a staging folder (:func:`is_staging_folder`) and the files the tool writes in
    it; True once it is gone.  A folder that holds anything else (not the tool's) is left
    as it is, whole."""
    if not is_staging_folder(path):
        return False
    try:
        entries = list(path.iterdir())
        if not all(_tool_file(e.name) and stat.S_ISREG(e.lstat().st_mode) for e in entries):
            return False
        for entry in sorted(entries, key=lambda e: e.name == STAGING_MARKER):  # marker last
            entry.unlink(missing_ok=True)
        path.rmdir()
    except OSError:
        return False
    return True


def is_tool_run(folder: Path) -> bool:
    """Whether ``folder`` holds a run this tool wrote: a ``run.json`` of wmr-limit's, or
    (a swap of runs stopped half-way by a kill) one of its staging folders."""
    try:
        info = json.loads((folder / "run.json").read_text(encoding="utf-8"))
        if isinstance(info, dict) and info.get("tool") == "wmr-limit":
            return True
    except (OSError, ValueError):
        pass
    try:
        return any(is_staging_folder(entry) for entry in folder.iterdir())
    except OSError:
        return False


def _options_dict(options: ReplayOptions) -> dict[str, Any]:
    return dataclasses.asdict(options)


_CSV_FORMATS = {"float": "%.9g", "bool": "%d", "text": "%s"}


def trace_csv_table(trace: Trace) -> CsvTable:
    """``trace.csv``'s header, columns and cell formats: floats ``"%.9g"`` (9 significant
    digits), flags ``0``/``1``, text as it is."""
    formats: list[str] = []
    for spec in trace_columns():
        if spec.optional and getattr(trace, spec.name) is None:
            continue
        formats += [_CSV_FORMATS[spec.kind]] * (len(trace.wheel_names) if spec.per_wheel else 1)
    names, columns = zip(*trace.columns(), strict=True)
    return CsvTable(",".join(names) + "\n", columns, tuple(formats))


def write_trace_csv(path: Path, trace: Trace, chunk: int = 512) -> None:
    """Write the trace (:func:`trace_csv_table`), ``chunk`` rows at a time.

    The rows are made by :func:`wmr_limit._csvtext.csv_rows`, which gives the bytes of
    per-cell %-formatting with numpy on whole blocks of rows (formatting one row at a time
    was a fifth of a long replay, issue 14); small blocks keep its arrays in the cache.
    (:func:`write_run` has them formatted by a helper process where that pays:
    :class:`_CsvRows`.)
    """
    with (
        atomic_path(path) as temporary,
        temporary.open("wb") as out,
        _CsvRows(out, trace_csv_table(trace), chunk=chunk) as rows,
    ):
        rows.finish()


_CSV_BLOCK = 4096
"""Rows of ``trace.csv`` the helper formats at a time (about 3 MB of text).  Each block costs
the feeding and draining threads a wait for the GIL (up to the switch interval, 5 ms),
fewer blocks more memory: on the one-hour log 2,048 rows had write_run wait 0.6-1.2 s for
the helper, 8,192 took the replay's peak RSS to 489-506 MB (4,096: 478-488)."""

_CSV_MAX_BLOCK_BYTES = 1 << 30
"""More text than this for one block is a garbled size (a block's is about 3 MB)."""


def _read_into(stream: Any, view: memoryview) -> bool:
    """Fill ``view`` from ``stream`` (a binary file); False where the stream ends first."""
    filled = 0
    while filled < len(view):
        count = stream.readinto(view[filled:])
        if not count:
            return False
        filled += count
    return True


class _CsvRows:
    """A CSV file's header and rows written into ``out``: the rows formatted by a helper
    process on another core (:mod:`wmr_limit._csvtext` run as a script) while this one
    writes other files, or here; the same bytes.

    Given ``helper`` (and rows), the helper starts when the ``with`` block is entered; one
    thread feeds it the columns a block of rows at a time, one writes its text into ``out``
    as it comes.  :meth:`finish` waits for them and formats here the blocks the helper did
    not give: it could not start, ended, sent a block whose rows are not the block's, or
    gave none for :data:`_HELPER_PATIENCE_S`.  A failed write (a full disk) comes out of
    :meth:`finish` as itself.  The block's end kills the helper and waits for both
    threads, so that nothing writes into ``out`` once it is closed.
    """

    def __init__(
        self,
        out: IO[bytes],
        table: CsvTable,
        *,
        chunk: int = 512,
        helper: bool = False,
        started: Callable[[], subprocess.Popen[bytes] | None] | None = None,
    ) -> None:
        self._started = started
        self._out = out
        self._table = table
        self._chunk = chunk
        rows = len(table.columns[0]) if table.columns else 0
        self._blocks = [
            (start, min(start + _CSV_BLOCK, rows)) for start in range(0, rows, _CSV_BLOCK)
        ]
        self._helper = helper and bool(self._blocks)
        self._process: subprocess.Popen[bytes] | None = None
        self._threads: list[threading.Thread] = []
        self.from_helper = 0  # blocks the helper formatted, in ``out`` (by the drainer)
        self._last_block = 0.0  # time.monotonic() of the helper's start or its last block
        self._failure: Exception | None = None  # the drainer's write

    def __enter__(self) -> _CsvRows:
        self._out.write(self._table.header.encode("utf-8"))
        if self._helper:
            self._out.flush()  # (the drainer writes after it)
            try:
                # Held back: an interrupt between the helper's (or a thread's) start and its
                # name being kept would leave it running past close().
                with signals_deferred():
                    self._process = self._take_helper()
                    if self._process is not None:
                        _widen_pipes(self._process)
                        self._last_block = time.monotonic()
                        _start_threads(self._threads, "wmr-limit-csv", self._feed, self._drain)
            except RuntimeError:  # "can't start new thread": formatted here instead
                self.close()
            except BaseException:
                self.close()
                raise
        return self

    def _take_helper(self) -> subprocess.Popen[bytes] | None:
        """The helper ``started`` gives (one started earlier, still running), else one
        started now."""
        process = self._started() if self._started is not None else None
        if process is not None and process.poll() is None:
            return process
        if process is not None:
            _end_process(process)
        return _start_helper(_csvtext.__file__)

    def finish(self) -> None:
        """Every row in ``out``: the helper's, then the rest formatted here."""
        drainer = self._threads[1] if len(self._threads) == 2 else None
        while drainer is not None and drainer.is_alive():
            waited = time.monotonic() - self._last_block
            if waited >= _HELPER_PATIENCE_S:
                # No block for so long: ended (the drainer's read then ends).
                self._end_helper()
                drainer.join()
                break
            drainer.join(_HELPER_PATIENCE_S - waited)
        self.close()
        if self._failure is not None:
            raise self._failure
        for start, stop in self._blocks[self.from_helper :]:
            columns = [column[start:stop] for column in self._table.columns]
            self._out.write(_csvtext.block_text(columns, self._table.formats, self._chunk))

    def _feed(self) -> None:
        process = self._process
        assert process is not None and process.stdin is not None
        try:
            with process.stdin as sink:
                pickle.dump((self._table.formats, self._chunk), sink, protocol=_PICKLE)
                for start, stop in self._blocks:
                    block = tuple(np.ascontiguousarray(c[start:stop]) for c in self._table.columns)
                    # Pickled whole, then written in one call: each of the write's system
                    # calls lets go of the GIL and must wait for it again (up to the
                    # switch interval, 5 ms, while this process formats commands.mcap).
                    sink.write(pickle.dumps(block, protocol=_PICKLE))
                pickle.dump(None, sink)
        # The helper ended (or was ended), or a text column holds what does not pickle:
        # formatted here.
        except Exception:
            pass

    def _drain(self) -> None:
        process = self._process
        assert process is not None and process.stdout is not None
        stream = process.stdout
        # One buffer for every block's text, grown to the largest: a new one a block, freed
        # on this thread, stayed in its malloc arena (peak RSS +10 MB for an hour's run).
        buffer = bytearray()
        try:
            for start, stop in self._blocks:
                head = _jsontext.read_exactly(stream, _csvtext.BLOCK_HEAD.size)
                if head is None:
                    return
                rows, size = _csvtext.BLOCK_HEAD.unpack(head)
                if rows != stop - start or size > _CSV_MAX_BLOCK_BYTES:
                    return  # (garbled: this block and the rest are formatted here)
                if len(buffer) < size:
                    buffer = bytearray(size)
                text = memoryview(buffer)[:size]
                if not _read_into(stream, text) or buffer.count(b"\n", 0, size) != rows:
                    return
                try:
                    self._out.write(text)
                except Exception as err:  # (finish raises it in the run's thread)
                    self._failure = err
                    return
                self.from_helper += 1
                self._last_block = time.monotonic()
        except (OSError, ValueError, MemoryError):  # (a garbled size asks for gigabytes)
            pass

    def _end_helper(self) -> None:
        process = self._process
        if process is not None:
            with contextlib.suppress(OSError):
                process.kill()

    def close(self) -> None:
        """End the helper and wait for both threads."""
        self._end_helper()
        process, self._process = self._process, None
        if process is not None:
            process.wait()
        while self._threads:
            self._threads.pop().join()
        if process is not None:
            _end_process(process)

    def __exit__(self, *exc: object) -> None:
        self.close()


_DIAGNOSTICS_BLOCK = 4096
"""Ticks of ``/wmr/limiter`` messages formatted at a time (about 4 MB of text)."""


def _diagnostic_columns(trace: Trace | TicksDone) -> _jsontext.Block:
    """The columns that the diagnostics and ``commands.csv`` give, in a block's order, of a
    trace or of the ticks the loop has done (the same names)."""
    return (
        trace.t,
        trace.feasible,
        trace.modified,
        trace.case,
        trace.icr_distance,
        trace.violation,
        trace.limiter_us,
        trace.steer_lo,
        trace.steer_hi,
        trace.steer_set,
        trace.vx_opt,
        trace.vy_opt,
        trace.omega_opt,
    )


def _diagnostic_blocks(result: ReplayResult) -> Iterator[_jsontext.Block]:
    """The trace's diagnostics columns, :data:`_DIAGNOSTICS_BLOCK` ticks at a time."""
    columns = _diagnostic_columns(result.trace)
    for start in range(0, result.trace.ticks, _DIAGNOSTICS_BLOCK):
        part = slice(start, start + _DIAGNOSTICS_BLOCK)
        yield tuple(column[part] for column in columns)


def _diagnostics(result: ReplayResult) -> Iterator[bytes]:
    """The ``/wmr/limiter`` message of every tick, as JSON bytes, formatted here
    (:func:`wmr_limit._jsontext.block_messages`, a block of ticks at a time).

    (``json.dumps`` per tick was a tenth of a long replay's time; formatting value by value
    with a Python function per float, half of the writing of commands.mcap, issue 14.)
    tests/test_run_diagnostics.py holds the message, value by value, against ``json.dumps``
    of the same dict.  A block at a time: a whole one-hour log's columns as text held about
    350 MB at once.
    """
    template = _jsontext.message_template(result.trace.wheel_names)
    return _format_blocks(template, _diagnostic_blocks(result))


def _format_blocks(template: str, blocks: Iterable[_jsontext.Block]) -> Iterator[bytes]:
    """The messages of ``blocks``, formatted in this process."""
    for block in blocks:
        yield from _jsontext.block_messages(template, block)


_HELPER_MIN_TICKS = 4 * _DIAGNOSTICS_BLOCK
"""Fewer ticks than this are formatted here: the helper's start (about 0.1 s) would cost
more than it saves."""

_HELPER_PATIENCE_S = 5.0
"""s to wait for the helper's next block (a block takes it about 0.05 s, its start 0.2 s);
then it is ended and the rest formatted here.  Short: a helper starved on a machine whose
every core is busy (it runs at the lowest priority) costs at most this once."""

_HELPER_AHEAD = 8
"""Blocks of messages the helper may have ready before they are written (about 32 MB)."""


# The helper: the formatter's own file run as the main module, with neither the current
# folder nor the file's (the package's modules would shadow the standard library's) on the
# path, and isolated from the user's Python environment variables and site folder.
_RUN_HELPER = (
    "import sys; sys.path[:] = [p for p in sys.path if p]; import runpy;"
    " runpy.run_path(sys.argv[1], run_name='__main__')"
)


def _start_threads(threads: list[threading.Thread], name: str, *targets: Any) -> None:
    """Start a daemon thread for each of ``targets``, each kept in ``threads`` as it starts
    (for the caller's close() to join), with SIGINT and SIGTERM held back: a thread started
    and not yet kept would outlive close().  RuntimeError where one cannot start."""
    with signals_deferred():
        for target in targets:
            thread = threading.Thread(target=target, name=name, daemon=True)
            thread.start()
            threads.append(thread)


def _end_process(process: subprocess.Popen[bytes]) -> None:
    """Kill a helper process (if it still runs), wait for it and close its pipes."""
    with contextlib.suppress(OSError):
        process.kill()
    process.wait()
    for stream in (process.stdin, process.stdout):
        if stream is not None:
            with contextlib.suppress(OSError, ValueError):
                stream.close()


def _start_helper(source: str | None) -> subprocess.Popen[bytes] | None:
    """A helper process: the module file ``source`` run as a script (:data:`_RUN_HELPER`),
    its standard input and output piped; None where there is no source file to run (a
    frozen or compiled package) or the system refuses to start it."""
    if not source or not source.endswith(".py"):
        return None
    try:
        return subprocess.Popen(
            [sys.executable, "-I", "-c", _RUN_HELPER, source],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
        )
    except OSError:
        return None


class _DiagnosticsHelper:
    """The diagnostics of :func:`_diagnostics`, formatted by a helper process on another core
    (:mod:`wmr_limit._jsontext` run as a script) while this one does other work; the same
    bytes.

    Two ways to use it: made from a finished ``result`` (formatting while this process
    writes the other files), or :meth:`fed_while_replaying` (:class:`DiagnosticsFeed`: given
    each block of ticks as the replay's loop finishes it, so that the formatting overlaps the
    loop; its frames come compressed, as they are kept until ``commands.mcap`` is written).
    A helper that cannot start, or that ends or sends something unreadable part-way, is
    replaced by formatting the remaining blocks here, so the messages are the same whatever
    it does.  One thread feeds it the blocks, one reads its frames into a queue (bounded when
    they are read as they come).  :meth:`close` (the ``with`` block's end) kills it and
    waits for it and both threads: it writes no file, and none of it outlives the run.
    """

    def __init__(self, result: ReplayResult, *, force: bool = False) -> None:
        self._setup(_jsontext.message_template(result.trace.wheel_names), compress=False)
        if force or self.pays(result):
            self._start()
        for block in _diagnostic_blocks(result):
            self.add(block)
        self.end()

    @classmethod
    def fed_while_replaying(cls, wheel_names: Sequence[str]) -> _DiagnosticsHelper:
        """A helper started now, given its blocks by :meth:`add` and :meth:`end`."""
        helper = cls.__new__(cls)
        helper._setup(_jsontext.message_template(wheel_names), compress=True)
        helper._start()
        return helper

    def _setup(self, template: str, *, compress: bool) -> None:
        self._template = template
        self._compress = compress
        self._blocks: list[_jsontext.Block] = []
        # Blocks, or bytes already pickled (while pumping), for the feeder.
        self._inbox: queue.SimpleQueue[_jsontext.Block | bytearray | None] = queue.SimpleQueue()
        self._frames: queue.Queue[_jsontext.Frame | None] = queue.Queue(
            0 if compress else _HELPER_AHEAD
        )
        self._decompressor: Any = None
        self._process: subprocess.Popen[bytes] | None = None
        self._threads: list[threading.Thread] = []
        self._ended = False
        # Fed while the loop runs: the pipes are served here, between the loop's blocks, by
        # non-blocking calls (_pump), and the threads start only at end().  (A thread woken
        # by its pipe asks for the GIL, which the compiled loop gives up only now and then,
        # sometimes inside a timed limiter call: 10-25 of an hour's calls took 4-8 ms.)
        self._pumping = False
        self._unsent = bytearray(pickle.dumps((template, compress), protocol=_PICKLE))
        self._received = bytearray()  # the helper's output read while pumping, not a frame yet
        self.from_helper = 0  # blocks the helper formatted (for the tests)
        self._rows_done = 0  # blocks whose commands.csv rows were written
        self._ready: collections.deque[_jsontext.Frame] = collections.deque()  # (rows written)
        self._distrusted = False

    @staticmethod
    def pays(result: ReplayResult) -> bool:
        """Whether a helper would finish sooner for ``result``: see :func:`_helper_pays`."""
        return _helper_pays(result.trace.ticks)

    def _start(self) -> None:
        if self._compress:
            try:
                import zstandard
            except ImportError:
                return  # formatted here instead
            self._decompressor = zstandard.ZstdDecompressor()
        self._process = _start_helper(_jsontext.__file__)
        if self._process is None:
            return  # formatted here instead
        wide = _widen_pipes(self._process) >= _PUMP_MIN_BYTES
        if self._compress and wide and _set_blocking(self._process, blocking=False):
            self._pumping = True
            self._pump()
        else:
            self._start_threads()

    def _start_threads(self) -> None:
        """The feeder (given what is not sent yet) and the drainer."""
        if self._unsent:
            self._inbox.put(self._unsent)  # (handed over, not copied)
            self._unsent = bytearray()
        try:
            _start_threads(self._threads, "wmr-limit-diagnostics", self._feed, self._drain)
        except RuntimeError:  # "can't start new thread": formatted here instead
            self.close()
        except BaseException:
            self.close()
            raise

    def _pump(self) -> None:
        """Send what the helper's input takes and read what its output holds, without
        waiting (pumping mode, between the loop's blocks)."""
        process = self._process
        assert process is not None and process.stdin is not None and process.stdout is not None
        try:
            while self._unsent:
                del self._unsent[: os.write(process.stdin.fileno(), self._unsent)]
        except BlockingIOError:
            pass
        except OSError:  # the helper ended: its blocks are formatted here
            self._unsent.clear()
            self._end_helper()
        try:
            while chunk := os.read(process.stdout.fileno(), _PIPE_BYTES):
                self._received += chunk
        except OSError:  # BlockingIOError: nothing more now; another: the drainer sees it
            pass
        for frame in _jsontext.take_frames(self._received):
            self._frames.put(frame)

    def add(self, block: _jsontext.Block) -> None:
        """The next block of ticks (to the helper, where there is one)."""
        if self._ended:
            raise ValueError("no block can be added after end()")
        self._blocks.append(block)
        if self._process is not None:
            if self._pumping:
                self._unsent += pickle.dumps(block, protocol=_PICKLE)
                self._pump()
            else:
                self._inbox.put(block)  # (pickled by the feeder: no copy waits here)

    @property
    def started(self) -> bool:
        """Whether a helper process was started, not closed, and has not ended before
        :meth:`end` (after it, a helper ends once it has sent every frame)."""
        process = self._process
        return process is not None and (self._ended or process.poll() is None)

    def stop_pumping(self) -> None:
        """Hand the pipes to the threads (the loop is done: nothing serves them between
        blocks any more)."""
        if self._pumping:
            self._pumping = False
            process = self._process
            if process is not None and _set_blocking(process, blocking=True):
                self._start_threads()
            else:
                self.close()  # (its pipes would not wait: formatted here)

    def end(self) -> None:
        """No more blocks."""
        if self._ended:
            return
        self._ended = True
        self.stop_pumping()
        self._inbox.put(None)

    def _feed(self) -> None:
        process = self._process
        assert process is not None and process.stdin is not None
        try:
            with process.stdin as sink:
                while (item := self._inbox.get()) is not None:
                    if isinstance(item, bytearray):
                        sink.write(item)
                    else:
                        pickle.dump(item, sink, protocol=_PICKLE)
                    sink.flush()
                pickle.dump(None, sink)
        except (OSError, ValueError):  # the helper ended (or was ended): formatted here
            pass

    def _drain(self) -> None:
        process = self._process
        assert process is not None and process.stdout is not None
        # The start of a frame read while pumping (its whole frames are queued already).
        stream = _Prefixed(bytes(self._received), process.stdout)
        self._received.clear()
        try:
            while (frame := _jsontext.read_frame(stream)) is not None:
                self._frames.put(frame)
        except (OSError, ValueError, MemoryError):  # (a garbled count asks for gigabytes)
            pass
        finally:
            self._frames.put(None)  # the end, however it came

    def write_ready_rows(self, rows_out: IO[bytes]) -> None:
        """Write to ``rows_out`` the ``commands.csv`` rows of the blocks whose frames are
        here already (after :meth:`end`), in order, and keep those frames without them:
        once a fed helper's loop is done that is nearly every block, and the rows (a fifth
        of what the frames hold, 10 MB an hour) are not kept while ``commands.mcap`` is
        written.  :meth:`messages` writes the rest."""
        if not self._ended:
            raise ValueError("write_ready_rows() before end(): the blocks are not all given")
        # Only the frames queued now: a helper formatting after the loop keeps sending, and
        # its frames (not compressed) are to be taken as they are written, not gathered.
        ready = self._frames.qsize() if self._trusted else len(self._blocks)
        while ready > 0 and self._rows_done < len(self._blocks):
            ready -= 1
            block = self._blocks[self._rows_done]
            rows = None
            if self._trusted:
                try:
                    frame = self._frames.get_nowait()
                except queue.Empty:
                    return
                rows = (
                    _jsontext.frame_rows(frame, len(block[0]), self._decompressor)
                    if frame
                    else None
                )
                if frame is None or rows is None:
                    self._distrust()
                else:
                    self._ready.append(frame._replace(rows=b""))
            self._write_rows(rows_out, block, rows)

    def messages(self, rows_out: IO[bytes] | None = None) -> Iterator[bytes]:
        """Every tick's message, in order (after :meth:`end`).  With ``rows_out``, each
        block's ``commands.csv`` rows not written by :meth:`write_ready_rows` are written
        there as its messages are taken (so all of them once the messages are all taken;
        :attr:`rows_written` counts the ticks)."""
        if not self._ended:
            raise ValueError("messages() before end(): the blocks are not all given")
        for index, block in enumerate(self._blocks):
            messages = rows = None
            wants_rows = rows_out is not None and index >= self._rows_done
            if self._trusted:
                frame = self._ready.popleft() if self._ready else self._next_frame()
                if frame is not None:
                    messages = _jsontext.frame_messages(frame, self._decompressor)
                    if wants_rows:
                        rows = _jsontext.frame_rows(frame, len(block[0]), self._decompressor)
                if messages is None or len(messages) != len(block[0]) or (wants_rows and not rows):
                    self._distrust()
                    messages = rows = None
                else:
                    self.from_helper += 1
            if rows_out is not None and wants_rows:
                self._write_rows(rows_out, block, rows)
            if messages is None:
                messages = _jsontext.block_messages(self._template, block)
            yield from messages

    @property
    def _trusted(self) -> bool:
        """Whether the blocks' frames are still taken from the helper."""
        return self._process is not None and not self._distrusted

    def _distrust(self) -> None:
        """For good: a helper that failed once is not trusted again, and is ended now rather
        than left formatting blocks nobody reads until the run's end."""
        self._distrusted = True
        self._ready.clear()
        self._end_helper()

    def _write_rows(self, rows_out: IO[bytes], block: _jsontext.Block, rows: bytes | None) -> None:
        """The next block's rows: the helper's (checked), else formatted here."""
        rows_out.write(rows if rows is not None else _jsontext.block_rows(block))
        self._rows_done += 1

    @property
    def rows_written(self) -> int:
        """Ticks whose ``commands.csv`` rows were written."""
        return sum(len(block[0]) for block in self._blocks[: self._rows_done])

    def _end_helper(self) -> None:
        process = self._process
        if process is not None:
            with contextlib.suppress(OSError):
                process.kill()

    def _next_frame(self) -> _jsontext.Frame | None:
        """The helper's next frame; None if it has none, or none within
        :data:`_HELPER_PATIENCE_S` (a stuck helper is ended, never waited for)."""
        try:
            return self._frames.get(timeout=_HELPER_PATIENCE_S)
        except queue.Empty:
            return None

    def close(self) -> None:
        """End the helper and both threads (at once; they only format)."""
        self._end_helper()
        process, self._process = self._process, None
        self._inbox.put(None)  # (a feeder still waiting for blocks ends)
        if process is not None:
            process.wait()
            for stream in (process.stdin, process.stdout):
                if stream is not None:
                    with contextlib.suppress(OSError, ValueError):
                        stream.close()
        while self._threads:
            with contextlib.suppress(queue.Empty):  # the drainer may wait on a full queue
                while True:
                    self._frames.get_nowait()
            self._threads[-1].join(timeout=0.1)
            if not self._threads[-1].is_alive():
                self._threads.pop()

    def __enter__(self) -> _DiagnosticsHelper:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


_PICKLE = pickle.HIGHEST_PROTOCOL


class _Prefixed:
    """A stream's ``read``, with ``prefix`` read first."""

    def __init__(self, prefix: bytes, stream: Any) -> None:
        self._prefix = memoryview(prefix)
        self._stream = stream

    def read(self, size: int) -> bytes:
        if self._prefix:
            taken, self._prefix = self._prefix[:size], self._prefix[size:]
            return bytes(taken)
        data: bytes = self._stream.read(size)
        return data


def _set_blocking(process: subprocess.Popen[bytes], *, blocking: bool) -> bool:
    """Make the helper's pipes block or not; False where the system cannot."""
    try:
        for stream in (process.stdin, process.stdout):
            assert stream is not None
            os.set_blocking(stream.fileno(), blocking)
    except (AttributeError, OSError, ValueError):
        return False
    return True


_PIPE_BYTES = 1 << 20
"""The helper's pipes, where the system lets them be widened (Linux; its default limit for
a user is 1 MiB): a block's pickle (about 0.3 MB) and a frame then pass in one system call."""

_PUMP_MIN_BYTES = _PIPE_BYTES
"""Pipes narrower than this (macOS's 64 KiB, a refused widening) are served by the threads
from the start: pumped between blocks, a block's pickle would take several blocks to pass."""


def _widen_pipes(process: subprocess.Popen[bytes]) -> int:
    """Widen the helper's pipes to :data:`_PIPE_BYTES` where the system allows it; the
    size of the smaller one after (0: not known).

    Why it matters: while the replay's loop runs, the pipes are served only between the
    loop's blocks (:meth:`_DiagnosticsHelper._pump`).  With the default 64 KiB a block's
    pickle did not fit, nor the frames of the blocks in between, and the helper, waiting on
    its pipes, had formatted a third of an hour's blocks when the loop ended; with 1 MiB,
    all of them.
    """
    try:
        import fcntl
    except ImportError:  # (Windows)
        return 0
    set_size = getattr(fcntl, "F_SETPIPE_SZ", None)  # Linux
    get_size = getattr(fcntl, "F_GETPIPE_SZ", None)
    if set_size is None or get_size is None:
        return 0
    sizes = []
    for stream in (process.stdin, process.stdout):
        if stream is not None:
            with contextlib.suppress(OSError, ValueError):
                fcntl.fcntl(stream.fileno(), set_size, _PIPE_BYTES)
            try:
                sizes.append(int(fcntl.fcntl(stream.fileno(), get_size)))
            except (OSError, ValueError):
                return 0
    return min(sizes, default=0)


class _BlockSums(NamedTuple):
    """What :func:`_holds` compares of a block: its tick count and, per column, its dtype,
    shape and the CRC-32 of its bytes (the texts as a list)."""

    ticks: int
    columns: tuple[object, ...]


def _block_sums(block: _jsontext.Block) -> _BlockSums:
    columns: list[object] = []
    for column in block:
        if isinstance(column, np.ndarray) and column.dtype != object:
            data = np.ascontiguousarray(column).data
            columns.append((column.dtype.str, column.shape, zlib.crc32(data)))
        else:
            columns.append([str(c) for c in column])
    return _BlockSums(len(block[0]), tuple(columns))


def _holds(given: Sequence[_BlockSums], columns: _jsontext.Block) -> bool:
    """Whether the blocks ``given`` were, one after another, exactly ``columns`` (a
    :data:`~wmr_limit._jsontext.Block` of the whole run), bit for bit (``-0.0`` is not
    ``0.0`` in the text), as they were when given: a block is the trace's own memory, so a
    value changed in place since is seen by its checksum."""
    start = 0
    for sums in given:
        if start >= len(columns[0]):
            return False
        stop = start + sums.ticks
        if _block_sums(tuple(column[start:stop] for column in columns)) != sums:
            return False
        start = stop
    return start == len(columns[0])


def _helper_pays(ticks: int) -> bool:
    """Whether a helper would finish sooner: a long enough run and a second CPU for it
    (:func:`~wmr_limit._cores.second_core_free`)."""
    return ticks >= _HELPER_MIN_TICKS and second_core_free(_usable_cpus())


class DiagnosticsFeed:
    """``commands.mcap``'s diagnostics formatted on another core while the replay's loop
    still runs (issue 14): give :meth:`add` as :func:`~wmr_limit.replay.replay`'s
    ``on_ticks``, then the feed to :func:`write_run`.

    The helper starts at the first block, where it pays (:func:`_helper_pays`: long enough,
    a second CPU, not a worker); otherwise, or where the blocks turn out not to be the
    result's, :func:`write_run` formats as without a feed: the same bytes either way.  Use
    it as a ``with`` block around the replay and the writing: its end ends the helper.
    """

    def __init__(self, wheel_names: Sequence[str]) -> None:
        self._wheel_names = tuple(wheel_names)
        self._helper: _DiagnosticsHelper | None = None
        self._declined = False
        self._sums: list[_BlockSums] = []  # each block's, as handed over (_holds)
        self._csv_helper: subprocess.Popen[bytes] | None = None

    def add(self, done: TicksDone) -> None:
        """The replay's ``on_ticks``: the block's diagnostics to the helper."""
        if self._declined:
            return
        if self._helper is None:
            if done.start != 0 or not _helper_pays(done.total):
                self._declined = True
                return
            # Held back: an interrupt between the helper's start and its name being kept
            # would leave it for the garbage collector to end.
            with signals_deferred():
                self._helper = _DiagnosticsHelper.fed_while_replaying(self._wheel_names)
        helper = self._helper
        block = _diagnostic_columns(done)
        self._sums.append(_block_sums(block))
        helper.add(block)
        if done.stop == done.total:  # the loop's last block: the threads take the pipes
            helper.stop_pumping()
            # trace.csv's helper starts now, its interpreter and numpy loading while the
            # trace is assembled and the log hashed (a start of 0.1-0.3 s that was the last
            # to end of write_run's work).
            with signals_deferred():
                self._csv_helper = _start_helper(_csvtext.__file__)

    def csv_helper(self) -> subprocess.Popen[bytes] | None:
        """``trace.csv``'s helper process, started when the loop's last block came (None:
        none); from now on the caller's to end (:class:`_CsvRows` takes it this way)."""
        process, self._csv_helper = self._csv_helper, None
        return process

    def helper_for(self, result: ReplayResult) -> _DiagnosticsHelper | None:
        """The helper holding ``result``'s diagnostics; None where there is none (not
        started, or its blocks are not those of ``result``'s ticks)."""
        helper = self._helper
        if helper is None:
            return None
        if (
            not helper.started  # (could not start, or ended: formatted as without a feed)
            or tuple(result.trace.wheel_names) != self._wheel_names
            or not _holds(self._sums, _diagnostic_columns(result.trace))
        ):
            # Ended now: it is not to format on beside write_run's own, nor to keep its
            # frames until the feed's end.
            self.close()
            return None
        helper.end()
        return helper

    def close(self) -> None:
        """End the helpers (if any, and not taken); the feed takes no more blocks."""
        helper, self._helper = self._helper, None
        self._declined = True
        if helper is not None:
            helper.close()
        process = self.csv_helper()
        if process is not None:
            _end_process(process)

    def __enter__(self) -> DiagnosticsFeed:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def write_run(
    out: Path,
    log: Path,
    reader: LogReader,
    result: ReplayResult,
    stats: LogStats,
    *,
    extra: dict[str, Any] | None = None,
    input_sha256: str | Callable[[], str] | None = None,
    diagnostics: DiagnosticsFeed | None = None,
) -> None:
    """Write a run folder (see the module docstring) into the existing folder ``out``.

    Every file is first written into a hidden staging folder inside ``out``; only when all
    are complete are they renamed into place, ``run.json`` last, over an earlier run's
    (which is put aside first and deleted after).  An interruption (Ctrl-C, SIGTERM, an
    error) removes the staging folder, so no output of the unfinished run appears and an
    earlier run stays as it was.  The renames happen all or none: SIGINT and SIGTERM are held
    back while they run (a signal that comes then is handled after the last, so the run is
    complete), and an error among them takes back the files already moved.

    Args:
        input_sha256: the SHA-256 of the bytes replayed, when the caller took it (and made
            sure the log did not change meanwhile), or a function that takes it (called
            while ``trace.csv``'s helper is waited for, before ``stats.json`` and
            ``run.json`` are written: it may add to ``stats``' and the result's warnings);
            None: hash ``log`` now.
        diagnostics: the feed that was the replay's ``on_ticks``, whose helper may have
            formatted the diagnostics already (the same bytes as without).

    Raises:
        OutputError: a file cannot be written (full, read-only, ...), or an earlier run's
            file is not a regular file; ``out`` is then as it was.
        LogReadError: ``log`` cannot be read to hash it.
    """
    if input_sha256 is None:
        try:
            input_sha256 = file_sha256(log)
        except OSError as err:
            raise LogReadError(f"cannot read the log to hash it: {err.strerror}", path=log) from err
    stage: Path | None = None
    try:
        # A signal between the folder's making and `stage` being set would leave it behind
        # (without its marker, even, which --force then never clears): held back until both.
        with signals_deferred():
            stage = make_staging_folder(out)
        with fsyncs_later():  # staged: seen only once published, after every fsync
            _write_files(stage, log, reader, result, stats, extra, input_sha256, diagnostics)
        with signals_deferred():
            _publish(stage, out)
            # The empty staging folder goes in the same block: a signal landing after it and
            # before the clean-up below had set its handlers left it beside the run.
            remove_staging_folder(stage)
            stage = None
    except OutputError as err:
        if isinstance(err.__cause__, OSError):
            raise OutputError(_write_failed(err.__cause__, out)) from err.__cause__
        raise
    except OSError as err:
        raise OutputError(_write_failed(err, out)) from err
    finally:
        if stage is not None:
            with signals_deferred():  # a second Ctrl-C must not cut the clean-up short
                remove_staging_folder(stage)


def _write_failed(err: OSError, out: Path) -> str:
    return os_error_message(err, out, what="cannot write the run") + (
        " (an earlier run in the folder is kept as it was)"
    )


def _publish(stage: Path, out: Path) -> None:
    """Rename the staged files into ``out``, ``run.json`` last; all of them or none.

    An earlier run's files first move into a staging folder of their own (``run.json``
    first: from then on the folder is plainly incomplete), and are deleted once the new run
    is in place; an error on the way takes the new files back out and the earlier ones back
    in.  (A kill half-way leaves the earlier files in that folder, which ``--force`` then
    clears.)

    Raises:
        OSError: a rename failed (everything is back as it was).
        OutputError: an earlier run's file is not a regular file (nothing was moved), or
            taking back failed (the message says where the earlier files are).
    """
    earlier = [name for name in RUN_FILES if os.path.lexists(out / name)]
    for name in earlier:
        mode = (out / name).lstat().st_mode
        if not stat.S_ISREG(mode):
            raise OutputError(
                f"{out / name}: is {file_kind(mode)}, not a file of a run; move it away, or"
                " write the run elsewhere"
            )
    optional = [name for name in OPTIONAL_OUTPUT_FILES if (stage / name).exists()]
    aside = make_staging_folder(out) if earlier else None
    put_aside: list[str] = []
    moved_in: list[str] = []
    try:
        # Each name is counted before its rename: an exception that lands between the two
        # (a Dask task's cancel can, at any bytecode) must still be undone by _take_back.
        for name in sorted(earlier, key=lambda n: n != "run.json"):  # run.json first
            assert aside is not None
            put_aside.append(name)
            (out / name).replace(aside / name)
        for name in (*optional, *OUTPUT_FILES):  # run.json is last in OUTPUT_FILES
            moved_in.append(name)
            (stage / name).replace(out / name)
    except BaseException as err:
        _take_back(out, aside, moved_in, put_aside, err)
        raise
    if aside is not None:
        remove_staging_folder(aside)


def _take_back(
    out: Path, aside: Path | None, moved_in: list[str], put_aside: list[str], err: BaseException
) -> None:
    """Undo a part-done :func:`_publish`: the new files out, the earlier ones back
    (``run.json`` last)."""
    try:
        for name in reversed(moved_in):  # run.json first
            (out / name).unlink(missing_ok=True)
        for name in reversed(put_aside):
            assert aside is not None
            if os.path.lexists(aside / name):  # (counted, but not yet renamed)
                (aside / name).replace(out / name)
    except OSError as failed:
        raise OutputError(
            f"{out}: {os_error_message(failed, what='cannot put the earlier run back')}; its"
            f" files are in {aside}: move them back into {out}"
        ) from err
    if aside is not None:
        remove_staging_folder(aside)


def _write_files(
    stage: Path,
    log: Path,
    reader: LogReader,
    result: ReplayResult,
    stats: LogStats,
    extra: dict[str, Any] | None,
    input_sha256: str | Callable[[], str],
    feed: DiagnosticsFeed | None,
) -> None:
    from wmr_limit.io import writers  # the MCAP writers pull in mcap; import when needed

    # The diagnostics' helper starts first (unless the replay's loop fed one already): it
    # imports while trace.csv is written.
    fed = feed.helper_for(result) if feed is not None else None
    with fed if fed is not None else _DiagnosticsHelper(result) as helper:
        trace = result.trace
        # MCAP log times are unsigned nanoseconds: a CSV log whose clock is negative there
        # is shifted to start at 0 (t in every file stays seconds since the log's start);
        # run.json says by how much.
        mcap_offset = -min(0, result.log_time_ns(0)) if trace.ticks else 0
        log_times = result.log_times_ns_array(mcap_offset)
        commands = np.column_stack([trace.vx_opt, trace.vy_opt, trace.omega_opt]).astype(np.float64)
        # trace.csv, the largest file, is formatted by a helper (where it pays) while the
        # commands files are written here; commands.csv's rows come with the diagnostics
        # (formatted by their helper, during the loop where it was fed).
        with (
            atomic_path(stage / "trace.csv") as trace_path,
            trace_path.open("wb") as trace_out,
            _CsvRows(
                trace_out,
                trace_csv_table(trace),
                helper=_helper_pays(trace.ticks),
                started=feed.csv_helper if feed is not None else None,
            ) as rows,
            atomic_path(stage / "commands.csv") as commands_path,
            commands_path.open("wb") as commands_out,
        ):
            commands_out.write(_jsontext.COMMANDS_CSV_HEADER)
            helper.write_ready_rows(commands_out)
            if reader.format in _ROS2_OUTPUT:
                encoding, topic, message_type = (
                    "ros2",
                    f"{reader.command_topic}_limited",
                    reader.command_type,
                )
            else:
                encoding, topic = "json", "/wmr/cmd_limited"
                message_type = "wmr_limit.ChassisCommand"
            writers.write_commands_mcap(
                stage / "commands.mcap",
                encoding=encoding,
                topic=topic,
                message_type=message_type,
                log_times_ns=log_times,
                commands=commands,
                diagnostics=helper.messages(commands_out),
            )
            if helper.rows_written != trace.ticks:  # (write_commands_mcap takes them all)
                raise ValueError(
                    f"commands.csv holds {helper.rows_written} of {trace.ticks} ticks' rows"
                )
            # Here, where trace.csv's helper is usually the last still formatting.
            digest = input_sha256() if callable(input_sha256) else input_sha256
            rows.finish()
    if reader.format == "wpilog":  # also as a data log, beside the input in AdvantageScope
        # On the input's clock (absolute log seconds), so that it lines up with the input.
        stamps = log_times.astype(np.float64)
        writers.write_commands_wpilog(stage / "commands.wpilog", stamps / 1e9, trace, result.robot)
    atomic_write_text(stage / "stats.json", json.dumps(json_value(stats), indent=2) + "\n")
    run_info = {
        "tool": "wmr-limit",
        "version": __version__,
        # What ran the ticks (limiter_us depends on it; the other values do not).
        "kernel": kernel_status().describe(),
        "input": {"path": str(log), "format": reader.format, "sha256": digest},
        "command_topic": reader.command_topic,
        "command_type": reader.command_type,
        "robot": robot_to_toml(result.robot),
        "options": _options_dict(result.options),
        "warnings": list(result.warnings),
        "time_base": "t is seconds since the log's first message, at log time start_time_ns",
        "start_time_ns": result.start_ns,
        "first_tick": result.first_tick,
        "commands_mcap_time_offset_ns": mcap_offset,
        "commands_mcap": _commands_mcap(reader.format, encoding, topic, message_type),
        **(extra or {}),
        "status": "complete",
    }
    atomic_write_text(stage / "run.json", json.dumps(json_value(run_info), indent=2) + "\n")


#: Input formats whose limited commands go into commands.mcap as ROS 2 messages.
_ROS2_OUTPUT = ("mcap-ros2", "rosbag2", "rosbag2-sqlite3", "ros1")
#: Of those, the ones wmr-limit does not write: the output is MCAP, and run.json says so.
_NOT_WRITTEN = {"rosbag2-sqlite3": "a rosbag2 sqlite3 bag", "ros1": "a ROS 1 bag"}


def _commands_mcap(format: str, encoding: str, topic: str, message_type: str) -> dict[str, str]:
    """run.json's description of commands.mcap (with a note when the input's container is
    not what it is written in)."""
    described = {"encoding": encoding, "topic": topic, "message_type": message_type}
    if format in _NOT_WRITTEN:
        described["note"] = (
            f"the input is {_NOT_WRITTEN[format]}; commands.mcap holds the limited commands as"
            f" ROS 2 {message_type} on {topic}, in MCAP (ros2 bag, Foxglove and rosbags read it)"
        )
    return described


@dataclasses.dataclass(frozen=True, slots=True)
class RunFolder:
    """A finished run folder, read back."""

    path: Path
    stats: LogStats
    info: dict[str, Any]
    robot: Robot

    def trace(self) -> Trace:
        """The trace, read from ``trace.csv`` (on demand: it can be large)."""
        import pandas as pd  # here: a replay never needs it, and it costs 70 MB of memory

        path = self.path / "trace.csv"
        try:
            frame = pd.read_csv(path)
            columns = {str(name): frame[name].to_numpy() for name in frame.columns}
            return Trace.from_columns(columns, self.robot.wheel_names)
        except KeyError as err:
            raise LogReadError(
                f"the trace has no column {err}; it was written for another robot or by another"
                " version: replay the log again with --force",
                path=path,
            ) from err
        except (OSError, ValueError) as err:
            raise LogReadError(f"cannot read the trace: {err}", path=path) from err


def is_run_folder(path: Path) -> bool:
    """Whether ``path`` is a run folder, complete or not: a folder with ``run.json`` or
    ``stats.json`` (:func:`load_run` reads it, or says why it is incomplete)."""
    return path.is_dir() and ((path / "run.json").exists() or (path / "stats.json").exists())


def load_run(path: Path) -> RunFolder:
    """Read a run folder written by :func:`write_run`.

    Raises:
        LogReadError: not a run folder, an incomplete one, or unreadable files.
    """
    info_path = path / "run.json"
    if not info_path.is_file():
        raise LogReadError(
            "not a complete run folder (no run.json); run 'wmr-limit replay LOG --out"
            f" {path} --force' again",
            path=path,
        )
    try:
        info = json.loads(info_path.read_text(encoding="utf-8"))
        stats = json.loads((path / "stats.json").read_text(encoding="utf-8"))
    except (OSError, ValueError) as err:
        raise LogReadError(f"cannot read the run: {err}", path=path) from err
    missing = (
        sorted(set(LogStats.__required_keys__) - set(stats)) if isinstance(stats, dict) else []
    )
    if not isinstance(stats, dict) or missing:
        raise LogReadError(
            f"stats.json is not a wmr-limit {__version__} statistics document"
            f"{' (no ' + ', '.join(missing[:3]) + ')' if missing else ''}; replay the log again"
            " with --force",
            path=path / "stats.json",
        )
    if info.get("status") != "complete":
        raise LogReadError("the run is incomplete; replay it again with --force", path=path)
    robot = parse_robot(tomllib.loads(info["robot"]), path=info_path)
    return RunFolder(path, cast(LogStats, stats), info, robot)


def trace_frame(trace: Trace) -> pd.DataFrame:
    """The trace as a DataFrame, columns in file order (as ``trace.csv`` holds them)."""
    import pandas as pd  # see RunFolder.trace

    frame: pd.DataFrame = pd.DataFrame(dict(trace.columns()))
    return frame


def region_at(
    trace: Trace, robot: Robot, time_s: float, state_source: str
) -> tuple[Region, StepResult]:
    """The feasible ICR region and the limiter's decision at the tick nearest ``time_s``.

    The wheel state is rebuilt from the trace: in ``sim`` mode the limited servo state of the
    tick before, in ``log`` mode the measured state (its rate by first difference).
    """
    if trace.ticks == 0:
        raise LogReadError("the trace has no ticks", path="trace")
    times = trace.t
    if not (times[0] - robot.period <= time_s <= times[-1] + robot.period):
        raise OutputError(
            f"`region` {time_s:g} s is outside the run ({times[0]:g} to {times[-1]:.3f} s, since"
            " the log's first message); pick a time inside"
        )
    k = int(np.argmin(np.abs(times - time_s)))
    n = len(robot.wheels)

    def row(values: FloatArray, index: int) -> tuple[float, ...]:
        return tuple(float(v) for v in values[index])

    if state_source == "log" and trace.steer_meas is not None and trace.drive_meas is not None:
        steer = row(trace.steer_meas, k)
        before = row(trace.steer_meas, k - 1) if k > 0 else steer
        rate = tuple((a - b) / robot.period for a, b in zip(steer, before, strict=True))
        state = WheelState(steer, rate, row(trace.drive_meas, k))
    elif k > 0:
        state = WheelState(
            row(trace.steer, k - 1), row(trace.steer_rate, k - 1), row(trace.drive, k - 1)
        )
    else:
        start = row(trace.steer_meas, 0) if trace.steer_meas is not None else (0.0,) * n
        state = WheelState(start, (0.0,) * n, (0.0,) * n)
    limiter = Limiter(robot)
    previous = (
        Twist(float(trace.vx_opt[k - 1]), float(trace.vy_opt[k - 1]), float(trace.omega_opt[k - 1]))
        if k > 0
        else None
    )
    # The limiter's input: the pilot's command when the replay was piloted.
    given = (
        (trace.vx_pilot, trace.vy_pilot, trace.omega_pilot)
        if trace.vx_pilot is not None
        and trace.vy_pilot is not None
        and trace.omega_pilot is not None
        else (trace.vx_des, trace.vy_des, trace.omega_des)
    )
    desired = Twist(float(given[0][k]), float(given[1][k]), float(given[2][k]))
    step = limit_command(limiter, desired, state, previous=previous)
    return limiter.region(state), step
