"""Configuration faults (issue #11): one reading and one validation for the nodes and the offline tools.

The independent truth for how a params file is typed is rcl itself: the same file given to an rclpy context
(``--ros-args --params-file``), as a node gets it. Offline refusals are checked through ``ballistic-convert
--params`` (one line on stderr, no traceback, no OUT); the nodes' side is in test_faults_nodes.py.
"""
from __future__ import annotations

import math
import os
import subprocess
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import rclpy
from rclpy.context import Context
from rclpy.node import Node

from ballistic_ros.core import config
from ballistic_ros.core.com import ComEstimator
from ballistic_ros.core.config import check_marker_rate, load_config, rcl_scalar, read_params_file
from ballistic_ros.core.errors import ConfigError
from ballistic_ros.core.records import NS_PER_S

REPO = Path(__file__).resolve().parent.parent
DEMO = REPO / 'bags' / 'demo'
SUBJECT = 'body_mass_kg: 70.0\nheight_m: 1.75\n'


def _params(tmp_path: Path, body: str, name: str = 'p.yaml', subject: bool = True) -> Path:
    p = tmp_path / name
    text = (SUBJECT if subject else '') + body
    p.write_text('/**:\n  ros__parameters:\n' + ''.join(f'    {line}\n' for line in text.splitlines()))
    return p


def _rcl_parameters(path: Path) -> dict[str, Any]:
    """The parameters rcl gives a node for this params file (the node's overrides, as rclpy reads them)."""
    ctx = Context()
    rclpy.init(args=['probe', '--ros-args', '--params-file', str(path)], context=ctx,
               domain_id=int(os.environ.get('ROS_DOMAIN_ID', '0')))
    try:
        node = Node('rcl_typing_probe', context=ctx)
        try:
            return {name: p.value for name, p in node._parameter_overrides.items()}  # no public accessor
        finally:
            node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)


def _rcl_refuses(path: Path) -> bool:
    ctx = Context()
    try:
        rclpy.init(args=['probe', '--ros-args', '--params-file', str(path)], context=ctx,
                   domain_id=int(os.environ.get('ROS_DOMAIN_ID', '0')))
    except Exception:  # noqa: BLE001 - rclpy's RCLError
        return True
    rclpy.try_shutdown(context=ctx)
    return False


# -- typing: the offline reader reads a file as rcl does --------------------------------------------------
#: Plain scalars PyYAML (YAML 1.1) and rcl (C strtol/strtod) type differently, and a few they agree on.
TRICKY = ['1.0e9', '1e9', '1.0e-3', 'inf', '.inf', '-.INF', 'infinity', 'nan', '.nan', '0x10', '010', '-010',
          '08', '1_000', '~', 'null', 'yes', 'y', 'N', 'off', 'tRue', '12:30', '2001-12-14', '1e999', '1e-400',
          '1e-310', '+5', '-0x1p3', '.5', '5.', '99999999999999999999', '0o17', '0b101', '0x', '+.nan',
          "'1.0e9'", '"yes"', '!!str 5', '!!float 5', '"  5"', '[1, 2]', '[yes, no]', '[/a, /b]', '[]']


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, list) or isinstance(b, list):
        return list(a or []) == list(b or []) and [type(x) for x in a or []] == [type(x) for x in b or []]
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return type(a) is type(b) and a == b


def test_values_are_typed_as_rcl_types_them(tmp_path: Path) -> None:
    body = ''.join(f'v{i}: {text}\n' for i, text in enumerate(TRICKY))
    path = _params(tmp_path, body, subject=False)
    ours = read_params_file(path)
    theirs = _rcl_parameters(path)
    wrong = [(TRICKY[i], ours.get(f'v{i}'), theirs.get(f'v{i}')) for i in range(len(TRICKY))
             if not _same(ours.get(f'v{i}'), [] if theirs.get(f'v{i}') is None else theirs.get(f'v{i}'))]
    assert not wrong, wrong


