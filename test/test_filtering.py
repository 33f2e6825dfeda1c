"""Tests of core/filtering.py: FIR design, zero-phase batch filtering, fixed-lag streaming, gaps."""
from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from ballistic_ros.core.errors import ConfigError, InputError
from ballistic_ros.core.filtering import (
    FixedLagFilter, GapFiller, LowpassDesign, batch_fill_gaps, design_lowpass, filter_batch,
    velocity_taps)


# ----------------------------------------------------------------------------- design
def test_design_unit_dc_gain_and_symmetric() -> None:
    taps = design_lowpass(100.0, 10.0, 0.15)
    assert len(taps) == 31
    assert taps.sum() == pytest.approx(1.0, abs=1e-15)
    np.testing.assert_array_equal(taps, taps[::-1])


def test_design_attenuates_20_hz_below_minus_20_db() -> None:
    taps = design_lowpass(100.0, 10.0, 0.15)
    _, response = signal.freqz(taps, worN=[20.0], fs=100.0)
    assert 20 * np.log10(abs(response[0])) < -20.0
    _, passband = signal.freqz(taps, worN=[2.0], fs=100.0)
    assert abs(abs(passband[0]) - 1.0) < 0.01


def test_taps_adapt_to_sample_rate() -> None:
    assert len(design_lowpass(1000.0, 10.0, 0.15)) == 2 * 150 + 1
    assert len(design_lowpass(250.0, 10.0, 0.15)) == 2 * 38 + 1  # round(37.5) -> 38 (half-even)
    d = LowpassDesign(1000.0, 10.0, 0.15)
    assert d.half_length == 150 and d.lag_samples == 151
    assert d.output_lag_s == pytest.approx(0.151)
    assert len(d.taps_pos) == len(d.taps_vel) == 303
    assert d.taps_pos[0] == 0.0 and d.taps_pos[-1] == 0.0


@pytest.mark.parametrize("fs, cutoff, lag", [
    (100.0, 50.0, 0.15),   # at Nyquist
    (100.0, 60.0, 0.15),   # above Nyquist
    (100.0, 0.0, 0.15),
    (100.0, -1.0, 0.15),
    (100.0, 10.0, 0.0),
    (100.0, 10.0, 0.02),   # 2 samples: shorter than half a period of 10 Hz
    (0.0, 10.0, 0.15),
    (100.0, float("nan"), 0.15),
])
def test_design_rejects_bad_parameters(fs: float, cutoff: float, lag: float) -> None:
    with pytest.raises(ConfigError) as info:
        design_lowpass(fs, cutoff, lag)
    assert "\n" not in str(info.value)


def test_velocity_taps_are_derivative_of_filtered_signal() -> None:
    taps = design_lowpass(100.0, 10.0, 0.15)
    vel = velocity_taps(taps, 100.0)
    assert len(vel) == len(taps) + 2
    np.testing.assert_allclose(vel, -vel[::-1], atol=1e-15)  # antisymmetric
    assert abs(vel.sum()) < 1e-12                           # no response to a constant
    # A ramp of 0.7 m/s comes out with exactly its slope, and its position unchanged.
    t = np.arange(200) / 100.0
    x = (0.7 * t + 0.2)[:, None]
    pos, v = filter_batch(x, LowpassDesign(100.0, 10.0, 0.15))
    interior = np.isfinite(pos[:, 0])
    assert interior.sum() == 200 - 2 * 16
    np.testing.assert_allclose(v[interior, 0], 0.7, rtol=1e-12)
    np.testing.assert_allclose(pos[interior, 0], x[interior, 0], rtol=1e-12)


# ----------------------------------------------------------------------------- batch
def test_sine_keeps_amplitude_phase_and_velocity() -> None:
    fs, f = 100.0, 2.0
    t = np.arange(600) / fs
    omega = 2 * np.pi * f
    x = np.stack([np.cos(omega * t), 0.3 * np.cos(omega * t)], axis=1)
    design = LowpassDesign(fs, 10.0, 0.15)
    pos, vel = filter_batch(x, design)
    inner = slice(design.lag_samples, len(t) - design.lag_samples)
    assert np.all(np.isfinite(pos[inner])) and np.all(np.isnan(pos[:design.lag_samples]))
    amplitude = np.max(np.abs(pos[inner, 0]))
    assert abs(amplitude - 1.0) < 0.01
    # Zero phase: each period's peak sits on the same sample as the input's (cos peaks every 50).
    for start in range(50, 550, 50):
        window = slice(start - 20, start + 20)
        assert np.argmax(pos[window, 0]) == np.argmax(x[window, 0]) == 20
    np.testing.assert_allclose(pos[inner, 0], amplitude * x[inner, 0], atol=1e-9)
    analytic = -omega * np.sin(omega * t)
    err = np.max(np.abs(vel[inner, 0] - analytic[inner])) / omega
    assert err < 0.02
    np.testing.assert_allclose(vel[inner, 1], 0.3 * vel[inner, 0], rtol=1e-9, atol=1e-12)


