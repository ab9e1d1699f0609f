"""A robot description from files users already have: a URDF, or PathPlanner's settings.json.

:func:`import_robot` reads the file (told apart by content: XML with a ``<robot>`` root, or a
JSON object with PathPlanner's keys) and returns the :class:`~wmr_limit.robot.Robot` it
describes with *notes*: one line for each value the file does not give (a placeholder then
stands in, named as such) and for each part of the file that was read one way where another
was possible.  :func:`imported_robot_toml` writes it as a robot file whose first lines are
those notes as ``# note:`` comments; ``wmr-limit robot --from FILE`` prints that and the
notes on stderr.  A file that does not describe a robot with two or more steered wheels is an
error (:class:`~wmr_limit.errors.ConfigError`, naming the file and the fix).

URDF
    Steered wheels are found from the kinematic tree: a *drive joint* is a revolute or
    continuous joint with a horizontal axis whose child link has a cylinder (collision, else
    visual): the wheel, of that cylinder's radius.  Its *steering joint* is the nearest
    revolute or continuous joint above it with a vertical axis; the wheel's position is that
    joint's origin in the frame of ``base_link`` (else the root link), x and y.  When the URDF
    has ``<ros2_control>`` or ``<transmission>`` tags, only the joints they name count as
    actuated (a passive caster swivel is then told apart from a steering joint).  Limits: a
    steering joint's ``<limit velocity>`` is ``steer_rate`` (rad/s); a drive joint's, times
    the wheel radius, ``wheel_speed`` (m/s).  ``steer_accel`` and the control period are not in
    a URDF.  Joint names are the URDF's; when all share a namespace ending in ``/``, it becomes
    ``joint_prefix``.  Noted: wheels with no steering joint, a steering joint whose zero does
    not point the wheel forward or whose axis points down (angles then run clockwise), a drive
    joint that turns backwards for positive speeds, several wheels under one steering joint.
    A xacro file is refused with the command that expands it.
PathPlanner ``settings.json``
    The four module offsets (``flModuleX`` ... ``brModuleY``, m, x forward and y left as in
    WPILib and REP 103) give wheels ``fl``, ``fr``, ``bl``, ``br`` in PathPlanner's order;
    ``driveWheelRadius`` the radius; ``maxDriveSpeed`` (2024: ``maxModuleSpeed``)
    ``wheel_speed``.  PathPlanner has no steering limits; the period is FRC's 20 ms loop.  The
    path defaults (``defaultMaxVel`` ...) are path constraints, not robot limits: noted, not
    used.  ``holonomicMode: false`` (a differential drive) and a file without module offsets
    (PathPlanner before 2025) are errors.

Placeholders: the paper's ``steer_rate`` pi/2 rad/s and ``steer_accel`` 10 pi/2 rad/s^2, a
0.1 m radius when no cylinder gives one; each is in the notes.
"""

from __future__ import annotations

import json
import math
import re
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from wmr_limit.errors import ConfigError
from wmr_limit.io.base import printable
from wmr_limit.robot import Limits, Robot, Wheel, robot_to_toml

__all__ = [
    "PLACEHOLDER_RADIUS",
    "PLACEHOLDER_STEER_ACCEL",
    "PLACEHOLDER_STEER_RATE",
    "ImportedRobot",
    "import_robot",
    "imported_robot_toml",
]

#: rad/s and rad/s^2: the paper's limits (Fig. 9), written when the file gives none.
PLACEHOLDER_STEER_RATE = math.pi / 2
PLACEHOLDER_STEER_ACCEL = 10 * math.pi / 2
#: m: the wheel radius written when no cylinder gives one.
PLACEHOLDER_RADIUS = 0.1
#: s: a URDF gives no control period; 100 Hz is ros2_control's usual update rate.
URDF_PERIOD = 0.01
#: s: FRC robot code runs every 20 ms.
FRC_PERIOD = 0.02

_VERTICAL = math.cos(math.radians(5))  # |axis . z| above this: a steering axis
_HORIZONTAL = math.sin(math.radians(5))  # below this: a wheel axis
_MOVING = ("revolute", "continuous")
_XACRO = "http://www.ros.org/wiki/xacro"
_WHEEL_SUFFIXES = (
    "_steering_joint",
    "_steer_joint",
    "_swerve_joint",
    "_steering",
    "_steer",
    "_swivel_joint",
    "_joint",
)


