"""Compare a replayed robot episode's wrist wrench with the mapped demo wrench, skill by skill.

Both signals are contact wrenches on the tool in {R}: the replay's from the
simulated wrist sensor tared with the gripper model
(:func:`tacumi_transfer.replay.wrench.external_wrench_robot`), the demo's from
the handheld F/T through the calibration (:mod:`.demo_wrench`). Both are
low-passed with the same zero-phase Butterworth (``bandwidth_hz``) on their own
clocks, then the replay is sampled at ``sample_rate_hz`` within each retimed
skill's robot-time span and the demo is read at the demo time the time map
gives for each sample. Samples whose demo time lies in a trigger interval are
left out (the filter replaced the demo there).

The sensor mount's calibration residual is :mod:`.mount`'s, with its interval and what the
demo cannot identify. (A point fit of the frame that best aligns the two traces was reported here
before: chaotic contacts moved it by 1-13 deg and up to 160 mm with a calibration true to 0.05 deg,
beside a mount estimate that rightly said "not identifiable", so it went.)
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ..calibration.rig import RigCalibration
from ..conventions import COMPARE_BANDWIDTH_HZ, DEFAULT_ALPHA, EVENT_CLASSES
from ..episode.checks import load_stream
from ..episode.io import EpisodeFile, EpisodeSource, open_source, source_name
from ..episode.model import Episode
from ..episode.stages import Executed, Replayed, SkillRecord, require_stage
from ..errors import InputError
from ..replay.api import cell_mismatch
from ..replay.wrench import robot_contact_wrench
from ..sync.episode_sync import interpolate_columns
from ..sync.resample import zero_phase_lowpass
from ..wrench import map_wrench
from .demo_wrench import DemoWrench, DemoWrenchOptions, mapped_demo_wrench
from .embodiment import LimitCheck, embodiment_limits, limits_reason, mark_limited_skills, outside_limits
from .ensemble import GRID_HZ, EnsembleTest, SkillTrace, ensemble_test
from .events import EventCheck, ExpectedEvent, check_events, demo_events, first_failure, stopped_at
from .metrics import SkillComparison, VerdictThresholds, compare_skill, signal_ranges
from .mount import MountEstimate, MountOptions, MountSamples, estimate_mount, mount_samples
from .payload import PayloadCheck, payload_check
from .verdict import EnsembleVerdictOptions, TransferVerdict, ensemble_verdict, mark_dependent_skills

SIMULATED_FT = "simulated wrist F/T"
MERGED_FT = "wrist F/T recorded beside the execution"
FRANKA_ESTIMATE = "libfranka's model-based external wrench estimate (O_F_ext_hat_K)"
FRANKA_ESTIMATE_ERROR_N = 2.0
"""How coarse ``O_F_ext_hat_K`` is taken to be, as a force sd (N), named in the verdict: it comes from the joint
torque sensors through the arm's dynamic model, so their offsets, friction and model error enter it. An
assumption of this toolkit, not a figure measured here (no arm is at hand); a static hold with a wrist F/T
beside it on the rig measures it. The ensemble test widens every force statistic's interval by it."""
FRANKA_ESTIMATE_ERROR_NM = 0.2
"""The same for its moments (N m): the force error at the TacUMI gripper's 0.1-m lever."""


@dataclass
class ReplayWrench:
    time: np.ndarray
    """(N,) robot time (s)."""
    demo_time: np.ndarray
    wrench_R: np.ndarray
    rate_hz: float
    skills: list[SkillRecord]
    record: Replayed | None = None
    unmapped: np.ndarray | None = None
    """(N,) True where the robot moves while its demo time stands still (the moves between path pieces and
    from the start posture): those samples have no demo counterpart."""
    sensing: str = SIMULATED_FT
    """Where the robot's wrench comes from: :data:`SIMULATED_FT` (a replay), :data:`MERGED_FT` (a wrist F/T
    recorded beside an execution and merged into it) or :data:`FRANKA_ESTIMATE` (libfranka's model-based
    ``O_F_ext_hat_K``)."""

    @property
    def observes_events(self) -> bool:
        """Whether the run saw its task events (a simulator does; nothing sees the cable on a real arm)."""
        return self.sensing == SIMULATED_FT


@dataclass
class WrenchComparison:
    skills: list[SkillComparison]
    overall: SkillComparison
    demo_time: np.ndarray
    """(M,) demo time of every compared sample (for overlays)."""
    demo: np.ndarray
    replay: np.ndarray
    skill_of_sample: np.ndarray
    extra: dict = field(default_factory=dict)
    events: list[EventCheck] = field(default_factory=list)
    verdict: TransferVerdict | None = None
    demo_G: np.ndarray | None = None
    """(M, 6) the demo's contact wrench in its own sensor frame {G} at the compared samples."""
    demo_jacobian_G: np.ndarray | None = None
    """(M, 6, 3) :attr:`.demo_wrench.DemoWrench.mount_jacobian_G` at the compared samples, low-passed as ``demo_G``."""
    calibration_estimate: MountEstimate | None = None
    mount_samples: MountSamples | None = None
    """The paired samples ``calibration_estimate`` was fitted to (a dataset pools them)."""
    limits: list[LimitCheck] = field(default_factory=list)
    """Where the robot cell cannot re-enact the demo (:mod:`.embodiment`)."""
    test: EnsembleTest | None = None
    """The ensemble test of the forces (:mod:`.ensemble`); None without an ensemble."""
    faults: dict = field(default_factory=dict)
    """The faults injected into this comparison (``mount_error``, ``ft_gain``, ``mass_scale``)."""
    payload: PayloadCheck | None = None
    """The payload mass the demo's free stretches ask for (:mod:`.payload`)."""

    def table(self) -> list[dict]:
        tests = {} if self.test is None else {t.index: t for t in self.test.skills}
        rows = []
        for s in self.skills:
            t = tests.get(s.index)
            rows.append(s.as_dict() | {"p_value": None if t is None else t.p_value,
                                       "effect": None if t is None else t.effect.as_dict(),
                                       "flagged": None if t is None else t.flagged,
                                       "bands": None if t is None else t.bands})
        return rows

    def skill_force_nrmse(self) -> dict[str, float]:
        """Median and duration-weighted mean of the per-skill force-vector NRMSE (short label
        flickers count as much as long skills in the median, in proportion to their length in the mean)."""
        if not self.skills:
            return {"median": float("nan"), "duration_weighted": float("nan")}
        values = np.array([s.force_nrmse for s in self.skills])
        weights = np.array([max(s.demo_end - s.demo_start, 1e-3) for s in self.skills])
        return {"median": float(np.median(values)), "duration_weighted": float(np.average(values, weights=weights))}

    def summary(self) -> dict:
        """The machine-readable result: overall metrics, verdict counts, skill statistics, skills."""
        return {"verdict": None if self.verdict is None else self.verdict.as_dict(),
                "test": None if self.test is None else self.test.as_dict(),
                "faults": self.faults or None,
                "events": [e.as_dict() for e in self.events],
                "embodiment_limits": [c.as_dict() for c in self.limits],
                "calibration_estimate": None if self.calibration_estimate is None else
                self.calibration_estimate.as_dict(),
                "payload_check": None if self.payload is None else self.payload.as_dict(),
                "overall": self.overall.as_dict(), "verdicts": self.verdict_counts(),
                "skill_force_nrmse": self.skill_force_nrmse(),
                "skills": self.table(), **self.extra}

    def verdict_counts(self) -> dict[str, int]:
        out = {"match": 0, "marginal": 0, "mismatch": 0}
        for s in self.skills:
            out[s.verdict] += 1
        return out


