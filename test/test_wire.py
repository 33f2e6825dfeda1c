"""ballistic_ros.wire: the fixed-layout CDR codecs of /ballistic/segments, /ballistic/segment_frame, /ballistic/com.

The reference is the rosbags path (message objects + ``TS.serialize_cdr`` / ``deserialize_cdr``) that wire
used before the fast codecs; it is kept here, verbatim in behaviour, so the fast encoders can be checked to be
byte-identical to it and the fast decoders to give bit-identical records. rclpy (when importable) checks
interoperability with the real ROS 2 serialiser in both directions.
"""

from __future__ import annotations

import struct
import subprocess
import sys
from typing import Any

import numpy as np
import pytest

from ballistic_ros import wire
from ballistic_ros.core.errors import InputError
from ballistic_ros.core.records import JOINT_NAMES, NS_PER_S, SEGMENT_NAMES, ComSample, SegmentFrame
from ballistic_ros.core.segments import axis_to_quaternion

# the special values (inf, NaN) make the numpy reference warn; the fast path is plain floats
pytestmark = pytest.mark.filterwarnings('ignore::RuntimeWarning')

T = wire.TS.types
NEG_NAN = float(np.copysign(np.nan, -1.0))
SPECIAL = [np.nan, -0.0, 0.0, np.inf, -np.inf, 5e-324, -1e-300, 1e300, 1.0, -1.0]
STAMPS = [0, 1, -1, NS_PER_S - 1, NS_PER_S, NS_PER_S + 1, -NS_PER_S, -NS_PER_S - 1, -NS_PER_S + 1,
          1_700_000_000_123_456_789, -1_234_567_890_123, (2**31) * NS_PER_S - 1, -(2**31) * NS_PER_S]


# --------------------------------------------------------------------------- the rosbags reference
def ref_poses(positions: np.ndarray, quats: np.ndarray | None) -> list[Any]:
    out = []
    for i, p in enumerate(positions):
        q = quats[i] if quats is not None else (0.0, 0.0, 0.0, 1.0)
        out.append(T['geometry_msgs/msg/Pose'](
            position=T['geometry_msgs/msg/Point'](x=float(p[0]), y=float(p[1]), z=float(p[2])),
            orientation=T['geometry_msgs/msg/Quaternion'](x=float(q[0]), y=float(q[1]), z=float(q[2]),
                                                           w=float(q[3]))))
    return out


def ref_pose_array(stamp_ns: int, positions: np.ndarray, quats: np.ndarray | None,
                   frame_id: str = 'mocap') -> Any:
    return wire._PoseArray(header=wire.header(stamp_ns, frame_id), poses=ref_poses(positions, quats))


def ref_encode_segments(frame: SegmentFrame, **kw: Any) -> bytes:
    msg = ref_pose_array(frame.stamp_ns, frame.seg_com, axis_to_quaternion(frame.seg_axis), **kw)
    return bytes(wire.TS.serialize_cdr(msg, wire.POSE_ARRAY))


def ref_frame_poses(frame: SegmentFrame) -> tuple[np.ndarray, np.ndarray]:
    """Positions and quaternions of a /ballistic/segment_frame: the segments, then the joints (identity)."""
    joints = np.asarray(frame.joints, dtype=float)
    positions = np.concatenate([np.asarray(frame.seg_com, dtype=float), joints])
    quats = np.concatenate([axis_to_quaternion(frame.seg_axis), np.tile([0.0, 0.0, 0.0, 1.0], (len(joints), 1))])
    return positions, quats


def ref_encode_segment_frame(frame: SegmentFrame, **kw: Any) -> bytes:
    positions, quats = ref_frame_poses(frame)
    return bytes(wire.TS.serialize_cdr(ref_pose_array(frame.stamp_ns, positions, quats, **kw), wire.POSE_ARRAY))


