"""Each tracker's latency from a motion the robot makes with it: the time shift that best aligns angular speeds.

The hand-eye session bolts the gripper (with its tracker) to the robot's flange. When the robot then
moves through a continuous motion, both clocks see one rigid rotation: the flange's poses stamped
by the robot's clock, ``R_base_flange(t)``, and the tracker's stamped by the tracker's own,
``R_world_tracker(s)`` with ``s = t + L`` (``L``: the tracker's latency, what ``map`` removes from its
timestamps). The tracker is fixed to the flange (``R_world_tracker = R_world_base R_base_flange X``),
so the relative rotation over any interval is the same rigid motion seen from two frames, and its
angle is frame-invariant:

    angle(R_tracker(s_i)^T R_tracker(s_j)) = angle(R_flange(s_i - L)^T R_flange(s_j - L)).

Over each pair of consecutive tracker samples this gives the mean angular speed; the estimate of
``L`` is the shift ``tau`` maximising the Pearson correlation of the tracker's speeds with the
flange's over the same (shifted) intervals, found on a grid of ``grid_s`` and refined by a parabola
through the peak's neighbours. No hand-eye result is needed (magnitudes ignore ``X`` and the world
frame), so the latency can be measured before or after ``calibrate tracker``.

**Uncertainty**: a block bootstrap over ``block_s`` blocks of tracker intervals (the correlation's
sums are kept per block and shift, so a replicate is a weighted sum), widened for the number of
blocks as the mount estimate's (:func:`tacumi_transfer.stats.small_sample_widening`). The motion
must make the angular speed vary (a constant speed has no shift to find): ``correlation`` below
:data:`MIN_CORRELATION` is refused.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from ..errors import InputError
from ..stats import small_sample_widening, widened_percentiles

MIN_CORRELATION = 0.8
"""Below this peak correlation the motion does not tell the latency (too little change of angular speed)."""


@dataclass(frozen=True)
class LatencyOptions:
    search_s: tuple[float, float] = (-0.05, 0.15)
    """Shifts searched (s): the Vive reports 10-25 ms late; a negative latency would be a clock offset."""
    grid_s: float = 5e-4
    block_s: float = 1.0
    bootstrap: int = 400
    seed: int = 0


@dataclass
class LatencyFit:
    latency_s: float
    ci_s: tuple[float, float]
    """95 % interval (block bootstrap, widened for few blocks)."""
    correlation: float
    """Pearson correlation of the two angular-speed series at the estimate."""
    intervals: int
    """Tracker sample intervals used."""

    def as_dict(self) -> dict:
        return {"latency_ms": self.latency_s * 1e3, "ci_ms": [v * 1e3 for v in self.ci_s],
                "correlation": self.correlation, "intervals": self.intervals}


def _angles(R: Rotation) -> np.ndarray:
    """(N-1,) rotation angles between consecutive rotations (rad)."""
    return (R[:-1].inv() * R[1:]).magnitude()


def estimate_latency(t_robot: np.ndarray, R_base_flange: np.ndarray, s_tracker: np.ndarray,
                     R_world_tracker: np.ndarray, options: LatencyOptions = LatencyOptions(), *,
                     file: str | None = None, stream: str | None = None) -> LatencyFit:
    """The tracker's latency behind the robot's clock (module docstring) from the flange's rotations
    ``R_base_flange`` (N, 3, 3) at robot times ``t_robot`` (N,) and the tracker's ``R_world_tracker`` (M, 3, 3) at
    its timestamps ``s_tracker`` (M,), both in seconds."""
    t = np.asarray(t_robot, float)
    s = np.asarray(s_tracker, float)
    if len(t) < 4 or len(s) < 4 or np.any(np.diff(t) <= 0) or np.any(np.diff(s) <= 0):
        raise InputError("a latency motion needs increasing timestamps and at least 4 poses per stream",
                         file=file, stream=stream)
    flange = Slerp(t, Rotation.from_matrix(np.asarray(R_base_flange, float)))
    tracker_speed = _angles(Rotation.from_matrix(np.asarray(R_world_tracker, float))) / np.diff(s)
    shifts = np.arange(options.search_s[0], options.search_s[1] + options.grid_s / 2, options.grid_s)
    # the tracker intervals whose shifted span lies inside the robot's recording for every shift searched
    inside = (s[:-1] - shifts.max() >= t[0]) & (s[1:] - shifts.min() <= t[-1])
    if inside.sum() < 20:
        raise InputError(f"the tracker's and the robot's recordings overlap by {int(inside.sum())} tracker intervals "
                         "(need 20)", file=file, stream=stream)
    a, b = s[:-1][inside], s[1:][inside]
    y = tracker_speed[inside]
    blocks = np.floor((a - a[0]) / options.block_s).astype(int)
    n_blocks = int(blocks.max()) + 1
    # per block and shift, the sums a Pearson correlation needs: n, x, y, xx, yy, xy
    sums = np.zeros((n_blocks, len(shifts), 6))
    for g, tau in enumerate(shifts):
        x = (flange(a - tau).inv() * flange(b - tau)).magnitude() / (b - a)
        for k, v in enumerate((np.ones_like(x), x, y, x * x, y * y, x * y)):
            sums[:, g, k] = np.bincount(blocks, weights=v, minlength=n_blocks)
    rho = _pearson(sums.sum(axis=0))
    g0 = int(np.argmax(rho))
    if not rho[g0] >= MIN_CORRELATION:
        raise InputError(f"the motion does not tell the latency: its angular speeds correlate at most "
                         f"{rho[g0]:.2f} (need {MIN_CORRELATION}); move through changing rotation speeds",
                         file=file, stream=stream)
    estimate = _refine(shifts, rho, g0)
    rng = np.random.default_rng(options.seed)
    boot = np.empty(options.bootstrap)
    for r in range(options.bootstrap):
        w = np.bincount(rng.integers(0, n_blocks, n_blocks), minlength=n_blocks).astype(float)
        rho_r = _pearson(np.tensordot(w, sums, axes=1))
        boot[r] = _refine(shifts, rho_r, int(np.argmax(rho_r)))
    lo, hi = widened_percentiles(boot, small_sample_widening(n_blocks))
    return LatencyFit(float(estimate), (float(lo), float(hi)), float(rho[g0]), int(inside.sum()))


def _pearson(S: np.ndarray) -> np.ndarray:
    """Correlations from sums ``(..., 6)`` of (1, x, y, xx, yy, xy)."""
    n, x, y, xx, yy, xy = np.moveaxis(S, -1, 0)
    cov = xy - x * y / n
    var = np.clip(xx - x * x / n, 1e-300, None) * np.clip(yy - y * y / n, 1e-300, None)
    return cov / np.sqrt(var)


def _refine(shifts: np.ndarray, rho: np.ndarray, g: int) -> float:
    """The peak of a parabola through the grid's maximum and its neighbours (the grid point at an edge)."""
    if g == 0 or g == len(shifts) - 1:
        return float(shifts[g])
    r0, r1, r2 = rho[g - 1], rho[g], rho[g + 1]
    denom = r0 - 2 * r1 + r2
    step = shifts[1] - shifts[0]
    return float(shifts[g] + (0.5 * (r0 - r2) / denom * step if denom < 0 else 0.0))
