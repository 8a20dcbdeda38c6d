"""Retime a mapped demonstration skill by skill under Franka's limits (ruckig), both arms in step.

Skills are the label segments (or segmenter predictions later). For each skill
both arms follow their joint paths online with one shared time scale ``alpha``
(the largest that keeps both TCP tracking errors within the tolerance; where no
scale does, the one with the smallest error, reported), so the
hands stay synchronised as in the demo; each skill starts and ends at rest, and
the arms move between skills (and from the start posture) by ruckig
state-to-state moves, the faster arm waiting at rest for the slower. The result
is a 1 kHz joint trajectory per arm and the time map robot time -> demo time.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..episode.io import EpisodeSource, open_source, source_name, write_episode
from ..episode.model import Episode, EpisodeMetadata, Labels, Stream, TriggerInterval
from ..episode.stages import Mapped, Retimed, SkillRecord, require_stage
from ..errors import InputError
from ..robots import DEFAULT_ROBOT, JointLimits, load_robot
from .follow import ALPHA_LADDER, follow, tcp_error
from .guard import state_to_state

DT = 1e-3
ARMS = ("left", "right")


@dataclass
class RetimedTrajectory:
    q: dict[str, np.ndarray]
    dq: dict[str, np.ndarray]
    ddq: dict[str, np.ndarray]
    demo_time: np.ndarray
    skills: list[SkillRecord] = field(default_factory=list)

    @property
    def robot_time(self) -> np.ndarray:
        return np.arange(len(self.demo_time)) * DT


def skill_spans(t: np.ndarray, labels: Labels | None, min_frames: int = 3,
                breaks: np.ndarray | None = None) -> list[tuple[int, int, int]]:
    """``(first frame, last frame, class id)`` per skill on the mapping clock ``t``; short runs merge backwards.

    ``breaks``: extra frames that start a new span (joint-path discontinuities: the
    robot reconfigures there with a state-to-state move instead of following).
    """
    if labels is None or len(labels.frame_class_ids) == 0:
        ids = np.zeros(len(t), dtype=int)
    else:
        idx = np.clip(np.searchsorted(labels.frame_timestamps, t, side="right") - 1, 0, None)
        ids = np.asarray(labels.frame_class_ids)[idx]
    change = np.flatnonzero(np.diff(ids)) + 1
    if breaks is not None and len(breaks):
        change = np.union1d(change, np.asarray(breaks, dtype=int))
    starts = np.concatenate([[0], change])
    ends = np.concatenate([change, [len(t)]]) - 1
    spans: list[list[int]] = []
    set_breaks = set() if breaks is None else {int(b) for b in breaks}
    for s, e in zip(starts, ends):
        if spans and s not in set_breaks and (e - s + 1 < min_frames or spans[-1][1] - spans[-1][0] + 1 < min_frames):
            spans[-1][1] = e
        else:
            spans.append([s, e, int(ids[s])])
    return [tuple(s) for s in spans]


def _pad(arrays: dict, n: int) -> None:
    for arm, (q, dq, ddq) in arrays.items():
        extra = n - len(q)
        if extra > 0:
            dof = q.shape[1]
            arrays[arm] = (np.vstack([q, np.repeat(q[-1:], extra, 0)]), np.vstack([dq, np.zeros((extra, dof))]),
                           np.vstack([ddq, np.zeros((extra, dof))]))


def path_breaks(q_paths: dict[str, np.ndarray], max_step_rad: float = 0.15) -> np.ndarray:
    """Frames where any arm's joint path jumps (an IK reconfiguration)."""
    out = [np.flatnonzero(np.abs(np.diff(q, axis=0)).max(axis=1) > max_step_rad) + 1 for q in q_paths.values()]
    return np.unique(np.concatenate(out)) if out else np.zeros(0, dtype=int)


def retime(t: np.ndarray, q_paths: dict[str, np.ndarray], labels: Labels | None, *, tolerance_m: float = 1e-3,
           q_start: dict[str, np.ndarray] | None = None, robot: str = DEFAULT_ROBOT) -> RetimedTrajectory:
    """Retime both arms' joint paths (on demo clock ``t``) skill by skill (see module docstring)."""
    arm = load_robot(robot)
    limits = arm.limits

    def fk_positions(Q):
        return arm.fk_many(Q)[:, :3, 3]

    q_start = q_start or {a: arm.q_home for a in q_paths}
    parts = {a: ([], [], []) for a in q_paths}
    demo_parts: list[np.ndarray] = []
    skills: list[SkillRecord] = []
    current = {a: np.asarray(q_start[a], dtype=float) for a in q_paths}
    robot_clock = 0.0
    for first, last, class_id in skill_spans(t, labels, breaks=path_breaks(q_paths)):
        # Move (at rest to at rest) to the skill's first point.
        moves = {a: state_to_state(limits, current[a], q_paths[a][first]) for a in q_paths}
        n = max(len(m[0]) for m in moves.values())
        _pad(moves, n)
        for a, m in moves.items():
            for lst, arr in zip(parts[a], m):
                lst.append(arr)
        demo_parts.append(np.full(n, t[first]))
        robot_clock += n * DT
        # Follow the skill with the largest shared alpha that keeps both arms within tolerance.
        tp = t[first:last + 1]
        best = None
        for alpha in ALPHA_LADDER:
            results = {a: follow(tp, q_paths[a][first:last + 1], alpha, limits) for a in q_paths}
            errors = {a: tcp_error(fk_positions, r, tp, q_paths[a][first:last + 1]) for a, r in results.items()}
            worst = max(errors.values())
            stalled = best is not None and worst > 0.97 * best[0]
            if best is None or worst < best[0]:
                best = (worst, alpha, results, errors)
            if worst <= tolerance_m or (stalled and alpha < ALPHA_LADDER[2]):
                break  # within tolerance, or slowing down no longer helps (the error is in the path)
        _, alpha, results, errors = best
        n = max(len(r.q) for r in results.values())
        follows = {a: (r.q, r.dq, r.ddq) for a, r in results.items()}
        _pad(follows, n)
        longest = max(results.values(), key=lambda r: len(r.q))
        demo = np.concatenate([longest.demo_time, np.full(n - len(longest.demo_time), tp[-1])])
        for a, m in follows.items():
            for lst, arr in zip(parts[a], m):
                lst.append(arr)
            current[a] = m[0][-1]
        demo_parts.append(demo)
        skills.append(SkillRecord(class_id=class_id, demo_start=float(tp[0]), demo_end=float(tp[-1]),
                                  robot_start=robot_clock, robot_end=robot_clock + n * DT, alpha=alpha,
                                  max_tcp_error_mm={a: e * 1e3 for a, e in errors.items()}))
        robot_clock += n * DT
    out = {a: tuple(np.vstack(lst) for lst in parts[a]) for a in q_paths}
    return RetimedTrajectory({a: v[0] for a, v in out.items()}, {a: v[1] for a, v in out.items()},
                             {a: v[2] for a, v in out.items()}, np.concatenate(demo_parts), skills)


