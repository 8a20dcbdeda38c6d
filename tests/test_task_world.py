"""One task world, three embodiments: the same script and the same rules give the same task events."""

from __future__ import annotations

import numpy as np
import pytest

from tacumi_transfer.robots import load_robot
from tacumi_transfer.robots.placement import load_placement
from tacumi_transfer.sim import FrankaPair, HumanHands, TaskRules, TaskWorld, TeleoperatedFrankaPair
from tacumi_transfer.sim.board import LayoutRanges, sample_board_layout
from tacumi_transfer.sim.handheld import HandheldConfig, run_task
from tacumi_transfer.sim.script import OperatorConfig, home_tcp_poses


@pytest.fixture(scope="module")
def layout():
    return sample_board_layout(np.random.default_rng(21), LayoutRanges(clips=1))


def _events(world):
    return [(e.kind, e.hand, e.ok, e.clip) for e in world.events]


@pytest.fixture(scope="module")
def by_hand_and_by_robot(layout):
    # A brisk operator (shorter moves and pauses): the events, not the pace, are under test.
    config = HandheldConfig(render_camera=False, operator=OperatorConfig(speed_range=(0.7, 0.7), pause_scale=0.3))
    runs = {}
    for name, body in (("hands", HumanHands()),
                       ("robots", TeleoperatedFrankaPair(load_placement(), home_tcp_poses()))):
        script, world, recorder = run_task(np.random.default_rng(4), layout, config, body)
        runs[name] = (script, world, recorder)
    return runs


def test_the_same_scripted_grasp_and_clip_sequence_gives_the_same_events_by_hand_and_by_robot(by_hand_and_by_robot):
    hands, robots = (_events(by_hand_and_by_robot[k][1]) for k in ("hands", "robots"))
    assert hands == robots
    assert hands == [("grasp", "right", True, None), ("grasp", "left", True, None), ("clip", "left", True, 0),
                     ("release", "left", True, None), ("release", "right", True, None)]


def test_the_clip_captures_when_the_jaw_reaches_the_slot_in_both_embodiments(by_hand_and_by_robot, layout):
    slot = layout.clips[0].slot_point(layout.slot_height)
    for name, (script, world, recorder) in by_hand_and_by_robot.items():
        t_clip = world.clipped[0]
        i = int(np.argmin(np.abs(np.asarray(recorder.physics.time) - t_clip)))
        tcp = recorder.physics.tcp["left"][i][:3, 3]
        assert np.linalg.norm(tcp - slot) < TaskRules().clip_capture_m, name


def test_a_jaw_closing_far_from_the_cable_catches_nothing_and_logs_a_missed_grasp(layout):
    placement = load_placement()
    home = load_robot("panda").q_home
    body = FrankaPair(placement, {a: home for a in placement})
    with TaskWorld(layout, body) as world:
        world.step({a: (home, np.zeros_like(home)) for a in placement})
        assert not world.close_jaw("left")
        event = world.events[-1]
        assert (event.kind, event.hand, event.ok) == ("grasp", "left", False)
        assert event.distance_m > TaskRules().grasp_capture_m
        assert not world.is_grasped("left")


def test_the_per_step_quaternion_is_scipys_rotation_including_half_turns():
    # The hands set each body's orientation through this every physics step (scipy's per-matrix
    # conversion was a quarter of the generation time); it must be the same rotation everywhere.
    from scipy.spatial.transform import Rotation

    from tacumi_transfer.transforms import quat_xyzw_from_rotation

    rotations = Rotation.random(200, random_state=7)
    half_turns = Rotation.from_rotvec(np.pi * Rotation.random(20, random_state=8).apply([1.0, 0.0, 0.0]))
    for R in np.concatenate([rotations.as_matrix(), half_turns.as_matrix(), np.eye(3)[None]]):
        q = np.array(quat_xyzw_from_rotation(R))
        assert abs(np.linalg.norm(q) - 1.0) < 1e-12
        assert np.abs(Rotation.from_quat(q).as_matrix() - R).max() < 1e-12
