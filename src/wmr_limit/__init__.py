"""wmr-limit: feasible drive commands for wheeled mobile robots with steered wheels.

The core (robot, kinematics, limits, region, limiter, servo) is pure numpy and math; I/O,
replay, statistics and plotting build on it.  Frames and units: REP 103, SI.
"""

from __future__ import annotations

from wmr_limit.errors import ConfigError, LimiterError, LogReadError, OutputError, WmrLimitError
from wmr_limit.kinematics import Twist, inverse_kinematics, odometry
from wmr_limit.limiter import Limiter, LimiterOptions, StepResult, WheelState, limit_command
from wmr_limit.limits import SteeringWindow, steering_window
from wmr_limit.region import Region, region_fast, region_reference
from wmr_limit.robot import Limits, Robot, Wheel, load_robot, paper_robot, robot_to_toml

__version__ = "0.1.0"

__all__ = [
    "ConfigError",
    "Limiter",
    "LimiterError",
    "LimiterOptions",
    "Limits",
    "LogReadError",
    "OutputError",
    "Region",
    "Robot",
    "SteeringWindow",
    "StepResult",
    "Twist",
    "Wheel",
    "WheelState",
    "WmrLimitError",
    "__version__",
    "inverse_kinematics",
    "limit_command",
    "load_robot",
    "odometry",
    "paper_robot",
    "region_fast",
    "region_reference",
    "robot_to_toml",
    "steering_window",
]
