"""The gait-event stage: load, kinematic and reference events combined per ``events.source``.

``GaitEventStage(cfg)`` is what the gait_events node and the offline Pipeline run::

    stage = GaitEventStage(cfg)
    events, issues = stage.add_load(topic, stamp_ns, fz)        # a foot-load sample (N)
    events, issues = stage.add_landmarks(stamp_ns, joints)      # (10, 3) JOINT_NAMES order (SegmentFrame.joints)
    events, issues = stage.add_reference(event)                 # an annotated GaitEvent (source 'reference')
    events, issues = stage.flush()                              # end of input

Every call returns the events that became final, **in stamp order across calls**, and data-quality issues.

Sources (``events.source``)
- ``load``: heel contacts / toe-offs from the foot loads (core/events.py LoadEventDetector, thresholds
  relative to body weight, baseline removal).
- ``kinematic``: from the landmarks (core/kinematic_events.py, Zeni et al. 2008).
- ``reference``: the annotated events passed through as they come (nothing detected is output).
- ``auto``: load events, plus the kinematic events of a foot whose loads do not cover the event time:
  a foot's loads cover t when one of its load topics has a sample within +/- ``COVER_S`` (0.05 s) of t
  (ballistic-import writes plate loads only around plate contacts, so overground trials get load events
  where the plates are and kinematic events elsewhere; insoles or belts cover every step).

Both detectors run whenever their inputs are fed (in every mode), so load and kinematic events of the
same contact are cross-checked: a kinematic event is paired with the load event of the same foot and
kind within ``PAIR_WINDOW_S`` (0.2 s); |dt| > ``events.kinematic_max_disagreement_s`` is a QualityIssue
(node 'gait_events', WARN) naming both times.

Determinism. Each detector depends only on its own stream. Their events are merged by stamp behind a
watermark: an event is released once every live source that may still output an earlier one has
passed it (load: newest stamp of each live load topic minus the load detector's confirmation delay
max(min_contact_s, min_swing_s); kinematic: the detector's watermark). A source is live once it has
spoken and while it lags the newest input stamp (any stream) by <= ``events.silence_s`` (the load
detector's own silence rule); silent sources do not hold the others back. Hence the output is the same
for any interleaving in which no stream runs more than silence_s ahead of another (live, and offline
in stamp order). An event that arrives behind the released watermark (a source resuming after a
silence with older data) is dropped with a WARN, never output out of order. ``flush()`` confirms
nothing, as the detectors (live nodes never see the end of a stream, so live and offline agree).
"""
from __future__ import annotations

import bisect
import heapq
import math
from collections import deque

import numpy as np

from .config import Config
from .events import LoadEventDetector
from .kinematic_events import KinematicEventDetector
from .records import NS_PER_S, Foot, GaitEvent, QualityIssue, format_time_ns

NODE = "gait_events"
#: A foot's loads cover t when one of its topics has a sample within this distance of t (s).
COVER_S = 0.05
#: A kinematic event is paired with the load event of the same foot and kind within this window (s).
PAIR_WINDOW_S = 0.2
_INF = 2 ** 62


def _ns(seconds: float) -> int:
    return int(round(seconds * NS_PER_S))


class _Coverage:
    """Stamp intervals over which a foot's load samples arrive (gaps > 2 COVER_S split them)."""

    def __init__(self, cover_ns: int) -> None:
        self.cover_ns = cover_ns
        self.starts: list[int] = []
        self.ends: list[int] = []

    def add(self, stamp: int) -> None:
        if self.ends and stamp <= self.ends[-1]:
            return  # another topic of the same foot, already covered (or a late sample)
        if self.ends and stamp - self.ends[-1] <= 2 * self.cover_ns:
            self.ends[-1] = stamp
        else:
            self.starts.append(stamp)
            self.ends.append(stamp)

    def covers(self, t: int) -> bool:
        i = bisect.bisect_right(self.starts, t + self.cover_ns) - 1
        return i >= 0 and self.ends[i] >= t - self.cover_ns

    def forget_before(self, t: int) -> None:
        while len(self.starts) > 1 and self.ends[0] < t:
            del self.starts[0]
            del self.ends[0]