def test_rcl_scalar_examples() -> None:
    """A few values from C's strtol/strtod (ISO C 7.22.1.3-4) spelled out."""
    assert rcl_scalar('1.0e9') == 1e9 and isinstance(rcl_scalar('1.0e9'), float)
    assert rcl_scalar('010') == 8 and rcl_scalar('0x1F') == 31 and rcl_scalar('08') == 8.0
    assert rcl_scalar('~') == '~' and rcl_scalar('1_000') == '1_000' and rcl_scalar('1e999') == '1e999'


@pytest.mark.parametrize('value', ['[1, 2.5]', '[a, 1]', '["1", 2]', ''])
def test_values_rcl_refuses_are_refused_with_one_line(tmp_path: Path, value: str) -> None:
    path = _params(tmp_path, f'names_or_numbers: {value}\n', subject=False)
    assert _rcl_refuses(path)
    with pytest.raises(ConfigError, match=r'names_or_numbers: ') as info:
        read_params_file(path)
    assert '\n' not in str(info.value) and str(path) in str(info.value)


def test_gap_limit_written_1e9_is_refused_by_its_bound_as_a_node_reads_it(tmp_path: Path) -> None:
    """PyYAML read ``1.0e9`` as a string ('expected a number'); rcl, and so a node, as 1e9 (accepted). Both
    now read 1e9 and refuse it against the bound."""
    path = _params(tmp_path, 'gaps:\n  max_interpolate_s: 1.0e9\n')
    assert _rcl_parameters(path)['gaps.max_interpolate_s'] == 1e9
    with pytest.raises(ConfigError, match=r'^gaps\.max_interpolate_s: expected <= 1 s, got 1e\+09 s$'):
        load_config([path])


