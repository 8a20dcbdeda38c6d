"""F/T bias that follows the sensor's slow drift: re-tared whenever the tool holds nothing.

A strain-gauge sensor's offset drifts with temperature over a demo (a few
tenths of a newton per minute for SensONE-class sensors), so one tare at the
start leaves the drift in every later sample. In free space the compensated
reading ``raw - payload`` is the bias alone; this module takes its median over
windows of ``window_s`` inside each free interval (shrunk by ``guard_s`` at both
ends, where the jaws are still closing or opening) and interpolates linearly
between those knots, constant beyond the first and last. Free intervals come
from :func:`tacumi_transfer.sync.gripper_state.free_mask`.

Between free intervals the linear interpolation is a guess: a drift of amplitude ``A`` and
angular rate ``w`` bows away from the chord over a held gap of ``L`` seconds by up to
``A w^2 L^2 / 8`` (0.12 N for this simulator's 0.15-N drift over a 15-s hold of a 25-s demo,
as measured against the truth: 0.03-0.10 N RMS per axis in held phases). :func:`drift_gap_error`
sizes that guess from the knots themselves: where a quadratic through all knots departs from
the chord, the drift is curving, and the chord is wrong by about as much.
"""

from __future__ import annotations

import numpy as np


def free_windows(t: np.ndarray, free: np.ndarray, *, window_s: float = 1.0,
                 guard_s: float = 0.15) -> list[np.ndarray]:
    """Index arrays of the windows (at most ``window_s`` long) that tile each free run, guards removed."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], free.astype(int), [0]])))
    out = []
    for s, e in zip(edges[::2], edges[1::2], strict=True):
        inner = np.flatnonzero((t >= t[s] + guard_s) & (t < t[e - 1] - guard_s))
        if len(inner) < 3:
            continue
        span = t[inner[-1]] - t[inner[0]]
        pieces = max(1, int(round(span / window_s)))
        out += [w for w in np.array_split(inner, pieces) if len(w) >= 3]
    return out


def drift_bias(t: np.ndarray, compensated: np.ndarray, free: np.ndarray, *, window_s: float = 1.0,
               guard_s: float = 0.15, rest_s: float = 0.5) -> np.ndarray:
    """``(N, 6)`` bias of ``compensated`` (= reading - payload wrench) at every sample (see module docstring).

    Falls back to the mean over the first ``rest_s`` when no free window exists.
    """
    windows = free_windows(t, free, window_s=window_s, guard_s=guard_s)
    if not windows:
        return np.broadcast_to(compensated[t < t[0] + rest_s].mean(axis=0), compensated.shape).copy()
    knots_t = np.array([t[w].mean() for w in windows])
    knots = np.stack([np.median(compensated[w], axis=0) for w in windows])
    return np.stack([np.interp(t, knots_t, knots[:, a]) for a in range(compensated.shape[1])], axis=1)


def drift_gap_error(t: np.ndarray, compensated: np.ndarray, free: np.ndarray, *, window_s: float = 1.0,
                    guard_s: float = 0.15) -> np.ndarray:
    """``(N, 6)`` how far a least-squares quadratic in time through the tare knots departs from their linear
    interpolation (:func:`drift_bias`), per sample: the size of the interpolation's error between free
    intervals (module docstring). Zeros with fewer than 4 knots (no curvature to tell)."""
    windows = free_windows(t, free, window_s=window_s, guard_s=guard_s)
    if len(windows) < 4:
        return np.zeros_like(compensated)
    knots_t = np.array([t[w].mean() for w in windows])
    knots = np.stack([np.median(compensated[w], axis=0) for w in windows])
    span = max(knots_t[-1] - knots_t[0], 1e-9)
    x = (knots_t - knots_t[0]) / span
    V = np.stack([np.ones_like(x), x, x ** 2], axis=1)
    coef, *_ = np.linalg.lstsq(V, knots, rcond=None)
    xs = np.clip((t - knots_t[0]) / span, 0.0, 1.0)
    quadratic = np.stack([np.ones_like(xs), xs, xs ** 2], axis=1) @ coef
    linear = np.stack([np.interp(t, knots_t, knots[:, a]) for a in range(compensated.shape[1])], axis=1)
    return quadratic - linear
