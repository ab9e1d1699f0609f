"""Figures: their content (axes, lines, data, limits, markers), not their pixels."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import given
from hypothesis import strategies as st
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from numpy.testing import assert_allclose

from wmr_limit.errors import OutputError
from wmr_limit.kinematics import Twist, icr_to_unit, inverse_kinematics
from wmr_limit.limiter import Limiter, StepResult, WheelState
from wmr_limit.plotting import _edge_point, fig9, region_figure, save_figure
from wmr_limit.region import Region, admits_all
from wmr_limit.robot import Robot, paper_robot

ROBOT = paper_robot()
RATE = math.pi / 2
ACCEL = 10 * math.pi / 2
TIME_AXES = [f"{p}_{q}" for p in "ab" for q in ("angle", "rate", "accel")]


def synthetic_trace(robot: Robot = ROBOT, ticks: int = 120) -> pd.DataFrame:
    """Sinusoidal steering of every wheel; the limited pipeline's rates and accels clipped."""
    period = robot.period
    t = np.arange(ticks) * period
    data: dict[str, object] = {"t": t}
    data["modified"] = (t > 1.0) & (t < 2.0)
    for i, name in enumerate(robot.wheel_names):
        angle = 0.8 * np.sin(2.5 * t + i)
        rate = np.gradient(angle, period)
        accel = np.gradient(rate, period)
        accel[0] = np.nan  # the first tick has no acceleration yet
        data[f"steer_des_{name}"] = angle
        data[f"steer_unl_{name}"] = angle
        data[f"steer_rate_unl_{name}"] = rate
        data[f"steer_accel_unl_{name}"] = accel
        data[f"steer_{name}"] = 0.5 * angle
        data[f"steer_rate_{name}"] = np.clip(rate, -RATE, RATE)
        data[f"steer_accel_{name}"] = np.clip(accel, -ACCEL, ACCEL)
    data["x_des"] = 0.5 * t
    data["y_des"] = 0.3 * np.sin(t)
    data["x_unl"] = 0.5 * t + 0.01
    data["y_unl"] = 0.3 * np.sin(t) - 0.02
    data["x"] = 0.49 * t
    data["y"] = 0.29 * np.sin(t)
    return pd.DataFrame(data)


def axes_by_gid(fig: Figure) -> dict[str, Axes]:
    return {str(ax.get_gid()): ax for ax in fig.axes}


def lines_with(ax: Axes, gid: str) -> list[Line2D]:
    return [line for line in ax.get_lines() if line.get_gid() == gid]


def assert_inside_figure(fig: Figure) -> None:
    """Every axes label, title and legend is drawn inside the figure (nothing cropped)."""
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    renderer = canvas.get_renderer()
    box = fig.bbox
    artists = [*fig.legends, *fig.texts]
    for ax in fig.axes:
        artists += [ax.title, ax.xaxis.label, ax.yaxis.label]
        if ax.get_legend() is not None:
            artists.append(ax.get_legend())
    for artist in artists:
        extent = artist.get_window_extent(renderer)
        if extent.width == 0:
            continue
        assert extent.x0 >= box.x0 - 1 and extent.x1 <= box.x1 + 1, artist
        assert extent.y0 >= box.y0 - 1 and extent.y1 <= box.y1 + 1, artist


# -- fig9 --------------------------------------------------------------------------------------


