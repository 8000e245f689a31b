"""Astrobee ROS1 bags (read with `rosbags`, no ROS install): poses, the proximal joint, the gripper goal.

Each robot writes its own bag. Per vehicle this takes the localization pose
(`/loc/pose`, geometry_msgs/PoseStamped, or the EKF's `/gnc/ekf`, ff_msgs/EkfState,
whichever the bag has, or the topic given), and from AB1's bag the proximal joint
by name from `/joint_states` (telemetry) and `/joint_goals` (the setpoints the arm
driver sends, with the gripper goal). Topics may sit under a robot namespace
(`/bumble/loc/pose`): give the namespaces with --ab1/--ab2 to read one bag holding
both robots, or give two bags, AB1's first, each with its own topics.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import cache
from pathlib import Path

import numpy as np

from hopplan.errors import InputError
from hopplan.io.importers.common import PoseTrack, Series, Tracks
from hopplan.problem import Problem

MAGIC = b"#ROSBAG V2.0"
POSE_TOPICS = ("/loc/pose", "/gnc/ekf")
JOINT_STATES = "/joint_states"
JOINT_GOALS = "/joint_goals"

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
def typestore():
    """ROS1 Noetic types plus ff_msgs/EkfState."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC)
    store.register(get_types_from_msg(EKF_STATE_MSG, EKF_STATE_TYPE))
    return store


def is_bag(path: Path) -> bool:
    with path.open("rb") as fh:
        return fh.read(len(MAGIC)) == MAGIC


def _stamp_ns(msg, record_ns: int) -> int:
    """Header stamp [ns]; the bag's record time where the header has none."""
    s = msg.header.stamp
    return s.sec * 1_000_000_000 + s.nanosec if (s.sec or s.nanosec) else record_ns


class _Bag:
    """One open bag: its topics, found by name under an optional robot namespace."""

    def __init__(self, path: Path) -> None:
        from rosbags.highlevel import AnyReader, AnyReaderError
        from rosbags.rosbag1 import ReaderError

        self.path = path
        self.reader = AnyReader([path], default_typestore=typestore())
        try:
            self.reader.open()
        except (AnyReaderError, ReaderError, OSError) as exc:
            raise InputError(f"{path}: cannot read the bag: {exc}") from None
        self.topics = sorted({c.topic for c in self.reader.connections})
        self.start_ns = int(self.reader.start_time)

    def close(self) -> None:
        self.reader.close()

    def find(self, name: str, namespace: str | None) -> str | None:
        """The topic `name` (under `namespace`, or alone / under any one namespace); None if absent."""
        if namespace:
            wanted = "/" + namespace.strip("/") + name
            return wanted if wanted in self.topics else None
        if name in self.topics:
            return name
        under = [t for t in self.topics if t.endswith(name)]
        if len(under) > 1:
            raise InputError(f"{self.path}: {name} is under several namespaces ({', '.join(under)}); name "
                             "the robots with --ab1 NAMESPACE --ab2 NAMESPACE")
        return under[0] if under else None

    def messages(self, topic: str, origin_ns: int):
        """(time [s] from origin_ns, message) of every message on `topic`; integer ns until the
        subtraction keeps the stamps' resolution (a float of Unix time in seconds has only 0.2 us)."""
        conns = [c for c in self.reader.connections if c.topic == topic]
        for conn, record_ns, raw in self.reader.messages(connections=conns):
            msg = self.reader.deserialize(raw, conn.msgtype)
            yield (_stamp_ns(msg, record_ns) - origin_ns) * 1e-9, msg

    def missing(self, what: str) -> InputError:
        return InputError(f"{self.path}: no {what} topic; the bag has: {', '.join(self.topics) or 'no topics'}")


