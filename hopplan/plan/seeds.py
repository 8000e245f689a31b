"""Where the solver starts: seeds from the release map, and the answer for a target out of reach.

`seeds` screens a target on the release map (`release_map.pairs`): the (start, release)
pairs whose launch direction meets the target's and whose fastest toss is fast enough,
ranked by the collocation objective's preferences; each becomes an initial guess made
from Ruckig. Where none is, the map names the closest reachable launch; where no solve
meets a target the map let through, `no_plan` finds the edge of the reach by bisection.
"""

from __future__ import annotations

import math

import numpy as np

from hopplan.commands import make_command
from hopplan.errors import UnreachableError
from hopplan.limits import (
    BRAKE,
    COMMAND_VELOCITY,
    DIRECTION,
    NO_LOAD_SPEED,
    RUN_UP,
    TORQUE_SPEED,
    braking_room,
    rate_within,
    torque_use,
)
from hopplan.model import HopModel
from hopplan.plan import release_map as rmap
from hopplan.plan.collocation import W_SPIN, CollocationError, Guess, Solution, toss_problem
from hopplan.plan.target import Target, direction_deg
from hopplan.problem import Problem

SCREEN_DIRECTION_RAD = math.radians(10.0)  # widest direction step between grid neighbours
SCREEN_MARGIN = 0.02  # a target this close (fraction of speed) to the grid's reach is tried
SEED_SPREAD_RAD = math.radians(5.0)  # seeds closer than this in start and release are one seed
EDGE_BISECTIONS = 8  # solves that locate the edge of the reach when no plan meets a target
GUESS_STRETCH = 1.5  # the planned tosses run 1.2-2 times Ruckig's time-optimal one
SEEDS_TRIED = 3  # starting points the solver gets before a target counts as unreachable


def guess_from_ruckig(model: HopModel, start_rad: float, release_rad: float, rate_rad_s: float) -> Guess:
    """An initial guess from Ruckig: the time-optimal toss, stretched by GUESS_STRETCH."""
    problem = model.problem
    maps, nodes = model.toss_maps, problem.defaults.plan.nodes
    quick = make_command(problem, start_rad, release_rad, rate_rad_s)
    toss = make_command(problem, start_rad, release_rad, rate_rad_s,
                        toss_time_s=GUESS_STRETCH * quick.toss.duration).toss
    t = np.linspace(0.0, toss.duration, nodes + 1)
    q, qd, qdd = np.array([[x[0] for x in toss.at_time(ti)] for ti in t]).T
    tau = np.asarray(maps.inverse.map(nodes + 1)(q, qd, qdd)).ravel()
    return Guess(q, qd, tau, toss.duration)


def seeds(model: HopModel, target: Target,
          start_rad: float | None) -> tuple[list[tuple[float, Guess]], UnreachableError | None]:
    """Up to SEEDS_TRIED (sign, guess) starting points from the release map, best first,
    and, for a target just past the map's reach, the error to raise if no solve meets it.

    Raises UnreachableError when the map shows the target out of reach, with the closest
    reachable launch velocity and the limit that binds there.
    """
    rm = rmap.release_map(model)
    pairs = rmap.pairs(model, start_rad)
    ok, rate, miss = _meeting(pairs, target)
    beyond = None
    if not ok.any():
        k, point, in_direction = _closest(pairs, target, miss)
        beyond = _unreachable(model, target, start_rad, rm, pairs, k, point, in_direction)
        if np.hypot(*(point - target.velocity)) > SCREEN_MARGIN * target.speed_m_s:
            raise beyond
        ok[k] = True  # at the edge of the map's reach: let the exact problem decide
        rate = np.minimum(rate, pairs.max_rate)
    return _ranked(model, rm, pairs, start_rad, np.flatnonzero(ok), rate, np.abs(miss)), beyond


