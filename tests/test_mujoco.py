"""The MuJoCo engine and `export --mjcf`: the same hop as the reference simulator, effects as physics,
recordings that `hopplan diagnose` reads."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

mujoco = pytest.importorskip("mujoco", reason="MuJoCo is not installed (pip install 'hopplan[validation]')")

from hopplan.cli import build_app  # noqa: E402
from hopplan.commands import default_command  # noqa: E402
from hopplan.engines import mujoco as engine  # noqa: E402
from hopplan.io.recording import read_recording, write_recording  # noqa: E402
from hopplan.model import LINKS, HopModel, configuration, link_poses  # noqa: E402
from hopplan.problem import load_problem  # noqa: E402
from hopplan.scenario import Physics  # noqa: E402
from hopplan.simulate import simulate  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
PROBLEMS = sorted(ROOT.glob("problems/*.toml"))
NPS = ROOT / "problems" / "nps_fss_s3.toml"
runner = CliRunner()


@pytest.fixture(scope="module", params=PROBLEMS, ids=lambda p: p.stem)
def exported(request, tmp_path_factory) -> tuple[HopModel, mujoco.MjModel]:
    path = tmp_path_factory.mktemp("mjcf") / f"{request.param.stem}.xml"
    r = runner.invoke(build_app(), ["export", str(request.param), "--mjcf", str(path)])
    assert r.exit_code == 0, r.output
    assert str(path) in r.output
    return HopModel(load_problem(request.param)), mujoco.MjModel.from_xml_path(str(path))


def test_mjcf_masses_inertias_joints_from_the_model(exported) -> None:
    model, m = exported
    for link in LINKS:
        b = m.body(link)
        assert b.mass[0] == model.mass[link]
        np.testing.assert_array_equal(b.inertia, [model.inertia[link]] * 3)
        np.testing.assert_array_equal(b.ipos, 0.0)  # the body frame is the link's CoM frame
    assert [m.joint(k).name for k in range(m.njnt)] == ["x1", "y1", "th1", "q4", "x4", "y4", "th4", "q6"]
    q4 = model.problem.joints.q4
    assert m.jnt_limited[m.joint("q4").id] and tuple(m.jnt_range[m.joint("q4").id]) == (q4.lower, q4.upper)
    assert m.eq_active0[m.equality("grasp").id] and m.eq_active0[m.equality("q6_hold").id]
    assert m.actuator("q4_servo").ctrlrange[1] == model.problem.servo.stall_torque_n_m


def test_mjcf_start_keyframe_is_the_stack_hopplan_builds(exported) -> None:
    """At the keyframe every body sits where hopplan's chain puts that link's CoM, and the weld holds."""
    model, m = exported
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key("start").id)
    mujoco.mj_forward(m, d)
    p, j = model.problem, model.problem.joints
    ch = model.chain(LINKS, free=("q4", "q5", "q6"))
    poses = link_poses(ch, ch.data(), configuration(p.initial_pose.x_m, p.initial_pose.y_m,
                                                    math.radians(p.initial_pose.theta_deg),
                                                    [j.q4.initial, j.q5.initial, j.q6.initial]))
    for link in LINKS:
        x, y, th = poses[link]
        np.testing.assert_allclose(d.body(link).xipos[:2], (x, y), atol=1e-12)
        xmat = d.body(link).xmat.reshape(3, 3)
        assert math.atan2(xmat[1, 0], xmat[0, 0]) == pytest.approx(th, abs=1e-12)
    assert np.abs(d.efc_pos).max() < 1e-12  # the weld and the q6 hold are satisfied


def test_mjcf_is_a_free_floating_hop(exported) -> None:
    """Loaded as written, a constant servo torque turns the stack about its CoM and the CoM stays put."""
    _, m = exported
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key("start").id)
    mujoco.mj_forward(m, d)
    com0 = d.subtree_com[0].copy()
    d.ctrl[0] = 1.0
    for _ in range(300):
        mujoco.mj_step(m, d)
    mujoco.mj_forward(m, d)
    assert abs(d.qvel[2]) > 1e-3  # it moves
    np.testing.assert_allclose(d.subtree_com[0], com0, atol=1e-9)


def test_export_needs_a_format(tmp_path: Path) -> None:
    r = runner.invoke(build_app(), ["export", str(NPS)])
    assert r.exit_code == 2 and "--mjcf" in r.output


@pytest.fixture(scope="module", params=PROBLEMS, ids=lambda p: p.stem)
def nominal(request) -> tuple[HopModel, object, engine.Flight]:
    model = HopModel(load_problem(request.param))
    command = default_command(model.problem)
    ref = simulate(model, command, duration_s=6.0)
    return model, ref, engine.fly(model, command, rest_s=0.0, duration_s=6.0)


def test_engine_conserves_momentum(nominal) -> None:
    """No external force: the engine's linear and angular momentum stay zero (measured 1e-8 of the peak)."""
    model, _, flight = nominal
    h = flight.momentum()
    peak_p = max(model.vehicle_mass(v) * np.hypot(*getattr(flight, v.lower()).velocity_m_s) for v in ("AB1", "AB2"))
    assert np.abs(h[:, :2]).max() < 1e-6 * peak_p
    assert np.abs(h[:, 2]).max() < 1e-6 * abs(h[:, 2]).max(initial=1.0)


