"""Stage 5b: execute retimed skills on a real Franka through libfranka (``execute``)."""

from .franka import (
                     ExecutionPlan,
                     ExecutionResult,
                     ExecutionStopped,
                     FrankaClient,
                     PylibfrankaClient,
                     RobotInfo,
                     execute,
                     execute_repeated,
                     join_to_arm,
                     plan_from_retimed,
                     preflight,
                     prepare,
                     return_to_start,
)

__all__ = ["ExecutionPlan", "ExecutionResult", "ExecutionStopped", "FrankaClient", "PylibfrankaClient", "RobotInfo",
           "execute", "execute_repeated", "join_to_arm", "plan_from_retimed", "preflight", "prepare", "return_to_start"]