# -- bounds and the rate-dependent check --------------------------------------------------------------------
@pytest.mark.parametrize('body, match', [
    ('filter:\n  cutoff_hz: 80.0', r'^filter\.cutoff_hz: expected <= 50 Hz, got 80 Hz$'),
    ('filter:\n  lag_s: 1.0e6', r'^filter\.lag_s: expected <= 1 s, got 1e\+06 s$'),
    ('gaps:\n  max_interpolate_s: 5.0', r'^gaps\.max_interpolate_s: expected <= 1 s'),
    ('marker_rate_hz: 1.0e6', r'^marker_rate_hz: expected <= 10000 Hz'),
    ('marker_rate_hz: 60.0\nfilter:\n  cutoff_hz: 45.0',
     r'^filter\.cutoff_hz: 45 Hz is not below the Nyquist frequency \(30 Hz\) of marker_rate_hz 60 Hz$'),
    ('marker_rate_hz: 100.0\nfilter:\n  lag_s: 0.04', r'^filter\.lag_s: 0\.04 s is too short for the 10 Hz'),
])
def test_filter_and_gap_parameters_are_bounded(tmp_path: Path, body: str, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        load_config([_params(tmp_path, body)])


def _frames_into_estimator(cfg: config.Config, rate_hz: float, n: int = 12) -> None:
    est = ComEstimator(cfg)
    seg = np.zeros((7, 3))
    joints = np.zeros((10, 3))
    for i in range(n):
        est.add_positions(int(round(i * NS_PER_S / rate_hz)), seg, joints)


def test_detected_rate_is_checked_by_the_same_function(tmp_path: Path) -> None:
    """With the rate detected (marker_rate_hz 0) the COM stage refuses what resolve() refuses for a set rate,
    with the same reason (check_marker_rate); the message says the rate was detected."""
    cfg = load_config([_params(tmp_path, 'filter:\n  lag_s: 0.04')])   # valid until the rate is known
    with pytest.raises(ConfigError) as set_rate:
        check_marker_rate(100.0, cfg.cutoff_hz, cfg.lag_s)
    with pytest.raises(ConfigError) as detected:
        _frames_into_estimator(cfg, 100.0)
    assert str(detected.value).startswith('filter.lag_s: 0.04 s is too short for the 10 Hz cut-off at the marker '
                                          'rate detected from the frame stamps (100 Hz): 4 samples')
    assert str(set_rate.value).split(': 4 samples')[1] == str(detected.value).split(': 4 samples')[1]


def test_detected_rate_far_beyond_mocap_is_refused_not_designed(tmp_path: Path) -> None:
    """Stamps 1 us apart (a unit error): 1 MHz would mean a 280001-tap filter; refused, naming the rate."""
    cfg = load_config([_params(tmp_path, '')])
    with pytest.raises(ConfigError, match=r'^marker_rate_hz: the marker rate detected from the frame stamps '
                                          r'\(1e\+06 Hz\) is outside \(0, 10000\] Hz'):
        _frames_into_estimator(cfg, 1e6)


# -- hardening ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize('body, match', [
    ('anthropometry:\n  mass_fraction:\n    hat: abc', r"^anthropometry\.mass_fraction\.hat: expected a number, "
                                                       r"got 'abc'$"),
    ('anthropometry:\n  com_fraction:\n    thigh_l: [0.4, 0.5]', r'^anthropometry\.com_fraction\.thigh_l: '
                                                               r'expected a number'),
    ('subject_measurements:\n  leg_length_l: "0.9"', r"^subject_measurements\.leg_length_l: expected a number"),
    ('markers:\n  points:\n    hip_l: 5', r'^markers\.points\.hip_l: expected a string, got 5$'),
    ('anthropometry:\n  table: 7', r'^anthropometry\.table: expected a string, got 7$'),
    ('anthropometry:\n  tabel: de_leva_1996', r'^anthropometry\.tabel: unknown parameter$'),
    ('topics:\n  com: 5', r'^topics\.com: expected a ROS topic name'),
    ('topics:\n  steps: "/ballistic/my steps"', r'^topics\.steps: expected a ROS topic name'),
    ('topics:\n  stpes: /x', r'^topics\.stpes: unknown parameter$'),
    ('topics:\n  input_depth: -1', r'^topics\.input_depth: expected an integer >= 0'),
    ('topics:\n  load_left: [/a, /a]', r'^topics\.load_left: /a listed twice'),
])
def test_nested_and_typed_values_name_themselves(tmp_path: Path, body: str, match: str) -> None:
    with pytest.raises(ConfigError, match=match) as info:
        load_config([_params(tmp_path, body)])
    assert '\n' not in str(info.value)


def test_not_utf8_is_one_line_naming_the_file(tmp_path: Path) -> None:
    p = _params(tmp_path, '', name='latin1.yaml')
    p.write_bytes(p.read_bytes() + b'    subject_id: "J\xfcrgen"\n')   # Latin-1, line 5
    with pytest.raises(ConfigError, match=r'^params file .*latin1\.yaml: not UTF-8 text \(byte 0xfc on line 5\)$'):
        load_config([p])


def test_a_directory_or_missing_file_is_one_line(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match='is a directory'):
        read_params_file(tmp_path)
    with pytest.raises(ConfigError, match='not found'):
        read_params_file(tmp_path / 'nope.yaml')


@pytest.mark.parametrize('section', ['checker', '/**/com_estimator', 'marker_ingest', '/ballistic/**'])
def test_a_node_section_is_refused_naming_it(tmp_path: Path, section: str) -> None:
    p = _params(tmp_path, '')
    p.write_text(p.read_text() + f'{section}:\n  ros__parameters:\n    filter:\n      cutoff_hz: 6.0\n')
    with pytest.raises(ConfigError, match=rf"section '{section.replace('*', '[*]')}' refused: only '/[*][*]' is "
                                          r'read'):
        read_params_file(p)


