"""The ``tacumi-transfer`` command: a thin layer over the Python API.

Every user mistake surfaces as :class:`~tacumi_transfer.errors.InputError` and is
printed as one line on stderr with exit status 2; no traceback.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import asdict
from pathlib import Path

import numpy as np

from .. import __version__
from ..errors import InputError

EXIT_OK, EXIT_USAGE = 0, 2


def _print_json(obj) -> None:
    print(json.dumps(obj, indent=2, default=_json_default))


def _json_default(value):
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    raise TypeError(type(value).__name__)


# --- info / validate / sync -------------------------------------------------------------------

def cmd_info(args) -> int:
    from ..episode.validate import validate_episode

    report = validate_episode(args.path, max_gap_frames=float("inf"))
    if args.json:
        _print_json(asdict(report))
        return EXIT_OK
    print(f"{report.path}: platform {report.platform}, task {report.task}")
    print(f"{'stream':28s} {'samples':>8s} {'rate Hz':>8s} {'measured':>9s} {'dur s':>7s} {'dropped':>7s}  shape")
    for s in report.streams:
        print(f"{s.key:28s} {s.samples:8d} {s.rate_hz:8.2f} {s.measured_rate_hz:9.2f} {s.duration_s:7.2f} "
              f"{s.dropped_frames:7d}  {s.sample_shape}")
    if report.label_counts:
        counts = ", ".join(f"{k} {v}" for k, v in report.label_counts.items())
        print(f"labels: {counts}; {report.segments} segments")
    return EXIT_OK


def cmd_validate(args) -> int:
    from ..episode.validate import validate_episode

    paths = _episode_paths(args.path)
    results = [validate_episode(p, max_gap_frames=args.max_gap_frames) for p in paths]
    if args.json:
        _print_json({"valid": True, "episodes": [r.path for r in results]})
    else:
        for r in results:
            print(f"{r.path}: ok ({len(r.streams)} streams)")
    return EXIT_OK


def _episode_paths(path: str) -> list[Path]:
    p = Path(path)
    if p.is_dir():
        files = sorted(p.glob("*.h5"))
        if not files:
            raise InputError("folder holds no .h5 episodes", file=str(p))
        return files
    return [p]


def cmd_sync(args) -> int:
    from ..episode.io import EpisodeFile, write_episode
    from ..sync import synchronise

    offsets = {}
    for item in args.offset or []:
        key, _, value = item.partition("=")
        try:
            offsets[key] = float(value)
        except ValueError:
            raise InputError(f"--offset expects STREAM=SECONDS, got {item!r}") from None
    with EpisodeFile(args.path) as ep:
        if args.align:
            offsets.update(_estimate_alignment(ep, args.align))
        synced, report = synchronise(ep, rate_hz=args.rate, offsets_s=offsets, method=args.method)
    write_episode(args.out, synced)
    summary = {"out": str(args.out), "rate_hz": report.rate_hz, "frames": report.frames,
               "t_start": report.t_start, "t_end": report.t_end, "offsets_s": offsets,
               "streams": [asdict(s) for s in report.streams]}
    if args.json:
        _print_json(summary)
    else:
        print(f"wrote {args.out}: {report.frames} frames at {report.rate_hz:.3f} Hz "
              f"({report.t_start:.3f}-{report.t_end:.3f} s)")
        for s in report.streams:
            age = "" if s.max_frame_age_s is None else f", max frame age {s.max_frame_age_s * 1e3:.1f} ms"
            print(f"  {s.key:28s} dropped {s.dropped_frames}, longest gap {s.longest_gap_s * 1e3:.1f} ms{age}")
    return EXIT_OK


def _estimate_alignment(ep, spec: str) -> dict[str, float]:
    """``--align A,B``: offset of stream B against A from speed (poses) or magnitude (others)."""
    from ..episode.schema import STREAM_SPECS
    from ..sync import estimate_clock_offset, pose_speed, vector_magnitude

    keys = spec.split(",")
    if len(keys) != 2:
        raise InputError(f"--align expects two stream keys A,B, got {spec!r}")
    signals = []
    for key in keys:
        stream = ep.stream(key)
        ts, data = np.asarray(stream.timestamps[()]), np.asarray(stream.data[()])
        kind = STREAM_SPECS[stream.name].kind
        if kind == "image":
            raise InputError("cannot align on an image stream", file=str(ep.path), stream=key)
        signals.append((ts, pose_speed(ts, data) if kind == "pose" else vector_magnitude(data.reshape(len(data), -1))))
    est = estimate_clock_offset(signals[0][0], signals[0][1], signals[1][0], signals[1][1])
    print(f"estimated offset of {keys[1]} against {keys[0]}: {est.offset_s * 1e3:.1f} ms "
          f"(correlation {est.correlation:.2f})", file=sys.stderr)
    return {keys[1]: est.offset_s}


# --- calibrate ---------------------------------------------------------------------------------

def cmd_calibrate(args) -> int:
    from ..calibration import calibrate_board, calibrate_ft, calibrate_pivot, calibrate_tracker, save_calibration

    run = {"tracker": calibrate_tracker, "pivot": calibrate_pivot, "ft": calibrate_ft,
           "board": calibrate_board}[args.which]
    cal = run(args.input)
    if args.out:
        save_calibration(args.out, cal)
    if args.json:
        _print_json(cal.model_dump())
        return EXIT_OK
    if cal.kind == "tracker":
        print(f"tracker-to-TCP from {cal.n_samples} pairs ({cal.n_inliers} inliers): "
              f"residual RMS {cal.residual_rms_mm:.3f} mm, {cal.residual_rms_deg:.4f} deg")
        print("T_flange_tracker =\n" + _fmt(cal.T_flange_tracker) + "\nT_base_world =\n" + _fmt(cal.T_base_world))
    elif cal.kind == "board":
        print(f"board registration from {cal.n_samples} points: residual RMS {cal.residual_rms_mm:.3f} mm")
        print("T_vive_world =\n" + _fmt(cal.T_vive_world))
    elif cal.kind == "pivot":
        print(f"pivot from {cal.n_samples} poses ({cal.n_inliers} inliers): residual RMS {cal.residual_rms_mm:.3f} mm")
        print(f"p_tracker_tcp = {np.round(cal.p_tracker_tcp, 5).tolist()} m")
    else:
        print(f"F/T payload from {cal.n_samples} orientations (condition number {cal.condition_number:.1f}): "
              f"residual RMS {cal.residual_rms_force_n:.4f} N, {cal.residual_rms_torque_nm:.5f} Nm")
        print(f"mass {cal.mass:.4f} kg, com {np.round(np.array(cal.com) * 1e3, 2).tolist()} mm, "
              f"force bias {np.round(cal.force_bias, 4).tolist()} N, torque bias {np.round(cal.torque_bias, 5).tolist()} Nm")
    if args.out:
        print(f"wrote {args.out}")
    return EXIT_OK


def _fmt(M) -> str:
    return "\n".join("  " + " ".join(f"{v:+.6f}" for v in row) for row in M)


# --- map / retime ------------------------------------------------------------------------------

_CALIBRATION_SOURCES = {"tracker": "a tracker calibration (calibrate tracker)",
                        "board": "a board registration (calibrate board)",
                        "ft": "an F/T payload calibration (calibrate ft)"}


def _calibrations(paths: list[str], need: tuple[str, ...], stage: str) -> dict:
    """The calibration files ``paths`` by kind; exactly the kinds in ``need`` are required."""
    from ..calibration import load_calibration

    found = {}
    for path in paths or []:
        cal = load_calibration(path)
        if cal.kind not in need:
            raise InputError(f"a {cal.kind!r} calibration is not used by {stage} (give {', '.join(need)})", file=path)
        found[cal.kind] = cal
    for kind in need:
        if kind not in found:
            raise InputError(f"--calibration needs {_CALIBRATION_SOURCES[kind]} as well")
    return found


def _mapping_calibration(paths: list[str]) -> tuple[np.ndarray, np.ndarray]:
    cals = _calibrations(paths, ("tracker", "board"), "the mapping")
    return np.array(cals["tracker"].T_tracker_tcp), np.array(cals["board"].T_vive_world)


def _report_latency(latency_s: float, estimate) -> None:
    """One stderr line for an estimated tracker latency (stdout stays machine-readable)."""
    if estimate is None:
        return
    from ..mapping.latency import MIN_CORRELATION

    if estimate.correlation < MIN_CORRELATION:
        print(f"tracker latency: no usable tremor signal (correlation {estimate.correlation:.2f}); using 0 ms",
              file=sys.stderr)
    else:
        print(f"tracker latency: {latency_s * 1e3:.1f} ms, estimated from the F/T sensor "
              f"(correlation {estimate.correlation:.2f})", file=sys.stderr)


def cmd_map(args) -> int:
    from ..mapping import load_placement, map_episode, resolve_latency, write_mapped

    T_tracker_tcp, T_vive_world = _mapping_calibration(args.calibration)
    placement = load_placement(args.placement) if args.placement else None
    latency_s, estimate = resolve_latency(args.tracker_latency_ms, args.episode, T_tracker_tcp, T_vive_world)
    _report_latency(latency_s, estimate)
    result = map_episode(args.episode, T_tracker_tcp, T_vive_world, placement=placement, search=args.search_base,
                         latency_s={h: latency_s for h in ("left", "right")}, rate_hz=args.rate)
    out = Path(args.out) if args.out else Path(args.episode).with_name(Path(args.episode).stem + "_mapped.h5")
    write_mapped(out, result)
    report = result.report() | {"out": str(out), "tracker_latency_s": latency_s}
    if args.json:
        _print_json(report)
        return EXIT_OK
    for hand, r in report["arms"].items():
        print(f"{hand} arm: {r['reached_fraction'] * 100:.1f} % of {r['frames']} frames reached; worst residual "
              f"{r['worst_position_residual_mm']:.3f} mm / {r['worst_rotation_residual_deg']:.3f} deg; "
              f"min manipulability {r['min_manipulability']:.4f}; min joint margin "
              f"{min(r['min_joint_margin_rad']):.3f} rad; jumps {len(r['joint_jumps'])}; "
              f"self-collision frames {r['self_collision_frames']}")
        for u in r["unreachable_examples"]:
            print(f"  unreachable frame {u['frame']} (t={u['time_s']:.2f} s): {u['position_residual_mm']:.2f} mm, "
                  f"{u['rotation_residual_deg']:.2f} deg, joints at limit {u['joints_at_limit']}")
    print(f"arm-arm collision frames: {report['arm_arm_collision_frames']}")
    print(f"wrote {out}")
    return EXIT_OK


def cmd_retime(args) -> int:
    from ..retiming import check_limits, retime_mapped, write_retimed

    traj, episode = retime_mapped(args.mapped, tolerance_m=args.tolerance_mm * 1e-3)
    write_retimed(args.out, episode)
    checks = {a: check_limits(q).__dict__ for a, q in traj.q.items()}
    report = {"out": str(args.out), "robot_duration_s": float(traj.robot_time[-1]),
              "demo_duration_s": float(traj.demo_time[-1] - traj.demo_time[0]),
              "limit_ratios": checks,
              "skills": [{"class": s.class_name, "demo_s": s.demo_end - s.demo_start,
                          "robot_s": s.robot_end - s.robot_start, "alpha": s.alpha,
                          "max_tcp_error_mm": s.max_tcp_error_mm} for s in traj.skills]}
    if args.json:
        _print_json(report)
        return EXIT_OK
    print(f"{len(traj.skills)} skills: demo {report['demo_duration_s']:.1f} s -> robot {report['robot_duration_s']:.1f} s")
    for s in report["skills"]:
        err = max(s["max_tcp_error_mm"].values())
        print(f"  {s['class']:20s} demo {s['demo_s']:6.2f} s  robot {s['robot_s']:6.2f} s  alpha {s['alpha']:.2f}  "
              f"TCP error {err:.2f} mm")
    for a, c in checks.items():
        print(f"{a} arm limit use (1 = at the limit): position {c['position']:.3f}, velocity {c['velocity']:.3f}, "
              f"acceleration {c['acceleration']:.3f}, jerk {c['jerk']:.3f}")
    print(f"wrote {args.out}")
    return EXIT_OK


# --- segmentation ------------------------------------------------------------------------------

def cmd_metrics(args) -> int:
    from ..segmentation.data import paired_label_files, read_label_file
    from ..segmentation.metrics import evaluate

    preds, gts = [], []
    for g, p in paired_label_files(args.gt, args.pred):
        y, yhat = read_label_file(g), read_label_file(p)
        if len(y) != len(yhat):
            raise InputError(f"prediction has {len(yhat)} frames, ground truth {len(y)}", file=str(p))
        gts.append(y)
        preds.append(yhat)
    scores = evaluate(preds, gts, background=tuple(args.background or ()))
    result = scores.as_json() | {"background": args.background or []}
    if args.json:
        _print_json(result)
    else:
        print(f"{scores.episodes} episodes, {scores.frames} frames; background: {', '.join(args.background or []) or 'none'}")
        print(f"accuracy {scores.accuracy:.2f}  edit {scores.edit:.2f}  F1@10 {scores.f1[0.1]:.2f}  "
              f"F1@25 {scores.f1[0.25]:.2f}  F1@50 {scores.f1[0.5]:.2f}  boundary F1 {scores.boundary_f1:.2f}")
    return EXIT_OK


def _feature_config(args):
    from ..segmentation.features import FeatureConfig

    return FeatureConfig(modalities=tuple(m.strip() for m in args.modalities.split(",") if m.strip()),
                         image_size=args.image_size, tactile_weights=args.tactile_weights,
                         camera_weights=args.camera_weights, trigger_model=args.trigger_model)


def _extractor(args, config):
    """Feature extractor with the dataset's cache folder (``--cache`` overrides it)."""
    from ..segmentation.features import FeatureExtractor

    return FeatureExtractor(config, cache_dir=args.cache or Path(args.dataset) / ".features")


