"""Map a demonstration onto two robot arms: TCP paths -> placement -> IK -> reachability report.

The mapped result is written as an episode (platform ``sim``) holding, per arm,
``joint_position`` and the ``tcp_pose`` targets (``T_base_tcp``) on the mapping
clock, the demo's labels, and a :class:`~tacumi_transfer.episode.stages.Mapped` stage
record (robot, base placements, scene, tracker latencies, report).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..calibration.rig import RigCalibration
from ..conventions import DEFAULT_SMOOTH_HZ, HANDS
from ..episode.io import EpisodeSource, open_source, source_name, write_episode
from ..episode.model import Episode, EpisodeMetadata, Labels, Stream
from ..episode.stages import Mapped
from ..errors import InputError
from ..robots import DEFAULT_ROBOT, IkOptions, IkSolver, IkTrajectory, load_robot
from ..robots.collision import arms_collide, build_collision_model
from ..robots.placement import load_placement
from ..sync.resample import zero_phase_lowpass_poses
from ..transforms import xyzquat_from_matrix
from .placement import search_placement
from .tcp import shared_clock, tcp_trajectory

ARMS = HANDS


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
            "limited_intervals_s": self.limited_intervals(),
            "self_collision_frames": len(self.self_collision_frames),
            "base_xyz": self.T_world_base[:3, 3].tolist(),
            "base_yaw_rad": float(np.arctan2(self.T_world_base[1, 0], self.T_world_base[0, 0])),
        }


    def limited_intervals(self, merge_s: float = 0.25) -> list[dict]:
        """Where this arm cannot follow the hand as the hand moved (demo time, s): frames out of reach, joint
        jumps (reconfigurations) and frames with a joint held at its limit (the other joints then swing
        through the null space to keep the pose, a motion the hand never made), merged across gaps up to
        ``merge_s``; each run with its kind (the worst of its frames) and the joints at their limits."""
        ik = self.ik
        rank = ik.strained.astype(int)  # 1: a joint at its limit (jumps are raised to 3 below)
        rank[~ik.reached] = 2
        rank[ik.jumps] = 3
        kinds = {1: "joint_limit", 2: "unreachable", 3: "reconfiguration"}
        out: list[dict] = []
        worst = 0
        for i in np.flatnonzero(rank):
            t = float(self.time[i])
            if not out or t - out[-1]["end_s"] > merge_s:
                out.append({"start_s": t, "end_s": t, "kind": "", "joints_at_limit": []})
                worst = 0
            run = out[-1]
            run["end_s"] = t
            worst = max(worst, int(rank[i]))
            run["kind"] = kinds[worst]
            run["joints_at_limit"] = sorted(
                set(run["joints_at_limit"]) | {int(j) + 1 for j in np.flatnonzero(ik.at_limit[i])}
            )
        return out


@dataclass
class MappingResult:
    source: str
    arms: dict[str, ArmMapping]
    arm_arm_collision_frames: list[int]
    rate_hz: float
    robot: str = DEFAULT_ROBOT
    source_metadata: EpisodeMetadata | None = None
    labels: Labels | None = None
    latency_s: dict[str, float] = field(default_factory=dict)
    smooth_hz: float | None = None

    def report(self) -> dict:
        arm = load_robot(self.robot)
        t = self.arms["left"].time
        out = {"source": self.source, "robot": self.robot, "rate_hz": self.rate_hz,
               "arms": {h: m.report(arm.q_min, arm.q_max) for h, m in self.arms.items()},
               "arm_arm_collision_frames": len(self.arm_arm_collision_frames),
               "arm_arm_collision_times_s": [float(t[i]) for i in self.arm_arm_collision_frames if i < len(t)],
               "tracker_latency_ms": {h: v * 1e3 for h, v in self.latency_s.items()}, "smooth_hz": self.smooth_hz}
        return out | {"warnings": mapping_warnings(out)}

    def episode(self) -> Episode:
        """The mapping as an episode: per arm ``joint_position`` and ``tcp_pose`` (``T_base_tcp``), demo labels."""
        meta = self.source_metadata or EpisodeMetadata(platform="handheld", task="cable_mounting")
        scene = getattr(meta.stage, "scene", None)
        stage = Mapped(source=self.source, robot=self.robot, scene=scene, rate_hz=self.rate_hz,
                       T_world_base={h: m.T_world_base.tolist() for h, m in self.arms.items()},
                       tracker_latency_s=self.latency_s, smooth_hz=self.smooth_hz, report=self.report())
        episode = Episode(EpisodeMetadata(platform="sim", task=meta.task, operator=meta.operator,
                                          calibration_ref=meta.calibration_ref,
                                          episode_id=f"{meta.episode_id}_mapped", extra=dict(meta.extra),
                                          stage=stage), labels=self.labels)
        for hand, m in self.arms.items():
            episode.add(Stream(hand, "joint_position", m.time, m.ik.q, self.rate_hz))
            episode.add(Stream(hand, "tcp_pose", m.time, xyzquat_from_matrix(m.T_base_tcp), self.rate_hz))
        return episode


def mapping_warnings(report: dict) -> list[str]:
    """One line per way the robot cannot follow the demo, from a mapping report (:meth:`MappingResult.report`):
    frames out of reach, reconfigurations, self- and arm-arm collisions. ``map`` and ``retime`` print them; a
    replay of such a mapping re-enacts another motion than the demo's there."""
    lines = []
    robot = report.get("robot", "robot")
    for hand, r in report.get("arms", {}).items():
        if r["unreachable_frames"]:
            lines.append(f"{hand} arm of the {robot}: {r['unreachable_frames']} of {r['frames']} frames "
                         f"({100 * (1 - r['reached_fraction']):.0f} %) out of reach, worst "
                         f"{r['worst_position_residual_mm']:.1f} mm / {r['worst_rotation_residual_deg']:.1f} deg off "
                         "the demo's TCP pose")
        if r["joint_jumps"]:
            lines.append(f"{hand} arm of the {robot}: {len(r['joint_jumps'])} reconfiguration(s) (a joint jump the "
                         "hand never made)")
        if r["self_collision_frames"]:
            lines.append(f"{hand} arm of the {robot}: {r['self_collision_frames']} frames in self-collision")
    if report.get("arm_arm_collision_frames"):
        lines.append(f"the two arms collide in {report['arm_arm_collision_frames']} frames")
    return lines


