"""Clock faults (issue #11): a stamp jump costs the same whatever its length, and is one warning; a frame
sent twice is one warning per episode, not one per frame.

Bags are mutated copies of bags/demo (markers 100 Hz, four insoles 500 Hz) made in tmp_path; the core tests
use synthetic frames. Sizes are checked by row counts and traced memory, never by wall time.
"""
from __future__ import annotations

import csv
import shutil
import struct
import tracemalloc
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest

from ballistic_ros import bagio, convert
from ballistic_ros.core.com import ComEstimator, StanceTracker
from ballistic_ros.core.config import Config, load_config
from ballistic_ros.core.filtering import LowpassDesign, filter_batch
from ballistic_ros.core.gait_events import GaitEventStage
from ballistic_ros.core.kinematic_events import KinematicEventDetector
from ballistic_ros.core.records import NS_PER_S, ComSample, GaitEvent, QualityIssue, SegmentFrame, Step
from ballistic_ros.core.synthetic import generate_gait

REPO = Path(__file__).resolve().parent.parent
DEMO = REPO / 'bags' / 'demo'
#: Where the demo bag is cut (log time): messages at or after it are shifted by the jump.
CUT_NS = int(5.5 * NS_PER_S)
#: The jumps of the fault campaign: 10^4 s and 10^6 s (an epoch-stamp glitch, a PTP/NTP step).
JUMPS_S = (1e4, 1e6)
#: Traced-memory bound (bytes) for feeding the core stages a few hundred frames across a 10^6 s jump: the
#: same frames without a jump stay far below it; one NaN row per missing 10 ms slot would need ~7 GB.
CORE_MEMORY_BOUND = 20_000_000

needs_demo = pytest.mark.skipif(not (DEMO / 'metadata.yaml').is_file(), reason='bags/demo not present')


# -------------------------------------------------------------------------------------------- bag helpers
def _header_stamp(raw: bytes) -> int:
    """Header stamp (ns) of a little-endian CDR message that starts with std_msgs/Header."""
    assert raw[:2] == b'\x00\x01', 'expected little-endian CDR'
    sec, nsec = struct.unpack_from('<iI', raw, 4)
    return int(sec) * NS_PER_S + int(nsec)


def _restamped(raw: bytes, stamp_ns: int) -> bytes:
    """The same message with its header stamp replaced."""
    sec, nsec = divmod(stamp_ns, NS_PER_S)
    return raw[:4] + struct.pack('<iI', sec, nsec) + raw[12:]


Edit = Callable[[str, int, bytes], Iterator[tuple[int, bytes]]]


def _copy_demo(dst: Path, edit: Edit) -> Path:
    """A copy of bags/demo whose messages are ``edit(topic, log_ns, raw)`` -> (log_ns, raw) each, with the
    demo's params file beside it."""
    topics = bagio.bag_topics(DEMO)
    with bagio.open_writer(dst, 'mcap') as w:
        for topic, msgtype in topics.items():
            w.add_topic(topic, msgtype)
        for topic, _type, log_ns, raw in bagio.iter_raw(DEMO):
            for log, data in edit(topic, log_ns, raw):
                w.write(topic, log, data)
    shutil.copy(REPO / 'bags' / 'demo.yaml', convert.params_beside(dst))
    return dst


def _shifted(jump_ns: int) -> Edit:
    """Every message logged at or after CUT_NS moved by jump_ns: log time and header stamp."""
    def edit(topic: str, log_ns: int, raw: bytes) -> Iterator[tuple[int, bytes]]:
        if log_ns < CUT_NS:
            yield log_ns, raw
        else:
            yield log_ns + jump_ns, _restamped(raw, _header_stamp(raw) + jump_ns)
    return edit


def _part(first: bool) -> Edit:
    """Only the messages before (first) or from (not first) the cut, unchanged."""
    def edit(topic: str, log_ns: int, raw: bytes) -> Iterator[tuple[int, bytes]]:
        if (log_ns < CUT_NS) == first:
            yield log_ns, raw
    return edit


