"""Typed stage records: what each pipeline stage wrote about an episode, validated on read.

Every episode made by a stage carries one record in ``/metadata`` (attribute ``stage``,
JSON), a pydantic model per stage, so a stage reading its input gets typed fields or a
one-line error naming the file and the field, never a ``KeyError`` deep inside:

- :class:`Recorded`: a demonstration as recorded (generator, seed and scene for simulated
  ones; nothing required for real ones);
- :class:`Synchronised`: resampled onto one clock (``sync``);
- :class:`Teleop`: a teleoperated robot demonstration (the robot, its bases, the scene);
- :class:`Mapped` (``map``) -> :class:`Retimed` (``retime``) -> :class:`Replayed` (``replay``):
  each later record extends the earlier one, so a replayed episode still knows its bases,
  scene and skills.

Matrices are 4x4 row-major lists in metres (rigid; checked on read).
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

import numpy as np
from pydantic import AfterValidator, BaseModel, ConfigDict, Field, TypeAdapter, ValidationError, field_validator

from ..conventions import EVENT_CLASSES, HANDS, Hand
from ..errors import InputError
from ..transforms import check_transform


def _rigid(value: list[list[float]]) -> list[list[float]]:
    try:
        check_transform(value)
    except InputError as exc:
        raise ValueError(exc.message) from None
    return value


Matrix4 = Annotated[list[list[float]], AfterValidator(_rigid)]
Vector3 = Annotated[list[float], Field(min_length=3, max_length=3)]
Finite = Annotated[float, Field(allow_inf_nan=False)]


class _Record(BaseModel):
    model_config = ConfigDict(extra="forbid")


class ClipDoc(_Record):
    x: Finite
    y: Finite
    yaw: Finite


class Scene(_Record):
    """The board layout (see :class:`tacumi_transfer.sim.board.BoardLayout`), m and rad."""

    clips: list[ClipDoc] = Field(min_length=1)
    anchor: Vector3 = [0.0, 0.0, 0.025]
    cable_length: Annotated[float, Field(gt=0, le=10)] = 0.80
    n_links: Annotated[int, Field(ge=2, le=200)] = 20
    cable_radius: Annotated[float, Field(gt=0, le=0.05)] = 0.003
    cable_mass: Annotated[float, Field(gt=0, le=10)] = 0.06
    slot_height: Annotated[float, Field(gt=0, le=1)] = 0.025
    clip_size: Vector3 = [0.02, 0.03, 0.035]


Engine = Literal["pybullet", "mujoco"]
"""The physics engine that simulated an episode (:mod:`tacumi_transfer.sim.engines`)."""


class Recorded(_Record):
    stage: Literal["recorded"] = "recorded"
    generator: str | None = None
    engine: Engine | None = None
    """The simulator that made a synthetic demo; None for a real recording."""
    seed: int | None = None
    scene: Scene | None = None
    source: str | None = None
    """Where the recording came from (a bag, a store), for imported episodes."""


class Synchronised(_Record):
    stage: Literal["synchronised"] = "synchronised"
    rate_hz: Annotated[float, Field(gt=0)]
    method: str
    offsets_s: dict[str, Finite] = {}
    scene: Scene | None = None
    generator: str | None = None
    seed: int | None = None


class Teleop(_Record):
    stage: Literal["teleop"] = "teleop"
    generator: str | None = None
    engine: Engine | None = None
    seed: int | None = None
    scene: Scene | None = None
    robot: str = "panda"
    T_world_base: dict[Hand, Matrix4]


TeleopStage = Teleop


class Mapped(_Record):
    stage: Literal["mapped"] = "mapped"
    source: str
    """The demonstration this was mapped from (path or episode id)."""
    robot: str = "panda"
    scene: Scene | None = None
    T_world_base: dict[Hand, Matrix4]
    rate_hz: Annotated[float, Field(gt=0)] = 60.0
    tracker_latency_s: dict[Hand, Finite] = {}
    smooth_hz: Finite | None = None
    """The low-pass applied to the TCP paths before IK (None: raw tracker paths)."""
    report: dict[str, Any] = {}
    """The mapping's reachability report (see :meth:`tacumi_transfer.mapping.MappingResult.report`)."""


