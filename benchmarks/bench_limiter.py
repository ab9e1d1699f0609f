"""Time the limiter per tick on recorded closed-loop problems, and check it against SLSQP.

Run:  python benchmarks/bench_limiter.py [--problems N] [--repeat R] [--seed S] ...

1. Record problems: a deterministic (seeded) desired path resembling the paper's experiment
   (Fig. 9: straight lines, arcs of changing curvature, an S-curve, a sideways stretch, a turn
   on the spot; |v| up to about 1 m/s, 20 Hz) is fed through the limiter in a closed loop with
   an ideal servo (next steer = steer_set, steer_rate = (new - old) / T, drive = drive_set).
   Every tick's (desired, state, previous output) is one problem.
2. Time ``limit_command`` on every problem (median of ``--repeat`` single calls each), and
   report median and p99 over problems, feasible and infeasible ticks separately.
3. Solve the infeasible problems again with scipy's SLSQP: minimise ``1 - (u . u*)^2`` (the
   angle between homogeneous ICRs, monotonically) over unit ``u`` subject to every wheel's
   window, ``-g_lo(u) g_hi(u) >= 0`` with ``g(beta) = n(beta) . u`` (see wmr_limit.region),
   analytic gradients.  Two protocols give the time baseline, neither knowing the answer:
   one solve from u*, and restarts until feasible (u*, then u* plus growing noise, at most
   ``--restarts`` solves, their times summed).  Two more starts at the limiter's answer
   plus noise check that no nearby local minimum is closer; their times are reported but
   are no baseline.  Report the time ratios and every problem where SLSQP found a feasible
   point closer than the limiter's (beyond ``--closer-tol`` rad) or none at all.  The
   ratios twice: of the medians (the limiter's from step 2, minutes before), and the median
   of per-problem ratios, the limiter timed again on each problem right after its SLSQP
   solve from u*: this machine's speed moves by 1.6x from minute to minute, which the first
   carries whole and the second cancels.

This is a report, not a test: it always exits 0 and prints PASS/MISS per target.
"""

from __future__ import annotations

import argparse
import functools
import gc
import json
import math
import os
import platform
import random
import statistics
import subprocess
import sys
import time
import warnings
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

import wmr_limit
from wmr_limit import Limiter, StepResult, Twist, WheelState, limit_command, paper_robot
from wmr_limit.region import WheelConstraint, admits_all

# Issue 14's targets (issue 2's were 5 us, 30 us and 30x).
TARGET_FEASIBLE_US = 1.5
TARGET_INFEASIBLE_US = 5.0
TARGET_RATIO = 90.0


# -- the desired path ------------------------------------------------------------------------


