#!/usr/bin/env python3
"""Throughput of ``ballistic-convert`` (issue 4, "Benchmark"): not a test; figures go in the README.

    .venv/bin/python bench/convert_throughput.py                 # the 1-hour bag (about 7.6 M messages)
    .venv/bin/python bench/convert_throughput.py --minutes 6     # a quick run (memory: 1 vs 6 minutes)

What it does, in one run:

1. Generates (once; cached under ``bench/.cache/``, which is git-ignored) a synthetic bag of ``--minutes``
   of walking: 100 Hz markers (PointCloud2, 14 markers) and 4 x 500 Hz insoles (WrenchStamped), i.e.
   2100 messages/s. The bag is made by tiling one stretch of a synthetic walk (core/synthetic.py) between
   two toe-offs of the same foot: its messages are encoded once with the bagio encoders, then each tile's
   copy gets its stamps patched with numpy. The walk is put on a treadmill (the mean progression velocity
   subtracted from every marker) so the tiles join in position; the relative COM/ankle motion, the loads,
   the events and the steps are those of the synthetic walk. A params file is written beside the bag.
2. Times (a) the floor: a rosbags pass reading every message's raw bytes; (b) the naive path: a rosbags
   pass deserialising every message; (c) ``ballistic-convert BAG -o OUT --quiet`` as a subprocess (wall
   time, interpreter start included). Prints all three, (c)/(a), (c)/(b) and the real-time factor.
3. Peak memory (ru_maxrss of the converter process plus that of its reader process, if it started one) on a
   bag of ``--minutes``/6 and on the full bag.
4. ``--jobs 2`` against ``--jobs 1`` on ``--batch-bags`` (8) bags of ``--batch-minutes`` (2) each.

Goals (issue 4): (c) < (b); (c) <= 3 (a); memory of the short and the long bag within 1.2x.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from ballistic_ros import bagio  # noqa: E402
from ballistic_ros.core.records import NS_PER_S  # noqa: E402
from ballistic_ros.core.synthetic import LOAD_TOPICS, generate_gait  # noqa: E402

MARKERS_TOPIC = '/mocap/markers'
MARKER_PERIOD_NS = 10_000_000
CACHE = REPO / 'bench' / '.cache'


# ---------------------------------------------------------------------------------------- the bag
class Tile:
    """One stretch of synthetic walking, encoded, that repeats seamlessly (in time) every ``period_ns``."""

    def __init__(self, seed: int = 0, steps: int = 20) -> None:
        g = generate_gait(seed=seed, n_steps=steps + 6, marker_rate_hz=100.0, load_rate_hz=500.0,
                          direction='+x')
        self.params = g.params
        k0 = 2
        t_a, t_b = g.steps[k0].toe_off_ns, g.steps[k0 + steps].toe_off_ns  # same foot (sides alternate)
        stamps = g.marker_stamps_ns
        i0 = int(np.searchsorted(stamps, t_a))
        n_m = int(round((t_b - t_a) / MARKER_PERIOD_NS))
        if i0 + n_m >= len(stamps):
            raise RuntimeError('synthetic walk too short for the tile')
        self.period_ns = n_m * MARKER_PERIOD_NS
        self.start_ns = int(stamps[i0])
        # treadmill: remove the mean progression so that the tile ends where it starts
        drift = (g.com[i0 + n_m] - g.com[i0]) / self.period_ns
        drift[2] = 0.0
        m_stamps = stamps[i0:i0 + n_m]
        xyz = g.markers[i0:i0 + n_m] - (m_stamps - self.start_ns)[:, None, None] * drift[None, None, :]
        marker_raw = [bagio.encode_pointcloud_xyz(int(s), p) for s, p in zip(m_stamps.tolist(), xyz)]
        ls = g.load_stamps_ns
        sel = (ls >= self.start_ns) & (ls < self.start_ns + self.period_ns)
        l_stamps = ls[sel]
        self.topics = [MARKERS_TOPIC, *LOAD_TOPICS]
        self.types = [bagio.POINTCLOUD2] + [bagio.WRENCH_STAMPED] * len(LOAD_TOPICS)
        mats = [np.frombuffer(b''.join(marker_raw), np.uint8).reshape(n_m, -1)]
        for topic in LOAD_TOPICS:
            frame = topic.strip('/').replace('/', '_')
            raws = [bagio.encode_wrench_fz(int(s), float(v), frame)
                    for s, v in zip(l_stamps.tolist(), g.loads[topic][sel].tolist())]
            mats.append(np.frombuffer(b''.join(raws), np.uint8).reshape(len(raws), -1))
        self.mats = mats
        self.stamps = [m_stamps.astype(np.int64)] + [l_stamps.astype(np.int64)] * len(LOAD_TOPICS)
        # write order within a tile: by stamp, markers first at equal stamps, topics in order
        keys = [(int(s), t, r) for t, st in enumerate(self.stamps) for r, s in enumerate(st.tolist())]
        keys.sort()
        self.order = keys

    @property
    def messages_per_tile(self) -> int:
        return len(self.order)


def _patched(mat: np.ndarray, stamps: np.ndarray) -> np.ndarray:
    """Copy of a (n, L) message matrix with header stamps replaced (little-endian CDR)."""
    out = mat.copy()
    sec, nsec = np.divmod(stamps, NS_PER_S)
    out[:, 4:8] = sec.astype('<i4').view(np.uint8).reshape(-1, 4)
    out[:, 8:12] = nsec.astype('<u4').view(np.uint8).reshape(-1, 4)
    return out


def write_bag(tile: Tile, path: Path, minutes: float, storage: str = 'mcap') -> int:
    """Write ``minutes`` of tiled walking; returns the number of messages."""
    duration_ns = int(minutes * 60 * NS_PER_S)
    n_tiles = int(np.ceil(duration_ns / tile.period_ns))
    count = 0
    with bagio.open_writer(path, storage) as bag:
        for topic, typ in zip(tile.topics, tile.types):
            bag.add_topic(topic, typ)
        write = bag.write
        for k in range(n_tiles):
            offset = k * tile.period_ns
            rows = [_patched(m, s + offset) for m, s in zip(tile.mats, tile.stamps)]
            for stamp, t, r in tile.order:
                if stamp + offset - tile.start_ns >= duration_ns:
                    break
                write(tile.topics[t], stamp + offset, rows[t][r].tobytes())
                count += 1
    params = {k: v for k, v in tile.params.items() if '.' not in k}
    path.with_name(path.name + '.yaml').write_text(yaml.safe_dump({'/**': {'ros__parameters': params}}))
    return count


def cached_bag(tile: Tile | None, minutes: float, storage: str, cache: Path) -> tuple[Path, Tile | None]:
    cache.mkdir(parents=True, exist_ok=True)
    ignore = cache / '.gitignore'
    if not ignore.exists():  # the cache (GBs) must never be committed, whatever the top .gitignore says
        ignore.write_text('*\n')
    path = cache / f'walk_{minutes:g}min_{storage}'
    done = path.with_name(path.name + '.complete')
    if path.exists() and done.exists():
        return path, tile
    shutil.rmtree(path, ignore_errors=True)
    if tile is None:
        tile = Tile()
    t0 = time.perf_counter()
    n = write_bag(tile, path, minutes, storage)
    done.write_text(json.dumps({'messages': n}))
    print(f'  generated {path.name}: {n} messages in {time.perf_counter() - t0:.1f} s', flush=True)
    return path, tile


# ------------------------------------------------------------------------------------------- timing
def floor_pass(bag: Path) -> tuple[float, int]:
    """(a) rosbags reads every message's raw bytes, nothing else."""
    from rosbags.rosbag2 import Reader

    t0 = time.perf_counter()
    n = size = 0
    with Reader(bag) as reader:
        for _conn, _stamp, raw in reader.messages():
            n += 1
            size += len(raw)
    return time.perf_counter() - t0, n


