"""The external contact wrench from the simulated wrist F/T sensor {R}.

The cell logs the sensor reading as a real sensor gives it: the wrench the
tool (gripper) puts on the flange, in {R} (``handle`` = ``panda_link8``),
torque about its origin; that is minus PyBullet's joint reaction (which is
the parent's wrench on the child subtree). Newton-Euler on the tool gives

    reading = W_payload + W_ext,   W_payload = m (g - a_com) ... (weight minus inertia)

so the contact wrench the environment exerts on the tool is
``W_ext = reading - W_payload``, with ``W_payload`` from the gripper's URDF
inertials (everything distal of ``handle``) and the flange's motion (central
differences of the logged poses): the same tool model the handheld F/T
compensation uses (:func:`tacumi_transfer.calibration.ft_payload.payload_wrench`).
"""

from __future__ import annotations

import numpy as np

from ..calibration.ft_payload import payload_wrench
from ..robots import Payload, default_gripper

ROBOT_SENSOR_FRAME = "handle"
"""The gripper frame bolted to the flange: the robot's wrist sensor frame {R}."""


def robot_tool_payload() -> Payload:
    """Inertia of the whole TacUMI gripper below the wrist sensor, in {R}."""
    return default_gripper().payload(ROBOT_SENSOR_FRAME)


def external_wrench_robot(ft_wrench_R: np.ndarray, T_world_R: np.ndarray, dt: float,
                          payload: Payload | None = None, gravity_world=(0.0, 0.0, -9.81)) -> np.ndarray:
    """``(N, 6)`` contact wrench on the tool in {R} from wrist readings ``(N, 6)`` and sensor poses ``(N, 4, 4)``."""
    payload = payload or robot_tool_payload()
    return np.asarray(ft_wrench_R, dtype=np.float64) - payload_wrench(payload, np.asarray(T_world_R), dt,
                                                                      gravity_world)
