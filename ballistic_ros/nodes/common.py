"""Adapter plumbing shared by the ballistic_ros nodes (no science here).

Every node is a small :class:`BallisticNode` subclass: it decodes raw CDR input with
:mod:`ballistic_ros.wire`, feeds one core stage and publishes the encoded records. This module holds what
they share: the Config built from the node's ROS parameters, QoS profiles, the warnings publisher,
once-per-episode reporting, a wall-clock stale-input watchdog, and :func:`run_node`.

Parameters
    Every parameter given to the node (``--ros-args --params-file FILE``, ``-p name:=value``; the
    ``/**`` section and the node's own section) is declared (dynamic typing) and passed, flat, as
    ``overrides`` to :func:`ballistic_ros.core.config.load_config`, which overlays the packaged
    ``config/ballistic.yaml`` and the marker-set file, so the nodes and the offline tools resolve the same
    Config. An empty YAML list (``[]``) reaches rclpy as an unset parameter and is read as ``[]``. An invalid
    configuration makes the node refuse to start: one line ``invalid parameter <name>: <why>`` on stderr
    (rclpy logger, level ERROR) and exit status 2. ``use_sim_time`` is left to rclpy: data time always
    comes from the header stamps, never from the node clock.

QoS (names are the ``topics.*`` defaults, remapping applies on top)

    =====================================  =========  ===========  ===========  =======================
    topic                                  role       reliability  durability   history
    =====================================  =========  ===========  ===========  =======================
    /mocap/markers, /insole/*, /gait/*,    input      reliable*    volatile     KEEP_ALL*
    /reference/gait_events
    /ballistic/segments, /segment_frame,   out + in   reliable     volatile     KEEP_ALL
    /com
    /ballistic/gait_events, /steps         out + in   reliable     volatile     KEEP_LAST 100
    /ballistic/warnings                    out        reliable     transient    KEEP_LAST 100
                                                                   local
    =====================================  =========  ===========  ===========  =======================

    (*) ``topics.input_reliability`` (``reliable`` | ``best_effort``) and ``topics.input_depth``
    (0 = KEEP_ALL, the default; N = KEEP_LAST N) set the sensor inputs' QoS. Reliable matches
    ``ros2 bag play`` and ``bag_play`` (both offer reliable). KEEP_ALL because a DDS acknowledgement means
    "stored in the reader's history": a KEEP_LAST reader whose callback falls behind by more than its depth
    silently overwrites the oldest unread samples (a replay at ``--rate 5`` of 4 x 500 Hz insoles is
    10 k messages/s, more than one Python executor takes, and lost load samples move event times). With
    KEEP_ALL a node that falls behind buffers and catches up: later verdicts, never different ones.
    ``best_effort`` is for drivers that only offer best effort (a reliable subscription does not match
    them). A reliable subscription matches reliable publishers only; a best-effort one matches both.
    Warnings are transient local so a late subscriber still gets the last 100 warnings of each node.

Data-quality reporting
    Core stages return :class:`~ballistic_ros.core.records.QualityIssue` records (they keep their own
    episodes); :meth:`BallisticNode.publish_issues` publishes each as ``wire.encode_issue``. The node's
    own problems go through :meth:`BallisticNode.report` (once per episode key until
    :meth:`BallisticNode.clear`): malformed input (an ``InputError`` from a decoder, or any other exception
    in a callback: logged, reported, never a crash) and stale input (an input that flowed and then went
    silent for more than :data:`STALE_S` s of wall time; one warning per episode, cleared when it flows
    again). Input stamps going backwards are handled by the core stages themselves (they reset and report).

Executor
    :func:`run_node` spins all nodes of a process on one ``rclpy.experimental.EventsExecutor`` (about twice
    the message throughput of the SingleThreadedExecutor), driven by ``spin_once(timeout_sec=0.1)`` in a
    loop (its ``spin()`` does not return on shutdown) which also polls the watchdogs (rclpy timers on the
    EventsExecutor fire continuously with a steady clock and stop with ``use_sim_time``, so none is used).
    ``BALLISTIC_EXECUTOR=single`` selects the SingleThreadedExecutor instead. SIGINT and SIGTERM (rclpy's
    handlers) shut the context down; the loop ends and the process exits 0 well within 2 s.
"""
from __future__ import annotations

