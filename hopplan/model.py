"""The planar S3 chain in Pinocchio: the one place that turns a problem file into geometry.

Links L1..L4 hang in a chain joined by q4 (L1-L2), q5 (L2-L3) and q6 (L3-L4). A
`Chain` is a free-floating Pinocchio model of a contiguous run of those links:
a planar root joint on its first link (frame at that link's CoM) and the
joints between its links, of which only the *free* ones stay in the dynamics;
the others are locked at their initial value with `pin.buildReducedModel`.
Chains are built only through a `HopModel` (built once from the problem, kept):

    model = HopModel(problem)
    toss:       model.chain(("L1", "L2", "L3", "L4"), free=("q4",))
    AB1 coast:  model.chain(("L1", "L2"), free=("q4",))
    AB2 coast:  model.chain(("L3", "L4"), free=())

Pinocchio's planar joint stores q = (x, y, cos th, sin th) and its velocity
(vx, vy, w) in the root frame; `configuration` and `root_pose` convert.
"""

from __future__ import annotations

import functools
from collections import OrderedDict
from collections.abc import Callable, Hashable, Mapping, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import TYPE_CHECKING, TypeVar

import numpy as np
import pinocchio as pin

from hopplan.names import BODY_LINK as BODY_LINK  # re-exported: hopplan.names is their home
from hopplan.names import JOINTS, LINKS, VEHICLES
from hopplan.problem import Problem

if TYPE_CHECKING:
    from hopplan.symbolic import TossMaps

T = TypeVar("T")


def _anchors(problem: Problem) -> dict[str, tuple[np.ndarray | None, np.ndarray | None]]:
    """Vectors from each link's CoM to its inbound and outbound joint, in the link frame (Eq. 12)."""
    L = problem.links
    half = {name: getattr(L, name).length_m / 2 for name in LINKS}
    return {
        "L1": (None, np.array([half["L1"], 0.0]) + np.array(L.L1.joint_offset_m)),
        "L2": (np.array([-half["L2"], 0.0]), np.array([half["L2"], 0.0])),
        "L3": (np.array([-half["L3"], 0.0]), np.array([half["L3"], 0.0])),
        "L4": (np.array([-half["L4"], 0.0]) + np.array(L.L4.joint_offset_m), None),
    }


def _se3(xy: np.ndarray) -> pin.SE3:
    return pin.SE3(np.eye(3), np.array([xy[0], xy[1], 0.0]))


def _inertia(mass_kg: float, izz: float, lever: np.ndarray) -> pin.Inertia:
    # Only z matters in the plane; x and y get izz too so the tensor is valid.
    return pin.Inertia(mass_kg, np.array([lever[0], lever[1], 0.0]), np.diag([izz, izz, izz]))


@dataclass(frozen=True, eq=False)
class Chain:
    """A free-floating planar chain: constant Pinocchio model plus the names that index it."""

    model: pin.Model
    links: tuple[str, ...]
    joints: tuple[str, ...]  # free joints, in velocity order after the 3 root coordinates
    frame_ids: dict[str, int]  # link name -> frame at that link's CoM
    locked: dict[str, float]  # locked joint -> its angle [rad]
    mass_kg: float

    @property
    def nj(self) -> int:
        """Number of free joints."""
        return len(self.joints)

    def data(self) -> pin.Data:
        """Fresh Pinocchio data (work space) for this chain's model."""
        return self.model.createData()

    def joint_index(self, name: str) -> int:
        """Velocity index of a free joint."""
        return 3 + self.joints.index(name)


def _build_chain(
    model: HopModel,
    links: Sequence[str],
    free: Sequence[str],
    locked_at: dict[str, float] | None,
) -> Chain:
    """Build the chain of `links` (contiguous, in L1..L4 order) with only `free` joints moving."""
    problem = model.problem
    links = tuple(links)
    joint_names = inner_joints(links)
    unknown = set(free) - set(joint_names)
    if unknown:
        raise ValueError(f"free joints {sorted(unknown)} are not inside {links}")
    ref = {j: getattr(problem.joints, j).initial for j in joint_names}
    ref.update({j: a for j, a in (locked_at or {}).items() if j in ref})

    arms = model.anchors
    pm = pin.Model()
    pm.name = "+".join(links)
    parent, inbound = 0, np.zeros(2)
    placement = pin.SE3.Identity()
    frame_ids: dict[str, int] = {}
    for k, name in enumerate(links):
        if k == 0:
            jid = pm.addJoint(0, pin.JointModelPlanar(), placement, "root")
        else:
            jid = pm.addJoint(parent, pin.JointModelRZ(), placement, joint_names[k - 1])
            inbound = arms[name][0]
        joint_frame = pm.addJointFrame(jid)
        lever = -inbound  # from the joint frame to the link CoM, in the link frame
        pm.appendBodyToJoint(jid, _inertia(model.mass[name], model.inertia[name], lever), pin.SE3.Identity())
        frame_ids[name] = pm.addFrame(
            pin.Frame(name, jid, joint_frame, _se3(lever), pin.FrameType.BODY)
        )
        if k + 1 < len(links):
            placement = _se3(arms[name][1] - inbound)
        parent = jid

    lock = [pm.getJointId(j) for j in joint_names if j not in free]
    if lock:
        q_ref = pin.neutral(pm)
        for j in joint_names:
            q_ref[pm.joints[pm.getJointId(j)].idx_q] = ref[j]
        pm = pin.buildReducedModel(pm, lock, q_ref)
        frame_ids = {name: pm.getFrameId(name) for name in links}
    free_order = tuple(j for j in joint_names if j in free)
    return Chain(
        model=pm,
        links=links,
        joints=free_order,
        frame_ids=frame_ids,
        locked={j: ref[j] for j in joint_names if j not in free},
        mass_kg=sum(model.mass[n] for n in links),
    )


