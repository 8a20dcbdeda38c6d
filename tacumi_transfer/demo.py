"""``tacumi-transfer demo``: the whole pipeline on the built-in simulated cable-mounting world.

Stages (each is also a command of its own; the demo prints them):
calibration sessions and calibrations -> handheld demos and teleop robot demos
(generated in parallel processes) -> sync, map, retime and replay of the first
demo on two simulated Pandas -> per-skill wrench comparison, with the true
calibration and with an injected sensor-frame error -> segmenter trained on
handheld episodes, scored on handheld and teleop episodes -> the HTML report,
``summary.json`` and a static 3-D replay page.
"""

from __future__ import annotations

import json
import os
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from .transforms import transform_errors


@dataclass(frozen=True)
class DemoSize:
    handheld: int
    teleop: int
    epochs: int
    archs: tuple[str, ...]


DEFAULT_SIZE = DemoSize(handheld=5, teleop=2, epochs=15, archs=("bilstm", "mstcn"))
FULL_SIZE = DemoSize(handheld=28, teleop=6, epochs=30, archs=("bilstm", "tcn", "transformer", "mstcn"))
"""About 30k handheld frames at 16.67 Hz, as the seed paper's dataset."""

INJECTED_ERROR = (5.0, 0.01, "z")
"""The calibration error injected for the sensitivity check: 5 deg about the sensor z, 1 cm along x."""


def _generate(job: tuple[str, Path, int, int]) -> str:
    """One episode in a worker process (top level so it pickles)."""
    domain, folder, index, seed = job
    from .episode.io import write_episode
    from .sim.dataset import episode_name, generate_dataset_episode

    path = folder / episode_name(domain, index)
    write_episode(path, generate_dataset_episode(domain, index, seed))
    return str(path)


def run_demo(out: Path, *, seed: int = 0, full: bool = False, workers: int | None = None) -> dict:
    """Run every stage into ``out`` and return the summary (also written to ``out/summary.json``)."""
    out = Path(out)
    size = FULL_SIZE if full else DEFAULT_SIZE
    workers = workers or min(2, os.cpu_count() or 1)
    t0 = time.perf_counter()
    summary: dict = {"seed": seed, "size": size.__dict__, "stages": {}, "commands": []}
    stages = summary["stages"]
    images: dict[str, bytes] = {}
    with tqdm(total=7, desc="demo", unit="stage") as bar:
        bar.set_postfix_str("calibration")
        cal = _calibrate(out, seed, stages, summary["commands"])
        bar.update()

        bar.set_postfix_str(f"synthesising {size.handheld} handheld + {size.teleop} teleop demos ({workers} processes)")
        t = time.perf_counter()
        _datasets(out, seed, size, workers)
        stages["synthesis"] = {"handheld_episodes": size.handheld, "teleop_episodes": size.teleop,
                               "wall_s": time.perf_counter() - t, "processes": workers}
        summary["commands"].append(f"tacumi-transfer synth --domain handheld --episodes {size.handheld} --seed {seed} "
                                   f"--out {out}/handheld")
        summary["commands"].append(f"tacumi-transfer synth --domain teleop --episodes {size.teleop} --seed {seed} "
                                   f"--out {out}/teleop")
        bar.update()

        bar.set_postfix_str("sync, map, retime")
        demo = out / "handheld" / "handheld_0000.h5"
        _sync_map_retime(out, demo, cal, stages, summary["commands"])
        bar.update()

        bar.set_postfix_str("replay on the simulated Franka pair")
        _replay(out, demo, stages, summary["commands"], workers)
        bar.update()

        bar.set_postfix_str("wrench comparison")
        _compare(out, demo, cal, stages, images, summary["commands"])
        bar.update()

        bar.set_postfix_str("segmenter: train on handheld, score on handheld and teleop")
        _segmenter(out, size, seed, stages, images, summary["commands"])
        bar.update()

        bar.set_postfix_str("report and viewer")
        _viewer(out, stages, summary["commands"])
        summary["headline"] = _headline(stages)
        summary["wall_time_s"] = time.perf_counter() - t0
        from .report import write_report

        report = write_report(out, summary, images)
        bar.update()
    _print_summary(out, summary, report)
    return summary


# --- stages -----------------------------------------------------------------------------------

