"""Tests of core/events.py on synthetic trapezoid foot loads with known threshold crossings."""
from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import pytest
from scipy.optimize import brentq

from ballistic_ros.core.errors import ConfigError, InputError
from ballistic_ros.core.events import LoadEventDetector, detect_events_batch
from ballistic_ros.core.records import NS_PER_S, GaitEvent, QualityIssue

BW = 700.0                       # N, body weight of a 71 kg subject
ON, OFF = 0.05 * BW, 0.03 * BW   # N, the detector's default thresholds
CYCLE_S, STANCE_S = 1.1, 0.7     # s, gait cycle and stance duration (~64 % stance)
HEEL, TOE = "/insole/{}/heel", "/insole/{}/toe"
INSOLES = {foot: [HEEL.format(foot), TOE.format(foot)] for foot in ("left", "right")}
PLATES = {foot: [f"/gait/load/{foot}"] for foot in ("left", "right")}

Load = Callable[[np.ndarray], np.ndarray]
Sample = tuple[str, int, float]


def trapezoid(t: np.ndarray, start: float, end: float, ramp: float, peak: float) -> np.ndarray:
    """0 outside [start, end], linear ramps of `ramp` s up to `peak` N."""
    return peak * np.clip(np.minimum((t - start) / ramp, (end - t) / ramp), 0.0, 1.0)


def contacts(foot: str, first_s: float = 0.3, n: int = 6) -> list[float]:
    """Heel-contact times (s): left at first_s + k*cycle, right half a cycle later."""
    offset = 0.0 if foot == "left" else CYCLE_S / 2
    return [first_s + offset + k * CYCLE_S for k in range(n)]


def heel_load(hcs: Sequence[float]) -> Load:
    """Heel insole: loaded over the first 60 % of stance, 450 N peak, 40 ms ramps."""
    return lambda t: sum((trapezoid(t, h, h + 0.6 * STANCE_S, 0.04, 450.0) for h in hcs),
                         np.zeros_like(t))


def toe_load(hcs: Sequence[float]) -> Load:
    """Forefoot insole: loaded over the last 70 % of stance, 500 N peak, 50 ms ramps."""
    return lambda t: sum((trapezoid(t, h + 0.3 * STANCE_S, h + STANCE_S, 0.05, 500.0) for h in hcs),
                         np.zeros_like(t))


def plate_load(hcs: Sequence[float]) -> Load:
    """One per-foot sensor (plate or belt): the whole stance, 700 N peak, 50 ms ramps."""
    return lambda t: sum((trapezoid(t, h, h + STANCE_S, 0.05, BW) for h in hcs), np.zeros_like(t))


def sample(name: str, load: Load, fs: float, t_end: float, phase: float = 0.0,
           offset: float = 0.0, noise: float = 0.0, seed: int = 0) -> list[Sample]:
    """A sensor stream at fs Hz (stamps (k + phase)/fs, int ns), plus offset and uniform noise (N)."""
    stamps = np.round((np.arange(int(t_end * fs)) + phase) / fs * NS_PER_S).astype(np.int64)
    values = load(stamps / NS_PER_S) + offset
    if noise:
        values = values + np.random.default_rng(seed).uniform(-noise, noise, size=len(values))
    return [(name, int(s), float(v)) for s, v in zip(stamps, values)]


def by_stamp(*streams: list[Sample]) -> list[Sample]:
    """Arrival in stamp order (ties: stream order)."""
    merged = [(s[1], i, j, s) for i, stream in enumerate(streams) for j, s in enumerate(stream)]
    return [s for *_, s in sorted(merged)]


