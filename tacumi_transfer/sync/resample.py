"""Resampling rules that bring streams of different native rates onto one clock.

Each rule is a plain function of ``(timestamps, data, clock)``:

- :func:`bin_mean` -- F/T and other fast vectors: mean over the bin
  ``[t_k - T/2, t_k + T/2)`` around each clock tick (a boxcar anti-alias filter,
  never point sampling). For a sine of frequency ``f`` sampled at ``fs`` with
  ``M`` samples per bin the gain is the Dirichlet kernel
  ``|sin(pi f M / fs) / (M sin(pi f / fs))|`` (see :func:`bin_mean_gain`).
- :func:`lowpass_then_sample` -- a zero-phase Butterworth low-pass at the new
  Nyquist rate (scipy ``sosfiltfilt``) before interpolation: a sharper filter.
- :func:`interpolate_poses` -- positions linearly, rotations by slerp
  (``scipy.spatial.transform.Slerp``), never per element.
- :func:`nearest_previous` -- images and discrete state: the latest sample at or
  before each tick, with the sample's age.
- :func:`majority_labels` -- per-frame class ids: the most frequent id in the bin.
"""

from __future__ import annotations

import numpy as np
from scipy import signal
from scipy.spatial.transform import Rotation, Slerp


def common_clock(t_start: float, t_end: float, rate_hz: float) -> np.ndarray:
    """Ticks ``t_start + k / rate_hz`` up to and including ``t_end`` (seconds)."""
    if rate_hz <= 0:
        raise ValueError("rate must be positive")
    n = int(np.floor((t_end - t_start) * rate_hz + 1e-9)) + 1
    return t_start + np.arange(max(n, 0)) / rate_hz


_EDGE_EPS_S = 1e-9
"""Samples within 1 ns of a bin edge count into the later bin, so round-off never splits bins unevenly."""


def _bin_index(timestamps: np.ndarray, clock: np.ndarray) -> np.ndarray:
    """Index of the clock bin each timestamp falls into, -1 outside every bin.

    Bin ``k`` spans from the midpoint with tick ``k - 1`` to the midpoint with tick ``k + 1``.
    """
    period = np.median(np.diff(clock)) if len(clock) > 1 else 1.0
    mids = (clock[:-1] + clock[1:]) / 2
    edges = np.concatenate([[clock[0] - period / 2], mids, [clock[-1] + period / 2]])
    idx = np.searchsorted(edges, timestamps + _EDGE_EPS_S, side="right") - 1
    idx[(idx < 0) | (idx >= len(clock))] = -1
    return idx