def _meeting(pairs: rmap.Pairs, target: Target) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Which pairs meet the target (mask), the q4 rate each needs for its speed [rad/s], and each
    pair's signed direction miss [rad].

    The target direction is met exactly between two neighbouring release angles where the
    miss changes sign (the map is continuous in q4); of the two, the closer one is kept if
    its fastest toss reaches the speed.
    """
    turn = np.arctan2(pairs.unit[:, 1], pairs.unit[:, 0]) - target.direction_rad
    miss = np.remainder(turn + math.pi, math.tau) - math.pi
    gain = pairs.max_speed / np.maximum(pairs.max_rate, 1e-300)  # launch speed per q4 rate
    rate = target.speed_m_s / np.maximum(gain, 1e-300)
    j = crossings(pairs, miss)
    ok = np.zeros(len(miss), bool)
    ok[j] = rate[j] <= pairs.max_rate[j]
    return ok, rate, miss


def crossings(pairs: rmap.Pairs, miss: np.ndarray) -> np.ndarray:
    """The pairs that meet the target direction (indices): `crossing_mask` of a (m,) miss."""
    return np.flatnonzero(crossing_mask(pairs, miss))


def crossing_mask(pairs: rmap.Pairs, miss: np.ndarray) -> np.ndarray:
    """Mask (..., m) of the pairs that meet each target direction, from the signed direction misses
    [rad] (..., m): of two neighbouring release angles between which the miss changes sign, the one
    with the smaller miss."""
    a, b = miss[..., :-1], miss[..., 1:]
    adjacent = (pairs.start[1:] == pairs.start[:-1]) & (pairs.release[1:] == pairs.release[:-1] + 1)
    neighbours = adjacent & (np.sign(b) != np.sign(a)) & (np.abs(a) + np.abs(b) < SCREEN_DIRECTION_RAD)
    first = neighbours & (np.abs(a) <= np.abs(b))
    mask = np.zeros(miss.shape, bool)
    mask[..., :-1] |= first
    mask[..., 1:] |= neighbours & ~first
    return mask


def _closest(pairs: rmap.Pairs, target: Target, miss: np.ndarray) -> tuple[int, np.ndarray, bool]:
    """The closest reachable launch to a target out of reach, its pair, and whether it is in the
    target's direction: the fastest launch in that direction where some pair meets it, else the
    launch in the nearest reachable direction (at the target speed, or as fast as it goes)."""
    meets = crossings(pairs, miss)
    if meets.size == 0:
        k = int(np.argmin(np.abs(miss)))
        return k, min(target.speed_m_s, float(pairs.max_speed[k])) * pairs.unit[k], False
    k = int(meets[np.argmax(pairs.max_speed[meets])])
    return k, pairs.max_speed[k] * pairs.unit[k], True


def _ranked(model: HopModel, rm: rmap.ReleaseMap, pairs: rmap.Pairs, start_rad: float | None,
            idx: np.ndarray, rate: np.ndarray, angle: np.ndarray) -> list[tuple[float, Guess]]:
    """The seeds of pairs `idx`, best first: the collocation objective's first preference (least
    spin), away from the reach's edge (the mesh's jerk and acceleration limits are a little
    stricter than the map's), then direction fit (`angle`, the unsigned miss [rad]); at least
    SEED_SPREAD_RAD apart, so that a failed one is not retried."""
    spin = rm.spin[pairs.release[idx]] * rate[idx]
    edge = (rate[idx] / pairs.max_rate[idx]) ** 8
    score = W_SPIN * spin**2 + edge + (angle[idx] / SCREEN_DIRECTION_RAD) ** 2 * 1e-3
    ranked: list[tuple[float, Guess]] = []
    tried: list[tuple[float, float, float]] = []
    for j in idx[np.argsort(score, kind="stable")]:
        q_s = rm.q[pairs.start[j]] if start_rad is None else start_rad
        q_r = rm.q[pairs.release[j]]
        sign = 1.0 if q_r > q_s else -1.0
        if any(sign == s and abs(q_r - r) < SEED_SPREAD_RAD and abs(q_s - a) < SEED_SPREAD_RAD
               for s, r, a in tried):
            continue
        tried.append((sign, q_r, q_s))
        ranked.append((sign, guess_from_ruckig(model, q_s, q_r, sign * min(rate[j], 0.999 * pairs.max_rate[j]))))
        if len(ranked) == SEEDS_TRIED:
            break
    return ranked


def _unreachable(model: HopModel, target: Target, start_rad: float | None, rm: rmap.ReleaseMap,
                 pairs: rmap.Pairs, k: int, point: np.ndarray, in_direction: bool) -> UnreachableError:
    """The map's verdict: the closest reachable launch (pair k, `point`) and what binds there (the
    pair's speed limit where it is in the target's direction, else the joint limits)."""
    q_s = rm.q[pairs.start[k]] if start_rad is None else start_rad
    q_r = rm.q[pairs.release[k]]
    speed = float(np.hypot(*point))
    binding = str(pairs.binding[k]) if in_direction else DIRECTION
    rate = math.copysign(speed / max(pairs.max_speed[k] / pairs.max_rate[k], 1e-300), q_r - q_s)
    start = "with the start angle free"
    if start_rad is not None:
        start = f"from start angle {math.degrees(q_s):.2f} deg"
    return UnreachableError(
        f"target {target.speed_m_s:.4g} m/s toward {math.degrees(target.direction_rad):.2f} deg is not "
        f"reachable {start} ({model.label}): the closest reachable launch is {speed:.4g} m/s toward "
        f"{direction_deg(point):.2f} deg (start {math.degrees(q_s):.2f} deg, release "
        f"{math.degrees(q_r):.2f} deg, rate {math.degrees(rate):.2f} deg/s); binding limit: {binding}"
    )


def no_plan(model: HopModel, target: Target, start_rad: float | None,
            tried: list[tuple[float, Guess]]) -> UnreachableError:
    """No solve from the seeds `tried` met the target: the fastest launch the solver reaches
    in its direction (bisection on the speed, from the first seed), as the error to raise."""
    tp = toss_problem(model, start_rad is None)
    lo, hi, found = 0.0, 1.0, None
    for _ in range(EDGE_BISECTIONS):
        mid = 0.5 * (lo + hi)
        for sign, guess in tried[:1] if found is None else [(found.sign, found.guess())]:
            try:
                found, lo = tp.solve(mid * target.velocity, sign, guess, start_rad), mid
            except CollocationError:
                hi = mid
    start = "" if start_rad is None else f" from start angle {math.degrees(start_rad):.2f} deg"
    head = (f"target {target.speed_m_s:.4g} m/s toward {math.degrees(target.direction_rad):.2f} deg is not "
            f"reachable{start} ({model.label})")
    if found is None:
        return UnreachableError(f"{head}: no toss within the limits reaches that direction; "
                                f"binding limit: {DIRECTION}")
    return UnreachableError(
        f"{head}: the closest reachable launch is {lo * target.speed_m_s:.4g} m/s toward "
        f"{math.degrees(target.direction_rad):.2f} deg (start {math.degrees(found.start_rad):.2f} deg, "
        f"release {math.degrees(found.release_rad):.2f} deg, rate "
        f"{math.degrees(found.release_rate_rad_s):.2f} deg/s); binding limit: {_binding(model.problem, found)}"
    )


def _binding(problem: Problem, sol: Solution) -> str:
    """The limit a solved toss comes closest to, as a fraction of each limit."""
    c, s, q4 = problem.command, problem.servo, problem.joints.q4
    rate = abs(sol.release_rate_rad_s)
    room = braking_room(sol.release_rad, sol.sign, q4.lower, q4.upper)
    used = {
        COMMAND_VELOCITY: np.max(np.abs(sol.q4dot)) / c.max_velocity_rad_s,
        NO_LOAD_SPEED: np.max(np.abs(sol.q4dot)) / s.no_load_speed_rad_s,
        RUN_UP: np.max(np.abs(sol.q4ddot)) / c.max_acceleration_rad_s2,
        BRAKE: rate / max(rate_within(room, c.max_acceleration_rad_s2, c.max_jerk_rad_s3), 1e-12),
        TORQUE_SPEED: torque_use(s, sol.q4dot, sol.tau),
    }
    return max(used, key=used.get)
