"""The feasible ICR region (paper Eq. 14-28, Fig. 2-6), on the sphere of homogeneous ICRs.

Every ICR is a unit vector ``u`` of the scaled twist ``(vx, vy, L omega)`` (see
:mod:`wmr_limit.kinematics`); ``u`` and ``-u`` are the same ICR.  Wheel i, at ``(dx, dy)``
from the reference point in units of L, moves with velocity ``(u_x - u_w dy, u_y + u_w dx)``.
It admits the ICR (Eq. 15) when that velocity's direction, modulo pi (Eq. 8), lies in its
steering window ``[lo, hi]``.

* A window edge ``beta`` gives the border line of the paper's Fig. 2(b): the ICRs for which
  the wheel points exactly at ``beta``.  On the sphere it is the great circle
  ``n(beta) . u = 0`` with ``n(beta) = (-sin beta, cos beta, cos beta dx + sin beta dy)``; in
  the plane, the line through the wheel perpendicular to ``beta`` (Eq. 16-17).
* With ``g(beta) = n(beta) . u = |v| sin(theta - beta)`` the wheel admits ``u`` iff
  ``g(lo) g(hi) <= 0``: the double wedge of Fig. 2(b) with its apex at the wheel (that is
  the ``arctan`` rather than ``atan2`` of Eq. 14).  A window of width pi or more admits all.
* The region's border is made of the pieces of those circles that every other wheel admits
  (Fig. 3-5).  :func:`region_fast` classifies each circle's pieces from one crossing pair and
  one sign test per other wheel (the role of the decision matrix of Fig. 4);
  :func:`region_reference` splits every circle at all crossings and tests one point per piece.
* The closest feasible ICR (Eq. 26-28, Fig. 6) minimises the angle between homogeneous ICRs,
  ``acos |u . u*|``.  Near the robot this is the paper's Euclidean distance divided by L; it
  stays finite through infinity, so straight motion needs no special case and an ICR that
  switches sides far from the robot is led out through infinity (Fig. 7), while one that
  switches within about L of the reference point crosses directly.  :func:`closest_feasible`
  finds it without building the region (circles nearest first, and on each the admitted
  point nearest the target by a one-dimensional search over the other wheels' crossings,
  with early exit); :meth:`Region.closest` projects onto the region's pieces and clamps to
  their ends, as Fig. 6 draws it.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from heapq import heappop, heappush
from math import sqrt
from typing import Final, Literal, NamedTuple

from wmr_limit._fields import field_values

# Final: compiled, a module-level Final is a C static, where a name imported from math is
# looked up in the module's dict at every call (sqrt, sin and cos compile to C either way).
acos: Final = math.acos
atan2: Final = math.atan2
hypot: Final = math.hypot

__all__ = [
    "FEASIBILITY_TOLERANCE",
    "BorderCircle",
    "BorderPair",
    "Region",
    "RegionPiece",
    "SearchWheel",
    "Vec3",
    "WheelConstraint",
    "WheelTuple",
    "admits",
    "admits_all",
    "border_circles",
    "border_pairs",
    "border_search_input",
    "closest_by_candidates",
    "closest_feasible",
    "closest_from_borders",
    "closest_from_pairs",
    "closest_from_search_wheels",
    "max_violation",
    "region_fast",
    "region_reference",
    "wheel_violation",
]

Vec3 = tuple[float, float, float]
Side = Literal["lo", "hi"]

FEASIBILITY_TOLERANCE: Final = 1e-9
"""Default tolerance (rad, as the sine of an angle) of the admission test."""

_TINY: Final = 1e-12
_PI: Final = math.pi
_PARALLEL: Final = 1e-6
"""Sine of the angle (rad) below which a border counts as along another: the per-circle
search leaves such problems to the candidate search."""


class WheelConstraint(NamedTuple):
    """One wheel's steering window, in the scaled frame of the ICR sphere.

    Build it with :meth:`make`, which fills in the cosines and sines of the window edges.

    Attributes:
        dx, dy: wheel position minus reference point, divided by L.
        lo, hi: the steering window, rad (``hi >= lo``).
        cos_lo, sin_lo, cos_hi, sin_hi: cosines and sines of ``lo`` and ``hi``.
    """

    dx: float
    dy: float
    lo: float
    hi: float
    cos_lo: float
    sin_lo: float
    cos_hi: float
    sin_hi: float

    @classmethod
    def make(cls, dx: float, dy: float, lo: float, hi: float) -> WheelConstraint:
        return cls(dx, dy, lo, hi, math.cos(lo), math.sin(lo), math.cos(hi), math.sin(hi))

    @property
    def free(self) -> bool:
        """True when the window spans pi or more: every ICR is admitted."""
        return self.hi - self.lo >= math.pi

    def widened(self, margin: float) -> WheelConstraint:
        return WheelConstraint.make(self.dx, self.dy, self.lo - margin, self.hi + margin)

    def normal(self, side: Side) -> Vec3:
        """Unit normal of the border circle of window edge ``side``."""
        if side == "lo":
            c, s = self.cos_lo, self.sin_lo
        else:
            c, s = self.cos_hi, self.sin_hi
        z = c * self.dx + s * self.dy
        norm = math.sqrt(1.0 + z * z)
        return (-s / norm, c / norm, z / norm)


def _dot(a: Vec3, b: Vec3) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _cross(a: Vec3, b: Vec3) -> Vec3:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def admits(c: WheelConstraint, u: Vec3, tolerance: float = FEASIBILITY_TOLERANCE) -> bool:
    """Eq. 15 for one wheel: does the wheel admit the homogeneous ICR ``u``?"""
    return admits_all((c,), u, tolerance)


def admits_all(
    constraints: Sequence[WheelConstraint], u: Vec3, tolerance: float = FEASIBILITY_TOLERANCE
) -> bool:
    """Eq. 15 for every wheel: is ``u`` inside the feasible region?

    ``tolerance`` is the sine of the angle by which a wheel may miss its window.
    """
    return _admits(constraints, u, tolerance)


WheelTuple = tuple[float, float, float, float, float, float, float, float]
"""A :class:`WheelConstraint`'s fields as a plain tuple: ``(dx, dy, lo, hi, cos_lo, sin_lo,
cos_hi, sin_hi)`` (L and rad).  A WheelConstraint is one; the limiter's hot path builds them
directly, without the objects."""


def _admits(wheels: Sequence[WheelTuple], u: Vec3, tolerance: float) -> bool:
    """:func:`admits_all` on plain tuples ``(dx, dy, lo, hi, cos_lo, sin_lo, cos_hi, sin_hi)``."""
    ux, uy, uw = u
    for dx, dy, lo, hi, cos_lo, sin_lo, cos_hi, sin_hi in wheels:
        if not _wheel_admits(dx, dy, lo, hi, cos_lo, sin_lo, cos_hi, sin_hi, ux, uy, uw, tolerance):
            return False
    return True


def _wheel_admits(
    dx: float,
    dy: float,
    lo: float,
    hi: float,
    cos_lo: float,
    sin_lo: float,
    cos_hi: float,
    sin_hi: float,
    ux: float,
    uy: float,
    uw: float,
    tolerance: float,
) -> bool:
    """Eq. 15 for one wheel (its window as in :data:`WheelTuple`) and ``u = (ux, uy, uw)``."""
    if hi - lo >= _PI:
        return True
    vx = ux - uw * dy
    vy = uy + uw * dx
    g_lo = cos_lo * vy - sin_lo * vx
    g_hi = cos_hi * vy - sin_hi * vx
    if g_lo * g_hi <= 0.0:
        return True  # inside the double wedge: admitted whatever the slack
    # Within about 1e-12 of the wheel (the singular point) its heading is rounding noise
    # and any steering angle serves; hence the absolute part of the slack.
    slack = tolerance * hypot(vx, vy) + _TINY
    return (g_lo >= -slack and g_hi <= slack) or (g_lo <= slack and g_hi >= -slack)


def wheel_violation(c: WheelConstraint, u: Vec3) -> float:
    """How far (rad) wheel ``c``'s direction for ICR ``u`` lies outside its window (0 inside)."""
    width = c.hi - c.lo
    if width >= math.pi:
        return 0.0
    vx = u[0] - u[2] * c.dy
    vy = u[1] + u[2] * c.dx
    if hypot(vx, vy) < _TINY:
        return 0.0
    offset = (atan2(vy, vx) - c.lo) % math.pi
    if offset <= width:
        return 0.0
    return min(offset - width, math.pi - offset)


