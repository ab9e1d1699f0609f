"""Struct types of our own, made with robotpy's ``wpiutil.wpistruct`` (for tests/io).

No ``from __future__ import annotations`` here: ``make_wpistruct`` reads the dataclass
annotations as types at class creation.  Import only after ``wpiutil`` and ``wpimath`` are
known to be installed.
"""

import dataclasses

import wpiutil.wpistruct as ws
from wpimath.geometry import Rotation2d


@ws.make_wpistruct(name="SwerveModuleVelocity")
@dataclasses.dataclass
class SwerveModuleVelocity:
    """WPILib 2027's module state: ``double velocity;Rotation2d angle``."""

    velocity: ws.double
    angle: Rotation2d


@ws.make_wpistruct(name="DriveRequest")
@dataclasses.dataclass
class DriveRequest:
    """A command struct of another layout: other members, another order, omega a float32."""

    flags: ws.uint8
    omega: float
    count: ws.int32
    vy: ws.double
    vx: ws.double