@dataclass(frozen=True, slots=True)
class ImportedRobot:
    """A robot read from another tool's file.

    Attributes:
        robot: the description (placeholders where the file gives nothing).
        source: what the file was (``URDF``, ``PathPlanner settings.json``).
        notes: one line each: a value the file does not give and what stands in for it, or a
            part read one way where another was possible.
    """

    robot: Robot
    source: str
    notes: tuple[str, ...]


def import_robot(path: Path | str) -> ImportedRobot:
    """Read a URDF or a PathPlanner settings.json (see the module docstring).

    Raises:
        ConfigError: the file cannot be read, is neither, or describes no robot with two or
            more steered wheels; the message names the file and the fix.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except FileNotFoundError as err:
        raise ConfigError(
            "no such file; pass a URDF or a PathPlanner settings.json", path=path
        ) from err
    except (OSError, UnicodeDecodeError) as err:
        raise ConfigError(f"cannot read: {err}", path=path) from err
    stripped = text.lstrip()
    if stripped.startswith("<"):
        return _from_urdf(text, path)
    if stripped.startswith("{"):
        return _from_pathplanner(text, path)
    raise ConfigError(
        "neither a URDF (XML with a <robot> root) nor a PathPlanner settings.json (a JSON"
        " object); pass one of those",
        path=path,
    )


def imported_robot_toml(imported: ImportedRobot, path: Path | str) -> str:
    """The robot file: a comment naming the source, the notes as ``# note:`` lines, then
    :func:`~wmr_limit.robot.robot_to_toml`."""
    head = [f"# Written by 'wmr-limit robot --from {Path(path).name}' from a {imported.source}."]
    if imported.notes:
        head.append("# Check the notes, then delete them:")
        head += [f"# note: {note}" for note in imported.notes]
    return "\n".join(head) + "\n\n" + robot_to_toml(imported.robot)


# -- URDF -------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class _Joint:
    name: str
    kind: str
    parent: str
    child: str
    origin: NDArray[np.float64]  # 4x4, parent link frame -> joint frame
    axis: NDArray[np.float64]  # unit vector in the joint frame
    velocity: float | None  # <limit velocity>, rad/s


def _from_urdf(text: str, path: Path) -> ImportedRobot:
    if _XACRO in text or "${" in text or "$(" in text:
        raise ConfigError(
            "a xacro file, not a URDF; expand it first (xacro FILE > robot.urdf, from a ROS"
            " install) and pass robot.urdf",
            path=path,
        )
    try:
        root = ET.fromstring(text)
    except ET.ParseError as err:
        raise ConfigError(f"not valid XML ({err}); pass a URDF", path=path) from err
    if root.tag != "robot":
        raise ConfigError(
            f"XML whose root is <{printable(root.tag)}>, not <robot>; pass a URDF", path=path
        )
    links = {link.get("name", ""): link for link in root.findall("link")}
    joints = [_parse_joint(j, path) for j in root.findall("joint") if j.get("name")]
    notes: list[str] = []
    frames = _link_frames(links, joints, path)
    actuated = _actuated_joints(root)
    if actuated is None:
        notes.append(
            "the URDF has no <ros2_control> or <transmission> tags, so every vertical joint"
            " above a wheel is taken as a steering joint (a passive caster's too)"
        )
    base = "base_link" if "base_link" in frames else _root_link(links, joints, path)
    to_base = np.asarray(np.linalg.inv(frames[base]), dtype=np.float64)
    parent_joint = {joint.child: joint for joint in joints}
    drives = [
        j
        for j in joints
        if j.kind in _MOVING
        and abs(_axis_in(j, frames, to_base)[2]) < _HORIZONTAL
        and _cylinder(links.get(j.child)) is not None
    ]
    if not drives:
        raise ConfigError(
            "no wheel found: no revolute or continuous joint with a horizontal axis has a"
            " child link with a cylinder (collision or visual); write the robot file by hand"
            " ('wmr-limit robot' prints one to start from)",
            path=path,
        )
    modules: dict[str, list[_Joint]] = {}
    unsteered: list[str] = []
    for drive in drives:
        steer = _steering_joint_above(drive, parent_joint, frames, to_base, actuated)
        if steer is None:
            unsteered.append(drive.name)
        else:
            modules.setdefault(steer.name, []).append(drive)
    if unsteered:
        notes.append(
            f"wheel joint(s) {', '.join(unsteered)} have no steering joint above them and are"
            " left out (wmr-limit models steered wheels)"
        )
    steer_of = {j.name: j for j in joints}
    wheels = []
    names: set[str] = set()
    for steer_name in sorted(modules, key=lambda n: _module_order(n, steer_of, frames, to_base)):
        steer = steer_of[steer_name]
        drive = sorted(modules[steer_name], key=lambda j: j.name)[0]
        if len(modules[steer_name]) > 1:
            notes.append(
                f"steering joint {steer.name} carries {len(modules[steer_name])} wheels"
                f" ({', '.join(j.name for j in modules[steer_name])}); {drive.name} is taken"
                " as its drive joint"
            )
        wheels.append(_urdf_wheel(steer, drive, links, frames, to_base, names, notes))
    if len(wheels) < 2:
        raise ConfigError(
            f"found {len(wheels)} steered wheel(s) ({', '.join(modules) or 'none'}); a steered"
            " robot needs at least two: check the steering joints' axes (vertical) and the"
            " wheels' (horizontal), or write the robot file by hand",
            path=path,
        )
    notes += _limit_notes(wheels, steer_of, modules)
    notes.append(f"period {URDF_PERIOD} s (100 Hz) is a placeholder: a URDF has no control period")
    prefix = _common_namespace([w.steer_joint for w in wheels] + [w.drive_joint for w in wheels])
    if prefix:
        wheels = [
            Wheel(
                w.name,
                w.position,
                w.radius,
                w.steer_joint[len(prefix) :],
                w.drive_joint[len(prefix) :],
                w.limits,
            )
            for w in wheels
        ]
    name = root.get("name") or path.stem
    robot = _robot(name, URDF_PERIOD, wheels, prefix, path)
    return ImportedRobot(robot, "URDF", tuple(notes))


def _parse_joint(element: ET.Element, path: Path) -> _Joint:
    name = element.get("name", "")
    parent = element.find("parent")
    child = element.find("child")
    if parent is None or child is None:
        raise ConfigError(
            f"joint {printable(name)!r} lacks <parent> or <child>; fix the URDF", path=path
        )
    origin = element.find("origin")
    xyz = _floats(origin.get("xyz") if origin is not None else None, 3, name, "origin xyz", path)
    rpy = _floats(origin.get("rpy") if origin is not None else None, 3, name, "origin rpy", path)
    axis_element = element.find("axis")
    axis = _floats(
        axis_element.get("xyz") if axis_element is not None else "1 0 0", 3, name, "axis", path
    )
    norm = float(np.linalg.norm(axis))
    if norm == 0:
        raise ConfigError(f"joint {printable(name)!r} has a zero axis; fix the URDF", path=path)
    limit = element.find("limit")
    velocity = limit.get("velocity") if limit is not None else None
    speed = None
    if velocity is not None:
        try:
            speed = float(velocity)
        except ValueError as err:
            raise ConfigError(
                f"joint {printable(name)!r}: <limit velocity={printable(velocity)!r}> is not a"
                " number; fix the URDF",
                path=path,
            ) from err
    return _Joint(
        name=name,
        kind=element.get("type", ""),
        parent=parent.get("link", ""),
        child=child.get("link", ""),
        origin=_transform(xyz, rpy),
        axis=axis / norm,
        velocity=speed if speed is not None and math.isfinite(speed) and speed > 0 else None,
    )


def _floats(text: str | None, count: int, joint: str, what: str, path: Path) -> NDArray[np.float64]:
    if text is None:
        return np.zeros(count)
    try:
        values = [float(v) for v in text.split()]
    except ValueError:
        values = []
    if len(values) != count or not all(math.isfinite(v) for v in values):
        raise ConfigError(
            f"joint {printable(joint)!r}: {what} {printable(text)!r} is not {count} numbers;"
            " fix the URDF",
            path=path,
        )
    return np.array(values, dtype=np.float64)


def _transform(xyz: NDArray[np.float64], rpy: NDArray[np.float64]) -> NDArray[np.float64]:
    """The 4x4 transform of a URDF origin (fixed-axis roll, pitch, yaw: Rz Ry Rx)."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = (
        math.cos(r),
        math.sin(r),
        math.cos(p),
        math.sin(p),
        math.cos(y),
        math.sin(y),
    )
    rotation = np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )
    out = np.eye(4)
    out[:3, :3] = rotation
    out[:3, 3] = xyz
    return out


