"""Merging input streams by capture stamp before a stage that needs them interleaved in time.

Why: the gait-event stage judges a load sensor silent when it lags the newest input stamp by more than
``events.silence_s`` (core/gait_events.py, "Determinism"); offline it is fed in bag order, so only a real
gap makes a sensor silent. A live node takes its topics' messages in whatever order its executor serves
them: when it falls behind (a replay at 20x real time delivers 40 k load messages a second), one topic's
backlog can be worked through seconds of data time ahead of another's, and a sensor looks silent that was
not. A :class:`StampMerge` in front of the stage hands the samples on in stamp order across streams, so the
stage sees what bag order shows it, however the executor interleaves them.

Rule: the buffered sample with the lowest stamp is released once every other stream either has a sample
buffered (with a stamp at or above it) or is *quiet*: nothing arrived from it for ``patience_s`` of wall
time (a stopped sensor, a stream that never started). So the merge waits for data in flight, never for a
stream that has stopped: at most patience_s of wall time, after which the stage's own silence rule takes
over. And no sample waits longer than ``max_wait_s`` of wall time (default :data:`MAX_WAIT_S`): while one
has, the lowest samples are released. That bounds the buffer when streams deliver on clocks that
disagree (one sensor's clock stepped forward: its samples are ahead of every other stream's forever, and
the others never fall quiet); the stage then sees the jump and reports it. Per stream the order of arrival
is kept (a stamp going backwards, e.g. a bag loop, first releases everything buffered, then goes on: the
stage's reset handles it). Ties between streams go in the order of
``streams`` (the stage's output does not depend on it). Wall time is passed in by the caller (seconds, any
monotonic clock), so the merge is deterministic and testable.
"""
from __future__ import annotations

import heapq
import math
from collections import deque
from collections.abc import Sequence
from typing import Any

from .errors import ConfigError

__all__ = ['StampMerge']

Item = tuple[str, int, Any]   # (stream, capture stamp ns, payload)

#: Longest wall time (s) a sample waits in the merge (issue #11, clock jumps). A stream that delivers keeps
#: up within a fraction of a second in a fast replay (its backlog goes at the executor's speed, far above
#: the data rate) or falls quiet (after patience_s); only samples on a clock that stepped ahead of the
#: others wait longer. 10 s of 2 kHz samples is 20 000 buffered items, a few MB.
MAX_WAIT_S = 10.0


class StampMerge:
    """Release (stream, stamp, payload) items in stamp order across ``streams`` (see module docstring)."""

    def __init__(self, streams: Sequence[str], patience_s: float, max_wait_s: float = MAX_WAIT_S) -> None:
        if not (math.isfinite(patience_s) and patience_s >= 0):
            raise ConfigError(f'stream merge: patience must be a finite number of seconds >= 0, got {patience_s}')
        if not (math.isfinite(max_wait_s) and max_wait_s >= patience_s):
            raise ConfigError(f'stream merge: the longest wait must be a finite number of seconds >= the '
                              f'patience ({patience_s:g} s), got {max_wait_s}')
        if len(set(streams)) != len(streams) or not streams:
            raise ConfigError(f'stream merge: expected distinct stream names, got {list(streams)}')
        self.streams = list(streams)
        self.patience_s = float(patience_s)
        self.max_wait_s = float(max_wait_s)
        self._rank = {s: i for i, s in enumerate(self.streams)}
        self._queues: dict[str, deque[tuple[int, Any]]] = {s: deque() for s in self.streams}
        self._arrived: dict[str, deque[float]] = {s: deque() for s in self.streams}   # wall time per item
        self._last_arrival: dict[str, float | None] = {s: None for s in self.streams}
        self._last_stamp: dict[str, int | None] = {s: None for s in self.streams}
        self._start: float | None = None
        self._heads: list[tuple[int, int, str]] = []   # (stamp, rank, stream) of each non-empty queue's head
        self.buffered = 0

    def push(self, stream: str, stamp_ns: int, payload: Any, now_s: float) -> list[Item]:
        """One sample of ``stream`` arrived (wall time now_s); returns the items now released, in order."""
        queue = self._queues.get(stream)
        if queue is None:
            raise KeyError(f'stream merge: unknown stream {stream!r} (streams: {", ".join(self.streams)})')
        if self._start is None:
            self._start = now_s
        out: list[Item] = []
        stamp = int(stamp_ns)
        last = self._last_stamp[stream]
        self._last_arrival[stream] = now_s
        self._last_stamp[stream] = stamp
        if last is not None and stamp < last:
            out += self.drain()           # a loop or a restarted source: the order before it is kept
            out.append((stream, stamp, payload))
            return out
        if not queue:
            heapq.heappush(self._heads, (stamp, self._rank[stream], stream))
        queue.append((stamp, payload))
        self._arrived[stream].append(now_s)
        self.buffered += 1
        out += self._release(now_s)
        return out

    def poll(self, now_s: float) -> list[Item]:
        """Release what waits only for streams that have gone quiet by now (call it from a timer)."""
        if self._start is None:
            return []
        return self._release(now_s)

    def drain(self) -> list[Item]:
        """Everything buffered, in stamp order (end of input, or before a stamp going backwards)."""
        out: list[Item] = []
        while self._heads:
            out.append(self._pop())
        return out

    def _quiet(self, stream: str, now_s: float) -> bool:
        seen = self._last_arrival[stream]
        since = seen if seen is not None else self._start
        assert since is not None
        return now_s - since > self.patience_s

    def _overdue(self, now_s: float) -> bool:
        """Some buffered sample has waited longer than max_wait_s (each stream's oldest is its first)."""
        limit = now_s - self.max_wait_s
        return any(arrived and arrived[0] < limit for arrived in self._arrived.values())

    def _release(self, now_s: float) -> list[Item]:
        out: list[Item] = []
        queues = self._queues
        while self._heads:
            if len(self._heads) < len(self.streams):   # some stream has nothing buffered: quiet?
                if not all(queues[s] or self._quiet(s, now_s) for s in self.streams) and not self._overdue(now_s):
                    break
            out.append(self._pop())
        return out

    def _pop(self) -> Item:
        stamp, rank, stream = heapq.heappop(self._heads)
        queue = self._queues[stream]
        _, payload = queue.popleft()
        self._arrived[stream].popleft()
        self.buffered -= 1
        if queue:
            heapq.heappush(self._heads, (queue[0][0], rank, stream))
        return stream, stamp, payload
