"""`hopplan export --urdf`: the URDF loads back in Pinocchio as the very model hopplan builds."""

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
    loaded = pin.buildModelFromUrdf(str(path), pin.JointModelPlanar())
    return chains.HopModel(problem).chain(chains.LINKS, free=chains.JOINTS), loaded, path


def test_same_structure_masses_inertias_placements(exported) -> None:
    ours, theirs, _ = exported
    a, b = ours.model, theirs
    assert (b.nq, b.nv, b.njoints) == (a.nq, a.nv, a.njoints) == (7, 6, 5)
    assert list(b.names)[2:] == ["q4", "q5", "q6"]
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
    iv = theirs.joints[theirs.getJointId("q4")].idx_v
    assert theirs.effortLimit[iv] == pytest.approx(problem.servo.stall_torque_n_m)
    assert theirs.velocityLimit[iv] == pytest.approx(problem.servo.no_load_speed_rad_s)


def test_bad_problem_and_unwritable_target_exit_2(tmp_path) -> None:
    runner = CliRunner()
    args = ["export", str(tmp_path / "none.toml"), "--urdf", str(tmp_path / "x.urdf")]
    result = runner.invoke(build_app(), args)
    assert result.exit_code == 2
    assert "none.toml: no such problem file" in result.output
    blocker = tmp_path / "file"
    blocker.write_text("")
    target = blocker / "x.urdf"  # a folder that is a file
    result = runner.invoke(build_app(), ["export", str(PROBLEMS[0]), "--urdf", str(target)])
    assert result.exit_code == 2
    assert f"--urdf {target}: {blocker} is a file, not a folder" in result.output
    assert not target.exists()
