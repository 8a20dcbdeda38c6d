"""``map`` and ``retime``: the demo's paths onto the robot arms, then onto the robot's clock."""

from __future__ import annotations

from pathlib import Path

from ..pipeline import MapStage, RetimeStage, parse_latency
from ..pipeline.options import add_options, options_from_args
from .common import (
    EXIT_OK,
    add_dataset_args,
    check_single_out,
    is_dataset,
    note,
    print_json,
    run_dataset,
)


def report_latencies(latencies: dict) -> None:
    """One stderr line per tracker: its latency and where it came from."""
    for hand, est in latencies.items():
        if est.source == "measured":
            note(f"{hand} tracker latency: {est.latency_s * 1e3:.1f} ms, estimated from its F/T sensor "
                 f"(correlation {est.correlation:.2f})")
        elif est.source == "given":
            note(f"{hand} tracker latency: {est.latency_s * 1e3:.1f} ms (given)")
        elif est.note:
            note(f"{hand} tracker latency: {est.note}")


def cmd_map(args) -> int:
    if is_dataset(args.episode):
        template = MapStage(args.episode, args.calibration, None, parse_latency(args.tracker_latency_ms),
                            **options_from_args(MapStage, args))
        return run_dataset("map", template, args.episode, args)
    check_single_out(args.out)
    out = Path(args.out) if args.out else Path(args.episode).with_name(Path(args.episode).stem + "_mapped.h5")
    stage = MapStage(args.episode, args.calibration, out, parse_latency(args.tracker_latency_ms),
                     **options_from_args(MapStage, args))
    report = stage.run()
    report_latencies(report.latencies)
    summary = report.summary()
    for line in summary["warnings"]:
        note(f"warning: {line}")
    if args.json:
        print_json(summary)
        return EXIT_OK
    for hand, r in summary["arms"].items():
        print(f"{hand} arm: {r['reached_fraction'] * 100:.1f} % of {r['frames']} frames reached; worst residual "
              f"{r['worst_position_residual_mm']:.3f} mm / {r['worst_rotation_residual_deg']:.3f} deg; "
              f"min manipulability {r['min_manipulability']:.4f}; min joint margin "
              f"{min(r['min_joint_margin_rad']):.3f} rad; jumps {len(r['joint_jumps'])}; "
              f"self-collision frames {r['self_collision_frames']}")
        for u in r["unreachable_examples"]:
            print(f"  unreachable frame {u['frame']} (t={u['time_s']:.2f} s): {u['position_residual_mm']:.2f} mm, "
                  f"{u['rotation_residual_deg']:.2f} deg, joints at limit {u['joints_at_limit']}")
    print(f"arm-arm collision frames: {summary['arm_arm_collision_frames']}")
    print(f"wrote {out}")
    return EXIT_OK


def cmd_retime(args) -> int:
    if is_dataset(args.mapped):
        return run_dataset("retime", RetimeStage(args.mapped, None, **options_from_args(RetimeStage, args)),
                           args.mapped, args)
    check_single_out(args.out)
    report = RetimeStage(args.mapped, args.out, **options_from_args(RetimeStage, args)).run()
    summary = report.summary()
    for line in summary["warnings"]:
        note(f"warning: {line} (from the mapping)")
    if args.json:
        print_json(summary)
        return EXIT_OK
    print(f"{len(summary['skills'])} skills: demo {summary['demo_duration_s']:.1f} s -> robot "
          f"{summary['robot_duration_s']:.1f} s ({summary['wall_s']:.1f} s to retime)")
    for s in summary["skills"]:
        err = max(s["max_tcp_error_mm"].values())
        print(f"  {s['class']:20s} demo {s['demo_s']:6.2f} s  robot {s['robot_s']:6.2f} s  alpha {s['alpha']:.2f}  "
              f"TCP error {err:.2f} mm")
    for a, c in summary["limit_ratio"].items():
        print(f"{a} arm limit use (1 = at the limit): position {c['position']:.3f}, velocity {c['velocity']:.3f}, "
              f"acceleration {c['acceleration']:.3f}, jerk {c['jerk']:.3f}")
    print(f"wrote {args.out}")
    return EXIT_OK


def register(sub) -> None:
    p = sub.add_parser("map", help="map a demo's TCP paths onto two robot arms (IK, placement, reachability)")
    p.add_argument("episode", help="handheld episode (.h5)")
    p.add_argument("--calibration", action="append", required=True, metavar="FILE",
                   help="tracker calibration and board registration YAML (give both)")
    add_options(p, MapStage)
    p.add_argument("--tracker-latency-ms", default=None, metavar="MS|auto|left=..,right=..",
                   help="each tracker's latency, removed from its timestamps: milliseconds, or 'auto' to estimate "
                        "it from that hand's F/T sensor; per hand as left=MS|auto,right=MS|auto (default: the "
                        "tracker calibration's latency from `calibrate tracker --motion` where it has one, else 0)")
    p.add_argument("--out", type=Path, help="output mapped episode (default EPISODE_mapped.h5 beside the input); "
                   "a folder when EPISODE is a dataset folder")
    add_dataset_args(p)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_map)

    p = sub.add_parser("retime", help="retime a mapped demo under the robot's limits (TOPP-RA, jerk-limited)")
    p.add_argument("mapped", help="mapped episode from `tacumi-transfer map`")
    p.add_argument("--out", required=True, type=Path, help="output robot-time episode (1 kHz); a folder for a dataset")
    add_dataset_args(p)
    add_options(p, RetimeStage)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_retime)
