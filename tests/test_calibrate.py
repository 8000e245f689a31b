"""A problem file's [physics] is flown by every simulator; `diagnose --calibrated` writes one (issue 11)."""

from __future__ import annotations

import json
import math
import re

import numpy as np
import pytest

from hopplan import predict
from hopplan.commands import default_command, read_commands_csv
from hopplan.diagnose.prepare import prepare
from hopplan.diagnose.servofit import fit_servo
from hopplan.diagnose.synth import synthesize
from hopplan.io.recording import read_recording, write_recording
from hopplan.model import HopModel
from hopplan.problem import PhysicsSpec, load_problem, parse_problem
from hopplan.scenario import Physics, Stack
from hopplan.simulate import launch, simulate

from .conftest import NPS, CommandProfile, refused, run

TESTBED = PhysicsSpec(tilt_m_s2=(0.002, -0.001), drag_per_s=0.01, release_impulse_n_s=(0.003, -0.002))
SAME = Physics(accel_m_s2=(0.002, -0.001), drag_per_s=0.01, release_impulse_n_s=(0.003, -0.002))


def test_physics_of_the_problem_is_flown_as_if_the_run_asked_for_it(nps):
    """simulate, launch and the fast predictor fly the file's [physics] exactly as a run's Physics."""
    nominal, testbed = HopModel(nps), HopModel(nps.model_copy(update={"physics": TESTBED}))
    command = default_command(nps)
    a = simulate(testbed, command, duration_s=6.0)
    b = simulate(nominal, command, physics=SAME, duration_s=6.0)
    c = simulate(nominal, command, duration_s=6.0)
    for k in ("ab1_x", "ab1_y", "ab2_x", "ab2_theta"):
        np.testing.assert_array_equal(a.columns[k], b.columns[k])
    # ... and it is not the nominal hop: the tilt alone moves the system CoM by a t^2 / 2 over the coast
    drift = np.hypot(a.columns["com_x"][-1] - c.columns["com_x"][-1], a.columns["com_y"][-1] - c.columns["com_y"][-1])
    assert drift > 5e-3
    assert launch(testbed, command).ab1.velocity_m_s == launch(nominal, command, physics=SAME).ab1.velocity_m_s
    stack = Stack.nominal(nominal, command.start_rad)
    t = np.linspace(0.0, 6.0, 61)
    p = predict.predict(testbed, stack, CommandProfile(command), t, command.release_time_s)
    q = predict.predict(nominal, stack, CommandProfile(command), t, command.release_time_s, SAME)
    np.testing.assert_array_equal(p["ab1_x"], q["ab1_x"])


def test_a_run_adds_to_the_files_physics():
    """Physics.plus: numbers and vectors add, a spring the run sets replaces the file's."""
    both = SAME.plus(Physics(accel_m_s2=(0.001, 0.001), release_delay_s=0.05, q6_spring=(20.0, 0.1)))
    assert both.accel_m_s2 == pytest.approx((0.003, 0.0))
    assert both.drag_per_s == 0.01 and both.release_delay_s == 0.05 and both.q6_spring == (20.0, 0.1)
    assert Physics(q6_spring=(5.0, 0.0)).plus(Physics()).q6_spring == (5.0, 0.0)


def test_q6_spring_of_the_file_rings_in_the_simulator(nps):
    """[physics] q6_stiffness_n_m_rad makes AB2's q6 a spring: AB2's heading differs from the rigid hop's."""
    springy = nps.model_copy(update={"physics": PhysicsSpec(q6_stiffness_n_m_rad=10.0, q6_damping_n_m_s_rad=0.1)})
    command = default_command(nps)
    a = simulate(HopModel(springy), command, duration_s=4.0)
    b = simulate(HopModel(nps), command, duration_s=4.0)
    assert np.max(np.abs(a.columns["ab2_theta"] - b.columns["ab2_theta"])) > math.radians(0.5)
    assert a.momentum_error < 1e-9


def test_calibrated_output_may_not_be_the_input_problem(tmp_path):
    """--calibrated onto the problem file it reads: one line, exit 2, the file untouched."""
    problem = tmp_path / "p.toml"
    problem.write_text(NPS.read_text())
    rec = tmp_path / "r.csv"
    assert run("synth", problem, "--seed", 0, "--duration", 3, "--out", rec).exit_code == 0
    refused(run("diagnose", rec, "--problem", problem, "--out", tmp_path / "o", "--calibrated", problem),
            "--calibrated", "overwrite its own input")
    assert problem.read_text() == NPS.read_text()