def desired_path(rng: random.Random, period: float) -> Iterator[Twist]:
    """One lap of a pilot's commands (robot frame), segment parameters drawn from ``rng``.

    Speeds ramp at about 1 m/s^2 (the pilot is smooth in speed); curvature changes are
    ramps (spline-like arcs) except at the S-curve's switch, which jumps as in Fig. 7.
    """
    v = rng.uniform(0.7, 1.0)  # cruise speed, m/s
    accel = 1.0  # m/s^2

    def ticks(seconds: float) -> range:
        return range(max(1, round(seconds / period)))

    def ramp(a: float, b: float, seconds: float) -> Iterator[float]:
        n = len(ticks(seconds))
        for k in range(n):
            yield a + (b - a) * (k + 1) / n

    yield from [Twist(0.0, 0.0, 0.0)] * 4  # standing
    for s in ramp(0.0, v, v / accel):  # straight, accelerating
        yield Twist(s, 0.0, 0.0)
    for _ in ticks(rng.uniform(1.0, 2.0)):
        yield Twist(v, 0.0, 0.0)
    # Arcs of changing curvature (polar-spline-like): 0 -> k1 -> k2 -> 0.
    k1 = rng.choice((-1, 1)) * rng.uniform(0.3, 1.0)  # 1/m
    k2 = -k1 * rng.uniform(0.5, 2.0) if rng.random() < 0.3 else k1 * rng.uniform(1.5, 3.0)
    for k in ramp(0.0, k1, rng.uniform(0.8, 1.5)):
        yield Twist(v, 0.0, v * k)
    for _ in ticks(rng.uniform(0.5, 1.5)):
        yield Twist(v, 0.0, v * k1)
    for k in ramp(k1, k2, rng.uniform(0.8, 1.5)):
        yield Twist(v, 0.0, v * k)
    for k in ramp(k2, 0.0, rng.uniform(0.5, 1.0)):
        yield Twist(v, 0.0, v * k)
    for _ in ticks(rng.uniform(0.5, 1.0)):
        yield Twist(v, 0.0, 0.0)
    # S-curve: the ICR jumps from one side to the other (Fig. 7).
    radius = rng.uniform(0.4, 3.0)  # m
    side = rng.choice((-1.0, 1.0))
    for _ in ticks(rng.uniform(1.0, 2.0)):
        yield Twist(v, 0.0, side * v / radius)
    for _ in ticks(rng.uniform(1.0, 2.0)):
        yield Twist(v, 0.0, -side * v / radius)
    for _ in ticks(rng.uniform(0.5, 1.0)):
        yield Twist(v, 0.0, 0.0)
    for s in ramp(v, 0.0, v / accel):  # stop
        yield Twist(s, 0.0, 0.0)
    # Sideways, then diagonal (the wheels must turn by 90 degrees first).
    w = rng.uniform(0.4, 0.8)
    for s in ramp(0.0, w, w / accel):
        yield Twist(0.0, side * s, 0.0)
    for _ in ticks(rng.uniform(1.5, 2.5)):
        yield Twist(0.0, side * w, 0.0)
    for _ in ticks(rng.uniform(1.0, 2.0)):
        yield Twist(0.7 * w, side * 0.7 * w, 0.0)
    for s in ramp(w, 0.0, w / accel):
        yield Twist(0.7 * s, side * 0.7 * s, 0.0)
    # Turn on the spot, both ways.
    spin = rng.uniform(0.6, 1.5)  # rad/s
    for _ in ticks(rng.uniform(1.5, 2.5)):
        yield Twist(0.0, 0.0, spin)
    for _ in ticks(rng.uniform(1.0, 2.0)):
        yield Twist(0.0, 0.0, -spin)
    # Off again, straight, with a gentle arc.
    for s in ramp(0.0, v, v / accel):
        yield Twist(s, 0.0, 0.0)
    for k in ramp(0.0, -k1, rng.uniform(1.0, 2.0)):
        yield Twist(v, 0.0, v * k)
    for s in ramp(v, 0.0, v / accel):
        yield Twist(s, 0.0, -v * k1 * s / v)


@dataclass(frozen=True)
class Problem:
    desired: Twist
    state: WheelState
    previous: Twist | None
    result: StepResult


def record_problems(limiter: Limiter, count: int, seed: int) -> list[Problem]:
    """Closed loop with an ideal servo over laps of :func:`desired_path` until ``count``."""
    robot = limiter.robot
    period = robot.period
    rng = random.Random(seed)
    problems: list[Problem] = []
    state = WheelState.at_rest(len(robot.wheels))
    previous: Twist | None = None
    while len(problems) < count:
        for desired in desired_path(rng, period):
            result = limit_command(limiter, desired, state, previous=previous)
            problems.append(Problem(desired, state, previous, result))
            rates = tuple(
                (new - old) / period for new, old in zip(result.steer_set, state.steer, strict=True)
            )
            state = WheelState(result.steer_set, rates, result.drive_set)
            previous = result.command
            if len(problems) >= count:
                break
    return problems


# -- timing ----------------------------------------------------------------------------------


def time_call(call: Callable[[], object], repeat: int) -> float:
    """Median of ``repeat`` single timed calls, ns."""
    clock = time.perf_counter_ns
    samples = []
    for _ in range(repeat):
        start = clock()
        call()
        samples.append(clock() - start)
    return statistics.median(samples)


