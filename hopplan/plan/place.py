"""Plan to a place: AB1's vehicle CoM passes within a tolerance of a table point, optionally by a time.

After separation nothing but `Physics.ambient` (the uniform field of a tilt, the drag) acts on
AB1's CoM, whatever its arm does, so its coast is `scenario.translate` from the simulated
separation (where the CoM is and how fast it moves then, `simulate.launch` with the physics):
a straight line on a level table without drag, a curve with them. The pass is the first local
minimum of the distance to the point along that coast (`closest_pass`); its time is on the
command clock (t = 0: the toss starts).

The coast is linear in the launch velocity, so the launch that puts AB1 on the point at a
given arrival time is explicit (`launch_for`). The arrival is chosen (`_arrival`): with a
given speed, when that speed gets there; else the earliest arrival whose launch is at most
SPEED_SHARE of the fastest toward it on the release map (the shortest coast bends least);
never after --within. `plan_to` then iterates around the velocity planner (`planner.plan`):
plan the launch, fly the accepted command with the physics, and take from the flight where
and when AB1 separates and how far the physics moved its launch off the planned one (the
toss under a tilt); re-aim with those, until the pass is within AIM_SHARE of the tolerance
(room for a servo that is not the model). The plan is accepted on the problem's own servo
when the pass is within the tolerance (and the time); the servo family's passes are reported
with it. Where, from the separation known so far, no launch within reach gets there, the
nearest launch that is (toward the launch needed, else the nearest reachable direction) is
planned and flown instead, and the iteration goes on from its separation; if the best pass is
still out of the tolerance, an UnreachableError (exit 3) says why (the direction is out of
reach, the coast never gets there, the time runs out) with that closest approach. A pass that
does not converge is a VerificationError (exit 4).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hopplan.errors import InputError, UnreachableError, VerificationError
from hopplan.model import HopModel
from hopplan.plan import release_map as rmap
from hopplan.plan.planner import plan
from hopplan.plan.result import Plan
from hopplan.plan.robust import family
from hopplan.plan.seeds import SCREEN_DIRECTION_RAD
from hopplan.plan.target import Target
from hopplan.results import Release
from hopplan.scenario import NOMINAL, Physics, translate
from hopplan.servo import ServoModel, make_servo
from hopplan.simulate import launch

TOLERANCE_M = 0.01  # AB1's CoM must pass this close to the point
HORIZON_S = 600.0  # without --within, the pass is sought this long after the toss starts
SPEED_SHARE = 0.8  # of the fastest launch toward the point on the release map, where no speed is given
AIM_SHARE = 0.25  # the aim iterates until the own-servo miss is within this share of the tolerance
MAX_AIMS = 8  # planned and flown launches per place
GRID = 4096  # coast samples the first local minimum of the distance is bracketed on
FAN_STEP_RAD = math.radians(0.5)  # the nearest reachable direction is sought in these steps
ARRIVALS = 64  # arrival times tried, geometric from ARRIVAL_FIRST of the horizon to all of it
ARRIVAL_FIRST = 1e-3
ARRIVAL_BISECTIONS = 6  # toward the earliest arrival within reach, between two of those
FASTEST_STEP_RAD = math.radians(0.1)  # the fastest launch per direction is tabulated at this step


@dataclass(frozen=True)
class Place:
    """A table point [m] AB1's CoM must pass within `tolerance_m` of, by `within_s` [s] if given."""

    x_m: float
    y_m: float
    within_s: float | None = None
    tolerance_m: float = TOLERANCE_M

    @classmethod
    def parse(cls, spec: str, within_s: float | None = None) -> Place:
        """The place from the CLI: --to 'X,Y' [m] and --within S [s]; bad values are an InputError."""
        parts = spec.split(",")
        try:
            x, y = (float(p) for p in parts)
        except ValueError:
            raise InputError(f"--to {spec!r}: give the table point as X,Y in metres (e.g. --to -0.9,-1.2)") from None
        if not (math.isfinite(x) and math.isfinite(y)):
            raise InputError(f"--to {spec!r}: X and Y must be finite numbers of metres")
        if within_s is not None and not (math.isfinite(within_s) and 0.0 < within_s <= HORIZON_S):
            raise InputError(f"--within {within_s:g}: give a time above 0 and at most {HORIZON_S:g} s")
        return cls(x, y, within_s)

    @property
    def point(self) -> np.ndarray:
        """(x, y) [m], table frame."""
        return np.array([self.x_m, self.y_m])

    @property
    def horizon_s(self) -> float:
        """Until when (command clock) the pass counts [s]."""
        return HORIZON_S if self.within_s is None else self.within_s

    def label(self) -> str:
        """The place in words, for messages."""
        by = "" if self.within_s is None else f" within {self.within_s:g} s"
        return f"({self.x_m:g}, {self.y_m:g}) m{by}"


