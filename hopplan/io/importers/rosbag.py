"""Astrobee ROS1 bags (read with `rosbags`, no ROS install): poses, the proximal joint, the gripper.

Each robot records its own bags, often a set: an "immediate" and a "delayed" bag
and, for long runs, split ones. Give AB1's bags first, then AB2's: bags that hold
no topic over the same time belong to one robot, the first that repeats a topic
starts AB2's set. With robot namespaces (`/bumble/loc/pose`, --ab1/--ab2) the bags
are pooled and each robot's topics found under its namespace.

Per robot this reads the localization pose (`/loc/truth/pose`, the ground truth, where
the bag has it, else `/loc/pose`, PoseStamped or PoseWithCovarianceStamped, else the
EKF's `/gnc/ekf`, ff_msgs/EkfState, or the topic given), and `/joint_states`
(telemetry) and `/joint_goals` (the setpoints sent, and the arm behaviour's gripper
goal, `top_aft_gripper_joint`, sent once when it opens). Only those topics are
deserialized, each from its own definition in the bag (else the built-in ROS Noetic
and Astrobee types): a topic hopplan does not read may lack its definition.

The robot whose proximal joint moves is AB1: bags given in the other order are
swapped (namespaces given the wrong way round are refused). Without a [tracking]
table the tracked frames are an Astrobee's body frame (ASTROBEE_FRAMES).
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from functools import cache
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from hopplan.errors import InputError
from hopplan.io.importers.tracks import PoseTrack, Series, Tracks
from hopplan.problem import Problem, VehicleTracking

if TYPE_CHECKING:  # rosbags is imported where a bag is read
    from rosbags.typesys.store import Typestore

MAGIC = b"#ROSBAG V2.0"
POSE_TOPICS = ("/loc/truth/pose", "/loc/pose", "/gnc/ekf")
JOINT_STATES = "/joint_states"
JOINT_GOALS = "/joint_goals"
GRIPPER_STATE_JOINT = "top_aft_gripper_left_proximal_joint"  # the URDF's gripper joint in /joint_states
MOVES_DEG = 2.0  # a proximal joint whose telemetry spans more than this moved (AB1's tossed)

# An Astrobee's body frame (x forward, y starboard, z deck; the localization pose's frame; the
# CoM at its origin) on the granite table as the Ames set-up flies them (nasa/astrobee URDF):
# AB1 on its side, its top-aft arm's proximal joint axis (body -y) normal to the table, and L1's
# x axis along the arm at joint angle 0 (body -z), so that q4 is the joint's own angle (driver
# radians, the URDF's limits -120 to 90 deg); AB2 upright (body z normal to the table), its arm
# deployed aft, so L4's x axis (from its joint through the body) is body +x.
ASTROBEE_FRAMES = (
    VehicleTracking(com_offset_m=(0.0, 0.0, 0.0), link_x_axis=(0.0, 0.0, -1.0), proximal_axis=(0.0, -1.0, 0.0)),
    VehicleTracking(com_offset_m=(0.0, 0.0, 0.0), link_x_axis=(1.0, 0.0, 0.0), proximal_axis=(0.0, 0.0, 1.0)),
)

# The fields of Astrobee's EKF state that hopplan reads and their neighbours, as a ROS1
# message definition; bags carry their own definition, this one is for bags without it
# (and for writing test bags).
EKF_STATE_TYPE = "ff_msgs/msg/EkfState"
EKF_STATE_MSG = """\
std_msgs/Header header
string child_frame_id
geometry_msgs/Pose pose
geometry_msgs/Vector3 velocity
geometry_msgs/Vector3 omega
geometry_msgs/Vector3 gyro_bias
geometry_msgs/Vector3 accel
geometry_msgs/Vector3 accel_bias
float32[15] cov_diag
uint8 confidence
uint8 aug_state_enum
uint8 status
uint8 of_count
uint8 ml_count
geometry_msgs/Pose hr_global_pose
float32[50] ml_mahal_dists
bool estimating_bias
"""


@cache
def typestore() -> Typestore:
    """ROS1 Noetic types plus ff_msgs/EkfState."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC)
    store.register(get_types_from_msg(EKF_STATE_MSG, EKF_STATE_TYPE))
    return store


