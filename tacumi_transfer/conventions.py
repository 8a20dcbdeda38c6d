"""Names from ``docs/CONVENTIONS.md``: event classes, trigger events, hands, platforms.

Every module takes these from here so the label ids are defined once.
"""

from __future__ import annotations

from typing import Literal

EVENT_CLASSES: tuple[str, ...] = ("idle", "grasped", "under_linear_force", "under_torque", "released")
"""Per-frame event classes; the index is the label id stored in episodes."""

TRIGGER_EVENTS: tuple[str, ...] = ("none", "pull", "lock", "release")
"""Trigger events on the raw F/T channel; the index is the stored id."""

Hand = Literal["left", "right"]
"""A hand of the handheld rig, or the arm that stands in for it."""
HANDS: tuple[str, ...] = ("left", "right")

PLATFORMS: tuple[str, ...] = ("handheld", "teleop", "sim", "robot")
"""Where an episode was recorded; ``robot``: a real arm (``execute`` on an FCI address)."""

IDLE = EVENT_CLASSES.index("idle")

DEFAULT_COMMON_RATE_HZ = 1000.0 / 60.0
"""The common learning clock: the tactile rate, 16.67 Hz (60 ms)."""

DEFAULT_PHYSICS_RATE_HZ = 240.0
"""The simulator's physics (and, on a robot, control) rate: PyBullet's default step, the handheld demos' rate."""

DEFAULT_SOLVER_ITERATIONS = 30
"""PyBullet's constraint-solver iterations per step for the cable world (the handheld demos' and replays')."""

DEFAULT_ALPHA = 0.05
"""The verdict's family-wise error rate over a demo's skills."""

START_TOLERANCE_RAD = 0.05
"""``execute``: the largest joint gap between the arm and the plan's start that the lead-in may close (rad); beyond
it the pre-flight refuses (move the arm nearer with Franka Desk first)."""

ENSEMBLE_BASE_SD_M = 5e-6
"""A robot ensemble member's base shift, sd per axis (m): a real cell's repeatability scale (``replay --ensemble``)."""

ENSEMBLE_JITTER_S = 1e-3
"""A robot ensemble member's command timing jitter, within one 1-ms control cycle (s)."""

COMPARE_BANDWIDTH_HZ = 4.0
"""The comparison's zero-phase low-pass on both wrenches, in Hz: contact forces, not the cable's chatter."""

DEFAULT_SMOOTH_HZ = 12.0
"""The mapping's low-pass of TCP paths before IK, in Hz. The tracker's white jitter (0.5 mm, 0.05 deg per
60-Hz sample) puts joint accelerations beyond the
robot's limits into a path followed at the demo's pace; a zero-phase low-pass at 12 Hz keeps the hand's
motion and its 8-12 Hz tremor and removes most of the jitter: on simulated demos it brings the path
closer to the true TCP path (95th-percentile error 0.67 -> 0.50 mm)."""


def event_id(name: str) -> int:
    """Label id of an event class name (``ValueError`` for an unknown name)."""
    return EVENT_CLASSES.index(name)

ENGINES: tuple[str, ...] = ("pybullet", "mujoco")
"""The physics engines behind the simulated task world (:mod:`tacumi_transfer.sim.engines`); the first is the
default, the second the optional extra ``[mujoco]``."""
