"""IK throughput on a full handheld episode: ours (warm-started DLS) against pin-pink (QP IK).

    python benchmarks/bench_ik.py [--runs 3] [--seed 0] [--clips 3] [--demo DEMO.h5] [--frames N]

Generates one synthetic ~70-s demo (no camera; or reads ``--demo``), maps both hands' TCP paths (60 Hz)
into the default robot placement with the true calibration, then solves the same
frames to the same tolerance with both solvers on one core. Reports frames/s
(median of ``--runs``), their ratio, residuals and joint-limit violations.
Needs the ``bench`` extra (pin-pink, daqp).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import pinocchio as pin  # noqa: E402

from tacumi_transfer.calibration.rig import RigCalibration  # noqa: E402
from tacumi_transfer.episode import open_episode, write_episode  # noqa: E402
from tacumi_transfer.mapping.tcp import tcp_trajectory  # noqa: E402
from tacumi_transfer.robots import load_robot  # noqa: E402
from tacumi_transfer.robots.ik import IkOptions, IkSolver  # noqa: E402
from tacumi_transfer.robots.model import TCP  # noqa: E402
from tacumi_transfer.robots.placement import load_placement  # noqa: E402
from tacumi_transfer.sim.board import LayoutRanges, sample_board_layout  # noqa: E402
from tacumi_transfer.sim.handheld import HandheldConfig, generate_handheld_episode  # noqa: E402

Q_HOME = load_robot("panda").q_home


def targets_from_demo(path: str) -> dict[str, np.ndarray]:
    """Each hand's TCP targets ``(N, 4, 4)`` in its arm's base frame, mapped with the demo's true calibration."""
    placement = load_placement()
    with open_episode(path) as ep:
        gt = ep.read_ground_truth()
        assert gt is not None, f"{path} has no ground truth (a simulated demo is needed)"
        cal = gt["calibration"]
        rig = RigCalibration({h: np.asarray(cal["T_tracker_tcp"]) for h in ("left", "right")},
                             np.asarray(cal["T_vive_world"]))
        return {h: np.linalg.inv(placement[h]) @ tcp_trajectory(ep, h, rig).T_world_tcp for h in ("left", "right")}


def run_ours(arm, targets, options):
    t0 = time.perf_counter()
    result = IkSolver(arm, options).solve_trajectory(targets, Q_HOME)
    return time.perf_counter() - t0, result.q, result.position_residual_m, result.rotation_residual_rad


def run_pink(arm, targets, options, max_steps=30):
    import pink
    from pink.tasks import FrameTask, PostureTask

    config = pink.Configuration(arm.model, arm.model.createData(), Q_HOME.copy())
    frame = FrameTask(TCP, position_cost=1.0, orientation_cost=1.0)
    posture = PostureTask(cost=1e-3)
    posture.set_target(Q_HOME)
    Q, pos, rot = [], [], []
    dt = 1e-2
    t0 = time.perf_counter()
    for T in targets:
        frame.set_target(pin.SE3(T[:3, :3], T[:3, 3]))
        for _ in range(max_steps):
            err = pin.log6(config.get_transform_frame_to_world(TCP).actInv(frame.transform_target_to_world)).vector
            if np.linalg.norm(err[:3]) < options.tol_position_m and np.linalg.norm(err[3:]) < options.tol_rotation_rad:
                break
            v = pink.solve_ik(config, [frame, posture], dt, solver="daqp")
            config.integrate_inplace(v, dt)
        Q.append(config.q.copy())
        pos.append(np.linalg.norm(err[:3]))
        rot.append(np.linalg.norm(err[3:]))
    return time.perf_counter() - t0, np.array(Q), np.array(pos), np.array(rot)


def violations(arm, Q):
    return int(np.sum((Q < arm.q_min - 1e-9) | (Q > arm.q_max + 1e-9)))


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--clips", type=int, default=3, help="clips on the generated demo's board")
    parser.add_argument("--demo", help="an existing simulated demo (with ground truth) instead of generating one")
    parser.add_argument("--frames", type=int, default=0, help="only each arm's first N frames (0: all)")
    parser.add_argument("--episode", default="/tmp/tacumi_bench_ik.h5", help="where the generated demo goes")
    args = parser.parse_args(argv)
    arm = load_robot("panda")
    options = IkOptions()
    demo = args.demo
    if demo is None:
        layout = None if args.clips == 3 else sample_board_layout(np.random.default_rng(args.seed),
                                                                  LayoutRanges(clips=args.clips))
        demo = write_episode(args.episode, generate_handheld_episode(args.seed, HandheldConfig(render_camera=False),
                                                                     layout))
    targets = targets_from_demo(demo)
    if args.frames:
        targets = {h: T[:args.frames] for h, T in targets.items()}
    out: dict[str, Any] = {"frames_per_arm": {h: len(t) for h, t in targets.items()},
                           "tolerance_mm": options.tol_position_m * 1e3,
                           "tolerance_deg": float(np.degrees(options.tol_rotation_rad))}
    for name, run in (("ours", run_ours), ("pink", run_pink)):
        rates, viol, worst_mm, worst_deg = [], 0, 0.0, 0.0
        for _ in range(args.runs if name == "ours" else 1):
            total_frames, total_time = 0, 0.0
            for T in targets.values():
                dt, Q, pos, rot = run(arm, T, options)
                total_frames += len(T)
                total_time += dt
                viol += violations(arm, Q)
                worst_mm = max(worst_mm, float(np.percentile(pos, 99) * 1e3))
                worst_deg = max(worst_deg, float(np.degrees(np.percentile(rot, 99))))
            rates.append(total_frames / total_time)
        out[name] = {"frames_per_s_median": statistics.median(rates), "runs": len(rates), "limit_violations": viol,
                     "p99_position_residual_mm": worst_mm, "p99_rotation_residual_deg": worst_deg}
    out["speedup_vs_pink"] = out["ours"]["frames_per_s_median"] / out["pink"]["frames_per_s_median"]
    out["target_frames_per_s"] = 10000
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    main()
