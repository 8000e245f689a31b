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
