"""The pipeline's stages as plain objects: inputs in, a typed report out, shared by the CLI and the demo.

Each stage is a dataclass of its inputs (paths or in-memory episodes, calibration files,
options in SI units) with :meth:`run`, which calls the library API and returns a report.
Every report gives :meth:`summary` (strict-JSON data: what ``--json`` prints and the demo's
``summary.json`` holds) and :meth:`command` (the ``tacumi-transfer`` line that reruns the
stage on its own), so nobody copies command lines or file names by hand.
"""

from __future__ import annotations

import os
import shlex
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, Generic, Protocol, TypeVar

import numpy as np

from .._atomic import output_problem, write_text_atomic
from ..conventions import (
    COMPARE_BANDWIDTH_HZ,
    DEFAULT_ALPHA,
    DEFAULT_COMMON_RATE_HZ,
    DEFAULT_PHYSICS_RATE_HZ,
    DEFAULT_SMOOTH_HZ,
    DEFAULT_SOLVER_ITERATIONS,
    ENGINES,
    ENSEMBLE_BASE_SD_M,
    ENSEMBLE_JITTER_S,
    HANDS,
)
from ..episode.checks import DEFAULT_MAX_GAP_FRAMES
from ..episode.io import EpisodeSource, source_name
from ..errors import InputError
from ..jsonio import dumps
from .options import number, option, option_args

if TYPE_CHECKING:  # the reports' types; their modules load only where a stage runs
    from ..calibration.files import BoardCalibration, FtCalibration, PivotCalibration, TrackerCalibration
    from ..calibration.rig import RigCalibration
    from ..calibration.suggest import SuggestedPose
    from ..calibration.suggest_hand_eye import SuggestedHandEyePose
    from ..compare.api import Ensembles, WrenchComparison
    from ..compare.engines import CellRuns, EngineAgreement
    from ..episode.model import Episode
    from ..mapping.api import MappingResult
    from ..replay.api import ReplayResult
    from ..retiming.api import RetimedTrajectory
    from ..sim.board import BoardLayout
    from ..sim.reenact import ReenactSpec
    from ..sync.episode_sync import SyncReport as SyncStatistics

PROG = "tacumi-transfer"
MAX_GAP_HELP = "largest allowed gap between samples, in nominal sample periods (inf accepts any gap)"
"""``--max-gap-frames`` of ``info``, ``validate`` and ``sync``: one rule, :data:`DEFAULT_MAX_GAP_FRAMES`."""


def _robot_names() -> list[str]:
    from ..robots import robot_names

    return robot_names() or ["panda"]


def _q(value: object) -> str:
    return shlex.quote(str(value))


# --- tracker latency specs ----------------------------------------------------------------------

def parse_latency(text: str | None) -> dict[str, float | str]:
    """``--tracker-latency-ms``: ``MS`` or ``auto`` for both hands, or ``left=MS|auto,right=MS|auto``.

    Returns seconds (or ``"auto"``) per hand; a hand not named gets 0.
    """
    if text is None or str(text).strip() == "":
        return {}
    text = str(text).strip()

    def value(v: str, hand: str | None) -> float | str:
        v = v.strip().lower()
        if v == "auto":
            return "auto"
        try:
            ms = float(v)
        except ValueError:
            ms = float("nan")
        if not np.isfinite(ms) or not 0.0 <= ms <= 1000.0:
            raise InputError(f"--tracker-latency-ms wants milliseconds within 0-1000 or 'auto'"
                             f"{' for the ' + hand + ' hand' if hand else ''}, got {v!r}")
        return ms * 1e-3

    if "=" not in text:
        v = value(text, None)
        return {h: v for h in HANDS}
    out: dict[str, float | str] = {}
    for part in text.split(","):
        hand, sep, v = part.partition("=")
        hand = hand.strip()
        if not sep or hand not in HANDS or hand in out:
            raise InputError(f"--tracker-latency-ms wants MS, auto, or left=MS|auto,right=MS|auto; got {text!r}")
        out[hand] = value(v, hand)
    return out


def format_latency(spec: dict[str, float | str]) -> str | None:
    if not spec:
        return None

    def one(v: float | str) -> str:
        return "auto" if v == "auto" else f"{float(v) * 1e3:g}"

    if set(spec) == set(HANDS) and spec["left"] == spec["right"]:
        return one(spec["left"])
    return ",".join(f"{h}={one(spec[h])}" for h in HANDS if h in spec)


