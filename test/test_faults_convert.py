"""Fault campaign (issue #11) on ``ballistic-convert``: what it must never do with bad input or a bad moment.

- ``--force`` never deletes what the tool did not write (the folder holding the bag, the params file, the
  current directory, a mount point, a foreign directory); a refused run touches nothing.
- A stop signal (SIGTERM, SIGHUP, SIGINT, SIGQUIT) mid-run leaves no temporary folder, no reader or worker
  process, and exits 128 + signal; stale temporary folders of dead runs are swept by the next run.
- Absurd toe-off states (1e30, inf, nan, a marker 100 m off) cannot make the plot unbounded, and a failing
  plot loses no other output.
- A run that finds no step says why.

Every test works on copies of bags/demo (+ bags/demo.yaml) made in tmp_path.
"""
from __future__ import annotations

import contextlib
import csv
import hashlib
import io
import os
import shutil
import signal
import socket
import struct
import subprocess
import sys
import textwrap
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from ballistic_ros import bagio, convert
from ballistic_ros.core.records import Step

REPO = Path(__file__).resolve().parent.parent
DEMO = REPO / 'bags' / 'demo'
DEMO_PARAMS = REPO / 'bags' / 'demo.yaml'
MARKERS_TOPIC = '/mocap/markers'
#: Generous bound (s) on waiting for a subprocess to reach a state or to exit: only a hang reaches it.
WAIT_S = 120.0
#: Output files of one bag's conversion (besides derived/).
CSV_OUTPUTS = ('steps.csv', 'events.csv', 'com.csv', 'quality.csv')


# --------------------------------------------------------------------------------------------- helpers
def _run(*args: str | Path) -> tuple[int, str, str]:
    """main() in-process; (exit status, stdout, stderr)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = convert.main([str(a) for a in args])
    return rc, out.getvalue(), err.getvalue()


def _copy_demo(dst: Path) -> Path:
    """bags/demo and its params file copied to dst and dst.yaml."""
    shutil.copytree(DEMO, dst)
    shutil.copy(DEMO_PARAMS, dst.with_name(dst.name + '.yaml'))
    return dst


def _snapshot(root: Path) -> dict[str, str]:
    """Every path under root (itself included) -> a digest of its content ('dir' for directories)."""
    out = {'.': 'dir'}
    for p in sorted(root.rglob('*')):
        out[str(p.relative_to(root))] = 'dir' if p.is_dir() else hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def _session(tmp_path: Path) -> Path:
    """A user's session folder: a trial bag, its params file and an unrelated file of theirs."""
    session = tmp_path / 'session'
    session.mkdir()
    _copy_demo(session / 'trial')
    (session / 'notes.txt').write_text('the subject wore new shoes\n')
    return session


def _assert_refused(rc: int, err: str) -> str:
    assert rc == 1, err
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith('ballistic-convert: '), err
    return lines[0]


def _hidden_leftovers(folder: Path) -> list[str]:
    """Temporary folders of the converter in a folder (``.<OUT>.tmp-*`` / ``.<OUT>.old-*``)."""
    return sorted(p.name for p in folder.iterdir() if p.name.startswith('.') and
                  ('.tmp-' in p.name or '.old-' in p.name))


def _mutated_demo(dst: Path, markers: Callable[[int, np.ndarray], np.ndarray] | None = None,
                  load: Callable[[float], float] | None = None) -> Path:
    """A copy of bags/demo (+ params) with marker frames (frame number, xyz) and/or loads (N) rewritten."""
    with bagio.open_writer(dst, 'mcap') as w:
        for topic, typ in bagio.bag_topics(DEMO).items():
            w.add_topic(topic, typ)
        frame = 0
        for topic, typ, log_ns, raw in bagio.iter_raw(DEMO):
            if topic == MARKERS_TOPIC and markers is not None:
                stamp, _frame_id, xyz = bagio.decode_pointcloud_xyz(raw)
                raw = bagio.encode_pointcloud_xyz(stamp, markers(frame, np.array(xyz, dtype=np.float64)))
                frame += 1
            elif typ == bagio.WRENCH_STAMPED and load is not None:
                stamp, frame_id, fz = bagio.decode_wrench_fz(raw)
                raw = bagio.encode_wrench_fz(stamp, load(fz), frame_id)
            w.write(topic, log_ns, raw)
    shutil.copy(DEMO_PARAMS, dst.with_name(dst.name + '.yaml'))
    return dst