def _root_link(links: Mapping[str, ET.Element], joints: Sequence[_Joint], path: Path) -> str:
    children = {j.child for j in joints}
    roots = [name for name in links if name not in children]
    if len(roots) != 1:
        raise ConfigError(
            f"the URDF's links form {len(roots)} trees (roots: {', '.join(roots) or 'none'});"
            " a URDF is one tree: fix its joints",
            path=path,
        )
    return roots[0]


def _link_frames(
    links: Mapping[str, ET.Element], joints: Sequence[_Joint], path: Path
) -> dict[str, NDArray[np.float64]]:
    """Each link's frame in the root link's, all joints at zero."""
    root = _root_link(links, joints, path)
    by_parent: dict[str, list[_Joint]] = {}
    for joint in joints:
        by_parent.setdefault(joint.parent, []).append(joint)
    frames = {root: np.eye(4)}
    pending = [root]
    while pending:
        link = pending.pop()
        for joint in by_parent.get(link, []):
            if joint.child in frames:
                raise ConfigError(
                    f"link {printable(joint.child)!r} has two parents (a loop); a URDF is a"
                    " tree: fix its joints",
                    path=path,
                )
            frames[joint.child] = frames[link] @ joint.origin
            pending.append(joint.child)
    return frames


def _axis_in(
    joint: _Joint, frames: Mapping[str, NDArray[np.float64]], to_base: NDArray[np.float64]
) -> NDArray[np.float64]:
    """The joint's axis in the base frame (joints at zero)."""
    rotation = (to_base @ frames[joint.parent] @ joint.origin)[:3, :3]
    return np.asarray(rotation @ joint.axis, dtype=np.float64)


