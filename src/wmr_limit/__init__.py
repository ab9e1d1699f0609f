"""wmr-limit: feasible drive commands for wheeled mobile robots with steered wheels.

The core (robot, kinematics, limits, region, limiter, servo) is pure numpy and math; I/O,
replay, statistics and plotting build on it.  Frames and units: REP 103, SI.  The core and
the replay's per-tick loop run compiled by mypyc where it was built at install time, else as
the same Python source (:mod:`wmr_limit.kernel`, :func:`kernel_status`).
"""

from __future__ import annotations

# First: which kernel (compiled or pure Python) the imports below load; see wmr_limit.kernel.
from wmr_limit.kernel import KernelStatus, KernelWarning, kernel_status, select_kernel

select_kernel()

from wmr_limit.errors import ConfigError, LimiterError, LogReadError, OutputError, WmrLimitError
from wmr_limit.kinematics import Twist, inverse_kinematics, odometry
from wmr_limit.limiter import Limiter, LimiterOptions, StepResult, WheelState, limit_command
from wmr_limit.limits import SteeringWindow, steering_window
from wmr_limit.region import Region, region_fast, region_reference
from wmr_limit.robot import Limits, Robot, Wheel, load_robot, paper_robot, robot_to_toml

__version__ = "0.1.0"

__all__ = [
    "ConfigError",
    "KernelStatus",
    "KernelWarning",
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
    "kernel_status",
    "limit_command",
    "load_robot",
    "odometry",
    "paper_robot",
    "region_fast",
    "region_reference",
    "robot_to_toml",
    "steering_window",
]