def test_nan_spreads_over_the_window_only() -> None:
    design = LowpassDesign(100.0, 10.0, 0.15)
    half = design.lag_samples
    x = np.ones((100, 2))
    x[50, 1] = np.nan  # one channel of one row: the whole row is invalid
    pos, vel = filter_batch(x, design)
    bad = np.where(np.isnan(pos[:, 0]))[0]
    expected = np.r_[np.arange(half), np.arange(50 - half, 50 + half + 1), np.arange(100 - half, 100)]
    np.testing.assert_array_equal(bad, expected)
    np.testing.assert_array_equal(np.isnan(pos), np.isnan(vel))
    assert np.all(np.isnan(pos[bad])) and np.all(np.isfinite(pos[np.setdiff1d(np.arange(100), bad)]))


def test_explicit_taps_form_equals_design_form() -> None:
    design = LowpassDesign(100.0, 10.0, 0.15)
    x = np.random.default_rng(1).normal(size=(80, 3))
    raw = design_lowpass(100.0, 10.0, 0.15)
    a = filter_batch(x, design)
    b = filter_batch(x, raw, velocity_taps(raw, 100.0))
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    with pytest.raises(ConfigError):
        filter_batch(x, raw)
    with pytest.raises(InputError):
        filter_batch(x[:, 0], design)


def test_short_input_is_all_nan() -> None:
    design = LowpassDesign(100.0, 10.0, 0.15)
    pos, vel = filter_batch(np.ones((20, 1)), design)
    assert pos.shape == (20, 1) and np.all(np.isnan(pos)) and np.all(np.isnan(vel))


# ----------------------------------------------------------------------------- streaming
def _with_gaps(rng: np.random.Generator, n: int, channels: int) -> np.ndarray:
    x = np.cumsum(rng.normal(size=(n, channels)), axis=0)
    for start in rng.integers(0, n - 10, size=6):
        x[start:start + rng.integers(1, 8), rng.integers(0, channels)] = np.nan
    x[rng.integers(0, n), 0] = np.inf
    return x


