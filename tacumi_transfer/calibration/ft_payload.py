"""F/T sensor bias and payload identification, and gravity/inertia compensation.

Static model (Kubus et al. 2008, static part): in orientation ``i`` the sensor
reads the payload's weight plus a constant bias,

    f_i   = m g_i + f_b
    tau_i = c x (m g_i) + tau_b = -[g_i]x (m c) + tau_b,     g_i = R_base_sensor_i^T g_base

which is linear in ``phi = [m, m c (3), f_b (3), tau_b (3)]`` (10 parameters):

    [f_i; tau_i] = [[g_i, 0, I, 0], [0, -[g_i]x, 0, I]] phi

solved by least squares over all orientations. The gravity directions seen in
the sensor frame must span 3-D or ``c`` and the biases are not separable.

Uncertainty. The force rows involve only ``[m, f_b]`` and the torque rows only
``[m c, tau_b]``, so the fit is two independent least-squares problems, each with
its own noise: ``A_f x_f = b_f`` (3N rows, 4 unknowns) and ``A_t x_t = b_t``
(3N rows, 6 unknowns). With white noise of unknown variance in each,

    Cov(x) = s^2 (A^T A)^-1,    s^2 = |A x - b|^2 / (3N - p),

and ``(x_k - x_k,true) / sd_k`` follows Student's t with ``3N - p`` degrees of
freedom: the 95 % interval is ``x_k +- t_0.975 sd_k`` (exact for a linear model
with Gaussian noise). The centre of mass ``c = (m c) / m`` takes the delta method,
``Cov(c) = Cov(mc)/m^2 + c c^T var(m)/m^2`` (``m`` and ``m c`` come from separate
rows, hence independent).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..errors import DegenerateMotionError, InputError
from ..stats import student_t
from ..wrench import Payload


@dataclass
class FtCalibrationResult:
    mass: float
    com: np.ndarray
    """Centre of mass of the payload in the sensor frame (m)."""
    force_bias: np.ndarray
    torque_bias: np.ndarray
    residual_force_n: np.ndarray
    """Per-sample force residual norm (N)."""
    residual_torque_nm: np.ndarray
    condition_number: float
    covariance: np.ndarray | None = None
    """(10, 10) covariance of ``phi = [m, m c, f_b, tau_b]`` (module docstring); None below 11 samples."""
    dof: tuple[int, int] = (0, 0)
    """Degrees of freedom of the force and the torque fit (``3N - 4``, ``3N - 6``)."""

    def intervals(self, level: float = 0.95) -> dict[str, list]:
        """Per parameter ``[lo, hi]`` at ``level``: ``mass`` (kg), ``com`` (m, per axis), ``force_bias`` (N),
        ``torque_bias`` (N m); Student-t quantiles of each fit's degrees of freedom (module docstring)."""
        if self.covariance is None:
            return {}
        sd = np.sqrt(np.diag(self.covariance))
        t_f, t_t = (student_t(level, d) for d in self.dof)
        m = self.mass
        cov_mc = self.covariance[MASS_COM, MASS_COM]
        var_m = self.covariance[0, 0]
        sd_com = np.sqrt(np.diag(cov_mc) / m ** 2 + self.com ** 2 * var_m / m ** 2)
        half_t_mass = t_f * sd[0]

        def around(values, half):
            return [[float(v - h), float(v + h)] for v, h in zip(values, half, strict=True)]

        return {"mass": [float(m - half_t_mass), float(m + half_t_mass)],
                "com": around(self.com, t_t * sd_com),
                "force_bias": around(self.force_bias, t_f * sd[FORCE_BIAS]),
                "torque_bias": around(self.torque_bias, t_t * sd[TORQUE_BIAS])}

    @property
    def rms_force_n(self) -> float:
        return float(np.sqrt(np.mean(self.residual_force_n ** 2)))

    @property
    def rms_torque_nm(self) -> float:
        return float(np.sqrt(np.mean(self.residual_torque_nm ** 2)))

    def payload(self, inertia_com: np.ndarray | None = None) -> Payload:
        return Payload(self.mass, self.com, np.zeros((3, 3)) if inertia_com is None else inertia_com)


MAX_PAYLOAD_KG = 20.0
MASS, MASS_COM, FORCE_BIAS, TORQUE_BIAS = slice(0, 1), slice(1, 4), slice(4, 7), slice(7, 10)
"""Where each unknown sits in ``phi = [m, m c (3), f_b (3), tau_b (3)]``."""
FORCE, TORQUE = slice(0, 3), slice(3, 6)


def regressor(g_sensor: np.ndarray) -> np.ndarray:
    """The 6x10 matrix mapping ``phi`` to ``[f; tau]`` for gravity ``g_sensor`` (sensor frame)."""
    Y = np.zeros((6, 10))
    Y[FORCE, MASS] = g_sensor[:, None]
    Y[TORQUE, MASS_COM] = -pin.skew(g_sensor)
    Y[FORCE, FORCE_BIAS] = np.eye(3)
    Y[TORQUE, TORQUE_BIAS] = np.eye(3)
    return Y


