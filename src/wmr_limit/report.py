"""Text reports of run statistics: the human summary, tables, Markdown, JUnit XML, gates.

Pure formatting of the ``stats.json`` documents (:class:`wmr_limit.stats.LogStats`, from
:func:`wmr_limit.stats.compute_stats`); no I/O.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from xml.sax.saxutils import escape, quoteattr

from wmr_limit.stats import LogStats, TotalStats

StatsRow = tuple[str, LogStats, Sequence["GateFailure"]]
"""One log's row of a table: its label, its statistics and the thresholds it broke."""

__all__ = [
    "Gate",
    "GateFailure",
    "StatsRow",
    "check_gates",
    "junit_xml",
    "markdown_table",
    "summary",
    "text_table",
]


@dataclass(frozen=True, slots=True)
class Gate:
    """CI thresholds; None disables one.

    Attributes:
        max_infeasible_fraction: largest allowed fraction of infeasible desired ticks.
        max_limited_violations: largest allowed number of ticks whose limited set values
            break a steering limit (default 0).
        max_path_deviation: m, largest allowed deviation of the limited path from the
            desired one.
    """

    max_infeasible_fraction: float | None = None
    max_limited_violations: int | None = 0
    max_path_deviation: float | None = None


@dataclass(frozen=True, slots=True)
class GateFailure:
    name: str
    value: float
    threshold: float
    option: str

    def message(self, label: str) -> str:
        return f"{label}: {self.name} {_num(self.value)} > {_num(self.threshold)} ({self.option})"


def check_gates(stats: TotalStats, gate: Gate) -> list[GateFailure]:
    """The thresholds ``stats`` breaks."""
    checks = (
        ("infeasible fraction", gate.max_infeasible_fraction, float(stats["infeasible_fraction"]),
         "--max-infeasible-fraction"),
        ("limited violations", gate.max_limited_violations, int(stats["violations"]["limited"]),
         "--max-limited-violations"),
        ("path deviation (m)", gate.max_path_deviation,
         float(stats["path_deviation_max_m"]["limited"]), "--max-path-deviation"),
    )  # fmt: skip
    return [
        GateFailure(name, value, threshold, option)
        for name, threshold, value, option in checks
        if threshold is not None and value > threshold
    ]


def _num(value: float | int | None, digits: int = 3) -> str:
    """A number for a table: fixed point, or scientific when tiny or huge."""
    if value is None:
        return "-"
    if isinstance(value, int) or not math.isfinite(value):
        return str(value)
    if value != 0 and (abs(value) >= 1e4 or abs(value) < 1e-3):
        return f"{value:.{digits}g}"
    return f"{value:.{digits}f}"


def _pct(part: int, whole: int) -> str:
    return f"{100.0 * part / whole:.1f} %" if whole else "-"


def summary(label: str, stats: LogStats, out: str | None = None) -> str:
    """The few lines ``wmr-limit replay`` prints per log."""
    ticks = stats["ticks"]
    lim = stats["limits"]
    basis = stats["violation_basis"]
    against = " (set values outside the window of the measured state)"
    lines = [
        f"{label}: {ticks} ticks, {stats['duration_s']:.1f} s at {1 / stats['period_s']:.0f} Hz"
        f" (state {stats['state_source']}, servo {stats['servo']}, pilot {stats['pilot']})",
        f"  infeasible        {stats['infeasible_ticks']} ticks ({_pct(stats['infeasible_ticks'], ticks)}),"
        f" modified {stats['modified_ticks']} ({_pct(stats['modified_ticks'], ticks)})",
        f"  steering rate     max {_num(stats['steer_rate_max']['desired'])} rad/s desired ->"
        f" {_num(stats['steer_rate_max']['limited'])} rad/s limited (limit {_num(lim['steer_rate'])})",
        f"  steering accel    max {_num(stats['steer_accel_max']['desired'])} rad/s^2 desired ->"
        f" {_num(stats['steer_accel_max']['limited'])} rad/s^2 limited (limit {_num(lim['steer_accel'])})",
        f"  violating ticks   {stats['violations']['desired']} desired -> {stats['violations']['limited']} limited"
        + (against if basis == "measured_window" else ""),
        f"  wheel slip RMS    {_num(stats['slip_rms']['unlimited'])} m/s unlimited ->"
        f" {_num(stats['slip_rms']['limited'])} m/s limited",
        f"  path deviation    max {_num(stats['path_deviation_max_m']['unlimited'])} m unlimited,"
        f" {_num(stats['path_deviation_max_m']['limited'])} m limited",
        f"  limiter time      p50 {_num(stats['limiter_us']['p50'], 1)} us,"
        f" p99 {_num(stats['limiter_us']['p99'], 1)} us per tick",
    ]
    over_speed = stats["measured_over_speed_ticks"]
    if basis == "measured_window" and over_speed:
        lines.insert(
            5,
            f"  measured states   {over_speed} ticks with a wheel faster than its steering rate"
            " limit (its window: braking)",
        )
    for warning in stats.get("warnings", []):
        lines.append(f"  warning: {warning}")
    if out is not None:
        lines.append(f"  wrote {out}")
    return "\n".join(lines)


