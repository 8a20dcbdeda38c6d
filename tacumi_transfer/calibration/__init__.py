"""Stage 2: calibration. Tracker-to-TCP (robot-world-hand-eye, pivot), F/T bias and payload,
and the gripper-to-robot wrench mapping."""

from ..wrench import map_wrench, point_force_wrench
from .api import calibrate_board, calibrate_ft, calibrate_pivot, calibrate_tracker
from .files import (
    BoardCalibration,
    FtCalibration,
    PivotCalibration,
    TrackerCalibration,
    load_calibration,
    save_calibration,
)
from .ft_payload import FtCalibrationResult, compensate, gravity_wrench, identify_payload
from .hand_eye import HandEyeOptions, HandEyeResult, closed_form, solve_hand_eye
from .pivot import PivotResult, solve_pivot
from .rig import RigCalibration

__all__ = [
    "BoardCalibration",
    "FtCalibration",
    "FtCalibrationResult",
    "calibrate_board",
    "HandEyeOptions",
    "HandEyeResult",
    "PivotCalibration",
    "PivotResult",
    "RigCalibration",
    "TrackerCalibration",
    "calibrate_ft",
    "calibrate_pivot",
    "calibrate_tracker",
    "closed_form",
    "compensate",
    "gravity_wrench",
    "identify_payload",
    "load_calibration",
    "map_wrench",
    "point_force_wrench",
    "save_calibration",
    "solve_hand_eye",
    "solve_pivot",
]
