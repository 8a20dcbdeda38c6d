"""Where a replay's force difference comes from: the measurement chain, or the robot and the cable.

    python benchmarks/bench_replay_fidelity.py --seed 3200 --episodes 10 [--workers 2] [--clips 3] [--variants ...]

Each of ``--episodes`` handheld demos of ``--seed`` (no camera) is generated twice: with the
rig's Vive-class tracker, and with :meth:`TrackerNoiseModel.without_jitter` (exact poses; the
same random draws, so physics, F/T and labels are identical). The rig
is calibrated from the seed's simulated calibration sessions, as a user would. Each demo is
then mapped, retimed at the demo's pace and replayed four ways:

- ``measured``: as a user runs it: the tracker stream, the estimated calibration, latency ``auto``;
- ``exact_tracker``: the jitter-free tracker stream with each hand's true latency, the
  estimated calibration;
- ``true_path``: that and the true calibration: the robot is commanded along the demo's true
  TCP path, so what is left is the robot, its pace and the cable;
- ``floor``: ``measured``'s retimed file replayed with both bases 10 um along x: the
  simulator's own repeatability, compared against ``measured``'s replay (what ``compare
  --floor`` reports); ``floor_1nm``: the same with 1 nm, to tell sensitivity to 10 um from
  chaos, which amplifies any difference at all;
- ``hands_demo_pace``: no robot: the demo's own kinematic hands (:class:`HumanHands`) along the
  demo's true TCP path at its own pace and jaw times, in a fresh task world: how closely the
  world re-enacts a demo given everything;
- ``hands_robot_pace``: the same hands along the same path at ``true_path``'s time law and jaw
  times (the robot's pace, 1.5-2 % slower than the demo's, from retiming under its limits).

Per variant, mean / sd / median over the demos: the overall force NRMSE and the per-skill
median (as ``compare`` reports them, true F/T mount; robot variants only), the task events
re-enacted, how far the replayed TCP ran from the demo's true TCP (median and 95th percentile
per hand, mm), and the simulator's true grasp forces against the demo's (world axes, both
low-passed at the comparison's 4 Hz, RMS in N per hand while the demo's hand holds; the
floor against ``measured``'s replay). One JSON line per demo and variant, then a summary
line. About 6 minutes per demo on one core. ``--clips 1`` boards and a subset of ``--variants`` (the
``hands_robot_pace`` variant needs ``true_path``) make it a smoke run.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np

from tacumi_transfer.calibration import api as calibration
from tacumi_transfer.calibration.rig import RigCalibration
from tacumi_transfer.compare import compare_episodes, repeatability_floor
from tacumi_transfer.conventions import HANDS
from tacumi_transfer.errors import InputError
from tacumi_transfer.mapping import apply_latencies, map_episode, resolve_latencies
from tacumi_transfer.replay import ReplayConfig, replay_retimed
from tacumi_transfer.retiming import retime_mapped
from tacumi_transfer.sim import HumanHands, TaskWorld, layout_from_dict
from tacumi_transfer.sim.board import LayoutRanges, sample_board_layout
from tacumi_transfer.sim.calibration_sessions import write_calibration_sessions
from tacumi_transfer.sim.dataset import episode_seed, generate_dataset_episode
from tacumi_transfer.sim.handheld import HandheldConfig, generate_handheld_episode
from tacumi_transfer.sync.resample import interpolate_poses, zero_phase_lowpass
from tacumi_transfer.transforms import matrix_from_xyzquat

VARIANTS = ("measured", "exact_tracker", "true_path", "floor", "floor_1nm", "hands_demo_pace", "hands_robot_pace")
BANDWIDTH_HZ = 4.0


def estimated_rig(seed: int, folder: Path) -> RigCalibration:
    """The rig as ``calibrate tracker|board|ft`` estimate it from the seed's calibration sessions."""
    write_calibration_sessions(folder, seed=seed)
    return RigCalibration.from_calibrations([calibration.calibrate_tracker(folder / "hand_eye_session.h5")],
                                            calibration.calibrate_board(folder / "board_points.json"),
                                            calibration.calibrate_ft(folder / "ft_session.h5"))


