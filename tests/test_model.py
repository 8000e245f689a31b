"""The chain built from the problem file reproduces docs/physics.md's check values."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from hopplan import model as M

LINK_COMS = {"L1": (0, 0), "L2": (0.2765, 0.0575), "L3": (0.2765, 0.2225), "L4": (0.2765, 0.4915)}


@pytest.fixture(scope="module")
def full(nps):
    return M.HopModel(nps).chain(M.LINKS, free=("q4", "q5", "q6"))


def check_q(q4=math.pi / 2):
    return M.configuration(0.0, 0.0, 0.0, [q4, 0.0, 0.0])


def test_link_coms_match_check_values(full):
    poses = M.link_poses(full, full.data(), check_q())
    for name, xy in LINK_COMS.items():
        np.testing.assert_allclose(poses[name][:2], xy, atol=1e-12)


def test_joints_match_check_values(nps, full):
    data = full.data()
    M.link_poses(full, data, check_q())
    arms = M.HopModel(nps).anchors
    np.testing.assert_allclose(M.point(full, data, "L1", arms["L1"][1]), (0.2765, -0.025), atol=1e-12)
    np.testing.assert_allclose(M.point(full, data, "L2", arms["L2"][1]), (0.2765, 0.14), atol=1e-12)
    np.testing.assert_allclose(M.point(full, data, "L3", arms["L3"][1]), (0.2765, 0.305), atol=1e-12)
    np.testing.assert_allclose(M.point(full, data, "L4", arms["L4"][0]), (0.2765, 0.305), atol=1e-12)


def test_system_com_matches_check_value(full):
    com = pin.centerOfMass(full.model, full.data(), check_q())
    np.testing.assert_allclose(com[:2], (0.15082, 0.23614), atol=5e-6)


def test_locked_joints_are_removed_not_sprung(nps):
    toss = M.HopModel(nps).chain()
    assert toss.model.nv == 4 and toss.joints == ("q4",)
    assert set(toss.locked) == {"q5", "q6"}
    assert M.HopModel(nps).chain(M.VEHICLES["AB2"], free=()).model.nv == 3


def test_reduced_toss_chain_has_same_geometry_and_mass(nps, full):
    toss = M.HopModel(nps).chain()
    a = M.link_poses(toss, toss.data(), M.configuration(0.1, -0.2, 0.3, [0.7]))
    b = M.link_poses(full, full.data(), M.configuration(0.1, -0.2, 0.3, [0.7, 0.0, 0.0]))
    for name in M.LINKS:
        np.testing.assert_allclose(a[name], b[name], atol=1e-12)
    assert toss.mass_kg == pytest.approx(22.0)
    assert sum(i.mass for i in toss.model.inertias) == pytest.approx(22.0)


def test_handoff_keeps_the_stack_momentum_and_adds_the_impulse(nps):
    """Each vehicle's momentum from its links' states: their sum is the stack's, and an impulse at the
    grasp changes AB1's momentum by it and AB2's by its opposite (angular: about each CoM)."""
    model = M.HopModel(nps)
    rng = np.random.default_rng(2)
    links = {n: rng.uniform(-1.0, 1.0, 6) for n in M.LINKS}
    free = M.handoff(model, links)
    p = sum(model.mass[n] * links[n][3:5] for n in M.LINKS)
    got = sum(model.vehicle_mass(v) * np.array(free[v].velocity) for v in M.VEHICLES)
    np.testing.assert_allclose(got, p, atol=1e-12)
    ang0 = sum(model.mass[n] * (links[n][0] * links[n][4] - links[n][1] * links[n][3]) + model.inertia[n] * links[n][5]
             for n in M.LINKS)
    ang = sum(free[v].spin_momentum + model.vehicle_mass(v) * (free[v].com[0] * free[v].velocity[1]
                                                            - free[v].com[1] * free[v].velocity[0])
            for v in M.VEHICLES)
    assert ang == pytest.approx(ang0, abs=1e-12)
    j, grasp = np.array([0.01, -0.02]), np.array([0.3, 0.1])
    kicked = M.handoff(model, links, j, grasp)
    for v, sign in (("AB1", 1.0), ("AB2", -1.0)):
        m, c = model.vehicle_mass(v), np.array(free[v].com)
        np.testing.assert_allclose(np.array(kicked[v].velocity) - free[v].velocity, sign * j / m, atol=1e-15)
        r = grasp - c
        assert kicked[v].spin_momentum - free[v].spin_momentum == pytest.approx(sign * (r[0] * j[1] - r[1] * j[0]))


def test_a_mass_changed_model_is_a_new_model_with_its_own_chains(nps):
    model = M.HopModel(nps)
    heavier = model.with_mass("L1", 12.0)
    assert heavier.mass["L1"] == 12.0 and model.mass["L1"] == nps.links.L1.mass_kg
    assert heavier.chain().mass_kg == pytest.approx(model.chain().mass_kg + 12.0 - model.mass["L1"])
    assert heavier.chain() is not model.chain() and model.chain() is model.chain()
