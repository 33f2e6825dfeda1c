"""Markers that cannot be true are caught (issue #11, core/plausibility.py through core/segments.py).

Faults from the campaign, each on a copy of bags/demo made here (the demo's own truth, bags/demo.truth.csv,
is the independent reference: the clean demo converts to it within 0.002 J/kg and 0.4 ms):
- one marker 10 m, 100 m or 100 km off for one frame; a 1e30 burst; PointCloud2 messages whose
  ``is_bigendian`` flag lies (little-endian data read as big-endian: garbage from 1e-38 to 1e38): no step
  may carry a garbage number, the steps away from the fault equal the truth, each fault is one warning per
  marker (or body measure) naming it and the numbers;
- the sliced conversion (SegmentModel.batch) equals the message-by-message one (SegmentModel.frame, what
  the live node runs) on every faulty bag, output for output;
- core level: batch == frame by frame under random faults; the speed gate's re-anchoring; the body
  checks; no false alarm on noisy 1 kHz markers or on the real lab trials in ../shared/data.
"""
from __future__ import annotations

import csv
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from ballistic_ros import bagio, bulk, convert, importer, wire
from ballistic_ros.core.config import load_config
from ballistic_ros.core.errors import ConfigError
from ballistic_ros.core.records import NS_PER_S, QualityIssue, Step, parse_time_ns
from ballistic_ros.core.segments import SegmentModel
from ballistic_ros.core.synthetic import generate_gait

REPO = Path(__file__).resolve().parents[1]
DEMO = REPO / "bags" / "demo"
DATA = REPO.parent / "shared" / "data"

MarkerFn = Callable[[int, np.ndarray], np.ndarray]
RawFn = Callable[[str, int, bytes], bytes]


# ------------------------------------------------------------------------------------------ helpers
def demo_copy(dst: Path, markers: MarkerFn | None = None, raw: RawFn | None = None) -> Path:
    """bags/demo rewritten to dst (and its params beside it): marker frame k through markers(k, xyz), or
    any message's bytes through raw(topic, k, bytes) (k: the marker frame count so far)."""
    with bagio.open_writer(dst, "mcap") as w:
        k = 0
        for topic, msgtype, log_ns, data in bagio.iter_raw(DEMO):
            w.add_topic(topic, msgtype)
            if raw is not None:
                data = raw(topic, k, data)
            elif markers is not None and topic == "/mocap/markers":
                stamp, _frame, xyz = bagio.decode_pointcloud_xyz(data)
                data = bagio.encode_pointcloud_xyz(stamp, markers(k, xyz.copy()))
            w.write(topic, log_ns, data)
            if topic == "/mocap/markers":
                k += 1
    shutil.copy(convert.params_beside(DEMO), convert.params_beside(dst))
    return dst


def truth() -> list[dict[str, str]]:
    with (REPO / "bags" / "demo.truth.csv").open(newline="") as f:
        return list(csv.DictReader(f))


def records(bag: Path) -> tuple[list[Step], list[QualityIssue]]:
    cfg = convert.load_bag_config(bag)
    out = list(convert.iter_records(bag, cfg))
    return [r for r in out if isinstance(r, Step)], [r for r in out if isinstance(r, QualityIssue)]


def assert_steps_true(steps: list[Step], tol_energy: float = 0.02, tol_x: float = 0.005) -> None:
    """Every step is a step of the truth (same toe-off within 2 ms, side) with its values."""
    rows = truth()
    for s in steps:
        row = min(rows, key=lambda r: abs(parse_time_ns(r["toe_off_time"]) - s.toe_off_ns))
        assert abs(parse_time_ns(row["toe_off_time"]) - s.toe_off_ns) < 2_000_000, s
        assert s.side == row["side"]
        assert abs(s.energy - float(row["energy"])) <= tol_energy, (s, row)
        assert abs(s.com_x - float(row["com_x"])) <= tol_x, (s, row)


def shifted(marker: int, dx: float, frames: range) -> MarkerFn:
    def f(k: int, xyz: np.ndarray) -> np.ndarray:
        if k in frames:
            xyz[marker, 0] += dx
        return xyz
    return f


def lying_cloud(frames: range) -> RawFn:
    """PointCloud2 frames whose is_bigendian flag is set on little-endian data."""
    ts = bagio.default_typestore()

    def f(topic: str, k: int, data: bytes) -> bytes:
        if topic != "/mocap/markers" or k not in frames:
            return data
        msg: Any = ts.deserialize_cdr(data, wire.POINTCLOUD2)
        msg.is_bigendian = True
        return bytes(ts.serialize_cdr(msg, wire.POINTCLOUD2))
    return f


