"""The TacUMI gripper: frame placements and the payload below its sensors, from its URDF (Pinocchio).

Geometry the calibration needs (flange-to-TCP, flange-to-F/T-sensor, the payload
distal of the sensor) comes from ``robots/tacumi_gripper.urdf``, never from constants in code.
"""

from __future__ import annotations

import itertools
import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
import pinocchio as pin

from ..wrench import Payload
from .paths import robots_dir

GRIPPER_URDF = "tacumi_gripper.urdf"


@dataclass(frozen=True)
class JawGeometry:
    """The fully open jaw's catching volume, in the TCP frame (m).

    The two finger pads close along the TCP's x. A cable whose centreline passes between
    the pads' inner faces (``|x| <= open_width_m / 2 - r`` for a cable of radius ``r``),
    within the pads' width along y and their length along z, ends up between them when they
    close; anywhere else the pads close on nothing (they pass beside or beyond the cable).
    """

    open_width_m: float
    """Distance between the pads' inner faces, fully open."""
    pad_y_m: tuple[float, float]
    """The pads' extent along the TCP's y (both pads cover it)."""
    pad_z_m: tuple[float, float]
    """The pads' extent along the TCP's z (towards the fingertips: +z)."""

    def bounds(self, cable_radius: float) -> tuple[np.ndarray, np.ndarray]:
        """``(lo, hi)`` (3,) each: the box the cable's centreline must enter to be caught (TCP frame, m)."""
        half = self.open_width_m / 2 - cable_radius
        return (np.array([-half, self.pad_y_m[0], self.pad_z_m[0]]),
                np.array([half, self.pad_y_m[1], self.pad_z_m[1]]))

    def catches(self, point_tcp: np.ndarray, cable_radius: float) -> bool:
        """True when a cable through ``point_tcp`` (3,) lies between the open pads (see class docstring)."""
        lo, hi = self.bounds(cable_radius)
        p = np.asarray(point_tcp, dtype=float)
        return bool(np.all(p >= lo) and np.all(p <= hi))

    def catch_point(self, polyline_tcp: np.ndarray, cable_radius: float) -> tuple[int, float] | None:
        """Where the pads catch a cable ``polyline_tcp`` (n+1, 3) (TCP frame): ``(segment, fraction along it)``
        of the point nearest the TCP among the cable's points inside :meth:`bounds`; None when no part of
        the cable enters it (the pads close on nothing).

        Each segment ``a + t (b - a)``, t in [0, 1], is clipped against the box's three slabs
        (Liang-Barsky); on the part inside, the point nearest the TCP is the unconstrained minimiser
        ``t = -a.d / d.d`` clamped to that part. A cable crossing the jaw at a slant is caught where it
        passes between the pads, although its point nearest the TCP may lie beside them.
        """
        lo, hi = self.bounds(cable_radius)
        pts = np.asarray(polyline_tcp, dtype=float)
        best, best_d = None, np.inf
        for j, (a, b) in enumerate(itertools.pairwise(pts)):
            d = b - a
            t0, t1 = 0.0, 1.0
            for k in range(3):
                if abs(d[k]) < 1e-12:
                    if not lo[k] <= a[k] <= hi[k]:
                        t0, t1 = 1.0, 0.0
                        break
                    continue
                ta, tb = sorted(((lo[k] - a[k]) / d[k], (hi[k] - a[k]) / d[k]))
                t0, t1 = max(t0, ta), min(t1, tb)
            if t0 > t1:
                continue
            t = float(np.clip(-a @ d / max(d @ d, 1e-18), t0, t1))
            dist = float(np.linalg.norm(a + t * d))
            if dist < best_d:
                best, best_d = (j, t), dist
        return best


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

    def jaw(self, fingers: tuple[str, str] = ("finger_left", "finger_right"), tcp: str = "tcp") -> JawGeometry:
        """The fully open jaw (finger joints at their upper limits) from the fingers' collision boxes.

        Pinocchio places the URDF's collision geometry (``buildGeomFromUrdf``, coal boxes); each
        box's eight corners, in the TCP frame, bound that finger's pad. ``fingers``: the finger
        moving towards +x first.
        """
        geometry = pin.buildGeomFromUrdf(self.model, str(self.urdf_path), pin.COLLISION)
        data, geometry_data = self.model.createData(), geometry.createData()
        pin.framesForwardKinematics(self.model, data, self.model.upperPositionLimit)
        pin.updateGeometryPlacements(self.model, data, geometry, geometry_data)
        T_world_tcp = data.oMf[self.model.getFrameId(tcp)]
        bounds = []
        for finger in fingers:
            boxes = [i for i, g in enumerate(geometry.geometryObjects)
                     if self.model.frames[g.parentFrame].name == finger and hasattr(g.geometry, "halfSide")]
            if len(boxes) != 1:
                raise ValueError(
                    f"{self.urdf_path}: finger {finger!r} needs exactly one collision box, has {len(boxes)}"
                )
            half = np.asarray(geometry.geometryObjects[boxes[0]].geometry.halfSide)
            T_tcp_box = T_world_tcp.actInv(geometry_data.oMg[boxes[0]])
            corners = np.array([T_tcp_box.act(np.array(c) * half) for c in itertools.product((-1.0, 1.0), repeat=3)])
            bounds.append((corners.min(axis=0), corners.max(axis=0)))
        (lo_a, hi_a), (lo_b, hi_b) = bounds
        return JawGeometry(open_width_m=float(lo_a[0] - hi_b[0]),
                           pad_y_m=(float(max(lo_a[1], lo_b[1])), float(min(hi_a[1], hi_b[1]))),
                           pad_z_m=(float(max(lo_a[2], lo_b[2])), float(min(hi_a[2], hi_b[2]))))


