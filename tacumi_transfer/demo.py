"""``tacumi-transfer demo``: the whole pipeline on the built-in simulated cable-mounting world.

Stages (each is also a command of its own; the demo prints them, from the stages
themselves): calibration sessions and calibrations -> handheld demos and teleop robot
demos (generated in parallel processes) -> sync, map, retime and replay of a demo on two
simulated robots -> per-skill wrench comparison, with the true calibration and with an
injected sensor-frame error -> every other handheld demo mapped, retimed, replayed and
compared as a dataset (the batch stages; the first demo's outputs seed them, so it is not
redone), with the rig's calibration (F/T mount, payload, force scale) pooled over all demos -> segmenter
trained on handheld episodes, scored on handheld and teleop episodes -> the HTML report, ``summary.json``
and a static 3-D replay page.

A killed demo resumes: rerunning the same command starts at the stage the kill interrupted
(:class:`DemoProgress`).

The demo alone knows the simulator's ground truth; it scores the stages against it for
the report (calibration errors, latencies, and the first demo's per-skill grasp forces beside its verdict:
:mod:`.compare.truth`), which no stage ever reads.
"""

from __future__ import annotations

import base64
import json
import os
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from ._atomic import folder_lock
from .conventions import ENGINES
from .jsonio import to_jsonable
from .pipeline import (
    CalibrateStage,
    CompareStage,
    ExportViewStage,
    MapStage,
    ReplayStage,
    RetimeStage,
    SyncStage,
    SynthStage,
    Workspace,
)
from .sim.engines import check_engine
from .transforms import transform_errors


@dataclass(frozen=True)
class DemoSize:
    handheld: int
    teleop: int
    epochs: int
    archs: tuple[str, ...]
    training_seeds: int = 1
    val_episodes: int | None = None
    test_episodes: int | None = None

    def seeds(self, seed: int) -> tuple[int, ...]:
        return tuple(seed + k for k in range(self.training_seeds))


DEFAULT_SIZE = DemoSize(handheld=5, teleop=2, epochs=15, archs=("bilstm", "mstcn_seq"))
FULL_SIZE = DemoSize(handheld=28, teleop=6, epochs=30, archs=("bilstm", "tcn", "transformer", "mstcn_seq"),
                     training_seeds=3, val_episodes=3, test_episodes=6)
"""About 30k handheld frames at 16.67 Hz, as the seed paper's dataset; 6 handheld test episodes, 3 training seeds."""

INJECTED_ERROR = (5.0, 0.01, "z")
"""The calibration error injected for the sensitivity check: 5 deg about the sensor z, 1 cm along x."""
ENSEMBLE_MEMBERS = 4
"""Perturbed robot replays beside the first demo's replay (in each engine): with the replay, the force test's 5
robot runs."""
HAND_MEMBERS = 8
"""The hands' re-enactments in the first demo's comparison, each along its own draw of the mapped path's error:
the spread the test counts for the robot's one mapped path is estimated from them (5 robot runs against 8 hands:
1 287 splits, smallest p 0.0008)."""
NUDGE_UM = 10.0
"""The repeatability replay's base shift (micrometres): far below any calibration's error."""
LATENCY: dict[str, float | str] = {"left": "auto", "right": "auto"}
"""Each tracker's latency from its own hand's F/T sensor where it has one."""


def run_demo(out: Path, *, seed: int = 0, full: bool = False, workers: int | None = None, grid: bool = False,
             engine: str = "pybullet") -> dict:
    """Run every stage into ``out`` and return the summary (also written to ``out/summary.json``).

    ``grid``: the segmentation stage trains the seed paper's six modality sets (not only "all four") for each
    of the size's paper architectures, so the report carries the whole of Tables I and II.
    """
    engine = check_engine(engine)  # before the workspace exists: a refused demo leaves no folder
    ws = Workspace(Path(out))
    with folder_lock(ws.root):  # a second demo into the same folder is refused, not interleaved
        return _run_demo(ws, seed, full, workers, grid, engine)


