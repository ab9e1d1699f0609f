"""Logs and run folders by URL: ``s3://``, ``gs://``, ``https://`` and any other fsspec protocol.

A location is a local :class:`~pathlib.Path` or a :class:`Url`.  :func:`location` tells them
apart: text with a scheme (``s3://bucket/bags/x.mcap``) is a :class:`Url`, except ``file://``,
which is the local path it names (so it keeps the local guarantees: renames are atomic);
anything else is a path.  fsspec is imported only when a :class:`Url` is used, and is part of
the ``fleet`` extra (``pip install 'wmr-limit[fleet]'``); each protocol needs its own package
as well (``s3fs``, ``gcsfs``, ``aiohttp`` for ``https``), which fsspec names when it is missing.

* Finding logs: :func:`find_urls` expands a URL as :func:`wmr_limit.batch.find_logs` expands a
  path: a glob's matches in name order, a rosbag2 folder (one with ``metadata.yaml``) as one
  log, any other folder as its ``.mcap`` and ``.csv`` files (not recursive).
* Reading: the work on a log by URL (:func:`replay_to_folder`, :func:`load_or_replay_stats`,
  :func:`compare_methods`, called by their namesakes in :mod:`wmr_limit.batch`) fetches it
  into a temporary folder of the process that does the work, works on the copy and removes
  it.  Messages and the run's ``run.json`` name the URL, not the copy.
* Writing: a run folder given by URL is written locally first, then published: uploaded into
  a hidden staging prefix ``<out>/.wmr-partial-<id>/`` beside the run, then moved into place
  file by file, ``run.json`` last, and the staging prefix removed.

What "atomic" means on an object store: a store has no rename of several objects at once, so
a reader listing ``<out>/`` while a run is published may see some of its files before
``run.json``.  Each object appears whole (a PUT is atomic), and ``run.json``, which says
``"status": "complete"``, appears last: a run folder without it is incomplete
(:func:`wmr_limit.run.load_run` refuses it, and ``wmr-limit stats`` says so).  An interrupted
or failed publish removes what it had moved, so a run is complete or absent, apart from a
``.wmr-partial-*`` prefix that a killed process (SIGKILL, a lost machine) can leave behind;
``--force`` removes those.  Replacing a run (``force``) removes the earlier run's
``run.json``, then its other files, once the new run is complete (written locally), just
before it is published: a replay that fails leaves the earlier run; a publish that fails
leaves neither, as a store cannot swap them.
"""

from __future__ import annotations

import dataclasses
import re
import tempfile
import uuid
from collections.abc import Iterator, Sequence
from contextlib import contextmanager, suppress
from pathlib import Path, PurePath, PurePosixPath
from typing import TYPE_CHECKING, Any
from urllib.parse import unquote, urlsplit

from wmr_limit.errors import OutputError, WmrLimitError
from wmr_limit.methods import Method
from wmr_limit.run import (
    OPTIONAL_OUTPUT_FILES,
    OUTPUT_FILES,
    STAGING_PREFIX,
    file_sha256,
    load_run,
    write_run,
)
from wmr_limit.stats import LogStats

if TYPE_CHECKING:
    from wmr_limit.batch import LogRequest, MethodRun, Progress

__all__ = [
    "FLEET_EXTRA",
    "Url",
    "compare_methods",
    "find_urls",
    "is_url",
    "load_or_replay_stats",
    "location",
    "replay_to_folder",
]

FLEET_EXTRA = "pip install 'wmr-limit[fleet]'"
"""How to install what the fleet features need (Dask, distributed, fsspec, pyarrow)."""

_SCHEME = re.compile(r"^[A-Za-z][A-Za-z0-9+.-]*://")
_GLOB_MAGIC = re.compile(r"[*?\[]")


