"""``wmr-limit``: parse, call the library, map its errors to messages and exit codes.

Exit codes: 0 success; 1 a ``stats`` threshold failed; 2 usage or input error (a
:class:`~wmr_limit.errors.WmrLimitError`, printed as one line without a traceback);
130 interrupted (Ctrl-C, SIGTERM).
"""

from __future__ import annotations

import glob
import json
import multiprocessing
import os
import signal
import sys
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager, suppress
from pathlib import Path
from types import FrameType
from typing import Annotated, Any, Literal, TypeVar

import typer

import wmr_limit
from wmr_limit.errors import WmrLimitError
from wmr_limit.limiter import LimiterOptions
from wmr_limit.replay import ReplayOptions
from wmr_limit.report import (
    Gate,
    GateFailure,
    check_gates,
    junit_xml,
    markdown_table,
    summary,
    text_table,
)
from wmr_limit.robot import Robot, load_robot, paper_robot, robot_to_toml
from wmr_limit.run import (
    LogRequest,
    default_out_dir,
    load_run,
    replay_request,
    replay_to_folder,
)
from wmr_limit.servo import ServoConfig

EXIT_OK = 0
EXIT_THRESHOLD = 1
EXIT_INPUT = 2
EXIT_INTERRUPTED = 130

LOG_SUFFIXES = (".mcap", ".csv")

app = typer.Typer(
    name="wmr-limit",
    help=(
        "Feasible drive commands for wheeled mobile robots with steered wheels.\n\n"
        "Replays logs of desired chassis commands through the limiter of 'A geometric approach"
        " to consideration of control variable limits for wheeled mobile robots' and reports"
        " what it changed.  Frames and units: REP 103 (x forward, y left), SI.\n\n"
        "Start with:  wmr-limit replay sample_logs/fig9.mcap"
    ),
    no_args_is_help=True,
    add_completion=True,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
)


def fail(message: str, code: int = EXIT_INPUT) -> typer.Exit:
    """Print ``message`` as one line on stderr and return the Exit to raise."""
    typer.echo(f"wmr-limit: error: {message}", err=True)
    return typer.Exit(code)


def warn(message: str) -> None:
    typer.echo(f"wmr-limit: warning: {message}", err=True)


def resolve_robot(path: Path | None) -> Robot:
    """The robot from ``--robot FILE``, or the paper's platform."""
    return paper_robot() if path is None else load_robot(path)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"wmr-limit {wmr_limit.__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: Annotated[
        bool,
        typer.Option(
            "--version", callback=_version, is_eager=True, help="Print the version and exit."
        ),
    ] = False,
) -> None:
    """Feasible drive commands for wheeled mobile robots with steered wheels."""


# -- shared options -------------------------------------------------------------------------

RobotOption = Annotated[
    Path | None,
    typer.Option(
        "--robot",
        "-r",
        help="Robot description (TOML). Default: the paper's 4-wheel platform (wmr-limit robot).",
        show_default=False,
    ),
]
StateOption = Annotated[
    str,
    typer.Option(
        "--state",
        help="Wheel state the limiter sees: 'sim' (closed loop, servo model) or 'log' (measured).",
    ),
]
PeriodOption = Annotated[
    float | None,
    typer.Option(
        "--period", help="Control period T in s (default: the robot's).", show_default=False
    ),
]
CmdTopicOption = Annotated[
    str | None,
    typer.Option(
        "--cmd-topic",
        help="Command topic (default /cmd_vel for ROS 2, /wmr/cmd for JSON).",
        show_default=False,
    ),
]
StateTopicOption = Annotated[
    str | None,
    typer.Option(
        "--state-topic",
        help="Wheel-state topic (default /joint_states, /wmr/wheels).",
        show_default=False,
    ),
]
ServoOption = Annotated[
    str,
    typer.Option("--servo", help="Servo model: 'limited' (rate/accel saturation) or 'ideal'."),
]
StrictOption = Annotated[
    bool, typer.Option("--strict", help="Fail instead of recovering a truncated or mended log.")
]
CrcOption = Annotated[
    bool, typer.Option("--validate-crc", help="Check MCAP chunk CRCs; a mismatch is an error.")
]
JobsOption = Annotated[
    int | None,
    typer.Option(
        "--jobs",
        "-j",
        help="Parallel processes for several logs (default: CPU count).",
        show_default=False,
    ),
]
QuietOption = Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar and no summary.")]
MethodOption = Annotated[
    str,
    typer.Option(
        "--method",
        "-m",
        help="Limiting method: paper (the paper's), setpoint (FRC setpoint generator), per-wheel, axis, none.",
    ),
]
TimeoutOption = Annotated[
    float, typer.Option("--timeout", help="A command older than this many s counts as zero.")
]