@cache
def _store_for(msgtype: str, msgdef: str):
    """A typestore for one connection: its own definition from the bag, else the built-in types; None
    if neither knows the type."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    if msgdef.strip():
        try:
            store = get_typestore(Stores.EMPTY)
            store.register(get_types_from_msg(msgdef, msgtype))
            store.get_msgdef(msgtype)  # every type it names is defined
            return store
        except Exception:
            pass
    return typestore() if msgtype in typestore().fielddefs else None


def is_bag(path: Path) -> bool:
    """Whether the file starts as a ROS1 bag (`#ROSBAG V2.0`)."""
    with path.open("rb") as fh:
        return fh.read(len(MAGIC)) == MAGIC


def _stamp_ns(msg, record_ns: int) -> int:
    """Header stamp [ns]; the bag's record time where the header has none."""
    s = msg.header.stamp
    return s.sec * 1_000_000_000 + s.nanosec if (s.sec or s.nanosec) else record_ns


class _Bag:
    """One open bag: its topics and their record-time spans; messages deserialized on demand."""

    def __init__(self, path: Path) -> None:
        from rosbags.rosbag1 import Reader, ReaderError

        self.path = path
        self.reader = Reader(path)
        try:
            self.reader.open()
        except (ReaderError, OSError) as exc:
            raise InputError(f"{path}: cannot read the bag: {exc}") from None
        self.spans: dict[str, tuple[int, int]] = {}
        for conn in self.reader.connections:
            times = [e.time for e in self.reader.indexes.get(conn.id, [])]
            if times:
                a, b = self.spans.get(conn.topic, (min(times), max(times)))
                self.spans[conn.topic] = (min(a, min(times)), max(b, max(times)))
        self.topics = sorted({c.topic for c in self.reader.connections})
        self.start_ns = min((a for a, _ in self.spans.values()), default=0)

    def close(self) -> None:
        """Close the bag's reader."""
        self.reader.close()

    def messages(self, topic: str) -> Iterator[tuple[int, Any]]:
        """(stamp [ns], message) of every message on `topic`."""
        conns = [c for c in self.reader.connections if c.topic == topic]
        stores = {}
        for c in conns:
            stores[c.id] = _store_for(c.msgtype, c.msgdef.data)
            if stores[c.id] is None:
                raise InputError(f"{self.path}: {topic} ({c.msgtype}) has no usable message definition in the "
                                 "bag and is not a type hopplan knows")
        from rosbags.rosbag1 import ReaderError

        try:
            for conn, record_ns, raw in self.reader.messages(connections=conns):
                try:
                    msg = stores[conn.id].deserialize_ros1(raw, conn.msgtype)
                except Exception as exc:
                    raise InputError(f"{self.path}: {topic}: a message does not match its type {conn.msgtype} "
                                     f"({exc})") from None
                yield _stamp_ns(msg, record_ns), msg
        except ReaderError as exc:
            raise InputError(f"{self.path}: cannot read {topic}: {exc}") from None

    def overlaps(self, other: _Bag) -> bool:
        """Whether the two bags hold a topic over the same time (so they are two robots' bags)."""
        return any(t in other.spans and self.spans[t][0] <= other.spans[t][1] and other.spans[t][0]
                   <= self.spans[t][1] for t in self.spans)


class _Robot:
    """One robot's bags (a set: immediate, delayed, split), its topics under an optional namespace."""

    def __init__(self, bags: list[_Bag], namespace: str | None = None) -> None:
        self.bags, self.namespace = bags, namespace
        self.topics = sorted({t for b in bags for t in b.topics})
        self.spans = {t: (min(b.spans[t][0] for b in bags if t in b.spans),
                          max(b.spans[t][1] for b in bags if t in b.spans))
                      for t in {t for b in bags for t in b.spans}}

    @property
    def label(self) -> str:
        """The set's bag files, for messages."""
        return ", ".join(str(b.path) for b in self.bags)

    def find(self, name: str) -> str | None:
        """The topic `name` (under the namespace, or alone / under any one namespace); None if absent."""
        if self.namespace:
            wanted = "/" + self.namespace.strip("/") + name
            return wanted if wanted in self.topics else None
        if name in self.topics:
            return name
        under = [t for t in self.topics if t.endswith(name)]
        if len(under) > 1:
            raise InputError(f"{self.label}: {name} is under several namespaces ({', '.join(under)}); name "
                             "the robots with --ab1 NAMESPACE --ab2 NAMESPACE")
        return under[0] if under else None

    def messages(self, topic: str, origin_ns: int) -> Iterator[tuple[float, Any]]:
        """(time [s] from origin_ns, message) on `topic` from every bag of the set; integer ns until the
        subtraction keeps the stamps' resolution (a float of Unix time in seconds has only 0.2 us)."""
        for bag in self.bags:
            if topic in bag.topics:
                for stamp, msg in bag.messages(topic):
                    yield (stamp - origin_ns) * 1e-9, msg

    def missing(self, what: str) -> InputError:
        """The error for a topic the set lacks, listing the topics it has."""
        return InputError(f"{self.label}: no {what} topic; the bag has: {', '.join(self.topics) or 'no topics'}")