def test_fig9_axes_and_titles() -> None:
    fig = fig9(synthetic_trace(), ROBOT, title="test run")
    axes = axes_by_gid(fig)
    assert sorted(axes) == sorted([*TIME_AXES, "c_path"])
    assert axes["a_angle"].get_title() == "(a) steering angle, without limiting"
    assert axes["a_rate"].get_title() == "(a) steering rate, without limiting"
    assert axes["a_accel"].get_title() == "(a) steering acceleration, without limiting"
    assert axes["b_angle"].get_title() == "(b) steering angle, with limiting"
    assert axes["b_rate"].get_title() == "(b) steering rate, with limiting"
    assert axes["b_accel"].get_title() == "(b) steering acceleration, with limiting"
    assert axes["c_path"].get_title() == "(c) driven path, open loop (no pilot)"
    assert fig.get_suptitle() == "test run"
    piloted = synthetic_trace().assign(vx_pilot=0.0)  # the pilot's columns: a piloted replay
    title = axes_by_gid(fig9(piloted, ROBOT))["c_path"].get_title()
    assert title == "(c) driven path, with the pilot"
    assert tuple(fig.get_size_inches()) == (14.0, 9.0)
    for gid in TIME_AXES:
        assert "rad" in axes[gid].get_ylabel()
    assert "rad/s" in axes["a_rate"].get_ylabel()
    assert "rad/s²" in axes["b_accel"].get_ylabel()
    assert axes["a_accel"].get_xlabel() == "t (s)"
    assert axes["b_accel"].get_xlabel() == "t (s)"
    assert axes["c_path"].get_xlabel() == "x (m)"
    assert axes["c_path"].get_ylabel() == "y (m)"
    legend_texts = [text.get_text() for text in fig.legends[0].get_texts()]
    assert [*ROBOT.wheel_names, "limit"] == legend_texts[:5]


def test_fig9_column_a_defaults_to_differenced_set_values() -> None:
    trace = synthetic_trace()
    axes = axes_by_gid(fig9(trace, ROBOT))
    period = ROBOT.period
    for name in ROBOT.wheel_names:
        angle = trace[f"steer_des_{name}"].to_numpy()
        rate = np.concatenate(([0.0], np.diff(angle))) / period
        accel = np.concatenate(([0.0], np.diff(rate))) / period
        for gid, expected in (("a_angle", angle), ("a_rate", rate), ("a_accel", accel)):
            (line,) = lines_with(axes[gid], f"wheel:{name}")
            assert_allclose(np.asarray(line.get_ydata(), dtype=float), expected, atol=1e-9)


def test_fig9_one_line_per_wheel_with_the_trace_data() -> None:
    trace = synthetic_trace()
    axes = axes_by_gid(fig9(trace, ROBOT, unlimited="servo"))
    columns = {"angle": "steer{}_{}", "rate": "steer_rate{}_{}", "accel": "steer_accel{}_{}"}
    for gid in TIME_AXES:
        pipeline, quantity = gid.split("_")
        infix = "_unl" if pipeline == "a" else ""
        wheel_lines = [line for line in axes[gid].get_lines() if line.get_label() != "limit"]
        wheel_lines = [line for line in wheel_lines if str(line.get_gid()).startswith("wheel:")]
        assert [line.get_label() for line in wheel_lines] == list(ROBOT.wheel_names)
        for line, name in zip(wheel_lines, ROBOT.wheel_names, strict=True):
            column = columns[quantity].format(infix, name)
            assert_allclose(np.asarray(line.get_xdata(), dtype=float), trace["t"])
            assert_allclose(np.asarray(line.get_ydata(), dtype=float), trace[column])


def test_fig9_limit_lines_on_rate_and_acceleration_axes() -> None:
    axes = axes_by_gid(fig9(synthetic_trace(), ROBOT))
    for gid, limit in [
        ("a_rate", RATE),
        ("b_rate", RATE),
        ("a_accel", ACCEL),
        ("b_accel", ACCEL),
    ]:
        levels = sorted(
            float(np.asarray(line.get_ydata())[0]) for line in lines_with(axes[gid], "limit")
        )
        assert_allclose(levels, [-limit, limit])
        for line in lines_with(axes[gid], "limit"):
            assert line.get_linestyle() == "--"
            assert_allclose(np.asarray(line.get_ydata(), dtype=float), [line.get_ydata()[0]] * 2)
    assert not lines_with(axes["a_angle"], "limit")
    assert not lines_with(axes["b_angle"], "limit")


