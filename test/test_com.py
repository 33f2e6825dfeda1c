"""ComEstimator: streaming equals the batch zero-phase filter; gaps, drops, resets."""
from __future__ import annotations

import numpy as np
import pytest

from ballistic_ros.core.com import ComEstimator, StanceTracker
from ballistic_ros.core.progression import direction_of
from ballistic_ros.core.config import load_config
from ballistic_ros.core.filtering import LowpassDesign, batch_fill_gaps, filter_batch
from ballistic_ros.core.records import NS_PER_S, ComSample, GaitEvent, SegmentFrame


def _cfg(**kw: object):
    return load_config(overrides={"body_mass_kg": 70.0, "height_m": 1.75, **kw})


def _frames(fs: float, n: int, seed: int = 0) -> list[SegmentFrame]:
    rng = np.random.default_rng(seed)
    t = np.arange(n) / fs
    base = np.stack([1.2 * t, 0.02 * np.sin(2 * np.pi * t), 0.9 + 0.02 * np.cos(4 * np.pi * t)], axis=-1)
    frames = []
    for i in range(n):
        seg = base[i] + rng.normal(0, 0.01, (7, 3))
        joints = base[i] + rng.normal(0, 0.01, (10, 3))
        frames.append(SegmentFrame(int(round((1.0 + t[i]) * NS_PER_S)), seg, np.zeros((7, 3)), joints))
    return frames


def _stream(est: ComEstimator, frames: list[SegmentFrame]) -> list[ComSample]:
    out: list[ComSample] = []
    for f in frames:
        out += est.add(f)[0]
    return out + est.flush()[0]


@pytest.mark.parametrize("fs", [100.0, 250.0])
def test_streaming_equals_batch_filter(fs: float) -> None:
    frames = _frames(fs, 300)
    frames[120] = SegmentFrame(frames[120].stamp_ns, np.full((7, 3), np.nan), np.zeros((7, 3)), frames[120].joints)
    est = ComEstimator(_cfg())
    out = _stream(est, frames)
    assert [s.stamp_ns for s in out] == [f.stamp_ns for f in frames]
    chans = np.stack([est.channels(f) for f in frames])
    filled, interp = batch_fill_gaps(chans, int(np.floor(0.1 * fs + 1e-9)))
    pos, vel = filter_batch(filled, LowpassDesign(fs, 10.0, 0.14))
    lab = np.stack([s.lab for s in out])
    lab_vel = np.stack([s.lab_vel for s in out])
    rel_r = np.stack([s.rel_right for s in out])
    np.testing.assert_allclose(lab, pos[:, :3], atol=1e-12, rtol=0)
    np.testing.assert_allclose(lab_vel, vel[:, :3], atol=1e-12, rtol=0)
    np.testing.assert_allclose(rel_r, pos[:, :3] - pos[:, 6:9], atol=1e-12, rtol=0)
    assert np.array_equal(np.isnan(lab[:, 0]), np.isnan(pos[:, 0]))
    assert [s.interpolated for s in out] == list(interp)
    assert out[120].interpolated and out[120].valid


def test_lag_and_rate_detection() -> None:
    est = ComEstimator(_cfg())
    frames = _frames(100.0, 40)
    emitted_at = {}
    for i, f in enumerate(frames):
        for s in est.add(f)[0]:
            emitted_at[s.stamp_ns] = i
    assert est.lag_s == pytest.approx(0.15)  # K = 14 samples + 1 for the velocity FIR
    idx = {f.stamp_ns: i for i, f in enumerate(frames)}
    assert all(emitted_at[s] - idx[s] == 15 for s in emitted_at if idx[s] >= 6)


def test_dropped_frames_become_a_flagged_gap() -> None:
    frames = _frames(100.0, 200)
    del frames[100:104]  # 40 ms of frames never arrived
    out = _stream(ComEstimator(_cfg()), frames)
    stamps = [s.stamp_ns for s in out]
    assert len(out) == 200  # the missing slots are filled with their nominal stamps
    assert all(b - a == 10_000_000 for a, b in zip(stamps, stamps[1:]))
    assert all(s.interpolated for s in out[100:104]) and all(s.valid for s in out[100:104])


def test_long_gap_is_invalid_and_reported_once() -> None:
    frames = _frames(100.0, 300)
    for i in range(100, 130):  # 0.3 s: beyond the 0.1 s gap limit
        frames[i] = SegmentFrame(frames[i].stamp_ns, np.full((7, 3), np.nan), np.zeros((7, 3)), frames[i].joints)
    est = ComEstimator(_cfg())
    out, issues = [], []
    for f in frames:
        s, i = est.add(f)
        out += s
        issues += i
    assert not any(s.valid for s in out[100:130])
    assert [i.key for i in issues] == ["com_invalid"]


def test_backwards_stamps_reset_the_filter() -> None:
    frames = _frames(100.0, 100)
    est = ComEstimator(_cfg())
    for f in frames:
        est.add(f)
    samples, issues = est.add(frames[0])
    assert samples == [] and issues[0].key == "backwards"


def test_stance_tracker_labels_by_event_time() -> None:
    tr = StanceTracker(_cfg())
    tr.add_event(GaitEvent(2 * NS_PER_S, "right", "heel_contact"))
    tr.add_event(GaitEvent(3 * NS_PER_S, "left", "heel_contact"))
    assert tr.stance_at(int(1.5 * NS_PER_S)) is None
    assert tr.stance_at(int(2.5 * NS_PER_S)) == "right"
    assert tr.stance_at(3 * NS_PER_S) == "left"
    np.testing.assert_allclose(direction_of(np.array([-0.6, 0.8])), [-0.6, 0.8])
    assert direction_of(np.array([0.01, 0.02])) is None  # too slow to have a direction
