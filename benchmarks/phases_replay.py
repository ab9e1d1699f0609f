"""Where a replay's time goes: the phases of one ``replay_to_folder`` on a generated log.

Usage:  python benchmarks/phases_replay.py [--minutes 10] [--repeat 3]

Generates the 100 Hz ROS 2 log of ``bench_replay.py`` (``--minutes`` long, not committed) and
replays it into a run folder ``--repeat`` times, each in this process, with timers wrapped
around the library's stages: reading (``collect_samples``, which consumes the reader:
container scan and CDR decoding), the per-tick loop (``run_ticks``; inside it the limiter's
own per-tick time from the trace's ``limiter_us``, the pilot's two calls a tick and the two
servos' steps), assembling the trace, statistics, and writing (``commands.csv``'s rows
that the diagnostics' helper formatted already, ``commands.mcap`` with its ``/wmr/limiter``
diagnostics and the other rows, what ``trace.csv`` takes after them: formatted by a helper
process meanwhile where that pays; the rest).  The wrappers inside the loop add about
0.1-0.2 us per call to the loop's time; the whole-replay figure is taken without them, in a
run of its own.  Prints medians (seconds, and shares of the unwrapped
replay).  On the compiled kernel the pilot and servo calls are not timed apart (compiled code
calls them directly); run it with ``WMR_LIMIT_PURE_PYTHON=1`` for those.  Always exits 0 (a
benchmark, not a test).
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import tempfile
import time
from collections import defaultdict
from collections.abc import Callable, Iterator
from contextlib import ExitStack, contextmanager
from pathlib import Path
from typing import Any
from unittest import mock

sys.path.insert(0, str(Path(__file__).parent))
import wmr_limit
from bench_replay import generate, hundred_hz_robot
from wmr_limit import batch, replay, run, ticks
from wmr_limit.batch import LogRequest
from wmr_limit.io import writers
from wmr_limit.replay import ReplayOptions
from wmr_limit.servo import Servo

COMPILED = wmr_limit.kernel_status().compiled

Totals = defaultdict[str, float]


def timed(totals: Totals, name: str, function: Callable[..., Any]) -> Callable[..., Any]:
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        started = time.perf_counter()
        try:
            return function(*args, **kwargs)
        finally:
            totals[name] += time.perf_counter() - started

    return wrapper


def timed_generator(totals: Totals, name: str, function: Callable[..., Iterator[Any]]) -> Any:
    """A generator function whose items' making time counts (not its consumer's)."""

    def wrapper(*args: Any, **kwargs: Any) -> Iterator[Any]:
        items = function(*args, **kwargs)
        while True:
            started = time.perf_counter()
            try:
                item = next(items)
            except StopIteration:
                totals[name] += time.perf_counter() - started
                return
            totals[name] += time.perf_counter() - started
            yield item

    return wrapper


@contextmanager
def phase_timers(totals: Totals) -> Iterator[None]:
    targets: list[tuple[Any, str, str]] = [
        (batch, "collect_samples", "reading"),
        (replay, "run_ticks", "loop"),
        (replay, "assemble_trace", "assembly"),
        (batch, "compute_stats", "statistics"),
        (batch, "write_run", "writing"),
        # commands.csv's rows come with the diagnostics: those of the frames already here
        # first (formatted by the helper during the loop, where one was fed), the rest
        # while commands.mcap takes the messages (inside "diagnostics").
        (run._DiagnosticsHelper, "write_ready_rows", "writing: commands.csv, ready rows"),
        (writers, "write_commands_mcap", "writing: commands.mcap"),
        # trace.csv is formatted by a helper process during the two above where it pays:
        # this is the rest of it, after them (the wait for the helper, or all of it here).
        (run._CsvRows, "finish", "writing: trace.csv, after"),
    ]
    with ExitStack() as stack:
        for owner, attribute, name in targets:
            original = getattr(owner, attribute)
            stack.enter_context(mock.patch.object(owner, attribute, timed(totals, name, original)))
        # The diagnostics as this process gets them: formatted here, or waited for from the
        # helper process (run._DiagnosticsHelper) where it is used.
        messages = run._DiagnosticsHelper.messages
        stack.enter_context(
            mock.patch.object(
                run._DiagnosticsHelper,
                "messages",
                timed_generator(totals, "writing: diagnostics", messages),
            )
        )
        if not COMPILED:  # compiled code calls these directly: no wrapper would see the calls
            original = ticks.pilot_command
            timed_pilot = timed(totals, "loop: pilot law", original)
            stack.enter_context(mock.patch.object(ticks, "pilot_command", timed_pilot))
            stack.enter_context(
                mock.patch.object(Servo, "step", timed(totals, "loop: servos", Servo.step))
            )
        yield


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--minutes", type=float, default=10.0, help="log length (default 10)")
    parser.add_argument("--repeat", type=int, default=3, help="runs of each kind (default 3)")
    args = parser.parse_args()
    print(
        f"machine: {platform.machine()}, {os.cpu_count()} cores, Python"
        f" {platform.python_version()}; load average {os.getloadavg()[0]:.2f};"
        f" {wmr_limit.kernel_status().describe()}"
    )
    with tempfile.TemporaryDirectory(prefix="wmr-phases-") as folder:
        log = Path(folder) / "log.mcap"
        commands = generate(log, args.minutes)
        request = LogRequest(log, hundred_hz_robot(), ReplayOptions())
        out = Path(folder) / "run"
        whole: list[float] = []
        phases: defaultdict[str, list[float]] = defaultdict(list)
        for _ in range(args.repeat):
            started = time.perf_counter()
            stats = batch.replay_to_folder(request, out, force=True)
            whole.append(time.perf_counter() - started)
            totals: Totals = defaultdict(float)
            started = time.perf_counter()
            with phase_timers(totals):
                batch.replay_to_folder(request, out, force=True)
            totals["timed replay"] = time.perf_counter() - started
            trace = run.load_run(out).trace()
            totals["loop: limiter"] = float(trace.limiter_us.sum()) / 1e6
            for name, seconds in totals.items():
                phases[name].append(seconds)
    ticks = int(stats["ticks"])
    total = statistics.median(whole)
    print(
        f"{commands:,} commands, {ticks:,} ticks; replay_to_folder {total:.2f} s median of"
        f" {args.repeat} ({', '.join(f'{s:.2f}' for s in whole)}): {ticks / total:,.0f} ticks/s"
    )
    order = [
        "reading",
        "loop",
        "loop: limiter",
        "loop: pilot law",
        "loop: servos",
        "assembly",
        "statistics",
        "writing",
        "writing: commands.csv, ready rows",
        "writing: commands.mcap",
        "writing: diagnostics",
        "writing: trace.csv, after",
    ]
    timed_total = statistics.median(phases["timed replay"])
    print(f"the same with the timers: {timed_total:.2f} s; shares below are of that")
    print(f"{'phase (timed runs, medians)':34} {'s':>7} {'share':>7}")
    for name in order:
        if name not in phases:
            print(f"{name:34} {'-':>7} {'-':>7}  (not seen inside the compiled loop)")
            continue
        seconds = statistics.median(phases[name])
        note = "  (inside commands.mcap)" if name == "writing: diagnostics" else ""
        print(f"{name:34} {seconds:7.2f} {seconds / timed_total:7.1%}{note}")
    top = ("reading", "loop", "assembly", "statistics", "writing")
    rest = timed_total - sum(statistics.median(phases[n]) for n in top)
    print(f"{'the rest (hash, checks, claims)':34} {rest:7.2f} {rest / timed_total:7.1%}")


if __name__ == "__main__":
    main()
