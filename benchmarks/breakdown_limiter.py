"""Where an infeasible tick's time goes: the limiter's parts timed one by one.

Run:  python benchmarks/breakdown_limiter.py [--problems N] [--repeat R] [--seed S]

On the infeasible problems ``bench_limiter.py`` records (the same seed gives the same
problems), it times, as the median over problems of the median of ``--repeat`` calls:

* the whole tick (``Limiter._limit``, what ``limit_command`` runs);
* the fused window pass (windows, heading and cheap check; it stops steering at the first
  wheel whose window misses);
* the border normals (``Limiter._borders``);
* the closest-point search on its own (``region.closest_from_search_wheels``, inputs prepared
  beforehand);
* the set values for the chosen ICR (``Limiter._steering``);
* the whole tick again with the search's answer looked up instead of computed, and with
  the normals skipped as well: the whole minus these is what the search and the normals
  cost inside a tick, where the rest of the tick's code runs between them (more than on
  their own: the standalone figures repeat one call on warm caches and branch history).
  These two rows patch the limiter module's ``closest_from_search_wheels`` and the instance's
  ``_borders``, which compiled code does not look up: they are measured on the pure-Python
  kernel only (``WMR_LIMIT_PURE_PYTHON=1``) and left out, with a line saying so, on the
  compiled one (``callgrind_limiter.py`` counts a compiled tick).

A report for deciding where to work; it uses private functions and always exits 0.
"""

from __future__ import annotations

import argparse
import functools
import gc
import math
import statistics
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import wmr_limit.limiter as limiter_module
from wmr_limit import Limiter, paper_robot
from wmr_limit.kernel import kernel_status
from wmr_limit.region import closest_from_search_wheels

Vec3 = tuple[float, float, float]


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--problems", type=int, default=4000, help="recorded ticks (4000)")
    parser.add_argument("--repeat", type=int, default=7, help="timed calls per part (7)")
    parser.add_argument("--seed", type=int, default=2026, help="path generator seed")
    args = parser.parse_args(argv)
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import bench_limiter  # the problem recorder, beside this script

    limiter = Limiter(paper_robot())
    if limiter.options.window_model != "corrected":
        raise SystemExit("the breakdown follows the corrected window model's path")
    tolerance = limiter.options.tolerance
    problems = [
        p
        for p in bench_limiter.record_problems(limiter, args.problems, args.seed)
        if p.result.case in ("edge", "vertex")
    ]
    # Per problem: the target and size as _limit forms them, the windows, the search input.
    prepared: list[tuple[Any, Vec3, float, Any, Any]] = []
    for p in problems:
        vx, vy, omega = p.desired
        wz = omega * limiter._scale
        size = math.sqrt(vx * vx + vy * vy + wz * wz)  # as _limit forms it
        target = (vx / size, vy / size, wz / size)
        bounds = limiter._windows_and_steering(
            tuple(p.state.steer), tuple(p.state.steer_rate), target, tolerance, size
        )[0]
        prepared.append((p, target, size, bounds, limiter._borders(bounds, target)))
    real_search = limiter_module.closest_from_search_wheels
    patchable = not kernel_status().compiled

    def look_up(answer: object | None, skip_normals: bool = False) -> None:
        """Patch the tick's search to return ``answer`` (None: restore it), and its border
        normals to be skipped."""
        if not patchable:
            return
        if answer is None:
            limiter_module.closest_from_search_wheels = real_search
        else:
            limiter_module.closest_from_search_wheels = lambda w, a, t, tol: answer  # type: ignore[assignment]
        if skip_normals:
            limiter._borders = lambda b, t: ([], [])  # type: ignore[method-assign]
        else:
            vars(limiter).pop("_borders", None)  # the method again

    names = (
        "whole tick",
        "fused window pass",
        "border normals",
        "search, on its own",
        "set values for the answer",
        "whole tick, answer looked up",
        "whole tick, answer looked up, no normals",
    )
    if not patchable:
        names = names[:5]
    samples: dict[str, list[float]] = {name: [] for name in names}
    print(f"wmr-limit infeasible tick breakdown (paper robot, {kernel_status().describe()})")
    print(f"problems: {len(prepared)} infeasible of {args.problems}; repeat={args.repeat}")
    # Problem by problem, every part in turn: a burst of load on the host hits all parts.
    gc.disable()
    nearer_circles = []  # border circles whose foot is nearer than the answer
    try:
        for p, target, size, bounds, search in prepared:
            chosen = p.result.chosen_icr
            answer = closest_from_search_wheels(*search, target, tolerance)
            assert answer is not None  # edge and vertex ticks have an answer
            nearer_circles.append(
                sum(abs(a) < math.sin(answer[1]) for a in search[1])  # along: sines
            )
            whole = functools.partial(limiter._limit, p.desired, p.state, p.previous)
            calls: tuple[tuple[Callable[[], object], object | None, bool], ...] = (
                (whole, None, False),
                (
                    functools.partial(
                        limiter._windows_and_steering,
                        tuple(p.state.steer),
                        tuple(p.state.steer_rate),
                        target,
                        tolerance,
                        size,
                    ),
                    None,
                    False,
                ),
                (functools.partial(Limiter._borders, limiter, bounds, target), None, False),
                (
                    functools.partial(closest_from_search_wheels, *search, target, tolerance),
                    None,
                    False,
                ),
                (functools.partial(limiter._steering, chosen, bounds, None), None, False),
                (whole, answer, False),
                (whole, answer, True),
            )
            for name, (call, patched, skip) in zip(names, calls[: len(names)], strict=True):
                look_up(patched, skip)
                samples[name].append(bench_limiter.time_call(call, args.repeat))
    finally:
        look_up(None)
        gc.enable()
    figures = {name: statistics.median(values) / 1e3 for name, values in samples.items()}
    for name in names:
        print(f"  {name:<40} {figures[name]:7.2f} us")
    if patchable:
        inside = figures["whole tick"] - figures["whole tick, answer looked up"]
        normals = figures["whole tick, answer looked up"] - figures[names[-1]]
        print(f"  {'=> search inside a tick':<40} {inside:7.2f} us")
        print(f"  {'=> normals inside a tick':<40} {normals:7.2f} us")
    else:
        print(
            "  (the search and normals inside a tick: compiled code cannot be patched;"
            " run with WMR_LIMIT_PURE_PYTHON=1 for them)"
        )
    circles = len(search[1]) if prepared else 0
    print(
        f"border circles per tick: {circles}; with the foot nearer than the answer (the search"
        f" must look at them): {statistics.mean(nearer_circles):.2f} on average"
    )
    return 0


if __name__ == "__main__":
    main(sys.argv[1:])
    sys.exit(0)
