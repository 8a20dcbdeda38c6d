"""Trigger intervals on the handle's raw F/T, and the seed paper's artefact filter.

A TacUMI handle's trigger actions (pull, lock, release) put transients into its
F/T reading. Their intervals come from the recorded ``trigger_state`` stream
(:func:`trigger_intervals_from_state`), the labels, or the trigger-artefact model.
The filter (seed paper, F/T preprocessing) replaces samples inside each interval
with Gaussian noise whose per-axis mean and standard deviation come from the first
20 frames of the recording.
"""

from __future__ import annotations

import numpy as np

REFERENCE_SAMPLES = 20


def trigger_intervals_from_state(t: np.ndarray, state: np.ndarray) -> list[tuple[float, float]]:
    """``[start, end)`` runs of a non-zero trigger state."""
    active = np.asarray(state) != 0
    edges = np.flatnonzero(np.diff(np.concatenate([[0], active.astype(int), [0]])))
    t = np.asarray(t)
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    return [(float(t[s]), float(t[e - 1] + dt)) for s, e in zip(edges[::2], edges[1::2], strict=True)]


def filter_trigger_intervals(timestamps: np.ndarray, wrench: np.ndarray, intervals, *, seed: int = 0,
                             reference_samples: int = REFERENCE_SAMPLES, pad_s: float = 0.08) -> np.ndarray:
    """A copy of ``wrench`` with every ``[start, end + pad_s)`` interval replaced by reference noise."""
    out = np.array(wrench, dtype=np.float64, copy=True)
    ref = out[:reference_samples]
    mean, std = ref.mean(axis=0), ref.std(axis=0)
    rng = np.random.default_rng(seed)
    t = np.asarray(timestamps)
    for start, end in intervals:
        sel = (t >= start) & (t < end + pad_s)
        out[sel] = rng.normal(mean, std, (int(sel.sum()), out.shape[1]))
    return out
