"""Count the instructions of the replay's per-tick loop, under valgrind's callgrind.

Run:  python benchmarks/callgrind_loop.py [--ticks 600] [--pilot track|none] [--pure]

Wall-clock figures of the loop on this shared machine move by a quarter between runs, more
than most changes to it gain; instruction counts do not.  This runs ``replay.run_ticks`` (the
loop and the packing of its record) on the first ``--ticks`` commands of the sample drive at
100 Hz (``bench_replay.hundred_hz_robot``, simulated states, the default options but
``--pilot``) under ``valgrind --tool=callgrind``, once with 1 pass and once with 3 passes,
and prints (count_3 - count_1) / (2 passes * ticks): start-up, imports and warm-up cancel.
The compiled kernel, and with ``--pure`` also the pure-Python one (``WMR_LIMIT_PURE_PYTHON=1``)
for the ratio.  The garbage collector is off, address randomisation too where ``setarch``
exists.  Needs valgrind; about a minute a kernel.  A report, not a test: it always exits 0.

Measured with it on 2026-12-23 (issue 14), ``--pure``: 181,430 instructions a piloted tick
compiled against 249,105 pure Python (1.37x fewer); after the changes it measured, 129,105
compiled (docs/performance.md, issue 14's third part, lists them and what was tried).
"""

from __future__ import annotations

import argparse
import gc
import os
import platform
import shutil
import sys
from collections.abc import Sequence
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _callgrind import instructions


def child(ticks: int, pilot: str, passes: int) -> None:
    """Run the loop ``passes`` times (under valgrind)."""
    import numpy as np

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from bench_replay import hundred_hz_robot
    from wmr_limit.limiter import WheelState
    from wmr_limit.pilot import PilotMode
    from wmr_limit.replay import ReplayOptions, run_ticks
    from wmr_limit.samples import fig9_log

    robot = hundred_hz_robot()
    commands, _ = fig9_log(robot)
    desired = np.array([[c.vx, c.vy, c.omega] for c in commands[:ticks]], dtype=np.float64)
    options = ReplayOptions(pilot=PilotMode(pilot))
    gc.disable()  # collections would land in one run and not the other
    for _ in range(passes):
        run_ticks(robot, options, desired, WheelState.at_rest(len(robot.wheels)), None)


def count(ticks: int, pilot: str, passes: int, pure: bool) -> int:
    env = {k: v for k, v in os.environ.items() if k != "WMR_LIMIT_PURE_PYTHON"}
    if pure:
        env["WMR_LIMIT_PURE_PYTHON"] = "1"
    return instructions(__file__, ["--child", str(ticks), pilot, str(passes)], env)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--ticks", type=int, default=600, help="ticks of the drive (600)")
    parser.add_argument("--pilot", choices=("track", "none"), default="track")
    parser.add_argument("--pure", action="store_true", help="also the pure-Python kernel")
    parser.add_argument("--child", nargs=3, metavar=("TICKS", "PILOT", "PASSES"), help="internal")
    args = parser.parse_args(argv)
    if args.child:
        child(int(args.child[0]), args.child[1], int(args.child[2]))
        return 0
    if shutil.which("valgrind") is None:
        print("valgrind not found: apt install valgrind")
        return 0
    print(
        f"machine: {platform.machine()}, Python {platform.python_version()};"
        f" {args.ticks} ticks, pilot {args.pilot}, simulated states"
    )
    per_tick: dict[str, float] = {}
    for name, pure in (("compiled", False), ("pure Python", True))[: 2 if args.pure else 1]:
        one = count(args.ticks, args.pilot, 1, pure)
        three = count(args.ticks, args.pilot, 3, pure)
        per_tick[name] = (three - one) / (2 * args.ticks)
        print(f"{name:12s} {per_tick[name]:10,.0f} instructions a tick", flush=True)
    if len(per_tick) == 2:
        print(f"compiled runs {per_tick['pure Python'] / per_tick['compiled']:.2f}x fewer")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
