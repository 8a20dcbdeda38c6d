"""Retiming: ours (TOPP-RA profile, jerk-limited time law) against toppra on the same mapped paths, several seeds.

    python benchmarks/bench_retime.py [--seeds 2001,2002,2003] [--workdir /tmp/tacumi_bench_retime] [--demo D.h5]

For each seed a handheld demo is generated (no camera), mapped with the generator's true
calibration and latencies (and the mapping's default smoothing), then retimed:

- ours, ``--speed max`` and ``--speed demo``, the whole demo (no stops between skills), and
  ``--speed max --stop-at-skills`` skill by skill;
- toppra (velocity and acceleration limits only: no jerk), run here directly on the same
  path with the library's defaults: both arms' joints as one 14-D path on one parameter,
  split at the same joint-path breaks; skill by skill for the per-skill ratio; and toppra
  with the demo's pace as an extra velocity limit on a virtual coordinate (``sd <= 1``)
  beside ``--speed demo``.

Durations are the time spent on the path (the move from the start posture and the moves
across path breaks, the same in both, are left out). Also: our limit ratios (finite
differences at 1 kHz, <= 1 is within), the largest TCP tracking error and the wall time
of one retiming on one core; toppra's 1 kHz jerk ratio. Needs the ``bench`` extra (toppra
is also a core dependency).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from tacumi_transfer.calibration.rig import RigCalibration  # noqa: E402
from tacumi_transfer.episode import open_episode, write_episode  # noqa: E402
from tacumi_transfer.mapping import map_episode  # noqa: E402
from tacumi_transfer.retiming import RetimeOptions, check_limits, path_breaks, retime  # noqa: E402
from tacumi_transfer.robots import load_robot  # noqa: E402
from tacumi_transfer.sim.handheld import HandheldConfig, generate_handheld_episode  # noqa: E402


def toppra_duration(s, Q, v, a, demo_cap=False) -> tuple[float, float]:
    """toppra's time-optimal duration (s) of the path ``Q`` over ``s`` and its 1 kHz jerk ratio (no jerk limit)."""
    import toppra as ta
    import toppra.algorithm as algo
    import toppra.constraint as constraint

    ta.setup_logging("WARNING")
    if demo_cap:  # sd <= 1 as the velocity limit of a virtual coordinate q_v(s) = s
        Q = np.concatenate([Q, (s - s[0])[:, None]], axis=1)
        v, a = np.append(v, 1.0), np.append(a, 1e12)
    path = ta.SplineInterpolator(s - s[0], Q)
    vel = constraint.JointVelocityConstraint(np.stack([-v, v], axis=1))
    acc = constraint.JointAccelerationConstraint(np.stack([-a, a], axis=1))
    traj = algo.TOPPRA([vel, acc], path, gridpoints=s - s[0], parametrizer="ParametrizeConstAccel").compute_trajectory(
        0, 0
    )
    if traj is None:
        return float("nan"), float("nan")
    qs = traj(np.arange(0, traj.duration, 1e-3))[:, :14]
    jerk = np.diff(qs, n=3, axis=0) / 1e-3 ** 3
    return float(traj.duration), float(np.max(np.abs(jerk) / np.tile(load_robot("panda").limits.dddq_max, 2)))


def on_path(traj) -> float:
    return float(sum(p.robot_end - p.robot_start for p in traj.pieces))