def cmd_train_trigger(args) -> int:
    from ..segmentation.train import save_segmenter
    from ..segmentation.trigger_model import load_trigger_sequences, train_trigger_model

    splits = {split: load_trigger_sequences(Path(args.dataset), split) for split in ("train", "val")}
    if not splits["train"]:
        raise InputError("dataset has no 'train' episodes", file=str(args.dataset))
    model, info = train_trigger_model(splits["train"], splits["val"], arch=args.arch or "tcn", epochs=args.epochs,
                                      seed=args.seed, progress=True)
    save_segmenter(args.out, model)
    result = {"out": str(args.out), "task": "trigger", "best_val_accuracy": info["best_val_accuracy"],
              "epochs_run": info["epochs_run"]}
    if args.json:
        _print_json(result)
    else:
        print(f"trained trigger-artefact {args.arch or 'tcn'} ({info['epochs_run']} epochs, best validation accuracy "
              f"{info['best_val_accuracy']:.2f} %); wrote {args.out}")
    return EXIT_OK


def cmd_train(args) -> int:
    from ..segmentation.data import load_sequences
    from ..segmentation.train import TrainConfig, save_segmenter, train_segmenter

    if args.task == "trigger":
        return cmd_train_trigger(args)
    config = _feature_config(args)
    extractor = _extractor(args, config)
    train = load_sequences(args.dataset, "train", extractor)
    val = load_sequences(args.dataset, "val", extractor)
    if not train:
        raise InputError("dataset has no 'train' episodes", file=str(args.dataset))
    arch = args.arch or "bilstm"
    seg, info = train_segmenter(train, val, config, TrainConfig(arch=arch, epochs=args.epochs, seed=args.seed,
                                                                class_balanced=args.class_balanced))
    save_segmenter(args.out, seg)
    result = {"out": str(args.out), "arch": arch, "modalities": list(config.modalities),
              "epochs_run": info["epochs_run"], "best_val_accuracy": info["best_val_accuracy"],
              "train_windows": info["train_windows"]}
    if args.json:
        _print_json(result)
    else:
        print(f"trained {arch} on {len(train)} episodes ({info['train_windows']} windows), "
              f"{info['epochs_run']} epochs, best validation accuracy {info['best_val_accuracy']:.2f} %; wrote {args.out}")
    return EXIT_OK


