"""The PyBullet cable-mounting world, shared by the handheld generator and the robot replay.

- Board: a static box; clips: static U-shapes (two posts on a base).
- Cable: a multibody chain of capsules joined by spherical joints (weak joint
  friction gives bending damping), its first link pinned at the anchor.
- Grasps: two point-to-point constraints where the finger pads hold the cable
  (force and bending moment); clips: a point-to-point constraint holding the
  cable in the slot. Point constraints proved stable under tension where a
  fixed (6-DoF) constraint on a chain link did not. Cable-clip and cable-gripper collisions are filtered out (the
  constraints carry those contacts; their contact jitter would corrupt the
  wrench readings), cable-board contact is kept.

Units: SI; ``time_step`` default 1/240 s (PyBullet's default).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..conventions import DEFAULT_PHYSICS_RATE_HZ, DEFAULT_SOLVER_ITERATIONS
from ..transforms import quat_xyzw_from_rotation
from .board import BOARD_CENTER, BOARD_HALF_EXTENTS, BoardLayout
from .quiet import quiet_stdout

with quiet_stdout():
    import pybullet
    from pybullet_utils import bullet_client

CABLE_COLOR = (0.15, 0.35, 0.85, 1.0)


@dataclass
class Grasp:
    """A closed hand: two point constraints where the finger pads hold the cable."""

    constraints: tuple[int, int]
    link: int
    points_tcp: np.ndarray
    """(2, 3) the two held cable points in the TCP frame (fixed while grasped)."""
    fraction: float = 0.5
    """Where along ``link`` the grasp is centred."""
    held_by_body: bool = False
    """True when the constraints tie the cable to a simulated gripper link (a robot), not to the world."""
    target_tcp: np.ndarray | None = None
    """(2, 3) where the closing jaw brings the held points (TCP frame); None: they stay where they were caught."""
    steps_left: int = 0
    """Physics steps until the points reach ``target_tcp``."""

    def start_centering(self, steps: int) -> None:
        """The closing pads push the held segment as a whole across the jaw (along the TCP's x) until it is
        centred between them, over ``steps`` physics steps; along y and z it stays where it was caught."""
        self.target_tcp = self.points_tcp - [self.points_tcp[:, 0].mean(), 0.0, 0.0]
        self.steps_left = int(steps)

    def close_step(self) -> bool:
        """One physics step of the closing jaw: the held points move a step towards ``target_tcp``; False once
        there (nothing moved)."""
        if self.steps_left <= 0 or self.target_tcp is None:
            return False
        self.points_tcp = self.points_tcp + (self.target_tcp - self.points_tcp) / self.steps_left
        self.steps_left -= 1
        return True


def nearest_polyline_point(points: np.ndarray, point: np.ndarray) -> tuple[int, float, float]:
    """``(segment, fraction, distance m)`` of the point of the polyline ``points`` ``(n + 1, 3)`` closest to
    ``point``: segment ``j`` (= cable link ``j``) from ``points[j]`` to ``points[j + 1]``."""
    a, b = points[:-1], points[1:]
    ab = b - a
    frac = np.clip(np.einsum("ij,ij->i", point - a, ab) / np.einsum("ij,ij->i", ab, ab), 0.0, 1.0)
    dist = np.linalg.norm(a + frac[:, None] * ab - point, axis=1)
    link = int(np.argmin(dist))
    return link, float(frac[link]), float(dist[link])


class CableWorld:
    """One PyBullet client holding the board, clips and cable (see module docstring)."""

    def __init__(self, layout: BoardLayout, *, time_step: float = 1.0 / DEFAULT_PHYSICS_RATE_HZ,
                 grasp_max_force: float = 60.0, pad_span: float = 0.016,
                 clip_max_force: float = 80.0, solver_iterations: int = DEFAULT_SOLVER_ITERATIONS,
                 settle_s: float = 4.0) -> None:
        self.layout = layout
        self.time_step = time_step
        self.grasp_max_force = grasp_max_force
        self.clip_max_force = clip_max_force
        with quiet_stdout():
            self.bc = bullet_client.BulletClient(connection_mode=pybullet.DIRECT)
        bc = self.bc
        bc.setGravity(0, 0, -9.81)
        bc.setTimeStep(time_step)
        bc.setPhysicsEngineParameter(numSolverIterations=solver_iterations, deterministicOverlappingPairs=1)
        self.board = self._make_board()
        self.clip_bodies = [self._make_clip(c) for c in layout.clips]
        self.cable = self._make_cable()
        self.pad_span = pad_span
        self.grasps: dict[str, Grasp] = {}
        self._hand_visuals: dict[str, int] = {}
        self.clip_constraints: dict[int, int] = {}
        for j in range(-1, layout.n_links):
            for body in self.clip_bodies:
                for clip_link in (-1, 0, 1):
                    bc.setCollisionFilterPair(self.cable, body, j, clip_link, 0)
        # The cable is built straight above the board; let it come to rest before anything happens,
        # so every episode (and its replay, however much slower) starts from the same cable state.
        for _ in range(int(round(settle_s / time_step))):
            bc.stepSimulation()

    # --- construction -------------------------------------------------------------------------

    def _make_board(self) -> int:
        bc = self.bc
        half = list(BOARD_HALF_EXTENTS)
        col = bc.createCollisionShape(pybullet.GEOM_BOX, halfExtents=half)
        vis = bc.createVisualShape(pybullet.GEOM_BOX, halfExtents=half, rgbaColor=[0.82, 0.75, 0.6, 1])
        body = bc.createMultiBody(0, col, vis, basePosition=list(BOARD_CENTER))
        bc.changeDynamics(body, -1, lateralFriction=0.4)
        return body

    def _make_clip(self, clip) -> int:
        bc = self.bc
        shapes = self.layout.clip_boxes()
        cols = [bc.createCollisionShape(pybullet.GEOM_BOX, halfExtents=h) for h, _ in shapes]
        viss = [bc.createVisualShape(pybullet.GEOM_BOX, halfExtents=h, rgbaColor=[0.2, 0.2, 0.2, 1]) for h, _ in shapes]
        quat = bc.getQuaternionFromEuler([0, 0, clip.yaw])
        return bc.createMultiBody(
            0,
            cols[0],
            viss[0],
            basePosition=[clip.x, clip.y, 0.0],
            baseOrientation=quat,
            linkMasses=[0, 0],
            linkCollisionShapeIndices=cols[1:],
            linkVisualShapeIndices=viss[1:],
            linkPositions=[s[1] for s in shapes[1:]],
            linkOrientations=[[0, 0, 0, 1]] * 2,
            linkInertialFramePositions=[[0, 0, 0]] * 2,
            linkInertialFrameOrientations=[[0, 0, 0, 1]] * 2,
            linkParentIndices=[0, 0],
            linkJointTypes=[pybullet.JOINT_FIXED] * 2,
            linkJointAxis=[[0, 0, 1]] * 2,
        )

    def _make_cable(self) -> int:
        bc, lay = self.bc, self.layout
        n, L, r = lay.n_links, lay.link_length, lay.cable_radius
        # Capsules lie along the link's x axis: their own axis (z) rotated onto x.
        q_x = bc.getQuaternionFromEuler([0, np.pi / 2, 0])
        # Shape frames are relative to the link frame (the joint): centre the capsule on the link's span.
        col = bc.createCollisionShape(pybullet.GEOM_CAPSULE, radius=r, height=max(L - 2 * r, 1e-3),
                                      collisionFramePosition=[L / 2, 0, 0], collisionFrameOrientation=q_x)
        vis = bc.createVisualShape(pybullet.GEOM_CAPSULE, radius=r, length=max(L - 2 * r, 1e-3), rgbaColor=CABLE_COLOR,
                                   visualFramePosition=[L / 2, 0, 0], visualFrameOrientation=q_x)
        m = lay.cable_mass / n
        # Initial shape: straight along the mounted route's direction, resting just above the board.
        cable = bc.createMultiBody(
            baseMass=0, baseCollisionShapeIndex=-1, basePosition=list(lay.anchor),
            linkMasses=[m] * n, linkCollisionShapeIndices=[col] * n, linkVisualShapeIndices=[vis] * n,
            linkPositions=[[0, 0, 0]] + [[L, 0, 0]] * (n - 1), linkOrientations=[[0, 0, 0, 1]] * n,
            linkInertialFramePositions=[[L / 2, 0, 0]] * n, linkInertialFrameOrientations=[q_x] * n,
            linkParentIndices=list(range(n)), linkJointTypes=[pybullet.JOINT_SPHERICAL] * n,
            linkJointAxis=[[0, 0, 1]] * n)
        for j in range(n):
            # Weak velocity motor = joint damping (bending), no stiffness.
            bc.setJointMotorControlMultiDof(cable, j, pybullet.POSITION_CONTROL, targetPosition=[0, 0, 0, 1],
                                            targetVelocity=[0, 0, 0], positionGain=0, velocityGain=1,
                                            force=[0.004] * 3)
            # Rolling friction: a round capsule otherwise rolls sideways on the board for ever (mm/s creep).
            # (A separate call: combined with the damping arguments PyBullet drops it.)
            bc.changeDynamics(cable, j, lateralFriction=0.5, linearDamping=0.2, angularDamping=0.2)
            bc.changeDynamics(cable, j, rollingFriction=0.01)
        return cable

    # --- state --------------------------------------------------------------------------------

    def cable_points(self) -> np.ndarray:
        """``(n_links + 1, 3)`` points along the cable: each joint, then the free end (m, world)."""
        L = self.layout.link_length
        pts = []
        for j in range(self.layout.n_links):
            state = self.bc.getLinkState(self.cable, j, computeForwardKinematics=1)
            pos, quat = np.array(state[4]), state[5]
            pts.append(pos)
            if j == self.layout.n_links - 1:
                R = np.array(self.bc.getMatrixFromQuaternion(quat)).reshape(3, 3)
                pts.append(pos + R[:, 0] * L)
        return np.array(pts)

    def link_point(self, link: int, fraction: float = 0.5) -> np.ndarray:
        """World position of the point ``fraction`` along ``link``."""
        state = self.bc.getLinkState(self.cable, link, computeForwardKinematics=1)
        R = np.array(self.bc.getMatrixFromQuaternion(state[5])).reshape(3, 3)
        return np.array(state[4]) + R[:, 0] * self.layout.link_length * fraction

    def link_direction(self, link: int) -> np.ndarray:
        state = self.bc.getLinkState(self.cable, link, computeForwardKinematics=1)
        return np.array(self.bc.getMatrixFromQuaternion(state[5])).reshape(3, 3)[:, 0]

    def link_at_arclength(self, s: float) -> tuple[int, float]:
        """(link index, fraction along it) of arclength ``s`` from the anchor."""
        return self.layout.link_at_arclength(s)

    # --- grasps and clips ---------------------------------------------------------------------

    def _com_offset(self, link: int, fraction: float) -> list[float]:
        # Constraint frames are relative to the link's inertial (COM) frame, whose z is the link's x.
        return [0.0, 0.0, (fraction - 0.5) * self.layout.link_length]

    def grasp(self, name: str, link: int, fraction: float, T_world_tcp: np.ndarray,
              holder: tuple[int, int] | None = None, center_steps: int = 0) -> None:
        """Hand ``name`` (TCP at ``T_world_tcp``) closes on ``link`` around ``fraction``.

        The pads hold the cable at two points ``pad_span`` apart along the link, so
        the grasp transmits force and the bending moment about axes across the
        cable (a single point would transmit no moment); the points keep their
        current positions relative to the TCP (no snap on closing). ``holder``:
        ``(body, link)`` of a simulated gripper whose link frame is the TCP (and
        whose inertial frame is that link frame): the constraints then tie the
        cable to that link, so the grasp force flows through the robot; without
        it they tie the cable to world points that :meth:`move_grasp` carries.
        ``center_steps`` > 0 (a body-held grasp): the closing jaws push the held segment along the
        TCP's x (the pads close along it) until its midpoint lies on x = 0, over that many steps
        (:meth:`close_jaws`); along the pads (y) and the fingers (z) it stays where it was caught.
        """
        self.release(name)
        half = self.pad_span / 2 / self.layout.link_length
        fractions = np.clip([fraction - half, fraction + half], 0.02, 0.98)
        cids, points_tcp = [], []
        for f in fractions:
            point = self.link_point(link, f)
            p_tcp = T_world_tcp[:3, :3].T @ (point - T_world_tcp[:3, 3])
            body, body_link, child_point = (-1, -1, point) if holder is None else (*holder, p_tcp)
            cid = self.bc.createConstraint(self.cable, link, body, body_link, pybullet.JOINT_POINT2POINT, [0, 0, 0],
                                           self._com_offset(link, f), child_point.tolist())
            self.bc.changeConstraint(cid, maxForce=self.grasp_max_force)
            cids.append(cid)
            points_tcp.append(p_tcp)
        grasp = Grasp(tuple(cids), link, np.array(points_tcp), float(fraction), holder is not None)
        if center_steps > 0 and holder is not None:
            grasp.start_centering(center_steps)
        self.grasps[name] = grasp

    def close_jaws(self) -> None:
        """One step of every closing jaw: its held points move a step towards the jaw's centre plane."""
        for grasp in self.grasps.values():
            if not grasp.close_step():
                continue
            for cid, p_tcp in zip(grasp.constraints, grasp.points_tcp, strict=True):
                self.bc.changeConstraint(cid, jointChildPivot=p_tcp.tolist(), maxForce=self.grasp_max_force)

    def nearest_cable_point(self, point: np.ndarray) -> tuple[int, float, float]:
        """``(link, fraction, distance m)`` of the cable point closest to ``point`` (world)."""
        return nearest_polyline_point(self.cable_points(), point)

    def move_grasp(self, name: str, T_world_tcp: np.ndarray) -> None:
        """Carry the held points with the hand's TCP for the next step (world-held grasps only)."""
        grasp = self.grasps.get(name)
        if grasp is None or grasp.held_by_body:
            return
        for cid, p_tcp in zip(grasp.constraints, grasp.points_tcp, strict=True):
            target = T_world_tcp[:3, :3] @ p_tcp + T_world_tcp[:3, 3]
            self.bc.changeConstraint(cid, target.tolist(), maxForce=self.grasp_max_force)

    def grasp_wrench_world(self, name: str, T_world_tcp: np.ndarray) -> np.ndarray:
        """``[f, tau]`` (N, Nm; world axes, torque about the TCP) the hand applies to the cable; zeros when open."""
        grasp = self.grasps.get(name)
        if grasp is None:
            return np.zeros(6)
        wrench = np.zeros(6)
        for cid, p_tcp in zip(grasp.constraints, grasp.points_tcp, strict=True):
            # PyBullet reports a point constraint's force on the cable with the opposite sign.
            f = -np.asarray(self.bc.getConstraintState(cid)[:3])
            r = T_world_tcp[:3, :3] @ p_tcp
            wrench[:3] += f
            wrench[3:] += np.cross(r, f)
        return wrench

    def release(self, name: str) -> None:
        grasp = self.grasps.pop(name, None)
        if grasp is not None:
            for cid in grasp.constraints:
                self.bc.removeConstraint(cid)

    def is_grasped(self, name: str) -> bool:
        return name in self.grasps

    def clip(self, k: int, link: int, fraction: float) -> None:
        """Clip ``k`` now holds the cable at ``link``/``fraction`` (the cable is pressed into its slot)."""
        slot = self.layout.clips[k].slot_point(self.layout.slot_height)
        cid = self.bc.createConstraint(self.cable, link, -1, -1, pybullet.JOINT_POINT2POINT, [0, 0, 0],
                                       self._com_offset(link, fraction), slot.tolist())
        self.bc.changeConstraint(cid, maxForce=self.clip_max_force)
        self.clip_constraints[k] = cid

    def add_hand_visual(self, name: str, color=(0.85, 0.4, 0.1, 1.0)) -> None:
        """A visual-only gripper body (no collision) for the camera."""
        vis = self.bc.createVisualShape(pybullet.GEOM_BOX, halfExtents=[0.03, 0.045, 0.06], rgbaColor=list(color),
                                        visualFramePosition=[0, 0, -0.09])
        self._hand_visuals[name] = self.bc.createMultiBody(0, -1, vis)

    def set_hand_pose(self, name: str, T_world_tcp: np.ndarray) -> None:
        body = self._hand_visuals.get(name)
        if body is not None:
            self.bc.resetBasePositionAndOrientation(body, T_world_tcp[:3, 3].tolist(),
                                                    quat_xyzw_from_rotation(T_world_tcp[:3, :3]))

    def step(self) -> None:
        self.bc.stepSimulation()

    # --- rendering ----------------------------------------------------------------------------

    def render(self, width: int, height: int, view: np.ndarray, projection: np.ndarray) -> np.ndarray:
        """RGB ``(height, width, 3)`` uint8 from PyBullet's software renderer."""
        _, _, rgba, _, _ = self.bc.getCameraImage(
            width,
            height,
            viewMatrix=view.ravel(order="F").tolist(),
            projectionMatrix=projection.ravel(order="F").tolist(),
            renderer=pybullet.ER_TINY_RENDERER,
            flags=pybullet.ER_NO_SEGMENTATION_MASK,
        )
        return np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4)[:, :, :3].copy()

    def close(self) -> None:
        try:
            self.bc.disconnect()
        except pybullet.error:
            pass

    def __enter__(self) -> CableWorld:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
