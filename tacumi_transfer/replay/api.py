"""Replay a retimed demonstration on two simulated Pandas and record the robot-side episode.

The arms follow the retimed 1 kHz joint trajectory (sampled at each physics
step, with its velocity as feed-forward) in the cable world the demo was
recorded in (its scene description travels in the episode metadata,
``extra["scene"]``, or comes from ``--scene``). Grippers act at the labelled
events: the left jaw closes at the start of each grasping skill and opens at
the first skill after it (the skill table of the retimed episode); the right
jaw closes at each ``lock`` trigger and opens at each ``release`` (trigger
intervals carried to robot time through the time map).

The robot episode (platform ``sim``, stage ``replayed``) holds per arm the
joint states and torques, the raw wrist F/T in {R} (sensor sign: the tool on
the flange), ``flange_pose`` and ``tcp_pose`` (``T_base_*``, Pinocchio forward
kinematics of the measured joints), the time map ``demo_time``, the left
fingertip's tactile images, optionally the third-person camera, and the labels
on robot time.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from ..conventions import EVENT_CLASSES, TRIGGER_EVENTS
from ..episode.io import EpisodeFile, write_episode
from ..episode.model import Episode, EpisodeMetadata, Labels, Stream
from ..errors import InputError
from ..robots import default_gripper
from ..sim.board import BoardLayout, layout_from_dict
from ..sim.sensors import CameraModel, TactileModel, tactile_from_grasp
from .cell import ARMS, CellConfig, RobotCell

GRASPING = frozenset(EVENT_CLASSES.index(n) for n in ("grasped", "under_linear_force", "under_torque"))
LOCK, RELEASE = TRIGGER_EVENTS.index("lock"), TRIGGER_EVENTS.index("release")
TACTILE_RATE_HZ = 1000.0 / 60.0


@dataclass(frozen=True)
class ReplayConfig:
    cell: CellConfig = field(default_factory=CellConfig)
    tactile: TactileModel = field(default_factory=TactileModel)
    camera: CameraModel | None = None
    """Third-person camera (PyBullet's software renderer); None records none (rendering the
    arms' meshes costs more than the physics)."""
    seed: int = 0
    nudge_m: float = 0.0
    """Shift of both arms' bases along world x (m). A replay nudged by a few micrometres is the
    repeatability probe: it differs from the unnudged one only by how sensitive the simulated
    cable is to its path (see :func:`tacumi_transfer.compare.api.repeatability_floor`)."""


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

    @property
    def real_time_factor(self) -> float:
        return self.robot_s / max(self.wall_s, 1e-9)


def gripper_events(skills: list[dict], triggers: dict) -> list[GripperEvent]:
    """Jaw events on robot time from the retimed skill table and the right hand's trigger intervals."""
    events, holding = [], False
    for skill in skills:
        grasping = int(skill["class_id"]) in GRASPING
        if grasping != holding:
            events.append(GripperEvent(float(skill["robot_start"]), "left", grasping))
            holding = grasping
    for iv in triggers.get("right", []):
        if iv.trigger_id in (LOCK, RELEASE):
            events.append(GripperEvent(float(iv.start), "right", iv.trigger_id == LOCK))
    return sorted(events, key=lambda e: e.time)


def scene_layout(meta_extra: dict, path: str, scene: BoardLayout | None) -> BoardLayout:
    if scene is not None:
        return scene
    doc = meta_extra.get("scene")
    if doc is None:
        raise InputError("the episode carries no scene description (metadata extra.scene); pass --scene FILE",
                         file=path)
    try:
        return layout_from_dict(doc)
    except (TypeError, KeyError, ValueError) as exc:
        raise InputError(f"bad scene description: {exc}", file=path, stream="metadata/extra/scene") from None


def replay_retimed(path: str | os.PathLike, config: ReplayConfig = ReplayConfig(), *,
                   scene: BoardLayout | None = None, progress: bool = False,
                   max_robot_s: float | None = None) -> tuple[ReplayResult, Episode]:
    """Replay the retimed episode at ``path`` (see module docstring); ``max_robot_s`` stops early."""
    import time

    path = str(path)
    with EpisodeFile(path) as ep:
        meta = ep.metadata
        if meta.extra.get("stage") != "retimed":
            raise InputError("not a retimed episode (run `tacumi-transfer retime` first)", file=path)
        traj = {}
        for arm in ARMS:
            key = f"{arm}/joint_position"
            if not ep.has_stream(key):
                raise InputError("retimed episode lacks a joint path", file=path, stream=key)
            traj[arm] = (np.asarray(ep.stream(key).data[()]), np.asarray(ep.stream(f"{arm}/joint_velocity").data[()]))
        demo_time = np.asarray(ep.stream("right/demo_time").data[()])
        labels = ep.labels
        layout = scene_layout(meta.extra, path, scene)
        T_world_base = {a: np.asarray(meta.extra["T_world_base"][a], dtype=float).copy() for a in ARMS}
    for a in ARMS:
        T_world_base[a][0, 3] += config.nudge_m
    n_traj = len(demo_time)
    events = gripper_events(meta.extra.get("skills", []), labels.triggers if labels else {})
    cfg = config.cell
    rng = np.random.default_rng(config.seed)
    q0 = {a: traj[a][0][0] for a in ARMS}
    T_tcp_tactile = default_gripper().T("tcp", "tactile")
    tactile_t, tactile_frames, camera_t, camera_frames, caught = [], [], [], [], []
    next_tactile, next_camera = 0.0, 0.0
    if config.camera is not None:
        view, proj = config.camera.matrices()
    robot_s = (n_traj - 1) * 1e-3 if max_robot_s is None else min((n_traj - 1) * 1e-3, max_robot_s)
    n_steps = int(np.floor(robot_s * cfg.physics_rate_hz))
    wall0 = time.perf_counter()
    with RobotCell(layout, T_world_base, q0, cfg) as cell:
        pending = list(events)
        for i in tqdm(range(n_steps), desc="replay", unit="step", disable=not progress, mininterval=1.0):
            t_next = (i + 1) * cell.dt
            while pending and pending[0].time <= cell.t + 1e-12:
                event = pending.pop(0)
                if event.close:
                    caught.append((cell.t, event.arm, cell.close_gripper(event.arm)))
                else:
                    cell.open_gripper(event.arm)
            k = min(int(round(t_next * 1000.0)), n_traj - 1)
            cell.step({a: (traj[a][0][k], traj[a][1][k]) for a in ARMS})
            if cell.t >= next_tactile:
                T_tcp = cell.T_world_tcp("left")
                grasp = cell.world.grasps.get("left")
                direction = None if grasp is None else cell.world.link_direction(grasp.link)
                tactile_frames.append(tactile_from_grasp(config.tactile, (T_tcp @ T_tcp_tactile)[:3, :3], direction,
                                                         cell.grasp_wrench_world("left"), rng))
                tactile_t.append(cell.t)
                next_tactile += 1.0 / TACTILE_RATE_HZ
            if config.camera is not None and cell.t >= next_camera:
                camera_frames.append(cell.world.render(config.camera.width, config.camera.height, view, proj))
                camera_t.append(cell.t)
                next_camera += 1.0 / config.camera.rate_hz
        log, clips = cell.log, sorted(cell.clipped)
    wall = time.perf_counter() - wall0
    result = ReplayResult(events, caught, clips, wall, n_steps * (1.0 / cfg.physics_rate_hz))
    t = np.asarray(log.time)
    episode = Episode(EpisodeMetadata(
        platform="sim", task=meta.task, operator=meta.operator, calibration_ref=meta.calibration_ref,
        episode_id=meta.episode_id.replace("_retimed", "") + "_replayed",
        extra={**meta.extra, "stage": "replayed", "retimed": path, "physics_rate_hz": cfg.physics_rate_hz,
               "solver_iterations": cfg.solver_iterations, "clips_captured": clips, "nudge_m": config.nudge_m,
               "T_world_base": {a: T.tolist() for a, T in T_world_base.items()},
               "grasps": [{"time": c[0], "arm": c[1], "caught": c[2]} for c in caught],
               "real_time_factor": result.real_time_factor}))
    for a in ARMS:
        for stream in log.robot_streams(a, cfg.physics_rate_hz):
            episode.add(stream)
        idx = np.minimum(np.round(t * 1000.0).astype(int), n_traj - 1)
        episode.add(Stream(a, "demo_time", t, demo_time[idx], cfg.physics_rate_hz))
    episode.add(Stream("left", "tactile_image", np.asarray(tactile_t), np.stack(tactile_frames), TACTILE_RATE_HZ))
    if camera_frames:
        episode.add(Stream("scene", "camera_rgb", np.asarray(camera_t), np.stack(camera_frames),
                           config.camera.rate_hz))
    if labels is not None:
        keep = labels.frame_timestamps <= t[-1]
        ts, ids = labels.frame_timestamps[keep], np.asarray(labels.frame_class_ids)[keep]
        episode.labels = Labels(ts, ids, Labels.segments_from_frames(ts, ids), labels.triggers)
    return result, episode


def write_replayed(out: str | os.PathLike, episode: Episode) -> Path:
    return write_episode(out, episode)