def bench_seed(seed: int, workdir: Path, episode: Path | None = None) -> dict:
    """One seed's row; ``episode``: an existing simulated demo (with ground truth) instead of the seed's."""
    if episode is None:
        episode = workdir / f"handheld_{seed}.h5"
        if not episode.is_file():
            write_episode(episode, generate_handheld_episode(seed, HandheldConfig(render_camera=False)))
    with open_episode(episode) as ep:
        gt = ep.read_ground_truth()
        assert gt is not None, f"{episode} has no ground truth (a simulated demo is needed)"
    cal, offsets = gt["calibration"], gt["clock_offsets"]
    rig = RigCalibration({h: np.asarray(cal["T_tracker_tcp"]) for h in ("left", "right")},
                         np.asarray(cal["T_vive_world"])).with_latency(
        {h: offsets[f"tracker_latency_{h}_s"] for h in ("left", "right")})
    mapped = map_episode(episode, rig).episode()
    t = np.asarray(mapped.stream("left/joint_position").timestamps)
    q = {a: np.asarray(mapped.stream(f"{a}/joint_position").data) for a in ("left", "right")}
    labels = mapped.labels
    limits = load_robot("panda").limits
    v, a = np.tile(limits.dq_max_planning, 2), np.tile(limits.ddq_max, 2)
    Q = np.concatenate([q["left"], q["right"]], axis=1)
    runs = {name: retime(t, q, labels, options=RetimeOptions(speed=speed, stop_at_skills=stop))
            for name, speed, stop in (("max", "max", False), ("demo", "demo", False), ("max_skills", "max", True))}
    breaks = path_breaks(q)
    cuts = [0, *breaks.tolist(), len(t)]
    pieces = [(c0, c1 - 1) for c0, c1 in zip(cuts[:-1], cuts[1:], strict=True) if c1 - 1 > c0]
    toppra_max = [toppra_duration(t[i:j + 1], Q[i:j + 1], v, a) for i, j in pieces]
    toppra_demo = [toppra_duration(t[i:j + 1], Q[i:j + 1], v, a, demo_cap=True) for i, j in pieces]
    per_skill: list[dict[str, Any]] = []
    for skill in runs["max_skills"].skills:
        first = int(np.searchsorted(t, skill.demo_start - 1e-9))
        last = int(np.searchsorted(t, skill.demo_end - 1e-9))
        if last - first < 3:
            continue
        toppra_s, _ = toppra_duration(t[first:last + 1], Q[first:last + 1], v, a)
        ours_s = skill.robot_end - skill.robot_start
        per_skill.append({"class": skill.class_name, "demo_s": skill.demo_end - skill.demo_start,
                          "ours_s": ours_s, "toppra_s": toppra_s})
    valid = [r for r in per_skill if np.isfinite(r["toppra_s"]) and r["toppra_s"] > 0]
    limit_ratio = {name: {arm: check_limits(qa, limits=limits).__dict__ for arm, qa in r.q.items()}
                   for name, r in runs.items()}
    return {
        "seed": seed, "demo_s": float(t[-1] - t[0]), "breaks": len(breaks),
        "ours_max_s": on_path(runs["max"]), "toppra_max_s": sum(d for d, _ in toppra_max),
        "ratio_max": on_path(runs["max"]) / sum(d for d, _ in toppra_max),
        "ours_demo_s": on_path(runs["demo"]), "toppra_demo_s": sum(d for d, _ in toppra_demo),
        "ratio_demo": on_path(runs["demo"]) / sum(d for d, _ in toppra_demo),
        "robot_duration_demo_s": float(runs["demo"].robot_time[-1]),
        "per_skill_median_ratio": float(np.median([r["ours_s"] / r["toppra_s"] for r in valid])),
        "per_skill_max_ratio": float(np.max([r["ours_s"] / r["toppra_s"] for r in valid])),
        "max_limit_ratio": max(max(v for arm in lr.values() for v in arm.values()) for lr in limit_ratio.values()),
        "max_tcp_error_mm": {name: r.max_tcp_error_m * 1e3 for name, r in runs.items()},
        "wall_s": {name: r.wall_s for name, r in runs.items()},
        "toppra_jerk_ratio": max(j for _, j in toppra_max),
        "per_skill": per_skill,
    }


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", default="2001,2002,2003")
    parser.add_argument("--workdir", default="/tmp/tacumi_bench_retime")
    parser.add_argument("--demo", help="one existing simulated demo instead of the seeds' (its row is seed -1)")
    args = parser.parse_args(argv)
    workdir = Path(args.workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    rows = []
    jobs = [(-1, Path(args.demo))] if args.demo else [(int(s), None) for s in args.seeds.split(",")]
    for seed, demo in jobs:
        row = bench_seed(seed, workdir, demo)
        rows.append(row)
        print(json.dumps({k: v for k, v in row.items() if k != "per_skill"}))

    def stats(key):
        values = [r[key] for r in rows]
        return {"median": statistics.median(values), "mean": statistics.fmean(values),
                "std": statistics.pstdev(values), "max": max(values)}

    out = {"benchmark": "retime", "seeds": [r["seed"] for r in rows],
           **{k: stats(k) for k in ("ratio_max", "ratio_demo", "per_skill_median_ratio",
                                    "max_limit_ratio", "toppra_jerk_ratio")},
           "wall_demo_s": stats_of([r["wall_s"]["demo"] for r in rows]),
           "max_tcp_error_mm": max(max(r["max_tcp_error_mm"].values()) for r in rows)}
    print(json.dumps(out))
    return out


def stats_of(values):
    return {"median": statistics.median(values), "max": max(values)}


if __name__ == "__main__":
    main()
