"""ballistic-import: a lab recording (C3D, or TRC + MOT) -> a rosbag2 bag following the input contract.

    ballistic-import FILE -o BAG [--marker-set NAME] [--storage mcap|sqlite3] [--mass KG] [--height M]
                     [--grf MOT] [--force] [--allow-truncated]

Writes BAG (a rosbag2 directory) and BAG.yaml (a ROS 2 params file for ballistic-convert / the nodes):

- ``/mocap/markers`` (sensor_msgs/PointCloud2, frame ``mocap``): one cloud per frame, the marker set's
  markers in its order, metres, lab frame z up; stamp = the frame's time in the recording
  ((first_frame + i) / rate for C3D; first time + i / DataRate for TRC, whose Time column is rounded).
  Gaps stay NaN (never filled); a marker of the set the file lacks is NaN throughout (warning), unless
  the segments need it (error).
- ``/gait/load/left`` and ``/gait/load/right`` (geometry_msgs/WrenchStamped, frame ``mocap``):
  ``wrench.force.z`` = the vertical load of that foot in N, >= 0 when loaded, at the plate rate.
  C3D force plates (FORCE_PLATFORM): TYPE 2 = six channels Fx, Fy, Fz, Mx, My, Mz in the plate frame;
  TYPE 4 = six channels times CAL_MATRIX (6x6, as ezc3d reads it) giving the same wrench; analog
  values as ezc3d returns them (ANALOG:SCALE, GEN_SCALE, OFFSET applied); moments in N.mm are converted
  by ANALOG:UNITS. Plate axes in the lab from CORNERS (numbered +x+y, -x+y, -x-y, +x-y in plate
  coordinates): x = (c1 + c4) - (c2 + c3), y = (c1 + c2) - (c3 + c4), z = x X y (normalised; z points
  down for the usual plate, which is why Fz is negative for a loaded plate in these files). The force
  rotated to the lab is the ground reaction on the subject; its z component is the vertical load. A
  plate whose largest vertical value is negative (channels carrying the action on the plate instead of
  the reaction) is negated as a whole. Centre of pressure on the surface (ORIGIN (a, b, c) = surface
  centre -> sensor origin in plate axes, surface at plate z = -c): px = (-c Fx - My) / Fz,
  py = (Mx - c Fy) / Fz, as ezc3d computes it.
  Contacts: runs of vertical load > 20 N lasting >= 0.1 s (runs < 30 ms apart merged). Each contact is
  assigned to the foot standing on it: per marker frame, the foot whose heel->toe segment is nearest to
  the centre of pressure (horizontal), majority over the contact. A foot on two plates at once gets
  their sum. Loads are written only where they are the whole load of that foot: from 0.2 s before to
  0.2 s after each contact (elsewhere the foot may stand on the floor beside the plates). A contact is
  not written (warning with the reason) when the other foot is on the same plate during it, or the
  foot is partly off the plates: the heel marker at contact more than 25 mm outside them (it sits on
  the back of the shoe, behind the contact area), or the toe tip at lift-off (5 cm beyond the toe
  marker along the heel->toe direction: the PiG TOE marker is on the 2nd metatarsal head) outside.
  TRC + MOT (OpenSim): the per-foot vertical force columns (``ground_force_vy`` = right and
  ``1_ground_force_vy`` = left, OpenSim's example convention; ``r_``/``l_`` or ``right``/``left``
  prefixes are recognised too), written whole (a treadmill-like trial: every step on a force plate).
- ``/reference/gait_events`` (diagnostic_msgs/DiagnosticArray, see wire.encode_event): the C3D EVENT
  group's Foot Strike -> heel_contact and Foot Off -> toe_off, foot from EVENT:CONTEXTS (Left/Right);
  TIMES as (minutes, seconds) pairs (a (2, N) array, or N interleaved pairs as in btkdata's Full file),
  float32 rounded to the microsecond; events outside [first frame, last frame] time are ignored.
- BAG.yaml: subject_id, body_mass_kg, height_m (C3D PROCESSING Bodymass / Height in mm; or --mass /
  --height, which win), marker_set, topics.load_left/right, events.source (``auto`` when plates cover
  only some steps, ``kinematic`` without force data, ``load`` for continuous per-foot GRF) and
  subject_measurements.* in m (LLegLength/RLegLength, InterAsisDistance, L/RAsisTrocanterDistance,
  L/RKneeWidth, L/RAnkleWidth, MarkerDiameter; absent ones are left to the regressions' defaults,
  core/regressions.py).

Axes: C3D points are taken as z up unless POINT:Y_SCREEN says +Y (then rotated like a TRC); TRC files
are Y up (OpenSim) unless ``--trc-up z``. Y-up data are rotated to z up by (x, y, z) = (X, -Z, Y), a
+90 deg rotation about X (right-handed, forward axis kept). Errors are one line on stderr with exit
status 2 and leave nothing behind (the bag is written to a temporary directory and renamed).

Damaged files (a wrong number is worse than none; every warning is also a ``# warning:`` comment at
the top of BAG.yaml):

- Truncated: a C3D holding fewer complete frames than it declares (POINT:FRAMES, or POINT:LONG_FRAMES /
  TRIAL:ACTUAL_*_FIELD at the 16-bit limit, else the header range; read from the file's bytes, since
  ezc3d rewrites them to what it read), a TRC with fewer complete rows than NumFrames, or a MOT with
  fewer than nRows/datarows (a last row short of fields is not complete, nor one without its line break
  in a file short of rows): refused, ``truncated: N of M frames``. ``--allow-truncated`` imports the N
  complete frames, warned.
- Corrupt C3D samples: a marker coordinate infinite or beyond MAX_COORD_M sends every marker of its
  frame as missing (the neighbouring bytes may decode to plausible numbers); a plate sample not finite
  or beyond MAX_FORCE_N / MAX_MOMENT_NM is NaN, and a contact within the write margin of one (with the
  same foot's contacts on other plates meanwhile) is not written. Warned with the counts.
- Damaged TRC rows (fewer fields than 2 + 3 x NumMarkers, a field count unlike the other rows, a
  non-number, no Frame#/Time, an implausible coordinate): every marker of that frame missing, warned
  with the line numbers. Rows lost, repeated or out of order (Frame# out of step) are refused: every
  later frame would be stamped one frame off. Damaged MOT rows are refused with their line (the loads
  are written whole, with no room for a hole).
"""
from __future__ import annotations

import argparse
import math
import os
import re
import shutil
import struct
import sys
import tempfile
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np
import yaml  # type: ignore[import-untyped]

from . import bagio, wire
from .core import regressions  # noqa: F401  (registers the marker-set regressions)
from .core.config import config_dir, load_config
from .core.errors import BallisticError, ConfigError
from .core.records import NS_PER_S, Foot, GaitEvent
from .core.segments import SegmentModel

PROG = "ballistic-import"
MARKERS_TOPIC = "/mocap/markers"
LOAD_TOPICS: dict[Foot, str] = {"left": "/gait/load/left", "right": "/gait/load/right"}
REFERENCE_TOPIC = "/reference/gait_events"
#: Marker sets tried, in order, when --marker-set is not given.
AUTO_MARKER_SETS = ("plug_in_gait", "plug_in_gait_lower", "opensim_gait2354")
CONTACT_N = 20.0          # plate contact threshold (N)
MIN_CONTACT_S = 0.1       # shorter loaded runs are spikes
MERGE_GAP_S = 0.03        # loaded runs closer than this are one contact
WINDOW_MARGIN_S = 0.2     # loads written from this long before to this long after a contact
OUTSIDE_TOL_M = 0.025     # heel marker allowed this far outside the plates (it sits behind the shoe)
TOE_TIP_AHEAD_M = 0.05    # the toes reach this far beyond the toe marker (PiG TOE: 2nd metatarsal head)
SHARED_FRACTION = 0.2     # other foot nearest the COP in more than this share of frames: shared plate
# Plausibility bounds: a value beyond them is not a measurement but a corrupt file (random bytes
# decode to floats up to 3.4e38).
MAX_COORD_M = 50.0        # |marker coordinate|: far beyond any optical capture volume (a few to tens of m)
MAX_FORCE_N = 20_000.0    # |plate force|: 20 body weights of a 100 kg subject (a jump landing peaks near 10)
MAX_MOMENT_NM = MAX_FORCE_N * 1.0   # |plate moment|: that force 1 m from the sensor, beyond any plate's edge
SUBJECT_MASS_KG = (1.0, 500.0)   # accepted body mass: a newborn to beyond the heaviest people recorded
SUBJECT_HEIGHT_M = (0.5, 2.5)    # accepted height: a newborn to beyond the tallest people recorded
# C3D layout (c3d.org, "The C3D file format"): 512-byte blocks; byte 2 of the header is 0x50; byte 4 of
# the parameter section names the processor (number format) that wrote the file.
C3D_BLOCK = 512
C3D_KEY = 0x50
PROC_INTEL, PROC_DEC, PROC_MIPS = 84, 85, 86
UINT16_FULL = 65535       # a 16-bit frame count at its limit: the real count is in a long-count parameter


