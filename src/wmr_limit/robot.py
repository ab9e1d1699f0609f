"""Robot description: steered wheels, their limits, and the control period.

Frames and units follow REP 103: the robot frame has x forward, y left, z up; angles are
counter-clockwise from +x in radians; lengths in metres, time in seconds.  (The paper drives
towards +y and measures angles from the y axis; its frame is this one turned by +90 degrees,
so a steering angle has the same number in both.)

A robot is read from TOML (:func:`load_robot`) or taken from :func:`paper_robot`, the platform
of the paper's experiment.  :meth:`Robot.validate` raises :class:`~wmr_limit.errors.ConfigError`
naming the key and the fix; every constructor here validates.
"""

from __future__ import annotations

import math
import re
import stat
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from wmr_limit._compat import tomllib
from wmr_limit.errors import ConfigError

__all__ = [
    "Limits",
    "PilotGains",
    "Robot",
    "Wheel",
    "load_robot",
    "paper_robot",
    "parse_robot",
    "robot_to_toml",
]

_LIMIT_KEYS = ("steer_rate", "steer_accel", "wheel_speed", "wheel_accel")
_PILOT_GAINS = ("kx", "ky", "kyaw")
_PILOT_KEYS = (*_PILOT_GAINS, "max_correction", "max_yaw_correction")
_ROBOT_KEYS = ("name", "period", "reference_point", "length_scale", "limits", "wheels", "pilot")
_WHEEL_KEYS = ("name", "position", "radius", "steer_joint", "drive_joint", *_LIMIT_KEYS)

#: Plausible control periods, s: beyond them a value is a unit mix-up (ms for s) or a typo.
MIN_PERIOD = 1e-6
MAX_PERIOD = 10.0
#: Largest |coordinate|, wheel radius and length_scale, m: a robot is not kilometres wide, and
#: far larger lengths overflow the limiter's float arithmetic.
MAX_LENGTH = 1e3
#: Most wheels a robot may have: a robot has a handful; far more is a generated file gone
#: wrong, and every tick's work grows with the count.
MAX_WHEELS = 64
#: Largest robot file, bytes: a robot file of MAX_WHEELS wheels, every key set, is ~20 kB.
MAX_ROBOT_FILE_BYTES = 1 << 20
#: Closest two steering axes may be, m.
_MIN_WHEEL_SPACING = 1e-6
# Wheel names become CSV columns (steer_<name>) and JSON fields: no commas, quotes or spaces.
_WHEEL_NAME = re.compile(r"[\w.\-]+")


@dataclass(frozen=True, slots=True)
class Limits:
    """Actuator limits of one wheel module, SI units.

    Attributes:
        steer_rate: maximum |steering rate|, rad/s (paper: phi_dot_max).
        steer_accel: maximum |steering acceleration|, rad/s^2 (paper: phi_ddot_max).
        wheel_speed: maximum |wheel ground speed|, m/s, or None for unbounded.
        wheel_accel: maximum |wheel ground acceleration|, m/s^2, or None for unbounded.
    """

    steer_rate: float
    steer_accel: float
    wheel_speed: float | None = None
    wheel_accel: float | None = None

    def validate(self, *, key: str = "limits", path: Path | None = None) -> None:
        """Raise :class:`ConfigError` unless every limit is a positive finite number."""
        for name in _LIMIT_KEYS:
            value = getattr(self, name)
            if value is None and name in ("wheel_speed", "wheel_accel"):
                continue
            if not _is_positive_finite(value):
                raise ConfigError(
                    f"must be a positive finite number, got {value!r}; give the limit in SI units"
                    f" ({_unit(name)})",
                    path=path,
                    key=f"{key}.{name}",
                )


