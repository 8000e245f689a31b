"""The toss as an optimal-control problem: direct collocation with CasADi Opti and IPOPT.

Decision variables: on a mesh of N intervals over a free toss time T, the state
x = (q4, q4dot) and the servo torque tau at the N + 1 nodes; the start angle too
where the user leaves it free. The dynamics are the zero-momentum toss
(`symbolic.TossMaps.forward`), imposed by trapezoidal defects. The release is the
last node, so the release angle and rate are decisions as well. AB1's body angle
at release, which sets the launch direction, is not integrated on the mesh: at
zero momentum it is theta0 + Theta(q_release) - Theta(q_start) whatever the path
(docs/physics.md), with Theta the release map's turn (the symbolic spin integrated on
a fine q4 grid, as a cubic B-spline), so the direction is exact to ~1e-9 rad.

One `TossProblem` is built per hop model and start mode and re-solved with new
parameter values (the aimed launch velocity, the toss direction, the start) and
an explicit initial guess: that is what makes neighbour plans fast. Opti states the
problem; IPOPT solves it through CasADi's nlpsol directly, with the guess's constraint
multipliers as well as its values (IPOPT's warm_start_init_point): a guess from a
neighbouring solution carries its multipliers, and a neighbour then takes 3-7 iterations
instead of 15-25; a guess from Ruckig starts them at zero.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from hopplan.errors import HopplanError
from hopplan.limits import braking_room, distance_to_reach, rate_cap, run_up, torque_line
from hopplan.model import HopModel
from hopplan.plan import compiled
from hopplan.plan.release_map import turn_table
from hopplan.plan.robust import settle_time_s
from hopplan.problem import Problem
from hopplan.symbolic import TossMaps

# Objective: among the plans that meet the target, prefer, in this order,
#   W_SPIN * spin^2: little AB1 spin right after release [rad/s]. The spin is what AB1
#       must take out again after the hop; it is set by the release angle and rate, so
#       this term chooses the release (and start) angle where a target allows several.
#       At a typical spin of 0.3 rad/s it is ~1, ten times the other terms.
#   W_EFFORT * int tau^2 dt: little servo effort [N^2 m^2 s]: smooth joint motion with no
#       more torque than the release needs, far from the torque-speed curve.
#   W_TIME * T: a short toss [s]. Effort alone would stretch the toss (a long slow creep
#       costs almost nothing), and a long toss is long exposure to the table's own
#       disturbances and a long verification; this term settles T near the steady run-up.
W_SPIN = 10.0  # [s^2 / rad^2]
W_EFFORT = 1.0  # [1 / (N^2 m^2 s)]
W_TIME = 0.05  # [1 / s]

MIN_TOSS_TIME_S = 0.02
MAX_TOSS_TIME_S = 30.0
LIMIT_MARGIN_RAD = 1e-6  # kept from the joint limits, above IPOPT's constraint tolerance
TURN_PAD_RAD = math.radians(10.0)  # the body-turn spline reaches this far past the joint limits
IPOPT_OPTIONS = {
    "ipopt.print_level": 0,
    "ipopt.sb": "yes",
    "ipopt.tol": 1e-8,
    "ipopt.mu_strategy": "adaptive",
    "ipopt.max_iter": 100,  # a cold solve takes 10-40, a warm one 3-7
    # Start from the guess as given, multipliers included: IPOPT's default pushes of 1e-2 would
    # move a neighbour's solution off the active bounds it sits on.
    "ipopt.warm_start_init_point": "yes",
    "ipopt.warm_start_bound_push": 1e-6,
    "ipopt.warm_start_mult_bound_push": 1e-6,
    "ipopt.warm_start_slack_bound_push": 1e-6,
    "print_time": False,
    "expand": True,
}


class CollocationError(HopplanError, RuntimeError):
    """IPOPT found no toss that meets the aim within the limits."""


@dataclass(frozen=True, eq=False)
class Guess:
    """An initial guess: the mesh values (N + 1 each), the toss time and, from a solution,
    its constraint multipliers (None: a cold start)."""

    q4: np.ndarray
    q4dot: np.ndarray
    tau: np.ndarray
    toss_time_s: float
    multipliers: np.ndarray | None = None


@dataclass(frozen=True, eq=False)
class Solution:
    """A solved toss: mesh values at times t (N + 1), the release and each vehicle's launch."""

    t: np.ndarray
    q4: np.ndarray
    q4dot: np.ndarray
    q4ddot: np.ndarray
    theta1: np.ndarray
    tau: np.ndarray
    v_ab1: np.ndarray  # (2,) [m/s], table frame
    spin_ab1_rad_s: float
    v_ab2: np.ndarray
    spin_ab2_rad_s: float
    spin_cost: float
    effort_cost: float
    time_cost: float
    iterations: int
    return_status: str
    solve_time_s: float
    multipliers: np.ndarray  # IPOPT's constraint multipliers, for a warm start

    @property
    def start_rad(self) -> float:
        """q4 at rest before the toss [rad]."""
        return float(self.q4[0])

    @property
    def release_rad(self) -> float:
        """q4 at release [rad]."""
        return float(self.q4[-1])

    @property
    def release_rate_rad_s(self) -> float:
        """q4 rate at release [rad/s], signed."""
        return float(self.q4dot[-1])

    @property
    def toss_time_s(self) -> float:
        """Duration of the toss, start to release [s]."""
        return float(self.t[-1])

    @property
    def sign(self) -> float:
        """+1 where the toss raises q4, -1 where it lowers it."""
        return 1.0 if self.release_rad > self.start_rad else -1.0

    def guess(self) -> Guess:
        """This solution as the initial guess of a neighbouring solve."""
        return Guess(self.q4, self.q4dot, self.tau, self.toss_time_s, self.multipliers)


