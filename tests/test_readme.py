"""The README's commands are executed: its first two set-up commands, and every example.

* The first ```bash block (install, replay the sample log) and the second (install the test
  extra, run the tests) run literally in a copy of the repository, in fresh virtual
  environments (slow: they install from the package index).  The second one's inner test run
  skips this module, or it would never end.
* Every ```console block's ``$ wmr-limit ...`` lines run in the repository root through
  typer's CliRunner; each output line the README shows must be in the real output (timings
  change from run to run: a line with ``us per tick`` is skipped, and in a table with a
  ``us/tick`` column that last number may differ), and the exit code must be the one written
  as ``# exit N`` after the command (default 0).
"""

from __future__ import annotations

import os
import re
import shlex
import shutil
import subprocess
from pathlib import Path

import pytest
from typer.testing import CliRunner

from wmr_limit_cli.app import app

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text(encoding="utf-8")
INNER = "WMR_LIMIT_README_INNER"

pytestmark = pytest.mark.skipif(
    bool(os.environ.get(INNER)), reason="inside the README's own test run"
)


def blocks(kind: str) -> list[str]:
    return re.findall(rf"```{kind}\n(.*?)```", README, flags=re.DOTALL)


def repository_copy(target: Path) -> Path:
    listed = subprocess.run(
        ["git", "ls-files", "-co", "--exclude-standard"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
    ).stdout.splitlines()
    for name in listed:
        source = ROOT / name
        if source.is_file():
            destination = target / name
            destination.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(source, destination)
    return target


def test_readme_starts_with_the_two_set_up_commands() -> None:
    first, second = blocks("bash")[:2]
    assert "wmr-limit replay sample_logs/fig9.mcap" in first
    assert "pytest" in second


@pytest.mark.slow
@pytest.mark.parametrize("which", [0, 1], ids=["run-the-sample", "run-the-tests"])
def test_set_up_command_works_on_a_fresh_copy(which: int, tmp_path: Path) -> None:
    copy = repository_copy(tmp_path / "repo")
    script = blocks("bash")[which]
    env = {k: v for k, v in os.environ.items() if k not in ("VIRTUAL_ENV", "PYTHONPATH")}
    env["PATH"] = os.pathsep.join(
        p for p in env.get("PATH", "").split(os.pathsep) if not p.startswith(str(ROOT))
    )
    env[INNER] = "1"
    done = subprocess.run(
        ["bash", "-euo", "pipefail", "-c", script],
        cwd=copy,
        env=env,
        capture_output=True,
        text=True,
        timeout=1800,
        check=False,
    )
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    if which == 0:
        assert (copy / "fig9.wmr" / "run.json").is_file()
        assert "violating ticks" in done.stdout
    else:
        assert " passed" in done.stdout


def console_examples() -> list[tuple[str, int, list[str]]]:
    examples = []
    for block in blocks("console"):
        current: tuple[str, int, list[str]] | None = None
        for line in block.splitlines():
            if line.startswith("$ "):
                if current is not None:
                    examples.append(current)
                text = line[2:]
                code = 0
                match = re.search(r"\s+# exit (\d+)$", text)
                if match:
                    code = int(match.group(1))
                    text = text[: match.start()]
                current = (text, code, [])
            elif current is not None:
                current[2].append(line)
        if current is not None:
            examples.append(current)
    return examples


EXAMPLES = console_examples()


def test_readme_has_console_examples() -> None:
    assert len(EXAMPLES) >= 4


@pytest.mark.parametrize(("command", "code", "shown"), EXAMPLES, ids=[e[0] for e in EXAMPLES])
def test_readme_example_output_is_real(
    command: str, code: int, shown: list[str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    words = shlex.split(command)
    assert words[0] == "wmr-limit"
    work = tmp_path / "work"
    shutil.copytree(ROOT / "sample_logs", work / "sample_logs")
    monkeypatch.chdir(work)
    # Examples build on each other's outputs in order: run the ones before this one first.
    for earlier, _, _ in EXAMPLES[: EXAMPLES.index((command, code, shown))]:
        CliRunner().invoke(app, shlex.split(earlier)[1:])
    result = CliRunner().invoke(app, words[1:])
    assert result.exit_code == code, result.output
    printed = result.output.splitlines()
    timed = any("us/tick" in line for line in shown)  # a compare table: its last column is a time
    for line in shown:
        if not line.strip() or "us per tick" in line:
            continue
        if line.rstrip() in result.output:
            continue
        if timed:
            # The time column is right-aligned: a wider time takes the padding before it.
            pattern = re.escape(re.sub(r"\s+[0-9.]+$", "", line.rstrip())) + r"\s+[0-9.]+$"
            if any(re.match(pattern, p) for p in printed):
                continue
        raise AssertionError(f"README shows {line!r}; the command printed:\n{result.output}")