def ref_joint_state(sample: ComSample, stance: str | None, com_x: float, com_xdot: float,
                    frame_id: str = 'mocap', names: tuple[str, ...] = wire.COM_FIELDS) -> Any:
    nan = float('nan')
    pos = [com_x, *sample.lab, *sample.rel_left, *sample.rel_right, wire.STANCE_CODE[stance],
           1.0 if sample.interpolated else 0.0, sample.noise[0], sample.noise[2], sample.noise[3], *sample.hat_sens]
    vel = [com_xdot, *sample.lab_vel, *sample.rel_left_vel, *sample.rel_right_vel, nan, nan,
           sample.noise[1], nan, nan, *sample.hat_sens_vel]
    return wire._JointState(header=wire.header(sample.stamp_ns, frame_id), name=list(names),
                            position=np.array(pos, dtype=np.float64), velocity=np.array(vel, dtype=np.float64),
                            effort=np.zeros(0, dtype=np.float64))


def ref_encode_com(sample: ComSample, stance: str | None, com_x: float, com_xdot: float) -> bytes:
    return bytes(wire.TS.serialize_cdr(ref_joint_state(sample, stance, com_x, com_xdot), wire.JOINT_STATE))


def ref_pose_array_decode(raw: bytes, count: int) -> tuple[int, np.ndarray, np.ndarray]:
    msg: Any = wire.TS.deserialize_cdr(raw, wire.POSE_ARRAY)
    assert len(msg.poses) == count
    pos = np.array([[p.position.x, p.position.y, p.position.z] for p in msg.poses], dtype=np.float64)
    quat = np.array([[p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w]
                     for p in msg.poses], dtype=np.float64)
    return wire.stamp_of(msg.header), pos, quat


def ref_decode_segment_frame(raw: bytes) -> SegmentFrame:
    stamp, pos, quat = ref_pose_array_decode(raw, len(SEGMENT_NAMES) + len(JOINT_NAMES))
    ns = len(SEGMENT_NAMES)
    return SegmentFrame(stamp, pos[:ns], wire.quaternion_z_axis(quat[:ns]), pos[ns:])


def ref_decode_com(raw: bytes) -> tuple[ComSample, str | None, float, float]:
    msg: Any = wire.TS.deserialize_cdr(raw, wire.JOINT_STATE)
    assert tuple(msg.name) == wire.COM_FIELDS
    p, v = np.asarray(msg.position, dtype=np.float64), np.asarray(msg.velocity, dtype=np.float64)
    stance = {1.0: 'left', 2.0: 'right'}.get(float(p[10]))
    sample = ComSample(wire.stamp_of(msg.header), p[1:4].copy(), v[1:4].copy(), p[4:7].copy(), v[4:7].copy(),
                       p[7:10].copy(), v[7:10].copy(), bool(p[11] == 1.0),
                       np.array([p[12], v[12], p[13], p[14]]), p[15:18].copy(), v[15:18].copy())
    return sample, stance, float(p[0]), float(v[0])


# --------------------------------------------------------------------------- random records
def _sprinkle(rng: np.random.Generator, a: np.ndarray, p: float = 0.15) -> np.ndarray:
    """Replace a fraction of the entries by special values (NaN, -0, inf, subnormals, ...)."""
    mask = rng.random(a.shape) < p
    a[mask] = rng.choice(SPECIAL, size=int(mask.sum()))
    return a


def _axes(rng: np.random.Generator) -> np.ndarray:
    ax = rng.normal(size=(7, 3))
    ax /= np.linalg.norm(ax, axis=1, keepdims=True)
    kind = rng.integers(0, 10, size=7)
    ax[kind == 0] = np.nan                                  # segment missing
    ax[kind == 1] = (0.0, 0.0, -1.0)                        # 180 deg (the flip branch)
    ax[kind == 2] = (0.0, -0.0, 1.0)                        # identity, with a negative zero
    ax[kind == 3] = (3e-5, -2e-5, -1.0)                     # w = 1 + z just around 1e-9
    ax[kind == 4] = (-0.0, 0.0, -0.0)                       # degenerate
    ax[kind == 5] *= rng.uniform(0.1, 10.0)                 # not unit
    ax[kind == 6] = _sprinkle(rng, ax[kind == 6], 0.5)      # odd components
    return ax