def expand_logs(items: Sequence[str]) -> list[Path]:
    """Files, globs and folders to log paths, in the given order.

    A rosbag2 folder (with metadata.yaml) is one log; any other folder stands for the
    ``.mcap`` and ``.csv`` files in it.
    """
    logs: list[Path] = []
    for item in items:
        matches = sorted(glob.glob(item)) if glob.has_magic(item) else [item]
        if not matches:
            raise WmrLimitError(f"{item}: no file matches this pattern")
        for match in matches:
            path = Path(match)
            if path.is_dir() and not (path / "metadata.yaml").is_file():
                found = sorted(
                    p for p in path.iterdir() if p.suffix in LOG_SUFFIXES and p.is_file()
                )
                if not found:
                    raise WmrLimitError(
                        f"{path}: folder has no .mcap or .csv logs and is no rosbag2 folder"
                    )
                logs.extend(found)
            else:
                logs.append(path)
    return logs


def _replay_options(
    period: float | None, state: str, servo: str, timeout: float, method: str = "paper"
) -> ReplayOptions:
    if state not in ("sim", "log"):
        raise WmrLimitError(f"--state must be 'sim' or 'log', got '{state}'")
    if servo not in ("ideal", "limited"):
        raise WmrLimitError(f"--servo must be 'ideal' or 'limited', got '{servo}'")
    options = ReplayOptions(
        period=period,
        state_source=state,  # type: ignore[arg-type]
        servo=ServoConfig(kind=servo),  # type: ignore[arg-type]
        command_timeout=timeout,
        limiter=LimiterOptions(),
        method=method,
    )
    options.validate()
    return options


def _show_progress(quiet: bool) -> bool:
    return not quiet and sys.stderr.isatty() and not os.environ.get("CI")


@contextmanager
def _terminate_as_interrupt() -> Iterator[None]:
    """Turn SIGTERM into KeyboardInterrupt, so outputs are cleaned up as on Ctrl-C."""

    def handler(signum: int, frame: FrameType | None) -> None:
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


T = TypeVar("T")


def _run_all(
    work: Callable[[int], T], logs: Sequence[Path | str], jobs: int | None
) -> Iterator[tuple[int, T | WmrLimitError]]:
    """Run ``work(i)`` for every index of ``logs`` (named in messages), in parallel
    processes when asked; input order kept.

    Leaving early (an interrupt, or the caller stopping) ends the work at once: nothing
    more is started and the running workers are terminated, so an interrupted run
    publishes no output after the fact.  A worker that dies in its work (killed, out of
    memory) is an error for its log.  One that dies while it passes a large result back can
    leave the pool waiting for ever: a limit of ProcessPoolExecutor (Python 3.11) that this
    does not work around.
    """
    count = len(logs)
    workers = min(count, jobs if jobs is not None else (os.cpu_count() or 1))
    if workers <= 1 or count <= 1:
        for i in range(count):
            try:
                yield i, work(i)
            except WmrLimitError as err:
                yield i, err
        return
    pool = ProcessPoolExecutor(max_workers=workers, initializer=_worker_signals)
    futures: list[Future[T | WmrLimitError]] = []
    finished = False
    try:
        for i in range(count):
            futures.append(pool.submit(_guarded, work, i))
        for i, future in enumerate(futures):
            try:
                outcome = future.result()
            except BrokenProcessPool:
                outcome = WmrLimitError(
                    f"{logs[i]}: a worker process ended unexpectedly (killed, or out of"
                    " memory?) and this log was not finished; run it again, with --jobs 1"
                    " to see any error"
                )
            yield i, outcome
        finished = True
    finally:
        if finished:
            pool.shutdown(wait=True)
        else:
            # No public way to stop a ProcessPoolExecutor's running work before Python
            # 3.14; the workers are this process's only children.  Ending them breaks the
            # pool, which fails the rest of the work without starting it.  Not waiting for
            # the pool: its thread can block for ever on a result a dying worker left
            # half-sent.  (Not cancelling the futures either: on a cancelled one the
            # pool's thread raises InvalidStateError, in Python 3.11.)
            _end_children()
            pool.shutdown(wait=False)