def map_episode(source: EpisodeSource, rig: RigCalibration, *, placement: dict[str, np.ndarray] | None = None,
                search: bool = False, rate_hz: float = 60.0, collision_stride: int = 6,
                options: IkOptions = IkOptions(), robot: str = DEFAULT_ROBOT,
                smooth_hz: float | None = DEFAULT_SMOOTH_HZ) -> MappingResult:
    """Map both hands of a handheld episode (path or :class:`Episode`) onto two arms (see module docstring).

    Each tracker's latency (``rig.latency_s``) is removed from its timestamps (:func:`.tcp.tcp_trajectory`);
    ``smooth_hz`` low-passes the TCP paths before IK (:data:`DEFAULT_SMOOTH_HZ`; None or 0: raw).
    """
    if not (np.isfinite(rate_hz) and 1.0 <= rate_hz <= 1000.0):
        raise InputError(f"mapping rate must lie within 1-1000 Hz, got {rate_hz:g}")
    if smooth_hz and not (np.isfinite(smooth_hz) and 0.5 <= smooth_hz < rate_hz / 2):
        raise InputError(f"--smooth-hz must lie within 0.5 Hz and half the mapping rate ({rate_hz / 2:g} Hz), "
                         f"got {smooth_hz:g}")
    arm = load_robot(robot)
    placement = placement or load_placement()
    solver = IkSolver(arm, options)
    collision = build_collision_model(arm)
    arms = {}
    path = source_name(source)
    with open_source(source) as ep:
        meta, labels = ep.metadata, ep.labels
        clock = shared_clock(ep, ARMS, rate_hz, rig)
        if len(clock) < 2:
            raise InputError("the trackers overlap for less than two mapping frames", file=path)
        for hand in ARMS:
            if hand not in placement:
                raise InputError(f"placement has no base pose for the {hand} arm", file=path)
            traj = tcp_trajectory(ep, hand, rig, clock=clock)
            if smooth_hz:
                traj.T_world_tcp = zero_phase_lowpass_poses(traj.T_world_tcp, rate_hz, smooth_hz)
            T_world_base = placement[hand]
            if search:
                R = T_world_base[:3, :3]
                T_world_base = search_placement(arm, traj.T_world_tcp, center_xy=T_world_base[:2, 3],
                                                yaw0=float(np.arctan2(R[1, 0], R[0, 0])), rate_hz=rate_hz).T_world_base
            targets = np.linalg.inv(T_world_base) @ traj.T_world_tcp
            ik = solver.solve_trajectory(targets, arm.q_home)
            manip = np.array([arm.manipulability(q) for q in ik.q])
            selfc = [i for i in range(0, len(ik.q), collision_stride) if collision.self_collision(ik.q[i])]
            arms[hand] = ArmMapping(hand, T_world_base, traj.time, targets, ik, manip, selfc)
    n = min(len(m.ik.q) for m in arms.values())
    left, right = arms["left"], arms["right"]
    between = [
        i
        for i in range(0, n, collision_stride)
        if arms_collide(collision, left.ik.q[i], left.T_world_base, collision, right.ik.q[i], right.T_world_base)
    ]
    return MappingResult(path, arms, between, rate_hz, robot, meta, labels, dict(rig.latency_s), smooth_hz or None)


def write_mapped(out: str | os.PathLike, result: MappingResult) -> Path:
    """Write :meth:`MappingResult.episode` (atomically)."""
    return write_episode(out, result.episode())
