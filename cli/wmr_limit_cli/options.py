"""The command line's arguments and options, as typer parameter types (``opt.Robot``, ...).

:data:`FLAGS` maps the library's option names (a :class:`~wmr_limit.errors.ConfigError`'s
``key``, or a name in backquotes in a message) to the flags here that set them.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

import wmr_limit
from wmr_limit.methods import Method
from wmr_limit.pilot import PilotMode
from wmr_limit.replay import StateSource
from wmr_limit.servo import ServoKind

FLAGS = {
    "period": "--period",
    "state_source": "--state",
    "servo.kind": "--servo",
    "method": "--method",
    "pilot": "--pilot",
    "pilot.kx": "--pilot-kx",
    "pilot.ky": "--pilot-ky",
    "pilot.kyaw": "--pilot-kyaw",
    "command_timeout": "--timeout",
    "out": "--out",
    "force": "--force",
    "strict": "--strict",
    "jobs": "--jobs",
    "cmd_topic": "--cmd-topic",
    "state_topic": "--state-topic",
    "columns": "--columns",
    "time_unit": "--time-unit",
    "robot": "--robot",
    "region": "--region",
    "junit": "--junit",
    "output": "--output",
    "joint_prefix": "--joint-prefix",
    "scheduler": "--scheduler",
    "table": "--table",
    "report": "--report",
}


def _print_version(value: bool) -> None:
    if value:
        typer.echo(f"wmr-limit {wmr_limit.__version__}, {wmr_limit.kernel_status().describe()}")
        raise typer.Exit()


Version = Annotated[
    bool,
    typer.Option(
        "--version", callback=_print_version, is_eager=True, help="Print the version and exit."
    ),
]

Debug = Annotated[
    bool,
    typer.Option(
        "--debug",
        help="On an internal error (exit 70), print the traceback too (as WMR_LIMIT_DEBUG=1 does).",
    ),
]

# -- shared by several commands -------------------------------------------------------------

Logs = Annotated[
    list[str],
    typer.Argument(
        help="Logs: .mcap, .db3, .bag, .wpilog, .csv, rosbag2 folders, globs or folders of logs (and of rosbag2 folders); paths or URLs (s3://, gs://, https://, file://).",
        show_default=False,
    ),
]
Robot = Annotated[
    Path | None,
    typer.Option(
        "--robot",
        "-r",
        help="Robot description (TOML). Default: the paper's 4-wheel platform (wmr-limit robot).",
        show_default=False,
    ),
]
State = Annotated[
    StateSource,
    typer.Option(
        "--state",
        help="Wheel state the limiter sees: 'sim' (closed loop, servo model) or 'log' (measured).",
    ),
]
Period = Annotated[
    float | None,
    typer.Option(
        "--period", help="Control period T in s (default: the robot's).", show_default=False
    ),
]
CmdTopic = Annotated[
    str | None,
    typer.Option(
        "--cmd-topic",
        help="Command topic or .wpilog entry (default /cmd_vel for ROS 2 and PlotJuggler CSV, /wmr/cmd for JSON, /RealOutputs/SwerveChassisSpeeds/Setpoints for .wpilog).",
        show_default=False,
    ),
]
StateTopic = Annotated[
    str | None,
    typer.Option(
        "--state-topic",
        help="Wheel-state topic or .wpilog entry (default /joint_states, /wmr/wheels, /RealOutputs/SwerveStates/Measured).",
        show_default=False,
    ),
]
Columns = Annotated[
    str | None,
    typer.Option(
        "--columns",
        help="CSV: which column is which, ROLE=COLUMN,... (roles t, vx, vy, omega, steer_<wheel>, drive_<wheel>), e.g. t=__time,vx=/cmd_vel/linear/x.",
        show_default=False,
    ),
]
TimeUnit = Annotated[
    str | None,
    typer.Option(
        "--time-unit",
        help="CSV: unit of the time column, s, ms, us or ns (default: t and __time in s; others from the name, else detected).",
        show_default=False,
    ),
]
JointPrefix = Annotated[
    str | None,
    typer.Option(
        "--joint-prefix",
        help="ROS logs: put before every steer_joint and drive_joint of the robot file to match the log's joint names (e.g. robot1/); overrides the file's joint_prefix.",
        show_default=False,
    ),
]
Servo = Annotated[
    ServoKind,
    typer.Option("--servo", help="Servo model: 'limited' (rate/accel saturation) or 'ideal'."),
]
MethodChoice = Annotated[
    Method,
    typer.Option(
        "--method",
        "-m",
        help="Limiting method: paper (the paper's), setpoint (FRC setpoint generator), per-wheel, axis, none.",
    ),
]
Pilot = Annotated[
    PilotMode,
    typer.Option(
        "--pilot",
        help="Path controller in front of both pipelines: 'track' (feedforward of the log's"
        " command plus feedback on each pipeline's own pose error, as in the paper's"
        " experiment) or 'none' (the log's commands, open loop).",
    ),
]
PilotKx = Annotated[
    float | None,
    typer.Option(
        "--pilot-kx",
        help="Pilot gain on the x position error (robot frame), 1/s (default: the robot"
        " file's [pilot] kx).",
        show_default=False,
    ),
]
PilotKy = Annotated[
    float | None,
    typer.Option(
        "--pilot-ky",
        help="Pilot gain on the y position error (robot frame), 1/s (default: [pilot] ky).",
        show_default=False,
    ),
]
PilotKyaw = Annotated[
    float | None,
    typer.Option(
        "--pilot-kyaw",
        help="Pilot gain on the heading error, 1/s (default: [pilot] kyaw).",
        show_default=False,
    ),
]
Strict = Annotated[
    bool, typer.Option("--strict", help="Fail instead of recovering a truncated or mended log.")
]
Crc = Annotated[
    bool, typer.Option("--validate-crc", help="Check MCAP chunk CRCs; a mismatch is an error.")
]
Jobs = Annotated[
    int | None,
    typer.Option(
        "--jobs",
        "-j",
        help="Parallel processes for several logs (default: CPU count).",
        show_default=False,
    ),
]

Scheduler = Annotated[
    str | None,
    typer.Option(
        "--scheduler",
        metavar="ADDRESS",
        help="Run one task per log on the Dask cluster whose scheduler is at ADDRESS (tcp://HOST:8786), or 'local' for a cluster of this machine's cores (--jobs workers). Needs pip install 'wmr-limit[fleet]'.",
        show_default=False,
    ),
]

# -- replay ---------------------------------------------------------------------------------

RunOut = Annotated[
    str | None,
    typer.Option(
        "--out",
        "-o",
        metavar="DIR",
        help="Run folder, a path or a URL such as s3://bucket/runs (default: <log stem>.wmr in the current folder; with several logs, DIR/<stem>.wmr, same-named logs told apart by their folders). Locked while the run is written.",
        show_default=False,
    ),
]
Timeout = Annotated[
    float, typer.Option("--timeout", help="A command older than this many s counts as zero.")
]
Force = Annotated[
    bool,
    typer.Option(
        "--force",
        "-f",
        help="Replace the run in an existing, non-empty folder, once the new run is complete (a failed run leaves the old one); other files in it are kept.",
    ),
]
Quiet = Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar and no summary.")]

# -- stats ----------------------------------------------------------------------------------

RunsOrLogs = Annotated[
    list[str],
    typer.Argument(
        metavar="RUN_OR_LOG...",
        help="Run folders (from replay) or logs (replayed in memory); paths or URLs.",
        show_default=False,
    ),
]
StatsJson = Annotated[bool, typer.Option("--json", help="Print the statistics as JSON.")]
StatsMarkdown = Annotated[
    bool, typer.Option("--markdown", help="Print a Markdown table (CI job summaries).")
]
Junit = Annotated[
    Path | None,
    typer.Option(
        "--junit",
        help="Also write JUnit XML to FILE (one test case per log); - for standard output (then in place of the table).",
        show_default=False,
    ),
]
Table = Annotated[
    Path | None,
    typer.Option(
        "--table",
        metavar="FILE",
        help="Also write one row per log with every stats.json figure as a column: Parquet (.parquet) or CSV (.csv).",
        show_default=False,
    ),
]
Report = Annotated[
    Path | None,
    typer.Option(
        "--report",
        metavar="FILE",
        help="Also write the fleet report: counts, worst logs first, the distribution of each figure (histograms); Markdown (.md, picture beside it) or HTML (.html).",
        show_default=False,
    ),
]
MaxInfeasibleFraction = Annotated[
    float | None,
    typer.Option(
        "--max-infeasible-fraction",
        help="Fail when more than F of the desired ticks are infeasible.",
        show_default=False,
    ),
]
MaxLimitedViolations = Annotated[
    int,
    typer.Option(
        "--max-limited-violations",
        help="Fail when more ticks than N break a steering limit after limiting.",
    ),
]
MaxPathDeviation = Annotated[
    float | None,
    typer.Option(
        "--max-path-deviation",
        help="Fail when the limited path leaves the desired one by more than M metres.",
        show_default=False,
    ),
]

# -- plot -----------------------------------------------------------------------------------

RunOrLog = Annotated[
    Path,
    typer.Argument(
        metavar="RUN_OR_LOG",
        help="A run folder (from replay) or a log (replayed in memory).",
        show_default=False,
    ),
]
Image = Annotated[
    Path | None,
    typer.Option(
        "--output",
        "-o",
        help="Image file; PNG, SVG or PDF by suffix (default: <run>/fig9.png, or <stem>_fig9.png); - for standard output (PNG).",
        show_default=False,
    ),
]
RegionTime = Annotated[
    float | None,
    typer.Option(
        "--region",
        help="Instead, draw the feasible ICR region at time T (s): wheels, double wedges, valid border pieces, desired and chosen ICR.",
        show_default=False,
    ),
]

# -- compare --------------------------------------------------------------------------------

Methods = Annotated[
    str,
    typer.Option(
        "--methods",
        help="Comma-separated methods to compare (paper, setpoint, per-wheel, axis, none).",
    ),
]
CompareImage = Annotated[
    Path | None,
    typer.Option(
        "--output",
        "-o",
        help="Also draw them side by side (steering rate per method, paths): PNG, SVG or PDF; with several logs, the first log (a file: standard output holds the table).",
        show_default=False,
    ),
]
CompareJson = Annotated[
    bool, typer.Option("--json", help="Print the statistics as JSON (log -> method -> stats).")
]
CompareMarkdown = Annotated[bool, typer.Option("--markdown", help="Print a Markdown table.")]

# -- info, sample ---------------------------------------------------------------------------

Log = Annotated[
    Path,
    typer.Argument(
        help="A log: .mcap, .db3, .bag, .wpilog, .csv or rosbag2 folder.", show_default=False
    ),
]
RobotFrom = Annotated[
    Path | None,
    typer.Option(
        "--from",
        help="Write the robot file from a URDF or a PathPlanner settings.json (notes on what the file does not give go to stderr and into the TOML as # note: lines).",
        show_default=False,
    ),
]
SampleOut = Annotated[
    Path, typer.Option("--out", "-o", help="Folder to write the sample logs into.")
]