def _check_out(path: Path | None, *, what: str = "--out") -> None:
    """Refuse an output path that cannot be written, before any work (:func:`output_problem`)."""
    problem = None if path is None else output_problem(path)
    if problem:
        raise InputError(f"{what} {problem}", file=str(path))


# --- reports ------------------------------------------------------------------------------------

class Stage(Protocol):
    """What every stage gives besides its ``run()``: the command line that reruns it."""

    def command(self) -> str: ...


S = TypeVar("S", bound=Stage)


@dataclass
class StageReport(Generic[S]):
    """What a stage produced: ``summary()`` for machines, ``command()`` to rerun it."""

    stage: S

    def summary(self) -> dict:
        raise NotImplementedError

    def command(self) -> str:
        return self.stage.command()


# --- calibration ---------------------------------------------------------------------------------

@dataclass
class CalibrateStage:
    kind: str
    input: Path
    out: Path | None = None
    motion: Path | None = option(None, "--motion", "an episode of the robot moving each tracker "
                                 "(HAND/flange_pose on the robot's clock, HAND/tracker_pose on the tracker's): each "
                                 "tracker's latency, stored in the file and used by map where no other value is "
                                 "given", type=Path, metavar="EPISODE")
    """``tracker`` only."""
    suggest: int | None = option(None, "--suggest", "also propose N static poses to record next: those that most "
                                 "lower the largest uncertainty (payload, or hand-eye), with the intervals "
                                 "predicted after each", type=number(1, 100, integer=True), metavar="N")
    """``ft`` (:mod:`tacumi_transfer.calibration.suggest`) and ``tracker``
    (:mod:`tacumi_transfer.calibration.suggest_hand_eye`)."""
    robot: str = option("panda", "--robot", "the robot the suggested poses are for", choices=lambda: _robot_names())
    """With ``suggest`` only."""

    def command(self) -> str:
        cmd = f"{PROG} calibrate {self.kind} {_q(self.input)}" + option_args(self)
        return cmd + (f" --out {_q(self.out)}" if self.out else "")

    def run(self) -> CalibrateReport:
        from ..calibration import calibrate_board, calibrate_ft, calibrate_pivot, calibrate_tracker, save_calibration

        _check_out(self.out)
        runs: dict[str, Callable[..., Any]] = {"tracker": calibrate_tracker, "pivot": calibrate_pivot,
                                               "ft": calibrate_ft, "board": calibrate_board}
        if self.motion is not None and self.kind != "tracker":
            raise InputError(f"--motion measures tracker latencies: it is for calibrate tracker, not {self.kind}")
        cal = runs[self.kind](self.input, **({"motion": self.motion} if self.motion is not None else {}))
        suggestions: list[SuggestedPose | SuggestedHandEyePose] | None = None
        if self.suggest is not None:
            from ..calibration.api import suggest_ft, suggest_tracker

            if self.kind not in ("ft", "tracker"):
                raise InputError(f"--suggest proposes F/T or hand-eye calibration poses: it is for calibrate ft or "
                                 f"tracker, not {self.kind}")
            suggest = suggest_ft if self.kind == "ft" else suggest_tracker
            suggestions = [*suggest(self.input, self.suggest, robot=self.robot)]
        if self.out:
            save_calibration(self.out, cal)
        return CalibrateReport(self, cal, suggestions)


@dataclass
class CalibrateReport(StageReport[CalibrateStage]):
    calibration: TrackerCalibration | PivotCalibration | FtCalibration | BoardCalibration
    suggestions: list[SuggestedPose | SuggestedHandEyePose] | None = None
    """``--suggest N``: the poses to record next, each with the intervals predicted once it is recorded."""

    def summary(self) -> dict:
        from dataclasses import asdict

        out = self.calibration.model_dump() | ({"out": str(self.stage.out)} if self.stage.out else {})
        return out | ({"suggestions": [asdict(s) for s in self.suggestions]} if self.suggestions is not None else {})


# --- synthesis -----------------------------------------------------------------------------------

