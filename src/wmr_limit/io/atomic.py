"""Atomic outputs: write to a temporary file beside the target, then rename; and the checks
every output path passes first.

A reader of the output folder sees either the complete old file, the complete new file, or
none; an interrupted run leaves only ``.*.tmp`` files, never a half-written file under the
final name.

An output never replaces what the tool may not own: :func:`output_file` refuses a target
that is an input (the same file, or inside an input folder, symbolic links resolved) or
that exists and is not a regular file (a device node, a FIFO, a folder); a symbolic link to a
regular file is written through (the link stays).  :func:`os_error_message` words an
:class:`OSError` as one line naming the path and what to do.
"""

from __future__ import annotations

import contextlib
import contextvars
import errno
import math
import os
import signal
import stat
import tempfile
import threading
from collections.abc import Iterable, Iterator, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from types import FrameType
from typing import Any, Protocol

import numpy as np

from wmr_limit.errors import OutputError

__all__ = [
    "CancelHold",
    "atomic_path",
    "atomic_write_text",
    "cancel_held_back_by",
    "file_kind",
    "fsyncs_later",
    "is_inside",
    "json_value",
    "make_folders",
    "os_error_message",
    "output_file",
    "real_path",
    "remove_folders",
    "signals_deferred",
]

#: What to do about an OSError, by errno; the default names the error only.
_FIXES = {
    errno.ENOSPC: "the file system is full: free some space or write elsewhere",
    errno.EDQUOT: "the disk quota is used up: free some space or write elsewhere",
    errno.EFBIG: "the file outgrew the file-size limit (ulimit -f?): raise it or write elsewhere",
    errno.EROFS: "the file system is read-only: write elsewhere, or remount it read-write",
    errno.EACCES: "permission denied: check the permissions, or write elsewhere",
    errno.EPERM: "not permitted: check the permissions, or write elsewhere",
    errno.ENAMETOOLONG: "the name is too long for the file system: choose a shorter path",
    errno.ELOOP: "the path has a symbolic link loop: fix or remove the link",
    errno.ENOENT: "a folder on the path does not exist: create it or fix the path",
    errno.ENOTDIR: "a part of the path is a file, not a folder: fix the path",
    errno.EISDIR: "that is a folder: give a file name",
    errno.EIO: "an I/O error: the disk (or the connection to it) failed; check the device",
    errno.EMFILE: "too many open files: raise the limit (ulimit -n) or use fewer --jobs",
    errno.ENFILE: "too many open files on the system: close some, or use fewer --jobs",
    errno.EXDEV: "the paths are on different file systems: write elsewhere",
    errno.EEXIST: "something is in the way on the path (a file where a folder should be?):"
    " fix the path",
    errno.EBUSY: "the file or folder is busy: try again when it is free",
    errno.ETXTBSY: "the file is busy: try again when it is free",
}


def os_error_message(err: OSError, path: Path | str | None = None, *, what: str = "") -> str:
    """One line for ``err``: ``<path>: <what>: <strerror>; <what to do>``.

    Args:
        err: the error.
        path: the path to name (default: the error's own file name, else ``?``).
        what: what was being done (``"cannot write the run"``), if worth saying.
    """
    where = path if path is not None else (err.filename if err.filename is not None else "?")
    reason = err.strerror or str(err)
    fix = _FIXES.get(err.errno or 0, "check the path and try again")
    doing = f"{what}: " if what else ""
    return f"{where}: {doing}{reason}; {fix}"


def real_path(path: Path | str) -> Path:
    """``path`` absolute with every symbolic link resolved, as far as it exists (never
    raises: a link loop is left for the write to report)."""
    return Path(os.path.realpath(path))


def is_inside(path: Path, folder: Path) -> bool:
    """Whether ``path`` is ``folder`` or lies under it (both already :func:`real_path`)."""
    return path == folder or folder in path.parents


def file_kind(mode: int) -> str:
    """What a ``st_mode`` is, in words (``"a FIFO (named pipe)"``)."""
    if stat.S_ISDIR(mode):
        return "a folder"
    if stat.S_ISCHR(mode):
        return "a character device"
    if stat.S_ISBLK(mode):
        return "a block device"
    if stat.S_ISFIFO(mode):
        return "a FIFO (named pipe)"
    if stat.S_ISSOCK(mode):
        return "a socket"
    if stat.S_ISLNK(mode):
        return "a symbolic link"
    return "not a regular file"


