"""Robot-world-hand-eye calibration: ``T_base_flange_i @ X = Y @ T_world_tracker_i``.

Unknowns: ``X = T_flange_tracker`` (tracker on the gripper bolted to the flange)
and ``Y = T_base_world`` (the tracking system's world in the robot base).

1. Closed form (Kronecker / Li et al. 2010): the rotation part
   ``R_A R_X = R_Y R_B`` is linear in ``[vec R_X; vec R_Y]``:
   ``[I (x) R_A, -(R_B^T (x) I)] [vec R_X; vec R_Y] = 0``; the null vector is
   rescaled to det +1 and projected onto SO(3). Translations then solve
   ``R_A t_X - t_Y = R_Y t_B - t_A`` by linear least squares.
2. Nonlinear least squares on SE(3) (``scipy.optimize.least_squares``, soft-L1
   loss) over all pairs, then a final plain least-squares fit on the inliers, with
   ``X = X0 exp(dx)``, ``Y = Y0 exp(dy)``. Each pair
   contributes the rotation error ``log3(R_YB^T R_AX) / sigma_rot`` and the
   tracker-position error ``(t_AX - t_YB) / sigma_trans``.
3. Outlier rejection: pairs whose error exceeds ``outlier_factor`` x the median
   (and a noise floor) are dropped and the fit is repeated until the inlier set
   is stable.
4. Uncertainty, on the corrections ``X_true = X exp(xi_X)``, ``Y_true = Y exp(xi_Y)``
   (Pinocchio's ``exp6``: translation first, then the rotation vector): from the final
   fit's Jacobian ``J`` (6N x 12, residuals scaled by the sigmas), with the rotation and
   the translation rows each scaled by their own observed variance (the sigmas fix
   only their ratio),

       Cov = (J^T J)^-1 (s_r^2 J_r^T J_r + s_t^2 J_t^T J_t) (J^T J)^-1,
       s_r^2 = |r_rot|^2 / (3N - 6),  s_t^2 = |r_trans|^2 / (3N - 6),

   and Student-t intervals of ``3N - 6`` degrees of freedom. A component is not
   identifiable where ``J^T J`` has a near-null direction with weight on it.
   These intervals carry the pairs' noise only. Measured on MoveIt's real eye-to-hand sample (50 pairs):
   the reference ``T_base_world`` lies 0.33 deg about y and 0.94 mm along x from our estimate, outside
   intervals of +-0.03 deg and +-0.85 mm. Real rigs have systematic errors (the robot's kinematic
   calibration, marker bias) that no noise model of the pairs shows.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin
from scipy.optimize import least_squares

from ..errors import DegenerateMotionError, InputError
from ..stats import identifiable_parameters, student_t
from ..transforms import homogeneous, project_to_so3, se3


@dataclass(frozen=True)
class HandEyeOptions:
    sigma_trans_m: float = 1e-3
    """Expected per-pair position noise (m); weights translation against rotation."""
    sigma_rot_rad: float = np.radians(0.1)
    """Expected per-pair rotation noise (rad)."""
    outlier_factor: float = 4.0
    """A pair is an outlier above this multiple of the median pair error ..."""
    outlier_floor_mm: float = 3.0
    outlier_floor_deg: float = 0.5
    """... and above these floors (so clean, tiny residuals never reject pairs)."""
    min_pairs: int = 3
    min_rotation_deg: float = 10.0
    """The largest rotation between any two flange poses must exceed this."""
    min_axis_spread: float = 0.02
    """Second/first eigenvalue of the rotation-axis scatter; below: single-axis motion."""
    max_rounds: int = 5


@dataclass
class HandEyeResult:
    T_flange_tracker: np.ndarray
    """X (4x4)."""
    T_base_world: np.ndarray
    """Y (4x4)."""
    residual_rot_deg: np.ndarray
    """Per-pair rotation residual |log3(R_YB^T R_AX)| (deg), every pair."""
    residual_trans_mm: np.ndarray
    """Per-pair tracker position residual (mm), every pair."""
    inliers: np.ndarray
    """Boolean mask of the pairs used in the final fit."""
    closed_form: tuple[np.ndarray, np.ndarray] | None = field(repr=False, default=None)
    covariance: np.ndarray | None = field(repr=False, default=None)
    """(12, 12) covariance of ``[xi_X, xi_Y]`` (m, rad; module docstring, step 4)."""
    dof: int = 0
    identifiable: tuple[bool, ...] = (True,) * 12

    def correction_intervals(self, level: float = 0.95) -> dict[str, dict]:
        """``{T_flange_tracker, T_base_world}``: each ``rotation_ci_deg``, ``translation_ci_mm`` (per axis
        ``[lo, hi]`` of the correction C, ``T_true = T_est C``) and ``identifiable`` (6: rotation, translation)."""
        if self.covariance is None:
            return {}
        half = student_t(level, self.dof) * np.sqrt(np.diag(self.covariance))
        out = {}
        for key, k in (("T_flange_tracker", 0), ("T_base_world", 6)):
            trans, rot = half[k:k + 3] * 1e3, np.degrees(half[k + 3:k + 6])
            ident = self.identifiable[k:k + 6]
            out[key] = {"rotation_ci_deg": [[float(-h), float(h)] for h in rot],
                        "translation_ci_mm": [[float(-h), float(h)] for h in trans],
                        "identifiable": [*ident[3:], *ident[:3]]}
        return out

    @property
    def rms_rot_deg(self) -> float:
        return float(np.sqrt(np.mean(self.residual_rot_deg[self.inliers] ** 2)))

    @property
    def rms_trans_mm(self) -> float:
        return float(np.sqrt(np.mean(self.residual_trans_mm[self.inliers] ** 2)))


def check_hand_eye_motion(T_base_flange: np.ndarray, options: HandEyeOptions = HandEyeOptions()) -> None:
    """Refuse motion that cannot identify X and Y; the message says what to add."""
    n = len(T_base_flange)
    if n < options.min_pairs:
        raise DegenerateMotionError(f"{n} pose pairs is too few: record at least {options.min_pairs} "
                                    "(10 or more recommended) with rotations about different axes")
    axes, angles = [], []
    for i in range(n):
        for j in range(i + 1, n):
            R = T_base_flange[i][:3, :3].T @ T_base_flange[j][:3, :3]
            w = pin.log3(project_to_so3(R))
            angle = np.linalg.norm(w)
            angles.append(angle)
            if angle > np.radians(2.0):
                axes.append(w / angle)
    if max(angles) < np.radians(options.min_rotation_deg):
        raise DegenerateMotionError(
            f"flange poses are nearly identical (largest relative rotation {np.degrees(max(angles)):.1f} deg): "
            f"rotate the flange by at least {options.min_rotation_deg:g} deg, about two or more axes")
    scatter = np.einsum("ni,nj->ij", np.array(axes), np.array(axes)) / len(axes)
    eig = np.sort(np.linalg.eigvalsh(scatter))[::-1]
    if eig[1] / eig[0] < options.min_axis_spread:
        main = np.linalg.eigh(scatter)[1][:, -1]
        raise DegenerateMotionError(
            "all rotations are about one axis (flange frame, about "
            f"[{main[0]:+.2f}, {main[1]:+.2f}, {main[2]:+.2f}]): add rotations about a perpendicular axis")


def closed_form(A: np.ndarray, B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Kronecker-product solution of ``A_i X = Y B_i`` (see module docstring)."""
    I3 = np.eye(3)
    M = np.concatenate([np.hstack([np.kron(I3, a[:3, :3]), -np.kron(b[:3, :3].T, I3)])
                        for a, b in zip(A, B, strict=True)])
    v = np.linalg.svd(M)[2][-1]
    Rx, Ry = v[:9].reshape(3, 3, order="F"), v[9:].reshape(3, 3, order="F")
    det = np.linalg.det(Rx)
    scale = np.sign(det) / abs(det) ** (1 / 3)
    Rx, Ry = project_to_so3(Rx * scale), project_to_so3(Ry * scale)
    lhs = np.concatenate([np.hstack([a[:3, :3], -I3]) for a in A])
    rhs = np.concatenate([Ry @ b[:3, 3] - a[:3, 3] for a, b in zip(A, B, strict=True)])
    t = np.linalg.lstsq(lhs, rhs, rcond=None)[0]
    return homogeneous(Rx, t[:3]), homogeneous(Ry, t[3:])


