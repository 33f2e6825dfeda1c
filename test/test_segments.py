"""SegmentModel (core/segments.py): segment and whole-body COM against hand computation."""
from __future__ import annotations

import numpy as np
import pytest

from ballistic_ros.core.anthropometry import hat_com_fraction_de_leva
from ballistic_ros.core.config import load_config
from ballistic_ros.core.records import JOINT_NAMES, NS_PER_S, SEGMENT_NAMES
from ballistic_ros.core.segments import SegmentModel, axis_to_quaternion, clean_markers

# A quiet standing posture facing +x (m), placed by hand: slightly asymmetric (right knee
# a little more flexed and forward, right foot a little ahead) so that no symmetry hides
# a mistake. Order: sagittal14.
POSTURE = {
    "L_EAR": (0.010, 0.075, 1.640), "L_SHO": (0.000, 0.190, 1.430), "L_GTR": (0.000, 0.090, 0.920),
    "L_KNE": (0.020, 0.090, 0.490), "L_ANK": (0.000, 0.090, 0.070), "L_HEE": (-0.060, 0.090, 0.030),
    "L_TOE": (0.140, 0.090, 0.020),
    "R_EAR": (0.010, -0.075, 1.640), "R_SHO": (0.010, -0.190, 1.432), "R_GTR": (0.005, -0.090, 0.918),
    "R_KNE": (0.040, -0.090, 0.495), "R_ANK": (0.030, -0.090, 0.070), "R_HEE": (-0.030, -0.090, 0.030),
    "R_TOE": (0.170, -0.090, 0.020),
}

# de Leva (1996) Table 4, male: mass in % of body mass, COM in % of the segment from its
# proximal end. HAT = head + trunk + 2 x (upper arm + forearm + hand), COM at 0.641 of
# mid-hip -> mid-shoulder (the package's documented HAT fraction).
MASS_PCT = {"head": 6.94, "trunk": 43.46, "upper_arm": 2.71, "forearm": 1.62, "hand": 0.61,
            "thigh": 14.16, "shank": 4.33, "foot": 1.37}
COM_PCT = {"thigh": 40.95, "shank": 44.59, "foot": 44.15}
# The HAT fraction (0.641 for men) is checked against its hand derivation in test_anthropometry.py.
HAT_FRACTION = hat_com_fraction_de_leva("male")


def _cfg(**kw: object):
    return load_config(overrides={"body_mass_kg": 70.0, "height_m": 1.75, **kw})


def _markers(cfg) -> np.ndarray:
    return np.array([POSTURE[m] for m in cfg.markers.markers], dtype=float)


def _hand_com() -> tuple[dict[str, np.ndarray], np.ndarray]:
    p = {k: np.array(v) for k, v in POSTURE.items()}
    mid_hip = (p["L_GTR"] + p["R_GTR"]) / 2
    mid_sho = (p["L_SHO"] + p["R_SHO"]) / 2
    seg = {"hat": mid_hip + HAT_FRACTION * (mid_sho - mid_hip)}
    for s, pre in (("l", "L_"), ("r", "R_")):
        seg[f"thigh_{s}"] = p[pre + "GTR"] + COM_PCT["thigh"] / 100 * (p[pre + "KNE"] - p[pre + "GTR"])
        seg[f"shank_{s}"] = p[pre + "KNE"] + COM_PCT["shank"] / 100 * (p[pre + "ANK"] - p[pre + "KNE"])
        seg[f"foot_{s}"] = p[pre + "HEE"] + COM_PCT["foot"] / 100 * (p[pre + "TOE"] - p[pre + "HEE"])
    hat_pct = MASS_PCT["head"] + MASS_PCT["trunk"] + 2 * (MASS_PCT["upper_arm"] + MASS_PCT["forearm"]
                                                           + MASS_PCT["hand"])
    mass = {"hat": hat_pct}
    for s in ("l", "r"):
        for part in ("thigh", "shank", "foot"):
            mass[f"{part}_{s}"] = MASS_PCT[part]
    total = sum(mass.values())
    assert total == pytest.approx(100.0, abs=1e-9)
    com = sum(mass[k] * seg[k] for k in seg) / total
    return seg, com


