"""The physics engines behind the task world, and each engine's embodiments.

``pybullet`` (the default) and ``mujoco`` (the optional extra ``[mujoco]``) build the same
board, clips, cable, hands and Franka pair (:mod:`tacumi_transfer.sim.scene` and
:mod:`tacumi_transfer.sim.mujoco_scene`); a caller names the engine once and asks here for the
embodiment that runs in it, so the rest of a stage does not know which engine runs.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from ..conventions import ENGINES
from ..errors import InputError
from .embodiment import Embodiment

Engine = Literal["pybullet", "mujoco"]


def check_engine(engine: str) -> Engine:
    """``engine`` if it is known (a one-line :class:`InputError` naming the choices otherwise)."""
    if engine not in ENGINES:
        raise InputError(f"engine must be one of {', '.join(ENGINES)}, got {engine!r}")
    return engine  # type: ignore[return-value]


def human_hands(engine: str = "pybullet") -> Embodiment:
    """A human's two kinematic hands in ``engine``."""
    if check_engine(engine) == "mujoco":
        from .mujoco_bodies import MujocoHumanHands

        return MujocoHumanHands()
    from .hands import HumanHands

    return HumanHands()


def franka_pair(engine: str, T_world_base: dict[str, np.ndarray], q0: dict[str, np.ndarray],
                robot: str = "panda") -> Embodiment:
    """The replaying Franka pair (joint targets) in ``engine``."""
    if check_engine(engine) == "mujoco":
        from .mujoco_bodies import MujocoFrankaPair

        return MujocoFrankaPair(T_world_base, q0, robot)
    from .franka import FrankaPair

    return FrankaPair(T_world_base, q0, robot)


def teleoperated_franka_pair(engine: str, T_world_base: dict[str, np.ndarray], start: dict[str, np.ndarray],
                             robot: str = "panda") -> Embodiment:
    """The Franka pair commanded by TCP poses in ``engine``."""
    if check_engine(engine) == "mujoco":
        from .mujoco_bodies import MujocoTeleoperatedFrankaPair

        return MujocoTeleoperatedFrankaPair(T_world_base, start, robot)
    from .franka import TeleoperatedFrankaPair

    return TeleoperatedFrankaPair(T_world_base, start, robot)