def _end_children() -> None:
    """End this process's child processes (the --jobs workers): SIGTERM, which lets a
    worker remove its staged outputs, then SIGKILL for any still there after 2 s."""
    children = multiprocessing.active_children()
    for child in children:
        child.terminate()
    for child in children:
        child.join(timeout=2)
        if child.is_alive():
            child.kill()
            child.join()


def _worker_signals() -> None:
    """In a --jobs worker: leave Ctrl-C to the parent (which ends the workers), and make the
    SIGTERM that ends a worker a quiet exit (see :func:`_exit_interrupted`)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _exit_interrupted)


class _WorkerInterrupted(SystemExit):
    """Raised in a --jobs worker's task by the SIGTERM that ends the worker."""


def _exit_interrupted(signum: int, frame: FrameType | None) -> None:
    """A --jobs worker's SIGTERM: inside a task, unwind it first (which removes its staged
    outputs; :func:`_guarded` then exits); anywhere else, exit at once.  The pool's worker
    loop catches every exception, so an exception alone would not end the worker."""
    while frame is not None:
        if frame.f_code is _guarded.__code__:
            raise _WorkerInterrupted(EXIT_INTERRUPTED)
        frame = frame.f_back
    os._exit(EXIT_INTERRUPTED)


def _guarded(work: Callable[[int], T], i: int) -> T | WmrLimitError:
    try:
        try:
            return work(i)
        except WmrLimitError as err:
            return err
    except _WorkerInterrupted:
        os._exit(EXIT_INTERRUPTED)  # the work has unwound


class _ReplayJob:
    """Picklable work item for --jobs: replay log i into its folder."""

    def __init__(self, requests: list[LogRequest], outs: list[Path], force: bool, progress: bool):
        self.requests = requests
        self.outs = outs
        self.force = force
        self.progress = progress

    def __call__(self, i: int) -> dict[str, Any]:
        request = self.requests[i]
        if not self.progress:
            return replay_to_folder(request, self.outs[i], force=self.force)
        with typer.progressbar(
            length=1, label=f"replay {request.log.name}", file=sys.stderr
        ) as bar:
            last = [0]

            def tick(done: int, total: int) -> None:
                bar.length = total
                bar.update(done - last[0])
                last[0] = done

            return replay_to_folder(request, self.outs[i], force=self.force, progress=tick)