def _markers_twice(topic: str, log_ns: int, raw: bytes) -> Iterator[tuple[int, bytes]]:
    """Every marker message written twice (the same stamp twice), the loads once."""
    yield log_ns, raw
    if topic == '/mocap/markers':
        yield log_ns, raw


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline='') as f:
        return list(csv.DictReader(f))


def _convert(bag: Path, out: Path, per_message: bool = False) -> convert.BagSummary:
    cfg = load_config([convert.params_beside(bag)])
    return convert.convert_bag(bag, out, cfg, per_message=per_message)


def _same_steps(got: list[Step], want: list[Step], shift_ns: int = 0) -> None:
    """The same verdicts (the run's step numbers aside), toe-offs shifted by shift_ns."""
    assert [(s.side, s.stance, s.toe_off_ns - shift_ns, s.holds) for s in got] == \
        [(s.side, s.stance, s.toe_off_ns, s.holds) for s in want]
    for name in ('com_x', 'com_xdot', 'omega', 'energy', 'margin'):
        np.testing.assert_allclose([getattr(s, name) for s in got], [getattr(s, name) for s in want],
                                   rtol=1e-9, atol=1e-12, err_msg=name)


# ----------------------------------------------------------------------------------- offline: clock jumps
@pytest.fixture(scope='module')
def halves(tmp_path_factory: pytest.TempPathFactory) -> tuple[convert.BagSummary, convert.BagSummary, int]:
    """The unshifted demo bag cut in two at CUT_NS, each part converted on its own; and the full bag's
    com.csv row count."""
    if not (DEMO / 'metadata.yaml').is_file():
        pytest.skip('bags/demo not present')
    tmp = tmp_path_factory.mktemp('halves')
    first = _convert(_copy_demo(tmp / 'first', _part(True)), tmp / 'first_out')
    second = _convert(_copy_demo(tmp / 'second', _part(False)), tmp / 'second_out')
    whole = _convert(DEMO, tmp / 'whole_out')
    assert whole.steps and first.steps and second.steps
    return first, second, len(_rows(tmp / 'whole_out' / 'com.csv'))


@needs_demo
@pytest.mark.parametrize('jump_s', JUMPS_S)
def test_clock_jump_is_one_gap_of_constant_cost(tmp_path: Path, jump_s: float,
                                                halves: tuple[convert.BagSummary, convert.BagSummary, int]
                                                ) -> None:
    """Every stamp after the middle of bags/demo moved by 10^4 s or 10^6 s: com.csv has one row per marker
    frame, as without the jump (before the fix: 100 NaN rows per second of the jump); quality.csv names the
    gap once; the steps before and after it are those of the two halves of the bag converted on their own
    (no verdict spans the gap, no gait event is made up inside it)."""
    jump_ns = int(jump_s * NS_PER_S)
    bag = _copy_demo(tmp_path / 'shifted', _shifted(jump_ns))
    summary = _convert(bag, tmp_path / 'out')
    out = tmp_path / 'out'
    com = _rows(out / 'com.csv')
    first, second, whole_rows = halves
    assert len(com) == whole_rows == 896   # bags/demo: 896 marker frames
    # the gap: one warning from the COM stage naming it, one from the gait-event stage
    quality = _rows(out / 'quality.csv')
    gaps = [q for q in quality if q['node'] == 'com_estimator' and 'no marker frames' in q['message']]
    assert len(gaps) == 1, quality
    assert f'and {(CUT_NS + jump_ns) / NS_PER_S:.3f} s' in gaps[0]['message']
    assert f'({jump_s + 0.01:.3f} s' in gaps[0]['message']   # 5.49 s (the last frame) -> 5.50 s + jump
    jumps = [q for q in quality if q['node'] == 'gait_events' and 'jumped forward' in q['message']]
    assert len(jumps) == 1, quality
    assert not [q for q in quality if 'silent' in q['message'] or 'late load' in q['message']], quality
    # no event inside the gap
    events = [int(round(float(e['time']) * NS_PER_S)) for e in _rows(out / 'events.csv')]
    assert not [t for t in events if CUT_NS <= t < CUT_NS + jump_ns]
    # the steps: each side of the gap as its half alone
    before = [s for s in summary.steps if s.toe_off_ns < CUT_NS]
    after = [s for s in summary.steps if s.toe_off_ns >= CUT_NS + jump_ns]
    assert len(before) + len(after) == len(summary.steps)
    _same_steps(before, first.steps)
    _same_steps(after, second.steps, jump_ns)


