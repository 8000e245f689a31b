"""The CasADi dynamics (hopplan.symbolic) against Pinocchio's own algorithms and the simulator."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from scipy.integrate import quad

from hopplan import model as chains
from hopplan import symbolic
from hopplan.commands import make_command
from hopplan.problem import load_problem
from hopplan.servo import make_servo
from hopplan.simulate import launch

PROBLEMS = sorted(Path(__file__).resolve().parents[1].glob("problems/*.toml"))
CHAINS = [
    (chains.LINKS, ("q4",)),  # the toss
    (chains.LINKS, ("q4", "q6")),  # the toss with a compliant AB2 joint
    (chains.VEHICLES["AB1"], ("q4",)),
    (chains.VEHICLES["AB2"], ()),
]
TOL = 1e-9


@pytest.fixture(scope="module", params=PROBLEMS, ids=lambda p: p.stem)
def problem(request):
    return load_problem(request.param)


def _states(nv: int, n: int = 5, seed: int = 7):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        q = rng.uniform(-math.pi, math.pi, nv)
        q[:2] = rng.uniform(-1.0, 1.0, 2)
        yield q, rng.uniform(-3.0, 3.0, nv), rng.uniform(-5.0, 5.0, nv)


@pytest.mark.parametrize(("links", "free"), CHAINS, ids=["toss", "toss+q6", "AB1", "AB2"])
def test_dynamics_equal_pinocchio(problem, links, free):
    ch = chains.HopModel(problem).chain(links, free)
    sym = symbolic.build(ch)
    data = ch.data()
    for q, v, tau in _states(ch.model.nv):
        qp = symbolic.pinocchio_configuration(q)
        M = pin.crba(ch.model, data, qp)
        M = np.triu(M) + np.triu(M, 1).T
        np.testing.assert_allclose(np.array(sym.mass_matrix(q)), M, rtol=0, atol=TOL)
        np.testing.assert_allclose(np.array(sym.nle(q, v)).ravel(), pin.nonLinearEffects(ch.model, data, qp, v),
                                   rtol=0, atol=TOL)
        a = pin.aba(ch.model, data, qp, v, tau)
        np.testing.assert_allclose(np.array(sym.aba(q, v, tau)).ravel(), a, rtol=TOL, atol=TOL)
        h = pin.computeCentroidalMomentum(ch.model, data, qp, v)
        p, L_G = sym.momentum(q, v)
        np.testing.assert_allclose(np.array(p).ravel(), h.linear[:2], rtol=0, atol=TOL)
        assert float(L_G) == pytest.approx(h.angular[2], abs=TOL)
        np.testing.assert_allclose(np.array(sym.com(q)).ravel(), data.com[0][:2], rtol=0, atol=TOL)


def test_masses_as_inputs_give_the_dynamics_of_a_model_with_those_masses(problem):
    """`build(chain, masses)`: one function for every mass (the predictor's, shared by a mass fit's
    models), equal to Pinocchio's of the model with those masses; a chain with a locked joint (whose
    link merges into its parent's body) is refused."""
    import casadi as ca

    model = chains.HopModel(problem)
    ch = model.chain(chains.LINKS, ("q4", "q5", "q6"))
    m = ca.SX.sym("m", len(ch.links))
    sym = symbolic.build(ch, m)
    heavier = model.with_mass("L3", 1.4 * model.mass["L3"]).with_mass("L1", 0.8 * model.mass["L1"])
    other = heavier.chain(chains.LINKS, ("q4", "q5", "q6"))
    masses = [heavier.mass[n] for n in ch.links]
    data = other.data()
    for q, v, tau in _states(ch.model.nv, n=3):
        qp = symbolic.pinocchio_configuration(q)
        np.testing.assert_allclose(np.array(sym.aba(q, v, tau, masses)).ravel(),
                                   pin.aba(other.model, data, qp, v, tau), rtol=TOL, atol=TOL)
        p, L_G = sym.momentum(q, v, masses)
        h = pin.computeCentroidalMomentum(other.model, data, qp, v)
        np.testing.assert_allclose(np.array(p).ravel(), h.linear[:2], rtol=0, atol=TOL)
        assert float(L_G) == pytest.approx(h.angular[2], abs=TOL)
    with pytest.raises(ValueError, match="every joint free"):
        symbolic.build(model.chain(chains.LINKS, ("q4",)), m)


def test_frames_equal_pinocchio(problem):
    ch = chains.HopModel(problem).chain(chains.LINKS, ("q4",))
    sym, data = symbolic.build(ch), ch.data()
    for q, v, _ in _states(ch.model.nv, n=3):
        qp = symbolic.pinocchio_configuration(q)
        pin.forwardKinematics(ch.model, data, qp, v)
        pin.updateFramePlacements(ch.model, data)
        rows = np.array(sym.frame(q, v))
        poses = chains.link_poses(ch, data, qp)
        for k, name in enumerate(ch.links):
            x, y, th = poses[name]
            assert rows[k, 0] == pytest.approx(x, abs=TOL)
            assert rows[k, 1] == pytest.approx(y, abs=TOL)
            assert math.remainder(rows[k, 2] - th, math.tau) == pytest.approx(0.0, abs=TOL)
            np.testing.assert_allclose(rows[k, 3:], chains.frame_velocity(ch, data, name), rtol=0, atol=TOL)


