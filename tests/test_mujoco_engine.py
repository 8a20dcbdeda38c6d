"""MuJoCo, the second engine behind the task world: the same scene, readings and rules as PyBullet's.

Each property is checked against an independent reference: Pinocchio's kinematics, the PyBullet
engine's reading of the same posture or scene, or the grasp constraint's own force.
"""

from __future__ import annotations

import json
import sys

import numpy as np
import pytest

pytest.importorskip("mujoco")

from helpers import held_cable_wrench_two_ways  # noqa: E402
from test_replay import _tiny_retimed  # noqa: E402  (the tests folder is on the path)

from tacumi_transfer.episode import validate_episode, write_episode  # noqa: E402
from tacumi_transfer.replay import (  # noqa: E402
    ReplayConfig,
    replay_retimed,
    robot_tool_payload,
)
from tacumi_transfer.robots import load_robot  # noqa: E402
from tacumi_transfer.robots.ik import IkSolver  # noqa: E402
from tacumi_transfer.robots.placement import load_placement  # noqa: E402
from tacumi_transfer.sim import RecorderConfig, SensorRecorder, TaskWorld  # noqa: E402
from tacumi_transfer.sim.board import LayoutRanges, sample_board_layout  # noqa: E402
from tacumi_transfer.sim.engines import franka_pair, human_hands  # noqa: E402
from tacumi_transfer.transforms import homogeneous  # noqa: E402

ARM = load_robot("panda")
Q_HOME = ARM.q_home
ZERO = np.zeros(7)


@pytest.fixture(scope="module")
def layout():
    return sample_board_layout(np.random.default_rng(3))


def _jaw_down(point) -> np.ndarray:
    """TCP pose with the jaw pointing down, closing across a cable that runs along world x."""
    return homogeneous(np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]]), np.asarray(point, float))


@pytest.mark.parametrize("robot", ["panda", "fr3"])
def test_mujoco_tcp_matches_pinocchio_forward_kinematics(layout, robot):
    arm = load_robot(robot)
    rng = np.random.default_rng(0)
    bases = load_placement()
    q = {a: rng.uniform(arm.q_min, arm.q_max) for a in bases}
    body = franka_pair("mujoco", bases, q, robot)
    with TaskWorld(layout, body, engine="mujoco"):
        for a in bases:
            np.testing.assert_allclose(body.T_world_tcp(a), bases[a] @ arm.fk(q[a]), atol=1e-6)


@pytest.mark.parametrize("robot", ["panda", "fr3"])
def test_mujoco_wrist_ft_reads_what_pybullet_reads_in_the_same_postures(layout, robot):
    """The tool's weight on the flange in {R}, static, three postures: both engines' sensors agree."""
    arm = load_robot(robot)
    rng = np.random.default_rng(1)
    bases = load_placement()
    postures = [arm.q_home] + [np.clip(arm.q_home + rng.uniform(-0.6, 0.6, 7), arm.q_min, arm.q_max)
                               for _ in range(2)]
    for q in postures:
        readings = {}
        for engine in ("pybullet", "mujoco"):
            body = franka_pair(engine, bases, {a: q for a in bases}, robot)
            with TaskWorld(layout, body, engine=engine) as world:
                for _ in range(240):
                    world.step({a: (q, ZERO) for a in bases})
                readings[engine] = body.robot_readings()["left"][3]
        np.testing.assert_allclose(readings["mujoco"][:3], readings["pybullet"][:3], atol=0.05)
        np.testing.assert_allclose(readings["mujoco"][3:], readings["pybullet"][3:], atol=0.005)
        weight = robot_tool_payload().mass * 9.81  # the gripper's weight, from its URDF
        assert np.linalg.norm(readings["mujoco"][:3]) == pytest.approx(weight, rel=0.01)


def _wrist_reading_on_the_full_model(body, arm: str = "right") -> np.ndarray:
    """The right wrist's reading as ``robot_readings`` takes it, by inverse dynamics on the world's own model."""
    import mujoco

    m, d = body.world.model, body.world.data
    full = mujoco.MjData(m)
    q, dq, eq_active = body._start
    full.qpos[:], full.qvel[:], full.eq_active[:] = q, 0.5 * (dq + d.qvel), eq_active
    full.qacc[:] = (d.qvel - dq) / body.world.time_step
    mujoco.mj_inverse(m, full)
    assert full.nefc > 60  # the cable's contacts and joint friction are in this one
    f, t = body._ft[arm]
    return -np.concatenate([full.sensordata[f:f + 3], full.sensordata[t:t + 3]])