def test_fig9_rows_share_their_y_limits() -> None:
    axes = axes_by_gid(fig9(synthetic_trace(), ROBOT))
    for quantity in ("angle", "rate", "accel"):
        assert axes[f"a_{quantity}"].get_ylim() == axes[f"b_{quantity}"].get_ylim()
    # The unlimited rates exceed the limit; both columns show them on the same scale.
    low, high = axes["b_rate"].get_ylim()
    assert high > RATE and low < -RATE


def test_fig9_limits_differing_per_wheel_get_one_line_pair_each() -> None:
    wheels = list(ROBOT.wheels)
    wheels[1] = dataclasses.replace(
        wheels[1], limits=dataclasses.replace(wheels[1].limits, steer_rate=1.0)
    )
    robot = dataclasses.replace(ROBOT, wheels=tuple(wheels))
    axes = axes_by_gid(fig9(synthetic_trace(robot), robot))
    lines = lines_with(axes["b_rate"], "limit")
    levels = sorted(float(np.asarray(line.get_ydata())[0]) for line in lines)
    assert_allclose(levels, [-RATE, -1.0, 1.0, RATE])
    labels = {str(line.get_label()) for line in lines} - {"_nolegend_"}
    assert labels == {"limit (fr)", "limit (fl, rl, rr)"}
    assert len(lines_with(axes["b_accel"], "limit")) == 2


def test_fig9_path_axes() -> None:
    trace = synthetic_trace()
    path = axes_by_gid(fig9(trace, ROBOT))["c_path"]
    lines = path.get_lines()
    assert [line.get_gid() for line in lines] == ["path:desired", "path:unlimited", "path:limited"]
    for line, (x, y) in zip(
        lines, [("x_des", "y_des"), ("x_unl", "y_unl"), ("x", "y")], strict=True
    ):
        assert_allclose(np.asarray(line.get_xdata(), dtype=float), trace[x])
        assert_allclose(np.asarray(line.get_ydata(), dtype=float), trace[y])
    assert path.get_aspect() == 1.0
    labels = [line.get_label() for line in lines]
    assert labels[0] == "desired"
    assert str(labels[1]).startswith("without limiting")
    assert str(labels[2]).startswith("with limiting")
    assert "m)" in str(labels[2])  # the maximum deviation, in metres


def test_fig9_shades_modified_ticks_in_column_b_only() -> None:
    axes = axes_by_gid(fig9(synthetic_trace(), ROBOT))
    for gid in ("b_angle", "b_rate", "b_accel"):
        bands = [p for p in axes[gid].patches if p.get_gid() == "modified"]
        assert len(bands) == 1
    assert not [p for p in axes["a_rate"].patches if p.get_gid() == "modified"]


def test_fig9_without_modified_column_and_empty_trace() -> None:
    trace = synthetic_trace().drop(columns=["modified"])
    assert len(fig9(trace, ROBOT).axes) == 7
    empty = synthetic_trace().iloc[0:0]
    assert len(fig9(empty, ROBOT).axes) == 7


def test_fig9_names_missing_columns() -> None:
    trace = synthetic_trace().drop(columns=["steer_des_fr", "y_des"])
    with pytest.raises(ValueError, match=r"steer_des_fr, y_des"):
        fig9(trace, ROBOT)


def test_fig9_layout_keeps_everything_inside(tmp_path: Path) -> None:
    assert_inside_figure(fig9(synthetic_trace(), ROBOT))


# -- region_figure ------------------------------------------------------------------------------


def turning_step(desired: Twist) -> tuple[Region, StepResult]:
    limiter = Limiter(ROBOT)
    state = WheelState.at_rest(4)
    result = limiter.step(desired, state)
    return limiter.region(state), result


def the_axes(fig: Figure) -> Axes:
    (ax,) = fig.axes
    assert ax.get_gid() == "region"
    return ax


