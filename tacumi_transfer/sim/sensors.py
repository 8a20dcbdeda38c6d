"""Sensor models of the handheld rig: F/T (1 kHz), Vive tracker (60 Hz), tactile (16.67 Hz), camera.

Each model takes ground-truth signals and a seeded generator and returns what
the sensor would record, with its documented imperfections.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import cache

import numpy as np

from ..transforms import perturb_pose
from ..wrench import payload_wrench  # noqa: F401  (the sensor model's tool load)

# --- F/T --------------------------------------------------------------------------------------

@dataclass(frozen=True)
class FtNoiseModel:
    """SensONE-class sensor: white noise, constant bias, slow drift."""

    force_noise_n: float = 0.04
    torque_noise_nm: float = 0.0015
    force_bias_n: float = 1.0
    """Standard deviation of the per-episode constant force bias."""
    torque_bias_nm: float = 0.05
    drift_force_n: float = 0.15
    """Amplitude of the slow thermal drift over an episode."""
    drift_torque_nm: float = 0.005


def trigger_artefact(t: np.ndarray, intervals: list[tuple[float, float, int]], rng: np.random.Generator) -> np.ndarray:
    """``(N, 6)`` transient wrench from trigger actions on the handle (sensor frame).

    ``pull``: the index finger squeezes the trigger; a force ramps up along the
    handle and a torque about the jaw axis, held until the lock engages.
    ``lock``: a short ratchet click (damped 60-90 Hz ring). ``release``: the
    trigger springs back, a sharp spike decaying in ~50 ms. Once locked the jaw
    force is carried by the lock, so nothing remains between events.
    """
    out = np.zeros((len(t), 6))
    for start, end, kind in intervals:
        inside = (t >= start) & (t < end + 0.08)
        tau = t[inside] - start
        direction = rng.normal(size=6) * np.array([0.6, 0.6, 1.0, 0.03, 0.03, 0.01])
        if kind == 1:  # pull
            ramp = np.clip(tau / max(end - start, 1e-3), 0, 1) * (t[inside] < end)
            out[inside] += np.outer(ramp * rng.uniform(2.0, 4.0), direction / np.linalg.norm(direction[:3]))
        elif kind == 2:  # lock
            f = rng.uniform(60, 90)
            ring = np.exp(-tau / 0.015) * np.sin(2 * np.pi * f * tau)
            out[inside] += np.outer(ring * rng.uniform(3.0, 6.0), direction / np.linalg.norm(direction[:3]))
        elif kind == 3:  # release
            spike = np.exp(-tau / 0.02) * (1 - np.exp(-tau / 0.003))
            out[inside] += np.outer(spike * rng.uniform(4.0, 8.0), direction / np.linalg.norm(direction[:3]))
    return out


def ft_reading(t: np.ndarray, wrench_true: np.ndarray, model: FtNoiseModel, rng: np.random.Generator,
               duration: float) -> tuple[np.ndarray, np.ndarray]:
    """Add bias, drift and white noise; returns ``(reading, bias)`` with bias ``[f_b, tau_b]``."""
    bias = np.concatenate([rng.normal(0, model.force_bias_n, 3), rng.normal(0, model.torque_bias_nm, 3)])
    phase = rng.uniform(0, 2 * np.pi, 6)
    slow = np.sin(2 * np.pi * t[:, None] / (1.5 * duration) + phase)  # less than one cycle per episode
    drift = slow * np.array([model.drift_force_n] * 3 + [model.drift_torque_nm] * 3)
    noise = np.concatenate([rng.normal(0, model.force_noise_n, (len(t), 3)),
                            rng.normal(0, model.torque_noise_nm, (len(t), 3))], axis=1)
    return wrench_true + bias + drift + noise, bias


# --- tracker ----------------------------------------------------------------------------------

@dataclass(frozen=True)
class TrackerNoiseModel:
    rate_hz: float = 60.0
    jitter_m: float = 5e-4
    jitter_rad: float = np.radians(0.05)
    latency_s: tuple[float, float] = (0.010, 0.025)
    timestamp_jitter_s: float = 3e-4
    dropout_probability: float = 0.002
    """Chance per frame that a dropout starts."""
    dropout_frames: tuple[int, int] = (2, 6)

    def without_jitter(self) -> TrackerNoiseModel:
        """This tracker with exact poses: no pose jitter. Its latency, timestamp jitter and dropouts
        stay, so it draws the same random numbers, and a demo generated with it from the same seed
        is the same demo (physics, F/T, labels) with only the tracker poses exact. Given the true
        latency, the mapping then sees the true TCP path but for the timestamps' 0.3 ms jitter: the
        measurement chain's share of a replay's difference is what the two demos' replays differ
        by (``benchmarks/bench_replay_fidelity.py``)."""
        return replace(self, jitter_m=0.0, jitter_rad=0.0)


def tracker_sample_times(duration: float, model: TrackerNoiseModel, rng: np.random.Generator) -> np.ndarray:
    """Receive times at ``rate_hz`` with jitter, minus dropped frames."""
    n = int(duration * model.rate_hz)
    t = np.arange(n) / model.rate_hz + rng.normal(0, model.timestamp_jitter_s, n)
    t = np.maximum.accumulate(t + 1e-6 * np.arange(n))  # strictly increasing
    keep = np.ones(n, dtype=bool)
    for i in np.flatnonzero(rng.random(n) < model.dropout_probability):
        keep[i:i + rng.integers(*model.dropout_frames, endpoint=True)] = False
    keep[0] = keep[-1] = True
    return t[keep]


def jitter_poses(T: np.ndarray, model: TrackerNoiseModel, rng: np.random.Generator) -> np.ndarray:
    return np.stack([perturb_pose(pose, rng, model.jitter_m, model.jitter_rad) for pose in T])


# --- tactile ----------------------------------------------------------------------------------

@dataclass(frozen=True)
class TactileModel:
    height: int = 40
    width: int = 32
    gel_height_m: float = 0.020
    """Gel size mapped onto the image (GelSight Mini: about 18 x 24 mm)."""
    gel_width_m: float = 0.016
    markers: tuple[int, int] = (7, 6)
    shear_m_per_n: float = 2.5e-4
    """Marker displacement per newton of tangential force."""
    rotation_rad_per_nm: float = 6.0
    """Marker-field rotation per Nm of torque about the gel normal."""
    noise: float = 2.0


@cache
def _gel_grid(model: TactileModel) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(x_m (H, W), y_m (H, W), mx (M,), my (M,))``: each pixel's gel coordinates (m) and the markers' rest
    positions; fixed per model, so made once."""
    H, W = model.height, model.width
    ys, xs = np.mgrid[0:H, 0:W]
    y_m = (ys - (H - 1) / 2) / H * model.gel_height_m
    x_m = (xs - (W - 1) / 2) / W * model.gel_width_m
    gy, gx = np.meshgrid(np.linspace(-0.4, 0.4, model.markers[0]) * model.gel_height_m,
                         np.linspace(-0.4, 0.4, model.markers[1]) * model.gel_width_m, indexing="ij")
    grid = (x_m, y_m, gx.ravel(), gy.ravel())
    for a in grid:
        a.flags.writeable = False
    return grid


