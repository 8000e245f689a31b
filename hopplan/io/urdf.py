"""The S3 chain as a URDF, written from the Pinocchio model hopplan builds (model.chain).

The URDF holds the four links and the three revolute joints q4, q5, q6 about z;
the planar root is left to the loader:

    model = pin.buildModelFromUrdf(path, pin.JointModelPlanar())

gives the masses, inertias, joint placements and dynamics of
`model.chain(problem, model.LINKS, free=("q4", "q5", "q6"))`. Every number comes
from that model (its joint placements and body inertias), not from the problem's
geometry again. Each link also gets a massless child `<link>_com` on a fixed joint
at its CoM (Pinocchio keeps those as frames), and a box visual of its drawn size.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pinocchio as pin

from hopplan import model as chains
from hopplan.errors import InputError
from hopplan.io.output import atomic_path
from hopplan.problem import Problem

ROOT_NOTE = ("planar root not included: load with "
             "pinocchio.buildModelFromUrdf(path, pinocchio.JointModelPlanar())")


def _num(x: float) -> str:
    return repr(float(x) + 0.0)  # shortest text that reads back as the same double; no "-0.0"


def _vec(v) -> str:
    return " ".join(_num(x) for x in v)


def _origin(parent: ET.Element, se3: pin.SE3) -> None:
    ET.SubElement(parent, "origin", xyz=_vec(se3.translation), rpy=_vec(pin.rpy.matrixToRpy(se3.rotation)))


def _link(robot: ET.Element, name: str, inertia: pin.Inertia, box_m: tuple[float, float, float]) -> None:
    link = ET.SubElement(robot, "link", name=name)
    inertial = ET.SubElement(link, "inertial")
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


def _limits(problem: Problem, joint: str) -> dict[str, str]:
    """Joint range from the problem file; effort and speed of the servo on q4 only (others are passive)."""
    spec = getattr(problem.joints, joint)
    effort, velocity = (problem.servo.stall_torque_n_m, problem.servo.no_load_speed_rad_s) if joint == "q4" \
        else (0.0, 0.0)
    return {"lower": _num(spec.lower), "upper": _num(spec.upper), "effort": _num(effort),
            "velocity": _num(velocity)}


def to_urdf(problem: Problem) -> str:
    """URDF text of the whole stack (L1..L4 joined by q4, q5, q6), from hopplan's Pinocchio model."""
    ch = chains.model_of(problem).chain(chains.LINKS, free=chains.JOINTS)
    model = ch.model
    robot = ET.Element("robot", name=problem.name)
    robot.append(ET.Comment(f" written by hopplan from {problem.label}; {ROOT_NOTE} "))
    # Joint 1 is the planar root (left to the loader); joint k >= 2 joins links[k-2] and links[k-1].
    for k in range(1, model.njoints):
        name = ch.links[k - 1]
        spec = getattr(problem.links, name)
        width = getattr(spec, "width_m", None) or spec.length_m
        _link(robot, name, model.inertias[k], (spec.length_m, width, width))
        if k == 1:
            continue
        if model.joints[k].shortname() != "JointModelRZ":  # the axis written below
            raise ValueError(f"joint {model.names[k]} is {model.joints[k].shortname()}, not revolute about z")
        joint = ET.SubElement(robot, "joint", name=model.names[k], type="revolute")
        ET.SubElement(joint, "parent", link=ch.links[model.parents[k] - 1])
        ET.SubElement(joint, "child", link=name)
        _origin(joint, model.jointPlacements[k])
        ET.SubElement(joint, "axis", xyz="0 0 1")
        ET.SubElement(joint, "limit", **_limits(problem, model.names[k]))
    ET.indent(robot)
    return '<?xml version="1.0"?>\n' + ET.tostring(robot, encoding="unicode") + "\n"


def write_urdf(problem: Problem, path: str | Path) -> Path:
    """Write the stack's URDF to `path`, whole or not at all; return the path."""
    path = Path(path)
    text = to_urdf(problem)
    try:
        with atomic_path(path) as tmp:
            tmp.write_text(text, encoding="utf-8")
    except OSError as exc:
        raise InputError(f"{path}: cannot write the URDF: {exc.strerror or exc}") from None
    return path