def _pose_track(bag: _Bag, vehicle: str, namespace: str | None, pose_topic: str | None,
                origin_ns: int) -> tuple[PoseTrack, str]:
    names = (pose_topic,) if pose_topic else POSE_TOPICS
    topic = next((t for t in (bag.find(n, namespace) for n in names) if t), None)
    if topic is None:
        raise bag.missing(f"{vehicle} localization ({' or '.join(names)}"
                          + (f" under /{namespace.strip('/')}" if namespace else "") + ")")
    t, p, q = [], [], []
    for stamp, msg in bag.messages(topic, origin_ns):
        pose = msg.pose.pose if hasattr(msg.pose, "pose") else msg.pose  # ...WithCovariance
        t.append(stamp)
        p.append((pose.position.x, pose.position.y, pose.position.z))
        o = pose.orientation
        q.append((o.x, o.y, o.z, o.w))
    track = PoseTrack(f"{vehicle} {topic} in {bag.path}", np.array(t), np.array(p).reshape(-1, 3),
                      np.array(q).reshape(-1, 4))
    return track, topic


def _joint(bag: _Bag, topic: str, joint: str, origin_ns: int) -> Series | None:
    """One joint's position by name from a sensor_msgs/JointState topic; None if it never appears."""
    t, v = [], []
    for stamp, msg in bag.messages(topic, origin_ns):
        if joint in msg.name:
            k = list(msg.name).index(joint)
            if k < len(msg.position):
                t.append(stamp)
                v.append(float(msg.position[k]))
    return Series(f"{joint} on {topic} in {bag.path}", np.array(t), np.array(v)) if t else None


def read_bags(paths: Sequence[Path], problem: Problem, *, ab1: str | None = None, ab2: str | None = None,
              pose_topic: str | None = None) -> Tracks:
    """Both vehicles' tracks from Astrobee bags: two bags (AB1's first), or namespaces --ab1/--ab2."""
    if (ab1 is None) != (ab2 is None):
        raise InputError("give both --ab1 and --ab2 (robot namespaces in the bags), or neither")
    if ab1 is None and len(paths) != 2:
        raise InputError(f"{len(paths)} bag(s) given: give two bags, AB1's then AB2's, or name the robots' "
                         "namespaces with --ab1 NAMESPACE --ab2 NAMESPACE")
    bags = [_Bag(Path(p)) for p in paths]
    try:
        return _read(bags, problem, ab1, ab2, pose_topic)
    finally:
        for bag in bags:
            bag.close()


def _owner(bags: list[_Bag], vehicle: str, namespace: str | None, pose_topic: str | None) -> _Bag:
    """The bag that holds a vehicle's localization under its namespace."""
    names = (pose_topic,) if pose_topic else POSE_TOPICS
    for bag in bags:
        if any(bag.find(n, namespace) for n in names):
            return bag
    raise InputError(f"no bag has {vehicle}'s localization ({' or '.join(names)} under /{namespace.strip('/')}); "
                     f"topics: {', '.join(t for b in bags for t in b.topics)}")


def _read(bags: list[_Bag], problem: Problem, ab1: str | None, ab2: str | None,
          pose_topic: str | None) -> Tracks:
    if ab1 is None:
        bag1, bag2 = bags
    else:
        bag1, bag2 = _owner(bags, "AB1", ab1, pose_topic), _owner(bags, "AB2", ab2, pose_topic)
    origin = min(bag1.start_ns, bag2.start_ns)  # one clock for both robots
    track1, topic1 = _pose_track(bag1, "AB1", ab1, pose_topic, origin)
    track2, topic2 = _pose_track(bag2, "AB2", ab2, pose_topic, origin)
    cfg = problem.tracking
    states, goals = bag1.find(JOINT_STATES, ab1), bag1.find(JOINT_GOALS, ab1)
    q4 = _joint(bag1, states, cfg.proximal_joint, origin) if states else None
    q4_cmd = _joint(bag1, goals, cfg.proximal_joint, origin) if goals else None
    gripper = _joint(bag1, goals, cfg.gripper_joint, origin) if goals else None
    if q4 is None and q4_cmd is None and (states or goals):
        raise InputError(f"{bag1.path}: joint '{cfg.proximal_joint}' (tracking.proximal_joint of "
                         f"{problem.label}) is in neither {states or JOINT_STATES} nor {goals or JOINT_GOALS}")
    sources = sorted({str(b.path) for b in (bag1, bag2)})
    return Tracks(track1, track2, f"hopplan import of Astrobee bag(s) {', '.join(sources)}", q4=q4,
                  q4_cmd=q4_cmd, gripper=gripper, clock_origin_ns=origin,
                  extra_meta={"pose_topics": f"AB1 {topic1}, AB2 {topic2}"})
