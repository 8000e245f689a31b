"""The peer of `hopplan simulate` (issue 13): the same hop in MuJoCo, a 1 ms step, a Python PD servo loop.

    python bench/peer_mujoco.py [PROBLEM] [--mjcf FILE]

PROBLEM defaults to problems/nps_fss_s3.toml; its [defaults.simulate] give the command (start,
release angle, release rate: commands.default_command) and the run's length (20 s). FILE is the
model `hopplan export PROBLEM --mjcf FILE` writes (default out/bench/<problem>.xml; exported
first when missing, and then this run's time includes the export: run again). The loop is what
a MuJoCo user writes: each 1 ms step, the position_loop's PD torque on the setpoint, saturated
by the MX-106 torque-speed line; the weld `grasp` switched off once q4 reaches the release
angle; the vehicles coast to the end. It imports only MuJoCo, NumPy and hopplan's problem,
command and servo modules, so its whole process (`time python bench/peer_mujoco.py`) is the
peer that bench_simulate compares `hopplan simulate` with. It prints its own wall time.
"""

from __future__ import annotations

import time

T0 = time.perf_counter()

import argparse  # noqa: E402
import math  # noqa: E402
import os  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

os.environ.setdefault("MUJOCO_GL", "disable")  # nothing is drawn: skip loading the GL libraries
import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from hopplan.commands import default_command  # noqa: E402
from hopplan.limits import torque_limits  # noqa: E402
from hopplan.problem import load_problem  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("problem", nargs="?", type=Path, default=ROOT / "problems" / "nps_fss_s3.toml")
    ap.add_argument("--mjcf", type=Path, help="the MJCF of `hopplan export PROBLEM --mjcf` "
                                              "(default out/bench/<problem>.xml)")
    ap.add_argument("--integrator", choices=("RK4", "Euler", "implicitfast"),
                    help="MuJoCo's integrator (default: the model's, RK4)")
    args = ap.parse_args()
    problem = load_problem(args.problem)
    mjcf = args.mjcf or Path("out") / "bench" / f"{problem.name}.xml"
    exported = not mjcf.exists()
    if exported:
        subprocess.run([sys.executable, "-m", "hopplan", "export", str(args.problem), "--mjcf", str(mjcf)],
                       check=True, stdout=subprocess.DEVNULL)
    t_import = time.perf_counter() - T0

    t1 = time.perf_counter()
    command = default_command(problem)
    m = mujoco.MjModel.from_xml_path(str(mjcf))
    d = mujoco.MjData(m)
    if args.integrator:
        m.opt.integrator = getattr(mujoco.mjtIntegrator, f"mjINT_{args.integrator.upper()}")
    mujoco.mj_resetDataKeyframe(m, d, m.key("start").id)
    servo = problem.servo
    kp, kd = servo.position_loop.kp_n_m_rad, servo.position_loop.kd_n_m_s_rad
    iq, iv = int(m.joint("q4").qposadr[0]), int(m.joint("q4").dofadr[0])
    grasp = m.equality("grasp").id
    sign, target = command.direction, command.release_rad
    steps = round(problem.defaults.simulate.duration_s / m.opt.timestep)
    qpos = np.empty((steps + 1, m.nq))
    qpos[0] = d.qpos
    t_rel, launch = math.nan, None
    for k in range(steps):
        q, qd = d.qpos[iq], d.qvel[iv]
        q_cmd, qd_cmd, _ = command.at(d.time)
        lo, hi = torque_limits(servo, qd)
        d.ctrl[0] = min(max(kp * (q_cmd - q) + kd * (qd_cmd - qd), lo), hi)
        mujoco.mj_step(m, d)
        qpos[k + 1] = d.qpos
        if d.eq_active[grasp] and (d.qpos[iq] - target) * sign >= 0.0:
            d.eq_active[grasp] = 0  # the gripper opens: two free vehicles from here
            t_rel, launch = d.time, (d.qvel[0:2].copy(), d.qvel[4:6].copy())
    t_fly = time.perf_counter() - t1

    print(f"MuJoCo {mujoco.__version__}: {problem.name}, {steps} steps of {m.opt.timestep * 1e3:g} ms "
          f"({mujoco.mjtIntegrator(m.opt.integrator).name})")
    if launch is None:
        print("q4 never reached the release angle")
    else:
        print(f"released at {t_rel:.3f} s; AB1 body at {np.hypot(*launch[0]):.4f} m/s, AB2 body at "
              f"{np.hypot(*launch[1]):.4f} m/s; at {d.time:.1f} s AB1 at ({qpos[-1, 0]:.4f}, {qpos[-1, 1]:.4f}) m, "
              f"AB2 at ({qpos[-1, 4]:.4f}, {qpos[-1, 5]:.4f}) m")
    note = " (the model was exported first: run again for the peer's time)" if exported else ""
    print(f"wall time: imports {t_import:.3f} s, flight {t_fly:.3f} s, total "
          f"{time.perf_counter() - T0:.3f} s from the script's first line{note}")


if __name__ == "__main__":
    main()
