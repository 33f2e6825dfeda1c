"""Heel contacts and toe-offs from per-foot vertical load streams (streaming, deterministic).

Each foot has one or more load sensors (heel + forefoot insoles, a belt or a plate), each on its own
topic. Per sensor the unloaded offset is removed; a foot's load is the sum of its sensors; hysteresis
on fractions of body weight plus minimum contact/swing durations turn it into events whose times are
linearly interpolated at the threshold crossing (int ns).

Determinism: the sensors of a foot are merged by stamp behind a watermark (a foot is processed only
up to the oldest latest-stamp of its live sensors), so live nodes and the offline converter give the
same events whatever order the topics' samples arrive in (as long as no sensor goes silent).

Documented choices
- Zero-order hold: the foot load at a processed stamp t sums each sensor's most recent corrected value
  at or before t. A value older than silence_s at t contributes 0 N (a stopped sensor cannot keep a
  foot loaded); a sensor declared silent that never sent a sample contributes 0 N. Until every live
  sensor of the foot has sent its first sample the foot is not evaluated (its sum would be partial).
- Baseline (unloaded offset, plates sit at -15 to -30 N): per sensor, the median of its raw samples
  over the most recent baseline_s of confirmed swing of its foot (swing time, not wall time: stance
  phases do not age it), updated causally after each swing sample; 0 N before the first swing
  sample. When a foot starts unloaded its first samples set the baseline at once; when it starts
  loaded the first stance is read with a 0 N baseline (offsets assumed below the off threshold).
- Silence: a sensor whose latest stamp lags the newest stamp seen on any sensor by > silence_s is
  silent (one WARN per episode) and leaves its foot's watermark so the foot's other sensors keep
  working. When it catches up it rejoins; its samples at or before the foot's processed time are
  dropped (one WARN per episode).
- A sensor's stamps must increase: a repeated stamp is dropped (WARN once per episode); a stamp
  going backwards (bag loop, restarted source) resets the whole detector (WARN), so no event spans
  the discontinuity.
- flush() confirms nothing: pending candidates and samples held by the watermark are dropped (live
  nodes never see the end of a stream either, so live and offline agree), then the detector resets.
"""
from __future__ import annotations

import bisect
import math
from collections import deque
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Literal

from .errors import ConfigError, InputError
from .records import NS_PER_S, EventKind, Foot, GaitEvent, Level, QualityIssue

#: QualityIssue.node of this stage.
NODE = "gait_events"
_FEET: tuple[Foot, ...] = ("left", "right")

FootState = Literal["unknown", "unloaded", "loaded"]


def _seconds(stamp_ns: int) -> str:
    """Stamp as seconds with ms resolution, for messages."""
    return f"{stamp_ns / NS_PER_S:.3f}"


def _ns(seconds: float) -> int:
    return int(round(seconds * NS_PER_S))


class _SwingMedian:
    """Running median of raw samples within the most recent `window_ns` of swing time."""

    def __init__(self, window_ns: int) -> None:
        self.window_ns = window_ns
        self._entries: deque[tuple[int, float]] = deque()  # (swing clock ns, raw N), in order
        self._sorted: list[float] = []
        self.value = 0.0  # N; 0 until the first swing sample

    def add(self, clock_ns: int, raw: float) -> None:
        self._entries.append((clock_ns, raw))
        bisect.insort(self._sorted, raw)
        while self._entries and clock_ns - self._entries[0][0] >= self.window_ns:
            _, old = self._entries.popleft()
            del self._sorted[bisect.bisect_left(self._sorted, old)]
        n = len(self._sorted)
        mid = n // 2
        self.value = self._sorted[mid] if n % 2 else 0.5 * (self._sorted[mid - 1] + self._sorted[mid])


@dataclass
class _Sensor:
    name: str
    foot: Foot
    baseline: _SwingMedian
    last_ns: int | None = None          # newest accepted stamp (stamp order, silence)
    queue: deque[tuple[int, float]] = field(default_factory=deque)  # (stamp ns, raw N) to process
    held_ns: int | None = None          # stamp of the newest processed sample
    held_n: float = 0.0                 # its baseline-corrected value, N
    silent: bool = False


