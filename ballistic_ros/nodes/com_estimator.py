"""``com_estimator``: segment frames -> filtered COM relative to the stance ankle, and in the lab.

Subscribes ``/ballistic/segments`` and ``/ballistic/joints`` (PoseArray, from marker_ingest) and pairs them by
exact header stamp (a bounded buffer of :data:`PAIR_BUFFER` unmatched messages per topic; both arrive in
stamp order, so pairs complete in stamp order), decodes the pair (``wire.decode_segment_frame``) and feeds the
core ``ComEstimator`` (gap filling, fixed-lag zero-phase FIR, velocities; it resets itself when stamps go
backwards). Each released sample is labelled by the core ``StanceTracker`` (stance foot from the heel
contacts on ``/ballistic/gait_events``, COM along progression relative to that ankle) and published on
``/ballistic/com`` (``sensor_msgs/msg/JointState``, ``wire.encode_com``; layout in wire.py), stamped with its
frame's capture stamp, ``cfg.lag_s`` (+ one sample) after the frame.
"""
from __future__ import annotations

import sys
from collections import OrderedDict
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseArray
from sensor_msgs.msg import JointState

from ballistic_ros import wire
from ballistic_ros.core.com import ComEstimator, StanceTracker
from ballistic_ros.core.records import format_time_ns
from ballistic_ros.nodes.common import EVENT_QOS, STREAM_QOS, BallisticNode, run_node

#: Unmatched segments (or joints) messages kept while waiting for their partner.
PAIR_BUFFER = 200


class ComEstimatorNode(BallisticNode):
    """/ballistic/segments + /ballistic/joints (+ gait events) -> ComEstimator -> /ballistic/com."""

    NODE_NAME = 'com_estimator'

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.estimator: ComEstimator = self.stage(lambda: ComEstimator(self.cfg))
        self.stance: StanceTracker = self.stage(lambda: StanceTracker(self.cfg))
        self._segments: OrderedDict[int, bytes] = OrderedDict()
        self._joints: OrderedDict[int, bytes] = OrderedDict()
        self.com_pub = self.advertise(JointState, self.topics['com'], STREAM_QOS)
        self.subscribe(PoseArray, self.topics['segments'], self.on_segments, STREAM_QOS, watch=True)
        self.subscribe(PoseArray, self.topics['joints'], self.on_joints, STREAM_QOS)
        self.subscribe(DiagnosticArray, self.topics['gait_events'], self.on_event, EVENT_QOS)

    # -- pairing -------------------------------------------------------------------------------------------
    def on_segments(self, raw: bytes) -> None:
        self._pair(raw, self._segments, self._joints, True)

    def on_joints(self, raw: bytes) -> None:
        self._pair(raw, self._joints, self._segments, False)

    def _pair(self, raw: bytes, mine: OrderedDict[int, bytes], other: OrderedDict[int, bytes],
              is_segments: bool) -> None:
        stamp = wire.pose_array_stamp(raw)
        partner = other.pop(stamp, None)
        if partner is None:
            mine[stamp] = raw
            if len(mine) > PAIR_BUFFER:
                old, _ = mine.popitem(last=False)
                what = 'segments' if is_segments else 'joints'
                self.report('unpaired', f'{what} at {format_time_ns(old)} s (and possibly later ones) never '
                                        f'got their {"joints" if is_segments else "segments"} partner: dropped',
                            stamp_ns=old)
            return
        self.clear('unpaired')
        seg_raw, joints_raw = (raw, partner) if is_segments else (partner, raw)
        frame = wire.decode_segment_frame(seg_raw, joints_raw)
        self.seen(frame.stamp_ns, self.topics['segments'])
        samples, issues = self.estimator.add(frame)
        if issues:
            self.publish_issues(issues)
        for s in samples:
            stance, com_x, com_xdot = self.stance.label(s)
            self.com_pub.publish(wire.encode_com(s, stance, com_x, com_xdot))

    # -- events ------------------------------------------------------------------------------------------
    def on_event(self, raw: bytes) -> None:
        self.stance.add_event(wire.decode_event(raw))


def main(argv: list[str] | None = None) -> int:
    return run_node(ComEstimatorNode, argv, exit_process=True)


if __name__ == '__main__':
    sys.exit(main())