@dataclass(frozen=True, slots=True)
class PilotGains:
    """The pilot's gains (:mod:`wmr_limit.pilot`): proportional feedback on the pose error,
    in the robot frame, and bounds on that feedback.

    Attributes:
        kx: vx correction per m of position error along the robot's x axis, 1/s.
        ky: vy correction per m of position error along the robot's y axis, 1/s.
        kyaw: omega correction per rad of heading error, 1/s.
        max_correction: m/s, the largest translational correction (the length of
            ``(kx e_x, ky e_y)``); the feedforward is never cut.
        max_yaw_correction: rad/s, the largest yaw-rate correction.

    The default gains close an error with a time constant of 0.25 s, as FRC path followers
    are tuned (PathPlanner's examples use 5 1/s).  A gain times the control period must not
    exceed 1: beyond that the correction overshoots the error within one tick.  The bounds
    keep a pipeline that cannot follow (the unlimited one, its servos saturated, its wheels
    slipping) from winding its corrections up without end.
    """

    kx: float = 4.0
    ky: float = 4.0
    kyaw: float = 4.0
    max_correction: float = 1.0
    max_yaw_correction: float = 2.0

    def validate(self, period: float, *, path: Path | None = None) -> None:
        """Raise :class:`ConfigError` (key ``pilot.<name>``) unless every gain is a finite
        number in [0, 1 / period] and every bound a positive finite number."""
        for name in ("max_correction", "max_yaw_correction"):
            value = getattr(self, name)
            if not _is_positive_finite(value):
                unit = "m/s" if name == "max_correction" else "rad/s"
                raise ConfigError(
                    f"must be a positive finite number in {unit}, got {value!r}; it bounds the"
                    f" pilot's correction (default {getattr(PilotGains(), name)!r} {unit})",
                    path=path,
                    key=f"pilot.{name}",
                )
        for name in _PILOT_GAINS:
            value = getattr(self, name)
            ok = isinstance(value, int | float) and not isinstance(value, bool)
            if not (ok and math.isfinite(value) and value >= 0):
                raise ConfigError(
                    f"must be a finite gain >= 0 in 1/s, got {value!r}; 4.0 closes a pose"
                    " error with a time constant of 0.25 s, 0 turns this feedback off",
                    path=path,
                    key=f"pilot.{name}",
                )
            if value * period > 1.0:
                raise ConfigError(
                    f"gain {value!r} 1/s times the control period {period!r} s is"
                    f" {value * period:.3g}, above 1: the correction would overshoot the error"
                    f" every tick; use at most {1.0 / period:.6g} 1/s",
                    path=path,
                    key=f"pilot.{name}",
                )


@dataclass(frozen=True, slots=True)
class Wheel:
    """One steered wheel module.

    Attributes:
        name: unique name, used for CSV columns and log fields.
        position: (x, y) of the steering axis in the robot frame, m.
        radius: wheel radius, m; converts wheel angular speed (rad/s) to ground speed (m/s).
        steer_joint: joint name of the steering actuator in ``sensor_msgs/JointState``.
        drive_joint: joint name of the drive actuator in ``sensor_msgs/JointState``.
        limits: the limits of this module (the robot's ``[limits]`` with any per-wheel override).
    """

    name: str
    position: tuple[float, float]
    radius: float
    steer_joint: str
    drive_joint: str
    limits: Limits