def _calibrate(out: Path, seed: int, stages: dict, commands: list) -> dict:
    from .calibration import calibrate_board, calibrate_ft, calibrate_pivot, calibrate_tracker, save_calibration
    from .calibration.synthetic import write_calibration_sessions

    files = write_calibration_sessions(out / "sessions", seed=seed)
    truth = json.loads(Path(files["ground_truth"]).read_text())
    cal_dir = out / "calibration"
    tracker = calibrate_tracker(files["hand_eye_episode"])
    save_calibration(cal_dir / "tracker.yaml", tracker)
    ex = transform_errors(np.array(tracker.T_flange_tracker), np.array(truth["T_flange_tracker"]))
    ey = transform_errors(np.array(tracker.T_base_world), np.array(truth["T_base_world"]))
    stages["calibrate_tracker"] = {
        "residual_rms_mm": tracker.residual_rms_mm, "residual_rms_deg": tracker.residual_rms_deg,
        "inliers": tracker.n_inliers, "pairs": tracker.n_samples,
        "X_error_deg": ex[0], "X_error_mm": ex[1], "Y_error_deg": ey[0], "Y_error_mm": ey[1]}
    pivot = calibrate_pivot(files["pivot_json"])
    save_calibration(cal_dir / "pivot.yaml", pivot)
    stages["calibrate_pivot"] = {
        "residual_rms_mm": pivot.residual_rms_mm,
        "tcp_error_mm": float(np.linalg.norm(np.subtract(pivot.p_tracker_tcp, truth["p_tracker_tcp"])) * 1e3)}
    ft = calibrate_ft(files["ft_episode"])
    save_calibration(cal_dir / "ft.yaml", ft)
    stages["calibrate_ft"] = {
        "mass_kg": ft.mass, "mass_error_pct": 100 * (ft.mass / truth["mass"] - 1),
        "com_error_mm": float(np.linalg.norm(np.subtract(ft.com, truth["com"])) * 1e3),
        "force_bias_error_n": float(np.abs(np.subtract(ft.force_bias, truth["force_bias"])).max())}
    board = calibrate_board(files["board_json"])
    save_calibration(cal_dir / "board.yaml", board)
    if "T_vive_world" in truth:
        eb = transform_errors(np.array(board.T_vive_world), np.array(truth["T_vive_world"]))
        stages["calibrate_board"] = {"residual_rms_mm": board.residual_rms_mm, "error_deg": eb[0], "error_mm": eb[1]}
    for kind, src in (("tracker", files["hand_eye_episode"]), ("pivot", files["pivot_json"]),
                      ("ft", files["ft_episode"]), ("board", files["board_json"])):
        commands.append(f"tacumi-transfer calibrate {kind} {src} --out {cal_dir}/{kind}.yaml")
    return {"tracker": tracker, "ft": ft, "board": board, "dir": cal_dir}


def _datasets(out: Path, seed: int, size: DemoSize, workers: int) -> None:
    from .episode.manifest import write_manifest
    from .sim.dataset import dataset_manifest

    jobs = [("handheld", out / "handheld", i, seed) for i in range(size.handheld)]
    jobs += [("teleop", out / "teleop", i, seed) for i in range(size.teleop)]
    for folder in {j[1] for j in jobs}:
        folder.mkdir(parents=True, exist_ok=True)
    # Longest first (teleop episodes run ~4x longer), so the pool finishes together.
    jobs.sort(key=lambda j: j[0] != "teleop")
    with ProcessPoolExecutor(max_workers=workers) as pool:
        for _ in tqdm(pool.map(_generate, jobs), total=len(jobs), desc="episodes", unit="episode", leave=False):
            pass
    write_manifest(out / "handheld", dataset_manifest("handheld", size.handheld))
    write_manifest(out / "teleop", dataset_manifest("teleop", size.teleop))


