"""`hopplan export --urdf`: the URDF loads back in Pinocchio as the very model hopplan builds, and in
MuJoCo (when installed) as a free-floating hop with the same masses, inertias and mass matrix."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from typer.testing import CliRunner

from hopplan import model as chains
from hopplan.cli import build_app
from hopplan.problem import load_problem

PROBLEMS = sorted(Path(__file__).resolve().parents[1].glob("problems/*.toml"))


@pytest.fixture(scope="module", params=PROBLEMS, ids=lambda p: p.stem)
def exported(request, tmp_path_factory) -> tuple[chains.Chain, pin.Model, Path]:
    path = tmp_path_factory.mktemp("urdf") / f"{request.param.stem}.urdf"
    result = CliRunner().invoke(build_app(), ["export", str(request.param), "--urdf", str(path)])
    assert result.exit_code == 0, result.output
    assert str(path) in result.output
    problem = load_problem(request.param)
    loaded = pin.buildModelFromUrdf(str(path))  # the file carries its planar root
    return chains.HopModel(problem).chain(chains.LINKS, free=chains.JOINTS), loaded, path


def test_same_structure_masses_inertias_placements(exported) -> None:
    ours, theirs, _ = exported
    a, b = ours.model, theirs
    assert (b.nq, b.nv, b.njoints) == (a.nq, a.nv, a.njoints) == (7, 6, 5)
    assert list(b.names)[1:] == ["root", "q4", "q5", "q6"]
    for k in range(1, a.njoints):
        assert b.joints[k].shortname() == a.joints[k].shortname()
        assert b.parents[k] == a.parents[k]
        assert b.inertias[k].mass == pytest.approx(a.inertias[k].mass, abs=1e-15)
        np.testing.assert_allclose(b.inertias[k].lever, a.inertias[k].lever, atol=1e-15)
        np.testing.assert_allclose(b.inertias[k].inertia, a.inertias[k].inertia, atol=1e-15)
        np.testing.assert_allclose(b.jointPlacements[k].homogeneous, a.jointPlacements[k].homogeneous,
                                   atol=1e-15)


def test_same_dynamics_at_random_states(exported) -> None:
    ours, theirs, _ = exported
    da, db = ours.model.createData(), theirs.createData()
    rng = np.random.default_rng(6)
    for _ in range(20):
        q = pin.randomConfiguration(ours.model, -np.ones(7), np.ones(7))
        v, tau = rng.normal(size=6), rng.normal(size=6)
        np.testing.assert_allclose(pin.crba(theirs, db, q), pin.crba(ours.model, da, q), atol=1e-12)
        np.testing.assert_allclose(pin.aba(theirs, db, q, v, tau), pin.aba(ours.model, da, q, v, tau),
                                   rtol=1e-10, atol=1e-10)


def test_com_frames_sit_where_hopplans_link_frames_do(exported) -> None:
    ours, theirs, _ = exported
    da, db = ours.model.createData(), theirs.createData()
    q = pin.randomConfiguration(ours.model, -np.ones(7), np.ones(7))
    pin.framesForwardKinematics(ours.model, da, q)
    pin.framesForwardKinematics(theirs, db, q)
    for name, fid in ours.frame_ids.items():
        com = db.oMf[theirs.getFrameId(f"{name}_com")]
        np.testing.assert_allclose(com.homogeneous, da.oMf[fid].homogeneous, atol=1e-14)


def test_joint_limits_come_from_the_problem(exported) -> None:
    _, theirs, path = exported
    problem = load_problem(next(p for p in PROBLEMS if p.stem == path.stem))
    for name in chains.JOINTS:
        spec = getattr(problem.joints, name)
        i = theirs.joints[theirs.getJointId(name)].idx_q
        assert (theirs.lowerPositionLimit[i], theirs.upperPositionLimit[i]) == pytest.approx(
            (spec.lower, spec.upper))
    for name in chains.JOINTS:  # q4 the servo; q5 and q6 rated like it (test below), never zero
        iv = theirs.joints[theirs.getJointId(name)].idx_v
        assert theirs.effortLimit[iv] == pytest.approx(problem.servo.stall_torque_n_m)
        assert theirs.velocityLimit[iv] == pytest.approx(problem.servo.no_load_speed_rad_s)


def test_grasp_and_q6_hold_less_than_their_rating_at_stall(exported) -> None:
    """At rest, with q4 at its stall torque and q5, q6 held, the moments q5 and q6 carry stay below the
    effort the URDF writes for them, over q4's whole range (the rating's reason, io/urdf.py)."""
    ours, theirs, path = exported
    problem = load_problem(next(p for p in PROBLEMS if p.stem == path.stem))
    a, data = ours.model, ours.model.createData()
    j = problem.joints
    stall = problem.servo.stall_torque_n_m
    for q4 in np.linspace(j.q4.lower, j.q4.upper, 41):
        M = pin.crba(a, data, chains.configuration(0.0, 0.0, 0.0, (q4, j.q5.initial, j.q6.initial)))
        M = np.triu(M) + np.triu(M, 1).T
        # unknowns: root and q4 accelerations (q5, q6 held: zero) and the holding moments t5, t6
        A = np.hstack([M[:, :4], -np.eye(6)[:, 4:]])
        x = np.linalg.solve(A, stall * np.eye(6)[3])
        moments = np.abs(x[4:])
        assert moments.max() > 0.3 * stall  # they do carry the toss
        for name, moment in zip(("q5", "q6"), moments):
            assert moment < theirs.effortLimit[theirs.joints[theirs.getJointId(name)].idx_v]


@pytest.fixture
def mujoco_loaded(exported):
    mujoco = pytest.importorskip("mujoco")
    return mujoco, mujoco.MjModel.from_xml_path(str(exported[2]))


def test_mujoco_keeps_the_masses_inertias_and_a_free_planar_root(exported, mujoco_loaded) -> None:
    ours, _, path = exported
    mujoco, m = mujoco_loaded
    hop = chains.HopModel(load_problem(next(p for p in PROBLEMS if p.stem == path.stem)))
    for name in chains.LINKS:  # L1 is a body of its own, not fused into the world
        b = m.body(name)
        assert b.mass[0] == pytest.approx(hop.mass[name], rel=1e-12)
        np.testing.assert_allclose(b.inertia, [hop.inertia[name]] * 3, rtol=1e-12)
    assert m.body("L1").parentid[0] == 0 and m.body("L1").jntnum[0] == 3
    names = [m.joint(i).name for i in range(m.njnt)]
    assert names == ["root_TX", "root_TY", "root_RZ", "q4", "q5", "q6"]
    assert list(m.jnt_type) == [mujoco.mjtJoint.mjJNT_SLIDE] * 2 + [mujoco.mjtJoint.mjJNT_HINGE] * 4
    stall = hop.problem.servo.stall_torque_n_m
    for name in chains.JOINTS:  # the URDF effort becomes the joint's actuator force range
        np.testing.assert_allclose(m.jnt_actfrcrange[m.joint(name).id], [-stall, stall])
    # Same mass matrix as hopplan's chain (at heading 0, where Pinocchio's planar velocity is the table's)
    rng = np.random.default_rng(12)
    data, pdata = mujoco.MjData(m), ours.model.createData()
    for _ in range(10):
        x, y = rng.uniform(-1, 1, 2)
        joints = rng.uniform(-1, 1, 3)
        data.qpos[:] = [x, y, 0.0, *joints]
        mujoco.mj_forward(m, data)
        full = np.zeros((m.nv, m.nv))
        mujoco.mj_fullM(m, data, full)
        M = pin.crba(ours.model, pdata, chains.configuration(x, y, 0.0, joints))
        np.testing.assert_allclose(full, np.triu(M) + np.triu(M, 1).T, atol=1e-12)


def test_mujoco_hop_floats_and_keeps_its_momentum(mujoco_loaded) -> None:
    """A torque on q4 alone moves L1 (not welded) and leaves the hop's momentum zero (free, no outside force)."""
    mujoco, m = mujoco_loaded
    m.opt.integrator, m.opt.timestep = mujoco.mjtIntegrator.mjINT_RK4, 1e-3  # Euler drifts O(dt)
    data = mujoco.MjData(m)
    data.qpos[3] = 1.0
    mujoco.mj_forward(m, data)
    l1_start = data.xipos[m.body("L1").id].copy()
    data.qfrc_applied[3] = -2.0  # towards q4 = -120 deg, clear of the limit
    for _ in range(200):
        mujoco.mj_step(m, data)
    mujoco.mj_forward(m, data)
    mujoco.mj_subtreeVel(m, data)
    assert np.linalg.norm(data.xipos[m.body("L1").id] - l1_start) > 5e-3
    assert abs(data.qvel[2]) > 1.0 and abs(data.qvel[3]) > 1.0  # L1 turns, the arm swings
    np.testing.assert_allclose(m.body_subtreemass[0] * data.subtree_linvel[0], 0.0, atol=1e-6)  # [kg m/s]
    assert abs(data.subtree_angmom[0][2]) < 1e-6  # [N m s]
