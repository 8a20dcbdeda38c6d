"""Checks that need more than the episode schema: a robot episode against its robot's limits.

:func:`tacumi_transfer.episode.validate.validate_episode` knows streams and units but not
robots (the episode layer sits below :mod:`tacumi_transfer.robots`); this module joins the two
so that ``validate`` refuses, for example, a retimed path 5 rad beyond a joint limit.

Commanded paths (mapped, retimed) must lie inside the limits to 1e-6 rad, and a retimed
path's velocities inside ``dq_max``; measured joints (teleop, replay) get 0.02 rad of slack
for the simulator's joint-limit compliance -- far below any unit or format error.
"""

from __future__ import annotations

import os

from ..episode.checks import load_stream
from ..episode.io import EpisodeFile
from ..episode.stages import Mapped, Replayed, Retimed, Teleop
from ..robots import load_robot

MEASURED_SLACK_RAD = 0.02


def check_robot_limits(path: str | os.PathLike) -> list[str]:
    """Check a robot episode's joint streams against its robot; returns the streams checked."""
    checked: list[str] = []
    with EpisodeFile(path) as ep:
        record = ep.metadata.stage
        if not isinstance(record, (Mapped, Teleop)):
            return checked
        limits = load_robot(record.robot).limits
        measured = isinstance(record, (Replayed, Teleop))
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
    return checked