def crossings(load: Load, t_end: float, t_start: float = 0.0) -> list[tuple[float, str]]:
    """Exact heel contacts (rising through ON) and toe-offs (falling through OFF) of a load."""
    grid = np.arange(t_start, t_end, 1e-4)
    f = load(grid)
    out: list[tuple[float, str]] = []
    for thr, kind, hits in ((ON, "heel_contact", (f[:-1] <= ON) & (f[1:] > ON)),
                            (OFF, "toe_off", (f[:-1] >= OFF) & (f[1:] < OFF))):
        for i in np.flatnonzero(hits):
            out.append((brentq(lambda t: float(load(np.array([t]))[0]) - thr,
                               grid[i], grid[i + 1]), kind))
    return sorted(out)


def run(samples: list[Sample], foot_sensors: dict[str, list[str]] = INSOLES, **kw: float
        ) -> tuple[list[GaitEvent], list[QualityIssue], list[int]]:
    """Feed samples; events, issues, and the stamp of the sample whose add() emitted each event."""
    det = LoadEventDetector(foot_sensors, BW, **kw)  # type: ignore[arg-type]
    events: list[GaitEvent] = []
    issues: list[QualityIssue] = []
    emitted_at: list[int] = []
    for name, stamp, fz in samples:
        ev, iss = det.add(name, stamp, fz)
        events.extend(ev)
        emitted_at.extend([stamp] * len(ev))
        issues.extend(iss)
    tail_events, tail_issues = det.flush()
    assert tail_events == []
    issues.extend(tail_issues)
    return events, issues, emitted_at


def assert_matches(events: list[GaitEvent], foot: str, expected: list[tuple[float, str]],
                   tolerance_s: float, t_end: float, lag_s: float = 0.1 + 0.02) -> None:
    """The foot's events are the expected crossings (those confirmable before t_end), each within
    tolerance_s."""
    got = [(e.stamp_ns / NS_PER_S, e.kind) for e in events if e.foot == foot]
    want = [(t, k) for t, k in expected if t + lag_s < t_end]
    assert [k for _, k in got] == [k for _, k in want], (got, want)
    for (tg, _), (tw, _) in zip(got, want):
        assert abs(tg - tw) <= tolerance_s, (tg, tw)
    assert all(e.source == "load" for e in events)


def insole_walk(fs: float, t_end: float, offset: float = 0.0, first_s: float = 0.3,
                noise: float = 0.0) -> tuple[list[list[Sample]], dict[str, Load]]:
    """Heel + toe streams of both feet (toe sampled 0.37 sample later: unsynchronised)."""
    streams, loads = [], {}
    for i, foot in enumerate(("left", "right")):
        hcs = contacts(foot, first_s)
        heel, toe = heel_load(hcs), toe_load(hcs)
        loads[foot] = (lambda h, t: lambda x: h(x) + t(x))(heel, toe)
        streams.append(sample(HEEL.format(foot), heel, fs, t_end, 0.0, offset, noise, 2 * i))
        streams.append(sample(TOE.format(foot), toe, fs, t_end, 0.37, offset, noise, 2 * i + 1))
    return streams, loads


# ----------------------------------------------------------------------------- timing
@pytest.mark.parametrize("fs", [500.0, 1000.0])
def test_insole_events_within_one_sample(fs: float) -> None:
    t_end = 6.5
    streams, loads = insole_walk(fs, t_end)
    events, issues, emitted_at = run(by_stamp(*streams))
    assert issues == []
    for foot in ("left", "right"):
        assert_matches(events, foot, crossings(loads[foot], t_end), 1.0 / fs, t_end)
    assert len(events) >= 20
    # Latency: min duration (0.1 s) plus about one sample (the other sensor's watermark).
    for event, at in zip(events, emitted_at):
        latency = (at - event.stamp_ns) / NS_PER_S
        assert 0.1 <= latency <= 0.1 + 2.0 / fs
    # Per foot, time order.
    for foot in ("left", "right"):
        stamps = [e.stamp_ns for e in events if e.foot == foot]
        assert stamps == sorted(stamps)


