"""Kinematic mapping: IK accuracy, strict joint limits, unreachable reporting, FK against PyBullet."""

from __future__ import annotations

import numpy as np
import pybullet
import pytest

from tacumi_transfer.calibration.board import register_board
from tacumi_transfer.errors import DegenerateMotionError
from tacumi_transfer.robots import load_robot
from tacumi_transfer.robots.collision import arms_collide, build_collision_model
from tacumi_transfer.robots.ik import IkOptions, IkSolver
from tacumi_transfer.robots.placement import base_pose
from tacumi_transfer.sim.board import BOARD_FIDUCIALS, default_T_vive_world

Q_HOME = load_robot("panda").q_home
FLANGE = load_robot("panda").flange


@pytest.fixture(scope="module")
def arm():
    return load_robot("panda")


def _smooth_joint_path(arm, n=600, seed=0):
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 20, n)
    freqs = rng.uniform(0.05, 0.2, 7)
    Q = Q_HOME + 0.6 * np.sin(np.outer(t, freqs) + rng.uniform(0, 1, 7))
    return np.clip(Q, arm.q_min + 0.05, arm.q_max - 0.05)


def test_ik_residual_within_0_1_mm_and_0_05_deg_on_reachable_paths(arm):
    Q = _smooth_joint_path(arm)
    result = IkSolver(arm).solve_trajectory(arm.fk_many(Q), Q[0])
    assert result.reached.all()
    assert result.position_residual_m.max() <= 1e-4
    assert np.degrees(result.rotation_residual_rad.max()) <= 0.05
    assert len(result.jumps) == 0


def test_ik_never_leaves_the_joint_limits(arm):
    opt = IkOptions()
    Q = _smooth_joint_path(arm, seed=1)
    Q[:, 3] = np.linspace(-2.0, -0.02, len(Q))  # joint 4 driven past its upper limit (-0.0698)
    result = IkSolver(arm, opt).solve_trajectory(arm.fk_many(Q), Q[0])
    assert (result.q >= arm.q_min + opt.limit_margin_rad - 1e-12).all()
    assert (result.q <= arm.q_max - opt.limit_margin_rad + 1e-12).all()


def test_unreachable_targets_are_reported_not_clipped(arm):
    T = arm.fk_many(_smooth_joint_path(arm, n=50, seed=2))
    T[20:30, :3, 3] += np.array([1.5, 0.0, 0.0])  # 1.5 m beyond reach
    result = IkSolver(arm).solve_trajectory(T, Q_HOME)
    assert not result.reached[20:30].any()
    assert (result.position_residual_m[20:30] > 0.3).all()
    assert result.reached[:20].all() and result.reached[35:].all()


def test_pinocchio_fk_agrees_with_pybullet_for_the_same_urdf(arm):
    client = pybullet.connect(pybullet.DIRECT)
    try:
        pybullet.setAdditionalSearchPath(str(arm.package_dir), physicsClientId=client)
        robot = pybullet.loadURDF(str(arm.urdf_path), useFixedBase=True, physicsClientId=client)
        names = [pybullet.getJointInfo(robot, i, physicsClientId=client)[1].decode()
                 for i in range(pybullet.getNumJoints(robot, physicsClientId=client))]
        link8 = [pybullet.getJointInfo(robot, i, physicsClientId=client)[12].decode() for i in range(len(names))].index(
            FLANGE
        )
        rng = np.random.default_rng(3)
        for _ in range(20):
            q = rng.uniform(arm.q_min, arm.q_max)
            for j in range(7):
                pybullet.resetJointState(robot, names.index(f"panda_joint{j + 1}"), q[j], physicsClientId=client)
            state = pybullet.getLinkState(robot, link8, computeForwardKinematics=1, physicsClientId=client)
            R = np.array(pybullet.getMatrixFromQuaternion(state[5])).reshape(3, 3)
            T = arm.fk(q, arm.flange_id)
            np.testing.assert_allclose(T[:3, 3], state[4], atol=1e-6)
            np.testing.assert_allclose(T[:3, :3], R, atol=1e-6)
    finally:
        pybullet.disconnect(client)


def test_manipulability_drops_at_a_singularity(arm):
    q_sing = Q_HOME.copy()
    q_sing[3] = -0.0698 - 1e-4  # elbow stretched: near the boundary singularity
    q_sing[5] = 0.0
    assert arm.manipulability(q_sing) < 0.5 * arm.manipulability(Q_HOME)


def test_arms_placed_apart_do_not_collide_and_overlapping_ones_do(arm):
    c = build_collision_model(arm)
    assert not c.self_collision(Q_HOME)
    assert not arms_collide(
        c, Q_HOME, base_pose([0, 0.6, 0], -np.pi / 2), c, Q_HOME, base_pose([0, -0.6, 0], np.pi / 2)
    )
    assert arms_collide(c, Q_HOME, base_pose([0, 0, 0], 0.0), c, Q_HOME, base_pose([0.05, 0, 0], 0.0))


def test_board_registration_is_exact_without_noise():
    T = default_T_vive_world()
    vive = BOARD_FIDUCIALS @ T[:3, :3].T + T[:3, 3]
    reg = register_board(BOARD_FIDUCIALS, vive)
    np.testing.assert_allclose(reg.T_vive_world, T, atol=1e-10)


def test_board_registration_refuses_collinear_points():
    pts = np.array([[0, 0, 0], [0.1, 0, 0], [0.2, 0, 0.0]])
    with pytest.raises(DegenerateMotionError, match="line"):
        register_board(pts, pts)
