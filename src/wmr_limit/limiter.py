"""The limiter: the closest feasible chassis command for the next tick (the paper, end to end).

One call of :meth:`Limiter.step` does the paper's control tick:

1. steering windows of every wheel for the next tick (Eq. 9-13, :mod:`wmr_limit.limits`);
2. the desired ICR (Eq. 2-4) as a homogeneous ICR, so straight motion is no special case;
3. the cheap check (Eq. 14-15): a desired command that every wheel admits, and whose wheel
   speeds keep their bounds, passes unchanged;
4. otherwise the closest feasible ICR (Eq. 16-28, :mod:`wmr_limit.region`);
5. the command on that ICR (Eq. 29-31, see *Magnitude* below), within the wheel speed and
   acceleration bounds, which for a fixed ICR are one interval of the twist's size;
6. steering set values (inside every window) and wheel speeds (Eq. 5-8).

Magnitude.  Once the ICR is fixed, the command is ``lambda * u`` for a unit scaled twist
``u`` and the steering set values do not depend on ``lambda``.  ``speed_rule="project"``
(default) takes the command with that ICR closest to the desired one in the scaled norm,
``lambda = u . (vx, vy, L omega)_des``; it never exceeds the desired command's size, keeps a
turn on the spot turning, and is continuous through omega = 0.  ``speed_rule="paper"`` keeps
the desired translational speed (Eq. 29-31: ``omega = |v| / |m|``, sign from the desired
motion) and falls back to ``project`` when the desired or the chosen ICR leaves no
translation to keep (a turn on the spot, where Eq. 30 would collapse to standstill).

Spin guard.  A modified command never turns faster than
``max(|omega_des|, |omega_prev|) + spin_margin``, ``omega_prev`` being the previous output:
a chosen ICR close to the reference point cannot spin the robot up (the danger of Eq. 30
with a small ``|m|``).  The guard only shrinks ``lambda``; the ICR stays.

Priority when bounds conflict: steering windows (always kept), wheel speed, wheel
acceleration, spin guard.  A bound that cannot be met together with those before it is
dropped and reported in ``flags`` as ``bounds_conflict``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from math import cos, sin, sqrt
from typing import Final, Literal, NamedTuple, SupportsFloat

from wmr_limit._fields import field_values
from wmr_limit.errors import LimiterError
from wmr_limit.kinematics import (
    AT_ICR,
    STANDSTILL,
    Twist,
    make_twist,
    round_half_even,
    unit_to_icr_point,
)
from wmr_limit.limits import SteeringWindow, WindowModel, steering_window
from wmr_limit.region import (
    FEASIBILITY_TOLERANCE,
    Region,
    SearchWheel,
    Vec3,
    WheelConstraint,
    closest_by_candidates,
    closest_from_search_wheels,
    max_violation,
    region_fast,
)
from wmr_limit.robot import Robot

# Final: compiled, a module-level Final is a C static, where a name imported from math is
# looked up in the module's dict at every call (sqrt, sin and cos compile to C either way).
acos: Final = math.acos
atan2: Final = math.atan2
hypot: Final = math.hypot
isfinite: Final = math.isfinite

__all__ = [
    "Case",
    "Limiter",
    "LimiterOptions",
    "StepResult",
    "WheelState",
    "limit_command",
    "steering_branch",
]

Case = Literal["feasible", "standstill", "scaled", "edge", "vertex", "least_violating"]
"""Which rule decided a tick.

* ``feasible``: the desired command keeps every limit and passes unchanged.
* ``standstill``: the desired command is zero; wheels hold their angles (braking their rate).
* ``scaled``: the desired ICR is admitted but a wheel speed or acceleration bound is not;
  the command keeps the ICR and shrinks.
* ``edge``: the ICR moved onto a border line of the region (Fig. 6a).
* ``vertex``: the ICR moved onto a corner of the region (Fig. 6b).
* ``least_violating``: no ICR is admitted by every wheel (measured wheels disagree); the ICR
  that minimises the largest window violation is used and every set value is clamped into
  its window.