def test_region_figure_wheels_pieces_and_icrs() -> None:
    region, result = turning_step(Twist(0.5, 0.0, 0.8))
    ax = the_axes(region_figure(ROBOT, region, result))
    (wheels,) = lines_with(ax, "wheels")
    assert_allclose(
        np.asarray(wheels.get_xdata(), dtype=float), [w.position[0] for w in ROBOT.wheels]
    )
    assert_allclose(
        np.asarray(wheels.get_ydata(), dtype=float), [w.position[1] for w in ROBOT.wheels]
    )
    assert region.pieces
    assert len(lines_with(ax, "piece")) >= len(region.pieces)
    assert len(lines_with(ax, "border")) == len(region.circles)
    for which in ("desired", "chosen"):
        point = result.icr_point(which)
        assert point is not None
        (marker,) = lines_with(ax, f"{which}_icr")
        assert_allclose(np.asarray(marker.get_xdata(), dtype=float), [point[0]])
        assert_allclose(np.asarray(marker.get_ydata(), dtype=float), [point[1]])
        # The default view shows both ICRs.
        assert ax.get_xlim()[0] <= point[0] <= ax.get_xlim()[1]
        assert ax.get_ylim()[0] <= point[1] <= ax.get_ylim()[1]
    assert ax.get_xlabel() == "x (m, forward)"
    assert ax.get_ylabel() == "y (m, left)"
    assert ax.get_aspect() == 1.0
    wedges = [p for p in ax.patches if str(p.get_gid()).startswith("wedge:")]
    assert len(wedges) == 2 * len(ROBOT.wheels)


def test_region_figure_steering_lines_follow_the_angles() -> None:
    state = WheelState((0.1, 0.2, -0.1, -0.2), (0.0,) * 4, (0.0,) * 4)
    limiter = Limiter(ROBOT)
    result = limiter.step(Twist(0.5, 0.1, 0.6), state)
    ax = the_axes(region_figure(ROBOT, limiter.region(state), result))
    for index, name in enumerate(ROBOT.wheel_names):
        for gid, angle in (
            (f"steer:{name}", result.window_bounds[index][4]),
            (f"steer_set:{name}", result.steer_set[index]),
        ):
            (line,) = lines_with(ax, gid)
            x = np.asarray(line.get_xdata(), dtype=float)
            y = np.asarray(line.get_ydata(), dtype=float)
            assert_allclose(math.atan2(y[1] - y[0], x[1] - x[0]), angle, atol=1e-12)
            assert_allclose([x.mean(), y.mean()], ROBOT.wheels[index].position, atol=1e-12)


def test_region_figure_pieces_lie_in_the_region() -> None:
    """Every drawn piece's midpoint is an ICR every wheel admits, on a border line."""
    tw = Twist(0.5, 0.0, 0.5)  # wheels consistent with an ICR at (0, 1) m
    angles, _ = inverse_kinematics(ROBOT, tw)
    state = WheelState(angles, (0.0,) * 4, (0.0,) * 4)
    limiter = Limiter(ROBOT)
    region = limiter.region(state)
    ax = the_axes(region_figure(ROBOT, region, limiter.step(Twist(0.5, 0.0, -0.45), state)))
    pieces = lines_with(ax, "piece")
    assert len(pieces) >= len(region.pieces) >= 3
    for line in pieces:
        x = np.asarray(line.get_xdata(), dtype=float)
        y = np.asarray(line.get_ydata(), dtype=float)
        for f in (0.25, 0.5, 0.75):
            point = (x[0] + f * (x[1] - x[0]), y[0] + f * (y[1] - y[0]))
            u = icr_to_unit(point, ROBOT.length_scale, ROBOT.reference_point)
            assert admits_all(region.constraints, u, 1e-7), point


