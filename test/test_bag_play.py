"""bag_play over real DDS (loopback): the installed executable, found through the ament index like
``ros2 run``, replays a bag; an rclpy subscriber in this process receives every message, byte for byte, in
order, paced by --rate, with /clock for use_sim_time."""

from __future__ import annotations

import json
import signal
import statistics
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest

rclpy = pytest.importorskip('rclpy')

from geometry_msgs.msg import WrenchStamped  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from rclpy.signals import SignalHandlerOptions  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import PointCloud2  # noqa: E402

from ballistic_ros import bagio  # noqa: E402

T0 = 1_700_000_000_000_000_000
DURATION_S = 2.0
MARKERS = '/mocap/markers'
HEEL = '/insole/left/heel'
TOE = '/insole/right/toe'
TYPES = {MARKERS: PointCloud2, HEEL: WrenchStamped, TOE: WrenchStamped}
# KEEP_ALL: this subscriber must see everything however fast the player goes (see bag_play's docstring).
ALL_QOS = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE)


def _make_bag(path: Path, storage: str) -> list[tuple[str, int, bytes]]:
    rng = np.random.default_rng(7)
    with bagio.open_writer(path, storage) as bag:
        for i in range(int(DURATION_S * 100)):  # markers at 100 Hz
            bag.write_pointcloud(MARKERS, T0 + i * 10_000_000, rng.normal(size=(14, 3)))
        for i in range(int(DURATION_S * 250)):  # loads at 250 Hz, offset from the marker stamps
            t = T0 + 1_500_000 + i * 4_000_000
            bag.write_wrench(HEEL, t, 300.0 + i, 'heel')
            bag.write_wrench(TOE, t + 700_000, 0.5 * i, 'toe')
    return [(topic, t, raw) for topic, _, t, raw in bagio.iter_raw(path)]


@pytest.fixture(scope='module')
def bags(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[Path, list]]:
    root = tmp_path_factory.mktemp('bags')
    return {s: (root / s, _make_bag(root / s, s)) for s in ('mcap', 'sqlite3')}


@pytest.fixture(scope='module')
def ros() -> Iterator[tuple[Context, SingleThreadedExecutor]]:
    ctx = Context()
    rclpy.init(context=ctx, signal_handler_options=SignalHandlerOptions.NO)
    executor = SingleThreadedExecutor(context=ctx)
    stop = threading.Event()

    def spin() -> None:
        while not stop.is_set() and ctx.ok():
            executor.spin_once(timeout_sec=0.05)

    thread = threading.Thread(target=spin, daemon=True)
    thread.start()
    yield ctx, executor
    stop.set()
    thread.join(2)
    executor.shutdown()
    rclpy.shutdown(context=ctx)


class Collector:
    """Raw subscriptions to the bag's topics (and /clock): (topic, receive time, bytes) in arrival order."""

    count = 0

    def __init__(self, ros: tuple[Context, SingleThreadedExecutor], topics=TYPES, sim_time=False) -> None:
        ctx, self.executor = ros
        Collector.count += 1
        self.node = rclpy.create_node(
            f'bag_play_test_{Collector.count}', context=ctx,
            parameter_overrides=[Parameter('use_sim_time', value=sim_time)])
        self.got: list[tuple[str, float, bytes]] = []
        self.clock: list[int] = []
        for topic in topics:
            self.node.create_subscription(TYPES[topic], topic, self._cb(topic), ALL_QOS, raw=True)
        self.node.create_subscription(Clock, '/clock', self._on_clock, ALL_QOS)
        self.executor.add_node(self.node)

    def _cb(self, topic: str) -> Callable[[bytes], None]:
        return lambda raw: self.got.append((topic, time.monotonic(), raw))

    def _on_clock(self, msg: Clock) -> None:
        self.clock.append(msg.clock.sec * 1_000_000_000 + msg.clock.nanosec)

    def wait_for(self, n: int, timeout: float) -> bool:
        end = time.monotonic() + timeout
        while len(self.got) < n and time.monotonic() < end:
            time.sleep(0.01)
        return len(self.got) >= n

    def close(self) -> None:
        self.executor.remove_node(self.node)
        self.node.destroy_node()


