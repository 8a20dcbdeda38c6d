"""The simulated Franka cell: forward kinematics, the wrist F/T conversion, grasps and the replay driver."""

from __future__ import annotations

import numpy as np
import pybullet
import pytest
from helpers import held_cable_wrench_two_ways
from pybullet_utils import bullet_client

from tacumi_transfer.episode import validate_episode, write_episode
from tacumi_transfer.episode.model import Episode, EpisodeMetadata, Labels, Stream, TriggerInterval
from tacumi_transfer.episode.stages import Retimed, SkillRecord
from tacumi_transfer.replay import (
    ReplayConfig,
    external_wrench_robot,
    gripper_events,
    replay_retimed,
    robot_tool_payload,
)
from tacumi_transfer.robots import load_robot, robots_dir
from tacumi_transfer.robots.ik import IkSolver
from tacumi_transfer.robots.placement import load_placement
from tacumi_transfer.sim import FrankaPair, RecorderConfig, SensorRecorder, SimFranka, TaskWorld
from tacumi_transfer.sim.board import layout_to_dict, sample_board_layout
from tacumi_transfer.wrench import point_force_wrench

Q_HOME = load_robot("panda").q_home


@pytest.fixture(scope="module")
def layout():
    return sample_board_layout(np.random.default_rng(3))


def _bare_client():
    bc = bullet_client.BulletClient(pybullet.DIRECT)
    bc.setGravity(0, 0, -9.81)
    bc.setTimeStep(1 / 240)
    return bc


def test_pybullet_tcp_matches_pinocchio_forward_kinematics():
    arm = load_robot("panda")
    bc = _bare_client()
    T_world_base = load_placement()["left"]
    robot = SimFranka.load(bc, T_world_base, Q_HOME)
    rng = np.random.default_rng(0)
    for _ in range(5):
        q = rng.uniform(arm.q_min, arm.q_max)
        robot.reset(q)
        assert np.allclose(robot.T_world_link("tcp"), T_world_base @ arm.fk(q), atol=1e-6)
        assert np.allclose(robot.T_world_link("handle"), T_world_base @ arm.fk(q, arm.flange_id), atol=1e-6)
    bc.disconnect()


def test_tool_payload_is_the_whole_gripper_from_the_urdf():
    import xml.etree.ElementTree as ET

    masses = [float(m.get("value")) for m in ET.parse(robots_dir() / "tacumi_gripper.urdf").getroot().iter("mass")]
    assert robot_tool_payload().mass == pytest.approx(sum(masses), abs=1e-9)


def _held_still(bc, robot, steps, push=None, point_tcp=(0.0, 0.0, 0.0)):
    point_tcp = np.asarray(point_tcp, dtype=float)
    readings, poses = [], []
    for _ in range(steps):
        robot.command(Q_HOME, np.zeros(7))
        if push is not None:
            T = robot.T_world_link("tcp")
            point = T[:3, :3] @ point_tcp + T[:3, 3]
            bc.applyExternalForce(
                robot.body, robot.link_index["tcp"], push.tolist(), point.tolist(), pybullet.WORLD_FRAME
            )
        bc.stepSimulation()
        readings.append(-robot.ft_reaction())
        poses.append(robot.T_world_link("handle"))
    return np.array(readings), np.array(poses)


@pytest.mark.parametrize("point_tcp", [np.zeros(3), np.array([0.02, -0.01, 0.0])])
def test_a_known_push_on_the_fingertip_reads_as_that_push_in_the_wrist_frame(point_tcp):
    bc = _bare_client()
    robot = SimFranka.load(bc, load_placement()["right"], Q_HOME)
    _held_still(bc, robot, 240)
    push = np.array([2.0, -3.0, 5.0])
    readings, poses = _held_still(bc, robot, 120, push, point_tcp)
    external = external_wrench_robot(readings, poses, 1 / 240)[-1]
    T_R_world = np.linalg.inv(poses[-1])
    T_R_tcp = T_R_world @ robot.T_world_link("tcp")
    expected = point_force_wrench(T_R_world[:3, :3] @ push, T_R_tcp[:3, :3] @ point_tcp + T_R_tcp[:3, 3])
    assert np.allclose(external[:3], expected[:3], atol=0.02)
    assert np.allclose(external[3:], expected[3:], atol=0.002)
    bc.disconnect()


def test_tare_removes_the_tool_weight_in_every_posture():
    bc = _bare_client()
    robot = SimFranka.load(bc, load_placement()["right"], Q_HOME)
    rng = np.random.default_rng(1)
    arm = load_robot("panda")
    for _ in range(3):
        q = np.clip(Q_HOME + rng.normal(0, 0.4, 7), arm.q_min + 0.1, arm.q_max - 0.1)
        robot.reset(q)
        for _ in range(120):
            robot.command(q, np.zeros(7))
            bc.stepSimulation()
        readings, poses = [], []
        for _ in range(10):
            robot.command(q, np.zeros(7))
            bc.stepSimulation()
            readings.append(-robot.ft_reaction())
            poses.append(robot.T_world_link("handle"))
        raw = np.array(readings)
        assert np.linalg.norm(raw[-1, :3]) > 10.0  # the 1.16 kg gripper hangs on the sensor ...
        assert np.abs(external_wrench_robot(raw, np.array(poses), 1 / 240)[5]).max() < 0.02  # ... and is tared off
    bc.disconnect()