class GaitEventStage:
    """Load + kinematic + reference gait events per ``events.source`` (see module docstring)."""

    node = NODE

    def __init__(self, cfg: Config, kinematic: KinematicEventDetector | None = None) -> None:
        ev = cfg.events
        self.cfg = cfg
        self.source = ev.source
        self.foot_topics: dict[Foot, list[str]] = {"left": list(cfg.topics["load_left"]),
                                                   "right": list(cfg.topics["load_right"])}
        self.load = LoadEventDetector(self.foot_topics, cfg.body_weight_n, on_fraction=ev.on_fraction,
                                      off_fraction=ev.off_fraction, min_contact_s=ev.min_contact_s,
                                      min_swing_s=ev.min_swing_s, silence_s=ev.silence_s,
                                      baseline_s=ev.baseline_s)
        self.kinematic = kinematic or KinematicEventDetector(progression_axis=cfg.progression_axis)
        self.tolerance_ns = _ns(ev.kinematic_max_disagreement_s)
        self.silence_ns = _ns(ev.silence_s)
        self.load_delay_ns = _ns(max(ev.min_contact_s, ev.min_swing_s)) + 1
        self.pair_ns = _ns(PAIR_WINDOW_S)
        self.topic_foot = {t: f for f, ts in self.foot_topics.items() for t in ts}
        self.reset()

    @property
    def lag_s(self) -> float:
        """Typical delay between an event's time and its release (s), kinematic source included."""
        return max(self.kinematic.lag_s, self.load_delay_ns / NS_PER_S)

    def reset(self) -> None:
        """Forget everything (both detectors, held events, coverage, pairings)."""
        self.load.reset()
        self.kinematic.reset()
        self._topic_last: dict[str, int] = {}
        self._landmark_last: int | None = None
        self._newest: int | None = None
        self._coverage = {f: _Coverage(_ns(COVER_S)) for f in ("left", "right")}
        self._held: list[tuple[int, int, int, GaitEvent]] = []  # (stamp, source rank, seq, event)
        self._seq = 0
        self._released_ns: int | None = None
        self._load_events: deque[GaitEvent] = deque()
        self._to_check: deque[GaitEvent] = deque()  # kinematic events awaiting their cross-check

    # ------------------------------------------------------------------ inputs
    def add_load(self, topic: str, stamp_ns: int, fz: float) -> tuple[list[GaitEvent], list[QualityIssue]]:
        """One foot-load sample (topic, capture stamp ns, vertical load N)."""
        stamp = int(stamp_ns)
        issues = self._check_backwards(self._topic_last.get(topic), stamp, f"load topic {topic}")
        new, more = self.load.add(topic, stamp, fz)
        events = list(new)
        issues += more
        if math.isfinite(float(fz)):
            last = self._topic_last.get(topic)
            if last is None or stamp > last:
                self._topic_last[topic] = stamp
            self._coverage[self.topic_foot[topic]].add(stamp)
        self._bump(stamp)
        for e in events:
            self._load_events.append(e)
            self._hold(e, 0, issues)
        return self._release(issues)

    def add_landmarks(self, stamp_ns: int, joints: np.ndarray) -> tuple[list[GaitEvent], list[QualityIssue]]:
        """One landmark frame (capture stamp ns, joints (10, 3) in records.JOINT_NAMES order)."""
        issues = self._check_backwards(self._landmark_last, int(stamp_ns), "landmarks")
        events, more = self.kinematic.add(stamp_ns, joints)
        issues += more
        self._landmark_last = int(stamp_ns)
        self._bump(int(stamp_ns))
        for e in events:
            self._to_check.append(e)
            self._hold(e, 1, issues)
        return self._release(issues)

    def add_reference(self, event: GaitEvent) -> tuple[list[GaitEvent], list[QualityIssue]]:
        """An annotated event: output as it comes with events.source = reference, else ignored."""
        if self.source == "reference":
            return [event], []
        return [], []

    def flush(self) -> tuple[list[GaitEvent], list[QualityIssue]]:
        """End of input: held and pending events are dropped (see module docstring); resets."""
        self.reset()
        return [], []

    def _check_backwards(self, last: int | None, stamp: int, what: str) -> list[QualityIssue]:
        """A stamp going backwards on any input (bag loop, restarted source) resets the whole stage."""
        if last is None or stamp >= last:
            return []
        self.reset()
        return [QualityIssue(stamp, NODE, "WARN",
                             f"{what} stamps went backwards from {format_time_ns(last)} s to "
                             f"{format_time_ns(stamp)} s: gait-event detection restarted", "backwards")]

    # ------------------------------------------------------------------ merge
    def _bump(self, stamp: int) -> None:
        self._newest = stamp if self._newest is None else max(self._newest, stamp)

    def _live(self, last: int | None) -> bool:
        return last is not None and self._newest is not None and self._newest - last <= self.silence_ns

    def _load_watermark(self) -> int:
        """No load event released later has a stamp <= this (live load topics only)."""
        marks = [self._topic_last[t] - self.load_delay_ns for t in self.topic_foot
                 if self._live(self._topic_last.get(t))]
        return min(marks) if marks else _INF

    def _kinematic_watermark(self) -> int:
        if not self._live(self._landmark_last):
            return _INF
        mark = self.kinematic.watermark_ns
        return mark if mark is not None else -_INF

    def _output_watermark(self) -> int:
        if self.source == "reference":
            return _INF
        marks = []
        if self.source in ("load", "auto"):
            marks.append(self._load_watermark())
        if self.source in ("kinematic", "auto"):
            marks.append(self._kinematic_watermark())
        return min(marks)

    def _covered(self, e: GaitEvent) -> bool:
        return self._coverage[e.foot].covers(e.stamp_ns)

    def _wanted(self, e: GaitEvent) -> bool:
        if self.source == "load":
            return e.source == "load"
        if self.source == "kinematic":
            return e.source == "kinematic"
        if self.source == "auto":
            return e.source == "load" or not self._covered(e)
        return False

    def _hold(self, e: GaitEvent, rank: int, issues: list[QualityIssue]) -> None:
        if self.source == "reference":
            return
        if self._released_ns is not None and e.stamp_ns < self._released_ns and self._wanted(e):
            issues.append(QualityIssue(e.stamp_ns, NODE, "WARN",
                                       f"{e.source} {e.kind} of the {e.foot} foot at {format_time_ns(e.stamp_ns)} s "
                                       f"arrived after later events were output (a source resumed after a "
                                       f"silence): dropped", key=""))
            return
        heapq.heappush(self._held, (e.stamp_ns, rank, self._seq, e))
        self._seq += 1

    def _release(self, issues: list[QualityIssue]) -> tuple[list[GaitEvent], list[QualityIssue]]:
        mark = self._output_watermark()
        out: list[GaitEvent] = []
        while self._held and self._held[0][0] <= mark:
            e = heapq.heappop(self._held)[3]
            if self._wanted(e):
                out.append(e)
                self._released_ns = e.stamp_ns
        self._cross_check(issues)
        return out, issues

    def _cross_check(self, issues: list[QualityIssue]) -> None:
        """Pair kinematic events with load events once the load stream has passed them."""
        mark = self._load_watermark()
        while self._to_check and (mark == _INF or self._to_check[0].stamp_ns + self.pair_ns <= mark):
            k = self._to_check.popleft()
            best: GaitEvent | None = None
            for e in self._load_events:
                if e.foot == k.foot and e.kind == k.kind and abs(e.stamp_ns - k.stamp_ns) <= self.pair_ns:
                    if best is None or abs(e.stamp_ns - k.stamp_ns) < abs(best.stamp_ns - k.stamp_ns):
                        best = e
            if best is not None and abs(best.stamp_ns - k.stamp_ns) > self.tolerance_ns:
                dt_ms = (k.stamp_ns - best.stamp_ns) / 1e6
                issues.append(QualityIssue(
                    max(k.stamp_ns, best.stamp_ns), NODE, "WARN",
                    f"load and kinematic {k.kind} of the {k.foot} foot disagree by {abs(dt_ms):.0f} ms "
                    f"(load {format_time_ns(best.stamp_ns)} s, kinematic {format_time_ns(k.stamp_ns)} s; "
                    f"limit {self.tolerance_ns / 1e6:.0f} ms)", key="",
                    values={"foot": k.foot, "kind": k.kind, "load_time": format_time_ns(best.stamp_ns),
                            "kinematic_time": format_time_ns(k.stamp_ns), "difference_s": f"{dt_ms / 1000:.3f}"}))
        horizon = (self._to_check[0].stamp_ns if self._to_check else (self._newest or 0)) - 2 * self.pair_ns
        while self._load_events and self._load_events[0].stamp_ns < horizon:
            self._load_events.popleft()
        for cov in self._coverage.values():
            cov.forget_before(min(horizon, self._released_ns or horizon) - _ns(10.0))