def rand_frame(rng: np.random.Generator, stamp: int | None = None) -> SegmentFrame:
    stamp = int(rng.integers(-(2**31) * NS_PER_S, (2**31) * NS_PER_S)) if stamp is None else stamp
    return SegmentFrame(stamp, _sprinkle(rng, rng.normal(size=(7, 3))), _axes(rng),
                        _sprinkle(rng, rng.normal(size=(10, 3))))


def com_sample(stamp: int, arrays: list[Any], interpolated: bool = False) -> ComSample:
    """ComSample(stamp, lab, lab_vel, rel_left, rel_left_vel, rel_right, rel_right_vel, interpolated[, noise,
    hat_sens, hat_sens_vel])."""
    return ComSample(stamp, *arrays[:6], interpolated, *arrays[6:9])  # type: ignore[call-arg, arg-type, misc]


def rand_com(rng: np.random.Generator, stamp: int | None = None) -> tuple[ComSample, str | None, float, float]:
    stamp = int(rng.integers(-(2**31) * NS_PER_S, (2**31) * NS_PER_S)) if stamp is None else stamp
    arrays = [_sprinkle(rng, rng.normal(size=3)) for _ in range(6)]
    arrays += [_sprinkle(rng, rng.normal(size=4)), _sprinkle(rng, rng.normal(size=3)),
               _sprinkle(rng, rng.normal(size=3))]
    sample = com_sample(stamp, arrays, bool(rng.integers(2)))
    stance = [None, 'left', 'right'][int(rng.integers(3))]
    com_x, com_xdot = _sprinkle(rng, rng.normal(size=2), 0.3).tolist()
    return sample, stance, com_x, com_xdot


def bits(a: Any) -> bytes:
    """Exact bytes of a float array or float (NaN payloads and signed zeros included)."""
    arr = np.asarray(a)
    assert arr.dtype == np.float64, arr.dtype
    return arr.tobytes()


def assert_frames_identical(a: SegmentFrame, b: SegmentFrame) -> None:
    assert a.stamp_ns == b.stamp_ns
    for name in ('seg_com', 'seg_axis', 'joints'):
        x, y = getattr(a, name), getattr(b, name)
        assert x.shape == y.shape and bits(x) == bits(y), name


def assert_com_identical(a: tuple[Any, ...], b: tuple[Any, ...]) -> None:
    sa, sb = a[0], b[0]
    assert sa.stamp_ns == sb.stamp_ns and sa.interpolated == sb.interpolated
    for name in ('lab', 'lab_vel', 'rel_left', 'rel_left_vel', 'rel_right', 'rel_right_vel', 'noise', 'hat_sens',
                 'hat_sens_vel'):
        x, y = getattr(sa, name), getattr(sb, name)
        assert x.shape == y.shape == ((4,) if name == 'noise' else (3,)) and bits(x) == bits(y), name
    assert a[1] == b[1]
    assert bits(a[2]) == bits(b[2]) and bits(a[3]) == bits(b[3])


# --------------------------------------------------------------------------- byte identity
@pytest.mark.parametrize('seed', range(40))
def test_segments_and_segment_frame_bytes_equal_rosbags(seed: int) -> None:
    rng = np.random.default_rng(seed)
    for stamp in [*STAMPS, None]:
        frame = rand_frame(rng, stamp)
        assert wire.encode_segments(frame) == ref_encode_segments(frame)
        assert wire.encode_segment_frame(frame) == ref_encode_segment_frame(frame)
        assert wire.encode_segments_and_frame(frame) == (ref_encode_segments(frame), ref_encode_segment_frame(frame))
    assert wire.FRAME_POSES == len(SEGMENT_NAMES) + len(JOINT_NAMES) == 17


@pytest.mark.parametrize('seed', range(40))
def test_com_bytes_equal_rosbags(seed: int) -> None:
    rng = np.random.default_rng(1000 + seed)
    for stamp in [*STAMPS, None]:
        args = rand_com(rng, stamp)
        assert wire.encode_com(*args) == ref_encode_com(*args)


