"""Other ways to limit drive commands, as drop-in alternatives to the paper's limiter.

Every method here answers one control tick the way :class:`~wmr_limit.limiter.Limiter` does:
``step(desired, state) -> StepResult`` with every field filled, and ``reset()`` to forget the
previous output.  :func:`make_limiter` builds one by name (:data:`METHODS`):

``paper``
    The paper's limiter (:class:`~wmr_limit.limiter.Limiter`): the closest feasible ICR.
``setpoint``
    The FRC swerve setpoint generators' rule (Team 254, PathPlanner): move a common fraction
    ``s`` from the previous output towards the desired command, the largest ``s`` whose
    steering set values stay in their windows.  See :class:`SetpointLimiter`.
``per-wheel``
    Each steering set value clamped into its own window on its own; the chassis command is
    the desired one.  The wheels lose their common ICR while they catch up (they slip).
    See :class:`PerWheelLimiter`.
``axis``
    Per-axis velocity and acceleration limits on vx, vy, omega (a velocity smoother); the
    wheels are not looked at, steering set values are not clamped.  See :class:`AxisLimiter`.
``none``
    Pass-through: inverse kinematics of the desired command.  See :class:`PassThrough`.

Shared conventions.  Every method computes the same steering windows as the paper's limiter
(Eq. 9-13, with the same :class:`~wmr_limit.limiter.LimiterOptions`, by holding a
:class:`~wmr_limit.limiter.Limiter` for them), so the results are comparable tick by tick:

* ``feasible``: every window admits the desired command's ICR (Eq. 14-15; a zero command is
  feasible).  Wheel speed bounds are not part of it here (the paper's limiter includes them).
* ``violation``: how far (rad) the steering set values actually commanded lie outside their
  windows, the largest over the wheels (0 when inside).  A method that clamps its set values
  has violation 0 and pays in other ways (``clamped`` flag, slip).
* ``desired_icr`` / ``chosen_icr``: the homogeneous ICR (:func:`~wmr_limit.kinematics.
  twist_to_unit`) of the desired and of the output command (None for a zero twist);
  ``distance`` is the angle between them (0 when either is None).
* ``modified``: the output differs from what the desired command alone would give, i.e. the
  command differs from the desired one or a set value or wheel speed was clamped.
* ``case``: the method's name (``"setpoint"``, ``"per_wheel"``, ``"axis"``, ``"none"``; see
  :data:`MethodCase`); the detail is in ``flags``.
* Of the steering angles ``phi + k pi`` that realise a wheel velocity (Eq. 8), the one the
  paper's limiter uses (:func:`~wmr_limit.limiter.steering_branch`: of those in the window
  the one nearest the current angle, else the least violation) and the wheel speed takes the
  matching sign.  ``axis`` and ``none`` use :func:`~wmr_limit.kinematics.inverse_kinematics`
  with the current angles as reference, unchanged.
* The previous output is the only state (``previous``); ``reset()`` clears it.  No method
  here looks at the measured wheel speeds except ``per-wheel``'s wheel acceleration bound.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from enum import Enum
from typing import Literal, Protocol, cast, runtime_checkable

from wmr_limit.errors import ConfigError, LimiterError
from wmr_limit.kinematics import AT_ICR, Twist, inverse_kinematics, twist_to_unit
from wmr_limit.limiter import (
    Case,
    Limiter,
    LimiterOptions,
    StepResult,
    WheelState,
    steering_branch,
)
from wmr_limit.limits import SteeringWindow
from wmr_limit.region import WheelConstraint, admits_all
from wmr_limit.robot import Robot

__all__ = [
    "METHODS",
    "AxisLimiter",
    "AxisLimits",
    "CommandLimiter",
    "Method",
    "MethodCase",
    "PassThrough",
    "PerWheelLimiter",
    "SetpointLimiter",
    "make_limiter",
]


# str and Enum, not StrEnum: that is Python 3.11+.
class Method(str, Enum):
    """A limiting method for :func:`make_limiter`; its value is its name (``"per-wheel"``)."""

    PAPER = "paper"
    SETPOINT = "setpoint"
    PER_WHEEL = "per-wheel"
    AXIS = "axis"
    NONE = "none"

    def __str__(self) -> str:  # "paper", not "Method.PAPER", in str() and f-strings
        return self.value


METHODS: tuple[Method, ...] = tuple(Method)
"""The methods :func:`make_limiter` accepts, in table order."""

MethodCase = Literal["setpoint", "per_wheel", "axis", "none"]
"""The ``case`` of a :class:`StepResult` from a method other than ``paper``."""

_CLAMPED = 1e-7  # rad a set value must be moved into its window to count as ``clamped``
_PI = math.pi
_ZERO = Twist(0.0, 0.0, 0.0)

WindowTuple = tuple[float, float, float, float, float]
_UnitIcr = tuple[float, float, float]  # homogeneous ICR, see twist_to_unit


@runtime_checkable
class CommandLimiter(Protocol):
    """What the replay needs of a limiter: one robot, one tick at a time."""

    @property
    def robot(self) -> Robot: ...

    def step(self, desired: Twist, state: WheelState) -> StepResult: ...

    def reset(self) -> None: ...


@dataclass(frozen=True, slots=True)
class AxisLimits:
    """Per-axis limits of :class:`AxisLimiter`, robot frame at the reference point.

    The defaults are moderate values for a robot of the paper's size (about 0.6 m x 0.5 m),
    not derived from its steering limits: vx, vy 1.0 m/s and omega 1.5 rad/s; accelerations
    0.5 m/s^2, 0.5 m/s^2 and 1.0 rad/s^2.  A velocity smoother has to be tuned by hand and
    conservatively to keep the steering limits; nothing here guarantees that it does.

    Attributes:
        v_max: maximum |vx| (m/s), |vy| (m/s), |omega| (rad/s).
        a_max: maximum |change per second| of vx (m/s^2), vy (m/s^2), omega (rad/s^2).
    """

    v_max: tuple[float, float, float] = (1.0, 1.0, 1.5)
    a_max: tuple[float, float, float] = (0.5, 0.5, 1.0)

    def validate(self) -> None:
        """Raise :class:`ConfigError` unless every limit is a positive finite number."""
        units = (("m/s", "m/s", "rad/s"), ("m/s^2", "m/s^2", "rad/s^2"))
        for name, values, unit in (
            ("v_max", self.v_max, units[0]),
            ("a_max", self.a_max, units[1]),
        ):
            if len(values) != 3:
                raise ConfigError(
                    f"must be three numbers (vx, vy, omega), got {list(values)}",
                    key=f"axis_limits.{name}",
                )
            for axis, value, u in zip(("vx", "vy", "omega"), values, unit, strict=True):
                if (
                    isinstance(value, bool)
                    or not isinstance(value, int | float)
                    or not math.isfinite(value)
                    or value <= 0
                ):
                    raise ConfigError(
                        f"{axis} must be a positive finite number ({u}), got {value!r}",
                        key=f"axis_limits.{name}",
                    )


def make_limiter(
    method: Method | str,
    robot: Robot,
    *,
    options: LimiterOptions | None = None,
    axis_limits: AxisLimits | None = None,
) -> CommandLimiter:
    """The limiter of ``method`` (one of :data:`METHODS`) for ``robot``.

    ``options`` sets the steering windows of every method (and all of ``paper``'s tuning);
    ``axis_limits`` is used by ``axis`` only (default :class:`AxisLimits`()).

    Raises:
        ConfigError: unknown method (the message names the allowed ones), invalid limits.
        LimiterError: invalid ``options``.
    """
    if method == "paper":
        return Limiter(robot, options)
    if method == "setpoint":
        return SetpointLimiter(robot, options)
    if method == "per-wheel":
        return PerWheelLimiter(robot, options)
    if method == "axis":
        return AxisLimiter(robot, axis_limits, options)
    if method == "none":
        return PassThrough(robot, options)
    raise ConfigError(f"unknown limiting method {method!r}; choose one of {', '.join(METHODS)}")


class _Method:
    """What the methods share: windows, wheel velocities, and filling a StepResult."""

    case: MethodCase = "none"

    def __init__(self, robot: Robot, options: LimiterOptions | None = None) -> None:
        self._robot = robot
        self._windows = Limiter(robot, options)  # validates the options; windows, constraints
        self.options = self._windows.options
        px, py = robot.reference_point
        self._scale = robot.length_scale
        self._offsets = tuple((w.position[0] - px, w.position[1] - py) for w in robot.wheels)
        self._radii = tuple(w.radius for w in robot.wheels)
        self._previous: Twist | None = None

    @property
    def robot(self) -> Robot:
        return self._robot

    @property
    def previous(self) -> Twist | None:
        """The last command :meth:`step` returned (None after :meth:`reset`)."""
        return self._previous

    def reset(self) -> None:
        """Forget the previous output (start of a new run)."""
        self._previous = None

    def step(self, desired: Twist, state: WheelState) -> StepResult:
        """Limit ``desired`` for the next tick, given the wheels' current ``state``.

        Raises:
            LimiterError: wrong number of wheels in ``state``, or a non-finite value.
        """
        if not math.isfinite(desired[0] + desired[1] + desired[2]):
            raise LimiterError(f"desired command {tuple(desired)} is not finite")
        desired = Twist(float(desired[0]), float(desired[1]), float(desired[2]))
        windows = self._windows.windows(state)  # also checks the state
        result = self._decide(desired, state, windows)
        self._previous = result.command
        return result

    def _decide(
        self, desired: Twist, state: WheelState, windows: tuple[SteeringWindow, ...]
    ) -> StepResult:
        raise NotImplementedError

    # -- helpers -----------------------------------------------------------------------------

    def _size(self, twist: Twist) -> float:
        return math.hypot(twist.vx, twist.vy, self._scale * twist.omega)  # no underflow

    def _velocity(self, twist: Twist, index: int) -> tuple[float, float]:
        dx, dy = self._offsets[index]
        return (twist.vx - twist.omega * dy, twist.vy + twist.omega * dx)

    def _admitted(self, twist: Twist, constraints: Sequence[WheelConstraint]) -> bool:
        """Eq. 14-15: every window admits the ICR of ``twist`` (a zero twist: yes)."""
        size = self._size(twist)
        if size == 0.0:
            return True
        u = (twist.vx / size, twist.vy / size, self._scale * twist.omega / size)
        return admits_all(constraints, u, self.options.tolerance)

    def _result(
        self,
        command: Twist,
        desired: Twist,
        feasible: bool,
        modified: bool,
        flags: Sequence[str],
        windows: Sequence[SteeringWindow],
        steer_set: Sequence[float],
        speeds: Sequence[float],
    ) -> StepResult:
        scale = self._scale
        desired_icr = twist_to_unit(desired, scale)
        chosen_icr = twist_to_unit(command, scale)
        violation = _violation(steer_set, windows)
        flags = list(flags)
        if violation > self.options.tolerance:
            flags.append("outside_window")
        bounds: tuple[WindowTuple, ...] = tuple(
            (w.lo, w.hi, w.rate_lo, w.rate_hi, w.base) for w in windows
        )
        return StepResult(
            command=command,
            desired=desired,
            feasible=feasible,
            modified=modified,
            case=cast(Case, self.case),
            flags=tuple(flags),
            desired_icr=desired_icr,
            chosen_icr=chosen_icr,
            distance=_icr_distance(desired_icr, chosen_icr),
            violation=violation,
            window_bounds=bounds,
            steer_set=tuple(float(a) for a in steer_set),
            wheel_speed_set=tuple(float(s) for s in speeds),
            drive_set=tuple(float(s) / r for s, r in zip(speeds, self._radii, strict=True)),
            length_scale=scale,
            reference_point=self._robot.reference_point,
        )


def _icr_distance(a: _UnitIcr | None, b: _UnitIcr | None) -> float:
    """The angle (rad) between two homogeneous ICRs, ``u ~ -u``; 0 when either is None.

    By atan2 of the cross and the dot product: exact near 0, unlike acos.
    """
    if a is None or b is None:
        return 0.0
    (ax, ay, aw), (bx, by, bw) = a, b
    dot = ax * bx + ay * by + aw * bw
    cross = math.sqrt(
        (ay * bw - aw * by) ** 2 + (aw * bx - ax * bw) ** 2 + (ax * by - ay * bx) ** 2
    )
    return math.atan2(cross, abs(dot))


def _violation(steer_set: Sequence[float], windows: Sequence[SteeringWindow]) -> float:
    """How far (rad) the set values lie outside their windows, the largest over the wheels."""
    violation = 0.0
    for angle, w in zip(steer_set, windows, strict=True):
        violation = max(violation, w.lo - angle, angle - w.hi)
    return violation


def _branch(heading: float, window: SteeringWindow) -> float:
    """Of ``heading + k pi`` (Eq. 8) the angle the paper's limiter picks (``steering_branch``)."""
    return heading + _PI * steering_branch(heading, window.lo, window.hi, window.base)


def _clamp(angle: float, window: SteeringWindow) -> float:
    return window.lo if angle < window.lo else window.hi if angle > window.hi else angle


def _sign(angle: float, heading: float) -> float:
    return 1.0 if math.cos(angle - heading) > 0 else -1.0


class SetpointLimiter(_Method):
    """The FRC swerve setpoint generators' rule (Team 254, PathPlanner), extended.

    Rule.  With ``P`` the previous output and ``D`` the desired command, the output is
    ``C(s) = P + s (D - P)`` for the largest ``s`` in ``[0, 1]`` such that every wheel's
    steering set value (inverse kinematics of ``C(s)``, Eq. 5-8) lies in its window.  One
    ``s`` for all wheels, so the wheels keep a common ICR; wheel speeds come from ``C(s)``.
    Like the FRC generators it works from the previous output, not from measured motion, and
    it does not look for the closest feasible command: the ICR can only move along the path
    of ``C(s)``.

    Extension beyond the FRC version.  The window is the paper's (Eq. 11-13, the same as
    :class:`~wmr_limit.limiter.Limiter`'s): it includes the steering *acceleration* limit
    and the current steering rate, where the FRC generators bound only the change of angle
    per tick (``max steering rate * T``).  Consequence: a wheel arriving at its target angle
    faster than ``steer_accel * T`` cannot hold it, ``C(s)`` may then have no feasible ``s``
    at all (not even ``s = 0``), and the fallback below applies.  The FRC rule that turns
    every module by pi when all would otherwise turn more than pi/2 is replaced by Eq. 8:
    a wheel may always use the opposite angle with the opposite speed.

    Finding ``s`` (exact roots, not a scan).  Each wheel's velocity is linear in ``s``,
    ``v_i(s) = v_i(P) + s (v_i(D) - v_i(P))``; it lies in the wheel's double wedge iff
    ``cross(e_lo, v) cross(e_hi, v) <= 0`` (``e`` the window edges' directions), a product of
    two functions linear in ``s``.  So each wheel's feasible set of ``s`` is a union of at most
    two intervals, and their intersection over the wheels need not be an interval (the ICR of
    ``C(s)`` moves along a curve that can leave a wheel's wedge and come back).  We take the
    *largest* feasible ``s``, whether or not it is connected to ``s = 0``: it is 1 or one of
    the roots of those linear functions, which are collected and tested from the top down with
    the limiter's admission test (``options.tolerance``, 1e-9 rad by default) at each root and
    at the midpoint just below it (membership is constant between roots).  When the midpoint
    passes but the root itself fails by rounding, a bisection between them (at most 64 halvings,
    down to adjacent floats) returns the largest ``s`` the test admits, so the output always
    passes the same test as the paper's limiter.  Cost: O(N^2) for N wheels, no iteration in
    the common case.

    Standstill and stopped wheels (as the FRC generators do).  A wheel whose speed under
    ``C(s)`` is zero (the command is zero, or the ICR is on the wheel) admits any angle; it is
    steered towards its angle under ``D`` as far as its window allows (pre-steering), or held
    (braking) when ``D`` gives it no direction either.  At the start (``previous`` is None)
    ``P`` is zero: the robot waits with ``C = 0`` while the wheels turn towards ``D``, then
    moves (flag ``presteer`` while it waits).

    Fallback.  When no ``s`` is feasible (the wheels cannot hold even ``P``: at speed after
    an arrival, or a measured disturbance), the output is ``P`` (``s = 0``) and every
    steering set value is clamped into its window; flags ``previous_infeasible`` and
    ``clamped``.  The wheels may then disagree on the ICR for a few ticks.  (Set values are
    always clamped into the windows; outside the fallback ``s`` is admitted, so that only
    removes rounding, which can reach 1e-6 rad when ``C(s)`` nearly cancels to zero.)

    Wheel bounds (the FRC generators limit drive velocity and torque, too).  With
    ``wheel_speed`` the desired command is first scaled down as a whole until no wheel exceeds
    it (flag ``wheel_speed``); with ``wheel_accel`` ``s`` is capped so that no wheel's velocity
    vector changes by more than ``wheel_accel * T`` from ``P`` (flag ``wheel_accel``).

    :attr:`fraction` is the ``s`` of the last tick.
    """

    case: MethodCase = "setpoint"

    def __init__(self, robot: Robot, options: LimiterOptions | None = None) -> None:
        super().__init__(robot, options)
        self._fraction = 1.0
        # (wheel index, bound) of the bounded wheels only: none on most robots.
        self._speed_bounds = tuple(
            (i, w.limits.wheel_speed)
            for i, w in enumerate(robot.wheels)
            if w.limits.wheel_speed is not None
        )
        self._step_bounds = tuple(  # wheel_accel * T, m/s
            (i, w.limits.wheel_accel * robot.period)
            for i, w in enumerate(robot.wheels)
            if w.limits.wheel_accel is not None
        )

    @property
    def fraction(self) -> float:
        """The common fraction ``s`` of the last tick (0: the previous output was kept)."""
        return self._fraction

    def reset(self) -> None:
        super().reset()
        self._fraction = 1.0

    def _decide(
        self, desired: Twist, state: WheelState, windows: tuple[SteeringWindow, ...]
    ) -> StepResult:
        flags: list[str] = []
        constraints = self._windows.constraints(state)
        feasible = self._admitted(desired, constraints)
        previous = self._previous if self._previous is not None else _ZERO

        target = desired
        shrink = self._wheel_speed_shrink(desired)
        if shrink < 1.0:
            target = Twist(desired.vx * shrink, desired.vy * shrink, desired.omega * shrink)
            flags.append("wheel_speed")
        cap = self._wheel_accel_cap(previous, target)
        if cap < 1.0:
            flags.append("wheel_accel")

        found = self._largest_fraction(previous, target, cap, constraints)
        fallback = found is None
        if found is None:
            s, command = 0.0, previous
            flags.append("previous_infeasible")
        else:
            s, command = found
        self._fraction = s

        size = self._size(command)
        target_size = self._size(target)
        steer_set, speeds, on_wheel = self._set_values(command, size, target, target_size, windows)
        if on_wheel:
            flags.append("icr_on_wheel")
        if size == 0.0 and target_size > 0.0:
            flags.append("presteer")
        if fallback:
            flags.append("clamped")
        modified = command != desired or fallback
        return self._result(command, desired, feasible, modified, flags, windows, steer_set, speeds)

    def _wheel_speed_shrink(self, desired: Twist) -> float:
        """The factor in (0, 1] that brings every wheel's speed under ``desired`` (m/s) within
        its ``wheel_speed`` bound; 1 when no wheel exceeds its bound."""
        shrink = 1.0
        for i, bound in self._speed_bounds:
            speed = math.hypot(*self._velocity(desired, i))
            if speed > bound:
                shrink = min(shrink, bound / speed)
        return shrink

    def _wheel_accel_cap(self, previous: Twist, target: Twist) -> float:
        """The largest ``s`` in (0, 1] for which no wheel's velocity vector changes by more
        than ``wheel_accel * T`` (m/s) from ``previous`` to ``C(s)``; 1 without bounds."""
        if not self._step_bounds:
            return 1.0
        delta = Twist(
            target.vx - previous.vx, target.vy - previous.vy, target.omega - previous.omega
        )
        cap = 1.0
        for i, step in self._step_bounds:
            change = math.hypot(*self._velocity(delta, i))
            if change > step:
                cap = min(cap, step / change)
        return cap

    def _set_values(
        self,
        command: Twist,
        size: float,
        target: Twist,
        target_size: float,
        windows: Sequence[SteeringWindow],
    ) -> tuple[list[float], list[float], bool]:
        """Steering set values (rad, clamped into the windows) and wheel speeds (m/s) of
        ``command``, and whether a wheel lies on the ICR of a moving command.

        ``size`` and ``target_size`` are :meth:`_size` of ``command`` and ``target``.  A wheel
        with no speed under ``command`` turns towards its angle under ``target`` (or holds
        its window's base angle when ``target`` gives it no direction either).
        """
        steer_set: list[float] = []
        speeds: list[float] = []
        on_wheel = False
        for i, w in enumerate(windows):
            vx, vy = self._velocity(command, i)
            speed = math.hypot(vx, vy)
            if speed <= AT_ICR * size:
                # Any angle serves: turn towards the desired command's angle (or hold).
                on_wheel = on_wheel or size > 0.0
                tx, ty = self._velocity(target, i)
                if math.hypot(tx, ty) > AT_ICR * target_size > 0.0:
                    angle = _branch(math.atan2(ty, tx), w)
                else:
                    angle = w.base
                steer_set.append(_clamp(angle, w))
                speeds.append(0.0)
                continue
            heading = math.atan2(vy, vx)
            angle = _branch(heading, w)
            steer_set.append(_clamp(angle, w))  # only rounding unless in the fallback
            speeds.append(_sign(angle, heading) * speed)
        return steer_set, speeds, on_wheel

    def _largest_fraction(
        self,
        previous: Twist,
        target: Twist,
        cap: float,
        constraints: Sequence[WheelConstraint],
    ) -> tuple[float, Twist] | None:
        """The largest ``s`` in ``[0, cap]`` whose ``C(s)`` every window admits, and ``C(s)``.

        ``C(s) = (1 - s) P + s D`` is exactly ``P`` at 0 and ``D`` at 1.  The search runs on
        ``P`` and ``D`` scaled by a power of two to order 1 (exact, and admission does not
        change with a positive scale): tiny, even subnormal, commands neither underflow nor
        lose their roots, and the command returned is the one that was tested.
        """
        factor = _order_one_factor(previous, target, self._scale)
        if factor == 0.0:
            return cap, _ZERO
        p = Twist(previous.vx / factor, previous.vy / factor, previous.omega / factor)
        d = Twist(target.vx / factor, target.vy / factor, target.omega / factor)
        candidates = self._fraction_candidates(p, d, cap, constraints)
        found = _largest_admitted(
            candidates, lambda s: self._admitted(_blend(p, d, s), constraints)
        )
        if found is None:
            return None
        if found == 1.0:
            return found, target
        if found == 0.0:
            return found, previous
        out = _blend(p, d, found)
        return found, Twist(out.vx * factor, out.vy * factor, out.omega * factor)

    def _fraction_candidates(
        self, p: Twist, d: Twist, cap: float, constraints: Sequence[WheelConstraint]
    ) -> list[float]:
        """``cap``, 0 and every ``s`` in (0, cap) where a wheel's velocity under ``C(s)``
        crosses an edge of its double wedge, largest first.

        ``v_i(s) = a + s b`` is linear in ``s``, so ``cross(e, v(s))`` with an edge direction
        ``e`` changes sign at one root at most.
        """
        roots = {cap, 0.0}
        for i, c in enumerate(constraints):
            if c.free:
                continue
            ax, ay = self._velocity(p, i)
            dx, dy = self._velocity(d, i)
            bx, by = dx - ax, dy - ay
            for cos_e, sin_e in ((c.cos_lo, c.sin_lo), (c.cos_hi, c.sin_hi)):
                # cross(e, v(s)) = cross(e, a) + s cross(e, b), a root where it changes sign
                slope = cos_e * by - sin_e * bx
                if slope != 0.0:
                    root = -(cos_e * ay - sin_e * ax) / slope
                    if 0.0 < root < cap:
                        roots.add(root)
        return sorted(roots, reverse=True)


def _order_one_factor(a: Twist, b: Twist, scale: float) -> float:
    """The power of two just above the largest |component| of ``a`` and ``b`` (omega times
    ``scale``, m), so that dividing by it brings both to order 1 exactly; 0 when both are
    zero."""
    big = max(
        abs(a.vx),
        abs(a.vy),
        abs(scale * a.omega),
        abs(b.vx),
        abs(b.vy),
        abs(scale * b.omega),
    )
    if big == 0.0:
        return 0.0
    return math.ldexp(1.0, math.frexp(big)[1])


def _blend(p: Twist, d: Twist, s: float) -> Twist:
    """``C(s) = (1 - s) P + s D``: exactly ``p`` at 0 and ``d`` at 1."""
    r = 1.0 - s
    return Twist(r * p.vx + s * d.vx, r * p.vy + s * d.vy, r * p.omega + s * d.omega)


def _largest_admitted(
    candidates: Sequence[float], admitted: Callable[[float], bool]
) -> float | None:
    """The largest ``s`` the ``admitted`` test passes, from ``candidates`` (the roots, largest
    first) and the open intervals between them; None when it passes nowhere.

    Membership is constant between roots, so one midpoint stands for each interval.
    """
    for k, s in enumerate(candidates):
        if admitted(s):
            return s
        if k + 1 < len(candidates):
            below = 0.5 * (s + candidates[k + 1])
            if admitted(below):
                # s is admitted up to rounding of the root; close in on the largest s the
                # test itself admits.
                return _bisect_admitted(below, s, admitted)
    return None


def _bisect_admitted(below: float, above: float, admitted: Callable[[float], bool]) -> float:
    """The largest ``s`` in ``[below, above)`` the test admits, given it admits ``below`` and
    not ``above``: at most 64 halvings, down to adjacent floats."""
    for _ in range(64):
        middle = 0.5 * (below + above)
        if middle in (below, above):
            break
        if admitted(middle):
            below = middle
        else:
            above = middle
    return below


class PerWheelLimiter(_Method):
    """Per-wheel limiting, as some ROS controllers do: every wheel on its own.

    Rule.  Each steering set value is the inverse kinematics of the desired command (Eq. 5-8)
    clamped into that wheel's window (Eq. 11-13); a wheel with no direction (zero command,
    ICR on the wheel) holds its angle, braking.  Wheel speeds are those of the desired command
    (no cosine scaling by the steering error), signed for the angle's branch; with the robot's
    ``wheel_speed`` bound each is clipped on its own, and with ``wheel_accel`` (when the state
    gives drive speeds) each is kept within ``wheel_accel * T`` of its current speed.

    The chassis command reported is the desired one: it is what is sent.  While a wheel is
    clamped the wheels no longer share one ICR: they fight and slip (the replay's odometry
    shows it).  Flags: ``clamped`` (a set value moved by more than 1e-7 rad), ``wheel_speed``,
    ``wheel_accel``, ``icr_on_wheel``.
    """

    case: MethodCase = "per_wheel"

    def __init__(self, robot: Robot, options: LimiterOptions | None = None) -> None:
        super().__init__(robot, options)
        self._speed_bounded = tuple(
            w.limits.wheel_speed is not None or w.limits.wheel_accel is not None
            for w in robot.wheels
        )

    def _decide(
        self, desired: Twist, state: WheelState, windows: tuple[SteeringWindow, ...]
    ) -> StepResult:
        feasible = self._admitted(desired, self._windows.constraints(state))
        size = self._size(desired)
        flags: list[str] = []
        steer_set: list[float] = []
        speeds: list[float] = []
        clamped = False
        for i, w in enumerate(windows):
            vx, vy = self._velocity(desired, i)
            speed = math.hypot(vx, vy)
            if speed <= AT_ICR * size:
                if size > 0.0 and "icr_on_wheel" not in flags:
                    flags.append("icr_on_wheel")
                steer_set.append(_clamp(w.base, w))
                speeds.append(0.0)
                continue
            heading = math.atan2(vy, vx)
            angle = _branch(heading, w)
            value = _clamp(angle, w)
            if abs(value - angle) > _CLAMPED:
                clamped = True
            steer_set.append(value)
            signed = _sign(angle, heading) * speed
            if self._speed_bounded[i]:
                signed = self._bounded_speed(i, signed, state, flags)
            speeds.append(signed)
        if clamped:
            flags.append("clamped")
        modified = clamped or "wheel_speed" in flags or "wheel_accel" in flags
        return self._result(desired, desired, feasible, modified, flags, windows, steer_set, speeds)

    def _bounded_speed(
        self, index: int, signed: float, state: WheelState, flags: list[str]
    ) -> float:
        """Wheel ``index``'s signed speed (m/s) within its ``wheel_speed`` bound and within
        ``wheel_accel * T`` of its current speed (when ``state`` gives drive speeds).

        Adds ``wheel_speed`` or ``wheel_accel`` to ``flags`` (once) when a bound applies.
        """
        wheel = self._robot.wheels[index]
        limits = wheel.limits
        if limits.wheel_speed is not None and abs(signed) > limits.wheel_speed:
            signed = math.copysign(limits.wheel_speed, signed)
            if "wheel_speed" not in flags:
                flags.append("wheel_speed")
        if limits.wheel_accel is not None and state.drive is not None:
            current = float(state.drive[index]) * wheel.radius
            step = limits.wheel_accel * self._robot.period
            bounded = min(max(signed, current - step), current + step)
            if bounded != signed:
                signed = bounded
                if "wheel_accel" not in flags:
                    flags.append("wheel_accel")
        return signed


class AxisLimiter(_Method):
    """Per-axis smoothing of vx, vy, omega (a velocity smoother); knows nothing of wheels.

    Rule.  Each axis of the desired command is clipped to ``±v_max`` and then moved from the
    previous output (zero at the start) by at most ``a_max * T``.  Steering set values and
    wheel speeds are the inverse kinematics of the smoothed command (current angles as the
    reference), *not* clamped into the windows: ``violation`` and the flag ``outside_window``
    show where the smoothing was not conservative enough.  Flag ``axis_limited`` when the
    command differs from the desired one.
    """

    case: MethodCase = "axis"

    def __init__(
        self,
        robot: Robot,
        limits: AxisLimits | None = None,
        options: LimiterOptions | None = None,
    ) -> None:
        super().__init__(robot, options)
        self.limits = limits if limits is not None else AxisLimits()
        self.limits.validate()

    def _decide(
        self, desired: Twist, state: WheelState, windows: tuple[SteeringWindow, ...]
    ) -> StepResult:
        period = self._robot.period
        previous = self._previous if self._previous is not None else _ZERO
        out = []
        for value, last, v_max, a_max in zip(
            desired, previous, self.limits.v_max, self.limits.a_max, strict=True
        ):
            wanted = min(max(value, -v_max), v_max)
            step = a_max * period
            out.append(min(max(wanted, last - step), last + step))
        command = Twist(*out)
        feasible = self._admitted(desired, self._windows.constraints(state))
        steer_set, speeds = inverse_kinematics(self._robot, command, tuple(state.steer))
        modified = command != desired
        flags = ["axis_limited"] if modified else []
        return self._result(command, desired, feasible, modified, flags, windows, steer_set, speeds)


class PassThrough(_Method):
    """No limiting: the inverse kinematics of the desired command (the paper's Fig. 9(a)).

    Steering set values and wheel speeds are :func:`~wmr_limit.kinematics.inverse_kinematics`
    of the desired command with the current angles as the reference; ``violation`` shows how
    far they lie outside the windows.
    """

    case: MethodCase = "none"

    def _decide(
        self, desired: Twist, state: WheelState, windows: tuple[SteeringWindow, ...]
    ) -> StepResult:
        feasible = self._admitted(desired, self._windows.constraints(state))
        steer_set, speeds = inverse_kinematics(self._robot, desired, tuple(state.steer))
        return self._result(desired, desired, feasible, False, [], windows, steer_set, speeds)
