"""Damaged data logs: whatever the damage, the reader ends in a LogReadError or yields
finite values within the bounds, and never hangs on it."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st
from iohelpers import ROBOT

from wmr_limit.errors import LogReadError
from wmr_limit.io import writers
from wmr_limit.io.base import MAX_ABS_SPEED, MAX_ABS_STEER, CommandSample
from wmr_limit.io.detect import open_log
from wmr_limit.samples import fig9_log

_COMMANDS, _STATES = fig9_log(ROBOT)
_COMMANDS, _STATES = _COMMANDS[:60], _STATES[:60]


def _log(tmp: Path, layout: str) -> bytes:
    path = tmp / f"clean_{layout.strip('[]')}.wpilog"
    if not path.exists():
        writers.write_log_wpilog(path, ROBOT, _COMMANDS, _STATES, layout=layout)  # type: ignore[arg-type]
    return path.read_bytes()


edits = st.lists(
    st.tuples(
        st.sampled_from(["flip", "insert", "delete", "cut"]), st.floats(0, 1), st.integers(0, 255)
    ),
    min_size=1,
    max_size=6,
)


@given(layout=st.sampled_from(["struct", "double[]"]), changes=edits, strict=st.booleans())
def test_damaged_logs_fail_cleanly(
    tmp_path_factory: pytest.TempPathFactory,
    layout: str,
    changes: list[tuple[str, float, int]],
    strict: bool,
) -> None:
    tmp = tmp_path_factory.getbasetemp()
    data = bytearray(_log(tmp, layout))
    for kind, where, value in changes:
        at = min(int(where * len(data)), max(len(data) - 1, 0))
        if kind == "flip" and data:
            data[at] ^= 1 << (value % 8)
        elif kind == "insert":
            data[at:at] = bytes([value]) * (1 + value % 9)
        elif kind == "delete":
            del data[at : at + 1 + value % 17]
        else:
            del data[at:]
    path = tmp / "damaged.wpilog"
    path.write_bytes(bytes(data))
    try:
        with open_log(path, ROBOT, strict=strict) as log:
            for sample in log.samples():
                if isinstance(sample, CommandSample):
                    values = sample[1:]
                    assert all(math.isfinite(v) and abs(v) <= MAX_ABS_SPEED for v in values)
                else:
                    assert all(math.isfinite(v) and abs(v) <= MAX_ABS_STEER for v in sample.steer)
                    assert all(math.isfinite(v) and abs(v) <= MAX_ABS_SPEED for v in sample.drive)
            log.info()
    except LogReadError as err:
        assert "\n" not in str(err)