@dataclass(frozen=True, slots=True)
class Robot:
    """A wheeled mobile robot with two or more steered wheels.

    Attributes:
        name: a label for reports.
        period: control period T, s (paper Eq. 10-12).
        wheels: the wheel modules, in the order used by every per-wheel array.
        reference_point: the point (x, y) in the robot frame, m, at which chassis twists
            (vx, vy, omega) are given; normally the origin of base_link.
        length_scale: L, m, the length that makes omega commensurate with vx, vy (a twist's
            size is sqrt(vx^2 + vy^2 + (L omega)^2)); it sets where the ICR distance measure
            switches from 'near the robot' to 'towards infinity'.  Default: the largest
            distance of a wheel from the reference point.
        pilot: the gains of the path controller a replay puts in front of the limiter
            (the robot file's ``[pilot]`` table; :mod:`wmr_limit.pilot`).
        joint_prefix: put before every ``steer_joint`` and ``drive_joint`` to give the joint
            names logs carry (a namespace such as ``robot1/``); :attr:`steer_joints` and
            :attr:`drive_joints` are the names with it.  Default: none.
    """

    name: str
    period: float
    wheels: tuple[Wheel, ...]
    reference_point: tuple[float, float] = (0.0, 0.0)
    length_scale: float = field(default=0.0)
    pilot: PilotGains = field(default_factory=PilotGains)
    joint_prefix: str = ""

    def __post_init__(self) -> None:
        if (
            self.length_scale == 0.0
            and self.wheels
            and all(len(w.position) == 2 for w in self.wheels)
            and len(self.reference_point) == 2
        ):
            px, py = self.reference_point
            scale = max(math.hypot(w.position[0] - px, w.position[1] - py) for w in self.wheels)
            object.__setattr__(self, "length_scale", scale)
        self.validate()

    @property
    def wheel_names(self) -> tuple[str, ...]:
        return tuple(w.name for w in self.wheels)

    @property
    def steer_joints(self) -> tuple[str, ...]:
        """Each wheel's steering joint as logs name it: :attr:`joint_prefix` + ``steer_joint``."""
        return tuple(self.joint_prefix + w.steer_joint for w in self.wheels)

    @property
    def drive_joints(self) -> tuple[str, ...]:
        """Each wheel's drive joint as logs name it: :attr:`joint_prefix` + ``drive_joint``."""
        return tuple(self.joint_prefix + w.drive_joint for w in self.wheels)

    def validate(self, path: Path | None = None) -> None:
        """Raise :class:`ConfigError` with the key and the fix when the description is unusable."""
        _check_period(self.period, path)
        if len(self.wheels) < 2:
            raise ConfigError(
                f"a steered robot needs at least two [[wheels]], got {len(self.wheels)}",
                path=path,
                key="wheels",
            )
        _check_wheel_count(len(self.wheels), path)
        if not _is_point(self.reference_point):
            raise ConfigError(
                f"must be two finite numbers [x, y] in m, each within +-{MAX_LENGTH:g} m, got"
                f" {list(self.reference_point)}",
                path=path,
                key="reference_point",
            )
        seen: dict[str, int] = {}
        for index, wheel in enumerate(self.wheels):
            key = f"wheels[{index}]"
            _check_wheel_name(wheel, key, path)
            if wheel.name in seen:
                raise ConfigError(
                    f"duplicate wheel name '{wheel.name}' (also wheels[{seen[wheel.name]}]);"
                    " give every wheel its own name",
                    path=path,
                    key=f"{key}.name",
                )
            seen[wheel.name] = index
            _check_wheel_module(wheel, key, path)
        if not (_is_positive_finite(self.length_scale) and self.length_scale <= MAX_LENGTH):
            raise ConfigError(
                f"must be a positive length in m (at most {MAX_LENGTH:g}), got"
                f" {self.length_scale!r}"
                + (" (wheels all on the reference point?)" if self.length_scale == 0 else ""),
                path=path,
                key="length_scale",
            )
        _check_distinct_positions(self.wheels, path)
        self.pilot.validate(self.period, path=path)
        if not isinstance(self.joint_prefix, str) or not self.joint_prefix.isprintable():
            raise ConfigError(
                f'must be a string of printable characters (such as "robot1/"), got'
                f" {self.joint_prefix!r}",
                path=path,
                key="joint_prefix",
            )

    def with_limits(self, **overrides: float | None) -> Robot:
        """A copy whose every wheel has the given limit keys replaced (e.g. ``steer_rate=1.0``)."""
        wheels = tuple(
            replace(w, limits=replace(w.limits, **overrides))  # type: ignore[arg-type]
            for w in self.wheels
        )
        return replace(self, wheels=wheels)


def _check_period(period: float, path: Path | None) -> None:
    """The control period: a plausible positive number of seconds."""
    if not _is_positive_finite(period):
        raise ConfigError(
            f"control period must be a positive number of seconds, got {period!r}",
            path=path,
            key="period",
        )
    if not MIN_PERIOD <= period <= MAX_PERIOD:
        raise ConfigError(
            f"control period must be between {MIN_PERIOD:g} and {MAX_PERIOD:g} s, got"
            f" {period!r}; give it in seconds (0.05 for 20 Hz)",
            path=path,
            key="period",
        )


def _check_wheel_name(wheel: Wheel, key: str, path: Path | None) -> None:
    """A wheel name: non-empty, and fit for a CSV column name."""
    if not wheel.name or not isinstance(wheel.name, str):
        raise ConfigError("every wheel needs a non-empty name", path=path, key=key)
    if not _WHEEL_NAME.fullmatch(wheel.name):
        raise ConfigError(
            f"wheel name {wheel.name!r} may hold only letters, digits, '_', '.'"
            " and '-' (it names the CSV columns steer_<name> and drive_<name>)",
            path=path,
            key=f"{key}.name",
        )


