"""Whether a hand's jaws hold something, on any clock: the free-space samples.

From the hand's ``lock_state`` (TacUMI's lock trigger: 0 = jaws free), else its
``gripper_width`` (open beyond half its range), sampled at the latest state at
or before each tick (:func:`.resample.nearest_previous`); an episode with
neither gives only the first ``rest_s`` seconds.
"""

from __future__ import annotations

import numpy as np

from ..episode.checks import load_stream
from ..episode.io import EpisodeFile
from ..episode.model import Episode
from .resample import nearest_previous


def free_mask(ep: EpisodeFile | Episode, hand: str, t: np.ndarray, rest_s: float = 0.5) -> np.ndarray:
    """``(N,)`` True where the hand's tool holds nothing, at the times ``t`` (s)."""
    t = np.asarray(t, dtype=np.float64)
    if ep.has_stream(f"{hand}/lock_state"):
        ts, lock = load_stream(ep, f"{hand}/lock_state")
        held = np.asarray(lock) != 0
    elif ep.has_stream(f"{hand}/gripper_width"):
        ts, width = load_stream(ep, f"{hand}/gripper_width")
        held = width < 0.5 * (width.min() + width.max())
    else:
        return t < t[0] + rest_s
    idx, _ = nearest_previous(ts, t)
    return ~held[np.clip(idx, 0, None)]  # before the first sample: its state
