"""The tracker's jitter estimated from its own stream, and the drawn TCP path error it leaves after the mapping's
smoothing, checked against known noise and against what the real mapping leaves on a simulated demo."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from helpers import one_clip_demo
from helpers import true_rig as _true_rig

from tacumi_transfer.sync.tracker_jitter import apply_path_error, draw_tcp_path_error, estimate_jitter
from tacumi_transfer.transforms import xyzquat_from_matrix


def _noisy_stream(rng, sd_m: float, sd_rad: float, seconds: float = 40.0, rate_hz: float = 60.0):
    """A hand path with fast reaches (accelerations up to about 3 m/s^2) and turns, sampled at ``rate_hz`` with
    0.3-ms timestamp jitter and a few dropouts, each pose moved by white noise of known sd per axis."""
    t = np.sort(np.arange(int(seconds * rate_hz)) / rate_hz + rng.normal(0, 3e-4, int(seconds * rate_hz)))
    t = np.delete(t, rng.choice(len(t), 30, replace=False))
    poses = []
    for ti in t:
        p = np.array([0.1 * np.sin(0.9 * ti), 0.08 * np.cos(0.6 * ti), 0.05 + 0.04 * np.sin(1.7 * ti)])
        R = pin.exp3(np.array([0.3 * np.sin(0.5 * ti), 0.2 * np.cos(0.8 * ti), 0.4 * np.sin(0.3 * ti)]))
        noise = np.concatenate([rng.normal(0, sd_m, 3), rng.normal(0, sd_rad, 3)])
        poses.append((pin.SE3(R, p) * pin.exp6(noise)).homogeneous)
    return t, xyzquat_from_matrix(np.array(poses))


@pytest.mark.parametrize("sd_mm, sd_deg", [(0.3, 0.03), (1.0, 0.1)])
def test_the_jitter_estimate_recovers_a_trackers_white_noise_beside_fast_motion_and_dropouts(sd_mm, sd_deg):
    t, x = _noisy_stream(np.random.default_rng(3), sd_mm * 1e-3, np.radians(sd_deg))
    jitter = estimate_jitter(t, x)
    assert jitter.rate_hz == pytest.approx(60.0, rel=0.01)
    np.testing.assert_allclose(jitter.sd_m * 1e3, sd_mm, rtol=0.12)
    np.testing.assert_allclose(np.degrees(jitter.sd_rad), sd_deg, rtol=0.15)


def test_a_drawn_path_error_is_the_trackers_noise_carried_to_the_tcp_and_low_passed():
    """Without smoothing, on the tracker's own clock, a draw is exactly the twist the noise makes at the TCP:
    the rotation's lever arm to the TCP shows in the position error (0.1 deg about z at 80 mm: 0.14 mm)."""
    from tacumi_transfer.sync.tracker_jitter import TrackerJitter

    jitter = TrackerJitter(np.zeros(3), np.array([0.0, 0.0, np.radians(0.1)]), 60.0, 0)
    T_tracker_tcp = pin.SE3(np.eye(3), np.array([0.08, 0.0, 0.0])).homogeneous
    clock = np.arange(6000) / 60.0
    raw = draw_tcp_path_error(jitter, clock, T_tracker_tcp, clock, None, np.random.default_rng(0))
    sd = raw.std(axis=0)
    assert sd[1] == pytest.approx(0.08 * np.radians(0.1), rel=0.05)  # y: the lever arm times the z rotation
    assert sd[0] < 1e-6 and sd[2] < 1e-9 and sd[5] == pytest.approx(np.radians(0.1), rel=0.05)
    smooth = draw_tcp_path_error(jitter, clock, T_tracker_tcp, clock, 12.0, np.random.default_rng(0))
    assert smooth.std(axis=0)[5] < 0.75 * sd[5]  # 12 Hz of the 30-Hz band keep about 0.63 of the sd
    T = np.repeat(np.eye(4)[None], 3, axis=0)
    moved = apply_path_error(T, np.array([[1e-3, 0, 0, 0, 0, 0]] * 3))
    np.testing.assert_allclose(moved[:, 0, 3], 1e-3)


def test_the_drawn_path_error_matches_what_the_mapping_leaves_where_the_hands_barely_accelerate(tmp_path):
    """The independent check: the real mapping (tracker jitter, interpolation, latency removal, the 12-Hz
    smoothing, IK) of a simulated demo leaves the TCP this far from the true path where the hand barely
    accelerates (so the smoothing bends nothing: under 0.1 m/s^2, about 0.02 mm at 12 Hz); the re-enactment's
    draws, made from the demo's tracker streams alone, spread as far (measured: 0.171 and 0.175 mm against 0.170
    and 0.164 mm; 15 % allowed)."""
    from tacumi_transfer.episode.io import read_episode
    from tacumi_transfer.mapping import map_episode
    from tacumi_transfer.sim.reenact import ReenactSpec, path_error_draws
    from tacumi_transfer.sync.resample import zero_phase_lowpass
    from tacumi_transfer.transforms import matrix_from_xyzquat

    path = one_clip_demo(tmp_path / "demo.h5", 11)
    demo = read_episode(path, ground_truth=True)
    mapping = map_episode(path, _true_rig(path))
    pd = demo.ground_truth["physics"]
    t_true = np.asarray(pd["time"], float)
    rate = 1.0 / float(np.median(np.diff(t_true)))
    draws = [path_error_draws(demo, demo.ground_truth, t_true, ReenactSpec(), np.random.default_rng(s))
             for s in range(4)]
    for hand, arm in mapping.arms.items():
        x = matrix_from_xyzquat(np.asarray(pd[f"tcp_{hand}"], float))[:, :3, 3]
        accel = np.linalg.norm(zero_phase_lowpass(np.gradient(np.gradient(x, axis=0), axis=0) * rate ** 2, rate,
                                                  5.0), axis=1)
        x_mapped = (arm.T_world_base @ arm.T_base_tcp)[:, :3, 3]  # on the mapping's clock
        x_true = np.stack([np.interp(arm.time, t_true, x[:, k]) for k in range(3)], axis=1)
        calm = np.interp(arm.time, t_true, accel) < 0.1
        assert calm.sum() > 300
        mapped_rms = np.sqrt(np.mean((x_mapped[calm] - x_true[calm]) ** 2))
        drawn_rms = np.sqrt(np.mean([np.mean(d[hand][0][accel < 0.1, :3] ** 2) for d in draws]))
        assert drawn_rms == pytest.approx(mapped_rms, rel=0.15), hand
