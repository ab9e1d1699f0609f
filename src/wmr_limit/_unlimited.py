"""The unlimited pipeline on the second core, while this process runs the limited one.

A replay's two pipelines share nothing but their inputs: the unlimited one reads the log's
commands (and, piloted, the desired path made from them) and none of the limiter's answers
or the limited servo's states.  It is about a quarter of the per-tick loop's work (issue
14).  Where a second CPU is free and the replay is long (:func:`pays`), :class:`Helper`
starts a helper process that computes it (:func:`wmr_limit.replay.unlimited_record`, the
same code with the same inputs, so the same bits) while :func:`wmr_limit.ticks.run_loop`
runs only the limited pipeline here; :meth:`Helper.take` then copies the helper's series
into the loop's record.  Where the helper cannot start, fails, gives what is not the
series asked for, or takes too long, the unlimited pipeline is computed here after the
loop, as before: the record is the same either way.

The helper is this interpreter (``sys.executable``, isolated from the environment's
``PYTHON*`` variables) with this process's ``sys.path`` made absolute and this package's
folder in front (``''`` and relative entries may have found this package in a working
folder this process has left since), and it checks that it imported this package from the
same file before it computes anything: a helper that would run other code gives no answer.
Its standard input is an anonymous temporary file holding two pickles (the path and this
package's file, then the inputs): writing it costs no wait for the helper to start.  Its
standard output is another anonymous temporary file: :data:`HEAD`, then each series of
:data:`~wmr_limit.ticks.UNLIMITED_SERIES` as native doubles, in that order.  It never
touches a named file, so nothing is left if either process is killed.
"""

from __future__ import annotations

import contextlib
import io
import os
import pickle
import struct
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from wmr_limit._cores import second_core_free, usable_cpus
from wmr_limit.io.atomic import signals_deferred
from wmr_limit.limiter import WheelState
from wmr_limit.robot import Robot
from wmr_limit.servo import ServoConfig
from wmr_limit.ticks import PILOT_SERIES, UNLIMITED_SERIES, LoopRecord

__all__ = ["CPUS_BESIDE_A_WRITER", "HEAD", "MIN_TICKS", "Helper", "patience", "pays", "serve"]

MIN_TICKS = 30_000
"""Fewer ticks than this are computed here: the helper's start (its interpreter, numpy and
this package, 0.25-0.4 s) would cost about what it saves (5 minutes at 100 Hz)."""

HEAD = struct.Struct("=QQ" + "Q" * len(UNLIMITED_SERIES))
"""The helper's answer begins with the ticks, the unlimited servo's saturated ticks and the
number of doubles of each series (u64; native byte order, as the doubles: both processes
run on this machine)."""

CPUS_BESIDE_A_WRITER = 3
"""The CPUs a replay needs for the helper beside a writer fed while its loop runs: the
loop's, the writer's helper's (a run folder's diagnostics) and this helper's.  On two, the
helper and the writer's share one: measured on the hour, the loop went 1.3x faster and the
run folder was written no sooner (what the loop gained, the diagnostics left to format
after it lost)."""

WAIT_SHARE = 0.35
"""What computing the unlimited pipeline here takes, as a share of the limited loop's time
(about 24,000 of the 100,000 instructions a piloted tick of both pipelines: a third of the
76,000 of the limited one alone), rounded up; see :func:`patience`."""

WAIT_MARGIN_S = 0.1
"""Added to the wait after the loop (s): the helper's own start, about a quarter of a
second, is not part of the loop's time on the shortest replays it takes."""

_PACKAGE_INIT = os.path.realpath(Path(__file__).with_name("__init__.py"))
"""This package's ``__init__.py`` (the helper imports this one or gives nothing)."""
_EXIT_OTHER_PACKAGE = 3
_SERVE = (
    "import os, pickle, sys; path, package = pickle.load(sys.stdin.buffer);"
    " sys.path[:] = path; import wmr_limit;"
    f" os.path.realpath(wmr_limit.__file__) == package or sys.exit({_EXIT_OTHER_PACKAGE});"
    " from wmr_limit._unlimited import serve; serve()"
)
_PICKLE = pickle.HIGHEST_PROTOCOL


def patience(loop_seconds: float) -> float:
    """How long to wait for the helper once the loop has ended (s): about what computing its
    work here would take (:data:`WAIT_SHARE` of the loop's ``loop_seconds``, plus
    :data:`WAIT_MARGIN_S`).  A helper slower than that is ended and its work done here, so
    a stuck or starved helper costs at most about twice that work, never the replay's whole
    time over."""
    return WAIT_SHARE * max(loop_seconds, 0.0) + WAIT_MARGIN_S


