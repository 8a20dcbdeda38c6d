"""How well a tracker stream knows its path: the jitter estimated from the stream itself, and draws of the
TCP path error that jitter leaves after the mapping's smoothing.

**Estimate.** A tracker's pose noise is white at its sample rate (a Vive: 60 Hz), while the hand's path
is smooth at that rate. The second difference of three equally spaced samples,
``d2_k = x_k+1 - 2 x_k + x_k-1``, then carries ``6 sigma^2`` of white noise of sd ``sigma`` plus the
path's own ``a dt^2`` (a hand accelerating at 1 m/s^2 adds 0.28 mm at 60 Hz, and only while it
accelerates). The median absolute deviation of ``d2`` over the stream is robust to those stretches:
``sigma = 1.4826 MAD(d2) / sqrt(6)`` per position axis, and the same of the relative rotation
vectors' differences per rotation axis (the tracker's frame). Triples across a dropout or an uneven
spacing are skipped. On a simulated demo whose tracker jitters by 0.289 mm and 0.029 deg per axis it
reads 0.28-0.31 mm and 0.033-0.037 deg (the rotation's own curvature adds a little).

**Draw.** The tracker's pose at each sample is ``T_world_tracker exp6(xi)``, ``xi ~ N(0, diag(sigma^2))``
in the tracker frame; the TCP it implies is ``T_world_tcp (T_tracker_tcp^-1 exp6(xi) T_tracker_tcp)``,
so the TCP's error is the twist ``log6(T_tracker_tcp^-1 exp6(xi) T_tracker_tcp)`` in the TCP frame (the
rotation's share grows with the lever arm to the TCP). The mapping interpolates the samples onto its
clock and low-passes the path (``smooth_hz``, zero-phase Butterworth), which is linear in small twists:
a draw is the twists interpolated onto the caller's clock and low-passed as the mapping does. A
0.29-mm, 0.029-deg jitter at 60 Hz through the 12-Hz smoothing leaves 0.19 mm per axis at the TCP;
the robot's TCP in a MuJoCo replay of that demo lies 0.22-0.23 mm per axis from the demo's true path.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from scipy.spatial.transform import Rotation

from ..stats import MAD_TO_SD
from .episode_sync import interpolate_columns
from .resample import zero_phase_lowpass


@dataclass(frozen=True)
class TrackerJitter:
    """A tracker stream's white pose noise: per axis of the tracker frame."""

    sd_m: np.ndarray
    """(3,) position sd (m)."""
    sd_rad: np.ndarray
    """(3,) rotation sd (rad)."""
    rate_hz: float
    """The stream's median sample rate."""
    samples: int
    """Triples the estimate is drawn from."""

    def as_dict(self) -> dict:
        return {"sd_mm": [float(v) * 1e3 for v in self.sd_m], "sd_deg": [float(np.degrees(v)) for v in self.sd_rad],
                "rate_hz": float(self.rate_hz), "samples": int(self.samples)}


def estimate_jitter(time: np.ndarray, xyzquat: np.ndarray, spacing_tol: float = 0.2) -> TrackerJitter:
    """The jitter of a tracker stream ``(N,)`` times (s), ``(N, 7)`` poses ``[x, y, z, qx, qy, qz, qw]``
    (module docstring). ``spacing_tol``: the largest relative difference between a triple's two intervals,
    and of either from the median interval, for the triple to count."""
    t = np.asarray(time, float)
    x = np.asarray(xyzquat, float)
    if len(t) < 3 or x.shape != (len(t), 7):
        raise ValueError(f"a jitter estimate needs (N >= 3, 7) poses, got {x.shape}")
    dt = np.diff(t)
    h = float(np.median(dt))
    ok = ((np.abs(dt[1:] - dt[:-1]) <= spacing_tol * h) & (np.abs(dt[1:] - h) <= spacing_tol * h)
          & (np.abs(dt[:-1] - h) <= spacing_tol * h))
    if ok.sum() < 3:
        raise ValueError("a jitter estimate needs at least three evenly spaced sample triples")
    p = x[:, :3]
    d2 = (p[2:] - 2 * p[1:-1] + p[:-2])[ok]
    R = Rotation.from_quat(x[:, 3:])
    steps = (R[:-1].inv() * R[1:]).as_rotvec()  # each interval's relative rotation, in the earlier frame
    d2r = (steps[1:] - steps[:-1])[ok]

    def robust_sd(d: np.ndarray) -> np.ndarray:
        return MAD_TO_SD * np.median(np.abs(d - np.median(d, axis=0)), axis=0) / np.sqrt(6.0)

    return TrackerJitter(robust_sd(d2), robust_sd(d2r), 1.0 / h, int(ok.sum()))


def draw_tcp_path_error(jitter: TrackerJitter, sample_times: np.ndarray, T_tracker_tcp: np.ndarray,
                        clock: np.ndarray, smooth_hz: float | None, rng: np.random.Generator) -> np.ndarray:
    """``(len(clock), 6)`` one draw of the TCP path's error twists ``[v, w]`` (TCP frame; m, rad) on ``clock``
    (uniform, s): white tracker jitter at ``sample_times`` carried to the TCP through ``T_tracker_tcp`` (4, 4),
    interpolated and low-passed at ``smooth_hz`` as the mapping smooths (None: not smoothed)."""
    n = len(sample_times)
    xi = np.concatenate([rng.normal(0.0, 1.0, (n, 3)) * jitter.sd_m, rng.normal(0.0, 1.0, (n, 3)) * jitter.sd_rad],
                        axis=1)
    M = pin.SE3(np.asarray(T_tracker_tcp, float))
    M_inv = M.inverse()
    twists = np.array([pin.log6(M_inv * pin.exp6(v) * M).vector for v in xi])
    on_clock = interpolate_columns(sample_times, twists, clock)
    if smooth_hz:
        rate = 1.0 / float(np.median(np.diff(clock)))
        on_clock = zero_phase_lowpass(on_clock, rate, smooth_hz)
    return on_clock


def apply_path_error(T_world_tcp: np.ndarray, twists: np.ndarray) -> np.ndarray:
    """``(N, 4, 4)`` the poses ``T_world_tcp (N, 4, 4)`` each moved by its error twist ``(N, 6)`` (TCP frame)."""
    return np.stack([T @ pin.exp6(v).homogeneous for T, v in zip(T_world_tcp, twists, strict=True)])
