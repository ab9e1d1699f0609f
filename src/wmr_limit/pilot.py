"""The pilot: a holonomic path-tracking law in front of the limiter (the paper's Fig. 8(b)).

The paper's experiment had a path controller, the "pilot", between the path planner and the
limiter: "path deviations are assumed to be corrected in higher order control loops ...
deviations are very small as shown in Fig. 9(c)".  A replay that integrates the limited
commands open loop has none, so its path drifts; :func:`pilot_command` closes that loop the
way holonomic drive controllers do (WPILib's ``HolonomicDriveController``, PathPlanner's
``PPHolonomicDriveController``): the reference twist as feedforward, plus proportional
feedback on the pose error.

Reference.  The desired path and its timing: the pose reached by integrating the log's
commands (``x_des, y_des, yaw_des`` of the trace), and the log's command at the tick as the
reference twist, given in the reference pose's frame.

Law.  With the robot at pose (x, y, psi) and the reference at (x_r, y_r, psi_r), all in the
start frame (m, rad), the heading error ``e_psi = psi_r - psi`` (wrapped to [-pi, pi]) and
the position error in the robot frame ``(e_x, e_y) = R(-psi) (x_r - x, y_r - y)``::

    (vx, vy) = R(e_psi) (vx_r, vy_r) + (kx e_x, ky e_y)
    omega    = omega_r + kyaw e_psi

``R(e_psi)`` turns the reference velocity from the reference's frame into the robot's.  The
correction ``(kx e_x, ky e_y)`` is shortened to at most ``max_correction`` (m/s) and
``kyaw e_psi`` clamped to ``max_yaw_correction`` (rad/s); the feedforward is never cut.
With zero error the command is the reference twist exactly (bit for bit).  Gains and bounds
are :class:`~wmr_limit.robot.PilotGains`, from the robot file's ``[pilot]`` table.

Pose.  :class:`Odometer` is a pipeline's dead reckoning from its own wheels: the
least-squares rigid twist of the wheel states (:func:`~wmr_limit.kinematics.odometry`) held
over one period, with the heading at the period's midpoint (as
:func:`wmr_limit.replay.integrate_path`).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from enum import Enum
from typing import Final, NamedTuple

from wmr_limit.kinematics import Twist, make_twist, odometry_matrix
from wmr_limit.robot import PilotGains, Robot

# Final: compiled, a module-level Final is a C static, where a name imported from math is
# looked up in the module's dict at every call (sqrt, sin and cos compile to C either way).
hypot: Final = math.hypot
remainder: Final = math.remainder

__all__ = ["Odometer", "PilotLaw", "PilotMode", "Pose", "make_pose", "pilot_command"]

_TWO_PI: Final = 2.0 * math.pi


# str and Enum, not StrEnum: that is Python 3.11+.
class PilotMode(str, Enum):
    """Whether a replay puts the pilot in front of both pipelines: ``track`` (closed loop on
    each pipeline's own pose) or ``none`` (the log's commands, open loop)."""

    TRACK = "track"
    NONE = "none"

    def __str__(self) -> str:  # "track", not "PilotMode.TRACK"
        return self.value


class Pose(NamedTuple):
    """A pose in the start frame: x, y in m, yaw in rad (counter-clockwise, unwrapped)."""

    x: float
    y: float
    yaw: float


_tuple_new: Final = tuple.__new__
_pose: Final = Pose


def make_pose(values: Iterable[float]) -> Pose:
    """``Pose`` from the tuple ``(x, y, yaw)``, equal to ``Pose(x, y, yaw)``; see
    :func:`~wmr_limit.kinematics.make_twist`."""
    return _tuple_new(_pose, values)


def pilot_command(reference: Pose, feedforward: Twist, pose: Pose, gains: PilotGains) -> Twist:
    """The pilot's command (robot frame) that brings ``pose`` onto ``reference``.

    Args:
        reference: where the desired path is at this tick (start frame, m, rad).
        feedforward: the reference twist at this tick, in the reference's frame (m/s, rad/s).
        pose: where the robot is (start frame, m, rad).
        gains: the proportional gains, 1/s.

    Returns:
        ``R(e_psi) (vx_r, vy_r) + (kx e_x, ky e_y)`` and ``omega_r + kyaw e_psi``, the
        corrections bounded (module docstring); the reference twist itself when the error
        is zero.
    """
    return PilotLaw(gains).command(reference, feedforward, pose)


class PilotLaw:
    """:func:`pilot_command` with its gains read once, for the per-tick loop: the same
    expressions, so the same bits.  (Compiled, the gains are C doubles here; read from the
    uncompiled :class:`~wmr_limit.robot.PilotGains` at every call they were a tenth of a
    piloted tick's pilot work.)"""

    def __init__(self, gains: PilotGains) -> None:
        self.gains = gains
        self.kx = float(gains.kx)
        self.ky = float(gains.ky)
        self.kyaw = float(gains.kyaw)
        self.max_correction = float(gains.max_correction)
        self.max_yaw_correction = float(gains.max_yaw_correction)

    def __reduce__(self) -> tuple[type[PilotLaw], tuple[PilotGains]]:
        """Pickle and copy by the gains (a compiled instance has no ``__dict__``)."""
        return (PilotLaw, (self.gains,))

    def command(self, reference: Pose, feedforward: Twist, pose: Pose) -> Twist:
        """See :func:`pilot_command`."""
        x, y, yaw = pose
        return self.command_at(reference, feedforward, x, y, yaw)

    def command_at(
        self, reference: Pose, feedforward: Twist, x: float, y: float, yaw: float
    ) -> Twist:
        """:meth:`command` for the pose ``(x, y, yaw)`` given as floats (an
        :class:`Odometer`'s ``x``, ``y`` and ``yaw``: the loop makes no :class:`Pose`)."""
        x_ref, y_ref, yaw_ref = reference
        heading_error = remainder(yaw_ref - yaw, _TWO_PI)
        dx = x_ref - x
        dy = y_ref - y
        cos_yaw = math.cos(yaw)
        sin_yaw = math.sin(yaw)
        error_x = cos_yaw * dx + sin_yaw * dy
        error_y = cos_yaw * dy - sin_yaw * dx
        vx, vy, omega = feedforward
        if heading_error != 0.0:
            cos_e = math.cos(heading_error)
            sin_e = math.sin(heading_error)
            vx, vy = cos_e * vx - sin_e * vy, sin_e * vx + cos_e * vy
        correction_x = self.kx * error_x
        correction_y = self.ky * error_y
        size = hypot(correction_x, correction_y)
        if size > self.max_correction:
            shrink = self.max_correction / size
            correction_x *= shrink
            correction_y *= shrink
        turn = self.kyaw * heading_error
        bound = self.max_yaw_correction
        turn = -bound if turn < -bound else bound if turn > bound else turn
        return make_twist((vx + correction_x, vy + correction_y, omega + turn))


def _check_wheels(count: int, steer: Sequence[float], wheel_speed: Sequence[float]) -> None:
    if len(steer) != count or len(wheel_speed) != count:
        raise ValueError(
            f"the robot has {count} wheels; got {len(steer)} steering angles and"
            f" {len(wheel_speed)} wheel speeds"
        )


class _WheelColumn:
    """One wheel's coefficients of its (v_x, v_y) in vx, vy and omega (the odometry
    matrix's two columns, Eq. 5).  A class, not a tuple: compiled, its attributes are C
    doubles read as they are, where a tuple's floats are unboxed at each read (six a wheel,
    twice a piloted tick)."""

    __slots__ = ("wx", "wy", "xx", "xy", "yx", "yy")

    def __init__(self, xx: float, xy: float, yx: float, yy: float, wx: float, wy: float) -> None:
        self.xx = xx
        self.xy = xy
        self.yx = yx
        self.yy = yy
        self.wx = wx
        self.wy = wy


class Odometer:
    """One pipeline's dead reckoning: its pose from its wheels, tick by tick.

    Starts at the origin.  :meth:`advance` moves the pose by one period with the rigid twist
    of the wheel states after the tick (least squares, Eq. 5), heading at the midpoint: the
    same pose as :func:`wmr_limit.replay.integrate_path` of
    :func:`~wmr_limit.kinematics.odometry`, computed one tick at a time.

    The pose is held as three floats, ``x``, ``y`` (m) and ``yaw`` (rad, unwrapped), which
    :meth:`move` updates; :attr:`pose` makes them a :class:`Pose`.  (Compiled, they are C
    doubles, and the per-tick loop reads them without making a Pose: a NamedTuple made at C
    level is a call into the interpreter, two a piloted tick.)
    """

    __slots__ = ("_columns", "_period", "_robot", "x", "y", "yaw")

    def __init__(self, robot: Robot) -> None:
        rows: list[list[float]] = odometry_matrix(robot).tolist()  # 3 x 2N
        self._columns: tuple[_WheelColumn, ...] = tuple(
            _WheelColumn(rows[0][2 * i], rows[0][2 * i + 1], rows[1][2 * i], rows[1][2 * i + 1],
                         rows[2][2 * i], rows[2][2 * i + 1])
            for i in range(len(robot.wheels))
        )  # fmt: skip
        self._period = robot.period
        self._robot = robot
        self.x = 0.0
        self.y = 0.0
        self.yaw = 0.0

    @property
    def pose(self) -> Pose:
        """The pose now (start frame): x, y in m, yaw in rad."""
        return make_pose((self.x, self.y, self.yaw))

    @pose.setter
    def pose(self, pose: Pose) -> None:
        self.__setstate__(pose)

    def __reduce__(self) -> tuple[type[Odometer], tuple[Robot], Pose]:
        """Pickle and copy as the robot and the pose (compiled classes have no ``__dict__``)."""
        return (Odometer, (self._robot,), self.pose)

    def __setstate__(self, pose: Pose) -> None:
        x, y, yaw = pose
        self.x = float(x)
        self.y = float(y)
        self.yaw = float(yaw)

    def twist(self, steer: Sequence[float], wheel_speed: Sequence[float]) -> Twist:
        """The least-squares rigid twist of wheels at ``steer`` (rad) driving at
        ``wheel_speed`` (signed ground speeds, m/s)."""
        columns = self._columns
        _check_wheels(len(columns), steer, wheel_speed)
        # As lists (the servos' own are): compiled, indexing a Sequence is a generic call.
        angles: list[float] = steer if isinstance(steer, list) else list(steer)
        speeds: list[float] = wheel_speed if isinstance(wheel_speed, list) else list(wheel_speed)
        vx = vy = omega = 0.0
        for i in range(len(columns)):  # indexed: compiled, zip(strict=True) is a Python call
            column = columns[i]
            angle = angles[i]
            speed = speeds[i]
            along = speed * math.cos(angle)
            across = speed * math.sin(angle)
            vx += column.xx * along + column.xy * across
            vy += column.yx * along + column.yy * across
            omega += column.wx * along + column.wy * across
        return Twist(vx, vy, omega)

    def advance(self, steer: Sequence[float], wheel_speed: Sequence[float]) -> Pose:
        """Move the pose by one period with the wheels' twist; returns the new pose."""
        self.move(steer, wheel_speed)
        return self.pose

    def move(self, steer: Sequence[float], wheel_speed: Sequence[float]) -> None:
        """:meth:`advance` without making the new :class:`Pose`: ``x``, ``y`` and ``yaw``
        move by one period with the twist of wheels at ``steer`` (rad) driving at
        ``wheel_speed`` (signed ground speeds, m/s)."""
        # The body of twist(), inlined: this runs twice per tick of a piloted replay.
        columns = self._columns
        _check_wheels(len(columns), steer, wheel_speed)
        # As lists (the servos' own are): compiled, indexing a Sequence is a generic call.
        angles: list[float] = steer if isinstance(steer, list) else list(steer)
        speeds: list[float] = wheel_speed if isinstance(wheel_speed, list) else list(wheel_speed)
        vx = vy = omega = 0.0
        for i in range(len(columns)):  # indexed: compiled, zip(strict=True) is a Python call
            column = columns[i]
            angle = angles[i]
            speed = speeds[i]
            along = speed * math.cos(angle)
            across = speed * math.sin(angle)
            vx += column.xx * along + column.xy * across
            vy += column.yx * along + column.yy * across
            omega += column.wx * along + column.wy * across
        period = self._period
        heading = self.yaw + 0.5 * omega * period
        cos_h = math.cos(heading)
        sin_h = math.sin(heading)
        self.x += (vx * cos_h - vy * sin_h) * period
        self.y += (vx * sin_h + vy * cos_h) * period
        self.yaw += omega * period