_COLUMNS = (
    "log",
    "ticks",
    "infeas. %",
    "modif. %",
    "viol. des",
    "viol. lim",
    "rate max (rad/s)",
    "accel max (rad/s^2)",
    "slip unl (m/s)",
    "slip lim (m/s)",
    "path dev. (m)",
    "status",
)
"""Table columns; maxima, slip and path deviation of the limited pipeline unless 'unl'."""


def _row(label: str, stats: TotalStats, failures: Sequence[GateFailure]) -> list[str]:
    ticks = stats["ticks"]
    return [
        label,
        str(ticks),
        f"{100.0 * stats['infeasible_ticks'] / ticks:.1f}" if ticks else "-",
        f"{100.0 * stats['modified_ticks'] / ticks:.1f}" if ticks else "-",
        str(stats["violations"]["desired"]),
        str(stats["violations"]["limited"]),
        _num(stats["steer_rate_max"]["limited"]),
        _num(stats["steer_accel_max"]["limited"]),
        _num(stats["slip_rms"]["unlimited"]),
        _num(stats["slip_rms"]["limited"]),
        _num(stats["path_deviation_max_m"]["limited"]),
        "FAIL" if failures else "ok",
    ]


def total_stats(all_stats: Sequence[TotalStats]) -> TotalStats:
    """Totals over several logs (sums of counts, maxima of maxima, tick-weighted RMS)."""
    ticks = sum(s["ticks"] for s in all_stats)
    infeasible = sum(s["infeasible_ticks"] for s in all_stats)

    def weighted_rms(values: Sequence[float]) -> float:
        if not ticks:
            return 0.0
        return math.sqrt(
            sum(v**2 * s["ticks"] for v, s in zip(values, all_stats, strict=True)) / ticks
        )

    return {
        "ticks": ticks,
        "infeasible_ticks": infeasible,
        "modified_ticks": sum(s["modified_ticks"] for s in all_stats),
        "infeasible_fraction": infeasible / ticks if ticks else 0.0,
        "violations": {
            "desired": sum(s["violations"]["desired"] for s in all_stats),
            "limited": sum(s["violations"]["limited"] for s in all_stats),
        },
        "steer_rate_max": {
            "desired": max(s["steer_rate_max"]["desired"] for s in all_stats),
            "limited": max(s["steer_rate_max"]["limited"] for s in all_stats),
        },
        "steer_accel_max": {
            "desired": max(s["steer_accel_max"]["desired"] for s in all_stats),
            "limited": max(s["steer_accel_max"]["limited"] for s in all_stats),
        },
        "slip_rms": {
            "unlimited": weighted_rms([s["slip_rms"]["unlimited"] for s in all_stats]),
            "limited": weighted_rms([s["slip_rms"]["limited"] for s in all_stats]),
        },
        "path_deviation_max_m": {
            "unlimited": max(s["path_deviation_max_m"]["unlimited"] for s in all_stats),
            "limited": max(s["path_deviation_max_m"]["limited"] for s in all_stats),
        },
    }