L_ANK = 4   # sagittal14 order: L_EAR, L_SHO, L_GTR, L_KNE, L_ANK, ...
FRAME = 300  # 4.0 s into the demo, in the middle of a stance


def plausibility_issues(issues: list[QualityIssue]) -> list[QualityIssue]:
    return [q for q in issues if q.key.startswith("implausible:")]


# ----------------------------------------------------------------------------------- one marker off
@pytest.mark.parametrize("offset_m", [10.0, 100.0, 1e5])
def test_one_marker_off_for_one_frame(tmp_path: Path, offset_m: float) -> None:
    """Was: 10 m gave a verdict with an energy of -9.5 (or 47) J/kg and no warning; 100 m made the
    converter run for minutes; 100 km asked numpy for 405 GiB. Now: the sample is missing (bridged, one
    frame), every step equals the truth, one warning names the marker and the numbers."""
    bag = demo_copy(tmp_path / "bag", markers=shifted(L_ANK, offset_m, range(FRAME, FRAME + 1)))
    steps, issues = records(bag)
    assert len(steps) == len(truth())
    assert_steps_true(steps)
    found = plausibility_issues(issues)
    assert [q.key for q in found] == ["implausible:L_ANK"], found
    assert "L_ANK" in found[0].message and ("m/s" in found[0].message or "capture volume" in found[0].message)
    assert found[0].stamp_ns == parse_time_ns("4.0")


def test_burst_of_1e30(tmp_path: Path) -> None:
    """Every marker 1e30 for 0.1 s: was a verdict of energy ~1e60 live or an internal error offline. Now the
    frames are missing (a gap), the steps outside it equal the truth, one warning per marker."""
    def burst(k: int, xyz: np.ndarray) -> np.ndarray:
        if FRAME <= k < FRAME + 10:
            xyz[:] = 1e30
        return xyz
    bag = demo_copy(tmp_path / "bag", markers=burst)
    steps, issues = records(bag)
    assert len(steps) >= len(truth()) - 2
    assert_steps_true(steps)
    found = plausibility_issues(issues)
    assert sorted(q.key for q in found) == sorted(f"implausible:{m}" for m in load_config(
        [convert.params_beside(bag)]).markers.markers if not m.endswith("_EAR")), found   # needed markers
    assert all("capture volume" in q.message and "1e+30" in q.message for q in found)


@pytest.mark.parametrize("frames", [range(FRAME, FRAME + 100), range(0, 10_000)], ids=["1s", "all"])
def test_pointcloud_whose_bigendian_flag_lies(tmp_path: Path, frames: range) -> None:
    """The decoders read a cloud flagged big-endian as big-endian (as ROS does; tested below with a real
    big-endian cloud); little-endian data behind a lying flag is garbage, and the gates catch it: no
    verdict from it (energies up to 5e76 before), warnings; a bag that lies throughout has no step and
    says why."""
    bag = demo_copy(tmp_path / "bag", raw=lying_cloud(frames))
    steps, issues = records(bag)
    assert_steps_true(steps)
    assert plausibility_issues(issues)
    if len(frames) > 1000:
        assert steps == []
        note = [q for q in issues if q.key == "no_steps"]
        assert len(note) == 1 and "COM was invalid" in note[0].message, note
    else:
        assert len(steps) >= len(truth()) - 4
        # one warning per marker or measure and episode, not one per frame
        assert len(plausibility_issues(issues)) <= 40


def test_big_endian_cloud_is_decoded_honestly() -> None:
    """A PointCloud2 that really is big-endian (data and flag) decodes to its values, per message and in
    bulk: the decision for is_bigendian is to honour it (the contract's senders are little-endian)."""
    ts = bagio.default_typestore()
    T = ts.types
    xyz = np.array([[1.0, 2.0, 3.0], [0.25, -0.5, 1.5]], dtype=np.float64)
    fields = [T["sensor_msgs/msg/PointField"](name=c, offset=4 * i, datatype=7, count=1) for i, c in enumerate("xyz")]
    data = np.frombuffer(xyz.astype(">f4").tobytes(), np.uint8)
    msg = T[wire.POINTCLOUD2](header=wire.header(5, "mocap"), height=1, width=2, fields=fields, is_bigendian=True,
                              point_step=12, row_step=24, data=data, is_dense=True)
    raw = bytes(ts.serialize_cdr(msg, wire.POINTCLOUD2))
    np.testing.assert_array_equal(wire.decode_pointcloud_xyz(raw)[2], xyz)
    _stamps, many, bad = bulk.pointcloud_xyz_many([raw, raw])
    assert bad == [] and all(np.array_equal(m, xyz) for m in many if m is not None)