@needs_demo
def test_clock_jump_row_counts_do_not_depend_on_the_jump(tmp_path: Path) -> None:
    """10^4 s and 10^6 s: the same rows in every CSV (times aside); sliced feeding equals message by
    message across the jump."""
    counts = []
    for jump_s in JUMPS_S:
        bag = _copy_demo(tmp_path / f'shifted_{jump_s:g}', _shifted(int(jump_s * NS_PER_S)))
        _convert(bag, tmp_path / f'out_{jump_s:g}')
        counts.append({name: len(_rows(tmp_path / f'out_{jump_s:g}' / name))
                       for name in ('com.csv', 'events.csv', 'steps.csv', 'quality.csv')})
    assert counts[0] == counts[1]
    bag = tmp_path / f'shifted_{JUMPS_S[1]:g}'
    _convert(bag, tmp_path / 'per_message', per_message=True)
    for name in ('com.csv', 'events.csv', 'steps.csv', 'quality.csv'):
        assert (tmp_path / 'per_message' / name).read_bytes() == \
            (tmp_path / f'out_{JUMPS_S[1]:g}' / name).read_bytes(), name


# ---------------------------------------------------------------------------------- core: the COM stage
def _cfg(**kw: object) -> Config:
    return load_config(overrides={'body_mass_kg': 70.0, 'height_m': 1.75, **kw})


