"""The forward simulator: momentum and CoM through toss, release and coast; the toss map; the coast."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hopplan.commands import make_command
from hopplan.model import HopModel
from hopplan.scenario import Physics
from hopplan.servo import make_servo
from hopplan.simulate import launch, simulate

SERVOS = ("ideal", "rate_loop", "position_loop")


def cmd(problem, sa=90.0, ra=45.0, rate=30.0, **kw):
    return make_command(problem, math.radians(sa), math.radians(ra), math.radians(rate), **kw)


@pytest.mark.parametrize("servo", SERVOS)
def test_momentum_and_com_conserved_over_20_s(nps, servo):
    hop = simulate(HopModel(nps), cmd(nps), servo=make_servo(nps, servo), duration_s=20.0)
    c = hop.columns
    # Momentum recomputed from every link's CoM velocity and spin, not read from the state.
    assert hop.momentum_error < 1e-9
    assert np.max(np.abs(c["px"])) < 1e-12 and np.max(np.abs(c["py"])) < 1e-12
    drift = np.hypot(c["com_x"] - c["com_x"][0], c["com_y"] - c["com_y"][0])
    assert drift.max() < 1e-6
    np.testing.assert_allclose([c["com_x"][0], c["com_y"][0]], [0.15082, 0.23614], atol=5e-6)
    # The vehicles really move apart.
    assert math.dist((c["ab1_x"][-1], c["ab1_y"][-1]), (c["ab2_x"][-1], c["ab2_y"][-1])) > 0.6


def test_release_at_the_release_angle(nps):
    r = launch(HopModel(nps), cmd(nps, ra=30.0), servo=make_servo(nps, "position_loop"))
    assert math.degrees(r.angle_rad) == pytest.approx(30.0, abs=1e-7)
    assert r.rate_rad_s < 0  # toward the release angle (90 -> 30 decreases q4)


def test_release_configuration_depends_only_on_the_joint_angle(nps):
    slow = launch(HopModel(nps), cmd(nps, rate=20.0), servo=make_servo(nps, "ideal"))
    fast = launch(HopModel(nps), cmd(nps, rate=80.0), servo=make_servo(nps, "rate_loop"))
    assert slow.time_s != pytest.approx(fast.time_s, abs=0.05)
    np.testing.assert_allclose(slow.ab1_pose, fast.ab1_pose, atol=1e-7)
    np.testing.assert_allclose(slow.ab2_pose, fast.ab2_pose, atol=1e-7)


def test_launch_velocity_is_linear_in_the_release_rate(nps, ames):
    for problem, sa, ra in ((nps, 90.0, 45.0), (ames, -20.0, 0.0)):
        a = launch(HopModel(problem), cmd(problem, sa, ra, 15.0), servo=make_servo(problem, "ideal"))
        b = launch(HopModel(problem), cmd(problem, sa, ra, 45.0), servo=make_servo(problem, "ideal"))
        assert b.rate_rad_s / a.rate_rad_s == pytest.approx(3.0, rel=1e-12)
        np.testing.assert_allclose(b.ab1.velocity_m_s, 3.0 * np.array(a.ab1.velocity_m_s), rtol=1e-8, atol=1e-12)
        np.testing.assert_allclose(b.ab2.velocity_m_s, 3.0 * np.array(a.ab2.velocity_m_s), rtol=1e-8, atol=1e-12)
        assert b.ab1.spin_rad_s == pytest.approx(3.0 * a.ab1.spin_rad_s, rel=1e-8)


def test_coast_ab2_constant_velocity_and_spin_ab1_momentum_constant(nps):
    problem = nps
    hop = simulate(HopModel(problem), cmd(problem), servo=make_servo(problem, "position_loop"), duration_s=4.0,
                   output_rate_hz=200.0)
    c = hop.columns
    after = c["t"] > hop.release.time_s
    for key in ("ab2_vx", "ab2_vy", "l4_omega"):
        np.testing.assert_allclose(c[key][after], c[key][after][0], atol=1e-12)
    # AB2's body moves on a straight line at that velocity.
    t = c["t"][after]
    np.testing.assert_allclose(c["ab2_com_x"][after], c["ab2_com_x"][after][0] + c["ab2_vx"][after][0] * (t - t[0]),
                               atol=1e-9)
    # AB1's joint keeps moving for a while after release (the servo brakes it) ...
    assert np.ptp(c["q4"][after]) > math.radians(2.0)
    # ... and AB1's own momentum stays what it left with.
    m = {n: getattr(problem.links, n) for n in ("L1", "L2")}
    px = sum(m[n].mass_kg * c[f"{n.lower()}_vx"][after] for n in m)
    def lz_of(n):
        k = n.lower()
        r_cross_v = c[f"{k}_x"] * c[f"{k}_vy"] - c[f"{k}_y"] * c[f"{k}_vx"]
        return (m[n].mass_kg * r_cross_v + m[n].inertia_kg_m2 * c[f"{k}_omega"])[after]

    lz = lz_of("L1") + lz_of("L2")
    peak = max(np.max(np.abs(m[n].mass_kg * c[f"{n.lower()}_vx"])) for n in m)
    assert np.ptp(px) / peak < 1e-9
    assert np.ptp(lz) / np.max(np.abs(lz)) < 1e-9


def test_external_effects_change_what_they_should(nps):
    c0 = cmd(nps)
    base = simulate(HopModel(nps), c0, servo=make_servo(nps, "ideal"), duration_s=5.0)
    tilt = simulate(HopModel(nps), c0, servo=make_servo(nps, "ideal"), duration_s=5.0,
                    physics=Physics(accel_m_s2=(1e-3, 0.0)))
    # A uniform acceleration moves the system CoM by a t^2 / 2 and leaves the relative motion alone.
    t = tilt.columns["t"]
    np.testing.assert_allclose(tilt.columns["com_x"] - base.columns["com_x"], 0.5e-3 * t**2, atol=1e-9)
    np.testing.assert_allclose(tilt.columns["ab1_x"] - tilt.columns["ab2_x"],
                               base.columns["ab1_x"] - base.columns["ab2_x"], atol=1e-9)
    kick = simulate(HopModel(nps), c0, servo=make_servo(nps, "ideal"), duration_s=5.0,
                    physics=Physics(release_impulse_n_s=(0.01, 0.0)))
    dv = np.array(kick.release.ab1.velocity_m_s) - np.array(base.release.ab1.velocity_m_s)
    np.testing.assert_allclose(dv, (0.01 / 11.0, 0.0), atol=1e-12)  # AB1 is 11 kg
    assert kick.momentum_error < 1e-9  # equal and opposite: the system keeps its momentum


def test_release_at_a_given_time(nps):
    r = launch(HopModel(nps), cmd(nps), servo=make_servo(nps, "ideal"), release_time_s=0.5)
    assert r.time_s == 0.5
    assert 45.0 < math.degrees(r.angle_rad) < 90.0


@pytest.mark.parametrize("springs", [{"grasp_spring": (300.0, 1.0)},
                                     {"grasp_spring": (300.0, 1.0), "q6_spring": (40.0, 0.3)}])
def test_compliant_grasp_rings_in_the_toss_and_keeps_momentum(nps, springs):
    """The grasp q5 as a spring: it moves during the toss, momentum stays exact, and a very stiff
    grasp flies as the rigid one does."""
    c0 = cmd(nps)
    rigid = simulate(HopModel(nps), c0, servo=make_servo(nps, "ideal"), duration_s=6.0)
    soft = simulate(HopModel(nps), c0, servo=make_servo(nps, "ideal"), duration_s=6.0, physics=Physics(**springs))
    assert soft.momentum_error < 1e-9
    toss = soft.columns["t"] < soft.release.time_s
    q5 = soft.columns["q5"][toss]
    assert np.ptp(q5) > 1e-4 and np.max(np.abs(rigid.columns["q5"][toss] - rigid.columns["q5"][0])) < 1e-12
    stiff = simulate(HopModel(nps), c0, servo=make_servo(nps, "ideal"), duration_s=6.0,
                     physics=Physics(grasp_spring=(1e5, 50.0)))
    for c in ("ab1_x", "ab1_y", "ab2_x", "ab2_y"):
        assert np.max(np.abs(stiff.columns[c] - rigid.columns[c])) < 2e-5, c