# ---------------------------------------------------------------- sliced (batch) == per message (live)
@pytest.mark.parametrize("fault", ["10m", "burst", "lying", "teleport"])
def test_sliced_conversion_equals_message_by_message_under_faults(tmp_path: Path, fault: str) -> None:
    """SegmentModel.batch (the converter's slices) and SegmentModel.frame (message by message, the live
    node's path) give the same outputs on the faulty bags: CSVs byte for byte, derived bag message for
    message."""
    faults: dict[str, dict[str, Any]] = {
        "10m": {"markers": shifted(L_ANK, 10.0, range(FRAME, FRAME + 1))},
        "burst": {"markers": lambda k, xyz: np.full_like(xyz, 1e30) if FRAME <= k < FRAME + 10 else xyz},
        "lying": {"raw": lying_cloud(range(FRAME, FRAME + 150))},
        "teleport": {"markers": lambda k, xyz: xyz + (5.0, 0.0, 0.0) if k >= FRAME else xyz},   # for good
    }
    bag = demo_copy(tmp_path / "bag", **faults[fault])
    cfg = convert.load_bag_config(bag)
    sliced = convert.convert_bag(bag, tmp_path / "sliced", cfg)
    per_message = convert.convert_bag(bag, tmp_path / "per_message", cfg, per_message=True)
    for name in ("steps.csv", "events.csv", "com.csv", "quality.csv"):
        assert (tmp_path / "sliced" / name).read_bytes() == (tmp_path / "per_message" / name).read_bytes(), name
    assert [s.values() for s in sliced.steps] == [s.values() for s in per_message.steps]
    derived = [(t, log, raw) for t, _, log, raw in bagio.iter_raw(tmp_path / "sliced" / "derived")]
    assert derived == [(t, log, raw) for t, _, log, raw in bagio.iter_raw(tmp_path / "per_message" / "derived")]
    assert "implausible since" in (tmp_path / "sliced" / "quality.csv").read_text()


# ---------------------------------------------------------------------------------------- core level
def _walk(rate: float = 100.0, noise: float = 0.0) -> tuple[Any, SegmentModel, np.ndarray, np.ndarray]:
    gait = generate_gait(seed=3, n_steps=6, marker_rate_hz=rate)
    cfg = load_config(overrides=gait.params)
    xyz = gait.markers.copy()
    if noise:
        xyz += np.random.default_rng(0).normal(0.0, noise, xyz.shape)
    return cfg, SegmentModel(cfg), gait.marker_stamps_ns.astype(np.int64), xyz


def _frames_equal(a: Any, b: Any) -> None:
    np.testing.assert_array_equal(a.seg_com, b.seg_com)
    np.testing.assert_array_equal(a.seg_axis, b.seg_axis)
    np.testing.assert_array_equal(a.joints, b.joints)
    assert a.missing == b.missing and a.stamp_ns == b.stamp_ns


def test_batch_equals_frame_by_frame_under_random_faults() -> None:
    """Spikes, teleports, bursts, NaN gaps, a wrong-length segment, a repeated and a backward stamp, in
    random batches: the frames and the issues of SegmentModel.batch equal those of frame() one by one."""
    cfg, _, stamps, xyz = _walk()
    rng = np.random.default_rng(7)
    xyz = xyz.copy()
    n = len(xyz)
    for _ in range(25):                                   # one-frame spikes of 0.5 m .. 1e6 m
        xyz[rng.integers(n), rng.integers(14), rng.integers(3)] += 10.0 ** rng.uniform(-0.3, 6)
    xyz[200:260, 3] += (0.0, 0.0, 0.35)                   # a marker displaced for 0.6 s (re-anchored)
    xyz[300:305] = 1e30                                   # a burst
    xyz[350:353, 5] = np.nan                              # a short gap
    xyz[400:420, 10] = xyz[400:420, 9] + 1e-6             # shank_r of length 0: the body check
    stamps = stamps.copy()
    stamps[450] = stamps[449]                             # a repeated stamp
    stamps[470:] -= 2 * NS_PER_S                          # stamps go backwards (a bag loop)
    one = SegmentModel(cfg)
    want = [one.frame(int(s), x) for s, x in zip(stamps, xyz)]
    many = SegmentModel(cfg)
    got_frames: list[Any] = []
    got_issues: list[QualityIssue] = []
    i = 0
    while i < n:
        k = int(rng.choice([1, 2, 7, 40, 150]))
        frames, issues = many.frames(stamps[i:i + k], xyz[i:i + k])
        got_frames += frames
        got_issues += issues
        i += k
    for (f, _), g in zip(want, got_frames):
        _frames_equal(f, g)
    assert got_issues == [q for _, qs in want for q in qs]
    keys = {q.key for _, qs in want for q in qs}
    assert {"implausible:shank_r", "backwards"} <= keys and sum(k.startswith("implausible:") for k in keys) >= 8