class Url(str):
    """A location given as a URL fsspec opens (``s3://bucket/bags/x.mcap``), as the text given.

    A ``str``, so it pickles, prints and compares as its text; with the few properties of
    :class:`~pathlib.PurePath` that naming run folders needs (the query of an ``https`` URL
    is not part of its name).
    """

    __slots__ = ()

    @property
    def protocol(self) -> str:
        """The scheme, lower case: ``s3``, ``gs``, ``https``, ``memory``."""
        return self.split("://", 1)[0].lower()

    @property
    def name(self) -> str:
        """The last part of the path (``x.mcap``; a bucket's name for the bucket itself)."""
        parts = urlsplit(self)
        return PurePosixPath(unquote(parts.path)).name or parts.netloc

    @property
    def stem(self) -> str:
        """:attr:`name` without its suffix."""
        return PurePosixPath(self.name).stem

    @property
    def suffix(self) -> str:
        """The suffix of :attr:`name` (``.mcap``), or ``""``."""
        return PurePosixPath(self.name).suffix

    @property
    def folders(self) -> tuple[str, ...]:
        """The folders the named file or folder is in, outermost first: the host (a bucket)
        and the path's folders (``s3://b/x/y.mcap``: ``("b", "x")``)."""
        parts = urlsplit(self)
        return (parts.netloc, *PurePosixPath(unquote(parts.path)).parent.parts[1:])

    def __truediv__(self, other: str | PurePath) -> Url:
        """The URL of ``other`` inside this one, as ``Path / name`` is for paths."""
        return Url(f"{self.rstrip('/')}/{other}")


def is_url(text: str | PurePath) -> bool:
    """Whether ``text`` has a URL scheme (``s3://``, ``file://``, ...)."""
    return isinstance(text, str) and _SCHEME.match(text) is not None


def location(text: str | Path) -> Path | Url:
    """A local path, or a :class:`Url`: a ``file://`` URL is the local path it names.

    Raises:
        WmrLimitError: a ``file://`` URL of another machine (``file://host/path``).
    """
    if isinstance(text, Path) or not is_url(text):
        return Path(text)
    if text[:7].lower() == "file://":
        parts = urlsplit(text)
        if parts.netloc not in ("", "localhost"):
            raise WmrLimitError(
                f"{text}: a file:// URL of another machine ({parts.netloc}); give a local path,"
                " or the URL of a store every worker reaches"
            )
        return Path(unquote(parts.path))
    return Url(text)


# -- the file system behind a URL ---------------------------------------------------------


def _filesystem(url: Url) -> tuple[Any, str]:
    """fsspec's file system for ``url`` and the path in it (fsspec has no type hints: Any).

    Raises:
        WmrLimitError: fsspec, or the protocol's package, is not installed; an unknown protocol.
    """
    try:
        from fsspec.core import url_to_fs
    except ImportError as err:
        raise WmrLimitError(
            f"{url}: logs and outputs by URL need fsspec, part of the fleet extra: {FLEET_EXTRA}"
        ) from err
    try:
        fs, path = url_to_fs(url)
    except ImportError as err:
        raise WmrLimitError(
            f"{url}: the {url.protocol}:// protocol needs a package: {err}"
        ) from err
    except ValueError as err:
        raise WmrLimitError(
            f"{url}: fsspec does not know the protocol '{url.protocol}'; use s3://, gs://,"
            " https:// or a local path"
        ) from err
    return fs, str(path)


def _spelled_as(url: Url, path: str) -> tuple[str, str]:
    """The part of ``url`` before its first glob character, cut at a ``/``, and the same part
    of its file-system path ``path``: so that what a listing finds is spelled as ``url`` is."""
    magic_url, magic_path = _GLOB_MAGIC.search(url), _GLOB_MAGIC.search(path)
    if magic_url is None or magic_path is None:
        return url.rstrip("/"), path.rstrip("/")
    return url[: magic_url.start()].rsplit("/", 1)[0], path[: magic_path.start()].rsplit("/", 1)[0]


def _url_of(prefix: tuple[str, str], fs: Any, name: str) -> Url:
    """The URL of ``name``, a path fsspec listed, spelled as the URL ``prefix`` comes from."""
    url_prefix, path_prefix = prefix
    name = name.rstrip("/")
    if name.startswith(path_prefix + "/"):
        return Url(url_prefix + name[len(path_prefix) :])
    return Url(fs.unstrip_protocol(name))