def max_violation(constraints: Sequence[WheelConstraint], u: Vec3) -> float:
    """The largest :func:`wheel_violation` over all wheels, rad."""
    return max((wheel_violation(c, u) for c in constraints), default=0.0)


@dataclass(frozen=True, slots=True)
class BorderCircle:
    """A border line of one wheel's double wedge: the great circle ``normal . u = 0``.

    Points are ``cos(t) e1 + sin(t) e2`` for ``t`` in ``[0, pi)``; ``t = 0`` is the point at
    infinity of the line (``e1`` is a pure translation), and ``t`` runs along the line from one
    end to the other.
    """

    wheel: int
    side: Side
    normal: Vec3
    e1: Vec3
    e2: Vec3

    def __reduce__(self) -> tuple[type[BorderCircle], tuple[object, ...]]:
        """Pickle and copy by the fields (see :mod:`wmr_limit._fields`)."""
        return (BorderCircle, field_values(self))

    def point(self, t: float) -> Vec3:
        c, s = math.cos(t), math.sin(t)
        e1, e2 = self.e1, self.e2
        return (c * e1[0] + s * e2[0], c * e1[1] + s * e2[1], c * e1[2] + s * e2[2])

    def parameter(self, u: Vec3) -> float:
        """The parameter t in [0, pi) of the point of this circle nearest ``u`` (or ``-u``)."""
        return atan2(_dot(u, self.e2), _dot(u, self.e1)) % math.pi


def border_circles(constraints: Sequence[WheelConstraint]) -> tuple[BorderCircle, ...]:
    """The two border circles (lo, hi) of every wheel whose window is narrower than pi."""
    circles = []
    for index, c in enumerate(constraints):
        if c.free:
            continue
        sides: tuple[Side, Side] = ("lo", "hi")
        for side in sides:
            normal = c.normal(side)
            planar = hypot(normal[0], normal[1])
            e1 = (-normal[1] / planar, normal[0] / planar, 0.0)
            e2 = _cross(normal, e1)
            circles.append(BorderCircle(index, side, normal, e1, e2))
    return tuple(circles)


@dataclass(frozen=True, slots=True)
class RegionPiece:
    """A valid piece of a border line: the arc ``start <= t <= end`` of ``circle``.

    ``start`` is in ``[0, pi)`` and ``end`` in ``[start, start + pi]``.  An arc that contains
    ``t = 0`` (mod pi) passes through infinity: in the plane it is two rays (or a ray, when it
    ends there).  ``start == end`` is a single point.
    """

    circle: BorderCircle
    start: float
    end: float

    def __reduce__(self) -> tuple[type[RegionPiece], tuple[object, ...]]:
        """Pickle and copy by the fields (see :mod:`wmr_limit._fields`)."""
        return (RegionPiece, field_values(self))

    @property
    def length(self) -> float:
        return self.end - self.start

    def contains(self, t: float, tolerance: float = 0.0) -> bool:
        offset = (t - self.start) % math.pi
        return offset <= self.length + tolerance or offset >= math.pi - tolerance

    def closest(self, u: Vec3) -> tuple[Vec3, float]:
        """The point of this piece nearest ``u`` and the cosine of its angle to ``u`` (Fig. 6)."""
        candidates = [self.start, self.end]
        t = self.circle.parameter(u)
        if self.contains(t):
            candidates.append(t)
        best_point = self.circle.point(self.start)
        best_cos = -1.0
        for t in candidates:
            point = self.circle.point(t)
            cosine = abs(_dot(point, u))
            if cosine > best_cos:
                best_point, best_cos = point, cosine
        return best_point, best_cos


