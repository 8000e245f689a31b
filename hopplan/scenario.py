"""What a run adds to the nominal model: the physics beyond it, the stack's start, the joint's motion.

`Physics` holds every effect the simulators know beyond the nominal model (docs/physics.md); its
defaults are the nominal model. A new physical effect is one field here, read in one place per
simulator, and one `Effect` in the diagnosis's library (hopplan.diagnose.effects) that sets it:

- a force on a CoM (a field, a drag; per body: "stack" in the toss, "AB1", "AB2" in the coast):
  `Physics.ambient` (the ODE of the reference `hopplan.simulate`) and `translate` (the closed
  form both simulators use where nothing else moves the CoM), both here. In the toss the drag
  on each vehicle also makes a couple about the stack's CoM (the vehicles move apart):
  `simulate._Phase.couple` and `predict._drag_turn`;
- a torque on a joint: `simulate._Phase.torque`; the fast predictor replays q4 and models q6
  only (`predict._compliant_toss`, `predict._compliant_coast_ab2`);
- at separation: `simulate._handoff` and `predict._separate` (the momenta themselves are
  `model.handoff`, shared).

The fast predictor refuses (`predict._refuse`: a clear error, not a silent omission) every field
set away from its default that is not in `predict.MODELLED`: name a new field there once
`predict` models it (`grasp_spring` stays refused: the predictor keeps the grasp rigid).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

import numpy as np

if TYPE_CHECKING:
    from hopplan.model import HopModel
    from hopplan.problem import Problem


@dataclass(frozen=True)
class Physics:
    """What the simulation adds to the nominal model; the defaults are the nominal model."""

    accel_m_s2: tuple[float, float] = (0.0, 0.0)  # uniform in-plane acceleration on every body
    drag_per_s: float = 0.0  # F = -c m v at each vehicle's CoM (in the toss too: a couple on the stack)
    drag_xy_per_s: tuple[float, float] = (0.0, 0.0)  # more drag along the table's x and y (anisotropic)
    release_impulse_n_s: tuple[float, float] = (0.0, 0.0)  # on AB1 at the grasp, opposite on AB2
    release_delay_s: float = 0.0  # the vehicles separate this long after the release instant
    q6_spring: tuple[float, float] | None = None  # (k [N m/rad], c [N m s/rad]); None: rigid
    grasp_spring: tuple[float, float] | None = None  # q5 in the toss, the same way: a grasp not quite rigid

    @classmethod
    def of(cls, problem: Problem) -> Physics:
        """The problem file's [physics] table (hopplan diagnose --calibrated writes it): the one
        place it becomes a Physics. Every simulator adds it to what a run asks for (`plus`)."""
        p = problem.physics
        return cls(accel_m_s2=tuple(p.tilt_m_s2), drag_per_s=p.drag_per_s,
                   release_impulse_n_s=tuple(p.release_impulse_n_s), q6_spring=p.q6_spring)

    def plus(self, extra: Physics) -> Physics:
        """This physics with `extra`'s added: numbers and vectors add (a run's tilt on top of the
        problem file's), a spring that `extra` sets replaces this one's; fields only `extra` has (a
        subclass's new effect) are kept as they are."""
        fields = {}
        for f in dataclasses.fields(self):
            a, b = getattr(self, f.name), getattr(extra, f.name)
            if f.name in ("q6_spring", "grasp_spring"):
                fields[f.name] = a if b is None else b
            elif isinstance(a, tuple):
                fields[f.name] = tuple(x + y for x, y in zip(a, b, strict=True))
            else:
                fields[f.name] = a + b
        return dataclasses.replace(extra, **fields)

    def spring(self, joint: str) -> tuple[float, float] | None:
        """The spring-damper on a passive joint (q5: the grasp, q6), None where it is rigid."""
        return {"q5": self.grasp_spring, "q6": self.q6_spring}[joint]

    def drag(self, body: str) -> np.ndarray:
        """The drag [1/s] on `body`'s CoM along the table's x and y (isotropic plus anisotropic)."""
        return self.drag_per_s + np.asarray(self.drag_xy_per_s, dtype=float)

    def ambient(self, velocity: np.ndarray, body: str) -> np.ndarray:
        """Acceleration [m/s^2] of `body`'s CoM ("stack", "AB1", "AB2") moving at `velocity` [m/s]
        (..., 2): the uniform field and the drag (`translate` is its closed form)."""
        return np.asarray(self.accel_m_s2) - self.drag(body) * np.asarray(velocity)


NOMINAL = Physics()  # nothing beyond the nominal model


@dataclass(frozen=True)
class Stack:
    """The stack before the toss: AB1 body pose and the three joint angles [m, rad] where its rest
    begins, `rest_s` [s] before the toss starts. It is still then; over the rest it moves as one
    rigid body under what acts on every CoM (a tilt's field, and drag once it moves: no torque on
    it), so that it starts the toss where that has carried it, and as fast (`drift`)."""

    x_m: float
    y_m: float
    theta_rad: float
    q4_rad: float
    q5_rad: float
    q6_rad: float
    rest_s: float = 0.0

    def drift(self, physics: Physics, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """How far [m] (N, 2) and how fast [m/s] (N, 2) the resting stack has moved tau [s] (N,)
        after its rest began (tau is held within the rest, 0 to `rest_s`)."""
        tau = np.clip(np.asarray(tau, dtype=float), 0.0, self.rest_s)
        return translate(np.zeros(2), np.zeros(2), tau, physics, "stack")

    @classmethod
    def nominal(cls, model: HopModel, start_rad: float) -> Stack:
        """The problem file's initial pose and passive joint angles, q4 at `start_rad`."""
        p, joints = model.problem.initial_pose, model.problem.joints
        return cls(p.x_m, p.y_m, math.radians(p.theta_deg), start_rad, joints.q5.initial, joints.q6.initial)


class Profile(Protocol):
    """A prescribed joint motion: angle [rad], rate [rad/s], acceleration [rad/s^2] at t [s]."""

    def at(self, t: float) -> tuple[float, float, float]:
        """(angle, rate, acceleration) at time t [s]."""
        ...


class VectorProfile(Protocol):
    """A joint motion that can be evaluated on arrays of times: (q [rad], qd [rad/s])."""

    def values(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(angle, rate) at times t [s] (arrays)."""
        ...


def translate(x0: np.ndarray, v0: np.ndarray, tau: np.ndarray, physics: Physics,
              body: str) -> tuple[np.ndarray, np.ndarray]:
    """`body`'s CoM position and velocity tau [s] (N,) after (x0, v0) under `Physics.ambient`.

    x'' = a - c x' per axis, with a the uniform field and c the drag along that axis; written with
    expm1 and a series for a small c tau so that c -> 0 joins the drag-free parabola smoothly (one
    formula for both simulators)."""
    tau = np.asarray(tau, dtype=float)[:, None]
    x0, v0 = np.asarray(x0, dtype=float), np.asarray(v0, dtype=float)
    a, k = np.asarray(physics.accel_m_s2, dtype=float), physics.drag(body)
    if not np.any(k):  # no drag: the parabola (what the series below gives for c = 0, to the last digit)
        return x0 + v0 * tau + a * (tau**2 / 2), v0 + a * tau
    small = k * max(float(np.max(tau, initial=0.0)), 1e-12) < 1e-6  # per axis
    kk = np.where(small, 1.0, k)
    e1 = np.where(small, tau - k * tau**2 / 2, -np.expm1(-kk * tau) / kk)  # (1 - exp(-k tau)) / k
    e2 = np.where(small, tau**2 / 2 - k * tau**3 / 6, (tau - e1) / kk)  # (tau - e1) / k
    return x0 + v0 * e1 + a * e2, v0 * np.exp(-k * tau) + a * e1
