"""Sliding windows over per-frame feature sequences, and soft voting back to frames.

Windows of ``length`` frames every ``stride`` frames (the last window is aligned
to the sequence end so every frame is covered); training drops windows whose
frames are more than ``max_idle_fraction`` idle. Soft voting averages, for each
frame, the class probabilities of every window covering it, then takes the argmax.
"""

from __future__ import annotations

import numpy as np

from ..conventions import IDLE


def window_starts(n_frames: int, length: int = 50, stride: int = 10) -> np.ndarray:
    if n_frames <= length:
        return np.array([0])
    starts = np.arange(0, n_frames - length + 1, stride)
    if starts[-1] != n_frames - length:
        starts = np.append(starts, n_frames - length)
    return starts


def make_windows(features: np.ndarray, labels: np.ndarray | None, length: int = 50, stride: int = 10,
                 max_idle_fraction: float | None = None) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
    """``(windows (W, L, D), labels (W, L) or None, starts (W,))``; short sequences are edge-padded."""
    n = len(features)
    if n < length:
        pad = length - n
        features = np.concatenate([features, np.repeat(features[-1:], pad, 0)])
        labels = None if labels is None else np.concatenate([labels, np.repeat(labels[-1:], pad, 0)])
    starts = window_starts(max(n, length), length, stride)
    X = np.stack([features[s:s + length] for s in starts])
    Y = None if labels is None else np.stack([labels[s:s + length] for s in starts])
    if Y is not None and max_idle_fraction is not None:
        keep = (Y == IDLE).mean(axis=1) <= max_idle_fraction
        X, Y, starts = X[keep], Y[keep], starts[keep]
    return X, Y, starts


def soft_vote(window_probs: np.ndarray, starts: np.ndarray, n_frames: int) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame ``(labels, mean probabilities)`` from windows' ``(W, L, C)`` class probabilities."""
    W, L, C = window_probs.shape
    total = np.zeros((max(n_frames, starts.max() + L), C))
    count = np.zeros(len(total))
    for s, p in zip(starts, window_probs, strict=True):
        total[s:s + L] += p
        count[s:s + L] += 1
    probs = total[:n_frames] / np.maximum(count[:n_frames, None], 1)
    return probs.argmax(axis=1), probs