def test_region_figure_icr_at_infinity(tmp_path: Path) -> None:
    limiter = Limiter(ROBOT)
    state = WheelState.at_rest(4, (0.5,) * 4)
    result = limiter.step(Twist(1.0, 0.0, 0.0), state)
    assert not result.feasible
    assert result.icr_point("desired") is None
    fig = region_figure(ROBOT, limiter.region(state), result)
    ax = the_axes(fig)
    (marker,) = lines_with(ax, "desired_icr")
    assert "infinity" in str(marker.get_label())
    # Straight forward motion: the ICR is at infinity to the left and right (along y).
    assert_allclose(np.asarray(marker.get_xdata(), dtype=float), [0.0, 0.0], atol=1e-12)
    labels = [text.get_text() for text in ax.get_legend().get_texts()]
    assert any("desired ICR at infinity" in label for label in labels)
    save_figure(fig, tmp_path / "infinity.png")
    assert (tmp_path / "infinity.png").stat().st_size > 0


def test_region_figure_icr_outside_an_explicit_view() -> None:
    region, result = turning_step(Twist(0.5, 0.0, 0.8))
    ax = the_axes(region_figure(ROBOT, region, result, extent=2.0))
    assert ax.get_xlim() == (-2.0, 2.0)
    assert ax.get_ylim() == (-2.0, 2.0)
    (chosen,) = lines_with(ax, "chosen_icr")  # at (0, 7.9) m: an arrow at the edge
    assert "off the view" in str(chosen.get_label())
    assert np.all(np.abs(np.asarray(chosen.get_ydata(), dtype=float)) <= 2.0)


def test_region_figure_without_result_and_when_empty() -> None:
    region, _ = turning_step(Twist(0.5, 0.0, 0.8))
    ax = the_axes(region_figure(ROBOT, region))
    assert not lines_with(ax, "desired_icr")
    assert not lines_with(ax, "chosen_icr")
    assert not [line for line in ax.get_lines() if str(line.get_gid()).startswith("steer")]
    # Measured wheels that disagree: no ICR fits every window.
    state = WheelState((0.2, 0.3, -0.2, -0.3), (1.0, 1.2, -1.0, -1.2), (0.0,) * 4)
    limiter = Limiter(ROBOT)
    result = limiter.step(Twist(0.3, 0.4, -1.0), state)
    empty = limiter.region(state)
    assert empty.empty and result.case == "least_violating"
    ax = the_axes(region_figure(ROBOT, empty, result))
    assert "empty" in ax.get_title()
    assert not lines_with(ax, "piece")


def test_region_figure_rejects_mismatches() -> None:
    region, result = turning_step(Twist(0.5, 0.0, 0.8))
    three = dataclasses.replace(ROBOT, wheels=ROBOT.wheels[:3])
    with pytest.raises(ValueError, match="region has 4 wheels"):
        region_figure(three, region)
    with pytest.raises(ValueError, match="extent"):
        region_figure(ROBOT, region, result, extent=-1.0)


def test_region_figure_layout_keeps_everything_inside() -> None:
    region, result = turning_step(Twist(0.5, 0.0, 0.8))
    assert_inside_figure(region_figure(ROBOT, region, result))
    limiter = Limiter(ROBOT)
    state = WheelState.at_rest(4, (0.5,) * 4)
    result = limiter.step(Twist(1.0, 0.0, 0.0), state)
    assert_inside_figure(region_figure(ROBOT, limiter.region(state), result))


# -- save_figure ----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("suffix", "magic"),
    [(".png", b"\x89PNG\r\n\x1a\n"), (".pdf", b"%PDF-"), (".svg", b"<?xml"), (".PNG", b"\x89PNG")],
)
def test_save_figure_formats(tmp_path: Path, suffix: str, magic: bytes) -> None:
    region, result = turning_step(Twist(0.5, 0.0, 0.8))
    target = tmp_path / "out" / f"region{suffix}"
    save_figure(region_figure(ROBOT, region, result), target)
    data = target.read_bytes()
    assert data.startswith(magic)
    if suffix == ".svg":
        assert b"<svg" in data
    assert [p.name for p in target.parent.iterdir()] == [target.name]  # no temporary left


