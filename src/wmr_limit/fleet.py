"""Many logs on a Dask cluster: the scheduler back end of :func:`wmr_limit.batch.run_parallel`.

``run_parallel(work, items, scheduler=ADDRESS)`` runs one task per item on the
``dask.distributed`` cluster whose scheduler is at ``ADDRESS`` (``tcp://host:8786``), or on a
:class:`~distributed.LocalCluster` of this machine for ``"local"`` (one single-threaded worker
process per CPU, or ``jobs``).  It has the shape of the process back end: results in input
order, each as soon as it and those before it are done; a
:class:`~wmr_limit.errors.WmrLimitError` of one item is that item's result; any other
exception (a bug) propagates.  A task the cluster loses (its worker died more often than the
scheduler's ``allowed-failures``, 3 by default; the scheduler went away) is an error for its
item.

Dask and distributed are the optional ``fleet`` extra (``pip install 'wmr-limit[fleet]'``);
they are imported only here, only when a scheduler is asked for.  Every worker needs
wmr-limit installed, the same version as the client (checked when connecting), and must reach
the logs: local paths must name the same files on every machine (a shared mount), URLs
(:mod:`wmr_limit.urls`) are fetched by the worker that does the task.

Interrupts (Ctrl-C, SIGTERM, leaving the iteration early): the tasks not started are
cancelled, and the running ones are stopped: dask cannot stop a running task, so each task
watches a :class:`distributed.Event` named after the batch from a thread of its own and, when
the client sets it, raises an exception in the task's thread, which unwinds the work as an
interrupt does locally (a run being written removes its staged files).  A ``"local"``
cluster is then closed; its worker processes ignore SIGINT, which the terminal sends to the
whole process group, so that only the client decides how they end.
"""

from __future__ import annotations

import ctypes
import logging
import os
import threading
import time
import uuid
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import CancelledError
from contextlib import contextmanager
from typing import TYPE_CHECKING, Any, TypeVar

from wmr_limit import __version__
from wmr_limit.errors import ConfigError, WmrLimitError
from wmr_limit.io.atomic import cancel_held_back_by
from wmr_limit.urls import FLEET_EXTRA

if TYPE_CHECKING:
    from distributed import Client, Event, Future

__all__ = [
    "LOCAL",
    "TaskProgress",
    "dask_setup",
    "require_dask",
    "run_on_cluster",
]

A = TypeVar("A")
T = TypeVar("T")
TaskProgress = Callable[[int, int], None]
"""Called with (tasks done, tasks in all) while a batch runs on a cluster."""

LOCAL = "local"
"""The scheduler address that starts a LocalCluster on this machine."""

_POLL_S = 0.5
"""s between the client's looks at the tasks done (progress), and each task's looks at its
batch's cancel event (how long a finished task's watcher thread lingers at most)."""

_ARM_POLL_S = 0.001
"""s a watcher that found its batch cancelled waits for its task to arm itself."""

_CONNECT_S = 10.0
"""s to reach a scheduler."""

_WORKERS_S = 30.0
"""s to wait for the first worker of a cluster that has none yet."""


def require_dask() -> None:
    """Check that the fleet extra is installed.

    Raises:
        ConfigError: it is not (key ``scheduler``), with the command that installs it.
    """
    try:
        import distributed  # noqa: F401
    except ImportError as err:
        raise ConfigError(
            f"needs Dask, which is not installed ({err.name or err}); install the fleet"
            f" extra: {FLEET_EXTRA}",
            key="scheduler",
        ) from err


def run_on_cluster(
    work: Callable[[A], T],
    items: Sequence[A],
    *,
    scheduler: str,
    jobs: int | None = None,
    label: Callable[[A], object] = str,
    progress: TaskProgress | None = None,
) -> Iterator[T | WmrLimitError]:
    """``work(item)`` for every item, one task each on the cluster at ``scheduler``.

    ``work`` and the items must be picklable (as for the process back end), and importable
    on the workers.  ``jobs`` is the number of worker processes of a ``"local"`` cluster
    (default: one per CPU); a remote cluster has the workers it has.  ``progress`` is called
    from this thread as tasks finish.

    Raises:
        ConfigError: Dask is not installed; the scheduler cannot be reached or has no
            worker; a worker runs another version of wmr-limit; ``jobs`` with a remote
            scheduler.
    """
    require_dask()
    if not items:
        return
    with _connected(scheduler, jobs) as client:
        batch = uuid.uuid4().hex
        cancel = f"wmr-limit-cancel-{batch}"
        futures: list[Future[T | WmrLimitError] | None] = list(
            client.map(
                _cluster_task,
                items,
                key=[f"wmr-limit-{i}-{batch}" for i in range(len(items))],
                pure=False,
                work=work,
                cancel=cancel,
            )
        )
        done = _Done(len(items), progress)
        try:
            for future in futures if progress is not None else ():
                assert future is not None
                future.add_done_callback(done.one)
            for i, item in enumerate(items):
                future = futures[i]
                assert future is not None
                outcome = _outcome(future, item, label, done)
                futures[i] = None  # the cluster may forget the result now
                yield outcome
        except BaseException:
            _cancel(client, cancel, [f for f in futures if f is not None])
            raise