def test_engine_launches_as_the_reference_simulator(nominal) -> None:
    """Same PD servo, same release angle: launch velocities agree within 1e-4 (measured 4e-7 NPS,
    7e-8 Ames), spins within 1e-4 of AB1's, poses over 6 s within 0.05 mm and 0.5 mrad (measured 4 um,
    2.5e-5 rad over 20 s)."""
    _, ref, flight = nominal
    r = ref.release
    assert flight.release_time_s == pytest.approx(r.time_s, abs=1e-6)
    for ours, theirs in ((flight.ab1, r.ab1), (flight.ab2, r.ab2)):
        err = np.hypot(*np.subtract(ours.velocity_m_s, theirs.velocity_m_s))
        assert err < 1e-4 * theirs.speed_m_s
        assert ours.spin_rad_s == pytest.approx(theirs.spin_rad_s, abs=1e-4 * abs(r.ab1.spin_rad_s))
    c = ref.columns
    for name in ("ab1_x", "ab1_y", "ab2_x", "ab2_y"):
        assert np.abs(flight.column(name, c["t"]) - c[name]).max() < 5e-5, name
    for name in ("ab1_theta", "ab2_theta", "q4"):
        assert np.abs(flight.column(name, c["t"]) - c[name]).max() < 5e-4, name


@pytest.fixture(scope="module")
def nps() -> tuple[HopModel, object]:
    model = HopModel(load_problem(NPS))
    return model, default_command(model.problem)


def _effect(model: HopModel, *specs: str) -> engine.World:
    return engine.world_of([engine.parse_effect(s, model) for s in specs])


def _com(flight: engine.Flight, k: int, body: str = "world") -> tuple[np.ndarray, np.ndarray]:
    """CoM position and velocity (x, y) of a vehicle's tree (body L1 or L4) or of all, at step k."""
    m, d = flight.mj_model, mujoco.MjData(flight.mj_model)
    d.qpos[:], d.qvel[:] = flight.qpos[k], flight.qvel[k]
    mujoco.mj_forward(m, d)
    mujoco.mj_subtreeVel(m, d)
    b = m.body(body).id
    return d.subtree_com[b][:2].copy(), d.subtree_linvel[b][:2].copy()


def test_tilt_acts_from_the_start(nps) -> None:
    """The stack slides on the tilted table in the rest segment too: the system CoM goes as a t^2 / 2."""
    model, command = nps
    tilted = engine.fly(model, command, _effect(model, "table_tilt=ax:0.002,ay:-0.001"), duration_s=3.0)
    level = engine.fly(model, command, duration_s=3.0)
    assert tilted.t[-1] == pytest.approx(4.0)
    for k in (1000, len(tilted.t) - 1):  # the end of the rest, the end of the run
        np.testing.assert_allclose(_com(tilted, k)[0] - _com(level, k)[0],
                                   0.5 * np.array([0.002, -0.001]) * tilted.t[k] ** 2, rtol=1e-6)


def test_release_effects_in_the_engine(nps) -> None:
    """A late weld separates later; an impulse changes each vehicle's momentum by J; drag slows a vehicle."""
    model, command = nps
    base = engine.fly(model, command, duration_s=2.0)
    late = engine.fly(model, command, _effect(model, "release_delay=dt:0.05"), duration_s=2.0)
    assert late.separation_time_s - late.release_time_s == pytest.approx(0.05, abs=1e-9)
    assert late.release_time_s == pytest.approx(base.release_time_s, abs=1e-9)
    kicked = engine.fly(model, command, _effect(model, "release_impulse=jx:0.01,jy:-0.02"), duration_s=2.0)
    after = int(np.flatnonzero(kicked.t > kicked.separation_time_s + 0.1)[0])
    for body, vehicle, sign in (("L1", "AB1", 1.0), ("L4", "AB2", -1.0)):
        dp = model.vehicle_mass(vehicle) * (_com(kicked, after, body)[1] - _com(base, after, body)[1])
        np.testing.assert_allclose(dp, sign * np.array([0.01, -0.02]), atol=2e-5)
    dragged = engine.fly(model, command, _effect(model, "drag=c:0.2"), duration_s=2.0)
    end = len(dragged.t) - 1
    for body in ("L1", "L4"):
        v0, v1 = (np.hypot(*_com(dragged, k, body)[1]) for k in (after, end))
        assert v1 / v0 == pytest.approx(math.exp(-0.2 * (dragged.t[end] - dragged.t[after])), rel=1e-4)