def test_single_sensor_per_foot_at_200_hz() -> None:
    fs, t_end = 200.0, 6.5
    loads = {foot: plate_load(contacts(foot)) for foot in ("left", "right")}
    streams = [sample(PLATES[f][0], loads[f], fs, t_end) for f in ("left", "right")]
    events, issues, _ = run(by_stamp(*streams), PLATES)
    assert issues == []
    for foot in ("left", "right"):
        assert_matches(events, foot, crossings(loads[foot], t_end), 1.0 / fs, t_end)
        # Both straddling samples lie on one linear ramp here: the interpolation is exact (to ns).
        assert_matches(events, foot, crossings(loads[foot], t_end), 2e-9, t_end)


def test_standing_start_emits_no_event_for_initial_state() -> None:
    fs, t_end = 500.0, 4.0
    streams, loads = insole_walk(fs, t_end, first_s=-0.25)  # left loaded at t=0, right not
    events, _, _ = run(by_stamp(*streams))
    for foot in ("left", "right"):
        assert_matches(events, foot, crossings(loads[foot], t_end, t_start=0.0), 1.0 / fs, t_end)
    assert [e.kind for e in events if e.foot == "left"][0] == "toe_off"


def test_detect_events_batch_drives_the_detector() -> None:
    streams, _ = insole_walk(500.0, 4.0)
    samples = by_stamp(*streams)
    events, _, _ = run(samples)
    assert detect_events_batch(INSOLES, samples, body_weight_n=BW) == events  # type: ignore[arg-type]


# ----------------------------------------------------------------------------- robustness
def test_noise_below_threshold_gives_no_event() -> None:
    quiet: Load = lambda t: np.zeros_like(t)
    streams = [sample(name, quiet, 500.0, 5.0, 0.0, 0.0, 10.0, seed)
               for seed, name in enumerate(INSOLES["left"] + INSOLES["right"])]
    events, issues, _ = run(by_stamp(*streams))
    assert events == [] and issues == []
    # The same noise on a plate sitting at -25 N: still nothing.
    streams = [sample(name, quiet, 500.0, 5.0, 0.0, -25.0, 10.0, seed)
               for seed, name in enumerate(INSOLES["left"] + INSOLES["right"])]
    assert run(by_stamp(*streams))[0] == []


def test_noisy_walk_still_within_one_sample() -> None:
    fs, t_end = 1000.0, 6.5
    streams, loads = insole_walk(fs, t_end, offset=-20.0, noise=5.0)
    events, _, _ = run(by_stamp(*streams))
    for foot in ("left", "right"):
        assert_matches(events, foot, crossings(loads[foot], t_end), 1.0 / fs, t_end)


def test_spike_shorter_than_min_contact_gives_no_event() -> None:
    fs, t_end = 500.0, 4.0
    hcs = contacts("left")
    spike_at = hcs[1] + 0.6 * STANCE_S + 0.13     # heel swing: 0.68 s from heel-off to contact
    spiky = lambda t: heel_load(hcs)(t) + trapezoid(t, spike_at, spike_at + 0.06, 0.01, 300.0)
    streams = [sample(PLATES["left"][0], spiky, fs, t_end)]
    events, _, _ = run(streams[0], {"left": PLATES["left"]})
    clean = crossings(heel_load(hcs), t_end)
    assert_matches(events, "left", clean, 1.0 / fs, t_end)
    # A 0.2 s "spike" is a contact: two more events (proves the spike test can fail).
    longer = lambda t: heel_load(hcs)(t) + trapezoid(t, spike_at, spike_at + 0.2, 0.01, 300.0)
    events_long, _, _ = run(sample(PLATES["left"][0], longer, fs, t_end), {"left": PLATES["left"]})
    assert len(events_long) == len(events) + 2


@pytest.mark.parametrize("fs", [500.0, 1000.0])
def test_offset_plate_gives_same_events(fs: float) -> None:
    t_end = 6.5
    zero, _ = insole_walk(fs, t_end)
    shifted, _ = insole_walk(fs, t_end, offset=-25.0)
    ev0, _, _ = run(by_stamp(*zero))
    ev25, _, _ = run(by_stamp(*shifted))
    assert [(e.foot, e.kind) for e in ev0] == [(e.foot, e.kind) for e in ev25]
    for a, b in zip(ev0, ev25):
        assert abs(a.stamp_ns - b.stamp_ns) <= NS_PER_S / fs


