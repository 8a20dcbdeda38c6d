"""The Panda arm with the TacUMI gripper's TCP, from example-robot-data (Pinocchio).

The model is reduced to the 7 arm joints (fingers locked); a ``tcp`` frame is
added at ``panda_link8 @ T_flange_tcp`` from the gripper URDF (the gripper's
handle is flange-shaped, so it bolts on at ``panda_link8``). Collision geometry
(coal) comes from example-robot-data's collision URDF and SRDF.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
import pinocchio as pin

from ..robots import JointLimits, default_gripper, load_franka_limits

FLANGE = "panda_link8"
TCP = "tcp"
Q_HOME = np.array([0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.8])


def _erd_paths() -> tuple[Path, Path, Path]:
    import example_robot_data

    robots = Path(example_robot_data.getModelPath("panda_description/urdf/panda.urdf"))
    desc = robots / "panda_description"
    return desc / "urdf" / "panda.urdf", desc / "srdf" / "panda.srdf", robots.parent.parent  # share/ resolves package://


@dataclass
class PandaArm:
    """7-DoF Panda with a ``tcp`` frame; ``q_min``/``q_max`` are the FCI limits."""

    model: pin.Model
    data: pin.Data
    tcp_id: int
    flange_id: int
    limits: JointLimits
    urdf_path: Path
    srdf_path: Path
    package_dir: Path

    @property
    def q_min(self) -> np.ndarray:
        return self.limits.q_min

    @property
    def q_max(self) -> np.ndarray:
        return self.limits.q_max

    def fk(self, q: np.ndarray, frame: int | None = None) -> np.ndarray:
        """``T_base_frame`` (4x4) of the TCP (default) or another frame id."""
        pin.framesForwardKinematics(self.model, self.data, q)
        return self.data.oMf[self.tcp_id if frame is None else frame].homogeneous.copy()

    def fk_many(self, Q: np.ndarray) -> np.ndarray:
        return np.stack([self.fk(q) for q in Q])

    def manipulability(self, q: np.ndarray) -> float:
        """Yoshikawa measure ``sqrt(det(J J^T))`` of the TCP Jacobian (local frame)."""
        J = pin.computeFrameJacobian(self.model, self.data, q, self.tcp_id, pin.LOCAL)
        return float(np.sqrt(max(np.linalg.det(J @ J.T), 0.0)))

    def collision_model(self) -> pin.GeometryModel:
        geom = pin.buildGeomFromUrdf(self._full_model, str(self.urdf_path), pin.COLLISION,
                                     package_dirs=[str(self.package_dir)])
        geom.addAllCollisionPairs()
        pin.removeCollisionPairs(self._full_model, geom, str(self.srdf_path))
        return geom

    _full_model: pin.Model = None  # the unreduced model the collision geometry is built on


@lru_cache(maxsize=1)
def load_panda() -> PandaArm:
    """The Panda from example-robot-data, reduced to the arm, with the gripper TCP."""
    urdf, srdf, package_dir = _erd_paths()
    full = pin.buildModelFromUrdf(str(urdf))
    finger_joints = [full.getJointId(n) for n in ("panda_finger_joint1", "panda_finger_joint2")]
    model = pin.buildReducedModel(full, finger_joints, pin.neutral(full))
    flange_id = model.getFrameId(FLANGE)
    flange = model.frames[flange_id]
    T_flange_tcp = pin.SE3(default_gripper().T("handle", "tcp"))
    model.addFrame(pin.Frame(TCP, flange.parentJoint, flange_id, flange.placement * T_flange_tcp, pin.OP_FRAME))
    arm = PandaArm(model, model.createData(), model.getFrameId(TCP), flange_id, load_franka_limits(), urdf, srdf,
                   package_dir)
    arm._full_model = full
    return arm
