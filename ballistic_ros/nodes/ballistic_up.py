"""``ballistic_up``: start the four ballistic_ros nodes as separate processes (launch stand-in).

Usage::

    ballistic_up [--params-file FILE] [--nodes NAME ...] [--ros-args ARGS...]

Starts ``marker_ingest``, ``com_estimator``, ``gait_events`` and ``checker`` (or ``--nodes``), each as
``<exe> --ros-args --params-file FILE [ARGS...]``: everything after ``--ros-args`` (remappings, ``-p``,
``--log-level``, further ``--params-file``) is passed to every node. The executables are found like
``ros2 run`` finds them: next to this one (``<prefix>/lib/ballistic_ros``), else through the ament index
(``AMENT_PREFIX_PATH`` -> ``share/ament_index/resource_index/packages/ballistic_ros`` ->
``<prefix>/lib/ballistic_ros``). The nodes share this process's stdout/stderr.

This is what ``launch/ballistic.launch.py`` does on a full ROS install (no ``ros2 launch`` here). Nothing here
imports rclpy.

Signals: SIGINT/SIGTERM are forwarded (as SIGINT) to every node once; a node still running 1.8 s later is
killed, so ``ballistic_up`` is gone within 2 s. The nodes run in their own process group (a Ctrl-C in the
terminal reaches them once, through this supervisor) and get SIGTERM if the supervisor dies.

Exit status: 0 after a requested shutdown in which every node exited cleanly; 1 if a node dies on its own
(the others are then stopped: one line ``ballistic_up: <node> exited with status N`` on stderr; a node
refusing its parameters has already said why), or did not exit cleanly when asked; 2 on bad arguments or a
missing executable.
"""
from __future__ import annotations

import argparse
import ctypes
import os
import signal
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path

PACKAGE = 'ballistic_ros'
NODES = ('marker_ingest', 'com_estimator', 'gait_events', 'checker')
STOP_GRACE_S = 1.8
POLL_S = 0.05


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


class Supervisor:
    """The node processes, their shutdown and the exit status."""

    def __init__(self, commands: dict[str, list[str]]) -> None:
        self.commands = commands
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        self.stopping = False
        self.failed: str | None = None

    def start(self) -> None:
        for name, cmd in self.commands.items():
            self.procs[name] = subprocess.Popen(cmd, preexec_fn=_die_with_parent)  # noqa: PLW1509

    def request_stop(self, signum: int = signal.SIGINT, _frame: object = None) -> None:
        if self.stopping:
            return
        self.stopping = True
        for p in self.procs.values():
            if p.poll() is None:
                try:
                    p.send_signal(signal.SIGINT)
                except ProcessLookupError:
                    pass

    def wait(self) -> int:
        while not self.stopping:
            for name, p in self.procs.items():
                rc = p.poll()
                if rc is not None:
                    self.failed = name
                    print(f'ballistic_up: {name} exited with status {rc}; stopping the other nodes',
                          file=sys.stderr, flush=True)
                    self.request_stop()
                    break
            else:
                time.sleep(POLL_S)
        deadline = time.monotonic() + STOP_GRACE_S
        for name, p in self.procs.items():
            try:
                p.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                print(f'ballistic_up: {name} did not stop within {STOP_GRACE_S:g} s; killed', file=sys.stderr,
                      flush=True)
                p.kill()
                p.wait()
        if self.failed is not None:
            return 1
        return 0 if all(p.returncode == 0 for p in self.procs.values()) else 1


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
