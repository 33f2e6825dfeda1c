"""energy_sd on synthetic walks with known marker noise (contract v2, issue: an uncertainty on every verdict).

Independent truths: a Monte-Carlo over noise realisations (the spread the noise really causes), the walks'
exact energies (core/synthetic.py), and the known noise SD of the data the estimator sees.
"""
from __future__ import annotations

import numpy as np
import pytest

from ballistic_ros.core.config import load_config
from ballistic_ros.core.filtering import LowpassDesign, filter_batch
from ballistic_ros.core.noise import NoiseEstimator
from ballistic_ros.core.pipeline import run_pipeline
from ballistic_ros.core.synthetic import generate_gait

REALISATIONS = 200


def test_noise_estimator_recovers_a_known_sd_under_motion() -> None:
    """A walking-like smooth horizontal path (1.2 m/s, 1 Hz sway of 3 cm) plus white noise of known SD."""
    rng = np.random.default_rng(3)
    t = np.arange(0, 20, 0.01)
    for sd in (0.0002, 0.0005, 0.001):
        est = NoiseEstimator(1)
        path = np.stack([1.2 * t, 0.03 * np.sin(2 * np.pi * t)], axis=1) + rng.normal(0, sd, (len(t), 2))
        for row in path:
            est.push(row)
        assert est.sd[0] == pytest.approx(sd, rel=0.06)


def test_filtered_noise_sd_is_the_white_noise_gain() -> None:
    """The SD after the FIR pair that the COM estimator reports, against white noise actually filtered."""
    design = LowpassDesign(100.0, 10.0, 0.14)
    rng = np.random.default_rng(4)
    noise = rng.normal(0, 1e-3, (200_000, 1))
    pos, vel = filter_batch(noise, design)
    k = design.lag_samples
    pos, vel = pos[2 * k:-2 * k, 0], vel[2 * k:-2 * k, 0]
    assert np.std(pos) == pytest.approx(1e-3 * np.sqrt(np.sum(design.taps_pos ** 2)), rel=0.02)
    assert np.std(vel) == pytest.approx(1e-3 * np.sqrt(np.sum(design.taps_vel ** 2)), rel=0.02)
    assert abs(np.corrcoef(pos, vel)[0, 1]) < 0.02   # position and velocity noise uncorrelated


def test_energy_sd_of_marker_noise_matches_monte_carlo() -> None:
    """Over 200 realisations of 1 mm marker noise, the SD of each step's energy against the noise part of
    energy_sd the pipeline reports from the data (its mean over the realisations): within 20 %."""
    gait = generate_gait(seed=5, n_steps=5)
    cfg = load_config(overrides=gait.params)
    rng = np.random.default_rng(11)
    energies, reported = [], []
    for _ in range(REALISATIONS):
        noisy = gait.markers + rng.normal(0.0, 0.001, gait.markers.shape)
        steps = run_pipeline(cfg, gait.marker_stamps_ns, noisy, gait.load_items).steps
        assert len(steps) == len(gait.steps)
        energies.append([s.energy for s in steps])
        reported.append([s.energy_sd_noise for s in steps])
    mc = np.std(np.array(energies), axis=0, ddof=1)
    ours = np.mean(np.array(reported), axis=0)
    assert np.all(np.abs(ours / mc - 1) <= 0.2), (ours, mc)


def test_true_energy_lies_within_two_sd_and_clear_steps_are_not_uncertain() -> None:
    rng = np.random.default_rng(12)
    inside = total = 0
    for seed in range(6):
        gait = generate_gait(seed=seed, n_steps=12)
        cfg = load_config(overrides=gait.params)
        truth = {round(t.toe_off_ns / 1e7): t for t in gait.steps}
        for sd in (0.0005, 0.001):
            noisy = gait.markers + rng.normal(0.0, sd, gait.markers.shape)
            for s in run_pipeline(cfg, gait.marker_stamps_ns, noisy, gait.load_items).steps:
                true = truth[round(s.toe_off_ns / 1e7)].energy
                total += 1
                inside += abs(s.energy - true) <= 2 * s.energy_sd
                assert np.isfinite(s.energy_sd) and 0 <= s.p_holds <= 1
                if abs(true) >= 3 * s.energy_sd:
                    assert s.verdict != "uncertain", (s, true)
                    assert s.verdict == ("holds" if true > 0 else "fails"), (s, true)
    assert total >= 100 and inside / total >= 0.9, (inside, total)
