"""The S3 chain as a URDF, written from the Pinocchio model hopplan builds (model.chain).

The URDF holds the four links, the three revolute joints q4, q5, q6 about z, and the
planar root: a link `world` and a `planar` joint `root` (normal z) from it to L1, the
URDF way of saying that L1 floats on the table. So the file loads as a free hop with no
extra argument:

    pinocchio: pin.buildModelFromUrdf(path)      (no root joint: the file has its own)
    MuJoCo:    mujoco.MjModel.from_xml_path(path) (root_TX, root_TY slides, root_RZ hinge)

and gives the masses, inertias, joint placements and dynamics of
`HopModel(problem).chain(LINKS, free=("q4", "q5", "q6"))`. Without the `world` link
MuJoCo's importer welds the root link to the world (and fuses its mass into it).
Every number comes from that model (its joint placements and body inertias), not from
the problem's geometry again. Each link also gets a massless child `<link>_com` on a
fixed joint at its CoM (Pinocchio keeps those as frames), and a box visual of its drawn size.

Inertias: izz is the problem file's `inertia_kg_m2` (about the CoM, about the table
normal), the only one the planar hop feels. ixx and iyy are set to izz, as hopplan's
model does: any value leaves the planar dynamics alone, and equal moments make a valid
tensor (MuJoCo refuses one that breaks the triangle inequality, e.g. ixx = iyy = 0).

Joint limits (`<limit effort= velocity=>`, see LIMIT_NOTES): positions from the problem
file; q4 gets its servo's stall torque and no-load speed. q5 (the grasp) and q6 (AB2's
arm joint) are not driven in hopplan's model: q5 stays rigid at its initial angle, q6 is
held (rigid or a spring). They get the same figures, as the rating of what they must hold:
that servo is the only torque source of the toss, and with the stack at rest the moment
that q5 and q6 carry while q4 gives its stall torque stays below it over q4's whole range
(tests/test_export.py). hopplan never reads these back; URDF needs them, and a zero would
read as "holds nothing" (MuJoCo reads effort 0 as no force range; it keeps no velocity).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pinocchio as pin

from hopplan import model as chains
from hopplan.errors import InputError
from hopplan.io.output import atomic_path
from hopplan.model import HopModel

ROOT_JOINT = "root"
WORLD = "world"
LOAD_NOTE = ("planar root included (link 'world', joint 'root'): load with pinocchio.buildModelFromUrdf(path) "
             "(no root joint argument) or mujoco.MjModel.from_xml_path(path)")
LIMIT_NOTES = {
    "q4": "AB1's servo: effort = stall torque [N m], velocity = no-load speed [rad/s] (problem [servo])",
    "q5": ("the grasp, rigid at its initial angle in hopplan: rated like q4, the toss servo being the "
           "only torque source (at rest its moment stays below the stall torque)"),
    "q6": ("AB2's arm joint, held (rigid or a spring) in hopplan: rated like q4, the same arm joint "
           "on the other vehicle (at rest its moment stays below the stall torque)"),
}


def _num(x: float) -> str:
    return repr(float(x) + 0.0)  # shortest text that reads back as the same double; no "-0.0"


def _vec(v) -> str:
    return " ".join(_num(x) for x in v)


def _origin(parent: ET.Element, se3: pin.SE3) -> None:
    ET.SubElement(parent, "origin", xyz=_vec(se3.translation), rpy=_vec(pin.rpy.matrixToRpy(se3.rotation)))


def _link(robot: ET.Element, name: str, inertia: pin.Inertia, box_m: tuple[float, float, float]) -> None:
    link = ET.SubElement(robot, "link", name=name)
    inertial = ET.SubElement(link, "inertial")
    inertial.append(ET.Comment(" izz: the problem file's inertia_kg_m2 about the CoM; ixx = iyy = izz "
                               "(planar: only izz acts; equal moments make a valid tensor) "))
    _origin(inertial, pin.SE3(np.eye(3), inertia.lever))
    ET.SubElement(inertial, "mass", value=_num(inertia.mass))
    i = inertia.inertia  # about the CoM, axes of the link frame
    ET.SubElement(inertial, "inertia", ixx=_num(i[0, 0]), ixy=_num(i[0, 1]), ixz=_num(i[0, 2]),
                  iyy=_num(i[1, 1]), iyz=_num(i[1, 2]), izz=_num(i[2, 2]))
    visual = ET.SubElement(link, "visual")
    _origin(visual, pin.SE3(np.eye(3), inertia.lever))
    ET.SubElement(ET.SubElement(visual, "geometry"), "box", size=_vec(box_m))
    com = ET.SubElement(robot, "joint", name=f"{name}_com_joint", type="fixed")
    ET.SubElement(com, "parent", link=name)
    ET.SubElement(com, "child", link=f"{name}_com")
    _origin(com, pin.SE3(np.eye(3), inertia.lever))
    ET.SubElement(robot, "link", name=f"{name}_com")


def joint_limits(model: HopModel, joint: str) -> dict[str, float]:
    """URDF limits of a joint: range from the problem file, effort [N m] and velocity [rad/s] (LIMIT_NOTES)."""
    spec = getattr(model.problem.joints, joint)
    servo = model.problem.servo
    return {"lower": spec.lower, "upper": spec.upper, "effort": servo.stall_torque_n_m,
            "velocity": servo.no_load_speed_rad_s}


def _root(robot: ET.Element) -> None:
    ET.SubElement(robot, "link", name=WORLD)
    joint = ET.SubElement(robot, "joint", name=ROOT_JOINT, type="planar")
    joint.append(ET.Comment(" L1 floats on the table: x, y and the heading about z "))
    ET.SubElement(joint, "parent", link=WORLD)
    ET.SubElement(joint, "child", link=chains.LINKS[0])
    _origin(joint, pin.SE3.Identity())
    ET.SubElement(joint, "axis", xyz="0 0 1")


def to_urdf(model: HopModel) -> str:
    """URDF text of the stack (L1 on a planar root, L1..L4 joined by q4, q5, q6), from hopplan's Pinocchio model."""
    problem = model.problem
    ch = model.chain(chains.LINKS, free=chains.JOINTS)
    pm = ch.model
    robot = ET.Element("robot", name=problem.name)
    robot.append(ET.Comment(f" written by hopplan from {problem.label}; {LOAD_NOTE} "))
    _root(robot)
    # Joint 1 is the planar root; joint k >= 2 joins links[k-2] and links[k-1].
    for k in range(1, pm.njoints):
        name = ch.links[k - 1]
        spec = getattr(problem.links, name)
        width = getattr(spec, "width_m", None) or spec.length_m
        _link(robot, name, pm.inertias[k], (spec.length_m, width, width))
        if k == 1:
            continue
        if pm.joints[k].shortname() != "JointModelRZ":  # the axis written below
            raise ValueError(f"joint {pm.names[k]} is {pm.joints[k].shortname()}, not revolute about z")
        joint = ET.SubElement(robot, "joint", name=pm.names[k], type="revolute")
        joint.append(ET.Comment(f" limit: {LIMIT_NOTES[pm.names[k]]} "))
        ET.SubElement(joint, "parent", link=ch.links[pm.parents[k] - 1])
        ET.SubElement(joint, "child", link=name)
        _origin(joint, pm.jointPlacements[k])
        ET.SubElement(joint, "axis", xyz="0 0 1")
        ET.SubElement(joint, "limit", **{k_: _num(v) for k_, v in joint_limits(model, pm.names[k]).items()})
    ET.indent(robot)
    return '<?xml version="1.0"?>\n' + ET.tostring(robot, encoding="unicode") + "\n"


def write_urdf(model: HopModel, path: str | Path) -> Path:
    """Write the stack's URDF to `path`, whole or not at all; return the path."""
    path = Path(path)
    text = to_urdf(model)
    try:
        with atomic_path(path) as tmp:
            tmp.write_text(text, encoding="utf-8")
    except OSError as exc:
        raise InputError(f"{path}: cannot write the URDF: {exc.strerror or exc}") from None
    return path
