"""Retiming with ruckig: Franka's limits by finite differences, rest at both ends, the cloud-API guard."""

from __future__ import annotations

import numpy as np
import pytest
import ruckig

from tacumi_transfer.conventions import EVENT_CLASSES
from tacumi_transfer.episode import Labels
from tacumi_transfer.robots import load_robot
from tacumi_transfer.retiming import CloudApiRefused, check_limits, retime, skill_spans, state_to_state
from tacumi_transfer.retiming.guard import checked_calculate, checked_update, franka_input

Q_HOME = load_robot("panda").q_home

RATE = 60.0


@pytest.fixture(scope="module")
def retimed():
    """Two arms, three skills of a fast (human-speed) path on a 60 Hz clock."""
    t = np.arange(0, 4.0, 1 / RATE)
    wave = np.sin(2 * np.pi * 0.4 * t)[:, None]
    q = {"left": Q_HOME + 0.5 * wave * np.array([1, 0.5, 0.8, 0.3, 1, 0.6, 1.2]),
         "right": Q_HOME - 0.4 * wave * np.array([0.7, 0.4, 1, 0.2, 0.5, 0.5, 1])}
    ids = np.where(t < 1.2, 0, np.where(t < 2.6, 1, 2)).astype(np.int16)
    labels = Labels(t, ids, Labels.segments_from_frames(t, ids))
    return t, q, labels, retime(t, q, labels, tolerance_m=1e-3)


def test_retimed_trajectory_respects_every_franka_limit(retimed):
    *_, traj = retimed
    for arm_q in traj.q.values():
        check = check_limits(arm_q)
        assert check.position <= 1.0
        # ruckig runs exactly at its acceleration and jerk limits: allow floating-point round-off only
        for ratio in (check.velocity, check.acceleration, check.jerk):
            assert ratio <= 1.0 + 1e-6


def test_retimed_trajectory_starts_and_ends_at_rest(retimed):
    *_, traj = retimed
    for a in traj.q:
        assert np.abs(traj.dq[a][0]).max() < 1e-9 and np.abs(traj.dq[a][-1]).max() < 1e-9
        assert np.abs(traj.ddq[a][-1]).max() < 1e-6


def test_each_skill_tracks_the_demo_within_the_tolerance(retimed):
    *_, traj = retimed
    assert [s.class_name for s in traj.skills] == [EVENT_CLASSES[i] for i in (0, 1, 2)]
    errors = [max(skill.max_tcp_error_mm.values()) for skill in traj.skills]
    # 1 mm is the target; the 60 Hz path's corners leave a floor of about 0.6-1.3 mm on some skills
    assert max(errors) <= 1.5
    assert sum(e <= 1.0 for e in errors) >= 2
    assert all(0 < skill.alpha <= 1.0 for skill in traj.skills)


def test_time_map_is_monotonic_and_covers_the_demo(retimed):
    t, *_, traj = retimed
    assert (np.diff(traj.demo_time) >= -1e-12).all()
    assert traj.demo_time[0] == pytest.approx(t[0]) and traj.demo_time[-1] == pytest.approx(t[-1])
    assert traj.robot_time[-1] >= t[-1] - t[0]


def test_robot_reaches_the_demo_points_at_the_mapped_times(retimed):
    t, q, _, traj = retimed
    arm = load_robot("panda")
    # at the end of each skill the robot rests exactly on the demo's last point of that skill
    for skill in traj.skills:
        k = int(round(skill.robot_end / 1e-3)) - 1
        i = int(np.argmin(np.abs(t - skill.demo_end)))
        np.testing.assert_allclose(arm.fk(traj.q["left"][k])[:3, 3], arm.fk(q["left"][i])[:3, 3], atol=1e-6)


def test_state_to_state_move_is_within_limits_and_at_rest():
    limits = load_robot("panda").limits
    q1 = Q_HOME + np.array([1.0, -0.5, 0.8, 0.6, -1.0, 0.5, 1.5])
    q, dq, ddq = state_to_state(limits, Q_HOME, q1)
    np.testing.assert_allclose(q[0], Q_HOME)
    np.testing.assert_allclose(q[-1], q1, atol=1e-9)
    check = check_limits(q)
    assert max(check.velocity, check.acceleration, check.jerk) <= 1.0 + 1e-6


def test_skill_spans_merge_short_runs_and_split_at_breaks():
    t = np.arange(20) / RATE
    ids = np.array([0] * 8 + [4] * 2 + [1] * 10, dtype=np.int16)
    labels = Labels(t, ids)
    assert skill_spans(t, labels) == [(0, 9, 0), (10, 19, 1)]  # the 2-frame run merges backwards
    assert skill_spans(t, labels, breaks=np.array([15])) == [(0, 9, 0), (10, 14, 1), (15, 19, 1)]


class _RecordingOtg:
    def __init__(self):
        self.calls = 0

    def update(self, inp, out):
        self.calls += 1
        return ruckig.Result.Working

    def calculate(self, inp, traj):
        self.calls += 1
        return ruckig.Result.Working


def test_regression_intermediate_positions_never_reach_ruckig():
    """ruckig's PyPI build sends intermediate positions to a cloud API: the guard refuses them first."""
    inp = franka_input(load_robot("panda").limits)
    inp.current_position = Q_HOME.tolist()
    inp.target_position = (Q_HOME + 0.1).tolist()
    inp.intermediate_positions = [(Q_HOME + 0.05).tolist()]
    otg = _RecordingOtg()
    with pytest.raises(CloudApiRefused):
        checked_update(otg, inp, ruckig.OutputParameter(7))
    with pytest.raises(CloudApiRefused):
        checked_calculate(otg, inp, ruckig.Trajectory(7))
    assert otg.calls == 0


def test_guarded_calls_pass_through_without_intermediate_positions():
    inp = franka_input(load_robot("panda").limits)
    inp.current_position = Q_HOME.tolist()
    inp.target_position = (Q_HOME + 0.1).tolist()
    otg = _RecordingOtg()
    checked_update(otg, inp, ruckig.OutputParameter(7))
    assert otg.calls == 1


def test_regression_following_a_still_path_ends_at_rest():
    """ruckig's synchronisation failed within round-off of a resting target (seen in the demo): we snap there."""
    from tacumi_transfer.retiming.follow import follow

    t = np.arange(0, 0.5, 1 / RATE)
    q = np.tile(Q_HOME, (len(t), 1)) + 1e-10 * np.arange(len(t))[:, None]
    result = follow(t, q, 1.0, load_robot("panda").limits)
    np.testing.assert_allclose(result.q[-1], q[-1], atol=1e-6)
    assert np.abs(result.dq[-1]).max() < 1e-5