def _frames(n: int, fs: float = 100.0, seed: int = 0) -> list[SegmentFrame]:
    """n segment frames at fs of a body walking along +x (noisy), from t = 1 s."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / fs
    base = np.stack([1.2 * t, 0.02 * np.sin(2 * np.pi * t), 0.9 + 0.02 * np.cos(4 * np.pi * t)], axis=-1)
    return [SegmentFrame(int(round((1.0 + t[i]) * NS_PER_S)), base[i] + rng.normal(0, 0.01, (7, 3)),
                         np.zeros((7, 3)), base[i] + rng.normal(0, 0.01, (10, 3))) for i in range(n)]


def _jumped(frames: list[SegmentFrame], at: int, jump_ns: int) -> list[SegmentFrame]:
    return frames[:at] + [SegmentFrame(f.stamp_ns + jump_ns, f.seg_com, f.seg_axis, f.joints) for f in frames[at:]]


def _run_com(est: ComEstimator, frames: list[SegmentFrame]) -> tuple[list[ComSample], list[QualityIssue]]:
    samples: list[ComSample] = []
    issues: list[QualityIssue] = []
    for f in frames:
        s, i = est.add(f)
        samples += s
        issues += i
    s, i = est.flush()
    return samples + s, issues + i


def _batch_truth(est: ComEstimator, frames: list[SegmentFrame]) -> tuple[np.ndarray, np.ndarray]:
    """The centred batch filter (filtering.filter_batch) of a stretch of frames: lab COM and velocity."""
    chans = np.stack([est.channels(f) for f in frames])
    pos, vel = filter_batch(chans, LowpassDesign(100.0, 10.0, 0.14))
    return pos[:, :3], vel[:, :3]


def test_com_estimator_across_a_huge_jump_costs_the_filter_length() -> None:
    """ComEstimator fed 300 frames with a 10^6 s jump after frame 150: 300 samples, one per frame (before
    the fix: one per missing 10 ms slot, 10^8), within a small traced-memory bound; one WARN naming the gap;
    each side equal to the batch filter of that side alone (the windows reaching into the gap NaN)."""
    frames = _frames(300)
    jump_ns = 10**6 * NS_PER_S
    jumped = _jumped(frames, 150, jump_ns)
    est = ComEstimator(_cfg())
    tracemalloc.start()
    try:
        samples, issues = _run_com(est, jumped)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < CORE_MEMORY_BOUND
    assert [s.stamp_ns for s in samples] == [f.stamp_ns for f in jumped]
    assert [i.key for i in issues] == ['frame_gap']
    gap = issues[0]
    assert gap.values == {'from': str(frames[149].stamp_ns), 'to': str(frames[150].stamp_ns + jump_ns)}
    assert '2.490 s and 1000002.500 s (1000000.010 s' in gap.message
    for part, truth_frames in ((samples[:150], frames[:150]), (samples[150:], frames[150:])):
        pos, vel = _batch_truth(est, truth_frames)
        np.testing.assert_allclose(np.stack([s.lab for s in part]), pos, atol=1e-12, rtol=0)
        np.testing.assert_allclose(np.stack([s.lab_vel for s in part]), vel, atol=1e-12, rtol=0)
        assert np.array_equal(np.isnan(pos[:, 0]), ~np.array([s.valid for s in part]))
    lag = LowpassDesign(100.0, 10.0, 0.14).lag_samples
    assert sum(not s.valid for s in samples) == 4 * lag   # both edges of both stretches


def test_com_gap_just_beyond_the_interpolation_limit() -> None:
    """Frames missing for longer than gaps.max_interpolate_s (0.1 s): a frame gap (no sample for the missing
    frames, one WARN, the COM-invalid warning not repeated); up to the limit the missing frames stay slots
    of a bridged gap (one interpolated sample each)."""
    frames = _frames(300)
    est = ComEstimator(_cfg())
    kept = frames[:100] + frames[112:]       # 11 frames missing: 0.12 s between frames 99 and 112
    samples, issues = _run_com(est, kept)
    assert [s.stamp_ns for s in samples] == [f.stamp_ns for f in kept]
    assert [i.key for i in issues] == ['frame_gap']
    est = ComEstimator(_cfg())
    kept = frames[:100] + frames[110:]       # 10 frames missing: bridged
    samples, issues = _run_com(est, kept)
    assert [s.stamp_ns for s in samples] == [f.stamp_ns for f in frames]
    assert all(s.interpolated and s.valid for s in samples[100:110]) and issues == []


def test_com_add_many_equals_add_across_a_jump() -> None:
    """The batch kernel (add_many, what the converter's prepare_markers runs) and add() agree across jumps
    (one inside a batch, one at a batch boundary), sample for sample and issue for issue."""
    frames = _jumped(_jumped(_frames(400), 120, 10**4 * NS_PER_S), 250, 3 * NS_PER_S)
    one, many = ComEstimator(_cfg()), ComEstimator(_cfg())
    want = _run_com(one, frames)
    got_s: list[ComSample] = []
    got_i: list[QualityIssue] = []
    for a in range(0, len(frames), 50):
        s, i = many.add_many(frames[a:a + 50])
        got_s += s
        got_i += i
    s, i = many.flush()
    got = (got_s + s, got_i + i)
    assert [x.stamp_ns for x in got[0]] == [x.stamp_ns for x in want[0]]
    np.testing.assert_array_equal(np.stack([x.lab for x in got[0]]), np.stack([x.lab for x in want[0]]))
    assert [(x.key, x.message) for x in got[1]] == [(x.key, x.message) for x in want[1]]
    assert [x.key for x in want[1]] == ['frame_gap', 'frame_gap']


def test_stance_tracker_forgets_the_stance_before_a_com_gap() -> None:
    """After a frame gap the display stance starts again: a heel contact from before the gap no longer labels
    the samples after it (a heel contact seen during the gap still does)."""
    cfg = _cfg()
    est = ComEstimator(cfg)
    jump_ns = 10**6 * NS_PER_S
    samples, _ = _run_com(est, _jumped(_frames(300), 150, jump_ns))
    tracker = StanceTracker(cfg)
    tracker.add_event(GaitEvent(int(1.2 * NS_PER_S), 'left', 'heel_contact'))
    labels = [tracker.label(s)[0] for s in samples]
    assert labels[:150] == [None if s.stamp_ns < 1.2 * NS_PER_S else 'left' for s in samples[:150]]
    assert labels[150:] == [None] * 150
    tracker = StanceTracker(cfg)
    tracker.add_event(GaitEvent(int(1.2 * NS_PER_S), 'left', 'heel_contact'))
    labels = [tracker.label(s)[0] for s in samples[:150]]
    tracker.add_event(GaitEvent(int(2.7 * NS_PER_S), 'right', 'heel_contact'))   # inside the gap
    labels += [tracker.label(s)[0] for s in samples[150:]]
    assert labels[150:] == ['right'] * 150


# --------------------------------------------------------------------------- core: the gait-event stage
def _loads_with_jump(jump_ns: int) -> tuple[Config, list[tuple[str, int, float]], int]:
    """(config, load samples in stamp order, cut stamp): a synthetic walk whose load stamps after the middle
    are moved by jump_ns."""
    g = generate_gait(seed=3, n_steps=10)
    cfg = load_config(overrides=g.params)
    items = sorted(g.load_items, key=lambda t: t[1])
    cut = items[len(items) // 2][1]
    return cfg, [(t, s + (jump_ns if s >= cut else 0), v) for t, s, v in items], cut


def _feed_loads(stage: GaitEventStage, items: list[tuple[str, int, float]]
                ) -> tuple[list[GaitEvent], list[QualityIssue]]:
    events: list[GaitEvent] = []
    issues: list[QualityIssue] = []
    for item in items:
        e, i = stage.add_load(*item)
        events += e
        issues += i
    return events, issues


def test_load_stamps_jumping_forward_restart_the_event_stage() -> None:
    """Load stamps jump 10^6 s forward: no event is interpolated inside the gap (before the fix: a toe-off
    in the middle of it), one WARN, no silent or late sensor; the events after it are those of a fresh stage
    fed only the samples after it, and the stage's memory stays small."""
    jump_ns = 10**6 * NS_PER_S
    cfg, items, cut = _loads_with_jump(jump_ns)
    stage = GaitEventStage(cfg)
    tracemalloc.start()
    try:
        events, issues = _feed_loads(stage, items)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < CORE_MEMORY_BOUND
    assert not [e for e in events if cut <= e.stamp_ns < cut + jump_ns]
    assert [i.key for i in issues] == ['jump'], [i.message for i in issues]
    assert issues[0].values['to'] == str(cut + jump_ns)
    fresh_before, _ = _feed_loads(GaitEventStage(cfg), [i for i in items if i[1] < cut])
    fresh_after, _ = _feed_loads(GaitEventStage(cfg), [i for i in items if i[1] >= cut])
    assert [e for e in events if e.stamp_ns >= cut] == fresh_after
    assert [e for e in events if e.stamp_ns < cut] == fresh_before
    assert fresh_before and fresh_after


def test_an_event_confirmed_before_a_gap_is_not_lost() -> None:
    """Every load topic stops (the other foot's a little earlier), then all resume 2 s later: a heel contact
    confirmed just before the stop, held only until the other foot's topics passed it, is output (the gap
    resets the stage, but what was confirmed before it does not wait for after it)."""
    g = generate_gait(seed=3, n_steps=12)
    cfg = load_config(overrides=g.params)
    items = sorted(g.load_items, key=lambda t: t[1])
    full, _ = _feed_loads(GaitEventStage(cfg), items)
    contact = next(e for e in full[4:] if e.kind == 'heel_contact')
    own = set(cfg.foot_sensors[contact.foot])
    h = contact.stamp_ns
    confirmed = h + int(round(max(cfg.events.min_contact_s, cfg.events.min_swing_s) * NS_PER_S)) + 4_000_000

    def kept(topic: str, stamp: int) -> bool:
        if stamp >= h + 2 * NS_PER_S:
            return True
        return stamp < (confirmed if topic in own else h + 50_000_000)

    events, issues = _feed_loads(GaitEventStage(cfg), [i for i in items if kept(i[0], i[1])])
    assert contact in events
    assert [e for e in events if e.stamp_ns <= h] == [e for e in full if e.stamp_ns <= h]
    assert [i.key for i in issues] == ['jump']


def test_load_batches_equal_samples_across_a_jump() -> None:
    """add_loads (the converter's batch path) equals add_load sample by sample across a jump inside a batch."""
    cfg, items, _cut = _loads_with_jump(10**4 * NS_PER_S)
    one, many = GaitEventStage(cfg), GaitEventStage(cfg)
    want: tuple[list[GaitEvent], list[QualityIssue]] = ([], [])
    got: tuple[list[GaitEvent], list[QualityIssue]] = ([], [])
    for a in range(0, len(items), 100):           # blocks of 100 samples, topic by topic within a block
        block = items[a:a + 100]
        for topic in sorted({t for t, _, _ in block}):
            mine = [(s, v) for t, s, v in block if t == topic]
            e, i = many.add_loads(topic, [s for s, _ in mine], [v for _, v in mine])
            got[0].extend(e)
            got[1].extend(i)
            e, i = _feed_loads(one, [(topic, s, v) for s, v in mine])
            want[0].extend(e)
            want[1].extend(i)
    assert got[0] == want[0] and len(want[0]) > 10
    assert [(i.key, i.message) for i in got[1]] == [(i.key, i.message) for i in want[1]]
    assert 'jump' in [i.key for i in want[1]]


# ------------------------------------------------------------------------------- frames sent twice
def test_every_marker_frame_sent_twice_is_one_warning(tmp_path: Path) -> None:
    """bags/demo with every marker message written twice: one warning for the whole run (before the fix: one
    per frame, 896), and the same COM rows, events and steps as the demo bag itself."""
    if not (DEMO / 'metadata.yaml').is_file():
        pytest.skip('bags/demo not present')
    twice = _convert(_copy_demo(tmp_path / 'twice', _markers_twice), tmp_path / 'out')
    once = _convert(DEMO, tmp_path / 'once')
    quality = _rows(tmp_path / 'out' / 'quality.csv')
    assert len([q for q in quality if 'repeated' in q['message']]) == 1, quality[:5]
    assert len(quality) == len(_rows(tmp_path / 'once' / 'quality.csv')) + 1
    for name in ('com.csv', 'events.csv', 'steps.csv'):
        assert (tmp_path / 'out' / name).read_bytes() == (tmp_path / 'once' / name).read_bytes(), name
    assert [s.values() for s in twice.steps] == [s.values() for s in once.steps]


def _landmarks(n: int) -> list[tuple[int, np.ndarray]]:
    """n landmark frames (stamp, joints (10, 3)) at 100 Hz from a synthetic walk."""
    return [(f.stamp_ns, f.joints) for f in _frames(n)]


def test_repeated_landmark_stamps_are_one_episode() -> None:
    """The kinematic detector (where the warning comes from) fed every frame twice: one WARN; a repeat after
    more than REPEAT_EPISODE_S of frames without one is a new episode, one within it is not."""
    from ballistic_ros.core import kinematic_events
    det = KinematicEventDetector()
    issues: list[QualityIssue] = []
    frames = _landmarks(600)                       # 6 s
    for stamp, joints in frames[:300]:
        for _ in range(2):
            issues += det.add(stamp, joints)[1]
    assert [i.key for i in issues] == ['kinematic:duplicate']
    gap = int(kinematic_events.REPEAT_EPISODE_S * 100)   # frames of 10 ms without a repeat
    within = 300 + gap // 2                        # 0.5 s after the last repeat: the same episode
    clean_until = within + gap + 5                 # 1.05 s after that one: a new episode
    for k, (stamp, joints) in enumerate(frames[300:], start=300):
        issues += det.add(stamp, joints)[1]
        if k in (within, clean_until):
            issues += det.add(stamp, joints)[1]      # one repeat
    assert [i.key for i in issues] == ['kinematic:duplicate'] * 2
    assert issues[1].stamp_ns == frames[clean_until][0]


# --------------------------------------------------------------------------------- live: the same stages
def _stamps_shifted(jump_ns: int) -> Edit:
    """Header stamps of every message logged at or after CUT_NS moved by jump_ns, log times kept: the
    sensors' clock stepped, the recorder's did not (so a replay is paced as the original)."""
    def edit(topic: str, log_ns: int, raw: bytes) -> Iterator[tuple[int, bytes]]:
        yield log_ns, (raw if log_ns < CUT_NS else _restamped(raw, _header_stamp(raw) + jump_ns))
    return edit


@needs_demo
def test_live_nodes_across_a_clock_jump_equal_offline(tmp_path: Path, find_executable: Callable[[str], Path],
                                                      ros_env: dict[str, str]) -> None:
    """The four nodes fed bags/demo whose header stamps jump 10^6 s in the middle (replayed at rate 1: the
    log times do not jump): the same steps as the converter, the gap named once on /ballistic/warnings by
    com_estimator and once by gait_events, and every node still running (before the fix com_estimator grew
    to 542 MB publishing NaN, then died)."""
    from live_helpers import NODES, Listener, Procs, wait_pipeline, wait_quiet

    from ballistic_ros.demo import input_topics
    jump_ns = 10**6 * NS_PER_S
    bag = _copy_demo(tmp_path / 'stamps_jump', _stamps_shifted(jump_ns))
    params = convert.params_beside(bag)
    offline = [s.values() for s in convert.convert_steps(bag)]
    assert [s for s in offline if int(s['toe_off_time'].split('.')[0]) > jump_ns // NS_PER_S]
    procs = Procs(find_executable, ros_env, tmp_path / 'logs')
    listener = Listener()
    try:
        nodes = list(procs.start_nodes(params).values())
        wait_pipeline(listener, nodes)
        player = procs.start('bag_play', str(bag), '--wait-subscribers', '1', '--topics',
                             *input_topics(bag, params))
        assert player.popen.wait(120.0) == 0, procs.dump()
        listener.wait_steps(len(offline), timeout=15.0)
        wait_quiet(lambda: len(listener.steps), quiet=0.4, timeout=5.0)
        assert listener.steps == offline, procs.dump()
        messages = [(w[1], w[2]) for w in listener.warnings]
        assert len([m for m in messages if m[0].endswith('com_estimator') and 'no marker frames' in m[1]]) == 1, \
            messages
        assert len([m for m in messages if m[0].endswith('gait_events') and 'jumped forward' in m[1]]) == 1, \
            messages
        dead = [p.name for p in procs.procs if p.name in NODES and not p.alive()]
        assert not dead, procs.dump()
    finally:
        listener.close()
        procs.stop_all()


# ----------------------------------------------------------------- live: the merge in front of the stage
def test_merge_buffer_stays_bounded_when_one_clock_steps_ahead() -> None:
    """In the gait_events node a StampMerge puts the inputs in stamp order. One load topic's clock steps
    10^6 s ahead while the other keeps its own (it never falls quiet): its samples are released after at most
    MAX_WAIT_S of wall time instead of piling up for ever (before the fix: every one of them stayed)."""
    from ballistic_ros.core.stream_merge import MAX_WAIT_S, StampMerge
    merge = StampMerge(['a', 'b'], patience_s=0.5)
    jump_ns = 10**6 * NS_PER_S
    period_ns = 2_000_000                     # 500 Hz, arriving in real time
    released: dict[str, int] = {'a': 0, 'b': 0}
    most = 0
    for k in range(20_000):                   # 40 s
        now = k * period_ns / NS_PER_S
        for stream, stamp in (('a', k * period_ns), ('b', k * period_ns + (jump_ns if k >= 1000 else 0))):
            for s, _t, _p in merge.push(stream, stamp, None, now):
                released[s] += 1
        most = max(most, merge.buffered)
    assert most <= MAX_WAIT_S * NS_PER_S / period_ns + 2   # at most MAX_WAIT_S of the stepped stream waits
    assert released['b'] >= 20_000 - (MAX_WAIT_S * NS_PER_S / period_ns) - 2
    assert released['a'] >= 20_000 - 2
