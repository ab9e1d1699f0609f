"""The compiled kernel and the pure-Python one: chosen as documented, the same bits.

CI runs the suite with the compiled kernel (``WMR_LIMIT_EXPECT_COMPILED=1``: a build that
silently fell back to pure Python fails here) and the subset again with
``WMR_LIMIT_PURE_PYTHON=1``.  The cross-check below runs both kernels in subprocesses
whichever one this process has.
"""

from __future__ import annotations

import ast
import copy
import importlib
import importlib.machinery
import json
import os
import pickle
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import wmr_limit
from wmr_limit import kernel
from wmr_limit.kinematics import Twist, WheelGeometry
from wmr_limit.limiter import Limiter, LimiterOptions, WheelState, limit_command
from wmr_limit.pilot import Odometer, PilotLaw, Pose
from wmr_limit.region import BorderPair, SearchWheel
from wmr_limit.robot import PilotGains, paper_robot
from wmr_limit.servo import Servo, ServoConfig, ServoKind

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "src" / "wmr_limit"
ROBOT = paper_robot()
EXPECT_COMPILED = os.environ.get("WMR_LIMIT_EXPECT_COMPILED") == "1"
PURE_REQUESTED = os.environ.get(kernel.PURE_PYTHON_VARIABLE) == "1"
BUILT = (PACKAGE / "_kernel_build.json").exists()
needs_build = pytest.mark.skipif(
    not BUILT and not EXPECT_COMPILED, reason="the compiled kernel is not built here"
)


def _module_file(name: str) -> str:
    return str(importlib.import_module(f"wmr_limit.{name}").__file__)


def _env(**changes: str | None) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("WMR_LIMIT_")}
    env.update({k: v for k, v in changes.items() if v is not None})
    return env


# -- which kernel runs ------------------------------------------------------------------------


def test_setup_py_compiles_the_modules_the_package_names() -> None:
    tree = ast.parse((ROOT / "setup.py").read_text(encoding="utf-8"))
    assigned = {
        node.targets[0].id: ast.literal_eval(node.value)
        for node in tree.body
        if isinstance(node, ast.Assign)
        and isinstance(node.targets[0], ast.Name)
        and node.targets[0].id == "KERNEL_MODULES"
    }
    assert assigned == {"KERNEL_MODULES": kernel.KERNEL_MODULES}


def test_the_kernel_running_is_the_one_its_status_reports() -> None:
    status = wmr_limit.kernel_status()
    files = [_module_file(name) for name in kernel.KERNEL_MODULES]
    if status.compiled:
        assert all(not f.endswith(".py") for f in files), files
        assert status.describe() == "compiled kernel (mypyc)"
    else:
        assert all(f.endswith(".py") for f in files), files
        assert status.reason
    if EXPECT_COMPILED:
        assert status.compiled, f"CI expects the compiled kernel; runs {status.describe()}"
    if PURE_REQUESTED:
        assert not status.compiled
        assert status.requested
        assert status.reason == "WMR_LIMIT_PURE_PYTHON=1"


def _copy_package(tmp_path: Path) -> Path:
    """The package (with whatever kernel is built beside it) in a folder of its own."""
    target = tmp_path / "site"
    shutil.copytree(PACKAGE, target / "wmr_limit", ignore=shutil.ignore_patterns("__pycache__"))
    return target


def _import_in(site: Path, env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    code = (
        "import json, wmr_limit_cli, wmr_limit, wmr_limit.limiter as m, wmr_limit.ticks as t;"
        "s = wmr_limit.kernel_status();"
        "print(json.dumps([s.compiled, s.reason, m.__file__, t.__file__]))"
    )
    env = dict(env, PYTHONPATH=os.pathsep.join([str(site), str(ROOT / "cli")]))
    return subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120
    )


@needs_build
def test_an_edited_kernel_source_runs_as_python_with_one_warning_line(tmp_path: Path) -> None:
    site = _copy_package(tmp_path)
    limiter = site / "wmr_limit" / "limiter.py"
    limiter.write_text(limiter.read_text(encoding="utf-8") + "\n# edited\n", encoding="utf-8")
    done = _import_in(site, _env())
    assert done.returncode == 0, done.stderr
    compiled, reason, limiter_file, ticks_file = json.loads(done.stdout)
    assert not compiled
    assert reason == "older than its source (limiter.py changed since it was built)"
    assert limiter_file.endswith("limiter.py") and ticks_file.endswith("ticks.py")
    lines = done.stderr.splitlines()
    assert len(lines) == 1, done.stderr
    assert lines[0].startswith("wmr-limit: warning: wmr-limit runs its pure-Python kernel")
    assert "rebuild it: pip install -e ." in lines[0]