def _chunked(streams: list[list[Sample]], seed: int) -> list[Sample]:
    """Topics delivered in random blocks of 10-100 ms, sensors in random order within a block."""
    rng = np.random.default_rng(seed)
    t_end = max(s[-1][1] for s in streams) + 1
    out: list[Sample] = []
    pos = [0] * len(streams)
    edge = 0
    while edge < t_end:
        edge += int(rng.uniform(0.01, 0.1) * NS_PER_S)
        for i in rng.permutation(len(streams)):
            stream = streams[i]
            while pos[i] < len(stream) and stream[pos[i]][1] < edge:
                out.append(stream[pos[i]])
                pos[i] += 1
    return out


def test_arrival_interleaving_does_not_change_events() -> None:
    streams, _ = insole_walk(500.0, 6.5, offset=-25.0, noise=3.0)
    reference, issues, _ = run(by_stamp(*streams))
    assert issues == [] and len(reference) >= 20
    reversed_ties = by_stamp(*streams[::-1])
    toe_delayed = [s for _, _, s in sorted(
        (s[1] + (int(0.2 * NS_PER_S) if "toe" in s[0] else 0), i, s)
        for i, s in enumerate(by_stamp(*streams)))]
    orders = [reversed_ties, toe_delayed] + [_chunked(streams, seed) for seed in range(4)]
    for order in orders:
        assert order != by_stamp(*streams) or order is reversed_ties
        events, issues, _ = run(order)
        assert issues == []
        assert events == reference


# ----------------------------------------------------------------------------- quality issues
def test_silent_sensor_one_issue_per_episode_and_events_continue() -> None:
    fs, t_end = 500.0, 6.5
    hcs = contacts("left")
    # Left toe stops in swing at 2.2 s, speaks again at 3.4 s, stops again at 4.4 s (all in swing).
    alive = lambda t: ((t < 2.2) | ((t >= 3.4) & (t < 4.4))).astype(float)
    streams, loads = insole_walk(fs, t_end)
    streams[1] = [s for s in streams[1] if alive(np.array([s[1] / NS_PER_S]))[0]]
    events, issues, _ = run(by_stamp(*streams))
    silent = [i for i in issues if i.key == "silent:/insole/left/toe"]
    assert len(silent) == 2 and len(issues) == 2
    assert silent[0].level == "WARN" and silent[0].node == "gait_events"
    assert "/insole/left/toe silent since 2.19" in silent[0].message
    assert abs(silent[0].stamp_ns / NS_PER_S - 2.7) < 0.01   # detected after silence_s = 0.5 s
    # While silent the foot runs on its heel alone (the toe counts 0 N).
    heel, toe = heel_load(hcs), toe_load(hcs)
    effective = lambda t: heel(t) + toe(t) * alive(t)
    assert_matches(events, "left", crossings(effective, t_end), 1.0 / fs, t_end)
    assert sum(e.foot == "left" and e.stamp_ns > 4.4 * NS_PER_S for e in events) >= 2
    assert_matches(events, "right", crossings(loads["right"], t_end), 1.0 / fs, t_end)


def test_sensor_stopping_while_loaded_counts_zero_after_silence_s() -> None:
    fs, t_end = 500.0, 6.5
    hcs = contacts("left")
    streams, _ = insole_walk(fs, t_end)
    streams[1] = [s for s in streams[1] if s[1] < (hcs[1] + 0.4) * NS_PER_S]  # toe stops loaded
    last = streams[1][-1][1] / NS_PER_S
    events, issues, _ = run(by_stamp(*streams))
    assert [i.key for i in issues] == ["silent:/insole/left/toe"]
    heel, toe = heel_load(hcs), toe_load(hcs)
    # Held for silence_s (0.5 s) after its last sample, then 0 N: the foot does not stay loaded.
    held = float(toe(np.array([last]))[0])
    assert held == pytest.approx(500.0)
    effective = lambda t: heel(t) + np.where(t <= last, toe(t), np.where(t <= last + 0.5, held, 0.0))
    assert_matches(events, "left", crossings(effective, t_end), 1.0 / fs, t_end)
    assert sum(e.foot == "left" and e.stamp_ns > 3 * NS_PER_S for e in events) >= 4


