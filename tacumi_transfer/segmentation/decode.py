"""Test-time decoding: the most probable label path that changes class rarely and only as the task allows.

Frame-wise argmax flickers where two classes are close (a slow, jittery teleoperator
holds a grasp for minutes); every flicker is a segment, which costs edit score and
F1 far more than accuracy. The decoder takes the per-frame class probabilities
``p[t, c]`` and finds

    y* = argmax_y  sum_t log p[t, y_t]  -  switch_penalty * #{t : y_t != y_{t-1}},
         subject to (y_{t-1} -> y_t) in A for every change,

by Viterbi in ``O(T C^2)``. ``A`` is the set of class changes seen in the training
labels (the task's grammar: a grasp is followed by a linear pull, not by a release
from idle), so the decoder never invents a transition the task does not have. The
penalty is per change, not per frame, so the decoding does not depend on the pace:
a segment three times longer pays the same.
"""

from __future__ import annotations

import numpy as np

DEFAULT_SWITCH_PENALTY = 4.0
"""Nats per class change: the best handheld validation edit score of 2, 4, 6, 10 and 16 (``mstcn_seq``)."""


def allowed_transitions(label_sequences: list[np.ndarray], n_classes: int) -> np.ndarray:
    """``(C, C)`` bool: ``A[i, j]`` when some training sequence changes from class ``i`` to ``j`` (diagonal True)."""
    allowed = np.eye(n_classes, dtype=bool)
    for y in label_sequences:
        y = np.asarray(y, dtype=np.int64)
        change = y[1:] != y[:-1]
        allowed[y[:-1][change], y[1:][change]] = True
    return allowed


def viterbi(probabilities: np.ndarray, allowed: np.ndarray, switch_penalty: float = DEFAULT_SWITCH_PENALTY,
            eps: float = 1e-6) -> np.ndarray:
    """``(T,)`` labels maximising the penalised path score above for ``(T, C)`` probabilities."""
    T, C = probabilities.shape
    if T == 0:
        return np.zeros(0, dtype=np.int64)
    logp = np.log(np.clip(probabilities, eps, 1.0))
    # step[i, j]: score of moving from class i to class j (0 to stay, -penalty to change, -inf if never seen).
    step = np.where(allowed, -float(switch_penalty), -np.inf)
    np.fill_diagonal(step, 0.0)
    into = np.ascontiguousarray(step.T)  # into[j, i]: from i to j; rows reduce contiguously (1.6x faster)
    score = logp[0].copy()
    back = np.empty((T, C), dtype=np.int64)
    back[0] = np.arange(C)
    cand = np.empty((C, C))
    for t in range(1, T):
        np.add(into, score, out=cand)  # cand[j, i] = score[i] + step[i, j]
        back[t] = cand.argmax(axis=1)
        score = cand.max(axis=1) + logp[t]
    path = np.empty(T, dtype=np.int64)
    path[-1] = int(score.argmax())
    for t in range(T - 1, 0, -1):
        path[t - 1] = back[t, path[t]]
    return path
