"""Drift re-tare: the bias followed through free-space windows."""

from __future__ import annotations

import numpy as np

from tacumi_transfer.compare.ft_tare import drift_bias, drift_gap_error, free_windows


def _drifting_reading(seed: int = 0):
    """60 s at 100 Hz: bias drifting like a thermal sine, a contact load while held (10-25 s, 35-50 s)."""
    rng = np.random.default_rng(seed)
    t = np.arange(6000) / 100.0
    bias = np.stack([0.15 * np.sin(2 * np.pi * t / 90.0 + p) for p in rng.uniform(0, 2 * np.pi, 6)], axis=1)
    held = ((t >= 10) & (t < 25)) | ((t >= 35) & (t < 50))
    load = np.zeros((len(t), 6))
    load[held, 1] = -1.5
    reading = bias + load + rng.normal(0, 0.02, (len(t), 6))
    return t, reading, bias, ~held


def test_drift_bias_follows_a_slow_drift_through_held_intervals():
    t, reading, bias, free = _drifting_reading()
    estimate = drift_bias(t, reading, free)
    # Linear interpolation across 15 s of a 90 s-period, 0.15 N sine: well under 0.03 N.
    assert np.abs(estimate - bias).max() < 0.03
    # A single tare at the start leaves the drift in (the bug this module fixes).
    single = reading[t < 0.5].mean(axis=0)
    assert np.abs(single - bias).max() > 0.1


def test_free_windows_skip_the_guard_and_never_include_held_samples():
    t, _, _, free = _drifting_reading()
    windows = free_windows(t, free, window_s=1.0, guard_s=0.15)
    inside = np.concatenate(windows)
    assert free[inside].all()
    assert not np.any((t[inside] > 9.85) & (t[inside] < 10.0))  # the guard before the first grasp
    assert all(np.ptp(t[w]) <= 1.0 + 1e-9 for w in windows)


def test_drift_bias_without_free_windows_falls_back_to_the_rest_tare():
    t, reading, _, _ = _drifting_reading()
    estimate = drift_bias(t, reading, np.zeros(len(t), dtype=bool), rest_s=0.5)
    np.testing.assert_allclose(estimate, np.broadcast_to(reading[t < 0.5].mean(axis=0), reading.shape))


def test_the_drift_gap_error_sizes_the_chords_error_across_a_long_hold():
    """A 25-s demo's drift (0.15 N, period 1.5x the demo) across a 15-s hold: the chord between the tares
    misses the truth by about a tenth of a newton, and the quadratic through the knots says so (within 2x); a
    drift that does not curve leaves no such error and none is claimed."""
    rng = np.random.default_rng(1)
    t = np.arange(2500) / 100.0
    held = (t >= 6) & (t < 21)
    for amplitude, rms_range in ((0.15, (0.02, 0.2)), (0.0, (0.0, 0.005))):
        bias = np.stack([amplitude * np.sin(2 * np.pi * t / 37.5 + p) for p in rng.uniform(0, 2 * np.pi, 6)], axis=1)
        bias += np.linspace(0.0, 0.05, len(t))[:, None]  # a linear creep the chord follows exactly
        reading = bias + rng.normal(0, 0.02, (len(t), 6))
        chord_error = drift_bias(t, reading, ~held, trend=False) - bias
        claimed = drift_gap_error(t, reading, ~held)
        true_rms = np.sqrt(np.mean(chord_error[held] ** 2))
        claimed_rms = np.sqrt(np.mean(claimed[held] ** 2))
        assert rms_range[0] <= true_rms <= rms_range[1]
        if amplitude:
            assert 0.5 * true_rms <= claimed_rms <= 2.0 * true_rms
        else:
            assert claimed_rms < 0.01


def test_the_re_tare_follows_a_curving_drift_across_a_long_hold_where_the_chord_leaves_its_bow():
    """Regression (seed 11800's seventh MuJoCo demo: the chord's bow read as a force scale of 0.73 on a correct
    transfer): across a 15-s hold of a 25-s demo, the knots' quadratic trend misses a 0.15-N thermal sine by about
    half what the chord misses it by, never by more, and still passes through every tare knot."""
    rng = np.random.default_rng(3)
    t = np.arange(2500) / 100.0
    held = (t >= 6) & (t < 21)
    ratios = []
    for _ in range(20):
        bias = np.stack([0.15 * np.sin(2 * np.pi * t / 37.5 + p) for p in rng.uniform(0, 2 * np.pi, 6)], axis=1)
        reading = bias + rng.normal(0, 0.02, (len(t), 6))
        reading[held, 1] -= 1.5  # the contact load the tare must not take
        chord = drift_bias(t, reading, ~held, trend=False)
        trend = drift_bias(t, reading, ~held)
        ratios.append(np.sqrt(np.mean((trend - bias)[held] ** 2)) / np.sqrt(np.mean((chord - bias)[held] ** 2)))
        knots = [int(np.mean(w)) for w in free_windows(t, ~held)]  # a sample inside each knot's window
        np.testing.assert_allclose(trend[knots], chord[knots], atol=0.01)
    assert np.median(ratios) < 0.7
    assert max(ratios) < 1.0