def _body(rows: Sequence[StatsRow], total_label: str) -> list[list[str]]:
    """One row per log, and a total when there are several."""
    body = [_row(label, stats, failures) for label, stats, failures in rows]
    if len(rows) > 1:
        failed = [f for _, _, fs in rows for f in fs]
        body.append(_row(total_label, total_stats([s for _, s, _ in rows]), failed))
    return body


def text_table(rows: Sequence[StatsRow]) -> str:
    """A plain-text table, one row per log and a total when there are several."""
    return format_table(_COLUMNS, _body(rows, "total"))


def markdown_table(rows: Sequence[StatsRow]) -> str:
    """The same table as Markdown (for CI job summaries)."""
    table = format_table(_COLUMNS, _body(rows, "**total**"), markdown=True)
    failures = [f.message(label) for label, _, fs in rows for f in fs]
    if failures:
        table += "\n\n" + "\n".join(f"- :x: {m}" for m in failures)
    return table


def junit_xml(
    rows: Sequence[StatsRow],
    errors: Sequence[tuple[str, str]] = (),
) -> str:
    """JUnit XML: one test case per log; a broken threshold is a failure, a bad input an error."""
    cases = []
    for label, _stats, failures in rows:
        attrs = f'classname="wmr-limit.stats" name={quoteattr(label)} time="0"'
        if failures:
            text = "\n".join(f.message(label) for f in failures)
            cases.append(
                f"  <testcase {attrs}>\n    <failure message={quoteattr(failures[0].message(label))}>"
                f"{escape(text)}</failure>\n  </testcase>"
            )
        else:
            cases.append(f"  <testcase {attrs}/>")
    for label, message in errors:
        attrs = f'classname="wmr-limit.stats" name={quoteattr(label)} time="0"'
        cases.append(
            f"  <testcase {attrs}>\n    <error message={quoteattr(message)}/>\n  </testcase>"
        )
    failed = sum(1 for _, _, fs in rows if fs)
    total = len(rows) + len(errors)
    return (
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        f'<testsuite name="wmr-limit stats" tests="{total}" failures="{failed}" errors="{len(errors)}">\n'
        + "\n".join(cases)
        + "\n</testsuite>\n"
    )


COMPARE_COLUMNS = (
    "log",
    "method",
    "viol. lim",
    "modif. %",
    "cmd dev. (m/s)",
    "slip lim (m/s)",
    "path dev. (m)",
    "rate max (rad/s)",
    "us/tick p50",
)


def compare_rows(runs: Sequence[tuple[str, str, LogStats]]) -> list[list[str]]:
    """Rows of the ``compare`` table from (log, method, stats)."""
    rows = []
    for label, method, stats in runs:
        ticks = stats["ticks"]
        rows.append(
            [
                label,
                method,
                str(stats["violations"]["limited"]),
                f"{100.0 * stats['modified_ticks'] / ticks:.1f}" if ticks else "-",
                _num(stats["command_deviation_rms"]["scaled"]),
                _num(stats["slip_rms"]["limited"]),
                _num(stats["path_deviation_max_m"]["limited"]),
                _num(stats["steer_rate_max"]["limited"]),
                _num(stats["limiter_us"]["p50"], 1),
            ]
        )
    return rows


def format_table(
    header: Sequence[str], rows: Sequence[Sequence[str]], *, markdown: bool = False, left: int = 1
) -> str:
    """A plain-text or Markdown table; the first ``left`` columns left-aligned, the rest right."""
    if markdown:
        lines = [
            "| " + " | ".join(header) + " |",
            "|" + "|".join(["---"] + ["---:"] * (len(header) - 1)) + "|",
        ]
        lines += ["| " + " | ".join(c.replace("|", "\\|") for c in r) + " |" for r in rows]
        return "\n".join(lines)
    widths = [max(len(header[i]), *(len(r[i]) for r in rows)) for i in range(len(header))]

    def line(cells: Sequence[str]) -> str:
        return "  ".join(
            c.ljust(w) if i < left else c.rjust(w)
            for i, (c, w) in enumerate(zip(cells, widths, strict=True))
        )

    return "\n".join([line(header), *(line(r) for r in rows)])
