"""core/stream_merge.StampMerge: stamp order across streams whatever the arrival order; no wait for quiet
streams; and, in front of the gait-event stage, the events of bag order from badly skewed arrivals."""
from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from ballistic_ros.core import regressions  # noqa: F401  (marker-set functions)
from ballistic_ros.core.config import load_config
from ballistic_ros.core.errors import ConfigError
from ballistic_ros.core.gait_events import GaitEventStage
from ballistic_ros.core.records import GaitEvent
from ballistic_ros.core.segments import SegmentModel
from ballistic_ros.core.stream_merge import StampMerge
from ballistic_ros.core.synthetic import generate_gait

MS = 1_000_000


def _arrivals(streams: dict[str, list[int]], rng: np.random.Generator, burst: int) -> list[tuple[str, int]]:
    """All samples, each stream in its own order, the streams interleaved at random in bursts of up to
    `burst` samples (an executor working through one backlog after another)."""
    pos = {s: 0 for s in streams}
    out = []
    while any(pos[s] < len(v) for s, v in streams.items()):
        s = rng.choice([s for s in streams if pos[s] < len(streams[s])])
        k = int(rng.integers(1, burst + 1))
        for t in streams[s][pos[s]:pos[s] + k]:
            out.append((s, t))
        pos[s] += k
    return out


@pytest.mark.parametrize('seed', range(5))
def test_released_in_stamp_order_whatever_the_arrival_order(seed: int) -> None:
    rng = np.random.default_rng(seed)
    streams = {'a': list(range(0, 2000 * MS, 2 * MS)), 'b': list(range(0, 2000 * MS, 2 * MS)),
               'c': list(range(MS, 2000 * MS, 10 * MS)), 'd': sorted(rng.integers(0, 2000 * MS, 300).tolist())}
    merge = StampMerge(list(streams), patience_s=0.5)
    out = []
    for stream, t in _arrivals(streams, rng, burst=200):
        out += merge.push(stream, t, (stream, t), now_s=0.0)   # wall time stands still: nothing is quiet
    rank = {s: i for i, s in enumerate(streams)}
    want = sorted(((s, t) for s, ts in streams.items() for t in ts), key=lambda x: (x[1], rank[x[0]]))
    got = [(s, t) for s, t, _ in out]
    # what was released is a prefix of the stamp order; the rest waits for a stream to go on (or drain)
    assert got == want[:len(got)]
    assert len(got) > len(want) // 2
    assert got + [(s, t) for s, t, _ in merge.drain()] == want
    assert all(payload == (s, t) for s, t, payload in out)


def test_a_quiet_stream_is_not_waited_for() -> None:
    merge = StampMerge(['a', 'b'], patience_s=0.5)
    assert merge.push('a', 1 * MS, None, now_s=10.0) == []          # b never spoke: wait (patience)
    assert merge.poll(10.4) == []
    assert [t for _, t, _ in merge.poll(10.6)] == [1 * MS]          # b quiet since the start
    assert [t for _, t, _ in merge.push('a', 3 * MS, None, now_s=10.65)] == [3 * MS]   # b still quiet
    assert merge.push('b', 2 * MS, None, now_s=10.7) == []          # b speaks (late): a is waited for
    assert [t for _, t, _ in merge.push('a', 4 * MS, None, now_s=10.8)] == [2 * MS]
    # b stops: a's samples wait for patience of wall time after b's last arrival, then flow
    assert merge.push('a', 5 * MS, None, now_s=11.0) == []
    assert merge.poll(11.1) == []
    assert [t for _, t, _ in merge.poll(11.21)] == [4 * MS, 5 * MS]
    assert [t for _, t, _ in merge.push('a', 7 * MS, None, now_s=11.3)] == [7 * MS]
    assert merge.buffered == 0


def test_stamps_going_backwards_release_what_came_before() -> None:
    merge = StampMerge(['a', 'b'], patience_s=0.5)
    merge.push('a', 10 * MS, 'a10', 0.0)
    merge.push('a', 12 * MS, 'a12', 0.0)
    out = merge.push('b', 11 * MS, 'b11', 0.0)
    assert [p for _, _, p in out] == ['a10', 'b11']
    out = merge.push('b', 1 * MS, 'b1', 0.0)                          # b loops back
    assert [p for _, _, p in out] == ['a12', 'b1']


def test_invalid_arguments() -> None:
    with pytest.raises(ConfigError):
        StampMerge(['a', 'a'], 0.5)
    with pytest.raises(ConfigError):
        StampMerge(['a'], float('nan'))
    with pytest.raises(KeyError, match='unknown stream'):
        StampMerge(['a'], 0.5).push('x', 0, None, 0.0)


def _stage_inputs(seed: int) -> tuple[Any, dict[str, list[tuple[int, Any]]]]:
    gait = generate_gait(seed=seed, n_steps=10, load_rate_hz=500.0, noise_n=2.0)
    cfg = load_config(overrides=gait.params)
    model = SegmentModel(cfg)
    streams: dict[str, list[tuple[int, Any]]] = {
        t: list(zip(gait.load_stamps_ns.tolist(), v.tolist())) for t, v in gait.loads.items()}
    streams['landmarks'] = [(int(s), model.frame(int(s), x)[0].joints)
                            for s, x in zip(gait.marker_stamps_ns, gait.markers)]
    return cfg, streams


def _run_stage(cfg: Any, items: list[tuple[str, int, Any]]) -> tuple[list[GaitEvent], list[str]]:
    stage = GaitEventStage(cfg)
    events: list[GaitEvent] = []
    issues: list[str] = []
    for stream, stamp, value in items:
        new, iss = (stage.add_landmarks(stamp, value) if stream == 'landmarks'
                    else stage.add_load(stream, stamp, value))
        events += new
        issues += [q.message for q in iss]
    return events, issues


def test_stage_behind_the_merge_sees_bag_order() -> None:
    """Arrivals skewed by seconds of data time between topics (bursts of 2000 samples = 4 s of one
    sensor): fed as they come, the stage reports sensors silent and loses events; behind the merge it
    gives exactly the events and issues of stamp (bag) order."""
    cfg, streams = _stage_inputs(seed=3)
    rank = {s: i for i, s in enumerate(streams)}
    bag_order = sorted(((s, t, v) for s, items in streams.items() for t, v in items),
                       key=lambda x: (x[1], rank[x[0]]))
    want = _run_stage(cfg, bag_order)
    assert len(want[0]) >= 18
    rng = np.random.default_rng(0)
    stamps = {s: [t for t, _ in items] for s, items in streams.items()}
    values = {s: dict(items) for s, items in streams.items()}
    arrivals = [(s, t, values[s][t]) for s, t in _arrivals(stamps, rng, burst=2000)]
    raw = _run_stage(cfg, arrivals)
    assert raw != want and any('silent' in m for m in raw[1])      # the failure the merge exists for
    merge = StampMerge(list(streams), patience_s=0.5)
    merged: list[tuple[str, int, Any]] = []
    for s, t, v in arrivals:
        merged += merge.push(s, t, v, now_s=0.0)
    merged += merge.drain()
    assert _run_stage(cfg, merged) == want
    assert [(s, t) for s, t, _ in merged] == [(s, t) for s, t, _ in bag_order]