@dataclass
class SynthStage:
    out: Path
    domain: str = option("handheld", "--domain", "handheld demos, teleop robot demos (simulated Franka pair, slower "
                         "operator), or calibration sessions", choices=("handheld", "teleop", "calibration"))
    episodes: int = option(1, "--episodes", "demonstrations to generate", type=number(1, 10000, integer=True))
    seed: int = option(0, "--seed", "dataset seed; identical seeds give identical files",
                       type=number(0, 2**32 - 1, integer=True))
    camera: bool = option(True, "--no-camera", "skip the third-person camera stream (faster)")
    workers: int = option(1, "--workers", "processes generating episodes; files are the same for any number",
                          type=number(1, 256, integer=True))
    pairs: int = option(30, "--pairs", "calibration: hand-eye pose pairs", type=number(3, 10000, integer=True))
    val_episodes: int | None = option(None, "--val-episodes", "handheld: validation episodes (default ~10 %), "
                                      "taken before the test episodes", type=number(0, 10000, integer=True))
    test_episodes: int | None = option(None, "--test-episodes", "handheld: test episodes, the last ones (default "
                                       "~10 %; the paper-scale evaluation uses 6)",
                                       type=number(0, 10000, integer=True))
    engine: str = option(ENGINES[0], "--engine", "physics engine of the simulated world (mujoco needs the extra "
                         "[mujoco])", choices=ENGINES)

    def command(self) -> str:
        return f"{PROG} synth --out {_q(self.out)}" + option_args(self)

    def run(self, progress: bool = True, indices: list[int] | None = None) -> SynthReport:
        """``indices``: only those episodes are generated (resuming); the manifest lists all of them."""
        import time

        if self.domain not in ("handheld", "teleop", "calibration"):
            raise InputError(f"--domain must be handheld, teleop or calibration, got {self.domain!r}")
        if self.episodes < 1 or self.episodes > 10000:
            raise InputError(f"--episodes must lie within 1-10000, got {self.episodes}")
        if self.workers < 1:
            raise InputError(f"--workers must be at least 1, got {self.workers}")
        if not 3 <= self.pairs <= 10000:
            raise InputError(f"--pairs must lie within 3-10000, got {self.pairs}")
        if Path(self.out).exists() and not Path(self.out).is_dir():
            raise InputError("--out must be a folder", file=str(self.out))
        t0 = time.perf_counter()
        if self.domain == "calibration":
            from ..sim.calibration_sessions import write_calibration_sessions

            files = write_calibration_sessions(Path(self.out), seed=self.seed, n_pairs=self.pairs)
            return SynthReport(self, {k: str(v) for k, v in files.items()}, time.perf_counter() - t0)
        from ..sim.dataset import write_dataset
        from ..sim.engines import check_engine

        check_engine(self.engine)
        manifest = write_dataset(Path(self.out), self.domain, episodes=self.episodes, seed=self.seed,
                                 camera=self.camera, workers=self.workers, progress=progress, engine=self.engine,
                                 indices=indices, val_episodes=self.val_episodes, test_episodes=self.test_episodes)
        files = {"out": str(self.out), "episodes": [e.file for e in manifest.episodes],
                 "splits": {s: sum(e.split == s for e in manifest.episodes) for s in ("train", "val", "test")}}
        return SynthReport(self, files, time.perf_counter() - t0)


@dataclass
class SynthReport(StageReport[SynthStage]):
    files: dict
    wall_s: float

    def summary(self) -> dict:
        return self.files | {"wall_s": self.wall_s}


# --- sync ----------------------------------------------------------------------------------------

@dataclass
class SyncStage:
    episode: EpisodeSource
    out: Path | None = None
    rate_hz: float = option(DEFAULT_COMMON_RATE_HZ, "--rate", "common clock rate in Hz", type=number(0.1, 10000.0))
    method: str = option("bin_mean", "--method", "anti-alias rule for fast streams",
                         choices=("bin_mean", "lowpass"))
    offsets_s: dict[str, float] = field(default_factory=dict)
    max_gap_frames: float = option(DEFAULT_MAX_GAP_FRAMES, "--max-gap-frames", MAX_GAP_HELP,
                                   type=number(0, lo_open=True, allow_inf=True))
    """A gap longer than this many native periods is refused, as ``validate`` refuses it (``inf``: none)."""

    def command(self) -> str:
        cmd = f"{PROG} sync {_q(source_name(self.episode))} --out {_q(self.out)}" + option_args(self)
        return cmd + "".join(f" --offset {_q(f'{k}={v:g}')}" for k, v in self.offsets_s.items())

    def run(self) -> SyncReport:
        from ..episode.io import open_source, write_episode
        from ..sync import synchronise

        _check_out(self.out)
        with open_source(self.episode) as ep:  # open while the output is written: its frames are read then
            synced, report = synchronise(ep, rate_hz=self.rate_hz, offsets_s=self.offsets_s, method=self.method,
                                         max_gap_frames=self.max_gap_frames, lazy_images=self.out is not None)
            if self.out:
                write_episode(self.out, synced)
        return SyncReport(self, synced, report)