def true_rig(rig: RigCalibration, demo) -> RigCalibration:
    """``rig`` with the simulator's tracker-to-TCP and board registration (the F/T payload kept)."""
    gt = demo.ground_truth["calibration"]
    return replace(rig, T_tracker_tcp={h: np.asarray(gt["T_tracker_tcp"], float) for h in HANDS},
                   T_vive_world=np.asarray(gt["T_vive_world"], float))


def demo_time_at(replayed, robot_t: np.ndarray) -> np.ndarray:
    """The demo time at robot times ``robot_t`` (s) of a replay (its ``demo_time`` stream)."""
    clock = replayed.streams["left/demo_time"]
    return np.interp(robot_t, clock.timestamps, clock.data.ravel())


def demo_time_of(replayed) -> np.ndarray:
    """The demo time at each of the replay's physics steps."""
    return demo_time_at(replayed, replayed.ground_truth["physics"]["time"])


def path_gap_mm(demo, replayed) -> dict[str, list[float]]:
    """Per hand ``[median, p95]`` of the replayed TCP's distance (mm) from the demo's true TCP at the same demo time."""
    pd, pr = demo.ground_truth["physics"], replayed.ground_truth["physics"]
    tau = demo_time_of(replayed)
    inside = (tau > pd["time"][0]) & (tau < pd["time"][-1])
    out = {}
    for h in HANDS:
        p_demo = np.stack([np.interp(tau[inside], pd["time"], pd[f"tcp_{h}"][:, i]) for i in range(3)], axis=1)
        gap = np.linalg.norm(pr[f"tcp_{h}"][inside, :3] - p_demo, axis=1) * 1e3
        out[h] = [float(np.median(gap)), float(np.percentile(gap, 95))]
    return out


def grasp_forces(physics: dict) -> dict[str, np.ndarray]:
    """Per hand the true grasp force (N, world axes) low-passed like the comparison."""
    rate_hz = float(round(1.0 / np.median(np.diff(physics["time"]))))  # the run's physics rate
    return {h: zero_phase_lowpass(np.asarray(physics[f"{h}_wrench_world"])[:, :3], rate_hz, BANDWIDTH_HZ)
            for h in HANDS}


def force_gap_n(demo, reference: tuple[np.ndarray, dict], other: tuple[np.ndarray, dict]) -> dict[str, float]:
    """RMS (N) of ``other``'s grasp force less ``reference``'s while the demo's hand holds, on a 60 Hz
    demo clock; each is ``(demo time (M,), {hand: (M, 3)})``."""
    pd = demo.ground_truth["physics"]
    grid = np.arange(pd["time"][0] + 0.5, pd["time"][-1] - 0.5, 1.0 / 60.0)
    out = {}
    for h in HANDS:
        held = np.interp(grid, pd["time"], np.asarray(pd[f"{h}_grasped"], float)) > 0.5
        a, b = (np.stack([np.interp(grid, t, f[h][:, i]) for i in range(3)], axis=1) for t, f in (reference, other))
        out[h] = float(np.sqrt(np.mean(np.sum((b - a)[held] ** 2, axis=1))))
    return out


def _events(truth: dict) -> list[tuple[float, str, str]]:
    """A run's jaw closings and openings ``(time, kind, hand)`` from its ground-truth events."""
    return sorted(
        (float(t), k, h)
        for t, k, h in zip(
            np.atleast_1d(truth["time"]), str(truth["kind"]).split(","), str(truth["hand"]).split(","), strict=True
        )
        if k in ("grasp", "release")
    )


