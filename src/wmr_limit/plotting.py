"""Figures of the paper, from replay traces and limiter results (the only module using matplotlib).

* :func:`fig9` reproduces the paper's Fig. 9: steering angles, rates and accelerations of
  every wheel without (a) and with (b) limiting, and the driven paths (c).
* :func:`region_figure` draws the feasible ICR region of one tick, as the paper's Fig. 2(c)
  and Fig. 5: every wheel's double wedge, the valid border pieces, the desired and the chosen
  ICR.
* :func:`compare_figure` puts limiting methods side by side: each one's largest steering rate
  over time, and their paths.
* :func:`save_figure` writes a figure atomically as PNG, SVG or PDF.

Each figure is built from small steps, one per panel or layer (``_steering_panels``,
``_path_axes``, ``_draw_double_wedges``, ``_draw_valid_pieces``, ``_draw_icrs``, ...); the
time axes, limit lines and path axes are shared by Fig. 9 and the comparison.

Every function returns a :class:`matplotlib.figure.Figure` built without ``pyplot``: no global
state, no window, safe in threads and on headless machines.  Nothing is shown.

Every axes and every artist a reader (or a test) may look for carries a ``gid``: axes
``a_angle``, ``a_rate``, ``a_accel``, ``b_angle``, ``b_rate``, ``b_accel``, ``c_path``,
``region``, ``rate:<method>`` and ``paths``; lines ``wheel:<name>``, ``limit``,
``path:desired``, ``path:unlimited``, ``path:limited``, ``path:<method>``, ``rate:<method>``,
``wheels``, ``steer:<name>``, ``steer_set:<name>``, ``border``, ``piece``, ``desired_icr``,
``chosen_icr``, ``icr_move``, ``reference_point``; patches ``wedge:<name>``, ``outline``,
``modified``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, BinaryIO, Literal, NamedTuple

import numpy as np
import pandas as pd
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.gridspec import GridSpec, SubplotSpec
from matplotlib.patches import Polygon
from numpy.typing import NDArray

from wmr_limit.errors import OutputError
from wmr_limit.io.atomic import atomic_path, os_error_message
from wmr_limit.kinematics import unit_to_icr_point
from wmr_limit.limiter import StepResult
from wmr_limit.region import BorderCircle, Region, RegionPiece
from wmr_limit.robot import Robot
from wmr_limit.run import trace_frame
from wmr_limit.trace import Trace, wheel_column

__all__ = ["FIGURE_FORMATS", "compare_figure", "fig9", "region_figure", "save_figure"]

FloatArray = NDArray[np.float64]
Point = tuple[float, float]

FIGURE_FORMATS: dict[str, str] = {".png": "png", ".svg": "svg", ".pdf": "pdf"}
"""File suffixes :func:`save_figure` accepts, and the matplotlib format of each."""

_PNG_DPI = 150
_MAX_VIEW = 25.0  # largest default half-width of the region view, in units of length_scale
# Without dates in the metadata the same figure gives the same PDF bytes (SVG ids stay salted
# at random: fixing them needs the global rcParam svg.hashsalt).
_METADATA: dict[str, dict[str, str | None]] = {
    "png": {},
    "svg": {"Date": None},
    "pdf": {"CreationDate": None, "ModDate": None},
}

_PATH_STYLE: dict[str, dict[str, Any]] = {
    "desired": {"color": "black", "linestyle": "--", "linewidth": 1.1, "zorder": 4},
    "unlimited": {"color": "tab:red", "linestyle": "-", "linewidth": 2.4, "alpha": 0.6},
    "limited": {"color": "tab:blue", "linestyle": "-", "linewidth": 1.6, "zorder": 3},
}


def _wheel_colors(count: int) -> list[str]:
    palette = ["tab:blue", "tab:orange", "tab:green", "tab:purple", "tab:brown", "tab:pink"]
    palette += ["tab:olive", "tab:cyan", "tab:gray", "tab:red"]
    return [palette[i % len(palette)] for i in range(count)]


# -- shared by Fig. 9 and the comparison of methods -------------------------------------------


class _PathLine(NamedTuple):
    """One driven path to draw: positions (m), legend label, gid, line style."""

    x: FloatArray
    y: FloatArray
    label: str
    gid: str
    style: dict[str, Any]


def _frame(trace: Trace | pd.DataFrame) -> pd.DataFrame:
    """The trace as a table with ``trace.csv``'s column names (a replay's :class:`Trace`, a
    run folder's, or a DataFrame built by hand with those names)."""
    return trace_frame(trace) if isinstance(trace, Trace) else trace


def _column(trace: pd.DataFrame, name: str) -> FloatArray:
    return np.asarray(trace[name].to_numpy(dtype=np.float64, na_value=np.nan), dtype=np.float64)


def _require(trace: pd.DataFrame, columns: Sequence[str]) -> None:
    missing = [c for c in columns if c not in trace.columns]
    if missing:
        raise ValueError(
            f"trace lacks the column(s) {', '.join(missing)}; fig9 needs a replay trace of"
            " the same robot (wheel names must match the steer_<wheel> columns)"
        )


