"""Synchronisation: filter attenuation, SE(3) interpolation, offsets, whole episodes."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal
from scipy.spatial.transform import Rotation

from tacumi_transfer.episode import open_episode, validate_episode, write_episode
from tacumi_transfer.sync import (
    bin_mean,
    bin_mean_gain,
    common_clock,
    estimate_clock_offset,
    interpolate_poses,
    lowpass_then_sample,
    majority_labels,
    nearest_previous,
    synchronise,
)
from tacumi_transfer.sync.resample import lowpass_sos

RATE_IN, RATE_OUT = 1000.0, 1000.0 / 60.0


def _amplitude(t, x, f):
    """Least-squares amplitude of a sine of frequency f in x(t)."""
    M = np.stack([np.sin(2 * np.pi * f * t), np.cos(2 * np.pi * f * t), np.ones_like(t)], axis=1)
    a, b, _ = np.linalg.lstsq(M, x, rcond=None)[0]
    return np.hypot(a, b)


@pytest.mark.parametrize("f", [1.0, 5.0, 8.0])
def test_bin_mean_attenuation_matches_the_dirichlet_kernel(f):
    t = np.arange(20000) / RATE_IN
    x = np.sin(2 * np.pi * f * t + 0.3)
    clock = common_clock(1.0, 19.0, RATE_OUT)
    y, counts = bin_mean(t, x, clock)
    assert (counts == 60).all()
    assert _amplitude(clock, y, f) == pytest.approx(bin_mean_gain(f, RATE_IN, 60), abs=2e-3)


@pytest.mark.parametrize("f", [2.0, 6.0, 12.0, 30.0])
def test_lowpass_attenuation_matches_the_filter_response(f):
    t = np.arange(30000) / RATE_IN
    x = np.sin(2 * np.pi * f * t)
    clock = common_clock(3.0, 27.0, RATE_OUT)
    y = lowpass_then_sample(t, x, clock, RATE_IN)
    _, h = signal.sosfreqz(lowpass_sos(RATE_IN, RATE_OUT), worN=[f], fs=RATE_IN)
    predicted = abs(h[0]) ** 2  # filtfilt applies the filter twice
    measured = _amplitude(clock, y, f) if f < RATE_OUT / 2 else np.abs(y).max()
    assert measured == pytest.approx(predicted, abs=5e-3)


def test_lowpass_removes_an_aliasing_tone_that_point_sampling_keeps():
    t = np.arange(20000) / RATE_IN
    f_alias = RATE_OUT + 1.0  # aliases to 1 Hz under point sampling
    x = np.sin(2 * np.pi * f_alias * t)
    clock = common_clock(2.0, 18.0, RATE_OUT)
    point = np.interp(clock, t, x)
    assert _amplitude(clock, point, 1.0) > 0.9
    assert np.abs(lowpass_then_sample(t, x, clock, RATE_IN)).max() < 1e-3


def test_pose_interpolation_of_a_screw_motion_is_exact():
    w = np.array([0.3, -0.5, 0.8])
    v = np.array([0.2, 0.1, -0.05])
    p0 = np.array([0.4, -0.1, 0.9])
    R0 = Rotation.from_euler("xyz", [0.2, -0.4, 1.1])

    def pose(t):
        return np.concatenate([p0 + np.outer(t, v), (Rotation.from_rotvec(np.outer(t, w)) * R0).as_quat()], axis=1)

    t_tr = np.arange(600) / 60.0
    clock = common_clock(0.0, t_tr[-1], RATE_OUT)
    got = interpolate_poses(t_tr, pose(t_tr), clock)
    want = pose(clock)
    np.testing.assert_allclose(got[:, :3], want[:, :3], atol=1e-9)
    rel = Rotation.from_quat(got[:, 3:]) * Rotation.from_quat(want[:, 3:]).inv()
    assert np.abs(rel.magnitude()).max() < 1e-9


def test_pose_interpolation_outside_the_span_is_nan():
    t = np.array([1.0, 2.0])
    q = Rotation.identity(2).as_quat()
    out = interpolate_poses(t, np.concatenate([np.zeros((2, 3)), q], axis=1), np.array([0.5, 1.5, 2.5]))
    assert np.isnan(out[0]).all() and np.isnan(out[2]).all() and np.isfinite(out[1]).all()


def test_nearest_previous_reports_frame_age():
    idx, age = nearest_previous(np.array([0.0, 0.06, 0.12]), np.array([-0.01, 0.0, 0.05, 0.07, 0.2]))
    np.testing.assert_array_equal(idx, [-1, 0, 0, 1, 2])
    np.testing.assert_allclose(age[1:], [0.0, 0.05, 0.01, 0.08])
    assert np.isnan(age[0])


def test_majority_labels_take_the_most_frequent_class_in_the_bin():
    t = np.arange(12) * 0.01
    ids = np.array([0, 0, 1, 1, 1, 1, 2, 2, 2, 3, 3, 3])
    clock = np.array([0.02, 0.08])  # bins [-0.01, 0.05) and [0.05, 0.11)
    np.testing.assert_array_equal(majority_labels(t, ids, clock, 5), [1, 2])


def _smooth_signal(rng, t):
    freqs = rng.uniform(0.2, 3.0, 8)
    phases = rng.uniform(0, 2 * np.pi, 8)
    return np.sum(np.sin(2 * np.pi * np.outer(t, freqs) + phases), axis=1)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_injected_37_ms_offset_is_recovered_within_one_fast_sample(seed):
    rng = np.random.default_rng(seed)
    t_fast = np.arange(30000) / 1000.0
    t_slow = np.arange(1800) / 60.0
    offset = 0.037
    fast = _smooth_signal(np.random.default_rng(seed + 100), t_fast)
    slow = _smooth_signal(np.random.default_rng(seed + 100), t_slow - offset) + rng.normal(0, 0.05, len(t_slow))
    est = estimate_clock_offset(t_fast, fast, t_slow, slow)
    assert abs(est.offset_s - offset) <= 1e-3
    assert est.correlation > 0.9


def test_synchronised_episode_shares_one_clock_and_validates(tmp_path, episode_path):
    with open_episode(episode_path) as ep:
        synced, report = synchronise(ep, rate_hz=RATE_OUT)
    clocks = {k: s.timestamps for k, s in synced.streams.items()}
    first = next(iter(clocks.values()))
    assert all(np.array_equal(c, first) for c in clocks.values())
    assert len(synced.labels.frame_class_ids) == len(first)
    ages = report.frame_age_s["left/tactile_image"]
    assert np.nanmax(ages) < 0.06 + 1e-9
    out = write_episode(tmp_path / "synced.h5", synced)
    validate_episode(out, max_gap_frames=3)
    assert synced.streams["left/tactile_image"].data.shape[1:] == (8, 10, 3)


def test_lazily_synchronised_images_are_read_frame_by_frame_and_write_the_same_file_as_the_eager_copy(
        tmp_path, episode_path):
    from tacumi_transfer.episode import FrameSource

    with open_episode(episode_path) as ep:
        eager, _ = synchronise(ep, rate_hz=RATE_OUT)
        lazy, _ = synchronise(ep, rate_hz=RATE_OUT, lazy_images=True)
        assert isinstance(lazy.streams["scene/camera_rgb"].data, FrameSource)
        assert isinstance(lazy.streams["right/ft_wrench"].data, np.ndarray)
        write_episode(tmp_path / "lazy.h5", lazy)
    write_episode(tmp_path / "eager.h5", eager)
    with open_episode(tmp_path / "lazy.h5") as a, open_episode(tmp_path / "eager.h5") as b:
        assert a.stream_keys() == b.stream_keys()
        for key in a.stream_keys():
            np.testing.assert_array_equal(a.stream(key).data[()], b.stream(key).data[()])
            np.testing.assert_array_equal(a.stream(key).timestamps[()], b.stream(key).timestamps[()])


def test_sync_cli_applies_a_known_offset(tmp_path, episode_path, capsys):
    from tacumi_transfer.cli.main import main

    out = tmp_path / "s.h5"
    assert main(["sync", str(episode_path), "--out", str(out), "--offset", "right/ft_wrench=0.01", "--json"]) == 0
    import json

    summary = json.loads(capsys.readouterr().out)
    assert summary["offsets_s"] == {"right/ft_wrench": 0.01}
    assert summary["frames"] > 40


def test_clock_offset_pools_the_columns_of_a_vector_signal():
    """Three axes, each too short-lived alone to pin the lag, together recover a 23 ms delay."""
    rng = np.random.default_rng(4)
    t = np.arange(0, 20, 1 / 200)
    x = np.stack([np.convolve(rng.normal(size=len(t)), np.ones(9) / 9, mode="same") for _ in range(3)], axis=1)
    x[: len(t) // 3, 1:] = 0  # axis 0 moves first, then the others
    x[len(t) // 3:, 0] = 0
    late = np.stack([np.interp(t - 0.023, t, x[:, j]) for j in range(3)], axis=1)
    est = estimate_clock_offset(t, x, t, late, max_lag_s=0.1)
    assert est.offset_s == pytest.approx(0.023, abs=1e-3) and est.correlation > 0.95
