"""The next poses to record for the hand-eye calibration (``calibrate tracker --suggest N``).

The fit (:mod:`.hand_eye`) is nonlinear, but about its solution the covariance of the corrections
``[xi_X, xi_Y]`` (``X_true = X exp(xi_X)``, Pinocchio's ``exp6``: translation first) is the inverse of the
information the pairs carry, linearised. Pair ``i`` contributes

    I_i = J_ri^T J_ri / v_r + J_ti^T J_ti / v_t,

its rotation and translation residuals' Jacobians (3 x 12 each, rad and m, central differences of
:func:`.hand_eye.pair_residuals`) over the fit's observed residual variances per component (``v_r``, ``v_t``:
squared residuals over ``3N - 6``). A pair not recorded yet contributes the same from where the robot would put
the flange (forward kinematics of a candidate posture) and where the estimate then puts the tracker
(``B = Y^-1 A X``), so the covariance after recording it, ``(sum I_i + I_new)^-1``, is known before it is
recorded. Each of the 12 components' 95 % half-width (Student t at the new degrees of freedom) is divided by the
resolution it is wanted at (:data:`RESOLUTION`: 0.05 deg, 0.5 mm), and the posture that most lowers the largest
such ratio is chosen, then the next given it, ``N`` times (greedy, as the F/T design in :mod:`.suggest`).

Candidates are the F/T design's (:func:`.suggest.candidate_poses`: random postures inside the joint limits, free
of self-collision, the TCP above the table), kept where the tracker would stay inside the tracking system's
working volume as the session shows it: within :data:`VOLUME_MARGIN_M` of the bounding box of the tracker
positions already recorded (the base stations saw those).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..errors import InputError
from ..stats import student_t
from .hand_eye import HandEyeResult, pair_residuals

RESOLUTION = {"rotation_deg": 0.05, "translation_mm": 0.5}
"""What each correction component is wanted to: the ratio of its 95 % half-width to this is what the design
lowers, the largest first."""
VOLUME_MARGIN_M = 0.25
"""Candidates keep the tracker within this of the bounding box of the session's tracker positions."""
COMPONENTS = tuple(f"{T}.{kind}[{axis}]" for T in ("T_flange_tracker", "T_base_world")
                   for kind in ("translation_mm", "rotation_deg") for axis in "xyz")
"""The 12 correction components in the covariance's order (``exp6``: translation, then rotation)."""


@dataclass(frozen=True)
class SuggestedHandEyePose:
    q: list[float]
    """Joint positions (rad) of the robot's arm."""
    T_base_tcp: list[list[float]]
    T_base_flange: list[list[float]]
    T_world_tracker: list[list[float]]
    """Where the estimate puts the tracker there (``Y^-1 A X``)."""
    predicted_halfwidth: dict[str, dict[str, list[float]]]
    """Per transform, the 95 % half-widths of its correction (``rotation_deg``, ``translation_mm`` per axis) once
    this pose and those before it are recorded."""
    worst: str
    """The component whose half-width over its resolution is then the largest (``T_base_world.rotation_deg[y]``)."""
    worst_ratio: float


def pair_information(A: np.ndarray, B: np.ndarray, X: np.ndarray, Y: np.ndarray, v_rot: float, v_trans: float,
                     h: float = 1e-6) -> np.ndarray:
    """``(M, 12, 12)``: each pair's information about ``[xi_X, xi_Y]`` (module docstring)."""
    J_rot = np.empty((len(A), 3, 12))
    J_trans = np.empty((len(A), 3, 12))
    for k in range(12):
        step = np.zeros(12)
        step[k] = h
        plus = pair_residuals(A, B, X @ pin.exp6(step[:6]).homogeneous, Y @ pin.exp6(step[6:]).homogeneous)
        minus = pair_residuals(A, B, X @ pin.exp6(-step[:6]).homogeneous, Y @ pin.exp6(-step[6:]).homogeneous)
        J_rot[:, :, k] = (plus[0] - minus[0]) / (2 * h)
        J_trans[:, :, k] = (plus[1] - minus[1]) / (2 * h)
    return (np.einsum("nki,nkj->nij", J_rot, J_rot) / v_rot
            + np.einsum("nki,nkj->nij", J_trans, J_trans) / v_trans)


def halfwidths(info: np.ndarray, n_pairs: int) -> np.ndarray:
    """(12,) the 95 % half-widths of the corrections (mm and deg, :data:`COMPONENTS` order) for information
    ``info`` (12, 12) from ``n_pairs`` pairs."""
    sd = np.sqrt(np.diag(np.linalg.inv(info)))
    half = student_t(0.95, max(3 * n_pairs - 6, 1)) * sd
    scale = np.tile(np.r_[[1e3] * 3, [np.degrees(1.0)] * 3], 2)
    return half * scale


