from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from wmr_limit.limits import angle_distance_to_window, predict_steering, steering_window

RATE = math.pi / 2
ACCEL = 10 * math.pi / 2
T = 0.05


def test_window_at_rest_is_symmetric_acceleration_step() -> None:
    w = steering_window(0.3, 0.0, period=T, max_rate=RATE, max_accel=ACCEL)
    assert w.lo == pytest.approx(0.3 - ACCEL * T * T)
    assert w.hi == pytest.approx(0.3 + ACCEL * T * T)
    assert w.rate_hi == pytest.approx(ACCEL * T)


def test_corrected_window_at_full_rate_can_slow_down() -> None:
    w = steering_window(0.0, RATE, period=T, max_rate=RATE, max_accel=ACCEL)
    assert w.rate_hi == pytest.approx(RATE)
    assert w.rate_lo == pytest.approx(RATE - ACCEL * T)
    assert w.width == pytest.approx(ACCEL * T * T)


def test_literal_paper_eq12_freezes_a_wheel_at_full_rate() -> None:
    w = steering_window(0.0, RATE, period=T, max_rate=RATE, max_accel=ACCEL, model="paper")
    assert w.width == pytest.approx(0.0, abs=1e-15)
    assert w.rate_lo == pytest.approx(RATE)


def test_over_speed_brakes_as_hard_as_possible() -> None:
    w = steering_window(0.0, 3 * RATE, period=T, max_rate=RATE, max_accel=ACCEL)
    assert w.rate_lo == w.rate_hi == pytest.approx(3 * RATE - ACCEL * T)


def test_eq9_10_prediction() -> None:
    angle, rate = predict_steering(0.2, 0.05, 0.05)
    assert angle == pytest.approx(0.25)
    assert rate == pytest.approx(1.0)


@given(st.floats(-3, 3), st.floats(-RATE, RATE), st.floats(0.1, 5), st.floats(0.5, 50))
def test_every_angle_in_the_window_keeps_both_limits(angle, rate, rmax, accel) -> None:  # type: ignore[no-untyped-def]
    rate = max(-rmax, min(rmax, rate))
    w = steering_window(angle, rate, period=T, max_rate=rmax, max_accel=accel)
    for target in (w.lo, w.hi, 0.5 * (w.lo + w.hi)):
        next_rate = (target - angle) / T
        assert abs(next_rate) <= rmax + 1e-9
        assert abs(next_rate - rate) <= accel * T + 1e-9


def test_angle_distance_to_window_is_modulo_pi() -> None:
    w = steering_window(0.0, 0.0, period=T, max_rate=RATE, max_accel=ACCEL)
    assert angle_distance_to_window(math.pi, w) == 0.0
    assert angle_distance_to_window(0.5, w) == pytest.approx(0.5 - w.hi)
    assert angle_distance_to_window(-0.5 + math.pi, w) == pytest.approx(0.5 - w.hi)
