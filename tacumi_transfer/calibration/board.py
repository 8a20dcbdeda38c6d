"""Board registration: where the tracking world sees the task board.

The user touches known board points (``sim.board.BOARD_FIDUCIALS`` on the default
board) with the calibrated TCP; ``p_vive_i = T_vive_world p_world_i``. The
rigid transform is the Kabsch solution: centroids subtracted, rotation from
``scipy.spatial.transform.Rotation.align_vectors``, translation from the centroids.

Uncertainty, on the correction ``C = exp(xi)`` with ``T_true = T_est C`` (``xi`` = rotation
vector, translation; the convention of the mount estimate). Point ``i``'s residual
``r_i = R (C p_i) + t - q_i`` has the Jacobian ``J_i = [-R [p_i]x, R]`` at ``xi = 0``, so

    Cov(xi) = s^2 (J^T J)^-1,    s^2 = sum |r_i|^2 / (3N - 6),

with Student-t intervals of ``3N - 6`` degrees of freedom around 0. A component is not
identifiable where ``J^T J`` has a (near-)null direction with weight on it (points on a line
leave the rotation about that line free).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from ..errors import DegenerateMotionError, InputError
from ..stats import identifiable_parameters, student_t
from ..transforms import homogeneous


@dataclass
class BoardRegistration:
    T_vive_world: np.ndarray
    residual_mm: np.ndarray
    covariance: np.ndarray | None = None
    """(6, 6) covariance of the correction ``xi`` (rad, m; module docstring); None without degrees of freedom."""
    dof: int = 0
    identifiable: tuple[bool, ...] = (True,) * 6

    def correction_intervals(self, level: float = 0.95) -> dict[str, list]:
        """``rotation_ci_deg`` and ``translation_ci_mm`` (per axis ``[lo, hi]`` of ``C``) and ``identifiable``."""
        if self.covariance is None:
            return {}
        half = student_t(level, self.dof) * np.sqrt(np.diag(self.covariance))
        half = np.concatenate([np.degrees(half[:3]), half[3:] * 1e3])
        pairs = [[float(-h), float(h)] for h in half]
        return {"rotation_ci_deg": pairs[:3], "translation_ci_mm": pairs[3:], "identifiable": list(self.identifiable)}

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
    return BoardRegistration(T, residual, *_correction_covariance(P, Q, T))


def _correction_covariance(P: np.ndarray, Q: np.ndarray, T: np.ndarray) -> tuple:
    """``(Cov(xi), dof, identifiable)`` of the correction (module docstring)."""
    import pinocchio as pin

    R = T[:3, :3]
    J = np.concatenate([np.hstack([-R @ pin.skew(p), R]) for p in P])
    r = (P @ R.T + T[:3, 3] - Q).reshape(-1)
    dof = J.shape[0] - 6
    JtJ = J.T @ J
    identifiable = identifiable_parameters(JtJ)
    if dof <= 0 or not all(identifiable):
        return None, max(dof, 0), identifiable
    return float(r @ r) / dof * np.linalg.inv(JtJ), dof, identifiable


def _fit(P: np.ndarray, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares rigid ``T`` with ``Q ~ T P`` and the per-point residuals (mm)."""
    p0, q0 = P.mean(axis=0), Q.mean(axis=0)
    R, _ = Rotation.align_vectors(Q - q0, P - p0)
    T = homogeneous(R.as_matrix(), q0 - R.apply(p0))
    return T, np.linalg.norm(R.apply(P) + T[:3, 3] - Q, axis=1) * 1e3