def _ratios(half: np.ndarray) -> np.ndarray:
    resolution = np.tile(np.r_[[RESOLUTION["translation_mm"]] * 3, [RESOLUTION["rotation_deg"]] * 3], 2)
    return half / resolution


def session_information(result: HandEyeResult, A: np.ndarray, B: np.ndarray) -> tuple[np.ndarray, float, float]:
    """The inlier pairs' total information and the fit's residual variances ``(v_rot rad^2, v_trans m^2)``."""
    inl = np.asarray(result.inliers, bool)
    n = int(inl.sum())
    if 3 * n - 6 <= 0 or result.covariance is None:
        raise InputError("too few pose pairs for an uncertainty: record at least 3 first")
    X, Y = result.T_flange_tracker, result.T_base_world
    rot, trans = pair_residuals(A[inl], B[inl], X, Y)
    v_rot = max(float(np.sum(rot ** 2)) / (3 * n - 6), 1e-12)
    v_trans = max(float(np.sum(trans ** 2)) / (3 * n - 6), 1e-14)
    return pair_information(A[inl], B[inl], X, Y, v_rot, v_trans).sum(0), v_rot, v_trans


def reachable_candidates(result: HandEyeResult, T_world_tracker: np.ndarray, *, robot: str = "panda",
                         count: int = 2000, seed: int = 0) -> tuple[np.ndarray, ...]:
    """``(q, T_base_tcp, T_base_flange, T_world_tracker)`` of the candidate postures (module docstring), the
    tracker where the estimate puts it."""
    from ..robots import load_robot
    from .suggest import candidate_poses

    q, tcp, _ = candidate_poses(robot, count, seed)
    arm = load_robot(robot)
    flange = arm.fk_many(q, arm.flange_id)
    tracker = np.linalg.inv(result.T_base_world) @ flange @ result.T_flange_tracker
    seen = np.asarray(T_world_tracker, float)[np.asarray(result.inliers, bool), :3, 3]
    lo, hi = seen.min(0) - VOLUME_MARGIN_M, seen.max(0) + VOLUME_MARGIN_M
    inside = np.all((tracker[:, :3, 3] >= lo) & (tracker[:, :3, 3] <= hi), axis=1)
    if not inside.any():
        raise InputError(f"no candidate posture of the {robot} keeps the tracker inside the volume the session "
                         "recorded it in; record poses by hand")
    return q[inside], tcp[inside], flange[inside], tracker[inside]


def suggest_hand_eye_poses(result: HandEyeResult, T_base_flange: np.ndarray, T_world_tracker: np.ndarray, n: int,
                           *, robot: str = "panda", candidates: int = 2000,
                           seed: int = 0) -> list[SuggestedHandEyePose]:
    """The ``n`` postures that, added one at a time, most lower the largest hand-eye uncertainty (module
    docstring)."""
    if not 1 <= n <= 100:
        raise InputError(f"--suggest wants 1-100 poses, got {n}")
    A, B = np.asarray(T_base_flange, float), np.asarray(T_world_tracker, float)
    info, v_rot, v_trans = session_information(result, A, B)
    X, Y = result.T_flange_tracker, result.T_base_world
    q, tcp, flange, tracker = reachable_candidates(result, B, robot=robot, count=candidates, seed=seed)
    extra = pair_information(flange, tracker, X, Y, v_rot, v_trans)
    n_pairs = int(np.asarray(result.inliers, bool).sum())
    out: list[SuggestedHandEyePose] = []
    taken: set[int] = set()
    for _ in range(min(n, len(q))):
        worst = np.full(len(q), np.inf)
        for j in range(len(q)):
            if j not in taken:
                worst[j] = _ratios(halfwidths(info + extra[j], n_pairs + 1)).max()
        j = int(np.argmin(worst))
        taken.add(j)
        info, n_pairs = info + extra[j], n_pairs + 1
        half = halfwidths(info, n_pairs)
        ratios = _ratios(half)
        k = int(np.argmax(ratios))
        predicted = {T: {"translation_mm": [float(x) for x in half[6 * i:6 * i + 3]],
                         "rotation_deg": [float(x) for x in half[6 * i + 3:6 * i + 6]]}
                     for i, T in enumerate(("T_flange_tracker", "T_base_world"))}
        out.append(SuggestedHandEyePose([float(x) for x in q[j]], tcp[j].tolist(), flange[j].tolist(),
                                        tracker[j].tolist(), predicted, COMPONENTS[k], float(ratios[k])))
    return out
