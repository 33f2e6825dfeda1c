"""Joint-centre regressions (core/regressions.py): Davis (1991) hip as in Plug-in Gait, Harrington (2007),
the Plug-in Gait chord function for knee and ankle, the lower-body HAT top and the affine landmark."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from ballistic_ros.core import regressions as R
from ballistic_ros.core.config import load_config
from ballistic_ros.core.errors import ConfigError
from ballistic_ros.core.segments import SegmentModel

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
PIG = DATA / "btkdata_pig"

# An upright pelvis aligned with the lab: X forward, Y left, Z up; mid-ASIS at (0, 0, 1).
LASI = np.array([0.0, 0.12, 1.0])
RASI = np.array([0.0, -0.12, 1.0])
LPSI = np.array([-0.15, 0.05, 1.0])
RPSI = np.array([-0.15, -0.05, 1.0])
CTX = {"leg_length_l_m": 0.90, "leg_length_r_m": 0.90, "inter_asis_m": 0.24, "marker_diameter_m": 0.014}


def test_davis_hip_hand_computed() -> None:
    # Hand computation (Davis 1991 with Plug-in Gait's angles), lengths in m:
    #   C     = 0.115 * 0.90 - 0.0153                       = 0.0882
    #   X_dis = 0.1288 * 0.90 - 0.04856 (no measured value)  = 0.06736;  + marker radius 0.007 = 0.07436
    #   cos(0.5) = 0.8775826, sin(0.5) = 0.4794255, cos(0.314) = 0.9511057, sin(0.314) = 0.3088655
    #   x = C cos(0.5) sin(0.314) - 0.07436 cos(0.314) = 0.0239071 - 0.0707242 = -0.0468172
    #   y = 0.24 / 2 - C sin(0.5)                      = 0.12 - 0.0422853     =  0.0777147 (left +)
    #   z = -C cos(0.5) cos(0.314) - 0.07436 sin(0.314) = -0.0736182 - 0.0229672 = -0.0965855
    left = R.davis_hip([LASI, RASI, LPSI, RPSI, "left"], CTX)
    right = R.davis_hip([LASI, RASI, LPSI, RPSI, "right"], CTX)
    np.testing.assert_allclose(left, [-0.0468172, 0.0777147, 1.0 - 0.0965855], atol=2e-7)
    np.testing.assert_allclose(right, [-0.0468172, -0.0777147, 1.0 - 0.0965855], atol=2e-7)


def test_davis_hip_uses_measured_values_and_markers() -> None:
    ctx = dict(CTX, asis_trochanter_l_m=0.08)
    left = R.davis_hip([LASI, RASI, LPSI, RPSI, "left"], ctx)
    c = 0.115 * 0.9 - 0.0153
    xd = 0.08 + 0.007
    expect = [c * math.cos(0.5) * math.sin(0.314) - xd * math.cos(0.314), 0.12 - c * math.sin(0.5),
              1.0 - c * math.cos(0.5) * math.cos(0.314) - xd * math.sin(0.314)]
    np.testing.assert_allclose(left, expect, atol=1e-12)
    # No measured inter-ASIS distance: |LASI - RASI| of the frame (0.24 here) gives the same result.
    no_ia = {k: v for k, v in CTX.items() if k != "inter_asis_m"}
    np.testing.assert_allclose(R.davis_hip([LASI, RASI, LPSI, RPSI, "left"], no_ia),
                               R.davis_hip([LASI, RASI, LPSI, RPSI, "left"], CTX), atol=1e-12)


def test_davis_hip_is_rigid_and_vectorised() -> None:
    rng = np.random.default_rng(3)
    angle = 0.7
    rot = np.array([[math.cos(angle), -math.sin(angle), 0], [math.sin(angle), math.cos(angle), 0], [0, 0, 1]])
    shift = np.array([1.5, -2.0, 0.03])
    moved = [p @ rot.T + shift for p in (LASI, RASI, LPSI, RPSI)]
    expect = R.davis_hip([LASI, RASI, LPSI, RPSI, "left"], CTX) @ rot.T + shift
    np.testing.assert_allclose(R.davis_hip(moved + ["left"], CTX), expect, atol=1e-12)
    batch = [np.stack([p, p + rng.normal(0, 1e-3, 3), np.full(3, np.nan)]) for p in (LASI, RASI, LPSI, RPSI)]
    out = R.davis_hip(batch + ["left"], CTX)
    assert out.shape == (3, 3) and np.all(np.isfinite(out[:2])) and np.all(np.isnan(out[2]))


def test_harrington_hand_computed_and_fallback() -> None:
    # PW = 0.24, PD = |mid-ASIS - mid-PSIS| = 0.15 (m); Harrington (2007): x = -0.24 PD - 0.0099,
    # superior = -0.30 PW - 0.0109, lateral = 0.33 PW + 0.0073.
    left = R.harrington_hip([LASI, RASI, LPSI, RPSI, "left"], {})
    np.testing.assert_allclose(left, [-0.24 * 0.15 - 0.0099, 0.33 * 0.24 + 0.0073, 1.0 - 0.30 * 0.24 - 0.0109],
                               atol=1e-12)
    # davis_hip without leg lengths falls back to Harrington (documented).
    np.testing.assert_allclose(R.davis_hip([LASI, RASI, LPSI, RPSI, "left"], {}), left, atol=1e-12)


def test_chord_function_geometry() -> None:
    hip = np.array([0.0, 0.08, 0.95])
    kne = np.array([0.02, 0.14, 0.50])
    thi = np.array([0.06, 0.17, 0.72])     # wand: lateral (and a little anterior)
    delta = 0.05 + 0.007
    j = R.chord(hip, thi, kne, delta)
    assert abs(np.linalg.norm(j - kne) - delta) < 1e-12
    assert abs((hip - j) @ (kne - j)) < 1e-12                     # right angle at the joint centre
    normal = np.cross(thi - kne, hip - kne)
    assert abs((j - kne) @ normal) < 1e-12                        # in the plane of hip, wand and marker
    assert j[1] < kne[1]                                          # medial of the lateral marker
    ctx = {"knee_width_l_m": 0.10, "marker_diameter_m": 0.014}
    np.testing.assert_allclose(R.pig_knee([hip, thi, kne, "left"], ctx), j, atol=1e-12)


def test_trunk_top_and_affine() -> None:
    mid = np.array([0.3, 0.1, 0.9])
    np.testing.assert_allclose(R.trunk_top([mid], {"trunk_length_m": 0.5}), mid + [0, 0, 0.5])
    np.testing.assert_allclose(R.trunk_top([mid], {"leg_length_l_m": 0.9, "leg_length_r_m": 0.9}),
                               mid + [0, 0, 0.575 * 0.9])
    np.testing.assert_allclose(R.trunk_top([mid], {}), mid + [0, 0, 0.52])
    p = [np.array(v, dtype=float) for v in ([0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1])]
    np.testing.assert_allclose(R.affine(p + [0.2, 0.3, 0.1], {}), [0.3, 0.1, 0.4])
    with pytest.raises(ConfigError):
        R.affine(p + [0.2, 0.3], {})
    with pytest.raises(ConfigError):
        R.davis_hip([LASI, RASI, LPSI, RPSI, "up"], CTX)


@pytest.mark.parametrize("name", ["plug_in_gait", "plug_in_gait_lower", "opensim_gait2354"])
def test_marker_sets_load(name: str) -> None:
    cfg = load_config([], {"marker_set": name, "body_mass_kg": 70.0, "height_m": 1.75})
    assert cfg.markers.name == name
    assert ("hat",) == cfg.markers.approximations if name == "plug_in_gait_lower" else not cfg.markers.approximations


def _pig_vs_vicon(name: str) -> dict[str, float]:
    ezc3d = pytest.importorskip("ezc3d")
    c = ezc3d.c3d(str(PIG / name))
    labels = c["parameters"]["POINT"]["LABELS"]["value"]
    pts = c["data"]["points"][:3] / 1000.0
    proc = {k: float(v["value"][0]) for k, v in c["parameters"]["PROCESSING"].items() if not k.startswith("__")}
    keys = {"LLegLength": "leg_length_l_m", "RLegLength": "leg_length_r_m", "InterAsisDistance": "inter_asis_m",
            "LAsisTrocanterDistance": "asis_trochanter_l_m", "RAsisTrocanterDistance": "asis_trochanter_r_m",
            "LKneeWidth": "knee_width_l_m", "RKneeWidth": "knee_width_r_m",
            "LAnkleWidth": "ankle_width_l_m", "RAnkleWidth": "ankle_width_r_m"}
    overrides = {f"subject_measurements.{v}": proc[k] / 1000.0 for k, v in keys.items()}
    lower = "Motion3" in name
    cfg = load_config([], {"marker_set": "plug_in_gait_lower" if lower else "plug_in_gait",
                           "body_mass_kg": proc["Bodymass"], "height_m": proc["Height"] / 1000.0, **overrides})
    xyz = np.stack([pts[:, labels.index(m)].T for m in cfg.markers.markers], axis=1)
    _, _, joints = SegmentModel(cfg).compute(xyz)
    g = {n: pts[:, labels.index(n)].T for n in ("LFEP", "RFEP", "LFEO", "RFEO", "LTIO", "RTIO")}
    err = {
        "hip_l": joints[:, 0] - g["LFEP"], "hip_r": joints[:, 5] - g["RFEP"],   # PiG femur P point = HJC
        "knee_l": joints[:, 1] - g["LFEO"], "knee_r": joints[:, 6] - g["RFEO"],  # femur origin = KJC
        "ankle_l": joints[:, 2] - g["LTIO"], "ankle_r": joints[:, 7] - g["RTIO"],  # tibia origin = AJC
    }
    return {k: float(np.nanmax(np.linalg.norm(v, axis=1))) for k, v in err.items()}


@pytest.mark.parametrize("name", ["PiG_Motion-FlatFoot-One.c3d", "PiG_Motion-FlatFoot-Full.c3d",
                                  "PiG_Motion-FlatFoot-Hole.c3d", "PiG_Motion3_FF.c3d"])
def test_joint_centres_match_vicon_plug_in_gait(name: str) -> None:
    if not PIG.is_dir():
        pytest.skip(f"shared data not found at {PIG}")
    worst = _pig_vs_vicon(name)
    print(f"\n{name}: max |ours - Vicon| (mm): " + ", ".join(f"{k} {v * 1000:.2f}" for k, v in worst.items()))
    assert max(worst.values()) < 0.002  # within 2 mm of Vicon's own joint centres, every frame
