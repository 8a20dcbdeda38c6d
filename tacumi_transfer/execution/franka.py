"""Stream a retimed trajectory to a Franka through libfranka, after a pre-flight that refuses before any motion.

The path from ``retime`` to the arm (``execute``):

1. **Plan** (:func:`plan_from_retimed`): one arm's 1 kHz joint positions from a ``Retimed`` episode,
   the whole trajectory or one skill ``[robot_start, robot_end]`` of its stage record.
2. **Pre-flight** (:func:`preflight`), each a one-line refusal before a command is sent:
   the trajectory's robot model must be the connected robot's (libfranka >= 0.10 talks only to an
   FR3; a Panda needs libfranka < 0.10, which the PyPI bindings do not offer); the joint path must
   lie within that robot's limits by finite differences at 1 ms (position, velocity, acceleration,
   jerk: neither libfranka's ``writeOnce`` nor a simulator rejects a step beyond them, the real
   controller answers with a reflex); the measured start posture must lie within
   ``start_tolerance_rad`` of the trajectory's first sample on every joint.
   **Junctions** (:func:`join_to_arm`): a ruckig lead-in from rest where the arm stands into the
   plan's first state (position, velocity, acceleration: a skill cut from a whole trajectory
   starts moving), and a ruckig stop where the plan ends moving, so every motion starts and ends
   at rest where the arm really is; the limits are checked on the commands as sent, junctions
   included.
3. **Stream** (:func:`execute`): joint positions in libfranka's joint-impedance mode, one per
   control cycle (``readOnce`` blocks until the robot's next state, so the loop runs at the robot's
   1 kHz), each the plan's sample at the robot's time (libfranka's reported periods summed: after
   lost cycles the command skips ahead with the arm); the last command carries ``motion_finished``.
   Recorded each cycle, stamped by the robot's clock (``RobotState.time``: a stall shows as a gap):
   q, dq, q_d, tau_J, both external wrench estimates (``O_F_ext_hat_K``, ``K_F_ext_hat_K``), the
   command sent, the tracking error (command minus q) and the control period libfranka reports
   (> 1 ms: lost cycles). The episode's platform is ``robot`` unless the address is loopback
   (franky-sim: ``sim``).
4. **Stop**: Ctrl-C brings the arm to rest from the last command's velocity and acceleration
   along a jerk-limited ruckig stop (:func:`stop_commands`; holding the last posture while moving
   is a velocity step), ends the motion with ``motion_finished`` and keeps the recording, the stop's
   cycles included (its last ``stop_commands`` samples: that is where the arm really comes to rest); a
   libfranka error (reflex, network) ends the run with one line, the recording up to it kept
   (:class:`ExecutionStopped` carries it).

5. **Repeat** (:func:`execute_repeated`, ``execute --repeat K``): K runs of one plan, the arm brought back to
   the plan's start between them by a pre-flighted ruckig move (:func:`return_to_start`: refused where it
   would self-collide or take the flange lower than the run does), each run's record numbered (``run`` of
   ``runs``): the robot's own repeatability, the robot ensemble a verdict on hardware tests.

The robot side talks through :class:`FrankaClient`; :class:`PylibfrankaClient` is libfranka's
official Python binding (``[franka]`` extra). A test can give another client.
"""

from __future__ import annotations

import signal
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, replace
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from .._atomic import deferred_sigint
from ..conventions import START_TOLERANCE_RAD
from ..episode.checks import load_stream
from ..episode.io import EpisodeSource, open_source, source_name
from ..episode.model import Episode, EpisodeMetadata, Stream
from ..episode.stages import Executed, Retimed, TrackingStats, require_stage
from ..errors import InputError, describe
from ..retiming.api import check_limits
from ..robots import JointLimits, RobotModel, load_robot

DT = 1e-3
LIMIT_TOLERANCE = 1e-6
"""Finite-difference ratios up to ``1 + LIMIT_TOLERANCE`` pass (the retimer holds limits to ~1e-10)."""