class _Done:
    """Tasks done, counted as they finish (in the client's callback thread), reported to
    ``progress`` from the thread that iterates."""

    def __init__(self, total: int, progress: TaskProgress | None) -> None:
        self.total = total
        self.progress = progress
        self.count = 0
        self.reported = -1
        self.lock = threading.Lock()

    def one(self, future: object) -> None:
        with self.lock:
            self.count += 1

    def report(self) -> None:
        count = min(self.count, self.total)
        if self.progress is not None and count != self.reported:
            self.reported = count
            self.progress(count, self.total)


def _outcome(
    future: Future[T | WmrLimitError], item: A, label: Callable[[A], object], done: _Done
) -> T | WmrLimitError:
    """The task's result; while it runs, and when it is there, progress."""
    from distributed import KilledWorker

    try:
        if done.progress is None:
            return future.result()
        while True:
            try:
                outcome = future.result(timeout=_POLL_S)
            except TimeoutError:
                done.report()
            else:
                done.report()
                return outcome
    except KilledWorker as err:
        return WmrLimitError(
            f"{label(item)}: every worker that ran this log died (killed, or out of"
            f" memory?) and it was not finished ({' '.join(str(err).split())}); run it alone"
            " without `scheduler` to see any error"
        )
    except (CancelledError, OSError) as err:  # the scheduler went away, or cancelled it
        return WmrLimitError(
            f"{label(item)}: the cluster lost this task ({type(err).__name__}: {err});"
            " check the scheduler and run the batch again"
        )


def _cancel(client: Client, cancel: str, futures: Sequence[Future[Any]]) -> None:
    """Stop the batch: the tasks not started are cancelled, then the running ones see the
    event and unwind (in this order, so that a worker does not start a queued task in the
    place of one that unwinds)."""
    from distributed import Event

    try:
        client.cancel(list(futures), force=True)
        Event(cancel, client=client).set()
    except Exception:  # the scheduler is gone: nothing left to stop
        pass


# -- connecting ---------------------------------------------------------------------------------


@contextmanager
def _connected(scheduler: str, jobs: int | None) -> Iterator[Client]:
    from distributed import Client, LocalCluster

    if scheduler == LOCAL:
        workers = (os.cpu_count() or 1) if jobs is None else jobs
        if workers < 1:
            raise ConfigError(f"must be at least 1, got {workers}", key="jobs")
        cluster = LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            dashboard_address=":0",  # any free port: 8787 may be another cluster's
            silence_logs=logging.CRITICAL,
            preload=["wmr_limit.fleet"],  # dask_setup: the workers ignore SIGINT
        )
        try:
            with Client(cluster) as client:
                yield client
        finally:
            cluster.close()
        return
    if jobs is not None:
        raise ConfigError(
            "sets the processes of this machine; a cluster's scheduler has the workers that"
            " joined it (start more with 'dask worker ADDRESS'), or use `scheduler` local",
            key="jobs",
        )
    try:
        client = Client(scheduler, timeout=_CONNECT_S)
    except (OSError, TimeoutError, ValueError) as err:
        raise ConfigError(
            f"{scheduler}: cannot reach a Dask scheduler there ({' '.join(str(err).split())});"
            " start one with 'dask scheduler' and pass its address (tcp://HOST:8786), or"
            " pass local",
            key="scheduler",
        ) from err
    with client:
        _check_workers(client, scheduler)
        yield client