@dataclass
class SyncReport(StageReport[SyncStage]):
    episode: Episode
    """The synchronised episode; where it was written, its image streams were streamed into the output
    (read the output's pixels, not these)."""
    report: SyncStatistics

    def summary(self) -> dict:
        from dataclasses import asdict

        r = self.report
        return {"out": None if self.stage.out is None else str(self.stage.out), "rate_hz": r.rate_hz,
                "frames": r.frames, "t_start": r.t_start, "t_end": r.t_end, "offsets_s": dict(self.stage.offsets_s),
                "streams": [asdict(s) for s in r.streams]}


# --- map -----------------------------------------------------------------------------------------

@dataclass
class MapStage:
    episode: EpisodeSource
    calibrations: list[Path]
    out: Path | None = None
    latency: dict[str, float | str] = field(default_factory=dict)
    placement: Path | None = option(None, "--placement", "robot base placement YAML (default "
                                    "robots/placement.yaml)", type=Path, show_default=False)
    search_base: bool = option(False, "--search-base", "search each base pose for reachability")
    rate_hz: float = option(60.0, "--rate", "mapping clock in Hz", type=number(1.0, 1000.0))
    robot: str = option("panda", "--robot", "robot model", choices=lambda: _robot_names())
    smooth_hz: float = option(DEFAULT_SMOOTH_HZ, "--smooth-hz", "zero-phase low-pass of the TCP paths before IK, "
                              "removing the tracker's jitter, in Hz (0: raw)", type=number(0.0, 500.0))

    def command(self) -> str:
        cmd = f"{PROG} map {_q(source_name(self.episode))}"
        cmd += "".join(f" --calibration {_q(c)}" for c in self.calibrations)
        lat = format_latency(self.latency)
        cmd += f" --tracker-latency-ms {lat}" if lat else ""
        cmd += option_args(self)
        return cmd + (f" --out {_q(self.out)}" if self.out else "")

    def run(self) -> MapReport:
        from ..calibration.rig import RigCalibration
        from ..mapping import apply_latencies, map_episode, resolve_latencies, write_mapped
        from ..robots.placement import load_placement

        _check_out(self.out)
        rig = RigCalibration.from_files(self.calibrations, need=("tracker", "board"), stage="the mapping")
        placement = load_placement(self.placement) if self.placement else None
        latencies = resolve_latencies(self.latency, self.episode, rig)
        rig = apply_latencies(rig, latencies)
        result = map_episode(self.episode, rig, placement=placement, search=self.search_base, rate_hz=self.rate_hz,
                             robot=self.robot, smooth_hz=self.smooth_hz or None)
        if self.out:
            write_mapped(self.out, result)
        return MapReport(self, result, latencies)


@dataclass
class MapReport(StageReport[MapStage]):
    result: MappingResult
    latencies: dict

    def summary(self) -> dict:
        return self.result.report() | {"out": None if self.stage.out is None else str(self.stage.out),
                                       "tracker_latency": {h: e.as_dict() for h, e in self.latencies.items()}}


# --- retime --------------------------------------------------------------------------------------

@dataclass
class RetimeStage:
    mapped: EpisodeSource
    out: Path | None = None
    tolerance_mm: float = option(1.0, "--tolerance-mm", "TCP tracking tolerance in mm",
                                 type=number(0.0, 100.0, lo_open=True))
    speed: str = option("demo", "--speed", "demo: the demonstration's pace where the limits allow, never faster; "
                        "max: as fast as the limits allow", choices=("demo", "max"))
    stop_at_skills: bool = option(False, "--stop-at-skills", "come to rest at every skill boundary (default: only "
                                  "where the joint path breaks)")

    def command(self) -> str:
        return f"{PROG} retime {_q(source_name(self.mapped))} --out {_q(self.out)}" + option_args(self)

    def run(self) -> RetimeReport:
        import time

        from ..retiming import RetimeOptions, retime_mapped, write_retimed

        if not (np.isfinite(self.tolerance_mm) and 0.01 <= self.tolerance_mm <= 100.0):
            raise InputError(f"--tolerance-mm must lie within 0.01-100, got {self.tolerance_mm:g}")
        options = RetimeOptions(tolerance_m=self.tolerance_mm * 1e-3, speed=self.speed,
                                stop_at_skills=self.stop_at_skills)
        _check_out(self.out)
        t0 = time.perf_counter()
        traj, episode = retime_mapped(self.mapped, options=options)
        wall = time.perf_counter() - t0
        if self.out:
            write_retimed(self.out, episode)
        return RetimeReport(self, traj, episode, wall)


