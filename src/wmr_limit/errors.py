"""Every error the library raises on purpose derives from :class:`WmrLimitError`.

Messages are built to be shown to a user as one line: they name the file (when there is
one), the place (key, row, topic, byte offset) and what to do about it.  The CLI maps
:class:`WmrLimitError` to exit code 2 and prints ``str(err)`` without a traceback.
"""

from __future__ import annotations

from pathlib import Path


class WmrLimitError(Exception):
    """Base class of all wmr-limit errors."""


class ConfigError(WmrLimitError):
    """A robot description or an option is invalid.

    Args:
        message: what is wrong and how to fix it.
        path: the file the value came from, if any.
        key: the dotted key of the offending value, if any.
    """

    def __init__(self, message: str, *, path: Path | str | None = None, key: str | None = None):
        self.path = None if path is None else Path(path)
        self.key = key
        where = []
        if self.path is not None:
            where.append(str(self.path))
        if key:
            where.append(f"key '{key}'")
        prefix = ": ".join(where)
        self.message = message
        super().__init__(f"{prefix}: {message}" if prefix else message)

    def __reduce__(self) -> tuple[object, ...]:  # picklable across --jobs worker processes
        return (_rebuild_config_error, (self.message, self.path, self.key))


class LogReadError(WmrLimitError):
    """A log cannot be read, or lacks what the replay needs.

    Args:
        message: what is wrong and how to fix it.
        path: the log file.
        where: the place in the file (row, topic, byte offset), if known.
    """

    def __init__(self, message: str, *, path: Path | str, where: str | None = None):
        self.path = Path(path)
        self.where = where
        prefix = f"{self.path}" + (f": {where}" if where else "")
        self.message = message
        super().__init__(f"{prefix}: {message}")

    def __reduce__(self) -> tuple[object, ...]:  # picklable across --jobs worker processes
        return (_rebuild_log_read_error, (self.message, self.path, self.where))


class OutputError(WmrLimitError):
    """An output cannot be written where it was asked for."""


class LimiterError(WmrLimitError):
    """The limiter was called with inputs it cannot use (wrong wheel count, non-finite values)."""


def _rebuild_config_error(message: str, path: Path | None, key: str | None) -> ConfigError:
    return ConfigError(message, path=path, key=key)


def _rebuild_log_read_error(message: str, path: Path, where: str | None) -> LogReadError:
    return LogReadError(message, path=path, where=where)