@app.command()
def replay(
    logs: Annotated[
        list[str],
        typer.Argument(
            help="Logs: .mcap, .csv, rosbag2 folders, globs or folders of logs.", show_default=False
        ),
    ],
    robot: RobotOption = None,
    out: Annotated[
        Path | None,
        typer.Option(
            "--out",
            "-o",
            help="Run folder (default: <log stem>.wmr in the current folder; with several logs, DIR/<stem>.wmr).",
            show_default=False,
        ),
    ] = None,
    state: StateOption = "sim",
    period: PeriodOption = None,
    cmd_topic: CmdTopicOption = None,
    state_topic: StateTopicOption = None,
    servo: ServoOption = "limited",
    method: MethodOption = "paper",
    timeout: TimeoutOption = 0.5,
    force: Annotated[
        bool,
        typer.Option("--force", "-f", help="Replace the run in an existing, non-empty folder."),
    ] = False,
    strict: StrictOption = False,
    validate_crc: CrcOption = False,
    jobs: JobsOption = None,
    quiet: QuietOption = False,
) -> None:
    """Replay logs through the limiter and write run folders.

    Each run folder gets commands.csv and commands.mcap (the optimized commands), trace.csv
    (one row per tick), stats.json and run.json. Prints a short summary per log.

    Example: wmr-limit replay sample_logs/fig9.mcap --out fig9.wmr
    """
    try:
        paths = expand_logs(logs)
        robot_model = resolve_robot(robot)
        options = _replay_options(period, state, servo, timeout, method)
        requests = [
            LogRequest(p, robot_model, options, cmd_topic, state_topic, strict, validate_crc)
            for p in paths
        ]
        names = [default_out_dir(p) for p in paths]
        stems = [n.name for n in names]
        # Logs that share a stem (fig9.mcap, fig9.csv) get their suffix into the folder name.
        names = [
            Path(f"{p.name}.wmr") if stems.count(n.name) > 1 else n
            for p, n in zip(paths, names, strict=True)
        ]
        if out is None:
            outs = names
        elif len(paths) == 1:
            outs = [out]
        else:
            outs = [out / n.name for n in names]
    except WmrLimitError as err:
        raise fail(str(err)) from err
    job = _ReplayJob(requests, outs, force, _show_progress(quiet) and len(paths) == 1)
    errors = 0
    try:
        with _terminate_as_interrupt():
            for i, outcome in _run_all(job, paths, jobs):
                if isinstance(outcome, WmrLimitError):
                    typer.echo(f"wmr-limit: error: {outcome}", err=True)
                    errors += 1
                elif not quiet:
                    typer.echo(summary(str(paths[i]), outcome, f"{outs[i]}/"))
    except KeyboardInterrupt:
        typer.echo("wmr-limit: interrupted; a run that had not finished left no output", err=True)
        raise typer.Exit(EXIT_INTERRUPTED) from None
    if errors:
        raise typer.Exit(EXIT_INPUT)


class _StatsJob:
    def __init__(self, requests: list[LogRequest]):
        self.requests = requests

    def __call__(self, i: int) -> dict[str, Any]:
        request = self.requests[i]
        if request.log.is_dir() and (request.log / "run.json").exists():
            return load_run(request.log).stats
        if request.log.is_dir() and (request.log / "stats.json").exists():
            load_run(request.log)  # raises: incomplete run
        return replay_request(request)[2]


