"""``wmr-limit``: parse, call the library, map its errors to messages and exit codes.

Exit codes:

* 0 success;
* 1 a ``stats`` threshold failed;
* 2 a usage, input or file-system error: a :class:`~wmr_limit.errors.WmrLimitError` or an
  :class:`OSError` (full or read-only disk, permissions, standard output on a full device),
  printed as one line ``wmr-limit: error: <path>: <what>; <what to do>``, no traceback;
* 70 an internal error, a bug (``EX_SOFTWARE``): one line ``wmr-limit: internal error: ...``
  saying where to report it; ``--debug`` or ``WMR_LIMIT_DEBUG=1`` prints the traceback too;
* 130 interrupted (Ctrl-C, SIGTERM);
* 141 standard output closed early (``wmr-limit replay DIR | head -1``): the work stops as
  if interrupted, quietly, with the status of a process ended by SIGPIPE.
"""

from __future__ import annotations

import dataclasses
import errno
import gc
import json
import os
import re
import signal
import sys
import traceback
from collections.abc import Callable, Iterator
from contextlib import contextmanager, suppress
from pathlib import Path
from typing import Any, TypeVar

import typer
from typer.core import TyperGroup

import wmr_limit
from wmr_limit import batch
from wmr_limit.batch import LogRequest
from wmr_limit.errors import ConfigError, WmrLimitError
from wmr_limit.io.atomic import os_error_message, output_file
from wmr_limit.io.csv_log import CsvOptions
from wmr_limit.methods import METHODS, Method
from wmr_limit.pilot import PilotMode
from wmr_limit.replay import ReplayOptions, StateSource
from wmr_limit.report import (
    Gate,
    StatsRow,
    check_gates,
    junit_xml,
    markdown_table,
    summary,
    text_table,
)
from wmr_limit.robot import Robot, load_robot, paper_robot, robot_to_toml
from wmr_limit.servo import ServoConfig, ServoKind
from wmr_limit.stats import LogStats
from wmr_limit.urls import Url, location
from wmr_limit_cli import options as opt
from wmr_limit_cli.options import FLAGS

EXIT_OK = 0
EXIT_THRESHOLD = 1
EXIT_INPUT = 2
EXIT_INTERNAL = 70  # EX_SOFTWARE (sysexits.h)
EXIT_INTERRUPTED = 130
EXIT_BROKEN_PIPE = 128 + 13  # as a process ended by SIGPIPE

DEBUG_VARIABLE = "WMR_LIMIT_DEBUG"
STDOUT = "-"
"""The name that means standard output for ``--junit`` and ``plot -o``."""

# Exceptions of the command-line framework itself (usage errors, exits): never ours to map.
_FRAMEWORK_ERRORS: tuple[type[BaseException], ...] = (
    typer.Exit,
    typer.Abort,
    next((c for c in typer.BadParameter.__mro__ if c.__name__ == "ClickException"), typer.Exit),
)


T = TypeVar("T")


@contextmanager
def ending(outcomes: Iterator[T]) -> Iterator[Iterator[T]]:
    """The block's iterator of outcomes, closed when the block ends: leaving early (a broken
    pipe, an interrupt) ends the work still going (:func:`wmr_limit.batch.run_parallel`)."""
    try:
        yield outcomes
    finally:
        close = getattr(outcomes, "close", None)
        if close is not None:
            close()


class StreamError(Exception):
    """Writing to standard output failed (``err``: the OSError)."""

    def __init__(self, err: OSError) -> None:
        super().__init__(str(err))
        self.err = err


def say(text: str = "", *, nl: bool = True) -> None:
    """Print ``text`` on standard output (a failed write is a :class:`StreamError`)."""
    try:
        typer.echo(text, nl=nl)
    except OSError as err:
        raise StreamError(err) from err


def _silence_stdout() -> None:
    """Point standard output at the null device, so that nothing written or flushed later
    (at exit) fails again and prints a second message."""
    with suppress(OSError, ValueError, AttributeError):
        null = os.open(os.devnull, os.O_WRONLY)
        try:
            os.dup2(null, sys.stdout.fileno())
        finally:
            os.close(null)


