"""Board registration: where the tracking world sees the task board.

The user touches known board points (``sim.board.BOARD_FIDUCIALS`` on the default
board) with the calibrated TCP; ``p_vive_i = T_vive_world p_world_i``. The
rigid transform is the Kabsch solution: centroids subtracted, rotation from
``scipy.spatial.transform.Rotation.align_vectors``, translation from the centroids.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from ..errors import DegenerateMotionError, InputError
from ..transforms import homogeneous


@dataclass
class BoardRegistration:
    T_vive_world: np.ndarray
    residual_mm: np.ndarray

    @property
    def rms_mm(self) -> float:
        return float(np.sqrt(np.mean(self.residual_mm ** 2)))


def register_board(points_world, points_vive) -> BoardRegistration:
    """Rigid ``T_vive_world`` from corresponding points (m), least squares."""
    P = np.asarray(points_world, dtype=np.float64)
    Q = np.asarray(points_vive, dtype=np.float64)
    if P.shape != Q.shape or P.ndim != 2 or P.shape[1] != 3:
        raise InputError(f"need matching (N, 3) point lists, got {P.shape} and {Q.shape}")
    if len(P) < 3:
        raise DegenerateMotionError(f"{len(P)} points is too few: touch at least 3 board points, not in a line")
    p0, q0 = P.mean(axis=0), Q.mean(axis=0)
    if np.linalg.svd(P - p0, compute_uv=False)[1] < 1e-3:
        raise DegenerateMotionError("the touched points lie on a line: add a point off that line")
    R, _ = Rotation.align_vectors(Q - q0, P - p0)
    T = homogeneous(R.as_matrix(), q0 - R.apply(p0))
    residual = np.linalg.norm(R.apply(P) + T[:3, 3] - Q, axis=1) * 1e3
    return BoardRegistration(T, residual)
