"""Checks that need more than the episode schema: a robot episode against its robot's limits.

:func:`tacumi_transfer.episode.validate.validate_episode` knows streams and units but not
robots (the episode layer sits below :mod:`tacumi_transfer.robots`); this module joins the two
so that ``validate`` refuses, for example, a retimed path 5 rad beyond a joint limit.

Commanded paths (mapped, retimed) must lie inside the limits to 1e-6 rad, and a retimed
path's velocities inside ``dq_max`` and its finite differences (velocity, acceleration, jerk) inside
the limits as ``execute``'s pre-flight reads them; measured joints (teleop, replay) get 0.02 rad of slack
for the simulator's joint-limit compliance -- far below any unit or format error; an executed recording's
joints are measured too (a real arm's measured positions are no commanded path).
"""

from __future__ import annotations

import os

import numpy as np

from ..episode.checks import load_stream
from ..episode.io import EpisodeFile
from ..episode.stages import Executed, Mapped, Replayed, Retimed, Teleop
from ..errors import InputError
from ..robots import JointLimits, load_robot

MEASURED_SLACK_RAD = 0.02


def check_robot_limits(path: str | os.PathLike) -> list[str]:
    """Check a robot episode's joint streams against its robot; returns the streams checked."""
    checked: list[str] = []
    with EpisodeFile(path) as ep:
        record = ep.metadata.stage
        if not isinstance(record, (Mapped, Teleop)):
            return checked
        limits = load_robot(record.robot).limits
        measured = isinstance(record, (Replayed, Teleop, Executed))  # joints the robot reported, not commands
        for arm in ("left", "right"):
            key = f"{arm}/joint_position"
            if ep.has_stream(key):
                _, q = load_stream(ep, key)
                limits.check_positions(q, file=str(path), stream=key, tol=MEASURED_SLACK_RAD if measured else 1e-6)
                checked.append(key)
            key = f"{arm}/joint_velocity"
            if isinstance(record, Retimed) and not measured and ep.has_stream(key):
                _, dq = load_stream(ep, key)
                limits.check_velocities(dq, file=str(path), stream=key)
                checked.append(key)
            if isinstance(record, Retimed) and not measured and ep.has_stream(f"{arm}/joint_position"):
                t, q = load_stream(ep, f"{arm}/joint_position")
                check_finite_differences(q, t, limits, file=str(path), stream=f"{arm}/joint_position")
    return checked


def check_finite_differences(q: np.ndarray, t: np.ndarray, limits: JointLimits, *, file: str, stream: str,
                             rel_tol: float = 1e-6) -> None:
    """Refuse a commanded joint path ``q`` (N, dof) on its clock ``t`` (N,) whose velocity, acceleration or jerk by
    finite differences leaves the robot's limits (one line: the first sample, the joint, the ratio). Regression:
    ``validate`` passed a retimed file with a 20 rad/s step in its positions (its stored velocities were
    untouched) that ``execute``'s pre-flight refuses by the same differences."""
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    if not dt > 0:
        return
    d = np.asarray(q, float)
    for name, bound in (("velocity", limits.dq_max), ("acceleration", limits.ddq_max), ("jerk", limits.dddq_max)):
        d = np.diff(d, axis=0) / dt
        over = np.abs(d) > bound * (1 + rel_tol)
        if over.any():
            i, j = (int(v[0]) for v in np.nonzero(over))
            raise InputError(f"joint {j + 1}'s {name} by finite differences at {dt * 1e3:.3g} ms is "
                             f"{abs(d[i, j]) / bound[j]:.2f} x its limit; execute would refuse it",
                             file=file, stream=stream, index=i + 1)
