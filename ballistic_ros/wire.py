"""Our topics on the wire: core records <-> CDR bytes, one codec for nodes and converter.

The nodes subscribe with ``raw=True`` and publish bytes, and the offline converter writes
the same bytes into OUT/derived/, so live and offline messages are identical by
construction. ROS-free (rosbags typestore for CDR; numpy fast paths in bagio for the
high-rate inputs). Message types chosen where the contract leaves them open:

- /ballistic/segments: geometry_msgs/msg/PoseArray, 7 poses (records.SEGMENT_NAMES),
  position = segment COM, orientation = shortest-arc rotation of lab z onto the segment's
  long axis (HAT hip->shoulder, thigh knee->hip, shank ankle->knee, foot heel->toe).
- /ballistic/joints (extension): PoseArray of records.JOINT_NAMES positions, identity
  orientation.
- /ballistic/com: sensor_msgs/msg/JointState with the named entries COM_FIELDS: position
  (m) and velocity (m/s) of each; ``stance`` is 0 unknown, 1 left, 2 right.
- /ballistic/gait_events and /reference/gait_events: diagnostic_msgs/msg/DiagnosticArray,
  one status named 'ballistic_ros/gait_event', values time, foot, kind, source; header
  stamp = event time.
- /ballistic/steps, /ballistic/warnings: DiagnosticArray per the contract.
"""
from __future__ import annotations

from typing import Any

import numpy as np
from rosbags.typesys import Stores, get_typestore

from .bagio import decode_pointcloud_xyz, decode_wrench_fz
from .core.errors import InputError
from .core.records import (JOINT_NAMES, NS_PER_S, SEGMENT_NAMES, ComSample, GaitEvent, QualityIssue,
                           SegmentFrame, Step, format_time_ns, parse_time_ns)
from .core.segments import axis_to_quaternion

__all__ = ["decode_pointcloud_xyz", "decode_wrench_fz"]

POSE_ARRAY = "geometry_msgs/msg/PoseArray"
JOINT_STATE = "sensor_msgs/msg/JointState"
DIAGNOSTIC_ARRAY = "diagnostic_msgs/msg/DiagnosticArray"
MARKER_ARRAY = "visualization_msgs/msg/MarkerArray"
POINTCLOUD2 = "sensor_msgs/msg/PointCloud2"
WRENCH_STAMPED = "geometry_msgs/msg/WrenchStamped"

#: Entry names of /ballistic/com (JointState.name), in order.
COM_FIELDS: tuple[str, ...] = ("com_x", "lab_x", "lab_y", "lab_z", "left_x", "left_y", "left_z",
                               "right_x", "right_y", "right_z", "stance", "interpolated")
STANCE_CODE = {None: 0.0, "left": 1.0, "right": 2.0}
STEP_STATUS_NAME = "ballistic_ros/step"
EVENT_STATUS_NAME = "ballistic_ros/gait_event"
LEVELS = {"OK": 0, "WARN": 1, "ERROR": 2}

TS = get_typestore(Stores.ROS2_JAZZY)
_T = TS.types
_Time, _Header = _T["builtin_interfaces/msg/Time"], _T["std_msgs/msg/Header"]
_Pose, _Point, _Quat = _T["geometry_msgs/msg/Pose"], _T["geometry_msgs/msg/Point"], _T["geometry_msgs/msg/Quaternion"]
_PoseArray, _JointState = _T[POSE_ARRAY], _T[JOINT_STATE]
_DiagArray, _DiagStatus = _T[DIAGNOSTIC_ARRAY], _T["diagnostic_msgs/msg/DiagnosticStatus"]
_KeyValue = _T["diagnostic_msgs/msg/KeyValue"]


def header(stamp_ns: int, frame_id: str = "mocap") -> Any:
    """std_msgs/Header for a capture stamp in ns (sec may be negative, nanosec in [0, 1e9))."""
    sec, nsec = divmod(int(stamp_ns), NS_PER_S)
    return _Header(stamp=_Time(sec=sec, nanosec=nsec), frame_id=frame_id)


def stamp_of(hdr: Any) -> int:
    """Capture stamp (ns) of a deserialised header."""
    return int(hdr.stamp.sec) * NS_PER_S + int(hdr.stamp.nanosec)


def serialize(msg: Any, msgtype: str) -> bytes:
    return bytes(TS.serialize_cdr(msg, msgtype))


def deserialize(raw: bytes | memoryview, msgtype: str) -> Any:
    try:
        return TS.deserialize_cdr(bytes(raw), msgtype)
    except Exception as exc:  # rosbags raises assorted errors on truncated data
        raise InputError(f"malformed {msgtype}: {exc}") from None