def _run_demo(ws: Workspace, seed: int, full: bool, workers: int | None, grid: bool, engine: str) -> dict:
    size = FULL_SIZE if full else DEFAULT_SIZE
    workers = workers or min(2, os.cpu_count() or 1)
    progress = DemoProgress.open(ws.root, {"seed": seed, "full": full, "grid": grid, "engine": engine})
    summary: dict = {"seed": seed, "engine": engine, "size": size.__dict__, "grid": grid, "stages": {}, "commands": []}
    images: dict[str, bytes] = {}
    progress.restore(summary, images)
    stages, commands = summary["stages"], summary["commands"]
    demo = ws.episode("handheld", 0)

    def report() -> None:
        view = ExportViewStage(ws.derived(demo, "replayed"), ws.viewer).run()
        stages["viewer"] = {"path": str(view.path), "bytes": view.summary()["bytes"]}
        commands.append(f"tacumi-transfer view {ws.derived(demo, 'replayed')}            # live, meshcat on 127.0.0.1")
        commands.append(view.command())
        summary["headline"] = _headline(stages)
        summary["wall_time_s"] = sum(summary["stage_wall_s"].values())
        from .report import write_report

        write_report(ws.root, to_jsonable(summary), images)

    steps: tuple[tuple[str, str, Any], ...] = (
        ("calibration", "calibration", lambda: _calibrate(ws, seed, stages, commands)),
        ("synthesis", f"synthesising {size.handheld} handheld + {size.teleop} teleop demos ({workers} processes)",
         lambda: _datasets(ws, seed, size, workers, stages, commands, engine, since=progress.created)),
        ("sync_map_retime", "sync, map, retime", lambda: _sync_map_retime(ws, demo, stages, commands)),
        ("replay", "replay on the simulated robot pair", lambda: _replay(ws, demo, stages, commands, workers, engine)),
        ("compare", "wrench comparison", lambda: _compare(ws, demo, stages, images, commands, workers)),
        ("dataset_transfer", f"every handheld demo as a dataset: map, retime, replay, compare ({workers} processes)",
         lambda: _dataset_transfer(ws, demo, workers, stages, commands, engine)),
        ("segmentation", "segmenter: train on handheld, score on handheld and teleop",
         lambda: _segmenter(ws, size, seed, stages, images, commands, grid)),
        ("report", "report and viewer", report),
    )
    if progress.done:
        summary["resumed_after"] = list(progress.done)
        print(f"resuming the demo in {ws.root} after {len(progress.done)} finished stages "
              f"({', '.join(progress.done)})", flush=True)
    with tqdm(total=len(steps), initial=len(progress.done), desc="demo", unit="stage") as bar:
        clock = _StageClock(bar, summary.setdefault("stage_wall_s", {}))
        for key, text, step in steps:
            if key in progress.done:
                continue
            clock.start(key, text)
            step()
            clock.done()
            progress.finished(key, summary, images)
    _print_summary(ws, summary, ws.root / "report.html")
    return summary


PROGRESS_NAME = ".demo_progress.json"
"""The demo's record of its finished stages, in its output folder (:class:`DemoProgress`)."""
RECORDED_KEYS = ("stages", "commands", "stage_wall_s", "headline", "wall_time_s")
"""The summary's parts that the finished stages made, which the record keeps (the rest follows from the options)."""


class DemoProgress:
    """The demo's finished stages, so that a rerun of the same command after a kill resumes after the last one.

    A ``demo --full`` runs for the better part of an hour; a laptop sleeps, a session drops, the OOM killer
    strikes. The record (``OUT/.demo_progress.json``, strict JSON, replaced atomically after every stage) holds
    the run's options, the stages finished and all they put into the summary: figures, commands, wall times and
    plots (base64 PNG). A rerun with the same options restores those and runs the rest; the stage a kill
    interrupted starts again, which is safe because every output is atomic, and the stages over many episodes
    skip what they finished (synthesis the episode files written since the record was created, the dataset
    transfer and the segmenter's training their own finished outputs). A finished demo's record stays, so a
    rerun only prints its summary again.

    A folder holding a demo of other options (its record, or the ``summary.json`` of a demo from before
    records) is refused with one line: its batch outputs would be taken for this run's.
    """

    def __init__(self, root: Path, options: dict, created: float, done: list[str], state: dict) -> None:
        self.path = Path(root) / PROGRESS_NAME
        self.options, self.created, self.done, self.state = options, created, done, state

    @classmethod
    def open(cls, root: Path, options: dict) -> DemoProgress:
        """The record in ``root`` if it is this run's, else a new one (written at once); others are refused."""
        from .errors import InputError

        root = Path(root)
        path = root / PROGRESS_NAME
        if path.exists():
            try:
                data = json.loads(path.read_text())
                theirs, created, done, state = data["options"], float(data["created"]), list(data["done"]), \
                    dict(data["state"])
            except (OSError, ValueError, KeyError, TypeError) as exc:
                raise InputError(f"unreadable demo progress record ({type(exc).__name__}); remove it to start "
                                 f"the demo again", file=str(path)) from None
            if theirs != options:
                raise InputError(f"this folder holds a demo run with {_describe(theirs)}, not {_describe(options)}; "
                                 f"rerun with those options (an unfinished demo resumes), or use another folder",
                                 file=str(root))
            return cls(root, options, created, done, state)
        previous = root / "summary.json"
        if previous.exists():
            try:
                old = json.loads(previous.read_text())
                theirs = {"seed": old["seed"], "full": old["size"]["handheld"] == FULL_SIZE.handheld,
                          "grid": old["grid"], "engine": old["engine"]}
            except (OSError, ValueError, KeyError, TypeError):
                theirs = None
            if theirs != options:
                what = "an unreadable demo summary" if theirs is None else f"a demo run with {_describe(theirs)}"
                raise InputError(f"this folder holds {what}, not {_describe(options)}; use another folder",
                                 file=str(root))
        progress = cls(root, options, time.time(), [], {})
        progress._write()
        return progress

    def restore(self, summary: dict, images: dict[str, bytes]) -> None:
        """Put the finished stages' part of the summary, and their plots, back into ``summary`` and ``images``."""
        for key in RECORDED_KEYS:
            if key in self.state:
                summary[key] = self.state[key]
        images.update({k: base64.b64decode(v) for k, v in self.state.get("images", {}).items()})

    def finished(self, stage: str, summary: dict, images: dict[str, bytes]) -> None:
        """Record ``stage`` as finished with the summary and plots as they stand after it."""
        self.done.append(stage)
        self.state = {k: v for k, v in to_jsonable(summary).items() if k in RECORDED_KEYS}
        self.state["images"] = {k: base64.b64encode(v).decode("ascii") for k, v in images.items()}
        self._write()

    def _write(self) -> None:
        from ._atomic import write_text_atomic
        from .jsonio import dumps

        write_text_atomic(self.path, dumps({"options": self.options, "created": self.created, "done": self.done,
                                            "state": self.state}, indent=None))


