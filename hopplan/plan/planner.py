"""Planning a hop: the joint motion and release that give AB1 a target launch velocity.

`plan(problem, target)` screens the target on the release map (reachable? which
start/release to begin from), solves the toss by direct collocation
(`hopplan.plan.collocation`), turns it into the Ruckig command the servo gets
(`commands.make_command`), and flies that command through the problem's servo
model (`simulate.launch`, release at the commanded instant). Where the simulated
launch misses the target by more than the tolerance, the aim is moved by the miss
and the toss planned again, up to MAX_VERIFICATIONS times. A plan is returned
only once it passed; otherwise UnreachableError (exit 3) or VerificationError
(exit 4). `fastest_toss` answers how fast a toss between two angles can be.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field

import numpy as np
from ruckig import Trajectory

from hopplan.commands import JointCommand, make_command
from hopplan.errors import InputError, UnreachableError, VerificationError
from hopplan.limits import (
    BRAKE,
    COMMAND_VELOCITY,
    DIRECTION,
    NO_LOAD_SPEED,
    RUN_UP,
    TORQUE_SPEED,
    braking_room,
    fastest_rate,
    rate_cap,
    rate_within,
    torque_use,
)
from hopplan.model import model_of
from hopplan.plan import release_map as rmap
from hopplan.plan.collocation import W_SPIN, CollocationError, Guess, Solution, toss_problem
from hopplan.problem import Problem
from hopplan.results import Launch, Release
from hopplan.servo import ServoModel, make_servo
from hopplan.simulate import launch
from hopplan.symbolic import cached_toss_maps

TORQUE_SAMPLES = 200  # points along a toss where the torque-speed curve is checked
MAX_VERIFICATIONS = 5  # simulator runs per plan: the first aim and up to 4 corrections
SCREEN_DIRECTION_RAD = math.radians(10.0)  # widest direction step between grid neighbours
SCREEN_MARGIN = 0.02  # a target this close (fraction of speed) to the grid's reach is tried
SEED_SPREAD_RAD = math.radians(5.0)  # seeds closer than this in start and release are one seed
EDGE_BISECTIONS = 8  # solves that locate the edge of the reach when no plan meets a target
GUESS_STRETCH = 1.5  # the planned tosses run 1.2-2 times Ruckig's time-optimal one
TOSS_TIME_MATCH_S = 1e-3  # a command this much longer than the plan gets the plan re-solved
CANDIDATES_TRIED = 3  # starting points the solver gets before a target counts as unreachable


@dataclass(frozen=True)
class FastestToss:
    """The fastest toss from `start` (at rest) to `release` that the servo and command allow."""

    start_rad: float
    release_rad: float
    release_rate_rad_s: float  # signed: toward the release angle
    toss_time_s: float  # Ruckig's time-optimal toss at that rate
    binding: str  # the limit that stops a faster toss
    peak_torque_frac: float  # max over the toss of |torque| / the torque-speed limit there

    def to_json(self) -> dict:
        d = asdict(self)
        d["release_rate_deg_s"] = math.degrees(self.release_rate_rad_s)
        return d


def toss_torque_margin(problem: Problem, toss: Trajectory) -> float:
    """Largest |torque| / torque-speed limit over a toss segment (1 = on the curve).

    The torque is what following the segment exactly takes at zero momentum
    (`TossMaps.inverse`), sampled at TORQUE_SAMPLES points.
    """
    maps = cached_toss_maps(problem)
    t = np.linspace(0.0, toss.duration, TORQUE_SAMPLES)
    pva = np.array([[x[0] for x in toss.at_time(ti)] for ti in t])
    tau = np.asarray(maps.inverse.map(len(t))(pva[:, 0], pva[:, 1], pva[:, 2])).ravel()
    return torque_use(problem.servo, pva[:, 1], tau)


def fastest_toss(problem: Problem, start_rad: float, release_rad: float) -> FastestToss:
    """The fastest toss from `start` at rest to `release`, and which limit stops it.

    The rate is the smallest of: the command's velocity limit, the servo's no-load
    speed, the rate the command's acceleration and jerk limits reach over the run-up,
    and the rate that can still brake to rest inside the q4 joint limits. Where the
    torque to follow that toss leaves the torque-speed curve, the rate is lowered
    (bisection) until Ruckig's time-optimal toss fits; that is a toss the servo can fly,
    not always the fastest one (a gentler profile at the command's own limits could go
    faster), so under TORQUE_SPEED the rate is a lower bound.
    """
    problem.check_q4(start_rad, "start angle")
    problem.check_q4(release_rad, "release angle")
    if math.isclose(start_rad, release_rad, abs_tol=1e-9):
        raise InputError("start and release angle are the same: there is no toss")
    sign = 1.0 if release_rad > start_rad else -1.0
    rate, binding = fastest_rate(problem, start_rad, release_rad)
    rate *= 1.0 - 1e-9
    if rate <= 1e-9:
        raise InputError(
            f"release angle {math.degrees(release_rad):.4g} deg leaves no room to brake "
            f"inside the q4 joint limits"
        )

    def margin(r: float) -> tuple[float, object]:
        cmd = make_command(problem, start_rad, release_rad, sign * r)
        return toss_torque_margin(problem, cmd.toss), cmd

    worst, cmd = margin(rate)
    if worst > 1.0:
        binding, lo, hi = TORQUE_SPEED, 0.0, rate
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            w, c_mid = margin(mid)
            if w <= 1.0:
                lo, worst, cmd = mid, w, c_mid
            else:
                hi = mid
            if hi - lo < 1e-6 * rate:
                break
        if lo == 0.0:
            raise InputError("no toss between these angles stays inside the servo's torque-speed curve")
        rate = lo
    return FastestToss(start_rad, release_rad, sign * rate, cmd.toss.duration, binding, worst)


@dataclass(frozen=True)
class Target:
    """AB1's launch velocity wanted right after release: direction (CCW from table x) and speed."""

    direction_rad: float
    speed_m_s: float

    @classmethod
    def from_degrees(cls, direction_deg: float, speed_m_s: float) -> Target:
        if not math.isfinite(speed_m_s) or speed_m_s <= 0:
            raise InputError(f"--speed {speed_m_s:g} m/s: the launch speed must be above 0")
        if not math.isfinite(direction_deg):
            raise InputError(f"--direction {direction_deg}: not a number of degrees")
        return cls(math.radians(direction_deg), speed_m_s)

    @property
    def velocity(self) -> np.ndarray:
        return self.speed_m_s * np.array([math.cos(self.direction_rad), math.sin(self.direction_rad)])

    def to_json(self) -> dict:
        return {"direction_deg": math.degrees(self.direction_rad), "speed": self.speed_m_s}


