"""One configuration for every node and offline tool, from ROS 2 params-file YAML.

Resolution order (later wins): packaged config/ballistic.yaml -> the marker-set file named
by ``marker_set`` -> the user's params files -> explicit overrides (a node passes its ROS
parameters here). Parameters are flat dotted names, as ROS 2 stores them.
"""
from __future__ import annotations

import math
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping

import yaml

from .anthropometry import SegmentTable, make_table
from .errors import ConfigError
from . import regressions  # noqa: F401  (registers the marker-set regression functions)
from .markerset import MarkerSet
from .progression import parse_heading
from .records import Foot

_AXES = ("+x", "-x", "+y", "-y")
_EVENT_SOURCES = ("load", "kinematic", "reference", "auto")
#: Parameters a ROS node may carry that are not ours; accepted and ignored.
_FOREIGN_PREFIXES = ("use_sim_time", "qos_overrides.", "start_type_description_service")


def config_dir() -> Path:
    """The packaged config/ directory (source tree, colcon install or pip prefix)."""
    env = os.environ.get("BALLISTIC_CONFIG_DIR")
    candidates = [Path(env)] if env else []
    here = Path(__file__).resolve()
    candidates.append(here.parents[2] / "config")  # source tree / editable install
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    prefixes += [sys.prefix] + [str(p) for p in here.parents]
    candidates += [Path(p) / "share" / "ballistic_ros" / "config" for p in prefixes]
    for c in candidates:
        if (c / "ballistic.yaml").is_file():
            return c
    raise ConfigError("cannot find the packaged config/ballistic.yaml (set BALLISTIC_CONFIG_DIR)")