def _pose_track(robot: _Robot, vehicle: str, pose_topic: str | None, origin_ns: int) -> tuple[PoseTrack, str]:
    names = (pose_topic,) if pose_topic else POSE_TOPICS
    found = [t for t in (robot.find(n) for n in names) if t]
    topic = next((t for t in found if t in robot.spans), found[0] if found else None)  # one with messages
    if topic is None:
        ns = f" under /{robot.namespace.strip('/')}" if robot.namespace else ""
        raise robot.missing(f"{vehicle} localization ({' or '.join(names)}{ns})")
    t, p, q = [], [], []
    for stamp, msg in robot.messages(topic, origin_ns):
        pose = msg.pose.pose if hasattr(msg.pose, "pose") else msg.pose  # ...WithCovariance
        t.append(stamp)
        p.append((pose.position.x, pose.position.y, pose.position.z))
        o = pose.orientation
        q.append((o.x, o.y, o.z, o.w))
    if not t:
        raise InputError(f"{robot.label}: {topic} has no messages ({vehicle}'s localization)")
    track = PoseTrack(f"{vehicle} {topic} in {robot.label}", np.array(t), np.array(p).reshape(-1, 3),
                      np.array(q).reshape(-1, 4))
    return track, topic


def _joint(robot: _Robot, topic: str | None, joint: str, origin_ns: int) -> Series | None:
    """One joint's position by name from a sensor_msgs/JointState topic; None if it never appears."""
    if topic is None:
        return None
    t, v = [], []
    for stamp, msg in robot.messages(topic, origin_ns):
        if joint in msg.name:
            k = list(msg.name).index(joint)
            if k < len(msg.position):
                t.append(stamp)
                v.append(float(msg.position[k]))
    return Series(f"{joint} on {topic} in {robot.label}", np.array(t), np.array(v)) if t else None


def _sets(bags: list[_Bag]) -> list[list[_Bag]]:
    """AB1's bag set and AB2's: the first bag that holds a topic over the same time as one before it
    starts the second set. Two bags that never overlap are one robot's each."""
    first = [bags[0]]
    for k, bag in enumerate(bags[1:], 1):
        if any(bag.overlaps(b) for b in first):
            rest = bags[k:]
            for i, a in enumerate(rest):
                for b in rest[i + 1:]:
                    if a.overlaps(b):
                        raise InputError(f"{a.path} and {b.path} both hold the same topic over the same time, "
                                         "after AB1's bags: give each robot's bags together, AB1's first")
            return [first, rest]
        first.append(bag)
    if len(bags) == 2:
        return [[bags[0]], [bags[1]]]
    raise InputError(f"{len(bags)} bags, none of which repeats another's topics over the same time: cannot tell "
                     "which are AB1's and which AB2's; give two bags, or each robot's set (AB1's first), or "
                     "name the robots' namespaces with --ab1 NAMESPACE --ab2 NAMESPACE")


def read_bags(paths: Sequence[Path], problem: Problem, *, ab1: str | None = None, ab2: str | None = None,
              pose_topic: str | None = None) -> Tracks:
    """Both vehicles' tracks from Astrobee bags: each robot's bags (AB1's first), or namespaces --ab1/--ab2."""
    if (ab1 is None) != (ab2 is None):
        raise InputError("give both --ab1 and --ab2 (robot namespaces in the bags), or neither")
    if ab1 is None and len(paths) < 2:
        raise InputError(f"{len(paths)} bag(s) given: give two bags, AB1's then AB2's, or name the robots' "
                         "namespaces with --ab1 NAMESPACE --ab2 NAMESPACE")
    bags: list[_Bag] = []
    try:
        for p in paths:
            bags.append(_Bag(Path(p)))
        return _read(bags, problem, ab1, ab2, pose_topic)
    finally:
        for bag in bags:
            bag.close()


