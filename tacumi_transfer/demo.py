"""``tacumi-transfer demo``: run every stage that exists on the built-in simulated default.

Stages not built yet are listed as such, so a user sees what the demo covers.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from ._atomic import write_text_atomic
from .transforms import transform_errors

PENDING_STAGES = ("replay", "wrench comparison", "segmenter", "report and viewer")


def run_demo(out: Path, *, seed: int = 0) -> dict:
    from .calibration import calibrate_board, calibrate_ft, calibrate_pivot, calibrate_tracker, save_calibration
    from .calibration.synthetic import write_calibration_sessions

    out = Path(out)
    t0 = time.perf_counter()
    summary: dict = {"seed": seed, "stages": {}}
    with tqdm(total=8, desc="demo", unit="stage") as bar:
        bar.set_postfix_str("synthesising calibration sessions")
        files = write_calibration_sessions(out / "sessions", seed=seed)
        truth = json.loads(Path(files["ground_truth"]).read_text())
        bar.update()

        bar.set_postfix_str("tracker calibration")
        tracker = calibrate_tracker(files["hand_eye_episode"])
        save_calibration(out / "calibration" / "tracker.yaml", tracker)
        ex = transform_errors(np.array(tracker.T_flange_tracker), np.array(truth["T_flange_tracker"]))
        ey = transform_errors(np.array(tracker.T_base_world), np.array(truth["T_base_world"]))
        summary["stages"]["calibrate_tracker"] = {
            "residual_rms_mm": tracker.residual_rms_mm, "residual_rms_deg": tracker.residual_rms_deg,
            "inliers": tracker.n_inliers, "pairs": tracker.n_samples,
            "X_error_deg": ex[0], "X_error_mm": ex[1], "Y_error_deg": ey[0], "Y_error_mm": ey[1]}
        bar.update()

        bar.set_postfix_str("pivot calibration")
        pivot = calibrate_pivot(files["pivot_json"])
        save_calibration(out / "calibration" / "pivot.yaml", pivot)
        summary["stages"]["calibrate_pivot"] = {
            "residual_rms_mm": pivot.residual_rms_mm,
            "tcp_error_mm": float(np.linalg.norm(np.subtract(pivot.p_tracker_tcp, truth["p_tracker_tcp"])) * 1e3)}
        bar.update()

        bar.set_postfix_str("F/T payload calibration")
        ft = calibrate_ft(files["ft_episode"])
        save_calibration(out / "calibration" / "ft.yaml", ft)
        summary["stages"]["calibrate_ft"] = {
            "mass_kg": ft.mass, "mass_error_pct": 100 * (ft.mass / truth["mass"] - 1),
            "com_error_mm": float(np.linalg.norm(np.subtract(ft.com, truth["com"])) * 1e3),
            "force_bias_error_n": float(np.abs(np.subtract(ft.force_bias, truth["force_bias"])).max())}
        bar.update()

        bar.set_postfix_str("handheld demonstration")
        summary["stages"]["synth_handheld"] = _handheld(out, seed)
        bar.update()

        bar.set_postfix_str("synchronisation")
        summary["stages"]["sync"] = _sync(out)
        bar.update()

        bar.set_postfix_str("kinematic mapping")
        board = calibrate_board(files["board_json"])
        save_calibration(out / "calibration" / "board.yaml", board)
        summary["stages"]["map"] = _map(out, tracker, board)
        bar.update()

        bar.set_postfix_str("retiming")
        summary["stages"]["retime"] = _retime(out)
        bar.update()

    summary["pending_stages"] = list(PENDING_STAGES)
    summary["wall_time_s"] = time.perf_counter() - t0
    write_text_atomic(out / "summary.json", json.dumps(summary, indent=2))
    _print_summary(out, files, summary)
    return summary


def _handheld(out: Path, seed: int) -> dict:
    from .conventions import EVENT_CLASSES
    from .episode.validate import validate_episode
    from .sim.dataset import write_handheld_dataset

    t0 = time.perf_counter()
    write_handheld_dataset(out / "handheld", episodes=1, seed=seed, progress=False)
    report = validate_episode(out / "handheld" / "handheld_0000.h5")
    return {"episodes": 1, "generation_s": time.perf_counter() - t0,
            "duration_s": max(s.duration_s for s in report.streams),
            "label_frames": {k: report.label_counts.get(k, 0) for k in EVENT_CLASSES},
            "path": str(out / "handheld" / "handheld_0000.h5")}


def _sync(out: Path) -> dict:
    from .episode.io import EpisodeFile, write_episode
    from .sync import synchronise

    with EpisodeFile(out / "handheld" / "handheld_0000.h5") as ep:
        synced, report = synchronise(ep)
    write_episode(out / "handheld" / "handheld_0000_sync.h5", synced)
    return {"rate_hz": report.rate_hz, "frames": report.frames,
            "dropped_tracker_frames": {s.key: s.dropped_frames for s in report.streams if "tracker" in s.key}}


def _map(out: Path, tracker, board) -> dict:
    from .mapping import map_episode, write_mapped

    result = map_episode(out / "handheld" / "handheld_0000.h5", np.array(tracker.T_tracker_tcp),
                         np.array(board.T_vive_world))
    write_mapped(out / "handheld" / "handheld_0000_mapped.h5", result)
    report = result.report()
    return {arm: {k: r[k] for k in ("reached_fraction", "worst_position_residual_mm", "min_manipulability",
                                    "self_collision_frames")} | {"min_joint_margin_rad": min(r["min_joint_margin_rad"])}
            for arm, r in report["arms"].items()} | {"arm_arm_collision_frames": report["arm_arm_collision_frames"]}


def _retime(out: Path) -> dict:
    from .retiming import check_limits, retime_mapped, write_retimed

    traj, episode = retime_mapped(out / "handheld" / "handheld_0000_mapped.h5")
    write_retimed(out / "handheld" / "handheld_0000_retimed.h5", episode)
    errors = [max(s.max_tcp_error_mm.values()) for s in traj.skills]
    return {"skills": len(traj.skills), "demo_s": float(traj.demo_time[-1] - traj.demo_time[0]),
            "robot_s": float(traj.robot_time[-1]), "skills_within_1mm": int(sum(e <= 1.0 for e in errors)),
            "worst_tcp_error_mm": float(max(errors)),
            "limit_ratios": {a: check_limits(q).__dict__ for a, q in traj.q.items()}}


def _print_summary(out: Path, files: dict, summary: dict) -> None:
    s = summary["stages"]
    t, p, f = s["calibrate_tracker"], s["calibrate_pivot"], s["calibrate_ft"]
    print(f"tracker: residual {t['residual_rms_mm']:.2f} mm / {t['residual_rms_deg']:.3f} deg RMS, "
          f"{t['inliers']}/{t['pairs']} inliers; error vs truth X {t['X_error_mm']:.2f} mm {t['X_error_deg']:.3f} deg, "
          f"Y {t['Y_error_mm']:.2f} mm {t['Y_error_deg']:.3f} deg")
    print(f"pivot:   residual {p['residual_rms_mm']:.2f} mm RMS; TCP error {p['tcp_error_mm']:.2f} mm")
    print(f"F/T:     mass {f['mass_kg']:.4f} kg ({f['mass_error_pct']:+.3f} %), com error {f['com_error_mm']:.3f} mm")
    h, y = s["synth_handheld"], s["sync"]
    print(f"handheld: 1 demo of {h['duration_s']:.1f} s generated in {h['generation_s']:.1f} s; labels "
          + ", ".join(f"{k} {v}" for k, v in h["label_frames"].items()))
    print(f"sync:    {y['frames']} frames at {y['rate_hz']:.2f} Hz; dropped tracker frames {y['dropped_tracker_frames']}")
    m, r = s["map"], s["retime"]
    print("map:     " + "; ".join(f"{a} {v['reached_fraction'] * 100:.1f} % reached, worst {v['worst_position_residual_mm']:.3f} mm"
                                  for a, v in m.items() if isinstance(v, dict))
          + f"; arm-arm collision frames {m['arm_arm_collision_frames']}")
    print(f"retime:  {r['skills']} skills, demo {r['demo_s']:.1f} s -> robot {r['robot_s']:.1f} s; "
          f"{r['skills_within_1mm']} within 1 mm TCP error (worst {r['worst_tcp_error_mm']:.2f} mm)")
    print("rerun a stage:")
    print(f"  tacumi-transfer calibrate tracker {files['hand_eye_episode']} --out {out}/calibration/tracker.yaml")
    print(f"  tacumi-transfer calibrate pivot {files['pivot_json']} --out {out}/calibration/pivot.yaml")
    print(f"  tacumi-transfer calibrate ft {files['ft_episode']} --out {out}/calibration/ft.yaml")
    print(f"  tacumi-transfer synth --domain handheld --episodes 1 --seed {summary['seed']} --out {out}/handheld")
    print(f"  tacumi-transfer sync {out}/handheld/handheld_0000.h5 --out {out}/handheld/handheld_0000_sync.h5")
    print(f"  tacumi-transfer calibrate board {files['board_json']} --out {out}/calibration/board.yaml")
    print(f"  tacumi-transfer map {out}/handheld/handheld_0000.h5 --calibration {out}/calibration/tracker.yaml "
          f"--calibration {out}/calibration/board.yaml --out {out}/handheld/handheld_0000_mapped.h5")
    print(f"  tacumi-transfer retime {out}/handheld/handheld_0000_mapped.h5 --out {out}/handheld/handheld_0000_retimed.h5")
    print("not built yet: " + ", ".join(summary["pending_stages"]))
    print(f"summary: {out}/summary.json ({summary['wall_time_s']:.1f} s)")