def test_mass_and_compliance_change_the_engine(nps) -> None:
    model, command = nps
    m, _ = engine.build(model, _effect(model, "mass_error=vehicle:AB2,mass_kg:11.5"), command.start_rad)
    assert m.body("L4").mass[0] == 11.5 and m.body("L4").inertia[2] == model.inertia["L4"]
    soft = engine.fly(model, command, _effect(model, "coupling_compliance=k:20,c:0.1"), rest_s=0.0, duration_s=2.0)
    rigid = engine.fly(model, command, rest_s=0.0, duration_s=2.0)
    assert np.ptp(soft.qpos[:, 7]) > 1e-3 and np.ptp(rigid.qpos[:, 7]) < 1e-4  # rings; held (softly: 7e-6)


def test_a_soft_weld_lets_the_grasp_give(nps) -> None:
    """soft_weld=time_constant_s:0.02 (MuJoCo's default): the welds give under the toss's load, hundreds
    of times as far as the stiff ones let them; the momenta stay conserved."""
    model, command = nps
    gap = {}
    for tc in (None, 0.02):
        world = engine.World() if tc is None else _effect(model, f"soft_weld=time_constant_s:{tc}")
        flight = engine.fly(model, command, world, rest_s=0.0, duration_s=2.5)
        m, d = engine.build(model, world, command.start_rad)
        before = flight.t < flight.separation_time_s
        gap[tc] = max(_weld_gap(m, d, q, v) for q, v in zip(flight.qpos[before], flight.qvel[before], strict=True))
        np.testing.assert_allclose(flight.momentum()[-1, :2], 0.0, atol=1e-9)
    assert gap[0.02] > 300.0 * gap[None] and gap[0.02] > 1e-4  # 5.6e-4 against 7e-7


def _weld_gap(m, d, qpos: np.ndarray, qvel: np.ndarray) -> float:
    """How far the welds (grasp, q6 hold) are from holding: their largest constraint violation."""
    d.qpos[:], d.qvel[:] = qpos, qvel
    mujoco.mj_forward(m, d)
    return float(np.max(np.abs(d.efc_pos[d.efc_type == mujoco.mjtConstraint.mjCNSTR_EQUALITY]))) if d.nefc else 0.0


def test_a_q6_spring_leaves_the_momenta_the_reference_simulator_gives(nps) -> None:
    """The weld is as stiff as MuJoCo allows at the engine's step: a softer one is a compliance in
    series with the q6 spring, which gives its state back to the vehicles at separation (with the
    exported file's 2 ms weld AB2 left 1.5e-3 faster than the reference simulator; now 6e-4)."""
    model, command = nps
    spring = (36.0, 0.23)
    ref = simulate(model, command, physics=Physics(q6_spring=spring), duration_s=4.0, output_rate_hz=200.0)
    flight = engine.fly(model, command, _effect(model, f"coupling_compliance=k:{spring[0]},c:{spring[1]}"),
                        rest_s=0.0, duration_s=4.0)
    t = ref.columns["t"]
    late = t > ref.release.separation_time_s + 1.0  # the ringing has died out
    spin = [np.polyfit(t[late], x[late], 1)[0] for x in (flight.column("ab2_theta", t), ref.columns["ab2_theta"])]
    assert spin[0] == pytest.approx(spin[1], rel=1e-3)


def test_the_replay_follows_a_q6_springs_ringing_of_the_joint(nps, tmp_path: Path) -> None:
    """The spring's reaction rings AB1's servo in the toss (q4 0.4 deg off what the command's tracker
    gives, at k = 25.9 N m/rad); q4 sampled exactly at 52 Hz is replayed through it within 0.01 deg
    (measured 2e-3). One smoothing spline across the separation, where the unloaded arm's fast
    transient is not resolved, took that transient for noise and replayed the ringing as a line."""
    from hopplan.diagnose.prepare import prepare

    model, command = nps
    world = _effect(model, "coupling_compliance=k:25.9,c:0.477")
    flight = engine.fly(model, command, world, duration_s=4.0)
    instants = np.arange(0.0, flight.t[-1], 1.0 / 52.4)
    write_recording(tmp_path / "spring.csv", {"t": instants, **engine.exact_columns(command, flight, world, instants)},
                    engine.header(model, flight))
    prep = prepare(read_recording(tmp_path / "spring.csv"), model)
    t = np.arange(prep.toss_start_s, flight.separation_time_s, 1e-3)
    replayed = prep.replay.values(t - prep.toss_start_s)[0]
    assert np.degrees(np.abs(replayed - flight.column("q4", t)).max()) < 0.01


def _quiet_recording(model: HopModel, command, world: engine.World, path: Path) -> engine.Flight:
    """A 4 s flight at 62.5 Hz, poses almost noise-free (0.02 mm, 2e-4 rad), the encoder quantised."""
    flight = engine.fly(model, command, world, duration_s=4.0)
    quiet = engine.Measurement(rate_hz=62.5, position_noise_m=2e-5, angle_noise_rad=2e-4)
    write_recording(path, engine.measure(model, command, flight, world, quiet, seed=1), engine.header(model, flight))
    return flight


