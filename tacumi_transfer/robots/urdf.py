"""The robot with the TacUMI gripper at its flange, as one URDF for the physics simulator.

Assembled once per process and robot: the robot's URDF without its own hand
(``hand_links``), mesh paths made absolute (so ``package://`` needs no search
path, and a relative one still names its file once the text is written elsewhere),
the visual meshes swapped for the collision meshes (about 10x fewer triangles;
PyBullet's software renderer then costs less than the physics), and
``robots/tacumi_gripper.urdf`` bolted on at the flange through the fixed joint
``flange_to_handle``: the robot's wrist F/T sensor {R} (``ft_sensor_robot`` =
flange = ``handle``). The gripper's finger joints are made fixed (grasps are
constraints; PyBullet's fixed-joint F/T reading was off by up to 0.13 N / 0.04 Nm,
posture-dependent, with motor-held prismatic fingers). Links without an inertial
get a tiny one (PyBullet would give them 1 kg).
"""

from __future__ import annotations

import os
import shutil
import tempfile
import xml.etree.ElementTree as ET
from functools import cache
from multiprocessing import util as mp_util
from pathlib import Path

from .gripper import GRIPPER_URDF, urdf_attr
from .model import load_robot
from .paths import robots_dir

MOUNT_JOINT = "flange_to_handle"
FINGER_JOINTS = ("finger_left_joint", "finger_right_joint")


def _add_tiny_inertial(link: ET.Element) -> None:
    inertial = ET.SubElement(link, "inertial")
    ET.SubElement(inertial, "origin", xyz="0 0 0")
    ET.SubElement(inertial, "mass", value="1e-5")
    ET.SubElement(inertial, "inertia", ixx="1e-9", iyy="1e-9", izz="1e-9", ixy="0", ixz="0", iyz="0")


def build_robot_urdf(robot: str = "panda") -> str:
    """The robot + TacUMI gripper URDF as text (see module docstring)."""
    arm = load_robot(robot)
    root = ET.parse(arm.urdf_path).getroot()
    dropped = set(arm.spec.hand_links)
    for joint in list(root.findall("joint")):
        if urdf_attr(joint, "child", "link") in dropped:
            root.remove(joint)
    for link in list(root.findall("link")):
        if link.get("name") in dropped:
            root.remove(link)
    for link in root.findall("link"):
        for visual in link.findall("visual"):
            mesh = visual.find("geometry/mesh")
            if mesh is not None and "/meshes/visual/" in urdf_attr(mesh, "", "filename"):
                mesh.set("filename", urdf_attr(mesh, "", "filename").replace("/meshes/visual/", "/meshes/collision/")
                         .rsplit(".", 1)[0] + ".stl")
                for material in visual.findall("material"):
                    visual.remove(material)
                material = ET.SubElement(visual, "material", name="robot_white")
                ET.SubElement(material, "color", rgba="0.92 0.92 0.92 1")
    for mesh in root.iter("mesh"):
        filename = urdf_attr(mesh, "", "filename").replace("package://", str(arm.package_dir) + "/")
        # a relative path (the FR3's vetted copy) is the URDF's folder's: the assembled text is read elsewhere
        mesh.set("filename", str(Path(arm.urdf_path).parent / filename))
    gripper = ET.parse(robots_dir() / GRIPPER_URDF).getroot()
    for joint in gripper.findall("joint"):
        if joint.get("name") in FINGER_JOINTS:
            joint.set("type", "fixed")
            for tag in ("axis", "limit"):
                for child in joint.findall(tag):
                    joint.remove(child)
    for element in gripper:
        root.append(element)
    for link in root.findall("link"):
        if link.find("inertial") is None:
            _add_tiny_inertial(link)
    mount = ET.SubElement(root, "joint", name=MOUNT_JOINT, type="fixed")
    ET.SubElement(mount, "parent", link=arm.flange)
    ET.SubElement(mount, "child", link="handle")
    ET.SubElement(mount, "origin", xyz="0 0 0", rpy="0 0 0")
    return ET.tostring(root, encoding="unicode")


def _remove_if_owner(folder: Path, owner: int) -> None:
    if os.getpid() == owner:
        shutil.rmtree(folder, ignore_errors=True)


@cache
def robot_urdf_path(robot: str = "panda") -> Path:
    """The assembled URDF, written once per process to a private temporary folder that is removed at exit.

    The simulator and Pinocchio read the file when they load it, so nothing needs it after the
    process ends. A multiprocessing finaliser rather than ``atexit``: pool workers leave through
    ``os._exit``, which skips ``atexit`` but runs their own finalisers; a forked worker that
    inherits the path leaves the removal to the process that made it."""
    folder = Path(tempfile.mkdtemp(prefix=f"tacumi-{robot}-"))
    mp_util.Finalize(None, _remove_if_owner, args=(folder, os.getpid()), exitpriority=0)
    path = folder / f"{robot}_tacumi.urdf"
    path.write_text(build_robot_urdf(robot))
    return path