def test_quaternion_is_axis_to_quaternion_bit_for_bit() -> None:
    """The per-row quaternion in encode_segments is core.segments.axis_to_quaternion, bit for bit."""
    rng = np.random.default_rng(7)
    for _ in range(3000):
        frame = rand_frame(rng)
        raw = wire.encode_segments(frame)
        quats = np.frombuffer(raw, '<f8', 49, 28).reshape(7, 7)[:, 3:]
        assert bits(quats.copy()) == bits(axis_to_quaternion(frame.seg_axis))


def test_mixed_sign_nan_axes() -> None:
    frame = rand_frame(np.random.default_rng(3))
    axis = frame.seg_axis.copy()
    axis[0] = (NEG_NAN, np.nan, NEG_NAN)
    axis[1] = (0.5, NEG_NAN, 0.2)
    axis[2] = (NEG_NAN, 0.1, np.nan)
    frame = SegmentFrame(frame.stamp_ns, frame.seg_com, axis, frame.joints)
    assert wire.encode_segments(frame) == ref_encode_segments(frame)
    assert wire.encode_segment_frame(frame) == ref_encode_segment_frame(frame)


def test_encoders_accept_array_likes_and_other_dtypes() -> None:
    rng = np.random.default_rng(11)
    frame = rand_frame(rng, 123)
    as_lists = SegmentFrame(np.int64(123), frame.seg_com.tolist(), frame.seg_axis.tolist(),  # type: ignore[arg-type]
                            frame.joints.tolist())
    assert wire.encode_segments(as_lists) == wire.encode_segments(frame)
    assert wire.encode_segment_frame(as_lists) == wire.encode_segment_frame(frame)
    f32 = SegmentFrame(5, frame.seg_com.astype(np.float32), frame.seg_axis.astype(np.float32),
                       frame.joints.astype(np.float32))
    assert wire.encode_segments(f32) == ref_encode_segments(f32)
    assert wire.encode_segment_frame(f32) == ref_encode_segment_frame(f32)
    sample, stance, x, xd = rand_com(rng, 77)
    listy = com_sample(77, [list(getattr(sample, n)) for n in
                            ('lab', 'lab_vel', 'rel_left', 'rel_left_vel', 'rel_right', 'rel_right_vel',
                             'noise', 'hat_sens', 'hat_sens_vel')],
                       sample.interpolated)
    assert wire.encode_com(listy, stance, x, xd) == wire.encode_com(sample, stance, x, xd)
    x32: Any = np.float32(0.1)
    assert wire.encode_com(sample, stance, x32, 2) == ref_encode_com(sample, stance, x32, 2)


def test_other_pose_counts_encode_as_segments_not_as_a_segment_frame() -> None:
    rng = np.random.default_rng(5)
    for n in (0, 1, 3, 12):
        frame = SegmentFrame(-7, rng.normal(size=(n, 3)), _axes(rng)[:1].repeat(n, 0), rng.normal(size=(n, 3)))
        assert wire.encode_segments(frame) == ref_encode_segments(frame)
        with pytest.raises(InputError, match='segment_frame: needs 7 segments and 10 joints'):
            wire.encode_segment_frame(frame)


# --------------------------------------------------------------------------- decoding
@pytest.mark.parametrize('seed', range(20))
def test_decoders_match_rosbags_reference(seed: int) -> None:
    rng = np.random.default_rng(2000 + seed)
    for stamp in [*STAMPS, None]:
        frame = rand_frame(rng, stamp)
        seg, raw = wire.encode_segments(frame), wire.encode_segment_frame(frame)
        got = wire.decode_segment_frame(raw)
        assert_frames_identical(got, ref_decode_segment_frame(raw))
        stamp_p, com_p, joints_p = wire.decode_frame_positions(raw)
        assert stamp_p == got.stamp_ns and bits(com_p) == bits(got.seg_com) and bits(joints_p) == bits(got.joints)
        assert wire.pose_array_stamp(seg) == wire.pose_array_stamp(raw) == frame.stamp_ns
        com = wire.encode_com(*rand_com(rng, stamp))
        assert_com_identical(wire.decode_com(com), ref_decode_com(com))


