"""The robot cell's limits: where the mapping cannot follow the hand and where the arms touch in the replay,
found against ground truth (a twist of known angle, arms placed to overlap) and carried into the verdict."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from tacumi_transfer.compare.embodiment import (
    embodiment_limits,
    mark_limited_skills,
    outside_limits,
)
from tacumi_transfer.compare.metrics import compare_skill
from tacumi_transfer.episode.stages import ContactRecord
from tacumi_transfer.mapping.api import ArmMapping
from tacumi_transfer.replay.api import ContactLog
from tacumi_transfer.robots import IkSolver, load_robot
from tacumi_transfer.robots.collision import arms_collide, build_collision_model
from tacumi_transfer.robots.placement import base_pose
from tacumi_transfer.sim import FrankaPair, TaskWorld
from tacumi_transfer.sim.board import sample_board_layout


def test_a_twist_beyond_the_wrist_range_is_reported_where_joint_7_reaches_its_limit():
    arm = load_robot("panda")
    solver = IkSolver(arm)
    rate = 60.0
    t = np.arange(0, 4.0, 1 / rate)
    theta = 1.5 * t  # 6 rad about the TCP's z (the flange axis): more than joint 7's whole range
    T0 = arm.fk(arm.q_home)
    targets = np.array([T0 @ np.block([[np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0],
                                                   [0, 0, 1]]), np.zeros((3, 1))], [np.zeros((1, 3)), 1]])
                        for a in theta])
    ik = solver.solve_trajectory(targets, arm.q_home)
    mapping = ArmMapping("left", np.eye(4), t, targets, ik, np.ones(len(t)))
    runs = mapping.limited_intervals()
    assert runs, "a 6-rad twist must leave the wrist's range"
    # The TCP's z is the flange axis: joint 7 takes up the twist (nearly one to one) until its margined bound.
    q7_0 = arm.q_home[6]
    bound = arm.q_max[6] - solver.opt.limit_margin_rad
    t_limit = (bound - q7_0) / 1.5
    assert runs[0]["start_s"] == pytest.approx(t_limit, abs=0.1)
    assert 7 in runs[0]["joints_at_limit"] and runs[0]["kind"] == "reconfiguration"
    # the arm then swings its other joints until the IK turns the wrist round: all one limited run
    assert runs[0]["end_s"] >= t[ik.jumps[0]] and len(ik.jumps) >= 1


def _pair(gap_m: float) -> tuple[FrankaPair, TaskWorld]:
    bases = {
        "left": base_pose([0.4, gap_m / 2, 0.0], -np.pi / 2),
        "right": base_pose([0.4, -gap_m / 2, 0.0], np.pi / 2),
    }
    arm = load_robot("panda")
    body = FrankaPair(bases, {a: arm.q_home for a in ("left", "right")})
    return body, TaskWorld(sample_board_layout(np.random.default_rng(0)), body)


@pytest.mark.parametrize("gap_m", [0.3, 1.6])
def test_the_replay_reads_arm_contact_exactly_where_the_collision_model_finds_the_arms_intersecting(gap_m):
    body, world = _pair(gap_m)
    with world:
        arm = load_robot("panda")
        col = build_collision_model(arm)
        expected = arms_collide(col, arm.q_home, body.T_world_base["left"], col, arm.q_home, body.T_world_base["right"])
        assert expected == (gap_m < 1.0)  # facing each other 0.3 m apart they overlap; 1.6 m apart they do not
        for _ in range(3):
            world.step({a: (arm.q_home, np.zeros(7)) for a in ("left", "right")})
        force, links = body.arm_contact()
    assert bool(links) == expected
    if expected:
        assert force > 0 and any(x.startswith("left/") for x in links) and any(x.startswith("right/") for x in links)


def test_contact_steps_join_into_intervals_with_their_peak_force():
    log = ContactLog(merge_s=0.05)
    for t, f in ((1.0, 5.0), (1.01, 40.0), (1.04, 10.0), (2.0, 3.0)):
        log.add(t, f, ["left/panda_link5", "right/panda_link6"])
    log.add(2.01, 0.0, [])  # no contact: nothing
    assert [(c.start, c.end, c.max_force_n) for c in log.intervals] == [(1.0, 1.04, 40.0), (2.0, 2.0, 3.0)]


def _skill(index: int, start: float, end: float):
    demo = np.zeros((10, 6))
    demo[:, 0] = 1.0
    return compare_skill(index, "grasped", start, end, demo, demo.copy())


def test_skills_a_cell_limit_overlaps_become_mismatches_naming_it_and_the_others_keep_their_verdict():
    record = SimpleNamespace(
        report={"arms": {"left": {"limited_intervals_s": [{"start_s": 10.0, "end_s": 10.2, "kind": "reconfiguration",
                                                            "joints_at_limit": [7]}]}}},
        arm_contacts=[ContactRecord(start=30.0, end=31.0, max_force_n=250.0, links=["left/panda_link5"])])
    robot_t = np.array([0.0, 100.0])
    demo_t = robot_t / 2  # the robot runs at half the demo's pace
    limits = embodiment_limits(record, robot_t, demo_t)
    assert [(c.kind, c.hand) for c in limits] == [("reconfiguration", "left"), ("arm_contact", "both")]
    assert (limits[1].demo_start, limits[1].demo_end) == (15.0, 15.5)  # robot 30-31 s is demo 15-15.5 s
    skills = [_skill(0, 0.0, 9.0), _skill(1, 9.0, 11.0), _skill(2, 11.0, 14.0), _skill(3, 14.0, 16.0)]
    assert all(s.verdict == "match" for s in skills)
    limited = mark_limited_skills(skills, limits)
    assert limited == [1, 3]
    assert [s.verdict for s in skills] == ["match", "mismatch", "match", "mismatch"]
    assert "joint 7" in skills[1].note and "250 N" in skills[3].note
    keep = outside_limits(np.array([5.0, 10.1, 12.5, 15.2]), limits)
    assert keep.tolist() == [True, False, True, False]


def test_the_placement_score_counts_the_frames_where_the_wrist_is_wound_to_its_limit():
    from tacumi_transfer.mapping.placement import score_placement

    arm = load_robot("panda")
    T0 = arm.fk(arm.q_home)

    def twist(total_rad: float) -> np.ndarray:
        out = []
        for a in np.linspace(0.0, total_rad, 40):
            R = np.eye(4)
            R[:2, :2] = [[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]
            out.append(T0 @ R)
        return np.array(out)

    free = score_placement(arm, np.eye(4), twist(1.0))  # joint 7 from 0.8 to about 1.8 rad: inside its range
    wound = score_placement(arm, np.eye(4), twist(3.5))  # past its 2.90 rad limit
    assert free.limited_frames == 0 and free.reached_fraction == 1.0
    assert wound.limited_frames > 0 and wound.min_margin_rad < 0.05
    assert free.key() > wound.key()