import array
import gc
import os
import re
import sys
import threading
import time
import traceback
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from ballistic_ros import wire
from ballistic_ros.core.config import Config, load_config
from ballistic_ros.core.errors import ConfigError, InputError
from ballistic_ros.core.records import NS_PER_S, QualityIssue, format_time_ns

#: Wall-clock seconds without a message, after messages flowed, before an input is reported stale.
STALE_S = 0.5
#: Watchdog poll period (s of wall time).
POLL_S = 0.05
#: Wall seconds the DDS teardown may take before the process exits anyway (SIGINT -> gone within 2 s).
TEARDOWN_S = 1.0
#: Exit status when the configuration is invalid.
EXIT_CONFIG = 2

#: 0 = KEEP_ALL (see the QoS table above).
DEFAULT_INPUT_DEPTH = 0
STREAM_DEPTH = 0
EVENT_DEPTH = 100
WARNINGS_DEPTH = 100

_PARAM_NAME = re.compile(r'^[A-Za-z_][A-Za-z0-9_.]*$')


def qos(depth: int, reliable: bool = True, transient_local: bool = False) -> QoSProfile:
    """KEEP_LAST ``depth`` (0 = KEEP_ALL) profile."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_ALL if depth == 0 else HistoryPolicy.KEEP_LAST,
        depth=max(depth, 1),
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if transient_local else DurabilityPolicy.VOLATILE,
    )


#: /ballistic/segments, /ballistic/segment_frame, /ballistic/com (publishers and subscribers).
STREAM_QOS = qos(STREAM_DEPTH)
#: /ballistic/gait_events, /ballistic/steps.
EVENT_QOS = qos(EVENT_DEPTH)
#: /ballistic/warnings (contract: reliable, transient local, depth >= 10).
WARNINGS_QOS = qos(WARNINGS_DEPTH, transient_local=True)


def input_qos(cfg: Config) -> QoSProfile:
    """Sensor-input QoS from ``topics.input_reliability`` / ``topics.input_depth`` (validated)."""
    rel = cfg.topics.get('input_reliability', 'reliable')
    if rel not in ('reliable', 'best_effort'):
        raise ConfigError(f"topics.input_reliability: expected reliable or best_effort, got {rel!r}")
    depth = cfg.topics.get('input_depth', DEFAULT_INPUT_DEPTH)
    if isinstance(depth, bool) or not isinstance(depth, int) or depth < 0:
        raise ConfigError(f'topics.input_depth: expected an integer >= 0 (0 = keep all), got {depth!r}')
    return qos(depth, reliable=rel == 'reliable')


def _plain(value: Any) -> Any:
    """A ROS parameter value as plain Python (arrays -> lists; unset, i.e. an empty YAML list -> [])."""
    if value is None:
        return []
    if isinstance(value, (array.array, tuple)):
        return list(value)
    return value


def config_error_line(err: ConfigError) -> str:
    """``invalid parameter <name>: <why>`` from a ConfigError (``<name>: <why>`` by convention)."""
    text = ' '.join(str(err).split())
    name, sep, why = text.partition(': ')
    if sep and _PARAM_NAME.match(name):
        return f'invalid parameter {name}: {why}'
    return f'invalid parameters: {text}'


class StartupError(Exception):
    """The node refuses to start (message: one line)."""


@dataclass
class _Watch:
    topic: str
    last_wall: float | None = None
    last_stamp: int | None = None
    stale: bool = False


class BallisticNode(Node):
    """Base of the ballistic_ros nodes: config, warnings, episodes, watchdog, guarded subscriptions."""

    #: ROS node name (also the params-file section name); QualityIssue.node of the node's own reports.
    NODE_NAME = 'ballistic'

    def __init__(self, node_name: str | None = None, **kwargs: Any) -> None:
        super().__init__(node_name or self.NODE_NAME, **kwargs)
        self.cfg = self._load_config()
        self.subject_id = self.cfg.subject_id
        self.topics = self.cfg.topics
        try:
            self.input_qos = input_qos(self.cfg)
        except ConfigError as err:
            raise StartupError(config_error_line(err)) from None
        self._open: set[str] = set()
        self._watches: dict[str, _Watch] = {}
        self._connections: list[list[Any]] = []  # [subscription, matched publishers]
        self._publications: list[list[Any]] = []  # [publisher, matched subscriptions]
        self.warnings_pub = self.advertise(DiagnosticArray, self.topics['warnings'], WARNINGS_QOS)
        self._next_poll = 0.0
        #: Newest capture stamp seen on any input (stamp of the node's own reports).
        self.last_stamp_ns: int | None = None

    # -- configuration -----------------------------------------------------------------------------------
    def _load_config(self) -> Config:
        params: dict[str, Any] = {}
        for name, param in self._parameter_overrides.items():  # no public accessor in rclpy
            if not self.has_parameter(name):
                self.declare_parameter(name, param.value, ParameterDescriptor(dynamic_typing=True))
        for name in self.list_parameters([], 0).names:
            params[name] = _plain(self.get_parameter(name).value)
        try:
            return load_config(overrides=params)
        except ConfigError as err:
            raise StartupError(config_error_line(err)) from None

    @staticmethod
    def stage(factory: Callable[[], Any]) -> Any:
        """Build a core stage; a ConfigError becomes a StartupError (refuse to start)."""
        try:
            return factory()
        except ConfigError as err:
            raise StartupError(config_error_line(err)) from None

    # -- warnings ----------------------------------------------------------------------------------------
    def publish_issues(self, issues: Iterable[QualityIssue]) -> None:
        """Publish core data-quality issues on /ballistic/warnings (and log them)."""
        for issue in issues:
            self.warnings_pub.publish(wire.encode_issue(issue, self.subject_id))
            log = self.get_logger().error if issue.level == 'ERROR' else self.get_logger().warning
            log(issue.message)

    def report(self, key: str, message: str, stamp_ns: int | None = None, level: str = 'WARN',
               **values: str) -> None:
        """Publish the node's own warning unless the episode ``key`` is already open."""
        if key in self._open:
            return
        self._open.add(key)
        stamp = stamp_ns if stamp_ns is not None else self.stamp_now()
        self.publish_issues([QualityIssue(stamp, self.NODE_NAME, level, message, key, dict(values))])  # type: ignore[arg-type]

    def clear(self, key: str) -> None:
        """Close the episode ``key`` (the next problem of that kind is reported again)."""
        self._open.discard(key)

    def stamp_now(self) -> int:
        """Capture time for the node's own reports: the newest input stamp, else the wall clock."""
        if self.last_stamp_ns is not None:
            return self.last_stamp_ns
        return time.time_ns()

    # -- subscriptions -----------------------------------------------------------------------------------
    def subscribe(self, msg_type: Any, topic: str, callback: Callable[[bytes], None], qos_profile: QoSProfile,
                  watch: bool = False) -> Any:
        """Raw (CDR bytes) subscription whose callback never takes the node down.

        ``InputError`` -> 'malformed message on <topic>' (once per episode, until a message is processed);
        any other exception -> the same with the exception, level ERROR, and a traceback in the log.
        ``watch``: the stale-input watchdog covers this topic.
        """
        key = f'malformed:{topic}'
        if watch:
            self._watches[topic] = _Watch(topic)
        entry = self._watches.get(topic)
        open_ = self._open

        def guarded(raw: bytes) -> None:
            if entry is not None:
                entry.last_wall = time.monotonic()
            try:
                callback(raw)
            except InputError as err:
                self.report(key, f'malformed message on {topic} since {self._since()} s: {err}; dropped',
                            topic=topic)
                return
            except Exception as err:  # a bug must not stop the node: report it and go on
                if key not in open_:
                    self.get_logger().error(f'{topic}: {type(err).__name__}: {err}\n{traceback.format_exc()}')
                self.report(key, f'message on {topic} since {self._since()} s could not be processed '
                                 f'({type(err).__name__}: {err}); dropped', level='ERROR', topic=topic)
                return
            if key in open_:
                open_.discard(key)

        sub = self.create_subscription(msg_type, topic, guarded, qos_profile, raw=True)
        self._connections.append([sub, 0])
        return sub

    def advertise(self, msg_type: Any, topic: str, qos_profile: QoSProfile) -> Any:
        """A publisher whose matched subscriptions are logged (see :meth:`_poll_connections`)."""
        pub = self.create_publisher(msg_type, topic, qos_profile)
        self._publications.append([pub, 0])
        return pub

    def _since(self) -> str:
        return format_time_ns(self.stamp_now())

    def seen(self, stamp_ns: int, topic: str | None = None) -> None:
        """Record a decoded input stamp (report stamps, watchdog 'since')."""
        self.last_stamp_ns = stamp_ns
        if topic is not None:
            entry = self._watches.get(topic)
            if entry is not None:
                entry.last_stamp = stamp_ns

    # -- watchdog ----------------------------------------------------------------------------------------
    def poll(self, now: float | None = None) -> None:
        """Stale-input watchdog (called by :func:`run_node` between callbacks, at most every POLL_S)."""
        now = time.monotonic() if now is None else now
        if now < self._next_poll:
            return
        self._next_poll = now + POLL_S
        self._poll_connections()
        newly: list[_Watch] = []
        for w in self._watches.values():
            if w.last_wall is None:
                continue
            silent = now - w.last_wall > STALE_S
            if silent and not w.stale:
                w.stale = True
                newly.append(w)
            elif not silent and w.stale:
                w.stale = False
                self.clear(f'stale:{w.topic}')
        if newly:
            # inputs that stop together (end of a replay, a driver gone) make one warning
            names = ', '.join(w.topic for w in newly)
            stamps = [w.last_stamp for w in newly if w.last_stamp is not None]
            since = format_time_ns(max(stamps)) if stamps else '?'
            key = f"stale:{newly[0].topic}"
            for w in newly[1:]:
                self._open.add(f'stale:{w.topic}')
            self.report(key, f'stale input: no message on {names} for {STALE_S:g} s (wall time) since the '
                             f'message stamped {since} s', stamp_ns=max(stamps) if stamps else None,
                        topics=names)


    @property
    def subscribed_topics(self) -> list[str]:
        """Topics of the node's subscriptions (resolved names, remapping applied)."""
        return [entry[0].topic_name for entry in self._connections]

    @property
    def published_topics(self) -> list[str]:
        """Topics of the node's publishers (resolved names)."""
        return [entry[0].topic_name for entry in self._publications]

    def ready_line(self) -> str:
        """'ready: subscribed to A, B; publishing C, D' (logged once spinning)."""
        return (f'ready: subscribed to {", ".join(self.subscribed_topics)}; '
                f'publishing {", ".join(self.published_topics)}')

    def _poll_connections(self) -> None:
        """Log matching changes, seen from this node's own endpoints (users see their driver connected;
        tests and the demo see readiness: a third participant's view of the graph can run ahead of the
        nodes' own matching, and both ends must have matched before a reliable message is delivered):

        - ``connected: <topic> (n publishers)`` / ``disconnected: <topic> (n publishers left)`` when a
          subscription gains / loses matched publishers;
        - ``matched: <topic> -> n subscribers`` / ``unmatched: <topic> -> n subscribers left`` likewise
          for a publisher's matched subscriptions.
        """
        self._log_matches(self._connections, 'get_publisher_count',
                          'connected: {topic} ({n} publisher{s})', 'disconnected: {topic} ({n} publisher{s} left)')
        self._log_matches(self._publications, 'get_subscription_count',
                          'matched: {topic} -> {n} subscriber{s}', 'unmatched: {topic} -> {n} subscriber{s} left')

    def _log_matches(self, entries: list[list[Any]], count: str, gained: str, lost: str) -> None:
        """Log each entry ([subscription or publisher, last count]) whose matched count changed."""
        for entry in entries:
            endpoint, before = entry
            try:
                n = getattr(endpoint, count)()
            except Exception:  # noqa: BLE001 - node being destroyed
                continue
            if n != before:
                entry[1] = n
                line = gained if n > before else lost
                self.get_logger().info(line.format(topic=endpoint.topic_name, n=n, s='s' if n != 1 else ''))


