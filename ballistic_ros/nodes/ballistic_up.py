"""``ballistic_up``: start the four ballistic_ros nodes as separate processes (launch stand-in).

Usage::

    ballistic_up [--params-file FILE] [--nodes NAME ...] [--ros-args ARGS...]

Starts ``marker_ingest``, ``com_estimator``, ``gait_events`` and ``checker`` (or ``--nodes``), each as
``<exe> --ros-args --params-file FILE [ARGS...]``: everything after ``--ros-args`` (remappings, ``-p``,
``--log-level``, further ``--params-file``) is passed to every node. The executables are found like
``ros2 run`` finds them: next to this one (``<prefix>/lib/ballistic_ros``), else through the ament index
(``AMENT_PREFIX_PATH`` -> ``share/ament_index/resource_index/packages/ballistic_ros`` ->
``<prefix>/lib/ballistic_ros``).

This is what ``launch/ballistic.launch.py`` does on a full ROS install (no ``ros2 launch`` here). Nothing here
imports rclpy.

Signals: SIGINT/SIGTERM are forwarded (as SIGINT) to every node once; a node still running 1.8 s later is
killed, so ``ballistic_up`` is gone within 2 s. The nodes run in their own process group (a Ctrl-C in the
terminal reaches them once, through this supervisor) and get SIGTERM if the supervisor dies.

Output: each node's stdout and stderr pass through this process line by line (to its stdout and stderr),
and the last :data:`TAIL_LINES` lines of each node are kept. When a node exits on its own, or exits non-zero
while being stopped, its name, its exit status and those last lines (where the node states its cause: a
refused parameter, a fault with its traceback) are printed on stderr::

    ballistic_up: com_estimator exited with status 1; stopping the other nodes
    ballistic_up: com_estimator: last lines of its log:
    ballistic_up: com_estimator: | [ERROR] [...] [com_estimator]: fault in on_frame (...): ...; stopping (exit status 1)

Node exit statuses (nodes/common.py): 0 after SIGINT/SIGTERM, 1 a fault (an unexpected exception), 2 invalid
parameters; negative: killed by that signal.

Exit status: 0 after a requested shutdown in which every node exited cleanly; 1 if a node exits on its own
(whatever its status: a node never ends by itself; the others are then stopped) or did not exit cleanly
when asked; 2 on bad arguments or a missing executable.
"""
from __future__ import annotations

import argparse
import ctypes
import os
import signal
import subprocess
import sys
import threading
import time
from collections import deque
from collections.abc import Sequence
from pathlib import Path
from typing import IO, Any, BinaryIO

PACKAGE = 'ballistic_ros'
NODES = ('marker_ingest', 'com_estimator', 'gait_events', 'checker')
STOP_GRACE_S = 1.8
POLL_S = 0.05
#: Lines of a node's output kept to report why it exited (a traceback's last frames and its cause line).
TAIL_LINES = 8
#: Wall seconds to wait, after a node exited, for the rest of its output to come through the pipes.
DRAIN_S = 1.0


def find_executable(name: str, here: Path | None = None) -> Path | None:
    """``name`` next to this executable, else ``<prefix>/lib/ballistic_ros/<name>`` via the ament index."""
    candidates = []
    if here is not None:
        candidates.append(here / name)
    for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        if prefix and (Path(prefix) / 'share' / 'ament_index' / 'resource_index' / 'packages' / PACKAGE).is_file():
            candidates.append(Path(prefix) / 'lib' / PACKAGE / name)
    for c in candidates:
        if c.is_file() and os.access(c, os.X_OK):
            return c
    return None


def _die_with_parent() -> None:  # pragma: no cover - runs in the child
    """Child set-up: own process group, SIGTERM when the supervisor dies (Linux)."""
    os.setpgrp()
    try:
        libc = ctypes.CDLL('libc.so.6', use_errno=True)
        libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except OSError:
        pass


def parse_args(argv: Sequence[str]) -> tuple[argparse.Namespace, list[str]]:
    argv = list(argv)
    ros_args: list[str] = []
    if '--ros-args' in argv:
        i = argv.index('--ros-args')
        argv, ros_args = argv[:i], argv[i + 1:]
    parser = argparse.ArgumentParser(prog='ballistic_up', description='Start the four ballistic_ros nodes as '
                                     'separate processes with one params file.')
    parser.add_argument('--params-file', metavar='FILE', help='ROS 2 params file given to every node')
    parser.add_argument('--nodes', nargs='+', choices=NODES, default=list(NODES), metavar='NAME',
                        help=f'nodes to start (default: {" ".join(NODES)})')
    args = parser.parse_args(argv)
    if args.params_file and not Path(args.params_file).is_file():
        parser.error(f'--params-file {args.params_file}: no such file')
    return args, ros_args