def test_without_a_built_kernel_the_source_runs_with_one_warning_line(tmp_path: Path) -> None:
    site = _copy_package(tmp_path)
    for path in (site / "wmr_limit").iterdir():
        if path.name == "_kernel_build.json" or any(
            path.name.endswith(suffix) for suffix in importlib.machinery.EXTENSION_SUFFIXES
        ):
            path.unlink()
    done = _import_in(site, _env())
    assert done.returncode == 0, done.stderr
    compiled, reason, limiter_file, _ = json.loads(done.stdout)
    assert (compiled, limiter_file.endswith("limiter.py")) == (False, True)
    assert reason == "not built: no mypyc or no C compiler at install time"
    assert done.stderr.count("\n") == 1
    assert "install with a C compiler (gcc) for it" in done.stderr


@needs_build
def test_the_variable_chooses_python_quietly_and_is_otherwise_compiled(tmp_path: Path) -> None:
    site = _copy_package(tmp_path)
    pure = _import_in(site, _env(WMR_LIMIT_PURE_PYTHON="1"))
    assert pure.returncode == 0, pure.stderr
    assert pure.stderr == ""
    compiled, reason, limiter_file, ticks_file = json.loads(pure.stdout)
    assert (compiled, reason) == (False, "WMR_LIMIT_PURE_PYTHON=1")
    assert limiter_file.endswith(".py") and ticks_file.endswith(".py")
    default = _import_in(site, _env())
    assert default.returncode == 0, default.stderr
    assert default.stderr == ""
    compiled, reason, limiter_file, _ = json.loads(default.stdout)
    assert (compiled, reason) == (True, "")
    assert not limiter_file.endswith(".py")


def test_an_unreadable_build_record_is_named(tmp_path: Path) -> None:
    (tmp_path / "_kernel_build.json").write_text("{not json", encoding="utf-8")
    reason = kernel._why_not_compiled(tmp_path)
    assert reason.startswith(f"its build record {tmp_path / '_kernel_build.json'} is unreadable")


# -- the same bits ----------------------------------------------------------------------------


@needs_build
def test_both_kernels_give_the_same_bits_on_the_samples_and_random_paths(tmp_path: Path) -> None:
    digests: dict[str, dict[str, Any]] = {}
    for label, env in (("compiled", _env()), ("pure", _env(WMR_LIMIT_PURE_PYTHON="1"))):
        out, scratch = tmp_path / f"{label}.json", tmp_path / label
        scratch.mkdir()
        done = subprocess.run(
            [sys.executable, str(ROOT / "tests" / "kernel_digest.py"), str(out), str(scratch)],
            env=env,
            capture_output=True,
            text=True,
            timeout=600,
        )
        assert done.returncode == 0, done.stderr
        digests[label] = json.loads(out.read_text(encoding="utf-8"))
    compiled, pure = digests["compiled"], digests["pure"]
    assert compiled.pop("kernel") == "compiled kernel (mypyc)"
    assert pure.pop("kernel") == "pure-Python kernel (WMR_LIMIT_PURE_PYTHON=1)"
    assert len(compiled) == 5 + 3 * 5 * 2 * 2  # samples; seeds x methods x pilot x source
    assert len({json.dumps(v, sort_keys=True) for v in compiled.values()}) == len(compiled)
    assert [k for k in compiled if compiled[k] != pure[k]] == []


def test_numpy_scalars_are_computed_as_python_floats() -> None:
    """float32 and int64 inputs give the bits of the same values as Python floats, and the
    output holds Python floats, on either kernel."""
    limiter = Limiter(ROBOT)
    state = WheelState((0.1, -0.2, 0.3, 0.0), (0.5, 0.0, -0.5, 0.0), (1.0, 2.0, 3.0, 4.0))
    desired = Twist(0.9, 0.3, -1.1)
    for dtype in (np.float32, np.float64, np.int64):
        command = np.array(desired, dtype=dtype)
        arrays = WheelState(
            np.array(state.steer, dtype=dtype),
            np.array(state.steer_rate, dtype=dtype),
            np.array(state.drive, dtype=dtype),
        )
        as_floats = WheelState(
            *(tuple(map(float, a)) for a in (arrays.steer, arrays.steer_rate, arrays.drive))
        )
        expected = limit_command(limiter, Twist(*map(float, command)), as_floats)
        got = limit_command(limiter, Twist(*command), arrays)
        assert got == expected, dtype
        assert all(type(v) is float for v in (*got.command, *got.steer_set, *got.drive_set))


# -- pickling, for --jobs and Dask --------------------------------------------------------------


