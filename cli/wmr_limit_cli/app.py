"""``wmr-limit``: parse, call the library, map its errors to messages and exit codes.

Exit codes: 0 success; 1 a ``stats`` threshold failed; 2 usage or input error (a
:class:`~wmr_limit.errors.WmrLimitError`, printed as one line without a traceback);
130 interrupted.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

import wmr_limit
from wmr_limit.errors import WmrLimitError
from wmr_limit.robot import Robot, load_robot, paper_robot, robot_to_toml

EXIT_OK = 0
EXIT_THRESHOLD = 1
EXIT_INPUT = 2

app = typer.Typer(
    name="wmr-limit",
    help=(
        "Feasible drive commands for wheeled mobile robots with steered wheels.\n\n"
        "Replays logs of desired chassis commands through the limiter of 'A geometric approach"
        " to consideration of control variable limits for wheeled mobile robots' and reports"
        " what it changed.  Frames and units: REP 103 (x forward, y left), SI."
    ),
    no_args_is_help=True,
    add_completion=True,
    pretty_exceptions_enable=False,
)


def fail(message: str, code: int = EXIT_INPUT) -> typer.Exit:
    """Print ``message`` as one line on stderr and return the Exit to raise."""
    typer.echo(f"wmr-limit: error: {message}", err=True)
    return typer.Exit(code)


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


RobotOption = Annotated[
    Path | None,
    typer.Option(
        "--robot",
        "-r",
        help=(
            "Robot description (TOML). Default: the paper's 4-wheel platform;"
            " see 'wmr-limit robot'."
        ),
        show_default=False,
    ),
]


@app.command()
def robot(robot_file: RobotOption = None) -> None:
    """Print a robot description as TOML, to start a config from.

    Without --robot it prints the built-in default, the paper's platform. With --robot it
    validates FILE and prints it resolved (per-wheel overrides applied, defaults filled in).

    Example: wmr-limit robot > my_robot.toml
    """
    try:
        typer.echo(robot_to_toml(resolve_robot(robot_file)), nl=False)
    except WmrLimitError as err:
        raise fail(str(err)) from err


def main() -> None:
    """Console-script entry point."""
    app()


if __name__ == "__main__":
    main()
