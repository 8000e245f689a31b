"""The fastest toss between two angles that the command and the servo allow, and what stops it.

For the tools that ask how fast a toss can be (sweep `--mode max`, reach) and for reports. It
is the fastest toss a plan can fly: like every plan's command it releases after a cruise of
`robust.settle_time_s` at the release rate, so that the launch does not hang on the servo's
transient, and a reach or a max-mode sweep shows what `hopplan plan` can give (the planner's
screen, `release_map.pairs`, uses the same rate).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
from ruckig import Trajectory

from hopplan.commands import JointCommand, make_command
from hopplan.errors import InputError
from hopplan.limits import TORQUE_SPEED, fastest_rate, torque_use
from hopplan.model import HopModel
from hopplan.plan.robust import settle_time_s

TORQUE_SAMPLES = 200  # points along a toss where the torque-speed curve is checked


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
        """The fields, and the release rate in deg/s too."""
        d = asdict(self)
        d["release_rate_deg_s"] = math.degrees(self.release_rate_rad_s)
        return d


def toss_torque_margin(model: HopModel, toss: Trajectory) -> float:
    """Largest |torque| / torque-speed limit over a toss segment (1 = on the curve).

    The torque is what following the segment exactly takes at zero momentum
    (`TossMaps.inverse`), sampled at TORQUE_SAMPLES points.
    """
    maps = model.toss_maps
    t = np.linspace(0.0, toss.duration, TORQUE_SAMPLES)
    pva = np.array([[x[0] for x in toss.at_time(ti)] for ti in t])
    tau = np.asarray(maps.inverse.map(len(t))(pva[:, 0], pva[:, 1], pva[:, 2])).ravel()
    return torque_use(model.problem.servo, pva[:, 1], tau)


def fastest_toss(model: HopModel, start_rad: float, release_rad: float) -> FastestToss:
    """The fastest toss from `start` at rest to `release`, and which limit stops it.

    The rate is the smallest of: the command's velocity limit, the servo's no-load
    speed, the rate the command's acceleration and jerk limits reach over the run-up while
    leaving the settle cruise (`robust.settle_time_s`) before the release, and the rate that
    can still brake to rest inside the q4 joint limits. Where the
    torque to follow that toss leaves the torque-speed curve, the rate is lowered
    (bisection) until Ruckig's time-optimal toss fits; that is a toss the servo can fly,
    not always the fastest one (a gentler profile at the command's own limits could go
    faster), so under TORQUE_SPEED the rate is a lower bound.
    """
    problem = model.problem
    problem.check_q4(start_rad, "start angle")
    problem.check_q4(release_rad, "release angle")
    if math.isclose(start_rad, release_rad, abs_tol=1e-9):
        raise InputError("start and release angle are the same: there is no toss")
    sign = 1.0 if release_rad > start_rad else -1.0
    rate, binding = fastest_rate(problem, start_rad, release_rad, settle_time_s(model))
    rate *= 1.0 - 1e-9
    if rate <= 1e-9:
        raise InputError(
            f"release angle {math.degrees(release_rad):.4g} deg leaves no room to brake "
            f"inside the q4 joint limits"
        )

    worst, cmd = _flown(model, start_rad, release_rad, sign * rate)
    if worst > 1.0:
        binding = TORQUE_SPEED
        rate, worst, cmd = _inside_torque_curve(model, start_rad, release_rad, sign, rate)
    return FastestToss(start_rad, release_rad, sign * rate, cmd.toss.duration, binding, worst)


def _flown(model: HopModel, start_rad: float, release_rad: float,
           rate_rad_s: float) -> tuple[float, JointCommand]:
    """The command of a toss at this signed release rate and its torque margin."""
    cmd = make_command(model.problem, start_rad, release_rad, rate_rad_s)
    return toss_torque_margin(model, cmd.toss), cmd


def _inside_torque_curve(model: HopModel, start_rad: float, release_rad: float, sign: float,
                         rate_rad_s: float) -> tuple[float, float, JointCommand]:
    """The fastest rate below `rate_rad_s` (bisection, to 1e-6 of it) whose time-optimal toss
    stays inside the torque-speed curve: (rate, torque margin, command)."""
    lo, hi, found = 0.0, rate_rad_s, None
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        w, c_mid = _flown(model, start_rad, release_rad, sign * mid)
        if w <= 1.0:
            lo, found = mid, (w, c_mid)
        else:
            hi = mid
        if hi - lo < 1e-6 * rate_rad_s:
            break
    if found is None:
        raise InputError("no toss between these angles stays inside the servo's torque-speed curve")
    return lo, *found
