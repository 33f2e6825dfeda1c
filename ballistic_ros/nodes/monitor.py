"""``monitor``: the four ballistic_ros nodes in one process, on one executor.

marker_ingest, com_estimator, gait_events and checker, exactly as the separate executables (same node names,
parameters, topics and QoS), spun by one EventsExecutor (see nodes/common.py). One process instead of four:
less CPU and memory, one thing to start. The first fault in any of the four ends the process (exit status 1,
or 2 for a parameter found invalid once the marker rate is known), as it ends a separate node.
"""
from __future__ import annotations

import sys

from ballistic_ros.nodes.checker import CheckerNode
from ballistic_ros.nodes.com_estimator import ComEstimatorNode
from ballistic_ros.nodes.common import run_node
from ballistic_ros.nodes.gait_events import GaitEventsNode
from ballistic_ros.nodes.marker_ingest import MarkerIngest

NODES = (MarkerIngest, ComEstimatorNode, GaitEventsNode, CheckerNode)


def main(argv: list[str] | None = None) -> int:
    return run_node(NODES, argv, exit_process=True)


if __name__ == '__main__':
    sys.exit(main())
