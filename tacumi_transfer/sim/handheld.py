"""Synthetic TacUMI handheld demonstrations of the cable-mounting task.

The task world (:mod:`.world`) with two human hands (:class:`.hands.HumanHands`), run by
the task script (:mod:`.script`) and sampled by the sensor recorder (:mod:`.recorder`).
This module adds the handheld rig's own sensors, which see the true hand motion through
their imperfections (:mod:`.sensors`): the right TacUMI's F/T at 1 kHz in its frame {G}
(payload weight and inertia, contact wrench, trigger artefacts, bias, drift, noise), both
trackers at 60 Hz (the tracker frame in the Vive world, late by a per-tracker latency,
with jitter and dropouts), gripper widths and the handle's trigger and lock states; the
labels come from the contact state (:mod:`.labels`); the ground truth (true calibration,
latencies, contact wrenches, TCP motion, task events) sits in the episode's
``ground_truth`` group.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.interpolate import CubicSpline

from ..conventions import DEFAULT_COMMON_RATE_HZ, DEFAULT_PHYSICS_RATE_HZ, DEFAULT_SOLVER_ITERATIONS
from ..episode.model import Episode, EpisodeMetadata, Labels, Stream, TriggerInterval
from ..episode.stages import Recorded
from ..robots import default_gripper
from ..sync.episode_sync import interpolate_columns
from ..sync.resample import zero_phase_lowpass
from ..transforms import xyzquat_from_matrix
from ..wrench import payload_wrench
from .board import BoardLayout, default_T_vive_world, layout_to_dict, sample_board_layout
from .engines import human_hands
from .labels import LabelConfig, frame_labels, phase_ids
from .recorder import RecorderConfig, SensorRecorder
from .script import HANDS, LOCK, PHASES, RELEASE, OperatorConfig, TaskScript
from .sensors import (
    CameraModel,
    FtNoiseModel,
    TactileModel,
    TrackerNoiseModel,
    ft_reading,
    jitter_poses,
    tracker_sample_times,
    trigger_artefact,
)
from .world import TaskRules, TaskWorld


@dataclass(frozen=True)
class HandheldConfig:
    physics_rate_hz: float = DEFAULT_PHYSICS_RATE_HZ
    ft_rate_hz: float = 1000.0
    label_rate_hz: float = DEFAULT_COMMON_RATE_HZ
    operator: OperatorConfig = field(default_factory=OperatorConfig)
    labels: LabelConfig = field(default_factory=LabelConfig)
    rules: TaskRules = field(default_factory=TaskRules)
    solver_iterations: int = DEFAULT_SOLVER_ITERATIONS
    engine: str = "pybullet"
    """The physics engine (:mod:`.engines`): ``pybullet`` or ``mujoco``."""
    wrench_bandwidth_hz: float = 30.0
    """Zero-phase low-pass on the simulated grasp wrenches: the gripper structure's bandwidth,
    which also removes the constraint solver's step-to-step chatter under high tension."""
    render_camera: bool = True
    T_vive_world: np.ndarray = field(default_factory=default_T_vive_world)
    """The tracking world's pose of the board (fixed for a setup)."""
    camera: CameraModel = field(default_factory=CameraModel)
    tactile: TactileModel = field(default_factory=TactileModel)
    ft: FtNoiseModel = field(default_factory=FtNoiseModel)
    tracker: TrackerNoiseModel = field(default_factory=TrackerNoiseModel)

    def recorder(self, rng: np.random.Generator) -> RecorderConfig:
        """The recorder for this rig; the tactile sensor's frames start at a random phase."""
        period = 1.0 / self.label_rate_hz
        return RecorderConfig(tactile=self.tactile, tactile_rate_hz=self.label_rate_hz,
                              tactile_phase_s=rng.uniform(0, period),
                              camera=self.camera if self.render_camera else None)


def run_task(rng: np.random.Generator, layout: BoardLayout, config: HandheldConfig, embodiment,
             script_class=TaskScript, **script_kwargs) -> tuple[TaskScript, TaskWorld, SensorRecorder]:
    """The task script in a new world of ``layout`` driven by ``embodiment``; returns the finished parts.

    The world is closed before returning; everything recorded stays in the recorder and script.
    """
    world = TaskWorld(layout, embodiment, rules=config.rules, physics_rate_hz=config.physics_rate_hz,
                      solver_iterations=config.solver_iterations, engine=config.engine)
    try:
        recorder = SensorRecorder(world, config.recorder(rng), rng)
        script = script_class(rng, world, recorder, config.operator, **script_kwargs)
        script.run()
    finally:
        world.close()
    return script, world, recorder


