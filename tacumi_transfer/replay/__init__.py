"""Replay on simulated Pandas (PyBullet): the robot cell, the replay driver, the wrist wrench."""

from .api import GripperEvent, ReplayConfig, ReplayResult, gripper_events, replay_retimed, write_replayed
from .cell import CellConfig, RobotCell
from .robot import SimFranka, build_robot_urdf
from .wrench import external_wrench_robot, robot_tool_payload

__all__ = ["CellConfig", "GripperEvent", "ReplayConfig", "ReplayResult", "RobotCell", "SimFranka", "build_robot_urdf",
           "external_wrench_robot", "gripper_events", "replay_retimed", "robot_tool_payload", "write_replayed"]
