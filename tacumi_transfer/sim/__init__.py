"""The built-in simulated cable-mounting world and synthetic TacUMI demonstrations."""

from .board import BoardLayout, ClipPose, LayoutRanges, sample_board_layout
from .dataset import write_handheld_dataset
from .handheld import HandheldConfig, generate_handheld_episode
from .scene import CableWorld

__all__ = ["BoardLayout", "CableWorld", "ClipPose", "HandheldConfig", "LayoutRanges", "generate_handheld_episode",
           "sample_board_layout", "write_handheld_dataset"]