def test_round_trip_bit_for_bit() -> None:
    rng = np.random.default_rng(99)
    for stamp in [*STAMPS, *(None,) * 200]:
        frame = rand_frame(rng, stamp)
        got = wire.decode_segment_frame(wire.encode_segment_frame(frame))
        assert got.stamp_ns == frame.stamp_ns
        assert bits(got.seg_com) == bits(frame.seg_com)       # NaN positions (and payloads) preserved
        assert bits(got.joints) == bits(frame.joints)
        # the axis goes through a quaternion: exactly quaternion_z_axis(axis_to_quaternion(axis)) ...
        assert bits(got.seg_axis) == bits(wire.quaternion_z_axis(axis_to_quaternion(frame.seg_axis)))
        # ... which is the axis itself to rounding, for unit axes
        unit = np.isclose(np.linalg.norm(frame.seg_axis, axis=1), 1.0) & (frame.seg_axis[:, 2] > -1 + 1e-6)
        np.testing.assert_allclose(got.seg_axis[unit], frame.seg_axis[unit], atol=1e-12)
        assert np.isnan(got.seg_axis[np.isnan(frame.seg_axis).all(axis=1)]).all()  # missing stays missing
        args = rand_com(rng, stamp)
        assert_com_identical(wire.decode_com(wire.encode_com(*args)), args)


def test_decoders_accept_other_frame_ids_big_endian_and_buffers() -> None:
    rng = np.random.default_rng(21)
    frame = rand_frame(rng, -3 * NS_PER_S + 5)
    sample, stance, x, xd = rand_com(rng, frame.stamp_ns)
    want = wire.decode_segment_frame(wire.encode_segment_frame(frame))
    want_com = wire.decode_com(wire.encode_com(sample, stance, x, xd))
    positions, quats = ref_frame_poses(frame)
    for frame_id in ('', 'a', 'ab', 'abc', 'abcd', 'lab_frame', 'μ-frame'):
        for le in (True, False):
            seg = bytes(wire.TS.serialize_cdr(ref_pose_array(frame.stamp_ns, positions, quats, frame_id),
                                              wire.POSE_ARRAY, little_endian=le))
            com = bytes(wire.TS.serialize_cdr(ref_joint_state(sample, stance, x, xd, frame_id),
                                              wire.JOINT_STATE, little_endian=le))
            assert seg[1] == (1 if le else 0)
            kinds: tuple[Any, ...] = (bytes, bytearray, memoryview)
            for kind in kinds:
                assert_frames_identical(wire.decode_segment_frame(kind(seg)), want)
                assert_com_identical(wire.decode_com(kind(com)), want_com)
                assert wire.pose_array_stamp(kind(seg)) == frame.stamp_ns


def _fill_padding(raw: bytes, spans: list[tuple[int, int]]) -> bytes:
    buf = bytearray(raw)
    for a, b in spans:
        assert not any(buf[a:b]), 'not padding'
        buf[a:b] = b'\xee' * (b - a)
    return bytes(buf)


def _com_padding(raw: bytes) -> list[tuple[int, int]]:
    """Absolute spans of the padding bytes of a wire JointState (frame_id, names, velocity count)."""
    spans, p = [], 8 + 4 + 6            # payload position after frame_id 'mocap'
    spans.append((4 + p, 4 + p + 2))
    p = 20 + 4
    for name in wire.COM_FIELDS:
        p += 4 + len(name) + 1
        q = (p + 3) & ~3
        if q > p:
            spans.append((4 + p, 4 + q))
        p = q
    p = (p + 4 + 7) & ~7 + 0            # position data
    p += 8 * len(wire.COM_FIELDS) + 4   # after the velocity count
    spans.append((4 + p, 4 + p + 4))
    return spans