def _report_to() -> str:
    """Where to report a bug: the package's issue tracker, if its metadata names one."""
    from importlib import metadata

    with suppress(metadata.PackageNotFoundError):
        urls = metadata.metadata("wmr-limit").get_all("Project-URL") or []
        for entry in sorted(urls, key=lambda u: not re.search(r"issue|bug|tracker", u, re.I)):
            return f"at {entry.split(',', 1)[-1].strip()}"
    return "to the wmr-limit developers (the project's issue tracker)"


class _Cli(TyperGroup):
    """The command group, mapping what escapes a command to a message and an exit code."""

    def invoke(self, ctx: Any) -> Any:  # the framework's Context (typer's or click's)
        try:
            return super().invoke(ctx)
        except _FRAMEWORK_ERRORS:
            raise
        except KeyboardInterrupt:
            # A command without a note of its own (:func:`interruptible`): the same line as
            # the others (the framework exits 130 without a word).
            typer.echo("wmr-limit: interrupted", err=True)
            raise typer.Exit(EXIT_INTERRUPTED) from None
        except StreamError as caught:
            _silence_stdout()
            if caught.err.errno == errno.EPIPE:
                raise typer.Exit(EXIT_BROKEN_PIPE) from None
            raise fail(os_error_message(caught.err, "standard output")) from None
        except WmrLimitError as err:
            raise fail(err) from err
        except OSError as err:
            if err.errno == errno.EPIPE:
                _silence_stdout()
                raise typer.Exit(EXIT_BROKEN_PIPE) from None
            raise fail(os_error_message(err)) from err
        except MemoryError as err:
            raise fail(
                "out of memory; replay fewer ticks at once (a longer --period, a shorter log)"
                " or run fewer --jobs"
            ) from err
        except Exception as err:
            debug = bool(ctx.params.get("debug")) or bool(os.environ.get(DEBUG_VARIABLE))
            if debug:
                traceback.print_exc(file=sys.stderr)
            first = str(err).splitlines()[0] if str(err) else ""
            typer.echo(
                f"wmr-limit: internal error: {type(err).__name__}: {first} (a bug in"
                f" wmr-limit {wmr_limit.__version__}, not in the input); please report it"
                f" {_report_to()} with the command line"
                + ("" if debug else f" and what {DEBUG_VARIABLE}=1 (or --debug) prints"),
                err=True,
            )
            raise typer.Exit(EXIT_INTERNAL) from err


