"""Coverage-guided fuzzing of the log readers with atheris, for runs longer than the test suite.

The target is the one of ``tests/hardening/test_hardening_fuzz.py``: bytes into
``open_log`` + ``samples()`` + ``info()`` (and, with ``WMR_FUZZ_REPLAY=1``, the replay and its
statistics).  Any exception but a :class:`~wmr_limit.errors.WmrLimitError`, an error message
of more than one line, or a yielded value that breaks the readers' bounds is a finding.

    pip install atheris
    python benchmarks/fuzz_atheris.py -atheris_runs=200000      # seeds: the sample logs
    python benchmarks/fuzz_atheris.py CORPUS_DIR -max_total_time=3600

The first input byte picks the options (file suffix, strict, validate_crc); the rest is the
file.  Without a corpus folder the sample logs are the seeds (written to a temporary folder).
Without atheris installed the script says so and exits 0.
"""

from __future__ import annotations

import atexit
import math
import os
import shutil
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

try:
    import atheris
except ImportError:  # pragma: no cover - depends on the environment
    atheris = None

if atheris is not None:
    with atheris.instrument_imports():
        from wmr_limit.errors import WmrLimitError
        from wmr_limit.io.base import MAX_ABS_SPEED, MAX_ABS_STEER, CommandSample
        from wmr_limit.io.detect import open_log
        from wmr_limit.robot import paper_robot

_WORK = Path(tempfile.mkdtemp(prefix="wmr-fuzz-"))
atexit.register(shutil.rmtree, _WORK, ignore_errors=True)
_SUFFIXES = (".mcap", ".csv", ".bin", "")
_REPLAY = os.environ.get("WMR_FUZZ_REPLAY") == "1"


def _check_sample(sample: object) -> None:
    if isinstance(sample, CommandSample):
        values = sample[1:]
        if not all(math.isfinite(v) and abs(v) <= MAX_ABS_SPEED for v in values):
            raise AssertionError(f"command out of bounds: {sample}")
        return
    steer = sample.steer  # type: ignore[attr-defined]
    drive = sample.drive  # type: ignore[attr-defined]
    if not all(math.isnan(v) or abs(v) <= MAX_ABS_STEER for v in steer):
        raise AssertionError(f"steering angle out of bounds: {sample}")
    if not all(math.isnan(v) or abs(v) <= MAX_ABS_SPEED for v in drive):
        raise AssertionError(f"drive speed out of bounds: {sample}")


def fuzz_one_input(data: bytes) -> None:
    """The fuzz target (see the module docstring)."""
    if not data:
        return
    options, body = data[0], data[1:]
    path = _WORK / f"input{_SUFFIXES[options % len(_SUFFIXES)]}"
    path.write_bytes(body)
    robot = paper_robot()
    try:
        with open_log(
            path, robot, strict=bool(options & 4), validate_crc=bool(options & 8)
        ) as reader:
            samples = list(reader.samples())
            for sample in samples:
                _check_sample(sample)
            reader.info()
        if _REPLAY and samples:
            from wmr_limit.replay import replay
            from wmr_limit.stats import compute_stats

            compute_stats(replay(iter(samples), robot))
    except WmrLimitError as err:
        if "\n" in str(err):
            raise AssertionError(f"multi-line error message: {err!r}") from err


def _seed_corpus() -> str:
    folder = _WORK / "seeds"
    folder.mkdir()
    for index, name in enumerate(("fig9.mcap", "fig9_ros2.mcap", "fig9.csv")):
        suffix = 0 if name.endswith(".mcap") else 1
        data = (ROOT / "sample_logs" / name).read_bytes()
        (folder / f"seed{index}").write_bytes(bytes([suffix]) + data)
    return str(folder)


def main() -> int:
    if atheris is None:
        print("atheris is not installed (pip install atheris); nothing to do", file=sys.stderr)
        return 0
    argv = list(sys.argv)
    if not any(not a.startswith("-") for a in argv[1:]):
        argv.append(_seed_corpus())
    atheris.Setup(argv, fuzz_one_input)
    atheris.Fuzz()
    return 0


if __name__ == "__main__":
    sys.exit(main())
