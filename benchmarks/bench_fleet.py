"""Fleet throughput: many one-minute logs replayed on a Dask cluster against ``--jobs``.

Usage:  python benchmarks/bench_fleet.py [--logs 1000] [--minutes 1] [--rate 20] [--workers 2]
                                         [--chunks 10] [--no-separate] [--keep DIR]

Generates ``--logs`` ROS 2 MCAP logs with the project's sample writers (the sample drive of
``wmr_limit.samples``, repeated, each log a window of it starting at another time; not
committed), then replays all of them into run folders, in this one run:

* ``jobs`` against ``cluster``, interleaved: the logs in ``--chunks`` chunks, each chunk
  replayed by ``batch.replay_all(..., jobs=W)`` (the process pool of ``--jobs W``) and by
  ``batch.replay_all(..., scheduler=ADDRESS)`` on a LocalCluster of W single-threaded worker
  processes as ``--scheduler local`` starts it (kept for the whole comparison; its start-up
  is timed apart), which goes first alternating: on a shared machine the load drifts, and
  both see the same drift.  The LocalCluster's scheduler runs in this process, whose RSS is
  sampled.
* ``separate`` (unless ``--no-separate``): the README's three commands, a ``dask scheduler``
  process and ``dask worker --nworkers W --nthreads 1``, and ``--scheduler ADDRESS`` over all
  the logs: the scheduler process's own peak RSS and CPU time per task, the basis of the
  extrapolation to N workers.

Prints logs/s and ticks/s, the ratio of the cluster to ``jobs`` (target: within 10 %), memory,
and the machine's load average (the machine may be shared).
Always exits 0 (a benchmark, not a test).
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from wmr_limit import batch
from wmr_limit.batch import LogRequest
from wmr_limit.errors import WmrLimitError
from wmr_limit.io.base import CommandSample, WheelSample
from wmr_limit.replay import ReplayOptions
from wmr_limit.robot import Robot, paper_robot


def robot_at(rate_hz: float) -> Robot:
    base = paper_robot()
    return Robot(
        name=f"paper-4ws-{rate_hz:g}hz",
        period=1.0 / rate_hz,
        wheels=base.wheels,
        reference_point=base.reference_point,
    )


def generate(folder: Path, count: int, minutes: float, robot: Robot) -> list[Path]:
    """``count`` logs of ``minutes`` each: windows of the sample drive repeated, log i starting
    ``i * 7`` ticks later than log i - 1 (wrapping around the drive), re-timed from 0."""
    from wmr_limit.io.writers import write_log_mcap_ros2
    from wmr_limit.samples import DURATION, fig9_log

    commands, states = fig9_log(robot)
    length = round(minutes * 60.0 / robot.period)
    repeats = math.ceil(length / len(commands)) + 1
    drive_c: list[CommandSample] = []
    drive_s: list[WheelSample] = []
    for r in range(repeats):
        offset = r * DURATION
        drive_c += [c._replace(t=round(c.t + offset, 9)) for c in commands]
        drive_s += [s._replace(t=round(s.t + offset, 9)) for s in states]
    paths = []
    for i in range(count):
        start = (i * 7) % len(commands)
        t0 = drive_c[start].t
        window_c = [c._replace(t=round(c.t - t0, 9)) for c in drive_c[start : start + length]]
        window_s = [s._replace(t=round(s.t - t0, 9)) for s in drive_s[start : start + length]]
        path = folder / f"log_{i:05d}.mcap"
        write_log_mcap_ros2(path, robot, window_c, window_s)
        paths.append(path)
    return paths


def load() -> str:
    one, five, fifteen = os.getloadavg()
    return f"load average {one:.2f} {five:.2f} {fifteen:.2f}"


@contextmanager
def sampled_rss(pid: int) -> Iterator[list[float]]:
    """Peak and first RSS (bytes) of process ``pid`` while the block runs, every 0.2 s."""
    import psutil

    process = psutil.Process(pid)
    seen = [float(process.memory_info().rss)]
    stop = threading.Event()

    def sample() -> None:
        while not stop.wait(0.2):
            try:
                seen.append(float(process.memory_info().rss))
            except psutil.Error:
                return

    thread = threading.Thread(target=sample, daemon=True)
    thread.start()
    try:
        yield seen
    finally:
        stop.set()
        thread.join()


def replay(
    requests: list[LogRequest], out: Path, run: Callable[..., Iterator[object]], **options: Any
) -> tuple[float, int]:
    """Seconds for replaying every request into ``out``, and the ticks replayed."""
    logs = [r.log for r in requests]
    outs = batch.out_dirs(logs, out)
    started = time.perf_counter()
    ticks = 0
    for outcome in run(requests, outs, **options):
        if isinstance(outcome, WmrLimitError):
            raise SystemExit(f"bench_fleet: a replay failed: {outcome}")
        assert isinstance(outcome, dict)
        ticks += int(outcome["ticks"])
    elapsed = time.perf_counter() - started
    shutil.rmtree(out, ignore_errors=True)
    return elapsed, ticks


@contextmanager
def local_cluster(workers: int) -> Iterator[str]:
    """A LocalCluster as ``--scheduler local`` starts it, kept for the whole comparison."""
    import logging

    from distributed import LocalCluster

    with LocalCluster(
        n_workers=workers,
        threads_per_worker=1,
        dashboard_address=":0",
        silence_logs=logging.CRITICAL,
        preload=["wmr_limit.fleet"],
    ) as cluster:
        yield cluster.scheduler_address


def cluster_start_seconds(workers: int) -> float:
    import logging

    from distributed import Client, LocalCluster

    started = time.perf_counter()
    with (
        LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            dashboard_address=":0",
            silence_logs=logging.CRITICAL,
        ) as cluster,
        Client(cluster) as client,
    ):
        client.wait_for_workers(workers)
        return time.perf_counter() - started


@contextmanager
def separate_cluster(workers: int, folder: Path) -> Iterator[tuple[str, int]]:
    """``dask scheduler`` and ``dask worker`` processes, as the README starts them: the
    scheduler's address and pid."""
    file = folder / "scheduler.json"
    python = [sys.executable, "-m", "dask"]
    quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}
    scheduler = subprocess.Popen(
        [*python, "scheduler", "--host", "127.0.0.1", "--port", "0", "--dashboard-address", ":0",
         "--scheduler-file", str(file)],
        **quiet,
    )  # fmt: skip
    worker = None
    try:
        deadline = time.monotonic() + 60
        while not file.exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        import json

        address = json.loads(file.read_text())["address"]
        worker = subprocess.Popen(
            [*python, "worker", address, "--nworkers", str(workers), "--nthreads", "1",
             "--dashboard-address", ":0", "--host", "127.0.0.1"],
            **quiet,
        )  # fmt: skip
        yield address, scheduler.pid
    finally:
        for process in (worker, scheduler):
            if process is not None:
                process.terminate()
                try:
                    process.wait(timeout=20)
                except subprocess.TimeoutExpired:
                    process.kill()


