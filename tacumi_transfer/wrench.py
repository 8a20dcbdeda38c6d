"""Wrench algebra shared by every stage: frame changes, point forces and a rigid payload's load.

Conventions (``docs/CONVENTIONS.md``): a wrench is ``[fx, fy, fz, tx, ty, tz]`` (N, Nm),
force first, expressed in a named frame, torque about that frame's origin.

- Change of frame: ``w_a = T_a_b.act(w_b)`` with Pinocchio's ``SE3.act`` on a ``Force``:
  ``f_a = R f_b``, ``tau_a = R tau_b + p x (R f_b)`` with ``p`` the origin of ``b`` in ``a``
  (:func:`map_wrench`, vectorised with the 6x6 dual action matrix, which is the same map).
  The seed paper's ``r_GR`` ("from O_G to O_R") must be read as this ``p`` (from O_R to O_G).
- A rigid payload hanging below a sensor puts its weight minus its inertia on the sensor
  (Newton-Euler about the sensor origin, :func:`payload_wrench`):

      a_com = a + alpha x c + w x (w x c),   f = m (g - a_com),
      tau   = c x f - I_c alpha - w x (I_c w)

  with the sensor's linear acceleration ``a``, body angular velocity ``w`` and acceleration
  ``alpha`` (sensor axes), the centre of mass ``c`` and the inertia ``I_c`` about it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from scipy.spatial.transform import Rotation

from .transforms import se3

GRAVITY_WORLD = np.array([0.0, 0.0, -9.81])
"""Gravity in the world (board) frame, m/s^2."""


@dataclass(frozen=True)
class Payload:
    """Rigid-body inertia of what hangs below a sensor, in the sensor frame."""

    mass: float
    """kg."""
    com: np.ndarray
    """Centre of mass (m) in the sensor frame, shape (3,)."""
    inertia_com: np.ndarray
    """(3, 3) rotational inertia about the centre of mass (kg m^2), sensor axes."""

    def as_pinocchio(self) -> pin.Inertia:
        return pin.Inertia(self.mass, np.asarray(self.com, dtype=float), np.asarray(self.inertia_com, dtype=float))

    @classmethod
    def point_mass(cls, mass: float, com) -> Payload:
        """A payload whose rotational inertia is unknown (what a static F/T calibration identifies)."""
        return cls(float(mass), np.asarray(com, dtype=float), np.zeros((3, 3)))


def map_wrench(T_R_G, wrench_G) -> np.ndarray:
    """Express wrenches ``(N, 6)`` (or ``(6,)``) given in frame G in frame R (``T_R_G``: 4x4 or SE3)."""
    T = T_R_G if isinstance(T_R_G, pin.SE3) else se3(T_R_G)
    W = np.asarray(wrench_G, dtype=np.float64)
    return W @ T.toDualActionMatrix().T


def point_force_wrench(force: np.ndarray, point: np.ndarray) -> np.ndarray:
    """Wrench about a frame's origin of a force applied at ``point`` (both in that frame)."""
    force = np.asarray(force, dtype=np.float64)
    return np.concatenate([force, np.cross(point, force)])


def payload_wrench(payload: Payload, T_world_sensor: np.ndarray, dt: float,
                   gravity_world=GRAVITY_WORLD) -> np.ndarray:
    """``(N, 6)`` wrench the payload puts on the sensor (sensor frame): weight minus inertia.

    ``T_world_sensor`` is ``(N, 4, 4)`` sensor poses sampled ``dt`` seconds apart; velocities
    and accelerations come from central differences (module docstring for the maths).
    """
    T_world_sensor = np.asarray(T_world_sensor, dtype=np.float64)
    R = T_world_sensor[:, :3, :3]
    p = T_world_sensor[:, :3, 3]
    a_world = np.gradient(np.gradient(p, dt, axis=0), dt, axis=0)
    rotvec = Rotation.from_matrix(R[:-1].transpose(0, 2, 1) @ R[1:]).as_rotvec() / dt  # body rates between samples
    w_body = np.vstack([rotvec[:1], (rotvec[:-1] + rotvec[1:]) / 2, rotvec[-1:]])
    alpha = np.gradient(w_body, dt, axis=0)
    Rt = R.transpose(0, 2, 1)
    g_s = Rt @ np.asarray(gravity_world, dtype=np.float64)
    a_s = np.einsum("nij,nj->ni", Rt, a_world)
    c = np.asarray(payload.com, dtype=np.float64)
    I_c = np.asarray(payload.inertia_com, dtype=np.float64)
    a_com = a_s + np.cross(alpha, c) + np.cross(w_body, np.cross(w_body, c))
    f = payload.mass * (g_s - a_com)
    Iw = w_body @ I_c.T
    tau = np.cross(c, f) - alpha @ I_c.T - np.cross(w_body, Iw)
    return np.concatenate([f, tau], axis=1)