def _sync_map_retime(out: Path, demo: Path, cal: dict, stages: dict, commands: list) -> None:
    from .episode.io import EpisodeFile, write_episode
    from .mapping import map_episode, write_mapped
    from .retiming import check_limits, retime_mapped, write_retimed
    from .sync import synchronise

    with EpisodeFile(demo) as ep:
        synced, report = synchronise(ep)
    write_episode(demo.with_name("handheld_0000_sync.h5"), synced)
    stages["sync"] = {"rate_hz": report.rate_hz, "frames": report.frames,
                      "dropped_tracker_frames": {s.key: s.dropped_frames for s in report.streams if "tracker" in s.key}}
    from .mapping import resolve_latency

    T_tracker_tcp, T_vive_world = np.array(cal["tracker"].T_tracker_tcp), np.array(cal["board"].T_vive_world)
    latency_s, estimate = resolve_latency("auto", demo, T_tracker_tcp, T_vive_world)
    cal["tracker_latency_s"] = latency_s
    with EpisodeFile(demo) as ep:  # the demo scores against the generator's truth; the stages never read it
        truth = (ep.read_ground_truth() or {}).get("clock_offsets", {})
    stages["tracker_latency"] = {"estimate_ms": latency_s * 1e3, "correlation": estimate.correlation,
                                 **{f"true_{h}_ms": float(truth[f"tracker_latency_{h}_s"]) * 1e3
                                    for h in ("left", "right") if f"tracker_latency_{h}_s" in truth}}
    result = map_episode(demo, T_tracker_tcp, T_vive_world, latency_s={"left": latency_s, "right": latency_s})
    mapped = demo.with_name("handheld_0000_mapped.h5")
    write_mapped(mapped, result)
    rep = result.report()
    stages["map"] = {arm: {k: r[k] for k in ("reached_fraction", "worst_position_residual_mm", "min_manipulability",
                                             "self_collision_frames")} | {"min_joint_margin_rad": min(r["min_joint_margin_rad"])}
                     for arm, r in rep["arms"].items()} | {"arm_arm_collision_frames": rep["arm_arm_collision_frames"]}
    traj, episode = retime_mapped(mapped)
    retimed = demo.with_name("handheld_0000_retimed.h5")
    write_retimed(retimed, episode)
    errors = [max(s.max_tcp_error_mm.values()) for s in traj.skills]
    stages["retime"] = {
        "skills": len(traj.skills), "demo_s": float(traj.demo_time[-1] - traj.demo_time[0]),
        "robot_s": float(traj.robot_time[-1]), "skills_within_1mm": int(sum(e <= 1.0 for e in errors)),
        "worst_tcp_error_mm": float(max(errors)), "limit_ratios": {a: check_limits(q).__dict__ for a, q in traj.q.items()},
        "per_skill": [{"class": s.class_name, "demo_s": s.demo_end - s.demo_start, "robot_s": s.robot_end - s.robot_start,
                       "alpha": s.alpha, "max_tcp_error_mm": max(s.max_tcp_error_mm.values())} for s in traj.skills]}
    cal_dir = cal["dir"]
    commands += [f"tacumi-transfer sync {demo} --out {demo.with_name('handheld_0000_sync.h5')}",
                 f"tacumi-transfer map {demo} --calibration {cal_dir}/tracker.yaml --calibration {cal_dir}/board.yaml "
                 f"--tracker-latency-ms auto --out {mapped}",
                 f"tacumi-transfer retime {mapped} --out {retimed}"]


NUDGE_UM = 10.0
"""The repeatability replay's base shift (micrometres): far below any calibration's error."""


def _replay_one(retimed: Path, replayed: Path, nudge_m: float):
    from .episode.validate import validate_episode
    from .replay import ReplayConfig, replay_retimed, write_replayed

    result, episode = replay_retimed(retimed, ReplayConfig(nudge_m=nudge_m))
    write_replayed(replayed, episode)
    validate_episode(replayed)
    return result


def _replay(out: Path, demo: Path, stages: dict, commands: list, workers: int) -> None:
    """The replay, and beside it (in a second process when there is one) the nudged repeatability replay."""
    retimed = demo.with_name("handheld_0000_retimed.h5")
    replayed = demo.with_name("handheld_0000_replayed.h5")
    nudged = demo.with_name("handheld_0000_replayed_nudged.h5")
    with ProcessPoolExecutor(max_workers=min(workers, 2)) as pool:
        main = pool.submit(_replay_one, retimed, replayed, 0.0)
        probe = pool.submit(_replay_one, retimed, nudged, NUDGE_UM * 1e-6)
        result = main.result()
        probe.result()
    stages["replay"] = {"robot_s": result.robot_s, "wall_s": result.wall_s, "rtf": result.real_time_factor,
                        "grasps": len(result.caught), "grasps_caught": int(sum(c[2] for c in result.caught)),
                        "clips": result.clips, "path": str(replayed), "nudged_path": str(nudged),
                        "rtf_note": "measured while the nudged replay ran in a second process"}
    commands.append(f"tacumi-transfer replay {retimed} --out {replayed}")
    commands.append(f"tacumi-transfer replay {retimed} --out {nudged} --nudge-um {NUDGE_UM:g}")


