"""The fleet report: ``wmr-limit stats`` over many logs as one table and one summary.

* :func:`stats_table`: one row per log, every figure of its ``stats.json`` flattened to a
  column (``violations.limited``, ``per_wheel.fl.steer_rate_max.limited``, ...), after
  ``log``, ``status`` (``ok``, ``FAIL``: a threshold broken, ``error``: no statistics),
  ``failed`` (the thresholds broken) and ``error`` (why there are no statistics).
  :func:`write_table` writes it as Parquet or CSV, by suffix.
* :func:`write_report`: a Markdown or HTML page, by suffix, with the counts, the worst logs
  first (:func:`worst_first`) and the distribution of each headline figure
  (:data:`FLEET_FIGURES`) as quantiles and as a histogram picture
  (:func:`wmr_limit.plotting.fleet_histograms`): beside a Markdown page as
  ``<stem>_histograms.png``, inside an HTML page.

Every file is written atomically.  Parquet needs pyarrow (the ``fleet`` extra).
"""

from __future__ import annotations

import base64
import html
import math
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from wmr_limit.errors import OutputError
from wmr_limit.io.atomic import atomic_path, atomic_write_text
from wmr_limit.plotting import fleet_histograms, save_figure
from wmr_limit.report import Gate, check_gates, format_table
from wmr_limit.stats import LogStats
from wmr_limit.urls import FLEET_EXTRA

__all__ = [
    "FLEET_FIGURES",
    "REPORT_FORMATS",
    "TABLE_FORMATS",
    "Outcome",
    "flatten",
    "stats_table",
    "worst_first",
    "write_report",
    "write_table",
]

Outcome = tuple[str, LogStats | str]
"""One log of a fleet: its label, and its statistics or the error message that stands for them."""

TABLE_FORMATS = (".parquet", ".csv")
REPORT_FORMATS = (".md", ".html")

FLEET_FIGURES: tuple[tuple[str, str], ...] = (
    ("duration_s", "log duration (s)"),
    ("infeasible_fraction", "infeasible ticks (fraction)"),
    ("modified_fraction", "modified ticks (fraction)"),
    ("violations.desired", "violating ticks, desired"),
    ("violations.limited", "violating ticks, limited"),
    ("steer_rate_max.limited", "steering rate max, limited (rad/s)"),
    ("steer_accel_max.limited", "steering accel max, limited (rad/s^2)"),
    ("slip_rms.limited", "wheel slip RMS, limited (m/s)"),
    ("path_deviation_max_m.limited", "path deviation max, limited (m)"),
    ("command_deviation_rms.scaled", "command deviation RMS (m/s)"),
    ("limiter_us.p99", "limiter time p99 (us)"),
)
"""The columns the report shows the distribution of, with their labels."""

_GATED = {
    "infeasible_fraction": "max_infeasible_fraction",
    "violations.limited": "max_limited_violations",
    "path_deviation_max_m.limited": "max_path_deviation",
}
"""Columns a :class:`~wmr_limit.report.Gate` threshold applies to, and its field."""

_LEADING = ("log", "status", "failed", "error")
_COUNTED = ("cases.", "flags.")  # a case or flag no tick had is absent from stats.json: 0
_WORST_KEYS = ("violations.limited", "path_deviation_max_m.limited", "infeasible_fraction")
_STATUS_RANK = {"error": 0, "FAIL": 1, "ok": 2}
_WORST_SHOWN = 20

_WORST_COLUMNS = (
    ("ticks", "ticks"),
    ("violations.limited", "viol. lim"),
    ("path_deviation_max_m.limited", "path dev. (m)"),
    ("infeasible_fraction", "infeas. %"),
    ("slip_rms.limited", "slip lim (m/s)"),
    ("steer_rate_max.limited", "rate max (rad/s)"),
)