def generate_handheld_episode(seed: int, config: HandheldConfig = HandheldConfig(),
                              layout: BoardLayout | None = None) -> Episode:
    """One handheld demonstration with its ground truth (deterministic for a seed)."""
    rng = np.random.default_rng(seed)
    layout = layout or sample_board_layout(rng)
    script, world, recorder = run_task(rng, layout, config, human_hands(config.engine))
    return _build_episode(script, world, recorder, config, rng, seed)


def _spline_rows(t_src: np.ndarray, values: np.ndarray, t: np.ndarray) -> np.ndarray:
    """C2 interpolation (cubic spline), so finite-difference accelerations have no spikes at the knots."""
    return CubicSpline(t_src, values, axis=0)(np.clip(t, t_src[0], t_src[-1]))


def _width_at(events: list[tuple[float, float]], t: np.ndarray) -> np.ndarray:
    times = np.array([e[0] for e in events])
    widths = np.array([e[1] for e in events])
    return np.interp(t, times, widths)


def _build_episode(script: TaskScript, world: TaskWorld, recorder: SensorRecorder, cfg: HandheldConfig,
                   rng: np.random.Generator, seed: int) -> Episode:
    log = recorder.physics
    layout = world.layout
    gripper = default_gripper()
    duration = world.t
    t_phys = np.array(log.time)
    tcp = {h: np.array(log.tcp[h]) for h in HANDS}
    wrench_world = {h: zero_phase_lowpass(np.array(log.wrench[h]), cfg.physics_rate_hz, cfg.wrench_bandwidth_hz)
                    for h in HANDS}
    grasped = {h: np.array(log.grasped[h]) for h in HANDS}
    offsets = np.array(script.log.offset)

    T_tcp_tracker = gripper.T("tcp", "tracker")
    T_tcp_ft = gripper.T("tcp", "ft_sensor")
    payload = gripper.payload("ft_sensor")
    T_vive_world = cfg.T_vive_world  # one tracking setup; registered with `calibrate board`
    ep = Episode(EpisodeMetadata(platform="handheld", task="cable_mounting", operator=f"synthetic-{seed}",
                                 calibration_ref="calibration/tacumi_default_tracker.yaml",
                                 episode_id=f"handheld_{seed:06d}",
                                 stage=Recorded(generator="tacumi_transfer.sim.handheld", seed=seed,
                                                engine=cfg.engine, scene=layout_to_dict(layout))))

    # F/T at 1 kHz on the right TacUMI, in its sensor frame {G}.
    t_ft = np.arange(int(duration * cfg.ft_rate_hz)) / cfg.ft_rate_hz
    T_world_tcp_ft = script.planned_pose("right", t_ft)
    T_world_tcp_ft[:, :3, 3] += _spline_rows(t_phys, offsets, t_ft)
    T_world_sensor = T_world_tcp_ft @ T_tcp_ft
    w_hand = interpolate_columns(t_phys, wrench_world["right"], t_ft)  # hand on cable, world, about TCP
    R_sensor_world = T_world_sensor[:, :3, :3].transpose(0, 2, 1)
    f_tool = np.einsum("nij,nj->ni", R_sensor_world, -w_hand[:, :3])  # cable on tool, sensor axes
    tau_tool_tcp = np.einsum("nij,nj->ni", R_sensor_world, -w_hand[:, 3:])
    p_sensor_tcp = np.linalg.inv(T_tcp_ft)[:3, 3]  # TCP origin in the sensor frame
    contact_sensor = np.concatenate([f_tool, tau_tool_tcp + np.cross(p_sensor_tcp, f_tool)], axis=1)
    artefact = trigger_artefact(t_ft, script.triggers, rng)
    clean = payload_wrench(payload, T_world_sensor, 1.0 / cfg.ft_rate_hz) + contact_sensor
    reading, bias = ft_reading(t_ft, clean + artefact, cfg.ft, rng, duration)
    ep.add(Stream("right", "ft_wrench", t_ft, reading, cfg.ft_rate_hz))

    # Trackers at 60 Hz: the tracker frame (not the TCP) in the Vive world, late by the latency.
    latency = {}
    for h in HANDS:
        latency[h] = rng.uniform(*cfg.tracker.latency_s)
        t_tr = tracker_sample_times(duration, cfg.tracker, rng)
        t_tr = t_tr[t_tr - latency[h] >= 0]
        T_tcp = script.planned_pose(h, t_tr - latency[h])
        if h == "right":
            T_tcp[:, :3, 3] += _spline_rows(t_phys, offsets, t_tr - latency[h])
        T_vive_tracker = jitter_poses(T_vive_world @ T_tcp @ T_tcp_tracker, cfg.tracker, rng)
        ep.add(Stream(h, "tracker_pose", t_tr, xyzquat_from_matrix(T_vive_tracker), cfg.tracker.rate_hz))

    ep.add(recorder.tactile_stream())
    camera = recorder.camera_stream()
    if camera is not None:
        ep.add(camera)
    t_60 = np.arange(int(duration * 60)) / 60.0
    for h in HANDS:
        ep.add(Stream(h, "gripper_width", t_60, _width_at(script.width_events[h], t_60), 60.0))
    state = np.zeros(len(t_60), dtype=np.int8)
    lock = np.zeros(len(t_60), dtype=np.int8)
    for start, end, kind in script.triggers:
        state[(t_60 >= start) & (t_60 < end)] = kind
    locks = [s for s, _, k in script.triggers if k == LOCK]
    releases = [s for s, _, k in script.triggers if k == RELEASE]
    for s in locks:
        later = [r for r in releases if r > s]
        lock[(t_60 >= s) & (t_60 < (later[0] if later else duration))] = 1
    ep.add(Stream("right", "trigger_state", t_60, state, 60.0))
    ep.add(Stream("right", "lock_state", t_60, lock, 60.0))

    # Labels on the common clock, from the contact state.
    t_lab = np.arange(int(duration * cfg.label_rate_hz)) / cfg.label_rate_hz
    phase = np.array(script.log.phase)
    class_ids = frame_labels(cfg.labels, cfg.label_rate_hz, t_phys, phase, grasped["left"], wrench_world["left"],
                             script.left_releases, t_lab, rng)
    ep.labels = Labels(t_lab, class_ids, Labels.segments_from_frames(t_lab, class_ids),
                       {"right": [TriggerInterval(s, e, k) for s, e, k in script.triggers]})

    ep.ground_truth = {
        "calibration": {"T_tracker_tcp": np.linalg.inv(T_tcp_tracker), "T_ft_sensor_tcp": np.linalg.inv(T_tcp_ft),
                        "T_vive_world": T_vive_world, "payload_mass": payload.mass, "payload_com": payload.com,
                        "ft_bias": bias},
        "clock_offsets": {"tracker_latency_left_s": latency["left"], "tracker_latency_right_s": latency["right"]},
        "board": {"clips": np.array([[c.x, c.y, c.yaw] for c in layout.clips]),
                  "anchor": np.array(layout.anchor), "cable_length": layout.cable_length},
        "physics": {"time": t_phys, "left_grasped": grasped["left"], "right_grasped": grasped["right"],
                    "left_wrench_world": wrench_world["left"], "right_wrench_world": wrench_world["right"],
                    "tcp_left": xyzquat_from_matrix(tcp["left"]), "tcp_right": xyzquat_from_matrix(tcp["right"]),
                    "phase": phase_ids(script.log.phase)},
        "phase_names": ",".join(PHASES),
        "thresholds": cfg.labels.as_truth(),
        "events": events_truth(world),
    }
    return ep


def events_truth(world) -> dict:
    """A world's task events (or a list of them) as arrays (``kind``/``hand`` as comma-joined names), for
    ground truth."""
    ev = world if isinstance(world, list) else world.events
    return {"kind": ",".join(e.kind for e in ev), "hand": ",".join(e.hand for e in ev),
            "time": np.array([e.time for e in ev], dtype=float), "ok": np.array([e.ok for e in ev], dtype=bool),
            "clip": np.array([-1 if e.clip is None else e.clip for e in ev], dtype=np.int16),
            "distance_m": np.array([np.nan if e.distance_m is None else e.distance_m for e in ev], dtype=float)}