def percentile(values: Sequence[float], q: float) -> float:
    return float(np.percentile(np.asarray(values, dtype=np.float64), q))


def timer_overhead(repeat: int = 10_001) -> float:
    clock = time.perf_counter_ns
    samples = []
    for _ in range(repeat):
        start = clock()
        samples.append(clock() - start)
    return statistics.median(samples)


# -- SLSQP -----------------------------------------------------------------------------------


def slsqp_closest(
    constraints: Sequence[WheelConstraint],
    target: Sequence[float],
    start: Sequence[float],
    *,
    maxiter: int,
) -> tuple[np.ndarray, Any]:
    """SLSQP on the sphere: the unit u nearest ``target`` that every window admits."""
    from scipy.optimize import minimize

    bound = [c for c in constraints if not c.free]
    n_lo = np.array([(-c.sin_lo, c.cos_lo, c.cos_lo * c.dx + c.sin_lo * c.dy) for c in bound])
    n_hi = np.array([(-c.sin_hi, c.cos_hi, c.cos_hi * c.dx + c.sin_hi * c.dy) for c in bound])
    star = np.asarray(target, dtype=np.float64)

    def objective(u: np.ndarray) -> float:
        d = float(u @ star)
        return 1.0 - d * d

    def objective_grad(u: np.ndarray) -> np.ndarray:
        return -2.0 * float(u @ star) * star

    def windows(u: np.ndarray) -> np.ndarray:
        return np.asarray(-(n_lo @ u) * (n_hi @ u), dtype=np.float64)

    def windows_jac(u: np.ndarray) -> np.ndarray:
        jac = -((n_hi @ u)[:, None] * n_lo + (n_lo @ u)[:, None] * n_hi)
        return np.asarray(jac, dtype=np.float64)

    cons = [
        {"type": "eq", "fun": lambda u: np.array([u @ u - 1.0]), "jac": lambda u: 2.0 * u[None]},
    ]
    if bound:
        cons.append({"type": "ineq", "fun": windows, "jac": windows_jac})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = minimize(
            objective,
            np.asarray(start, dtype=np.float64),
            jac=objective_grad,
            constraints=cons,
            method="SLSQP",
            options={"ftol": 1e-14, "maxiter": maxiter},
        )
    u = np.asarray(res.x, dtype=np.float64)
    norm = float(np.linalg.norm(u))
    return (u / norm if norm > 0 else u), res


def angle(a: Sequence[float], b: Sequence[float]) -> float:
    dot = abs(a[0] * b[0] + a[1] * b[1] + a[2] * b[2])
    return math.acos(min(1.0, dot))


def perturbed(u: Sequence[float], scale: float, rng: random.Random) -> tuple[float, ...]:
    v = [c + rng.gauss(0.0, scale) for c in u]
    n = math.sqrt(sum(c * c for c in v))
    return tuple(c / n for c in v)


# -- main ------------------------------------------------------------------------------------


def summary(name: str, values_ns: Sequence[float]) -> str:
    if not values_ns:
        return f"  {name:<22} n=0"
    med = statistics.median(values_ns) / 1e3
    p99 = percentile(values_ns, 99) / 1e3
    return (
        f"  {name:<22} n={len(values_ns):<6} median {med:8.2f} us   p99 {p99:8.2f} us"
        f"   max {max(values_ns) / 1e3:8.2f} us"
    )