def render_tactile(model: TactileModel, in_contact: bool, cable_dir_xy: np.ndarray, shear_n: np.ndarray,
                   torque_normal_nm: float, press: float, rng: np.random.Generator) -> np.ndarray:
    """One ``(H, W, 3)`` uint8 GelSight-like frame.

    The gel shows the cable's imprint (a bright ridge along its direction, deeper with ``press``
    in 0..1), markers displaced by the shear and rotated by the torque; nothing when open. Each
    marker is an isotropic Gaussian blob, ``exp(-((x - cx)^2 + (y - cy)^2) / 1.2)`` in pixels, which
    factors into a row and a column profile: the sum over the markers is one ``(H, M) @ (M, W)`` product.
    """
    H, W = model.height, model.width
    x_m, y_m, mx, my = _gel_grid(model)
    img = np.empty((H, W, 3))
    img[:] = (120.0, 125.0, 135.0)
    if in_contact:
        d = cable_dir_xy / (np.linalg.norm(cable_dir_xy) + 1e-12)
        dist = np.abs(x_m * d[1] - y_m * d[0])
        ridge = np.exp(-(dist / 0.0015) ** 2) * (0.4 + 0.6 * press)
        img += ridge[..., None] * np.array([90.0, 80.0, 60.0])
        angle = model.rotation_rad_per_nm * torque_normal_nm
        c, s = np.cos(angle), np.sin(angle)
        mx, my = c * mx - s * my + model.shear_m_per_n * shear_n[0], s * mx + c * my + model.shear_m_per_n * shear_n[1]
    px = mx / model.gel_width_m * W + (W - 1) / 2
    py = my / model.gel_height_m * H + (H - 1) / 2
    rows = np.exp(-(np.arange(H)[:, None] - py) ** 2 / 1.2)  # (H, M)
    cols = np.exp(-(px[:, None] - np.arange(W)) ** 2 / 1.2)  # (M, W)
    blobs = rows @ cols
    img -= np.clip(blobs, 0, 1)[..., None] * 100.0
    img += rng.normal(0, model.noise, img.shape)
    return np.clip(img, 0, 255).astype(np.uint8)


def tactile_from_grasp(model: TactileModel, R_world_tactile: np.ndarray, cable_dir_world: np.ndarray | None,
                       wrench_hand_on_cable_world: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """One gel frame of a fingertip whose jaw holds the cable (``cable_dir_world`` None when open).

    The gel feels the reaction of the hand's grasp wrench (world axes, about the TCP):
    its shear in the gel plane and its torque about the gel normal.
    """
    if cable_dir_world is None:
        return render_tactile(model, False, np.array([1.0, 0.0]), np.zeros(2), 0.0, 0.0, rng)
    R = R_world_tactile
    cable_dir = R.T @ cable_dir_world
    force_on_gel = R.T @ (-wrench_hand_on_cable_world[:3])
    torque_on_gel = R.T @ (-wrench_hand_on_cable_world[3:])
    return render_tactile(model, True, cable_dir[:2], force_on_gel[:2], float(torque_on_gel[2]), 0.7, rng)


# --- camera -----------------------------------------------------------------------------------

@dataclass(frozen=True)
class CameraModel:
    width: int = 64
    height: int = 48
    rate_hz: float = 60.0
    eye: tuple[float, float, float] = (0.42, -0.52, 0.42)
    target: tuple[float, float, float] = (0.42, 0.02, 0.02)
    fov_deg: float = 50.0

    def matrices(self) -> tuple[np.ndarray, np.ndarray]:
        import pybullet

        view = np.array(pybullet.computeViewMatrix(self.eye, self.target, [0, 0, 1])).reshape(4, 4, order="F")
        proj = np.array(pybullet.computeProjectionMatrixFOV(self.fov_deg, self.width / self.height, 0.05, 3.0))
        return view, proj.reshape(4, 4, order="F")
