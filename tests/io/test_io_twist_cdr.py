"""Our hand-written Twist CDR encoder gives mcap_ros2's bytes exactly."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st
from mcap_ros2._dynamic import serialize_dynamic

from wmr_limit.io import writers

values = st.floats(allow_nan=False, allow_infinity=False, width=64)


@pytest.mark.parametrize("stamped", [False, True])
# builtin_interfaces/Time.sec is an int32: stamps up to 2^31 s (2038) are representable.
@given(vx=values, vy=values, omega=values, stamp=st.integers(0, 2**31 * 10**9 - 1))
def test_twist_cdr_matches_mcap_ros2(
    stamped: bool, vx: float, vy: float, omega: float, stamp: int
) -> None:
    kind = writers.TWIST_STAMPED if stamped else writers.TWIST
    msgdef = writers.TWIST_STAMPED_MSGDEF if stamped else writers.TWIST_MSGDEF
    encode = serialize_dynamic(kind, msgdef)[kind]
    expected = encode(writers._twist_message(vx, vy, omega, stamp, stamped))
    assert writers._twist_cdr(vx, vy, omega, stamp, stamped) == expected
