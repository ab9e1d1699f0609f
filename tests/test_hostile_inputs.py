"""Bounded work on hostile input (issue 11, rows 10-13 and 15): non-regular files, zero-filled
MCAP regions, absurd robot files and tick counts, robot files in the wrong encoding.

The cases that hung or exhausted memory before run in a subprocess with a time limit (and a
memory limit), so that a regression fails here instead of stalling the suite.
"""

from __future__ import annotations

import math
import os
import random
import resource
import struct
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from wmr_limit import robot as robot_module
from wmr_limit.errors import ConfigError
from wmr_limit.io.detect import open_log
from wmr_limit.robot import Limits, Robot, Wheel, paper_robot
from wmr_limit_cli.app import app

ROOT = Path(__file__).resolve().parents[1]
SAMPLES = ROOT / "sample_logs"
MCAP_MAGIC = b"\x89MCAP0\r\n"


def cli(*args: str | Path):  # type: ignore[no-untyped-def]
    return CliRunner().invoke(app, [str(a) for a in args], catch_exceptions=False)


def error_line(stderr: str) -> str:
    lines = [line for line in stderr.splitlines() if line.strip()]
    assert len(lines) == 1, stderr
    assert lines[0].startswith("wmr-limit: error: "), stderr
    return lines[0]


def bounded(
    args: list[str | Path], *, seconds: float = 60, memory: int | None = None
) -> subprocess.CompletedProcess[str]:
    """``wmr-limit ARGS`` in a subprocess that must end within ``seconds`` (and, with
    ``memory``, within that many bytes of address space)."""

    def limit() -> None:
        if memory is not None:
            resource.setrlimit(resource.RLIMIT_AS, (memory, memory))

    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    command = [sys.executable, "-m", "wmr_limit_cli.app", *map(str, args)]
    try:
        return subprocess.run(
            command,
            capture_output=True,
            text=True,
            timeout=seconds,
            env=env,
            preexec_fn=limit,
            check=False,
        )
    except subprocess.TimeoutExpired:
        pytest.fail(f"wmr-limit {' '.join(map(str, args))} ran for more than {seconds} s")


# -- row 10: non-regular files ------------------------------------------------------------------


def test_a_fifo_as_the_log_or_robot_file_is_refused(tmp_path: Path) -> None:
    """Row 10: a FIFO as the log hung for ever (opening it waits for a writer)."""
    fifo = tmp_path / "drive.csv"
    os.mkfifo(fifo)
    for args in (
        ["info", fifo],
        ["stats", fifo],
        ["replay", fifo, "--out", tmp_path / "out"],
        ["plot", fifo, "-o", tmp_path / "x.png"],
        ["robot", "--robot", fifo],
    ):
        done = bounded(args, seconds=30)
        assert done.returncode == 2, (args, done.stderr)
        line = error_line(done.stderr)
        assert str(fifo) in line and "FIFO" in line and "regular file" in line, line
    assert not (tmp_path / "out").exists()


def test_a_character_device_as_the_log_or_robot_file_is_refused(tmp_path: Path) -> None:
    """/dev/zero never ends: as a robot file it was read until memory ran out."""
    for args in (["info", "/dev/zero"], ["robot", "--robot", "/dev/zero"]):
        done = bounded(args, seconds=30, memory=2 << 30)
        assert done.returncode == 2, (args, done.stderr)
        line = error_line(done.stderr)
        assert "character device" in line and "regular file" in line, line


def test_open_log_refuses_a_fifo_at_once(tmp_path: Path) -> None:
    """The library call itself, in a subprocess: opening a FIFO would block this one."""
    fifo = tmp_path / "drive.mcap"
    os.mkfifo(fifo)
    script = (
        "import sys\n"
        "from wmr_limit import paper_robot\n"
        "from wmr_limit.errors import LogReadError\n"
        "from wmr_limit.io.detect import open_log\n"
        "try:\n"
        "    open_log(sys.argv[1], paper_robot())\n"
        "except LogReadError as err:\n"
        "    print(err)\n"
    )
    try:
        done = subprocess.run(
            [sys.executable, "-c", script, str(fifo)],
            capture_output=True,
            text=True,
            timeout=30,
            check=False,
        )
    except subprocess.TimeoutExpired:
        pytest.fail("open_log waited on the FIFO")
    assert "FIFO" in done.stdout and "regular file" in done.stdout, (done.stdout, done.stderr)


