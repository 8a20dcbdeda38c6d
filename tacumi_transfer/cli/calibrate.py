"""``calibrate {tracker,pivot,ft,board}``: the rig's calibrations."""

from __future__ import annotations

import numpy as np

from ..pipeline import CalibrateStage
from ..pipeline.options import add_options, options_from_args
from .common import EXIT_OK, fmt_matrix, out_file, print_json


def cmd_calibrate(args) -> int:
    report = CalibrateStage(args.which, args.input, args.out,
                            **options_from_args(CalibrateStage, args, exclude=_not_for(args.which))).run()
    cal = report.calibration
    if args.json:
        extra = {} if report.suggestions is None else {"suggestions": report.summary()["suggestions"]}
        print_json(cal.model_dump() | extra)
        return EXIT_OK
    if cal.kind == "tracker":
        print(f"tracker-to-TCP from {cal.n_samples} pairs ({cal.n_inliers} inliers): "
              f"residual RMS {cal.residual_rms_mm:.3f} mm, {cal.residual_rms_deg:.4f} deg")
        print("T_flange_tracker =\n" + fmt_matrix(cal.T_flange_tracker) + "\nT_base_world =\n"
              + fmt_matrix(cal.T_base_world))
        for hand, lat in (cal.latency or {}).items():
            print(f"{hand} tracker latency {lat.latency_ms:.2f} ms (95 % interval {lat.ci_ms[0]:.2f}-"
                  f"{lat.ci_ms[1]:.2f} ms, correlation {lat.correlation:.3f}, {lat.intervals} tracker intervals)")
    elif cal.kind == "board":
        print(f"board registration from {cal.n_samples} points: residual RMS {cal.residual_rms_mm:.3f} mm")
        print("T_vive_world =\n" + fmt_matrix(cal.T_vive_world))
    elif cal.kind == "pivot":
        print(f"pivot from {cal.n_samples} poses ({cal.n_inliers} inliers): residual RMS {cal.residual_rms_mm:.3f} mm")
        print(f"p_tracker_tcp = {np.round(cal.p_tracker_tcp, 5).tolist()} m")
    else:
        print(f"F/T payload from {cal.n_samples} orientations (condition number {cal.condition_number:.1f}): "
              f"residual RMS {cal.residual_rms_force_n:.4f} N, {cal.residual_rms_torque_nm:.5f} Nm")
        print(
            f"mass {cal.mass:.4f} kg, com {np.round(np.array(cal.com) * 1e3, 2).tolist()} mm, "
            f"force bias {np.round(cal.force_bias, 4).tolist()} N, "
            f"torque bias {np.round(cal.torque_bias, 5).tolist()} Nm"
        )
    static = cal.static_stretches
    if static is not None:
        print(f"from a recording: {static.used} of the {static.found} static stretches of the flange used, one "
              f"sample each ({static.held_s:.1f} s held in all)")
    for k, s in enumerate(report.suggestions or [], 1):
        p = np.array(s.T_base_tcp)[:3, 3]
        print(f"next pose {k}: q {np.round(s.q, 3).tolist()} rad (TCP at {np.round(p, 3).tolist()} m); then the "
              f"widest interval is {s.worst} at {s.worst_ratio:.2f}x its resolution")
    if args.out:
        print(f"wrote {args.out}")
    return EXIT_OK


def _not_for(kind: str) -> tuple[str, ...]:
    """The options a calibration kind does not take (``--motion`` measures the trackers' latencies; ``--suggest``
    designs F/T and hand-eye poses)."""
    return {"tracker": (), "ft": ("motion",)}.get(kind, ("motion", "suggest", "robot"))


def register(sub) -> None:
    p = sub.add_parser("calibrate", help="tracker-to-TCP, pivot or F/T payload calibration")
    csub = p.add_subparsers(dest="which", required=True, metavar="KIND")
    for kind, text in (("tracker", "robot-world-hand-eye: T_base_flange X = Y T_world_tracker"),
                       ("pivot", "pivot calibration of the TCP in the tracker frame"),
                       ("ft", "F/T bias, payload mass and centre of mass (Kubus)"),
                       ("board", "board registration: T_vive_world from touched board points")):
        c = csub.add_parser(kind, help=text, description=text)
        c.add_argument("input", help="JSON samples or a calibration-session episode (.h5)")
        c.add_argument("--out", type=out_file, help="write the calibration YAML here")
        add_options(c, CalibrateStage, exclude=_not_for(kind))
        c.add_argument("--json", action="store_true", help="print the result as JSON")
        c.set_defaults(func=cmd_calibrate)