def flatten(document: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested figures as dotted columns; a list (the warnings) as ``.count`` and ``.text``."""
    flat: dict[str, Any] = {}
    for key, value in document.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            flat.update(flatten(value, f"{name}."))
        elif isinstance(value, list | tuple):
            flat[f"{name}.count"] = len(value)
            flat[f"{name}.text"] = " | ".join(map(str, value))
        else:
            flat[name] = value
    return flat


def stats_table(outcomes: Sequence[Outcome], gate: Gate | None = None) -> pd.DataFrame:
    """One row per log, in the given order (see the module docstring); ``gate`` decides the
    ``status`` of the logs with statistics (None: the default :class:`~wmr_limit.report.Gate`)."""
    gate = Gate() if gate is None else gate
    records = []
    for label, outcome in outcomes:
        if isinstance(outcome, str):
            records.append({"log": label, "status": "error", "failed": "", "error": outcome})
            continue
        failures = check_gates(outcome, gate)
        records.append(
            {
                "log": label,
                "status": "FAIL" if failures else "ok",
                "failed": "; ".join(f.message(label) for f in failures),
                "error": "",
                **flatten(outcome),
            }
        )
    table = pd.DataFrame.from_records(records, columns=None)
    for name in _LEADING:
        if name not in table:
            table[name] = pd.Series(dtype=object)
    with_stats = table["status"] != "error"
    for name in table.columns:
        if str(name).startswith(_COUNTED):
            table.loc[with_stats, name] = table.loc[with_stats, name].fillna(0)
    figures = [c for c in table.columns if c not in _LEADING]
    ordered: pd.DataFrame = table[[*_LEADING, *figures]]
    return ordered


def write_table(table: pd.DataFrame, path: Path) -> None:
    """Write ``table`` as Parquet (``.parquet``) or CSV (``.csv``), atomically.

    Raises:
        OutputError: another suffix; pyarrow missing for Parquet; the file cannot be written.
    """
    suffix = path.suffix.lower()
    if suffix not in TABLE_FORMATS:
        raise OutputError(
            f"{path}: cannot write a table with suffix '{path.suffix}'; use"
            f" {' or '.join(TABLE_FORMATS)}"
        )
    try:
        with atomic_path(path) as temporary:
            if suffix == ".csv":
                table.to_csv(temporary, index=False)
            else:
                table.to_parquet(temporary, index=False, engine="pyarrow")
    except ImportError as err:
        raise OutputError(
            f"{path}: writing Parquet needs pyarrow, part of the fleet extra: {FLEET_EXTRA};"
            " or write .csv"
        ) from err
    except OSError as err:
        raise OutputError(f"{path}: cannot write the table: {err}") from err


def worst_first(table: pd.DataFrame) -> pd.DataFrame:
    """The rows worst first: errors, then broken thresholds, then by limited violations, path
    deviation and infeasible fraction, each largest first; ties in the given order."""
    keys = pd.DataFrame({"rank": table["status"].map(_STATUS_RANK)})
    for i, name in enumerate(_WORST_KEYS):
        column = table[name] if name in table else pd.Series(np.nan, index=table.index)
        keys[f"k{i}"] = -pd.to_numeric(column, errors="coerce").fillna(-math.inf)
    order = keys.sort_values(list(keys.columns), kind="stable").index
    worst: pd.DataFrame = table.loc[order]
    return worst


def _number(value: Any, digits: int = 3) -> str:
    """A figure for a report table: whole numbers as such, else fixed or scientific."""
    if value is None or isinstance(value, str):
        return value or "-"
    number = float(value)
    if math.isnan(number):
        return "-"
    if number.is_integer() and abs(number) < 1e15:
        return str(int(number))
    if abs(number) >= 1e4 or abs(number) < 1e-3:
        return f"{number:.{digits}g}"
    return f"{number:.{digits}f}"


def _worst_rows(table: pd.DataFrame, shown: int) -> tuple[list[str], list[list[str]]]:
    header = ["log", "status", "why", *(title for _, title in _WORST_COLUMNS)]
    rows = []
    for _, row in worst_first(table).head(shown).iterrows():
        cells = [str(row["log"]), str(row["status"]), str(row["error"] or row["failed"])]
        for name, _ in _WORST_COLUMNS:
            value = row[name] if name in row.index else None
            if name == "infeasible_fraction" and value is not None and not pd.isna(value):
                value = 100.0 * float(value)
                cells.append(f"{value:.1f}")
            else:
                cells.append(_number(value))
        rows.append(cells)
    return header, rows


def _distribution_rows(table: pd.DataFrame) -> tuple[list[str], list[list[str]]]:
    header = ["figure", "logs", "min", "p50", "p90", "p99", "max", "mean"]
    rows = []
    for name, title in FLEET_FIGURES:
        if name not in table:
            continue
        values = pd.to_numeric(table[name], errors="coerce").to_numpy(dtype=np.float64)
        values = values[np.isfinite(values)]
        if not values.size:
            continue
        figures = [*np.percentile(values, [0, 50, 90, 99, 100]), values.mean()]
        rows.append([title, str(values.size), *(_number(float(q)) for q in figures)])
    return header, rows


def _histograms(table: pd.DataFrame, gate: Gate, title: str) -> Any | None:
    figures = []
    for name, label in FLEET_FIGURES:
        if name not in table:
            continue
        values = pd.to_numeric(table.loc[table["status"] != "error", name], errors="coerce")
        threshold = getattr(gate, _GATED[name]) if name in _GATED else None
        figures.append((label, values.to_numpy(dtype=np.float64).tolist(), threshold))
    if not figures or not any(values for _, values, _ in figures):
        return None
    return fleet_histograms(figures, title=title)


def _counts(table: pd.DataFrame) -> str:
    status = table["status"].value_counts()
    return (
        f"{len(table)} logs: {status.get('ok', 0)} ok, {status.get('FAIL', 0)} broke a"
        f" threshold, {status.get('error', 0)} without statistics (errors)."
    )


def _thresholds(gate: Gate) -> str:
    parts = [
        f"{flag} {value}"
        for flag, value in (
            ("--max-infeasible-fraction", gate.max_infeasible_fraction),
            ("--max-limited-violations", gate.max_limited_violations),
            ("--max-path-deviation", gate.max_path_deviation),
        )
        if value is not None
    ]
    return "Thresholds: " + (", ".join(parts) if parts else "none") + "."


def write_report(
    table: pd.DataFrame,
    path: Path,
    *,
    gate: Gate | None = None,
    title: str = "wmr-limit fleet report",
    shown: int = _WORST_SHOWN,
) -> list[Path]:
    """Write the summary of :func:`stats_table`'s ``table`` as Markdown (``.md``) or HTML
    (``.html``), atomically; the files written (a Markdown page's picture first).

    Raises:
        OutputError: another suffix, or a file that cannot be written.
    """
    gate = Gate() if gate is None else gate
    suffix = path.suffix.lower()
    if suffix not in REPORT_FORMATS:
        raise OutputError(
            f"{path}: cannot write a report with suffix '{path.suffix}'; use"
            f" {' or '.join(REPORT_FORMATS)}"
        )
    worst = _worst_rows(table, shown)
    spread = _distribution_rows(table)
    figure = _histograms(table, gate, f"{title}: {len(table)} logs")
    shown_text = (
        f"The worst {min(shown, len(table))} of {len(table)} logs (every log: `--table`)."
        if len(table) > shown
        else "Every log, worst first."
    )
    if suffix == ".md":
        written = []
        picture = path.with_name(f"{path.stem}_histograms.png")
        if figure is not None:
            save_figure(figure, picture)
            written.append(picture)
        lines = [f"# {title}", "", _counts(table), _thresholds(gate), "", "## Worst logs", ""]
        lines += [shown_text, "", format_table(*worst, markdown=True, left=3), ""]
        lines += ["## Distribution", ""]
        if figure is not None:
            lines += [f"![The distribution of each figure over the logs]({picture.name})", ""]
        if spread[1]:
            lines += [format_table(*spread, markdown=True), ""]
        atomic_write_text(path, "\n".join(lines))
        return [*written, path]
    picture_html = ""
    if figure is not None:
        with tempfile.TemporaryDirectory(prefix="wmr-limit-report-") as folder:
            png = Path(folder) / "histograms.png"
            save_figure(figure, png)
            encoded = base64.b64encode(png.read_bytes()).decode("ascii")
        picture_html = (
            f'<img alt="The distribution of each figure over the logs"'
            f' src="data:image/png;base64,{encoded}" style="max-width:100%">'
        )
    page = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f"<title>{html.escape(title)}</title>",
        "<style>body{font-family:sans-serif;margin:2em}table{border-collapse:collapse}"
        "td,th{border:1px solid #ccc;padding:2px 6px}td.n{text-align:right}"
        "tr.FAIL td,tr.error td{background:#fdd}</style>",
        "</head><body>",
        f"<h1>{html.escape(title)}</h1>",
        f"<p>{html.escape(_counts(table))} {html.escape(_thresholds(gate))}</p>",
        "<h2>Worst logs</h2>",
        f"<p>{html.escape(shown_text.replace('`', ''))}</p>",
        _html_table(*worst, left=3, status_column=1),
        "<h2>Distribution</h2>",
        picture_html,
        _html_table(*spread, left=1) if spread[1] else "",
        "</body></html>",
        "",
    ]
    atomic_write_text(path, "\n".join(page))
    return [path]


def _html_table(
    header: Sequence[str], rows: Sequence[Sequence[str]], *, left: int, status_column: int = -1
) -> str:
    lines = ["<table>", "<tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in header) + "</tr>"]
    for row in rows:
        kind = f' class="{html.escape(row[status_column])}"' if status_column >= 0 else ""
        cells = "".join(
            f"<td>{html.escape(c)}</td>" if i < left else f'<td class="n">{html.escape(c)}</td>'
            for i, c in enumerate(row)
        )
        lines.append(f"<tr{kind}>{cells}</tr>")
    lines.append("</table>")
    return "\n".join(lines)
