"""How often each calibration's 95 % interval holds the simulator's truth, over fresh synthetic sessions.

    python benchmarks/bench_calibration_coverage.py [--first 10000] [--sessions 300] [--kinds ft,pivot,board,tracker]
    python benchmarks/bench_calibration_coverage.py --first 20000 --sessions 20 --kinds latency

Per kind and parameter, the share of ``--sessions`` sessions (seeds ``--first`` on) whose interval holds the
truth: F/T payload (mass, centre of mass, biases), pivot (TCP in the tracker, pivot point), board registration
and robot-world-hand-eye (the corrections C = T_est^-1 T_true: rotation vector, translation), the hand-eye
with 0 and with 2 outlier pairs, and the F/T mount's rotation from the gravity sweep (mounts up to 6 deg
off). Target (issue 34): 92-98 % for every parameter. ``latency`` (not in the default kinds: 1-2 s a tracker):
each tracker's latency from a 20-s robot motion (``calibrate tracker --motion``), per hand, with its largest
error (ms).
"""

from __future__ import annotations

import argparse
import json
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import pinocchio as pin  # noqa: E402

from tacumi_transfer.calibration.board import register_board  # noqa: E402
from tacumi_transfer.calibration.ft_payload import identify_payload  # noqa: E402
from tacumi_transfer.calibration.hand_eye import solve_hand_eye  # noqa: E402
from tacumi_transfer.calibration.latency import estimate_latency  # noqa: E402
from tacumi_transfer.calibration.pivot import solve_pivot  # noqa: E402
from tacumi_transfer.sim.board import default_T_vive_world  # noqa: E402
from tacumi_transfer.sim.calibration_sessions import (  # noqa: E402
    _board_points,
    synthetic_ft_session,
    synthetic_hand_eye_session,
    synthetic_latency_session,
    synthetic_pivot_session,
)


def _inside(bounds, values) -> list[bool]:
    return [bool(lo <= v <= hi) for (lo, hi), v in zip(bounds, values, strict=True)]


def _correction(T_est: np.ndarray, T_true: np.ndarray) -> np.ndarray:
    """C = T_est^-1 T_true as [rotation vector (deg), translation (mm)]."""
    C = np.linalg.inv(T_est) @ T_true
    return np.concatenate([np.degrees(pin.log3(C[:3, :3])), C[:3, 3] * 1e3])


def ft(seed: int) -> list[bool]:
    s = synthetic_ft_session(24, seed)
    iv = identify_payload(s.T_base_sensor, s.wrench, s.gravity_base).intervals()
    return (_inside([iv["mass"]], [s.payload.mass]) + _inside(iv["com"], s.payload.com)
            + _inside(iv["force_bias"], s.force_bias) + _inside(iv["torque_bias"], s.torque_bias))


def ft_mount(seed: int) -> list[bool]:
    """A mount rotated up to 6 deg about each axis, recovered from the sweep (``identify_mount_rotation``)."""
    from tacumi_transfer.calibration.ft_payload import identify_mount_rotation

    rotvec = np.random.default_rng([seed, 34]).uniform(-6.0, 6.0, 3)
    s = synthetic_ft_session(24, seed, mount_rotvec_deg=tuple(rotvec))
    fit = identify_mount_rotation(s.T_base_sensor, s.wrench, s.gravity_base)
    return _inside(fit.ci_deg.tolist(), rotvec)


def pivot(seed: int) -> list[bool]:
    s = synthetic_pivot_session(40, seed)
    iv = solve_pivot(s.T_world_tracker).intervals()
    return _inside(iv["p_tracker_tcp"] + iv["p_world_pivot"], np.concatenate([s.p_tracker_tcp_true,
                                                                            s.p_world_pivot_true]))


def board(seed: int) -> list[bool]:
    points = _board_points(np.random.default_rng(seed))["points"]
    fit = register_board([p["world"] for p in points], [p["vive"] for p in points])
    iv = fit.correction_intervals()
    return _inside(iv["rotation_ci_deg"] + iv["translation_ci_mm"], _correction(fit.T_vive_world,
                                                                                default_T_vive_world()))


def tracker(seed: int, outliers: int) -> list[bool]:
    s = synthetic_hand_eye_session(30, seed, n_outliers=outliers)
    fit = solve_hand_eye(s.T_base_flange, s.T_world_tracker)
    iv = fit.correction_intervals()
    out: list[bool] = []
    for key, est, true in (("T_flange_tracker", fit.T_flange_tracker, s.X_true),
                           ("T_base_world", fit.T_base_world, s.Y_true)):
        out += _inside(iv[key]["rotation_ci_deg"] + iv[key]["translation_ci_mm"], _correction(est, true))
    return out


LATENCY_ERRORS_MS: list[float] = []


def latency(seed: int) -> list[bool]:
    s = synthetic_latency_session(seed)
    out = []
    for hand in ("left", "right"):
        fit = estimate_latency(s.t_robot[hand], s.T_base_flange[hand][:, :3, :3], s.s_tracker[hand],
                               s.T_world_tracker[hand][:, :3, :3])
        LATENCY_ERRORS_MS.append(abs(fit.latency_s - s.latency_s[hand]) * 1e3)
        out += _inside([fit.ci_s], [s.latency_s[hand]])
    return out


NAMES = {"latency": ["left", "right"], "ft_mount": ["rx", "ry", "rz"],
         "ft": ["mass", "com_x", "com_y", "com_z", "fb_x", "fb_y", "fb_z", "tb_x", "tb_y", "tb_z"],
         "pivot": ["tcp_x", "tcp_y", "tcp_z", "pivot_x", "pivot_y", "pivot_z"],
         "board": ["rx", "ry", "rz", "tx", "ty", "tz"],
         "tracker": [f"{t}_{c}" for t in ("X", "Y") for c in ("rx", "ry", "rz", "tx", "ty", "tz")]}


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--first", type=int, default=10000)
    ap.add_argument("--sessions", type=int, default=300)
    ap.add_argument("--kinds", default="ft,pivot,board,tracker")
    args = ap.parse_args(argv)
    runs = {"ft": ft, "ft_mount": ft_mount, "pivot": pivot, "board": board, "tracker": lambda s: tracker(s, 0),
            "tracker_2_outliers": lambda s: tracker(s, 2), "latency": latency}
    kinds = args.kinds.split(",")
    if "tracker" in kinds:
        kinds.append("tracker_2_outliers")
    if "ft" in kinds:
        kinds.insert(kinds.index("ft") + 1, "ft_mount")
    out: dict = {"benchmark": "calibration_coverage", "first": args.first, "sessions": args.sessions, "kinds": {}}
    for kind in kinds:
        t0 = time.perf_counter()
        hits = np.array([runs[kind](seed) for seed in range(args.first, args.first + args.sessions)])
        cover = hits.mean(axis=0)
        names = NAMES["tracker" if kind.startswith("tracker") else kind]
        out["kinds"][kind] = {
            "coverage_pct": {n: round(float(c) * 100, 1) for n, c in zip(names, cover, strict=True)},
            "min_pct": round(float(cover.min()) * 100, 1), "max_pct": round(float(cover.max()) * 100, 1),
            "wall_s": time.perf_counter() - t0}
        if kind == "latency":
            out["kinds"][kind]["max_error_ms"] = float(max(LATENCY_ERRORS_MS))
            out["kinds"][kind]["median_error_ms"] = float(np.median(LATENCY_ERRORS_MS))
        print(json.dumps({kind: out["kinds"][kind]}), flush=True)
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    main()
