"""Synthetic TacUMI handheld demonstrations of the cable-mounting task.

Two hands as in the seed paper: the right TacUMI (F/T sensor + tracker) holds
the cable's free end and guides it; the left gripper (tactile sensor + tracker)
grasps the cable, tensions it against the right hand, positions it over each
clip, presses it in with a twist, and releases it. The cable, grasps and clips
are simulated in PyBullet (:mod:`tacumi_transfer.sim.scene`); the hands follow
minimum-jerk moves with tremor, hesitation and per-demo speed variation.

Per-frame event labels are derived from the simulated contact state: ``grasped``
and the ``under_*`` classes only while the left hand's grasp constraint holds
the cable; ``under_linear_force`` while the cable tension at that grasp exceeds
``tension_threshold_n``; ``under_torque`` while the bending moment exceeds
``torque_threshold_nm`` during the twist; ``released`` for 2-5 frames after the
jaw opens; ``idle`` otherwise. The right hand's trigger actions (pull, lock,
release) put transient artefacts into its raw F/T.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pybullet
from scipy.spatial.transform import Rotation
from scipy.interpolate import CubicSpline

from ..conventions import EVENT_CLASSES, TRIGGER_EVENTS
from ..episode.model import Episode, EpisodeMetadata, Labels, Stream, TriggerInterval
from ..robots import default_gripper
from ..sync.episode_sync import interpolate_columns
from ..sync.resample import zero_phase_lowpass
from ..transforms import xyzquat_from_matrix
from .board import BoardLayout, default_T_vive_world, layout_to_dict, sample_board_layout
from .motion import HandTrajectory, Tremor, look_down_pose
from .scene import CableWorld
from .sensors import (CameraModel, FtNoiseModel, TactileModel, TrackerNoiseModel, ft_reading, jitter_poses,
                      payload_wrench, tactile_from_grasp, tracker_sample_times, trigger_artefact)

HANDS = ("left", "right")
PULL, LOCK, RELEASE = (TRIGGER_EVENTS.index(n) for n in ("pull", "lock", "release"))
OPEN_WIDTH, CLOSED_WIDTH = 0.08, 0.006


@dataclass(frozen=True)
class HandheldConfig:
    physics_rate_hz: float = 240.0
    ft_rate_hz: float = 1000.0
    label_rate_hz: float = 1000.0 / 60.0
    tension_threshold_n: float = 1.0
    """``under_linear_force`` starts above this tension ..."""
    tension_release_ratio: float = 0.7
    """... and ends below ``tension_release_ratio`` x the threshold (hysteresis against flicker)."""
    torque_threshold_nm: float = 0.006
    taut_ratio: tuple[float, float] = (0.996, 0.999)
    """Hand separation as a fraction of the held cable length in the tension phase."""
    max_tension_n: float = 6.0
    """Above this the operator's arm yields (admittance), as a human would."""
    arm_stiffness_n_per_m: float = 300.0
    wrench_bandwidth_hz: float = 30.0
    """Zero-phase low-pass on the simulated grasp wrenches: the gripper structure's bandwidth,
    which also removes the constraint solver's step-to-step chatter under high tension."""
    speed_range: tuple[float, float] = (1.1, 1.45)
    pause_scale: float = 1.0
    """Multiplies the operator's pauses (looking at the next clip, hesitating, dwelling after a
    trigger); ``speed_range`` scales the moves. The teleoperator is slower at both."""
    hesitation_probability: float = 0.5
    render_camera: bool = True
    T_vive_world: np.ndarray = field(default_factory=default_T_vive_world)
    """The tracking world's pose of the board (fixed for a setup)."""
    camera: CameraModel = field(default_factory=CameraModel)
    tactile: TactileModel = field(default_factory=TactileModel)
    ft: FtNoiseModel = field(default_factory=FtNoiseModel)
    tracker: TrackerNoiseModel = field(default_factory=TrackerNoiseModel)


def home_tcp_poses() -> dict[str, np.ndarray]:
    """Where each hand's TCP starts and ends a demonstration (world frame)."""
    return {"left": look_down_pose(np.array([0.30, 0.24, 0.16]), 0.0),
            "right": look_down_pose(np.array([0.86, -0.14, 0.16]), 0.0)}