def verdict(ok: bool) -> str:
    return "PASS" if ok else "MISS"


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--problems", type=int, default=4000, help="recorded ticks (4000)")
    parser.add_argument("--repeat", type=int, default=15, help="timed calls per tick (15)")
    parser.add_argument("--seed", type=int, default=2026, help="path generator seed")
    parser.add_argument(
        "--slsqp-repeat", type=int, default=3, help="timed SLSQP solves per problem (3)"
    )
    parser.add_argument(
        "--slsqp-problems",
        type=int,
        default=0,
        help="check at most this many infeasible problems with SLSQP (0: all)",
    )
    parser.add_argument("--slsqp-maxiter", type=int, default=200)
    parser.add_argument(
        "--closer-tol", type=float, default=1e-7, help="rad; SLSQP closer by more is reported"
    )
    parser.add_argument(
        "--restarts",
        type=int,
        default=6,
        help="most SLSQP solves per problem in the restart-until-feasible protocol (6)",
    )
    parser.add_argument("--no-slsqp", action="store_true", help="skip the SLSQP comparison")
    parser.add_argument(
        "--no-pure",
        action="store_true",
        help="do not time the pure-Python kernel beside the compiled one",
    )
    parser.add_argument("--json", action="store_true", help=argparse.SUPPRESS)  # the child
    parser.add_argument(
        "--least-violating",
        type=int,
        default=0,
        metavar="N",
        help="also time N random disagreeing wheel states (the least-violating case; 0: skip)",
    )
    args = parser.parse_args(argv)

    if args.json:  # the pure-Python child of a compiled run: the two medians only
        return print_medians_json(args)
    print("wmr-limit limiter benchmark")
    print(
        f"machine: processor={platform.processor() or platform.machine()!r}"
        f" cpu_count={os.cpu_count()} python={platform.python_implementation()}"
        f" {platform.python_version()} ({platform.platform()})"
        f"; load average {os.getloadavg()[0]:.1f}"
    )
    print(f"kernel: {wmr_limit.kernel_status().describe()}")
    robot = paper_robot()
    limiter = Limiter(robot)
    print(
        f"robot: {robot.name}, {len(robot.wheels)} wheels, T={robot.period} s;"
        f" seed={args.seed} problems={args.problems} repeat={args.repeat}"
    )

    problems = record_problems(limiter, args.problems, args.seed)
    cases: dict[str, int] = {}
    for p in problems:
        cases[p.result.case] = cases.get(p.result.case, 0) + 1
    print("recorded cases: " + ", ".join(f"{k}={v}" for k, v in sorted(cases.items())))

    # Replaying must reproduce the recorded answers (deterministic, stateless form).
    mismatches = sum(
        limit_command(limiter, p.desired, p.state, previous=p.previous) != p.result
        for p in problems
    )
    if mismatches:
        print(f"WARNING: {mismatches} problems did not replay identically")

    overhead = timer_overhead()
    tick_ns = time_problems(limiter, problems, args.repeat)  # id(problem) -> ns, for SLSQP
    by_case: dict[str, list[float]] = {}
    for p in problems:
        by_case.setdefault(p.result.case, []).append(tick_ns[id(p)])
    feasible_ns = by_case.get("feasible", [])
    infeasible_ns = [t for c in ("edge", "vertex", "least_violating") for t in by_case.get(c, [])]
    print(f"\nper tick, limit_command (timer overhead {overhead:.0f} ns, not subtracted):")
    print(summary("feasible", feasible_ns))
    print(summary("infeasible (all)", infeasible_ns))
    for case in ("edge", "vertex", "least_violating", "scaled", "standstill"):
        if case in by_case:
            print(summary(case, by_case[case]))
    med_feasible = statistics.median(feasible_ns) / 1e3 if feasible_ns else math.nan
    med_infeasible = statistics.median(infeasible_ns) / 1e3 if infeasible_ns else math.nan

    if args.least_violating > 0:
        time_least_violating(limiter, args.least_violating, args.seed, args.repeat)
    if wmr_limit.kernel_status().compiled and not args.no_pure:
        pure = pure_python_medians(args)
        print(
            f"\npure-Python kernel, same problems, this run (WMR_LIMIT_PURE_PYTHON=1):"
            f"\n  feasible median {pure['feasible']:8.2f} us"
            f" (compiled {pure['feasible'] / med_feasible:.2f}x faster)"
            f"\n  infeasible median {pure['infeasible']:6.2f} us"
            f" (compiled {pure['infeasible'] / med_infeasible:.2f}x faster)"
        )

    ratios: dict[str, float] = {}
    if not args.no_slsqp:
        ratios = compare_slsqp(limiter, problems, tick_ns, args)

    print("\ntargets:")
    print(
        f"  {'feasible tick median':<31}{med_feasible:8.2f} us <= {TARGET_FEASIBLE_US:g} us"
        f"   {verdict(med_feasible <= TARGET_FEASIBLE_US)}"
    )
    print(
        f"  {'infeasible tick median':<31}{med_infeasible:8.2f} us <= {TARGET_INFEASIBLE_US:g} us"
        f"   {verdict(med_infeasible <= TARGET_INFEASIBLE_US)}"
    )
    for name, ratio in ratios.items():
        how = (
            "(the median of per-problem ratios)"
            if name.endswith("paired")
            else "(medians, timed minutes apart)"
        )
        name = name.removesuffix(", paired")
        print(
            f"  {name + ' / limiter':<33}{ratio:6.1f} x  >= {TARGET_RATIO:g} x"
            f"   {verdict(ratio >= TARGET_RATIO)}   {how}"
        )
    return 0