class _Output:
    """One node's output: passed through line by line, its last lines kept."""

    def __init__(self, name: str, write_lock: threading.Lock) -> None:
        self.name = name
        self.tail: deque[bytes] = deque(maxlen=TAIL_LINES)
        self.lock = threading.Lock()
        self.write_lock = write_lock
        self.threads: list[threading.Thread] = []

    def pump(self, src: IO[bytes], dst: BinaryIO) -> None:
        """Start passing ``src`` through to ``dst`` (a thread until ``src`` ends)."""
        thread = threading.Thread(target=self._run, args=(src, dst), name=f'{self.name}-output', daemon=True)
        thread.start()
        self.threads.append(thread)

    def _run(self, src: IO[bytes], dst: BinaryIO) -> None:
        try:
            for line in iter(src.readline, b''):
                with self.lock:
                    self.tail.append(line)
                with self.write_lock:
                    try:
                        dst.write(line)
                        dst.flush()
                    except (OSError, ValueError):  # our own output closed: keep draining the pipe
                        pass
        finally:
            src.close()

    def last_lines(self, timeout: float = DRAIN_S) -> list[str]:
        """The node's last lines (after its output has ended, waiting at most ``timeout``)."""
        deadline = time.monotonic() + timeout
        for thread in self.threads:
            thread.join(max(0.0, deadline - time.monotonic()))
        with self.lock:
            lines = list(self.tail)
        return [line.decode('utf-8', 'replace').rstrip('\r\n') for line in lines if line.strip()]


def _status(rc: int) -> str:
    """``N`` or ``-N (killed by SIGNAME)``."""
    if rc < 0:
        try:
            return f'{rc} (killed by {signal.Signals(-rc).name})'
        except ValueError:
            return str(rc)
    return str(rc)


class Supervisor:
    """The node processes, their output, their shutdown and the exit status."""

    def __init__(self, commands: dict[str, list[str]], stdout: BinaryIO | None = None,
                 stderr: BinaryIO | None = None, env: dict[str, str] | None = None) -> None:
        self.commands = commands
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        self.outputs: dict[str, _Output] = {}
        self.stopping = False
        self.failed: str | None = None
        self.signalled: set[str] = set()
        self.stdout = stdout if stdout is not None else sys.stdout.buffer
        self.stderr = stderr if stderr is not None else sys.stderr.buffer
        self.env = env
        self._write_lock = threading.Lock()

    def start(self) -> None:
        env = dict(os.environ if self.env is None else self.env)
        env.setdefault('PYTHONUNBUFFERED', '1')  # the nodes' own prints come through as they happen
        if _isatty(self.stderr):
            env.setdefault('RCUTILS_COLORIZED_OUTPUT', '1')  # keep the log colours in a terminal
        for name, cmd in self.commands.items():
            proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL,
                                    env=env, preexec_fn=_die_with_parent)  # noqa: PLW1509
            out = _Output(name, self._write_lock)
            assert proc.stdout is not None and proc.stderr is not None
            out.pump(proc.stdout, self.stdout)
            out.pump(proc.stderr, self.stderr)
            self.procs[name] = proc
            self.outputs[name] = out

    def say(self, line: str) -> None:
        """One line of our own on stderr (never split by a node's line)."""
        with self._write_lock:
            try:
                self.stderr.write(f'ballistic_up: {line}\n'.encode())
                self.stderr.flush()
            except (OSError, ValueError):
                pass

    def report_exit(self, name: str, rc: int, what: str) -> None:
        """A node's exit status and its last lines (its cause)."""
        self.say(f'{name} exited with status {_status(rc)}{what}')
        lines = self.outputs[name].last_lines() if name in self.outputs else []
        if lines:
            self.say(f'{name}: last lines of its log:')
            for line in lines:
                self.say(f'{name}: | {line}')
        else:
            self.say(f'{name}: its log is empty')

    def request_stop(self, signum: int = signal.SIGINT, _frame: object = None) -> None:
        if self.stopping:
            return
        self.stopping = True
        for name, p in self.procs.items():
            if p.poll() is None:
                try:
                    p.send_signal(signal.SIGINT)
                    self.signalled.add(name)
                except ProcessLookupError:
                    pass

    def wait(self) -> int:
        while not self.stopping:
            for name, p in self.procs.items():
                rc = p.poll()
                if rc is not None:
                    self.failed = name
                    self.request_stop()
                    self.report_exit(name, rc, '; stopping the other nodes')
                    break
            else:
                time.sleep(POLL_S)
        deadline = time.monotonic() + STOP_GRACE_S
        for name, p in self.procs.items():
            try:
                p.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                self.say(f'{name} did not stop within {STOP_GRACE_S:g} s; killed')
                p.kill()
                p.wait()
            else:
                if name != self.failed and p.returncode != 0:
                    self.report_exit(name, p.returncode, ' when asked to stop' if name in self.signalled else '')
        if self.failed is not None:
            return 1
        return 0 if all(p.returncode == 0 for p in self.procs.values()) else 1


def _isatty(stream: Any) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False


def main(argv: Sequence[str] | None = None) -> int:
    args, ros_args = parse_args(sys.argv[1:] if argv is None else argv)
    here = Path(sys.argv[0]).absolute().parent if sys.argv and sys.argv[0] else None
    commands: dict[str, list[str]] = {}
    for name in args.nodes:
        exe = find_executable(name, here)
        if exe is None:
            print(f'ballistic_up: executable {name} not found next to {here} nor in the ament index '
                  f'(AMENT_PREFIX_PATH); build the package first', file=sys.stderr)
            return 2
        cmd = [str(exe), '--ros-args']
        if args.params_file:
            cmd += ['--params-file', args.params_file]
        commands[name] = cmd + ros_args
    sup = Supervisor(commands)
    signal.signal(signal.SIGINT, sup.request_stop)
    signal.signal(signal.SIGTERM, sup.request_stop)
    sup.start()
    return sup.wait()


if __name__ == '__main__':
    sys.exit(main())