app = typer.Typer(
    cls=_Cli,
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


def message(err: WmrLimitError) -> str:
    """The error as this CLI says it: the library's option names as its flags."""
    text = str(err)
    if isinstance(err, ConfigError) and err.path is None and err.key in FLAGS:
        text = f"{FLAGS[err.key]} {err.message}"
    return re.sub(r"`(\w+)`", lambda name: FLAGS.get(name[1], name[0]), text)


def error(err: WmrLimitError | str) -> None:
    text = err if isinstance(err, str) else message(err)
    typer.echo(f"wmr-limit: error: {text}", err=True)


def fail(err: WmrLimitError | str) -> typer.Exit:
    """Print ``err`` as one line on stderr and return the Exit (code 2) to raise."""
    error(err)
    return typer.Exit(EXIT_INPUT)


@contextmanager
def interruptible(note: str = "") -> Iterator[None]:
    """A KeyboardInterrupt (Ctrl-C, or SIGTERM in a batch) in the block: say so, exit 130."""
    try:
        yield
    except KeyboardInterrupt:
        typer.echo(f"wmr-limit: interrupted{note}", err=True)
        raise typer.Exit(EXIT_INTERRUPTED) from None


def resolve_robot(
    path: Path | None,
    kx: float | None = None,
    ky: float | None = None,
    kyaw: float | None = None,
    *,
    joint_prefix: str | None = None,
) -> Robot:
    """The robot from ``--robot FILE``, or the paper's platform; ``--pilot-k*`` replace its
    ``[pilot]`` gains and ``--joint-prefix`` its joint_prefix (validated: a ConfigError names
    the option)."""
    robot = paper_robot() if path is None else load_robot(path)
    if joint_prefix is not None:
        robot = dataclasses.replace(robot, joint_prefix=joint_prefix)
    given = {k: v for k, v in (("kx", kx), ("ky", ky), ("kyaw", kyaw)) if v is not None}
    if not given:
        return robot
    return dataclasses.replace(robot, pilot=dataclasses.replace(robot.pilot, **given))


def note(text: str) -> None:
    typer.echo(f"wmr-limit: note: {text}", err=True)


def find_logs(items: list[str], *, runs: bool = False) -> list[Path | Url]:
    """:func:`wmr_limit.batch.find_logs` (or ``find_runs_or_logs``), saying on stderr what
    folders of logs skip."""
    skipped: list[str] = []
    found = (batch.find_runs_or_logs if runs else batch.find_logs)(items, skipped=skipped)
    for line in skipped:
        note(line)
    return found


def run_note(folder: Path) -> str | None:
    """The note run.json has on commands.mcap (an input format wmr-limit does not write)."""
    try:
        info = json.loads((folder / "run.json").read_text(encoding="utf-8"))
        text = info["commands_mcap"]["note"]
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return text if isinstance(text, str) else None


def csv_options(columns: str | None, time_unit: str | None) -> CsvOptions | None:
    """``--columns`` and ``--time-unit`` (ConfigError when malformed); None when neither."""
    if columns is None and time_unit is None:
        return None
    return CsvOptions.parse(columns, time_unit)


def replay_options(
    period: float | None,
    state: StateSource,
    servo: ServoKind,
    timeout: float = 0.5,
    method: Method = Method.PAPER,
    pilot: PilotMode = PilotMode.TRACK,
) -> ReplayOptions:
    options = ReplayOptions(
        period=period,
        state_source=state,
        servo=ServoConfig(kind=servo),
        command_timeout=timeout,
        method=method,
        pilot=pilot,
    )
    options.validate()
    return options


@app.callback()
def _root(version: opt.Version = False, debug: opt.Debug = False) -> None:
    """Feasible drive commands for wheeled mobile robots with steered wheels."""


def interactive(quiet: bool = False) -> bool:
    """Whether to draw progress: on a terminal, not in CI, not with --quiet."""
    return not quiet and sys.stderr.isatty() and not os.environ.get("CI")


def require_scheduler(scheduler: str | None) -> None:
    """With --scheduler, check that Dask is installed (a one-line error, exit 2, if not)."""
    if scheduler is not None:
        from wmr_limit.fleet import require_dask

        try:
            require_dask()
        except WmrLimitError as err:
            raise fail(err) from err


@contextmanager
def batch_errors() -> Iterator[None]:
    """An error of the whole batch (the cluster cannot be reached), as opposed to one log's,
    which is a result: one line, exit 2."""
    try:
        yield
    except WmrLimitError as err:
        raise fail(err) from err


def check_output(target: Path, option: str, inputs: list[Path], robot: Path | None = None) -> Path:
    """The path to write an output file to (symbolic links resolved), after refusing one
    that is an input or not a regular file (:func:`~wmr_limit.io.atomic.output_file`)."""
    protected = batch.input_paths(inputs) + ([robot] if robot is not None else [])
    return output_file(target, inputs=protected, option=option)


@contextmanager
def progress_bar(label: str | None) -> Iterator[Callable[[int, int], None] | None]:
    """A progress bar on stderr, fed by the callback this yields; None without a label."""
    if label is None:
        yield None
        return
    with typer.progressbar(length=1, label=label, file=sys.stderr) as bar:

        def tick(done: int, total: int) -> None:
            bar.length = total
            bar.update(done - bar.pos)

        yield tick


@app.command()
def replay(
    logs: opt.Logs,
    robot: opt.Robot = None,
    out: opt.RunOut = None,
    state: opt.State = StateSource.SIM,
    period: opt.Period = None,
    cmd_topic: opt.CmdTopic = None,
    state_topic: opt.StateTopic = None,
    joint_prefix: opt.JointPrefix = None,
    columns: opt.Columns = None,
    time_unit: opt.TimeUnit = None,
    servo: opt.Servo = ServoKind.LIMITED,
    method: opt.MethodChoice = Method.PAPER,
    pilot: opt.Pilot = PilotMode.TRACK,
    pilot_kx: opt.PilotKx = None,
    pilot_ky: opt.PilotKy = None,
    pilot_kyaw: opt.PilotKyaw = None,
    timeout: opt.Timeout = 0.5,
    force: opt.Force = False,
    strict: opt.Strict = False,
    validate_crc: opt.Crc = False,
    jobs: opt.Jobs = None,
    scheduler: opt.Scheduler = None,
    quiet: opt.Quiet = False,
) -> None:
    """Replay logs through the limiter and write run folders.

    Each run folder gets commands.csv and commands.mcap (the optimized commands; for a .wpilog
    also commands.wpilog), trace.csv (one row per tick), stats.json and run.json. Prints a
    short summary per log.

    Example: wmr-limit replay sample_logs/fig9.mcap --out fig9.wmr
    """
    if out is not None and str(out) == STDOUT:
        raise fail("--out -: a run folder cannot go to standard output; give a folder")
    require_scheduler(scheduler)
    try:
        paths = find_logs(logs)
        model = resolve_robot(robot, pilot_kx, pilot_ky, pilot_kyaw, joint_prefix=joint_prefix)
        options = replay_options(period, state, servo, timeout, method, pilot)
        csv = csv_options(columns, time_unit)
        requests = [
            LogRequest(p, model, options, cmd_topic, state_topic, strict, validate_crc, csv)
            for p in paths
        ]
        outs = batch.out_dirs(paths, None if out is None else location(out))
    except WmrLimitError as err:
        raise fail(err) from err
    show = interactive(quiet) and (len(paths) == 1 or scheduler is not None)
    errors = 0
    inputs = [robot] if robot is not None else []
    with (
        interruptible("; a run that had not finished left no output, an earlier run as it was"),
        batch_errors(),
    ):
        if scheduler is None:
            label = f"replay {paths[0].name}"
        else:
            label = f"replay {len(paths)} logs on {scheduler}"
        with progress_bar(label if show else None) as tick:
            outcomes = batch.replay_all(
                requests,
                outs,
                force=force,
                jobs=jobs,
                progress=tick if scheduler is None else None,
                inputs=inputs,
                scheduler=scheduler,
                task_progress=tick if scheduler is not None else None,
            )
            if tick is not None:  # done with the bar before the summaries
                outcomes = iter(list(outcomes))
        with ending(outcomes):
            for path, folder, outcome in zip(paths, outs, outcomes, strict=True):
                if isinstance(outcome, WmrLimitError):
                    error(outcome)
                    errors += 1
                elif not quiet:
                    say(summary(str(path), outcome, f"{folder}/"))
                    written = run_note(folder) if isinstance(folder, Path) else None
                    if written is not None:
                        say(f"  note: {written}")
    if errors:
        raise typer.Exit(EXIT_INPUT)


@app.command()
def stats(
    items: opt.RunsOrLogs,
    robot: opt.Robot = None,
    as_json: opt.StatsJson = False,
    as_markdown: opt.StatsMarkdown = False,
    junit: opt.Junit = None,
    max_infeasible_fraction: opt.MaxInfeasibleFraction = None,
    max_limited_violations: opt.MaxLimitedViolations = 0,
    max_path_deviation: opt.MaxPathDeviation = None,
    state: opt.State = StateSource.SIM,
    period: opt.Period = None,
    cmd_topic: opt.CmdTopic = None,
    state_topic: opt.StateTopic = None,
    joint_prefix: opt.JointPrefix = None,
    columns: opt.Columns = None,
    time_unit: opt.TimeUnit = None,
    servo: opt.Servo = ServoKind.LIMITED,
    method: opt.MethodChoice = Method.PAPER,
    pilot: opt.Pilot = PilotMode.TRACK,
    pilot_kx: opt.PilotKx = None,
    pilot_ky: opt.PilotKy = None,
    pilot_kyaw: opt.PilotKyaw = None,
    strict: opt.Strict = False,
    validate_crc: opt.Crc = False,
    jobs: opt.Jobs = None,
    scheduler: opt.Scheduler = None,
    table: opt.Table = None,
    report: opt.Report = None,
) -> None:
    """Gate on limit-violation statistics: exit 0 when every threshold holds, 1 when one fails.

    Prints one row per log and a total. Exit 2 for a usage or input error. With --table and
    --report, also the fleet report: one row per log, and a summary with the worst logs first.

    Example: wmr-limit stats fig9.wmr --max-limited-violations 0 --max-path-deviation 1.0 --junit stats.xml
    """
    junit_stdout = junit is not None and str(junit) == STDOUT
    if sum([as_json, as_markdown, junit_stdout]) > 1:
        raise fail("choose one of --json, --markdown and --junit - (each uses standard output)")
    if as_json and as_markdown:
        raise fail("choose one of --json and --markdown")
    require_scheduler(scheduler)
    try:
        paths = find_logs(items, runs=True)
        local = [p for p in paths if isinstance(p, Path)]  # (what a URL names is not here)
        if junit is not None and not junit_stdout:
            junit = check_output(junit, "junit", local, robot)
        if table is not None:
            table = check_output(table, "table", local, robot)
        if report is not None:
            report = check_output(report, "report", local, robot)
        model = resolve_robot(robot, pilot_kx, pilot_ky, pilot_kyaw, joint_prefix=joint_prefix)
        options = replay_options(period, state, servo, method=method, pilot=pilot)
        csv = csv_options(columns, time_unit)
    except WmrLimitError as err:
        raise fail(err) from err
    requests = [
        LogRequest(p, model, options, cmd_topic, state_topic, strict, validate_crc, csv)
        for p in paths
    ]
    gate = Gate(max_infeasible_fraction, max_limited_violations, max_path_deviation)
    rows: list[StatsRow] = []
    errors: list[tuple[str, str]] = []
    in_order: list[tuple[str, LogStats | str]] = []  # for the fleet report
    show = interactive() and scheduler is not None
    with progress_bar(f"stats of {len(paths)} logs on {scheduler}" if show else None) as tick:
        outcomes = batch.stats_all(requests, jobs=jobs, scheduler=scheduler, task_progress=tick)
        if tick is not None:  # done with the bar before the table
            with interruptible(), batch_errors():
                outcomes = iter(list(outcomes))
    with interruptible(), batch_errors(), ending(outcomes) as outcomes:
        for path, outcome in zip(paths, outcomes, strict=True):
            if isinstance(outcome, WmrLimitError):
                error(outcome)
                errors.append((str(path), message(outcome)))
                in_order.append((str(path), message(outcome)))
            else:
                rows.append((str(path), outcome, check_gates(outcome, gate)))
                in_order.append((str(path), outcome))
    if as_json:
        say(json.dumps({label: s for label, s, _ in rows}, indent=2))
    elif as_markdown:
        say(markdown_table(rows))
    elif junit_stdout:
        say(junit_xml(rows, errors), nl=False)
    elif rows:
        say(text_table(rows))
    if not as_json:  # with --json the warnings are in each log's statistics
        for label, log_stats, _ in rows:
            for warning in log_stats.get("warnings", []):
                typer.echo(f"wmr-limit: warning: {label}: {warning}", err=True)
    failures = [f.message(label) for label, _, fs in rows for f in fs]
    for failure in failures:
        typer.echo(f"wmr-limit: threshold failed: {failure}", err=True)
    if junit is not None and not junit_stdout:
        from wmr_limit.io.atomic import atomic_write_text

        try:
            atomic_write_text(junit, junit_xml(rows, errors))
        except WmrLimitError as err:
            raise fail(err) from err
    if table is not None or report is not None:
        write_fleet_report(in_order, gate, table, report, quiet=as_json)
    if errors:
        raise typer.Exit(EXIT_INPUT)
    if failures:
        raise typer.Exit(EXIT_THRESHOLD)


@app.command()
def plot(
    item: opt.RunOrLog,
    output: opt.Image = None,
    region: opt.RegionTime = None,
    robot: opt.Robot = None,
    state: opt.State = StateSource.SIM,
    period: opt.Period = None,
    cmd_topic: opt.CmdTopic = None,
    state_topic: opt.StateTopic = None,
    joint_prefix: opt.JointPrefix = None,
    columns: opt.Columns = None,
    time_unit: opt.TimeUnit = None,
    servo: opt.Servo = ServoKind.LIMITED,
    pilot: opt.Pilot = PilotMode.TRACK,
    pilot_kx: opt.PilotKx = None,
    pilot_ky: opt.PilotKy = None,
    pilot_kyaw: opt.PilotKyaw = None,
) -> None:
    """Draw the paper's Fig. 9: steering angle, rate and acceleration without (a) and with
    (b) limiting, limits as lines, and (c) the driven paths.

    Example: wmr-limit plot fig9.wmr -o fig9.png ; wmr-limit plot fig9.wmr --region 10.5
    """
    from wmr_limit import plotting
    from wmr_limit.run import load_run, region_at

    name = "fig9.png" if region is None else f"region_{region:g}.png"
    try:
        if output is not None and str(output) != STDOUT:
            check_output(output, "output", [item], robot)  # before the work
        if batch.is_run_folder(item):
            run = load_run(item)
            trace, model, source = run.trace(), run.robot, run.info["options"]["state_source"]
            default = item / name
        else:
            options = replay_options(period, state, servo, pilot=pilot)
            model = resolve_robot(robot, pilot_kx, pilot_ky, pilot_kyaw, joint_prefix=joint_prefix)
            request = LogRequest(
                item,
                model,
                options,
                cmd_topic,
                state_topic,
                csv_options=csv_options(columns, time_unit),
            )
            _, result, _ = batch.replay_request(request)
            trace, model, source = result.trace, result.robot, options.state_source
            default = Path(f"{item.name if item.is_dir() else item.stem}_{name}")
        target = output if output is not None else default
        to_stdout = str(target) == STDOUT
        if not to_stdout:
            check_output(target, "output", [item], robot)
        if region is None:
            figure = plotting.fig9(trace, model, title=str(item))
        else:
            figure = plotting.region_figure(model, *region_at(trace, model, region, source))
        if to_stdout:
            stream = typer.get_binary_stream("stdout")
            try:
                plotting.save_figure(figure, stream)
                stream.flush()
            except OSError as err:
                raise StreamError(err) from err
            return
        plotting.save_figure(figure, target)
    except WmrLimitError as err:
        raise fail(err) from err
    say(f"wrote {target}")


def write_fleet_report(
    outcomes: list[tuple[str, LogStats | str]],
    gate: Gate,
    table: Path | None,
    report: Path | None,
    *,
    quiet: bool,
) -> None:
    """--table and --report: write them, and say so on stderr (stdout holds the table)."""
    from wmr_limit import fleet_report

    try:
        frame = fleet_report.stats_table(outcomes, gate)
        written: list[Path] = []
        if table is not None:
            fleet_report.write_table(frame, table)
            written.append(table)
        if report is not None:
            written += fleet_report.write_report(frame, report, gate=gate)
    except WmrLimitError as err:
        raise fail(err) from err
    if not quiet:
        for path in written:
            typer.echo(f"wrote {path}", err=True)


def parse_methods(text: str) -> list[Method]:
    """``paper,setpoint`` to methods; a usage error names any unknown one."""
    names = [name.strip() for name in text.split(",") if name.strip()]
    unknown = [name for name in names if name not in METHODS]
    if unknown or not names:
        raise fail(
            f"--methods: unknown method(s) {', '.join(unknown) or '(none given)'}; choose from {', '.join(METHODS)}"
        )
    return [Method(name) for name in names]


@app.command()
def compare(
    logs: opt.Logs,
    methods: opt.Methods = "paper,setpoint,per-wheel,axis,none",
    output: opt.CompareImage = None,
    as_json: opt.CompareJson = False,
    as_markdown: opt.CompareMarkdown = False,
    robot: opt.Robot = None,
    state: opt.State = StateSource.SIM,
    period: opt.Period = None,
    cmd_topic: opt.CmdTopic = None,
    state_topic: opt.StateTopic = None,
    joint_prefix: opt.JointPrefix = None,
    columns: opt.Columns = None,
    time_unit: opt.TimeUnit = None,
    servo: opt.Servo = ServoKind.LIMITED,
    pilot: opt.Pilot = PilotMode.TRACK,
    pilot_kx: opt.PilotKx = None,
    pilot_ky: opt.PilotKy = None,
    pilot_kyaw: opt.PilotKyaw = None,
    jobs: opt.Jobs = None,
    scheduler: opt.Scheduler = None,
) -> None:
    """Run several limiting methods on the same logs and print one table: violations,
    modified ticks, command deviation, slip, path deviation, time per tick.

    Example: wmr-limit compare sample_logs/fig9.mcap --methods paper,setpoint,per-wheel -o compare.png
    """
    from wmr_limit.report import COMPARE_COLUMNS, compare_rows, format_table

    if as_json and as_markdown:
        raise fail("choose one of --json and --markdown")
    chosen = parse_methods(methods)
    if output is not None and str(output) == STDOUT:
        raise fail(
            "-o -: compare prints its table on standard output; give an image file for the figure"
        )
    require_scheduler(scheduler)
    try:
        paths = find_logs(logs)
        if output is not None:
            check_output(output, "output", [p for p in paths if isinstance(p, Path)], robot)
        model = resolve_robot(robot, pilot_kx, pilot_ky, pilot_kyaw, joint_prefix=joint_prefix)
        options = replay_options(period, state, servo, pilot=pilot)
        csv = csv_options(columns, time_unit)
    except WmrLimitError as err:
        raise fail(err) from err
    requests = [
        LogRequest(p, model, options, cmd_topic, state_topic, csv_options=csv) for p in paths
    ]
    done: list[tuple[str, list[batch.MethodRun]]] = []
    traces: dict[str, Any] = {}  # the first log's, for the figure
    show = interactive() and scheduler is not None
    with progress_bar(f"compare {len(paths)} logs on {scheduler}" if show else None) as tick:
        outcomes = batch.compare_all(
            requests,
            chosen,
            keep_traces=output is not None,
            jobs=jobs,
            scheduler=scheduler,
            task_progress=tick,
        )
        if tick is not None:  # done with the bar before the table
            with interruptible(), batch_errors():
                outcomes = iter(list(outcomes))
    with interruptible(), batch_errors(), ending(outcomes):
        for i, (path, outcome) in enumerate(zip(paths, outcomes, strict=True)):
            if isinstance(outcome, WmrLimitError):
                error(outcome)
                continue
            done.append((str(path), outcome))
            if i == 0:
                traces = {str(r.method): r.trace for r in outcome if r.trace is not None}
    if as_json:
        document = {log: {str(r.method): r.stats for r in runs} for log, runs in done}
        say(json.dumps(document, indent=2))
    elif done:
        rows = compare_rows([(log, str(r.method), r.stats) for log, runs in done for r in runs])
        say(format_table(COMPARE_COLUMNS, rows, markdown=as_markdown, left=2))
    if output is not None and traces:
        from wmr_limit import plotting

        try:
            figure = plotting.compare_figure(traces, model, title=str(paths[0]))
            plotting.save_figure(figure, output)
        except WmrLimitError as err:
            raise fail(err) from err
        if as_json:
            typer.echo(f"wrote {output}", err=True)
        else:
            say(f"wrote {output}")
    if len(done) < len(paths):
        raise typer.Exit(EXIT_INPUT)


@app.command()
def info(
    log: opt.Log,
    robot: opt.Robot = None,
    cmd_topic: opt.CmdTopic = None,
    state_topic: opt.StateTopic = None,
    joint_prefix: opt.JointPrefix = None,
    columns: opt.Columns = None,
    time_unit: opt.TimeUnit = None,
) -> None:
    """Show what a log holds: format, topics, message types and counts, rates, duration,
    joint names, and which of them the robot config would use.

    Example: wmr-limit info my_bag/ --robot my_robot.toml
    """
    from wmr_limit.describe import describe_log

    try:
        csv = csv_options(columns, time_unit)
        model = resolve_robot(robot, joint_prefix=joint_prefix)
        text = describe_log(log, model, cmd_topic, state_topic, csv)
    except WmrLimitError as err:
        raise fail(err) from err
    say(text)


@app.command(name="robot")
def robot_command(robot: opt.Robot = None, source: opt.RobotFrom = None) -> None:
    """Print a robot description as TOML, to start a config from.

    Without --robot it prints the built-in default, the paper's platform. With --robot it
    validates FILE and prints it resolved (per-wheel overrides applied, defaults filled in).
    With --from it writes one from a URDF or a PathPlanner settings.json: what the file does
    not give (steering acceleration, the period, ...) gets a placeholder and a note, on
    stderr and as a # note: line at the top of the TOML.

    Example: wmr-limit robot > my_robot.toml ; wmr-limit robot --from robot.urdf > my_robot.toml
    """
    if robot is not None and source is not None:
        raise fail("choose one of --robot and --from")
    try:
        if source is None:
            text = robot_to_toml(resolve_robot(robot))
        else:
            from wmr_limit.io.robot_import import import_robot, imported_robot_toml

            imported = import_robot(source)
            for line in imported.notes:
                note(line)
            text = imported_robot_toml(imported, source)
    except WmrLimitError as err:
        raise fail(err) from err
    say(text, nl=False)


@app.command()
def sample(out: opt.SampleOut = Path("sample_logs")) -> None:
    """Regenerate the shipped sample logs (fig9.mcap, fig9_ros2.mcap, fig9.csv), byte for byte.

    Example: wmr-limit sample --out /tmp/samples && cmp /tmp/samples/fig9.mcap sample_logs/fig9.mcap
    """
    from wmr_limit.samples import write_samples

    try:
        for path in write_samples(out):
            say(f"wrote {path}")
    except WmrLimitError as err:
        raise fail(err) from err


def main() -> None:
    """Console-script entry point."""
    try:
        # SIGTERM (a CI job's timeout, systemd, kill) unwinds as Ctrl-C does, in every
        # command: atomic writes remove their temporary files, runs their staged ones.
        with batch.interrupts_not_swallowed(), batch.sigterm_as_interrupt():
            app()
    except SystemExit as done:
        if done.code not in (EXIT_INTERRUPTED, EXIT_BROKEN_PIPE):
            raise
        code = done.code
    else:
        return
    # Interrupted (or cut off by a closed pipe) and handled (outputs cleaned up, workers
    # ended); exit at once.  os._exit, because a normal exit may turn into death by SIGINT:
    # in CPython an interrupt that landed inside an exec() of a string (dataclasses does
    # that while a module is imported) marks itself unhandled even once caught, and the
    # interpreter obeys that mark at exit; nothing resets it.  And the exit handlers of a
    # process pool whose workers were ended fail noisily.  Only here, out of the except
    # block: the exception's traceback held the frames of a with-block that the interrupt
    # cut short in its __enter__ (its generator suspended, its clean-up not run); with them
    # freed (and the collector for cycles) that generator is closed and cleans up.  A
    # further Ctrl-C or SIGTERM is ignored from here: this process is ending, and outside
    # the handlers above it would print a traceback.
    for signum in (signal.SIGINT, signal.SIGTERM):
        with suppress(OSError, ValueError):
            signal.signal(signum, signal.SIG_IGN)
    gc.collect()
    for stream in (sys.stdout, sys.stderr):
        with suppress(OSError, ValueError):
            stream.flush()
    os._exit(code)


if __name__ == "__main__":
    main()
