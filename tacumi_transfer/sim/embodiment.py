"""What drives the hands of the cable-mounting world: the :class:`Embodiment` base class.

The same task world (:class:`tacumi_transfer.sim.world.TaskWorld`) is driven by three
bodies: a human's two hands (:class:`tacumi_transfer.sim.hands.HumanHands`), a
teleoperated Franka pair and a replaying Franka pair
(:mod:`tacumi_transfer.sim.franka`). An embodiment owns its bodies in the physics
client, tells the world where each hand's TCP is and which body a closed jaw ties the
cable to, and turns commands into motion around the world's physics step:

    embodiment.attach(world)    # once: add its bodies (MuJoCo: before the model is compiled)
    embodiment.bind()           # once the world is complete
    embodiment.apply(command)   # before the step: velocities, motor targets
    world physics step
    embodiment.settle()         # after the step: e.g. kinematic hands snap onto their pose

The grasp and clip rules are the world's, never the embodiment's, so a demo and its
replay obey the same rules by construction.
"""

from __future__ import annotations

from typing import Any

import numpy as np


class Embodiment:
    """Base class: override :meth:`attach`, :meth:`T_world_tcp`, :meth:`holder`, :meth:`apply`."""

    hands: tuple[str, ...] = ("left", "right")
    has_geometry: bool = False
    """True when the bodies are visible to the camera (robots); hands get visual stand-ins."""
    readings_lag_steps: int = 0
    """:meth:`robot_readings` describe the state this many physics steps before the world's clock (the recorder
    stamps them so): MuJoCo's arms read the step's start state, whose acceleration only the step reveals."""

    def attach(self, world: Any) -> None:
        """Create the bodies in ``world``, the engine's cable world (called once): PyBullet's
        :class:`~tacumi_transfer.sim.scene.CableWorld` after its cable has settled, MuJoCo's
        :class:`~tacumi_transfer.sim.mujoco_scene.MujocoCableWorld` before its model is compiled."""
        raise NotImplementedError

    def bind(self) -> None:
        """After the world is complete (MuJoCo: compiled): resolve engine addresses (nothing by default)."""

    def T_world_tcp(self, hand: str) -> np.ndarray:
        """Where ``hand``'s TCP is now (4x4, world)."""
        raise NotImplementedError

    def holder(self, hand: str) -> tuple[int, int]:
        """``(body, link)`` a closing jaw ties the cable to; its link frame is the TCP."""
        raise NotImplementedError

    def apply(self, command: dict) -> None:
        """Act on ``command`` for the next physics step (its type is the embodiment's)."""
        raise NotImplementedError

    def settle(self) -> None:
        """After the physics step (nothing by default)."""

    def robot_readings(self) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] | None:
        """Per arm ``(q, dq, tau, wrist F/T)`` after a step, for robots; None for hands."""
        return None
