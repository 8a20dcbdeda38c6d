"""Teleoperation-domain episodes: a simulated Franka pair executes new cable-mounting demos.

The task script is the handheld generator's (:mod:`.handheld`); what changes
is the embodiment and the operator:

- embodiment: two Pandas with TacUMI grippers in the robot cell
  (:class:`tacumi_transfer.replay.cell.RobotCell`). The operator's commanded TCP
  poses go through warm-started IK (the mapping's solver) to joint position
  targets each physics step; a jaw closes on the cable point nearest its TCP.
- operator (haptic teleoperation): about 3-4x slower than by hand (the seed
  reports ~4 min per trial against 70 s handheld), more hesitation, a slow
  0.5-3 Hz jitter of about 1.5 mm instead of the hand's 8-12 Hz tremor, and
  corrective sub-moves: an approach lands off target, then the operator
  corrects it.

Labels come from the robot-side contact state exactly as for handheld demos
(the left grasp's constraint wrench); there are no trigger artefacts on a
robot. Streams: per arm joint states and torques, wrist F/T ({R}, sensor
sign), ``flange_pose``/``tcp_pose`` (``T_base_*``) at the physics rate, the
left fingertip's tactile images and the cell camera.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from ..episode.model import Episode, EpisodeMetadata, Labels, Stream
from ..mapping.ik import IkSolver
from ..mapping.panda import Q_HOME, load_panda
from ..mapping.placement import load_placement
from ..sync.resample import zero_phase_lowpass
from .board import BoardLayout, layout_to_dict, sample_board_layout
from .handheld import HANDS, HandheldConfig, _Demo, _frame_labels, _PHASES, home_tcp_poses
from .motion import Tremor
from .sensors import CameraModel


@dataclass(frozen=True)
class TeleopConfig:
    task: HandheldConfig = field(default_factory=lambda: HandheldConfig(
        speed_range=(3.4, 4.2), pause_scale=3.4, hesitation_probability=0.8, camera=CameraModel(rate_hz=20.0)))
    """The task script's settings, with the teleoperator's pace (moves about 3x slower than the hand,
    pauses 3.4x longer: the seed reports ~4 min per teleoperated trial against ~70 s handheld); the
    cell camera runs at 20 Hz."""
    jitter_rms_m: float = 1.5e-3
    jitter_rms_rad: float = np.radians(0.4)
    jitter_band_hz: tuple[float, float] = (0.5, 3.0)
    correction_probability: float = 0.6
    """Chance that a move first lands off target and is then corrected."""
    correction_std_m: float = 0.006
    solver_iterations: int = 10
    """Fewer than the handheld generator's 30 (the cell's two arms cost as much as the cable); the
    teleop domain is a new data source, not a replay compared sample by sample."""


class RobotEmbodiment:
    """The task script's hands are two Pandas in a robot cell (see module docstring)."""

    renders_hands = False

    def __init__(self, layout: BoardLayout, config: TeleopConfig, T_world_base: dict[str, np.ndarray]) -> None:
        from ..replay.cell import CellConfig, RobotCell

        self.arm = load_panda()
        self.ik = IkSolver(self.arm)
        self.T_world_base = T_world_base
        self.T_base_world = {a: np.linalg.inv(T) for a, T in T_world_base.items()}
        home = home_tcp_poses()
        self.q_cmd = {a: self.ik.solve(self.T_base_world[a] @ home[a], Q_HOME)[0] for a in HANDS}
        # Clips are pressed in by the script (as by hand), not captured automatically.
        cell_config = CellConfig(physics_rate_hz=config.task.physics_rate_hz,
                                 solver_iterations=config.solver_iterations, clip_capture_m=0.0)
        self.cell = RobotCell(layout, T_world_base, self.q_cmd, cell_config)
        self.world = self.cell.world

    def drive(self, poses: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        targets = {}
        for a in HANDS:
            q = self.ik.solve(self.T_base_world[a] @ poses[a], self.q_cmd[a])[0]
            targets[a] = (q, (q - self.q_cmd[a]) / self.cell.dt)
            self.q_cmd[a] = q
        self.cell.step(targets)
        return {a: self.cell.T_world_tcp(a) for a in HANDS}

    def grasp(self, hand: str, link: int, fraction: float, T_world_tcp: np.ndarray) -> None:
        self.cell.close_gripper(hand)

    def release(self, hand: str) -> None:
        self.cell.open_gripper(hand)

    def close(self) -> None:
        self.cell.close()


class _TeleopDemo(_Demo):
    """The handheld script with the teleoperator's jitter and corrective sub-moves."""

    def __init__(self, rng, layout, config: TeleopConfig, embodiment) -> None:
        super().__init__(rng, layout, config.task, embodiment)
        self.teleop = config
        self.tremor = {h: Tremor.sample(rng, config.jitter_rms_m, config.jitter_rms_rad, band_hz=config.jitter_band_hz)
                       for h in HANDS}

    def move(self, targets: dict[str, np.ndarray], duration: float) -> None:
        grasping = any(self.world.is_grasped(h) for h in HANDS)
        if not grasping and self.rng.random() < self.teleop.correction_probability:
            off = {}
            for hand, T in targets.items():
                T_off = T.copy()
                T_off[:3, 3] += self.rng.normal(0.0, self.teleop.correction_std_m, 3) * [1, 1, 0.5]
                off[hand] = T_off
            super().move(off, 0.75 * duration)
            super().move(targets, 0.25 * duration + self.rng.uniform(0.4, 1.0))
        else:
            super().move(targets, duration)


def generate_teleop_episode(seed: int, config: TeleopConfig = TeleopConfig(), layout: BoardLayout | None = None,
                            T_world_base: dict[str, np.ndarray] | None = None) -> Episode:
    """One teleoperated robot demonstration with labels (deterministic for a seed)."""
    rng = np.random.default_rng(seed)
    layout = layout or sample_board_layout(rng)
    T_world_base = T_world_base or load_placement()
    body = RobotEmbodiment(layout, config, T_world_base)
    demo = _TeleopDemo(rng, layout, config, body)
    try:
        demo.run()
        log = body.cell.log
    finally:
        body.close()
    return _build_teleop_episode(demo, body, log, rng, seed)


def _build_teleop_episode(demo: _Demo, body: RobotEmbodiment, log, rng: np.random.Generator, seed: int) -> Episode:
    cfg = demo.cfg
    rate = cfg.physics_rate_hz
    ep = Episode(EpisodeMetadata(platform="teleop", task="cable_mounting", operator=f"synthetic-teleop-{seed}",
                                 calibration_ref="", episode_id=f"teleop_{seed:06d}",
                                 extra={"generator": "tacumi_transfer.sim.teleop", "seed": seed, "stage": "teleop",
                                        "scene": layout_to_dict(demo.layout),
                                        "T_world_base": {a: T.tolist() for a, T in body.T_world_base.items()}}))
    for a in HANDS:
        for stream in log.robot_streams(a, rate):
            ep.add(stream)
    ep.add(Stream("left", "tactile_image", np.array(demo.tactile_times), np.stack(demo.tactile_frames),
                  cfg.label_rate_hz))
    if cfg.render_camera:
        ep.add(Stream("scene", "camera_rgb", np.array(demo.camera_times), np.stack(demo.camera_frames),
                      cfg.camera.rate_hz))
    t_phys = np.array(demo.log.time)
    grasped = np.array(demo.log.grasped["left"])
    wrench_left = zero_phase_lowpass(np.array(demo.log.wrench["left"]), rate, cfg.wrench_bandwidth_hz)  # as handheld
    t_lab = np.arange(int(demo.t * cfg.label_rate_hz)) / cfg.label_rate_hz
    ids = _frame_labels(demo, t_phys, grasped, wrench_left, t_lab, rng)
    ep.labels = Labels(t_lab, ids, Labels.segments_from_frames(t_lab, ids), {})
    ep.ground_truth = {"physics": {"time": t_phys, "left_grasped": grasped, "right_grasped":
                                   np.array(demo.log.grasped["right"]), "left_wrench_world": wrench_left,
                                   "phase": np.array([_PHASES.index(p) for p in demo.log.phase], dtype=np.int8)},
                       "phase_names": ",".join(_PHASES)}
    return ep


def quick_teleop_config(**task_overrides) -> TeleopConfig:
    """A teleop config with some task settings replaced (tests, small demos)."""
    return replace(TeleopConfig(), task=replace(TeleopConfig().task, **task_overrides))
