"""Writing a run folder: trace.csv and commands.mcap (with the /wmr/limiter diagnostics).

Usage:  python benchmarks/bench_write.py [--minutes 10] [--repeat 3] [--keep DIR]

Generates a 100 Hz ROS 2 log of ``--minutes`` (``bench_replay.generate``: the sample drive
repeated), replays it once in memory (``batch.replay_request``), then times, alternating
old and new, ``--repeat`` times each:

* ``trace.csv``: the library's ``run.write_trace_csv`` against ``old_write_trace_csv``
  below, a copy of the per-row %-formatting writer as it was before issue 14;
* the diagnostics alone: every ``/wmr/limiter`` message of the library's
  ``run._diagnostics`` against ``old_diagnostics`` (a copy of the per-value writer);
* ``commands.mcap``: ``writers.write_commands_mcap`` as ``run.write_run`` calls it, fed by
  either diagnostics.

The old code stays here as the baseline so that one run measures both on the same trace,
machine and load.  Prints the medians, the ratio old / new, and whether the files written
by both are byte-identical; always exits 0 (a benchmark, not a test).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import statistics
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_replay import generate, hundred_hz_robot
from wmr_limit import run
from wmr_limit.batch import LogRequest, replay_request
from wmr_limit.io import writers
from wmr_limit.io.atomic import atomic_path
from wmr_limit.io.base import LogReader
from wmr_limit.replay import ReplayOptions, ReplayResult
from wmr_limit.trace import Trace, trace_columns

# -- the baseline: the writers as they were before issue 14 (commit d9cd43c) ---------------

_OLD_CSV_FORMATS = {"float": "%.9g", "bool": "%d", "text": "%s"}


def old_write_trace_csv(path: Path, trace: Trace, chunk: int = 20_000) -> None:
    """``run.write_trace_csv`` before issue 14: one ``%`` of a row format per row."""
    formats: list[str] = []
    for spec in trace_columns():
        if spec.optional and getattr(trace, spec.name) is None:
            continue
        formats += [_OLD_CSV_FORMATS[spec.kind]] * (len(trace.wheel_names) if spec.per_wheel else 1)
    row_format = ",".join(formats)
    names, columns = zip(*trace.columns(), strict=True)
    with atomic_path(path) as temporary, temporary.open("w", encoding="utf-8", newline="") as out:
        out.write(",".join(names) + "\n")
        for start in range(0, trace.ticks, chunk):
            lists = [np.asarray(c[start : start + chunk]).tolist() for c in columns]
            out.write("\n".join([row_format % row for row in zip(*lists, strict=True)]))
            out.write("\n")


def old_diagnostics(result: ReplayResult) -> Iterator[bytes]:
    """``run._diagnostics`` before issue 14: one ``repr`` call per value."""
    trace = result.trace
    names = json.dumps(list(trace.wheel_names))
    wheel_arrays = [trace.steer_lo.tolist(), trace.steer_hi.tolist(), trace.steer_set.tolist()]
    scalars = [
        trace.t.tolist(),
        trace.icr_distance.tolist(),
        trace.violation.tolist(),
        trace.limiter_us.tolist(),
    ]
    feasible = trace.feasible.tolist()
    modified = trace.modified.tolist()
    cases = [json.dumps(str(c)) for c in trace.case.tolist()]

    def number(x: float) -> str:
        return repr(x) if math.isfinite(x) else "null"

    def numbers(xs: list[float]) -> str:
        return "[" + ",".join(map(number, xs)) + "]"

    for k in range(result.ticks):
        t, distance, violation, micros = (s[k] for s in scalars)
        lo, hi, steer_set = (w[k] for w in wheel_arrays)
        yield (
            f'{{"t":{number(t)},"feasible":{"true" if feasible[k] else "false"},'
            f'"modified":{"true" if modified[k] else "false"},"case":{cases[k]},'
            f'"icr_distance":{number(distance)},"violation":{number(violation)},'
            f'"limiter_us":{number(micros)},"wheels":{names},"steer_lo":{numbers(lo)},'
            f'"steer_hi":{numbers(hi)},"steer_set":{numbers(steer_set)}}}'
        ).encode()


# -- what is timed --------------------------------------------------------------------------


def commands_mcap(
    path: Path,
    reader: LogReader,
    result: ReplayResult,
    diagnostics: Callable[[ReplayResult], Iterator[bytes]],
) -> None:
    """commands.mcap as ``run.write_run`` writes it for a ROS 2 input."""
    trace = result.trace
    commands = np.column_stack([trace.vx_opt, trace.vy_opt, trace.omega_opt]).astype(np.float64)
    writers.write_commands_mcap(
        path,
        encoding="ros2",
        topic=f"{reader.command_topic}_limited",
        message_type=reader.command_type,
        log_times_ns=result.log_times_ns(),
        commands=commands,
        diagnostics=diagnostics(result),
    )


def timed(action: Callable[[], object]) -> float:
    started = time.perf_counter()
    action()
    return time.perf_counter() - started


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--minutes", type=float, default=10.0, help="log length (default 10)")
    parser.add_argument("--repeat", type=int, default=3, help="runs of each (default 3)")
    parser.add_argument("--keep", type=Path, default=None, help="keep the log and files here")
    args = parser.parse_args()
    work = args.keep or Path(tempfile.mkdtemp(prefix="wmr-bench-write-"))
    work.mkdir(parents=True, exist_ok=True)
    log = work / "log_ros2.mcap"
    print(
        f"machine: {platform.machine()} {platform.processor() or ''}, {os.cpu_count()} cores,"
        f" Python {platform.python_version()}, numpy {np.__version__}, {platform.platform()}"
    )
    ticks = generate(log, args.minutes)
    started = time.perf_counter()
    reader, result, _ = replay_request(LogRequest(log, hundred_hz_robot(), ReplayOptions()))
    print(
        f"replayed {ticks} commands ({result.ticks} ticks, {len(result.trace.column_names())}"
        f" trace columns) in memory in {time.perf_counter() - started:.1f} s"
    )
    trace = result.trace
    cases: dict[str, tuple[Callable[[], object], Callable[[], object]]] = {
        "trace.csv": (
            lambda: old_write_trace_csv(work / "old_trace.csv", trace),
            lambda: run.write_trace_csv(work / "new_trace.csv", trace),
        ),
        "diagnostics alone": (
            lambda: sum(map(len, old_diagnostics(result))),
            lambda: sum(map(len, run._diagnostics(result))),
        ),
        "commands.mcap + diagnostics": (
            lambda: commands_mcap(work / "old_commands.mcap", reader, result, old_diagnostics),
            lambda: commands_mcap(work / "new_commands.mcap", reader, result, run._diagnostics),
        ),
    }
    times: dict[str, tuple[list[float], list[float]]] = {name: ([], []) for name in cases}
    for _ in range(args.repeat):  # old and new alternate, so a burst of load hits both
        for name, (old, new) in cases.items():
            times[name][0].append(timed(old))
            times[name][1].append(timed(new))
    print(f"medians of {args.repeat} (s; each run in brackets), old = before issue 14:")
    total_old = total_new = 0.0
    for name, (old_s, new_s) in times.items():
        old_m, new_m = statistics.median(old_s), statistics.median(new_s)
        if name != "diagnostics alone":  # inside commands.mcap already
            total_old, total_new = total_old + old_m, total_new + new_m
        print(
            f"  {name:28s} old {old_m:7.3f} ({' '.join(f'{x:.3f}' for x in old_s)})"
            f"   new {new_m:7.3f} ({' '.join(f'{x:.3f}' for x in new_s)})"
            f"   old/new {old_m / new_m:5.2f}x"
        )
    print(
        f"  {'trace.csv + commands.mcap':28s} old {total_old:7.3f}   new {total_new:7.3f}"
        f"   old/new {total_old / total_new:5.2f}x"
    )
    for name in ("trace.csv", "commands.mcap"):
        same = (work / f"old_{name}").read_bytes() == (work / f"new_{name}").read_bytes()
        print(f"{name} byte-identical old vs new: {'yes' if same else 'NO'}")
    if args.keep is None:
        import shutil

        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