def test_mujoco_wrist_wrench_equals_the_grasp_constraint_force_while_lifting_the_cable(layout):
    """Two independent readings of one force in MuJoCo: the F/T sensor after tare and the grasp constraints."""
    ik = IkSolver(ARM)
    bases = load_placement()
    T_base = np.linalg.inv(bases["right"])
    grasp = _jaw_down([0.6, 0.0, layout.cable_radius])
    lifted = grasp.copy()
    lifted[:3, 3] += [-0.1, 0.0, 0.1]  # slack all the way: the cable hangs from the jaw
    q_grasp = ik.solve(T_base @ grasp, Q_HOME)[0]
    q_lift = ik.solve(T_base @ lifted, q_grasp)[0]
    body = franka_pair("mujoco", bases, {"left": Q_HOME, "right": q_grasp})
    with TaskWorld(layout, body, engine="mujoco") as world:
        recorder = SensorRecorder(world, RecorderConfig(), np.random.default_rng(0))
        hold = {"left": (Q_HOME, ZERO)}
        for _ in range(60):
            world.step(hold | {"right": (q_grasp, ZERO)})
            recorder.record()
        assert world.close_jaw("right")
        grasp_wrench, lean_vs_full = [], []
        for k, s in enumerate(np.r_[np.linspace(0, 1, 480), np.ones(240)]):
            world.step(hold | {"right": (q_grasp + (3 * s ** 2 - 2 * s ** 3) * (q_lift - q_grasp), ZERO)})
            recorder.record()
            grasp_wrench.append(world.grasp_wrench_world("right"))
            if k % 40 == 0:
                lean_vs_full.append((body.robot_readings()["right"][3], _wrist_reading_on_the_full_model(body)))
        # The readings' inverse dynamics drops the cable's contacts and joint friction: the same numbers.
        for lean, full in lean_vs_full:
            np.testing.assert_allclose(lean, full, rtol=0, atol=1e-9)
        external, cable_on_tool = held_cable_wrench_two_ways(recorder.robot, ARM, bases["right"], grasp_wrench,
                                                             world.dt, last=120)
        assert np.linalg.norm(cable_on_tool[:, :3], axis=1).mean() > 0.1  # the lifted cable pulls down ...
        np.testing.assert_allclose(external.mean(axis=0), cable_on_tool.mean(axis=0), atol=0.03)


def test_mujoco_wrist_ft_tared_reads_no_contact_while_a_free_arm_swings(layout):
    """Regression: MuJoCo's sensors see the forward pass's explicit acceleration, the implicit integrator moves
    the joints with another, so the tared wrist kept the arm's 11-Hz servo ringing (0.13 N mean, 0.27 N p95
    after the comparison's 4-Hz low-pass in a replay holding nothing; up to 10 N in this swing). Read by
    inverse dynamics of each step at its mean velocity, the tared reading of this fast free swing stays within
    0.03 N after the low-pass, 0.4 N raw where the commanded jerk jumps (the tare's differences span two steps)."""
    from tacumi_transfer.replay import external_wrench_robot
    from tacumi_transfer.sync.resample import zero_phase_lowpass

    bases = load_placement()
    q_to = Q_HOME + np.array([0.5, -0.4, 0.5, 0.6, -0.6, 0.5, -0.8])
    body = franka_pair("mujoco", bases, {a: Q_HOME for a in bases})
    with TaskWorld(layout, body, engine="mujoco") as world:
        recorder = SensorRecorder(world, RecorderConfig(), np.random.default_rng(0))
        n = int(0.5 / world.dt)
        for k in range(n + 120):  # a 0.5-s minimum-jerk swing of every joint, then rest
            s = min(k / n, 1.0)
            q = Q_HOME + (10 * s ** 3 - 15 * s ** 4 + 6 * s ** 5) * (q_to - Q_HOME)
            dq = (30 * s ** 2 - 60 * s ** 3 + 30 * s ** 4) * (q_to - Q_HOME) / 0.5 * (s < 1.0)
            world.step({"left": (Q_HOME, ZERO), "right": (q, dq)})
            recorder.record()
    log = recorder.robot
    T_world_R = np.stack([bases["right"] @ ARM.fk(q, ARM.flange_id) for q in log.arrays("q", "right")])
    external = external_wrench_robot(log.arrays("ft_wrench", "right"), T_world_R, world.dt)[2:-2]
    raw = log.arrays("ft_wrench", "right")[2:-2]
    assert np.ptp(np.linalg.norm(raw[:, :3], axis=1)) > 1.0  # the swing does load the wrist dynamically
    low = np.linalg.norm(zero_phase_lowpass(external, 1 / world.dt, 4.0)[:, :3], axis=1)
    assert low.max() < 0.05
    assert np.linalg.norm(external[:, :3], axis=1).max() < 0.6
    assert np.all(np.diff(log.time) > 0) and log.time[0] == 0.0  # stamped at each step's start state


