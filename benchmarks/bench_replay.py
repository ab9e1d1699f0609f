"""Replay throughput and memory on a one-hour, 100 Hz ROS 2 log (4 modules).

Usage:  python benchmarks/bench_replay.py [--minutes 60] [--keep DIR]

Generates the log (not committed) by driving the sample path of ``wmr_limit.samples`` in a
loop at 100 Hz, then measures in this one run:

* end to end: ``replay_to_folder`` (read, both pipelines, statistics, every output file);
* the floor: a bare ``mcap`` + ``mcap_ros2`` decode of every message of the same file;
* peak RSS of the end-to-end run (in a fresh subprocess, so generation does not count).

Targets (issue 3): >= 10,000 ticks/s end to end, <= 3x the bare decode, peak RSS <= 1 GB.
Prints figures and PASS/MISS; always exits 0 (a benchmark, not a test).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from wmr_limit.io.base import CommandSample, WheelSample
from wmr_limit.robot import Robot, paper_robot


def hundred_hz_robot() -> Robot:
    base = paper_robot()
    return Robot(
        name="paper-4ws-100hz",
        period=0.01,
        wheels=base.wheels,
        reference_point=base.reference_point,
    )


def generate(path: Path, minutes: float) -> int:
    from wmr_limit.io.writers import write_log_mcap_ros2
    from wmr_limit.samples import DURATION, fig9_log

    robot = hundred_hz_robot()
    commands, states = fig9_log(robot)
    repeats = max(1, round(minutes * 60.0 / DURATION))
    all_commands: list[CommandSample] = []
    all_states: list[WheelSample] = []
    for r in range(repeats):
        offset = r * DURATION
        all_commands += [c._replace(t=round(c.t + offset, 9)) for c in commands]
        all_states += [s._replace(t=round(s.t + offset, 9)) for s in states]
    write_log_mcap_ros2(path, robot, all_commands, all_states)
    return len(all_commands)


def bare_decode(path: Path) -> tuple[float, int]:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    started = time.perf_counter()
    count = 0
    with path.open("rb") as handle:
        reader = make_reader(handle, decoder_factories=[DecoderFactory()])
        for _ in reader.iter_decoded_messages():
            count += 1
    return time.perf_counter() - started, count


def end_to_end(path: Path, out: Path) -> dict[str, float]:
    """Run in a subprocess: replay into a run folder, report seconds, ticks and peak RSS."""
    code = f"""
import json, resource, time
from pathlib import Path
from wmr_limit.replay import ReplayOptions
from wmr_limit.batch import LogRequest, replay_to_folder
import sys
sys.path.insert(0, {str(Path(__file__).parent)!r})
from bench_replay import hundred_hz_robot
request = LogRequest(Path({str(path)!r}), hundred_hz_robot(), ReplayOptions())
started = time.perf_counter()
stats = replay_to_folder(request, Path({str(out)!r}), force=True)
elapsed = time.perf_counter() - started
rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
print(json.dumps({{"seconds": elapsed, "ticks": stats["ticks"], "rss": rss}}))
"""
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])  # type: ignore[no-any-return]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--minutes", type=float, default=60.0, help="log length (default 60)")
    parser.add_argument("--keep", type=Path, default=None, help="keep the log and run here")
    args = parser.parse_args()
    work = args.keep or Path(tempfile.mkdtemp(prefix="wmr-bench-"))
    work.mkdir(parents=True, exist_ok=True)
    log = work / "hour_ros2.mcap"
    print(
        f"machine: {platform.machine()} {platform.processor() or ''}, {os.cpu_count()} cores,"
        f" Python {platform.python_version()}, {platform.platform()}"
    )
    started = time.perf_counter()
    ticks = generate(log, args.minutes)
    print(
        f"generated {log} ({log.stat().st_size / 1e6:.1f} MB, {ticks} commands at 100 Hz)"
        f" in {time.perf_counter() - started:.1f} s"
    )
    decode_s, messages = bare_decode(log)
    print(
        f"bare decode: {decode_s:.2f} s for {messages} messages ({messages / decode_s:,.0f} msg/s)"
    )
    run = end_to_end(log, work / "run.wmr")
    rate = run["ticks"] / run["seconds"]
    ratio = run["seconds"] / decode_s
    rss_mb = run["rss"] / 1e6
    print(f"end to end: {run['seconds']:.2f} s for {run['ticks']} ticks ({rate:,.0f} ticks/s)")
    print(f"ratio to bare decode: {ratio:.2f}x")
    print(f"peak RSS (end-to-end process): {rss_mb:.0f} MB")
    print(f"target >= 10,000 ticks/s: {'PASS' if rate >= 10_000 else 'MISS'}")
    print(f"target <= 3x bare decode: {'PASS' if ratio <= 3.0 else 'MISS'}")
    print(f"target peak RSS <= 1 GB: {'PASS' if rss_mb <= 1000 else 'MISS'}")
    if args.keep is None:
        import shutil

        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