class SkillRecord(_Record):
    class_id: Annotated[int, Field(ge=0, lt=len(EVENT_CLASSES))]
    class_name: str = ""
    demo_start: Finite
    demo_end: Finite
    robot_start: Finite
    robot_end: Finite
    alpha: Finite = 1.0
    """Mean demo seconds per robot second over the skill (1 = the demo's pace)."""
    max_tcp_error_mm: dict[str, Finite] = {}
    stops_at_end: bool = True

    @field_validator("robot_end")
    @classmethod
    def _ordered(cls, value: float, info) -> float:
        start = info.data.get("robot_start")
        if start is not None and value < start:
            raise ValueError("robot_end lies before robot_start")
        return value

    def model_post_init(self, __context) -> None:
        if not self.class_name:
            self.class_name = EVENT_CLASSES[self.class_id]


class Retimed(Mapped):
    stage: Literal["retimed"] = "retimed"  # type: ignore[assignment]  # pydantic's tagged subclass
    mapped: str
    skills: list[SkillRecord]
    speed: str = "demo"
    stop_at_skills: bool = False


class GraspRecord(_Record):
    time: Finite
    arm: Hand
    caught: bool


class EventRecord(_Record):
    """A task event in the replay: grasp (caught or not), release, clip capture (robot time)."""

    kind: Literal["grasp", "release", "clip"]
    hand: Hand
    time: Finite
    ok: bool
    clip: int | None = None
    distance_m: Finite | None = None
    """grasp: how far the nearest cable point was from the TCP."""
    point_tcp_m: tuple[Finite, Finite, Finite] | None = None
    """grasp: where that point lay in the TCP frame (m; x: the closing axis, y: along the pads, z: towards
    the fingertips), so a miss says which way the jaw was off."""


class ContactRecord(_Record):
    """An interval in the replay where the two arms touch (robot time): the arms' volume, absent in the demo."""

    start: Finite
    end: Finite
    max_force_n: Finite
    """Peak total normal force between the arms (N)."""
    links: list[str] = []
    """The touching links (``left/<link name>``)."""


class ReflexRecord(_Record):
    """Where a real Franka's collision reflex would have stopped the replay (robot time): the external
    wrench on the arm's end effector beyond libfranka's collision thresholds (:mod:`tacumi_transfer.replay.reflex`)."""

    time: Finite
    arm: Hand
    quantity: str
    """Which component crossed, e.g. ``force z`` or ``torque x`` (base-frame axes)."""
    value: Finite
    """Its low-passed value (N or Nm)."""
    threshold: Finite


class Replayed(Retimed):
    stage: Literal["replayed"] = "replayed"  # type: ignore[assignment]  # pydantic's tagged subclass
    retimed: str
    physics_rate_hz: Annotated[float, Field(gt=0)]
    solver_iterations: Annotated[int, Field(gt=0)]
    engine: Engine = "pybullet"
    control: str = "position"
    nudge_m: Finite = 0.0
    clips_captured: list[int] = []
    grasps: list[GraspRecord] = []
    events: list[EventRecord] = []
    arm_contacts: list[ContactRecord] = []
    real_time_factor: Finite = 0.0
    faults: list[str] = []
    """Fault injections applied to this replay (tests), e.g. ``drop-grasp:left:2``."""
    reflexes: list[ReflexRecord] = []
    """Franka's collision reflex: the replay stopped at the first (a real arm would have)."""
    perturbation: dict[str, Finite | list[Finite]] = {}
    """An ensemble member's perturbation (``replay --ensemble``): base offsets (m), command jitter (s), seed."""
    trajectory_sha256: str | None = None
    """SHA-256 of the joint path replayed (:func:`tacumi_transfer.replay.api.trajectory_digest`), so
    ``execute --rehearsed`` can tell a rehearsal of this very trajectory; None in replays made before it."""


class TrackingStats(_Record):
    """Commanded minus measured joint positions over an execution (rad)."""

    max_rad: Finite
    rms_rad: Finite
    final_rad: Finite
    per_joint_max_rad: list[Finite]


