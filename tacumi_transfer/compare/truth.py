"""The simulator's truth beside a verdict: what the physics of the robot's runs and the reference's did.

A simulated run records, per physics step, each jaw's grasp wrench on the cable (``ground_truth/physics``:
world axes, about the TCP) and whether it holds it. No stage reads it; the benchmark and the demo set it beside
the verdict, so a force claim of the test can be checked against what the simulated cable felt:

- :func:`physics_grasp_ratio`: the robot runs' mean grasp force while a jaw holds, over the hands';
- :func:`true_skill_differences`: per skill, the robot runs' mean peak and mean |grasp force| minus the hands',
  read as the force test reads its statistics (low-passed, on the demo's clock, the skill's edges trimmed), and
  whether either lies beyond the test's own tolerance.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import h5py
import numpy as np

from ..sync.resample import zero_phase_lowpass
from .ensemble import FEATURES, tolerance


def physics_grasp_ratio(robot: list[Path], hands: list[Path], hand: str) -> float | None:
    """The simulator's truth beside the verdict: the robot runs' mean grasp force on the cable while ``hand``'s jaw
    holds it, over the hands' (each run's ``ground_truth/physics``). None where a side never holds."""
    def held(path: Path) -> float:
        with h5py.File(path) as f:
            g = f["ground_truth/physics"]
            mask = g[f"{hand}_grasped"][()].astype(bool)
            return float(np.linalg.norm(g[f"{hand}_wrench_world"][()][mask, :3], axis=1).mean()) if mask.any() \
                else float("nan")

    ratio = np.mean([held(p) for p in robot]) / np.mean([held(p) for p in hands])
    return float(ratio) if np.isfinite(ratio) else None


def true_skill_differences(robot: list[Path], hands: list[Path], skills: list, hand: str = "right",
                           bandwidth_hz: float = 4.0) -> list[dict[str, Any]]:
    """Per skill, the simulator's truth about what the force test asks: the robot runs' mean peak and mean
    |contact force| of ``hand``'s jaw on the cable (``ground_truth/physics``, world axes, low-passed at
    ``bandwidth_hz``, on the demo's clock, each skill less ``1 / bandwidth_hz`` at both ends as the test reads it)
    minus the hands', and whether either lies beyond the test's own tolerance for a peak force
    (``compare.ensemble.tolerance``: 0.3 N or 15 % of the hands' level, whichever is larger; ``beyond``).
    The mean held grasp force (:func:`physics_grasp_ratio`) averages away a difference confined to one skill
    (seed 11400's second demo: the robot's jaw pressed the held cable into the board with 0.57 N for a second,
    the hands' with 0.055 N, at a grasp-force ratio of 0.998)."""
    peak_force = next(f for f in FEATURES if f.name == "f_peak")

    def force(path: Path) -> tuple[np.ndarray, np.ndarray]:
        with h5py.File(path) as f:
            g = f["ground_truth/physics"]
            t, w = g["time"][()], g[f"{hand}_wrench_world"][()]
            demo_t = t  # the hands re-enact on the demo's clock; a robot run carries its map to it
            if f"streams/{hand}/demo_time" in f:
                s = f[f"streams/{hand}/demo_time"]
                demo_t = np.interp(t, s["timestamps"][()], np.ravel(s["data"][()]))
        rate = 1.0 / float(np.median(np.diff(t)))
        return demo_t, np.linalg.norm(zero_phase_lowpass(w, rate, bandwidth_hz)[:, :3], axis=1)

    runs = {"robot": [force(p) for p in robot], "hands": [force(p) for p in hands]}
    out = []
    for k, skill in enumerate(skills):
        a, b = skill.demo_start + 1.0 / bandwidth_hz, skill.demo_end - 1.0 / bandwidth_hz
        inside = {side: [f[(t >= a) & (t <= b)] for t, f in rs] for side, rs in runs.items()}
        if any(len(x) == 0 for xs in inside.values() for x in xs):  # a skill shorter than the trimmed edges
            continue
        stats = {side: (float(np.mean([x.max() for x in xs])), float(np.mean([x.mean() for x in xs])))
                 for side, xs in inside.items()}
        peak, mean = (stats["robot"][i] - stats["hands"][i] for i in (0, 1))
        beyond = any(abs(d) > tolerance(peak_force, ref)
                     for d, ref in ((peak, stats["hands"][0]), (mean, stats["hands"][1])))
        hand_peaks = [float(x.max()) for x in inside["hands"]]
        out.append({"index": k, "class": skill.class_name, "peak_diff_n": peak, "mean_diff_n": mean,
                    "beyond": bool(beyond), "hands_peak_range_n": [min(hand_peaks), max(hand_peaks)],
                    # where each hand follows its own draw of the path's error, the robot's one draw is one more
                    # sample of it: its peak inside the hands' range is a difference the path alone can make
                    "robot_peak_inside_hands": bool(min(hand_peaks) <= stats["robot"][0] <= max(hand_peaks))})
    return out