def time_problems(limiter: Limiter, problems: Sequence[Problem], repeat: int) -> dict[int, float]:
    """ns per problem (by id): the median of ``repeat`` calls, after 3 warm-up passes, with
    the garbage collector off."""
    calls = [
        (p, functools.partial(limit_command, limiter, p.desired, p.state, previous=p.previous))
        for p in problems
    ]
    for _ in range(3):
        for _p, call in calls:
            call()
    tick_ns: dict[int, float] = {}
    gc_was_enabled = gc.isenabled()
    gc.disable()
    try:
        for p, call in calls:
            tick_ns[id(p)] = time_call(call, repeat)
    finally:
        if gc_was_enabled:
            gc.enable()
    return tick_ns


def tick_medians(limiter: Limiter, problems: Sequence[Problem], repeat: int) -> dict[str, float]:
    """Median us of the feasible and of the infeasible problems."""
    tick_ns = time_problems(limiter, problems, repeat)
    infeasible = ("edge", "vertex", "least_violating")
    return {
        "feasible": statistics.median(
            tick_ns[id(p)] for p in problems if p.result.case == "feasible"
        )
        / 1e3,
        "infeasible": statistics.median(
            tick_ns[id(p)] for p in problems if p.result.case in infeasible
        )
        / 1e3,
    }


def print_medians_json(args: argparse.Namespace) -> int:
    limiter = Limiter(paper_robot())
    problems = record_problems(limiter, args.problems, args.seed)
    print(json.dumps(tick_medians(limiter, problems, args.repeat)))
    return 0


def pure_python_medians(args: argparse.Namespace) -> dict[str, float]:
    """The same problems timed by a child process on the pure-Python kernel."""
    env = dict(os.environ, WMR_LIMIT_PURE_PYTHON="1")
    command = [sys.executable, __file__, "--json", "--problems", str(args.problems)]
    command += ["--seed", str(args.seed), "--repeat", str(args.repeat)]
    done = subprocess.run(command, env=env, capture_output=True, text=True, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])  # type: ignore[no-any-return]


