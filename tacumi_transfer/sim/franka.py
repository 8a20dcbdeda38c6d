"""Simulated Franka arms with the TacUMI gripper: one arm (:class:`SimFranka`) and the two-arm
embodiments of the task world (:class:`FrankaPair`, :class:`TeleoperatedFrankaPair`).

The arm's URDF (robot + gripper, :mod:`tacumi_transfer.robots.urdf`) has the fixed joint
``flange_to_handle`` as the wrist F/T sensor {R} (``handle`` = the flange): PyBullet's
joint force/torque sensor reports the wrench the flange applies to the gripper subtree,
in the handle's inertial frame; :meth:`SimFranka.ft_reaction` moves it to {R}.

Control: PyBullet position motors with velocity feed-forward, one target per control
step, forces capped at the robot's ``tau_max``. Position motors are solved implicitly
inside the constraint solver, so a stiff tracking loop stays stable at 1 kHz without
hand-tuned torque gains; the wrist F/T joint reaction does not depend on how the joint
torques were produced.

In the pair, robot-scene and robot-cable collisions are filtered out, as the handheld
generator models no hand geometry: the wrist F/T sees the cable through the grasp and
nothing else. The arms still collide with each other.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin

from ..conventions import HANDS
from ..robots import IkSolver, load_robot
from ..robots.urdf import MOUNT_JOINT, robot_urdf_path
from ..transforms import homogeneous, quat_xyzw_from_rotation, se3
from ..wrench import map_wrench
from .embodiment import Embodiment
from .quiet import quiet_stdout
from .scene import CableWorld

with quiet_stdout():
    import pybullet

ARMS = HANDS


@dataclass
class SimFranka:
    """One arm body in a bullet client, with joint indices resolved by name."""

    bc: Any
    """The arm's PyBullet client (``pybullet_utils.bullet_client.BulletClient``: no type information)."""
    body: int
    arm_joints: list[int]
    ft_joint: int
    link_index: dict[str, int]
    tau_max: np.ndarray
    _T_handle_inertial: pin.SE3 = None

    @classmethod
    def load(cls, bc, T_world_base: np.ndarray, q0: np.ndarray, robot: str = "panda") -> SimFranka:
        model = load_robot(robot)
        quat = quat_xyzw_from_rotation(T_world_base[:3, :3])
        body = bc.loadURDF(str(robot_urdf_path(robot)), T_world_base[:3, 3].tolist(), quat, useFixedBase=True,
                           flags=pybullet.URDF_USE_INERTIA_FROM_FILE)
        names, links = {}, {}
        for j in range(bc.getNumJoints(body)):
            info = bc.getJointInfo(body, j)
            names[info[1].decode()] = j
            links[info[12].decode()] = j
        sim = cls(bc, body, [names[n] for n in model.spec.arm_joints], names[MOUNT_JOINT], links,
                  model.limits.tau_max)
        bc.enableJointForceTorqueSensor(body, sim.ft_joint, True)
        position, quat = bc.getDynamicsInfo(body, sim.ft_joint)[3:5]
        # Held as an SE3: building one (an SVD re-orthonormalisation) at every step cost 5 % of a replay.
        sim._T_handle_inertial = se3(homogeneous(np.array(bc.getMatrixFromQuaternion(quat)).reshape(3, 3), position))
        for j in range(-1, bc.getNumJoints(body)):
            bc.changeDynamics(body, j, linearDamping=0.0, angularDamping=0.0)
        sim.reset(q0)
        return sim

    @property
    def dof(self) -> int:
        return len(self.arm_joints)

    def reset(self, q: np.ndarray) -> None:
        for j, qj in zip(self.arm_joints, q, strict=True):
            self.bc.resetJointState(self.body, j, float(qj), 0.0)
        self.command(q, np.zeros(self.dof))

    def command(self, q: np.ndarray, dq: np.ndarray) -> None:
        """Position target ``q`` (rad) with velocity feed-forward ``dq`` (rad/s) for the next step."""
        self.bc.setJointMotorControlArray(self.body, self.arm_joints, pybullet.POSITION_CONTROL,
                                          targetPositions=list(q), targetVelocities=list(dq),
                                          forces=self.tau_max.tolist(), positionGains=[0.3] * self.dof,
                                          velocityGains=[1.0] * self.dof)

    def joint_state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``q`` (rad), ``dq`` (rad/s), applied motor torque (Nm)."""
        states = self.bc.getJointStates(self.body, self.arm_joints)
        return (np.array([s[0] for s in states]), np.array([s[1] for s in states]),
                np.array([s[3] for s in states]))

    def ft_reaction(self) -> np.ndarray:
        """PyBullet's wrist reaction (flange on gripper) in {R} (``handle``), torque about {R}'s origin.

        PyBullet reports it in the child link's inertial (COM) frame (measured: the torque of a
        known push is about the handle's COM, 15 mm up), so it is moved to the link frame here.
        """
        raw = np.asarray(self.bc.getJointState(self.body, self.ft_joint)[2], dtype=np.float64)
        return map_wrench(self._T_handle_inertial, raw)

    def T_world_link(self, link: str) -> np.ndarray:
        """Pose of a URDF link frame (not its inertial frame) in the world."""
        state = self.bc.getLinkState(self.body, self.link_index[link], computeForwardKinematics=1)
        T = np.eye(4)
        T[:3, :3] = np.array(self.bc.getMatrixFromQuaternion(state[5])).reshape(3, 3)
        T[:3, 3] = state[4]
        return T


class FrankaPair(Embodiment):
    """Two arms at ``T_world_base`` starting at ``q0``; command ``{arm: (q, dq)}`` joint targets."""

    has_geometry = True
    world: CableWorld
    """Set by :meth:`attach`."""

    def __init__(self, T_world_base: dict[str, np.ndarray], q0: dict[str, np.ndarray], robot: str = "panda") -> None:
        self.robot = robot
        self.T_world_base = {a: np.asarray(T, dtype=float) for a, T in T_world_base.items()}
        self.q0 = {a: np.asarray(q, dtype=float) for a, q in q0.items()}
        self.arms: dict[str, SimFranka] = {}

    def attach(self, world: CableWorld) -> None:
        self.world = world
        bc = world.bc
        self.arms = {a: SimFranka.load(bc, self.T_world_base[a], self.q0[a], self.robot) for a in ARMS}
        scene = [(world.cable, range(-1, world.layout.n_links)), (world.board, [-1])]
        scene += [(c, (-1, 0, 1)) for c in world.clip_bodies]
        for arm in self.arms.values():
            for link in range(-1, bc.getNumJoints(arm.body)):
                for body, body_links in scene:
                    for body_link in body_links:
                        bc.setCollisionFilterPair(arm.body, body, link, body_link, 0)

    def T_world_tcp(self, hand: str) -> np.ndarray:
        return self.arms[hand].T_world_link("tcp")

    def holder(self, hand: str) -> tuple[int, int]:
        arm = self.arms[hand]
        return arm.body, arm.link_index["tcp"]

    def apply(self, command: dict) -> None:
        """``command``: ``{arm: (q, dq)}`` joint targets (rad, rad/s)."""
        for arm, (q, dq) in command.items():
            self.arms[arm].command(q, dq)

    def arm_contact(self) -> tuple[float, list[str]]:
        """Total normal force (N) the two arms press on each other after the last step, and the touching
        links (``left/<link name>``): the arms' volume, which the handheld demo does not have."""
        left, right = self.arms["left"], self.arms["right"]
        points = self.world.bc.getContactPoints(bodyA=left.body, bodyB=right.body)
        if not points:
            return 0.0, []
        names = {a: {i: n for n, i in arm.link_index.items()} for a, arm in self.arms.items()}
        links = sorted({f"left/{names['left'].get(c[3], c[3])}" for c in points}
                       | {f"right/{names['right'].get(c[4], c[4])}" for c in points})
        return float(sum(c[9] for c in points)), links

    def robot_readings(self):
        out = {}
        for name, arm in self.arms.items():
            q, dq, tau = arm.joint_state()
            # The sensor reads what the tool puts on the flange: the opposite of PyBullet's reaction.
            out[name] = (q, dq, tau, -arm.ft_reaction())
        return out


