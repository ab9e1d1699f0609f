"""Before and after in one sitting: two copies of the library replaying one log, in turn.

Usage:  python benchmarks/ab_replay.py OLD_SRC [--new-src DIR] [--minutes 60] [--rounds 4]

``OLD_SRC`` is the ``src`` folder of an earlier commit, e.g. from
``git worktree add /tmp/old <commit>``; for its compiled kernel copy the extension modules
and ``_kernel_build.json`` of an install whose kernel sources are the same, or it runs its
pure-Python kernel (the line printed for each run names the kernel).  ``--new-src``
defaults to this checkout's ``src``.

Generates the 100 Hz ROS 2 log of ``bench_replay.py`` (``--minutes`` long), then runs, for
``--rounds`` rounds, end to end (``replay_to_folder``) and ``stats LOG``
(``load_or_replay_stats``) with the old and the new library in turn, each in a fresh
subprocess with that ``src`` first on ``PYTHONPATH``.  Interleaving puts both under the
same load, which on this shared machine moves single runs by a quarter.  Prints every run,
the medians, ticks/s, the ratio old / new and peak RSS; always exits 0 (a benchmark, not a
test).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).parent))
from bench_replay import generate

_CHILD = """
import json, resource, sys, time
from pathlib import Path
sys.path.insert(0, {benchmarks!r})
import wmr_limit
from bench_replay import hundred_hz_robot
from wmr_limit.batch import LogRequest, load_or_replay_stats, replay_to_folder
from wmr_limit.replay import ReplayOptions
request = LogRequest(Path({log!r}), hundred_hz_robot(), ReplayOptions())
out = {out!r}
started = time.perf_counter()
if out is None:
    stats = load_or_replay_stats(request)
else:
    stats = replay_to_folder(request, Path(out), force=True)
print(json.dumps({{
    "seconds": time.perf_counter() - started,
    "ticks": stats["ticks"],
    "rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    "library": wmr_limit.__file__,
    "kernel": wmr_limit.kernel_status().describe(),
}}))
"""


def run_once(src: Path, log: Path, out: Path | None) -> dict[str, Any]:
    """One replay (``out``) or stats (None) with the library in ``src``, in a subprocess."""
    code = _CHILD.format(benchmarks=str(Path(__file__).parent), log=str(log), out=out and str(out))
    env = {k: v for k, v in os.environ.items() if k != "WMR_LIMIT_PURE_PYTHON"}
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(src), env.get("PYTHONPATH")]))
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env
    )
    return json.loads(done.stdout.strip().splitlines()[-1])  # type: ignore[no-any-return]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("old_src", type=Path, help="the src folder of the earlier commit")
    parser.add_argument(
        "--new-src", type=Path, default=Path(__file__).parent.parent / "src", help="default: ./src"
    )
    parser.add_argument("--minutes", type=float, default=60.0, help="log length (default 60)")
    parser.add_argument("--rounds", type=int, default=4, help="rounds of each (default 4)")
    args = parser.parse_args()
    work = Path(tempfile.mkdtemp(prefix="wmr-bench-ab-"))
    try:
        log = work / "log_ros2.mcap"
        print(
            f"machine: {platform.machine()}, {os.cpu_count()} cores, Python"
            f" {platform.python_version()}; load average {os.getloadavg()[0]:.1f}"
        )
        generate(log, args.minutes)
        sources = {"old": args.old_src.resolve(), "new": args.new_src.resolve()}
        runs: dict[tuple[str, str], list[dict[str, Any]]] = {}
        for round_ in range(args.rounds):
            for kind in ("end to end", "stats"):
                for name, src in sources.items():
                    out = work / f"{name}.wmr" if kind == "end to end" else None
                    result = run_once(src, log, out)
                    runs.setdefault((kind, name), []).append(result)
                    print(
                        f"round {round_ + 1} {kind:10s} {name}: {result['seconds']:.2f} s"
                        f" ({result['library']}, {result['kernel']})",
                        flush=True,
                    )
        for kind in ("end to end", "stats"):
            medians = {}
            for name in sources:
                seconds = [r["seconds"] for r in runs[(kind, name)]]
                medians[name] = statistics.median(seconds)
                ticks = runs[(kind, name)][0]["ticks"]
                rss = statistics.median(r["rss_mb"] for r in runs[(kind, name)])
                print(
                    f"{kind}, {name}: {medians[name]:.2f} s median"
                    f" ({' / '.join(f'{s:.2f}' for s in seconds)}) = {ticks / medians[name]:,.0f}"
                    f" ticks/s; peak RSS {rss:.0f} MB"
                )
            print(f"{kind}: old / new {medians['old'] / medians['new']:.2f}x")

    finally:
        shutil.rmtree(work, ignore_errors=True)  # the log and runs: GBs over a day of runs


if __name__ == "__main__":
    main()
