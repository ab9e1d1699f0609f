"""The compiled kernel: the core modules and the per-tick loop, compiled by mypyc.

Everything else about the package is in pyproject.toml.  The kernel is the project's own
Python source (wmr_limit.kernel.KERNEL_MODULES), compiled unchanged; the same .py files stay
in the package and run as plain Python where the kernel is not built or not wanted:

* WMR_LIMIT_PURE_PYTHON=1 at install time builds no kernel (and at run time ignores one);
* without mypyc or a working C compiler the install still succeeds, without the kernel, and
  ``import wmr_limit`` says so in one warning line.

Beside the extensions the build writes wmr_limit/_kernel_build.json: the SHA-256 of each
compiled source.  At import, a kernel whose sources have changed since (an editable install
after an edit) is not used: the pure-Python path runs, with a warning to rebuild.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
from pathlib import Path
from typing import Any

from setuptools import setup
from setuptools.command.build_ext import build_ext

ROOT = Path(__file__).parent
PACKAGE = ROOT / "src" / "wmr_limit"
# The same tuple as wmr_limit.kernel.KERNEL_MODULES (a test checks they agree); not imported
# from there: the package's dependencies need not be installed while it is being built.
KERNEL_MODULES = ("kinematics", "limits", "region", "limiter", "servo", "pilot", "ticks")
GROUP = "wmr_limit._kernel"
BUILD_INFO = "_kernel_build.json"


def say(message: str) -> None:
    print(f"wmr-limit build: {message}", file=sys.stderr)


def kernel_extensions() -> list[Any]:
    if os.environ.get("WMR_LIMIT_PURE_PYTHON") == "1":
        say("WMR_LIMIT_PURE_PYTHON=1: building without the compiled kernel")
        return []
    try:
        from mypyc.build import mypycify
    except ImportError as err:
        say(f"mypyc is not available ({err}): building without the compiled kernel")
        return []
    sources = [str(Path("src", "wmr_limit", f"{name}.py")) for name in KERNEL_MODULES]
    try:
        extensions = mypycify(sources, opt_level="3", group_name=GROUP)
    except (Exception, SystemExit) as err:  # mypy's type errors end in SystemExit
        say(f"mypyc could not compile the kernel ({err!r}): building without it")
        return []
    for extension in extensions:
        # A failed compile (no compiler, no Python headers) leaves the pure-Python path.
        extension.optional = True
    return extensions


class BuildKernel(build_ext):
    """build_ext that keeps float arithmetic IEEE-exact and records what it compiled."""

    def build_extensions(self) -> None:
        if self.compiler.compiler_type == "unix":
            for extension in self.extensions:
                # No fused multiply-add contraction (gcc's default on aarch64, for one):
                # the compiled kernel must give the pure-Python path's bits.
                extension.extra_compile_args = [
                    *extension.extra_compile_args,
                    "-ffp-contract=off",
                ]
        super().build_extensions()

    def run(self) -> None:
        super().run()
        if not self.extensions:
            return
        built = [Path(self.get_ext_fullpath(ext.name)) for ext in self.extensions]
        missing = [path.name for path in built if not path.exists()]
        target = Path(self.get_ext_fullpath("wmr_limit.limiter")).parent / BUILD_INFO
        if missing:
            say(f"the compiled kernel was not built ({', '.join(missing)} missing)")
            target.unlink(missing_ok=True)
            return
        info = {
            "compiler": "mypyc",
            "group": GROUP,
            "sources": {
                name: hashlib.sha256((PACKAGE / f"{name}.py").read_bytes()).hexdigest()
                for name in KERNEL_MODULES
            },
        }
        target.write_text(json.dumps(info, indent=1, sort_keys=True) + "\n", encoding="utf-8")
        say(f"compiled kernel built: {', '.join(KERNEL_MODULES)} ({target})")


setup(ext_modules=kernel_extensions(), cmdclass={"build_ext": BuildKernel})