def test_a_still_joint_is_replayed_where_its_servo_holds_it_not_at_its_encoder_level(nps, tmp_path: Path) -> None:
    """At rest the encoder reads one level, 0.42 mrad off the 90 deg the servo holds (a step is 1.54
    mrad). Replayed as read, the joint kept that offset into the toss's slow first 0.1 s, a lag of
    the joint against the poses (a nominal flight's time offset was fitted at -0.59 ms). Each still
    reading is taken where the command's tracker puts it inside its cell: the rest within 0.1 mrad."""
    from hopplan.diagnose.prepare import prepare

    model, command = nps
    flight = _quiet_recording(model, command, engine.World(), tmp_path / "nominal.csv")
    rec = read_recording(tmp_path / "nominal.csv")
    prep = prepare(rec, model)
    rest = rec.t < prep.toss_start_s
    assert np.abs(rec.columns["q4"][rest] - flight.column("q4", rec.t[rest])).min() > 3e-4  # read off
    replayed = prep.replay.values(rec.t[rest] - prep.toss_start_s)[0]
    assert np.abs(replayed - flight.column("q4", rec.t[rest])).max() < 1e-4


def test_a_time_offset_is_fitted_within_3_percent_on_quiet_poses(nps, tmp_path: Path) -> None:
    """The joint columns 12 ms late, the poses almost noise-free: the offset is fitted within 3 %
    (measured +0.8 %; -5.5 % while the encoder's still readings were replayed as read)."""
    from hopplan.diagnose.effects import TIME_OFFSET
    from hopplan.diagnose.fit import Hypothesis, fit
    from hopplan.diagnose.prepare import prepare

    model, command = nps
    _quiet_recording(model, command, _effect(model, "time_offset=dt:0.012"), tmp_path / "late.csv")
    prep = prepare(read_recording(tmp_path / "late.csv"), model)
    f = fit(prep, Hypothesis((TIME_OFFSET.bounded(model),)))
    assert f.values["time_offset"]["dt"] == pytest.approx(0.012, rel=0.03)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_a_jittering_command_column_is_flown_at_its_rate_and_start(nps, tmp_path: Path, seed: int) -> None:
    """Only q4_cmd recorded, its stamps jittering 0.7 ms at 80 Hz: the command is remade at the rate
    and start that fit the whole column, and flown through the servo model within 0.01 deg of the
    engine's joint. Read at the release from the smoothed column, the rate was 0.4-1.3 % off, and
    the joint 0.19 deg off by the release: a time offset or an impulse for the poses to explain."""
    from hopplan.diagnose.prepare import prepare

    model, command = nps
    world = engine.World()
    flight = engine.fly(model, command, world, duration_s=4.0)
    jitter = engine.Measurement(rate_hz=80.0, jitter_s=7e-4, position_noise_m=5e-4, angle_noise_rad=0.006)
    cols = engine.measure(model, command, flight, world, jitter, seed=seed)
    write_recording(tmp_path / "r.csv", {k: v for k, v in cols.items() if k != "q4"}, engine.header(model, flight))
    prep = prepare(read_recording(tmp_path / "r.csv"), model)
    assert prep.joint_source == "q4_cmd"
    t = np.arange(prep.toss_start_s, flight.release_time_s + 1.0, 0.01)
    assert np.degrees(np.abs(prep.joint.values(t)[0] - flight.column("q4", t))).max() < 0.01


def test_synth_engine_mujoco_measures_like_a_testbed(tmp_path: Path) -> None:
    out = tmp_path / "mj.csv"
    r = runner.invoke(build_app(), ["synth", str(NPS), "--engine", "mujoco", "--effect", "time_offset=dt:0.05",
                                    "--seed", "4", "--out", str(out), "--duration", "3",
                                    "--measure", "rate_hz:62.5,jitter_ms:1,drop:0.05,position_mm:2,angle_rad:0.01"])
    assert r.exit_code == 0, r.output
    rec = read_recording(out)
    t = rec.t
    assert rec.meta["problem"] == "nps_fss_s3" and "time_offset" not in out.read_text()
    assert 1.0 < float(rec.meta["release_time"]) < t[-1]
    dt = np.diff(t)
    assert np.all(np.abs(dt - 0.016) <= 0.002 + 1e-9) and np.std(dt) > 2e-4  # 62.5 Hz, stamps jitter
    for name in ("ab1_x", "ab2_theta", "q4"):
        assert 0.01 < np.mean(np.isnan(rec.columns[name])) < 0.1, name
    rest = t < 0.95
    assert np.nanstd(rec.columns["ab1_x"][rest]) == pytest.approx(2e-3, rel=0.25)
    assert np.nanstd(rec.columns["ab1_theta"][rest]) == pytest.approx(0.01, rel=0.25)
    k = rec.columns["q4"][np.isfinite(rec.columns["q4"])] / math.radians(0.088)
    np.testing.assert_allclose(k, np.round(k), atol=1e-6)
    # The joint columns are 50 ms late: the command starts to move 50 ms after the toss start.
    moving = t[np.abs(rec.columns["q4_cmd"] - rec.columns["q4_cmd"][0]) > 1e-9][0]
    assert 1.05 <= moving <= 1.05 + 0.016 + 0.002