def flatten(tree: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested mapping -> dotted names, as ROS 2 parameters are named."""
    out: dict[str, Any] = {}
    for key, value in tree.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(flatten(value, name + "."))
        else:
            out[name] = value
    return out


def read_params_file(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Flat parameters of a ROS 2 params file ('/**' and every node section, in file order)."""
    p = Path(path)
    try:
        doc = yaml.safe_load(p.read_text())
    except FileNotFoundError:
        raise ConfigError(f"params file {p}: not found") from None
    except yaml.YAMLError as exc:
        line = getattr(getattr(exc, "problem_mark", None), "line", None)
        where = f" (line {line + 1})" if line is not None else ""
        raise ConfigError(f"params file {p}: not valid YAML{where}") from None
    if doc is None:
        return {}
    if not isinstance(doc, Mapping):
        raise ConfigError(f"params file {p}: expected '/**: ros__parameters: ...' at the top")
    flat: dict[str, Any] = {}
    for node, section in doc.items():
        if not isinstance(section, Mapping) or "ros__parameters" not in section:
            raise ConfigError(f"params file {p}: section {node!r} has no 'ros__parameters'")
        params = section["ros__parameters"] or {}
        if not isinstance(params, Mapping):
            raise ConfigError(f"params file {p}: {node}.ros__parameters must be a mapping")
        flat.update(flatten(params))
    return flat


@dataclass(frozen=True)
class EventConfig:
    """Load-event thresholds (fractions of body weight) and durations (s)."""
    source: str
    on_fraction: float
    off_fraction: float
    min_contact_s: float
    min_swing_s: float
    silence_s: float
    baseline_s: float
    kinematic_max_disagreement_s: float


@dataclass(frozen=True)
class Config:
    """Everything the core needs, validated. ``params`` keeps the flat resolved values."""
    subject_id: str
    body_mass_kg: float
    height_m: float
    markers: MarkerSet
    table: SegmentTable
    subject_measurements: Mapping[str, float]
    cutoff_hz: float
    lag_s: float
    max_interpolate_s: float
    marker_rate_hz: float
    events: EventConfig
    progression_axis: str | None
    gravity: float
    max_double_support_s: float
    topics: Mapping[str, Any]
    params: Mapping[str, Any] = field(default_factory=dict)

    @property
    def body_weight_n(self) -> float:
        """Body weight in N (mass times gravity)."""
        return self.body_mass_kg * self.gravity

    @property
    def foot_sensors(self) -> dict[Foot, list[str]]:
        """Load topics per foot (their loads are summed)."""
        return {"left": list(self.topics["load_left"]), "right": list(self.topics["load_right"])}


def _marker_set_file(name: str) -> Path:
    p = Path(name)
    if p.suffix in (".yaml", ".yml"):
        if not p.is_file():
            raise ConfigError(f"marker_set: file {p} not found")
        return p
    f = config_dir() / "markers" / f"{name}.yaml"
    if not f.is_file():
        known = sorted(q.stem for q in (config_dir() / "markers").glob("*.yaml"))
        raise ConfigError(f"marker_set: unknown marker set {name!r} (known: {', '.join(known)}; or a .yaml path)")
    return f


def _number(params: Mapping[str, Any], key: str, lo: float | None = None, hi: float | None = None,
            lo_open: bool = False) -> float:
    value = params.get(key)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(f"{key}: expected a number, got {value!r}")
    v = float(value)
    if lo is not None and (v < lo or (lo_open and v == lo)):
        raise ConfigError(f"{key}: expected {'>' if lo_open else '>='} {lo:g}, got {v:g}")
    if hi is not None and v > hi:
        raise ConfigError(f"{key}: expected <= {hi:g}, got {v:g}")
    return v


def _strings(params: Mapping[str, Any], key: str) -> list[str]:
    value = params.get(key)
    if isinstance(value, str):
        value = [value]
    if not isinstance(value, (list, tuple)) or not all(isinstance(v, str) for v in value):
        raise ConfigError(f"{key}: expected a list of strings, got {value!r}")
    return [v for v in value if v]


def _sub(params: Mapping[str, Any], prefix: str) -> dict[str, Any]:
    return {k[len(prefix):]: v for k, v in params.items() if k.startswith(prefix)}


def resolve(flat: Mapping[str, Any]) -> Config:
    """Validate resolved flat parameters into a Config (ConfigError names the parameter)."""
    p = dict(flat)
    mass = _number(p, "body_mass_kg")
    height = _number(p, "height_m")
    if mass <= 0:
        raise ConfigError("body_mass_kg: required, the subject's body mass in kg (> 0); "
                          "set it in a params file")
    if not 0.5 <= height <= 2.5:
        raise ConfigError(f"height_m: required, the subject's height in m (0.5-2.5), got {height:g}")
    names = _strings(p, "markers.names")
    points = {k: str(v) for k, v in _sub(p, "markers.points.").items()}
    segs: dict[str, list[str]] = {k: _strings(p, f"markers.segments.{k}") for k in _sub(p, "markers.segments.")}
    approx = _strings(p, "markers.approximations") if "markers.approximations" in p else []
    markers = MarkerSet.build(str(p.get("markers.set_name", p.get("marker_set", "custom"))),
                              names, points, segs, approx)
    table = make_table(str(p.get("anthropometry.table")), str(p.get("anthropometry.sex", "male")),
                       {k: float(v) for k, v in _sub(p, "anthropometry.mass_fraction.").items()},
                       {k: float(v) for k, v in _sub(p, "anthropometry.com_fraction.").items()})
    measurements = {k: float(v) for k, v in _sub(p, "subject_measurements.").items()}
    cutoff = _number(p, "filter.cutoff_hz", 0.0, lo_open=True)
    lag = _number(p, "filter.lag_s", 0.0, lo_open=True)
    gap = _number(p, "gaps.max_interpolate_s", 0.0)
    rate = _number(p, "marker_rate_hz", 0.0)
    source = str(p.get("events.source"))
    if source not in _EVENT_SOURCES:
        raise ConfigError(f"events.source: expected one of {', '.join(_EVENT_SOURCES)}, got {source!r}")
    on = _number(p, "events.on_fraction", 0.0, 1.0, lo_open=True)
    off = _number(p, "events.off_fraction", 0.0, 1.0, lo_open=True)
    if off > on:
        raise ConfigError(f"events.off_fraction: expected <= events.on_fraction ({on:g}), got {off:g}")
    events = EventConfig(source, on, off,
                         _number(p, "events.min_contact_s", 0.0), _number(p, "events.min_swing_s", 0.0),
                         _number(p, "events.silence_s", 0.0, lo_open=True),
                         _number(p, "events.baseline_s", 0.0, lo_open=True),
                         _number(p, "events.kinematic_max_disagreement_s", 0.0))
    raw_axis = p.get("progression_axis")
    axis = "" if raw_axis is None else str(raw_axis).strip()
    parse_heading(axis)  # a named axis or a heading in degrees (ConfigError otherwise)
    topics = {k: v for k, v in _sub(p, "topics.").items()}
    for foot in ("load_left", "load_right"):
        topics[foot] = _strings(p, f"topics.{foot}")
        if not topics[foot]:
            raise ConfigError(f"topics.{foot}: expected at least one load topic")
    if str(topics.get("markers_type")) not in ("pointcloud2", "marker_array"):
        raise ConfigError(f"topics.markers_type: expected pointcloud2 or marker_array, got {topics.get('markers_type')!r}")
    return Config(
        subject_id=str(p.get("subject_id", "subject")), body_mass_kg=mass, height_m=height,
        markers=markers, table=table, subject_measurements=measurements,
        cutoff_hz=cutoff, lag_s=lag, max_interpolate_s=gap, marker_rate_hz=rate, events=events,
        progression_axis=axis or None, gravity=_number(p, "gravity", 0.0, lo_open=True),
        max_double_support_s=_number(p, "max_double_support_s", 0.0, lo_open=True),
        topics=topics, params=p)


#: Parameters that were replaced, and what replaces them (refused with that line, not silently ignored).
_REPLACED = {"topics.joints": "the joint centres travel in topics.segment_frame (/ballistic/segment_frame), "
                              "one message per frame with the segment poses"}


def resolve_flat(params_files: Iterable[str | os.PathLike[str]] = (),
                 overrides: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The flat parameter dict after overlaying defaults, marker set, files and overrides."""
    base = read_params_file(config_dir() / "ballistic.yaml")
    user: dict[str, Any] = {}
    for f in params_files:
        user.update(read_params_file(f))
    user.update(overrides or {})
    known = set(base) | {"markers.set_name", "markers.names", "markers.approximations"}
    for key in user:
        if key in _REPLACED:
            raise ConfigError(f"{key}: no longer a parameter; {_REPLACED[key]}")
        if key in known or key.startswith(("markers.", "anthropometry.", "subject_measurements.", "topics."))\
                or key.startswith(_FOREIGN_PREFIXES):
            continue
        raise ConfigError(f"{key}: unknown parameter")
    set_name = str(user.get("marker_set", base["marker_set"]))
    flat = dict(base)
    flat.update(read_params_file(_marker_set_file(set_name)))
    if any(k.startswith("markers.names") for k in user):
        # A user-defined marker set replaces the packaged one entirely.
        flat = {k: v for k, v in flat.items() if not k.startswith("markers.")}
    flat.update(user)
    return flat


def load_config(params_files: Iterable[str | os.PathLike[str]] = (),
                overrides: Mapping[str, Any] | None = None) -> Config:
    """Resolve and validate the configuration from params files and overrides."""
    return resolve(resolve_flat(params_files, overrides))