def _direction_deg(v: np.ndarray) -> float:
    return math.degrees(math.atan2(v[1], v[0]))


def misses(target: Target, velocity: np.ndarray) -> tuple[float, float]:
    """(speed error as a fraction of the target speed, direction error [deg]) of a launch velocity."""
    speed = float(np.hypot(*velocity))
    turn = math.remainder(math.atan2(velocity[1], velocity[0]) - target.direction_rad, math.tau)
    return (speed - target.speed_m_s) / target.speed_m_s, math.degrees(turn)


@dataclass(frozen=True, eq=False)
class Plan:
    """A verified plan: the collocation solution, its command and the simulated release."""

    problem: Problem
    target: Target
    start_chosen: bool  # True: the planner chose the start angle
    solution: Solution  # the accepted toss, solved for `aim`
    command: JointCommand
    release: Release  # the verification: the command flown through the servo model
    aim: np.ndarray  # the AB1 launch velocity the accepted toss was solved for [m/s]
    servo: ServoModel
    verifications: int
    iterations: int  # IPOPT iterations over all solves of this plan
    timings_s: dict = field(default_factory=dict)  # solve, command, verify, total

    @property
    def errors(self) -> tuple[float, float]:
        """(speed error fraction, direction error [deg]) of the verified launch."""
        return misses(self.target, np.array(self.release.ab1.velocity_m_s))

    @property
    def correction(self) -> np.ndarray:
        """How far the aim had to move from the target for the servo to hit it [m/s]."""
        return self.aim - self.target.velocity

    def to_json(self) -> dict:
        """plan.json: the fixed keys other tools read, then the details."""
        sol, rel, d = self.solution, self.release, self.problem.defaults.plan
        pose = self.problem.initial_pose
        speed_err, dir_err = self.errors
        planned_ab1 = Launch(tuple(sol.v_ab1), sol.spin_ab1_rad_s)
        planned_ab2 = Launch(tuple(sol.v_ab2), sol.spin_ab2_rad_s)
        return {
            "status": "ok",
            "problem": self.problem.name,
            "target": self.target.to_json(),
            "start_angle_deg": math.degrees(self.command.start_rad),
            "start_angle_chosen": self.start_chosen,
            "release_angle_deg": math.degrees(self.command.release_rad),
            "release_rate_deg_s": math.degrees(self.command.release_rate_rad_s),
            "release_time_s": self.command.release_time_s,
            "initial_pose": {"x": pose.x_m, "y": pose.y_m, "theta_deg": pose.theta_deg},
            "planned": _vehicles(planned_ab1, planned_ab2),
            "verified": _vehicles(rel.ab1, rel.ab2),
            "errors": {
                "speed_frac": speed_err,
                "direction_deg": dir_err,
                "speed_tolerance_frac": d.speed_tolerance_frac,
                "direction_tolerance_deg": d.direction_tolerance_deg,
            },
            "aim": {"direction_deg": _direction_deg(self.aim), "speed": float(np.hypot(*self.aim))},
            "servo": self.servo.name,
            "simulated_release": {"time_s": rel.time_s, "angle_deg": math.degrees(rel.angle_rad),
                                  "rate_deg_s": math.degrees(rel.rate_rad_s)},
            "planned_toss": {
                "toss_time_s": sol.toss_time_s,
                "release_angle_deg": math.degrees(sol.release_rad),
                "release_rate_deg_s": math.degrees(sol.release_rate_rad_s),
                "spin_cost": sol.spin_cost,
                "effort_cost": sol.effort_cost,
                "time_cost": sol.time_cost,
            },
            "solver": {
                "method": "direct collocation (trapezoidal), CasADi Opti + IPOPT",
                "mesh_intervals": len(sol.t) - 1,
                "iterations": self.iterations,
                "last_return_status": sol.return_status,
                "verifications": self.verifications,
                "timings_s": self.timings_s,
            },
        }