@dataclass
class RetimeReport(StageReport[RetimeStage]):
    trajectory: RetimedTrajectory
    episode: Episode
    wall_s: float

    def summary(self) -> dict:
        from ..mapping.api import mapping_warnings
        from ..retiming import check_limits
        from ..robots import load_robot

        traj = self.trajectory
        limits = load_robot(self.episode.metadata.stage.robot).limits
        errors = [max(s.max_tcp_error_mm.values()) for s in traj.skills]
        # what the mapping could not follow: the retimed record carries the mapping's report
        warnings = mapping_warnings(self.episode.metadata.stage.report)
        return {"out": None if self.stage.out is None else str(self.stage.out), "warnings": warnings,
                "speed": self.stage.speed, "stop_at_skills": self.stage.stop_at_skills,
                "demo_duration_s": float(traj.demo_time[-1] - traj.demo_time[0]),
                "robot_duration_s": float(traj.robot_time[-1]),
                "limit_ratio": {a: check_limits(q, limits=limits).__dict__ for a, q in traj.q.items()},
                "max_tcp_error_mm": traj.max_tcp_error_m * 1e3,
                "skills_within_tolerance": int(sum(e <= self.stage.tolerance_mm for e in errors)),
                "wall_s": self.wall_s,
                "pieces": [p.__dict__ for p in traj.pieces],
                "skills": [{"class": s.class_name, "demo_s": s.demo_end - s.demo_start,
                            "robot_s": s.robot_end - s.robot_start, "alpha": s.alpha,
                            "max_tcp_error_mm": s.max_tcp_error_mm, "stops_at_end": s.stops_at_end}
                           for s in traj.skills]}


# --- replay --------------------------------------------------------------------------------------

@dataclass
class ReplayStage:
    retimed: EpisodeSource
    out: Path | None = None
    config: Any = None
    scene: Path | None = None
    ensemble: Any = None
    """An :class:`~tacumi_transfer.replay.ensemble.EnsembleSpec`: also write K perturbed replays beside ``out``."""
    workers: int = 1

    def command(self) -> str:
        from ..replay import ReplayConfig

        c = self.config or ReplayConfig()
        cmd = f"{PROG} replay {_q(source_name(self.retimed))} --out {_q(self.out)}"
        cmd += f" --physics-rate {c.physics_rate_hz:g}" if c.physics_rate_hz != DEFAULT_PHYSICS_RATE_HZ else ""
        cmd += f" --solver-iterations {c.solver_iterations}" if c.solver_iterations != DEFAULT_SOLVER_ITERATIONS else ""
        cmd += f" --engine {c.engine}" if c.engine != "pybullet" else ""
        cmd += f" --camera-rate {c.camera.rate_hz:g}" if c.camera is not None else ""
        cmd += f" --nudge-um {c.nudge_m * 1e6:g}" if c.nudge_m else ""
        cmd += "".join(f" --drop-grasp {a}:{k}" for a, k in c.drop_grasps)
        if self.ensemble is not None:
            e = self.ensemble
            cmd += f" --ensemble {e.members}" + (f" --workers {self.workers}" if self.workers > 1 else "")
            cmd += f" --ensemble-base-um {e.base_sd_m * 1e6:g}" if e.base_sd_m != ENSEMBLE_BASE_SD_M else ""
            cmd += f" --ensemble-jitter-ms {e.jitter_s * 1e3:g}" if e.jitter_s != ENSEMBLE_JITTER_S else ""
        return cmd + (f" --scene {_q(self.scene)}" if self.scene else "")

    def run(self, progress: bool = False) -> ReplayReport:
        from ..replay import ReplayConfig, replay_retimed, write_replayed

        _check_out(self.out)
        layout = None
        if self.scene:
            layout = load_scene_file(self.scene)
        if self.ensemble is not None and (self.out is None or layout is not None
                                          or not isinstance(self.retimed, (str, os.PathLike))):
            raise InputError("--ensemble needs a retimed file, --out (its members are stored beside it) and the "
                             "episode's own scene")
        result, episode = replay_retimed(self.retimed, self.config or ReplayConfig(), scene=layout, progress=progress)
        if self.out:
            write_replayed(self.out, episode)
        members = []
        if self.ensemble is not None:
            from ..replay.ensemble import replay_ensemble

            assert self.out is not None and isinstance(self.retimed, (str, os.PathLike))  # checked above
            members = replay_ensemble(self.retimed, self.out, self.ensemble, self.config or ReplayConfig(),
                                      workers=self.workers, progress=progress)
        return ReplayReport(self, result, episode, [str(m) for m in members])