@pytest.mark.parametrize(("args", "words"), [
    (["--engine", "mujo"], "choose one of hopplan, mujoco"),
    (["--engine", "mujoco", "--effect", "servo_slowdown=gain:3,max_rate:1"], "no such effect"),
    (["--engine", "mujoco", "--effect", "servo_gains=kp:1"], "servo_gains=kp:KP,kd:KD"),
    (["--engine", "mujoco", "--measure", "rate_hz:5000"], "1 to 1000 Hz"),
    (["--engine", "mujoco", "--measure", "speed:3"], "unknown key"),
    (["--measure", "rate_hz:50"], "--measure is for --engine mujoco"),
    (["--engine", "mujoco", "--duration", "1e9"], "at most 600 s"),
    (["--engine", "mujoco", "--duration", "0.2"], "never reached the release angle"),
    (["--engine", "mujoco", "--seed", "-1"], "a seed of 0 or more"),
])
def test_synth_engine_bad_options_exit_2(tmp_path: Path, args: list[str], words: str) -> None:
    out = tmp_path / "x.csv"
    r = runner.invoke(build_app(), ["synth", str(NPS), "--out", str(out), *args])
    assert r.exit_code == 2, r.output
    assert words in r.output
    assert not out.exists()


def _diagnose(folder: Path, *effects: str, seed: int, measure: str | None = None, duration_s: float = 8.0,
              flown: Path = NPS) -> dict:
    """`hopplan synth --engine mujoco` (8 s after the rest; `flown`: a problem file of NPS's vehicles,
    its command) then `hopplan diagnose --json`, as a user would."""
    rec, js = folder / "rec.csv", folder / "d.json"
    args = ["synth", str(flown), "--engine", "mujoco", "--seed", str(seed), "--out", str(rec), "--duration",
            f"{duration_s:g}"]
    args += [x for e in effects for x in ("--effect", e)] + (["--measure", measure] if measure else [])
    r = runner.invoke(build_app(), args)
    assert r.exit_code == 0, r.output
    r = runner.invoke(build_app(), ["diagnose", str(rec), "--out", str(folder / "o"), "--json", str(js)])
    assert r.exit_code == 0, r.output
    return json.loads(js.read_text())


@pytest.mark.parametrize(("measure", "seed", "duration_s"), [
    (None, 21, 8.0), ("rate_hz:62.5,jitter_ms:1,drop:0.02,position_mm:1", 21, 8.0),
    # the stack as its rest shows it leaves ab1_x 0.35 noise levels low over the coast, and one
    # window mean out of the band (called unexplained); as the nominal fit places it, within
    ("rate_hz:75,jitter_ms:0.5,drop:0.01,position_mm:1,angle_rad:0.005", 5, 10.0)])
def test_a_nominal_mujoco_recording_names_nothing(tmp_path: Path, measure: str | None, seed: int,
                                                  duration_s: float) -> None:
    d = _diagnose(tmp_path, seed=seed, measure=measure, duration_s=duration_s)
    assert d["verdict_kind"] == "nominal", d["verdict"]


def test_a_well_damped_q6_spring_is_named_not_its_look_alike(tmp_path: Path) -> None:
    """Its ringing dies within a fraction of a second, below AB2's heading noise; what lasts is the
    momentum split it changed, as a release impulse's would: the spring is fitted where the search
    chose such a look-alike, and named where it explains the recording better (it once was not
    fitted at all: 2 of 4 fresh engine recordings were named a release impulse)."""
    d = _diagnose(tmp_path, "coupling_compliance=k:29.4,c:0.376", seed=9701, duration_s=10.0,
                  measure="rate_hz:92.3,jitter_ms:0.07,drop:0.019,position_mm:1.41,angle_rad:0.0078")
    assert [e["name"] for e in d["effects"]] == ["coupling_compliance"], d["verdict"]


def test_a_spring_that_loads_the_servo_off_its_tracker_is_named(tmp_path: Path) -> None:
    """Released at 60 deg/s (the problem's 30 doubled), the spring's load takes the engine's PD servo
    0.1 deg RMS off the linear tracker of its command, above q4's one-step tolerance. No hop effect
    changes that prediction (the hop replays the measured q4), so it is the servo's own test, said
    beside the verdict: the spring, which explains every pose within its noise, is named (it was an
    unexplained mismatch in q4)."""
    flown = tmp_path / "nps_fss_s3.toml"
    flown.write_text(NPS.read_text().replace("release_rate_deg_s = 30.0", "release_rate_deg_s = 60.0"))
    assert "release_rate_deg_s = 60.0" in flown.read_text()  # the problem file's nominal rate, doubled
    d = _diagnose(tmp_path, "coupling_compliance=k:20,c:0.2", seed=3, duration_s=10.0, flown=flown,
                  measure="rate_hz:75,jitter_ms:0.5,drop:0.01,position_mm:1,angle_rad:0.005")
    assert [e["name"] for e in d["effects"]] == ["coupling_compliance"], d["verdict"]
    k = d["effects"][0]["params"]["k"]
    assert abs(k / 20.0 - 1.0) < 0.15, k
    q4 = d["assessment"]["noise_test"]["best"]["channels"]["q4"]
    assert q4["apart"] and not q4["consistent"] and "fitted linear tracker" in d["verdict"], q4


