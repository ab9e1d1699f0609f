"""Independent, slow oracles for the limiter's geometry (numpy, brute force).

The admission test here works with wheel headings and angle intervals (atan2 and modulo pi),
not with the sine products of :mod:`wmr_limit.region`, so the two can disagree if either is
wrong.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from wmr_limit.region import WheelConstraint

Array = NDArray[np.float64]


def fibonacci_sphere(count: int) -> Array:
    """``count`` nearly uniform unit vectors (upper hemisphere suffices: u ~ -u)."""
    i = np.arange(count, dtype=np.float64) + 0.5
    z = i / count  # z in (0, 1): the upper hemisphere
    phi = i * math.pi * (3.0 - math.sqrt(5.0))
    r = np.sqrt(1.0 - z * z)
    return np.stack((r * np.cos(phi), r * np.sin(phi), z), axis=-1)


def admitted(
    constraints: Sequence[WheelConstraint], points: Array, slack: float = 0.0
) -> NDArray[np.bool_]:
    """Which homogeneous ICRs every wheel admits, by heading-in-interval (mod pi) tests."""
    ok = np.ones(points.shape[0], dtype=bool)
    for c in constraints:
        width = c.hi - c.lo
        if width >= math.pi:
            continue
        vx = points[:, 0] - points[:, 2] * c.dy
        vy = points[:, 1] + points[:, 2] * c.dx
        heading = np.arctan2(vy, vx)
        offset = np.mod(heading - c.lo, math.pi)
        on_wheel = np.hypot(vx, vy) < 1e-12
        ok &= on_wheel | (offset <= width + slack) | (offset >= math.pi - slack)
    return ok


def distances(points: Array, target: Sequence[float]) -> Array:
    """Projective angle between each point and ``target``, rad."""
    return np.arccos(np.clip(np.abs(points @ np.asarray(target, dtype=np.float64)), 0.0, 1.0))


def local_grid(center: Sequence[float], radius: float, steps: int) -> Array:
    """A dense grid of unit vectors within about ``radius`` rad of ``center``."""
    c = np.asarray(center, dtype=np.float64)
    helper = np.array([1.0, 0.0, 0.0]) if abs(c[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(c, helper)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(c, e1)
    s = np.linspace(-radius, radius, steps)
    a, b = np.meshgrid(s, s)
    pts = c[None, :] + a.reshape(-1, 1) * e1[None, :] + b.reshape(-1, 1) * e2[None, :]
    return pts / np.linalg.norm(pts, axis=1, keepdims=True)


def brute_closest(
    constraints: Sequence[WheelConstraint], target: Sequence[float], count: int = 200_000
) -> float | None:
    """The smallest angle from ``target`` to an admitted sample point, or None if none is."""
    points = fibonacci_sphere(count)
    mask = admitted(constraints, points)
    if not mask.any():
        return None
    return float(distances(points[mask], target).min())
