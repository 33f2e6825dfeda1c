"""The com_estimator stage: segment frames -> filtered COM relative to each ankle.

Per frame the whole-body COM and both ankle joint centres (9 channels) go through a gap
filler (short gaps interpolated once closed, flagged) and the fixed-lag zero-phase FIR of
the study (10 Hz low-pass); velocities are derivatives of the filtered positions. Output
samples come ``lag`` after their frame, carrying that frame's capture stamp.
"""
from __future__ import annotations

from collections import deque
from typing import Deque

import numpy as np

from .config import Config
from .filtering import FixedLagFilter, GapFiller, LowpassDesign
from .records import JOINT_NAMES, NS_PER_S, ComSample, GaitEvent, QualityIssue, SegmentFrame
from .segments import segment_masses

_ANKLE_L = JOINT_NAMES.index("ankle_l")
_ANKLE_R = JOINT_NAMES.index("ankle_r")
#: Frames used to detect the marker rate from stamps when marker_rate_hz is 0.
_RATE_FRAMES = 6
_NAN3 = np.full(3, np.nan)


class ComEstimator:
    """Streaming COM estimator; ``add(frame)`` -> (ComSamples, QualityIssues)."""

    node = "com_estimator"

    def __init__(self, cfg: Config) -> None:
        self.cfg = cfg
        self.masses = segment_masses(cfg)
        self._total_mass = float(self.masses.sum())
        self.reset()

    # -- state -------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget everything (stamps went backwards, a restarted source, a bag loop)."""
        self._fs = self.cfg.marker_rate_hz or None
        self._startup: list[tuple[int, np.ndarray]] = []
        self._t0: int | None = None
        self._last_index = -1
        self._last_stamp: int | None = None
        self._filter: FixedLagFilter | None = None
        self._gaps: GapFiller | None = None
        self._meta: Deque[tuple[int, bool]] = deque()  # (stamp, interpolated) per filtered sample
        self._held: Deque[int] = deque()               # stamps of samples held by the gap filler
        self._valid_out = False
        self._reported_invalid = False
        if self._fs:
            self._start(self._fs)

    def _start(self, fs: float) -> None:
        self._fs = fs
        self.design = LowpassDesign(fs, self.cfg.cutoff_hz, self.cfg.lag_s)
        self._filter = FixedLagFilter(self.design, 9)
        self._gaps = GapFiller(int(np.floor(self.cfg.max_interpolate_s * fs + 1e-9)), 9)

    @property
    def lag_s(self) -> float:
        """Output lag (s) once the rate is known."""
        return self.design.output_lag_s if self._filter is not None else float("nan")

    # -- input -------------------------------------------------------------------------
    def channels(self, frame: SegmentFrame) -> np.ndarray:
        """The 9 filtered channels of a frame: body COM, left ankle, right ankle (m)."""
        com = self.masses @ frame.seg_com / self._total_mass
        return np.concatenate([com, frame.joints[_ANKLE_L], frame.joints[_ANKLE_R]])

    def add(self, frame: SegmentFrame) -> tuple[list[ComSample], list[QualityIssue]]:
        """Feed one segment frame (stamp order); returns the samples that became final."""
        issues: list[QualityIssue] = []
        if self._last_stamp is not None and frame.stamp_ns < self._last_stamp:
            issues.append(QualityIssue(frame.stamp_ns, self.node, "WARN",
                                       f"segment stamps went backwards ({self._last_stamp / NS_PER_S:.3f} s -> "
                                       f"{frame.stamp_ns / NS_PER_S:.3f} s): COM filter reset", key="backwards"))
            self.reset()
        if self._last_stamp is not None and frame.stamp_ns == self._last_stamp:
            return [], issues  # a duplicate frame carries no new information
        self._last_stamp = frame.stamp_ns
        x = self.channels(frame)
        if self._filter is None:
            self._startup.append((frame.stamp_ns, x))
            if len(self._startup) < _RATE_FRAMES:
                return [], issues
            stamps = np.array([s for s, _ in self._startup])
            dt = float(np.median(np.diff(stamps))) / NS_PER_S
            if dt <= 0:
                raise ValueError("cannot detect the marker rate: equal stamps")
            self._start(1.0 / dt)
            buffered, self._startup = self._startup, []
            out: list[ComSample] = []
            for stamp, xs in buffered:
                out += self._push(stamp, xs, issues)
            return out, issues
        return self._push(frame.stamp_ns, x, issues), issues

    def _push(self, stamp: int, x: np.ndarray, issues: list[QualityIssue]) -> list[ComSample]:
        assert self._fs is not None and self._gaps is not None
        if self._t0 is None:
            self._t0 = stamp
        dt_ns = NS_PER_S / self._fs
        index = int(round((stamp - self._t0) / dt_ns))
        out: list[ComSample] = []
        if index <= self._last_index:
            return out  # jitter onto an already-filled slot: keep the first
        for missing in range(self._last_index + 1, index):  # dropped frames -> gaps
            out += self._fill(self._t0 + int(round(missing * dt_ns)), np.full(9, np.nan), issues)
        self._last_index = index
        out += self._fill(stamp, x, issues)
        return out

    def _fill(self, stamp: int, x: np.ndarray, issues: list[QualityIssue]) -> list[ComSample]:
        assert self._gaps is not None
        self._held.append(stamp)
        out: list[ComSample] = []
        for value, interpolated in self._gaps.push(x):
            out += self._filt(self._held.popleft(), value, interpolated, issues)
        return out

    def _filt(self, stamp: int, x: np.ndarray, interpolated: bool,
              issues: list[QualityIssue]) -> list[ComSample]:
        assert self._filter is not None
        self._meta.append((stamp, interpolated))
        result = self._filter.push(x)
        if result is None:
            return []
        return [self._sample(*self._meta.popleft(), *result, issues)]

    def _sample(self, stamp: int, interpolated: bool, pos: np.ndarray, vel: np.ndarray,
                issues: list[QualityIssue]) -> ComSample:
        com, com_v = pos[0:3], vel[0:3]
        sample = ComSample(stamp, com, com_v, com - pos[3:6], com_v - vel[3:6],
                           com - pos[6:9], com_v - vel[6:9], interpolated)
        valid = sample.valid
        if self._valid_out and not valid and not self._reported_invalid:
            self._reported_invalid = True
            issues.append(QualityIssue(stamp, self.node, "WARN",
                                       f"COM invalid since {stamp / NS_PER_S:.3f} s: marker gap longer than "
                                       f"{self.cfg.max_interpolate_s:g} s or dropped frames", key="com_invalid"))
        if valid:
            self._reported_invalid = False
        self._valid_out = self._valid_out or valid
        return sample

    def flush(self) -> tuple[list[ComSample], list[QualityIssue]]:
        """End of input: release held and lagging samples (incomplete windows are NaN)."""
        issues: list[QualityIssue] = []
        out: list[ComSample] = []
        if self._filter is None and self._startup:
            stamps = np.array([s for s, _ in self._startup])
            if len(stamps) >= 2:
                self._start(NS_PER_S / float(np.median(np.diff(stamps))))
                for stamp, xs in self._startup:
                    out += self._push(stamp, xs, issues)
            self._startup = []
        if self._filter is None or self._gaps is None:
            return out, issues
        for value, interpolated in self._gaps.flush():
            out += self._filt(self._held.popleft(), value, interpolated, issues)
        tail: list[QualityIssue] = []  # the end of input is not a data-quality problem
        for pos, vel in self._filter.flush():
            out.append(self._sample(*self._meta.popleft(), pos, vel, tail))
        return out, issues


