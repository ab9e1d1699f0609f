"""Read-only and full file systems, file-size limits and unusable paths (issue 11, row 8).

Each fault must end in one line ``wmr-limit: error: <path>: <what>; <what to do>`` and exit
2, never a traceback (which was exit 1, the code of a failed threshold), and leave any
earlier run as it was.  Real file systems where this machine allows it: a small tmpfs
(mounting needs root; skipped otherwise), a file-size limit (``ulimit -f``) in a
subprocess, ``/dev/full`` as standard output.  The same faults are also raised by
monkeypatched writes, which run everywhere.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import os
import resource
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
from typer.testing import CliRunner

from wmr_limit.run import OUTPUT_FILES, STAGING_PREFIX, load_run
from wmr_limit_cli.app import app

ROOT = Path(__file__).resolve().parents[1]
LOG = ROOT / "sample_logs" / "fig9.csv"


def cli(*args: str | Path):  # type: ignore[no-untyped-def]
    return CliRunner().invoke(app, [str(a) for a in args], catch_exceptions=False)


def error_line(stderr: str) -> str:
    lines = [line for line in stderr.splitlines() if line.strip()]
    assert len(lines) == 1, stderr
    assert lines[0].startswith("wmr-limit: error: "), stderr
    assert "Traceback" not in stderr
    return lines[0]


def sums(folder: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in folder.iterdir()}


def assert_old_run_intact(out: Path, before: dict[str, str]) -> None:
    assert sums(out) == before
    assert {p.name for p in out.iterdir()} == set(OUTPUT_FILES)
    assert load_run(out).stats["ticks"] == 580


@contextlib.contextmanager
def tmpfs(folder: Path, size: str) -> Iterator[Path]:
    """A tmpfs of ``size`` mounted on ``folder`` (skips the test where mounting is not
    allowed)."""
    folder.mkdir()
    mounted = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", f"size={size},mode=0755", "tmpfs", str(folder)],
        capture_output=True,
        text=True,
        check=False,
    )
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {mounted.stderr.strip()}")
    try:
        yield folder
    finally:
        subprocess.run(["umount", "-l", str(folder)], capture_output=True, check=False)


def remount(folder: Path, how: str) -> None:
    subprocess.run(["mount", "-o", f"remount,{how}", str(folder)], check=True)


def fill(folder: Path) -> None:
    """Write into ``folder`` until its file system is full."""
    with (folder / "filler").open("wb", buffering=0) as handle:
        try:
            while True:
                handle.write(b"\1" * 4096)
        except OSError as err:
            assert err.errno == errno.ENOSPC, err


# -- real file systems --------------------------------------------------------------------------


def test_read_only_out(tmp_path: Path) -> None:
    """--out on a read-only file system: existing and empty, to be made, and with --force
    over an earlier run."""
    with tmpfs(tmp_path / "fs", "8m") as fs:
        result = cli("replay", LOG, "--out", fs / "run", "-q")
        assert result.exit_code == 0, result.output
        before = sums(fs / "run")
        (fs / "empty").mkdir()
        remount(fs, "ro")
        for out, extra in ((fs / "empty", []), (fs / "new", []), (fs / "run", ["--force"])):
            result = cli("replay", LOG, "--out", out, "-q", *extra)
            assert result.exit_code == 2, result.output
            line = error_line(result.stderr)
            assert "read-only" in line and str(out) in line, line
        assert_old_run_intact(fs / "run", before)
        assert not (fs / "empty").exists() or not any((fs / "empty").iterdir())


def test_full_disk(tmp_path: Path) -> None:
    """A full file system: the new run fails with one line, the earlier run stays, no staged
    files and no folder of the failed run are left."""
    with tmpfs(tmp_path / "fs", "2m") as fs:
        result = cli("replay", LOG, "--out", fs / "run", "-q")
        assert result.exit_code == 0, result.output
        before = sums(fs / "run")
        fill(fs)
        for out, extra in ((fs / "run", ["--force"]), (fs / "new", [])):
            result = cli("replay", LOG, "--out", out, "-q", *extra)
            assert result.exit_code == 2, result.output
            line = error_line(result.stderr)
            assert "No space left on device" in line and str(out) in line, line
        assert_old_run_intact(fs / "run", before)
        assert not (fs / "new").exists()
        assert not [p for p in (fs / "run").iterdir() if p.name.startswith(STAGING_PREFIX)]


def test_file_size_limit(tmp_path: Path) -> None:
    """`ulimit -f`: the trace outgrows the limit (EFBIG; Python ignores SIGXFSZ)."""

    def limit() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (100_000, 100_000))

    out = tmp_path / "out"
    done = subprocess.run(
        [sys.executable, "-m", "wmr_limit_cli.app", "replay", str(LOG), "--out", str(out)],
        capture_output=True,
        text=True,
        preexec_fn=limit,
        env={**os.environ, "PYTHONWARNINGS": "ignore"},
        timeout=120,
        check=False,
    )
    assert done.returncode == 2, done.stderr
    line = error_line(done.stderr)
    assert "File too large" in line and "ulimit -f" in line, line
    assert not out.exists()


def test_name_too_long_and_symlink_loop(tmp_path: Path) -> None:
    loop = tmp_path / "loop"
    loop.symlink_to(loop)
    cases = {
        tmp_path / ("x" * 300): "name too long",
        loop / "run": "symbolic link",
    }
    for out, named in cases.items():
        result = cli("replay", LOG, "--out", out, "-q")
        assert result.exit_code == 2, result.output
        line = error_line(result.stderr)
        assert named in line.lower(), line
    result = cli("stats", LOG, "--junit", loop / "x.xml")
    assert result.exit_code == 2, result.output
    assert "symbolic link" in error_line(result.stderr).lower()


def test_standard_output_on_a_full_device() -> None:
    """`wmr-limit robot > /dev/full`: one line on stderr naming standard output, exit 2."""
    with Path("/dev/full").open("w") as full:
        done = subprocess.run(
            [sys.executable, "-m", "wmr_limit_cli.app", "robot"],
            stdout=full,
            stderr=subprocess.PIPE,
            text=True,
            timeout=60,
            check=False,
        )
    assert done.returncode == 2, done.stderr
    line = error_line(done.stderr)
    assert "standard output" in line and "No space left on device" in line, line


# -- the same faults, monkeypatched -------------------------------------------------------------


@pytest.mark.parametrize(
    ("code", "named"),
    [
        (errno.ENOSPC, "free some space"),
        (errno.EDQUOT, "quota"),
        (errno.EFBIG, "ulimit -f"),
        (errno.EROFS, "read-only"),
        (errno.EIO, "I/O error"),
    ],
    ids=["ENOSPC", "EDQUOT", "EFBIG", "EROFS", "EIO"],
)
def test_a_failing_write_is_one_line_and_keeps_the_old_run(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, code: int, named: str
) -> None:
    out = tmp_path / "run"
    result = cli("replay", LOG, "--out", out, "-q")
    assert result.exit_code == 0, result.output
    before = sums(out)
    real_open = Path.open

    def failing_open(self: Path, mode: str = "r", *args: object, **kwargs: object):  # type: ignore[no-untyped-def]
        if ("w" in mode or "a" in mode) and tmp_path in self.parents:
            raise OSError(code, os.strerror(code), str(self))
        return real_open(self, mode, *args, **kwargs)  # type: ignore[call-overload]

    monkeypatch.setattr(Path, "open", failing_open)
    for target, extra in ((out, ["--force"]), (tmp_path / "new", [])):
        result = cli("replay", LOG, "--out", target, "-q", *extra)
        assert result.exit_code == 2, result.output
        line = error_line(result.stderr)
        assert str(target) in line and os.strerror(code) in line and named in line, line
    monkeypatch.undo()
    assert_old_run_intact(out, before)
    assert not (tmp_path / "new").exists()


@pytest.mark.parametrize("code", [errno.EIO, errno.ENOSPC], ids=["EIO", "ENOSPC"])
def test_a_failing_fsync_is_one_line_and_keeps_the_old_run(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, code: int
) -> None:
    """A run's fsyncs run on a thread while the next file is written (issue 14): one that
    fails (a disk error, NFS's late ENOSPC) is still the run's error, naming the file."""
    out = tmp_path / "run"
    result = cli("replay", LOG, "--out", out, "-q")
    assert result.exit_code == 0, result.output
    before = sums(out)
    failed: list[int] = []

    def failing_fsync(fd: int) -> None:
        failed.append(fd)
        raise OSError(code, os.strerror(code))

    monkeypatch.setattr(os, "fsync", failing_fsync)
    for target, extra in ((out, ["--force"]), (tmp_path / "new", [])):
        result = cli("replay", LOG, "--out", target, "-q", *extra)
        assert result.exit_code == 2, result.output
        line = error_line(result.stderr)
        assert str(target) in line and os.strerror(code) in line, line
    monkeypatch.undo()
    assert failed
    assert_old_run_intact(out, before)
    assert not (tmp_path / "new").exists()


@pytest.mark.skipif(not Path("/proc/self/fd").is_dir(), reason="needs /proc/self/fd")
def test_every_file_of_a_run_is_fsynced_before_it_is_published(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import threading

    import wmr_limit.run as run_module

    synced: list[str] = []
    real_fsync, real_publish = os.fsync, run_module._publish

    def recording_fsync(fd: int) -> None:
        real_fsync(fd)
        name = Path(f"/proc/self/fd/{fd}").readlink().name  # before or after its rename
        synced.append(name if name in OUTPUT_FILES else name[1:].rsplit(".", 2)[0])

    def publish(stage: Path, out: Path) -> None:
        assert sorted(synced) == sorted(OUTPUT_FILES), synced
        real_publish(stage, out)

    monkeypatch.setattr(os, "fsync", recording_fsync)
    monkeypatch.setattr(run_module, "_publish", publish)
    result = cli("replay", LOG, "--out", tmp_path / "out", "-q")
    assert result.exit_code == 0, result.output
    assert not [t for t in threading.enumerate() if t.name.startswith("wmr-limit-fsync")]


def test_a_folder_that_cannot_be_made(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    real_mkdir = os.mkdir

    def read_only(path: str | Path, mode: int = 0o777, *args: object, **kwargs: object) -> None:
        if tmp_path in Path(path).parents:
            raise OSError(errno.EROFS, os.strerror(errno.EROFS), str(path))
        real_mkdir(path, mode, *args, **kwargs)  # type: ignore[arg-type]

    real_path_mkdir = Path.mkdir

    def path_read_only(
        self: Path, mode: int = 0o777, parents: bool = False, exist_ok: bool = False
    ) -> None:
        if tmp_path in self.parents:
            raise OSError(errno.EROFS, os.strerror(errno.EROFS), str(self))
        real_path_mkdir(self, mode, parents, exist_ok)

    monkeypatch.setattr(os, "mkdir", read_only)
    # Python 3.10's pathlib binds os.mkdir when it is imported: patch Path.mkdir too.
    monkeypatch.setattr(Path, "mkdir", path_read_only)
    for args in (
        ["replay", LOG, "--out", tmp_path / "a" / "b", "-q"],
        ["sample", "--out", tmp_path / "samples"],
    ):
        result = cli(*args)
        assert result.exit_code == 2, result.output
        line = error_line(result.stderr)
        assert "read-only" in line and str(tmp_path) in line, line


def test_a_stale_lock_free_folder_is_reused(tmp_path: Path) -> None:
    """No lock file is left behind: a run killed outright does not block the next one."""
    out = tmp_path / "out"
    script = (
        "import os, sys, signal\n"
        "import wmr_limit.batch as b\n"
        "real = b.replay_request\n"
        "def killed(*a, **k):\n"
        "    os.kill(os.getpid(), signal.SIGKILL)\n"
        "b.replay_request = killed\n"
        "sys.argv = ['wmr-limit', 'replay', sys.argv[1], '--out', sys.argv[2], '-q']\n"
        "from wmr_limit_cli.app import main\n"
        "main()\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", script, str(LOG), str(out)], capture_output=True, check=False
    )
    assert done.returncode == -9, done.stderr
    result = cli("replay", LOG, "--out", out, "-q")
    assert result.exit_code == 0, result.output
    assert {p.name for p in out.iterdir()} == set(OUTPUT_FILES)


@pytest.mark.usefixtures("without_flock")
def test_with_a_lock_file_a_run_is_complete_and_a_second_claim_is_refused(
    tmp_path: Path,
) -> None:
    import wmr_limit.batch as batch
    from wmr_limit.errors import OutputError

    out = tmp_path / "out"
    result = cli("replay", LOG, "--out", out, "-q")
    assert result.exit_code == 0, result.output
    assert {p.name for p in out.iterdir()} == set(OUTPUT_FILES)  # no lock file left
    with batch.claim_out_dir(out, [LOG], force=True):
        assert (out / ".wmr-lock").is_file()
        with (
            pytest.raises(OutputError, match="another wmr-limit process"),
            batch.claim_out_dir(out, [LOG], force=True),
        ):
            pass
    assert not (out / ".wmr-lock").exists()


@pytest.mark.usefixtures("without_flock")
def test_with_a_lock_file_a_failed_run_never_removes_another_runs_lock(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The failed run removes its lock file and its folder once; another process that made
    the folder and its lock meanwhile keeps its lock (it was removed a second time)."""
    import wmr_limit.batch as batch

    out = tmp_path / "out"
    real_remove = batch.remove_folders

    def then_another_run_claims(created: list[Path]) -> None:
        real_remove(created)
        out.mkdir()  # the other process, between our clean-up and our lock's release
        (out / ".wmr-lock").write_text("4242\n")

    monkeypatch.setattr(batch, "remove_folders", then_another_run_claims)
    with (
        pytest.raises(RuntimeError, match="a failing run"),
        batch.claim_out_dir(out, [LOG], force=False),
    ):
        raise RuntimeError("a failing run")
    assert (out / ".wmr-lock").read_text() == "4242\n"
