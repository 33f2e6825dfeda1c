"""Packaging: colcon builds the package into a fresh workspace the way a ROS user builds it; the core stays
ROS-free."""

from __future__ import annotations

import ast
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
PACKAGE = 'ballistic_ros'
CONSOLE_SCRIPTS = {
    'marker_ingest', 'com_estimator', 'gait_events', 'checker', 'monitor', 'bag_play', 'ballistic_up',
    'ballistic-convert', 'ballistic-import', 'ballistic-demo',
}
EXEC_DEPENDS = {
    'rclpy', 'std_msgs', 'geometry_msgs', 'sensor_msgs', 'nav_msgs', 'diagnostic_msgs', 'visualization_msgs',
    'builtin_interfaces', 'rosgraph_msgs', 'python3-numpy', 'python3-scipy', 'python3-yaml',
    'python3-matplotlib',
}
# What a ROS user's workspace holds of the repository: the package, nothing of the developer's state.
SOURCE_ITEMS = ['package.xml', 'setup.py', 'setup.cfg', 'resource', PACKAGE, 'config', 'launch']
PURE_CORE_FORBIDDEN = ('rclpy', 'rcl_interfaces', 'rosidl_runtime_py', 'rosbags', 'builtin_interfaces')


def _copy_source(dst: Path) -> None:
    dst.mkdir(parents=True)
    ignore = shutil.ignore_patterns('__pycache__', '*.pyc', '*.egg-info')
    for item in SOURCE_ITEMS:
        src = REPO / item
        if src.is_dir():
            shutil.copytree(src, dst / item, ignore=ignore)
        elif src.exists():
            shutil.copy2(src, dst / item)