def test_padding_bytes_are_not_trusted() -> None:
    """rmw (Fast-CDR) leaves padding uninitialised: the decoders must ignore it."""
    rng = np.random.default_rng(4)
    frame = rand_frame(rng, 42)
    raw = wire.encode_segment_frame(frame)
    want = wire.decode_segment_frame(raw)
    garbled = _fill_padding(raw, [(22, 24)])  # frame_id 'mocap' padding
    assert_frames_identical(wire.decode_segment_frame(garbled), want)
    com = wire.encode_com(*rand_com(rng, 42))
    spans = _com_padding(com)
    assert len(spans) > 5
    assert_com_identical(wire.decode_com(_fill_padding(com, spans)), wire.decode_com(com))


def test_trailing_bytes_tolerated() -> None:
    frame = rand_frame(np.random.default_rng(8), 9)
    raw = wire.encode_segment_frame(frame)
    want = wire.decode_segment_frame(raw)
    assert_frames_identical(wire.decode_segment_frame(raw + bytes(8)), want)
    assert_frames_identical(wire.decode_segment_frame(raw + b'\x01\x02\x03\x04'), want)
    com = wire.encode_com(*rand_com(np.random.default_rng(8), 9))
    assert_com_identical(wire.decode_com(com + bytes(4)), wire.decode_com(com))


# --------------------------------------------------------------------------- malformed input
def _frame_and_com() -> tuple[bytes, bytes, bytes]:
    rng = np.random.default_rng(12)
    frame = rand_frame(rng, 1_000)
    return wire.encode_segments(frame), wire.encode_segment_frame(frame), wire.encode_com(*rand_com(rng, 1_000))


def test_truncated_messages_raise_input_error() -> None:
    seg, frame_raw, com = _frame_and_com()
    for n in range(len(frame_raw)):
        with pytest.raises(InputError, match='segment_frame'):
            wire.decode_segment_frame(frame_raw[:n])
    for n in range(len(com)):
        with pytest.raises(InputError, match='/ballistic/com'):
            wire.decode_com(com[:n])
    for n in range(12):
        with pytest.raises(InputError, match='truncated'):
            wire.pose_array_stamp(seg[:n])


def test_wrong_pose_count() -> None:
    seg, _frame_raw, _ = _frame_and_com()
    with pytest.raises(InputError, match='segment_frame: expected 17 poses, got 7'):
        wire.decode_segment_frame(seg)   # a /ballistic/segments message on the segment-frame topic


@pytest.mark.parametrize('names', [('a', 'b'), (), wire.COM_FIELDS[:-1], (*wire.COM_FIELDS, 'extra'),
                                   ('com_y', *wire.COM_FIELDS[1:]), tuple(reversed(wire.COM_FIELDS))])
def test_com_wrong_names(names: tuple[str, ...]) -> None:
    sample, stance, x, xd = rand_com(np.random.default_rng(1), 5)
    raw = bytes(wire.TS.serialize_cdr(ref_joint_state(sample, stance, x, xd, names=names), wire.JOINT_STATE))
    with pytest.raises(InputError, match='/ballistic/com: unexpected JointState names'):
        wire.decode_com(raw)


N_COM = len(wire.COM_FIELDS)


@pytest.mark.parametrize('n_pos,n_vel', [(0, 0), (N_COM - 1, N_COM), (N_COM, N_COM - 1), (N_COM + 1, N_COM),
                                         (N_COM, 0)])
def test_com_wrong_value_counts(n_pos: int, n_vel: int) -> None:
    msg = wire._JointState(header=wire.header(5), name=list(wire.COM_FIELDS),
                           position=np.ones(n_pos), velocity=np.ones(n_vel), effort=np.zeros(0))
    with pytest.raises(InputError, match=rf'/ballistic/com: expected {N_COM} (positions|velocities), got'):
        wire.decode_com(bytes(wire.TS.serialize_cdr(msg, wire.JOINT_STATE)))