def check_orientations(g_sensor: np.ndarray, min_spread: float = 0.15) -> None:
    """Refuse orientation sets whose gravity directions (sensor frame) do not span 3-D."""
    if len(g_sensor) < 4:
        raise DegenerateMotionError(f"{len(g_sensor)} static orientations is too few: record at least 4 "
                                    "(10 or more recommended) with gravity along different sensor axes")
    directions = g_sensor / np.linalg.norm(g_sensor, axis=1, keepdims=True)
    s = np.linalg.svd(directions, compute_uv=False)
    if s[-1] / s[0] < min_spread:
        raise DegenerateMotionError(
            "gravity stays in a plane or along one direction of the sensor frame: add orientations with the "
            "tool pointing down, sideways along x and along y, and tilted between them")


def identify_payload(T_base_sensor, wrench_sensor, gravity_base=(0.0, 0.0, -9.81)) -> FtCalibrationResult:
    """Least-squares bias and payload from static samples (see module docstring)."""
    T = np.asarray(T_base_sensor, dtype=np.float64)
    W = np.asarray(wrench_sensor, dtype=np.float64)
    g = np.asarray(gravity_base, dtype=np.float64)
    if len(T) != len(W):
        raise InputError(f"{len(T)} poses for {len(W)} wrenches")
    g_sensor = np.einsum("nji,j->ni", T[:, :3, :3], g)  # R^T g
    check_orientations(g_sensor)
    A = np.concatenate([regressor(gs) for gs in g_sensor])
    b = W.reshape(-1)
    phi = np.linalg.lstsq(A, b, rcond=None)[0]
    mass = float(phi[0])
    if mass <= 0:
        raise InputError(f"identified payload mass {mass:.4f} kg is not positive: check the gravity vector "
                         "and the sign of the wrench readings")
    if mass > MAX_PAYLOAD_KG:
        raise InputError(f"identified payload mass {mass:.1f} kg is implausible for a handheld gripper (over "
                         f"{MAX_PAYLOAD_KG:g} kg): wrenches in mN or Nmm, or gravity not in m/s^2?")
    r = (A @ phi - b).reshape(-1, 6)
    covariance, dof = _covariance(A, r, len(W))
    return FtCalibrationResult(mass, phi[MASS_COM] / mass, phi[FORCE_BIAS], phi[TORQUE_BIAS],
                               np.linalg.norm(r[:, FORCE], axis=1), np.linalg.norm(r[:, TORQUE], axis=1),
                               float(np.linalg.cond(A)), covariance, dof)


@dataclass
class MountRotationFit:
    """The F/T mount's rotation from a gravity sweep: ``C`` with ``T_base_sensor,true = T_base_sensor C``."""

    rotvec_deg: np.ndarray
    """C's rotation vector (deg, sensor axes)."""
    ci_deg: np.ndarray
    """(3, 2) 95 % interval per axis (deg)."""
    payload: FtCalibrationResult
    """The payload fit in the corrected sensor frame."""