def _position_in(
    joint: _Joint, frames: Mapping[str, NDArray[np.float64]], to_base: NDArray[np.float64]
) -> tuple[float, float]:
    point = (to_base @ frames[joint.parent] @ joint.origin)[:3, 3]
    return (round(float(point[0]), 9) + 0.0, round(float(point[1]), 9) + 0.0)


def _cylinder(link: ET.Element | None) -> float | None:
    """The radius of the link's cylinder (collision first, then visual), or None."""
    if link is None:
        return None
    for tag in ("collision", "visual"):
        for element in link.findall(tag):
            cylinder = element.find("geometry/cylinder")
            if cylinder is not None:
                try:
                    radius = float(cylinder.get("radius", ""))
                except ValueError:
                    continue
                if math.isfinite(radius) and radius > 0:
                    return radius
    return None


def _actuated_joints(root: ET.Element) -> set[str] | None:
    """The joints ``<ros2_control>`` or ``<transmission>`` tags name, or None without them."""
    names: set[str] = set()
    found = False
    for tag in ("ros2_control", "transmission"):
        for element in root.iter(tag):
            found = True
            names.update(j.get("name", "") for j in element.iter("joint"))
    return names if found else None


def _steering_joint_above(
    drive: _Joint,
    parent_joint: Mapping[str, _Joint],
    frames: Mapping[str, NDArray[np.float64]],
    to_base: NDArray[np.float64],
    actuated: set[str] | None,
) -> _Joint | None:
    link = drive.parent
    while link in parent_joint:
        joint = parent_joint[link]
        if joint.kind in _MOVING and abs(_axis_in(joint, frames, to_base)[2]) > _VERTICAL:
            return joint if actuated is None or joint.name in actuated else None
        link = joint.parent
    return None


def _module_order(
    name: str,
    joints: Mapping[str, _Joint],
    frames: Mapping[str, NDArray[np.float64]],
    to_base: NDArray[np.float64],
) -> tuple[float, float, str]:
    """Front before back, left before right (FL, FR, RL, RR on a four-wheel robot)."""
    x, y = _position_in(joints[name], frames, to_base)
    return (-x, -y, name)