def replay_wrench(source: EpisodeSource, hand: str = "right") -> ReplayWrench:
    """The replayed arm's contact wrench in {R} from its episode (wrist F/T, flange poses, time map)."""
    path = source_name(source)
    with open_source(source) as ep:
        if isinstance(ep.metadata.stage, Executed):
            return executed_wrench(ep, ep.metadata.stage, hand)
        record = require_stage(ep.metadata.stage, Replayed, file=path)
        if not ep.has_stream(f"{hand}/demo_time"):
            raise InputError("replayed episode lacks a stream", file=path, stream=f"{hand}/demo_time")
        t, wrench, rate = robot_contact_wrench(ep, hand)
        for other in ("left", "right"):  # the other arm's wrist is not compared, but a NaN there is a broken run
            if other != hand and ep.has_stream(f"{other}/ft_wrench"):
                load_stream(ep, f"{other}/ft_wrench")
        demo_time, unmapped = _demo_clock(ep, hand, t)
    return ReplayWrench(t, demo_time, wrench, rate, list(record.skills), record, unmapped)


def _demo_clock(ep: EpisodeFile | Episode, hand: str, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A robot run's demo time at its wrench samples ``t`` (its ``{hand}/demo_time`` map), and where the arm
    moves while the demo time stands still (no demo counterpart)."""
    t_map, demo_time = load_stream(ep, f"{hand}/demo_time")
    if len(t_map) != len(t) or np.any(np.diff(demo_time) < -1e-9):
        raise InputError("the time map is not monotonic or not on the wrench's clock", file=str(ep.path),
                         stream=f"{hand}/demo_time")
    flange = load_stream(ep, f"{hand}/flange_pose")[1][:, :3]
    speed = np.linalg.norm(np.gradient(flange, t, axis=0), axis=1)
    still_map = np.abs(np.gradient(demo_time)) < 1e-9
    return demo_time, still_map & (speed > 1e-3)


def executed_wrench(ep: EpisodeFile | Episode, record: Executed, hand: str = "right") -> ReplayWrench:
    """An execution's contact wrench in {R} on the demo's clock: from a wrist F/T merged into the recording
    (``{hand}/ft_wrench``, tared with the tool model as a replay's), else from libfranka's ``O_F_ext_hat_K``
    (``{hand}/ext_wrench_base``: the external wrench on the stiffness frame, base axes), rotated into {R}. The
    stiffness frame is taken at the flange (libfranka's default with no end effector set in Desk; its moment
    about another point differs by the lever arm), and the estimate is tared by the load set in Desk, not by
    this tool model: set the TacUMI gripper's mass and centre of mass there."""
    from ..transforms import matrix_from_xyzquat

    path = str(ep.path)
    if record.arm != hand:
        raise InputError(f"the comparison reads the {hand} arm's wrist (the TacUMI handle's F/T sensor); this "
                         f"recording is of the {record.arm} arm: execute --arm {hand}", file=path)
    if not ep.has_stream(f"{hand}/demo_time"):
        raise InputError("the executed recording has no demo clock (recorded before execute wrote one); "
                         "execute it again", file=path, stream=f"{hand}/demo_time")
    if ep.has_stream(f"{hand}/ft_wrench"):
        t, wrench, rate = robot_contact_wrench(ep, hand)
        sensing = MERGED_FT
    else:
        t, ext = load_stream(ep, f"{hand}/ext_wrench_base")
        t_flange, flange = load_stream(ep, f"{hand}/flange_pose")
        if len(t_flange) != len(t):
            raise InputError("the flange poses are not on the recording's clock", file=path,
                             stream=f"{hand}/flange_pose")
        R = matrix_from_xyzquat(flange)[:, :3, :3]  # R_base_flange: {R} is the flange-mounted sensor frame
        wrench = np.concatenate([np.einsum("nji,nj->ni", R, ext[:, :3]), np.einsum("nji,nj->ni", R, ext[:, 3:])],
                                axis=1)
        rate = 1.0 / float(np.median(np.diff(t)))
        sensing = FRANKA_ESTIMATE
    demo_time, unmapped = _demo_clock(ep, hand, t)
    return ReplayWrench(t, demo_time, wrench, rate, list(record.skills), None, unmapped, sensing)


def compare_wrenches(demo: DemoWrench, replay: ReplayWrench, *, bandwidth_hz: float = COMPARE_BANDWIDTH_HZ,
                     sample_rate_hz: float = 100.0,
                     thresholds: VerdictThresholds = VerdictThresholds()) -> WrenchComparison:
    """Per-skill metrics of ``replay`` against ``demo`` (see module docstring)."""
    demo_f = zero_phase_lowpass(demo.wrench_R, demo.rate_hz, bandwidth_hz)
    replay_f = zero_phase_lowpass(replay.wrench_R, replay.rate_hz, bandwidth_hz)
    step = max(1, int(round(replay.rate_hz / sample_rate_hz)))
    rows, skill_idx = [], []
    for i, skill in enumerate(replay.skills):
        sel = np.flatnonzero((replay.time >= skill.robot_start) & (replay.time < skill.robot_end))[::step]
        rows.append(sel)
        skill_idx.append(np.full(len(sel), i))
    idx = np.concatenate(rows) if rows else np.zeros(0, dtype=int)
    which = np.concatenate(skill_idx) if skill_idx else np.zeros(0, dtype=int)
    t_demo = replay.demo_time[idx]
    inside = (t_demo >= demo.time[0]) & (t_demo <= demo.time[-1])
    k = np.clip(np.searchsorted(demo.time, t_demo), 0, len(demo.time) - 1)
    keep = inside & ~demo.excluded[k]
    if replay.unmapped is not None:
        keep &= ~replay.unmapped[idx]
    idx, which, t_demo = idx[keep], which[keep], t_demo[keep]
    if len(idx) == 0:
        raise InputError("the replay and the demo share no comparable samples (check the time map)")
    demo_s = np.stack([np.interp(t_demo, demo.time, demo_f[:, a]) for a in range(6)], axis=1)
    demo_G = None
    if demo.wrench_G is not None:
        demo_G_f = zero_phase_lowpass(demo.wrench_G, demo.rate_hz, bandwidth_hz)
        demo_G = np.stack([np.interp(t_demo, demo.time, demo_G_f[:, a]) for a in range(6)], axis=1)
    jacobian_G = None if demo.mount_jacobian_G is None else interpolate_columns(
        demo.time, zero_phase_lowpass(demo.mount_jacobian_G.reshape(len(demo.time), -1), demo.rate_hz, bandwidth_hz),
        t_demo).reshape(len(t_demo), 6, 3)
    replay_s = replay_f[idx]
    ranges = signal_ranges(demo_s, thresholds)
    skills = []
    for i, skill in enumerate(replay.skills):
        sel = which == i
        if sel.sum() < 3:
            continue
        skills.append(compare_skill(i, skill.class_name, skill.demo_start, skill.demo_end, demo_s[sel], replay_s[sel],
                                    None, thresholds))
    overall = compare_skill(-1, "all", float(t_demo.min()), float(t_demo.max()), demo_s, replay_s, ranges, thresholds)
    return WrenchComparison(skills, overall, t_demo, demo_s, replay_s, which, demo_G=demo_G,
                            demo_jacobian_G=jacobian_G)


def sensor_mounting_error(yaw_deg: float = 5.0, offset_m: float = 0.01, axis: str = "z") -> np.ndarray:
    """``T_G_Gwrong``: a sensor-frame calibration error, ``yaw_deg`` about the sensor's ``axis``, ``offset_m``
    along x."""
    from scipy.spatial.transform import Rotation

    E = np.eye(4)
    E[:3, :3] = Rotation.from_euler(axis, yaw_deg, degrees=True).as_matrix()
    E[:3, 3] = [offset_m, 0.0, 0.0]
    return E


@dataclass(frozen=True)
class Faults:
    """Faults injected into a comparison (``compare --inject-*``): each a wrong belief or a wrong sensor.

    ``mount_error``: the demo's F/T mount believed off by ``(deg, m, axis)`` (:func:`sensor_mounting_error`);
    ``ft_gain``: the robot's wrist F/T reads ``G`` times the true contact wrench (a gain error of a sensor tared
    in place); ``mass_scale``: the demo's payload compensation uses ``S`` times the calibrated mass."""

    mount_error: tuple[float, float, str] | None = None
    ft_gain: float | None = None
    mass_scale: float | None = None

    def __post_init__(self) -> None:
        for name, v, lo, hi in (("F/T gain", self.ft_gain, 0.1, 10.0), ("mass scale", self.mass_scale, 0.1, 10.0)):
            if v is not None and not (np.isfinite(v) and lo <= v <= hi):
                raise InputError(f"the injected {name} must lie within {lo:g}-{hi:g}, got {v:g}")

    def __bool__(self) -> bool:
        return any(v is not None for v in (self.mount_error, self.ft_gain, self.mass_scale))

    def rig(self, rig: RigCalibration) -> RigCalibration:
        if self.mount_error is not None:
            rig = rig.with_mount_error(sensor_mounting_error(*self.mount_error))
        if self.mass_scale is not None:
            rig = rig.with_payload_mass_scale(self.mass_scale)
        return rig

    def robot(self, replay: ReplayWrench) -> ReplayWrench:
        if self.ft_gain is None:
            return replay
        return replace(replay, wrench_R=replay.wrench_R * self.ft_gain)

    def as_dict(self) -> dict:
        out: dict[str, object] = {}
        if self.mount_error is not None:
            out["mount_error"] = {"deg": self.mount_error[0], "offset_m": self.mount_error[1],
                                  "axis": self.mount_error[2]}
        if self.ft_gain is not None:
            out["ft_gain"] = self.ft_gain
        if self.mass_scale is not None:
            out["mass_scale"] = self.mass_scale
        return out


@dataclass
class Ensembles:
    """The runs a comparison tests against each other (:mod:`.ensemble`).

    ``robot``: perturbed replays of the same retimed file beside the replay (``replay --ensemble``) or repeated
    executions; ``reference``: re-enactments of the demo by its own hands (simulated demos), or None (then the
    demo alone is the reference)."""

    robot: Sequence[EpisodeSource] = field(default_factory=list)
    reference: Sequence[EpisodeSource] | None = None
    reference_kind: str = "hand_ensemble"
    population: Sequence[EpisodeSource] | None = None
    """The dataset's other demos of the task: the reference where nothing re-enacts the demo (a real
    recording), tested conformally (:mod:`.population`); it takes the place of ``reference``."""
    alpha: float = DEFAULT_ALPHA
    seed: int = 0


def compare_episodes(demo: EpisodeSource, replayed: EpisodeSource, rig: RigCalibration, *,
                     inject_error: tuple[float, float, str] | None = None, bandwidth_hz: float = COMPARE_BANDWIDTH_HZ,
                     floor_replayed: EpisodeSource | None = None,
                     thresholds: VerdictThresholds = VerdictThresholds(),
                     options: DemoWrenchOptions = DemoWrenchOptions(),
                     mount: MountOptions = MountOptions(), faults: Faults | None = None,
                     ensembles: Ensembles | None = None,
                     verdict_options: EnsembleVerdictOptions = EnsembleVerdictOptions()) -> dict[str, WrenchComparison]:
    """``{"calibrated": ...}`` and, with faults (``inject_error=(deg, m, axis)`` or ``faults``), ``{"injected": ...}``.

    The injected mount error is a wrong belief about the demo sensor's frame {G}
    (:func:`sensor_mounting_error`), used consistently wherever the pipeline
    uses that frame: the {G}->{R} mapping and the sensor orientation that the
    gravity/inertia compensation needs. The rig's tracker latencies are removed
    (as in ``map``). With ``floor_replayed`` (a nudged replay of the same retimed
    file), ``{"floor": ...}`` holds :func:`repeatability_floor` and each
    comparison's ``extra["floor"]`` its summary. With ``ensembles`` the verdict tests the forces of the
    robot's runs against the reference's (:mod:`.ensemble`, :func:`.verdict.ensemble_verdict`).
    """
    if not (np.isfinite(bandwidth_hz) and 0.1 <= bandwidth_hz <= 100.0):
        raise InputError(f"comparison bandwidth must lie within 0.1-100 Hz, got {bandwidth_hz:g}")
    faults = faults or Faults()
    if inject_error is not None:
        faults = replace(faults, mount_error=inject_error)
    ensembles = ensembles or Ensembles()
    replay = replay_wrench(replayed)
    expected = expected_events(demo)
    checks = replay_event_checks(expected, replay) if replay.observes_events else []
    reflexes = list(getattr(replay.record, "reflexes", []) or [])
    reflex_t = [float(np.interp(r.time, replay.time, replay.demo_time)) for r in reflexes]
    if reflex_t:
        checks = stopped_at(checks, min(reflex_t))
    robot_runs = [replay] + [replay_wrench(p) for p in ensembles.robot]
    if ensembles.robot:
        with open_source(replayed) as ep:
            first = ep.metadata.stage
    for p, run in zip(ensembles.robot, robot_runs[1:], strict=True):
        _same_cell(replay, run, p)
        _same_plan(first, p)
    member_failures = _member_failures(expected, robot_runs[1:], checks, reflexes)
    path_draws = False
    if ensembles.reference:
        from ..sim.reenact import carries_path_error

        path_draws = all(carries_path_error(m) for m in ensembles.reference)
    variants = {"calibrated": Faults()} | ({"injected": faults} if faults else {})
    out: dict[str, WrenchComparison] = {}
    rigs = {}
    measurement_sd: dict[str, np.ndarray | None] = {}
    mapped = _MappedOnce(options)
    for name, fault in variants.items():
        rigs[name] = fault.rig(rig)
        demo_w = mapped(demo, rigs[name])
        robot = [fault.robot(r) for r in robot_runs]
        out[name] = compare_wrenches(demo_w, robot[0], bandwidth_hz=bandwidth_hz, thresholds=thresholds)
        out[name].faults = fault.as_dict()
        refs = None
        sensing = (FRANKA_ESTIMATE_ERROR_N, FRANKA_ESTIMATE_ERROR_NM) if replay.sensing == FRANKA_ESTIMATE else None
        if ensembles.population:
            traces = ensemble_traces(robot, [demo_w], replay, replayed, bandwidth_hz, T_tcp_G=rigs[name].T_tcp_G)
            if traces:
                out[name].test = population_reference_test(traces, len(robot), ensembles.population, rigs[name],
                                                           options, bandwidth_hz, alpha=ensembles.alpha,
                                                           robot_error=sensing, mapped=mapped)
        elif ensembles.reference:
            # the members share the demo's measurement: only the first one's mount jacobian is read
            refs = [mapped(m, rigs[name], mount_jacobian=i == 0) for i, m in enumerate(ensembles.reference)]
        elif len(robot) >= 2:
            refs = [demo_w]
        if refs is not None:
            traces = ensemble_traces(robot, refs, replay, replayed, bandwidth_hz, T_tcp_G=rigs[name].T_tcp_G)
            if traces:
                kind = ensembles.reference_kind if ensembles.reference else "robot_ensemble"
                error = None if demo_w.free_sd_G is None else (demo_w.free_sd_G, rigs[name].T_tcp_G)
                out[name].test = ensemble_test(traces, len(robot), reference=kind, alpha=ensembles.alpha,
                                               seed=ensembles.seed, reference_error=error, robot_error=sensing,
                                               path_draws=path_draws)
                if ensembles.reference:
                    out[name].extra["ensemble_mount_samples"] = ensemble_mount_samples(
                        traces, len(robot), rigs[name], demo_w.measurement_sd_G, demo_w.free_sd_G)
        measurement_sd[name] = demo_w.measurement_sd_G
        out[name].payload = payload_check(demo_w, rigs[name].require_payload().mass)
    if "injected" in out and faults.mount_error is not None:
        out["injected"].extra["error"] = {"deg": faults.mount_error[0], "offset_m": faults.mount_error[1],
                                          "axis": faults.mount_error[2]}
        out["injected"].extra["rise"] = sensitivity(out["calibrated"], out["injected"])
    if floor_replayed is not None:
        floor = repeatability_floor(replayed, floor_replayed, bandwidth_hz=bandwidth_hz, thresholds=thresholds)
        per_skill = {s.index: s.force_nrmse for s in floor.skills}
        for comparison in out.values():
            comparison.extra["floor"] = {"force_nrmse": floor.overall.force_nrmse,
                                         "torque_nrmse": floor.overall.torque_nrmse,
                                         "skill_median": floor.skill_force_nrmse()["median"],
                                         "per_skill": per_skill,
                                         "skills_above_floor": skills_above_floor(comparison, per_skill, thresholds)}
        out["floor"] = floor
    limits = embodiment_limits(replay.record, replay.time, replay.demo_time)
    for name in variants:
        comparison = out[name]
        comparison.events = checks
        comparison.limits = limits
        mark_dependent_skills(comparison.skills, checks)
        limited = mark_limited_skills(comparison.skills, limits)
        keep = re_enacted_samples(comparison, checks, limits)
        comparison.extra["re_enactable"] = re_enactable(comparison, keep, thresholds)
        ensemble_samples = comparison.extra.pop("ensemble_mount_samples", None)
        comparison.mount_samples = (ensemble_samples if ensemble_samples is not None else
                                    comparison_mount_samples(comparison, rigs[name], keep, measurement_sd[name]))
        comparison.calibration_estimate = estimate_mount(comparison.mount_samples, mount)
        comparison.verdict = ensemble_verdict(
            checks, reflexes=reflexes, reflex_demo_t=reflex_t,
            limits_reason=limits_reason(limits, len(limited)), member_failures=member_failures,
            mount_estimate=comparison.calibration_estimate, test=comparison.test,
            unobserved=None if replay.observes_events else _sensing_text(replay),
            demo_measurement_sd=measurement_sd[name], payload=comparison.payload, options=verdict_options)
        comparison.extra["robot_wrench"] = replay.sensing
    return out


def _sensing_text(run: ReplayWrench) -> str:
    if run.sensing == FRANKA_ESTIMATE:
        return (f"{run.sensing}, taken as coarse to about {FRANKA_ESTIMATE_ERROR_N:g} N and "
                f"{FRANKA_ESTIMATE_ERROR_NM:g} N m (not measured here; the force test's intervals are widened by it)")
    return run.sensing


def _same_cell(replay: ReplayWrench, member: ReplayWrench, source: EpisodeSource) -> None:
    """Refuse a robot ensemble member simulated unlike the replay it perturbs (another engine, physics rate or
    solver): its differences would be the simulator's, not the cell's. Regression: a benchmark replayed in
    MuJoCo with its members in PyBullet read a 1.67x force scale against the hands."""
    if replay.record is None or member.record is None:
        return
    if (mismatch := cell_mismatch(replay.record, member.record)) is not None:
        key, mine, theirs = mismatch
        raise InputError(f"this robot ensemble member was simulated with {key} {theirs!r}, the replay with "
                         f"{mine!r}; re-run replay --ensemble with the replay's settings", file=source_name(source))


def _same_plan(first: Replayed | Executed, member: EpisodeSource) -> None:
    """Refuse a robot run of another kind or plan than the recording it joins (whose stage record is ``first``): a
    simulated replay among executions (or the other way round), or the execution of another trajectory, arm or
    skill (``execute --repeat`` numbers its runs; a stale one of an earlier series would test another motion)."""
    with open_source(member) as ep:
        other = ep.metadata.stage
    if isinstance(first, Executed) != isinstance(other, Executed):
        kinds = ("an execution", "a simulated replay")
        raise InputError(f"this robot run is {kinds[isinstance(other, Replayed)]}, the run it joins is "
                         f"{kinds[isinstance(first, Replayed)]}", file=source_name(member))
    if isinstance(first, Executed) and isinstance(other, Executed):
        def plan_length(r: Executed) -> int:  # the junctions differ with where each run found the arm
            return r.commands_planned - r.lead_in_commands - r.lead_out_commands

        for key, mine, theirs in (("arm", first.arm, other.arm), ("skill", first.skill, other.skill),
                                  ("robot", first.robot, other.robot),
                                  ("planned commands", plan_length(first), plan_length(other))):
            if mine != theirs:
                raise InputError(f"this execution differs from the one it repeats in its {key} ({theirs!r}, not "
                                 f"{mine!r})", file=source_name(member))
        if Path(first.retimed).name != Path(other.retimed).name:
            raise InputError(f"this execution ran {Path(other.retimed).name}, the one it repeats ran "
                             f"{Path(first.retimed).name}", file=source_name(member))


SAME_REFLEX_S = 0.1
"""A perturbed run's reflex this close after the plain replay's (robot time) is the same stop, not a failure of
its own: the runs differ by micrometres and a millisecond of timing."""


def _member_failures(expected: list[ExpectedEvent], members: list[ReplayWrench], checks: list[EventCheck],
                     reflexes: list | None = None) -> list[str]:
    """Events the plain replay re-enacted that a perturbed robot run failed, or a reflex of the run's before any
    of the plain replay's ``reflexes`` (one line each). Regression: a run stopped by the plain replay's own
    reflex, at the same 56.72 s, was listed as failing "where this one did not"."""
    ok = {(c.kind, c.hand, round(c.demo_t, 2)) for c in checks if not c.failed}
    plain_stop = min((r.time for r in reflexes or []), default=np.inf)
    out = []
    for j, member in enumerate(members, 1):
        own = list(getattr(member.record, "reflexes", []) or [])
        if own:
            r = own[0]
            if r.time + SAME_REFLEX_S < plain_stop:
                out.append(f"run {j}: Franka's reflex ({r.arm} {r.quantity} {r.value:+.1f}) at robot {r.time:.2f} s")
            continue
        for c in replay_event_checks(expected, member):
            if c.failed and (c.kind, c.hand, round(c.demo_t, 2)) in ok:
                out.append(f"run {j}: {c.hand} {c.kind} at demo {c.demo_t:.2f} s {c.status.replace('_', ' ')}")
                break
    return out


def _gravity_tcp(replayed: EpisodeSource, hand: str = "right") -> tuple[np.ndarray, np.ndarray]:
    """``(t, (N, 3))``: gravity (m/s^2) in the replayed arm's TCP frame at its samples."""
    from ..episode.stages import base_poses
    from ..transforms import matrix_from_xyzquat
    from ..wrench import GRAVITY_WORLD

    with open_source(replayed) as ep:
        t, tcp = load_stream(ep, f"{hand}/tcp_pose")
        R_world_base = base_poses(ep.metadata.stage)[hand][:3, :3]
    R = R_world_base @ matrix_from_xyzquat(tcp)[:, :3, :3]
    return t, np.einsum("nji,j->ni", R, np.asarray(GRAVITY_WORLD, float))


def ensemble_traces(robot: list[ReplayWrench], reference: list[DemoWrench], base: ReplayWrench,
                    base_source: EpisodeSource, bandwidth_hz: float = COMPARE_BANDWIDTH_HZ,
                    hand: str = "right", T_tcp_G: np.ndarray | None = None) -> list[SkillTrace]:
    """Every run's contact wrench in the TCP frame on one demo-time grid per skill (``GRID_HZ``), robot runs
    first; a grid point is kept only where every run has a comparable sample (no trigger interval, no move
    without a demo counterpart, before any run's end) outside each run's first and last ``1 / bandwidth_hz``
    seconds, and for the reference as far from its trigger intervals. Regressions: the zero-phase filter's edge
    keeps a run's first sample, and a replay starts with the arm accelerating at up to 20 rad/s^2 from rest,
    where the tare's one-sided differences leave 3-9 N for a few steps (both engines): the robot ensemble's peak
    force in the first idle skill read 0.6-0.8 N above the hands' on every MuJoCo demo of seed 5100 measured;
    and the filter smears what the trigger replacement leaves: a release trigger's spike read 0.49 N of peak
    force in the last idle skill of seed 8100's second MuJoCo demo, 10 ms before the interval.

    The gravity regressor of each skill is the reference's tared gravity
    (:attr:`.demo_wrench.DemoWrench.tared_gravity_G`, through the believed ``T_tcp_G``) where it has one: a
    payload-mass error of the demo survives its re-tares only along that (else the robot's gravity in its TCP
    frame). The reference runs share one measurement (:mod:`tacumi_transfer.sim.reenact`), so the first one's
    tared gravity, drift bow and mount jacobian serve them all."""
    from ..replay.wrench import ROBOT_SENSOR_FRAME
    from ..robots import default_gripper

    T_tcp_R = default_gripper().T("tcp", ROBOT_SENSOR_FRAME)
    t_g, g = _gravity_tcp(base_source, hand)
    first = reference[0] if reference else None
    tared_gravity = None  # the reference's tared gravity in the TCP frame, on its own clock
    if first is not None and first.tared_gravity_G is not None and T_tcp_G is not None:
        tared_gravity = first.tared_gravity_G @ np.asarray(T_tcp_G, float)[:3, :3].T
    jacobian_f = None  # the reference's mount jacobian, low-passed as its wrench (flattened to 18 columns)
    if first is not None and first.mount_jacobian_G is not None:
        jacobian_f = zero_phase_lowpass(first.mount_jacobian_G.reshape(len(first.time), -1), first.rate_hz,
                                        bandwidth_hz)
    robot_f = [zero_phase_lowpass(r.wrench_R, r.rate_hz, bandwidth_hz) for r in robot]
    ref_f = [zero_phase_lowpass(d.wrench_R, d.rate_hz, bandwidth_hz) for d in reference]
    edge_s = 1.0 / bandwidth_hz
    near_trigger = [_dilate(d.time, d.excluded, edge_s) for d in reference]
    out = []
    for i, skill in enumerate(base.skills):
        grid = np.arange(skill.demo_start, skill.demo_end, 1.0 / GRID_HZ)
        if len(grid) < 10:
            continue
        keep = np.ones(len(grid), dtype=bool)
        rows = []
        for r, w in zip(robot, robot_f, strict=True):
            k = np.searchsorted(r.demo_time, grid)
            keep &= k < len(r.demo_time)
            k = np.minimum(k, len(r.demo_time) - 1)
            if r.unmapped is not None:
                keep &= ~r.unmapped[k]
            keep &= (r.time[k] >= r.time[0] + edge_s) & (r.time[k] <= r.time[-1] - edge_s)
            rows.append(w[k])
        for d, w, near in zip(reference, ref_f, near_trigger, strict=True):
            k = np.clip(np.searchsorted(d.time, grid), 0, len(d.time) - 1)
            keep &= ~near[k] & (grid >= d.time[0] + edge_s) & (grid <= d.time[-1] - edge_s)
            rows.append(np.stack([np.interp(grid, d.time, w[:, a]) for a in range(6)], axis=1))
        if keep.sum() < 10:
            continue
        k_base = np.minimum(np.searchsorted(base.demo_time, grid[keep]), len(base.demo_time) - 1)
        if tared_gravity is not None:  # what of a demo-side payload error survives its re-tares
            gravity = np.stack([np.interp(grid[keep], reference[0].time, tared_gravity[:, a]) for a in range(3)],
                               axis=1)
        else:
            gravity = np.stack([np.interp(base.time[k_base], t_g, g[:, a]) for a in range(3)], axis=1)
        W = map_wrench(T_tcp_R, np.stack([r[keep] for r in rows]).reshape(-1, 6)).reshape(len(rows), -1, 6)
        bow = None
        if first is not None and first.drift_gap_G is not None:
            bow = np.stack([np.interp(grid[keep], first.time, first.drift_gap_G[:, a]) for a in range(6)], axis=1)
        jacobian = (None if jacobian_f is None or first is None
                    else interpolate_columns(first.time, jacobian_f, grid[keep]).reshape(-1, 6, 3))
        out.append(SkillTrace(i, skill.class_name, skill.demo_start, skill.demo_end, grid[keep], W, gravity, bow,
                              jacobian))
    return out


class _MappedOnce:
    """:func:`mapped_demo_wrench` once per (source, rig) within one comparison: a fault that leaves the rig as it
    is (an F/T gain is the robot's side) reads the demo, its re-enactments and its population through the same rig
    object as the calibrated variant, so each is mapped once instead of once per variant."""

    def __init__(self, options: DemoWrenchOptions) -> None:
        self.options = options
        self._done: dict[tuple[int, int, bool], tuple[object, RigCalibration, DemoWrench]] = {}

    def __call__(self, source: EpisodeSource, rig: RigCalibration, *, mount_jacobian: bool = True) -> DemoWrench:
        key = (id(source), id(rig), mount_jacobian)
        if key not in self._done:  # the key's objects are kept alive beside the result, so no id is reused
            self._done[key] = (source, rig, mapped_demo_wrench(source, rig, self.options,
                                                               mount_jacobian=mount_jacobian))
        return self._done[key][2]


def population_reference_test(traces: list[SkillTrace], n_robot: int, population: Sequence[EpisodeSource],
                              rig: RigCalibration, options: DemoWrenchOptions = DemoWrenchOptions(),
                              bandwidth_hz: float = COMPARE_BANDWIDTH_HZ, *, alpha: float = DEFAULT_ALPHA,
                              robot_error: tuple[float, float] | None = None,
                              mapped: Callable[[EpisodeSource, RigCalibration], DemoWrench] | None = None
                              ) -> EnsembleTest:
    """The robot's runs (the first ``n_robot`` of each skill's ``traces``) tested against the task's population
    (:mod:`.population`): each other demo's measured wrench through ``rig`` into the TCP frame, low-passed as the
    runs are, on the skill its labels match to each skill of the demo, away from its trigger intervals and its ends
    by ``1 / bandwidth_hz``, and its statistics computed there. ``mapped``: how a demo's wrench is mapped
    (default :func:`mapped_demo_wrench` with ``options``; :func:`compare_episodes` passes its per-rig cache)."""
    from ..replay.wrench import ROBOT_SENSOR_FRAME
    from ..robots import default_gripper
    from .ensemble import skill_features
    from .population import PopulationSkill, match_skills, population_test

    T_tcp_R = default_gripper().T("tcp", ROBOT_SENSOR_FRAME)
    mapped = mapped or _MappedOnce(options)
    skills = [PopulationSkill(s.index, s.class_name, s.demo_start, s.demo_end) for s in traces]
    robot = np.stack([skill_features(s.wrench_tcp[:n_robot], s.demo_time) for s in traces], axis=1)
    query = [(s.class_name, s.demo_start, s.demo_end) for s in traces]
    pop = np.full((len(population), len(traces), robot.shape[2]), np.nan)
    edge_s = 1.0 / bandwidth_hz
    for i, source in enumerate(population):
        with open_source(source) as ep:
            labels = ep.labels
        if labels is None or not labels.segments:
            raise InputError("a population demo needs its skill labels", file=source_name(source))
        segments = [(EVENT_CLASSES[g.class_id], g.start, g.end) for g in labels.segments]
        d = mapped(source, rig)
        w = zero_phase_lowpass(d.wrench_R, d.rate_hz, bandwidth_hz)
        near = _dilate(d.time, d.excluded, edge_s)
        for k, m in enumerate(match_skills(query, segments)):
            if m is None:
                continue
            grid = np.arange(segments[m][1], segments[m][2], 1.0 / GRID_HZ)
            at = np.clip(np.searchsorted(d.time, grid), 0, len(d.time) - 1)
            keep = ~near[at] & (grid >= d.time[0] + edge_s) & (grid <= d.time[-1] - edge_s)
            if keep.sum() < 10:
                continue
            W = np.stack([np.interp(grid[keep], d.time, w[:, a]) for a in range(6)], axis=1)
            pop[i, k] = skill_features(map_wrench(T_tcp_R, W)[None], grid[keep])[0]
    return population_test(skills, robot, pop, alpha=alpha, robot_error=robot_error)


def _dilate(t: np.ndarray, mask: np.ndarray, by_s: float) -> np.ndarray:
    """``mask`` (on times ``t``) grown by ``by_s`` seconds on both sides of each of its runs."""
    out = mask.copy()
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(int), [0]])))
    for start, end in zip(edges[::2], edges[1::2], strict=True):
        out |= (t >= t[start] - by_s) & (t <= t[end - 1] + by_s)
    return out


