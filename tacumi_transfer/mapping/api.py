"""Map a demonstration onto two Pandas: TCP paths -> placement -> IK -> reachability report.

The mapped result is written as an episode (platform ``sim``) holding, per arm,
``joint_position`` and the ``tcp_pose`` targets (``T_base_tcp``) on the mapping
clock, the demo's labels, and the base placements and report in metadata.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..episode.io import EpisodeFile, write_episode
from ..episode.model import Episode, EpisodeMetadata, Stream
from ..errors import InputError
from ..transforms import xyzquat_from_matrix
from .collision import arms_collide, build_collision_model
from .ik import IkOptions, IkSolver, IkTrajectory
from .panda import Q_HOME, load_panda
from .placement import load_placement, search_placement
from .tcp import shared_clock, tcp_trajectory

ARMS = ("left", "right")


@dataclass
class ArmMapping:
    hand: str
    T_world_base: np.ndarray
    time: np.ndarray
    T_base_tcp: np.ndarray
    ik: IkTrajectory
    manipulability: np.ndarray
    self_collision_frames: list[int] = field(default_factory=list)

    def report(self, q_min: np.ndarray, q_max: np.ndarray) -> dict:
        ik = self.ik
        unreachable = np.flatnonzero(~ik.reached)
        margin = np.minimum(ik.q - q_min, q_max - ik.q).min(axis=0)
        return {
            "frames": int(len(ik.q)),
            "reached_fraction": ik.reached_fraction,
            "worst_position_residual_mm": float(ik.position_residual_m.max() * 1e3),
            "worst_rotation_residual_deg": float(np.degrees(ik.rotation_residual_rad.max())),
            "unreachable_frames": int(len(unreachable)),
            "unreachable_examples": [
                {"frame": int(i), "time_s": float(self.time[i]),
                 "position_residual_mm": float(ik.position_residual_m[i] * 1e3),
                 "rotation_residual_deg": float(np.degrees(ik.rotation_residual_rad[i])),
                 "joints_at_limit": [int(j) + 1 for j in np.flatnonzero(ik.at_limit[i])]} for i in unreachable[:5]],
            "min_manipulability": float(self.manipulability.min()),
            "min_joint_margin_rad": margin.tolist(),
            "joint_jumps": [int(i) for i in ik.jumps],
            "self_collision_frames": len(self.self_collision_frames),
            "base_xyz": self.T_world_base[:3, 3].tolist(),
            "base_yaw_rad": float(np.arctan2(self.T_world_base[1, 0], self.T_world_base[0, 0])),
        }


@dataclass
class MappingResult:
    source: str
    arms: dict[str, ArmMapping]
    arm_arm_collision_frames: list[int]
    rate_hz: float

    def report(self) -> dict:
        arm = load_panda()
        return {"source": self.source, "rate_hz": self.rate_hz,
                "arms": {h: m.report(arm.q_min, arm.q_max) for h, m in self.arms.items()},
                "arm_arm_collision_frames": len(self.arm_arm_collision_frames)}


def map_episode(path: str | os.PathLike, T_tracker_tcp: np.ndarray, T_vive_world: np.ndarray, *,
                placement: dict[str, np.ndarray] | None = None, search: bool = False, rate_hz: float = 60.0,
                collision_stride: int = 6, options: IkOptions = IkOptions(),
                latency_s: dict[str, float] | None = None) -> MappingResult:
    """Map both hands of a handheld episode onto two Pandas (see module docstring).

    ``latency_s`` (per hand, s) is each tracker's latency, removed from its timestamps
    (:func:`.tcp.tcp_trajectory`); unknown hands keep theirs.
    """
    latency_s = latency_s or {}
    arm = load_panda()
    placement = placement or load_placement()
    solver = IkSolver(arm, options)
    collision = build_collision_model(arm)
    arms = {}
    with EpisodeFile(path) as ep:
        clock = shared_clock(ep, ARMS, rate_hz, latency_s)
        for hand in ARMS:
            if hand not in placement:
                raise InputError(f"placement has no base pose for the {hand} arm", file=str(path))
            traj = tcp_trajectory(ep, hand, T_tracker_tcp, T_vive_world, clock=clock,
                                  latency_s=latency_s.get(hand, 0.0))
            T_world_base = placement[hand]
            if search:
                R = T_world_base[:3, :3]
                T_world_base = search_placement(arm, traj.T_world_tcp, center_xy=T_world_base[:2, 3],
                                                yaw0=float(np.arctan2(R[1, 0], R[0, 0]))).T_world_base
            targets = np.linalg.inv(T_world_base) @ traj.T_world_tcp
            ik = solver.solve_trajectory(targets, Q_HOME)
            manip = np.array([arm.manipulability(q) for q in ik.q])
            selfc = [i for i in range(0, len(ik.q), collision_stride) if collision.self_collision(ik.q[i])]
            arms[hand] = ArmMapping(hand, T_world_base, traj.time, targets, ik, manip, selfc)
    n = min(len(m.ik.q) for m in arms.values())
    left, right = arms["left"], arms["right"]
    between = [i for i in range(0, n, collision_stride)
               if arms_collide(collision, left.ik.q[i], left.T_world_base, collision, right.ik.q[i], right.T_world_base)]
    return MappingResult(str(path), arms, between, rate_hz)


def write_mapped(out: str | os.PathLike, result: MappingResult) -> Path:
    """The mapping as an episode: per arm ``joint_position`` and ``tcp_pose`` (``T_base_tcp``), demo labels."""
    with EpisodeFile(result.source) as ep:
        labels = ep.labels
        source_meta = ep.metadata
    episode = Episode(EpisodeMetadata(platform="sim", task=source_meta.task, operator=source_meta.operator,
                                      calibration_ref=source_meta.calibration_ref,
                                      episode_id=f"{source_meta.episode_id}_mapped",
                                      extra={"stage": "mapped", "source": result.source,
                                             **({"scene": source_meta.extra["scene"]} if "scene" in source_meta.extra
                                                else {}),
                                             "T_world_base": {h: m.T_world_base.tolist() for h, m in result.arms.items()},
                                             "report": result.report()}), labels=labels)
    for hand, m in result.arms.items():
        episode.add(Stream(hand, "joint_position", m.time, m.ik.q, result.rate_hz))
        episode.add(Stream(hand, "tcp_pose", m.time, xyzquat_from_matrix(m.T_base_tcp), result.rate_hz))
    return write_episode(out, episode)