def urdf_attr(element: ET.Element, path: str, name: str) -> str:
    """Attribute ``name`` of ``element``'s sub-element ``path`` (``""``: the element itself); a URDF that lacks it
    is malformed (the URDFs read here ship with the package)."""
    node = element.find(path) if path else element
    value = None if node is None else node.get(name)
    if value is None:
        raise ValueError(f"URDF <{element.tag}> lacks {path or element.tag!r}'s {name!r} attribute")
    return value


def _urdf_children(path: Path) -> dict[str, list[str]]:
    children: dict[str, list[str]] = {}
    for joint in ET.parse(path).getroot().iter("joint"):
        children.setdefault(urdf_attr(joint, "parent", "link"), []).append(urdf_attr(joint, "child", "link"))
    return children


def _urdf_inertials(path: Path) -> dict[str, pin.Inertia]:
    """Each link's ``<inertial>`` as a Pinocchio inertia expressed in the link frame."""
    out = {}
    for link in ET.parse(path).getroot().iter("link"):
        node = link.find("inertial")
        if node is None:
            continue
        inertia_node = node.find("inertia")
        if inertia_node is None:
            raise ValueError(f"{path}: link {link.get('name')!r} has an <inertial> without <inertia>")
        origin = node.find("origin")
        xyz = np.fromstring(origin.get("xyz", "0 0 0"), sep=" ") if origin is not None else np.zeros(3)
        rpy = np.fromstring(origin.get("rpy", "0 0 0"), sep=" ") if origin is not None else np.zeros(3)
        i = inertia_node.attrib
        inertia = np.array([[i["ixx"], i["ixy"], i["ixz"]], [i["ixy"], i["iyy"], i["iyz"]],
                            [i["ixz"], i["iyz"], i["izz"]]], dtype=float)
        mass = float(urdf_attr(node, "mass", "value"))
        # URDF: inertia about the inertial origin, in the inertial frame's axes.
        T_link_inertial = pin.SE3(pin.rpy.rpyToMatrix(rpy), xyz)
        out[urdf_attr(link, "", "name")] = T_link_inertial.act(pin.Inertia(mass, np.zeros(3), inertia))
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


@lru_cache(maxsize=1)
def default_jaw() -> JawGeometry:
    """The TacUMI gripper's open jaw (the robot carries the same gripper as the hand)."""
    return default_gripper().jaw()