def test_save_figure_pdf_is_reproducible(tmp_path: Path) -> None:
    # (SVG is not: matplotlib salts its ids randomly unless the global rcParam svg.hashsalt
    # is set, which a thread-safe module must not touch.)
    trace = synthetic_trace(ticks=20)
    for suffix in (".pdf",):
        first, second = tmp_path / f"a{suffix}", tmp_path / f"b{suffix}"
        save_figure(fig9(trace, ROBOT), first)
        save_figure(fig9(trace, ROBOT), second)
        assert first.read_bytes() == second.read_bytes()


def test_save_figure_rejects_other_suffixes(tmp_path: Path) -> None:
    region, _ = turning_step(Twist(0.5, 0.0, 0.8))
    fig = region_figure(ROBOT, region)
    with pytest.raises(OutputError, match=r"'\.txt'.*\.png, \.svg, \.pdf"):
        save_figure(fig, tmp_path / "figure.txt")
    with pytest.raises(OutputError, match="''"):
        save_figure(fig, tmp_path / "figure")
    assert list(tmp_path.iterdir()) == []


def test_save_figure_replaces_atomically(tmp_path: Path) -> None:
    target = tmp_path / "fig.png"
    target.write_bytes(b"old")
    region, _ = turning_step(Twist(0.5, 0.0, 0.8))
    save_figure(region_figure(ROBOT, region), target)
    assert target.read_bytes().startswith(b"\x89PNG")
    assert [p.name for p in tmp_path.iterdir()] == ["fig.png"]