def configuration(x: float, y: float, theta: float, joints: Sequence[float] = ()) -> np.ndarray:
    """Pinocchio configuration of a chain from the root pose and free joint angles."""
    return np.array([x, y, np.cos(theta), np.sin(theta), *joints])


def root_pose(q: np.ndarray) -> tuple[float, float, float]:
    """(x, y, theta) of the root link from a Pinocchio configuration."""
    return float(q[0]), float(q[1]), float(np.arctan2(q[3], q[2]))


def link_poses(ch: Chain, data: pin.Data, q: np.ndarray) -> dict[str, tuple[float, float, float]]:
    """(x, y, theta) of every link CoM frame of the chain."""
    pin.framesForwardKinematics(ch.model, data, q)
    out = {}
    for name, fid in ch.frame_ids.items():
        M = data.oMf[fid]
        out[name] = (M.translation[0], M.translation[1], float(np.arctan2(M.rotation[1, 0], M.rotation[0, 0])))
    return out


def point(ch: Chain, data: pin.Data, link: str, local_xy: np.ndarray) -> np.ndarray:
    """Table-frame position of a point fixed in a link (after link_poses/frame kinematics)."""
    M = data.oMf[ch.frame_ids[link]]
    return (M.translation + M.rotation @ np.array([local_xy[0], local_xy[1], 0.0]))[:2]


def frame_velocity(ch: Chain, data: pin.Data, link: str) -> np.ndarray:
    """(vx, vy, w) of a link CoM in the table frame; needs forwardKinematics with v first."""
    m = pin.getFrameVelocity(ch.model, data, ch.frame_ids[link], pin.LOCAL_WORLD_ALIGNED)
    return np.array([m.linear[0], m.linear[1], m.angular[2]])


def link_angles(ch: Chain, theta_root: float, joints: Sequence[float]) -> dict[str, float]:
    """Unwrapped angle of every link: the root angle plus the joints before it (docs/physics.md)."""
    angle, out = theta_root, {}
    free = dict(zip(ch.joints, joints))
    first = LINKS.index(ch.links[0])
    for k, name in enumerate(ch.links):
        if k:
            j = JOINTS[first + k - 1]
            angle += free[j] if j in free else ch.locked[j]
        out[name] = angle
    return out


@dataclass(frozen=True)
class VehicleMomentum:
    """A vehicle's momentum when the grippers part: what its coast starts from (table frame)."""

    com: tuple  # CoM position (x, y) [m]
    velocity: tuple  # CoM velocity (vx, vy) [m/s]
    spin_momentum: object  # angular momentum about its CoM [N m s]


def handoff(model: HopModel, links: Mapping[str, Sequence], impulse_n_s: Sequence | None = None,
            grasp: Sequence | None = None) -> dict[str, VehicleMomentum]:
    """The release hand-off, written once for every path that needs it: each vehicle keeps the
    momentum its links have at the separation instant, plus the release impulse [N s] on AB1 at
    the grasp point (x, y) [m] and the opposite one on AB2.

    `links`: each link's (x, y, theta, vx, vy, w) in the table frame then. Plain arithmetic, so the
    entries may be numbers (the simulators) or CasADi expressions (`symbolic.TossMaps.launch`)."""
    out = {}
    for vehicle, sign in (("AB1", 1.0), ("AB2", -1.0)):
        names = VEHICLES[vehicle]
        m = model.vehicle_mass(vehicle)
        cx, cy, vx, vy = (sum(model.mass[n] * links[n][k] for n in names) / m for k in (0, 1, 3, 4))
        spin = sum(model.mass[n] * ((links[n][0] - cx) * (links[n][4] - vy) - (links[n][1] - cy) * (links[n][3] - vx))
                   + model.inertia[n] * links[n][5] for n in names)
        if impulse_n_s is not None:
            jx, jy = sign * impulse_n_s[0], sign * impulse_n_s[1]
            vx, vy = vx + jx / m, vy + jy / m
            spin = spin + (grasp[0] - cx) * jy - (grasp[1] - cy) * jx
        out[vehicle] = VehicleMomentum((cx, cy), (vx, vy), spin)
    return out