def kinematic_hands(demo, replayed=None) -> tuple[np.ndarray, dict, int]:
    """The demo's hands along its true TCP path in a fresh task world: at the demo's pace and jaw
    times, or (``replayed``) at that replay's time law and jaw times. Returns the demo time of each
    step, the grasp forces (:func:`grasp_forces`) and the number of failed task events."""
    pd = demo.ground_truth["physics"]
    if replayed is None:
        events, t_end, demo_time = _events(demo.ground_truth["events"]), float(pd["time"][-1]), None
    else:
        events, t_end = _events(replayed.ground_truth["events"]), float(replayed.ground_truth["physics"]["time"][-1])

        def demo_time(t):
            return demo_time_at(replayed, t)
    with TaskWorld(layout_from_dict(demo.metadata.stage.scene), HumanHands()) as world:
        # As the operator script steps: each step's command is where the hands are at its end.
        ends = (np.arange(int(np.floor(t_end / world.dt))) + 1) * world.dt
        tau = np.clip(ends if demo_time is None else demo_time(ends), pd["time"][0], pd["time"][-1])
        path = {h: matrix_from_xyzquat(interpolate_poses(pd["time"], pd[f"tcp_{h}"], tau)) for h in HANDS}
        forces: dict[str, list[np.ndarray]] = {h: [] for h in HANDS}
        for i in range(len(ends)):
            while events and events[0][0] <= world.t + 1e-9:
                _, kind, hand = events.pop(0)
                world.close_jaw(hand) if kind == "grasp" else world.open_jaw(hand)
            world.step({h: path[h][i] for h in HANDS})
            for h in HANDS:
                forces[h].append(world.grasp_wrench_world(h)[:3])
        failed = sum(not e.ok for e in world.events)
    f = {h: zero_phase_lowpass(np.array(v), 1.0 / world.dt, BANDWIDTH_HZ) for h, v in forces.items()}
    return tau, f, failed


def _replay(demo, rig: RigCalibration, latency: dict, nudge_m: float = 0.0, retimed=None):
    if retimed is None:
        rig = apply_latencies(rig, resolve_latencies(latency, demo, rig))
        _, retimed = retime_mapped(map_episode(demo, rig).episode())
    _, replayed = replay_retimed(retimed, ReplayConfig(nudge_m=nudge_m))
    return rig, retimed, replayed


def _row(variant: str, index: int, comparison, gap, force_gap) -> dict:
    events = [] if comparison is None else comparison.events
    return {"variant": variant, "episode": index,
            "force_nrmse": None if comparison is None else comparison.overall.force_nrmse,
            "skill_median": None if comparison is None else comparison.skill_force_nrmse()["median"],
            "events_ok": int(sum(e.ok for e in events)) if events else None,
            "events": len(events) if events else None, "path_gap_mm": gap, "force_gap_n": force_gap}


def _demo(seed: int, index: int, clips: int, config: HandheldConfig):
    if clips == 3:  # the dataset's own episode
        return generate_dataset_episode("handheld", index, seed, config)
    s = episode_seed(seed, index)
    return generate_handheld_episode(
        s, config, sample_board_layout(np.random.default_rng(s), LayoutRanges(clips=clips))
    )


def one_demo(job: tuple[int, int, RigCalibration, int, tuple[str, ...]]) -> list[dict]:
    """Every variant of demo ``index`` (a worker process); ``rig`` as calibrated. A stage that refuses
    its input (say ``compare`` a replay whose wrist F/T blew up) ends the demo with an ``error`` row."""
    rows: list[dict] = []
    try:
        _variants(*job, rows)
    except InputError as exc:
        done = {r["variant"] for r in rows}
        rows.append({"variant": next(v for v in job[4] if v not in done), "episode": job[1], "error": str(exc)})
    return rows