class HandEmbodiment:
    """Human hands: each grasp ties the cable to a hand body that moves along the planned poses.

    The task script talks to its embodiment only: ``drive`` (command the hands'
    poses and step the physics once, returning where the TCPs are), ``grasp`` and
    ``release``. The teleoperation generator swaps in a robot cell
    (:class:`tacumi_transfer.sim.teleop.RobotEmbodiment`).

    A hand is a collision-free body (frame = TCP) given, before each step, the
    velocity that carries it to the next planned pose, then set exactly onto
    that pose; its weight is cancelled. The solver sees it move, as it sees a
    robot's link: a grasp tied to a world pivot teleported each step has no
    velocity in the solve, and with PyBullet's error reduction the held cable
    trailed the hand by 15 ms (``docs/pybullet_notes.md``).
    """

    renders_hands = True
    HAND_MASS_KG = 5.0
    """Heavy against the cable's pull (a few newtons moves it by micrometres within a step)."""

    def __init__(self, layout: BoardLayout, physics_rate_hz: float) -> None:
        self.world = CableWorld(layout, time_step=1.0 / physics_rate_hz)
        self.dt = 1.0 / physics_rate_hz
        self.bodies: dict[str, int] = {}
        self.poses: dict[str, np.ndarray] = {}

    def _body(self, hand: str, T_world_tcp: np.ndarray) -> int:
        if hand not in self.bodies:
            bc = self.world.bc
            self.bodies[hand] = bc.createMultiBody(self.HAND_MASS_KG, -1, -1, T_world_tcp[:3, 3].tolist(),
                                                   Rotation.from_matrix(T_world_tcp[:3, :3]).as_quat().tolist())
            self.poses[hand] = T_world_tcp.copy()
        return self.bodies[hand]

    def drive(self, poses: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        bc = self.world.bc
        for h in HANDS:
            body = self._body(h, poses[h])
            T0, T1 = self.poses[h], poses[h]
            v = (T1[:3, 3] - T0[:3, 3]) / self.dt
            w = T0[:3, :3] @ Rotation.from_matrix(T0[:3, :3].T @ T1[:3, :3]).as_rotvec() / self.dt
            bc.resetBaseVelocity(body, v.tolist(), w.tolist())
            bc.applyExternalForce(body, -1, [0.0, 0.0, 9.81 * self.HAND_MASS_KG], T0[:3, 3].tolist(),
                                  pybullet.WORLD_FRAME)
        self.world.step()
        for h in HANDS:
            T = poses[h]
            bc.resetBasePositionAndOrientation(self.bodies[h], T[:3, 3].tolist(),
                                               Rotation.from_matrix(T[:3, :3]).as_quat().tolist())
            self.poses[h] = T.copy()
        return poses

    def grasp(self, hand: str, link: int, fraction: float, T_world_tcp: np.ndarray) -> None:
        self.world.grasp(hand, link, fraction, T_world_tcp, holder=(self._body(hand, T_world_tcp), -1))

    def release(self, hand: str) -> None:
        self.world.release(hand)

    def close(self) -> None:
        self.world.close()


@dataclass
class _PhysicsLog:
    time: list = field(default_factory=list)
    tcp: dict = field(default_factory=lambda: {h: [] for h in HANDS})
    wrench: dict = field(default_factory=lambda: {h: [] for h in HANDS})
    grasped: dict = field(default_factory=lambda: {h: [] for h in HANDS})
    phase: list = field(default_factory=list)
    offset: list = field(default_factory=list)


class _Demo:
    """Runs the task script in the world, stepping physics as the hands move."""

    def __init__(self, rng: np.random.Generator, layout: BoardLayout, config: HandheldConfig,
                 embodiment=None) -> None:
        self.rng, self.layout, self.cfg = rng, layout, config
        self.body = embodiment or HandEmbodiment(layout, config.physics_rate_hz)
        self.world = self.body.world
        self.dt = 1.0 / config.physics_rate_hz
        self.speed = rng.uniform(*config.speed_range)
        home = home_tcp_poses()
        self.traj = {h: HandTrajectory(home[h]) for h in HANDS}
        self.tremor = {h: Tremor.sample(rng) for h in HANDS}
        self.t = 0.0
        self.step_index = 0
        self.phase = "idle"
        self.log = _PhysicsLog()
        self.offset_right = np.zeros(3)
        self.felt_right = np.zeros(3)
        self.triggers: list[tuple[float, float, int]] = []
        self.width_events = {h: [(0.0, OPEN_WIDTH)] for h in HANDS}
        self.left_releases: list[float] = []
        self.tactile_frames: list[np.ndarray] = []
        self.tactile_times: list[float] = []
        self.camera_frames: list[np.ndarray] = []
        self.camera_times: list[float] = []
        self.T_tcp_tactile = default_gripper().T("tcp", "tactile")
        self.tactile_period = 1.0 / config.label_rate_hz
        self.tactile_phase = rng.uniform(0, self.tactile_period)
        self.next_tactile = self.tactile_phase
        if config.render_camera:
            self.view, self.proj = config.camera.matrices()
        if config.render_camera and self.body.renders_hands:
            self.world.add_hand_visual("left", (0.2, 0.6, 0.3, 1.0))
            self.world.add_hand_visual("right", (0.85, 0.4, 0.1, 1.0))
        self.camera_every = max(1, int(round(config.physics_rate_hz / config.camera.rate_hz)))

    # --- hand poses ---------------------------------------------------------------------------

    def planned_pose(self, hand: str, t: np.ndarray) -> np.ndarray:
        t = np.atleast_1d(t)
        return self.tremor[hand].apply(self.traj[hand].sample(t), t)

    def actual_pose(self, hand: str, t: float) -> np.ndarray:
        T = self.planned_pose(hand, np.array([t]))[0]
        if hand == "right":
            T[:3, 3] += self.offset_right
        return T

    # --- stepping -----------------------------------------------------------------------------

    def advance(self, duration: float) -> None:
        t_end = self.t + duration
        n = int(np.ceil((t_end - self.t) / self.dt - 1e-9))
        if n <= 0:
            return
        # The moves covering this stretch are known: sample both hands for all its steps at once.
        # Constraint targets are where the hands are at the end of each step.
        t = self.t + self.dt * np.arange(1, n + 1)
        planned = {h: self.planned_pose(h, t) for h in HANDS}
        for i in range(n):
            self._step({h: planned[h][i] for h in HANDS})

    def _step(self, planned: dict[str, np.ndarray]) -> None:
        cfg, world = self.cfg, self.world
        poses = {h: planned[h].copy() for h in HANDS}
        poses["right"][:3, 3] += self.offset_right
        poses = self.body.drive(poses)
        self.t += self.dt
        self.step_index += 1
        wrench = {h: world.grasp_wrench_world(h, poses[h]) for h in HANDS}
        # The operator's arm yields when the cable pulls harder than max_tension_n (admittance).
        # Felt force: smoothed over ~40 ms, as an arm responds (and so it ignores solver chatter).
        self.felt_right += 0.1 * (wrench["right"][:3] - self.felt_right)
        f = np.linalg.norm(self.felt_right)
        if f > cfg.max_tension_n:
            pull = -self.felt_right / f  # the cable pulls the hand this way
            self.offset_right += 0.02 * (f - cfg.max_tension_n) / cfg.arm_stiffness_n_per_m * pull
        else:
            self.offset_right *= 0.995
        log = self.log
        log.time.append(self.t)
        for h in HANDS:
            log.tcp[h].append(poses[h])
            log.wrench[h].append(wrench[h])
            log.grasped[h].append(world.is_grasped(h))
        log.phase.append(self.phase)
        log.offset.append(self.offset_right.copy())
        if self.t >= self.next_tactile:
            self._render_tactile(poses["left"], wrench["left"])
            self.next_tactile += self.tactile_period
        if cfg.render_camera and self.step_index % self.camera_every == 0:
            for h in HANDS:
                world.set_hand_pose(h, poses[h])
            self.camera_frames.append(world.render(cfg.camera.width, cfg.camera.height, self.view, self.proj))
            self.camera_times.append(self.t)

    def _render_tactile(self, T_world_tcp: np.ndarray, wrench_left: np.ndarray) -> None:
        grasp = self.world.grasps.get("left")
        cable_dir = None if grasp is None else self.world.link_direction(grasp.link)
        R_world_tactile = (T_world_tcp @ self.T_tcp_tactile)[:3, :3]
        self.tactile_frames.append(tactile_from_grasp(self.cfg.tactile, R_world_tactile, cable_dir, wrench_left,
                                                      self.rng))
        self.tactile_times.append(self.t)

    # --- script primitives --------------------------------------------------------------------

    def dur(self, nominal: float) -> float:
        return nominal * self.speed * self.rng.uniform(0.9, 1.1)

    def move(self, targets: dict[str, np.ndarray], duration: float) -> None:
        for hand, T in targets.items():
            self.traj[hand].move_to(T, self.t, duration)
        self.advance(duration)

    def pause(self, seconds: float) -> None:
        """The operator waits (scaled by ``pause_scale``; mechanism waits use :meth:`advance`)."""
        self.advance(seconds * self.cfg.pause_scale)

    def maybe_hesitate(self) -> None:
        if self.rng.random() < self.cfg.hesitation_probability:
            self.pause(self.rng.uniform(0.3, 1.2))

    def set_width(self, hand: str, closing: bool, duration: float) -> None:
        self.width_events[hand].append((self.t, OPEN_WIDTH if closing else CLOSED_WIDTH))
        self.width_events[hand].append((self.t + duration, CLOSED_WIDTH if closing else OPEN_WIDTH))

    def cable_target(self, s: float) -> tuple[int, float, np.ndarray, float]:
        link, frac = self.world.link_at_arclength(s)
        p = self.world.link_point(link, frac)
        d = self.world.link_direction(link)
        return link, frac, p, float(np.arctan2(d[1], d[0]))

    def right_grasp_end(self) -> None:
        s_end = self.layout.cable_length - 0.03
        link, frac, p, yaw = self.cable_target(s_end)
        above = look_down_pose(p + [0, 0, 0.06], yaw, tuple(self.rng.normal(0, 0.05, 2)))
        self.move({"right": above}, self.dur(1.6))
        self.maybe_hesitate()
        self.move({"right": look_down_pose(p, yaw, tuple(self.rng.normal(0, 0.03, 2)))}, self.dur(0.9))
        pull = self.rng.uniform(0.3, 0.45)
        self.triggers.append((self.t, self.t + pull, PULL))
        self.set_width("right", True, pull)
        self.advance(pull)
        self.body.grasp("right", link, frac, self.actual_pose("right", self.t))
        self.triggers.append((self.t, self.t + 0.05, LOCK))
        self.advance(0.05 + self.rng.uniform(0.2, 0.4) * self.cfg.pause_scale)  # lock, then the operator dwells
        self.s_right = s_end

    def right_release(self) -> None:
        self.triggers.append((self.t, self.t + 0.1, RELEASE))
        self.body.release("right")
        self.set_width("right", False, 0.1)
        self.advance(0.1 + self.rng.uniform(0.2, 0.4) * self.cfg.pause_scale)  # release, then the operator dwells

    def clip_cycle(self, k: int) -> None:
        lay, rng = self.layout, self.rng
        clip = lay.clips[k]
        slot = clip.slot_point(lay.slot_height)
        s_clip = lay.arclength_at_clip(k) + 0.012 * (k + 1)
        link, frac, p, yaw = self.cable_target(s_clip)
        self.pause(rng.uniform(0.8, 2.0))  # the operator looks at the next clip
        # Reach over the cable, then down onto it.
        self.phase = "reach"
        self.move({"left": look_down_pose(p + [0, 0, 0.07], yaw, tuple(rng.normal(0, 0.05, 2)))}, self.dur(1.9))
        self.maybe_hesitate()
        self.move({"left": look_down_pose(p, yaw, tuple(rng.normal(0, 0.03, 2)))}, self.dur(0.9))
        self.set_width("left", True, 0.3)
        self.advance(0.3)
        self.body.grasp("left", link, frac, self.actual_pose("left", self.t))
        self.phase = "grasp"
        self.advance(self.dur(0.4))
        # Tension: position the grasp over the slot while the right hand pulls the rest taut.
        self.phase = "tension"
        nxt = lay.clips[k + 1].slot_point(lay.slot_height) if k + 1 < len(lay.clips) else slot + [0.3, 0.0, 0.0]
        direction = (nxt - slot) / np.linalg.norm(nxt - slot)
        left_target = slot + [0, 0, 0.03]
        held = self.s_right - s_clip
        right_pos = left_target + direction * held * rng.uniform(*self.cfg.taut_ratio)
        yaw_clip = float(clip.yaw)
        self.move({"left": look_down_pose(left_target, yaw_clip),
                   "right": look_down_pose(right_pos, float(np.arctan2(direction[1], direction[0])))}, self.dur(2.4))
        self.advance(self.dur(1.8))
        # Insert: press the held point into the slot, then the clip holds it.
        self.phase = "insert"
        # The right hand gives a little slack as the left presses the cable in.
        slack_pos = left_target + direction * held * 0.975
        self.move({"left": look_down_pose(slot, yaw_clip),
                   "right": look_down_pose(slack_pos, float(np.arctan2(direction[1], direction[0])))}, self.dur(0.8))
        held = self.world.grasps.get("left")  # a robot's jaw closes where it is, not where the script aimed
        if held is not None:
            self.world.clip(k, held.link, held.fraction)
        # Twist it home: rotate about the approach axis and back.
        self.phase = "twist"
        angle = np.radians(rng.uniform(20, 30)) * rng.choice([-1, 1])
        self.move({"left": look_down_pose(slot, yaw_clip + angle)}, self.dur(0.7))
        self.move({"left": look_down_pose(slot, yaw_clip)}, self.dur(0.6))
        # Open and retreat.
        self.phase = "release"
        self.body.release("left")
        self.left_releases.append(self.t)
        self.set_width("left", False, 0.25)
        self.advance(0.25)
        self.phase = "retreat"
        self.move({"left": look_down_pose(slot + [0, 0, 0.08], yaw_clip)}, self.dur(0.9))
        self.phase = "idle"

    def run(self) -> None:
        self.pause(self.rng.uniform(0.8, 1.5))
        self.right_grasp_end()
        for k in range(len(self.layout.clips)):
            if k > 0:  # the right hand re-grips the cable end before each new clip
                self.right_release()
                self.right_grasp_end()
            self.clip_cycle(k)
        self.right_release()
        home = {h: self.traj[h].T_start for h in HANDS}
        self.move(home, self.dur(1.8))
        self.pause(self.rng.uniform(0.8, 1.5))


def generate_handheld_episode(seed: int, config: HandheldConfig = HandheldConfig(),
                              layout: BoardLayout | None = None) -> Episode:
    """One handheld demonstration with its ground truth (deterministic for a seed)."""
    rng = np.random.default_rng(seed)
    layout = layout or sample_board_layout(rng)
    demo = _Demo(rng, layout, config)
    try:
        demo.run()
    finally:
        demo.body.close()
    return _build_episode(demo, rng, seed)


def _spline_rows(t_src: np.ndarray, values: np.ndarray, t: np.ndarray) -> np.ndarray:
    """C2 interpolation (cubic spline), so finite-difference accelerations have no spikes at the knots."""
    return CubicSpline(t_src, values, axis=0)(np.clip(t, t_src[0], t_src[-1]))


def _width_at(events: list[tuple[float, float]], t: np.ndarray) -> np.ndarray:
    times = np.array([e[0] for e in events])
    widths = np.array([e[1] for e in events])
    return np.interp(t, times, widths)


def _build_episode(demo: _Demo, rng: np.random.Generator, seed: int) -> Episode:
    cfg, log = demo.cfg, demo.log
    gripper = default_gripper()
    duration = demo.t
    t_phys = np.array(log.time)
    tcp = {h: np.array(log.tcp[h]) for h in HANDS}
    wrench_world = {h: zero_phase_lowpass(np.array(log.wrench[h]), cfg.physics_rate_hz, cfg.wrench_bandwidth_hz)
                    for h in HANDS}
    grasped = {h: np.array(log.grasped[h]) for h in HANDS}
    offsets = np.array(log.offset)

    T_tcp_tracker = gripper.T("tcp", "tracker")
    T_tcp_ft = gripper.T("tcp", "ft_sensor")
    payload = gripper.payload("ft_sensor")
    T_vive_world = demo.cfg.T_vive_world  # one tracking setup; registered with `calibrate board`
    ep = Episode(EpisodeMetadata(platform="handheld", task="cable_mounting", operator=f"synthetic-{seed}",
                                 calibration_ref="calibration/tacumi_default_tracker.yaml",
                                 episode_id=f"handheld_{seed:06d}",
                                 extra={"generator": "tacumi_transfer.sim.handheld", "seed": seed,
                                        "scene": layout_to_dict(demo.layout)}))

    # F/T at 1 kHz on the right TacUMI, in its sensor frame {G}.
    t_ft = np.arange(int(duration * cfg.ft_rate_hz)) / cfg.ft_rate_hz
    T_world_tcp_ft = demo.planned_pose("right", t_ft)
    T_world_tcp_ft[:, :3, 3] += _spline_rows(t_phys, offsets, t_ft)
    T_world_sensor = T_world_tcp_ft @ T_tcp_ft
    w_hand = interpolate_columns(t_phys, wrench_world["right"], t_ft)  # hand on cable, world, about TCP
    R_sensor_world = T_world_sensor[:, :3, :3].transpose(0, 2, 1)
    f_tool = np.einsum("nij,nj->ni", R_sensor_world, -w_hand[:, :3])  # cable on tool, sensor axes
    tau_tool_tcp = np.einsum("nij,nj->ni", R_sensor_world, -w_hand[:, 3:])
    p_sensor_tcp = np.linalg.inv(T_tcp_ft)[:3, 3]  # TCP origin in the sensor frame
    contact_sensor = np.concatenate([f_tool, tau_tool_tcp + np.cross(p_sensor_tcp, f_tool)], axis=1)
    artefact = trigger_artefact(t_ft, demo.triggers, rng)
    clean = payload_wrench(payload, T_world_sensor, 1.0 / cfg.ft_rate_hz) + contact_sensor
    reading, bias = ft_reading(t_ft, clean + artefact, cfg.ft, rng, duration)
    ep.add(Stream("right", "ft_wrench", t_ft, reading, cfg.ft_rate_hz))

    # Trackers at 60 Hz: the tracker frame (not the TCP) in the Vive world, late by the latency.
    latency = {}
    for h in HANDS:
        latency[h] = rng.uniform(*cfg.tracker.latency_s)
        t_tr = tracker_sample_times(duration, cfg.tracker, rng)
        t_tr = t_tr[t_tr - latency[h] >= 0]
        T_tcp = demo.planned_pose(h, t_tr - latency[h])
        if h == "right":
            T_tcp[:, :3, 3] += _spline_rows(t_phys, offsets, t_tr - latency[h])
        T_vive_tracker = jitter_poses(T_vive_world @ T_tcp @ T_tcp_tracker, cfg.tracker, rng)
        ep.add(Stream(h, "tracker_pose", t_tr, xyzquat_from_matrix(T_vive_tracker), cfg.tracker.rate_hz))

    ep.add(Stream("left", "tactile_image", np.array(demo.tactile_times), np.stack(demo.tactile_frames),
                  cfg.label_rate_hz))
    if cfg.render_camera:
        ep.add(Stream("scene", "camera_rgb", np.array(demo.camera_times), np.stack(demo.camera_frames),
                      cfg.camera.rate_hz))
    t_60 = np.arange(int(duration * 60)) / 60.0
    for h in HANDS:
        ep.add(Stream(h, "gripper_width", t_60, _width_at(demo.width_events[h], t_60), 60.0))
    state = np.zeros(len(t_60), dtype=np.int8)
    lock = np.zeros(len(t_60), dtype=np.int8)
    for start, end, kind in demo.triggers:
        state[(t_60 >= start) & (t_60 < end)] = kind
    locks = [s for s, _, k in demo.triggers if k == LOCK]
    releases = [s for s, _, k in demo.triggers if k == RELEASE]
    for s in locks:
        later = [r for r in releases if r > s]
        lock[(t_60 >= s) & (t_60 < (later[0] if later else duration))] = 1
    ep.add(Stream("right", "trigger_state", t_60, state, 60.0))
    ep.add(Stream("right", "lock_state", t_60, lock, 60.0))

    # Labels on the common clock, from the contact state.
    t_lab = np.arange(int(duration * cfg.label_rate_hz)) / cfg.label_rate_hz
    class_ids = _frame_labels(demo, t_phys, grasped["left"], wrench_world["left"], t_lab, rng)
    ep.labels = Labels(t_lab, class_ids, Labels.segments_from_frames(t_lab, class_ids),
                       {"right": [TriggerInterval(s, e, k) for s, e, k in demo.triggers]})

    ep.ground_truth = {
        "calibration": {"T_tracker_tcp": np.linalg.inv(T_tcp_tracker), "T_ft_sensor_tcp": np.linalg.inv(T_tcp_ft),
                        "T_vive_world": T_vive_world, "payload_mass": payload.mass, "payload_com": payload.com,
                        "ft_bias": bias},
        "clock_offsets": {"tracker_latency_left_s": latency["left"], "tracker_latency_right_s": latency["right"]},
        "board": {"clips": np.array([[c.x, c.y, c.yaw] for c in demo.layout.clips]),
                  "anchor": np.array(demo.layout.anchor), "cable_length": demo.layout.cable_length},
        "physics": {"time": t_phys, "left_grasped": grasped["left"], "right_grasped": grasped["right"],
                    "left_wrench_world": wrench_world["left"], "right_wrench_world": wrench_world["right"],
                    "tcp_left": xyzquat_from_matrix(tcp["left"]), "tcp_right": xyzquat_from_matrix(tcp["right"]),
                    "phase": np.array([_PHASES.index(p) for p in log.phase], dtype=np.int8)},
        "phase_names": ",".join(_PHASES),
        "thresholds": {"tension_n": cfg.tension_threshold_n,
                       "tension_release_n": cfg.tension_threshold_n * cfg.tension_release_ratio,
                       "torque_nm": cfg.torque_threshold_nm},
    }
    return ep


_PHASES = ("idle", "reach", "grasp", "tension", "insert", "twist", "release", "retreat")


def _frame_labels(demo: _Demo, t_phys, left_grasped, left_wrench, t_lab, rng) -> np.ndarray:
    """Per-frame class ids from the contact state (see the module docstring)."""
    cfg = demo.cfg
    half = 0.5 / cfg.label_rate_hz
    phase = np.array(demo.log.phase)
    ids = np.zeros(len(t_lab), dtype=np.int16)
    tension = np.linalg.norm(left_wrench[:, :3], axis=1)
    torque = np.linalg.norm(left_wrench[:, 3:], axis=1)
    grasped, linear, twisted = (EVENT_CLASSES.index(n) for n in ("grasped", "under_linear_force", "under_torque"))
    under_force = False
    for i, t in enumerate(t_lab):
        sel = (t_phys >= t - half) & (t_phys < t + half)
        if not sel.any() or left_grasped[sel].mean() < 0.5:
            under_force = False
            continue
        held = sel & left_grasped
        f = np.median(tension[held])
        limit = cfg.tension_threshold_n * (cfg.tension_release_ratio if under_force else 1.0)
        under_force = f > limit
        if np.median(torque[held]) > cfg.torque_threshold_nm and (phase[held] == "twist").mean() >= 0.5:
            ids[i] = twisted
        elif under_force:
            ids[i] = linear
        else:
            ids[i] = grasped
    released = EVENT_CLASSES.index("released")
    for t_rel in demo.left_releases:
        n = int(rng.integers(2, 6))
        after = np.flatnonzero((t_lab >= t_rel) & (ids == 0))[:n]
        ids[after] = released
    return ids
