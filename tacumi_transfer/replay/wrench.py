"""The external contact wrench from a robot's wrist F/T sensor {R}.

The sensor reading is what the tool (gripper) puts on the flange, in {R} (``handle`` =
the flange), torque about its origin. Newton-Euler on the tool gives

    reading = W_payload + W_ext,   W_payload = weight minus inertia (:func:`tacumi_transfer.wrench.payload_wrench`)

so the contact wrench the environment exerts on the tool is ``W_ext = reading - W_payload``,
with ``W_payload`` from the gripper's URDF inertials (everything distal of ``handle``) and
the flange's motion (central differences of the logged poses): the same tool model the
handheld F/T compensation uses.
"""

from __future__ import annotations

import numpy as np

from ..episode.checks import load_stream
from ..episode.stages import base_poses
from ..errors import InputError
from ..robots import default_gripper
from ..transforms import matrix_from_xyzquat
from ..wrench import GRAVITY_WORLD, Payload, payload_wrench

ROBOT_SENSOR_FRAME = "handle"
"""The gripper frame bolted to the flange: the robot's wrist sensor frame {R}."""


def robot_tool_payload() -> Payload:
    """Inertia of the whole TacUMI gripper below the wrist sensor, in {R}."""
    return default_gripper().payload(ROBOT_SENSOR_FRAME)


def external_wrench_robot(ft_wrench_R: np.ndarray, T_world_R: np.ndarray, dt: float,
                          payload: Payload | None = None, gravity_world=GRAVITY_WORLD) -> np.ndarray:
    """``(N, 6)`` contact wrench on the tool in {R} from wrist readings ``(N, 6)`` and sensor poses ``(N, 4, 4)``."""
    payload = payload or robot_tool_payload()
    return np.asarray(ft_wrench_R, dtype=np.float64) - payload_wrench(payload, np.asarray(T_world_R), dt,
                                                                      gravity_world)


def robot_contact_wrench(ep, hand: str = "right") -> tuple[np.ndarray, np.ndarray, float]:
    """``(t, wrench (N, 6), rate)``: a robot episode's contact wrench in {R} (wrist F/T tared with the
    tool model); ``ep`` is any episode source with a robot stage record (its base placement)."""
    for key in (f"{hand}/ft_wrench", f"{hand}/flange_pose"):
        if not ep.has_stream(key):
            raise InputError("robot episode lacks a stream", file=str(ep.path), stream=key)
    record = ep.metadata.stage
    if record is None or not hasattr(record, "T_world_base"):
        raise InputError("not a robot episode: its stage record has no base placement (T_world_base)",
                         file=str(ep.path))
    t, ft = load_stream(ep, f"{hand}/ft_wrench")
    t_flange, flange = load_stream(ep, f"{hand}/flange_pose")
    if len(t_flange) != len(t) or len(t) < 3:
        raise InputError("the flange poses are not on the wrist F/T's clock", file=str(ep.path),
                         stream=f"{hand}/flange_pose")
    T_base_flange = matrix_from_xyzquat(flange)
    T_world_base = base_poses(record)[hand]
    rate = 1.0 / float(np.median(np.diff(t)))
    return t, external_wrench_robot(ft, T_world_base @ T_base_flange, 1.0 / rate), rate