def test_displaced_markers_are_taken_as_moved_after_the_gap_limit() -> None:
    """Every marker jumps 5 m and stays there (the lab origin redefined mid-recording; body lengths
    unchanged): faster than any movement, so missing, but only for gaps.max_interpolate_s (0.1 s); then
    accepted at the new place: a wrong anchor cannot lock a marker out. One warning per marker."""
    cfg, model, stamps, xyz = _walk()
    xyz = xyz.copy()
    xyz[300:] += (5.0, 0.0, 0.0)
    frames, issues = model.frames(stamps, xyz)
    gone = [k for k, f in enumerate(frames) if f.missing]
    assert gone == list(range(300, gone[-1] + 1)), gone
    assert 0.09 * NS_PER_S <= stamps[gone[-1] + 1] - stamps[300] <= 0.11 * NS_PER_S
    assert all(np.isfinite(f.seg_com).all() for f in frames[gone[-1] + 1:])
    keys = [q.key for q in issues if q.key.startswith("implausible")]
    assert sorted(keys) == sorted(f"implausible:{m}" for m in model.needed), keys


def test_body_check_catches_markers_in_the_wrong_order() -> None:
    """A marker set whose points are out of order (left knee and left toe swapped by the sender) gives
    impossible segment lengths: thigh, shank and foot are missing (not a COM from the wrong points), one
    warning per measure, numbers named."""
    cfg, model, stamps, xyz = _walk()
    xyz = xyz.copy()
    xyz[:, [3, 6]] = xyz[:, [6, 3]]
    frames, issues = model.frames(stamps, xyz)
    assert all(np.isnan(f.seg_com[1:4]).all() for f in frames)
    body = [q for q in issues if q.values.get("check") == "body"]
    assert body and len({q.key for q in body}) == len(body), [q.key for q in body]
    assert any("thigh_l length implausible" in q.message and "of height_m 1.7" in q.message for q in body), body


def test_no_false_alarm_on_noisy_fast_markers() -> None:
    """1 kHz markers with 2 mm of noise (marker jitter per frame exceeds 30 m/s x 1 ms): no warning."""
    cfg, model, stamps, xyz = _walk(rate=1000.0, noise=0.002)
    frames, issues = model.frames(stamps, xyz)
    assert [q for q in issues if q.key.startswith("implausible")] == []
    assert not any(f.missing for f in frames)


def test_gates_are_parameters() -> None:
    """Each gate is a parameter (0 or false turns it off), refused with its name when invalid (by load_config, so
    nodes and tools refuse it at start alike)."""
    cfg, _, stamps, xyz = _walk()
    xyz = xyz.copy()
    xyz[100, 4, 0] += 100.0
    off = load_config(overrides={**dict(cfg.params), "plausibility.max_abs_coordinate_m": 0.0,
                                 "plausibility.max_marker_speed_mps": 0.0, "plausibility.body_checks": False})
    frames, issues = SegmentModel(off).frames(stamps, xyz)
    assert issues == [] and not frames[100].missing
    for key, value in [("plausibility.max_marker_speed_mps", -1.0), ("plausibility.max_abs_coordinate_m", "far"),
                       ("plausibility.body_checks", "yes")]:
        with pytest.raises(ConfigError, match=key.replace(".", r"\.")):   # refused when the config is loaded
            load_config(overrides={**dict(cfg.params), key: value})