def test_wrist_wrench_equals_the_grasp_constraint_force_while_lifting_the_cable(layout):
    """Two independent readings of the same force: the F/T joint after tare and the grasp constraints."""
    arm = load_robot("panda")
    ik = IkSolver(arm)
    bases = load_placement()
    body = FrankaPair(bases, {a: Q_HOME for a in bases})
    with TaskWorld(layout, body) as world:
        recorder = SensorRecorder(world, RecorderConfig(), np.random.default_rng(0))

        def step(command):
            world.step(command)
            recorder.record()

        end = world.cable.cable_points()[-2] * 0.2 + world.cable.cable_points()[-1] * 0.8
        T_target = np.eye(4)
        T_target[:3, :3] = np.diag([1.0, -1.0, -1.0])
        T_target[:3, 3] = end
        T_base = np.linalg.inv(bases["right"])
        q_grasp = ik.solve(T_base @ T_target, Q_HOME)[0]
        lifted = T_target.copy()
        lifted[2, 3] += 0.08
        q_lift = ik.solve(T_base @ lifted, q_grasp)[0]
        body.arms["right"].reset(q_grasp)
        hold = {"left": (Q_HOME, np.zeros(7))}
        for _ in range(60):
            step(hold | {"right": (q_grasp, np.zeros(7))})
        assert world.close_jaw("right")
        for s in np.linspace(0, 1, 480):
            q = q_grasp + (3 * s ** 2 - 2 * s ** 3) * (q_lift - q_grasp)
            step(hold | {"right": (q, np.zeros(7))})
        grasp_wrench = []
        for _ in range(240):
            step(hold | {"right": (q_lift, np.zeros(7))})
            grasp_wrench.append(world.grasp_wrench_world("right"))
        external, cable_on_tool = held_cable_wrench_two_ways(recorder.robot, arm, bases["right"], grasp_wrench,
                                                             world.dt, last=120)
        assert np.linalg.norm(cable_on_tool[:, :3], axis=1).mean() > 0.1  # the lifted cable pulls down ...
        assert np.allclose(external.mean(axis=0), cable_on_tool.mean(axis=0), atol=0.03)  # ... and reads so


def _tiny_retimed(tmp_path, layout, robot="panda"):
    """A 3-s retimed episode: the right arm descends onto the cable end, locks, lifts; the left waits."""
    arm = load_robot(robot)
    ik = IkSolver(arm)
    bases = load_placement()
    from tacumi_transfer.sim.scene import CableWorld

    with CableWorld(layout) as world:
        end = world.cable_points()[-2] * 0.2 + world.cable_points()[-1] * 0.8
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T_base = np.linalg.inv(bases["right"])
    n = 3000
    t = np.arange(n) * 1e-3
    z = np.where(
        t < 1.0, 0.06 * (1 - (3 * t**2 - 2 * t**3)), np.where(t < 1.5, 0.0, 0.06 * np.clip(t - 1.5, 0, 1.5) / 1.5)
    )
    q_right, q = [], arm.q_home
    for zi in z:
        T[:3, 3] = end + [0, 0, zi]
        q = ik.solve(T_base @ T, q)[0]
        q_right.append(q)
    q_right = np.array(q_right)
    dq_right = np.gradient(q_right, 1e-3, axis=0)
    q_left = np.repeat(arm.q_home[None], n, 0)
    stage = Retimed(source="tiny", mapped="tiny_mapped", scene=layout_to_dict(layout), robot=robot,
                    T_world_base={a: T_.tolist() for a, T_ in bases.items()},
                    skills=[SkillRecord(class_id=0, demo_start=0.0, demo_end=3.0, robot_start=0.0, robot_end=3.0)])
    ep = Episode(EpisodeMetadata(platform="sim", task="cable_mounting", operator="test", calibration_ref="",
                                 episode_id="tiny_retimed", stage=stage))
    for a, (qa, dqa) in {"left": (q_left, np.zeros_like(q_left)), "right": (q_right, dq_right)}.items():
        ep.add(Stream(a, "joint_position", t, qa, 1000.0))
        ep.add(Stream(a, "joint_velocity", t, dqa, 1000.0))
        ep.add(Stream(a, "demo_time", t, t, 1000.0))
    frames = np.arange(0, 3.0, 0.06)
    ids = np.zeros(len(frames), dtype=np.int16)
    ep.labels = Labels(frames, ids, Labels.segments_from_frames(frames, ids),
                       {"right": [TriggerInterval(1.2, 1.25, 2)]})
    return write_episode(tmp_path / "tiny_retimed.h5", ep)