def _stream(filt: FixedLagFilter, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    outputs: list[tuple[np.ndarray, np.ndarray]] = []
    nones = 0
    for row in x:
        out = filt.push(row)
        if out is None:
            nones += 1
            assert not outputs  # None only while warming up
        else:
            outputs.append(out)
    assert nones == min(len(x), filt.lag_samples)
    outputs.extend(filt.flush())
    assert len(outputs) == len(x)
    return np.array([o[0] for o in outputs]), np.array([o[1] for o in outputs])


@pytest.mark.parametrize("fs", [100.0, 250.0])
def test_streaming_equals_batch_with_gaps(fs: float) -> None:
    rng = np.random.default_rng(int(fs))
    design = LowpassDesign(fs, 10.0, 0.15)
    x = _with_gaps(rng, 700, 3)
    pos_b, vel_b = filter_batch(x, design)
    filt = FixedLagFilter(design, 3)
    pos_s, vel_s = _stream(filt, x)
    np.testing.assert_array_equal(np.isnan(pos_s), np.isnan(pos_b))
    np.testing.assert_array_equal(np.isnan(vel_s), np.isnan(vel_b))
    assert np.isfinite(pos_b).sum() > 300  # the comparison covers real values
    np.testing.assert_allclose(pos_s, pos_b, rtol=0, atol=1e-12 * np.nanmax(np.abs(pos_b)))
    np.testing.assert_allclose(vel_s, vel_b, rtol=0, atol=1e-12 * np.nanmax(np.abs(vel_b)))
    # flush() reset the filter: the same stream again gives the same result.
    pos_again, _ = _stream(filt, x)
    np.testing.assert_array_equal(pos_again, pos_s)


def test_streaming_from_taps_and_bad_width() -> None:
    raw = design_lowpass(100.0, 10.0, 0.05)
    filt = FixedLagFilter.from_taps(raw, velocity_taps(raw, 100.0), 2)
    assert filt.lag_samples == 6
    with pytest.raises(InputError):
        filt.push(np.zeros(3))
    with pytest.raises(ConfigError):
        FixedLagFilter(LowpassDesign(100.0, 10.0, 0.05), 0)


# ----------------------------------------------------------------------------- gaps
def _fill_stream(filler: GapFiller, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    out: list[tuple[np.ndarray, bool]] = []
    for row in x:
        out.extend(filler.push(row))
    out.extend(filler.flush())
    assert len(out) == len(x)
    return np.array([r for r, _ in out]), np.array([f for _, f in out])


def test_short_gap_is_interpolated_and_flagged() -> None:
    x = np.arange(10.0)[:, None] * np.array([[1.0, -2.0]])
    x[3:6, 0] = np.nan
    filler = GapFiller(3, 2)
    released = [filler.push(row) for row in x[:6]]
    assert released[3:6] == [[], [], []] and filler.pending == 3
    filled, flags = _fill_stream(GapFiller(3, 2), x)
    np.testing.assert_allclose(filled[:, 0], np.arange(10.0))
    np.testing.assert_allclose(filled[:, 1], -2 * np.arange(10.0))
    np.testing.assert_array_equal(flags, [False] * 3 + [True] * 3 + [False] * 4)


def test_long_gap_is_nan_never_forward_filled() -> None:
    x = np.arange(12.0)[:, None]
    x[3:8] = np.nan
    filler = GapFiller(3, 1)
    out = [filler.push(row) for row in x]
    assert [len(o) for o in out[3:8]] == [0, 0, 0, 4, 1]  # released as soon as the limit is passed
    filled, flags = _fill_stream(GapFiller(3, 1), x)
    assert np.all(np.isnan(filled[3:8])) and not flags.any()
    np.testing.assert_array_equal(filled[8:, 0], x[8:, 0])


def test_start_and_end_gaps_are_nan() -> None:
    x = np.arange(8.0)[:, None]
    x[:2] = np.nan
    x[-2:] = np.nan
    filler = GapFiller(5, 1)
    assert len(filler.push(x[0])) == 1  # no left neighbour: released at once
    filled, flags = _fill_stream(GapFiller(5, 1), x)
    assert np.all(np.isnan(filled[:2])) and np.all(np.isnan(filled[-2:])) and not flags.any()


def test_gap_filler_streaming_equals_batch() -> None:
    rng = np.random.default_rng(7)
    x = rng.normal(size=(2000, 3))
    x[rng.random(2000) < 0.15, rng.integers(0, 3)] = np.nan
    x[:3] = np.nan
    for limit in (0, 1, 3, 6):
        filled_s, flags_s = _fill_stream(GapFiller(limit, 3), x)
        filled_b, flags_b = batch_fill_gaps(x, limit)
        np.testing.assert_array_equal(flags_s, flags_b)
        np.testing.assert_array_equal(filled_s, filled_b)  # bit-identical, NaN included
        assert (flags_b.sum() > 0) == (limit > 0)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_push_many_in_any_chunks_equals_push_row_by_row(seed: int) -> None:
    """push_many takes two ways to the NaN outputs (chunks with and without bad rows); in chunks of any size,
    empty ones and ones straddling the warm-up included, it gives push's outputs to the bit."""
    rng = np.random.default_rng(seed)
    design = LowpassDesign(100.0, 10.0, 0.15)
    x = _with_gaps(rng, 400, 3)
    x[rng.integers(0, 400, size=5)] = np.nan          # whole bad rows too
    one = FixedLagFilter(design, 3)
    outs = [o for o in (one.push(r) for r in x) if o is not None]
    pos_1 = np.array([o[0] for o in outs])
    vel_1 = np.array([o[1] for o in outs])
    many = FixedLagFilter(design, 3)
    cuts = np.sort(rng.integers(0, len(x), size=40))
    chunks = np.split(x, cuts)                        # some empty, some long
    got = [many.push_many(c) for c in chunks]
    pos_m = np.concatenate([g[0] for g in got])
    vel_m = np.concatenate([g[1] for g in got])
    assert np.isnan(pos_1).any() and np.isfinite(pos_1).sum() > 200
    np.testing.assert_array_equal(pos_m, pos_1)
    np.testing.assert_array_equal(vel_m, vel_1)
    assert many.owed == one.owed