@pytest.fixture(scope='module')
def colcon_ws(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``colcon build`` (plain install, isolated layout) of a copy of the source in a temporary workspace."""
    colcon = Path(sys.executable).with_name('colcon')
    if not colcon.exists():
        pytest.skip(f'colcon not found beside {sys.executable}; run `make venv`')
    ws = tmp_path_factory.mktemp('ws')
    _copy_source(ws / 'src' / PACKAGE)
    env = dict(os.environ)
    env['AMENT_PREFIX_PATH'] = sys.prefix  # the venv: where the ROS dependencies live
    env.pop('PYTHONPATH', None)
    proc = subprocess.run(
        [str(colcon), '--log-base', str(ws / 'log'), 'build',
         '--base-paths', str(ws / 'src'), '--build-base', str(ws / 'build'),
         '--install-base', str(ws / 'install'), '--event-handlers', 'console_direct+'],
        cwd=ws, env=env, capture_output=True, text=True, timeout=300,
    )
    assert proc.returncode == 0, f'colcon build failed:\n{proc.stdout[-4000:]}\n{proc.stderr[-4000:]}'
    return ws


def _prefix(ws: Path) -> Path:
    return ws / 'install' / PACKAGE


def test_ament_index_and_package_xml(colcon_ws: Path) -> None:
    prefix = _prefix(colcon_ws)
    marker = prefix / 'share' / 'ament_index' / 'resource_index' / 'packages' / PACKAGE
    assert marker.is_file(), 'missing the ament index entry that ros2 run/pkg relies on'
    installed_xml = prefix / 'share' / PACKAGE / 'package.xml'
    assert installed_xml.read_text() == (REPO / 'package.xml').read_text()
    # Found through the ament index exactly like `ros2 run` does.
    proc = subprocess.run(
        [sys.executable, '-c',
         'from ament_index_python.packages import get_package_prefix, get_package_share_directory;'
         f'print(get_package_prefix("{PACKAGE}")); print(get_package_share_directory("{PACKAGE}"))'],
        env={**os.environ, 'AMENT_PREFIX_PATH': f'{prefix}{os.pathsep}{sys.prefix}'},
        capture_output=True, text=True, timeout=60,
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == [str(prefix), str(prefix / 'share' / PACKAGE)]


def test_package_xml_is_valid_format3() -> None:
    from catkin_pkg.package import parse_package

    pkg = parse_package(str(REPO / 'package.xml'))
    assert pkg.package_format == 3
    assert (pkg.name, pkg.version) == (PACKAGE, '0.1.0')
    assert pkg.licenses == ['BSD-3-Clause']
    assert pkg.maintainers and all('@' in m.email for m in pkg.maintainers)
    assert [e.content for e in pkg.exports if e.tagname == 'build_type'] == ['ament_python']
    assert {d.name for d in pkg.exec_depends} >= EXEC_DEPENDS
    assert 'python3-pytest' in {d.name for d in pkg.test_depends}
    pkg.validate()


def test_console_scripts_installed_with_venv_interpreter(colcon_ws: Path) -> None:
    libdir = _prefix(colcon_ws) / 'lib' / PACKAGE
    installed = {p.name for p in libdir.iterdir()}
    assert installed >= CONSOLE_SCRIPTS, f'missing: {sorted(CONSOLE_SCRIPTS - installed)}'
    for name in CONSOLE_SCRIPTS:
        exe = libdir / name
        assert os.access(exe, os.X_OK), f'{exe} is not executable'
        shebang = exe.read_text().splitlines()[0]
        interpreter = Path(shebang[2:].strip().split()[0])
        assert shebang.startswith('#!') and interpreter.parent == Path(sys.executable).parent, (
            f'{name} runs with {interpreter}, not the venv interpreter beside {sys.executable}')


def test_installed_executable_runs_from_the_install(colcon_ws: Path) -> None:
    """With the environment a sourced workspace gives (PYTHONPATH), the installed copy is what runs."""
    prefix = _prefix(colcon_ws)
    site = prefix / 'lib' / f'python{sys.version_info.major}.{sys.version_info.minor}' / 'site-packages'
    env = {**os.environ, 'PYTHONPATH': str(site), 'AMENT_PREFIX_PATH': f'{prefix}{os.pathsep}{sys.prefix}'}
    where = subprocess.run([sys.executable, '-c', f'import {PACKAGE}; print({PACKAGE}.__file__)'],
                           env=env, capture_output=True, text=True, timeout=60, cwd=colcon_ws)
    assert where.returncode == 0, where.stderr
    assert Path(where.stdout.strip()).is_relative_to(site)
    proc = subprocess.run([str(prefix / 'lib' / PACKAGE / 'bag_play'), '--help'],
                          env=env, capture_output=True, text=True, timeout=60, cwd=colcon_ws)
    assert proc.returncode == 0, proc.stderr
    assert 'usage: bag_play' in proc.stdout and '--rate' in proc.stdout


def test_config_and_launch_installed(colcon_ws: Path) -> None:
    share = _prefix(colcon_ws) / 'share' / PACKAGE
    sources = sorted((REPO / 'config').glob('*.yaml')) + sorted((REPO / 'config' / 'markers').glob('*.yaml'))
    assert (REPO / 'config' / 'ballistic.yaml') in sources, 'config/ballistic.yaml (the defaults) is missing'
    for src in sources:
        dst = share / src.relative_to(REPO)
        assert dst.is_file() and dst.read_bytes() == src.read_bytes(), f'{dst} not installed'
    for src in sorted((REPO / 'launch').glob('*.py')):
        assert (share / 'launch' / src.name).is_file(), f'launch/{src.name} not installed'


def _imported_modules(tree: ast.AST) -> set[str]:
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module)
        elif isinstance(node, ast.Call):  # importlib.import_module('x') / __import__('x')
            func = node.func
            fname = func.attr if isinstance(func, ast.Attribute) else getattr(func, 'id', '')
            if fname in {'import_module', '__import__'} and node.args:
                arg = node.args[0]
                if isinstance(arg, ast.Constant) and isinstance(arg.value, str):
                    names.add(arg.value)
    return names


def _forbidden(module: str) -> bool:
    top = module.split('.')[0]
    return top in PURE_CORE_FORBIDDEN or top.endswith('_msgs') or top.startswith('rclpy')


def test_core_imports_no_ros() -> None:
    core = REPO / PACKAGE / 'core'
    files = sorted(core.rglob('*.py'))
    assert files, f'no modules under {core}'
    offenders = []
    for path in files:
        tree = ast.parse(path.read_text(), filename=str(path))
        offenders += [f'{path.relative_to(REPO)}: {m}' for m in sorted(_imported_modules(tree)) if _forbidden(m)]
    assert not offenders, 'the core must stay ROS-free:\n' + '\n'.join(offenders)


def test_core_import_pulls_in_no_ros_at_runtime() -> None:
    """Transitively too: importing every core module loads no rclpy / message package."""
    modules = [f'{PACKAGE}.core.' + p.stem for p in sorted((REPO / PACKAGE / 'core').glob('*.py'))
               if p.stem != '__init__']
    code = (
        'import importlib, sys\n'
        f'for m in {modules!r}: importlib.import_module(m)\n'
        'bad = sorted(m for m in sys.modules if m.split(".")[0] == "rclpy" or m.split(".")[0].endswith("_msgs"))\n'
        'print(",".join(bad))\n'
    )
    proc = subprocess.run([sys.executable, '-c', code], cwd=REPO, capture_output=True, text=True, timeout=120,
                          env={**os.environ, 'PYTHONPATH': str(REPO)})
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert proc.stdout.strip() == '', f'core imports pulled in: {proc.stdout.strip()}'