def cmd_evaluate(args) -> int:
    from ..segmentation.data import load_sequences
    from ..segmentation.train import load_segmenter

    seg = load_segmenter(args.checkpoint)
    if seg.train_config.task == "trigger":
        from ..segmentation.trigger_model import load_trigger_sequences

        sequences = load_trigger_sequences(Path(args.dataset), args.split)
    else:
        sequences = load_sequences(args.dataset, args.split, _extractor(args, seg.feature_config))
    if not sequences:
        raise InputError(f"dataset has no {args.split!r} episodes", file=str(args.dataset))
    scores = seg.score(sequences, background=tuple(args.background or ()))
    result = scores.as_json() | {"checkpoint": str(args.checkpoint), "split": args.split}
    if args.json:
        _print_json(result)
    else:
        print(f"{len(sequences)} episodes: accuracy {scores.accuracy:.2f}  edit {scores.edit:.2f}  "
              f"F1@10/25/50 {scores.f1[0.1]:.1f}/{scores.f1[0.25]:.1f}/{scores.f1[0.5]:.1f}  ECE {scores.ece:.3f}")
    return EXIT_OK


def cmd_ablate(args) -> int:
    from ..segmentation.ablation import run_ablation

    sets = tuple(x.strip() for x in args.sets.split(",")) if args.sets else None
    table = run_ablation(Path(args.dataset), Path(args.cross) if args.cross else None, epochs=args.epochs,
                         image_size=args.image_size, seed=args.seed, archs=tuple(args.archs.split(",")),
                         ft_mode=args.ft_mode, sets=sets)
    if args.json:
        _print_json(table)
    return EXIT_OK