# -- row 11: zero-filled and garbage MCAP regions -------------------------------------------------


def mcap_head() -> bytes:
    """The MCAP magic and a Header record (empty profile and library)."""
    body = struct.pack("<I", 0) + struct.pack("<I", 0)
    return MCAP_MAGIC + struct.pack("<BQ", 0x01, len(body)) + body


@pytest.mark.slow
def test_a_gigabyte_of_zeros_after_the_header_is_rejected_in_seconds(tmp_path: Path) -> None:
    """Row 11: a sparse 1 GB file (magic, header, zeros) took 275 s to replay, over 300 s
    for info.  (The file is sparse: it takes no disk.)"""
    big = tmp_path / "zeros.mcap"
    with big.open("wb") as handle:
        handle.write(mcap_head())
        handle.truncate(1 << 30)
    for args in (["info", big], ["replay", big, "--out", tmp_path / "out"], ["stats", big]):
        done = bounded(args, seconds=60)
        assert done.returncode == 2, (args, done.stderr)
        line = error_line(done.stderr)
        assert "zero" in done.stderr or "no command" in line, done.stderr
    assert not (tmp_path / "out").exists()


def data_end_offset(data: bytes) -> int:
    offset = len(MCAP_MAGIC)
    while True:
        opcode, length = struct.unpack_from("<BQ", data, offset)
        if opcode == 0x0F:
            return offset
        offset += 9 + length


def test_zeros_or_garbage_after_valid_data_keep_what_came_before(tmp_path: Path) -> None:
    """The valid part is read; the scan stops at the first record no MCAP file has,
    with a warning that says where (not one 9-byte step at a time to the end)."""
    data = (SAMPLES / "fig9.mcap").read_bytes()
    footer_free = data[: data_end_offset(data)]  # the records before the data-end record
    rng = random.Random(11)
    garbage = bytes(rng.randrange(256) for _ in range(1 << 16))
    for name, tail in (("zeros", bytes(1 << 20)), ("garbage", garbage)):
        path = tmp_path / f"{name}.mcap"
        path.write_bytes(footer_free + tail)
        with open_log(path, paper_robot()) as reader:
            commands = sum(1 for s in reader.samples() if type(s).__name__ == "CommandSample")
            warnings = list(reader.warnings)
        assert commands > 500, (name, commands)
        assert any("the rest is lost" in w for w in warnings), warnings


def test_zero_records_inside_a_chunk_end_the_chunk() -> None:
    """A zero-filled stretch inside decompressed chunk data is a corrupt tail, not millions
    of empty records."""
    from wmr_limit.io import _mcap_scan

    spans = _mcap_scan._chunk_spans(bytes(1 << 20))
    assert len(spans) == 1 and spans[0][0] < 0, spans[:3]


# -- row 12: absurd robot files -------------------------------------------------------------------


def big_robot_toml(wheels: int) -> str:
    rows = [
        "period = 0.05\n[limits]\nsteer_rate = 1.0\nsteer_accel = 10.0\n",
        *(
            f'[[wheels]]\nname = "w{i}"\nposition = [{i * 0.001:.3f}, 0.0]\nradius = 0.1\n'
            for i in range(wheels)
        ),
    ]
    return "".join(rows)


@pytest.mark.slow
def test_a_robot_file_with_500k_wheels_is_refused_quickly(tmp_path: Path) -> None:
    """Row 12: 500k wheels (36 MB) hung in the pairwise position check (20k: 21 s)."""
    robot = tmp_path / "robot.toml"
    robot.write_text(big_robot_toml(500_000))
    done = bounded(["robot", "--robot", robot], seconds=60)
    assert done.returncode == 2, done.stderr
    line = error_line(done.stderr)
    assert str(robot) in line, line
    assert str(robot_module.MAX_WHEELS) in line or "MB" in line or "kB" in line, line


def wheels_at(points: list[tuple[float, float]]) -> tuple[Wheel, ...]:
    limits = Limits(1.0, 10.0)
    return tuple(
        Wheel(f"w{i}", point, 0.1, f"w{i}_s", f"w{i}_d", limits) for i, point in enumerate(points)
    )