def test_sensor_silent_from_the_start_does_not_block_its_foot() -> None:
    fs, t_end = 500.0, 4.0
    streams, _ = insole_walk(fs, t_end)
    del streams[1]  # the left toe never speaks
    events, issues, _ = run(by_stamp(*streams))
    assert [i.key for i in issues] == ["silent:/insole/left/toe"]
    heel = heel_load(contacts("left"))
    assert_matches(events, "left", crossings(heel, t_end), 1.0 / fs, t_end)


def test_backwards_stamps_reset_without_event_across() -> None:
    fs = 500.0
    # First pass ends with the left foot loaded; the loop restarts with both feet unloaded.
    first, _ = insole_walk(fs, 2.0)
    second, loads = insole_walk(fs, 3.0)
    ev1, _, _ = run(by_stamp(*first))
    ev2, _, _ = run(by_stamp(*second))
    events, issues, _ = run(by_stamp(*first) + by_stamp(*second))
    assert [i.key for i in issues] == ["backwards"]
    assert "from 1.99" in issues[0].message and "to 0.000 s" in issues[0].message
    assert events == ev1 + ev2
    assert [e.kind for e in ev2 if e.foot == "left"][0] == "heel_contact"


def test_non_finite_load_is_reported_once_per_episode_and_ignored() -> None:
    streams, _ = insole_walk(500.0, 4.0)
    clean = by_stamp(*streams)
    reference, _, _ = run(clean)
    broken = list(clean)
    for k in (1, 2, 3):  # one episode: the sensor sends NaN three times in a row
        broken.insert(1000 + k, ("/insole/right/heel", broken[1000][1] + k, float("nan")))
    broken.insert(3000, ("/insole/right/heel", broken[2999][1] + 1, float("inf")))
    events, issues, _ = run(broken)
    assert [i.key for i in issues] == ["malformed:/insole/right/heel"] * 2
    assert events == reference


def test_duplicate_stamp_dropped_with_one_issue() -> None:
    streams, _ = insole_walk(500.0, 3.0)
    samples = by_stamp(*streams)
    reference, _, _ = run(samples)
    doubled = samples[:500] + [samples[499], samples[499]] + samples[500:]
    events, issues, _ = run(doubled)
    assert [i.key for i in issues] == [f"duplicate:{samples[499][0]}"]
    assert events == reference


def test_unknown_sensor_is_input_error() -> None:
    det = LoadEventDetector(INSOLES, BW)  # type: ignore[arg-type]
    with pytest.raises(InputError):
        det.add("/insole/left/middle", 0, 1.0)


@pytest.mark.parametrize("kwargs", [
    dict(foot_sensors={"middle": ["/a"]}),
    dict(foot_sensors={"left": ["/a"], "right": ["/a"]}),
    dict(foot_sensors={"left": []}),
    dict(body_weight_n=0.0),
    dict(body_weight_n=-700.0),
    dict(on_fraction=0.03, off_fraction=0.05),
    dict(min_contact_s=-0.1),
    dict(min_swing_s=-0.1),
    dict(silence_s=-1.0),
    dict(baseline_s=0.0),
])
def test_bad_configuration_is_config_error(kwargs: dict[str, object]) -> None:
    args: dict[str, object] = dict(foot_sensors=INSOLES, body_weight_n=BW)
    args.update(kwargs)
    with pytest.raises(ConfigError) as info:
        LoadEventDetector(**args)  # type: ignore[arg-type]
    assert "\n" not in str(info.value)