def test_save_figure_unwritable_folder_is_an_output_error(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    region, _ = turning_step(Twist(0.5, 0.0, 0.8))
    with pytest.raises(OutputError, match="cannot create output file"):
        save_figure(region_figure(ROBOT, region), blocker / "fig.png")


def test_compare_figure_has_one_rate_axes_per_method_and_the_paths() -> None:
    from wmr_limit.plotting import compare_figure

    trace = synthetic_trace()
    for name in ROBOT.wheel_names:
        trace[f"steer_set_{name}"] = trace[f"steer_{name}"]
    fig = compare_figure({"paper": trace, "none": trace}, ROBOT)
    axes = axes_by_gid(fig)
    assert {"rate:paper", "rate:none", "paths"} <= set(axes)
    (line,) = lines_with(axes["rate:paper"], "rate:paper")
    angles = np.vstack([trace[f"steer_set_{w}"].to_numpy() for w in ROBOT.wheel_names])
    expected = np.max(np.abs(np.diff(angles, axis=1, prepend=angles[:, :1]) / ROBOT.period), axis=0)
    assert_allclose(np.asarray(line.get_ydata(), dtype=float), expected, atol=1e-9)
    (limit,) = lines_with(axes["rate:none"], "limit")
    assert_allclose(np.asarray(limit.get_ydata(), dtype=float), RATE)
    assert len(lines_with(axes["paths"], "path:none")) == 1
    assert len(lines_with(axes["paths"], "path:desired")) == 1


def test_compare_figure_rate_axes_share_one_scale_from_zero() -> None:
    from wmr_limit.plotting import compare_figure

    slow = synthetic_trace()
    for name in ROBOT.wheel_names:
        slow[f"steer_set_{name}"] = 0.3 * slow[f"steer_{name}"]
    fast = slow.copy()
    for name in ROBOT.wheel_names:
        fast[f"steer_set_{name}"] = 10.0 * slow[f"steer_set_{name}"]
    angles = np.vstack([fast[f"steer_set_{w}"].to_numpy() for w in ROBOT.wheel_names])
    peak = float(np.max(np.abs(np.diff(angles, axis=1)))) / ROBOT.period
    assert peak > RATE  # the fast method's rates, not the limit, set the scale
    axes = axes_by_gid(compare_figure({"slow": slow, "fast": fast}, ROBOT))
    for gid in ("rate:slow", "rate:fast"):
        assert_allclose(axes[gid].get_ylim(), (0.0, 1.05 * peak))
    # Both below the limit: the limit sets the scale.
    axes = axes_by_gid(compare_figure({"slow": slow}, ROBOT))
    assert_allclose(axes["rate:slow"].get_ylim(), (0.0, 1.05 * RATE))


def test_region_figure_wheel_admitting_every_icr_gets_no_wedge() -> None:
    wheels = list(ROBOT.wheels)
    fast = dataclasses.replace(wheels[2].limits, steer_rate=200.0, steer_accel=1e5)
    wheels[2] = dataclasses.replace(wheels[2], limits=fast)
    robot = dataclasses.replace(ROBOT, wheels=tuple(wheels))
    limiter = Limiter(robot)
    state = WheelState.at_rest(4)
    region = limiter.region(state)
    assert [c.free for c in region.constraints] == [False, False, True, False]
    ax = the_axes(region_figure(robot, region, limiter.step(Twist(0.5, 0.0, 0.8), state)))
    wedges = [str(p.get_gid()) for p in ax.patches if str(p.get_gid()).startswith("wedge:")]
    assert sorted(wedges) == sorted(f"wedge:{w}" for w in ("fl", "fr", "rr") for _ in range(2))
    labels = [text.get_text() for text in ax.get_legend().get_texts()]
    assert "rl: window spans pi, admits every ICR" in labels
    assert "ICRs rl admits" not in labels and "ICRs fl admits" in labels


@given(
    st.tuples(st.floats(-5.0, 5.0), st.floats(-5.0, 5.0)),
    st.tuples(st.floats(-1e3, 1e3), st.floats(-1e3, 1e3)).filter(lambda d: math.hypot(*d) > 1e-6),
    st.floats(0.1, 100.0),
    st.floats(0.05, 1.0),
)
def test_arrows_at_the_edge_lie_on_the_view_box_towards_the_icr(
    reference: tuple[float, float],
    direction: tuple[float, float],
    extent: float,
    fraction: float,
) -> None:
    """An ICR off the view is drawn at ``fraction`` of the way to the view box's edge."""
    x, y = _edge_point(reference, direction, extent, fraction)
    dx, dy = x - reference[0], y - reference[1]
    assert max(abs(dx), abs(dy)) == pytest.approx(fraction * extent, rel=1e-12)
    norm = math.hypot(*direction)
    along = (dx * direction[0] + dy * direction[1]) / norm
    across = (dx * direction[1] - dy * direction[0]) / norm
    assert along > 0.0 and abs(across) <= 1e-9 * extent


def test_fig9_draws_a_replay_trace_as_its_file_would() -> None:
    from wmr_limit.replay import replay
    from wmr_limit.run import trace_frame
    from wmr_limit.samples import fig9_log

    commands, _ = fig9_log(ROBOT)
    trace = replay(iter(commands[:200]), ROBOT).trace
    direct = axes_by_gid(fig9(trace, ROBOT))
    tabled = axes_by_gid(fig9(trace_frame(trace), ROBOT))
    for gid in ("b_rate", "c_path"):
        ours = [np.asarray(line.get_ydata(), dtype=float) for line in direct[gid].lines]
        theirs = [np.asarray(line.get_ydata(), dtype=float) for line in tabled[gid].lines]
        assert len(ours) == len(theirs) > 1
        for a, b in zip(ours, theirs, strict=True):
            assert_allclose(a, b, rtol=0, atol=0)
    (line,) = lines_with(direct["b_angle"], "wheel:fl")
    assert_allclose(np.asarray(line.get_ydata(), dtype=float), trace.steer[:, 0], rtol=0, atol=0)
