"""The cable-mounting task as an operator performs it, in any embodiment of the task world.

Two hands as in the seed paper: the right one (F/T + tracker) holds the cable's free end
and guides it; the left one (tactile + tracker) grasps the cable, tensions it against the
right hand, positions it over each clip, presses it in with a twist, and releases it. The
operator plans minimum-jerk moves with tremor, hesitation and a per-demo speed
(:mod:`.motion`); the embodiment turns the planned TCP poses into motion
(:class:`~tacumi_transfer.sim.hands.HumanHands` or
:class:`~tacumi_transfer.sim.franka.TeleoperatedFrankaPair`); the world's rules decide
what a jaw catches and when a clip captures (:mod:`.world`); the recorder samples the
sensors after every step (:mod:`.recorder`).

The operator's arm yields when the cable pulls on the right hand harder than
``max_tension_n`` (admittance, as a human does): the felt force is smoothed over about
40 ms (so it ignores solver chatter) and the right hand gives way along it, returning
slowly once the pull eases.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..conventions import HANDS, TRIGGER_EVENTS
from .motion import HandTrajectory, Tremor, look_down_pose
from .recorder import SensorRecorder
from .world import TaskWorld

PULL, LOCK, RELEASE = (TRIGGER_EVENTS.index(n) for n in ("pull", "lock", "release"))
OPEN_WIDTH, CLOSED_WIDTH = 0.08, 0.006
PHASES = ("idle", "reach", "grasp", "tension", "insert", "twist", "release", "retreat")
MAX_PRESS_RETRIES = 2
"""An operator who sees the cable not click into the clip presses again, at most this often."""


@dataclass(frozen=True)
class OperatorConfig:
    """The operator's pace and manner (the handheld defaults; the teleoperator is slower)."""

    taut_ratio: tuple[float, float] = (0.996, 0.999)
    """Hand separation as a fraction of the held cable length in the tension phase."""
    max_tension_n: float = 6.0
    """Above this the operator's arm yields (admittance), as a human would."""
    arm_stiffness_n_per_m: float = 300.0
    speed_range: tuple[float, float] = (1.1, 1.45)
    pause_scale: float = 1.0
    """Multiplies the operator's pauses (looking at the next clip, hesitating, dwelling after a
    trigger); ``speed_range`` scales the moves. The teleoperator is slower at both."""
    hesitation_probability: float = 0.5


def home_tcp_poses() -> dict[str, np.ndarray]:
    """Where each hand's TCP starts and ends a demonstration (world frame)."""
    return {"left": look_down_pose(np.array([0.30, 0.24, 0.16]), 0.0),
            "right": look_down_pose(np.array([0.86, -0.14, 0.16]), 0.0)}


@dataclass
class ScriptLog:
    """Per physics step, what only the script knows: its phase and the right arm's yield offset."""

    phase: list = field(default_factory=list)
    offset: list = field(default_factory=list)


