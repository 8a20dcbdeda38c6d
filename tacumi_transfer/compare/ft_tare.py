"""F/T bias that follows the sensor's slow drift: re-tared whenever the tool holds nothing.

A strain-gauge sensor's offset drifts with temperature over a demo (a few
tenths of a newton per minute for SensONE-class sensors), so one tare at the
start leaves the drift in every later sample. In free space the compensated
reading ``raw - payload`` is the bias alone; this module takes its median over
windows of ``window_s`` inside each free interval (shrunk by ``guard_s`` at both
ends, where the jaws are still closing or opening) and interpolates between
those knots (along their trend, below), constant beyond the first and last. Free intervals come
from :func:`tacumi_transfer.sync.gripper_state.free_mask`.

Between free intervals the linear interpolation is a guess: a drift of amplitude ``A`` and
angular rate ``w`` bows away from the chord over a held gap of ``L`` seconds by up to
``A w^2 L^2 / 8`` (0.12 N for this simulator's 0.15-N drift over a 15-s hold of a 25-s demo,
as measured against the truth: 0.03-0.10 N RMS per axis in held phases). :func:`drift_gap_error`
sizes that guess from the knots themselves: where a quadratic through all knots departs from
the chord, the drift is curving, and the chord is wrong by about as much.

**The bias follows that curvature** (``trend=True``, the default). A thermal drift is slow and
smooth over a demo, so the bias is the least-squares quadratic in time through all knots plus the
linear interpolation of the knots' residuals from it: it still passes through every knot, and across
a hold it bows as the knots on both sides say the drift curves. The chord alone left the bow in the
contact wrench, shared by every re-enactment of the demo (they keep its measurement), and it read as
a force scale: on seed 11800's seventh MuJoCo demo the held-phase error was 0.13/0.11/0.08 N RMS per
axis against the truth, the demo's |f| 1.12x its truth, and a correct transfer's force scale 0.73
(interval 0.62-0.83, flagged). With the trend the error there is 0.07/0.04/0.05 N and the scale 0.93;
over the 20 demos of seeds 11700 and 11800 the held-phase error per axis fell from a median of
0.079 N to 0.042 N (worse on 15 of 60 axes, by up to 0.06 N). The uncertainty the comparison draws
(:func:`drift_gap_error`) is left at the trend's departure from the chord, about the chord's own error
and so about twice the trend's on these demos: the test errs towards ``transfers``.
"""

from __future__ import annotations

import numpy as np

from ..sync.episode_sync import interpolate_columns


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


def _knots(t: np.ndarray, compensated: np.ndarray, free: np.ndarray, window_s: float,
           guard_s: float) -> tuple[np.ndarray, np.ndarray]:
    """``((K,), (K, C))``: each free window's mean time and median compensated reading (the tare knots)."""
    windows = free_windows(t, free, window_s=window_s, guard_s=guard_s)
    if not windows:
        return np.empty(0), np.empty((0, compensated.shape[1]))
    return (np.array([t[w].mean() for w in windows]),
            np.stack([np.median(compensated[w], axis=0) for w in windows]))


def _quadratic_trend(knots_t: np.ndarray, knots: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The least-squares quadratic in time through the knots: ``(at t (N, C), at the knots (K, C))``, constant
    beyond the first and last knot."""
    span = max(knots_t[-1] - knots_t[0], 1e-9)
    x = (knots_t - knots_t[0]) / span
    V = np.stack([np.ones_like(x), x, x ** 2], axis=1)
    coef, *_ = np.linalg.lstsq(V, knots, rcond=None)
    xs = np.clip((t - knots_t[0]) / span, 0.0, 1.0)
    return np.stack([np.ones_like(xs), xs, xs ** 2], axis=1) @ coef, V @ coef


def drift_bias(t: np.ndarray, compensated: np.ndarray, free: np.ndarray, *, window_s: float = 1.0,
               guard_s: float = 0.15, rest_s: float = 0.5, trend: bool = True) -> np.ndarray:
    """``(N, 6)`` bias of ``compensated`` (= reading - payload wrench) at every sample (see module docstring):
    with ``trend`` and at least 4 knots, the knots' quadratic trend plus the chord through their residuals from
    it; else the chord through the knots.

    Falls back to the mean over the first ``rest_s`` when no free window exists.
    """
    knots_t, knots = _knots(t, compensated, free, window_s, guard_s)
    if not len(knots_t):
        return np.broadcast_to(compensated[t < t[0] + rest_s].mean(axis=0), compensated.shape).copy()
    if not trend or len(knots_t) < 4:
        return interpolate_columns(knots_t, knots, t)
    at_t, at_knots = _quadratic_trend(knots_t, knots, t)
    return at_t + interpolate_columns(knots_t, knots - at_knots, t)


def drift_gap_error(t: np.ndarray, compensated: np.ndarray, free: np.ndarray, *, window_s: float = 1.0,
                    guard_s: float = 0.15) -> np.ndarray:
    """``(N, 6)`` how far a least-squares quadratic in time through the tare knots departs from their linear
    interpolation (the chord, :func:`drift_bias` with ``trend=False``), per sample: the size of the chord's error
    between free intervals (module docstring). Zeros with fewer than 4 knots (no curvature to tell)."""
    knots_t, knots = _knots(t, compensated, free, window_s, guard_s)
    if len(knots_t) < 4:
        return np.zeros_like(compensated)
    return _quadratic_trend(knots_t, knots, t)[0] - interpolate_columns(knots_t, knots, t)
