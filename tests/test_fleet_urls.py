"""Logs and run folders by URL (wmr_limit.urls), on fsspec's in-memory store (``memory://``)
and on local ``file://`` URLs; the work runs in this process (memory:// is per process)."""

from __future__ import annotations

import json
import sys
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("fsspec", reason="the fleet extra (pip install 'wmr-limit[fleet]')")

import fsspec
from fsspec.implementations.memory import MemoryFileSystem
from typer.testing import CliRunner

from wmr_limit import batch
from wmr_limit.batch import LogRequest
from wmr_limit.errors import OutputError, WmrLimitError
from wmr_limit.replay import ReplayOptions
from wmr_limit.robot import paper_robot
from wmr_limit.run import OUTPUT_FILES, STAGING_PREFIX, file_sha256
from wmr_limit.urls import Url, find_urls, location
from wmr_limit_cli.app import app

SAMPLES = Path(__file__).resolve().parents[1] / "sample_logs"
runner = CliRunner()


def invoke(*args: str | Path):  # type: ignore[no-untyped-def]
    return runner.invoke(app, [str(a) for a in args], catch_exceptions=False)


def drop(line: str, column: int) -> list[str]:
    cells = line.split(",")
    return cells[:column] + cells[column + 1 :]


def timeless(stats: dict[str, Any]) -> dict[str, Any]:
    """The statistics without the limiter's timings, which vary from run to run."""
    return {k: v for k, v in stats.items() if k != "limiter_us"}


@pytest.fixture
def bucket() -> Iterator[str]:
    """A fresh bucket in the in-memory store with the sample logs under bags/, as a URL."""
    name = f"bucket-{uuid.uuid4().hex[:8]}"
    fs = fsspec.filesystem("memory")
    for sample in ("fig9.mcap", "fig9_ros2.mcap", "fig9.csv"):
        fs.put_file(str(SAMPLES / sample), f"/{name}/bags/{sample}")
    yield f"memory://{name}"
    fs.rm(f"/{name}", recursive=True)


def memory() -> MemoryFileSystem:
    return fsspec.filesystem("memory")


def request(log: Path | Url) -> LogRequest:
    return LogRequest(log, paper_robot(), ReplayOptions())


# -- locations ---------------------------------------------------------------------------------


def test_a_location_is_a_path_a_url_or_the_path_a_file_url_names() -> None:
    assert location("bags/x.mcap") == Path("bags/x.mcap")
    assert location(Path("s3:/odd")) == Path("s3:/odd")  # a Path stays a path
    assert location("file:///data/my%20bags/x.mcap") == Path("/data/my bags/x.mcap")
    assert location("FILE://localhost/data/x.mcap") == Path("/data/x.mcap")
    url = location("s3://fleet/2026/bag 1/x.mcap")
    assert isinstance(url, Url) and url == "s3://fleet/2026/bag 1/x.mcap"
    with pytest.raises(
        WmrLimitError, match=r"file://nas/x\.mcap: a file:// URL of another machine"
    ):
        location("file://nas/x.mcap")


def test_a_url_has_the_names_of_a_path() -> None:
    url = Url("https://host/logs/run.12.mcap?X-Amz-Signature=ab/cd")
    assert (url.protocol, url.name, url.stem, url.suffix) == (
        "https",
        "run.12.mcap",
        "run.12",
        ".mcap",
    )
    folder = Url("gs://fleet/bags/bag_7/")
    assert (folder.name, folder.stem, folder.suffix) == ("bag_7", "bag_7", "")
    assert Url("s3://fleet").name == "fleet"
    assert folder / "metadata.yaml" == "gs://fleet/bags/bag_7/metadata.yaml"
    assert isinstance(folder / Path("x.wmr"), Url)


def test_run_folder_names_for_urls_follow_the_rules_for_paths() -> None:
    logs = [Url("s3://b/a/fig9.mcap"), Url("s3://b/a/fig9.csv"), Url("s3://b/bag_3/")]
    assert batch.out_dirs(logs) == [Path("fig9.mcap.wmr"), Path("fig9.csv.wmr"), Path("bag_3.wmr")]
    outs = batch.out_dirs(logs, Url("s3://b/runs/"))
    assert outs == [
        "s3://b/runs/fig9.mcap.wmr",
        "s3://b/runs/fig9.csv.wmr",
        "s3://b/runs/bag_3.wmr",
    ]
    assert all(isinstance(o, Url) for o in outs)
    with pytest.raises(OutputError, match="given twice"):
        batch.out_dirs([logs[0], logs[0]], Url("s3://b/runs"))


# -- finding logs --------------------------------------------------------------------------------


