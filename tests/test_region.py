"""The feasible region: fast vs the exact reference, and closest points vs brute force."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

import wmr_limit.region as region
from oracles import admitted, brute_closest, distances, local_grid
from wmr_limit import kernel_status
from wmr_limit.kinematics import icr_to_unit
from wmr_limit.region import (
    FEASIBILITY_TOLERANCE,
    WheelConstraint,
    _nearest_by_candidates,
    admits_all,
    border_search_input,
    closest_by_candidates,
    closest_feasible,
    closest_from_borders,
    max_violation,
    region_fast,
    region_reference,
)

unit_floats = st.floats(-1.0, 1.0)


@st.composite
def constraint_sets(draw: st.DrawFn, consistent: bool) -> tuple[WheelConstraint, ...]:
    """2-8 wheels; with ``consistent`` the windows all contain the direction of one ICR."""
    count = draw(st.integers(2, 8))
    if consistent:
        v = np.array([draw(unit_floats), draw(unit_floats), draw(unit_floats)])
        assume(np.linalg.norm(v) > 0.1)
        icr = v / np.linalg.norm(v)
    out: list[WheelConstraint] = []
    while len(out) < count:
        dx, dy = draw(st.floats(-2, 2)), draw(st.floats(-2, 2))
        if any(math.hypot(dx - c.dx, dy - c.dy) < 0.05 for c in out):
            continue  # a robot's wheels never share a place (Robot.validate)
        if consistent:
            vx = icr[0] - icr[2] * dy
            vy = icr[1] + icr[2] * dx
            center = math.atan2(vy, vx) + math.pi * draw(st.integers(-1, 1))
        else:
            center = draw(st.floats(-4, 4))
        # Windows at least 1e-6 rad wide: a zero-width window makes the region a single point
        # that rounding can lose; the limiter widens every window by its tolerance for that.
        below = draw(st.floats(5e-7, 0.4))
        above = draw(st.floats(5e-7, 0.4))
        out.append(WheelConstraint.make(dx, dy, center - below, center + above))
    return tuple(out)


def unit_vectors() -> st.SearchStrategy[tuple[float, float, float]]:
    return (
        st.tuples(unit_floats, unit_floats, unit_floats)
        .filter(lambda v: math.sqrt(sum(c * c for c in v)) > 0.1)
        .map(lambda v: tuple(c / math.sqrt(sum(x * x for x in v)) for c in v))  # type: ignore[return-value]
    )


def membership(pieces, t: float) -> bool:  # type: ignore[no-untyped-def]
    return any(p.contains(t) for p in pieces)


def assert_same_pieces(constraints: tuple[WheelConstraint, ...]) -> None:
    """Fast and reference pieces agree at 360 points per circle.

    Where they disagree, the point must lie within 1e-6 rad of the border: the reference
    tests one point per piece with the admission tolerance, so a sliver whose violation is
    below the tolerance at its midpoint can pass there while the fast sweep, which uses exact
    crossings, excludes it.
    """
    fast = region_fast(constraints)
    ref = region_reference(constraints)
    assert fast.circles == ref.circles
    for circle in fast.circles:
        fp = fast.pieces_of(circle.wheel, circle.side)
        rp = ref.pieces_of(circle.wheel, circle.side)
        for k in range(360):
            t = (k + 0.37) * math.pi / 360
            if membership(fp, t) != membership(rp, t):
                assert max_violation(constraints, circle.point(t)) < 1e-6, (circle, t, fp, rp)


@given(constraint_sets(consistent=True))
def test_fast_region_matches_reference_when_wheels_agree(constraints) -> None:  # type: ignore[no-untyped-def]
    assert_same_pieces(constraints)
    assert not region_fast(constraints).empty


@given(constraint_sets(consistent=False))
def test_fast_region_matches_reference_for_any_windows(constraints) -> None:  # type: ignore[no-untyped-def]
    assert_same_pieces(constraints)


@given(constraint_sets(consistent=True))
def test_pieces_lie_in_the_region_and_on_its_border(constraints) -> None:  # type: ignore[no-untyped-def]
    region = region_fast(constraints)
    for piece in region.pieces:
        for f in (0.1, 0.5, 0.9):
            point = piece.circle.point(piece.start + f * piece.length)
            assert admits_all(constraints, point, 1e-9)


@given(constraint_sets(consistent=True), unit_vectors())
def test_closest_fast_matches_region_projection(constraints, target) -> None:  # type: ignore[no-untyped-def]
    assume(not admits_all(constraints, target))
    fast = closest_feasible(constraints, target)
    ref = region_fast(constraints).closest(target)
    assert fast is not None and ref is not None
    assert fast[1] == pytest.approx(ref[1], abs=1e-8)
    assert admits_all(constraints, fast[0], 1e-9)


@given(constraint_sets(consistent=True), unit_vectors())
def test_closest_is_optimal_against_brute_force(constraints, target) -> None:  # type: ignore[no-untyped-def]
    """No admitted sample (200k global points, a 201x201 local grid) is closer (tol 1e-9 rad)."""
    assume(not admits_all(constraints, target))
    found = closest_feasible(constraints, target)
    assert found is not None
    point, angle, _ = found
    best_global = brute_closest(constraints, target, 200_000)
    if best_global is not None:
        assert angle <= best_global + 1e-9
    grid = local_grid(point, 0.02, 201)
    mask = admitted(constraints, grid)
    if mask.any():
        assert angle <= float(distances(grid[mask], target).min()) + 1e-9


def test_region_from_rest_allows_straight_ahead_only_nearby() -> None:
    # Paper robot, all wheels at 0 rad and at rest: they may turn by +-a T^2 = 0.0393 rad.
    a_t2 = 10 * math.pi / 2 * 0.05**2
    positions = [(0.30, 0.25), (0.30, -0.25), (-0.30, 0.25), (-0.30, -0.25)]
    scale = math.hypot(0.30, 0.25)
    cons = tuple(WheelConstraint.make(x / scale, y / scale, -a_t2, a_t2) for x, y in positions)
    assert admits_all(cons, (1.0, 0.0, 0.0))  # straight ahead: the ICR at infinity
    assert not admits_all(cons, (0.0, 1.0, 0.0))  # sideways
    assert not admits_all(cons, icr_to_unit((0.0, 2.0), scale))  # a 2 m left turn...
    assert admits_all(cons, icr_to_unit((0.0, 20.0), scale))  # ...a 20 m one is fine
    region = region_fast(cons)
    assert not region.empty
    assert len(region.pieces) >= 4


def test_wheels_that_disagree_leave_an_empty_region() -> None:
    cons = (
        WheelConstraint.make(1.0, 0.0, -0.01, 0.01),
        WheelConstraint.make(-1.0, 0.0, 0.5, 0.52),
        WheelConstraint.make(0.0, 1.0, 1.3, 1.31),
    )
    region = region_fast(cons)
    assert region.empty
    assert region_reference(cons).empty
    assert closest_feasible(cons, (0.0, 1.0, 0.0)) is None
    assert max_violation(cons, (1.0, 0.0, 0.0)) > 0.1


def test_icr_on_a_wheel_is_admitted_by_that_wheel() -> None:
    # The apex of a wheel's double wedge (the singular point): any angle serves there.
    cons = (WheelConstraint.make(0.5, 0.5, 0.0, 0.01), WheelConstraint.make(-0.5, 0.5, 0.0, 3.2))
    apex = icr_to_unit((0.5, 0.5), 1.0)
    assert admits_all(cons, apex)
    assert not admits_all(cons, icr_to_unit((0.6, 0.5), 1.0))


def search_input(
    constraints: tuple[WheelConstraint, ...], target: tuple[float, float, float]
) -> tuple[object, ...]:
    """The arguments of the private searches, as closest_feasible builds them."""
    return (*border_search_input(constraints, target), target, 1e-9)


def closest_eager(
    constraints: tuple[WheelConstraint, ...], target: tuple[float, float, float]
) -> tuple[tuple[float, float, float], float, str] | None:
    """The closest-point search as first written: every candidate tested as it is found.

    :func:`closest_feasible` defers the tests of crossings (a heap) and must give the same
    answer to the last bit, ties included.
    """
    normals = [c.normal(side) for c in constraints if not c.free for side in ("lo", "hi")]

    def dot(a, b):  # type: ignore[no-untyped-def]
        return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]

    def normalized(a):  # type: ignore[no-untyped-def]
        norm = math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])
        return None if norm < 1e-12 else (a[0] / norm, a[1] / norm, a[2] / norm)

    offsets = [abs(dot(n, target)) for n in normals]
    best, best_cos, kind, seen = None, -1.0, "edge", []
    for index in sorted(range(len(normals)), key=offsets.__getitem__):
        cos_circle = math.sqrt(max(0.0, 1.0 - offsets[index] ** 2))
        if cos_circle <= best_cos:
            break
        n = normals[index]
        along = dot(n, target)
        projection = normalized(tuple(t - along * c for t, c in zip(target, n, strict=True)))
        if projection is not None and admits_all(constraints, projection):
            best, best_cos, kind = projection, cos_circle, "edge"
        else:
            for o in seen:
                cross = (
                    n[1] * o[2] - n[2] * o[1],
                    n[2] * o[0] - n[0] * o[2],
                    n[0] * o[1] - n[1] * o[0],
                )
                vertex = normalized(cross)
                if vertex is None:
                    continue
                cosine = abs(dot(vertex, target))
                if cosine > best_cos and admits_all(constraints, vertex):
                    best, best_cos, kind = vertex, cosine, "vertex"
        seen.append(n)
    if best is None:
        return (target, 0.0, "edge") if not normals else None
    if dot(best, target) < 0:
        best = (-best[0], -best[1], -best[2])
    return best, math.acos(min(1.0, best_cos)), kind


def test_border_pairs_hold_each_wheels_two_normals() -> None:
    import copy
    import pickle

    from wmr_limit.region import BorderPair, _pair_normals, border_pairs

    normals = [(0.0, 1.0, 0.5), (1.0, 0.0, -0.25), (0.6, 0.8, 0.0), (-0.8, 0.6, 1e-300)]
    pairs = border_pairs(normals)
    assert [pairs[0].normal(0), pairs[0].normal(1), pairs[1].normal(0), pairs[1].normal(1)] == (
        normals
    )
    assert _pair_normals(pairs) == normals
    assert isinstance(pairs[1], BorderPair)
    # Pickled and copied by value (a compiled instance cannot be set after it is made).
    assert pickle.loads(pickle.dumps(pairs)) == pairs
    assert copy.copy(pairs[1]) == pairs[1] and copy.deepcopy(pairs[1]) == pairs[1]
    assert pairs[0] != pairs[1]
    assert repr(pairs[0]) == "BorderPair(lo=(0.0, 1.0, 0.5), hi=(1.0, 0.0, -0.25))"
    with pytest.raises(IndexError, match="side 2 of a wheel's borders"):
        pairs[1].normal(2)
    with pytest.raises(ValueError, match="3 border normals: two per wheel"):
        border_pairs(normals[:3])


def test_a_search_wheel_holds_its_window_and_its_two_normals() -> None:
    import copy
    import pickle

    from wmr_limit.region import BorderPair, SearchWheel, _pair_normals

    window = (0.5, -0.25, -0.1, 0.2, math.cos(-0.1), math.sin(-0.1), math.cos(0.2), math.sin(0.2))
    pair = BorderPair(0.0, 1.0, 0.5, 1.0, 0.0, -0.25)
    wheel = SearchWheel.of(window, pair)
    assert wheel.window() == window
    assert (wheel.normal(0), wheel.normal(1)) == (pair.normal(0), pair.normal(1))
    assert _pair_normals([wheel]) == _pair_normals([pair])
    # Pickled and copied by value (a compiled class has no __dict__ to copy).
    assert pickle.loads(pickle.dumps(wheel)) == wheel
    assert copy.copy(wheel) == wheel and copy.deepcopy(wheel) == wheel
    assert hash(copy.copy(wheel)) == hash(wheel)
    assert wheel != SearchWheel.of((0.6, *window[1:]), pair)  # type: ignore[arg-type]
    assert wheel != SearchWheel.of(window, BorderPair(0.0, 1.0, 0.5, 1.0, 0.0, 0.25))
    assert (wheel == pair) is False
    assert repr(wheel).startswith("SearchWheel(window=(0.5, -0.25, -0.1, 0.2, ")
    assert repr(wheel).endswith("lo=(0.0, 1.0, 0.5), hi=(1.0, 0.0, -0.25))")
    with pytest.raises(IndexError, match="side 2 of a wheel's borders"):
        wheel.normal(2)


def test_the_search_refuses_inputs_that_do_not_match() -> None:
    """Malformed input is one error naming the counts (was an IndexError, or values ignored)."""
    cons = (WheelConstraint.make(0.5, 0.5, 0.0, 0.01), WheelConstraint.make(-0.5, 0.5, 1.0, 1.1))
    target = (0.0, 1.0, 0.0)
    wheels, normals, along = border_search_input(cons, target)
    assert closest_from_borders(wheels, normals, along, target, 1e-9) is not None
    with pytest.raises(ValueError, match="3 border normals"):
        closest_from_borders(wheels, normals[:3], along[:3], target, 1e-9)
    with pytest.raises(ValueError, match="5 dot products for 2 wheels"):
        closest_from_borders(wheels, normals, [*along, 0.0], target, 1e-9)
    with pytest.raises(ValueError, match="3 dot products for 2 wheels"):
        closest_from_borders(wheels, normals, along[:3], target, 1e-9)


@st.composite
def symmetric_constraint_sets(draw: st.DrawFn) -> tuple[WheelConstraint, ...]:
    """Four wheels on a rectangle with mirrored windows: exact ties between candidates."""
    a, b = draw(st.floats(0.2, 1.0)), draw(st.floats(0.2, 1.0))
    scale = math.hypot(a, b)
    centre = draw(st.sampled_from([0.0, math.pi / 2, 0.3]))
    half = draw(st.sampled_from([1e-9, 0.0393, 0.0785]))
    return tuple(
        WheelConstraint.make(sx * a / scale, sy * b / scale, centre - half, centre + half)
        for sx, sy in ((1, 1), (1, -1), (-1, 1), (-1, -1))
    )


@given(
    st.one_of(constraint_sets(consistent=True), constraint_sets(consistent=False)), unit_vectors()
)
def test_one_wheels_admission_is_the_admission_of_all(constraints, u) -> None:  # type: ignore[no-untyped-def]
    """``_wheel_admits``, which the search's own check calls wheel by wheel, agrees with the
    heading-in-window oracle for each wheel (inside: admitted; more than 1e-6 rad outside:
    not), and all together it is :func:`admits_all` for the set."""
    from wmr_limit.region import _wheel_admits

    each = [_wheel_admits(*c, *u, FEASIBILITY_TOLERANCE) for c in constraints]
    point = np.array([u])
    for c, answer in zip(constraints, each, strict=True):
        if admitted((c,), point)[0]:
            assert answer
        elif not admitted((c,), point, slack=1e-6)[0]:
            assert not answer
    assert all(each) == admits_all(constraints, u)


@given(
    st.one_of(
        constraint_sets(consistent=True),
        constraint_sets(consistent=False),
        symmetric_constraint_sets(),
    ),
    unit_vectors(),
)
def test_the_search_on_pairs_is_the_search_on_wheels(constraints, target) -> None:  # type: ignore[no-untyped-def]
    """:func:`closest_from_pairs` (a window and a :class:`BorderPair` per wheel) gives
    :func:`closest_from_search_wheels`'s answer on the same wheels, to the last bit."""
    from wmr_limit.region import SearchWheel, border_pairs, closest_from_pairs
    from wmr_limit.region import closest_from_search_wheels as search

    wheels, normals, along = border_search_input(constraints, target)
    pairs = border_pairs(normals)
    joined = [SearchWheel.of(tuple(w), p) for w, p in zip(wheels, pairs, strict=True)]  # type: ignore[arg-type]
    expected = search(joined, list(along), target, FEASIBILITY_TOLERANCE)
    assert closest_from_pairs(wheels, pairs, list(along), target, FEASIBILITY_TOLERANCE) == expected
    assert closest_from_borders(wheels, normals, along, target, FEASIBILITY_TOLERANCE) == expected
    # A free window admits every ICR: left out, as border_search_input leaves it out.
    free = WheelConstraint.make(0.3, -0.5, 0.0, 4.0)
    assert closest_from_pairs([free, *wheels], pairs, list(along), target, 1e-9) == expected
    with pytest.raises(ValueError, match=r"narrower than pi for \d+ wheels, border normals for"):
        closest_from_pairs(
            [*wheels, (0.3, -0.5, 0.0, 0.1, 1.0, 0.0, 1.0, 0.1)], pairs, list(along), target, 1e-9
        )
    with pytest.raises(ValueError, match="dot products for"):  # checked first, as before
        closest_from_pairs([*wheels, free, free], pairs, [*along, 0.0], target, 1e-9)


