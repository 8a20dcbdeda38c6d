"""Replay a retimed demonstration on two simulated robots and record the robot-side episode.

The replay is the demo's own task world (:class:`tacumi_transfer.sim.world.TaskWorld`: the
scene from the retimed episode's stage record, or ``--scene``; the same grasp and clip
rules as the demo) driven by a :class:`tacumi_transfer.sim.franka.FrankaPair` that follows
the retimed 1 kHz joint trajectory (sampled at each physics step, with its velocity as
feed-forward), and sampled by the same sensor recorder. Jaws act at the labelled events:
the left jaw closes at the start of each grasping skill and opens at the first skill after
it (the skill table of the retimed episode); the right jaw closes at each ``lock`` trigger
and opens at each ``release`` (trigger intervals carried to robot time through the time map).

The robot episode (platform ``sim``, stage record :class:`~tacumi_transfer.episode.stages.Replayed`)
holds per arm the joint states and torques, the raw wrist F/T in {R} (sensor sign: the
tool on the flange), ``flange_pose`` and ``tcp_pose`` (``T_base_*``, Pinocchio forward
kinematics of the measured joints), the time map ``demo_time``, the left fingertip's
tactile images, optionally the third-person camera, the labels on robot time, every
task event (grasp caught or missed, release, clip capture) with its robot time, and every
interval where the two arms touch (``arm_contacts``: peak normal force, the links), which
the handheld demo, having no arm volume, cannot show.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from ..conventions import DEFAULT_PHYSICS_RATE_HZ, DEFAULT_SOLVER_ITERATIONS, EVENT_CLASSES, TRIGGER_EVENTS
from ..conventions import HANDS as ARMS
from ..episode.checks import load_stream
from ..episode.io import EpisodeSource, open_source, source_name, write_episode
from ..episode.model import Episode, EpisodeMetadata, Labels, Stream
from ..episode.stages import (
    ContactRecord,
    EventRecord,
    GraspRecord,
    ReflexRecord,
    Replayed,
    Retimed,
    SkillRecord,
    base_poses,
    require_stage,
)
from ..errors import InputError
from ..robots import JointLimits, load_robot
from ..sim.board import BoardLayout, layout_from_dict
from ..sim.engines import check_engine, franka_pair
from ..sim.recorder import RecorderConfig, SensorRecorder
from ..sim.sensors import CameraModel, TactileModel
from ..sim.world import TaskEvent, TaskRules, TaskWorld
from .reflex import ReflexMonitor, ReflexThresholds

GRASPING = frozenset(EVENT_CLASSES.index(n) for n in ("grasped", "under_linear_force", "under_torque"))
LOCK, RELEASE = TRIGGER_EVENTS.index("lock"), TRIGGER_EVENTS.index("release")


@dataclass(frozen=True)
class ReplayConfig:
    physics_rate_hz: float = DEFAULT_PHYSICS_RATE_HZ
    """Physics (= control) rate. 240 Hz is the rate the handheld demos were simulated at; 1000 Hz
    runs the 1 kHz retimed trajectory sample by sample at about a quarter of the speed."""
    solver_iterations: int = DEFAULT_SOLVER_ITERATIONS
    rules: TaskRules = field(default_factory=TaskRules)
    tactile: TactileModel = field(default_factory=TactileModel)
    camera: CameraModel | None = None
    """Third-person camera (PyBullet's software renderer); None records none (rendering the
    arms' meshes costs more than the physics)."""
    seed: int = 0
    nudge_m: float = 0.0
    """Shift of both arms' bases along world x (m). A replay nudged by a few micrometres is the
    repeatability probe: it differs from the unnudged one only by how sensitive the simulated
    cable is to its path (see :func:`tacumi_transfer.compare.api.repeatability_floor`)."""
    drop_grasps: tuple[tuple[str, int], ...] = ()
    """Fault injection (tests): ``(arm, k)`` skips that arm's k-th jaw closing (0-based)."""
    base_offsets_m: tuple[tuple[float, float, float], tuple[float, float, float]] | None = None
    """Per arm (left, right) a shift of the base (m, world axes): an ensemble member's placement
    (:mod:`.ensemble`), micrometres, as a real cell's bases differ from their calibration."""
    command_jitter_s: float = 0.0
    """Each physics step reads the 1 kHz command this much earlier, drawn uniformly in [0, jitter) per
    step (the robot's control cycle does not start on the command's clock): at most one 1-ms cycle."""
    reflex: ReflexThresholds | None = field(default_factory=ReflexThresholds)
    """Franka's collision reflex (:mod:`.reflex`): the replay stops where a real arm would. None: off."""
    engine: str = "pybullet"
    """The physics engine (:mod:`tacumi_transfer.sim.engines`): ``pybullet`` or ``mujoco`` (extra ``[mujoco]``)."""

    def __post_init__(self) -> None:
        check_engine(self.engine)
        if not (np.isfinite(self.physics_rate_hz) and 30.0 <= self.physics_rate_hz <= 10000.0):
            raise InputError(f"physics rate must lie within 30-10000 Hz, got {self.physics_rate_hz:g}")
        if not 1 <= self.solver_iterations <= 1000:
            raise InputError(f"solver iterations must lie within 1-1000, got {self.solver_iterations}")
        if not (np.isfinite(self.nudge_m) and abs(self.nudge_m) <= 0.01):
            raise InputError(f"nudge must be a finite shift within 10 mm, got {self.nudge_m * 1e6:g} um")
        if not (np.isfinite(self.command_jitter_s) and 0.0 <= self.command_jitter_s <= 1e-3):
            raise InputError(f"command jitter must lie within 0-1 ms, got {self.command_jitter_s * 1e3:g} ms")
        if self.base_offsets_m is not None and not (np.all(np.isfinite(self.base_offsets_m))
                                                    and np.max(np.abs(self.base_offsets_m)) <= 0.01):
            raise InputError("base offsets must be finite shifts within 10 mm")
        for arm, k in self.drop_grasps:
            if arm not in ARMS or k < 0:
                raise InputError(f"drop-grasp wants ARM:K with ARM left or right and K >= 0, got {arm}:{k}")


@dataclass(frozen=True)
class GripperEvent:
    time: float
    """Robot time (s)."""
    arm: str
    close: bool


@dataclass
class ReplayResult:
    events: list[GripperEvent]
    caught: list[tuple[float, str, bool]]
    """Per closing: (robot time, arm, whether the jaw caught the cable)."""
    clips: list[int]
    """Clips holding the cable at the end."""
    wall_s: float
    robot_s: float
    task_events: list[EventRecord] = field(default_factory=list)
    arm_contacts: list[ContactRecord] = field(default_factory=list)
    reflexes: list[ReflexRecord] = field(default_factory=list)

    @property
    def real_time_factor(self) -> float:
        return self.robot_s / max(self.wall_s, 1e-9)

    def summary(self) -> dict:
        return {"robot_s": self.robot_s, "wall_s": self.wall_s, "real_time_factor": self.real_time_factor,
                "clips_captured": self.clips,
                "grasps": [{"time_s": t, "arm": a, "caught": c} for t, a, c in self.caught],
                "events": [e.model_dump() for e in self.task_events],
                "arm_contacts": [c.model_dump() for c in self.arm_contacts],
                "reflexes": [r.model_dump() for r in self.reflexes]}


def gripper_events(skills: list[SkillRecord], triggers: dict) -> list[GripperEvent]:
    """Jaw events on robot time from the retimed skill table and the right hand's trigger intervals."""
    events, holding = [], False
    for skill in skills:
        grasping = skill.class_id in GRASPING
        if grasping != holding:
            events.append(GripperEvent(float(skill.robot_start), "left", grasping))
            holding = grasping
    for iv in triggers.get("right", []):
        if iv.trigger_id in (LOCK, RELEASE):
            events.append(GripperEvent(float(iv.start), "right", iv.trigger_id == LOCK))
    return sorted(events, key=lambda e: e.time)


class ContactLog:
    """The arms' contact per physics step, kept as intervals (gaps up to ``merge_s`` joined)."""

    def __init__(self, merge_s: float = 0.05) -> None:
        self.merge_s = merge_s
        self.intervals: list[ContactRecord] = []

    def add(self, t: float, force_n: float, links: list[str]) -> None:
        if not links:
            return
        last = self.intervals[-1] if self.intervals else None
        if last is not None and t - last.end <= self.merge_s:
            self.intervals[-1] = ContactRecord(start=last.start, end=t, max_force_n=max(last.max_force_n, force_n),
                                               links=sorted(set(last.links) | set(links)))
        else:
            self.intervals.append(ContactRecord(start=t, end=t, max_force_n=force_n, links=links))


def scene_layout(record: Retimed, path: str, scene: BoardLayout | None) -> BoardLayout:
    if scene is not None:
        return scene
    if record.scene is None:
        raise InputError("the episode carries no scene description (stage record scene); pass --scene FILE",
                         file=path)
    try:
        return layout_from_dict(record.scene)
    except (TypeError, KeyError, ValueError) as exc:
        raise InputError(f"bad scene description: {exc}", file=path, stream="metadata/stage/scene") from None


def trajectory_digest(robot: str, traj: dict[str, tuple[np.ndarray, np.ndarray]]) -> str:
    """SHA-256 over the robot's name and each arm's joint positions and velocities ``(N, dof)`` as replayed."""
    import hashlib

    h = hashlib.sha256(robot.encode())
    for arm in ARMS:
        h.update(arm.encode())
        for a in traj[arm]:
            h.update(np.ascontiguousarray(a, dtype="<f8").tobytes())
    return h.hexdigest()


def retimed_digest(source: EpisodeSource) -> str:
    """:func:`trajectory_digest` of a retimed episode, read and checked as :func:`replay_retimed` reads it."""
    _, record, traj, _, _ = _load_retimed(source)
    return trajectory_digest(record.robot, traj)


def _load_retimed(source: EpisodeSource) -> tuple[EpisodeMetadata, Retimed, dict[str, tuple[np.ndarray, np.ndarray]],
                                                  np.ndarray, Labels | None]:
    path = source_name(source)
    with open_source(source) as ep:
        meta = ep.metadata
        record = require_stage(meta.stage, Retimed, file=path)
        traj = {}
        for arm in ARMS:
            for key in (f"{arm}/joint_position", f"{arm}/joint_velocity"):
                if not ep.has_stream(key):
                    raise InputError("retimed episode lacks a joint path", file=path, stream=key)
            t_q, q = load_stream(ep, f"{arm}/joint_position")
            t_dq, dq = load_stream(ep, f"{arm}/joint_velocity")
            model = load_robot(record.robot)
            q = model.check_dof(q, file=path, stream=f"{arm}/joint_position")
            dq = model.check_dof(dq, file=path, stream=f"{arm}/joint_velocity")
            _check_retimed_path(q, t_q, model.limits, path, f"{arm}/joint_position")
            if len(t_dq) != len(t_q):
                raise InputError("joint velocities are not on the joint positions' clock", file=path,
                                 stream=f"{arm}/joint_velocity")
            traj[arm] = (q, dq)
        if not ep.has_stream("right/demo_time"):
            raise InputError("retimed episode lacks its time map", file=path, stream="right/demo_time")
        t_map, demo_time = load_stream(ep, "right/demo_time")
        if len(demo_time) != len(traj["right"][0]) or np.any(np.diff(demo_time) < -1e-9):
            raise InputError("the time map is not monotonic or not on the trajectory's clock", file=path,
                             stream="right/demo_time")
        labels = ep.labels
    return meta, record, traj, demo_time, labels


def _check_retimed_path(q: np.ndarray, t: np.ndarray, limits: JointLimits, path: str, key: str) -> None:
    """A retimed trajectory the robot may follow: 1 kHz, inside the joint limits."""
    if len(t) < 2:
        raise InputError("a retimed trajectory needs at least 2 samples", file=path, stream=key)
    dt = np.diff(t)
    if abs(float(np.median(dt)) - 1e-3) > 1e-6:
        raise InputError(f"a retimed trajectory is sampled at 1 kHz, this one every {np.median(dt) * 1e3:.3f} ms",
                         file=path, stream=key)
    limits.check_positions(q, file=path, stream=key)


def replay_retimed(source: EpisodeSource, config: ReplayConfig = ReplayConfig(), *,
                   scene: BoardLayout | None = None, progress: bool = False,
                   max_robot_s: float | None = None) -> tuple[ReplayResult, Episode]:
    """Replay a retimed episode (path or :class:`Episode`; see module docstring); ``max_robot_s`` stops early."""
    path = source_name(source)
    meta, record, traj, demo_time, labels = _load_retimed(source)
    layout = scene_layout(record, path, scene)
    T_world_base = base_poses(record)
    for i, a in enumerate(ARMS):
        T_world_base[a][0, 3] += config.nudge_m
        if config.base_offsets_m is not None:
            T_world_base[a][:3, 3] += np.asarray(config.base_offsets_m[i], float)
    n_traj = len(demo_time)
    events = gripper_events(record.skills, labels.triggers if labels else {})
    rng = np.random.default_rng(config.seed)
    q0 = {a: traj[a][0][0] for a in ARMS}
    robot_s = (n_traj - 1) * 1e-3 if max_robot_s is None else min((n_traj - 1) * 1e-3, max_robot_s)
    n_steps = int(np.floor(robot_s * config.physics_rate_hz))
    closings = {a: 0 for a in ARMS}
    caught = []
    dropped = set(config.drop_grasps)
    wall0 = time.perf_counter()
    body = franka_pair(config.engine, T_world_base, q0, record.robot)
    with TaskWorld(layout, body, rules=config.rules, physics_rate_hz=config.physics_rate_hz,
                   solver_iterations=config.solver_iterations, engine=config.engine) as world:
        recorder = SensorRecorder(world, RecorderConfig(tactile=config.tactile, camera=config.camera,
                                                        camera_phase_s=0.0), rng)
        contacts = ContactLog()
        reflex = None if config.reflex is None else ReflexMonitor(
            config.reflex, world.dt, {a: T_world_base[a][:3, :3].T for a in ARMS})
        reflexes: list[ReflexRecord] = []
        jitter = np.random.default_rng([config.seed, 1]) if config.command_jitter_s > 0 else None
        pending = list(events)
        for i in tqdm(range(n_steps), desc="replay", unit="step", disable=not progress, mininterval=1.0):
            t_next = (i + 1) * world.dt
            while pending and pending[0].time <= world.t + 1e-12:
                event = pending.pop(0)
                if event.close:
                    k = closings[event.arm]
                    closings[event.arm] += 1
                    if (event.arm, k) in dropped:
                        continue  # fault injection: this jaw stays open
                    caught.append((world.t, event.arm, world.close_jaw(event.arm)))
                else:
                    world.open_jaw(event.arm)
            if jitter is None:
                k = min(int(round(t_next * 1000.0)), n_traj - 1)
                world.step({a: (traj[a][0][k], traj[a][1][k]) for a in ARMS})
            else:  # the command as read u seconds early, between its 1-ms samples
                x = min(max((t_next - jitter.uniform(0.0, config.command_jitter_s)) * 1000.0, 0.0), n_traj - 1.0)
                k0 = int(np.floor(x))
                k1, w = min(k0 + 1, n_traj - 1), x - k0
                world.step({a: ((1 - w) * traj[a][0][k0] + w * traj[a][0][k1],
                                (1 - w) * traj[a][1][k0] + w * traj[a][1][k1]) for a in ARMS})
            contacts.add(world.t, *body.arm_contact())  # type: ignore[attr-defined]  # both engines' pairs
            recorder.record()
            if reflex is not None:
                # the grasp wrench the recorder just logged for this step (not queried from the solver twice)
                reflexes = [r for a in ARMS if (r := reflex.check(world.t, a, recorder.physics.wrench[a][-1]))]
                if reflexes:
                    break  # a real arm stops here (cartesian reflex)
        clips = sorted(world.clipped)
        world_events = list(world.events)
        task_events = [EventRecord(kind=e.kind, hand=e.hand, time=e.time, ok=e.ok, clip=e.clip,
                                   distance_m=e.distance_m, point_tcp_m=e.point_tcp_m) for e in world_events]
    wall = time.perf_counter() - wall0
    robot_log = recorder.robot
    assert robot_log is not None  # a robot embodiment: the recorder logs its joints and wrist
    steps_run = len(robot_log.time)
    result = ReplayResult(events, caught, clips, wall, steps_run / config.physics_rate_hz, task_events,
                          contacts.intervals, reflexes)
    stage = Replayed(**(record.model_dump() | dict(
        stage="replayed", retimed=path, T_world_base={a: T.tolist() for a, T in T_world_base.items()},
        physics_rate_hz=config.physics_rate_hz, solver_iterations=config.solver_iterations, engine=config.engine,
        nudge_m=config.nudge_m,
        clips_captured=clips, grasps=[GraspRecord(time=c[0], arm=c[1], caught=c[2]) for c in caught],
        events=task_events, arm_contacts=contacts.intervals, real_time_factor=result.real_time_factor,
        faults=[f"drop-grasp:{a}:{k}" for a, k in config.drop_grasps], reflexes=reflexes,
        perturbation=perturbation_record(config), trajectory_sha256=trajectory_digest(record.robot, traj))))
    episode = Episode(EpisodeMetadata(
        platform="sim", task=meta.task, operator=meta.operator, calibration_ref=meta.calibration_ref,
        episode_id=meta.episode_id.replace("_retimed", "") + "_replayed", extra=dict(meta.extra), stage=stage))
    rate = config.physics_rate_hz
    t = np.asarray(robot_log.time)
    for a in ARMS:
        for stream in robot_log.robot_streams(a, rate, record.robot):
            episode.add(stream)
        idx = np.minimum(np.round(t * 1000.0).astype(int), n_traj - 1)
        episode.add(Stream(a, "demo_time", t, demo_time[idx], rate))
    episode.add(recorder.tactile_stream())
    camera = recorder.camera_stream()
    if camera is not None:
        episode.add(camera)
    if labels is not None:
        keep = labels.frame_timestamps <= t[-1]
        ts, ids = labels.frame_timestamps[keep], np.asarray(labels.frame_class_ids)[keep]
        episode.labels = Labels(ts, ids, Labels.segments_from_frames(ts, ids), labels.triggers)
    episode.ground_truth = physics_truth(recorder, world_events)
    return result, episode


CELL_SETTINGS = ("engine", "physics_rate_hz", "solver_iterations")
"""What a robot ensemble member must share with the replay it perturbs: its differences are then the cell's,
not the simulator's."""


def cell_mismatch(one: object, other: object) -> tuple[str, object, object] | None:
    """The first of :data:`CELL_SETTINGS` on which ``one`` and ``other`` (replay configs or stage records)
    differ, as ``(setting, one's, other's)``; settings either lacks are skipped. None where they agree."""
    for key in CELL_SETTINGS:
        if hasattr(one, key) and hasattr(other, key) and getattr(one, key) != getattr(other, key):
            return key, getattr(one, key), getattr(other, key)
    return None


def perturbation_record(config: ReplayConfig) -> dict:
    """An ensemble member's perturbation as the stage record keeps it (empty for a plain replay)."""
    if config.base_offsets_m is None and not config.command_jitter_s:
        return {}
    offsets = [] if config.base_offsets_m is None else [float(v) for arm in config.base_offsets_m for v in arm]
    return {"base_offsets_m": offsets, "command_jitter_s": float(config.command_jitter_s), "seed": float(config.seed)}


def physics_truth(recorder: SensorRecorder, events: list[TaskEvent]) -> dict:
    """The simulator's own state (for tests and diagnosis; no stage reads it): per physics step each
    hand's TCP pose, grasp wrench on the cable (world axes, about the TCP) and grasp state."""
    from ..sim.handheld import events_truth
    from ..transforms import xyzquat_from_matrix

    log = recorder.physics
    physics = {"time": np.asarray(log.time)}
    for h in log.hands:
        physics[f"tcp_{h}"] = xyzquat_from_matrix(np.asarray(log.tcp[h]))
        physics[f"{h}_wrench_world"] = np.asarray(log.wrench[h])
        physics[f"{h}_grasped"] = np.asarray(log.grasped[h])
    return {"physics": physics, "events": events_truth(events)}


def write_replayed(out: str | os.PathLike, episode: Episode) -> Path:
    return write_episode(out, episode)
