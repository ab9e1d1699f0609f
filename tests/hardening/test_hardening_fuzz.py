"""Seeded fuzzing of the readers: mutated MCAP and CSV bytes into open_log, samples(), info().

Only :class:`~wmr_limit.errors.WmrLimitError` may escape (in practice LogReadError), its
message is one line, and whatever a reader yields keeps the readers' promise (finite values
within the bounds of :mod:`wmr_limit.io.base`, NaN only for a wheel without a value).  A
share of the cases also goes through ``wmr-limit stats``, for the CLI's contract.
``benchmarks/fuzz_atheris.py`` runs the same target for as long as one likes.
"""

from __future__ import annotations

import json
import math
import random
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import pytest
from hardening_corpus import (
    ROBOT,
    SAMPLES,
    check_error,
    documented_counts,
    invoke,
    sha256,
    short_log,
)

from wmr_limit.errors import WmrLimitError
from wmr_limit.io import writers
from wmr_limit.io.base import MAX_ABS_SPEED, MAX_ABS_STEER, CommandSample, WheelSample
from wmr_limit.io.detect import open_log

#: Mutated inputs fed to the readers (docs/reliability.md quotes this number).
FUZZ_CASES = 300
#: Of those, every CLI_EVERY-th also goes through ``wmr-limit stats``.
CLI_EVERY = 6


def seeds(folder: Path) -> dict[str, bytes]:
    """The sample logs, and short logs in every writer encoding (small chunks, compressed)."""
    commands, states = short_log(2.0)
    made: dict[str, tuple[Callable[..., None], dict[str, Any]]] = {
        "zstd.mcap": (writers.write_log_mcap_json, {"compression": "zstd", "chunk_size": 1024}),
        "lz4.mcap": (writers.write_log_mcap_ros2, {"compression": "lz4", "chunk_size": 1024}),
        "stamped.mcap": (writers.write_log_mcap_ros2, {"stamped": True, "chunk_size": 1024}),
    }
    out = {name: (SAMPLES / name).read_bytes() for name in ("fig9.mcap", "fig9_ros2.mcap")}
    out["fig9.csv"] = (SAMPLES / "fig9.csv").read_bytes()
    for name, (write, options) in made.items():
        path = folder / name
        write(path, ROBOT, commands, states, **options)
        out[name] = path.read_bytes()
    short = folder / "short.csv"
    writers.write_log_csv(short, ROBOT, commands, states)
    out["short.csv"] = short.read_bytes()
    return out


def mutate(data: bytes, rng: random.Random) -> bytes:
    """1-6 random edits: byte flips, insertions, deletions, a truncation, a copied block."""
    out = bytearray(data)
    for _ in range(rng.randint(1, 6)):
        if not out:
            break
        at = rng.randrange(len(out))
        op = rng.random()
        if op < 0.45:
            out[at] ^= 1 << rng.randrange(8) if rng.random() < 0.5 else rng.randrange(1, 256)
        elif op < 0.65:
            out[at:at] = rng.randbytes(rng.randint(1, 16))
        elif op < 0.8:
            del out[at : at + rng.randint(1, 64)]
        elif op < 0.9:
            del out[at:]
        else:
            # A block of the file copied elsewhere: plausible records in the wrong place.
            start = rng.randrange(len(out))
            out[at:at] = out[start : start + rng.randint(8, 256)]
    return bytes(out)


def check_samples(samples: Sequence[object]) -> None:
    for sample in samples:
        if isinstance(sample, CommandSample):
            values = sample[1:]
            assert all(math.isfinite(v) and abs(v) <= MAX_ABS_SPEED for v in values), sample
        else:
            assert isinstance(sample, WheelSample), sample
            assert all(math.isnan(v) or abs(v) <= MAX_ABS_STEER for v in sample.steer), sample
            assert all(math.isnan(v) or abs(v) <= MAX_ABS_SPEED for v in sample.drive), sample
        assert math.isfinite(sample.t), sample


def read_everything(path: Path, rng: random.Random) -> str:
    """open_log + samples() + info(); returns how it ended ('ok' or 'error')."""
    strict = rng.random() < 0.2
    validate_crc = rng.random() < 0.5
    try:
        with open_log(path, ROBOT, strict=strict, validate_crc=validate_crc) as reader:
            samples = list(reader.samples())
            check_samples(samples)
            assert all("\n" not in w for w in reader.warnings), reader.warnings
            info = reader.info()
            assert all(t.count >= 0 for t in info.topics)
            assert all("\n" not in note for note in info.notes), info.notes
    except WmrLimitError as err:
        assert "\n" not in str(err), str(err)
        return "error"
    return "ok"


def test_fuzzed_logs_only_raise_log_errors(tmp_path: Path) -> None:
    inputs = seeds(tmp_path)
    names = sorted(inputs)
    ended = {"ok": 0, "error": 0}
    for case in range(FUZZ_CASES):
        rng = random.Random(f"wmr-limit-fuzz-{case}")
        name = names[case % len(names)]
        path = tmp_path / f"fuzz_{case}{Path(name).suffix}"
        path.write_bytes(mutate(inputs[name], rng))
        before = sha256(path)
        ended[read_everything(path, rng)] += 1
        if case % CLI_EVERY == 0:
            run = invoke("stats", path, "--json")
            if run.exit_code == 2:
                check_error(run, path)
            else:
                # Sim mode: the limited set values keep the limits, so the default gate
                # (no limited violations) holds on whatever the damaged log still says.
                assert run.exit_code == 0, run
                assert run.stderr.strip() == "", run
                (stats,) = json.loads(run.stdout).values()
                assert all("\n" not in w for w in stats["warnings"])
        assert sha256(path) == before
        path.unlink()
    # Both outcomes occur (the mutations neither always break nor never touch the logs), and
    # they are the ones docs/reliability.md gives (the cases are seeded).
    assert ended["ok"] > FUZZ_CASES // 10 and ended["error"] > FUZZ_CASES // 10, ended
    assert documented_counts()["fuzz"] == (FUZZ_CASES, ended["error"], ended["ok"]), ended


@pytest.mark.parametrize("name", ["fig9.mcap", "fig9_ros2.mcap", "fig9.csv"])
def test_unmutated_seeds_read_cleanly(name: str) -> None:
    with open_log(SAMPLES / name, ROBOT, strict=True, validate_crc=True) as reader:
        samples = list(reader.samples())
    check_samples(samples)
    assert reader.warnings == []
    assert len(samples) == 2 * 580