def _urdf_wheel(
    steer: _Joint,
    drive: _Joint,
    links: Mapping[str, ET.Element],
    frames: Mapping[str, NDArray[np.float64]],
    to_base: NDArray[np.float64],
    taken: set[str],
    notes: list[str],
) -> Wheel:
    radius = _cylinder(links.get(drive.child)) or PLACEHOLDER_RADIUS
    name = _wheel_name(steer.name, taken)
    taken.add(name)
    steer_axis = _axis_in(steer, frames, to_base)
    if steer_axis[2] < 0:
        notes.append(
            f"steering joint {steer.name}'s axis points down: its positive angles turn the"
            " wheel clockwise seen from above, the opposite of wmr-limit's (REP 103); negate"
            " them in the log or flip the axis in the URDF"
        )
    wheel_axis = _axis_in(drive, frames, to_base)
    heading = math.degrees(math.atan2(wheel_axis[1], wheel_axis[0]))  # +90: axis along +y
    offset = (heading - 90.0 + 180.0) % 360.0 - 180.0
    if abs(abs(offset) - 180.0) < 1.0:
        notes.append(
            f"drive joint {drive.name}'s axis points along -y at steering zero: positive"
            " speeds drive the wheel backwards; negate them in the log or flip the axis"
        )
    elif abs(offset) > 1.0:
        notes.append(
            f"at steering zero, {drive.name}'s wheel rolls {offset:+.1f} deg from forward"
            " (its axis is not along y); wmr-limit's steering zero is forward: subtract that"
            " offset from the log's steering angles"
        )
    limits = Limits(
        steer_rate=steer.velocity or PLACEHOLDER_STEER_RATE,
        steer_accel=PLACEHOLDER_STEER_ACCEL,
        wheel_speed=drive.velocity * radius if drive.velocity is not None else None,
    )
    if _cylinder(links.get(drive.child)) is None:
        notes.append(f"wheel {name}: no cylinder radius; {PLACEHOLDER_RADIUS} m is a placeholder")
    return Wheel(
        name=name,
        position=_position_in(steer, frames, to_base),
        radius=radius,
        steer_joint=steer.name,
        drive_joint=drive.name,
        limits=limits,
    )


def _limit_notes(
    wheels: Sequence[Wheel], joints: Mapping[str, _Joint], modules: Mapping[str, list[_Joint]]
) -> list[str]:
    notes = []
    without_rate = [w.name for w in wheels if joints[w.steer_joint].velocity is None]
    if without_rate:
        notes.append(
            f"steer_rate {PLACEHOLDER_STEER_RATE:.7g} rad/s (the paper's) is a placeholder for"
            f" {', '.join(without_rate)}: their steering joints have no <limit velocity>"
        )
    notes.append(
        f"steer_accel {PLACEHOLDER_STEER_ACCEL:.8g} rad/s^2 (the paper's) is a placeholder: a"
        " URDF has no acceleration limits; measure your modules'"
    )
    without_speed = [w.name for w in wheels if w.limits.wheel_speed is None]
    if without_speed:
        notes.append(
            f"no wheel_speed for {', '.join(without_speed)} (unbounded): their drive joints"
            " have no <limit velocity>"
        )
    return notes


def _wheel_name(joint: str, taken: set[str]) -> str:
    """A wheel name from its steering joint's name: the namespace and a suffix such as
    ``_steer_joint`` removed, characters a CSV column cannot hold replaced."""
    base = joint.rsplit("/", 1)[-1]
    for suffix in _WHEEL_SUFFIXES:
        if base.endswith(suffix) and len(base) > len(suffix):
            base = base[: -len(suffix)]
            break
    base = re.sub(r"[^\w.\-]", "_", base) or "wheel"
    name, index = base, 2
    while name in taken:
        name, index = f"{base}_{index}", index + 1
    return name


def _common_namespace(names: Sequence[str]) -> str:
    """The namespace (up to and including a '/') that every name starts with, or ''."""
    first = names[0]
    cut = first.rfind("/")
    while cut >= 0:
        prefix = first[: cut + 1]
        if all(n.startswith(prefix) and len(n) > len(prefix) for n in names):
            return prefix
        cut = first.rfind("/", 0, cut)
    return ""


def _robot(name: str, period: float, wheels: Sequence[Wheel], prefix: str, path: Path) -> Robot:
    try:
        return Robot(name=name, period=period, wheels=tuple(wheels), joint_prefix=prefix)
    except ConfigError as err:
        raise ConfigError(
            f"the robot read from it is not valid ({err.message}); fix the file", path=path
        ) from err


