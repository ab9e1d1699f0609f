"""Kinematics of a robot with steered wheels (paper Eq. 1-8), in the REP 103 robot frame.

A chassis command is a :class:`Twist` (vx, vy in m/s at the robot's reference point p,
omega in rad/s, counter-clockwise positive).  The velocity of a point q of the rigid body is
``v(q) = (vx - omega (q_y - p_y), vy + omega (q_x - p_x))`` (Eq. 1 and 5), and the
instantaneous centre of rotation (ICR) is the point where it vanishes,
``m = p + (-vy, vx) / omega`` (Eq. 2-4).

Straight motion puts the ICR at infinity.  Instead of the paper's "large but finite
distance", we use homogeneous coordinates: the direction of the scaled twist
``(vx, vy, L omega)`` on the unit sphere *is* the ICR (``m - p = L (-u_y, u_x) / u_w``), with
points at infinity on the equator.  ``L`` is the robot's ``length_scale``.  u and -u are the
same ICR, driven in opposite directions.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import Final, NamedTuple, SupportsFloat

import numpy as np
from numpy.typing import NDArray

from wmr_limit.robot import Robot

# Final: compiled, a module-level Final is a C static, where a name imported from math is
# looked up in the module's dict at every call (sqrt, sin and cos compile to C either way).
atan2: Final = math.atan2
hypot: Final = math.hypot

__all__ = [
    "AT_ICR",
    "STANDSTILL",
    "Twist",
    "WheelGeometry",
    "icr_point",
    "icr_to_unit",
    "inverse_kinematics",
    "make_twist",
    "nearest_equivalent_angle",
    "odometry",
    "odometry_matrix",
    "round_half_even",
    "twist_to_unit",
    "unit_to_icr_point",
    "wheel_velocity",
]

FloatArray = NDArray[np.float64]


class Twist(NamedTuple):
    """A chassis command, robot frame: vx, vy in m/s at the reference point, omega in rad/s."""

    vx: float
    vy: float
    omega: float

    @property
    def speed(self) -> float:
        """Translational speed at the reference point, m/s (paper Eq. 29)."""
        return hypot(self.vx, self.vy)


# Final: compiled, C statics (a class name is looked up in the module's dict at each use).
_tuple_new: Final = tuple.__new__
_twist: Final = Twist


def make_twist(values: Iterable[float]) -> Twist:
    """``Twist`` from the tuple ``(vx, vy, omega)``: equal to ``Twist(vx, vy, omega)``, without
    the NamedTuple's ``__new__``, a Python function even when compiled (a few thousand
    instructions a call; the replay's loop builds several Twists and Poses a tick).

    A function, not a ``functools.partial`` of ``tuple.__new__``: compiled, it is a C call,
    where a partial is an interpreter call that joins its arguments into a new tuple.  Typed
    ``Iterable[float]``, not a tuple of three floats: compiled, a fixed-length tuple parameter
    is a C struct, and a tuple object passed from Python would be unboxed into it and made
    anew (and, like the partial, it takes any iterable, on both kernels)."""
    return _tuple_new(_twist, values)


def wheel_velocity(robot: Robot, twist: Twist, index: int) -> tuple[float, float]:
    """Ground velocity (m/s) of wheel ``index``'s contact point for ``twist`` (Eq. 5)."""
    px, py = robot.reference_point
    wx, wy = robot.wheels[index].position
    return (twist.vx - twist.omega * (wy - py), twist.vy + twist.omega * (wx - px))


def icr_point(
    twist: Twist, reference_point: tuple[float, float] = (0.0, 0.0)
) -> tuple[float, float] | None:
    """The ICR in the robot frame, m (Eq. 2-4); None when omega = 0 (the ICR is at infinity)."""
    if twist.omega == 0.0:
        return None
    px, py = reference_point
    return (px - twist.vy / twist.omega, py + twist.vx / twist.omega)


def twist_to_unit(twist: Twist, length_scale: float) -> tuple[float, float, float] | None:
    """The homogeneous ICR of ``twist``: ``(vx, vy, L omega)`` normalised; None for a zero twist."""
    wz = length_scale * twist.omega
    norm = math.sqrt(twist.vx * twist.vx + twist.vy * twist.vy + wz * wz)
    if norm == 0.0 or not math.isfinite(norm):
        return None
    return (twist.vx / norm, twist.vy / norm, wz / norm)


