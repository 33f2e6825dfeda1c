"""ballistic_ros.bagio: writing and reading rosbag2 bags (mcap, sqlite3) and the CDR fast paths."""

from __future__ import annotations

import sqlite3
from pathlib import Path

import numpy as np
import pytest

from ballistic_ros import bagio
from ballistic_ros.core.errors import BagError, InputError

T0 = 1_700_000_000_123_456_789  # ns; exercises sec/nanosec splitting
MARKERS = '/mocap/markers'
HEEL = '/insole/left/heel'
TOE = '/insole/left/toe'


def _clouds(n_frames: int = 6, n_points: int = 14, seed: int = 3) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    frames = []
    for i in range(n_frames):
        xyz = rng.normal(scale=0.7, size=(n_points, 3))
        if i == 2:
            xyz[4] = np.nan  # occluded (NaN)
        if i == 3:
            xyz[5] = 0.0  # occluded ((0, 0, 0) convention of several drivers)
        frames.append(xyz)
    return frames


def _write_sample_bag(path: Path, storage: str) -> dict[str, list[tuple[int, object]]]:
    """A bag whose topics are written out of log-time order; returns what was written per topic."""
    written: dict[str, list[tuple[int, object]]] = {MARKERS: [], HEEL: [], TOE: []}
    with bagio.open_writer(path, storage) as bag:
        bag.add_topic(MARKERS, bagio.POINTCLOUD2)
        for i, xyz in enumerate(_clouds()):
            stamp = T0 + i * 10_000_000
            bag.write_pointcloud(MARKERS, stamp, xyz)
            written[MARKERS].append((stamp, xyz))
        # Loads at 500 Hz, written after all markers (earlier log times than the last markers).
        for i in range(30):
            stamp = T0 + 1_000_000 + i * 2_000_000
            for topic, fz in ((HEEL, 400.0 + i), (TOE, -0.25 * i)):
                bag.write_wrench(topic, stamp, fz, frame_id=topic.strip('/').replace('/', '_'))
                written[topic].append((stamp, fz))
    return written


@pytest.fixture(params=['mcap', 'sqlite3'])
def sample_bag(request: pytest.FixtureRequest, tmp_path: Path) -> tuple[Path, dict]:
    path = tmp_path / f'bag_{request.param}'
    return path, _write_sample_bag(path, request.param)


def test_topics_and_log_time_order(sample_bag: tuple[Path, dict]) -> None:
    path, written = sample_bag
    assert bagio.bag_topics(path) == {
        MARKERS: 'sensor_msgs/msg/PointCloud2',
        HEEL: 'geometry_msgs/msg/WrenchStamped',
        TOE: 'geometry_msgs/msg/WrenchStamped',
    }
    rows = list(bagio.iter_raw(path))
    assert len(rows) == sum(len(v) for v in written.values())
    times = [t for _, _, t, _ in rows]
    assert times == sorted(times), 'iter_raw must yield in log-time order'
    for topic, items in written.items():
        assert [t for tp, _, t, _ in rows if tp == topic] == [s for s, _ in items]
    start, end, count = bagio.bag_time_range(path)
    assert (start, end, count) == (min(times), max(times), len(rows))


def test_topic_filter_and_time_window(sample_bag: tuple[Path, dict]) -> None:
    path, written = sample_bag
    only = list(bagio.iter_raw(path, topics=[HEEL]))
    assert {tp for tp, *_ in only} == {HEEL}
    assert len(only) == len(written[HEEL])
    lo, hi = T0 + 20_000_000, T0 + 40_000_000
    window = list(bagio.iter_raw(path, topics=[MARKERS], start_ns=lo, stop_ns=hi))
    assert [t for *_, t, _ in window] == [s for s, _ in written[MARKERS] if lo <= s < hi]
    with pytest.raises(BagError, match='/nope'):
        list(bagio.iter_raw(path, topics=['/nope']))