def inner_joints(links: Sequence[str]) -> tuple[str, ...]:
    """The joints between a contiguous run of links (L1..L4 order), e.g. (q4,) for AB1."""
    links = tuple(links)
    first = LINKS.index(links[0])
    if links != LINKS[first : first + len(links)]:
        raise ValueError(f"links {links} are not a contiguous run of {LINKS}")
    return JOINTS[first : first + len(links) - 1]


def lru(store: OrderedDict, key: Hashable, make: Callable[[], T], size: int) -> T:
    """`make()` kept in `store` under `key`, the `size` most recently used kept."""
    if key in store:
        store.move_to_end(key)
        return store[key]
    value = store[key] = make()
    if len(store) > size:
        store.popitem(last=False)
    return value


@dataclass(frozen=True, eq=False)
class HopModel:
    """One hop set-up's mechanics, built once from a problem: the only reader of `problem.links`.

    Holds what every algorithm needs of the four links (masses, inertias, joint anchors, body
    sizes), builds each phase's Pinocchio chain on demand and keeps it, and keeps the CasADi
    functions generated from those chains. Caches hang on this object (`cached`): make one model
    per problem and pass it around (`with_mass` makes the model of a changed problem, with its
    own caches).
    """

    problem: Problem
    mass: dict[str, float] = field(init=False)  # link -> mass [kg]
    inertia: dict[str, float] = field(init=False)  # link -> inertia about its CoM [kg m^2]
    length: dict[str, float] = field(init=False)  # link -> length along its x axis [m]
    width: dict[str, float] = field(init=False)  # link -> drawn width [m] (a body without one: its length)
    anchors: dict[str, tuple[np.ndarray | None, np.ndarray | None]] = field(init=False)
    _geometry_cache: dict = field(default_factory=dict, repr=False)  # shared with with_mass's models
    _chains: dict = field(init=False, repr=False)
    _cache: dict = field(init=False, repr=False)

    def __post_init__(self) -> None:
        specs = {n: getattr(self.problem.links, n) for n in LINKS}
        set_ = object.__setattr__
        set_(self, "mass", {n: s.mass_kg for n, s in specs.items()})
        set_(self, "inertia", {n: s.inertia_kg_m2 for n, s in specs.items()})
        set_(self, "length", {n: s.length_m for n, s in specs.items()})
        set_(self, "width", {n: s.width_m or s.length_m for n, s in specs.items()})
        set_(self, "anchors", _anchors(self.problem))
        set_(self, "_chains", {})
        set_(self, "_cache", {})

    @property
    def label(self) -> str:
        """The problem's label (its name and file), for messages and reports."""
        return self.problem.label

    @property
    def total_mass(self) -> float:
        """Mass of the whole stack [kg]."""
        return sum(self.mass.values())

    def vehicle_mass(self, vehicle: str) -> float:
        """Mass of one vehicle (its two links) [kg]."""
        return sum(self.mass[n] for n in VEHICLES[vehicle])

    def chain(self, links: Sequence[str] = LINKS, free: Sequence[str] = ("q4",),
              locked_at: dict[str, float] | None = None) -> Chain:
        """The chain of `links` (contiguous, L1..L4 order) with only `free` joints moving, the others
        locked at `locked_at` or the problem's initial angles; built once and kept."""
        key = (tuple(links), tuple(free), tuple(sorted((locked_at or {}).items())))
        if key not in self._chains:
            self._chains[key] = _build_chain(self, links, free, locked_at)
        return self._chains[key]

    def cached(self, key: Hashable, make: Callable[[], T], size: int | None = None, geometry: bool = False) -> T:
        """`make()`, kept on this model under `key` (what hangs on a model: symbolic functions,
        solvers, shapes). With `size`, the keys sharing key[0] form an LRU of that many. With
        `geometry` (what depends on the links' lengths and anchors only, or whose key holds the
        masses it reads), it is shared with the models `with_mass` makes from this one."""
        store = self._geometry_cache if geometry else self._cache
        if size is not None:
            return lru(store.setdefault(("lru", key[0]), OrderedDict()), key, make, size)
        if key not in store:
            store[key] = make()
        return store[key]

    @cached_property
    def toss_maps(self) -> TossMaps:
        """The zero-momentum toss as CasADi functions of (q4, q4dot) (`symbolic.toss_maps`)."""
        from hopplan.symbolic import toss_maps

        return toss_maps(self)

    def with_mass(self, link: str, mass_kg: float) -> HopModel:
        """The model of the same set-up with one link's mass changed: a new model with its own
        caches (only what depends on the geometry alone is shared)."""
        return HopModel(self.problem.with_mass(link, mass_kg), self._geometry_cache)


@functools.lru_cache(maxsize=16)
def model_of(problem: Problem) -> HopModel:
    """The `HopModel` of `problem`, one per problem value and process: what a sweep's worker
    processes build from the problem they are sent (sweep.PairFlyer pickles as its problem)."""
    return HopModel(problem)