@dataclass
class _FootTrack:
    name: Foot
    sensors: list[_Sensor]
    processed_ns: int | None = None      # stamp of the newest processed sample group
    state: FootState = "unknown"
    candidate: tuple[EventKind, int] | None = None   # (kind, crossing time ns), unconfirmed
    prev: tuple[int, float] | None = None            # previous evaluated (stamp ns, load N)
    swing_clock_ns: int = 0              # confirmed swing time accumulated, ns

    @property
    def in_swing(self) -> bool:
        """Confirmed unloaded with no contact candidate: samples may update the baseline."""
        return self.state == "unloaded" and self.candidate is None


class LoadEventDetector:
    """Streaming heel-contact / toe-off detector on per-foot summed vertical loads.

    foot_sensors: sensor (topic) names of each foot; body_weight_n: N; on_fraction/off_fraction of
    body weight: loaded above on, unloaded below off (hysteresis); min_contact_s/min_swing_s: s a
    new state must last to be confirmed; silence_s: s of lag after which a sensor is silent;
    baseline_s: s of swing whose median is a sensor's unloaded offset. Output latency: the minimum
    duration plus one sample.
    """

    def __init__(self, foot_sensors: Mapping[Foot, Sequence[str]], body_weight_n: float,
                 on_fraction: float = 0.05, off_fraction: float = 0.03,
                 min_contact_s: float = 0.1, min_swing_s: float = 0.1,
                 silence_s: float = 0.5, baseline_s: float = 0.2) -> None:
        if not foot_sensors:
            raise ConfigError("load events need at least one foot with load sensors")
        owner: dict[str, Foot] = {}
        for foot, names in foot_sensors.items():
            if foot not in _FEET:
                raise ConfigError(f"unknown foot {foot!r} in load sensors: expected 'left' or 'right'")
            if isinstance(names, str) or not names:
                raise ConfigError(f"foot {foot!r} needs a non-empty list of load sensor names")
            for name in names:
                if not isinstance(name, str) or not name:
                    raise ConfigError(f"load sensor names must be non-empty strings, got {name!r}")
                if name in owner:
                    raise ConfigError(
                        f"load sensor {name!r} listed twice (feet {owner[name]!r} and {foot!r})")
                owner[name] = foot
        values = {"body_weight_n": body_weight_n, "on_fraction": on_fraction,
                  "off_fraction": off_fraction, "silence_s": silence_s, "baseline_s": baseline_s}
        for key, value in values.items():
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f"load events: {key} must be a finite number > 0, got {value}")
        for key, value in {"min_contact_s": min_contact_s, "min_swing_s": min_swing_s}.items():
            if not (math.isfinite(value) and value >= 0):
                raise ConfigError(f"load events: {key} must be a finite number >= 0 s, got {value}")
        if off_fraction > on_fraction:
            raise ConfigError(
                f"load events: off_fraction {off_fraction} must not exceed on_fraction {on_fraction}")
        self.foot_sensors = {foot: tuple(names) for foot, names in foot_sensors.items()}
        self.body_weight_n = float(body_weight_n)
        self.on_n = on_fraction * self.body_weight_n
        self.off_n = off_fraction * self.body_weight_n
        self.min_contact_ns = _ns(min_contact_s)
        self.min_swing_ns = _ns(min_swing_s)
        self.silence_ns = _ns(silence_s)
        self.baseline_ns = _ns(baseline_s)
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Forget everything: states, baselines, queues and issue episodes."""
        self._feet: dict[Foot, _FootTrack] = {}
        self._sensors: dict[str, _Sensor] = {}
        for foot, names in self.foot_sensors.items():
            sensors = [_Sensor(name, foot, _SwingMedian(self.baseline_ns)) for name in names]
            self._feet[foot] = _FootTrack(foot, sensors)
            self._sensors.update((s.name, s) for s in sensors)
        self._first_ns: int | None = None   # first accepted stamp of this episode
        self._newest_ns: int | None = None  # newest accepted stamp on any sensor
        self._open_issues: set[str] = set()

    def _issue(self, issues: list[QualityIssue], key: str, stamp_ns: int, message: str,
               level: Level = "WARN", **values: str) -> None:
        """Report `key` unless its episode is already open."""
        if key in self._open_issues:
            return
        self._open_issues.add(key)
        issues.append(QualityIssue(stamp_ns, NODE, level, message, key, dict(values)))

    def _close(self, key: str) -> None:
        self._open_issues.discard(key)

    # ------------------------------------------------------------------ input
    def add(self, sensor: str, stamp_ns: int, fz: float) -> tuple[list[GaitEvent], list[QualityIssue]]:
        """One load sample (sensor name, capture stamp ns, vertical force N): events and issues."""
        s = self._sensors.get(sensor)
        if s is None:
            raise InputError(
                f"unknown load sensor {sensor!r}: configured {', '.join(sorted(self._sensors))}")
        stamp = int(stamp_ns)
        value = float(fz)
        events: list[GaitEvent] = []
        issues: list[QualityIssue] = []
        if not math.isfinite(value):
            self._issue(issues, f"malformed:{sensor}", stamp,
                        f"non-finite load {value} on {sensor} since {_seconds(stamp)} s: samples ignored",
                        sensor=sensor)
            return events, issues
        self._close(f"malformed:{sensor}")
        if s.last_ns is not None and stamp < s.last_ns:
            previous = s.last_ns
            self.reset()
            issues.append(QualityIssue(
                stamp, NODE, "WARN",
                f"load stamps on {sensor} went backwards from {_seconds(previous)} s to "
                f"{_seconds(stamp)} s: event detection restarted", "backwards",
                {"sensor": sensor, "from": str(previous), "to": str(stamp)}))
            s = self._sensors[sensor]
        elif s.last_ns is not None and stamp == s.last_ns:
            self._issue(issues, f"duplicate:{sensor}", stamp,
                        f"repeated load stamp {_seconds(stamp)} s on {sensor}: sample dropped",
                        sensor=sensor)
            return events, issues
        self._close(f"duplicate:{sensor}")
        s.last_ns = stamp
        if self._first_ns is None:
            self._first_ns = stamp
        self._newest_ns = stamp if self._newest_ns is None else max(self._newest_ns, stamp)
        foot = self._feet[s.foot]
        if foot.processed_ns is not None and stamp <= foot.processed_ns:
            self._issue(issues, f"late:{sensor}", stamp,
                        f"late load samples on {sensor} (stamp {_seconds(stamp)} s, {s.foot} foot "
                        f"processed up to {_seconds(foot.processed_ns)} s) dropped", sensor=sensor)
        else:
            self._close(f"late:{sensor}")
            s.queue.append((stamp, value))
        self._update_silence(issues)
        for track in self._feet.values():
            self._advance(track, events)
        return events, issues

    def flush(self) -> tuple[list[GaitEvent], list[QualityIssue]]:
        """End of stream: confirms nothing new (pending candidates dropped), resets; ([], [])."""
        self.reset()
        return [], []

    # ------------------------------------------------------------------ silence / watermark
    def _update_silence(self, issues: list[QualityIssue]) -> None:
        assert self._newest_ns is not None and self._first_ns is not None
        for s in self._sensors.values():
            since = s.last_ns if s.last_ns is not None else self._first_ns
            silent = self._newest_ns - since > self.silence_ns
            if silent and not s.silent:
                s.silent = True
                what = "" if s.last_ns is not None else " (no sample yet)"
                self._issue(issues, f"silent:{s.name}", self._newest_ns,
                            f"load sensor {s.name} silent since {_seconds(since)} s{what}",
                            sensor=s.name, since=str(since))
            elif not silent and s.silent:
                s.silent = False
                self._close(f"silent:{s.name}")

    @staticmethod
    def _watermark(track: _FootTrack) -> int | None:
        """Newest stamp up to which the foot can be processed: min latest stamp of live sensors."""
        live = [s for s in track.sensors if not s.silent]
        if live:
            stamps = [s.last_ns for s in live]
            if any(t is None for t in stamps):
                return None  # a live sensor has not spoken yet
        else:  # every sensor silent: keep the foot's own stamp order among them
            stamps = [s.last_ns for s in track.sensors if s.last_ns is not None]
        known = [t for t in stamps if t is not None]
        return min(known) if known else None

    # ------------------------------------------------------------------ processing
    def _advance(self, track: _FootTrack, events: list[GaitEvent]) -> None:
        """Process the foot's queued samples up to its watermark, stamp groups in order."""
        mark = self._watermark(track)
        if mark is None:
            return
        while True:
            heads = [s.queue[0][0] for s in track.sensors if s.queue and s.queue[0][0] <= mark]
            if not heads:
                return
            stamp = min(heads)
            group: list[tuple[_Sensor, float]] = []
            for s in track.sensors:
                if s.queue and s.queue[0][0] == stamp:
                    _, raw = s.queue.popleft()
                    s.held_ns = stamp
                    s.held_n = raw - s.baseline.value
                    group.append((s, raw))
            was_swing = track.in_swing
            previous_ns = track.processed_ns
            track.processed_ns = stamp
            load = self._foot_load(track, stamp)
            if load is not None:
                self._evaluate(track, stamp, load, events)
            if was_swing and track.in_swing and previous_ns is not None:
                track.swing_clock_ns += stamp - previous_ns
            if track.in_swing:
                for s, raw in group:
                    s.baseline.add(track.swing_clock_ns, raw)

    def _foot_load(self, track: _FootTrack, stamp: int) -> float | None:
        """Sum of the foot's held corrected values at `stamp` (N); None while incomplete."""
        total = 0.0
        for s in track.sensors:
            if s.held_ns is None:
                if s.silent:
                    continue  # silent and never heard from: 0 N
                return None   # its first sample comes later: the sum would be partial
            if stamp - s.held_ns > self.silence_ns:
                continue      # stale value: 0 N
            total += s.held_n
        return total

    def _evaluate(self, track: _FootTrack, stamp: int, load: float, events: list[GaitEvent]) -> None:
        """Hysteresis + minimum durations on one evaluated foot load (N) at `stamp` (ns)."""
        prev = track.prev
        track.prev = (stamp, load)
        if track.state == "unknown":  # the initial state is decided without an event
            if load > self.on_n:
                track.state = "loaded"
            elif load < self.off_n:
                track.state = "unloaded"
            return
        if track.candidate is None:
            if track.state == "unloaded" and load > self.on_n:
                track.candidate = ("heel_contact", _crossing(prev, stamp, load, self.on_n))
            elif track.state == "loaded" and load < self.off_n:
                track.candidate = ("toe_off", _crossing(prev, stamp, load, self.off_n))
        if track.candidate is None:
            return
        kind, crossing_ns = track.candidate
        if kind == "heel_contact":
            if load < self.off_n:
                track.candidate = None  # a spike shorter than min_contact_s
            elif stamp - crossing_ns >= self.min_contact_ns:
                track.candidate = None
                track.state = "loaded"
                events.append(GaitEvent(crossing_ns, track.name, kind, "load"))
        else:
            if load > self.on_n:
                track.candidate = None  # a dip shorter than min_swing_s
            elif stamp - crossing_ns >= self.min_swing_ns:
                track.candidate = None
                track.state = "unloaded"
                events.append(GaitEvent(crossing_ns, track.name, kind, "load"))


def _crossing(prev: tuple[int, float] | None, stamp: int, load: float, threshold: float) -> int:
    """Time (int ns) where the load crosses `threshold`, linear between the straddling samples."""
    if prev is None:
        return stamp
    t0, l0 = prev
    if load == l0:
        return stamp
    frac = min(1.0, max(0.0, (threshold - l0) / (load - l0)))
    return t0 + int(round(frac * (stamp - t0)))


def detect_events_batch(foot_sensors: Mapping[Foot, Sequence[str]],
                        samples: Iterable[tuple[str, int, float]], body_weight_n: float,
                        **kwargs: float) -> list[GaitEvent]:
    """Drive a LoadEventDetector (same keywords) over (sensor, stamp_ns, fz) samples: its events."""
    detector = LoadEventDetector(foot_sensors, body_weight_n, **kwargs)
    events: list[GaitEvent] = []
    for sensor, stamp_ns, fz in samples:
        new, _ = detector.add(sensor, stamp_ns, fz)
        events.extend(new)
    detector.flush()
    return events
