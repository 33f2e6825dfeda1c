"""Batch load input (LoadEventDetector.add_many, GaitEventStage.add_loads) against the per-sample code.

The batch entry points must return exactly what feeding the same samples one by one in the same order
returns: the same events and issues in the same order, chunk by chunk, with the state left identical
(checked by everything that follows each chunk). The streams are synthetic walks
(core/synthetic.generate_gait) at several seeds and rates, spoiled with noise, a -25 N plate offset,
unsynchronised sensors, silent gaps (shorter and longer than silence_s, from the start, for good),
lagging topics that catch up (late samples), NaN/inf samples, repeated stamps, a stray old stamp and a
bag loop; they arrive in chunks of one topic's consecutive samples of random sizes (1 sample to 0.3 s),
the topics interleaved chunk by chunk.
"""
from __future__ import annotations

import functools
from typing import Any

import numpy as np
import pytest

from ballistic_ros.core import regressions  # noqa: F401  (marker-set functions)
from ballistic_ros.core.config import Config, load_config
from ballistic_ros.core.errors import InputError
from ballistic_ros.core.events import LoadEventDetector
from ballistic_ros.core.gait_events import GaitEventStage
from ballistic_ros.core.records import NS_PER_S, GaitEvent, QualityIssue
from ballistic_ros.core.segments import SegmentModel
from ballistic_ros.core.synthetic import SyntheticGait, generate_gait

SEEDS = (0, 1, 2)
RATES = (200.0, 500.0, 1000.0)
#: Scenario variants per generated walk (each a different random mix of the spoilers).
VARIANTS = 6

Stream = tuple[np.ndarray, np.ndarray, np.ndarray]   # wall clock (s, arrival order), stamps ns, fz N
#: ("load", topic, stamps, values) or ("landmarks", stamp, joints)
Chunk = tuple[Any, ...]


@functools.lru_cache(maxsize=None)
def walk(seed: int, rate: float) -> SyntheticGait:
    return generate_gait(seed=seed, n_steps=6, load_rate_hz=rate, noise_n=2.0)


@functools.lru_cache(maxsize=None)
def joints_of(seed: int, rate: float) -> tuple[np.ndarray, np.ndarray]:
    gait = walk(seed, rate)
    model = SegmentModel(load_config(overrides=gait.params))
    joints = np.array([model.frame(int(s), x)[0].joints for s, x in zip(gait.marker_stamps_ns, gait.markers)])
    return gait.marker_stamps_ns.astype(np.int64), joints


#: Load sensor layouts: insoles (heel + toe per foot), plates (one per foot), mixed (3 and 1).
LAYOUTS = ("insoles", "plates", "mixed")


def layout_loads(gait: SyntheticGait, layout: str) -> dict[str, dict[str, np.ndarray]]:
    """Per foot, topic -> load (N) at gait.load_stamps_ns."""
    feet: dict[str, dict[str, np.ndarray]] = {"left": {}, "right": {}}
    for topic, load in gait.loads.items():
        feet[topic.split("/")[2]][topic] = load
    if layout == "insoles":
        return feet
    plates = {foot: {f"/gait/load/{foot}": sum(loads.values())} for foot, loads in feet.items()}
    if layout == "plates":
        return plates  # type: ignore[return-value]
    feet["left"]["/insole/left/extra"] = np.full(len(gait.load_stamps_ns), 3.0)   # a third, idle sensor
    return {"left": feet["left"], "right": plates["right"]}  # type: ignore[dict-item]


def layout_config(gait: SyntheticGait, layout: str, **extra: object) -> Config:
    feet = layout_loads(gait, layout)
    return load_config(overrides={**gait.params, "topics.load_left": list(feet["left"]),
                                  "topics.load_right": list(feet["right"]), **extra})