@dataclass(frozen=True, slots=True)
class Region:
    """The feasible ICR region for the next tick, as the valid pieces of all border lines."""

    constraints: tuple[WheelConstraint, ...]
    circles: tuple[BorderCircle, ...]
    pieces: tuple[RegionPiece, ...]

    def __reduce__(self) -> tuple[type[Region], tuple[object, ...]]:
        """Pickle and copy by the fields (see :mod:`wmr_limit._fields`)."""
        return (Region, field_values(self))

    @property
    def unconstrained(self) -> bool:
        """True when no wheel constrains the ICR (every window spans pi or more)."""
        return not self.circles

    @property
    def empty(self) -> bool:
        """True when no ICR is admitted by every wheel (measured wheels that disagree)."""
        return bool(self.circles) and not self.pieces

    def pieces_of(self, wheel: int, side: Side) -> tuple[RegionPiece, ...]:
        return tuple(p for p in self.pieces if p.circle.wheel == wheel and p.circle.side == side)

    def contains(self, u: Vec3, tolerance: float = FEASIBILITY_TOLERANCE) -> bool:
        return admits_all(self.constraints, u, tolerance)

    def closest(self, u: Vec3) -> tuple[Vec3, float] | None:
        """The feasible ICR nearest ``u`` and its angle (rad), by projection onto the pieces.

        Returns ``(u, 0)`` for an admitted ``u`` and None for an empty region.
        """
        if self.contains(u, 0.0):
            return u, 0.0
        best: tuple[Vec3, float] | None = None
        for piece in self.pieces:
            point, cosine = piece.closest(u)
            if best is None or cosine > best[1]:
                best = (point, cosine)
        if best is None:
            return None
        point = best[0] if _dot(best[0], u) >= 0 else (-best[0][0], -best[0][1], -best[0][2])
        return point, acos(min(1.0, best[1]))


def _crossing(circle: BorderCircle, normal: Vec3) -> float | None:
    """Parameter t in [0, pi) where ``circle`` meets the circle of ``normal``; None if equal."""
    a = _dot(normal, circle.e1)
    b = _dot(normal, circle.e2)
    if abs(a) < _TINY and abs(b) < _TINY:
        return None
    return atan2(-a, b) % math.pi


def _wedge_product(c: WheelConstraint, u: Vec3) -> float:
    """``g(lo) g(hi)`` of wheel ``c`` at ``u``: <= 0 where the wheel admits ``u``."""
    vx = u[0] - u[2] * c.dy
    vy = u[1] + u[2] * c.dx
    return (c.cos_lo * vy - c.sin_lo * vx) * (c.cos_hi * vy - c.sin_hi * vx)


def _admitted_arc(circle: BorderCircle, c: WheelConstraint) -> tuple[float, float] | None:
    """The arc (start, end) of ``circle`` that wheel ``c`` admits; None for the whole circle."""
    t_lo = _crossing(circle, c.normal("lo"))
    t_hi = _crossing(circle, c.normal("hi"))
    if t_lo is None or t_hi is None:
        return None  # the circle is a border of this wheel too: admitted everywhere
    first, second = min(t_lo, t_hi), max(t_lo, t_hi)
    if second - first < _TINY:
        # Both borders cross at one point: the circle runs through the wheel itself.
        if _wedge_product(c, circle.point(first + math.pi / 2)) <= 0.0:
            return None
        return (first, first)
    if _wedge_product(c, circle.point(0.5 * (first + second))) <= 0.0:
        return (first, second)
    return (second, first + math.pi)


def _pieces_from_coverage(
    circle: BorderCircle, arcs: Sequence[tuple[float, float]]
) -> list[RegionPiece]:
    """The parts of ``circle`` covered by every arc of ``arcs``, by a sweep over their ends."""
    if not arcs:
        return [RegionPiece(circle, 0.0, math.pi)]
    events: list[tuple[float, int]] = []
    for start, end in arcs:
        if end <= math.pi:
            events += [(start, 0), (end, 1)]
        else:
            events += [(start, 0), (math.pi, 1), (0.0, 0), (end - math.pi, 1)]
    events.sort()  # opening (0) before closing (1) at equal t: closed arcs
    needed = len(arcs)
    count = 0
    intervals: list[tuple[float, float]] = []
    open_at = 0.0
    for t, kind in events:
        if kind == 0:
            count += 1
            if count == needed:
                open_at = t
        else:
            if count == needed:
                intervals.append((open_at, t))
            count -= 1
    return _merge_wrap(circle, intervals)


def _merge_wrap(circle: BorderCircle, intervals: list[tuple[float, float]]) -> list[RegionPiece]:
    """Pieces from sorted, disjoint intervals of [0, pi], joining the two that touch at pi ~ 0."""
    merged: list[list[float]] = []
    for start, end in sorted(intervals):
        if merged and start <= merged[-1][1] + _TINY:
            merged[-1][1] = max(merged[-1][1], end)
        else:
            merged.append([start, end])
    if len(merged) >= 2 and merged[0][0] <= _TINY and merged[-1][1] >= math.pi - _TINY:
        first = merged.pop(0)
        merged[-1][1] = math.pi + first[1]
    if len(merged) == 1 and merged[0][0] <= _TINY and merged[0][1] >= math.pi - _TINY:
        return [RegionPiece(circle, 0.0, math.pi)]
    return [RegionPiece(circle, start, end) for start, end in merged]


