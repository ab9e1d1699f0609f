"""The trace of a replay: one row per tick, every column defined once, here.

:class:`Trace` holds the columns as arrays; its fields, in declaration order, are the
registry that the replay fills, ``trace.csv`` is written and read by, and statistics and
plots read from.  A field's metadata gives its unit, its meaning and whether it is a
per-wheel group: a per-wheel field is a ``(ticks, wheels)`` array, written as one column
``<group>_<wheel>`` per wheel in the robot's wheel order.

Time: ``t`` is seconds since the log's first message (any topic; the log time of that
message is ``start_time_ns`` in ``run.json``); ticks lie on the grid ``k T`` of that clock.
Frames and units: REP 103, SI (m, s, rad).  ``_des`` is the log's (desired) command, the
desired path and the unlimited pipeline's set values, ``_opt`` / no suffix the limited
pipeline, ``_unl`` the unlimited pipeline (-> inverse kinematics -> servo), ``_pilot`` the
pilot's commands (present when the replay was piloted), ``_meas`` the log's measured wheel
states (present when the log has them).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "Column",
    "Trace",
    "trace_column_names",
    "trace_columns",
    "wheel_column",
]

FloatArray = NDArray[np.float64]
ColumnKind = Literal["float", "bool", "text"]
OptionalGroup = Literal["measured", "piloted"]


@dataclass(frozen=True, slots=True)
class Column:
    """One trace column (or per-wheel group) as the registry describes it.

    Attributes:
        name: the field name; a per-wheel group's columns are ``<name>_<wheel>``.
        unit: SI unit (``""`` for flags and labels).
        doc: what the column holds.
        kind: ``float``, ``bool`` (written 0/1) or ``text``.
        per_wheel: whether it is a ``(ticks, wheels)`` group.
        optional: present only for some replays (see ``present_with``).
        present_with: for an optional column, when it is present: ``"measured"`` (the log
            has wheel states) or ``"piloted"`` (the replay ran the pilot); ``""`` otherwise.
    """

    name: str
    unit: str
    doc: str
    kind: ColumnKind
    per_wheel: bool
    optional: bool
    present_with: OptionalGroup | Literal[""] = ""


def column(
    unit: str, doc: str, kind: ColumnKind = "float", *, optional: OptionalGroup | None = None
) -> Any:
    """A :class:`Trace` field for a one-value-per-tick column (the registry's entry);
    ``optional`` ones (present only with that group) default to None."""
    meta = {"unit": unit, "doc": doc, "kind": kind, "wheel": False}
    if optional is not None:
        return dataclasses.field(default=None, metadata={**meta, "optional": optional})
    return dataclasses.field(metadata=meta)


def wheel_group(unit: str, doc: str, *, optional: OptionalGroup | None = None) -> Any:
    """A :class:`Trace` field for a per-wheel group; ``optional`` ones default to None."""
    meta = {"unit": unit, "doc": doc, "kind": "float", "wheel": True}
    if optional is not None:
        return dataclasses.field(default=None, metadata={**meta, "optional": optional})
    return dataclasses.field(metadata=meta)


@dataclass(slots=True, kw_only=True)
class Trace:
    """The replay's columns, one row per tick (fields in ``trace.csv`` order).

    Per-wheel fields are ``(ticks, wheels)`` float arrays in the order of
    :attr:`wheel_names`; the others are 1-D arrays of length :attr:`ticks`.
    """

    wheel_names: tuple[str, ...]
    t: FloatArray = column("s", "time since the log's first message (the tick grid k T)")
    vx_des: FloatArray = column("m/s", "log's (desired) command, x (zero-order hold; 0 when stale)")
    vy_des: FloatArray = column("m/s", "log's (desired) command, y")
    omega_des: FloatArray = column("rad/s", "log's (desired) command, yaw rate")
    vx_opt: FloatArray = column("m/s", "limited (optimized) command, x")
    vy_opt: FloatArray = column("m/s", "limited command, y")
    omega_opt: FloatArray = column("rad/s", "limited command, yaw rate")
    feasible: NDArray[np.bool_] = column("", "the desired command was feasible", "bool")
    modified: NDArray[np.bool_] = column("", "the limiter changed the command", "bool")
    case: NDArray[np.object_] = column("", "the limiter's case (feasible, border, ...)", "text")
    steer_des: FloatArray = wheel_group(
        "rad", "unlimited pipeline: steering set value (IK of its command: the log's or pilot's)"
    )
    steer_set: FloatArray = wheel_group("rad", "steering set value of the limited command")
    steer_lo: FloatArray = wheel_group("rad", "steering window, lower bound (Eq. 11-13)")
    steer_hi: FloatArray = wheel_group("rad", "steering window, upper bound (Eq. 11-13)")
    steer: FloatArray = wheel_group("rad", "limited pipeline: servo steering angle")
    steer_rate: FloatArray = wheel_group("rad/s", "limited pipeline: servo steering rate")
    steer_accel: FloatArray = wheel_group("rad/s^2", "limited pipeline: servo steering accel")
    drive_set: FloatArray = wheel_group("rad/s", "limited pipeline: drive joint speed set value")
    drive: FloatArray = wheel_group("rad/s", "limited pipeline: servo drive joint speed")
    steer_unl: FloatArray = wheel_group("rad", "unlimited pipeline: servo steering angle")
    steer_rate_unl: FloatArray = wheel_group("rad/s", "unlimited pipeline: servo steering rate")
    steer_accel_unl: FloatArray = wheel_group("rad/s^2", "unlimited pipeline: steering accel")
    drive_unl: FloatArray = wheel_group("rad/s", "unlimited pipeline: servo drive joint speed")
    steer_meas: FloatArray | None = wheel_group(
        "rad", "measured steering angle (the log's, zero-order hold)", optional="measured"
    )
    drive_meas: FloatArray | None = wheel_group(
        "rad/s", "measured drive joint speed (the log's)", optional="measured"
    )
    x: FloatArray = column("m", "limited pipeline: odometry path, x (start frame)")
    y: FloatArray = column("m", "limited pipeline: odometry path, y")
    yaw: FloatArray = column("rad", "limited pipeline: odometry heading")
    x_des: FloatArray = column("m", "desired path (integral of the log's commands), x")
    y_des: FloatArray = column("m", "desired path, y")
    yaw_des: FloatArray = column("rad", "desired path, heading")
    x_unl: FloatArray = column("m", "unlimited pipeline: odometry path, x")
    y_unl: FloatArray = column("m", "unlimited pipeline: odometry path, y")
    yaw_unl: FloatArray = column("rad", "unlimited pipeline: odometry heading")
    slip: FloatArray = column("m/s", "limited pipeline: RMS wheel slip against a rigid body")
    slip_unl: FloatArray = column("m/s", "unlimited pipeline: RMS wheel slip")
    limiter_us: FloatArray = column("us", "time the limiter took for the tick")
    icr_distance: FloatArray = column("rad", "angle from the desired to the chosen ICR (Eq. 27)")
    violation: FloatArray = column("rad", "largest window violation of the chosen ICR")
    vx_pilot: FloatArray | None = column(
        "m/s", "limited pipeline: the pilot's command (the limiter's input), x", optional="piloted"
    )
    vy_pilot: FloatArray | None = column(
        "m/s", "limited pipeline: the pilot's command, y", optional="piloted"
    )
    omega_pilot: FloatArray | None = column(
        "rad/s", "limited pipeline: the pilot's command, yaw rate", optional="piloted"
    )
    vx_pilot_unl: FloatArray | None = column(
        "m/s", "unlimited pipeline: the pilot's command (to inverse kinematics), x",
        optional="piloted",
    )  # fmt: skip
    vy_pilot_unl: FloatArray | None = column(
        "m/s", "unlimited pipeline: the pilot's command, y", optional="piloted"
    )
    omega_pilot_unl: FloatArray | None = column(
        "rad/s", "unlimited pipeline: the pilot's command, yaw rate", optional="piloted"
    )

    @property
    def ticks(self) -> int:
        return int(self.t.shape[0])

    @property
    def measured(self) -> bool:
        """Whether the log's measured wheel states are in the trace."""
        return self.steer_meas is not None

    @property
    def piloted(self) -> bool:
        """Whether the replay ran the pilot (its commands are in the trace)."""
        return self.vx_pilot is not None

    def wheels(self, group: str) -> FloatArray:
        """A per-wheel group as a ``(ticks, wheels)`` float array."""
        value = getattr(self, group) if _is_wheel_group(group) else None
        if value is None:
            raise KeyError(f"the trace has no per-wheel group {group!r}")
        return np.asarray(value, dtype=np.float64)

    def columns(self) -> Iterator[tuple[str, NDArray[Any]]]:
        """Every present column as ``(name, 1-D array)``, in ``trace.csv`` order."""
        for spec in trace_columns():
            value = getattr(self, spec.name)
            if value is None:
                continue
            if spec.per_wheel:
                for i, wheel in enumerate(self.wheel_names):
                    yield wheel_column(spec.name, wheel), value[:, i]
            else:
                yield spec.name, value

    def column_names(self) -> list[str]:
        """The present columns' names in ``trace.csv`` order."""
        return trace_column_names(self.wheel_names, measured=self.measured, piloted=self.piloted)

    @classmethod
    def from_columns(cls, columns: Mapping[str, NDArray[Any]], wheel_names: Sequence[str]) -> Trace:
        """The trace from flat columns (a ``trace.csv`` read back, or a DataFrame).

        Raises:
            KeyError: a required column is missing (its name is the message).
        """
        names = tuple(wheel_names)
        values: dict[str, Any] = {}
        for spec in trace_columns():
            if spec.per_wheel:
                keys = [wheel_column(spec.name, w) for w in names]
                if spec.optional and keys[0] not in columns:
                    continue
                for key in keys:
                    if key not in columns:
                        raise KeyError(key)
                values[spec.name] = np.column_stack(
                    [np.asarray(columns[k], dtype=np.float64) for k in keys]
                ).reshape(-1, len(names))
            else:
                if spec.optional and spec.name not in columns:
                    continue
                if spec.name not in columns:
                    raise KeyError(spec.name)
                values[spec.name] = np.asarray(columns[spec.name], dtype=_DTYPES[spec.kind])
        return cls(wheel_names=names, **values)


_DTYPES: dict[ColumnKind, type[Any]] = {"float": np.float64, "bool": np.bool_, "text": object}


def trace_columns() -> tuple[Column, ...]:
    """The registry: every trace column (group), in ``trace.csv`` order."""
    return _REGISTRY


def trace_column_names(
    wheel_names: Sequence[str], *, measured: bool = False, piloted: bool = False
) -> list[str]:
    """The trace's flat column names in file order; ``measured`` adds the log's states,
    ``piloted`` the pilot's commands."""
    present = {"measured": measured, "piloted": piloted}
    names: list[str] = []
    for spec in _REGISTRY:
        if spec.optional and not present[spec.present_with]:
            continue
        if spec.per_wheel:
            names += [wheel_column(spec.name, w) for w in wheel_names]
        else:
            names.append(spec.name)
    return names


def wheel_column(group: str, wheel: str) -> str:
    """The flat column name of ``wheel``'s value in a per-wheel group."""
    return f"{group}_{wheel}"


def _registry() -> tuple[Column, ...]:
    columns = []
    for field in dataclasses.fields(Trace):
        if not field.metadata:
            continue  # wheel_names
        meta = field.metadata
        columns.append(
            Column(
                name=field.name,
                unit=meta["unit"],
                doc=meta["doc"],
                kind=meta["kind"],
                per_wheel=meta["wheel"],
                optional="optional" in meta,
                present_with=meta.get("optional", ""),
            )
        )
    return tuple(columns)


_REGISTRY = _registry()
_WHEEL_GROUPS = frozenset(c.name for c in _REGISTRY if c.per_wheel)


def _is_wheel_group(group: str) -> bool:
    return group in _WHEEL_GROUPS