def test_a_soft_spring_with_only_the_command_recorded_is_fitted_with_the_servo_under_its_load(tmp_path: Path) -> None:
    """Only q4_cmd recorded, the joint flown through the servo model: a soft q6 spring (k 7.3) loads
    the engine's servo 0.1-0.4 deg off the joint the servo model flies without it, and the spring
    the first search finds takes that up in its damping (+33 %). Searched again with the servo
    flown under that spring, its k and c come out within 15 % (measured -0.7 %, -0.7 %)."""
    model = HopModel(load_problem(NPS))
    spring = engine.parse_effect("coupling_compliance=k:7.27,c:0.106", model)
    measured = engine.Measurement(rate_hz=77.1, jitter_s=2.7e-4, drop_fraction=0.009, position_noise_m=1.38e-3,
                                  angle_noise_rad=0.0065)
    cols, meta = engine.synthesize(model, [spring], 9700, duration_s=4.0, measurement=measured)
    rec, js = tmp_path / "rec.csv", tmp_path / "d.json"
    write_recording(rec, {k: v for k, v in cols.items() if k != "q4"}, meta)
    r = runner.invoke(build_app(), ["diagnose", str(rec), "--out", str(tmp_path / "o"), "--json", str(js)])
    assert r.exit_code == 0, r.output
    d = json.loads(js.read_text())
    assert [e["name"] for e in d["effects"]] == ["coupling_compliance"], d["verdict"]
    fitted = d["effects"][0]["params"]
    assert abs(fitted["k"] / 7.27 - 1.0) < 0.15 and abs(fitted["c"] / 0.106 - 1.0) < 0.15, fitted
    assert any("flown under coupling_compliance" in note for note in d["notes"]), d["notes"]


def test_a_tilt_with_drag_is_named_without_the_mass_error_that_led_the_search(tmp_path: Path) -> None:
    """AB1's mass alone fits better than either effect alone; the forward search took it first, added
    drag and the tilt, and kept it (1.003 x nominal, its interval just off it). The fit without it is
    as good, so it goes (`search._pruned`)."""
    d = _diagnose(tmp_path, "table_tilt=ax:-0.000379,ay:-0.00112", "drag=c:0.0389", seed=9930, duration_s=10.0,
                  measure="rate_hz:87.4,jitter_ms:0.026,drop:0.017,position_mm:1.23,angle_rad:0.0043")
    assert sorted(e["name"] for e in d["effects"]) == ["drag", "table_tilt"], d["verdict"]


def test_a_tilt_with_a_spring_is_named_not_the_tilt_with_the_springs_look_alike(tmp_path: Path) -> None:
    """The spring is fitted because the search chose its look-alike (a release impulse) beside the
    tilt; its single ranks below AB2's mass alone, with which the search pairs it, so the tilt with
    the spring is fitted in the impulse's place (`search._swapped`) and named."""
    d = _diagnose(tmp_path, "table_tilt=ax:-0.000115846,ay:-0.000174315", "coupling_compliance=k:47.05,c:0.2404",
                  seed=14600, duration_s=10.0,
                  measure="rate_hz:70.85,jitter_ms:0.237,drop:0.0147,position_mm:1.437,angle_rad:0.00415")
    assert sorted(e["name"] for e in d["effects"]) == ["coupling_compliance", "table_tilt"], d["verdict"]


@pytest.mark.parametrize(("effects", "seed", "measure", "alternative"), [
    (("table_tilt=ax:0.001164,ay:-0.001243", "release_delay=dt:0.03764"), 15200,
     "rate_hz:113.5,jitter_ms:0.41,drop:0.0093,position_mm:1.086,angle_rad:0.00486", "release_impulse"),
    (("drag=c:0.05222", "time_offset=dt:-0.08528"), 16000,
     "rate_hz:54.42,jitter_ms:0.81,drop:0.0239,position_mm:0.682,angle_rad:0.00473", None),
], ids=["tilt+delay", "drag+time_offset"])
def test_a_pair_whose_partner_is_weak_alone_is_named(tmp_path: Path, effects: tuple[str, ...], seed: int,
                                                      measure: str, alternative: str | None) -> None:
    """Two of the every-pair study's draws (results/diagnose/mujoco/pairs): the delay beside a tilt ranks
    fifth alone, below the pairs' shortlist, and the tilt with its look-alike, a release impulse, was named
    with nothing reported; it is now fitted in the impulse's place (`search._swapped`), named, and the
    impulse reported. Drag beside a time offset fits at no drag alone, so it was never paired and the
    recording was unexplained; where the shortlist's pairs leave the model missing, every partner is tried."""
    d = _diagnose(tmp_path, *effects, seed=seed, duration_s=10.0, measure=measure)
    assert sorted(e["name"] for e in d["effects"]) == sorted(e.split("=")[0] for e in effects), d["verdict"]
    if alternative:
        assert any(alternative in a["name"] for a in d["alternatives"]), d["alternatives"]


