"""Wrench change of frame: gripper sensor {G} to the robot's wrist sensor {R}.

``w_R = T_R_G.act(w_G)`` with Pinocchio's ``SE3.act`` on a ``Force``:
``f_R = R f_G``, ``tau_R = R tau_G + p x (R f_G)`` with ``p`` the origin of {G}
expressed in {R}. The seed paper's ``r_GR`` ("from O_G to O_R") must be read
as this ``p`` (from O_R to O_G) for the formula to hold; see
``docs/CONVENTIONS.md``. Vectorised with the 6x6 dual action matrix, which is
the same map.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..transforms import se3


def map_wrench(T_R_G, wrench_G) -> np.ndarray:
    """Express wrenches ``(N, 6)`` (or ``(6,)``) given in frame G in frame R."""
    T = T_R_G if isinstance(T_R_G, pin.SE3) else se3(T_R_G)
    W = np.asarray(wrench_G, dtype=np.float64)
    return W @ T.toDualActionMatrix().T


def point_force_wrench(force: np.ndarray, point: np.ndarray) -> np.ndarray:
    """Wrench about a frame's origin of a force applied at ``point`` (both in that frame)."""
    force = np.asarray(force, dtype=np.float64)
    return np.concatenate([force, np.cross(point, force)])
