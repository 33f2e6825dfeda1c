"""``checker``: COM + gait events -> one verdict per toe-off.

Subscribes ``/ballistic/com`` (``wire.decode_com``) and ``/ballistic/gait_events`` (``wire.decode_event``) and
feeds the core ``StepChecker`` (it resets itself when either stream's stamps go backwards, so no verdict
spans a bag loop or a restarted source). Each step is published on ``/ballistic/steps`` (DiagnosticArray with
one DiagnosticStatus 'ballistic_ros/step', the contract's KeyValues, header stamp = toe-off time,
``wire.encode_step``); a failing step (level WARN) is also published, the same bytes, on
``/ballistic/warnings``. One log line per step. A verdict leaves as soon as the first COM sample at or after
the toe-off arrives, i.e. the COM filter's fixed lag after the toe-off (plus transport).
"""
from __future__ import annotations

import sys
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import JointState

from ballistic_ros import wire
from ballistic_ros.core.records import Step, format_time_ns
from ballistic_ros.core.steps import StepChecker
from ballistic_ros.nodes.common import EVENT_QOS, STREAM_QOS, BallisticNode, run_node


class CheckerNode(BallisticNode):
    """/ballistic/com + /ballistic/gait_events -> StepChecker -> /ballistic/steps (+ warnings)."""

    NODE_NAME = 'checker'

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.checker: StepChecker = self.stage(lambda: StepChecker(self.cfg))
        self.steps_pub = self.advertise(DiagnosticArray, self.topics['steps'], EVENT_QOS)
        self.subscribe(JointState, self.topics['com'], self.on_com, STREAM_QOS, watch=True)
        self.subscribe(DiagnosticArray, self.topics['gait_events'], self.on_event, EVENT_QOS)

    def on_com(self, raw: bytes) -> None:
        sample, _stance, _x, _xdot = wire.decode_com(raw)
        self.seen(sample.stamp_ns, self.topics['com'])
        self._emit(*self.checker.add_com(sample))

    def on_event(self, raw: bytes) -> None:
        self._emit(*self.checker.add_event(wire.decode_event(raw)))

    def _emit(self, steps: list[Step], issues: list[Any]) -> None:
        if issues:
            self.publish_issues(issues)
        for step in steps:
            raw = wire.encode_step(step, self.subject_id)
            self.steps_pub.publish(raw)
            verdict = 'holds' if step.holds else 'FAILS'
            line = (f'step {step.step} {step.side} toe-off at {format_time_ns(step.toe_off_ns)} s: {verdict} '
                    f'(energy {step.energy:+.3f} J/kg, margin {step.margin:+.3f} m)')
            if step.holds:
                self.get_logger().info(line)
            else:
                self.warnings_pub.publish(raw)
                self.get_logger().warning(line)


def main(argv: list[str] | None = None) -> int:
    return run_node(CheckerNode, argv, exit_process=True)


if __name__ == '__main__':
    sys.exit(main())
