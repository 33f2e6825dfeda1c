"""ballistic-import on damaged files (issue #11): a truncated C3D/TRC/MOT is refused (or, with
--allow-truncated, cut to its complete frames with a warning); corrupt samples are never imported as
numbers (marker frames sent as missing, plate contacts not used, damaged TRC rows named by line).

Every damaged file is built in tmp_path: from a synthetic C3D written with ezc3d and a synthetic TRC/MOT
text (always), and from the real recordings in ../shared/data (skipped without them)."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from ballistic_ros import bagio, importer
from ballistic_ros.core.config import load_config
from ballistic_ros.core.records import NS_PER_S

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
PIG_ONE = DATA / "btkdata_pig" / "PiG_Motion-FlatFoot-One.c3d"
WALK1 = DATA / "opensim_gait2354" / "subject01_walk1.trc"
REPO = Path(__file__).resolve().parents[1]
needs_data = pytest.mark.skipif(not DATA.is_dir(), reason=f"shared data not found at {DATA} "
                                                          "(it lives beside the repository as ../shared/data)")

SAGITTAL14 = ["L_EAR", "L_SHO", "L_GTR", "L_KNE", "L_ANK", "L_HEE", "L_TOE",
              "R_EAR", "R_SHO", "R_GTR", "R_KNE", "R_ANK", "R_HEE", "R_TOE"]
# standing posture of the sagittal14 markers (m: forward, left, up); the subject walks +x at 1.2 m/s
POSTURE = {"EAR": (0.05, 0.08, 1.62), "SHO": (0.0, 0.18, 1.45), "GTR": (0.0, 0.1, 0.92), "KNE": (0.02, 0.1, 0.5),
           "ANK": (0.0, 0.1, 0.08), "HEE": (-0.05, 0.1, 0.04), "TOE": (0.15, 0.1, 0.03)}
RATE = 100.0
FRAMES = 301
ANALOG_PER_FRAME = 10
SUBJECT = ["--marker-set", "sagittal14", "--mass", "70", "--height", "1.75"]


def walk_mm(frames: int = FRAMES) -> np.ndarray:
    """(T, 14, 3) sagittal14 positions in mm; each marker a little apart in x so every value is unique."""
    t = np.arange(frames) / RATE
    out = np.zeros((frames, len(SAGITTAL14), 3))
    for j, name in enumerate(SAGITTAL14):
        x, y, z = POSTURE[name[2:]]
        side = 1.0 if name[0] == "L" else -1.0
        out[:, j] = np.column_stack([1000 * (x + 1.2 * t) + 0.01 * j, np.full(frames, 1000 * side * y),
                                     np.full(frames, 1000 * z)])
    return out


def analog_samples(frames: int = FRAMES) -> np.ndarray:
    """One analog channel, every sample distinct and exact in float32 (its bytes locate each frame)."""
    return -(5000.0 + np.arange(frames * ANALOG_PER_FRAME))


def write_synthetic_c3d(path: Path) -> np.ndarray:
    """A 100 Hz sagittal14 walk with a 1 kHz analog channel, written by ezc3d; returns the points (mm)."""
    ezc3d = pytest.importorskip("ezc3d")
    c = ezc3d.c3d()
    c["parameters"]["POINT"]["RATE"]["value"] = [RATE]
    c["parameters"]["POINT"]["LABELS"]["value"] = SAGITTAL14
    xyz = walk_mm()
    points = np.ones((4, len(SAGITTAL14), FRAMES))
    points[:3] = np.transpose(xyz, (2, 1, 0))
    c["data"]["points"] = points
    c["parameters"]["ANALOG"]["RATE"]["value"] = [RATE * ANALOG_PER_FRAME]
    c["parameters"]["ANALOG"]["LABELS"]["value"] = ["EMG1"]
    c["data"]["analogs"] = analog_samples()[None, None, :]
    c.write(str(path))
    return xyz


def frame_end(blob: bytes, k: int) -> int:
    """Byte just after frame k: its last analog sample, found by value in the file the writer made."""
    value = np.float32(analog_samples()[(k + 1) * ANALOG_PER_FRAME - 1]).tobytes()
    at = blob.find(value)
    assert at > 0 and blob.find(value, at + 1) < 0
    return at + 4


def run(capsys: pytest.CaptureFixture[str], *args: str | Path) -> tuple[int, str]:
    """importer.main in this process: (exit status, stderr)."""
    code = importer.main([str(a) for a in args])
    return code, capsys.readouterr().err


def read_markers(bag: Path) -> tuple[np.ndarray, np.ndarray]:
    """(stamps ns, xyz (T, M, 3) m) of /mocap/markers."""
    stamps, xyz = [], []
    for topic, _, _, raw in bagio.iter_raw(bag):
        if topic == importer.MARKERS_TOPIC:
            stamp, _, points = bagio.decode_pointcloud_xyz(raw)
            stamps.append(stamp)
            xyz.append(points)
    return np.array(stamps, dtype=np.int64), np.array(xyz)


def read_loads(bag: Path) -> dict[str, np.ndarray]:
    """Per load topic, (S, 2) rows of (stamp ns, N)."""
    out: dict[str, list[tuple[int, float]]] = {}
    for topic, _, _, raw in bagio.iter_raw(bag):
        if topic.startswith("/gait/load/"):
            stamp, _, fz = bagio.decode_wrench_fz(raw)
            out.setdefault(topic, []).append((stamp, fz))
    return {k: np.array(v) for k, v in out.items()}


def assert_refused(code: int, err: str, bag: Path, *phrases: str) -> None:
    """Exit 2, one line on stderr holding every phrase, nothing written."""
    assert code == 2, err
    assert len(err.strip().splitlines()) == 1, err
    for phrase in phrases:
        assert phrase in err, err
    assert not bag.exists() and not importer.params_path(bag).exists()


# ------------------------------------------------------------------------------------------ C3D truncated
@pytest.mark.parametrize("cut", ["50%", "90%", "end of frame 150", "end of frame 150 - 1 byte"])
def test_truncated_c3d_refused_then_complete_frames_imported(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                             cut: str) -> None:
    src = tmp_path / "walk.c3d"
    xyz = write_synthetic_c3d(src)
    blob = src.read_bytes()
    size = {"50%": len(blob) // 2, "90%": len(blob) * 9 // 10, "end of frame 150": frame_end(blob, 150),
            "end of frame 150 - 1 byte": frame_end(blob, 150) - 1}[cut]
    want = sum(frame_end(blob, k) <= size for k in range(FRAMES))   # frames whose every byte is kept
    assert 0 < want < FRAMES
    if cut.startswith("end"):
        assert want == (151 if cut == "end of frame 150" else 150)
    damaged = tmp_path / "cut.c3d"
    damaged.write_bytes(blob[:size])
    bag = tmp_path / "bag"
    code, err = run(capsys, damaged, "-o", bag, *SUBJECT)
    assert_refused(code, err, bag, f"cut.c3d: truncated: {want} of {FRAMES} frames", "--allow-truncated")

    code, err = run(capsys, damaged, "-o", bag, *SUBJECT, "--allow-truncated")
    assert code == 0, err
    assert f"warning: cut.c3d: truncated: {want} of {FRAMES} frames; imported the {want} complete frames" in err
    stamps, got = read_markers(bag)
    assert got.shape == (want, len(SAGITTAL14), 3)
    np.testing.assert_allclose(got, xyz[:want] / 1000.0, atol=1e-6)       # the original frames, none invented
    assert np.all(np.diff(stamps) == round(NS_PER_S / RATE))
    text = importer.params_path(bag).read_text()
    assert f"# warning: cut.c3d: truncated: {want} of {FRAMES} frames" in text
    assert load_config([str(importer.params_path(bag))]).body_mass_kg == 70.0   # still a valid params file


def test_c3d_cut_in_its_parameter_section_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    src = tmp_path / "walk.c3d"
    write_synthetic_c3d(src)
    blob = src.read_bytes()
    damaged = tmp_path / "cut.c3d"
    damaged.write_bytes(blob[:importer.C3D_BLOCK + 100])     # header and the start of the parameters
    bag = tmp_path / "bag"
    for extra in ([], ["--allow-truncated"]):
        code, err = run(capsys, damaged, "-o", bag, *SUBJECT, *extra)
        assert_refused(code, err, bag, f"truncated: 0 of {FRAMES} frames; nothing to import")


def test_refusal_keeps_the_bag_it_was_asked_to_replace(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    src = tmp_path / "walk.c3d"
    write_synthetic_c3d(src)
    bag = tmp_path / "bag"
    code, err = run(capsys, src, "-o", bag, *SUBJECT)
    assert code == 0, err
    before = {p.name: p.read_bytes() for p in [*bag.iterdir(), importer.params_path(bag)]}
    damaged = tmp_path / "cut.c3d"
    damaged.write_bytes(src.read_bytes()[:len(src.read_bytes()) // 2])
    code, err = run(capsys, damaged, "-o", bag, *SUBJECT, "--force")
    assert code == 2 and "truncated" in err
    assert {p.name: p.read_bytes() for p in [*bag.iterdir(), importer.params_path(bag)]} == before


def test_long_c3d_not_silently_shortened(tmp_path: Path) -> None:
    ezc3d = pytest.importorskip("ezc3d")
    frames = 70_000                          # > 65535: 11.7 min at 100 Hz, a long treadmill session
    c = ezc3d.c3d()
    c["parameters"]["POINT"]["RATE"]["value"] = [RATE]
    c["parameters"]["POINT"]["LABELS"]["value"] = ["A"]
    c["data"]["points"] = np.ones((4, 1, frames))
    c.add_parameter("POINT", "LONG_FRAMES", [float(frames)])   # c3d.org: the count beyond 16 bits
    src = tmp_path / "long.c3d"
    c.write(str(src))
    if ezc3d.c3d(str(src))["data"]["points"].shape[2] == frames:
        pytest.skip("this ezc3d reads every frame of a long file")
    with pytest.raises(importer.ImportFailed, match=f"returned only 65535 of the {frames} frames the file holds"):
        importer.read_c3d(src)


def test_declared_frame_count_rules() -> None:
    declared = importer._declared_frames
    assert declared({("POINT", "FRAMES"): [315.0]}, 148, 462) == 315
    assert declared({}, 148, 462) == 315                                          # the header range
    assert declared({("POINT", "FRAMES"): [65535.0], ("POINT", "LONG_FRAMES"): [70000.0]}, 1, 65535) == 70000
    trial = {("TRIAL", "ACTUAL_START_FIELD"): [1.0, 0.0], ("TRIAL", "ACTUAL_END_FIELD"): [4464.0, 1.0]}
    assert declared({("POINT", "FRAMES"): [65535.0], **trial}, 1, 65535) == 70000   # (low, high) words


@needs_data
def test_real_c3d_files_are_not_reported() -> None:
    files = sorted(DATA.glob("*/*.c3d"))
    assert files
    for path in files:
        trial = importer.read_c3d(path)
        layout = importer.c3d_layout(path)
        assert layout is not None and layout.declared_frames == trial.markers.shape[0] <= layout.complete_frames
        assert trial.truncated is None and trial.implausible is not None and not trial.implausible.any(), path.name
        assert all(p.implausible is None for p in trial.plates) and not any("implausible" in n for n in trial.notes)


def test_intact_c3d_is_not_reported(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    src = tmp_path / "walk.c3d"
    xyz = write_synthetic_c3d(src)
    bag = tmp_path / "bag"
    code, err = run(capsys, src, "-o", bag, *SUBJECT)
    assert code == 0, err
    assert "truncated" not in err and "implausible" not in err
    np.testing.assert_allclose(read_markers(bag)[1], xyz / 1000.0, atol=1e-6)


@needs_data
@pytest.mark.parametrize("fraction", [0.5, 0.9])
def test_real_c3d_cut(tmp_path: Path, capsys: pytest.CaptureFixture[str], fraction: float) -> None:
    ezc3d = pytest.importorskip("ezc3d")
    blob = PIG_ONE.read_bytes()
    damaged = tmp_path / "one_cut.c3d"
    damaged.write_bytes(blob[:int(len(blob) * fraction)])
    bag = tmp_path / "bag"
    code, err = run(capsys, damaged, "-o", bag)
    assert code == 2 and "one_cut.c3d: truncated: " in err and " of 255 frames" in err, err   # PROVENANCE: 255
    done = int(err.split("truncated: ")[1].split(" of ")[0])
    assert 255 * fraction - 10 < done < 255 * fraction                     # the header and parameters take room
    code, err = run(capsys, damaged, "-o", bag, "--allow-truncated")
    assert code == 0, err
    stamps, got = read_markers(bag)
    intact = ezc3d.c3d(str(PIG_ONE))
    labels = list(intact["parameters"]["POINT"]["LABELS"]["value"])
    names = load_config([str(importer.params_path(bag))]).markers.markers
    assert got.shape[0] == done
    for j, m in enumerate(names):
        src = intact["data"]["points"][:3, labels.index(m), :done].T / 1000.0
        np.testing.assert_allclose(got[:, j], src, atol=1e-4, equal_nan=True)
    for samples in read_loads(bag).values():      # loads only inside the frames kept (plus that frame's samples)
        assert samples[:, 0].max() < stamps[-1] + NS_PER_S / 100


# ------------------------------------------------------------------------------------------ C3D corrupt
def _overwrite(blob: bytearray, value_mm: float, new: bytes) -> None:
    at = blob.find(np.float32(value_mm).tobytes())
    assert at > 0
    blob[at:at + len(new)] = new


def test_corrupt_marker_values_sent_as_missing(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    src = tmp_path / "walk.c3d"
    xyz = write_synthetic_c3d(src)
    blob = bytearray(src.read_bytes())
    # one float of a marker, in three frames: near float32's largest, infinite, 60 m (beyond 50 m);
    # and in frame 200 a value 45 m away, implausible for a walk but inside the bound: kept
    _overwrite(blob, xyz[120, 3, 0], np.float32(1.3e38).tobytes())
    _overwrite(blob, xyz[121, 9, 0], np.float32(np.inf).tobytes())
    _overwrite(blob, xyz[122, 0, 0], np.float32(-60_000.0).tobytes())
    _overwrite(blob, xyz[200, 5, 0], np.float32(45_000.0).tobytes())
    # 64 random bytes over frame 250's first four markers (a seed whose bytes hold a detectable value: the
    # test is that the whole frame goes, plausible-looking neighbours included)
    at = blob.find(np.float32(xyz[250, 0, 0]).tobytes())
    blob[at:at + 64] = np.random.default_rng(11).integers(0, 256, 64, dtype=np.uint8).tobytes()
    damaged = tmp_path / "corrupt.c3d"
    damaged.write_bytes(bytes(blob))
    bag = tmp_path / "bag"
    code, err = run(capsys, damaged, "-o", bag, *SUBJECT)
    assert code == 0, err
    assert "warning: 4 of 301 marker frames hold implausible coordinates" in err
    assert "all their markers are sent as missing" in err
    _, got = read_markers(bag)
    bad = [120, 121, 122, 250]
    assert np.isnan(got[bad]).all()
    keep = np.setdiff1d(np.arange(FRAMES), bad)
    want = xyz[keep] / 1000.0
    want[list(keep).index(200), 5, 0] = 45.0
    np.testing.assert_allclose(got[keep], want, atol=1e-6)
    assert "# warning: 4 of 301 marker frames hold implausible coordinates" in importer.params_path(bag).read_text()


def test_every_frame_implausible_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    ezc3d = pytest.importorskip("ezc3d")
    src = tmp_path / "walk.c3d"
    write_synthetic_c3d(src)
    c = ezc3d.c3d(str(src))
    c["parameters"]["POINT"]["UNITS"]["value"] = ["m"]     # millimetre values labelled metres: km away
    c.write(str(src))
    bag = tmp_path / "bag"
    code, err = run(capsys, src, "-o", bag, *SUBJECT)
    assert_refused(code, err, bag, "301 of 301 marker frames hold implausible coordinates", "nothing plausible")


def test_corrupt_subject_mass_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    ezc3d = pytest.importorskip("ezc3d")
    src = tmp_path / "walk.c3d"
    write_synthetic_c3d(src)
    c = ezc3d.c3d(str(src))
    c.add_parameter("PROCESSING", "Bodymass", [3.2e12])       # random bytes over the float of 70 kg
    c.add_parameter("PROCESSING", "Height", [1750.0])
    c.write(str(src))
    bag = tmp_path / "bag"
    code, err = run(capsys, src, "-o", bag, "--marker-set", "sagittal14")
    assert_refused(code, err, bag, "subject body mass 3.2e+12 is outside 1-500: pass --mass KG")
    code, err = run(capsys, src, "-o", bag, "--marker-set", "sagittal14", "--mass", "70")
    assert code == 0, err
    assert load_config([str(importer.params_path(bag))]).body_mass_kg == 70.0


def _plate_c3d(channels: np.ndarray) -> tuple[dict[str, Any], dict[str, Any]]:
    """A TYPE 2 plate (as test_importer's): plate x = -lab x, y = lab y, z = -lab z; 1 kHz from 0.5 s."""
    corners = np.array([[0.0, 600.0, 0.0], [500.0, 600.0, 0.0], [500.0, 0.0, 0.0], [0.0, 0.0, 0.0]]).T
    params = {"FORCE_PLATFORM": {"USED": {"value": [1]}, "TYPE": {"value": [2]},
                                 "CORNERS": {"value": corners.reshape(3, 4, 1)},
                                 "ORIGIN": {"value": np.array([[1.0], [-2.0], [40.0]])},
                                 "CHANNEL": {"value": np.arange(1, 7).reshape(6, 1)}},
              "ANALOG": {"UNITS": {"value": ["N", "N", "N", "Nmm", "Nmm", "Nmm"]}}}
    c3d = {"data": {"analogs": channels[None], "platform": []},
           "header": {"analogs": {"frame_rate": 1000.0, "first_frame": 500}}}
    return c3d, params


def test_corrupt_force_samples_marked_and_not_flipping_the_plate() -> None:
    s = 2000
    load = np.where((np.arange(s) > 400) & (np.arange(s) < 1100), 700.0, 0.0)   # one 0.7 s stance
    wrench = np.zeros((6, s))
    wrench[2] = -load                      # plate z points down: a loaded plate reads Fz < 0
    wrench[2, 1500] = 1.3e38               # random bytes: a huge positive Fz (the load would read -1.3e38)
    wrench[0, 1600] = np.nan
    wrench[2, 1700] = -25_000.0            # beyond 20 kN
    wrench[4, 1800] = 3e7                  # My 30 kN m (in N mm): beyond 20 kN m
    notes: list[str] = []
    (plate,) = importer._plates_from_c3d(*_plate_c3d(wrench), 1e-3, False, notes)
    bad = [1500, 1600, 1700, 1800]
    assert plate.implausible is not None and list(np.flatnonzero(plate.implausible)) == bad
    assert not plate.flipped and np.isnan(plate.force[bad]).all()
    good = np.setdiff1d(np.arange(s), bad)
    np.testing.assert_allclose(plate.load[good], load[good], atol=1e-9)
    assert notes and "4 of 2000 samples implausible" in notes[0]
    # a moment channel of 30e6 throughout, its unit N m: 30000 kN m in every sample, the plate is not used
    steady = np.zeros((6, s))
    steady[4] = 3e7
    c3d, params = _plate_c3d(steady)
    params["ANALOG"]["UNITS"] = {"value": ["N", "N", "N", "Nm", "Nm", "Nm"]}
    assert importer._plates_from_c3d(c3d, params, 1e-3, False, notes) == []
    assert "all 2000 samples implausible" in notes[-1] and "wrong ANALOG:UNITS?" in notes[-1]


def test_contacts_near_corrupt_samples_not_used() -> None:
    rate, s = 1000.0, 4000
    bad = np.zeros(s, dtype=bool)
    bad[1500] = True                                   # t = 1.5 s
    corners = np.zeros((4, 3))
    plates = [importer.Plate(0, 2, rate, 0, np.zeros((s, 3)), np.zeros((s, 3)), corners, implausible=bad),
              importer.Plate(1, 2, rate, 0, np.zeros((s, 3)), np.zeros((s, 3)), corners)]
    ns = NS_PER_S
    near = importer.Contact(0, int(0.6 * ns), int(1.29 * ns), "right")      # ends 0.21 s before the bad sample
    touching = importer.Contact(0, int(1.7 * ns), int(2.4 * ns), "left")   # starts 0.2 s after it
    far = importer.Contact(0, int(2.8 * ns), int(3.5 * ns), "right")
    partner = importer.Contact(1, int(2.0 * ns), int(2.6 * ns), "left")     # same foot on plate 2 meanwhile
    other_foot = importer.Contact(1, int(1.0 * ns), int(1.6 * ns), "right")
    contacts = [near, touching, far, partner, other_foot]
    importer.reject_contacts_near_implausible(plates, contacts)
    assert [c.usable for c in contacts] == [True, False, True, False, True]
    assert "1 implausible force samples" in touching.reason
    assert "left foot also on plate 1, whose samples are implausible" in partner.reason


@needs_data
def test_real_c3d_random_bytes(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    ezc3d = pytest.importorskip("ezc3d")
    blob = bytearray(PIG_ONE.read_bytes())
    middle = len(blob) // 2
    blob[middle:middle + 4096] = np.random.default_rng(0).integers(0, 256, 4096, dtype=np.uint8).tobytes()
    damaged = tmp_path / "one_random.c3d"
    damaged.write_bytes(bytes(blob))
    bag = tmp_path / "bag"
    code, err = run(capsys, damaged, "-o", bag)
    assert code == 0, err
    assert "marker frames hold implausible coordinates" in err and "samples implausible" in err
    intact, corrupt = ezc3d.c3d(str(PIG_ONE)), ezc3d.c3d(str(damaged))
    labels = list(intact["parameters"]["POINT"]["LABELS"]["value"])
    names = load_config([str(importer.params_path(bag))]).markers.markers
    cols = [labels.index(m) for m in names]
    a, b = intact["data"]["points"][:3, cols], corrupt["data"]["points"][:3, cols]
    changed = np.flatnonzero((~((a == b) | (np.isnan(a) & np.isnan(b)))).any(axis=(0, 1)))
    assert changed.size
    _, got = read_markers(bag)
    want = np.transpose(a, (2, 1, 0)) / 1000.0
    assert np.isnan(got[changed]).all()                     # the frames the bytes reached are missing ...
    kept = np.isfinite(got)
    np.testing.assert_allclose(got[kept], want[kept], atol=1e-4)   # ... and every value written is the intact one
    assert "implausible force samples (corrupt file); its loads are not written" in err
    # analog samples the bytes changed: no load is written within the contact margin of them
    fa, fb = intact["data"]["analogs"][0], corrupt["data"]["analogs"][0]
    hit = np.flatnonzero((fa != fb).any(axis=0))
    t_hit = (intact["header"]["analogs"]["first_frame"] + hit) / intact["header"]["analogs"]["frame_rate"]
    for samples in read_loads(bag).values():
        assert np.isfinite(samples[:, 1]).all() and np.abs(samples[:, 1]).max() < importer.MAX_FORCE_N
        t = samples[:, 0] / NS_PER_S
        assert np.abs(t[:, None] - t_hit[None, :]).min() > importer.WINDOW_MARGIN_S


# ------------------------------------------------------------------------------------------ TRC / MOT
def trc_text(frames: int = 100, missing_last: range = range(30, 40), tail: str = "\t") -> str:
    """An OpenSim-style TRC (Y up, mm, tab separated, rows ending in ``tail``) of the sagittal14 walk; the
    last marker (R_TOE) is missing in ``missing_last`` rows: empty fields, so those rows end in tabs."""
    xyz = walk_mm(frames)[:, :, [0, 2, 1]] * np.array([1.0, 1.0, -1.0])   # z up -> OpenSim Y up
    head = ["PathFileType\t4\t(X/Y/Z)\twalk.trc",
            "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames",
            f"{RATE:.2f}\t{RATE:.2f}\t{frames}\t{len(SAGITTAL14)}\tmm\t{RATE:.2f}\t1\t{frames}",
            "Frame#\tTime\t" + "".join(f"{n}\t\t\t" for n in SAGITTAL14),
            "\t\t" + "".join(f"X{i}\tY{i}\tZ{i}\t" for i in range(1, len(SAGITTAL14) + 1)), ""]
    rows = []
    for f in range(frames):
        values = [f"{v:.6f}" for v in xyz[f].ravel()]
        if f in missing_last:
            values[-3:] = ["", "", ""]
        rows.append(f"{f + 1}\t{f / RATE:.6f}\t" + "\t".join(values) + tail)
    return "\n".join(head + rows) + "\n"


def data_line(frame: int) -> int:
    """1-based line number of the row of 0-based ``frame`` (6 header lines above the rows)."""
    return 7 + frame


def write_trc(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "walk.trc"
    path.write_text(text)
    return path


def edit_row(text: str, frame: int, edit: Any) -> str:
    """``text`` with the fields of ``frame``'s row replaced by ``edit(fields)``."""
    lines = text.split("\n")
    lines[data_line(frame) - 1] = "\t".join(edit(lines[data_line(frame) - 1].split("\t")))
    return "\n".join(lines)


TRC_ARGS = ["--marker-set", "sagittal14", "--mass", "70", "--height", "1.75"]


def test_intact_trc_with_trailing_missing_marker(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bag = tmp_path / "bag"
    code, err = run(capsys, write_trc(tmp_path, trc_text()), "-o", bag, *TRC_ARGS)
    assert code == 0, err
    assert "damaged" not in err and "truncated" not in err
    _, got = read_markers(bag)
    assert got.shape == (100, 14, 3) and np.isnan(got[30:40, 13]).all() and np.isfinite(got[:30]).all()
    np.testing.assert_allclose(got[50], walk_mm(100)[50] / 1000.0, atol=1e-6)


@pytest.mark.parametrize("fraction", [0.5, 0.9])
def test_trc_cut_mid_row(tmp_path: Path, capsys: pytest.CaptureFixture[str], fraction: float) -> None:
    text = trc_text()
    cut = text[:int(len(text) * fraction)]
    assert not cut.endswith("\n")
    want = sum(1 for line in cut.split("\n")[6:-1] if line)     # rows whose line break survived the cut
    bag = tmp_path / "bag"
    trc = write_trc(tmp_path, cut)
    code, err = run(capsys, trc, "-o", bag, *TRC_ARGS)
    assert_refused(code, err, bag, f"walk.trc: truncated: {want} of 100 frames", "--allow-truncated")
    code, err = run(capsys, trc, "-o", bag, *TRC_ARGS, "--allow-truncated")
    assert code == 0, err
    assert f"truncated: {want} of 100 frames; imported the {want} complete frames" in err
    _, got = read_markers(bag)
    assert got.shape[0] == want
    np.testing.assert_allclose(got[-1], walk_mm(100)[want - 1] / 1000.0, atol=1e-6)


def test_trc_cut_after_a_number_without_its_line_break(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    text = trc_text(tail="")                                     # rows without a trailing tab: all fields there
    lines = text.split("\n")
    row = lines[data_line(60) - 1]
    cut = "\n".join(lines[:data_line(60) - 1] + [row[:-3]])     # '...-100.000000' -> '...-100.000'
    bag = tmp_path / "bag"
    code, err = run(capsys, write_trc(tmp_path, cut), "-o", bag, *TRC_ARGS, "--allow-truncated")
    assert code == 0, err
    assert "truncated: 60 of 100 frames" in err          # the row without its line break is not trusted
    assert read_markers(bag)[1].shape[0] == 60


# rows of 2 + 3 x 14 = 44 fields, plus the empty fields of the row's tail
@pytest.mark.parametrize("tail, damage, why", [
    ("\t", lambda f: f[:20] + f[23:], "42 of 44 fields"),                     # one marker's columns lost
    ("\t" * 4, lambda f: f[:20] + f[23:], "45 fields where the other rows have 48"),   # ... hidden by spare tabs
    ("\t", lambda f: f[:10] + ["12.3.4"] + f[11:], "not a number ('12.3.4')"),
    ("\t", lambda f: f[:10] + ["1e30"] + f[11:], "a coordinate beyond 50 m or infinite"),
    ("\t", lambda f: f[:10] + ["inf"] + f[11:], "a coordinate beyond 50 m or infinite"),
    ("\t", lambda f: f[:1] + [""] + f[2:], "no Frame# or Time"),
])
def test_trc_damaged_row_sent_as_missing(tmp_path: Path, capsys: pytest.CaptureFixture[str], tail: str, damage: Any,
                                         why: str) -> None:
    text = edit_row(trc_text(tail=tail), 60, damage)
    bag = tmp_path / "bag"
    code, err = run(capsys, write_trc(tmp_path, text), "-o", bag, *TRC_ARGS)
    assert code == 0, err
    assert f"1 of 100 TRC data rows damaged (line {data_line(60)}: {why}): all their markers are sent as missing" \
        in err, err
    _, got = read_markers(bag)
    assert got.shape[0] == 100 and np.isnan(got[60]).all()
    keep = np.r_[0:60, 61:100]
    want = walk_mm(100)[keep] / 1000.0
    want[30:40, 13] = np.nan
    np.testing.assert_allclose(got[keep], want, atol=1e-6)
    assert f"line {data_line(60)}" in importer.params_path(bag).read_text()


def test_trc_row_lost_mid_file_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    text = trc_text()
    lines = text.split("\n")
    del lines[data_line(40) - 1]
    bag = tmp_path / "bag"
    for extra in ([], ["--allow-truncated"]):   # a lost row would shift every later frame in time
        code, err = run(capsys, write_trc(tmp_path, "\n".join(lines)), "-o", bag, *TRC_ARGS, *extra)
        assert_refused(code, err, bag, f"line {data_line(40)}: Frame# 42 where 41 was expected")


def test_trc_header_marker_count_checked(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    lines = trc_text().split("\n")
    lines[2] = lines[2].replace(f"\t{len(SAGITTAL14)}\t", "\t15\t", 1)
    bag = tmp_path / "bag"
    code, err = run(capsys, write_trc(tmp_path, "\n".join(lines)), "-o", bag, *TRC_ARGS)
    assert_refused(code, err, bag, "line 4 names 14 markers, the header says NumMarkers 15")


def mot_text(rows: int = 100) -> str:
    """An OpenSim GRF .mot beside the TRC: right foot ground_force_vy, left 1_ground_force_vy (N)."""
    head = ["walk_grf.mot", "version=1", f"nRows={rows}", "nColumns=3", "inDegrees=yes", "endheader",
            "time\tground_force_vy\t1_ground_force_vy"]
    body = [f"{k / RATE:.6f}\t{600 + k:.6f}\t{300 + k:.6f}" for k in range(rows)]
    return "\n".join(head + body) + "\n"


def test_mot_cut_and_damaged(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    trc = write_trc(tmp_path, trc_text())
    mot = tmp_path / "walk_grf.mot"
    bag = tmp_path / "bag"
    text = mot_text()
    mot.write_text(text[:len(text) // 2])
    want = text[:len(text) // 2].count("\n") - 7            # complete data rows
    code, err = run(capsys, trc, "-o", bag, *TRC_ARGS)
    assert_refused(code, err, bag, f"walk_grf.mot: truncated: {want} of 100 rows", "--allow-truncated")
    code, err = run(capsys, trc, "-o", bag, *TRC_ARGS, "--allow-truncated")
    assert code == 0 and f"truncated: {want} of 100 rows; imported the {want} complete rows" in err, err
    loads = read_loads(bag)
    np.testing.assert_allclose(loads["/gait/load/right"][:, 1], 600 + np.arange(want))
    lines = text.split("\n")
    damages = ((lambda s: s.rsplit("\t", 1)[0], "line 58: 2 of 3 fields"),                 # lost its last field
               (lambda s: s.replace("\t", "\t1e30\t", 1).rsplit("\t", 1)[0], "line 58: ground_force_vy 1e+30 N"))
    for damage, phrase in damages:
        edited = list(lines)
        edited[57] = damage(edited[57])
        mot.write_text("\n".join(edited))
        code, err = run(capsys, trc, "-o", tmp_path / "bag2", *TRC_ARGS)
        assert_refused(code, err, tmp_path / "bag2", phrase)


@needs_data
@pytest.mark.parametrize("fraction", [0.5, 0.9])
def test_real_trc_cut(tmp_path: Path, capsys: pytest.CaptureFixture[str], fraction: float) -> None:
    text = WALK1.read_text()
    cut = text[:int(len(text) * fraction)]
    want = sum(1 for line in cut.split("\n")[6:-1] if line)
    trc = tmp_path / "walk1.trc"                             # no .mot beside: markers only
    trc.write_text(cut)
    bag = tmp_path / "bag"
    code, err = run(capsys, trc, "-o", bag, "--mass", "72.6", "--height", "1.8034")
    assert_refused(code, err, bag, f"walk1.trc: truncated: {want} of 151 frames")   # PROVENANCE: 151 frames


@needs_data
def test_real_trc_row_missing_a_marker(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    lines = WALK1.read_text().split("\n")
    fields = lines[60].split("\t")
    lines[60] = "\t".join(fields[:20] + fields[23:])            # line 61 loses one marker's three columns
    trc = tmp_path / "walk1.trc"
    trc.write_text("\n".join(lines))
    bag = tmp_path / "bag"
    code, err = run(capsys, trc, "-o", bag, "--mass", "72.6", "--height", "1.8034")
    assert code == 0, err
    assert "1 of 151 TRC data rows damaged (line 61: 123 of 125 fields)" in err
    _, got = read_markers(bag)
    assert np.isnan(got[54]).all() and np.isfinite(got[53]).all() and np.isfinite(got[55]).all()


def test_cli_help_names_allow_truncated() -> None:
    r = subprocess.run([sys.executable, "-m", "ballistic_ros.importer", "--help"], capture_output=True, text=True,
                       cwd=REPO, timeout=120)
    assert r.returncode == 0 and "--allow-truncated" in r.stdout
