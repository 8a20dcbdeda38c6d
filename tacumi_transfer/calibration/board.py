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


MAX_RESIDUAL_MM = 5.0
"""A touched board point further than this from the fit is refused (touching is accurate to about 1 mm)."""


def register_board(points_world, points_vive, max_residual_mm: float = MAX_RESIDUAL_MM) -> BoardRegistration:
    """Rigid ``T_vive_world`` from corresponding points (m), least squares; a point misfitting by more than
    ``max_residual_mm`` is refused with its index."""
    P = np.asarray(points_world, dtype=np.float64)
    Q = np.asarray(points_vive, dtype=np.float64)
    if P.shape != Q.shape or P.ndim != 2 or P.shape[1] != 3:
        raise InputError(f"need matching (N, 3) point lists, got {P.shape} and {Q.shape}")
    if len(P) < 3:
        raise DegenerateMotionError(f"{len(P)} points is too few: touch at least 3 board points, not in a line")
    p0 = P.mean(axis=0)
    if np.linalg.svd(P - p0, compute_uv=False)[1] < 1e-3:
        raise DegenerateMotionError("the touched points lie on a line: add a point off that line")
    T, residual = _fit(P, Q)
    worst = int(np.argmax(residual))
    if residual[worst] > max_residual_mm:
        where = ""
        if len(P) >= 4:  # which point disagrees with the others?
            keep = np.arange(len(P)) != worst
            T_rest, _ = _fit(P[keep], Q[keep])
            off = np.linalg.norm(T_rest[:3, :3] @ P[worst] + T_rest[:3, 3] - Q[worst]) * 1e3
            where = f"; it lies {off:.1f} mm from the fit of the others"
        raise InputError(f"board point misfits by {residual[worst]:.1f} mm (more than {max_residual_mm:g} mm: a "
                         f"mis-touched point or a wrong correspondence{where}); re-measure or remove it",
                         stream="points", index=worst)
    return BoardRegistration(T, residual)


def _fit(P: np.ndarray, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares rigid ``T`` with ``Q ~ T P`` and the per-point residuals (mm)."""
    p0, q0 = P.mean(axis=0), Q.mean(axis=0)
    R, _ = Rotation.align_vectors(Q - q0, P - p0)
    T = homogeneous(R.as_matrix(), q0 - R.apply(p0))
    return T, np.linalg.norm(R.apply(P) + T[:3, 3] - Q, axis=1) * 1e3