def load_scene_file(path: Path) -> BoardLayout:
    """A board layout YAML (``--scene``), validated like an episode's scene record."""
    from ..episode.stages import read_scene_file
    from ..sim.board import layout_from_dict

    return layout_from_dict(read_scene_file(path))


@dataclass
class ReplayReport(StageReport[ReplayStage]):
    result: ReplayResult
    episode: Episode
    members: list = field(default_factory=list)

    def summary(self) -> dict:
        return self.result.summary() | {"out": None if self.stage.out is None else str(self.stage.out),
                                        "ensemble": self.members}


# --- compare -------------------------------------------------------------------------------------

@dataclass
class CompareStage:
    demo: EpisodeSource
    replayed: EpisodeSource
    calibrations: list[Path]
    latency: dict[str, float | str] = field(default_factory=dict)
    inject_error: tuple[float, float, str] | None = None
    floor: EpisodeSource | None = None
    plots: Path | None = None
    bandwidth_hz: float = option(COMPARE_BANDWIDTH_HZ, "--bandwidth", "common low-pass in Hz (below the hand "
                                 "tremor band, 8-12 Hz)", type=number(0.1, 100.0))
    out: Path | None = None
    """Where the report (strict JSON, what ``--json`` prints) is written; None: nowhere."""
    samples_out: Path | None = None
    """Where the mount estimate's paired samples are written (``.npz``; a dataset pools them)."""
    faults: Any = None
    """:class:`~tacumi_transfer.compare.api.Faults` beside ``inject_error`` (F/T gain, payload-mass scale)."""
    ensemble: int | None = option(None, "--ensemble", "re-enact a simulated demo K times by its own hands as the "
                                  "force test's reference (stored beside REPLAYED in REPLAYED.ensemble/ and "
                                  "reused); robot runs: `replay --ensemble`", type=number(1, 64, integer=True),
                                  metavar="K")
    """None: use the members already stored beside the replay."""
    reference: str = option("auto", "--reference", "the force test's reference: the hands' re-enactments (stored "
                            "or --ensemble), or the demo itself against the robot's runs (auto: hands where there "
                            "are any)", choices=("auto", "hands", "demo"))
    alpha: float = option(DEFAULT_ALPHA, "--alpha", "family-wise error rate of the force test over a demo's skills",
                          type=number(0.001, 0.49))
    workers: int = 1
    population: Path | None = None
    """A dataset folder of demos of the same task: the force test's reference (its demos other than ``demo``),
    where nothing re-enacts the demo (:mod:`tacumi_transfer.compare.population`)."""
    other_engine: EpisodeSource | None = None
    """The same plan replayed in another engine (physics rate or solver), its members beside it: both cells rated
    against the same reference and against each other (:mod:`tacumi_transfer.compare.engines`)."""

    def command(self) -> str:
        cmd = f"{PROG} compare {_q(source_name(self.demo))} {_q(source_name(self.replayed))}"
        cmd += "".join(f" --calibration {_q(c)}" for c in self.calibrations)
        lat = format_latency(self.latency)
        cmd += f" --tracker-latency-ms {lat}" if lat else ""
        if self.inject_error is not None:
            deg, m, axis = self.inject_error
            cmd += f" --inject-error {deg:g},{m * 1e3:g},{axis}"
        f = self.faults
        cmd += f" --inject-ft-gain {f.ft_gain:g}" if f is not None and f.ft_gain is not None else ""
        cmd += f" --inject-mass-scale {f.mass_scale:g}" if f is not None and f.mass_scale is not None else ""
        cmd += option_args(self)
        cmd += f" --workers {self.workers}" if self.workers > 1 and self.ensemble else ""
        cmd += f" --floor {_q(source_name(self.floor))}" if self.floor is not None else ""
        cmd += f" --population {_q(self.population)}" if self.population is not None else ""
        if self.other_engine is not None:
            cmd += f" --other-engine {_q(source_name(self.other_engine))}"
        cmd += f" --out {_q(self.out)}" if self.out is not None else ""
        return cmd + (f" --plots {_q(self.plots)}" if self.plots else "")

    def ensembles(self) -> Ensembles:
        return _compare_ensembles(self)

    def run(self) -> CompareReport:
        from ..calibration.rig import RigCalibration
        from ..compare import compare_episodes, plot_comparison
        from ..mapping import apply_latencies, resolve_latencies

        rig = RigCalibration.from_files(self.calibrations, need=("tracker", "board", "ft"),
                                        stage="the wrench comparison")
        latencies = resolve_latencies(self.latency, self.demo, rig)
        rig = apply_latencies(rig, latencies)
        ensembles = self.ensembles()
        cells = self._cells(ensembles) if self.other_engine is not None else None  # refused before any long work
        results = compare_episodes(self.demo, self.replayed, rig, inject_error=self.inject_error,
                                   bandwidth_hz=self.bandwidth_hz, floor_replayed=self.floor, faults=self.faults,
                                   ensembles=ensembles)
        engines = self._engine_agreement(rig, results["calibrated"], ensembles, *cells) if cells else None
        plots = [str(p) for p in plot_comparison(results, Path(self.plots))] if self.plots else []
        report = CompareReport(self, results, latencies, plots, engines)
        if self.samples_out is not None:
            from ..compare.dataset import save_mount_samples

            save_mount_samples(self.samples_out, {n: samples for n, r in results.items()
                                                  if (samples := getattr(r, "mount_samples", None)) is not None})
        if self.out is not None:
            write_text_atomic(self.out, dumps(report.summary()))
        return report

    def _cells(self, ensembles: Ensembles) -> tuple[CellRuns, CellRuns]:
        """This replay's cell and the other engine's, each with its members; refused where they are one cell."""
        from ..compare.engines import cell_runs, check_two_cells
        from ..episode.members import robot_members

        other = self.other_engine
        assert other is not None
        a = cell_runs(self.replayed, list(ensembles.robot))
        b = cell_runs(other, robot_members(other) if isinstance(other, (str, Path)) else [])
        check_two_cells(a, b)
        return a, b

    def _engine_agreement(self, rig: RigCalibration, calibrated: WrenchComparison, ensembles: Ensembles,
                          a: CellRuns, b: CellRuns) -> EngineAgreement:
        """The other cell rated against the same reference, and both cells against each other."""
        from ..compare import compare_episodes
        from ..compare.engines import engine_agreement

        other = compare_episodes(self.demo, b.replayed, rig, bandwidth_hz=self.bandwidth_hz,
                                 ensembles=replace(ensembles, robot=list(b.members)))["calibrated"]

        def events(r: WrenchComparison) -> list[tuple[str, str, str]]:
            return [(e.kind, e.hand, e.status) for e in r.events]

        def verdict(r: WrenchComparison) -> str | None:
            return None if r.verdict is None else r.verdict.overall

        return engine_agreement(a, b, verdicts=(verdict(calibrated), verdict(other)),
                                events=(events(calibrated), events(other)), bandwidth_hz=self.bandwidth_hz,
                                alpha=self.alpha)