def _describe(options: dict) -> str:
    return (f"seed {options.get('seed')}, {'--full' if options.get('full') else 'the default size'}"
            f"{', --grid' if options.get('grid') else ''}, engine {options.get('engine')}")


class _StageClock:
    """The demo's progress bar, and each stage's wall time (s) into ``summary["stage_wall_s"]``."""

    def __init__(self, bar, wall: dict) -> None:
        self.bar, self.wall, self.t0 = bar, wall, 0.0
        self.key: str | None = None

    def start(self, key: str, text: str) -> None:
        self.key, self.t0 = key, time.perf_counter()
        self.bar.set_postfix_str(text)

    def done(self) -> None:
        self.wall[self.key] = time.perf_counter() - self.t0
        self.bar.update()


# --- stages -----------------------------------------------------------------------------------

def _calibrate(ws: Workspace, seed: int, stages: dict, commands: list) -> None:
    from .calibration.files import BoardCalibration, FtCalibration, PivotCalibration, TrackerCalibration

    sessions = SynthStage(ws.sessions, domain="calibration", seed=seed).run(progress=False)
    files = {k: Path(v) for k, v in sessions.files.items()}
    commands.append(sessions.command())
    truth = json.loads(files["ground_truth"].read_text())
    sources = {"tracker": files["hand_eye_episode"], "pivot": files["pivot_json"], "ft": files["ft_episode"],
               "board": files["board_json"]}
    cals = {}
    for kind, src in sources.items():
        report = CalibrateStage(kind, src, ws.calibration(kind)).run()
        cals[kind] = report.calibration
        commands.append(report.command())
    tracker, pivot, ft, board = cals["tracker"], cals["pivot"], cals["ft"], cals["board"]
    assert isinstance(tracker, TrackerCalibration) and isinstance(pivot, PivotCalibration)  # by their kinds
    assert isinstance(ft, FtCalibration) and isinstance(board, BoardCalibration)
    ex = transform_errors(np.array(tracker.T_flange_tracker), np.array(truth["T_flange_tracker"]))
    ey = transform_errors(np.array(tracker.T_base_world), np.array(truth["T_base_world"]))
    stages["calibrate_tracker"] = {
        "residual_rms_mm": tracker.residual_rms_mm, "residual_rms_deg": tracker.residual_rms_deg,
        "inliers": tracker.n_inliers, "pairs": tracker.n_samples,
        "X_error_deg": ex[0], "X_error_mm": ex[1], "Y_error_deg": ey[0], "Y_error_mm": ey[1],
        "interval": _transform_halfwidths(tracker.uncertainty)}
    stages["calibrate_pivot"] = {
        "residual_rms_mm": pivot.residual_rms_mm, "inliers": pivot.n_inliers, "poses": pivot.n_samples,
        "tcp_error_mm": float(np.linalg.norm(np.subtract(pivot.p_tracker_tcp, truth["p_tracker_tcp"])) * 1e3),
        "interval": None if pivot.uncertainty is None else
        {"tcp_mm": _widest(pivot.uncertainty.p_tracker_tcp) * 1e3}}
    stages["calibrate_ft"] = {
        "mass_kg": ft.mass, "mass_error_pct": 100 * (ft.mass / truth["mass"] - 1),
        "com_error_mm": float(np.linalg.norm(np.subtract(ft.com, truth["com"])) * 1e3),
        "force_bias_error_n": float(np.abs(np.subtract(ft.force_bias, truth["force_bias"])).max()),
        "interval": None if ft.uncertainty is None else
        {"mass_g": _widest([ft.uncertainty.mass]) * 1e3, "com_mm": _widest(ft.uncertainty.com) * 1e3,
         "force_bias_n": _widest(ft.uncertainty.force_bias)}}
    eb = transform_errors(np.array(board.T_vive_world), np.array(truth["T_vive_world"]))
    stages["calibrate_board"] = {"residual_rms_mm": board.residual_rms_mm, "error_deg": eb[0], "error_mm": eb[1],
                                 "interval": _transform_halfwidths(board.uncertainty)}


def _widest(intervals: list[list[float]]) -> float:
    """The largest half-width of ``[lo, hi]`` intervals."""
    return float(max((hi - lo) / 2 for lo, hi in intervals))