def _lift_with_hands(engine: str, layout, rate: float = 240.0) -> tuple[np.ndarray, np.ndarray]:
    """A hand closes on the cable 0.6 m from the anchor, lifts it 15 cm while drawing it 20 cm back, holds:
    the grasp force at rest (N, world) and the cable's polyline."""
    with TaskWorld(layout, human_hands(engine), physics_rate_hz=rate, engine=engine) as world:
        link, fraction = world.cable.link_at_arclength(0.6)
        p0 = world.cable.link_point(link, fraction)
        away = _jaw_down([0.9, 0.4, 0.3])
        world.step({"left": away, "right": _jaw_down(p0)})
        assert world.close_jaw("right")
        n, forces = int(2.5 * rate), []
        for i in range(n):
            s = min(1.0, (i + 1) / (1.5 * rate))
            world.step({"left": away, "right": _jaw_down(p0 + np.array([-0.2, 0, 0.15]) * s)})
            forces.append(world.grasp_wrench_world("right")[:3])
        return np.mean(forces[-int(0.5 * rate):], axis=0), world.cable.cable_points()


def test_a_cable_lifted_by_a_hand_pulls_on_it_as_in_pybullet(layout):
    f_mj, points = _lift_with_hands("mujoco", layout)
    f_pb, _ = _lift_with_hands("pybullet", layout)
    # The hand carries part of the cable's 0.59 N weight. How much depends on where the rest lies on the board, held
    # by friction (statically indeterminate): the engines agree within 4-13 % on two boards (bench_engine_cable).
    assert 0.1 < f_mj[2] < 0.59 and f_mj[2] == pytest.approx(f_pb[2], rel=0.2)
    assert np.abs(f_mj[:2]).max() < 0.02  # at rest: no sideways pull
    assert points[:, 2].min() > -1e-3  # nothing sank into the board


def test_a_grasp_pulled_past_its_force_cap_slips_in_mujoco(layout):
    with TaskWorld(layout, human_hands("mujoco"), engine="mujoco") as world:
        end = world.cable.cable_points()[-1] - [0.01, 0.0, 0.0]
        away = _jaw_down([0.9, 0.4, 0.3])
        world.step({"left": away, "right": _jaw_down(end)})
        assert world.close_jaw("right")
        for i in range(480):  # smoothly 5 cm along the cable's taut line, beyond its length
            s = min(1.0, i / 360)
            world.step({"left": away, "right": _jaw_down(end + [0.05 * s * s * (3 - 2 * s), 0, 0])})
        assert not world.is_grasped("right")
        (t, hand, force), = world.cable.slips
        assert hand == "right" and force > world.cable.grasp_max_force and 0 < t < 2.0
        assert np.isfinite(world.cable.data.qpos).all() and world.cable.cable_points()[:, 2].max() < 0.05


def test_a_mujoco_replay_catches_the_cable_and_records_its_engine(tmp_path, layout):
    path = _tiny_retimed(tmp_path, layout)
    result, episode = replay_retimed(path, ReplayConfig(engine="mujoco"))
    assert result.caught and result.caught[0][1:] == ("right", True)
    assert episode.metadata.stage.engine == "mujoco"
    out = write_episode(tmp_path / "replayed.h5", episode)
    keys = {st.key for st in validate_episode(out).streams}  # validation raises on a bad file
    assert {"right/ft_wrench", "right/joint_position", "right/tcp_pose"} <= keys
    # While it holds the lifted cable end the wrist feels the tool (about 11.6 N) and a little more.
    ft = episode.stream("right/ft_wrench").data
    assert np.isfinite(ft).all() and 11.0 < np.linalg.norm(ft[-100:, :3], axis=1).mean() < 13.0


@pytest.mark.parametrize("engine", ["pybullet", "mujoco"])
def test_an_fr3_retimed_file_replays_and_catches_the_cable(tmp_path, layout, engine):
    """Regression: the FR3's URDF names its meshes relative to its folder, and the assembled robot URDF kept
    them so: PyBullet refused the file ("cannot find 'meshes/link0_coll.stl'") and so did MuJoCo."""
    path = _tiny_retimed(tmp_path, layout, robot="fr3")
    result, episode = replay_retimed(path, ReplayConfig(engine=engine))
    assert result.caught and result.caught[0][1:] == ("right", True)
    assert episode.metadata.stage.robot == "fr3" and episode.metadata.stage.engine == engine
    # The lifted cable end hangs from the jaw: the wrist feels the tool's weight and a little more.
    ft = episode.stream("right/ft_wrench").data
    weight = robot_tool_payload().mass * 9.81
    assert np.linalg.norm(ft[-200:, :3], axis=1).mean() == pytest.approx(weight, rel=0.1)


