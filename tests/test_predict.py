"""The fast predictor (hopplan.predict) against the reference simulator (hopplan.simulate)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
import pytest

from hopplan import model as hm
from hopplan import predict
from hopplan.commands import default_command
from hopplan.io.recording import POSE_COLUMNS
from hopplan.model import HopModel
from hopplan.problem import load_problem
from hopplan.scenario import Physics, Stack
from hopplan.servo import make_servo
from hopplan.simulate import simulate
from tests.conftest import NPS as PROBLEM
from tests.conftest import CommandProfile


def test_fast_predictor_matches_the_simulator() -> None:
    """Under every modelled field at once, the stack's 1 s rest included (the tilt carries it
    before the toss; drag on each vehicle turns it in the toss)."""
    p = load_problem(PROBLEM)
    cmd = default_command(p)
    stack = Stack(0.1, -0.2, 0.3, cmd.start_rad, 0.02, -0.03, rest_s=1.0)
    phys = Physics(accel_m_s2=(0.002, -0.001), drag_per_s=0.05, release_impulse_n_s=(0.01, -0.02),
                   release_delay_s=0.05)
    t = np.arange(-1.0, 5.0, 0.01)
    ref = simulate(HopModel(p), cmd, servo=make_servo(p, "ideal"), stack=stack, physics=phys,
                   release_time_s=cmd.release_time_s, times=t).columns
    fast = predict.predict(HopModel(p), stack, CommandProfile(cmd), t, cmd.release_time_s, phys)
    for c in POSE_COLUMNS:
        assert np.max(np.abs(fast[c] - ref[c])) < 1e-5, c
    rest = t < 0
    drift = np.hypot(ref["ab1_x"][rest] - 0.1, ref["ab1_y"][rest] + 0.2)
    assert drift[0] < 1e-15 and drift[-1] == pytest.approx(  # drag: 2 % less than the parabola
        0.5 * np.hypot(0.002, 0.001) * 0.99**2, rel=0.03)
    assert np.ptp(ref["ab1_theta"][rest]) < 1e-12  # the field does not turn it
    still = simulate(HopModel(p), cmd, servo=make_servo(p, "ideal"), physics=phys,
                     stack=dataclasses.replace(stack, rest_s=0.0), release_time_s=cmd.release_time_s,
                     times=t[~rest]).columns
    assert abs(still["ab1_theta"][-1] - ref["ab1_theta"][-1]) < 1e-7  # isotropic drag's couple: no matter how fast
    assert abs(ref["com_x"][-1] - still["com_x"][-1] - 0.002 * (5.0 - 0.01 + 0.5)) < 2e-3  # ~ a T_rest (t + T_rest/2)


@pytest.mark.parametrize("heavier", [None, ("L3", 1.3), ("L1", 0.9)])
def test_compliant_predictor_matches_the_simulator(heavier: tuple[str, float] | None) -> None:
    """Also for a model with one link's mass changed (as a mass fit makes them), which takes the
    compliant toss's and coast's functions of its parent, the masses their input."""
    p = load_problem(PROBLEM)
    cmd = default_command(p)
    stack = Stack(0.1, -0.2, 0.3, cmd.start_rad, 0.02, -0.03)
    phys = Physics(accel_m_s2=(0.002, -0.001), drag_per_s=0.05, release_impulse_n_s=(0.01, -0.02),
                   q6_spring=(8.0, 0.1))
    t = np.arange(0.0, 5.0, 0.01)
    profile = CommandProfile(cmd)
    profile.at = cmd.at
    parent = HopModel(p)
    model = parent
    if heavier is not None:
        predict.predict(parent, stack, profile, t, cmd.release_time_s, phys)
        model = parent.with_mass(heavier[0], parent.mass[heavier[0]] * heavier[1])
    ref = simulate(HopModel(model.problem), cmd, servo=make_servo(p, "ideal"), stack=stack, physics=phys,
                   release_time_s=cmd.release_time_s, times=t).columns
    assert np.ptp(ref["q6"]) > 0.05  # it rings
    fast = predict.predict(model, stack, profile, t, cmd.release_time_s, phys)
    for c in POSE_COLUMNS:
        assert np.max(np.abs(fast[c] - ref[c])) < (1e-4 if c.endswith("theta") else 1e-5), c
    assert predict._toss_step(model) is predict._toss_step(parent)


def test_gripper_latency_parts_the_vehicles_where_the_simulator_does(tmp_path) -> None:
    """[gripper] latency_s = 0.05: from the command's open instant (0.05 s before the end of its
    toss) the predictor parts the vehicles when the reference simulator does, at the release the
    command was made for: the same hop as the latency-free problem opened at that release."""
    late_path = tmp_path / "late.toml"
    late_path.write_text(PROBLEM.read_text().replace("[command]", "[gripper]\nlatency_s = 0.05\n\n[command]", 1))
    late, nominal = HopModel(load_problem(late_path)), HopModel(load_problem(PROBLEM))
    cmd, cmd0 = default_command(late.problem), default_command(nominal.problem)
    assert cmd.gripper_open_s == pytest.approx(cmd.release_time_s - 0.05)
    stack = Stack(0.1, -0.2, 0.3, cmd.start_rad, 0.02, -0.03)
    t = np.arange(0.0, 5.0, 0.01)
    ref = simulate(late, cmd, servo=make_servo(late.problem, "ideal"), stack=stack,
                   release_time_s=cmd.gripper_open_s, times=t).columns
    fast = predict.predict(late, stack, CommandProfile(cmd), t, cmd.gripper_open_s)
    planned = predict.predict(nominal, stack, CommandProfile(cmd0), t, cmd0.release_time_s)
    ignored = predict.predict(nominal, stack, CommandProfile(cmd0), t, cmd.gripper_open_s)
    for c in POSE_COLUMNS:
        assert np.max(np.abs(fast[c] - ref[c])) < 1e-5, c
        assert np.max(np.abs(fast[c] - planned[c])) < 1e-9, c
    # parting at the open command instead (the latency ignored) is another hop
    assert max(np.max(np.abs(ignored[c] - fast[c])) for c in POSE_COLUMNS) > 1e-3


@dataclasses.dataclass(frozen=True)
class _Windy(Physics):
    wind_m_s: float = 0.0  # a field the predictor has never heard of


def test_an_effect_it_does_not_model_is_refused_not_ignored() -> None:
    p = load_problem(PROBLEM)
    cmd = default_command(p)
    model = HopModel(p)
    args = (Stack.nominal(model, cmd.start_rad), CommandProfile(cmd), np.arange(0.0, 2.0, 0.01), cmd.release_time_s)
    assert np.all(np.isfinite(predict.predict(model, *args, _Windy())["ab1_x"]))  # at its default: nominal
    with pytest.raises(ValueError, match="wind_m_s"):
        predict.predict(model, *args, _Windy(wind_m_s=0.1))


def test_a_compliant_grasp_is_refused_not_ignored() -> None:
    """Physics.grasp_spring is not modelled by the predictor: it says so instead of predicting a rigid grasp."""
    p = load_problem(PROBLEM)
    cmd = default_command(p)
    with pytest.raises(ValueError, match="grasp_spring"):
        predict.predict(HopModel(p), Stack.nominal(HopModel(p), cmd.start_rad), CommandProfile(cmd),
                        np.arange(0.0, 2.0, 0.01), cmd.release_time_s, Physics(grasp_spring=(300.0, 1.0)))


@pytest.mark.parametrize(("links", "joints"), [(hm.LINKS, ("q4", "q5", "q6")), (hm.VEHICLES["AB1"], ("q4",)),
                                               (hm.VEHICLES["AB2"], ("q6",))], ids=["stack", "AB1", "AB2"])
def test_shapes_equal_pinocchio(links, joints) -> None:
    """predict.shape against Pinocchio's centroidal quantities: the link CoMs from the chain's CoM,
    the inertia about it, and each moving joint's coupling (angular momentum per unit rate)."""
    model = HopModel(load_problem(PROBLEM)).with_mass("L3", 1.7)  # a changed model: its own masses
    ch = model.chain(links, joints)
    data = ch.data()
    x = np.random.default_rng(8).uniform(-2.0, 2.0, (len(joints), 7))
    sh = predict.shape(model, links, *x)
    for k in range(x.shape[1]):
        q = hm.configuration(0.0, 0.0, 0.0, x[:, k])
        com = pin.centerOfMass(ch.model, data, q)[:2]
        np.testing.assert_allclose(sh.com[k], com, atol=1e-12)
        poses = hm.link_poses(ch, data, q)
        for name in links:
            np.testing.assert_allclose(sh.rel[name][k], np.array(poses[name][:2]) - com, atol=1e-12)
        spin = np.zeros(ch.model.nv)
        spin[2] = 1.0
        assert sh.inertia[k] == pytest.approx(pin.computeCentroidalMomentum(ch.model, data, q, spin).angular[2])
        for j in sh.coupling:
            rate = np.zeros(ch.model.nv)
            rate[ch.joint_index(j)] = 1.0
            h = pin.computeCentroidalMomentum(ch.model, data, q, rate)
            assert sh.coupling[j][k] == pytest.approx(h.angular[2], abs=1e-12)