def _transform_halfwidths(uncertainty: dict | None) -> dict | None:
    """The widest 95 % half-widths over a calibration's transforms: rotation (deg), translation (mm), and the
    components the data do not determine."""
    if not uncertainty:
        return None
    return {"rotation_deg": max(_widest(u.rotation_ci_deg) for u in uncertainty.values()),
            "translation_mm": max(_widest(u.translation_ci_mm) for u in uncertainty.values()),
            "unidentifiable": sum(not ok for u in uncertainty.values() for ok in u.identifiable)}


def _datasets(ws: Workspace, seed: int, size: DemoSize, workers: int, stages: dict, commands: list,
              engine: str = "pybullet", since: float | None = None) -> None:
    """Both synthetic datasets; episode files this run already wrote (modified at or after ``since``, the
    demo's start, s since the epoch) are kept, so a killed synthesis resumes where it was."""
    t = time.perf_counter()
    # Teleop episodes run ~4x longer: they go first so the pool finishes together.
    for domain, n in (("teleop", size.teleop), ("handheld", size.handheld)):
        handheld = domain == "handheld"
        folder = ws.dataset(domain)
        todo = [i for i in range(n) if since is None or not _written_since(ws.episode(domain, i), since)]
        report = SynthStage(folder, domain=domain, episodes=n, seed=seed, workers=workers,
                            val_episodes=size.val_episodes if handheld else None,
                            test_episodes=size.test_episodes if handheld else None,
                            engine=engine).run(progress=False, indices=todo)
        commands.append(report.command())
    stages["synthesis"] = {"handheld_episodes": size.handheld, "teleop_episodes": size.teleop,
                           "wall_s": time.perf_counter() - t, "processes": workers}


def _written_since(path: Path, since: float) -> bool:
    """Whether ``path`` exists and was last written at or after ``since`` (s since the epoch)."""
    try:
        return path.stat().st_mtime >= since
    except FileNotFoundError:
        return False


def _sync_map_retime(ws: Workspace, demo: Path, stages: dict, commands: list) -> None:
    sync = SyncStage(demo, ws.derived(demo, "sync")).run()
    commands.append(sync.command())
    stages["sync"] = {"rate_hz": sync.report.rate_hz, "frames": sync.report.frames,
                      "dropped_tracker_frames": {s.key: s.dropped_frames for s in sync.report.streams
                                                 if "tracker" in s.key}}
    mapped = MapStage(demo, ws.calibrations("tracker", "board"), ws.derived(demo, "mapped"), LATENCY).run()
    commands.append(mapped.command())
    from .episode.io import open_episode

    with open_episode(demo) as ep:  # the demo scores against the generator's truth; the stages never read it
        truth = (ep.read_ground_truth() or {}).get("clock_offsets", {})
    stages["tracker_latency"] = {
        h: e.as_dict() | {"true_ms": float(truth[f"tracker_latency_{h}_s"]) * 1e3}
        for h, e in mapped.latencies.items() if f"tracker_latency_{h}_s" in truth}
    rep = mapped.result.report()
    stages["map"] = {
        arm: {
            k: r[k]
            for k in ("reached_fraction", "worst_position_residual_mm", "min_manipulability", "self_collision_frames")
        }
        | {"min_joint_margin_rad": min(r["min_joint_margin_rad"])}
        for arm, r in rep["arms"].items()
    } | {"arm_arm_collision_frames": rep["arm_arm_collision_frames"]}
    retimed = RetimeStage(ws.derived(demo, "mapped"), ws.derived(demo, "retimed")).run()
    commands.append(retimed.command())
    r = retimed.summary()
    errors = [max(s["max_tcp_error_mm"].values()) for s in r["skills"]]
    stages["retime"] = {
        "skills": len(r["skills"]), "demo_s": r["demo_duration_s"], "robot_s": r["robot_duration_s"],
        "skills_within_1mm": int(sum(e <= 1.0 for e in errors)), "worst_tcp_error_mm": r["max_tcp_error_mm"],
        "limit_ratios": r["limit_ratio"], "wall_s": r["wall_s"],
        "per_skill": [{"class": s["class"], "demo_s": s["demo_s"], "robot_s": s["robot_s"], "alpha": s["alpha"],
                       "max_tcp_error_mm": max(s["max_tcp_error_mm"].values())} for s in r["skills"]]}


def _replay_one(retimed: Path, replayed: Path, nudge_m: float, engine: str = "pybullet"):
    from .episode.validate import validate_episode
    from .replay import ReplayConfig

    report = ReplayStage(retimed, replayed, ReplayConfig(nudge_m=nudge_m, engine=engine)).run()
    validate_episode(replayed)
    return report.result, report.command()


def _other_engine(engine: str) -> str | None:
    """The engine beside ``engine`` for the cross-engine check, where it is installed (MuJoCo is an extra)."""
    import importlib.util

    other = next(e for e in ENGINES if e != engine)
    return other if importlib.util.find_spec(other) is not None else None