# --- synth / demo ------------------------------------------------------------------------------

def cmd_synth(args) -> int:
    if args.domain == "calibration":
        from ..calibration.synthetic import write_calibration_sessions

        files = write_calibration_sessions(Path(args.out), seed=args.seed, n_pairs=args.pairs)
        result = {k: str(v) for k, v in files.items()}
    elif args.domain == "handheld":
        from ..sim.dataset import write_handheld_dataset
        from ..sim.handheld import HandheldConfig

        if args.episodes < 1:
            raise InputError("--episodes must be at least 1")
        config = HandheldConfig(render_camera=not args.no_camera)
        manifest = write_handheld_dataset(Path(args.out), episodes=args.episodes, seed=args.seed, config=config)
        result = {"out": str(args.out), "episodes": [e.file for e in manifest.episodes],
                  "splits": {s: sum(e.split == s for e in manifest.episodes) for s in ("train", "val", "test")}}
    else:
        from ..sim.dataset import write_teleop_dataset
        from ..sim.teleop import quick_teleop_config

        if args.episodes < 1:
            raise InputError("--episodes must be at least 1")
        manifest = write_teleop_dataset(Path(args.out), episodes=args.episodes, seed=args.seed,
                                        config=quick_teleop_config(render_camera=not args.no_camera))
        result = {"out": str(args.out), "episodes": [e.file for e in manifest.episodes], "splits": {"test": len(
            manifest.episodes)}}
    if args.json:
        _print_json(result)
    else:
        for k, v in result.items():
            print(f"{k}: {v}")
    return EXIT_OK