def test_find_urls_expands_folders_globs_and_bags_as_find_logs_does(bucket: str) -> None:
    fs = memory()
    root = bucket.removeprefix("memory://")
    fs.pipe(f"/{root}/bags/notes.txt", b"not a log")
    fs.pipe(f"/{root}/bags/bag_1/metadata.yaml", b"rosbag2_bagfile_information: {}")
    fs.pipe(f"/{root}/bags/bag_1/bag_1_0.mcap", b"")
    found = batch.find_logs(
        [f"{bucket}/bags", f"{bucket}/bags/*.csv", f"{bucket}/bags/bag_1", f"{bucket}/gone.mcap"]
    )
    assert found == [
        f"{bucket}/bags/fig9.csv",
        f"{bucket}/bags/fig9.mcap",
        f"{bucket}/bags/fig9_ros2.mcap",
        f"{bucket}/bags/fig9.csv",
        f"{bucket}/bags/bag_1",
        f"{bucket}/gone.mcap",  # passed on: reading it says so
    ]
    assert all(isinstance(u, Url) for u in found)
    assert find_urls(Url(f"{bucket}/bags/bag_*")) == [f"{bucket}/bags/bag_1"]


def test_find_urls_says_what_matched_nothing(bucket: str) -> None:
    with pytest.raises(WmrLimitError, match=r"/nothing\*\.mcap: no file matches this pattern"):
        batch.find_logs([f"{bucket}/nothing*.mcap"])
    memory().pipe(f"/{bucket.removeprefix('memory://')}/empty/readme.txt", b"")
    with pytest.raises(
        WmrLimitError, match=r"/empty: folder has no logs \(\.mcap, .*\) and is no rosbag2 folder"
    ):
        batch.find_logs([f"{bucket}/empty"])


def test_an_unknown_protocol_is_one_line_naming_the_url() -> None:
    with pytest.raises(
        WmrLimitError, match=r"nosuch://x/y\.mcap: fsspec does not know the protocol"
    ):
        batch.find_logs(["nosuch://x/y.mcap"])


# -- replaying logs by URL, into run folders by URL ----------------------------------------------


def test_a_run_written_to_a_url_is_the_run_written_locally(bucket: str, tmp_path: Path) -> None:
    logs = batch.find_logs([f"{bucket}/bags"])
    outs = batch.out_dirs(logs, Url(f"{bucket}/runs"))
    remote = list(batch.replay_all([request(log) for log in logs], outs, jobs=1))
    local_logs = [SAMPLES / log.name for log in logs]
    local_outs = batch.out_dirs(local_logs, tmp_path)
    local = list(batch.replay_all([request(log) for log in local_logs], local_outs, jobs=1))
    fs = memory()
    for log, out, local_out, stats, local_stats in zip(
        logs, outs, local_outs, remote, local, strict=True
    ):
        assert not isinstance(stats, WmrLimitError) and not isinstance(local_stats, WmrLimitError)
        assert timeless(dict(stats)) == timeless(dict(local_stats))
        root = out.removeprefix("memory://")
        assert sorted(Path(p).name for p in fs.ls(f"/{root}", detail=False)) == sorted(OUTPUT_FILES)
        published = json.loads(fs.cat(f"/{root}/stats.json"))
        assert timeless(published) == timeless(json.loads((local_out / "stats.json").read_text()))
        info = json.loads(fs.cat(f"/{root}/run.json"))
        assert info["status"] == "complete"
        assert info["input"] == {
            "path": log,
            "format": json.loads((local_out / "run.json").read_text())["input"]["format"],
            "sha256": file_sha256(SAMPLES / log.name),
        }
        assert fs.cat(f"/{root}/commands.csv") == (local_out / "commands.csv").read_bytes()
        trace = fs.cat(f"/{root}/trace.csv").decode().splitlines()
        local_trace = (local_out / "trace.csv").read_text().splitlines()
        timing = trace[0].split(",").index("limiter_us")
        assert [drop(line, timing) for line in trace] == [
            drop(line, timing) for line in local_trace
        ]


def test_a_wpilog_run_by_url_publishes_its_commands_wpilog_too(bucket: str, tmp_path: Path) -> None:
    from wmr_limit.io.wpilog_writer import write_log_wpilog
    from wmr_limit.samples import fig9_log

    log = tmp_path / "drive.wpilog"
    write_log_wpilog(log, paper_robot(), *fig9_log())
    root = bucket.removeprefix("memory://")
    memory().put_file(str(log), f"/{root}/bags/drive.wpilog")
    out = Url(f"{bucket}/runs/drive.wmr")
    batch.replay_to_folder(request(Url(f"{bucket}/bags/drive.wpilog")), out)
    names = sorted(Path(p).name for p in memory().ls(f"/{root}/runs/drive.wmr", detail=False))
    assert names == sorted([*OUTPUT_FILES, "commands.wpilog"])
    batch.replay_to_folder(request(Url(f"{bucket}/bags/drive.wpilog")), out, force=True)
    assert (
        sorted(Path(p).name for p in memory().ls(f"/{root}/runs/drive.wmr", detail=False)) == names
    )


