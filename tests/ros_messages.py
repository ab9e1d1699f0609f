"""ROS 2 message dicts for hand-made test logs (shared by tests/io and tests/hardening)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any


def twist(vx: float, vy: float = 0.0, omega: float = 0.0) -> dict[str, Any]:
    """A geometry_msgs/msg/Twist as a dict: (vx, vy) m/s, omega rad/s."""
    return {"linear": {"x": vx, "y": vy, "z": 0.0}, "angular": {"x": 0.0, "y": 0.0, "z": omega}}


def joint_state(
    names: Sequence[str], position: Sequence[float], velocity: Sequence[float]
) -> dict[str, Any]:
    """A sensor_msgs/msg/JointState as a dict, zero stamp, no efforts."""
    return {
        "header": {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": ""},
        "name": list(names),
        "position": list(position),
        "velocity": list(velocity),
        "effort": [],
    }
