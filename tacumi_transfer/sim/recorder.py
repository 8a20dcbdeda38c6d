"""One sensor recorder for every embodiment of the task world.

After each physics step :meth:`SensorRecorder.record` logs what the world's sensors see:

- the physics state (time, each hand's TCP pose, the wrench each grasp applies to the
  cable, whether it holds) at the physics rate: the simulator's ground truth, from which
  the labels are derived;
- for robots, each arm's joint state, motor torques and raw wrist F/T (:class:`RobotLog`);
- the left fingertip's tactile image at 16.67 Hz, rendered from the grasp (its phase is a
  recorder setting: a real sensor's frames do not start with the episode);
- the third-person camera at its rate, when one is configured (hands without geometry get
  visual stand-ins so the camera sees them).

The handheld generator, the teleop generator and the replay all record through it, so
their streams are sampled alike.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields

import numpy as np

from ..episode.model import Stream
from ..robots import default_gripper, load_robot
from ..transforms import xyzquat_from_matrix
from .sensors import CameraModel, TactileModel, tactile_from_grasp
from .world import TaskWorld

TACTILE_RATE_HZ = 1000.0 / 60.0
_EPS_S = 1e-9


@dataclass(frozen=True)
class RecorderConfig:
    tactile: TactileModel = field(default_factory=TactileModel)
    tactile_hand: str = "left"
    tactile_rate_hz: float = TACTILE_RATE_HZ
    tactile_phase_s: float = 0.0
    """Time of the first tactile frame (the first step at or after it)."""
    camera: CameraModel | None = None
    camera_phase_s: float | None = None
    """Time of the first camera frame (default: one camera period)."""


@dataclass
class _StepLog:
    """Lists appended once per physics step: ``time``, and in each dict field one list per hand (or arm)."""

    hands: tuple[str, ...] = ("left", "right")
    time: list = field(default_factory=list)

    def __post_init__(self) -> None:
        for f in fields(self):
            store = getattr(self, f.name)
            if isinstance(store, dict):
                for h in self.hands:
                    store.setdefault(h, [])


@dataclass
class PhysicsLog(_StepLog):
    """Per physics step: time, TCP poses, grasp wrenches (world axes, about the TCP), grasp state."""

    tcp: dict = field(default_factory=dict)
    wrench: dict = field(default_factory=dict)
    grasped: dict = field(default_factory=dict)


@dataclass
class RobotLog(_StepLog):
    """Per physics step and arm: joint states, motor torques and raw wrist F/T ({R}, sensor sign)."""

    q: dict = field(default_factory=dict)
    dq: dict = field(default_factory=dict)
    tau: dict = field(default_factory=dict)
    ft_wrench: dict = field(default_factory=dict)

    def arrays(self, key: str, arm: str) -> np.ndarray:
        return np.asarray(getattr(self, key)[arm])

    def robot_streams(self, arm: str, rate_hz: float, robot: str = "panda") -> list[Stream]:
        """The arm's streams: joint states and torques, wrist F/T, and ``flange_pose``/``tcp_pose``
        (``T_base_*`` from Pinocchio forward kinematics of the measured joints)."""
        model = load_robot(robot)
        t, q = np.asarray(self.time), self.arrays("q", arm)
        return [Stream(arm, "joint_position", t, q, rate_hz),
                Stream(arm, "joint_velocity", t, self.arrays("dq", arm), rate_hz),
                Stream(arm, "joint_torque", t, self.arrays("tau", arm), rate_hz),
                Stream(arm, "ft_wrench", t, self.arrays("ft_wrench", arm), rate_hz),
                Stream(arm, "flange_pose", t, xyzquat_from_matrix(model.fk_many(q, model.flange_id)), rate_hz),
                Stream(arm, "tcp_pose", t, xyzquat_from_matrix(model.fk_many(q)), rate_hz)]


class SensorRecorder:
    """Records ``world`` after every step (see module docstring); ``rng`` draws the sensor noise."""

    def __init__(self, world: TaskWorld, config: RecorderConfig, rng: np.random.Generator) -> None:
        self.world, self.config, self.rng = world, config, rng
        hands = world.body.hands
        self.physics = PhysicsLog(hands)
        self.robot = RobotLog(hands) if world.body.robot_readings() is not None else None
        self.tactile_times: list[float] = []
        self.tactile_frames: list[np.ndarray] = []
        self.camera_times: list[float] = []
        self.camera_frames: list[np.ndarray] = []
        self.T_tcp_tactile = default_gripper().T("tcp", "tactile")
        self._next_tactile = config.tactile_phase_s
        camera = config.camera
        if camera is not None:
            self._view, self._proj = camera.matrices()
            self._next_camera = 1.0 / camera.rate_hz if config.camera_phase_s is None else config.camera_phase_s
            if not world.body.has_geometry:
                for hand, colour in zip(hands, ((0.2, 0.6, 0.3, 1.0), (0.85, 0.4, 0.1, 1.0)), strict=True):
                    world.cable.add_hand_visual(hand, colour)

    def record(self) -> None:
        """Log the state after the world's latest step."""
        world, log = self.world, self.physics
        t = world.t
        log.time.append(t)
        wrench = {}
        for h in log.hands:
            T = world.T_world_tcp(h)
            wrench[h] = world.grasp_wrench_world(h)
            log.tcp[h].append(T)
            log.wrench[h].append(wrench[h])
            log.grasped[h].append(world.is_grasped(h))
        if self.robot is not None:
            self.robot.time.append(t - world.body.readings_lag_steps * world.dt)
            for arm, (q, dq, tau, ft) in (world.body.robot_readings() or {}).items():
                self.robot.q[arm].append(q)
                self.robot.dq[arm].append(dq)
                self.robot.tau[arm].append(tau)
                self.robot.ft_wrench[arm].append(ft)
        if t >= self._next_tactile - _EPS_S:
            self._tactile(wrench[self.config.tactile_hand])
            self._next_tactile += 1.0 / self.config.tactile_rate_hz
        camera = self.config.camera
        if camera is not None and t >= self._next_camera - _EPS_S:
            if not world.body.has_geometry:
                for h in log.hands:
                    world.cable.set_hand_pose(h, world.T_world_tcp(h))
            self.camera_frames.append(world.cable.render(camera.width, camera.height, self._view, self._proj))
            self.camera_times.append(t)
            self._next_camera += 1.0 / camera.rate_hz

    def _tactile(self, wrench_hand_on_cable: np.ndarray) -> None:
        hand = self.config.tactile_hand
        grasp = self.world.cable.grasps.get(hand)
        cable_dir = None if grasp is None else self.world.cable.link_direction(grasp.link)
        R_world_tactile = (self.world.T_world_tcp(hand) @ self.T_tcp_tactile)[:3, :3]
        self.tactile_frames.append(tactile_from_grasp(self.config.tactile, R_world_tactile, cable_dir,
                                                      wrench_hand_on_cable, self.rng))
        self.tactile_times.append(self.world.t)

    # --- streams ------------------------------------------------------------------------------

    def tactile_stream(self) -> Stream:
        return Stream(self.config.tactile_hand, "tactile_image", np.asarray(self.tactile_times),
                      np.stack(self.tactile_frames), self.config.tactile_rate_hz)

    def camera_stream(self) -> Stream | None:
        if not self.camera_frames or self.config.camera is None:
            return None
        return Stream("scene", "camera_rgb", np.asarray(self.camera_times), np.stack(self.camera_frames),
                      self.config.camera.rate_hz)