"""

SpeedRule = Literal["project", "paper"]

_PI: Final = math.pi
_INF: Final = math.inf

Bounds = tuple[tuple[float, float, float, float, float], ...]
"""Per wheel ``(lo, hi, rate_lo, rate_hi, base)`` (rad, rad/s): :attr:`StepResult.window_bounds`.
Tuples, not any sequence: compiled, indexing a tuple of fixed-length tuples reads the items
directly, where indexing a Sequence is a generic call."""


def _finite(x: float) -> bool:
    """``math.isfinite(x)``, which compiled is a call into the interpreter (boxing ``x``);
    ``isinf`` and ``isnan`` compile to C."""
    return not (math.isinf(x) or math.isnan(x))


@dataclass(frozen=True, slots=True)
class LimiterOptions:
    """Tuning of the limiter; the defaults are the documented behaviour.

    Attributes:
        window_model: ``"corrected"`` Eq. 12 (default) or ``"paper"`` (as printed).
        speed_rule: ``"project"`` (default) or ``"paper"``, see the module docstring.
        spin_margin: rad/s the spin guard allows above ``max(|omega_des|, |omega_prev|)``.
        tolerance: rad, slack of the admission test and of set values on a window's edge.
        violation_resolution: rad, how finely the least violation is searched for.
    """

    window_model: WindowModel = "corrected"
    speed_rule: SpeedRule = "project"
    spin_margin: float = 0.05
    tolerance: float = FEASIBILITY_TOLERANCE
    violation_resolution: float = 1e-7

    def __reduce__(self) -> tuple[type[LimiterOptions], tuple[object, ...]]:
        """Pickle and copy by the fields (see :mod:`wmr_limit._fields`)."""
        return (LimiterOptions, field_values(self))

    def validate(self) -> None:
        """Raise :class:`LimiterError` naming the option and the allowed values."""
        if self.window_model not in ("corrected", "paper"):
            raise LimiterError(
                f"window_model must be 'corrected' or 'paper', got {self.window_model!r}"
            )
        if self.speed_rule not in ("project", "paper"):
            raise LimiterError(f"speed_rule must be 'project' or 'paper', got {self.speed_rule!r}")
        for name in ("spin_margin", "tolerance", "violation_resolution"):
            value = getattr(self, name)
            if not (isfinite(value) and value >= 0):
                raise LimiterError(f"{name} must be a finite number >= 0, got {value!r}")


@dataclass(frozen=True, slots=True, init=False)
class WheelState:
    """The state of every wheel at the current tick, in the robot's wheel order.

    Attributes:
        steer: steering angles, rad (unwrapped or not; set values follow the same branch).
        steer_rate: steering rates, rad/s (measured, or Eq. 9-10's prediction).
        drive: drive joint angular speeds, rad/s, or None when unknown (then the wheel
            acceleration bound is not applied).
    """

    steer: Sequence[float]
    steer_rate: Sequence[float]
    drive: Sequence[float] | None = None

    def __init__(
        self,
        steer: Sequence[float],
        steer_rate: Sequence[float],
        drive: Sequence[float] | None = None,
    ) -> None:
        # Written out: the dataclass's own __init__ is generated Python code even when the
        # class is compiled, and the loop builds a state a tick.
        object.__setattr__(self, "steer", steer)
        object.__setattr__(self, "steer_rate", steer_rate)
        object.__setattr__(self, "drive", drive)

    def __reduce__(self) -> tuple[type[WheelState], tuple[object, ...]]:
        """Pickle and copy by the fields (see :mod:`wmr_limit._fields`)."""
        return (WheelState, field_values(self))

    @classmethod
    def at_rest(cls, count: int, steer: Sequence[float] | None = None) -> WheelState:
        """Wheels standing still at the given angles (default 0)."""
        angles = tuple(steer) if steer is not None else (0.0,) * count
        return cls(angles, (0.0,) * count, (0.0,) * count)


class StepResult(NamedTuple):
    """Everything one tick decided, for control and for diagnosis.

    Attributes:
        command: the command to send, (vx, vy) m/s at the reference point, omega rad/s.
        desired: the desired command as given.
        feasible: the desired command keeps every limit (windows and wheel bounds).
        modified: ``command`` differs from ``desired``.
        case: which rule decided the tick, see :data:`Case`.
        flags: further facts: ``wheel_speed``, ``wheel_accel`` (that bound shrank the
            command), ``spin_guard``, ``bounds_conflict``, ``icr_on_wheel``,
            ``through_infinity`` (omega changed sign against the desired one: the ICR is led
            out through infinity towards the desired side, Fig. 7).
        desired_icr: homogeneous ICR of ``desired`` (None for a zero command).
        chosen_icr: homogeneous ICR the wheels are steered to (None at standstill).
        distance: angle between the two, rad (0 when feasible).
        violation: the largest window violation of the chosen ICR, rad (0 unless
            ``least_violating``).
        window_bounds: per wheel ``(lo, hi, rate_lo, rate_hi, base)``, see :attr:`windows`.
        steer_set: steering set values, rad, each inside its window.
        wheel_speed_set: signed wheel ground speeds, m/s.
        drive_set: drive joint angular speeds, rad/s (``wheel_speed_set / radius``).
        length_scale: the robot's L, m.
        reference_point: the robot's reference point, m.
    """

    command: Twist
    desired: Twist
    feasible: bool
    modified: bool
    case: Case
    flags: tuple[str, ...]
    desired_icr: Vec3 | None
    chosen_icr: Vec3 | None
    distance: float
    violation: float
    window_bounds: tuple[tuple[float, float, float, float, float], ...]
    steer_set: tuple[float, ...]
    wheel_speed_set: tuple[float, ...]
    drive_set: tuple[float, ...]
    length_scale: float
    reference_point: tuple[float, float]

    @property
    def windows(self) -> tuple[SteeringWindow, ...]:
        """Every wheel's steering window for the next tick (Eq. 13)."""
        return tuple(SteeringWindow(*bounds) for bounds in self.window_bounds)

    def icr_point(
        self, which: Literal["desired", "chosen"] = "chosen"
    ) -> tuple[float, float] | None:
        """The ICR in the robot frame, m; None at infinity or standstill."""
        u = self.chosen_icr if which == "chosen" else self.desired_icr
        if u is None:
            return None
        return unit_to_icr_point(u, self.length_scale, self.reference_point)


class _WheelPass:
    """What the per-wheel passes read of one wheel: steering rate limit (rad/s), rate step
    per tick (rad/s), offset from the reference point in units of L, radius (m).  A class,
    not a tuple: compiled, its attributes are C doubles read as they are, where a tuple's
    floats are unboxed at each read (five a wheel a tick)."""

    __slots__ = ("dx", "dy", "radius", "rate_limit", "rate_step")

    def __init__(
        self, rate_limit: float, rate_step: float, dx: float, dy: float, radius: float
    ) -> None:
        self.rate_limit = rate_limit
        self.rate_step = rate_step
        self.dx = dx
        self.dy = dy
        self.radius = radius


class Limiter:
    """The paper's limiter for one robot.

    The only state kept between ticks is the previous output command (for the spin guard);
    :meth:`reset` clears it.  Deterministic; no I/O.

    Example:
        >>> from wmr_limit import Limiter, Twist, WheelState, paper_robot
        >>> limiter = Limiter(paper_robot())
        >>> result = limiter.step(Twist(1.0, 0.0, 0.0), WheelState.at_rest(4))
        >>> result.case, result.command
        ('feasible', Twist(vx=1.0, vy=0.0, omega=0.0))
    """

    def __init__(self, robot: Robot, options: LimiterOptions | None = None) -> None:
        self.robot = robot
        self.options = options if options is not None else LimiterOptions()
        self.options.validate()
        scale = robot.length_scale
        px, py = robot.reference_point
        period = robot.period
        self._scale = scale
        # The same float, held as an object: compiled, a float attribute is a C double, boxed
        # anew each time a result takes it (a feasible tick's result takes it and two zeros).
        self._scale_object: object = scale
        self._zero: object = 0.0
        self._period = period
        self._count = len(robot.wheels)
        self._radii = tuple(w.radius for w in robot.wheels)
        self._offsets = tuple(
            ((w.position[0] - px) / scale, (w.position[1] - py) / scale) for w in robot.wheels
        )
        self._has_wheel_bounds = any(
            w.limits.wheel_speed is not None or w.limits.wheel_accel is not None
            for w in robot.wheels
        )
        self._pass_constants = tuple(
            _WheelPass(w.limits.steer_rate, w.limits.steer_accel * period, dx, dy, w.radius)
            for w, (dx, dy) in zip(robot.wheels, self._offsets, strict=True)
        )
        self._reference_point = robot.reference_point
        self._previous: Twist | None = None

    def __reduce__(self) -> tuple[type[Limiter], tuple[Robot, LimiterOptions], Twist | None]:
        """Pickle and copy as the robot, the options and the previous output (compiled
        classes have no ``__dict__`` to copy)."""
        return (Limiter, (self.robot, self.options), self._previous)

    def __setstate__(self, previous: Twist | None) -> None:
        self._previous = previous

    @property
    def previous(self) -> Twist | None:
        """The last command :meth:`step` returned (None after :meth:`reset`)."""
        return self._previous

    def reset(self) -> None:
        """Forget the previous output (start of a new run)."""
        self._previous = None

    def windows(self, state: WheelState) -> tuple[SteeringWindow, ...]:
        """Every wheel's steering window for the next tick (Eq. 9-13)."""
        self._check_state(state)
        return tuple(SteeringWindow(*bounds) for bounds in self._window_bounds(state))

    def constraints(self, state: WheelState) -> tuple[WheelConstraint, ...]:
        """The windows as constraints on the homogeneous ICR (see :mod:`wmr_limit.region`)."""
        self._check_state(state)
        return self._constraints(self._window_bounds(state))

    def region(self, state: WheelState) -> Region:
        """The feasible ICR region for the next tick, as data (for plots and analysis)."""
        return region_fast(self.constraints(state))

    def step(self, desired: Twist, state: WheelState) -> StepResult:
        """Limit ``desired`` for the next tick, given the wheels' current ``state``.

        Raises:
            LimiterError: wrong number of wheels in ``state``, or a non-finite value.
        """
        result = self._limit_any(desired, state, self._previous)
        self._previous = result.command
        return result

    def _limit_any(self, desired: Twist, state: WheelState, previous: Twist | None) -> StepResult:
        try:
            return self._limit(desired, state, previous)
        except (TypeError, _NotPlainFloatsError):
            # Not all plain floats (numpy scalars, float32 included): the pure-Python kernel
            # raises _NotPlainFloatsError, the compiled one a TypeError where it unboxes one.
            # Both then compute on the values as Python floats (float64), with the same bits.
            desired, state = plain_inputs(desired, state)
            return self._limit(desired, state, previous)

    # -- internals ---------------------------------------------------------------------------

    def _check_state(self, state: WheelState) -> None:
        n = self._count
        arrays = [("steer", state.steer), ("steer_rate", state.steer_rate)]
        if state.drive is not None:
            arrays.append(("drive", state.drive))
        for name, values in arrays:
            if len(values) != n:
                raise LimiterError(
                    f"wheel state '{name}' has {len(values)} values but robot"
                    f" '{self.robot.name}' has {n} wheels ({', '.join(self.robot.wheel_names)})"
                )
            for i, v in enumerate(values):
                if not isfinite(v):
                    raise LimiterError(
                        f"wheel state '{name}' of wheel '{self.robot.wheels[i].name}' is {v!r};"
                        " every value must be finite"
                    )

    def _window_bounds(
        self, state: WheelState
    ) -> tuple[tuple[float, float, float, float, float], ...]:
        period = self._period
        if self.options.window_model != "corrected":
            return tuple(
                astuple_window(
                    steering_window(
                        float(angle),
                        float(rate),
                        period=period,
                        max_rate=rmax,
                        max_accel=step / period,
                        model=self.options.window_model,
                    )
                )
                for angle, rate, rmax, step in zip(
                    state.steer,
                    state.steer_rate,
                    [c.rate_limit for c in self._pass_constants],
                    [c.rate_step for c in self._pass_constants],
                    strict=True,
                )
            )
        bounds = []
        for angle, rate, constants in zip(
            state.steer, state.steer_rate, self._pass_constants, strict=True
        ):
            rmax = constants.rate_limit
            step = constants.rate_step
            # Eq. 11-13 with Eq. 12 corrected; see wmr_limit.limits.steering_window.
            rate_lo = rate - step
            if rate_lo < -rmax:
                rate_lo = -rmax
            rate_hi = rate + step
            if rate_hi > rmax:
                rate_hi = rmax
            if rate_lo > rate_hi:
                rate_lo = rate_hi = rate - step if rate > 0 else rate + step
            bounds.append(
                (angle + rate_lo * period, angle + rate_hi * period, rate_lo, rate_hi, float(angle))
            )
        return tuple(bounds)

    def _constraints(self, bounds: Bounds) -> tuple[WheelConstraint, ...]:
        # Widened by the tolerance: a zero-width window (a wheel braking from over-speed, or
        # the literal Eq. 12 at full rate) would make the region a point rounding can lose.
        slack = self.options.tolerance
        return tuple(
            WheelConstraint.make(dx, dy, b[0] - slack, b[1] + slack)
            for (dx, dy), b in zip(self._offsets, bounds, strict=True)
        )

    def _borders(self, bounds: Bounds, target: Vec3) -> tuple[list[SearchWheel], list[float]]:
        """The constrained wheels of :meth:`_constraints`, each with its border normals, and
        the normals' dot products with ``target`` (lo, hi per wheel): the input of the
        closest-point search (:func:`~wmr_limit.region.closest_from_search_wheels`), with no
        objects but the wheels."""
        slack = self.options.tolerance
        tx, ty, tw = target
        wheels: list[SearchWheel] = []
        along: list[float] = []
        constants = self._pass_constants
        # Indexed: compiled, zip(strict=True) is a call into the interpreter.
        if len(bounds) != len(constants):
            raise ValueError(f"{len(bounds)} windows for {len(constants)} wheels")
        for i in range(len(constants)):
            # The offsets as C doubles (a tuple's floats are unboxed at each read).
            wheel = constants[i]
            dx = wheel.dx
            dy = wheel.dy
            lo = bounds[i][0] - slack
            hi = bounds[i][1] + slack
            if hi - lo >= _PI:
                continue  # admits every ICR
            c_lo, s_lo, c_hi, s_hi = cos(lo), sin(lo), cos(hi), sin(hi)
            # WheelConstraint.normal, inlined: (-sin, cos, z) / |.|, z = cos dx + sin dy.
            z = c_lo * dx + s_lo * dy
            norm = sqrt(1.0 + z * z)
            o0, o1, o2 = -s_lo / norm, c_lo / norm, z / norm
            along.append(o0 * tx + o1 * ty + o2 * tw)
            z = c_hi * dx + s_hi * dy
            norm = sqrt(1.0 + z * z)
            q0, q1, q2 = -s_hi / norm, c_hi / norm, z / norm
            along.append(q0 * tx + q1 * ty + q2 * tw)
            wheels.append(
                SearchWheel(dx, dy, lo, hi, c_lo, s_lo, c_hi, s_hi, o0, o1, o2, q0, q1, q2)
            )
        return wheels, along

    def _limit(self, desired: Twist, state: WheelState, previous: Twist | None) -> StepResult:
        n = self._count
        drive = state.drive
        # Tuples (no copy of a tuple): compiled, indexing a Sequence is a generic call.
        steers: tuple[float, ...] = tuple(state.steer)
        rates: tuple[float, ...] = tuple(state.steer_rate)
        drive_values: tuple[float, ...] = tuple(drive) if drive is not None else ()
        if len(steers) != n or len(rates) != n or (drive is not None and len(drive_values) != n):
            self._check_state(state)
        # One sum of every value: not finite if any value is not (or if the sum overflows:
        # then _check_state finds nothing), and not a float if any value is a numpy scalar
        # (pure Python).  A loop, not sum(): compiled, sum() is a call into the interpreter
        # (a sixth of a feasible tick), the loop adds C doubles.
        total = 0.0
        for i in range(n):
            total += steers[i] + rates[i]
        for i in range(len(drive_values)):
            total += drive_values[i]
        if not _finite(total):
            self._check_state(state)
        vx_des, vy_des, omega_des = desired
        desired_sum = vx_des + vy_des + omega_des
        if type(total) is not float or type(desired_sum) is not float:
            raise _NotPlainFloatsError  # see _limit_any
        if not _finite(desired_sum):
            raise LimiterError(f"desired command {tuple(desired)} is not finite")
        options = self.options
        scale = self._scale
        tolerance = options.tolerance

        wz = omega_des * scale
        size = math.sqrt(vx_des * vx_des + vy_des * vy_des + wz * wz)
        if size < STANDSTILL:
            # Hold the angles, braking the steering rate as hard as the window allows.
            bounds = self._window_bounds(state)
            period = self._period
            steer = tuple(b[4] + min(max(0.0, b[2]), b[3]) * period for b in bounds)
            zero = (0.0,) * n
            command = Twist(0.0, 0.0, 0.0)
            moved = tuple(desired) != (0.0, 0.0, 0.0)  # below STANDSTILL but not zero
            return StepResult(
                command,
                desired,
                not moved,
                moved,
                "standstill",
                (),
                None,
                None,
                0.0,
                0.0,
                bounds,
                steer,
                zero,
                zero,
                scale,
                self.robot.reference_point,
            )
        target: Vec3 = (vx_des / size, vy_des / size, wz / size)

        # The cheap check (Eq. 14-15), with the set values for the target on the way.
        if options.window_model == "corrected":
            bounds, steering, speeds, drives = self._windows_and_steering(
                steers, rates, target, tolerance, size
            )
            if steering is not None and not self._has_wheel_bounds:
                # Feasible, and no wheel bound to check: the desired command passes (the
                # general path below gives the same result, with more steps).  The target
                # made a tuple once (compiled, a Vec3 is a C struct, made a new tuple at each
                # use as an object).
                target_object: object = target
                zero_object = self._zero
                return _new_result(
                    (
                        desired,
                        desired,
                        True,
                        False,
                        "feasible",
                        ("icr_on_wheel",) if steering[2] else (),
                        target_object,
                        target_object,
                        zero_object,
                        zero_object,
                        bounds,
                        tuple(steering[0]),
                        tuple(speeds),
                        tuple(drives),
                        self._scale_object,
                        self._reference_point,
                    )
                )
        else:
            bounds = self._window_bounds(state)
            steering = self._steering(target, bounds, tolerance)
        case: Case
        violation = 0.0
        if steering is not None:
            chosen, distance, case = target, 0.0, "feasible"
        else:
            wheels, along = self._borders(bounds, target)
            found = closest_from_search_wheels(wheels, along, target, tolerance)
            if found is not None:
                chosen, distance, case = found
            else:
                chosen, violation = _least_violating(self._constraints(bounds), target, options)
                distance = acos(
                    min(
                        1.0,
                        abs(chosen[0] * target[0] + chosen[1] * target[1] + chosen[2] * target[2]),
                    )
                )
                case = "least_violating"
            steering = self._steering(chosen, bounds, None)
            assert steering is not None  # without a tolerance every wheel is steered
        steer_set, gains, on_wheel = steering
        flags = ["icr_on_wheel"] if on_wheel else []

        # Magnitude: the wanted size of the command on the chosen ICR, then its bounds.
        if case == "feasible":
            wanted = size
        elif (
            options.speed_rule == "paper"
            and hypot(vx_des, vy_des) > STANDSTILL
            and hypot(chosen[0], chosen[1]) > 1e-9
        ):
            wanted = hypot(vx_des, vy_des) / hypot(chosen[0], chosen[1])
        else:
            wanted = vx_des * chosen[0] + vy_des * chosen[1] + wz * chosen[2]
        intervals = self._wheel_intervals(gains, drive) if self._has_wheel_bounds else []
        feasible = case == "feasible" and (
            not intervals
            or all(b_lo - 1e-12 <= wanted <= b_hi + 1e-12 for _, b_lo, b_hi in intervals)
        )
        if case == "feasible" and not feasible:
            case = "scaled"
        if case != "feasible" and abs(chosen[2]) > 1e-15:
            previous_omega = abs(previous.omega) if previous is not None else 0.0
            cap = max(abs(omega_des), previous_omega) + options.spin_margin
            reach = cap * scale / abs(chosen[2])
            intervals.append(("spin_guard", -reach, reach))
        magnitude = wanted
        if intervals:
            lo_m, hi_m = -_INF, _INF
            for name, b_lo, b_hi in intervals:
                new_lo, new_hi = max(lo_m, b_lo), min(hi_m, b_hi)
                if new_lo > new_hi:
                    if "bounds_conflict" not in flags:
                        flags.append("bounds_conflict")
                    continue
                if not (b_lo <= wanted <= b_hi) and name not in flags:
                    flags.append(name)
                lo_m, hi_m = new_lo, new_hi
            magnitude = min(max(wanted, lo_m), hi_m)

        if feasible:
            command = desired
        else:
            omega = magnitude * chosen[2] / scale
            command = make_twist((magnitude * chosen[0], magnitude * chosen[1], omega))
            if omega * omega_des < 0:
                flags.append("through_infinity")
        # gain * magnitude, no frame; list displays: compiled, map() and a bound method are
        # calls into the interpreter per wheel.
        wheel_speeds = tuple([magnitude * gain for gain in gains])
        radii = self._radii
        return _new_result(
            (
                command,
                desired,
                feasible,
                not feasible,
                case,
                tuple(flags),
                target,
                chosen,
                distance,
                violation,
                bounds,
                tuple(steer_set),
                wheel_speeds,
                tuple([wheel_speeds[i] / radii[i] for i in range(len(wheel_speeds))]),
                scale,
                self._reference_point,
            )
        )

    def _steering(
        self,
        u: Vec3,
        bounds: Bounds,
        tolerance: float | None,
    ) -> tuple[list[float], list[float], bool] | None:
        """Steering set values and wheel speeds for ICR ``u`` (Eq. 5-8).

        Per wheel: the set value (of phi + k pi the one :func:`steering_branch` picks,
        clamped into the window) and the signed wheel speed per unit command size; and
        whether some wheel sits at the ICR (it holds its angle, braking).  With a
        ``tolerance``, None as soon as a wheel's heading misses its window by more (Eq. 14-15,
        the cheap check).
        """
        ux, uy, uw = u
        period = self._period
        slack = self.options.tolerance
        steer_set = []
        gains = []
        on_wheel = False
        constants = self._pass_constants
        # Indexed: compiled, zip(strict=True) is a call into the interpreter.
        if len(bounds) != len(constants):
            raise ValueError(f"{len(bounds)} windows for {len(constants)} wheels")
        for i in range(len(constants)):
            wheel = constants[i]  # the offsets as C doubles, as in _borders
            dx = wheel.dx
            dy = wheel.dy
            lo, hi, rate_lo, rate_hi, base = bounds[i]
            # Objects: boxed once for hypot and atan2 (see _windows_and_steering).
            vx: SupportsFloat = ux - uw * dy
            vy: SupportsFloat = uy + uw * dx
            gain = hypot(vx, vy)
            if gain < AT_ICR:
                on_wheel = True
                steer_set.append(base + min(max(0.0, rate_lo), rate_hi) * period)
                gains.append(0.0)
                continue
            heading = atan2(vy, vx)
            if tolerance is not None:
                width = hi - lo
                if width < _PI:
                    offset = (heading - lo) % _PI
                    if width + tolerance < offset < _PI - tolerance:
                        return None
            # steering_branch, inlined for its common case: the branch nearest the current
            # angle lies in the window.
            turns = round_half_even((base - heading) / _PI)
            nearest = heading + _PI * turns
            if nearest < lo or nearest > hi:
                if nearest < lo - slack or nearest > hi + slack:
                    turns = steering_branch(heading, lo, hi, base, slack)
                    nearest = heading + _PI * turns
                nearest = lo if nearest < lo else hi if nearest > hi else nearest
            steer_set.append(nearest)
            # A half turn more or less drives the wheel the other way (Eq. 8).
            gains.append(-gain if turns & 1 else gain)
        return steer_set, gains, on_wheel

    def _windows_and_steering(
        self,
        steers: tuple[float, ...],
        rates: tuple[float, ...],
        u: Vec3,
        tolerance: float,
        size: float,
    ) -> tuple[
        tuple[tuple[float, float, float, float, float], ...],
        tuple[list[float], list[float], bool] | None,
        list[float],
        list[float],
    ]:
        """``_window_bounds(state)`` and ``_steering(u, bounds, tolerance)`` in one pass over
        the wheels, for the corrected window model: all the per-wheel work of a feasible tick.
        ``steers`` and ``rates`` are the state's angles and rates as tuples (``_limit`` has
        made them and checked their lengths: compiled, indexing a Sequence is a generic call).
        The same expressions as those two methods, so the same numbers to the last bit.
        Each is made only for whom it is for (the lists of the other left empty): with wheel
        bounds, the gains (for the general path, which checks the bounds); without, the wheel
        speeds (m/s) and drive speeds (rad/s) of a command of ``size`` on ``u``, as the
        general path computes them (``gain * size``, then ``/ radius``), for the result of a
        feasible tick."""
        ux, uy, uw = u
        period = self._period
        slack = tolerance  # of the branch choice too, as in _steering
        bounds = []
        steer_set: list[float] = []
        gains: list[float] = []
        speeds: list[float] = []
        drives: list[float] = []
        on_wheel = False
        admitted = True
        bounded = self._has_wheel_bounds
        constants = self._pass_constants
        # Indexed, not zip(strict=True): compiled, a zip is a call into the interpreter; _limit
        # has checked the lengths.
        for i in range(self._count):
            angle = steers[i]
            rate = rates[i]
            wheel = constants[i]
            rmax = wheel.rate_limit
            step = wheel.rate_step
            dx = wheel.dx
            dy = wheel.dy
            radius = wheel.radius
            # The window (Eq. 11-13), as in _window_bounds.
            rate_lo = rate - step
            if rate_lo < -rmax:
                rate_lo = -rmax
            rate_hi = rate + step
            if rate_hi > rmax:
                rate_hi = rmax
            if rate_lo > rate_hi:
                rate_lo = rate_hi = rate - step if rate > 0 else rate + step
            lo = angle + rate_lo * period
            hi = angle + rate_hi * period
            base = float(angle)
            bounds.append((lo, hi, rate_lo, rate_hi, base))
            if not admitted:
                continue  # only the windows are still needed
            # The heading and the set value (Eq. 5-8, 14-15), as in _steering.  The two
            # components held as objects: compiled, hypot and atan2 are interpreter calls,
            # and a C double is boxed anew for each call it is passed to.
            vx: SupportsFloat = ux - uw * dy
            vy: SupportsFloat = uy + uw * dx
            gain = hypot(vx, vy)
            if gain < AT_ICR:
                on_wheel = True
                steer_set.append(base + min(max(0.0, rate_lo), rate_hi) * period)
                if bounded:
                    gains.append(0.0)
                else:
                    speeds.append(0.0)
                    drives.append(0.0)
                continue
            heading = atan2(vy, vx)
            width = hi - lo
            if width < _PI:
                offset = (heading - lo) % _PI
                if width + tolerance < offset < _PI - tolerance:
                    admitted = False
                    continue
            turns = round_half_even((base - heading) / _PI)
            nearest = heading + _PI * turns
            if nearest < lo or nearest > hi:
                if nearest < lo - slack or nearest > hi + slack:
                    turns = steering_branch(heading, lo, hi, base, slack)
                    nearest = heading + _PI * turns
                nearest = lo if nearest < lo else hi if nearest > hi else nearest
            steer_set.append(nearest)
            if turns & 1:
                gain = -gain
            if bounded:
                gains.append(gain)
            else:
                speed = gain * size
                speeds.append(speed)
                drives.append(speed / radius)
        steering = (steer_set, gains, on_wheel) if admitted else None
        return tuple(bounds), steering, speeds, drives

    def _wheel_intervals(
        self, gains: Sequence[float], drive: Sequence[float] | None
    ) -> list[tuple[str, float, float]]:
        """The command sizes each wheel's speed and acceleration bound allows (Eq. 15, 2nd
        line): with the ICR fixed every wheel speed is linear in the size (``gains``, signed,
        see :meth:`_steering`)."""
        intervals: list[tuple[str, float, float]] = []
        period = self._period
        for i, wheel in enumerate(self.robot.wheels):
            slope = gains[i]
            gain = abs(slope)
            if gain < AT_ICR:
                continue
            limits = wheel.limits
            if limits.wheel_speed is not None:
                reach = limits.wheel_speed / gain
                intervals.append(("wheel_speed", -reach, reach))
            if limits.wheel_accel is not None and drive is not None:
                current = float(drive[i]) * self._radii[i]
                a = (current - limits.wheel_accel * period) / slope
                b = (current + limits.wheel_accel * period) / slope
                intervals.append(("wheel_accel", min(a, b), max(a, b)))
        return intervals


# Final: compiled, C statics (a class name is looked up in the module's dict at each use).
_tuple_new: Final = tuple.__new__
_step_result: Final = StepResult


def _new_result(fields: tuple[object, ...]) -> StepResult:
    """``StepResult`` from a tuple of its fields, without the Python-level ``__new__``.

    A function, not a ``functools.partial`` of ``tuple.__new__``: compiled, it is a C call,
    where a partial is an interpreter call that joins its arguments into a new tuple."""
    return _tuple_new(_step_result, fields)


def astuple_window(window: SteeringWindow) -> tuple[float, float, float, float, float]:
    return (window.lo, window.hi, window.rate_lo, window.rate_hi, window.base)


def steering_branch(
    heading: float,
    lo: float,
    hi: float,
    angle: float,
    slack: float = FEASIBILITY_TOLERANCE,
) -> int:
    """Which of the steering angles ``heading + k pi`` to command (Eq. 8); returns k.

    Every ``heading + k pi`` drives the wheel along ``heading`` (an odd k with the wheel speed
    reversed).  Of those inside the window ``[lo, hi]`` (rad, widened by ``slack``) the one
    nearest the wheel's current ``angle`` (rad, the prediction of Eq. 9): the least motion;
    of two exactly as near, the even k.  With none inside (only a window narrower than pi can
    miss them all), the one nearest the window's centre, which the caller clamps to the
    window's edge: the least violation.

    Not the one nearest the window's centre, the coasting angle ``angle + rate T``: a window
    narrower than pi holds at most one branch, and both rules agree; a wider one (fast
    actuators) can hold two, and a wheel turning by pi per tick keeps its centre a half turn
    ahead, so that rule turned it by pi again on every tick, flipping the drive sign.
    """
    turns = round_half_even((angle - heading) / _PI)
    nearest = heading + _PI * turns
    low, high = lo - slack, hi + slack
    if nearest < low:
        # Out of reach (the wheel must move on, or cannot get there this tick): the first
        # branch past the near edge, if that one is inside.
        steps = (low - nearest) / _PI
        if isfinite(steps):
            up = turns + math.ceil(steps)
            if heading + _PI * up <= high:
                return up
    elif nearest > high:
        steps = (nearest - high) / _PI
        if isfinite(steps):
            down = turns - math.ceil(steps)
            if heading + _PI * down >= low:
                return down
    else:
        return turns
    return round_half_even((0.5 * (lo + hi) - heading) / _PI)


class _NotPlainFloatsError(Exception):
    """An input value is a numpy scalar (or another number type), not a Python float."""


def plain_inputs(desired: Twist, state: WheelState) -> tuple[Twist, WheelState]:
    """``desired`` and ``state`` with every value a Python float (numpy scalars converted).

    :meth:`Limiter.step` computes on these when given numpy scalars (float32 included), so
    that both kernels compute in float64 and return plain floats.
    """
    command: Sequence[SupportsFloat] = desired
    steer: Sequence[SupportsFloat] = state.steer
    rate: Sequence[SupportsFloat] = state.steer_rate
    drive: Sequence[SupportsFloat] | None = state.drive
    return (
        Twist(float(command[0]), float(command[1]), float(command[2])),
        WheelState(
            tuple([float(v) for v in steer]),
            tuple([float(v) for v in rate]),
            None if drive is None else tuple([float(v) for v in drive]),
        ),
    )


def limit_command(
    robot_or_limiter: Limiter | Robot,
    desired: Twist,
    state: WheelState,
    *,
    previous: Twist | None = None,
) -> StepResult:
    """The stateless form of :meth:`Limiter.step`; ``previous`` is the last output (spin guard)."""
    limiter = (
        robot_or_limiter if isinstance(robot_or_limiter, Limiter) else Limiter(robot_or_limiter)
    )
    return limiter._limit_any(desired, state, previous)


def _least_violating(
    constraints: tuple[WheelConstraint, ...], target: Vec3, options: LimiterOptions
) -> tuple[Vec3, float]:
    """The ICR that minimises the largest window violation, and that violation (rad).

    Every window is widened by the same margin until some ICR is admitted by all (bisection
    on the margin, to ``options.violation_resolution``); of those, the one nearest ``target``.
    """
    upper = max_violation(constraints, target)
    best: Vec3 = target
    lower = 0.0
    while upper - lower > options.violation_resolution:
        middle = 0.5 * (lower + upper)
        # Half the steps find no ICR: the candidate search alone is the faster there.
        found = closest_by_candidates(
            tuple(c.widened(middle) for c in constraints), target, options.tolerance
        )
        if found is None:
            lower = middle
        else:
            best = found[0]
            upper = middle
    return best, max_violation(constraints, best)
