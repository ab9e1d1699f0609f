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


def instructions(script: str, args: Sequence[str], env: Mapping[str, str] | None = None) -> int:
    """Instructions of ``python script *args`` under callgrind (hash seed fixed, address
    randomisation off where ``setarch`` exists); SystemExit with valgrind's words if it fails."""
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
        env={**(env if env is not None else os.environ), "PYTHONHASHSEED": "0"},
        check=False,
    )
    found = re.search(r"Collected : (\d+)", run.stderr)
    if run.returncode != 0 or found is None:
        raise SystemExit(f"valgrind failed ({run.returncode}): {run.stderr[-500:]}")
    return int(found.group(1))