def _differences(t: FloatArray, angle: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Rates and accelerations of a set-value sequence by first differences over T."""
    if angle.size == 0:
        return angle.copy(), angle.copy()
    period = float(np.median(np.diff(t))) if t.size > 1 else 1.0
    rate = np.concatenate(([0.0], np.diff(angle))) / period
    accel = np.concatenate(([0.0], np.diff(rate))) / period
    return rate, accel


def _light_grid(ax: Axes) -> None:
    ax.grid(True, linewidth=0.4, alpha=0.5)


def _time_axes(
    fig: Figure,
    cell: SubplotSpec,
    *,
    gid: str,
    title: str,
    ylabel: str,
    sharex: Axes | None,
    sharey: Axes | None = None,
    bottom: bool,
) -> Axes:
    """An empty axes over time: the x axis is t (s), labelled on the ``bottom`` row only.

    The axes' gid and label are ``gid``; ``ylabel`` names the quantity and its unit.
    """
    ax = fig.add_subplot(cell, sharex=sharex, sharey=sharey)
    ax.set_title(title, fontsize=10)
    ax.set_gid(gid)
    ax.set_label(gid)
    ax.set_ylabel(ylabel)
    _light_grid(ax)
    if bottom:
        ax.set_xlabel("t (s)")
    else:
        ax.tick_params(labelbottom=False)
    return ax


def _limit_lines(
    ax: Axes,
    limits: Sequence[tuple[float, str]],
    *,
    color: str = "crimson",
    mirrored: bool = True,
) -> None:
    """Dashed horizontal lines (gid ``limit``) at every ``(value, legend label)`` of ``limits``.

    The values are in the axes' unit (rad/s or rad/s²); ``mirrored`` adds a line at
    ``-value`` (without a legend entry).
    """
    for value, label in limits:
        for sign in (1.0, -1.0) if mirrored else (1.0,):
            ax.axhline(
                sign * value,
                color=color,
                linestyle="--",
                linewidth=1.0,
                gid="limit",
                label=label if sign > 0 else "_nolegend_",
            )


def _path_axes(
    fig: Figure,
    cell: SubplotSpec,
    *,
    gid: str,
    title: str,
    paths: Sequence[_PathLine],
    legend_fontsize: float,
) -> Axes:
    """An axes of driven paths in the plane, x and y in m, equal aspect, with its legend."""
    ax = fig.add_subplot(cell)
    ax.set_title(title, fontsize=10)
    ax.set_gid(gid)
    ax.set_label(gid)
    for path in paths:
        ax.plot(path.x, path.y, label=path.label, gid=path.gid, **path.style)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    _light_grid(ax)
    ax.legend(loc="best", fontsize=legend_fontsize)
    return ax


# -- Fig. 9 -----------------------------------------------------------------------------------

_PIPELINES: tuple[tuple[str, str], ...] = (("a", "without limiting"), ("b", "with limiting"))
"""The two columns of time-series axes: (pipeline letter, heading)."""

_QUANTITIES: tuple[tuple[str, str, str], ...] = (
    ("angle", "steering angle", "angle (rad)"),
    ("rate", "steering rate", "rate (rad/s)"),
    ("accel", "steering acceleration", "acceleration (rad/s²)"),
)
"""The three rows of time-series axes: (quantity, what it is, y label with the unit)."""


def _trace_columns(robot: Robot, unlimited: str) -> dict[tuple[str, str, str], str]:
    """(pipeline, quantity, wheel) -> trace column, for the six time-series axes.

    With ``unlimited="set"`` column (a) shows the set values without limiting
    (``steer_des_<w>``; rates and accelerations by first differences, as the statistics
    count them); with ``"servo"`` the unlimited pipeline's servo state.
    """
    columns = {}
    for name in robot.wheel_names:
        if unlimited == "set":
            columns[("a", "angle", name)] = wheel_column("steer_des", name)
        else:
            columns[("a", "angle", name)] = wheel_column("steer_unl", name)
            columns[("a", "rate", name)] = wheel_column("steer_rate_unl", name)
            columns[("a", "accel", name)] = wheel_column("steer_accel_unl", name)
        columns[("b", "angle", name)] = wheel_column("steer", name)
        columns[("b", "rate", name)] = wheel_column("steer_rate", name)
        columns[("b", "accel", name)] = wheel_column("steer_accel", name)
    return columns


def _wheel_series(
    trace: pd.DataFrame,
    t: FloatArray,
    columns: dict[tuple[str, str, str], str],
    series: tuple[str, str, str],
) -> FloatArray:
    """One wheel's steering angle (rad), rate (rad/s) or acceleration (rad/s²) per tick.

    ``series`` is (pipeline, quantity, wheel): its trace column, or, when ``columns`` has
    none for it, the first differences over T of the wheel's angle column.
    """
    if series in columns:
        return _column(trace, columns[series])
    pipeline, quantity, name = series
    rate, accel = _differences(t, _column(trace, columns[(pipeline, "angle", name)]))
    return rate if quantity == "rate" else accel


def _wheel_lines(ax: Axes, t: FloatArray, wheels: Sequence[tuple[str, str, FloatArray]]) -> None:
    """One line per ``(wheel name, colour, values)`` over ``t`` (s), gid ``wheel:<name>``."""
    for name, color, values in wheels:
        ax.plot(t, values, color=color, linewidth=1.1, label=name, gid=f"wheel:{name}")


def _distinct_limits(
    robot: Robot, key: Literal["steer_rate", "steer_accel"]
) -> list[tuple[float, str]]:
    """Distinct limit values over the wheels, each with its legend label."""
    by_value: dict[float, list[str]] = {}
    for wheel in robot.wheels:
        by_value.setdefault(float(getattr(wheel.limits, key)), []).append(wheel.name)
    if len(by_value) == 1:
        return [(value, "limit") for value in by_value]
    return [(value, f"limit ({', '.join(names)})") for value, names in sorted(by_value.items())]


def _modified_ticks(trace: pd.DataFrame) -> NDArray[np.bool_]:
    """Per tick, whether the limiter changed the command (all False without ``modified``)."""
    if "modified" in trace.columns:
        return trace["modified"].eq(True).to_numpy(dtype=bool)
    return np.zeros(len(trace), dtype=bool)


def _shade_modified(ax: Axes, t: FloatArray, modified: NDArray[np.bool_]) -> None:
    """Light vertical bands over the ticks whose command the limiter changed."""
    if not modified.any():
        return
    # Each run of modified ticks, from its first tick to the tick after its last one.
    edges = np.diff(np.concatenate(([0], modified.astype(np.int8), [0])))
    starts = np.flatnonzero(edges == 1)
    stops = np.flatnonzero(edges == -1)
    step = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    for index, (start, stop) in enumerate(zip(starts, stops, strict=True)):
        end = float(t[stop]) if stop < len(t) else float(t[-1]) + step
        ax.axvspan(
            float(t[start]),
            end,
            color="gold",
            alpha=0.18,
            linewidth=0,
            gid="modified",
            label="command modified" if index == 0 else "_nolegend_",
        )


def _fig9_paths(trace: pd.DataFrame) -> list[_PathLine]:
    """Fig. 9(c): the desired, unlimited and limited paths (m).

    The unlimited and limited paths' labels give their largest distance from the desired
    path, m.
    """
    x_des, y_des = _column(trace, "x_des"), _column(trace, "y_des")
    paths = []
    for key, (xc, yc), label in (
        ("desired", ("x_des", "y_des"), "desired"),
        ("unlimited", ("x_unl", "y_unl"), "without limiting"),
        ("limited", ("x", "y"), "with limiting"),
    ):
        x, y = _column(trace, xc), _column(trace, yc)
        if key != "desired":
            deviation = np.hypot(x - x_des, y - y_des)
            if np.isfinite(deviation).any():
                label += f" (max. deviation {float(np.nanmax(deviation)):.3f} m)"
        paths.append(_PathLine(x, y, label, f"path:{key}", _PATH_STYLE[key]))
    return paths


def _figure_legend(fig: Figure, source: Axes) -> None:
    """One legend row below the figure with the entries of ``source``."""
    handles, labels = source.get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncols=len(handles), fontsize=9)


def _steering_panels(
    fig: Figure,
    grid: GridSpec,
    trace: pd.DataFrame,
    robot: Robot,
    columns: dict[tuple[str, str, str], str],
) -> dict[str, Axes]:
    """Fig. 9(a) and (b): steering angle (rad), rate (rad/s) and acceleration (rad/s²) of
    every wheel over t (s), in the first two columns of ``grid``; axes by gid.

    The rate and acceleration axes get the robot's limits as dashed lines at +-limit, the
    axes of column (b) the ticks the limiter modified as shading; each row shares its y
    limits, all axes their time axis.
    """
    t = _column(trace, "t")
    colors = _wheel_colors(len(robot.wheels))
    limits = {
        "rate": _distinct_limits(robot, "steer_rate"),
        "accel": _distinct_limits(robot, "steer_accel"),
    }
    modified = _modified_ticks(trace)
    axes: dict[str, Axes] = {}
    for column, (pipeline, heading) in enumerate(_PIPELINES):
        for row, (quantity, what, unit_label) in enumerate(_QUANTITIES):
            ax = _time_axes(
                fig,
                grid[row, column],
                gid=f"{pipeline}_{quantity}",
                title=f"({pipeline}) {what}, {heading}",
                ylabel=unit_label,
                sharex=axes.get("a_angle"),
                sharey=axes.get(f"a_{quantity}") if pipeline == "b" else None,
                bottom=row == len(_QUANTITIES) - 1,
            )
            axes[f"{pipeline}_{quantity}"] = ax
            wheels = [
                (name, color, _wheel_series(trace, t, columns, (pipeline, quantity, name)))
                for name, color in zip(robot.wheel_names, colors, strict=True)
            ]
            _wheel_lines(ax, t, wheels)
            if quantity in limits:
                _limit_lines(ax, limits[quantity])
            if pipeline == "b":
                _shade_modified(ax, t, modified)
    return axes


def _loop(trace: pd.DataFrame) -> str:
    """Whether the paths of (c) were driven with the pilot (its columns are in the trace)."""
    return "with the pilot" if "vx_pilot" in trace.columns else "open loop (no pilot)"


def fig9(
    trace: Trace | pd.DataFrame,
    robot: Robot,
    *,
    title: str | None = None,
    unlimited: Literal["set", "servo"] = "set",
) -> Figure:
    """The paper's Fig. 9 from a replay trace: the wheels without and with limiting, the paths.

    Args:
        trace: one row per tick with the replay's columns ``t``, ``steer_<w>``,
            ``steer_rate_<w>``, ``steer_accel_<w>`` (limited pipeline), ``steer_unl_<w>``,
            ``steer_rate_unl_<w>``, ``steer_accel_unl_<w>`` (unlimited pipeline), ``x``,
            ``y``, ``x_des``, ``y_des``, ``x_unl``, ``y_unl``, and optionally ``modified``
            (shaded in column (b)); other columns are ignored.
        robot: the robot of the trace (wheel names and steering limits).
        title: the figure's title; a default names the robot.
        unlimited: what column (a) shows: ``"set"`` (default) the set values the desired
            commands ask of the wheels (``steer_des_<w>``, differenced), which is what the
            paper's Fig. 9(a) records on hardware faster than the limits; ``"servo"`` the
            unlimited pipeline's servo state (saturated by a limited servo model).

    Returns:
        A 14 x 9 in figure.  Column (a), "without limiting", and column (b), "with
        limiting", each have three axes (steering angle, rate, acceleration over time, one
        line per wheel); the rate and acceleration axes show the limits as dashed lines at
        +-limit; the two columns share their y-limits row by row.  Axes (c) shows the desired,
        unlimited and limited paths with equal aspect, its title saying whether the replay
        was piloted (the trace has the pilot's columns) or open loop.

    Raises:
        ValueError: a column the figure needs is missing.
    """
    trace = _frame(trace)
    columns = _trace_columns(robot, unlimited)
    path_columns = ["x", "y", "x_des", "y_des", "x_unl", "y_unl"]
    _require(trace, ["t", *columns.values(), *path_columns])

    fig = Figure(figsize=(14.0, 9.0), layout="constrained")
    grid = fig.add_gridspec(3, 3, width_ratios=(1.0, 1.0, 1.3))
    axes = _steering_panels(fig, grid, trace, robot, columns)
    _path_axes(
        fig,
        grid[:, 2],
        gid="c_path",
        title=f"(c) driven path, {_loop(trace)}",
        paths=_fig9_paths(trace),
        legend_fontsize=9,
    )
    _figure_legend(fig, axes["b_rate"])  # wheels, limit, shading
    fig.suptitle(
        title if title is not None else f"{robot.name}: influence of the limiter (paper Fig. 9)"
    )
    return fig


# -- Fig. 2(c) / 5: the region ------------------------------------------------------------------


class _Icr(NamedTuple):
    """An ICR to draw: which one, homogeneous (unit vector), and in the plane (m; None at
    infinity)."""

    which: Literal["desired", "chosen"]
    u: tuple[float, float, float]
    point: Point | None


_ICR_STYLE: dict[str, dict[str, Any]] = {
    "desired": {"marker": "X", "color": "tab:red", "markersize": 11},
    "chosen": {"marker": "o", "color": "tab:green", "markersize": 9},
}


def _line_of(circle: BorderCircle, scale: float, reference: Point) -> tuple[FloatArray, FloatArray]:
    """The border circle as a line in the plane: ``m(t) = m0 + cot(t) d``.

    The circle's points are ``cos t e1 + sin t e2`` with ``e1`` at infinity, so the planar
    ICR is projectively linear in ``cot t``; ``m0`` is the point at ``t = pi / 2`` and ``-d``
    the step to the point at ``t = 3 pi / 4``.
    """
    m0 = unit_to_icr_point(circle.point(0.5 * math.pi), scale, reference)
    m1 = unit_to_icr_point(circle.point(0.75 * math.pi), scale, reference)
    if m0 is None or m1 is None:  # cannot happen: only t = 0 is at infinity
        raise AssertionError(f"border circle of wheel {circle.wheel} has no finite point")
    start = np.asarray(m0, dtype=np.float64)
    return start, start - np.asarray(m1, dtype=np.float64)


def _cot(t: float, bound: float) -> float:
    """cot(t) for t in [0, pi], clipped to [-bound, bound] (+bound at 0, -bound at pi)."""
    s, c = math.sin(t), math.cos(t)
    if s * bound <= abs(c):
        return math.copysign(bound, c)
    return c / s


def _cot_bound(m0: FloatArray, d: FloatArray, reference: Point, reach: float) -> float:
    """The |cot t| at which the line ``m0 + cot(t) d`` is ``reach`` m beyond the reference."""
    return (float(np.hypot(*(m0 - np.asarray(reference)))) + reach) / float(np.hypot(*d))


def _piece_segments(
    piece: RegionPiece, scale: float, reference: Point, reach: float
) -> list[tuple[FloatArray, FloatArray]]:
    """The piece as planar segments, rays clipped ``reach`` m beyond the reference point."""
    m0, d = _line_of(piece.circle, scale, reference)
    bound = _cot_bound(m0, d, reference, reach)
    if piece.end <= math.pi:
        intervals = [(piece.start, piece.end)]
    else:  # through infinity: two rays
        intervals = [(piece.start, math.pi), (0.0, piece.end - math.pi)]
    return [(m0 + _cot(a, bound) * d, m0 + _cot(b, bound) * d) for a, b in intervals]


def _piece_ends(region: Region, scale: float, reference: Point) -> list[Point]:
    """The finite end points of the region's pieces (its vertices), m."""
    ends = []
    for piece in region.pieces:
        for t in (piece.start, piece.end):
            point = unit_to_icr_point(piece.circle.point(t), scale, reference)
            if point is not None:
                ends.append(point)
    return ends


def _edge_point(reference: Point, direction: Point, extent: float, fraction: float) -> Point:
    """The point at ``fraction`` of the way to the view box's edge from ``reference``."""
    dx, dy = direction
    norm = math.hypot(dx, dy)
    dx, dy = dx / norm, dy / norm
    reach = extent / max(abs(dx), abs(dy))
    return (reference[0] + fraction * reach * dx, reference[1] + fraction * reach * dy)


def _convex_hull(points: Sequence[Point]) -> list[Point]:
    """Andrew's monotone chain; the hull counter-clockwise, without repeating the start."""
    pts = sorted(set(points))
    if len(pts) <= 2:
        return pts

    def cross(o: Point, a: Point, b: Point) -> float:
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower: list[Point] = []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    upper: list[Point] = []
    for p in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return lower[:-1] + upper[:-1]


def _check_wheel_counts(robot: Robot, region: Region, result: StepResult | None) -> None:
    """Raise ValueError unless ``region`` and ``result`` have one entry per wheel of ``robot``."""
    count = len(robot.wheels)
    if len(region.constraints) != count:
        raise ValueError(
            f"region has {len(region.constraints)} wheels but robot '{robot.name}' has {count}"
        )
    if result is not None and len(result.steer_set) != count:
        raise ValueError(
            f"result has {len(result.steer_set)} wheels but robot '{robot.name}' has {count}"
        )


def _icrs_of(result: StepResult | None) -> list[_Icr]:
    """The desired and the chosen ICR of ``result``, those that exist (not a zero twist)."""
    icrs: list[_Icr] = []
    if result is not None:
        if result.desired_icr is not None:
            icrs.append(_Icr("desired", result.desired_icr, result.icr_point("desired")))
        if result.chosen_icr is not None:
            icrs.append(_Icr("chosen", result.chosen_icr, result.icr_point("chosen")))
    return icrs


def _view_extent(
    robot: Robot, region: Region, icrs: Sequence[_Icr], reference: Point, extent: float | None
) -> float:
    """Half-width of the view box around ``reference``, m: ``extent`` checked, or a default.

    The default shows the robot, the finite ICRs and the region's vertices, between 4 and
    :data:`_MAX_VIEW` times ``robot.length_scale``.
    """
    if extent is None:
        px, py = reference
        scale = robot.length_scale
        wheel_reach = max(math.hypot(w.position[0] - px, w.position[1] - py) for w in robot.wheels)
        shown = [i.point for i in icrs if i.point is not None]
        shown += _piece_ends(region, scale, reference)
        farthest = max((max(abs(p[0] - px), abs(p[1] - py)) for p in shown), default=0.0)
        return min(max(4.0 * scale, 2.0 * wheel_reach, 1.15 * farthest), _MAX_VIEW * scale)
    if not (math.isfinite(extent) and extent > 0):
        raise ValueError(f"extent must be a positive number of metres, got {extent!r}")
    return extent


def _region_canvas() -> tuple[Figure, Axes]:
    """An 11 x 8 in figure with a square 6.5 in axes (gid ``region``), room for the legend.

    A fixed layout: constrained layout and a square axes beside a long legend can crop the
    y label.  The square view, then the legend in the 3.6 in to its right.
    """
    width, height = 11.0, 8.0
    fig = Figure(figsize=(width, height))
    ax = fig.add_axes((0.85 / width, 0.7 / height, 6.5 / width, 6.5 / height))
    ax.set_gid("region")
    ax.set_label("region")
    return fig, ax


def _draw_double_wedges(
    ax: Axes, robot: Robot, region: Region, colors: Sequence[str], reach: float
) -> None:
    """Every constrained wheel's double wedge of admitted ICRs (Fig. 2(b)), light shading.

    Each lobe is a fan from the wheel ``reach`` m long (gid ``wedge:<name>``); a wheel whose
    window spans pi admits every ICR and gets a legend entry only.
    """
    for wheel, c, color in zip(robot.wheels, region.constraints, colors, strict=True):
        wx, wy = wheel.position
        if c.free:
            ax.plot([], [], color=color, label=f"{wheel.name}: window spans pi, admits every ICR")
            continue
        # The beam from the wheel to an admitted ICR is perpendicular to a steering angle in
        # [lo, hi] (Eq. 14-15), in either direction (Eq. 8).
        for lobe in (0.5 * math.pi, 1.5 * math.pi):
            angles = np.linspace(c.lo + lobe, c.hi + lobe, 33)
            corner = np.column_stack((wx + reach * np.cos(angles), wy + reach * np.sin(angles)))
            ax.add_patch(
                Polygon(
                    np.vstack(([wx, wy], corner)),
                    closed=True,
                    facecolor=color,
                    edgecolor="none",
                    alpha=0.10,
                    gid=f"wedge:{wheel.name}",
                    label=f"ICRs {wheel.name} admits" if lobe < math.pi else "_nolegend_",
                )
            )


def _draw_border_lines(
    ax: Axes, region: Region, colors: Sequence[str], reference: Point, scale: float, reach: float
) -> None:
    """Every border circle of the wedges as a dotted line in the plane (gid ``border``), m."""
    for circle in region.circles:
        m0, d = _line_of(circle, scale, reference)
        bound = _cot_bound(m0, d, reference, reach)
        a, b = m0 - bound * d, m0 + bound * d
        ax.plot(
            [a[0], b[0]],
            [a[1], b[1]],
            color=colors[circle.wheel],
            linestyle=":",
            linewidth=0.9,
            gid="border",
            label="_nolegend_",
        )


def _draw_valid_pieces(
    ax: Axes, region: Region, reference: Point, scale: float, reach: float
) -> None:
    """The region's valid border pieces (Fig. 5(b)), thick black (gid ``piece``), m.

    A piece through infinity is two rays, clipped ``reach`` m beyond the reference point; a
    piece of length zero (a single feasible ICR) is a dot.
    """
    first_piece = True
    for piece in region.pieces:
        for a, b in _piece_segments(piece, scale, reference, reach):
            ax.plot(
                [a[0], b[0]],
                [a[1], b[1]],
                color="black",
                linewidth=3.0,
                solid_capstyle="round",
                marker="o" if piece.length == 0.0 else "None",
                zorder=4,
                gid="piece",
                label="border of the feasible region" if first_piece else "_nolegend_",
            )
            first_piece = False


def _draw_outline(ax: Axes, positions: Sequence[Point]) -> None:
    """The robot: the convex hull of its wheel positions (m), grey (gid ``outline``)."""
    hull = _convex_hull(positions)
    if len(hull) >= 3:
        ax.add_patch(
            Polygon(
                np.asarray(hull),
                closed=True,
                facecolor="0.85",
                edgecolor="0.3",
                linewidth=1.2,
                alpha=0.6,
                zorder=2,
                gid="outline",
                label="_nolegend_",
            )
        )
    else:
        ax.plot(
            [p[0] for p in hull], [p[1] for p in hull], color="0.3", linewidth=1.2, gid="outline"
        )


def _draw_wheels(
    ax: Axes, positions: Sequence[Point], names: Sequence[str], reference: Point
) -> None:
    """A marker at every wheel position, m (gid ``wheels``), named on its outer side."""
    ax.plot(
        [p[0] for p in positions],
        [p[1] for p in positions],
        linestyle="none",
        marker="o",
        markersize=6,
        markerfacecolor="white",
        markeredgecolor="black",
        zorder=5,
        gid="wheels",
        label="wheels",
    )
    px, py = reference
    for (wx, wy), name in zip(positions, names, strict=True):
        right, up = wx >= px, wy >= py
        ax.annotate(
            name,
            (wx, wy),
            xytext=(7 if right else -7, 7 if up else -7),
            textcoords="offset points",
            ha="left" if right else "right",
            va="bottom" if up else "top",
            fontsize=9,
            zorder=7,
        )


def _draw_steering(
    ax: Axes, robot: Robot, result: StepResult, positions: Sequence[Point], extent: float
) -> None:
    """Through every wheel a solid line along its current steering angle (gid
    ``steer:<name>``) and a longer dashed one along its set value (``steer_set:<name>``).

    The angles (rad) come from ``result``; the half-length, m, is the wheel radius, at least
    3 % of ``extent`` and at most 35 % of the closest wheel spacing.
    """
    spacing = min(
        math.hypot(a[0] - b[0], a[1] - b[1])
        for i, a in enumerate(positions)
        for b in positions[i + 1 :]
    )
    for index, ((wx, wy), wheel) in enumerate(zip(positions, robot.wheels, strict=True)):
        half = min(max(wheel.radius, 0.03 * extent), 0.35 * spacing)
        for angle, length, color, key in (
            (result.window_bounds[index][4], half, "black", "steer"),
            (result.steer_set[index], 1.8 * half, "tab:red", "steer_set"),
        ):
            cx, cy = length * math.cos(angle), length * math.sin(angle)
            ax.plot(
                [wx - cx, wx + cx],
                [wy - cy, wy + cy],
                color=color,
                linestyle="-" if key == "steer" else "--",
                linewidth=3.5 if key == "steer" else 1.2,
                zorder=5 if key == "steer" else 5.5,
                gid=f"{key}:{wheel.name}",
                label=(
                    ("steering angle now" if key == "steer" else "steering set value")
                    if index == 0
                    else "_nolegend_"
                ),
            )


def _draw_reference_point(ax: Axes, reference: Point) -> None:
    """The robot's reference point, m, as a cross (gid ``reference_point``)."""
    ax.plot(
        [reference[0]],
        [reference[1]],
        linestyle="none",
        marker="+",
        markersize=10,
        color="black",
        zorder=5,
        gid="reference_point",
        label="reference point",
    )


def _draw_icr_marker(ax: Axes, which: Literal["desired", "chosen"], point: Point) -> None:
    """The ICR as a marker at ``point`` (m) inside the view (gid ``<which>_icr``)."""
    ax.plot(
        [point[0]],
        [point[1]],
        linestyle="none",
        markeredgecolor="black",
        markeredgewidth=0.8,
        zorder=6,
        gid=f"{which}_icr",
        label=f"{which} ICR ({point[0]:.2f}, {point[1]:.2f}) m",
        **_ICR_STYLE[which],
    )


def _beyond_view(icr: _Icr, reference: Point) -> tuple[list[Point], str]:
    """The directions from ``reference`` towards an ICR outside the view, and its label.

    At infinity the ICR lies on both ends of the line through the reference point
    perpendicular to the translation: two directions.
    """
    name = f"{icr.which} ICR"
    if icr.point is None:
        u = icr.u
        return [(-u[1], u[0]), (u[1], -u[0])], f"{name} at infinity (straight motion)"
    x, y = icr.point
    direction = (x - reference[0], y - reference[1])
    return [direction], f"{name} ({x:.1f}, {y:.1f}) m, off the view"


def _draw_icr_arrows(
    ax: Axes,
    which: Literal["desired", "chosen"],
    directions: Sequence[Point],
    label: str,
    reference: Point,
    extent: float,
) -> None:
    """Arrows at the view's edge pointing along ``directions``, a hollow marker at each tail."""
    style = _ICR_STYLE[which]
    tips = [_edge_point(reference, d, extent, 0.97) for d in directions]
    tails = [_edge_point(reference, d, extent, 0.80) for d in directions]
    for tail, tip in zip(tails, tips, strict=True):
        ax.annotate(
            "",
            xy=tip,
            xytext=tail,
            arrowprops={"arrowstyle": "-|>", "color": style["color"], "linewidth": 2.0},
            zorder=6,
        )
    ax.plot(
        [p[0] for p in tails],
        [p[1] for p in tails],
        linestyle="none",
        markerfacecolor="none",
        markeredgewidth=1.5,
        zorder=6,
        gid=f"{which}_icr",
        label=label,
        **{**style, "markeredgecolor": style["color"]},
    )


def _draw_icr(ax: Axes, icr: _Icr, reference: Point, extent: float) -> None:
    """One ICR: a marker inside the view (``extent`` m around ``reference``), else arrows."""
    px, py = reference
    point = icr.point
    if point is not None and max(abs(point[0] - px), abs(point[1] - py)) <= extent:
        _draw_icr_marker(ax, icr.which, point)
        return
    directions, label = _beyond_view(icr, reference)
    _draw_icr_arrows(ax, icr.which, directions, label, reference, extent)


def _draw_icrs(ax: Axes, icrs: Sequence[_Icr], reference: Point, extent: float) -> None:
    """The desired and the chosen ICR (Fig. 6), and a dash-dotted line from one to the other
    (gid ``icr_move``) when both are finite and differ."""
    for icr in icrs:
        _draw_icr(ax, icr, reference, extent)
    finite = [i.point for i in icrs if i.point is not None]
    if len(finite) == 2 and finite[0] != finite[1]:
        ax.plot(
            [finite[0][0], finite[1][0]],
            [finite[0][1], finite[1][1]],
            color="tab:green",
            linestyle="-.",
            linewidth=1.0,
            zorder=5,
            gid="icr_move",
            label="_nolegend_",
        )


def _region_title(robot: Robot, region: Region, result: StepResult | None) -> str:
    """The title: the robot, whether the region is empty or everything, the tick's case and
    its ICR distance (degrees)."""
    heading = f"{robot.name}: feasible ICR region for the next tick (paper Fig. 2(c), 5)"
    if region.empty:
        heading += ": empty, no ICR fits every window"
    elif region.unconstrained:
        heading += ": every ICR is feasible"
    if result is not None:
        heading += f"\ncase: {result.case}, distance {math.degrees(result.distance):.2f} deg"
    return heading


def _finish_region_axes(ax: Axes, reference: Point, extent: float, title: str) -> None:
    """The square view ``extent`` m around ``reference``, axis labels, grid, title, legend."""
    px, py = reference
    ax.set_xlim(px - extent, px + extent)
    ax.set_ylim(py - extent, py + extent)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x (m, forward)")
    ax.set_ylabel("y (m, left)")
    _light_grid(ax)
    ax.set_title(title, fontsize=10)
    ax.legend(loc="upper left", bbox_to_anchor=(1.03, 1.0), borderaxespad=0.0, fontsize=9)


def region_figure(
    robot: Robot,
    region: Region,
    result: StepResult | None = None,
    *,
    extent: float | None = None,
) -> Figure:
    """The feasible ICR region of one tick, as in the paper's Fig. 2(c) and Fig. 5.

    Draws the robot (the hull of its wheels, the reference point), every wheel (a marker at
    its position; with ``result``, a solid line along its current steering angle and a dashed
    one along its set value), every constrained wheel's double wedge of admitted ICRs (light
    shading between its two border lines, dotted), the region's valid border pieces (thick
    black; pieces through infinity are two rays) and, with ``result``, the desired and the
    chosen ICR.  An ICR at infinity (straight motion) or outside the view is drawn as arrows
    at the view's edge, and its legend entry says so.

    Args:
        robot: the robot.
        region: the region, e.g. ``Limiter(robot).region(state)``.
        result: the tick's :class:`StepResult` for the same state, if any.
        extent: half-width of the view box around the reference point, m.  Default: large
            enough for the robot, the finite ICRs shown and the region's vertices, between 4
            and 25 times ``robot.length_scale``.

    Returns:
        A figure with one axes (gid ``region``), equal aspect, x forward to the right and y
        left upwards (REP 103), in metres.

    Raises:
        ValueError: ``region`` or ``result`` has a different number of wheels than ``robot``,
            or ``extent`` is not a positive finite number.
    """
    _check_wheel_counts(robot, region, result)
    scale = robot.length_scale
    reference: Point = (float(robot.reference_point[0]), float(robot.reference_point[1]))
    icrs = _icrs_of(result)
    extent = _view_extent(robot, region, icrs, reference, extent)
    reach = 4.0 * extent + 2.0 * scale  # lines and wedges run well beyond the view
    colors = _wheel_colors(len(robot.wheels))
    positions = [(float(w.position[0]), float(w.position[1])) for w in robot.wheels]

    fig, ax = _region_canvas()
    _draw_double_wedges(ax, robot, region, colors, reach)
    _draw_border_lines(ax, region, colors, reference, scale, reach)
    _draw_valid_pieces(ax, region, reference, scale, reach)
    _draw_outline(ax, positions)
    _draw_wheels(ax, positions, robot.wheel_names, reference)
    if result is not None:
        _draw_steering(ax, robot, result, positions, extent)
    _draw_reference_point(ax, reference)
    _draw_icrs(ax, icrs, reference, extent)
    _finish_region_axes(ax, reference, extent, _region_title(robot, region, result))
    return fig


# -- the methods compared -----------------------------------------------------------------------


def _largest_set_rate(trace: pd.DataFrame, names: Sequence[str]) -> tuple[FloatArray, FloatArray]:
    """Times t (s) and, per tick, the largest |steering rate| (rad/s) over the wheels ``names``
    of the set values (``steer_set_<w>``, first differences over T).

    Raises:
        ValueError: the trace lacks ``t``, ``x``, ``y`` or a ``steer_set_<w>`` column.
    """
    _require(trace, ["t", "x", "y", *(wheel_column("steer_set", w) for w in names)])
    t = _column(trace, "t")
    rates = np.vstack(
        [_differences(t, _column(trace, wheel_column("steer_set", w)))[0] for w in names]
    )
    largest = np.max(np.abs(rates), axis=0) if rates.size else rates
    return t, largest


def _compared_paths(traces: dict[str, pd.DataFrame], colors: dict[str, str]) -> list[_PathLine]:
    """The desired path of the first trace and every method's limited path (m)."""
    reference = next(iter(traces.values()))
    paths = [
        _PathLine(
            _column(reference, "x_des"),
            _column(reference, "y_des"),
            "desired",
            "path:desired",
            _PATH_STYLE["desired"],
        )
    ]
    for method, trace in traces.items():
        style = {"color": colors[method], "linewidth": 1.4}
        paths.append(
            _PathLine(_column(trace, "x"), _column(trace, "y"), method, f"path:{method}", style)
        )
    return paths


def compare_figure(
    traces: Mapping[str, Trace | pd.DataFrame], robot: Robot, *, title: str | None = None
) -> Figure:
    """Limiting methods side by side on one log: steering rate over time and the paths.

    Args:
        traces: method name -> replay trace of that method (same log, same robot).
        robot: the robot (wheel names, steering limits).
        title: the figure's title.

    Returns:
        A figure with one axes per method (gid ``rate:<method>``) showing the largest
        |steering rate| over the wheels of the set values the method sends (first
        differences over T), with the rate limit dashed, and one axes (gid ``paths``) with the
        desired path and every method's limited path (gid ``path:<method>``).
    """
    if not traces:
        raise ValueError("compare_figure needs at least one trace")
    frames = {method: _frame(trace) for method, trace in traces.items()}
    rates = {
        method: _largest_set_rate(trace, robot.wheel_names) for method, trace in frames.items()
    }
    count = len(traces)
    fig = Figure(figsize=(14.0, max(4.0, 1.9 * count + 1.0)), layout="constrained")
    grid = fig.add_gridspec(count, 2, width_ratios=(1.6, 1.0))
    rate_limit = min(w.limits.steer_rate for w in robot.wheels)
    colors = dict(zip(traces, _wheel_colors(count), strict=True))

    _path_axes(
        fig,
        grid[:, 1],
        gid="paths",
        title="driven paths (limited pipeline)",
        paths=_compared_paths(frames, colors),
        legend_fontsize=8,
    )

    peak = 0.0  # the y range is shared: the largest rate of any method, rad/s
    for _, largest in rates.values():
        peak = max(peak, float(np.nanmax(largest)) if largest.size else 0.0)
    first: Axes | None = None
    for row, (method, (t, largest)) in enumerate(rates.items()):
        ax = _time_axes(
            fig,
            grid[row, 0],
            gid=f"rate:{method}",
            title=f"{method}: largest |steering rate| of the set values",
            ylabel="rad/s",
            sharex=first,
            bottom=row == count - 1,
        )
        first = first if first is not None else ax
        ax.plot(t, largest, color=colors[method], linewidth=1.0, gid=f"rate:{method}")
        _limit_lines(ax, [(rate_limit, "_nolegend_")], color="tab:red", mirrored=False)
        ax.set_ylim(0.0, max(peak, rate_limit) * 1.05)
    fig.suptitle(title or f"{robot.name}: limiting methods compared")
    return fig


# -- output -------------------------------------------------------------------------------------


def save_figure(fig: Figure, path: Path | BinaryIO, *, fmt: str = "png") -> None:
    """Write ``fig`` to ``path`` atomically, in the format its suffix names; or to a binary
    stream (standard output) in ``fmt`` (a :data:`FIGURE_FORMATS` value).

    Raises:
        OutputError: the suffix is not one of :data:`FIGURE_FORMATS`, ``path`` is not a
            regular file (a device, a FIFO, a folder), or the file cannot be written.
        OSError: the stream cannot be written (the caller words it).
    """
    if not isinstance(path, str | Path):
        if fmt not in FIGURE_FORMATS.values():
            known = ", ".join(FIGURE_FORMATS.values())
            raise OutputError(f"cannot write a figure as '{fmt}'; use one of {known}")
        dpi = _PNG_DPI if fmt == "png" else "figure"
        fig.savefig(path, format=fmt, dpi=dpi, metadata=_METADATA[fmt])
        return
    path = Path(path)
    suffix = path.suffix.lower()
    chosen = FIGURE_FORMATS.get(suffix)
    if chosen is None:
        raise OutputError(
            f"{path}: cannot write a figure with suffix '{path.suffix}';"
            f" use one of {', '.join(FIGURE_FORMATS)}"
        )
    try:
        with atomic_path(path) as temporary:
            fig.savefig(
                temporary,
                format=chosen,
                dpi=_PNG_DPI if chosen == "png" else "figure",
                metadata=_METADATA[chosen],
            )
    except OSError as err:
        raise OutputError(os_error_message(err, path, what="cannot write the figure")) from err


def fleet_histograms(
    figures: Sequence[tuple[str, Sequence[float], float | None]],
    *,
    title: str | None = None,
    bins: int = 30,
) -> Figure:
    """The distribution over a fleet's logs of each figure, one histogram each.

    Args:
        figures: (label with unit, one value per log, threshold or None) for each figure;
            non-finite values are left out (and counted in the axes title).
        title: the figure's title.
        bins: bins per histogram (fewer when a figure has fewer distinct values).

    Returns:
        A figure with one axes per figure (gid ``hist:<label>``, x the figure, y the number
        of logs) and, where a threshold is given, a dashed vertical line at it (gid
        ``threshold``), red when some log is beyond it.
    """
    from matplotlib.ticker import MaxNLocator

    if not figures:
        raise ValueError("fleet_histograms needs at least one figure")
    columns = 3 if len(figures) > 4 else len(figures)
    rows = math.ceil(len(figures) / columns)
    fig = Figure(figsize=(4.2 * columns, 2.7 * rows + 0.6), layout="constrained")
    grid = fig.subplots(rows, columns, squeeze=False)
    for ax, (label, values, threshold) in zip(grid.flat, figures, strict=False):
        data = np.asarray(values, dtype=np.float64)
        finite = data[np.isfinite(data)]
        ax.set_gid(f"hist:{label}")
        left_out = data.size - finite.size
        ax.set_title(label + (f"  ({left_out} without a value)" if left_out else ""), fontsize=9)
        if finite.size:
            low, high = float(finite.min()), float(finite.max())
            if high - low <= 1e-9 * max(abs(low), abs(high)):  # one value, up to rounding
                half = 0.05 * abs(low) if low else 0.5
                ax.hist(finite, bins=1, range=(low - half, low + half), color="tab:blue", alpha=0.8)
            else:
                distinct = np.unique(finite).size
                ax.hist(finite, bins=min(bins, distinct), color="tab:blue", alpha=0.8)
        if threshold is not None:
            beyond = bool(finite.size) and bool(np.any(finite > threshold))
            ax.axvline(
                threshold,
                color="tab:red" if beyond else "black",
                linestyle="--",
                linewidth=1.2,
                gid="threshold",
            )
        ax.set_ylabel("logs", fontsize=8)
        ax.yaxis.set_major_locator(MaxNLocator(integer=True))
        ax.ticklabel_format(axis="x", useOffset=False)
        ax.tick_params(labelsize=8)
        ax.grid(True, linewidth=0.4, alpha=0.5)
    for ax in list(grid.flat)[len(figures) :]:
        ax.set_visible(False)
    count = max(len(values) for _, values, _ in figures)
    fig.suptitle(title or f"{count} logs")
    return fig


__all__ += ["fleet_histograms"]