def _kernel_objects() -> list[object]:
    limiter = Limiter(ROBOT, LimiterOptions(spin_margin=0.1))
    state = WheelState.at_rest(4, (0.1, 0.2, -0.3, 0.4))
    result = limiter.step(Twist(0.6, 0.4, 1.5), state)
    servo = Servo(ROBOT, ServoConfig(kind=ServoKind.LIMITED, delay_ticks=1))
    servo.step(result.steer_set, result.wheel_speed_set)
    servo.step(result.steer_set, result.wheel_speed_set)
    odometer = Odometer(ROBOT)
    odometer.advance(servo.steer, servo.speed)
    region = limiter.region(state)
    return [
        limiter,
        LimiterOptions(window_model="paper"),
        state,
        result,
        region,
        region.pieces[0] if region.pieces else region,
        region.circles[0],
        limiter.windows(state)[0],
        servo,
        ServoConfig(kind="ideal", steer_rate=2.0),
        odometer,
        WheelGeometry(ROBOT),
        PilotLaw(PilotGains(kx=3.0, ky=2.5, kyaw=1.5, max_correction=0.5)),
        BorderPair(0.0, 1.0, 0.5, 1.0, 0.0, -0.25),
        SearchWheel(0.5, -0.25, -0.1, 0.2, 0.99, -0.09, 0.98, 0.19, 0.0, 1.0, 0.5, 1.0, 0.0, 0.2),
    ]


def _same(a: object, b: object) -> None:
    assert type(a) is type(b)
    if isinstance(a, Limiter):
        assert isinstance(b, Limiter)
        assert (a.robot, a.options, a.previous) == (b.robot, b.options, b.previous)
    elif isinstance(a, Servo):
        assert isinstance(b, Servo)
        fields = ("steer", "steer_rate", "steer_accel", "speed", "saturated", "config")
        assert [getattr(a, f) for f in fields] == [getattr(b, f) for f in fields]
    elif isinstance(a, Odometer):
        assert isinstance(b, Odometer)
        assert a.pose == b.pose
    elif isinstance(a, WheelGeometry):
        assert isinstance(b, WheelGeometry)
        assert (a.offsets, a.length_scale) == (b.offsets, b.length_scale)
    elif isinstance(a, PilotLaw):
        assert isinstance(b, PilotLaw)
        pose, reference = Pose(0.1, -0.2, 0.3), Pose(0.5, 0.1, -0.2)
        assert a.gains == b.gains
        assert a.command(reference, Twist(1.0, 0.2, 0.1), pose) == b.command(
            reference, Twist(1.0, 0.2, 0.1), pose
        )
    else:
        assert a == b


@pytest.mark.parametrize("how", ["pickle", "copy", "deepcopy"])
def test_every_kernel_object_pickles_and_copies(how: str) -> None:
    rebuild = {
        "pickle": lambda o: pickle.loads(pickle.dumps(o)),
        "copy": copy.copy,
        "deepcopy": copy.deepcopy,
    }[how]
    for obj in _kernel_objects():
        _same(obj, rebuild(obj))


def test_a_pickled_limiter_and_servo_go_on_as_the_originals() -> None:
    limiter, servo = Limiter(ROBOT), Servo(ROBOT, ServoConfig(delay_ticks=1))
    state = servo.state
    for k in range(5):
        result = limiter.step(Twist(0.5, 0.2 * k, -0.8), state)
        state = servo.step(result.steer_set, result.wheel_speed_set)
    limiter_copy, servo_copy = pickle.loads(pickle.dumps((limiter, servo)))
    desired = Twist(-0.7, 0.9, 2.0)
    a = limiter.step(desired, state)
    b = limiter_copy.step(desired, state)
    assert a == b
    assert servo.step(a.steer_set, a.wheel_speed_set) == servo_copy.step(
        b.steer_set, b.wheel_speed_set
    )


def test_version_and_run_json_name_the_kernel(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from wmr_limit.batch import LogRequest, replay_to_folder
    from wmr_limit.replay import ReplayOptions
    from wmr_limit_cli.app import app

    described = wmr_limit.kernel_status().describe()
    result = CliRunner().invoke(app, ["--version"])
    assert result.exit_code == 0
    assert result.stdout == f"wmr-limit {wmr_limit.__version__}, {described}\n"
    request = LogRequest(ROOT / "sample_logs" / "fig9.csv", ROBOT, ReplayOptions())
    replay_to_folder(request, tmp_path / "run")
    run_json = json.loads((tmp_path / "run" / "run.json").read_text(encoding="utf-8"))
    assert run_json["kernel"] == described


@needs_build
def test_a_kernel_built_for_another_python_says_so(tmp_path: Path) -> None:
    site = _copy_package(tmp_path)
    for path in (site / "wmr_limit").iterdir():
        for suffix in importlib.machinery.EXTENSION_SUFFIXES:
            if path.name.endswith(suffix):
                path.rename(path.with_name(path.name[: -len(suffix)] + ".cpython-39-x86_64.so"))
                break
    done = _import_in(site, _env())
    assert done.returncode == 0, done.stderr
    compiled, reason, limiter_file, _ = json.loads(done.stdout)
    assert (compiled, limiter_file.endswith("limiter.py")) == (False, True)
    version = f"{sys.version_info.major}.{sys.version_info.minor}"
    assert reason == f"not built for this Python ({version}; built for another)"