# Issue 11's testbed: the grippers part 60 ms after the open command, AB2's body is 11.5 kg instead of
# 10 (a ballast: its inertia as the file's), and the servo is stiffer than the file's. The diagnosis
# names the delay and the mass together; the servo is fitted from q4 against q4_cmd.
TRUE_GAINS = {"kp_n_m_rad": 400.0, "kd_n_m_s_rad": 12.0}
TRUE_DELAY_S = 0.06
TRUE_AB2_KG = 11.5
TRUTH = {"gripper.latency_s": TRUE_DELAY_S, "links.L4.mass_kg": TRUE_AB2_KG,
         **{f"servo.position_loop.{k}": v for k, v in TRUE_GAINS.items()}}
TARGET = (-127.5, 0.045)  # AB1's launch direction [deg] and speed [m/s], start angle 90 deg


def _fly_plan(folder, truth, physics):
    """The plan's commands.csv flown by the testbed (the reference simulator with the testbed's servo,
    masses and physics; the setpoint read between rows as a servo does, the gripper opened at the
    first open row): AB1's speed error [fraction] and direction error [deg]."""
    cmd = read_commands_csv(folder / "commands.csv")
    rel = launch(HopModel(truth), cmd, physics=physics, release_time_s=cmd.gripper_open_s)
    v = np.array(rel.ab1.velocity_m_s)
    return np.hypot(*v) / TARGET[1] - 1.0, math.degrees(math.atan2(v[1], v[0])) - TARGET[0]


def test_rehearse_diagnose_calibrate_replan_hits(tmp_path):
    """Issue 11's round trip on synthetic data: a rehearsal with concealed physics (its own example),
    diagnose --calibrated, the calibrated values' intervals around the truth, a self-diagnosis that
    names nothing, and a plan from the calibrated file that hits when flown by the testbed, where the
    nominal plan misses."""
    text = NPS.read_text()
    for key, value in TRUE_GAINS.items():
        text, n = re.subn(rf"^{key} = .*$", f"{key} = {value}", text, flags=re.M)
        assert n == 1
    (servo_file := tmp_path / "servo.toml").write_text(text)  # the testbed's servo; the rest concealed
    rec, cal, doc = tmp_path / "rehearsal.csv", tmp_path / "calibrated.toml", tmp_path / "d.json"
    assert run("synth", servo_file, "--effect", f"release_delay=dt:{TRUE_DELAY_S}", "--effect",
               f"mass_error=vehicle:AB2,mass_kg:{TRUE_AB2_KG}", "--seed", 4, "--duration", 8,
               "--out", rec).exit_code == 0
    result = run("diagnose", rec, "--problem", NPS, "--out", tmp_path / "d", "--json", doc, "--calibrated", cal)
    assert result.exit_code == 0, result.output
    values = json.loads(doc.read_text())["calibrated"]["values"]
    assert set(values) == set(TRUTH), values
    for name, truth in TRUTH.items():
        (lo, hi), = values[name]["ci95"]
        assert lo < truth < hi, (name, values[name])
    calibrated = load_problem(cal)
    assert calibrated.gripper.latency_s == pytest.approx(values["gripper.latency_s"]["value"], rel=1e-5)
    assert calibrated.links.L4.inertia_kg_m2 == load_problem(NPS).links.L4.inertia_kg_m2  # as fitted: kept
    assert "95 %" in cal.read_text() and "rehearsal.csv" in calibrated.sources

    again = run("diagnose", rec, "--problem", cal, "--out", tmp_path / "d2", "--json", tmp_path / "d2.json")
    assert again.exit_code == 0, again.output
    assert json.loads((tmp_path / "d2.json").read_text())["effects"] == []

    testbed = load_problem(servo_file)
    ab2 = testbed.links.L4.model_copy(update={"mass_kg": TRUE_AB2_KG})
    testbed = testbed.model_copy(update={"links": testbed.links.model_copy(update={"L4": ab2})})
    misses = {}
    for name, problem in (("nominal", NPS), ("calibrated", cal)):
        out = tmp_path / f"plan-{name}"
        planned = run("plan", problem, "--direction", TARGET[0], "--speed", TARGET[1], "--start-angle", 90,
                      "--out", out)
        assert planned.exit_code == 0, planned.output
        misses[name] = _fly_plan(out, testbed, Physics(release_delay_s=TRUE_DELAY_S))
    # An edited calibrated file with a bad value: one line, exit 2, for the commands that read it.
    edits = {"gripper.latency_s": (r"latency_s = [0-9.e-]+", "latency_s = -0.01"),
             "physics.tilt_m_s2": (r"\[gripper\]", "[physics]\ntilt_m_s2 = [1.0, 0]\n[gripper]")}
    for field, (pattern, repl) in edits.items():
        edited = tmp_path / "edited.toml"
        edited.write_text(re.sub(pattern, repl, cal.read_text(), count=1))
        for args in (("plan", edited, "--direction", -127.5, "--speed", 0.04), ("diagnose", rec, "--problem", edited)):
            refused(run(*args, "--out", tmp_path / "never"), str(edited), field)
        assert not (tmp_path / "never").exists()
    speed, direction = misses["calibrated"]
    assert abs(speed) < 0.01 and abs(direction) < 0.3, misses
    assert abs(misses["nominal"][0]) > 0.05, misses  # the nominal plan misses by more than 5 % in speed