def _check_wheel_module(wheel: Wheel, key: str, path: Path | None) -> None:
    """A wheel's position, radius, joint names and limits."""
    if not _is_point(wheel.position):
        raise ConfigError(
            f"must be two finite numbers [x, y] in m, each within +-{MAX_LENGTH:g} m, got"
            f" {list(wheel.position)}",
            path=path,
            key=f"{key}.position",
        )
    if not (_is_positive_finite(wheel.radius) and wheel.radius <= MAX_LENGTH):
        raise ConfigError(
            f"wheel radius must be a positive number of metres (at most {MAX_LENGTH:g}),"
            f" got {wheel.radius!r}",
            path=path,
            key=f"{key}.radius",
        )
    for joint_key in ("steer_joint", "drive_joint"):
        joint = getattr(wheel, joint_key)
        if not isinstance(joint, str) or not joint or not joint.isprintable():
            raise ConfigError(
                f"must be a non-empty string of printable characters, got {joint!r}",
                path=path,
                key=f"{key}.{joint_key}",
            )
    wheel.limits.validate(key=key, path=path)


def _check_wheel_count(count: int, path: Path | None) -> None:
    if count > MAX_WHEELS:
        raise ConfigError(
            f"{count} [[wheels]]; at most {MAX_WHEELS} are supported (is the file generated"
            " wrongly?)",
            path=path,
            key="wheels",
        )


def _check_distinct_positions(wheels: Sequence[Wheel], path: Path | None) -> None:
    """No two steering axes at the same place (within 1e-6 m).

    Each wheel is compared only with the earlier ones in its cell of a 1e-6 m grid and the
    eight cells around it (a cell holds a few wheels at most), so the check is linear in
    the wheel count, not quadratic.
    """
    cells: dict[tuple[int, int], list[Wheel]] = {}
    for b in wheels:
        x, y = b.position
        cx, cy = math.floor(x / _MIN_WHEEL_SPACING), math.floor(y / _MIN_WHEEL_SPACING)
        for dx in (-1, 0, 1):
            for dy in (-1, 0, 1):
                for a in cells.get((cx + dx, cy + dy), ()):
                    if math.hypot(a.position[0] - x, a.position[1] - y) < _MIN_WHEEL_SPACING:
                        raise ConfigError(
                            f"wheels '{a.name}' and '{b.name}' are at the same position"
                            f" {list(a.position)}; every steering axis needs its own place",
                            path=path,
                            key="wheels",
                        )
        cells.setdefault((cx, cy), []).append(b)


def paper_robot() -> Robot:
    """The paper's platform: four identical driven and steered modules, T = 0.05 s.

    Limits are those of the paper's Fig. 9(b): |steering rate| <= pi/2 rad/s and
    |steering acceleration| <= 10 pi/2 rad/s^2.  The paper does not give the dimensions; we
    take a 0.60 m x 0.50 m wheel rectangle (wheels at x = +-0.30 m, y = +-0.25 m) and 0.10 m
    wheels, a typical size for such a platform.  Wheel speed and acceleration are unbounded,
    as in the paper's experiment.
    """
    limits = Limits(steer_rate=math.pi / 2, steer_accel=10 * math.pi / 2)
    layout = (("fl", 0.30, 0.25), ("fr", 0.30, -0.25), ("rl", -0.30, 0.25), ("rr", -0.30, -0.25))
    wheels = tuple(
        Wheel(
            name=name,
            position=(x, y),
            radius=0.10,
            steer_joint=f"{name}_steer_joint",
            drive_joint=f"{name}_drive_joint",
            limits=limits,
        )
        for name, x, y in layout
    )
    return Robot(name="paper-4ws", period=0.05, wheels=wheels)