def test_a_log_by_url_can_go_to_a_local_run_folder(bucket: str, tmp_path: Path) -> None:
    out = tmp_path / "fig9.wmr"
    stats = batch.replay_to_folder(request(Url(f"{bucket}/bags/fig9.csv")), out)
    assert sorted(p.name for p in out.iterdir()) == sorted(OUTPUT_FILES)  # no staging left
    assert json.loads((out / "run.json").read_text())["input"]["path"] == f"{bucket}/bags/fig9.csv"
    assert batch.load_or_replay_stats(request(out)) == json.loads(json.dumps(stats))


def test_a_url_run_folder_is_replaced_only_with_force_and_keeps_foreign_files(
    bucket: str,
) -> None:
    log, out = Url(f"{bucket}/bags/fig9.mcap"), Url(f"{bucket}/runs/fig9.wmr")
    batch.replay_to_folder(request(log), out)
    fs = memory()
    root = out.removeprefix("memory://")
    fs.pipe(f"/{root}/notes.txt", b"mine")
    fs.pipe(f"/{root}/{STAGING_PREFIX}stale/trace.csv", b"left by a killed run")
    with pytest.raises(
        OutputError, match=r"fig9\.wmr: folder exists and is not empty; pass `force`"
    ):
        batch.replay_to_folder(request(log), out)
    batch.replay_to_folder(request(log), out, force=True)
    names = sorted(Path(p).name for p in fs.ls(f"/{root}", detail=False))
    assert names == sorted([*OUTPUT_FILES, "notes.txt"])
    assert fs.cat(f"/{root}/notes.txt") == b"mine"


def test_a_failed_replay_with_force_leaves_the_earlier_run_by_url(bucket: str) -> None:
    """--force replaces a run by URL only with a complete new one: a log that cannot be
    read leaves the earlier run as it was."""
    out = Url(f"{bucket}/runs/fig9.wmr")
    batch.replay_to_folder(request(Url(f"{bucket}/bags/fig9.mcap")), out)
    fs = memory()
    root = out.removeprefix("memory://")
    before = {p: fs.cat(p) for p in fs.find(f"/{root}")}
    fs.pipe(f"/{bucket.removeprefix('memory://')}/bags/bad.mcap", b"not a log at all")
    with pytest.raises(WmrLimitError):
        batch.replay_to_folder(request(Url(f"{bucket}/bags/bad.mcap")), out, force=True)
    assert {p: fs.cat(p) for p in fs.find(f"/{root}")} == before


def test_an_output_url_inside_the_input_is_refused(bucket: str) -> None:
    with pytest.raises(OutputError, match="the output folder is the input or inside it"):
        batch.replay_to_folder(request(Url(f"{bucket}/bag_1")), Url(f"{bucket}/bag_1/run"))


@pytest.mark.parametrize("stop", [KeyboardInterrupt(), OSError("connection reset")], ids=repr)
def test_an_interrupted_publish_leaves_no_part_of_the_run(
    bucket: str, monkeypatch: pytest.MonkeyPatch, stop: BaseException
) -> None:
    """Stopped after two files are in place: they are taken back, and the staging prefix goes."""
    moved: list[str] = []
    real_mv = MemoryFileSystem.mv

    def mv(self: MemoryFileSystem, source: str, target: str, **kwargs: Any) -> None:
        if len(moved) == 2:
            raise stop
        real_mv(self, source, target, **kwargs)
        moved.append(target)

    monkeypatch.setattr(MemoryFileSystem, "mv", mv)
    out = Url(f"{bucket}/runs/fig9.wmr")
    expected = KeyboardInterrupt if isinstance(stop, KeyboardInterrupt) else OutputError
    with pytest.raises(expected):
        batch.replay_to_folder(request(Url(f"{bucket}/bags/fig9.mcap")), out)
    assert len(moved) == 2
    root = out.removeprefix("memory://")
    assert memory().find(f"/{root}") == []


