"""Read speed of each reader on a generated 60 s, 100 Hz log (commands + wheel states).

Run:  python tests/io/bench_io_read.py      (not collected by pytest; prints messages/s)
"""

from __future__ import annotations

import math
import sys
import tempfile
import time
from pathlib import Path

from wmr_limit.io import writers
from wmr_limit.io.base import CommandSample, WheelSample
from wmr_limit.io.detect import open_log
from wmr_limit.robot import paper_robot


def main(repeat: int = 5) -> None:
    robot = paper_robot()
    ticks = 6000  # 60 s at 100 Hz
    commands = [
        CommandSample(k / 100, math.sin(k / 300), 0.1 * math.cos(k / 70), 0.3) for k in range(ticks)
    ]
    states = [
        WheelSample(k / 100, tuple(0.1 * i + k / 1e4 for i in range(4)), (5.0,) * 4)
        for k in range(ticks)
    ]
    with tempfile.TemporaryDirectory() as folder:
        out = Path(folder)
        files = {
            "csv": out / "log.csv",
            "mcap-json": out / "log_json.mcap",
            "mcap-ros2 Twist": out / "log_ros2.mcap",
            "mcap-ros2 TwistStamped": out / "log_ros2_stamped.mcap",
        }
        writers.write_log_csv(files["csv"], robot, commands, states)
        writers.write_log_mcap_json(files["mcap-json"], robot, commands, states)
        writers.write_log_mcap_ros2(files["mcap-ros2 Twist"], robot, commands, states)
        writers.write_log_mcap_ros2(
            files["mcap-ros2 TwistStamped"], robot, commands, states, stamped=True
        )
        print(f"python {sys.version.split()[0]}, {2 * ticks} messages per log, best of {repeat}")
        for label, path in files.items():
            best = math.inf
            for _ in range(repeat):
                with open_log(path, robot) as reader:
                    start = time.perf_counter()
                    count = sum(1 for _ in reader.samples())
                    best = min(best, time.perf_counter() - start)
            print(f"{label:24s} {count / best:10.0f} messages/s  ({best * 1e3:.0f} ms)")


if __name__ == "__main__":
    main()