def load_robot(path: Path | str) -> Robot:
    """Read and validate a robot description from a TOML file.

    Raises:
        ConfigError: the file is missing, is not TOML, or a key is wrong; the message names
            the file and the key.
    """
    path = Path(path)
    try:
        mode = path.stat().st_mode
        if not stat.S_ISREG(mode):  # a FIFO would wait for ever, /dev/zero never end
            raise ConfigError(
                f"is {_kind(mode)}, not a regular file; pass a robot file (TOML)", path=path
            )
        with path.open("rb") as handle:
            raw = handle.read(MAX_ROBOT_FILE_BYTES + 1)
    except FileNotFoundError as err:
        raise ConfigError(
            "robot file not found; run 'wmr-limit robot > robot.toml' to start one", path=path
        ) from err
    except OSError as err:
        raise ConfigError(f"cannot read robot file: {err.strerror or err}", path=path) from err
    if len(raw) > MAX_ROBOT_FILE_BYTES:
        raise ConfigError(
            f"is larger than {MAX_ROBOT_FILE_BYTES // 1024} kB, far more than a robot file"
            f" needs (at most {MAX_WHEELS} wheels); pass the robot file itself",
            path=path,
        )
    text = _toml_text(raw, path)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"not valid TOML: {err}", path=path) from err
    return parse_robot(data, path=path)


def _kind(mode: int) -> str:
    for test, kind in (
        (stat.S_ISDIR, "a folder"),
        (stat.S_ISFIFO, "a FIFO (named pipe)"),
        (stat.S_ISCHR, "a character device"),
        (stat.S_ISBLK, "a block device"),
        (stat.S_ISSOCK, "a socket"),
    ):
        if test(mode):
            return kind
    return "not a file"


def _toml_text(raw: bytes, path: Path) -> str:
    """A robot file's bytes as text: UTF-8, as TOML requires; anything else is refused with
    how to save it."""
    if raw.startswith(b"\xef\xbb\xbf"):
        raise ConfigError(
            "cannot read robot file: it starts with a UTF-8 byte-order mark (BOM), which TOML"
            " does not allow; save it as UTF-8 without BOM (the editor's 'UTF-8', not 'UTF-8"
            " with BOM')",
            path=path,
        )
    if raw.startswith((b"\xff\xfe", b"\xfe\xff")):
        raise ConfigError(
            "cannot read robot file: it is UTF-16 text, and TOML files are UTF-8; save it as UTF-8",
            path=path,
        )
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as err:
        line = raw.count(b"\n", 0, err.start) + 1
        column = err.start - (raw.rfind(b"\n", 0, err.start) + 1) + 1
        raise ConfigError(
            f"cannot read robot file: it is not UTF-8 text (byte {raw[err.start]:#04x} at line"
            f" {line}, column {column}: Latin-1 or Windows-1252?), and TOML files are UTF-8;"
            " save it as UTF-8",
            path=path,
        ) from err


def parse_robot(data: Mapping[str, Any], *, path: Path | None = None) -> Robot:
    """Build a :class:`Robot` from the parsed TOML mapping (see :func:`load_robot`)."""
    _reject_unknown(data, (*_ROBOT_KEYS, "joint_prefix"), "", path)
    name = data.get("name", "robot")
    if not isinstance(name, str):
        raise ConfigError(f"must be a string, got {name!r}", path=path, key="name")
    period = _number(data, "period", path, required=True)
    reference = _pair(data.get("reference_point", [0.0, 0.0]), "reference_point", path)
    length_scale = _number(data, "length_scale", path, required=False)
    joint_prefix = data.get("joint_prefix", "")
    if not isinstance(joint_prefix, str):
        raise ConfigError(
            f'must be a string such as "robot1/", got {joint_prefix!r}',
            path=path,
            key="joint_prefix",
        )
    limits_table = _limits_table(data, path)
    pilot = _pilot_table(data, path)
    wheels = tuple(
        _parse_wheel(entry, f"wheels[{index}]", limits_table, path)
        for index, entry in enumerate(_wheel_tables(data, path))
    )
    try:
        return Robot(
            name=name,
            period=period,
            wheels=wheels,
            reference_point=reference,
            length_scale=length_scale or 0.0,
            pilot=pilot,
            joint_prefix=joint_prefix,
        )
    except ConfigError as err:
        if path is None or err.path is not None:
            raise
        raise ConfigError(str(err), path=path) from err


def _limits_table(data: Mapping[str, Any], path: Path | None) -> Mapping[str, Any]:
    """The robot's ``[limits]`` (every wheel's unless it overrides a key)."""
    table = data.get("limits", {})
    if not isinstance(table, Mapping):
        raise ConfigError("must be a table [limits]", path=path, key="limits")
    _reject_unknown(table, _LIMIT_KEYS, "limits", path)
    return table