def test_the_search_checks_its_answers_without_the_fallback(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """On a closed loop of the paper robot (edge and vertex ticks by the thousand) every
    answer of the per-circle search passes its own admission check: none goes to the
    candidate search.  A wrong argument to that check (two swapped, say) still gives valid
    answers, by the fallback, with other bits on ties: only the count of fallbacks shows it.
    Compiled code calls its module's functions directly, so the count is taken on the
    pure-Python kernel (CI runs the suite on it too)."""
    import random

    from wmr_limit import Limiter, Twist, WheelState, paper_robot

    if kernel_status().compiled:
        pytest.skip("compiled code calls _nearest_by_candidates directly: nothing to count")
    fallbacks: list[object] = []
    fallback = region._nearest_by_candidates

    def counted(*args):  # type: ignore[no-untyped-def]
        fallbacks.append(args)
        return fallback(*args)

    monkeypatch.setattr(region, "_nearest_by_candidates", counted)
    robot = paper_robot()
    limiter = Limiter(robot)
    rng = random.Random(7)
    cases: dict[str, int] = {}
    for _ in range(20):
        limiter.reset()
        steer, rate = [rng.uniform(-1.0, 1.0)] * 4, [0.0] * 4
        desired = [rng.uniform(-1.0, 1.0) for _ in range(3)]
        for _ in range(150):
            if rng.random() < 0.05:
                desired = [rng.uniform(-2.0, 2.0), rng.uniform(-2.0, 2.0), rng.uniform(-3.0, 3.0)]
            else:
                desired = [value + rng.gauss(0.0, 0.05) for value in desired]
            result = limiter.step(Twist(*desired), WheelState(steer, rate))
            cases[result.case] = cases.get(result.case, 0) + 1
            pairs = zip(steer, result.steer_set, strict=True)
            rate = [(new - old) / robot.period for old, new in pairs]
            steer = list(result.steer_set)
    assert cases.get("vertex", 0) + cases.get("edge", 0) >= 1000, cases
    assert fallbacks == []


@given(
    st.one_of(
        constraint_sets(consistent=True),
        constraint_sets(consistent=False),
        symmetric_constraint_sets(),
    ),
    st.one_of(
        unit_vectors(),
        st.sampled_from([(0.0, 1.0, 0.0), (1.0, 0.0, 0.0), (0.0, 0.0, 1.0), (0.0, -1.0, 0.0)]),
    ),
)
def test_candidate_search_matches_the_eager_search_to_the_last_bit(constraints, target) -> None:  # type: ignore[no-untyped-def]
    assume(not admits_all(constraints, target))
    assert _nearest_by_candidates(*search_input(constraints, target)) == closest_eager(
        constraints, target
    )


@st.composite
def shared_border_sets(draw: st.DrawFn) -> tuple[WheelConstraint, ...]:
    """Two wheels whose windows end at (or within 1e-7 rad of) the heading perpendicular to
    the line through them: their border lines (nearly) coincide.  Plus 0-2 other wheels."""
    phi = draw(st.floats(-math.pi, math.pi))
    px, py = draw(st.floats(-1, 1)), draw(st.floats(-1, 1))
    edge = phi + math.pi / 2
    out = []
    for along_line in draw(
        st.lists(st.floats(-1, 1), min_size=2, max_size=2, unique=True).filter(
            lambda xs: abs(xs[0] - xs[1]) > 0.05
        )
    ):
        offset = draw(st.sampled_from([0.0, 1e-12, -1e-12, 1e-9, -1e-9, 1e-7, -1e-7]))
        width = draw(st.floats(1e-6, 0.5))
        lo, hi = (
            (edge - width, edge + offset) if draw(st.booleans()) else (edge + offset, edge + width)
        )
        out.append(
            WheelConstraint.make(
                px + along_line * math.cos(phi), py + along_line * math.sin(phi), lo, hi
            )
        )
    for _ in range(draw(st.integers(0, 2))):
        centre = draw(st.floats(-4, 4))
        out.append(
            WheelConstraint.make(
                draw(st.floats(-2, 2)),
                draw(st.floats(-2, 2)),
                centre - draw(st.floats(0, 0.4)),
                centre + draw(st.floats(1e-6, 0.4)),
            )
        )
    return tuple(out)


def test_a_border_shared_by_two_wheels_does_not_cut_the_circle() -> None:
    """Found in review: two wheels whose windows both end at pi/2 share a border line; along
    it the other wheel's border function is rounding noise and once cut away the nearest
    point (0.3218 rad), leaving 0.3611 rad.  Such problems go to the candidate search."""
    h = math.pi / 2
    constraints = (
        WheelConstraint.make(-0.5, 0.5, h - 0.1, h),
        WheelConstraint.make(-1.0, 0.5, h - 0.3, h),
    )
    target = (0.7071067811865475, 0.0, 0.7071067811865475)
    found = closest_feasible(constraints, target)
    assert found is not None
    assert found[1] == pytest.approx(0.3217505543966423, abs=1e-12)
    best_global = brute_closest(constraints, target, 200_000)
    assert best_global is not None and found[1] <= best_global + 1e-9


@given(
    st.one_of(
        constraint_sets(consistent=True),
        constraint_sets(consistent=False),
        symmetric_constraint_sets(),
        shared_border_sets(),
    ),
    st.one_of(
        unit_vectors(),
        st.sampled_from([(0.0, 1.0, 0.0), (1.0, 0.0, 0.0), (0.0, 0.0, 1.0), (0.0, -1.0, 0.0)]),
    ),
)
def test_circle_search_finds_the_eager_search_distance(constraints, target) -> None:  # type: ignore[no-untyped-def]
    """The per-circle search (closest_feasible) against the eager candidate search.

    Same verdict (a point or None), an admitted point, the same distance within 1e-8 rad:
    crossings of nearly parallel borders (windows 1e-9 rad wide on a symmetric robot) are
    ill-conditioned, about 1e-16 over the angle between them, and the two searches compute
    them differently.  On exact ties the points may differ.
    """
    assume(not admits_all(constraints, target))
    found = closest_feasible(constraints, target)
    eager = closest_eager(constraints, target)
    assert (found is None) == (eager is None)
    if found is not None and eager is not None:
        assert admits_all(constraints, found[0], 1e-9)
        assert found[0][0] * target[0] + found[0][1] * target[1] + found[0][2] * target[2] >= 0
        assert found[1] == pytest.approx(eager[1], abs=1e-8)


def test_circle_search_falls_back_to_the_candidates_on_a_sliver(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Windows 2e-9 rad wide on a symmetric robot leave a region that the exact signs of the
    per-circle search lose; the candidate search, with the admission tolerance, finds it."""
    half = 1e-9
    a, b = 0.5993798125353471, 0.8004647651990013
    constraints = tuple(
        WheelConstraint.make(sx * a, sy * b, -half, half)
        for sx, sy in ((1, 1), (1, -1), (-1, 1), (-1, -1))
    )
    target = (-0.2440386164406936, -0.9385575674253679, -0.2440386164406936)
    fallback = region._nearest_by_candidates
    answers: list[object] = []

    def spy(*args):  # type: ignore[no-untyped-def]
        answers.append(fallback(*args))
        return answers[-1]

    fallback_answer = closest_by_candidates(constraints, target)
    monkeypatch.setattr(region, "_nearest_by_candidates", spy)
    found = closest_feasible(constraints, target)
    assert found == fallback_answer
    if not kernel_status().compiled:  # compiled code calls its module's functions directly
        assert answers == [found]
    assert found is not None
    assert admits_all(constraints, found[0], 1e-9)
    assert found[1] == pytest.approx(closest_eager(constraints, target)[1], abs=1e-12)  # type: ignore[index]