def test_standing_posture_com_by_hand() -> None:
    cfg = _cfg()
    model = SegmentModel(cfg)
    seg_com, seg_axis, joints = model.compute(_markers(cfg))
    seg, com = _hand_com()
    for i, name in enumerate(SEGMENT_NAMES):
        np.testing.assert_allclose(seg_com[i], seg[name], atol=1e-12, err_msg=name)
    np.testing.assert_allclose(model.body_com(seg_com), com, atol=1e-9)
    # a standing COM: between the feet, about 0.55 of the height above the floor
    assert 0.9 < com[2] < 1.1 and abs(com[1]) < 0.01
    # body mass distribution: segment masses in kg sum to the body mass
    assert model.masses.sum() == pytest.approx(70.0, abs=1e-9)
    np.testing.assert_allclose(model.masses[SEGMENT_NAMES.index("thigh_l")], 0.1416 * 70.0, atol=1e-12)
    # joints: hip, knee, ankle markers of the sagittal set
    np.testing.assert_allclose(joints[JOINT_NAMES.index("hip_l")], POSTURE["L_GTR"])
    np.testing.assert_allclose(joints[JOINT_NAMES.index("knee_r")], POSTURE["R_KNE"])
    np.testing.assert_allclose(joints[JOINT_NAMES.index("ankle_r")], POSTURE["R_ANK"])
    # axes point up the body and forward along the foot
    assert seg_axis[SEGMENT_NAMES.index("hat"), 2] > 0.99
    assert seg_axis[SEGMENT_NAMES.index("shank_l"), 2] > 0.99
    assert seg_axis[SEGMENT_NAMES.index("foot_r"), 0] > 0.99
    np.testing.assert_allclose(np.linalg.norm(seg_axis, axis=1), 1.0, atol=1e-12)


def test_frame_record_matches_compute() -> None:
    cfg = _cfg()
    model = SegmentModel(cfg)
    frame, issues = model.frame(3 * NS_PER_S, _markers(cfg))
    seg_com, seg_axis, joints = model.compute(_markers(cfg))
    assert frame.stamp_ns == 3 * NS_PER_S and not issues and frame.missing == ()
    np.testing.assert_array_equal(frame.seg_com, seg_com)
    np.testing.assert_array_equal(frame.joints, joints)


def _rotation_z(quarter_turns: int) -> np.ndarray:
    c, s = [(1, 0), (0, 1), (-1, 0), (0, -1)][quarter_turns % 4]
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@pytest.mark.parametrize("turns", [1, 2, 3])
def test_segment_maths_does_not_depend_on_the_walking_direction(turns: int) -> None:
    """Walking along -x, +y or -y: the same posture rotated about z (and moved) gives the
    rotated (and moved) segment COMs, axes, joints and whole-body COM."""
    cfg = _cfg()
    model = SegmentModel(cfg)
    rng = np.random.default_rng(turns)
    xyz = _markers(cfg) + rng.normal(0.0, 0.02, (14, 3))     # not a symmetric posture
    R = _rotation_z(turns)
    shift = np.array([2.5, -1.25, 0.0])
    xyz_r = xyz @ R.T + shift
    a_com, a_axis, a_joints = model.compute(xyz)
    b_com, b_axis, b_joints = model.compute(xyz_r)
    np.testing.assert_allclose(b_com, a_com @ R.T + shift, atol=1e-12)
    np.testing.assert_allclose(b_axis, a_axis @ R.T, atol=1e-12)
    np.testing.assert_allclose(b_joints, a_joints @ R.T + shift, atol=1e-12)
    np.testing.assert_allclose(model.body_com(b_com), model.body_com(a_com) @ R.T + shift, atol=1e-12)
    # the vertical axis is untouched: heights equal exactly
    np.testing.assert_array_equal(b_com[:, 2], a_com[:, 2])


def test_vectorised_over_frames_equals_one_by_one() -> None:
    cfg = _cfg()
    model = SegmentModel(cfg)
    rng = np.random.default_rng(4)
    frames = _markers(cfg)[None] + rng.normal(0.0, 0.03, (20, 14, 3))
    seg_com, _, _ = model.compute(frames)
    one = np.stack([model.compute(f)[0] for f in frames])
    np.testing.assert_allclose(seg_com, one, atol=1e-15)
    np.testing.assert_allclose(model.body_com(seg_com), np.stack([model.body_com(c) for c in one]), atol=1e-15)


def test_missing_marker_invalidates_only_its_segments() -> None:
    cfg = _cfg()
    model = SegmentModel(cfg)
    xyz = _markers(cfg)
    xyz[cfg.markers.markers.index("R_TOE")] = 0.0        # an occluded marker sent as (0, 0, 0)
    seg_com, _, _ = model.compute(xyz)
    bad = ~np.all(np.isfinite(seg_com), axis=1)
    assert [SEGMENT_NAMES[i] for i in np.nonzero(bad)[0]] == ["foot_r"]
    assert np.all(np.isnan(model.body_com(seg_com)))
    assert np.isnan(clean_markers(xyz)[cfg.markers.markers.index("R_TOE")]).all()