def _replay(ws: Workspace, demo: Path, stages: dict, commands: list, workers: int, engine: str = "pybullet") -> None:
    """The replay, and beside it (in a second process when there is one) the nudged repeatability replay and the
    replay in the other engine (where installed) for the comparison's engine agreement; then each engine's
    robot ensemble (:data:`ENSEMBLE_MEMBERS` perturbed replays on ``workers``), the force test's robot runs."""
    from .replay import ReplayConfig
    from .replay.ensemble import EnsembleSpec, replay_ensemble

    retimed, replayed, nudged, crossed = (ws.derived(demo, s) for s in ("retimed", "replayed", "replayed_nudged",
                                                                          "replayed_other_engine"))
    other = _other_engine(engine)
    with ProcessPoolExecutor(max_workers=min(workers, 2)) as pool:
        main = pool.submit(_replay_one, retimed, replayed, 0.0, engine)
        probe = pool.submit(_replay_one, retimed, nudged, NUDGE_UM * 1e-6, engine)
        cross = pool.submit(_replay_one, retimed, crossed, 0.0, other) if other else None
        result, _ = main.result()
        _, probe_command = probe.result()
        if cross:
            cross.result()
    spec = EnsembleSpec(members=ENSEMBLE_MEMBERS)
    cells = [(replayed, engine)] + ([(crossed, other)] if other else [])
    ensemble_commands = []
    for path, cell in cells:
        replay_ensemble(retimed, path, spec, ReplayConfig(engine=cell), workers=workers)
        ensemble_commands.append(ReplayStage(retimed, path, ReplayConfig(engine=cell), ensemble=spec,
                                             workers=workers).command())
    stages["replay"] = {"robot_s": result.robot_s, "wall_s": result.wall_s, "rtf": result.real_time_factor,
                        "grasps": len(result.caught), "grasps_caught": int(sum(c[2] for c in result.caught)),
                        "clips": result.clips, "path": str(replayed), "nudged_path": str(nudged),
                        "rtf_note": "measured while the nudged replay ran in a second process",
                        "members": ENSEMBLE_MEMBERS,
                        "other_engine": None if other is None else {"engine": other, "path": str(crossed)}}
    commands += ensemble_commands[:1] + [probe_command] + ensemble_commands[1:]


def _compare(ws: Workspace, demo: Path, stages: dict, images: dict, commands: list, workers: int = 1) -> None:
    """The first demo's comparison: its robot ensemble against :data:`HAND_MEMBERS` re-enactments by its own
    hands (made here and stored beside the replay), with the injected error, the repeatability floor and, where
    the other engine ran, the engine agreement."""
    from .compare import VerdictThresholds

    crossed = ws.derived(demo, "replayed_other_engine") if stages["replay"].get("other_engine") else None
    report = CompareStage(demo, ws.derived(demo, "replayed"), ws.calibrations("tracker", "board", "ft"), LATENCY,
                          INJECTED_ERROR, ws.derived(demo, "replayed_nudged"), ws.plots, other_engine=crossed,
                          ensemble=HAND_MEMBERS, workers=workers).run()
    for path in report.plots:
        images[Path(path).stem] = Path(path).read_bytes()
    th = VerdictThresholds()
    stages["compare"] = {name: r.summary() for name, r in report.results.items()}
    if report.engines is not None:
        stages["compare"]["engine_agreement"] = report.engines.summary()
    stages["compare"]["truth"] = _verdict_truth(ws.derived(demo, "replayed"), ws.derived(demo, "retimed"))
    stages["compare"]["thresholds"] = (
        f"match: force-vector NRMSE <= {th.match_nrmse} and peak error <= max({th.peak_error_n} N, "
        f"{th.peak_error_ratio:.0%} of the demo peak); marginal: NRMSE <= {th.marginal_nrmse}; else mismatch. "
        "Both signals low-passed at 4 Hz (below the hand tremor); trigger intervals left out.")
    commands.append(report.command())


def _verdict_truth(replayed: Path, retimed: Path) -> dict:
    """The simulator's truth beside the first demo's verdict (:mod:`.compare.truth`): per skill, the robot runs'
    true peak and mean grasp force against the hands', and which skills differ beyond the test's tolerance."""
    from .compare.truth import physics_grasp_ratio, true_skill_differences
    from .episode import read_episode
    from .replay.ensemble import ensemble_dir

    members = ensemble_dir(replayed)
    robot = [replayed, *sorted(members.glob("robot_*.h5"))]
    hands = sorted(members.glob("hands_*.h5"))
    if not hands:
        return {}
    skills = true_skill_differences(robot, hands, read_episode(retimed).metadata.stage.skills)
    return {"skills": skills, "beyond": [s["index"] for s in skills if s["beyond"]],
            "grasp_ratio": {hand: physics_grasp_ratio(robot, hands, hand) for hand in ("right", "left")}}