@app.command()
def stats(
    items: Annotated[
        list[str],
        typer.Argument(
            metavar="RUN_OR_LOG...",
            help="Run folders (from replay) or logs (replayed in memory).",
            show_default=False,
        ),
    ],
    robot: RobotOption = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print the statistics as JSON.")] = False,
    as_markdown: Annotated[
        bool, typer.Option("--markdown", help="Print a Markdown table (CI job summaries).")
    ] = False,
    junit: Annotated[
        Path | None,
        typer.Option(
            "--junit",
            help="Also write JUnit XML to FILE (one test case per log).",
            show_default=False,
        ),
    ] = None,
    max_infeasible_fraction: Annotated[
        float | None,
        typer.Option(
            "--max-infeasible-fraction",
            help="Fail when more than F of the desired ticks are infeasible.",
            show_default=False,
        ),
    ] = None,
    max_limited_violations: Annotated[
        int,
        typer.Option(
            "--max-limited-violations",
            help="Fail when more ticks than N break a steering limit after limiting.",
        ),
    ] = 0,
    max_path_deviation: Annotated[
        float | None,
        typer.Option(
            "--max-path-deviation",
            help="Fail when the limited path leaves the desired one by more than M metres.",
            show_default=False,
        ),
    ] = None,
    state: StateOption = "sim",
    period: PeriodOption = None,
    cmd_topic: CmdTopicOption = None,
    state_topic: StateTopicOption = None,
    servo: ServoOption = "limited",
    method: MethodOption = "paper",
    strict: StrictOption = False,
    validate_crc: CrcOption = False,
    jobs: JobsOption = None,
) -> None:
    """Gate on limit-violation statistics: exit 0 when every threshold holds, 1 when one fails.

    Prints one row per log and a total. Exit 2 for a usage or input error.

    Example: wmr-limit stats fig9.wmr --max-limited-violations 0 --max-path-deviation 1.0 --junit stats.xml
    """
    if as_json and as_markdown:
        raise fail("choose one of --json and --markdown")
    try:
        paths = expand_stats_items(items)
        robot_model = resolve_robot(robot)
        options = _replay_options(period, state, servo, 0.5, method)
    except WmrLimitError as err:
        raise fail(str(err)) from err
    gate = Gate(max_infeasible_fraction, max_limited_violations, max_path_deviation)
    requests = [
        LogRequest(p, robot_model, options, cmd_topic, state_topic, strict, validate_crc)
        for p in paths
    ]
    rows: list[tuple[str, dict[str, Any], list[GateFailure]]] = []
    errors: list[tuple[str, str]] = []
    try:
        with _terminate_as_interrupt():
            for i, outcome in _run_all(_StatsJob(requests), paths, jobs):
                label = str(paths[i])
                if isinstance(outcome, WmrLimitError):
                    typer.echo(f"wmr-limit: error: {outcome}", err=True)
                    errors.append((label, str(outcome)))
                else:
                    rows.append((label, outcome, check_gates(outcome, gate)))
    except KeyboardInterrupt:
        typer.echo("wmr-limit: interrupted", err=True)
        raise typer.Exit(EXIT_INTERRUPTED) from None
    if as_json:
        document: Any = {label: s for label, s, _ in rows}
        typer.echo(json.dumps(document, indent=2))
    elif as_markdown:
        typer.echo(markdown_table(rows))
    elif rows:
        typer.echo(text_table(rows))
    if not as_json:  # with --json the warnings are in each log's statistics
        for label, log_stats, _ in rows:
            for warning in log_stats.get("warnings", []):
                warn(f"{label}: {warning}")
    failures = [f.message(label) for label, _, fs in rows for f in fs]
    for message in failures:
        typer.echo(f"wmr-limit: threshold failed: {message}", err=True)
    if junit is not None:
        from wmr_limit.io.atomic import atomic_write_text

        try:
            atomic_write_text(junit, junit_xml(rows, errors))
        except WmrLimitError as err:
            raise fail(str(err)) from err
    if errors:
        raise typer.Exit(EXIT_INPUT)
    if failures:
        raise typer.Exit(EXIT_THRESHOLD)


def expand_stats_items(items: Sequence[str]) -> list[Path]:
    """Run folders stay as they are; everything else is expanded like replay's LOG..."""
    paths: list[Path] = []
    for item in items:
        path = Path(item)
        if path.is_dir() and ((path / "run.json").exists() or (path / "stats.json").exists()):
            paths.append(path)
        else:
            paths.extend(expand_logs([item]))
    return paths


@app.command()
def plot(
    item: Annotated[
        Path,
        typer.Argument(
            metavar="RUN_OR_LOG",
            help="A run folder (from replay) or a log (replayed in memory).",
            show_default=False,
        ),
    ],
    output: Annotated[
        Path | None,
        typer.Option(
            "--output",
            "-o",
            help="Image file; PNG, SVG or PDF by suffix (default: <run>/fig9.png, or <stem>_fig9.png).",
            show_default=False,
        ),
    ] = None,
    region: Annotated[
        float | None,
        typer.Option(
            "--region",
            help="Instead, draw the feasible ICR region at time T (s): wheels, double wedges, valid border pieces, desired and chosen ICR.",
            show_default=False,
        ),
    ] = None,
    robot: RobotOption = None,
    state: StateOption = "sim",
    period: PeriodOption = None,
    cmd_topic: CmdTopicOption = None,
    state_topic: StateTopicOption = None,
    servo: ServoOption = "limited",
) -> None:
    """Draw the paper's Fig. 9: steering angle, rate and acceleration without (a) and with
    (b) limiting, limits as lines, and (c) the driven paths.

    Example: wmr-limit plot fig9.wmr -o fig9.png ; wmr-limit plot fig9.wmr --region 10.5
    """
    from wmr_limit import plotting
    from wmr_limit.run import region_at

    try:
        if item.is_dir() and (item / "stats.json").exists():
            run = load_run(item)
            trace = run.trace()
            robot_model = run.robot
            source: Literal["sim", "log"] = run.info["options"]["state_source"]
            default = item / ("fig9.png" if region is None else f"region_{region:g}.png")
        else:
            robot_model = resolve_robot(robot)
            options = _replay_options(period, state, servo, 0.5)
            request = LogRequest(item, robot_model, options, cmd_topic, state_topic)
            _, result, _ = replay_request(request)
            from wmr_limit.run import trace_frame

            trace = trace_frame(result)
            robot_model = result.robot
            source = options.state_source
            stem = item.name if item.is_dir() else item.stem
            default = Path(
                f"{stem}_fig9.png" if region is None else f"{stem}_region_{region:g}.png"
            )
        target = output if output is not None else default
        if region is None:
            figure = plotting.fig9(trace, robot_model, title=str(item))
        else:
            shape, step = region_at(trace, robot_model, region, source)
            figure = plotting.region_figure(robot_model, shape, step)
        plotting.save_figure(figure, target)
    except WmrLimitError as err:
        raise fail(str(err)) from err
    typer.echo(f"wrote {target}")


