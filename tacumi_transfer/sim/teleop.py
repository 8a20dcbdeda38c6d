"""Teleoperation-domain episodes: a simulated Franka pair executes new cable-mounting demos.

The task world, script, rules and recorder are the handheld generator's; what changes is
the embodiment and the operator:

- embodiment: two arms with TacUMI grippers
  (:class:`~tacumi_transfer.sim.franka.TeleoperatedFrankaPair`): the operator's commanded
  TCP poses go through warm-started IK to joint position targets each physics step; a jaw
  catches the cable by the world's grasp rule, a clip by its clip rule;
- operator (haptic teleoperation): about 3-4x slower than by hand (the seed reports ~4 min
  per trial against 70 s handheld), more hesitation, a slow 0.5-3 Hz jitter of about
  1.5 mm instead of the hand's 8-12 Hz tremor, and corrective sub-moves: an approach lands
  off target, then the operator corrects it.

Labels come from the robot-side contact state exactly as for handheld demos; there are no
trigger artefacts on a robot. Streams: per arm joint states and torques, wrist F/T ({R},
sensor sign), ``flange_pose``/``tcp_pose`` (``T_base_*``) at the physics rate, the left
fingertip's tactile images and the cell camera.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from ..episode.model import Episode, EpisodeMetadata, Labels
from ..episode.stages import TeleopStage
from ..robots.placement import load_placement
from ..sync.resample import zero_phase_lowpass
from .board import BoardLayout, layout_to_dict, sample_board_layout
from .engines import teleoperated_franka_pair
from .handheld import HandheldConfig, events_truth, run_task
from .labels import frame_labels, phase_ids
from .motion import Tremor
from .script import HANDS, PHASES, OperatorConfig, TaskScript, home_tcp_poses
from .sensors import CameraModel


@dataclass(frozen=True)
class TeleopConfig:
    task: HandheldConfig = field(default_factory=lambda: HandheldConfig(
        operator=OperatorConfig(speed_range=(3.4, 4.2), pause_scale=3.4, hesitation_probability=0.8),
        camera=CameraModel(rate_hz=20.0), solver_iterations=10))
    """The task's settings with the teleoperator's pace (moves about 3x slower than the hand,
    pauses 3.4x longer: the seed reports ~4 min per teleoperated trial against ~70 s handheld);
    the cell camera runs at 20 Hz; 10 solver iterations, not the handheld's 30 (the cell's two
    arms cost as much as the cable; the teleop domain is a new data source, not a replay
    compared sample by sample)."""
    jitter_rms_m: float = 1.5e-3
    jitter_rms_rad: float = np.radians(0.4)
    jitter_band_hz: tuple[float, float] = (0.5, 3.0)
    correction_probability: float = 0.6
    """Chance that a move first lands off target and is then corrected."""
    correction_std_m: float = 0.006
    robot: str = "panda"


class TeleopScript(TaskScript):
    """The task script with the teleoperator's jitter and corrective sub-moves."""

    def __init__(self, rng, world, recorder, operator, *, teleop: TeleopConfig) -> None:
        self.teleop = teleop
        super().__init__(rng, world, recorder, operator)

    def sample_tremor(self) -> dict[str, Tremor]:
        t = self.teleop
        return {h: Tremor.sample(self.rng, t.jitter_rms_m, t.jitter_rms_rad, band_hz=t.jitter_band_hz) for h in HANDS}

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
    body = teleoperated_franka_pair(config.task.engine, T_world_base, home_tcp_poses(), config.robot)
    script, world, recorder = run_task(rng, layout, config.task, body, TeleopScript, teleop=config)
    return _build_teleop_episode(script, world, recorder, config, T_world_base, rng, seed)


def _build_teleop_episode(script: TaskScript, world, recorder, config: TeleopConfig,
                          T_world_base: dict[str, np.ndarray], rng: np.random.Generator, seed: int) -> Episode:
    cfg = config.task
    rate = cfg.physics_rate_hz
    stage = TeleopStage(generator="tacumi_transfer.sim.teleop", seed=seed, engine=cfg.engine,
                        scene=layout_to_dict(world.layout),
                        robot=config.robot, T_world_base={a: T.tolist() for a, T in T_world_base.items()})
    ep = Episode(EpisodeMetadata(platform="teleop", task="cable_mounting", operator=f"synthetic-teleop-{seed}",
                                 calibration_ref="", episode_id=f"teleop_{seed:06d}", stage=stage))
    for a in HANDS:
        for stream in recorder.robot.robot_streams(a, rate, config.robot):
            ep.add(stream)
    ep.add(recorder.tactile_stream())
    camera = recorder.camera_stream()
    if camera is not None:
        ep.add(camera)
    log = recorder.physics
    t_phys = np.array(log.time)
    grasped = np.array(log.grasped["left"])
    wrench_left = zero_phase_lowpass(np.array(log.wrench["left"]), rate, cfg.wrench_bandwidth_hz)  # as handheld
    t_lab = np.arange(int(world.t * cfg.label_rate_hz)) / cfg.label_rate_hz
    ids = frame_labels(cfg.labels, cfg.label_rate_hz, t_phys, np.array(script.log.phase), grasped, wrench_left,
                       script.left_releases, t_lab, rng)
    ep.labels = Labels(t_lab, ids, Labels.segments_from_frames(t_lab, ids), {})
    ep.ground_truth = {"physics": {"time": t_phys, "left_grasped": grasped, "right_grasped":
                                   np.array(log.grasped["right"]), "left_wrench_world": wrench_left,
                                   "phase": phase_ids(script.log.phase)},
                       "phase_names": ",".join(PHASES), "events": events_truth(world)}
    return ep


def quick_teleop_config(**task_overrides) -> TeleopConfig:
    """A teleop config with some task settings replaced (tests, small demos)."""
    return replace(TeleopConfig(), task=replace(TeleopConfig().task, **task_overrides))