def region_fast(constraints: Sequence[WheelConstraint]) -> Region:
    """The feasible region's border pieces: one admitted arc per other wheel, then a sweep."""
    constraints = tuple(constraints)
    circles = border_circles(constraints)
    pieces: list[RegionPiece] = []
    for circle in circles:
        arcs = []
        for index, c in enumerate(constraints):
            if index == circle.wheel or c.free:
                continue
            arc = _admitted_arc(circle, c)
            if arc is not None:
                arcs.append(arc)
        pieces += _pieces_from_coverage(circle, arcs)
    return Region(constraints, circles, tuple(pieces))


def region_reference(
    constraints: Sequence[WheelConstraint], tolerance: float = FEASIBILITY_TOLERANCE
) -> Region:
    """The same pieces as :func:`region_fast`, the slow and obvious way (a test oracle).

    Every circle is split at its crossings with every other circle; a piece is valid when its
    midpoint passes the full admission test, and a crossing point when it does.
    """
    constraints = tuple(constraints)
    circles = border_circles(constraints)
    pieces: list[RegionPiece] = []
    for circle in circles:
        cuts = sorted(
            {
                t
                for other in circles
                if other is not circle
                for t in [_crossing(circle, other.normal)]
                if t is not None
            }
        )
        if not cuts:
            cuts = [0.0]
        intervals: list[tuple[float, float]] = []
        bounds = [*cuts, cuts[0] + math.pi]
        for start, end in itertools.pairwise(bounds):
            if admits_all(constraints, circle.point(0.5 * (start + end)), tolerance):
                intervals.append((start, end))
            elif admits_all(constraints, circle.point(start), tolerance):
                intervals.append((start, start))
        unrolled: list[tuple[float, float]] = []
        for start, end in intervals:
            if end <= math.pi:
                unrolled.append((start, end))
            else:
                unrolled += [(start, math.pi), (0.0, end - math.pi)]
        pieces += _merge_wrap(circle, unrolled)
    return Region(constraints, circles, tuple(pieces))


def closest_feasible(
    constraints: Sequence[WheelConstraint],
    target: Vec3,
    tolerance: float = FEASIBILITY_TOLERANCE,
) -> tuple[Vec3, float, Literal["edge", "vertex"]] | None:
    """The feasible ICR nearest ``target`` (Eq. 26-28), without building the region.

    The nearest point of the region to an outside point is the projection onto one border
    circle or a crossing of two.  Circles are visited nearest first; a circle farther than the
    best point found cannot hold a nearer one, which ends the search early (see
    :func:`closest_from_borders` for the search on each circle).

    Returns:
        ``(u, angle, kind)`` with ``u . target >= 0``, the angle in rad and ``kind`` saying
        whether ``u`` is a projection onto a border line ("edge", Fig. 6a) or a corner of the
        region ("vertex", Fig. 6b); None when no ICR is admitted by every wheel.  A ``target``
        that is admitted comes back itself (callers test that first).
    """
    return closest_from_borders(*border_search_input(constraints, target), target, tolerance)


def closest_by_candidates(
    constraints: Sequence[WheelConstraint],
    target: Vec3,
    tolerance: float = FEASIBILITY_TOLERANCE,
) -> tuple[Vec3, float, Literal["edge", "vertex"]] | None:
    """:func:`closest_feasible` by the candidate search alone (:func:`_nearest_by_candidates`).

    The same answer up to ties and rounding; faster than :func:`closest_feasible` when the
    region is often empty (the bisection of the least-violating command), where the
    per-circle search would find nothing and hand over to it anyway.
    """
    return _nearest_by_candidates(*border_search_input(constraints, target), target, tolerance)


def border_search_input(
    constraints: Sequence[WheelConstraint], target: Vec3
) -> tuple[list[WheelTuple], list[Vec3], list[float]]:
    """The input of :func:`closest_from_borders` for ``constraints`` and ``target``.

    Returns:
        ``(wheels, normals, along)``: the constrained wheels (free ones, which admit every
        ICR, left out), their border normals (lo then hi per wheel, unit vectors) and the
        normals' dot products with ``target`` (the sines of the angular distances, rad).
    """
    wheels: list[WheelTuple] = []
    normals: list[Vec3] = []
    tx, ty, tw = target
    for c in constraints:
        if not c.free:
            wheels.append(c)
            normals.append(c.normal("lo"))
            normals.append(c.normal("hi"))
    along = [n[0] * tx + n[1] * ty + n[2] * tw for n in normals]
    return wheels, normals, along


