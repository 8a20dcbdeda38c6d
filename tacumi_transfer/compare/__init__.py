"""Wrench comparison: replayed robot wrist wrench vs the mapped demo wrench, per skill."""

from .api import (ReplayWrench, WrenchComparison, compare_episodes, compare_wrenches, sensor_mounting_error,
                  replay_wrench)
from .demo_wrench import DemoWrench, mapped_demo_wrench
from .metrics import AXES, SkillComparison, VerdictThresholds
from .plots import plot_comparison

__all__ = ["AXES", "DemoWrench", "ReplayWrench", "SkillComparison", "VerdictThresholds", "WrenchComparison",
           "compare_episodes", "compare_wrenches", "mapped_demo_wrench", "sensor_mounting_error", "plot_comparison",
           "replay_wrench"]
