"""The layering of docs/architecture.md, checked on the source: what may import what.

Every module of the library is placed in a layer; a module may import the library's
modules of its own layer and of the layers below, never above.  Third-party packages are
allowed per layer (the pure core: numpy and the standard library only; matplotlib only in
plotting).  No module imports another module's underscore names, except a package's own
private modules (``wmr_limit.io._cdr`` from inside ``wmr_limit.io``).

A new module fails :func:`test_every_module_has_a_layer` until it is given a place here and
in docs/architecture.md.
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SOURCE = ROOT / "src" / "wmr_limit"

# Layers, lowest first.  "io" holds every module of the wmr_limit.io package.
LAYERS: dict[str, tuple[str, ...]] = {
    "base": ("errors", "_compat", "_cores", "_csvtext", "_fields", "_jsontext", "kernel", "trace"),
    "core": ("robot", "kinematics", "limits", "region", "limiter", "servo", "methods", "pilot"),
    "io": ("io",),
    "engine": ("ticks", "_unlimited", "replay", "stats"),
    "outputs": ("report", "describe", "run", "samples"),
    "plotting": ("plotting",),
    "batch": ("batch", "urls", "fleet", "fleet_report"),
    "package": ("__init__",),
}
THIRD_PARTY: dict[str, set[str]] = {
    # tomllib: not stdlib on 3.10 (see _compat); zstandard: the diagnostics helper's frames
    # (_jsontext compresses them, run decompresses them; mcap's own dependency).
    "base": {"numpy", "tomli", "tomllib", "zstandard"},
    "core": {"numpy", "tomli"},
    "io": {"numpy", "mcap", "mcap_ros2", "rosbags", "tomli", "yaml", "zstandard", "lz4"},
    "engine": {"numpy"},
    "outputs": {"numpy", "pandas", "mcap", "tomli", "zstandard"},
    "plotting": {"numpy", "pandas", "matplotlib"},
    "batch": {"numpy", "pandas", "dask", "distributed", "fsspec", "tomli"},
    "package": {"numpy"},
}
RANK = {layer: i for i, layer in enumerate(LAYERS)}
TYPING_ONLY = {"_typeshed"}  # type checkers' stubs, imported under TYPE_CHECKING


def _modules() -> dict[str, Path]:
    return {
        ".".join(path.relative_to(SOURCE.parent).with_suffix("").parts): path
        for path in sorted(SOURCE.rglob("*.py"))
    }


def _layer(module: str) -> str | None:
    top = module.split(".")[1] if module.count(".") else "__init__"
    for layer, members in LAYERS.items():
        if top in members:
            return layer
    return None


def _imports(path: Path) -> list[tuple[str, tuple[str, ...], int]]:
    """(module, imported names, line) of every import, type-only ones included."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(alias.name, (), node.lineno) for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            found.append((node.module, tuple(a.name for a in node.names), node.lineno))
    return found


MODULES = _modules()


def test_every_module_has_a_layer() -> None:
    unplaced = [m for m in MODULES if _layer(m) is None]
    assert not unplaced, f"give these a layer in tests/test_architecture.py: {unplaced}"


def _violations(module: str, path: Path) -> list[str]:
    """What ``module`` (at ``path``) imports against the rules, one line each."""
    layer = _layer(module)
    if layer is None:
        return [f"{module} has no layer"]
    problems = []
    for imported, names, line in _imports(path):
        top = imported.split(".")[0]
        where = f"{module}:{line} imports {imported}"
        if top == "wmr_limit_cli":
            problems.append(f"{where}: the library never imports the CLI")
        elif top != "wmr_limit":
            known = top in sys.stdlib_module_names or top in TYPING_ONLY
            if not known and top not in THIRD_PARTY[layer]:
                problems.append(f"{where} (not for {layer})")
        elif imported == "wmr_limit" and names == ("__version__",):
            continue  # the version string, set in the package's __init__
        else:
            problems += _library_violations(module, layer, imported, names, where)
    return problems


def _library_violations(
    module: str, layer: str, imported: str, names: tuple[str, ...], where: str
) -> list[str]:
    target = _layer(imported) if imported != "wmr_limit" else "package"
    if target is None:
        return [f"{where}: no such module"]
    problems = []
    if RANK[target] > RANK[layer]:
        problems.append(f"{where} ({target} is above {layer})")
    own_package = module.rsplit(".", 1)[0]
    private = [n for n in names if n.startswith("_")]
    if imported == own_package:  # ``from wmr_limit.io import _cdr`` inside io
        package_dir = SOURCE.parent.joinpath(*imported.split("."))
        private = [n for n in private if not (package_dir / f"{n}.py").exists()]
    if private:
        problems.append(f"{where}: private names {private}")
    if imported.split(".")[-1].startswith("_") and imported.rsplit(".", 1)[0] != own_package:
        problems.append(f"{where}: another package's private module")
    return problems


@pytest.mark.parametrize("module", sorted(MODULES))
def test_imports_follow_the_layers(module: str) -> None:
    assert _violations(module, MODULES[module]) == []


def test_the_checker_sees_each_kind_of_violation(tmp_path: Path) -> None:
    path = tmp_path / "limits.py"
    path.write_text(
        "import pandas\n"
        "from wmr_limit.replay import replay\n"
        "from wmr_limit.region import _nearest\n"
        "from wmr_limit.io._cdr import twist\n"
        "import wmr_limit_cli\n"
        "import math\n"
        "from wmr_limit.kinematics import Twist\n",
        encoding="utf-8",
    )
    problems = _violations("wmr_limit.limits", path)
    assert len(problems) == 6, problems  # io._cdr is both above core and private
    for expected in ("pandas", "engine is above core", "_nearest", "private module", "CLI"):
        assert any(expected in p for p in problems), (expected, problems)


def test_the_cli_reaches_the_library_only_through_public_names() -> None:
    for path in sorted((ROOT / "cli").rglob("*.py")):
        for imported, names, line in _imports(path):
            if imported.startswith("wmr_limit."):
                private = [n for n in names if n.startswith("_")]
                assert not private, f"{path.name}:{line} imports {private} from {imported}"
                assert not any(p.startswith("_") for p in imported.split(".")[1:]), (
                    f"{path.name}:{line} imports the private module {imported}"
                )


def test_a_replay_imports_neither_pandas_nor_matplotlib(tmp_path: Path) -> None:
    """``replay`` and ``stats`` never need them, and importing pandas alone costs a replay
    70 MB of memory (issue 14's 500 MB): they stay imported where a trace is read back or
    drawn."""
    import subprocess

    code = (
        "import sys\n"
        "from typer.testing import CliRunner\n"
        "from wmr_limit_cli.app import app\n"
        f"log = {str(ROOT / 'sample_logs' / 'fig9_ros2.mcap')!r}\n"
        f"out = {str(tmp_path / 'run')!r}\n"
        "for args in (['replay', log, '--out', out], ['stats', log], ['stats', out]):\n"
        "    result = CliRunner().invoke(app, args)\n"
        "    assert result.exit_code == 0, (args, result.output)\n"
        "print(sorted(m for m in ('pandas', 'matplotlib', 'scipy') if m in sys.modules))\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=tmp_path
    )
    assert done.stdout.strip() == "[]", done.stdout + done.stderr