def _owner(bags: list[_Bag], vehicle: str, namespace: str, pose_topic: str | None) -> _Robot:
    """The bags that hold a vehicle's topics under its namespace."""
    names = (pose_topic,) if pose_topic else POSE_TOPICS
    mine = [b for b in bags if any(t.startswith("/" + namespace.strip("/") + "/") for t in b.topics)]
    robot = _Robot(mine, namespace)
    if not mine or not any(robot.find(n) for n in names):
        raise InputError(f"no bag has {vehicle}'s localization ({' or '.join(names)} under /{namespace.strip('/')}); "
                         f"topics: {', '.join(sorted({t for b in bags for t in b.topics})) or 'none'}")
    return robot


def _range_deg(series: Series | None) -> float:
    if series is None or not np.isfinite(series.value).any():
        return 0.0
    return math.degrees(float(np.nanmax(series.value) - np.nanmin(series.value)))


def _read(bags: list[_Bag], problem: Problem, ab1: str | None, ab2: str | None,
          pose_topic: str | None) -> Tracks:
    cfg = problem.tracking
    if ab1 is None:
        robots = [_Robot(s) for s in _sets(bags)]
    else:
        robots = [_owner(bags, "AB1", ab1, pose_topic), _owner(bags, "AB2", ab2, pose_topic)]
    origin = min(b.start_ns for r in robots for b in r.bags)  # one clock for both robots
    joints = [_joint(r, r.find(JOINT_STATES), cfg.proximal_joint, origin) for r in robots]
    notes = []
    moved = [_range_deg(j) for j in joints]
    if moved[1] > MOVES_DEG and moved[0] < 0.25 * moved[1]:
        which = [r.label for r in robots]
        if ab1 is not None:
            raise InputError(f"--ab1 {ab1}: its proximal joint spans {moved[0]:.1f} deg while --ab2 {ab2}'s spans "
                             f"{moved[1]:.1f} deg: AB1 is the one that tosses; swap --ab1 and --ab2")
        notes.append(f"bags given AB2's first: the proximal joint moves {moved[1]:.1f} deg in {which[1]} and "
                     f"{moved[0]:.1f} deg in {which[0]}; taken as AB1's: {which[1]}")
        robots.reverse()
        joints.reverse()
    if len(bags) > 2 and ab1 is None:
        notes.append(f"AB1's bags: {robots[0].label}; AB2's bags: {robots[1].label}")
    r1, r2 = robots
    track1, topic1 = _pose_track(r1, "AB1", pose_topic, origin)
    track2, topic2 = _pose_track(r2, "AB2", pose_topic, origin)
    states, goals = r1.find(JOINT_STATES), r1.find(JOINT_GOALS)
    q4 = joints[0]
    q4_cmd = _joint(r1, goals, cfg.proximal_joint, origin)
    if q4 is None and q4_cmd is None and (states or goals):
        raise InputError(f"{r1.label}: joint '{cfg.proximal_joint}' (tracking.proximal_joint of "
                         f"{problem.label}) is in neither {states or JOINT_STATES} nor {goals or JOINT_GOALS}")
    gripper = _joint(r1, goals, cfg.gripper_joint, origin)
    gripper_state = (_joint(r1, states, cfg.gripper_joint, origin)
                     or _joint(r1, states, GRIPPER_STATE_JOINT, origin))
    own = not set(map(id, r1.bags)) & set(map(id, r2.bags))
    sources = sorted({str(b.path) for r in robots for b in r.bags})
    return Tracks(track1, track2, f"hopplan import of Astrobee bag(s) {', '.join(sources)}", q4=q4,
                  q4_cmd=q4_cmd, gripper=gripper, gripper_state=gripper_state, clock_origin_ns=origin,
                  own_clocks=own, frames=ASTROBEE_FRAMES, notes=tuple(notes),
                  frames_label="Astrobee body frame (AB1 on its side, AB2 upright)",
                  extra_meta={"pose_topics": f"AB1 {topic1}, AB2 {topic2}"})