def test_a_late_release_beside_drag_is_fitted_at_its_delay(tmp_path: Path) -> None:
    """The held-out draw 12500 (results/diagnose/mujoco/heldout): the unloaded arm's rate jumps where the
    vehicles part, 101 ms after the release, and the replay smooths across the jump; the momenta taken at
    the replay's rate there put the delay 7.8 % short and outside its interval in the study (10 % short at
    this test's rounded measurement). Taken at the rate the samples before the parting give
    (`replay.PartingRates`), it is within 3 % and inside."""
    d = _diagnose(tmp_path, "drag=c:0.06278", "release_delay=dt:0.10078", seed=12500, duration_s=10.0,
                  measure="rate_hz:81.01,jitter_ms:0.67,drop:0.0124,position_mm:0.743,angle_rad:0.00303")
    named = {e["name"]: e for e in d["effects"]}
    assert sorted(named) == ["drag", "release_delay"], d["verdict"]
    delay = named["release_delay"]
    assert delay["params"]["dt"] == pytest.approx(0.10078, rel=0.03)
    assert delay["ci95"]["dt"][0] <= 0.10078 <= delay["ci95"]["dt"][1]


def test_a_mass_beside_a_time_offset_is_named_past_a_triple_without_intervals(tmp_path: Path) -> None:
    """The every-pair draw 16900 (results/diagnose/mujoco/pairs): the search reaches AB2's mass with a
    release delay, then that pair with the time offset, which fits within the noise with the delay at
    its bound 0; nothing in it has a finite interval (the delay does nothing), and the recording was
    left unexplained, the pair of the mass and the offset never fitted. The fits of such a triple with
    one effect fewer are tried (`search._without_indistinct`). The draw to the digits that reproduce it:
    rounded to three or four, it is named either way."""
    d = _diagnose(tmp_path, "mass_error=vehicle:AB2,mass_kg:7.176341", "time_offset=dt:0.0617244", seed=16900,
                  duration_s=10.0, measure="rate_hz:82.938772,jitter_ms:0.5052,drop:0.018251,position_mm:0.97205,"
                                           "angle_rad:0.0079827")
    named = {e["name"]: e["params"] for e in d["effects"]}
    assert sorted(named) == ["mass_error", "time_offset"], d["verdict"]
    assert named["time_offset"]["dt"] == pytest.approx(0.06172, rel=0.15)


TILT = (0.001, -0.0007)  # [m/s^2]


@pytest.fixture(scope="module")
def tilt_fit(tmp_path_factory) -> dict[str, float]:
    d = _diagnose(tmp_path_factory.mktemp("tilt"), f"table_tilt=ax:{TILT[0]},ay:{TILT[1]}", seed=22)
    named = {e["name"]: e["params"] for e in d["effects"]}
    assert d["verdict_kind"] == "named" and list(named) == ["table_tilt"], d["verdict"]  # alone, within the noise
    return named["table_tilt"]


def test_a_mujoco_tilt_is_named_in_its_direction(tilt_fit: dict[str, float]) -> None:
    """The tilt is named alone, its direction right within 2 deg (its magnitude: see the next test)."""
    error = math.atan2(tilt_fit["ay"], tilt_fit["ax"]) - math.atan2(TILT[1], TILT[0])
    assert abs(math.degrees(error)) < 2.0


def test_a_mujoco_tilt_magnitude_within_15_percent(tilt_fit: dict[str, float]) -> None:
    """The stack slides on the tilted table in the rest segment too: the diagnosis has it still at the
    recording's first sample, then carried by the field (it once had it still at the toss start: 33 % high)."""
    assert math.hypot(tilt_fit["ax"], tilt_fit["ay"]) == pytest.approx(math.hypot(*TILT), rel=0.15)


def test_study_measurements_in_range() -> None:
    from hopplan.engines.study import draw_measurement

    for seed in range(20):
        m = draw_measurement(np.random.default_rng(seed))
        m.check()
        assert 50.0 <= m.rate_hz <= 120.0 and 0.5e-3 <= m.position_noise_m <= 2e-3