@dataclass(frozen=True)
class Pass:
    """AB1's closest approach to the place along its coast."""

    time_s: float  # command clock (t = 0: the toss starts)
    miss_m: float  # distance then
    cross_m: float  # signed: + where the point lies left of AB1's motion
    at_m: tuple[float, float]  # AB1's CoM then
    lever_m: float  # from AB1's CoM at separation to where it passes
    reached: bool  # an interior minimum: False where the coast ends (the horizon) or starts nearest

    def to_json(self) -> dict:
        """The pass as plan.json gives it."""
        return {"arrival_time_s": self.time_s, "miss_m": self.miss_m, "cross_track_m": self.cross_m,
                "closest_point": {"x": self.at_m[0], "y": self.at_m[1]}}


def closest_pass(release: Release, physics: Physics, place: Place) -> Pass:
    """AB1's first pass by the place after separation, from the simulated `release` under `physics`."""
    t0 = release.separation_time_s
    span = place.horizon_s - t0
    p0, v0 = np.array(release.ab1_com_m), np.array(release.ab1.velocity_m_s)
    if span <= 0:
        return _pass(p0, v0, t0, 0.0, physics, place, reached=False)
    tau = np.linspace(0.0, span, GRID)
    d = np.hypot(*(translate(p0, v0, tau, physics, "AB1")[0] - place.point).T)
    inner = np.flatnonzero((d[1:-1] <= d[:-2]) & (d[1:-1] <= d[2:])) + 1
    if inner.size == 0:
        k = int(np.argmin(d[[0, -1]])) * (GRID - 1)
        return _pass(p0, v0, t0, float(tau[k]), physics, place, reached=False)
    lo, hi = tau[inner[0] - 1], tau[inner[0] + 1]
    for _ in range(60):  # golden section inside the bracket: d is unimodal there
        a, b = hi - 0.618034 * (hi - lo), lo + 0.618034 * (hi - lo)
        da, db = (np.hypot(*(translate(p0, v0, np.array([x]), physics, "AB1")[0][0] - place.point)) for x in (a, b))
        lo, hi = (lo, b) if da < db else (a, hi)
    return _pass(p0, v0, t0, 0.5 * (lo + hi), physics, place, reached=True)


def _pass(p0: np.ndarray, v0: np.ndarray, t0: float, tau: float, physics: Physics, place: Place,
          reached: bool) -> Pass:
    x, v = (a[0] for a in translate(p0, v0, np.array([tau]), physics, "AB1"))
    gap = place.point - x
    speed = float(np.hypot(*v))
    cross = float(v[0] * gap[1] - v[1] * gap[0]) / speed if speed > 0 else float(np.hypot(*gap))
    return Pass(t0 + tau, float(np.hypot(*gap)), cross, (float(x[0]), float(x[1])),
                float(np.hypot(*(x - p0))), reached)