@dataclass
class ExecutionPlan:
    """One arm's joint trajectory at 1 kHz: ``t`` (N,) s on the retimed clock, ``q`` (N, dof) rad."""

    source: str
    arm: str
    robot: str
    t: np.ndarray
    q: np.ndarray
    record: Retimed
    skill: int | None = None
    lead_in: int = 0
    """The first ``lead_in`` commands bring the arm from rest where it stands into the plan's first state
    (:func:`join_to_arm`); their ``t`` lies before the retimed clock's."""
    lead_out: int = 0
    """The last ``lead_out`` commands bring the arm from the plan's last state to rest."""
    demo_time: np.ndarray | None = None
    """(N,) the demo time of each command (the retimed file's time map; held through the junction moves), so the
    recording lies on the demo's clock as a replay does; None: not known."""
    rehearsed: str | None = None
    """The replay that rehearsed this trajectory cleanly in simulation (``execute --rehearsed``; checked by
    :func:`tacumi_transfer.pipeline.checks.check_rehearsal`), recorded with the execution."""


STOP_SIGNALS = (signal.SIGTERM, signal.SIGHUP)
"""Besides Ctrl-C, what ends a session (``timeout``, ``kill``, a dropped ssh connection): each stops the arm the
same controlled way, then the partial recording is written."""


class InterruptedExecution(KeyboardInterrupt):
    """Ctrl-C (or SIGTERM/SIGHUP) during an execution, after the arm was stopped: ``result`` holds what was sent
    and recorded, ``signum`` the signal."""

    def __init__(self, result: Any, signum: int = signal.SIGINT) -> None:
        super().__init__()
        self.result = result
        self.signum = int(signum)


def plan_from_retimed(source: EpisodeSource, arm: str, *, skill: int | None = None) -> ExecutionPlan:
    """The plan for ``arm`` (``left``/``right``) of a retimed episode, optionally one skill of it."""
    path = source_name(source)
    if arm not in ("left", "right"):
        raise InputError(f"--arm must be left or right, got {arm!r}")
    with open_source(source) as ep:
        record = require_stage(ep.metadata.stage, Retimed, file=path)
        t, q = load_stream(ep, f"{arm}/joint_position")
        demo_time = None
        if ep.has_stream("right/demo_time"):  # the retimed file's one time map, on the joint paths' clock
            t_map, demo_time = load_stream(ep, "right/demo_time")
            if len(t_map) != len(t):
                raise InputError("the time map is not on the joint path's clock", file=path, stream="right/demo_time")
    model = load_robot(record.robot)
    model.check_dof(q, file=path, stream=f"{arm}/joint_position")
    if skill is not None:
        if not 0 <= skill < len(record.skills):
            raise InputError(f"--skill {skill} is out of range: the trajectory has {len(record.skills)} skills "
                             f"(0-{len(record.skills) - 1})", file=path)
        s = record.skills[skill]
        keep = (t >= s.robot_start - 1e-9) & (t <= s.robot_end + 1e-9)
        if keep.sum() < 2:
            raise InputError(f"skill {skill} spans fewer than two samples", file=path)
        t, q = t[keep], q[keep]
        demo_time = None if demo_time is None else demo_time[keep]
    return ExecutionPlan(path, arm, record.robot, np.asarray(t, float), np.asarray(q, float), record, skill,
                         demo_time=demo_time)


@dataclass
class RobotInfo:
    """What the connected robot reports before motion."""

    robot_type: str
    """The robot libfranka talks to (``fr3`` for libfranka >= 0.10)."""
    libfranka_version: str
    q: np.ndarray


REST_TOLERANCE_RAD_S = 1e-3
"""A plan starting or ending slower than this on every joint (by 1-ms differences) starts or ends at rest."""