class ImportFailed(BallisticError):
    """The file cannot be imported (one-line reason)."""


# ------------------------------------------------------------------------------------------ data model
@dataclass
class Plate:
    """One force plate in the lab frame (m, N), sampled at ``rate_hz`` from ``t0_ns``."""
    index: int                 # 0-based
    kind: int                  # FORCE_PLATFORM:TYPE
    rate_hz: float
    t0_ns: int
    force: np.ndarray          # (S, 3) ground reaction on the subject, lab frame, N
    cop: np.ndarray            # (S, 3) centre of pressure, lab frame, m (NaN when unloaded)
    corners: np.ndarray        # (4, 3) lab frame, m
    flipped: bool = False
    implausible: np.ndarray | None = None   # (S,) bool: samples of a corrupt file (force set NaN)

    @property
    def load(self) -> np.ndarray:
        return self.force[:, 2]

    def stamps(self) -> np.ndarray:
        return self.t0_ns + np.round(np.arange(len(self.force)) * (NS_PER_S / self.rate_hz)).astype(np.int64)


@dataclass
class Contact:
    """A plate contact: on/off times, the foot standing on it, and whether it is clean."""
    plate: int
    on_ns: int
    off_ns: int
    foot: Foot | None
    reason: str = ""           # '' when clean, else why not
    usable: bool = True        # its loads are written (the foot's whole load is measured)
    cut: bool = False          # touches the start or end of the plate data

    @property
    def clean(self) -> bool:
        return not self.reason


@dataclass
class Trial:
    """A recording read into memory (SI units, lab frame z up)."""
    source: Path
    labels: list[str]
    rate_hz: float
    t0_ns: int
    markers: np.ndarray                           # (T, M, 3) m, NaN = missing
    plates: list[Plate] = field(default_factory=list)
    foot_loads: dict[Foot, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)  # (stamps, N)
    events: list[GaitEvent] = field(default_factory=list)
    events_ignored: int = 0
    subject_id: str = "subject"
    mass_kg: float | None = None
    height_m: float | None = None
    measurements: dict[str, float] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    implausible: np.ndarray | None = None         # (T, M) bool: samples that cannot be marker positions
    damaged_rows: list[tuple[int, str]] = field(default_factory=list)   # TRC: (line, what is wrong)
    truncated: tuple[int, int] | None = None      # (complete frames imported, frames declared)

    @property
    def stamps(self) -> np.ndarray:
        n = self.markers.shape[0]
        return self.t0_ns + np.round(np.arange(n) * (NS_PER_S / self.rate_hz)).astype(np.int64)

    @property
    def end_ns(self) -> int:
        return int(self.stamps[-1]) if len(self.markers) else self.t0_ns

    def marker(self, name: str) -> np.ndarray:
        return self.markers[:, self.labels.index(name)]


def y_up_to_z_up(xyz: np.ndarray) -> np.ndarray:
    """(X, Y, Z) with Y up -> (X, -Z, Y) with z up (+90 deg about X; right-handed, X kept)."""
    a = np.asarray(xyz, dtype=float)
    return np.stack([a[..., 0], -a[..., 2], a[..., 1]], axis=-1)


_LENGTH_UNITS = {"mm": 1e-3, "cm": 1e-2, "dm": 1e-1, "m": 1.0, "in": 0.0254, "inch": 0.0254}


def _length_scale(unit: str, what: str) -> float:
    u = unit.strip().lower()
    if u not in _LENGTH_UNITS:
        raise ImportFailed(f"{what}: unknown length unit {unit!r} (expected mm, cm or m)")
    return _LENGTH_UNITS[u]


def _seconds_ns(seconds: float) -> int:
    return int(round(seconds * NS_PER_S))


# ------------------------------------------------------------------------------------------ integrity
def check_truncation(source: Path, complete: int, declared: int, allow: bool,
                     unit: str = "frames") -> tuple[int, int] | None:
    """None when ``complete`` covers ``declared``; else (complete, declared) if ``allow``, else refuse.

    A cut file is refused by default: its last steps are missing and a gait user would rather fetch an
    intact copy; --allow-truncated imports the complete frames (never a partial one)."""
    if complete >= declared:
        return None
    text = f"{source.name}: truncated: {complete} of {declared} {unit}"
    if complete <= 0:
        raise ImportFailed(f"{text}; nothing to import")
    if not allow:
        raise ImportFailed(f"{text} (pass --allow-truncated to import the {complete} complete {unit})")
    return complete, declared


def implausible_coordinates(xyz: np.ndarray) -> np.ndarray:
    """(T, M) mask of samples of ``xyz`` (T, M, 3) m that cannot be marker positions: infinite, or beyond
    MAX_COORD_M on an axis. NaN is a missing marker, not corruption (ezc3d writes gaps as NaN with a
    valid residual)."""
    with np.errstate(invalid="ignore"):
        return np.asarray(((np.abs(xyz) > MAX_COORD_M) | np.isinf(xyz)).any(axis=-1))


def implausible_wrench(wrench: np.ndarray) -> np.ndarray:
    """(S,) mask of plate samples (S, 6) [N, N.m] that cannot be measurements: not finite, or beyond
    MAX_FORCE_N / MAX_MOMENT_NM."""
    with np.errstate(invalid="ignore"):
        over = (np.abs(wrench[:, :3]) > MAX_FORCE_N).any(axis=1) | (np.abs(wrench[:, 3:6]) > MAX_MOMENT_NM).any(axis=1)
    return np.asarray(over | ~np.isfinite(wrench).all(axis=1))


def blank_implausible_frames(trial: Trial, names: Sequence[str]) -> np.ndarray:
    """Set every marker of a frame holding an implausible sample of ``names`` (or a damaged TRC row) to
    missing; returns those frame indices. The whole frame, not only the sample: corrupt bytes run on
    into neighbouring values that can decode to plausible numbers."""
    if trial.implausible is None:
        return np.zeros(0, dtype=int)
    cols = [i for i, n in enumerate(trial.labels) if n in set(names)]
    frames = np.flatnonzero(trial.implausible[:, cols].any(axis=1)) if cols else np.zeros(0, dtype=int)
    trial.markers[frames] = np.nan
    return frames


def implausible_frames_warning(trial: Trial, frames: np.ndarray) -> str:
    """The warning for the frames ``blank_implausible_frames`` set missing (TRC: the damaged lines)."""
    total = trial.markers.shape[0]
    if trial.damaged_rows:
        shown = "; ".join(f"line {line}: {why}" for line, why in trial.damaged_rows[:3])
        more = f"; {len(trial.damaged_rows) - 3} more" if len(trial.damaged_rows) > 3 else ""
        return (f"{len(frames)} of {total} TRC data rows damaged ({shown}{more}): all their markers are "
                "sent as missing")
    return (f"{len(frames)} of {total} marker frames hold implausible coordinates (not finite, or beyond "
            f"{MAX_COORD_M:g} m: a corrupt file, or wrong POINT:UNITS?): all their markers are sent as missing")


def reject_contacts_near_implausible(plates: Sequence[Plate], contacts: Sequence[Contact]) -> None:
    """A contact with an implausible sample of its plate within its written window (WINDOW_MARGIN_S
    around it, plus two samples for the interpolation) is not used, nor the same foot's contacts on
    other plates at the same time (without it their sum is not the foot's whole load)."""
    by_index = {p.index: p for p in plates}
    tainted: list[Contact] = []
    for c in contacts:
        plate = by_index[c.plate]
        if plate.implausible is None or not plate.implausible.any():
            continue
        pad = _seconds_ns(WINDOW_MARGIN_S + 2.0 / plate.rate_hz)
        stamps = plate.stamps()
        n = int(np.count_nonzero(plate.implausible & (stamps >= c.on_ns - pad) & (stamps <= c.off_ns + pad)))
        if n:
            c.usable = False
            c.reason = "; ".join(filter(None, [c.reason, f"{n} implausible force samples (corrupt file)"]))
            tainted.append(c)
    for c in contacts:
        partner = next((o for o in tainted if c.usable and o.foot == c.foot and o.plate != c.plate
                        and o.on_ns <= c.off_ns and o.off_ns >= c.on_ns), None)
        if partner is not None:
            c.usable = False
            c.reason = "; ".join(filter(None, [c.reason, f"{c.foot} foot also on plate {partner.plate + 1}, "
                                                          "whose samples are implausible"]))