def test_replay_cli_takes_the_engine_and_refuses_an_unknown_one(tmp_path, layout, capsys):
    from tacumi_transfer.cli.main import main

    retimed = _tiny_retimed(tmp_path, layout)
    assert main(["replay", str(retimed), "--out", str(tmp_path / "r.h5"), "--engine", "mujoco", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["grasps"][0]["caught"]
    assert main(["replay", str(retimed), "--out", str(tmp_path / "x.h5"), "--engine", "bullet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "invalid choice: 'bullet'" in err[0] and not (tmp_path / "x.h5").exists()
    with pytest.raises(Exception, match="engine must be one of pybullet, mujoco"):
        ReplayConfig(engine="bullet")


def test_a_handheld_demo_made_in_mujoco_mounts_the_cable_and_says_so(layout):
    from tacumi_transfer.sim.handheld import HandheldConfig, generate_handheld_episode

    one_clip = sample_board_layout(np.random.default_rng(11), LayoutRanges(clips=1))
    demo = generate_handheld_episode(11, HandheldConfig(render_camera=False, engine="mujoco"), one_clip)
    assert demo.metadata.stage.engine == "mujoco"
    events = demo.ground_truth["events"]
    assert events["kind"].split(",").count("clip") == 1 and events["ok"].all()


def test_the_mujoco_camera_sees_the_board_and_the_cable(layout):
    from tacumi_transfer.sim.sensors import CameraModel

    camera = CameraModel()
    with TaskWorld(layout, human_hands("mujoco"), engine="mujoco") as world:
        view = camera.matrices()
        image = world.cable.render(camera.width, camera.height, *view)
        cable_geoms = world.cable.model.geom_contype == 1
        world.cable.model.geom_rgba[cable_geoms, 3] = 0.0  # the same scene with the cable hidden
        without_cable = world.cable.render(camera.width, camera.height, *view)
    assert image.shape == (camera.height, camera.width, 3) and image.dtype == np.uint8
    lower = image[camera.height // 2:].reshape(-1, 3).astype(float)
    board = np.array([0.82, 0.75, 0.6]) * 255
    assert np.mean(np.linalg.norm(lower - board, axis=1) < 80) > 0.4  # the board fills the lower half ...
    changed = np.abs(image.astype(int) - without_cable.astype(int)).sum(axis=2) > 30
    rows = np.flatnonzero(changed.any(axis=1))
    assert changed.sum() >= 10 and rows.min() >= camera.height // 3  # ... and the cable lies across it


def test_without_mujoco_the_engine_names_its_extra(monkeypatch):
    from tacumi_transfer._extras import MissingExtraError

    monkeypatch.setitem(sys.modules, "mujoco", None)  # import mujoco now fails
    for module in ("tacumi_transfer.sim.mujoco_scene", "tacumi_transfer.sim.mujoco_bodies"):
        monkeypatch.delitem(sys.modules, module, raising=False)
    with pytest.raises(MissingExtraError, match=r"\[mujoco\]"):
        human_hands("mujoco").attach(None)  # type: ignore[arg-type]


def test_an_unstable_mujoco_simulation_is_refused_not_reset(layout, tmp_path, monkeypatch):
    from tacumi_transfer.errors import InputError

    monkeypatch.chdir(tmp_path)
    with TaskWorld(layout, human_hands("mujoco"), engine="mujoco") as world:
        world.cable.data.qvel[:] = 1e30  # what a blow-up looks like: MuJoCo would reset the state and go on
        with pytest.raises(InputError, match="went unstable"):
            world.cable.step()
    assert not list(tmp_path.iterdir())  # and no MUJOCO_LOG.TXT left in the working directory


def test_the_mujoco_teleoperated_pair_holds_its_commanded_tcp_poses(layout):
    from tacumi_transfer.sim.engines import teleoperated_franka_pair
    from tacumi_transfer.sim.script import home_tcp_poses

    start = home_tcp_poses()
    body = teleoperated_franka_pair("mujoco", load_placement(), start)
    with TaskWorld(layout, body, engine="mujoco") as world:
        for _ in range(100):
            world.step(start)
        for arm, T in start.items():
            assert np.linalg.norm(world.T_world_tcp(arm)[:3, 3] - T[:3, 3]) < 1e-4
