"""Rigid-transform helpers on top of Pinocchio's SE3 (names follow CONVENTIONS.md).

``T_a_b`` is the pose of frame ``b`` in frame ``a`` (4x4). Pose vectors are
``[x y z qx qy qz qw]`` (``pinocchio.SE3ToXYZQUAT`` order).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from .errors import InputError

RIGIDITY_TOL = 1e-5
MAX_PLAUSIBLE_TRANSLATION_M = 20.0
"""A translation longer than this is taken as a units mistake (millimetres)."""


def check_transform(T, *, what: str = "transform", file: str | None = None,
                    stream: str | None = None, index: int | None = None) -> np.ndarray:
    """Return ``T`` as a float 4x4 array after checking it is a rigid transform in metres.

    Raises :class:`InputError` for a wrong shape, NaN/inf, a last row other than
    ``[0 0 0 1]``, a rotation block that is not orthonormal with det +1, or a
    translation so long that it must be in millimetres.
    """
    def error(message: str) -> InputError:
        return InputError(message, file=file, stream=stream, index=index)

    try:
        T = np.asarray(T, dtype=np.float64)
    except (TypeError, ValueError):
        raise error(f"{what} is not a numeric 4x4 matrix") from None
    if T.shape != (4, 4):
        raise error(f"{what} must be 4x4, got shape {T.shape}")
    if not np.isfinite(T).all():
        raise error(f"{what} contains NaN or inf")
    if not np.allclose(T[3], [0, 0, 0, 1], atol=RIGIDITY_TOL):
        raise error(f"{what} last row must be [0, 0, 0, 1]")
    R = T[:3, :3]
    if not np.allclose(R.T @ R, np.eye(3), atol=RIGIDITY_TOL) or np.linalg.det(R) < 0:
        raise error(f"{what} rotation block is not a rotation (not orthonormal with det +1)")
    if np.linalg.norm(T[:3, 3]) > MAX_PLAUSIBLE_TRANSLATION_M:
        raise error(f"{what} translation {np.linalg.norm(T[:3, 3]):.1f} is implausible in metres "
                         "(millimetres given? convert to metres)")
    return T


def project_to_so3(M: np.ndarray) -> np.ndarray:
    """The rotation nearest to a 3x3 matrix (SVD, det +1)."""
    U, _, Vt = np.linalg.svd(M)
    return U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt


def homogeneous(R: np.ndarray, t: np.ndarray | None = None) -> np.ndarray:
    """4x4 from a rotation and an optional translation."""
    T = np.eye(4)
    T[:3, :3] = R
    if t is not None:
        T[:3, 3] = t
    return T


def se3(T: np.ndarray) -> pin.SE3:
    """4x4 -> ``pinocchio.SE3`` (rotation re-orthonormalised against round-off)."""
    T = np.asarray(T, dtype=np.float64)
    return pin.SE3(project_to_so3(T[:3, :3]), T[:3, 3].copy())


def matrix_from_xyzquat(xyzquat: np.ndarray) -> np.ndarray:
    """``[x y z qx qy qz qw]`` (N, 7) or (7,) -> 4x4 matrices."""
    xyzquat = np.asarray(xyzquat, dtype=np.float64)
    if xyzquat.ndim == 1:
        return pin.XYZQUATToSE3(xyzquat).homogeneous
    return np.stack([pin.XYZQUATToSE3(v).homogeneous for v in xyzquat])


def xyzquat_from_matrix(T: np.ndarray) -> np.ndarray:
    """4x4 (or (N, 4, 4)) -> ``[x y z qx qy qz qw]`` with ``qw >= 0``."""
    from scipy.spatial.transform import Rotation

    T = np.asarray(T, dtype=np.float64)
    quat = Rotation.from_matrix(T[..., :3, :3]).as_quat()
    quat = np.where(quat[..., 3:4] < 0, -quat, quat)
    return np.concatenate([T[..., :3, 3], quat], axis=-1)


def quat_xyzw_from_rotation(R: np.ndarray) -> list[float]:
    """One 3x3 rotation -> ``[qx, qy, qz, qw]`` (PyBullet's order), for per-step calls.

    Pinocchio's conversion takes about 1-3 us where scipy's ``Rotation.from_matrix`` takes
    50-150 us per single matrix (its input checks); at four calls per physics step that was
    a quarter of a handheld episode's generation time. The sign is whatever Pinocchio gives
    (``q`` and ``-q`` are one rotation).
    """
    return pin.Quaternion(np.asarray(R, dtype=np.float64)).coeffs().tolist()


def quat_wxyz_from_rotation(R: np.ndarray) -> list[float]:
    """One 3x3 rotation -> ``[qw, qx, qy, qz]`` (MuJoCo's order); see :func:`quat_xyzw_from_rotation`."""
    x, y, z, w = quat_xyzw_from_rotation(R)
    return [w, x, y, z]


def rotation_angle_deg(R: np.ndarray) -> float:
    """Angle of a rotation matrix in degrees."""
    return float(np.degrees(np.linalg.norm(pin.log3(project_to_so3(R)))))


def transform_errors(T_estimate: np.ndarray, T_true: np.ndarray) -> tuple[float, float]:
    """(rotation error in deg, translation error in mm) between two 4x4 transforms."""
    dR = np.asarray(T_true)[:3, :3].T @ np.asarray(T_estimate)[:3, :3]
    dt = np.asarray(T_estimate)[:3, 3] - np.asarray(T_true)[:3, 3]
    return rotation_angle_deg(dR), float(np.linalg.norm(dt) * 1e3)


def perturb_pose(T: np.ndarray, rng: np.random.Generator, trans_rms_m: float, rot_rms_rad: float) -> np.ndarray:
    """``T @ exp6([v, w])``: isotropic Gaussian twist with RMS ``|v| = trans_rms_m`` and ``|w| = rot_rms_rad``."""
    twist = np.concatenate([rng.normal(0, trans_rms_m / np.sqrt(3), 3), rng.normal(0, rot_rms_rad / np.sqrt(3), 3)])
    return (se3(T) * pin.exp6(twist)).homogeneous