def _pilot_table(data: Mapping[str, Any], path: Path | None) -> PilotGains:
    """The robot's ``[pilot]`` gains (every key optional; validated with the period)."""
    table = data.get("pilot", {})
    if not isinstance(table, Mapping):
        raise ConfigError("must be a table [pilot]", path=path, key="pilot")
    _reject_unknown(table, _PILOT_KEYS, "pilot", path)
    defaults = PilotGains()
    gains = {
        key: _number(table, key, path, required=False, prefix="pilot")
        if key in table
        else getattr(defaults, key)
        for key in _PILOT_KEYS
    }
    return PilotGains(**gains)


def _wheel_tables(data: Mapping[str, Any], path: Path | None) -> list[Any]:
    """The ``[[wheels]]`` array (at least one entry; each is checked by _parse_wheel)."""
    wheels = data.get("wheels")
    if not isinstance(wheels, list) or not wheels:
        raise ConfigError(
            "no [[wheels]] found; add one [[wheels]] table per steered wheel (at least two)",
            path=path,
            key="wheels",
        )
    _check_wheel_count(len(wheels), path)
    return wheels


def _parse_wheel(
    entry: object, key: str, limits_table: Mapping[str, Any], path: Path | None
) -> Wheel:
    """One ``[[wheels]]`` table, its limits merged over ``[limits]``."""
    if not isinstance(entry, Mapping):
        raise ConfigError("must be a table [[wheels]]", path=path, key=key)
    _reject_unknown(entry, _WHEEL_KEYS, key, path)
    wheel_name = entry.get("name")
    if not isinstance(wheel_name, str) or not wheel_name:
        raise ConfigError('every wheel needs a name = "..."', path=path, key=f"{key}.name")
    limits = _wheel_limits(entry, limits_table, key, path)
    steer_joint = entry.get("steer_joint", f"{wheel_name}_steer_joint")
    drive_joint = entry.get("drive_joint", f"{wheel_name}_drive_joint")
    for jkey, jval in (("steer_joint", steer_joint), ("drive_joint", drive_joint)):
        if not isinstance(jval, str) or not jval:
            raise ConfigError(
                f"must be a non-empty string, got {jval!r}", path=path, key=f"{key}.{jkey}"
            )
    return Wheel(
        name=wheel_name,
        position=_pair(entry.get("position"), f"{key}.position", path),
        radius=_number(entry, "radius", path, required=True, prefix=key),
        steer_joint=steer_joint,
        drive_joint=drive_joint,
        limits=limits,
    )


def _wheel_limits(
    entry: Mapping[str, Any], limits_table: Mapping[str, Any], key: str, path: Path | None
) -> Limits:
    """A wheel's limits: its own keys, else the robot's ``[limits]``; steer_rate and
    steer_accel are required, wheel_speed and wheel_accel optional (unbounded)."""
    merged = {k: entry.get(k, limits_table.get(k)) for k in _LIMIT_KEYS}
    for required in ("steer_rate", "steer_accel"):
        if merged[required] is None:
            raise ConfigError(
                f"missing; set {required} ({_unit(required)}) in [limits] or in this wheel",
                path=path,
                key=f"{key}.{required}",
            )
    values: dict[str, float | None] = {}
    for k, v in merged.items():
        if v is not None and (isinstance(v, bool) or not isinstance(v, int | float)):
            raise ConfigError(f"must be a number, got {v!r}", path=path, key=f"{key}.{k}")
        values[k] = None if v is None else float(v)
    steer_rate, steer_accel = values["steer_rate"], values["steer_accel"]
    assert steer_rate is not None and steer_accel is not None  # required, checked above
    return Limits(
        steer_rate=steer_rate,
        steer_accel=steer_accel,
        wheel_speed=values["wheel_speed"],
        wheel_accel=values["wheel_accel"],
    )