def spoiled_streams(gait: SyntheticGait, rate: float, rng: np.random.Generator,
                    layout: str = "insoles", harsh: bool = False) -> dict[str, Stream]:
    """Per topic (wall s, stamps ns, fz N) in arrival order, with a random mix of spoilers (harsh: more
    topics stopping and pausing)."""
    stop_p = 0.4 if harsh else 0.15
    dt = 1.0 / rate
    t0 = int(gait.load_stamps_ns[0])
    loads = {t: v for feet in layout_loads(gait, layout).values() for t, v in feet.items()}
    topics = list(loads)
    out: dict[str, Stream] = {}
    plate = topics[int(rng.integers(len(topics)))]
    shifted = rng.random() < 0.5
    noise = float(rng.choice([0.0, 2.0, 6.0, 12.0]))
    for j, topic in enumerate(topics):
        stamps = gait.load_stamps_ns.astype(np.int64).copy()
        values = loads[topic].astype(float).copy()
        if shifted and (topic.endswith("toe") or topic.endswith("right")):
            stamps += int(round(0.37 * dt * NS_PER_S))       # unsynchronised sensors: distinct groups
        if noise:
            values += rng.normal(0.0, noise, len(values))
        if topic == plate:
            values -= 25.0                                      # a plate's unloaded offset
        keep = np.ones(len(stamps), dtype=bool)
        t = (stamps - t0) / NS_PER_S
        for _ in range(int(rng.integers(0, 5 if harsh else 3))):  # silent gaps, some longer than silence_s
            a = rng.uniform(0.0, t[-1])
            keep &= ~((t >= a) & (t < a + float(rng.choice([0.03, 0.2, 0.45, 0.7, 1.3]))))
        if rng.random() < 0.15:
            keep &= t >= 0.8                                    # silent from the start
        if rng.random() < stop_p:
            keep &= t < t[-1] - float(rng.choice([0.6, 1.5, 3.0]))   # stops for good
        stamps, values = stamps[keep], values[keep]
        wall = (stamps - t0) / NS_PER_S
        if rng.random() < 0.3:                                  # lags, then catches up in a burst
            a = rng.uniform(0.0, wall[-1])
            lagging = (wall >= a) & (wall < a + rng.uniform(0.1, 1.0))
            wall = np.maximum.accumulate(wall + np.where(lagging, float(rng.choice([0.2, 0.8])), 0.0))
        n = len(stamps)
        if n > 50:
            bad = rng.random(n) < float(rng.choice([0.0, 0.002, 0.01]))
            values[bad] = np.nan
            if rng.random() < 0.5:                              # a run of NaN
                a = int(rng.integers(n - 40))
                values[a:a + int(rng.integers(2, 40))] = np.nan
            if rng.random() < 0.3:
                values[int(rng.integers(n))] = np.inf if rng.random() < 0.5 else -np.inf
        order_s, order_v, order_w = list(stamps), list(values), list(wall)
        for _ in range(int(rng.integers(0, 3))):                # repeated stamps (maybe another value)
            k = int(rng.integers(1, len(order_s)))
            order_s.insert(k, order_s[k - 1])
            order_v.insert(k, order_v[k - 1] + float(rng.choice([0.0, 50.0])))
            order_w.insert(k, order_w[k - 1])
        if rng.random() < 0.2 and len(order_s) > 10:            # a stray old stamp
            k = int(rng.integers(5, len(order_s)))
            order_s.insert(k, order_s[k - 1] - int(3 * dt * NS_PER_S))
            order_v.insert(k, order_v[k - 1])
            order_w.insert(k, order_w[k - 1])
        out[topic] = (np.array(order_w), np.array(order_s, dtype=np.int64), np.array(order_v))
    if rng.random() < 0.3:                                      # bag loop: the first 2 s again
        end = max(float(w[-1]) for w, _, _ in out.values())
        for topic, (w, s, v) in out.items():
            first = (s - t0) < 2 * NS_PER_S
            out[topic] = (np.concatenate([w, end + 0.01 + w[first]]), np.concatenate([s, s[first]]),
                          np.concatenate([v, v[first]]))
    return out


def chunked(streams: dict[str, Stream], rng: np.random.Generator,
            landmarks: tuple[np.ndarray, np.ndarray] | None = None) -> list[Chunk]:
    """Chunks of one topic's consecutive samples (1 sample .. 0.3 s), in order of their first arrival."""
    items: list[tuple[float, int, Chunk]] = []
    jitter = float(rng.choice([0.0, 0.01, 0.05]))   # arrival order of the topics' chunks shuffled a bit
    for j, (topic, (wall, stamps, values)) in enumerate(streams.items()):
        i = 0
        while i < len(stamps):
            span = float(rng.choice([0.0, 0.002, 0.01, 0.05, 0.1, 0.1, 0.1, 0.3]))
            end = int(np.searchsorted(wall, wall[i] + span, "right"))
            end = max(i + 1, min(end, i + int(rng.choice([1, 3, 10, 60, 1000]))))
            items.append((float(wall[i]) + rng.uniform(0.0, jitter), j,
                          ("load", topic, stamps[i:end], values[i:end])))
            i = end
    if landmarks is not None:
        stamps, joints = landmarks
        t0 = min(int(s[0]) for _, s, _ in streams.values())
        lead = float(rng.choice([0.0, 0.05, -0.1]))
        for s, x in zip(stamps.tolist(), joints):
            items.append(((s - t0) / NS_PER_S + lead, -1, ("landmarks", int(s), x)))
    # jitter must not reorder a topic's own chunks: per topic, arrival keys made non-decreasing
    last: dict[int, float] = {}
    for n, (key, j, c) in enumerate(items):
        if j >= 0:
            key = max(key, last.get(j, key))
            last[j] = key
            items[n] = (key, j, c)
    items.sort(key=lambda it: (it[0], it[1]))
    return [c for _, _, c in items]


