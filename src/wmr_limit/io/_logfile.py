"""A log file opened once and read by many passes, and the lifecycle every reader shares
(private).

A reader opens its file (each file of a rosbag2 folder) once, when it is made, and keeps it
open until :meth:`ReaderFiles.close`.  Every pass over the log (a :meth:`samples` iteration,
:meth:`info`, format detection) reads through that one OS handle with its own stream from
:meth:`LogFile.stream` or :meth:`LogFile.text`, each keeping its own position, so passes may
run one after another or interleave without reopening the file or disturbing each other.
"""

from __future__ import annotations

import io
import os
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, TypeVar

if TYPE_CHECKING:
    from _typeshed import WriteableBuffer

__all__ = ["LogFile", "ReaderFiles"]

_R = TypeVar("_R", bound="ReaderFiles")
_BUFFER = 64 * 1024  # bytes read from the OS at a time


class LogFile:
    """One file opened for binary reading, shared by independent streams.

    Raises:
        OSError: the file cannot be opened (each caller words its own message).
    """

    def __init__(self, path: Path | str) -> None:
        self.path = Path(path)
        self._raw = io.FileIO(self.path, "r")

    @property
    def closed(self) -> bool:
        return self._raw.closed

    def size(self) -> int:
        """The file's current size in bytes (it may grow while a recorder writes it)."""
        return os.fstat(self._raw.fileno()).st_size

    def stream(self) -> io.BufferedReader:
        """A buffered binary stream over the file, at byte 0, with its own position."""
        return io.BufferedReader(_Window(self._raw), buffer_size=_BUFFER)

    def text(self) -> io.TextIOWrapper:
        """A text stream over the file, at its start: UTF-8 (a BOM skipped), newlines kept as
        they are (what the :mod:`csv` module needs), with its own position."""
        return io.TextIOWrapper(self.stream(), encoding="utf-8-sig", newline="")

    def close(self) -> None:
        """Release the OS handle (again: a no-op); open streams then raise ValueError."""
        self._raw.close()


class _Window(io.RawIOBase):
    """A read position of its own over a shared :class:`io.FileIO` (seek, then read)."""

    def __init__(self, raw: io.FileIO) -> None:
        super().__init__()
        self._raw = raw
        self._position = 0

    def readable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return True

    def fileno(self) -> int:
        return self._raw.fileno()

    def readinto(self, buffer: WriteableBuffer) -> int:
        self._raw.seek(self._position)
        count = self._raw.readinto(buffer) or 0
        self._position += count
        return count

    def seek(self, offset: int, whence: int = os.SEEK_SET) -> int:
        if whence == os.SEEK_SET:
            position = offset
        elif whence == os.SEEK_CUR:
            position = self._position + offset
        elif whence == os.SEEK_END:
            position = os.fstat(self._raw.fileno()).st_size + offset
        else:
            raise ValueError(f"invalid whence ({whence}, should be 0, 1 or 2)")
        if position < 0:
            raise OSError(f"negative seek position {position}")
        self._position = position
        return position

    def tell(self) -> int:
        return self._position


class ReaderFiles:
    """The open files of a reader, and its context-manager protocol.

    A subclass appends each :class:`LogFile` it opens to ``_open_files`` (and, should its
    ``__init__`` fail, calls :meth:`close` before re-raising, so nothing stays open).
    """

    _open_files: list[LogFile]
    #: Log time, integer ns, of the log's first message (see LogReader.start_ns).
    start_ns: int | None = None

    def close(self) -> None:
        """Close the log's files.  Attributes stay readable; reading raises ValueError."""
        for file in self._open_files:
            file.close()

    @property
    def closed(self) -> bool:
        return all(file.closed for file in self._open_files)

    def _check_open(self) -> None:
        if self.closed:
            raise ValueError(
                "the log is closed; read it inside 'with open_log(...) as log:' (or before"
                " log.close())"
            )

    def __enter__(self: _R) -> _R:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        self.close()