class PoseCommand:
    """TCP poses ``{arm: T_world_tcp}`` to joint targets, as a haptic teleoperation system does:
    warm-started IK (the mapping's solver) each step, with the finite-difference velocity as
    feed-forward. One per teleoperated pair, whichever engine runs it."""

    def __init__(self, T_world_base: dict[str, np.ndarray], start: dict[str, np.ndarray], robot: str = "panda") -> None:
        model = load_robot(robot)
        self.ik = IkSolver(model)
        self.T_base_world = {a: np.linalg.inv(T) for a, T in T_world_base.items()}
        self.q0 = {a: self.ik.solve(self.T_base_world[a] @ start[a], model.q_home)[0] for a in ARMS}
        """The joints at the start poses."""
        self.q_cmd = dict(self.q0)

    def targets(self, command: dict[str, np.ndarray], dt: float) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """``{arm: (q, dq)}`` for the next step of ``dt`` seconds."""
        out = {}
        for a in ARMS:
            q = self.ik.solve(self.T_base_world[a] @ command[a], self.q_cmd[a])[0]
            out[a] = (q, (q - self.q_cmd[a]) / dt)
            self.q_cmd[a] = q
        return out


class TeleoperatedFrankaPair(FrankaPair):
    """The pair commanded by TCP poses (``{arm: T_world_tcp}``) through a :class:`PoseCommand`."""

    def __init__(self, T_world_base: dict[str, np.ndarray], start: dict[str, np.ndarray], robot: str = "panda") -> None:
        self.pose = PoseCommand(T_world_base, start, robot)
        super().__init__(T_world_base, self.pose.q0, robot)

    def apply(self, command: dict[str, np.ndarray]) -> None:
        super().apply(self.pose.targets(command, self.world.time_step))