class _CompareJob:
    """Picklable work item for --jobs: replay log i with every method."""

    def __init__(self, requests: list[LogRequest], methods: list[str], keep_traces: bool):
        self.requests = requests
        self.methods = methods
        self.keep_traces = keep_traces

    def __call__(self, i: int) -> list[tuple[str, dict[str, Any], Any]]:
        from dataclasses import replace

        from wmr_limit.run import trace_frame

        out = []
        for method in self.methods:
            request = self.requests[i]
            request = replace(request, options=replace(request.options, method=method))
            _, result, stats = replay_request(request)
            out.append((method, stats, trace_frame(result) if self.keep_traces else None))
        return out


@app.command()
def compare(
    logs: Annotated[
        list[str],
        typer.Argument(
            help="Logs: .mcap, .csv, rosbag2 folders, globs or folders of logs.", show_default=False
        ),
    ],
    methods: Annotated[
        str,
        typer.Option(
            "--methods",
            help="Comma-separated methods to compare (paper, setpoint, per-wheel, axis, none).",
        ),
    ] = "paper,setpoint,per-wheel,axis,none",
    output: Annotated[
        Path | None,
        typer.Option(
            "--output",
            "-o",
            help="Also draw them side by side (steering rate per method, paths): PNG, SVG or PDF; with several logs, the first log.",
            show_default=False,
        ),
    ] = None,
    as_json: Annotated[
        bool, typer.Option("--json", help="Print the statistics as JSON (log -> method -> stats).")
    ] = False,
    as_markdown: Annotated[
        bool, typer.Option("--markdown", help="Print a Markdown table.")
    ] = False,
    robot: RobotOption = None,
    state: StateOption = "sim",
    period: PeriodOption = None,
    cmd_topic: CmdTopicOption = None,
    state_topic: StateTopicOption = None,
    servo: ServoOption = "limited",
    jobs: JobsOption = None,
) -> None:
    """Run several limiting methods on the same logs and print one table: violations,
    modified ticks, command deviation, slip, path deviation, time per tick.

    Example: wmr-limit compare sample_logs/fig9.mcap --methods paper,setpoint,per-wheel -o compare.png
    """
    from wmr_limit.methods import METHODS
    from wmr_limit.report import COMPARE_COLUMNS, compare_rows, format_table

    if as_json and as_markdown:
        raise fail("choose one of --json and --markdown")
    chosen = [m.strip() for m in methods.split(",") if m.strip()]
    unknown = [m for m in chosen if m not in METHODS]
    if unknown or not chosen:
        raise fail(
            f"--methods: unknown method(s) {', '.join(unknown) or '(none given)'}; choose from {', '.join(METHODS)}"
        )
    try:
        paths = expand_logs(logs)
        robot_model = resolve_robot(robot)
        options = _replay_options(period, state, servo, 0.5)
    except WmrLimitError as err:
        raise fail(str(err)) from err
    requests = [LogRequest(p, robot_model, options, cmd_topic, state_topic) for p in paths]
    runs: list[tuple[str, str, dict[str, Any]]] = []
    traces: dict[str, Any] = {}
    errors = 0
    job = _CompareJob(requests, chosen, keep_traces=output is not None)
    try:
        with _terminate_as_interrupt():
            for i, outcome in _run_all(job, paths, jobs):
                if isinstance(outcome, WmrLimitError):
                    typer.echo(f"wmr-limit: error: {outcome}", err=True)
                    errors += 1
                    continue
                for method, method_stats, trace in outcome:
                    runs.append((str(paths[i]), method, method_stats))
                    if i == 0 and trace is not None:
                        traces[method] = trace
    except KeyboardInterrupt:
        typer.echo("wmr-limit: interrupted", err=True)
        raise typer.Exit(EXIT_INTERRUPTED) from None
    if as_json:
        document: dict[str, dict[str, Any]] = {}
        for label, method, method_stats in runs:
            document.setdefault(label, {})[method] = method_stats
        typer.echo(json.dumps(document, indent=2))
    elif runs:
        typer.echo(format_table(COMPARE_COLUMNS, compare_rows(runs), markdown=as_markdown, left=2))
    if output is not None and traces:
        from wmr_limit import plotting

        try:
            plotting.save_figure(
                plotting.compare_figure(traces, robot_model, title=str(paths[0])), output
            )
        except WmrLimitError as err:
            raise fail(str(err)) from err
        typer.echo(f"wrote {output}", err=as_json)
    if errors:
        raise typer.Exit(EXIT_INPUT)


