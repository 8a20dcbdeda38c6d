"""Per-frame event labels from the simulated contact state (the same rule on every platform).

``grasped`` and the ``under_*`` classes only while the left hand's grasp constraint holds
the cable (at least half of the frame's physics steps); ``under_torque`` while that held
jaw twists the cable into its clip (the script's twist phase, half of the held steps);
otherwise ``under_linear_force`` while the cable tension at the grasp exceeds
``tension_threshold_n`` (with hysteresis: it ends below ``tension_release_ratio`` x the
threshold); ``released`` for 2-5 frames after the jaw opens; ``idle`` otherwise.

The twist is marked whole, as an annotator watching the demo marks it. The previous rule
also asked the moment at the grasp to exceed 6 mNm (``torque_threshold_nm``, still there as
an option), which cut each twist into pieces by a quantity no sensor the segmenter reads
carries: within the twist on fresh seed 2600 (6 teleop / 6 handheld episodes), the rank AUC of
"above 6 mNm" is 0.92 / 0.86 for the simulator's true moment about the vertical, but 0.42-0.58
for the right F/T's force and torque norms, 0.53 for the left gel's marker-field rotation
(its torque about the gel normal; 3 + 3 episodes) and at most 0.65 for the left jaw's yaw
against the hand-to-hand line or its angular speed (teleop). Only 27-34 % of twist frames
passed it.

Annotated as a person annotates: a threshold rule on a chaotic cable's tension flickers
between ``grasped`` and ``under_linear_force`` frame by frame (on the seed-1900 datasets
47 segments per handheld episode and 90 per teleop one, most of them one frame long),
which no annotator marks and no model can be asked to reproduce. So within each stretch
of a held grasp, a class run shorter than ``min_dwell_s`` is merged into the run before
it (the first run of a stretch into the one after it): the grasp itself, its start and
end, and ``released`` are unchanged.

``min_dwell_s`` stays 0.3 s. At 0.3 s the teleop labels still alternate between
``grasped`` and ``under_linear_force`` in 5-8-frame runs while the robot's slower pull holds
the tension near the threshold (26 segments per teleop episode against 19 handheld, seed
2300). 0.5 s was tried and measured on fresh seed 2600: it removes those runs (20 segments,
2.2 % of teleop frames relabelled), but the alternation is in the signal: trained on 0.5-s
labels, a BiLSTM on the raw F/T still tracks it (teleop edit 63.3 against the 0.3-s labels,
48.1 against the 0.5-s ones; ours 61.8 and 70.9), so the ranking of the models flips with
the rule, and the rule was not changed to suit one.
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
    torque_threshold_nm: float = 0.0
    """Moment at the grasp (Nm) a twist frame must exceed to be ``under_torque``; 0: the whole held twist."""
    min_dwell_s: float = 0.3
    """Shortest run of one class inside a held grasp (0.3 s: 5 frames at 16.67 Hz); 0 keeps every flicker."""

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
        twisting = (phase[held] == "twist").mean() >= 0.5
        if twisting and (config.torque_threshold_nm <= 0 or np.median(torque[held]) > config.torque_threshold_nm):
            ids[i] = twisted
        elif under_force:
            ids[i] = linear
        else:
            ids[i] = grasped
    ids = debounce_held(ids, max(1, int(round(config.min_dwell_s * rate_hz))))
    released = EVENT_CLASSES.index("released")
    for t_rel in left_releases:
        n = int(rng.integers(2, 6))
        after = np.flatnonzero((t_lab >= t_rel) & (ids == 0))[:n]
        ids[after] = released
    return ids


def debounce_held(ids: np.ndarray, min_frames: int) -> np.ndarray:
    """Merge runs shorter than ``min_frames`` inside each stretch of non-idle frames into a neighbouring run.

    Left to right within a stretch: a short run takes the label of the run before it; a short first
    run takes the label of the first run after it that is long enough (the whole stretch keeps its
    first label when none is). Idle frames, and so every stretch's start and end, are not touched.
    """
    ids = np.asarray(ids).copy()
    if min_frames <= 1 or len(ids) == 0:
        return ids
    held = ids != EVENT_CLASSES.index("idle")
    edges = np.flatnonzero(np.diff(np.r_[0, held.astype(np.int8), 0]))
    for start, end in zip(edges[::2], edges[1::2], strict=True):
        run = ids[start:end]
        cuts = np.r_[0, np.flatnonzero(run[1:] != run[:-1]) + 1, len(run)]
        spans = [(a, b) for a, b in zip(cuts[:-1], cuts[1:], strict=True)]
        long_enough = [b - a >= min_frames for a, b in spans]
        if not any(long_enough):
            run[:] = run[0]
            continue
        current = run[spans[long_enough.index(True)][0]]  # a short first run joins the first long run
        for (a, b), ok in zip(spans, long_enough, strict=True):
            if ok:
                current = run[a]
            run[a:b] = current
    return ids


def phase_ids(phases: list[str]) -> np.ndarray:
    return np.array([PHASES.index(p) for p in phases], dtype=np.int8)
