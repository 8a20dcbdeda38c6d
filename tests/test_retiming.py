"""Retiming with ruckig: Franka's limits by finite differences, rest at both ends, the cloud-API guard."""

from __future__ import annotations

import numpy as np
import pytest
import ruckig

from tacumi_transfer.conventions import EVENT_CLASSES
from tacumi_transfer.episode import Labels
from tacumi_transfer.retiming import CloudApiRefused, RetimeOptions, check_limits, retime, skill_spans, state_to_state
from tacumi_transfer.retiming.guard import checked_calculate, checked_update, franka_input
from tacumi_transfer.robots import load_robot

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
    t, q, labels, _ = retimed
    arm = load_robot("panda")
    # with --stop-at-skills, at the end of each skill the robot rests exactly on the demo's last point of that skill
    traj = retime(t, q, labels, options=RetimeOptions(stop_at_skills=True))
    for skill in traj.skills:
        k = int(round(skill.robot_end / 1e-3)) - 1
        i = int(np.argmin(np.abs(t - skill.demo_end)))
        np.testing.assert_allclose(arm.fk(traj.q["left"][k])[:3, 3], arm.fk(q["left"][i])[:3, 3], atol=1e-6)
        assert np.abs(traj.dq["left"][k]).max() < 1e-9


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


def test_regression_a_still_path_is_timed_from_rest_to_rest():
    """ruckig's synchronisation once failed within round-off of a resting target (seen in the demo)."""
    t = np.arange(0, 0.5, 1 / RATE)
    q = np.tile(Q_HOME, (len(t), 1)) + 1e-10 * np.arange(len(t))[:, None]
    traj = retime(t, {"left": q, "right": q}, None, q_start={"left": Q_HOME, "right": Q_HOME})
    np.testing.assert_allclose(traj.q["left"][-1], q[-1], atol=1e-6)
    assert np.abs(traj.dq["left"][-1]).max() < 1e-5


def _gentle_path(duration=6.0, amplitude=0.2):
    t = np.arange(0, duration, 1 / RATE)
    wave = np.sin(2 * np.pi * 0.2 * t)[:, None]
    return t, {"left": Q_HOME + amplitude * wave * np.array([1, 0.5, 0.8, 0.3, 1, 0.6, 1.2]),
               "right": Q_HOME - amplitude * wave * np.array([0.7, 0.4, 1, 0.2, 0.5, 0.5, 1])}


def test_the_demo_pace_is_kept_where_the_limits_allow_it():
    t, q = _gentle_path()
    traj = retime(t, q, None, q_start={a: v[0] for a, v in q.items()})
    # from rest to rest: the ends ramp (the demo itself starts and ends moving), the rest is the demo's pace
    assert traj.robot_time[-1] <= (t[-1] - t[0]) * 1.05
    pace = np.diff(traj.demo_time) / 1e-3
    assert pace.max() <= 1.0 + 1e-9
    assert np.median(pace) == pytest.approx(1.0, abs=1e-6)


def test_max_speed_goes_faster_than_the_demo_where_the_limits_allow():
    t, q = _gentle_path()
    start = {a: v[0] for a, v in q.items()}
    demo = retime(t, q, None, q_start=start)
    fast = retime(t, q, None, q_start=start, options=RetimeOptions(speed="max"))
    assert fast.robot_time[-1] < 0.6 * demo.robot_time[-1]
    for arm_q in fast.q.values():
        assert check_limits(arm_q).ok


def test_the_robot_does_not_stop_between_skills_unless_asked(retimed):
    t, q, labels, traj = retimed
    k = int(round(traj.skills[1].robot_start / 1e-3))
    assert np.abs(traj.dq["left"][k]).max() > 0.05  # moving through the boundary
    stopped = retime(t, q, labels, options=RetimeOptions(stop_at_skills=True))
    k = int(round(stopped.skills[1].robot_start / 1e-3))
    assert np.abs(stopped.dq["left"][k - 1]).max() < 1e-9
    assert stopped.robot_time[-1] > traj.robot_time[-1]


def test_jerk_stays_within_the_limit_where_plain_topp_ra_breaks_it(retimed):
    """TOPP-RA's bang-bang path acceleration breaks the jerk limit at 1 kHz; the averaged time law does not."""
    from tacumi_transfer.retiming.profile import path_spline, reference, sample_profile, topp_ra

    t, q, _, traj = retimed
    limits = load_robot("panda").limits
    Q = np.concatenate([q["left"], q["right"]], axis=1)
    profile = topp_ra(t, Q, np.tile(limits.dq_max_planning, 2), np.tile(limits.ddq_max, 2), grid_factor=1)
    plain, _, _ = reference(path_spline(t, Q), *sample_profile(profile))
    assert check_limits(plain[:, :7], limits=limits).jerk > 1.0
    assert check_limits(traj.q["left"], limits=limits).jerk <= 1.0 + 1e-6


@pytest.mark.parametrize("seed", [0, 1])
def test_an_interrupted_execution_comes_to_rest_within_the_limits_from_every_sample(seed):
    # Ctrl-C mid-motion: holding the last command would be a velocity step (libfranka's discontinuity
    # reflex, and franky-sim's arm carried on at ~4 mrad/s); the stop continues from the command's state
    from tacumi_transfer.execution.franka import DT, ExecutionPlan, stop_commands

    model = load_robot("panda")
    q0 = model.q_home
    q, _, _ = state_to_state(model.limits, q0, q0 + np.random.default_rng(seed).uniform(-0.8, 0.8, 7))
    plan = ExecutionPlan("plan.h5", "right", "panda", np.arange(len(q)) * DT, q, record=None)
    moving = 0
    for sent in range(1, len(q) + 1):
        path = np.vstack([q[:sent], stop_commands(plan, sent, model.limits)])
        ratios = check_limits(path, DT, model.limits)
        assert max(ratios.velocity, ratios.acceleration, ratios.jerk) <= 1 + 1e-6, sent
        assert np.abs(path[-1] - path[-2]).max() / DT < 0.02, sent  # at rest at the end
        assert len(path) - sent <= 1000
        moving += np.abs(q[sent - 1] - q[max(sent - 2, 0)]).max() / DT > 0.5
    assert moving > len(q) / 2  # most stops began at speed