def bin_mean(timestamps: np.ndarray, data: np.ndarray, clock: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean of the samples in each clock bin; returns ``(values, counts)``.

    Empty bins are NaN (their count is 0) so a caller can report or fill them.
    """
    data = np.asarray(data, dtype=np.float64)
    flat = data.reshape(len(data), -1)
    idx = _bin_index(np.asarray(timestamps, dtype=np.float64), clock)
    keep = idx >= 0
    counts = np.bincount(idx[keep], minlength=len(clock)).astype(np.int64)
    sums = np.stack([np.bincount(idx[keep], weights=flat[keep, j], minlength=len(clock))
                     for j in range(flat.shape[1])], axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        values = sums / counts[:, None]
    return values.reshape((len(clock),) + data.shape[1:]), counts


def bin_mean_gain(frequency_hz: float, input_rate_hz: float, samples_per_bin: int) -> float:
    """Amplitude gain of an ``M``-sample moving mean for a sine (the Dirichlet kernel)."""
    x = np.pi * frequency_hz / input_rate_hz
    if np.isclose(np.sin(x), 0.0):
        return 1.0
    return float(abs(np.sin(samples_per_bin * x) / (samples_per_bin * np.sin(x))))


def lowpass_sos(input_rate_hz: float, output_rate_hz: float, order: int = 8) -> np.ndarray:
    """Butterworth anti-alias filter with its cut-off at 0.8 x the output Nyquist rate."""
    cutoff = 0.4 * output_rate_hz
    return signal.butter(order, cutoff, fs=input_rate_hz, output="sos")


def zero_phase_lowpass(data: np.ndarray, rate_hz: float, cutoff_hz: float, order: int = 2) -> np.ndarray:
    """Butterworth low-pass run forwards and backwards along axis 0 (no phase lag; gain squared)."""
    return signal.sosfiltfilt(signal.butter(order, cutoff_hz, fs=rate_hz, output="sos"), np.asarray(data), axis=0)


def zero_phase_lowpass_poses(T: np.ndarray, rate_hz: float, cutoff_hz: float) -> np.ndarray:
    """``(N, 4, 4)`` poses low-passed like :func:`zero_phase_lowpass`: positions per axis, rotations as
    sign-continuous unit quaternions, filtered per component and renormalised (fine for the small
    rotation per sample of a uniformly sampled path; the result stays on SO(3))."""
    T = np.asarray(T, dtype=np.float64)
    q = Rotation.from_matrix(T[:, :3, :3]).as_quat()
    flips = np.cumsum(np.concatenate([[0], (np.sum(q[1:] * q[:-1], axis=1) < 0).astype(int)])) % 2
    q = q * np.where(flips, -1.0, 1.0)[:, None]
    out = T.copy()
    out[:, :3, 3] = zero_phase_lowpass(T[:, :3, 3], rate_hz, cutoff_hz)
    out[:, :3, :3] = Rotation.from_quat(zero_phase_lowpass(q, rate_hz, cutoff_hz)).as_matrix()
    return out


def lowpass_then_sample(timestamps: np.ndarray, data: np.ndarray, clock: np.ndarray,
                        input_rate_hz: float) -> np.ndarray:
    """Zero-phase low-pass at the native rate, then linear interpolation at the ticks."""
    data = np.asarray(data, dtype=np.float64)
    flat = data.reshape(len(data), -1)
    output_rate = 1.0 / np.median(np.diff(clock))
    filtered = signal.sosfiltfilt(lowpass_sos(input_rate_hz, output_rate), flat, axis=0)
    out = np.stack([np.interp(clock, timestamps, filtered[:, j], left=np.nan, right=np.nan)
                    for j in range(flat.shape[1])], axis=1)
    return out.reshape((len(clock),) + data.shape[1:])


def interpolate_poses(timestamps: np.ndarray, xyzquat: np.ndarray, clock: np.ndarray) -> np.ndarray:
    """Poses ``[x y z qx qy qz qw]`` at the ticks: linear position, slerp rotation.

    Ticks outside the stream's time span are NaN.
    """
    timestamps = np.asarray(timestamps, dtype=np.float64)
    xyzquat = np.asarray(xyzquat, dtype=np.float64)
    out = np.full((len(clock), xyzquat.shape[1]), np.nan)
    inside = (clock >= timestamps[0]) & (clock <= timestamps[-1])
    for j in range(3):
        out[inside, j] = np.interp(clock[inside], timestamps, xyzquat[:, j])
    if inside.any():
        slerp = Slerp(timestamps, Rotation.from_quat(xyzquat[:, 3:]))
        out[inside, 3:] = slerp(clock[inside]).as_quat()
    return out


def nearest_previous(timestamps: np.ndarray, clock: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Index of the latest sample at or before each tick and its age in seconds.

    Ticks before the first sample get index -1 and age NaN.
    """
    timestamps = np.asarray(timestamps, dtype=np.float64)
    idx = np.searchsorted(timestamps, clock, side="right") - 1
    age = np.where(idx >= 0, clock - timestamps[np.clip(idx, 0, None)], np.nan)
    return idx, age


def majority_labels(timestamps: np.ndarray, class_ids: np.ndarray, clock: np.ndarray,
                    n_classes: int) -> np.ndarray:
    """The most frequent class id in each tick's bin (ties: lowest id).

    A bin with no label sample takes the nearest previous label (or the first label).
    """
    class_ids = np.asarray(class_ids, dtype=np.int64)
    idx = _bin_index(np.asarray(timestamps, dtype=np.float64), clock)
    keep = idx >= 0
    votes = np.zeros((len(clock), n_classes), dtype=np.int64)
    np.add.at(votes, (idx[keep], class_ids[keep]), 1)
    out = votes.argmax(axis=1)
    empty = votes.sum(axis=1) == 0
    if empty.any():
        prev, _ = nearest_previous(timestamps, clock[empty])
        out[empty] = class_ids[np.clip(prev, 0, None)]
    return out