def cmd_replay(args) -> int:
    from ..replay import CellConfig, ReplayConfig, replay_retimed, write_replayed
    from ..sim.board import layout_from_dict
    from ..sim.sensors import CameraModel

    scene = None
    if args.scene:
        import yaml

        try:
            scene = layout_from_dict(yaml.safe_load(Path(args.scene).read_text()))
        except (OSError, yaml.YAMLError, TypeError, KeyError, ValueError) as exc:
            raise InputError(f"cannot read the scene description: {exc}", file=args.scene) from None
    config = ReplayConfig(cell=CellConfig(physics_rate_hz=args.physics_rate, solver_iterations=args.solver_iterations),
                          camera=CameraModel(rate_hz=args.camera_rate) if args.camera_rate > 0 else None,
                          nudge_m=args.nudge_um * 1e-6)
    result, episode = replay_retimed(args.retimed, config, scene=scene, progress=not args.json)
    write_replayed(args.out, episode)
    report = {"out": str(args.out), "robot_s": result.robot_s, "wall_s": result.wall_s,
              "real_time_factor": result.real_time_factor, "clips_captured": result.clips,
              "grasps": [{"time_s": t, "arm": a, "caught": c} for t, a, c in result.caught]}
    if args.json:
        _print_json(report)
        return EXIT_OK
    print(f"replayed {result.robot_s:.1f} s of robot time in {result.wall_s:.1f} s "
          f"({result.real_time_factor:.2f}x real time); clips holding the cable: {result.clips}")
    for t, arm, caught in result.caught:
        print(f"  {t:8.2f} s  {arm:5s} jaw closed {'on the cable' if caught else 'on nothing'}")
    print(f"wrote {args.out}")
    return EXIT_OK


