"""``wmr-limit``: parse, call the library, map its errors to messages and exit codes.

Exit codes: 0 success; 1 a ``stats`` threshold failed; 2 usage or input error (a
:class:`~wmr_limit.errors.WmrLimitError`, printed as one line without a traceback);
130 interrupted (Ctrl-C, SIGTERM).
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager, suppress
from pathlib import Path
from typing import Any

import typer

from wmr_limit import batch
from wmr_limit.batch import LogRequest
from wmr_limit.errors import ConfigError, WmrLimitError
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
from wmr_limit.urls import location
from wmr_limit_cli import options as opt
from wmr_limit_cli.options import FLAGS

EXIT_OK = 0
EXIT_THRESHOLD = 1
EXIT_INPUT = 2
EXIT_INTERRUPTED = 130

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
) -> Robot:
    """The robot from ``--robot FILE``, or the paper's platform; ``--pilot-k*`` replace its
    ``[pilot]`` gains (validated: a ConfigError names the gain)."""
    robot = paper_robot() if path is None else load_robot(path)
    given = {k: v for k, v in (("kx", kx), ("ky", ky), ("kyaw", kyaw)) if v is not None}
    if not given:
        return robot
    return dataclasses.replace(robot, pilot=dataclasses.replace(robot.pilot, **given))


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
def _root(version: opt.Version = False) -> None:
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
    require_scheduler(scheduler)
    try:
        paths = batch.find_logs(logs)
        model = resolve_robot(robot, pilot_kx, pilot_ky, pilot_kyaw)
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
    with interruptible("; a run that had not finished left no output"), batch_errors():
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
                scheduler=scheduler,
                task_progress=tick if scheduler is not None else None,
            )
            if tick is not None:  # done with the bar before the summaries
                outcomes = iter(list(outcomes))
        for path, folder, outcome in zip(paths, outs, outcomes, strict=True):
            if isinstance(outcome, WmrLimitError):
                error(outcome)
                errors += 1
            elif not quiet:
                typer.echo(summary(str(path), outcome, f"{folder}/"))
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
    if as_json and as_markdown:
        raise fail("choose one of --json and --markdown")
    require_scheduler(scheduler)
    try:
        paths = batch.find_runs_or_logs(items)
        model = resolve_robot(robot, pilot_kx, pilot_ky, pilot_kyaw)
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
    with interruptible(), batch_errors():
        with progress_bar(f"stats of {len(paths)} logs on {scheduler}" if show else None) as tick:
            outcomes = batch.stats_all(requests, jobs=jobs, scheduler=scheduler, task_progress=tick)
            if tick is not None:  # done with the bar before the table
                outcomes = iter(list(outcomes))
        for path, outcome in zip(paths, outcomes, strict=True):
            if isinstance(outcome, WmrLimitError):
                error(outcome)
                errors.append((str(path), message(outcome)))
                in_order.append((str(path), message(outcome)))
            else:
                rows.append((str(path), outcome, check_gates(outcome, gate)))
                in_order.append((str(path), outcome))
    if as_json:
        typer.echo(json.dumps({label: s for label, s, _ in rows}, indent=2))
    elif as_markdown:
        typer.echo(markdown_table(rows))
    elif rows:
        typer.echo(text_table(rows))
    if not as_json:  # with --json the warnings are in each log's statistics
        for label, log_stats, _ in rows:
            for warning in log_stats.get("warnings", []):
                typer.echo(f"wmr-limit: warning: {label}: {warning}", err=True)
    failures = [f.message(label) for label, _, fs in rows for f in fs]
    for failure in failures:
        typer.echo(f"wmr-limit: threshold failed: {failure}", err=True)
    if junit is not None:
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
        if batch.is_run_folder(item):
            run = load_run(item)
            trace, model, source = run.trace(), run.robot, run.info["options"]["state_source"]
            default = item / name
        else:
            options = replay_options(period, state, servo, pilot=pilot)
            model = resolve_robot(robot, pilot_kx, pilot_ky, pilot_kyaw)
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
        if region is None:
            figure = plotting.fig9(trace, model, title=str(item))
        else:
            figure = plotting.region_figure(model, *region_at(trace, model, region, source))
        plotting.save_figure(figure, target)
    except WmrLimitError as err:
        raise fail(err) from err
    typer.echo(f"wrote {target}")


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
    require_scheduler(scheduler)
    try:
        paths = batch.find_logs(logs)
        model = resolve_robot(robot, pilot_kx, pilot_ky, pilot_kyaw)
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
    with interruptible(), batch_errors():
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
                outcomes = iter(list(outcomes))
        for i, (path, outcome) in enumerate(zip(paths, outcomes, strict=True)):
            if isinstance(outcome, WmrLimitError):
                error(outcome)
                continue
            done.append((str(path), outcome))
            if i == 0:
                traces = {str(r.method): r.trace for r in outcome if r.trace is not None}
    if as_json:
        document = {log: {str(r.method): r.stats for r in runs} for log, runs in done}
        typer.echo(json.dumps(document, indent=2))
    elif done:
        rows = compare_rows([(log, str(r.method), r.stats) for log, runs in done for r in runs])
        typer.echo(format_table(COMPARE_COLUMNS, rows, markdown=as_markdown, left=2))
    if output is not None and traces:
        from wmr_limit import plotting

        try:
            figure = plotting.compare_figure(traces, model, title=str(paths[0]))
            plotting.save_figure(figure, output)
        except WmrLimitError as err:
            raise fail(err) from err
        typer.echo(f"wrote {output}", err=as_json)
    if len(done) < len(paths):
        raise typer.Exit(EXIT_INPUT)


@app.command()
def info(
    log: opt.Log,
    robot: opt.Robot = None,
    cmd_topic: opt.CmdTopic = None,
    state_topic: opt.StateTopic = None,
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
        typer.echo(describe_log(log, resolve_robot(robot), cmd_topic, state_topic, csv))
    except WmrLimitError as err:
        raise fail(err) from err


@app.command(name="robot")
def robot_command(robot: opt.Robot = None) -> None:
    """Print a robot description as TOML, to start a config from.

    Without --robot it prints the built-in default, the paper's platform. With --robot it
    validates FILE and prints it resolved (per-wheel overrides applied, defaults filled in).

    Example: wmr-limit robot > my_robot.toml
    """
    try:
        typer.echo(robot_to_toml(resolve_robot(robot)), nl=False)
    except WmrLimitError as err:
        raise fail(err) from err


@app.command()
def sample(out: opt.SampleOut = Path("sample_logs")) -> None:
    """Regenerate the shipped sample logs (fig9.mcap, fig9_ros2.mcap, fig9.csv), byte for byte.

    Example: wmr-limit sample --out /tmp/samples && cmp /tmp/samples/fig9.mcap sample_logs/fig9.mcap
    """
    from wmr_limit.samples import write_samples

    try:
        for path in write_samples(out):
            typer.echo(f"wrote {path}")
    except WmrLimitError as err:
        raise fail(err) from err


def main() -> None:
    """Console-script entry point."""
    try:
        app()
    except SystemExit as done:
        if done.code != EXIT_INTERRUPTED:
            raise
        # Interrupted and handled (outputs cleaned up, workers ended); exit with 130 at once.
        # os._exit, because a normal exit may turn into death by SIGINT: in CPython an
        # interrupt that landed inside an exec() of a string (dataclasses does that while a
        # module is imported) marks itself unhandled even once caught, and the interpreter
        # obeys that mark at exit; nothing resets it.
        for stream in (sys.stdout, sys.stderr):
            with suppress(OSError, ValueError):
                stream.flush()
        os._exit(EXIT_INTERRUPTED)


if __name__ == "__main__":
    main()
