"""The limiting methods side by side: time per tick, quality, replay throughput.

Usage:  python benchmarks/bench_methods.py [--problems 2000] [--paths 20] [--minutes 10]

In one run, on the paper robot:

1. time per tick of every method's ``step`` on the same recorded closed-loop problems
   (``bench_limiter.record_problems``), and of scipy SLSQP (one start, the desired ICR) on the
   infeasible ones: medians and the ratio to ``paper``;
2. quality: each method replayed (sim mode, limited servo) on the sample log and on
   ``--paths`` seeded random pilot paths (``bench_limiter.desired_path``): limited violations,
   command deviation (scaled RMS, m/s), slip RMS (m/s) and path deviation (m), and whether
   ``paper`` has zero violations and the lowest command deviation among the methods with zero
   violations;
3. replay throughput (ticks/s, end to end into a run folder) per method on a generated 100 Hz
   ROS 2 log of ``--minutes`` (issue 5 asks for the one-hour log: ``--minutes 60``).

Prints figures and verdicts; always exits 0 (a benchmark, not a test).
"""

from __future__ import annotations

import argparse
import os
import platform
import random
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_limiter import record_problems, slsqp_closest, time_call
from bench_replay import generate, hundred_hz_robot
from wmr_limit import Limiter, paper_robot
from wmr_limit.batch import LogRequest, replay_log, replay_to_folder
from wmr_limit.io.base import CommandSample
from wmr_limit.io.detect import open_log
from wmr_limit.methods import METHODS, make_limiter
from wmr_limit.replay import ReplayOptions, replay
from wmr_limit.stats import compute_stats

ROOT = Path(__file__).resolve().parents[1]


def timing(problems_count: int) -> None:
    robot = paper_robot()
    problems = record_problems(Limiter(robot), problems_count, seed=2026)
    print(f"1. time per tick on {len(problems)} recorded problems (median of 5 calls each)")
    infeasible = [p for p in problems if not p.result.feasible and p.result.desired_icr is not None]
    if not infeasible:
        print(f"   none of the {len(problems)} is infeasible, nothing to time (use more)")
        return
    chosen = {id(p) for p in infeasible}
    medians: dict[str, tuple[float, float]] = {}
    for method in METHODS:
        limiter = make_limiter(method, robot)
        for p in problems[:200]:  # warm-up
            limiter.step(p.desired, p.state)
        limiter.reset()
        step = limiter.step
        times = [time_call(lambda p=p, step=step: step(p.desired, p.state), 5) for p in problems]
        hard = [t for t, p in zip(times, problems, strict=True) if id(p) in chosen]
        medians[method] = (statistics.median(times) / 1000.0, statistics.median(hard) / 1000.0)
    paper = Limiter(robot)
    solver = []
    for p in infeasible[:300]:
        constraints = paper.constraints(p.state)
        target = p.result.desired_icr
        assert target is not None
        solver.append(
            time_call(lambda c=constraints, t=target: slsqp_closest(c, t, t, maxiter=200), 1)
        )
    base_all, base_hard = medians["paper"]
    print(
        f"   {'method':10s} {'all ticks':>10s} {'':>8s} {'infeasible':>11s} {'':>8s}"
        f"   (medians; n = {len(problems)} and {len(infeasible)})"
    )
    for method, (every, hard) in medians.items():
        print(
            f"   {method:10s} {every:7.1f} us {every / base_all:6.1f}x"
            f" {hard:8.1f} us {hard / base_hard:6.1f}x"
        )
    slsqp = statistics.median(solver) / 1000.0
    print(
        f"   {'SLSQP':10s} {'':>10s} {'':>8s} {slsqp:8.1f} us {slsqp / base_hard:6.1f}x"
        f"   (one start at the desired ICR, {len(solver)} infeasible problems)"
    )


def quality(paths: int) -> None:
    robot = paper_robot()
    print(f"2. quality: the sample log and {paths} random pilot paths, sim mode, limited servo")
    logs: list[tuple[str, list[CommandSample]]] = []
    rng = random.Random(7)
    from bench_limiter import desired_path

    for i in range(paths):
        commands = [
            CommandSample(round(k * robot.period, 9), *twist)
            for k, twist in enumerate(desired_path(rng, robot.period))
        ]
        logs.append((f"path {i}", commands))
    rows: dict[str, list[dict[str, float]]] = {m: [] for m in METHODS}
    for method in METHODS:
        options = ReplayOptions(method=method)
        with open_log(ROOT / "sample_logs" / "fig9.mcap", robot) as reader:
            _, stats = replay_log(reader, robot, options)
        rows[method].append(_figures(stats))
        for _, commands in logs:
            rows[method].append(_figures(compute_stats(replay(iter(commands), robot, options))))
    print(
        f"   {'method':10s} {'violating ticks':>16s} {'cmd dev (m/s)':>14s} {'slip (m/s)':>11s}"
        f" {'path dev (m)':>13s}   (sums of ticks; means over {paths + 1} logs)"
    )
    for method, figures in rows.items():
        print(
            f"   {method:10s} {sum(f['violations'] for f in figures):16.0f}"
            f" {statistics.mean(f['command'] for f in figures):14.4f}"
            f" {statistics.mean(f['slip'] for f in figures):11.2e}"
            f" {statistics.mean(f['path'] for f in figures):13.3f}"
        )
    clean = {m: f for m, f in rows.items() if sum(x["violations"] for x in f) == 0}
    best = min(clean, key=lambda m: statistics.mean(x["command"] for x in clean[m]))
    print(f"   methods with zero violations: {', '.join(clean)}")
    print(f"   paper has zero violations: {'YES' if 'paper' in clean else 'NO'}")
    print(
        f"   lowest command deviation among them: {best}"
        f" ({'paper, as expected' if best == 'paper' else 'NOT paper'})"
    )


def _figures(stats: dict[str, object]) -> dict[str, float]:
    return {
        "violations": float(stats["violations"]["limited"]),  # type: ignore[index]
        "command": float(stats["command_deviation_rms"]["scaled"]),  # type: ignore[index]
        "slip": float(stats["slip_rms"]["limited"]),  # type: ignore[index]
        "path": float(stats["path_deviation_max_m"]["limited"]),  # type: ignore[index]
    }


def throughput(minutes: float) -> None:
    work = Path(tempfile.mkdtemp(prefix="wmr-bench-methods-"))
    log = work / "log.mcap"
    ticks = generate(log, minutes)
    print(
        f"3. replay throughput, end to end, on a {minutes:g}-minute 100 Hz ROS 2 log"
        f" ({ticks} ticks)"
    )
    robot = hundred_hz_robot()
    for method in METHODS:
        request = LogRequest(log, robot, ReplayOptions(method=method))
        started = time.perf_counter()
        stats = replay_to_folder(request, work / f"{method}.wmr", force=True)
        elapsed = time.perf_counter() - started
        print(f"   {method:10s} {stats['ticks'] / elapsed:10,.0f} ticks/s")
    import shutil

    shutil.rmtree(work, ignore_errors=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--problems", type=int, default=2000)
    parser.add_argument("--paths", type=int, default=20)
    parser.add_argument("--minutes", type=float, default=10.0)
    args = parser.parse_args()
    print(
        f"machine: {platform.machine()}, {os.cpu_count()} cores,"
        f" Python {platform.python_version()}, {platform.platform()}"
    )
    timing(args.problems)
    quality(args.paths)
    throughput(args.minutes)


if __name__ == "__main__":
    main()