class Executed(Retimed):
    """A retimed trajectory (or one skill of it) streamed to a Franka through libfranka (``execute``)."""

    stage: Literal["executed"] = "executed"  # type: ignore[assignment]  # pydantic's tagged subclass
    retimed: str
    arm: Hand
    robot_ip: str
    libfranka_version: str
    control: str = "joint_impedance"
    skill: int | None = None
    """The executed skill's index in ``skills`` (None: the whole trajectory)."""
    rehearsed: str | None = None
    """The replay that rehearsed this trajectory in simulation (``execute --rehearsed``); None: not checked."""
    commands_planned: Annotated[int, Field(ge=0)]
    commands_sent: Annotated[int, Field(ge=0)]
    completed: bool
    stop_commands: Annotated[int, Field(ge=0)] = 0
    """Commands of the controlled stop after an interruption: the last ``stop_commands`` samples of the
    recording's streams, at 1 kHz after the ``commands_sent`` plan commands."""
    stopped: str | None = None
    """Why the run ended early: ``interrupted`` (Ctrl-C) or the libfranka error line."""
    samples_skipped: Annotated[int, Field(ge=0)] = 0
    """Plan samples never sent because cycles were lost: each command is the plan's sample at the robot's time
    (libfranka's period summed), so the arm stays on the plan's clock."""
    lead_in_commands: Annotated[int, Field(ge=0)] = 0
    """The first planned commands: the ruckig move from rest where the arm stood into the plan's first state
    (timestamps before the retimed clock's first)."""
    lead_out_commands: Annotated[int, Field(ge=0)] = 0
    """The last planned commands: the ruckig stop from the plan's last state to rest."""
    tracking: TrackingStats | None = None
    lost_cycles: Annotated[int, Field(ge=0)] = 0
    real_time_factor: Finite = 0.0
    run: Annotated[int, Field(ge=1)] = 1
    """This run's number among ``runs`` executions of the same plan (``execute --repeat``), from 1."""
    runs: Annotated[int, Field(ge=1)] = 1


StageRecord = Annotated[Recorded | Synchronised | Teleop | Mapped | Retimed | Replayed | Executed,
                        Field(discriminator="stage")]
_ADAPTER = TypeAdapter(StageRecord)
STAGE_NAMES = ("recorded", "synchronised", "teleop", "mapped", "retimed", "replayed", "executed")


def parse_stage(doc: Any, *, file: str | None = None):
    """The stage record of a metadata document (a dict), or an :class:`InputError` naming the field."""
    if doc is None:
        return None
    try:
        return _ADAPTER.validate_python(doc)
    except ValidationError as exc:
        err = exc.errors()[0]
        loc = ".".join(str(p) for p in err["loc"][1:] if p not in STAGE_NAMES) or "stage"
        raise InputError(f"invalid stage record field {loc}: {err['msg']}", file=file,
                         stream="metadata/stage") from None


def read_scene_file(path) -> Scene:
    """A board layout YAML (``--scene``: clips, anchor, cable), validated as a :class:`Scene`."""
    from pathlib import Path

    import yaml

    try:
        doc = yaml.safe_load(Path(path).read_text())
        return Scene.model_validate(doc)
    except (OSError, UnicodeDecodeError, yaml.YAMLError, RecursionError) as exc:
        raise InputError(f"cannot read the scene description: {str(exc).splitlines()[0]}", file=str(path)) from None
    except ValidationError as exc:
        err = exc.errors()[0]
        raise InputError(f"invalid scene field {'.'.join(str(p) for p in err['loc']) or '(root)'}: {err['msg']}",
                         file=str(path)) from None


STAGE_HINTS: dict[type[BaseModel], str] = {Mapped: "run `tacumi-transfer map` first",
                                           Retimed: "run `tacumi-transfer retime` first",
                                           Replayed: "run `tacumi-transfer replay` first"}


def require_stage(record, kind: type[BaseModel], *, file: str | None = None, exact: bool = True):
    """``record`` if it is a ``kind`` record (exactly, or a subclass with ``exact=False``), else a one-line error."""
    ok = type(record) is kind if exact else isinstance(record, kind)
    if not ok:
        name = kind.model_fields["stage"].default
        found = "no stage record" if record is None else f"a {record.stage!r} episode"
        hint = STAGE_HINTS.get(kind, "")
        raise InputError(f"not a {name} episode ({found}{'; ' + hint if hint else ''})", file=file)
    return record


def base_poses(record) -> dict[str, np.ndarray]:
    """``{arm: T_world_base}`` arrays of a robot stage record."""
    return {arm: np.asarray(T, dtype=float) for arm, T in record.T_world_base.items()}


__all__ = [
    "ClipDoc",
    "ContactRecord",
    "EventRecord",
    "Executed",
    "TrackingStats",
    "GraspRecord",
    "HANDS",
    "Mapped",
    "Matrix4",
    "Recorded",
    "Replayed",
    "Retimed",
    "Scene",
    "SkillRecord",
    "StageRecord",
    "Synchronised",
    "Teleop",
    "base_poses",
    "parse_stage",
    "read_scene_file",
    "require_stage",
]
