"""omega_mode (issue: the study's omega per subject): offline over the whole trial, live a running mean."""
from __future__ import annotations

import csv
import shutil
from pathlib import Path

import numpy as np
import pytest

from ballistic_ros import convert

REPO = Path(__file__).resolve().parents[1]


def _steps(out: Path) -> list[dict[str, str]]:
    with open(out / "steps.csv", newline="") as f:
        return list(csv.DictReader(f))


def test_subject_mode_offline_uses_the_trial_mean_and_changes_only_the_omega_term(tmp_path: Path) -> None:
    bag = tmp_path / "demo"
    shutil.copytree(REPO / "bags" / "demo", bag)
    base = (REPO / "bags" / "demo.yaml").read_text()
    (tmp_path / "demo.yaml").write_text(base)
    subject = tmp_path / "subject.yaml"
    subject.write_text(base.rstrip() + "\n    omega_mode: subject\n")
    assert convert.main([str(bag), "-o", str(tmp_path / "step"), "--quiet"]) == 0
    assert convert.main([str(bag), "-o", str(tmp_path / "subj"), "--params", str(subject), "--quiet"]) == 0
    per_step, per_subject = _steps(tmp_path / "step"), _steps(tmp_path / "subj")
    assert len(per_step) == len(per_subject) >= 10
    omegas = np.array([float(r["omega"]) for r in per_step])
    assert omegas.std() > 1e-4                            # the steps' own omegas differ
    omega_s = float(np.mean(omegas))
    for a, b in zip(per_step, per_subject):
        assert (a["toe_off_time"], a["com_x"], a["com_xdot"]) == (b["toe_off_time"], b["com_x"], b["com_xdot"])
        assert float(b["omega"]) == pytest.approx(omega_s, rel=1e-8)
        x, w = float(a["com_x"]), float(a["omega"])
        assert float(b["energy"]) - float(a["energy"]) == pytest.approx(-0.5 * (omega_s ** 2 - w ** 2) * x ** 2,
                                                                         abs=2e-8)