@pytest.fixture
def collector(ros) -> Iterator[Callable[..., Collector]]:
    made: list[Collector] = []

    def make(**kw) -> Collector:
        made.append(Collector(ros, **kw))
        return made[-1]

    yield make
    for c in made:
        c.close()


def _play(exe: Path, env: dict, bag: Path, *args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run([str(exe), str(bag), '--wait-subscribers', '1', '--wait-timeout', '20', *args],
                          env=env, capture_output=True, text=True, timeout=timeout)


def _assert_all_received(c: Collector, expected: list[tuple[str, int, bytes]]) -> None:
    assert c.wait_for(len(expected), 10), f'received {len(c.got)} of {len(expected)} messages'
    time.sleep(0.2)
    assert len(c.got) == len(expected), 'more messages than in the bag'
    for topic in TYPES:
        want = [raw for tp, _, raw in expected if tp == topic]
        got = [raw for tp, _, raw in c.got if tp == topic]
        assert len(got) == len(want), topic
        for i, (g, w) in enumerate(zip(got, want)):
            # Byte-identical (DDS may add up to 3 bytes of alignment padding at the end).
            assert g[: len(w)] == w and len(g) - len(w) < 4, f'{topic} message {i} differs or out of order'
    # Stamps decoded from what arrived equal the bag's log times, per topic in order.
    for topic in TYPES:
        decode = bagio.decode_pointcloud_xyz if topic == MARKERS else bagio.decode_wrench_fz
        assert [decode(raw)[0] for tp, _, raw in c.got if tp == topic] == \
            [t for tp, t, _ in expected if tp == topic]


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_rate0_delivers_every_message_in_order(find_executable, ros_env, bags, collector, storage) -> None:
    bag, expected = bags[storage]
    c = collector()
    start = time.monotonic()
    proc = _play(find_executable('bag_play'), ros_env, bag, '--rate', '0')
    elapsed = time.monotonic() - start
    assert proc.returncode == 0, proc.stderr
    _assert_all_received(c, expected)
    assert elapsed < 30, f'--rate 0 took {elapsed:.1f} s for {len(expected)} messages'


def test_rate5_paced_by_bag_time(find_executable, ros_env, bags, collector) -> None:
    bag, expected = bags['mcap']
    c = collector()
    proc = _play(find_executable('bag_play'), ros_env, bag, '--rate', '5')
    assert proc.returncode == 0, proc.stderr
    _assert_all_received(c, expected)
    # Receive time against bag time / 5 (markers only: one publisher, so arrival order is bag order).
    marks = [(r, bagio.decode_pointcloud_xyz(raw)[0]) for tp, r, raw in c.got if tp == MARKERS]
    r0, s0 = marks[0]
    errors = [abs((r - r0) - (s - s0) / 5e9) for r, s in marks]
    span = marks[-1][0] - r0
    want = (marks[-1][1] - s0) / 5e9
    assert span >= 0.9 * want, f'played too fast: {span:.3f} s for {want:.3f} s of bag at rate 5'
    assert span <= want + 0.5, f'played too slow: {span:.3f} s for {want:.3f} s'
    assert statistics.median(errors) < 0.02, f'median pacing error {statistics.median(errors):.3f} s'


# A subscriber in its own process (so the test can freeze it): KEEP_ALL, raw; on SIGINT it prints, per topic,
# the header stamps it received, as one JSON line.
_FROZEN_SUBSCRIBER = """
import json, signal, sys, rclpy
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from geometry_msgs.msg import WrenchStamped
from sensor_msgs.msg import PointCloud2
from ballistic_ros import bagio
rclpy.init()
node = rclpy.create_node('frozen_subscriber')
qos = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE)
got = {}
def sub(topic, cls, decode):
    got[topic] = []
    node.create_subscription(cls, topic, lambda raw: got[topic].append(decode(raw)[0]), qos, raw=True)
sub(sys.argv[1], PointCloud2, bagio.decode_pointcloud_xyz)
for t in sys.argv[2:]:
    sub(t, WrenchStamped, bagio.decode_wrench_fz)
print('ready', flush=True)
try:
    rclpy.spin(node)
except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
    pass
print(json.dumps(got), flush=True)
"""


def test_a_frozen_subscriber_loses_nothing(find_executable, ros_env, bags) -> None:
    """Flow control at --rate > 0 too: a subscriber process stopped (SIGSTOP) for 1 s in the middle of a
    replay acknowledges nothing meanwhile; every writer waits before it would overwrite an unacknowledged
    message (history 50 here), so after SIGCONT the subscriber still gets every message, in order, and the
    replay ends late instead of lossy. Without the waits messages sent during the freeze were lost (434 and
    450 of the 500 on /insole/left/heel arrived in two checks)."""
    bag, expected = bags['mcap']
    sub = subprocess.Popen([sys.executable, '-c', _FROZEN_SUBSCRIBER, MARKERS, HEEL, TOE], env=ros_env,
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert sub.stdout is not None and sub.stdout.readline().strip() == 'ready', sub.stderr
        player = subprocess.Popen([str(find_executable('bag_play')), str(bag), '--rate', '1',
                                   '--qos-depth', '50', '--wait-subscribers', '1', '--wait-timeout', '20'],
                                  env=ros_env,
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        time.sleep(2.0)   # the player's start, then about half the 2 s bag
        sub.send_signal(signal.SIGSTOP)
        time.sleep(1.0)
        sub.send_signal(signal.SIGCONT)
        _out, err = player.communicate(timeout=60)
        assert player.returncode == 0, err
        assert 'did not acknowledge' not in err
        time.sleep(0.5)
        sub.send_signal(signal.SIGINT)
        out, err = sub.communicate(timeout=20)
    finally:
        for proc in (sub, locals().get('player')):
            if proc is not None and proc.poll() is None:
                proc.send_signal(signal.SIGCONT)
                proc.kill()
                proc.wait()
    got = json.loads(out.strip().splitlines()[-1])
    for topic in TYPES:
        want = [t for tp, t, _ in expected if tp == topic]
        assert got[topic] == want, f'{topic}: {len(got[topic])} of {len(want)} messages, or out of order'


def test_fastdds_profile_keeps_the_users_settings(tmp_path: Path) -> None:
    """The player's 2 ms writer heartbeat (short acknowledgement waits) joins a user's Fast DDS profile
    without replacing it; a user profile that sets the default data_writer itself is left alone, saying so."""
    import xml.etree.ElementTree as ET
    from ballistic_ros.nodes import bag_play
    from live_helpers import FAST_DISCOVERY_XML
    ours, note = bag_play._fastdds_profile_text(None)
    assert ours == bag_play._FASTDDS_PROFILE and note == ''
    user = tmp_path / 'user.xml'
    user.write_text(FAST_DISCOVERY_XML)   # participant settings only, as the live tests use
    merged, note = bag_play._fastdds_profile_text(str(user))
    assert note == '' and merged is not None
    profiles = ET.fromstring(merged).find('{http://www.eprosima.com}profiles')
    assert profiles is not None
    names = [(child.tag.split('}')[1], child.get('profile_name')) for child in profiles]
    assert names == [('data_writer', 'ballistic_bag_play_writer'), ('participant', 'ballistic_live_tests')]
    period = profiles.find('.//{http://www.eprosima.com}heartbeatPeriod')
    assert period is not None and [e.text for e in period] == ['0', '2000000']
    own_writer = tmp_path / 'writer.xml'
    own_writer.write_text(bag_play._FASTDDS_PROFILE.replace('2000000', '50000000'))
    text, note = bag_play._fastdds_profile_text(str(own_writer))
    assert text is None and 'heartbeat period' in note
    text, note = bag_play._fastdds_profile_text(str(tmp_path / 'missing.xml'))
    assert text is None and 'unreadable' in note


def test_clock_and_use_sim_time(find_executable, ros_env, bags, collector) -> None:
    bag, expected = bags['mcap']
    c = collector(sim_time=True)
    proc = _play(find_executable('bag_play'), ros_env, bag, '--rate', '5', '--clock')
    assert proc.returncode == 0, proc.stderr
    _assert_all_received(c, expected)
    end = time.monotonic() + 2
    while time.monotonic() < end and (not c.clock or c.clock[-1] < expected[-1][1] - 1_000_000):
        time.sleep(0.01)
    first, last = expected[0][1], expected[-1][1]
    assert len(c.clock) >= 0.8 * DURATION_S / 5 * 100, f'only {len(c.clock)} /clock messages (>= 100 Hz)'
    assert c.clock == sorted(c.clock), '/clock went backwards'
    assert first <= c.clock[0] and c.clock[-1] <= last
    assert c.clock[-1] >= last - 1_000_000, 'the clock must reach the last message time (within 1 ms)'
    # A node with use_sim_time follows it.
    assert c.node.get_clock().now().nanoseconds == c.clock[-1]


def test_topics_and_start_offset(find_executable, ros_env, bags, collector) -> None:
    bag, expected = bags['sqlite3']
    c = collector(topics=[HEEL])
    proc = _play(find_executable('bag_play'), ros_env, bag, '--rate', '0', '--topics', HEEL,
                 '--start-offset', '1.0')
    assert proc.returncode == 0, proc.stderr
    start = expected[0][1] + 1_000_000_000
    want = [(tp, t, raw) for tp, t, raw in expected if tp == HEEL and t >= start]
    assert c.wait_for(len(want), 10)
    time.sleep(0.2)
    assert [bagio.decode_wrench_fz(raw)[0] for _, _, raw in c.got] == [t for _, t, _ in want]


@pytest.mark.parametrize(('sig', 'rate'), [(signal.SIGINT, '0'), (signal.SIGTERM, '1')])
def test_loop_and_clean_exit_on_signal(find_executable, ros_env, bags, collector, sig, rate) -> None:
    bag, expected = bags['mcap']
    c = collector()
    proc = subprocess.Popen([str(find_executable('bag_play')), str(bag), '--loop', '--rate', rate,
                             '--wait-subscribers', '1'], env=ros_env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        # --rate 0 --loop: more than one pass arrives; --rate 1: playing.
        need = int(1.5 * len(expected)) if rate == '0' else 50
        assert c.wait_for(need, 30), f'only {len(c.got)} messages before the signal'
        sent = time.monotonic()
        proc.send_signal(sig)
        rc = proc.wait(timeout=5)
        took = time.monotonic() - sent
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    stderr = proc.stderr.read() if proc.stderr else ''
    assert took < 2.0, f'exit took {took:.2f} s after {sig.name}'
    assert rc == 0, f'exit code {rc} after {sig.name}: {stderr[-2000:]}'
    assert 'Traceback' not in stderr, stderr[-2000:]
    if rate == '0':  # the second pass starts again at the bag's first message
        markers = [bagio.decode_pointcloud_xyz(raw)[0] for tp, _, raw in c.got if tp == MARKERS]
        n = sum(1 for tp, _, _ in expected if tp == MARKERS)
        assert markers[n] == markers[0] and markers[:n] == sorted(markers[:n])


def test_bad_bag_one_line_error(find_executable, ros_env, tmp_path) -> None:
    proc = subprocess.run([str(find_executable('bag_play')), str(tmp_path / 'nope')], env=ros_env,
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 1
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and 'no such bag' in lines[0], proc.stderr