def pays(ticks: int, *, beside_writer: bool = False) -> bool:
    """Whether the helper would finish the replay sooner: a long enough replay and a CPU of
    its own, beside a writer fed while the loop runs (``beside_writer``: a run folder's
    diagnostics, whose helper has the second core) a third one
    (:data:`CPUS_BESIDE_A_WRITER`)."""
    cpus = usable_cpus()
    return (
        ticks >= MIN_TICKS
        and second_core_free(cpus)
        and (not beside_writer or cpus >= CPUS_BESIDE_A_WRITER)
    )


class Helper:
    """The helper process computing one replay's unlimited pipeline; a context manager
    whose end kills it (if it still runs) and closes its answer."""

    def __init__(
        self, process: subprocess.Popen[bytes], answer: io.BufferedRandom, ticks: int
    ) -> None:
        self._process: subprocess.Popen[bytes] | None = process
        self._answer = answer
        self._ticks = ticks

    @classmethod
    def start(
        cls,
        robot: Robot,
        servo_config: ServoConfig,
        desired: np.ndarray[Any, np.dtype[np.float64]],
        initial: WheelState,
        piloted: bool,
    ) -> Helper | None:
        """Start the helper on these inputs (those of
        :func:`~wmr_limit.replay.unlimited_record`); None where it cannot start."""
        if not sys.executable:  # (an embedding application: no interpreter to start)
            return None
        answer = None
        process = None
        try:
            answer = tempfile.TemporaryFile()  # noqa: SIM115 (kept open: close() closes it)
            with tempfile.TemporaryFile() as inputs:
                # This package's folder first: a '' entry or a relative one may have found it
                # in a working folder this process has left since.
                path = [str(Path(_PACKAGE_INIT).parent.parent)]
                path += [
                    str(Path(entry).absolute()) for entry in sys.path if isinstance(entry, str)
                ]
                pickle.dump((path, _PACKAGE_INIT), inputs, protocol=_PICKLE)
                pickle.dump(
                    (robot, servo_config, desired, initial, piloted), inputs, protocol=_PICKLE
                )
                inputs.seek(0)
                # Held back until the process is named here, then delivered (at the end of
                # the block, still in this try): the except below ends the helper.
                with signals_deferred():
                    process = subprocess.Popen(
                        [sys.executable, "-I", "-c", _SERVE],
                        stdin=inputs,
                        stdout=answer,
                        stderr=subprocess.DEVNULL,
                    )
            return cls(process, answer, int(desired.shape[0]))
        except BaseException as err:
            # Anything that keeps the helper from starting (a full or read-only temp folder,
            # inputs that do not pickle) leaves the work here; an interrupt ends it, then goes on.
            if process is not None:
                with contextlib.suppress(OSError):
                    process.kill()
                process.wait()
            if answer is not None:
                answer.close()
            if isinstance(err, Exception):
                return None
            raise

    def take(self, record: LoopRecord, patience: float) -> int | None:
        """Wait up to ``patience`` s for the helper, then copy its series into ``record``'s
        (allocated, unfilled); the unlimited servo's saturated ticks, or None where it gave
        no complete answer for this replay (the series may then be partly written)."""
        process = self._process
        if process is None:
            return None
        try:
            if process.wait(timeout=patience) != 0:
                return None
        except subprocess.TimeoutExpired:
            return None
        answer = self._answer
        try:
            answer.seek(0)
            head = answer.read(HEAD.size)
            if len(head) != HEAD.size:
                return None
            ticks, saturated, *sizes = HEAD.unpack(head)
            if ticks != self._ticks:
                return None
            for name, size in zip(UNLIMITED_SERIES, sizes, strict=True):
                series = record.series[name]
                if size == 0 and name in PILOT_SERIES:  # (not piloted)
                    record.series[name] = series[:0]
                    continue
                if size != ticks * record.widths[name] or size > series.size:
                    return None
                view = series[:size].view(np.uint8).data
                if answer.readinto(view) != view.nbytes:
                    return None
            if answer.read(1):
                return None
        except (OSError, ValueError):
            return None
        return int(saturated)

    def close(self) -> None:
        """Kill the helper if it still runs, wait for it and close its answer."""
        process, self._process = self._process, None
        if process is not None:
            with contextlib.suppress(OSError):
                process.kill()
            process.wait()
        self._answer.close()

    def __enter__(self) -> Helper:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def serve() -> None:
    """The helper's main: the inputs from standard input, the answer to standard output."""
    from wmr_limit.replay import unlimited_record

    robot, servo_config, desired, initial, piloted = pickle.load(sys.stdin.buffer)
    record = unlimited_record(robot, servo_config, desired, initial, piloted)
    out = sys.stdout.buffer
    sizes = [record.series[name].size for name in UNLIMITED_SERIES]
    out.write(HEAD.pack(desired.shape[0], record.saturated_unlimited, *sizes))
    for name in UNLIMITED_SERIES:
        out.write(np.ascontiguousarray(record.series[name]).view(np.uint8).data)
    out.flush()