def _quality_messages(out: Path) -> list[str]:
    with (out / 'quality.csv').open(newline='') as f:
        return [row['message'] for row in csv.DictReader(f)]


# ========================================================================== 1. --force and data loss
def test_force_never_replaces_the_folder_holding_the_bag(tmp_path: Path) -> None:
    session = _session(tmp_path)
    before = _snapshot(session)
    line = _assert_refused(*_run(session / 'trial', '-o', session, '--force')[::2])
    assert 'contains the input' in line
    assert _snapshot(session) == before
    assert _hidden_leftovers(tmp_path) == []


def test_force_never_replaces_the_folder_holding_the_params_file(tmp_path: Path) -> None:
    bag = _copy_demo(tmp_path / 'bags' / 'trial')
    params_dir = tmp_path / 'params'
    params_dir.mkdir()
    params = params_dir / 'subject.yaml'
    shutil.copy(DEMO_PARAMS, params)
    before = _snapshot(params_dir)
    line = _assert_refused(*_run(bag, '--params', params, '-o', params_dir, '--force')[::2])
    assert 'subject.yaml' in line
    assert _snapshot(params_dir) == before


def test_inputs_are_compared_by_real_path(tmp_path: Path) -> None:
    """OUT given through a symlink to the session, and a bag given through a symlink: still refused."""
    session = _session(tmp_path)
    (tmp_path / 'link').symlink_to(session, target_is_directory=True)
    (tmp_path / 'bag_link').symlink_to(session / 'trial', target_is_directory=True)
    before = _snapshot(session)
    _assert_refused(*_run(session / 'trial', '-o', tmp_path / 'link', '--force')[::2])
    _assert_refused(*_run(tmp_path / 'bag_link', '--params', session / 'trial.yaml', '-o', session,
                          '--force')[::2])
    assert _snapshot(session) == before and (tmp_path / 'link').is_symlink()


def test_out_inside_the_bag_is_refused(tmp_path: Path) -> None:
    session = _session(tmp_path)
    before = _snapshot(session)
    line = _assert_refused(*_run(session / 'trial', '-o', session / 'trial' / 'out')[::2])
    assert 'inside the input' in line
    assert _snapshot(session) == before


@pytest.mark.parametrize('out', ['.', '..'])
def test_the_current_directory_and_its_parents_are_refused(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                           out: str) -> None:
    bag = _copy_demo(tmp_path / 'elsewhere' / 'trial')
    work = tmp_path / 'top' / 'work'
    work.mkdir(parents=True)
    (work / 'results.csv').write_text('mine\n')
    monkeypatch.chdir(work)
    before = _snapshot(tmp_path / 'top')
    line = _assert_refused(*_run(bag, '-o', out, '--force')[::2])
    assert 'current directory' in line
    assert _snapshot(tmp_path / 'top') == before   # no ..old-* / ..tmp-* left either


