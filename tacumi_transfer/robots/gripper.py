"""The TacUMI gripper: frame placements and the payload below its sensors, from its URDF (Pinocchio).

Geometry the calibration needs (flange-to-TCP, flange-to-F/T-sensor, the payload
distal of the sensor) comes from ``robots/tacumi_gripper.urdf``, never from constants in code.
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from functools import lru_cache
from pathlib import Path

import numpy as np
import pinocchio as pin

from ..wrench import Payload
from .paths import robots_dir

GRIPPER_URDF = "tacumi_gripper.urdf"


class GripperModel:
    """The handheld gripper: frame placements and payload, from its URDF."""

    def __init__(self, urdf_path: str | os.PathLike | None = None) -> None:
        self.urdf_path = Path(urdf_path) if urdf_path else robots_dir() / GRIPPER_URDF
        self.model = pin.buildModelFromUrdf(str(self.urdf_path))
        self.data = self.model.createData()
        pin.framesForwardKinematics(self.model, self.data, pin.neutral(self.model))
        self._children = _urdf_children(self.urdf_path)
        self._inertials = _urdf_inertials(self.urdf_path)

    def T(self, frame_a: str, frame_b: str) -> np.ndarray:
        """``T_a_b`` (4x4) between two gripper frames at the neutral (closed) jaw."""
        return (self._oMf(frame_a).actInv(self._oMf(frame_b))).homogeneous

    def _oMf(self, name: str) -> pin.SE3:
        if not self.model.existFrame(name):
            raise KeyError(f"gripper has no frame {name!r}")
        return self.data.oMf[self.model.getFrameId(name)]

    def payload(self, sensor_frame: str = "ft_sensor") -> Payload:
        """Inertia of every link distal of ``sensor_frame`` (the sensed payload), in that frame.

        Link inertials are read from the URDF and moved into the sensor frame with
        Pinocchio (``SE3.act`` on ``Inertia``), at the neutral jaw opening.
        """
        total = pin.Inertia.Zero()
        T_world_sensor = self._oMf(sensor_frame)
        for link in _descendants(self._children, sensor_frame):
            inertial = self._inertials.get(link)
            if inertial is not None:
                T_sensor_link = T_world_sensor.actInv(self._oMf(link))
                total += T_sensor_link.act(inertial)
        return Payload(float(total.mass), np.array(total.lever), np.array(total.inertia))


def _urdf_children(path: Path) -> dict[str, list[str]]:
    children: dict[str, list[str]] = {}
    for joint in ET.parse(path).getroot().iter("joint"):
        parent = joint.find("parent").get("link")
        children.setdefault(parent, []).append(joint.find("child").get("link"))
    return children


def _urdf_inertials(path: Path) -> dict[str, pin.Inertia]:
    """Each link's ``<inertial>`` as a Pinocchio inertia expressed in the link frame."""
    out = {}
    for link in ET.parse(path).getroot().iter("link"):
        node = link.find("inertial")
        if node is None:
            continue
        origin = node.find("origin")
        xyz = np.fromstring(origin.get("xyz", "0 0 0"), sep=" ") if origin is not None else np.zeros(3)
        rpy = np.fromstring(origin.get("rpy", "0 0 0"), sep=" ") if origin is not None else np.zeros(3)
        i = node.find("inertia").attrib
        I = np.array([[i["ixx"], i["ixy"], i["ixz"]], [i["ixy"], i["iyy"], i["iyz"]],
                      [i["ixz"], i["iyz"], i["izz"]]], dtype=float)
        mass = float(node.find("mass").get("value"))
        # URDF: inertia about the inertial origin, in the inertial frame's axes.
        T_link_inertial = pin.SE3(pin.rpy.rpyToMatrix(rpy), xyz)
        out[link.get("name")] = T_link_inertial.act(pin.Inertia(mass, np.zeros(3), I))
    return out


def _descendants(children: dict[str, list[str]], root: str) -> list[str]:
    """``root`` and every link below it in the URDF tree."""
    out, stack = [], [root]
    while stack:
        link = stack.pop()
        out.append(link)
        stack.extend(children.get(link, []))
    return out


@lru_cache(maxsize=1)
def default_gripper() -> GripperModel:
    return GripperModel()