def time_least_violating(limiter: Limiter, count: int, seed: int, repeat: int) -> None:
    """Random wheel angles at rest (the wheels disagree) and random commands, kept when the
    limiter answers ``least_violating``: not reached in the closed loop, timed apart."""
    rng = random.Random(seed + 2)
    wheels = len(limiter.robot.wheels)
    calls = []
    while len(calls) < count:
        state = WheelState.at_rest(wheels, [rng.uniform(-3.0, 3.0) for _ in range(wheels)])
        desired = Twist(rng.uniform(-1.0, 1.0), rng.uniform(-1.0, 1.0), rng.uniform(-2.0, 2.0))
        if limit_command(limiter, desired, state).case == "least_violating":
            calls.append(functools.partial(limit_command, limiter, desired, state))
    samples = [time_call(call, max(1, repeat // 5)) for call in calls]
    print(summary("least_violating", samples))


def compare_slsqp(
    limiter: Limiter,
    problems: Sequence[Problem],
    tick_ns: dict[int, float],
    args: argparse.Namespace,
) -> dict[str, float]:
    """SLSQP on the infeasible problems: closer points, failures, and the time ratios of the
    two baselines that do not know the answer (one solve from u*, restarts until feasible)."""
    rng = random.Random(args.seed + 1)
    restart_rng = random.Random(args.seed + 3)
    tolerance = limiter.options.tolerance
    chosen = [p for p in problems if p.result.case in ("edge", "vertex", "least_violating")]
    if args.slsqp_problems > 0:
        chosen = chosen[: args.slsqp_problems]
    start_names = ("u*", "u+1e-3", "u+3e-2")
    single_ns: list[float] = []  # one SLSQP run from the desired ICR
    # The limiter on the same problem, timed right after that run: this machine moves
    # between speeds minutes apart (1.6x), which a ratio of two medians taken minutes apart
    # carries whole (62x and 165x in two runs on one sitting); a pair taken together not.
    paired: list[float] = []  # single_ns[i] / the limiter's time beside it
    multi_ns: list[float] = []  # all three starts
    restart_ns: list[float] = []  # from u*, then u* + growing noise, until feasible
    restart_solves: list[int] = []
    restart_unsolved = 0
    closer: list[tuple[Problem, float, tuple[float, ...]]] = []
    failed: list[Problem] = []
    start_failures = dict.fromkeys(start_names, 0)
    single_worse = 0  # the run from u* ended feasible but farther than the limiter's answer
    empty_agree = 0
    for p in chosen:
        constraints = limiter.constraints(p.state)
        target = p.result.desired_icr
        mine = p.result.chosen_icr
        assert target is not None and mine is not None
        starts = (tuple(target), perturbed(mine, 1e-3, rng), perturbed(mine, 3e-2, rng))
        best: tuple[float, tuple[float, ...]] | None = None
        total = 0.0
        single_feasible = False
        for name, start in zip(start_names, starts, strict=True):
            elapsed, point, feasible = timed_solve(constraints, target, start, args, tolerance)
            total += elapsed
            if name == "u*":
                single_ns.append(elapsed)
                single_feasible = feasible
                paired.append(elapsed / limiter_ns(limiter, p, args.repeat))
            if not feasible:
                start_failures[name] += 1
                continue
            d = angle(point, target)
            if name == "u*" and d > p.result.distance + args.closer_tol:
                single_worse += 1
            if best is None or d < best[0]:
                best = (d, point)
        multi_ns.append(total)
        if p.result.case == "least_violating":
            restart_ns.append(single_ns[-1])  # an empty region: no start can end feasible
            if best is None:
                empty_agree += 1
            else:
                closer.append((p, best[0], best[1]))
            continue
        elapsed, solves, solved = restarts_until_feasible(
            constraints, target, single_ns[-1], single_feasible, restart_rng, args, tolerance
        )
        restart_ns.append(elapsed)
        restart_solves.append(solves)
        restart_unsolved += not solved
        if best is None:
            failed.append(p)
        elif best[0] < p.result.distance - args.closer_tol:
            closer.append((p, best[0], best[1]))

    print(
        f"\nSLSQP on {len(chosen)} infeasible problems (starts: u*, the limiter's answer"
        " + 1e-3 and + 3e-2 noise; analytic gradients):"
    )
    print(summary("SLSQP, start u*", single_ns))
    print(summary("SLSQP, until feasible", restart_ns))
    print(summary("SLSQP, 3 starts", multi_ns) + "   (2 at the answer: a check, no baseline)")
    print(
        f"  until feasible: {sum(restart_solves)} solves for {len(restart_solves)} problems"
        " with a region,"
        f" at most {max(restart_solves, default=0)}; unsolved after {args.restarts}:"
        f" {restart_unsolved}"
    )
    print(
        "  starts without a feasible result: "
        + ", ".join(f"{name}={count}" for name, count in start_failures.items())
    )
    print(
        f"  start u* feasible but farther than the limiter by > {args.closer_tol:g} rad"
        f" (a worse local minimum): {single_worse}"
    )
    if empty_agree:
        print(f"  empty region, SLSQP found no feasible point either: {empty_agree}")
    print(
        f"  SLSQP closer than the limiter by > {args.closer_tol:g} rad: {len(closer)};"
        f" no start feasible: {len(failed)}"
    )
    for p, theirs, where in closer[:10]:
        print(
            f"    CLOSER: desired={tuple(p.desired)} steer={tuple(p.state.steer)}"
            f" rate={tuple(p.state.steer_rate)} previous={p.previous}"
            f" limiter={p.result.distance!r} rad slsqp={theirs!r} rad at u={where}"
        )
    for p in failed[:5]:
        print(f"    FAILED: desired={tuple(p.desired)} steer={tuple(p.state.steer)}")
    if not single_ns:
        return {}
    mine_ns = statistics.median(tick_ns[id(p)] for p in chosen)  # the same problems
    print(
        f"  SLSQP (start u*) / limiter, problem by problem (timed back to back): median"
        f" {statistics.median(paired):.1f}x, p10 {percentile(paired, 10):.1f}x,"
        f" p90 {percentile(paired, 90):.1f}x"
    )
    return {
        "SLSQP (start u*)": statistics.median(single_ns) / mine_ns,
        "SLSQP (until feasible)": statistics.median(restart_ns) / mine_ns,
        "SLSQP (start u*), paired": statistics.median(paired),
    }


def limiter_ns(limiter: Limiter, problem: Problem, repeat: int) -> float:
    """The limiter's time on ``problem`` now (ns; as :func:`time_problems`: the median of
    ``repeat`` calls after a warm-up call, the garbage collector off)."""
    call = functools.partial(
        limit_command, limiter, problem.desired, problem.state, previous=problem.previous
    )
    call()
    gc_was_enabled = gc.isenabled()
    gc.disable()
    try:
        return time_call(call, repeat)
    finally:
        if gc_was_enabled:
            gc.enable()


def restarts_until_feasible(
    constraints: Sequence[WheelConstraint],
    target: Sequence[float],
    first_ns: float,
    first_feasible: bool,
    rng: random.Random,
    args: argparse.Namespace,
    tolerance: float,
) -> tuple[float, int, bool]:
    """A user's reliable SLSQP: the solve from u* (already timed), then u* plus noise of
    0.1, 0.2, 0.4, ... until a solve ends feasible.  Returns the summed time (ns), the
    number of solves and whether one ended feasible."""
    elapsed, solves, scale = first_ns, 1, 0.1
    feasible = first_feasible
    while not feasible and solves < args.restarts:
        start = perturbed(target, scale, rng)
        ns, _, feasible = timed_solve(constraints, target, start, args, tolerance)
        elapsed += ns
        solves += 1
        scale *= 2.0
    return elapsed, solves, feasible


def timed_solve(
    constraints: Sequence[WheelConstraint],
    target: Sequence[float],
    start: Sequence[float],
    args: argparse.Namespace,
    tolerance: float,
) -> tuple[float, tuple[float, float, float], bool]:
    """One SLSQP solve from ``start``: its time (ns, median of ``--slsqp-repeat`` after a
    warm-up), the point it ends at, and whether every window admits that point."""
    solve = functools.partial(slsqp_closest, constraints, target, start, maxiter=args.slsqp_maxiter)
    solve()  # warm-up
    elapsed = time_call(solve, args.slsqp_repeat)
    u = solve()[0]
    point = (float(u[0]), float(u[1]), float(u[2]))
    feasible = all(math.isfinite(c) for c in point) and admits_all(constraints, point, tolerance)
    return elapsed, point, feasible


if __name__ == "__main__":
    main(sys.argv[1:])
    sys.exit(0)