def _nearest_by_candidates(
    wheels: Sequence[WheelTuple],
    normals: Sequence[Vec3],
    along: Sequence[float],
    target: Vec3,
    tolerance: float,
) -> tuple[Vec3, float, Literal["edge", "vertex"]] | None:
    """The candidate search: the fallback of :func:`closest_from_borders`, same arguments and
    result.

    The candidates are the projections onto the circles and the crossings of two circles;
    the answer is the nearest one that :func:`_admits` (with its tolerance) accepts, the
    first visited on a tie.  Circles are visited nearest first: a circle's projection is
    tested, and when it is not admitted its crossings with the circles visited before wait
    in a heap, nearest first.  A waiting crossing is tested as soon as it is at least as
    near as the next circle (a crossing lies on both its circles, so nothing unvisited is
    nearer).  The first admitted candidate in that order is the answer; most crossings are
    never tested.  The candidates, their order and the tests are those of testing every
    candidate in visiting order (tests/test_region.py checks that, to the last bit).
    """
    tx, ty, tw = target
    offsets = [abs(a) for a in along]
    order = sorted(range(len(normals)), key=offsets.__getitem__)
    count = len(order)
    seen: list[Vec3] = []
    pending: list[tuple[float, int, float, float, float]] = []  # (-cosine, seq, crossing)
    seq = 0
    position = 0  # circles visited
    next_cos = -1.0  # cosine of the distance to the next circle to visit
    if count:
        sine = offsets[order[0]]
        square = 1.0 - sine * sine
        next_cos = sqrt(square if square > 0.0 else 0.0)
    cosine = 0.0
    n0 = n1 = n2 = 0.0
    n: Vec3 = (0.0, 0.0, 0.0)
    while True:
        if pending and (position == count or -pending[0][0] >= next_cos):
            negative, _, u0, u1, u2 = heappop(pending)
            cosine = -negative
            vertex = True
            admitted = True
        elif position < count:
            index = order[position]
            position += 1
            cosine = next_cos
            if position < count:
                sine = offsets[order[position]]
                square = 1.0 - sine * sine
                next_cos = sqrt(square if square > 0.0 else 0.0)
            n0, n1, n2 = n = normals[index]
            seq += 1
            # The projection onto the circle: the target less its component along the normal.
            a = along[index]
            p0, p1, p2 = tx - a * n0, ty - a * n1, tw - a * n2
            norm = sqrt(p0 * p0 + p1 * p1 + p2 * p2)
            vertex = False
            admitted = norm >= _TINY
            if admitted:
                u0, u1, u2 = p0 / norm, p1 / norm, p2 / norm
        else:
            break
        if admitted:
            admitted = _admits(wheels, (u0, u1, u2), tolerance)
            if admitted:
                if u0 * tx + u1 * ty + u2 * tw < 0:
                    u0, u1, u2 = -u0, -u1, -u2
                kind: Literal["edge", "vertex"] = "vertex" if vertex else "edge"
                return (u0, u1, u2), acos(min(1.0, cosine)), kind
        if not vertex:
            for o0, o1, o2 in seen:
                # The crossing of the two circles: the normalised cross product n x other.
                x0 = n1 * o2 - n2 * o1
                x1 = n2 * o0 - n0 * o2
                x2 = n0 * o1 - n1 * o0
                norm = sqrt(x0 * x0 + x1 * x1 + x2 * x2)
                if norm < _TINY:
                    continue
                v0, v1, v2 = x0 / norm, x1 / norm, x2 / norm
                seq += 1
                heappush(pending, (-abs(v0 * tx + v1 * ty + v2 * tw), seq, v0, v1, v2))
            seen.append(n)
    if not normals:
        return target, 0.0, "edge"
    return None


class BorderPair:
    """One constrained wheel's two border normals, as :func:`closest_from_pairs` reads them:
    ``o0, o1, o2`` its lo normal and ``q0, q1, q2`` its hi normal (unit vectors).  Pair ``j``
    of a list holds border circles ``2j`` (lo) and ``2j + 1`` (hi).

    Compiled, the six floats are C doubles in the instance: a normal in a tuple is three
    Python floats to check and unbox every time the search's inner loop reads it (a fifth of
    an infeasible tick)."""

    __slots__ = ("o0", "o1", "o2", "q0", "q1", "q2")

    def __init__(self, o0: float, o1: float, o2: float, q0: float, q1: float, q2: float) -> None:
        self.o0 = o0
        self.o1 = o1
        self.o2 = o2
        self.q0 = q0
        self.q1 = q1
        self.q2 = q2

    def __reduce__(self) -> tuple[type[BorderPair], tuple[float, ...]]:
        """Pickle and copy by the values (compiled classes have no ``__dict__`` to copy)."""
        return (BorderPair, (self.o0, self.o1, self.o2, self.q0, self.q1, self.q2))

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, BorderPair):
            return NotImplemented
        return self.normal(0) == other.normal(0) and self.normal(1) == other.normal(1)

    def __hash__(self) -> int:
        return hash((self.normal(0), self.normal(1)))

    def __repr__(self) -> str:
        return f"BorderPair(lo={self.normal(0)!r}, hi={self.normal(1)!r})"

    def normal(self, side: int) -> Vec3:
        """The lo normal for ``side`` 0 (circle ``2j``), the hi one for 1 (circle ``2j + 1``)."""
        if side == 0:
            return (self.o0, self.o1, self.o2)
        if side == 1:
            return (self.q0, self.q1, self.q2)
        raise IndexError(f"side {side} of a wheel's borders: 0 (lo) or 1 (hi)")


def border_pairs(normals: Sequence[Vec3]) -> list[BorderPair]:
    """``normals`` (lo then hi per wheel) as :class:`BorderPair` objects.

    Raises:
        ValueError: an odd number of normals.
    """
    if len(normals) % 2:
        raise ValueError(f"{len(normals)} border normals: two per wheel (lo, hi) expected")
    pairs = []
    for k in range(0, len(normals), 2):
        o0, o1, o2 = normals[k]
        q0, q1, q2 = normals[k + 1]
        pairs.append(BorderPair(o0, o1, o2, q0, q1, q2))
    return pairs