# -- PathPlanner ------------------------------------------------------------------------------

_MODULES = (("fl", "Front Left"), ("fr", "Front Right"), ("bl", "Back Left"), ("br", "Back Right"))


def _from_pathplanner(text: str, path: Path) -> ImportedRobot:
    try:
        data = json.loads(text)
    except json.JSONDecodeError as err:
        raise ConfigError(
            f"not valid JSON ({err}); pass a PathPlanner settings.json", path=path
        ) from err
    if not isinstance(data, dict) or not ({"holonomicMode", "defaultMaxVel"} & data.keys()):
        raise ConfigError(
            "JSON, but not a PathPlanner settings.json (no holonomicMode or defaultMaxVel);"
            " pass the file from src/main/deploy/pathplanner/",
            path=path,
        )
    if data.get("holonomicMode") is False:
        raise ConfigError(
            "PathPlanner settings of a differential drive (holonomicMode false), which has no"
            " steered wheels; wmr-limit is for swerve and other steered robots",
            path=path,
            key="holonomicMode",
        )
    offsets = [f"{m}Module{axis}" for m, _ in _MODULES for axis in "XY"]
    missing = [key for key in offsets if key not in data]
    if missing:
        raise ConfigError(
            f"no module offsets ({', '.join(missing[:2])}, ...; PathPlanner before 2025 did not"
            " store them); set them in PathPlanner's Robot Config (2025 or later) and pass the"
            " new settings.json, or write the [[wheels]] by hand",
            path=path,
        )
    notes: list[str] = []
    radius = _pp_number(data, "driveWheelRadius", path)
    if radius is None:
        notes.append(f"no driveWheelRadius; {PLACEHOLDER_RADIUS} m is a placeholder")
        radius = PLACEHOLDER_RADIUS
    speed_key = "maxDriveSpeed" if "maxDriveSpeed" in data else "maxModuleSpeed"
    wheel_speed = _pp_number(data, speed_key, path)
    if wheel_speed is None:
        notes.append("no maxDriveSpeed: wheel_speed is left unbounded")
    limits = Limits(
        steer_rate=PLACEHOLDER_STEER_RATE,
        steer_accel=PLACEHOLDER_STEER_ACCEL,
        wheel_speed=wheel_speed,
    )
    wheels = []
    for name, _ in _MODULES:
        x = _pp_number(data, f"{name}ModuleX", path)
        y = _pp_number(data, f"{name}ModuleY", path)
        assert x is not None and y is not None  # present (checked above) and numbers
        wheels.append(
            Wheel(
                name=name,
                position=(x, y),
                radius=radius,
                steer_joint=f"{name}_steer_joint",
                drive_joint=f"{name}_drive_joint",
                limits=limits,
            )
        )
    notes += [
        f"steer_rate {PLACEHOLDER_STEER_RATE:.7g} rad/s and steer_accel"
        f" {PLACEHOLDER_STEER_ACCEL:.8g} rad/s^2 (the paper's) are placeholders: PathPlanner has"
        " no steering limits; measure your modules'",
        f"period {FRC_PERIOD} s is FRC's 20 ms robot loop (PathPlanner does not store one)",
    ]
    defaults = [
        (key, unit)
        for key, unit in (
            ("defaultMaxVel", "m/s"),
            ("defaultMaxAccel", "m/s^2"),
            ("defaultMaxAngVel", "deg/s"),
            ("defaultMaxAngAccel", "deg/s^2"),
        )
        if isinstance(data.get(key), int | float)
    ]
    if defaults:
        shown = ", ".join(f"{key} {data[key]:g} {unit}" for key, unit in defaults)
        notes.append(f"PathPlanner's path defaults ({shown}) are path constraints, not used here")
    robot = _robot("pathplanner", FRC_PERIOD, wheels, "", path)
    return ImportedRobot(robot, "PathPlanner settings.json", tuple(notes))


def _pp_number(data: Mapping[str, Any], key: str, path: Path) -> float | None:
    if key not in data or data[key] is None:
        return None
    value = data[key]
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ConfigError(f"must be a number, got {value!r}", path=path, key=key)
    return float(value)
