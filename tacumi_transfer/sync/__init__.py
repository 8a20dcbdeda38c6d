"""Stage 1b: synchronisation onto a common clock and clock-offset estimation."""

from .episode_sync import SyncReport, synchronise
from .offset import OffsetEstimate, estimate_clock_offset, pose_speed, vector_magnitude
from .resample import (
                       bin_mean,
                       bin_mean_gain,
                       common_clock,
                       interpolate_poses,
                       lowpass_then_sample,
                       majority_labels,
                       nearest_previous,
)

__all__ = ["OffsetEstimate", "SyncReport", "bin_mean", "bin_mean_gain", "common_clock",
           "estimate_clock_offset", "interpolate_poses", "lowpass_then_sample", "majority_labels",
           "nearest_previous", "pose_speed", "synchronise", "vector_magnitude"]
