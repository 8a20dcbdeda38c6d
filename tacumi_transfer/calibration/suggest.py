"""The next poses to record: a greedy optimal design for the F/T payload fit (``calibrate ft --suggest N``).

The payload fit is linear (:mod:`.ft_payload`): the force rows ``[g_i, I] [m; f_b]`` and the torque
rows ``[-[g_i]x, I] [m c; tau_b]`` of each static orientation ``i`` (``g_i``: gravity in the sensor
frame), two least-squares problems with noise variances ``s_f^2``, ``s_t^2``. Their information is
additive over orientations, so the covariance after recording one more orientation ``j`` is known
before it is recorded:

    Cov_f' = s_f^2 (A_f^T A_f + A_fj^T A_fj)^-1,      Cov_t' likewise,

with ``s^2`` from the fit so far (it does not depend on where the next pose is). The centre of mass
takes the delta method as in :meth:`.ft_payload.FtCalibrationResult.intervals`. Each parameter's
95 % half-width (Student t at the new degrees of freedom) is divided by the resolution it is wanted
at (:data:`RESOLUTION`: 5 g, 1 mm, 0.05 N, 5 mN m), and the pose that most lowers the largest such
ratio is chosen, then the next given it, ``N`` times (greedy: each step is optimal given the ones
before; the whole set need not be).

Candidates are poses the robot can take, and only those that keep the set of orientations one that
``calibrate ft`` accepts (:func:`.ft_payload.check_orientations`): random joint vectors inside its
limits (less a margin), free of self-collision, with the TCP at least :data:`MIN_TCP_HEIGHT_M` above the base plane (the
table); the sensor's pose is the flange's by forward kinematics times the gripper's
``T_handle_ft_sensor`` (the mounting the synthetic sessions use). Each suggestion gives the joint
positions, the TCP and sensor poses, and the intervals predicted once it and those before it are
recorded.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..errors import DegenerateMotionError, InputError
from ..stats import student_t
from .ft_payload import FORCE_BIAS, MASS, MASS_COM, TORQUE_BIAS, FtCalibrationResult, check_orientations

RESOLUTION = {"mass": 0.005, "com": 0.001, "force_bias": 0.05, "torque_bias": 0.005}
"""What each payload parameter is wanted to (kg, m, N, N m): the ratio of its 95 % half-width to this is what
the design lowers, the largest first."""
MIN_TCP_HEIGHT_M = 0.15
"""Candidates keep the TCP this far above the robot's base plane (the table the robot stands on)."""
JOINT_MARGIN_RAD = 0.2
"""Candidates keep this far inside every joint limit."""


@dataclass(frozen=True)
class SuggestedPose:
    q: list[float]
    """Joint positions (rad) of the robot's arm."""
    T_base_tcp: list[list[float]]
    T_base_sensor: list[list[float]]
    predicted: dict[str, list]
    """The 95 % intervals once this pose and those before it are recorded (as ``uncertainty`` of the result)."""
    worst: str
    """The parameter whose half-width over its resolution is then the largest (``com[1]``, ``mass``, ...)."""
    worst_ratio: float


