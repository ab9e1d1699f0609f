"""Limit-violation statistics of a replay (the numbers ``wmr-limit stats`` gates CI on).

Set-value sequences are checked with the paper's first difference quotient (Eq. 10): the
steering rate at tick k is ``(s_k - s_(k-1)) / T`` (``s_(-1)`` being the initial angle) and
the acceleration the difference of rates over T.  A tick *violates* when some wheel's rate or
acceleration exceeds its limit by more than :data:`VIOLATION_TOLERANCE`.

``desired`` is the inverse kinematics of the desired commands (what the wheels are asked to
do without limiting), ``limited`` the limiter's set values.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from wmr_limit.replay import ReplayResult

__all__ = ["VIOLATION_TOLERANCE", "compute_stats", "set_value_dynamics"]

VIOLATION_TOLERANCE = 1e-6
"""rad/s and rad/s^2 by which a rate or acceleration may exceed its limit."""

FloatArray = NDArray[np.float64]


def set_value_dynamics(
    angles: FloatArray, initial: FloatArray, period: float
) -> tuple[FloatArray, FloatArray]:
    """Rates and accelerations of set-value sequences (ticks, wheels), first differences."""
    stacked = np.vstack([initial[None, :], angles])
    rates = np.diff(stacked, axis=0) / period
    accels = np.diff(np.vstack([np.zeros((1, angles.shape[1])), rates]), axis=0) / period
    return rates, accels


def _rms(values: NDArray[np.generic]) -> float:
    return float(math.sqrt(np.mean(np.square(values)))) if values.size else 0.0


def _max(values: NDArray[np.generic]) -> float:
    return float(np.max(np.abs(values))) if values.size else 0.0


def compute_stats(result: ReplayResult) -> dict[str, Any]:
    """The ``stats.json`` content of a replay (keys documented in the README)."""
    robot = result.robot
    cols = result.columns
    period = result.period
    ticks = result.ticks
    rate_limits = np.array([w.limits.steer_rate for w in robot.wheels])
    accel_limits = np.array([w.limits.steer_accel for w in robot.wheels])
    initial = result.wheel_matrix("steer")[0] - result.wheel_matrix("steer_rate")[0] * period
    per_source: dict[str, dict[str, NDArray[np.generic]]] = {}
    for source, prefix in (("desired", "steer_des"), ("limited", "steer_set")):
        angles = result.wheel_matrix(prefix)
        rates, accels = set_value_dynamics(angles, initial, period)
        over = (np.abs(rates) > rate_limits + VIOLATION_TOLERANCE) | (
            np.abs(accels) > accel_limits + VIOLATION_TOLERANCE
        )
        per_source[source] = {"rates": rates, "accels": accels, "over": over}

    def paths(suffix: str) -> FloatArray:
        return np.column_stack([cols[f"x{suffix}"], cols[f"y{suffix}"]]).astype(np.float64)

    reference = paths("_des")
    deviation = {
        name: np.hypot(*(paths(suffix) - reference).T)
        for name, suffix in (("unlimited", "_unl"), ("limited", ""))
    }
    limiter_us = np.asarray(cols["limiter_us"], dtype=np.float64)
    feasible = np.asarray(cols["feasible"], dtype=bool)
    modified = np.asarray(cols["modified"], dtype=bool)
    per_wheel: dict[str, Any] = {}
    for i, wheel in enumerate(robot.wheels):
        per_wheel[wheel.name] = {
            "limits": {
                "steer_rate": wheel.limits.steer_rate,
                "steer_accel": wheel.limits.steer_accel,
            },
            "violations": {
                s: int(np.count_nonzero(per_source[s]["over"][:, i])) for s in per_source
            },
            "steer_rate_max": {s: _max(per_source[s]["rates"][:, i]) for s in per_source},
            "steer_accel_max": {s: _max(per_source[s]["accels"][:, i]) for s in per_source},
        }
    limits: dict[str, Any] = {
        "period": period,
        "steer_rate": float(rate_limits.min()),
        "steer_accel": float(accel_limits.min()),
    }
    speed_limits = [w.limits.wheel_speed for w in robot.wheels if w.limits.wheel_speed is not None]
    accel_bounds = [w.limits.wheel_accel for w in robot.wheels if w.limits.wheel_accel is not None]
    limits["wheel_speed"] = min(speed_limits) if speed_limits else None
    limits["wheel_accel"] = min(accel_bounds) if accel_bounds else None
    return {
        "ticks": ticks,
        "duration_s": ticks * period,
        "period_s": period,
        "state_source": result.options.state_source,
        "method": result.options.method,
        "servo": result.options.servo.kind,
        "limits": limits,
        "infeasible_ticks": int(np.count_nonzero(~feasible)),
        "modified_ticks": int(np.count_nonzero(modified)),
        "infeasible_fraction": float(np.count_nonzero(~feasible) / ticks) if ticks else 0.0,
        "modified_fraction": float(np.count_nonzero(modified) / ticks) if ticks else 0.0,
        "violations": {
            s: int(np.count_nonzero(per_source[s]["over"].any(axis=1))) for s in per_source
        },
        "steer_rate_max": {s: _max(per_source[s]["rates"]) for s in per_source},
        "steer_accel_max": {s: _max(per_source[s]["accels"]) for s in per_source},
        "slip_rms": {
            "unlimited": _rms(np.asarray(cols["slip_unl"], dtype=np.float64)),
            "limited": _rms(np.asarray(cols["slip"], dtype=np.float64)),
        },
        "path_deviation_max_m": {k: _max(v) for k, v in deviation.items()},
        "path_deviation_final_m": {
            k: float(v[-1]) if v.size else 0.0 for k, v in deviation.items()
        },
        "command_deviation_rms": {
            **{
                axis: _rms(
                    np.asarray(cols[f"{axis}_opt"], dtype=np.float64)
                    - np.asarray(cols[f"{axis}_des"], dtype=np.float64)
                )
                for axis in ("vx", "vy", "omega")
            },
            # The three in one figure, omega weighted by the robot's length scale L (m/s).
            "scaled": _rms(
                np.sqrt(
                    sum(
                        np.square(
                            (
                                np.asarray(cols[f"{axis}_opt"], dtype=np.float64)
                                - np.asarray(cols[f"{axis}_des"], dtype=np.float64)
                            )
                            * (robot.length_scale if axis == "omega" else 1.0)
                        )
                        for axis in ("vx", "vy", "omega")
                    )
                )
            ),
        },
        "limiter_us": {
            "p50": float(np.percentile(limiter_us, 50)) if ticks else 0.0,
            "p99": float(np.percentile(limiter_us, 99)) if ticks else 0.0,
            "max": float(limiter_us.max()) if ticks else 0.0,
        },
        "cases": {k[5:]: v for k, v in result.counts.items() if k.startswith("case_")},
        "flags": {k[5:]: v for k, v in result.counts.items() if k.startswith("flag_")},
        "stale_command_ticks": result.counts.get("stale_command_ticks", 0),
        "state_gap_ticks": result.counts.get("state_gap_ticks", 0),
        "servo_saturated_ticks": {
            "unlimited": result.counts.get("servo_saturated_ticks_unlimited", 0),
            "limited": result.counts.get("servo_saturated_ticks_limited", 0),
        },
        "warnings": list(result.warnings),
        "per_wheel": per_wheel,
    }