def pair_residuals(A: np.ndarray, B: np.ndarray, X: np.ndarray, Y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per pair: rotation vector of ``R_YB^T R_AX`` (rad, (N, 3)) and ``t_AX - t_YB`` (m, (N, 3))."""
    AX = A @ X
    YB = Y @ B
    rot = np.stack([pin.log3(project_to_so3(yb[:3, :3].T @ ax[:3, :3])) for ax, yb in zip(AX, YB, strict=True)])
    return rot, AX[:, :3, 3] - YB[:, :3, 3]


def _refine(A, B, X0, Y0, options: HandEyeOptions, loss: str) -> tuple[np.ndarray, np.ndarray]:
    X, Y, _ = _refine_solution(A, B, X0, Y0, options, loss)
    return X, Y


def _refine_solution(A, B, X0, Y0, options: HandEyeOptions, loss: str):
    X0s, Y0s = se3(X0), se3(Y0)

    def unpack(p):
        return (X0s * pin.exp6(p[:6])).homogeneous, (Y0s * pin.exp6(p[6:])).homogeneous

    def fun(p):
        X, Y = unpack(p)
        rot, trans = pair_residuals(A, B, X, Y)
        return np.concatenate([(rot / options.sigma_rot_rad).ravel(), (trans / options.sigma_trans_m).ravel()])

    sol = least_squares(fun, np.zeros(12), loss=loss, f_scale=3.0, method="trf")
    X, Y = unpack(sol.x)
    return X, Y, sol


def _covariance(sol, n: int) -> tuple[np.ndarray | None, int, tuple[bool, ...]]:
    """Step 4 of the module docstring from the final fit's ``least_squares`` result over ``n`` pairs."""
    J, r = sol.jac, sol.fun
    dof = 3 * n - 6
    JtJ = J.T @ J
    identifiable = identifiable_parameters(JtJ)
    if dof <= 0 or not all(identifiable):
        return None, max(dof, 0), identifiable
    inv = np.linalg.inv(JtJ)
    rot, trans = slice(0, 3 * n), slice(3 * n, 6 * n)
    meat = sum(float(r[part] @ r[part]) / dof * (J[part].T @ J[part]) for part in (rot, trans))
    return inv @ meat @ inv, dof, identifiable


def solve_hand_eye(T_base_flange, T_world_tracker, options: HandEyeOptions = HandEyeOptions()) -> HandEyeResult:
    """Solve ``T_base_flange_i @ X = Y @ T_world_tracker_i`` for X and Y (see module docstring).

    Inputs are sequences of 4x4 rigid transforms (metres), already checked with
    :func:`tacumi_transfer.transforms.check_transform`.
    """
    A = np.asarray(T_base_flange, dtype=np.float64)
    B = np.asarray(T_world_tracker, dtype=np.float64)
    if A.shape != B.shape or A.ndim != 3 or A.shape[1:] != (4, 4):
        raise InputError(f"need matching stacks of 4x4 transforms, got {A.shape} and {B.shape}")
    check_hand_eye_motion(A, options)
    inliers = np.ones(len(A), dtype=bool)
    X0, Y0 = closed_form(A, B)
    closed = (X0, Y0)
    X, Y = X0, Y0
    for _ in range(options.max_rounds):
        X, Y = _refine(A[inliers], B[inliers], X, Y, options, loss="soft_l1")
        rot, trans = pair_residuals(A, B, X, Y)
        rot_deg = np.degrees(np.linalg.norm(rot, axis=1))
        trans_mm = np.linalg.norm(trans, axis=1) * 1e3
        limit_deg = max(options.outlier_factor * np.median(rot_deg[inliers]), options.outlier_floor_deg)
        limit_mm = max(options.outlier_factor * np.median(trans_mm[inliers]), options.outlier_floor_mm)
        new = (rot_deg <= limit_deg) & (trans_mm <= limit_mm)
        if new.sum() < max(options.min_pairs, len(A) // 2):
            break  # never let rejection eat most of the data
        if np.array_equal(new, inliers):
            break
        inliers = new
        X, Y = closed_form(A[inliers], B[inliers])
    # Final fit on the inliers with the plain (Gaussian maximum-likelihood) loss.
    X, Y, final = _refine_solution(A[inliers], B[inliers], X, Y, options, loss="linear")
    rot, trans = pair_residuals(A, B, X, Y)
    rot_deg = np.degrees(np.linalg.norm(rot, axis=1))
    trans_mm = np.linalg.norm(trans, axis=1) * 1e3
    return HandEyeResult(X, Y, rot_deg, trans_mm, inliers, closed, *_covariance(final, int(inliers.sum())))


def opencv_robot_world_hand_eye(T_base_flange, T_world_tracker, method: int) -> tuple[np.ndarray, np.ndarray]:
    """OpenCV's ``calibrateRobotWorldHandEye`` mapped onto our X and Y (an independent reference).

    OpenCV solves ``cTw wTb = cTg gTb``. Inverting ``A X = Y B`` gives
    ``T_tracker_world T_world_base = T_tracker_flange T_flange_base``, so
    camera = tracker, world = world, base = base, gripper = flange:
    OpenCV returns ``wTb = Y^-1`` and ``cTg = X^-1``.
    """
    import cv2

    B_inv = [np.linalg.inv(b) for b in T_world_tracker]
    A_inv = [np.linalg.inv(a) for a in T_base_flange]
    R_wb, t_wb, R_cg, t_cg = cv2.calibrateRobotWorldHandEye(
        [b[:3, :3] for b in B_inv], [b[:3, 3:4] for b in B_inv],
        [a[:3, :3] for a in A_inv], [a[:3, 3:4] for a in A_inv], method=method)
    W, C = homogeneous(R_wb, np.ravel(t_wb)), homogeneous(R_cg, np.ravel(t_cg))
    return np.linalg.inv(C), np.linalg.inv(W)
