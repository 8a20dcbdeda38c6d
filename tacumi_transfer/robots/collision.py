"""Self-collision and arm-arm collision of arms carrying the TacUMI gripper (Pinocchio + coal).

Collision geometry: the robot's collision meshes without its own hand (``hand_links`` in
``robot.yaml``; the TacUMI gripper replaces it), plus the gripper URDF's collision
primitives fixed to the flange. Self-collision pairs: all pairs minus the SRDF's disabled
ones and the gripper against the links it is bolted to (``gripper_neighbours``).
"""

from __future__ import annotations

from dataclasses import dataclass

import coal
import numpy as np
import pinocchio as pin

from .gripper import default_gripper
from .model import RobotModel


@dataclass
class ArmCollisionModel:
    model: pin.Model
    data: pin.Data
    geom: pin.GeometryModel
    geom_data: pin.GeometryData

    def q_full(self, q_arm: np.ndarray) -> np.ndarray:
        q = pin.neutral(self.model)
        q[:len(q_arm)] = q_arm  # arm joints come first; the locked hand joints stay neutral
        return q

    def self_collision(self, q_arm: np.ndarray) -> bool:
        return bool(pin.computeCollisions(self.model, self.data, self.geom, self.geom_data, self.q_full(q_arm), True))

    def placements(self, q_arm: np.ndarray) -> list[pin.SE3]:
        pin.updateGeometryPlacements(self.model, self.data, self.geom, self.geom_data, self.q_full(q_arm))
        return list(self.geom_data.oMg)


def build_collision_model(arm: RobotModel) -> ArmCollisionModel:
    full = arm.full_model
    robot_geom = pin.buildGeomFromUrdf(full, str(arm.urdf_path), pin.COLLISION, package_dirs=[str(arm.package_dir)])
    geom = pin.GeometryModel()
    hand_links = set(arm.spec.hand_links)
    for obj in robot_geom.geometryObjects:
        if full.frames[obj.parentFrame].name not in hand_links:
            geom.addGeometryObject(obj.copy())
    gripper = default_gripper()
    g_geom = pin.buildGeomFromUrdf(gripper.model, str(gripper.urdf_path), pin.COLLISION)
    g_data = g_geom.createData()
    pin.updateGeometryPlacements(gripper.model, gripper.data, g_geom, g_data, pin.neutral(gripper.model))
    flange = full.getFrameId(arm.flange)
    frame = full.frames[flange]
    added = []
    for obj, oMg in zip(g_geom.geometryObjects, g_data.oMg, strict=True):
        name = f"tacumi_{obj.name}"
        new = pin.GeometryObject(name, frame.parentJoint, flange, frame.placement * oMg, obj.geometry)
        geom.addGeometryObject(new)
        added.append(name)
    geom.addAllCollisionPairs()
    if arm.srdf_path is not None:
        pin.removeCollisionPairs(full, geom, str(arm.srdf_path))
    neighbour_links = set(arm.spec.gripper_neighbours)
    neighbours = [o.name for o in geom.geometryObjects if full.frames[o.parentFrame].name in neighbour_links]
    for a in added:
        for b in added + neighbours:
            if a != b:
                pair = pin.CollisionPair(geom.getGeometryId(a), geom.getGeometryId(b))
                if geom.existCollisionPair(pair):
                    geom.removeCollisionPair(pair)
    data = full.createData()
    return ArmCollisionModel(full, data, geom, geom.createData())


def arms_collide(a: ArmCollisionModel, q_a: np.ndarray, T_world_base_a: np.ndarray,
                 b: ArmCollisionModel, q_b: np.ndarray, T_world_base_b: np.ndarray) -> bool:
    """Whether any geometry of arm ``a`` touches any of arm ``b`` (coal, world frame)."""
    Pa = [pin.SE3(T_world_base_a) * M for M in a.placements(q_a)]
    Pb = [pin.SE3(T_world_base_b) * M for M in b.placements(q_b)]
    request, result = coal.CollisionRequest(), coal.CollisionResult()
    for oa, Ma in zip(a.geom.geometryObjects, Pa, strict=True):
        ta = coal.Transform3s(Ma.rotation, Ma.translation)
        for ob, Mb in zip(b.geom.geometryObjects, Pb, strict=True):
            result.clear()
            if coal.collide(
                oa.geometry, ta, ob.geometry, coal.Transform3s(Mb.rotation, Mb.translation), request, result
            ):
                return True
    return False
