"""Constant clock offsets between two streams, by cross-correlation.

Two 1-D signals that respond to the same motion (tracker speed against robot TCP
speed, or against F/T magnitude) are interpolated onto one fine grid (the faster
stream's rate), normalised, and cross-correlated; the lag of the peak, refined by
a parabola through its neighbours, is the offset. This is how UMI calibrates
latency.

Sign: ``offset_s > 0`` means stream B lags stream A, ``x_b(t) ~ x_a(t - offset_s)``;
correct B with ``t_b - offset_s``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import signal


@dataclass(frozen=True)
class OffsetEstimate:
    offset_s: float
    """Lag of B behind A (s); subtract from B's timestamps to align."""
    correlation: float
    """Normalised cross-correlation at the peak (1 = identical shape)."""
    grid_rate_hz: float


def _native_rate(timestamps: np.ndarray) -> float:
    return 1.0 / float(np.median(np.diff(timestamps)))


def estimate_clock_offset(t_a: np.ndarray, x_a: np.ndarray, t_b: np.ndarray, x_b: np.ndarray, *,
                          max_lag_s: float = 0.5, grid_rate_hz: float | None = None) -> OffsetEstimate:
    """Offset of B relative to A from the peak of their normalised cross-correlation.

    ``x_a``/``x_b`` are ``(N,)`` or ``(N, k)`` with matching columns (e.g. the three axes of an
    acceleration): the columns' correlations are pooled (the normalised correlation of the
    flattened signals), so every axis votes with its own energy.
    """
    t_a, x_a, t_b, x_b = (np.asarray(v, dtype=np.float64) for v in (t_a, x_a, t_b, x_b))
    x_a = x_a.reshape(len(x_a), -1)
    x_b = x_b.reshape(len(x_b), -1)
    if x_a.shape[1] != x_b.shape[1]:
        raise ValueError("the two signals have different numbers of columns")
    rate = grid_rate_hz or max(_native_rate(t_a), _native_rate(t_b))
    start, end = max(t_a[0], t_b[0]), min(t_a[-1], t_b[-1])
    if end - start <= 2 * max_lag_s:
        raise ValueError("streams overlap too little for the requested maximum lag")
    grid = start + np.arange(int((end - start) * rate)) / rate
    a = np.stack([np.interp(grid, t_a, col) for col in x_a.T], axis=1)
    b = np.stack([np.interp(grid, t_b, col) for col in x_b.T], axis=1)
    a = (a - a.mean(axis=0)) / (np.linalg.norm(a - a.mean(axis=0)) or 1.0)
    b = (b - b.mean(axis=0)) / (np.linalg.norm(b - b.mean(axis=0)) or 1.0)
    corr = np.sum([signal.correlate(b[:, j], a[:, j], mode="full", method="fft") for j in range(a.shape[1])], axis=0)
    lags = signal.correlation_lags(len(b), len(a), mode="full")
    window = np.abs(lags) <= max_lag_s * rate
    corr_w, lags_w = corr[window], lags[window]
    k = int(np.argmax(corr_w))
    shift = float(lags_w[k])
    if 0 < k < len(corr_w) - 1:
        y0, y1, y2 = corr_w[k - 1], corr_w[k], corr_w[k + 1]
        denom = y0 - 2 * y1 + y2
        if denom < 0:
            shift += 0.5 * (y0 - y2) / denom
    return OffsetEstimate(shift / rate, float(corr_w[k]), rate)


def pose_speed(timestamps: np.ndarray, xyzquat: np.ndarray) -> np.ndarray:
    """Translational speed (m/s) of a pose stream by central differences."""
    return np.linalg.norm(np.gradient(np.asarray(xyzquat)[:, :3], np.asarray(timestamps), axis=0), axis=1)


def vector_magnitude(data: np.ndarray, columns: slice = slice(0, 3)) -> np.ndarray:
    """Euclidean norm of selected columns (default: the force part of a wrench)."""
    return np.linalg.norm(np.asarray(data)[:, columns], axis=1)
