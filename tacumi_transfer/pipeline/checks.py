"""Checks that need more than the episode schema: a robot episode against its robot's limits.

:func:`tacumi_transfer.episode.validate.validate_episode` knows streams and units but not
robots (the episode layer sits below :mod:`tacumi_transfer.robots`); this module joins the two
so that ``validate`` refuses, for example, a retimed path 5 rad beyond a joint limit.

Commanded paths (mapped, retimed) must lie inside the limits to 1e-6 rad, and a retimed
path's velocities inside ``dq_max`` and its finite differences (velocity, acceleration, jerk) inside
the limits as ``execute``'s pre-flight reads them; measured joints (teleop, replay) get 0.02 rad of slack
for the simulator's joint-limit compliance -- far below any unit or format error; an executed recording's
joints are measured too (a real arm's measured positions are no commanded path).

:func:`check_rehearsal` joins a retimed file and its replay: whether the simulator ran that very
trajectory without a failed task event, a collision reflex or the arms touching, before
``execute --rehearsed`` lets a real arm run it.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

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


# --- rehearsal ----------------------------------------------------------------------------------

@dataclass(frozen=True)
class Rehearsal:
    """Whether a replay rehearsed a retimed trajectory cleanly (``execute --rehearsed``)."""

    replayed: str
    engine: str
    problems: tuple[str, ...]
    """What happened in simulation that must not happen on the arm, earliest first; empty: a clean rehearsal."""

    @property
    def ok(self) -> bool:
        return not self.problems


def check_rehearsal(retimed: str | os.PathLike, replayed: str | os.PathLike, *,
                    skill: int | None = None) -> Rehearsal:
    """Was ``retimed`` replayed in simulation (``replayed``) without anything a real arm must not meet?

    The replay must have run this very joint path (its recorded digest against the file's, so an edited or
    re-made retimed file is not covered by an old rehearsal), without injected faults, to its end, with every
    task event of the demo re-enacted (:mod:`tacumi_transfer.compare.events`: a missed grasp, a release with
    nothing held, a clip not captured), no collision reflex and the arms never touching. With ``skill``,
    only what happened up to that skill's end counts: a skill executed alone never meets what follows it.
    """
    from ..compare.api import expected_events
    from ..compare.events import check_events
    from ..episode.stages import require_stage
    from ..replay.api import retimed_digest

    file = str(replayed)
    with EpisodeFile(replayed) as ep:
        record = require_stage(ep.metadata.stage, Replayed, file=file)
        t_run = load_stream(ep, "right/joint_position")[0]
    with EpisodeFile(retimed) as ep:
        plan = require_stage(ep.metadata.stage, Retimed, file=str(retimed))
    if skill is not None and not 0 <= skill < len(plan.skills):
        raise InputError(f"--skill {skill} is out of range: the trajectory has {len(plan.skills)} skills",
                         file=str(retimed))
    end = plan.skills[skill].robot_end if skill is not None else float("inf")
    problems: list[tuple[float, str]] = []  # (robot time, what)
    if record.trajectory_sha256 is None:
        problems.append((-1.0, "it records no digest of the trajectory it ran (a replay made before execute "
                               "could check one): replay the retimed file again"))
    elif record.trajectory_sha256 != retimed_digest(retimed):
        problems.append((-1.0, f"it replayed another trajectory than {retimed}"))
    if record.faults:
        problems.append((-1.0, f"it ran with injected faults ({', '.join(record.faults)})"))
    planned_end = max(s.robot_end for s in plan.skills)
    if t_run[-1] < min(planned_end, end) - 2.0 / record.physics_rate_hz and not record.reflexes:
        problems.append((float(t_run[-1]), f"it stopped at robot {t_run[-1]:.2f} s of the trajectory's "
                                           f"{planned_end:.2f} s"))
    # the retimed file's labels are on the robot's clock, as the replay's events are: matched on that clock
    for check in check_events(expected_events(retimed), record.events, t_run, t_run):
        if check.failed and check.demo_t <= end:
            problems.append((check.demo_t, f"the {check.hand} {check.kind} at robot {check.demo_t:.2f} s: "
                                           f"{check.status}" + (f" ({check.note})" if check.note else "")))
    for r in record.reflexes:
        if r.time <= end:
            problems.append((r.time, f"Franka's collision reflex would have stopped the {r.arm} arm at robot "
                                     f"{r.time:.2f} s ({r.quantity} {r.value:.1f})"))
    for c in record.arm_contacts:
        if c.start <= end:
            problems.append((c.start, f"the arms touched at robot {c.start:.2f}-{c.end:.2f} s "
                                      f"({c.max_force_n:.1f} N)"))
    return Rehearsal(file, record.engine, tuple(text for _, text in sorted(problems, key=lambda p: p[0])))