def test_a_time_offset_is_reported_not_written(tmp_path):
    """The joint columns late against the mocap clock are the recording's artefact: the report and the
    JSON say so, the calibrated file's physics stays the input's."""
    rec, cal, doc = tmp_path / "late.csv", tmp_path / "cal.toml", tmp_path / "d.json"
    synth = run("synth", NPS, "--effect", "time_offset=dt:0.08", "--seed", 2, "--duration", 6, "--out", rec)
    assert synth.exit_code == 0
    result = run("diagnose", rec, "--problem", NPS, "--out", tmp_path / "d", "--json", doc, "--calibrated", cal)
    assert result.exit_code == 0, result.output
    calibration = json.loads(doc.read_text())["calibrated"]
    assert any(r.startswith("time_offset") and "not written" in r for r in calibration["reported"]), calibration
    assert not {k for k in calibration["values"] if not k.startswith("servo.")}, calibration["values"]
    assert "reported, not written: time_offset" in result.stdout
    written, nominal = load_problem(cal), load_problem(NPS)
    assert written.physics == nominal.physics and written.gripper == nominal.gripper and written.links == nominal.links
    assert "Reported, not written: time_offset" in written.sources


def test_the_mujoco_engine_flies_the_files_physics_too(nps):
    """The independent engine lays the problem file's [physics] under its world: a file with a tilt,
    drag and impulse flies as the nominal file with that world."""
    engine = pytest.importorskip("hopplan.engines.mujoco")
    command = default_command(nps)
    world = engine.World(tilt_m_s2=TESTBED.tilt_m_s2, drag_per_s=TESTBED.drag_per_s,
                         release_impulse_n_s=TESTBED.release_impulse_n_s)
    a = engine.fly(HopModel(nps.model_copy(update={"physics": TESTBED})), command, duration_s=3.0)
    b = engine.fly(HopModel(nps), command, world, duration_s=3.0)
    c = engine.fly(HopModel(nps), command, duration_s=3.0)
    assert a.ab1 == b.ab1 and a.ab1 != c.ab1
    np.testing.assert_array_equal(a.qpos, b.qpos)


def test_the_servo_fit_finds_a_rate_loops_gain_and_rate(tmp_path):
    """servofit on the rate loop (Eq. 16-18): a recording flown with K4 = 3 N m s/rad and w_max = 0.6 rad/s
    against a file with 2 and 4.712 gives both back inside their intervals; the joint's misfit falls to
    about the encoder's noise."""
    text = NPS.read_text().replace('model = "position_loop"', 'model = "rate_loop"')
    nominal = parse_problem(text, tmp_path / "file.toml")
    truth = parse_problem(text.replace("gain_n_m_s_rad = 2.0", "gain_n_m_s_rad = 3.0")
                          .replace("max_rate_rad_s = 4.712", "max_rate_rad_s = 0.6"), tmp_path / "testbed.toml")
    cols, meta = synthesize(HopModel(truth), [], 1, duration_s=5.0)
    write_recording(tmp_path / "r.csv", cols, meta)
    model = HopModel(nominal)
    fit = fit_servo(prepare(read_recording(tmp_path / "r.csv"), model), model)
    for key, value in (("gain_n_m_s_rad", 3.0), ("max_rate_rad_s", 0.6)):
        lo, hi = fit.ci95[key]
        assert lo < value < hi and hi - lo < 0.05 * value, (key, fit)
    assert fit.rms_after_rad < math.radians(0.05) < fit.rms_before_rad
