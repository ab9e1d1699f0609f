"""Shared fixtures and hypothesis profiles."""

from __future__ import annotations

import errno
import os

import pytest
from hypothesis import HealthCheck, settings

_RELAXED = [HealthCheck.too_slow, HealthCheck.large_base_example, HealthCheck.data_too_large]
settings.register_profile("ci", max_examples=300, deadline=None, suppress_health_check=_RELAXED)
settings.register_profile("dev", max_examples=100, deadline=None, suppress_health_check=_RELAXED)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci" if os.environ.get("CI") else "dev"))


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
