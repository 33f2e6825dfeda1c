"""Markers -> the 7 sagittal segments, joint centres and the whole-body COM.

Segment COM = origin + com_fraction * (end - origin) (origin/end from the marker set,
fractions from the anthropometric table); whole-body COM = mass-weighted mean of the
segment COMs. Everything is linear in the markers for linear marker-set expressions, so
filtering the COM equals computing it from filtered markers.
"""
from __future__ import annotations

from typing import Mapping

import numpy as np

from .config import Config
from .errors import InputError
from .records import JOINT_NAMES, NS_PER_S, SEGMENT_NAMES, QualityIssue, SegmentFrame

#: Long-axis direction per segment: +1 origin->end, -1 end->origin, chosen so the axis
#: points up the body (HAT hip->shoulder, thigh knee->hip, shank ankle->knee) and
#: forward along the foot (heel->toe).
_AXIS_SIGN = {"hat": 1.0, "thigh_l": -1.0, "shank_l": -1.0, "foot_l": 1.0,
              "thigh_r": -1.0, "shank_r": -1.0, "foot_r": 1.0}


def clean_markers(xyz: np.ndarray) -> np.ndarray:
    """Copy of markers (..., N, 3) with missing ones as NaN: any NaN, or exactly (0,0,0)."""
    out = np.array(xyz, dtype=float)
    zero = np.all(out == 0.0, axis=-1)
    out[zero] = np.nan
    out[np.any(~np.isfinite(out), axis=-1)] = np.nan
    return out


def axis_to_quaternion(axis: np.ndarray) -> np.ndarray:
    """Shortest-arc rotation of the lab z axis onto unit vectors (..., 3) as (x, y, z, w).

    NaN axes give NaN quaternions; an axis along -z gives 180 deg about x."""
    a = np.asarray(axis, dtype=float)
    z = np.array([0.0, 0.0, 1.0])
    cross = np.cross(z, a)
    w = 1.0 + a[..., 2]
    q = np.concatenate([cross, w[..., None]], axis=-1)
    flip = w < 1e-9
    q[flip] = np.array([1.0, 0.0, 0.0, 0.0])
    norm = np.linalg.norm(q, axis=-1, keepdims=True)
    return q / norm


class SegmentModel:
    """The marker_ingest stage: marker frames -> SegmentFrame, with missing-marker reports."""

    node = "marker_ingest"

    def __init__(self, cfg: Config) -> None:
        self.cfg = cfg
        self.markers = cfg.markers
        self.masses = np.array(cfg.table.masses(cfg.body_mass_kg))
        self.com_fraction = np.array([cfg.table.com_fraction[s] for s in SEGMENT_NAMES])
        self.axis_sign = np.array([_AXIS_SIGN[s] for s in SEGMENT_NAMES])
        needed: set[str] = set()
        for seg in SEGMENT_NAMES:
            for end in self.markers.segments[seg]:
                needed |= self.markers.dependencies(end)
        for j in JOINT_NAMES:
            needed |= self.markers.dependencies(j)
        #: Markers the segments and joints depend on (others may be missing freely).
        self.needed = tuple(m for m in self.markers.markers if m in needed)
        self._needed_idx = np.array([self.markers.markers.index(m) for m in self.needed])
        self._missing_since: dict[str, int] = {}
        self._reported: set[str] = set()
        self._max_gap_ns = int(round(cfg.max_interpolate_s * NS_PER_S))
        self._last_stamp: int | None = None

    @property
    def n_markers(self) -> int:
        return len(self.markers.markers)

    def compute(self, xyz: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Vectorised over leading axes: markers (..., N, 3) -> seg_com (..., 7, 3),
        seg_axis (..., 7, 3) unit long axes, joints (..., 10, 3) in JOINT_NAMES order."""
        pts = self.markers.evaluate(clean_markers(xyz), self.cfg.subject_measurements)
        origin = np.stack([pts[self.markers.segments[s][0]] for s in SEGMENT_NAMES], axis=-2)
        end = np.stack([pts[self.markers.segments[s][1]] for s in SEGMENT_NAMES], axis=-2)
        vec = end - origin
        seg_com = origin + self.com_fraction[:, None] * vec
        length = np.linalg.norm(vec, axis=-1, keepdims=True)
        with np.errstate(invalid="ignore", divide="ignore"):
            seg_axis = self.axis_sign[:, None] * vec / length
        seg_axis[np.broadcast_to(length == 0, seg_axis.shape)] = np.nan
        joints = np.stack([pts[j] for j in JOINT_NAMES], axis=-2)
        return seg_com, seg_axis, joints

    def body_com(self, seg_com: np.ndarray) -> np.ndarray:
        """Whole-body COM (..., 3) from segment COMs (..., 7, 3): NaN if any segment is."""
        return np.einsum("s,...sk->...k", self.masses, seg_com) / self.masses.sum()

    def frame(self, stamp_ns: int, xyz: np.ndarray) -> tuple[SegmentFrame, list[QualityIssue]]:
        """One marker frame (N, 3) -> SegmentFrame, plus missing-marker issues (once per
        episode, when a needed marker has been missing longer than the gap limit)."""
        xyz = np.asarray(xyz, dtype=float)
        if xyz.shape != (self.n_markers, 3):
            raise InputError(f"marker frame has {xyz.shape[0] if xyz.ndim == 2 else xyz.shape} points, "
                             f"the marker set {self.markers.name} has {self.n_markers}")
        issues: list[QualityIssue] = []
        if self._last_stamp is not None and stamp_ns < self._last_stamp:
            issues.append(QualityIssue(stamp_ns, self.node, "WARN",
                                       f"marker stamps went backwards ({self._last_stamp / 1e9:.3f} s -> "
                                       f"{stamp_ns / 1e9:.3f} s): state reset", key="backwards"))
            self.reset()
        self._last_stamp = stamp_ns
        seg_com, seg_axis, joints = self.compute(xyz)
        clean = clean_markers(xyz[self._needed_idx])
        missing_now = [m for m, row in zip(self.needed, clean) if not np.all(np.isfinite(row))]
        for m in missing_now:
            since = self._missing_since.setdefault(m, stamp_ns)
            if m not in self._reported and stamp_ns - since > self._max_gap_ns:
                self._reported.add(m)
                issues.append(QualityIssue(
                    stamp_ns, self.node, "WARN",
                    f"marker {m} missing since {since / NS_PER_S:.3f} s (longer than the "
                    f"{self.cfg.max_interpolate_s:g} s gap limit): segments and COM invalid",
                    key=f"missing:{m}"))
        for m in list(self._missing_since):
            if m not in missing_now:
                del self._missing_since[m]
                self._reported.discard(m)
        return SegmentFrame(stamp_ns, seg_com, seg_axis, joints, tuple(missing_now)), issues

    def reset(self) -> None:
        """Forget episode state (a restarted source or a bag loop)."""
        self._missing_since.clear()
        self._reported.clear()
        self._last_stamp = None


def segment_masses(cfg: Config) -> np.ndarray:
    """Segment masses (kg) in SEGMENT_NAMES order."""
    return np.array(cfg.table.masses(cfg.body_mass_kg))


def points_of(cfg: Config, xyz: np.ndarray) -> Mapping[str, np.ndarray]:
    """All markers and derived points for markers (..., N, 3) (missing -> NaN)."""
    return cfg.markers.evaluate(clean_markers(xyz), cfg.subject_measurements)