def _dataset_transfer(ws: Workspace, demo: Path, workers: int, stages: dict, commands: list,
                      engine: str = "pybullet") -> None:
    from .replay import ReplayConfig

    """Every handheld demo through map, retime, replay and compare as a dataset (the batch stages).

    The first demo already went through each stage above: its outputs are linked into the batch
    folders, which the batch resumes past. Without nudged replays (they would double the replay
    time): the first demo's comparison carries the repeatability floor.
    """
    from .episode.manifest import read_manifest
    from .pipeline.batch import INPUT_FIELD, run_batch, run_compare_batch

    hand = ws.dataset("handheld")
    demos = read_manifest(hand).files(hand)
    folders = {s: ws.batch("handheld", s) for s in ("mapped", "retimed", "replayed", "compared")}
    for stage in ("mapped", "retimed", "replayed"):
        folders[stage].mkdir(parents=True, exist_ok=True)
        _link(ws.derived(demo, stage), folders[stage] / demo.name)
    out: dict = {"demos": len(demos), "processes": workers}
    # Templates: run_batch sets each episode's input and output (the first demo stands in until then).
    first = demos[0]
    stage_templates: tuple[tuple[str, Any, str], ...] = (
        ("map", MapStage(first, ws.calibrations("tracker", "board"), None, LATENCY), "mapped"),
        ("retime", RetimeStage(first), "retimed"),
        ("replay", ReplayStage(first, config=ReplayConfig(engine=engine)), "replayed"))
    inputs, source = demos, hand
    for stage, template, folder in stage_templates:
        report = run_batch(stage, template, inputs, folders[folder], workers=workers, progress=False)
        out[stage] = {k: report.summary()[k] for k in ("done", "skipped", "failed", "wall_s")}
        out[stage]["failures"] = [f"{e.name}: {e.error}" for e in report.failed]
        commands.append(replace(template, **{INPUT_FIELD[stage]: source, "out": folders[folder]}).command()
                        + f" --workers {workers}")
        inputs, source = [folders[folder] / d.name for d in demos], folders[folder]
    replays = [e.summary for e in report.episodes if e.summary]
    out["replay"]["rtf_median"] = float(np.median([r["real_time_factor"] for r in replays])) if replays else None
    compare_template = CompareStage(first, folders["replayed"] / first.name, ws.calibrations("tracker", "board", "ft"),
                                    LATENCY, INJECTED_ERROR)
    compared = run_compare_batch(compare_template, demos, folders["replayed"], folders["compared"], workers=workers,
                                 progress=False)
    out["compare"] = {k: compared.summary()[k] for k in ("done", "skipped", "failed", "wall_s")}
    out["compare"]["failures"] = [f"{e.name}: {e.error}" for e in compared.failed]
    out["dataset"] = compared.dataset
    out["paths"] = {k: str(v) for k, v in folders.items()}
    stages["dataset_transfer"] = out
    batch_compare = replace(compare_template, demo=hand, replayed=folders["replayed"], out=folders["compared"])
    commands.append(batch_compare.command() + f" --workers {workers}")


def _link(src: Path, dst: Path) -> None:
    """``dst`` as a hard link to ``src`` (a copy where links are not possible); an existing ``dst`` is kept."""
    import shutil

    if dst.exists():
        return
    try:
        os.link(src, dst)
    except OSError:
        shutil.copy2(src, dst)


def _segmenter(ws: Workspace, size: DemoSize, seed: int, stages: dict, images: dict, commands: list,
               grid: bool = False) -> None:
    """The ablation's protocol on the demo's datasets: each model trained once per seed, scored from its checkpoint.

    The plots and the headline rows are the "all four" set and ours; with ``grid`` every modality set is trained
    too and only reaches the report's Tables I/II.
    """
    from .conventions import EVENT_CLASSES
    from .pipeline.segmentation import AblateStage
    from .report.figures import confusion_png, per_class_f1_png, timelines_png
    from .segmentation.ablation import MODALITY_SETS, OURS
    from .segmentation.data import read_label_file
    from .segmentation.features import FeatureConfig

    hand_ds, robot_ds = ws.dataset("handheld"), ws.dataset("teleop")
    out = ws.root / "segmentation"
    paper_archs = tuple(a for a in size.archs if a != OURS.arch)
    ablate = AblateStage(hand_ds, robot_ds, out, epochs=size.epochs, seeds=tuple(size.seeds(seed)), feature_seed=seed,
                         archs=paper_archs, sets=None if grid else ("all four",), ours=OURS.arch in size.archs,
                         save_pred=True)
    result = ablate.run(progress=False).table
    rows, timeline_rows, confusions = [], [], {}
    for r in result["rows"]:
        if r["modalities"] not in ("all four", OURS.name):
            continue
        first = r["per_seed"][0]
        rows.append({"modalities": r["modalities"], "arch": r["arch"], "features": r["features"],
                     "ft_mode": r["ft_mode"], "seeds": r["seeds"], "paper": r["paper"],
                     **{d: {k: (v["mean"] if isinstance(v, dict) else v) for k, v in r[d].items()}
                        for d in ("hand", "robot")}})
        label = "ours" if r["modalities"] == OURS.name else r["arch"]
        confusions[f"{label}: handheld test"] = np.array(first["hand"]["confusion"])
        confusions[f"{label}: teleop (robot)"] = np.array(first["robot"]["confusion"])
        pred_dir = Path(first["predictions"])
        for domain, name in (("hand", "handheld"), ("robot", "teleop")):
            episode = min(first[domain]["episode_accuracy"])
            truth = read_label_file(out / "predictions" / "gt" / domain / f"{episode}.txt")
            pred = read_label_file(pred_dir / domain / f"{episode}.txt")
            timeline_rows.append((f"{label} on {name} episode {episode}",
                                  np.array([EVENT_CLASSES.index(c) for c in truth]),
                                  np.array([EVENT_CLASSES.index(c) for c in pred])))
    stages["segmentation"] = {k: result[k] for k in ("train_episodes", "val_episodes", "test_episodes",
                                                    "cross_episodes", "epochs", "seeds", "majority_baseline")}
    stages["segmentation"] |= {"rows": rows, "ablation": str(out / "ablation.json"),
                               "grid": {k: v for k, v in result.items() if k != "rows"}
                               | {"rows": [{k: v for k, v in r.items() if k != "per_seed"} for r in result["rows"]]},
                               "ours": {"arch": OURS.arch, "features": list(OURS.modalities),
                                        "ft_mode": OURS.ft_mode}, "all_four": list(MODALITY_SETS["all four"])}
    images["per_class_f1"] = per_class_f1_png(
        [(f"{r['arch']} / {d}", r[d]["per_class_f1"]) for r in rows for d in ("hand", "robot")])
    images["confusion"] = confusion_png(dict(list(confusions.items())[:4]))
    images["timelines"] = timelines_png(timeline_rows, FeatureConfig().rate_hz)
    commands.append(ablate.command())


