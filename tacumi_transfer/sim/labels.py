"""Per-frame event labels from the simulated contact state (the same rule on every platform).

``grasped`` and the ``under_*`` classes only while the left hand's grasp constraint holds
the cable (at least half of the frame's physics steps); ``under_linear_force`` while the
cable tension at that grasp exceeds ``tension_threshold_n`` (with hysteresis: it ends below
``tension_release_ratio`` x the threshold); ``under_torque`` while the bending moment exceeds
``torque_threshold_nm`` during the twist; ``released`` for 2-5 frames after the jaw opens;
``idle`` otherwise.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..conventions import EVENT_CLASSES
from .script import PHASES


@dataclass(frozen=True)
class LabelConfig:
    tension_threshold_n: float = 1.0
    tension_release_ratio: float = 0.7
    torque_threshold_nm: float = 0.006

    def as_truth(self) -> dict:
        return {"tension_n": self.tension_threshold_n,
                "tension_release_n": self.tension_threshold_n * self.tension_release_ratio,
                "torque_nm": self.torque_threshold_nm}


def frame_labels(config: LabelConfig, rate_hz: float, t_phys: np.ndarray, phase: np.ndarray,
                 left_grasped: np.ndarray, left_wrench: np.ndarray, left_releases: list[float],
                 t_lab: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Per-frame class ids at ``t_lab`` (see module docstring); ``phase`` holds the script's phase names."""
    half = 0.5 / rate_hz
    phase = np.asarray(phase)
    ids = np.zeros(len(t_lab), dtype=np.int16)
    tension = np.linalg.norm(left_wrench[:, :3], axis=1)
    torque = np.linalg.norm(left_wrench[:, 3:], axis=1)
    grasped, linear, twisted = (EVENT_CLASSES.index(n) for n in ("grasped", "under_linear_force", "under_torque"))
    under_force = False
    for i, t in enumerate(t_lab):
        sel = (t_phys >= t - half) & (t_phys < t + half)
        if not sel.any() or left_grasped[sel].mean() < 0.5:
            under_force = False
            continue
        held = sel & left_grasped
        f = np.median(tension[held])
        limit = config.tension_threshold_n * (config.tension_release_ratio if under_force else 1.0)
        under_force = f > limit
        if np.median(torque[held]) > config.torque_threshold_nm and (phase[held] == "twist").mean() >= 0.5:
            ids[i] = twisted
        elif under_force:
            ids[i] = linear
        else:
            ids[i] = grasped
    released = EVENT_CLASSES.index("released")
    for t_rel in left_releases:
        n = int(rng.integers(2, 6))
        after = np.flatnonzero((t_lab >= t_rel) & (ids == 0))[:n]
        ids[after] = released
    return ids


def phase_ids(phases: list[str]) -> np.ndarray:
    return np.array([PHASES.index(p) for p in phases], dtype=np.int8)