# ------------------------------------------------------------------------------------------ C3D layout
@dataclass(frozen=True)
class C3dLayout:
    """What a C3D file's own bytes declare: ezc3d rewrites POINT:FRAMES and the header frame range to the
    frames it managed to read, so the declared count and the room the data have must come from here."""
    declared_frames: int
    data_offset: int           # byte where the frames start
    frame_bytes: int           # bytes per frame (points and analog samples)
    file_bytes: int

    @property
    def complete_frames(self) -> int:
        """Frames whose every byte is in the file."""
        if self.frame_bytes <= 0:
            return self.declared_frames
        return max(0, (self.file_bytes - self.data_offset) // self.frame_bytes)


def _c3d_float(raw: bytes, proc: int) -> float:
    """A 4-byte C3D float: IEEE little-endian (Intel), big-endian (MIPS), or DEC (16-bit halves swapped
    and an exponent bias 2 higher than IEEE, hence / 4)."""
    if proc == PROC_MIPS:
        return float(struct.unpack(">f", raw)[0])
    if proc == PROC_DEC:
        return float(struct.unpack("<f", raw[2:4] + raw[0:2])[0]) / 4.0
    return float(struct.unpack("<f", raw)[0])


def c3d_raw_parameters(data: bytes, start: int, proc: int) -> dict[tuple[str, str], list[float]]:
    """The numeric parameters of the parameter section at byte ``start``: (GROUP, NAME) -> values
    (16-bit integers unsigned). Stops quietly at the first record that does not fit the file."""
    end = ">" if proc == PROC_MIPS else "<"
    limit = min(len(data), start + max(1, data[start + 2]) * C3D_BLOCK) if start + 3 < len(data) else 0
    groups: dict[int, str] = {}
    found: list[tuple[int, str, list[float]]] = []
    pos = start + 4
    while pos + 2 <= limit:
        size, gid = struct.unpack_from("bb", data, pos)
        if size == 0:
            break
        name = data[pos + 2:pos + 2 + abs(size)].decode("ascii", "replace").strip().upper()
        link = pos + 2 + abs(size)
        if link + 2 > limit:
            break
        (step,) = struct.unpack_from(end + "H", data, link)
        if gid < 0:
            groups[-gid] = name
        elif link + 4 <= limit:
            kind, ndim = struct.unpack_from("bB", data, link + 2)
            dims = data[link + 4:link + 4 + ndim]
            count = int(np.prod(list(dims))) if ndim else 1
            at = link + 4 + ndim
            width = abs(kind)
            if kind in (1, 2, 4) and at + count * width <= limit:
                raw = [data[at + k * width:at + (k + 1) * width] for k in range(count)]
                if kind == 1:
                    values = [float(b[0]) for b in raw]
                elif kind == 2:
                    values = [float(struct.unpack(end + "H", b)[0]) for b in raw]
                else:
                    values = [_c3d_float(b, proc) for b in raw]
                found.append((gid, name, values))
        if step == 0:
            break
        pos = link + step
    return {(groups.get(g, ""), n): v for g, n, v in found}


def _declared_frames(params: Mapping[tuple[str, str], list[float]], first: int, last: int) -> int:
    """POINT:FRAMES (c3d.org: the count to trust); at the 16-bit limit, POINT:LONG_FRAMES or
    TRIAL:ACTUAL_START/END_FIELD (two 16-bit words each); without any, the header's frame range."""
    frames = params.get(("POINT", "FRAMES"))
    n = int(frames[0]) if frames and math.isfinite(frames[0]) and frames[0] > 0 else 0
    if n == UINT16_FULL or n == 0:
        long_frames = params.get(("POINT", "LONG_FRAMES"))
        a, b = params.get(("TRIAL", "ACTUAL_START_FIELD")), params.get(("TRIAL", "ACTUAL_END_FIELD"))
        if long_frames and math.isfinite(long_frames[0]) and long_frames[0] > 0:
            n = int(long_frames[0])
        elif a and b and len(a) >= 2 and len(b) >= 2:
            word = UINT16_FULL + 1     # each field is a 32-bit count stored as (low, high) 16-bit words
            n = int(b[0] + word * b[1]) - int(a[0] + word * a[1]) + 1
    return n if n > 0 else max(0, last - first + 1)


def c3d_layout(path: Path) -> C3dLayout | None:
    """The declared frame count and data layout of a C3D file, or None when its first bytes are not a
    C3D header and parameter-section start this can read (ezc3d then has the last word)."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(C3D_BLOCK)
            if len(head) < C3D_BLOCK or head[1] != C3D_KEY or head[0] < 1:
                return None
            fh.seek((head[0] - 1) * C3D_BLOCK)
            section = fh.read(4)
            proc = section[3] if len(section) == 4 else 0
            if proc not in (PROC_INTEL, PROC_DEC, PROC_MIPS):
                return None
            fh.seek((head[0] - 1) * C3D_BLOCK)
            params_bytes = fh.read(max(1, section[2]) * C3D_BLOCK)
            size = os.fstat(fh.fileno()).st_size
    except OSError:
        return None
    end = ">" if proc == PROC_MIPS else "<"
    points, analog_per_frame, first, last = struct.unpack_from(end + "4H", head, 2)
    scale = _c3d_float(head[12:16], proc)
    (data_block,) = struct.unpack_from(end + "H", head, 16)
    params = c3d_raw_parameters(params_bytes, 0, proc)
    start = params.get(("POINT", "DATA_START"))
    if start and start[0] >= 1:          # header and parameter disagreeing: the earlier start, never a false cut
        data_block = min(int(start[0]), data_block) if data_block >= 1 else int(start[0])
    word = 4 if scale < 0 else 2          # a negative scale factor marks float data (c3d.org)
    return C3dLayout(_declared_frames(params, first, last), (max(1, data_block) - 1) * C3D_BLOCK,
                     (4 * points + analog_per_frame) * word, size)


# ------------------------------------------------------------------------------------------ C3D
def _param(params: Mapping[str, Any], group: str, name: str, default: Any = None) -> Any:
    g = params.get(group)
    if not isinstance(g, Mapping) or name not in g:
        return default
    value = g[name]
    return value.get("value", default) if isinstance(value, Mapping) else value


def _strings(value: Any) -> list[str]:
    if value is None:
        return []
    if isinstance(value, str):
        return [value]
    return [str(v).strip() for v in value]


def _first_number(value: Any) -> float | None:
    try:
        arr = np.asarray(value, dtype=float).ravel()
    except (TypeError, ValueError):
        return None
    return float(arr[0]) if arr.size and math.isfinite(arr[0]) else None


def _strip_prefix(label: str) -> str:
    return label.split(":", 1)[1] if ":" in label else label


def event_times_s(times: Any, used: int) -> np.ndarray:
    """EVENT:TIMES -> seconds: (minutes, seconds) pairs stored as (2, N), (N, 2) or N interleaved pairs."""
    t = np.asarray(times, dtype=float)
    if t.ndim == 2 and t.shape[0] == 2 and t.shape[1] == used:
        return np.asarray(t[0] * 60.0 + t[1])
    if t.ndim == 2 and t.shape == (used, 2):
        return np.asarray(t[:, 0] * 60.0 + t[:, 1])
    flat = t.ravel()
    if flat.size == 2 * used:
        pairs = flat.reshape(used, 2)
        return np.asarray(pairs[:, 0] * 60.0 + pairs[:, 1])
    if flat.size == used:
        return flat
    raise ImportFailed(f"EVENT:TIMES holds {flat.size} values for {used} events (expected pairs)")


def _events_from_c3d(params: Mapping[str, Any], t_lo: float, t_hi: float) -> tuple[list[GaitEvent], int]:
    used = int(_first_number(_param(params, "EVENT", "USED", 0)) or 0)
    if used <= 0:
        return [], 0
    times = event_times_s(_param(params, "EVENT", "TIMES"), used)
    contexts = _strings(_param(params, "EVENT", "CONTEXTS"))
    labels = _strings(_param(params, "EVENT", "LABELS"))
    events: list[GaitEvent] = []
    ignored = 0
    eps = 0.5e-6
    for i in range(used):
        ctx = contexts[i].lower() if i < len(contexts) else ""
        label = labels[i].lower() if i < len(labels) else ""
        foot: Foot | None = "left" if ctx.startswith("left") else "right" if ctx.startswith("right") else None
        if "strike" in label or "contact" in label:
            kind = "heel_contact"
        elif "off" in label:
            kind = "toe_off"
        else:
            continue  # 'General' events and the like
        if foot is None:
            continue
        t = float(times[i])
        if not (t_lo - eps <= t <= t_hi + eps):
            ignored += 1
            continue
        stamp = int(round(t * 1e6)) * 1000  # float32 times: rounded to the microsecond
        events.append(GaitEvent(stamp, foot, kind, "reference"))  # type: ignore[arg-type]
    events.sort(key=lambda e: (e.stamp_ns, e.foot, e.kind))
    return events, ignored


_MEASUREMENTS = {  # PROCESSING parameter (mm) -> subject_measurements key (m)
    "LLegLength": "leg_length_l_m", "RLegLength": "leg_length_r_m",
    "InterAsisDistance": "inter_asis_m",
    "LAsisTrocanterDistance": "asis_trochanter_l_m", "RAsisTrocanterDistance": "asis_trochanter_r_m",
    "LKneeWidth": "knee_width_l_m", "RKneeWidth": "knee_width_r_m",
    "LAnkleWidth": "ankle_width_l_m", "RAnkleWidth": "ankle_width_r_m",
    "MarkerDiameter": "marker_diameter_m",
}


def _plate_axes(corners: np.ndarray) -> np.ndarray:
    """Rotation plate -> lab (columns = plate x, y, z in lab) from the 4 corners (4, 3)."""
    c1, c2, c3, c4 = corners
    x = (c1 + c4) - (c2 + c3)
    y = (c1 + c2) - (c3 + c4)
    x = x / np.linalg.norm(x)
    y = y - (y @ x) * x
    y = y / np.linalg.norm(y)
    return np.column_stack([x, y, np.cross(x, y)])


def plate_wrench_to_lab(channels: np.ndarray, corners_m: np.ndarray, origin_m: np.ndarray,
                        moment_scale: float) -> tuple[np.ndarray, np.ndarray]:
    """Six plate-frame channels (S, 6) [F N, M in moment units] -> (force lab (S, 3) N, COP lab (S, 3) m).

    ORIGIN (a, b, c) is the vector from the centre of the plate surface to the sensor origin, in plate
    axes (c > 0: the sensor lies below the surface, plate z pointing down), so the surface is at plate
    z = -c and, with moments about the sensor origin, the COP is px = (-c Fx - My) / Fz,
    py = (Mx - c Fy) / Fz (same convention as ezc3d's force-platform extraction)."""
    f = channels[:, :3]
    m = channels[:, 3:6] * moment_scale
    rot = _plate_axes(corners_m)
    centre = corners_m.mean(axis=0)
    origin = np.asarray(origin_m, dtype=float)
    c = float(origin[2])
    with np.errstate(invalid="ignore", divide="ignore"):
        px = (-c * f[:, 0] - m[:, 1]) / f[:, 2]
        py = (m[:, 0] - c * f[:, 1]) / f[:, 2]
    local = np.column_stack([px, py, np.full(len(f), -c)])
    sensor = centre + rot @ origin   # sensor origin in the lab
    cop = sensor + local @ rot.T
    cop[np.abs(f[:, 2]) < 1.0] = np.nan
    return f @ rot.T, cop


def _plates_from_c3d(c3d: Any, params: Mapping[str, Any], point_scale: float, y_up: bool,
                     notes: list[str], kept_fraction: float = 1.0) -> list[Plate]:
    """The plates of FORCE_PLATFORM over the first ``kept_fraction`` of the analog samples (the complete
    frames of a truncated file); implausible samples (corrupt file) are NaN and marked."""
    used = int(_first_number(_param(params, "FORCE_PLATFORM", "USED", 0)) or 0)
    if used <= 0:
        return []
    types = np.asarray(_param(params, "FORCE_PLATFORM", "TYPE", []), dtype=int).ravel()
    corners = np.asarray(_param(params, "FORCE_PLATFORM", "CORNERS", []), dtype=float)
    origins = np.asarray(_param(params, "FORCE_PLATFORM", "ORIGIN", []), dtype=float)
    channels = np.asarray(_param(params, "FORCE_PLATFORM", "CHANNEL", []), dtype=int)
    analogs = np.asarray(c3d["data"]["analogs"], dtype=float)
    analogs = analogs.reshape(analogs.shape[-2], analogs.shape[-1]) if analogs.size else analogs
    if analogs.ndim == 2 and kept_fraction < 1.0:
        analogs = analogs[:, :int(round(analogs.shape[1] * kept_fraction))]
    units = _strings(_param(params, "ANALOG", "UNITS"))
    header = c3d["header"]["analogs"]
    rate = float(header.get("frame_rate") or 0.0)
    t0 = _seconds_ns(float(header.get("first_frame", 0)) / rate) if rate > 0 else 0
    try:
        ez_plates = c3d["data"].get("platform") or []
    except AttributeError:
        ez_plates = []
    plates: list[Plate] = []
    for i in range(used):
        kind = int(types[i]) if i < types.size else 0
        if kind not in (2, 4):
            notes.append(f"force plate {i + 1}: FORCE_PLATFORM TYPE {kind} not supported (2 and 4 are); ignored")
            continue
        try:
            chan = channels.reshape(-1, used)[:6, i] - 1 if channels.ndim == 2 else channels[:6] - 1
            raw = analogs[chan].T  # (S, 6)
            cm = corners.reshape(3, 4, used)[:, :, i].T * point_scale
            om = origins.reshape(3, used)[:, i] * point_scale
        except (IndexError, ValueError):
            notes.append(f"force plate {i + 1}: FORCE_PLATFORM parameters incomplete; ignored")
            continue
        if kind == 4:
            cal = None
            if i < len(ez_plates):
                cal = np.asarray(ez_plates[i].get("cal_matrix"), dtype=float)
            if cal is None or cal.shape != (6, 6):
                notes.append(f"force plate {i + 1}: TYPE 4 without a readable CAL_MATRIX; ignored")
                continue
            raw = raw @ cal.T
        unit = units[chan[3]].lower() if chan[3] < len(units) else "nmm"
        moment_scale = 1e-3 if unit.replace(".", "").replace(" ", "") in ("nmm", "n mm") else 1.0
        if y_up:
            cm = y_up_to_z_up(cm)
        bad = implausible_wrench(np.column_stack([raw[:, :3], raw[:, 3:6] * moment_scale]))
        why = (f"not finite, |F| > {MAX_FORCE_N / 1000:g} kN or |M| > {MAX_MOMENT_NM / 1000:g} kN m: a corrupt "
               "file, or wrong ANALOG:UNITS?")
        if bad.size and bad.all():
            notes.append(f"force plate {i + 1}: all {bad.size} samples implausible ({why}); ignored")
            continue
        raw = raw.copy()
        raw[bad] = np.nan
        force, cop = plate_wrench_to_lab(raw, cm, om, moment_scale)
        flipped = False
        if force.size and np.nanmax(force[:, 2]) < -np.nanmin(force[:, 2]):
            force = -force
            flipped = True
        if bad.any():
            notes.append(f"force plate {i + 1}: {int(bad.sum())} of {bad.size} samples implausible ({why}): its "
                         f"contacts within {WINDOW_MARGIN_S:g} s of them are not used")
        plates.append(Plate(i, kind, rate, t0, force, cop, cm, flipped, bad if bad.any() else None))
    return plates


def read_c3d(path: Path, allow_truncated: bool = False) -> Trial:
    """Markers, plates, events and subject data of a C3D file (ezc3d). A file holding fewer complete
    frames than it declares is refused, or with ``allow_truncated`` cut to its complete frames."""
    try:
        import ezc3d  # type: ignore[import-untyped]
    except ImportError as err:  # pragma: no cover - a dependency
        raise ImportFailed(f"reading C3D needs ezc3d (pip install ezc3d): {err}") from None
    layout = c3d_layout(path)
    if layout is not None and layout.file_bytes < layout.data_offset:
        # cut inside the parameter section: refused before ezc3d, which can take seconds over such a file
        check_truncation(path, 0, layout.declared_frames, allow_truncated)
    try:
        try:
            c3d = ezc3d.c3d(str(path), extract_forceplat_data=True)
        except Exception:
            c3d = ezc3d.c3d(str(path))
    except Exception as err:
        text = " ".join(str(err).split()) or type(err).__name__
        raise ImportFailed(f"{path}: not a readable C3D file ({text})") from None
    params = c3d["parameters"]
    labels = [_strip_prefix(s) for s in _strings(_param(params, "POINT", "LABELS"))]
    labels += [_strip_prefix(s) for s in _strings(_param(params, "POINT", "LABELS2"))]
    points = np.asarray(c3d["data"]["points"], dtype=float)  # (4, N, T)
    if points.ndim != 3 or points.shape[1] == 0:
        raise ImportFailed(f"{path}: the C3D file holds no marker data")
    n_read = points.shape[2]
    truncated = None
    if layout is not None:
        # all declared frames read: ezc3d found their bytes; else only frames whose every byte is there
        complete = n_read if n_read >= layout.declared_frames else min(n_read, layout.complete_frames)
        if complete < layout.declared_frames <= layout.complete_frames:
            raise ImportFailed(f"{path.name}: the C3D reader (ezc3d) returned only {n_read} of the "
                               f"{layout.declared_frames} frames the file holds; not imported")
        truncated = check_truncation(path, complete, layout.declared_frames, allow_truncated)
        points = points[:, :, :complete]
    if points.shape[2] == 0:
        raise ImportFailed(f"{path}: the C3D file holds no marker data")
    labels = labels[:points.shape[1]] + [f"point{i + 1}" for i in range(len(labels), points.shape[1])]
    unit = (_strings(_param(params, "POINT", "UNITS")) or ["mm"])[0]
    scale = _length_scale(unit, f"{path}: POINT:UNITS")
    xyz = np.transpose(points[:3], (2, 1, 0)) * scale  # (T, N, 3)
    residuals = c3d["data"].get("meta_points", {}).get("residuals") if isinstance(c3d["data"], Mapping) else None
    if residuals is not None:
        res = np.asarray(residuals, dtype=float).reshape(points.shape[1], n_read)[:, :points.shape[2]].T
        xyz[res < 0] = np.nan
    implausible = implausible_coordinates(xyz)
    y_screen = (_strings(_param(params, "POINT", "Y_SCREEN")) or ["+Z"])[0].upper()
    y_up = y_screen in ("+Y", "Y")
    if y_up:
        xyz = y_up_to_z_up(xyz)
    hdr = c3d["header"]["points"]
    rate = float(hdr["frame_rate"])
    if not rate > 0:
        raise ImportFailed(f"{path}: POINT:RATE is {rate}, cannot time the frames")
    first = int(hdr["first_frame"])  # ezc3d: 0-based, so t = first / rate (Vicon's trial time)
    t0 = _seconds_ns(first / rate)
    trial = Trial(path, labels, rate, t0, xyz, implausible=implausible, truncated=truncated)
    t_lo, t_hi = first / rate, (first + xyz.shape[0] - 1) / rate
    trial.events, trial.events_ignored = _events_from_c3d(params, t_lo, t_hi)
    trial.plates = _plates_from_c3d(c3d, params, scale, y_up, trial.notes, xyz.shape[0] / n_read)
    names = _strings(_param(params, "SUBJECTS", "NAMES"))
    trial.subject_id = names[0] if names and names[0] else path.stem
    mass = _first_number(_param(params, "PROCESSING", "Bodymass"))
    height = _first_number(_param(params, "PROCESSING", "Height"))
    trial.mass_kg = mass if mass and mass > 0 else None
    if height and height > 0:
        trial.height_m = height / 1000.0 if height > 3.0 else height
    for key, target in _MEASUREMENTS.items():
        v = _first_number(_param(params, "PROCESSING", key))
        if v and v > 0:
            trial.measurements[target] = round(v / 1000.0, 6)
    return trial


# ------------------------------------------------------------------------------------------ TRC / MOT
def _float(text: str) -> float:
    t = text.strip()
    if not t or t.lower() in ("nan", "-nan", "na", "null"):
        return math.nan
    return float(t)


def trc_header_count(head: Mapping[str, str], key: str, path: Path) -> int | None:
    """A count from the TRC header (NumFrames, NumMarkers): None when absent, refused when not a count."""
    text = (head.get(key) or "").strip()
    if not text:
        return None
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value >= 0 and value == int(value)):
        raise ImportFailed(f"{path.name}: TRC header {key} is {text!r}, not a count")
    return int(value)


def trc_row_problem(fields: Sequence[str], width: int, usual: int | None = None) -> str | None:
    """Why a TRC data row cannot be read column by column, or None. It needs ``width`` fields (Frame#,
    Time, X Y Z per marker; a missing marker is empty fields, so a row may end in tabs), nothing but
    empty fields beyond them, and as many fields as the ``usual`` row (when that has ``width``): a row
    that lost a marker's columns but ends in spare tabs would otherwise pass with shifted markers."""
    if len(fields) < width:
        return f"{len(fields)} of {width} fields"
    if any(f.strip() for f in fields[width:]):
        return f"{len(fields)} fields, {width} expected"
    if usual is not None and usual >= width and len(fields) != usual:
        return f"{len(fields)} fields where the other rows have {usual}"
    return None


def _trc_values(fields: Sequence[str], columns: Sequence[int]) -> tuple[float, float, np.ndarray]:
    """Frame#, Time and (M, 3) coordinates of a checked row (empty or NaN = missing; ValueError when
    a value is not a number)."""
    xyz = np.array([[_float(fields[c + k]) if c + k < len(fields) else math.nan for k in range(3)]
                    for c in columns])
    return _float(fields[0]), _float(fields[1]), xyz


def last_row_cut(fields: int, width: int, terminated: bool, rows: int, declared: int | None) -> bool:
    """Does a text file end inside its last data row? It does when that row has fewer than ``width``
    fields, or when the file has fewer rows than it ``declared`` and no line break after the last one
    (a cut right after a digit leaves a shorter number that still parses)."""
    return fields < width or (not terminated and declared is not None and rows < declared)


def _is_coordinate_header(line: str) -> bool:
    """The X1 Y1 Z1 ... line under the marker names."""
    cells = [c.strip() for c in line.split("\t") if c.strip()]
    return bool(cells) and all(len(c) > 1 and c[0] in "XYZxyz" and c[1:].isdigit() for c in cells)


def check_frame_numbers(path: Path, lines_frames: Sequence[tuple[int, float]]) -> None:
    """Refuse rows missing, repeated or out of order: the Frame# column must step evenly, since the
    frames are stamped first time + i / DataRate (a lost row would shift every later frame)."""
    valid = [(k, line, f) for k, (line, f) in enumerate(lines_frames) if math.isfinite(f)]
    if len(valid) < 2:
        return
    (k0, _, f0), (k1, line1, f1) = valid[0], valid[1]
    step = (f1 - f0) / (k1 - k0)
    if not (step > 0 and step == round(step)):
        raise ImportFailed(f"{path.name}: line {line1}: Frame# {f1:g} after {f0:g} (frame numbers must increase "
                           "evenly)")
    for k, line, f in valid:
        want = f0 + (k - k0) * step
        if f != want:
            raise ImportFailed(f"{path.name}: line {line}: Frame# {f:g} where {want:g} was expected (rows "
                               "missing, repeated or out of order)")


def _parse_trc_rows(rows: Sequence[tuple[int, list[str]]], columns: Sequence[int], width: int, scale: float
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[tuple[int, str]]]:
    """(markers (T, M, 3) in file units, times (T,), Frame# (T,), damaged (line, why)) of the data rows
    (line number, fields). A damaged row keeps its Frame# when readable but no time or markers."""
    usual = Counter(len(fields) for _, fields in rows).most_common(1)[0][0]
    data = np.full((len(rows), len(columns), 3), np.nan)
    times = np.full(len(rows), np.nan)
    frames = np.full(len(rows), np.nan)
    damaged: list[tuple[int, str]] = []
    for r, (line, fields) in enumerate(rows):
        problem = trc_row_problem(fields, width, usual)
        try:
            frames[r], t, xyz = _trc_values(fields, columns)
        except ValueError as err:
            problem = problem or f"not a number ({str(err).split(': ', 1)[-1]})"
        else:
            if problem is None and not math.isfinite(frames[r] + t):
                problem = "no Frame# or Time"
            if problem is None and implausible_coordinates(xyz[None] * scale).any():
                problem = f"a coordinate beyond {MAX_COORD_M:g} m or infinite"
        if problem:
            damaged.append((line, problem))
            continue
        times[r], data[r] = t, xyz
    return data, times, frames, damaged


def read_trc(path: Path, grf: Path | None = None, up: str = "y", allow_truncated: bool = False) -> Trial:
    """Markers of a TRC file (tab separated; empty fields = missing), plus per-foot loads from a MOT.

    Fewer complete rows than NumFrames (a cut file) is refused, or with ``allow_truncated`` cut to the
    complete rows; a damaged row (too few fields, a non-number, an implausible coordinate) is kept as
    a frame with every marker missing and listed in ``damaged_rows``."""
    try:
        text = path.read_text(errors="replace")
    except OSError as err:
        raise ImportFailed(f"{path}: cannot read ({err.strerror or err})") from None
    lines = text.splitlines()
    if len(lines) < 6 or not lines[0].startswith("PathFileType"):
        raise ImportFailed(f"{path}: not a TRC file (no 'PathFileType' header)")
    keys = [k.strip() for k in lines[1].split("\t")]
    vals = [v.strip() for v in lines[2].split("\t")]
    head = dict(zip(keys, vals))
    try:
        rate = float(head.get("DataRate") or head.get("CameraRate") or "nan")
    except ValueError:
        rate = math.nan
    if not rate > 0:
        raise ImportFailed(f"{path}: TRC header has no valid DataRate")
    scale = _length_scale(head.get("Units", "mm") or "mm", f"{path}: Units")
    name_row = lines[3].split("\t")
    names: list[tuple[str, int]] = []
    for col in range(2, len(name_row)):
        n = name_row[col].strip()
        if n:
            names.append((_strip_prefix(n), col))
    if not names:
        raise ImportFailed(f"{path}: TRC has no marker names on line 4")
    num_frames = trc_header_count(head, "NumFrames", path)
    num_markers = trc_header_count(head, "NumMarkers", path)
    if num_markers is not None and num_markers != len(names):
        raise ImportFailed(f"{path.name}: line 4 names {len(names)} markers, the header says NumMarkers {num_markers}")
    width = 2 + 3 * len(names)
    rows = [(n, line.split("\t")) for n, line in enumerate(lines[5:], start=6)
            if line.strip() and not _is_coordinate_header(line)]
    cut = bool(rows) and last_row_cut(len(rows[-1][1]), width, text.endswith(("\n", "\r")), len(rows), num_frames)
    complete = len(rows) - cut
    if not complete:
        check_truncation(path, 0, num_frames or 0, allow_truncated)
        raise ImportFailed(f"{path}: TRC has no data rows")
    data, times, frames, damaged = _parse_trc_rows(rows[:complete], [col for _, col in names], width, scale)
    check_frame_numbers(path, list(zip([line for line, _ in rows[:complete]], frames.tolist())))
    declared = num_frames if num_frames is not None else len(rows)
    truncated = check_truncation(path, complete, declared, allow_truncated)
    notes: list[str] = []
    if cut and truncated is None:
        notes.append(f"{path.name}: line {rows[-1][0]} ({trc_row_problem(rows[-1][1], width)}) lies beyond "
                     f"the {declared} frames of NumFrames; ignored")
    if complete > declared:
        notes.append(f"{path.name} holds {complete} data rows, its header says NumFrames {declared}; "
                     f"all {complete} imported")
    rows = rows[:complete]
    data *= scale
    if up == "y":
        data = y_up_to_z_up(data)
    good = np.flatnonzero(np.isfinite(times))
    if not good.size:
        raise ImportFailed(f"{path.name}: every TRC data row is damaged (line {damaged[0][0]}: {damaged[0][1]})")
    t0 = times[good[0]] - good[0] / rate
    implausible = np.zeros(data.shape[:2], dtype=bool)
    damaged_lines = {line for line, _ in damaged}
    implausible[[r for r, (line, _) in enumerate(rows) if line in damaged_lines]] = True
    trial = Trial(path, [n for n, _ in names], rate, _seconds_ns(t0), data, implausible=implausible,
                  damaged_rows=damaged, truncated=truncated, notes=notes)
    trial.subject_id = path.stem.split("_")[0] or path.stem
    mot = grf if grf is not None else _find_mot(path)
    if mot is None:
        return trial
    trial.foot_loads = read_mot(mot, up, allow_truncated, trial.notes)
    trial.notes.append(f"ground reaction forces from {mot.name}")
    return trial


def _find_mot(trc: Path) -> Path | None:
    for cand in (trc.with_name(trc.stem + "_grf.mot"), trc.with_suffix(".mot")):
        if cand.is_file():
            return cand
    beside = sorted(p for p in trc.parent.glob("*.mot") if p.stem.startswith(trc.stem))
    return beside[0] if len(beside) == 1 else None


def _foot_of_prefix(prefix: str) -> Foot | None:
    p = prefix.lower().strip("_. ")
    if p in ("", "0"):
        return "right"   # OpenSim example convention: ground_force_* = right foot
    if p == "1":
        return "left"    # ... 1_ground_force_* = left foot
    if p in ("r", "right") or p.startswith("r_") or p.endswith("_r"):
        return "right"
    if p in ("l", "left") or p.startswith("l_") or p.endswith("_l"):
        return "left"
    return None


_MOT_ROWS = re.compile(r"\s*(nrows|datarows)\s*[=\s]\s*(\d+)", re.IGNORECASE)


def mot_declared_rows(header: Sequence[str]) -> int | None:
    """The row count a .mot/.sto header declares (``nRows=N``, or ``datarows N`` in the old style)."""
    for line in header:
        match = _MOT_ROWS.match(line)
        if match:
            return int(match.group(2))
    return None


def read_mot(path: Path, up: str = "y", allow_truncated: bool = False,
             notes: list[str] | None = None) -> dict[Foot, tuple[np.ndarray, np.ndarray]]:
    """Per-foot vertical ground reaction (stamps ns, N) from an OpenSim .mot/.sto GRF file.

    Fewer complete rows than the header's nRows/datarows (a cut file) is refused, or with
    ``allow_truncated`` cut to the complete rows (noted in ``notes``). A damaged row (too few fields, a
    non-number, no time, a vertical force beyond MAX_FORCE_N) is refused with its line: the loads are
    written whole, so a hole in them cannot be left out the way a plate contact can."""
    try:
        text = path.read_text(errors="replace")
    except OSError as err:
        raise ImportFailed(f"{path}: cannot read ({err.strerror or err})") from None
    lines = text.splitlines()
    try:
        end = next(i for i, line in enumerate(lines) if line.strip().lower() == "endheader")
    except StopIteration:
        raise ImportFailed(f"{path}: not an OpenSim .mot file (no 'endheader' line)") from None
    cols = [c.strip() for c in lines[end + 1].split("\t")] if end + 1 < len(lines) else []
    if not cols or cols[0].lower() != "time":
        raise ImportFailed(f"{path}: .mot column header must start with 'time'")
    width = max(i for i, c in enumerate(cols) if c) + 1   # a header row may end in a tab
    raw = [(n, line.split("\t")) for n, line in enumerate(lines[end + 2:], start=end + 3) if line.strip()]
    declared = mot_declared_rows(lines[:end])
    cut = bool(raw) and last_row_cut(len(raw[-1][1]), width, text.endswith(("\n", "\r")), len(raw), declared)
    truncated = check_truncation(path, len(raw) - cut, declared if declared is not None else len(raw),
                                 allow_truncated, "rows")
    if truncated is not None and notes is not None:
        notes.append(f"{path.name}: truncated: {truncated[0]} of {truncated[1]} rows; imported the "
                     f"{truncated[0]} complete rows (--allow-truncated)")
    raw = raw[:len(raw) - cut]
    rows = []
    for n, fields in raw:
        if len(fields) < width:
            raise ImportFailed(f"{path}: line {n}: {len(fields)} of {width} fields")
        try:
            rows.append([_float(v) for v in fields[:width]])
        except ValueError:
            raise ImportFailed(f"{path}: bad number on line {n}") from None
        if not math.isfinite(rows[-1][0]):
            raise ImportFailed(f"{path}: line {n}: no time")
    if not rows:
        raise ImportFailed(f"{path}: .mot has no data rows")
    table = np.array(rows, dtype=float)
    t = table[:, 0]
    axis = "vy" if up == "y" else "vz"
    out: dict[Foot, tuple[np.ndarray, np.ndarray]] = {}
    for j, name in enumerate(cols):
        low = name.lower()
        if not low.endswith("force_" + axis):
            continue
        foot = _foot_of_prefix(low[: low.index("ground_force") if "ground_force" in low else low.index("force_")])
        if foot is None or foot in out:
            continue
        n = len(t)
        if n > 1:
            step = (t[-1] - t[0]) / (n - 1)
            uniform = step > 0 and np.max(np.abs(t - (t[0] + step * np.arange(n)))) < 0.5 * step
        else:
            uniform, step = False, 0.0
        if uniform:
            stamps = _seconds_ns(t[0]) + np.round(np.arange(n) * step * NS_PER_S).astype(np.int64)
        else:
            stamps = np.round(t * NS_PER_S).astype(np.int64)
        with np.errstate(invalid="ignore"):
            wild = np.flatnonzero(np.isinf(table[:, j]) | (np.abs(table[:, j]) > MAX_FORCE_N))
        if wild.size:
            raise ImportFailed(f"{path}: line {raw[wild[0]][0]}: {name} {table[wild[0], j]:g} N is not a ground "
                               f"reaction (beyond {MAX_FORCE_N / 1000:g} kN; a corrupt file?)")
        out[foot] = (stamps, table[:, j].copy())
    if not out:
        raise ImportFailed(f"{path}: no per-foot vertical force columns (*ground_force_{axis})")
    return out


# ------------------------------------------------------------------------------------------ contacts
def _runs(mask: np.ndarray, merge: int, min_len: int) -> list[tuple[int, int]]:
    """Index runs [a, b] (inclusive) where mask is True, merging gaps < merge, dropping runs < min_len."""
    idx = np.flatnonzero(mask)
    if not idx.size:
        return []
    breaks = np.flatnonzero(np.diff(idx) > merge)
    starts = np.r_[idx[0], idx[breaks + 1]]
    ends = np.r_[idx[breaks], idx[-1]]
    return [(int(a), int(b)) for a, b in zip(starts, ends) if b - a + 1 >= min_len]


def _seg_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Horizontal distance from points p (n, 2) to segments a->b (n, 2)."""
    ab = b - a
    with np.errstate(invalid="ignore", divide="ignore"):
        t = np.clip(np.sum((p - a) * ab, axis=1) / np.sum(ab * ab, axis=1), 0.0, 1.0)
    return np.asarray(np.linalg.norm(p - (a + t[:, None] * ab), axis=1))


def _inside(pt: np.ndarray, corners: np.ndarray, tol: float) -> bool:
    """Is the horizontal point inside the plate rectangle grown by tol?"""
    if not np.all(np.isfinite(pt)):
        return False
    centre = corners[:, :2].mean(axis=0)
    ex = corners[0, :2] + corners[3, :2] - corners[1, :2] - corners[2, :2]
    ey = corners[0, :2] + corners[1, :2] - corners[2, :2] - corners[3, :2]
    hx, hy = np.linalg.norm(ex) / 4, np.linalg.norm(ey) / 4
    d = pt[:2] - centre
    return bool(abs(d @ ex / (4 * hx)) <= hx + tol and abs(d @ ey / (4 * hy)) <= hy + tol)


def foot_landmarks(trial: Trial, marker_set: str) -> dict[Foot, tuple[np.ndarray, np.ndarray]]:
    """Heel and toe landmark trajectories (T, 3) per foot from the marker set's definitions."""
    cfg = load_config([], {"marker_set": marker_set, "body_mass_kg": 70.0, "height_m": 1.7})
    xyz = _marker_matrix(trial, cfg.markers.markers)
    _, _, joints = SegmentModel(cfg).compute(xyz)
    return {"left": (joints[:, 3], joints[:, 4]), "right": (joints[:, 8], joints[:, 9])}


def plate_contacts(trial: Trial, feet: Mapping[Foot, tuple[np.ndarray, np.ndarray]]) -> list[Contact]:
    """Every plate contact, assigned to a foot, with a reason when it is not clean (see module doc).

    Clean = the whole foot on this one plate (heel inside it at contact, toe inside it at lift-off), no
    other foot on it, not cut by the ends of the recording. Usable (its loads are written) = the plates
    under the foot carry its whole load: no other foot on them, heel and toe on one of the plates the foot
    stands on at that time (a foot on two plates at once is usable, summed, but not clean)."""
    contacts: list[Contact] = []
    frame_stamps = trial.stamps
    corners = {p.index: p.corners for p in trial.plates}
    for plate in trial.plates:
        rate = plate.rate_hz
        stamps = plate.stamps()
        runs = _runs(plate.load > CONTACT_N, int(round(MERGE_GAP_S * rate)), int(round(MIN_CONTACT_S * rate)))
        for a, b in runs:
            on, off = int(stamps[a]), int(stamps[b])
            cut = a == 0 or b == len(stamps) - 1
            fr = np.flatnonzero((frame_stamps >= on) & (frame_stamps <= off))
            if not fr.size:
                contacts.append(Contact(plate.index, on, off, None, "no marker frames during the contact",
                                        False, cut))
                continue
            sample = np.clip(np.searchsorted(stamps, frame_stamps[fr]), 0, len(stamps) - 1)
            cop = plate.cop[sample, :2]
            dist = {f: _seg_distance(cop, h[fr, :2], t[fr, :2]) for f, (h, t) in feet.items()}
            valid = np.isfinite(dist["left"]) & np.isfinite(dist["right"])
            if not valid.any():
                contacts.append(Contact(plate.index, on, off, None, "feet not visible during the contact",
                                        False, cut))
                continue
            share_left = float((dist["left"][valid] < dist["right"][valid]).mean())
            foot: Foot = "left" if share_left >= 0.5 else "right"
            shared = min(share_left, 1.0 - share_left) > SHARED_FRACTION
            contacts.append(Contact(plate.index, on, off, foot, "shared" if shared else "", not shared, cut))
    n = len(frame_stamps)
    for c in contacts:
        if c.foot is None:
            continue
        reasons = [f"both feet on plate {c.plate + 1}"] if c.reason == "shared" else []
        partners = [o for o in contacts if o is not c and o.foot == c.foot and o.reason != "shared"
                    and o.on_ns <= c.off_ns and o.off_ns >= c.on_ns]
        group = [c.plate] + [o.plate for o in partners]
        heel, toe_marker = feet[c.foot]
        ahead = toe_marker - heel
        ahead[:, 2] = 0.0
        with np.errstate(invalid="ignore", divide="ignore"):
            toe = toe_marker + TOE_TIP_AHEAD_M * ahead / np.linalg.norm(ahead, axis=1, keepdims=True)
        i_on = int(np.clip(np.searchsorted(frame_stamps, c.on_ns), 0, n - 1))
        i_off = int(np.clip(np.searchsorted(frame_stamps, c.off_ns, side="right") - 1, 0, n - 1))
        heel_own = _inside(heel[i_on], corners[c.plate], OUTSIDE_TOL_M)
        toe_own = _inside(toe[i_off], corners[c.plate], 0.0)
        if partners:
            reasons.append(f"{c.foot} foot on plates {', '.join(str(p + 1) for p in sorted(group))} at once (summed)")
            g_on = min([c.on_ns] + [o.on_ns for o in partners])
            g_off = max([c.off_ns] + [o.off_ns for o in partners])
            j_on = int(np.clip(np.searchsorted(frame_stamps, g_on), 0, n - 1))
            j_off = int(np.clip(np.searchsorted(frame_stamps, g_off, side="right") - 1, 0, n - 1))
            whole = (any(_inside(heel[j_on], corners[p], OUTSIDE_TOL_M) for p in group)
                     and any(_inside(toe[j_off], corners[p], 0.0) for p in group))
        else:
            if not heel_own:
                reasons.append(f"{c.foot} heel off plate {c.plate + 1} at contact")
            if not toe_own:
                reasons.append(f"{c.foot} toe off plate {c.plate + 1} at lift-off")
            whole = heel_own and toe_own
        if c.cut:
            reasons.append("cut by the start or end of the recording")
        c.usable = c.usable and whole
        c.reason = "; ".join(reasons)
    return contacts


def foot_load_streams(trial: Trial, contacts: Sequence[Contact]) -> dict[Foot, list[tuple[np.ndarray, np.ndarray]]]:
    """Per foot, the written windows: (stamps ns, vertical load N) around its usable contacts."""
    if trial.foot_loads:
        return {f: [v] for f, v in trial.foot_loads.items()}
    plates = {p.index: p for p in trial.plates}
    out: dict[Foot, list[tuple[np.ndarray, np.ndarray]]] = {"left": [], "right": []}
    margin = _seconds_ns(WINDOW_MARGIN_S)
    for foot in ("left", "right"):
        mine = sorted((c for c in contacts if c.foot == foot and c.usable), key=lambda c: c.on_ns)
        windows: list[list[Any]] = []  # [start, end, {plates}]
        for c in mine:
            start, end = c.on_ns - margin, c.off_ns + margin
            if windows and start <= windows[-1][1]:
                windows[-1][1] = max(windows[-1][1], end)
                windows[-1][2].add(c.plate)
            else:
                windows.append([start, end, {c.plate}])
        for start, end, used in windows:
            ref = plates[min(used)]
            stamps = ref.stamps()
            sel = (stamps >= start) & (stamps <= end)
            total = np.zeros(int(sel.sum()))
            for p in sorted(used):
                plate = plates[p]
                ps = plate.stamps()
                load = plate.load.copy()
                for o in contacts:  # another foot's contact on this plate is not this foot's load
                    if o.plate == p and o.foot != foot:
                        load[(ps >= o.on_ns) & (ps <= o.off_ns)] = 0.0
                total += np.interp(stamps[sel], ps, load)
            out[foot].append((stamps[sel], total))
    return out


# ------------------------------------------------------------------------------------------ marker sets
def _marker_matrix(trial: Trial, names: Sequence[str]) -> np.ndarray:
    idx = {n: i for i, n in enumerate(trial.labels)}
    out = np.full((trial.markers.shape[0], len(names), 3), np.nan)
    for j, n in enumerate(names):
        if n in idx:
            out[:, j] = trial.markers[:, idx[n]]
    return out


def needed_markers(marker_set: str) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """(all marker names, the ones the segments and joint centres need) of a marker set."""
    cfg = load_config([], {"marker_set": marker_set, "body_mass_kg": 70.0, "height_m": 1.7})
    return cfg.markers.markers, SegmentModel(cfg).needed


def choose_marker_set(trial: Trial, requested: str | None) -> str:
    """The requested set (error naming the markers the file lacks), or the first fitting AUTO set."""
    have = set(trial.labels)
    if requested:
        try:
            _, needed = needed_markers(requested)
        except ConfigError as err:
            raise ImportFailed(str(err)) from None
        missing = [m for m in needed if m not in have]
        if missing:
            raise ImportFailed(f"{trial.source.name} lacks markers of marker set {requested}: {', '.join(missing)}")
        return requested
    best: tuple[int, str, list[str]] | None = None
    for name in AUTO_MARKER_SETS:
        _, needed = needed_markers(name)
        missing = [m for m in needed if m not in have]
        if not missing:
            return name
        if best is None or len(missing) < best[0]:
            best = (len(missing), name, missing)
    assert best is not None
    raise ImportFailed(f"{trial.source.name}: no known marker set fits (closest: {best[1]}, lacking "
                       f"{', '.join(best[2])}); pass --marker-set NAME or a marker-set .yaml")


# ------------------------------------------------------------------------------------------ output
def params_document(trial: Trial, marker_set: str, mass: float, height: float, source: str) -> dict[str, Any]:
    params: dict[str, Any] = {
        "subject_id": trial.subject_id,
        "body_mass_kg": float(mass),
        "height_m": float(height),
        "marker_set": marker_set,
        "topics": {"load_left": [LOAD_TOPICS["left"]], "load_right": [LOAD_TOPICS["right"]]},
        "events": {"source": source},
    }
    if trial.measurements:
        params["subject_measurements"] = dict(sorted(trial.measurements.items()))
    return {"/**": {"ros__parameters": params}}


def write_bag(path: Path, storage: str, trial: Trial, names: Sequence[str],
              loads: Mapping[Foot, Sequence[tuple[np.ndarray, np.ndarray]]]) -> dict[str, int]:
    """Write the bag (all topics in stamp order); returns message counts per topic."""
    xyz = _marker_matrix(trial, names)
    stamps = trial.stamps
    streams: list[tuple[int, int, str, Any]] = []  # (stamp, order, topic, payload)
    for i, s in enumerate(stamps):
        streams.append((int(s), 0, MARKERS_TOPIC, i))
    for foot, windows in loads.items():
        for w, (st, fz) in enumerate(windows):
            for k in range(len(st)):
                streams.append((int(st[k]), 1 if foot == "left" else 2, LOAD_TOPICS[foot], (w, k)))
    for e in trial.events:
        streams.append((e.stamp_ns, 3, REFERENCE_TOPIC, e))
    streams.sort(key=lambda r: (r[0], r[1]))
    counts: dict[str, int] = {}
    with bagio.open_writer(path, storage) as bag:
        bag.add_topic(MARKERS_TOPIC, bagio.POINTCLOUD2)
        for foot, windows in loads.items():
            if windows:
                bag.add_topic(LOAD_TOPICS[foot], bagio.WRENCH_STAMPED)
        if trial.events:
            bag.add_topic(REFERENCE_TOPIC, wire.DIAGNOSTIC_ARRAY)
        for stamp, _, topic, payload in streams:
            if topic == MARKERS_TOPIC:
                bag.write_pointcloud(topic, stamp, xyz[payload], "mocap")
            elif topic == REFERENCE_TOPIC:
                bag.write(topic, stamp, wire.encode_event(payload, trial.subject_id))
            else:
                foot = "left" if topic == LOAD_TOPICS["left"] else "right"
                w, k = payload
                bag.write_wrench(topic, stamp, float(loads[foot][w][1][k]), "mocap")
            counts[topic] = counts.get(topic, 0) + 1
    return counts


def params_path(bag: Path) -> Path:
    """<BAG>.yaml beside the bag directory."""
    return bag.with_name(bag.name + ".yaml")


def _warn(text: str) -> None:
    print(f"{PROG}: warning: {text}", file=sys.stderr)


def run_import(file: Path, out: Path, marker_set: str | None = None, storage: str = "mcap",
               mass: float | None = None, height: float | None = None, force: bool = False,
               grf: Path | None = None, trc_up: str = "y", quiet: bool = False,
               allow_truncated: bool = False) -> dict[str, Any]:
    """Import ``file`` into the bag ``out`` (+ ``out.yaml``); returns a summary. Raises BallisticError.

    A truncated file is refused unless ``allow_truncated`` (then its complete frames are imported);
    implausible samples of a corrupt file are imported as missing (see the module doc), with warnings
    that are also written as comments at the top of ``out.yaml``."""
    if not file.exists():
        raise ImportFailed(f"{file}: no such file")
    if storage not in ("mcap", "sqlite3"):
        raise ImportFailed(f"--storage: expected mcap or sqlite3, got {storage!r}")
    yaml_path = params_path(out)
    if (out.exists() or yaml_path.exists()) and not force:
        raise ImportFailed(f"{out if out.exists() else yaml_path} exists (pass --force to replace it)")
    suffix = file.suffix.lower()
    if suffix == ".c3d":
        trial = read_c3d(file, allow_truncated)
    elif suffix == ".trc":
        trial = read_trc(file, grf, trc_up, allow_truncated)
    else:
        raise ImportFailed(f"{file}: unknown file type {file.suffix or '(none)'} (expected .c3d or .trc)")
    if mass is not None:
        trial.mass_kg = mass
    if height is not None:
        trial.height_m = height
    if not trial.mass_kg or not trial.height_m:
        what = " and ".join(w for w, v in (("mass", trial.mass_kg), ("height", trial.height_m)) if not v)
        raise ImportFailed(f"{file.name} has no subject {what}: pass --mass KG --height M")
    for what, value, (lo, hi), flag in (("body mass", trial.mass_kg, SUBJECT_MASS_KG, "--mass KG"),
                                        ("height", trial.height_m, SUBJECT_HEIGHT_M, "--height M")):
        if not (math.isfinite(value) and lo <= value <= hi):   # a corrupt PROCESSING group, say
            raise ImportFailed(f"{file.name}: subject {what} {value:g} is outside {lo:g}-{hi:g}: pass {flag}")
    name = choose_marker_set(trial, marker_set)
    names, _ = needed_markers(name)
    absent = [m for m in names if m not in trial.labels]
    warnings: list[str] = []
    if trial.truncated:
        done, declared = trial.truncated
        warnings.append(f"{file.name}: truncated: {done} of {declared} frames; imported the {done} complete "
                        "frames (--allow-truncated)")
    warnings += trial.notes
    blanked = blank_implausible_frames(trial, names)
    if blanked.size:
        if blanked.size == trial.markers.shape[0]:
            raise ImportFailed(f"{file.name}: {implausible_frames_warning(trial, blanked).split(': all')[0]}; "
                               "nothing plausible to import")
        warnings.append(implausible_frames_warning(trial, blanked))
    if absent:
        warnings.append(f"markers {', '.join(absent)} of {name} are not in the file (not needed; sent as NaN)")
    contacts: list[Contact] = []
    if trial.plates:
        contacts = plate_contacts(trial, foot_landmarks(trial, name))
        reject_contacts_near_implausible(trial.plates, contacts)
        for c in contacts:
            if not c.usable:
                warnings.append(f"force plate {c.plate + 1} contact {c.on_ns / NS_PER_S:.3f}-{c.off_ns / NS_PER_S:.3f} s"
                                f" ({c.foot or 'unknown'} foot): {c.reason or 'not the whole foot load'}; its loads "
                                f"are not written (kinematic events cover it with events.source auto)")
        source = "auto"
    elif trial.foot_loads:
        source = "load"
    else:
        source = "kinematic"
        warnings.append(f"{file.name} has no force plates: load events are unavailable "
                        f"(events.source kinematic written to {yaml_path.name})")
    if trial.events_ignored:
        warnings.append(f"{trial.events_ignored} annotated events outside the trial window ignored")
    loads = foot_load_streams(trial, contacts)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".import", dir=out.parent))
    try:
        counts = write_bag(tmp / out.name, storage, trial, names, loads)
        doc = params_document(trial, name, float(trial.mass_kg), float(trial.height_m), source)
        header = (f"# ballistic-import of {file.name}: ROS 2 params file for ballistic-convert / the nodes.\n"
                  f"# Bag: {out.name} ({storage}); marker set {name}; events.source {source}.\n"
                  + "".join(f"# warning: {' '.join(w.split())}\n" for w in warnings))
        (tmp / "params.yaml").write_text(header + yaml.safe_dump(doc, sort_keys=False, default_flow_style=None))
        if force:
            if out.is_dir():
                shutil.rmtree(out)
            elif out.exists():
                out.unlink()
            if yaml_path.exists():
                yaml_path.unlink()
        os.replace(tmp / out.name, out)
        os.replace(tmp / "params.yaml", yaml_path)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    if not quiet:
        for w in warnings:
            _warn(w)
    return {"trial": trial, "marker_set": name, "contacts": contacts, "counts": counts,
            "events_source": source, "params": yaml_path, "warnings": warnings,
            "truncated": trial.truncated, "implausible_frames": blanked}


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=PROG, description="Import a C3D or TRC(+MOT) recording into a rosbag2 bag.")
    p.add_argument("file", type=Path, help=".c3d, or .trc with its .mot ground-reaction file beside it")
    p.add_argument("-o", "--output", type=Path, required=True, help="bag directory to write (BAG; BAG.yaml beside)")
    p.add_argument("--marker-set", default=None,
                   help=f"marker set name or .yaml (default: the first of {', '.join(AUTO_MARKER_SETS)} that fits)")
    p.add_argument("--storage", default="mcap", choices=("mcap", "sqlite3"))
    p.add_argument("--mass", type=float, default=None, help="body mass in kg (overrides the file)")
    p.add_argument("--height", type=float, default=None, help="height in m (overrides the file)")
    p.add_argument("--grf", type=Path, default=None, help="ground-reaction .mot for a .trc (default: found beside it)")
    p.add_argument("--trc-up", default="y", choices=("y", "z"), help="vertical axis of a .trc (default y, OpenSim)")
    p.add_argument("--force", action="store_true", help="replace BAG and BAG.yaml if they exist")
    p.add_argument("--allow-truncated", action="store_true",
                   help="import the complete frames of a truncated file (warned) instead of refusing it")
    return p


def main(argv: Iterable[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(list(argv) if argv is not None else None)
    for key, (lo, hi) in (("mass", SUBJECT_MASS_KG), ("height", SUBJECT_HEIGHT_M)):
        v = getattr(args, key)
        if v is not None and not (math.isfinite(v) and lo <= v <= hi):
            print(f"{PROG}: error: --{key} must be in {lo:g}-{hi:g}, got {v:g}", file=sys.stderr)
            return 2
    try:
        summary = run_import(args.file, args.output, args.marker_set, args.storage, args.mass, args.height,
                             args.force, args.grf, args.trc_up, allow_truncated=args.allow_truncated)
    except BallisticError as err:
        print(f"{PROG}: error: {' '.join(str(err).split())}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{PROG}: error: interrupted", file=sys.stderr)
        return 130
    counts = summary["counts"]
    parts = ", ".join(f"{t} {n}" for t, n in counts.items())
    print(f"{PROG}: wrote {args.output} ({parts}; marker set {summary['marker_set']}) and {summary['params']}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