def output_file(
    target: Path | str, *, inputs: Iterable[Path | str] = (), option: str | None = None
) -> Path:
    """Check that an output may be written at ``target``; the path to write (symbolic links
    resolved, so that a link to a regular file is written through and stays a link).

    Args:
        target: where the output is asked for.
        inputs: the files and folders the command reads: ``target`` may not be one of them
            (the same file, hard links included), nor lie inside an input folder.
        option: the option that named ``target`` (``"junit"``), for the message.

    Raises:
        OutputError: ``target`` is an input or inside one, exists and is not a regular file,
            or cannot be examined (a link loop, a name too long).
    """
    target = Path(target)
    named = f"`{option}` {target}" if option else str(target)
    resolved = real_path(target)
    try:  # through the kernel's own resolution: /proc/self/fd/1 is what fd 1 is
        info: os.stat_result | None = target.stat()
    except (FileNotFoundError, NotADirectoryError):
        info = None  # (a file on the path where a folder should be: the write says so)
    except OSError as err:
        raise OutputError(os_error_message(err, named)) from err
    for source in inputs:
        source_path = real_path(source)
        same = resolved == source_path
        if not same and info is not None:
            with contextlib.suppress(OSError):
                same = os.path.samestat(info, source_path.stat())
        if same:
            raise OutputError(
                f"{named}: is the input {source}; writing it would destroy the input, give"
                " another file"
            )
        if source_path.is_dir() and is_inside(resolved, source_path):
            raise OutputError(
                f"{named}: is inside the input {source}; give a file outside the input"
            )
    stream = _process_file(target)
    if stream is not None:
        raise OutputError(
            f"{named}: leads to {stream}, a process's open file (a stream), not a regular file;"
            " give the path of a regular file"
        )
    if info is not None and not stat.S_ISREG(info.st_mode):
        kind = file_kind(info.st_mode)
        refusal = (
            "is a folder; give a file name in it"
            if stat.S_ISDIR(info.st_mode)
            else f"is {kind}, not a regular file; give the path of a regular file"
        )
        raise OutputError(f"{named}: {refusal}")
    return resolved


def _process_file(path: Path) -> Path | None:
    """The ``/proc/...`` path that ``path`` is or links to (``/proc/self/fd/1``: whatever
    standard output is), or None.  Such a file is a stream to write into, never one to
    replace."""
    current = Path(os.path.normpath(Path(path).absolute()))
    for _ in range(40):  # the kernel's limit on links followed
        if current.parts[:2] == ("/", "proc"):
            return current
        try:
            link = current.readlink()
        except OSError:
            break
        current = Path(os.path.normpath(current.parent / link))
    resolved = real_path(path)
    return resolved if resolved.parts[:2] == ("/", "proc") else None


@contextlib.contextmanager
def atomic_path(target: Path | str) -> Iterator[Path]:
    """Yield a temporary path in ``target``'s folder; rename it to ``target`` on success.

    On an exception (KeyboardInterrupt included) the temporary file is removed and
    ``target`` is left as it was.  A ``target`` that is a symbolic link to a regular file is
    written through; one that is not a regular file is refused (:func:`output_file`).

    Raises:
        OutputError: ``target`` is not a regular file, or an OSError while writing (chained:
            ``__cause__`` is the OSError), worded by :func:`os_error_message`.
    """
    target = output_file(target)
    created: list[Path] = []
    temporary: Path | None = None
    try:
        # A signal between a folder's or the temporary's making and its name being kept here
        # would leave it behind: held back until the clean-up below knows them.
        with signals_deferred():
            created = make_folders(target.parent)
            fd, name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
            temporary = Path(name)
            os.close(fd)
        yield temporary
        later = _LATER_FSYNCS.get()
        if later is None:
            _fsync_path(temporary)
        temporary.chmod(0o666 & ~_umask())  # mkstemp makes 0600; outputs get the usual mode
        temporary.replace(target)
        if later is not None:  # on the block's thread, while the next file is written
            later.fsync(target)
    except BaseException as err:
        with signals_deferred():  # a second Ctrl-C must not cut the clean-up short
            if temporary is not None:
                with contextlib.suppress(OSError):
                    temporary.unlink()
            remove_folders(created)
        if isinstance(err, OSError):
            what = "cannot create output file" if temporary is None else "cannot write"
            raise OutputError(os_error_message(err, target, what=what)) from err
        raise


