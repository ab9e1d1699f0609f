"""Servo models of the wheel modules, for closed-loop replay (pure, no I/O).

Steering: the paper's second-order actuator (its Eq. 10-12 model) discretised at the
control period T: each tick the steering rate changes by at most ``steer_accel * T`` and
never exceeds ``steer_rate``; the angle then advances by ``rate * T``.  A set value that can
be reached this tick (one inside the limiter's window) is reached exactly; one out of reach
saturates the servo, which then chases it at full rate and brakes in time
(``|rate| <= sqrt(2 a |error|)``) so as not to overshoot much.  Options for realism: a
first-order lag (time constant ``tau``: the servo chases ``phi + (set - phi)(1 - e^(-T/tau))``)
and a one-tick transport delay.

Drive: the wheel ground speed follows its set value within ``wheel_accel`` (and
``wheel_speed``), when the robot gives those limits.

``kind="ideal"`` follows every set value exactly (the paper's Fig. 9(a) hardware, faster than
the limits applied in Fig. 9(b)).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from enum import Enum

from wmr_limit._fields import field_values
from wmr_limit.errors import ConfigError
from wmr_limit.limiter import WheelState
from wmr_limit.robot import Robot

# Servo's state between ticks, as pickled: angles, rates, accelerations, speeds, saturation,
# the delayed set values.
_ServoMotion = tuple[
    list[float],
    list[float],
    list[float],
    list[float],
    list[bool],
    "tuple[Sequence[float], Sequence[float]] | None",
]

__all__ = ["Servo", "ServoConfig", "ServoKind"]


# str and Enum, not StrEnum: that is Python 3.11+.
class ServoKind(str, Enum):
    """The servo model: ``limited`` (rate and acceleration saturation) or ``ideal``."""

    LIMITED = "limited"
    IDEAL = "ideal"

    def __str__(self) -> str:  # "ideal", not "ServoKind.IDEAL", in str() and f-strings
        return self.value


@dataclass(frozen=True, slots=True)
class ServoConfig:
    """The actuators' physical behaviour (apart from the limiter's limits).

    Attributes:
        kind: ``"limited"`` (rate and acceleration saturation) or ``"ideal"``, as a
            :class:`ServoKind` or its string.
        steer_rate: rad/s, the servo's steering rate limit; None: the robot's per-wheel limit.
        steer_accel: rad/s^2; None: the robot's per-wheel limit.
        time_constant: s, first-order lag of the steering loop (0: none).
        delay_ticks: 0 or 1, transport delay of the set values in ticks.
    """

    kind: ServoKind | str = ServoKind.LIMITED
    steer_rate: float | None = None
    steer_accel: float | None = None
    time_constant: float = 0.0
    delay_ticks: int = 0

    def __reduce__(self) -> tuple[type[ServoConfig], tuple[object, ...]]:
        """Pickle and copy by the fields (see :mod:`wmr_limit._fields`)."""
        return (ServoConfig, field_values(self))

    def validate(self) -> None:
        """Raise :class:`ConfigError` unless valid (an unknown ``kind``: ``key="servo.kind"``)."""
        if self.kind not in tuple(ServoKind):
            raise ConfigError(
                f"must be one of {', '.join(ServoKind)}, got {self.kind!r}", key="servo.kind"
            )
        for name in ("steer_rate", "steer_accel"):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value > 0):
                raise ConfigError(f"servo {name} must be a positive number, got {value!r}")
        if not (math.isfinite(self.time_constant) and self.time_constant >= 0):
            raise ConfigError(f"servo time constant must be >= 0 s, got {self.time_constant!r}")
        if self.delay_ticks not in (0, 1):
            raise ConfigError(f"servo delay must be 0 or 1 tick, got {self.delay_ticks!r}")


class Servo:
    """The wheel modules of one robot, stepped once per control period.

    Args:
        robot: the robot (period, wheel radii and limits).
        config: the servo behaviour.
        initial: the starting state (default: at rest, wheels at 0 rad).
    """

    def __init__(
        self, robot: Robot, config: ServoConfig | None = None, initial: WheelState | None = None
    ) -> None:
        self.config = config if config is not None else ServoConfig()
        self.config.validate()
        self.robot = robot
        n = len(robot.wheels)
        self._period = robot.period
        self._rate = tuple(
            self.config.steer_rate if self.config.steer_rate is not None else w.limits.steer_rate
            for w in robot.wheels
        )
        self._accel_step = tuple(
            (
                self.config.steer_accel
                if self.config.steer_accel is not None
                else w.limits.steer_accel
            )
            * robot.period
            for w in robot.wheels
        )
        self._speed_max = tuple(w.limits.wheel_speed for w in robot.wheels)
        self._speed_step = tuple(
            None if w.limits.wheel_accel is None else w.limits.wheel_accel * robot.period
            for w in robot.wheels
        )
        self._radii = tuple(w.radius for w in robot.wheels)
        tau = self.config.time_constant
        self._lag = 1.0 if tau == 0.0 else 1.0 - math.exp(-robot.period / tau)
        start = initial if initial is not None else WheelState.at_rest(n)
        self.steer = [float(v) for v in start.steer]
        self.steer_rate = [float(v) for v in start.steer_rate]
        self.steer_accel = [0.0] * n
        drive = start.drive if start.drive is not None else (0.0,) * n
        self.speed = [float(d) * r for d, r in zip(drive, self._radii, strict=True)]
        self.saturated = [False] * n
        #: Whether some steering servo saturated in the last step: ``any(saturated)``.
        self.any_saturated = False
        self._pending: tuple[Sequence[float], Sequence[float]] | None = None

    def __reduce__(self) -> tuple[type[Servo], tuple[Robot, ServoConfig], _ServoMotion]:
        """Pickle and copy as the robot, the config and the motion (compiled classes have
        no ``__dict__`` to copy)."""
        motion = (
            list(self.steer),
            list(self.steer_rate),
            list(self.steer_accel),
            list(self.speed),
            list(self.saturated),
            self._pending,
        )
        return (Servo, (self.robot, self.config), motion)

    def __setstate__(self, motion: _ServoMotion) -> None:
        steer, rate, accel, speed, saturated, pending = motion
        self.steer, self.steer_rate, self.steer_accel = list(steer), list(rate), list(accel)
        self.speed, self.saturated, self._pending = list(speed), list(saturated), pending
        self.any_saturated = any(self.saturated)

    @property
    def state(self) -> WheelState:
        """The current state, as the limiter takes it (drive in rad/s)."""
        speed, radii = self.speed, self._radii
        return WheelState(
            tuple(self.steer),
            tuple(self.steer_rate),
            tuple([speed[i] / radii[i] for i in range(len(radii))]),
        )

    def step(self, steer_set: Sequence[float], wheel_speed_set: Sequence[float]) -> WheelState:
        """Advance one period towards the set values (rad; wheel ground speed in m/s).

        Returns the new state; :attr:`saturated` tells which steering servos could not reach
        their target this tick.
        """
        self.advance(steer_set, wheel_speed_set)
        return self.state

    def advance(self, steer_set: Sequence[float], wheel_speed_set: Sequence[float]) -> None:
        """:meth:`step` without building the new state (read :attr:`steer`, :attr:`speed`
        and the others; the replay's unlimited pipeline never needs it as a WheelState)."""
        if self.config.delay_ticks:
            pending, self._pending = self._pending, (steer_set, wheel_speed_set)
            if pending is None:
                pending = (tuple(self.steer), tuple(self.speed))
            steer_set, wheel_speed_set = pending
        period = self._period
        ideal = self.config.kind == "ideal"
        lag = self._lag
        steer, rates, accels, saturated = (
            self.steer,
            self.steer_rate,
            self.steer_accel,
            self.saturated,
        )
        any_saturated = False
        # A tuple (no copy of a tuple): compiled, iterating a Sequence is generic.
        targets: tuple[float, ...] = tuple(steer_set)
        for i in range(len(targets)):
            target = targets[i]
            angle = steer[i]
            rate = rates[i]
            if lag != 1.0:
                target = angle + (target - angle) * lag
            wanted = (target - angle) / period
            if ideal:
                new_rate = wanted
                saturated[i] = False
                steer[i] = target
            else:
                step = self._accel_step[i]
                limit = self._rate[i]
                low = rate - step if rate - step > -limit else -limit
                high = rate + step if rate + step < limit else limit
                # (target - angle) / T rounds to ~1e-12 rad/s at angles of some 100 rad
                # (multi-turn steering): judge reachability with a 1e-9 rad/s slack.
                if low - 1e-9 <= wanted <= high + 1e-9:
                    new_rate = wanted  # reachable this tick: reached exactly
                    saturated[i] = False
                else:
                    # Out of reach: chase it at full rate, braking in time (v^2 = 2 a d).
                    error = target - angle
                    chase = math.copysign(
                        min(limit, math.sqrt(2.0 * step / period * abs(error))), error
                    )
                    new_rate = min(max(chase, low), high)
                    saturated[i] = True
                    any_saturated = True
                steer[i] = angle + new_rate * period
            accels[i] = (new_rate - rate) / period
            rates[i] = new_rate
        self.any_saturated = any_saturated
        speeds = self.speed
        speed_targets: tuple[float, ...] = tuple(wheel_speed_set)
        for i in range(len(speed_targets)):
            target = speed_targets[i]
            if not ideal:
                speed_step = self._speed_step[i]
                if speed_step is not None:
                    current = speeds[i]
                    target = min(max(target, current - speed_step), current + speed_step)
                speed_max = self._speed_max[i]
                if speed_max is not None:
                    target = min(max(target, -speed_max), speed_max)
            speeds[i] = float(target)