# -- segments / joints -----------------------------------------------------------------
def _poses(positions: np.ndarray, quats: np.ndarray | None) -> list[Any]:
    out = []
    for i, p in enumerate(positions):
        q = quats[i] if quats is not None else (0.0, 0.0, 0.0, 1.0)
        out.append(_Pose(position=_Point(x=float(p[0]), y=float(p[1]), z=float(p[2])),
                         orientation=_Quat(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3]))))
    return out


def encode_segments(frame: SegmentFrame) -> bytes:
    """/ballistic/segments PoseArray (7 poses) for a segment frame."""
    quats = axis_to_quaternion(frame.seg_axis)
    return serialize(_PoseArray(header=header(frame.stamp_ns), poses=_poses(frame.seg_com, quats)), POSE_ARRAY)


def encode_joints(frame: SegmentFrame) -> bytes:
    """/ballistic/joints PoseArray (joint centres and foot landmarks)."""
    return serialize(_PoseArray(header=header(frame.stamp_ns), poses=_poses(frame.joints, None)), POSE_ARRAY)


def _pose_array(raw: bytes | memoryview, count: int, what: str) -> tuple[int, np.ndarray, np.ndarray]:
    msg = deserialize(raw, POSE_ARRAY)
    if len(msg.poses) != count:
        raise InputError(f"{what}: expected {count} poses, got {len(msg.poses)}")
    pos = np.array([[p.position.x, p.position.y, p.position.z] for p in msg.poses], dtype=float)
    quat = np.array([[p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w]
                     for p in msg.poses], dtype=float)
    return stamp_of(msg.header), pos, quat


def quaternion_z_axis(quat: np.ndarray) -> np.ndarray:
    """The rotated lab z axis (..., 3) of quaternions (..., 4) (x, y, z, w)."""
    x, y, z, w = (quat[..., i] for i in range(4))
    return np.stack([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)], axis=-1)


def decode_segment_frame(segments_raw: bytes | memoryview, joints_raw: bytes | memoryview) -> SegmentFrame:
    """SegmentFrame from a /ballistic/segments and the /ballistic/joints of the same stamp."""
    stamp, seg_com, quat = _pose_array(segments_raw, len(SEGMENT_NAMES), "segments")
    stamp_j, joints, _ = _pose_array(joints_raw, len(JOINT_NAMES), "joints")
    if stamp_j != stamp:
        raise InputError(f"segments stamp {format_time_ns(stamp)} != joints stamp {format_time_ns(stamp_j)}")
    return SegmentFrame(stamp, seg_com, quaternion_z_axis(quat), joints)


def pose_array_stamp(raw: bytes | memoryview) -> int:
    """The header stamp (ns) of a PoseArray without decoding the poses."""
    b = bytes(raw[4:12])
    sec = int.from_bytes(b[0:4], "little", signed=True)
    nsec = int.from_bytes(b[4:8], "little")
    return sec * NS_PER_S + nsec


# -- COM ---------------------------------------------------------------------------------
def encode_com(sample: ComSample, stance: str | None, com_x: float, com_xdot: float) -> bytes:
    """/ballistic/com JointState (COM_FIELDS) for a COM sample and its display labels."""
    pos = [com_x, *sample.lab, *sample.rel_left, *sample.rel_right, STANCE_CODE[stance],
           1.0 if sample.interpolated else 0.0]
    vel = [com_xdot, *sample.lab_vel, *sample.rel_left_vel, *sample.rel_right_vel, float("nan"), float("nan")]
    msg = _JointState(header=header(sample.stamp_ns), name=list(COM_FIELDS),
                      position=np.array(pos, dtype=np.float64), velocity=np.array(vel, dtype=np.float64),
                      effort=np.zeros(0, dtype=np.float64))
    return serialize(msg, JOINT_STATE)


def decode_com(raw: bytes | memoryview) -> tuple[ComSample, str | None, float, float]:
    """Inverse of encode_com: (sample, stance, com_x, com_xdot)."""
    msg = deserialize(raw, JOINT_STATE)
    if tuple(msg.name) != COM_FIELDS:
        raise InputError(f"/ballistic/com: unexpected JointState names {list(msg.name)[:4]}...")
    p, v = np.asarray(msg.position, dtype=float), np.asarray(msg.velocity, dtype=float)
    stance = {1.0: "left", 2.0: "right"}.get(float(p[10]))
    sample = ComSample(stamp_of(msg.header), p[1:4].copy(), v[1:4].copy(), p[4:7].copy(), v[4:7].copy(),
                       p[7:10].copy(), v[7:10].copy(), bool(p[11] == 1.0))
    return sample, stance, float(p[0]), float(v[0])


