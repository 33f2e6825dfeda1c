"""Contract v2 kinematics of a step on synthetic walks with exact truth: any heading, curved paths,
treadmills (issue: verdicts a gait scientist can trust, parts 1 and 3).

The walks come from core/synthetic.py (a straight walk along +x, ground truth per step). A rotated lab, a
path bent into an arc and a treadmill are made from it by moving the markers only; the loads, and so the
events, are those of the straight walk.
"""
from __future__ import annotations

import numpy as np
import pytest

from ballistic_ros.core.config import load_config
from ballistic_ros.core.pipeline import run_pipeline
from ballistic_ros.core.records import NS_PER_S
from ballistic_ros.core.synthetic import SyntheticGait, generate_gait

#: |E| below which a verdict may honestly go either way on these walks (the truth's own interpolation).
CLEAR_ENERGY = 0.05


@pytest.fixture(scope="module")
def gait() -> SyntheticGait:
    return generate_gait(seed=3, n_steps=12)


def _steps(g: SyntheticGait, markers: np.ndarray, **params: object) -> dict[int, object]:
    cfg = load_config(overrides={**g.params, **params})
    result = run_pipeline(cfg, g.marker_stamps_ns, markers, g.load_items)
    return {round(s.toe_off_ns / 1e7): s for s in result.steps}  # keyed by toe-off time (10 ms bins)


def _rotated(markers: np.ndarray, degrees: float) -> np.ndarray:
    c, s = np.cos(np.radians(degrees)), np.sin(np.radians(degrees))
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return markers @ rot.T


def test_the_same_gait_at_any_heading_gives_the_same_energies(gait: SyntheticGait) -> None:
    by_heading = {deg: _steps(gait, _rotated(gait.markers, deg)) for deg in (0.0, 20.0, 45.0, 135.0, 200.0)}
    base = by_heading[0.0]
    assert len(base) == len(gait.steps)
    for deg, steps in by_heading.items():
        assert steps.keys() == base.keys(), deg
        for key, s in steps.items():
            assert abs(s.energy - base[key].energy) <= 0.002, (deg, s, base[key])
            assert abs((s.heading_deg - deg + 180.0) % 360.0 - 180.0) < 1.0, (deg, s.heading_deg)
            assert s.holds == base[key].holds


def _bent(markers: np.ndarray, radius: float, line_y: float) -> np.ndarray:
    """The straight walk along +x bent into an arc of ``radius`` turning left: progression s -> arc length
    s, the lateral offset n from the walking line (the COM's path, y = ``line_y``) kept perpendicular to
    the path (a point on the walking line stays on the arc at its own speed)."""
    s, n, z = markers[..., 0], markers[..., 1] - line_y, markers[..., 2]
    s0 = np.nanmin(s)
    phi = (s - s0) / radius
    out = np.empty_like(markers)
    out[..., 0] = (radius - n) * np.sin(phi)
    out[..., 1] = radius - (radius - n) * np.cos(phi)
    out[..., 2] = z
    return out


def test_a_walk_turning_90_degrees_gets_every_verdict_right(gait: SyntheticGait) -> None:
    com_s = gait.com[:, 0]
    path = float(np.nanmax(com_s) - np.nanmin(com_s))
    toe_offs_s = sorted(t.toe_off_ns for t in gait.steps)
    # the heading turns by 90 degrees between the first and the last step's toe-offs (>= 10 steps)
    assert len(toe_offs_s) >= 10
    radius = path / (np.pi / 2)
    steps = _steps(gait, _bent(gait.markers, radius, float(np.nanmean(gait.com[:, 1]))))
    truth = {round(t.toe_off_ns / 1e7): t for t in gait.steps}
    assert steps.keys() == truth.keys()
    headings = [steps[k].heading_deg for k in sorted(steps)]
    assert max(headings) - min(headings) > 60.0  # the path really turns
    for key, t in truth.items():
        s = steps[key]
        assert abs(s.energy - t.energy) <= 0.02, (s, t)
        if abs(t.energy) >= CLEAR_ENERGY:
            assert s.holds == t.holds, (s, t)


@pytest.mark.parametrize("belt", [1.0, 1.3])
def test_a_treadmill_walk_gives_the_overground_verdicts(gait: SyntheticGait, belt: float) -> None:
    """The same gait on a belt at 1.0-1.3 m/s: every marker moves backwards with the belt, so the stance
    ankle moves backwards in the lab and the lab COM nearly stands still."""
    t = (gait.marker_stamps_ns - gait.marker_stamps_ns[0]) / NS_PER_S
    on_belt = gait.markers.copy()
    on_belt[..., 0] -= belt * t[:, None]
    over = _steps(gait, gait.markers)
    tread = _steps(gait, on_belt, treadmill_belt_speed_mps=belt)
    assert tread.keys() == over.keys() and len(over) == len(gait.steps)
    for key, s in tread.items():
        assert abs(s.energy - over[key].energy) <= 0.01, (s, over[key])
        assert s.holds == over[key].holds
    assert not any(s.flags for s in tread.values())
    # without the belt speed the lab COM velocity is no ground velocity: every step says so
    cfg = load_config(overrides=gait.params)
    result = run_pipeline(cfg, gait.marker_stamps_ns, on_belt, gait.load_items)
    assert result.steps and all("stance_foot_backwards" in s.flags for s in result.steps)
    assert any("treadmill_belt_speed_mps" in i.message for i in result.issues)
    assert not any("stance_foot_backwards" in s.flags for s in over.values())


@pytest.mark.parametrize("deg", [20.0, 200.0])
def test_kinematic_events_take_the_same_heading_definition(gait: SyntheticGait, deg: float) -> None:
    """progression_axis as a heading in degrees fixes the direction for the kinematic event detector and the
    checker alike: the same events and energies as with the direction detected from the motion."""
    markers = _rotated(gait.markers, deg)
    cfg_detect = load_config(overrides={**gait.params, "events.source": "kinematic"})
    cfg_fixed = load_config(overrides={**gait.params, "events.source": "kinematic", "progression_axis": deg})
    a = run_pipeline(cfg_detect, gait.marker_stamps_ns, markers, gait.load_items)
    b = run_pipeline(cfg_fixed, gait.marker_stamps_ns, markers, gait.load_items)
    assert len(a.steps) >= len(gait.steps) - 2 and len(b.steps) == len(a.steps)
    assert [e.stamp_ns for e in b.events] == pytest.approx([e.stamp_ns for e in a.events], abs=2e6)
    for s, t in zip(a.steps, b.steps):
        assert abs(s.energy - t.energy) <= 0.002
        assert "kinematic_events" in t.flags.split(";")
