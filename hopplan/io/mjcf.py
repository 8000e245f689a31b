"""The hop as an MJCF model (MuJoCo's own format), written from the HopModel's geometry.

Each vehicle is a free planar tree on the table (x-y plane, gravity along -z):

    AB1: body L1 (slide x1, slide y1, hinge th1 at its CoM) -> L2 on hinge q4 at J12
    AB2: body L4 (slide x4, slide y4, hinge th4 at its CoM) -> L3 on hinge q6 at J34

Every body frame sits at its link's CoM with the link's axes (docs/physics.md), so a body's
position and angle are what a recording holds. q6 is written with its axis along -z so
that its angle is docs/physics.md's q6 (th4 = th3 + q6) although the tree runs L4 -> L3.

The grasp q5 is a weld equality `grasp` (L2's tip J23 to L3's tip, at the problem's
q5), switched off at separation: `data.eq_active[model.equality('grasp').id] = 0`.
AB2's servo holding q6 is the joint equality `q6_hold` (off for a compliant q6: the
joint then carries `stiffness` about its `springref`). AB1's servo is the motor
`q4_servo` on q4 (ctrl = joint torque [N m], capped at the stall torque); the
torque-speed line is the controller's to apply. The keyframe `start` is the stack at
rest before the toss. Load: `mujoco.MjModel.from_xml_path(FILE)`; `mj_resetDataKeyframe`.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from hopplan.io.output import atomic_path
from hopplan.model import HopModel

TIMESTEP_S = 1e-3
GRAVITY_M_S2 = 9.81
WELD_SOLREF = (2e-3, 1.0)  # the stiffest MuJoCo allows at a 1 ms step (time constant >= 2 steps)
WELD_SOLIMP = (0.99, 0.999, 1e-3, 0.5, 2.0)
ROOT_JOINTS = ("x", "y", "th")
HEIGHT_M = 0.1  # drawn box height (the model is planar)


def _num(x: float) -> str:
    return repr(float(x) + 0.0)  # shortest text that reads back as the same double; no "-0.0"


def _vec(*v: float) -> str:
    return " ".join(_num(x) for x in v)


def _rot(theta: float, v: np.ndarray) -> np.ndarray:
    c, s = math.cos(theta), math.sin(theta)
    return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1]])


def stack_pose(model: HopModel, start_rad: float | None = None) -> dict[str, tuple[float, float, float]]:
    """(x, y, theta) of each link CoM of the stack at rest (the problem's pose and joints; q4 = start)."""
    p = model.problem
    j = p.joints
    q4 = j.q4.initial if start_rad is None else start_rad
    a = model.anchors
    th1 = math.radians(p.initial_pose.theta_deg)
    th = {"L1": th1, "L2": th1 + q4, "L3": th1 + q4 + j.q5.initial, "L4": th1 + q4 + j.q5.initial + j.q6.initial}
    c = {"L1": np.array([p.initial_pose.x_m, p.initial_pose.y_m])}
    for prev, name in (("L1", "L2"), ("L2", "L3"), ("L3", "L4")):
        joint = c[prev] + _rot(th[prev], a[prev][1])
        c[name] = joint - _rot(th[name], a[name][0])
    return {n: (float(c[n][0]), float(c[n][1]), th[n]) for n in c}


def start_qpos(model: HopModel, start_rad: float | None = None) -> np.ndarray:
    """The MuJoCo qpos of the stack at rest: (x1, y1, th1, q4, x4, y4, th4, q6)."""
    pose = stack_pose(model, start_rad)
    q4 = model.problem.joints.q4.initial if start_rad is None else start_rad
    return np.array([*pose["L1"], q4, *pose["L4"], model.problem.joints.q6.initial])


def _body(parent: ET.Element, model: HopModel, name: str, pos: np.ndarray) -> ET.Element:
    body = ET.SubElement(parent, "body", name=name, pos=_vec(pos[0], pos[1], 0.0))
    izz = model.inertia[name]
    # Only z matters in the plane; x and y get izz too so the tensor is valid (as model.chain).
    ET.SubElement(body, "inertial", pos="0 0 0", mass=_num(model.mass[name]), diaginertia=_vec(izz, izz, izz))
    ET.SubElement(body, "geom", name=f"{name}_box", type="box", contype="0", conaffinity="0", mass="0",
                  size=_vec(model.length[name] / 2, model.width[name] / 2, HEIGHT_M / 2))
    return body


def _root(world: ET.Element, model: HopModel, name: str, suffix: str) -> ET.Element:
    body = _body(world, model, name, np.zeros(2))
    for joint, axis in zip(ROOT_JOINTS, ("1 0 0", "0 1 0", "0 0 1")):
        ET.SubElement(body, "joint", name=f"{joint}{suffix}", type="slide" if joint != "th" else "hinge",
                      axis=axis, pos="0 0 0", damping="0", armature="0")
    return body


def _range(model: HopModel, joint: str) -> str:
    spec = getattr(model.problem.joints, joint)
    return _vec(spec.lower, spec.upper)


def mjcf_xml(model: HopModel, start_rad: float | None = None) -> str:
    """The MJCF text of the hop set-up (keyframe `start` with q4 at `start_rad`, default the problem's)."""
    p = model.problem
    a = model.anchors
    root = ET.Element("mujoco", model=p.name)
    ET.SubElement(root, "compiler", angle="radian", inertiafromgeom="false", autolimits="true")
    ET.SubElement(root, "option", timestep=_num(TIMESTEP_S), gravity=_vec(0.0, 0.0, -GRAVITY_M_S2),
                  integrator="RK4")
    world = ET.SubElement(root, "worldbody")

    l1 = _root(world, model, "L1", "1")
    l2 = _body(l1, model, "L2", a["L1"][1] - a["L2"][0])
    ET.SubElement(l2, "joint", name="q4", type="hinge", axis="0 0 1", pos=_vec(*a["L2"][0], 0.0),
                  range=_range(model, "q4"), limited="true")

    l4 = _root(world, model, "L4", "4")
    l3 = _body(l4, model, "L3", a["L4"][0] - a["L3"][1])
    ET.SubElement(l3, "joint", name="q6", type="hinge", axis="0 0 -1", pos=_vec(*a["L3"][1], 0.0),
                  range=_range(model, "q6"), limited="true", springref=_num(p.joints.q6.initial))

    q5 = p.joints.q5.initial
    # MuJoCo welds the point `anchor` of body2 to the point relpose[:3] of body1 (here J23 on
    # each arm's tip) and body2's orientation to body1's turned by relpose[3:] (q5 about z).
    equality = ET.SubElement(root, "equality")
    ET.SubElement(equality, "weld", name="grasp", body1="L2", body2="L3", anchor=_vec(*a["L3"][0], 0.0),
                  relpose=_vec(*a["L2"][1], 0.0, math.cos(q5 / 2), 0.0, 0.0, math.sin(q5 / 2)),
                  solref=_vec(*WELD_SOLREF), solimp=_vec(*WELD_SOLIMP))
    ET.SubElement(equality, "joint", name="q6_hold", joint1="q6", polycoef=_vec(p.joints.q6.initial, 0, 0, 0, 0),
                  solref=_vec(*WELD_SOLREF), solimp=_vec(*WELD_SOLIMP))

    stall = p.servo.stall_torque_n_m
    actuator = ET.SubElement(root, "actuator")
    ET.SubElement(actuator, "motor", name="q4_servo", joint="q4", gear="1", ctrlrange=_vec(-stall, stall))

    keyframe = ET.SubElement(root, "keyframe")
    ET.SubElement(keyframe, "key", name="start", qpos=_vec(*start_qpos(model, start_rad)))
    ET.indent(root)
    note = (f" {p.name}: two free planar vehicles (AB1 = L1 + L2 on q4, AB2 = L4 + L3 on q6), the grasp q5 "
            "a weld; written by hopplan export --mjcf ")
    return f"<!--{note}-->\n" + ET.tostring(root, encoding="unicode") + "\n"


def write_mjcf(model: HopModel, path: str | Path, start_rad: float | None = None) -> Path:
    """Write the MJCF model of the set-up to `path` (atomically); returns the path."""
    path = Path(path)
    with atomic_path(path) as tmp:
        tmp.write_text(mjcf_xml(model, start_rad), encoding="utf-8")
    return path