def unit_to_icr_point(
    u: tuple[float, float, float],
    length_scale: float,
    reference_point: tuple[float, float] = (0.0, 0.0),
) -> tuple[float, float] | None:
    """The ICR (m, robot frame) of a homogeneous ICR ``u``; None when it lies at infinity."""
    ux, uy, uw = u
    if abs(uw) < 1e-12:
        return None
    return (
        reference_point[0] - length_scale * uy / uw,
        reference_point[1] + length_scale * ux / uw,
    )


def icr_to_unit(
    point: tuple[float, float],
    length_scale: float,
    reference_point: tuple[float, float] = (0.0, 0.0),
) -> tuple[float, float, float]:
    """The homogeneous ICR (positive omega) of a finite ICR ``point`` (m, robot frame)."""
    mx = (point[0] - reference_point[0]) / length_scale
    my = (point[1] - reference_point[1]) / length_scale
    norm = math.sqrt(mx * mx + my * my + 1.0)
    return (my / norm, -mx / norm, 1.0 / norm)


AT_ICR: Final = 1e-9
"""Wheel speed per unit scaled command size below which a wheel counts as at the ICR."""

STANDSTILL: Final = 1e-12
"""Scaled command size ``|(vx, vy, L omega)|`` (m/s) below which a command counts as zero."""


def round_half_even(x: float) -> int:
    """``round(x)``: the integer nearest ``x``, ties to even; OverflowError for an infinite
    ``x``, ValueError for NaN, as ``round``.

    In float arithmetic mypyc compiles to C (``round`` is an interpreter call from compiled
    code, about 600 instructions; the loop rounds eight times a tick).  Exact: ``x -
    floor(x)`` is exact for every finite ``x`` but those in (-0.5, 0), where ``x + 1`` can
    round only onto 0.5 from above when ``x`` is the float next to -0.5, and the tie rule
    then gives 0, as ``round`` does.  tests/test_kinematics.py checks it against ``round``.
    """
    low = math.floor(x)
    rest = x - low
    if rest > 0.5 or (rest == 0.5 and low & 1):
        return low + 1
    return low


def nearest_equivalent_angle(angle: float, reference: float) -> float:
    """Of ``angle + k pi`` the one nearest ``reference`` (Eq. 8: a wheel drives both ways)."""
    return angle + math.pi * round_half_even((reference - angle) / math.pi)


def inverse_kinematics(
    robot: Robot, twist: Twist, reference_angles: Sequence[float] | None = None
) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """Steering angles (rad) and wheel ground speeds (m/s) that realise ``twist`` (Eq. 5-8).

    Of ``phi`` and ``phi +- pi`` the angle nearest ``reference_angles[i]`` is chosen and the
    wheel speed takes the matching sign (Eq. 8).  A wheel at the ICR keeps its reference
    angle: any angle serves there.  "At the ICR" is the limiter's rule: a wheel speed below
    1e-9 of the scaled command size ``|(vx, vy, L omega)|`` (so a slow turn about a point
    next to a wheel still steers that wheel, as the limiter expects), and every wheel when
    that size is below 1e-12 (the limiter's standstill).  Divide the speeds by
    the wheel radius for the drive joints' angular speed (Eq. 7).
    """
    return WheelGeometry(robot).inverse_kinematics(twist, reference_angles)


