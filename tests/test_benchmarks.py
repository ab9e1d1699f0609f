"""Every script in ``benchmarks/`` still runs, on inputs small enough for the suite.

Benchmarks are not tests (their figures are not asserted: the machines are shared and
noisy), but a script that no longer runs is a figure nobody can measure again:
``breakdown_limiter.py`` patched a function the limiter had stopped using and raised
AttributeError for weeks before this test existed, and ``bench_methods.py`` raised
StatisticsError when asked for fewer problems than it takes to meet an infeasible one.  Each
script runs here in a fresh interpreter with tiny sizes, in a scratch folder, and must exit 0,
print no traceback and print the line its report is read for.  The callgrind scripts need
valgrind, which a clean machine lacks: their workload (the ``--child`` part valgrind runs) runs
here directly instead.
"""

from __future__ import annotations

import importlib.util
import os
import pickle
import subprocess
import sys
from pathlib import Path

import pytest

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"
SOURCE = Path(__file__).resolve().parents[1] / "src"

pytestmark = pytest.mark.slow

# script, its arguments, a piece of the line its report is read for.
RUNS = [
    (
        "bench_limiter.py",
        ["--problems", "300", "--repeat", "2", "--slsqp-problems", "5", "--slsqp-repeat", "1"],
        "infeasible tick median",
    ),
    ("breakdown_limiter.py", ["--problems", "300", "--repeat", "1"], "set values for the answer"),
    ("bench_methods.py", ["--problems", "50", "--paths", "1", "--minutes", "0.05"], "ticks/s"),
    ("bench_methods.py", ["--problems", "400", "--paths", "1", "--minutes", "0.05"], "SLSQP"),
    ("bench_replay.py", ["--minutes", "0.05"], "target stats >= 100,000 ticks/s"),
    ("bench_write.py", ["--minutes", "0.05", "--repeat", "1"], "byte-identical old vs new: yes"),
    ("phases_replay.py", ["--minutes", "0.05", "--repeat", "1"], "writing: commands.mcap"),
    ("memory_replay.py", ["--minutes", "0.05"], "peak RSS (getrusage)"),
    ("memory_replay.py", ["--minutes", "0.05", "--state-source", "log", "--stats"], "peak RSS"),
    ("ab_replay.py", [str(SOURCE), "--minutes", "0.05", "--rounds", "1"], "stats: old / new"),
]


def run_script(script: str, args: list[str], cwd: Path) -> subprocess.CompletedProcess[str]:
    """Run ``script`` in ``cwd`` with a temporary folder of its own, which it must leave
    empty (ab_replay.py once left its log and runs behind: 3.2 GB over a day)."""
    scratch = cwd / "tmp"
    scratch.mkdir(exist_ok=True)
    done = subprocess.run(
        [sys.executable, str(BENCHMARKS / script), *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
        env={**os.environ, "TMPDIR": str(scratch)},
    )
    # (Dask keeps its workers' scratch folder in the temporary folder: its own, not ours.)
    left = sorted(p.name for p in scratch.iterdir() if p.name != "dask-scratch-space")
    assert left == [], f"{script} left files behind"
    return done


def assert_ran(done: subprocess.CompletedProcess[str], marker: str) -> None:
    report = done.stdout + done.stderr
    assert done.returncode == 0, report[-2000:]
    assert "Traceback" not in report, report[-2000:]
    assert marker in done.stdout, done.stdout[-2000:]


@pytest.mark.parametrize(
    ("script", "args", "marker"),
    RUNS,
    ids=[f"{script}-{i}" for i, (script, _, _) in enumerate(RUNS)],
)
def test_benchmark_runs(script: str, args: list[str], marker: str, tmp_path: Path) -> None:
    assert_ran(run_script(script, args, tmp_path), marker)


def test_every_benchmark_is_run_here() -> None:
    """A new script in benchmarks/ is added to this file (or to the list below, with why)."""
    covered = {script for script, _, _ in RUNS} | {
        "bench_fleet.py",  # below: needs the fleet extra
        "callgrind_limiter.py",  # below: the workload, without valgrind
        "callgrind_loop.py",
        "callgrind_read.py",
        "fuzz_atheris.py",  # below: needs atheris
    }
    scripts = {p.name for p in BENCHMARKS.glob("*.py") if not p.name.startswith("_")}
    assert scripts == covered


@pytest.mark.skipif(
    importlib.util.find_spec("distributed") is None, reason="the fleet extra is not installed"
)
def test_bench_fleet_runs(tmp_path: Path) -> None:
    args = ["--logs", "4", "--minutes", "0.05", "--workers", "1", "--chunks", "1"]
    assert_ran(run_script("bench_fleet.py", [*args, "--no-separate"], tmp_path), "chunk ratios")


def test_fuzz_script_runs_or_says_why(tmp_path: Path) -> None:
    done = run_script("fuzz_atheris.py", ["-atheris_runs=20"], tmp_path)
    if importlib.util.find_spec("atheris") is None:
        assert done.returncode == 0, done.stderr[-2000:]
        assert "atheris" in done.stdout + done.stderr
    else:
        assert done.returncode == 0, (done.stdout + done.stderr)[-2000:]


def test_callgrind_limiter_workload_runs(tmp_path: Path) -> None:
    sys.path.insert(0, str(BENCHMARKS))
    try:
        import callgrind_limiter
    finally:
        sys.path.remove(str(BENCHMARKS))
    kinds = callgrind_limiter.record(3, 2026)
    assert {kind: len(ticks) for kind, ticks in kinds.items()} == {"feasible": 3, "infeasible": 3}
    problems = tmp_path / "problems.pkl"
    problems.write_bytes(pickle.dumps(kinds))
    for kind in kinds:
        done = run_script("callgrind_limiter.py", ["--child", str(problems), kind, "2"], tmp_path)
        assert done.returncode == 0, done.stderr[-2000:]


@pytest.mark.parametrize("pilot", ["track", "none"])
def test_callgrind_loop_workload_runs(pilot: str, tmp_path: Path) -> None:
    done = run_script("callgrind_loop.py", ["--child", "20", pilot, "2"], tmp_path)
    assert done.returncode == 0, done.stderr[-2000:]


def test_callgrind_read_workload_runs(tmp_path: Path) -> None:
    log = BENCHMARKS.parent / "sample_logs" / "fig9_ros2.mcap"
    done = run_script("callgrind_read.py", ["--child", str(log), "2"], tmp_path)
    assert done.returncode == 0, done.stderr[-2000:]
