"""``replay``, ``compare``, ``view``: the robot re-enacts the demo, and how its forces compare."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..conventions import (
    DEFAULT_PHYSICS_RATE_HZ,
    DEFAULT_SOLVER_ITERATIONS,
    ENGINES,
    ENSEMBLE_BASE_SD_M,
    ENSEMBLE_JITTER_S,
)
from ..errors import InputError
from ..pipeline import CompareStage, ExportViewStage, ReplayStage, parse_latency
from ..pipeline.options import add_options, options_from_args
from .common import (
    EXIT_OK,
    add_dataset_args,
    check_single_out,
    is_dataset,
    number,
    out_file,
    out_folder,
    print_json,
    run_dataset,
)
from .kinematics import report_latencies


def _drop_grasp(text: str) -> tuple[str, int]:
    arm, _, k = text.partition(":")
    try:
        return arm, int(k)
    except ValueError:
        raise InputError(f"--drop-grasp wants ARM:K (e.g. left:1), got {text!r}") from None


def cmd_replay(args) -> int:
    from ..replay import ReplayConfig
    from ..sim.sensors import CameraModel

    config = ReplayConfig(physics_rate_hz=args.physics_rate, solver_iterations=args.solver_iterations,
                          engine=args.engine,
                          camera=CameraModel(rate_hz=args.camera_rate) if args.camera_rate > 0 else None,
                          nudge_m=args.nudge_um * 1e-6,
                          drop_grasps=tuple(_drop_grasp(d) for d in args.drop_grasp or ()))
    ensemble = None
    if args.ensemble:
        from ..replay.ensemble import EnsembleSpec

        ensemble = EnsembleSpec(members=args.ensemble, base_sd_m=args.ensemble_base_um * 1e-6,
                                jitter_s=args.ensemble_jitter_ms * 1e-3)
    if is_dataset(args.retimed):  # each episode's members in its own process, the episodes on --workers
        return run_dataset("replay", ReplayStage(args.retimed, None, config, args.scene, ensemble), args.retimed,
                           args)
    check_single_out(args.out)
    report = ReplayStage(args.retimed, args.out, config, args.scene, ensemble, args.workers).run(
        progress=not args.json)
    summary = report.summary()
    if args.json:
        print_json(summary)
        return EXIT_OK
    r = report.result
    print(f"replayed {r.robot_s:.1f} s of robot time in {r.wall_s:.1f} s "
          f"({r.real_time_factor:.2f}x real time); clips holding the cable: {r.clips}")
    for t, arm, caught in r.caught:
        print(f"  {t:8.2f} s  {arm:5s} jaw closed {'on the cable' if caught else 'on nothing'}")
    print(f"wrote {args.out}")
    for m in report.members:
        print(f"wrote {m}")
    return EXIT_OK


def _inject(text: str | None):
    if not text:
        return None
    parts = text.split(",")
    try:
        deg, mm = float(parts[0]), float(parts[1])
        axis = parts[2] if len(parts) > 2 else "z"
        if axis not in ("x", "y", "z") or len(parts) > 3 or not (np.isfinite(deg) and np.isfinite(mm)):
            raise ValueError(axis)
        if abs(deg) > 90 or abs(mm) > 200:
            raise ValueError(text)
    except (ValueError, IndexError):
        raise InputError("--inject-error wants DEG,MM[,AXIS] (e.g. 5,10 or 5,10,x; |DEG| <= 90, |MM| <= 200)") from None
    return deg, mm * 1e-3, axis


def _faults(args):
    from ..compare.api import Faults

    return Faults(ft_gain=args.inject_ft_gain, mass_scale=args.inject_mass_scale)


def cmd_compare(args) -> int:
    from ..compare.mount import components_text

    if is_dataset(args.demo):
        return _compare_dataset(args)
    check_single_out(args.out)
    stage = CompareStage(args.demo, args.replayed, args.calibration or [], parse_latency(args.tracker_latency_ms),
                         _inject(args.inject_error), args.floor, args.plots, out=args.out, faults=_faults(args),
                         workers=args.workers, population=args.population, other_engine=args.other_engine,
                         **options_from_args(CompareStage, args))
    report = stage.run()
    report_latencies(report.latencies)
    if args.json:
        print_json(report.summary())
        return EXIT_OK
    results = report.results
    cal = results["calibrated"]
    for name in ("calibrated", "injected"):
        r = results.get(name)
        if r is None or r.verdict is None:
            continue
        what = "" if name == "calibrated" else " with the injected faults (" + ", ".join(
            f"{k} {v}" for k, v in r.faults.items()) + ")"
        print(f"verdict{what}: {r.verdict.overall.replace('_', ' ')}")
        for reason in r.verdict.reasons:
            print(f"  - {reason}")
    if cal.test is not None:
        print(f"force test: {cal.test.robot_runs} robot runs against {cal.test.reference_runs} "
              f"{cal.test.reference.replace('_', ' ')} runs, {cal.test.permutations} splits (smallest p "
              f"{cal.test.min_p:.4f}), alpha {cal.test.alpha:g} family-wise")
        for t in cal.test.skills:
            print(f"  #{t.index:<3d} {t.class_name:20s} demo {t.demo_start:6.1f}-{t.demo_end:6.1f} s  "
                  f"p {t.p_value:.3f}  {'FLAGGED ' if t.flagged else ''}{t.effect.sentence()}")
    if report.engines is not None:
        a, b = report.engines.names
        print(f"engine agreement ({a} against {b}):")
        for line in report.engines.sentences():
            print(f"  {line}")
    failed = [e for e in cal.events if e.failed]
    print(f"task events: {len(cal.events) - len(failed)}/{len(cal.events)} re-enacted")
    for e in cal.events:
        robot = "-" if e.robot_t is None else f"{e.robot_t:7.2f}"
        print(f"  demo {e.demo_t:7.2f} s  robot {robot} s  {e.hand:5s} {e.kind:7s} {e.status:12s} {e.note}")
    for name, est in ((n, r.calibration_estimate) for n, r in results.items() if r.calibration_estimate is not None):
        print(f"{name} mount correction: rotation [{components_text(est.rotation_deg)}] deg, offset "
              f"[{components_text(est.offset_mm)}] mm ({est.note})")
    for name, r in results.items():
        o, per_skill = r.overall, r.skill_force_nrmse()
        print(f"{name}: force NRMSE {o.force_nrmse:.3f} (per skill: median {per_skill['median']:.3f}, "
              f"duration-weighted {per_skill['duration_weighted']:.3f}), torque NRMSE {o.torque_nrmse:.3f}; "
              f"verdicts {r.verdict_counts()}")
        print("  per-axis NRMSE " + " ".join(f"{a} {v:.3f}" for a, v in o.nrmse.items()))
        if "floor" in r.extra:
            fl = r.extra["floor"]
            print(f"  repeatability floor (nudged replay): force NRMSE {fl['force_nrmse']:.3f}, per-skill median "
                  f"{fl['skill_median']:.3f}; skills beyond 2x their floor and the match threshold: "
                  f"{fl['skills_above_floor']}/{len(r.skills)}")
        rise = r.extra.get("rise")
        if rise:
            print(
                "  rise over the calibrated run: " + " ".join(f"{a} x{v:.2f}" for a, v in rise["nrmse_ratio"].items())
            )
    print(f"{'#':>3} {'skill':20s} {'demo s':>13} {'F nrmse':>8} {'T nrmse':>8} {'r(fx,fy,fz)':>20} "
          f"{'peak demo':>9} {'peak sim':>8}  verdict")
    for s in results["calibrated"].skills:
        r = ", ".join("nan" if np.isnan(s.pearson[a]) else f"{s.pearson[a]:.2f}" for a in ("fx", "fy", "fz"))
        print(f"{s.index:3d} {s.class_name:20s} {s.demo_start:6.1f}-{s.demo_end:6.1f} {s.force_nrmse:8.3f} "
              f"{s.torque_nrmse:8.3f} {r:>20} {s.peak_force_demo_n:9.2f} {s.peak_force_replay_n:8.2f}  {s.verdict}")
    for p in report.plots:
        print(f"wrote {p}")
    return EXIT_OK


def _compare_dataset(args) -> int:
    """``compare DEMOS/ REPLAYS/ --out OUT/``: every demo against the replay of its name, pooled."""
    from ..compare.mount import components_text
    from ..pipeline.batch import run_compare_batch
    from .common import dataset_out, episode_paths, finish_batch

    if args.population is not None or args.other_engine is not None:
        flag = "--population" if args.population is not None else "--other-engine"
        raise InputError(f"{flag} rates one demo's replay; give one demo and its replay", file=args.demo)
    for flag, value in (("replayed", args.replayed), ("--floor", args.floor)):
        if value is not None and not Path(value).is_dir():
            raise InputError(f"with a folder of demos, {flag} is a folder of their replays (named like the demos)",
                             file=value)
    out = dataset_out(args, "compare", args.demo)
    if args.plots:
        raise InputError("--plots draws one demo's comparison; give one demo and its replay", file=args.demo)
    # each demo's re-enactments (--ensemble) in its own process, the demos on --workers
    template = CompareStage(args.demo, args.replayed, args.calibration or [], parse_latency(args.tracker_latency_ms),
                            _inject(args.inject_error), None, None, faults=_faults(args),
                            **options_from_args(CompareStage, args))
    report = run_compare_batch(template, episode_paths(args.demo), Path(args.replayed), out,
                               floor_dir=None if args.floor is None else Path(args.floor), workers=args.workers,
                               progress=not args.json, ray=args.ray)
    lines = []
    for name, block in (report.dataset or {}).items():
        if not isinstance(block, dict):
            continue
        f, ev, est = block["force_nrmse"], block["events"], block.get("calibration_estimate")
        sd = "n/a" if f["sd"] is None else f"{f['sd']:.3f}"
        lines.append(f"{name}: verdicts {block['verdicts']}; force NRMSE {f['mean']:.3f} +- {sd} (median "
                     f"{f['median']:.3f}); task events re-enacted {ev['re_enacted']}/{ev['total']}")
        if est is not None:
            lines.append(
                f"  pooled mount correction ({est['demos_pooled']} demos): rotation "
                f"[{components_text(est['rotation_deg'])}] deg, offset [{components_text(est['offset_mm'])}] mm "
                f"({est['note']})"
            )
    return finish_batch(report, args, out, lines)


def cmd_view(args) -> int:
    if args.export:
        report = ExportViewStage(args.episode, args.export, **options_from_args(ExportViewStage, args)).run()
        summary = report.summary()
        if args.json:
            print_json(summary)
        else:
            print(f"wrote {summary['out']} ({summary['bytes'] / 1e6:.1f} MB, {summary['frames']} frames)")
        return EXIT_OK
    from ..viewer import serve

    return serve(args.episode, fps=args.fps, max_frames=args.frames, as_json=args.json)


def register(sub) -> None:
    p = sub.add_parser("replay", help="replay a retimed demo on two simulated robots in the cable world "
                                      "(PyBullet or MuJoCo)")
    p.add_argument("retimed", help="retimed episode from `tacumi-transfer retime`")
    p.add_argument("--out", required=True, type=Path, help="output robot episode; a folder for a dataset folder")
    add_dataset_args(p)
    p.add_argument("--scene", help="scene description YAML (board layout) when the episode carries none")
    p.add_argument("--physics-rate", type=number(30.0, 10000.0), default=DEFAULT_PHYSICS_RATE_HZ,
                   help="physics = control rate in Hz (default 240, the demos' rate; 1000 follows every 1 kHz sample)")
    p.add_argument("--solver-iterations", type=number(1, 1000, integer=True),
                   default=DEFAULT_SOLVER_ITERATIONS,
                   help="constraint-solver iterations (PyBullet's; MuJoCo's Newton solver's most)")
    p.add_argument("--engine", choices=ENGINES, default=ENGINES[0],
                   help="physics engine (default pybullet; mujoco needs the extra [mujoco], about 4x faster)")
    p.add_argument("--camera-rate", type=number(0.0, 240.0), default=0.0,
                   help="third-person camera rate in Hz (default 0: none)")
    p.add_argument("--nudge-um", type=number(-10000.0, 10000.0), default=0.0,
                   help="shift both bases this many micrometres along world x: a repeatability run for "
                        "`compare --floor` (e.g. 10)")
    p.add_argument("--drop-grasp", action="append", metavar="ARM:K",
                   help="fault injection for tests: skip ARM's K-th jaw closing (0-based; repeatable)")
    p.add_argument("--ensemble", type=number(1, 64, integer=True), default=0, metavar="K",
                   help="also write K perturbed replays (bases shifted, command timing jittered) into OUT's "
                        "ensemble folder (OUT.ensemble/), where `compare` finds them; run on --workers (with a "
                        "folder: each episode's beside its replay, OUT/<name>.ensemble/, the episodes on --workers)")
    p.add_argument("--ensemble-base-um", type=number(0.0, 1000.0), default=ENSEMBLE_BASE_SD_M * 1e6,
                   help=f"sd of each ensemble member's base shift per axis, micrometres (default "
                        f"{ENSEMBLE_BASE_SD_M * 1e6:g})")
    p.add_argument("--ensemble-jitter-ms", type=number(0.0, 1.0), default=ENSEMBLE_JITTER_S * 1e3,
                   help=f"command timing jitter of each member within one cycle, ms (default "
                        f"{ENSEMBLE_JITTER_S * 1e3:g})")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_replay)

    p = sub.add_parser("compare", help="per-skill wrench comparison: replayed robot vs mapped demo, in {R}")
    p.add_argument("demo", help="the handheld demo episode, or a folder of demos")
    p.add_argument("replayed", help="its replay from `tacumi-transfer replay`; with a folder of demos, the folder of "
                                    "their replays (paired by name)")
    p.add_argument("--out", type=Path, help="write the report (strict JSON) here; with a folder of demos, the folder "
                                            "for the per-demo reports and batch_compare.json (required)")
    add_dataset_args(p)
    p.add_argument("--calibration", action="append", metavar="YAML",
                   help="tracker, board and ft calibration files (repeat)")
    p.add_argument("--inject-error", metavar="DEG,MM[,AXIS]",
                   help="also compare with a sensor-frame calibration error: DEG about the sensor AXIS (default z), "
                        "MM along its x")
    p.add_argument("--inject-ft-gain", type=number(0.1, 10.0), metavar="G",
                   help="also compare with the robot's wrist F/T reading G times the true contact wrench")
    p.add_argument("--inject-mass-scale", type=number(0.1, 10.0), metavar="S",
                   help="also compare with the demo's payload compensation using S times the calibrated mass")
    add_options(p, CompareStage)
    p.add_argument("--floor", metavar="NUDGED",
                   help="a second replay of the same retimed file with `replay --nudge-um`: the simulator's own "
                        "repeatability, reported per skill beside the mismatch (a folder of them, named like the "
                        "demos, with a folder of demos)")
    p.add_argument("--population", metavar="DATASET", type=Path,
                   help="a dataset folder of demos of the same task: the force test's reference where nothing "
                        "re-enacts the demo (a real recording), each skill of the demo against the same skill of the "
                        "others, tested conformally (at least 20 others for alpha 0.05)")
    p.add_argument("--other-engine", metavar="REPLAYED2", type=Path,
                   help="the same retimed file replayed in the other engine (or at another physics rate or solver), "
                        "its members beside it: both rated against the same reference, and their events, verdicts "
                        "and forces against each other (the sim-to-sim gap)")
    p.add_argument("--tracker-latency-ms", default=None, metavar="MS|auto|left=..,right=..",
                   help="the trackers' latencies, as given to `map` (default: the tracker calibration's measured "
                        "latency where it has one, else 0)")
    p.add_argument("--plots", metavar="DIR", type=out_folder, help="write overlay and per-skill plots (PNG) here")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_compare)

    p = sub.add_parser("view", help="3-D replay in meshcat: simulated robots, demo TCP path, ghost gripper")
    p.add_argument("episode", help="replayed (or teleop) robot episode")
    p.add_argument(
        "--export", metavar="FILE", type=out_file, help="write a static HTML animation instead of serving live"
    )
    add_options(p, ExportViewStage)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_view)