def _headline(stages: dict) -> dict:
    c = stages["compare"]
    seg = {r["arch"]: r for r in stages["segmentation"]["rows"]}
    out = {"tracker X error": f"{stages['calibrate_tracker']['X_error_mm']:.2f} mm",
           "retimed": f"{stages['retime']['demo_s']:.0f} s -> {stages['retime']['robot_s']:.0f} s",
           "wrench F-NRMSE (true / injected / floor)": f"{c['calibrated']['overall']['force_nrmse']:.3f} / "
                                                       f"{c['injected']['overall']['force_nrmse']:.3f} / "
                                                       f"{c['floor']['overall']['force_nrmse']:.3f}"}
    if c["calibrated"].get("verdict") and c["injected"].get("verdict"):
        out["first demo's verdict (true / injected)"] = (f"{c['calibrated']['verdict']['overall']} / "
                                                         f"{c['injected']['verdict']['overall']}")
    block = (stages.get("dataset_transfer", {}).get("dataset") or {}).get("calibrated")
    if block:
        v = block["verdicts"]
        out[f"all {stages['dataset_transfer']['demos']} demos: transfers / marginal / not"] = \
            f"{v['transfers']} / {v['marginal']} / {v['does_not_transfer']}"
    injected = (stages.get("dataset_transfer", {}).get("dataset") or {}).get("injected")
    if block and injected and block.get("rig") and injected.get("rig"):
        out["the rig, demos pooled (true / injected)"] = " / ".join(
            ", ".join(b["rig"]["faults"]) or "no fault" for b in (block, injected))
    for arch, r in seg.items():
        label = "ours" if r["modalities"] == "ours" else arch
        out[f"{label} acc hand / robot"] = f"{r['hand']['accuracy']:.1f} / {r['robot']['accuracy']:.1f} %"
    return out


def _rig_text(block: dict) -> str:
    """One line on what the dataset's demos pooled say about their one rig (:mod:`.compare.rig`)."""
    rig, estimate = block["rig"], block.get("calibration_estimate") or {}
    if rig["reasons"]:
        return rig["reasons"][0]
    pooled = [f"{a} {v:+.2f} deg (95 % {ci[0]:+.2f} to {ci[1]:+.2f})"
              for a, v, ci in zip("xyz", estimate.get("rotation_deg") or [], estimate.get("rotation_ci_deg") or [],
                                  strict=False) if v is not None]
    scale, payload = rig["effects"].get("force_scale"), rig["effects"].get("payload")
    return (f"no calibration fault in the {estimate.get('demos_pooled', rig['demos'])} demos pooled"
            + (f"; mount rotation about {', '.join(pooled)}" if pooled else "")
            + (f"; payload {payload['value']:+.3f} kg off (95 % {payload['ci'][0]:+.3f} to {payload['ci'][1]:+.3f})"
               if payload else "")
            + (f"; force scale {scale['value']:.2f} ({scale['ci'][0]:.2f}-{scale['ci'][1]:.2f})" if scale else ""))