class _LaterFsyncs:
    """The fsyncs of :func:`fsyncs_later`'s block: on one thread, each file's as soon as it
    is in place; :meth:`wait` for all of them."""

    def __init__(self) -> None:
        self._thread = ThreadPoolExecutor(1, thread_name_prefix="wmr-limit-fsync")
        self._pending: list[tuple[Path, Future[None]]] = []

    def fsync(self, path: Path) -> None:
        """fsync the file ``path`` on the thread (by its path: no descriptor crosses
        threads, and on Windows an open file could not have been renamed)."""
        self._pending.append((path, self._thread.submit(_fsync_path, path)))

    def wait(self) -> None:
        """Wait for every fsync; the first that failed, as :func:`atomic_path` words it."""
        pending, self._pending = self._pending, []
        self._thread.shutdown(wait=True)
        for target, done in pending:
            try:
                done.result()
            except OSError as err:
                raise OutputError(os_error_message(err, target, what="cannot write")) from err


def _fsync_path(path: Path) -> None:
    """Flush the file ``path`` to its device (opened for writing on Windows, whose fsync, a
    FlushFileBuffers, refuses a read-only handle)."""
    descriptor = os.open(path, os.O_RDWR if os.name == "nt" else os.O_RDONLY)
    try:
        os.fsync(descriptor)
    finally:
        os.close(descriptor)


# The block's fsyncs, for the atomic writes of the writers it calls (they take no such
# argument; a context variable, so that another thread's writes are not affected).
_LATER_FSYNCS: contextvars.ContextVar[_LaterFsyncs | None] = contextvars.ContextVar(
    "wmr_limit_later_fsyncs", default=None
)


@contextlib.contextmanager
def fsyncs_later() -> Iterator[None]:
    """Inside the block, :func:`atomic_path` renames a file into place before its data is on
    disk, and leaves the fsync to a thread that runs while the next file is written; the
    block's end waits for every fsync (OutputError for one that failed).  Only for files
    that nobody sees as outputs until after the block: a run's staging folder, published by
    renames once the block has ended (so a crash still never shows a run without its data).

    On this machine the fsyncs of a 10-minute run were 0.1 s of its 1.9 s of writing
    (issue 14).
    """
    later = _LaterFsyncs()
    token = _LATER_FSYNCS.set(later)
    try:
        yield
    except BaseException:
        with contextlib.suppress(OutputError):
            later.wait()  # (the files are being removed: only the threads matter now)
        raise
    else:
        later.wait()
    finally:
        _LATER_FSYNCS.reset(token)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write_text(target: Path | str, text: str) -> None:
    """Write ``text`` (UTF-8) to ``target`` atomically."""
    with atomic_path(target) as temporary:
        temporary.write_text(text, encoding="utf-8")


