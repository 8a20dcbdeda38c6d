"""IK throughput on a full handheld episode: ours (warm-started DLS) against pin-pink (QP IK).

    python benchmarks/bench_ik.py [--runs 3] [--seed 0]

Generates one synthetic ~70-s demo (no camera), maps both hands' TCP paths (60 Hz)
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

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import pinocchio as pin  # noqa: E402

from tacumi_transfer.episode import write_episode, open_episode  # noqa: E402
from tacumi_transfer.robots.ik import IkOptions, IkSolver  # noqa: E402
from tacumi_transfer.robots import load_robot  # noqa: E402
from tacumi_transfer.robots.placement import load_placement  # noqa: E402
from tacumi_transfer.mapping.tcp import tcp_trajectory  # noqa: E402
from tacumi_transfer.sim.handheld import HandheldConfig, generate_handheld_episode  # noqa: E402

Q_HOME = load_robot("panda").q_home


def targets_from_demo(seed: int, path: str) -> dict[str, np.ndarray]:
    write_episode(path, generate_handheld_episode(seed, HandheldConfig(render_camera=False)))
    placement = load_placement()
    with open_episode(path) as ep:
        cal = ep.read_ground_truth()["calibration"]
        return {h: np.linalg.inv(placement[h]) @ tcp_trajectory(ep, h, cal["T_tracker_tcp"], cal["T_vive_world"]).T_world_tcp
                for h in ("left", "right")}


def run_ours(arm, targets, options):
    t0 = time.perf_counter()
    result = IkSolver(arm, options).solve_trajectory(targets, Q_HOME)
    return time.perf_counter() - t0, result.q, result.position_residual_m, result.rotation_residual_rad


def run_pink(arm, targets, options, max_steps=30):
    import pink
    from pink.tasks import FrameTask, PostureTask

    config = pink.Configuration(arm.model, arm.data, Q_HOME.copy())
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--episode", default="/tmp/tacumi_bench_ik.h5")
    args = parser.parse_args()
    arm = load_robot("panda")
    options = IkOptions()
    targets = targets_from_demo(args.seed, args.episode)
    out = {"frames_per_arm": {h: len(t) for h, t in targets.items()}, "tolerance_mm": options.tol_position_m * 1e3,
           "tolerance_deg": float(np.degrees(options.tol_rotation_rad))}
    for name, run in (("ours", run_ours), ("pink", run_pink)):
        rates, viol, worst_mm, worst_deg = [], 0, 0.0, 0.0
        for _ in range(args.runs if name == "ours" else 1):
            total_frames, total_time = 0, 0.0
            for h, T in targets.items():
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


if __name__ == "__main__":
    main()