def test_replayed_episode_passes_validate_and_carries_the_events(tmp_path, layout):
    path = _tiny_retimed(tmp_path, layout)
    result, episode = replay_retimed(path, ReplayConfig())
    assert [(round(e.time, 3), e.arm, e.close) for e in result.events] == [(1.2, "right", True)]
    assert result.caught and result.caught[0][1:] == ("right", True)
    out = write_episode(tmp_path / "replayed.h5", episode)
    report = validate_episode(out)
    keys = {s.key for s in report.streams}
    assert {"right/ft_wrench", "right/flange_pose", "right/tcp_pose", "right/demo_time", "left/tactile_image"} <= keys
    assert episode.metadata.stage.stage == "replayed"


def test_gripper_events_follow_grasping_skills_and_lock_release_triggers():
    starts = [(0, 0.0), (1, 2.0), (2, 3.0), (4, 5.0), (0, 5.2)]
    skills = [SkillRecord(class_id=c, demo_start=0.0, demo_end=0.0, robot_start=t, robot_end=t) for c, t in starts]
    triggers = {"right": [TriggerInterval(0.5, 1.0, 1), TriggerInterval(1.0, 1.1, 2), TriggerInterval(4.0, 4.1, 3)]}
    events = [(e.time, e.arm, e.close) for e in gripper_events(skills, triggers)]
    assert events == [(1.0, "right", True), (2.0, "left", True), (4.0, "right", False), (5.0, "left", False)]


def test_replay_view_and_compare_cli(tmp_path, layout, capsys):
    import json

    from tacumi_transfer.cli.main import main

    retimed = _tiny_retimed(tmp_path, layout)
    out = tmp_path / "cli_replayed.h5"
    assert main(["replay", str(retimed), "--out", str(out), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["grasps"][0]["caught"] and report["robot_s"] == pytest.approx(2.999, abs=0.01)
    page = tmp_path / "view.html"
    assert main(["view", str(out), "--export", str(page), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["bytes"] < 5e6 and "<html" in page.read_text()[:2000].lower()
    # A handheld episode is not a retimed one, and compare needs all three calibrations: one-line user errors.
    assert main(["replay", str(out), "--out", str(tmp_path / "x.h5")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not a retimed episode" in err[0] and str(out) in err[0]
    assert main(["compare", str(retimed), str(out)]) == 2
    assert "--calibration needs" in capsys.readouterr().err
    assert not (tmp_path / "x.h5").exists()


def test_a_nudged_replay_moves_the_bases_and_the_floor_of_a_replay_against_itself_is_zero(tmp_path, layout):
    from tacumi_transfer.compare.api import repeatability_floor

    retimed = _tiny_retimed(tmp_path, layout)
    plain = write_episode(tmp_path / "plain.h5", replay_retimed(retimed, ReplayConfig())[1])
    nudged_episode = replay_retimed(retimed, ReplayConfig(nudge_m=10e-6))[1]
    nudged = write_episode(tmp_path / "nudged.h5", nudged_episode)
    shift = np.asarray(nudged_episode.metadata.stage.T_world_base["right"]) - np.asarray(load_placement()["right"])
    np.testing.assert_allclose(shift[:3, 3], [10e-6, 0.0, 0.0], atol=1e-12)
    assert repeatability_floor(plain, plain).overall.force_nrmse == 0.0
    floor = repeatability_floor(plain, nudged)
    # Lifting a cable end is not a chaotic contact: 10 um moves its wrench by a tiny fraction of its range.
    assert 0.0 <= floor.overall.force_nrmse < 0.05


def test_replay_accepts_an_in_memory_episode_and_gives_the_same_robot_motion(tmp_path, layout):
    from tacumi_transfer.episode import read_episode

    path = _tiny_retimed(tmp_path, layout)
    from_file = replay_retimed(path, ReplayConfig(), max_robot_s=0.5)[1]
    from_memory = replay_retimed(read_episode(path), ReplayConfig(), max_robot_s=0.5)[1]
    np.testing.assert_array_equal(from_file.stream("right/joint_position").data,
                                  from_memory.stream("right/joint_position").data)
    assert from_memory.metadata.stage.retimed.startswith("<memory:")


def _with_stage_json(path, edit):
    import json

    import h5py

    with h5py.File(path, "r+") as f:
        doc = json.loads(f["metadata"].attrs["stage"])
        edit(doc)
        f["metadata"].attrs["stage"] = json.dumps(doc)
    return path


@pytest.mark.parametrize("edit, field", [
    (lambda d: d["skills"][0].pop("robot_end"), "skills.0.robot_end"),
    (lambda d: d["T_world_base"]["left"][0].__setitem__(0, 3.0), "T_world_base.left"),
    (lambda d: d.__setitem__("stage", "exploded"), "stage"),
])
def test_a_corrupt_stage_record_is_refused_in_one_line_naming_the_file_and_the_field(tmp_path, layout, capsys, edit,
                                                                                     field):
    from tacumi_transfer.cli.main import main

    path = _with_stage_json(_tiny_retimed(tmp_path, layout), edit)
    assert main(["replay", str(path), "--out", str(tmp_path / "out.h5")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(path) in err[0] and field in err[0], err
    assert not (tmp_path / "out.h5").exists()