def _vehicles(ab1: Launch, ab2: Launch) -> dict:
    return {
        "ab1_direction_deg": math.degrees(ab1.direction_rad),
        "ab1_speed": ab1.speed_m_s,
        "ab1_spin_deg_s": math.degrees(ab1.spin_rad_s),
        "ab1_vx": ab1.velocity_m_s[0],
        "ab1_vy": ab1.velocity_m_s[1],
        "ab2_direction_deg": math.degrees(ab2.direction_rad),
        "ab2_speed": ab2.speed_m_s,
        "ab2_spin_deg_s": math.degrees(ab2.spin_rad_s),
    }


def _guess(problem: Problem, start_rad: float, release_rad: float, rate_rad_s: float) -> Guess:
    """An initial guess from Ruckig: the time-optimal toss, stretched by GUESS_STRETCH."""
    maps, nodes = cached_toss_maps(problem), problem.defaults.plan.nodes
    quick = make_command(problem, start_rad, release_rad, rate_rad_s)
    toss = make_command(problem, start_rad, release_rad, rate_rad_s,
                        toss_time_s=GUESS_STRETCH * quick.toss.duration).toss
    t = np.linspace(0.0, toss.duration, nodes + 1)
    q, qd, qdd = np.array([[x[0] for x in toss.at_time(ti)] for ti in t]).T
    tau = np.asarray(maps.inverse.map(nodes + 1)(q, qd, qdd)).ravel()
    return Guess(q, qd, tau, toss.duration)