def test_fast_decoders_equal_rosbags(sample_bag: tuple[Path, dict]) -> None:
    path, written = sample_bag
    store = bagio.bag_typestore(path)
    clouds = iter(written[MARKERS])
    n_cloud = n_wrench = 0
    for topic, msgtype, log_ns, raw in bagio.iter_raw(path):
        msg = bagio.deserialize(raw, msgtype, store)
        # Our encoder produces exactly what rosbags' serialiser produces for the same message.
        assert bytes(store.serialize_cdr(msg, msgtype, little_endian=True)) == raw
        header_ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        assert header_ns == log_ns, 'log time must be the capture (header) stamp'
        if msgtype == bagio.POINTCLOUD2:
            stamp, frame, xyz = bagio.decode_pointcloud_xyz(raw)
            ref = msg.data.view('<f4').reshape(msg.width, 3).astype(np.float64)
            assert (stamp, frame) == (header_ns, msg.header.frame_id) == (log_ns, 'mocap')
            assert xyz.dtype == np.float64 and xyz.shape == (14, 3)
            np.testing.assert_array_equal(xyz, ref)
            _, expected = next(clouds)
            np.testing.assert_array_equal(xyz, np.asarray(expected, np.float32).astype(np.float64))
            assert (msg.height, msg.width, msg.point_step, msg.row_step) == (1, 14, 12, 168)
            assert [(f.name, f.offset, f.datatype, f.count) for f in msg.fields] == [
                ('x', 0, 7, 1), ('y', 4, 7, 1), ('z', 8, 7, 1)]
            assert msg.is_bigendian is False
            assert msg.is_dense is bool(np.isfinite(expected).all())
            n_cloud += 1
        else:
            stamp, frame, fz = bagio.decode_wrench_fz(raw)
            assert (stamp, frame, fz) == (header_ns, msg.header.frame_id, msg.wrench.force.z)
            assert topic.strip('/').replace('/', '_') == frame
            n_wrench += 1
    assert (n_cloud, n_wrench) == (6, 60)


def test_bytes_are_what_rclpy_deserialises(tmp_path: Path) -> None:
    """The bytes bag_play publishes as they are must be valid ROS 2 messages."""
    serialization = pytest.importorskip('rclpy.serialization')
    from geometry_msgs.msg import WrenchStamped
    from sensor_msgs.msg import PointCloud2

    xyz = _clouds(1)[0]
    cloud = serialization.deserialize_message(bagio.encode_pointcloud_xyz(T0, xyz), PointCloud2)
    assert (cloud.header.stamp.sec, cloud.header.stamp.nanosec) == divmod(T0, 1_000_000_000)
    assert cloud.width == 14 and cloud.point_step == 12 and cloud.header.frame_id == 'mocap'
    got = np.frombuffer(bytes(cloud.data), '<f4').reshape(14, 3)
    np.testing.assert_array_equal(got, xyz.astype(np.float32))
    # And the other way round: rclpy's serialisation decodes with the fast path.
    assert np.array_equal(bagio.decode_pointcloud_xyz(serialization.serialize_message(cloud))[2],
                          got.astype(np.float64))
    wrench = serialization.deserialize_message(bagio.encode_wrench_fz(T0, 612.5, 'heel'), WrenchStamped)
    assert wrench.wrench.force.z == 612.5 and wrench.header.frame_id == 'heel'
    assert bagio.decode_wrench_fz(serialization.serialize_message(wrench)) == (T0, 'heel', 612.5)


def _pointcloud(store, fields, point_step, data, width, bigendian=False, height=1):
    types = store.types
    header = types['std_msgs/msg/Header'](
        stamp=types['builtin_interfaces/msg/Time'](sec=12, nanosec=345), frame_id='mocap')
    pf = types['sensor_msgs/msg/PointField']
    return types['sensor_msgs/msg/PointCloud2'](
        header=header, height=height, width=width,
        fields=[pf(name=n, offset=o, datatype=d, count=1) for n, o, d in fields],
        is_bigendian=bigendian, point_step=point_step, row_step=point_step * width,
        data=np.frombuffer(data, np.uint8), is_dense=True)


def test_pointcloud_extra_fields_and_big_endian() -> None:
    store = bagio.default_typestore()
    pts = np.arange(15, dtype=np.float64).reshape(5, 3) / 7
    rec = np.zeros(5, dtype=[('x', '<f4'), ('y', '<f4'), ('z', '<f4'), ('intensity', '<f4')])
    rec['x'], rec['y'], rec['z'], rec['intensity'] = pts[:, 0], pts[:, 1], pts[:, 2], 9.0
    msg = _pointcloud(store, [('x', 0, 7), ('y', 4, 7), ('z', 8, 7), ('intensity', 12, 7)], 16,
                      rec.tobytes(), 5)
    expect = pts.astype(np.float32).astype(np.float64)
    for little in (True, False):  # CDR little-endian and big-endian encapsulation
        raw = bytes(store.serialize_cdr(msg, bagio.POINTCLOUD2, little_endian=little))
        stamp, frame, xyz = bagio.decode_pointcloud_xyz(raw)
        assert (stamp, frame) == (12_000_000_345, 'mocap')
        np.testing.assert_array_equal(xyz, expect)
    big = _pointcloud(store, [('x', 0, 7), ('y', 4, 7), ('z', 8, 7)], 12,
                      pts.astype('>f4').tobytes(), 5, bigendian=True)
    np.testing.assert_array_equal(
        bagio.decode_pointcloud_xyz(bytes(store.serialize_cdr(big, bagio.POINTCLOUD2)))[2], expect)
    # Trailing alignment padding (as DDS delivers it) is ignored.
    raw = bagio.encode_pointcloud_xyz(5, pts) + b'\x00\x00\x00'
    np.testing.assert_array_equal(bagio.decode_pointcloud_xyz(raw)[2], expect)