def _compare_ensembles(stage: CompareStage) -> Ensembles:
    """The runs a comparison tests (:class:`~tacumi_transfer.compare.api.Ensembles`): the robot members stored
    beside the replay; the hands' re-enactments stored there (made first when ``ensemble`` asks for them)."""
    from ..compare.api import Ensembles
    from ..episode.members import ensemble_dir, robot_members

    if stage.reference not in ("auto", "hands", "demo"):
        raise InputError(f"--reference wants auto, hands or demo, got {stage.reference!r}")
    if not (np.isfinite(stage.alpha) and 0.0 < stage.alpha < 0.5):
        raise InputError(f"--alpha must lie within (0, 0.5), got {stage.alpha:g}")
    if isinstance(stage.replayed, (str, Path)):
        robot = robot_members(stage.replayed)
        folder = ensemble_dir(stage.replayed)
    else:
        robot, folder = [], None
    reference = None
    if stage.reference != "demo" and folder is not None:
        if stage.ensemble:  # makes the missing members and re-makes those of another demo
            from ..sim.reenact import hand_ensemble

            if not isinstance(stage.demo, (str, Path)):
                raise InputError("the hands' re-enactments are made from a demo file")
            reference = hand_ensemble(stage.demo, folder, stage.ensemble, workers=stage.workers,
                                      spec=_reenact_spec(stage.replayed))
        else:
            reference = sorted(folder.glob("hands_[0-9][0-9].h5")) or None
            if reference is not None:
                from ..sim.reenact import member_digest, stored_member_matches

                digest = member_digest(stage.demo, _reenact_spec(stage.replayed))
                stale = [p for p in reference if not stored_member_matches(p, digest)]
                if stale:
                    raise InputError("a stored re-enactment is of another demo or was made another way; rerun "
                                     "with --ensemble K to make them anew", file=str(stale[0]))
    if stage.reference == "hands" and not reference:
        raise InputError("--reference hands needs the demo's re-enactments: give --ensemble K")
    population = None
    if stage.population is not None:
        population = _population(stage, Path(stage.population))
        reference = None
    return Ensembles(robot=list(robot), reference=reference, alpha=stage.alpha, population=population)


