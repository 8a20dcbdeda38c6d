"""A human's two hands as an embodiment: each hand is a body moved along its planned TCP pose.

A hand is a collision-free 5 kg body (its frame = the TCP) that, before each physics
step, gets the velocity carrying it to its next pose, with its weight cancelled, and
after the step is set exactly onto that pose. The solver therefore sees it move as it
sees a robot's link: a grasp tied to a world pivot teleported each step has no velocity
in the solve, and with PyBullet's error reduction the held cable trailed the hand by
15 ms (``docs/pybullet_notes.md``). Heavy against the cable's pull: a few newtons move
it by micrometres within a step.

Command: ``{hand: T_world_tcp (4x4)}``, the pose each hand reaches at the end of the step.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..transforms import quat_xyzw_from_rotation
from .embodiment import Embodiment
from .scene import CableWorld, pybullet


class HumanHands(Embodiment):
    """Two kinematic hands (see module docstring); bodies appear at their first commanded pose."""

    HAND_MASS_KG = 5.0
    world: CableWorld
    """Set by :meth:`attach`."""

    def __init__(self) -> None:
        self.bodies: dict[str, int] = {}
        self.poses: dict[str, np.ndarray] = {}
        self._next: dict[str, np.ndarray] = {}

    def attach(self, world: CableWorld) -> None:
        self.world = world

    def _body(self, hand: str, T_world_tcp: np.ndarray) -> int:
        if hand not in self.bodies:
            self.bodies[hand] = self.world.bc.createMultiBody(
                self.HAND_MASS_KG, -1, -1, T_world_tcp[:3, 3].tolist(),
                quat_xyzw_from_rotation(T_world_tcp[:3, :3]))
            self.poses[hand] = np.array(T_world_tcp, dtype=float)
        return self.bodies[hand]

    def T_world_tcp(self, hand: str) -> np.ndarray:
        return self.poses[hand]

    def holder(self, hand: str) -> tuple[int, int]:
        return self._body(hand, self.poses[hand]), -1

    def apply(self, command: dict[str, np.ndarray]) -> None:
        bc, dt = self.world.bc, self.world.time_step
        for hand in self.hands:
            T1 = command[hand]
            body = self._body(hand, T1)
            T0 = self.poses[hand]
            v = (T1[:3, 3] - T0[:3, 3]) / dt
            w = T0[:3, :3] @ pin.log3(T0[:3, :3].T @ T1[:3, :3]) / dt
            bc.resetBaseVelocity(body, v.tolist(), w.tolist())
            bc.applyExternalForce(body, -1, [0.0, 0.0, 9.81 * self.HAND_MASS_KG], T0[:3, 3].tolist(),
                                  pybullet.WORLD_FRAME)
        self._next = command

    def settle(self) -> None:
        bc = self.world.bc
        for hand in self.hands:
            T = self._next[hand]
            bc.resetBasePositionAndOrientation(self.bodies[hand], T[:3, 3].tolist(),
                                               quat_xyzw_from_rotation(T[:3, :3]))
            self.poses[hand] = np.array(T, dtype=float)