def _blocks(g: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Force rows ``(3, 4)`` over ``[m, f_b]`` and torque rows ``(3, 6)`` over ``[m c, tau_b]`` for gravity ``g``."""
    return np.hstack([g[:, None], np.eye(3)]), np.hstack([-pin.skew(g), np.eye(3)])


@dataclass
class _Design:
    """The two fits' information matrices (unscaled: ``A^T A``), noise variances and sample count."""

    info_f: np.ndarray
    info_t: np.ndarray
    s2_f: float
    s2_t: float
    n: int

    def add(self, g: np.ndarray) -> _Design:
        a_f, a_t = _blocks(g)
        return _Design(self.info_f + a_f.T @ a_f, self.info_t + a_t.T @ a_t, self.s2_f, self.s2_t, self.n + 1)

    def intervals(self, mass: float, com: np.ndarray) -> tuple[dict[str, list], str, float]:
        """The 95 % intervals around the current estimate, the worst parameter and its ratio (module docstring)."""
        cov_f = self.s2_f * np.linalg.inv(self.info_f)
        cov_t = self.s2_t * np.linalg.inv(self.info_t)
        t_f, t_t = student_t(0.95, 3 * self.n - 4), student_t(0.95, 3 * self.n - 6)
        half = {"mass": np.array([t_f * np.sqrt(cov_f[0, 0])]),
                "com": t_t * np.sqrt(np.diag(cov_t)[:3] / mass ** 2 + com ** 2 * cov_f[0, 0] / mass ** 2),
                "force_bias": t_f * np.sqrt(np.diag(cov_f)[1:]),
                "torque_bias": t_t * np.sqrt(np.diag(cov_t)[3:])}
        ratios = [(float(h / RESOLUTION[k]), f"{k}[{i}]" if len(v) > 1 else k)
                  for k, v in half.items() for i, h in enumerate(v)]
        ratio, name = max(ratios)
        return {k: [float(x) for x in v] for k, v in half.items()}, name, ratio


def _design(result: FtCalibrationResult, g_sensor: np.ndarray) -> _Design:
    if result.covariance is None:
        raise InputError("too few orientations for an uncertainty: record at least 4 first")
    rows = [_blocks(g) for g in g_sensor]
    info_f = sum(a.T @ a for a, _ in rows)
    info_t = sum(b.T @ b for _, b in rows)
    cov = result.covariance
    f_cols, t_cols = np.r_[MASS, FORCE_BIAS], np.r_[MASS_COM, TORQUE_BIAS]
    # s^2 = Cov (A^T A): the fit's own noise estimate, read back from its covariance
    s2_f = float(np.mean(np.diag(cov[np.ix_(f_cols, f_cols)] @ info_f)))
    s2_t = float(np.mean(np.diag(cov[np.ix_(t_cols, t_cols)] @ info_t)))
    return _Design(np.asarray(info_f), np.asarray(info_t), s2_f, s2_t, len(g_sensor))


def _spans(g_sensor: np.ndarray) -> bool:
    """Whether ``calibrate ft`` accepts these orientations (:func:`.ft_payload.check_orientations`): a pose
    that best separates the mass from the force bias (gravity reversed) can still leave the set too flat
    for the centre of mass, and a suggestion must never lead to a refusal."""
    try:
        check_orientations(g_sensor)
    except DegenerateMotionError:
        return False
    return True


def candidate_poses(robot: str = "panda", count: int = 2000, seed: int = 0
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(q (M, dof), T_base_tcp (M, 4, 4), T_base_sensor (M, 4, 4))``: random poses the robot can take
    (module docstring)."""
    from ..robots import default_gripper, load_robot
    from ..robots.collision import build_collision_model

    arm = load_robot(robot)
    rng = np.random.default_rng(seed)
    lo, hi = arm.q_min + JOINT_MARGIN_RAD, arm.q_max - JOINT_MARGIN_RAD
    q = lo + (hi - lo) * rng.random((count, arm.dof))
    tcp = arm.fk_many(q)
    keep = tcp[:, 2, 3] >= MIN_TCP_HEIGHT_M
    collision = build_collision_model(arm)
    keep &= np.array([k and not collision.self_collision(qi) for k, qi in zip(keep, q, strict=True)])
    T_flange_sensor = default_gripper().T("handle", "ft_sensor")
    sensor = arm.fk_many(q[keep], arm.flange_id) @ T_flange_sensor
    return q[keep], tcp[keep], sensor


def suggest_ft_poses(result: FtCalibrationResult, T_base_sensor: np.ndarray, gravity_base: np.ndarray, n: int, *,
                     robot: str = "panda", candidates: int = 2000, seed: int = 0,
                     pool: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None) -> list[SuggestedPose]:
    """The ``n`` poses that, added one at a time, most lower the largest payload uncertainty (module docstring).

    ``pool``: the candidates to choose from, as :func:`candidate_poses` returns them (``q (M, dof)``,
    ``T_base_tcp (M, 4, 4)``, ``T_base_sensor (M, 4, 4)``); by default ``candidate_poses(robot, candidates, seed)``.
    """
    if not 1 <= n <= 100:
        raise InputError(f"--suggest wants 1-100 poses, got {n}")
    gravity_base = np.asarray(gravity_base, float)
    g_sensor = np.einsum("nji,j->ni", np.asarray(T_base_sensor, float)[:, :3, :3], gravity_base)
    design = _design(result, g_sensor)
    q, tcp, sensor = candidate_poses(robot, candidates, seed) if pool is None else pool
    if not len(q):
        raise InputError(f"no candidate pose of the {robot} keeps the TCP {MIN_TCP_HEIGHT_M} m above the table")
    g_cand = np.einsum("nji,j->ni", sensor[:, :3, :3], gravity_base)
    out: list[SuggestedPose] = []
    taken: set[int] = set()
    chosen = list(g_sensor)
    for _ in range(n):
        best = None
        for j in range(len(q)):
            if j in taken or not _spans(np.array([*chosen, g_cand[j]])):
                continue
            _, _, ratio = design.add(g_cand[j]).intervals(result.mass, result.com)
            if best is None or ratio < best[0]:
                best = (ratio, j)
        if best is None:
            raise InputError(f"only {len(out)} of the {len(q)} candidate poses keep the orientations spread; "
                             "record more varied ones by hand")
        j = best[1]
        taken.add(j)
        chosen.append(g_cand[j])
        design = design.add(g_cand[j])
        half, name, ratio = design.intervals(result.mass, result.com)
        estimate = {"mass": [result.mass], "com": list(result.com), "force_bias": list(result.force_bias),
                    "torque_bias": list(result.torque_bias)}
        predicted: dict[str, list] = {k: [[float(v - h), float(v + h)] for v, h in zip(estimate[k], half[k],
                                                                                        strict=True)] for k in half}
        predicted["mass"] = predicted["mass"][0]  # a scalar's interval, as the result's uncertainty writes it
        out.append(SuggestedPose([float(x) for x in q[j]], tcp[j].tolist(), sensor[j].tolist(), predicted, name,
                                 ratio))
    return out