def _failure(url: Url, doing: str, err: Exception) -> WmrLimitError:
    """One line for what a store answered (fsspec's back ends raise many kinds)."""
    if isinstance(err, FileNotFoundError):
        return WmrLimitError(f"{url}: no such file or folder; check the URL")
    if isinstance(err, PermissionError):
        return WmrLimitError(f"{url}: access denied while {doing}; check the credentials")
    text = " ".join(str(err).split()) or type(err).__name__
    return WmrLimitError(f"{url}: cannot {doing}: {text}")


# -- finding logs ---------------------------------------------------------------------------


def find_urls(
    url: Url, *, keep_runs: bool = False, suffixes: Sequence[str] = (".mcap", ".csv", ".wpilog")
) -> list[Url]:
    """The logs ``url`` stands for, as :func:`wmr_limit.batch.find_logs` finds them for a path.

    A glob (``s3://bucket/2026-12-*/*.mcap``) gives its matches in name order; a folder with
    ``metadata.yaml`` is one rosbag2 log; with ``keep_runs`` a run folder (one with
    ``run.json`` or ``stats.json``) stays as it is; any other folder stands for its files
    with one of ``suffixes`` (:data:`wmr_limit.batch.LOG_SUFFIXES`), not recursively.  A URL
    that names nothing is passed on: reading it says so.

    Raises:
        WmrLimitError: a pattern matches nothing, a folder holds no log, the store refused
            the listing.
    """
    fs, path = _filesystem(url)
    try:
        if _GLOB_MAGIC.search(path):
            matches = fs.glob(path, detail=True)
            if not matches:
                raise WmrLimitError(f"{url}: no file matches this pattern")
            entries = sorted((str(name), info) for name, info in matches.items())
        else:
            try:
                entries = [(path, fs.info(path))]
            except FileNotFoundError:
                return [url]
        found: list[Url] = []
        prefix = _spelled_as(url, path)
        for name, info in entries:
            here = Url(url) if name == path else _url_of(prefix, fs, name)
            if info.get("type") != "directory":
                found.append(here)
                continue
            listing = {PurePosixPath(str(p)).name: i for p, i in _listing(fs, name)}
            is_run = "run.json" in listing or "stats.json" in listing
            if is_run and not keep_runs:
                raise WmrLimitError(
                    f"{here}: a run folder (what `replay` writes), not a log; pass the log it"
                    " was made from (its run.json names it), or read the run with `stats`"
                )
            if "metadata.yaml" in listing or is_run:
                found.append(here)
                continue
            logs = sorted(
                n
                for n, i in listing.items()
                if i.get("type") == "file" and PurePosixPath(n).suffix in suffixes
            )
            if not logs:
                raise WmrLimitError(
                    f"{here}: folder has no logs ({', '.join(suffixes)}) and is no rosbag2 folder"
                )
            found += [here / n for n in logs]
        return found
    except WmrLimitError:
        raise
    except Exception as err:  # the store's own errors: network, credentials, throttling
        raise _failure(url, "list it", err) from err


def _listing(fs: Any, path: str) -> list[tuple[str, dict[str, Any]]]:
    return [(str(info["name"]), info) for info in fs.ls(path, detail=True)]


# -- reading a log by URL ---------------------------------------------------------------------


def fetch(url: Url, into: Path) -> Path:
    """Copy the log (a file, or a rosbag2 folder) at ``url`` into the folder ``into``.

    Raises:
        WmrLimitError: it does not exist, or the store refused it.
    """
    fs, path = _filesystem(url)
    target = into / (url.name or "log")
    try:
        # info, not isdir: an https file system answers isdir by downloading the page
        if fs.info(path).get("type") == "directory":
            fs.get(path.rstrip("/") + "/", str(target), recursive=True)
        else:
            fs.get(path, str(target))
    except Exception as err:
        raise _failure(url, "fetch it", err) from err
    if not target.exists():  # some stores answer an absent key with nothing, not an error
        raise WmrLimitError(f"{url}: no such file or folder; check the URL")
    return target