def test_marker_set_is_a_name_or_a_yaml_path(tmp_path: Path) -> None:
    # relative to config/markers, '../../bags/demo' was bags/demo.yaml: a params file taken as a marker set
    with pytest.raises(ConfigError, match=r"^marker_set: expected a marker-set name \(.*sagittal14.*\) or the path "
                                          r"of a \.yaml/\.yml marker-set file, got '\.\./\.\./bags/demo'$"):
        load_config([_params(tmp_path, 'marker_set: ../../bags/demo')])
    with pytest.raises(ConfigError, match=r'^marker_set: file .*demo\.yaml sets body_mass_kg, .*; a marker-set '
                                          r'file sets only markers\.\* parameters$'):
        load_config([_params(tmp_path, f'marker_set: {REPO / "bags" / "demo.yaml"}')])
    own = tmp_path / 'mine.yaml'
    own.write_text((REPO / 'config' / 'markers' / 'sagittal14.yaml').read_text())
    assert load_config([_params(tmp_path, f'marker_set: {own}')]).markers.markers[0] == 'L_EAR'
    assert load_config([_params(tmp_path, 'marker_set: plug_in_gait')]).markers.name == 'plug_in_gait'


def test_packaged_files_still_read() -> None:
    for path in [config.config_dir() / 'ballistic.yaml', *sorted((config.config_dir() / 'markers').glob('*.yaml')),
                 *sorted((REPO / 'bags').glob('*.yaml'))]:
        assert read_params_file(path), path
    assert load_config([REPO / 'bags' / 'demo.yaml']).body_mass_kg == 70.0


# -- the offline tool: one line, no traceback, no OUT --------------------------------------------------------
BAD_FILES = {  # name -> (params body (None: made in bad_params_file), the reason ballistic-convert prints)
    'non_numeric_nested': ('anthropometry:\n  mass_fraction:\n    hat: abc',
                           "anthropometry.mass_fraction.hat: expected a number, got 'abc'"),
    'cutoff_80': ('filter:\n  cutoff_hz: 80.0', 'filter.cutoff_hz: expected <= 50 Hz, got 80 Hz'),
    'gap_1e9': ('gaps:\n  max_interpolate_s: 1.0e9', 'gaps.max_interpolate_s: expected <= 1 s, got 1e+09 s'),
    'marker_set_path': ('marker_set: ../../bags/demo', "marker_set: expected a marker-set name"),
    'node_section': (None, "section 'com_estimator' refused"),
    'not_utf8': (None, 'not UTF-8 text'),
}


def bad_params_file(tmp_path: Path, name: str) -> Path:
    """The params file of BAD_FILES[name] (shared with test_faults_nodes.py)."""
    body = BAD_FILES[name][0]
    if body is not None:
        return _params(tmp_path, body, name=f'{name}.yaml')
    p = _params(tmp_path, '', name=f'{name}.yaml')
    if name == 'node_section':
        p.write_text(p.read_text() + 'com_estimator:\n  ros__parameters:\n    filter:\n      cutoff_hz: 6.0\n')
    else:
        p.write_bytes(p.read_bytes() + b'    subject_id: "J\xfcrgen"\n')
    return p


@pytest.mark.parametrize('name', sorted(BAD_FILES))
def test_convert_refuses_bad_params_with_one_line(tmp_path: Path, name: str, ros_env: dict[str, str],
                                                  find_executable: Callable[[str], Path]) -> None:
    if not DEMO.is_dir():
        pytest.skip('bags/demo missing (make demo-bag)')
    params = bad_params_file(tmp_path, name)
    out = tmp_path / 'out'
    run = subprocess.run([str(find_executable('ballistic-convert')), str(DEMO), '-o', str(out), '--params',
                          str(params)], capture_output=True, text=True, env=ros_env, timeout=300)
    assert run.returncode != 0, run.stdout
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and 'Traceback' not in run.stderr, run.stderr
    assert lines[0].startswith('ballistic-convert: ') and BAD_FILES[name][1] in lines[0], lines
    assert not out.exists()
