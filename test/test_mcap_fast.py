"""ballistic_ros.mcap_fast: the fast MCAP read path yields exactly what rosbags' Reader.messages yields."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag2 import CompressionFormat, CompressionMode, Reader, StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from ballistic_ros import bagio, mcap_fast

STORE = get_typestore(Stores.ROS2_JAZZY)
T0 = 1_700_000_000_000_000_000


def _write(path: Path, rows: list[tuple[int, int, bytes]], compression: CompressionMode | None = None,
           storage: StoragePlugin = StoragePlugin.MCAP) -> None:
    """rows (topic index, log time, payload) in write order: three topics of raw bytes."""
    writer = Writer(path, version=9, storage_plugin=storage)
    if compression is not None:
        writer.set_compression(compression, CompressionFormat.ZSTD)
    with writer:
        conns = [writer.add_connection(f'/t{i}', 'std_msgs/msg/String', typestore=STORE) for i in range(3)]
        for k, t, raw in rows:
            writer.write(conns[k], t, raw)


def _rows(seed: int, n: int, overlap: bool) -> list[tuple[int, int, bytes]]:
    """Messages of 0-64 kB (so rosbags closes a 1 MiB chunk every few dozen), log times rising or, with
    overlap, jumping back and forth (overlapping chunks) with repeated times within and across chunks."""
    rng = np.random.default_rng(seed)
    rows = []
    t = T0
    for i in range(n):
        t += int(rng.integers(0, 3)) * 1_000_000   # repeated times too
        when = t - int(rng.integers(0, 400)) * 1_000_000 if overlap and rng.random() < 0.3 else t
        size = int(rng.integers(0, 64_000)) if rng.random() < 0.5 else int(rng.integers(0, 64))
        rows.append((int(rng.integers(0, 3)), when, bytes([i % 251]) * size + i.to_bytes(4, 'little')))
    return rows


def _both(path: Path, topics: list[str] | None = None, start: int | None = None,
          stop: int | None = None) -> tuple[list, list | None]:
    with Reader(path) as reader:
        conns = [c for c in reader.connections if topics is None or c.topic in topics]
        want = [(c.id, t, bytes(raw)) for c, t, raw in reader.messages(connections=conns, start=start, stop=stop)]
        fast = mcap_fast.messages(reader, conns, start, stop)
        got = None if fast is None else [(c.id, t, bytes(raw)) for c, t, raw in fast]
    return want, got


@pytest.mark.parametrize('overlap', [False, True])
@pytest.mark.parametrize('compression', [None, CompressionMode.STORAGE])
def test_same_messages_same_order(tmp_path: Path, overlap: bool, compression: CompressionMode | None) -> None:
    path = tmp_path / 'bag'
    _write(path, _rows(seed=int(overlap) + 2 * (compression is not None), n=1500, overlap=overlap), compression)
    with Reader(path) as reader:
        (storage,) = reader.storage.storages   # type: ignore[attr-defined]
        assert len(storage.chunks) >= 10, 'the test needs many chunks'
        starts = [(c.message_start_time, c.message_end_time) for c in storage.chunks]
    if overlap:
        assert any(a[1] >= b[0] for a, b in zip(starts, starts[1:])), 'the chunks must overlap in time'
    span = max(e for _, e in starts) - min(s for s, _ in starts)
    for topics, start, stop in ((None, None, None), (['/t1'], None, None), (['/t0', '/t2'], None, None),
                                (None, T0 + span // 3, None), (None, None, T0 + span // 2),
                                (['/t2'], T0 + span // 4, T0 + 3 * span // 4)):
        want, got = _both(path, topics, start, stop)
        assert got is not None
        assert len(want) > 0
        assert got == want, (topics, start, stop)


def test_not_applicable_falls_back_to_rosbags(tmp_path: Path) -> None:
    rows = _rows(seed=5, n=50, overlap=False)
    _write(tmp_path / 'sqlite', rows, storage=StoragePlugin.SQLITE3)
    _write(tmp_path / 'per_message', rows, CompressionMode.MESSAGE)
    for name in ('sqlite', 'per_message'):
        want, got = _both(tmp_path / name)
        assert got is None and len(want) == 50
        # and iter_raw (which the converter and the player use) still reads them, in order
        assert [t for _, _, t, _ in bagio.iter_raw(tmp_path / name)] == [t for _, t, _ in want]


def test_iter_raw_uses_it_and_reports_corruption(tmp_path: Path) -> None:
    path = tmp_path / 'bag'
    _write(path, _rows(seed=7, n=400, overlap=True))
    want, _ = _both(path)
    assert [(t, raw) for _, _, t, raw in bagio.iter_raw(path)] == [(t, raw) for _, t, raw in want]
    # a record length in a chunk damaged (runs past the chunk): a BagError, as rosbags' error is
    (mcap,) = path.glob('*.mcap')
    data = bytearray(mcap.read_bytes())
    with Reader(path) as reader:
        chunk = reader.storage.storages[0].chunks[1]   # type: ignore[attr-defined]
    at = chunk.chunk_start_offset + 9 + 40 + len(chunk.compression)   # the chunk's first record
    data[at + 1:at + 9] = (2**40).to_bytes(8, 'little')
    mcap.write_bytes(bytes(data))
    with Reader(path) as reader:
        with pytest.raises(Exception, match='[Tt]runcated'):
            list(reader.messages())
        fast = mcap_fast.messages(reader, reader.connections)
        assert fast is not None
        with pytest.raises(mcap_fast.McapError, match='truncated'):
            list(fast)
    with pytest.raises(bagio.BagError, match='corrupt bag.*truncated'):
        list(bagio.iter_raw(path))


def _write_with(path: Path, rows: list[tuple[int, int, bytes]], fast: bool) -> None:
    path.parent.mkdir()
    writer = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
    with writer:
        conns = [writer.add_connection(f'/t{i}', 'std_msgs/msg/String', typestore=STORE) for i in range(3)]
        write = mcap_fast.message_writer(writer) if fast else writer.write
        assert write is not None
        for k, t, raw in rows:
            write(conns[k], t, raw)


@pytest.mark.parametrize('overlap', [False, True])
def test_fast_writer_writes_the_same_file(tmp_path: Path, overlap: bool) -> None:
    rows = _rows(seed=11, n=800, overlap=overlap)
    _write_with(tmp_path / 'rosbags' / 'bag', rows, fast=False)   # same bag name: it is inside the file
    _write_with(tmp_path / 'fast' / 'bag', rows, fast=True)
    a, b = ((tmp_path / d / 'bag' / 'bag.mcap').read_bytes() for d in ('rosbags', 'fast'))
    assert len(a) > 10 * 2**20   # many chunks
    assert a == b
    assert (tmp_path / 'rosbags' / 'bag' / 'metadata.yaml').read_text() == \
        (tmp_path / 'fast' / 'bag' / 'metadata.yaml').read_text()


def test_fast_writer_not_used_where_it_does_not_apply(tmp_path: Path) -> None:
    for name, storage, compression in (('sqlite', StoragePlugin.SQLITE3, None),
                                       ('message', StoragePlugin.MCAP, CompressionMode.MESSAGE),
                                       ('storage', StoragePlugin.MCAP, CompressionMode.STORAGE)):
        writer = Writer(tmp_path / name, version=9, storage_plugin=storage)
        if compression is not None:
            writer.set_compression(compression, CompressionFormat.ZSTD)
        with writer:
            assert mcap_fast.message_writer(writer) is None, name
    # and bagio's writer picks it for its mcap bags
    with bagio.open_writer(tmp_path / 'derived', 'mcap') as bag:
        assert bag._write != bag._writer.write
    with bagio.open_writer(tmp_path / 'derived_sqlite', 'sqlite3') as bag:
        assert bag._write == bag._writer.write


@pytest.mark.parametrize('size', [1, 7, 500, 10_000])
def test_batches_are_the_messages_in_lists(tmp_path: Path, size: int) -> None:
    path = tmp_path / 'bag'
    _write(path, _rows(seed=3, n=1200, overlap=True))
    want, _ = _both(path)
    with Reader(path) as reader:
        batches = mcap_fast.batches(reader, reader.connections, size)
        assert batches is not None
        lists = [[(c.id, t, bytes(raw)) for c, t, raw in b] for b in batches]
    assert all(len(b) == size for b in lists[:-1]) and 0 < len(lists[-1]) <= size
    assert [m for b in lists for m in b] == want
    got = [(topics, logs, raws) for topics, logs, raws in bagio.iter_raw_batches(path, None, size)]
    assert [t for _, logs, _ in got for t in logs] == [t for _, t, _ in want]
    assert [r for _, _, raws in got for r in raws] == [r for _, _, r in want]