# -- process entry point ------------------------------------------------------------------------------------
def make_executor(context: Any = None) -> Any:
    """EventsExecutor (default) or SingleThreadedExecutor (``BALLISTIC_EXECUTOR=single``)."""
    if os.environ.get('BALLISTIC_EXECUTOR', 'events') == 'single':
        return SingleThreadedExecutor(context=context)
    from rclpy.experimental import EventsExecutor
    return EventsExecutor(context=context)


def _teardown(executor: Any, nodes: list[BallisticNode], context: Any) -> None:
    """Stop the executor, destroy the nodes, shut rclpy down; with ``context``, destroy the DDS participant
    too (peers are told it left at once)."""
    if executor is not None:
        for node in nodes:
            try:
                executor.remove_node(node)
            except Exception:  # noqa: BLE001 - shutting down anyway
                pass
        try:
            executor.shutdown(timeout_sec=0.5)
        except Exception:  # noqa: BLE001
            pass
    for node in nodes:
        try:
            node.destroy_node()
        except Exception:  # noqa: BLE001
            pass
    rclpy.try_shutdown()
    if context is not None:
        del executor
        nodes.clear()
        gc.collect()
        context.destroy()


def run_node(node_classes: Sequence[type[BallisticNode]] | type[BallisticNode],
             argv: Sequence[str] | None = None, exit_process: bool = False) -> int:
    """Run one or more nodes in this process on one executor until SIGINT/SIGTERM; the exit status.

    ``exit_process`` (the executables' ``main``): the teardown (nodes removed from the executor and
    destroyed, the DDS participant destroyed explicitly, so its peers see it leave at once) runs in a
    helper thread for at most :data:`TEARDOWN_S`, then the process ends with ``os._exit``, skipping the
    interpreter's module teardown, which would double the exit time (a node is gone within about 0.3 s of
    SIGINT, and within ``TEARDOWN_S`` even when rclpy's node destruction blocks).
    """
    classes = [node_classes] if isinstance(node_classes, type) else list(node_classes)
    args = list(sys.argv if argv is None else argv)
    rclpy.init(args=args)
    context = rclpy.get_default_context()
    nodes: list[BallisticNode] = []
    executor = None
    code = 0
    try:
        try:
            for cls in classes:
                nodes.append(cls())
        except StartupError as err:
            rclpy.logging.get_logger(cls.NODE_NAME).error(str(err))
            code = EXIT_CONFIG
            return code
        executor = make_executor()
        for node in nodes:
            executor.add_node(node)
        for node in nodes:
            node.get_logger().info(node.ready_line())
        while rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
            now = time.monotonic()
            for node in nodes:
                node.poll(now)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if exit_process:
            # Teardown can block (rclpy's destroy_when_not_in_use, seen about once in 10 shutdowns under
            # load while a peer had been SIGKILLed): give it TEARDOWN_S, then end the process anyway.
            worker = threading.Thread(target=_teardown, args=(executor, nodes, context), daemon=True)
            worker.start()
            worker.join(TEARDOWN_S)
            if worker.is_alive():
                print(f'{classes[0].NODE_NAME}: DDS teardown did not finish within {TEARDOWN_S:g} s; exiting '
                      'anyway', file=sys.stderr)
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(code)
        _teardown(executor, nodes, None)
    return code


def seconds(stamp_ns: int) -> float:
    """Seconds of a ns stamp (for log lines)."""
    return stamp_ns / NS_PER_S