def _print_summary(ws: Workspace, summary: dict, report: Path) -> None:
    s = summary["stages"]
    t, p, f = s["calibrate_tracker"], s["calibrate_pivot"], s["calibrate_ft"]
    print(
        f"tracker: residual {t['residual_rms_mm']:.2f} mm / {t['residual_rms_deg']:.3f} deg RMS; error vs truth "
        f"X {t['X_error_mm']:.2f} mm {t['X_error_deg']:.3f} deg, Y {t['Y_error_mm']:.2f} mm {t['Y_error_deg']:.3f} deg"
    )
    print(f"pivot:   residual {p['residual_rms_mm']:.2f} mm RMS; TCP error {p['tcp_error_mm']:.2f} mm")
    print(f"F/T:     mass {f['mass_kg']:.4f} kg ({f['mass_error_pct']:+.3f} %), com error {f['com_error_mm']:.3f} mm")
    y = s["synthesis"]
    print(f"synth:   {y['handheld_episodes']} handheld + {y['teleop_episodes']} teleop demos in {y['wall_s']:.0f} s")
    for hand, lat in s["tracker_latency"].items():
        print(f"latency: {hand} tracker {lat['latency_ms']:.1f} ms ({lat['source']}; true {lat['true_ms']:.1f} ms)"
              + (f" - {lat['note']}" if lat["source"] != "measured" and lat["note"] else ""))
    m, r = s["map"], s["retime"]
    print(
        "map:     "
        + "; ".join(
            f"{a} {v['reached_fraction'] * 100:.1f} % reached, worst {v['worst_position_residual_mm']:.3f} mm"
            for a, v in m.items()
            if isinstance(v, dict)
        )
    )
    print(f"retime:  {r['skills']} skills, demo {r['demo_s']:.1f} s -> robot {r['robot_s']:.1f} s; "
          f"{r['skills_within_1mm']} within 1 mm TCP error (worst {r['worst_tcp_error_mm']:.2f} mm)")
    rp = s["replay"]
    print(f"replay:  {rp['robot_s']:.0f} s of robot time at {rp['rtf']:.2f}x real time; grasps caught "
          f"{rp['grasps_caught']}/{rp['grasps']}; clips holding the cable {rp['clips']}")
    c = s["compare"]
    cal, inj = c["calibrated"], c["injected"]
    print(f"compare: force-vector NRMSE {cal['overall']['force_nrmse']:.3f} (true calibration; per-skill median "
          f"{cal['skill_force_nrmse']['median']:.3f}), {inj['overall']['force_nrmse']:.3f} (5 deg / 1 cm injected); "
          f"repeatability floor {c['floor']['overall']['force_nrmse']:.3f}; verdicts {cal['verdicts']}")
    rise = inj["rise"]
    print(
        "         injected / true per-axis NRMSE: " + " ".join(f"{a} x{v:.2f}" for a, v in rise["nrmse_ratio"].items())
    )
    for label, part in (("true calibration", cal), ("5 deg / 1 cm injected", inj)):
        v = part.get("verdict")
        if v:
            print(f"verdict: {v['overall']} ({label}): {v['reasons'][0] if v['reasons'] else ''}")
    truth = c.get("truth") or {}
    if truth.get("skills"):
        flagged = sorted((cal.get("test") or {}).get("flagged_skills") or [])
        beyond = [s for s in truth["skills"] if s["beyond"]]
        print("truth:   the simulator's own grasp forces (robot runs against the hands, right jaw): "
              + ("; ".join(f"#{s['index']} {s['class']} peak {s['peak_diff_n']:+.2f} N, mean {s['mean_diff_n']:+.2f} N"
                           for s in beyond) + " beyond the test's tolerance" if beyond else
                 "no skill differs beyond the test's tolerance")
              + f"; the verdict flagged {', '.join(f'#{i}' for i in flagged) or 'none'}")
    d = s["dataset_transfer"]
    block = (d.get("dataset") or {}).get("calibrated")
    if block:
        f = block["force_nrmse"]
        print(
            f"dataset: {d['demos']} handheld demos mapped, retimed, replayed and compared: "
            f"verdicts {block['verdicts']}; "
            f"force NRMSE {f['mean']:.3f} +- {f['sd'] or 0:.3f}; task events re-enacted "
            f"{block['events']['re_enacted']}/{block['events']['total']}"
        )
        for label, part in (("true calibration", block), ("5 deg / 1 cm injected", d["dataset"].get("injected"))):
            if part and part.get("rig"):
                print(f"rig:     {_rig_text(part)} ({label})")
    for row in s["segmentation"]["rows"]:
        h, r = row["hand"], row["robot"]
        print(f"segment: {row['modalities'] + ' / ' + row['arch']:22s} hand acc {h['accuracy']:5.1f} "
              f"edit {h['edit']:5.1f} | teleop acc {r['accuracy']:5.1f} non-idle {r['non_idle_accuracy'] or 0:5.1f} "
              f"edit {r['edit']:5.1f} F1@50 {r['f1@50']:5.1f}")
    print("rerun a stage:")
    for cmd in summary["commands"]:
        print(f"  {cmd}")
    print(f"report:  {report}   summary: {ws.summary}   3-D replay: {s['viewer']['path']} "
          f"({s['viewer']['bytes'] / 1e6:.1f} MB)")
    print(
        f"wall time {summary['wall_time_s']:.0f} s: "
        + ", ".join(f"{k} {v:.0f} s" for k, v in summary["stage_wall_s"].items())
    )