def test_com_effort_present_is_fine_but_must_fit() -> None:
    sample, stance, x, xd = rand_com(np.random.default_rng(2), 5)
    msg = ref_joint_state(sample, stance, x, xd)
    msg.effort = np.arange(12, dtype=np.float64)
    raw = bytes(wire.TS.serialize_cdr(msg, wire.JOINT_STATE))
    assert_com_identical(wire.decode_com(raw), wire.decode_com(wire.encode_com(sample, stance, x, xd)))
    with pytest.raises(InputError, match='truncated'):
        wire.decode_com(raw[:-8])


@pytest.mark.parametrize('raw', [b'', b'\x00', b'\x00\x01\x00', b'\x01\x00\x00\x00' + bytes(400),
                                 b'\x00\x07\x00\x00' + bytes(400), b'\xff' * 500])
def test_not_cdr(raw: bytes) -> None:
    for decode in (wire.decode_segment_frame, wire.decode_frame_positions, wire.decode_com, wire.pose_array_stamp):
        with pytest.raises(InputError):
            decode(raw)


def test_bad_frame_id_length() -> None:
    _seg, frame_raw, com = _frame_and_com()
    for raw, decode in ((frame_raw, wire.decode_segment_frame), (com, wire.decode_com)):
        for length in (0, 2**32 - 1, len(raw)):
            bad = raw[:12] + struct.pack('<I', length) + raw[16:]
            with pytest.raises(InputError, match='frame_id'):
                decode(bad)


def test_fuzzed_messages_raise_only_input_error() -> None:
    _seg, frame_raw, com = _frame_and_com()
    rng = np.random.default_rng(31)
    for _ in range(3000):
        which = int(rng.integers(2))
        buf = bytearray((frame_raw, com)[which])
        for _ in range(int(rng.integers(1, 4))):
            i = int(rng.integers(4, len(buf)))
            if rng.random() < 0.5:
                buf[i] = int(rng.integers(256))
            else:  # a length / count field blown up
                buf[i:i + 4] = struct.pack('<I', int(rng.choice([0, 1, 7, 10, 12, 255, 2**31, 2**32 - 1])))[:4]
        if rng.random() < 0.3:
            del buf[int(rng.integers(4, len(buf))):]
        raw = bytes(buf)
        try:
            if which == 1:
                wire.decode_com(raw)
            else:
                wire.decode_segment_frame(raw)
        except InputError as exc:
            assert '\n' not in str(exc)


def test_encoders_reject_bad_records() -> None:
    rng = np.random.default_rng(0)
    frame = rand_frame(rng, 0)
    sample, stance, x, xd = rand_com(rng, 0)
    for stamp in ((2**31) * NS_PER_S, -(2**31) * NS_PER_S - 1, 10**30):
        with pytest.raises(InputError, match='does not fit builtin_interfaces/Time'):
            wire.encode_segments(SegmentFrame(stamp, frame.seg_com, frame.seg_axis, frame.joints))
        with pytest.raises(InputError, match='does not fit builtin_interfaces/Time'):
            wire.encode_segment_frame(SegmentFrame(stamp, frame.seg_com, frame.seg_axis, frame.joints))
        with pytest.raises(InputError, match='does not fit builtin_interfaces/Time'):
            wire.encode_com(com_sample(stamp, [sample.lab] * 6), stance, x, xd)
    with pytest.raises(InputError, match=r'must be \(N, 3\)'):
        wire.encode_segments(SegmentFrame(0, np.zeros((7, 4)), frame.seg_axis, frame.joints))
    with pytest.raises(InputError, match=r'must be \(N, 3\)'):
        wire.encode_segments(SegmentFrame(0, frame.seg_com, np.zeros(7), frame.joints))
    with pytest.raises(InputError, match='7 COM rows but 6 axes'):
        wire.encode_segments(SegmentFrame(0, frame.seg_com, frame.seg_axis[:6], frame.joints))
    for joints in (np.zeros((10, 2)), np.zeros((10, 4)), np.zeros(10), np.zeros((10, 3, 1))):
        with pytest.raises(InputError, match=r'must be \(N, 3\)'):
            wire.encode_segment_frame(SegmentFrame(0, frame.seg_com, frame.seg_axis, joints))
    with pytest.raises(InputError, match='7 COM rows but 6 axes'):
        wire.encode_segment_frame(SegmentFrame(0, frame.seg_com, frame.seg_axis[:6], frame.joints))
    with pytest.raises(InputError, match='/ballistic/com'):
        wire.encode_com(com_sample(0, [np.zeros(2)] + [sample.lab] * 5), stance, x, xd)


