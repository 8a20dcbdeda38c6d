"""Trigger-artefact filtering of raw F/T (seed paper, F/T preprocessing).

Samples inside trigger intervals (pull, lock, release: from labels or from the
trigger-artefact model) are replaced with Gaussian noise whose per-axis mean and
standard deviation come from the first 20 frames of the recording.
"""

from __future__ import annotations

import numpy as np

REFERENCE_SAMPLES = 20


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
