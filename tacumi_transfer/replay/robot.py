"""A simulated Franka Panda with the TacUMI gripper at the flange, in a PyBullet client.

The URDF is assembled once per process: example-robot-data's ``panda.urdf``
without the Franka hand, mesh paths made absolute (so ``package://`` needs no
search path), and ``robots/tacumi_gripper.urdf`` bolted on at ``panda_link8``
through the fixed joint ``flange_to_handle``. That joint is the robot's wrist
F/T sensor {R} (``ft_sensor_robot`` = ``panda_link8`` = ``handle``): PyBullet's
joint force/torque sensor reports the wrench the flange applies to the gripper
subtree, in the handle's inertial frame; :meth:`SimFranka.ft_reaction` moves it
to {R}.

Control: PyBullet position motors with velocity feed-forward, one target per
1 kHz control step, forces capped at Franka's ``tau_max``. Position motors are
solved implicitly inside the constraint solver, so a stiff tracking loop stays
stable at 1 kHz without hand-tuned torque gains; the wrist F/T joint reaction
does not depend on how the joint torques were produced. Links without an
inertial get a tiny one (PyBullet would give them 1 kg).
"""

from __future__ import annotations

import tempfile
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..calibration.wrench_mapping import map_wrench
from ..sim.quiet import quiet_stdout

with quiet_stdout():
    import pybullet
from ..mapping.panda import load_panda
from ..robots import load_franka_limits, robots_dir

MOUNT_JOINT = "flange_to_handle"
ARM_JOINTS = tuple(f"panda_joint{i}" for i in range(1, 8))
FINGER_JOINTS = ("finger_left_joint", "finger_right_joint")
_DROPPED_LINKS = {"panda_hand", "panda_leftfinger", "panda_rightfinger", "panda_hand_tcp"}


def _add_tiny_inertial(link: ET.Element) -> None:
    inertial = ET.SubElement(link, "inertial")
    ET.SubElement(inertial, "origin", xyz="0 0 0")
    ET.SubElement(inertial, "mass", value="1e-5")
    ET.SubElement(inertial, "inertia", ixx="1e-9", iyy="1e-9", izz="1e-9", ixy="0", ixz="0", iyz="0")


def build_robot_urdf() -> str:
    """The Panda + TacUMI gripper URDF as text (see module docstring)."""
    arm = load_panda()
    panda = ET.parse(arm.urdf_path).getroot()
    for joint in list(panda.findall("joint")):
        if joint.find("child").get("link") in _DROPPED_LINKS:
            panda.remove(joint)
    for link in list(panda.findall("link")):
        if link.get("name") in _DROPPED_LINKS:
            panda.remove(link)
    for link in panda.findall("link"):
        # The camera renders the arm with its collision meshes: about 10x fewer triangles than the
        # visual meshes, and PyBullet's software renderer then costs less than the physics.
        for visual in link.findall("visual"):
            mesh = visual.find("geometry/mesh")
            if mesh is not None and "/meshes/visual/" in mesh.get("filename"):
                mesh.set("filename", mesh.get("filename").replace("/meshes/visual/", "/meshes/collision/")
                         .rsplit(".", 1)[0] + ".stl")
                for material in visual.findall("material"):
                    visual.remove(material)
                material = ET.SubElement(visual, "material", name="panda_white")
                ET.SubElement(material, "color", rgba="0.92 0.92 0.92 1")
    for mesh in panda.iter("mesh"):
        mesh.set("filename", mesh.get("filename").replace("package://", str(arm.package_dir) + "/"))
    gripper = ET.parse(robots_dir() / "tacumi_gripper.urdf").getroot()
    for joint in gripper.findall("joint"):
        if joint.get("name") in FINGER_JOINTS:
            # The jaws are rigid here (grasps are constraints): PyBullet's fixed-joint F/T reading
            # was off by up to 0.13 N / 0.04 Nm, posture-dependent, with motor-held prismatic fingers.
            joint.set("type", "fixed")
            for tag in ("axis", "limit"):
                for child in joint.findall(tag):
                    joint.remove(child)
    for element in gripper:
        panda.append(element)
    for link in panda.findall("link"):
        if link.find("inertial") is None:
            _add_tiny_inertial(link)
    mount = ET.SubElement(panda, "joint", name=MOUNT_JOINT, type="fixed")
    ET.SubElement(mount, "parent", link="panda_link8")
    ET.SubElement(mount, "child", link="handle")
    ET.SubElement(mount, "origin", xyz="0 0 0", rpy="0 0 0")
    return ET.tostring(panda, encoding="unicode")


@lru_cache(maxsize=1)
def robot_urdf_path() -> Path:
    """The assembled URDF, written once per process to a private temporary folder."""
    folder = Path(tempfile.mkdtemp(prefix="tacumi-robot-"))
    path = folder / "panda_tacumi.urdf"
    path.write_text(build_robot_urdf())
    return path


@dataclass
class SimFranka:
    """One Panda body in a bullet client, with joint indices resolved by name."""

    bc: object
    body: int
    arm_joints: list[int]
    ft_joint: int
    link_index: dict[str, int]
    tau_max: np.ndarray
    _T_handle_inertial: np.ndarray = None

    @classmethod
    def load(cls, bc, T_world_base: np.ndarray, q0: np.ndarray) -> "SimFranka":
        from scipy.spatial.transform import Rotation

        quat = Rotation.from_matrix(T_world_base[:3, :3]).as_quat().tolist()
        body = bc.loadURDF(str(robot_urdf_path()), T_world_base[:3, 3].tolist(), quat, useFixedBase=True,
                           flags=pybullet.URDF_USE_INERTIA_FROM_FILE)
        names, links = {}, {}
        for j in range(bc.getNumJoints(body)):
            info = bc.getJointInfo(body, j)
            names[info[1].decode()] = j
            links[info[12].decode()] = j
        robot = cls(bc, body, [names[n] for n in ARM_JOINTS], names[MOUNT_JOINT], links, load_franka_limits().tau_max)
        bc.enableJointForceTorqueSensor(body, robot.ft_joint, True)
        position, quat = bc.getDynamicsInfo(body, robot.ft_joint)[3:5]
        robot._T_handle_inertial = np.eye(4)
        robot._T_handle_inertial[:3, :3] = np.array(bc.getMatrixFromQuaternion(quat)).reshape(3, 3)
        robot._T_handle_inertial[:3, 3] = position
        for j in range(-1, bc.getNumJoints(body)):
            bc.changeDynamics(body, j, linearDamping=0.0, angularDamping=0.0)
        robot.reset(q0)
        return robot

    def reset(self, q: np.ndarray) -> None:
        for j, qj in zip(self.arm_joints, q):
            self.bc.resetJointState(self.body, j, float(qj), 0.0)
        self.command(q, np.zeros(7))

    def command(self, q: np.ndarray, dq: np.ndarray) -> None:
        """Position target ``q`` (rad) with velocity feed-forward ``dq`` (rad/s) for the next step."""
        self.bc.setJointMotorControlArray(self.body, self.arm_joints, pybullet.POSITION_CONTROL,
                                          targetPositions=list(q), targetVelocities=list(dq),
                                          forces=self.tau_max.tolist(), positionGains=[0.3] * 7,
                                          velocityGains=[1.0] * 7)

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