def issue_tuple(q: QualityIssue) -> tuple[Any, ...]:
    return (q.stamp_ns, q.node, q.level, q.message, q.key, sorted(q.values.items()))


def detector_state(d: LoadEventDetector) -> tuple[Any, ...]:
    """Everything the detector's future output depends on (white box: private attributes)."""
    sensors = [(s.name, s.last_ns, s.qt[s.qh:], s.qv[s.qh:], s.held_ns, s.held_n, s.silent,
                list(s.baseline._clocks), list(s.baseline._raws), list(s.baseline._sorted), s.baseline.value)
               for s in d._sensors.values()]
    feet = [(t.name, t.processed_ns, t.state, t.candidate, t.prev, t.swing_clock_ns) for t in d._feet.values()]
    return d._first_ns, d._newest_ns, sorted(d._open_issues), d._deadline, sensors, feet


def stage_state(st: GaitEventStage) -> tuple[Any, ...]:
    coverage = [(c.starts, c.ends) for c in st._coverage.values()]
    return (st._topic_last, st._landmark_last, st._newest, coverage, st._held, st._seq, st._released_ns,
            list(st._load_events), list(st._to_check), detector_state(st.load))


def compare_detector(streams: dict[str, Stream], chunks: list[Chunk], cfg: Config) -> tuple[int, int]:
    """Per-sample vs add_many over the same chunks: equal outputs chunk by chunk. (events, issues)."""
    one = LoadEventDetector(cfg.foot_sensors, cfg.body_weight_n)
    many = LoadEventDetector(cfg.foot_sensors, cfg.body_weight_n)
    n_events = n_issues = 0
    for n, (_, topic, stamps, values) in enumerate(chunks):
        want_e: list[GaitEvent] = []
        want_i: list[QualityIssue] = []
        want_e_at: list[int] = []   # index of the sample whose add() output each event / issue
        want_i_at: list[int] = []
        for k, (s, v) in enumerate(zip(stamps.tolist(), values.tolist())):
            e, i = one.add(topic, s, v)
            want_e += e
            want_i += i
            want_e_at += [k] * len(e)
            want_i_at += [k] * len(i)
        if n % 2:
            got_e, got_i = many.add_many(topic, stamps, values)
        else:   # the indexed form GaitEventStage.add_loads relies on
            at_e, at_i = many._add_many(topic, stamps, values)
            got_e, got_i = [e for _, e in at_e], [q for _, q in at_i]
            assert [k for k, _ in at_e] == want_e_at, (n, topic)
            assert [k for k, _ in at_i] == want_i_at, (n, topic)
        assert got_e == want_e, (n, topic, got_e, want_e)
        assert [issue_tuple(q) for q in got_i] == [issue_tuple(q) for q in want_i], (n, topic, got_i, want_i)
        assert detector_state(many) == detector_state(one), (n, topic)
        n_events += len(want_e)
        n_issues += len(want_i)
    return n_events, n_issues


def compare_stage(chunks: list[Chunk], cfg: Config) -> tuple[int, int]:
    """Per-sample add_load vs add_loads (landmarks interleaved): equal outputs chunk by chunk."""
    one, many = GaitEventStage(cfg), GaitEventStage(cfg)
    n_events = n_issues = 0
    for n, chunk in enumerate(chunks):
        want_e: list[GaitEvent] = []
        want_i: list[QualityIssue] = []
        if chunk[0] == "landmarks":
            _, stamp, joints = chunk
            want_e, want_i = one.add_landmarks(stamp, joints)
            got_e, got_i = many.add_landmarks(stamp, joints)
        else:
            _, topic, stamps, values = chunk
            for s, v in zip(stamps.tolist(), values.tolist()):
                e, i = one.add_load(topic, s, v)
                want_e += e
                want_i += i
            got_e, got_i = many.add_loads(topic, stamps, values)
        assert got_e == want_e, (n, chunk[:2], got_e, want_e)
        assert [issue_tuple(q) for q in got_i] == [issue_tuple(q) for q in want_i], (n, chunk[:2], got_i, want_i)
        assert stage_state(many) == stage_state(one), (n, chunk[:2])
        n_events += len(want_e)
        n_issues += len(want_i)
    return n_events, n_issues


