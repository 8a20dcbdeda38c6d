"""A robot cell: two simulated Pandas with TacUMI grippers in the cable-mounting world.

Shared by the replay of retimed demonstrations and by the teleoperation-domain
generator. The cell owns the physics; callers command joint targets each step
and decide when a gripper closes or opens. What the robot's sensors see is
logged per physics step by :class:`CellLog`.

- Grasps tie the cable to the gripper's ``tcp`` link (two point constraints, as
  the handheld grasps), so the cable force flows through the arm and shows in
  the wrist F/T joint. A gripper closes on the nearest cable point within
  ``grasp_capture_m`` of its TCP, or on nothing.
- A clip captures the cable when the left jaw, holding it, presses it home:
  its TCP within ``clip_capture_m`` of the clip's slot (the handheld script
  clips when its insert ends with the TCP at the slot). The held point itself
  sits wherever the jaw caught the cable, up to ``grasp_capture_m`` from the
  TCP, so a radius on the held point either fires millimetres early (the clip
  then pins the cable short of where the jaw goes on pressing it, and the two
  fight) or never.
- Robot-scene and robot-cable collisions are filtered out, as the handheld
  generator models no hand geometry: the wrist F/T sees the cable through the
  grasp and nothing else. The arms still collide with each other.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..episode.model import Stream
from ..mapping.panda import load_panda
from ..sim.board import BoardLayout
from ..sim.scene import CableWorld
from ..transforms import xyzquat_from_matrix
from .robot import SimFranka

ARMS = ("left", "right")


@dataclass(frozen=True)
class CellConfig:
    physics_rate_hz: float = 240.0
    """Physics (= control) rate. 240 Hz is the rate the handheld demos were simulated at; 1000 Hz
    runs the 1 kHz retimed trajectory sample by sample at about a quarter of the speed."""
    solver_iterations: int = 30
    grasp_capture_m: float = 0.015
    clip_capture_m: float = 0.002


@dataclass
class CellLog:
    """Per physics step: robot time, joint states, raw wrist F/T and grasp state (poses follow from ``q``)."""

    time: list = field(default_factory=list)
    q: dict = field(default_factory=lambda: {a: [] for a in ARMS})
    dq: dict = field(default_factory=lambda: {a: [] for a in ARMS})
    tau: dict = field(default_factory=lambda: {a: [] for a in ARMS})
    ft_wrench: dict = field(default_factory=lambda: {a: [] for a in ARMS})
    grasped: dict = field(default_factory=lambda: {a: [] for a in ARMS})

    def arrays(self, key: str, arm: str) -> np.ndarray:
        return np.asarray(getattr(self, key)[arm])

    def robot_streams(self, arm: str, rate_hz: float) -> list[Stream]:
        """The arm's recorded streams: joint states and torques, wrist F/T, and ``flange_pose``/``tcp_pose``
        (``T_base_*`` from Pinocchio forward kinematics of the measured joints, one pass per sample)."""
        import pinocchio as pin

        model = load_panda()
        t, q = np.asarray(self.time), self.arrays("q", arm)
        T_flange, T_tcp = np.empty((len(q), 4, 4)), np.empty((len(q), 4, 4))
        for i, qi in enumerate(q):
            pin.framesForwardKinematics(model.model, model.data, qi)
            T_flange[i] = model.data.oMf[model.flange_id].homogeneous
            T_tcp[i] = model.data.oMf[model.tcp_id].homogeneous
        return [Stream(arm, "joint_position", t, q, rate_hz),
                Stream(arm, "joint_velocity", t, self.arrays("dq", arm), rate_hz),
                Stream(arm, "joint_torque", t, self.arrays("tau", arm), rate_hz),
                Stream(arm, "ft_wrench", t, self.arrays("ft_wrench", arm), rate_hz),
                Stream(arm, "flange_pose", t, xyzquat_from_matrix(T_flange), rate_hz),
                Stream(arm, "tcp_pose", t, xyzquat_from_matrix(T_tcp), rate_hz)]


class RobotCell:
    """Two Pandas (bases ``T_world_base``) starting at ``q0`` in the world of ``layout``."""

    def __init__(self, layout: BoardLayout, T_world_base: dict[str, np.ndarray], q0: dict[str, np.ndarray],
                 config: CellConfig = CellConfig()) -> None:
        self.config = config
        self.dt = 1.0 / config.physics_rate_hz
        self.world = CableWorld(layout, time_step=self.dt, solver_iterations=config.solver_iterations)
        bc = self.world.bc
        self.robots = {a: SimFranka.load(bc, np.asarray(T_world_base[a]), np.asarray(q0[a])) for a in ARMS}
        scene = [(self.world.cable, range(-1, layout.n_links)), (self.world.board, [-1])]
        scene += [(c, (-1, 0, 1)) for c in self.world.clip_bodies]
        for robot in self.robots.values():
            for link in range(-1, bc.getNumJoints(robot.body)):
                for body, body_links in scene:
                    for body_link in body_links:
                        bc.setCollisionFilterPair(robot.body, body, link, body_link, 0)
        self.clipped: set[int] = set()
        self.t = 0.0
        self.log = CellLog()

    # --- grippers and clips -------------------------------------------------------------------

    def T_world_tcp(self, arm: str) -> np.ndarray:
        return self.robots[arm].T_world_link("tcp")

    def close_gripper(self, arm: str) -> bool:
        """Close ``arm``'s jaw; True when it caught the cable."""
        robot = self.robots[arm]
        T = self.T_world_tcp(arm)
        link, fraction, distance = self.world.nearest_cable_point(T[:3, 3])
        if distance > self.config.grasp_capture_m:
            return False
        self.world.grasp(arm, link, fraction, T, holder=(robot.body, robot.link_index["tcp"]))
        return True

    def open_gripper(self, arm: str) -> None:
        self.world.release(arm)

    def capture_clips(self) -> list[int]:
        """Clips that caught the left-held cable this step (see module docstring)."""
        grasp = self.world.grasps.get("left")
        if grasp is None:
            return []
        tcp = self.T_world_tcp("left")[:3, 3]
        caught = []
        for k, clip in enumerate(self.world.layout.clips):
            if k in self.clipped:
                continue
            if np.linalg.norm(tcp - clip.slot_point(self.world.layout.slot_height)) < self.config.clip_capture_m:
                self.world.clip(k, grasp.link, grasp.fraction)
                self.clipped.add(k)
                caught.append(k)
        return caught

    # --- stepping -----------------------------------------------------------------------------

    def step(self, targets: dict[str, tuple[np.ndarray, np.ndarray]]) -> None:
        """Command ``(q, dq)`` per arm, step the physics once, log the sensors."""
        for arm, (q, dq) in targets.items():
            self.robots[arm].command(q, dq)
        self.world.step()
        self.t += self.dt
        self.capture_clips()
        log = self.log
        log.time.append(self.t)
        for arm, robot in self.robots.items():
            q, dq, tau = robot.joint_state()
            log.q[arm].append(q)
            log.dq[arm].append(dq)
            log.tau[arm].append(tau)
            # The sensor reads what the tool puts on the flange: the opposite of PyBullet's reaction.
            log.ft_wrench[arm].append(-robot.ft_reaction())
            log.grasped[arm].append(self.world.is_grasped(arm))

    def grasp_wrench_world(self, arm: str) -> np.ndarray:
        """``[f, tau]`` the arm's jaw applies to the cable (world axes, about its TCP); zeros when open."""
        if not self.world.is_grasped(arm):
            return np.zeros(6)
        return self.world.grasp_wrench_world(arm, self.T_world_tcp(arm))

    def close(self) -> None:
        self.world.close()

    def __enter__(self) -> "RobotCell":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