# --------------------------------------------------------------------------- rclpy interoperability
def _rclpy_types() -> tuple[Any, Any, Any, Any]:
    pytest.importorskip('rclpy')
    from rclpy.serialization import deserialize_message, serialize_message
    geometry_msgs = pytest.importorskip('geometry_msgs.msg')
    sensor_msgs = pytest.importorskip('sensor_msgs.msg')
    return deserialize_message, serialize_message, geometry_msgs.PoseArray, sensor_msgs.JointState


def test_rclpy_reads_wire_bytes() -> None:
    deserialize_message, _, PoseArray, JointState = _rclpy_types()
    rng = np.random.default_rng(50)
    for stamp in STAMPS:
        frame = rand_frame(rng, stamp)
        for raw, positions, quats in ((wire.encode_segments(frame), frame.seg_com, axis_to_quaternion(frame.seg_axis)),
                                      (wire.encode_segment_frame(frame), *ref_frame_poses(frame))):
            msg = deserialize_message(raw, PoseArray)
            assert msg.header.frame_id == 'mocap'
            assert msg.header.stamp.sec * NS_PER_S + msg.header.stamp.nanosec == stamp
            got = np.array([[p.position.x, p.position.y, p.position.z, p.orientation.x, p.orientation.y,
                             p.orientation.z, p.orientation.w] for p in msg.poses])
            want_q = np.tile([0.0, 0.0, 0.0, 1.0], (len(positions), 1)) if quats is None else quats
            assert bits(got) == bits(np.hstack([positions, want_q]))
        sample, stance, x, xd = rand_com(rng, stamp)
        msg = deserialize_message(wire.encode_com(sample, stance, x, xd), JointState)
        assert tuple(msg.name) == wire.COM_FIELDS and len(msg.effort) == 0
        assert msg.header.stamp.sec * NS_PER_S + msg.header.stamp.nanosec == stamp
        ref = ref_joint_state(sample, stance, x, xd)
        assert bits(np.array(msg.position)) == bits(ref.position)
        assert bits(np.array(msg.velocity)) == bits(ref.velocity)


def test_wire_reads_rclpy_bytes() -> None:
    deserialize_message, serialize_message, PoseArray, JointState = _rclpy_types()
    rng = np.random.default_rng(51)
    for stamp in STAMPS:
        frame = rand_frame(rng, stamp)
        seg, raw = wire.encode_segments(frame), wire.encode_segment_frame(frame)
        msgs = [deserialize_message(seg, PoseArray), deserialize_message(raw, PoseArray)]
        for m in msgs:
            m.header.frame_id = 'x' * int(rng.integers(0, 9))  # exercise the alignment after frame_id
        raw_seg, raw_frame = serialize_message(msgs[0]), serialize_message(msgs[1])
        assert_frames_identical(wire.decode_segment_frame(raw_frame), wire.decode_segment_frame(raw))
        assert wire.pose_array_stamp(raw_seg) == stamp
        args = rand_com(rng, stamp)
        com = wire.encode_com(*args)
        msg = deserialize_message(com, JointState)
        msg.header.frame_id = 'lab'
        # rclpy's bytes differ from ours (uninitialised padding, trailing bytes the rosbags path rejected)
        assert_com_identical(wire.decode_com(serialize_message(msg)), wire.decode_com(com))


def test_wire_imports_no_rclpy() -> None:
    code = 'import sys, ballistic_ros.wire; assert "rclpy" not in sys.modules'
    subprocess.run([sys.executable, '-c', code], check=True)
