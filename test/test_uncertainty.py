"""Step uncertainty: the first-order propagation against finite differences and Monte Carlo of the pendulum
formulas themselves, p_holds against scipy's normal CDF, the verdict rule, flags."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from ballistic_ros.core import pendulum, uncertainty
from ballistic_ros.core.uncertainty import Perturbation, probability_holds, propagate, verdict


@pytest.mark.parametrize("x, xdot, omega", [(-0.12, 0.45, 3.3), (-0.08, 0.2, 3.5), (0.02, 0.6, 3.2)])
def test_propagation_matches_finite_differences(x: float, xdot: float, omega: float) -> None:
    pert = [Perturbation("a", 1e-3, 0.0, 0.0), Perturbation("b", 0.0, 2e-3, 0.0), Perturbation("c", 0.0, 0.0, 5e-3),
            Perturbation("d", 5e-4, -1e-3, 2e-3)]
    unc = propagate(x, xdot, omega, pert)
    e0 = float(pendulum.orbital_energy(x, xdot, omega))
    m0 = float(pendulum.capture_margin(x, xdot, omega))
    e_var = m_var = 0.0
    for p in pert:
        h = 1e-4  # central difference of the exact formulas along the perturbation
        ep = float(pendulum.orbital_energy(x + h * p.dx, xdot + h * p.dxdot, omega + h * p.domega))
        em = float(pendulum.orbital_energy(x - h * p.dx, xdot - h * p.dxdot, omega - h * p.domega))
        mp = float(pendulum.capture_margin(x + h * p.dx, xdot + h * p.dxdot, omega + h * p.domega))
        mm = float(pendulum.capture_margin(x - h * p.dx, xdot - h * p.dxdot, omega - h * p.domega))
        e_var += ((ep - em) / (2 * h)) ** 2
        m_var += ((mp - mm) / (2 * h)) ** 2
    assert unc.energy_sd == pytest.approx(math.sqrt(e_var), rel=1e-6)
    assert unc.margin_sd == pytest.approx(math.sqrt(m_var), rel=1e-6)
    assert sum(v ** 2 for v in unc.energy_sd_by_source.values()) == pytest.approx(unc.energy_sd ** 2)
    assert math.isfinite(e0) and math.isfinite(m0)


def test_propagation_matches_monte_carlo() -> None:
    """Independent normal errors of 2 mm and 0.02 m/s: the SD of the exact energy over 200k draws."""
    rng = np.random.default_rng(7)
    x, xdot, omega = -0.11, 0.42, 3.36
    dx, dv = rng.normal(0, 0.002, 200_000), rng.normal(0, 0.02, 200_000)
    mc = float(np.std(pendulum.orbital_energy(x + dx, xdot + dv, omega)))
    unc = propagate(x, xdot, omega, [Perturbation("x", 0.002, 0, 0), Perturbation("v", 0, 0.02, 0)])
    assert unc.energy_sd == pytest.approx(mc, rel=0.02)


@pytest.mark.parametrize("margin, sd", [(0.01, 0.01), (-0.004, 0.002), (0.0, 0.5), (0.03, 0.01)])
def test_p_holds_is_the_normal_probability(margin: float, sd: float) -> None:
    assert probability_holds(margin, sd) == pytest.approx(float(stats.norm.cdf(margin / sd)), abs=1e-12)


def test_verdict_rule() -> None:
    assert verdict(0.99) == "holds" and verdict(uncertainty.P_UNCERTAIN_HIGH) == "holds"
    assert verdict(0.01) == "fails" and verdict(uncertainty.P_UNCERTAIN_LOW) == "fails"
    assert verdict(0.5) == verdict(0.03) == verdict(0.97) == verdict(float("nan")) == "uncertain"
    assert probability_holds(0.01, 0.0) == 1.0 and probability_holds(-0.01, 0.0) == 0.0
    # |E| >= 3 sigma near the boundary (where E is proportional to the margin) is never uncertain
    x, omega = -0.1, 3.36
    for sign in (1, -1):
        xdot = omega * 0.1 * (1 + sign * 0.06)
        pert = [Perturbation("v", 0.0, 0.006, 0.0)]
        unc = propagate(x, xdot, omega, pert)
        e = float(pendulum.orbital_energy(x, xdot, omega))
        assert abs(e) >= 3 * unc.energy_sd
        p = probability_holds(float(pendulum.capture_margin(x, xdot, omega)), unc.margin_sd)
        assert verdict(p) == ("holds" if sign > 0 else "fails")


def test_timing_sds_are_ordered_by_source() -> None:
    sd = uncertainty.TIMING_SD_S
    assert sd["reference"] < sd["load"] < sd["kinematic"]
