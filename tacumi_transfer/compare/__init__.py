"""Wrench comparison: replayed robot wrist wrench vs the mapped demo wrench, per skill."""

from .api import (
                  ReplayWrench,
                  WrenchComparison,
                  compare_episodes,
                  compare_wrenches,
                  repeatability_floor,
                  replay_wrench,
                  sensitivity,
                  sensor_mounting_error,
                  skills_above_floor,
)
from .demo_wrench import DemoWrench, DemoWrenchOptions, mapped_demo_wrench
from .metrics import AXES, SkillComparison, VerdictThresholds
from .plots import plot_comparison

__all__ = [
    "AXES",
    "DemoWrench",
    "DemoWrenchOptions",
    "ReplayWrench",
    "SkillComparison",
    "VerdictThresholds",
    "WrenchComparison",
    "compare_episodes",
    "compare_wrenches",
    "mapped_demo_wrench",
    "plot_comparison",
    "repeatability_floor",
    "replay_wrench",
    "sensitivity",
    "sensor_mounting_error",
    "skills_above_floor",
]