def _seeds(problem: Problem, target: Target,
           start_rad: float | None) -> tuple[list[tuple[float, Guess]], UnreachableError | None]:
    """Up to CANDIDATES_TRIED (sign, guess) starting points from the release map, best first,
    and, for a target just past the map's reach, the error to raise if no solve meets it.

    Raises UnreachableError when the map shows the target out of reach, with the closest
    reachable launch velocity and the limit that binds there.
    """
    rm = rmap.release_map(problem)
    cands = rmap.cached_candidates(problem, start_rad)
    tv = target.velocity
    # Signed direction miss of every pair; the target direction is met exactly between two
    # neighbouring release angles where it changes sign (the map is continuous in q4).
    turn = np.arctan2(cands.unit[:, 1], cands.unit[:, 0]) - target.direction_rad
    miss = np.remainder(turn + math.pi, math.tau) - math.pi
    gain = cands.max_speed / np.maximum(cands.max_rate, 1e-300)  # launch speed per q4 rate
    rate = target.speed_m_s / np.maximum(gain, 1e-300)
    neighbours = ((cands.start[1:] == cands.start[:-1]) & (cands.release[1:] == cands.release[:-1] + 1)
                  & (np.sign(miss[1:]) != np.sign(miss[:-1]))
                  & (np.abs(miss[1:]) + np.abs(miss[:-1]) < SCREEN_DIRECTION_RAD))
    j = np.flatnonzero(neighbours)
    j = np.where(np.abs(miss[j]) <= np.abs(miss[j + 1]), j, j + 1)
    ok = np.zeros(len(miss), bool)
    ok[j] = rate[j] <= cands.max_rate[j]
    beyond = None
    if not ok.any():
        k, point = rmap.closest(cands, tv)
        beyond = _unreachable(problem, target, start_rad, rm, cands, k, point)
        if np.hypot(*(point - tv)) > SCREEN_MARGIN * target.speed_m_s:
            raise beyond
        ok[k] = True  # at the edge of the map's reach: let the exact problem decide
        rate = np.minimum(rate, cands.max_rate)
    angle = np.abs(miss)
    idx = np.flatnonzero(ok)
    # The collocation objective's first preference (least spin), away from the reach's edge
    # (the mesh's jerk and acceleration limits are a little stricter than the map's), then
    # direction fit; seeds at least SEED_SPREAD_RAD apart so a failed one is not retried.
    spin = rm.spin[cands.release[idx]] * rate[idx]
    edge = (rate[idx] / cands.max_rate[idx]) ** 8
    score = W_SPIN * spin**2 + edge + (angle[idx] / SCREEN_DIRECTION_RAD) ** 2 * 1e-3
    seeds: list[tuple[float, Guess]] = []
    tried: list[tuple[float, float, float]] = []
    for j in idx[np.argsort(score, kind="stable")]:
        q_s = rm.q[cands.start[j]] if start_rad is None else start_rad
        q_r = rm.q[cands.release[j]]
        sign = 1.0 if q_r > q_s else -1.0
        if any(sign == s and abs(q_r - r) < SEED_SPREAD_RAD and abs(q_s - a) < SEED_SPREAD_RAD
               for s, r, a in tried):
            continue
        tried.append((sign, q_r, q_s))
        seeds.append((sign, _guess(problem, q_s, q_r, sign * min(rate[j], 0.999 * cands.max_rate[j]))))
        if len(seeds) == CANDIDATES_TRIED:
            break
    return seeds, beyond