def _compare(out: Path, demo: Path, cal: dict, stages: dict, images: dict, commands: list) -> None:
    from .compare import VerdictThresholds, compare_episodes, plot_comparison
    from .robots import Payload

    ft = cal["ft"]
    results = compare_episodes(demo, demo.with_name("handheld_0000_replayed.h5"),
                               T_tracker_tcp=np.array(cal["tracker"].T_tracker_tcp),
                               T_vive_world=np.array(cal["board"].T_vive_world),
                               payload=Payload(float(ft.mass), np.array(ft.com), np.zeros((3, 3))),
                               inject_error=INJECTED_ERROR,
                               floor_replayed=demo.with_name("handheld_0000_replayed_nudged.h5"),
                               latency_s=cal.get("tracker_latency_s", 0.0))
    for path in plot_comparison(results, out / "plots"):
        images[path.stem] = path.read_bytes()
    th = VerdictThresholds()
    stages["compare"] = {name: r.summary() for name, r in results.items()}
    stages["compare"]["thresholds"] = (
        f"match: force-vector NRMSE <= {th.match_nrmse} and peak error <= max({th.peak_error_n} N, "
        f"{th.peak_error_ratio:.0%} of the demo peak); marginal: NRMSE <= {th.marginal_nrmse}; else mismatch. "
        "Both signals low-passed at 4 Hz (below the hand tremor); trigger intervals left out.")
    cal_dir = cal["dir"]
    commands.append(f"tacumi-transfer compare {demo} {demo.with_name('handheld_0000_replayed.h5')} "
                    f"--calibration {cal_dir}/tracker.yaml --calibration {cal_dir}/board.yaml "
                    f"--calibration {cal_dir}/ft.yaml --tracker-latency-ms auto --inject-error 5,10,z "
                    f"--floor {demo.with_name('handheld_0000_replayed_nudged.h5')} --plots {out}/plots")


def _segmenter(out: Path, size: DemoSize, seed: int, stages: dict, images: dict, commands: list) -> None:
    from .report.figures import confusion_png, per_class_f1_png, timelines_png
    from .segmentation.ablation import PAPER
    from .segmentation.data import load_sequences
    from .segmentation.features import FeatureConfig, FeatureExtractor
    from .segmentation.train import TrainConfig, train_segmenter

    config = FeatureConfig(seed=seed)
    hand = FeatureExtractor(config, cache_dir=out / "handheld" / ".features")
    robot = FeatureExtractor(config, cache_dir=out / "teleop" / ".features")
    train = load_sequences(out / "handheld", "train", hand, progress=False)
    val = load_sequences(out / "handheld", "val", hand, progress=False)
    test = load_sequences(out / "handheld", "test", hand, progress=False)
    cross = load_sequences(out / "teleop", None, robot, progress=False)
    rows, timeline_rows, confusions = [], [], {}
    for arch in size.archs:
        seg, info = train_segmenter(train, val, config, TrainConfig(arch=arch, epochs=size.epochs, seed=seed,
                                                                    class_balanced=(arch == "mstcn")), progress=False)
        h, r = seg.score(test), seg.score(cross)
        rows.append({"modalities": "all four", "arch": arch, "hand": h.as_json(), "robot": r.as_json(),
                     "paper": PAPER["all four"].get(arch), "epochs_run": info["epochs_run"]})
        confusions[f"{arch}: handheld test"] = np.array(h.confusion)
        confusions[f"{arch}: teleop (robot)"] = np.array(r.confusion)
        for name, seqs in (("handheld", test), ("teleop", cross)):
            timeline_rows.append((f"{arch} on {name} episode {seqs[0].name}", seqs[0].labels,
                                  seg.predict(seqs[0].features)[0]))
    stages["segmentation"] = {"train_episodes": len(train), "val_episodes": len(val), "test_episodes": len(test),
                              "cross_episodes": len(cross), "epochs": size.epochs, "rows": rows}
    images["per_class_f1"] = per_class_f1_png(
        [(f"{r['arch']} / {d}", r[d]["per_class_f1"]) for r in rows for d in ("hand", "robot")])
    keep = [k for k in confusions if k.startswith(("bilstm", "mstcn"))][:4]
    images["confusion"] = confusion_png({k: confusions[k] for k in keep})
    images["timelines"] = timelines_png(timeline_rows, config.rate_hz)
    commands.append(f"tacumi-transfer ablate {out}/handheld --cross {out}/teleop --epochs {size.epochs}")