@dataclass(frozen=True, eq=False)
class PlacePlan:
    """A verified plan to a place: the velocity plan it settled on, its pass with the physics, and
    the servo family's passes."""

    plan: Plan
    place: Place
    physics: Physics  # what the run adds to the problem file's [physics] (as the simulators take it)
    coast: Physics  # the two together: what AB1's coast was planned with
    release: Release  # the accepted command flown on the problem's servo with the physics
    passed: Pass
    aims: int  # launches planned and flown
    family: dict[str, Pass]

    def to_json(self) -> dict:
        """plan.json: the velocity plan's keys, and `to`: the place, the pass, the family's passes."""
        doc = self.plan.to_json()
        ab1 = self.release.ab1
        doc["to"] = {
            "x": self.place.x_m, "y": self.place.y_m, "within_s": self.place.within_s,
            "tolerance_m": self.place.tolerance_m, **self.passed.to_json(),
            "launch": {"ab1_speed": ab1.speed_m_s, "ab1_direction_deg": math.degrees(ab1.direction_rad),
                       "separation_time_s": self.release.separation_time_s,
                       "ab1_com": {"x": self.release.ab1_com_m[0], "y": self.release.ab1_com_m[1]}},
            "physics": {"accel_m_s2": list(self.coast.accel_m_s2), "drag_per_s": self.coast.drag_per_s,
                        "drag_xy_per_s": list(self.coast.drag_xy_per_s),
                        "release_impulse_n_s": list(self.coast.release_impulse_n_s),
                        "release_delay_s": self.coast.release_delay_s},
            "aims": self.aims,
            "family_miss_m": {name: p.miss_m for name, p in self.family.items()},
            "worst_family_miss_m": max(p.miss_m for p in self.family.values()),
        }
        return doc


def fastest_toward(model: HopModel, directions_rad: np.ndarray, start_rad: float | None) -> np.ndarray:
    """The fastest launch [m/s] toward each direction (n,) on the release map (0 where none meets it),
    to the nearest FASTEST_STEP_RAD (`_fastest_table`)."""
    table = model.cached(("plan.place.fastest", start_rad), lambda: _fastest_table(model, start_rad),
                         size=rmap.PAIRS_KEPT)
    d = np.atleast_1d(np.asarray(directions_rad, dtype=float))
    return table[np.rint(np.remainder(d, math.tau) / FASTEST_STEP_RAD).astype(int) % table.size]


def _fastest_table(model: HopModel, start_rad: float | None) -> np.ndarray:
    """The fastest launch [m/s] toward each direction k FASTEST_STEP_RAD (CCW from table x): what
    `seeds.crossings` picks there. A direction is met between two neighbouring release angles whose
    directions lie either side of it (less than SCREEN_DIRECTION_RAD apart), by the nearer of the two;
    each such neighbour pair is laid onto the directions it spans."""
    pairs = rmap.pairs(model, start_rad)
    n = round(math.tau / FASTEST_STEP_RAD)
    angle = np.arctan2(pairs.unit[:, 1], pairs.unit[:, 0])
    arc = np.remainder(angle[1:] - angle[:-1] + math.pi, math.tau) - math.pi
    keep = np.flatnonzero((pairs.start[1:] == pairs.start[:-1]) & (pairs.release[1:] == pairs.release[:-1] + 1)
                          & (np.abs(arc) < SCREEN_DIRECTION_RAD))
    a, span = angle[keep], arc[keep]
    lo = np.minimum(a, a + span) / FASTEST_STEP_RAD
    first = np.floor(lo).astype(int) + 1
    count = np.maximum(np.floor(lo + np.abs(span) / FASTEST_STEP_RAD).astype(int) - first + 1, 0)
    seg = np.repeat(np.arange(keep.size), count)
    k = first[seg] + np.arange(seg.size) - np.repeat(np.cumsum(count) - count, count)
    to_first = np.abs(k * FASTEST_STEP_RAD - a[seg])  # from the segment's first pair
    nearer_first = to_first <= np.abs(span[seg]) - to_first
    speed = np.where(nearer_first, pairs.max_speed[keep[seg]], pairs.max_speed[keep[seg] + 1])
    table = np.zeros(n)
    np.maximum.at(table, k % n, speed)
    return table