class TaskScript:
    """Runs the cable-mounting task in ``world`` (see module docstring)."""

    def __init__(self, rng: np.random.Generator, world: TaskWorld, recorder: SensorRecorder,
                 operator: OperatorConfig = OperatorConfig()) -> None:
        self.rng, self.world, self.recorder, self.cfg = rng, world, recorder, operator
        self.layout = world.layout
        self.cable = world.cable
        self.dt = world.dt
        self.speed = rng.uniform(*operator.speed_range)
        home = home_tcp_poses()
        self.traj = {h: HandTrajectory(home[h]) for h in HANDS}
        self.tremor = self.sample_tremor()
        self.phase = "idle"
        self.log = ScriptLog()
        self.offset_right = np.zeros(3)
        self.felt_right = np.zeros(3)
        self.triggers: list[tuple[float, float, int]] = []
        self.width_events = {h: [(0.0, OPEN_WIDTH)] for h in HANDS}
        self.left_releases: list[float] = []

    def sample_tremor(self) -> dict[str, Tremor]:
        """The hands' physiological tremor (8-12 Hz, sub-millimetre)."""
        return {h: Tremor.sample(self.rng) for h in HANDS}

    @property
    def t(self) -> float:
        return self.world.t

    # --- hand poses ---------------------------------------------------------------------------

    def planned_pose(self, hand: str, t: np.ndarray) -> np.ndarray:
        t = np.atleast_1d(t)
        return self.tremor[hand].apply(self.traj[hand].sample(t), t)

    # --- stepping -----------------------------------------------------------------------------

    def advance(self, duration: float) -> None:
        t_end = self.t + duration
        n = int(np.ceil((t_end - self.t) / self.dt - 1e-9))
        if n <= 0:
            return
        # The moves covering this stretch are known: sample both hands for all its steps at once.
        # Targets are where the hands are at the end of each step.
        t = self.t + self.dt * np.arange(1, n + 1)
        planned = {h: self.planned_pose(h, t) for h in HANDS}
        for i in range(n):
            self._step({h: planned[h][i] for h in HANDS})

    def _step(self, planned: dict[str, np.ndarray]) -> None:
        cfg = self.cfg
        poses = {h: planned[h].copy() for h in HANDS}
        poses["right"][:3, 3] += self.offset_right
        self.world.step(poses)
        self.recorder.record()
        wrench_right = self.recorder.physics.wrench["right"][-1]
        self.felt_right += 0.1 * (wrench_right[:3] - self.felt_right)
        f = np.linalg.norm(self.felt_right)
        if f > cfg.max_tension_n:
            pull = -self.felt_right / f  # the cable pulls the hand this way
            self.offset_right += 0.02 * (f - cfg.max_tension_n) / cfg.arm_stiffness_n_per_m * pull
        else:
            self.offset_right *= 0.995
        self.log.phase.append(self.phase)
        self.log.offset.append(self.offset_right.copy())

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

    def cable_target(self, s: float) -> tuple[np.ndarray, float]:
        """Position and heading (yaw) of the cable at arclength ``s`` from the anchor."""
        link, frac = self.cable.link_at_arclength(s)
        p = self.cable.link_point(link, frac)
        d = self.cable.link_direction(link)
        return p, float(np.arctan2(d[1], d[0]))

    def right_grasp_end(self) -> None:
        s_end = self.layout.cable_length - 0.03
        p, yaw = self.cable_target(s_end)
        above = look_down_pose(p + [0, 0, 0.06], yaw, tuple(self.rng.normal(0, 0.05, 2)))
        self.move({"right": above}, self.dur(1.6))
        self.maybe_hesitate()
        self.move({"right": look_down_pose(p, yaw, tuple(self.rng.normal(0, 0.03, 2)))}, self.dur(0.9))
        pull = self.rng.uniform(0.3, 0.45)
        self.triggers.append((self.t, self.t + pull, PULL))
        self.set_width("right", True, pull)
        self.advance(pull)
        self.world.close_jaw("right")
        self.triggers.append((self.t, self.t + 0.05, LOCK))
        self.advance(0.05 + self.rng.uniform(0.2, 0.4) * self.cfg.pause_scale)  # lock, then the operator dwells
        self.s_right = s_end

    def right_release(self) -> None:
        self.triggers.append((self.t, self.t + 0.1, RELEASE))
        self.world.open_jaw("right")
        self.set_width("right", False, 0.1)
        self.advance(0.1 + self.rng.uniform(0.2, 0.4) * self.cfg.pause_scale)  # release, then the operator dwells

    def clip_cycle(self, k: int) -> None:
        lay, rng = self.layout, self.rng
        clip = lay.clips[k]
        slot = clip.slot_point(lay.slot_height)
        s_clip = lay.arclength_at_clip(k) + 0.012 * (k + 1)
        p, yaw = self.cable_target(s_clip)
        self.pause(rng.uniform(0.8, 2.0))  # the operator looks at the next clip
        # Reach over the cable, then down onto it.
        self.phase = "reach"
        self.move({"left": look_down_pose(p + [0, 0, 0.07], yaw, tuple(rng.normal(0, 0.05, 2)))}, self.dur(1.9))
        self.maybe_hesitate()
        self.move({"left": look_down_pose(p, yaw, tuple(rng.normal(0, 0.03, 2)))}, self.dur(0.9))
        self.set_width("left", True, 0.3)
        self.advance(0.3)
        self.world.close_jaw("left")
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
        right_yaw = float(np.arctan2(direction[1], direction[0]))
        self.move({"left": look_down_pose(left_target, yaw_clip), "right": look_down_pose(right_pos, right_yaw)},
                  self.dur(2.4))
        self.advance(self.dur(1.8))
        # Insert: press the held point into the slot (the clip captures it there, the world's rule);
        # the right hand gives a little slack as the left presses the cable in.
        self.phase = "insert"
        slack_pos = left_target + direction * held * 0.975
        self.move({"left": look_down_pose(slot, yaw_clip), "right": look_down_pose(slack_pos, right_yaw)},
                  self.dur(0.8))
        for _ in range(MAX_PRESS_RETRIES):
            if k in self.world.clipped or not self.world.is_grasped("left"):
                break
            # It did not click in: lift a little and press again.
            self.move({"left": look_down_pose(slot + [0, 0, 0.01], yaw_clip)}, self.dur(0.4))
            self.move({"left": look_down_pose(slot, yaw_clip)}, self.dur(0.5))
        # Twist it home: rotate about the approach axis and back.
        self.phase = "twist"
        angle = np.radians(rng.uniform(20, 30)) * rng.choice([-1, 1])
        self.move({"left": look_down_pose(slot, yaw_clip + angle)}, self.dur(0.7))
        self.move({"left": look_down_pose(slot, yaw_clip)}, self.dur(0.6))
        # Open and retreat.
        self.phase = "release"
        self.world.open_jaw("left")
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
