"""Marker noise estimated from the data itself: the robust SD of third differences.

For white noise of SD s, the third difference x[k] - 3x[k-1] + 3x[k-2] - x[k-3] has variance
(1 + 9 + 9 + 1) s^2 = 20 s^2, while a smooth movement contributes only its jerk times dt^3 (walking: a COM
jerk of about 20 m/s^3 gives 0.02 mm at 100 Hz, far below marker noise). The SD is taken robustly as
1.4826 x the median absolute third difference (the normal-consistent MAD), so a marker glitch does not
inflate it. The estimate is updated every :data:`UPDATE_EVERY` values over the last :data:`WINDOW`.
"""
from __future__ import annotations

import math

import numpy as np

#: Variance of a third difference of unit white noise: 1 + 9 + 9 + 1.
D3_VARIANCE = 20.0
#: Normal-consistent factor from the median absolute value to the SD (1 / Phi^-1(3/4)).
MAD_TO_SD = 1.4826
#: Third differences (per channel group, both horizontal axes pooled) the estimate is taken over.
WINDOW = 2048
#: Recompute the estimate every this many new values (and at 32, 64 before the first full update).
UPDATE_EVERY = 128
MIN_VALUES = 32


class NoiseEstimator:
    """Streaming noise SDs of ``groups`` channel groups, each pushed as its horizontal (x, y) values."""

    def __init__(self, groups: int) -> None:
        self.groups = groups
        self._history: list[np.ndarray] = []     # the last three valid rows, oldest first
        self._buf = np.zeros((groups, WINDOW))
        self._count = 0                           # values written (per group)
        self._next_update = MIN_VALUES
        self.sd = np.full(groups, np.nan)         # raw (unfiltered) SD per axis, m

    def push(self, row: np.ndarray) -> None:
        """One frame: ``row`` (groups * 2,) horizontal values; a non-finite row breaks the chain."""
        if not np.all(np.isfinite(row)):
            self._history.clear()
            return
        hist = self._history
        if len(hist) == 3:
            d3 = np.abs(row - 3.0 * hist[2] + 3.0 * hist[1] - hist[0]).reshape(self.groups, 2)
            i = self._count % WINDOW
            self._buf[:, i:i + 2] = d3 if i + 2 <= WINDOW else d3[:, :WINDOW - i]
            self._count += 2
            if self._count >= self._next_update:
                n = min(self._count, WINDOW)
                self.sd = MAD_TO_SD * np.median(self._buf[:, :n], axis=1) / math.sqrt(D3_VARIANCE)
                self._next_update = (self._next_update * 2 if self._next_update < UPDATE_EVERY
                                     else self._next_update + UPDATE_EVERY)
            hist.pop(0)
        hist.append(row.copy())