def ensemble_mount_samples(traces: list[SkillTrace], n_robot: int, rig: RigCalibration,
                           demo_bias_sd_G: np.ndarray | None = None,
                           free_sd_G: np.ndarray | None = None) -> MountSamples:
    """The mount estimate's pairs from the two ensembles' mean wrenches (chaos averaged out by each ensemble):
    the reference's in {G} through the believed mount, the robot's in the TCP frame. The reference members share
    the demo's measurement (:mod:`tacumi_transfer.sim.reenact`), so its error is theirs: ``demo_bias_sd_G``
    (:attr:`.demo_wrench.DemoWrench.measurement_sd_G`) where the traces carry no drift bow, else ``free_sd_G``
    (:attr:`.demo_wrench.DemoWrench.free_sd_G`) beside the bow, as the force test draws it. Regression: the total
    sd holds the bow's RMS, so drawing it beside the bow counted the drift twice; measured against the simulator's
    truth on 39 three-clip MuJoCo demos (seeds 12500-13500: the rotation about x that the demo's measurement alone
    makes of the mount, fitted between its measured and its true contact wrench, sd 0.98 deg), the intervals were
    1.9-2.3 times too wide with it (the error over the draws' sd: sd 0.44-0.52), 1.7-2 times without it (0.49-0.60;
    none beyond 1.96 either way)."""
    from ..replay.wrench import ROBOT_SENSOR_FRAME
    from ..robots import default_gripper

    T_R_tcp = np.linalg.inv(default_gripper().T("tcp", ROBOT_SENSOR_FRAME))
    robot_R = map_wrench(T_R_tcp, np.concatenate([s.wrench_tcp[:n_robot].mean(0) for s in traces]))
    reference_G = map_wrench(np.linalg.inv(rig.T_R_G) @ T_R_tcp,
                             np.concatenate([s.wrench_tcp[n_robot:].mean(0) for s in traces]))
    bows = [s.reference_bow_G for s in traces if s.reference_bow_G is not None]
    jacobians = [s.reference_mount_jacobian_G for s in traces if s.reference_mount_jacobian_G is not None]
    bow = np.concatenate(bows) if bows and len(bows) == len(traces) else None
    return mount_samples(reference_G, robot_R, rig.T_tcp_G, np.linalg.inv(T_R_tcp),
                         np.concatenate([s.demo_time for s in traces]),
                         free_sd_G if bow is not None and free_sd_G is not None else demo_bias_sd_G, bow,
                         np.concatenate(jacobians) if jacobians and len(jacobians) == len(traces) else None)


