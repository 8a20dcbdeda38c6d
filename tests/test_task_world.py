"""One task world, three embodiments: the same script and the same rules give the same task events."""

from __future__ import annotations

import numpy as np
import pytest

from tacumi_transfer.robots import load_robot
from tacumi_transfer.robots.placement import load_placement
from tacumi_transfer.sim import FrankaPair, HumanHands, TaskRules, TaskWorld, TeleoperatedFrankaPair
from tacumi_transfer.sim.board import LayoutRanges, sample_board_layout
from tacumi_transfer.sim.handheld import HandheldConfig, run_task
from tacumi_transfer.sim.motion import look_down_pose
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
    for name, (_, world, recorder) in by_hand_and_by_robot.items():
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
        assert event.distance_m > TaskRules().jaw.open_width_m
        assert not world.is_grasped("left")


def test_the_jaw_volume_is_the_gap_between_the_open_finger_pads_as_pybullet_places_them():
    # Independent of Pinocchio: PyBullet loads the same URDF, opens the fingers to their limits,
    # and the pads' boxes come from its own collision-shape data and link frames.
    import pybullet
    from pybullet_utils import bullet_client

    from tacumi_transfer.robots import default_gripper

    jaw = TaskRules().jaw
    bc = bullet_client.BulletClient(pybullet.DIRECT)
    try:
        body = bc.loadURDF(str(default_gripper().urdf_path), useFixedBase=True)
        links = {bc.getJointInfo(body, j)[12].decode(): j for j in range(bc.getNumJoints(body))}
        for j in range(bc.getNumJoints(body)):
            info = bc.getJointInfo(body, j)
            if info[2] == pybullet.JOINT_PRISMATIC:
                bc.resetJointState(body, j, info[9])  # upper limit: fully open
        tcp = bc.getLinkState(body, links["tcp"], computeForwardKinematics=1)
        R_tcp, p_tcp = np.array(bc.getMatrixFromQuaternion(tcp[5])).reshape(3, 3), np.array(tcp[4])
        bounds = {}
        for finger in ("finger_left", "finger_right"):
            (shape,) = bc.getCollisionShapeData(body, links[finger])
            state = bc.getLinkState(body, links[finger], computeForwardKinematics=1)
            R_com, p_com = np.array(bc.getMatrixFromQuaternion(state[1])).reshape(3, 3), np.array(state[0])
            R_loc = np.array(bc.getMatrixFromQuaternion(shape[6])).reshape(3, 3)
            half = np.array(shape[3]) / 2
            corners = [p_com + R_com @ (np.array(shape[5]) + R_loc @ (half * s))
                       for s in np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T]
            in_tcp = (np.array(corners) - p_tcp) @ R_tcp
            bounds[finger] = (in_tcp.min(axis=0), in_tcp.max(axis=0))
    finally:
        bc.disconnect()
    (lo_l, hi_l), (lo_r, hi_r) = bounds["finger_left"], bounds["finger_right"]
    assert jaw.open_width_m == pytest.approx(lo_l[0] - hi_r[0], abs=1e-6)  # PyBullet: single precision
    assert jaw.pad_y_m == pytest.approx((max(lo_l[1], lo_r[1]), min(hi_l[1], hi_r[1])), abs=1e-6)
    assert jaw.pad_z_m == pytest.approx((max(lo_l[2], lo_r[2]), min(hi_l[2], hi_r[2])), abs=1e-6)
    assert jaw.open_width_m == pytest.approx(0.08)  # the handheld script's open width (gripper_width stream)


def _close_left_jaw_at(layout, offset_tcp, yaw_turn=0.0):
    """A kinematic left hand looking down at the cable's mid-link, its TCP placed so the cable's
    point lies at ``offset_tcp`` (m, TCP frame; or a function of the cable's direction in that frame);
    returns the world after the close, and whether it caught."""
    world = TaskWorld(layout, HumanHands())
    link = layout.n_links // 2
    p, d = world.cable.link_point(link, 0.5), world.cable.link_direction(link)
    T = look_down_pose(p, float(np.arctan2(d[1], d[0])) + yaw_turn)
    offset = offset_tcp(T[:3, :3].T @ d) if callable(offset_tcp) else np.asarray(offset_tcp)
    T[:3, 3] = p - T[:3, :3] @ offset
    away = look_down_pose(p + [0.0, 0.3, 0.3], 0.0)
    for _ in range(2):
        world.step({"left": T, "right": away})
    return world, world.close_jaw("left")


def test_a_jaw_catches_a_cable_25_mm_off_centre_along_its_closing_axis_and_centres_it(layout):
    # Regression: a 15-mm sphere around the TCP missed such a grasp in replays (16-17 mm off along
    # x), where the open pads (80 mm apart) push the cable onto their centre plane.
    world, caught = _close_left_jaw_at(layout, [0.025, 0.0, 0.0])
    with world:
        assert caught
        T = world.T_world_tcp("left")
        for _ in range(int(1.5 * TaskRules().jaw_centering_s * world.physics_rate_hz)):
            world.step({"left": T, "right": look_down_pose(T[:3, 3] + [0.0, 0.3, 0.3], 0.0)})
        grasp = world.cable.grasps["left"]
        held = T[:3, :3].T @ (world.cable.link_point(grasp.link, grasp.fraction) - T[:3, 3])
        assert abs(held[0]) < 0.002


def test_a_jaw_catches_a_slanted_cable_where_it_crosses_between_the_pads_though_its_nearest_point_is_beside(layout):
    # Regression (seed 3000, demo 21): the cable crossed the jaw at 50 deg, its point nearest the TCP lay
    # 13 mm along y, just beside the 25-mm pads, and the nearest-point rule called the grasp missed.
    def across(u):  # 20 mm off, perpendicular to the cable, on the side of +y
        n = np.cross([0.0, 0.0, 1.0], u)
        return 0.02 * n / np.linalg.norm(n) * np.sign(n[1])

    world, caught = _close_left_jaw_at(layout, across, yaw_turn=np.radians(50.0))
    with world:
        T = world.T_world_tcp("left")
        assert caught
        event = world.events[-1]
        assert event.point_tcp_m[1] > TaskRules().jaw.pad_y_m[1] and event.distance_m == pytest.approx(0.02, abs=0.002)
        grasp = world.cable.grasps["left"]
        held = T[:3, :3].T @ (world.cable.link_point(grasp.link, grasp.fraction) - T[:3, 3])
        assert TaskRules().jaw.catches(held, layout.cable_radius)


def test_a_jaw_closing_beside_the_cable_catches_nothing_though_it_is_14_mm_away(layout):
    # The cable runs along the closing axis, 14 mm beside the 25-mm-wide pads: they close past it.
    world, caught = _close_left_jaw_at(layout, [0.0, 0.014, 0.0], yaw_turn=np.pi / 2)
    with world:
        assert not caught
        assert world.events[-1].distance_m == pytest.approx(0.014, abs=0.001)
        assert world.events[-1].point_tcp_m == pytest.approx((0.0, 0.014, 0.0), abs=0.001)


def test_a_jaw_catches_a_cable_inside_its_fingers_but_not_beyond_their_tips(layout):
    jaw = TaskRules().jaw
    for z, expected in ((jaw.pad_z_m[1] - 0.003, True), (jaw.pad_z_m[1] + 0.003, False), (-0.03, True)):
        world, caught = _close_left_jaw_at(layout, [0.0, 0.0, z])
        world.close()
        assert caught == expected, z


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
