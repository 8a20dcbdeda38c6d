"""The built-in simulated cable-mounting world: one task world (board, clips, cable and the task's
grasp and clip rules) driven by three embodiments (human hands, a teleoperated Franka pair, a
replaying Franka pair), one sensor recorder, the task script, and the synthetic handheld, teleop
and calibration data made with them."""

from .board import BoardLayout, ClipPose, LayoutRanges, layout_from_dict, layout_to_dict, sample_board_layout
from .dataset import write_handheld_dataset
from .embodiment import Embodiment
from .franka import FrankaPair, SimFranka, TeleoperatedFrankaPair
from .handheld import HandheldConfig, generate_handheld_episode
from .hands import HumanHands
from .recorder import RecorderConfig, RobotLog, SensorRecorder
from .scene import CableWorld
from .world import TaskEvent, TaskRules, TaskWorld

__all__ = ["BoardLayout", "CableWorld", "ClipPose", "Embodiment", "FrankaPair", "HandheldConfig", "HumanHands",
           "LayoutRanges", "RecorderConfig", "RobotLog", "SensorRecorder", "SimFranka", "TaskEvent", "TaskRules",
           "TaskWorld", "TeleoperatedFrankaPair", "generate_handheld_episode", "layout_from_dict", "layout_to_dict",
           "sample_board_layout", "write_handheld_dataset"]