def _variants(seed: int, index: int, rig: RigCalibration, clips: int, variants: tuple[str, ...],
              rows: list[dict]) -> None:
    config = HandheldConfig(render_camera=False)
    demo = _demo(seed, index, clips, config)
    exact = _demo(seed, index, clips, replace(config, tracker=config.tracker.without_jitter())) \
        if {"exact_tracker", "true_path"} & set(variants) else demo
    latency = {h: float(exact.ground_truth["clock_offsets"][f"tracker_latency_{h}_s"]) for h in HANDS}
    truth_demo = (demo.ground_truth["physics"]["time"], grasp_forces(demo.ground_truth["physics"]))

    def truth_of(replayed):
        return demo_time_of(replayed), grasp_forces(replayed.ground_truth["physics"])

    rig_m, retimed_m, replayed_m = _replay(demo, rig, {h: "auto" for h in HANDS})
    rows.append(_row("measured", index, compare_episodes(demo, replayed_m, rig_m)["calibrated"],
                     path_gap_mm(demo, replayed_m), force_gap_n(demo, truth_demo, truth_of(replayed_m))))
    replays = {}
    for variant, variant_rig in (("exact_tracker", rig), ("true_path", true_rig(rig, demo))):
        if variant not in variants:
            continue
        rig_v, _, replays[variant] = _replay(exact, variant_rig, latency)
        rows.append(
            _row(
                variant,
                index,
                compare_episodes(exact, replays[variant], rig_v)["calibrated"],
                path_gap_mm(exact, replays[variant]),
                force_gap_n(demo, truth_demo, truth_of(replays[variant])),
            )
        )
    for variant, nudge_m in (("floor", 10e-6), ("floor_1nm", 1e-9)):
        if variant not in variants:
            continue
        _, _, nudged = _replay(demo, rig_m, {}, nudge_m=nudge_m, retimed=retimed_m)
        rows.append(_row(variant, index, repeatability_floor(replayed_m, nudged), path_gap_mm(demo, nudged),
                         force_gap_n(demo, truth_of(replayed_m), truth_of(nudged))))
    for variant, paced_by in (("hands_demo_pace", None), ("hands_robot_pace", replays.get("true_path"))):
        if variant not in variants:
            continue
        t, f, failed = kinematic_hands(demo, paced_by)
        row = _row(variant, index, None, None, force_gap_n(demo, truth_demo, (t, f)))
        rows.append(row | {"events_failed": failed})


def summary(rows: list[dict]) -> dict:
    out = {}
    for variant in VARIANTS:
        part = [r for r in rows if r["variant"] == variant and "error" not in r]
        failed = [r["episode"] for r in rows if r["variant"] == variant and "error" in r]
        if not part:
            continue
        entry: dict[str, Any] = {"demos": len(part)} | ({"failed_episodes": failed} if failed else {})
        if part[0]["force_nrmse"] is not None:
            f = [r["force_nrmse"] for r in part]
            entry |= {
                "force_nrmse_mean": statistics.fmean(f),
                "force_nrmse_sd": statistics.stdev(f) if len(f) > 1 else 0.0,
                "force_nrmse_median": statistics.median(f),
                "skill_median_median": statistics.median(r["skill_median"] for r in part),
            }
        if part[0]["events"] is not None:
            entry["events_ok"] = f"{sum(r['events_ok'] for r in part)}/{sum(r['events'] for r in part)}"
        if "events_failed" in part[0]:
            entry["events_failed"] = sum(r["events_failed"] for r in part)
        if part[0]["path_gap_mm"] is not None:
            entry["path_gap_median_mm"] = {h: statistics.median(r["path_gap_mm"][h][0] for r in part) for h in HANDS}
            entry["path_gap_p95_mm"] = {h: statistics.median(r["path_gap_mm"][h][1] for r in part) for h in HANDS}
        entry["force_gap_median_n"] = {h: statistics.median(r["force_gap_n"][h] for r in part) for h in HANDS}
        out[variant] = entry
    return out


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=3200)
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--first", type=int, default=0, help="first episode index (to continue a run)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--clips", type=int, default=3, help="clips per board (3: the dataset's own episodes)")
    ap.add_argument("--variants", default=",".join(VARIANTS), help="comma-separated subset of " + ", ".join(VARIANTS))
    args = ap.parse_args(argv)
    variants = tuple(v for v in VARIANTS if v in args.variants.split(","))
    if "hands_robot_pace" in variants and "true_path" not in variants:
        ap.error("the hands_robot_pace variant needs true_path")
    with tempfile.TemporaryDirectory() as folder:
        rig = estimated_rig(args.seed, Path(folder))
    rows = []
    jobs = [(args.seed, i, rig, args.clips, variants) for i in range(args.first, args.first + args.episodes)]
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        for part in pool.map(one_demo, jobs):
            for row in part:
                print(json.dumps(row), flush=True)
            rows += part
    out = {"benchmark": "replay_fidelity", "seed": args.seed, "first": args.first, "episodes": args.episodes,
           "clips": args.clips, "variants": summary(rows)}
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    main()