@contextmanager
def _relabelled(local: Path, url: Url) -> Iterator[None]:
    """Errors raised about the fetched copy ``local`` name ``url`` instead."""
    try:
        yield
    except WmrLimitError as err:
        text = str(err)
        if str(local) not in text:
            raise
        relabelled = text.replace(str(local), url)
        kind = OutputError if isinstance(err, OutputError) else WmrLimitError
        raise kind(relabelled) from err


def _relabel_all(texts: list[str], local: Path, url: Url) -> None:
    texts[:] = [text.replace(str(local), url) for text in texts]


@contextmanager
def _fetched(request: LogRequest) -> Iterator[LogRequest]:
    """The request with its log fetched (a request for a local log as it is)."""
    if not isinstance(request.log, Url):
        yield request
        return
    with tempfile.TemporaryDirectory(prefix="wmr-limit-fetch-") as folder:
        local = fetch(request.log, Path(folder))
        with _relabelled(local, request.log):
            yield dataclasses.replace(request, log=local)


def load_or_replay_stats(request: LogRequest) -> LogStats:
    """:func:`wmr_limit.batch.load_or_replay_stats` of a log or run folder by URL."""
    from wmr_limit.batch import load_or_replay_stats  # (batch imports this module)

    url = request.log
    assert isinstance(url, Url), "for a local log, call wmr_limit.batch.load_or_replay_stats"
    fs, path = _filesystem(url)
    try:
        root = path.rstrip("/")
        is_run = any(fs.exists(f"{root}/{name}") for name in ("run.json", "stats.json"))
    except Exception as err:
        raise _failure(url, "read it", err) from err
    if is_run:
        with tempfile.TemporaryDirectory(prefix="wmr-limit-fetch-") as folder:
            local = Path(folder) / (url.name or "run")
            local.mkdir()
            for name in ("run.json", "stats.json"):
                with suppress(FileNotFoundError):  # load_run says what is missing
                    _get(fs, f"{root}/{name}", local / name, url / name)
            with _relabelled(local, url):
                return load_run(local).stats
    with _fetched(request) as local_request:
        stats = load_or_replay_stats(local_request)
        assert isinstance(local_request.log, Path)
        _relabel_all(stats["warnings"], local_request.log, url)
        return stats


def _get(fs: Any, path: str, target: Path, url: Url) -> None:
    try:
        fs.get(path, str(target))
    except FileNotFoundError:
        raise
    except Exception as err:
        raise _failure(url, "fetch it", err) from err


def compare_methods(
    request: LogRequest, methods: Sequence[Method], *, keep_traces: bool = False
) -> list[MethodRun]:
    """:func:`wmr_limit.batch.compare_methods` of a log by URL."""
    from wmr_limit.batch import compare_methods

    with _fetched(request) as local_request:
        runs = compare_methods(local_request, methods, keep_traces=keep_traces)
        assert isinstance(local_request.log, Path) and isinstance(request.log, Url)
        for run in runs:
            _relabel_all(run.stats["warnings"], local_request.log, request.log)
        return runs


# -- writing a run folder by URL --------------------------------------------------------------


def replay_to_folder(
    request: LogRequest,
    out: Path | Url,
    *,
    force: bool = False,
    progress: Progress | None = None,
) -> LogStats:
    """:func:`wmr_limit.batch.replay_to_folder` where the log, the run folder or both are URLs.

    A local ``out`` is held as for a local log (:func:`wmr_limit.batch.claim_out_dir`) and
    written by :func:`~wmr_limit.run.write_run`; an ``out`` by URL is checked first, the run
    written into a temporary folder, the folder cleared of an earlier run (with ``force``),
    then the run published (see the module docstring).  ``run.json`` records the log's URL
    and the SHA-256 of what was fetched.

    Raises:
        OutputError: as :func:`wmr_limit.batch.prepare_out_dir`, for a URL too; the store
            refused the upload.
    """
    from wmr_limit.batch import claim_out_dir  # (batch imports this module)

    if isinstance(out, Url):
        _prepare_url_out(out, request.log, force=force, clear=False)
        with (
            _fetched(request) as local,
            tempfile.TemporaryDirectory(prefix="wmr-limit-run-") as folder,
        ):
            stats = _replay_into(local, request.log, Path(folder), progress)
            # An earlier run goes only once the new one is complete (a store cannot swap
            # them: from here until the publish ends, the folder holds neither).
            _prepare_url_out(out, request.log, force=force, clear=True)
            _publish_url(Path(folder), out)
        return stats
    with claim_out_dir(out, [], force=force), _fetched(request) as local:
        return _replay_into(local, request.log, out, progress)


