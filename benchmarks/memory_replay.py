"""Where a replay's memory goes: resident memory at the peak of each phase of one run.

Usage:  python benchmarks/memory_replay.py [--minutes 60] [--state-source sim|log] [--stats]

Generates the 100 Hz ROS 2 log of ``bench_replay.py`` (``--minutes`` long, not committed),
then, in a fresh subprocess, replays it into a run folder (``replay_to_folder``; with
``--stats``: ``load_or_replay_stats``, which writes nothing) while a thread reads the
process's resident set size (``/proc/self/statm``) every 2 ms.  Timers wrapped around the
library's stages (as in ``phases_replay.py``) name the phase each reading falls in:
reading, sampling onto the grid, the loop, assembly, statistics, the writers.  Prints the
peak of each phase, the resident size after it, and the run's peak RSS by ``getrusage``
(the figure ``bench_replay.py`` gives and issue 14's 500 MB target is about).  Linux only
(``/proc``); always exits 0 (a benchmark, not a test).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from bench_replay import generate

_CHILD = r"""
import json, os, resource, sys, threading, time
from contextlib import ExitStack
from pathlib import Path
from unittest import mock
sys.path.insert(0, {benchmarks!r})
import wmr_limit
from bench_replay import hundred_hz_robot
from wmr_limit import batch, replay, run
from wmr_limit.batch import LogRequest, load_or_replay_stats, replay_to_folder
from wmr_limit.io import writers
from wmr_limit.replay import ReplayOptions

PAGE = os.sysconf("SC_PAGE_SIZE")
phase = ["start"]
peaks = {{}}
after = {{}}
order = []
running = True

def resident():
    with open("/proc/self/statm") as statm:
        return int(statm.read().split()[1]) * PAGE

def sample():
    while running:
        name, size = phase[0], resident()
        if size > peaks.get(name, 0):
            peaks[name] = size
        time.sleep(0.002)

def marked(name, function):
    def wrapper(*args, **kwargs):
        outer = phase[0]
        phase[0] = name
        if name not in order:
            order.append(name)
        try:
            return function(*args, **kwargs)
        finally:
            phase[0] = outer
            after[name] = resident()
    return wrapper

stages = [
    (batch, "collect_samples", "reading"),
    (replay, "hold_states", "sampling onto the grid"),
    (replay, "run_ticks", "loop"),
    (replay, "assemble_trace", "assembly"),
    (batch, "compute_stats", "statistics"),
    (run, "write_trace_csv", "writing: trace.csv"),
    (writers, "write_commands_mcap", "writing: commands.mcap"),
]
thread = threading.Thread(target=sample, daemon=True)
request = LogRequest(
    Path({log!r}), hundred_hz_robot(), ReplayOptions(state_source={state_source!r})
)
with ExitStack() as stack:
    for owner, attribute, name in stages:
        original = getattr(owner, attribute)
        stack.enter_context(mock.patch.object(owner, attribute, marked(name, original)))
    start = resident()
    thread.start()
    if {out!r} is None:
        stats = load_or_replay_stats(request)
    else:
        stats = replay_to_folder(request, Path({out!r}), force=True)
running = False
thread.join()
print(json.dumps({{
    "start": start,
    "phases": [[name, peaks.get(name, 0), after.get(name, 0)] for name in order],
    "rss": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024,
    "ticks": stats["ticks"],
    "kernel": wmr_limit.kernel_status().describe(),
}}))
"""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=60.0)
    parser.add_argument("--state-source", choices=("sim", "log"), default="sim")
    parser.add_argument("--stats", action="store_true", help="stats LOG: replay, write nothing")
    args = parser.parse_args()
    print(
        f"processor={platform.processor()!r} cpu_count={os.cpu_count()}"
        f" python={platform.python_implementation()} {platform.python_version()}"
    )
    with tempfile.TemporaryDirectory() as scratch:
        log = Path(scratch) / "log.mcap"
        ticks = generate(log, args.minutes)
        out = None if args.stats else str(Path(scratch) / "run")
        code = _CHILD.format(
            benchmarks=str(Path(__file__).parent),
            log=str(log),
            out=out,
            state_source=args.state_source,
        )
        done = subprocess.run(
            [sys.executable, "-c", code], capture_output=True, text=True, check=True
        )
    report = json.loads(done.stdout.strip().splitlines()[-1])
    what = "stats LOG" if args.stats else "replay into a run folder"
    print(
        f"{what}, {args.minutes:g} min at 100 Hz ({ticks} commands, {report['ticks']} ticks),"
        f" {args.state_source} mode, {report['kernel']}"
    )
    print(f"  resident at the start (imports): {report['start'] / 1e6:6.0f} MB")
    for name, peak, after in report["phases"]:
        print(f"  {name:<24} peak {peak / 1e6:6.0f} MB   after {after / 1e6:6.0f} MB")
    peak = f"peak RSS (getrusage) {report['rss'] / 1e6:.0f} MB"
    if args.minutes == 60.0:
        peak += "; target (issue 14) <= 500 MB " + ("PASS" if report["rss"] <= 500e6 else "MISS")
    print(peak)


if __name__ == "__main__":
    main()