def naive_pass(bag: Path) -> tuple[float, int]:
    """(b) rosbags deserialises every message into a Python object."""
    from rosbags.rosbag2 import Reader

    store = bagio.default_typestore()
    t0 = time.perf_counter()
    n = 0
    with Reader(bag) as reader:
        for conn, _stamp, raw in reader.messages():
            store.deserialize_cdr(raw, conn.msgtype)
            n += 1
    return time.perf_counter() - t0, n


_RUNNER = '''
import json, resource, sys, time
t0 = time.perf_counter()
from ballistic_ros import convert
rc = convert.main(sys.argv[1:])
print(json.dumps({"rc": rc, "seconds_inside": time.perf_counter() - t0,
                  "maxrss_kb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss,
                  "children_maxrss_kb": resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss}))
'''


def run_convert(args: list[str]) -> dict[str, Any]:
    """(c) ballistic-convert in a fresh process: wall time and its peak RSS."""
    env = dict(os.environ, PYTHONPATH=str(REPO))
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, '-c', _RUNNER, *args, '--quiet'], capture_output=True, text=True,
                          env=env)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f'ballistic-convert failed ({proc.returncode}): {proc.stderr.strip()}')
    info: dict[str, Any] = json.loads(proc.stdout.strip().splitlines()[-1])
    info['wall'] = wall
    return info


