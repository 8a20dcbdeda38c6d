"""Retime a mapped demonstration under the robot's limits: both arms on one path speed, near time-optimal.

The joint paths of both arms (on the demo clock ``t``) form one path ``q(s)`` with ``s`` the
demo time, so the arms stay in step. Between joint-path discontinuities (IK
reconfigurations) and, with ``stop_at_skills``, between skills, each piece is timed by

1. the time-optimal speed under the velocity and acceleration limits (TOPP-RA,
   :mod:`.profile`), planned with a margin under them and, with ``speed="demo"``, no faster
   than the demonstration (``sd <= 1``: where the limits allow the human's pace, the robot
   keeps it); the piece starts and ends at rest;
2. a moving average of that time law over 15 ms (:func:`.profile.smooth_time_law`): TOPP-RA's
   bang-bang path acceleration becomes jerk-limited ramps while the robot stays on the path;
3. a check of every limit by finite differences at 1 kHz (velocity, acceleration, jerk):
   where the path's own curvature still breaks one, the speed is capped locally and the
   piece replanned.

The trajectory is the path itself at that timing, so the TCP follows the mapped path to
within the spline's difference from the linear interpolation of its samples (reported as
the tracking error, robot against demo path at the same demo time). Pieces are joined by
ruckig state-to-state moves (jerk-limited, at rest to at rest, both arms arriving
together), as is the move from the start posture. ruckig's online mode, chasing the moving
reference, was tried as the follower: on feasible references it lagged by up to 5 mm, so
the timing is made feasible instead and ruckig plans the moves.

The result is a 1 kHz joint trajectory per arm and the time map robot time -> demo time
(monotonic). Skills (label segments) are units of the report: each has its demo and robot
span and tracking error, but the robot does not stop between them unless asked.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..conventions import HANDS
from ..episode.checks import load_stream
from ..episode.io import EpisodeSource, open_source, source_name, write_episode
from ..episode.model import Episode, EpisodeMetadata, Labels, Stream, TriggerInterval
from ..episode.stages import Mapped, Retimed, SkillRecord, require_stage
from ..errors import InputError
from ..robots import DEFAULT_ROBOT, JointLimits, RobotModel, load_robot
from .guard import state_to_state
from .profile import path_spline, reference, sample_profile, smooth_time_law, topp_ra

DT = 1e-3
ARMS = HANDS
SPEEDS = ("demo", "max")


@dataclass(frozen=True)
class RetimeOptions:
    tolerance_m: float = 1e-3
    """Largest TCP distance between the robot and the demo path at the same demo time."""
    speed: str = "demo"
    """``demo``: as fast as the demonstration where the limits allow, never faster; ``max``: as fast as
    the limits allow."""
    stop_at_skills: bool = False
    """Come to rest at every skill boundary (the previous behaviour); default: only at path breaks."""
    velocity_margin: float = 0.97
    acceleration_margin: float = 0.85
    """The speed profile is planned at these fractions of the velocity and acceleration limits: the
    moving-average time law and the spline between grid points must not push it over."""
    max_refinements: int = 8
    min_skill_s: float = 0.3
    """Label runs shorter than this are flicker (a tension hovering at the label threshold) and merge into
    the skill before them."""
    break_step_rad: float = 0.15
    """A joint change between two mapped samples beyond this is a discontinuity (a reconfiguration)."""

    def __post_init__(self) -> None:
        if not (np.isfinite(self.tolerance_m) and 1e-5 <= self.tolerance_m <= 0.1):
            raise InputError(f"tracking tolerance must lie within 0.01-100 mm, got {self.tolerance_m * 1e3:g} mm")
        if self.speed not in SPEEDS:
            raise InputError(f"speed must be one of {', '.join(SPEEDS)}, got {self.speed!r}")
        for name in ("velocity_margin", "acceleration_margin"):
            if not 0.1 <= getattr(self, name) <= 1.0:
                raise InputError(f"{name} must lie within 0.1-1")


@dataclass
class PieceReport:
    demo_start: float
    demo_end: float
    robot_start: float
    robot_end: float
    max_tcp_error_m: float
    refinements: int


@dataclass
class RetimedTrajectory:
    q: dict[str, np.ndarray]
    dq: dict[str, np.ndarray]
    ddq: dict[str, np.ndarray]
    demo_time: np.ndarray
    skills: list[SkillRecord] = field(default_factory=list)
    pieces: list[PieceReport] = field(default_factory=list)
    tcp_error_m: np.ndarray | None = None
    """(M,) TCP tracking error at every 1 kHz sample (worst arm; 0 during moves between pieces)."""
    wall_s: float = 0.0

    @property
    def robot_time(self) -> np.ndarray:
        return np.arange(len(self.demo_time)) * DT

    @property
    def max_tcp_error_m(self) -> float:
        return float(self.tcp_error_m.max()) if self.tcp_error_m is not None and len(self.tcp_error_m) else 0.0


def skill_spans(t: np.ndarray, labels: Labels | None, min_frames: int = 3,
                breaks: np.ndarray | None = None) -> list[tuple[int, int, int]]:
    """``(first frame, last frame, class id)`` per skill on the mapping clock ``t``; short runs merge backwards.

    ``breaks``: extra frames that start a new span (joint-path discontinuities).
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
    for s, e in zip(starts, ends, strict=True):
        if spans and s not in set_breaks and (e - s + 1 < min_frames or spans[-1][1] - spans[-1][0] + 1 < min_frames):
            spans[-1][1] = e
        else:
            spans.append([s, e, int(ids[s])])
    return [(s[0], s[1], s[2]) for s in spans]