class SearchWheel:
    """One constrained wheel as :func:`closest_from_search_wheels` reads it: its window as
    in :data:`WheelTuple` (``dx, dy`` in units of L; ``lo, hi`` rad, narrower than pi, and
    their cosines and sines) and its two border normals as in :class:`BorderPair` (``o0,
    o1, o2`` the lo normal, ``q0, q1, q2`` the hi one; unit vectors).

    Compiled, the fourteen floats are C doubles in the instance.  The window as a tuple was
    eight Python floats made for every wheel of every infeasible tick, and unboxed again by
    the admission test of the answer."""

    __slots__ = (
        "cos_hi",
        "cos_lo",
        "dx",
        "dy",
        "hi",
        "lo",
        "o0",
        "o1",
        "o2",
        "q0",
        "q1",
        "q2",
        "sin_hi",
        "sin_lo",
    )

    def __init__(
        self,
        dx: float,
        dy: float,
        lo: float,
        hi: float,
        cos_lo: float,
        sin_lo: float,
        cos_hi: float,
        sin_hi: float,
        o0: float,
        o1: float,
        o2: float,
        q0: float,
        q1: float,
        q2: float,
    ) -> None:
        self.dx = dx
        self.dy = dy
        self.lo = lo
        self.hi = hi
        self.cos_lo = cos_lo
        self.sin_lo = sin_lo
        self.cos_hi = cos_hi
        self.sin_hi = sin_hi
        self.o0 = o0
        self.o1 = o1
        self.o2 = o2
        self.q0 = q0
        self.q1 = q1
        self.q2 = q2

    @classmethod
    def of(cls, window: WheelTuple, pair: BorderPair) -> SearchWheel:
        """The wheel of ``window`` (a :data:`WheelTuple`) with the normals of ``pair``."""
        dx, dy, lo, hi, cos_lo, sin_lo, cos_hi, sin_hi = window
        return cls(
            dx, dy, lo, hi, cos_lo, sin_lo, cos_hi, sin_hi,
            pair.o0, pair.o1, pair.o2, pair.q0, pair.q1, pair.q2,
        )  # fmt: skip

    def window(self) -> WheelTuple:
        """The window as a :data:`WheelTuple`."""
        return (
            self.dx, self.dy, self.lo, self.hi,
            self.cos_lo, self.sin_lo, self.cos_hi, self.sin_hi,
        )  # fmt: skip

    def normal(self, side: int) -> Vec3:
        """The lo normal for ``side`` 0 (circle ``2j``), the hi one for 1 (circle ``2j + 1``)."""
        if side == 0:
            return (self.o0, self.o1, self.o2)
        if side == 1:
            return (self.q0, self.q1, self.q2)
        raise IndexError(f"side {side} of a wheel's borders: 0 (lo) or 1 (hi)")

    def _values(self) -> tuple[float, ...]:
        return (*self.window(), *self.normal(0), *self.normal(1))

    def __reduce__(self) -> tuple[type[SearchWheel], tuple[float, ...]]:
        """Pickle and copy by the values (compiled classes have no ``__dict__`` to copy)."""
        return (SearchWheel, self._values())

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, SearchWheel):
            return NotImplemented
        return self._values() == other._values()

    def __hash__(self) -> int:
        return hash(self._values())

    def __repr__(self) -> str:
        window, lo, hi = self.window(), self.normal(0), self.normal(1)
        return f"SearchWheel(window={window!r}, lo={lo!r}, hi={hi!r})"


def closest_from_borders(
    wheels: Sequence[WheelTuple],
    normals: Sequence[Vec3],
    along: Sequence[float],
    target: Vec3,
    tolerance: float,
) -> tuple[Vec3, float, Literal["edge", "vertex"]] | None:
    """:func:`closest_feasible` (Eq. 26-28) on prepared input, for callers in a hot loop.

    Args:
        wheels: the constrained wheels as :data:`WheelTuple` (windows narrower than pi).
        normals: their border normals, lo then hi per wheel, in that order (unit vectors).
        along: the normals' dot products with ``target`` (the sines of the distances).
        target: the homogeneous ICR to approach, a unit vector.
        tolerance: the admission tolerance (rad, as a sine) of the final check.

    :func:`border_search_input` builds the first three from :class:`WheelConstraint` objects.
    Returns what :func:`closest_feasible` returns; :func:`closest_from_pairs` is the search
    (the normals as :class:`BorderPair` objects, as :class:`~wmr_limit.limiter.Limiter` makes
    them straight from its window bounds).

    Raises:
        ValueError: an odd number of normals, or not one ``along`` value per normal (before
            version 0.2 an IndexError, or extra values ignored), or not one window narrower
            than pi per pair of normals (before, such an extra window was checked by the
            final admission test without being searched, and a missing one not checked).
    """
    return closest_from_pairs(wheels, border_pairs(normals), list(along), target, tolerance)


def _pair_normals(pairs: Sequence[BorderPair | SearchWheel]) -> list[Vec3]:
    """The normals of ``pairs``, lo then hi per wheel (the input of the candidate search)."""
    return [pair.normal(side) for pair in pairs for side in (0, 1)]


def closest_from_pairs(
    wheels: Sequence[WheelTuple],
    pairs: list[BorderPair],
    along: list[float],
    target: Vec3,
    tolerance: float,
) -> tuple[Vec3, float, Literal["edge", "vertex"]] | None:
    """:func:`closest_from_borders` with the normals as :class:`BorderPair` objects (pair
    ``j`` holds circles ``2j`` and ``2j + 1``; ``along`` has one value per circle), and
    :func:`closest_from_search_wheels` with each wheel's window apart from its normals.

    A free window (pi or wider) in ``wheels`` admits every ICR and is left out, as
    :func:`border_search_input` leaves it out.  Raises ValueError when ``along`` does not
    hold two values per pair, or the other windows are not one per pair.
    """
    if len(along) != 2 * len(pairs):
        raise ValueError(f"{len(along)} dot products for {len(pairs)} wheels' two borders")
    windows = [window for window in wheels if not window[3] - window[2] >= _PI]
    if len(windows) != len(pairs):
        raise ValueError(
            f"windows narrower than pi for {len(windows)} wheels, border normals for"
            f" {len(pairs)}: give each constrained wheel's window, in the order of its normals"
        )
    return closest_from_search_wheels(
        [SearchWheel.of(window, pair) for window, pair in zip(windows, pairs, strict=True)],
        along,
        target,
        tolerance,
    )