def re_enacted_samples(comparison: WrenchComparison, checks: list[EventCheck],
                       limits: list[LimitCheck]) -> np.ndarray:
    """(M,) the compared samples the robot re-enacts: before the first failed task event, outside every cell limit."""
    failure = first_failure(checks)
    keep = outside_limits(comparison.demo_time, limits)
    return keep if failure is None else keep & (comparison.demo_time < failure.demo_t)


def re_enactable(comparison: WrenchComparison, keep: np.ndarray, thresholds: VerdictThresholds | None = None) -> dict:
    """The force NRMSE over the samples ``keep`` (:func:`re_enacted_samples`: no failed event, no cell limit),
    the replay's fidelity beside the whole recording's; normalised by the whole demo's ranges, as the overall
    figure. The skill median is over the skills no failed event or cell limit marked."""
    thresholds = thresholds or VerdictThresholds()
    skills = [s for s in comparison.skills if not s.note]
    out: dict[str, float | int | None] = {"samples": int(keep.sum()), "of_samples": len(keep), "skills": len(skills),
                                          "of_skills": len(comparison.skills), "force_nrmse": None,
                                          "skill_median": None}
    if keep.sum() >= 3:
        part = compare_skill(-1, "re-enactable", float(comparison.demo_time[keep].min()),
                             float(comparison.demo_time[keep].max()), comparison.demo[keep], comparison.replay[keep],
                             signal_ranges(comparison.demo, thresholds), thresholds)
        out["force_nrmse"] = part.force_nrmse
    if skills:
        out["skill_median"] = float(np.median([s.force_nrmse for s in skills]))
    return out