def test_a_stop_inside_the_move_of_run_json_takes_it_back(
    bucket: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A store's move is a copy and a delete: stopped between the two for run.json, the
    copied run.json must not stay behind alone, looking like a complete run."""
    real_rm = MemoryFileSystem.rm

    def rm(self: MemoryFileSystem, path: Any, *args: Any, **kwargs: Any) -> None:
        if str(path).endswith("/run.json") and STAGING_PREFIX in str(path):
            raise KeyboardInterrupt
        real_rm(self, path, *args, **kwargs)

    monkeypatch.setattr(MemoryFileSystem, "rm", rm)
    out = Url(f"{bucket}/runs/fig9.wmr")
    with pytest.raises(KeyboardInterrupt):
        batch.replay_to_folder(request(Url(f"{bucket}/bags/fig9.mcap")), out)
    monkeypatch.undo()
    root = out.removeprefix("memory://")
    assert [p for p in memory().find(f"/{root}") if STAGING_PREFIX not in p] == []


def test_stats_read_run_folders_by_url(bucket: str) -> None:
    logs = batch.find_logs([f"{bucket}/bags"])
    outs = batch.out_dirs(logs, Url(f"{bucket}/runs"))
    replayed = list(batch.replay_all([request(log) for log in logs], outs, jobs=1))
    found = batch.find_runs_or_logs([f"{bucket}/runs/*.wmr"])
    assert sorted(found) == sorted(outs)
    read = list(batch.stats_all([request(run) for run in outs], jobs=1))
    assert read == [json.loads(json.dumps(s)) for s in replayed]


def test_an_incomplete_run_folder_by_url_says_so(bucket: str) -> None:
    memory().pipe(f"/{bucket.removeprefix('memory://')}/runs/half.wmr/stats.json", b"{}")
    (outcome,) = batch.stats_all([request(Url(f"{bucket}/runs/half.wmr"))])
    assert isinstance(outcome, WmrLimitError)
    assert str(outcome).startswith(
        f"{bucket}/runs/half.wmr: not a complete run folder (no run.json)"
    )


def test_errors_about_a_fetched_log_name_its_url(bucket: str) -> None:
    fs = memory()
    root = bucket.removeprefix("memory://")
    fs.pipe(f"/{root}/bags/empty.mcap", b"")
    fs.pipe(f"/{root}/bags/junk.csv", b"no,time,column\n1,2,3\n")
    urls = [Url(f"{bucket}/bags/{n}") for n in ("empty.mcap", "junk.csv", "missing.mcap")]
    outcomes = list(batch.stats_all([request(u) for u in urls]))
    messages = [str(o) for o in outcomes]
    assert all(isinstance(o, WmrLimitError) for o in outcomes), messages
    assert messages[0].startswith(f"{urls[0]}: the file is empty")
    assert messages[1].startswith(f"{urls[1]}: line 1: ")  # what the CSV reader says
    assert messages[2] == f"{urls[2]}: no such file or folder; check the URL"
    assert not any("wmr-limit-fetch" in m for m in messages)


def test_compare_by_url_is_compare_of_the_local_log(bucket: str) -> None:
    from wmr_limit.methods import Method

    methods = [Method.PAPER, Method.NONE]
    (remote,) = batch.compare_all([request(Url(f"{bucket}/bags/fig9.mcap"))], methods)
    (local,) = batch.compare_all([request(SAMPLES / "fig9.mcap")], methods)
    assert not isinstance(remote, WmrLimitError) and not isinstance(local, WmrLimitError)
    assert [timeless(dict(r.stats)) for r in remote] == [timeless(dict(r.stats)) for r in local]


# -- the command line ------------------------------------------------------------------------------


def test_the_cli_replays_urls_into_urls_and_gates_on_them(bucket: str, tmp_path: Path) -> None:
    result = invoke(
        "replay", f"{bucket}/bags/*.mcap", "--out", f"{bucket}/runs", "--quiet", "-j", "1"
    )
    assert result.exit_code == 0, result.output
    junit = tmp_path / "limits.xml"
    result = invoke("stats", f"{bucket}/runs/*", "--junit", junit, "-j", "1")
    assert result.exit_code == 0, result.output
    assert f"{bucket}/runs/fig9.wmr" in result.stdout
    assert f"{bucket}/runs/fig9_ros2.wmr" in result.stdout
    assert 'tests="2" failures="0" errors="0"' in junit.read_text()


def test_file_urls_are_local_paths_on_the_cli(tmp_path: Path) -> None:
    out = tmp_path / "out dir"
    result = invoke("replay", (SAMPLES / "fig9.csv").as_uri(), "--out", out.as_uri(), "--quiet")
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in out.iterdir()) == sorted(OUTPUT_FILES)


def test_urls_without_fsspec_say_how_to_install_it(monkeypatch: pytest.MonkeyPatch) -> None:
    for name in [m for m in sys.modules if m == "fsspec" or m.startswith("fsspec.")]:
        monkeypatch.setitem(sys.modules, name, None)  # import fsspec... raises ImportError
    result = invoke("stats", "s3://fleet/bags/x.mcap")
    assert result.exit_code == 2
    lines = result.stderr.strip().splitlines()
    assert lines == [
        "wmr-limit: error: s3://fleet/bags/x.mcap: logs and outputs by URL need fsspec, part of"
        " the fleet extra: pip install 'wmr-limit[fleet]'"
    ]
