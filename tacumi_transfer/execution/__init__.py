"""Stage 5b: execute retimed skills on a real Franka through libfranka (``execute``)."""

from .franka import (
                     ExecutionPlan,
                     ExecutionResult,
                     ExecutionStopped,
                     FrankaClient,
                     PylibfrankaClient,
                     RobotInfo,
                     execute,
                     plan_from_retimed,
                     preflight,
)

__all__ = ["ExecutionPlan", "ExecutionResult", "ExecutionStopped", "FrankaClient", "PylibfrankaClient", "RobotInfo",
           "execute", "plan_from_retimed", "preflight"]
