"""``execute``: stream a retimed trajectory (or one skill) to a Franka through libfranka."""

from __future__ import annotations

from ..conventions import START_TOLERANCE_RAD
from ..episode.io import write_episode
from ..errors import InputError
from .common import EXIT_OK, note, number, out_file, print_json


def cmd_execute(args) -> int:
    from ..execution import (
        ExecutionStopped,
        PylibfrankaClient,
        execute,
        plan_from_retimed,
        prepare,
    )

    if not args.dry_run and args.out is None:
        raise InputError("--out is required unless --dry-run (the executed robot episode is written there)")
    plan = plan_from_retimed(args.retimed, args.arm, skill=args.skill)
    plan.rehearsed = _rehearsal(args)
    client = PylibfrankaClient(args.robot_ip, realtime=args.realtime)
    if args.dry_run:
        info = client.info()
        _, joined = prepare(plan, info, start_tolerance_rad=args.start_tolerance_rad)
        client.close()
        summary = {"dry_run": True, "preflight": "passed", "arm": plan.arm, "robot": plan.robot,
                   "commands": len(joined.q), "duration_s": len(joined.q) * 1e-3,
                   "lead_in_commands": joined.lead_in, "lead_out_commands": joined.lead_out,
                   "start_gap_rad": float(abs(info.q - plan.q[0]).max())}
        print_json(summary) if args.json else print(
            f"pre-flight passed: {len(joined.q)} commands ({len(joined.q) * 1e-3:.3f} s, of which a "
            f"{joined.lead_in * 1e-3:.3f}-s lead-in and a {joined.lead_out * 1e-3:.3f}-s stop) for the {plan.arm} "
            "arm; nothing sent"
        )
        return EXIT_OK
    try:
        result = execute(
            plan,
            client,
            robot_ip=args.robot_ip,
            start_tolerance_rad=args.start_tolerance_rad,
            progress=not args.json,
            on_start=lambda: note(
                f"pre-flight passed; streaming {len(plan.q)} planned commands "
                f"({len(plan.q) * 1e-3:.3f} s, with a lead-in from where the arm stands and a stop at rest) to "
                f"the {plan.arm} arm at {args.robot_ip}; Ctrl-C stops the arm"
            ),
        )
    except KeyboardInterrupt as exc:
        partial = getattr(exc, "result", None)
        if partial is not None and partial.record.commands_sent:
            write_episode(args.out, partial.episode)
            note(f"interrupted: the arm was stopped; {partial.record.commands_sent} cycles recorded in {args.out}")
        raise
    except ExecutionStopped as exc:
        if not exc.result.record.commands_sent:
            raise InputError(f"{exc.message}; nothing was recorded") from None
        write_episode(args.out, exc.result.episode)
        raise InputError(f"{exc.message}; the recording up to it is in {args.out}") from None
    write_episode(args.out, result.episode)
    summary = result.summary() | {"out": str(args.out)}
    if args.json:
        print_json(summary)
    else:
        t = result.record.tracking
        tracking = ("" if t is None else f"; tracking error max {t.max_rad * 1e3:.2f} mrad, "
                    f"RMS {t.rms_rad * 1e3:.2f} mrad, final {t.final_rad * 1e3:.2f} mrad")
        print(f"executed {result.record.commands_sent} commands on the {plan.arm} arm in {result.wall_s:.2f} s "
              f"(x{result.record.real_time_factor:.2f} real time){tracking}; wrote {args.out}")
    return EXIT_OK


def _rehearsal(args) -> str | None:
    """``--rehearsed REPLAYED``: refuse, before connecting, a trajectory whose rehearsal in simulation met
    what the arm must not (:func:`~tacumi_transfer.pipeline.checks.check_rehearsal`); without it, a real arm
    (an FCI address) gets a warning that nothing was rehearsed."""
    from ..execution.franka import executed_platform
    from ..pipeline.checks import check_rehearsal

    if args.rehearsed is None:
        if executed_platform(args.robot_ip) == "robot":
            note("warning: no --rehearsed REPLAYED: this trajectory's replay in simulation is not checked")
        return None
    rehearsal = check_rehearsal(args.retimed, args.rehearsed, skill=args.skill)
    if not rehearsal.ok:
        more = len(rehearsal.problems) - 1
        raise InputError(f"--rehearsed: not a clean rehearsal of {args.retimed}: {rehearsal.problems[0]}"
                         + (f" (and {more} more)" if more else ""), file=str(args.rehearsed))
    note(f"rehearsed: {args.rehearsed} ran this trajectory in {rehearsal.engine} with every task event, no "
         "reflex and no contact between the arms")
    return str(args.rehearsed)


def register(sub) -> None:
    p = sub.add_parser("execute", help="stream a retimed trajectory to a Franka (libfranka, joint impedance)")
    p.add_argument("retimed", help="retimed episode (tacumi-transfer retime)")
    p.add_argument("--robot-ip", required=True, help="the robot's FCI address (or a franky-sim loopback address)")
    p.add_argument("--arm", choices=("left", "right"), default="right", help="which arm's trajectory (default right)")
    p.add_argument("--skill", type=number(0, None, integer=True), help="execute only this skill (index in the record)")
    p.add_argument("--start-tolerance-rad", type=number(0, 1, lo_open=True), default=START_TOLERANCE_RAD,
                   help=f"largest joint gap between the robot and the trajectory's start (default "
                        f"{START_TOLERANCE_RAD:g} rad)")
    p.add_argument("--rehearsed", metavar="REPLAYED",
                   help="a replay of the same retimed file (tacumi-transfer replay): refuse unless it ran to its "
                        "end with every task event, no collision reflex and no contact between the arms")
    p.add_argument("--dry-run", action="store_true", help="connect, read the robot and run the pre-flight; no motion")
    p.add_argument(
        "--realtime", action="store_true", help="require a real-time kernel (libfranka kEnforce; real robots)"
    )
    p.add_argument("--out", type=out_file, help="executed robot episode (.h5)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_execute)
