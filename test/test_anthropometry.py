"""Anthropometric presets: sources add up, the HAT COM derivation."""
from __future__ import annotations

import pytest

from ballistic_ros.core.anthropometry import (DE_LEVA_HAT_COM_FRACTION, de_leva_1996, hat_com_fraction_de_leva,
                                              study_table1)


@pytest.mark.parametrize("sex", ["male", "female"])
def test_de_leva_fractions_sum_to_one(sex: str) -> None:
    assert sum(de_leva_1996(sex).mass_fraction.values()) == pytest.approx(1.0, abs=2e-4)


def test_de_leva_male_values() -> None:
    t = de_leva_1996("male")
    assert t.mass_fraction["thigh_l"] == pytest.approx(0.1416)
    assert t.com_fraction["shank_r"] == pytest.approx(0.4459)
    # HAT = head 6.94 + trunk 43.46 + 2 x (2.71 + 1.62 + 0.61) %
    assert t.mass_fraction["hat"] == pytest.approx(0.6028)


def test_hat_com_derivation_is_near_the_default() -> None:
    frac = hat_com_fraction_de_leva("male")
    assert 0.58 < frac < 0.64
    assert abs(frac - DE_LEVA_HAT_COM_FRACTION) < 0.02


def test_study_table_reproduces_table1() -> None:
    t = study_table1()
    assert sum(t.masses(62.0)) == pytest.approx(62.0)
    assert t.masses(62.0)[0] == pytest.approx(38.2)
    assert t.com_fraction["hat"] == pytest.approx(0.35 / 0.61)