def comparison_mount_samples(comparison: WrenchComparison, rig: RigCalibration, keep: np.ndarray,
                             demo_bias_sd_G: np.ndarray | None = None) -> MountSamples:
    """The comparison's paired samples ``keep`` for the mount estimate (:func:`re_enacted_samples`: up to the
    first failed task event, outside the robot cell's limits, :mod:`.embodiment`)."""
    from ..replay.wrench import ROBOT_SENSOR_FRAME
    from ..robots import default_gripper

    T_tcp_R = default_gripper().T("tcp", ROBOT_SENSOR_FRAME)
    if comparison.demo_G is None:
        raise ValueError("the comparison kept no demo wrench in the sensor frame (demo_G) for the mount estimate")
    jacobian = None if comparison.demo_jacobian_G is None else comparison.demo_jacobian_G[keep]
    return mount_samples(comparison.demo_G[keep], comparison.replay[keep], rig.T_tcp_G, T_tcp_R,
                         comparison.demo_time[keep], demo_bias_sd_G, demo_jacobian_G=jacobian)


def expected_events(demo: EpisodeSource) -> list[ExpectedEvent]:
    """The demo's task events from its labels and triggers (:mod:`.events`)."""
    with open_source(demo) as ep:
        labels = ep.labels
    if labels is None:
        raise InputError("the demo has no labels: its grasps and releases are not known", file=source_name(demo))
    return demo_events(labels.frame_timestamps, labels.frame_class_ids, labels.triggers)