def robot_to_toml(robot: Robot) -> str:
    """The robot as TOML in the format :func:`load_robot` reads (round-trips exactly).

    Limits shared by every wheel are written once under ``[limits]``; a wheel whose limit
    differs gets a per-wheel override.
    """
    lines = [
        f"name = {_toml_str(robot.name)}",
        f"period = {robot.period!r}                  # s, control period T",
        f"reference_point = [{robot.reference_point[0]!r}, {robot.reference_point[1]!r}]   # m",
        f"length_scale = {robot.length_scale!r}   # m, L: weighs omega against vx, vy",
    ]
    if robot.joint_prefix:
        lines.append(
            f"joint_prefix = {_toml_str(robot.joint_prefix)}   # before every joint name below"
        )
    lines += [
        "",
        "[limits]                       # for every wheel unless a wheel overrides a key",
    ]
    common: dict[str, float | None] = {}
    for key in _LIMIT_KEYS:
        values = {getattr(w.limits, key) for w in robot.wheels}
        common[key] = values.pop() if len(values) == 1 else None
        if common[key] is not None:
            lines.append(f"{key} = {common[key]!r}   # {_unit(key)}")
    for wheel in robot.wheels:
        lines += [
            "",
            "[[wheels]]",
            f"name = {_toml_str(wheel.name)}",
            f"position = [{wheel.position[0]!r}, {wheel.position[1]!r}]   # m, x forward, y left",
            f"radius = {wheel.radius!r}   # m",
            f"steer_joint = {_toml_str(wheel.steer_joint)}",
            f"drive_joint = {_toml_str(wheel.drive_joint)}",
        ]
        for key in _LIMIT_KEYS:
            value = getattr(wheel.limits, key)
            if value is not None and common[key] is None:
                lines.append(f"{key} = {value!r}   # {_unit(key)}, this wheel only")
    lines += [
        "",
        "[pilot]                        # path controller of a replay (--pilot track), 1/s each",
        f"kx = {robot.pilot.kx!r}   # 1/s, vx per m of x error (robot frame)",
        f"ky = {robot.pilot.ky!r}   # 1/s, vy per m of y error (robot frame)",
        f"kyaw = {robot.pilot.kyaw!r}   # 1/s, omega per rad of heading error",
        f"max_correction = {robot.pilot.max_correction!r}   # m/s, largest (kx e_x, ky e_y)",
        f"max_yaw_correction = {robot.pilot.max_yaw_correction!r}   # rad/s, largest kyaw e_yaw",
    ]
    return "\n".join(lines) + "\n"


def _is_positive_finite(value: object) -> bool:
    return (
        isinstance(value, int | float)
        and not isinstance(value, bool)
        and math.isfinite(value)
        and value > 0
    )


def _unit(key: str) -> str:
    return {
        "steer_rate": "rad/s",
        "steer_accel": "rad/s^2",
        "wheel_speed": "m/s",
        "wheel_accel": "m/s^2",
    }[key]


def _reject_unknown(
    table: Mapping[str, Any], known: Sequence[str], where: str, path: Path | None
) -> None:
    for key in table:
        if key not in known:
            full = _shown(f"{where}.{key}" if where else key)
            raise ConfigError(
                f"unknown key; known keys here are {', '.join(known)}", path=path, key=full
            )


def _number(
    table: Mapping[str, Any], key: str, path: Path | None, *, required: bool, prefix: str = ""
) -> float:
    full = f"{prefix}.{key}" if prefix else key
    if key not in table:
        if required:
            raise ConfigError("missing; this key is required", path=path, key=full)
        return 0.0
    value = table[key]
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(f"must be a number, got {value!r}", path=path, key=full)
    return float(value)


def _pair(value: object, key: str, path: Path | None) -> tuple[float, float]:
    if (
        not isinstance(value, list | tuple)
        or len(value) != 2
        or not all(isinstance(c, int | float) and not isinstance(c, bool) for c in value)
    ):
        raise ConfigError(f"must be [x, y] in metres, got {value!r}", path=path, key=key)
    return (float(value[0]), float(value[1]))


def _is_point(value: Sequence[float]) -> bool:
    return len(value) == 2 and all(math.isfinite(c) and abs(c) <= MAX_LENGTH for c in value)


def _shown(text: str) -> str:
    """``text`` for a one-line message: control characters escaped."""
    if text.isprintable():
        return text
    return "".join(c if c.isprintable() else c.encode("unicode_escape").decode() for c in text)


def _toml_str(text: str) -> str:
    """A TOML basic string (quotes, backslashes and control characters escaped)."""
    out = []
    for c in text:
        if c in ('"', "\\"):
            out.append("\\" + c)
        elif ord(c) < 0x20 or ord(c) == 0x7F:
            out.append(f"\\u{ord(c):04x}")
        else:
            out.append(c)
    return '"' + "".join(out) + '"'