@pytest.mark.parametrize(('fields', 'point_step', 'why'), [
    ([('x', 0, 8), ('y', 8, 8), ('z', 16, 8)], 24, 'FLOAT64 fields'),
    ([('y', 0, 7), ('x', 4, 7), ('z', 8, 7)], 12, 'swapped offsets'),
    ([('x', 0, 7), ('y', 4, 7)], 12, 'no z'),
    ([('x', 0, 7), ('y', 4, 7), ('z', 8, 7)], 8, 'point_step < 12'),
])
def test_pointcloud_bad_layout_is_input_error(fields, point_step, why) -> None:
    store = bagio.default_typestore()
    msg = _pointcloud(store, fields, point_step, bytes(point_step * 4), 4)
    raw = bytes(store.serialize_cdr(msg, bagio.POINTCLOUD2))
    with pytest.raises(InputError) as err:
        bagio.decode_pointcloud_xyz(raw)
    assert '\n' not in str(err.value), why


def test_truncated_and_garbage_messages_are_input_errors() -> None:
    raw = bagio.encode_pointcloud_xyz(T0, np.ones((14, 3)))
    for bad in (raw[:60], raw[:-20], b'', b'\x07\x07\x00\x00' + raw[4:]):
        with pytest.raises(InputError):
            bagio.decode_pointcloud_xyz(bad)
    store = bagio.default_typestore()
    short = _pointcloud(store, [('x', 0, 7), ('y', 4, 7), ('z', 8, 7)], 12, bytes(24), 14)
    with pytest.raises(InputError, match='data holds'):
        bagio.decode_pointcloud_xyz(bytes(store.serialize_cdr(short, bagio.POINTCLOUD2)))
    wrench = bagio.encode_wrench_fz(T0, 1.0, 'x')
    with pytest.raises(InputError):
        bagio.decode_wrench_fz(wrench[:-8])
    with pytest.raises(InputError):
        bagio.encode_pointcloud_xyz(T0, np.ones((14, 2)))


def _wrench_outcome(decode, raw: bytes) -> object:
    try:
        return decode(raw)
    except InputError as err:
        return ('InputError', str(err))


def test_wrench_direct_path_equals_the_cdr_reader() -> None:
    """decode_wrench_fz's little-endian direct path gives what the general CDR reader gives (values or the
    same error) for every frame id length across the 8-byte alignment, both endiannesses (rosbags'
    serialiser) and every truncation."""
    store = bagio.default_typestore()
    types = store.types
    seen_direct = 0
    for n in range(0, 18):
        frame_id = 'f' * n
        for little in (True, False):
            stamp = types['builtin_interfaces/msg/Time'](sec=1_700_000_000, nanosec=123_456_789)
            header = types['std_msgs/msg/Header'](stamp=stamp, frame_id=frame_id)
            vec = types['geometry_msgs/msg/Vector3']
            wrench = types['geometry_msgs/msg/Wrench'](force=vec(x=1.5, y=-2.25, z=612.125 + n),
                                                       torque=vec(x=0.5, y=0.25, z=-0.125))
            msg = types['geometry_msgs/msg/WrenchStamped'](header=header, wrench=wrench)
            raw = bytes(store.serialize_cdr(msg, 'geometry_msgs/msg/WrenchStamped', little_endian=little))
            assert bagio.decode_wrench_fz(raw) == (T0, frame_id, 612.125 + n)
            seen_direct += little
            for cut in range(len(raw)):
                assert _wrench_outcome(bagio.decode_wrench_fz, raw[:cut]) == \
                    _wrench_outcome(bagio._decode_wrench_fz_cdr, raw[:cut]), (n, little, cut)
            assert bagio.decode_wrench_fz(bytearray(raw)) == bagio.decode_wrench_fz(memoryview(raw))
    assert seen_direct == 18


