"""Shared fixtures and hypothesis profiles."""

from __future__ import annotations

import errno
import os
import signal

import pytest
from hypothesis import HealthCheck, settings

_RELAXED = [HealthCheck.too_slow, HealthCheck.large_base_example, HealthCheck.data_too_large]
settings.register_profile("ci", max_examples=300, deadline=None, suppress_health_check=_RELAXED)
settings.register_profile("dev", max_examples=100, deadline=None, suppress_health_check=_RELAXED)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci" if os.environ.get("CI") else "dev"))


def pytest_configure(config: pytest.Config) -> None:
    """Take SIGINT back where the suite was started with it ignored.

    A command started with ``&`` by a script (no job control) or under some CI runners
    starts with SIGINT ignored, and so does every process it starts; Python then leaves it
    ignored (it installs its KeyboardInterrupt handler only where SIGINT was not ignored at
    start), and the interrupt tests send SIGINT to runs that cannot hear it.  With a handler
    here, the processes the tests start begin with SIGINT at its default again (exec resets
    a caught signal, not an ignored one).  The tests check the tool's answer to an interrupt,
    not what it does when started with SIGINT ignored.
    """
    if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)


def refuse_flock(monkeypatch: pytest.MonkeyPatch) -> None:
    """A file system that cannot flock a folder (NFS, some FUSE file systems): a run's claim
    falls back to a lock file in the run folder (as it always does on Windows)."""
    fcntl = pytest.importorskip("fcntl", reason="Windows uses the lock file anyway")

    def refused(fd: int, operation: int) -> None:
        raise OSError(errno.ENOLCK, os.strerror(errno.ENOLCK))

    monkeypatch.setattr(fcntl, "flock", refused)


@pytest.fixture
def without_flock(monkeypatch: pytest.MonkeyPatch) -> None:
    """Runs claim their folders with a lock file (:func:`refuse_flock`)."""
    refuse_flock(monkeypatch)


@pytest.fixture(params=["flock", "lock file"])
def lock_mode(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> str:
    """Each way a run claims its folder: flock, and the lock file of :func:`refuse_flock`."""
    if request.param == "lock file":
        refuse_flock(monkeypatch)
    return str(request.param)
