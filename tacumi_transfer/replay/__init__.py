"""Replay on simulated robots (PyBullet): the replay driver and the wrist contact wrench."""

from .api import GripperEvent, ReplayConfig, ReplayResult, gripper_events, replay_retimed, write_replayed
from .wrench import external_wrench_robot, robot_contact_wrench, robot_tool_payload

__all__ = ["GripperEvent", "ReplayConfig", "ReplayResult", "external_wrench_robot", "gripper_events",
           "replay_retimed", "robot_contact_wrench", "robot_tool_payload", "write_replayed"]