def test_a_mount_point_is_refused(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    bag = _copy_demo(tmp_path / 'trial')
    mounted = tmp_path / 'usb'
    mounted.mkdir()
    (mounted / 'holiday.jpg').write_bytes(b'\xff\xd8')
    real_ismount = os.path.ismount
    monkeypatch.setattr(os.path, 'ismount', lambda p: os.path.realpath(p) == str(mounted) or real_ismount(p))
    line = _assert_refused(*_run(bag, '-o', mounted, '--force')[::2])
    assert 'mount point' in line
    assert sorted(p.name for p in mounted.iterdir()) == ['holiday.jpg']
    assert _hidden_leftovers(tmp_path) == []


def test_force_replaces_only_what_the_tool_wrote(tmp_path: Path) -> None:
    bag = _copy_demo(tmp_path / 'trial')
    foreign = tmp_path / 'foreign'
    foreign.mkdir()
    (foreign / 'thesis.tex').write_text('chapter 1\n')
    line = _assert_refused(*_run(bag, '-o', foreign, '--force')[::2])
    assert 'not written by ballistic-convert' in line
    assert sorted(p.name for p in foreign.iterdir()) == ['thesis.tex']
    a_file = tmp_path / 'a_file'
    a_file.write_text('data\n')
    _assert_refused(*_run(bag, '-o', a_file, '--force')[::2])
    assert a_file.read_text() == 'data\n'
    # a forged marker that does not name the tool does not count
    (foreign / convert.MARKER_FILE).write_text('something else\n')
    _assert_refused(*_run(bag, '-o', foreign, '--force')[::2])
    assert (foreign / 'thesis.tex').is_file()
    # what it wrote: marked, and replaced with --force
    out = tmp_path / 'out'
    assert _run(bag, '-o', out, '--quiet')[0] == 0
    marker = (out / convert.MARKER_FILE).read_text().splitlines()
    assert marker[0] == 'tool: ballistic-convert'
    assert f'input: {os.path.realpath(bag)}' in marker
    assert f'params: {os.path.realpath(tmp_path / "trial.yaml")}' in marker
    assert 'entry: steps.csv' in marker and 'entry: derived' in marker
    # a file the user added since: not replaced
    (out / 'my_analysis.py').write_text('import numpy\n')
    line = _assert_refused(*_run(bag, '-o', out, '--force')[::2])
    assert 'my_analysis.py' in line and (out / 'my_analysis.py').is_file()
    (out / 'my_analysis.py').unlink()
    (out / 'steps.csv').write_text('stale\n')
    rc, _, err = _run(bag, '-o', out, '--force', '--quiet')
    assert rc == 0, err
    assert (out / 'steps.csv').read_text() != 'stale\n' and (out / convert.MARKER_FILE).is_file()
    assert _hidden_leftovers(tmp_path) == []


def test_batch_refuses_the_same_outs(tmp_path: Path) -> None:
    session = _session(tmp_path)
    _copy_demo(session / 'trial2')
    before = _snapshot(session)
    _assert_refused(*_run(session / 'trial', session / 'trial2', '-o', session, '--force')[::2])
    foreign = tmp_path / 'foreign'
    foreign.mkdir()
    (foreign / 'keep.txt').write_text('keep\n')
    _assert_refused(*_run(session / 'trial', session / 'trial2', '-o', foreign, '--force')[::2])
    assert _snapshot(session) == before and (foreign / 'keep.txt').is_file()
    out = tmp_path / 'batch'
    rc, _, err = _run(session / 'trial', session / 'trial2', '-o', out, '--quiet')
    assert rc == 0, err
    for d in (out, out / 'trial', out / 'trial2'):
        assert (d / convert.MARKER_FILE).read_text().startswith('tool: ballistic-convert\n')
    (out / 'trial2' / 'plot.svg').write_text('<svg/>')   # the user's, in a bag's folder: not replaced
    line = _assert_refused(*_run(session / 'trial', session / 'trial2', '-o', out, '--force')[::2])
    assert 'trial2/plot.svg' in line
    (out / 'trial2' / 'plot.svg').unlink()
    rc, _, err = _run(session / 'trial', session / 'trial2', '-o', out, '--force', '--quiet')
    assert rc == 0, err
    assert _hidden_leftovers(tmp_path) == []


# ================================================================================ 2. stop signals
#: Runs ballistic-convert in a subprocess that stops, mid-conversion, in every process that converts
#: (after the first records of a bag are written: derived/ open, CSVs half written, the reader process
#: running) and waits there to be signalled. It writes ``<pid>`` files into the ready folder: one per
#: converting process, and ``reader-<pid>`` for each reader process. argv: ready folder, converter args.
_RUNNER = textwrap.dedent('''
    import os, signal, sys, time
    from pathlib import Path
    from ballistic_ros import convert

    ready = Path(sys.argv[1])
    # a terminal's defaults, whatever the test runner's (nohup, a background job)
    for name in ('SIGTERM', 'SIGHUP', 'SIGQUIT'):
        signal.signal(getattr(signal, name), signal.SIG_DFL)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    if os.environ.get('RUNNER_IGNORE_SIGHUP'):
        signal.signal(signal.SIGHUP, signal.SIG_IGN)
    convert.READER_PROCESS_MESSAGES = 0     # the reader process even for the small demo bag

    class Reader(convert.ReaderProcess):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            (ready / f'reader-{self._proc.pid}').write_text('')

    convert.ReaderProcess = Reader
    records = convert._Sink.records

    def stalled(self, recs):
        records(self, recs)
        mark = ready / str(os.getpid())
        if not mark.exists():
            mark.write_text('')
            while True:          # a long conversion, still running when the signal comes
                time.sleep(0.05)

    convert._Sink.records = stalled
    sys.exit(convert.main(sys.argv[2:]))
''')


def _wait_for(condition: Callable[[], bool], what: str) -> None:
    deadline = time.monotonic() + WAIT_S
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f'timed out waiting for {what}')
        time.sleep(0.05)