def replay_event_checks(expected: list[ExpectedEvent], replay: ReplayWrench) -> list[EventCheck]:
    """The demo's expected task events (:func:`expected_events`) against the replay's (:mod:`.events`)."""
    events = [] if replay.record is None else replay.record.events
    return check_events(expected, events, replay.time, replay.demo_time)


def skills_above_floor(comparison: WrenchComparison, floor_per_skill: dict[int, float],
                       thresholds: VerdictThresholds = VerdictThresholds()) -> int:
    """Skills whose force NRMSE exceeds both twice their repeatability floor and ``match_nrmse``:
    the mismatches the simulator's own sensitivity cannot explain."""
    return int(sum(s.force_nrmse > max(2.0 * floor_per_skill.get(s.index, 0.0), thresholds.match_nrmse)
                   for s in comparison.skills))


def repeatability_floor(replayed_path: EpisodeSource, nudged_path: EpisodeSource, *,
                        bandwidth_hz: float = COMPARE_BANDWIDTH_HZ,
                        thresholds: VerdictThresholds = VerdictThresholds()) -> WrenchComparison:
    """The same metrics between two replays of one retimed file, one nudged (``replay --nudge-um``).

    A contact-rich cable in a constraint solver is sensitive to its path well below any
    calibration's accuracy (a 10 um shift of one hand moves this world's demo forces by a force
    NRMSE of about 0.09), so no replay can agree with a demo better than it agrees with itself
    nudged: this is the floor under every mismatch figure. Both share the robot clock, so the
    nudged replay plays the reference on robot time.
    """
    replay = replay_wrench(replayed_path)
    nudged = replay_wrench(nudged_path)
    if len(nudged.time) != len(replay.time) or nudged.skills != replay.skills:
        raise InputError("the two replays do not come from the same retimed file", file=source_name(nudged_path))
    reference = DemoWrench(nudged.time, nudged.wrench_R, np.zeros(len(nudged.time), dtype=bool), nudged.rate_hz)
    on_robot_clock = ReplayWrench(replay.time, replay.time, replay.wrench_R, replay.rate_hz, replay.skills)
    return compare_wrenches(reference, on_robot_clock, bandwidth_hz=bandwidth_hz, thresholds=thresholds)


def sensitivity(calibrated: WrenchComparison, injected: WrenchComparison) -> dict:
    """How much an injected error moved the comparison: per-axis NRMSE ratios (injected / calibrated)
    and the headline NRMSE ratios."""
    return {"nrmse_ratio": {a: injected.overall.nrmse[a] / max(calibrated.overall.nrmse[a], 1e-12)
                           for a in calibrated.overall.nrmse},
           "force_nrmse_ratio": injected.overall.force_nrmse / max(calibrated.overall.force_nrmse, 1e-12),
           "torque_nrmse_ratio": injected.overall.torque_nrmse / max(calibrated.overall.torque_nrmse, 1e-12)}