def _reenact_spec(replayed: EpisodeSource) -> ReenactSpec:
    """The hands' re-enactment spec for a replay: its drawn path error passes through the smoothing the replay's
    mapping applied (its stage record's ``smooth_hz``; None there: raw tracker paths)."""
    from ..episode.io import open_source
    from ..sim.reenact import ReenactSpec

    with open_source(replayed) as ep:
        record = ep.metadata.stage
    return ReenactSpec(smooth_hz=getattr(record, "smooth_hz", None))


def _population(stage: CompareStage, folder: Path) -> list[Path]:
    """The demos of ``--population FOLDER`` other than the demo under test (the same file, or one of its name)."""
    from ..episode.manifest import read_manifest

    if stage.ensemble:
        raise InputError("--population is the reference where nothing re-enacts the demo; --ensemble K makes the "
                         "hands' re-enactments: give one of them")
    if not folder.is_dir():
        raise InputError("--population must be a dataset folder of demos of the same task", file=str(folder))
    own = Path(source_name(stage.demo))
    demos = [p for p in read_manifest(folder).files(folder)
             if p.name != own.name and not (own.exists() and p.exists() and p.samefile(own))]
    if not demos:
        raise InputError("--population holds no demo other than the one under test", file=str(folder))
    return demos


@dataclass
class CompareReport(StageReport[CompareStage]):
    results: dict
    latencies: dict
    plots: list
    engines: Any = None
    """:class:`~tacumi_transfer.compare.engines.EngineAgreement` with ``--other-engine``, else None."""

    def summary(self) -> dict:
        out = ({name: r.summary() for name, r in self.results.items()}
               | {"plots": self.plots, "tracker_latency": {h: e.as_dict() for h, e in self.latencies.items()},
                  "command": self.stage.command()})  # what a resumed dataset compare checks (pipeline.batch)
        return out | ({"engine_agreement": self.engines.summary()} if self.engines is not None else {})


# --- viewer --------------------------------------------------------------------------------------

@dataclass
class ExportViewStage:
    episode: EpisodeSource
    out: Path
    fps: float = option(10.0, "--fps", "animation frames per second", type=number(0.1, 120.0))
    frames: int = option(150, "--frames", "at most this many frames", type=number(2, 100000, integer=True))

    def command(self) -> str:
        return f"{PROG} view {_q(source_name(self.episode))} --export {_q(self.out)}" + option_args(self)

    def run(self) -> ExportViewReport:
        from ..viewer import export_html, load_viewer_data

        _check_out(self.out, what="--export")
        data = load_viewer_data(self.episode, fps=self.fps, max_frames=self.frames)
        path = export_html(data, self.out)
        return ExportViewReport(self, path, len(data.time))


@dataclass
class ExportViewReport(StageReport[ExportViewStage]):
    path: Path
    frames: int

    def summary(self) -> dict:
        return {"out": str(self.path), "frames": self.frames, "bytes": Path(self.path).stat().st_size}