def quantised_streams(feet: dict[str, list[str]], on_n: float, off_n: float, rng: np.random.Generator,
                      rate: float = 500.0, min_s: float = 0.1) -> dict[str, Stream]:
    """Loads that sit exactly on the thresholds for runs of exactly the minimum durations (+-1 sample):
    no noise, so baselines are exact and every comparison is tested at its boundary."""
    dt = 1.0 / rate
    n = int(8.0 * rate)
    grid = 1_000_000_000 + np.round(np.arange(n) * dt * NS_PER_S).astype(np.int64)
    levels = [0.0, off_n, on_n, 0.5 * (on_n + off_n), 2 * on_n, 400.0, -25.0, on_n + 1.0,
              float(np.nextafter(on_n, np.inf)), float(np.nextafter(off_n, -np.inf)), off_n - 1.0]
    k_min = int(round(min_s * rate))
    runs = [1, 2, 5, k_min - 1, k_min, k_min + 1, 3 * k_min]
    out: dict[str, Stream] = {}
    for foot, topics in feet.items():
        carrier = np.zeros(n, dtype=int)
        level = np.zeros(n)
        i = 0
        while i < n:
            k = int(rng.choice(runs))
            level[i:i + k] = levels[int(rng.integers(len(levels)))]
            carrier[i:i + k] = int(rng.integers(len(topics)))
            i += k
        for j, topic in enumerate(topics):
            stamps = grid + (int(round(0.37 * dt * NS_PER_S)) if j % 2 and rng.random() < 0.5 else 0)
            values = np.where(carrier == j, level, 0.0)
            if rng.random() < 0.2:
                values[rng.random(n) < 0.01] = np.nan
            keep = np.ones(n, dtype=bool)
            t = (stamps - grid[0]) / NS_PER_S
            if rng.random() < 0.3:   # silent for a while (longer or shorter than silence_s)
                a = rng.uniform(0.0, 7.0)
                keep &= ~((t >= a) & (t < a + float(rng.choice([0.3, 0.7, 1.5]))))
            if rng.random() < 0.1:   # silent from the start
                keep &= t >= 0.7
            out[topic] = (t[keep], stamps[keep], values[keep])
    return out


# ----------------------------------------------------------------------------- detector
@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("rate", RATES)
def test_add_many_equals_add_one_by_one(seed: int, rate: float) -> None:
    gait = walk(seed, rate)
    totals = np.zeros(2, dtype=int)
    for variant in range(VARIANTS):
        layout = LAYOUTS[variant % len(LAYOUTS)]
        cfg = layout_config(gait, layout)
        rng = np.random.default_rng([seed, int(rate), variant])
        streams = spoiled_streams(gait, rate, rng, layout)
        totals += compare_detector(streams, chunked(streams, rng), cfg)
    assert totals[0] >= 5 * VARIANTS     # the comparison is not vacuous: events ...
    assert totals[1] >= VARIANTS         # ... and issues


@pytest.mark.parametrize("layout", LAYOUTS)
def test_add_many_equals_add_one_by_one_at_exact_thresholds(layout: str) -> None:
    cfg = layout_config(walk(0, 500.0), layout)
    det = LoadEventDetector(cfg.foot_sensors, cfg.body_weight_n)
    totals = np.zeros(2, dtype=int)
    for variant in range(12):
        rng = np.random.default_rng([variant, 11])
        streams = quantised_streams(cfg.foot_sensors, det.on_n, det.off_n, rng)  # type: ignore[arg-type]
        totals += compare_detector(streams, chunked(streams, rng), cfg)
    assert totals[0] >= 100