class WheelGeometry:
    """A robot's wheel offsets from its reference point (m) and its length scale L (m), read
    once: :meth:`inverse_kinematics` is :func:`inverse_kinematics` for that robot without
    reading the robot again (the replay's loop calls it every tick, and on the compiled
    kernel every attribute of the uncompiled :class:`~wmr_limit.robot.Robot` is a lookup
    through the interpreter)."""

    __slots__ = ("_robot", "length_scale", "offsets")

    def __init__(self, robot: Robot) -> None:
        self._robot = robot
        px, py = robot.reference_point
        #: Per wheel ``(y - py, x - px)``: Eq. 5's lever arms, as :func:`wheel_velocity`.
        self.offsets: tuple[tuple[float, float], ...] = tuple(
            (float(wheel.position[1] - py), float(wheel.position[0] - px)) for wheel in robot.wheels
        )
        self.length_scale: float = float(robot.length_scale)

    def __reduce__(self) -> tuple[type[WheelGeometry], tuple[Robot]]:
        """Pickle and copy as the robot (compiled instances cannot be set after they are made)."""
        return (WheelGeometry, (self._robot,))

    def inverse_kinematics(
        self, twist: Twist, reference_angles: Sequence[float] | None = None
    ) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """See :func:`inverse_kinematics`."""
        offsets = self.offsets
        count = len(offsets)
        # A tuple (no copy of a tuple): compiled, indexing a Sequence is a generic call.
        refs: tuple[float, ...] = (
            tuple(reference_angles) if reference_angles is not None else (0.0,) * count
        )
        angles = []
        speeds = []
        twist_vx, twist_vy, omega = twist
        size = hypot(twist_vx, twist_vy, omega * self.length_scale)
        at_icr = AT_ICR * size
        standstill = size < STANDSTILL
        for index in range(count):
            arm_y, arm_x = offsets[index]
            # Eq. 5, as wheel_velocity.  Objects: compiled, hypot and atan2 are interpreter
            # calls, and a C double is boxed anew for each call it is passed to.
            vx: SupportsFloat = twist_vx - omega * arm_y
            vy: SupportsFloat = twist_vy + omega * arm_x
            speed = hypot(vx, vy)
            if standstill or speed < at_icr:
                angles.append(refs[index])
                speeds.append(0.0)
                continue
            heading = atan2(vy, vx)
            angle = nearest_equivalent_angle(heading, refs[index])
            angles.append(angle)
            speeds.append(speed if math.cos(angle - heading) > 0 else -speed)
        return tuple(angles), tuple(speeds)


def _rigid_matrix(robot: Robot) -> FloatArray:
    """The 2N x 3 matrix A with (v_1x, v_1y, ..., v_Nx, v_Ny) = A (vx, vy, omega) (Eq. 5)."""
    px, py = robot.reference_point
    rows = []
    for wheel in robot.wheels:
        wx, wy = wheel.position
        rows.append((1.0, 0.0, -(wy - py)))
        rows.append((0.0, 1.0, wx - px))
    return np.asarray(rows, dtype=np.float64)


def odometry_matrix(robot: Robot) -> FloatArray:
    """The 3 x 2N least-squares map from wheel velocities ``(v_1x, v_1y, ..., v_Nx, v_Ny)``
    (m/s) to the rigid twist (vx, vy, omega): the pseudo-inverse of Eq. 5's matrix, as
    :func:`odometry` applies it."""
    return np.asarray(np.linalg.pinv(_rigid_matrix(robot)), dtype=np.float64)


def odometry(
    robot: Robot, steer: FloatArray, wheel_speed: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """The least-squares rigid twist of measured wheels, and the RMS slip (m/s).

    Args:
        robot: the robot.
        steer: steering angles, rad, shape (..., N).
        wheel_speed: signed wheel ground speeds, m/s, shape (..., N) (drive rate times radius).

    Returns:
        ``(twist, slip)``: twist of shape (..., 3) as (vx, vy, omega), and the RMS over wheels
        of the difference between each wheel's velocity and the rigid twist's velocity at that
        wheel, m/s, shape (...).  Zero slip means every wheel agrees on one ICR and speed.
    """
    steer = np.asarray(steer, dtype=np.float64)
    wheel_speed = np.asarray(wheel_speed, dtype=np.float64)
    matrix = _rigid_matrix(robot)
    velocities = np.stack((wheel_speed * np.cos(steer), wheel_speed * np.sin(steer)), axis=-1)
    stacked = velocities.reshape(*velocities.shape[:-2], 2 * len(robot.wheels))
    twist = stacked @ odometry_matrix(robot).T
    residual = stacked - twist @ matrix.T
    slip = np.sqrt(np.sum(residual * residual, axis=-1) / len(robot.wheels))
    return twist, slip