# -- events --------------------------------------------------------------------------
def encode_event(event: GaitEvent, subject_id: str) -> bytes:
    """A gait event as a DiagnosticArray with one 'ballistic_ros/gait_event' status."""
    values = {"time": format_time_ns(event.stamp_ns), "foot": event.foot, "kind": event.kind,
              "source": event.source}
    status = _DiagStatus(level=0, name=EVENT_STATUS_NAME,
                         message=f"{event.kind} {event.foot} ({event.source})", hardware_id=subject_id,
                         values=[_KeyValue(key=k, value=v) for k, v in values.items()])
    return serialize(_DiagArray(header=header(event.stamp_ns, ""), status=[status]), DIAGNOSTIC_ARRAY)


def decode_event(raw: bytes | memoryview) -> GaitEvent:
    """Inverse of encode_event (InputError if it is not a gait-event array)."""
    msg = deserialize(raw, DIAGNOSTIC_ARRAY)
    if len(msg.status) != 1 or msg.status[0].name != EVENT_STATUS_NAME:
        raise InputError("gait events: expected one DiagnosticStatus named 'ballistic_ros/gait_event'")
    v = {kv.key: kv.value for kv in msg.status[0].values}
    try:
        foot, kind, source = v["foot"], v["kind"], v.get("source", "reference")
        stamp = parse_time_ns(v["time"]) if "time" in v else stamp_of(msg.header)
    except (KeyError, ValueError) as exc:
        raise InputError(f"gait events: bad values ({exc})") from None
    if foot not in ("left", "right") or kind not in ("heel_contact", "toe_off") \
            or source not in ("load", "kinematic", "reference"):
        raise InputError(f"gait events: bad foot/kind/source {foot!r}/{kind!r}/{source!r}")
    return GaitEvent(stamp, foot, kind, source)  # type: ignore[arg-type]


# -- steps and warnings ------------------------------------------------------------------
def step_status(step: Step, subject_id: str) -> Any:
    """The contract's DiagnosticStatus for one step verdict."""
    return _DiagStatus(level=0 if step.holds else 1, name=STEP_STATUS_NAME, message=step.sentence(),
                       hardware_id=subject_id,
                       values=[_KeyValue(key=k, value=v) for k, v in step.values().items()])


def encode_step(step: Step, subject_id: str) -> bytes:
    """/ballistic/steps message: stamped with the toe-off time."""
    return serialize(_DiagArray(header=header(step.toe_off_ns, ""), status=[step_status(step, subject_id)]),
                     DIAGNOSTIC_ARRAY)


def encode_issue(issue: QualityIssue, subject_id: str) -> bytes:
    """/ballistic/warnings message for a data-quality problem (name ballistic_ros/<node>)."""
    values = [_KeyValue(key="time", value=format_time_ns(issue.stamp_ns))]
    values += [_KeyValue(key=k, value=v) for k, v in issue.values.items()]
    status = _DiagStatus(level=LEVELS[issue.level], name=f"ballistic_ros/{issue.node}", message=issue.message,
                         hardware_id=subject_id, values=values)
    return serialize(_DiagArray(header=header(issue.stamp_ns, ""), status=[status]), DIAGNOSTIC_ARRAY)


def decode_diagnostics(raw: bytes | memoryview) -> list[tuple[int, str, str, dict[str, str]]]:
    """(level, name, message, values) of every status in a DiagnosticArray."""
    msg = deserialize(raw, DIAGNOSTIC_ARRAY)
    out = []
    for s in msg.status:
        level = s.level if isinstance(s.level, int) else int.from_bytes(bytes(s.level), "little")
        out.append((int(level), s.name, s.message, {kv.key: kv.value for kv in s.values}))
    return out


# -- markers ---------------------------------------------------------------------------
def decode_marker_array(raw: bytes | memoryview, names: tuple[str, ...]) -> tuple[int, np.ndarray]:
    """visualization_msgs/MarkerArray (label in ns, position in pose.position) -> (stamp of
    the first marker, (N, 3) in marker-set order; markers absent from the array are NaN)."""
    msg = deserialize(raw, MARKER_ARRAY)
    if not msg.markers:
        raise InputError("MarkerArray: no markers")
    index = {n: i for i, n in enumerate(names)}
    xyz = np.full((len(names), 3), np.nan)
    for m in msg.markers:
        i = index.get(m.ns)
        if i is not None:
            p = m.pose.position
            xyz[i] = (p.x, p.y, p.z)
    return stamp_of(msg.markers[0].header), xyz
