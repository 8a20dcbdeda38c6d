"""Retimed duration per skill: ours (ruckig, jerk-limited, 1 mm TCP tracking) vs toppra.

    python benchmarks/bench_retime.py [--seed 0]

toppra gives the time-optimal parameterisation of the same joint path under the
velocity and acceleration limits only (no jerk limit); both are sampled at 1 kHz
and their largest finite-difference jerk is compared with Franka's jerk limits.
Needs the ``bench`` extra (toppra).
"""

from __future__ import annotations

import argparse
import json
import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from tacumi_transfer.episode import open_episode, write_episode  # noqa: E402
from tacumi_transfer.mapping import map_episode, write_mapped  # noqa: E402
from tacumi_transfer.retiming.api import path_breaks, retime, skill_spans  # noqa: E402
from tacumi_transfer.robots import load_franka_limits  # noqa: E402
from tacumi_transfer.sim.handheld import HandheldConfig, generate_handheld_episode  # noqa: E402


def toppra_duration(t, q, limits):
    import toppra as ta
    import toppra.algorithm as algo
    import toppra.constraint as constraint

    ta.setup_logging("WARNING")
    s = (t - t[0]) / (t[-1] - t[0])
    path = ta.SplineInterpolator(s, q)
    vel = constraint.JointVelocityConstraint(np.stack([-limits.dq_max_planning, limits.dq_max_planning], axis=1))
    acc = constraint.JointAccelerationConstraint(np.stack([-limits.ddq_max, limits.ddq_max], axis=1))
    traj = algo.TOPPRA([vel, acc], path, parametrizer="ParametrizeConstAccel").compute_trajectory(0, 0)
    if traj is None:
        return float("nan"), float("nan")
    ts = np.arange(0, traj.duration, 1e-3)
    qs = traj(ts)
    jerk = np.diff(qs, n=3, axis=0) / 1e-3 ** 3
    return float(traj.duration), float(np.max(np.abs(jerk) / limits.dddq_max)) if len(jerk) else 0.0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--episode", default="/tmp/tacumi_bench_retime.h5")
    args = parser.parse_args()
    write_episode(args.episode, generate_handheld_episode(args.seed, HandheldConfig(render_camera=False)))
    with open_episode(args.episode) as ep:
        cal = ep.read_ground_truth()["calibration"]
    mapped = args.episode.replace(".h5", "_mapped.h5")
    write_mapped(mapped, map_episode(args.episode, cal["T_tracker_tcp"], cal["T_vive_world"]))
    with open_episode(mapped) as ep:
        t = ep.stream("left/joint_position").timestamps[()]
        q = {a: ep.stream(f"{a}/joint_position").data[()] for a in ("left", "right")}
        labels = ep.labels
    limits = load_robot("panda").limits
    ours = retime(t, q, labels)
    rows = []
    for (first, last, class_id), skill in zip(skill_spans(t, labels, breaks=path_breaks(q)), ours.skills):
        if last - first < 3:
            continue
        durations, jerks = zip(*(toppra_duration(t[first:last + 1], q[a][first:last + 1], limits) for a in q))
        rows.append({"class": skill.class_name, "demo_s": skill.demo_end - skill.demo_start,
                     "ours_s": skill.robot_end - skill.robot_start, "toppra_s": max(durations),
                     "toppra_jerk_ratio": max(jerks)})
    ours_jerk = max(float(np.max(np.abs(np.diff(qa, n=3, axis=0)) / 1e-3 ** 3 / limits.dddq_max)) for qa in ours.q.values())
    valid = [r for r in rows if np.isfinite(r["toppra_s"])]
    print(json.dumps({
        "skills": len(rows), "skills_toppra_solved": len(valid),
        "sum_demo_s": sum(r["demo_s"] for r in valid), "sum_ours_s": sum(r["ours_s"] for r in valid),
        "sum_toppra_s": sum(r["toppra_s"] for r in valid),
        "median_ratio_ours_to_toppra": float(np.median([r["ours_s"] / r["toppra_s"] for r in valid])),
        "max_jerk_ratio_ours": ours_jerk,
        "max_jerk_ratio_toppra": max(r["toppra_jerk_ratio"] for r in valid),
        "median_jerk_ratio_toppra": float(np.median([r["toppra_jerk_ratio"] for r in valid])),
        "rows": rows}))


if __name__ == "__main__":
    main()