# ------------------------------------------------------------------------------------ real lab trials
REAL: list[tuple[str, str, dict[str, float]]] = [
    ("btkdata_pig", "PiG_Motion-FlatFoot-One.c3d", {}), ("btkdata_pig", "PiG_Motion-FlatFoot-Full.c3d", {}),
    ("btkdata_pig", "PiG_Motion-FlatFoot-Hole.c3d", {}), ("btkdata_pig", "PiG_Motion3_FF.c3d", {}),
    ("c3dio_c3dorg_samples", "pyCGM2_lower_limb_CGM24_Walking01.c3d", {}),
    # mass and height from the OpenSim model's scale setup (see PROVENANCE.md)
    ("opensim_gait2354", "subject01_walk1.trc", {"mass": 72.6, "height": 1.8034})]


@pytest.mark.skipif(not DATA.is_dir(), reason=f"shared lab data not found at {DATA}")
@pytest.mark.parametrize("folder,name,extra", REAL, ids=[r[1] for r in REAL])
def test_real_trials_raise_no_plausibility_warning(tmp_path: Path, folder: str, name: str,
                                                   extra: dict[str, float]) -> None:
    """Every real trial that ballistic-import takes converts with no plausibility warning (the bands are
    1.5-2 times wider than what these subjects measure) and still gives steps."""
    src = DATA / folder / name
    if not src.is_file():
        pytest.skip(f"{src} not found")
    bag = tmp_path / "bag"
    importer.run_import(src, bag, quiet=True, **extra)   # type: ignore[arg-type]
    steps, issues = records(bag)
    flagged = [q.message for q in issues if q.key.startswith(("implausible", "negative_load", "low_load"))]
    assert flagged == []
    assert steps


# ------------------------------------------------------------------------------------ live == offline
def test_live_nodes_equal_the_converter_on_a_faulty_bag(tmp_path: Path, find_executable: Callable[[str], Path],
                                                        ros_env: dict[str, str]) -> None:
    """The demo with a marker 10 m off, a 1 s lying cloud and a 1e6 N load sample, replayed through the four
    nodes (separate processes): the same steps as the converter, value for value, and the gates' warnings
    on /ballistic/warnings from marker_ingest and gait_events."""
    pytest.importorskip("rclpy")
    from live_helpers import NODES, Listener, Procs, offline_steps, wait_pipeline, wait_quiet, wait_until
    from ballistic_ros.demo import input_topics

    lie = lying_cloud(range(500, 600))
    spiked: list[int] = []

    def faults(topic: str, k: int, data: bytes) -> bytes:
        if topic == "/mocap/markers":
            if k == FRAME:
                stamp, _f, xyz = bagio.decode_pointcloud_xyz(data)
                xyz[L_ANK, 0] += 10.0
                return bagio.encode_pointcloud_xyz(stamp, xyz)
            return lie(topic, k, data)
        if topic == "/insole/left/heel" and k >= 200 and not spiked:
            stamp, frame, _fz = bagio.decode_wrench_fz(data)
            spiked.append(stamp)
            return bagio.encode_wrench_fz(stamp, 1e6, frame)
        return data
    bag = demo_copy(tmp_path / "bag", raw=faults)
    params = convert.params_beside(bag)
    offline = offline_steps(bag, params)
    assert offline and len(offline) < len(truth())          # the lying second costs steps
    procs = Procs(find_executable, ros_env, tmp_path / "logs")
    listener = Listener()
    try:
        nodes = list(procs.start_nodes(params).values())
        wait_pipeline(listener, nodes)
        player = procs.start("bag_play", str(bag), "--wait-subscribers", "1", "--topics", *input_topics(bag, params))
        assert player.popen.wait(120.0) == 0, procs.dump()
        listener.wait_steps(len(offline), timeout=15.0)
        wait_quiet(lambda: len(listener.steps), quiet=0.4, timeout=5.0)
        assert listener.steps == offline, procs.dump()

        def warned(node: str, text: str) -> bool:
            return any(w[1] == f"ballistic_ros/{node}" and text in w[2] for w in listener.warnings)
        assert wait_until(lambda: warned("marker_ingest", "marker L_ANK implausible since 4.000 s")
                          and warned("gait_events", "implausible load on /insole/left/heel"), 5.0), \
            [w[2] for w in listener.warnings]
        assert all(p.alive() for p in procs.procs if p.name in NODES), procs.dump()
    finally:
        listener.close()
        procs.stop_all()