def identify_mount_rotation(T_base_sensor, wrench_sensor, gravity_base=(0.0, 0.0, -9.81),
                            level: float = 0.95) -> MountRotationFit:
    """The sensor's mount rotation ``C`` beside mass, centre of mass and biases, from static orientations.

    The wrench's direction under gravity fixes the sensor's attitude: with ``g_i = (R_i C)^T g``, the force
    rows ``f_i = m g_i + f_b`` determine ``C`` once gravity spans 3-D in the sensor frame (a sweep). For a
    given ``C`` the payload is the linear fit of :func:`identify_payload`, so ``C`` is found by nonlinear least
    squares over that fit's residuals (variable projection), force and torque rows each scaled by their noise
    (from a first fit at ``C = I``). The interval is from the Jacobian of the weighted residuals in all 13
    unknowns, Student t of ``6N - 13`` degrees of freedom.
    """
    from scipy.optimize import least_squares

    T = np.asarray(T_base_sensor, dtype=np.float64)
    W = np.asarray(wrench_sensor, dtype=np.float64)
    g = np.asarray(gravity_base, dtype=np.float64)
    n = len(W)

    def noise(fit: FtCalibrationResult) -> np.ndarray:  # per-axis sd of the force and the torque rows
        return np.repeat([max(fit.rms_force_n, 1e-9), max(fit.rms_torque_nm, 1e-12)], 3) / np.sqrt(3)

    def stacked(theta):
        R = T[:, :3, :3] @ pin.exp3(theta)
        g_sensor = np.einsum("nji,j->ni", R, g)
        return np.concatenate([regressor(gs) for gs in g_sensor])

    b = W.reshape(-1)

    def corrected(theta) -> np.ndarray:
        C = np.eye(4)
        C[:3, :3] = pin.exp3(theta)
        return T @ C

    theta = np.zeros(3)
    fit = identify_payload(T, W, g)
    for _ in range(2):  # the second pass weighs the rows by the noise of the corrected fit, not the misfit's
        weights = np.tile(1.0 / noise(fit), n)

        def residual(th, weights=weights):
            A = stacked(th) * weights[:, None]
            phi = np.linalg.lstsq(A, b * weights, rcond=None)[0]
            return A @ phi - b * weights

        theta = least_squares(residual, theta, method="lm").x
        fit = identify_payload(corrected(theta), W, g)
    # Jacobian in [theta, phi] of the weighted residuals: theta by central differences, phi exactly (A).
    A = stacked(theta) * weights[:, None]
    phi = np.concatenate([[fit.mass], fit.mass * fit.com, fit.force_bias, fit.torque_bias])

    def model(th):
        return (stacked(th) * weights[:, None]) @ phi

    h = 1e-6
    J_theta = np.stack([(model(theta + h * e) - model(theta - h * e)) / (2 * h) for e in np.eye(3)], axis=1)
    J = np.hstack([J_theta, A])
    r = A @ phi - b * weights
    dof = J.shape[0] - J.shape[1]
    cov = float(r @ r) / dof * np.linalg.inv(J.T @ J)
    half = student_t(level, dof) * np.degrees(np.sqrt(np.diag(cov)[:3]))
    rot = np.degrees(theta)
    return MountRotationFit(rot, np.stack([rot - half, rot + half], axis=1), fit)


def _covariance(A: np.ndarray, residual: np.ndarray, n: int) -> tuple[np.ndarray | None, tuple[int, int]]:
    """``Cov(phi)`` of the two decoupled fits (module docstring) from the stacked regressor ``A`` (6N, 10) and
    the residuals ``(N, 6)``; None when a fit has no degree of freedom left."""
    rows = A.reshape(n, 6, 10)
    cov = np.zeros((10, 10))
    dof = []
    for part, cols in ((FORCE, np.r_[MASS, FORCE_BIAS]), (TORQUE, np.r_[MASS_COM, TORQUE_BIAS])):
        a = rows[:, part][:, :, cols].reshape(-1, len(cols))
        d = a.shape[0] - len(cols)
        if d <= 0:
            return None, (0, 0)
        s2 = float(np.sum(residual[:, part] ** 2)) / d
        cov[np.ix_(cols, cols)] = s2 * np.linalg.inv(a.T @ a)
        dof.append(d)
    return cov, (dof[0], dof[1])


def gravity_wrench(payload: Payload, R_base_sensor: np.ndarray, gravity_base) -> np.ndarray:
    """``(N, 6)`` wrench of the payload's weight on the sensor, sensor frame (Pinocchio ``Inertia * g``)."""
    inertia = payload.as_pinocchio()
    R = np.asarray(R_base_sensor).reshape(-1, 3, 3)
    g = np.asarray(gravity_base, dtype=np.float64)
    return np.stack([(inertia * pin.Motion(r.T @ g, np.zeros(3))).vector for r in R])


def compensate(wrench_sensor, R_base_sensor, payload: Payload, force_bias, torque_bias,
               gravity_base=(0.0, 0.0, -9.81), velocity_sensor=None, acceleration_sensor=None) -> np.ndarray:
    """External contact wrench on the tool, in the sensor frame.

    ``reading = bias + I (g - a) - v x* (I v) + w_ext``, with the payload's spatial
    inertia ``I`` (Pinocchio), its spatial velocity ``v`` and classical spatial
    acceleration ``a`` (sensor frame, ``[linear, angular]``), so
    ``w_ext = reading - bias - I (g - a) + v x* (I v)``. Without velocities and
    accelerations only gravity is removed (quasi-static).
    """
    W = np.asarray(wrench_sensor, dtype=np.float64).reshape(-1, 6)
    R = np.asarray(R_base_sensor, dtype=np.float64).reshape(-1, 3, 3)
    if len(R) == 1 and len(W) > 1:
        R = np.repeat(R, len(W), axis=0)
    out = W - np.concatenate([force_bias, torque_bias]) - gravity_wrench(payload, R, gravity_base)
    if acceleration_sensor is not None:
        inertia = payload.as_pinocchio()
        acc = np.asarray(acceleration_sensor, dtype=np.float64).reshape(-1, 6)
        vel = np.zeros_like(acc) if velocity_sensor is None else np.asarray(velocity_sensor).reshape(-1, 6)
        for k in range(len(out)):
            v = pin.Motion(vel[k])
            inertial = inertia * pin.Motion(acc[k]) + v.cross(inertia * v)
            out[k] += inertial.vector
    return out