def test_a_q6_rate_offset_at_separation_moves_momentum_between_the_vehicles() -> None:
    """The ringing nuisance's q6' is the stack's at separation, so the momenta follow from it: after
    the ringing has died out AB2 spins otherwise and AB1 the other way (it once was added to AB2
    after the split, its momentum kept: a release state whose momenta did not follow from it)."""
    p = load_problem(PROBLEM)
    cmd = default_command(p)
    stack = Stack(0.1, -0.2, 0.3, cmd.start_rad, 0.02, -0.03)
    phys = Physics(q6_spring=(20.0, 0.3))
    t = np.arange(0.0, 6.0, 0.01)
    late = t > 4.0
    profile = CommandProfile(cmd)
    profile.at = cmd.at
    spins = {}
    for rate in (0.0, 0.05):
        out = predict.predict(HopModel(p), stack, profile, t, cmd.release_time_s, phys, ringing_offset=(0.0, rate))
        spins[rate] = [np.polyfit(t[late], out[c][late], 1)[0] for c in ("ab1_theta", "ab2_theta")]
    d1, d2 = np.subtract(spins[0.05], spins[0.0])
    assert abs(d2) > 1e-3 * abs(spins[0.0][1]) and d1 * d2 < 0


def test_the_compliant_toss_converges_where_the_replayed_rate_steps(monkeypatch) -> None:
    """A replay's two sides are smoothed apart at the separation, so its rate may step there. The
    toss's q6 is integrated in its momentum (Routh), which needs no q4'' and stays continuous:
    halving the Runge-Kutta step twice moves no pose by more than a micrometre or microradian (an
    acceleration taken from the rate's step would kick q6 by what the grid makes of it)."""
    from hopplan.diagnose.replay import Replay

    p = load_problem(PROBLEM)
    cmd = default_command(p)
    t_sep = cmd.release_time_s + p.gripper.latency_s
    tj = np.arange(0.0, 6.0, 0.005)
    q = np.array([cmd.at(x)[0] for x in tj])
    before, after = tj <= t_sep, tj >= t_sep
    profile = Replay.from_pieces([(tj[before], q[before]), (tj[after], q[after] + 0.01 * (tj[after] - t_sep))],
                                 [t_sep])
    assert profile.values(np.array([t_sep]))[1][0] - profile.values(np.array([t_sep - 1e-9]))[1][0] > 0.009
    stack = Stack(0.1, -0.2, 0.3, cmd.start_rad, 0.02, -0.03)
    t = np.arange(0.0, 6.0, 0.01)
    poses = {}
    for step in (predict.RK_STEP_S, predict.RK_STEP_S / 4):
        monkeypatch.setattr(predict, "RK_STEP_S", step)
        poses[step] = predict.predict(HopModel(p), stack, profile, t, cmd.release_time_s,
                                      Physics(q6_spring=(200.0, 0.5)))
    coarse, fine = poses.values()
    for c in POSE_COLUMNS:
        assert np.max(np.abs(coarse[c] - fine[c])) < 1e-6, c