class TossProblem:
    """The collocation problem of one hop model and start mode, built once and solved many times."""

    def __init__(self, model: HopModel, free_start: bool) -> None:
        problem = model.problem
        N = problem.defaults.plan.nodes
        self.nodes, self.free_start = N, free_start
        opti = ca.Opti()
        self.opti = opti

        # Variables: states and torque on the mesh, the toss time, the start angle.
        self.X = opti.variable(2, N + 1)
        self.U = opti.variable(1, N + 1)
        self.T = opti.variable()
        self.start = opti.variable() if free_start else opti.parameter()
        self.aim = opti.parameter(2)  # AB1 launch velocity to meet [m/s]
        self.aim_scale = opti.parameter()  # |aim|, so the launch constraint reads in fractions
        self.sign = opti.parameter()  # +1: the toss raises q4, -1: it lowers it
        self.settle = opti.parameter()  # the cruise at the release rate before the release [s]
        self.settle_s = settle_time_s(model)  # its default: the servo family's settle time

        self._dynamics(model.toss_maps)
        self._objective(model)
        self._boundary()
        self._limits(problem)
        self._functions()

    def _dynamics(self, maps: TossMaps) -> None:
        """Zero-momentum toss, xdot = (q4dot, q4ddot(q4, q4dot, tau)), by trapezoidal defects."""
        X, U, N = self.X, self.U, self.nodes
        xs, us = ca.SX.sym("x", 2), ca.SX.sym("u")
        rhs = ca.Function("rhs", [xs, us], [ca.vertcat(xs[1], maps.forward(xs[0], xs[1], us))])
        self.h = self.T / N
        F = rhs.map(N + 1)(X, U)
        self.opti.subject_to(X[:, 1:] - X[:, :-1] == self.h / 2 * (F[:, :-1] + F[:, 1:]))
        self.accel = F[1, :]

    def _objective(self, model: HopModel) -> None:
        """W_SPIN, W_EFFORT, W_TIME (see there), with the launch from the release state."""
        q, qd, U, N = self.X[0, :], self.X[1, :], self.U, self.nodes
        # Theta on a grid a little wider than the joint limits: iterates may step past a limit.
        grid, turn = turn_table(model, TURN_PAD_RAD)
        self.turn = ca.interpolant("turn", "bspline", [grid], turn)
        self.theta0 = math.radians(model.problem.initial_pose.theta_deg)
        theta1 = self.theta0 + self.turn(q[N]) - self.turn(q[0])  # AB1 body angle at release
        self.launch = model.toss_maps.launch(q[N], qd[N], theta1)  # (v1, spin1, v2, spin2)
        spin1 = self.launch[1]
        effort = self.h / 2 * ca.sum2(U[:, :-1] ** 2 + U[:, 1:] ** 2)
        self.spin_cost, self.effort_cost, self.time_cost = W_SPIN * spin1**2, W_EFFORT * effort, W_TIME * self.T
        self.opti.minimize(self.spin_cost + self.effort_cost + self.time_cost)

    def _boundary(self) -> None:
        """The stack starts at rest in its initial pose; the command (Ruckig) starts and ends the
        toss at zero acceleration; AB1's CoM velocity right after release is the aim."""
        opti, q, qd, accel, N = self.opti, self.X[0, :], self.X[1, :], self.accel, self.nodes
        opti.subject_to(q[0] == self.start)
        opti.subject_to(qd[0] == 0)
        opti.subject_to(accel[0] == 0)
        opti.subject_to(accel[N] == 0)
        opti.subject_to((self.launch[0] - self.aim) / self.aim_scale == 0)

    def _limits(self, problem: Problem) -> None:
        """At every node: the joint limits, the rate cap toward the release, the command's
        acceleration and jerk, the torque-speed curve; before release, room for the command's
        ramp and its settle cruise (a parameter); after release, room to brake; the toss time
        inside [T_lo, T_hi] (parameters: a free or a fixed toss time)."""
        opti, q, qd, U, accel, N = self.opti, self.X[0, :], self.X[1, :], self.U, self.accel, self.nodes
        q4j, c, s, sign = problem.joints.q4, problem.command, problem.servo, self.sign
        margin = LIMIT_MARGIN_RAD  # joint limits; the start itself may sit on one
        opti.subject_to(opti.bounded(q4j.lower + margin, q[1:], q4j.upper - margin))
        if self.free_start:
            opti.subject_to(opti.bounded(q4j.lower, self.start, q4j.upper))
        opti.subject_to(opti.bounded(0, sign * qd[1:], rate_cap(problem)[0]))
        opti.subject_to(opti.bounded(-c.max_acceleration_rad_s2, accel, c.max_acceleration_rad_s2))
        jerk = accel[1:] - accel[:-1]  # command jerk limit over each interval
        opti.subject_to(jerk <= c.max_jerk_rad_s3 * self.h)
        opti.subject_to(-jerk <= c.max_jerk_rad_s3 * self.h)
        stall = s.stall_torque_n_m  # the torque-speed curve: capped at stall, under its lines
        opti.subject_to(opti.bounded(-stall, U, stall))
        lowest, highest = torque_line(s, qd)
        opti.subject_to(highest >= U)
        opti.subject_to(lowest <= U)
        brake = distance_to_reach(sign * qd[N], c.max_acceleration_rad_s2, c.max_jerk_rad_s3, ca)
        opti.subject_to(brake <= braking_room(q[N], sign, q4j.lower, q4j.upper) - LIMIT_MARGIN_RAD)
        ramp = run_up(sign * qd[N], c.max_acceleration_rad_s2, c.max_jerk_rad_s3, self.settle, ca)
        opti.subject_to(ramp <= sign * (q[N] - q[0]))
        self.T_lo, self.T_hi = opti.parameter(), opti.parameter()
        opti.subject_to(opti.bounded(self.T_lo, self.T, self.T_hi))

    def _functions(self) -> None:
        """The numeric side of the Opti problem: its parameter and variable vectors from the
        named values, the constraint bounds, the results from a solution; IPOPT's solver is
        made on the first solve."""
        opti = self.opti
        named = [self.start] if self.free_start else []
        self._x0 = ca.Function("x0", [self.X, self.U, self.T, *named], [opti.x])
        fixed = [] if self.free_start else [self.start]
        self._p = ca.Function("p", [*fixed, self.aim, self.aim_scale, self.sign, self.settle, self.T_lo, self.T_hi],
                              [opti.p])
        self._bounds = ca.Function("bounds", [opti.p], [opti.lbg, opti.ubg])
        self._results = ca.Function("results", [opti.x, opti.p], [
            self.X, self.T, self.accel, self.U, *self.launch, self.spin_cost, self.effort_cost, self.time_cost])
        self._ipopt: ca.Function | None = None

    def _solver(self) -> ca.Function:
        """IPOPT on this problem, made on the first solve: loaded from the compiled cache
        (plan.compiled) where this problem was compiled, else built (most of a start-up)."""
        if self._ipopt is None:
            nlp = {"x": self.opti.x, "p": self.opti.p, "f": self.opti.f, "g": self.opti.g}
            self._ipopt = compiled.load(nlp, IPOPT_OPTIONS)
            if self._ipopt is None:
                self._ipopt = ca.nlpsol("toss", "ipopt", nlp, IPOPT_OPTIONS)
        return self._ipopt

    def solve(self, aim: np.ndarray, sign: float, guess: Guess, start_rad: float | None = None,
              toss_time_s: float | None = None, settle_s: float | None = None) -> Solution:
        """Meet AB1 launch velocity `aim` [m/s] with a toss of direction `sign`, from `guess`.

        `toss_time_s` fixes the toss time (else it is free in [MIN_TOSS_TIME_S, MAX_TOSS_TIME_S]);
        `settle_s` is the cruise the run-up must hold (default: `robust.settle_time_s`).
        """
        fixed = toss_time_s is not None
        lo, hi = (toss_time_s, toss_time_s) if fixed else (MIN_TOSS_TIME_S, MAX_TOSS_TIME_S)
        named = [] if self.free_start else [start_rad]
        settle = self.settle_s if settle_s is None else settle_s
        p = self._p(*named, aim, max(float(np.hypot(*aim)), 1e-6), sign, settle, lo, hi)
        lbg, ubg = self._bounds(p)
        starts = [float(guess.q4[0])] if self.free_start else []
        x0 = self._x0(np.vstack([guess.q4, guess.q4dot]), guess.tau[None, :],
                      toss_time_s if fixed else guess.toss_time_s, *starts)
        solver = self._solver()
        t0 = time.perf_counter()
        try:
            res = solver(x0=x0, p=p, lbg=lbg, ubg=ubg, lam_g0=0 if guess.multipliers is None else guess.multipliers)
        except RuntimeError as exc:  # an ill-posed start (IPOPT's own failures are in its stats)
            raise CollocationError(f"IPOPT: {str(exc).splitlines()[-1]}") from None
        elapsed = time.perf_counter() - t0
        stats = solver.stats()
        if not stats["success"]:
            raise CollocationError(f"IPOPT: {stats.get('return_status', 'failed')} "
                                   f"after {stats.get('iter_count', '?')} iterations")
        X, T, accel, U, v1, spin1, v2, spin2, spin_cost, effort_cost, time_cost = (
            v.full() for v in self._results(res["x"], p))
        T = float(T[0, 0])
        return Solution(
            t=np.linspace(0.0, T, self.nodes + 1),
            q4=X[0], q4dot=X[1], q4ddot=accel.ravel(),
            theta1=self.theta0 + np.asarray(self.turn(X[0])).ravel() - float(self.turn(X[0][0])),
            tau=U.ravel(),
            v_ab1=v1.ravel(), spin_ab1_rad_s=float(spin1[0, 0]),
            v_ab2=v2.ravel(), spin_ab2_rad_s=float(spin2[0, 0]),
            spin_cost=float(spin_cost[0, 0]), effort_cost=float(effort_cost[0, 0]),
            time_cost=float(time_cost[0, 0]),
            iterations=int(stats["iter_count"]), return_status=str(stats["return_status"]),
            solve_time_s=elapsed, multipliers=np.asarray(res["lam_g"]).ravel(),
        )


def toss_problem(model: HopModel, free_start: bool) -> TossProblem:
    """The collocation problem of `model` and start mode, built once and kept on the model."""
    return model.cached(("plan.toss_problem", free_start), lambda: TossProblem(model, free_start))
