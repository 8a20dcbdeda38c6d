"""The cable-mounting task world: board, clips and cable, with the task's grasp and clip rules.

One world serves the handheld demo, the teleoperated robot and the replaying robot; only
the :class:`~tacumi_transfer.sim.embodiment.Embodiment` changes. The rules are the
world's (:class:`TaskRules`), so a demo and its replay obey the same rules by construction:

- **grasp**: a closing jaw catches the cable where it passes between the open finger pads
  (:class:`~tacumi_transfer.robots.gripper.JawGeometry`, from the gripper's URDF: up to 37 mm
  off-centre along the closing axis x, within the pads' 25 mm width along y and from 45 mm behind
  to 15 mm beyond the TCP along z), at its point there nearest the TCP. Two point constraints then tie it to the
  embodiment's holder body, whose link frame is the TCP; the held points keep their place
  relative to the TCP, or, with ``jaw_centering_s``, are drawn onto the jaw's centre plane as
  parallel pads would. Anywhere else the jaw closes on nothing. (A sphere around the TCP, the
  rule before, missed a cable 16 mm off along x that real pads push to the centre, and caught
  one running along x 14 mm beside the pads, which close past it.);
- **clip**: clip ``k`` captures the cable held by the ``clip_hand`` jaw when that jaw's TCP
  comes within ``clip_capture_m`` of the clip's slot (the held point is pinned at the
  slot). A radius on the held point itself would fire millimetres early, since a jaw may
  hold the cable off its TCP (along y and z), and the clip and the pressing jaw then fight.

Every grasp, release and clip capture is logged as a :class:`TaskEvent` with its time.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from ..conventions import DEFAULT_PHYSICS_RATE_HZ, DEFAULT_SOLVER_ITERATIONS
from ..robots.gripper import JawGeometry, default_jaw
from .board import BoardLayout
from .embodiment import Embodiment
from .engines import check_engine
from .scene import CableWorld

if TYPE_CHECKING:
    from .mujoco_scene import MujocoCableWorld


@dataclass(frozen=True)
class TaskRules:
    jaw: JawGeometry = field(default_factory=default_jaw)
    """Where a closing jaw catches the cable (TCP frame); every embodiment carries the TacUMI gripper."""
    clip_capture_m: float = 0.002
    clip_hand: str = "left"
    jaw_centering_s: float = 0.15
    """A closing parallel jaw pulls the caught cable onto its centre plane over this time (the pads close
    along the TCP's x), so a cable caught off-centre is held as one caught centrally; 0: the cable stays
    where it was caught (a jaw that closes around it without touching it first)."""


@dataclass(frozen=True)
class TaskEvent:
    kind: str
    """``grasp``, ``release`` or ``clip``."""
    hand: str
    time: float
    """World time (s) at which it happened."""
    ok: bool
    """grasp: the jaw caught the cable; release: it held the cable; clip: captured."""
    clip: int | None = None
    link: int | None = None
    fraction: float | None = None
    distance_m: float | None = None
    """grasp: distance from the TCP to the nearest cable point."""
    point_tcp_m: tuple[float, float, float] | None = None
    """grasp: that point in the TCP frame (x: the closing axis, y: along the pads, z: towards the fingertips)."""


class TaskWorld:
    """The task world of ``layout`` driven by ``embodiment`` (see module docstring)."""

    def __init__(self, layout: BoardLayout, embodiment: Embodiment, *, rules: TaskRules = TaskRules(),
                 physics_rate_hz: float = DEFAULT_PHYSICS_RATE_HZ,
                 solver_iterations: int = DEFAULT_SOLVER_ITERATIONS, engine: str = "pybullet") -> None:
        self.rules = rules
        self.dt = 1.0 / physics_rate_hz
        self.physics_rate_hz = physics_rate_hz
        self.engine = check_engine(engine)
        self.cable: CableWorld | MujocoCableWorld
        self.body = embodiment
        if engine == "pybullet":
            self.cable = CableWorld(layout, time_step=self.dt, solver_iterations=solver_iterations)
            embodiment.attach(self.cable)
        else:
            from .mujoco_scene import MujocoCableWorld

            cable = MujocoCableWorld(layout, time_step=self.dt, solver_iterations=solver_iterations)
            embodiment.attach(cable)
            cable.finalize()  # a MuJoCo model is compiled once every body is in it
            self.cable = cable
        embodiment.bind()
        self.t = 0.0
        self.steps = 0
        self.events: list[TaskEvent] = []
        self.clipped: dict[int, float] = {}
        """Captured clips and their capture times."""

    @property
    def layout(self) -> BoardLayout:
        return self.cable.layout

    # --- the rules ----------------------------------------------------------------------------

    def close_jaw(self, hand: str) -> bool:
        """Close ``hand``'s jaw; True when it caught the cable (grasp rule)."""
        T = self.body.T_world_tcp(hand)
        link, fraction, distance = self.cable.nearest_cable_point(T[:3, 3])
        point_tcp = T[:3, :3].T @ (self.cable.link_point(link, fraction) - T[:3, 3])
        # The nearest point first: where it lies between the pads it is the catch point (the same numbers as
        # the nearest-point rule gave); only a cable whose nearest point is beside them needs the clipping.
        caught = (link, fraction) if self.rules.jaw.catches(point_tcp, self.layout.cable_radius) else (
            self.rules.jaw.catch_point((self.cable.cable_points() - T[:3, 3]) @ T[:3, :3], self.layout.cable_radius))
        ok = caught is not None
        if caught is not None:
            link, fraction = caught  # the polyline's segment j is link j
            self.cable.grasp(hand, link, fraction, T, holder=self.body.holder(hand),
                             center_steps=int(round(self.rules.jaw_centering_s / self.dt)))
        self.events.append(TaskEvent("grasp", hand, self.t, ok, link=link, fraction=fraction, distance_m=distance,
                                     point_tcp_m=(float(point_tcp[0]), float(point_tcp[1]), float(point_tcp[2]))))
        return ok

    def open_jaw(self, hand: str) -> None:
        held = self.cable.is_grasped(hand)
        self.cable.release(hand)
        self.events.append(TaskEvent("release", hand, self.t, held))

    def _capture_clips(self) -> None:
        hand = self.rules.clip_hand
        grasp = self.cable.grasps.get(hand)
        if grasp is None:
            return
        tcp = self.body.T_world_tcp(hand)[:3, 3]
        for k, clip in enumerate(self.layout.clips):
            if k in self.clipped:
                continue
            if np.linalg.norm(tcp - clip.slot_point(self.layout.slot_height)) < self.rules.clip_capture_m:
                self.cable.clip(k, grasp.link, grasp.fraction)
                self.clipped[k] = self.t
                self.events.append(TaskEvent("clip", hand, self.t, True, clip=k, link=grasp.link,
                                             fraction=grasp.fraction))

    # --- stepping -----------------------------------------------------------------------------

    def step(self, command: dict) -> None:
        """One physics step under ``command`` (the embodiment's), then the clip rule."""
        self.body.apply(command)
        self.cable.close_jaws()
        self.cable.step()
        self.body.settle()
        self.t += self.dt
        self.steps += 1
        self._capture_clips()

    # --- state --------------------------------------------------------------------------------

    def T_world_tcp(self, hand: str) -> np.ndarray:
        return self.body.T_world_tcp(hand)

    def is_grasped(self, hand: str) -> bool:
        return self.cable.is_grasped(hand)

    def grasp_wrench_world(self, hand: str) -> np.ndarray:
        """``[f, tau]`` (N, Nm; world axes, torque about the TCP) ``hand`` applies to the cable; zeros when open."""
        if not self.cable.is_grasped(hand):
            return np.zeros(6)
        return self.cable.grasp_wrench_world(hand, self.body.T_world_tcp(hand))

    def close(self) -> None:
        self.cable.close()

    def __enter__(self) -> TaskWorld:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