@app.command()
def info(
    log: Annotated[
        Path, typer.Argument(help="A log: .mcap, .csv or rosbag2 folder.", show_default=False)
    ],
    robot: RobotOption = None,
    cmd_topic: CmdTopicOption = None,
    state_topic: StateTopicOption = None,
) -> None:
    """Show what a log holds: format, topics, message types and counts, rates, duration,
    joint names, and which of them the robot config would use.

    Example: wmr-limit info my_bag/ --robot my_robot.toml
    """
    from wmr_limit.describe import describe_log

    try:
        typer.echo(describe_log(log, resolve_robot(robot), cmd_topic, state_topic))
    except WmrLimitError as err:
        raise fail(str(err)) from err


@app.command(name="robot")
def robot_command(robot: RobotOption = None) -> None:
    """Print a robot description as TOML, to start a config from.

    Without --robot it prints the built-in default, the paper's platform. With --robot it
    validates FILE and prints it resolved (per-wheel overrides applied, defaults filled in).

    Example: wmr-limit robot > my_robot.toml
    """
    try:
        typer.echo(robot_to_toml(resolve_robot(robot)), nl=False)
    except WmrLimitError as err:
        raise fail(str(err)) from err


@app.command()
def sample(
    out: Annotated[
        Path, typer.Option("--out", "-o", help="Folder to write the sample logs into.")
    ] = Path("sample_logs"),
) -> None:
    """Regenerate the shipped sample logs (fig9.mcap, fig9_ros2.mcap, fig9.csv), byte for byte.

    Example: wmr-limit sample --out /tmp/samples && cmp /tmp/samples/fig9.mcap sample_logs/fig9.mcap
    """
    from wmr_limit.samples import write_samples

    try:
        for path in write_samples(out):
            typer.echo(f"wrote {path}")
    except WmrLimitError as err:
        raise fail(str(err)) from err


def main() -> None:
    """Console-script entry point."""
    try:
        app()
    except SystemExit as done:
        if done.code != EXIT_INTERRUPTED:
            raise
        # Interrupted, and handled: outputs are cleaned up.  Exit now with 130, because
        # CPython may otherwise turn it into death by SIGINT at shutdown: an interrupt that
        # landed inside an exec() of a string (dataclasses does that while a module is
        # imported) marks itself unhandled even once caught, and `python -m` obeys the mark.
        _end_children()  # os._exit skips multiprocessing's own clean-up of them
        for stream in (sys.stdout, sys.stderr):
            with suppress(OSError, ValueError):
                stream.flush()
        os._exit(EXIT_INTERRUPTED)


if __name__ == "__main__":
    main()
