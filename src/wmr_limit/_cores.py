"""How many CPUs this process may use, and whether a helper process may take the second.

Shared by the helpers that run beside a replay on another core: the formatters of a run
folder's files (:mod:`wmr_limit.run`) and the unlimited pipeline
(:mod:`wmr_limit._unlimited`).
"""

from __future__ import annotations

import multiprocessing
import os
import sys

__all__ = ["second_core_free", "usable_cpus"]


def usable_cpus() -> int:
    """The CPUs this process may run on (its affinity where the system has one)."""
    counter = getattr(os, "process_cpu_count", None)  # Python 3.13
    if counter is not None:
        return int(counter() or 1)
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


def second_core_free(cpus: int) -> bool:
    """Whether a helper process could have a CPU of its own: ``cpus`` (:func:`usable_cpus`)
    of at least two, this process not one of several replaying side by side (a worker of a
    pool or cluster, which keep every CPU busy already), and not a frozen app (whose
    executable is the app, not Python)."""
    return (
        cpus >= 2 and multiprocessing.parent_process() is None and not getattr(sys, "frozen", False)
    )
