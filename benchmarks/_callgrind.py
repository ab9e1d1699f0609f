"""What the callgrind benchmarks share: run this interpreter on a script under valgrind's
callgrind and read the instruction count it collected."""

from __future__ import annotations

import os
import platform
import re
import shutil
import subprocess
import sys
from collections.abc import Mapping, Sequence

_DETERMINISTIC = {
    "PYTHONHASHSEED": "0",
    "OPENBLAS_NUM_THREADS": "1",
    "OMP_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
}


def instructions(script: str, args: Sequence[str], env: Mapping[str, str] | None = None) -> int:
    """Instructions of ``python script *args`` under callgrind (hash seed fixed, address
    randomisation off where ``setarch`` exists, numpy's BLAS on one thread); SystemExit with
    valgrind's words if it fails.

    One BLAS thread: OpenBLAS starts worker threads when numpy is imported, and their
    spinning, which callgrind counts, depends on how valgrind schedules them: with them the
    same code counted 110,000 to 165,000 instructions a loop tick from run to run; with one
    thread, the same count to the instruction."""
    run = subprocess.run(
        [
            *(["setarch", platform.machine(), "-R"] if shutil.which("setarch") else []),
            "valgrind",
            "--tool=callgrind",
            "--callgrind-out-file=/dev/null",
            sys.executable,
            script,
            *args,
        ],
        capture_output=True,
        text=True,
        env={**(env if env is not None else os.environ), **_DETERMINISTIC},
        check=False,
    )
    found = re.search(r"Collected : (\d+)", run.stderr)
    if run.returncode != 0 or found is None:
        raise SystemExit(f"valgrind failed ({run.returncode}): {run.stderr[-500:]}")
    return int(found.group(1))
