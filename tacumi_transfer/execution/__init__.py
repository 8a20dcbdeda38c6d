"""Stage 5b: execute retimed skills on a real Franka through libfranka (``execute``)."""

from .franka import (
                     ExecutionPlan,
                     ExecutionResult,
                     ExecutionStopped,
                     FrankaClient,
                     PylibfrankaClient,
                     RobotInfo,
                     execute,
                     join_to_arm,
                     plan_from_retimed,
                     preflight,
                     prepare,
)

__all__ = ["ExecutionPlan", "ExecutionResult", "ExecutionStopped", "FrankaClient", "PylibfrankaClient", "RobotInfo",
           "execute", "join_to_arm", "plan_from_retimed", "preflight", "prepare"]
