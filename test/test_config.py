"""Configuration: defaults overlay, params files, marker-set validation, clear errors."""
from __future__ import annotations

from pathlib import Path

import pytest

from ballistic_ros.core.config import load_config, read_params_file
from ballistic_ros.core.errors import ConfigError

SUBJECT = {"body_mass_kg": 62.0, "height_m": 1.75}


def _params(tmp_path: Path, body: str, name: str = "p.yaml") -> Path:
    p = tmp_path / name
    p.write_text("/**:\n  ros__parameters:\n" + "".join(f"    {line}\n" for line in body.splitlines()))
    return p


def test_mass_and_height_alone_are_a_complete_configuration(tmp_path: Path) -> None:
    cfg = load_config([_params(tmp_path, "body_mass_kg: 62.0\nheight_m: 1.75")])
    assert cfg.markers.name == "sagittal14"
    assert cfg.markers.markers[:3] == ("L_EAR", "L_SHO", "L_GTR")
    assert cfg.table.name == "de_leva_1996_male"
    assert cfg.cutoff_hz == 10.0
    assert cfg.events.on_fraction == 0.05
    assert cfg.progression_axis is None
    assert cfg.body_weight_n == pytest.approx(62.0 * 9.80665)


def test_missing_body_mass_is_refused_with_the_parameter_name() -> None:
    with pytest.raises(ConfigError, match="body_mass_kg"):
        load_config()


def test_files_and_overrides_overlay_and_node_sections_are_refused(tmp_path: Path) -> None:
    p = tmp_path / "n.yaml"
    p.write_text("/**:\n  ros__parameters:\n    body_mass_kg: 70.0\n    height_m: 1.8\n    filter:\n"
                 "      cutoff_hz: 6.0\n")
    cfg = load_config([p], overrides={"progression_axis": "-y"})
    assert cfg.cutoff_hz == 6.0 and cfg.body_mass_kg == 70.0 and cfg.progression_axis == "-y"
    # a node section would configure one node live but every stage offline: refused (test_faults_config.py)
    p.write_text(p.read_text() + "checker:\n  ros__parameters:\n    filter:\n      cutoff_hz: 6.0\n")
    with pytest.raises(ConfigError, match="section 'checker' refused"):
        load_config([p])


@pytest.mark.parametrize("body, match", [
    ("filter:\n  cutoff_hz: -1.0", "filter.cutoff_hz"),
    ("progression_axis: z", "progression_axis"),
    ("events:\n  on_fraction: 0.02\n  off_fraction: 0.04", "events.off_fraction"),
    ("events:\n  source: magic", "events.source"),
    ("marker_set: nonexistent", "marker_set"),
    ("filtr:\n  cutoff_hz: 6.0", "filtr.cutoff_hz: unknown parameter"),
    ("anthropometry:\n  table: winter", "anthropometry.table"),
    ("markers:\n  points:\n    mid_hip: mean(L_GTR, R_XYZ)", "R_XYZ"),
    ("topics:\n  joints: /my/joints", "topics.joints: no longer a parameter; .*topics.segment_frame"),
])
def test_bad_parameters_name_themselves(tmp_path: Path, body: str, match: str) -> None:
    p = _params(tmp_path, "body_mass_kg: 62.0\nheight_m: 1.75\n" + body)
    with pytest.raises(ConfigError, match=match):
        load_config([p])


def test_not_yaml_is_a_one_line_error(tmp_path: Path) -> None:
    p = tmp_path / "bad.yaml"
    p.write_text("/**:\n  ros__parameters: [\n")
    with pytest.raises(ConfigError, match="not valid YAML") as info:
        read_params_file(p)
    assert "\n" not in str(info.value)


def test_custom_marker_set_with_unknown_marker_in_segment(tmp_path: Path) -> None:
    body = ("markers:\n  names: [A, B]\n  segments:\n    hat: [A, C]\n")
    with pytest.raises(ConfigError, match="hat"):
        load_config([_params(tmp_path, "body_mass_kg: 62.0\nheight_m: 1.75\n" + body)])


def test_circular_point_definition_is_refused(tmp_path: Path) -> None:
    body = "markers:\n  points:\n    mid_hip: mean(mid_shoulder, L_GTR)\n    mid_shoulder: mean(mid_hip, L_SHO)\n"
    with pytest.raises(ConfigError, match="circular"):
        load_config([_params(tmp_path, "body_mass_kg: 62.0\nheight_m: 1.75\n" + body)])


def test_study_table_preset_and_override() -> None:
    cfg = load_config(overrides={**SUBJECT, "anthropometry.table": "study_table1"})
    assert cfg.table.mass_fraction["hat"] == pytest.approx(38.2 / 62)
    assert sum(cfg.table.masses(62.0)) == pytest.approx(62.0)
    with pytest.raises(ConfigError, match="sum to"):
        load_config(overrides={**SUBJECT, "anthropometry.mass_fraction.hat": 0.9})