def _replay_into(
    local: LogRequest, source: Path | Url, folder: Path, progress: Progress | None
) -> LogStats:
    """Replay the (local) log of ``local`` and write its run into ``folder``; ``run.json``
    names ``source``."""
    from wmr_limit.batch import replay_request

    log = local.log
    assert isinstance(log, Path)
    reader, result, stats = replay_request(local, progress=progress)
    digest = file_sha256(log)
    extra = None
    if isinstance(source, Url):
        _relabel_all(result.warnings, log, source)
        _relabel_all(stats["warnings"], log, source)
        extra = {"input": {"path": str(source), "format": reader.format, "sha256": digest}}
    write_run(folder, log, reader, result, stats, extra=extra, input_sha256=digest)
    return stats


def _staged(stage: Path) -> list[str]:
    """The files of the run in ``stage``, in the order they are put in place (run.json last)."""
    return [n for n in OPTIONAL_OUTPUT_FILES if (stage / n).exists()] + list(OUTPUT_FILES)


def _prepare_url_out(out: Url, log: Path | Url, *, force: bool, clear: bool) -> None:
    """:func:`wmr_limit.batch.prepare_out_dir` for a run folder by URL: checked, and with
    ``clear`` (and ``force``) emptied of an earlier run.

    Raises:
        OutputError: ``out`` is the log or inside it, is a file, or holds files and ``force``
            is not set; the store refused the listing or a removal.
    """
    if isinstance(log, Url) and (out.rstrip("/") + "/").startswith(log.rstrip("/") + "/"):
        raise OutputError(
            f"{out}: the output folder is the input or inside it; choose another `out`"
        )
    fs, path = _filesystem(out)
    try:
        if fs.isfile(path):
            raise OutputError(f"{out}: exists and is not a folder; choose another `out`")
        names = [PurePosixPath(p).name for p, _ in _listing(fs, path)] if fs.isdir(path) else []
        if not names:
            return
        if not force:
            raise OutputError(
                f"{out}: folder exists and is not empty; pass `force` to replace its run,"
                " or choose another `out`"
            )
        if not clear:
            return
        # run.json first: the earlier run is plainly incomplete from then on
        for name in (*reversed(OUTPUT_FILES), *OPTIONAL_OUTPUT_FILES):
            if name in names:
                fs.rm(f"{path.rstrip('/')}/{name}")
        for name in names:
            if name.startswith(STAGING_PREFIX):
                fs.rm(f"{path.rstrip('/')}/{name}", recursive=True)
    except OutputError:
        raise
    except Exception as err:
        raise OutputError(str(_failure(out, "prepare the output folder", err))) from err


def _publish_url(stage: Path, out: Url) -> None:
    """Upload the staged run into a staging prefix beside it, then move each file into place,
    ``run.json`` last; on any failure or interrupt, remove what was moved."""
    fs, path = _filesystem(out)
    root = path.rstrip("/")
    remote_stage = f"{root}/{STAGING_PREFIX}{uuid.uuid4().hex}"
    moved: list[str] = []
    names = _staged(stage)
    try:
        for name in names:
            fs.put_file(str(stage / name), f"{remote_stage}/{name}")
        for name in names:
            # Counted before the move: an interrupt inside or just after it (a store's move
            # is a copy, then a delete) must still take run.json back out.
            moved.append(f"{root}/{name}")
            fs.mv(f"{remote_stage}/{name}", f"{root}/{name}")
    except BaseException as err:
        for done in reversed(moved):
            with suppress(Exception):
                fs.rm(done)
        if isinstance(err, Exception) and not isinstance(err, WmrLimitError):
            raise OutputError(str(_failure(out, "write the run", err))) from err
        raise
    finally:
        with suppress(Exception):
            fs.rm(remote_stage, recursive=True)
