"""Wrench-comparison metrics against hand-computed cases, and the trigger-interval reader."""

from __future__ import annotations

import numpy as np
import pytest

from tacumi_transfer.compare.api import sensor_mounting_error
from tacumi_transfer.compare.metrics import VerdictThresholds, compare_skill, signal_ranges, verdict
from tacumi_transfer.sync.triggers import trigger_intervals_from_state
from tacumi_transfer.wrench import map_wrench


def test_rmse_nrmse_and_pearson_on_a_hand_computed_case():
    demo = np.zeros((4, 6))
    demo[:, 0] = [0.0, 1.0, 2.0, 3.0]           # fx range 3 N
    replay = demo.copy()
    replay[:, 0] += [1.0, -1.0, 1.0, -1.0]      # error +-1 N on fx only
    ranges = signal_ranges(demo)
    assert ranges[0] == 3.0 and ranges[1] == 0.5 and ranges[6] == 3.0  # fx, floored fy, |f|
    s = compare_skill(0, "grasped", 0.0, 1.0, demo, replay, ranges)
    assert s.rmse["fx"] == pytest.approx(1.0)
    assert s.nrmse["fx"] == pytest.approx(1.0 / 3.0)
    assert s.force_nrmse == pytest.approx(1.0 / 3.0)  # the error vector is along x: |e| = 1
    assert s.pearson["fx"] == pytest.approx(np.corrcoef(demo[:, 0], replay[:, 0])[0, 1])
    assert np.isnan(s.pearson["fy"])  # constant signals have no correlation
    assert s.peak_force_demo_n == pytest.approx(3.0) and s.peak_force_replay_n == pytest.approx(3.0)


def test_scaled_copy_correlates_perfectly_but_is_not_a_match():
    t = np.linspace(0, 1, 50)
    demo = np.zeros((50, 6))
    demo[:, 1] = 2.0 * np.sin(2 * np.pi * t)
    replay = 2.0 * demo
    s = compare_skill(0, "under_linear_force", 0, 1, demo, replay, signal_ranges(demo))
    assert s.pearson["fy"] == pytest.approx(1.0)
    assert s.verdict == "mismatch"


@pytest.mark.parametrize("nrmse, peak_d, peak_r, expected", [
    (0.10, 2.0, 2.3, "match"), (0.10, 2.0, 4.0, "marginal"), (0.25, 2.0, 2.0, "marginal"),
    (0.40, 2.0, 2.0, "mismatch"), (0.15, 10.0, 12.4, "match")])
def test_verdict_thresholds(nrmse, peak_d, peak_r, expected):
    assert verdict(nrmse, peak_d, peak_r, VerdictThresholds()) == expected


def test_trigger_intervals_from_a_state_stream():
    t = np.arange(10) / 10.0
    state = np.array([0, 1, 1, 0, 0, 2, 0, 3, 3, 3])
    assert trigger_intervals_from_state(t, state) == [(0.1, 0.3), (0.5, 0.6), (0.7, pytest.approx(1.0))]


def test_sensor_mounting_error_rotates_forces_about_the_chosen_axis():
    E = sensor_mounting_error(90.0, 0.0, "z")
    w = map_wrench(E, np.array([1.0, 0, 0, 0, 0, 0]))
    assert np.allclose(w[:3], [0, 1, 0], atol=1e-12)
    E = sensor_mounting_error(0.0, 0.01, "z")
    w = map_wrench(E, np.array([0, 2.0, 0, 0, 0, 0]))
    assert np.allclose(w[3:], [0, 0, 0.02])  # 1 cm along x times 2 N along y
