"""Count the instructions of reading a ROS 2 log, under valgrind's callgrind, per message.

Run:  python benchmarks/callgrind_read.py [--minutes 0.5]

Reading is plain Python (no compiler, by design: only the kernel is compiled), and its
wall-clock time on this shared machine moves by a fifth between runs; instruction counts do
not.  This generates the 100 Hz ROS 2 log of ``bench_replay.py`` (``--minutes`` long: two
messages a tick, a ``Twist`` and a ``JointState``), then reads it the way a replay does
(``samples_or_blocks(open_log(...))`` into ``replay.collect_samples``; with ``--per-message``
``open_log(...).samples()``, each message decoded alone) under
``valgrind --tool=callgrind``, once with 1 pass and once with 3 passes, and prints
(count_3 - count_1) / (2 passes * messages): start-up, imports and the first pass's caches
cancel.  Needs valgrind; about a minute.  A report, not a test: it always exits 0.
"""

from __future__ import annotations

import argparse
import gc
import platform
import shutil
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _callgrind import instructions


def child(log: Path, passes: int, per_message: bool) -> None:
    """Read ``log`` ``passes`` times (under valgrind)."""
    from bench_replay import hundred_hz_robot
    from wmr_limit.io.base import samples_or_blocks
    from wmr_limit.io.detect import open_log
    from wmr_limit.replay import collect_samples

    robot = hundred_hz_robot()
    gc.disable()  # collections would land in one run and not the other
    for _ in range(passes):
        with open_log(log, robot) as reader:
            stream = reader.samples() if per_message else samples_or_blocks(reader)
            collect_samples(stream, robot, str(log))


def messages_in(log: Path) -> int:
    from bench_replay import hundred_hz_robot
    from wmr_limit.io.detect import open_log

    with open_log(log, hundred_hz_robot()) as reader:
        return sum(1 for _ in reader.samples())


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--minutes", type=float, default=0.5, help="log length (0.5)")
    parser.add_argument(
        "--per-message",
        action="store_true",
        help="read as samples() does, each message decoded alone (no blocks)",
    )
    parser.add_argument("--child", nargs=2, metavar=("LOG", "PASSES"), help="internal")
    args = parser.parse_args(argv)
    if args.child:
        child(Path(args.child[0]), int(args.child[1]), args.per_message)
        return 0
    from bench_replay import generate

    with tempfile.TemporaryDirectory(prefix="wmr-limit-callgrind-read-") as folder:
        log = Path(folder) / "log.mcap"
        generate(log, args.minutes)
        count = messages_in(log)
        print(
            f"machine: {platform.machine()}, Python {platform.python_version()};"
            f" {count:,} messages ({args.minutes:g} min at 100 Hz, Twist + JointState)"
        )
        if shutil.which("valgrind") is None:
            print("valgrind not found: apt install valgrind")
            return 0
        flags = ["--per-message"] if args.per_message else []
        one = instructions(__file__, [*flags, "--child", str(log), "1"])
        three = instructions(__file__, [*flags, "--child", str(log), "3"])
    how = "one message at a time" if args.per_message else "in blocks"
    print(f"reading ({how}) {(three - one) / (2 * count):10,.0f} instructions a message")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
