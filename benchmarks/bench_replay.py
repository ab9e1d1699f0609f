"""Replay throughput and memory on a one-hour, 100 Hz ROS 2 log (4 modules), both kernels.

Usage:  python benchmarks/bench_replay.py [--minutes 60] [--keep DIR] [--repeat 1]

Generates the log (not committed) by driving the sample path of ``wmr_limit.samples`` in a
loop at 100 Hz, then measures in this one run:

* end to end: ``replay_to_folder`` (read, both pipelines, statistics, every output file);
* ``stats LOG``: ``load_or_replay_stats`` (read, both pipelines, statistics; writes nothing);
* the floor: a bare ``mcap`` + ``mcap_ros2`` decode of every message of the same file;
* peak RSS of the end-to-end run;

each replay in a fresh subprocess, once on the compiled kernel and once on the pure-Python
one (``WMR_LIMIT_PURE_PYTHON=1``), alternating, ``--repeat`` times (medians).

Targets (issue 14): end to end >= 50,000 ticks/s and <= 0.6x the bare decode, peak RSS
<= 500 MB; ``stats`` >= 100,000 ticks/s.  Prints figures, ratios and PASS/MISS; always exits
0 (a benchmark, not a test).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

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


def timed_replay(path: Path, out: Path | None, pure: bool) -> dict[str, Any]:
    """In a subprocess: replay into a run folder (``out``) or ``stats`` in memory (None)."""
    code = f"""
import json, resource, time
from pathlib import Path
import wmr_limit
from wmr_limit.replay import ReplayOptions
from wmr_limit.batch import LogRequest, load_or_replay_stats, replay_to_folder
import sys
sys.path.insert(0, {str(Path(__file__).parent)!r})
from bench_replay import hundred_hz_robot
request = LogRequest(Path({str(path)!r}), hundred_hz_robot(), ReplayOptions())
out = {str(out) if out else None!r}
started = time.perf_counter()
if out is None:
    stats = load_or_replay_stats(request)
else:
    stats = replay_to_folder(request, Path(out), force=True)
elapsed = time.perf_counter() - started
rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
kernel = wmr_limit.kernel_status().describe()
print(json.dumps({{"seconds": elapsed, "ticks": stats["ticks"], "rss": rss, "kernel": kernel}}))
"""
    env = {k: v for k, v in os.environ.items() if k != "WMR_LIMIT_PURE_PYTHON"}
    if pure:
        env["WMR_LIMIT_PURE_PYTHON"] = "1"
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env
    )
    return json.loads(done.stdout.strip().splitlines()[-1])  # type: ignore[no-any-return]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--minutes", type=float, default=60.0, help="log length (default 60)")
    parser.add_argument("--keep", type=Path, default=None, help="keep the log and run here")
    parser.add_argument("--repeat", type=int, default=1, help="runs of each kind (default 1)")
    args = parser.parse_args()
    work = args.keep or Path(tempfile.mkdtemp(prefix="wmr-bench-"))
    work.mkdir(parents=True, exist_ok=True)
    log = work / "hour_ros2.mcap"
    print(
        f"machine: {platform.machine()} {platform.processor() or ''}, {os.cpu_count()} cores,"
        f" Python {platform.python_version()}, {platform.platform()};"
        f" load average {os.getloadavg()[0]:.1f}"
    )
    started = time.perf_counter()
    ticks = generate(log, args.minutes)
    print(
        f"generated {log} ({log.stat().st_size / 1e6:.1f} MB, {ticks} commands at 100 Hz)"
        f" in {time.perf_counter() - started:.1f} s"
    )
    runs: dict[tuple[str, bool], list[dict[str, Any]]] = {}
    decodes: list[float] = []
    for _ in range(args.repeat):
        decode_s, messages = bare_decode(log)
        decodes.append(decode_s)
        for kind in ("end to end", "stats"):
            for pure in (False, True):
                out = work / "run.wmr" if kind == "end to end" else None
                runs.setdefault((kind, pure), []).append(timed_replay(log, out, pure))
    decode_s = statistics.median(decodes)
    print(
        f"bare decode: {decode_s:.2f} s for {messages} messages ({messages / decode_s:,.0f} msg/s)"
        f", median of {len(decodes)}"
    )
    figures: dict[tuple[str, bool], dict[str, float]] = {}
    for (kind, pure), done in runs.items():
        seconds = statistics.median(r["seconds"] for r in done)
        rss_mb = max(r["rss"] for r in done) / 1e6
        figures[kind, pure] = {
            "seconds": seconds,
            "rate": done[0]["ticks"] / seconds,
            "rss": rss_mb,
        }
        spread = ", ".join(f"{r['seconds']:.2f}" for r in done)
        print(
            f"{kind:>10}, {done[0]['kernel']}: {seconds:.2f} s ({spread}) for {done[0]['ticks']}"
            f" ticks = {done[0]['ticks'] / seconds:,.0f} ticks/s, {seconds / decode_s:.2f}x the"
            f" bare decode, peak RSS {rss_mb:.0f} MB"
        )
    for kind in ("end to end", "stats"):
        speedup = figures[kind, True]["seconds"] / figures[kind, False]["seconds"]
        print(f"{kind:>10}: compiled {speedup:.2f}x faster than pure Python")
    end, stats = figures["end to end", False], figures["stats", False]
    ratio = end["seconds"] / decode_s

    def verdict(ok: bool) -> str:
        return "PASS" if ok else "MISS"

    print(
        f"target end to end >= 50,000 ticks/s: {end['rate']:,.0f} {verdict(end['rate'] >= 50_000)}"
    )
    print(f"target end to end <= 0.6x bare decode: {ratio:.2f}x {verdict(ratio <= 0.6)}")
    print(f"target peak RSS <= 500 MB: {end['rss']:.0f} MB {verdict(end['rss'] <= 500)}")
    print(
        f"target stats >= 100,000 ticks/s: {stats['rate']:,.0f} {verdict(stats['rate'] >= 100_000)}"
    )
    if args.keep is None:
        import shutil

        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