def test_toss_maps_zero_momentum_and_dynamics(problem):
    """Root rate keeps the momentum at zero; forward and inverse agree with Pinocchio's ABA."""
    maps = symbolic.toss_maps(chains.HopModel(problem))
    ch = maps.toss.chain
    data = ch.data()
    rng = np.random.default_rng(3)
    for _ in range(5):
        q4, q4d, tau = rng.uniform(-2, 1.5), rng.uniform(-2, 2), rng.uniform(-3, 3)
        vb = np.array(maps.root_rate(q4, q4d)).ravel()
        qp = chains.configuration(0.3, -0.2, rng.uniform(-3, 3), [q4])
        v = np.array([*vb, q4d])
        h = pin.computeCentroidalMomentum(ch.model, data, qp, v)
        assert np.abs(h.linear[:2]).max() < TOL and abs(h.angular[2]) < TOL
        a = pin.aba(ch.model, data, qp, v, np.array([0, 0, 0, tau]))
        assert float(maps.forward(q4, q4d, tau)) == pytest.approx(a[3], rel=TOL, abs=TOL)
        assert float(maps.inverse(q4, q4d, a[3])) == pytest.approx(tau, rel=TOL, abs=TOL)


def test_launch_map_matches_the_simulator(problem):
    """docs/physics.md: the launch is the configuration map at q4 times the rate (ideal servo)."""
    maps = symbolic.toss_maps(chains.HopModel(problem))
    d = problem.defaults.simulate
    start, release = math.radians(d.start_angle_deg), math.radians(d.release_angle_deg)
    cmd = make_command(problem, start, release, math.radians(d.release_rate_deg_s))
    rel = launch(chains.HopModel(problem), cmd, servo=make_servo(problem, "ideal"))
    # AB1's body turn at zero momentum is path independent: theta1 = theta0 + int spin(q4) dq4.
    turn = quad(lambda q: float(maps.root_rate(q, 1.0)[2]), start, rel.angle_rad, epsabs=1e-13)[0]
    theta1 = math.radians(problem.initial_pose.theta_deg) + turn
    v1, spin1, v2, spin2 = (np.array(x).ravel() for x in maps.launch(rel.angle_rad, rel.rate_rad_s, theta1))
    np.testing.assert_allclose(v1, rel.ab1.velocity_m_s, rtol=0, atol=1e-8)
    np.testing.assert_allclose(v2, rel.ab2.velocity_m_s, rtol=0, atol=1e-8)
    assert spin1[0] == pytest.approx(rel.ab1.spin_rad_s, abs=1e-7)
    assert spin2[0] == pytest.approx(rel.ab2.spin_rad_s, abs=1e-7)


@pytest.mark.parametrize("n", [1, 9, 600])
@pytest.mark.parametrize(("links", "joints"), [(chains.LINKS, ("q4", "q5", "q6")), (chains.VEHICLES["AB1"], ("q4",)),
                                               (chains.VEHICLES["AB2"], ("q6",))], ids=["stack", "AB1", "AB2"])
def test_kinematics_on_arrays_equal_pinocchio(problem, links, joints, n):
    """The predictor's kinematics (symbolic.kinematics_function on arrays of n points, across the
    map sizes) against Pinocchio: the link CoMs and their motion per unit rate of q4 and q6."""
    model = chains.HopModel(problem)
    ch = model.chain(links, joints)
    data = ch.data()
    x = np.random.default_rng(5).uniform(-2.0, 2.0, (len(joints), n))
    out = symbolic.kinematics_function(model, links)(x)
    nl = len(links)
    for k in range(n):
        q = chains.configuration(0.0, 0.0, 0.0, x[:, k])
        poses = chains.link_poses(ch, data, q)
        np.testing.assert_allclose(out[:2 * nl, k], np.ravel([poses[name][:2] for name in links]), rtol=0, atol=TOL)
        for i, j in enumerate(j for j in joints if j in symbolic.SHAPE_JOINTS):
            rate = np.zeros(ch.model.nv)
            rate[ch.joint_index(j)] = 1.0
            pin.forwardKinematics(ch.model, data, q, rate)
            pin.updateFramePlacements(ch.model, data)
            d = np.ravel([chains.frame_velocity(ch, data, name) for name in links])
            np.testing.assert_allclose(out[2 * nl + 3 * nl * i:2 * nl + 3 * nl * (i + 1), k], d, rtol=0, atol=TOL)