def _check_workers(client: Client, scheduler: str) -> None:
    try:
        client.wait_for_workers(1, timeout=_WORKERS_S)
    except TimeoutError as err:
        raise ConfigError(
            f"{scheduler}: no worker joined this scheduler within {_WORKERS_S:g} s; start"
            f" workers with 'dask worker {scheduler}'",
            key="scheduler",
        ) from err
    try:
        versions: dict[str, str] = client.run(_worker_version)
    except Exception as err:
        raise ConfigError(
            f"{scheduler}: a worker cannot run wmr-limit ({type(err).__name__}: {err});"
            f" install wmr-limit {__version__} on every worker",
            key="scheduler",
        ) from err
    for address, version in sorted(versions.items()):
        if version != __version__:
            raise ConfigError(
                f"{scheduler}: the worker {address} runs wmr-limit {version}, this is"
                f" {__version__}; install the same version on every worker",
                key="scheduler",
            )


def _worker_version() -> str:
    return __version__


def dask_setup(worker: object) -> None:
    """Run by each worker of a ``"local"`` cluster as it starts (a Dask preload): SIGINT,
    which the terminal sends to every process of the group on Ctrl-C, is for the client."""
    import signal

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)


# -- one task on a worker -----------------------------------------------------------------------


class _Cancelled(BaseException):
    """Raised in a task's thread when its batch is cancelled, to unwind the task."""


def _cluster_task(item: A, *, work: Callable[[A], T], cancel: str) -> T | WmrLimitError:
    """``work(item)`` on a worker; an error of the library is the result; the batch's cancel
    event stops it (see the module docstring)."""
    from distributed import Event, get_client

    event = Event(cancel, client=get_client())
    try:
        return _stoppable(event, lambda: work(item))
    except WmrLimitError as err:
        return err


class _Watch:
    """What a task and its watcher share, under ``lock``: whether the task is ``armed`` (inside
    the part of :func:`_stoppable` that catches the cancel), whether it is ``done``, how many
    deferred blocks it is in (``held``) and whether a cancel waits for their end
    (``pending``).  Also the task's :class:`~wmr_limit.io.atomic.CancelHold`."""

    __slots__ = ("armed", "done", "held", "lock", "pending")

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.armed = False
        self.done = False
        self.held = 0
        self.pending = False

    def hold(self) -> None:
        with self.lock:
            self.held += 1

    def release(self) -> None:
        with self.lock:
            self.held -= 1
            fire = self.pending and not self.held and self.armed
            if fire:
                self.pending = False
        if fire:
            raise _Cancelled


def _stoppable(event: Event, call: Callable[[], T]) -> T | WmrLimitError:
    """``call()``, stopped by :class:`_Cancelled` raised in this thread once ``event`` is set.

    The watcher raises at most once, holding the lock, and only while the task is armed and
    outside every deferred block; the task arms itself under the same lock inside the ``try``
    that catches the cancel, and disarms itself and drops a raise still pending when
    ``call`` ends, so the exception lands inside this function or not at all, never in the
    worker's own code (nor in this thread's start of the watcher: with the event set before
    the task began, it once landed in ``Thread.start`` and escaped).  A cancel that comes
    while ``call`` is inside a :func:`~wmr_limit.io.atomic.signals_deferred` block is raised
    by the block's end instead (the lock is never held across a block: a cancel landing
    just as a block began once left it held, and the task waited for it for ever).
    """
    target = threading.get_ident()
    watch = _Watch()

    def watcher() -> None:
        try:
            while True:
                cancelled = event.wait(timeout=_POLL_S)
                with watch.lock:
                    if watch.done:
                        return
                    if cancelled and watch.armed:
                        if watch.held:
                            watch.pending = True  # raised by the block's end
                        else:
                            _raise_in(target, _Cancelled)
                        return
                if cancelled:  # before the task armed itself: in a moment
                    time.sleep(_ARM_POLL_S)
        except Exception:  # the scheduler is gone: nothing will cancel
            pass

    threading.Thread(target=watcher, name="wmr-limit-cancel", daemon=True).start()
    try:
        try:
            with watch.lock:
                watch.armed = True
            with cancel_held_back_by(watch):  # not inside a make-then-clean-up window
                return call()
        finally:
            with watch.lock:
                watch.armed = False
                watch.done = True
            _raise_in(target, None)
    except _Cancelled:
        return WmrLimitError("cancelled: the batch was interrupted")


def _raise_in(thread_id: int, exception: type[BaseException] | None) -> None:
    """Raise ``exception`` in the thread ``thread_id`` at its next bytecode; None drops a
    pending one (CPython's ``PyThreadState_SetAsyncExc``)."""
    argument = None if exception is None else ctypes.py_object(exception)
    ctypes.pythonapi.PyThreadState_SetAsyncExc(ctypes.c_ulong(thread_id), argument)