def _by_candidates(
    wheels: list[SearchWheel], along: list[float], target: Vec3, tolerance: float
) -> tuple[Vec3, float, Literal["edge", "vertex"]] | None:
    """:func:`_nearest_by_candidates` on the search's own input."""
    windows = [wheel.window() for wheel in wheels]
    return _nearest_by_candidates(windows, _pair_normals(wheels), along, target, tolerance)


def closest_from_search_wheels(
    wheels: list[SearchWheel],
    along: list[float],
    target: Vec3,
    tolerance: float,
) -> tuple[Vec3, float, Literal["edge", "vertex"]] | None:
    """:func:`closest_from_borders` with each constrained wheel as one :class:`SearchWheel`
    (wheel ``j`` holds circles ``2j``, its lo border, and ``2j + 1``, its hi one; ``along``
    has one value per circle), as :class:`~wmr_limit.limiter.Limiter` makes them straight
    from its window bounds.

    The body is one long loop on purpose: the limiter calls it on every infeasible tick, and
    splitting it costs calls per circle and per wheel.  Raises ValueError when ``along`` does
    not hold two values per wheel.

    The region meets border circle i (wheel p) where every other wheel admits the point;
    wheel p admits all of it.  Parametrise the circle from the foot of the perpendicular
    from the target: ``u(s) = (t - a_i n_i) + s (n_i x t)``, ``s`` in R (``s = tan`` of the
    angle from the foot, ``a_i = n_i . t``); the cosine of the angle to the target is
    ``cos_i / sqrt(1 + s^2)``, ``cos_i = sqrt(1 - a_i^2)``, so nearer means smaller
    ``|s|``.  Each border function of another wheel is linear along it,
    ``n_j . u(s) = s n_j . (n_i x t) - n_j . (a_i n_i - t)``, so that wheel admits
    (``g_lo g_hi <= 0``, Eq. 15) the ``s`` between its two roots, or outside them: the
    roots are the circle's crossings with the wheel's borders.  The nearest point of the
    region on circle i is the admitted ``s`` nearest 0: the foot itself (an "edge" point,
    Fig. 6a) or an end of the admitted set, a crossing with another wheel's border (a
    "vertex", Fig. 6b).

    Circles are visited nearest first, and a circle no nearer than the best point so far
    ends the search; on the others only ``|s|`` below the best point's counts, which often
    empties the admitted set after one or two wheels.  No point is built until the answer is
    known.  The admitted sets use exact signs; when no circle yields a point (an empty
    region, or one so thin that rounding loses it, as with windows 1e-9 rad wide), when a
    border runs within 1e-6 rad of the circle being searched (two wheels sharing a border
    line: exact signs along it are noise) or when the answer fails the admission test, the
    candidate search :func:`_nearest_by_candidates`, with the admission tolerance, decides.
    Both find the same nearest distance; crossings of nearly parallel borders are
    ill-conditioned in either (about 1e-16 rad over the angle between them), so on exact
    ties and in such cases the two may return different, equally near points.
    """
    # -- setup: circles nearest first ---------------------------------------------------
    tx, ty, tw = target
    sines = along
    count = len(sines)
    if count != 2 * len(wheels):
        raise ValueError(f"{count} dot products for {len(wheels)} wheels' two borders")
    # The circles by |along|, an insertion sort (stable, as sorted() is): compiled, sorted()
    # with a key calls back into the interpreter for every circle.  |along| is taken at each
    # read: a list of it would be a Python float made for every circle.
    order: list[int] = []
    for k in range(count):
        key = abs(sines[k])
        j = k
        order.append(k)
        while j > 0 and abs(sines[order[j - 1]]) > key:
            order[j] = order[j - 1]
            j -= 1
        order[j] = k
    inf = math.inf
    best_cos = 0.0
    best_circle = -1  # the circle of the best point so far
    best_other = -1  # the circle it crosses there, or -1 for the foot
    for index in order:
        # -- circle i: stop when it is no nearer than the best point; set up u(s) ----------
        sine = abs(sines[index])
        square = 1.0 - sine * sine
        if square <= 0.0:
            break  # this circle and the rest are a quarter turn away: left to the fallback
        cos_i = sqrt(square)
        if cos_i <= best_cos:
            break
        circle = wheels[index >> 1]
        if index & 1:
            n0, n1, n2 = circle.q0, circle.q1, circle.q2
        else:
            n0, n1, n2 = circle.o0, circle.o1, circle.o2
        a = sines[index]
        m0 = n1 * tw - n2 * ty  # n_i x t
        m1 = n2 * tx - n0 * tw
        m2 = n0 * ty - n1 * tx
        # (d, e) of a border is (sin of its angle to this circle) cos_i times a unit vector.
        parallel = _PARALLEL * cos_i
        f0 = a * n0 - tx  # minus the foot, unnormalised: a_i n_i - t
        f1 = a * n1 - ty
        f2 = a * n2 - tw
        # The admitted s so far: [lo_s, hi_s] less the open holes; lo_k, hi_k are the
        # circles whose crossings bound it (-1: no crossing, the end of the search range).
        lo_k = hi_k = -1
        if best_circle < 0:
            lo_s, hi_s = -inf, inf
        else:
            ratio = cos_i / best_cos
            limit = sqrt(ratio * ratio - 1.0)  # |s| beyond this is no nearer than the best
            lo_s, hi_s = -limit, limit
        holes: list[tuple[float, float, int, int]] | None = None
        own = index >> 1  # this circle's wheel
        # -- narrow the admitted s wheel by wheel (an interval, or holes cut out of it) -----
        for j in range(len(wheels)):
            if j == own:
                continue
            other_wheel = wheels[j]
            k = 2 * j  # wheel j's lo circle
            o0, o1, o2 = other_wheel.o0, other_wheel.o1, other_wheel.o2
            q0, q1, q2 = other_wheel.q0, other_wheel.q1, other_wheel.q2
            d1 = o0 * m0 + o1 * m1 + o2 * m2
            e1 = o0 * f0 + o1 * f1 + o2 * f2
            d2 = q0 * m0 + q1 * m1 + q2 * m2
            e2 = q0 * f0 + q1 * f1 + q2 * f2
            if (-parallel < d1 < parallel and -parallel < e1 < parallel) or (
                -parallel < d2 < parallel and -parallel < e2 < parallel
            ):
                # A border (nearly) along this circle: its sign here is rounding noise, or so
                # close to the tolerance that exact signs and the admission test disagree.
                return _by_candidates(wheels, sines, target, tolerance)
            # Wheel k admits the s where (s d1 - e1) (s d2 - e2) <= 0.
            if d1 != 0.0 and d2 != 0.0:
                r1 = e1 / d1
                r2 = e2 / d2
                k1, k2 = k, k + 1
                if r1 > r2:
                    r1, r2, k1, k2 = r2, r1, k2, k1
                if (d1 > 0.0) == (d2 > 0.0):  # between the roots
                    if r1 > lo_s:
                        lo_s, lo_k = r1, k1
                    if r2 < hi_s:
                        hi_s, hi_k = r2, k2
                    if lo_s > hi_s:
                        break
                elif holes is None:  # outside them
                    holes = [(r1, r2, k1, k2)]
                else:
                    holes.append((r1, r2, k1, k2))
            elif d1 == 0.0 and d2 == 0.0:  # both borders cross it at s = infinity
                if e1 * e2 > 0.0:
                    lo_s, hi_s = inf, -inf
                    break
            else:  # one border crosses it at infinity: e (s slope - e_root) >= 0, a half-line
                if d1 == 0.0:
                    constant, slope, root, k1 = e1, d2, e2 / d2, k + 1
                else:
                    constant, slope, root, k1 = e2, d1, e1 / d1, k
                if constant == 0.0:
                    continue
                if (constant > 0.0) == (slope > 0.0):
                    if root > lo_s:
                        lo_s, lo_k = root, k1
                elif root < hi_s:
                    hi_s, hi_k = root, k1
                if lo_s > hi_s:
                    break
        if lo_s > hi_s:
            continue
        # -- the admitted s nearest 0, outside the holes; keep it if it is the best so far --
        # ``other`` is the circle crossed there (-1 at the foot, s = 0).
        if lo_s <= 0.0 <= hi_s:
            s, other = 0.0, -1
        elif lo_s > 0.0:
            s, other = lo_s, lo_k
        else:
            s, other = hi_s, hi_k
        if holes is not None:
            ends = [(s, other)]
            for h1, h2, k1, k2 in holes:
                if lo_s <= h1 <= hi_s:
                    ends.append((h1, k1))
                if lo_s <= h2 <= hi_s:
                    ends.append((h2, k2))
            ends.sort(key=lambda end: abs(end[0]))
            for end in ends:
                if not any(h1 < end[0] < h2 for h1, h2, _, _ in holes):
                    s, other = end
                    break
            else:
                continue
        if s != 0.0 and other < 0:
            continue  # the end of the search range: no nearer than the best
        key = cos_i / sqrt(1.0 + s * s)
        if key > best_cos:
            best_cos, best_circle, best_other = key, index, other
    # -- build the best point and check it (else the candidate search decides) ------------
    if best_circle < 0:
        return _by_candidates(wheels, sines, target, tolerance)
    # The point itself, as the candidate search forms it: the projection onto the circle or
    # the normalised cross product of the two normals.  Ill-conditioned crossings (nearly
    # parallel borders, or a quarter turn away) are checked by the admission test.
    n0, n1, n2 = wheels[best_circle >> 1].normal(best_circle & 1)
    kind: Literal["edge", "vertex"]
    if best_other < 0:
        a = sines[best_circle]
        u0, u1, u2 = tx - a * n0, ty - a * n1, tw - a * n2
        cosine = best_cos
        kind = "edge"
    else:
        o0, o1, o2 = wheels[best_other >> 1].normal(best_other & 1)
        u0 = n1 * o2 - n2 * o1
        u1 = n2 * o0 - n0 * o2
        u2 = n0 * o1 - n1 * o0
        kind = "vertex"
    norm = sqrt(u0 * u0 + u1 * u1 + u2 * u2)
    if norm < _TINY:
        return _by_candidates(wheels, sines, target, tolerance)
    u0, u1, u2 = u0 / norm, u1 / norm, u2 / norm
    dot = u0 * tx + u1 * ty + u2 * tw
    if kind == "vertex":
        cosine = abs(dot)
    if dot < 0:
        u0, u1, u2 = -u0, -u1, -u2
    for wheel in wheels:
        if not _wheel_admits(
            wheel.dx, wheel.dy, wheel.lo, wheel.hi, wheel.cos_lo, wheel.sin_lo,
            wheel.cos_hi, wheel.sin_hi, u0, u1, u2, tolerance,
        ):  # fmt: skip
            return _by_candidates(wheels, sines, target, tolerance)
    return (u0, u1, u2), acos(min(1.0, cosine)), kind
