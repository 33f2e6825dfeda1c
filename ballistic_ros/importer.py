"""ballistic-import: a lab recording (C3D, or TRC + MOT) -> a rosbag2 bag following the input contract.

    ballistic-import FILE -o BAG [--marker-set NAME] [--storage mcap|sqlite3] [--mass KG] [--height M]
                     [--grf MOT] [--force]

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
"""
from __future__ import annotations

import argparse
import math
import os
import shutil
import sys
import tempfile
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
                     notes: list[str]) -> list[Plate]:
    used = int(_first_number(_param(params, "FORCE_PLATFORM", "USED", 0)) or 0)
    if used <= 0:
        return []
    types = np.asarray(_param(params, "FORCE_PLATFORM", "TYPE", []), dtype=int).ravel()
    corners = np.asarray(_param(params, "FORCE_PLATFORM", "CORNERS", []), dtype=float)
    origins = np.asarray(_param(params, "FORCE_PLATFORM", "ORIGIN", []), dtype=float)
    channels = np.asarray(_param(params, "FORCE_PLATFORM", "CHANNEL", []), dtype=int)
    analogs = np.asarray(c3d["data"]["analogs"], dtype=float)
    analogs = analogs.reshape(analogs.shape[-2], analogs.shape[-1]) if analogs.size else analogs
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
        force, cop = plate_wrench_to_lab(raw, cm, om, moment_scale)
        flipped = False
        if force.size and np.nanmax(force[:, 2]) < -np.nanmin(force[:, 2]):
            force = -force
            flipped = True
        plates.append(Plate(i, kind, rate, t0, force, cop, cm, flipped))
    return plates


def read_c3d(path: Path) -> Trial:
    """Markers, plates, events and subject data of a C3D file (ezc3d)."""
    try:
        import ezc3d  # type: ignore[import-untyped]
    except ImportError as err:  # pragma: no cover - a dependency
        raise ImportFailed(f"reading C3D needs ezc3d (pip install ezc3d): {err}") from None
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
    if points.ndim != 3 or points.shape[1] == 0 or points.shape[2] == 0:
        raise ImportFailed(f"{path}: the C3D file holds no marker data")
    labels = labels[:points.shape[1]] + [f"point{i + 1}" for i in range(len(labels), points.shape[1])]
    unit = (_strings(_param(params, "POINT", "UNITS")) or ["mm"])[0]
    scale = _length_scale(unit, f"{path}: POINT:UNITS")
    xyz = np.transpose(points[:3], (2, 1, 0)) * scale  # (T, N, 3)
    residuals = c3d["data"].get("meta_points", {}).get("residuals") if isinstance(c3d["data"], Mapping) else None
    if residuals is not None:
        res = np.asarray(residuals, dtype=float).reshape(points.shape[1], points.shape[2]).T
        xyz[res < 0] = np.nan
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
    trial = Trial(path, labels, rate, t0, xyz)
    t_lo, t_hi = first / rate, (first + xyz.shape[0] - 1) / rate
    trial.events, trial.events_ignored = _events_from_c3d(params, t_lo, t_hi)
    trial.plates = _plates_from_c3d(c3d, params, scale, y_up, trial.notes)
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


def read_trc(path: Path, grf: Path | None = None, up: str = "y") -> Trial:
    """Markers of a TRC file (tab separated; empty fields = missing), plus per-foot loads from a MOT."""
    try:
        lines = path.read_text(errors="replace").splitlines()
    except OSError as err:
        raise ImportFailed(f"{path}: cannot read ({err.strerror or err})") from None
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
    rows: list[list[str]] = []
    for line in lines[5:]:
        if not line.strip():
            continue
        fields = line.split("\t")
        try:
            float(fields[0])
        except ValueError:
            continue  # the X1/Y1/Z1 line or stray text
        rows.append(fields)
    if not rows:
        raise ImportFailed(f"{path}: TRC has no data rows")
    data = np.full((len(rows), len(names), 3), np.nan)
    times = np.full(len(rows), np.nan)
    try:
        for r, fields in enumerate(rows):
            times[r] = _float(fields[1]) if len(fields) > 1 else math.nan
            for m, (_, col) in enumerate(names):
                for k in range(3):
                    if col + k < len(fields):
                        data[r, m, k] = _float(fields[col + k])
    except ValueError as err:
        raise ImportFailed(f"{path}: bad number in data row {r + 1}: {err}") from None
    data *= scale
    if up == "y":
        data = y_up_to_z_up(data)
    t0 = times[0] if math.isfinite(times[0]) else 0.0
    trial = Trial(path, [n for n, _ in names], rate, _seconds_ns(t0), data)
    trial.subject_id = path.stem.split("_")[0] or path.stem
    mot = grf if grf is not None else _find_mot(path)
    if mot is None:
        return trial
    trial.foot_loads = read_mot(mot, up)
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