def test_axis_quaternion_rotates_z_onto_the_axis() -> None:
    axes = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0],
                     [0.6, 0.0, 0.8]])
    q = axis_to_quaternion(axes)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-12)
    for a, (x, y, z, w) in zip(axes, q):
        # rotate (0, 0, 1) by q
        v = np.array([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])
        np.testing.assert_allclose(v, a, atol=1e-12)


@pytest.mark.parametrize("marker_set", ["sagittal14", "plug_in_gait", "plug_in_gait_lower", "opensim_gait2354"])
def test_evaluate_array_rows_are_the_evaluated_points(marker_set: str) -> None:
    """MarkerSet.evaluate_array (what SegmentModel gathers from) holds, row slots[name], exactly the point
    the expression defines (evaluated one by one here, with the registered functions); aliases share a row."""
    from ballistic_ros.core.markerset import _FUNCTIONS
    cfg = _cfg(marker_set=marker_set)
    ms = cfg.markers
    rng = np.random.default_rng(5)
    xyz = rng.normal(size=(4, len(ms.markers), 3)) + np.array([0.0, 0.0, 1.0])
    xyz[1, 0] = np.nan                     # a missing marker propagates as NaN
    rows = ms.evaluate_array(xyz, cfg.subject_measurements)
    want: dict[str, np.ndarray] = {m: xyz[:, i] for i, m in enumerate(ms.markers)}
    for name in ms._order:
        ex = ms._parsed[name]
        if ex.func is None:
            want[name] = want[ex.args[0]]
            assert ms.slots[name] == ms.slots[ex.args[0]]
            continue
        args = [a if isinstance(a, float) else (a if (a in ms.words and a not in want) else want[a]) for a in ex.args]
        want[name] = _FUNCTIONS[ex.func](args, cfg.subject_measurements)
    assert set(ms.slots) == set(want)
    for name, value in want.items():
        np.testing.assert_array_equal(rows[:, ms.slots[name]], value, err_msg=name)
    assert set(ms.evaluate(xyz, cfg.subject_measurements)) == set(want)


@pytest.mark.parametrize("count", [2, 3, 4])
def test_mean_point_equals_numpy_mean_bit_for_bit(count: int) -> None:
    from ballistic_ros.core.markerset import _FUNCTIONS
    rng = np.random.default_rng(count)
    pts = [rng.normal(size=(50, 3)) * 10.0 ** rng.integers(-3, 3) for _ in range(count)]
    np.testing.assert_array_equal(_FUNCTIONS["mean"](pts, {}), np.mean(np.stack(pts), axis=0))


def test_coincident_segment_ends_give_nan_axes_not_warnings() -> None:
    """A segment whose two ends coincide (or whose length underflows) has a NaN axis, its COM stays the
    point, the other segments are untouched, and a batch mixing such frames equals frame-by-frame.
    (The geometry itself: the plausibility gates, which would call such a segment missing, are off.)"""
    cfg = _cfg(**{"plausibility.body_checks": False, "plausibility.max_marker_speed_mps": 0.0})
    model = SegmentModel(cfg)
    names = cfg.markers.markers
    base = _markers(cfg)
    good, _ = model.frame(0, base)
    same = base.copy()
    same[names.index("L_KNE")] = same[names.index("L_GTR")]          # thigh_l: hip == knee
    tiny = base.copy()
    tiny[names.index("R_KNE")] = (0.0, 0.2, 0.5)
    tiny[names.index("R_ANK")] = (1e-170, 0.2, 0.5)   # shank_r: ends differ, but the squared length underflows
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        frames = [model.frame(i * 10_000_000, x)[0] for i, x in enumerate((base, same, tiny, base))]
        batch = SegmentModel(cfg).batch([i * 10_000_000 for i in range(4)], np.stack([base, same, tiny, base]))
    thigh, shank = SEGMENT_NAMES.index("thigh_l"), SEGMENT_NAMES.index("shank_r")
    assert np.isnan(frames[1].seg_axis[thigh]).all() and np.isnan(frames[2].seg_axis[shank]).all()
    np.testing.assert_array_equal(frames[1].seg_com[thigh], base[names.index("L_GTR")])
    others = [k for k, name in enumerate(SEGMENT_NAMES) if name not in ("thigh_l", "shank_l")]   # the knee moved
    np.testing.assert_array_equal(frames[1].seg_axis[others], good.seg_axis[others])
    for one, many in zip(frames, batch.frames):
        np.testing.assert_array_equal(one.seg_axis, many.seg_axis)
        np.testing.assert_array_equal(one.seg_com, many.seg_com)