def path_breaks(q_paths: dict[str, np.ndarray], max_step_rad: float = 0.15) -> np.ndarray:
    """Frames where any arm's joint path jumps (an IK reconfiguration)."""
    out = [np.flatnonzero(np.abs(np.diff(q, axis=0)).max(axis=1) > max_step_rad) + 1 for q in q_paths.values()]
    return np.unique(np.concatenate(out)) if out else np.zeros(0, dtype=int)


def _pieces(n: int, breaks: np.ndarray, stops: list[int]) -> list[tuple[int, int]]:
    cuts = sorted({0, n} | {int(b) for b in breaks} | {int(s) for s in stops})
    return [(a, b - 1) for a, b in zip(cuts[:-1], cuts[1:], strict=True) if b - 1 >= a]


def _tcp_positions(arm: RobotModel, Q: np.ndarray, dof: int) -> np.ndarray:
    """(M, arms, 3) TCP positions of stacked arm joints."""
    return np.stack([arm.fk_many(Q[:, k * dof:(k + 1) * dof])[:, :3, 3] for k in range(Q.shape[1] // dof)], axis=1)


def _tcp_error(arm: RobotModel, q: np.ndarray, demo_t: np.ndarray, t: np.ndarray, Q: np.ndarray, dof: int,
               stride: int = 5) -> np.ndarray:
    """(M,) TCP distance (worst arm) between the robot and the mapped path at the same demo time; the
    path between two mapped samples is their linear interpolation in joint space."""
    idx = np.arange(0, len(q), stride)
    path_q = np.stack([np.interp(demo_t[idx], t, Q[:, j]) for j in range(Q.shape[1])], axis=1)
    err = np.linalg.norm(_tcp_positions(arm, q[idx], dof) - _tcp_positions(arm, path_q, dof), axis=2).max(axis=1)
    return np.interp(np.arange(len(q)), idx, err)


def _limit_ratio(q: np.ndarray, limits: JointLimits, arms: int, dt: float = DT) -> np.ndarray:
    """(M,) the worst ratio of velocity (to the planning limit), acceleration and jerk (finite differences)
    to the limits at each sample."""
    v = np.diff(q, axis=0) / dt
    a = np.diff(v, axis=0) / dt
    j = np.diff(a, axis=0) / dt
    out = np.zeros(len(q))
    out[1:] = np.max(np.abs(v) / np.tile(limits.dq_max_planning, arms), axis=1)
    out[1:-1] = np.maximum(out[1:-1], np.max(np.abs(a) / np.tile(limits.ddq_max, arms), axis=1))
    out[2:-1] = np.maximum(out[2:-1], np.max(np.abs(j) / np.tile(limits.dddq_max, arms), axis=1))
    return out


def _plan_piece(s: np.ndarray, Q: np.ndarray, limits: JointLimits, options: RetimeOptions
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, int]:
    """The piece's 1 kHz trajectory on the path and its demo times; the number of local slow-downs it took."""
    arms = Q.shape[1] // limits.dof
    v = np.tile(limits.dq_max_planning, arms) * options.velocity_margin
    a = np.tile(limits.ddq_max, arms) * options.acceleration_margin
    spline = path_spline(s, Q)
    cap = np.ones(len(s)) if options.speed == "demo" else np.full(len(s), 1e3)
    for refinement in range(options.max_refinements + 1):
        profile = topp_ra(s, Q, v, a, cap)
        s_t, sd_t, sdd_t = smooth_time_law(*sample_profile(profile))
        q_ref, dq_ref, ddq_ref = reference(spline, s_t, sd_t, sdd_t)
        over = _limit_ratio(q_ref, limits, arms) > 1.0
        if not over.any():
            return q_ref, dq_ref, ddq_ref, s_t, refinement
        if refinement == options.max_refinements:
            raise InputError(f"the mapped path cannot be timed within the robot's limits near demo time "
                             f"{s_t[np.flatnonzero(over)[0]]:.2f} s (even {refinement} local slow-downs did not help)")
        # Slow down around every stretch that still breaks a limit (jerk of the path's own curvature).
        slow = np.zeros(len(s), dtype=bool)
        for t_bad in np.unique(np.round(s_t[over], 2)):
            slow |= np.abs(s - t_bad) <= 0.1
        sd_at_samples = np.interp(s, profile.s, profile.sd)
        cap = np.where(slow, np.minimum(cap, 0.8 * np.maximum(sd_at_samples, 1e-3)), cap)
    raise AssertionError("unreachable")


def retime(t: np.ndarray, q_paths: dict[str, np.ndarray], labels: Labels | None, *,
           options: RetimeOptions = RetimeOptions(), q_start: dict[str, np.ndarray] | None = None,
           robot: str = DEFAULT_ROBOT, tolerance_m: float | None = None) -> RetimedTrajectory:
    """Retime both arms' joint paths (on demo clock ``t``; see module docstring)."""
    wall0 = time.perf_counter()
    if tolerance_m is not None:
        options = RetimeOptions(**{**options.__dict__, "tolerance_m": tolerance_m})
    arm = load_robot(robot)
    limits = arm.limits
    dof = limits.dof
    arms = list(q_paths)
    t = np.asarray(t, dtype=float)
    Q = np.concatenate([np.asarray(q_paths[a], dtype=float) for a in arms], axis=1)
    if len(t) < 2:
        raise InputError("a mapped path needs at least 2 samples")
    breaks = path_breaks(q_paths, options.break_step_rad)
    rate = (len(t) - 1) / (t[-1] - t[0])
    spans = skill_spans(t, labels, min_frames=max(3, int(np.ceil(options.min_skill_s * rate))), breaks=breaks)
    stops = [first for first, _, _ in spans] if options.stop_at_skills else []
    q_start = q_start or {a: arm.q_home for a in arms}
    current = np.concatenate([np.asarray(q_start[a], dtype=float) for a in arms])
    parts_q, parts_dq, parts_ddq, parts_demo, parts_err = [], [], [], [], []
    pieces: list[PieceReport] = []
    robot_clock = 0
    for first, last in _pieces(len(t), breaks, stops):
        move = state_to_state(limits, current, Q[first])
        # The move's last sample is the piece's first: the piece's timing starts there.
        parts_q.append(move[0][:-1])
        parts_dq.append(move[1][:-1])
        parts_ddq.append(move[2][:-1])
        parts_demo.append(np.full(len(move[0]) - 1, t[first]))
        parts_err.append(np.zeros(len(move[0]) - 1))
        robot_clock += len(move[0]) - 1
        if last - first < 1:  # a single sample: nothing to time, the move ends there
            parts_q.append(move[0][-1:])
            parts_dq.append(move[1][-1:])
            parts_ddq.append(move[2][-1:])
            parts_demo.append(np.full(1, t[first]))
            parts_err.append(np.zeros(1))
            robot_clock += 1
            current = Q[first]
            continue
        q_ref, dq_ref, ddq_ref, demo_t, refinements = _plan_piece(t[first:last + 1], Q[first:last + 1], limits,
                                                                  options)
        err = _tcp_error(arm, q_ref, demo_t, t[first:last + 1], Q[first:last + 1], dof)
        parts_q.append(q_ref)
        parts_dq.append(dq_ref)
        parts_ddq.append(ddq_ref)
        parts_demo.append(demo_t)
        parts_err.append(err)
        pieces.append(PieceReport(float(t[first]), float(t[last]), robot_clock * DT,
                                  (robot_clock + len(q_ref) - 1) * DT, float(err.max()), refinements))
        robot_clock += len(q_ref)
        current = q_ref[-1]
    q_all = np.vstack(parts_q)
    dq_all, ddq_all = np.vstack(parts_dq), np.vstack(parts_ddq)
    demo_time = np.maximum.accumulate(np.concatenate(parts_demo))
    err_all = np.concatenate(parts_err)
    traj = RetimedTrajectory({a: q_all[:, k * dof:(k + 1) * dof] for k, a in enumerate(arms)},
                             {a: dq_all[:, k * dof:(k + 1) * dof] for k, a in enumerate(arms)},
                             {a: ddq_all[:, k * dof:(k + 1) * dof] for k, a in enumerate(arms)},
                             demo_time, [], pieces, err_all)
    traj.skills = _skill_records(t, spans, traj, set(breaks) | set(stops), arms, arm)
    traj.wall_s = time.perf_counter() - wall0
    return traj


def _skill_records(t: np.ndarray, spans: list[tuple[int, int, int]], traj: RetimedTrajectory, stops: set[int],
                   arms: list[str], arm: RobotModel) -> list[SkillRecord]:
    """Each skill's demo span and robot span (contiguous on the robot clock) and its tracking error."""
    demo_time = traj.demo_time
    n = len(demo_time)
    starts = [0] + [int(np.searchsorted(demo_time, t[first] - 1e-9, side="left")) for first, _, _ in spans[1:]]
    ends = starts[1:] + [n]
    out = []
    for (first, last, class_id), a, b in zip(spans, starts, ends, strict=True):
        b = max(b, a + 1)
        demo_span = max(t[last] - t[first], 0.0)
        robot_span = max((b - a) * DT, DT)
        err = float(traj.tcp_error_m[a:b].max()) if b > a and traj.tcp_error_m is not None else 0.0
        out.append(SkillRecord(class_id=class_id, demo_start=float(t[first]), demo_end=float(t[last]),
                               robot_start=a * DT, robot_end=b * DT, alpha=demo_span / robot_span,
                               max_tcp_error_mm={h: err * 1e3 for h in arms},
                               stops_at_end=(last + 1) in stops or last == len(t) - 1))
    return out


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

    def worst(x: np.ndarray, bound: np.ndarray) -> float:
        return float(np.max(np.abs(x) / bound)) if len(x) else 0.0

    return LimitCheck(float(pos), worst(v, lim.dq_max), worst(a, lim.ddq_max), worst(j, lim.dddq_max))


def _read_mapped(source: EpisodeSource
                 ) -> tuple[EpisodeMetadata, Mapped, np.ndarray, dict[str, np.ndarray], Labels | None]:
    path = source_name(source)
    with open_source(source) as ep:
        meta = ep.metadata
        record = require_stage(meta.stage, Mapped, file=path)
        arm = load_robot(record.robot)
        q_paths, t = {}, None
        for a in ARMS:
            key = f"{a}/joint_position"
            if not ep.has_stream(key):
                raise InputError("mapped episode lacks a joint path", file=path, stream=key)
            t_a, q = load_stream(ep, key)
            if t is None:
                t = t_a
            elif not np.array_equal(t_a, t):
                raise InputError("the arms' joint paths are on different clocks", file=path, stream=key)
            q = arm.check_dof(q, file=path, stream=key)
            _check_path(q, t, arm.limits, path, key)
            q_paths[a] = q
        labels = ep.labels
    assert t is not None  # every arm has a path (checked above)
    return meta, record, t, q_paths, labels


def _check_path(q: np.ndarray, t: np.ndarray, limits: JointLimits, path: str, key: str) -> None:
    if len(t) < 2:
        raise InputError(f"a joint path of {len(t)} sample(s) cannot be retimed (need at least 2)", file=path,
                         stream=key)
    bad = np.flatnonzero(~np.isfinite(q).all(axis=1) | ~np.isfinite(t))
    if bad.size:
        raise InputError("joint position is NaN or inf", file=path, stream=key, index=int(bad[0]))
    if np.any(np.diff(t) <= 0):
        i = int(np.flatnonzero(np.diff(t) <= 0)[0]) + 1
        raise InputError("timestamps are not strictly increasing", file=path, stream=key, index=i)
    outside = (q < limits.q_min - 1e-6) | (q > limits.q_max + 1e-6)
    if outside.any():
        i, j = (int(v[0]) for v in np.nonzero(outside))
        raise InputError(f"joint {j + 1} at {q[i, j]:+.4f} rad lies outside its limits "
                         f"[{limits.q_min[j]:+.4f}, {limits.q_max[j]:+.4f}]", file=path, stream=key, index=i)


def retime_mapped(source: EpisodeSource, *, options: RetimeOptions = RetimeOptions(),
                  tolerance_m: float | None = None) -> tuple[RetimedTrajectory, Episode]:
    """Retime a mapped episode (path or :class:`Episode`); returns the trajectory and the robot-side episode."""
    if tolerance_m is not None:
        options = RetimeOptions(**{**options.__dict__, "tolerance_m": tolerance_m})
    path = source_name(source)
    meta, record, t, q_paths, labels = _read_mapped(source)
    traj = retime(t, q_paths, labels, options=options, robot=record.robot)
    tau = traj.robot_time
    stage = Retimed(**(record.model_dump() | dict(stage="retimed", mapped=path, skills=traj.skills,
                                                  speed=options.speed, stop_at_skills=options.stop_at_skills)))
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


def robot_time_at(demo_time: np.ndarray, t_demo: float | np.ndarray, dt: float = DT) -> np.ndarray:
    """Robot time (s) of the first 1 kHz sample whose demo time reaches ``t_demo`` (the time map's inverse)."""
    idx = np.searchsorted(np.asarray(demo_time), np.asarray(t_demo, dtype=float), side="left")
    return np.clip(idx, 0, len(demo_time) - 1) * dt


def write_retimed(out: str | os.PathLike, episode: Episode) -> Path:
    return write_episode(out, episode)