def read_mot(path: Path, up: str = "y") -> dict[Foot, tuple[np.ndarray, np.ndarray]]:
    """Per-foot vertical ground reaction (stamps ns, N) from an OpenSim .mot/.sto GRF file."""
    try:
        lines = path.read_text(errors="replace").splitlines()
    except OSError as err:
        raise ImportFailed(f"{path}: cannot read ({err.strerror or err})") from None
    try:
        end = next(i for i, line in enumerate(lines) if line.strip().lower() == "endheader")
    except StopIteration:
        raise ImportFailed(f"{path}: not an OpenSim .mot file (no 'endheader' line)") from None
    cols = [c.strip() for c in lines[end + 1].split("\t")] if end + 1 < len(lines) else []
    if not cols or cols[0].lower() != "time":
        raise ImportFailed(f"{path}: .mot column header must start with 'time'")
    rows = []
    for n, line in enumerate(lines[end + 2:], start=end + 3):
        if not line.strip():
            continue
        try:
            rows.append([_float(v) for v in line.split("\t")[:len(cols)]])
        except ValueError:
            raise ImportFailed(f"{path}: bad number on line {n}") from None
    if not rows:
        raise ImportFailed(f"{path}: .mot has no data rows")
    width = len(cols)
    table = np.array([r + [math.nan] * (width - len(r)) for r in rows], dtype=float)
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
               grf: Path | None = None, trc_up: str = "y", quiet: bool = False) -> dict[str, Any]:
    """Import ``file`` into the bag ``out`` (+ ``out.yaml``); returns a summary. Raises BallisticError."""
    if not file.exists():
        raise ImportFailed(f"{file}: no such file")
    if storage not in ("mcap", "sqlite3"):
        raise ImportFailed(f"--storage: expected mcap or sqlite3, got {storage!r}")
    yaml_path = params_path(out)
    if (out.exists() or yaml_path.exists()) and not force:
        raise ImportFailed(f"{out if out.exists() else yaml_path} exists (pass --force to replace it)")
    suffix = file.suffix.lower()
    if suffix == ".c3d":
        trial = read_c3d(file)
    elif suffix == ".trc":
        trial = read_trc(file, grf, trc_up)
    else:
        raise ImportFailed(f"{file}: unknown file type {file.suffix or '(none)'} (expected .c3d or .trc)")
    if mass is not None:
        trial.mass_kg = mass
    if height is not None:
        trial.height_m = height
    if not trial.mass_kg or not trial.height_m:
        what = " and ".join(w for w, v in (("mass", trial.mass_kg), ("height", trial.height_m)) if not v)
        raise ImportFailed(f"{file.name} has no subject {what}: pass --mass KG --height M")
    name = choose_marker_set(trial, marker_set)
    names, _ = needed_markers(name)
    absent = [m for m in names if m not in trial.labels]
    warnings: list[str] = list(trial.notes)
    if absent:
        warnings.append(f"markers {', '.join(absent)} of {name} are not in the file (not needed; sent as NaN)")
    contacts: list[Contact] = []
    if trial.plates:
        contacts = plate_contacts(trial, foot_landmarks(trial, name))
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
                  f"# Bag: {out.name} ({storage}); marker set {name}; events.source {source}.\n")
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
            "events_source": source, "params": yaml_path, "warnings": warnings}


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
    return p


def main(argv: Iterable[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(list(argv) if argv is not None else None)
    for key, lo, hi in (("mass", 1.0, 500.0), ("height", 0.5, 2.5)):
        v = getattr(args, key)
        if v is not None and not (math.isfinite(v) and lo <= v <= hi):
            print(f"{PROG}: error: --{key} must be in {lo:g}-{hi:g}, got {v:g}", file=sys.stderr)
            return 2
    try:
        summary = run_import(args.file, args.output, args.marker_set, args.storage, args.mass, args.height,
                             args.force, args.grf, args.trc_up)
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