def test_robot_validation_refuses_too_many_wheels_with_the_limit() -> None:
    MAX_WHEELS = robot_module.MAX_WHEELS
    points = [(i * 1e-3, 0.0) for i in range(MAX_WHEELS + 1)]
    with pytest.raises(ConfigError, match=rf"at most {MAX_WHEELS}") as caught:
        Robot("many", 0.05, wheels_at(points))
    assert caught.value.key == "wheels"
    Robot("most", 0.05, wheels_at(points[:MAX_WHEELS]))  # the limit itself is fine


def test_coincident_wheels_are_found_among_many() -> None:
    """The distinct-position check, now sorted instead of pairwise, still finds every
    pair closer than 1 micrometre (an independent pairwise oracle decides)."""
    rng = random.Random(12)
    for trial in range(200):
        n = rng.randrange(2, 40)
        points = [(rng.uniform(-1, 1), rng.uniform(-1, 1)) for _ in range(n)]
        if trial % 2:
            a, b = rng.sample(range(n), 2)
            dx, dy = rng.uniform(-7e-7, 7e-7), rng.uniform(-7e-7, 7e-7)
            points[b] = (points[a][0] + dx, points[a][1] + dy)
        if trial % 5 == 0:  # near misses across a grid line
            points[0] = (0.5e-6 * 2 - 1e-12, 0.0)
            points[1] = (0.5e-6 * 2 + 9e-7 - 1e-12, 0.0)
        close = any(
            ((p[0] - q[0]) ** 2 + (p[1] - q[1]) ** 2) ** 0.5 < 1e-6
            for i, p in enumerate(points)
            for q in points[i + 1 :]
        )
        if close:
            with pytest.raises(ConfigError, match="same position"):
                Robot("r", 0.05, wheels_at(points))
        else:
            Robot("r", 0.05, wheels_at(points))


# -- row 13: an absurd tick count --------------------------------------------------------------


def test_an_absurd_tick_count_is_refused_up_front(tmp_path: Path) -> None:
    """Row 13: `--period 1e-6` on the 29 s sample (29 M ticks) ended in a MemoryError after
    5.7 GB (the OOM killer without a cap).  Refused before any work, with the figure and the
    fix; here under a 4 GB address-space limit, so the machine's size does not matter."""
    done = bounded(
        ["replay", SAMPLES / "fig9.csv", "--period", "1e-6", "--out", tmp_path / "out"],
        seconds=60,
        memory=4 << 30,
    )
    assert done.returncode == 2, done.stderr
    line = error_line(done.stderr)
    ticks = math.floor(28.95 / 1e-6 + 1e-9) + 1  # the sample's commands span 0 to 28.95 s
    assert f"{ticks} ticks" in line, line
    assert "GB" in line and "--period" in line, line
    assert not (tmp_path / "out").exists()


def test_the_memory_estimate_scales_with_ticks_and_wheels(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    import numpy as np

    from wmr_limit import replay
    from wmr_limit.errors import LogReadError

    times = np.array([0.0, 100.0])
    grid = replay.tick_grid(times, 0.01, "x.csv", wheels=4, memory=1 << 30)
    assert grid.times.size == 10_001
    with pytest.raises(LogReadError, match=r"period") as caught:
        replay.tick_grid(times, 0.01, "x.csv", wheels=4, memory=1 << 20)
    assert "10001 ticks" in str(caught.value)
    need_4 = replay.replay_memory(10_001, 4)
    assert replay.replay_memory(10_001, 8) > need_4 > 0
    assert replay.replay_memory(20_002, 4) == pytest.approx(2 * need_4, rel=0.01)


# -- row 15: robot TOML encodings --------------------------------------------------------------


def test_robot_file_with_a_bom_or_another_encoding_says_what_to_do(tmp_path: Path) -> None:
    """Row 15 (TOML): a UTF-8 BOM, Latin-1 and UTF-16 robot files."""
    text = cli("robot").stdout
    cases = {
        "bom.toml": (b"\xef\xbb\xbf" + text.encode(), "BOM"),
        "latin1.toml": (text.replace("paper-4ws", "plateforme-\xe9").encode("latin-1"), "0xe9"),
        "utf16.toml": (text.encode("utf-16"), "UTF-16"),
    }
    for name, (data, named) in cases.items():
        robot = tmp_path / name
        robot.write_bytes(data)
        result = cli("robot", "--robot", robot)
        assert result.exit_code == 2, (name, result.output)
        line = error_line(result.stderr)
        assert str(robot) in line and named in line, line
        assert "save" in line and "UTF-8" in line, line
