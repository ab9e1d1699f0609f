"""Message definitions and schema names shared by the MCAP readers and writers (private).

The ROS 2 definitions are written out by hand in the concatenated ``.msg`` form that rosbag2
stores in MCAP schema records (encoding ``ros2msg``), so no ROS install is needed.  Only the
fields are given, no comments: the CDR layout depends on nothing else.
"""

from __future__ import annotations

import json
from typing import Any

__all__ = [
    "CHASSIS_COMMAND",
    "CHASSIS_COMMAND_SCHEMA",
    "JOINT_STATE",
    "JOINT_STATE_MSGDEF",
    "LIBRARY",
    "LIMITER_DIAGNOSTICS",
    "LIMITER_DIAGNOSTICS_SCHEMA",
    "ROS2_MSGDEFS",
    "TWIST",
    "TWIST_MSGDEF",
    "TWIST_STAMPED",
    "TWIST_STAMPED_MSGDEF",
    "WHEEL_STATES",
    "WHEEL_STATES_SCHEMA",
    "normalize_ros_type",
    "schema_bytes",
]

#: The MCAP header's ``library`` string of every file we write: fixed (no version) so that
#: the same input gives the same bytes whatever the installed package versions.
LIBRARY = "wmr-limit"

TWIST = "geometry_msgs/msg/Twist"
TWIST_STAMPED = "geometry_msgs/msg/TwistStamped"
JOINT_STATE = "sensor_msgs/msg/JointState"

CHASSIS_COMMAND = "wmr_limit.ChassisCommand"
WHEEL_STATES = "wmr_limit.WheelStates"
LIMITER_DIAGNOSTICS = "wmr_limit.LimiterDiagnostics"

_SEPARATOR = "=" * 80

_VECTOR3 = "float64 x\nfloat64 y\nfloat64 z\n"
_TWIST_BODY = "geometry_msgs/Vector3 linear\ngeometry_msgs/Vector3 angular\n"
_HEADER = "builtin_interfaces/Time stamp\nstring frame_id\n"
_TIME = "int32 sec\nuint32 nanosec\n"


def _section(name: str, body: str) -> str:
    return f"{_SEPARATOR}\nMSG: {name}\n{body}"


TWIST_MSGDEF = _TWIST_BODY + _section("geometry_msgs/Vector3", _VECTOR3)

TWIST_STAMPED_MSGDEF = (
    "std_msgs/Header header\ngeometry_msgs/Twist twist\n"
    + _section("std_msgs/Header", _HEADER)
    + _section("builtin_interfaces/Time", _TIME)
    + _section("geometry_msgs/Twist", _TWIST_BODY)
    + _section("geometry_msgs/Vector3", _VECTOR3)
)

JOINT_STATE_MSGDEF = (
    "std_msgs/Header header\n"
    "string[] name\n"
    "float64[] position\n"
    "float64[] velocity\n"
    "float64[] effort\n"
    + _section("std_msgs/Header", _HEADER)
    + _section("builtin_interfaces/Time", _TIME)
)

#: ROS 2 type name -> its concatenated message definition (schema encoding ``ros2msg``).
ROS2_MSGDEFS = {
    TWIST: TWIST_MSGDEF,
    TWIST_STAMPED: TWIST_STAMPED_MSGDEF,
    JOINT_STATE: JOINT_STATE_MSGDEF,
}

_NUMBER_OR_NULL: dict[str, Any] = {"type": ["number", "null"]}

CHASSIS_COMMAND_SCHEMA: dict[str, Any] = {
    "title": CHASSIS_COMMAND,
    "description": "Chassis twist at the robot's reference point, REP 103 (x forward, y left).",
    "type": "object",
    "properties": {
        "vx": {"type": "number", "description": "forward velocity, m/s"},
        "vy": {"type": "number", "description": "leftward velocity, m/s"},
        "omega": {"type": "number", "description": "yaw rate, rad/s, counter-clockwise"},
    },
    "required": ["vx", "vy", "omega"],
}

WHEEL_STATES_SCHEMA: dict[str, Any] = {
    "title": WHEEL_STATES,
    "description": "Measured wheel states; null where a wheel has no value.",
    "type": "object",
    "properties": {
        "name": {"type": "array", "items": {"type": "string"}, "description": "wheel names"},
        "steer": {"type": "array", "items": _NUMBER_OR_NULL, "description": "steering, rad"},
        "drive": {
            "type": "array",
            "items": _NUMBER_OR_NULL,
            "description": "wheel angular speed, rad/s",
        },
    },
    "required": ["name", "steer", "drive"],
}

LIMITER_DIAGNOSTICS_SCHEMA: dict[str, Any] = {
    "title": LIMITER_DIAGNOSTICS,
    "description": "Per-tick diagnostics of the wmr-limit limiter (SI units).",
    "type": "object",
    "additionalProperties": True,
}


def schema_bytes(schema: dict[str, Any]) -> bytes:
    """A JSON schema as the compact, key-order-preserving bytes stored in MCAP."""
    return json.dumps(schema, separators=(",", ":")).encode("utf-8")


def normalize_ros_type(name: str) -> str:
    """``geometry_msgs/Twist`` and ``geometry_msgs/msg/Twist`` both as ``.../msg/...``."""
    parts = name.split("/")
    if len(parts) == 2 and all(parts):
        return f"{parts[0]}/msg/{parts[1]}"
    return name