def test_a_fixed_measurement_another_problem_an_engine_effect_and_a_command_reach_the_study_run(monkeypatch) -> None:
    """`engines.study --measure SPEC --problem FILE --engine SPEC --command START,RELEASE,RATE`: every
    recording measured so and flown with that problem's vehicles, the engine's effect and that command,
    the effects drawn as without them; a bad spec, file or command is one usage error."""
    from hopplan.engines import study

    seen = []
    monkeypatch.setattr(study, "synthesize", lambda model, effects, seed, **kw: seen.append(
        (model.problem, kw["measurement"], effects)) or (_ for _ in ()).throw(RuntimeError("stop")))
    ames = Path(__file__).resolve().parents[1] / "problems" / "ames_irg_s3.toml"
    for measure, problem in ((None, study.PROBLEM), ("rate_hz:30,position_mm:0.1", ames)):
        with pytest.raises(RuntimeError, match="stop"):
            study.run_one("table_tilt", 9200, 10.0, None, measure, problem)
    with pytest.raises(RuntimeError, match="stop"):
        study.run_one("table_tilt", 9200, 10.0, None, engine="soft_weld=time_constant_s:0.02")
    with pytest.raises(RuntimeError, match="stop"):
        study.run_one("table_tilt", 9200, 10.0, None, command=(90.0, 60.0, 45.0))
    (p0, m0, e0), (p1, m1, e1), (_, m2, e2), (p3, m3, e3) = seen
    assert m1.rate_hz == 30.0 and m1.position_noise_m == pytest.approx(1e-4) and 50.0 <= m0.rate_hz <= 120.0
    assert p1.name != p0.name and [v for _, v in e1] and e0[0][0].name == e1[0][0].name == "table_tilt"
    assert e2 == [("soft_weld", {"time_constant_s": 0.02}), *e0] and m2 == m0
    assert (p3.defaults.simulate.release_angle_deg, p3.defaults.simulate.release_rate_deg_s) == (60.0, 45.0)
    assert p0.defaults.simulate.release_angle_deg == 45.0 and m3 == m0 and e3 == e0 and p3.name == p0.name
    for argv in (["--measure", "rate_hz:abc"], ["--problem", "no/such.toml"], ["--engine", "drag=c:0.1"],
                 ["--engine", "soft_weld=time_constant_s:2"], ["--command", "90,100,30"], ["--command", "90,45"],
                 ["--drop", "q5"]):
        with pytest.raises(SystemExit) as exit_:
            study.main(["/tmp/never-written", *argv])
        assert exit_.value.code == 2


def test_a_study_recording_is_written_without_the_dropped_joint_columns(monkeypatch) -> None:
    """`engines.study --drop q4`: the recording the diagnosis reads has q4_cmd and not q4 (the joint
    predicted through the servo model), and says so in the study's summary."""
    import hopplan.diagnose
    from hopplan.engines import study

    read = []
    monkeypatch.setattr(hopplan.diagnose, "diagnose", lambda rec, model, **kw: read.append(rec) or (
        _ for _ in ()).throw(RuntimeError("stop")))
    with pytest.raises(RuntimeError, match="stop"):
        study.run_one("nominal", 9000, 2.0, drop=("q4",))
    assert "q4" not in read[0].columns and "q4_cmd" in read[0].columns
    lines = study.summary([], "argv", 2.0, 9000, None, drop=("q4",))
    assert ("- every recording without its q4 column (the joint predicted from q4_cmd through the problem's "
            "servo model)") in lines


def test_study_signature_is_linear_in_a_tilt_and_sized_to_its_target(nps) -> None:
    """A uniform field moves every body by a t^2 / 2 from the nominal flight: over the 1 s rest and 3 s
    more, 1e-3 m/s^2 along x is 8 mm, 8 x a 1 mm noise; half the tilt, half the signature; sized to
    5 x the noise, it lands there with its direction kept."""
    from hopplan.diagnose.effects import TABLE_TILT
    from hopplan.engines.study import Signature, shrink

    model, _ = nps
    sig = Signature(model, engine.Measurement(rate_hz=62.5, position_noise_m=1e-3, angle_noise_rad=0.005), 3.0)
    tilt = {"ax": 1e-3, "ay": -5e-4}
    full, channel = sig.of([(TABLE_TILT, tilt)])
    half, _ = sig.of([(TABLE_TILT, shrink(TABLE_TILT, tilt, 0.5))])
    assert channel in ("ab1_x", "ab2_x") and full == pytest.approx(0.5 * 1e-3 * 4.0**2 / 1e-3, rel=0.01)
    assert half == pytest.approx(full / 2.0, rel=0.02)
    values, z, _ = sig.sized(TABLE_TILT, tilt, 5.0)
    assert z == pytest.approx(5.0, rel=0.02)
    assert values["ax"] / values["ay"] == pytest.approx(-2.0)


def test_study_signature_of_a_clock_offset_is_on_q4_and_a_spring_keeps_its_damping_ratio(nps) -> None:
    """A time offset moves only the joint columns (q4 over its quantisation sigma, the poses not at all);
    a spring made subtler is made more compliant at the same damping ratio (c / sqrt k)."""
    from hopplan.diagnose.effects import COUPLING_COMPLIANCE, TIME_OFFSET
    from hopplan.engines.study import Signature, shrink

    model, _ = nps
    sig = Signature(model, engine.Measurement(rate_hz=62.5), 2.0)
    z, channel = sig.of([(TIME_OFFSET, {"dt": 0.01})])
    assert channel == "q4" and z > 1.0
    stiffer = shrink(COUPLING_COMPLIANCE, {"k": 10.0, "c": 0.2}, 0.25)
    assert stiffer["k"] == pytest.approx(40.0) and stiffer["c"] / math.sqrt(stiffer["k"]) == pytest.approx(
        0.2 / math.sqrt(10.0))
