"""Steering windows for the next tick: the paper's Eq. 9-13 with Eq. 12 corrected.

The steering actuator is the paper's second-order model: over one control period T its rate
changes by at most ``steer_accel * T`` and never exceeds ``steer_rate``; angles advance by the
first difference quotient (Eq. 10), ``phi(k+1) = phi(k) + rate(k+1) T``.

Given the steering angle ``phi`` and rate ``r`` at the current tick (Eq. 9-10's prediction, or
a measurement), the set value for the next tick can be reached iff it lies in
``[phi + r_lo T, phi + r_hi T]`` with

* ``corrected`` (default): ``r_lo = max(r - a T, -r_max)``, ``r_hi = min(r + a T, r_max)``;
  a wheel at full rate may always slow down.  When ``|r|`` already exceeds ``r_max`` by more
  than ``a T`` (a measured over-speed), the window is the single angle reached by braking
  as hard as possible.
* ``paper``: Eq. 12 as printed, ``r -+ a* T`` with ``a* = a`` while ``|r| + a T < r_max`` and
  ``a* = (r_max - |r|) / T`` otherwise.  At ``|r| = r_max`` the window shrinks to one angle
  and the wheel can never slow down; it is here so that the difference can be shown.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from wmr_limit._fields import field_values

__all__ = ["SteeringWindow", "WindowModel", "predict_steering", "steering_window"]

WindowModel = Literal["corrected", "paper"]


@dataclass(frozen=True, slots=True)
class SteeringWindow:
    """Reachable steering set values of one wheel for the next tick (Eq. 13).

    Attributes:
        lo: lowest reachable angle, rad (unwrapped, like the input angle).
        hi: highest reachable angle, rad.
        rate_lo: the steering rate, rad/s, that reaches ``lo``.
        rate_hi: the steering rate, rad/s, that reaches ``hi``.
        base: the current angle the window is built around, rad.
    """

    lo: float
    hi: float
    rate_lo: float
    rate_hi: float
    base: float

    def __reduce__(self) -> tuple[type[SteeringWindow], tuple[object, ...]]:
        """Pickle and copy by the fields (see :mod:`wmr_limit._fields`)."""
        return (SteeringWindow, field_values(self))

    @property
    def width(self) -> float:
        return self.hi - self.lo


def predict_steering(
    previous_angle: float, commanded_change: float, period: float
) -> tuple[float, float]:
    """Eq. 9-10: the predicted angle and rate at this tick.

    Args:
        previous_angle: the steering angle measured at the previous tick k-1, rad.
        commanded_change: the set-value change commanded from k-1 to k, rad.
        period: control period T, s.

    Returns:
        ``(phi_pred, phi_dot_pred)`` in rad and rad/s.
    """
    predicted = previous_angle + commanded_change
    return predicted, (predicted - previous_angle) / period


def steering_window(
    angle: float,
    rate: float,
    *,
    period: float,
    max_rate: float,
    max_accel: float,
    model: WindowModel = "corrected",
) -> SteeringWindow:
    """The steering window for the next tick (Eq. 11-13), see the module docstring.

    Args:
        angle: steering angle at this tick, rad.
        rate: steering rate at this tick, rad/s.
        period: control period T, s.
        max_rate: steering rate limit, rad/s.
        max_accel: steering acceleration limit, rad/s^2.
        model: ``"corrected"`` (physical) or ``"paper"`` (Eq. 12 as printed).
    """
    step = max_accel * period
    if model == "corrected":
        rate_lo = max(rate - step, -max_rate)
        rate_hi = min(rate + step, max_rate)
        if rate_lo > rate_hi:
            rate_lo = rate_hi = rate - step if rate > 0 else rate + step
    elif model == "paper":
        accel = max_accel if abs(rate) + step < max_rate else (max_rate - abs(rate)) / period
        accel = max(accel, 0.0)
        rate_lo = rate - accel * period
        rate_hi = rate + accel * period
    else:
        raise ValueError(f"unknown window model {model!r}; use 'corrected' or 'paper'")
    return SteeringWindow(
        lo=angle + rate_lo * period,
        hi=angle + rate_hi * period,
        rate_lo=rate_lo,
        rate_hi=rate_hi,
        base=angle,
    )


def angle_distance_to_window(direction: float, window: SteeringWindow) -> float:
    """How far (rad) the wheel direction ``direction`` (mod pi, Eq. 8) lies outside ``window``."""
    width = window.hi - window.lo
    if width >= math.pi:
        return 0.0
    offset = (direction - window.lo) % math.pi
    if offset <= width:
        return 0.0
    return min(offset - width, math.pi - offset)
