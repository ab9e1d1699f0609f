"""What ``wmr-limit info`` prints about a log: format, topics, types, counts, rates, joints."""

from __future__ import annotations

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
    lines = [
        f"{log}",
        f"  format     {summary.format}",
        f"  duration   {summary.duration:.3f} s",
    ]
    if summary.start_time is not None:
        lines.append(f"  start      {summary.start_time:.9f} s (log clock)")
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
    """The log's joints, and whether each joint the robot uses is among them."""
    lines = [f"  joints     {', '.join(summary.joint_names)}", f"  robot '{robot.name}' uses"]
    seen = set(summary.joint_names)
    for wheel in robot.wheels:
        for role, joint in (("steer", wheel.steer_joint), ("drive", wheel.drive_joint)):
            mark = "ok" if joint in seen else "MISSING"
            lines.append(f"    {wheel.name} {role}: {joint} [{mark}]")
    return lines
