"""What ``wmr-limit info`` prints about a log: format, topics, types, counts, rates, joints.

Log times are printed exactly, from the readers' integer nanoseconds: the start (the first
message's log time, ``t = 0`` of every output of a replay), the end, and the span between.
"""

from __future__ import annotations

import json
import shlex
from pathlib import Path

from wmr_limit.io.base import LogInfo
from wmr_limit.io.csv_log import CsvOptions
from wmr_limit.robot import Robot

__all__ = ["describe_log"]


def describe_log(
    log: Path,
    robot: Robot,
    cmd_topic: str | None = None,
    state_topic: str | None = None,
    csv_options: CsvOptions | None = None,
) -> str:
    """What ``wmr-limit info`` prints: topics, types, counts, rates, joints, and their use.

    Raises:
        LogReadError: the log cannot be opened (as :func:`~wmr_limit.io.detect.open_log`).
    """
    from wmr_limit.io.detect import open_log

    with open_log(
        log, robot, cmd_topic=cmd_topic, state_topic=state_topic, csv_options=csv_options
    ) as reader:
        summary = reader.info()
    lines = [f"{log}", f"  format     {summary.format}"]
    start = _stamp(summary.start_ns, summary.start_time)
    if start is not None:
        lines.append(f"  start      {start} s log time (t = 0 of every output)")
    end = _stamp(summary.end_ns, summary.end_time)
    if end is not None:
        lines.append(f"  end        {end} s log time")
    lines.append(f"  span       {summary.span:.3f} s, first message to last")
    lines += _topic_lines(summary)
    lines.append(f"  commands   from {reader.command_topic} ({reader.command_type})")
    if reader.has_wheel_states:
        lines.append("  wheel states: yes")
    else:
        lines.append("  wheel states: none (only --state sim is possible)")
    if summary.joint_names:
        lines += _joint_lines(summary, robot)
    if summary.wheel_names:
        lines.append(f"  wheels     {', '.join(summary.wheel_names)}")
    lines += [f"  note: {note}" for note in summary.notes]
    lines += [f"  warning: {warning}" for warning in reader.warnings]
    return "\n".join(lines)


def _stamp(ns: int | None, seconds: float | None) -> str | None:
    """A log time as exact decimal seconds (from integer ns), else as the float it is."""
    if ns is None:
        return None if seconds is None else f"{seconds:.9f}"
    whole, fraction = divmod(abs(ns), 1_000_000_000)
    return f"{'-' if ns < 0 else ''}{whole}.{fraction:09d}"


def _topic_lines(summary: LogInfo) -> list[str]:
    """One line per topic: name, type, encoding, count and rate."""
    lines = ["  topics"]
    width = max((len(t.name) for t in summary.topics), default=5)
    for topic in summary.topics:
        rate = f"{topic.rate_hz:.1f} Hz" if topic.rate_hz is not None else "-"
        lines.append(
            f"    {topic.name.ljust(width)}  {topic.message_type}  ({topic.encoding})"
            f"  {topic.count} messages  {rate}"
        )
    return lines


def _joint_lines(summary: LogInfo, robot: Robot) -> list[str]:
    """The log's joints, whether each joint the robot uses is among them, and the
    ``joint_prefix`` that would make them all fit when the names differ only by one."""
    lines = [f"  joints     {', '.join(summary.joint_names)}", f"  robot '{robot.name}' uses"]
    seen = set(summary.joint_names)
    joints = zip(robot.wheels, robot.steer_joints, robot.drive_joints, strict=True)
    for wheel, steer, drive in joints:
        for role, joint in (("steer", steer), ("drive", drive)):
            mark = "ok" if joint in seen else "MISSING"
            lines.append(f"    {wheel.name} {role}: {joint} [{mark}]")
    if not all(j in seen for j in robot.steer_joints + robot.drive_joints):
        from wmr_limit.io.mcap_ros2 import find_joint_prefix

        prefix = find_joint_prefix(robot, seen)
        if prefix is not None:
            lines.append(
                f"  hint: the log's joints are the robot's with the prefix {prefix!r}: pass"
                f" --joint-prefix {shlex.quote(prefix)}, or set joint_prefix = {json.dumps(prefix)}"
                " in the robot file"
            )
    return lines
