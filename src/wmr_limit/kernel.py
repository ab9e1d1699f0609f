"""Which kernel runs: the core modules compiled by mypyc, or the same source as plain Python.

The kernel is :data:`KERNEL_MODULES`: the paper's method (kinematics, steering windows, the
region, the limiter), the servo model, the pilot and the replay's per-tick loop.  At install
time ``setup.py`` compiles them with mypyc (when it and a C compiler are there) into
extension modules beside their ``.py`` files and records each source's SHA-256 in
``_kernel_build.json``.  Both paths compute the same bits: the sources are compiled
unchanged, with IEEE float arithmetic and no fused multiply-add contraction.

On ``import wmr_limit`` (:func:`select_kernel`, once) the compiled kernel is used unless

* ``WMR_LIMIT_PURE_PYTHON=1`` is set (quietly: the user asked);
* it was not built (no mypyc or no C compiler at install time), or
* its sources changed since it was built (an editable install after an edit);

in the last two cases with one :class:`KernelWarning`.  Where a compiled module is present but
not wanted, a finder on ``sys.meta_path`` loads the ``.py`` source instead: Python's own
import prefers an extension module to a source file of the same name.
"""

from __future__ import annotations

import hashlib
import importlib.abc
import importlib.machinery
import importlib.util
import json
import os
import sys
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType

__all__ = [
    "KERNEL_MODULES",
    "PURE_PYTHON_VARIABLE",
    "KernelStatus",
    "KernelWarning",
    "kernel_status",
    "select_kernel",
]

#: The modules of ``wmr_limit`` that make up the compiled kernel (the same tuple is in
#: ``setup.py``, which cannot import the package it builds).
KERNEL_MODULES = ("kinematics", "limits", "region", "limiter", "servo", "pilot", "ticks")
#: Set to ``1`` to run the pure-Python source even where the compiled kernel is built.
PURE_PYTHON_VARIABLE = "WMR_LIMIT_PURE_PYTHON"
_BUILD_INFO = "_kernel_build.json"
_PACKAGE = __name__.rpartition(".")[0]


class KernelWarning(RuntimeWarning):
    """The compiled kernel is not used though it was not asked to be left out."""


@dataclass(frozen=True)
class KernelStatus:
    """Which kernel this process runs.

    Attributes:
        compiled: True when the mypyc-compiled modules are used.
        reason: why the pure-Python source runs ("" when compiled).
        requested: True when pure Python was asked for (``WMR_LIMIT_PURE_PYTHON=1``).
    """

    compiled: bool
    reason: str = ""
    requested: bool = False

    def describe(self) -> str:
        """One phrase for ``--version`` and the run's metadata."""
        if self.compiled:
            return "compiled kernel (mypyc)"
        return f"pure-Python kernel ({self.reason})"


class _SourceFinder(importlib.abc.MetaPathFinder):
    """Finds the kernel's modules as ``.py`` source, ahead of their compiled twins; it also
    keeps the decision (:func:`kernel_status` reads it, so the sources are hashed once)."""

    def __init__(self, directory: Path, names: Sequence[str], status: KernelStatus) -> None:
        self._directory = directory
        self._names = {f"{_PACKAGE}.{name}": name for name in names}
        self.status = status

    def find_spec(
        self,
        fullname: str,
        path: Sequence[str] | None = None,
        target: ModuleType | None = None,
    ) -> importlib.machinery.ModuleSpec | None:
        name = self._names.get(fullname)
        if name is None:
            return None
        return importlib.util.spec_from_file_location(fullname, self._directory / f"{name}.py")


def _compiled_files(directory: Path, name: str) -> list[Path]:
    return [
        directory / f"{name}{suffix}"
        for suffix in importlib.machinery.EXTENSION_SUFFIXES
        if (directory / f"{name}{suffix}").exists()
    ]


def _why_not_compiled(directory: Path) -> str:
    """ "" if the built kernel matches the sources beside it, else why it cannot be used."""
    try:
        info = json.loads((directory / _BUILD_INFO).read_text(encoding="utf-8"))
        recorded: dict[str, str] = info["sources"]
        group: str = info["group"]
    except FileNotFoundError:
        return "not built: no mypyc or no C compiler at install time"
    except (OSError, ValueError, KeyError, TypeError) as err:
        return f"its build record {directory / _BUILD_INFO} is unreadable ({err})"
    missing = [name for name in KERNEL_MODULES if not _compiled_files(directory, name)]
    if missing and all(any(directory.glob(f"{name}.*.*")) for name in missing):
        version = f"{sys.version_info.major}.{sys.version_info.minor}"
        return f"not built for this Python ({version}; built for another)"
    if missing or importlib.util.find_spec(f"{group}__mypyc") is None:
        return f"not built: {', '.join(missing) or group} missing"
    changed = [
        f"{name}.py"
        for name in KERNEL_MODULES
        if hashlib.sha256((directory / f"{name}.py").read_bytes()).hexdigest() != recorded.get(name)
    ]
    if changed:
        return f"older than its source ({', '.join(changed)} changed since it was built)"
    return ""


def select_kernel() -> KernelStatus:
    """Decide which kernel runs and arrange the imports for it (``import wmr_limit`` does).

    Must run before any of :data:`KERNEL_MODULES` is imported; a second call returns the
    first one's decision.
    """
    if _installed_finder() is not None or any(
        f"{_PACKAGE}.{name}" in sys.modules for name in KERNEL_MODULES
    ):
        return kernel_status()
    directory = Path(__file__).parent
    requested = os.environ.get(PURE_PYTHON_VARIABLE, "") == "1"
    reason = f"{PURE_PYTHON_VARIABLE}=1" if requested else _why_not_compiled(directory)
    if not reason:
        return KernelStatus(compiled=True)
    status = KernelStatus(compiled=False, reason=reason, requested=requested)
    present = [name for name in KERNEL_MODULES if _compiled_files(directory, name)]
    sys.meta_path.insert(0, _SourceFinder(directory, present, status))
    if not requested:
        fix = (
            "rebuild it: pip install -e ."
            if reason.startswith("older")
            else "install with a C compiler (gcc) for it"
        )
        warnings.warn(
            f"wmr-limit runs its pure-Python kernel, about 2x slower: the compiled one is "
            f"{reason}; {fix}, or set {PURE_PYTHON_VARIABLE}=1 to choose pure Python",
            KernelWarning,
            stacklevel=3,
        )
    return status


def _installed_finder() -> _SourceFinder | None:
    return next((f for f in sys.meta_path if isinstance(f, _SourceFinder)), None)


def kernel_status() -> KernelStatus:
    """Which kernel this process runs (after ``import wmr_limit``)."""
    finder = _installed_finder()
    if finder is not None:
        return finder.status
    if f"{_PACKAGE}.limiter" not in sys.modules:
        raise RuntimeError("kernel_status() before the kernel's modules were imported")
    return KernelStatus(compiled=True)