# ---------------------------------------------------------------------------------------
_AXES = {"+x": np.array([1.0, 0.0]), "-x": np.array([-1.0, 0.0]),
         "+y": np.array([0.0, 1.0]), "-y": np.array([0.0, -1.0])}


def axis_vector(axis: str) -> np.ndarray:
    """Unit horizontal vector (2,) of a progression axis name ('+x', '-x', '+y', '-y')."""
    return _AXES[axis]


def detect_axis(mean_velocity_xy: np.ndarray) -> str:
    """Progression axis from a mean horizontal velocity (m/s): its dominant lab axis and sign."""
    vx, vy = float(mean_velocity_xy[0]), float(mean_velocity_xy[1])
    if abs(vx) >= abs(vy):
        return "+x" if vx >= 0 else "-x"
    return "+y" if vy >= 0 else "-y"


class StanceTracker:
    """Display values for /ballistic/com and com.csv: the current stance foot (the foot
    of the most recent heel contact) and the COM along progression relative to its ankle.

    Progression comes from the parameter, or from a 1 s running mean of the horizontal
    velocity of COM minus stance ankle (works on treadmills, where the lab COM is still)."""

    #: Time constant (s) of the running velocity mean used for the display axis.
    AXIS_TIME_CONSTANT_S = 1.0

    def __init__(self, cfg: Config) -> None:
        self.fixed_axis = cfg.progression_axis
        self.reset()

    def reset(self) -> None:
        self._contacts: Deque[tuple[int, str]] = deque(maxlen=8)  # recent (heel contact ns, foot)
        self._vel = np.zeros(2)
        self._last: int | None = None

    def add_event(self, event: GaitEvent) -> None:
        """Heel contacts change the stance foot from their own time on."""
        if event.kind == "heel_contact":
            if self._contacts and event.stamp_ns < self._contacts[-1][0]:
                self._contacts.clear()  # events went backwards: a new run
            self._contacts.append((event.stamp_ns, event.foot))

    def stance_at(self, stamp_ns: int) -> str | None:
        """The foot of the latest heel contact at or before stamp_ns (None before any)."""
        for t, foot in reversed(self._contacts):
            if t <= stamp_ns:
                return foot
        return None

    def label(self, s: ComSample) -> tuple[str | None, float, float]:
        """(stance, com_x, com_xdot) for a sample; NaN where unknown."""
        stance = self.stance_at(s.stamp_ns)
        if stance is None or not s.valid:
            return stance, float("nan"), float("nan")
        rel, vel = (s.rel_left, s.rel_left_vel) if stance == "left" else (s.rel_right, s.rel_right_vel)
        if self._last is not None and s.stamp_ns > self._last:
            a = min(1.0, (s.stamp_ns - self._last) / NS_PER_S / self.AXIS_TIME_CONSTANT_S)
            self._vel = (1 - a) * self._vel + a * vel[:2]
        elif self._last is None or s.stamp_ns < self._last:
            self._vel = vel[:2].copy()
        self._last = s.stamp_ns
        e = axis_vector(self.fixed_axis or detect_axis(self._vel))
        return stance, float(rel[:2] @ e), float(vel[:2] @ e)