@dataclass
class LimitCheck:
    """Worst finite-difference value over the limit, per quantity (<= 1 means within)."""

    position: float
    velocity: float
    acceleration: float
    jerk: float

    ROUND_OFF = 1e-6
    """Finite differences of a trajectory planned at the limit overshoot it by float round-off."""

    @property
    def ok(self) -> bool:
        return max(self.position, self.velocity, self.acceleration, self.jerk) <= 1.0 + self.ROUND_OFF


def check_limits(q: np.ndarray, dt: float = DT, limits: JointLimits | None = None) -> LimitCheck:
    """Finite differences at ``dt`` against the robot's limits (ratio to the limit; default the Panda's)."""
    lim = limits or load_robot(DEFAULT_ROBOT).limits
    v = np.diff(q, axis=0) / dt
    a = np.diff(v, axis=0) / dt
    j = np.diff(a, axis=0) / dt
    below = np.max((lim.q_min - q) / (lim.q_max - lim.q_min))
    above = np.max((q - lim.q_max) / (lim.q_max - lim.q_min))
    pos = 1.0 + max(below, above, -1.0)  # <= 1 inside the range
    return LimitCheck(pos, float(np.max(np.abs(v) / lim.dq_max)), float(np.max(np.abs(a) / lim.ddq_max)),
                      float(np.max(np.abs(j) / lim.dddq_max)))


def retime_mapped(source: EpisodeSource, *, tolerance_m: float = 1e-3) -> tuple[RetimedTrajectory, Episode]:
    """Retime a mapped episode (path or :class:`Episode`); returns the trajectory and the robot-side episode."""
    path = source_name(source)
    with open_source(source) as ep:
        meta = ep.metadata
        record = require_stage(meta.stage, Mapped, file=path)
        streams = {a: ep.stream(f"{a}/joint_position") for a in ARMS if ep.has_stream(f"{a}/joint_position")}
        if not streams:
            raise InputError("no joint_position streams", file=path)
        t = np.asarray(next(iter(streams.values())).timestamps[()])
        for a, s in streams.items():
            if not np.array_equal(np.asarray(s.timestamps[()]), t):
                raise InputError("the arms' joint paths are on different clocks", file=path,
                                 stream=f"{a}/joint_position")
        q_paths = {a: np.asarray(s.data[()]) for a, s in streams.items()}
        labels = ep.labels
    traj = retime(t, q_paths, labels, tolerance_m=tolerance_m, robot=record.robot)
    tau = traj.robot_time
    stage = Retimed(**(record.model_dump() | dict(stage="retimed", mapped=path, skills=traj.skills,
                                                  stop_at_skills=True)))
    episode = Episode(EpisodeMetadata(platform="sim", task=meta.task, operator=meta.operator,
                                      calibration_ref=meta.calibration_ref, episode_id=f"{meta.episode_id}_retimed",
                                      extra=dict(meta.extra), stage=stage))
    for a in traj.q:
        episode.add(Stream(a, "joint_position", tau, traj.q[a], 1000.0))
        episode.add(Stream(a, "joint_velocity", tau, traj.dq[a], 1000.0))
        episode.add(Stream(a, "demo_time", tau, traj.demo_time, 1000.0))
    if labels is not None:
        frames = np.arange(0.0, tau[-1], 0.06)
        demo_at = np.interp(frames, tau, traj.demo_time)
        idx = np.clip(np.searchsorted(labels.frame_timestamps, demo_at, side="right") - 1, 0, None)
        ids = np.asarray(labels.frame_class_ids)[idx]
        triggers = {hand: [TriggerInterval(float(robot_time_at(traj.demo_time, iv.start)),
                                           float(robot_time_at(traj.demo_time, iv.end)), iv.trigger_id)
                           for iv in intervals] for hand, intervals in labels.triggers.items()}
        episode.labels = Labels(frames, ids, Labels.segments_from_frames(frames, ids), triggers)
    return traj, episode


def robot_time_at(demo_time: np.ndarray, t_demo, dt: float = DT) -> np.ndarray:
    """Robot time (s) of the first 1 kHz sample whose demo time reaches ``t_demo`` (the time map's inverse)."""
    idx = np.searchsorted(np.asarray(demo_time), np.asarray(t_demo, dtype=float), side="left")
    return np.clip(idx, 0, len(demo_time) - 1) * dt


def write_retimed(out: str | os.PathLike, episode: Episode) -> Path:
    return write_episode(out, episode)