def cmd_compare(args) -> int:
    from ..compare import compare_episodes, plot_comparison
    from ..mapping import resolve_latency
    from ..robots import Payload

    cals = _calibrations(args.calibration, ("tracker", "board", "ft"), "the wrench comparison")
    ft = cals["ft"]
    T_tracker_tcp, T_vive_world = np.array(cals["tracker"].T_tracker_tcp), np.array(cals["board"].T_vive_world)
    latency_s, estimate = resolve_latency(args.tracker_latency_ms, args.demo, T_tracker_tcp, T_vive_world)
    _report_latency(latency_s, estimate)
    payload = Payload(float(ft.mass), np.array(ft.com), np.zeros((3, 3)))
    inject = None
    if args.inject_error:
        parts = args.inject_error.split(",")
        try:
            deg, mm = float(parts[0]), float(parts[1])
            axis = parts[2] if len(parts) > 2 else "z"
            if axis not in ("x", "y", "z") or len(parts) > 3:
                raise ValueError(axis)
        except (ValueError, IndexError):
            raise InputError("--inject-error wants DEG,MM[,AXIS] (e.g. 5,10 or 5,10,x)") from None
        inject = (deg, mm * 1e-3, axis)
    results = compare_episodes(args.demo, args.replayed, T_tracker_tcp=T_tracker_tcp,
                               T_vive_world=T_vive_world, payload=payload,
                               inject_error=inject, bandwidth_hz=args.bandwidth, floor_replayed=args.floor,
                               latency_s=latency_s)
    plots = []
    if args.plots:
        plots = [str(p) for p in plot_comparison(results, Path(args.plots))]
    report = {name: r.summary() for name, r in results.items()} | {"plots": plots}
    if args.json:
        _print_json(report)
        return EXIT_OK
    for name, r in results.items():
        o, per_skill = r.overall, r.skill_force_nrmse()
        print(f"{name}: force NRMSE {o.force_nrmse:.3f} (per skill: median {per_skill['median']:.3f}, "
              f"duration-weighted {per_skill['duration_weighted']:.3f}), torque NRMSE {o.torque_nrmse:.3f}; "
              f"verdicts {r.verdict_counts()}")
        print("  per-axis NRMSE " + " ".join(f"{a} {v:.3f}" for a, v in o.nrmse.items()))
        if r.frame_fit is not None:
            ff = r.frame_fit
            print(f"  frame fit: rotation {np.round(ff.rotation_deg, 2).tolist()} deg, "
                  f"offset {np.round(ff.offset_mm, 1).tolist()} mm ({ff.samples} samples)")
        if "floor" in r.extra:
            fl = r.extra["floor"]
            print(f"  repeatability floor (nudged replay): force NRMSE {fl['force_nrmse']:.3f}, per-skill median "
                  f"{fl['skill_median']:.3f}; skills beyond 2x their floor and the match threshold: "
                  f"{fl['skills_above_floor']}/{len(r.skills)}")
        rise = r.extra.get("rise")
        if rise:
            print("  rise over the calibrated run: " + " ".join(f"{a} x{v:.2f}" for a, v in rise["nrmse_ratio"].items()))
    print(f"{'#':>3} {'skill':20s} {'demo s':>13} {'F nrmse':>8} {'T nrmse':>8} {'r(fx,fy,fz)':>20} "
          f"{'peak demo':>9} {'peak sim':>8}  verdict")
    for s in results["calibrated"].skills:
        r = ", ".join("nan" if np.isnan(s.pearson[a]) else f"{s.pearson[a]:.2f}" for a in ("fx", "fy", "fz"))
        print(f"{s.index:3d} {s.class_name:20s} {s.demo_start:6.1f}-{s.demo_end:6.1f} {s.force_nrmse:8.3f} "
              f"{s.torque_nrmse:8.3f} {r:>20} {s.peak_force_demo_n:9.2f} {s.peak_force_replay_n:8.2f}  {s.verdict}")
    for p in plots:
        print(f"wrote {p}")
    return EXIT_OK


def cmd_view(args) -> int:
    from ..viewer import ReplayViewer, load_viewer_data

    data = load_viewer_data(args.episode, fps=args.fps, max_frames=args.frames)
    viewer = ReplayViewer(data)
    if args.export:
        out = viewer.export_html(args.export)
        report = {"out": str(out), "frames": len(data.time), "bytes": out.stat().st_size}
        if args.json:
            _print_json(report)
        else:
            print(f"wrote {out} ({report['bytes'] / 1e6:.1f} MB, {report['frames']} frames)")
        return EXIT_OK
    viewer.animate(args.fps)
    print(f"meshcat (127.0.0.1 only): {viewer.vis.url()}  -- Ctrl-C to stop")
    try:
        import time

        while True:
            time.sleep(1.0)
    except KeyboardInterrupt:
        return EXIT_OK


def cmd_demo(args) -> int:
    from ..demo import run_demo

    summary = run_demo(Path(args.out), seed=args.seed, full=args.full, workers=args.workers)
    if args.json:
        _print_json(summary)
    return EXIT_OK


# --- parser ------------------------------------------------------------------------------------