def _end_state(q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(q, dq, ddq)`` of the first row of ``q`` (4+, dof), by second-order forward differences at 1 ms (rows in
    reverse time give the last sample's state with ``dq`` negated)."""
    dq = (-3 * q[0] + 4 * q[1] - q[2]) / (2 * DT)
    ddq = (2 * q[0] - 5 * q[1] + 4 * q[2] - q[3]) / DT ** 2
    return q[0], dq, ddq


def join_to_arm(plan: ExecutionPlan, q_measured: np.ndarray, limits: JointLimits) -> ExecutionPlan:
    """``plan`` with the moves that join it to the arm: a lead-in from rest at ``q_measured`` into the plan's first
    state where the arm stands elsewhere or the plan starts moving (a skill cut from a whole trajectory), and a
    stop to rest where the plan ends moving (:func:`~tacumi_transfer.retiming.guard.move_from_rest`,
    :func:`~tacumi_transfer.retiming.guard.stop_from`: ruckig, jerk-limited). Without them, a skill that starts at
    0.72 rad/s was commanded from rest in one 1-ms step (72x the acceleration limit) and ended with
    ``motion_finished`` while the arm still moved; a 0.04 rad start gap became a 40 rad/s first step."""
    from ..retiming.guard import move_from_rest, stop_from

    q = plan.q
    if len(q) < 4:
        raise InputError(f"the {plan.arm} arm's plan has {len(q)} samples; a motion needs at least 4",
                         file=plan.source)
    q0, dq0, ddq0 = _end_state(q)
    q1, dq1_back, ddq1 = _end_state(q[::-1])
    dq1 = -dq1_back  # read backwards: the velocity changes sign, the acceleration does not
    moving_start = np.abs(dq0).max() > REST_TOLERANCE_RAD_S
    gap = np.abs(np.asarray(q_measured, float) - q0).max() > 1e-6
    lead_in = (move_from_rest(limits, np.asarray(q_measured, float), q0, dq0, ddq0, DT)[:-1]
               if moving_start or gap else np.zeros((0, q.shape[1])))
    lead_out = stop_from(limits, q1, dq1, ddq1, DT) if np.abs(dq1).max() > REST_TOLERANCE_RAD_S else \
        np.zeros((0, q.shape[1]))
    t = np.concatenate([plan.t[0] - DT * np.arange(len(lead_in), 0, -1), plan.t,
                        plan.t[-1] + DT * np.arange(1, len(lead_out) + 1)])
    demo_time = None if plan.demo_time is None else np.concatenate(
        [np.full(len(lead_in), plan.demo_time[0]), plan.demo_time, np.full(len(lead_out), plan.demo_time[-1])])
    return replace(plan, t=t, q=np.vstack([lead_in, q, lead_out]), lead_in=len(lead_in), lead_out=len(lead_out),
                   demo_time=demo_time)


def preflight(plan: ExecutionPlan, robot: RobotInfo, *,
              start_tolerance_rad: float = START_TOLERANCE_RAD) -> RobotModel:
    """Refuse, in one line, a plan the connected robot must not run; returns the plan's robot model."""
    return prepare(plan, robot, start_tolerance_rad=start_tolerance_rad)[0]


def prepare(plan: ExecutionPlan, robot: RobotInfo, *,
            start_tolerance_rad: float = START_TOLERANCE_RAD) -> tuple[RobotModel, ExecutionPlan]:
    """The pre-flight: refuse, in one line, a plan the connected robot must not run; else the plan's robot model
    and the commands to send, ``plan`` joined to the arm (:func:`join_to_arm`). The limits are checked on those
    commands, the lead-in and lead-out included."""
    from packaging.specifiers import InvalidSpecifier, SpecifierSet

    model = load_robot(plan.robot)
    lf = model.spec.libfranka
    if lf is None or lf.robot != robot.robot_type:
        target = "none" if lf is None else lf.robot
        raise InputError(f"the trajectory was mapped and retimed for {plan.robot} (libfranka robot {target}), the "
                         f"connected robot is an {robot.robot_type}; map with --robot {robot.robot_type}",
                         file=plan.source)
    try:
        supported = robot.libfranka_version in SpecifierSet(lf.versions)
    except InvalidSpecifier:
        supported = False
    if not supported:
        raise InputError(f"{plan.robot} needs libfranka {lf.versions}; this is libfranka {robot.libfranka_version}",
                         file=plan.source)
    q_measured = np.asarray(robot.q, dtype=float)
    if q_measured.shape != plan.q[0].shape:
        raise InputError(f"the robot reports {q_measured.size} joints, the trajectory has {plan.q.shape[1]}",
                         file=plan.source)
    gap = np.abs(q_measured - plan.q[0])
    worst = int(np.argmax(gap))
    if gap[worst] > start_tolerance_rad:
        raise InputError(f"the robot stands {gap[worst]:.3f} rad from the trajectory's start on joint {worst + 1} "
                         f"(tolerance {start_tolerance_rad:g} rad); move it to the start posture first; nothing was "
                         "sent", file=plan.source, stream=f"{plan.arm}/joint_position", index=0)
    if not np.all(np.isfinite(plan.q)):
        raise InputError(f"the {plan.arm} arm's trajectory holds a non-finite joint position; nothing was sent",
                         file=plan.source, stream=f"{plan.arm}/joint_position")
    interior = check_limits(plan.q, DT, model.limits)
    joined = join_to_arm(plan, q_measured, model.limits)
    check = check_limits(joined.q, DT, model.limits)
    for name in ("position", "velocity", "acceleration", "jerk"):
        ratio = getattr(check, name)
        if not np.isfinite(ratio) or ratio > 1.0 + LIMIT_TOLERANCE:
            where = "trajectory" if getattr(interior, name) > 1.0 + LIMIT_TOLERANCE else \
                "lead-in or stop joining its trajectory to the arm"
            raise InputError(f"the {plan.arm} arm's {where} exceeds {plan.robot}'s {name} limit "
                             f"({ratio:.3f} x the limit by finite differences at 1 ms); nothing was sent",
                             file=plan.source, stream=f"{plan.arm}/joint_position")
    return model, joined


class FrankaClient:
    """The robot side of an execution: connect, read once, stream joint positions, stop."""

    def info(self) -> RobotInfo:
        raise NotImplementedError

    def start(self) -> None:
        """Enter joint-impedance joint-position control."""
        raise NotImplementedError

    def step(self, command: Command) -> tuple[dict, np.ndarray]:
        """Wait for the next cycle's state, then send ``command(period_s, q)``: the joint positions for this cycle
        and whether they end the motion, given the time since the last cycle libfranka reports (> 1 ms where
        cycles were lost) and the joint positions just measured. Returns the state read (see :data:`STATE_KEYS`)
        and the positions sent."""
        raise NotImplementedError

    def close(self) -> None:
        pass


STATE_KEYS = ("q", "dq", "q_d", "tau_J", "O_F_ext_hat_K", "K_F_ext_hat_K", "period_s", "time_s")
Command = Callable[[float, np.ndarray], tuple[np.ndarray, bool]]
"""What a client asks each cycle, given the period (s) and the measured joint positions (7,) of that cycle: the
joint positions to send and whether they end the motion."""


class PylibfrankaClient(FrankaClient):
    """libfranka through pylibfranka (``[franka]`` extra): ``Robot(ip, RealtimeConfig.kIgnore)``.

    ``kIgnore`` lets it run without a real-time kernel (a simulator, a test); on a real FR3 use a
    PREEMPT_RT kernel and ``realtime=True`` (``kEnforce``), as Franka requires.
    """

    def __init__(self, host: str, *, realtime: bool = False) -> None:
        from .._extras import require

        self.pf = require("pylibfranka", "franka", purpose="executing on a Franka")
        cfg = self.pf.RealtimeConfig.kEnforce if realtime else self.pf.RealtimeConfig.kIgnore
        try:
            self.robot = self.pf.Robot(host, cfg)
        except Exception as exc:  # pylibfranka raises NetworkException, IncompatibleVersionException, ...
            raise InputError(f"cannot connect to a Franka at {host}: {describe(exc)}") from None
        self.control: Any = None  # pylibfranka's ActiveControl once started (no type information)

    def info(self) -> RobotInfo:
        from importlib.metadata import version

        try:
            state = self.robot.read_once()
        except self.errors() as exc:
            raise InputError(f"cannot read the robot's state: {describe(exc)}") from None
        return RobotInfo("fr3", version("pylibfranka"), np.asarray(state.q, dtype=float))

    def start(self) -> None:
        self.control = self.robot.start_joint_position_control(self.pf.ControllerMode.JointImpedance)

    def step(self, command: Command) -> tuple[dict, np.ndarray]:
        state, period = self.control.readOnce()
        q_command, finished = command(period.to_sec(), np.asarray(state.q, float))
        positions = self.pf.JointPositions([float(x) for x in q_command])
        positions.motion_finished = bool(finished)
        self.control.writeOnce(positions)
        return {"q": state.q, "dq": state.dq, "q_d": state.q_d, "tau_J": state.tau_J,
                "O_F_ext_hat_K": state.O_F_ext_hat_K, "K_F_ext_hat_K": state.K_F_ext_hat_K,
                "period_s": period.to_sec(), "time_s": state.time.to_sec()}, np.asarray(q_command, float)

    def errors(self) -> tuple[type[BaseException], ...]:
        """libfranka's exceptions; pybind11 does not derive them from one base (NetworkException is no
        FrankaException), so each is named."""
        names = ("FrankaException", "NetworkException", "ControlException", "CommandException", "RealtimeException",
                 "InvalidOperationException")
        return tuple(getattr(self.pf, n) for n in names if hasattr(self.pf, n))

    def close(self) -> None:
        self.control = None
        self.robot = None


@dataclass
class ExecutionResult:
    episode: Episode
    record: Executed
    wall_s: float
    log: dict = field(default_factory=dict)

    def summary(self) -> dict:
        r = self.record
        return {"arm": r.arm, "robot": r.robot, "skill": r.skill, "commands_planned": r.commands_planned,
                "commands_sent": r.commands_sent, "samples_skipped": r.samples_skipped,
                "lead_in_commands": r.lead_in_commands, "lead_out_commands": r.lead_out_commands,
                "completed": r.completed, "stopped": r.stopped,
                "tracking_error_rad": None if r.tracking is None else r.tracking.model_dump(),
                "lost_cycles": r.lost_cycles, "real_time_factor": r.real_time_factor, "wall_s": self.wall_s}


class ExecutionStopped(InputError):
    """The run ended early (libfranka error or reflex); ``result`` holds the recording up to it."""

    def __init__(self, message: str, result: ExecutionResult) -> None:
        super().__init__(message)
        self.result = result


def execute(plan: ExecutionPlan, client: FrankaClient, *, robot_ip: str = "",
            start_tolerance_rad: float = START_TOLERANCE_RAD, progress: bool = False,
            on_start: Callable[[], None] | None = None) -> ExecutionResult:
    """Pre-flight, then stream ``plan`` through ``client``; returns the recorded robot episode.

    A Ctrl-C brings the arm to rest (:func:`stop_commands`, ``motion_finished`` on the last) and re-raises
    after the result is attached to the ``KeyboardInterrupt`` (``exc.result``). While streaming, SIGINT
    only sets a flag that the loop reads between cycles: raised as an exception it could land after
    ``writeOnce`` sent a command and before the loop counted it, and the stop would then start one
    cycle back from where the arm was sent (a velocity reversal in 1 ms). A libfranka error raises
    :class:`ExecutionStopped` with the partial result. ``on_start()`` is called once the pre-flight
    has passed, just before the first command.
    """
    info = client.info()
    model, plan = prepare(plan, info, start_tolerance_rad=start_tolerance_rad)
    if on_start is not None:
        on_start()
    n = len(plan.q)
    log: dict[str, list] = {k: [] for k in STATE_KEYS}
    log["command"] = []
    errors = client.errors() if hasattr(client, "errors") else ()
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=n, desc=f"execute {plan.arm}", unit="cycle", leave=False, mininterval=0.5, disable=None)
    t0 = time.perf_counter()
    interrupted = None
    # Ctrl-C, SIGTERM and SIGHUP set a flag the loop reads between cycles (see the docstring)
    with deferred_sigint(also=STOP_SIGNALS) as pressed:
        stopped, reached, sent, stop_sent = _stream(plan, client, model, log, errors, pressed, bar)
    if isinstance(stopped, KeyboardInterrupt):
        interrupted, stopped = stopped, "interrupted"
    wall = time.perf_counter() - t0
    result = _result(plan, info, log, reached, sent, stopped, robot_ip, wall, stop_sent)
    if interrupted is not None:
        raise InterruptedExecution(result, pressed[1] if len(pressed) > 1 else signal.SIGINT) from interrupted
    if stopped is not None:
        raise ExecutionStopped(f"execution stopped after {reached} of {n} commands: {stopped}", result)
    return result


def return_to_start(plan: ExecutionPlan, q_from: np.ndarray, model: RobotModel) -> ExecutionPlan:
    """The move between two runs of ``plan`` (``execute --repeat``): from rest at ``q_from``, where the last run
    left the arm, to rest at the plan's first posture (ruckig, jerk-limited, under the lead-in's margins).

    It is a joint-space move through free space, so it is refused in one line, before anything moves, where it
    would bring the arm into self-collision (the TacUMI gripper included) or its flange lower than the plan
    itself takes it (the table and the board lie below what the plan reaches; the move must not sweep through
    them). Its commands are pre-flighted like any plan's; they are not part of a run's recording."""
    from ..retiming.guard import move_from_rest
    from ..robots.collision import build_collision_model

    q_from = np.asarray(q_from, dtype=float)
    zero = np.zeros_like(q_from)
    q = np.vstack([q_from[None], move_from_rest(model.limits, q_from, plan.q[0], zero, zero, DT)])
    floor_m = float(model.fk_many(plan.q[:: max(1, len(plan.q) // 500)], model.flange_id)[:, 2, 3].min())
    check = q[:: max(1, len(q) // 200)]
    z = model.fk_many(check, model.flange_id)[:, 2, 3]
    if np.any(z < floor_m - 1e-3):
        i = int(np.argmin(z))
        raise InputError(f"the move back to the start would take the {plan.arm} arm's flange to z = {z[i]:.3f} m, "
                         f"below the {floor_m:.3f} m the run itself reaches; move the arm to the start by hand "
                         "(nothing was sent)", file=plan.source)
    collision = build_collision_model(model)
    hits = [j for j, qj in enumerate(check) if collision.self_collision(qj)]
    if hits:
        raise InputError(f"the move back to the start would bring the {plan.arm} arm into self-collision "
                         f"({hits[0] / max(len(check) - 1, 1):.0%} of the way); move the arm to the start by hand "
                         "(nothing was sent)", file=plan.source)
    return ExecutionPlan(plan.source, plan.arm, plan.robot, DT * np.arange(len(q)), q, plan.record, plan.skill)


def execute_repeated(plan: ExecutionPlan, connect: Callable[[], FrankaClient], runs: int, *, robot_ip: str = "",
                     start_tolerance_rad: float = START_TOLERANCE_RAD, progress: bool = False,
                     before_return: Callable[[int], None] | None = None,
                     on_start: Callable[[int], None] | None = None) -> Iterator[ExecutionResult]:
    """``runs`` executions of ``plan``, each yielded as it ends (numbered in its record: ``run`` of ``runs``): the
    robot's own repeatability, the reference a verdict on hardware tests against (``execute --repeat``).

    Between two runs ``before_return(k)`` is called (a prompt: the scene is reset by hand), then a fresh connection
    brings the arm back to the plan's start (:func:`return_to_start`, itself pre-flighted and not recorded) and
    the next run starts from where the arm then stands, joined to it as any run is. An interruption or a libfranka
    error ends the series as it ends one run (:func:`execute`); the runs yielded before it are whole. During a
    move back the interruption carries no result (the move is no run) and an error is one line."""
    if runs < 1:
        raise InputError(f"--repeat must be at least 1, got {runs}")
    model = load_robot(plan.robot)
    for k in range(1, runs + 1):
        if k > 1:
            if before_return is not None:
                before_return(k)
            client = connect()
            try:
                back = return_to_start(plan, client.info().q, model)
            except BaseException:
                client.close()
                raise
            try:
                execute(back, client, robot_ip=robot_ip, start_tolerance_rad=start_tolerance_rad)
            except InterruptedExecution as exc:
                exc.result = None  # the move back is no run: its stopped commands must not be written as run k
                raise
            except ExecutionStopped as exc:
                raise InputError(f"the move back to the start stopped: {exc.message}; the {k - 1} runs before it "
                                 "are kept") from None
        started = None if on_start is None else partial(on_start, k)
        result = execute(plan, connect(), robot_ip=robot_ip, start_tolerance_rad=start_tolerance_rad,
                         progress=progress, on_start=started)
        record = result.record.model_copy(update={"run": k, "runs": runs})
        meta = result.episode.metadata
        result.episode.metadata = replace(meta, stage=record, episode_id=f"{meta.episode_id}_run{k:02d}")
        yield replace(result, record=record)


SETTLE_CYCLES = 1000
"""After the stop's ramp, its last posture is held (a command at rest: no velocity step) for at most
this many 1 ms cycles, until the measured joint speeds fall below :data:`REST_RAD_S`: the arm lags the
command under joint impedance (franky-sim's FR3 was still turning its wrist at 0.6 rad/s when the
73 ms ramp ended) and ``motion_finished`` should find it at rest."""
REST_RAD_S = 0.01
REST_WINDOW = 10
"""Cycles over which the speed is taken from measured positions: franky-sim reports a joint-7 ``dq`` of
0.08 rad/s on an arm whose ``q`` stands still, so libfranka's ``dq`` is not trusted for this."""


def _at_rest(q: np.ndarray, period_s: float, log: dict) -> bool:
    """Whether the arm measured at ``q`` this cycle (``period_s`` after the last one logged) moved slower than
    :data:`REST_RAD_S` on every joint over the last :data:`REST_WINDOW` cycles, in the robot's time.

    The window ends at this cycle's reading, the one the recording ends on when the stop ends here: judged one
    cycle back, the last sample fell outside it, and CI once read 1.97e-4 rad over the recording's last 10
    samples of a stop judged at rest. It spans the periods libfranka reported, so lost cycles count as elapsed
    time, not as speed."""
    if len(log["q"]) < REST_WINDOW:
        return False
    elapsed = period_s + sum(log["period_s"][-(REST_WINDOW - 1):])
    moved = np.abs(np.asarray(q) - np.asarray(log["q"][-REST_WINDOW])).max()
    return bool(moved < REST_RAD_S * elapsed)


def _cycles(period_s: float) -> int:
    """Control cycles a reported period spans (the first read reports 0: it spans none)."""
    return max(1, int(round(period_s / DT))) if period_s > 0 else 1


def _stream(plan: ExecutionPlan, client: FrankaClient, model: RobotModel, log: dict, errors: tuple,
            pressed: list, bar: Any) -> tuple[str | KeyboardInterrupt | None, int, int, int]:
    """The control loop: ``(why it stopped, plan samples reached, plan cycles, stop cycles)``, ``log`` filled.

    Each cycle sends the plan's sample at the robot's time (libfranka's period summed), so after lost cycles
    the command skips ahead with the robot instead of falling behind it, as libfranka's examples advance their
    time by the period: 176 lost cycles had left the arm 0.176 s behind the plan. ``pressed[0]`` is the held
    Ctrl-C (or SIGTERM/SIGHUP), read every cycle; a ``KeyboardInterrupt`` raised anyway (SIGINT not held: not
    the main thread, a user's own handler) takes the same path.
    """
    n = len(plan.q)
    k = -1  # the plan sample last sent
    cycles, stop_cycles = 0, 0

    def record(state: dict, q_command: np.ndarray) -> None:
        for key in STATE_KEYS:
            log[key].append(state[key])
        log["command"].append(q_command)

    def plan_command(period_s: float, _q: np.ndarray) -> tuple[np.ndarray, bool]:
        nonlocal k
        k = 0 if k < 0 else min(n - 1, k + _cycles(period_s))
        return plan.q[k], k == n - 1

    try:
        try:
            client.start()
            while k < n - 1:
                if pressed[0]:
                    raise KeyboardInterrupt
                before = k
                record(*client.step(plan_command))
                cycles += 1
                if bar is not None:
                    bar.update(k - before)
            return None, k + 1, cycles, 0
        except KeyboardInterrupt as exc:
            try:  # bring the arm to rest under its limits from the last command, then end the motion
                ramp = stop_commands(plan, k + 1, model.limits)
                j, done = -1, False

                def stop_command(period_s: float, q: np.ndarray) -> tuple[np.ndarray, bool]:
                    nonlocal j, done
                    j = 0 if j < 0 else j + _cycles(period_s)
                    done = ((j >= len(ramp) - 1 and _at_rest(q, period_s, log))
                            or j >= len(ramp) + SETTLE_CYCLES - 1)
                    return ramp[min(j, len(ramp) - 1)], done

                while not done:
                    record(*client.step(stop_command))  # the stop is recorded: the arm really ends there
                    stop_cycles += 1
            except BaseException:  # the robot may already have stopped; the recording matters more
                pass
            return exc, k + 1, cycles, stop_cycles
        except errors as exc:
            return f"libfranka: {describe(exc)}", k + 1, cycles, 0
    finally:
        if bar is not None:
            bar.close()
        client.close()


def stop_commands(plan: ExecutionPlan, sent: int, limits: JointLimits) -> np.ndarray:
    """Joint positions ``(M, dof)`` at 1 kHz from the ``sent``-th command's state (velocity and acceleration by
    second-order backward differences of the plan) to rest under ``limits``
    (:func:`~tacumi_transfer.retiming.guard.stop_from`)."""
    from ..retiming.guard import stop_from

    k = max(sent - 1, 0)
    q_k, dq_back, ddq = _end_state(plan.q[[max(k - i, 0) for i in range(4)]])  # q_k, q_k-1, ... (start repeats)
    return stop_from(limits, q_k, -dq_back, ddq, DT)


def _result(plan: ExecutionPlan, info: RobotInfo, log: dict, reached: int, sent: int, stopped: str | None,
            robot_ip: str, wall: float, stop_sent: int = 0) -> ExecutionResult:
    n = len(plan.q)
    arrays = {k: np.asarray(v, dtype=float) for k, v in log.items()}
    tracking, lost = None, 0
    ep_t = _robot_clock(plan, arrays)
    if sent:
        err = arrays["command"] - arrays["q"]
        tracking = TrackingStats(max_rad=float(np.abs(err).max()), rms_rad=float(np.sqrt(np.mean(err ** 2))),
                                 final_rad=float(np.abs(err[-1]).max()),
                                 per_joint_max_rad=[float(x) for x in np.abs(err).max(axis=0)])
        lost = int(np.sum(np.maximum(np.round(arrays["period_s"][1:] / DT) - 1, 0)))
    base = plan.record.model_dump(exclude={"stage"})
    record = Executed(**base, retimed=plan.source, arm=plan.arm, robot_ip=robot_ip,
                      libfranka_version=info.libfranka_version, skill=plan.skill, commands_planned=n,
                      commands_sent=sent, stop_commands=stop_sent, rehearsed=plan.rehearsed,
                      completed=stopped is None and reached == n,
                      samples_skipped=max(reached - sent, 0),
                      lead_in_commands=plan.lead_in, lead_out_commands=plan.lead_out,
                      stopped=stopped, tracking=tracking,
                      lost_cycles=lost, real_time_factor=float(reached * DT / wall) if wall > 0 else 0.0)
    meta = EpisodeMetadata(platform=executed_platform(robot_ip), task="cable_mounting",
                           episode_id=f"{Path(plan.source).stem}_executed", extra={"executed_on": robot_ip},
                           stage=record)
    episode = Episode(meta)
    if sent:
        a = plan.arm
        for name, key in (("joint_position", "q"), ("joint_velocity", "dq"), ("joint_torque", "tau_J"),
                          ("joint_position_desired", "q_d"), ("joint_position_command", "command"),
                          ("ext_wrench_base", "O_F_ext_hat_K"), ("ext_wrench_stiffness", "K_F_ext_hat_K"),
                          ("control_period", "period_s")):
            episode.add(Stream(a, name, ep_t, arrays[key]))
        episode.add(Stream(a, "joint_tracking_error", ep_t, arrays["command"] - arrays["q"]))
        model = load_robot(plan.robot)
        episode.add(Stream(a, "tcp_pose", ep_t, _poses(model, arrays["q"])))
        episode.add(Stream(a, "flange_pose", ep_t, _poses(model, arrays["q"], model.flange_id)))
        if plan.demo_time is not None:  # on the demo's clock, as a replay: what compare reads
            episode.add(Stream(a, "demo_time", ep_t, np.interp(ep_t, plan.t, plan.demo_time)))
    return ExecutionResult(episode, record, wall, arrays)


def _robot_clock(plan: ExecutionPlan, arrays: dict) -> np.ndarray:
    """(M,) each recorded cycle's time on the plan's clock, read from the robot's own clock (libfranka's
    ``RobotState.time``): the first command went out at ``plan.t[0]``; lost cycles show as gaps. Where a client
    reports no increasing time, the periods' sum stands in."""
    t = arrays.get("time_s", np.zeros(0))
    if len(t) == 0:
        return np.zeros(0)
    if not (np.all(np.isfinite(t)) and np.all(np.diff(t) > 0)):
        periods = np.where(np.isfinite(arrays["period_s"]) & (arrays["period_s"] > 0), arrays["period_s"], DT)
        t = np.concatenate([[0.0], np.cumsum(periods[1:])])
    return float(plan.t[0]) + (t - t[0])


def executed_platform(robot_ip: str) -> str:
    """``sim`` for a robot on a loopback address (franky-sim, a test) or none, ``robot`` for any other (an FCI
    address): a run on a real arm must not be recorded as simulated."""
    import ipaddress

    if not robot_ip:
        return "sim"
    try:
        return "sim" if ipaddress.ip_address(robot_ip).is_loopback else "robot"
    except ValueError:  # a host name
        return "sim" if robot_ip == "localhost" else "robot"


def _poses(model: RobotModel, q: np.ndarray, frame: int | None = None) -> np.ndarray:
    """``T_base_tcp`` (or ``T_base_frame``) as ``[x y z qx qy qz qw]`` by forward kinematics of the measured
    joints."""
    from ..transforms import xyzquat_from_matrix

    return xyzquat_from_matrix(model.fk_many(q, frame))