def _unreachable(problem: Problem, target: Target, start_rad: float | None, rm: rmap.ReleaseMap,
                 cands: rmap.Candidates, k: int, point: np.ndarray) -> UnreachableError:
    """The map's verdict: the closest reachable launch (pair k, `point`) and what binds there."""
    q_s = rm.q[cands.start[k]] if start_rad is None else start_rad
    q_r = rm.q[cands.release[k]]
    speed = float(np.hypot(*point))
    speed_limited = float(cands.unit[k] @ target.velocity) > cands.max_speed[k]
    binding = str(cands.binding[k]) if speed_limited else DIRECTION
    rate = math.copysign(speed / max(cands.max_speed[k] / cands.max_rate[k], 1e-300), q_r - q_s)
    start = "with the start angle free"
    if start_rad is not None:
        start = f"from start angle {math.degrees(q_s):.2f} deg"
    return UnreachableError(
        f"target {target.speed_m_s:.4g} m/s toward {math.degrees(target.direction_rad):.2f} deg is not "
        f"reachable {start} ({problem.label}): the closest reachable launch is {speed:.4g} m/s toward "
        f"{_direction_deg(point):.2f} deg (start {math.degrees(q_s):.2f} deg, release "
        f"{math.degrees(q_r):.2f} deg, rate {math.degrees(rate):.2f} deg/s); binding limit: {binding}"
    )


def _command(problem: Problem, sol: Solution, start_rad: float | None) -> JointCommand:
    """The Ruckig command for a solved toss (a fixed start exactly; the rest clipped onto the
    limits, which IPOPT meets to its tolerance)."""
    q4 = problem.joints.q4
    cap, _ = rate_cap(problem)
    start, release = (float(np.clip(a, q4.lower, q4.upper)) for a in (sol.start_rad, sol.release_rad))
    if start_rad is not None:
        start = start_rad
    rate = float(np.clip(sol.release_rate_rad_s, -cap, cap))
    return make_command(problem, start, release, rate, toss_time_s=sol.toss_time_s)


def plan(
    problem: Problem,
    target: Target,
    *,
    start_rad: float | None = None,
    warm: Plan | None = None,
    servo: ServoModel | None = None,
) -> Plan:
    """Plan and verify a toss that launches AB1 at `target`; see the module docstring.

    `start_rad` fixes the start angle (else the planner chooses it). `warm`, a plan for a
    nearby target with the same start mode, seeds the solve and the correction.
    """
    t_total = time.perf_counter()
    if start_rad is not None:
        problem.check_q4(start_rad, "--start-angle")
    servo = servo or make_servo(problem)
    d = problem.defaults.plan
    tp = toss_problem(problem, start_rad is None)
    tv = target.velocity
    timings = {"solve": 0.0, "command": 0.0, "verify": 0.0}
    iterations = 0

    if warm is not None and warm.start_chosen == (start_rad is None):
        aim = tv + warm.correction
        seeds, beyond = [(warm.solution.sign, warm.solution.guess())], None
        # A neighbour that had to take Ruckig's duration: start from that duration.
        toss_time = warm.command.release_time_s if warm.solution.toss_time_fixed else None
    else:
        aim = tv.copy()
        seeds, beyond = _seeds(problem, target, start_rad)
        toss_time = None

    def solve(aim: np.ndarray, sign: float, guess: Guess,
              toss_time_s: float | None) -> tuple[Solution, JointCommand]:
        """Solve (at `toss_time_s` where given) and make the command. Ruckig may only find
        a toss longer than planned (its profiles cannot take every duration); then the toss
        is planned again at the command's duration, so plan and command are one motion."""
        nonlocal iterations
        t0 = time.perf_counter()
        sol = tp.solve(aim, sign, guess, start_rad, toss_time_s=toss_time_s)
        iterations += sol.iterations
        t1 = time.perf_counter()
        cmd = _command(problem, sol, start_rad)
        t2 = time.perf_counter()
        if cmd.release_time_s > sol.toss_time_s + TOSS_TIME_MATCH_S:
            sol = tp.solve(aim, sign, sol.guess(), start_rad, toss_time_s=cmd.release_time_s)
            iterations += sol.iterations
            t3 = time.perf_counter()
            cmd = _command(problem, sol, start_rad)
            t1, t2 = t1 + (t3 - t2), time.perf_counter()
        timings["solve"] += t1 - t0
        timings["command"] += t2 - t1
        return sol, cmd

    found = None
    for sign, guess in seeds:
        try:
            found = solve(aim, sign, guess, toss_time)
        except CollocationError:
            continue
        break
    if found is None:
        if warm is not None:  # the neighbour's seed did not carry over: start afresh
            return plan(problem, target, start_rad=start_rad, servo=servo)
        raise beyond or _no_plan(problem, target, start_rad, seeds)
    sol, cmd = found

    best = None
    for k in range(1, MAX_VERIFICATIONS + 1):
        t0 = time.perf_counter()
        rel = launch(model_of(problem), cmd, servo=servo, release_time_s=cmd.release_time_s)
        timings["verify"] += time.perf_counter() - t0
        v_sim = np.array(rel.ab1.velocity_m_s)
        speed_err, dir_err = misses(target, v_sim)
        score = max(abs(speed_err) / d.speed_tolerance_frac, abs(dir_err) / d.direction_tolerance_deg)
        if best is None or score < best[2]:
            best = (speed_err, dir_err, score)
        if score <= 1.0:
            timings["total"] = time.perf_counter() - t_total
            return Plan(problem, target, start_rad is None, sol, cmd, rel, aim.copy(), servo, k,
                        iterations, timings)
        if k == MAX_VERIFICATIONS:
            break
        aim = aim + (tv - v_sim)  # move the aim by the miss and plan again from this toss
        try:
            sol, cmd = solve(aim, sol.sign, sol.guess(), cmd.release_time_s if sol.toss_time_fixed else None)
        except CollocationError as exc:
            why = f"; the corrected aim cannot be planned ({exc})"
            raise _missed(target, best, k, problem, servo.name, why) from None
    raise _missed(target, best, MAX_VERIFICATIONS, problem, servo.name, "")