def test_write_msg_generic_and_qos(tmp_path: Path) -> None:
    store = bagio.default_typestore()
    types = store.types
    path = tmp_path / 'generic'
    status = types['diagnostic_msgs/msg/DiagnosticStatus'](
        level=1, name='ballistic_ros/step', message='the condition fails', hardware_id='s01',
        values=[types['diagnostic_msgs/msg/KeyValue'](key='holds', value='false')])
    header = types['std_msgs/msg/Header'](
        stamp=types['builtin_interfaces/msg/Time'](sec=3, nanosec=5), frame_id='')
    arr = types['diagnostic_msgs/msg/DiagnosticArray'](header=header, status=[status])
    with bagio.open_writer(path, 'sqlite3') as bag:
        bag.add_topic('/ballistic/warnings', 'diagnostic_msgs/msg/DiagnosticArray', qos='transient_local')
        bag.write_msg('/ballistic/warnings', 3_000_000_005, arr)
        bag.write('/ballistic/warnings', 4_000_000_000, bytes(store.serialize_cdr(arr, arr.__msgtype__)))
        with pytest.raises(BagError):
            bag.add_topic('/ballistic/warnings', 'std_msgs/msg/String')
    rows = list(bagio.iter_raw(path))
    assert [t for _, _, t, _ in rows] == [3_000_000_005, 4_000_000_000]
    back = bagio.deserialize(rows[0][3], rows[0][1])
    assert back.status[0].values[0].value == 'false' and back.status[0].hardware_id == 's01'
    import yaml

    meta = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['version'] == 9  # what ROS 2 Jazzy writes
    [qos] = meta['topics_with_message_count'][0]['topic_metadata']['offered_qos_profiles']
    assert (qos['reliability'], qos['durability']) == ('reliable', 'transient_local')