def _viewer(out: Path, stages: dict, commands: list) -> None:
    from .viewer import ReplayViewer, load_viewer_data

    replayed = Path(stages["replay"]["path"])
    path = ReplayViewer(load_viewer_data(replayed)).export_html(out / "replay_3d.html")
    stages["viewer"] = {"path": str(path), "bytes": path.stat().st_size}
    commands.append(f"tacumi-transfer view {replayed}            # live, meshcat on 127.0.0.1")
    commands.append(f"tacumi-transfer view {replayed} --export {path}")


def _headline(stages: dict) -> dict:
    c = stages["compare"]
    seg = {r["arch"]: r for r in stages["segmentation"]["rows"]}
    out = {"tracker X error": f"{stages['calibrate_tracker']['X_error_mm']:.2f} mm",
           "retimed": f"{stages['retime']['demo_s']:.0f} s -> {stages['retime']['robot_s']:.0f} s",
           "wrench F-NRMSE (true / injected / floor)": f"{c['calibrated']['overall']['force_nrmse']:.3f} / "
                                                       f"{c['injected']['overall']['force_nrmse']:.3f} / "
                                                       f"{c['floor']['overall']['force_nrmse']:.3f}"}
    for arch, r in seg.items():
        out[f"{arch} acc hand / robot"] = f"{r['hand']['accuracy']:.1f} / {r['robot']['accuracy']:.1f} %"
    return out


def _print_summary(out: Path, summary: dict, report: Path) -> None:
    s = summary["stages"]
    t, p, f = s["calibrate_tracker"], s["calibrate_pivot"], s["calibrate_ft"]
    print(f"tracker: residual {t['residual_rms_mm']:.2f} mm / {t['residual_rms_deg']:.3f} deg RMS; error vs truth "
          f"X {t['X_error_mm']:.2f} mm {t['X_error_deg']:.3f} deg, Y {t['Y_error_mm']:.2f} mm {t['Y_error_deg']:.3f} deg")
    print(f"pivot:   residual {p['residual_rms_mm']:.2f} mm RMS; TCP error {p['tcp_error_mm']:.2f} mm")
    print(f"F/T:     mass {f['mass_kg']:.4f} kg ({f['mass_error_pct']:+.3f} %), com error {f['com_error_mm']:.3f} mm")
    y = s["synthesis"]
    print(f"synth:   {y['handheld_episodes']} handheld + {y['teleop_episodes']} teleop demos in {y['wall_s']:.0f} s")
    lat = s["tracker_latency"]
    print(f"latency: tracker {lat['estimate_ms']:.1f} ms from the F/T tremor signal (correlation "
          f"{lat['correlation']:.2f}; true right {lat.get('true_right_ms', float('nan')):.1f} ms, "
          f"left {lat.get('true_left_ms', float('nan')):.1f} ms)")
    m, r = s["map"], s["retime"]
    print("map:     " + "; ".join(f"{a} {v['reached_fraction'] * 100:.1f} % reached, worst "
                                  f"{v['worst_position_residual_mm']:.3f} mm" for a, v in m.items() if isinstance(v, dict)))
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
    print("         injected / true per-axis NRMSE: " + " ".join(f"{a} x{v:.2f}" for a, v in rise["nrmse_ratio"].items()))
    if "frame_fit_change" in rise:
        ch = rise["frame_fit_change"]
        print(f"         frame fit moved by {np.round(ch['rotation_deg'], 1).tolist()} deg, "
              f"{np.round(ch['offset_mm'], 1).tolist()} mm (injected: 5 deg about z, 10 mm along x of the sensor)")
    for row in s["segmentation"]["rows"]:
        print(f"segment: {row['arch']:12s} hand acc {row['hand']['accuracy']:5.1f} edit {row['hand']['edit']:5.1f} "
              f"| teleop acc {row['robot']['accuracy']:5.1f} edit {row['robot']['edit']:5.1f}")
    print("rerun a stage:")
    for cmd in summary["commands"]:
        print(f"  {cmd}")
    print(f"report:  {report}   summary: {out / 'summary.json'}   3-D replay: {s['viewer']['path']} "
          f"({s['viewer']['bytes'] / 1e6:.1f} MB)")
    print(f"wall time {summary['wall_time_s']:.0f} s")
