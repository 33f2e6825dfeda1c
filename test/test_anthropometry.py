"""Anthropometric presets against the published tables, and the HAT COM derivation.

The reference numbers below are typed in from the sources, not computed by the package:
de Leva P. (1996) J Biomech 29(9):1223-1230, Table 4 (adjusted Zatsiorsky-Seluyanov
parameters), and the study's Table 1 (../shared/spec/paper.md).
"""
from __future__ import annotations

import pytest

from ballistic_ros.core.anthropometry import (TABLES, VICON_PIG_FIT_HAT_COM_FRACTION, de_leva_1996, de_leva_rows,
                                              hat_com_fraction_de_leva, make_table, study_table1)
from ballistic_ros.core.config import load_config
from ballistic_ros.core.errors import ConfigError

# de Leva (1996) Table 4: segment -> (origin, end, length mm, mass %, COM % from origin), (female, male).
PUBLISHED = {
    "head": (("VERT", "CERV"), (243.7, 242.9), (6.68, 6.94), (48.41, 50.02)),
    "trunk_cerv": (("CERV", "MIDH"), (614.8, 603.3), (42.57, 43.46), (49.64, 51.38)),
    "trunk": (("MIDS", "MIDH"), (497.9, 515.5), (42.57, 43.46), (37.82, 43.10)),
    "upper_arm": (("SJC", "EJC"), (275.1, 281.7), (2.55, 2.71), (57.54, 57.72)),
    "forearm": (("EJC", "WJC"), (264.3, 268.9), (1.38, 1.62), (45.59, 45.74)),
    "hand": (("WJC", "MET3"), (78.0, 86.2), (0.56, 0.61), (74.74, 79.00)),
    "thigh": (("HJC", "KJC"), (368.5, 422.2), (14.78, 14.16), (36.12, 40.95)),
    "shank": (("KJC", "LMAL"), (432.3, 434.0), (4.81, 4.33), (44.16, 44.59)),
    "foot": (("HEEL", "TTIP"), (228.3, 258.1), (1.29, 1.37), (40.14, 44.15)),
}
SEXES = ("female", "male")


@pytest.mark.parametrize("sex", SEXES)
def test_rows_are_the_published_table_4(sex: str) -> None:
    col = SEXES.index(sex)
    rows = de_leva_rows(sex)
    assert set(rows) == set(PUBLISHED)
    for seg, (ends, length, mass, com) in PUBLISHED.items():
        row = rows[seg]
        assert (row.origin, row.end) == ends, seg
        assert (row.length_mm, row.mass_pct, row.com_pct) == (length[col], mass[col], com[col]), seg


@pytest.mark.parametrize("sex", SEXES)
def test_the_two_trunk_rows_place_the_trunk_com_at_one_height(sex: str) -> None:
    """The rows are one consistent set: the CERV-MIDH and MIDS-MIDH rows put the trunk COM at the same
    height above mid-hip (male 293.3 mm, female 309.6 mm, by hand from the table)."""
    rows = de_leva_rows(sex)
    from_cerv = rows["trunk_cerv"].length_mm * (1 - rows["trunk_cerv"].com_pct / 100)
    from_mids = rows["trunk"].length_mm * (1 - rows["trunk"].com_pct / 100)
    assert from_cerv == pytest.approx(from_mids, abs=0.5)
    assert from_mids == pytest.approx({"male": 293.3, "female": 309.6}[sex], abs=0.1)


# HAT (head + trunk + both hanging arms) COM, worked by hand from the rows above (heights above MIDH, mm):
# male: trunk 293.3 (43.46 %), head 603.3 + 242.9 x 0.4998 = 724.7 (6.94), upper arms 515.5 - 162.6 = 352.9
# (5.42), forearms 515.5 - 281.7 - 123.0 = 110.8 (3.24), hands 515.5 - 550.6 - 68.1 = -103.2 (1.22): sum of
# moments 19922 / 60.28 % = 330.5 mm = 0.641 of MIDH -> MIDS (515.5 mm). Female likewise: 344.0 / 497.9 = 0.691.
# With the arms hung from CERV height instead and CERV as the reference: 0.572 (male), 0.589 (female).
@pytest.mark.parametrize("sex, mid_shoulder, cervicale", [("male", 0.641, 0.572), ("female", 0.691, 0.589)])
def test_hat_com_fraction_by_hand(sex: str, mid_shoulder: float, cervicale: float) -> None:
    assert hat_com_fraction_de_leva(sex, "mid_shoulder") == pytest.approx(mid_shoulder, abs=0.001)
    assert hat_com_fraction_de_leva(sex, "cervicale") == pytest.approx(cervicale, abs=0.001)


@pytest.mark.parametrize("sex", SEXES)
def test_de_leva_table_uses_the_derived_hat_and_the_published_limbs(sex: str) -> None:
    col = SEXES.index(sex)
    t = de_leva_1996(sex)
    assert t.com_fraction["hat"] == pytest.approx({"male": 0.641, "female": 0.691}[sex], abs=0.001)
    hat_pct = (PUBLISHED["head"][2][col] + PUBLISHED["trunk"][2][col]
               + 2 * sum(PUBLISHED[s][2][col] for s in ("upper_arm", "forearm", "hand")))
    assert t.mass_fraction["hat"] == pytest.approx(hat_pct / 100)
    for seg in ("thigh", "shank", "foot"):
        for side in ("l", "r"):
            assert t.mass_fraction[f"{seg}_{side}"] == pytest.approx(PUBLISHED[seg][2][col] / 100)
            assert t.com_fraction[f"{seg}_{side}"] == pytest.approx(PUBLISHED[seg][3][col] / 100)
    # de Leva's percentages add up to 100 (male) and 99.99 (female: rounding in the table).
    assert sum(t.mass_fraction.values()) == pytest.approx(1.0, abs=2e-4)


def test_sex_parameter_selects_the_column() -> None:
    male = load_config(overrides={"body_mass_kg": 70.0, "height_m": 1.75})
    female = load_config(overrides={"body_mass_kg": 60.0, "height_m": 1.65, "anthropometry.sex": "female"})
    assert male.table.mass_fraction["thigh_l"] == pytest.approx(0.1416)
    assert female.table.mass_fraction["thigh_l"] == pytest.approx(0.1478)
    assert female.table.com_fraction["hat"] == pytest.approx(0.691, abs=0.001)
    with pytest.raises(ConfigError, match="anthropometry.sex"):
        load_config(overrides={"body_mass_kg": 60.0, "height_m": 1.65, "anthropometry.sex": "f"})


def test_the_empirical_fit_is_a_named_option_not_de_leva() -> None:
    fit = make_table("vicon_pig_fit", "male")
    assert fit.com_fraction["hat"] == VICON_PIG_FIT_HAT_COM_FRACTION == 0.60
    assert "de_leva" not in fit.name and "empirical" in fit.source
    assert fit.mass_fraction == de_leva_1996("male").mass_fraction
    assert set(TABLES) == {"de_leva_1996", "vicon_pig_fit", "study_table1"}
    with pytest.raises(ConfigError, match="anthropometry.table"):
        make_table("de_leva")


def test_study_table_reproduces_table1() -> None:
    t = study_table1()
    assert sum(t.masses(62.0)) == pytest.approx(62.0)
    assert t.masses(62.0)[0] == pytest.approx(38.2)
    assert t.com_fraction["hat"] == pytest.approx(0.35 / 0.61)
