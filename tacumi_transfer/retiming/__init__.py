"""Stage 4: retiming of mapped demos under the robot's limits: TOPP-RA speed profile, jerk-limited time law,
ruckig state-to-state moves."""

from .api import (
                  LimitCheck,
                  PieceReport,
                  RetimedTrajectory,
                  RetimeOptions,
                  check_limits,
                  path_breaks,
                  retime,
                  retime_mapped,
                  robot_time_at,
                  skill_spans,
                  write_retimed,
)
from .guard import CloudApiRefused, check_no_intermediate_positions, state_to_state

__all__ = ["CloudApiRefused", "LimitCheck", "PieceReport", "RetimeOptions", "RetimedTrajectory", "check_limits",
           "check_no_intermediate_positions", "path_breaks", "retime", "retime_mapped", "robot_time_at",
           "skill_spans", "state_to_state", "write_retimed"]