def _missed(target: Target, best: tuple[float, float, float], runs: int, problem: Problem,
            servo_name: str, why: str) -> VerificationError:
    d = problem.defaults.plan
    return VerificationError(
        f"the plan for {target.speed_m_s:.4g} m/s toward {math.degrees(target.direction_rad):.2f} deg "
        f"missed in the simulator ({servo_name} servo) after {runs} run(s): best miss "
        f"{100 * best[0]:+.2f} % of speed (tolerance {100 * d.speed_tolerance_frac:g} %) and "
        f"{best[1]:+.2f} deg of direction (tolerance {d.direction_tolerance_deg:g} deg){why}"
    )


def _no_plan(problem: Problem, target: Target, start_rad: float | None,
             seeds: list[tuple[float, Guess]]) -> UnreachableError:
    """No solve met the target: find the fastest launch the solver reaches that way (bisection)."""
    tp = toss_problem(problem, start_rad is None)
    lo, hi, found = 0.0, 1.0, None
    for _ in range(EDGE_BISECTIONS):
        mid = 0.5 * (lo + hi)
        for sign, guess in seeds[:1] if found is None else [(found.sign, found.guess())]:
            try:
                found, lo = tp.solve(mid * target.velocity, sign, guess, start_rad), mid
            except CollocationError:
                hi = mid
    start = "" if start_rad is None else f" from start angle {math.degrees(start_rad):.2f} deg"
    head = (f"target {target.speed_m_s:.4g} m/s toward {math.degrees(target.direction_rad):.2f} deg is not "
            f"reachable{start} ({problem.label})")
    if found is None:
        return UnreachableError(f"{head}: no toss within the limits reaches that direction; "
                                f"binding limit: {DIRECTION}")
    return UnreachableError(
        f"{head}: the closest reachable launch is {lo * target.speed_m_s:.4g} m/s toward "
        f"{math.degrees(target.direction_rad):.2f} deg (start {math.degrees(found.start_rad):.2f} deg, "
        f"release {math.degrees(found.release_rad):.2f} deg, rate "
        f"{math.degrees(found.release_rate_rad_s):.2f} deg/s); binding limit: {_binding(problem, found)}"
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
