"""The one place that papers over differences between the supported Pythons (3.10 to 3.13)."""

from __future__ import annotations

import sys

import pytest

from wmr_limit._compat import tomllib


def test_tomllib_is_the_standard_one_from_3_11_and_tomli_before() -> None:
    assert tomllib.__name__ == ("tomllib" if sys.version_info >= (3, 11) else "tomli")


def test_tomllib_parses_and_raises_its_decode_error() -> None:
    assert tomllib.loads("period = 0.05\n[limits]\nsteer_rate = 1.5\n") == {
        "period": 0.05,
        "limits": {"steer_rate": 1.5},
    }
    with pytest.raises(tomllib.TOMLDecodeError):
        tomllib.loads("period = \n")