def _gone(pid: int) -> bool:
    """Is a process gone (or a zombie that exited)?"""
    try:
        state = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()[0]
    except (OSError, IndexError):
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return True
        return False
    return state in ('Z', 'X')


@contextlib.contextmanager
def _stalled_run(ready: Path, args: list[str | Path], env: dict[str, str] | None = None,
                 converting: int = 1) -> Iterator[subprocess.Popen[str]]:
    """The converter started by _RUNNER, returned once ``converting`` processes are stalled mid-run."""
    ready.mkdir()
    proc = subprocess.Popen([sys.executable, '-c', _RUNNER, str(ready), *map(str, args)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO,
                            env={**os.environ, 'PYTHONPATH': str(REPO), **(env or {})},
                            start_new_session=True)   # its own process group, as a terminal's job
    try:
        _wait_for(lambda: proc.poll() is not None or
                  len([p for p in ready.iterdir() if p.name.isdigit()]) >= converting, 'the run to stall')
        assert proc.poll() is None, proc.communicate()
        yield proc
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.communicate(timeout=WAIT_S)


def _helper_pids(ready: Path, proc: subprocess.Popen[str]) -> list[int]:
    """The reader and worker processes of a stalled run (every pid in ready/ but the converter's)."""
    pids = [int(p.name.split('-')[-1]) for p in ready.iterdir()]
    return [pid for pid in pids if pid != proc.pid]


STOP_SIGNALS = [s for s in ('SIGTERM', 'SIGHUP', 'SIGINT', 'SIGQUIT') if hasattr(signal, s)]
#: (signal, sent to the whole process group as a terminal does: Ctrl-C, a closed terminal)
STOP_CASES = [(s, False) for s in STOP_SIGNALS] + [(s, True) for s in ('SIGINT', 'SIGHUP') if s in STOP_SIGNALS]


def _send(proc: subprocess.Popen[str], sig: int, group: bool) -> None:
    if group:
        os.killpg(proc.pid, sig)
    else:
        proc.send_signal(sig)


@pytest.mark.parametrize('name, group', STOP_CASES)
def test_a_stop_signal_mid_run_leaves_nothing(tmp_path: Path, name: str, group: bool) -> None:
    bag = _copy_demo(tmp_path / 'trial')
    out = tmp_path / 'out'
    with _stalled_run(tmp_path / 'ready', [bag, '-o', out]) as proc:
        helpers = _helper_pids(tmp_path / 'ready', proc)
        assert helpers, 'no reader process started'
        assert len(_hidden_leftovers(tmp_path)) == 1   # the run's temporary folder, half written
        sig = getattr(signal, name)
        _send(proc, sig, group)
        stdout, stderr = proc.communicate(timeout=WAIT_S)
    assert proc.returncode == 128 + sig, stderr
    assert stderr.splitlines() == [f'ballistic-convert: stopped by {name}: no output written'], stderr
    assert stdout == ''
    assert not out.exists()
    assert _hidden_leftovers(tmp_path) == []
    _wait_for(lambda: all(_gone(pid) for pid in helpers), 'the reader process to end')


def _long_demo(dst: Path, copies: int) -> Path:
    """bags/demo repeated ``copies`` times back to back (stamps shifted by the bag's span each time)."""
    msgs = list(bagio.iter_raw(DEMO))
    period = msgs[-1][2] - msgs[0][2] + 10_000_000   # + one marker period
    with bagio.open_writer(dst, 'mcap') as w:
        for topic, typ in bagio.bag_topics(DEMO).items():
            w.add_topic(topic, typ)
        for k in range(copies):
            for topic, _typ, log_ns, raw in msgs:
                sec, nsec = struct.unpack_from('<iI', raw, 4)   # header.stamp, first in little-endian CDR
                stamp = sec * 10 ** 9 + nsec + k * period
                buf = bytearray(raw)
                struct.pack_into('<iI', buf, 4, stamp // 10 ** 9, stamp % 10 ** 9)
                w.write(topic, log_ns + k * period, bytes(buf))
    shutil.copy(DEMO_PARAMS, dst.with_name(dst.name + '.yaml'))
    return dst


def _children(pid: int) -> list[int]:
    out = []
    for stat in Path('/proc').glob('[0-9]*/stat'):
        try:
            fields = stat.read_text().rsplit(')', 1)[1].split()
        except (OSError, IndexError):
            continue
        if int(fields[1]) == pid:
            out.append(int(stat.parent.name))
    return out


def test_sigterm_on_a_long_real_conversion(tmp_path: Path) -> None:
    """No hooks: a bag long enough for the reader process (over READER_PROCESS_MESSAGES messages),
    SIGTERM once the conversion is writing."""
    copies = convert.READER_PROCESS_MESSAGES // 18796 + 1   # bags/demo has 18796 messages
    bag = _long_demo(tmp_path / 'long', copies)
    out = tmp_path / 'out'
    if not Path('/proc/self/stat').exists():
        pytest.skip('needs /proc to find the reader process')
    proc = subprocess.Popen([sys.executable, '-m', 'ballistic_ros.convert', str(bag), '-o', str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO,
                            env={**os.environ, 'PYTHONPATH': str(REPO)})
    try:
        _wait_for(lambda: proc.poll() is not None or
                  (bool(_children(proc.pid)) and any(tmp_path.glob('.out.tmp-*/out/derived'))),
                  'the conversion to start')
        readers = _children(proc.pid)
        proc.send_signal(signal.SIGTERM)
        _, stderr = proc.communicate(timeout=WAIT_S)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    if proc.returncode == 0:
        pytest.skip('the conversion ended before the signal came')
    assert proc.returncode == 128 + signal.SIGTERM, stderr
    assert stderr.splitlines()[-1] == 'ballistic-convert: stopped by SIGTERM: no output written'
    assert not out.exists() and _hidden_leftovers(tmp_path) == []
    _wait_for(lambda: all(_gone(pid) for pid in readers), 'the reader process to end')


@pytest.mark.parametrize('name, group', [('SIGTERM', False), ('SIGINT', True)])
def test_a_stop_signal_stops_the_job_workers(tmp_path: Path, name: str, group: bool) -> None:
    bags = [_copy_demo(tmp_path / 'in' / bag_name) for bag_name in ('alice', 'bob')]
    out = tmp_path / 'out'
    sig = getattr(signal, name)
    with _stalled_run(tmp_path / 'ready', [*bags, '-o', out, '--jobs', '2'], converting=2) as proc:
        workers = _helper_pids(tmp_path / 'ready', proc)
        assert len(workers) == 2
        _send(proc, sig, group)
        _, stderr = proc.communicate(timeout=WAIT_S)
    assert proc.returncode == 128 + sig, stderr
    assert stderr.splitlines() == [f'ballistic-convert: stopped by {name}: no output written'], stderr
    assert not out.exists() and _hidden_leftovers(tmp_path) == []
    assert all(_gone(pid) for pid in workers)


def test_an_ignored_sighup_stays_ignored(tmp_path: Path) -> None:
    """Under nohup, SIGHUP does not stop the run (the next SIGTERM does)."""
    bag = _copy_demo(tmp_path / 'trial')
    with _stalled_run(tmp_path / 'ready', [bag, '-o', tmp_path / 'out'], env={'RUNNER_IGNORE_SIGHUP': '1'}) as proc:
        proc.send_signal(signal.SIGHUP)
        proc.send_signal(signal.SIGTERM)
        proc.communicate(timeout=WAIT_S)
    assert proc.returncode == 128 + signal.SIGTERM


def test_the_next_run_sweeps_what_a_killed_run_left(tmp_path: Path) -> None:
    """SIGKILL cannot be caught: the next run of the same OUT removes the dead run's temporary folder."""
    bag = _copy_demo(tmp_path / 'trial')
    out = tmp_path / 'out'
    with _stalled_run(tmp_path / 'ready', [bag, '-o', out]) as proc:
        proc.kill()
        proc.communicate(timeout=WAIT_S)
    left = _hidden_leftovers(tmp_path)
    assert len(left) == 1 and left[0].startswith('.out.tmp-')
    rc, _, err = _run(bag, '-o', out, '--quiet')
    assert rc == 0, err
    assert _hidden_leftovers(tmp_path) == []
    assert 'removed 1 temporary folder' in err and left[0] in err


def _dead_pid() -> int:
    child = subprocess.Popen([sys.executable, '-c', 'pass'])
    child.wait()
    return child.pid


def test_the_sweep_never_touches_a_live_or_foreign_folder(tmp_path: Path) -> None:
    bag = _copy_demo(tmp_path / 'trial')
    host = socket.gethostname()
    live = subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(3600)'])   # another live run
    try:
        live_start = convert._process_start(live.pid)
        assert live_start, 'no /proc here'
        owners = {
            '.out.tmp-dead': f'{host} {_dead_pid()}',
            '.out.tmp-reused': f'{host} {live.pid} 1',                  # pid alive, but another process now
            '.out.tmp-live': f'{host} {live.pid} {live_start}',         # a live run's
            '.out.tmp-otherhost': f'not-{host} {_dead_pid()}',          # another machine's run
            '.out.tmp-noowner': None,                                   # not made by this version: unknown
            '.other.tmp-dead': f'{host} {_dead_pid()}',                 # another OUT's
            '.out.old-dead': f'{host} {_dead_pid()}',                   # the previous OUT of a cut --force
        }
        for name, owner in owners.items():
            (tmp_path / name).mkdir()
            (tmp_path / name / 'steps.csv').write_text('partial\n')
            if owner is not None:
                (tmp_path / name / 'owner').write_text(owner + '\n')
        rc, _, err = _run(bag, '-o', tmp_path / 'out', '--quiet')
    finally:
        live.kill()
        live.wait()
    assert rc == 0, err
    left = set(_hidden_leftovers(tmp_path))
    assert left == {'.out.tmp-live', '.out.tmp-otherhost', '.out.tmp-noowner', '.other.tmp-dead',
                    '.out.old-dead'}
    assert 'left in place' in err   # the .old- one: OUT was not there when the run started
    # once OUT is again one it wrote, the dead --force run's .old- folder goes too
    rc, _, err = _run(bag, '-o', tmp_path / 'out', '--quiet', '--force')
    assert rc == 0, err
    assert '.out.old-dead' not in _hidden_leftovers(tmp_path)


# ================================================================================ 3. bounded plot
def _step(k: int, com_x: float, com_xdot: float, omega: float = 3.0) -> Step:
    e = 0.5 * com_xdot ** 2 - 0.5 * (omega * com_x) ** 2
    return Step(k, 'left' if k % 2 else 'right', 'right' if k % 2 else 'left', k * 10 ** 9, com_x, com_xdot,
                omega, e, com_x + com_xdot / omega, com_xdot > -omega * com_x)


ABSURD = [(1e30, 1.0), (0.1, 1e30), (-1e30, -1e30), (float('inf'), 0.5), (0.1, float('nan')),
          (100.0, 1.0), (0.1, float('-inf'))]   # (com_x, com_xdot); 100.0: a marker 100 m off


def test_the_plot_is_bounded_whatever_the_steps(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import matplotlib.axes
    import matplotlib.figure

    seen: dict[str, Any] = {}
    contour, savefig = matplotlib.axes.Axes.contour, matplotlib.figure.Figure.savefig

    def spy_contour(self: Any, *args: Any, **kwargs: Any) -> Any:
        seen['levels'] = len(kwargs['levels'])
        seen['grid'] = np.shape(args[0])
        return contour(self, *args, **kwargs)

    def spy_savefig(self: Any, *args: Any, **kwargs: Any) -> Any:
        ax = self.axes[0]
        seen['limits'] = (*ax.get_xlim(), *ax.get_ylim())
        seen['texts'] = [t.get_text() for t in ax.texts]
        return savefig(self, *args, **kwargs)

    monkeypatch.setattr(matplotlib.axes.Axes, 'contour', spy_contour)
    monkeypatch.setattr(matplotlib.figure.Figure, 'savefig', spy_savefig)
    good = [_step(k, -0.1, 1.1) for k in range(1, 5)]
    bad = [_step(10 + k, x, v) for k, (x, v) in enumerate(ABSURD)]
    png = tmp_path / 'p.png'
    off_scale = convert.plot_phase_portrait([('a', good + bad)], png)
    assert off_scale == len(ABSURD)
    assert png.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    # walking toe-off states are within a few m/s: the axes stay there, whatever the outliers
    assert all(np.isfinite(seen['limits'])) and max(map(abs, seen['limits'])) <= 6.0, seen['limits']
    assert seen['levels'] <= 41 and seen['grid'] == (300, 300)
    assert any(f'{len(ABSURD)} of {len(good) + len(bad)} steps off-scale' in t for t in seen['texts'])
    # only absurd steps: still a figure, with the note
    assert convert.plot_phase_portrait([('a', bad)], png) == len(ABSURD)


def test_a_1e30_burst_loses_no_output(tmp_path: Path) -> None:
    """Markers at 1e30 m for 0.2 s in the middle of the walk: every output is written, exit 0."""
    def burst(frame: int, xyz: np.ndarray) -> np.ndarray:
        return np.full_like(xyz, 1e30) if 300 <= frame < 320 else xyz

    bag = _mutated_demo(tmp_path / 'burst', markers=burst)
    out = tmp_path / 'out'
    rc, stdout, err = _run(bag, '-o', out)
    assert rc == 0, err
    for name in (*CSV_OUTPUTS, 'phase_portrait.png', 'derived/metadata.yaml'):
        assert (out / name).is_file(), name
    assert 'internal error' not in err and 'steps' in stdout


def test_a_failing_plot_loses_no_output(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    def broken(*_args: Any, **_kwargs: Any) -> int:
        raise MemoryError('the plot ran out of memory')

    monkeypatch.setattr(convert, 'plot_phase_portrait', broken)
    bag = _copy_demo(tmp_path / 'trial')
    out = tmp_path / 'out'
    rc, stdout, err = _run(bag, '-o', out)
    assert rc == 0, err
    for name in (*CSV_OUTPUTS, 'derived/metadata.yaml'):
        assert (out / name).is_file(), name
    assert len(list(csv.reader((out / 'steps.csv').open()))) == 1 + 14   # bags/demo.truth.csv: 14 steps
    assert not (out / 'phase_portrait.png').exists()
    notes = [m for m in _quality_messages(out) if 'phase_portrait.png not written' in m]
    assert len(notes) == 1 and 'the plot ran out of memory' in notes[0]
    assert err.splitlines() == [f'ballistic-convert: trial: {notes[0]}']
    assert 'phase_portrait.png not written' in stdout
    # several bags: every bag's outputs and summary.csv stay
    batch = tmp_path / 'batch'
    rc, _, err = _run(bag, _copy_demo(tmp_path / 'trial2'), '-o', batch, '--quiet')
    assert rc == 0, err
    assert (batch / 'summary.csv').is_file() and (batch / 'trial2' / 'steps.csv').is_file()
    assert 'phase_portrait.png (all bags) not written' in err
    with (batch / 'summary.csv').open(newline='') as f:
        assert all('phase_portrait.png not written' in row['note'] for row in csv.DictReader(f))


# ================================================================================== 4. 0 steps: why
def test_a_run_without_steps_says_why(tmp_path: Path) -> None:
    """No load on any insole: no gait event, so no step; stdout, stderr and quality.csv say why."""
    bag = _mutated_demo(tmp_path / 'unloaded', load=lambda _fz: 0.0)
    out = tmp_path / 'out'
    rc, stdout, err = _run(bag, '-o', out)
    assert rc == 0, err
    assert len(list(csv.reader((out / 'steps.csv').open()))) == 1
    line = stdout.strip()
    assert line.startswith('unloaded: 0 steps') and '; 0 steps: ' in line, line
    why = line.split('; 0 steps: ', 1)[1]
    assert err.splitlines() == [f'ballistic-convert: unloaded: 0 steps: {why}']
    assert any(why.split(' (')[0] in m for m in _quality_messages(out)), _quality_messages(out)
    # in a batch, summary.csv's note column says it
    batch = tmp_path / 'batch'
    rc, _, err = _run(bag, _copy_demo(tmp_path / 'trial'), '-o', batch, '--quiet')
    assert rc == 0, err
    with (batch / 'summary.csv').open(newline='') as f:
        rows = {row['bag']: row for row in csv.DictReader(f)}
    assert rows['unloaded']['steps'] == '0' and rows['unloaded']['note'].startswith('0 steps: ')
    assert rows['trial']['note'] == ''


def test_the_converter_counts_say_what_was_seen(tmp_path: Path) -> None:
    """Without the pipeline's own note, the converter's fallback names the counts it saw."""
    bag = _mutated_demo(tmp_path / 'unloaded', load=lambda _fz: 0.0)
    rc, stdout, _ = _run(bag, '-o', tmp_path / 'out')
    assert rc == 0 and '; 0 steps: ' in stdout
    if 'toe-offs' not in stdout:
        pytest.skip("the pipeline's own note explains it (no converter fallback)")
    assert '0 toe-offs, 0 heel contacts' in stdout and 'of 896 COM samples valid' in stdout