def json_value(value: Any) -> Any:
    """``value`` as plain JSON data: numpy arrays and scalars become Python lists and numbers,
    tuples lists, keys strings, and non-finite floats None (JSON has no NaN or infinity)."""
    if isinstance(value, dict):
        return {str(k): json_value(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_value(v) for v in value]
    if isinstance(value, np.ndarray):
        return json_value(value.tolist())
    if isinstance(value, np.generic):
        return json_value(value.item())
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


class CancelHold(Protocol):
    """What holds an asynchronous cancel back in a thread (see :func:`cancel_held_back_by`):
    ``hold()`` when a deferred block begins, ``release()`` when it ends, which raises the
    cancel that came meanwhile, if one did."""

    def hold(self) -> None: ...

    def release(self) -> None: ...


class _CancelGuard(threading.local):
    """A thread's :class:`CancelHold`, if any (see :func:`cancel_held_back_by`)."""

    def __init__(self) -> None:
        self.hold: CancelHold | None = None


# Per thread, not shared: the writers that must hold a cancel back cannot be told of it by
# their callers (the task runner is several layers up), so it is looked up here.
_CANCEL_GUARD = _CancelGuard()


@contextlib.contextmanager
def cancel_held_back_by(hold: CancelHold) -> Iterator[None]:
    """In the block, :func:`signals_deferred` in this thread also holds back an asynchronous
    cancel, by ``hold`` (a Dask task's watcher, :mod:`wmr_limit.fleet`): the cancel lands
    before or after a deferred block, as a signal does in the main thread."""
    guard = _CANCEL_GUARD
    previous, guard.hold = guard.hold, hold
    try:
        yield
    finally:
        guard.hold = previous


@contextlib.contextmanager
def _cancel_held_back() -> Iterator[None]:
    hold = _CANCEL_GUARD.hold
    if hold is None:
        yield
        return
    hold.hold()
    try:
        yield
    finally:
        hold.release()  # (raises a cancel that came while held)


@contextlib.contextmanager
def signals_deferred() -> Iterator[None]:
    """Hold SIGINT and SIGTERM back until the block ends, then handle each as it would have
    been (in the main thread; in another thread, where Python cannot set handlers, the
    asynchronous cancel of :func:`cancel_held_back_by` instead, if any).

    Used around the renames that publish a run folder, so that a Ctrl-C or a SIGTERM lands
    before the first rename or after the last, never between them; and around the making of
    a folder the tool must remove again on an interrupt, so that the signal lands before
    the folder exists or after its name is kept for the clean-up.  A signal mask would not
    do: a signal sent to the process goes to any thread that does not mask it, such as a
    BLAS worker thread.  A signal whose handler was set outside Python is left alone.
    """
    if threading.current_thread() is not threading.main_thread():
        with _cancel_held_back():
            yield
        return
    caught: list[int] = []

    def hold(signum: int, frame: FrameType | None) -> None:
        caught.append(signum)

    held: list[tuple[int, Any]] = []
    try:
        for signum in (signal.SIGINT, signal.SIGTERM):
            previous = signal.getsignal(signum)
            if previous is not None:
                held.append((signum, previous))
                signal.signal(signum, hold)
        yield
    finally:
        try:
            _restore_handlers(held)
        finally:
            _deliver(list(dict.fromkeys(caught)))


def _restore_handlers(handlers: Sequence[tuple[int, Any]]) -> None:
    """Put every handler back, even if a signal interrupts one of the calls."""
    if handlers:
        try:
            signal.signal(*handlers[0])
        finally:
            _restore_handlers(handlers[1:])


def _deliver(signals: Sequence[int]) -> None:
    """Raise each held signal in turn.  An exception a handler raises propagates once every
    signal has been delivered (if several handlers raise, the last one's, chained)."""
    if signals:
        try:
            signal.raise_signal(signals[0])
        finally:
            _deliver(signals[1:])


def make_folders(out: Path, attempts: int = 3) -> list[Path]:
    """Create ``out`` and its missing parents; the folders created, outermost first.

    A parent that vanishes meanwhile (another run of the same command made it, failed and
    removed it again) is made again, up to ``attempts`` times.
    """
    missing: list[Path] = []
    folder = out
    while not os.path.lexists(folder) and folder != folder.parent:
        missing.append(folder)
        folder = folder.parent
    created: list[Path] = []
    for folder in reversed(missing):
        try:
            folder.mkdir()
        except FileExistsError:
            continue  # made meanwhile by another process: not ours
        except FileNotFoundError as err:
            remove_folders(created)
            if attempts > 1:
                return make_folders(out, attempts - 1)
            raise OutputError(
                os_error_message(err, folder, what="cannot create the output folder")
            ) from err
        except OSError as err:
            remove_folders(created)
            raise OutputError(
                os_error_message(err, folder, what="cannot create the output folder")
            ) from err
        created.append(folder)
    return created


def remove_folders(created: Sequence[Path]) -> None:
    """Remove the folders :func:`make_folders` created, innermost first, each only if it is
    empty (one that is not stops it: its parents are not empty either)."""
    for folder in reversed(created):
        try:
            folder.rmdir()
        except OSError:
            return