def test_add_many_clean_walk_in_converter_chunks() -> None:
    """The converter's case: 0.1 s chunks per topic in stamp order; same events as the walk's truth."""
    gait = walk(0, 500.0)
    cfg = load_config(overrides=gait.params)
    det = LoadEventDetector(cfg.foot_sensors, cfg.body_weight_n)
    stamps = gait.load_stamps_ns
    events: list[GaitEvent] = []
    edges = np.arange(stamps[0], stamps[-1] + NS_PER_S // 10, NS_PER_S // 10)
    for a, b in zip(edges[:-1], edges[1:]):
        i0, i1 = np.searchsorted(stamps, [a, b])
        for topic in gait.loads:
            e, issues = det.add_many(topic, stamps[i0:i1], gait.loads[topic][i0:i1])
            assert issues == []
            events += e
    reference = LoadEventDetector(cfg.foot_sensors, cfg.body_weight_n)
    want: list[GaitEvent] = []
    for topic, stamp, fz in gait.load_items:
        want += reference.add(topic, stamp, fz)[0]
    assert events == want and len(events) >= 10
    for e in events:   # and they are the walk's events (threshold crossings, within a sample)
        truth = min(gait.events, key=lambda t: abs(t.stamp_ns - e.stamp_ns))
        assert (truth.foot, truth.kind) == (e.foot, e.kind)
        assert abs(truth.stamp_ns - e.stamp_ns) <= NS_PER_S / 500.0


def test_add_many_edge_inputs() -> None:
    det = LoadEventDetector({"left": ["/a"], "right": ["/b"]}, 700.0)
    assert det.add_many("/a", np.array([], dtype=np.int64), np.array([])) == ([], [])
    with pytest.raises(InputError):
        det.add_many("/nope", np.array([1]), np.array([1.0]))
    with pytest.raises(InputError):
        det.add_many("/a", np.array([1, 2]), np.array([1.0]))
    # Lists are accepted; the detector keeps its own copy of the samples it queues.
    stamps = np.arange(100, dtype=np.int64) * 2_000_000
    values = np.where((stamps > 50_000_000) & (stamps < 150_000_000), 400.0, 0.0)
    other = LoadEventDetector({"left": ["/a"], "right": ["/b"]}, 700.0)
    got, _ = det.add_many("/a", stamps.tolist(), values.tolist())
    want = [e for s, v in zip(stamps.tolist(), values.tolist()) for e in other.add("/a", s, v)[0]]
    assert got == want
    buf_s, buf_v = stamps + 200_000_000, values.copy()
    got, _ = det.add_many("/a", buf_s, buf_v)
    buf_s[:] = 0
    buf_v[:] = np.nan
    want = [e for s, v in zip((stamps + 200_000_000).tolist(), values.tolist()) for e in other.add("/a", s, v)[0]]
    assert got == want


# ----------------------------------------------------------------------------- stage
@pytest.mark.parametrize("source", ["load", "auto", "kinematic", "reference"])
@pytest.mark.parametrize("seed", SEEDS)
def test_add_loads_equals_add_load_one_by_one(source: str, seed: int) -> None:
    rate = RATES[seed % len(RATES)]
    gait = walk(seed, rate)
    totals = np.zeros(2, dtype=int)
    for variant in range(VARIANTS):
        layout = LAYOUTS[(variant + seed) % len(LAYOUTS)]
        cfg = layout_config(gait, layout, **{"events.source": source})
        rng = np.random.default_rng([seed, int(rate), variant, 7])
        streams = spoiled_streams(gait, rate, rng, layout, harsh=variant % 2 == 1)
        with_landmarks = source != "load" or variant % 3 != 2
        chunks = chunked(streams, rng, joints_of(seed, rate) if with_landmarks else None)
        totals += compare_stage(chunks, cfg)
    assert (totals[0] >= 5 or source == "reference") and totals[1] >= 1


@pytest.mark.parametrize("source", ["load", "auto"])
def test_add_loads_equals_add_load_one_by_one_at_exact_thresholds(source: str) -> None:
    gait = walk(1, 500.0)
    totals = np.zeros(2, dtype=int)
    for variant in range(6):
        layout = LAYOUTS[variant % len(LAYOUTS)]
        cfg = layout_config(gait, layout, **{"events.source": source})
        detector = GaitEventStage(cfg).load
        rng = np.random.default_rng([variant, 13])
        streams = quantised_streams(cfg.foot_sensors, detector.on_n, detector.off_n, rng)  # type: ignore[arg-type]
        totals += compare_stage(chunked(streams, rng, joints_of(1, 500.0) if variant % 2 else None), cfg)
    assert totals[0] >= 50


def test_add_loads_unknown_topic_and_empty() -> None:
    gait = walk(0, 500.0)
    stage = GaitEventStage(load_config(overrides=gait.params))
    assert stage.add_loads("/insole/left/heel", [], []) == ([], [])
    with pytest.raises(InputError):
        stage.add_loads("/nope", np.array([1]), np.array([1.0]))