def _rss_mb(info: dict[str, Any]) -> float:
    """Peak memory of a conversion (MB): the converter's and its reader process's peaks added (an upper
    bound of their sum at any instant)."""
    return (info['maxrss_kb'] + info.get('children_maxrss_kb', 0)) / 1024


# --------------------------------------------------------------------------------------------- main
def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--minutes', type=float, default=60.0, help='length of the long bag (default 60)')
    ap.add_argument('--storage', choices=('mcap', 'sqlite3'), default='mcap')
    ap.add_argument('--batch-bags', type=int, default=8)
    ap.add_argument('--batch-minutes', type=float, default=2.0)
    ap.add_argument('--skip-batch', action='store_true', help='skip the --jobs comparison')
    ap.add_argument('--skip-naive', action='store_true', help='skip (b)')
    ap.add_argument('--cache', type=Path, default=CACHE)
    ap.add_argument('--json', type=Path, help='also write the figures as JSON here')
    args = ap.parse_args()

    print(f'ballistic-convert throughput ({args.storage}, cache {args.cache})', flush=True)
    tile: Tile | None = None
    long_bag, tile = cached_bag(tile, args.minutes, args.storage, args.cache)
    short_minutes = args.minutes / 6.0
    short_bag, tile = cached_bag(tile, short_minutes, args.storage, args.cache)
    results: dict[str, Any] = {'minutes': args.minutes, 'storage': args.storage}
    work = Path(tempfile.mkdtemp(prefix='convert_bench_', dir=args.cache))
    try:
        t_a, n = floor_pass(long_bag)
        results.update(messages=n, floor_s=t_a)
        print(f'(a) floor, rosbags raw pass:        {t_a:8.1f} s  ({n} messages, {n / t_a / 1e6:.2f} M msg/s)',
              flush=True)
        if not args.skip_naive:
            t_b, _ = naive_pass(long_bag)
            results['naive_s'] = t_b
            print(f'(b) naive, rosbags deserialise:     {t_b:8.1f} s', flush=True)
        c = run_convert([str(long_bag), '-o', str(work / 'long')])
        shutil.rmtree(work / 'long', ignore_errors=True)
        t_c = c['wall']
        results.update(convert_s=t_c, convert_inside_s=c['seconds_inside'], long_maxrss_mb=_rss_mb(c))
        rtf = args.minutes * 60 / t_c
        results['real_time_factor'] = rtf
        print(f'(c) ballistic-convert:              {t_c:8.1f} s  (real-time factor {rtf:.1f}x)', flush=True)
        print(f'    (c)/(a) = {t_c / t_a:.2f}   (goal <= 3)', flush=True)
        if 'naive_s' in results:
            print(f"    (c)/(b) = {t_c / results['naive_s']:.2f}   (goal < 1)", flush=True)
        s = run_convert([str(short_bag), '-o', str(work / 'short')])
        shutil.rmtree(work / 'short', ignore_errors=True)
        results['short_maxrss_mb'] = _rss_mb(s)
        results['short_convert_s'] = s['wall']
        ratio = results['long_maxrss_mb'] / results['short_maxrss_mb']
        results['maxrss_ratio'] = ratio
        print(f"peak memory: {short_minutes:g} min {results['short_maxrss_mb']:.0f} MB, {args.minutes:g} min "
              f"{results['long_maxrss_mb']:.0f} MB  (ratio {ratio:.2f}, goal <= 1.2)", flush=True)
        if not args.skip_batch:
            batch_bag, tile = cached_bag(tile, args.batch_minutes, args.storage, args.cache)
            bags = []
            for i in range(args.batch_bags):
                dst = work / 'batch_in' / f'walk{i + 1}'
                dst.mkdir(parents=True)
                for f in batch_bag.iterdir():
                    os.link(f, dst / f.name)
                shutil.copy(batch_bag.with_name(batch_bag.name + '.yaml'), dst.with_name(dst.name + '.yaml'))
                bags.append(str(dst))
            times = {}
            for jobs in (1, 2):
                r = run_convert([*bags, '-o', str(work / f'batch_j{jobs}'), '--jobs', str(jobs)])
                shutil.rmtree(work / f'batch_j{jobs}', ignore_errors=True)
                times[jobs] = r['wall']
            results.update(batch_jobs1_s=times[1], batch_jobs2_s=times[2])
            print(f'{args.batch_bags} bags x {args.batch_minutes:g} min: --jobs 1 {times[1]:.1f} s, --jobs 2 '
                  f'{times[2]:.1f} s (speed-up {times[1] / times[2]:.2f}x on {os.cpu_count()} CPUs)', flush=True)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    if args.json:
        args.json.write_text(json.dumps(results, indent=2))
    return 0


if __name__ == '__main__':
    sys.exit(main())