def launch_for(p0: np.ndarray, t0: float, arrival_s: np.ndarray, physics: Physics,
               point: np.ndarray) -> np.ndarray:
    """AB1's launch velocities (n, 2) [m/s] at separation (CoM at `p0` [m], time `t0` [s]) whose coast
    under `physics` is at `point` at each arrival time (n,) [s]: the coast is linear in the launch."""
    tau = np.atleast_1d(np.asarray(arrival_s, dtype=float)) - t0
    zero, one = np.zeros(2), np.ones(2)
    drift = translate(p0, zero, tau, physics, "AB1")[0]
    per_velocity = translate(zero, one, tau, physics, "AB1")[0] - translate(zero, zero, tau, physics, "AB1")[0]
    return (point - drift) / per_velocity


@dataclass(frozen=True)
class _Arrival:
    """The launch chosen for the place from a separation estimate: when it gets there, and whether
    that launch is within reach (else it is the nearest to reach there is)."""

    time_s: float
    velocity: np.ndarray  # the launch needed [m/s]
    feasible: bool


def _arrival(model: HopModel, p0: np.ndarray, t0: float, physics: Physics, place: Place, speed: float | None,
             start_rad: float | None) -> _Arrival:
    """The arrival (see the module docstring) for a separation at `p0` [m], `t0` [s]."""
    span = place.horizon_s - t0
    if span <= 0:
        return _Arrival(t0, np.zeros(2), False)
    times = t0 + span * np.geomspace(ARRIVAL_FIRST, 1.0, ARRIVALS)

    def excess(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Each arrival's launch and how far its speed exceeds what is allowed toward it [m/s]."""
        v = launch_for(p0, t0, t, physics, place.point)
        allowed = SPEED_SHARE * fastest_toward(model, np.arctan2(v[:, 1], v[:, 0]), start_rad)
        if speed is not None:
            allowed = np.where(speed <= allowed / SPEED_SHARE, speed, 0.0)  # a given speed, where it is reachable
        return v, np.hypot(v[:, 0], v[:, 1]) - allowed

    v, over = excess(times)
    ok = np.flatnonzero(over <= 0)
    if ok.size == 0:
        k = int(np.argmin(over))
        return _Arrival(float(times[k]), v[k], False)
    k = int(ok[0])
    lo, hi, best = (times[k - 1] if k else t0), times[k], v[k]
    for _ in range(ARRIVAL_BISECTIONS):  # toward the earliest arrival (or the given speed)
        mid = 0.5 * (lo + hi)
        vm, om = excess(np.array([mid]))
        lo, hi, best = (lo, mid, vm[0]) if om[0] <= 0 else (mid, hi, best)
    if speed is not None:
        best = speed * best / np.hypot(*best)
    return _Arrival(float(hi), best, True)


def plan_to(model: HopModel, place: Place, *, physics: Physics = NOMINAL, speed_m_s: float | None = None,
            start_rad: float | None = None, servo: ServoModel | None = None) -> PlacePlan:
    """Plan and verify a hop whose AB1 CoM passes `place` under the problem file's [physics] plus
    `physics`; see the module docstring.

    `speed_m_s` fixes the launch speed (else the earliest arrival is chosen); `start_rad` fixes
    the start angle; `servo` replaces the problem's servo in the verification.
    """
    if speed_m_s is not None and not (math.isfinite(speed_m_s) and speed_m_s > 0):
        raise InputError(f"--speed {speed_m_s:g} m/s: the launch speed must be above 0")
    servo = servo or make_servo(model.problem)
    coast = Physics.of(model.problem).plus(physics)  # the simulators add `physics` to the file's themselves
    pose = model.problem.initial_pose
    p0, t0 = np.array([pose.x_m, pose.y_m]), 0.0  # AB1 at rest: the first estimate of its separation
    drift = np.zeros(2)  # how far the physics moved the flown launch off the planned one [m/s]
    best: tuple[Plan, Release, Pass] | None = None
    warm, aims, why = None, 0, None
    while aims < MAX_AIMS:
        aims += 1
        arrival = _arrival(model, p0, t0, coast, place, speed_m_s, start_rad)
        if arrival.feasible:
            wanted = arrival.velocity - drift
            p = plan(model, Target(math.atan2(wanted[1], wanted[0]), float(np.hypot(*wanted))),
                     start_rad=start_rad, warm=warm, servo=servo)
        else:  # the nearest launch within reach, flown to see how close it gets
            why, wanted, p = _nearest(model, place, arrival, speed_m_s, start_rad, servo)
        rel = _fly(model, p, servo, physics)
        passed = closest_pass(rel, coast, place)
        if best is None or passed.miss_m < best[2].miss_m:
            best = (p, rel, passed)
        if passed.miss_m <= AIM_SHARE * place.tolerance_m or (not arrival.feasible and best[2] is not passed):
            break  # on the place, or out of reach and no closer than before
        drift = np.array(rel.ab1.velocity_m_s) - wanted
        p0, t0, warm = np.array(rel.ab1_com_m), rel.separation_time_s, p
    p, rel, passed = best
    if passed.miss_m > place.tolerance_m:
        raise _missed(model, place, p, passed, aims, why if not arrival.feasible else None)
    members = {name: closest_pass(rel if member == servo else _fly(model, p, member, physics), coast, place)
               for name, member in family(model).items()}  # the member that is `servo`: already flown
    return PlacePlan(p, place, physics, coast, rel, passed, aims, members)


def _fly(model: HopModel, p: Plan, servo: ServoModel, physics: Physics) -> Release:
    """The plan's command flown through `servo` with `physics`, the gripper opened as commanded."""
    return launch(model, p.command, servo=servo, physics=physics, release_time_s=p.command.gripper_open_s)


def _launch_words(p: Plan) -> str:
    t = p.target
    return (f"launching {t.speed_m_s:.4g} m/s toward {math.degrees(t.direction_rad):.2f} deg (start "
            f"{math.degrees(p.command.start_rad):.2f} deg, release {math.degrees(p.command.release_rad):.2f} deg)")


def _nearest(model: HopModel, place: Place, arrival: _Arrival, speed: float | None, start_rad: float | None,
             servo: ServoModel) -> tuple[str, np.ndarray, Plan]:
    """Where no launch within reach gets to the place (as far as the separation is known): why, and
    the nearest launch that is within reach (toward the launch needed, else the nearest reachable
    direction; as fast as allowed there) and its plan. UnreachableError where there is none."""
    head = f"--to {place.label()} is not reachable ({model.label})"
    if not arrival.velocity.any():
        raise UnreachableError(f"{head}: the time runs out before AB1 separates")
    direction = math.atan2(arrival.velocity[1], arrival.velocity[0])
    toward = [direction + s * k * FAN_STEP_RAD for k in range(round(math.pi / FAN_STEP_RAD) + 1) for s in (1, -1)]
    fastest = SPEED_SHARE * fastest_toward(model, np.array(toward), start_rad)
    usable = fastest >= speed if speed is not None else fastest > 0
    if not usable.any():
        raise UnreachableError(f"{head}: no launch direction is within the limits")
    k = int(np.argmax(usable))
    why = ("no launch toward it is within the limits" if k else
           "the time runs out first" if place.within_s is not None else "the coast never gets there")
    target = Target(toward[k], speed or float(fastest[k]))
    try:
        return why, target.velocity, plan(model, target, start_rad=start_rad, servo=servo)
    except (UnreachableError, VerificationError) as exc:
        raise UnreachableError(f"{head}: {why}; the nearest launch ({target.speed_m_s:.4g} m/s toward "
                               f"{math.degrees(target.direction_rad):.2f} deg) cannot be planned either: "
                               f"{exc}") from None


def _missed(model: HopModel, place: Place, p: Plan, passed: Pass, aims: int, why: str | None) -> Exception:
    """The best pass is out of the tolerance: exit 3 with why and the closest approach where no launch
    within reach gets there (`why`), else exit 4 (the aim did not converge)."""
    closest = (f"the closest approach is {passed.miss_m:.3g} m at t = {passed.time_s:.2f} s, {_launch_words(p)}; "
               f"tolerance {place.tolerance_m:g} m")
    if why is not None:
        return UnreachableError(f"--to {place.label()} is not reachable ({model.label}): {why}; {closest}")
    return VerificationError(f"--to {place.label()}: the pass missed after {aims} planned launches "
                             f"({model.label}): {closest}")
