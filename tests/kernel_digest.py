"""Digests of what the kernel computes, for comparing the compiled and pure-Python kernels.

Run as ``python tests/kernel_digest.py OUT.json SCRATCH_DIR`` under the kernel to digest
(``WMR_LIMIT_PURE_PYTHON=1`` or not): it writes a JSON object of SHA-256 digests, every
value bit for bit but the timings (``limiter_us``), of

* the sample logs replayed into run folders (trace.csv, commands.csv, commands.mcap's
  command messages and its ``/wmr/limiter`` diagnostics without the timing, stats.json), in
  both state sources and both pilot modes;
* seeded random paths (steps, spikes and reversals, to make most ticks infeasible) through
  ``run_ticks`` with every method, measured states for ``log`` mode, piloted and not.

The kernel it ran under is in the output as ``"kernel"``.
"""

from __future__ import annotations

import csv
import hashlib
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
from mcap.reader import make_reader

import wmr_limit
from wmr_limit.batch import LogRequest, replay_to_folder
from wmr_limit.methods import METHODS
from wmr_limit.pilot import PilotMode
from wmr_limit.replay import MeasuredStates, ReplayOptions, StateSource, TickRecord, run_ticks
from wmr_limit.robot import paper_robot

ROOT = Path(__file__).resolve().parents[1]
ROBOT = paper_robot()
SAMPLES = [
    ("fig9.mcap", StateSource.SIM, PilotMode.TRACK),
    ("fig9.mcap", StateSource.LOG, PilotMode.TRACK),
    ("fig9.mcap", StateSource.SIM, PilotMode.NONE),
    ("fig9_ros2.mcap", StateSource.SIM, PilotMode.TRACK),
    ("fig9.csv", StateSource.LOG, PilotMode.NONE),
]
SEEDS = (1, 2, 3)
TICKS = 600


def sha(data: bytes | str) -> str:
    return hashlib.sha256(data.encode() if isinstance(data, str) else data).hexdigest()


def folder_digest(folder: Path) -> dict[str, str]:
    with (folder / "trace.csv").open(encoding="utf-8", newline="") as handle:
        rows = list(csv.reader(handle))
    keep = [i for i, name in enumerate(rows[0]) if name != "limiter_us"]
    digest = {"trace.csv": sha("\n".join(",".join(row[i] for i in keep) for row in rows))}
    digest["commands.csv"] = sha((folder / "commands.csv").read_bytes())
    commands, diagnostics = hashlib.sha256(), hashlib.sha256()
    with (folder / "commands.mcap").open("rb") as handle:
        for _, channel, message in make_reader(handle).iter_messages():
            if channel.topic == "/wmr/limiter":
                fields = json.loads(message.data)
                fields.pop("limiter_us", None)
                diagnostics.update(json.dumps(fields, sort_keys=True).encode())
            else:
                commands.update(f"{channel.topic} {message.log_time} ".encode() + message.data)
    digest["commands.mcap commands"] = commands.hexdigest()
    digest["commands.mcap diagnostics"] = diagnostics.hexdigest()
    stats = json.loads((folder / "stats.json").read_text(encoding="utf-8"))
    stats.pop("limiter_us", None)
    digest["stats.json"] = sha(json.dumps(stats, sort_keys=True))
    return digest


def random_path(seed: int) -> tuple[np.ndarray, MeasuredStates]:
    """Desired commands (ticks, 3) and measured wheel states: smooth stretches, steps,
    spikes and reversals."""
    rng = np.random.default_rng(seed)
    knots = rng.uniform([-1.2, -1.2, -2.5], [1.2, 1.2, 2.5], size=(TICKS // 40 + 2, 3))
    base = np.repeat(knots, 40, axis=0)[:TICKS]
    smooth = np.cumsum(rng.normal(0.0, 0.03, size=(TICKS, 3)), axis=0)
    spikes = (rng.random((TICKS, 1)) < 0.03) * rng.normal(0.0, 1.5, size=(TICKS, 3))
    desired = base + smooth + spikes
    desired[rng.random(TICKS) < 0.02] = 0.0  # stops
    steer = np.cumsum(rng.normal(0.0, 0.02, size=(TICKS, 4)), axis=0)
    drive = rng.normal(0.0, 5.0, size=(TICKS, 4))
    return desired, MeasuredStates(steer, drive, gap_ticks=0)


def record_digest(record: TickRecord) -> str:
    digest = hashlib.sha256()
    for name, value in sorted(vars_of(record).items()):
        if name == "limiter_us":
            continue
        if isinstance(value, np.ndarray):
            digest.update(f"{name} {value.dtype} {value.shape} ".encode() + value.tobytes())
        else:
            digest.update(f"{name} {value!r} ".encode())
    return digest.hexdigest()


def vars_of(record: TickRecord) -> dict[str, Any]:
    return {name: getattr(record, name) for name in record.__dataclass_fields__}


def main(out: Path, scratch: Path) -> None:
    digests: dict[str, Any] = {"kernel": wmr_limit.kernel_status().describe()}
    for name, state, pilot in SAMPLES:
        folder = scratch / f"{name}-{state.value}-{pilot.value}.wmr"
        options = ReplayOptions(state_source=state, pilot=pilot)
        replay_to_folder(LogRequest(ROOT / "sample_logs" / name, ROBOT, options), folder)
        digests[f"{name} {state.value} {pilot.value}"] = folder_digest(folder)
    for seed in SEEDS:
        desired, states = random_path(seed)
        for method in METHODS:
            for pilot in PilotMode:
                for log_states in (None, states):
                    options = ReplayOptions(method=method, pilot=pilot)
                    record = run_ticks(ROBOT, options, desired, states.initial(), log_states)
                    source = "sim" if log_states is None else "log"
                    key = f"random {seed} {method} {pilot.value} {source}"
                    digests[key] = record_digest(record)
    out.write_text(json.dumps(digests, indent=1, sort_keys=True) + "\n", encoding="utf-8")


if __name__ == "__main__":
    main(Path(sys.argv[1]), Path(sys.argv[2]))
