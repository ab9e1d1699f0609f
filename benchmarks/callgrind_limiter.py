"""Count the instructions the limiter runs per tick, under valgrind's callgrind.

Run:  python benchmarks/callgrind_limiter.py [--ticks N] [--seed S] [--save F | --load F]

Wall-clock medians on a shared 2-core VM move by 5-60 % from run to run with the load of
its neighbours; instruction counts do not depend on them (the same code, inputs and
interpreter give counts within a few per cent; the garbage collector is off and, where
``setarch`` exists, address randomisation too).  This script records the closed-loop problems of
``bench_limiter.py`` (same seed), then runs ``Limiter._limit`` on the first ``--ticks``
feasible and infeasible ones under ``valgrind --tool=callgrind``, once with 1 pass and once
with 5 passes over them, and prints (count_5 - count_1) / (4 passes * ticks): start-up,
imports and warm-up cancel out.  Needs valgrind (Debian: ``apt install valgrind``); takes
about a minute.  A report, not a test: it always exits 0.
"""

from __future__ import annotations

import argparse
import gc
import pickle
import shutil
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path

from wmr_limit import Limiter, Twist, WheelState, paper_robot

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _callgrind import instructions

Plain = tuple[
    tuple[float, float, float],
    tuple[float, ...],
    tuple[float, ...],
    tuple[float, ...] | None,
    tuple[float, float, float] | None,
]


def record(count: int, seed: int) -> dict[str, list[Plain]]:
    """The recorded problems of bench_limiter.py, as plain tuples, by kind."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from bench_limiter import record_problems

    problems = record_problems(Limiter(paper_robot()), 4000, seed)
    kinds: dict[str, list[Plain]] = {"feasible": [], "infeasible": []}
    for p in problems:
        kind = {"feasible": "feasible", "edge": "infeasible", "vertex": "infeasible"}.get(
            p.result.case
        )
        if kind is None or len(kinds[kind]) >= count:
            continue
        drive = tuple(p.state.drive) if p.state.drive is not None else None
        previous = tuple(p.previous) if p.previous is not None else None
        kinds[kind].append(
            (tuple(p.desired), tuple(p.state.steer), tuple(p.state.steer_rate), drive, previous)  # type: ignore[arg-type]
        )
    return kinds


def child(path: str, kind: str, passes: int) -> None:
    """Run the ticks of ``kind`` ``passes`` times (under valgrind)."""
    with Path(path).open("rb") as f:
        kinds: dict[str, list[Plain]] = pickle.load(f)
    limiter = Limiter(paper_robot())
    calls = [
        (
            Twist(*desired),
            WheelState(steer, rate, drive),
            Twist(*previous) if previous is not None else None,
        )
        for desired, steer, rate, drive, previous in kinds[kind]
    ]
    limit = limiter._limit
    gc.disable()  # collections would land in one run and not the other
    for _ in range(passes):
        for desired, state, previous in calls:
            limit(desired, state, previous)


def count(path: str, kind: str, passes: int) -> int:
    return instructions(__file__, ["--child", path, kind, str(passes)])


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--ticks", type=int, default=900, help="ticks of each kind (900)")
    parser.add_argument("--seed", type=int, default=2026, help="path generator seed")
    parser.add_argument(
        "--save", type=Path, help="also write the recorded problems to this file (pickle)"
    )
    parser.add_argument(
        "--load",
        type=Path,
        help="count on problems saved by --save instead of recording them: the same ticks for"
        " two versions of the code (the recording runs the current limiter in the loop)",
    )
    parser.add_argument("--child", nargs=3, metavar=("FILE", "KIND", "PASSES"), help="internal")
    args = parser.parse_args(argv)
    if args.child:
        child(args.child[0], args.child[1], int(args.child[2]))
        return 0
    if shutil.which("valgrind") is None:
        print("valgrind not found: apt install valgrind")
        return 0
    if args.load is not None:
        with args.load.open("rb") as f:
            kinds = pickle.load(f)
    else:
        kinds = record(args.ticks, args.seed)
    if args.save is not None:
        with args.save.open("wb") as f:
            pickle.dump(kinds, f)
    with tempfile.TemporaryDirectory() as tmp:
        path = str(Path(tmp) / "problems.pkl")
        with Path(path).open("wb") as f:
            pickle.dump(kinds, f)
        print(f"instructions per tick, Limiter._limit, paper robot (seed {args.seed}):")
        for kind, ticks in kinds.items():
            if not ticks:
                print(f"  {kind:<11} n=0")
                continue
            once, five = count(path, kind, 1), count(path, kind, 5)
            print(f"  {kind:<11} n={len(ticks):<5} {(five - once) / (4 * len(ticks)):>10,.0f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