def report(name: str, seconds: float, ticks: int, logs: int, base: float | None) -> None:
    ratio = "" if base is None else f"  ({seconds / base:.3f}x the jobs time)"
    print(
        f"{name:>9}: {seconds:7.2f} s, {logs / seconds:7.2f} logs/s, {ticks / seconds:9,.0f}"
        f" ticks/s{ratio}"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--logs", type=int, default=1000, help="how many logs (default 1000)")
    parser.add_argument("--minutes", type=float, default=1.0, help="log length (default 1)")
    parser.add_argument("--rate", type=float, default=20.0, help="control rate, Hz (default 20)")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="W (cores)")
    parser.add_argument("--chunks", type=int, default=10, help="interleaved chunks (default 10)")
    parser.add_argument("--no-separate", action="store_true", help="skip the separate scheduler")
    parser.add_argument("--keep", type=Path, default=None, help="keep the logs here")
    args = parser.parse_args()
    work = args.keep or Path(tempfile.mkdtemp(prefix="wmr-bench-fleet-"))
    logs_dir = work / "logs"
    logs_dir.mkdir(parents=True, exist_ok=True)
    robot = robot_at(args.rate)
    print(
        f"machine: {platform.machine()}, {os.cpu_count()} cores, Python"
        f" {platform.python_version()}, {platform.platform()}"
    )
    started = time.perf_counter()
    paths = sorted(logs_dir.glob("log_*.mcap"))
    if len(paths) != args.logs:
        shutil.rmtree(logs_dir)
        logs_dir.mkdir()
        paths = generate(logs_dir, args.logs, args.minutes, robot)
    size = sum(p.stat().st_size for p in paths)
    print(
        f"{len(paths)} logs of {args.minutes:g} min at {args.rate:g} Hz ({size / 1e6:.0f} MB)"
        f" ready in {time.perf_counter() - started:.1f} s; {args.workers} workers each way"
    )
    requests = [LogRequest(p, robot, ReplayOptions()) for p in paths]
    out = work / "runs"
    n = len(requests)
    ticks = 0

    start_s = cluster_start_seconds(args.workers)
    print(f"LocalCluster of {args.workers} workers: start and close {start_s:.2f} s")
    chunks = [requests[i :: args.chunks] for i in range(args.chunks)]
    jobs_s = cluster_s = 0.0
    ratios = []
    with local_cluster(args.workers) as address, sampled_rss(os.getpid()) as rss:
        replay(requests[: 2 * args.workers], out, batch.replay_all, scheduler=address)  # warm
        replay(requests[: 2 * args.workers], out, batch.replay_all, jobs=args.workers)
        for k, chunk in enumerate(chunks):
            before = load()
            # Alternating which goes first cancels a load that drifts during a chunk.
            first_jobs = k % 2 == 0
            timings = {}
            for mode in ("jobs", "cluster") if first_jobs else ("cluster", "jobs"):
                options: dict[str, object] = (
                    {"jobs": args.workers} if mode == "jobs" else {"scheduler": address}
                )
                timings[mode], counted = replay(chunk, out, batch.replay_all, **options)
                ticks += counted if mode == "jobs" else 0
            jobs_s += timings["jobs"]
            cluster_s += timings["cluster"]
            ratios.append(timings["cluster"] / timings["jobs"])
            print(
                f"chunk {k + 1:2d}/{args.chunks}: {len(chunk)} logs, jobs {timings['jobs']:6.2f} s,"
                f" cluster {timings['cluster']:6.2f} s ({ratios[-1]:.3f}x); {before}"
            )
    print(f"after: {load()}")
    report("jobs", jobs_s, ticks, n, None)
    report("cluster", cluster_s, ticks, n, jobs_s)
    report("local", cluster_s + start_s, ticks, n, jobs_s)
    print("  (local: the cluster's time plus its start, what --scheduler local takes)")
    print(
        f"chunk ratios: median {statistics.median(ratios):.3f}x, from {min(ratios):.3f}x to"
        f" {max(ratios):.3f}x"
    )
    print(
        f"this process (client + the LocalCluster's scheduler) RSS: {rss[0] / 1e6:.0f} MB at"
        f" start, peak {max(rss) / 1e6:.0f} MB"
    )
    ratio = cluster_s / jobs_s
    print(f"target: cluster within 10 % of --jobs: {ratio:.3f}x"
          f" {'PASS' if ratio <= 1.10 else 'MISS'}")  # fmt: skip

    if not args.no_separate:
        import psutil

        with separate_cluster(args.workers, work) as (address, pid):
            from distributed import Client

            with Client(address) as probe:  # every worker up before the clock starts
                probe.wait_for_workers(args.workers, timeout=60)
            replay(requests[: 2 * args.workers], out, batch.replay_all, scheduler=address)
            scheduler = psutil.Process(pid)

            def cpu_s() -> float:
                return float(sum(scheduler.cpu_times()[:2]))

            idle_start, idle_cpu = time.perf_counter(), cpu_s()
            time.sleep(5.0)  # the scheduler's own pace with idle workers (heartbeats)
            idle_rate = (cpu_s() - idle_cpu) / (time.perf_counter() - idle_start)
            print(f"[separate] before: {load()}")
            cpu_before = cpu_s()
            with sampled_rss(pid) as rss:
                sep_s, sep_ticks = replay(requests, out, batch.replay_all, scheduler=address)
            print(f"[separate] after:  {load()}")
            cpu = cpu_s() - cpu_before - idle_rate * sep_s
        assert sep_ticks == ticks
        report("separate", sep_s, ticks, n, None)
        print(
            f"scheduler process (after a warm-up batch): RSS {rss[0] / 1e6:.0f} MB before, peak"
            f" {max(rss) / 1e6:.0f} MB (+{(max(rss) - rss[0]) / 1e3 / n:.1f} kB per task queued);"
            f" CPU {cpu:.2f} s beyond its idle {idle_rate * 1e3:.1f} ms/s"
            f" ({1e3 * cpu / n:.2f} ms per task: saturated near {n / cpu:,.0f} tasks/s)"
        )
        per_worker = n / sep_s / args.workers
        print(
            f"extrapolation: {per_worker:.2f} logs/s per worker; N workers ~ N x that until the"
            f" scheduler's {n / cpu:,.0f} tasks/s, i.e. up to ~{n / cpu / per_worker:,.0f} workers"
        )
    if args.keep is None:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
