"""Stage 4: retiming of mapped skills under Franka's limits with ruckig."""

from .api import LimitCheck, RetimedTrajectory, check_limits, retime, retime_mapped, robot_time_at, skill_spans, write_retimed
from .guard import CloudApiRefused, check_no_intermediate_positions, state_to_state

__all__ = ["CloudApiRefused", "LimitCheck", "RetimedTrajectory", "check_limits", "check_no_intermediate_positions",
           "retime", "retime_mapped", "robot_time_at", "skill_spans", "state_to_state", "write_retimed"]
