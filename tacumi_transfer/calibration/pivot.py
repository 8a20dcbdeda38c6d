"""Pivot calibration: the TCP is pivoted about a fixed point while the tracker is recorded.

Every pose satisfies ``R_i p_tcp + t_i = p_pivot`` with ``p_tcp`` the TCP in the
tracker frame and ``p_pivot`` the pivot point in the tracking world; stacking
``[R_i, -I] [p_tcp; p_pivot] = -t_i`` gives the algebraic one-step least-squares
solution. Poses with a residual above ``outlier_factor`` x the median (and a
floor) are dropped and the system is solved again.

Uncertainty: the least-squares covariance over the inlier rows ``A`` (3N x 6),
``Cov = s^2 (A^T A)^-1`` with ``s^2 = |A x - b|^2 / (3N - 6)``, and Student-t
intervals of ``3N - 6`` degrees of freedom. The tracker's rotation noise enters each
row as ``dR p_tcp``, so the rows of one pose are not quite independent; measured on
600 fresh synthetic sessions (1 mm / 0.1 deg tracker noise, 40 poses) the 95 %
intervals held the truth in 93.2-95.3 % per coordinate (a pose-clustered sandwich
estimator did no better: 91.5-94.8 %).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import DegenerateMotionError
from ..stats import student_t


@dataclass
class PivotResult:
    p_tracker_tcp: np.ndarray
    """TCP (pivot tip) in the tracker frame (m)."""
    p_world_pivot: np.ndarray
    """Pivot point in the tracking world (m)."""
    residual_mm: np.ndarray
    """Per pose |R_i p_tcp + t_i - p_pivot| (mm)."""
    inliers: np.ndarray
    covariance: np.ndarray | None = None
    """(6, 6) covariance of ``[p_tracker_tcp, p_world_pivot]`` (m^2, module docstring)."""
    dof: int = 0

    def intervals(self, level: float = 0.95) -> dict[str, list[list[float]]]:
        """``{p_tracker_tcp, p_world_pivot}``: per axis ``[lo, hi]`` (m) at ``level``."""
        if self.covariance is None:
            return {}
        half = student_t(level, self.dof) * np.sqrt(np.diag(self.covariance))
        x = np.concatenate([self.p_tracker_tcp, self.p_world_pivot])
        pairs = [[float(v - h), float(v + h)] for v, h in zip(x, half, strict=True)]
        return {"p_tracker_tcp": pairs[:3], "p_world_pivot": pairs[3:]}

    @property
    def rms_mm(self) -> float:
        return float(np.sqrt(np.mean(self.residual_mm[self.inliers] ** 2)))


def _system(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``[R_i, -I] [p_tcp; p_pivot] = -t_i`` stacked over the poses: ``(lhs (3N, 6), rhs (3N,))``."""
    lhs = np.concatenate([np.hstack([t[:3, :3], -np.eye(3)]) for t in T])
    rhs = -np.concatenate([t[:3, 3] for t in T])
    return lhs, rhs


def _solve(T: np.ndarray) -> np.ndarray:
    return np.linalg.lstsq(*_system(T), rcond=None)[0]


def check_pivot_motion(T_world_tracker: np.ndarray, min_poses: int = 4, min_tilt_deg: float = 10.0) -> None:
    """Refuse pivoting that does not tilt the tool about two axes."""
    if len(T_world_tracker) < min_poses:
        raise DegenerateMotionError(f"{len(T_world_tracker)} poses is too few: pivot through at least {min_poses} "
                                    "(30 or more recommended) tilted about two axes")
    s = np.linalg.svd(_system(T_world_tracker)[0], compute_uv=False)
    spread = np.degrees(np.arcsin(np.clip(s[-1] / s[0], 0, 1)))
    if spread < min_tilt_deg / 4:
        raise DegenerateMotionError("the tool was not tilted enough about two axes: pivot it at least "
                                    f"+-{min_tilt_deg:g} deg in two perpendicular directions")


def solve_pivot(T_world_tracker, *, outlier_factor: float = 4.0, outlier_floor_mm: float = 2.0,
                max_rounds: int = 5) -> PivotResult:
    """Algebraic pivot calibration with outlier rejection (see module docstring)."""
    T = np.asarray(T_world_tracker, dtype=np.float64)
    check_pivot_motion(T)
    inliers = np.ones(len(T), dtype=bool)
    for _ in range(max_rounds):
        sol = _solve(T[inliers])
        residual = np.linalg.norm(np.einsum("nij,j->ni", T[:, :3, :3], sol[:3]) + T[:, :3, 3] - sol[3:], axis=1) * 1e3
        limit = max(outlier_factor * np.median(residual[inliers]), outlier_floor_mm)
        new = residual <= limit
        if np.array_equal(new, inliers) or new.sum() < max(4, len(T) // 2):
            break
        inliers = new
    sol = _solve(T[inliers])
    residual = np.linalg.norm(np.einsum("nij,j->ni", T[:, :3, :3], sol[:3]) + T[:, :3, 3] - sol[3:], axis=1) * 1e3
    lhs, rhs = _system(T[inliers])
    dof = lhs.shape[0] - 6
    covariance = None
    if dof > 0:
        rows = lhs @ sol - rhs
        covariance = float(rows @ rows) / dof * np.linalg.inv(lhs.T @ lhs)
    return PivotResult(sol[:3], sol[3:], residual, inliers, covariance, max(dof, 0))
