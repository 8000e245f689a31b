"""The diagnosis's one door to hopplan's simulators.

Everything in hopplan.diagnose that simulates goes through here: the poses of a scenario with
the joint replayed (the fast predictor, `hopplan.predict`: rigid, or with a compliant q6), the
links' layout at given joint angles, and a flight through the servo model (the reference
simulator, `hopplan.simulate`). The rest of the package sees only these functions.
"""

from __future__ import annotations

import numpy as np

from hopplan import predict
from hopplan.commands import JointCommand
from hopplan.diagnose.effects import Scenario
from hopplan.model import LINKS, HopModel
from hopplan.results import Hop
from hopplan.scenario import Physics, Profile, Stack, VectorProfile
from hopplan.servo import ServoModel
from hopplan.simulate import simulate


def poses(model: HopModel, stack: Stack, profile: VectorProfile, t: np.ndarray, release_time_s: float,
          scenario: Scenario) -> dict[str, np.ndarray]:
    """Body poses (POSE_COLUMNS) at toss-clock times t [s] with q4 from `profile`, under the
    scenario's physics and its nuisances (the replay's rate at separation, the q6 ringing's state)."""
    return predict.predict(model, stack, profile, t, release_time_s, scenario.physics,
                           rate_offset_rad_s=scenario.rate_offset_rad_s, ringing_offset=scenario.ringing_offset)


def body_offset(model: HopModel, q4: np.ndarray | float, q5: float, q6: float) -> tuple[np.ndarray, np.ndarray | float]:
    """AB2's body (L4) CoM [m] in AB1's body (L1) frame, from L1's CoM, and L4's angle there [rad]:
    the stack's relative pose, (2,) and a number for a number q4, (N, 2) and (N,) for N angles."""
    sh = predict.shape(model, LINKS, q4, q5, q6, cached=False)
    offset = sh.rel["L4"] - sh.rel["L1"]
    return (offset if np.ndim(q4) else offset[0]), q4 + q5 + q6


def body_levers(model: HopModel, theta1: np.ndarray, theta4: np.ndarray, q4: np.ndarray,
                q6: float) -> tuple[np.ndarray, np.ndarray]:
    """Each vehicle's body CoM from the vehicle's CoM (N, 2) on the table: AB1's L1 at heading
    theta1 with the arm at q4, AB2's L4 at heading theta4 with q6 [rad]."""
    s1 = predict.shape(model, ("L1", "L2"), q4)
    s2 = predict.shape(model, ("L3", "L4"), q6)  # in L3's frame
    return predict.rotate(theta1, s1.rel["L1"]), predict.rotate(theta4 - q6, s2.rel["L4"])


def fly(model: HopModel, command: JointCommand, *, times: np.ndarray, release_time_s: float,
        stack: Stack | None = None, profile: Profile | None = None, physics: Physics | None = None,
        servo: ServoModel | None = None) -> Hop:
    """The hop through the reference simulator: `command` flown by the problem's servo (or `servo`,
    or q4 from `profile`), sampled at toss-clock `times` [s]."""
    return simulate(model, command, servo=servo, stack=stack, profile=profile, physics=physics or Physics(),
                    release_time_s=release_time_s, times=times)