def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="tacumi-transfer",
                                     description="Will handheld TacUMI demonstrations transfer to a robot?")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("info", help="streams, rates, durations and labels of an episode")
    p.add_argument("path", help="episode file (.h5)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=cmd_info)

    p = sub.add_parser("validate", help="check an episode (or a folder of episodes) against the schema")
    p.add_argument("path", help="episode file or folder of .h5 files")
    p.add_argument("--max-gap-frames", type=float, default=10.0,
                   help="largest allowed gap, in nominal sample periods (default 10)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_validate)

    p = sub.add_parser("sync", help="resample every stream onto one common clock")
    p.add_argument("path", help="episode file (.h5)")
    p.add_argument("--rate", type=float, default=1000.0 / 60.0, help="common clock rate in Hz (default 16.67)")
    p.add_argument("--out", required=True, help="output episode file")
    p.add_argument("--method", choices=("bin_mean", "lowpass"), default="bin_mean",
                   help="anti-alias rule for fast streams (default bin_mean)")
    p.add_argument("--offset", action="append", metavar="STREAM=SECONDS",
                   help="subtract a known clock offset from a stream (repeatable)")
    p.add_argument("--align", metavar="A,B", help="estimate B's offset against A by cross-correlation and apply it")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_sync)

    p = sub.add_parser("calibrate", help="tracker-to-TCP, pivot or F/T payload calibration")
    csub = p.add_subparsers(dest="which", required=True, metavar="KIND")
    for kind, text in (("tracker", "robot-world-hand-eye: T_base_flange X = Y T_world_tracker"),
                       ("pivot", "pivot calibration of the TCP in the tracker frame"),
                       ("ft", "F/T bias, payload mass and centre of mass (Kubus)"),
                       ("board", "board registration: T_vive_world from touched board points")):
        c = csub.add_parser(kind, help=text, description=text)
        c.add_argument("input", help="JSON samples or a calibration-session episode (.h5)")
        c.add_argument("--out", help="write the calibration YAML here")
        c.add_argument("--json", action="store_true", help="print the result as JSON")
        c.set_defaults(func=cmd_calibrate)

    p = sub.add_parser("map", help="map a demo's TCP paths onto two Pandas (IK, placement, reachability)")
    p.add_argument("episode", help="handheld episode (.h5)")
    p.add_argument("--calibration", action="append", required=True, metavar="FILE",
                   help="tracker calibration and board registration YAML (give both)")
    p.add_argument("--placement", help="robot base placement YAML (default robots/placement.yaml)")
    p.add_argument("--search-base", action="store_true", help="search each base pose for reachability")
    p.add_argument("--rate", type=float, default=60.0, help="mapping clock in Hz (default 60)")
    p.add_argument("--tracker-latency-ms", default="0", metavar="MS|auto",
                   help="the trackers' latency, removed from their timestamps: milliseconds, or 'auto' to "
                        "estimate it from the F/T sensor's inertial signal (default 0)")
    p.add_argument("--out", help="output mapped episode (default EPISODE_mapped.h5 beside the input)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_map)

    p = sub.add_parser("retime", help="retime a mapped demo skill by skill under Franka's limits (ruckig)")
    p.add_argument("mapped", help="mapped episode from `tacumi-transfer map`")
    p.add_argument("--out", required=True, help="output robot-time episode (1 kHz)")
    p.add_argument("--tolerance-mm", type=float, default=1.0, help="TCP tracking tolerance (default 1 mm)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_retime)

    p = sub.add_parser("replay", help="replay a retimed demo on two simulated Pandas in the cable world (PyBullet)")
    p.add_argument("retimed", help="retimed episode from `tacumi-transfer retime`")
    p.add_argument("--out", required=True, help="output robot episode")
    p.add_argument("--scene", help="scene description YAML (board layout) when the episode carries none")
    p.add_argument("--physics-rate", type=float, default=240.0,
                   help="physics = control rate in Hz (default 240, the demos' rate; 1000 follows every 1 kHz sample)")
    p.add_argument("--solver-iterations", type=int, default=30, help="PyBullet constraint-solver iterations")
    p.add_argument("--camera-rate", type=float, default=0.0, help="third-person camera rate in Hz (default 0: none)")
    p.add_argument("--nudge-um", type=float, default=0.0,
                   help="shift both bases this many micrometres along world x: a repeatability run for "
                        "`compare --floor` (e.g. 10)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_replay)

    p = sub.add_parser("compare", help="per-skill wrench comparison: replayed robot vs mapped demo, in {R}")
    p.add_argument("demo", help="the handheld demo episode")
    p.add_argument("replayed", help="its replay from `tacumi-transfer replay`")
    p.add_argument("--calibration", action="append", metavar="YAML",
                   help="tracker, board and ft calibration files (repeat)")
    p.add_argument("--inject-error", metavar="DEG,MM[,AXIS]",
                   help="also compare with a sensor-frame calibration error: DEG about the sensor AXIS (default z), "
                        "MM along its x")
    p.add_argument("--bandwidth", type=float, default=4.0,
                   help="common low-pass in Hz (default 4: below the hand tremor band, 8-12 Hz)")
    p.add_argument("--floor", metavar="NUDGED",
                   help="a second replay of the same retimed file with `replay --nudge-um`: the simulator's own "
                        "repeatability, reported per skill beside the mismatch")
    p.add_argument("--tracker-latency-ms", default="0", metavar="MS|auto",
                   help="the right tracker's latency, as given to `map` (default 0)")
    p.add_argument("--plots", metavar="DIR", help="write overlay and per-skill plots (PNG) here")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_compare)

    p = sub.add_parser("metrics", help="segmentation metrics, computed as the canonical MS-TCN evaluation")
    p.add_argument("--gt", required=True, help="ground-truth label file or folder (one label per line)")
    p.add_argument("--pred", required=True, help="prediction file or folder (one per line, or MS-TCN result format)")
    p.add_argument("--background", action="append", metavar="LABEL",
                   help="label excluded from segment metrics (repeatable; default none)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_metrics)

    def feature_args(q):
        q.add_argument("--modalities", default="camera,tactile,ft,pose",
                       help="comma-separated subset of camera,tactile,ft,pose (default all)")
        q.add_argument("--image-size", type=int, default=64, help="encoder input size in px (paper: 224)")
        q.add_argument("--tactile-weights", help="local ResNet-50 weights file (nothing is downloaded)")
        q.add_argument("--camera-weights", help="local ResNet-18 weights file (nothing is downloaded)")
        q.add_argument("--cache", help="feature cache folder (default DATASET/.features)")
        q.add_argument("--trigger-model", help="trigger-artefact checkpoint for F/T filtering (default: labelled triggers)")

    p = sub.add_parser("train", help="train a segmenter on a dataset's train split (early stopping on val)")
    p.add_argument("dataset", help="dataset folder with manifest.yaml")
    p.add_argument("--arch", choices=("bilstm", "tcn", "transformer", "mstcn"),
                   help="architecture (default: bilstm for events, tcn for the trigger model)")
    p.add_argument("--out", required=True, help="checkpoint (.safetensors)")
    p.add_argument("--epochs", type=int, default=30)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--class-balanced", action="store_true", help="inverse-sqrt-frequency class weights")
    p.add_argument("--task", choices=("events", "trigger"), default="events",
                   help="events: the event segmenter; trigger: the trigger-artefact model on raw F/T")
    feature_args(p)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_train)

    p = sub.add_parser("evaluate", help="score a checkpoint on a dataset split")
    p.add_argument("checkpoint")
    p.add_argument("dataset")
    p.add_argument("--split", default="test")
    p.add_argument("--background", action="append", metavar="LABEL", help="class id or name excluded from segments")
    p.add_argument("--cache", help="feature cache folder (default DATASET/.features)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_evaluate)

    p = sub.add_parser("ablate", help="the seed paper's modality x architecture grid, plus ours")
    p.add_argument("dataset", help="handheld dataset folder (train/val/test splits)")
    p.add_argument("--cross", help="robot/teleop dataset folder scored cross-domain")
    p.add_argument("--epochs", type=int, default=20)
    p.add_argument("--image-size", type=int, default=64)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--archs", default="bilstm,tcn,transformer,mstcn")
    p.add_argument("--ft-mode", choices=("raw", "contact"), default="raw",
                   help="F/T feature: raw sensor reading (the paper) or the platform-independent contact wrench in {R}")
    p.add_argument("--sets", help="comma-separated modality-set names to run (default: all six)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_ablate)

    p = sub.add_parser("synth", help="generate synthetic demonstrations or calibration sessions with ground truth")
    p.add_argument("--domain", default="handheld", choices=("handheld", "teleop", "calibration"),
                   help="handheld demos (default), teleop robot demos (simulated Franka pair, slower operator), "
                        "or calibration sessions")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--episodes", type=int, default=1, help="demonstrations to generate (default 1)")
    p.add_argument("--seed", type=int, default=0, help="dataset seed; identical seeds give identical files")
    p.add_argument("--no-camera", action="store_true", help="skip the third-person camera stream (faster)")
    p.add_argument("--pairs", type=int, default=30, help="calibration: hand-eye pose pairs (default 30)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_synth)

    p = sub.add_parser("view", help="3-D replay in meshcat: simulated Pandas, demo TCP path, ghost gripper")
    p.add_argument("episode", help="replayed (or teleop) robot episode")
    p.add_argument("--export", metavar="FILE", help="write a static HTML animation instead of serving live")
    p.add_argument("--fps", type=float, default=10.0, help="animation frames per second (default 10)")
    p.add_argument("--frames", type=int, default=150, help="at most this many frames (default 150)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_view)

    p = sub.add_parser("demo", help="run the pipeline on the built-in simulated default")
    p.add_argument("--out", default="tacumi_demo", help="output folder (default ./tacumi_demo)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--full", action="store_true",
                   help="paper-scale dataset: 28 handheld demos (about 30k frames), 6 teleop demos, 4 models")
    p.add_argument("--workers", type=int, default=None, help="processes for demo synthesis (default: up to 2)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=cmd_demo)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except InputError as exc:
        print(f"tacumi-transfer: error: {exc.one_line()}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("tacumi-transfer: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
