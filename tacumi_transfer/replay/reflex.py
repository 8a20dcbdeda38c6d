"""Franka's collision reflex in the replay: where a real arm would have stopped.

A real Franka stops with a ``cartesian_reflex`` error as soon as its estimated external wrench
on the end effector exceeds the collision thresholds set with ``setCollisionBehavior``. The
values here are the ones libfranka's own examples set (``setDefaultBehavior``): 20 N along each
Cartesian axis and 25 Nm about each (the "upper" thresholds; the examples set lower = upper).
A position-controlled simulated arm has no such limit: stiff against an inextensible cable it
pulls on until its joints saturate (one replay reached 181 N and 2 635 N at the wrist), and
what its F/T then reads is no measurement of anything a robot would do. The replay therefore
checks every physics step:

    w_lp[k] = w_lp[k-1] + a (w[k] - w_lp[k-1]),    a = dt / (dt + 1 / (2 pi f_c))

the grasp wrench the arm applies to the cable (world axes, about the TCP, rotated into the arm's
base frame), low-passed at ``bandwidth_hz`` (libfranka's estimate is filtered too, and the
constraint solver's single-step spikes at a jaw closing are not a collision), and stops the run
at the first component beyond its threshold, recording it (:class:`ReflexRecord`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..episode.stages import ReflexRecord

AXES = "xyz"


@dataclass(frozen=True)
class ReflexThresholds:
    force_n: tuple[float, float, float] = (20.0, 20.0, 20.0)
    torque_nm: tuple[float, float, float] = (25.0, 25.0, 25.0)
    bandwidth_hz: float = 30.0


class ReflexMonitor:
    """Per arm, the low-passed external wrench against the thresholds (module docstring)."""

    def __init__(self, thresholds: ReflexThresholds, dt: float, R_base_world: dict[str, np.ndarray]) -> None:
        self.thresholds = thresholds
        self.alpha = dt / (dt + 1.0 / (2.0 * np.pi * thresholds.bandwidth_hz))
        self.R_base_world = R_base_world
        self.state = {arm: np.zeros(6) for arm in R_base_world}
        self.limits = np.array(list(thresholds.force_n) + list(thresholds.torque_nm))

    def check(self, t: float, arm: str, wrench_world: np.ndarray) -> ReflexRecord | None:
        """Feed one step's wrench ``(6,)`` (world axes); a record when this step trips the reflex."""
        R = self.R_base_world[arm]
        w = np.concatenate([R @ wrench_world[:3], R @ wrench_world[3:]])
        s = self.state[arm] = self.state[arm] + self.alpha * (w - self.state[arm])
        over = np.flatnonzero(np.abs(s) > self.limits)
        if len(over) == 0:
            return None
        i = int(over[np.argmax(np.abs(s[over]) / self.limits[over])])
        return ReflexRecord(time=float(t), arm=arm, quantity=f"{'force' if i < 3 else 'torque'} {AXES[i % 3]}",
                            value=float(s[i]), threshold=float(self.limits[i]))