def test_custom_type_definitions_come_from_the_bag(tmp_path: Path) -> None:
    """A type unknown to the Jazzy store is read with the definition the bag carries."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    writer_store = get_typestore(Stores.ROS2_JAZZY)
    writer_store.register(get_types_from_msg('float64 value\nstring label\n', 'ballistic_test/msg/Sample'))
    path = tmp_path / 'custom'
    sample = writer_store.types['ballistic_test/msg/Sample'](value=1.25, label='toe_off')
    with bagio.open_writer(path, 'mcap', typestore=writer_store) as bag:
        bag.add_topic('/custom', 'ballistic_test/msg/Sample')
        bag.write_msg('/custom', 42, sample)
    store = bagio.bag_typestore(path)
    assert 'ballistic_test/msg/Sample' in store.types
    [(topic, msgtype, t, raw)] = list(bagio.iter_raw(path))
    msg = bagio.deserialize(raw, msgtype, store)
    assert (topic, t, msg.value, msg.label) == ('/custom', 42, 1.25, 'toe_off')
    # Standard types stay available in that store.
    assert 'sensor_msgs/msg/PointCloud2' in store.types


def test_writer_refuses_existing_path_and_cleans_up_on_error(tmp_path: Path) -> None:
    existing = tmp_path / 'exists'
    existing.mkdir()
    with pytest.raises(BagError, match='exists'):
        with bagio.open_writer(existing):
            pass
    with pytest.raises(BagError, match='storage'):
        with bagio.open_writer(tmp_path / 'x', storage='zip'):
            pass
    partial = tmp_path / 'partial'
    with pytest.raises(RuntimeError):
        with bagio.open_writer(partial, 'mcap') as bag:
            bag.write_wrench(HEEL, T0, 1.0)
            raise RuntimeError('boom')
    assert not partial.exists(), 'a failed write must not leave a half bag behind'


def _assert_one_line_bag_error(path: Path) -> str:
    with pytest.raises(BagError) as err:
        list(bagio.iter_raw(path))
    text = str(err.value)
    assert text and '\n' not in text
    with pytest.raises(BagError):
        bagio.bag_topics(path)
    return text


def test_unreadable_bags_give_one_line_bag_errors(tmp_path: Path) -> None:
    assert 'no such bag' in _assert_one_line_bag_error(tmp_path / 'missing')
    empty_dir = tmp_path / 'not_a_bag'
    empty_dir.mkdir()
    (empty_dir / 'notes.txt').write_text('hello')
    assert 'metadata.yaml' in _assert_one_line_bag_error(empty_dir)
    bad_yaml = tmp_path / 'bad_yaml'
    bad_yaml.mkdir()
    (bad_yaml / 'metadata.yaml').write_text('rosbag2_bagfile_information: [unclosed\n')
    _assert_one_line_bag_error(bad_yaml)
    (tmp_path / 'plain.txt').write_text('x')
    _assert_one_line_bag_error(tmp_path / 'plain.txt')


@pytest.mark.parametrize('storage', ['sqlite3', 'mcap'])
def test_truncated_storage_file_gives_bag_error(tmp_path: Path, storage: str) -> None:
    path = tmp_path / f'trunc_{storage}'
    with bagio.open_writer(path, storage) as bag:
        for i in range(400):
            bag.write_pointcloud(MARKERS, T0 + i * 10_000_000, np.full((14, 3), float(i)))
    [data] = [p for p in path.iterdir() if p.suffix in {'.db3', '.mcap'}]
    blob = data.read_bytes()
    data.write_bytes(blob[: len(blob) // 3])
    text = _assert_one_line_bag_error(path)
    assert str(path) in text


def test_sqlite_file_that_is_not_a_database(tmp_path: Path) -> None:
    path = tmp_path / 'garbage_db'
    with bagio.open_writer(path, 'sqlite3') as bag:
        bag.write_wrench(HEEL, T0, 1.0)
    [db] = list(path.glob('*.db3'))
    db.write_bytes(b'this is not sqlite' * 100)
    with pytest.raises(sqlite3.DatabaseError):  # sanity: the file really is broken
        sqlite3.connect(db).execute('select * from messages').fetchall()
    _assert_one_line_bag_error(path)


def test_pointcloud_layout_reuse_never_trusts_a_changed_layout() -> None:
    """decode_pointcloud_xyz reuses the previous cloud's parsed layout: the result must be that of a full
    parse whatever came before (same-size clouds with other fields, frame ids or endianness included)."""
    store = bagio.default_typestore()
    pts = np.arange(12, dtype=np.float64).reshape(4, 3) / 3
    good = bagio.encode_pointcloud_xyz(T0, pts)
    # The same size and stamp but y and x swapped: only the fields block differs.
    swapped = bytes(store.serialize_cdr(
        _pointcloud(store, [('y', 0, 7), ('x', 4, 7), ('z', 8, 7)], 12, pts.astype('<f4').tobytes(), 4),
        bagio.POINTCLOUD2))
    other_frame = bagio.encode_pointcloud_xyz(T0 + 1, pts, frame_id='mocaq')   # same length, other id
    big = bytes(store.serialize_cdr(
        _pointcloud(store, [('x', 0, 7), ('y', 4, 7), ('z', 8, 7)], 12, pts.astype('<f4').tobytes(), 4),
        bagio.POINTCLOUD2, little_endian=False))
    expect = pts.astype(np.float32).astype(np.float64)
    for _ in range(2):
        stamp, frame, xyz = bagio.decode_pointcloud_xyz(good)
        assert (stamp, frame) == (T0, 'mocap')
        np.testing.assert_array_equal(xyz, expect)
        assert len(swapped) == len(good)
        with pytest.raises(InputError, match='needs fields'):
            bagio.decode_pointcloud_xyz(swapped)
        np.testing.assert_array_equal(bagio.decode_pointcloud_xyz(good)[2], expect)
        assert bagio.decode_pointcloud_xyz(other_frame)[:2] == (T0 + 1, 'mocaq')
        stamp, frame, xyz = bagio.decode_pointcloud_xyz(big)
        assert (stamp, frame) == (12_000_000_345, 'mocap')
        np.testing.assert_array_equal(xyz, expect)
        # A later stamp and other data in the reused layout.
        later = bagio.encode_pointcloud_xyz(T0 + 10**9, pts + 1)
        bagio.decode_pointcloud_xyz(later)
        stamp, _, xyz = bagio.decode_pointcloud_xyz(bagio.encode_pointcloud_xyz(T0 + 2 * 10**9, pts * 2))
        assert stamp == T0 + 2 * 10**9
        np.testing.assert_array_equal(xyz, (pts * 2).astype(np.float32).astype(np.float64))
        # A truncated copy of a good cloud is not the same size: a full parse, an InputError.
        with pytest.raises(InputError):
            bagio.decode_pointcloud_xyz(good[:-8])
