"""Calibration samples from a recording: the robot moving between static poses, each stream at its own rate.

A calibration session recorded as it happens (a ROS bag of the robot's flange poses beside the tracker's poses or
the F/T sensor's wrenches, imported with ``import rosbag``) holds each static pose as a stretch of time in which
the flange stands still. :func:`static_stretches` finds them from the flange poses alone (the robot's own
kinematics: the cleanest signal there is):

- the flange's speed between consecutive samples is below ``max_speed_m_s`` and its angular speed below
  ``max_rate_deg_s`` throughout a run of samples lasting at least ``min_hold_s``;
- the first and last ``trim_s`` of each run are dropped: the arm settling into the pose, and a sensor whose
  clock lags or leads the robot's by up to ``trim_s`` (a tracker's 5-40 ms latency) still reads the held pose
  inside what is left.

Each stretch then gives one sample (:func:`stretch_mean`): the flange pose and the other stream averaged over the
stretch (poses: the rotations' chordal L2 mean, scipy's ``Rotation.mean``, and the translations' mean; wrenches:
their mean), so a tracker's jitter and a sensor's noise shrink with the square root of the samples held. A
stretch holding fewer than ``min_samples`` of the other stream is not used (the sensor dropped out there).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from ..episode.model import Labels
from ..errors import InputError


@dataclass(frozen=True)
class StaticOptions:
    """What counts as the flange standing still (see module docstring)."""

    max_speed_m_s: float = 0.002
    max_rate_deg_s: float = 0.2
    min_hold_s: float = 0.5
    trim_s: float = 0.1
    min_samples: int = 3


RECORDING_RATE_HZ = 10.0
"""A flange stream sampled faster than this is a recording (the robot moving between poses), not one sample per
static pose as a calibration session's samples are."""


@dataclass(frozen=True)
class Stretch:
    """A static stretch, trimmed: ``[start_s, end_s]`` on the recording's clock."""

    start_s: float
    end_s: float


def is_recording(t: np.ndarray) -> bool:
    """Whether timestamps ``t`` (N,) come from a recording (faster than :data:`RECORDING_RATE_HZ`)."""
    return len(t) >= 2 and float(np.median(np.diff(t))) < 1.0 / RECORDING_RATE_HZ


def static_stretches(t: np.ndarray, T_base_flange: np.ndarray,
                     options: StaticOptions = StaticOptions()) -> list[Stretch]:
    """The stretches in which the flange stands still: ``t`` (N,) s, ``T_base_flange`` (N, 4, 4)."""
    dt = np.diff(t)
    step = np.linalg.norm(np.diff(T_base_flange[:, :3, 3], axis=0), axis=1)
    R = Rotation.from_matrix(T_base_flange[:, :3, :3])
    turn = (R[:-1].inv() * R[1:]).magnitude()
    still = (step <= options.max_speed_m_s * dt) & (np.degrees(turn) <= options.max_rate_deg_s * dt)
    # interval i spans samples i..i+1: a run of still intervals i..j-1 holds the pose from t[i] to t[j]
    runs = Labels.segments_from_frames(t, np.append(still, False))
    return [Stretch(r.start + options.trim_s, r.end - options.trim_s) for r in runs
            if r.class_id and r.end - r.start >= options.min_hold_s and r.end - r.start > 2 * options.trim_s]


def mean_pose(T: np.ndarray) -> np.ndarray:
    """The mean of poses ``T`` (n, 4, 4): chordal L2 mean rotation, mean translation."""
    out = np.eye(4)
    out[:3, :3] = Rotation.from_matrix(T[:, :3, :3]).mean().as_matrix()
    out[:3, 3] = T[:, :3, 3].mean(axis=0)
    return out


def stretch_samples(stretches: list[Stretch], t: np.ndarray, T_base_flange: np.ndarray, s: np.ndarray,
                    other: np.ndarray, *, poses: bool, options: StaticOptions = StaticOptions(),
                    file: str | None = None, stream: str | None = None) -> tuple[np.ndarray, np.ndarray]:
    """One sample per stretch holding at least ``min_samples`` of ``other`` (at its own timestamps ``s``):
    ``(T_base_flange (K, 4, 4), other's mean (K, 4, 4) for poses, else (K, D))``."""
    flange, values = [], []
    for stretch in stretches:
        held = (t >= stretch.start_s) & (t <= stretch.end_s)
        seen = (s >= stretch.start_s) & (s <= stretch.end_s)
        if seen.sum() < options.min_samples or held.sum() < 1:
            continue
        flange.append(mean_pose(T_base_flange[held]))
        values.append(mean_pose(other[seen]) if poses else other[seen].mean(axis=0))
    if not flange:
        raise InputError(f"the recording holds no static stretch of the flange (at most "
                         f"{options.max_speed_m_s * 1e3:g} mm/s and {options.max_rate_deg_s:g} deg/s for "
                         f"{options.min_hold_s:g} s) with {options.min_samples}+ samples of this stream",
                         file=file, stream=stream)
    return np.array(flange), np.array(values)
